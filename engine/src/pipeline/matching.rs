//! The match stage: learned matches between every photo and its render,
//! the camera fitted to them per frame (and optionally one clock offset for
//! the whole timelapse), and the frame's GCPs as a QGIS `.points` file.
//!
//! Two ways to make GCPs (`[gcp] mode`):
//! - `camera` (default): the matched render pixels are ray-cast to ground
//!   points, the photo's camera (pointing, focal scale, k1) is fitted to
//!   them by least squares, and dense GCPs (~2,000, into the far field) are
//!   ray-cast through the fitted camera wherever nearby matches fit it well
//!   (`georef::dense`). Density is what keeps a TPS accurate on an oblique
//!   frame.
//! - `grid` (the paper's): a polynomial photo → render pixel model fitted
//!   to the matches, a fixed photo grid mapped through it and ray-cast with
//!   the render's camera (`gcp::frame_gcps`), then the temporal, spatial and
//!   fold filters across the timelapse (`gcp::filter_timelapse`).
//!
//! Either way the `.points` file carries leave-one-out residuals and
//! `<id>_matches.csv` the matches for diagnosis; `<id>_camera.json` records
//! the fitted camera. A frame that cannot give GCPs (0 matches, too few,
//! collinear, fit failure) is marked rejected with the reason, and the
//! others go on.

use std::path::Path;

use super::config::GcpMode;
use super::context::{Context, FrameGeometry};
use super::layout::{Frame, FrameState, FrameStatus, StatusFile};
use super::stages::{
    ClockOffset, FrameCamera, Orientation, load_photo_with, matcher, report, up_to_date,
};
use crate::camera::fit::{CameraModel, FitOptions, FitReport, Observation, fit_camera};
use crate::camera::{Camera, Intrinsics};
use crate::gcp::{GcpSet, TrackedGcp};
use crate::matcher::MatchSet;
use crate::{Error, Result};

/// A frame after matching.
struct Matched {
    frame: usize,
    /// Clock offset the frame's render was made with, seconds.
    clock_s: f64,
    g: FrameGeometry,
    render_cam: Camera,
    set: MatchSet,
    obs: Vec<Observation>,
}

/// Fewer matcher inliers than this make a frame low-confidence.
pub const LOW_CONFIDENCE_INLIERS: usize = 30;
/// A camera fit RMS above this (photo px) makes a frame low-confidence.
pub const LOW_CONFIDENCE_RMS_PX: f64 = 3.0;

fn model_of(o: &Orientation) -> CameraModel {
    CameraModel {
        pointing: o.pointing(),
        focal_scale: o.focal_scale,
        k1: o.k1,
    }
}

fn nominal(g: &FrameGeometry, o: &Orientation) -> Intrinsics {
    Intrinsics {
        k1: o.k1,
        ..g.intrinsics
    }
}

/// Match one frame to its render and turn the render pixels of the
/// matcher's inliers into ground points.
fn match_one(
    ctx: &Context,
    m: &crate::matcher::Matcher,
    f: &Frame,
) -> Result<(FrameGeometry, Camera, MatchSet, Vec<Observation>, f64)> {
    let exp = &ctx.exp;
    let sim = exp.sim_png(&f.id);
    let sim_cam = exp.sim_camera_json(&f.id);
    if !sim.exists() || !sim_cam.exists() {
        return Err(Error::no_data(format!(
            "no render {} or its camera (run `issgeo simulate`)",
            sim.display()
        )));
    }
    // The frame at the time its render was made (EXIF + offsets + the clock
    // offset known then): the render's camera is the one that ray-casts.
    let rec = FrameCamera::load(&sim_cam)?;
    let mut g = ctx.geometry(f, 0.0)?;
    let clock_s = (rec.time_utc - g.time_utc)
        .num_nanoseconds()
        .map_or(0.0, |n| n as f64 * 1e-9);
    let (p, v) = ctx.state_at(rec.time_utc, 0.0)?;
    g.time_utc = rec.time_utc;
    g.position_ecef_m = p;
    g.velocity_ecef_m_s = v;
    let render_cam = rec.camera();
    let photo = load_photo_with(&g.photo, &ctx.exp.config.limits)?;
    let sim_rgb = image::open(&sim)
        .map_err(|e| Error::decode(&sim, e.to_string()))?
        .to_rgb8();
    if sim_rgb.dimensions() != photo.dimensions() {
        return Err(Error::param(
            "render",
            format!(
                "{} is {}×{} px but the photo is {}×{} (rerun `issgeo simulate --force`)",
                sim.display(),
                sim_rgb.width(),
                sim_rgb.height(),
                photo.width(),
                photo.height()
            ),
        ));
    }
    // The scale at which this render holds detail (issue 14's rule: a
    // reference texel spans a few detector pixels), with the texel of the
    // finest level the render read.
    let texel_rad = ctx.reference()?.render_texel_rad(&render_cam, &ctx.earth)?;
    let long_side = crate::orientation::refine::matching_long_side(
        &render_cam,
        &ctx.earth,
        texel_rad,
        m.config().long_side,
    );
    let set = m.match_images_at(&sim_rgb, &photo, long_side)?;
    if set.matches.is_empty() {
        return Err(Error::no_data(format!(
            "0 matches between {} and its render{}",
            g.photo.display(),
            set.note
                .as_deref()
                .map(|n| format!(" ({n})"))
                .unwrap_or_default()
        )));
    }
    crate::gcp::matches_csv::write_matches_csv(&exp.matches_csv(&f.id), &set.matches, None, None)?;
    let obs = crate::orientation::refine::ground_observations(
        &render_cam,
        &ctx.earth,
        None,
        &set.matches,
        (1.0, 1.0),
        true,
    );
    Ok((g, render_cam, set, obs, clock_s))
}

