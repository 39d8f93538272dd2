//! Learned feature matching between a synthetic render and a real photo:
//! DISK keypoints/descriptors and LightGlue matches (ONNX models run by
//! tract), followed by robust geometric filtering.
//!
//! Conventions:
//! - Image 0 is the synthetic render, image 1 the real photo (as the
//!   authors' pipeline does).
//! - Returned coordinates are pixels of the full-size images with the crate's
//!   convention: (0, 0) is the top-left corner, pixel centres at +0.5.
//! - The models see each image resized so that its long side is
//!   [`MatcherConfig::long_side`] (both up- and down-scaling), zero-padded
//!   at the bottom/right to a multiple of 16 px.
//! - The homography maps photo pixels to render pixels; the fundamental
//!   matrix satisfies `renderᵀ · F · photo = 0`. RANSAC residuals are render
//!   pixels of the full-size render.
//!
//! Architecture invariant: this is the only module that uses tract, and all
//! of it goes through `models.rs`.

mod detect;
pub mod geometry;
mod guided;
mod models;
mod output;
mod tail;

#[cfg(test)]
mod tests;

use std::path::PathBuf;
use std::time::Instant;

use image::RgbImage;

use crate::error::{Error, Result};

pub use guided::guided_match;
pub use models::{DESC_DIM, DETECTOR_FILE, MATCHER_FILE, ModelOrigin, default_models_dir};
pub use output::{MatchSummary, draw_matches_png, run_match_cli, write_matches_csv};

/// Smallest accepted image side, px, before and after resizing: the DISK
/// U-Net pools four times by 2, and NMS plus the border leave nothing of
/// a smaller image.
pub const MIN_IMAGE_PX: u32 = 32;

/// Most keypoints per image: LightGlue's N×M attention and assignment
/// matrices grow with the square (8192² f32 = 256 MB each).
pub const MAX_KEYPOINTS: usize = 8192;

/// Which robust model decides the `inlier` flag of a match.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobustModel {
    /// Photo → render homography (right for a render made from (nearly) the
    /// photo's camera position, where the two views differ by a rotation and
    /// a near-planar Earth).
    Homography,
    /// Fundamental matrix (general two-view geometry, weaker constraint).
    Fundamental,
    /// Inlier under both.
    Both,
}

/// How the DISK graph is evaluated. All three give the same keypoints and
/// descriptors (to f32 rounding); they differ in time and memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DetectorGraph {
    /// tract runs the U-Net up to its last level; that level (upsampling,
    /// InstanceNorm, PReLU, 5×5 convolution) runs in Rust, the heatmap in
    /// strips and the descriptors at the keypoints only. Fastest, least memory.
    Fused,
    /// tract runs the whole U-Net with the last convolution cut to its
    /// heatmap channel; descriptors are computed at the keypoints.
    SplitHead,
    /// The graph as in the file (dense 128-channel descriptor map:
    /// 512 MB at 1024²).
    Dense,
}

