//! `dpvo`: the host-side command line (docs/design.md §7).
//!
//! Exit codes: 0 success, 2 bad input or usage (the message names the file and
//! what is wrong), 1 internal failure. `--json` prints exactly one JSON object on
//! stdout; progress goes to stderr.

use clap::{Parser, Subcommand};
use dpvo_trainer::cli_error::CliResult;
use dpvo_trainer::commands::{average, bench, check, configure, export, run, synth};
use dpvo_trainer::eval;
use dpvo_trainer::learn::train;

/// dpvo: unsupervised monocular visual odometry and depth (Almalioglu et al., 2020).
#[derive(Debug, Parser)]
#[command(name = "dpvo", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Render a synthetic tunnel or urban sequence with exact depth and poses, in KITTI layout.
    Synth(synth::SynthArgs),
    /// Evaluate trajectories (KITTI odometry metrics) or depth maps against ground truth.
    #[command(subcommand)]
    Eval(eval::cli::EvalCommand),
    /// Train DepthNet and PoseNet without labels on KITTI-layout sequences (resumable).
    Train(train::TrainArgs),
    /// Average the weights of a run's kept checkpoints (--keep-checkpoints) into a new run directory.
    Average(average::AverageArgs),
    /// Fold batch norm, quantise to f16 and write a run as a flash image for the edge core.
    Export(export::ExportArgs),
    /// Print or change a flash image's deployment settings (mirror-averaged pose, photometric refinement, camera intrinsics); the weights stay as they are.
    Configure(configure::ConfigureArgs),
    /// Run a sequence through the core (the device's code): poses, depth, plots, figures.
    Run(run::RunArgs),
    /// Check a flash image against its run: core (reference and optimized kernels), tract and Burn, with the bounds of docs/design.md §5.
    Check(check::CheckArgs),
    /// Time the core (optimized and reference kernels) against tract and this CPU's FMA peak, at a preset.
    Bench(bench::BenchArgs),
    /// Time one training step of `dpvo train` by phase (the counterpart of bench/train_step_torch.py).
    BenchTrain(bench::train_step::TrainBenchArgs),
}

fn main() {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // clap prints help/version with exit 0 and usage errors with exit 2.
            e.exit();
        }
    };
    let result: CliResult = match cli.command {
        Command::Synth(args) => synth::run(&args),
        Command::Eval(cmd) => eval::cli::run(&cmd),
        Command::Train(args) => train::run(&args),
        Command::Average(args) => average::run(&args),
        Command::Export(args) => export::run(&args),
        Command::Configure(args) => configure::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Check(args) => check::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::BenchTrain(args) => bench::train_step::run(&args),
    };
    if let Err(e) = result {
        eprintln!("dpvo: error: {e:#}");
        std::process::exit(e.exit_code());
    }
}
