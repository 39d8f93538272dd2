//! Bad input through the real `issgeo` binary: every class of docs/bad_input.md
//! that is not already covered next to the code. Each test checks what the user
//! sees: a non-zero exit (or a per-frame status for pipeline stages) with a
//! message naming the file and the problem, no panic, and no output file
//! half-written or left under a temporary name.

use std::path::{Path, PathBuf};

use issgeo_suite::{Output, data, issgeo_bin, run_issgeo};

fn photo() -> PathBuf {
    data("photos/ISS053-E-13244.JPG")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// Fails, without a panic, with every `needle` in stderr.
fn fails_with(o: &Output, needles: &[&str]) {
    assert!(
        !o.success,
        "expected a failure\nstdout:\n{}\nstderr:\n{}",
        o.stdout, o.stderr
    );
    no_panic(o);
    for n in needles {
        assert!(o.stderr.contains(n), "{n:?} not in stderr:\n{}", o.stderr);
    }
}

fn no_panic(o: &Output) {
    for text in [&o.stdout, &o.stderr] {
        assert!(!text.contains("panicked"), "panic:\n{text}");
        assert!(!text.contains("RUST_BACKTRACE"), "panic:\n{text}");
    }
}

/// No file under `dir` (recursively) has a temporary name of `io::atomic`.
fn no_temp_files(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            no_temp_files(&p);
        } else {
            let name = e.file_name().to_string_lossy().into_owned();
            assert!(
                !name.contains(".tmp-"),
                "temporary file left: {}",
                p.display()
            );
        }
    }
}

/// The TLE checksum: digits summed, each '-' counts 1, modulo 10.
fn with_checksum(line: &str) -> String {
    let body = &line[..68];
    let sum: u32 = body
        .chars()
        .map(|c| match c {
            '0'..='9' => c as u32 - '0' as u32,
            '-' => 1,
            _ => 0,
        })
        .sum();
    format!("{body}{}", sum % 10)
}

/// The quoted set closest to ISS053-E-13244 (epoch 2017-09-10 22:31, the
/// photo is 21.3 h earlier), from data/tle/iss_25544_quoted_near_photos.tle.
const ISS_2017: (&str, &str) = (
    "1 25544U 98067A   17253.93837963  .00001150  00000-0  24585-4 0  9991",
    "2 25544  51.6444 330.8522 0003796 258.3764  78.6882 15.54163465 75088",
);

fn info_json(o: &Output) -> serde_json::Value {
    assert!(o.success, "{}", o.stderr);
    no_panic(o);
    serde_json::from_str(o.stdout.lines().next().unwrap_or("")).expect("info --json line")
}

// ---------------------------------------------------------------------------
// Photos.
// ---------------------------------------------------------------------------

#[test]
fn truncated_jpeg_names_the_file_and_says_truncated() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(photo()).unwrap();
    let p = dir.path().join("half.JPG");
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let o = run_issgeo(&["info", s(&p)], dir.path());
    fails_with(&o, &["half.JPG", "truncated"]);
}

#[test]
fn jpeg_without_exif_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("stripped.jpg");
    image::open(photo()).unwrap().to_rgb8().save(&p).unwrap();
    let o = run_issgeo(&["info", s(&p)], dir.path());
    fails_with(&o, &["stripped.jpg", "no EXIF"]);
}

#[test]
fn exif_time_zone_is_subtracted_and_missing_subseconds_mean_a_whole_second() {
    let dir = tempfile::tempdir().unwrap();
    // The real photo has DateTimeOriginal only (no SubSecTimeOriginal, no
    // OffsetTimeOriginal): UTC, on the whole second.
    let o = run_issgeo(&["info", s(&photo()), "--json"], dir.path());
    assert_eq!(info_json(&o)["utc"], "2017-09-10T01:14:26.000Z");
    // The same instant written as local time +02:00 with sub-seconds.
    let t = chrono::DateTime::parse_from_rfc3339("2017-09-10T01:14:26.250Z")
        .unwrap()
        .with_timezone(&chrono::Utc);
    let jpg = issgeo::simulate::encode_jpeg_with_exif(
        &image::RgbImage::new(64, 43),
        90,
        &issgeo::simulate::ExifFields {
            make: "NIKON CORPORATION".into(),
            model: "NIKON D4".into(),
            time_utc: t,
            utc_offset_s: Some(2 * 3600),
            focal_mm: 24.0,
            width_px: 64,
            height_px: 43,
        },
    )
    .unwrap();
    let p = dir.path().join("cest.jpg");
    std::fs::write(&p, jpg).unwrap();
    let o = run_issgeo(&["info", s(&p), "--json"], dir.path());
    assert_eq!(info_json(&o)["utc"], "2017-09-10T01:14:26.250Z");
}

// ---------------------------------------------------------------------------
// Element sets.
// ---------------------------------------------------------------------------