/// Fit the frame's camera to its observations, seeded with `start`.
fn fit_frame(
    ctx: &Context,
    w: &Matched,
    o: &Orientation,
    start: &CameraModel,
    opts: &FitOptions,
) -> Result<FitReport> {
    let t = w.g.time_utc;
    let state = |_: usize, dt: f64| ctx.state_at(t, dt);
    fit_camera(
        &nominal(&w.g, o),
        &ctx.earth,
        &state,
        std::slice::from_ref(&w.obs),
        start,
        &FitOptions {
            fit_clock: false,
            ..*opts
        },
    )
}

fn frame_camera_record(id: &str, w: &Matched, fit: &FitReport) -> Result<FrameCamera> {
    let cam = fit
        .cameras
        .first()
        .copied()
        .ok_or_else(|| Error::no_data("the camera fit returned no camera"))?;
    let p = fit.model.pointing;
    Ok(FrameCamera {
        frame: id.to_string(),
        time_utc: w.g.time_utc,
        position_ecef_m: cam.position_ecef_m.to_array(),
        rot_cam_to_ecef: cam.rot_cam_to_ecef.to_cols_array(),
        intrinsics: cam.intrinsics,
        yaw_deg: p.yaw_rad.to_degrees(),
        pitch_deg: p.pitch_rad.to_degrees(),
        roll_deg: p.roll_rad.to_degrees(),
        focal_scale: fit.model.focal_scale,
        rms_px: fit.rms_px,
        median_px: fit.median_px,
        inliers: fit.inlier_count,
        observations: fit.observation_count,
        sigma_yaw_deg: Some(fit.sigmas.yaw_deg).filter(|v| v.is_finite() && *v > 0.0),
        sigma_pitch_deg: Some(fit.sigmas.pitch_deg).filter(|v| v.is_finite() && *v > 0.0),
        sigma_roll_deg: fit.sigmas.roll_deg.filter(|v| v.is_finite()),
        sigma_focal_scale: fit.sigmas.focal_scale.filter(|v| v.is_finite()),
    })
}

/// Dense GCPs through the fitted camera, as tracked GCPs (track = sample
/// index) so that the `.points` writer gives them leave-one-out residuals.
fn dense_frame_gcps(ctx: &Context, w: &Matched, fit: &FitReport) -> Result<Vec<TrackedGcp>> {
    let cam = fit
        .cameras
        .first()
        .ok_or_else(|| Error::no_data("the camera fit returned no camera"))?;
    let support: Vec<crate::georef::dense::SupportMatch> = w
        .obs
        .iter()
        .zip(&fit.inliers[0])
        .zip(&fit.residuals_px[0])
        .filter(|((_, ok), _)| **ok)
        .map(|((o, _), r)| crate::georef::dense::SupportMatch {
            photo_xy: o.photo_px,
            residual_px: *r,
        })
        .collect();
    let d = ctx.exp.config.gcp.dense_options();
    let dense = crate::georef::dense::dense_gcps(cam, &ctx.earth, None, &support, &d)?;
    Ok(dense
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| TrackedGcp {
            track: (i as u32, 0),
            gcp: p.gcp,
            enabled: p.enabled,
            reason: None,
            imputed: false,
        })
        .collect())
}

