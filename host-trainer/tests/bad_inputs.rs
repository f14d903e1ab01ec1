//! The bad-input table: malformed flash images, calibrations, pose and time
//! files, configs, checkpoints and flags, across `dpvo run`, `train`,
//! `export`, `configure`, `check`, `eval` and `dpvo-fw run`. Every case must
//! exit 2 with a message that names the file (or the flag) and leave its
//! output path as it was: absent, with no temporary file anywhere. `dpvo`
//! runs as its binary; `dpvo-fw run` through its library entry point with
//! its own argument parser (the binary prints the same message, prefixed).

mod cli_common;
mod train_common;

use std::path::{Path, PathBuf};
use std::process::Command;

use clap::Parser;
use dpvo_core::flash_image::{image_crc, CRC_RANGE, ENTRY_LEN, HEADER_LEN};
use dpvo_trainer::datasets::SceneKind;

/// `dpvo-fw run`'s arguments, parsed as the binary parses them.
#[derive(Debug, Parser)]
struct FwRun {
    #[command(flatten)]
    args: dpvo_firmware_sim::DeviceRunArgs,
}

/// Exit code and message of `dpvo-fw ARGS` (`ARGS[0]` is `run`).
fn dpvo_fw(args: &[String]) -> (Option<i32>, String) {
    match FwRun::try_parse_from(std::iter::once("dpvo-fw run").chain(args[1..].iter().map(String::as_str))) {
        Err(e) => (Some(e.exit_code()), e.to_string()),
        Ok(cli) => match dpvo_firmware_sim::run(&cli.args) {
            Ok(()) => (Some(0), String::new()),
            Err(e) => (Some(e.exit_code()), e.to_string()),
        },
    }
}

/// One bad invocation: the binary, its arguments, what its message must
/// name, and the output path that must not appear.
struct Case {
    what: String,
    fw: bool,
    args: Vec<String>,
    names: String,
    out: PathBuf,
}

/// The inputs every case starts from, good.
struct Inputs {
    dir: PathBuf,
    flash: Vec<u8>,
    data: PathBuf,
    run: PathBuf,
    n: usize,
}

impl Inputs {
    /// A fresh output path for case `n`.
    fn out(&mut self) -> PathBuf {
        self.n += 1;
        self.dir.join(format!("out-{:03}", self.n))
    }

    /// Writes `bytes` as case `n`'s flash image.
    fn image(&mut self, bytes: &[u8]) -> PathBuf {
        self.n += 1;
        let p = self.dir.join(format!("image-{:03}.dpvo", self.n));
        std::fs::write(&p, bytes).unwrap();
        p
    }

    /// A copy of the good dataset with `file` (relative) replaced by `text`.
    fn data_with(&mut self, file: &str, text: &str) -> PathBuf {
        self.n += 1;
        let root = self.dir.join(format!("data-{:03}", self.n));
        copy_tree(&self.data, &root);
        std::fs::write(root.join(file), text).unwrap();
        root
    }

    /// A copy of the data with every frame of sequence 00 replaced by `text`.
    fn data_with_frames(&mut self, text: &str) -> PathBuf {
        let root = self.data_with("sequences/00/image_2/000000.png", text);
        for e in std::fs::read_dir(root.join("sequences/00/image_2")).unwrap() {
            std::fs::write(e.unwrap().path(), text).unwrap();
        }
        root
    }
}

fn copy_tree(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let p = e.unwrap().path();
        let q = dst.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_tree(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap();
        }
    }
}

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_owned()
}

/// `run --flash FLASH --data DATA --sequence 00 --out OUT` and `extra`: the
/// arguments of `dpvo run` and of `dpvo-fw run` alike.
fn run_args(flash: &Path, data: &str, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = vec!["run".into(), "--flash".into(), s(flash), "--data".into(), data.into()];
    v.extend(["--sequence".into(), "00".into(), "--out".into(), s(out)]);
    v.extend(extra.iter().map(|a| a.to_string()));
    v
}

/// `train --data DATA --sequences 00 --out OUT` and `extra`.
fn train_args(data: &str, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = vec!["train".into(), "--data".into(), data.into(), "--sequences".into(), "00".into(), "--out".into(), s(out)];
    v.extend(extra.iter().map(|a| a.to_string()));
    v
}