#[test]
fn tle_of_another_satellite_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    // The ISS set with the catalogue number of the Hubble Space Telescope.
    let l1 = with_checksum(&ISS_2017.0.replace("25544U", "20580U"));
    let l2 = with_checksum(&ISS_2017.1.replace("2 25544", "2 20580"));
    let tle = dir.path().join("hst.tle");
    std::fs::write(&tle, format!("HST\n{l1}\n{l2}\n")).unwrap();
    let o = run_issgeo(&["info", s(&photo()), "--tle", s(&tle)], dir.path());
    fails_with(&o, &["hst.tle", "NORAD 20580", "25544"]);
    // The same file is accepted when that object is asked for.
    let o = run_issgeo(
        &["info", s(&photo()), "--tle", s(&tle), "--norad-id", "20580"],
        dir.path(),
    );
    assert!(o.success, "{}", o.stderr);
}

#[test]
fn tle_far_from_the_photo_time_names_the_gap_and_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let tle = data("tle/iss_25544_2011-10-17_quoted.tle");
    let o = run_issgeo(&["info", s(&photo()), "--tle", s(&tle)], dir.path());
    fails_with(
        &o,
        &[
            "ISS053-E-13244",
            "2017-09-10T01:14:26Z",
            "2011-10-17T12:22",
            "iss_25544_2011-10-17_quoted.tle",
            "3.000 days",
            "earlier",
        ],
    );
    // --allow-gap accepts it and reports the gap (2155 days).
    let o = run_issgeo(
        &[
            "info",
            s(&photo()),
            "--tle",
            s(&tle),
            "--allow-gap",
            "--json",
        ],
        dir.path(),
    );
    let gap = info_json(&o)["tle_gap_days"].as_f64().unwrap();
    assert!((gap - 2154.5).abs() < 1.0, "gap {gap} days");
}

#[test]
fn omm_with_a_missing_field_names_the_object_and_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let json = std::fs::read_to_string(data(
        "tle/iss_25544_omm_celestrak_2024-10-19_2024-10-20.json",
    ))
    .unwrap();
    let broken = json.replacen("\"MEAN_MOTION\":", "\"MEAN_MOTON\":", 1);
    assert_ne!(broken, json, "fixture has MEAN_MOTION");
    let p = dir.path().join("gp.json");
    std::fs::write(&p, broken).unwrap();
    let o = run_issgeo(&["info", s(&photo()), "--tle", s(&p)], dir.path());
    fails_with(
        &o,
        &["gp.json", "line 2, object 0", "missing field MEAN_MOTION"],
    );
}

/// issgeo does not detect manoeuvres: across a reboost it uses the set whose
/// epoch is closest to the photo time, on whichever side of the burn that
/// is, and `info` shows which set it took (epoch, gap) and the altitude.
#[test]
fn across_a_reboost_the_set_closest_in_time_is_used() {
    let dir = tempfile::tempdir().unwrap();
    // "Before the burn": a set 25.2 h before the photo on a lower orbit
    // (mean motion +0.02 rev/day: semi-major axis about 5.8 km smaller);
    // "after": the real set 21.3 h after the photo.
    let before1 = with_checksum(&ISS_2017.0.replace("17253.93837963", "17252.00000000"));
    let before2 = with_checksum(&ISS_2017.1.replace("15.54163465", "15.56163465"));
    let tle = dir.path().join("reboost.tle");
    std::fs::write(
        &tle,
        format!(
            "ISS\n{before1}\n{before2}\nISS\n{}\n{}\n",
            ISS_2017.0, ISS_2017.1
        ),
    )
    .unwrap();
    let info = |offset_h: &str| {
        let o = run_issgeo(
            &[
                "info",
                s(&photo()),
                "--tle",
                s(&tle),
                "--offset-h",
                offset_h,
                "--json",
            ],
            dir.path(),
        );
        info_json(&o)
    };
    let after = info("0");
    assert_eq!(after["tle_epoch"], "2017-09-10T22:31:16.000Z");
    // Three hours earlier the pre-burn set is closer (22.2 h vs 24.3 h).
    let before = info("-3");
    assert_eq!(before["tle_epoch"], "2017-09-09T00:00:00.000Z");
    let gap = before["tle_gap_days"].as_f64().unwrap();
    assert!((gap - 22.25 / 24.0).abs() < 0.01, "gap {gap} days");
    // The altitude is that of the set used: its orbit is 5.8 km lower, and
    // (its mean anomaly kept with a moved epoch) its sub-point 13° further
    // south, where the ellipsoid is ~4.8 km higher: ~10 km below the
    // post-burn set at the same time.
    let alt = |v: &serde_json::Value| v["alt_km"].as_f64().unwrap();
    let same_time_after = {
        let o = run_issgeo(
            &[
                "info",
                s(&photo()),
                "--tle",
                s(&data("tle/iss_25544_quoted_near_photos.tle")),
                "--offset-h",
                "-3",
                "--json",
            ],
            dir.path(),
        );
        info_json(&o)
    };
    let drop_km = alt(&same_time_after) - alt(&before);
    assert!(
        drop_km > 6.0 && drop_km < 14.0,
        "altitude drop {drop_km} km"
    );
}

