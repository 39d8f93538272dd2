//! Tests with the real models on real images. Reference outputs
//! (onnxruntime 1.32, fp32 models) are in `data/matcher/` (see its README).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use image::RgbImage;
use nalgebra::{Matrix3, Vector3};

use super::*;
use crate::testing::{repo_data, repo_root, shared_data};

// ---------------------------------------------------------------------------
// A minimal .npy reader for the reference arrays (little-endian, C order).

struct Npy {
    shape: Vec<usize>,
    descr: String,
    data: Vec<u8>,
}

fn read_npy(path: &Path) -> Npy {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&b[..6], b"\x93NUMPY", "{}: not an npy file", path.display());
    let (hlen, start) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        _ => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
    };
    let header = std::str::from_utf8(&b[start..start + hlen]).unwrap();
    assert!(header.contains("'fortran_order': False"), "{header}");
    let field = |k: &str| {
        let i = header.find(k).unwrap() + k.len();
        header[i..].trim_start_matches([':', ' ']).to_string()
    };
    let descr = field("'descr'");
    let descr = descr.split('\'').nth(1).unwrap().to_string();
    let shape_s = field("'shape'");
    let shape_s = &shape_s[1..shape_s.find(')').unwrap()];
    let shape = shape_s
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect();
    Npy {
        shape,
        descr,
        data: b[start + hlen..].to_vec(),
    }
}

impl Npy {
    fn f32(&self) -> Vec<f32> {
        assert_eq!(self.descr, "<f4");
        self.data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }
    fn i64(&self) -> Vec<i64> {
        assert_eq!(self.descr, "<i8");
        self.data
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect()
    }
    fn i32(&self) -> Vec<i32> {
        assert_eq!(self.descr, "<i4");
        self.data
            .chunks_exact(4)
            .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }
}

fn reference(name: &str) -> Npy {
    read_npy(&repo_data(&format!("matcher/ref/{name}")))
}

fn load_png(path: &Path) -> RgbImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8()
}

// ---------------------------------------------------------------------------
// Shared matchers (loading LightGlue takes a few seconds).

fn native_cfg() -> MatcherConfig {
    MatcherConfig {
        long_side: 0,
        ..MatcherConfig::default()
    }
}

/// Native image size, sub-pixel refinement on.
fn matcher() -> &'static Matcher {
    static M: OnceLock<Matcher> = OnceLock::new();
    M.get_or_init(|| Matcher::new(native_cfg()).unwrap())
}

// ---------------------------------------------------------------------------
// Reference reproduction.

/// The DISK heatmap, the top-1024 keypoint set and their descriptors at 640²
/// match onnxruntime's within the tolerances of ../shared/models/README.md
/// (heatmap ≤ 1e-2 abs, same keypoints, descriptor cosine ≥ 0.99999), for
/// each of the three ways of evaluating the graph.
#[test]
fn disk_reproduces_the_reference_at_640() {
    let img = load_png(&repo_data("matcher/ref/test_640.png"));
    let ref_heat = reference("disk_640_heatmap.npy");
    assert_eq!(ref_heat.shape, vec![1, 1, 640, 640]);
    let ref_heat = ref_heat.f32();
    let ref_kp = reference("disk_640_top1024_kpts_xy.npy").i32();
    let ref_desc = reference("disk_640_top1024_desc_l2.npy").f32();

    for graph in [
        DetectorGraph::Fused,
        DetectorGraph::SplitHead,
        DetectorGraph::Dense,
    ] {
        let cfg = MatcherConfig {
            subpixel: false,
            detector_graph: graph,
            ..native_cfg()
        };
        let m = Matcher::new(cfg).unwrap();
        assert_eq!(m.detector_graph(), graph);
        let heat = m.heatmap_raw(&img).unwrap();
        let max_diff = heat
            .iter()
            .zip(&ref_heat)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(
            max_diff <= 1e-2,
            "graph={graph:?}: heatmap max abs diff {max_diff}"
        );

        let f = m.detect(&img).unwrap();
        assert_eq!(f.len(), 1024);
        let mut ours: Vec<(i32, i32, usize)> = f
            .keypoints_det
            .iter()
            .enumerate()
            .map(|(i, k)| (k[0] as i32, k[1] as i32, i))
            .collect();
        ours.sort();
        let mut min_cos = 1f32;
        for (r, want) in ref_kp.chunks_exact(2).enumerate() {
            let Ok(pos) = ours.binary_search_by(|o| (o.0, o.1).cmp(&(want[0], want[1]))) else {
                panic!("graph={graph:?}: reference keypoint {want:?} not detected");
            };
            let i = ours[pos].2;
            let cos: f32 = f
                .descriptor(i)
                .iter()
                .zip(&ref_desc[r * DESC_DIM..(r + 1) * DESC_DIM])
                .map(|(a, b)| a * b)
                .sum();
            min_cos = min_cos.min(cos);
        }
        assert!(
            min_cos >= 0.99999,
            "graph={graph:?}: min descriptor cosine {min_cos}"
        );
        eprintln!(
            "DISK 640 graph={graph:?}: heatmap max diff {max_diff:.2e}, min cosine {min_cos:.7}"
        );
    }
}

