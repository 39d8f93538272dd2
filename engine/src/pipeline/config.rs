//! The experiment configuration (`exp.toml`): one timelapse, every setting of
//! every stage. Degrees, millimetres, kilometres and seconds live here, at
//! the edge, with the unit in the key's name; the stages convert to SI.
//!
//! Every key has a default, so an empty file is a valid experiment that
//! processes whatever is in `raw/`. Unknown keys are errors that name the key
//! (a misspelt `pich_deg` must not silently fall back to a default).
//! `issgeo config --explain` prints [`EXAMPLE`], the documented file whose
//! values are the defaults (a test keeps the two equal).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::camera::OrientationMode;
use crate::orientation::search::SearchConfig;
use crate::{Error, Result};

/// The documented example configuration (values = the defaults).
pub const EXAMPLE: &str = include_str!("exp.example.toml");

/// The whole experiment.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentConfig {
    pub experiment: ExperimentSection,
    pub time: TimeSection,
    pub camera: CameraSection,
    pub orbit: OrbitSection,
    pub paths: PathsSection,
    pub reference: ReferenceSection,
    pub orientation: OrientationSection,
    pub search: SearchConfig,
    pub blind: crate::orientation::blind::BlindConfig,
    pub refine: crate::orientation::refine::RefineOptions,
    pub fit: crate::camera::fit::FitOptions,
    pub matcher: MatcherSection,
    pub gcp: GcpSection,
    pub gcp_grid: crate::gcp::GcpConfig,
    pub gcp_filter: crate::gcp::TimelapseConfig,
    pub georef: GeorefSection,
    pub limits: crate::limits::Limits,
    /// Fetching the photos of `[first, last]` missing from `raw/`.
    pub download: crate::download::DownloadOptions,
    pub viirs: super::refine::ViirsSection,
    pub flow: super::refine::FlowSection,
    pub qc: QcSection,
    pub export: ExportSection,
}

/// Which photos belong to the timelapse.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentSection {
    /// Mission prefix of the photo IDs, e.g. "ISS067" (empty: any mission).
    pub mission: String,
    /// First and last frame number of the timelapse (inclusive; 0 = open).
    /// A number in the range without a photo is reported as a missing frame.
    pub first: u64,
    pub last: u64,
    /// Folder with the photos, relative to the experiment folder.
    pub raw_dir: PathBuf,
}

impl Default for ExperimentSection {
    fn default() -> Self {
        ExperimentSection {
            mission: String::new(),
            first: 0,
            last: 0,
            raw_dir: PathBuf::from("raw"),
        }
    }
}

/// Offsets added to the EXIF time of every photo (the camera clock is often
/// off by whole hours, the time zone, and by seconds).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimeSection {
    pub offset_s: f64,
    pub offset_min: f64,
    pub offset_h: f64,
    /// Also estimate the residual camera-clock offset from the matches of
    /// the whole timelapse (reported with its uncertainty in `clock.json`).
    pub estimate_clock: bool,
}

/// Overrides of what EXIF and the sensor table say.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSection {
    /// Sensor width and height in mm (default: from the camera model).
    pub sensor_mm: Option<[f64; 2]>,
    /// Focal length in mm (default: EXIF FocalLength).
    pub focal_mm: Option<f64>,
    /// Radial distortion start value (see `camera::Intrinsics::k1`).
    pub k1: f64,
}

/// Orbit and Earth model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrbitSection {
    /// TLE / OMM files or folders, relative to the experiment folder
    /// (empty: the TLEs bundled with issgeo).
    pub tle: Vec<PathBuf>,
    /// Largest accepted gap between a photo time and the closest TLE epoch.
    pub max_gap_days: f64,
    /// "wgs84" or "sphere" (the paper's R = 6371 km).
    pub earth: String,
}

impl Default for OrbitSection {
    fn default() -> Self {
        OrbitSection {
            tle: Vec::new(),
            max_gap_days: crate::orbit::DEFAULT_MAX_GAP_DAYS,
            earth: "wgs84".into(),
        }
    }
}

impl OrbitSection {
    pub fn earth_model(&self) -> Result<crate::earth::EarthModel> {
        match self.earth.to_ascii_lowercase().as_str() {
            "wgs84" => Ok(crate::earth::EarthModel::Wgs84),
            "sphere" => Ok(crate::earth::EarthModel::PAPER_SPHERE),
            other => Err(Error::param(
                "orbit.earth",
                format!("'{other}' is neither 'wgs84' nor 'sphere'"),
            )),
        }
    }
}

/// Inputs other than the photos.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PathsSection {
    /// Night-lights reference of the renders (and, by default, of the VIIRS
    /// refinement): a plain 2:1 plate carrée JPEG/PNG/EXR, or any raster
    /// GDAL reads in EPSG:4326 — GeoTIFF, COG, or a VRT of fine regional
    /// rasters over a coarse global one (`issgeo reference build`); read by
    /// window at the resolution each frame needs (see [`ReferenceSection`]).
    /// Default: the bundled Black Marble 4096×2048
    /// ([`super::context::DEFAULT_REFERENCE`]); the bundled 16384×8192 COG
    /// ([`super::context::FINE_REFERENCE`]) is finer.
    pub texture: Option<PathBuf>,
    /// Folder with the DISK and LightGlue ONNX files (default: bundled).
    pub models: Option<PathBuf>,
    /// Optional DEM for terrain-aware ray casting.
    pub dem: Option<PathBuf>,
}

