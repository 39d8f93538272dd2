//! The refinement stage (paper §2.8): per frame, the VIIRS subset on the
//! first georeferencing's grid, the ISS → VIIRS optical flow on the
//! configured window, the flow-corrected GCPs and, for the selected frames,
//! the second georeferencing with its before/after agreement with the
//! reference.
//!
//! Files (DESIGN §2):
//! - `viirs/<id>_viirs.tif`: the normalised reference on `geo/<id>_rect.tif`'s
//!   grid (one Byte band, EPSG:4326; [`crate::refine::viirs`]);
//! - `flow/<id>_flow.npy`: float32 `[H, W, 2]` (u, v) in rectified pixels
//!   over the window, and `flow/<id>_flow.json`: the window's offset and
//!   size in the rectified image, the grid, the sign convention, the
//!   parameters ([`FlowSidecar`]);
//! - `gcps/<id>_corrected.points`: the corrected GCPs with `u,v,flag`;
//! - `geo2/<id>_rect.tif`, `.vrt`, `_pixel_mapping.csv`: the second
//!   georeferencing (same outputs as `geo/`), and `geo2/<id>_overlay.png`:
//!   the overlay of photo (red) and reference (cyan) before | after.
//!
//! A frame that fails here (reference not covering it, empty window, flat
//! reference, too few valid pixels, GCP checks) keeps its first
//! georeferencing untouched and becomes low-confidence with the reason; the
//! other frames go on. Status metrics: `gcps_corrected`,
//! `gcps_outside_window`, `gcps_no_flow`, `flow_median_px`, `flow_max_px`,
//! `flow_valid_fraction`, `ncc_viirs_before` and, after a second
//! georeferencing, `ncc_viirs_after` (log-luminance NCC,
//! [`crate::eval::reference_ncc`], against the linear subset).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::context::Context;
use super::layout::{Experiment, Frame, FrameId, FrameState, FrameStatus, StatusFile};
use super::stages::{load_photo, report, up_to_date};
use crate::refine::{FlowWindow, Normalisation, PixelWindow};
use crate::warp::GeoGrid;
use crate::{Error, Result};

/// `[viirs]`: the reference of the refinement.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViirsSection {
    /// Any geographic raster GDAL reads (a VIIRS DNB GeoTIFF in EPSG:4326,
    /// or a 2:1 plate carrée image, taken as global); relative to the
    /// experiment folder. None = the `[paths] texture`.
    pub reference: Option<PathBuf>,
    /// Fraction of the photo's rectified pixels the reference must cover.
    pub min_coverage: f64,
    /// Normalisation to [0, 255] (see [`crate::refine::viirs`]).
    pub low_percentile: f64,
    pub high_percentile: f64,
    pub epsilon: f64,
}

impl Default for ViirsSection {
    fn default() -> Self {
        let n = Normalisation::default();
        ViirsSection {
            reference: None,
            min_coverage: 0.9,
            low_percentile: n.low_percentile,
            high_percentile: n.high_percentile,
            epsilon: n.epsilon,
        }
    }
}

impl ViirsSection {
    pub fn normalisation(&self) -> Normalisation {
        Normalisation {
            low_percentile: self.low_percentile,
            high_percentile: self.high_percentile,
            epsilon: self.epsilon,
        }
    }
    /// Checks the values; the error names the key.
    pub fn validate(&self) -> Result<()> {
        if !(self.min_coverage > 0.0 && self.min_coverage <= 1.0) {
            return Err(Error::param(
                "viirs.min_coverage",
                format!("{} is outside (0, 1]", self.min_coverage),
            ));
        }
        self.normalisation().validate()
    }
}

/// Which frames get a second georeferencing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum FrameSelection {
    /// "all", "subset" (first, middle and last refined frame) or "none".
    Keyword(String),
    /// Frame numbers.
    Numbers(Vec<u64>),
}

