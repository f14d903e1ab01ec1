//! Arena planning: every activation buffer of a [`Program`] gets an offset in
//! one caller-provided byte arena, so that buffers alive at the same time never
//! overlap and buffers that are never alive together share memory.
//!
//! The planner is the greedy-by-size scheme of TensorFlow Lite Micro: buffers
//! in decreasing size, each at the lowest 64-byte-aligned offset that does not
//! collide with an already placed buffer whose lifetime overlaps. The lower
//! bound of any plan is the largest total of live bytes at one time step.

use half::f16;

use crate::error::{Error, Result};
use crate::graph::{BufferDesc, Program, MAX_BUFFERS};

/// Offsets are multiples of this many f16 elements (64 bytes).
pub const ALIGN_ELEMS: usize = 32;

fn aligned(elems: u32) -> usize {
    (elems as usize).div_ceil(ALIGN_ELEMS) * ALIGN_ELEMS
}

/// A byte-free view of where one buffer lives in the arena, in f16 elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Region {
    /// First element.
    pub start: usize,
    /// Elements.
    pub len: usize,
}

impl Region {
    fn end(&self) -> usize {
        self.start + self.len
    }

    /// Whether two regions share an element.
    pub fn overlaps(&self, o: &Region) -> bool {
        self.start < o.end() && o.start < self.end()
    }
}

/// Offsets for all buffers of one program.
#[derive(Debug, Clone)]
pub struct Plan {
    regions: [Region; MAX_BUFFERS],
    count: usize,
    total_elems: usize,
    lower_bound_elems: usize,
}

fn lives_overlap(a: &BufferDesc, b: &BufferDesc) -> bool {
    a.first <= b.last && b.first <= a.last
}

impl Plan {
    /// Plans `program`'s buffers.
    pub fn new(program: &Program) -> Plan {
        let bufs = &program.buffers;
        let n = bufs.len();
        let mut order = [0u8; MAX_BUFFERS];
        for (i, o) in order.iter_mut().enumerate().take(n) {
            *o = i as u8;
        }
        // Largest first; ties by index so the plan is deterministic.
        order[..n].sort_unstable_by(|&a, &b| bufs[b as usize].elems.cmp(&bufs[a as usize].elems).then(a.cmp(&b)));
        let mut regions = [Region { start: 0, len: 0 }; MAX_BUFFERS];
        let mut placed = [0u8; MAX_BUFFERS];
        let mut total = 0usize;
        for (k, &id) in order[..n].iter().enumerate() {
            let me = &bufs[id as usize];
            let len = aligned(me.elems);
            // Candidate offsets: 0 and the end of every conflicting placed buffer.
            let mut best = usize::MAX;
            let conflicts = placed[..k].iter().filter(|&&o| lives_overlap(me, &bufs[o as usize]));
            for cand in core::iter::once(0).chain(conflicts.clone().map(|&o| aligned_end(&regions[o as usize]))) {
                if cand >= best {
                    continue;
                }
                let r = Region { start: cand, len };
                if conflicts.clone().all(|&o| !regions[o as usize].overlaps(&r)) {
                    best = cand;
                }
            }
            regions[id as usize] = Region { start: best, len: me.elems as usize };
            placed[k] = id;
            total = total.max(best + len);
        }
        let lower_bound_elems = (0..=program.ops.len() as u16 + 1)
            .map(|t| bufs.iter().filter(|b| b.first <= t && t <= b.last).map(|b| aligned(b.elems)).sum())
            .max()
            .unwrap_or(0);
        Plan { regions, count: n, total_elems: total, lower_bound_elems }
    }

    /// Arena bytes the plan needs.
    pub fn arena_bytes(&self) -> usize {
        2 * self.total_elems
    }

    /// Largest total of live bytes at one time step: no plan can do better.
    pub fn lower_bound_bytes(&self) -> usize {
        2 * self.lower_bound_elems
    }

    /// Where buffer `id` lives.
    pub fn region(&self, id: u8) -> Region {
        self.regions[id as usize]
    }

    /// Number of planned buffers.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether the plan holds no buffer.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Checks that no two buffers with overlapping lifetimes share memory.
    pub fn verify(&self, program: &Program) -> bool {
        let b = &program.buffers;
        (0..self.count).all(|i| (i + 1..self.count).all(|j| !lives_overlap(&b[i], &b[j]) || !self.regions[i].overlaps(&self.regions[j])))
    }
}

