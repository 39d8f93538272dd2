//! Check-point evaluation of a frame's GCPs against the true camera, the
//! way GDAL or QGIS would use them.
//!
//! A georeferencer that reads the `.points` file (QGIS) or the VRT's GCPs
//! (`gdalwarp -tps`) fits a thin-plate spline from photo pixels to lon/lat
//! through the enabled GCPs and nothing else. So does this module
//! ([`crate::warp::fit_image_to_ground`], λ = 0 unless asked otherwise,
//! the same spline as GDAL's `-tps`). The spline is then evaluated at
//! **check points** — a regular grid of photo pixel positions
//! `((i + ½)·step, (j + ½)·step)` — that are not GCPs (no GCP within
//! [`EvalOptions::min_gcp_distance_px`]) and whose true ray hits the Earth.
//! The error at a check point is the great-circle distance (haversine on the
//! 6 371 km sphere, [`crate::earth::haversine_m`]) between the spline's
//! lon/lat and the true camera's ray-cast lon/lat.
//!
//! Errors are reported per band of **viewing angle from vertical**: the
//! angle at the true ground point between the local vertical (the Earth
//! model's outward normal, i.e. the geodetic up on WGS84) and the direction
//! from the ground point to the camera. 0° = seen from straight above;
//! it grows towards the limb (90° = grazing). It is larger than the camera's
//! off-nadir angle because of the Earth's curvature. Bands are half-open,
//! `[lo, hi)`.
//!
//! Two regions: **everywhere** (all check points) and **inside the hull**
//! (check points inside the convex hull of the GCPs' pixel positions, where
//! the spline interpolates instead of extrapolating).

use crate::camera::Camera;
use crate::earth::{EarthModel, haversine_m};
use crate::raycast::pixel_to_ground;
use crate::warp::{Gcp, fit_image_to_ground};
use crate::{Error, Result};

/// How to evaluate.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalOptions {
    /// Spacing of the check-point grid, pixels.
    pub grid_step_px: u32,
    /// A grid point closer than this to a GCP is not a check point, pixels.
    pub min_gcp_distance_px: f64,
    /// Bands of viewing angle from vertical, degrees, `[lo, hi)`.
    pub bands_deg: Vec<[f64; 2]>,
    /// Regularisation of the spline (0 = exact interpolation, GDAL's `-tps`).
    pub lambda: f64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            grid_step_px: 16,
            min_gcp_distance_px: 2.0,
            bands_deg: vec![[0.0, 45.0], [45.0, 60.0], [60.0, 75.0], [75.0, 90.0]],
            lambda: 0.0,
        }
    }
}

impl EvalOptions {
    fn validate(&self) -> Result<()> {
        if self.grid_step_px == 0 {
            return Err(Error::param("grid_step_px", "must be ≥ 1"));
        }
        if !(self.min_gcp_distance_px.is_finite() && self.min_gcp_distance_px >= 0.0) {
            return Err(Error::param(
                "min_gcp_distance_px",
                format!("{} is not ≥ 0", self.min_gcp_distance_px),
            ));
        }
        for b in &self.bands_deg {
            if !(b[0].is_finite() && b[1].is_finite() && b[0] < b[1]) {
                return Err(Error::param(
                    "bands_deg",
                    format!("[{}, {}) is not an interval", b[0], b[1]),
                ));
            }
        }
        Ok(())
    }
}

/// Statistics of a set of check-point errors, metres. `None` when empty.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Stats {
    pub count: usize,
    /// Median (mean of the two middle values for an even count).
    pub median_m: Option<f64>,
    /// 95th percentile, nearest rank (the ⌈0.95·n⌉-th smallest value).
    pub p95_m: Option<f64>,
    pub max_m: Option<f64>,
    pub rms_m: Option<f64>,
}

impl Stats {
    /// Statistics of `errors_m` (any order).
    pub fn of(errors_m: &[f64]) -> Stats {
        let mut v: Vec<f64> = errors_m.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n == 0 {
            return Stats {
                count: 0,
                median_m: None,
                p95_m: None,
                max_m: None,
                rms_m: None,
            };
        }
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n);
        Stats {
            count: n,
            median_m: Some(median),
            p95_m: Some(v[rank - 1]),
            max_m: Some(v[n - 1]),
            rms_m: Some((v.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt()),
        }
    }
}

/// Statistics of one band of viewing angle.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BandStats {
    pub lo_deg: f64,
    pub hi_deg: f64,
    #[serde(flatten)]
    pub stats: Stats,
}

/// All check points of a region, and per band.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegionStats {
    pub all: Stats,
    pub bands: Vec<BandStats>,
}

/// One check point.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CheckPoint {
    /// Continuous pixel position (centres at +0.5).
    pub pixel: f64,
    pub line: f64,
    /// Viewing angle from vertical at the true ground point, degrees.
    pub view_angle_deg: f64,
    /// Distance between the spline's and the true lon/lat, metres.
    pub error_m: f64,
    /// Inside the convex hull of the GCPs' pixel positions.
    pub inside_hull: bool,
}

/// The evaluation of one frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameEval {
    pub id: String,
    /// GCPs given, and how many the spline merged as duplicates.
    pub gcps: usize,
    pub merged_gcps: usize,
    pub everywhere: RegionStats,
    pub inside_hull: RegionStats,
    /// Every check point (not serialised: the statistics are the report).
    #[serde(skip)]
    pub check_points: Vec<CheckPoint>,
}

