//! `dpvo synth`: render a synthetic sequence with exact ground truth in KITTI layout
//! (docs/design.md §6–§7).

use std::path::PathBuf;

use crate::cli_error::{CliError, CliResult};
use crate::datasets::synth::{write_sequence, SceneKind, SynthConfig};

/// Arguments of `dpvo synth`.
#[derive(Debug, Clone, clap::Args)]
#[command(long_about = "Render a synthetic monocular sequence with exact ground-truth depth and poses, \
in KITTI odometry layout:\n  \
DIR/sequences/NN/image_2/%06d.png   8-bit RGB frames\n  \
DIR/sequences/NN/depth/%06d.png     16-bit depth along the optical axis, metres x 256, 0 = none (sky)\n  \
DIR/sequences/NN/calib.txt          P0:..P3: = K [I|0] (KITTI field of view), Tr:\n  \
DIR/sequences/NN/times.txt          10 Hz timestamps, seconds\n  \
DIR/poses/NN.txt                    camera-to-world [R|t] per frame, first = identity\n\n\
Scenes: `urban` (street canyon in daylight: road markings, facades with windows, parked cars, \
trees, sky; --movers adds independently moving cars) and `tunnel` (mine drift with turns, \
junctions and slopes, lit only by a head lamp on the camera; haze, sensor noise, exposure \
changes, dark stretches). The same arguments give byte-identical files.")]
pub struct SynthArgs {
    /// Scene family.
    #[arg(long, value_enum)]
    pub scene: SceneKind,
    /// Number of frames to render (10 frames per second of motion).
    #[arg(long)]
    pub frames: usize,
    /// Random seed: scene layout, trajectory, lighting and noise all follow from it.
    #[arg(long)]
    pub seed: u64,
    /// Image size in pixels, WIDTHxHEIGHT (the default is the `tiny` preset).
    #[arg(long, default_value = "192x64", value_parser = parse_size)]
    pub size: (u32, u32),
    /// Dataset root to write (created if missing; an existing sequence is overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// Sequence name under DIR/sequences/ (KITTI style: two digits).
    #[arg(long, default_value = "00")]
    pub sequence: String,
    /// Independently moving cars (urban only); their depth is exact too.
    #[arg(long, default_value_t = 0)]
    pub movers: usize,
    /// Add sudden jolts (bumps, hand shake) to the smooth camera motion.
    #[arg(long)]
    pub abrupt: bool,
}

/// Parses `WIDTHxHEIGHT` (8 to 4096 pixels each).
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("expected WIDTHxHEIGHT, e.g. 192x64, got {s:?}"))?;
    let parse = |v: &str| -> Result<u32, String> {
        let n: u32 = v.trim().parse().map_err(|_| format!("not a pixel count: {v:?} in {s:?}"))?;
        if (8..=4096).contains(&n) {
            Ok(n)
        } else {
            Err(format!("{n} pixels is out of range 8..=4096 in {s:?}"))
        }
    };
    Ok((parse(w)?, parse(h)?))
}

/// Runs `dpvo synth`.
pub fn run(args: &SynthArgs) -> CliResult {
    if args.frames == 0 {
        return Err(CliError::usage("--frames must be at least 1"));
    }
    if args.sequence.is_empty() || !args.sequence.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
        return Err(CliError::usage(format!("--sequence {:?}: expected a name like 00 (letters, digits, '_' or '-')", args.sequence)));
    }
    if args.movers > 0 && args.scene != SceneKind::Urban {
        return Err(CliError::usage("--movers applies to --scene urban only"));
    }
    if args.out.exists() && !args.out.is_dir() {
        return Err(CliError::input(&args.out, "exists and is not a directory"));
    }
    let cfg = SynthConfig {
        scene: args.scene,
        frames: args.frames,
        seed: args.seed,
        width: args.size.0,
        height: args.size.1,
        movers: args.movers,
        abrupt: args.abrupt,
    };
    let summary = write_sequence(&cfg, &args.out, &args.sequence, true).map_err(|e| CliError::input(&args.out, format!("{e:#}")))?;
    eprintln!(
        "dpvo synth: wrote {} {} frames ({}x{}, seed {}) to {} in {:.2} s ({:.1} frames/s)",
        summary.frames,
        cfg.scene.name(),
        cfg.width,
        cfg.height,
        cfg.seed,
        summary.sequence_dir.display(),
        summary.seconds,
        summary.frames as f64 / summary.seconds.max(1e-9)
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_and_reject() {
        assert_eq!(parse_size("192x64"), Ok((192, 64)));
        assert_eq!(parse_size("416X128"), Ok((416, 128)));
        assert!(parse_size("192").is_err());
        assert!(parse_size("0x64").is_err());
        assert!(parse_size("axb").is_err());
    }
}