/// Matcher settings. `Default` gives the reference pipeline (LightGlue's
/// defaults for DISK, 1024 px long side, 3 px RANSAC).
#[derive(Debug, Clone)]
pub struct MatcherConfig {
    /// Long side of the image the detector sees, px (0: native size).
    pub long_side: u32,
    /// Keypoints kept per image (strongest first).
    pub max_keypoints: usize,
    /// Non-maximum suppression radius, px: a keypoint is strictly greater
    /// than every other heatmap value in its `(2r+1)²` window (2: 5×5).
    pub nms_radius: u32,
    /// Minimum heatmap logit of a keypoint.
    pub score_threshold: f32,
    /// Keypoints closer than this to an image edge are dropped, detector px
    /// (at least `nms_radius` is always applied).
    pub border_px: u32,
    /// Quadratic sub-pixel refinement of keypoint positions. The DISK
    /// reference keypoints are integer pixels; refinement only moves them by
    /// < 0.5 detector px.
    pub subpixel: bool,
    /// LightGlue match score threshold (`mscores0 > threshold`).
    pub match_threshold: f32,
    /// RANSAC inlier threshold, full-size render px.
    pub ransac_px: f64,
    /// RANSAC sample cap and confidence.
    pub ransac_max_iterations: usize,
    pub ransac_confidence: f64,
    /// RANSAC PRNG seed.
    pub seed: u64,
    /// Which model sets the inlier flags.
    pub robust_model: RobustModel,
    /// Threads for tract's matrix products (0: all available cores).
    pub threads: usize,
    /// Detect the two images concurrently (each with half the threads) when
    /// there are at least two threads and their padded detector inputs hold
    /// at most this many pixels together (0: never). Concurrency doubles the
    /// detector's peak memory: one detection at 1024² peaks at ~0.4 GB, and a
    /// whole match at 1024² measured 0.63 GB sequential, 1.04 GB concurrent.
    pub parallel_detect_max_pixels: u64,
    /// How the detector graph is evaluated (the faster modes fall back to
    /// the next simpler one when a custom model file is shaped differently).
    pub detector_graph: DetectorGraph,
    /// Rewrite LightGlue's column-wise log-softmax for speed (same maths).
    pub rewrite_lightglue: bool,
    /// Largest detector input accepted, pixels (w × h after resizing).
    pub max_detector_pixels: u64,
    /// Detector / matcher ONNX files; `None`: the defaults in
    /// [`default_models_dir`].
    pub detector_path: Option<PathBuf>,
    pub matcher_path: Option<PathBuf>,
}

impl Default for MatcherConfig {
    fn default() -> Self {
        MatcherConfig {
            long_side: 1024,
            max_keypoints: 1024,
            nms_radius: 2,
            score_threshold: 0.0,
            border_px: 2,
            subpixel: true,
            match_threshold: 0.1,
            ransac_px: 3.0,
            ransac_max_iterations: 2000,
            ransac_confidence: 0.999,
            seed: 0x1550_6e0,
            robust_model: RobustModel::Homography,
            threads: 0,
            parallel_detect_max_pixels: 1_500_000,
            detector_graph: DetectorGraph::Fused,
            rewrite_lightglue: true,
            max_detector_pixels: 2048 * 2048,
            detector_path: None,
            matcher_path: None,
        }
    }
}

impl MatcherConfig {
    fn validate(&self) -> Result<()> {
        if self.long_side != 0 && self.long_side < MIN_IMAGE_PX {
            return Err(Error::param(
                "long_side",
                format!(
                    "{} px is below the minimum of {MIN_IMAGE_PX} px",
                    self.long_side
                ),
            ));
        }
        if self.max_keypoints == 0 || self.max_keypoints > MAX_KEYPOINTS {
            return Err(Error::param(
                "max_keypoints",
                format!("{} is outside 1..={MAX_KEYPOINTS}", self.max_keypoints),
            ));
        }
        if self.nms_radius == 0 || self.nms_radius > 8 {
            return Err(Error::param(
                "nms_radius",
                format!("{} is outside 1..=8 px", self.nms_radius),
            ));
        }
        if !self.score_threshold.is_finite() || !self.match_threshold.is_finite() {
            return Err(Error::param(
                "score_threshold/match_threshold",
                "must be finite",
            ));
        }
        if !(self.ransac_px > 0.0 && self.ransac_px.is_finite()) {
            return Err(Error::param(
                "ransac_px",
                format!("{} is not a positive distance", self.ransac_px),
            ));
        }
        if !(self.ransac_confidence > 0.0 && self.ransac_confidence < 1.0) {
            return Err(Error::param("ransac_confidence", "must be in (0, 1)"));
        }
        Ok(())
    }

    fn resolved_threads(&self) -> usize {
        if self.threads > 0 {
            self.threads
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        }
    }
}

/// Keypoints and descriptors of one image.
#[derive(Debug, Clone)]
pub struct Features {
    /// Keypoints in detector pixel indices (x = column, y = row of the
    /// resized image, centres at integer values: the models' convention).
    pub keypoints_det: Vec<[f32; 2]>,
    /// Heatmap logits of the keypoints.
    pub scores: Vec<f32>,
    /// L2-normalised descriptors, row-major `[len, DESC_DIM]`.
    pub descriptors: Vec<f32>,
    /// Full-size image `(width, height)`, px.
    pub image_size: (u32, u32),
    /// Size of the (unpadded) image the detector saw, px.
    pub detector_size: (u32, u32),
    /// Why there are no keypoints, when that is known in advance.
    pub note: Option<String>,
}