/// Viewing angle from vertical, radians, of the ground point `ground_ecef_m`
/// (on `earth`'s surface, at `lat_rad`, `lon_rad`) seen from `camera_ecef_m`.
pub fn view_angle_rad(
    earth: &EarthModel,
    lat_rad: f64,
    lon_rad: f64,
    ground_ecef_m: glam::DVec3,
    camera_ecef_m: glam::DVec3,
) -> f64 {
    let up = earth.up(lat_rad, lon_rad);
    let to_cam = (camera_ecef_m - ground_ecef_m).normalize();
    up.dot(to_cam).clamp(-1.0, 1.0).acos()
}

/// Evaluate the enabled GCPs `gcps` of frame `id` against its true camera.
///
/// # Errors
/// The spline cannot be fitted (fewer than 3 distinct GCPs, collinear,
/// non-finite values: the error says which), invalid options, or no check
/// point hits the Earth.
pub fn evaluate_frame(
    id: &str,
    gcps: &[Gcp],
    camera: &Camera,
    earth: &EarthModel,
    opts: &EvalOptions,
) -> Result<FrameEval> {
    evaluate_frame_with(id, gcps, camera, earth, opts, |px, py| {
        pixel_to_ground(camera, earth, None, px, py)
    })
}

/// [`evaluate_frame`] with the true ground point of a pixel given by
/// `truth_ground` (a true lens the pipeline's [`Camera`] does not model:
/// [`crate::simulate::FrameTruth::pixel_to_ground`]); `camera` gives the
/// image size and the camera position.
pub fn evaluate_frame_with(
    id: &str,
    gcps: &[Gcp],
    camera: &Camera,
    earth: &EarthModel,
    opts: &EvalOptions,
    truth_ground: impl Fn(f64, f64) -> Option<crate::earth::Geodetic>,
) -> Result<FrameEval> {
    opts.validate()?;
    let fit = fit_image_to_ground(gcps, opts.lambda)?;
    let hull = convex_hull(gcps.iter().map(|g| (g.pixel, g.line)).collect());
    let (w, h) = (camera.intrinsics.width_px, camera.intrinsics.height_px);
    let step = opts.grid_step_px as f64;
    let d2_min = opts.min_gcp_distance_px * opts.min_gcp_distance_px;
    let mut points = Vec::new();
    let (nx, ny) = (w.div_ceil(opts.grid_step_px), h.div_ceil(opts.grid_step_px));
    for j in 0..ny {
        for i in 0..nx {
            let (px, py) = ((i as f64 + 0.5) * step, (j as f64 + 0.5) * step);
            if px >= w as f64 || py >= h as f64 {
                continue;
            }
            let near_gcp = gcps.iter().any(|g| {
                let (dx, dy) = (g.pixel - px, g.line - py);
                dx * dx + dy * dy < d2_min
            });
            if near_gcp {
                continue;
            }
            let Some(t) = truth_ground(px, py) else {
                continue;
            };
            let angle = view_angle_rad(
                earth,
                t.lat_rad,
                t.lon_rad,
                earth.to_ecef(t),
                camera.position_ecef_m,
            );
            let (lon_deg, lat_deg) = fit.tps.eval(px, py);
            let error_m = haversine_m(
                t.lat_rad,
                t.lon_rad,
                lat_deg.to_radians(),
                lon_deg.to_radians(),
            );
            points.push(CheckPoint {
                pixel: px,
                line: py,
                view_angle_deg: angle.to_degrees(),
                error_m,
                inside_hull: inside_convex(&hull, (px, py)),
            });
        }
    }
    if points.is_empty() {
        return Err(Error::no_data(format!(
            "frame {id}: no check point of the {}-px grid hits the Earth",
            opts.grid_step_px
        )));
    }
    let everywhere = region_stats(&points, &opts.bands_deg, |_| true);
    let inside_hull = region_stats(&points, &opts.bands_deg, |p| p.inside_hull);
    Ok(FrameEval {
        id: id.to_string(),
        gcps: gcps.len(),
        merged_gcps: fit.merged.len(),
        everywhere,
        inside_hull,
        check_points: points,
    })
}

/// Evaluate every frame of a synthetic timelapse against its truth
/// ([`crate::simulate::load_truth`]). `gcps_for` gives a frame's enabled GCPs
/// (typically read from its `.points` file); a frame for which it fails, or
/// whose GCPs cannot be evaluated, is listed in [`EvalReport::skipped`] with
/// the reason, and the other frames are still evaluated.
///
/// # Errors
/// Only invalid options.
pub fn evaluate_truth(
    truth: &crate::simulate::Truth,
    opts: &EvalOptions,
    mut gcps_for: impl FnMut(&crate::simulate::FrameTruth) -> Result<Vec<Gcp>>,
) -> Result<EvalReport> {
    opts.validate()?;
    let earth = truth.spec.earth;
    let mut frames = Vec::new();
    let mut skipped = Vec::new();
    for f in &truth.frames {
        let evaluated = gcps_for(f).and_then(|gcps| {
            evaluate_frame_with(&f.id, &gcps, &f.camera(), &earth, opts, |px, py| {
                f.pixel_to_ground(&earth, px, py)
            })
        });
        match evaluated {
            Ok(e) => frames.push(e),
            Err(e) => skipped.push(SkippedFrame {
                id: f.id.clone(),
                reason: e.to_string(),
            }),
        }
    }
    Ok(EvalReport::new(opts.clone(), frames, skipped))
}