impl FrameSelection {
    /// Checks the keyword.
    pub fn validate(&self) -> Result<()> {
        match self {
            FrameSelection::Keyword(k) if !matches!(k.as_str(), "all" | "subset" | "none") => {
                Err(Error::param(
                    "flow.georef2",
                    format!(
                        "'{k}' is none of \"all\", \"subset\", \"none\" or a list of frame numbers"
                    ),
                ))
            }
            _ => Ok(()),
        }
    }

    /// The IDs selected among `candidates` (in timelapse order).
    pub fn select(&self, candidates: &[FrameId]) -> BTreeSet<FrameId> {
        match self {
            FrameSelection::Keyword(k) if k == "all" => candidates.iter().cloned().collect(),
            FrameSelection::Keyword(k) if k == "subset" => {
                let n = candidates.len();
                [0, n / 2, n.saturating_sub(1)]
                    .iter()
                    .filter_map(|&i| candidates.get(i).cloned())
                    .collect()
            }
            FrameSelection::Keyword(_) => BTreeSet::new(),
            FrameSelection::Numbers(v) => candidates
                .iter()
                .filter(|c| v.contains(&c.number))
                .cloned()
                .collect(),
        }
    }
}

/// `[flow]`: the optical flow, the GCP correction and the second
/// georeferencing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlowSection {
    /// Run the refinement stage.
    pub enabled: bool,
    /// The flow window, normalised (x east, y down, in [0, 1]).
    pub window: FlowWindow,
    /// Smallest fraction of the window with photo data and reference
    /// coverage for the flow to be computed.
    pub min_valid_fraction: f64,
    /// A GCP is corrected only where both images vary: standard deviation
    /// of the grey levels (0–1) within `contrast_radius_px` ≥ this.
    pub min_contrast: f64,
    pub contrast_radius_px: usize,
    /// Disable (enable = 0) the GCPs that could not be corrected, so that
    /// the second georeferencing uses only the corrected ones (false = the
    /// paper: they are kept unchanged and enabled).
    pub disable_uncorrected: bool,
    /// Frames that get a second georeferencing: "all", "subset" (first,
    /// middle, last), "none", or a list of frame numbers.
    pub georef2: FrameSelection,
    /// Farnebäck parameters (OpenCV's names).
    pub farneback: crate::flow::FarnebackParams,
}

impl Default for FlowSection {
    fn default() -> Self {
        FlowSection {
            enabled: true,
            window: FlowWindow::default(),
            min_valid_fraction: 0.2,
            min_contrast: 0.02,
            contrast_radius_px: 7,
            disable_uncorrected: false,
            georef2: FrameSelection::Keyword("all".into()),
            farneback: crate::flow::FarnebackParams::default(),
        }
    }
}

impl FlowSection {
    /// Checks the values; the error names the key.
    pub fn validate(&self) -> Result<()> {
        self.window.validate()?;
        if !(self.min_valid_fraction > 0.0 && self.min_valid_fraction <= 1.0) {
            return Err(Error::param(
                "flow.min_valid_fraction",
                format!("{} is outside (0, 1]", self.min_valid_fraction),
            ));
        }
        if !(self.min_contrast.is_finite() && self.min_contrast >= 0.0) {
            return Err(Error::param(
                "flow.min_contrast",
                format!("{} must be ≥ 0", self.min_contrast),
            ));
        }
        self.georef2.validate()?;
        self.farneback.validate()
    }
}

/// `flow/<id>_flow.json`: what the `.npy` beside it holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FlowSidecar {
    pub frame: String,
    /// The window in the rectified image `geo/<id>_rect.tif`: array element
    /// `[j, i]` of the `.npy` is rectified pixel `(x0 + i, y0 + j)`.
    pub window_px: PixelWindow,
    pub window: FlowWindow,
    /// The rectified grid's size and GDAL geotransform.
    pub grid_width: u32,
    pub grid_height: u32,
    pub geotransform: [f64; 6],
    /// How to read (u, v).
    pub convention: String,
    pub farneback: crate::flow::FarnebackParams,
    pub valid_fraction: f64,
    pub reference: PathBuf,
    /// The reference had no geotransform and was taken as global.
    pub reference_assumed_global: bool,
}

