//! Fault injection and bad input: every tried bit flip of the flash image
//! (a spread of ~50 positions over header, tensor table and payload) is
//! refused at boot with exit 2 and the core's message, never a panic; a
//! 1 KiB arena is refused with the core's arena error; missing or broken
//! inputs are named; numbers it would allocate or sleep on, a FIFO as the
//! image and a blocked output are refused with exit 2.

mod common;

use std::path::Path;

use dpvo_core::flash_image::{ENTRY_LEN, HEADER_LEN};

struct Fixture {
    _tmp: tempfile::TempDir,
    flash: std::path::PathBuf,
    data: std::path::PathBuf,
    out: std::path::PathBuf,
    len: usize,
}

fn fixture(frames: usize) -> Fixture {
    let tmp = tempfile::tempdir().unwrap();
    let spec = common::small_spec();
    let flash = common::write_flash(tmp.path(), &spec, 21);
    let len = std::fs::metadata(&flash).unwrap().len() as usize;
    let data = tmp.path().join("data");
    common::write_sequence(&data, "00", frames, 64, 32, false);
    let out = tmp.path().join("out");
    Fixture { _tmp: tmp, flash, data, out, len }
}

fn bit_positions(len: usize, tensors: usize) -> Vec<u64> {
    let table_end = HEADER_LEN + tensors * ENTRY_LEN;
    let mut bytes: Vec<usize> = vec![0, 3, 4, 6, 8, 12, 13, 16, 19, 20, 24, 28, 32, 44, 48, 52, 60, 100, 127, 128, 159];
    // Tensor table: ids, dtypes, ranks, dims, offsets, lengths of a few entries.
    for e in [0, 1, tensors / 2, tensors - 1] {
        for f in [0, 2, 3, 4, 20, 24, 28] {
            bytes.push(HEADER_LEN + e * ENTRY_LEN + f);
        }
    }
    // Padding after the table, then payload spread evenly, and the last byte.
    bytes.push(table_end);
    for i in 0..12 {
        bytes.push(table_end + 64 + i * (len - table_end - 65) / 11);
    }
    bytes.push(len - 1);
    bytes.sort_unstable();
    bytes.dedup();
    bytes.iter().enumerate().map(|(i, &b)| (b * 8 + i % 8) as u64).collect()
}

#[test]
fn every_flipped_bit_is_refused_at_boot() {
    let f = fixture(3);
    let img_bytes = std::fs::read(&f.flash).unwrap();
    let tensors = dpvo_core::FlashImage::new_checked(&img_bytes).unwrap().tensor_count();
    // The clean image boots and runs.
    let ok = common::fw_run(&f.flash, &f.data, &f.out, &[]);
    assert_eq!(common::json(&ok)["frames"], 3);

    let bits = bit_positions(f.len, tensors);
    assert!(bits.len() >= 45, "{} positions", bits.len());
    for bit in bits {
        let k = bit.to_string();
        let out = f.out.join(format!("flip{bit}"));
        let o = common::fw_run(&f.flash, &f.data, &out, &["--flip-bit", &k]);
        common::assert_refused(&o, &format!("bit {bit} (byte {})", bit / 8));
        let err = common::stderr(&o);
        assert!(err.contains("flash image refused") && err.contains("model.dpvo"), "bit {bit}: {err}");
        assert!(!out.exists(), "bit {bit}: a refused boot writes nothing");
    }
    // A bit past the image is a usage error, named.
    let o = common::fw_run(&f.flash, &f.data, &f.out, &["--flip-bit", &(f.len * 8).to_string()]);
    common::assert_refused(&o, "flip past the end");
}

#[test]
fn crc_flip_says_corrupted() {
    let f = fixture(3);
    // Bit 3 of payload byte len/2: only the CRC can catch it.
    let bit = ((f.len / 2) * 8 + 3).to_string();
    let o = common::fw_run(&f.flash, &f.data, &f.out, &["--flip-bit", &bit]);
    common::assert_refused(&o, "payload flip");
    assert!(common::stderr(&o).contains("CRC mismatch"), "{}", common::stderr(&o));
}

#[test]
fn a_one_kib_arena_is_refused() {
    let f = fixture(3);
    let o = common::fw_run(&f.flash, &f.data, &f.out, &["--arena-bytes", "1024"]);
    common::assert_refused(&o, "1 KiB arena");
    let err = common::stderr(&o);
    assert!(err.contains("arena too small") && err.contains("got 1024"), "{err}");
    // A generous arena is fine and reported as such.
    let o = common::fw_run(&f.flash, &f.data, &f.out, &["--arena-bytes", "10000000"]);
    let j = common::json(&o);
    assert_eq!(j["arena_bytes"], 10_000_000);
    assert!(j["arena_bytes_used"].as_u64().unwrap() < 10_000_000);
}

