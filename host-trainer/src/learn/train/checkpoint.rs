//! `RUN/checkpoint.bin` (and `RUN/best/checkpoint.bin`): magic `DPVOCKPT`,
//! a u32 version (2), then three sections, each a u64 length and its bytes:
//! the state ([`CkptState`] as JSON), both networks (Burn's burnpack record)
//! and Adam's state (burnpack); then the CRC-32 (ISO-HDLC) of every byte
//! before it. All integers little-endian. A flipped bit or a truncation
//! anywhere is refused by every reader ([`parse`], [`state`]). Version 1,
//! written before the checksum, is still read, without one.
//!
//! A run with `keep_checkpoints` also keeps every checkpoint it writes as
//! `RUN/checkpoints/step-NNNNNN.bin` (the step, six digits or more), for
//! `dpvo average`.

use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

const MAGIC: &[u8; 8] = b"DPVOCKPT";
/// The version written: sections, then the CRC-32.
const VERSION: u32 = 2;
/// The version before the checksum, still read.
const VERSION_UNCHECKED: u32 = 1;
const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// What a checkpoint stores beside the weights and Adam's state: data order
/// and augmentation are functions of `(seed, step)`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CkptState {
    /// Training steps done.
    pub step: u64,
    /// The run's seed.
    pub seed: u64,
}

