//! The orient stage: the camera pointing of every frame
//! (`orient/<id>.json`, and the timelapse summary `orientation.json`).
//!
//! With `[orientation] method = "blind"` (what `auto` means for an
//! `exp.toml` without a pointing or a search window) every frame is
//! oriented on its own:
//! 1. when the previous frame has a pointing and `[orientation] track`, its
//!    pointing (constant in the local N–E–U frame, the paper's model of a
//!    camera held still) is polished against the reference
//!    ([`blind::track`]); it is kept when the photo still fits the
//!    reference there about as well as the previous frame did;
//! 2. otherwise the frame is solved blind ([`blind::solve_with`]) and its
//!    best `[orientation] verify` hypotheses are each verified by one
//!    render → match → camera-fit round; the one with the most fit
//!    inliers wins, and with `[orientation] refine` its lens and pointing are
//!    refined by more rounds (`[refine]`).
//!
//! A frame that cannot be oriented (no usable lights, no hypothesis the
//! matcher confirms) is rejected with the reason, and the next frame is
//! solved blind. `search` and `fixed` keep the paper's single pointing for
//! the whole timelapse (`stages::orient`) and record it for every frame.

use std::path::Path;

use glam::DMat3;
use serde::{Deserialize, Serialize};

use super::config::OrientationMethod;
use super::context::{Context, FrameGeometry};
use super::layout::{Frame, FrameStatus, StatusFile};
use super::stages::{Orientation, load_photo_with, report, up_to_date};
use crate::camera::fit::CameraModel;
use crate::camera::{Camera, Intrinsics, OrientationMode, Pointing};
use crate::orientation::blind::{self, BlindOutcome, Hypothesis, Source, View};
use crate::orientation::refine::{RefineOptions, refine_pointing};
use crate::orientation::search::Scene;
use crate::{Error, Result};

/// How a frame's pointing was obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointingMethod {
    /// Solved from the photo alone and verified by the matcher.
    Blind,
    /// The previous frame's pointing, polished and confirmed.
    Tracked,
    /// The timelapse's pointing from the SSIM search.
    Search,
    /// The pointing given in `exp.toml`.
    Fixed,
}

/// One hypothesis as it was tried.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TriedHypothesis {
    pub source: Source,
    pub ncc: f64,
    pub significance: f64,
    /// Camera-fit inliers of its verification round (0: not verified or failed).
    pub inliers: usize,
    /// Why the verification failed, if it did.
    pub failure: Option<String>,
}

/// `orient/<id>.json`: the pointing of one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FramePointing {
    pub frame: String,
    pub method: PointingMethod,
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub mode: OrientationMode,
    /// Multiplies the nominal (EXIF) focal length.
    pub focal_scale: f64,
    pub k1: f64,
    /// The camera → ECEF rotation at the frame's time and position
    /// (column-major 3×3), the same as the angles give.
    pub rot_cam_to_ecef: [f64; 9],
    /// NCC of the photo and the reference at this pointing (the blind
    /// solver's fine resolution; what tracking compares with).
    pub ncc: f64,
    /// Camera-fit inliers and RMS (photo px) of the matcher verification
    /// (0 when the pointing was not verified by the matcher).
    pub inliers: usize,
    pub rms_px: f64,
    /// Light sources the blind solver found, and whether it used the limb.
    pub light_sources: usize,
    pub limb: bool,
    /// The hypotheses tried (blind frames).
    pub hypotheses: Vec<TriedHypothesis>,
}

impl FramePointing {
    pub fn pointing(&self) -> Pointing {
        Pointing::from_degrees(self.yaw_deg, self.pitch_deg, self.roll_deg, self.mode)
    }
    pub fn model(&self) -> CameraModel {
        CameraModel {
            pointing: self.pointing(),
            focal_scale: self.focal_scale,
            k1: self.k1,
        }
    }
    pub fn load(path: &Path) -> Result<FramePointing> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let p: FramePointing =
            serde_json::from_str(&text).map_err(|e| Error::decode(path, e.to_string()))?;
        for (k, v) in [
            ("yaw_deg", p.yaw_deg),
            ("pitch_deg", p.pitch_deg),
            ("roll_deg", p.roll_deg),
            ("focal_scale", p.focal_scale),
            ("k1", p.k1),
        ] {
            if !v.is_finite() {
                return Err(Error::decode(path, format!("{k} is not a number")));
            }
        }
        if !(p.focal_scale > 0.0) {
            return Err(Error::decode(path, "focal_scale must be > 0"));
        }
        Ok(p)
    }
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::param("orient record", e.to_string()))?;
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        crate::io::write_bytes_atomic(path, text.as_bytes())
    }
    /// The photo camera of frame `g` under this pointing.
    pub fn camera(&self, ctx: &Context, g: &FrameGeometry) -> Camera {
        self.model().camera(
            &g.intrinsics,
            &ctx.earth,
            g.position_ecef_m,
            g.velocity_ecef_m_s,
        )
    }
}

