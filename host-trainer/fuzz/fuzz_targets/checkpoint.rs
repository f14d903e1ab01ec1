//! The checkpoint reader of `--resume`, `export`, `check` and `average`.
//! The input is first read as a checkpoint as it is; then it is taken as
//! edits to the project's golden checkpoint (`tests/fixtures/trained-3-steps`,
//! a small network after 3 steps, with Adam's state): a cut (u32 bytes off
//! the end), then 5-byte edits (u32 offset, the byte written there). The
//! edited file's CRC-32 is rewritten to match, so that the edits reach the
//! sections, the state, and Burn's records of the networks and of Adam.
//! Every read returns a typed error or a checkpoint; none panics, and the
//! unedited fixture restores.
//!
//! Each input's restore builds tracked (autodiff) parameters that no
//! backward pass uses. Burn 0.22 frees the graph entries of such tensors
//! only when some backward pass runs (its sweep of orphaned entries;
//! tracel-ai/burn#4970), so without one every restore stays in memory, about
//! 0.3 MB here, until libFuzzer's RSS limit stops the campaign. After each
//! restore the target runs a backward pass through one scalar to sweep them,
//! as a training step does.
#![no_main]

use std::path::Path;

use burn::tensor::{Device, Tensor};
use dpvo_trainer::learn::train::{adam, checkpoint, read_run_config, restore_checkpoint, Nets};
use libfuzzer_sys::fuzz_target;

const RUN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/trained-3-steps");
const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

struct Fixture {
    bytes: Vec<u8>,
    config: dpvo_trainer::learn::train::TrainConfig,
    nets: Nets,
    device: Device,
}

thread_local! {
    static FIXTURE: Fixture = {
        let run = Path::new(RUN);
        let (config, spec) = read_run_config(run).expect("the fixture's config");
        let device = Device::flex().autodiff();
        let nets = Nets::init(&config, &spec, &device);
        let bytes = std::fs::read(run.join("checkpoint.bin")).expect("the fixture's checkpoint");
        Fixture { bytes, config, nets, device }
    };
}

fn u32_at(b: &[u8]) -> u32 {
    u32::from_le_bytes(b.try_into().expect("4 bytes"))
}

fuzz_target!(|data: &[u8]| {
    let raw_state = checkpoint::state(data);
    let raw = checkpoint::parse(data);
    assert_eq!(raw_state.is_ok(), raw.is_ok(), "state and parse disagree on a checkpoint");
    FIXTURE.with(|f| {
        let mut bytes = f.bytes.clone();
        if data.len() >= 4 {
            let cut = u32_at(&data[..4]) as usize % (bytes.len() + 1);
            bytes.truncate(bytes.len() - cut);
            for edit in data[4..].chunks_exact(5) {
                if !bytes.is_empty() {
                    let at = u32_at(&edit[..4]) as usize % bytes.len();
                    bytes[at] = edit[4];
                }
            }
            if bytes.len() >= 16 {
                let end = bytes.len() - 4;
                let (body, tail) = bytes.split_at_mut(end);
                tail.copy_from_slice(&CRC.checksum(body).to_le_bytes());
            }
        }
        let restored = restore_checkpoint(f.nets.clone(), adam(&f.config), &bytes, Path::new("checkpoint.bin"));
        if bytes == f.bytes {
            assert!(restored.is_ok(), "the golden checkpoint does not restore: {:?}", restored.err());
        }
        drop(restored);
        let _ = Tensor::<1>::zeros([1], &f.device).require_grad().sum().backward();
    });
});