impl Features {
    pub fn len(&self) -> usize {
        self.keypoints_det.len()
    }
    pub fn is_empty(&self) -> bool {
        self.keypoints_det.is_empty()
    }
    /// Keypoint `i` in full-size pixels (+0.5 centre convention).
    pub fn keypoint_px(&self, i: usize) -> (f64, f64) {
        let [x, y] = self.keypoints_det[i];
        let sx = f64::from(self.image_size.0) / f64::from(self.detector_size.0);
        let sy = f64::from(self.image_size.1) / f64::from(self.detector_size.1);
        ((f64::from(x) + 0.5) * sx, (f64::from(y) + 0.5) * sy)
    }
    /// Descriptor `i` (unit length).
    pub fn descriptor(&self, i: usize) -> &[f32] {
        &self.descriptors[i * DESC_DIM..(i + 1) * DESC_DIM]
    }
}

/// One correspondence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Full-size photo pixel (+0.5 centre convention).
    pub photo_xy: (f64, f64),
    /// Full-size render pixel (+0.5 centre convention).
    pub render_xy: (f64, f64),
    /// LightGlue match probability (`mscores0`), or descriptor cosine for
    /// guided matches.
    pub score: f32,
    /// Consistent with the robust model.
    pub inlier: bool,
}

/// Wall-clock seconds spent in each stage of [`Matcher::match_images`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MatchTimings {
    pub detect_s: f64,
    pub lightglue_s: f64,
    pub geometry_s: f64,
}

/// Matches between a render and a photo with their geometric diagnostics.
/// An empty or weak result is not an error: `note` says why it is empty.
#[derive(Debug, Clone, Default)]
pub struct MatchSet {
    pub matches: Vec<Match>,
    /// Photo px → render px (full size), from RANSAC on the matches.
    pub homography: Option<[[f64; 3]; 3]>,
    /// `renderᵀ · F · photo = 0` (full-size pixels, unit Frobenius norm).
    pub fundamental: Option<[[f64; 3]; 3]>,
    /// Matches flagged `inlier` (by [`MatcherConfig::robust_model`]).
    pub inlier_count: usize,
    pub homography_inliers: usize,
    pub fundamental_inliers: usize,
    /// RMS transfer error of the homography inliers, render px.
    pub homography_rms_px: f64,
    pub render_keypoints: usize,
    pub photo_keypoints: usize,
    /// Why the set is empty or has no model, when it is.
    pub note: Option<String>,
    pub timings: MatchTimings,
}

fn to_array(m: &nalgebra::Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

/// Flags `matches` as inliers of a RANSAC homography/fundamental matrix
/// (photo → render) and fills the geometric fields of a [`MatchSet`].
pub fn filter_matches(matches: &mut [Match], cfg: &MatcherConfig, set: &mut MatchSet) {
    let params = geometry::RansacParams {
        threshold_px: cfg.ransac_px,
        confidence: cfg.ransac_confidence,
        max_iterations: cfg.ransac_max_iterations,
        seed: cfg.seed,
    };
    let src: Vec<(f64, f64)> = matches.iter().map(|m| m.photo_xy).collect();
    let dst: Vec<(f64, f64)> = matches.iter().map(|m| m.render_xy).collect();
    let h = geometry::ransac_homography(&src, &dst, &params);
    let f = geometry::ransac_fundamental(&src, &dst, &params);
    set.homography = h.as_ref().map(|h| to_array(&h.model));
    set.homography_inliers = h.as_ref().map_or(0, |h| h.inlier_count);
    set.homography_rms_px = h.as_ref().map_or(0.0, |h| h.rms_px);
    set.fundamental = f.as_ref().map(|f| to_array(&f.model));
    set.fundamental_inliers = f.as_ref().map_or(0, |f| f.inlier_count);
    for (i, m) in matches.iter_mut().enumerate() {
        let hi = h.as_ref().is_some_and(|h| h.inliers[i]);
        let fi = f.as_ref().is_some_and(|f| f.inliers[i]);
        m.inlier = match cfg.robust_model {
            RobustModel::Homography => hi,
            RobustModel::Fundamental => fi,
            RobustModel::Both => hi && fi,
        };
    }
    set.inlier_count = matches.iter().filter(|m| m.inlier).count();
    let missing = match cfg.robust_model {
        RobustModel::Homography => h.is_none().then_some("homography"),
        RobustModel::Fundamental => f.is_none().then_some("fundamental matrix"),
        RobustModel::Both => {
            (h.is_none() || f.is_none()).then_some("homography and fundamental matrix")
        }
    };
    if let (Some(what), None) = (missing, &set.note) {
        set.note = Some(format!(
            "no plausible {what} fits the {} matches (a homography needs 4 and a fundamental \
             matrix 8 consistent matches in general position; folded, mirrored or collapsed \
             homographies are refused)",
            matches.len()
        ));
    }
}

/// DISK + LightGlue with their plans, loaded once.
pub struct Matcher {
    cfg: MatcherConfig,
    detector: models::Detector,
    lightglue: models::LightGlue,
    /// Thread pools: all threads, and half of them for concurrent detections.
    full: models::Pool,
    half: models::Pool,
    threads: usize,
}

impl std::fmt::Debug for Matcher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Matcher")
            .field("detector", &self.detector.path)
            .field("matcher", &self.lightglue.path)
            .field("threads", &self.threads)
            .finish()
    }
}

