//! Pointing refinement beyond the search grid (issue 4, item 2): render the
//! synthetic view at the current estimate, match it to the photo with the
//! learned matcher, ray-cast the matched render pixels to the ground with the
//! render's camera, fit the physical camera ([`fit_camera`]: yaw, pitch, roll,
//! focal scale, k1) to the photo pixels of the same features, and repeat at
//! the new estimate until the angles move by less than
//! [`RefineOptions::stop_change_deg`].
//!
//! The ground points are exact for the render (the feature is where the
//! render's camera sees that part of the texture), so the fit is limited only
//! by the matcher's localisation, not by the estimate the render was made at;
//! a second round mostly removes the matcher's bias from viewing differences.
//!
//! Renders and matching run at a working size (long side
//! [`RefineOptions::render_long_side`]); photo pixels are scaled back to the
//! full size before the fit, so the report is in full-size photo pixels.

use image::RgbImage;

use crate::camera::Camera;
use crate::camera::fit::{CameraModel, FitOptions, FitReport, Observation, RobustLoss, fit_camera};
use crate::earth::EarthModel;
use crate::matcher::{Match, Matcher};
use crate::orientation::search::{Scene, search_size};
use crate::raycast::{Terrain, intersect};
use crate::render::{RenderOptions, render};
use crate::{Error, Result};

/// Settings of [`refine_pointing`]. Pixel thresholds are in working-size
/// pixels (the scale the matcher localises at).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RefineOptions {
    /// Long side of the render and of the photo given to the matcher, px.
    pub render_long_side: u32,
    /// Most render–match–fit rounds.
    pub max_rounds: usize,
    /// Stop when no angle moved by more than this in a round, degrees.
    pub stop_change_deg: f64,
    /// Fewest usable matches (ray hitting the Earth) to fit a round.
    pub min_matches: usize,
    /// Give every LightGlue match to the fit (its robust loss and outlier
    /// threshold reject the wrong ones) instead of only the matcher's RANSAC
    /// inliers: a homography cannot follow lens distortion, so with k1 ≠ 0
    /// it would drop the corner matches that determine k1.
    pub use_all_matches: bool,
    pub fit_roll: bool,
    pub fit_focal: bool,
    pub fit_k1: bool,
    pub loss: RobustLoss,
    /// Robust kernel scale, working px.
    pub robust_scale_px: f64,
    /// Final inlier threshold of each fit, working px.
    pub outlier_px: f64,
    /// Levenberg–Marquardt iterations per pass.
    pub max_iterations: usize,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            render_long_side: 1024,
            max_rounds: 4,
            stop_change_deg: 0.005,
            min_matches: 12,
            use_all_matches: true,
            fit_roll: true,
            fit_focal: true,
            fit_k1: false,
            loss: RobustLoss::Huber,
            robust_scale_px: 1.0,
            outlier_px: 2.5,
            max_iterations: 100,
        }
    }
}

/// One render–match–fit round.
#[derive(Clone, Debug, PartialEq)]
pub struct RefineRound {
    /// The estimate the render was made at.
    pub start: CameraModel,
    /// LightGlue matches, and the matcher's RANSAC inliers among them.
    pub matches: usize,
    pub matcher_inliers: usize,
    /// Observations given to the fit (matches whose render ray hits the Earth).
    pub observations: usize,
    /// Inliers of the camera fit.
    pub inliers: usize,
    /// Fit residuals over its inliers, full-size photo px.
    pub rms_px: f64,
    pub median_px: f64,
    pub p95_px: f64,
    /// The fitted model.
    pub model: CameraModel,
    /// Largest angle change from `start`, degrees.
    pub change_deg: f64,
}

/// The outcome of [`refine_pointing`].
#[derive(Clone, Debug, PartialEq)]
pub struct RefineReport {
    pub rounds: Vec<RefineRound>,
    /// The final model (that of the last round).
    pub model: CameraModel,
    /// The last round's fit (uncertainties, residuals, inlier flags).
    pub fit: FitReport,
    /// The last round moved the angles by less than `stop_change_deg`.
    pub converged: bool,
}

