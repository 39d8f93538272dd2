//! Ground control points from the matches between a photo and its
//! synthetic render, the paper's "grid through a fitted transform" path
//! (paper §2.5–2.6, DESIGN §3):
//!
//! 1. [`model`]: a robust polynomial photo px → render px fitted to the
//!    matcher's RANSAC inliers;
//! 2. [`grid`]: a fixed grid of photo pixels mapped through it into the
//!    render (where matches support it) and ray-cast to lon/lat with the
//!    render's camera; track id = grid (column, row);
//! 3. [`filter`]: across a timelapse, per-track polynomials in time with
//!    sigma rejection in km and optional gap filling, then a per-frame
//!    spatial neighbour filter;
//! 4. [`fold`]: Delaunay fold rejection (triangles that flip between image
//!    and ground);
//! 5. [`points`] / [`loo`]: QGIS `.points` files with real leave-one-out
//!    residuals; [`matches_csv`]: `<id>_matches.csv` for diagnosis.
//!
//! The pipeline calls two functions: [`frame_gcps`] per frame and
//! [`filter_timelapse`] over the frames that produced GCPs. Their errors
//! (no matches, too few GCPs, collinear GCPs) are `Error::NoData` whose
//! message says which; they are per-frame statuses, not reasons to stop a
//! timelapse.
//!
//! Conventions: photo and render pixels with the crate's convention
//! (centres at +0.5); ground in lon/lat **degrees** ([`crate::warp::Gcp`],
//! an edge format); times UTC.

pub mod filter;
pub mod fold;
pub mod grid;
pub mod loo;
pub mod matches_csv;
pub mod model;
pub mod points;

pub use filter::{SpatialConfig, TemporalConfig, TemporalStats};
pub use grid::{GridConfig, GridStats, Rejection, TrackedGcp};
pub use model::{ModelConfig, ModelStats, PixelModel};
pub use points::{PointsFile, PointsRow, read_points, write_points};

use std::path::Path;

use chrono::{DateTime, Utc};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::earth::EarthModel;
use crate::matcher::MatchSet;
use crate::raycast::Terrain;
use crate::warp::Gcp;
use crate::{Error, Result};

/// Fewest enabled GCPs a frame needs (the reference pipeline's check).
pub const MIN_GCPS: usize = 6;

/// Settings of [`frame_gcps`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GcpConfig {
    pub model: ModelConfig,
    pub grid: GridConfig,
    /// Fit the model to the matcher's RANSAC inliers only (else to all
    /// matches, relying on the model's own clipping).
    pub use_matcher_inliers: bool,
    /// Run the fold filter on the frame's GCPs.
    pub fold_filter: bool,
    /// Fewest enabled GCPs for a usable frame.
    pub min_gcps: usize,
    /// Regularisation of the ground → image spline of the leave-one-out
    /// residuals (use the warp's λ).
    pub tps_lambda: f64,
}

impl Default for GcpConfig {
    fn default() -> Self {
        GcpConfig {
            model: ModelConfig::default(),
            grid: GridConfig::default(),
            use_matcher_inliers: true,
            fold_filter: true,
            min_gcps: MIN_GCPS,
            tps_lambda: 0.0,
        }
    }
}

/// Settings of [`filter_timelapse`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimelapseConfig {
    pub temporal: TemporalConfig,
    pub temporal_filter: bool,
    pub spatial: SpatialConfig,
    pub spatial_filter: bool,
    /// Run the fold filter again after the other two (imputed points can fold).
    pub fold_filter: bool,
}

impl Default for TimelapseConfig {
    fn default() -> Self {
        TimelapseConfig {
            temporal: TemporalConfig::default(),
            temporal_filter: true,
            spatial: SpatialConfig::default(),
            spatial_filter: true,
            fold_filter: true,
        }
    }
}