/// How the night-lights reference (`[paths] texture`) is read
/// ([`crate::texture::Reference`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceSection {
    /// Widest level of the whole reference kept in memory, texels: the
    /// first power-of-two reduction no wider than this. A reference no
    /// wider is held whole and read once.
    pub coarse_max_width: usize,
    /// Most texels (4 bytes each, + a third for the mips) the windows read
    /// for one frame may hold; beyond it the finest windows are read one
    /// level coarser.
    pub max_window_texels: usize,
    /// Least fraction of a frame's visible ground the reference must cover
    /// (the frame is rejected otherwise).
    pub min_coverage: f64,
}

impl Default for ReferenceSection {
    fn default() -> Self {
        let o = crate::texture::ReferenceOptions::default();
        ReferenceSection {
            coarse_max_width: o.coarse_max_width,
            max_window_texels: o.max_window_texels,
            min_coverage: o.min_coverage,
        }
    }
}

impl ReferenceSection {
    /// The reader's options (colour references within `limits`'s image
    /// pixels).
    pub fn options(&self, limits: &crate::Limits) -> crate::texture::ReferenceOptions {
        crate::texture::ReferenceOptions {
            coarse_max_width: self.coarse_max_width,
            max_window_texels: self.max_window_texels,
            min_coverage: self.min_coverage,
            black_level: crate::texture::BlackLevel::Auto,
            max_colour_pixels: limits.max_image_pixels,
        }
    }
}

/// How the pointing is found (`[orientation] method`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum OrientationMethod {
    /// `fixed` when yaw_deg, pitch_deg and roll_deg are given, `search` when
    /// `[search]` differs from its defaults (a window was given), else `blind`.
    #[default]
    Auto,
    /// Every frame on its own: the blind solver (`[blind]`), its best
    /// hypotheses verified by the matcher; a frame starts from its
    /// neighbour's pointing and is solved again when that fails.
    Blind,
    /// The paper's coarse-to-fine SSIM search (`[search]`) on the first
    /// usable frame; the pointing is constant over the timelapse.
    Search,
    /// yaw_deg, pitch_deg, roll_deg of this section for the whole timelapse.
    Fixed,
}

/// How the pointing is found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrientationSection {
    pub method: OrientationMethod,
    /// Refine the pointing by least squares on matched rays (`[refine]`):
    /// yaw, pitch, roll, focal scale, k1 beyond the search (the blind
    /// method always verifies its hypotheses this way).
    pub refine: bool,
    /// Blind: hypotheses verified by render → match → fit, best first.
    pub verify: usize,
    /// Blind: fewest camera-fit inliers that make a verified pointing.
    pub min_inliers: usize,
    /// Blind: a verification with fewer camera-fit inliers than this keeps
    /// the blind solver's rotation (its NCC over every light of the frame)
    /// rather than the fit to a few matches.
    pub strong_inliers: usize,
    /// Blind: the camera fit to the matches sets the rotation only when one
    /// texel of the verification's reference spans at most this many photo
    /// pixels (at the frame's median slant range); against a coarser
    /// reference the fit only confirms the hypothesis and the blind
    /// solver's rotation is kept (measured on the hard synthetic scenes:
    /// against the 4096×2048 reference, ≈ 25–70 photo px per texel, the fit
    /// moved 10 of 12 strongly verified frames away from the truth and 2
    /// closer).
    pub fit_max_texel_px: f64,
    /// Blind: when no hypothesis is confirmed by the matcher, the best one
    /// is still taken (unverified, inliers 0) if its significance (NCC
    /// above the search's median in MADs) is at least this; 0 = never.
    /// The match stage and QC then decide whether the frame is georeferenced.
    pub accept_significance: f64,
    /// Blind: start each frame from the previous frame's pointing (kept when
    /// the photo still fits the reference there, solved again otherwise).
    pub track: bool,
    /// A fixed pointing (degrees) instead of the search, when all three are
    /// given (the refinement still runs from it when `refine`).
    pub yaw_deg: Option<f64>,
    pub pitch_deg: Option<f64>,
    pub roll_deg: Option<f64>,
}

impl Default for OrientationSection {
    fn default() -> Self {
        OrientationSection {
            method: OrientationMethod::Auto,
            refine: true,
            verify: 4,
            min_inliers: 20,
            strong_inliers: 80,
            fit_max_texel_px: 8.0,
            accept_significance: 8.0,
            track: true,
            yaw_deg: None,
            pitch_deg: None,
            roll_deg: None,
        }
    }
}

/// Learned matching (DISK + LightGlue).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MatcherSection {
    /// Long side of the images the detector sees, px.
    pub long_side: u32,
    pub max_keypoints: usize,
    /// LightGlue score threshold.
    pub match_threshold: f32,
    /// RANSAC inlier threshold, render px.
    pub ransac_px: f64,
}

impl Default for MatcherSection {
    fn default() -> Self {
        MatcherSection {
            long_side: 1024,
            max_keypoints: 1024,
            match_threshold: 0.1,
            ransac_px: 3.0,
        }
    }
}

/// How GCPs are made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum GcpMode {
    /// Dense GCPs from the camera fitted to the frame's matches.
    #[default]
    Camera,
    /// The paper's path: a fixed grid of photo pixels through a polynomial
    /// photo → render model, ray-cast from the render's camera.
    Grid,
}

