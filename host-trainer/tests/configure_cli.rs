//! `dpvo configure` end to end: it prints an image's settings, writes a copy
//! that differs only in the header fields asked for (and the CRC), takes a
//! camera from a sequence's calibration, refuses to change anything without
//! `--out`, and exits 2 naming the file on a bad image; `dpvo run` on a
//! refined image reports what the alignment did.

mod cli_common;

use std::path::Path;
use std::process::Output;

use cli_common::{dpvo, small_flash, stderr};
use dpvo_core::flash_image::{CRC_RANGE, FLAGS_RANGE};
use dpvo_core::{FlashImage, Intrinsics, NetSpec, Preset};

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).expect("stdout is one JSON object")
}

#[test]
fn flags_and_intrinsics_change_only_their_header_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let flash = small_flash(dir.path(), 7);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let j = json(&dpvo(&["configure", "--flash", &s(&flash), "--json"]));
    assert_eq!(
        (j["mirror_average"].as_bool(), j["photometric_refine"].as_bool(), j["changed"].as_bool()),
        (Some(false), Some(false), Some(false))
    );
    assert_eq!(j["intrinsics"]["fx"], 37.0);

    let out = dir.path().join("refined.dpvo");
    let j = json(&dpvo(&["configure", "--flash", &s(&flash), "--out", &s(&out), "--photometric-refine", "on", "--json"]));
    assert_eq!((j["photometric_refine"].as_bool(), j["changed"].as_bool()), (Some(true), Some(true)));
    let (before, after) = (std::fs::read(&flash).unwrap(), std::fs::read(&out).unwrap());
    let changed: Vec<usize> = (0..before.len()).filter(|&i| before[i] != after[i]).collect();
    assert!(!changed.is_empty() && changed.iter().all(|i| FLAGS_RANGE.contains(i) || CRC_RANGE.contains(i)), "{changed:?}");
    let img = FlashImage::new_checked(&after).unwrap();
    assert!(img.pose_photometric_refine() && !img.pose_mirror_average());

    // In place, new intrinsics; then the flag off again.
    let k = "40,41,30.5,15.5";
    json(&dpvo(&["configure", "--flash", &s(&out), "--out", &s(&out), "--intrinsics", k, "--json"]));
    let img_bytes = std::fs::read(&out).unwrap();
    let img = FlashImage::new_checked(&img_bytes).unwrap();
    assert_eq!(img.intrinsics(), Intrinsics { fx: 40.0, fy: 41.0, cx: 30.5, cy: 15.5 });
    assert!(img.pose_photometric_refine(), "changing the camera keeps the flags");
    json(&dpvo(&[
        "configure",
        "--flash",
        &s(&out),
        "--out",
        &s(&out),
        "--photometric-refine",
        "off",
        "--intrinsics",
        "37,37,32,16",
        "--json",
    ]));
    assert_eq!(std::fs::read(&out).unwrap(), before, "undoing both gives the original image back");
}

#[test]
fn the_camera_of_a_sequence_is_its_calibration_at_network_size() {
    let dir = tempfile::tempdir().unwrap();
    let flash = small_flash(dir.path(), 7);
    let data = dir.path().join("data");
    let o = dpvo(&[
        "synth",
        "--scene",
        "urban",
        "--frames",
        "3",
        "--seed",
        "2",
        "--size",
        "128x48",
        "--out",
        data.to_str().unwrap(),
        "--sequence",
        "07",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("cam.dpvo");
    let camera = format!("{},07", data.display());
    let j =
        json(&dpvo(&["configure", "--flash", flash.to_str().unwrap(), "--out", out.to_str().unwrap(), "--camera-of", &camera, "--json"]));
    let spec = NetSpec::preset(Preset::Custom).with_size(64, 32);
    let want = dpvo_trainer::commands::export::sequence_intrinsics(&data, "07", &spec).unwrap();
    let bytes = std::fs::read(&out).unwrap();
    let k = FlashImage::new_checked(&bytes).unwrap().intrinsics();
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (want.fx, want.fy, want.cx, want.cy));
    assert_eq!(j["intrinsics"]["fy"].as_f64().unwrap() as f32, want.fy);
    // 128×48 → 64×32 scales x by 1/2 and y by 2/3, so the focal lengths now differ.
    assert!((k.fx - k.fy).abs() > 1.0, "{k:?}");
}

#[test]
fn bad_requests_exit_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let flash = small_flash(dir.path(), 7);
    let f = flash.to_str().unwrap();
    let o = dpvo(&["configure", "--flash", f, "--photometric-refine", "on"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--out"), "{}", stderr(&o));

    let out = dir.path().join("never.dpvo");
    let o = dpvo(&["configure", "--flash", f, "--out", out.to_str().unwrap(), "--intrinsics", "0,37,32,16"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists());

    let junk = dir.path().join("junk.dpvo");
    std::fs::write(&junk, b"not an image").unwrap();
    let o = dpvo(&["configure", "--flash", junk.to_str().unwrap(), "--out", out.to_str().unwrap(), "--mirror-average", "on"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("junk.dpvo"), "{}", stderr(&o));
    assert!(!out.exists());

    // --out naming a directory: exit 2 naming it, no temporary file beside it.
    let blocked = dir.path().join("blocked");
    std::fs::create_dir(&blocked).unwrap();
    let before = std::fs::read_dir(dir.path()).unwrap().count();
    let o = dpvo(&["configure", "--flash", f, "--out", blocked.to_str().unwrap(), "--mirror-average", "on"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains(blocked.to_str().unwrap()), "{}", stderr(&o));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), before, "a temporary file was left");
}

#[test]
fn run_reports_the_alignment_of_a_refined_image() {
    let dir = tempfile::tempdir().unwrap();
    let flash = small_flash(dir.path(), 7);
    let refined = dir.path().join("refined.dpvo");
    json(&dpvo(&[
        "configure",
        "--flash",
        flash.to_str().unwrap(),
        "--out",
        refined.to_str().unwrap(),
        "--photometric-refine",
        "on",
        "--json",
    ]));
    let out = dir.path().join("out");
    let j = json(&dpvo(&[
        "run",
        "--flash",
        refined.to_str().unwrap(),
        "--demo-frames",
        "8",
        "--out",
        out.to_str().unwrap(),
        "--json",
        "--quiet",
    ]));
    assert_eq!(j["pose_photometric_refine"], true);
    assert_eq!(j["photometric_refine"]["motions"], 6, "every frame from the third on: {}", j["photometric_refine"]);
    let plain = dir.path().join("plain");
    let j = json(&dpvo(&[
        "run",
        "--flash",
        flash.to_str().unwrap(),
        "--demo-frames",
        "8",
        "--out",
        plain.to_str().unwrap(),
        "--json",
        "--quiet",
    ]));
    assert!(j["photometric_refine"].is_null());
}
