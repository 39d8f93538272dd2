use super::*;
use crate::camera::Intrinsics;
use crate::pipeline::layout::FrameStatus;

/// A small experiment folder with what the report reads: 4 frames (ok,
/// low-confidence, missing, rejected), `.points`, cameras, one comparison
/// PNG and a track.
pub(crate) fn fixture(root: &Path) -> (Experiment, Vec<Frame>, StatusFile) {
    for d in ["raw", "gcps", "geo"] {
        std::fs::create_dir_all(root.join(d)).unwrap();
    }
    std::fs::write(root.join("exp.toml"), "[export]\nthumbnail_px = 200\n").unwrap();
    let t0: DateTime<Utc> = "2022-03-01T02:00:00Z".parse().unwrap();
    let mut status = StatusFile::default();
    let mut track = String::from(crate::orbit::track::TRACK_CSV_HEADER);
    track.push('\n');
    for n in [1u64, 2, 4] {
        let id = format!("ISS999-E-00000{n}");
        std::fs::write(root.join("raw").join(format!("{id}.JPG")), b"x").unwrap();
        let lon0 = 2.0 + 0.6 * n as f64;
        // GCPs on a 5 x 4 grid of 1 x 0.75 degrees, residuals 0.2 .. 2.1 px.
        let mut pts = String::from("mapX,mapY,sourceX,sourceY,enable,dX,dY,residual\n");
        for k in 0..20 {
            let (c, r) = ((k % 5) as f64, (k / 5) as f64);
            pts.push_str(&format!(
                "{},{},{},{},1,0,0,{}\n",
                lon0 + 0.25 * c,
                48.0 + 0.25 * r,
                10.0 + 20.0 * c,
                -(10.0 + 20.0 * r),
                0.2 + 0.1 * k as f64
            ));
        }
        std::fs::write(root.join("gcps").join(format!("{id}.points")), pts).unwrap();
        let cam = FrameCamera {
            frame: id.clone(),
            time_utc: t0 + chrono::Duration::seconds(2 * n as i64),
            position_ecef_m: [4.2e6, 0.3e6, 4.9e6],
            rot_cam_to_ecef: glam::DMat3::IDENTITY.to_cols_array(),
            intrinsics: Intrinsics {
                width_px: 100,
                height_px: 80,
                focal_m: 0.05,
                sensor_width_m: 0.036,
                sensor_height_m: 0.024,
                k1: 0.0,
            },
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            focal_scale: 1.0,
            rms_px: 1.0,
            median_px: 0.8,
            inliers: 100,
            observations: 120,
            sigma_yaw_deg: None,
            sigma_pitch_deg: None,
            sigma_roll_deg: None,
            sigma_focal_scale: None,
        };
        cam.save(&root.join("gcps").join(format!("{id}_camera.json")))
            .unwrap();
        track.push_str(&format!(
            "{},{},{},420.0,7000,0,0\n",
            cam.time_utc.to_rfc3339(),
            47.0 + 0.1 * n as f64,
            lon0
        ));
        let (state, reason) = match n {
            1 => (FrameState::Ok, None),
            2 => (
                FrameState::LowConfidence,
                Some("qc: inliers 18 < 30 (qc.min_inliers_low)"),
            ),
            _ => (FrameState::Rejected, Some("qc: qc_loo_rms_px 40 > 25 <&>")),
        };
        let mut s = FrameStatus::ok("qc")
            .with("gcps", 20.0)
            .with("inliers", 300.0 / n as f64)
            .with("ncc_viirs", 0.6 - 0.1 * n as f64)
            .with("qc_ssim", 0.3)
            .with("qc_loo_rms_px", 1.2)
            .with("qc_confidence", 0.9);
        s.state = state;
        s.reason = reason.map(str::to_string);
        status.frames.insert(id, s);
    }
    status.frames.insert(
        "ISS999-E-000003".into(),
        FrameStatus::rejected("discover", "no photo"),
    );
    status.frames.get_mut("ISS999-E-000003").unwrap().state = FrameState::Missing;
    std::fs::write(root.join("track.csv"), track).unwrap();
    // A colourful comparison PNG for frame 1.
    let img = image::RgbImage::from_fn(400, 160, |x, y| {
        image::Rgb([
            (x % 256) as u8,
            (y * 255 / 160) as u8,
            ((x + y) % 200) as u8,
        ])
    });
    img.save(root.join("geo").join("ISS999-E-000001_compare.png"))
        .unwrap();
    let exp = Experiment::open(root).unwrap();
    let frames = exp.frames().unwrap();
    (exp, frames, status)
}