/// GCP generation: the mode, and the dense camera GCPs of `camera` mode
/// (`[gcp_grid]` and `[gcp_filter]` configure the paper's `grid` mode).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GcpSection {
    pub mode: GcpMode,
    /// Camera mode: regular samples over the frame (far-field cells are
    /// refined, and the frame border and the usable edge are added: about
    /// 1.7× this many GCPs).
    pub dense_grid_points: usize,
    /// Largest viewing angle from the vertical of a GCP (and of the
    /// geolocation arrays), degrees.
    pub max_view_angle_deg: f64,
    /// A dense GCP is enabled when at least `min_support_matches` matches
    /// lie within `support_radius_frac` × the image diagonal and their
    /// median fit residual is at most `max_local_residual_px`.
    pub support_radius_frac: f64,
    pub min_support_matches: usize,
    pub max_local_residual_px: f64,
    /// Cells seen more obliquely than this get extra samples, degrees.
    pub far_field_refine_above_deg: f64,
    /// Enable dense GCPs without nearby matches too (dark sea, cloud): the
    /// fitted camera is rigid, and its prediction there beats the spline's
    /// extrapolation; GCPs whose nearby matches contradict it stay disabled.
    pub extrapolate: bool,
}

impl Default for GcpSection {
    fn default() -> Self {
        let d = crate::georef::dense::DenseOptions::default();
        GcpSection {
            mode: GcpMode::Camera,
            dense_grid_points: d.grid_points,
            max_view_angle_deg: d.max_view_angle_rad.to_degrees().round(),
            support_radius_frac: d.support_radius_frac,
            min_support_matches: d.min_support_matches,
            max_local_residual_px: d.max_local_residual_px,
            far_field_refine_above_deg: d.far_field_refine_above_rad.to_degrees().round(),
            extrapolate: true,
        }
    }
}

impl GcpSection {
    /// The dense sampler's options (radians inside).
    pub fn dense_options(&self) -> crate::georef::dense::DenseOptions {
        crate::georef::dense::DenseOptions {
            grid_points: self.dense_grid_points,
            max_view_angle_rad: self.max_view_angle_deg.to_radians(),
            support_radius_frac: self.support_radius_frac,
            min_support_matches: self.min_support_matches,
            max_local_residual_px: self.max_local_residual_px,
            edge_points: true,
            far_field_refine_above_rad: self.far_field_refine_above_deg.to_radians(),
            extrapolate: self.extrapolate,
        }
    }
}

/// The first georeferencing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeorefSection {
    /// TPS regularisation λ (0 = interpolating, like `gdalwarp -tps`).
    pub lambda: f64,
    /// Resampling kernel of every rectified raster: "nearest", "bilinear",
    /// "cubic" or "lanczos" (GDAL's names).
    pub resampling: String,
    /// CRS of the map product `geo/<id>_map.tif` (any string GDAL/OSR
    /// accepts: "EPSG:3035", WKT, PROJ). "EPSG:4326" with no
    /// `resolution_m` writes no separate map product: `<id>_rect.tif` is it.
    pub crs: String,
    /// Pixel size of the map product, metres (for a geographic CRS: of a
    /// latitude step, the longitude step equal in metres at the frame's
    /// centre). Absent: the photo's median ground resolution.
    pub resolution_m: Option<f64>,
    /// GDAL COG driver creation options, `KEY=VALUE`, over issgeo's
    /// (COMPRESS=DEFLATE, PREDICTOR=YES, BIGTIFF=IF_SAFER,
    /// OVERVIEW_RESAMPLING=AVERAGE).
    pub creation_options: Vec<String>,
    /// Largest interpolation error of the warp mesh, px.
    pub max_error_px: f64,
    /// Write a comparison PNG every N frames (0 = never).
    pub compare_every: usize,
    /// Also write the per-pixel geolocation arrays (`gdalwarp -geoloc`)
    /// from the frame's fitted camera, sampled every `geoloc_step_px`.
    pub geoloc: bool,
    pub geoloc_step_px: u32,
}

impl Default for GeorefSection {
    fn default() -> Self {
        GeorefSection {
            lambda: 0.0,
            resampling: "bilinear".into(),
            crs: "EPSG:4326".into(),
            resolution_m: None,
            creation_options: Vec::new(),
            max_error_px: 0.125,
            compare_every: 10,
            geoloc: true,
            geoloc_step_px: 8,
        }
    }
}

/// Quality control of the georeferenced frames (`pipeline::qc`). Each
/// metric has two thresholds: past `*_low` a frame is low-confidence, past
/// `*_reject` it is rejected; the status reason names the metric, its value
/// and the threshold. A metric that is not available for a frame (no
/// `.points` file, no NCC because the reference was dark…) is not judged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QcSection {
    /// Run the quality control at all.
    pub enabled: bool,
    /// Matcher RANSAC inliers between photo and render.
    pub min_inliers_low: f64,
    pub min_inliers_reject: f64,
    /// Area of the convex hull of the inliers / photo area (spread over the
    /// image: matches in one corner do not constrain the rest).
    pub min_hull_fraction_low: f64,
    pub min_hull_fraction_reject: f64,
    /// RMS of the camera fit to the matches, photo px.
    pub max_fit_rms_px_low: f64,
    pub max_fit_rms_px_reject: f64,
    /// RMS of the leave-one-out check-point residuals of the enabled GCPs
    /// (the `.points` file's `residual` column), photo px.
    pub max_loo_rms_px_low: f64,
    pub max_loo_rms_px_reject: f64,
    /// SSIM between the photo and a render through the frame's fitted
    /// camera, both at `ssim_long_side` px (0 = do not render).
    pub ssim_long_side: u32,
    pub min_ssim_low: f64,
    pub min_ssim_reject: f64,
    /// Log-luminance NCC of the rectified frame against the night-lights
    /// reference (the georef stage's `ncc_viirs`).
    pub min_ncc_low: f64,
    pub min_ncc_reject: f64,
}

