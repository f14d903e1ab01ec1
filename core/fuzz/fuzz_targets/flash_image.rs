//! The flash-image reader on arbitrary bytes: it returns a typed error or a
//! checked image, never panics, and an accepted image serves every tensor its
//! table lists.
#![no_main]

use dpvo_core::graph::Net;
use dpvo_core::FlashImage;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The reader wants a 2-byte aligned start, as flash and `dpvo-fw` give it.
    let mut words = vec![0u64; data.len().div_ceil(8)];
    let bytes = &mut bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..data.len()];
    bytes.copy_from_slice(data);
    if let Ok(image) = FlashImage::new_checked(bytes) {
        let served = |net| (0..).take_while(|&i| image.tensor(net, i).is_some()).count();
        assert_eq!(served(Net::Depth) + served(Net::Pose), image.tensor_count());
    }
});
