//! A synthetic timelapse with known truth.
//!
//! Every frame is the synthetic night view ([`crate::render::render`]) of a
//! camera placed at the ISS position of the frame's **true** time (from a
//! real ephemeris), pointed with a known yaw/pitch/roll (optionally drifting
//! linearly from frame to frame) and seen through a lens with radial
//! distortion `k1`. The render is then degraded like a photograph (Gaussian
//! blur in linear light, a gamma on the sRGB values, Gaussian noise, JPEG
//! compression) and written as `raw/<ID>.JPG` with an EXIF block whose time
//! is the camera clock's reading:
//!
//! ```text
//! exif_time = true_time − clock_offset_s      (rounded to the millisecond)
//! ```
//!
//! so a pipeline that estimates the clock offset should find
//! `+clock_offset_s` (true = EXIF + offset, [`crate::camera::TimeOffset`]'s
//! sign). `truth.json` next to `raw/` holds the specification and, per frame,
//! the true time, the EXIF time, the ISS ECEF position and velocity, the
//! camera rotation, the intrinsics and the pointing; [`FrameTruth::camera`]
//! rebuilds the exact camera that rendered the frame.
//!
//! Everything is deterministic for a given specification (noise from a
//! seeded splitmix64), and every file is written atomically.

use std::path::{Path, PathBuf};

use chrono::{DateTime, Utc};
use glam::{DMat3, DVec3};

use super::exif_writer::{ExifFields, encode_jpeg_with_exif, round_to_ms};
use super::hard::{BrownLens, HardScene, TrueCamera};
use crate::camera::{Camera, Intrinsics, OrientationMode, Pointing, sensor_size_m};
use crate::earth::EarthModel;
use crate::orbit::Ephemeris;
use crate::render::{RenderOptions, render, srgb_encode};
use crate::texture::Texture;
use crate::warp::Gcp;
use crate::{Error, Result};

/// The `format` string of `truth.json`.
pub const TRUTH_FORMAT: &str = "issgeo-truth-1";

/// How a clean render is turned into a "photograph".
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Degradation {
    /// Standard deviation of the Gaussian blur, pixels, applied to the
    /// linear luminance (optics, focus, motion). 0 = none.
    pub blur_sigma_px: f64,
    /// Exponent applied to the sRGB-encoded value in [0, 1] (tone curve);
    /// 1 = none, < 1 brightens the dark ground.
    pub gamma: f64,
    /// Standard deviation of additive Gaussian noise, 8-bit digital numbers.
    pub noise_sigma_dn: f64,
    /// JPEG quality, 1–100.
    pub jpeg_quality: u8,
}

impl Default for Degradation {
    fn default() -> Self {
        Degradation {
            blur_sigma_px: 0.8,
            gamma: 0.8,
            noise_sigma_dn: 3.0,
            jpeg_quality: 90,
        }
    }
}

impl Degradation {
    /// No degradation except the JPEG coding itself (quality 95).
    pub fn none() -> Self {
        Degradation {
            blur_sigma_px: 0.0,
            gamma: 1.0,
            noise_sigma_dn: 0.0,
            jpeg_quality: 95,
        }
    }

    fn validate(&self) -> Result<()> {
        if !(self.blur_sigma_px.is_finite() && (0.0..=50.0).contains(&self.blur_sigma_px)) {
            return Err(Error::param(
                "blur_sigma_px",
                format!("{} is not in [0, 50] px", self.blur_sigma_px),
            ));
        }
        if !(self.gamma.is_finite() && self.gamma > 0.0 && self.gamma <= 10.0) {
            return Err(Error::param(
                "gamma",
                format!("{} is not in (0, 10]", self.gamma),
            ));
        }
        if !(self.noise_sigma_dn.is_finite() && (0.0..=255.0).contains(&self.noise_sigma_dn)) {
            return Err(Error::param(
                "noise_sigma_dn",
                format!("{} is not in [0, 255]", self.noise_sigma_dn),
            ));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(Error::param(
                "jpeg_quality",
                format!("{} is not in 1–100", self.jpeg_quality),
            ));
        }
        Ok(())
    }
}

