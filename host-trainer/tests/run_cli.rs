//! `dpvo run` end to end on small random-weight flash images: the demo path
//! (no `--data`) writes every output with figures against the synthetic ground
//! truth; `--format tum` writes TUM lines; bad flash images and arguments exit
//! 2 naming the file, and leave no half-written output; so does a sequence
//! where no frame decodes.

mod cli_common;
mod train_common;

use cli_common::{dpvo, small_flash, stderr};

#[test]
fn demo_writes_every_output_with_figures() {
    let dir = tempfile::tempdir().unwrap();
    let flash = small_flash(dir.path(), 3);
    let out = dir.path().join("out");
    let o = dpvo(&["run", "--flash", flash.to_str().unwrap(), "--demo-frames", "10", "--out", out.to_str().unwrap(), "--json", "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is one JSON object");
    assert_eq!(j["frames"], 10);
    assert_eq!(j["preset"], "custom");
    for key in ["t_err_pct", "r_err_deg_per_100m", "ate_rmse_m", "rpe_trans_m", "rpe_rot_deg", "segments", "scale_to_gt", "scale_windows"] {
        assert!(j["odometry"][key].is_number(), "odometry.{key} missing: {}", j["odometry"]);
    }
    // A short demo path may be too short for a scale trend: then null, not a made-up number.
    for key in ["scale_drift_pct_per_100m", "scale_spread_pct"] {
        let v = j["odometry"].get(key).unwrap_or_else(|| panic!("odometry.{key} missing: {}", j["odometry"]));
        assert!(v.is_null() || v.as_f64().is_some_and(f64::is_finite), "odometry.{key}: {v}");
    }
    for key in ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"] {
        assert!(j["depth"][key].is_number(), "depth.{key} missing: {}", j["depth"]);
    }
    assert_eq!(j["depth"]["images"], 10);
    let poses = std::fs::read_to_string(out.join("poses.txt")).unwrap();
    assert_eq!(poses.lines().count(), 10);
    assert!(poses.lines().all(|l| l.split(' ').count() == 12));
    let count = |d: &str| std::fs::read_dir(out.join(d)).unwrap().count();
    assert_eq!((count("depth"), count("depth_preview")), (10, 10), "one PNG per frame, no temporary files");
    assert_eq!(image::image_dimensions(out.join("depth/000009.png")).unwrap(), (64, 32), "depth at network resolution");
    for f in ["trajectory.png", "segment_errors.png", "scale_drift.png", "report.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
}

#[test]
fn tum_format_has_eight_columns() {
    let dir = tempfile::tempdir().unwrap();
    let flash = small_flash(dir.path(), 3);
    let out = dir.path().join("out");
    let o = dpvo(&[
        "run",
        "--flash",
        flash.to_str().unwrap(),
        "--demo-frames",
        "5",
        "--format",
        "tum",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let poses = std::fs::read_to_string(out.join("poses.txt")).unwrap();
    assert_eq!(poses.lines().count(), 5);
    assert!(poses.lines().all(|l| l.split_whitespace().count() == 8), "{poses}");
}

#[test]
fn bad_flash_images_and_arguments_exit_2_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let missing = dir.path().join("nope.dpvo");
    let o = dpvo(&["run", "--flash", missing.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains(missing.to_str().unwrap()), "{}", stderr(&o));

    let flash = small_flash(dir.path(), 3);
    let mut bytes = std::fs::read(&flash).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x10;
    let bad = dir.path().join("bad.dpvo");
    std::fs::write(&bad, bytes).unwrap();
    let o = dpvo(&["run", "--flash", bad.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains(bad.to_str().unwrap()) && err.contains("CRC"), "{err}");
    assert!(!out.exists(), "nothing written for a refused image");

    let o = dpvo(&["run", "--flash", flash.to_str().unwrap(), "--data", dir.path().to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("sequences"), "{}", stderr(&o));
    let o = dpvo(&["run", "--flash", flash.to_str().unwrap(), "--frames", "0", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// A sequence whose frames all have readable headers but no decodable image
/// data: exit 2 naming the image directory, and no output directory left.
#[test]
fn a_sequence_where_no_frame_decodes_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    train_common::synth(&data, "00", dpvo_trainer::datasets::SceneKind::Urban, 4, 3);
    let images = data.join("sequences/00/image_2");
    for e in std::fs::read_dir(&images).unwrap() {
        let p = e.unwrap().path();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..64]).unwrap();
    }
    let flash = small_flash(dir.path(), 4);
    let out = dir.path().join("out");
    let o = dpvo(&[
        "run",
        "--flash",
        flash.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--sequence",
        "00",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains(images.to_str().unwrap()) && stderr(&o).contains("could be decoded"), "{}", stderr(&o));
    assert!(!out.exists(), "an output directory was left");
}