impl Default for QcSection {
    fn default() -> Self {
        QcSection {
            enabled: true,
            min_inliers_low: 30.0,
            min_inliers_reject: 8.0,
            min_hull_fraction_low: 0.10,
            min_hull_fraction_reject: 0.02,
            max_fit_rms_px_low: 3.0,
            max_fit_rms_px_reject: 10.0,
            max_loo_rms_px_low: 5.0,
            max_loo_rms_px_reject: 25.0,
            ssim_long_side: 512,
            min_ssim_low: 0.10,
            min_ssim_reject: 0.0,
            min_ncc_low: 0.10,
            min_ncc_reject: -0.2,
        }
    }
}

/// What the export writes after QC: the mosaic of the accepted frames, the
/// camera scene for Blender, the HTML report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExportSection {
    /// Also put low-confidence frames in `geo/mosaic.vrt` (rejected frames
    /// never are).
    pub mosaic_low_confidence: bool,
    /// Also write `geo/mosaic_cog.tif`, a Cloud-Optimised GeoTIFF of the mosaic.
    pub cog: bool,
    /// Width of the report's thumbnails, px.
    pub thumbnail_px: u32,
}

impl Default for ExportSection {
    fn default() -> Self {
        ExportSection {
            mosaic_low_confidence: false,
            cog: false,
            thumbnail_px: 320,
        }
    }
}

