//! `dpvo flags`: read or change the pipeline flags in a flash image's header
//! (DESIGN.md §4) without re-exporting, for images whose training run is not
//! at hand (the shipped model's, say). The flags change what the core does
//! around the networks, never the weights: the CRC is recomputed and every
//! other byte stays as it was.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use dpvo_core::flash_image::{FLAG_POSE_MIRROR_AVERAGE, FLAG_POSE_PHOTOMETRIC_REFINE};
use dpvo_core::flash_writer::set_flags;
use dpvo_core::FlashImage;
use serde_json::json;

use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};
use crate::flash_file::FlashBytes;

/// A flag's new state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Switch {
    /// Set the flag.
    On,
    /// Clear the flag.
    Off,
}

/// `dpvo flags`.
#[derive(Debug, Clone, Args)]
pub struct FlagsArgs {
    /// The flash image to read.
    #[arg(long)]
    pub flash: PathBuf,
    /// Where to write the image with the changed flags (may be `--flash`
    /// itself; written to a temporary file, then renamed). Without it the
    /// flags are only printed.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// PoseNet on each snippet and on its mirror image, motions averaged
    /// (removes yaw, roll and sideways bias; twice PoseNet's time).
    #[arg(long, value_enum)]
    pub mirror_average: Option<Switch>,
    /// Each frame-to-frame motion refined by direct photometric alignment on
    /// DepthNet's depth, with the image's intrinsics (see `dpvo_core::pose::photometric_align`).
    #[arg(long, value_enum)]
    pub photometric_refine: Option<Switch>,
    /// Print the flags as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

fn apply(flags: u16, bit: u16, switch: Option<Switch>) -> u16 {
    match switch {
        Some(Switch::On) => flags | bit,
        Some(Switch::Off) => flags & !bit,
        None => flags,
    }
}

/// Runs `dpvo flags`.
pub fn run(args: &FlagsArgs) -> CliResult {
    let flash = FlashBytes::read(&args.flash)?;
    let image = FlashImage::new_checked(flash.bytes()).map_err(|e| CliError::input(&args.flash, format!("flash image refused: {e}")))?;
    let old = image.flags();
    let mut new = apply(old, FLAG_POSE_MIRROR_AVERAGE, args.mirror_average);
    new = apply(new, FLAG_POSE_PHOTOMETRIC_REFINE, args.photometric_refine);
    let changes = new != old;
    if changes && args.out.is_none() {
        return Err(CliError::usage("--mirror-average / --photometric-refine change the image: give --out"));
    }
    if let Some(out) = &args.out {
        let mut bytes = flash.bytes().to_vec();
        set_flags(&mut bytes, new).map_err(|e| CliError::input(&args.flash, format!("cannot set the flags: {e}")))?;
        write_atomic(out, &bytes)?;
    }
    let report = json!({
        "flash": args.flash.display().to_string(),
        "out": args.out.as_ref().map(|p| p.display().to_string()),
        "mirror_average": new & FLAG_POSE_MIRROR_AVERAGE != 0,
        "photometric_refine": new & FLAG_POSE_PHOTOMETRIC_REFINE != 0,
        "flags_before": old,
        "flags": new,
    });
    if args.json {
        println!("{report}");
    } else {
        eprintln!(
            "dpvo flags: {}: mirror_average {}, photometric_refine {}{}",
            args.out.as_ref().unwrap_or(&args.flash).display(),
            new & FLAG_POSE_MIRROR_AVERAGE != 0,
            new & FLAG_POSE_PHOTOMETRIC_REFINE != 0,
            if changes { format!(" (was {old:#06x}, now {new:#06x})") } else { String::new() }
        );
    }
    Ok(())
}