/// [`evaluate_truth`] and the pointing error of every frame: `camera_for`
/// gives a frame's fitted camera-to-ECEF rotation (typically from the
/// match stage's `gcps/<id>_camera.json` or the orient stage's
/// `orient/<id>.json`); a frame for which it fails has no camera and counts
/// as failed ([`PointingSummary`]).
///
/// # Errors
/// Only invalid options.
pub fn evaluate_truth_with_pointing(
    truth: &crate::simulate::Truth,
    opts: &EvalOptions,
    gcps_for: impl FnMut(&crate::simulate::FrameTruth) -> Result<Vec<Gcp>>,
    mut camera_for: impl FnMut(&crate::simulate::FrameTruth) -> Result<glam::DMat3>,
) -> Result<EvalReport> {
    let mut report = evaluate_truth(truth, opts, gcps_for)?;
    let frames: Vec<FramePointing> = truth
        .frames
        .iter()
        .map(|f| match camera_for(f) {
            Ok(r) => frame_pointing_error(f, r),
            Err(e) => FramePointing {
                id: f.id.clone(),
                error_deg: None,
                centred_error_deg: None,
                boresight_error_deg: None,
                reason: Some(e.to_string()),
            },
        })
        .collect();
    report.pointing = Some(PointingSummary::new(frames));
    Ok(report)
}

/// The pointing error of a fitted camera-to-ECEF rotation `found` (the
/// pipeline's model: no principal-point offset, so its optical axis goes
/// through the image centre) against frame `f`'s truth: the rotation
/// angle to the true rotation, to the *centred* truth (the true rotation
/// turned by the least rotation that takes its optical axis onto the ray
/// of the image centre — what a camera model without a principal point
/// can reach; it differs from the truth by the principal-point angle of a
/// hard frame), and the angle between the two rays of the image centre.
pub fn frame_pointing_error(f: &crate::simulate::FrameTruth, found: glam::DMat3) -> FramePointing {
    let truth = f.true_camera();
    let r_true = truth.camera.rot_cam_to_ecef;
    let k = &truth.camera.intrinsics;
    let centre_true = truth.ray_dir_ecef(0.5 * k.width_px as f64, 0.5 * k.height_px as f64);
    let axis_true = r_true * glam::DVec3::NEG_Z;
    let centred =
        glam::DMat3::from_quat(glam::DQuat::from_rotation_arc(axis_true, centre_true)) * r_true;
    let centre_found = found * glam::DVec3::NEG_Z;
    match (
        rotation_angle_rad(found, r_true),
        rotation_angle_rad(found, centred),
    ) {
        (Some(a), Some(c)) => FramePointing {
            id: f.id.clone(),
            error_deg: Some(a.to_degrees()),
            centred_error_deg: Some(c.to_degrees()),
            boresight_error_deg: Some(
                centre_found
                    .normalize()
                    .dot(centre_true)
                    .clamp(-1.0, 1.0)
                    .acos()
                    .to_degrees(),
            ),
            reason: None,
        },
        _ => FramePointing {
            id: f.id.clone(),
            error_deg: None,
            centred_error_deg: None,
            boresight_error_deg: None,
            reason: Some("the fitted camera's rotation is not a rotation".into()),
        },
    }
}

/// The angle of the rotation that takes `b` to `a` (both camera-to-ECEF),
/// radians in [0, π]: the pointing error of a fitted camera `a` against
/// the truth `b`, whatever the axis. `None` when either is not a rotation
/// (|RᵀR − I| > 1e-6 or det < 0, or not finite).
pub fn rotation_angle_rad(a: glam::DMat3, b: glam::DMat3) -> Option<f64> {
    let is_rotation = |m: glam::DMat3| {
        m.to_cols_array().iter().all(|v| v.is_finite())
            && (m.transpose() * m - glam::DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .all(|v| v.abs() < 1e-6)
            && m.determinant() > 0.0
    };
    if !(is_rotation(a) && is_rotation(b)) {
        return None;
    }
    // Robust for small angles: |R − I|_F = 2√2·sin(θ/2) for R = aᵀb.
    let d = a.transpose() * b - glam::DMat3::IDENTITY;
    let frob = d.to_cols_array().iter().map(|v| v * v).sum::<f64>().sqrt();
    Some(
        2.0 * (frob / (2.0 * std::f64::consts::SQRT_2))
            .clamp(0.0, 1.0)
            .asin(),
    )
}

/// A frame's pointing error against the truth (see [`frame_pointing_error`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FramePointing {
    pub id: String,
    /// Angle between the fitted and the true camera rotation, degrees;
    /// `None` when the frame has no fitted camera.
    pub error_deg: Option<f64>,
    /// Angle between the fitted rotation and the centred truth, degrees.
    #[serde(default)]
    pub centred_error_deg: Option<f64>,
    /// Angle between the fitted and the true rays of the image centre, degrees.
    #[serde(default)]
    pub boresight_error_deg: Option<f64>,
    /// Why there is no error (no camera file, not a rotation…).
    pub reason: Option<String>,
}

/// Pointing errors of every frame and the shares within
/// [`POINTING_OK_DEG`]; a frame without a camera counts as failed.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PointingSummary {
    pub threshold_deg: f64,
    pub frames: Vec<FramePointing>,
    /// Frames with a fitted camera, and within the threshold (rotation
    /// error against the truth).
    pub with_camera: usize,
    pub within_threshold: usize,
    /// `within_threshold / frames` (0 for no frame).
    pub share_within_threshold: f64,
    /// Frames whose error against the centred truth, and whose boresight
    /// error, are within the threshold.
    #[serde(default)]
    pub centred_within_threshold: usize,
    #[serde(default)]
    pub boresight_within_threshold: usize,
    /// Median error over the frames with a camera.
    pub median_error_deg: Option<f64>,
}