/// What to generate.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimelapseSpec {
    /// True UTC time of the first frame.
    pub start_utc: DateTime<Utc>,
    /// Number of frames (≥ 1).
    pub frames: usize,
    /// Time between frames, seconds (≥ 0).
    pub interval_s: f64,
    /// Image size, pixels.
    pub width_px: u32,
    pub height_px: u32,
    /// Focal length, millimetres (EXIF FocalLength).
    pub focal_mm: f64,
    /// EXIF Make and Model; the model must be in the sensor table
    /// ([`crate::camera::sensor_size_m`]), which gives the sensor size.
    pub make: String,
    pub model: String,
    /// Radial distortion of the lens ([`Intrinsics::k1`]).
    pub k1: f64,
    /// Pointing of the first frame.
    pub pointing: Pointing,
    /// Change of (yaw, pitch, roll) per frame, radians: frame `k` has
    /// `pointing + k · drift`.
    pub drift_rad_per_frame: [f64; 3],
    /// Camera clock error: the EXIF time is the true time minus this.
    pub clock_offset_s: f64,
    pub degradation: Degradation,
    /// Linear gain of the render ([`RenderOptions::exposure`]).
    pub exposure: f32,
    pub earth: EarthModel,
    /// Frame IDs are `<id_prefix><number, 6 digits>`, numbers from
    /// `first_number` on ("ISS999-E-000001").
    pub id_prefix: String,
    pub first_number: u32,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for TimelapseSpec {
    /// An oblique 28 mm view of Europe at night: 2017-09-10 01:14:26 UTC (the
    /// time of the real photo ISS053-E-13244, western Mediterranean, whose
    /// element set is bundled in `data/tle`), looking north-east over Italy
    /// and the Alps; 3 frames 1 s apart, 1424 × 948 px, k1 = −0.01, a camera
    /// clock 1.5 s behind, default degradations.
    fn default() -> Self {
        TimelapseSpec {
            start_utc: DateTime::from_timestamp(1_505_006_066, 0).unwrap_or_default(),
            frames: 3,
            interval_s: 1.0,
            width_px: 1424,
            height_px: 948,
            focal_mm: 28.0,
            make: "NIKON CORPORATION".into(),
            model: "NIKON D5".into(),
            k1: -0.01,
            pointing: Pointing::from_degrees(-40.0, 50.0, 0.0, OrientationMode::North),
            drift_rad_per_frame: [0.0, 0.02f64.to_radians(), 0.0],
            clock_offset_s: 1.5,
            degradation: Degradation::default(),
            exposure: 1.0,
            earth: EarthModel::Wgs84,
            id_prefix: "ISS999-E-".into(),
            first_number: 1,
            seed: 0x5EED,
        }
    }
}

impl TimelapseSpec {
    /// Check every field; the error names it.
    pub fn validate(&self) -> Result<()> {
        if self.frames == 0 || self.frames > 100_000 {
            return Err(Error::param(
                "frames",
                format!("{} is not in 1–100000", self.frames),
            ));
        }
        if !(self.interval_s.is_finite() && (0.0..=86_400.0).contains(&self.interval_s)) {
            return Err(Error::param(
                "interval_s",
                format!("{} is not in [0, 86400] s", self.interval_s),
            ));
        }
        if !(self.clock_offset_s.is_finite() && self.clock_offset_s.abs() <= 86_400.0) {
            return Err(Error::param(
                "clock_offset_s",
                format!("{} is not within ±1 day", self.clock_offset_s),
            ));
        }
        let angles = [
            self.pointing.yaw_rad,
            self.pointing.pitch_rad,
            self.pointing.roll_rad,
        ];
        if !angles
            .iter()
            .chain(&self.drift_rad_per_frame)
            .all(|a| a.is_finite())
        {
            return Err(Error::param(
                "pointing",
                "yaw, pitch, roll and their drift must be finite",
            ));
        }
        if self.id_prefix.is_empty() || self.id_prefix.contains(['/', '\\']) {
            return Err(Error::param(
                "id_prefix",
                format!(
                    "\"{}\" must be a non-empty file-name prefix",
                    self.id_prefix
                ),
            ));
        }
        self.degradation.validate()?;
        self.intrinsics()?.validate()
    }

