//! Resources every stage needs, loaded once per run, and the geometry of a
//! frame (photo time, intrinsics, ISS state) derived from its EXIF.
//!
//! The night-lights reference is opened once, on first use
//! ([`Context::reference`]), and shared by every stage: each frame then
//! reads only the windows it sees ([`Reference::texture_for_camera`]), so
//! no stage decodes the whole texture again.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use chrono::{DateTime, Utc};
use glam::DVec3;

use super::layout::{Experiment, Frame};
use crate::camera::{Intrinsics, PhotoInfo, intrinsics_for_photo, read_photo_info};
use crate::earth::EarthModel;
use crate::orbit::Ephemeris;
use crate::texture::Reference;
use crate::{Error, Result};

/// The default night-lights reference, under the bundled `data/`: NASA
/// Black Marble (VIIRS) 4096×2048 (≈ 10 km texels), held whole. The
/// synthetic timelapses (`issgeo synth`, the demo) are rendered from it.
pub const DEFAULT_REFERENCE: &str = "textures/BlackMarble_VIIRS_4096x2048.jpg";

/// The finer bundled reference: the same Black Marble at 16384×8192
/// (≈ 2.4 km texels) as a JPEG-in-TIFF COG with overviews, read by window
/// (`data/textures/README.md`); give it as `[paths] texture`.
pub const FINE_REFERENCE: &str = "textures/BlackMarble_VIIRS_16384x8192.tif";

/// The repository's bundled `data/` folder (defaults for a checkout).
pub fn bundled_data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("data")
        .join(rel)
}

/// The repository's bundled `models/` folder.
pub fn bundled_models() -> PathBuf {
    crate::matcher::default_models_dir()
}

/// What the stages share.
pub struct Context {
    pub exp: Experiment,
    pub earth: EarthModel,
    pub ephemeris: Ephemeris,
    pub max_gap: chrono::Duration,
    /// The render reference (`[paths] texture`).
    pub texture_path: PathBuf,
    /// The opened references by path (the render's, and the refinement's
    /// when `[viirs] reference` names another file).
    references: Mutex<Vec<Arc<Reference>>>,
}

impl Context {
    /// Load the ephemeris and check the paths of an experiment. The
    /// reference is opened by the first stage that needs it
    /// ([`Context::reference`]).
    pub fn new(exp: Experiment) -> Result<Context> {
        let cfg = &exp.config;
        let earth = cfg.orbit.earth_model()?;
        let tle: Vec<PathBuf> = if cfg.orbit.tle.is_empty() {
            vec![bundled_data("tle")]
        } else {
            cfg.orbit.tle.iter().map(|p| exp.resolve(p)).collect()
        };
        // Only ISS sets: a TLE of another object would silently place the
        // camera on the wrong orbit.
        let ephemeris = Ephemeris::from_paths_with(
            &tle,
            &crate::orbit::LoadOptions {
                norad_id: Some(crate::orbit::ISS_NORAD_ID),
            },
        )?;
        let max_gap = crate::orbit::max_gap_from_days(cfg.orbit.max_gap_days)?;
        let texture_path = cfg
            .paths
            .texture
            .as_ref()
            .map(|p| exp.resolve(p))
            .unwrap_or_else(|| bundled_data(DEFAULT_REFERENCE));
        if !texture_path.is_file() {
            return Err(Error::io(
                &texture_path,
                std::io::Error::new(std::io::ErrorKind::NotFound, "texture not found"),
            ));
        }
        Ok(Context {
            exp,
            earth,
            ephemeris,
            max_gap,
            texture_path,
            references: Mutex::new(Vec::new()),
        })
    }

    /// The render reference (`[paths] texture`, read as `[reference]`
    /// says), opened on first use and shared by every stage.
    ///
    /// # Errors
    /// The file is not a reference (see [`Reference::open_with`]).
    pub fn reference(&self) -> Result<Arc<Reference>> {
        self.reference_at(&self.texture_path)
    }