impl ExperimentConfig {
    /// Parse a TOML text; `path` names the file in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<ExperimentConfig> {
        let cfg: ExperimentConfig = toml::from_str(text).map_err(|e| {
            let at = e
                .span()
                .map(|s| line_of(text, s.start))
                .map(|l| format!("line {l}"))
                .unwrap_or_else(|| "config".into());
            Error::decode_at(path, at, e.message().to_string())
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Read and parse `exp.toml`.
    pub fn load(path: &Path) -> Result<ExperimentConfig> {
        let text = crate::Limits::default().read_text(path)?;
        Self::from_toml_str(&text, path)
    }

    /// Values that parse but make no sense.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let bad = |key: &str, msg: String| Err(Error::decode_at(path, key.to_string(), msg));
        self.limits
            .validate()
            .map_err(|e| Error::decode_at(path, "limits".to_string(), e.to_string()))?;
        let e = &self.experiment;
        if e.first != 0 && e.last != 0 && e.first > e.last {
            return bad(
                "experiment.first",
                format!("first {} is after last {}", e.first, e.last),
            );
        }
        let t = &self.time;
        for (k, v) in [
            ("time.offset_s", t.offset_s),
            ("time.offset_min", t.offset_min),
            ("time.offset_h", t.offset_h),
        ] {
            if !v.is_finite() {
                return bad(k, format!("{v} is not a number"));
            }
        }
        if let Err(e) = self.time_offset().validate() {
            return bad("time.offset_s", e.to_string());
        }
        self.validate_ranges(path)?;
        if let Some([w, h]) = self.camera.sensor_mm {
            if !(w > 0.0 && h > 0.0 && w.is_finite() && h.is_finite()) {
                return bad("camera.sensor_mm", format!("[{w}, {h}] must be > 0"));
            }
        }
        if let Some(f) = self.camera.focal_mm {
            if !(f > 0.0 && f.is_finite()) {
                return bad("camera.focal_mm", format!("{f} must be > 0"));
            }
        }
        self.orbit
            .earth_model()
            .map_err(|e| Error::decode_at(path, "orbit.earth".to_string(), e.to_string()))?;
        if crate::warp::Resampling::parse(&self.georef.resampling).is_none() {
            return bad(
                "georef.resampling",
                format!(
                    "'{}' is not one of {}",
                    self.georef.resampling,
                    crate::warp::Resampling::NAMES.join(", ")
                ),
            );
        }
        if let Err(e) = crate::io::crs::Crs::parse(&self.georef.crs) {
            return bad("georef.crs", e.to_string());
        }
        if let Some(r) = self.georef.resolution_m {
            if !(r.is_finite() && r > 0.0 && r <= 1.0e6) {
                return bad(
                    "georef.resolution_m",
                    format!("{r} is outside (0, 1000000] m"),
                );
            }
        }
        if let Err(e) = crate::io::cog::check_cog_options(&self.georef.creation_options) {
            return bad("georef.creation_options", e.to_string());
        }
        if !(self.georef.lambda >= 0.0 && self.georef.lambda.is_finite()) {
            return bad(
                "georef.lambda",
                format!("{} must be ≥ 0", self.georef.lambda),
            );
        }
        if !(1..=3).contains(&self.gcp_grid.model.degree) {
            return bad(
                "gcp_grid.model.degree",
                format!("{} is outside 1..=3", self.gcp_grid.model.degree),
            );
        }
        if self.gcp.dense_grid_points < 16 {
            return bad(
                "gcp.dense_grid_points",
                format!("{} is below 16", self.gcp.dense_grid_points),
            );
        }
        if self.georef.geoloc_step_px == 0 {
            return bad("georef.geoloc_step_px", "must be ≥ 1".into());
        }
        if !(self.gcp.max_view_angle_deg > 0.0 && self.gcp.max_view_angle_deg < 90.0) {
            return bad(
                "gcp.max_view_angle_deg",
                format!("{} is outside (0, 90)", self.gcp.max_view_angle_deg),
            );
        }
        self.reference
            .options(&self.limits)
            .validate()
            .map_err(|e| Error::decode_at(path, "reference".to_string(), e.to_string()))?;
        if self.refine.max_rounds == 0 {
            return bad("refine.max_rounds", "must be ≥ 1".into());
        }
        let q = &self.qc;
        for (key, low, reject, higher_is_better) in [
            (
                "qc.min_inliers_low",
                q.min_inliers_low,
                q.min_inliers_reject,
                true,
            ),
            (
                "qc.min_hull_fraction_low",
                q.min_hull_fraction_low,
                q.min_hull_fraction_reject,
                true,
            ),
            (
                "qc.max_fit_rms_px_low",
                q.max_fit_rms_px_low,
                q.max_fit_rms_px_reject,
                false,
            ),
            (
                "qc.max_loo_rms_px_low",
                q.max_loo_rms_px_low,
                q.max_loo_rms_px_reject,
                false,
            ),
            ("qc.min_ssim_low", q.min_ssim_low, q.min_ssim_reject, true),
            ("qc.min_ncc_low", q.min_ncc_low, q.min_ncc_reject, true),
        ] {
            if !(low.is_finite() && reject.is_finite()) {
                return bad(key, format!("{low} / {reject} must be numbers"));
            }
            // The low-confidence threshold must be the milder one.
            if (higher_is_better && low < reject) || (!higher_is_better && low > reject) {
                return bad(
                    key,
                    format!("{low} is stricter than no-worse-than {reject} of its *_reject twin"),
                );
            }
        }
        if self.export.thumbnail_px < 16 {
            return bad("export.thumbnail_px", "must be ≥ 16".into());
        }
        let fixed = [
            self.orientation.yaw_deg,
            self.orientation.pitch_deg,
            self.orientation.roll_deg,
        ];
        let n_fixed = fixed.iter().filter(|v| v.is_some()).count();
        if n_fixed != 0 && n_fixed != 3 {
            return bad(
                "orientation.yaw_deg",
                "a fixed pointing needs all of yaw_deg, pitch_deg and roll_deg".into(),
            );
        }
        if self.orientation.method == OrientationMethod::Fixed && n_fixed != 3 {
            return bad(
                "orientation.method",
                "\"fixed\" needs yaw_deg, pitch_deg and roll_deg".into(),
            );
        }
        if !(1..=20).contains(&self.orientation.verify) {
            return bad(
                "orientation.verify",
                format!("{} is outside 1..=20", self.orientation.verify),
            );
        }
        if !(6..=10_000).contains(&self.orientation.min_inliers) {
            return bad(
                "orientation.min_inliers",
                format!("{} is outside 6..=10000", self.orientation.min_inliers),
            );
        }
        if self.orientation.strong_inliers > 100_000 {
            return bad(
                "orientation.strong_inliers",
                format!("{} is above 100000", self.orientation.strong_inliers),
            );
        }
        let t = self.orientation.fit_max_texel_px;
        if !(t.is_finite() && (0.0..=1.0e6).contains(&t)) {
            return bad(
                "orientation.fit_max_texel_px",
                format!("{t} is outside 0..=1000000"),
            );
        }
        let a = self.orientation.accept_significance;
        if !(a.is_finite() && (0.0..=1000.0).contains(&a)) {
            return bad(
                "orientation.accept_significance",
                format!("{a} is outside 0..=1000"),
            );
        }
        match self.blind.validate() {
            Err(Error::Parameter { name, message }) => {
                return bad(&name.replace("[blind] ", "blind."), message);
            }
            Err(other) => return Err(other),
            Ok(()) => {}
        }
        match self.download.validate() {
            Err(Error::Parameter { name, message }) => return bad(&name, message),
            Err(other) => return Err(other),
            Ok(()) => {}
        }
        if self.download.enabled && (e.mission.is_empty() || e.first == 0 || e.last == 0) {
            return bad(
                "download.enabled",
                "downloading needs experiment.mission, experiment.first and experiment.last".into(),
            );
        }
        for (key, r) in [
            ("viirs", self.viirs.validate()),
            ("flow", self.flow.validate()),
        ] {
            r.map_err(|e| Error::decode_at(path, key.to_string(), e.to_string()))?;
        }
        Ok(())
    }

    /// The numbers of every section against their allowed ranges (the
    /// error names the key and the range), then every other number against
    /// NaN and ±inf, which TOML accepts (`yaw_deg = nan`) and no key means.
    fn validate_ranges(&self, path: &Path) -> Result<()> {
        use Bound::{Closed, Open};
        let bad = |key: &str, msg: String| Err(Error::decode_at(path, key.to_string(), msg));
        let inf = f64::INFINITY;
        let (gt0, ge0) = ((Open(0.0), Open(inf)), (Closed(0.0), Open(inf)));
        let within = |lo: f64, hi: f64| (Closed(lo), Closed(hi));
        let (o, sc, r, f) = (&self.orientation, &self.search, &self.refine, &self.fit);
        let (m, g, gg, gf) = (&self.matcher, &self.gcp, &self.gcp_grid, &self.gcp_filter);
        let mut checks: Vec<(String, f64, (Bound, Bound))> = [
            (
                "orbit.max_gap_days",
                self.orbit.max_gap_days,
                (Open(0.0), Closed(36_500.0)),
            ),
            ("camera.k1", self.camera.k1, within(-1.0, 1.0)),
            ("search.alpha", sc.alpha, ge0),
            (
                "search.render_long_side",
                f64::from(sc.render_long_side),
                within(16.0, 8192.0),
            ),
            (
                "refine.render_long_side",
                f64::from(r.render_long_side),
                within(16.0, 16384.0),
            ),
            ("refine.stop_change_deg", r.stop_change_deg, ge0),
            ("refine.robust_scale_px", r.robust_scale_px, gt0),
            ("refine.outlier_px", r.outlier_px, gt0),
            (
                "refine.max_iterations",
                r.max_iterations as f64,
                (Closed(1.0), Open(inf)),
            ),
            ("fit.robust_scale_px", f.robust_scale_px, gt0),
            ("fit.outlier_px", f.outlier_px, gt0),
            (
                "fit.max_iterations",
                f.max_iterations as f64,
                (Closed(1.0), Open(inf)),
            ),
            (
                "matcher.max_keypoints",
                m.max_keypoints as f64,
                within(1.0, 8192.0),
            ),
            (
                "matcher.match_threshold",
                f64::from(m.match_threshold),
                within(0.0, 1.0),
            ),
            ("matcher.ransac_px", m.ransac_px, gt0),
            (
                "gcp.support_radius_frac",
                g.support_radius_frac,
                (Open(0.0), Closed(1.0)),
            ),
            ("gcp.max_local_residual_px", g.max_local_residual_px, ge0),
            (
                "gcp.far_field_refine_above_deg",
                g.far_field_refine_above_deg,
                within(0.0, 90.0),
            ),
            ("gcp_grid.tps_lambda", gg.tps_lambda, ge0),
            ("gcp_grid.model.clip_sigma", gg.model.clip_sigma, gt0),
            ("gcp_grid.model.min_clip_px", gg.model.min_clip_px, ge0),
            ("gcp_grid.grid.step_px", gg.grid.step_px, ge0),
            ("gcp_grid.grid.margin_px", gg.grid.margin_px, ge0),
            (
                "gcp_grid.grid.support_margin_px",
                gg.grid.support_margin_px,
                ge0,
            ),
            (
                "gcp_grid.grid.max_view_angle_deg",
                gg.grid.max_view_angle_deg,
                (Open(0.0), Closed(90.0)),
            ),
            ("gcp_filter.temporal.sigma", gf.temporal.sigma, gt0),
            (
                "gcp_filter.temporal.min_reject_km",
                gf.temporal.min_reject_km,
                ge0,
            ),
            ("gcp_filter.temporal.max_gap_s", gf.temporal.max_gap_s, ge0),
            ("gcp_filter.spatial.radius_km", gf.spatial.radius_km, gt0),
            ("georef.max_error_px", self.georef.max_error_px, gt0),
        ]
        .into_iter()
        .map(|(k, v, b)| (k.to_string(), v, b))
        .collect();
        for (k, v, lim) in [
            ("orientation.yaw_deg", o.yaw_deg, 360.0),
            ("orientation.pitch_deg", o.pitch_deg, 90.0),
            ("orientation.roll_deg", o.roll_deg, 360.0),
        ] {
            if let Some(v) = v {
                checks.push((k.into(), v, within(-lim, lim)));
            }
        }
        for (i, (axis, a, lim)) in [
            ("yaw", &sc.yaw, 360.0),
            ("pitch", &sc.pitch, 90.0),
            ("roll", &sc.roll, 360.0),
        ]
        .into_iter()
        .enumerate()
        {
            checks.extend([
                (
                    format!("search.{axis}.min_deg"),
                    a.min_deg,
                    within(-lim, lim),
                ),
                (
                    format!("search.{axis}.max_deg"),
                    a.max_deg,
                    within(-lim, lim),
                ),
                (
                    format!("search.{axis}.step_deg"),
                    a.step_deg,
                    (Open(0.0), Closed(360.0)),
                ),
                (
                    format!("search.fine_half_window_deg ({axis})"),
                    sc.fine_half_window_deg[i],
                    within(0.0, 180.0),
                ),
                (
                    format!("search.fine_step_deg ({axis})"),
                    sc.fine_step_deg[i],
                    (Open(0.0), Closed(180.0)),
                ),
            ]);
        }
        if m.long_side != 0 && m.long_side < crate::matcher::MIN_IMAGE_PX {
            return bad(
                "matcher.long_side",
                format!(
                    "{} px is below {} px (0 = the photo's own size)",
                    m.long_side,
                    crate::matcher::MIN_IMAGE_PX
                ),
            );
        }
        for (key, v, (lo, hi)) in &checks {
            let inside = match lo {
                Closed(l) => v >= l,
                Open(l) => v > l,
            } && match hi {
                Closed(h) => v <= h,
                Open(h) => v < h,
            };
            if !inside {
                return bad(key, format!("{v} is outside {}", Bound::describe(*lo, *hi)));
            }
        }
        for (axis, r) in [("yaw", &sc.yaw), ("pitch", &sc.pitch), ("roll", &sc.roll)] {
            if let Err(e) = r.values() {
                return bad(&format!("search.{axis}"), e.to_string());
            }
        }
        // Whatever has no range of its own must still be a number.
        let tree =
            toml::Value::try_from(self).map_err(|e| Error::param("config", e.to_string()))?;
        if let Some((key, v)) = first_non_finite(&tree, "") {
            return bad(&key, format!("{v} is not a finite number"));
        }
        Ok(())
    }

    /// The time offset of `[time]`.
    pub fn time_offset(&self) -> crate::camera::TimeOffset {
        crate::camera::TimeOffset {
            seconds: self.time.offset_s,
            minutes: self.time.offset_min,
            hours: self.time.offset_h,
        }
    }

    /// The orientation method `auto` stands for here (see
    /// [`OrientationMethod::Auto`]); the others are themselves.
    pub fn orientation_method(&self) -> OrientationMethod {
        match self.orientation.method {
            OrientationMethod::Auto => {
                if self.fixed_pointing(self.search.mode).is_some() {
                    OrientationMethod::Fixed
                } else if self.search != SearchConfig::default() {
                    OrientationMethod::Search
                } else {
                    OrientationMethod::Blind
                }
            }
            m => m,
        }
    }

    /// The fixed pointing of `[refine]`, when one is given.
    pub fn fixed_pointing(&self, mode: OrientationMode) -> Option<crate::camera::Pointing> {
        match (
            self.orientation.yaw_deg,
            self.orientation.pitch_deg,
            self.orientation.roll_deg,
        ) {
            (Some(y), Some(p), Some(r)) => {
                Some(crate::camera::Pointing::from_degrees(y, p, r, mode))
            }
            _ => None,
        }
    }

    /// The configuration as TOML (what a run used, for the record).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::param("config", e.to_string()))
    }
}

