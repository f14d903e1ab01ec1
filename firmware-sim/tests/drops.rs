//! The sensor side: dropped frames give a finite pose for every frame (the
//! held pose of the last good frame) and the trajectory carries on; runs are
//! deterministic to the byte; grayscale `image_0` sequences and `--fps`
//! pacing work.

mod common;

fn files(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path()).unwrap())
        })
        .collect();
    v.sort();
    v
}

#[test]
fn dropped_frames_hold_the_pose_and_every_frame_gets_a_finite_pose() {
    let tmp = tempfile::tempdir().unwrap();
    let spec = common::small_spec();
    let flash = common::write_flash(tmp.path(), &spec, 31);
    let data = tmp.path().join("data");
    common::write_sequence(&data, "00", 60, 80, 40, false);
    let (a, b, c) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("c"));
    let ja = common::json(&common::fw_run(&flash, &data, &a, &["--drop-frames", "0.3", "--seed", "5"]));
    assert_eq!(ja["frames"], 60);
    assert_eq!(ja["allocations_in_loop"], 0);
    let dropped = ja["frames_dropped"].as_u64().unwrap() as usize;
    assert!((8..=30).contains(&dropped), "{dropped} of 60 dropped at p = 0.3");

    let poses = common::read_poses(&a.join("poses.txt"));
    assert_eq!(poses.len(), 60);
    assert!(poses.iter().flatten().all(|v| v.is_finite()));
    let depth = files(&a.join("depth"));
    assert_eq!(depth.len(), 60 - dropped, "no depth for dropped frames");
    let has: Vec<bool> = (0..60).map(|k| a.join(format!("depth/{k:06}.png")).exists()).collect();
    for k in 1..60 {
        if !has[k] {
            assert_eq!(poses[k], poses[k - 1], "dropped frame {k} holds the pose before it");
        }
    }
    // The trajectory carries on after drops: the last good frames still move.
    let last_good = (0..60).rev().find(|&k| has[k] && k > 2 && has[k - 1]).unwrap();
    assert_ne!(poses[last_good], poses[last_good - 1]);
    assert_eq!(ja["frames_estimated"].as_u64().unwrap() as usize, 60 - dropped);

    // Same settings, same bytes.
    let jb = common::json(&common::fw_run(&flash, &data, &b, &["--drop-frames", "0.3", "--seed", "5"]));
    assert_eq!(jb["frames_dropped"], ja["frames_dropped"]);
    assert_eq!(std::fs::read(a.join("poses.txt")).unwrap(), std::fs::read(b.join("poses.txt")).unwrap());
    assert_eq!(depth, files(&b.join("depth")));
    // Another seed, another pattern.
    common::json(&common::fw_run(&flash, &data, &c, &["--drop-frames", "0.3", "--seed", "6"]));
    assert_ne!(std::fs::read(a.join("poses.txt")).unwrap(), std::fs::read(c.join("poses.txt")).unwrap());
}

#[test]
fn grayscale_sequences_and_fps_pacing() {
    let tmp = tempfile::tempdir().unwrap();
    let spec = common::small_spec();
    let flash = common::write_flash(tmp.path(), &spec, 41);
    let data = tmp.path().join("data");
    common::write_sequence(&data, "00", 20, 64, 32, true);
    let out = tmp.path().join("out");
    let j = common::json(&common::fw_run(&flash, &data, &out, &["--fps", "100"]));
    assert_eq!(j["frames"], 20);
    assert_eq!(j["fps"], 100.0);
    assert!(j["image_dir"].as_str().unwrap().ends_with("image_0"));
    assert!(j["loop_ms"].as_f64().unwrap() >= 185.0, "20 frames at 100 fps take ≥ 190 ms: {j}");
    let misses = j["deadline_misses"].as_u64().unwrap();
    assert!(misses <= 20);
    assert_eq!(j["allocations_in_loop"], 0, "sleeping does not allocate");
    // --frames limits the run.
    let j = common::json(&common::fw_run(&flash, &data, &tmp.path().join("o2"), &["--frames", "5"]));
    assert_eq!(j["frames"], 5);
    assert_eq!(common::read_poses(&tmp.path().join("o2/poses.txt")).len(), 5);
}