fn check(opts: &RefineOptions) -> Result<()> {
    if opts.render_long_side < crate::matcher::MIN_IMAGE_PX {
        return Err(Error::param(
            "render_long_side",
            format!(
                "{} px is below the matcher's minimum of {} px",
                opts.render_long_side,
                crate::matcher::MIN_IMAGE_PX
            ),
        ));
    }
    if opts.max_rounds == 0 {
        return Err(Error::param("max_rounds", "must be ≥ 1"));
    }
    if !(opts.stop_change_deg.is_finite() && opts.stop_change_deg >= 0.0) {
        return Err(Error::param(
            "stop_change_deg",
            format!("{} is not ≥ 0", opts.stop_change_deg),
        ));
    }
    Ok(())
}

/// Texels of the reference a matcher pixel should hold at most: renders
/// are blurred to the reference's texel, and the detector finds nothing
/// to match in a render upsampled far beyond it.
pub const MATCH_PX_PER_TEXEL: f64 = 2.5;
/// Smallest detector long side the scale rule picks, px.
pub const MIN_MATCH_LONG_SIDE: u32 = 512;

/// Photo pixels one reference texel of `texel_rad` (great-circle angle)
/// spans at the median slant range of the frame seen through `camera`
/// (rays over a 9×9 grid of the frame); `None` when no ray hits the Earth
/// or the texel is not positive.
pub fn texel_photo_px(camera: &Camera, earth: &EarthModel, texel_rad: f64) -> Option<f64> {
    let k = &camera.intrinsics;
    let mut ranges = Vec::new();
    for j in 0..9 {
        for i in 0..9 {
            let px = (i as f64 + 0.5) / 9.0 * k.width_px as f64;
            let py = (j as f64 + 0.5) / 9.0 * k.height_px as f64;
            let d = camera.ray_dir_ecef(px, py);
            if let Some(p) = intersect(earth, camera.position_ecef_m, d) {
                ranges.push((p - camera.position_ecef_m).length());
            }
        }
    }
    if ranges.is_empty() || !(texel_rad > 0.0) {
        return None;
    }
    ranges.sort_by(|a, b| a.total_cmp(b));
    let range = ranges[ranges.len() / 2];
    let (a, _) = earth.semi_axes_m();
    let texel_angle = texel_rad * a / range;
    let long_px = k.width_px.max(k.height_px) as f64;
    let fov = 2.0 * (0.5 * long_px / k.focal_px()).atan();
    Some(texel_angle / fov * long_px)
}

/// The detector long side for matching a photo against a render of a
/// reference with texels of `texel_rad` (great-circle angle) seen through
/// `camera`: the size at which one reference texel at the median slant
/// range of the frame ([`texel_photo_px`]) spans [`MATCH_PX_PER_TEXEL`]
/// pixels, within [[`MIN_MATCH_LONG_SIDE`], `max_long_side`] and never
/// above the image.
pub fn matching_long_side(
    camera: &Camera,
    earth: &EarthModel,
    texel_rad: f64,
    max_long_side: u32,
) -> u32 {
    let k = &camera.intrinsics;
    let long_px = k.width_px.max(k.height_px);
    let cap = max_long_side.min(long_px).max(crate::matcher::MIN_IMAGE_PX);
    let Some(texel_px) = texel_photo_px(camera, earth, texel_rad) else {
        return cap;
    };
    let want = (MATCH_PX_PER_TEXEL * long_px as f64 / texel_px).round();
    (want.max(MIN_MATCH_LONG_SIDE as f64) as u32).min(cap)
}

/// Observations for [`fit_camera`] from photo ↔ render matches: each match's
/// render pixel is ray-cast to the ground with the camera that made the
/// render (`terrain` when the render used it), and its photo pixel is scaled
/// by `photo_scale` (full-size px per matched-image px, x and y). Matches
/// whose ray misses the Earth (sky, beyond the limb) are skipped; with
/// `inliers_only` so are those the matcher did not flag as inliers.
pub fn ground_observations(
    render_camera: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    matches: &[Match],
    photo_scale: (f64, f64),
    inliers_only: bool,
) -> Vec<Observation> {
    matches
        .iter()
        .filter(|m| m.inlier || !inliers_only)
        .filter_map(|m| {
            let d = render_camera.ray_dir_ecef(m.render_xy.0, m.render_xy.1);
            let o = render_camera.position_ecef_m;
            let g = match terrain {
                Some(t) => t.first_hit(o, d).map(|h| h.ecef_m),
                None => intersect(earth, o, d),
            }?;
            Some(Observation {
                photo_px: (m.photo_xy.0 * photo_scale.0, m.photo_xy.1 * photo_scale.1),
                ground_ecef_m: g,
            })
        })
        .collect()
}

