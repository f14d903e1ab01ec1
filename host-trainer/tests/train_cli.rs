//! `dpvo train --config FILE`: the file's keys override the defaults (nested
//! objects key by key), the flags override the file, and a file with an
//! unknown key or bad JSON, a bad value or a bad `--minutes` exits 2 naming
//! it before the run directory exists.

mod train_common;

use std::path::Path;
use std::process::Command;

use dpvo_trainer::datasets::SceneKind;

fn dpvo(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dpvo")).args(args).output().expect("dpvo runs");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// The small test network as a `spec` override (64×32, widths 4–8).
const SMALL_SPEC: &str = r#""spec": {"preset": "custom", "width": 64, "height": 32,
    "enc_widths": [4, 4, 8, 8, 8], "dec_widths": [4, 4, 4, 8, 8],
    "pose_widths": [4, 4, 8, 8, 8], "pose_dec_widths": [4, 4, 4, 8, 8]}"#;

fn train(root: &Path, run: &Path, config: &Path, extra: &[&str]) -> (i32, String) {
    let mut args = vec!["train", "--data", root.to_str().unwrap(), "--sequences", "00", "--out", run.to_str().unwrap()];
    args.extend_from_slice(&["--config", config.to_str().unwrap(), "--steps", "1", "--batch", "1"]);
    args.extend_from_slice(extra);
    dpvo(&args)
}

#[test]
fn config_file_keys_override_the_defaults_and_flags_override_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("data");
    train_common::synth(&root, "00", SceneKind::Urban, 4, 2);
    let cfg = dir.path().join("recipe.json");
    let text = format!(r#"{{{SMALL_SPEC}, "lr": 0.003, "seed": 7, "loss": {{"smoothness": 0.5}}, "init": {{"depth_bias": -1.0}}}}"#);
    std::fs::write(&cfg, text).unwrap();
    let run = dir.path().join("run");
    let (code, err) = train(&root, &run, &cfg, &["--seed", "9"]);
    assert_eq!(code, 0, "{err}");
    let saved: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    assert_eq!(saved["spec"]["width"], 64);
    assert_eq!(saved["spec"]["enc_widths"], serde_json::json!([4, 4, 8, 8, 8]));
    assert_eq!(saved["lr"], 0.003, "from the file");
    assert_eq!(saved["seed"], 9, "the flag wins over the file");
    assert_eq!(saved["loss"]["smoothness"], 0.5);
    assert_eq!(saved["loss"]["geometry"], 0.5, "keys the file leaves out keep their defaults");
    assert_eq!(saved["init"]["depth_bias"], -1.0);
    assert!((saved["init"]["motion_scale"].as_f64().unwrap() - 0.01).abs() < 1e-6, "default kept");
}

#[test]
fn a_config_file_with_an_unknown_key_or_bad_json_exits_2_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("data");
    train_common::synth(&root, "00", SceneKind::Urban, 4, 2);
    let cfg = dir.path().join("recipe.json");
    for (text, what) in [(r#"{"loss": {"smothness": 0.5}}"#, "loss.smothness"), (r#"{"lr": "#, "recipe.json"), (r#"[1, 2]"#, "JSON object")]
    {
        std::fs::write(&cfg, text).unwrap();
        let run = dir.path().join("run");
        let (code, err) = train(&root, &run, &cfg, &[]);
        assert_eq!(code, 2, "{text}: {err}");
        assert!(err.contains("recipe.json") && err.contains(what), "{text}: {err}");
        assert!(!run.join("checkpoint.bin").exists(), "nothing trained");
    }
}

/// Config values held to the flags' rules, and a bad `--minutes`, are
/// refused with exit 2 before the run directory exists.
#[test]
fn bad_values_are_refused_before_the_run_directory_exists() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("data");
    train_common::synth(&root, "00", SceneKind::Urban, 4, 2);
    let cfg = dir.path().join("recipe.json");
    let run = dir.path().join("run");
    for (text, extra, what) in [
        (format!(r#"{{{SMALL_SPEC}, "lr": -1}}"#), &[][..], "lr"),
        (format!(r#"{{{SMALL_SPEC}, "loss": {{"ssim_alpha": 5}}}}"#), &[][..], "loss.ssim_alpha"),
        (format!(r#"{{{SMALL_SPEC}}}"#), &["--minutes=-3"][..], "--minutes"),
        (format!(r#"{{{SMALL_SPEC}}}"#), &["--minutes", "NaN"][..], "--minutes"),
    ] {
        std::fs::write(&cfg, &text).unwrap();
        let mut args = vec!["train", "--data", root.to_str().unwrap(), "--sequences", "00", "--out", run.to_str().unwrap()];
        args.extend_from_slice(&["--config", cfg.to_str().unwrap(), "--batch", "1"]);
        args.extend_from_slice(extra);
        let (code, err) = dpvo(&args);
        assert_eq!(code, 2, "{what}: {err}");
        assert!(err.contains(what), "{what}: {err}");
        assert!(!run.exists(), "{what}: the run directory was created");
    }
}