// ---------------------------------------------------------------------------
// A small experiment with hand-made GCP files, through `issgeo georef`.
// ---------------------------------------------------------------------------

const POINTS_HEADER: &str = "#CRS: EPSG:4326\nmapX,mapY,sourceX,sourceY,enable,dX,dY,residual\n";

/// GCPs of a smooth, slightly non-affine map over the 640 × 426 photo
/// (a 6 × 5 grid, about 0.6° × 0.4° of ground): (pixel, line, lon, lat).
fn grid_gcps() -> Vec<(f64, f64, f64, f64)> {
    let mut g = Vec::new();
    for j in 0..5 {
        for i in 0..6 {
            let px = 20.0 + 120.0 * f64::from(i);
            let ln = 13.0 + 100.0 * f64::from(j);
            let lon = 6.0 + 0.001 * px + 2e-7 * px * ln;
            let lat = 39.0 - 0.001 * ln + 1e-7 * px * px;
            g.push((px, ln, lon, lat));
        }
    }
    g
}

fn points_text(header: &str, rows: &[String]) -> String {
    let mut t = header.to_string();
    for r in rows {
        t.push_str(r);
        t.push('\n');
    }
    t
}

fn standard_rows() -> Vec<String> {
    grid_gcps()
        .iter()
        .map(|(px, ln, lon, lat)| format!("{lon},{lat},{px},{},1,0,0,0", -ln))
        .collect()
}

struct Exp {
    _dir: tempfile::TempDir,
    root: PathBuf,
}

const ID: &str = "ISS053-E-13244";

impl Exp {
    fn new(extra_toml: &str) -> Exp {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("exp");
        std::fs::create_dir_all(root.join("raw")).unwrap();
        std::fs::create_dir_all(root.join("gcps")).unwrap();
        std::fs::copy(photo(), root.join("raw").join(format!("{ID}.JPG"))).unwrap();
        // A small 2:1 night-lights texture: loading the bundled 4096 × 2048
        // one for every georef run would dominate the test's time.
        image::GrayImage::from_fn(64, 32, |x, y| image::Luma([((x * 7 + y * 13) % 200) as u8]))
            .save(root.join("tex.png"))
            .unwrap();
        std::fs::write(
            root.join("exp.toml"),
            format!("[paths]\ntexture = \"tex.png\"\n\n{extra_toml}"),
        )
        .unwrap();
        Exp { _dir: dir, root }
    }
    fn points(&self) -> PathBuf {
        self.root.join("gcps").join(format!("{ID}.points"))
    }
    fn rect(&self) -> PathBuf {
        self.root.join("geo").join(format!("{ID}_rect.tif"))
    }
    fn georef(&self) -> Output {
        let o = run_issgeo(&["georef", s(&self.root), "--force"], &self.root);
        no_panic(&o);
        no_temp_files(&self.root);
        o
    }
    /// (state, reason) of the frame in status.json.
    fn status(&self) -> (String, String) {
        let text = std::fs::read_to_string(self.root.join("status.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let f = &v["frames"][ID];
        (
            f["state"].as_str().unwrap_or("?").to_string(),
            f["reason"].as_str().unwrap_or("").to_string(),
        )
    }
}

#[test]
fn bad_points_files_reject_the_frame_naming_file_line_and_problem() {
    let exp = Exp::new("[limits]\nmax_gcps = 40\n");
    let rows = standard_rows();
    // A good file first: its output must survive every later failure.
    std::fs::write(exp.points(), points_text(POINTS_HEADER, &rows)).unwrap();
    let o = exp.georef();
    assert!(o.success, "{}", o.stderr);
    assert_eq!(exp.status().0, "ok", "{:?}", exp.status());
    let good_tif = std::fs::read(exp.rect()).unwrap();

    let nan = {
        let mut r = rows.clone();
        // Row 4 is line 6: sourceX (the third field) becomes NaN.
        let mut f: Vec<String> = r[3].split(',').map(String::from).collect();
        f[2] = "NaN".into();
        r[3] = f.join(",");
        r
    };
    let missing_col = points_text(
        "#CRS: EPSG:4326\nmapX,mapY,sourceX,enable\n",
        &rows
            .iter()
            .map(|r| {
                let f: Vec<&str> = r.split(',').collect();
                format!("{},{},{},1", f[0], f[1], f[2])
            })
            .collect::<Vec<_>>(),
    );
    let utm = points_text(
        "#CRS: EPSG:32632\nmapX,mapY,sourceX,sourceY,enable,dX,dY,residual\n",
        &rows,
    );
    let too_many = {
        let mut r = rows.clone();
        for k in 0..11 {
            let k = f64::from(k);
            r.push(format!(
                "{},{},{},{},1,0,0,0",
                6.3 + 0.01 * k,
                38.8 + 0.007 * k * k / 10.0,
                31.0 + 50.0 * k,
                -(57.0 + 31.0 * k)
            ));
        }
        r
    };
    let collinear: Vec<String> = (0..10)
        .map(|i| {
            let t = f64::from(i);
            format!(
                "{},{},{},{},1,0,0,0",
                6.0 + 0.05 * t,
                39.0 - 0.03 * t,
                30.0 + 60.0 * t,
                -(20.0 + 40.0 * t)
            )
        })
        .collect();
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "NaN",
            points_text(POINTS_HEADER, &nan),
            vec!["line 6", "sourceX"],
        ),
        (
            "missing column",
            missing_col,
            vec!["missing column(s) sourceY"],
        ),
        ("projected CRS", utm, vec!["line 1", "EPSG:32632"]),
        (
            "over max_gcps",
            points_text(POINTS_HEADER, &too_many),
            vec!["41 GCPs", "limits.max_gcps = 40"],
        ),
        (
            "collinear",
            points_text(POINTS_HEADER, &collinear),
            vec!["collinear_gcps"],
        ),
    ];
    for (what, text, needles) in cases {
        std::fs::write(exp.points(), text).unwrap();
        let o = exp.georef();
        // A rejected frame is a status, not a failed run.
        assert!(o.success, "{what}: {}", o.stderr);
        let (state, reason) = exp.status();
        assert_eq!(state, "rejected", "{what}: {reason}");
        assert!(reason.contains(&format!("{ID}.points")), "{what}: {reason}");
        for n in needles {
            assert!(reason.contains(n), "{what}: {n:?} not in {reason}");
        }
        assert!(
            o.stdout.contains(ID),
            "{what}: the frame's line\n{}",
            o.stdout
        );
        // The earlier result is left as it was.
        assert_eq!(std::fs::read(exp.rect()).unwrap(), good_tif, "{what}");
    }
}

