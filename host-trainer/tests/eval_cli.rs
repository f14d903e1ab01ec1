//! `dpvo eval` end to end: JSON keys and figures on the KITTI golden files,
//! exit code 2 with a message naming the file on bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dpvo_trainer::eval::depth::write_depth_png;

/// A file of the shared test data (`<repo>/../shared/data/<rel>`).
fn shared_data(rel: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data")).join(rel)
}

fn dpvo(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dpvo")).args(args.iter().map(|a| a.as_ref())).output().unwrap()
}

fn json_of(out: &Output) -> serde_json::Map<String, serde_json::Value> {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    assert_eq!(text.trim().lines().count(), 1, "stdout must be one JSON object: {text}");
    serde_json::from_str::<serde_json::Value>(&text).unwrap().as_object().unwrap().clone()
}

fn keys(m: &serde_json::Map<String, serde_json::Value>) -> Vec<&str> {
    let mut k: Vec<&str> = m.keys().map(|s| s.as_str()).collect();
    k.sort_unstable();
    k
}

fn fails_with(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert!(out.stdout.is_empty(), "nothing on stdout on failure");
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
}

#[test]
fn eval_odometry_json_reproduces_the_tool() {
    let gt = shared_data("kitti-odometry/gt_poses/09.txt");
    let est = shared_data("kitti-odometry/example_0/09.txt");
    let plots = tempfile::tempdir().unwrap();
    let m = json_of(&dpvo(&[&"eval", &"odometry", &gt, &est, &"--align", &"7dof", &"--plot", &plots.path(), &"--json"]));
    assert_eq!(
        keys(&m),
        [
            "ate_rmse_m",
            "r_err_deg_per_100m",
            "rpe_rot_deg",
            "rpe_trans_m",
            "scale_drift_pct_per_100m",
            "scale_spread_pct",
            "scale_windows",
            "segments",
            "t_err_pct"
        ]
    );
    let f = |k: &str| format!("{:.3}", m[k].as_f64().unwrap());
    assert_eq!(
        [f("t_err_pct"), f("r_err_deg_per_100m"), f("ate_rmse_m"), f("rpe_trans_m"), f("rpe_rot_deg")],
        ["2.884", "0.249", "8.387", "0.343", "0.063"]
    );
    assert!(m["segments"].as_u64().unwrap() > 0);
    // KITTI 09 is 1.7 km: 10 m windows, each with a finite scale drift figure.
    assert!(m["scale_windows"].as_u64().unwrap() > 100);
    assert!(m["scale_drift_pct_per_100m"].as_f64().unwrap().is_finite() && m["scale_spread_pct"].as_f64().unwrap() > 0.0);
    for p in ["trajectory.png", "segment_errors.png", "scale_drift.png"] {
        assert!(plots.path().join(p).is_file(), "{p} not written");
    }
}

/// `--plot` naming a file, not a directory: exit 2 naming it.
#[test]
fn eval_odometry_plot_into_a_file_exits_2() {
    let gt = shared_data("kitti-odometry/gt_poses/09.txt");
    let est = shared_data("kitti-odometry/example_0/09.txt");
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plots");
    std::fs::write(&file, b"a file").unwrap();
    fails_with(&dpvo(&[&"eval", &"odometry", &gt, &est, &"--plot", &file]), &["plots"]);
}

#[test]
fn eval_odometry_table_says_what_it_did() {
    let gt = shared_data("kitti-odometry/gt_poses/10.txt");
    let est = shared_data("kitti-odometry/example_1/10.txt");
    let out = dpvo(&[&"eval", &"odometry", &gt, &est, &"--align", &"scale", &"--lengths", &"100,200", &"--step", &"5"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for n in ["1201 of 1201", "rebased", "scale-only fit, scale", "ATE RMSE", "RPE", "all"] {
        assert!(text.contains(n), "table lacks {n:?}:\n{text}");
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn eval_odometry_bad_input_exits_2() {
    let gt = shared_data("kitti-odometry/gt_poses/10.txt");
    let d = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(&gt).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[16] = lines[16].rsplit_once(' ').unwrap().0.to_string();
    let bad = write(d.path(), "bad.txt", &lines.join("\n"));
    fails_with(&dpvo(&[&"eval", &"odometry", &gt, &bad, &"--json"]), &["bad.txt: line 17: expected 12 or 13 numbers, found 11"]);
    let nan_text = format!("NaN {}", text.split_once(' ').unwrap().1);
    let nan = write(d.path(), "nan.txt", &nan_text);
    fails_with(&dpvo(&[&"eval", &"odometry", &gt, &nan]), &["nan.txt: line 1", "not finite"]);
    let long = write(d.path(), "long.txt", &format!("{text}{}\n", text.lines().last().unwrap()));
    fails_with(&dpvo(&[&"eval", &"odometry", &gt, &long]), &["1202 estimated poses but only 1201"]);
    fails_with(&dpvo(&[&"eval", &"odometry", &gt, &gt, &"--lengths", &"5000,9000"]), &["[5000, 9000]", "too long"]);
    fails_with(&dpvo(&[&"eval", &"odometry", &gt, &d.path().join("missing.txt")]), &["missing.txt"]);
}

#[test]
fn eval_depth_json_and_errors() {
    let (g, p) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let gt: Vec<f32> = (0..48).map(|i| 2.0 + i as f32 * 0.5).collect();
    for k in 0..2 {
        write_depth_png(&g.path().join(format!("{k:06}.png")), &gt, 8, 6).unwrap();
        let pred: Vec<f32> = gt.iter().map(|v| v * 0.5).collect();
        write_depth_png(&p.path().join(format!("{k:06}.png")), &pred, 8, 6).unwrap();
    }
    let m = json_of(&dpvo(&[&"eval", &"depth", &g.path(), &p.path(), &"--json"]));
    assert_eq!(keys(&m), ["a1", "a2", "a3", "abs_rel", "images", "rmse", "rmse_log", "sq_rel"]);
    assert_eq!(m["images"].as_u64(), Some(2));
    assert!(m["abs_rel"].as_f64().unwrap() < 1e-6);
    let m = json_of(&dpvo(&[&"eval", &"depth", &g.path(), &p.path(), &"--no-median-scaling", &"--json"]));
    assert!((m["abs_rel"].as_f64().unwrap() - 0.5).abs() < 1e-6);
    let empty = tempfile::tempdir().unwrap();
    fails_with(&dpvo(&[&"eval", &"depth", &g.path(), &empty.path(), &"--json"]), &["no depth image name"]);
    fails_with(&dpvo(&[&"eval", &"depth", &g.path(), &empty.path().join("nope")]), &["nope", "cannot read directory"]);
}