/// LightGlue (fp16 weights) on the reference 512-keypoint inputs: the same
/// `matches0` as onnxruntime's fp32 model, `mscores0` within 2e-3 and the
/// assignment probabilities `exp(scores)` within 5e-3 (the README measured
/// 1.6e-3 and 2.5e-3 for the fp16w file; fp32 would be 1e-4), with and
/// without the load-time rewrite of the column log-softmax.
#[test]
fn lightglue_reproduces_the_reference_at_512() {
    let k0 = reference("lg_512_kpts0.npy").f32();
    let k1 = reference("lg_512_kpts1.npy").f32();
    let d0 = reference("lg_512_desc0.npy").f32();
    let d1 = reference("lg_512_desc1.npy").f32();
    let want_m = reference("lg_512_matches0.npy").i64();
    let want_s = reference("lg_512_mscores0.npy").f32();
    let want_scores = reference("lg_512_scores.npy").f32();
    let plain = Matcher::new(MatcherConfig {
        rewrite_lightglue: false,
        ..native_cfg()
    })
    .unwrap();
    assert_eq!(plain.lightglue_rewrites(), 0);
    assert_eq!(matcher().lightglue_rewrites(), 1);
    for m in [matcher(), &plain] {
        let (m0, s0, scores) = m.run_lightglue_raw(&k0, &d0, &k1, &d1).unwrap();
        assert_eq!(m0, want_m);
        let ds = s0
            .iter()
            .zip(&want_s)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(ds <= 2e-3, "mscores0 max diff {ds}");
        let dp = scores
            .iter()
            .zip(&want_scores)
            .map(|(a, b)| (a.exp() - b.exp()).abs())
            .fold(0f32, f32::max);
        assert!(dp <= 5e-3, "exp(scores) max diff {dp}");
        let valid = m0
            .iter()
            .zip(&s0)
            .filter(|(m, s)| **m >= 0 && **s > 0.1)
            .count();
        let want_valid = want_m
            .iter()
            .zip(&want_s)
            .filter(|(m, s)| **m >= 0 && **s > 0.1)
            .count();
        assert_eq!(valid, want_valid);
        eprintln!(
            "LightGlue 512 (rewrites {}): {valid} valid matches, mscores0 diff {ds:.2e}, exp(scores) diff {dp:.2e}",
            m.lightglue_rewrites()
        );
    }
}

// ---------------------------------------------------------------------------
// A real ISS night photo and a copy warped by a known homography.

/// Photo px → warped px (full-size, +0.5 convention): rotation 7°, scale
/// 0.93, a shift and slight perspective, about the image centre.
fn truth_homography(w: f64, h: f64) -> Matrix3<f64> {
    let (c, s) = (
        7f64.to_radians().cos() * 0.93,
        7f64.to_radians().sin() * 0.93,
    );
    let to_centre = Matrix3::new(1.0, 0.0, -w / 2.0, 0.0, 1.0, -h / 2.0, 0.0, 0.0, 1.0);
    let back = Matrix3::new(
        1.0,
        0.0,
        w / 2.0 + 12.0,
        0.0,
        1.0,
        h / 2.0 - 8.0,
        0.0,
        0.0,
        1.0,
    );
    let rot = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
    let persp = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 8e-5, -6e-5, 1.0);
    back * persp * rot * to_centre
}

fn map(h: &Matrix3<f64>, p: (f64, f64)) -> (f64, f64) {
    let v = h * Vector3::new(p.0, p.1, 1.0);
    (v.x / v.z, v.y / v.z)
}

