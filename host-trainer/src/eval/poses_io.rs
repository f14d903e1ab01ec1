//! Trajectories and their text files.
//!
//! A [`Trajectory`] is a set of camera-to-world poses `T_wc` (4×4, `f64`,
//! metres), each tagged with the number of the frame it belongs to. Files:
//!
//! - KITTI (docs/design.md §6): one line per frame, the top 3×4 block `[R|t]` row-major,
//!   12 numbers; or 13 numbers whose first is the frame index (the form the
//!   kitti-odom-eval tool accepts, for estimates that start late or skip frames).
//!   A 12-number line gets the frame index of its position among the pose lines.
//! - TUM: `timestamp tx ty tz qx qy qz qw` (seconds, metres, unit quaternion of
//!   `R_wc`); frames are numbered in file order and the timestamps are kept.
//!
//! Blank lines and lines starting with `#` are skipped. Every number must be
//! finite. Errors name the line: `line 17: expected 12 or 13 numbers, found 11`.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Quaternion, Rotation3, UnitQuaternion, Vector3};

use super::EvalError;

/// A pose file's format: `--format` of `dpvo run` (writing) and of
/// `dpvo eval odometry` (reading).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PoseFormat {
    /// KITTI: 12 numbers a line, row-major `[R | t]` camera to world; read also
    /// with 13, the frame index first.
    Kitti,
    /// TUM RGB-D: `timestamp tx ty tz qx qy qz qw`. `dpvo run` takes the time
    /// from `times.txt` (10 Hz without it); `dpvo eval` matches the estimate
    /// to the ground truth by timestamp.
    Tum,
}

/// A camera-to-world pose `T_wc`: rotation `R_wc` in the top-left 3×3 block,
/// camera centre in world coordinates (metres) in the last column, `[0 0 0 1]`
/// below. Read as written: a rotation block that is not exactly orthonormal is
/// kept as it is (the community tools invert the full 4×4 matrix too).
pub type PoseMatrix = Matrix4<f64>;

/// Camera-to-world poses keyed by frame index, in ascending frame order.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    frames: Vec<usize>,
    poses: Vec<PoseMatrix>,
    timestamps: Option<Vec<f64>>,
}

impl Trajectory {
    /// Poses of frames `0..poses.len()`.
    pub fn from_poses(poses: Vec<PoseMatrix>) -> Self {
        Trajectory { frames: (0..poses.len()).collect(), poses, timestamps: None }
    }

    /// Poses of the given frames, sorted by frame here. Fails on a repeated
    /// frame, a length mismatch or a non-finite entry.
    pub fn new(frames: Vec<usize>, poses: Vec<PoseMatrix>) -> Result<Self, EvalError> {
        if frames.len() != poses.len() {
            return Err(EvalError::Invalid(format!("{} frame indices for {} poses", frames.len(), poses.len())));
        }
        if let Some(f) = poses.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
            return Err(EvalError::Invalid(format!("pose of frame {} is not finite", frames[f])));
        }
        let mut pairs: Vec<(usize, PoseMatrix)> = frames.into_iter().zip(poses).collect();
        pairs.sort_by_key(|p| p.0);
        if let Some(w) = pairs.windows(2).find(|w| w[0].0 == w[1].0) {
            return Err(EvalError::Invalid(format!("frame {} appears twice", w[0].0)));
        }
        let (frames, poses) = pairs.into_iter().unzip();
        Ok(Trajectory { frames, poses, timestamps: None })
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// True when there is no pose.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Frame indices, ascending.
    pub fn frames(&self) -> &[usize] {
        &self.frames
    }

    /// Poses `T_wc`, in the order of [`Trajectory::frames`].
    pub fn poses(&self) -> &[PoseMatrix] {
        &self.poses
    }

    /// Mutable poses (same order); frames stay as they are.
    pub fn poses_mut(&mut self) -> &mut [PoseMatrix] {
        &mut self.poses
    }

    /// Timestamps in seconds, for trajectories read from TUM files.
    pub fn timestamps(&self) -> Option<&[f64]> {
        self.timestamps.as_deref()
    }

    /// Position of `frame` in [`Trajectory::frames`].
    pub fn index_of(&self, frame: usize) -> Option<usize> {
        self.frames.binary_search(&frame).ok()
    }

