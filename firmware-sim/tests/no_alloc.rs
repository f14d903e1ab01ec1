//! The no-alloc proof and the outputs of a normal run: 200 synthetic frames
//! (96×48 PNGs, resized to the 64×32 network) with zero heap allocations in
//! the per-frame loop, one finite KITTI pose per frame, one 16-bit depth PNG
//! per frame at network resolution, and the JSON keys of docs/design.md §7 — and
//! the same with every convolution split over a pool of 3 cores: still zero
//! allocations, and the same bytes.

mod common;

#[test]
fn two_hundred_frames_zero_allocations_in_the_loop() {
    let tmp = tempfile::tempdir().unwrap();
    let spec = common::small_spec();
    let flash = common::write_flash(tmp.path(), &spec, 11);
    let data = tmp.path().join("data");
    common::write_sequence(&data, "00", 200, 96, 48, false);
    let out = tmp.path().join("out");
    let o = common::fw_run(&flash, &data, &out, &[]);
    let j = common::json(&o);

    for key in [
        "frames",
        "allocations_in_loop",
        "arena_bytes",
        "arena_bytes_used",
        "flash_bytes",
        "latency_ms_p50",
        "latency_ms_p99",
        "depth_ms_p50",
        "depth_ms_p99",
        "depth_ms_max",
        "pose_ms_p50",
        "pose_ms_p99",
        "pose_ms_max",
        "integration_ms_p50",
        "integration_ms_p99",
        "integration_ms_max",
        "deadline_misses",
    ] {
        assert!(j.get(key).is_some(), "JSON lacks `{key}`: {j}");
    }
    assert_eq!(j["frames"], 200);
    assert_eq!(j["allocations_in_loop"], 0, "{j}");
    assert_eq!(j["frames_estimated"], 200);
    assert_eq!(j["deadline_misses"], 0);
    assert_eq!(j["flash_bytes"], std::fs::metadata(&flash).unwrap().len());
    let (arena, used, touched) =
        (j["arena_bytes"].as_u64().unwrap(), j["arena_bytes_used"].as_u64().unwrap(), j["arena_bytes_touched"].as_u64().unwrap());
    assert!(used <= arena && touched <= used && touched > used / 2, "{j}");
    assert!(j["latency_ms_p50"].as_f64().unwrap() > 0.0);
    assert!(j["latency_ms_p99"].as_f64().unwrap() >= j["latency_ms_p50"].as_f64().unwrap());

    // report.json holds the same object.
    let file: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(file, j);

    let poses = common::read_poses(&out.join("poses.txt"));
    assert_eq!(poses.len(), 200);
    assert!(poses.iter().flatten().all(|v| v.is_finite()));
    assert_eq!(poses[0], [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    let text = std::fs::read_to_string(out.join("poses.txt")).unwrap();
    assert!(text.starts_with("1.000000000e+00 0.000000000e+00 "), "C %.9e formatting: {}", &text[..40]);

    let depth_dir = out.join("depth");
    let n = std::fs::read_dir(&depth_dir).unwrap().count();
    assert_eq!(n, 200, "one depth PNG per frame, no temporary files left");
    for k in [0usize, 1, 199] {
        let img = image::open(depth_dir.join(format!("{k:06}.png"))).unwrap();
        let img = match img {
            image::DynamicImage::ImageLuma16(i) => i,
            other => panic!("depth is {:?}, not 16-bit gray", other.color()),
        };
        assert_eq!(img.dimensions(), (64, 32));
        assert!(img.pixels().all(|p| p.0[0] > 0), "random-weight depth is positive everywhere");
    }

    // Three cores: no allocation per layer, byte-identical outputs.
    let out3 = tmp.path().join("out3");
    let j3 = common::json(&common::fw_run(&flash, &data, &out3, &["--threads", "3"]));
    assert_eq!(j3["allocations_in_loop"], 0, "{j3}");
    assert_eq!(j3["threads"], 3);
    assert!(std::fs::read(out.join("poses.txt")).unwrap() == std::fs::read(out3.join("poses.txt")).unwrap(), "poses differ with 3 cores");
    for k in 0..200usize {
        let name = format!("depth/{k:06}.png");
        assert!(std::fs::read(out.join(&name)).unwrap() == std::fs::read(out3.join(&name)).unwrap(), "{name} differs with 3 cores");
    }
    common::assert_refused(&common::fw_run(&flash, &data, &tmp.path().join("out0"), &["--threads", "0"]), "0 threads");
}
