//! Quality control of the georeferenced frames (stage "qc", after georef
//! and refine): one verdict per frame from what the earlier stages measured
//! and two numbers computed here.
//!
//! Metrics (each judged against the `[qc]` thresholds, skipped when absent):
//! - `inliers`: matcher RANSAC inliers photo ↔ render (match stage);
//! - `qc_hull_fraction`: area of the convex hull of those inliers over the
//!   photo area (`gcps/<id>_matches.csv`): matches crowded into one corner
//!   leave the rest of the frame to the spline's extrapolation;
//! - `fit_rms_px`: RMS of the camera fit (match stage);
//! - `qc_loo_rms_px`: RMS of the leave-one-out check-point residuals of the
//!   enabled GCPs (the `.points` file's `residual` column);
//! - `qc_ssim`: SSIM between the photo and a render through the frame's
//!   fitted camera (`gcps/<id>_camera.json`), both at `ssim_long_side` px;
//! - `ncc_viirs`: log-luminance NCC of the rectified frame against the
//!   night-lights reference (georef stage).
//!
//! A value past a `*_reject` threshold rejects the frame, past a `*_low`
//! threshold makes it low-confidence; the reason names the metric, its
//! value and the threshold's key. `qc_confidence` ∈ [0, 1] is the smallest
//! per-metric margin: 0 at a reject threshold, 0.5 at a low threshold, 1
//! at twice that distance from the reject threshold. The verdict replaces
//! the earlier stages' ok / low-confidence (QC's defaults include the
//! match stage's low-confidence limits), so rerunning QC with other
//! thresholds gives the same result as running it once.

use std::path::Path;

use super::config::QcSection;
use super::context::Context;
use super::layout::{Frame, FrameState, StatusFile, stage_rank};
use super::stages::{FrameCamera, load_photo};
use crate::orientation::ssim::{GrayF32, ssim};
use crate::render::{RenderOptions, render, srgb_encode};
use crate::texture::Texture;
use crate::{Error, Result};

/// What [`assess`] did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct QcSummary {
    pub assessed: usize,
    pub ok: usize,
    pub low_confidence: usize,
    pub rejected: usize,
    /// Frames left alone: missing, rejected by an earlier stage, or not yet
    /// georeferenced (or every frame when `[qc] enabled = false`).
    pub not_assessed: usize,
}

/// One metric against its two thresholds.
#[derive(Clone, Debug, PartialEq)]
pub struct Check {
    /// Metric name as in `status.json`.
    pub metric: &'static str,
    pub value: f64,
    pub low: f64,
    pub reject: f64,
    /// True for "at least" thresholds (inliers, SSIM), false for "at most" (RMS).
    pub higher_is_better: bool,
    /// The `[qc]` key of the low threshold (the reject key is its twin).
    pub key: &'static str,
}

impl Check {
    /// Margin in [0, 1]: 0 at (or past) the reject threshold, 0.5 at the
    /// low threshold, 1 at twice that distance from the reject threshold.
    pub fn margin(&self) -> f64 {
        let (v, lo, rej) = if self.higher_is_better {
            (self.value, self.low, self.reject)
        } else {
            (-self.value, -self.low, -self.reject)
        };
        if lo <= rej {
            // Equal thresholds: a step.
            return if v >= lo { 1.0 } else { 0.0 };
        }
        ((v - rej) / (2.0 * (lo - rej))).clamp(0.0, 1.0)
    }

    fn state(&self) -> FrameState {
        let worse = |v: f64, t: f64| {
            if self.higher_is_better { v < t } else { v > t }
        };
        if worse(self.value, self.reject) {
            FrameState::Rejected
        } else if worse(self.value, self.low) {
            FrameState::LowConfidence
        } else {
            FrameState::Ok
        }
    }

    fn describe(&self, state: FrameState) -> String {
        let (op, t, key) = match (state, self.higher_is_better) {
            (FrameState::Rejected, true) => ("<", self.reject, self.key.replace("_low", "_reject")),
            (FrameState::Rejected, false) => {
                (">", self.reject, self.key.replace("_low", "_reject"))
            }
            (_, true) => ("<", self.low, self.key.to_string()),
            (_, false) => (">", self.low, self.key.to_string()),
        };
        format!(
            "{} {} {op} {} (qc.{key})",
            self.metric,
            fmt_num(self.value),
            fmt_num(t)
        )
    }
}

