//! The `issgeo` command line on real bundled data: what a user types.

use issgeo_suite::{data, run_issgeo};

fn photo() -> String {
    data("photos/ISS053-E-13244.JPG").display().to_string()
}

#[test]
fn info_json_has_the_documented_keys_and_agrees_with_python_sgp4() {
    let dir = tempfile::tempdir().unwrap();
    let o = run_issgeo(&["info", &photo(), "--json"], dir.path());
    assert!(o.success, "{}", o.stderr);
    let v: serde_json::Value = serde_json::from_str(o.stdout.lines().next().unwrap()).unwrap();
    for key in [
        "photo",
        "utc",
        "focal_mm",
        "width",
        "height",
        "sensor_mm",
        "tle_epoch",
        "subpoint_lat_deg",
        "subpoint_lon_deg",
        "alt_km",
    ] {
        assert!(!v[key].is_null(), "key {key} missing in {v}");
    }
    assert_eq!(v["width"], 640);
    assert_eq!(v["focal_mm"], 24.0);
    assert_eq!(v["utc"], "2017-09-10T01:14:26.000Z");
    // ../shared/data/iss/photo_tle_pairing.csv (python sgp4 2.x, WGS72, TEME to
    // Earth-fixed by GMST only, same nearest TLE, WGS84 geodetic sub-point):
    // 38.77 N, 6.59 E, 410.1 km, rounded to 0.01° and 0.1 km.
    let lat = v["subpoint_lat_deg"].as_f64().unwrap();
    let lon = v["subpoint_lon_deg"].as_f64().unwrap();
    let alt = v["alt_km"].as_f64().unwrap();
    assert!((lon - 6.59).abs() <= 0.0051, "lon {lon}");
    assert!((lat - 38.77).abs() <= 0.0051, "lat {lat}");
    assert!((alt - 410.1).abs() <= 0.051, "alt {alt}");
}

#[test]
fn info_text_names_the_photo() {
    let dir = tempfile::tempdir().unwrap();
    let o = run_issgeo(&["info", &photo()], dir.path());
    assert!(o.success, "{}", o.stderr);
    assert!(o.stdout.contains("ISS053-E-13244"), "{}", o.stdout);
    assert!(o.stdout.contains("ISS sub-point"), "{}", o.stdout);
}

#[test]
fn photo_without_exif_time_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let img = image::RgbImage::from_pixel(64, 48, image::Rgb([10, 20, 30]));
    let p = dir.path().join("no_exif.jpg");
    img.save(&p).unwrap();
    let o = run_issgeo(&["info", p.to_str().unwrap()], dir.path());
    assert!(!o.success);
    assert!(o.stderr.contains("no_exif.jpg"), "{}", o.stderr);
    assert!(!o.stderr.contains("panicked"), "{}", o.stderr);
}

#[test]
fn tle_with_bad_checksum_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let tle = dir.path().join("bad.tle");
    // A real ISS set (python-sgp4's documentation example) with the last
    // checksum digit of line 2 changed from 7 to 8.
    std::fs::write(
        &tle,
        "ISS (ZARYA)\n1 25544U 98067A   19343.69339541  .00001764  00000-0  38792-4 0  9991\n2 25544  51.6439 211.2001 0007417  17.6667  85.6398 15.50103472202488\n",
    )
    .unwrap();
    let o = run_issgeo(
        &["info", &photo(), "--tle", tle.to_str().unwrap()],
        dir.path(),
    );
    assert!(!o.success);
    assert!(o.stderr.contains("bad.tle"), "{}", o.stderr);
    assert!(o.stderr.contains("line 3"), "{}", o.stderr);
    assert!(o.stderr.to_lowercase().contains("checksum"), "{}", o.stderr);
}

#[test]
fn time_far_from_every_tle_is_refused_unless_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let args = [
        "render",
        "--time",
        "2030-01-01T00:00:00Z",
        "--focal",
        "28",
        "--size",
        "64x43",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = run_issgeo(&args, dir.path());
    assert!(!o.success);
    assert!(o.stderr.contains("2030-01-01"), "{}", o.stderr);
    assert!(
        !out.exists() || std::fs::read_dir(&out).unwrap().count() == 0,
        "nothing written"
    );
}