/// The image warped by `h` (photo → warped) with bilinear sampling; pixels
/// that come from outside the photo are black.
fn warp(img: &RgbImage, h: &Matrix3<f64>) -> RgbImage {
    let inv = h.try_inverse().unwrap();
    let (w, hh) = img.dimensions();
    let mut out = RgbImage::new(w, hh);
    for (x, y, px) in out.enumerate_pixels_mut() {
        // Continuous coordinates of this pixel's centre, back in the photo,
        // then into pixel-index space for the bilinear lookup.
        let (sx, sy) = map(&inv, (f64::from(x) + 0.5, f64::from(y) + 0.5));
        let (fx, fy) = (sx - 0.5, sy - 0.5);
        let (x0, y0) = (fx.floor(), fy.floor());
        if x0 < 0.0 || y0 < 0.0 || x0 + 1.0 >= f64::from(w) || y0 + 1.0 >= f64::from(hh) {
            continue;
        }
        let (ax, ay) = (fx - x0, fy - y0);
        let (xi, yi) = (x0 as u32, y0 as u32);
        for c in 0..3 {
            let g = |dx: u32, dy: u32| f64::from(img.get_pixel(xi + dx, yi + dy)[c]);
            let v = (1.0 - ay) * ((1.0 - ax) * g(0, 0) + ax * g(1, 0))
                + ay * ((1.0 - ax) * g(0, 1) + ax * g(1, 1));
            px[c] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

struct Pair {
    photo: RgbImage,
    warped: RgbImage,
    truth: Matrix3<f64>,
    f_render: Features,
    f_photo: Features,
}

/// The pair (computed once for the tests that use it), or `None` when the
/// shared data set is absent.
fn iss_pair() -> Option<&'static Pair> {
    static P: OnceLock<Option<Pair>> = OnceLock::new();
    P.get_or_init(|| {
        let path = shared_data("iss/eol_small_night_sprites_lightning/ISS053-E-13244.JPG")?;
        let photo = image::open(&path).unwrap().to_rgb8();
        let truth = truth_homography(f64::from(photo.width()), f64::from(photo.height()));
        let warped = warp(&photo, &truth);
        let (f_render, f_photo) = matcher().detect_pair(&warped, &photo).unwrap();
        Some(Pair {
            photo,
            warped,
            truth,
            f_render,
            f_photo,
        })
    })
    .as_ref()
}

fn within_truth(p: &Pair, ms: &[Match], tol_px: f64) -> (usize, usize) {
    let inl: Vec<&Match> = ms.iter().filter(|m| m.inlier).collect();
    let good = inl
        .iter()
        .filter(|m| {
            let t = map(&p.truth, m.photo_xy);
            ((t.0 - m.render_xy.0).powi(2) + (t.1 - m.render_xy.1).powi(2)).sqrt() <= tol_px
        })
        .count();
    (good, inl.len())
}

/// On a real ISS night photo (640×426) and a warped copy, ≥ 95 % of the
/// returned inliers are within 3 px of the true position and the fitted
/// homography is within 3 px of the truth over the image.
#[test]
fn homography_pair_inliers_are_within_3px() {
    let Some(p) = iss_pair() else { return };
    let m = matcher();
    let mut set = MatchSet::default();
    let mut matches = m.match_features(&p.f_render, &p.f_photo).unwrap();
    filter_matches(&mut matches, m.config(), &mut set);
    let (good, inl) = within_truth(p, &matches, 3.0);
    eprintln!(
        "ISS053-E-13244 warped: {} / {} keypoints, {} matches, {inl} inliers, {good} within 3 px, H rms {:.2} px",
        p.f_photo.len(),
        p.f_render.len(),
        matches.len(),
        set.homography_rms_px
    );
    assert!(inl >= 50, "only {inl} inliers");
    assert!(
        good as f64 >= 0.95 * inl as f64,
        "{good} of {inl} inliers within 3 px"
    );
    let h = Matrix3::from_fn(|r, c| set.homography.unwrap()[r][c]);
    let (w, hh) = (f64::from(p.photo.width()), f64::from(p.photo.height()));
    for q in [
        (0.25 * w, 0.25 * hh),
        (0.75 * w, 0.25 * hh),
        (0.5 * w, 0.5 * hh),
        (0.25 * w, 0.75 * hh),
        (0.75 * w, 0.75 * hh),
    ] {
        let (a, b) = (map(&h, q), map(&p.truth, q));
        let e = ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
        assert!(e < 3.0, "fitted homography off by {e:.2} px at {q:?}");
    }
    // The full pipeline (detection again) gives the same set.
    let full = m.match_images(&p.warped, &p.photo).unwrap();
    assert_eq!(full.matches, matches);
}

/// Guided matching with a prediction that is off by a few pixels (a 0.4°
/// rotation and a 3 px shift on top of the truth) keeps the match quality:
/// ≥ 95 % of its inliers within 3 px, and at least half as many inliers as
/// LightGlue.
#[test]
fn guided_matching_keeps_quality_on_the_homography_pair() {
    let Some(p) = iss_pair() else { return };
    let m = matcher();
    let (w, hh) = (f64::from(p.photo.width()), f64::from(p.photo.height()));
    let a = 0.4f64.to_radians();
    let err = Matrix3::new(
        1.0,
        0.0,
        w / 2.0 + 3.0,
        0.0,
        1.0,
        hh / 2.0 - 2.0,
        0.0,
        0.0,
        1.0,
    ) * Matrix3::new(a.cos(), -a.sin(), 0.0, a.sin(), a.cos(), 0.0, 0.0, 0.0, 1.0)
        * Matrix3::new(1.0, 0.0, -w / 2.0, 0.0, 1.0, -hh / 2.0, 0.0, 0.0, 1.0);
    let predict_h = err * p.truth;
    let mut lg = m.match_features(&p.f_render, &p.f_photo).unwrap();
    filter_matches(&mut lg, m.config(), &mut MatchSet::default());
    let (lg_good, lg_inl) = within_truth(p, &lg, 3.0);
    for radius in [8.0, 16.0, 32.0] {
        let mut g = guided_match(
            &p.f_render,
            &p.f_photo,
            |q| Some(map(&predict_h, q)),
            radius,
        );
        filter_matches(&mut g, m.config(), &mut MatchSet::default());
        let (good, inl) = within_truth(p, &g, 3.0);
        eprintln!(
            "guided r={radius}: {} matches, {inl} inliers, {good} within 3 px (LightGlue: {} matches, {lg_inl} inliers, {lg_good} within 3 px)",
            g.len(),
            lg.len()
        );
        assert!(
            good as f64 >= 0.95 * inl as f64,
            "r={radius}: {good} of {inl}"
        );
        if radius == 16.0 {
            assert!(
                2 * inl >= lg_inl,
                "r={radius}: {inl} inliers vs LightGlue's {lg_inl}"
            );
        }
    }
}

// ---------------------------------------------------------------------------
// Bad input.

fn with_paths(detector: Option<PathBuf>, matcher: Option<PathBuf>) -> Result<Matcher> {
    Matcher::new(MatcherConfig {
        detector_path: detector,
        matcher_path: matcher,
        ..native_cfg()
    })
}

fn models_dir() -> PathBuf {
    repo_root().join("models")
}

#[test]
fn missing_model_file_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("disk_dense.onnx");
    let e = with_paths(Some(p.clone()), None).unwrap_err().to_string();
    assert!(
        e.contains(&p.display().to_string()) && e.contains("not found"),
        "{e}"
    );
}

#[test]
fn truncated_model_file_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    for name in [DETECTOR_FILE, MATCHER_FILE] {
        let bytes = std::fs::read(models_dir().join(name)).unwrap();
        for keep in [bytes.len() / 2, bytes.len() - 100, 0] {
            let p = dir.path().join(name);
            std::fs::write(&p, &bytes[..keep]).unwrap();
            let r = if name == DETECTOR_FILE {
                with_paths(Some(p.clone()), None)
            } else {
                with_paths(None, Some(p.clone()))
            };
            let e = r.unwrap_err().to_string();
            assert!(e.contains(&p.display().to_string()), "{e}");
            if keep == 0 {
                assert!(e.contains("empty"), "{e}");
            } else {
                assert!(e.contains("truncated"), "{name} cut to {keep} bytes: {e}");
            }
        }
    }
}