    /// Pose of `frame`, if present.
    pub fn get(&self, frame: usize) -> Option<&PoseMatrix> {
        self.index_of(frame).map(|i| &self.poses[i])
    }

    /// Camera centres in world coordinates (metres), in frame order.
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.poses.iter().map(|p| p.fixed_view::<3, 1>(0, 3).into_owned()).collect()
    }

    /// True when the frames are exactly `0..len()`.
    pub fn is_dense_from_zero(&self) -> bool {
        self.frames.iter().enumerate().all(|(i, &f)| i == f)
    }
}

/// A malformed line: 1-based line number and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong.
    pub msg: String,
}

impl std::fmt::Display for ParseError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {}: {}", self.line, self.msg)
    }
}

/// The numbers of every non-blank, non-comment line, with 1-based line numbers.
fn numeric_lines(text: &str) -> Result<Vec<(usize, Vec<f64>)>, ParseError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut nums = Vec::with_capacity(13);
        for tok in line.split(|c: char| c.is_whitespace() || c == ',').filter(|t| !t.is_empty()) {
            let v: f64 = tok.parse().map_err(|_| ParseError { line: i + 1, msg: format!("'{tok}' is not a number") })?;
            if !v.is_finite() {
                return Err(ParseError { line: i + 1, msg: format!("'{tok}' is not finite") });
            }
            nums.push(v);
        }
        out.push((i + 1, nums));
    }
    Ok(out)
}

/// Builds `[R|t]` from 12 row-major numbers.
fn pose_from_12(v: &[f64]) -> PoseMatrix {
    let mut p = PoseMatrix::identity();
    for r in 0..3 {
        for c in 0..4 {
            p[(r, c)] = v[r * 4 + c];
        }
    }
    p
}

/// Parses KITTI pose text (12 or 13 numbers a line, see the module docs).
pub fn parse_kitti(text: &str) -> Result<Trajectory, ParseError> {
    let lines = numeric_lines(text)?;
    let mut frames = Vec::with_capacity(lines.len());
    let mut poses = Vec::with_capacity(lines.len());
    let mut first_line_of: HashMap<usize, usize> = HashMap::new();
    let mut with_index: Option<(bool, usize)> = None;
    for (k, (line, nums)) in lines.iter().enumerate() {
        let line = *line;
        let idx = match nums.len() {
            12 => false,
            13 => true,
            n => {
                let hint = if n == 8 { " (a TUM line? use --format tum)" } else { "" };
                return Err(ParseError { line, msg: format!("expected 12 or 13 numbers, found {n}{hint}") });
            }
        };
        match with_index {
            None => with_index = Some((idx, line)),
            Some((w, first)) if w != idx => {
                return Err(ParseError {
                    line,
                    msg: format!(
                        "{} numbers, but line {first} has {} (a file is either all 12 or all 13)",
                        nums.len(),
                        if w { 13 } else { 12 }
                    ),
                })
            }
            Some(_) => {}
        }
        let frame = if idx {
            let f = nums[0];
            if f < 0.0 || f.fract() != 0.0 || f > 1e15 {
                return Err(ParseError { line, msg: format!("frame index {f} is not a non-negative integer") });
            }
            f as usize
        } else {
            k
        };
        if let Some(prev) = first_line_of.insert(frame, line) {
            return Err(ParseError { line, msg: format!("frame {frame} appears twice (first on line {prev})") });
        }
        frames.push(frame);
        poses.push(pose_from_12(&nums[usize::from(idx)..]));
    }
    Ok(Trajectory::new(frames, poses).expect("frames checked unique and poses finite"))
}

/// Parses TUM pose text (`timestamp tx ty tz qx qy qz qw`); frames are numbered
/// in file order and must have increasing timestamps.
pub fn parse_tum(text: &str) -> Result<Trajectory, ParseError> {
    let lines = numeric_lines(text)?;
    let mut poses = Vec::with_capacity(lines.len());
    let mut stamps: Vec<f64> = Vec::with_capacity(lines.len());
    for (line, v) in &lines {
        let line = *line;
        if v.len() != 8 {
            return Err(ParseError { line, msg: format!("expected 8 numbers (t tx ty tz qx qy qz qw), found {}", v.len()) });
        }
        if let Some(&last) = stamps.last() {
            if v[0] <= last {
                return Err(ParseError { line, msg: format!("timestamp {} does not increase (previous {last})", v[0]) });
            }
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        let length = q.norm();
        if length < 1e-9 {
            return Err(ParseError { line, msg: "quaternion has zero length".into() });
        }
        if !length.is_finite() {
            return Err(ParseError { line, msg: "quaternion's length overflows".into() });
        }
        let r = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
        let mut p = PoseMatrix::identity();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
        p.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::new(v[1], v[2], v[3]));
        poses.push(p);
        stamps.push(v[0]);
    }
    let mut t = Trajectory::from_poses(poses);
    t.timestamps = Some(stamps);
    Ok(t)
}

