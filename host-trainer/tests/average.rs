//! `--keep-checkpoints` and `dpvo average`: a run keeps every checkpoint it
//! writes under `checkpoints/`, a fresh run starts without the last run's;
//! the average of steps S..=T is a run directory whose every float tensor is
//! the mean of those checkpoints' (the mean of one checkpoint is that
//! checkpoint), with the last one's step and Adam state, that exports and
//! continues; bad ranges, runs without kept checkpoints and an occupied
//! output are errors that name the directory, with nothing written.

mod cli_common;
mod train_common;

use std::fs;
use std::path::Path;

use burn::tensor::Device;
use dpvo_trainer::commands::average::{average_run, float_tensors, mean};
use dpvo_trainer::commands::export::{export_run, ExportOptions};
use dpvo_trainer::datasets::SceneKind;
use dpvo_trainer::learn::model::DepthNet;
use dpvo_trainer::learn::train::checkpoint::{self, kept, kept_path};
use dpvo_trainer::learn::train::{continuation, load_run, StopRule, TrainConfig, Trainer};

fn config(root: &Path) -> TrainConfig {
    let mut c = TrainConfig::new(&train_common::small_spec(), root.to_path_buf(), vec!["00".into()]);
    c.batch = 2;
    c.lr = 1e-2;
    c.checkpoint_every = 1;
    c.val_every = 0;
    c.keep_checkpoints = true;
    c
}

fn tensors(run: &Path) -> Vec<(Vec<usize>, Vec<f32>)> {
    let (_, nets) = load_run(run, &Device::flex()).expect("load run");
    float_tensors(&nets).expect("f32 tensors")
}

/// A run directory holding only kept checkpoint `step` of `run` as its checkpoint.
fn as_run(run: &Path, step: u64, dir: &Path) -> std::path::PathBuf {
    let d = dir.join(format!("step{step}"));
    fs::create_dir_all(&d).unwrap();
    fs::copy(run.join("config.json"), d.join("config.json")).unwrap();
    fs::copy(kept_path(run, step), d.join("checkpoint.bin")).unwrap();
    d
}

