//! The reader past its CRC: the input's CRC field is rewritten to match, so
//! that mutations reach the header, spec, table and payload checks; an
//! accepted image is bound to an arena and runs three frames through the
//! pipeline, which must return poses or a typed error, never panic.
#![no_main]

use dpvo_core::flash_image::{image_crc, CRC_RANGE};
use dpvo_core::pipeline::VoPipeline;
use dpvo_core::FlashImage;
use libfuzzer_sys::fuzz_target;

/// Arenas above this are skipped (a fuzzed spec can ask for any size).
const MAX_ARENA: usize = 8 << 20;

fuzz_target!(|data: &[u8]| {
    let mut words = vec![0u64; data.len().div_ceil(8)];
    let bytes = &mut bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..data.len()];
    bytes.copy_from_slice(data);
    if bytes.len() >= CRC_RANGE.end {
        let crc = image_crc(bytes);
        bytes[CRC_RANGE].copy_from_slice(&crc.to_le_bytes());
    }
    let Ok(image) = FlashImage::new_checked(bytes) else { return };
    let total = VoPipeline::arena_layout(&image).total();
    if total > MAX_ARENA {
        return;
    }
    let mut arena = vec![0u8; total + 1];
    let Ok(mut vo) = VoPipeline::new(&image, &mut arena) else { return };
    let frame: Vec<u8> = (0..vo.frame_bytes()).map(|i| (i * 37 % 251) as u8).collect();
    let mut depth = vec![0f32; vo.depth_len()];
    for _ in 0..3 {
        if vo.push_frame(Some(&frame), &mut depth).is_err() {
            return;
        }
    }
    let _ = vo.finish().count();
});