/// The bytes of a checkpoint of `state`, the networks' record `model` and the
/// optimizer's `opt`.
pub fn encode(state: &CkptState, model: &[u8], opt: &[u8]) -> serde_json::Result<Vec<u8>> {
    let json = serde_json::to_vec(state)?;
    let mut out = Vec::with_capacity(64 + json.len() + model.len() + opt.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    for part in [&json[..], model, opt] {
        out.extend_from_slice(&(part.len() as u64).to_le_bytes());
        out.extend_from_slice(part);
    }
    let crc = CRC.checksum(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(out)
}

/// Splits a checkpoint into its state, networks and optimizer sections; the
/// error names what is wrong (magic, version, a truncated section, the
/// checksum, the state).
pub fn parse(b: &[u8]) -> Result<(CkptState, Vec<u8>, Vec<u8>), String> {
    let [state, model, opt] = sections(b)?;
    Ok((decode_state(state)?, model.to_vec(), opt.to_vec()))
}

/// The state section of a checkpoint alone (its step and seed), without
/// copying the networks; errors as [`parse`]'s.
pub fn state(b: &[u8]) -> Result<CkptState, String> {
    decode_state(sections(b)?[0])
}

fn decode_state(json: &[u8]) -> Result<CkptState, String> {
    serde_json::from_slice(json).map_err(|e| format!("state: {e}"))
}

/// The three sections of a checkpoint, borrowed.
fn sections(b: &[u8]) -> Result<[&[u8]; 3], String> {
    if b.len() < 12 || &b[..8] != MAGIC {
        return Err("not a dpvo checkpoint (bad magic)".into());
    }
    let version = u32::from_le_bytes(b[8..12].try_into().expect("4 bytes"));
    let b = match version {
        VERSION => {
            if b.len() < 16 {
                return Err("truncated before the checksum".into());
            }
            let (body, tail) = b.split_at(b.len() - 4);
            let stored = u32::from_le_bytes(tail.try_into().expect("4 bytes"));
            let crc = CRC.checksum(body);
            if crc != stored {
                return Err(format!("corrupted or truncated (CRC-32 {crc:08x}, stored {stored:08x})"));
            }
            body
        }
        VERSION_UNCHECKED => b,
        _ => return Err(format!("checkpoint version {version}, expected {VERSION}")),
    };
    let mut at = 12;
    let mut parts: [&[u8]; 3] = [&[]; 3];
    for (part, what) in parts.iter_mut().zip(["state", "model", "optimizer"]) {
        if b.len() < at + 8 {
            return Err(format!("truncated before the {what} section"));
        }
        let n = u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes")) as usize;
        at += 8;
        if b.len() < at.saturating_add(n) {
            return Err(format!("truncated {what} section"));
        }
        *part = &b[at..at + n];
        at += n;
    }
    if at != b.len() {
        return Err(format!("{} bytes after the optimizer section", b.len() - at));
    }
    Ok(parts)
}

/// The directory of kept checkpoints under a run.
pub const KEPT_DIR: &str = "checkpoints";

/// `RUN/checkpoints/step-NNNNNN.bin`: the kept checkpoint of `step`.
pub fn kept_path(run: &Path, step: u64) -> PathBuf {
    run.join(KEPT_DIR).join(format!("step-{step:06}.bin"))
}

/// The kept checkpoints of `run` as `(step, path)`, by step; empty when the
/// run keeps none. Files not named `step-N.bin` are ignored.
pub fn kept(run: &Path) -> std::io::Result<Vec<(u64, PathBuf)>> {
    let dir = run.join(KEPT_DIR);
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for entry in fs::read_dir(&dir)? {
        let path = entry?.path();
        let step = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("step-"))
            .and_then(|n| n.strip_suffix(".bin"))
            .and_then(|n| n.parse::<u64>().ok());
        if let Some(step) = step {
            out.push((step, path));
        }
    }
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kept_lists_step_files_by_step_and_ignores_others() {
        let dir = tempfile::tempdir().unwrap();
        assert!(kept(dir.path()).unwrap().is_empty(), "no checkpoints/ directory: none kept");
        for step in [1000, 250, 1_000_000] {
            let p = kept_path(dir.path(), step);
            fs::create_dir_all(p.parent().unwrap()).unwrap();
            fs::write(&p, b"x").unwrap();
        }
        fs::write(dir.path().join(KEPT_DIR).join("step-12.bin.tmp"), b"x").unwrap();
        fs::write(dir.path().join(KEPT_DIR).join("notes.txt"), b"x").unwrap();
        let steps: Vec<u64> = kept(dir.path()).unwrap().into_iter().map(|(s, _)| s).collect();
        assert_eq!(steps, vec![250, 1000, 1_000_000]);
        assert_eq!(kept_path(dir.path(), 250).file_name().unwrap(), "step-000250.bin");
    }

    #[test]
    fn encode_then_parse_gives_the_sections_back_and_damage_is_named() {
        let bytes = encode(&CkptState { step: 7, seed: 3 }, b"model", b"adam").unwrap();
        let (state, model, opt) = parse(&bytes).unwrap();
        assert_eq!((state.step, state.seed, &model[..], &opt[..]), (7, 3, &b"model"[..], &b"adam"[..]));
        assert_eq!(super::state(&bytes).unwrap().step, 7);
        assert!(super::state(&bytes[..bytes.len() - 1]).unwrap_err().contains("truncated"), "state() checks the whole file");
        assert!(parse(&bytes[..bytes.len() - 1]).unwrap_err().contains("truncated"));
        assert!(parse(b"DPVOCKPX\x01\0\0\0").unwrap_err().contains("magic"));
        let mut v3 = bytes.clone();
        v3[8] = 3;
        assert!(parse(&v3).unwrap_err().contains("version 3"));
    }

    /// Every single-bit flip, anywhere in the file, and every truncation is
    /// refused by both readers; a version-1 file (no checksum) still reads.
    #[test]
    fn every_flipped_bit_and_truncation_is_refused() {
        let bytes = encode(&CkptState { step: 9, seed: 1 }, &[7u8; 40], &[3u8; 24]).unwrap();
        for bit in 0..bytes.len() * 8 {
            let mut b = bytes.clone();
            b[bit / 8] ^= 1 << (bit % 8);
            assert!(parse(&b).is_err() && super::state(&b).is_err(), "bit {bit} accepted");
        }
        for len in 0..bytes.len() {
            assert!(parse(&bytes[..len]).is_err() && super::state(&bytes[..len]).is_err(), "truncation to {len} accepted");
        }
        assert!(parse(&bytes).is_ok());
        let mut v1 = bytes[..bytes.len() - 4].to_vec();
        v1[8] = 1;
        assert_eq!(super::state(&v1).unwrap().step, 9);
    }
}
