//! The flash-image reader on a small image: accepts the image as written,
//! rejects every single-bit flip and every truncation with a typed error, and
//! never panics; the header flags and intrinsics.

mod common;

use dpvo_core::flash_image::{FlashImage, CRC_RANGE, FLAGS_RANGE, FLAG_POSE_MIRROR_AVERAGE, HEADER_LEN};
use dpvo_core::flash_writer::{image_len, random_weights, set_flags, set_intrinsics, write_image};
use dpvo_core::graph::{Net, Program};
use dpvo_core::{Error, Intrinsics, NetSpec, Preset};

/// The smallest network the spec allows: 32×32 input, 4 channels everywhere.
fn small_spec() -> NetSpec {
    let mut s = NetSpec::preset(Preset::Custom).with_size(32, 32);
    s.enc_widths = [4; 5];
    s.dec_widths = [4; 5];
    s.pose_widths = [4; 5];
    s.pose_dec_widths = [4; 5];
    s
}

#[test]
fn image_round_trips_with_weights_in_program_order() {
    let spec = small_spec();
    let bytes = common::random_image(&spec, 3);
    let img = FlashImage::new_checked(&bytes).unwrap();
    assert_eq!(img.spec(), &spec);
    assert_eq!(img.intrinsics(), common::intrinsics(&spec));
    let depth = Program::build(&spec, Net::Depth).unwrap();
    let mut fill = random_weights(3);
    for (i, t) in depth.tensors.iter().enumerate() {
        let mut want = vec![half::f16::ZERO; t.elems()];
        fill(Net::Depth, i, t, &mut want);
        assert_eq!(img.tensor(Net::Depth, i).unwrap(), &want[..], "tensor {i}");
    }
    assert!(img.tensor(Net::Pose, 10_000).is_none());
}

#[test]
fn same_weights_give_identical_bytes() {
    let spec = small_spec();
    assert_eq!(common::random_image(&spec, 9), common::random_image(&spec, 9));
    assert_ne!(common::random_image(&spec, 9), common::random_image(&spec, 10));
}

#[test]
fn every_single_bit_flip_is_rejected() {
    let spec = small_spec();
    let mut bytes = common::random_image(&spec, 1);
    assert!(bytes.len() < 64 * 1024, "test image should stay small: {}", bytes.len());
    for bit in 0..bytes.len() * 8 {
        bytes[bit / 8] ^= 1 << (bit % 8);
        let r = FlashImage::new_checked(&bytes);
        let byte = bit / 8;
        match r {
            Ok(_) => panic!("flip of bit {bit} accepted"),
            Err(e) => {
                let expected_class = match byte {
                    0..=3 => e == Error::BadMagic,
                    4..=5 => matches!(e, Error::UnsupportedVersion(_)),
                    // The two known flag bits pass the flag check; the CRC catches them.
                    6 if bit % 8 < 2 => matches!(e, Error::CrcMismatch { .. }),
                    6..=7 => e == Error::BadHeader("flags"),
                    8..=11 => e == Error::BadHeader("header_len"),
                    12..=15 => matches!(e, Error::Truncated { .. } | Error::BadHeader("total_len")),
                    _ => matches!(e, Error::CrcMismatch { .. }),
                };
                assert!(expected_class, "bit {bit} (byte {byte}): unexpected error {e}");
            }
        }
        bytes[bit / 8] ^= 1 << (bit % 8);
    }
    FlashImage::new_checked(&bytes).unwrap();
}

#[test]
fn set_flags_sets_the_known_flag_and_refuses_the_others() {
    let spec = small_spec();
    let plain = common::random_image(&spec, 4);
    assert!(!FlashImage::new_checked(&plain).unwrap().pose_mirror_average(), "images are written without flags");
    let mut bytes = plain.clone();
    set_flags(&mut bytes, FLAG_POSE_MIRROR_AVERAGE).unwrap();
    let img = FlashImage::new_checked(&bytes).unwrap();
    assert!(img.pose_mirror_average());
    assert_eq!(img.flags(), FLAG_POSE_MIRROR_AVERAGE);
    let changed: Vec<usize> = (0..plain.len()).filter(|&i| plain[i] != bytes[i]).collect();
    assert!(changed.iter().all(|i| FLAGS_RANGE.contains(i) || CRC_RANGE.contains(i)), "only flags and CRC change: {changed:?}");

    for unknown in [4u16, 0x8000, FLAG_POSE_MIRROR_AVERAGE | 4] {
        let before = bytes.clone();
        assert_eq!(set_flags(&mut bytes, unknown), Err(Error::BadHeader("flags")));
        assert_eq!(bytes, before, "a refused call leaves the image as it was");
    }
    let flagged = bytes.clone();
    // An unknown bit written by hand, with a correct CRC, is refused on reading.
    bytes[FLAGS_RANGE].copy_from_slice(&4u16.to_le_bytes());
    let crc = dpvo_core::flash_image::image_crc(&bytes);
    bytes[CRC_RANGE].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(FlashImage::new_checked(&bytes).unwrap_err(), Error::BadHeader("flags"));
    // And an invalid image is not patched.
    let mut broken = plain.clone();
    broken[100] ^= 1;
    assert!(matches!(set_flags(&mut broken, 0), Err(Error::CrcMismatch { .. })));

    let mut bytes = flagged;
    set_flags(&mut bytes, 0).unwrap();
    assert_eq!(bytes, plain, "clearing the flag gives the unflagged image back");
}