/// The GCPs of one frame and how they were made.
#[derive(Clone, Debug, PartialEq)]
pub struct GcpSet {
    /// When the photo was taken.
    pub time: DateTime<Utc>,
    pub photo_w: u32,
    pub photo_h: u32,
    /// Every grid GCP that survived the grid stage, enabled or not.
    pub gcps: Vec<TrackedGcp>,
    /// The photo → render pixel model.
    pub model: PixelModel,
    /// Per match of the input [`MatchSet`]: used by the model's fit.
    pub match_used: Vec<bool>,
    pub grid: GridStats,
}

impl GcpSet {
    /// The enabled GCPs.
    pub fn enabled_gcps(&self) -> Vec<Gcp> {
        self.gcps
            .iter()
            .filter(|g| g.enabled)
            .map(|g| g.gcp)
            .collect()
    }

    /// Track ids disabled for `reason`.
    pub fn rejected(&self, reason: Rejection) -> Vec<(u32, u32)> {
        self.gcps
            .iter()
            .filter(|g| g.reason == Some(reason))
            .map(|g| g.track)
            .collect()
    }

    /// Ok when the frame has at least `min_gcps` enabled GCPs, not all on
    /// one line (in the image or on the ground).
    pub fn check(&self, min_gcps: usize) -> Result<()> {
        check_usable(&self.enabled_gcps(), min_gcps)
    }

    /// The frame's `.points` content (EPSG:4326, leave-one-out residuals).
    pub fn points_file(&self, tps_lambda: f64) -> Result<PointsFile> {
        Ok(PointsFile {
            crs: None,
            extra_columns: Vec::new(),
            rows: loo::points_rows(&self.gcps, tps_lambda)?,
            merged: Vec::new(),
        })
    }

    /// Writes `<path>` (a `.points` file) atomically.
    pub fn write_points(&self, path: &Path, tps_lambda: f64) -> Result<()> {
        write_points(path, &self.points_file(tps_lambda)?)
    }
}

/// The "too few" and "collinear" checks with their messages.
pub fn check_usable(gcps: &[Gcp], min_gcps: usize) -> Result<()> {
    let min = min_gcps.max(3);
    if gcps.len() < min {
        return Err(Error::no_data(format!(
            "only {} GCPs left (need at least {min})",
            gcps.len()
        )));
    }
    let image: Vec<(f64, f64)> = gcps.iter().map(|g| (g.pixel, g.line)).collect();
    let lon0 = gcps[0].lon_deg;
    let ground: Vec<(f64, f64)> = gcps
        .iter()
        .map(|g| (filter::unwrap_lon_deg(g.lon_deg, lon0), g.lat_deg))
        .collect();
    for (what, pts) in [("image", &image), ("ground", &ground)] {
        if model::collinear(pts) {
            return Err(Error::no_data(format!(
                "all {} GCPs are collinear (in {what} space): no 2-D transform is determined",
                gcps.len()
            )));
        }
    }
    Ok(())
}

/// Runs the fold filter on the enabled GCPs, disabling the offenders
/// (reason [`Rejection::Fold`]). Returns how many.
pub fn reject_folds(gcps: &mut [TrackedGcp]) -> Result<usize> {
    let idx: Vec<usize> = (0..gcps.len()).filter(|&i| gcps[i].enabled).collect();
    let image: Vec<(f64, f64)> = idx
        .iter()
        .map(|&i| (gcps[i].gcp.pixel, gcps[i].gcp.line))
        .collect();
    let ground: Vec<(f64, f64)> = idx
        .iter()
        .map(|&i| (gcps[i].gcp.lon_deg, gcps[i].gcp.lat_deg))
        .collect();
    let rep = fold::fold_filter(&image, &ground)?;
    for &j in &rep.rejected {
        let g = &mut gcps[idx[j]];
        g.enabled = false;
        g.reason = Some(Rejection::Fold);
    }
    Ok(rep.rejected.len())
}