#[test]
fn wrong_signature_is_a_clear_error() {
    let disk = models_dir().join(DETECTOR_FILE);
    let lg = models_dir().join(MATCHER_FILE);
    let e = with_paths(None, Some(disk)).unwrap_err().to_string();
    assert!(
        e.contains("wrong signature") && e.contains("LightGlue") && e.contains("kpts0"),
        "{e}"
    );
    let e = with_paths(Some(lg), None).unwrap_err().to_string();
    assert!(e.contains("wrong signature") && e.contains("DISK"), "{e}");
    // Not ONNX at all.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.onnx");
    std::fs::write(&p, b"this is not a protobuf model\n").unwrap();
    let e = with_paths(Some(p), None).unwrap_err().to_string();
    assert!(e.contains("ONNX"), "{e}");
}

/// An all-black image (e.g. a render that missed the Earth) gives no
/// keypoints and an empty match set whose note says why; it is not an error.
#[test]
fn all_black_image_gives_an_empty_set_with_a_reason() {
    let m = matcher();
    let black = RgbImage::new(320, 240);
    let f = m.detect(&black).unwrap();
    assert!(f.is_empty());
    assert!(f.note.as_deref().unwrap().contains("uniform"));
    let photo = load_png(&repo_data("matcher/ref/test_640.png"));
    let set = m.match_images(&black, &photo).unwrap();
    assert!(set.matches.is_empty());
    assert_eq!(set.inlier_count, 0);
    assert!(set.homography.is_none());
    let note = set.note.unwrap();
    assert!(
        note.contains("render") && note.contains("uniform"),
        "{note}"
    );
}

