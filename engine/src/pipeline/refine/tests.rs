//! The refinement stage on a synthetic frame with known truth: its first
//! georeferencing is shifted and sheared by a known smooth field of a few
//! rectified pixels (through its GCPs), and the refinement against the
//! texture the frame was rendered from must recover the field and halve the
//! check-point error. Then bad inputs: a reference that does not cover the
//! frame, an empty window, an all-black reference, a missing reference.

use std::path::PathBuf;

use super::*;
use crate::camera::Camera;
use crate::eval::{EvalOptions, evaluate_frame};
use crate::gcp::{PointsFile, PointsRow, read_points, write_points};
use crate::pipeline::stages;
use crate::simulate::truth::tests::default_camera;
use crate::simulate::{
    Degradation, ExifFields, TimelapseSpec, encode_jpeg_with_exif, exact_gcps_grid,
};
use crate::warp::Gcp;

const ID: &str = "ISS999-E-000001";

/// The known error of the first georeferencing, rectified px of `grid0`:
/// a shift of (2.5, −2) px, sheared by ±1 px across the rows and ±0.75 px
/// across the columns.
fn field_px(x: f64, y: f64, grid0: &GeoGrid) -> (f64, f64) {
    let (xn, yn) = (x / grid0.width as f64, y / grid0.height as f64);
    (2.5 + 2.0 * (yn - 0.5), -2.0 + 1.5 * (xn - 0.5))
}

struct Setup {
    _dir: tempfile::TempDir,
    root: PathBuf,
    camera: Camera,
    earth: crate::earth::EarthModel,
    truth: Vec<Gcp>,
    perturbed: Vec<Gcp>,
    grid0: GeoGrid,
}

fn write_config(root: &Path, extra: &str) {
    std::fs::write(
        root.join("exp.toml"),
        format!("[experiment]\nmission = \"ISS999\"\n\n[georef]\ngeoloc = false\ncompare_every = 0\n\n{extra}"),
    )
    .unwrap();
}