/// One end of an allowed range.
#[derive(Clone, Copy, Debug)]
enum Bound {
    Closed(f64),
    Open(f64),
}

impl Bound {
    /// "[0, 90]", "(0, ∞)".
    fn describe(lo: Bound, hi: Bound) -> String {
        let num = |v: f64| {
            if v.is_infinite() {
                if v > 0.0 {
                    "∞".to_string()
                } else {
                    "−∞".to_string()
                }
            } else {
                format!("{v}")
            }
        };
        let (l, a) = match lo {
            Bound::Closed(v) => ('[', v),
            Bound::Open(v) => ('(', v),
        };
        let (h, b) = match hi {
            Bound::Closed(v) => (']', v),
            Bound::Open(v) => (')', v),
        };
        format!("{l}{}, {}{h}", num(a), num(b))
    }
}

/// The dotted key and value of the first float in `v` that is NaN or ±inf.
fn first_non_finite(v: &toml::Value, key: &str) -> Option<(String, f64)> {
    match v {
        toml::Value::Float(f) if !f.is_finite() => Some((key.to_string(), *f)),
        toml::Value::Table(t) => t.iter().find_map(|(k, v)| {
            let key = if key.is_empty() {
                k.clone()
            } else {
                format!("{key}.{k}")
            };
            first_non_finite(v, &key)
        }),
        toml::Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, v)| first_non_finite(v, &format!("{key}[{i}]"))),
        _ => None,
    }
}