/// Up to 3 decimals, no trailing zeros ("12", "0.034", "2.5").
fn fmt_num(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// The verdict of a set of checks: state, reason (the failing checks,
/// worst first) and confidence. An empty set is `ok` with confidence 1.
pub fn judge(checks: &[Check]) -> (FrameState, Option<String>, f64) {
    let mut state = FrameState::Ok;
    let mut rejected = Vec::new();
    let mut low = Vec::new();
    for c in checks {
        match c.state() {
            FrameState::Rejected => {
                state = FrameState::Rejected;
                rejected.push(c.describe(FrameState::Rejected));
            }
            FrameState::LowConfidence => {
                if state == FrameState::Ok {
                    state = FrameState::LowConfidence;
                }
                low.push(c.describe(FrameState::LowConfidence));
            }
            _ => {}
        }
    }
    let confidence = checks.iter().map(Check::margin).fold(1.0f64, f64::min);
    rejected.extend(low);
    let reason = (!rejected.is_empty()).then(|| format!("qc: {}", rejected.join("; ")));
    (state, reason, confidence)
}

/// The checks of a frame's metrics (metrics that are absent or NaN are
/// not judged).
pub fn checks_for(metrics: &std::collections::BTreeMap<String, f64>, q: &QcSection) -> Vec<Check> {
    let table: [(&'static str, f64, f64, bool, &'static str); 6] = [
        (
            "inliers",
            q.min_inliers_low,
            q.min_inliers_reject,
            true,
            "min_inliers_low",
        ),
        (
            "qc_hull_fraction",
            q.min_hull_fraction_low,
            q.min_hull_fraction_reject,
            true,
            "min_hull_fraction_low",
        ),
        (
            "fit_rms_px",
            q.max_fit_rms_px_low,
            q.max_fit_rms_px_reject,
            false,
            "max_fit_rms_px_low",
        ),
        (
            "qc_loo_rms_px",
            q.max_loo_rms_px_low,
            q.max_loo_rms_px_reject,
            false,
            "max_loo_rms_px_low",
        ),
        (
            "qc_ssim",
            q.min_ssim_low,
            q.min_ssim_reject,
            true,
            "min_ssim_low",
        ),
        (
            "ncc_viirs",
            q.min_ncc_low,
            q.min_ncc_reject,
            true,
            "min_ncc_low",
        ),
    ];
    table
        .iter()
        .filter_map(|&(metric, low, reject, higher_is_better, key)| {
            let value = *metrics.get(metric)?;
            value.is_finite().then_some(Check {
                metric,
                value,
                low,
                reject,
                higher_is_better,
                key,
            })
        })
        .collect()
}

/// Photo pixel positions of the matcher's inliers in a `_matches.csv`
/// (columns found by name: `photo_x`, `photo_y`, `inlier`).
pub fn read_inlier_positions(path: &Path) -> Result<Vec<(f64, f64)>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines().enumerate();
    let [ix, iy, ii] = crate::io::csv_columns(
        path,
        lines.next().map(|(_, h)| h),
        ["photo_x", "photo_y", "inlier"],
    )?;
    let mut out = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let get = |i: usize, name: &str| -> Result<f64> {
            f.get(i)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .ok_or_else(|| {
                    Error::decode_at(path, format!("line {}", n + 1), format!("bad {name}"))
                })
        };
        if get(ii, "inlier")? != 0.0 {
            out.push((get(ix, "photo_x")?, get(iy, "photo_y")?));
        }
    }
    Ok(out)
}

/// Area of a simple polygon (shoelace), units².
pub fn polygon_area(p: &[(f64, f64)]) -> f64 {
    if p.len() < 3 {
        return 0.0;
    }
    let mut a = 0.0;
    for i in 0..p.len() {
        let (x0, y0) = p[i];
        let (x1, y1) = p[(i + 1) % p.len()];
        a += x0 * y1 - x1 * y0;
    }
    0.5 * a.abs()
}

