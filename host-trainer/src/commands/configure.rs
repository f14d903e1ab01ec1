//! `dpvo configure`: read or change a flash image's deployment settings, the
//! header fields that say what the core does around the networks
//! (docs/design.md §4): the pipeline flags and the camera intrinsics. For an image whose
//! training run is not at hand (the shipped model's), or for the same weights
//! on another camera. The weights are never touched: every other byte stays
//! as it was, and the CRC is recomputed.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use dpvo_core::flash_image::{FLAG_POSE_MIRROR_AVERAGE, FLAG_POSE_PHOTOMETRIC_REFINE};
use dpvo_core::flash_writer::{set_flags, set_intrinsics};
use dpvo_core::Intrinsics;
use serde_json::json;

use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};
use crate::commands::export::{parse_intrinsics, sequence_intrinsics};
use crate::deploy::flash_file::FlashBytes;

/// A flag's new state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Switch {
    /// Set the flag.
    On,
    /// Clear the flag.
    Off,
}

/// `dpvo configure`.
#[derive(Debug, Clone, Args)]
pub struct ConfigureArgs {
    /// The flash image to read.
    #[arg(long)]
    pub flash: PathBuf,
    /// Where to write the changed image (may be `--flash` itself: written to
    /// a temporary file, then renamed). Without it the settings are only printed.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// PoseNet on each snippet and on its mirror image, motions averaged:
    /// removes yaw, roll and sideways bias at twice PoseNet's time.
    #[arg(long, value_enum)]
    pub mirror_average: Option<Switch>,
    /// Each frame-to-frame motion refined by direct photometric alignment on
    /// DepthNet's depth with the image's intrinsics
    /// (`dpvo_core::pose::photometric_align`). Needs the intrinsics of the
    /// camera that runs it (--intrinsics or --camera-of).
    #[arg(long, value_enum)]
    pub photometric_refine: Option<Switch>,
    /// New intrinsics at network resolution, continuous pixel coordinates
    /// (top-left pixel centre at 0.5, 0.5): fx,fy,cx,cy.
    #[arg(long, conflicts_with = "camera_of")]
    pub intrinsics: Option<String>,
    /// New intrinsics from the calibration of a KITTI-layout sequence,
    /// `DIR/sequences/NN` given as `DIR,NN`, scaled to the network size the
    /// way `dpvo run` resizes its frames.
    #[arg(long, value_name = "DIR,NN")]
    pub camera_of: Option<String>,
    /// Print the settings as one JSON object on stdout.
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

/// Runs `dpvo configure`.
pub fn run(args: &ConfigureArgs) -> CliResult {
    let flash = FlashBytes::read(&args.flash)?;
    let image = flash.image(&args.flash)?;
    let old = image.flags();
    let flags = apply(apply(old, FLAG_POSE_MIRROR_AVERAGE, args.mirror_average), FLAG_POSE_PHOTOMETRIC_REFINE, args.photometric_refine);
    let intrinsics = match (&args.intrinsics, &args.camera_of) {
        (Some(k), _) => parse_intrinsics(k)?,
        (None, Some(c)) => {
            let (dir, seq) = c.rsplit_once(',').ok_or_else(|| CliError::usage(format!("--camera-of {c:?}: expected DIR,NN")))?;
            let r = sequence_intrinsics(std::path::Path::new(dir), seq, image.spec())?;
            Intrinsics { fx: r.fx, fy: r.fy, cx: r.cx, cy: r.cy }
        }
        (None, None) => image.intrinsics(),
    };
    let changes = flags != old || intrinsics != image.intrinsics();
    if changes && args.out.is_none() {
        return Err(CliError::usage("these options change the image: give --out"));
    }
    if let Some(out) = &args.out {
        let mut bytes = flash.bytes().to_vec();
        set_flags(&mut bytes, flags).map_err(|e| CliError::input(&args.flash, format!("cannot set the flags: {e}")))?;
        set_intrinsics(&mut bytes, intrinsics).map_err(|e| CliError::input(&args.flash, format!("cannot set the intrinsics: {e}")))?;
        write_atomic(out, &bytes)?;
    }
    let Intrinsics { fx, fy, cx, cy } = intrinsics;
    let report = json!({
        "flash": args.flash.display().to_string(),
        "out": args.out.as_ref().map(|p| p.display().to_string()),
        "changed": changes,
        "mirror_average": flags & FLAG_POSE_MIRROR_AVERAGE != 0,
        "photometric_refine": flags & FLAG_POSE_PHOTOMETRIC_REFINE != 0,
        "intrinsics": { "fx": fx, "fy": fy, "cx": cx, "cy": cy },
    });
    if args.json {
        println!("{report}");
    } else {
        eprintln!(
            "dpvo configure: {}: mirror_average {}, photometric_refine {}, intrinsics fx {fx} fy {fy} cx {cx} cy {cy}{}",
            args.out.as_ref().unwrap_or(&args.flash).display(),
            flags & FLAG_POSE_MIRROR_AVERAGE != 0,
            flags & FLAG_POSE_PHOTOMETRIC_REFINE != 0,
            if changes { " (changed)" } else { "" }
        );
    }
    Ok(())
}