#[test]
fn texture_that_is_not_2_to_1_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let tex = dir.path().join("square.png");
    image::GrayImage::from_pixel(64, 64, image::Luma([40]))
        .save(&tex)
        .unwrap();
    let out = dir.path().join("r");
    let o = run_issgeo(
        &[
            "render",
            "--photo",
            &photo(),
            "--pitch",
            "50",
            "--texture",
            tex.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert!(!o.success);
    assert!(o.stderr.contains("square.png"), "{}", o.stderr);
    assert!(o.stderr.contains("64"), "{}", o.stderr);
}

#[test]
fn render_writes_png_and_latlon_geotiff_readable_by_gdal() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let o = run_issgeo(
        &[
            "render",
            "--photo",
            &photo(),
            "--pitch",
            "50",
            "--out",
            out.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert!(o.success, "{}", o.stderr);
    let png = image::open(out.join("ISS053-E-13244_sim.png")).unwrap();
    assert_eq!((png.width(), png.height()), (640, 426));
    let ds = gdal::Dataset::open(out.join("ISS053-E-13244_latlon.tif")).unwrap();
    assert_eq!(ds.raster_size(), (640, 426));
    assert_eq!(ds.raster_count(), 2);
    let lon = ds.rasterband(1).unwrap().read_band_as::<f64>().unwrap();
    let lat = ds.rasterband(2).unwrap().read_band_as::<f64>().unwrap();
    // Bottom centre of a 50° north-pitched view from 38.8 N 6.6 E lies north of the sub-point, near 6.6 E.
    let i = 420 * 640 + 320;
    let (lo, la) = (lon.data()[i], lat.data()[i]);
    assert!(la > 38.8 && la < 42.0, "lat {la}");
    assert!((lo - 6.6).abs() < 1.5, "lon {lo}");
    // The top rows look past the limb: off-Earth is NaN.
    assert!(lat.data()[320].is_nan() || lat.data()[320] > la);
}

/// `issgeo synth OUT --scenes N` on the bundled fixtures (the north-Italy
/// cut of the regional crop, the bundled global texture and TLE slice):
/// one experiment folder per scene with only a mission and a TLE file in
/// exp.toml, photos, truth and a contact sheet; the hand-aimed options are
/// refused with it; a second run gives the same bytes.
#[test]
fn synth_scenes_writes_default_experiments_and_is_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let crop = data("textures/BlackMarble_VIIRS_z8_north_italy_0.005deg.jpg");
    let global = data("textures/BlackMarble_VIIRS_4096x2048.jpg");
    let tle = data("tle/iss_25544_2017-01-21_2017-02-02_spacetrack.txt");
    let args = |out: &str| -> Vec<String> {
        [
            "synth",
            out,
            "--scenes",
            "2",
            "--seed",
            "4",
            "--photo-texture",
            crop.to_str().unwrap(),
            "--photo-texture-bounds",
            "7,43,13,46.5",
            "--global-texture",
            global.to_str().unwrap(),
            "--tle",
            tle.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let run = |out: &str| {
        let a = args(out);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        run_issgeo(&a, dir.path())
    };
    let o = run("a");
    assert!(o.success, "{}", o.stderr);
    for s in ["scene_000", "scene_001"] {
        let exp = dir.path().join("a").join(s);
        let toml = std::fs::read_to_string(exp.join("exp.toml")).unwrap();
        let body: Vec<&str> = toml
            .lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .collect();
        assert_eq!(
            body,
            [
                "[experiment]",
                "mission = \"ISS998\"",
                "[orbit]",
                "tle = [\"iss.tle\"]"
            ],
            "{toml}"
        );
        let truth: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(exp.join("truth.json")).unwrap())
                .unwrap();
        let frames = truth["frames"].as_array().unwrap();
        assert!((1..=3).contains(&frames.len()));
        for f in frames {
            assert!(exp.join(f["file"].as_str().unwrap()).is_file());
            assert!(f["lens"]["k2"].is_number(), "{f}");
        }
        assert_eq!(truth["scene"]["params"]["region"], "custom");
        assert!(std::fs::metadata(exp.join("iss.tle")).unwrap().len() > 100);
    }
    assert!(dir.path().join("a/contact.png").is_file());
    assert!(o.stdout.contains("scene   1"), "{}", o.stdout);
    let o = run("b");
    assert!(o.success, "{}", o.stderr);
    for f in ["scene_001/truth.json", "scene_000/exp.toml", "contact.png"] {
        assert_eq!(
            std::fs::read(dir.path().join("a").join(f)).unwrap(),
            std::fs::read(dir.path().join("b").join(f)).unwrap(),
            "{f}"
        );
    }
    // Hand-aimed options do not mix with random scenes.
    let o = run_issgeo(&["synth", "c", "--scenes", "1", "--yaw", "10"], dir.path());
    assert!(!o.success && o.stderr.contains("--yaw"), "{}", o.stderr);
    let o = run_issgeo(
        &["synth", "c", "--scenes", "1", "--region", "atlantis"],
        dir.path(),
    );
    assert!(!o.success && o.stderr.contains("atlantis"), "{}", o.stderr);
}