/// The frame's record, when the orient stage wrote one.
pub fn load_frame_pointing(ctx: &Context, frame: &Frame) -> Result<Option<FramePointing>> {
    let p = ctx.exp.frame_pointing_json(&frame.id);
    if p.exists() {
        FramePointing::load(&p).map(Some)
    } else {
        Ok(None)
    }
}

fn record_of(
    frame: &Frame,
    method: PointingMethod,
    model: &CameraModel,
    cam: &Camera,
) -> FramePointing {
    let p = &model.pointing;
    FramePointing {
        frame: frame.id.to_string(),
        method,
        yaw_deg: p.yaw_rad.to_degrees(),
        pitch_deg: p.pitch_rad.to_degrees(),
        roll_deg: p.roll_rad.to_degrees(),
        mode: p.mode,
        focal_scale: model.focal_scale,
        k1: model.k1,
        rot_cam_to_ecef: cam.rot_cam_to_ecef.to_cols_array(),
        ncc: 0.0,
        inliers: 0,
        rms_px: 0.0,
        light_sources: 0,
        limb: false,
        hypotheses: Vec::new(),
    }
}

/// The orient stage over `frames` (see the module docs). `progress` sees
/// every frame's status; returning false cancels.
pub fn orient_frames(
    ctx: &Context,
    frames: &[Frame],
    status: &mut StatusFile,
    force: bool,
    mut progress: impl FnMut(&Frame, &FrameStatus) -> bool,
) -> Result<()> {
    let cfg = &ctx.exp.config;
    match cfg.orientation_method() {
        OrientationMethod::Blind => orient_blind(ctx, frames, status, force, &mut progress),
        _ => {
            // The paper's single pointing, recorded for every frame.
            let o = match super::stages::orient(ctx, frames, force) {
                Ok((o, _)) => o,
                Err(e @ Error::Cancelled { .. }) => return Err(e),
                Err(e) => return reject_all(ctx, frames, status, &e, &mut progress),
            };
            let method = if cfg.orientation_method() == OrientationMethod::Fixed {
                PointingMethod::Fixed
            } else {
                PointingMethod::Search
            };
            for f in frames.iter().filter(|f| f.photo.is_some()) {
                if !status.usable_for(&f.id, "orient") {
                    continue;
                }
                let s = (|| -> Result<FrameStatus> {
                    let g = ctx.geometry(f, 0.0)?;
                    let model = CameraModel {
                        pointing: o.pointing(),
                        focal_scale: o.focal_scale,
                        k1: o.k1,
                    };
                    let cam = model.camera(
                        &g.intrinsics,
                        &ctx.earth,
                        g.position_ecef_m,
                        g.velocity_ecef_m_s,
                    );
                    let mut rec = record_of(f, method, &model, &cam);
                    rec.inliers = o.matches;
                    rec.rms_px = o.rms_px;
                    let path = ctx.exp.frame_pointing_json(&f.id);
                    if force || FramePointing::load(&path).ok().as_ref() != Some(&rec) {
                        rec.save(&path)?;
                        Ok(FrameStatus::ok("orient"))
                    } else {
                        // Unchanged: the later stages' records of this
                        // frame stay (a rerun redoes nothing).
                        Ok(FrameStatus::ok("orient").with("skipped", 1.0))
                    }
                })()
                .unwrap_or_else(|e| FrameStatus::rejected("orient", e.to_string()));
                report(status, f, s, &mut progress, "orient")?;
            }
            Ok(())
        }
    }
}

