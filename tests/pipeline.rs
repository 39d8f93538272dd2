//! The experiment pipeline end to end through the `issgeo` binary, on
//! synthetic timelapses with known truth (`issgeo synth`): orient,
//! simulate, match, georef, eval — the accuracy goal of the first
//! georeferencing, the clock offset, the output formats, and what happens to
//! broken frames in the middle of a timelapse.

use std::path::Path;

use issgeo_suite::run_issgeo;

fn ok(args: &[&str], cwd: &Path) -> String {
    let o = run_issgeo(args, cwd);
    assert!(
        o.success,
        "issgeo {args:?} failed ({:?})\nstdout:\n{}\nstderr:\n{}",
        o.code, o.stdout, o.stderr
    );
    o.stdout
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// (median, p95) of the pooled "everywhere" band `label` of eval.json.
fn band(eval: &serde_json::Value, label_lo: f64) -> (f64, f64, u64) {
    let bands = eval["pooled_everywhere"]["bands"]
        .as_array()
        .expect("pooled bands");
    let b = bands
        .iter()
        .find(|b| b["lo_deg"].as_f64() == Some(label_lo))
        .unwrap_or_else(|| panic!("no band from {label_lo}° in {eval}"));
    (
        b["median_m"].as_f64().unwrap_or(f64::NAN),
        b["p95_m"].as_f64().unwrap_or(f64::NAN),
        b["count"].as_u64().unwrap_or(0),
    )
}

#[test]
fn synthetic_timelapse_end_to_end_meets_the_accuracy_goal() {
    let dir = tempfile::tempdir().unwrap();
    let exp = dir.path().join("exp");
    let e = exp.to_str().unwrap();
    // 3 oblique 28 mm frames (pitch 50°), k1 = −0.01, camera clock 1.5 s
    // behind, blurred, noisy, JPEG; the search starts 20° wide around a guess.
    ok(&["synth", e, "--frames", "3"], dir.path());
    let out = ok(&["orient", e], dir.path());
    assert!(out.contains("search+refine"), "{out}");
    let o = json(&exp.join("orientation.json"));
    assert!((o["yaw_deg"].as_f64().unwrap() + 40.0).abs() < 0.5, "{o}");
    assert!((o["pitch_deg"].as_f64().unwrap() - 50.0).abs() < 0.7, "{o}");
    // First pass, then a second with the estimated clock offset.
    for _ in 0..2 {
        ok(&["simulate", e], dir.path());
        ok(&["match", e], dir.path());
    }
    let clock = json(&exp.join("clock.json"));
    let (dt, sigma) = (
        clock["offset_s"].as_f64().unwrap(),
        clock["sigma_s"].as_f64().unwrap(),
    );
    println!("clock offset {dt:.3} ± {sigma:.3} s (truth 1.5 s)");
    assert!(
        (dt - 1.5).abs() < 0.15 && sigma > 0.0 && sigma < 0.1,
        "{clock}"
    );
    let out = ok(&["georef", e], dir.path());
    assert!(out.contains("3 ok"), "{out}");
    let out = ok(&["eval", e], dir.path());
    println!("{out}");
    let eval = json(&exp.join("eval.json"));
    for lo in [0.0, 45.0] {
        let (median, p95, n) = band(&eval, lo);
        println!("band from {lo}°: {n} check points, median {median:.0} m, p95 {p95:.0} m");
        assert!(n > 1000, "{n} check points");
        assert!(
            median <= 150.0 && p95 <= 500.0,
            "band {lo}°: median {median} m, p95 {p95} m"
        );
    }

    // The outputs GIS users open.
    let id = "ISS999-E-000002";
    let points = std::fs::read_to_string(exp.join(format!("gcps/{id}.points"))).unwrap();
    let mut lines = points.lines();
    assert!(lines.next().unwrap().starts_with("#CRS: "));
    assert_eq!(
        lines.next().unwrap(),
        "mapX,mapY,sourceX,sourceY,enable,dX,dY,residual"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    assert!(rows.len() >= 1000, "{} GCPs", rows.len());
    assert!(rows.iter().all(|r| r[3] <= 0.0), "sourceY = −row");
    let loo: Vec<f64> = rows.iter().filter(|r| r[4] == 1.0).map(|r| r[7]).collect();
    assert!(
        loo.iter().any(|&r| r > 0.0),
        "leave-one-out residuals are real"
    );
    let mapping = std::fs::read_to_string(exp.join(format!("geo/{id}_pixel_mapping.csv"))).unwrap();
    assert!(mapping.starts_with("sourceX,sourceY,mapX,mapY,geoX,geoY"));
    let ds = gdal::Dataset::open(exp.join(format!("geo/{id}_rect.tif"))).unwrap();
    assert_eq!(ds.raster_count(), 4);
    assert_eq!(ds.spatial_ref().unwrap().auth_code().unwrap(), 4326);
    {
        use gdal::Metadata;
        // A COG with overviews and the frame's metadata tags.
        assert_eq!(
            ds.metadata_item("LAYOUT", "IMAGE_STRUCTURE").as_deref(),
            Some("COG")
        );
        assert!(ds.rasterband(1).unwrap().overview_count().unwrap() >= 1);
        let tag = |k: &str| {
            ds.metadata_item(k, "")
                .unwrap_or_else(|| panic!("no tag {k}"))
        };
        assert_eq!(tag("ISSGEO_VERSION"), env!("CARGO_PKG_VERSION"));
        assert_eq!(tag("ISSGEO_GEOREFERENCING"), "first");
        assert!(
            tag("ACQUISITION_TIME_UTC").starts_with("20"),
            "{}",
            tag("ACQUISITION_TIME_UTC")
        );
        assert!(tag("TLE_EPOCH_UTC").starts_with("20"));
        assert!(tag("FOCAL_LENGTH_MM").parse::<f64>().unwrap() > 0.0);
        let yaw: f64 = tag("POINTING_YAW_DEG").parse().unwrap();
        assert!((yaw + 40.0).abs() < 1.0, "yaw {yaw}");
        assert!(tag("POINTING_YAW_SIGMA_DEG").parse::<f64>().unwrap() > 0.0);
        assert_eq!(tag("QC_STATE"), "ok");
        assert!(tag("QC_NCC_VIIRS").parse::<f64>().is_ok());
        assert!(ds.metadata_item("CAMERA_MODEL", "").is_some());
    }
    let vrt = gdal::Dataset::open(exp.join(format!("geo/{id}.vrt"))).unwrap();
    assert!(vrt.gcps().len() >= 1000);
    assert!(exp.join(format!("geo/{id}_geoloc.vrt")).exists());
    assert!(exp.join("geo/ISS999-E-000001_compare.png").exists());
    assert!(exp.join("track.csv").exists());
    // A rerun finds everything up to date.
    let out = ok(&["match", e], dir.path());
    assert!(out.contains("(up to date)"), "{out}");

    // The products: a GeoPackage of the 3 frames, and STAC beside the COGs.
    ok(&["report", e], dir.path());
    let gpkg = gdal::Dataset::open(exp.join("geo/experiment.gpkg")).unwrap();
    {
        use gdal::vector::LayerAccess;
        let counts: Vec<(String, u64)> = gpkg
            .layers()
            .map(|l| (l.name(), l.feature_count()))
            .collect();
        assert_eq!(counts[0], ("frames".to_string(), 3), "{counts:?}");
        assert_eq!(counts[1], ("track".to_string(), 1), "{counts:?}");
        assert_eq!(counts[2], ("track_points".to_string(), 3), "{counts:?}");
        assert_eq!(counts[3].0, "gcps");
        assert!(counts[3].1 >= 3000, "{counts:?}");
    }
    let collection = json(&exp.join("geo/collection.json"));
    let items: Vec<&str> = collection["links"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|l| l["rel"] == "item")
        .map(|l| l["href"].as_str().unwrap())
        .collect();
    assert!(!items.is_empty(), "{collection}");
    for href in items {
        let item = json(&exp.join("geo").join(href));
        assert_eq!(item["stac_version"], "1.0.0");
        for a in item["assets"].as_object().unwrap().values() {
            let h = a["href"].as_str().unwrap();
            assert!(exp.join("geo").join(h).is_file(), "{h}");
        }
    }
}

#[test]
fn broken_frames_get_a_status_and_the_rest_of_the_timelapse_is_processed() {
    let dir = tempfile::tempdir().unwrap();
    let exp = dir.path().join("exp");
    let e = exp.to_str().unwrap();
    ok(
        &[
            "synth",
            e,
            "--frames",
            "5",
            "--size",
            "960x640",
            "--interval-s",
            "2",
        ],
        dir.path(),
    );
    // The pointing is known here: skip the search to keep the test short.
    let cfg = std::fs::read_to_string(exp.join("exp.toml")).unwrap();
    std::fs::write(
        exp.join("exp.toml"),
        cfg + "\n[orientation]\nrefine = false\nyaw_deg = -40.0\npitch_deg = 50.0\nroll_deg = 0.0\n",
    )
    .unwrap();
    let raw = exp.join("raw");
    // Frame 2 is missing, frame 3 is truncated, frame 4 is black (nothing to match).
    std::fs::remove_file(raw.join("ISS999-E-000002.JPG")).unwrap();
    let f3 = raw.join("ISS999-E-000003.JPG");
    let bytes = std::fs::read(&f3).unwrap();
    std::fs::write(&f3, &bytes[..bytes.len() / 2]).unwrap();
    issgeo_suite::blacken_photo(&raw.join("ISS999-E-000004.JPG"));

    ok(&["orient", e], dir.path());
    ok(&["simulate", e], dir.path());
    ok(&["match", e], dir.path());
    let out = ok(&["georef", e], dir.path());
    println!("{out}");
    let status = json(&exp.join("status.json"));
    let state = |id: &str| {
        status["frames"][id]["state"]
            .as_str()
            .unwrap_or("?")
            .to_string()
    };
    let reason = |id: &str| {
        status["frames"][id]["reason"]
            .as_str()
            .unwrap_or("")
            .to_string()
    };
    assert_eq!(state("ISS999-E-000001"), "ok", "{status}");
    assert_eq!(state("ISS999-E-000005"), "ok", "{status}");
    assert_eq!(state("ISS999-E-000002"), "missing");
    assert_eq!(state("ISS999-E-000003"), "rejected");
    assert!(
        reason("ISS999-E-000003").contains("ISS999-E-000003.JPG"),
        "{status}"
    );
    assert_eq!(state("ISS999-E-000004"), "rejected");
    assert!(reason("ISS999-E-000004").contains("0 matches"), "{status}");
    for n in [1, 5] {
        assert!(exp.join(format!("geo/ISS999-E-00000{n}_rect.tif")).exists());
    }
    for n in [2, 3, 4] {
        assert!(!exp.join(format!("geo/ISS999-E-00000{n}_rect.tif")).exists());
    }

    // Broken GCP files: NaN in frame 5, all collinear in frame 1.
    let p5 = exp.join("gcps/ISS999-E-000005.points");
    let text5 = std::fs::read_to_string(&p5).unwrap();
    let mut lines: Vec<String> = text5.lines().map(String::from).collect();
    let mut fields: Vec<String> = lines[5].split(',').map(String::from).collect();
    fields[0] = "NaN".into();
    lines[5] = fields.join(",");
    std::fs::write(&p5, lines.join("\n") + "\n").unwrap();
    let p1 = exp.join("gcps/ISS999-E-000001.points");
    let text = std::fs::read_to_string(&p1).unwrap();
    let head: Vec<&str> = text.lines().take(2).collect();
    let mut collinear = head.join("\n") + "\n";
    for i in 0..10 {
        let t = i as f64;
        collinear.push_str(&format!(
            "{},{},{},{},1,0,0,0\n",
            8.0 + 0.1 * t,
            44.0 + 0.1 * t,
            100.0 + 50.0 * t,
            -(100.0 + 30.0 * t)
        ));
    }
    std::fs::write(&p1, collinear).unwrap();
    let rect5 = std::fs::read(exp.join("geo/ISS999-E-000005_rect.tif")).unwrap();
    let out = ok(&["georef", e, "--force"], dir.path());
    println!("{out}");
    let status = json(&exp.join("status.json"));
    let reason = |id: &str| {
        status["frames"][id]["reason"]
            .as_str()
            .unwrap_or("")
            .to_string()
    };
    let r5 = reason("ISS999-E-000005");
    assert!(
        r5.contains("ISS999-E-000005.points") && r5.contains("line 6"),
        "{r5}"
    );
    let r1 = reason("ISS999-E-000001");
    assert!(r1.contains("collinear"), "{r1}");
    // The earlier result of a frame that now fails is left as it was.
    assert_eq!(
        std::fs::read(exp.join("geo/ISS999-E-000005_rect.tif")).unwrap(),
        rect5
    );

    // Fewer than 6 GCPs: the first five data rows of frame 5's original file.
    let mut few = head.join("\n") + "\n";
    for l in text5.lines().skip(2).take(5) {
        few.push_str(l);
        few.push('\n');
    }
    std::fs::write(&p5, few).unwrap();
    ok(&["georef", e, "--force"], dir.path());
    let status = json(&exp.join("status.json"));
    let r5 = status["frames"]["ISS999-E-000005"]["reason"]
        .as_str()
        .unwrap_or("")
        .to_string();
    assert!(r5.contains("too_few_gcps"), "{r5}");
}
