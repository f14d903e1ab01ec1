//! A frame file's bytes through `dpvo-fw`'s decoder (which `dpvo run`
//! shares), the resize to the shipped image's resolution and three pushes
//! through the pipeline: a typed error or poses, never a panic, a hang or
//! an unbounded allocation.
#![no_main]

use std::path::Path;

use dpvo_core::pipeline::VoPipeline;
use dpvo_core::FlashImage;
use dpvo_firmware_sim::feed::decode_frame_bytes;
use libfuzzer_sys::fuzz_target;

/// The shipped image, 8-byte aligned (the core reads f16 in place).
fn image_words() -> &'static [u64] {
    static WORDS: std::sync::OnceLock<Vec<u64>> = std::sync::OnceLock::new();
    WORDS.get_or_init(|| {
        let bytes = include_bytes!("../../../models/tiny.dpvo");
        let mut w = vec![0u64; bytes.len().div_ceil(8)];
        bytemuck::cast_slice_mut::<u64, u8>(&mut w)[..bytes.len()].copy_from_slice(bytes);
        w
    })
}

fuzz_target!(|data: &[u8]| {
    let len = include_bytes!("../../../models/tiny.dpvo").len();
    let image = FlashImage::new_checked(&bytemuck::cast_slice::<u64, u8>(image_words())[..len]).expect("the shipped image");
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