/// The pointing error a frame must be within to count as found, degrees.
pub const POINTING_OK_DEG: f64 = 0.5;

impl PointingSummary {
    pub fn new(frames: Vec<FramePointing>) -> PointingSummary {
        let mut errs: Vec<f64> = frames.iter().filter_map(|f| f.error_deg).collect();
        errs.sort_by(f64::total_cmp);
        let within = errs.iter().filter(|&&e| e <= POINTING_OK_DEG).count();
        let count = |g: fn(&FramePointing) -> Option<f64>| {
            frames
                .iter()
                .filter(|f| g(f).is_some_and(|e| e <= POINTING_OK_DEG))
                .count()
        };
        let n = frames.len();
        PointingSummary {
            threshold_deg: POINTING_OK_DEG,
            with_camera: errs.len(),
            within_threshold: within,
            share_within_threshold: if n == 0 {
                0.0
            } else {
                within as f64 / n as f64
            },
            centred_within_threshold: count(|f| f.centred_error_deg),
            boresight_within_threshold: count(|f| f.boresight_error_deg),
            median_error_deg: Stats::of(&errs).median_m,
            frames,
        }
    }
}

fn region_stats(
    points: &[CheckPoint],
    bands: &[[f64; 2]],
    keep: impl Fn(&CheckPoint) -> bool,
) -> RegionStats {
    let kept: Vec<&CheckPoint> = points.iter().filter(|p| keep(p)).collect();
    let errors = |lo: f64, hi: f64| -> Vec<f64> {
        kept.iter()
            .filter(|p| p.view_angle_deg >= lo && p.view_angle_deg < hi)
            .map(|p| p.error_m)
            .collect()
    };
    RegionStats {
        all: Stats::of(&kept.iter().map(|p| p.error_m).collect::<Vec<_>>()),
        bands: bands
            .iter()
            .map(|&[lo, hi]| BandStats {
                lo_deg: lo,
                hi_deg: hi,
                stats: Stats::of(&errors(lo, hi)),
            })
            .collect(),
    }
}

/// Convex hull of the finite points (the GCP module's monotone chain).
fn convex_hull(mut p: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    p.retain(|q| q.0.is_finite() && q.1.is_finite());
    crate::gcp::grid::convex_hull(&p)
}

/// Whether `q` is inside (or on) the convex polygon `hull`; false for a
/// degenerate hull (fewer than 3 vertices).
fn inside_convex(hull: &[(f64, f64)], q: (f64, f64)) -> bool {
    if hull.len() < 3 {
        return false;
    }
    (0..hull.len()).all(|i| {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        (b.0 - a.0) * (q.1 - a.1) - (b.1 - a.1) * (q.0 - a.0) >= 0.0
    })
}

/// The evaluation of a timelapse: every frame, and all check points pooled.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalReport {
    pub options: EvalOptions,
    pub frames: Vec<FrameEval>,
    /// Check points of every frame together.
    pub pooled_everywhere: RegionStats,
    pub pooled_inside_hull: RegionStats,
    /// Frames that could not be evaluated, with the reason (a missing
    /// `.points` file, too few GCPs, a spline that cannot be fitted…).
    pub skipped: Vec<SkippedFrame>,
    /// The pointing error of every frame, when the fitted cameras were
    /// given ([`evaluate_truth_with_pointing`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pointing: Option<PointingSummary>,
}

/// A frame left out of an [`EvalReport`], and why.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SkippedFrame {
    pub id: String,
    pub reason: String,
}

impl EvalReport {
    /// Pool the check points of `frames` (evaluated with `options`);
    /// `skipped` lists the frames that could not be evaluated.
    pub fn new(
        options: EvalOptions,
        frames: Vec<FrameEval>,
        skipped: Vec<SkippedFrame>,
    ) -> EvalReport {
        let all: Vec<CheckPoint> = frames
            .iter()
            .flat_map(|f| f.check_points.iter().copied())
            .collect();
        EvalReport {
            pooled_everywhere: region_stats(&all, &options.bands_deg, |_| true),
            pooled_inside_hull: region_stats(&all, &options.bands_deg, |p| p.inside_hull),
            options,
            frames,
            skipped,
            pointing: None,
        }
    }

    /// The report as pretty JSON.
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string_pretty(self)
            .map_err(|e| Error::param("evaluation report", format!("serialisation failed: {e}")))
    }

    /// Write the JSON report atomically.
    pub fn write_json(&self, path: &std::path::Path) -> Result<()> {
        crate::io::write_bytes_atomic(path, self.to_json()?.as_bytes())
    }
}

fn fmt_m(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.1}"))
}

fn write_region(
    f: &mut std::fmt::Formatter<'_>,
    label: &str,
    region: &str,
    r: &RegionStats,
) -> std::fmt::Result {
    let row = |f: &mut std::fmt::Formatter<'_>, band: &str, s: &Stats| {
        writeln!(
            f,
            "{label:<24} {region:<11} {band:>9} {:>7} {:>10} {:>10} {:>10}",
            s.count,
            fmt_m(s.median_m),
            fmt_m(s.p95_m),
            fmt_m(s.max_m)
        )
    };
    for b in &r.bands {
        row(f, &format!("{:.0}–{:.0}°", b.lo_deg, b.hi_deg), &b.stats)?;
    }
    row(f, "all", &r.all)
}