/// The GCPs of one frame: the pixel model fitted to `matches` (photo ↔
/// render pixels), the photo grid mapped through it and ray-cast with the
/// render's camera `render_cam` (its intrinsics give the render size the
/// matches refer to), then the fold filter.
///
/// Errors (`Error::NoData`, message says which): no matches; too few
/// (inlier) matches for the model; collinear matches; fewer than
/// `cfg.min_gcps` GCPs left; all GCPs collinear.
#[allow(clippy::too_many_arguments)]
pub fn frame_gcps(
    matches: &MatchSet,
    photo_w: u32,
    photo_h: u32,
    time: DateTime<Utc>,
    render_cam: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    cfg: &GcpConfig,
) -> Result<GcpSet> {
    if matches.matches.is_empty() {
        return Err(Error::no_data(format!(
            "0 matches between the photo and its render{}",
            matches
                .note
                .as_deref()
                .map(|n| format!(" ({n})"))
                .unwrap_or_default()
        )));
    }
    let chosen: Vec<usize> = (0..matches.matches.len())
        .filter(|&i| !cfg.use_matcher_inliers || matches.matches[i].inlier)
        .collect();
    let need = model::min_points(cfg.model.degree);
    if chosen.len() < need {
        return Err(Error::no_data(format!(
            "only {} of {} matches are RANSAC inliers; a degree-{} pixel model needs at least {need}",
            chosen.len(),
            matches.matches.len(),
            cfg.model.degree
        )));
    }
    let photo: Vec<(f64, f64)> = chosen
        .iter()
        .map(|&i| matches.matches[i].photo_xy)
        .collect();
    let render: Vec<(f64, f64)> = chosen
        .iter()
        .map(|&i| matches.matches[i].render_xy)
        .collect();
    let model = model::fit_pixel_model(&photo, &render, &cfg.model)?;
    let mut match_used = vec![false; matches.matches.len()];
    for (k, &i) in chosen.iter().enumerate() {
        match_used[i] = model.used[k];
    }
    let support: Vec<(f64, f64)> = photo
        .iter()
        .zip(&model.used)
        .filter(|(_, u)| **u)
        .map(|(p, _)| *p)
        .collect();
    let (mut gcps, grid) = grid::grid_gcps(
        &model, &support, photo_w, photo_h, render_cam, earth, terrain, &cfg.grid,
    )?;
    if cfg.fold_filter && gcps.len() >= 3 {
        reject_folds(&mut gcps)?;
    }
    let set = GcpSet {
        time,
        photo_w,
        photo_h,
        gcps,
        model,
        match_used,
        grid,
    };
    set.check(cfg.min_gcps)?;
    Ok(set)
}

/// What [`filter_timelapse`] did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TimelapseStats {
    pub temporal: TemporalStats,
    /// Per frame: GCPs disabled by the spatial filter.
    pub isolated: Vec<usize>,
    /// Per frame: GCPs disabled by the fold filter.
    pub folds: Vec<usize>,
}

/// The temporal, spatial and fold filters over the frames of a timelapse,
/// in increasing time order (frames that failed are simply absent: a
/// missing frame is a longer gap). Returns the filtered frames in the same
/// order; check each with [`GcpSet::check`] for its status (a frame can end
/// up with too few GCPs).
pub fn filter_timelapse(
    frames: &[GcpSet],
    cfg: &TimelapseConfig,
) -> Result<(Vec<GcpSet>, TimelapseStats)> {
    let mut out: Vec<GcpSet> = frames.to_vec();
    let mut stats = TimelapseStats::default();
    if out.is_empty() {
        return Ok((out, stats));
    }
    if cfg.temporal_filter {
        let t0 = out[0].time;
        let times: Vec<f64> = out
            .iter()
            .map(|f| (f.time - t0).num_microseconds().unwrap_or(i64::MAX) as f64 * 1e-6)
            .collect();
        let mut lists: Vec<Vec<TrackedGcp>> = out
            .iter_mut()
            .map(|f| std::mem::take(&mut f.gcps))
            .collect();
        let r = filter::temporal_filter(&times, &mut lists, &cfg.temporal);
        for (f, l) in out.iter_mut().zip(lists) {
            f.gcps = l;
        }
        stats.temporal = r?;
    }
    for f in &mut out {
        let iso = if cfg.spatial_filter {
            filter::spatial_filter(&mut f.gcps, &cfg.spatial)?
        } else {
            0
        };
        stats.isolated.push(iso);
        let folds = if cfg.fold_filter {
            reject_folds(&mut f.gcps)?
        } else {
            0
        };
        stats.folds.push(folds);
    }
    Ok((out, stats))
}

