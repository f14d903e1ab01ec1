//! `dpvo check`: on a briefly trained tiny run (the committed golden run) and
//! its flash image every bound of docs/design.md §5 holds (exit 0, the `--json`
//! keys); a flash image of another run (other weights) breaks the depth bound
//! (exit 1 naming it); bad input exits 2 naming the file. The translation
//! figure judges a standstill at the sequence's median motion.

mod train_common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use dpvo_core::flash_writer::{image_len, write_image};
use dpvo_core::Intrinsics;
use dpvo_trainer::commands::check::{check, translation_rel_err_max, CheckOptions, TRANS_REL_BOUND};
use dpvo_trainer::commands::export::{export_run, ExportOptions};

const FRAMES: usize = 6;

struct Fixture {
    root: PathBuf,
    run: PathBuf,
    image: PathBuf,
    other_image: PathBuf,
    dir: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("check_test");
        let _ = std::fs::remove_dir_all(&dir);
        let (root, run, other) = (dir.join("data"), dir.join("run"), dir.join("other-run"));
        train_common::synth(&root, "00", dpvo_trainer::datasets::SceneKind::Urban, FRAMES, 5);
        // The run judged against the bounds: fixed weights, the same on every machine.
        train_common::golden_run(&root, &run);
        // Other weights: another seed, and a large learning rate so that two
        // steps move the depth head well away from its near-constant start.
        train_common::train_two_steps(&root, &other, 2, 5e-2);
        let (image, other_image) = (dir.join("model.dpvo"), dir.join("other.dpvo"));
        export_run(&run, &image, &ExportOptions::default()).expect("export");
        export_run(&other, &other_image, &ExportOptions::default()).expect("export other");
        Fixture { root, run, image, other_image, dir }
    })
}

fn dpvo(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_dpvo")).args(args).output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn check_cli(f: &Fixture, flash: &Path, extra: &[&str]) -> (i32, String, String) {
    let mut args = vec![
        "check",
        "--flash",
        flash.to_str().unwrap(),
        "--run",
        f.run.to_str().unwrap(),
        "--data",
        f.root.to_str().unwrap(),
        "--sequence",
        "00",
    ];
    args.extend_from_slice(extra);
    dpvo(&args)
}

const KEYS: [&str; 9] = [
    "depth_rel_err_p50",
    "depth_rel_err_p99",
    "depth_rel_err_max",
    "pose_rot_err_deg_max",
    "pose_trans_rel_err_max",
    "traj_drift_pct",
    "tract_vs_burn_rel_err_max",
    "opt_vs_ref_bit_exact",
    "frames",
];

fn json(stdout: &str) -> serde_json::Map<String, serde_json::Value> {
    assert_eq!(stdout.trim().lines().count(), 1, "one JSON object on stdout: {stdout}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).expect("JSON");
    let m = v.as_object().unwrap().clone();
    let mut keys: Vec<&str> = m.keys().map(String::as_str).collect();
    keys.sort();
    let mut want = KEYS.to_vec();
    want.sort();
    assert_eq!(keys, want, "exactly the JSON keys of docs/design.md §7");
    m
}

#[test]
fn the_runs_own_image_passes_every_bound() {
    let f = fixture();
    let (code, stdout, stderr) = check_cli(f, &f.image, &["--frames", "5", "--json"]);
    eprintln!("{stderr}");
    assert_eq!(code, 0, "{stderr}");
    let m = json(&stdout);
    assert_eq!(m["frames"].as_u64(), Some(5));
    assert_eq!(m["opt_vs_ref_bit_exact"].as_bool(), Some(true));
    let g = |k: &str| m[k].as_f64().unwrap_or_else(|| panic!("{k} is not a number"));
    assert!(g("depth_rel_err_p50") <= g("depth_rel_err_p99") && g("depth_rel_err_p99") <= g("depth_rel_err_max"));
    assert!(g("depth_rel_err_p99") <= 0.005 && g("depth_rel_err_max") <= 0.02);
    assert!(g("pose_rot_err_deg_max") <= 0.01 && g("pose_trans_rel_err_max") <= 0.005);
    assert!(g("tract_vs_burn_rel_err_max") <= 1e-4);
    assert!(g("traj_drift_pct").is_finite() && g("traj_drift_pct") >= 0.0);
    assert!(stderr.contains("ULP") && stderr.contains("all bounds hold"), "{stderr}");
}

#[test]
fn an_image_of_other_weights_fails_naming_the_depth_bound() {
    let f = fixture();
    let (code, stdout, stderr) = check_cli(f, &f.other_image, &["--frames", "4", "--json"]);
    eprintln!("{stderr}");
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("depth_rel_err_max") && stderr.contains("depth_rel_err_p99"), "{stderr}");
    // tract and Burn are both the run's: that bound still holds, and the
    // report is printed before the failure.
    assert!(!stderr.contains("tract_vs_burn_rel_err_max "), "{stderr}");
    let m = json(&stdout);
    assert!(m["depth_rel_err_max"].as_f64().unwrap() > 0.02);
}