impl std::fmt::Display for EvalReport {
    /// A table: frame, region, band of viewing angle, count, median, p95 and
    /// max error in metres.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{:<24} {:<11} {:>9} {:>7} {:>10} {:>10} {:>10}",
            "frame", "region", "view", "points", "median_m", "p95_m", "max_m"
        )?;
        for fr in &self.frames {
            let label = format!("{} ({})", fr.id, fr.gcps);
            write_region(f, &label, "everywhere", &fr.everywhere)?;
            write_region(f, &label, "in hull", &fr.inside_hull)?;
        }
        if self.frames.len() > 1 {
            write_region(f, "pooled", "everywhere", &self.pooled_everywhere)?;
            write_region(f, "pooled", "in hull", &self.pooled_inside_hull)?;
        }
        for s in &self.skipped {
            writeln!(f, "{:<24} skipped: {}", s.id, s.reason)?;
        }
        if let Some(p) = &self.pointing {
            writeln!(
                f,
                "{:<24} {:>16} {:>12} {:>12}",
                "frame", "pointing_err_deg", "centred_deg", "boresight_deg"
            )?;
            let opt = |v: Option<f64>| v.map_or("-".to_string(), |e| format!("{e:.3}"));
            for fr in &p.frames {
                match (fr.error_deg, &fr.reason) {
                    (Some(e), _) => writeln!(
                        f,
                        "{:<24} {e:>16.3} {:>12} {:>12}{}",
                        fr.id,
                        opt(fr.centred_error_deg),
                        opt(fr.boresight_error_deg),
                        if e <= p.threshold_deg {
                            ""
                        } else {
                            "  (over the threshold)"
                        }
                    )?,
                    (None, r) => writeln!(
                        f,
                        "{:<24} {:>16}  no camera: {}",
                        fr.id,
                        "-",
                        r.as_deref().unwrap_or("")
                    )?,
                }
            }
            writeln!(
                f,
                "pointing within {:.1}°: {} of {} frames ({:.0} %), {} with a camera, median {}°; \
                 against the centred truth {}, boresight {}",
                p.threshold_deg,
                p.within_threshold,
                p.frames.len(),
                100.0 * p.share_within_threshold,
                p.with_camera,
                p.median_error_deg.map_or("-".into(), |m| format!("{m:.3}")),
                p.centred_within_threshold,
                p.boresight_within_threshold,
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::truth::tests::default_camera;
    use crate::simulate::{TimelapseSpec, exact_gcps, exact_gcps_grid};

    fn band<'a>(r: &'a RegionStats, lo: f64) -> &'a Stats {
        &r.bands.iter().find(|b| b.lo_deg == lo).unwrap().stats
    }

    #[test]
    fn stats_median_p95_and_empty() {
        let s = Stats::of(&[4.0, 1.0, 3.0, 2.0]);
        assert_eq!(s.median_m, Some(2.5));
        assert_eq!(s.p95_m, Some(4.0));
        assert_eq!(s.max_m, Some(4.0));
        let v: Vec<f64> = (1..=100).map(|k| k as f64).collect();
        assert_eq!(Stats::of(&v).p95_m, Some(95.0));
        assert_eq!(Stats::of(&v).median_m, Some(50.5));
        assert_eq!(Stats::of(&[]).count, 0);
        assert_eq!(Stats::of(&[]).median_m, None);
    }

    #[test]
    fn hull_and_inside() {
        let h = convex_hull(vec![
            (0.0, 0.0),
            (10.0, 0.0),
            (10.0, 10.0),
            (0.0, 10.0),
            (5.0, 5.0),
            (5.0, 0.0),
        ]);
        assert_eq!(h.len(), 4, "{h:?}");
        assert!(inside_convex(&h, (5.0, 5.0)));
        assert!(inside_convex(&h, (0.0, 3.0)), "on the edge counts");
        assert!(!inside_convex(&h, (10.5, 5.0)));
        assert!(!inside_convex(
            &convex_hull(vec![(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)]),
            (1.0, 1.0)
        ));
    }

    #[test]
    fn view_angle_is_zero_below_and_grows_outwards() {
        let spec = TimelapseSpec {
            pointing: crate::camera::Pointing::default(), // nadir
            width_px: 300,
            height_px: 200,
            ..TimelapseSpec::default()
        };
        let cam = default_camera(&spec);
        let earth = spec.earth;
        let angle_at = |px: f64, py: f64| {
            let g = pixel_to_ground(&cam, &earth, None, px, py).unwrap();
            view_angle_rad(
                &earth,
                g.lat_rad,
                g.lon_rad,
                earth.to_ecef(g),
                cam.position_ecef_m,
            )
            .to_degrees()
        };
        assert!(angle_at(150.0, 100.0) < 0.2, "{}", angle_at(150.0, 100.0));
        // At the left edge the off-nadir angle is hfov/2 ≈ 32.7°; curvature
        // adds ~2° at 420 km.
        let off_nadir = cam.intrinsics.hfov_rad().to_degrees() / 2.0;
        let edge = angle_at(0.0, 100.0);
        assert!(
            edge > off_nadir && edge < off_nadir + 4.0,
            "{edge} vs {off_nadir}"
        );
    }

    /// Exact GCPs from the truth camera of an oblique 28 mm frame (the
    /// default spec at full 1424 × 948): a TPS through 150 random GCPs is off
    /// by hundreds of metres, through 1000 by much less — the point
    /// that density matters.
    #[test]
    fn sparse_gcps_err_by_hundreds_of_metres_dense_much_less() {
        let spec = TimelapseSpec::default();
        let cam = default_camera(&spec);
        let earth = spec.earth;
        let opts = EvalOptions::default();
        let sparse = evaluate_frame(
            "sparse",
            &exact_gcps(&cam, &earth, 150, 11),
            &cam,
            &earth,
            &opts,
        )
        .unwrap();
        let dense = evaluate_frame(
            "dense",
            &exact_gcps(&cam, &earth, 1000, 12),
            &cam,
            &earth,
            &opts,
        )
        .unwrap();
        let grid = evaluate_frame(
            "grid",
            &exact_gcps_grid(&cam, &earth, 38, 26),
            &cam,
            &earth,
            &opts,
        )
        .unwrap();
        let report = EvalReport::new(
            opts,
            vec![sparse.clone(), dense.clone(), grid.clone()],
            vec![],
        );
        eprintln!("{report}");
        let json = report.to_json().unwrap();
        let back: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(back["frames"][0]["gcps"], 150);
        assert_eq!(back["frames"].as_array().unwrap().len(), 3);

        for e in [&sparse, &dense] {
            assert!(e.everywhere.all.count > 3000, "{}", e.everywhere.all.count);
            assert!(e.inside_hull.all.count <= e.everywhere.all.count);
            let banded: usize = e.everywhere.bands.iter().map(|b| b.stats.count).sum();
            assert_eq!(banded, e.everywhere.all.count, "every point is in a band");
        }
        let med = |s: &Stats| s.median_m.unwrap();
        let p95 = |s: &Stats| s.p95_m.unwrap();
        // Sparse: a median of the order of hundreds of metres overall.
        let s_all = med(&sparse.everywhere.all);
        assert!((50.0..2_000.0).contains(&s_all), "sparse median {s_all} m");
        // Dense: several times better in the median and at p95, in every
        // band below 75° that has points.
        let d_all = med(&dense.everywhere.all);
        assert!(d_all < s_all / 3.0, "dense {d_all} m vs sparse {s_all} m");
        assert!(p95(&dense.everywhere.all) < p95(&sparse.everywhere.all) / 2.0);
        for lo in [45.0, 60.0] {
            let (s, d) = (band(&sparse.everywhere, lo), band(&dense.everywhere, lo));
            assert!(
                s.count > 100 && d.count > 100,
                "band {lo}: {} / {}",
                s.count,
                d.count
            );
            assert!(med(d) < med(s), "band {lo}: {} vs {}", med(d), med(s));
        }
        // Errors grow with the viewing angle (the far field dominates).
        let d = &dense.everywhere;
        assert!(med(band(d, 60.0)) > med(band(d, 45.0)));
        // Inside the hull the spline interpolates: no worse at the median.
        assert!(med(&dense.inside_hull.all) <= d_all * 1.01);
        // A grid that covers the frame's corners beats as many random GCPs
        // below 60°, where random ones leave the corners to extrapolation.
        for lo in [0.0, 45.0] {
            let (g, d) = (band(&grid.everywhere, lo), band(&dense.everywhere, lo));
            assert!(
                med(g) < med(d) && g.max_m < d.max_m,
                "band {lo}: {g:?} vs {d:?}"
            );
        }
    }

    /// The spline is global: GCPs near the limb, where lon/lat bends
    /// sharply, spoil it in the near field too. Leaving out the grid GCPs
    /// seen at more than 80° from vertical makes the p95 below 60° better.
    #[test]
    fn gcps_near_the_limb_spoil_the_near_field() {
        let spec = TimelapseSpec::default();
        let cam = default_camera(&spec);
        let earth = spec.earth;
        let opts = EvalOptions::default();
        let all = exact_gcps_grid(&cam, &earth, 38, 26);
        let below_80: Vec<Gcp> = all
            .iter()
            .copied()
            .filter(|g| {
                let t = crate::earth::Geodetic::from_degrees(g.lat_deg, g.lon_deg, 0.0);
                let a = view_angle_rad(
                    &earth,
                    t.lat_rad,
                    t.lon_rad,
                    earth.to_ecef(t),
                    cam.position_ecef_m,
                );
                a < 80f64.to_radians()
            })
            .collect();
        assert!(
            below_80.len() + 20 < all.len(),
            "{} of {}",
            below_80.len(),
            all.len()
        );
        let e_all = evaluate_frame("all", &all, &cam, &earth, &opts).unwrap();
        let e_80 = evaluate_frame("<80°", &below_80, &cam, &earth, &opts).unwrap();
        eprintln!(
            "{}",
            EvalReport::new(opts, vec![e_all.clone(), e_80.clone()], vec![])
        );
        for lo in [0.0, 45.0] {
            let (a, b) = (band(&e_all.everywhere, lo), band(&e_80.everywhere, lo));
            assert!(b.p95_m < a.p95_m, "band {lo}: {b:?} vs {a:?}");
        }
    }

    /// The `issgeo eval` path: a generated experiment, its `truth.json`
    /// read back, each frame's GCPs written to and read from a QGIS
    /// `.points` file (exact GCPs from the loaded camera, enabled, plus
    /// grossly wrong ones, disabled: only the enabled rows may count), the
    /// middle frame's file missing; one report.
    #[test]
    fn evaluates_a_generated_timelapse_through_points_files() {
        use crate::gcp::{PointsFile, PointsRow, read_points, write_points};
        use crate::simulate::{generate, load_truth};
        use crate::testing::repo_data;
        let tex =
            crate::texture::Texture::load(&repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg"))
                .unwrap();
        let spec = TimelapseSpec {
            width_px: 360,
            height_px: 240,
            ..TimelapseSpec::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let eph = crate::simulate::truth::tests::ephemeris();
        generate(&spec, &eph, &tex, dir.path()).unwrap();
        let truth = load_truth(&dir.path().join("truth.json")).unwrap();
        let points_path = |id: &str| dir.path().join("gcps").join(format!("{id}.points"));
        let mut enabled = Vec::new();
        for f in truth.frames.iter().filter(|f| !f.id.ends_with("000002")) {
            let exact = crate::simulate::exact_gcps_grid(&f.camera(), &truth.spec.earth, 20, 14);
            let mut rows: Vec<PointsRow> = exact
                .iter()
                .map(|g| PointsRow::from_gcp(g, true, 0.0, 0.0))
                .collect();
            for g in exact.iter().step_by(7) {
                let wrong = Gcp {
                    pixel: g.pixel + 3.3,
                    lon_deg: g.lon_deg + 0.5,
                    ..*g
                };
                rows.push(PointsRow::from_gcp(&wrong, false, 0.0, 0.0));
            }
            let file = PointsFile {
                rows,
                ..PointsFile::default()
            };
            write_points(&points_path(&f.id), &file).unwrap();
            enabled.push(exact.len());
        }
        let opts = EvalOptions {
            grid_step_px: 8,
            ..EvalOptions::default()
        };
        let report = evaluate_truth(&truth, &opts, |f| {
            Ok(read_points(&points_path(&f.id))?.enabled_gcps())
        })
        .unwrap();
        let text = report.to_string();
        eprintln!("{text}");
        assert_eq!(report.frames.len(), 2);
        let used: Vec<usize> = report.frames.iter().map(|f| f.gcps).collect();
        assert_eq!(used, enabled, "only the enabled rows are GCPs");
        assert!(
            enabled.iter().all(|&n| n > 100 && n < 20 * 14),
            "{enabled:?}: sky is left out"
        );
        assert_eq!(report.skipped.len(), 1);
        assert_eq!(report.skipped[0].id, "ISS999-E-000002");
        assert!(
            report.skipped[0].reason.contains("ISS999-E-000002.points"),
            "{:?}",
            report.skipped
        );
        assert!(text.contains("skipped"));
        let pooled = &report.pooled_everywhere.all;
        assert_eq!(
            pooled.count,
            report
                .frames
                .iter()
                .map(|f| f.everywhere.all.count)
                .sum::<usize>()
        );
        // Exact GCPs every ~18 px of this 360-px frame (~70 px at full
        // size): tens of metres at the median below 60°. A disabled row used
        // by mistake, or a camera rebuilt wrongly from truth.json, would be
        // kilometres off.
        for lo in [0.0, 45.0] {
            let m = band(&report.pooled_everywhere, lo).median_m.unwrap();
            assert!(m < 100.0, "band {lo}: median {m} m");
        }
        let path = dir.path().join("eval.json");
        report.write_json(&path).unwrap();
        let back: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(back["skipped"][0]["id"], "ISS999-E-000002");
        assert!(back["pooled_everywhere"]["bands"][0]["median_m"].is_number());
    }

    #[test]
    fn degenerate_gcps_are_an_error() {
        let spec = TimelapseSpec {
            width_px: 300,
            height_px: 200,
            ..TimelapseSpec::default()
        };
        let cam = default_camera(&spec);
        let line: Vec<Gcp> = (0..10)
            .map(|k| Gcp {
                pixel: 10.0 * k as f64,
                line: 10.0 * k as f64,
                lon_deg: 10.0 + k as f64 * 0.1,
                lat_deg: 45.0 + k as f64 * 0.1,
            })
            .collect();
        assert!(evaluate_frame("x", &line, &cam, &spec.earth, &EvalOptions::default()).is_err());
        let gcps = exact_gcps(&cam, &spec.earth, 50, 1);
        let bad = EvalOptions {
            grid_step_px: 0,
            ..EvalOptions::default()
        };
        assert!(evaluate_frame("x", &gcps, &cam, &spec.earth, &bad).is_err());
    }
}

/// Agreement of a rectified photo with a night-lights reference on the
/// same grid: the normalised cross-correlation of log-luminance over the
/// pixels the photo covers.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ReferenceNcc {
    /// NCC in [−1, 1] of log(ε + L) of photo and reference.
    pub ncc: f64,
    /// Pixels compared (alpha > 0).
    pub pixels: usize,
    /// ε of the logarithm, linear luminance (relative to each image's p99).
    pub epsilon: f64,
}

