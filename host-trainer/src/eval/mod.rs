//! Evaluation that reproduces the community's tools (docs/design.md §8).
//!
//! - [`odometry`]: the KITTI segment metric (t_err %, r_err °/100 m), ATE and RPE,
//!   with the alignment modes of the kitti-odom-eval tool;
//! - [`depth`]: the monodepth-style depth metrics and 16-bit PNG depth files;
//! - [`plot`]: trajectory and error plots and a colour-mapped depth preview;
//! - [`scale_drift`]: the estimate's scale along the path, its drift per 100 m
//!   and its spread;
//! - [`poses_io`]: KITTI (12/13 numbers) and TUM pose files;
//! - [`align`]: Umeyama similarity / rigid alignment of point sets;
//! - [`cli`]: `dpvo eval odometry|depth`.
//!
//! Library entry points: [`odometry::evaluate_odometry`], [`depth::depth_metrics`],
//! [`depth::evaluate_depth_dirs`], [`plot::write_depth_preview`].

use std::path::{Path, PathBuf};

pub mod align;
pub mod cli;
pub mod depth;
pub mod odometry;
pub mod plot;
pub mod poses_io;
pub mod scale_drift;

pub use depth::{depth_metrics, evaluate_depth_dirs, DepthMetrics, DepthOptions, DepthReport};
pub use odometry::{evaluate_odometry, AlignMode, OdometryOptions, OdometryReport};
pub use poses_io::{PoseMatrix, Trajectory};

/// Why an evaluation could not be done.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// An input file is missing, unreadable or malformed; the message says where.
    #[error("{}: {msg}", path.display())]
    File {
        /// The file at fault.
        path: PathBuf,
        /// What is wrong with it (for text files it starts with `line N:`).
        msg: String,
    },
    /// The inputs are well-formed but cannot be evaluated together (more
    /// estimated poses than ground truth, no segment long enough, ...).
    #[error("{0}")]
    Invalid(String),
    /// Anything else (writing outputs): an internal failure.
    #[error(transparent)]
    Internal(#[from] anyhow::Error),
}

impl EvalError {
    /// An error about `path`.
    pub fn file(path: &Path, msg: impl std::fmt::Display) -> Self {
        EvalError::File { path: path.to_path_buf(), msg: msg.to_string() }
    }
}