/// Reads `path` as text, naming the file in the error.
fn read_text(path: &Path) -> Result<String, EvalError> {
    std::fs::read_to_string(path).map_err(|e| EvalError::file(path, format!("cannot read: {e}")))
}

/// Reads a KITTI pose file (12 or 13 numbers a line).
pub fn read_kitti(path: &Path) -> Result<Trajectory, EvalError> {
    parse_kitti(&read_text(path)?).map_err(|e| EvalError::file(path, e))
}

/// Reads a TUM pose file.
pub fn read_tum(path: &Path) -> Result<Trajectory, EvalError> {
    parse_tum(&read_text(path)?).map_err(|e| EvalError::file(path, e))
}

/// Gives every pose of `est` the frame index of the `gt` pose nearest in time,
/// which must be within `max_dt_s` seconds; both must carry timestamps.
pub fn associate_by_timestamp(gt: &Trajectory, est: &Trajectory, max_dt_s: f64) -> Result<Trajectory, EvalError> {
    let (Some(tg), Some(te)) = (gt.timestamps(), est.timestamps()) else {
        return Err(EvalError::Invalid("timestamp association needs two TUM trajectories".into()));
    };
    let mut frames = Vec::with_capacity(te.len());
    for (k, &t) in te.iter().enumerate() {
        let j = tg.partition_point(|&g| g < t);
        let best = [j.checked_sub(1), (j < tg.len()).then_some(j)]
            .into_iter()
            .flatten()
            .min_by(|&a, &b| (tg[a] - t).abs().total_cmp(&(tg[b] - t).abs()));
        match best {
            Some(b) if (tg[b] - t).abs() <= max_dt_s => frames.push(gt.frames()[b]),
            _ => {
                return Err(EvalError::Invalid(format!(
                    "estimated pose {} (t = {t} s) has no ground-truth pose within {max_dt_s} s",
                    k + 1
                )))
            }
        }
    }
    let mut out = Trajectory::new(frames, est.poses().to_vec())?;
    out.timestamps = None;
    Ok(out)
}

/// A number in the shortest form that reads back exactly.
fn num(out: &mut String, v: f64) {
    let a = v.abs();
    if v == 0.0 || (1e-4..1e7).contains(&a) {
        let _ = write!(out, "{v}");
    } else {
        let _ = write!(out, "{v:e}");
    }
}

/// KITTI text with every number in its shortest exact form: 12 numbers a
/// line, or 13 (leading frame index) when `with_index`. A test fixture: the
/// pose files `dpvo run` and `dpvo-fw` write are the core's `KittiLine`s.
#[cfg(test)]
pub fn to_kitti_string(traj: &Trajectory, with_index: bool) -> String {
    let mut s = String::with_capacity(traj.len() * 200);
    for (f, p) in traj.frames().iter().zip(traj.poses()) {
        if with_index {
            let _ = write!(s, "{f} ");
        }
        for r in 0..3 {
            for c in 0..4 {
                num(&mut s, p[(r, c)]);
                s.push(if r == 2 && c == 3 { '\n' } else { ' ' });
            }
        }
    }
    s
}