fn aligned_end(r: &Region) -> usize {
    r.start + aligned(r.len as u32)
}

/// Views a caller's byte arena as f16 elements: the start is moved to the next
/// 2-byte boundary, and at least `needed_bytes` must remain.
pub fn arena_as_f16(arena: &mut [u8], needed_bytes: usize) -> Result<&mut [f16]> {
    let (head, body, _) = bytemuck::pod_align_to_mut::<u8, f16>(arena);
    let _ = head;
    let got = body.len() * 2;
    if got < needed_bytes {
        return Err(Error::ArenaTooSmall { needed: needed_bytes, got });
    }
    Ok(&mut body[..needed_bytes / 2])
}

/// The arena split around one output region: the elements before it, the
/// output itself (mutable), and the elements after it. Because the plan never
/// overlaps live buffers, every input of an op lies wholly before or after.
pub(crate) struct Split<'a> {
    before: &'a [f16],
    after: &'a [f16],
    after_start: usize,
}

/// Splits `arena` around `out`.
pub(crate) fn split(arena: &mut [f16], out: Region) -> Result<(Split<'_>, &mut [f16])> {
    if out.end() > arena.len() {
        return Err(Error::BadLength("arena region"));
    }
    let (before, rest) = arena.split_at_mut(out.start);
    let (mid, after) = rest.split_at_mut(out.len);
    Ok((Split { before, after, after_start: out.end() }, mid))
}

impl Split<'_> {
    /// The input at `r` (which must not overlap the output).
    pub(crate) fn get(&self, r: Region) -> Result<&[f16]> {
        if r.end() <= self.before.len() {
            Ok(&self.before[r.start..r.end()])
        } else if r.start >= self.after_start && r.end() - self.after_start <= self.after.len() {
            Ok(&self.after[r.start - self.after_start..r.end() - self.after_start])
        } else {
            Err(Error::BadLength("arena region"))
        }
    }
}

/// Two disjoint mutable regions of the arena (in place ops with scratch).
pub(crate) fn two_mut(arena: &mut [f16], a: Region, b: Region) -> Result<(&mut [f16], &mut [f16])> {
    if a.overlaps(&b) || a.end() > arena.len() || b.end() > arena.len() {
        return Err(Error::BadLength("arena region"));
    }
    if a.start < b.start {
        let (lo, hi) = arena.split_at_mut(b.start);
        Ok((&mut lo[a.start..a.end()], &mut hi[..b.len]))
    } else {
        let (lo, hi) = arena.split_at_mut(a.start);
        Ok((&mut hi[..a.len], &mut lo[b.start..b.end()]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::Net;
    use crate::spec::{NetSpec, Preset};

    #[test]
    fn plans_never_overlap_live_buffers_and_share_memory() {
        for preset in [Preset::Tiny, Preset::Edge, Preset::Paper] {
            for net in [Net::Depth, Net::Pose] {
                let prog = Program::build(&NetSpec::preset(preset), net).unwrap();
                let plan = Plan::new(&prog);
                assert!(plan.verify(&prog), "{preset:?} {net:?}");
                let sum: usize = prog.buffers.iter().map(|b| 2 * b.elems as usize).sum();
                assert!(plan.arena_bytes() >= plan.lower_bound_bytes());
                assert!(plan.arena_bytes() < sum, "no sharing at all for {preset:?} {net:?}");
            }
        }
    }

    #[test]
    fn split_serves_inputs_on_both_sides() {
        let mut a = [f16::ZERO; 10];
        for (i, v) in a.iter_mut().enumerate() {
            *v = f16::from_f32(i as f32);
        }
        let (s, out) = split(&mut a, Region { start: 4, len: 2 }).unwrap();
        out[0] = f16::ONE;
        assert_eq!(s.get(Region { start: 1, len: 3 }).unwrap()[0].to_f32(), 1.0);
        assert_eq!(s.get(Region { start: 7, len: 2 }).unwrap()[1].to_f32(), 8.0);
        assert!(s.get(Region { start: 3, len: 2 }).is_err());
    }
}