/// Every `src="…"` and `href="…"` of an HTML text.
fn links(html: &str) -> Vec<String> {
    let mut out = Vec::new();
    for attr in ["src=\"", "href=\""] {
        let mut rest = html;
        while let Some(i) = rest.find(attr) {
            rest = &rest[i + attr.len()..];
            let end = rest.find('"').unwrap();
            out.push(rest[..end].to_string());
            rest = &rest[end..];
        }
    }
    out
}

#[test]
fn report_table_links_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let (exp, frames, status) = fixture(dir.path());
    let index = write_report(&exp, &frames, &status).unwrap().index;
    let html = std::fs::read_to_string(&index).unwrap();
    // Every frame has a row, with its state class; the reason is escaped.
    for id in [
        "ISS999-E-000001",
        "ISS999-E-000002",
        "ISS999-E-000003",
        "ISS999-E-000004",
    ] {
        assert!(html.contains(&format!("<tr id=\"{id}\">")), "{id}");
    }
    assert!(html.contains("state low_confidence\">low_confidence"));
    assert!(html.contains("40 &gt; 25 &lt;&amp;&gt;"));
    assert!(html.contains("1 ok") && html.contains("1 missing") && html.contains("1 rejected"));
    // Links are relative and resolve inside report/.
    let report_dir = index.parent().unwrap();
    let l = links(&html);
    assert!(l.len() >= 5, "{l:?}");
    for rel in &l {
        assert!(!rel.starts_with('/') && !rel.contains(".."), "{rel}");
        assert!(report_dir.join(rel).is_file(), "{rel} does not exist");
    }
    // The thumbnail is scaled to [export] thumbnail_px.
    let t = image::open(report_dir.join("thumbs/ISS999-E-000001_compare.png")).unwrap();
    assert_eq!((t.width(), t.height()), (200, 80));
    // The map has one footprint polygon per frame with GCPs and the track.
    let map = std::fs::read_to_string(report_dir.join("plots/map.svg")).unwrap();
    assert_eq!(map.matches("<polygon").count(), 3, "{map}");
    let hist = std::fs::read_to_string(report_dir.join("plots/residuals.svg")).unwrap();
    assert!(hist.contains("60 GCPs"));
    let ncc = std::fs::read_to_string(report_dir.join("plots/ncc.svg")).unwrap();
    assert!(ncc.contains("time since the first frame"));
    // No temporaries left.
    for e in std::fs::read_dir(report_dir).unwrap() {
        let n = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!n.contains(".tmp"), "{n}");
    }
}

#[test]
fn unreadable_frame_files_reject_that_frame_and_the_report_is_still_written() {
    let dir = tempfile::tempdir().unwrap();
    let (exp, frames, status) = fixture(dir.path());
    let gcps = dir.path().join("gcps");
    // Frame 2 (low confidence): its camera is not JSON. Frame 4 (already
    // rejected): its .points file is truncated. Frame 1 (ok): its
    // comparison PNG is not a PNG. The track is garbage.
    let cam2 = gcps.join("ISS999-E-000002_camera.json");
    std::fs::write(&cam2, "{ not json").unwrap();
    std::fs::write(gcps.join("ISS999-E-000004.points"), "mapX,mapY\n1,x\n").unwrap();
    std::fs::write(
        dir.path().join("geo").join("ISS999-E-000001_compare.png"),
        b"nope",
    )
    .unwrap();
    std::fs::write(dir.path().join("track.csv"), "no,header\n").unwrap();
    let r = write_report(&exp, &frames, &status).unwrap();
    assert_eq!(r.rejected.len(), 1, "{:?}", r.rejected);
    assert_eq!(r.rejected[0].0, "ISS999-E-000002");
    assert!(
        r.rejected[0].1.contains("ISS999-E-000002_camera.json"),
        "{:?}",
        r.rejected
    );
    let html = std::fs::read_to_string(&r.index).unwrap();
    assert!(
        html.contains("0 low confidence") && html.contains("2 rejected"),
        "summary"
    );
    assert!(
        html.contains("ISS999-E-000004.points"),
        "the note on frame 4"
    );
    assert!(html.contains("no thumbnail") && html.contains("ISS999-E-000001_compare.png"));
    assert!(html.contains("No ground track on the map") && html.contains("track.csv"));
    // Frame 1 keeps its row and state.
    assert!(html.contains("state ok\">ok"), "frame 1 still ok");
}

