//! `exp.toml` text → `ExperimentConfig` (serde + `validate`) → TOML → again.
//!
//! Covers `pipeline::config::ExperimentConfig::from_toml_str` (TOML syntax,
//! `deny_unknown_fields`, types, the error's line number from the span) and
//! `validate`, then the accessors the stages call, and that a configuration
//! we accept is written by `to_toml` into text that we accept again, equal.
#![no_main]

use std::path::Path;

use issgeo::camera::OrientationMode;
use issgeo::pipeline::ExperimentConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("exp.toml");
    let Ok(cfg) = ExperimentConfig::from_toml_str(text, path) else {
        return;
    };
    let _ = cfg.validate(path);
    let _ = cfg.time_offset().validate();
    let _ = cfg.orbit.earth_model();
    let _ = cfg.gcp.dense_options();
    let _ = cfg.fixed_pointing(OrientationMode::North);
    let _ = cfg.fixed_pointing(OrientationMode::Forward);
    let written = match cfg.to_toml() {
        Ok(t) => t,
        Err(e) => panic!("an accepted config does not serialise: {e}"),
    };
    match ExperimentConfig::from_toml_str(&written, path) {
        Ok(again) => assert!(again == cfg, "config changed on the round trip:\n{written}"),
        Err(e) => panic!("written config does not parse back: {e}\n{written}"),
    }
});