    /// The camera intrinsics of every frame (sensor from the model's table).
    pub fn intrinsics(&self) -> Result<Intrinsics> {
        let (w, h) = sensor_size_m(Some(&self.make), &self.model).ok_or_else(|| {
            Error::param(
                "model",
                format!(
                    "no sensor size known for \"{}\" \"{}\"",
                    self.make, self.model
                ),
            )
        })?;
        // Long side of the sensor with the long side of the image.
        let (w, h) = if self.height_px > self.width_px {
            (w.min(h), w.max(h))
        } else {
            (w.max(h), w.min(h))
        };
        Ok(Intrinsics {
            width_px: self.width_px,
            height_px: self.height_px,
            focal_m: self.focal_mm / 1000.0,
            sensor_width_m: w,
            sensor_height_m: h,
            k1: self.k1,
        })
    }

    /// ID of frame `k` (0-based).
    pub fn frame_id(&self, k: usize) -> String {
        format!(
            "{}{:06}",
            self.id_prefix,
            self.first_number as u64 + k as u64
        )
    }

    /// True time of frame `k`: `start + k · interval`, to the nanosecond.
    pub fn frame_time(&self, k: usize) -> DateTime<Utc> {
        self.start_utc + seconds(k as f64 * self.interval_s)
    }

    /// Pointing of frame `k`.
    pub fn frame_pointing(&self, k: usize) -> Pointing {
        let [dy, dp, dr] = self.drift_rad_per_frame;
        let kf = k as f64;
        Pointing {
            yaw_rad: self.pointing.yaw_rad + kf * dy,
            pitch_rad: self.pointing.pitch_rad + kf * dp,
            roll_rad: self.pointing.roll_rad + kf * dr,
            mode: self.pointing.mode,
        }
    }
}

fn seconds(s: f64) -> chrono::Duration {
    chrono::Duration::nanoseconds((s * 1e9).round() as i64)
}

/// The truth of one frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameTruth {
    pub id: String,
    /// The photo, relative to the experiment directory ("raw/<ID>.JPG").
    pub file: String,
    /// True capture time: the instant the camera was placed at.
    pub time_utc: DateTime<Utc>,
    /// What the EXIF block says: `time_utc − clock_offset_s`, rounded to the ms.
    pub exif_time_utc: DateTime<Utc>,
    /// Epoch of the element set the ISS state came from.
    pub tle_epoch_utc: DateTime<Utc>,
    pub position_ecef_m: [f64; 3],
    /// Velocity relative to the rotating Earth.
    pub velocity_ecef_m_s: [f64; 3],
    /// The columns of [`Camera::rot_cam_to_ecef`]: the camera's x (right),
    /// y (up) and z (backwards) axes in ECEF.
    pub rot_cam_to_ecef_cols: [[f64; 3]; 3],
    pub intrinsics: Intrinsics,
    pub pointing: Pointing,
    /// Sub-satellite point and altitude on the spec's Earth model.
    pub subpoint_lat_deg: f64,
    pub subpoint_lon_deg: f64,
    pub alt_km: f64,
    /// Fraction of the pixels whose ray hits the Earth.
    pub earth_fraction: f64,
    /// The true lens when it is more than the pipeline's model (a hard
    /// scene: `k2` and a principal-point offset; its `k1` equals
    /// `intrinsics.k1`). Absent: the pinhole + `k1` of `intrinsics`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lens: Option<BrownLens>,
}

impl FrameTruth {
    /// The camera that rendered the frame, in the pipeline's model (exact
    /// unless [`FrameTruth::lens`] is given: then see
    /// [`FrameTruth::true_camera`]).
    pub fn camera(&self) -> Camera {
        let [x, y, z] = self.rot_cam_to_ecef_cols;
        Camera {
            intrinsics: self.intrinsics,
            position_ecef_m: DVec3::from_array(self.position_ecef_m),
            rot_cam_to_ecef: DMat3::from_cols(
                DVec3::from_array(x),
                DVec3::from_array(y),
                DVec3::from_array(z),
            ),
        }
    }

