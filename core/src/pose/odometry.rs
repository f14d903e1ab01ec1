//! Pose integration: relative camera motions chained into camera-to-world
//! poses (world = the first camera; KITTI convention x right, y down, z forward).
//!
//! With `P_k` camera-to-world and the relative motion `M_k = P_{k−1}⁻¹ · P_k`
//! (camera k expressed in camera k−1), `P_k = P_{k−1} · M_k`. PoseNet gives
//! `T_{t→s}`; for source = next, `M = T⁻¹`; for source = previous, `M = T`
//! (see [`Odometry::advance_by_net`]). Accumulation is in f64 and the
//! quaternion is renormalised every step, so the rotation stays orthonormal
//! over any length of sequence.

use heapless::Deque;
use nalgebra::Isometry3;

use crate::nets::pose_net::Motion;
use crate::pose::se3::isometry_from_motion;

/// A camera-to-world pose of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FramePose {
    /// Frame index (0 = first frame).
    pub frame: u32,
    /// Camera-to-world.
    pub pose: Isometry3<f64>,
    /// False when the frame was skipped and the pose held from the last good one.
    pub estimated: bool,
}

/// Which source frame a PoseNet motion refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// `T_{target→prev}`, target = the frame being added.
    Prev,
    /// `T_{target→next}`, next = the frame being added.
    Next,
}

/// The trajectory integrator, keeping the last `N` poses in a fixed window.
#[derive(Debug, Clone)]
pub struct Odometry<const N: usize> {
    current: FramePose,
    window: Deque<FramePose, N>,
    skipped: u32,
}

impl<const N: usize> Default for Odometry<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Odometry<N> {
    /// Starts at frame 0 with the identity pose.
    pub fn new() -> Self {
        let first = FramePose { frame: 0, pose: Isometry3::identity(), estimated: true };
        let mut window = Deque::new();
        if N > 0 {
            let _ = window.push_back(first);
        }
        Odometry { current: first, window, skipped: 0 }
    }

    /// The latest pose.
    pub fn current(&self) -> &FramePose {
        &self.current
    }

    /// The recent poses, oldest first (at most `N`).
    pub fn window(&self) -> impl Iterator<Item = &FramePose> {
        self.window.iter()
    }

    /// Frames skipped so far.
    pub fn skipped(&self) -> u32 {
        self.skipped
    }

    /// Adds the next frame from its relative motion `M = P_prev⁻¹ · P_new`, or
    /// holds the last good pose when `None` or not finite (frame missing or corrupt).
    pub fn advance(&mut self, relative: Option<Isometry3<f64>>) -> &FramePose {
        let frame = self.current.frame + 1;
        let good = relative.filter(|m| {
            let v = m.translation.vector;
            let q = m.rotation.coords;
            v.iter().chain(q.iter()).all(|x| x.is_finite())
        });
        self.current = match good {
            Some(m) => {
                let mut pose = self.current.pose * m;
                pose.rotation.renormalize();
                FramePose { frame, pose, estimated: true }
            }
            None => {
                self.skipped += 1;
                FramePose { frame, pose: self.current.pose, estimated: false }
            }
        };
        if N > 0 {
            if self.window.is_full() {
                self.window.pop_front();
            }
            let _ = self.window.push_back(self.current);
        }
        &self.current
    }

    /// Adds the next frame from a PoseNet motion (`None`: skipped).
    pub fn advance_by_net(&mut self, motion: Option<&Motion>, source: Source) -> &FramePose {
        let relative = motion.filter(|m| m.is_finite()).map(|m| {
            let t = isometry_from_motion(m);
            match source {
                Source::Prev => t,
                Source::Next => t.inverse(),
            }
        });
        self.advance(relative)
    }
}