impl Matcher {
    /// Loads and verifies both models (sha256 or signature) and optimises
    /// LightGlue. Detector plans are built per image size on first use.
    pub fn new(cfg: MatcherConfig) -> Result<Matcher> {
        cfg.validate()?;
        let dir = default_models_dir();
        let dpath = cfg
            .detector_path
            .clone()
            .unwrap_or_else(|| dir.join(DETECTOR_FILE));
        let mpath = cfg
            .matcher_path
            .clone()
            .unwrap_or_else(|| dir.join(MATCHER_FILE));
        let detector = models::Detector::load(&dpath, cfg.detector_graph)?;
        let lightglue = models::LightGlue::load(&mpath, cfg.rewrite_lightglue)?;
        let threads = cfg.resolved_threads();
        Ok(Matcher {
            full: models::Pool::new(threads)?,
            half: models::Pool::new(threads / 2)?,
            threads,
            cfg,
            detector,
            lightglue,
        })
    }

    pub fn config(&self) -> &MatcherConfig {
        &self.cfg
    }

    /// How the two model files were recognised (detector, matcher).
    pub fn model_origins(&self) -> (&ModelOrigin, &ModelOrigin) {
        (&self.detector.origin, &self.lightglue.origin)
    }

    /// Number of LightGlue nodes rewritten at load.
    pub fn lightglue_rewrites(&self) -> usize {
        self.lightglue.rewritten
    }

    /// How the detector graph is evaluated (after any fallback).
    pub fn detector_graph(&self) -> DetectorGraph {
        self.detector.graph()
    }

    /// Keypoints and descriptors of an image. An image whose pixels are all
    /// equal gives no keypoints (and a `note`) without running the network.
    pub fn detect(&self, img: &RgbImage) -> Result<Features> {
        self.detect_with(img, "image", &self.full, self.cfg.long_side)
    }