#[test]
fn points_columns_in_another_order_and_duplicate_rows_give_the_same_result() {
    let exp = Exp::new("");
    let rows = standard_rows();
    std::fs::write(exp.points(), points_text(POINTS_HEADER, &rows)).unwrap();
    assert!(exp.georef().success);
    let reference = std::fs::read(exp.rect()).unwrap();
    // Columns reordered (found by name), with tabs, plus exact duplicates
    // of three rows (merged when read).
    let mut shuffled = String::from("#CRS: EPSG:4326\nsourceY\tenable\tmapY\tsourceX\tmapX\n");
    let mut dup = rows.clone();
    dup.extend(rows[..3].iter().cloned());
    for r in &dup {
        let f: Vec<&str> = r.split(',').collect();
        shuffled.push_str(&format!(
            "{}\t{}\t{}\t{}\t{}\n",
            f[3], f[4], f[1], f[2], f[0]
        ));
    }
    std::fs::write(exp.points(), shuffled).unwrap();
    let o = exp.georef();
    assert!(o.success, "{}", o.stderr);
    assert_eq!(exp.status().0, "ok", "{:?}", exp.status());
    assert_eq!(std::fs::read(exp.rect()).unwrap(), reference);
}

#[test]
fn config_with_an_unknown_key_names_the_key_and_the_file() {
    let exp = Exp::new("[georef]\nlamda = 0.1\n");
    let toml = exp.root.join("exp.toml");
    let o = run_issgeo(&["config", s(&toml)], &exp.root);
    fails_with(&o, &["exp.toml", "lamda"]);
    let o = run_issgeo(&["georef", s(&exp.root)], &exp.root);
    fails_with(&o, &["exp.toml", "lamda"]);
    assert!(!exp.root.join("geo").exists(), "nothing written");
}

// ---------------------------------------------------------------------------
// Writing: disk full, permission denied.
// ---------------------------------------------------------------------------

/// `issgeo args…` in `cwd` under a file-size limit of `kib` KiB with SIGXFSZ
/// ignored, so that a write past the limit fails with EFBIG as on a full disk.
fn run_with_file_limit(kib: u64, args: &[&str], cwd: &Path) -> Output {
    // dash counts `ulimit -f` in 512-byte blocks, bash in 1024-byte ones:
    // measured by [`sh_ulimit_block_bytes`].
    let script = format!(
        "trap '' XFSZ; ulimit -f {}; exec \"$0\" \"$@\"",
        kib * 1024 / sh_ulimit_block_bytes()
    );
    let o = std::process::Command::new("sh")
        .arg("-c")
        .arg(script)
        .arg(issgeo_bin())
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("sh");
    Output {
        success: o.status.success(),
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

/// The unit of `ulimit -f` in `sh`: bytes `head` can write under `ulimit -f 8`, / 8.
fn sh_ulimit_block_bytes() -> u64 {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("probe");
    let st = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "trap '' XFSZ; ulimit -f 8; head -c 20000 /dev/zero > '{}'",
            f.display()
        ))
        .status()
        .unwrap();
    assert!(!st.success(), "writing past the limit fails");
    let block = std::fs::metadata(&f).unwrap().len() / 8;
    assert!(
        block == 512 || block == 1024,
        "ulimit -f block of {block} bytes"
    );
    block
}

