//! Writes the seed corpus: a valid image of the smallest spec (random
//! weights, refinement flag on) for both targets.
//!
//!     cargo run --manifest-path core/fuzz/Cargo.toml --bin write_seeds -- core/fuzz/corpus

use dpvo_core::flash_image::FLAG_POSE_PHOTOMETRIC_REFINE;
use dpvo_core::flash_writer::{image_len, random_weights, set_flags, write_image};
use dpvo_core::{Intrinsics, NetSpec, Preset};

fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).expect("usage: write_seeds CORPUS_DIR"));
    let spec = NetSpec {
        enc_widths: [4; 5],
        dec_widths: [4; 5],
        pose_widths: [4; 5],
        pose_dec_widths: [4; 5],
        ..NetSpec::preset(Preset::Custom).with_size(32, 32)
    };
    let k = Intrinsics { fx: 20.0, fy: 20.0, cx: 16.0, cy: 16.0 };
    let mut image = vec![0u8; image_len(&spec).expect("spec fits")];
    write_image(&spec, k, random_weights(1), &mut image).expect("image written");
    let mut refined = image.clone();
    set_flags(&mut refined, FLAG_POSE_PHOTOMETRIC_REFINE).expect("flag set");
    for target in ["flash_image", "flash_image_resealed"] {
        let d = dir.join(target);
        std::fs::create_dir_all(&d).expect("corpus directory");
        std::fs::write(d.join("small.dpvo"), &image).expect("seed written");
        std::fs::write(d.join("small-refined.dpvo"), &refined).expect("seed written");
    }
}
