//! Splitting a layer's work across cores without leaving `no_std`.
//!
//! The core cannot start threads; the host (or an RTOS) can. A
//! [`Parallelism`] carries how many parts to split each convolution into and
//! a [`Runner`] — a plain function the platform provides — that executes the
//! parts, possibly concurrently, and returns when all have finished. A
//! convolution is split by **output channels**: each part computes a range of
//! channels into its own disjoint slice of the output, reading the shared
//! input and weights. Every output element is computed by exactly the same
//! code as in a serial run, so results are bit-identical for any number of
//! parts and any runner (tested). Pooling, upsampling and DE modules are
//! small and run serially.

use core::ops::Range;

use half::f16;
use heapless::Vec;

use crate::error::{Error, Result};

/// Most parts a layer is split into.
pub const MAX_PARTS: usize = 16;

/// Channel ranges are multiples of this (the optimized kernel's register
/// block), except the last.
const CHANNEL_GRAIN: usize = 4;

/// One part of a convolution: output channels `channels` into `out` (those
/// channels' planes, contiguous).
#[derive(Debug)]
pub struct ConvPart<'y> {
    /// Output channels of this part.
    pub channels: Range<usize>,
    /// Their output planes, `channels.len() · out_h · out_w` values.
    pub out: &'y mut [f16],
}

/// Executes `work` once on every part, possibly on several cores at once,
/// and returns when all are done. Parts are independent: any order or
/// concurrency gives the same bits.
pub type Runner = fn(parts: &mut [ConvPart<'_>], work: &(dyn Fn(&mut ConvPart<'_>) + Sync));

/// The serial runner: every part in order on the calling core.
pub fn serial(parts: &mut [ConvPart<'_>], work: &(dyn Fn(&mut ConvPart<'_>) + Sync)) {
    for p in parts {
        work(p);
    }
}

/// How a net splits its convolutions (default: one part, serial).
#[derive(Debug, Clone, Copy)]
pub struct Parallelism {
    parts: usize,
    runner: Runner,
}

impl Default for Parallelism {
    fn default() -> Self {
        Parallelism::SERIAL
    }
}

impl Parallelism {
    /// One part on the calling core.
    pub const SERIAL: Parallelism = Parallelism { parts: 1, runner: serial };

    /// `parts` parts (1 to [`MAX_PARTS`]) executed by `runner`.
    pub fn new(parts: usize, runner: Runner) -> Result<Parallelism> {
        if (1..=MAX_PARTS).contains(&parts) {
            Ok(Parallelism { parts, runner })
        } else {
            Err(Error::BadLength("parallel parts (1..=16)"))
        }
    }

    /// Parts per convolution.
    pub fn parts(&self) -> usize {
        self.parts
    }

    /// Runs `work` over the output `y` (`cout` planes of `plane` values,
    /// `y.len() == cout · plane` checked by the caller) split into channel ranges.
    pub(crate) fn run_channels(&self, cout: usize, plane: usize, y: &mut [f16], work: &(dyn Fn(&mut ConvPart<'_>) + Sync)) {
        let ranges = channel_ranges(cout, self.parts);
        let mut parts: Vec<ConvPart<'_>, MAX_PARTS> = Vec::new();
        let mut rest = y;
        for r in ranges {
            let (head, tail) = core::mem::take(&mut rest).split_at_mut(r.len() * plane);
            rest = tail;
            // `ranges` has at most MAX_PARTS entries, so this push cannot fail.
            let _ = parts.push(ConvPart { channels: r, out: head });
        }
        (self.runner)(&mut parts, work);
    }
}

/// Splits `0..cout` into at most `parts` non-empty ranges of nearly equal
/// size, each a multiple of 4 channels except the last.
pub fn channel_ranges(cout: usize, parts: usize) -> Vec<Range<usize>, MAX_PARTS> {
    let mut out = Vec::new();
    let blocks = cout.div_ceil(CHANNEL_GRAIN);
    let n = parts.clamp(1, MAX_PARTS).min(blocks.max(1));
    let mut start = 0;
    for i in 0..n {
        let end_block = blocks * (i + 1) / n;
        let end = (end_block * CHANNEL_GRAIN).min(cout);
        if end > start {
            let _ = out.push(start..end);
            start = end;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_cover_every_channel_once_in_blocks_of_four() {
        for cout in 1..70 {
            for parts in 1..=MAX_PARTS {
                let r = channel_ranges(cout, parts);
                assert!(!r.is_empty() && r.len() <= parts);
                assert_eq!(r[0].start, 0);
                assert_eq!(r[r.len() - 1].end, cout);
                for w in r.windows(2) {
                    assert_eq!(w[0].end, w[1].start);
                    assert_eq!(w[0].start % 4, 0);
                    assert!(w[0].end > w[0].start);
                }
            }
        }
    }

    #[test]
    fn parts_outside_one_to_sixteen_are_refused() {
        assert!(Parallelism::new(0, serial).is_err());
        assert!(Parallelism::new(17, serial).is_err());
        assert_eq!(Parallelism::new(16, serial).unwrap().parts(), 16);
    }
}
