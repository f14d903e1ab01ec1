//! The two networks on the edge and what they share.

pub(crate) mod de_module;
pub mod depth_net;
pub(crate) mod executor;
pub mod frame;
pub mod parallel;
pub mod pose_net;
