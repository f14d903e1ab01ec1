//! The C interface (`core/capi`, `libdpvo`) from the languages it is for:
//! the C example (`tests/c/dpvo_run.c`, under AddressSanitizer and UBSan),
//! the same program through the C++ wrapper (`tests/c/dpvo_run.cpp`,
//! `core/capi/include/dpvo.hpp`) and the Python `ctypes` example
//! (`tests/python/dpvo_ctypes.py`) write the same `poses.txt` and depth PNGs,
//! byte for byte, as `dpvo run` on the same frames: a synthetic RGB sequence
//! at a size other than the network's (and the same with one frame that does
//! not decode, for C and C++), and real gray KITTI frames with the shipped
//! image. The bad-input program (`tests/c/bad_inputs.c`) passes under
//! valgrind, which sees every store the library makes.
//!
//! Needs `cc`, `c++`, libpng's headers, `valgrind` and `python3` (`.ci/run`
//! installs them); see [`tools_present`] for what happens where
//! they are missing.

use std::path::{Path, PathBuf};
use std::process::Command;

use dpvo_tests::{arrange_kitti_gray, files_present, repo, run_args, small_spec, tools_present, tree, write_flash};
use dpvo_trainer::commands::run::run_sequence;
use dpvo_trainer::datasets::synth::{write_sequence, SceneKind, SynthConfig};

/// AddressSanitizer checks every access; its leak checker, which needs
/// ptrace and fails in some containers, is off (the examples free what they
/// allocate, but a leak is not what these tests are about).
const ASAN_OPTIONS: &str = "detect_leaks=0:abort_on_error=0:halt_on_error=1";

/// Builds `libdpvo.a` and `libdpvo.so` (release) in their own target
/// directory (the test's own cargo holds the workspace's); returns the
/// directory that holds them.
fn build_library() -> PathBuf {
    let target_dir = repo().join("target/capi");
    let status = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(repo())
        .args(["build", "--release", "--quiet", "-p", "dpvo-capi"])
        .env("CARGO_TARGET_DIR", &target_dir)
        .status()
        .expect("cargo runs");
    assert!(status.success(), "dpvo-capi builds");
    target_dir.join("release")
}

/// Compiles `source` with `compiler` against the static library into `out`.
fn compile(compiler: &str, source: &str, lib: &Path, out: &Path, extra: &[&str]) {
    let include = repo().join("core/capi/include");
    let output = Command::new(compiler)
        .args(["-O1", "-g", "-Wall", "-Wextra", "-Werror"])
        .args(extra)
        .arg("-I")
        .arg(&include)
        .arg(repo().join(source))
        .arg(lib.join("libdpvo.a"))
        .args(["-lpng", "-lm", "-lpthread", "-ldl", "-o"])
        .arg(out)
        .output()
        .expect("compiler runs");
    assert!(output.status.success(), "{compiler} {source}:\n{}", String::from_utf8_lossy(&output.stderr));
}

/// `poses.txt` and `depth/*.png` of a run.
fn shared_outputs(out: &Path) -> Vec<(String, Vec<u8>)> {
    tree(out).into_iter().filter(|(p, _)| p == "poses.txt" || (p.starts_with("depth/") && p.ends_with(".png"))).collect()
}

/// `other`'s `poses.txt` and depth PNGs are `host`'s, which are `files` files.
fn assert_same(host: &Path, other: &Path, who: &str, files: usize) {
    let (a, b) = (shared_outputs(host), shared_outputs(other));
    assert_eq!(a.len(), files, "dpvo run wrote poses.txt and a depth PNG per decodable frame");
    assert_eq!(a.iter().map(|f| &f.0).collect::<Vec<_>>(), b.iter().map(|f| &f.0).collect::<Vec<_>>(), "{who}: files");
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs between dpvo run and {who}");
    }
}

fn run(cmd: &mut Command, who: &str) {
    let out = cmd.output().expect("program runs");
    assert!(out.status.success(), "{who} failed ({}):\n{}", out.status, String::from_utf8_lossy(&out.stderr));
}

/// The frames of sequence 00 under `data` as netpbm files (P6, or P5 for
/// gray frames) in `dir`, for the Python example.
fn netpbm_frames(data: &Path, dir: &Path) -> Vec<PathBuf> {
    std::fs::create_dir_all(dir).unwrap();
    let seq = data.join("sequences/00");
    let images = if seq.join("image_2").is_dir() { seq.join("image_2") } else { seq.join("image_0") };
    let mut files: Vec<_> = std::fs::read_dir(&images).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    files
        .iter()
        .map(|png| {
            let img = image::open(png).unwrap();
            let (magic, bytes) = match img.color() {
                image::ColorType::L8 => ("P5", img.into_luma8().into_raw()),
                _ => ("P6", img.into_rgb8().into_raw()),
            };
            let (w, h) = image::image_dimensions(png).unwrap();
            let path = dir.join(png.file_stem().unwrap()).with_extension("pnm");
            let mut file = format!("{magic}\n{w} {h}\n255\n").into_bytes();
            file.extend_from_slice(&bytes);
            std::fs::write(&path, file).unwrap();
            path
        })
        .collect()
}