/// A 600×400 render of the default synthetic view (Italy and the Alps,
/// ~1–2 km per pixel), exact GCPs on a 30×20 grid, moved by [`field_px`],
/// written as an experiment, and its first georeferencing run.
fn setup(extra_config: &str) -> Setup {
    let spec = TimelapseSpec {
        width_px: 600,
        height_px: 400,
        degradation: Degradation::none(),
        ..TimelapseSpec::default()
    };
    let camera = default_camera(&spec);
    let earth = spec.earth;
    let tex_path = crate::testing::repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg");
    let tex = crate::texture::Texture::load(&tex_path).unwrap();
    let r = crate::render::render(
        &camera,
        &earth,
        &tex,
        None,
        &crate::render::RenderOptions {
            exposure: spec.exposure,
        },
    )
    .unwrap();
    let photo = image::DynamicImage::ImageLuma8(r.to_gray8()).to_rgb8();
    let truth = exact_gcps_grid(&camera, &earth, 30, 20);
    let grid0 = crate::georef::georeference(&photo, &truth, &Default::default())
        .unwrap()
        .grid;
    let perturbed: Vec<Gcp> = truth
        .iter()
        .map(|g| {
            let (x, y) = grid0.lonlat_to_pixel(g.lon_deg, g.lat_deg);
            let (dx, dy) = field_px(x, y, &grid0);
            let (lon, lat) = grid0.pixel_to_lonlat(x + dx, y + dy);
            Gcp {
                lon_deg: lon,
                lat_deg: lat,
                ..*g
            }
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("exp");
    for d in ["raw", "gcps"] {
        std::fs::create_dir_all(root.join(d)).unwrap();
    }
    write_config(&root, extra_config);
    let jpg = encode_jpeg_with_exif(
        &photo,
        95,
        &ExifFields {
            make: spec.make.clone(),
            model: spec.model.clone(),
            time_utc: spec.start_utc,
            utc_offset_s: None,
            focal_mm: spec.focal_mm,
            width_px: spec.width_px,
            height_px: spec.height_px,
        },
    )
    .unwrap();
    std::fs::write(root.join(format!("raw/{ID}.JPG")), jpg).unwrap();
    let file = PointsFile {
        rows: perturbed
            .iter()
            .map(|g| PointsRow::from_gcp(g, true, 0.0, 0.0))
            .collect(),
        ..PointsFile::default()
    };
    write_points(&root.join(format!("gcps/{ID}.points")), &file).unwrap();
    let (ctx, frames, mut status) = open(&root);
    stages::georef(&ctx, &frames, &mut status, false, |_, _| true).unwrap();
    status.save(&ctx.exp.status_json()).unwrap();
    assert_eq!(status.frames[ID].state, FrameState::Ok, "{status:?}");
    Setup {
        _dir: dir,
        root,
        camera,
        earth,
        truth,
        perturbed,
        grid0,
    }
}

fn open(root: &Path) -> (Context, Vec<Frame>, StatusFile) {
    let exp = Experiment::open(root).unwrap();
    let frames = exp.frames().unwrap();
    let status = StatusFile::load(&exp.status_json()).unwrap();
    (Context::new(exp).unwrap(), frames, status)
}

fn run_refine(root: &Path) -> (Result<()>, StatusFile) {
    let (ctx, frames, mut status) = open(root);
    let r = refine(&ctx, &frames, &mut status, true, |_, _| true);
    status.save(&ctx.exp.status_json()).unwrap();
    (r, status)
}

/// Median of the check-point errors inside the GCPs' hull, m.
fn median_m(s: &Setup, gcps: &[Gcp]) -> f64 {
    let opts = EvalOptions {
        grid_step_px: 8,
        ..EvalOptions::default()
    };
    evaluate_frame(ID, gcps, &s.camera, &s.earth, &opts)
        .unwrap()
        .inside_hull
        .all
        .median_m
        .unwrap()
}

#[test]
fn a_known_smooth_error_of_the_first_georeferencing_is_recovered_and_halved() {
    let s = setup("");
    let exp = Experiment::open(&s.root).unwrap();
    let id = FrameId::parse(ID).unwrap();
    let rect1 = std::fs::read(exp.rect_tif(&id)).unwrap();
    let (r, status) = run_refine(&s.root);
    r.unwrap();
    let st = &status.frames[ID];
    assert_eq!(st.state, FrameState::Ok, "{st:?}");
    assert_eq!(st.stage, "refine");
    assert_eq!(
        std::fs::read(exp.rect_tif(&id)).unwrap(),
        rect1,
        "geo/ untouched"
    );

    // The flow at the GCPs against the truth: the content drawn at the
    // perturbed position belongs at the true one.
    let (_, grid1) = read_rect_tif(&exp.rect_tif(&id)).unwrap();
    let corrected = read_points(&corrected_points(&exp, &id)).unwrap();
    assert_eq!(corrected.extra_columns, ["u", "v", "flag"]);
    let mut gcp_epe = Vec::new();
    for ((row, t), p) in corrected.rows.iter().zip(&s.truth).zip(&s.perturbed) {
        if row.extra[2] != "corrected" {
            continue;
        }
        let (u, v): (f64, f64) = (row.extra[0].parse().unwrap(), row.extra[1].parse().unwrap());
        let (px, py) = grid1.lonlat_to_pixel(p.lon_deg, p.lat_deg);
        let (tx, ty) = grid1.lonlat_to_pixel(t.lon_deg, t.lat_deg);
        gcp_epe.push((u - (tx - px)).hypot(v - (ty - py)));
    }
    gcp_epe.sort_by(f64::total_cmp);
    let n = gcp_epe.len();
    assert!(n > 100, "{n} corrected GCPs of {}", corrected.rows.len());
    let (epe_med, epe_p90) = (gcp_epe[n / 2], gcp_epe[n * 9 / 10]);

    // The dense flow against the true field, where the stage trusts it
    // (valid, with contrast in both images) and everywhere on the photo.
    let flow = crate::flow::read_flow_npy(&flow_npy(&exp, &id)).unwrap();
    let side: FlowSidecar =
        serde_json::from_str(&std::fs::read_to_string(flow_json(&exp, &id)).unwrap()).unwrap();
    let win = side.window_px;
    assert_eq!((flow.width, flow.height), (win.width(), win.height()));
    let (rgba, _) = read_rect_tif(&exp.rect_tif(&id)).unwrap();
    let (grey, alpha) = crate::refine::grey_of_rgba(&rgba);
    let viirs = crate::io::read_raster(&viirs_tif(&exp, &id)).unwrap();
    let vbytes: Vec<u8> = viirs.bands[0].iter().map(|&v| v as u8).collect();
    let inputs = crate::refine::flow_inputs(
        &grey,
        &alpha,
        &vbytes,
        &vec![true; vbytes.len()],
        grid1.width as usize,
        win,
    )
    .unwrap();
    let cfg = FlowSection::default();
    let (mut trusted, mut all) = (Vec::new(), Vec::new());
    for j in (0..flow.height).step_by(2) {
        for i in (0..flow.width).step_by(2) {
            let (lx, ly) = (i as f64 + 0.5, j as f64 + 0.5);
            let (gx, gy) = (win.x0 as f64 + lx, win.y0 as f64 + ly);
            if !alpha[(win.y0 + j) * grid1.width as usize + win.x0 + i] {
                continue;
            }
            // True position: invert q = t + field(t) on grid0 by fixed point.
            let (lon, lat) = grid1.pixel_to_lonlat(gx, gy);
            let q = s.grid0.lonlat_to_pixel(lon, lat);
            let mut t = q;
            for _ in 0..6 {
                let d = field_px(t.0, t.1, &s.grid0);
                t = (q.0 - d.0, q.1 - d.1);
            }
            let (tlon, tlat) = s.grid0.pixel_to_lonlat(t.0, t.1);
            let (tx, ty) = grid1.lonlat_to_pixel(tlon, tlat);
            let f = flow.uv[j * flow.width + i];
            let e = (f64::from(f[0]) - (tx - gx)).hypot(f64::from(f[1]) - (ty - gy));
            all.push(e);
            if inputs.usable_at(lx, ly, cfg.contrast_radius_px, cfg.min_contrast) {
                trusted.push(e);
            }
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (dense_trusted, dense_all) = (med(&mut trusted), med(&mut all));
    let trusted_frac = trusted.len() as f64 / all.len() as f64;

    let before = median_m(&s, &s.perturbed);
    let after_kept = median_m(&s, &corrected.enabled_gcps());
    let exact = median_m(&s, &s.truth);
    let (ncc0, ncc1) = (
        st.metrics["ncc_viirs_before"],
        st.metrics["ncc_viirs_after"],
    );

    // The same with the uncorrected GCPs disabled for the second pass.
    write_config(&s.root, "[flow]\ndisable_uncorrected = true\n");
    let (r, status) = run_refine(&s.root);
    r.unwrap();
    let st2 = &status.frames[ID];
    assert_eq!(st2.state, FrameState::Ok, "{st2:?}");
    let only = read_points(&corrected_points(&exp, &id)).unwrap();
    assert_eq!(
        only.enabled_gcps().len(),
        n,
        "the corrected GCPs stay enabled"
    );
    let after_only = median_m(&s, &only.enabled_gcps());
    eprintln!(
        "field |d| ≈ 3.2 px; flow EPE at the {n} corrected GCPs: median {epe_med:.2} px, p90 \
         {epe_p90:.2} px; dense EPE median {dense_trusted:.2} px where trusted ({:.0}% of the \
         photo), {dense_all:.2} px everywhere; check points in the hull, median: first pass \
         {before:.0} m, second pass {after_kept:.0} m (uncorrected GCPs kept) / {after_only:.0} m \
         (disabled), exact GCPs {exact:.0} m; NCC vs reference {ncc0:.3} → {ncc1:.3} (kept) / \
         {:.3} (disabled)",
        100.0 * trusted_frac,
        st2.metrics["ncc_viirs_after"]
    );
    assert!(
        epe_med < 0.5 && epe_p90 < 2.5,
        "GCP EPE median {epe_med} px, p90 {epe_p90}"
    );
    assert!(
        dense_trusted < 1.0,
        "dense EPE median {dense_trusted} px where trusted"
    );
    assert!(
        after_kept < before,
        "before {before} m, after {after_kept} m"
    );
    assert!(
        after_only <= 0.5 * before,
        "before {before} m, after {after_only} m"
    );
    assert!(ncc1 > ncc0, "{st:?}");
    assert!(st2.metrics["ncc_viirs_after"] > ncc0, "{st2:?}");

    // The outputs of the second georeferencing and the quick look.
    let g2 = crate::georef::output_paths(&geo2_dir(&exp), ID);
    for p in [&g2.rect_tif, &g2.vrt, &g2.pixel_mapping_csv] {
        assert!(p.is_file(), "{}", p.display());
    }
    assert!(geo2_dir(&exp).join(format!("{ID}_overlay.png")).is_file());
    let v = crate::io::read_raster(&viirs_tif(&exp, &id)).unwrap();
    assert_eq!(
        (v.width as u32, v.height as u32),
        (grid1.width, grid1.height)
    );
    assert_eq!(v.geotransform, grid1.geotransform());
    // A second run finds everything up to date.
    let (ctx, frames, mut status) = open(&s.root);
    let before = status.frames[ID].clone();
    let mut skipped = false;
    refine(&ctx, &frames, &mut status, false, |_, st| {
        skipped |= st.metrics.contains_key("skipped");
        true
    })
    .unwrap();
    assert!(skipped, "the second run should skip the frame");
    // The record of the run that did the work is kept.
    assert_eq!(status.frames[ID], before);
}

#[test]
fn bad_references_and_windows_flag_the_frame_and_keep_the_first_georeferencing() {
    let s = setup("");
    let exp = Experiment::open(&s.root).unwrap();
    let id = FrameId::parse(ID).unwrap();
    let rect1 = std::fs::read(exp.rect_tif(&id)).unwrap();
    // Rasters: one over eastern Asia, one all black over Europe.
    let (w, h) = (500, 400);
    let far = s.root.join("far.tif");
    let lights: Vec<f32> = (0..w * h).map(|k| (k % 17) as f32).collect();
    crate::io::write_geotiff_f32(
        &far,
        w,
        h,
        &[&lights],
        &[],
        Some([100.0, 0.1, 0.0, 50.0, 0.0, -0.1]),
        Some(4326),
    )
    .unwrap();
    let black = s.root.join("black.tif");
    crate::io::write_geotiff_f32(
        &black,
        w,
        h,
        &[&vec![0.0; w * h]],
        &[],
        Some([-10.0, 0.1, 0.0, 70.0, 0.0, -0.1]),
        Some(4326),
    )
    .unwrap();
    let cases = [
        (
            "[viirs]\nreference = \"far.tif\"\n",
            vec!["far.tif", "does not cover"],
        ),
        (
            "[viirs]\nreference = \"black.tif\"\n",
            vec!["black.tif", "flat"],
        ),
        (
            "[flow]\nwindow = { x0 = 0.5, x1 = 0.5001, y0 = 0.0, y1 = 1.0 }\n",
            vec!["empty", "flow.window"],
        ),
    ];
    for (cfg, words) in cases {
        write_config(&s.root, cfg);
        let _ = std::fs::remove_file(corrected_points(&exp, &id));
        let (r, status) = run_refine(&s.root);
        r.unwrap();
        let st = &status.frames[ID];
        let reason = st.reason.clone().unwrap_or_default();
        assert_eq!(st.state, FrameState::LowConfidence, "{cfg}: {st:?}");
        assert!(reason.contains(ID), "{reason}");
        for w in words {
            assert!(reason.contains(w), "{cfg}: '{w}' not in {reason}");
        }
        assert!(!corrected_points(&exp, &id).exists(), "{cfg}");
        assert_eq!(
            std::fs::read(exp.rect_tif(&id)).unwrap(),
            rect1,
            "{cfg}: geo/ untouched"
        );
        // The first georeferencing's metrics are still there.
        assert!(st.metrics.contains_key("ncc_viirs"), "{st:?}");
    }
    // A missing reference stops the stage with the file's name.
    write_config(&s.root, "[viirs]\nreference = \"nope.tif\"\n");
    let (r, _) = run_refine(&s.root);
    let e = r.unwrap_err().to_string();
    assert!(e.contains("nope.tif"), "{e}");
    // Nonsense values are refused when the configuration is read.
    write_config(
        &s.root,
        "[flow]\nwindow = { x0 = 0.8, x1 = 0.2, y0 = 0.0, y1 = 1.0 }\n",
    );
    let e = Experiment::open(&s.root).unwrap_err().to_string();
    assert!(e.contains("flow") && e.contains("x0"), "{e}");
    write_config(&s.root, "[flow]\ngeoref2 = \"some\"\n");
    let e = Experiment::open(&s.root).unwrap_err().to_string();
    assert!(e.contains("georef2"), "{e}");
}

#[test]
fn frame_selection_for_the_second_georeferencing() {
    let ids: Vec<FrameId> = (1..=7)
        .map(|n| FrameId::parse(&format!("ISS067-E-{n:06}")).unwrap())
        .collect();
    let nums = |s: &BTreeSet<FrameId>| s.iter().map(|i| i.number).collect::<Vec<_>>();
    let kw = |k: &str| FrameSelection::Keyword(k.into());
    assert_eq!(nums(&kw("all").select(&ids)).len(), 7);
    assert_eq!(nums(&kw("subset").select(&ids)), [1, 4, 7]);
    assert!(kw("none").select(&ids).is_empty());
    assert_eq!(
        nums(&FrameSelection::Numbers(vec![2, 9, 5]).select(&ids)),
        [2, 5]
    );
    assert_eq!(nums(&kw("subset").select(&ids[..1])), [1]);
    assert!(kw("most").validate().is_err());
    // Round trip through TOML.
    let cfg: crate::pipeline::ExperimentConfig =
        toml::from_str("[flow]\ngeoref2 = [364481, 364490]\n").unwrap();
    assert_eq!(
        cfg.flow.georef2,
        FrameSelection::Numbers(vec![364481, 364490])
    );
}
