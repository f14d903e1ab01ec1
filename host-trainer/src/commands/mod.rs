//! The `dpvo` commands (`main.rs` parses the command line and calls `run`
//! of one of these; `dpvo train` is [`crate::learn::train`]'s and `dpvo
//! eval` is [`crate::eval`]'s).

pub mod average;
pub mod bench;
pub mod check;
pub mod configure;
pub mod export;
pub mod layer_check;
pub mod run;
pub mod synth;