#[test]
fn too_small_images_are_rejected() {
    let m = matcher();
    let e = m.detect(&RgbImage::new(20, 200)).unwrap_err();
    assert!(matches!(e, Error::Parameter { .. }));
    assert!(
        e.to_string().contains("20x200") && e.to_string().contains("minimum"),
        "{e}"
    );
    // Fine at native size, too thin once the long side is resized to 64 px…
    let cfg = MatcherConfig {
        long_side: 64,
        ..native_cfg()
    };
    let small = Matcher::new(cfg).unwrap();
    let e = small
        .detect(&RgbImage::new(40, 400))
        .unwrap_err()
        .to_string();
    assert!(e.contains("aspect"), "{e}");
    // …and a configuration below the minimum is refused up front.
    let e = Matcher::new(MatcherConfig {
        long_side: 16,
        ..native_cfg()
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("long_side"), "{e}");
}

/// `run_match_cli` writes the CSV (and PNG) for a pair of files and reports
/// the counts; a missing photo names the file.
#[test]
fn cli_writes_csv_and_png() {
    let Some(p) = iss_pair() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (photo, render) = (dir.path().join("photo.png"), dir.path().join("render.png"));
    p.photo.save(&photo).unwrap();
    p.warped.save(&render).unwrap();
    let (csv, png) = (dir.path().join("m.csv"), dir.path().join("m.png"));
    let s = run_match_cli(&photo, &render, &csv, Some(&png), native_cfg()).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("photo_x,photo_y,render_x,render_y,score,inlier")
    );
    assert_eq!(lines.count(), s.matches);
    assert!(s.inliers >= 50, "{s}");
    let drawn = image::open(&png).unwrap();
    assert_eq!(drawn.height(), p.photo.height());
    let e = run_match_cli(
        &dir.path().join("none.jpg"),
        &render,
        &csv,
        None,
        native_cfg(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("none.jpg"), "{e}");
}

/// The robust model chosen in the configuration sets the inlier flags;
/// `Both` is the intersection, and too few matches leave a note.
#[test]
fn robust_model_choice_sets_the_inlier_flags() {
    let h = truth_homography(640.0, 426.0);
    let mut ms: Vec<Match> = (0..120)
        .map(|i| {
            let p = (10.0 + (i % 12) as f64 * 50.0, 12.0 + (i / 12) as f64 * 40.0);
            let mut q = map(&h, p);
            if i % 6 == 0 {
                // Outlier: 40 px off.
                q = (q.0 + 40.0, q.1 - 25.0);
            }
            Match {
                photo_xy: p,
                render_xy: q,
                score: 0.9,
                inlier: false,
            }
        })
        .collect();
    let flags = |model: RobustModel, ms: &mut Vec<Match>| {
        let cfg = MatcherConfig {
            robust_model: model,
            ..MatcherConfig::default()
        };
        let mut set = MatchSet::default();
        filter_matches(ms, &cfg, &mut set);
        (ms.iter().map(|m| m.inlier).collect::<Vec<bool>>(), set)
    };
    let (fh, set) = flags(RobustModel::Homography, &mut ms);
    assert_eq!(set.homography_inliers, 100);
    assert!(fh.iter().enumerate().all(|(i, f)| *f == (i % 6 != 0)));
    let (ff, _) = flags(RobustModel::Fundamental, &mut ms);
    let (fb, set) = flags(RobustModel::Both, &mut ms);
    for i in 0..ms.len() {
        assert_eq!(fb[i], fh[i] && ff[i], "match {i}");
    }
    assert_eq!(set.inlier_count, fb.iter().filter(|b| **b).count());
    // Three matches: no model, a note, no inlier.
    let mut few = ms[1..4].to_vec();
    let (f3, set) = flags(RobustModel::Homography, &mut few);
    assert!(set.homography.is_none() && f3.iter().all(|f| !f));
    assert!(set.note.unwrap().contains("no plausible homography"));
}
