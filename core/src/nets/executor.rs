//! Runs a planned [`Program`]'s ops over the arena with the kernels, reading
//! weights straight from the flash image.

use half::f16;
use heapless::Vec;

use crate::arena::{split, two_mut, Plan};
use crate::error::{Error, Result};
use crate::flash_image::FlashImage;
use crate::graph::{Net, Op, Program, MAX_TENSORS};
use crate::kernels::{reference, Backend};
use crate::nets::de_module;
use crate::nets::parallel::{ConvPart, Parallelism};

/// The weight slices of one net, in program order, resolved once at `new`.
pub(crate) type Weights<'a> = Vec<&'a [f16], MAX_TENSORS>;

/// Resolves every tensor of `program` in `image`.
pub(crate) fn resolve<'a>(image: &FlashImage<'a>, net: Net, program: &Program) -> Result<Weights<'a>> {
    let mut w = Weights::new();
    for (i, desc) in program.tensors.iter().enumerate() {
        let t = image.tensor(net, i).ok_or(Error::TensorOutOfBounds(i as u16))?;
        if t.len() != desc.elems() {
            return Err(Error::ShapeMismatch(i as u16));
        }
        w.push(t).map_err(|_| Error::CapacityExceeded("tensors"))?;
    }
    Ok(w)
}

/// A planned net: program, plan, weights and its arena.
#[derive(Debug)]
pub(crate) struct Planned<'a> {
    pub(crate) program: Program,
    pub(crate) plan: Plan,
    pub(crate) weights: Weights<'a>,
    pub(crate) arena: &'a mut [f16],
    pub(crate) kernels: &'static Backend,
    pub(crate) parallelism: Parallelism,
}

impl<'a> Planned<'a> {
    /// Builds, plans and binds `net` of `image` to `arena`.
    pub(crate) fn new(image: &FlashImage<'a>, net: Net, arena: &'a mut [u8]) -> Result<Planned<'a>> {
        let program = Program::build(image.spec(), net)?;
        let plan = Plan::new(&program);
        let weights = resolve(image, net, &program)?;
        let arena = crate::arena::arena_as_f16(arena, plan.arena_bytes())?;
        Ok(Planned { program, plan, weights, arena, kernels: Backend::fastest(), parallelism: Parallelism::SERIAL })
    }

    /// The input buffer, to be filled before [`Planned::run`].
    pub(crate) fn input_mut(&mut self) -> &mut [f16] {
        let r = self.plan.region(self.program.input);
        &mut self.arena[r.start..r.start + r.len]
    }

    /// A buffer's contents after a run.
    pub(crate) fn buffer(&self, id: u8) -> &[f16] {
        let r = self.plan.region(id);
        &self.arena[r.start..r.start + r.len]
    }

    /// Runs ops `range`, calling `after(op_index, arena, plan, program)` after each.
    pub(crate) fn run<F>(&mut self, range: core::ops::Range<usize>, mut after: F) -> Result<()>
    where
        F: FnMut(usize, &mut [f16], &Plan, &Program),
    {
        for i in range {
            let op = self.program.ops[i];
            run_op(&op, &self.plan, &self.weights, self.arena, self.kernels, &self.parallelism)?;
            after(i, self.arena, &self.plan, &self.program);
        }
        Ok(())
    }
}

fn run_op(op: &Op, plan: &Plan, w: &[&[f16]], arena: &mut [f16], kernels: &Backend, par: &Parallelism) -> Result<()> {
    match *op {
        Op::Conv { p, src, residual, out, weight, .. } => {
            let (s, y) = split(arena, plan.region(out))?;
            let x0 = s.get(plan.region(src[0]))?;
            let x1 = if p.cin[1] > 0 { s.get(plan.region(src[1]))? } else { &[] };
            let r = match residual {
                Some(b) => Some(s.get(plan.region(b))?),
                None => None,
            };
            let wi = weight as usize;
            let (wt, b) = (w[wi], w[wi + 1]);
            reference::check_conv(&p, x0, x1, wt, b, r, y)?;
            // One mechanism for every split, serial included (one part).
            let plane = p.out_h as usize * p.out_w as usize;
            par.run_channels(p.cout as usize, plane, y, &|part: &mut ConvPart<'_>| {
                (kernels.conv2d_channels)(&p, x0, x1, wt, b, r, part.channels.clone(), part.out)
            });
            Ok(())
        }
        Op::Pool { p, src, out } => {
            let (s, y) = split(arena, plan.region(out))?;
            kernels.pool2d(&p, s.get(plan.region(src))?, y)
        }
        Op::Upsample { p, src, out } => {
            let (s, y) = split(arena, plan.region(out))?;
            kernels.upsample(&p, s.get(plan.region(src))?, y)
        }
        Op::De { c, h, w: width, hid, feat, scratch, first_tensor, .. } => {
            let (f, s) = two_mut(arena, plan.region(feat), plan.region(scratch))?;
            let t = first_tensor as usize;
            let shape = de_module::DeShape { c: c as usize, h: h as usize, w: width as usize, hid: hid as usize };
            de_module::run(&shape, &w[t..t + 6], f, s, kernels)
        }
    }
}
