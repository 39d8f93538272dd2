//! The stages of an experiment. Each reads the configuration and the files
//! of the stages before it, writes its own files atomically, and returns a
//! status per frame; a frame that fails is marked and the others go on.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::context::{Context, FrameGeometry};
use super::layout::{Frame, FrameState, FrameStatus, StatusFile};
use crate::camera::{Camera, Intrinsics, Pointing};
use crate::orbit::track::{TrackPoint, write_track_csv};
use crate::render::{RenderOptions, render};
use crate::{Error, Result};

/// The camera model of a timelapse (`orientation.json`): the pointing, a
/// focal-length scale and radial distortion, with how they were found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Orientation {
    /// SHA-256 of everything that produced it (reused only when equal).
    pub inputs_sha256: String,
    /// The frame it was estimated on.
    pub frame: String,
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub mode: crate::camera::OrientationMode,
    /// Multiplies the nominal (EXIF) focal length.
    pub focal_scale: f64,
    pub k1: f64,
    /// SSIM of the search's best candidate and its match count.
    pub ssim: f64,
    pub matches: usize,
    /// Reprojection RMS of the least-squares refinement, photo px (0 when
    /// the refinement did not run).
    pub rms_px: f64,
    /// Renders scored by the search.
    pub evaluations: usize,
    /// How it was obtained: "search", "search+refine", "fixed".
    pub method: String,
}

impl Orientation {
    pub fn pointing(&self) -> Pointing {
        Pointing::from_degrees(self.yaw_deg, self.pitch_deg, self.roll_deg, self.mode)
    }
    /// The nominal intrinsics with this focal scale and k1.
    pub fn intrinsics(&self, nominal: &Intrinsics) -> Intrinsics {
        Intrinsics {
            focal_m: nominal.focal_m * self.focal_scale,
            k1: self.k1,
            ..*nominal
        }
    }
    pub fn load(path: &Path) -> Result<Orientation> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        serde_json::from_str(&text).map_err(|e| Error::decode(path, e.to_string()))
    }
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::param("orientation.json", e.to_string()))?;
        crate::io::write_bytes_atomic(path, text.as_bytes())
    }
}

/// The estimated camera-clock offset (`clock.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClockOffset {
    /// Added to every frame's time after the configured offsets, seconds.
    pub offset_s: f64,
    /// One-sigma uncertainty, seconds.
    pub sigma_s: f64,
    pub frames: usize,
    pub observations: usize,
}