/// No pointing for the timelapse (`search`/`fixed`: every frame shares
/// it): each frame the orient stage would have recorded is rejected with
/// the reason, and its stale `orient/<id>.json` (and `orientation.json`)
/// removed; the run goes on to report them.
fn reject_all(
    ctx: &Context,
    frames: &[Frame],
    status: &mut StatusFile,
    e: &Error,
    progress: &mut impl FnMut(&Frame, &FrameStatus) -> bool,
) -> Result<()> {
    let why = format!("no pointing for the timelapse: {e}");
    // A summary of an earlier run would claim a pointing.
    let summary = ctx.exp.orientation_json();
    if summary.exists() {
        std::fs::remove_file(&summary).map_err(|e| Error::io(&summary, e))?;
    }
    for f in frames.iter().filter(|f| f.photo.is_some()) {
        if !status.usable_for(&f.id, "orient") {
            continue;
        }
        let out = ctx.exp.frame_pointing_json(&f.id);
        if out.exists() {
            std::fs::remove_file(&out).map_err(|e| Error::io(&out, e))?;
        }
        report(
            status,
            f,
            FrameStatus::rejected("orient", why.clone()),
            progress,
            "orient",
        )?;
    }
    Ok(())
}

/// What the blind orientation of one frame found.
struct Oriented {
    record: FramePointing,
}

fn orient_blind(
    ctx: &Context,
    frames: &[Frame],
    status: &mut StatusFile,
    force: bool,
    progress: &mut impl FnMut(&Frame, &FrameStatus) -> bool,
) -> Result<()> {
    let exp = &ctx.exp;
    let reference = ctx.reference()?;
    let mut matcher: Option<crate::matcher::Matcher> = None;
    let mut prev: Option<(FramePointing, std::path::PathBuf)> = None;
    let mut first_done: Option<FramePointing> = None;
    for f in frames.iter().filter(|f| f.photo.is_some()) {
        if !status.usable_for(&f.id, "orient") {
            continue;
        }
        let out = exp.frame_pointing_json(&f.id);
        let photo_path = f.photo.clone().unwrap_or_default();
        let mut inputs: Vec<&Path> = vec![photo_path.as_path(), &exp.config_path];
        if let Some((_, p)) = &prev {
            inputs.push(p.as_path());
        }
        if !force && up_to_date(&out, &inputs) && status.done_at(&f.id, "orient") {
            if let Ok(rec) = FramePointing::load(&out) {
                first_done.get_or_insert_with(|| rec.clone());
                prev = Some((rec, out.clone()));
                let s = FrameStatus::ok("orient").with("skipped", 1.0);
                report(status, f, s, progress, "orient")?;
                continue;
            }
        }
        let result = orient_one(
            ctx,
            f,
            &reference,
            &mut matcher,
            prev.as_ref().map(|p| &p.0),
        );
        let s = match result {
            Ok(o) => {
                o.record.save(&out)?;
                let r = &o.record;
                let s = FrameStatus::ok("orient")
                    .with("orient_ncc", r.ncc)
                    .with("orient_inliers", r.inliers as f64)
                    .with("light_sources", r.light_sources as f64)
                    .with(
                        "orient_tracked",
                        if r.method == PointingMethod::Tracked {
                            1.0
                        } else {
                            0.0
                        },
                    );
                first_done.get_or_insert_with(|| r.clone());
                prev = Some((o.record, out.clone()));
                s
            }
            Err(e) => {
                // A frame without a pointing leaves no record behind (a
                // stale one would be rendered by the next stage).
                if out.exists() {
                    std::fs::remove_file(&out).map_err(|e| Error::io(&out, e))?;
                }
                FrameStatus::rejected("orient", e.to_string())
            }
        };
        report(status, f, s, progress, "orient")?;
    }
    // The timelapse summary, from the first oriented frame (the lens the
    // later stages start from).
    if let Some(r) = first_done {
        let o = Orientation {
            inputs_sha256: String::new(),
            frame: r.frame.clone(),
            yaw_deg: r.yaw_deg,
            pitch_deg: r.pitch_deg,
            roll_deg: r.roll_deg,
            mode: r.mode,
            focal_scale: r.focal_scale,
            k1: r.k1,
            ssim: 0.0,
            matches: r.inliers,
            rms_px: r.rms_px,
            evaluations: r.hypotheses.len(),
            method: format!("{:?}", r.method).to_lowercase(),
        };
        let path = exp.orientation_json();
        if Orientation::load(&path).ok().as_ref() != Some(&o) {
            o.save(&path)?;
        }
    } else if frames.iter().any(|f| f.photo.is_some()) {
        let path = exp.orientation_json();
        if path.exists() {
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
        }
    }
    Ok(())
}