#[test]
fn track_and_longitudes() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("track.csv");
    std::fs::write(&p, "time_utc,lat_deg,lon_deg\nT,10.5,179.5\nT,11,-179.5\n").unwrap();
    assert_eq!(
        read_track_csv(&p).unwrap(),
        vec![(10.5, 179.5), (11.0, -179.5)]
    );
    assert!((unwrap_lon(-179.5, 179.5) - 180.5).abs() < 1e-12);
    assert!((unwrap_lon(10.0, 0.0) - 10.0).abs() < 1e-12);
    std::fs::write(&p, "time_utc,lat_deg,lon_deg\nT,x,1\n").unwrap();
    let e = read_track_csv(&p).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("lat_deg"), "{e}");
}

/// The Chromium binary, if any.
fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| {
            std::process::Command::new(b)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
}

/// Headless Chromium renders the report: the screenshot is not blank, it
/// shows the map's track colour and the state colours of the table.
/// Without Chromium: a notice, or a failure when CI=true.
#[test]
fn report_renders_in_chromium() {
    let Some(bin) = chromium() else {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but chromium is not installed (apt-get install chromium)"
        );
        eprintln!("note: chromium is not on PATH; skipping the report rendering check");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (exp, frames, status) = fixture(dir.path());
    let index = write_report(&exp, &frames, &status).unwrap().index;
    let shot = dir.path().join("shot.png");
    let profile = dir.path().join("profile");
    let mut child = std::process::Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--window-size=1200,1600",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!(
            "file://{}",
            index.canonicalize().unwrap().display()
        ))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Chromium can hang on a starved machine: give it 90 s.
    let t = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t.elapsed().as_secs() > 90 {
            let _ = child.kill();
            panic!("chromium did not finish within 90 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    let img = image::open(&shot).unwrap().to_rgb8();
    assert_eq!((img.width(), img.height()), (1200, 1600));
    let mut colours = std::collections::HashSet::new();
    let near = |p: &image::Rgb<u8>, c: plotters::style::RGBColor| {
        (i32::from(p.0[0]) - i32::from(c.0)).abs() <= 8
            && (i32::from(p.0[1]) - i32::from(c.1)).abs() <= 8
            && (i32::from(p.0[2]) - i32::from(c.2)).abs() <= 8
    };
    let (mut track, mut ok, mut low) = (0, 0, 0);
    for p in img.pixels() {
        colours.insert(p.0);
        track += usize::from(near(p, plots::TRACK_RGB));
        ok += usize::from(near(p, plots::state_rgb(Some(FrameState::Ok))));
        low += usize::from(near(p, plots::state_rgb(Some(FrameState::LowConfidence))));
    }
    assert!(
        colours.len() > 100,
        "only {} colours: blank page?",
        colours.len()
    );
    // The track is drawn 3 px wide with dots: hundreds of pixels.
    assert!(track > 300, "{track} track-coloured pixels: no map?");
    assert!(ok > 200 && low > 200, "state colours: ok {ok}, low {low}");
    if let Ok(keep) = std::env::var("ISSGEO_KEEP_SCREENSHOT") {
        std::fs::copy(&shot, keep).unwrap();
    }
}
