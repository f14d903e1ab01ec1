//! Learning from raw video: the Burn networks ([`model`]), view synthesis
//! ([`warp`]), the paper's losses ([`loss`]), the Burn ops written for
//! speed ([`flex_ops`]) and the training loop ([`train`]).

pub mod flex_ops;
pub mod loss;
pub mod model;
pub mod train;
pub mod warp;