    /// The exact camera that rendered the frame, with the full lens.
    pub fn true_camera(&self) -> TrueCamera {
        TrueCamera::new(
            self.camera(),
            self.lens.unwrap_or(BrownLens {
                k1: self.intrinsics.k1,
                ..BrownLens::default()
            }),
        )
    }

    /// The ground point of a continuous pixel position through the true
    /// camera: [`crate::raycast::pixel_to_ground`] on the pipeline's model
    /// when there is no extra lens (bit for bit), the full lens otherwise.
    pub fn pixel_to_ground(
        &self,
        earth: &EarthModel,
        px: f64,
        py: f64,
    ) -> Option<crate::earth::Geodetic> {
        match self.lens {
            None => crate::raycast::pixel_to_ground(&self.camera(), earth, None, px, py),
            Some(_) => self.true_camera().pixel_to_ground(earth, px, py),
        }
    }
}

/// `truth.json`: the specification and every frame's truth.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Truth {
    /// [`TRUTH_FORMAT`].
    pub format: String,
    pub spec: TimelapseSpec,
    /// The night-lights texture the frames were rendered from.
    pub texture: PathBuf,
    pub frames: Vec<FrameTruth>,
    /// What a hard scene (`issgeo synth --scenes`) adds: its parameters,
    /// crop, time and per-frame facts. Absent for [`generate`]'s timelapses.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene: Option<Box<HardScene>>,
}

impl Truth {
    /// The frame with this ID.
    pub fn frame(&self, id: &str) -> Option<&FrameTruth> {
        self.frames.iter().find(|f| f.id == id)
    }
}

/// Read a `truth.json` written by [`generate`].
///
/// # Errors
/// [`Error::Io`]; [`Error::Decode`] naming the file (and the line) when it is
/// not valid JSON of this format, or a frame's intrinsics or camera are not
/// physical.
pub fn load_truth(path: &Path) -> Result<Truth> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let truth: Truth = serde_json::from_str(&text)
        .map_err(|e| Error::decode_at(path, format!("line {}", e.line()), e.to_string()))?;
    if truth.format != TRUTH_FORMAT {
        return Err(Error::decode_at(
            path,
            "format",
            format!("\"{}\" is not \"{TRUTH_FORMAT}\"", truth.format),
        ));
    }
    for f in &truth.frames {
        f.intrinsics
            .validate()
            .map_err(|e| Error::decode_at(path, format!("frame {}", f.id), e.to_string()))?;
        if let Some(lens) = f.lens {
            lens.validate(f.true_camera().corner_radius())
                .map_err(|e| Error::decode_at(path, format!("frame {}", f.id), e.to_string()))?;
        }
        let cam = f.camera();
        let r = cam.rot_cam_to_ecef;
        let orthonormal = (r.transpose() * r - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .all(|v| v.abs() < 1e-9);
        if !orthonormal || !cam.position_ecef_m.is_finite() {
            return Err(Error::decode_at(
                path,
                format!("frame {}", f.id),
                "the camera rotation is not orthonormal or the position is not finite",
            ));
        }
    }
    Ok(truth)
}