/// 1-based line of byte offset `at` in `text`.
fn line_of(text: &str, at: usize) -> usize {
    text.as_bytes()[..at.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<ExperimentConfig> {
        ExperimentConfig::from_toml_str(s, Path::new("exp.toml"))
    }

    #[test]
    fn empty_file_is_the_defaults() {
        assert_eq!(parse("").unwrap(), ExperimentConfig::default());
    }

    #[test]
    fn the_documented_example_is_the_defaults() {
        // `issgeo config --explain` prints EXAMPLE: it must not drift from the code.
        let mut example = parse(EXAMPLE).unwrap();
        // The example shows a mission and range; everything else is default.
        example.experiment = ExperimentSection::default();
        assert_eq!(example, ExperimentConfig::default());
    }

    #[test]
    fn unknown_keys_are_named() {
        let e = parse("[search]\npich = 3\n").unwrap_err().to_string();
        assert!(
            e.contains("pich") && e.contains("exp.toml") && e.contains("line 2"),
            "{e}"
        );
        let e = parse("[georeff]\nlambda = 1\n").unwrap_err().to_string();
        assert!(e.contains("georeff"), "{e}");
        let e = parse("[gcp]\nmode = \"polygon\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("polygon"), "{e}");
    }

    #[test]
    fn nonsense_values_are_named() {
        for (text, key) in [
            ("[experiment]\nfirst = 9\nlast = 3\n", "experiment.first"),
            ("[orbit]\nearth = \"flat\"\n", "orbit.earth"),
            ("[georef]\nresampling = \"bicubic\"\n", "georef.resampling"),
            ("[georef]\ncrs = \"EPSG:999999\"\n", "georef.crs"),
            ("[georef]\ncrs = \"no such crs\"\n", "georef.crs"),
            ("[georef]\nresolution_m = -250.0\n", "georef.resolution_m"),
            ("[georef]\nresolution_m = 0.0\n", "georef.resolution_m"),
            ("[georef]\nresolution_m = nan\n", "georef.resolution_m"),
            ("[georef]\nresolution_m = inf\n", "georef.resolution_m"),
            (
                "[georef]\ncreation_options = [\"NOPE=1\"]\n",
                "georef.creation_options",
            ),
            (
                "[georef]\ncreation_options = [\"COMPRESS\"]\n",
                "georef.creation_options",
            ),
            ("[camera]\nsensor_mm = [36.0, -1.0]\n", "camera.sensor_mm"),
            ("[orientation]\nyaw_deg = 3.0\n", "orientation.yaw_deg"),
            ("[gcp_grid.model]\ndegree = 7\n", "gcp_grid.model.degree"),
            ("[download]\njobs = 0\n", "download.jobs"),
            ("[download]\nenabled = true\n", "download.enabled"),
            ("[qc]\nmin_inliers_low = 5.0\n", "qc.min_inliers_low"),
            ("[qc]\nmax_loo_rms_px_low = 50.0\n", "qc.max_loo_rms_px_low"),
            ("[export]\nthumbnail_px = 4\n", "export.thumbnail_px"),
            ("[qc]\nmin_inliers_low = 5.0\n", "qc.min_inliers_low"),
            ("[qc]\nmax_loo_rms_px_low = 50.0\n", "qc.max_loo_rms_px_low"),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
    }

    #[test]
    fn non_finite_and_out_of_range_numbers_name_the_key_and_the_range() {
        let fixed = "[orientation]\nyaw_deg = 0.0\npitch_deg = 40.0\nroll_deg = 0.0\n";
        for (text, key, range) in [
            (
                fixed.replace("yaw_deg = 0.0", "yaw_deg = nan"),
                "orientation.yaw_deg",
                "[-360, 360]",
            ),
            (
                fixed.replace("pitch_deg = 40.0", "pitch_deg = inf"),
                "orientation.pitch_deg",
                "[-90, 90]",
            ),
            (
                fixed.replace("roll_deg = 0.0", "roll_deg = -400.0"),
                "orientation.roll_deg",
                "[-360, 360]",
            ),
            (
                "[orbit]\nmax_gap_days = -1.0\n".into(),
                "orbit.max_gap_days",
                "(0, 36500]",
            ),
            (
                "[orbit]\nmax_gap_days = inf\n".into(),
                "orbit.max_gap_days",
                "(0, 36500]",
            ),
            (
                "[search]\nyaw = { min_deg = -10.0, max_deg = 10.0, step_deg = -2.0 }\n".into(),
                "search.yaw.step_deg",
                "(0, 360]",
            ),
            (
                "[search]\npitch = { min_deg = 0.0, max_deg = nan, step_deg = 5.0 }\n".into(),
                "search.pitch.max_deg",
                "[-90, 90]",
            ),
            (
                "[search]\nfine_step_deg = [2.0, 0.0, 1.0]\n".into(),
                "search.fine_step_deg (pitch)",
                "(0, 180]",
            ),
            ("[search]\nalpha = -0.1\n".into(), "search.alpha", "[0, ∞)"),
            (
                "[fit]\noutlier_px = 0.0\n".into(),
                "fit.outlier_px",
                "(0, ∞)",
            ),
            (
                "[refine]\nrobust_scale_px = nan\n".into(),
                "refine.robust_scale_px",
                "(0, ∞)",
            ),
            (
                "[matcher]\nmatch_threshold = 1.5\n".into(),
                "matcher.match_threshold",
                "[0, 1]",
            ),
            (
                "[matcher]\nransac_px = -inf\n".into(),
                "matcher.ransac_px",
                "(0, ∞)",
            ),
            ("[camera]\nk1 = 3.0\n".into(), "camera.k1", "[-1, 1]"),
            (
                "[georef]\nmax_error_px = 0.0\n".into(),
                "georef.max_error_px",
                "(0, ∞)",
            ),
            (
                "[gcp_filter.spatial]\nradius_km = nan\n".into(),
                "gcp_filter.spatial.radius_km",
                "(0, ∞)",
            ),
        ] {
            let e = parse(&text).unwrap_err().to_string();
            assert!(
                e.contains("exp.toml") && e.contains(key) && e.contains(range),
                "{text}: {e}"
            );
        }
        // A coarse grid of more than 10,000 values names its section.
        let e = parse("[search]\nyaw = { min_deg = -180.0, max_deg = 180.0, step_deg = 0.001 }\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("search.yaw") && e.contains("10000"), "{e}");
        // A time offset beyond a year.
        let e = parse("[time]\noffset_h = 1e6\n").unwrap_err().to_string();
        assert!(e.contains("time.offset") && e.contains("one year"), "{e}");
        // Keys without a range of their own are still refused as NaN / inf.
        for (text, key) in [
            ("[qc]\nmin_ncc_low = nan\n", "qc.min_ncc_low"),
            ("[download]\nbackoff_s = inf\n", "download.backoff_s"),
            ("[flow.farneback]\npoly_sigma = nan\n", "poly_sigma"),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
        // Every finite in-range value of the defaults and the example passes.
        assert!(parse(EXAMPLE).is_ok());
    }

    #[test]
    fn round_trip_through_toml() {
        let mut c = ExperimentConfig::default();
        c.experiment.mission = "ISS067".into();
        c.experiment.first = 364481;
        c.experiment.last = 364490;
        c.camera.sensor_mm = Some([35.9, 23.9]);
        c.gcp.mode = GcpMode::Grid;
        c.gcp_grid.grid.n_cols = 20;
        let text = c.to_toml().unwrap();
        assert_eq!(parse(&text).unwrap(), c);
    }
}
