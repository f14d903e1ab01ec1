//! DepthNet on the edge: ResNet-18 UNet with DE modules, softplus depth.
//!
//! Two phases, as in TensorFlow Lite Micro: [`DepthNet::new`] validates the
//! weights against the spec and plans the arena once; [`DepthNet::run`] then
//! only fails on a caller buffer of the wrong length.

use crate::arena::Plan;
use crate::error::{Error, Result};
use crate::flash_image::FlashImage;
use crate::graph::{Net, Program};
use crate::kernels::Backend;
use crate::nets::executor::Planned;
use crate::nets::frame::{normalise_into, Frame};
use crate::nets::parallel::Parallelism;
use crate::spec::NetSpec;

/// A DepthNet bound to its weights and arena.
#[derive(Debug)]
pub struct DepthNet<'a> {
    net: Planned<'a>,
    spec: NetSpec,
}

impl<'a> DepthNet<'a> {
    /// Arena bytes DepthNet needs for `image` (also in the image header).
    pub fn arena_bytes(image: &FlashImage<'_>) -> usize {
        image.arena_bytes(Net::Depth)
    }

    /// Binds DepthNet of `image` to `arena` (at least [`DepthNet::arena_bytes`]).
    pub fn new(image: &FlashImage<'a>, arena: &'a mut [u8]) -> Result<DepthNet<'a>> {
        Ok(DepthNet { net: Planned::new(image, Net::Depth, arena)?, spec: *image.spec() })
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

    /// Depth of `frame` into `depth` (`height · width`, row-major, network
    /// units: metres up to the one global scale of monocular depth).
    pub fn run(&mut self, frame: Frame<'_>, depth: &mut [f32]) -> Result<()> {
        self.run_observed(frame, depth, |_, _, _, _| {})
    }

    /// [`DepthNet::run`], calling `after(op_index, arena, plan, program)` after each op
    /// (per-layer checks and the arena poisoning test use it).
    pub fn run_observed<F>(&mut self, frame: Frame<'_>, depth: &mut [f32], after: F) -> Result<()>
    where
        F: FnMut(usize, &mut [half::f16], &Plan, &Program),
    {
        if depth.len() != self.spec.width as usize * self.spec.height as usize {
            return Err(Error::BadLength("depth output"));
        }
        normalise_into(&self.spec, frame, self.net.input_mut())?;
        let n = self.net.program.ops.len();
        self.net.run(0..n, after)?;
        let out = self.net.buffer(self.net.program.output);
        for (d, &v) in depth.iter_mut().zip(out) {
            *d = v.to_f32();
        }
        Ok(())
    }
}
