//! Trains the bit-accuracy suite's golden run afresh and writes it to
//! `tests/fixtures/trained-3-steps` (or the directory given): its
//! `config.json` and `checkpoint.bin`. Run it after a change to the networks'
//! parameters or the checkpoint format, then commit both files.
//!
//! `cargo run -p dpvo-tests --example trained_fixture [-- DIR]`

use std::path::PathBuf;

use dpvo_tests::trained_fixture::{golden_run_dir, write_golden_run, GOLDEN_SEED, GOLDEN_STEPS};

fn main() {
    let dir = std::env::args_os().nth(1).map(PathBuf::from).unwrap_or_else(golden_run_dir);
    write_golden_run(&dir);
    println!("{}: {GOLDEN_STEPS} steps, seed {GOLDEN_SEED}, written", dir.display());
}
