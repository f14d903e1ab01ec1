//! Rigid motions and the trajectory integrator.

pub mod odometry;
pub mod se3;