/// The flash-image corruptions: truncations, bit flips (CRC left stale) and
/// fields changed behind a recomputed CRC.
fn bad_images(good: &[u8]) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for len in [0, 1, 3, 19, 100, HEADER_LEN - 1, HEADER_LEN, HEADER_LEN + ENTRY_LEN, good.len() / 2, good.len() - 1] {
        out.push((format!("truncated to {len} bytes"), good[..len].to_vec()));
    }
    for bit in [0, 33, 70, 130, 170, 8 * HEADER_LEN + 3, 8 * (HEADER_LEN + 20), 8 * 600 + 1, 4 * good.len(), 8 * good.len() - 1] {
        let mut b = good.to_vec();
        b[bit / 8] ^= 1 << (bit % 8);
        out.push((format!("bit {bit} flipped"), b));
    }
    let resealed = |change: &dyn Fn(&mut Vec<u8>)| {
        let mut b = good.to_vec();
        change(&mut b);
        let crc = image_crc(&b);
        b[CRC_RANGE].copy_from_slice(&crc.to_le_bytes());
        b
    };
    let f32_at = |at: usize, v: f32| move |b: &mut Vec<u8>| b[at..at + 4].copy_from_slice(&v.to_le_bytes());
    let payload = u32::from_le_bytes(good[HEADER_LEN + 20..HEADER_LEN + 24].try_into().unwrap()) as usize;
    out.push(("NaN weight".into(), resealed(&|b| b[payload..payload + 2].copy_from_slice(&0x7e00u16.to_le_bytes()))));
    out.push(("infinite weight".into(), resealed(&|b| b[payload..payload + 2].copy_from_slice(&0x7c00u16.to_le_bytes()))));
    out.push(("input_std 1e-38".into(), resealed(&f32_at(48 + 64, 1e-38))));
    out.push(("depth_scale 3e38".into(), resealed(&f32_at(48 + 52, 3e38))));
    out.push(("fx 1e30".into(), resealed(&f32_at(32, 1e30))));
    out.push(("cx -40".into(), resealed(&f32_at(40, -40.0))));
    out.push(("reserved header byte".into(), resealed(&|b| b[140] = 9)));
    out.push(("shared payload".into(), resealed(&|b| b.copy_within(HEADER_LEN + 20..HEADER_LEN + 24, HEADER_LEN + ENTRY_LEN + 20))));
    out.push(("unknown flag".into(), resealed(&|b| b[7] = 0x80)));
    out.push(("version 9".into(), resealed(&|b| b[4] = 9)));
    out
}