/// Every example on one sequence against `dpvo run`, which writes `files`
/// files (`poses.txt` and the depth PNGs); the Python example where `python`.
fn examples_match_dpvo_run(flash: &Path, data: &Path, files: usize, python: bool, lib: &Path, bins: &Path, work: &Path) {
    let host = work.join("host");
    run_sequence(&run_args(flash, data, "00", &host, 1)).expect("dpvo run succeeds");
    for (bin, who) in [("dpvo_run_c", "the C example"), ("dpvo_run_cpp", "the C++ example")] {
        let out = work.join(bin);
        run(Command::new(bins.join(bin)).arg(flash).arg(data).arg("00").arg(&out).env("ASAN_OPTIONS", ASAN_OPTIONS), who);
        assert_same(&host, &out, who, files);
    }
    if python && tools_present(&["python3"], None) {
        let out = work.join("python");
        let frames_pnm = netpbm_frames(data, &work.join("pnm"));
        run(
            Command::new("python3")
                .arg(repo().join("tests/python/dpvo_ctypes.py"))
                .arg(lib.join("libdpvo.so"))
                .arg(flash)
                .arg(&out)
                .args(&frames_pnm),
            "the Python example",
        );
        assert_same(&host, &out, "the Python example", files);
    }
}

#[test]
fn c_cpp_and_python_examples_write_dpvo_runs_bytes() {
    if !tools_present(&["cc", "c++"], None) || !files_present(&["/usr/include/png.h"]) {
        return;
    }
    let lib = build_library();
    let dir = tempfile::tempdir().unwrap();
    let bins = dir.path();
    let sanitizers = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"];
    compile("cc", "tests/c/dpvo_run.c", &lib, &bins.join("dpvo_run_c"), &[&["-std=c11"][..], &sanitizers].concat());
    compile("c++", "tests/c/dpvo_run.cpp", &lib, &bins.join("dpvo_run_cpp"), &[&["-std=c++17"][..], &sanitizers].concat());

    // Synthetic RGB frames at 96×40, resized to the 64×32 network.
    let flash = write_flash(dir.path(), &small_spec(), 21);
    let data = dir.path().join("synth");
    let cfg = SynthConfig { scene: SceneKind::Tunnel, frames: 7, seed: 12, width: 96, height: 40, movers: 1, abrupt: false };
    write_sequence(&cfg, &data, "00", false).unwrap();
    examples_match_dpvo_run(&flash, &data, 8, true, &lib, bins, &dir.path().join("synth-out"));

    // The same with frame 3 cut short: a missing frame to `dpvo run` and to
    // the C and C++ examples alike (no depth file, the last good pose).
    let frame = data.join("sequences/00/image_2/000003.png");
    let bytes = std::fs::read(&frame).unwrap();
    std::fs::write(&frame, &bytes[..64]).unwrap();
    examples_match_dpvo_run(&flash, &data, 7, false, &lib, bins, &dir.path().join("cut-out"));

    // Real gray KITTI frames at 1241×376 with the shipped image (its
    // mirror average and photometric refinement as shipped).
    let kitti = dir.path().join("kitti");
    arrange_kitti_gray(&kitti, "00", 4);
    examples_match_dpvo_run(&repo().join("models/tiny.dpvo"), &kitti, 5, true, &lib, bins, &dir.path().join("kitti-out"));
}

#[test]
fn bad_inputs_through_the_c_interface_under_valgrind() {
    if !tools_present(&["cc", "valgrind"], None) {
        return;
    }
    let lib = build_library();
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join("bad_inputs");
    compile("cc", "tests/c/bad_inputs.c", &lib, &bin, &["-std=c11"]);
    let flash = write_flash(dir.path(), &small_spec(), 4);
    run(Command::new("valgrind").args(["--error-exitcode=99", "--quiet"]).arg(&bin).arg(&flash), "bad_inputs under valgrind");
    // And the same program under AddressSanitizer, which checks its own side.
    let asan = dir.path().join("bad_inputs_asan");
    compile("cc", "tests/c/bad_inputs.c", &lib, &asan, &["-std=c11", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]);
    run(Command::new(&asan).arg(&flash).env("ASAN_OPTIONS", ASAN_OPTIONS), "bad_inputs under AddressSanitizer");
}
