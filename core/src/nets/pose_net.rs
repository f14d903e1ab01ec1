//! PoseNet on the edge: three stacked frames (previous, target, next) → the
//! target's motion to each source frame, and optionally the residual
//! translation field `t(x, y) = t0 + m(x, y) · δt(x, y)`.

use half::f16;

use crate::arena::Plan;
use crate::error::{Error, Result};
use crate::flash_image::FlashImage;
use crate::graph::{Net, PoseOutputs, Program};
use crate::kernels::Backend;
use crate::nets::executor::Planned;
use crate::nets::frame::{normalise_into, Frame};
use crate::nets::parallel::Parallelism;
use crate::spec::NetSpec;

/// The rigid motion `T_{target→source}`: it maps a point in target-camera
/// coordinates to source-camera coordinates, `X_s = R(rotation) · X_t + translation`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// so(3) rotation vector (axis · angle), radians.
    pub rotation: [f32; 3],
    /// Translation, network units (metres up to the global scale).
    pub translation: [f32; 3],
}

impl Motion {
    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.rotation.iter().chain(&self.translation).all(|v| v.is_finite())
    }

    /// The same motion seen in left-right mirrored images: conjugation by
    /// `S = diag(−1, 1, 1)` (camera x right, y down, z forward). `S·t` flips
    /// `t_x`; the rotation vector, an axial vector, becomes `det(S)·S·r`,
    /// which flips `r_y` (yaw) and `r_z` (roll) and keeps `r_x` (pitch).
    /// Exact, and its own inverse.
    pub fn mirrored(&self) -> Motion {
        let [rx, ry, rz] = self.rotation;
        let [tx, ty, tz] = self.translation;
        Motion { rotation: [rx, -ry, -rz], translation: [-tx, ty, tz] }
    }

    /// Component-wise mean of two motions. For rotation vectors `a`, `b` the
    /// mean differs from their geodesic midpoint by about `|a × b| / 4`, a
    /// product of two small angles: below 1e-5 rad for 1° frame-to-frame
    /// rotations that differ by 0.1°.
    pub fn mean(&self, other: &Motion) -> Motion {
        let mid = |a: [f32; 3], b: [f32; 3]| core::array::from_fn(|k| 0.5 * (a[k] + b[k]));
        Motion { rotation: mid(self.rotation, other.rotation), translation: mid(self.translation, other.translation) }
    }
}

/// PoseNet's ego-motion outputs for one snippet.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseOutput {
    /// Target → previous frame.
    pub prev: Motion,
    /// Target → next frame.
    pub next: Motion,
}

impl PoseOutput {
    /// Both motions [`Motion::mirrored`].
    pub fn mirrored(&self) -> PoseOutput {
        PoseOutput { prev: self.prev.mirrored(), next: self.next.mirrored() }
    }
}

/// A PoseNet bound to its weights and arena.
#[derive(Debug)]
pub struct PoseNet<'a> {
    net: Planned<'a>,
    spec: NetSpec,
    outputs: PoseOutputs,
}

impl<'a> PoseNet<'a> {
    /// Arena bytes PoseNet needs for `image` (also in the image header).
    pub fn arena_bytes(image: &FlashImage<'_>) -> usize {
        image.arena_bytes(Net::Pose)
    }