    /// The reference of the VIIRS refinement: `[viirs] reference`, or the
    /// render's.
    pub fn viirs_reference(&self) -> Result<Arc<Reference>> {
        self.reference_at(&self.viirs_reference_path())
    }

    /// The file of [`Context::viirs_reference`].
    pub fn viirs_reference_path(&self) -> PathBuf {
        self.exp
            .config
            .viirs
            .reference
            .as_ref()
            .map(|p| self.exp.resolve(p))
            .unwrap_or_else(|| self.texture_path.clone())
    }

    /// The reference at `path`, opened once.
    fn reference_at(&self, path: &Path) -> Result<Arc<Reference>> {
        // A poisoned lock only means another thread panicked while opening:
        // the list itself is still consistent.
        let mut open = self
            .references
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(r) = open.iter().find(|r| r.path() == path) {
            return Ok(Arc::clone(r));
        }
        let cfg = &self.exp.config;
        let r = Arc::new(Reference::open_with(
            path,
            &cfg.reference.options(&cfg.limits),
        )?);
        open.push(Arc::clone(&r));
        Ok(r)
    }

    /// Identity of the texture for cache hashes: path and size.
    pub fn texture_id(&self) -> String {
        format!(
            "{}:{}",
            self.texture_path.display(),
            std::fs::metadata(&self.texture_path).map_or(0, |m| m.len())
        )
    }

    /// The models folder.
    pub fn models_dir(&self) -> PathBuf {
        self.exp
            .config
            .paths
            .models
            .as_ref()
            .map(|p| self.exp.resolve(p))
            .unwrap_or_else(bundled_models)
    }

    /// EXIF, intrinsics, time and ISS state of a frame. `clock_offset_s` is
    /// an estimated residual camera-clock offset added after the configured
    /// offsets.
    pub fn geometry(&self, frame: &Frame, clock_offset_s: f64) -> Result<FrameGeometry> {
        let photo = frame.photo.as_ref().ok_or_else(|| {
            Error::no_data(format!("frame {} has no photo in the raw folder", frame.id))
        })?;
        let info = read_photo_info(photo)?;
        let cam = &self.exp.config.camera;
        let mut k = intrinsics_for_photo(&info, cam.sensor_mm.map(|[w, h]| (w, h)))?;
        if let Some(f) = cam.focal_mm {
            k.focal_m = f / 1000.0;
        }
        k.k1 = cam.k1;
        k.validate()?;
        let t0 = self.exp.config.time_offset().apply(info.time_utc);
        let time_utc = t0 + chrono::Duration::nanoseconds((clock_offset_s * 1e9).round() as i64);
        let s = self.ephemeris.state_at(time_utc, self.max_gap)?;
        Ok(FrameGeometry {
            photo: photo.clone(),
            info,
            intrinsics: k,
            time_utc,
            position_ecef_m: s.pos_ecef_m,
            velocity_ecef_m_s: s.vel_ecef_m_s,
        })
    }

    /// ISS position and velocity (ECEF) at `t` + `dt_s`.
    pub fn state_at(&self, t: DateTime<Utc>, dt_s: f64) -> Result<(DVec3, DVec3)> {
        let t = t + chrono::Duration::nanoseconds((dt_s * 1e9).round() as i64);
        let s = self.ephemeris.state_at(t, self.max_gap)?;
        Ok((s.pos_ecef_m, s.vel_ecef_m_s))
    }
}

/// A frame's photo metadata and where the ISS was.
#[derive(Clone, Debug)]
pub struct FrameGeometry {
    pub photo: PathBuf,
    pub info: PhotoInfo,
    /// Nominal intrinsics (EXIF focal length, sensor table, configured k1).
    pub intrinsics: Intrinsics,
    /// EXIF time plus the configured and estimated offsets.
    pub time_utc: DateTime<Utc>,
    pub position_ecef_m: DVec3,
    pub velocity_ecef_m_s: DVec3,
}
