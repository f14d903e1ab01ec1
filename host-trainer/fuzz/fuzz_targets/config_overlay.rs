//! `dpvo train --config FILE`: the file's text laid over the shipped
//! recipe's config. A typed error, or a config that validates as the
//! command-line flags do and that the overlay of its own JSON leaves as it
//! is (what `config.json` records is what trains).
#![no_main]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use dpvo_core::spec::Preset;
use dpvo_core::NetSpec;
use dpvo_trainer::learn::train::config::apply_config_text;
use dpvo_trainer::learn::train::TrainConfig;
use libfuzzer_sys::fuzz_target;

/// The base: `tiny` with the shipped recipe's `models/tiny.recipe.json`.
fn base() -> &'static TrainConfig {
    static BASE: OnceLock<TrainConfig> = OnceLock::new();
    BASE.get_or_init(|| {
        let recipe = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/tiny.recipe.json");
        let text = std::fs::read_to_string(recipe).expect("the shipped recipe");
        let config = TrainConfig::new(&NetSpec::preset(Preset::Tiny), PathBuf::from("data"), vec!["00".into()]);
        apply_config_text(config, Path::new(recipe), &text).expect("the shipped recipe applies")
    })
}

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.json");
    let Ok(config) = apply_config_text(base().clone(), path, &String::from_utf8_lossy(data)) else { return };
    config.validate().expect("an applied config validates");
    let json = serde_json::to_string(&config).expect("a config serialises");
    let again = apply_config_text(config, path, &json).expect("a config's own JSON applies");
    assert_eq!(serde_json::to_string(&again).expect("serialises"), json, "the overlay of a config's own JSON changed it");
});