#[test]
fn every_truncation_is_rejected() {
    let spec = small_spec();
    let bytes = common::random_image(&spec, 2);
    for n in 0..bytes.len() {
        let e = FlashImage::new_checked(&bytes[..n]).unwrap_err();
        if n < HEADER_LEN {
            assert_eq!(e, Error::Truncated { needed: HEADER_LEN, got: n });
        } else {
            assert_eq!(e, Error::Truncated { needed: bytes.len(), got: n }, "length {n}");
        }
    }
    let mut longer = bytes.clone();
    longer.push(0);
    assert_eq!(FlashImage::new_checked(&longer).unwrap_err(), Error::BadHeader("total_len"));
}

/// Rewrites the CRC so that a deliberate field change reaches the later checks.
fn reseal(bytes: &mut [u8]) {
    let crc = dpvo_core::flash_image::image_crc(bytes);
    bytes[CRC_RANGE].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn structural_errors_behind_a_valid_crc_are_typed() {
    let spec = small_spec();
    let good = common::random_image(&spec, 4);
    let entry0 = HEADER_LEN;
    // dtype of tensor 0
    let mut b = good.clone();
    b[entry0 + 2] = 7;
    reseal(&mut b);
    assert_eq!(FlashImage::new_checked(&b).unwrap_err(), Error::BadDtype(0));
    // a dim of tensor 0
    let mut b = good.clone();
    b[entry0 + 4] ^= 1;
    reseal(&mut b);
    assert_eq!(FlashImage::new_checked(&b).unwrap_err(), Error::ShapeMismatch(0));
    // payload offset of tensor 1 misaligned, then out of bounds
    let mut b = good.clone();
    let off = u32::from_le_bytes(b[entry0 + 32 + 20..entry0 + 32 + 24].try_into().unwrap());
    b[entry0 + 32 + 20..entry0 + 32 + 24].copy_from_slice(&(off + 2).to_le_bytes());
    reseal(&mut b);
    assert_eq!(FlashImage::new_checked(&b).unwrap_err(), Error::TensorMisaligned(1));
    let mut b = good.clone();
    let aligned_past_end = ((good.len() as u32) / 64 + 1) * 64;
    b[entry0 + 32 + 20..entry0 + 32 + 24].copy_from_slice(&aligned_past_end.to_le_bytes());
    reseal(&mut b);
    assert_eq!(FlashImage::new_checked(&b).unwrap_err(), Error::TensorOutOfBounds(1));
    // tensor count
    let mut b = good.clone();
    b[20] ^= 1;
    reseal(&mut b);
    assert!(matches!(FlashImage::new_checked(&b).unwrap_err(), Error::TensorCount { .. }));
    // arena size in the header disagreeing with the plan
    let mut b = good.clone();
    b[24] ^= 0x40;
    reseal(&mut b);
    assert_eq!(FlashImage::new_checked(&b).unwrap_err(), Error::BadHeader("depth_arena_bytes"));
    // spec that fails validation (width 33)
    let mut b = good.clone();
    b[48 + 4] = 33;
    reseal(&mut b);
    assert!(matches!(FlashImage::new_checked(&b).unwrap_err(), Error::BadSpec(_)));
}

/// What `dpvo export` never writes is refused at boot even behind a valid
/// CRC: non-finite weights, header scalars and intrinsics out of range,
/// non-zero reserved bytes, two tensors on one payload.
#[test]
fn what_export_never_writes_is_refused_at_boot() {
    let spec = small_spec();
    let good = common::random_image(&spec, 6);
    assert!(FlashImage::new_checked(&good).is_ok());
    let entry = |i: usize| HEADER_LEN + i * dpvo_core::flash_image::ENTRY_LEN;
    let offset = |b: &[u8], i: usize| u32::from_le_bytes(b[entry(i) + 20..entry(i) + 24].try_into().unwrap()) as usize;
    let with = |change: &dyn Fn(&mut Vec<u8>)| {
        let mut b = good.clone();
        change(&mut b);
        reseal(&mut b);
        FlashImage::new_checked(&b).map(|_| ()).unwrap_err()
    };
    for bits in [0x7e00u16, 0x7c00, 0xfc00, 0x7c01] {
        let e = with(&|b| {
            let at = offset(b, 3);
            b[at..at + 2].copy_from_slice(&bits.to_le_bytes());
        });
        assert_eq!(e, Error::NonFiniteWeight(3), "f16 bits {bits:#06x}");
    }
    let f32_field = |at: usize, v: f32| move |b: &mut Vec<u8>| b[at..at + 4].copy_from_slice(&v.to_le_bytes());
    for (at, v, what) in
        [(48 + 64, 1e-38f32, "input_std"), (48 + 52, 3e38, "depth_scale"), (48 + 56, -1.0, "depth_offset"), (48 + 60, 1e9, "input_mean")]
    {
        assert!(matches!(with(&f32_field(at, v)), Error::BadSpec(_)), "{what} {v}");
    }
    for (at, v, what) in [(32, 1e30f32, "fx"), (36, 1e-30, "fy"), (40, -5.0, "cx"), (44, 1e6, "cy"), (40, f32::NAN, "cx NaN")] {
        assert_eq!(with(&f32_field(at, v)), Error::BadHeader("intrinsics"), "{what} {v}");
    }
    assert_eq!(with(&|b| b[130] = 1), Error::BadHeader("reserved"));
    assert!(matches!(with(&|b| b[48 + 70] = 1), Error::BadSpec(_)), "spec reserved byte");
    assert_eq!(with(&|b| b[entry(2) + 29] = 1), Error::BadHeader("tensor entry reserved"));
    let shared = with(&|b| {
        let off0 = offset(b, 0) as u32;
        b[entry(1) + 20..entry(1) + 24].copy_from_slice(&off0.to_le_bytes());
    });
    assert_eq!(shared, Error::TensorOverlap(1), "two tensors on one payload");
    // The writer refuses intrinsics the reader would.
    let mut out = vec![0u8; image_len(&spec).unwrap()];
    let bad = Intrinsics { cx: -1.0, ..common::intrinsics(&spec) };
    assert_eq!(write_image(&spec, bad, random_weights(0), &mut out), Err(Error::BadHeader("intrinsics")));
}

#[test]
fn writer_reports_a_short_output_buffer() {
    let spec = small_spec();
    let n = image_len(&spec).unwrap();
    let mut out = vec![0u8; n - 1];
    let e = write_image(&spec, common::intrinsics(&spec), random_weights(0), &mut out).unwrap_err();
    assert_eq!(e, Error::OutputTooSmall { needed: n, got: n - 1 });
}

#[test]
fn set_intrinsics_changes_only_the_camera_and_refuses_what_the_reader_would() {
    let spec = small_spec();
    let plain = common::random_image(&spec, 5);
    let mut bytes = plain.clone();
    let k = Intrinsics { fx: 40.5, fy: 44.0, cx: 31.0, cy: 15.5 };
    set_intrinsics(&mut bytes, k).unwrap();
    assert_eq!(FlashImage::new_checked(&bytes).unwrap().intrinsics(), k);
    let changed: Vec<usize> = (0..plain.len()).filter(|&i| plain[i] != bytes[i]).collect();
    assert!(changed.iter().all(|&i| (32..48).contains(&i) || CRC_RANGE.contains(&i)), "only intrinsics and CRC change: {changed:?}");
    for bad in
        [Intrinsics { fx: 0.0, ..k }, Intrinsics { fy: -1.0, ..k }, Intrinsics { cx: f32::NAN, ..k }, Intrinsics { cy: f32::INFINITY, ..k }]
    {
        let before = bytes.clone();
        assert_eq!(set_intrinsics(&mut bytes, bad), Err(Error::BadHeader("intrinsics")));
        assert_eq!(bytes, before, "a refused call leaves the image as it was");
    }
    let mut broken = plain.clone();
    broken[200] ^= 1;
    assert!(matches!(set_intrinsics(&mut broken, k), Err(Error::CrcMismatch { .. })));
    set_intrinsics(&mut bytes, common::intrinsics(&spec)).unwrap();
    assert_eq!(bytes, plain, "the old intrinsics give the old image back");
}