/// Long side of the photo and render when screening hypotheses, px.
const SCREEN_LONG_SIDE: u32 = 640;
/// Outlier threshold of the screening fit, working px (at least).
const SCREEN_OUTLIER_PX: f64 = 4.0;
/// A hypothesis confirmed by this many times `min_inliers` ends the screening.
const CLEAR_CONFIRMATION: usize = 4;

/// Tracking holds when the polished prediction fits the reference at least
/// this fraction as well as the previous frame did.
const TRACK_NCC_RATIO: f64 = 0.6;
/// ... and moved by less than this from the prediction, radians.
const TRACK_MAX_MOVE_RAD: f64 = 0.035;

/// The blind search and the NCC checks sample the reference's coarse level
/// over the whole visible disc; each verification render reads the windows
/// its own camera needs, at the finest level they need.
fn orient_one(
    ctx: &Context,
    f: &Frame,
    reference: &crate::texture::Reference,
    matcher: &mut Option<crate::matcher::Matcher>,
    prev: Option<&FramePointing>,
) -> Result<Oriented> {
    let cfg = &ctx.exp.config;
    let texture = reference.coarse_global();
    let g = ctx.geometry(f, 0.0)?;
    let photo = load_photo_with(&g.photo, &cfg.limits)?;
    let mode = cfg.search.mode;

    // 1. Tracking from the previous frame.
    if let (true, Some(p)) = (cfg.orientation.track, prev) {
        let model = CameraModel {
            pointing: Pointing {
                mode,
                ..p.pointing()
            },
            ..p.model()
        };
        let k = model.intrinsics(&g.intrinsics);
        let view = View {
            intrinsics: k,
            earth: ctx.earth,
            position_ecef_m: g.position_ecef_m,
        };
        let cat = blind::catalogue(&view, texture, &cfg.blind)?;
        let predicted = model
            .camera(
                &g.intrinsics,
                &ctx.earth,
                g.position_ecef_m,
                g.velocity_ecef_m_s,
            )
            .rot_cam_to_ecef;
        let h = blind::track(&photo, &view, &cat, &cfg.blind, predicted)?;
        let moved = blind::rotation_angle_rad(&h.rot_cam_to_ecef, &predicted);
        if p.ncc > 0.0 && h.ncc >= TRACK_NCC_RATIO * p.ncc && moved < TRACK_MAX_MOVE_RAD {
            let pointing = pointing_of(ctx, &g, h.rot_cam_to_ecef, mode)?;
            let m = CameraModel { pointing, ..model };
            let cam = m.camera(
                &g.intrinsics,
                &ctx.earth,
                g.position_ecef_m,
                g.velocity_ecef_m_s,
            );
            let mut rec = record_of(f, PointingMethod::Tracked, &m, &cam);
            rec.ncc = h.ncc;
            rec.light_sources = p.light_sources;
            return Ok(Oriented { record: rec });
        }
    }

    // 2. Blind.
    let view = View {
        intrinsics: Intrinsics {
            k1: cfg.camera.k1,
            ..g.intrinsics
        },
        earth: ctx.earth,
        position_ecef_m: g.position_ecef_m,
    };
    let cat = blind::catalogue(&view, texture, &cfg.blind)?;
    let sol = blind::solve_with(&photo, &view, &cat, &cfg.blind)?;
    let hyps: Vec<Hypothesis> = match &sol.outcome {
        BlindOutcome::NoPointing(why) => {
            return Err(Error::no_data(format!("no pointing: {why}")));
        }
        BlindOutcome::Solved(h) => h.clone(),
    };
    if matcher.is_none() {
        *matcher = Some(super::stages::matcher(ctx)?);
    }
    let m = matcher
        .as_ref()
        .ok_or_else(|| Error::no_data("no matcher"))?;
    // A verification render from `start` reads the windows that camera
    // sees (the refinement's small moves stay within their margins; beyond
    // them the coarse level serves). Each round matches at the scale the reference supports there
    // (`matching_long_side`, the match stage's rule) and no larger than the
    // options ask: above it the render is a blur the detector finds nothing
    // in (measured: 228 inliers at 640 px, 2 matches at 1024 px on a
    // synthbench frame against the 4096 reference).
    let refine_from = |start: &CameraModel, opts: &RefineOptions| {
        let cam = start.camera(
            &view.intrinsics,
            &ctx.earth,
            g.position_ecef_m,
            g.velocity_ecef_m_s,
        );
        let texture = reference.texture_for_camera(&cam, &ctx.earth)?;
        let texel_rad = reference.render_texel_rad(&cam, &ctx.earth)?;
        let opts = RefineOptions {
            render_long_side: crate::orientation::refine::matching_long_side(
                &cam,
                &ctx.earth,
                texel_rad,
                opts.render_long_side,
            ),
            ..*opts
        };
        let scene = Scene {
            intrinsics: view.intrinsics,
            earth: ctx.earth,
            position_ecef_m: g.position_ecef_m,
            velocity_ecef_m_s: g.velocity_ecef_m_s,
            texture: &texture,
        };
        refine_pointing(&scene, &photo, start, m, &opts)
    };
    // Screening: one round at no more than 640 px (a wrong hypothesis
    // gives next to nothing at any size); the winner is refined at the
    // configured size below. The screening fits the rotation and a focal
    // scale with a looser outlier threshold: the point is to tell a right
    // hypothesis (many matches that one camera explains) from a wrong one
    // (a handful of chance matches). It does not fit k1: on a few dozen
    // matches against a coarse reference a free k1 drifts and drags the
    // pointing with it (measured on the hard synthetic scenes).
    let one_round = RefineOptions {
        max_rounds: 1,
        render_long_side: cfg.refine.render_long_side.min(SCREEN_LONG_SIDE),
        fit_focal: true,
        fit_k1: false,
        outlier_px: cfg.refine.outlier_px.max(SCREEN_OUTLIER_PX),
        ..cfg.refine
    };
    // Photo px per texel of the reference a render from `model` reads
    // (infinite when the frame sees no ground).
    let texel_px_of = |model: &CameraModel| -> Result<f64> {
        let cam = model.camera(
            &view.intrinsics,
            &ctx.earth,
            g.position_ecef_m,
            g.velocity_ecef_m_s,
        );
        let texel_rad = reference.render_texel_rad(&cam, &ctx.earth)?;
        Ok(
            crate::orientation::refine::texel_photo_px(&cam, &ctx.earth, texel_rad)
                .unwrap_or(f64::INFINITY),
        )
    };
    let nominal = |h: &Hypothesis| -> Result<CameraModel> {
        Ok(CameraModel {
            pointing: pointing_of(ctx, &g, h.rot_cam_to_ecef, mode)?,
            focal_scale: 1.0,
            k1: view.intrinsics.k1,
        })
    };
    let mut tried = Vec::new();
    // (inliers, model, rms, index of the hypothesis)
    let mut best: Option<(usize, CameraModel, f64, usize)> = None;
    for (i, h) in hyps.iter().take(cfg.orientation.verify).enumerate() {
        let start = nominal(h)?;
        let (inliers, failure) = match refine_from(&start, &one_round) {
            Ok(r) => {
                let n = r.fit.inlier_count;
                if best.is_none_or(|(b, _, _, _)| n > b) {
                    best = Some((n, r.model, r.fit.rms_px, i));
                }
                (n, None)
            }
            Err(e) => (0, Some(e.to_string())),
        };
        tried.push(TriedHypothesis {
            source: h.source,
            ncc: h.ncc,
            significance: h.significance,
            inliers,
            failure,
        });
        // A clear confirmation ends the screening.
        if inliers >= CLEAR_CONFIRMATION * cfg.orientation.min_inliers {
            break;
        }
    }
    let need = cfg.orientation.min_inliers;
    let (mut model, mut inliers, mut rms, mut chosen) = match best.filter(|b| b.0 >= need) {
        Some((n, model, rms, i)) => (model, n, rms, i),
        None if cfg.orientation.accept_significance > 0.0
            && hyps[0].significance >= cfg.orientation.accept_significance =>
        {
            // Unconfirmed, but far above everything else the search saw:
            // taken as it is (inliers 0); the match stage and QC decide.
            (nominal(&hyps[0])?, 0, 0.0, 0)
        }
        None => {
            let got = best.map_or(0, |b| b.0);
            let first_failure = tried
                .iter()
                .find_map(|t| t.failure.as_deref())
                .map(|f| format!("; first failure: {f}"))
                .unwrap_or_default();
            return Err(Error::no_data(format!(
                "no pointing: the best of {} hypotheses was confirmed by {got} camera-fit inliers, \
                 {need} needed ([orientation] min_inliers; {} light sources{}, best significance \
                 {:.1} < {:.1} = [orientation] accept_significance{first_failure})",
                tried.len(),
                sol.diagnostics.light_sources,
                if sol.diagnostics.limb_points.is_some() {
                    ", limb found"
                } else {
                    ""
                },
                hyps[0].significance,
                cfg.orientation.accept_significance,
            )));
        }
    };
    // A weak confirmation of a lower-ranked hypothesis does not overrule a
    // top hypothesis that stands far above the search (a handful of chance
    // matches can confirm a pose a few degrees off in roll; measured on the
    // hard synthetic scenes).
    if chosen != 0
        && inliers < cfg.orientation.strong_inliers
        && cfg.orientation.accept_significance > 0.0
        && hyps[0].significance >= cfg.orientation.accept_significance
    {
        (model, inliers, rms, chosen) = (nominal(&hyps[0])?, 0, 0.0, 0);
    }
    if inliers > 0 && cfg.orientation.refine && cfg.refine.max_rounds > 1 {
        // The screening's lens is not kept: the refinement starts from the
        // nominal k1 unless it fits k1 itself.
        let start = if cfg.refine.fit_k1 {
            model
        } else {
            CameraModel {
                k1: view.intrinsics.k1,
                ..model
            }
        };
        if let Ok(r) = refine_from(&start, &cfg.refine) {
            if r.fit.inlier_count >= inliers / 2 {
                model = r.model;
                rms = r.fit.rms_px;
                inliers = r.fit.inlier_count;
            }
        }
    }
    // A weak verification (a few dozen matches against a coarse reference)
    // confirms the hypothesis but does not measure it better than the blind
    // solver's NCC over every light of the frame: keep the blind rotation.
    // Nor does a fit against a reference whose texels are much coarser
    // than the photo's pixels ([orientation] fit_max_texel_px).
    if inliers > 0
        && (inliers < cfg.orientation.strong_inliers
            || texel_px_of(&model)? > cfg.orientation.fit_max_texel_px)
    {
        model = nominal(&hyps[chosen])?;
    }
    let cam = model.camera(
        &g.intrinsics,
        &ctx.earth,
        g.position_ecef_m,
        g.velocity_ecef_m_s,
    );
    // The NCC at the verified pointing, at the lens it was verified with:
    // the reference tracking compares the next frame with.
    let view_fit = View {
        intrinsics: model.intrinsics(&g.intrinsics),
        ..view
    };
    // The search's catalogue serves when the lens is still the nominal one.
    let cat_fit = if view_fit.intrinsics == view.intrinsics {
        None
    } else {
        Some(blind::catalogue(&view_fit, texture, &cfg.blind)?)
    };
    let ncc = blind::score(
        &photo,
        &view_fit,
        cat_fit.as_ref().unwrap_or(&cat),
        &cfg.blind,
        cam.rot_cam_to_ecef,
    )?;
    let mut rec = record_of(f, PointingMethod::Blind, &model, &cam);
    rec.ncc = ncc;
    rec.inliers = inliers;
    rec.rms_px = rms;
    rec.light_sources = sol.diagnostics.light_sources;
    rec.limb = sol.diagnostics.limb_points.is_some();
    rec.hypotheses = tried;
    Ok(Oriented { record: rec })
}

/// Yaw/pitch/roll of a camera → ECEF rotation at frame `g` (the N–E–U frame
/// at its sub-satellite point).
fn pointing_of(
    ctx: &Context,
    g: &FrameGeometry,
    r: DMat3,
    mode: OrientationMode,
) -> Result<Pointing> {
    let sub = ctx.earth.to_geodetic(g.position_ecef_m);
    crate::camera::pose::pointing_from_rotation(
        sub.lat_rad,
        sub.lon_rad,
        g.velocity_ecef_m_s,
        r,
        mode,
    )
}