#[test]
fn disk_full_while_writing_the_geotiff_keeps_the_old_output_and_no_temp() {
    let exp = Exp::new("");
    std::fs::write(exp.points(), points_text(POINTS_HEADER, &standard_rows())).unwrap();
    let o = exp.georef();
    assert!(o.success, "{}", o.stderr);
    let good_tif = std::fs::read(exp.rect()).unwrap();
    assert!(
        good_tif.len() > 64 * 1024,
        "the GeoTIFF is {} bytes",
        good_tif.len()
    );
    // status.json (a few hundred bytes) still fits under the limit.
    let o = run_with_file_limit(64, &["georef", s(&exp.root), "--force"], &exp.root);
    no_panic(&o);
    no_temp_files(&exp.root);
    let (state, reason) = exp.status();
    assert_eq!(state, "rejected", "{reason}\n{}", o.stderr);
    assert!(reason.contains(&format!("{ID}_rect.tif")), "{reason}");
    assert_eq!(
        std::fs::read(exp.rect()).unwrap(),
        good_tif,
        "old output intact"
    );
}

#[test]
fn render_under_a_file_size_limit_fails_naming_the_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let ph = photo();
    let args = [
        "render",
        "--photo",
        s(&ph),
        "--pitch",
        "50",
        "--out",
        s(&out),
    ];
    let o = run_with_file_limit(64, &args, dir.path());
    assert!(!o.success, "{}", o.stdout);
    no_panic(&o);
    assert!(
        o.stderr.contains(&out.display().to_string()),
        "{}",
        o.stderr
    );
    no_temp_files(dir.path());
    // Whatever was written is complete: the PNG (if any) decodes, the
    // GeoTIFF is not there.
    let png = out.join("ISS053-E-13244_sim.png");
    if png.exists() {
        image::open(&png).expect("complete PNG");
    }
    assert!(
        !out.join("ISS053-E-13244_latlon.tif").exists(),
        "{}",
        o.stderr
    );
}

#[test]
fn permission_denied_and_an_output_folder_under_a_file_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    // Root-proof: the output folder's parent is a regular file (ENOTDIR).
    let file = dir.path().join("not_a_dir");
    std::fs::write(&file, "x").unwrap();
    let out = file.join("r");
    let ph = photo();
    let args = [
        "render",
        "--photo",
        s(&ph),
        "--pitch",
        "50",
        "--scale",
        "0.25",
    ];
    let mut a = args.to_vec();
    a.extend(["--out", s(&out)]);
    let o = run_issgeo(&a, dir.path());
    fails_with(&o, &["not_a_dir"]);
    // Read-only folder: root ignores permission bits, so only as a user.
    let ro = dir.path().join("ro");
    std::fs::create_dir(&ro).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    let probe = ro.join("probe");
    if std::fs::write(&probe, "x").is_ok() {
        let _ = std::fs::remove_file(&probe);
        println!("notice: running as root, the read-only folder part is skipped");
    } else {
        let mut a = args.to_vec();
        a.extend(["--out", s(&ro)]);
        let o = run_issgeo(&a, dir.path());
        fails_with(&o, &["ro", "ermission denied"]);
        assert_eq!(std::fs::read_dir(&ro).unwrap().count(), 0);
    }
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
}

// ---------------------------------------------------------------------------
// DEM holes.
// ---------------------------------------------------------------------------

/// A 6 × 6 geographic DEM over 38–41 N, 5–8 E (0.5° cells) with `nodata`
/// -32768 where `hole(row, col)`.
fn write_dem(path: &Path, hole: impl Fn(usize, usize) -> bool) {
    let n = 6;
    let heights: Vec<f32> = (0..n * n)
        .map(|k| {
            if hole(k / n, k % n) {
                -32768.0
            } else {
                200.0 + 10.0 * (k % n) as f32
            }
        })
        .collect();
    let driver = gdal::DriverManager::get_driver_by_name("GTiff").unwrap();
    let mut ds = driver
        .create_with_band_type::<f32, _>(path, n, n, 1)
        .unwrap();
    ds.set_geo_transform(&[5.0, 0.5, 0.0, 41.0, 0.0, -0.5])
        .unwrap();
    ds.set_spatial_ref(&gdal::spatial_ref::SpatialRef::from_epsg(4326).unwrap())
        .unwrap();
    let mut band = ds.rasterband(1).unwrap();
    band.set_no_data_value(Some(-32768.0)).unwrap();
    let mut buf = gdal::raster::Buffer::new((n, n), heights);
    band.write((0, 0), (n, n), &mut buf).unwrap();
}