/// sRGB-encoded 8-bit grey of an RGB pixel → linear luminance in [0, 1].
fn linear_luma(p: &[u8]) -> f64 {
    let dec = |v: u8| {
        let c = f64::from(v) / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    0.2126 * dec(p[0]) + 0.7152 * dec(p[1]) + 0.0722 * dec(p[2])
}

/// The reference's linear luminance on `grid` (pixel centres, footprint =
/// one output pixel north–south); NaN outside ±90° latitude.
pub fn reference_on_grid(
    texture: &crate::texture::Texture,
    grid: &crate::warp::GeoGrid,
) -> Vec<f32> {
    use rayon::prelude::*;
    let (w, h) = (grid.width as usize, grid.height as usize);
    let footprint = (-grid.dlat_deg).to_radians();
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
        for (i, v) in row.iter_mut().enumerate() {
            let (lon, lat) = grid.pixel_to_lonlat(i as f64 + 0.5, j as f64 + 0.5);
            *v = if lat.abs() <= 90.0 {
                texture.sample(lat.to_radians(), lon.to_radians(), footprint)
            } else {
                f32::NAN
            };
        }
    });
    out
}

fn p99(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let k = ((v.len() - 1) as f64 * 0.99) as usize;
    v.select_nth_unstable_by(k, f64::total_cmp);
    v[k]
}