impl ClockOffset {
    /// The file's offset, or 0 when there is no `clock.json`.
    pub fn load_or_zero(path: &Path) -> Result<f64> {
        match std::fs::read_to_string(path) {
            Ok(t) => serde_json::from_str::<ClockOffset>(&t)
                .map(|c| c.offset_s)
                .map_err(|e| Error::decode(path, e.to_string())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(0.0),
            Err(e) => Err(Error::io(path, e)),
        }
    }
}

/// The photo camera of a frame under a timelapse orientation.
pub fn frame_camera(ctx: &Context, g: &FrameGeometry, o: &Orientation) -> Camera {
    Camera::place(
        o.intrinsics(&g.intrinsics),
        &ctx.earth,
        g.position_ecef_m,
        g.velocity_ecef_m_s,
        &o.pointing(),
    )
}

/// True when `out` exists and is newer than every one of `inputs`.
pub fn up_to_date(out: &Path, inputs: &[&Path]) -> bool {
    let Ok(t_out) = std::fs::metadata(out).and_then(|m| m.modified()) else {
        return false;
    };
    inputs.iter().all(|i| {
        std::fs::metadata(i)
            .and_then(|m| m.modified())
            .is_ok_and(|t| t <= t_out)
    })
}

/// Record `status` for a frame. A status marked `skipped` (outputs up to
/// date) keeps the frame's earlier record, which holds its metrics.
pub fn record(status: &mut StatusFile, frame: &Frame, s: FrameStatus) -> Result<()> {
    if s.metrics.contains_key("skipped") && status.done_at(&frame.id, &s.stage) {
        return Ok(());
    }
    status.set(&frame.id, s)
}

/// Give a frame's status to the caller's `progress`, record it, and stop
/// the stage with [`Error::Cancelled`] when `progress` says so.
pub fn report(
    status: &mut StatusFile,
    frame: &Frame,
    s: FrameStatus,
    progress: &mut impl FnMut(&Frame, &FrameStatus) -> bool,
    stage: &str,
) -> Result<()> {
    let go_on = progress(frame, &s);
    record(status, frame, s)?;
    if go_on {
        Ok(())
    } else {
        Err(Error::cancelled(format!(
            "{stage} stopped after frame {}",
            frame.id
        )))
    }
}

/// Mark every frame without a photo as missing.
pub fn mark_missing(status: &mut StatusFile, frames: &[Frame]) -> Result<()> {
    for f in frames.iter().filter(|f| f.photo.is_none()) {
        record(
            status,
            f,
            FrameStatus {
                state: FrameState::Missing,
                stage: "discover".into(),
                reason: Some(format!("no photo for frame {} in the raw folder", f.id)),
                metrics: Default::default(),
            },
        )?;
    }
    Ok(())
}

/// Synthetic timelapse (paper §2.4): one render per frame at the frame's own
/// time and the timelapse orientation (`sim/<id>_sim.png`, 8-bit sRGB grey,
/// photo size); the ground track is [`write_track`].
/// Frames whose render is newer than their photo, `orientation.json` and
/// `clock.json` are skipped unless `force`.
pub fn simulate(
    ctx: &Context,
    frames: &[Frame],
    status: &mut StatusFile,
    force: bool,
    mut progress: impl FnMut(&Frame, &FrameStatus) -> bool,
) -> Result<()> {
    let exp = &ctx.exp;
    let todo: Vec<&Frame> = frames
        .iter()
        .filter(|f| f.photo.is_some() && status.usable_for(&f.id, "simulate"))
        .collect();
    if todo.is_empty() {
        // Every frame was rejected before (e.g. none could be oriented:
        // there may be no orientation.json at all). Nothing to render.
        return Ok(());
    }
    let orient_path = exp.orientation_json();
    let o = Orientation::load(&orient_path)?;
    let clock = ClockOffset::load_or_zero(&exp.clock_json())?;
    let reference = ctx.reference()?;
    for f in todo {
        let out = exp.sim_png(&f.id);
        let frame_orient = exp.frame_pointing_json(&f.id);
        let s = (|| -> Result<FrameStatus> {
            let g = ctx.geometry(f, clock)?;
            let clock_path = exp.clock_json();
            // The frame's own pointing (orient/<id>.json) when the orient
            // stage wrote one, else the timelapse's.
            let own = super::orient::load_frame_pointing(ctx, f)?;
            let orient_input: &Path = if own.is_some() {
                &frame_orient
            } else {
                &orient_path
            };
            let mut all: Vec<&Path> = vec![g.photo.as_path(), orient_input, &exp.config_path];
            if clock_path.exists() {
                all.push(&clock_path);
            }
            if !force
                && up_to_date(&out, &all)
                && exp.sim_camera_json(&f.id).exists()
                && status.done_at(&f.id, "simulate")
            {
                return Ok(FrameStatus::ok("simulate").with("skipped", 1.0));
            }
            let cam = match &own {
                Some(p) => p.camera(ctx, &g),
                None => frame_camera(ctx, &g, &o),
            };
            let texture = reference.texture_for_camera(&cam, &ctx.earth)?;
            let r = render(&cam, &ctx.earth, &texture, None, &RenderOptions::default())?;
            if let Some(dir) = out.parent() {
                std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
            }
            // The camera that made the render, for the match stage's ray
            // casting (written first: a render without it is redone).
            let mut rec = FrameCamera::of_render(&f.id.to_string(), g.time_utc, &cam, &o);
            if let Some(p) = &own {
                rec.yaw_deg = p.yaw_deg;
                rec.pitch_deg = p.pitch_deg;
                rec.roll_deg = p.roll_deg;
                rec.focal_scale = p.focal_scale;
            }
            rec.save(&exp.sim_camera_json(&f.id))?;
            r.write_png(&out, 8)?;
            let hit = r.latlon.hit_fraction();
            let mut st = FrameStatus::ok("simulate").with("earth_fraction", hit);
            if hit < 0.05 {
                st.state = FrameState::Rejected;
                st.reason = Some(format!(
                    "the render at the frame's pointing sees {:.1}% Earth",
                    100.0 * hit
                ));
            }
            Ok(st)
        })()
        .unwrap_or_else(|e| FrameStatus::rejected("simulate", e.to_string()));
        report(status, f, s, &mut progress, "simulate")?;
    }
    Ok(())
}

/// `track.csv`: the ISS ground track at the times of every frame with a
/// photo (`frames` should be the whole timelapse, so that shards of a run
/// write the same file). Frames whose time cannot be read are left out.
pub fn write_track(ctx: &Context, frames: &[Frame]) -> Result<()> {
    let clock = ClockOffset::load_or_zero(&ctx.exp.clock_json())?;
    let track: Vec<TrackPoint> = frames
        .iter()
        .filter(|f| f.photo.is_some())
        .filter_map(|f| ctx.geometry(f, clock).ok())
        .map(|g| {
            let sub = ctx.earth.to_geodetic(g.position_ecef_m);
            TrackPoint {
                time: g.time_utc,
                lat_rad: sub.lat_rad,
                lon_rad: sub.lon_rad,
                alt_m: sub.height_m,
                vel_ecef_m_s: g.velocity_ecef_m_s,
            }
        })
        .collect();
    if track.is_empty() {
        return Ok(());
    }
    write_track_csv(&ctx.exp.track_csv(), &track)
}

/// The matcher of an experiment (`[matcher]`, models from `[paths]`).
pub fn matcher(ctx: &Context) -> Result<crate::matcher::Matcher> {
    let m = &ctx.exp.config.matcher;
    let dir = ctx.models_dir();
    crate::matcher::Matcher::new(crate::matcher::MatcherConfig {
        long_side: m.long_side,
        max_keypoints: m.max_keypoints,
        match_threshold: m.match_threshold,
        ransac_px: m.ransac_px,
        detector_path: Some(dir.join(crate::matcher::DETECTOR_FILE)),
        matcher_path: Some(dir.join(crate::matcher::MATCHER_FILE)),
        ..Default::default()
    })
}

/// Grey [0, 1] image as RGB for the matcher.
pub fn gray_to_rgb(g: &crate::orientation::ssim::GrayF32) -> image::RgbImage {
    image::RgbImage::from_fn(g.width as u32, g.height as u32, |x, y| {
        let v = (g.data[y as usize * g.width + x as usize].clamp(0.0, 1.0) * 255.0).round() as u8;
        image::Rgb([v, v, v])
    })
}

/// Decode a photo as RGB, naming the file on failure.
pub fn load_photo(path: &Path) -> Result<image::RgbImage> {
    load_photo_with(path, &crate::Limits::default())
}

/// [`load_photo`] within `limits` (file size, declared pixel count: checked
/// before the pixels are decoded).
pub fn load_photo_with(path: &Path, limits: &crate::Limits) -> Result<image::RgbImage> {
    let bytes = limits.read_file(path)?;
    load_photo_bytes_with(&bytes, path, limits)
}

/// [`load_photo`] on a file already in memory; `name` is used in error
/// messages. [`crate::camera::verify_jpeg`] decodes under
/// [`crate::camera::exif::photo_decode_limits`] and the decode under the
/// default [`crate::Limits`]: a JPEG declaring more pixels than either
/// allows is `Error::Limits`, not an allocation.
pub fn load_photo_bytes(bytes: &[u8], name: &Path) -> Result<image::RgbImage> {
    load_photo_bytes_with(bytes, name, &crate::Limits::default())
}

/// [`load_photo_bytes`] within `limits`.
pub fn load_photo_bytes_with(
    bytes: &[u8],
    name: &Path,
    limits: &crate::Limits,
) -> Result<image::RgbImage> {
    crate::camera::verify_jpeg(bytes, name)?;
    crate::limits::decode_image(bytes, image::ImageFormat::Jpeg, name, limits).map(|i| i.to_rgb8())
}

/// SHA-256 over what the orientation depends on.
fn orientation_hash(ctx: &Context, photo_bytes: &[u8], g: &FrameGeometry) -> String {
    use sha2::{Digest, Sha256};
    let cfg = &ctx.exp.config;
    let mut h = Sha256::new();
    h.update(photo_bytes);
    for v in [g.position_ecef_m, g.velocity_ecef_m_s] {
        for c in v.to_array() {
            h.update(c.to_le_bytes());
        }
    }
    h.update(serde_json::to_vec(&g.intrinsics).unwrap_or_default());
    h.update(serde_json::to_vec(&ctx.earth).unwrap_or_default());
    h.update(ctx.texture_id().as_bytes());
    h.update(serde_json::to_vec(&cfg.search).unwrap_or_default());
    h.update(serde_json::to_vec(&cfg.orientation).unwrap_or_default());
    h.update(serde_json::to_vec(&cfg.refine).unwrap_or_default());
    h.update(serde_json::to_vec(&cfg.matcher).unwrap_or_default());
    h.update(ctx.models_dir().to_string_lossy().as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// The first frame of `frames` whose geometry (EXIF time, orbit) can be
/// worked out and whose photo can be read and decoded, with them: the
/// frame the timelapse is oriented on. A broken first photo does not stop
/// the timelapse; when no photo can be used, the error names the first
/// frame's problem.
fn first_usable_frame<'a>(
    ctx: &Context,
    frames: &'a [Frame],
) -> Result<(&'a Frame, FrameGeometry, Vec<u8>, image::RgbImage)> {
    let mut first_err: Option<Error> = None;
    for f in frames.iter().filter(|f| f.photo.is_some()) {
        let r = (|| -> Result<_> {
            let g = ctx.geometry(f, 0.0)?;
            let limits = &ctx.exp.config.limits;
            let bytes = limits.read_file(&g.photo)?;
            let photo = load_photo_bytes_with(&bytes, &g.photo, limits)?;
            Ok((g, bytes, photo))
        })();
        match r {
            Ok((g, bytes, photo)) => return Ok((f, g, bytes, photo)),
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
    }
    Err(match first_err {
        None => Error::no_data("the timelapse has no photo to orient on"),
        Some(e) => Error::no_data(format!(
            "no photo of the timelapse can be oriented on ({e})"
        )),
    })
}

/// Orientation of the timelapse (paper §2.3) on its first usable frame
/// (see [`first_usable_frame`]): the fixed pointing of `[refine]` if given,
/// else the coarse-to-fine search (SSIM + α·matches), then the
/// least-squares refinement on matched rays when `[refine] enabled`.
/// Cached in `orientation.json` with the hash of its inputs; reused when
/// the hash matches and `force` is false.
pub fn orient(ctx: &Context, frames: &[Frame], force: bool) -> Result<(Orientation, bool)> {
    let exp = &ctx.exp;
    let cfg = &exp.config;
    let (frame, g, bytes, photo) = first_usable_frame(ctx, frames)?;
    let hash = orientation_hash(ctx, &bytes, &g);
    let path = exp.orientation_json();
    if !force {
        if let Ok(o) = Orientation::load(&path) {
            if o.inputs_sha256 == hash {
                return Ok((o, true));
            }
        }
    }
    let mode = cfg.search.mode;
    let mut o = Orientation {
        inputs_sha256: hash,
        frame: frame.id.to_string(),
        yaw_deg: 0.0,
        pitch_deg: 0.0,
        roll_deg: 0.0,
        mode,
        focal_scale: 1.0,
        k1: cfg.camera.k1,
        ssim: 0.0,
        matches: 0,
        rms_px: 0.0,
        evaluations: 0,
        method: "fixed".into(),
    };
    let texture = orientation_texture(ctx, &g)?;
    let scene = crate::orientation::search::Scene {
        intrinsics: g.intrinsics,
        earth: ctx.earth,
        position_ecef_m: g.position_ecef_m,
        velocity_ecef_m_s: g.velocity_ecef_m_s,
        texture: &texture,
    };
    let matcher = matcher(ctx)?;
    if let Some(p) = cfg.fixed_pointing(mode) {
        o.yaw_deg = p.yaw_rad.to_degrees();
        o.pitch_deg = p.pitch_rad.to_degrees();
        o.roll_deg = p.roll_rad.to_degrees();
    } else {
        use crate::orientation::search;
        let (w, h) = search::search_size(
            g.intrinsics.width_px,
            g.intrinsics.height_px,
            cfg.search.render_long_side,
        );
        let gray = search::prepare_photo(
            &image::DynamicImage::ImageRgb8(photo.clone()).to_luma8(),
            w,
            h,
        );
        let small_rgb = gray_to_rgb(&gray);
        let count = |render: &crate::orientation::ssim::GrayF32| -> Result<usize> {
            Ok(matcher
                .match_images(&gray_to_rgb(render), &small_rgb)?
                .inlier_count)
        };
        let r = search::search(&scene, &gray, &cfg.search, Some(&count))?;
        o.yaw_deg = r.best.yaw_deg;
        o.pitch_deg = r.best.pitch_deg;
        o.roll_deg = r.best.roll_deg;
        o.ssim = r.best.ssim;
        o.matches = r.best.matches;
        o.evaluations = r.evaluations;
        o.method = "search".into();
    }
    if cfg.orientation.refine {
        let start = crate::camera::fit::CameraModel {
            pointing: o.pointing(),
            focal_scale: o.focal_scale,
            k1: o.k1,
        };
        match crate::orientation::refine::refine_pointing(
            &scene,
            &photo,
            &start,
            &matcher,
            &cfg.refine,
        ) {
            Ok(r) => {
                let p = r.model.pointing;
                o.yaw_deg = p.yaw_rad.to_degrees();
                o.pitch_deg = p.pitch_rad.to_degrees();
                o.roll_deg = p.roll_rad.to_degrees();
                o.focal_scale = r.model.focal_scale;
                o.k1 = r.model.k1;
                o.rms_px = r.fit.rms_px;
                o.matches = r.fit.inlier_count;
                o.method = format!("{}+refine", o.method);
            }
            Err(e) => {
                o.method = format!("{} (refinement failed: {e})", o.method);
            }
        }
    }
    o.save(&path)?;
    Ok((o, false))
}

/// The texture the orientation renders from: the reference over the whole
/// Earth disc visible from the frame's ISS position, at the footprint of a
/// nadir pixel of the finest orientation render (`[refine]
/// render_long_side`), within `[reference] max_window_texels`.
fn orientation_texture(ctx: &Context, g: &FrameGeometry) -> Result<crate::texture::Texture> {
    let reference = ctx.reference()?;
    let k = &g.intrinsics;
    let height_m = ctx.earth.to_geodetic(g.position_ecef_m).height_m.max(1.0);
    let long_px = f64::from(ctx.exp.config.refine.render_long_side.max(1));
    let long_sensor_m = k.sensor_width_m.max(k.sensor_height_m);
    let footprint_rad = height_m * long_sensor_m / k.focal_m / long_px / 6_371_000.0;
    let disc = crate::texture::visible_disc_bounds(&ctx.earth, g.position_ecef_m, 0.0);
    reference.texture_for_region(disc, footprint_rad)
}

/// A frame's fitted camera (`gcps/<id>_camera.json`): what the match stage
/// found, enough to rebuild the [`Camera`] (geolocation arrays, eval).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameCamera {
    pub frame: String,
    /// Frame time used (EXIF + offsets + estimated clock offset), RFC 3339.
    pub time_utc: chrono::DateTime<chrono::Utc>,
    pub position_ecef_m: [f64; 3],
    /// Columns x_cam, y_cam, z_cam in ECEF (column-major 3×3).
    pub rot_cam_to_ecef: [f64; 9],
    pub intrinsics: Intrinsics,
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub focal_scale: f64,
    /// Reprojection RMS / median of the inlier matches, photo px.
    pub rms_px: f64,
    pub median_px: f64,
    pub inliers: usize,
    pub observations: usize,
    /// 1-σ uncertainties of the fitted pointing from the fit's covariance
    /// (degrees; absent for a render's camera or a parameter not fitted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_yaw_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_pitch_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_roll_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_focal_scale: Option<f64>,
}

impl FrameCamera {
    /// The record of a render's camera (no fit statistics).
    pub fn of_render(
        id: &str,
        time_utc: chrono::DateTime<chrono::Utc>,
        cam: &Camera,
        o: &Orientation,
    ) -> FrameCamera {
        FrameCamera {
            frame: id.to_string(),
            time_utc,
            position_ecef_m: cam.position_ecef_m.to_array(),
            rot_cam_to_ecef: cam.rot_cam_to_ecef.to_cols_array(),
            intrinsics: cam.intrinsics,
            yaw_deg: o.yaw_deg,
            pitch_deg: o.pitch_deg,
            roll_deg: o.roll_deg,
            focal_scale: o.focal_scale,
            rms_px: 0.0,
            median_px: 0.0,
            inliers: 0,
            observations: 0,
            sigma_yaw_deg: None,
            sigma_pitch_deg: None,
            sigma_roll_deg: None,
            sigma_focal_scale: None,
        }
    }

    pub fn camera(&self) -> Camera {
        let p = self.position_ecef_m;
        Camera {
            intrinsics: self.intrinsics,
            position_ecef_m: glam::DVec3::new(p[0], p[1], p[2]),
            rot_cam_to_ecef: glam::DMat3::from_cols_array(&self.rot_cam_to_ecef),
        }
    }
    /// Read a camera record; a matrix that is not a rotation or a position
    /// that is not finite is an error naming the file (every stage that
    /// ray-casts, renders or exports through it would be wrong).
    pub fn load(path: &Path) -> Result<FrameCamera> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let c: FrameCamera =
            serde_json::from_str(&text).map_err(|e| Error::decode(path, e.to_string()))?;
        crate::camera::pose::check_rotation(
            glam::DMat3::from_cols_array(&c.rot_cam_to_ecef),
            "rot_cam_to_ecef",
        )
        .map_err(|e| Error::decode(path, e.to_string()))?;
        if !c.position_ecef_m.iter().all(|v| v.is_finite()) {
            return Err(Error::decode(path, "position_ecef_m is not finite"));
        }
        Ok(c)
    }
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::param("camera.json", e.to_string()))?;
        crate::io::write_bytes_atomic(path, text.as_bytes())
    }
}

fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// The files of one georeferencing of frame `f` into `dir`: the
/// rectified COG, GCP VRT and pixel mapping ([`crate::georef::write_outputs_with`])
/// with the frame's metadata tags ([`crate::export::gis::frame_tags`] of
/// `tag_status`; `which` = "first" or "second") and `[georef]
/// creation_options`, and the map product `<id>_map.tif` when `[georef]
/// crs`/`resolution_m` ask for one (a stale one is removed when not).
#[allow(clippy::too_many_arguments)]
pub(crate) fn write_georef_outputs(
    ctx: &Context,
    f: &Frame,
    dir: &Path,
    photo: &image::RgbImage,
    g: &crate::georef::Georef,
    gcps: &[crate::warp::Gcp],
    which: &str,
    tag_status: &FrameStatus,
) -> Result<()> {
    let cfg = &ctx.exp.config;
    let gc = &cfg.georef;
    let photo_path = f
        .photo
        .as_ref()
        .ok_or_else(|| Error::no_data(format!("frame {} has no photo", f.id)))?;
    let id = f.id.to_string();
    let cog = crate::georef::CogOptions {
        tags: crate::export::gis::frame_tags(ctx, f, which, tag_status),
        creation_options: gc.creation_options.clone(),
    };
    crate::georef::write_outputs_with(dir, &id, photo_path, g, gcps, &cog)?;
    let map = crate::georef::map_path(dir, &id);
    let spec = crate::georef::map::MapSpec::from_config(&gc.crs, gc.resolution_m)
        .map_err(|e| Error::param("georef.crs", e.to_string()))?;
    match spec {
        Some(spec) => {
            let opts = super::refine::georef_options(cfg);
            let product = crate::georef::map::warp_map(
                photo,
                g,
                &spec,
                opts.resampling,
                opts.max_err_px,
                &cfg.limits,
            )?;
            crate::georef::write_map_geotiff(&map, &product, &spec, &cog)?;
        }
        None => match std::fs::remove_file(&map) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(Error::io(&map, e)),
            _ => {}
        },
    }
    Ok(())
}