#[test]
fn dem_holes_are_filled_and_reported_and_an_all_hole_dem_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let holes = dir.path().join("holes.tif");
    write_dem(&holes, |r, c| (r, c) == (2, 3) || (r, c) == (4, 1));
    let out = dir.path().join("r");
    let ph = photo();
    let args = [
        "render",
        "--photo",
        s(&ph),
        "--pitch",
        "50",
        "--scale",
        "0.25",
        "--out",
        s(&out),
    ];
    let mut a = args.to_vec();
    a.extend(["--dem", s(&holes)]);
    let o = run_issgeo(&a, dir.path());
    assert!(o.success, "{}", o.stderr);
    no_panic(&o);
    assert!(
        o.stdout.contains("2 cells without a height"),
        "{}",
        o.stdout
    );

    let empty = dir.path().join("all_holes.tif");
    write_dem(&empty, |_, _| true);
    let out2 = dir.path().join("r2");
    let mut a = args.to_vec();
    a.pop();
    a.extend([s(&out2), "--dem", s(&empty)]);
    let o = run_issgeo(&a, dir.path());
    fails_with(&o, &["all_holes.tif", "every height"]);
    assert!(!out2.exists(), "nothing written");
}

#[test]
fn a_photo_over_max_image_pixels_is_rejected_before_decoding() {
    // 640 × 426 = 0.27 Mpx against a limit of 0.1 Mpx.
    let exp = Exp::new("[limits]\nmax_image_pixels = 100000\n");
    std::fs::write(exp.points(), points_text(POINTS_HEADER, &standard_rows())).unwrap();
    let o = exp.georef();
    assert!(o.success, "{}", o.stderr);
    let (state, reason) = exp.status();
    assert_eq!(state, "rejected", "{reason}");
    for n in [&format!("{ID}.JPG"), "640×426", "limits.max_image_pixels"] {
        assert!(reason.contains(n), "{n:?} not in {reason}");
    }
    assert!(!exp.rect().exists());
}

// ---------------------------------------------------------------------------
// No frame stops the timelapse: `issgeo run` end to end on small synthetic
// timelapses with broken frames.
// ---------------------------------------------------------------------------

/// A 3-frame 640 × 426 synthetic timelapse in `dir/exp` at a fixed
/// pointing (no search, no clock fit: the test is about the frames).
fn small_timelapse(dir: &Path, pitch_deg: f64) -> PathBuf {
    let exp = dir.join("exp");
    let o = run_issgeo(
        &["synth", s(&exp), "--frames", "3", "--size", "640x426"],
        dir,
    );
    assert!(o.success, "{}{}", o.stdout, o.stderr);
    let cfg = std::fs::read_to_string(exp.join("exp.toml")).unwrap();
    let cfg = cfg.replace("estimate_clock = true", "estimate_clock = false")
        + &format!(
            "\n[orientation]\nrefine = false\nyaw_deg = -40.0\npitch_deg = {pitch_deg:?}\nroll_deg = 0.0\n"
        );
    std::fs::write(exp.join("exp.toml"), cfg).unwrap();
    exp
}

/// A folder where the render of frame `n` goes: no render can be written.
fn block_render(exp: &Path, n: u32) -> PathBuf {
    let p = exp.join("sim").join(format!("ISS999-E-00000{n}_sim.png"));
    std::fs::create_dir_all(&p).unwrap();
    p
}

/// (state, stage, reason) of every frame in status.json.
fn frame_states(exp: &Path) -> std::collections::BTreeMap<String, (String, String, String)> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(exp.join("status.json")).unwrap()).unwrap();
    v["frames"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(id, f)| {
            let t = |k: &str| f[k].as_str().unwrap_or("").to_string();
            (id.clone(), (t("state"), t("stage"), t("reason")))
        })
        .collect()
}