/// NCC of log-luminance between a rectified RGBA photo and the reference
/// luminance `reference` on the same grid (see [`reference_on_grid`]).
/// Each image is scaled by its own 99th percentile first, and
/// ε = 0.01 (1 % of that) keeps the dark background from dominating.
/// Errors: different sizes, or fewer than 100 covered pixels.
pub fn reference_ncc(rgba: &image::RgbaImage, reference: &[f32]) -> Result<ReferenceNcc> {
    let n = rgba.width() as usize * rgba.height() as usize;
    if reference.len() != n {
        return Err(crate::Error::param(
            "reference",
            format!("{} values for a {n}-pixel image", reference.len()),
        ));
    }
    let mut a = Vec::new();
    let mut b = Vec::new();
    for (p, &r) in rgba.pixels().zip(reference) {
        if p.0[3] > 0 && r.is_finite() {
            a.push(linear_luma(&p.0));
            b.push(f64::from(r.max(0.0)));
        }
    }
    if a.len() < 100 {
        return Err(crate::Error::no_data(format!(
            "only {} rectified pixels overlap the reference",
            a.len()
        )));
    }
    let eps = 0.01;
    let sa = p99(&mut a.clone()).max(1e-9);
    let sb = p99(&mut b.clone()).max(1e-9);
    let la: Vec<f64> = a.iter().map(|v| (eps + v / sa).ln()).collect();
    let lb: Vec<f64> = b.iter().map(|v| (eps + v / sb).ln()).collect();
    let m = la.len() as f64;
    let (ma, mb) = (la.iter().sum::<f64>() / m, lb.iter().sum::<f64>() / m);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in la.iter().zip(&lb) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    let ncc = if saa > 0.0 && sbb > 0.0 {
        sab / (saa * sbb).sqrt()
    } else {
        0.0
    };
    Ok(ReferenceNcc {
        ncc,
        pixels: a.len(),
        epsilon: eps,
    })
}

