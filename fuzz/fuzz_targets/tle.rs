//! TLE text (2- or 3-line sets) → element sets → SGP4 states near the epoch.
//!
//! Covers `orbit::tle::parse_tle_text` (line classification, column and
//! checksum checks), `Ephemeris::from_tle_str` (range checks before the
//! sgp4 crate sees the numbers, which panics on some raw inputs: DESIGN.md
//! §8) and propagation of what was accepted.
#![no_main]

use std::path::Path;

use issgeo::orbit::{Ephemeris, default_max_gap};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let source = Path::new("fuzz.tle");
    let _ = issgeo::orbit::tle::parse_tle_text(text, source);
    if let Ok(eph) = Ephemeris::from_tle_str(text, source) {
        propagate_a_little(&eph);
    }
});

/// States at, and up to a day either side of, each set's epoch (a few sets
/// only: each propagation costs microseconds, the parse is what is fuzzed).
fn propagate_a_little(eph: &Ephemeris) {
    for set in eph.sets().iter().take(4) {
        for minutes in [-1440, -90, 0, 1, 90, 1440] {
            let t = set.epoch + chrono::Duration::minutes(minutes);
            if let Ok(s) = set.state_at(t) {
                let _ = s.subpoint(&issgeo::earth::EarthModel::Wgs84);
            }
            let _ = eph.state_at(t, default_max_gap());
        }
    }
    let _ = eph.span();
}
