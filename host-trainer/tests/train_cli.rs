//! `dpvo train --config FILE`: the file's keys override the defaults (nested
//! objects key by key), the flags override the file, and a file with an
//! unknown key or bad JSON, a bad value or a bad `--minutes` exits 2 naming
//! it before the run directory exists. `--continue-from` lays the flags over
//! its source's config; `--resume` takes flags that repeat its run's config
//! and refuses ones that would change it.

mod train_common;

use std::path::{Path, PathBuf};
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

/// A one-step run `dir/run` of the small spec on `dir/data`, its config file
/// `dir/recipe.json` (the spec and the keys in `more`, `, "key": value`...).
/// Returns `(data, config file, run)`.
fn one_step_run(dir: &Path, more: &str) -> (PathBuf, PathBuf, PathBuf) {
    let root = dir.join("data");
    train_common::synth(&root, "00", SceneKind::Urban, 4, 2);
    let cfg = dir.join("recipe.json");
    std::fs::write(&cfg, format!("{{{SMALL_SPEC}{more}}}")).unwrap();
    let run = dir.join("run");
    let (code, err) = train(&root, &run, &cfg, &[]);
    assert_eq!(code, 0, "{err}");
    (root, cfg, run)
}

/// `--continue-from RUN0` with `--seed` and `--lr`: the new stage's config is
/// RUN0's (its spec and batch, though no `--config` is given) with those two
/// flags laid over it; a `--preset` other than RUN0's networks is refused
/// with exit 2 before the new run directory exists.
#[test]
fn continue_from_lays_the_flags_over_its_source() {
    let dir = tempfile::tempdir().unwrap();
    let (root, _, src) = one_step_run(dir.path(), "");
    let stage = |out: &Path, extra: &[&str]| {
        let mut args = vec!["train", "--continue-from", src.to_str().unwrap(), "--out", out.to_str().unwrap()];
        args.extend_from_slice(&["--data", root.to_str().unwrap(), "--sequences", "00", "--steps", "1"]);
        args.extend_from_slice(extra);
        dpvo(&args)
    };
    let out = dir.path().join("stage");
    let (code, err) = stage(&out, &["--seed", "5", "--lr", "0.0005"]);
    assert_eq!(code, 0, "{err}");
    let saved: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!((saved["seed"].as_u64(), saved["lr"].as_f64()), (Some(5), Some(0.0005)), "the flags' values");
    assert_eq!((saved["spec"]["width"].as_u64(), saved["batch"].as_u64()), (Some(64), Some(1)), "the source's spec and batch");

    let never = dir.path().join("never");
    let (code, err) = stage(&never, &["--preset", "edge"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--preset edge") && err.contains("custom"), "{err}");
    assert!(!never.exists(), "a refused continuation created its run directory");
}

/// `--resume` with a flag that changes its run's config (`--seed`, `--lr`, or
/// `--config` keys) exits 2 naming the key and both values, with the run's
/// files untouched; the same command line repeating the run's own settings
/// resumes it.
#[test]
fn resume_refuses_flags_that_change_its_run() {
    let dir = tempfile::tempdir().unwrap();
    let (root, cfg, run) = one_step_run(dir.path(), r#", "seed": 3"#);
    let files = || ["config.json", "checkpoint.bin", "losses.csv"].map(|f| std::fs::read(run.join(f)).unwrap());
    let before = files();
    let other = dir.path().join("other.json");
    std::fs::write(&other, format!(r#"{{{SMALL_SPEC}, "seed": 3, "loss": {{"smoothness": 0.5}}}}"#)).unwrap();
    let resume = |config: &Path, extra: &[&str]| {
        let mut args = vec!["train", "--data", root.to_str().unwrap(), "--sequences", "00", "--out", run.to_str().unwrap()];
        args.extend_from_slice(&["--config", config.to_str().unwrap(), "--batch", "1", "--steps", "2", "--resume"]);
        args.extend_from_slice(extra);
        dpvo(&args)
    };
    for (config, extra, what) in [
        (&cfg, &["--seed", "4"][..], "seed 3 → 4"),
        (&cfg, &["--lr", "0.5"][..], "lr 0.001 → 0.5"),
        (&other, &[][..], "loss.smoothness 0.01 → 0.5"),
    ] {
        let (code, err) = resume(config, extra);
        assert_eq!(code, 2, "{what}: {err}");
        assert!(err.contains(what) && err.contains("--continue-from"), "{what}: {err}");
        assert!(files() == before, "{what}: the refused resume changed the run");
    }
    let (code, err) = resume(&cfg, &["--seed", "3"]);
    assert_eq!(code, 0, "{err}");
    let rows = std::fs::read_to_string(run.join("losses.csv")).unwrap().lines().count() - 1;
    assert_eq!(rows, 2, "resumed to step 2");
}