#[test]
fn a_broken_photo_and_an_impossible_render_leave_the_other_frame_georeferenced() {
    let dir = tempfile::tempdir().unwrap();
    let exp = small_timelapse(dir.path(), 50.0);
    // Frame 1's photo is cut in half after synth (the timelapse pointing is
    // then worked out on frame 2, the first photo that can be read); frame
    // 3's render cannot be written. Frame 2, between them, is fine.
    let f1 = exp.join("raw/ISS999-E-000001.JPG");
    let bytes = std::fs::read(&f1).unwrap();
    std::fs::write(&f1, &bytes[..bytes.len() / 2]).unwrap();
    let blocked = block_render(&exp, 3);

    let o = run_issgeo(&["run", s(&exp)], dir.path());
    no_panic(&o);
    no_temp_files(&exp);
    assert_eq!(o.code, Some(0), "{}\n{}", o.stdout, o.stderr);
    assert!(
        o.stdout.contains("1 of 3 frames georeferenced (")
            && o.stdout.contains("2 rejected, 0 missing)"),
        "{}",
        o.stdout
    );
    let st = frame_states(&exp);
    let (state, stage, reason) = &st["ISS999-E-000003"];
    assert_eq!(
        (state.as_str(), stage.as_str()),
        ("rejected", "simulate"),
        "{reason}"
    );
    assert!(reason.contains(&blocked.display().to_string()), "{reason}");
    let (state, _, reason) = &st["ISS999-E-000001"];
    assert_eq!(state, "rejected");
    assert!(
        reason.contains("ISS999-E-000001.JPG") && reason.contains("truncated"),
        "{reason}"
    );
    let o: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(exp.join("orientation.json")).unwrap())
            .unwrap();
    assert_eq!(o["frame"], "ISS999-E-000002", "{o}");
    assert!(
        matches!(st["ISS999-E-000002"].0.as_str(), "ok" | "low_confidence"),
        "{st:?}"
    );
    // The products of the timelapse exist and tell the same story.
    let vrt = std::fs::read_to_string(exp.join("geo/mosaic.vrt")).unwrap();
    assert!(vrt.contains("ISS999-E-000002_rect.tif"), "{vrt}");
    assert!(!vrt.contains("ISS999-E-000001_rect.tif") && !vrt.contains("ISS999-E-000003_rect.tif"));
    let html = std::fs::read_to_string(exp.join("report/index.html")).unwrap();
    assert!(
        html.contains("truncated") && html.contains("2 rejected"),
        "report"
    );
    assert!(exp.join("scene/scene.json").is_file());

    // A camera that is not a rotation (here: two equal columns) no longer
    // stops the scene export: the frame is rejected, the rest is written.
    let cam = exp.join("gcps/ISS999-E-000002_camera.json");
    let mut c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cam).unwrap()).unwrap();
    let r = c["rot_cam_to_ecef"].as_array_mut().unwrap();
    for k in 0..3 {
        r[k] = r[k + 3].clone();
    }
    std::fs::write(&cam, c.to_string()).unwrap();
    let o = run_issgeo(&["report", s(&exp), "--no-qc"], dir.path());
    no_panic(&o);
    assert!(o.success, "{}\n{}", o.stdout, o.stderr);
    let (state, stage, reason) = &frame_states(&exp)["ISS999-E-000002"];
    assert_eq!((state.as_str(), stage.as_str()), ("rejected", "scene"));
    assert!(
        reason.contains("ISS999-E-000002_camera.json") && reason.contains("not a rotation"),
        "{reason}"
    );
    // Nothing is accepted any more: no mosaic of it is left behind.
    assert!(!exp.join("geo/mosaic.vrt").exists());
    let html = std::fs::read_to_string(exp.join("report/index.html")).unwrap();
    assert!(
        html.contains("not a rotation") && html.contains("3 rejected"),
        "report"
    );
}

#[test]
fn a_timelapse_where_every_frame_fails_exits_2_and_still_reports() {
    let dir = tempfile::tempdir().unwrap();
    // Straight down (pitch exactly 0: the pose that once gave a
    // non-rotation and stopped the scene export), and no render possible.
    let exp = small_timelapse(dir.path(), 0.0);
    for n in 1..=3 {
        block_render(&exp, n);
    }
    let o = run_issgeo(&["run", s(&exp)], dir.path());
    no_panic(&o);
    no_temp_files(&exp);
    assert_eq!(o.code, Some(2), "{}\n{}", o.stdout, o.stderr);
    assert!(
        o.stderr.contains("no frame could be georeferenced")
            && o.stderr
                .contains("0 of 3 frames georeferenced (0 low confidence, 3 rejected, 0 missing)"),
        "{}",
        o.stderr
    );
    for (id, (state, _, reason)) in frame_states(&exp) {
        assert_eq!(state, "rejected", "{id}");
        assert!(reason.contains(&format!("{id}_sim.png")), "{id}: {reason}");
    }
    assert!(exp.join("report/index.html").is_file());
    assert!(!exp.join("geo/mosaic.vrt").exists());
    // The nadir cameras of the renders are proper rotations in the scene.
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(exp.join("scene/scene.json")).unwrap())
            .unwrap();
    let frames = scene["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    for f in frames {
        let r: Vec<Vec<f64>> = (0..3)
            .map(|i| {
                (0..3)
                    .map(|j| f["rot_cam_to_ecef_rows"][i][j].as_f64().unwrap())
                    .collect()
            })
            .collect();
        for a in 0..3 {
            for b in 0..3 {
                let dot: f64 = (0..3).map(|k| r[k][a] * r[k][b]).sum();
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-9, "{f}");
            }
        }
        assert_eq!(f["pitch_deg"].as_f64(), Some(0.0));
    }
}

/// Every photo of a synthetic timelapse replaced by a black one with the
/// same EXIF: no lights at all.
fn blacken_photos(exp: &Path) {
    for n in 1..=3 {
        issgeo_suite::blacken_photo(&exp.join(format!("raw/ISS999-E-00000{n}.JPG")));
    }
}