fn assert_names(o: &std::process::Output, what: &str, path: &Path) {
    common::assert_refused(o, what);
    let err = common::stderr(o);
    assert!(err.contains(&path.display().to_string()), "{what}: message does not name {}: {err}", path.display());
}

#[test]
fn bad_inputs_are_named_with_exit_2() {
    let f = fixture(4);
    let missing = f.data.join("nowhere");
    assert_names(&common::fw_run(&f.flash, &missing, &f.out, &[]), "missing data dir", &missing);

    let o = common::fw(&[
        "run",
        "--flash",
        f.flash.to_str().unwrap(),
        "--data",
        f.data.to_str().unwrap(),
        "--sequence",
        "07",
        "--out",
        f.out.to_str().unwrap(),
    ]);
    assert_names(&o, "missing sequence", &f.data.join("sequences").join("07"));

    let no_flash = f.data.join("none.dpvo");
    assert_names(&common::fw_run(&no_flash, &f.data, &f.out, &[]), "missing flash", &no_flash);

    let not_flash = f.data.join("sequences/00/image_2/000000.png");
    assert_names(&common::fw_run(&not_flash, &f.data, &f.out, &[]), "a PNG as flash", &not_flash);

    common::assert_refused(&common::fw_run(&f.flash, &f.data, &f.out, &["--drop-frames", "1.5"]), "drop 1.5");
    common::assert_refused(&common::fw_run(&f.flash, &f.data, &f.out, &["--fps", "0"]), "fps 0");
    common::assert_refused(&common::fw(&["run", "--flash"]), "usage");

    // An unreadable frame is named and run as a missing frame, as `dpvo run` runs it.
    let bad = f.data.join("sequences/00/image_2/000002.png");
    std::fs::write(&bad, b"not a png at all").unwrap();
    let o = common::fw_run(&f.flash, &f.data, &f.out, &[]);
    let err = common::stderr(&o);
    assert_eq!(o.status.code(), Some(0), "broken frame: {err}");
    assert!(err.contains("frame 2 skipped") && err.contains(&bad.display().to_string()), "broken frame: {err}");
    assert!(!f.out.join("depth/000002.png").exists(), "a depth map for the broken frame");

    // A gap in the numbering names the missing frame.
    std::fs::remove_file(&bad).unwrap();
    assert_names(&common::fw_run(&f.flash, &f.data, &f.out, &[]), "gap", &bad);
}

/// Numbers the device would allocate or sleep on are checked first: each is
/// refused with exit 2 before the output directory exists.
#[test]
fn unchecked_numbers_are_refused_before_anything_is_written() {
    let f = fixture(3);
    let cases: [&[&str]; 10] = [
        &["--arena-bytes", "18446744073709551615"],
        &["--arena-bytes", "100000000000"],
        &["--fps", "1e-300"],
        &["--fps", "1e-10"],
        &["--fps", "1e9"],
        &["--fps", "NaN"],
        &["--fps", "inf"],
        &["--threads", "0"],
        &["--threads", "99"],
        &["--frames", "0"],
    ];
    for extra in cases {
        let o = common::fw_run(&f.flash, &f.data, &f.out, extra);
        common::assert_refused(&o, &extra.join(" "));
        assert!(!f.out.exists(), "{}: the output directory was created", extra.join(" "));
    }
}

/// A FIFO given as the flash image is refused at once (reading it would block).
#[test]
fn a_fifo_as_flash_is_refused_without_blocking() {
    let f = fixture(3);
    let fifo = f.data.join("flash.fifo");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dpvo-fw"))
        .args(["run", "--flash", fifo.to_str().unwrap(), "--data", f.data.to_str().unwrap(), "--sequence", "00", "--out"])
        .arg(&f.out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > std::time::Duration::from_secs(30) {
            child.kill().unwrap();
            panic!("dpvo-fw blocked on a FIFO flash image");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    assert_names(&o, "FIFO flash", &fifo);
}

/// An output that cannot be renamed into place (a directory where
/// `report.json` goes) is an exit-2 error naming it, and leaves no temporary file.
#[test]
fn a_blocked_output_is_named_and_leaves_no_temporary_file() {
    let f = fixture(3);
    let blocked = f.out.join("report.json");
    std::fs::create_dir_all(blocked.join("in-the-way")).unwrap();
    let o = common::fw_run(&f.flash, &f.data, &f.out, &[]);
    assert_names(&o, "report.json blocked", &blocked);
    let left: Vec<_> = std::fs::read_dir(&f.out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}