fn write_points(path: &Path, gcps: &[TrackedGcp], lambda: f64) -> Result<usize> {
    let enabled: Vec<_> = gcps.iter().filter(|g| g.enabled).map(|g| g.gcp).collect();
    crate::gcp::check_usable(&enabled, crate::gcp::MIN_GCPS)?;
    let rows = crate::gcp::loo::points_rows(gcps, lambda)?;
    crate::gcp::write_points(
        path,
        &crate::gcp::PointsFile {
            crs: None,
            extra_columns: Vec::new(),
            rows,
            merged: Vec::new(),
        },
    )?;
    Ok(enabled.len())
}

/// The match stage over the usable frames (see the module docs). When every
/// frame's `.points` is newer than its photo, render, `orientation.json` and
/// the configuration, nothing is redone unless `force`.
pub fn match_frames(
    ctx: &Context,
    frames: &[Frame],
    status: &mut StatusFile,
    force: bool,
    progress: impl FnMut(&Frame, &FrameStatus) -> bool,
) -> Result<()> {
    let estimate = ctx.exp.config.time.estimate_clock;
    match_frames_with(ctx, frames, status, force, estimate, progress)
}

/// [`match_frames`], estimating the clock offset (and writing
/// `clock.json`) only when `estimate_clock`; otherwise each frame is
/// fitted at the clock its render was made with.
pub fn match_frames_with(
    ctx: &Context,
    frames: &[Frame],
    status: &mut StatusFile,
    force: bool,
    estimate_clock: bool,
    mut progress: impl FnMut(&Frame, &FrameStatus) -> bool,
) -> Result<()> {
    let exp = &ctx.exp;
    let cfg = &exp.config;
    let todo: Vec<usize> = (0..frames.len())
        .filter(|&i| frames[i].photo.is_some() && status.usable_for(&frames[i].id, "match"))
        .collect();
    if todo.is_empty() {
        // Every frame was rejected before (e.g. none could be oriented:
        // there may be no orientation.json at all). Nothing to match.
        return Ok(());
    }
    let orient_path = exp.orientation_json();
    let o = Orientation::load(&orient_path)?;
    let clock_path = exp.clock_json();
    let fresh = |i: usize| {
        let f = &frames[i];
        let photo = f.photo.as_deref().unwrap_or(Path::new(""));
        let sim = exp.sim_png(&f.id);
        up_to_date(
            &exp.points(&f.id),
            &[photo, &sim, &orient_path, &exp.config_path],
        ) && status.done_at(&f.id, "match")
    };
    if !force && todo.iter().all(|&i| fresh(i)) {
        for &i in &todo {
            let s = status
                .frames
                .get(&frames[i].id.to_string())
                .cloned()
                .unwrap_or_else(|| FrameStatus::ok("match"))
                .with("skipped", 1.0);
            if !progress(&frames[i], &s) {
                return Err(Error::cancelled("match stopped"));
            }
        }
        return Ok(());
    }
    let gcps_dir = exp.root.join("gcps");
    std::fs::create_dir_all(&gcps_dir).map_err(|e| Error::io(&gcps_dir, e))?;
    let m = matcher(ctx)?;

    // Pass 1: matches and ground observations per frame.
    let mut work: Vec<Matched> = Vec::new();
    for &i in &todo {
        let f = &frames[i];
        match match_one(ctx, &m, f) {
            Ok((g, render_cam, set, obs, clock_s)) => work.push(Matched {
                frame: i,
                clock_s,
                g,
                render_cam,
                set,
                obs,
            }),
            Err(e) => {
                let s = FrameStatus::rejected("match", e.to_string());
                report(status, f, s, &mut progress, "match")?;
            }
        }
    }

    // One clock offset for the whole timelapse (optional).
    let fit_opts = cfg.fit;
    let mut start = model_of(&o);
    let mut extra_dt = 0.0;
    let mut clock_failed = false;
    if estimate_clock {
        // The clock fit shares one pointing between its frames: it uses the
        // frames whose own pointing (orient/<id>.json) is within 1° of the
        // first one's, i.e. the part of the timelapse the camera was held
        // still (all of it, unless the astronaut re-aimed it).
        let own: Vec<Option<CameraModel>> = work
            .iter()
            .map(|w| {
                super::orient::load_frame_pointing(ctx, &frames[w.frame])
                    .ok()
                    .flatten()
                    .map(|p| p.model())
            })
            .collect();
        let first = own.iter().flatten().next().copied();
        if let Some(m) = first {
            start = m;
        }
        let used: Vec<&Matched> = work
            .iter()
            .zip(&own)
            .filter(|(w, m)| {
                w.obs.len() >= 12
                    && match (m, first) {
                        (Some(m), Some(f)) => m.max_angle_change_deg(&f) <= 1.0,
                        _ => true,
                    }
            })
            .map(|(w, _)| w)
            .collect();
        if used.len() >= 2 {
            let obs: Vec<Vec<Observation>> = used.iter().map(|w| w.obs.clone()).collect();
            let times: Vec<_> = used.iter().map(|w| w.g.time_utc).collect();
            let state = |k: usize, dt: f64| ctx.state_at(times[k], dt);
            let rep = fit_camera(
                &nominal(&used[0].g, &o),
                &ctx.earth,
                &state,
                &obs,
                &start,
                &FitOptions {
                    fit_clock: true,
                    ..fit_opts
                },
            );
            match rep {
                Ok(rep) if rep.clock_offset_s.is_finite() => {
                    extra_dt = rep.clock_offset_s;
                    let c = ClockOffset {
                        offset_s: used[0].clock_s + rep.clock_offset_s,
                        sigma_s: rep.sigmas.clock_offset_s.unwrap_or(f64::NAN),
                        frames: used.len(),
                        observations: rep.observation_count,
                    };
                    let text = serde_json::to_string_pretty(&c)
                        .map_err(|e| Error::param("clock.json", e.to_string()))?;
                    crate::io::write_bytes_atomic(&clock_path, text.as_bytes())?;
                }
                // The clock offset is an estimate over the whole timelapse:
                // without it every frame is still fitted at the clock its
                // render was made with (no clock.json; each frame's status
                // says `clock_fit_failed`).
                Ok(_) | Err(_) => clock_failed = true,
            }
        }
    }

    // Pass 2: per-frame camera fit (seeded by the frame's own pointing when
    // the orient stage found one, else by the previous frame) and GCPs.
    let mut prev = start;
    let mut grid_sets: Vec<(usize, GcpSet, FrameStatus)> = Vec::new();
    for w in &work {
        let f = &frames[w.frame];
        let id = f.id.to_string();
        let mut s = FrameStatus::ok("match")
            .with("matches", w.set.matches.len() as f64)
            .with("inliers", w.set.inlier_count as f64);
        if clock_failed {
            s = s.with("clock_fit_failed", 1.0);
        }
        let reject = |s: FrameStatus, why: String| FrameStatus {
            state: FrameState::Rejected,
            reason: Some(why),
            ..s
        };
        let (pos, vel) = match ctx.state_at(w.g.time_utc, extra_dt) {
            Ok(pv) => pv,
            Err(e) => {
                let why =
                    format!("the ISS state at the estimated clock offset {extra_dt:+.3} s: {e}");
                report(status, f, reject(s, why), &mut progress, "match")?;
                continue;
            }
        };
        let shifted = Matched {
            g: FrameGeometry {
                position_ecef_m: pos,
                velocity_ecef_m_s: vel,
                time_utc: w.g.time_utc
                    + chrono::Duration::nanoseconds((extra_dt * 1e9).round() as i64),
                ..w.g.clone()
            },
            render_cam: w.render_cam,
            set: w.set.clone(),
            obs: w.obs.clone(),
            frame: w.frame,
            clock_s: w.clock_s,
        };
        let own = super::orient::load_frame_pointing(ctx, f)?;
        let seed = own.as_ref().map_or(prev, |p| p.model());
        let fit = fit_frame(ctx, &shifted, &o, &seed, &fit_opts);
        let fit = match fit {
            Ok(r) => {
                let saved = frame_camera_record(&id, &shifted, &r)
                    .and_then(|c| c.save(&exp.camera_json(&f.id)));
                if let Err(e) = saved {
                    report(status, f, reject(s, e.to_string()), &mut progress, "match")?;
                    continue;
                }
                s = s
                    .with("fit_rms_px", r.rms_px)
                    .with("fit_inliers", r.inlier_count as f64);
                if r.rms_px.is_finite() && r.rms_px < LOW_CONFIDENCE_RMS_PX {
                    prev = r.model;
                }
                Some(r)
            }
            Err(e) => {
                s = s.with("fit_failed", 1.0);
                if cfg.gcp.mode == GcpMode::Camera {
                    let s = FrameStatus {
                        state: FrameState::Rejected,
                        reason: Some(format!("camera fit: {e}")),
                        ..s
                    };
                    report(status, f, s, &mut progress, "match")?;
                    continue;
                }
                None
            }
        };
        if w.set.inlier_count < LOW_CONFIDENCE_INLIERS
            || fit
                .as_ref()
                .is_some_and(|r| r.rms_px >= LOW_CONFIDENCE_RMS_PX)
        {
            s.state = FrameState::LowConfidence;
            s.reason = Some(format!(
                "{} matcher inliers, camera fit RMS {:.2} px",
                w.set.inlier_count,
                fit.as_ref().map_or(f64::NAN, |r| r.rms_px)
            ));
        }
        match cfg.gcp.mode {
            GcpMode::Camera => {
                let res = fit
                    .as_ref()
                    .ok_or_else(|| Error::no_data("no camera fit"))
                    .and_then(|r| dense_frame_gcps(ctx, &shifted, r))
                    .and_then(|g| write_points(&exp.points(&f.id), &g, cfg.georef.lambda));
                let s = match res {
                    Ok(n) => s.with("gcps", n as f64),
                    Err(e) => FrameStatus {
                        state: FrameState::Rejected,
                        reason: Some(e.to_string()),
                        ..s
                    },
                };
                report(status, f, s, &mut progress, "match")?;
            }
            GcpMode::Grid => {
                let (pw, ph) = (w.g.intrinsics.width_px, w.g.intrinsics.height_px);
                match crate::gcp::frame_gcps(
                    &w.set,
                    pw,
                    ph,
                    w.g.time_utc,
                    &w.render_cam,
                    &ctx.earth,
                    None,
                    &cfg.gcp_grid,
                ) {
                    Ok(set) => grid_sets.push((w.frame, set, s)),
                    Err(e) => {
                        let s = FrameStatus {
                            state: FrameState::Rejected,
                            reason: Some(e.to_string()),
                            ..s
                        };
                        report(status, f, s, &mut progress, "match")?;
                    }
                }
            }
        }
    }
    if cfg.gcp.mode == GcpMode::Grid && !grid_sets.is_empty() {
        let sets: Vec<GcpSet> = grid_sets.iter().map(|(_, s, _)| s.clone()).collect();
        let filtered = match crate::gcp::filter_timelapse(&sets, &cfg.gcp_filter) {
            Ok((filtered, _stats)) => filtered,
            Err(e) => {
                // The filters judge every track across the timelapse: no
                // frame of it has filtered GCPs.
                for (frame, _, s) in grid_sets {
                    let s = FrameStatus {
                        state: FrameState::Rejected,
                        reason: Some(format!(
                            "GCP filters over the timelapse ([gcp_filter]): {e}"
                        )),
                        ..s
                    };
                    report(status, &frames[frame], s, &mut progress, "match")?;
                }
                return Ok(());
            }
        };
        for ((frame, _, s), set) in grid_sets.into_iter().zip(filtered) {
            let f = &frames[frame];
            let w = work.iter().find(|w| w.frame == frame);
            let csv = w.map_or(Ok(()), |w| {
                crate::gcp::matches_csv::write_matches_csv(
                    &exp.matches_csv(&f.id),
                    &w.set.matches,
                    Some(&set.model),
                    Some(&set.match_used),
                )
            });
            let s = match csv
                .and_then(|()| write_points(&exp.points(&f.id), &set.gcps, cfg.georef.lambda))
            {
                Ok(n) => s.with("gcps", n as f64),
                Err(e) => FrameStatus {
                    state: FrameState::Rejected,
                    reason: Some(e.to_string()),
                    ..s
                },
            };
            report(status, f, s, &mut progress, "match")?;
        }
    }
    Ok(())
}
