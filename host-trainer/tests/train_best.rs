//! `RUN/best/`: after every validation it holds the checkpoint of the step
//! whose mean validation AbsRel in `val.csv` is the lowest so far, with the
//! run's config, as a run directory that `dpvo export` takes; a resumed run
//! keeps it (a lower score replaces it, a higher one does not), a fresh run
//! removes a leftover one, and a resumed run drops one written after the step
//! it resumes from; `--continue-from RUN/best` starts at the best step with
//! the run's logs cut back there.

mod train_common;

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use burn::tensor::Device;
use dpvo_trainer::commands::export::{export_run, ExportOptions};
use dpvo_trainer::datasets::SceneKind;
use dpvo_trainer::learn::train::best::BestRecord;
use dpvo_trainer::learn::train::{continuation, StopRule, TrainConfig, Trainer};

fn config(root: &Path) -> TrainConfig {
    let mut c = TrainConfig::new(&train_common::small_spec(), root.to_path_buf(), vec!["00".into()]);
    c.val_sequences = vec!["01".into()];
    c.batch = 2;
    // A large rate, so that the validation moves from step to step (here it
    // replaces best/ at steps 2, 3 and 5 and keeps it at 4; on another CPU
    // the steps may differ, the forced cases below do not).
    c.lr = 2e-2;
    c.checkpoint_every = 0;
    c.val_every = 1;
    c
}

fn open(root: &Path, run: &Path, resume: bool) -> Trainer {
    Trainer::open(config(root), run, resume, Device::flex().autodiff()).expect("open run")
}

/// Mean AbsRel over the sequences of each validated step of `val.csv`.
fn mean_abs_rel_by_step(run: &Path) -> BTreeMap<u64, f64> {
    let text = fs::read_to_string(run.join("val.csv")).unwrap();
    let mut sums: BTreeMap<u64, (f64, usize)> = BTreeMap::new();
    for line in text.lines().skip(1) {
        let cols: Vec<&str> = line.split(',').collect();
        let e = sums.entry(cols[0].parse().unwrap()).or_insert((0.0, 0));
        e.0 += cols[2].parse::<f64>().unwrap();
        e.1 += 1;
    }
    sums.into_iter().map(|(s, (sum, n))| (s, sum / n as f64)).collect()
}

fn record(run: &Path) -> BestRecord {
    serde_json::from_str(&fs::read_to_string(run.join("best/best.json")).unwrap()).unwrap()
}

#[test]
fn best_holds_the_checkpoint_of_the_lowest_validation_and_exports() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    train_common::synth(root, "00", SceneKind::Tunnel, 10, 3);
    train_common::synth(root, "01", SceneKind::Urban, 10, 4);
    let run = root.join("run");
    let mut t = open(root, &run, false);
    let mut checkpoints = Vec::new();
    for k in 1..=5 {
        t.run(StopRule::Steps(k), false, false).unwrap();
        checkpoints.push(fs::read(run.join("checkpoint.bin")).unwrap());
        // After each validation: the earliest lowest score so far.
        let scores = mean_abs_rel_by_step(&run);
        assert_eq!(scores.len() as u64, k, "one validation per step");
        let (best_step, best_score) = scores.iter().fold((0, f64::INFINITY), |b, (&s, &v)| if v < b.1 { (s, v) } else { b });
        let r = record(&run);
        assert_eq!((r.step, r.metric.as_str(), r.sequences.clone()), (best_step, "abs_rel", vec!["01".to_string()]), "{scores:?}");
        assert!((r.score - best_score).abs() <= 1e-12 * best_score, "{} vs {best_score}", r.score);
        assert_eq!(t.best(), Some(&r));
        assert!(
            fs::read(run.join("best/checkpoint.bin")).unwrap() == checkpoints[best_step as usize - 1],
            "best/checkpoint.bin is not step {best_step}'s checkpoint"
        );
        assert_eq!(fs::read(run.join("best/config.json")).unwrap(), fs::read(run.join("config.json")).unwrap());
    }
    let scores = mean_abs_rel_by_step(&run);
    eprintln!("validation AbsRel by step: {scores:?}; best: {:?}", t.best());
    let summary: serde_json::Value = serde_json::from_str(&fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["best"]["step"].as_u64(), Some(record(&run).step));
    let report = export_run(&run.join("best"), &root.join("best.dpvo"), &ExportOptions::default()).expect("export RUN/best");
    assert!(report.bytes > 0);

    // Continued from best/ (which holds no logs): the new run starts at the
    // best step with the run's logs cut back there, and trains on.
    let best_step = record(&run).step;
    let stage = root.join("stage");
    continuation::prepare(&run.join("best"), &stage, train_common::on_data(root)).expect("continue from RUN/best");
    let steps = |p: &Path| -> Vec<u64> {
        fs::read_to_string(p).unwrap().lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect()
    };
    let mut s = open(root, &stage, true);
    assert_eq!(s.step, best_step);
    assert_eq!(steps(&stage.join("losses.csv")), (0..best_step).collect::<Vec<_>>());
    assert_eq!(steps(&stage.join("val.csv")), (1..=best_step).collect::<Vec<_>>(), "one validation sequence per step");
    s.run(StopRule::Steps(best_step + 1), false, false).unwrap();
    assert_eq!(steps(&stage.join("losses.csv")), (0..=best_step).collect::<Vec<_>>());
    drop(s);

    // Resumed: the record is kept and the run goes on from it. Its score
    // decides the next validation whatever the training did: made worse than
    // any AbsRel, step 6 replaces it; made better than any, step 7 keeps it.
    let kept = record(&run);
    drop(t);
    let set_score = |score: f64| {
        let mut r = record(&run);
        r.score = score;
        fs::write(run.join("best/best.json"), serde_json::to_string(&r).unwrap()).unwrap();
    };
    let t = open(root, &run, true);
    assert_eq!(t.best(), Some(&kept));
    drop(t);
    set_score(1e9);
    let mut t = open(root, &run, true);
    t.run(StopRule::Steps(6), false, false).unwrap();
    assert_eq!(record(&run).step, 6, "a lower score did not replace best/");
    assert!(fs::read(run.join("best/checkpoint.bin")).unwrap() == fs::read(run.join("checkpoint.bin")).unwrap());
    drop(t);
    set_score(-1.0);
    let mut t = open(root, &run, true);
    t.run(StopRule::Steps(7), false, false).unwrap();
    assert_eq!((record(&run).step, record(&run).score), (6, -1.0), "a higher score replaced best/");
    let kept = record(&run);
    drop(t);

    // Resumed from before the record's step (here: a record claiming a later step): dropped.
    let mut later = kept.clone();
    later.step = 99;
    fs::write(run.join("best/best.json"), serde_json::to_string(&later).unwrap()).unwrap();
    let t = open(root, &run, true);
    assert_eq!(t.best(), None);
    assert!(!run.join("best").exists(), "a record after the resumed step stays");
    drop(t);

    // A fresh run in a directory with a leftover best/ (no checkpoint.bin): removed.
    let fresh = root.join("fresh");
    fs::create_dir_all(fresh.join("best")).unwrap();
    fs::write(fresh.join("best/best.json"), serde_json::to_string(&kept).unwrap()).unwrap();
    let t = open(root, &fresh, false);
    assert_eq!(t.best(), None);
    assert!(!fresh.join("best").exists(), "a leftover best/ survives a fresh run");
}