/// The status metrics this stage writes.
const REFINE_METRICS: [&str; 9] = [
    "gcps_corrected",
    "gcps_outside_window",
    "gcps_no_flow",
    "flow_median_px",
    "flow_max_px",
    "flow_valid_fraction",
    "ncc_viirs_before",
    "ncc_viirs_after",
    "georef2_gcps",
];

const CONVENTION: &str = "float32 [H, W, 2] = (u, v) in rectified pixels (x east, y down); \
     prev = histogram-matched ISS, next = VIIRS: the ISS content at rectified pixel g belongs at \
     g + (u, v) (the paper's x' = x_geo + u)";

/// `viirs/<id>_viirs.tif`.
pub fn viirs_tif(exp: &Experiment, id: &FrameId) -> PathBuf {
    exp.root.join("viirs").join(format!("{id}_viirs.tif"))
}
/// `flow/<id>_flow.npy`.
pub fn flow_npy(exp: &Experiment, id: &FrameId) -> PathBuf {
    exp.root.join("flow").join(format!("{id}_flow.npy"))
}
/// `flow/<id>_flow.json`.
pub fn flow_json(exp: &Experiment, id: &FrameId) -> PathBuf {
    exp.root.join("flow").join(format!("{id}_flow.json"))
}
/// `gcps/<id>_corrected.points`.
pub fn corrected_points(exp: &Experiment, id: &FrameId) -> PathBuf {
    exp.root.join("gcps").join(format!("{id}_corrected.points"))
}
/// `geo2/`.
pub fn geo2_dir(exp: &Experiment) -> PathBuf {
    exp.root.join("geo2")
}

/// The reference raster of an experiment: `[viirs] reference` or the texture.
pub fn reference_path(ctx: &Context) -> PathBuf {
    ctx.viirs_reference_path()
}

/// [`reference_path`], or an error naming it when it is not a file (every
/// frame's refinement would fail: a problem of the whole timelapse, which
/// `run` reports before the first stage).
pub fn existing_reference(ctx: &Context) -> Result<PathBuf> {
    let reference = reference_path(ctx);
    if !reference.is_file() {
        return Err(Error::io(
            &reference,
            std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "the refinement's reference raster ([viirs] reference) is missing",
            ),
        ));
    }
    Ok(reference)
}

/// The georeferencing options of `[georef]` and `[limits]` (as the first
/// pass uses them).
pub fn georef_options(cfg: &super::config::ExperimentConfig) -> crate::georef::GeorefOptions {
    crate::georef::GeorefOptions {
        // Checked when the configuration was read.
        resampling: crate::warp::Resampling::parse(&cfg.georef.resampling).unwrap_or_default(),
        lambda: cfg.georef.lambda,
        max_err_px: cfg.georef.max_error_px,
        limits: cfg.limits,
        ..Default::default()
    }
}

/// Read an RGBA GeoTIFF (`geo/<id>_rect.tif`) and its grid.
pub fn read_rect_tif(path: &Path) -> Result<(image::RgbaImage, GeoGrid)> {
    let r = crate::io::read_raster(path)?;
    if r.bands.len() != 4 {
        return Err(Error::decode(
            path,
            format!("{} bands, expected RGB + alpha", r.bands.len()),
        ));
    }
    let gt = r.geotransform;
    let grid = GeoGrid {
        lon0_deg: gt[0],
        lat0_deg: gt[3],
        dlon_deg: gt[1],
        dlat_deg: gt[5],
        width: r.width as u32,
        height: r.height as u32,
    };
    grid.validate()
        .map_err(|e| Error::decode(path, e.to_string()))?;
    let b = &r.bands;
    let px = |c: usize, k: usize| b[c][k].round().clamp(0.0, 255.0) as u8;
    let rgba = image::RgbaImage::from_fn(grid.width, grid.height, |x, y| {
        let k = y as usize * r.width + x as usize;
        image::Rgba([px(0, k), px(1, k), px(2, k), px(3, k)])
    });
    Ok((rgba, grid))
}

