//! The shipped model end to end: `models/tiny.dpvo` carries the two pipeline
//! flags README describes, and on short unseen synthetic sequences of both
//! scenes (80 frames, seeds 777 and 778, which no training, validation or
//! settings sweep used) its photometric refinement leaves a much smaller
//! trajectory error than PoseNet alone. Measured when written (`dpvo run`):
//! ATE 0.49 against 2.31 m (urban) and 0.49 against 1.51 m (tunnel); t_err
//! 3.4 against 10.5 % and 6.5 against 16.0 %. The bounds leave room for small
//! changes and fail if the refinement stops helping.

use std::path::{Path, PathBuf};

use dpvo_core::flash_image::{FLAG_POSE_MIRROR_AVERAGE, FLAG_POSE_PHOTOMETRIC_REFINE};
use dpvo_core::flash_writer::set_flags;
use dpvo_core::FlashImage;
use dpvo_tests::run_args;
use dpvo_trainer::commands::run::run_sequence;
use dpvo_trainer::datasets::synth::{write_sequence, SceneKind, SynthConfig};

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tiny.dpvo")
}

/// (t_err %, ATE m) of `dpvo run` with `flash` on sequence `seq` of `data`.
fn figures(flash: &Path, data: &Path, seq: &str, out: &Path) -> (f64, f64) {
    let args = run_args(flash, data, seq, out, 1);
    let r = run_sequence(&args).expect("dpvo run succeeds");
    let o = &r.json["odometry"];
    (o["t_err_pct"].as_f64().expect("t_err"), o["ate_rmse_m"].as_f64().expect("ATE"))
}

#[test]
fn the_refinement_of_the_shipped_model_cuts_the_trajectory_error_in_both_scenes() {
    let bytes = std::fs::read(shipped()).expect("models/tiny.dpvo is in the repository");
    let image = FlashImage::new_checked(&bytes).expect("the shipped image passes the core's checks");
    assert_eq!(image.flags(), FLAG_POSE_MIRROR_AVERAGE | FLAG_POSE_PHOTOMETRIC_REFINE, "README's flags");
    let (w, h) = (image.spec().width as u32, image.spec().height as u32);

    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain.dpvo");
    let mut unrefined = bytes.clone();
    set_flags(&mut unrefined, FLAG_POSE_MIRROR_AVERAGE).unwrap();
    std::fs::write(&plain, unrefined).unwrap();

    let data = dir.path().join("data");
    for (seq, scene, seed) in [("00", SceneKind::Urban, 777), ("01", SceneKind::Tunnel, 778)] {
        let cfg = SynthConfig { scene, frames: 80, seed, width: w, height: h, movers: 0, abrupt: false };
        write_sequence(&cfg, &data, seq, false).unwrap();
        let (t_ref, ate_ref) = figures(&shipped(), &data, seq, &dir.path().join(format!("r{seq}")));
        let (t_net, ate_net) = figures(&plain, &data, seq, &dir.path().join(format!("p{seq}")));
        assert!(ate_ref < 0.5 * ate_net, "{scene:?}: ATE {ate_ref:.3} m refined against {ate_net:.3} m");
        assert!(t_ref < 0.7 * t_net, "{scene:?}: t_err {t_ref:.2} % refined against {t_net:.2} %");
    }
}
