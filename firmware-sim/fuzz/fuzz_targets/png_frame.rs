//! A frame file's bytes through `dpvo-fw`'s decoder (which `dpvo run`
//! shares), the resize to the shipped image's resolution and three pushes
//! through the pipeline: a typed error or poses, never a panic, a hang or
//! an unbounded allocation.
#![no_main]

use std::path::Path;
use std::sync::OnceLock;

use dpvo_core::pipeline::VoPipeline;
use dpvo_firmware_sim::device::{boot, load_flash};
use dpvo_firmware_sim::feed::decode_frame_bytes;
use libfuzzer_sys::fuzz_target;

/// The shipped image, read once as `dpvo-fw` reads it.
const FLASH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/tiny.dpvo");

fn flash() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| load_flash(Path::new(FLASH), None).expect("the shipped image"))
}

fuzz_target!(|data: &[u8]| {
    let image = boot(Path::new(FLASH), flash()).expect("the shipped image boots");
    let spec = *image.spec();
    let Ok(frame) = decode_frame_bytes(data, Path::new("fuzz.png"), spec.width as u32, spec.height as u32) else { return };
    let mut arena = vec![0u8; VoPipeline::arena_layout(&image).total()];
    let mut vo = VoPipeline::new(&image, &mut arena).expect("the shipped image's arena");
    let mut depth = vec![0f32; vo.depth_len()];
    for _ in 0..3 {
        vo.push_frame(Some(&frame), &mut depth).expect("a decoded frame runs");
    }
    let _ = vo.finish().count();
});
