//! The depth-enhancement (DE) module, in place:
//! `F' = A_s ⊙ (A_c ⊙ F)` with channel attention
//! `A_c = σ(MLP(avgpool F) + MLP(maxpool F))` (shared one-hidden-layer MLP)
//! and spatial attention `A_s = σ(conv7×7([mean_c F₁ ; max_c F₁]))`, where
//! `F₁ = A_c ⊙ F`. Every intermediate is a stored f16 value.

use half::f16;

use crate::error::{Error, Result};
use crate::kernels::{Activation, Backend, Conv2d};

/// Shape of one DE module: `c × h × w` features, `hid` hidden units.
#[derive(Debug, Clone, Copy)]
pub(crate) struct DeShape {
    pub(crate) c: usize,
    pub(crate) h: usize,
    pub(crate) w: usize,
    pub(crate) hid: usize,
}

impl DeShape {
    /// f16 scratch elements: pooled avg and max (2c), hidden (2·hid), A_c (c),
    /// the mean and max maps (2·hw, adjacent: the 7×7 conv's 2-channel input), A_s (hw).
    pub(crate) fn scratch_len(&self) -> usize {
        3 * self.c + 2 * self.hid + 3 * self.h * self.w
    }
}

/// Runs the module on `feat` (`c × h × w`) with `tensors` = fc1 w, fc1 b, fc2 w,
/// fc2 b, spatial w (1×2×7×7), spatial b; every kernel from `kernels`.
pub(crate) fn run(s: &DeShape, tensors: &[&[f16]], feat: &mut [f16], scratch: &mut [f16], kernels: &Backend) -> Result<()> {
    let hw = s.h * s.w;
    if scratch.len() != s.scratch_len() || tensors.len() != 6 {
        return Err(Error::BadLength("DE scratch"));
    }
    let (avg, rest) = scratch.split_at_mut(s.c);
    let (max, rest) = rest.split_at_mut(s.c);
    let (hidden, rest) = rest.split_at_mut(2 * s.hid);
    let (a_c, rest) = rest.split_at_mut(s.c);
    let (mean_max, a_s) = rest.split_at_mut(2 * hw);
    kernels.global_avg_max_pool(s.c, hw, feat, avg, max)?;
    kernels.channel_attention(avg, max, tensors[0], tensors[1], tensors[2], tensors[3], hidden, a_c)?;
    let (mean, maxmap) = mean_max.split_at_mut(hw);
    let conv = Conv2d::same([2, 0], 1, s.h as u16, s.w as u16, 7, 1, Activation::Sigmoid);
    kernels.scale_channels(hw, a_c, feat)?;
    kernels.channel_mean_max(s.c, hw, feat, mean, maxmap)?;
    kernels.conv2d(&conv, mean_max, &[], tensors[4], tensors[5], None, a_s)?;
    kernels.scale_pixels(a_s, feat)
}