/// TUM text, one line per pose with the given timestamps (seconds).
pub fn to_tum_string(traj: &Trajectory, timestamps: &[f64]) -> anyhow::Result<String> {
    anyhow::ensure!(timestamps.len() == traj.len(), "{} timestamps for {} poses", timestamps.len(), traj.len());
    let mut s = String::with_capacity(traj.len() * 120);
    for (t, p) in timestamps.iter().zip(traj.poses()) {
        let m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into_owned();
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
        let q = if q.w < 0.0 { -q.into_inner() } else { q.into_inner() };
        let _ = write!(s, "{t:.6}");
        for v in [p[(0, 3)], p[(1, 3)], p[(2, 3)], q.i, q.j, q.k, q.w] {
            s.push(' ');
            num(&mut s, v);
        }
        s.push('\n');
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    const LINE: &str = "1 0 0 0.5 0 1 0 -0.25 0 0 1 2\n";

    #[test]
    fn reads_12_and_13_numbers() {
        let t = parse_kitti(&format!("{LINE}\n{LINE}")).unwrap();
        assert_eq!(t.frames(), &[0, 1]);
        assert_eq!(t.poses()[1][(1, 3)], -0.25);
        assert_eq!(t.poses()[1][(3, 3)], 1.0);
        let t = parse_kitti(&format!("7 {LINE}3 {LINE}")).unwrap();
        assert_eq!(t.frames(), &[3, 7]);
        assert!(!t.is_dense_from_zero());
    }

    #[test]
    fn names_the_bad_line() {
        let e = parse_kitti(&format!("{LINE}1 2 3 4 5 6 7 8 9 10 11\n")).unwrap_err();
        assert_eq!(e.to_string(), "line 2: expected 12 or 13 numbers, found 11");
        let e = parse_kitti(&LINE.replace("0.5", "NaN")).unwrap_err();
        assert_eq!(e.line, 1);
        assert!(e.msg.contains("not finite"), "{e}");
        let e = parse_kitti(&LINE.replace("0.5", "x1")).unwrap_err();
        assert!(e.msg.contains("'x1' is not a number"), "{e}");
        let e = parse_kitti(&format!("4 {LINE}4 {LINE}")).unwrap_err();
        assert!(e.msg.contains("frame 4 appears twice"), "{e}");
        let e = parse_kitti(&format!("{LINE}4 {LINE}")).unwrap_err();
        assert_eq!(e.line, 2);
        let e = parse_kitti(&format!("2.5 {LINE}")).unwrap_err();
        assert!(e.msg.contains("not a non-negative integer"), "{e}");
    }

    #[test]
    fn kitti_and_tum_round_trip() {
        let r = Rotation3::from_euler_angles(0.1, -0.4, 1.2);
        let mut p = PoseMatrix::identity();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
        p[(0, 3)] = 1.5e-7;
        p[(2, 3)] = -123.456;
        let t = Trajectory::new(vec![5, 2], vec![p, PoseMatrix::identity()]).unwrap();
        assert_eq!(parse_kitti(&to_kitti_string(&t, true)).unwrap(), t);
        let dense = Trajectory::from_poses(t.poses().to_vec());
        assert_eq!(parse_kitti(&to_kitti_string(&dense, false)).unwrap(), dense);
        let tum = parse_tum(&to_tum_string(&dense, &[0.0, 0.1]).unwrap()).unwrap();
        assert_eq!(tum.timestamps(), Some(&[0.0, 0.1][..]));
        for (a, b) in tum.poses().iter().zip(dense.poses()) {
            assert!((a - b).abs().max() < 1e-12);
        }
    }

    /// A TUM quaternion whose length overflows (components near 1e200) gave
    /// a rotation block of zeros; it is refused, naming the line.
    #[test]
    fn tum_quaternions_must_have_a_finite_length() {
        let e = parse_tum("0.0 0 0 0 0 0 0 1\n0.1 0 0 0 1e200 0 0 1e200\n").unwrap_err();
        assert_eq!(e.line, 2);
        assert!(e.msg.contains("overflows"), "{}", e.msg);
        let t = parse_tum("0.0 0 0 0 0 0 0 1e150\n").unwrap();
        assert_eq!(t.poses()[0], PoseMatrix::identity());
    }

    #[test]
    fn tum_association_picks_nearest_stamp() {
        let gt = parse_tum("0.0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n0.2 2 0 0 0 0 0 1\n").unwrap();
        let est = parse_tum("0.101 5 0 0 0 0 0 1\n0.199 6 0 0 0 0 0 1\n").unwrap();
        let a = associate_by_timestamp(&gt, &est, 0.02).unwrap();
        assert_eq!(a.frames(), &[1, 2]);
        assert!(associate_by_timestamp(&gt, &parse_tum("0.5 0 0 0 0 0 0 1").unwrap(), 0.02).is_err());
        assert!(parse_tum("0.1 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 1\n").is_err());
    }
}