#[cfg(test)]
mod tests {
    use super::grid::tests::camera;
    use super::*;
    use crate::camera::{OrientationMode, Pointing};
    use crate::earth::{Enu, Geodetic, haversine_m};
    use crate::matcher::Match;
    use crate::raycast::{ground_to_pixel, pixel_to_ground};

    const W: u32 = 1064;
    const H: u32 = 708;

    /// The photo's camera: the render's, turned by a few tenths of a degree
    /// (the residual pointing error the pixel model absorbs).
    fn photo_camera(render: &Camera, earth: &EarthModel, lat: f64, lon: f64) -> Camera {
        let g = Geodetic::from_degrees(lat, lon, 420_000.0);
        let enu = Enu::at(g.lat_rad, g.lon_rad);
        let p = Pointing::from_degrees(40.4, 30.3, 0.2, OrientationMode::North);
        Camera::place(
            render.intrinsics,
            earth,
            render.position_ecef_m,
            (enu.north + enu.east) * 5_400.0,
            &p,
        )
    }

    /// Matches photo ↔ render of the two cameras: ±0.5 px noise, 6 % gross
    /// outliers the matcher's RANSAC flagged, 2 % it did not.
    fn synthetic_matches(
        photo: &Camera,
        render: &Camera,
        earth: &EarthModel,
        seed: u64,
    ) -> MatchSet {
        let r = crate::testing::uniform_f64(5 * 400, seed);
        let mut matches = Vec::new();
        for i in 0..400 {
            let (px, py) = (r[5 * i] * f64::from(W), r[5 * i + 1] * f64::from(H));
            let Some(g) = pixel_to_ground(photo, earth, None, px, py) else {
                continue;
            };
            let Some((rx, ry)) = ground_to_pixel(render, earth, None, g) else {
                continue;
            };
            let (mut rx, mut ry) = (rx + r[5 * i + 2] - 0.5, ry + r[5 * i + 3] - 0.5);
            let k = r[5 * i + 4];
            let gross = k < 0.08;
            if gross {
                rx += 40.0 + 100.0 * k;
                ry -= 25.0;
            }
            matches.push(Match {
                photo_xy: (px, py),
                render_xy: (rx, ry),
                score: 0.8,
                inlier: !(gross && k < 0.06),
            });
        }
        MatchSet {
            inlier_count: matches.iter().filter(|m| m.inlier).count(),
            matches,
            ..MatchSet::default()
        }
    }

    fn t(s: i64) -> DateTime<Utc> {
        DateTime::from_timestamp(1_500_000_000 + s, 0).unwrap_or_default()
    }

    /// Photo pixel error of each GCP: its ground point seen by the photo's
    /// own (true) camera vs its pixel.
    fn pixel_errors(set: &GcpSet, photo: &Camera, earth: &EarthModel) -> Vec<f64> {
        let mut e: Vec<f64> = set
            .gcps
            .iter()
            .filter(|g| g.enabled)
            .map(|g| {
                let ground = Geodetic::from_degrees(g.gcp.lat_deg, g.gcp.lon_deg, 0.0);
                let (x, y) = ground_to_pixel(photo, earth, None, ground).unwrap();
                (x - g.gcp.pixel).hypot(y - g.gcp.line)
            })
            .collect();
        e.sort_by(f64::total_cmp);
        e
    }