fn write_png(path: &Path, img: &image::RgbImage) -> Result<()> {
    crate::io::write_atomic(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| Error::Io {
                path: path.to_path_buf(),
                source: std::io::Error::other(e.to_string()),
            })
    })
}

/// Overlays before | after side by side (4 px white gap), the after one
/// scaled to the before one's height.
pub fn before_after_png(before: &image::RgbImage, after: &image::RgbImage) -> image::RgbImage {
    let h = before.height().max(1);
    let scale = f64::from(h) / f64::from(after.height().max(1));
    let wa = ((f64::from(after.width()) * scale).round() as u32).max(1);
    let after = image::imageops::resize(after, wa, h, image::imageops::FilterType::Triangle);
    let gap = 4;
    let mut out = image::RgbImage::from_pixel(before.width() + gap + wa, h, image::Rgb([255; 3]));
    image::imageops::replace(&mut out, before, 0, 0);
    image::imageops::replace(&mut out, &after, i64::from(before.width() + gap), 0);
    out
}

/// What one frame's refinement produced.
struct Refined {
    status: FrameStatus,
}

/// The refinement of one frame (see the module docs); `second` says whether
/// it gets a second georeferencing.
fn refine_frame(
    ctx: &Context,
    f: &Frame,
    photo_path: &Path,
    second: bool,
    prev: Option<&FrameStatus>,
) -> Result<Refined> {
    let exp = &ctx.exp;
    let cfg = &exp.config;
    let id = f.id.to_string();
    let reference = ctx.viirs_reference()?;
    let rect = exp.rect_tif(&f.id);
    let (rgba, grid) = read_rect_tif(&rect)?;
    let (grey, alpha) = crate::refine::grey_of_rgba(&rgba);
    let norm = cfg.viirs.normalisation();
    let subset = crate::refine::reference_subset(
        &reference,
        &grid,
        Some(&alpha),
        cfg.viirs.min_coverage,
        &norm,
    )?;
    let viirs = viirs_tif(exp, &f.id);
    crate::refine::write_viirs_tif(&viirs, &grid, &subset)?;
    let window = cfg
        .flow
        .window
        .pixel_bounds(grid.width as usize, grid.height as usize)?;
    let covered: Vec<bool> = (0..subset.linear.len())
        .map(|k| subset.covered(k))
        .collect();
    let inputs = crate::refine::flow_inputs(
        &grey,
        &alpha,
        &subset.byte,
        &covered,
        grid.width as usize,
        window,
    )?;
    if inputs.valid_fraction < cfg.flow.min_valid_fraction {
        return Err(Error::no_data(format!(
            "only {:.1}% of the flow window (columns {}..{}, rows {}..{}) has photo data and \
             reference coverage, less than flow.min_valid_fraction = {:.0}%",
            100.0 * inputs.valid_fraction,
            window.x0,
            window.x1,
            window.y0,
            window.y1,
            100.0 * cfg.flow.min_valid_fraction
        )));
    }
    let flow = crate::flow::farneback(&inputs.prev, &inputs.next, &cfg.flow.farneback)?;
    crate::flow::write_flow_npy(&flow_npy(exp, &f.id), &flow)?;
    let sidecar = FlowSidecar {
        frame: id.clone(),
        window_px: window,
        window: cfg.flow.window,
        grid_width: grid.width,
        grid_height: grid.height,
        geotransform: grid.geotransform(),
        convention: CONVENTION.into(),
        farneback: cfg.flow.farneback.clone(),
        valid_fraction: inputs.valid_fraction,
        reference: reference.path().to_path_buf(),
        reference_assumed_global: subset.assumed_global,
    };
    let text = serde_json::to_string_pretty(&sidecar)
        .map_err(|e| Error::param("flow sidecar", e.to_string()))?;
    crate::io::write_bytes_atomic(&flow_json(exp, &f.id), text.as_bytes())?;

    let points = exp.points(&f.id);
    let pf = crate::gcp::read_points(&points)?;
    let (radius, min_contrast) = (cfg.flow.contrast_radius_px, cfg.flow.min_contrast);
    let (corrected, summary) = crate::refine::correct_points(
        &pf,
        &grid,
        &window,
        &|x, y| flow.at(x, y),
        &|x, y| inputs.usable_at(x, y, radius, min_contrast),
        cfg.georef.lambda,
        cfg.flow.disable_uncorrected,
    )?;
    let corrected_path = corrected_points(exp, &f.id);
    crate::gcp::write_points(&corrected_path, &corrected)?;
    let ncc_before = crate::eval::reference_ncc(&rgba, &subset.linear)?.ncc;
    let mut st = FrameStatus::ok("refine")
        .with("gcps_corrected", summary.corrected as f64)
        .with("gcps_outside_window", summary.outside_window as f64)
        .with("gcps_no_flow", summary.no_flow as f64)
        .with("flow_median_px", summary.median_shift_px)
        .with("flow_max_px", summary.max_shift_px)
        .with("flow_valid_fraction", inputs.valid_fraction)
        .with("ncc_viirs_before", ncc_before);
    if summary.corrected == 0 {
        st.state = FrameState::LowConfidence;
        st.reason = Some(format!(
            "no GCP of {} could be corrected ({} outside the flow window, {} without usable \
             flow): first georeferencing kept",
            points.display(),
            summary.outside_window,
            summary.no_flow
        ));
        return Ok(Refined { status: st });
    }
    if !second {
        return Ok(Refined { status: st });
    }
    let gcps = corrected.enabled_gcps();
    let opts = georef_options(cfg);
    if let Err(e) = crate::georef::check_gcps(&gcps, &opts.checks) {
        st.state = FrameState::LowConfidence;
        st.reason = Some(format!(
            "second georeferencing refused, first kept: {}: {e} ({})",
            e.status(),
            corrected_path.display()
        ));
        return Ok(Refined { status: st });
    }
    let photo = load_photo(photo_path)?;
    let g2 = crate::georef::georeference(&photo, &gcps, &opts)?;
    let dir2 = geo2_dir(exp);
    let alpha2: Vec<bool> = g2.rgba.pixels().map(|p| p.0[3] > 0).collect();
    let subset2 = crate::refine::reference_subset(&reference, &g2.grid, Some(&alpha2), 0.0, &norm)?;
    let ncc_after = crate::eval::reference_ncc(&g2.rgba, &subset2.linear)?.ncc;
    // The tags: the earlier stages' record under this stage's metrics.
    let mut tag_status = st.clone();
    if let Some(p) = prev {
        for (k, v) in &p.metrics {
            tag_status.metrics.entry(k.clone()).or_insert(*v);
        }
        if p.state == FrameState::LowConfidence {
            tag_status.state = FrameState::LowConfidence;
            tag_status.reason = tag_status.reason.or_else(|| p.reason.clone());
        }
    }
    tag_status
        .metrics
        .insert("ncc_viirs_after".into(), ncc_after);
    tag_status
        .metrics
        .insert("georef2_gcps".into(), gcps.len() as f64);
    super::stages::write_georef_outputs(ctx, f, &dir2, &photo, &g2, &gcps, "second", &tag_status)?;
    let before = crate::eval::overlay_png(&rgba, &subset.linear);
    let after = crate::eval::overlay_png(&g2.rgba, &subset2.linear);
    write_png(
        &dir2.join(format!("{id}_overlay.png")),
        &before_after_png(&before, &after),
    )?;
    Ok(Refined {
        status: st
            .with("ncc_viirs_after", ncc_after)
            .with("georef2_gcps", gcps.len() as f64),
    })
}