/// An overlay for the eye: the rectified photo's log-luminance in red and
/// the reference's in green and blue (cyan), so that lights that line up
/// look white, the photo alone red, the reference alone cyan.
pub fn overlay_png(rgba: &image::RgbaImage, reference: &[f32]) -> image::RgbImage {
    let enc = |v: f64, scale: f64| -> u8 {
        let l = ((0.01 + v / scale).ln() - 0.01f64.ln()) / ((1.01f64).ln() - 0.01f64.ln());
        (l.clamp(0.0, 1.0) * 255.0).round() as u8
    };
    let mut a: Vec<f64> = rgba
        .pixels()
        .filter(|p| p.0[3] > 0)
        .map(|p| linear_luma(&p.0))
        .collect();
    let mut b: Vec<f64> = reference
        .iter()
        .filter(|v| v.is_finite())
        .map(|&v| f64::from(v))
        .collect();
    let (sa, sb) = (p99(&mut a).max(1e-9), p99(&mut b).max(1e-9));
    let w = rgba.width();
    image::RgbImage::from_fn(w, rgba.height(), |x, y| {
        let p = rgba.get_pixel(x, y);
        let r = reference
            .get((y * w + x) as usize)
            .copied()
            .filter(|v| v.is_finite())
            .map_or(0, |v| enc(f64::from(v), sb));
        let ph = if p.0[3] > 0 {
            enc(linear_luma(&p.0), sa)
        } else {
            0
        };
        image::Rgb([ph, r, r])
    })
}

#[cfg(test)]
mod reference_tests {
    use super::*;

    #[test]
    fn ncc_is_one_for_the_reference_itself_and_drops_when_shifted() {
        let tex = crate::texture::Texture::load(&crate::testing::repo_data(
            "textures/BlackMarble_VIIRS_4096x2048.jpg",
        ))
        .unwrap();
        // Northern Italy at ~2.2 km per pixel.
        let grid = crate::warp::GeoGrid {
            lon0_deg: 6.0,
            lat0_deg: 47.0,
            dlon_deg: 0.02,
            dlat_deg: -0.02,
            width: 400,
            height: 250,
        };
        let reference = reference_on_grid(&tex, &grid);
        let as_photo = |shift: u32| {
            image::RgbaImage::from_fn(grid.width, grid.height, |x, y| {
                let xs = (x + shift).min(grid.width - 1);
                let l = reference[(y * grid.width + xs) as usize].max(0.0) as f64;
                let s =
                    (crate::render::srgb_encode((l * 4.0).min(1.0) as f32) * 255.0).round() as u8;
                image::Rgba([s, s, s, 255])
            })
        };
        let same = reference_ncc(&as_photo(0), &reference).unwrap();
        let shifted = reference_ncc(&as_photo(15), &reference).unwrap();
        assert!(same.ncc > 0.97, "{same:?}");
        assert!(shifted.ncc < same.ncc - 0.2, "{shifted:?} vs {same:?}");
        assert_eq!(same.pixels, 100_000);
        let ov = overlay_png(&as_photo(0), &reference);
        assert_eq!(ov.dimensions(), (400, 250));
        // Transparent photos are refused.
        let empty = image::RgbaImage::new(grid.width, grid.height);
        assert!(reference_ncc(&empty, &reference).is_err());
        assert!(reference_ncc(&as_photo(0), &reference[1..]).is_err());
    }
}