#[test]
fn kept_checkpoints_average_into_a_run_that_exports_and_continues() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    train_common::synth(root, "00", SceneKind::Tunnel, 8, 3);
    let run = root.join("run");
    let mut t = Trainer::open(config(root), &run, false, Device::flex().autodiff()).expect("open");
    t.run(StopRule::Steps(3), false, false).unwrap();
    let steps: Vec<u64> = kept(&run).unwrap().into_iter().map(|(s, _)| s).collect();
    assert_eq!(steps, vec![1, 2, 3], "one kept checkpoint per checkpoint step");
    assert_eq!(fs::read(kept_path(&run, 3)).unwrap(), fs::read(run.join("checkpoint.bin")).unwrap());

    let w2 = tensors(&as_run(&run, 2, root));
    let w3 = tensors(&as_run(&run, 3, root));
    assert!(w2.iter().zip(&w3).any(|(a, b)| a.1 != b.1), "steps 2 and 3 have the same weights: the test would not see averaging");

    let avg = root.join("avg");
    let r = average_run(&run, 2, 3, &avg).unwrap();
    assert_eq!(r.steps, vec![2, 3]);
    let wa = tensors(&avg);
    assert_eq!(wa.len(), w2.len());
    for ((a, x), y) in wa.iter().zip(&w2).zip(&w3) {
        assert_eq!(a.0, x.0, "dims");
        for ((&m, &p), &q) in a.1.iter().zip(&x.1).zip(&y.1) {
            let want = (p + q) / 2.0;
            assert!((m - want).abs() <= 1e-6 * want.abs().max(1e-3), "{m} is not the mean of {p} and {q}");
        }
    }
    let (state, _, opt) = checkpoint::parse(&fs::read(avg.join("checkpoint.bin")).unwrap()).unwrap();
    let (_, _, opt3) = checkpoint::parse(&fs::read(kept_path(&run, 3)).unwrap()).unwrap();
    assert_eq!((state.step, opt == opt3), (3, true), "the last averaged checkpoint's step and Adam state");
    let json: serde_json::Value = serde_json::from_str(&fs::read_to_string(avg.join("average.json")).unwrap()).unwrap();
    assert_eq!(json["steps"], serde_json::json!([2, 3]));

    // The mean of one checkpoint is that checkpoint, bit for bit (here
    // through the command line).
    let one = root.join("one");
    let o = cli_common::dpvo(&[
        "average",
        "--run",
        run.to_str().unwrap(),
        "--from-step",
        "2",
        "--to-step",
        "2",
        "--out",
        one.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", cli_common::stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["steps"], serde_json::json!([2]));
    assert!(tensors(&one) == w2, "the mean of step 2 alone differs from step 2");

    export_run(&avg, &root.join("avg.dpvo"), &ExportOptions::default()).expect("the average exports");

    // It continues like any run: the continuation starts from the mean weights.
    let cont = root.join("cont");
    let c = continuation::prepare(&avg, &cont, train_common::on_data(root)).unwrap();
    let mut t = Trainer::open(c, &cont, true, Device::flex().autodiff()).expect("open the continuation");
    assert_eq!(t.step, 3);
    t.run(StopRule::Steps(4), false, false).unwrap();
    let steps: Vec<u64> = kept(&cont).unwrap().into_iter().map(|(s, _)| s).collect();
    assert_eq!(steps, vec![4], "a continuation keeps its own checkpoints as its source did");

    // Errors name the directory and write nothing.
    let e = average_run(&run, 2, 3, &avg).unwrap_err().to_string();
    assert!(e.contains("avg") && e.contains("already holds a run"), "{e}");
    let none = root.join("none");
    let e = average_run(&run, 5, 9, &none).unwrap_err().to_string();
    assert!(e.contains("checkpoints") && e.contains("[1, 2, 3]"), "{e}");
    let plain = root.join("plain");
    train_common::train_two_steps(root, &plain, 1, 2e-3);
    let e = average_run(&plain, 0, u64::MAX, &none).unwrap_err().to_string();
    assert!(e.contains("--keep-checkpoints"), "{e}");
    assert!(!none.exists(), "a failed average wrote {}", none.display());

    // A fresh run in the same directory (its checkpoint.bin removed) does
    // not keep the last run's checkpoints.
    fs::remove_file(run.join("checkpoint.bin")).unwrap();
    let mut t = Trainer::open(config(root), &run, false, Device::flex().autodiff()).expect("open");
    t.run(StopRule::Steps(1), false, false).unwrap();
    let steps: Vec<u64> = kept(&run).unwrap().into_iter().map(|(s, _)| s).collect();
    assert_eq!(steps, vec![1]);
}

#[test]
fn mean_refuses_modules_of_different_shapes() {
    let device = Device::flex();
    let a = train_common::small_spec();
    let mut b = a;
    b.enc_widths[0] = 8;
    let e = mean(vec![DepthNet::new(&a, &device), DepthNet::new(&b, &device)]).unwrap_err();
    assert!(e.contains("module 1"), "{e}");
    assert!(mean(Vec::<DepthNet>::new()).is_err());
}

#[test]
fn the_command_exits_2_naming_the_file_on_bad_requests() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let missing = dir.path().join("missing");
    let o = cli_common::dpvo(&["average", "--run", missing.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let e = cli_common::stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("missing/config.json"), "{e}");
    let o = cli_common::dpvo(&[
        "average",
        "--run",
        missing.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--from-step",
        "5",
        "--to-step",
        "2",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", cli_common::stderr(&o));
    assert!(cli_common::stderr(&o).contains("--from-step 5"));
    assert!(!out.exists());
}