fn cases(inp: &mut Inputs) -> Vec<Case> {
    let mut cases = Vec::new();
    let data = s(&inp.data);
    let dpvo = |what: String, args: Vec<String>, names: String, out: PathBuf| Case { what, fw: false, args, names, out };
    let fw = |what: String, args: Vec<String>, names: String, out: PathBuf| Case { what, fw: true, args, names, out };

    // Flash images through run, dpvo-fw run and configure.
    let good = inp.flash.clone();
    for (what, bytes) in bad_images(&good) {
        let img = inp.image(&bytes);
        let o = inp.out();
        cases.push(dpvo(format!("run: {what}"), run_args(&img, &data, &o, &[]), s(&img), o));
        let o = inp.out();
        cases.push(fw(format!("dpvo-fw: {what}"), run_args(&img, &data, &o, &[]), s(&img), o));
        let o = inp.out().with_extension("dpvo");
        cases.push(dpvo(
            format!("configure: {what}"),
            vec!["configure".into(), "--flash".into(), s(&img), "--out".into(), s(&o), "--mirror-average".into(), "on".into()],
            s(&img),
            o,
        ));
    }
    let good_img = inp.image(&good);

    // Calibrations, poses and times through run and train.
    let calib = "sequences/00/calib.txt";
    for (what, text) in [
        ("calib NaN", "P2: 40 0 32 0 0 NaN 16 0 0 0 1 0\n"),
        ("calib inf", "P2: inf 0 32 0 0 40 16 0 0 0 1 0\n"),
        ("calib zero focal", "P2: 0 0 32 0 0 40 16 0 0 0 1 0\n"),
        ("calib negative focal", "P2: 40 0 32 0 0 -40 16 0 0 0 1 0\n"),
        ("calib 11 numbers", "P2: 40 0 32 0 0 40 16 0 0 0 1\n"),
        ("calib text", "P2: forty 0 32 0 0 40 16 0 0 0 1 0\n"),
        ("calib empty", ""),
    ] {
        let root = inp.data_with(calib, text);
        let names = s(&root.join(calib));
        let o = inp.out();
        cases.push(dpvo(format!("run: {what}"), run_args(&good_img, &s(&root), &o, &[]), names.clone(), o));
        let o = inp.out();
        cases.push(dpvo(format!("train: {what}"), train_args(&s(&root), &o, &["--steps", "1"]), names, o));
    }
    let poses = "poses/00.txt";
    let row = "1 0 0 0 0 1 0 0 0 0 1 0\n";
    for (what, text) in [
        ("poses NaN", format!("{row}{row}1 0 0 NaN 0 1 0 0 0 0 1 0\n{row}{row}{row}")),
        ("poses short line", format!("{row}{row}1 0 0 0 0 1 0 0 0 0 1\n{row}{row}{row}")),
        ("poses count", format!("{row}{row}")),
        ("poses text", format!("{row}x\n{row}{row}{row}{row}")),
        ("poses zero rotation", format!("{row}{row}0 0 0 0 0 0 0 0 0 0 0 0\n{row}{row}{row}")),
        ("poses reflection", format!("{row}{row}{row}1 0 0 0 0 1 0 0 0 0 -1 0\n{row}{row}")),
    ] {
        let root = inp.data_with(poses, &text);
        let names = s(&root.join(poses));
        let o = inp.out();
        cases.push(dpvo(format!("run: {what}"), run_args(&good_img, &s(&root), &o, &[]), names, o));
    }
    let times = "sequences/00/times.txt";
    for (what, text) in [
        ("times NaN", "0\n0.1\nNaN\n0.3\n0.4\n0.5\n"),
        ("times inf", "0\n0.1\n0.2\ninf\n0.4\n0.5\n"),
        ("times count", "0\n0.1\n"),
        ("times repeated", "0\n0.1\n0.1\n0.3\n0.4\n0.5\n"),
        ("times backwards", "0\n0.1\n0.2\n0.3\n0.25\n0.5\n"),
    ] {
        let root = inp.data_with(times, text);
        let names = s(&root.join(times));
        let o = inp.out();
        cases.push(dpvo(format!("run --format tum: {what}"), run_args(&good_img, &s(&root), &o, &["--format", "tum"]), names, o));
    }
    // A sequence where no frame decodes, refused by both command lines naming
    // its image directory (one undecodable frame is a missing frame to both).
    for (what, text) in [("no frame a PNG", "not a png"), ("every frame empty", "")] {
        let root = inp.data_with_frames(text);
        let names = s(&root.join("sequences/00/image_2"));
        let o = inp.out();
        cases.push(fw(format!("dpvo-fw: {what}"), run_args(&good_img, &s(&root), &o, &[]), names.clone(), o));
        let o = inp.out();
        cases.push(dpvo(format!("run: {what}"), run_args(&good_img, &s(&root), &o, &[]), names, o));
    }

    // Train configs, each value refused as its flag would be.
    for (what, json) in [
        ("lr -1", r#"{"lr": -1}"#),
        ("ssim_alpha 5", r#"{"loss": {"ssim_alpha": 5}}"#),
        ("negative weight", r#"{"loss": {"smoothness": -1}}"#),
        ("batch 0", r#"{"batch": 0}"#),
        ("unknown key", r#"{"lrr": 1}"#),
        ("bad JSON", r#"{"lr": "#),
        ("not an object", "[1, 2]"),
        ("bad preset", r#"{"spec": {"preset": "tinny"}}"#),
    ] {
        inp.n += 1;
        let cfg = inp.dir.join(format!("config-{:03}.json", inp.n));
        std::fs::write(&cfg, json).unwrap();
        let o = inp.out();
        cases.push(dpvo(format!("train --config: {what}"), train_args(&data, &o, &["--steps", "1", "--config", &s(&cfg)]), s(&cfg), o));
    }

    // Checkpoints through export and check.
    let ckpt = std::fs::read(inp.run.join("checkpoint.bin")).unwrap();
    let mut flipped = ckpt.clone();
    flipped[ckpt.len() / 2] ^= 1;
    for (what, bytes) in [
        ("checkpoint bit flipped", flipped),
        ("checkpoint truncated", ckpt[..ckpt.len() - 9].to_vec()),
        ("checkpoint garbage", b"garbage".to_vec()),
    ] {
        inp.n += 1;
        let run = inp.dir.join(format!("run-{:03}", inp.n));
        copy_tree(&inp.run, &run);
        std::fs::write(run.join("checkpoint.bin"), bytes).unwrap();
        let names = s(&run.join("checkpoint.bin"));
        let o = inp.out().with_extension("dpvo");
        cases.push(dpvo(
            format!("export: {what}"),
            vec!["export".into(), "--run".into(), s(&run), "--out".into(), s(&o)],
            names.clone(),
            o,
        ));
        let o = inp.out();
        cases.push(dpvo(
            format!("check: {what}"),
            vec![
                "check".into(),
                "--flash".into(),
                s(&good_img),
                "--run".into(),
                s(&run),
                "--data".into(),
                data.clone(),
                "--sequence".into(),
                "00".into(),
            ],
            names,
            o,
        ));
    }

    // Pose files through eval.
    for (what, text) in
        [("NaN", format!("{row}1 0 0 NaN 0 1 0 0 0 0 1 0\n")), ("short line", "1 0 0\n".to_string()), ("empty", String::new())]
    {
        inp.n += 1;
        let est = inp.dir.join(format!("est-{:03}.txt", inp.n));
        std::fs::write(&est, text).unwrap();
        let o = inp.out();
        let gt = s(&inp.data.join(poses));
        cases.push(dpvo(
            format!("eval odometry: estimate {what}"),
            vec!["eval".into(), "odometry".into(), gt.clone(), s(&est), "--plot".into(), s(&o)],
            s(&est),
            o,
        ));
    }

    // Flags: numbers checked before anything is written.
    for (what, extra) in [
        ("--arena-bytes huge", vec!["--arena-bytes", "18446744073709551615"]),
        ("--fps 1e-300", vec!["--fps", "1e-300"]),
        ("--threads 0", vec!["--threads", "0"]),
        ("--seed without --drop-frames", vec!["--seed", "5"]),
    ] {
        let o = inp.out();
        cases.push(fw(format!("dpvo-fw: {what}"), run_args(&good_img, &data, &o, &extra), extra[0].into(), o));
    }
    for (what, extra) in [("--demo-frames with --data", ["--demo-frames", "20"]), ("--demo-seed with --data", ["--demo-seed", "7"])] {
        let o = inp.out();
        cases.push(dpvo(format!("run: {what}"), run_args(&good_img, &data, &o, &extra), extra[0].into(), o));
    }
    let o = inp.out();
    let demo = vec!["run".into(), "--flash".into(), s(&good_img), "--demo-frames".into(), "2".into(), "--out".into(), s(&o)];
    cases.push(dpvo("run: --demo-frames 2".into(), demo, "--demo-frames".into(), o));
    let o = inp.out();
    cases.push(dpvo("train: --minutes -1".into(), train_args(&data, &o, &["--minutes=-1"]), "--minutes".into(), o));
    let o = inp.out();
    cases.push(dpvo("run: missing data".into(), run_args(&good_img, &s(&inp.dir.join("nowhere")), &o, &[]), "nowhere".into(), o));
    cases
}

/// Every `.tmp` file under `dir`.
fn temporaries(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            found.extend(temporaries(&p));
        } else if p.file_name().is_some_and(|n| n.to_string_lossy().contains(".tmp")) {
            found.push(p);
        }
    }
    found
}

#[test]
fn every_bad_input_exits_2_naming_it_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_path_buf();
    let data = dir.join("data");
    train_common::synth(&data, "00", SceneKind::Urban, 6, 11);
    let run = dir.join("golden");
    train_common::golden_run(&data, &run);
    let flash = std::fs::read(cli_common::small_flash(&dir, 3)).unwrap();
    let mut inp = Inputs { dir: dir.clone(), flash, data, run, n: 0 };
    let cases = cases(&mut inp);
    assert!(cases.len() >= 100, "{} cases", cases.len());
    let mut failures = Vec::new();
    for c in &cases {
        let (code, err) = if c.fw {
            dpvo_fw(&c.args)
        } else {
            let o = Command::new(env!("CARGO_BIN_EXE_dpvo")).args(&c.args).output().unwrap();
            (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
        };
        if code != Some(2) {
            failures.push(format!("{}: exit {code:?}: {err}", c.what));
        } else if !err.contains(&c.names) {
            failures.push(format!("{}: the message does not name {}: {err}", c.what, c.names));
        } else if c.out.exists() {
            failures.push(format!("{}: {} was written", c.what, c.out.display()));
        }
    }
    let left = temporaries(&dir);
    eprintln!("{} bad inputs checked", cases.len());
    assert!(
        failures.is_empty() && left.is_empty(),
        "{} of {} cases failed:\n{}\ntemporary files: {left:?}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}
