//! Links the flash image and the frames into the firmware and sizes its
//! statics from the image, so that the device does no planning of its own
//! beyond the core's checks at boot.
//!
//! - `DPVO_M7_FLASH`: the flash image (default `models/tiny.dpvo`);
//! - `DPVO_M7_DATA`, `DPVO_M7_SEQUENCE`: a KITTI-layout sequence
//!   (`DATA/sequences/NN/image_2/%06d.png`), required;
//! - `DPVO_M7_FRAMES`: how many of its frames (default 3);
//! - `DPVO_M7_FLIP_BIT`: fault injection, as `dpvo-fw --flip-bit`: bit K of
//!   the linked image (byte K/8, bit K%8) is flipped after its sizes are read,
//!   so that the device's boot check has to refuse it.
//!
//! The frames are decoded and resized to the network's resolution by
//! `dpvo-fw`'s feed, the conversion `dpvo run` uses, so the firmware sees the
//! bytes the host sees.

use std::path::{Path, PathBuf};

use dpvo_core::pipeline::VoPipeline;
use dpvo_core::FlashImage;

fn main() {
    for v in ["DPVO_M7_FLASH", "DPVO_M7_DATA", "DPVO_M7_SEQUENCE", "DPVO_M7_FRAMES", "DPVO_M7_FLIP_BIT"] {
        println!("cargo:rerun-if-env-changed={v}");
    }
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    println!("cargo:rustc-link-search={}", manifest.display());
    println!("cargo:rerun-if-changed=memory.x");

    let flash_path = std::env::var("DPVO_M7_FLASH").map(PathBuf::from).unwrap_or_else(|_| manifest.join("../../models/tiny.dpvo"));
    println!("cargo:rerun-if-changed={}", flash_path.display());
    let flash = std::fs::read(&flash_path).unwrap_or_else(|e| fail(&flash_path, &format!("cannot read the flash image: {e}")));
    let image = FlashImage::new_checked(&flash).unwrap_or_else(|e| fail(&flash_path, &format!("not a valid flash image: {e}")));
    let spec = *image.spec();
    let arena = VoPipeline::arena_layout(&image).total();

    let Ok(data) = std::env::var("DPVO_M7_DATA").map(PathBuf::from) else {
        fail(Path::new("DPVO_M7_DATA"), "set it to a KITTI-layout dataset root (and DPVO_M7_SEQUENCE to its sequence)")
    };
    let sequence = std::env::var("DPVO_M7_SEQUENCE").unwrap_or_else(|_| "00".into());
    let count: usize = match std::env::var("DPVO_M7_FRAMES") {
        Ok(s) => s.parse().ok().filter(|&n| n >= 1).unwrap_or_else(|| fail(Path::new("DPVO_M7_FRAMES"), "not a frame count >= 1")),
        Err(_) => 3,
    };
    let files = dpvo_firmware_sim::feed::discover(&data, &sequence, Some(count)).unwrap_or_else(|e| fail(&data, &e.to_string()));
    if files.files.len() < count {
        fail(&files.image_dir, &format!("holds {} frames, DPVO_M7_FRAMES asks for {count}", files.files.len()));
    }
    for f in &files.files {
        println!("cargo:rerun-if-changed={}", f.display());
    }
    let frames =
        dpvo_firmware_sim::feed::load(&files, spec.width as u32, spec.height as u32).unwrap_or_else(|e| fail(&data, &e.to_string()));
    if let Some(&k) = frames.unreadable.first() {
        fail(&files.files[k], "does not decode (every linked frame must)");
    }

    let mut flash = flash;
    if let Ok(s) = std::env::var("DPVO_M7_FLIP_BIT") {
        let bit: u64 = s
            .parse()
            .ok()
            .filter(|&b| b / 8 < flash.len() as u64)
            .unwrap_or_else(|| fail(Path::new("DPVO_M7_FLIP_BIT"), "not a bit of the image"));
        flash[(bit / 8) as usize] ^= 1 << (bit % 8);
    }
    std::fs::write(out.join("flash.dpvo"), &flash).unwrap();
    std::fs::write(out.join("frames.rgb"), &frames.data).unwrap();
    let consts = format!(
        "/// Bytes of the arena the image's programs need.\n\
         pub const ARENA_BYTES: usize = {arena};\n\
         /// Frames linked in.\n\
         pub const FRAME_COUNT: usize = {count};\n\
         /// Bytes of one frame (RGB at network resolution).\n\
         pub const FRAME_BYTES: usize = {};\n\
         /// Depth pixels of one frame.\n\
         pub const DEPTH_LEN: usize = {};\n\
         /// Bytes of one frame's depth PNG.\n\
         pub const PNG_BYTES: usize = {};\n",
        frames.frame_bytes,
        spec.width as usize * spec.height as usize,
        dpvo_core::output_format::depth_png_len(spec.width as usize, spec.height as usize)
            .unwrap_or_else(|| fail(&flash_path, "network too large for a depth PNG")),
    );
    std::fs::write(out.join("linked.rs"), consts).unwrap();
}

fn fail(what: &Path, msg: &str) -> ! {
    eprintln!("dpvo-fw-cortex-m7: {}: {msg}", what.display());
    std::process::exit(2);
}