    fn detect_with(
        &self,
        img: &RgbImage,
        name: &str,
        pool: &models::Pool,
        long_side: u32,
    ) -> Result<Features> {
        let (w, h) = img.dimensions();
        if w < MIN_IMAGE_PX || h < MIN_IMAGE_PX {
            return Err(Error::param(
                name,
                format!(
                    "{w}x{h} px is smaller than the detector's minimum of {MIN_IMAGE_PX} px a side"
                ),
            ));
        }
        let (wd, hd) = detect::detector_size(w, h, long_side);
        if wd < MIN_IMAGE_PX || hd < MIN_IMAGE_PX {
            return Err(Error::param(
                name,
                format!(
                    "{w}x{h} px resized to a {long_side} px long side is {wd}x{hd} px, below the \
                     detector's minimum of {MIN_IMAGE_PX} px a side (aspect ratio too extreme)"
                ),
            ));
        }
        let pixels = u64::from(detect::padded(wd)) * u64::from(detect::padded(hd));
        if pixels > self.cfg.max_detector_pixels {
            return Err(Error::Limits {
                message: format!(
                    "{name}: detector input {wd}x{hd} px exceeds max_detector_pixels = {} \
                     (lower long_side)",
                    self.cfg.max_detector_pixels
                ),
            });
        }
        let mut feats = Features {
            keypoints_det: Vec::new(),
            scores: Vec::new(),
            descriptors: Vec::new(),
            image_size: (w, h),
            detector_size: (wd, hd),
            note: None,
        };
        if detect::is_uniform(img) {
            feats.note = Some(format!(
                "{name} is uniform (all pixels equal): nothing to detect"
            ));
            return Ok(feats);
        }
        let (input, hp, wp) = detect::prepare_input(img, wd, hd);
        let out = self.detector.run(input, hp, wp, &pool.executor)?;
        let params = detect::KeypointParams {
            max_keypoints: self.cfg.max_keypoints,
            nms_radius: self.cfg.nms_radius as usize,
            score_threshold: self.cfg.score_threshold,
            border_px: self.cfg.border_px as usize,
        };
        let (heat, stride, peaks, mut desc) =
            self.heat_and_descriptors(&out, hp, wp, wd, hd, &params, pool)?;
        detect::l2_normalise_rows(&mut desc, DESC_DIM);
        let heat = &heat[..];
        feats.keypoints_det = peaks
            .iter()
            .map(|p| {
                if self.cfg.subpixel {
                    detect::refine_peak(heat, stride, p)
                } else {
                    [p.x as f32, p.y as f32]
                }
            })
            .collect();
        feats.scores = peaks.iter().map(|p| p.score).collect();
        feats.descriptors = desc;
        if feats.is_empty() {
            feats.note = Some(format!(
                "{name}: no heatmap maximum above {} (featureless image?)",
                self.cfg.score_threshold
            ));
        }
        Ok(feats)
    }

    /// Heatmap (with its row stride), selected peaks and raw descriptors from
    /// the detector outputs, by detector mode.
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn heat_and_descriptors(
        &self,
        out: &models::DetectorOutput,
        hp: usize,
        wp: usize,
        wd: u32,
        hd: u32,
        params: &detect::KeypointParams,
        pool: &models::Pool,
    ) -> Result<(Vec<f32>, usize, Vec<detect::Peak>, Vec<f32>)> {
        let path = &self.detector.path;
        let slice = |t: &tract_onnx::prelude::Tensor| -> Result<Vec<f32>> {
            let v = t.to_plain_array_view::<f32>().map_err(|e| Error::Model {
                path: path.clone(),
                message: format!("reading an output: {e:#}"),
            })?;
            Ok(v.iter().copied().collect())
        };
        let (wd, hd) = (wd as usize, hd as usize);
        match &self.detector.mode {
            models::DetectorMode::Fused(tail) => {
                // Keep the outputs borrowed: U and S are large.
                let err = |e: tract_onnx::prelude::TractError| Error::Model {
                    path: path.clone(),
                    message: format!("reading an output: {e:#}"),
                };
                let up = out.first.to_plain_array_view::<f32>().map_err(err)?;
                let skip = out.second.to_plain_array_view::<f32>().map_err(err)?;
                let (Some(up), Some(skip)) = (up.as_slice(), skip.as_slice()) else {
                    return Err(Error::Model {
                        path: path.clone(),
                        message: "detector outputs are not contiguous".into(),
                    });
                };
                let inp = tail::TailInput { up, skip, hp, wp };
                let st = tail.stats(&inp, pool.rayon.as_deref());
                let heat = tail.heatmap(&inp, &st, hd, wd, pool.rayon.as_deref());
                let peaks = detect::select_peaks(&heat, wd, wd, hd, params);
                let desc = tail.descriptors(&inp, &st, &peaks);
                Ok((heat, wd, peaks, desc))
            }
            mode => {
                let heat = slice(&out.first)?;
                let peaks = detect::select_peaks(&heat, wp, wd, hd, params);
                let map = out
                    .second
                    .to_plain_array_view::<f32>()
                    .map_err(|e| Error::Model {
                        path: path.clone(),
                        message: format!("reading an output: {e:#}"),
                    })?;
                let Some(map) = map.as_slice() else {
                    return Err(Error::Model {
                        path: path.clone(),
                        message: "descriptor map is not contiguous".into(),
                    });
                };
                let desc = match mode {
                    models::DetectorMode::SplitHead(head) => {
                        detect::sample_head(map, hp, wp, head, &peaks)
                    }
                    _ => detect::sample_dense(map, hp, wp, &peaks),
                };
                Ok((heat, wp, peaks, desc))
            }
        }
    }

