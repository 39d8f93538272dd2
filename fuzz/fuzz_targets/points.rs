//! QGIS georeferencer `.points` text → rows → written again → read again.
//!
//! Covers `gcp::points::parse_points` (the `#CRS:` line, the header, extra
//! columns, number syntax, duplicate merging) and, for every accepted file,
//! that `format_points` can write it and that the written text parses back
//! to the same rows: a file we accept must survive our own round trip.
#![no_main]

use std::path::Path;

use issgeo::gcp::points::{format_points, parse_points};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz.points");
    let Ok(file) = parse_points(text, path) else {
        return;
    };
    let _ = file.enabled_gcps();
    // The writer may refuse what it cannot represent (an error, not a panic);
    // what it writes must read back with the same numbers.
    let Ok(written) = format_points(&file) else {
        return;
    };
    let again = match parse_points(&written, path) {
        Ok(f) => f,
        Err(e) => panic!("written .points does not parse back: {e}\n{written}"),
    };
    assert_eq!(
        again.rows.len(),
        file.rows.len(),
        "row count changed\n{written}"
    );
    for (a, b) in file.rows.iter().zip(&again.rows) {
        for (x, y) in [
            (a.map_x, b.map_x),
            (a.map_y, b.map_y),
            (a.source_x, b.source_x),
            (a.source_y, b.source_y),
        ] {
            let same = x == y || (x.is_nan() && y.is_nan());
            assert!(same, "{x} became {y} on the round trip\n{written}");
        }
        assert_eq!(a.enable, b.enable);
    }
});
