//! Rigid motions and the trajectory integrator.

pub mod odometry;
pub mod photometric_align;
pub mod se3;