    /// Padded detector pixels for an image (0 when it will be rejected).
    fn padded_pixels(&self, img: &RgbImage, long_side: u32) -> u64 {
        let (w, h) = img.dimensions();
        let (wd, hd) = detect::detector_size(w, h, long_side);
        u64::from(detect::padded(wd)) * u64::from(detect::padded(hd))
    }

    /// Detects the render and the photo, concurrently when there are at least
    /// two threads and the pair is small enough
    /// ([`MatcherConfig::parallel_detect_max_pixels`]).
    pub fn detect_pair(&self, render: &RgbImage, photo: &RgbImage) -> Result<(Features, Features)> {
        self.detect_pair_at(render, photo, self.cfg.long_side)
    }

    /// [`Matcher::detect_pair`] with the detector's long side given
    /// (0: native size) instead of [`MatcherConfig::long_side`].
    pub fn detect_pair_at(
        &self,
        render: &RgbImage,
        photo: &RgbImage,
        long_side: u32,
    ) -> Result<(Features, Features)> {
        let pixels = self.padded_pixels(render, long_side) + self.padded_pixels(photo, long_side);
        if self.threads >= 2 && pixels <= self.cfg.parallel_detect_max_pixels {
            let (r, p) = std::thread::scope(|s| {
                let r = s.spawn(|| self.detect_with(render, "render", &self.half, long_side));
                let p = self.detect_with(photo, "photo", &self.half, long_side);
                (r.join(), p)
            });
            let r = r.map_err(|_| Error::Model {
                path: self.detector.path.clone(),
                message: "the render's detection thread panicked".into(),
            })?;
            Ok((r?, p?))
        } else {
            Ok((
                self.detect_with(render, "render", &self.full, long_side)?,
                self.detect_with(photo, "photo", &self.full, long_side)?,
            ))
        }
    }

    /// LightGlue matches between the render's features (`f0`, image 0) and
    /// the photo's (`f1`, image 1): mutual best matches with score above the
    /// threshold, in full-size pixels, all flagged `inlier = false`. Empty
    /// when either side has no keypoints.
    pub fn match_features(&self, f0: &Features, f1: &Features) -> Result<Vec<Match>> {
        if f0.is_empty() || f1.is_empty() {
            return Ok(Vec::new());
        }
        let k0 =
            detect::normalise_keypoints(&f0.keypoints_det, f0.detector_size.0, f0.detector_size.1);
        let k1 =
            detect::normalise_keypoints(&f1.keypoints_det, f1.detector_size.0, f1.detector_size.1);
        let out = self.lightglue.run(
            &k0,
            &f0.descriptors,
            &k1,
            &f1.descriptors,
            &self.full.executor,
        )?;
        Ok(out
            .matches0
            .iter()
            .zip(&out.mscores0)
            .enumerate()
            .filter(|(_, (j, s))| **j >= 0 && **s > self.cfg.match_threshold)
            .map(|(i, (&j, &s))| Match {
                render_xy: f0.keypoint_px(i),
                photo_xy: f1.keypoint_px(j as usize),
                score: s,
                inlier: false,
            })
            .collect())
    }

    /// The whole pipeline: detect both, match with LightGlue, flag inliers.
    pub fn match_images(&self, render: &RgbImage, photo: &RgbImage) -> Result<MatchSet> {
        self.match_images_at(render, photo, self.cfg.long_side)
    }