/// The refinement stage over `frames` (see the module docs). Frames whose
/// `gcps/<id>_corrected.points` (and, when selected, `geo2/<id>_rect.tif`)
/// are newer than their photo, `.points`, `geo/<id>_rect.tif`, the
/// reference and `exp.toml` are skipped unless `force`. Nothing happens
/// when `[flow] enabled = false`.
///
/// # Errors
/// The reference file is missing (every frame would fail), the
/// configuration is invalid, an output folder cannot be made, or
/// `progress` cancels; per-frame failures are statuses.
pub fn refine(
    ctx: &Context,
    frames: &[Frame],
    status: &mut StatusFile,
    force: bool,
    mut progress: impl FnMut(&Frame, &FrameStatus) -> bool,
) -> Result<()> {
    let exp = &ctx.exp;
    let cfg = &exp.config;
    if !cfg.flow.enabled {
        return Ok(());
    }
    cfg.flow.validate()?;
    cfg.viirs.validate()?;
    let reference = existing_reference(ctx)?;
    // Opened once here: a reference that cannot be read fails the stage
    // with its name, not every frame alike.
    ctx.viirs_reference()?;
    for d in [exp.root.join("viirs"), exp.root.join("flow"), geo2_dir(exp)] {
        std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
    }
    let ready = |f: &&Frame| {
        f.photo.is_some()
            && status.usable_for(&f.id, "refine")
            && exp.rect_tif(&f.id).is_file()
            && exp.points(&f.id).is_file()
    };
    let candidates: Vec<FrameId> = frames.iter().filter(ready).map(|f| f.id.clone()).collect();
    let second = cfg.flow.georef2.select(&candidates);
    for f in frames {
        if !candidates.contains(&f.id) {
            continue;
        }
        let Some(photo) = f.photo.as_ref() else {
            continue;
        };
        let do_second = second.contains(&f.id);
        let rect = exp.rect_tif(&f.id);
        let points = exp.points(&f.id);
        let inputs: Vec<&Path> = vec![photo, &points, &rect, &reference, &exp.config_path];
        // Outputs newer than their inputs, and a record of this stage: a
        // run killed between the two redoes the frame.
        let done = status.done_at(&f.id, "refine")
            && up_to_date(&corrected_points(exp, &f.id), &inputs)
            && (!do_second
                || up_to_date(
                    &crate::georef::output_paths(&geo2_dir(exp), &f.id.to_string()).rect_tif,
                    &inputs,
                ));
        let prev = status.frames.get(&f.id.to_string()).cloned();
        let mut s = if !force && done {
            let mut s = prev.clone().unwrap_or_else(|| FrameStatus::ok("refine"));
            s.stage = "refine".into();
            s.with("skipped", 1.0)
        } else {
            match refine_frame(ctx, f, photo, do_second, prev.as_ref()) {
                Ok(r) => r.status,
                Err(e) => FrameStatus {
                    state: FrameState::LowConfidence,
                    stage: "refine".into(),
                    reason: Some(format!(
                        "refinement of frame {} failed, first georeferencing kept: {e}",
                        f.id
                    )),
                    metrics: Default::default(),
                },
            }
        };
        if let Some(p) = &prev {
            // A frame already low-confidence stays so, with its reason.
            if p.state == FrameState::LowConfidence && p.stage != "refine" {
                s.state = FrameState::LowConfidence;
                if s.reason.is_none() {
                    s.reason = p.reason.clone();
                }
            }
            // Earlier stages' metrics are kept; this stage's own are those
            // of this run (a stale `ncc_viirs_after` must not survive a
            // failure).
            let fresh = !s.metrics.contains_key("skipped");
            for (k, v) in &p.metrics {
                if !(fresh && REFINE_METRICS.contains(&k.as_str())) {
                    s.metrics.entry(k.clone()).or_insert(*v);
                }
            }
        }
        report(status, f, s, &mut progress, "refine")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests;