/// First georeferencing (paper §2.7) of every usable frame from its
/// `.points` file: the paper's checks, the native TPS warp on an EPSG:4326
/// grid at the photo's resolution, `geo/<id>_rect.tif` (RGB + alpha),
/// `geo/<id>.vrt` (the GCPs over the photo, for gdalwarp / QGIS),
/// `geo/<id>_pixel_mapping.csv`, a comparison PNG every
/// `georef.compare_every` frames, and, when the frame has a fitted camera
/// and `georef.geoloc`, the geolocation arrays `geo/<id>_geoloc.{tif,vrt}`
/// (`gdalwarp -geoloc`).
pub fn georef(
    ctx: &Context,
    frames: &[Frame],
    status: &mut StatusFile,
    force: bool,
    mut progress: impl FnMut(&Frame, &FrameStatus) -> bool,
) -> Result<()> {
    let exp = &ctx.exp;
    let gc = &exp.config.georef;
    let opts = super::refine::georef_options(&exp.config);
    let dir = exp.geo_dir();
    create_dir(&dir)?;
    let reference = ctx.reference()?;
    for (index, f) in frames.iter().enumerate() {
        let Some(photo_path) = f.photo.as_ref() else {
            continue;
        };
        if !status.usable_for(&f.id, "georef") {
            continue;
        }
        let points = exp.points(&f.id);
        let s = (|| -> Result<FrameStatus> {
            if !points.exists() {
                return Ok(FrameStatus::rejected(
                    "georef",
                    format!(
                        "no GCPs: {} is missing (run `issgeo match`)",
                        points.display()
                    ),
                ));
            }
            let out = exp.rect_tif(&f.id);
            if !force
                && up_to_date(&out, &[photo_path, &points, &exp.config_path])
                && status.done_at(&f.id, "georef")
            {
                return Ok(FrameStatus::ok("georef").with("skipped", 1.0));
            }
            let pf = crate::gcp::read_points(&points)?;
            let gcps = pf.enabled_gcps();
            // Before the checks (quadratic in the count): name the file.
            exp.config
                .limits
                .check_gcps(&points.display().to_string(), gcps.len())?;
            if let Err(e) = crate::georef::check_gcps(&gcps, &opts.checks) {
                return Ok(FrameStatus::rejected(
                    "georef",
                    format!("{}: {e} ({})", e.status(), points.display()),
                )
                .with("gcps", gcps.len() as f64));
            }
            let photo = load_photo_with(photo_path, &ctx.exp.config.limits)?;
            let g = crate::georef::georeference(&photo, &gcps, &opts)?;
            let id = f.id.to_string();
            // Quality: NCC of log-luminance against the night-lights
            // reference (before the files: their tags carry it).
            let (bounds, texel) = crate::texture::grid_region(&g.grid);
            let texture = reference.texture_for_region(bounds, texel)?;
            let reference = crate::eval::reference_on_grid(&texture, &g.grid);
            let ncc = crate::eval::reference_ncc(&g.rgba, &reference)
                .map(|r| r.ncc)
                .unwrap_or(f64::NAN);
            let metrics = [
                ("gcps", gcps.len() as f64),
                ("ncc_viirs", ncc),
                ("gsd_m", g.stats.gsd_m),
                ("width_px", g.grid.width as f64),
                ("height_px", g.grid.height as f64),
            ];
            let tag_status =
                crate::export::gis::status_for_tags(status.frames.get(&id), "georef", &metrics);
            write_georef_outputs(ctx, f, &dir, &photo, &g, &gcps, "first", &tag_status)?;
            if crate::georef::comparison_due(index, gc.compare_every) {
                let ov = crate::eval::overlay_png(&g.rgba, &reference);
                let ov_path = dir.join(format!("{id}_overlay.png"));
                crate::io::write_atomic(&ov_path, |tmp| {
                    ov.save_with_format(tmp, image::ImageFormat::Png)
                        .map_err(|e| Error::Io {
                            path: ov_path.clone(),
                            source: std::io::Error::other(e.to_string()),
                        })
                })?;
                crate::georef::write_comparison_png(
                    &dir.join(format!("{id}_compare.png")),
                    &photo,
                    &g,
                    &gcps,
                    720,
                )?;
            }
            let cam_path = exp.camera_json(&f.id);
            if gc.geoloc && cam_path.exists() {
                let cam = FrameCamera::load(&cam_path)?.camera();
                let arrays = crate::georef::dense::geolocation_arrays(
                    &cam,
                    &ctx.earth,
                    None,
                    gc.geoloc_step_px,
                    exp.config.gcp.max_view_angle_deg.to_radians(),
                )?;
                crate::georef::dense::write_geolocation(&dir, &id, photo_path, &arrays)?;
            }
            let mut s = FrameStatus::ok("georef");
            for (k, v) in metrics {
                s = s.with(k, v);
            }
            Ok(s)
        })()
        .unwrap_or_else(|e| FrameStatus::rejected("georef", e.to_string()));
        // Keep the match stage's metrics next to the georef ones.
        let mut s = s;
        if let Some(prev) = status.frames.get(&f.id.to_string()) {
            for (k, v) in &prev.metrics {
                s.metrics.entry(k.clone()).or_insert(*v);
            }
        }
        report(status, f, s, &mut progress, "georef")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::repo_data;

    #[test]
    fn load_photo_bytes_decodes_a_photo_and_refuses_a_huge_declared_size() {
        let path = repo_data("photos/ISS067-E-364481.JPG");
        let bytes = std::fs::read(&path).unwrap();
        let from_file = load_photo(&path).unwrap();
        let from_bytes = load_photo_bytes(&bytes, &path).unwrap();
        assert_eq!(from_file.dimensions(), from_bytes.dimensions());
        assert!(
            from_file == from_bytes,
            "same pixels from the file and the bytes"
        );
        // The frame header claims 60000×60000 px (10.8 GB of RGB).
        let huge = crate::camera::exif::jpeg_with_declared_size(&bytes, 60_000, 60_000);
        match load_photo_bytes(&huge, Path::new("huge.JPG")) {
            Err(e @ Error::Limits { .. }) => assert!(e.to_string().contains("huge.JPG"), "{e}"),
            other => panic!("expected Error::Limits, got {other:?}"),
        }
    }
}