    /// Binds PoseNet of `image` to `arena` (at least [`PoseNet::arena_bytes`]).
    pub fn new(image: &FlashImage<'a>, arena: &'a mut [u8]) -> Result<PoseNet<'a>> {
        let net = Planned::new(image, Net::Pose, arena)?;
        let outputs = net.program.pose.ok_or(Error::BadSpec("pose outputs"))?;
        Ok(PoseNet { net, spec: *image.spec(), outputs })
    }

    /// The program (layers, tensors, buffers).
    pub fn program(&self) -> &Program {
        &self.net.program
    }

    /// The arena plan.
    pub fn plan(&self) -> &Plan {
        &self.net.plan
    }

    /// The kernels this net runs: [`Backend::fastest`] from `new`.
    pub fn kernels(&self) -> &'static Backend {
        self.net.kernels
    }

    /// Chooses the kernels (default [`Backend::fastest`]; every backend
    /// gives the same bits).
    pub fn set_kernels(&mut self, kernels: &'static Backend) {
        self.net.kernels = kernels;
    }

    /// Splits each convolution across cores (default: serial; the results are
    /// bit-identical for any [`Parallelism`]).
    pub fn set_parallelism(&mut self, parallelism: Parallelism) {
        self.net.parallelism = parallelism;
    }

    /// Whether this PoseNet has the residual translation decoder.
    pub fn has_field(&self) -> bool {
        self.outputs.field.is_some()
    }

    /// Motions of the snippet `[prev, target, next]`. With `field`
    /// (`2 · 3 · height · width`: prev then next, x/y/z planes) the residual
    /// decoder runs too and writes `t(x, y)`; without it, only the head runs.
    pub fn run(&mut self, frames: [Frame<'_>; 3], field: Option<&mut [f32]>) -> Result<PoseOutput> {
        self.run_observed(frames, field, |_, _, _, _| {})
    }

    /// [`PoseNet::run`], calling `after(op_index, arena, plan, program)` after each op.
    pub fn run_observed<F>(&mut self, frames: [Frame<'_>; 3], field: Option<&mut [f32]>, mut after: F) -> Result<PoseOutput>
    where
        F: FnMut(usize, &mut [f16], &Plan, &Program),
    {
        let hw = self.spec.width as usize * self.spec.height as usize;
        if let Some(f) = &field {
            if self.outputs.field.is_none() {
                return Err(Error::BadSpec("this image has no residual field"));
            }
            if f.len() != 6 * hw {
                return Err(Error::BadLength("residual field output"));
            }
        }
        let input = self.net.input_mut();
        for (k, frame) in frames.iter().enumerate() {
            normalise_into(&self.spec, *frame, &mut input[3 * k * hw..3 * (k + 1) * hw])?;
        }
        let head_ops = self.outputs.head_ops as usize;
        self.net.run(0..head_ops, &mut after)?;
        let head = self.net.buffer(self.outputs.head);
        let cells = head.len() / 12;
        let mut m = [0f32; 12];
        for (ch, v) in m.iter_mut().enumerate() {
            let s: f32 = head[ch * cells..(ch + 1) * cells].iter().map(|x| x.to_f32()).sum();
            *v = s / cells as f32;
        }
        let motion = |o: usize| Motion { rotation: [m[o], m[o + 1], m[o + 2]], translation: [m[o + 3], m[o + 4], m[o + 5]] };
        let out = PoseOutput { prev: motion(0), next: motion(6) };
        if let (Some(dst), Some(fb)) = (field, self.outputs.field) {
            let n = self.net.program.ops.len();
            self.net.run(head_ops..n, &mut after)?;
            let f = self.net.buffer(fb);
            for (s, mo) in [out.prev, out.next].iter().enumerate() {
                let mask = &f[(6 + s) * hw..(7 + s) * hw];
                // σ(m) once per pixel, kept in the z plane until z is written last.
                let (xy, z) = dst[3 * s * hw..(3 * s + 3) * hw].split_at_mut(2 * hw);
                self.net.kernels.sigmoid_f16_into(mask, z)?;
                for (axis, o) in xy.chunks_exact_mut(hw).enumerate() {
                    let delta = &f[(3 * s + axis) * hw..(3 * s + axis + 1) * hw];
                    let t0 = mo.translation[axis];
                    for ((d, &dt), &g) in o.iter_mut().zip(delta).zip(z.iter()) {
                        *d = t0 + g * dt.to_f32();
                    }
                }
                let delta = &f[(3 * s + 2) * hw..(3 * s + 3) * hw];
                for (g, &dt) in z.iter_mut().zip(delta) {
                    *g = mo.translation[2] + *g * dt.to_f32();
                }
            }
        }
        Ok(out)
    }
}