    #[test]
    fn frame_gcps_are_where_the_photo_looks() {
        let earth = EarthModel::PAPER_SPHERE;
        let render = camera(W, H, 45.0, 10.0, 30.0, 40.0);
        let photo = photo_camera(&render, &earth, 45.0, 10.0);
        let ms = synthetic_matches(&photo, &render, &earth, 1);
        let set = frame_gcps(
            &ms,
            W,
            H,
            t(0),
            &render,
            &earth,
            None,
            &GcpConfig::default(),
        )
        .unwrap();
        // The 2 % outliers the matcher missed were clipped by the model, and
        // nearly all good matches were used.
        let (mut good, mut good_used) = (0, 0);
        for (m, u) in ms.matches.iter().zip(&set.match_used) {
            let g = pixel_to_ground(&photo, &earth, None, m.photo_xy.0, m.photo_xy.1).unwrap();
            let (tx, ty) = ground_to_pixel(&render, &earth, None, g).unwrap();
            let gross = (m.render_xy.0 - tx).hypot(m.render_xy.1 - ty) > 10.0;
            assert!(!(gross && *u), "gross outlier {m:?} used");
            if !gross && m.inlier {
                good += 1;
                good_used += usize::from(*u);
            }
        }
        assert!(
            good_used * 100 >= good * 97,
            "{good_used} of {good} good matches used"
        );
        assert!(set.grid.kept > 900, "{:?}", set.grid);
        let e = pixel_errors(&set, &photo, &earth);
        let (med, p95) = (e[e.len() / 2], e[e.len() * 95 / 100]);
        eprintln!(
            "{} GCPs, photo px error median {med:.3} p95 {p95:.3} max {:.3}; {:?}",
            e.len(),
            e[e.len() - 1],
            set.model.stats
        );
        // ±0.5 px match noise averaged over ~300 matches by 6 coefficients.
        assert!(med < 0.1 && p95 < 0.2, "median {med} p95 {p95} px");
        assert!(set.rejected(Rejection::Fold).is_empty());
        // The .points file: LOO residuals are small and the file reads back.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.points");
        set.write_points(&path, 0.0).unwrap();
        let back = read_points(&path).unwrap();
        assert_eq!(back.rows.len(), set.gcps.len());
        let mut res: Vec<f64> = back.rows.iter().map(|r| r.residual).collect();
        res.sort_by(f64::total_cmp);
        assert!(
            res[res.len() / 2] > 0.0 && res[res.len() / 2] < 0.5,
            "LOO median {}",
            res[res.len() / 2]
        );
        let csv = dir.path().join("f_matches.csv");
        matches_csv::write_matches_csv(&csv, &ms.matches, Some(&set.model), Some(&set.match_used))
            .unwrap();
        assert_eq!(
            std::fs::read_to_string(&csv).unwrap().lines().count(),
            ms.matches.len() + 1
        );
    }