#[test]
fn frames_that_cannot_be_oriented_are_rejected_and_reported_never_guessed() {
    // Blind orientation (no pointing, no search window in exp.toml), every
    // photo black: each frame gets the "no usable lights" status at orient,
    // none a pointing; the run goes through to the report and exits 2.
    let dir = tempfile::tempdir().unwrap();
    let exp = dir.path().join("exp");
    let o = run_issgeo(
        &["synth", s(&exp), "--frames", "3", "--size", "640x426"],
        dir.path(),
    );
    assert!(o.success, "{}{}", o.stdout, o.stderr);
    std::fs::write(
        exp.join("exp.toml"),
        "[experiment]\nmission = \"ISS999\"\n\n[time]\nestimate_clock = false\n",
    )
    .unwrap();
    blacken_photos(&exp);
    let o = run_issgeo(&["run", s(&exp)], dir.path());
    no_panic(&o);
    no_temp_files(&exp);
    assert_eq!(o.code, Some(2), "{}\n{}", o.stdout, o.stderr);
    assert!(
        o.stderr
            .contains("0 of 3 frames georeferenced (0 low confidence, 3 rejected, 0 missing)"),
        "{}",
        o.stderr
    );
    for (id, (state, stage, reason)) in frame_states(&exp) {
        assert_eq!(
            (state.as_str(), stage.as_str()),
            ("rejected", "orient"),
            "{id}"
        );
        assert!(reason.contains("light sources"), "{id}: {reason}");
        assert!(!exp.join(format!("orient/{id}.json")).exists(), "{id}");
    }
    assert!(!exp.join("orientation.json").exists());
    assert!(!exp.join("geo/mosaic.vrt").exists());
    let html = std::fs::read_to_string(exp.join("report/index.html")).unwrap();
    assert!(
        html.contains("light sources") && html.contains("3 rejected"),
        "report"
    );
    // The orient stage alone says that nothing could be oriented.
    let o = run_issgeo(&["orient", s(&exp)], dir.path());
    fails_with(&o, &["no frame could be oriented", "status.json"]);

    // The timelapse pointing of `[search]` (synth's exp.toml) when no photo
    // can be read: every frame rejected at orient with why, exit 2.
    let exp = dir.path().join("exp2");
    let o = run_issgeo(
        &["synth", s(&exp), "--frames", "3", "--size", "640x426"],
        dir.path(),
    );
    assert!(o.success, "{}{}", o.stdout, o.stderr);
    for n in 1..=3 {
        let p = exp.join(format!("raw/ISS999-E-00000{n}.JPG"));
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    }
    let o = run_issgeo(&["run", s(&exp)], dir.path());
    no_panic(&o);
    assert_eq!(o.code, Some(2), "{}\n{}", o.stdout, o.stderr);
    for (id, (state, stage, reason)) in frame_states(&exp) {
        assert_eq!(
            (state.as_str(), stage.as_str()),
            ("rejected", "orient"),
            "{id}"
        );
        assert!(
            reason.contains("no pointing for the timelapse")
                && reason.contains("ISS999-E-000001.JPG")
                && reason.contains("truncated"),
            "{id}: {reason}"
        );
    }
    assert!(exp.join("report/index.html").is_file());
}

#[test]
fn non_finite_and_out_of_range_numbers_name_the_key_or_flag_and_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let toml = dir.path().join("exp.toml");
    for (text, key, range) in [
        (
            "[orientation]\nyaw_deg = nan\npitch_deg = 40.0\nroll_deg = 0.0\n",
            "orientation.yaw_deg",
            "[-360, 360]",
        ),
        (
            "[search]\npitch = { min_deg = 0.0, max_deg = 60.0, step_deg = -5.0 }\n",
            "search.pitch.step_deg",
            "(0, 360]",
        ),
        (
            "[orbit]\nmax_gap_days = -2.0\n",
            "orbit.max_gap_days",
            "(0, 36500]",
        ),
        (
            "[qc]\nmin_ssim_low = inf\n",
            "qc.min_ssim_low",
            "not a finite number",
        ),
    ] {
        std::fs::write(&toml, text).unwrap();
        let o = run_issgeo(&["config", s(&toml)], dir.path());
        fails_with(&o, &["exp.toml", key, range]);
    }
    let ph = photo();
    for (flag, value, range) in [
        ("--yaw", "nan", "[-360, 360]"),
        ("--pitch", "inf", "[-90, 90]"),
        ("--k1", "-7", "[-1, 1]"),
        ("--max-gap-days", "-1", "(0, 36500]"),
        ("--offset-h", "nan", "[-8784, 8784]"),
        ("--exposure", "0", "(0, 1000000]"),
    ] {
        let o = run_issgeo(
            &[
                "render",
                "--photo",
                s(&ph),
                flag,
                value,
                "--out",
                s(dir.path()),
            ],
            dir.path(),
        );
        fails_with(&o, &[flag, range]);
        assert_eq!(o.code, Some(2), "{flag}: clap's usage error");
    }
    let o = run_issgeo(
        &[
            "orient",
            "--photo",
            s(&ph),
            "--out",
            s(dir.path()),
            "--pitch",
            "0:nan:5",
        ],
        dir.path(),
    );
    fails_with(&o, &["--pitch", "[-90, 90]"]);
}
