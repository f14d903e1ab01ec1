//! `dpvo bench`: the JSON keys of docs/design.md §7 are finite and positive, the
//! ONNX files are written, the optimized core matches the reference bit for
//! bit, and bad arguments exit 2.

use std::process::{Command, Output};

fn dpvo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dpvo")).args(args).output().expect("dpvo runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn json_has_every_key_finite_and_positive_and_writes_the_onnx_files() {
    let dir = tempfile::tempdir().unwrap();
    let onnx = dir.path().join("onnx");
    // The tiny preset's widths at a quarter of its pixels keeps the test fast
    // in the test profile (the reference kernels run too).
    let o = dpvo(&[
        "bench",
        "--preset",
        "tiny",
        "--threads",
        "1",
        "--frames",
        "1",
        "--size",
        "96x32",
        "--json",
        "--onnx-dir",
        onnx.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is exactly one JSON object");
    for key in ["core_ms_per_frame", "core_ref_ms_per_frame", "tract_ms_per_frame", "gflop_per_frame", "core_gflops", "peak_gflops"] {
        let v = j[key].as_f64().unwrap_or_else(|| panic!("{key} missing or not a number: {j}"));
        assert!(v.is_finite() && v > 0.0, "{key} = {v}");
    }
    assert_eq!(j["preset"], "tiny");
    assert_eq!(j["threads"], 1);
    assert_eq!(j["size"], "96x32");
    assert_eq!(j["opt_vs_ref_bit_exact"], true);
    // tract ran the same network: f16 activations vs f32 differ by ~1e-3 at most.
    let err = j["tract_vs_core_depth_rel_err_max"].as_f64().unwrap();
    assert!(err < 0.05, "tract vs core depth {err}");
    let g = j["gflop_per_frame"].as_f64().unwrap();
    let per_net = j["gflop_depth"].as_f64().unwrap() + j["gflop_pose"].as_f64().unwrap();
    assert!((g - per_net).abs() < 1e-9 * g.max(1.0));
    assert!(j["layers"].as_array().is_some_and(|l| !l.is_empty()));
    for f in ["depth.onnx", "pose.onnx"] {
        let len = std::fs::metadata(onnx.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 1000, "{f}: {len} bytes");
    }
}

#[test]
fn two_threads_give_the_same_bits() {
    let o = dpvo(&["bench", "--preset", "tiny", "--threads", "2", "--frames", "1", "--size", "64x32", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["threads"], 2);
    assert_eq!(j["opt_vs_ref_bit_exact"], true);
}

#[test]
fn bad_arguments_exit_2() {
    for args in [
        &["bench", "--threads", "0", "--json"][..],
        &["bench", "--threads", "17", "--json"],
        &["bench", "--threads", "two"],
        &["bench", "--preset", "huge"],
        &["bench", "--frames", "0"],
        &["bench", "--size", "100x30"],
    ] {
        let o = dpvo(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(o.stdout.is_empty(), "{args:?} printed on stdout");
    }
    let o = dpvo(&["bench", "--threads", "0"]);
    assert!(stderr(&o).contains("--threads"), "{}", stderr(&o));
}
