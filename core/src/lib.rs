//! dpvo-core: everything an edge computer needs to turn camera frames into
//! depth maps and a trajectory, with no operating system and no heap.
//!
//! - [`spec`]: the network spec and presets (docs/design.md §3);
//! - [`graph`]: the layer programs built from a spec (shapes, parameters, FLOPs);
//! - [`arena`]: the liveness-based arena plan;
//! - [`flash_image`] / [`flash_writer`]: the weight blob (docs/design.md §4);
//! - [`kernels`]: fp16 kernels with the numerics contract (docs/design.md §5);
//! - [`nets`]: DepthNet and PoseNet, `new` (validate + plan once) then `run`;
//! - [`pose`]: SE(3) helpers and pose integration.
//!
//! Nothing reachable from the public API panics on bad input: every fallible
//! function returns [`Error`].

#![no_std]
#![deny(missing_docs)]
#![deny(unsafe_code)]

#[cfg(target_endian = "big")]
compile_error!("dpvo-core reads flash images zero-copy and needs a little-endian target");

pub mod arena;
pub mod error;
pub mod flash_image;
pub mod flash_writer;
pub mod graph;
pub mod kernels;
pub mod nets;
pub mod output_format;
pub mod pipeline;
pub mod pose;
pub mod resize;
pub mod spec;

pub use error::{Error, Result};
pub use flash_image::{FlashImage, Intrinsics};
pub use graph::{Net, Program};
pub use nets::depth_net::DepthNet;
pub use nets::frame::Frame;
pub use nets::pose_net::{Motion, PoseNet, PoseOutput};
pub use pipeline::VoPipeline;
pub use spec::{NetSpec, Preset};
