//! `dpvo-fw`: the edge device around the core, simulated on a host.
//!
//! `dpvo-fw run --flash model.dpvo --data DIR --sequence NN --out OUT
//! [--arena-bytes N] [--flip-bit K] [--drop-frames P] [--fps F] [--seed S]
//! [--frames K] [--json]` — see the crate docs of `dpvo_firmware_sim`.
//!
//! Exit codes: 0 success, 2 bad input or usage (the message names the file
//! and the problem), 1 internal failure. `--json` prints exactly one JSON
//! object on stdout; everything human goes to stderr.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use dpvo_firmware_sim::{alloc_guard, run, DeviceRunArgs};

#[global_allocator]
static ALLOC: alloc_guard::CountingAlloc = alloc_guard::CountingAlloc;

#[derive(Debug, Parser)]
#[command(
    name = "dpvo-fw",
    version,
    about = "The dpvo edge device, simulated: flash image, one static arena, frame feed, no-alloc proof, timing, faults"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Boot from a flash image and run a KITTI-layout sequence through the core.
    Run(DeviceRunArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // Help and version go to stdout with exit 0; usage errors are exit 2.
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprint!("dpvo-fw: {e}");
            return ExitCode::from(2);
        }
    };
    let result = match cli.cmd {
        Cmd::Run(args) => run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dpvo-fw: {e}");
            ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(1))
        }
    }
}