/// Convex-hull area of `points` over the image area `width × height`, in [0, 1].
pub fn hull_fraction(points: &[(f64, f64)], width: f64, height: f64) -> f64 {
    if !(width > 0.0 && height > 0.0) {
        return 0.0;
    }
    let hull = crate::gcp::grid::convex_hull(points);
    (polygon_area(&hull) / (width * height)).clamp(0.0, 1.0)
}

/// RMS and median of the enabled rows' leave-one-out residuals, px.
pub fn loo_residuals(points: &Path) -> Result<Option<(f64, f64)>> {
    let pf = crate::gcp::read_points(points)?;
    let mut r: Vec<f64> = pf
        .rows
        .iter()
        .filter(|r| r.enable && r.residual.is_finite())
        .map(|r| r.residual)
        .collect();
    if r.is_empty() {
        return Ok(None);
    }
    let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt();
    r.sort_by(f64::total_cmp);
    let median = if r.len() % 2 == 1 {
        r[r.len() / 2]
    } else {
        0.5 * (r[r.len() / 2 - 1] + r[r.len() / 2])
    };
    Ok(Some((rms, median)))
}

/// `cam` at `long_side` px on the long side (what [`render_ssim`] renders).
pub fn ssim_camera(cam: &crate::camera::Camera, long_side: u32) -> crate::camera::Camera {
    let k = cam.intrinsics;
    let (w, h) = crate::orientation::search::search_size(k.width_px, k.height_px, long_side);
    crate::camera::Camera {
        intrinsics: k.resized(w, h),
        ..*cam
    }
}

/// SSIM between a photo and the render of `cam` (the photo's camera),
/// both at `long_side` px on the long side, sRGB grey in [0, 1].
pub fn render_ssim(
    photo: &image::RgbImage,
    cam: &crate::camera::Camera,
    earth: &crate::earth::EarthModel,
    texture: &Texture,
    long_side: u32,
) -> Result<f64> {
    let small = ssim_camera(cam, long_side);
    let (w, h) = (small.intrinsics.width_px, small.intrinsics.height_px);
    let r = render(&small, earth, texture, None, &RenderOptions::default())?;
    let rendered = GrayF32::new(
        w as usize,
        h as usize,
        r.luminance.iter().map(|&l| srgb_encode(l)).collect(),
    )?;
    let gray = image::DynamicImage::ImageRgb8(photo.clone()).to_luma8();
    let p = crate::orientation::search::prepare_photo(&gray, w, h);
    ssim(&rendered.view(), &p.view(), 1.0)
}

/// Whether QC looks at a frame: it has a photo and a status, was
/// georeferenced (its last stage is georef or later), and was not rejected
/// by a stage before QC.
fn due(status: &StatusFile, f: &Frame) -> bool {
    let Some(s) = status.frames.get(&f.id.to_string()) else {
        return false;
    };
    f.photo.is_some()
        && status.usable_for(&f.id, "qc")
        && stage_rank(&s.stage) >= stage_rank("georef")
}