    #[test]
    fn bad_frames_are_clear_errors() {
        let earth = EarthModel::PAPER_SPHERE;
        let render = camera(W, H, 45.0, 10.0, 30.0, 40.0);
        let cfg = GcpConfig::default();
        let empty = MatchSet {
            note: Some("no keypoints in the render".into()),
            ..MatchSet::default()
        };
        let e = frame_gcps(&empty, W, H, t(0), &render, &earth, None, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("0 matches") && e.contains("no keypoints"), "{e}");
        // Matches along one photo row: collinear.
        let line = MatchSet {
            matches: (0..50)
                .map(|i| Match {
                    photo_xy: (20.0 * i as f64 + 5.0, 300.0),
                    render_xy: (20.0 * i as f64 + 7.0, 301.0),
                    score: 0.5,
                    inlier: true,
                })
                .collect(),
            ..MatchSet::default()
        };
        let e = frame_gcps(&line, W, H, t(0), &render, &earth, None, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("collinear"), "{e}");
        let few = MatchSet {
            matches: line.matches[..5].to_vec(),
            ..MatchSet::default()
        };
        let e = frame_gcps(&few, W, H, t(0), &render, &earth, None, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("only 5 of 5") && e.contains("at least 9"), "{e}");
        // Matches in a 30 px patch: the grid keeps fewer than 6 GCPs.
        let r = crate::testing::uniform_f64(200, 3);
        let patch = MatchSet {
            matches: (0..100)
                .map(|i| {
                    let p = (500.0 + 30.0 * r[2 * i], 300.0 + 30.0 * r[2 * i + 1]);
                    Match {
                        photo_xy: p,
                        render_xy: (p.0 + 1.0, p.1 - 2.0),
                        score: 0.5,
                        inlier: true,
                    }
                })
                .collect(),
            ..MatchSet::default()
        };
        let tight = GcpConfig {
            grid: GridConfig {
                support_margin_px: 0.0,
                ..GridConfig::default()
            },
            ..cfg.clone()
        };
        let e = frame_gcps(&patch, W, H, t(0), &render, &earth, None, &tight)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("only ") && e.contains("GCPs left (need at least 6)"),
            "{e}"
        );
    }

    #[test]
    fn configs_read_partially_and_name_unknown_keys() {
        let c: GcpConfig = serde_json::from_str(
            r#"{"grid": {"n_cols": 10, "max_view_angle_deg": 60}, "min_gcps": 8}"#,
        )
        .unwrap();
        assert_eq!((c.grid.n_cols, c.grid.n_rows, c.min_gcps), (10, 27, 8));
        assert_eq!(c.model, ModelConfig::default());
        let e = serde_json::from_str::<GcpConfig>(r#"{"grid": {"spacing": 3}}"#).unwrap_err();
        assert!(e.to_string().contains("spacing"), "{e}");
        let t: TimelapseConfig =
            serde_json::from_str(r#"{"temporal": {"impute": true, "max_gap_s": 30}}"#).unwrap();
        assert!(t.temporal.impute && t.temporal.max_gap_s == 30.0 && t.spatial_filter);
    }

    /// A timelapse of 12 frames 2 s apart along the orbit, frame 6 missing;
    /// one GCP of frame 4 corrupted by 30 km: the temporal filter rejects it
    /// and little else.
    #[test]
    fn timelapse_filter_rejects_a_corrupted_track_point() {
        let earth = EarthModel::PAPER_SPHERE;
        let cfg = GcpConfig::default();
        let mut frames = Vec::new();
        for k in 0..12i64 {
            if k == 6 {
                continue;
            }
            // North-east, 0.045° lat and 0.064° lon (~7 km) per 2 s step.
            let (lat, lon) = (45.0 + 0.045 * k as f64, 10.0 + 0.064 * k as f64);
            let render = camera(W, H, lat, lon, 30.0, 40.0);
            let photo = photo_camera(&render, &earth, lat, lon);
            let ms = synthetic_matches(&photo, &render, &earth, 10 + k as u64);
            frames.push(frame_gcps(&ms, W, H, t(2 * k), &render, &earth, None, &cfg).unwrap());
        }
        let victim = frames[4].gcps[300].track;
        frames[4].gcps[300].gcp.lat_deg += 0.27;
        let (out, stats) = filter_timelapse(&frames, &TimelapseConfig::default()).unwrap();
        eprintln!("{stats:?}");
        assert_eq!(out.len(), 11);
        assert_eq!(out[4].rejected(Rejection::TemporalOutlier), vec![victim]);
        let total: usize = out
            .iter()
            .map(|f| f.rejected(Rejection::TemporalOutlier).len())
            .sum();
        assert_eq!(total, 1, "{stats:?}");
        for f in &out {
            f.check(MIN_GCPS).unwrap();
        }
        // The tracks' ground points moved with the camera (~7 km per 2 s step).
        let a = out[0].gcps.iter().find(|g| g.track == victim).unwrap().gcp;
        let b = out[10].gcps.iter().find(|g| g.track == victim).unwrap().gcp;
        let d_km = haversine_m(
            a.lat_deg.to_radians(),
            a.lon_deg.to_radians(),
            b.lat_deg.to_radians(),
            b.lon_deg.to_radians(),
        ) / 1e3;
        assert!(d_km > 60.0 && d_km < 100.0, "{d_km} km");
    }
}
