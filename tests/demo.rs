//! `issgeo demo`, the README's first command, end to end on the bundled
//! sample: a synthetic timelapse scored against its truth, and the real
//! photo ISS029-E-28787 (2011-10-18 07:21:36 UTC, Nikon D3S at 17 mm, the
//! US Midwest with Chicago and Lake Michigan under partial cloud and
//! aurora) with the TLE 19 h before it. A second run redoes nothing.

use std::path::Path;

use issgeo_suite::run_issgeo;

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn demo_runs_the_whole_pipeline_on_the_bundled_sample_and_reruns_for_free() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = run_issgeo(
        &["demo", "--out", out.to_str().unwrap(), "--frames", "2"],
        dir.path(),
    );
    assert!(o.success, "{}\n{}", o.stdout, o.stderr);
    println!("{}", o.stdout);

    // The synthetic timelapse: every frame georeferenced, and accurate.
    let synth = out.join("synthetic");
    for id in ["ISS999-E-000001", "ISS999-E-000002"] {
        for f in [
            format!("geo/{id}_rect.tif"),
            format!("geo/{id}.vrt"),
            format!("gcps/{id}.points"),
        ] {
            assert!(synth.join(&f).is_file(), "{f} missing:\n{}", o.stdout);
        }
    }
    let eval = json(&synth.join("eval.json"));
    let below_60: Vec<f64> = eval["pooled_everywhere"]["bands"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|b| b["hi_deg"].as_f64().unwrap_or(90.0) <= 60.0)
        .map(|b| b["median_m"].as_f64().unwrap_or(f64::INFINITY))
        .collect();
    assert_eq!(below_60.len(), 2, "{eval}");
    assert!(below_60.iter().all(|&m| m < 150.0), "medians {below_60:?}");

    // The real photo: georeferenced and lined up with the night lights.
    let real = out.join("real-ISS029-E-28787");
    let status = json(&real.join("status.json"));
    let f = &status["frames"]["ISS029-E-28787"];
    assert_eq!(f["state"], "ok", "{status}");
    let ncc = f["metrics"]["ncc_viirs"].as_f64().unwrap();
    let (rgba, grid) = issgeo_suite::read_rgba_geotiff(&real.join("geo/ISS029-E-28787_rect.tif"));
    // The default reference, read as the georeferencing stage reads it: the
    // grid's own window for the status value, a wider one for the shifts.
    let reference = issgeo::texture::Reference::open(&issgeo_suite::data(
        issgeo::pipeline::context::DEFAULT_REFERENCE,
    ))
    .unwrap();
    let (bounds, texel) = issgeo::texture::grid_region(&grid);
    let ncc_on = |tex: &issgeo::texture::Texture, g: &issgeo::warp::GeoGrid| {
        issgeo::eval::reference_ncc(&rgba, &issgeo::eval::reference_on_grid(tex, g))
            .unwrap()
            .ncc
    };
    let n0 = ncc_on(&reference.texture_for_region(bounds, texel).unwrap(), &grid);
    let m = 0.7f64.to_radians();
    let wide = reference
        .texture_for_region(
            (bounds.0 - m, bounds.1 + m, bounds.2 - m, bounds.3 + m),
            texel,
        )
        .unwrap();
    let at = |dlon: f64, dlat: f64| {
        let g = issgeo::warp::GeoGrid {
            lon0_deg: grid.lon0_deg + dlon,
            lat0_deg: grid.lat0_deg + dlat,
            ..grid
        };
        ncc_on(&wide, &g)
    };
    assert!((n0 - ncc).abs() < 1e-6, "{n0} vs status {ncc}");
    // The log-luminance NCC is clearly positive, and over reference shifts
    // of up to ±0.6° (≈ 50–65 km) it peaks within one step (0.2°) of none.
    assert!(n0 > 0.2, "NCC {n0}");
    let steps: Vec<f64> = (-3..=3).map(|k| 0.2 * k as f64).collect();
    let mut best = (f64::MIN, 0.0, 0.0);
    for &dlat in &steps {
        for &dlon in &steps {
            let v = at(dlon, dlat);
            if v > best.0 {
                best = (v, dlon, dlat);
            }
        }
    }
    println!("real photo: NCC {n0:.3}; peak {best:?} (ncc, dlon, dlat)");
    assert!(
        best.1.abs() <= 0.21 && best.2.abs() <= 0.21,
        "peak at {best:?}"
    );

    // A second run finds everything up to date and leaves the outputs alone.
    let watched = [
        synth.join("geo/ISS999-E-000001_rect.tif"),
        synth.join("gcps/ISS999-E-000002.points"),
        synth.join("sim/ISS999-E-000001_sim.png"),
        synth.join("clock.json"),
        synth.join("orientation.json"),
        real.join("geo/ISS029-E-28787_rect.tif"),
        real.join("geo2/ISS029-E-28787_rect.tif"),
    ];
    let mtime = |p: &Path| {
        std::fs::metadata(p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .modified()
            .unwrap()
    };
    let before: Vec<_> = watched.iter().map(|p| mtime(p)).collect();
    let again = run_issgeo(
        &["demo", "--out", out.to_str().unwrap(), "--frames", "2"],
        dir.path(),
    );
    assert!(again.success, "{}", again.stderr);
    for (p, t) in watched.iter().zip(&before) {
        assert_eq!(mtime(p), *t, "{} was redone", p.display());
    }
    for dir in [&synth, &real] {
        assert!(dir.join("report/index.html").is_file());
    }
}