/// Quality control of every georeferenced frame (see the module doc):
/// computes `qc_hull_fraction`, `qc_loo_rms_px`, `qc_loo_median_px`,
/// `qc_ssim`, judges them with the earlier stages' metrics against `[qc]`,
/// and records the verdict (stage "qc", `qc_confidence`) in `status`. The
/// caller saves `status`. A frame whose files cannot be read is rejected
/// with the error; the others go on.
pub fn assess(ctx: &Context, frames: &[Frame], status: &mut StatusFile) -> Result<QcSummary> {
    let exp = &ctx.exp;
    let q = &exp.config.qc;
    let mut sum = QcSummary::default();
    if !q.enabled {
        sum.not_assessed = frames.len();
        return Ok(sum);
    }
    let mut reference = None;
    for f in frames {
        if !due(status, f) {
            sum.not_assessed += 1;
            continue;
        }
        let key = f.id.to_string();
        let mut s = status.frames[&key].clone();
        let measured = (|| -> Result<()> {
            let cam_path = exp.camera_json(&f.id);
            let cam = if cam_path.exists() {
                Some(FrameCamera::load(&cam_path)?)
            } else {
                None
            };
            let matches = exp.matches_csv(&f.id);
            if matches.exists() {
                let (w, h) = match &cam {
                    Some(c) => (c.intrinsics.width_px, c.intrinsics.height_px),
                    None => {
                        let photo = f.photo.as_deref().unwrap_or(Path::new(""));
                        image::image_dimensions(photo)
                            .map_err(|e| Error::decode(photo, e.to_string()))?
                    }
                };
                let pts = read_inlier_positions(&matches)?;
                s.metrics.insert(
                    "qc_hull_fraction".into(),
                    hull_fraction(&pts, f64::from(w), f64::from(h)),
                );
            }
            let points = exp.points(&f.id);
            if points.exists() {
                if let Some((rms, median)) = loo_residuals(&points)? {
                    s.metrics.insert("qc_loo_rms_px".into(), rms);
                    s.metrics.insert("qc_loo_median_px".into(), median);
                }
            }
            if let (Some(c), Some(photo), true) = (&cam, &f.photo, q.ssim_long_side > 0) {
                if reference.is_none() {
                    reference = Some(ctx.reference()?);
                }
                if let Some(r) = &reference {
                    let cam = c.camera();
                    let t =
                        r.texture_for_camera(&ssim_camera(&cam, q.ssim_long_side), &ctx.earth)?;
                    let img = load_photo(photo)?;
                    let v = render_ssim(&img, &cam, &ctx.earth, &t, q.ssim_long_side)?;
                    s.metrics.insert("qc_ssim".into(), v);
                }
            }
            Ok(())
        })();
        match measured {
            Ok(()) => {
                let (state, reason, confidence) = judge(&checks_for(&s.metrics, q));
                s.state = state;
                s.reason = reason;
                s.metrics.insert("qc_confidence".into(), confidence);
            }
            Err(e) => {
                s.state = FrameState::Rejected;
                s.reason = Some(format!("qc: {e}"));
                s.metrics.insert("qc_confidence".into(), 0.0);
            }
        }
        s.stage = "qc".into();
        s.metrics.remove("skipped");
        sum.assessed += 1;
        match s.state {
            FrameState::Ok => sum.ok += 1,
            FrameState::LowConfidence => sum.low_confidence += 1,
            _ => sum.rejected += 1,
        }
        status.set(&f.id, s)?;
    }
    Ok(sum)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::layout::FrameStatus;
    use std::collections::BTreeMap;

    fn metrics(kv: &[(&str, f64)]) -> BTreeMap<String, f64> {
        kv.iter().map(|(k, v)| (k.to_string(), *v)).collect()
    }

    #[test]
    fn thresholds_give_state_reason_and_confidence() {
        let q = QcSection::default();
        // Comfortably good on every metric.
        let good = metrics(&[
            ("inliers", 400.0),
            ("qc_hull_fraction", 0.6),
            ("fit_rms_px", 0.9),
            ("qc_loo_rms_px", 0.5),
            ("qc_ssim", 0.5),
            ("ncc_viirs", 0.7),
        ]);
        let (st, reason, conf) = judge(&checks_for(&good, &q));
        assert_eq!((st, reason), (FrameState::Ok, None));
        // The smallest margin: LOO RMS 0.5 px, (25 − 0.5) / (2 · (25 − 5)).
        assert!((conf - 24.5 / 40.0).abs() < 1e-12, "{conf}");

        // Few inliers: low confidence, the reason names value and key.
        let mut m = good.clone();
        m.insert("inliers".into(), 18.0);
        let (st, reason, conf) = judge(&checks_for(&m, &q));
        assert_eq!(st, FrameState::LowConfidence);
        let reason = reason.unwrap();
        assert!(
            reason.contains("inliers 18 < 30 (qc.min_inliers_low)"),
            "{reason}"
        );
        // (18 − 8) / (2 · (30 − 8)) = 0.227
        assert!((conf - 10.0 / 44.0).abs() < 1e-12, "{conf}");

        // A huge LOO residual rejects, and the rejection comes first.
        m.insert("qc_loo_rms_px".into(), 40.0);
        let (st, reason, conf) = judge(&checks_for(&m, &q));
        assert_eq!(st, FrameState::Rejected);
        let reason = reason.unwrap();
        assert!(
            reason.starts_with("qc: qc_loo_rms_px 40 > 25 (qc.max_loo_rms_px_reject)"),
            "{reason}"
        );
        assert!(reason.contains("inliers 18"), "{reason}");
        assert_eq!(conf, 0.0);

        // Absent and NaN metrics are not judged.
        let sparse = metrics(&[("ncc_viirs", f64::NAN), ("inliers", 100.0)]);
        assert_eq!(checks_for(&sparse, &q).len(), 1);
    }

    #[test]
    fn hull_fraction_measures_spread() {
        // Points on the corners of the whole image: fraction 1.
        let all = [
            (0.0, 0.0),
            (100.0, 0.0),
            (100.0, 50.0),
            (0.0, 50.0),
            (50.0, 25.0),
        ];
        assert!((hull_fraction(&all, 100.0, 50.0) - 1.0).abs() < 1e-12);
        // A 10 × 10 px cluster in a 100 × 50 image: 2 %.
        let corner = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)];
        assert!((hull_fraction(&corner, 100.0, 50.0) - 0.02).abs() < 1e-12);
        // Collinear points span no area.
        assert_eq!(
            hull_fraction(&[(0.0, 0.0), (5.0, 5.0), (9.0, 9.0)], 10.0, 10.0),
            0.0
        );
    }

    #[test]
    fn inliers_and_loo_residuals_from_files() {
        let dir = tempfile::tempdir().unwrap();
        let m = dir.path().join("x_matches.csv");
        std::fs::write(
            &m,
            format!(
                "{}\n1.5,2.5,1,2,0.9,1,,,,0\n3.5,4.5,3,4,0.9,0,,,,0\n5.5,6.5,5,6,0.8,1,,,,0\n",
                crate::gcp::matches_csv::HEADER
            ),
        )
        .unwrap();
        assert_eq!(
            read_inlier_positions(&m).unwrap(),
            vec![(1.5, 2.5), (5.5, 6.5)]
        );
        std::fs::write(&m, "photo_x,photo_y,inlier\n1,zz,1\n").unwrap();
        let e = read_inlier_positions(&m).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("photo_y"), "{e}");

        let p = dir.path().join("x.points");
        std::fs::write(
            &p,
            "mapX,mapY,sourceX,sourceY,enable,dX,dY,residual\n\
             10,50,1,-1,1,0,0,3\n11,50,2,-1,1,0,0,4\n12,51,3,-2,0,0,0,100\n13,52,4,-3,1,0,0,5\n",
        )
        .unwrap();
        let (rms, median) = loo_residuals(&p).unwrap().unwrap();
        // Disabled row ignored: RMS of 3, 4, 5 = sqrt(50/3).
        assert!((rms - (50.0f64 / 3.0).sqrt()).abs() < 1e-12, "{rms}");
        assert_eq!(median, 4.0);
    }

    #[test]
    fn only_georeferenced_frames_are_due() {
        let mut status = StatusFile::default();
        let frame = |n: u64, photo: bool| Frame {
            id: crate::pipeline::FrameId::parse(&format!("ISS067-E-{n}")).unwrap(),
            photo: photo.then(|| std::path::PathBuf::from("x.jpg")),
        };
        let put = |st: &mut StatusFile, n: u64, s: FrameStatus| {
            st.frames.insert(format!("ISS067-E-{n}"), s);
        };
        put(&mut status, 1, FrameStatus::ok("georef"));
        put(&mut status, 2, FrameStatus::ok("match"));
        put(&mut status, 3, FrameStatus::rejected("match", "0 matches"));
        put(
            &mut status,
            4,
            FrameStatus::rejected("qc", "qc: inliers 3 < 8"),
        );
        put(&mut status, 5, FrameStatus::ok("refine"));
        assert!(due(&status, &frame(1, true)));
        assert!(!due(&status, &frame(1, false)));
        assert!(!due(&status, &frame(2, true)));
        assert!(!due(&status, &frame(3, true)));
        assert!(
            due(&status, &frame(4, true)),
            "QC reassesses what it rejected"
        );
        assert!(due(&status, &frame(5, true)));
        assert!(
            !due(&status, &frame(6, true)),
            "no status: not georeferenced"
        );
    }
}