    /// [`Matcher::match_images`] with the detector's long side given (0:
    /// native size) instead of [`MatcherConfig::long_side`]: the scale at
    /// which a pair matches best depends on how sharp the render is.
    pub fn match_images_at(
        &self,
        render: &RgbImage,
        photo: &RgbImage,
        long_side: u32,
    ) -> Result<MatchSet> {
        if long_side != 0 && long_side < MIN_IMAGE_PX {
            return Err(Error::param(
                "long_side",
                format!("{long_side} px is below the detector's minimum of {MIN_IMAGE_PX} px"),
            ));
        }
        let t0 = Instant::now();
        let (f0, f1) = self.detect_pair_at(render, photo, long_side)?;
        let t1 = Instant::now();
        let mut set = MatchSet {
            render_keypoints: f0.len(),
            photo_keypoints: f1.len(),
            note: f0.note.clone().or_else(|| f1.note.clone()),
            ..Default::default()
        };
        let mut matches = self.match_features(&f0, &f1)?;
        let t2 = Instant::now();
        if matches.is_empty() && set.note.is_none() {
            set.note = Some("LightGlue found no match above the score threshold".into());
        }
        filter_matches(&mut matches, &self.cfg, &mut set);
        set.matches = matches;
        set.timings = MatchTimings {
            detect_s: (t1 - t0).as_secs_f64(),
            lightglue_s: (t2 - t1).as_secs_f64(),
            geometry_s: t2.elapsed().as_secs_f64(),
        };
        Ok(set)
    }

    /// Raw LightGlue outputs for already normalised inputs (tests, benches).
    #[doc(hidden)]
    pub fn run_lightglue_raw(
        &self,
        kpts0: &[f32],
        desc0: &[f32],
        kpts1: &[f32],
        desc1: &[f32],
    ) -> Result<(Vec<i64>, Vec<f32>, Vec<f32>)> {
        let o = self
            .lightglue
            .run(kpts0, desc0, kpts1, desc1, &self.full.executor)?;
        Ok((o.matches0, o.mscores0, o.scores))
    }

    /// Per-op timing tables of the detector on `img` (at its native size)
    /// and of LightGlue on two feature sets. For profiling only.
    #[doc(hidden)]
    pub fn profile(&self, img: &RgbImage, f0: &Features, f1: &Features) -> Result<String> {
        let (wd, hd) = img.dimensions();
        let (input, hp, wp) = detect::prepare_input(img, wd, hd);
        let det = self.detector.profile(&input, hp, wp, &self.full.executor)?;
        let t = Instant::now();
        let n = self.detect(img)?.len();
        let det = format!(
            "{det}whole detect() incl. Rust tail, NMS, descriptors: {:.3} s wall ({n} keypoints)\n",
            t.elapsed().as_secs_f64()
        );
        let k0 =
            detect::normalise_keypoints(&f0.keypoints_det, f0.detector_size.0, f0.detector_size.1);
        let k1 =
            detect::normalise_keypoints(&f1.keypoints_det, f1.detector_size.0, f1.detector_size.1);
        let lg = self.lightglue.profile(
            &k0,
            &f0.descriptors,
            &k1,
            &f1.descriptors,
            &self.full.executor,
        )?;
        Ok(format!(
            "detector {wd}x{hd} ({:?}):\n{det}LightGlue N={} M={}:\n{lg}",
            self.detector.graph(),
            f0.len(),
            f1.len()
        ))
    }

    /// The detector's cropped heatmap for an image already at detector size
    /// (tests, benches): `[hd · wd]` row-major.
    #[doc(hidden)]
    pub fn heatmap_raw(&self, img: &RgbImage) -> Result<Vec<f32>> {
        let (wd, hd) = img.dimensions();
        let (input, hp, wp) = detect::prepare_input(img, wd, hd);
        let out = self.detector.run(input, hp, wp, &self.full.executor)?;
        let params = detect::KeypointParams {
            max_keypoints: 1,
            nms_radius: 2,
            score_threshold: f32::INFINITY,
            border_px: 2,
        };
        let (heat, stride, _, _) =
            self.heat_and_descriptors(&out, hp, wp, wd, hd, &params, &self.full)?;
        Ok((0..hd as usize)
            .flat_map(|y| heat[y * stride..y * stride + wd as usize].iter().copied())
            .collect())
    }
}