#[test]
fn the_library_check_gives_the_same_figures_as_the_cli() {
    let f = fixture();
    let opts = CheckOptions { flash: f.image.clone(), run: f.run.clone(), data: f.root.clone(), sequence: "00".into(), frames: 4 };
    let a = check(&opts).unwrap();
    assert!(a.broken_bounds().is_empty(), "{:?}", a.broken_bounds());
    assert_eq!(a.details.snippets, 2);
    assert_eq!(a.details.depth_pixels, 4 * 64 * 32);
    assert_eq!(a.details.depth_ulp_histogram.iter().map(|(_, c)| c).sum::<usize>(), a.details.depth_pixels);
    let (code, stdout, _) = check_cli(f, &f.image, &["--frames", "4", "--json"]);
    assert_eq!(code, 0);
    let m = json(&stdout);
    assert_eq!(m["depth_rel_err_max"].as_f64().unwrap(), a.report.depth_rel_err_max);
    assert_eq!(m["tract_vs_burn_rel_err_max"].as_f64().unwrap(), a.report.tract_vs_burn_rel_err_max);
    // More frames than the sequence has: all of them.
    let all = check(&CheckOptions { frames: 100, ..opts }).unwrap();
    assert_eq!(all.report.frames, FRAMES);
}

#[test]
fn bad_inputs_exit_2_naming_the_file() {
    let f = fixture();
    // Missing flash image.
    let missing = f.dir.join("no-such.dpvo");
    let (code, _, stderr) = check_cli(f, &missing, &[]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains(missing.to_str().unwrap()), "{stderr}");
    // A corrupted flash image (one flipped bit: the CRC fails).
    let mut bytes = std::fs::read(&f.image).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 0x10;
    let corrupt = f.dir.join("corrupt.dpvo");
    std::fs::write(&corrupt, &bytes).unwrap();
    let (code, _, stderr) = check_cli(f, &corrupt, &[]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains(corrupt.to_str().unwrap()), "{stderr}");
    // A valid image of another network spec.
    let mut spec = train_common::small_spec();
    spec.enc_widths = [4, 4, 8, 8, 16];
    let mut buf = vec![0u64; image_len(&spec).unwrap().div_ceil(8)];
    let b = bytemuck::cast_slice_mut::<u64, u8>(&mut buf);
    let k = Intrinsics { fx: 50.0, fy: 50.0, cx: 32.0, cy: 16.0 };
    let n = write_image(&spec, k, |_, _, _, dst: &mut [half::f16]| dst.fill(half::f16::ZERO), b).unwrap();
    let other_spec = f.dir.join("other-spec.dpvo");
    std::fs::write(&other_spec, &b[..n]).unwrap();
    let (code, _, stderr) = check_cli(f, &other_spec, &[]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains(other_spec.to_str().unwrap()) && stderr.contains("spec"), "{stderr}");
    // Too few frames; a missing sequence.
    let (code, _, stderr) = check_cli(f, &f.image, &["--frames", "2"]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--frames"), "{stderr}");
    let (code, _, stderr) = dpvo(&[
        "check",
        "--flash",
        f.image.to_str().unwrap(),
        "--run",
        f.run.to_str().unwrap(),
        "--data",
        f.root.to_str().unwrap(),
        "--sequence",
        "07",
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains(f.root.join("sequences").join("07").to_str().unwrap()), "{stderr}");
}

/// The translation figure: a motion at least as large as the median is judged
/// against its own length, a standstill against the median length, and a
/// missing or mismatched set of motions gives NaN (which breaks the bound).
#[test]
fn the_translation_error_is_relative_to_the_motion_or_the_median_motion() {
    let burn = [[0.02, 0.0, 0.0], [0.0, 0.03, 0.0], [0.0, 0.0, 0.04]];
    let err = |k: usize, e: f32| {
        let mut core = burn;
        core[k][0] += e;
        translation_rel_err_max(&core, &burn)
    };
    assert!((err(2, 0.0004) - 0.01).abs() < 1e-6, "a large motion is judged against itself");
    assert!((err(1, 0.0003) - 0.01).abs() < 1e-6, "the median motion is judged against itself");
    assert!((err(0, 0.0003) - 0.01).abs() < 1e-6, "a motion below the median is judged against the median");
    assert_eq!(translation_rel_err_max(&burn, &burn), 0.0);

    // The vehicle stands still in one of five snippets; the core's f16 error
    // there is an absolute one (2e-5), as on every other motion.
    let mut burn = vec![[0.02f32, 0.001, 0.0]; 5];
    burn[2] = [1e-5, 0.0, 0.0];
    let core: Vec<[f32; 3]> = burn.iter().map(|t| [t[0] + 2e-5, t[1], t[2]]).collect();
    let e = translation_rel_err_max(&core, &burn);
    assert!(e <= TRANS_REL_BOUND, "a standstill fails the bound: {e:e}");
    assert!((e - 2e-5 / (0.02f64.powi(2) + 1e-6).sqrt()).abs() < 1e-6, "{e:e}");
    let wrong: Vec<[f32; 3]> = burn.iter().map(|t| [t[0] * 1.01, t[1], t[2]]).collect();
    assert!(translation_rel_err_max(&wrong, &burn) > TRANS_REL_BOUND, "a 1 % error on every motion passes");

    assert!(translation_rel_err_max(&[], &[]).is_nan());
    assert!(translation_rel_err_max(&core[..4], &burn).is_nan());
    let mut bad = core.clone();
    bad[3][1] = f32::NAN;
    assert!(translation_rel_err_max(&bad, &burn).is_nan(), "a non-finite core motion shows as NaN");
}