/// The render of `scene` through `cam` as an RGB image (grey, sRGB).
fn render_rgb(scene: &Scene<'_>, cam: &Camera) -> Result<RgbImage> {
    let r = render(
        cam,
        &scene.earth,
        scene.texture,
        None,
        &RenderOptions::default(),
    )?;
    Ok(image::DynamicImage::ImageLuma8(r.to_gray8()).to_rgb8())
}

/// Refine the camera of `photo` (full size; `scene.intrinsics` are resized
/// to it) from `start`; see the module documentation.
///
/// # Errors
/// - [`Error::NoData`] when a round has fewer than `min_matches` usable
///   matches (the count is in the message), or when the fit fails (see
///   [`fit_camera`]).
/// - [`Error::Parameter`] for invalid options, intrinsics or start model.
/// - Matcher and render errors.
pub fn refine_pointing(
    scene: &Scene<'_>,
    photo: &RgbImage,
    start: &CameraModel,
    matcher: &Matcher,
    opts: &RefineOptions,
) -> Result<RefineReport> {
    check(opts)?;
    let (w_full, h_full) = photo.dimensions();
    let nominal = scene.intrinsics.resized(w_full, h_full);
    nominal.validate()?;
    let (w, h) = search_size(w_full, h_full, opts.render_long_side);
    let k_work = nominal.resized(w, h);
    let photo_small = if (w, h) == (w_full, h_full) {
        photo.clone()
    } else {
        image::imageops::resize(photo, w, h, image::imageops::FilterType::Triangle)
    };
    let (sx, sy) = (w_full as f64 / w as f64, h_full as f64 / h as f64);
    let fit_opts = FitOptions {
        fit_roll: opts.fit_roll,
        fit_focal: opts.fit_focal,
        fit_k1: opts.fit_k1,
        fit_clock: false,
        loss: opts.loss,
        robust_scale_px: opts.robust_scale_px * sx,
        outlier_px: opts.outlier_px * sx,
        max_iterations: opts.max_iterations,
    };
    let (pos, vel) = (scene.position_ecef_m, scene.velocity_ecef_m_s);
    let state = move |_: usize, _: f64| Ok((pos, vel));

    let mut model = *start;
    let mut rounds = Vec::new();
    let mut last_fit = None;
    let mut converged = false;
    for round in 0..opts.max_rounds {
        let cam = model.camera(&k_work, &scene.earth, pos, vel);
        let rendered = render_rgb(scene, &cam)?;
        // Both images are already at the working size: the detector sees
        // them as they are (no second resampling).
        let set = matcher.match_images_at(&rendered, &photo_small, 0)?;
        let obs = ground_observations(
            &cam,
            &scene.earth,
            None,
            &set.matches,
            (sx, sy),
            !opts.use_all_matches,
        );
        if obs.len() < opts.min_matches.max(1) {
            let p = &model.pointing;
            return Err(Error::no_data(format!(
                "round {}: only {} usable matches ({} LightGlue matches, {} RANSAC inliers) between \
                 the photo and the render at yaw {:.3}° pitch {:.3}° roll {:.3}°; at least {} are needed{}",
                round + 1,
                obs.len(),
                set.matches.len(),
                set.inlier_count,
                p.yaw_rad.to_degrees(),
                p.pitch_rad.to_degrees(),
                p.roll_rad.to_degrees(),
                opts.min_matches.max(1),
                set.note.map(|n| format!(" ({n})")).unwrap_or_default()
            )));
        }
        let fit = fit_camera(&nominal, &scene.earth, &state, &[obs], &model, &fit_opts)?;
        let change_deg = fit.model.max_angle_change_deg(&model);
        rounds.push(RefineRound {
            start: model,
            matches: set.matches.len(),
            matcher_inliers: set.inlier_count,
            observations: fit.observation_count,
            inliers: fit.inlier_count,
            rms_px: fit.rms_px,
            median_px: fit.median_px,
            p95_px: fit.p95_px,
            model: fit.model,
            change_deg,
        });
        model = fit.model;
        last_fit = Some(fit);
        if change_deg < opts.stop_change_deg {
            converged = true;
            break;
        }
    }
    let fit = last_fit.ok_or_else(|| Error::no_data("no refinement round ran"))?;
    Ok(RefineReport {
        rounds,
        model,
        fit,
        converged,
    })
}

#[cfg(test)]
mod tests;