/// Generate the timelapse of `spec` into `out_dir` (`raw/<ID>.JPG` and
/// `truth.json`), rendering from `texture` with the ISS positions of
/// `ephemeris`. `texture_path` is only recorded in `truth.json`.
///
/// # Errors
/// An invalid spec ([`TimelapseSpec::validate`]), a frame time the
/// ephemeris does not cover ([`Error::NoData`]), a frame in which no ray
/// hits the Earth ([`Error::NoData`] naming the frame), and write errors.
pub fn generate(
    spec: &TimelapseSpec,
    ephemeris: &Ephemeris,
    texture: &Texture,
    out_dir: &Path,
) -> Result<Truth> {
    spec.validate()?;
    let intrinsics = spec.intrinsics()?;
    let opts = RenderOptions {
        exposure: spec.exposure,
    };
    let mut frames = Vec::with_capacity(spec.frames);
    for k in 0..spec.frames {
        let id = spec.frame_id(k);
        let time_utc = spec.frame_time(k);
        let state = ephemeris.state_at(time_utc, crate::orbit::default_max_gap())?;
        let pointing = spec.frame_pointing(k);
        let cam = Camera::place(
            intrinsics,
            &spec.earth,
            state.pos_ecef_m,
            state.vel_ecef_m_s,
            &pointing,
        );
        let r = render(&cam, &spec.earth, texture, None, &opts)?;
        let hits = r.latlon.lat_rad.iter().filter(|v| v.is_finite()).count();
        if hits == 0 {
            return Err(Error::no_data(format!(
                "frame {id} at {time_utc}: no ray hits the Earth (pointing {pointing:?})"
            )));
        }
        let seed = spec.seed ^ (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let img = degrade(&r.luminance, r.width, r.height, &spec.degradation, seed)?;
        let exif_time_utc = round_to_ms(time_utc - seconds(spec.clock_offset_s));
        let fields = ExifFields {
            make: spec.make.clone(),
            model: spec.model.clone(),
            time_utc: exif_time_utc,
            utc_offset_s: None,
            focal_mm: spec.focal_mm,
            width_px: spec.width_px,
            height_px: spec.height_px,
        };
        let bytes = encode_jpeg_with_exif(&img, spec.degradation.jpeg_quality, &fields)?;
        let file = format!("raw/{id}.JPG");
        crate::io::write_bytes_atomic(&out_dir.join(&file), &bytes)?;
        let sub = spec.earth.to_geodetic(state.pos_ecef_m);
        let rc = cam.rot_cam_to_ecef;
        frames.push(FrameTruth {
            id,
            file,
            time_utc,
            exif_time_utc,
            tle_epoch_utc: state.tle_epoch,
            position_ecef_m: state.pos_ecef_m.to_array(),
            velocity_ecef_m_s: state.vel_ecef_m_s.to_array(),
            rot_cam_to_ecef_cols: [
                rc.x_axis.to_array(),
                rc.y_axis.to_array(),
                rc.z_axis.to_array(),
            ],
            intrinsics,
            pointing,
            subpoint_lat_deg: sub.lat_deg(),
            subpoint_lon_deg: sub.lon_deg(),
            alt_km: sub.height_m / 1000.0,
            earth_fraction: hits as f64 / r.latlon.lat_rad.len() as f64,
            lens: None,
        });
    }
    let truth = Truth {
        format: TRUTH_FORMAT.into(),
        spec: spec.clone(),
        texture: texture.source().to_path_buf(),
        frames,
        scene: None,
    };
    let json = serde_json::to_vec_pretty(&truth)
        .map_err(|e| Error::param("truth.json", format!("serialisation failed: {e}")))?;
    crate::io::write_bytes_atomic(&out_dir.join("truth.json"), &json)?;
    Ok(truth)
}

/// Turn a linear-luminance render (`w × h`, row-major) into an 8-bit RGB
/// "photo" (three equal channels): blur, sRGB encoding, gamma, noise,
/// quantisation. The JPEG coding happens when the photo is written.
/// Deterministic for a `seed`.
pub fn degrade(
    luminance: &[f32],
    w: u32,
    h: u32,
    d: &Degradation,
    seed: u64,
) -> Result<image::RgbImage> {
    d.validate()?;
    let (wu, hu) = (w as usize, h as usize);
    if luminance.len() != wu * hu {
        return Err(Error::param(
            "luminance",
            format!("{} values for a {w}×{h} image", luminance.len()),
        ));
    }
    let blurred = gaussian_blur(luminance, wu, hu, d.blur_sigma_px);
    let mut state = seed;
    let mut out = image::RgbImage::new(w, h);
    for (px, &l) in out.pixels_mut().zip(&blurred) {
        let v = (srgb_encode(l) as f64).powf(d.gamma) * 255.0;
        let n = if d.noise_sigma_dn > 0.0 {
            d.noise_sigma_dn * gaussian(&mut state)
        } else {
            0.0
        };
        let q = (v + n).round().clamp(0.0, 255.0) as u8;
        px.0 = [q, q, q];
    }
    Ok(out)
}

/// A standard normal deviate (Box–Muller on two splitmix64 uniforms).
fn gaussian(state: &mut u64) -> f64 {
    let u1 = ((crate::testing::splitmix64(state) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = (crate::testing::splitmix64(state) >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Separable Gaussian blur (kernel truncated at 3σ, edges clamped).
fn gaussian_blur(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 || w == 0 || h == 0 {
        return src.to_vec();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    let mut tmp = vec![0f32; w * h];
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        for x in 0..w {
            tmp[y * w + x] = k
                .iter()
                .enumerate()
                .map(|(j, kv)| kv * row[clamp(x as isize + j as isize - r, w)])
                .sum();
        }
    }
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = k
                .iter()
                .enumerate()
                .map(|(j, kv)| kv * tmp[clamp(y as isize + j as isize - r, h) * w + x])
                .sum();
        }
    }
    out
}

/// Up to `n` exact GCPs of `camera`: uniformly random continuous pixel
/// positions (seeded) whose ray hits `earth`, with the ray-cast lon/lat.
/// Gives fewer than `n` only when the frame is almost all sky.
pub fn exact_gcps(camera: &Camera, earth: &EarthModel, n: usize, seed: u64) -> Vec<Gcp> {
    let (w, h) = (
        camera.intrinsics.width_px as f64,
        camera.intrinsics.height_px as f64,
    );
    let mut state = seed;
    let mut uniform =
        || (crate::testing::splitmix64(&mut state) >> 11) as f64 / (1u64 << 53) as f64;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n.saturating_mul(50) {
        if out.len() == n {
            break;
        }
        let (px, py) = (uniform() * w, uniform() * h);
        if let Some(g) = crate::raycast::pixel_to_ground(camera, earth, None, px, py) {
            out.push(Gcp {
                pixel: px,
                line: py,
                lon_deg: g.lon_deg(),
                lat_deg: g.lat_deg(),
            });
        }
    }
    out
}

/// Exact GCPs of `camera` on a regular `nx × ny` grid of pixel centres that
/// spans the whole frame (first and last rows and columns included), where
/// the ray hits `earth`: the best case of a grid-based GCP generator.
pub fn exact_gcps_grid(camera: &Camera, earth: &EarthModel, nx: u32, ny: u32) -> Vec<Gcp> {
    let (w, h) = (camera.intrinsics.width_px, camera.intrinsics.height_px);
    let at = |k: u32, n: u32, size: u32| {
        if n <= 1 {
            0.5 * size as f64
        } else {
            0.5 + k as f64 * (size as f64 - 1.0) / (n - 1) as f64
        }
    };
    let mut out = Vec::with_capacity((nx * ny) as usize);
    for j in 0..ny {
        for i in 0..nx {
            let (px, py) = (at(i, nx, w), at(j, ny, h));
            if let Some(g) = crate::raycast::pixel_to_ground(camera, earth, None, px, py) {
                out.push(Gcp {
                    pixel: px,
                    line: py,
                    lon_deg: g.lon_deg(),
                    lat_deg: g.lat_deg(),
                });
            }
        }
    }
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::camera::{intrinsics_for_photo, read_photo_info};
    use crate::raycast::{ground_to_pixel, pixel_to_ground};
    use crate::testing::repo_data;

    pub(crate) fn ephemeris() -> Ephemeris {
        Ephemeris::from_paths(&[repo_data("tle/iss_25544_quoted_near_photos.tle")]).unwrap()
    }

    /// The default spec's first camera, without rendering.
    pub(crate) fn default_camera(spec: &TimelapseSpec) -> Camera {
        let s = ephemeris()
            .state_at(spec.start_utc, crate::orbit::default_max_gap())
            .unwrap();
        Camera::place(
            spec.intrinsics().unwrap(),
            &spec.earth,
            s.pos_ecef_m,
            s.vel_ecef_m_s,
            &spec.pointing,
        )
    }

    #[test]
    fn three_frame_experiment_with_truth() {
        let tex = Texture::load(&repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg")).unwrap();
        let spec = TimelapseSpec {
            width_px: 480,
            height_px: 320,
            ..TimelapseSpec::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let truth = generate(&spec, &ephemeris(), &tex, dir.path()).unwrap();
        // JSON keeps f64 to within an ulp (serde_json's parser is not
        // correctly rounded in every case): compare the cameras to 1e-9.
        let loaded = load_truth(&dir.path().join("truth.json")).unwrap();
        assert_eq!(loaded.frames.len(), truth.frames.len());
        for (a, b) in loaded.frames.iter().zip(&truth.frames) {
            let (ca, cb) = (a.camera(), b.camera());
            assert!((ca.position_ecef_m - cb.position_ecef_m).length() < 1e-6);
            assert!(
                (ca.rot_cam_to_ecef - cb.rot_cam_to_ecef)
                    .to_cols_array()
                    .iter()
                    .all(|v| v.abs() < 1e-12)
            );
            assert!((a.intrinsics.sensor_height_m - b.intrinsics.sensor_height_m).abs() < 1e-15);
            assert_eq!(
                (a.id.as_str(), a.time_utc, a.exif_time_utc, a.pointing),
                (b.id.as_str(), b.time_utc, b.exif_time_utc, b.pointing)
            );
        }
        assert_eq!(loaded.spec, truth.spec);
        assert_eq!(truth.frames.len(), 3);
        for (k, f) in truth.frames.iter().enumerate() {
            eprintln!(
                "{}: subpoint {:.3}, {:.3}, {:.1} km, {:.0}% Earth",
                f.id,
                f.subpoint_lat_deg,
                f.subpoint_lon_deg,
                f.alt_km,
                100.0 * f.earth_fraction
            );
            assert_eq!(f.id, format!("ISS999-E-{:06}", k + 1));
            // The photo reads back with the EXIF time = true time − 1.5 s.
            let info = read_photo_info(&dir.path().join(&f.file)).unwrap();
            assert_eq!(info.time_utc, f.exif_time_utc);
            let lag_s = (f.time_utc - info.time_utc).num_microseconds().unwrap() as f64 * 1e-6;
            assert!((lag_s - 1.5).abs() <= 5e-4, "{lag_s} s");
            assert_eq!((info.width_px, info.height_px), (480, 320));
            let k_exif = intrinsics_for_photo(&info, None).unwrap();
            assert_eq!(
                k_exif,
                Intrinsics {
                    k1: 0.0,
                    ..f.intrinsics
                }
            );
            assert_eq!(f.intrinsics.k1, -0.01);
            assert!(
                f.earth_fraction > 0.8 && f.earth_fraction < 1.0,
                "{}",
                f.earth_fraction
            );
            assert!((395.0..430.0).contains(&f.alt_km), "{} km", f.alt_km);

            // The truth camera is the one that rendered: rebuild it from the
            // ephemeris and the pointing, and compare.
            let s = ephemeris()
                .state_at(f.time_utc, crate::orbit::default_max_gap())
                .unwrap();
            let again = Camera::place(
                f.intrinsics,
                &spec.earth,
                s.pos_ecef_m,
                s.vel_ecef_m_s,
                &spec.frame_pointing(k),
            );
            let cam = f.camera();
            assert!((cam.position_ecef_m - again.position_ecef_m).length() < 1e-6);
            assert!(
                (cam.rot_cam_to_ecef - again.rot_cam_to_ecef)
                    .to_cols_array()
                    .iter()
                    .all(|v| v.abs() < 1e-12)
            );
            // A ray-cast point projects back onto its pixel (through k1).
            for (px, py) in [(10.5, 300.5), (240.0, 160.0), (470.25, 200.75)] {
                let g = pixel_to_ground(&cam, &spec.earth, None, px, py).unwrap();
                let (qx, qy) = ground_to_pixel(&cam, &spec.earth, None, g).unwrap();
                assert!((qx - px).hypot(qy - py) < 1e-3, "{px},{py} -> {qx},{qy}");
            }
        }
        // Frames 1 s apart: the ISS moved ~7.7 km, the drift changed the pitch.
        let p = |k: usize| DVec3::from_array(truth.frames[k].position_ecef_m);
        let step_m = (p(1) - p(0)).length();
        assert!((7_000.0..8_000.0).contains(&step_m), "{step_m} m");
        let dp = truth.frames[2].pointing.pitch_rad - truth.frames[0].pointing.pitch_rad;
        assert!((dp - 0.04f64.to_radians()).abs() < 1e-12);

        // The photo is the degraded render: lit pixels present and it differs
        // from a second generation only if the seed differs.
        let img = image::open(dir.path().join(&truth.frames[0].file))
            .unwrap()
            .to_luma8();
        let bright = img.pixels().filter(|p| p.0[0] > 100).count();
        assert!(bright > 100, "{bright} bright pixels");
        let again = generate(&spec, &ephemeris(), &tex, dir.path()).unwrap();
        assert_eq!(again, truth);
        let img2 = image::open(dir.path().join(&truth.frames[0].file))
            .unwrap()
            .to_luma8();
        assert_eq!(img, img2, "generation is deterministic");
    }

    #[test]
    fn bad_specs_and_files_are_refused() {
        let s = TimelapseSpec::default();
        for bad in [
            TimelapseSpec {
                frames: 0,
                ..s.clone()
            },
            TimelapseSpec {
                interval_s: f64::NAN,
                ..s.clone()
            },
            TimelapseSpec {
                model: "CANON EOS".into(),
                ..s.clone()
            },
            TimelapseSpec {
                k1: 2.0,
                ..s.clone()
            },
            TimelapseSpec {
                degradation: Degradation {
                    jpeg_quality: 0,
                    ..Degradation::default()
                },
                ..s.clone()
            },
            TimelapseSpec {
                id_prefix: "a/b".into(),
                ..s.clone()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        s.validate().unwrap();
        // A camera looking at the sky: pitch 150° points upwards.
        let sky = TimelapseSpec {
            width_px: 64,
            height_px: 48,
            frames: 1,
            pointing: Pointing::from_degrees(0.0, 150.0, 0.0, OrientationMode::North),
            ..s.clone()
        };
        let tex = Texture::from_luminance(8, 4, vec![0.5; 32], Path::new("flat")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let e = generate(&sky, &ephemeris(), &tex, dir.path()).unwrap_err();
        assert!(e.to_string().contains("ISS999-E-000001"), "{e}");
        assert!(!dir.path().join("truth.json").exists());

        let p = dir.path().join("truth.json");
        std::fs::write(&p, "{\n \"format\": 3\n}").unwrap();
        let e = load_truth(&p).unwrap_err();
        assert!(e.to_string().contains("truth.json"), "{e}");
    }

    #[test]
    fn degradation_blurs_noises_and_is_seeded() {
        // A single lit pixel spreads into a Gaussian; noise has the asked σ.
        let (w, h) = (33u32, 33u32);
        let mut l = vec![0f32; 33 * 33];
        l[16 * 33 + 16] = 1.0;
        let d = Degradation {
            blur_sigma_px: 2.0,
            gamma: 1.0,
            noise_sigma_dn: 0.0,
            jpeg_quality: 90,
        };
        let b = gaussian_blur(&l, 33, 33, 2.0);
        let total: f32 = b.iter().sum();
        assert!((total - 1.0).abs() < 1e-4, "{total}");
        let var_x: f32 = (0..33 * 33)
            .map(|i| b[i] * ((i % 33) as f32 - 16.0).powi(2))
            .sum();
        assert!((var_x - 4.0).abs() < 0.05, "σ² = {var_x}");
        degrade(&l, w, h, &d, 1).unwrap();
        let grey = vec![0.2f32; 100 * 100];
        let noisy = Degradation {
            blur_sigma_px: 0.0,
            noise_sigma_dn: 5.0,
            ..d
        };
        let a = degrade(&grey, 100, 100, &noisy, 7).unwrap();
        let mean = a.pixels().map(|p| p.0[0] as f64).sum::<f64>() / 1e4;
        let sd = (a
            .pixels()
            .map(|p| (p.0[0] as f64 - mean).powi(2))
            .sum::<f64>()
            / 1e4)
            .sqrt();
        assert!((sd - 5.0).abs() < 0.3, "noise σ {sd} DN");
        assert_eq!(a, degrade(&grey, 100, 100, &noisy, 7).unwrap());
        assert_ne!(a, degrade(&grey, 100, 100, &noisy, 8).unwrap());
        assert!(degrade(&grey, 10, 10, &noisy, 7).is_err());
    }
}
