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

/// Record `status` for a frame (missing frames keep their `missing` state).
pub fn record(status: &mut StatusFile, frame: &Frame, s: FrameStatus) {
    status.frames.insert(frame.id.to_string(), s);
}

/// Mark every frame without a photo as missing.
pub fn mark_missing(status: &mut StatusFile, frames: &[Frame]) {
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
        );
    }
}

/// Synthetic timelapse (paper §2.4): one render per frame at the frame's own
/// time and the timelapse orientation (`sim/<id>_sim.png`, 8-bit sRGB grey,
/// photo size), and the ISS ground track at the frame times (`track.csv`).
/// Frames whose render is newer than their photo, `orientation.json` and
/// `clock.json` are skipped unless `force`.
pub fn simulate(
    ctx: &Context,
    frames: &[Frame],
    status: &mut StatusFile,
    force: bool,
    mut progress: impl FnMut(&Frame, &FrameStatus),
) -> Result<()> {
    let exp = &ctx.exp;
    let orient_path = exp.orientation_json();
    let o = Orientation::load(&orient_path)?;
    let clock = ClockOffset::load_or_zero(&exp.clock_json())?;
    let texture = ctx.texture()?;
    let mut track = Vec::new();
    for f in frames.iter().filter(|f| f.photo.is_some()) {
        if !status.usable(&f.id) && status.frames[&f.id.to_string()].stage == "discover" {
            continue;
        }
        let out = exp.sim_png(&f.id);
        let s = (|| -> Result<FrameStatus> {
            let g = ctx.geometry(f, clock)?;
            let sub = ctx.earth.to_geodetic(g.position_ecef_m);
            track.push(TrackPoint {
                time: g.time_utc,
                lat_rad: sub.lat_rad,
                lon_rad: sub.lon_rad,
                alt_m: sub.height_m,
                vel_ecef_m_s: g.velocity_ecef_m_s,
            });
            let clock_path = exp.clock_json();
            let mut all: Vec<&Path> = vec![g.photo.as_path(), &orient_path, &exp.config_path];
            if clock_path.exists() {
                all.push(&clock_path);
            }
            if !force && up_to_date(&out, &all) {
                return Ok(FrameStatus::ok("simulate").with("skipped", 1.0));
            }
            let cam = frame_camera(ctx, &g, &o);
            let r = render(&cam, &ctx.earth, &texture, None, &RenderOptions::default())?;
            if let Some(dir) = out.parent() {
                std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
            }
            r.write_png(&out, 8)?;
            let hit = r.latlon.hit_fraction();
            let mut st = FrameStatus::ok("simulate").with("earth_fraction", hit);
            if hit < 0.05 {
                st.state = FrameState::Rejected;
                st.reason = Some(format!(
                    "the render at the timelapse pointing sees {:.1}% Earth",
                    100.0 * hit
                ));
            }
            Ok(st)
        })()
        .unwrap_or_else(|e| FrameStatus::rejected("simulate", e.to_string()));
        progress(f, &s);
        record(status, f, s);
    }
    if !track.is_empty() {
        write_track_csv(&exp.track_csv(), &track)?;
    }
    Ok(())
}
