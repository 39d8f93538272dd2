//! Blind pointing: the camera rotation of a photo from its pixels, its
//! EXIF intrinsics and the ISS position alone — no search window.
//!
//! The camera centre is known (SGP4), so the unknown is a rotation: a star
//! tracker's *lost-in-space* problem, with the Earth's lights as the sky.
//! Both the photo and the reference are turned into the same kind of
//! picture — log-luminance with its large scales removed, at one angular
//! resolution — and compared by normalised cross-correlation (NCC):
//!
//! 1. [`photo`]: the photo at the working angular resolution, its
//!    light sources (for the "no usable lights" status) and a mask.
//! 2. [`sky`]: the reference as seen from the camera centre over the whole
//!    visible Earth disc (a Lambert azimuthal equal-area map around the
//!    nadir: the "catalogue", one per frame, ~10 ms).
//! 3. [`limb`]: where the photo shows the Earth's limb, the limb fixes the
//!    nadir in the camera frame (two of the three angles); the third is a
//!    scan about the nadir.
//! 4. [`polar`]: otherwise (and as well) every boresight of a spherical grid
//!    over the reachable part of the sky is scored at every roll at once: the
//!    sky around the boresight and the photo around its centre are resampled
//!    on the same polar grid, so that roll is a circular shift, and the
//!    masked NCC over all shifts is one FFT correlation.
//! 5. [`polish`]: the best distinct candidates are refined by a pattern
//!    search of the NCC at a finer resolution, ranked, and returned with a
//!    significance against the search's own score distribution.
//!
//! What the solver returns is a ranked list of [`Hypothesis`]es; the
//! pipeline verifies the best few with the learned matcher (render → match
//! → camera fit) and keeps the one with the most verified inliers. A frame
//! without usable lights gets [`BlindOutcome::NoPointing`] with the reason,
//! never a confident wrong pointing.
//!
//! Conventions: the camera frame is the project's (x right, y up, looking
//! along −z); rotations are camera → ECEF (`rot_cam_to_ecef`, columns are
//! the camera axes in ECEF); angles are radians inside, degrees only in
//! [`BlindConfig`] (the configuration's edge) and in reports.

pub mod limb;
pub mod photo;
pub mod polar;
pub mod polish;
pub mod sky;

use glam::{DMat3, DVec3};
use image::RgbImage;

use crate::camera::Intrinsics;
use crate::earth::EarthModel;
use crate::texture::Texture;
use crate::{Error, Result};

/// Settings of the blind solver (`[blind]` in `exp.toml`; degrees at this edge).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BlindConfig {
    /// Long side of the photo at the search's working resolution, px
    /// (the working angular pixel is the photo's field of view / this,
    /// but never finer than [`BlindConfig::min_pixel_deg`]).
    pub search_long_side: u32,
    /// Long side at which candidates are polished and ranked, px.
    pub polish_long_side: u32,
    /// Finest working angular pixel, degrees (the reference's texels seen
    /// from the ISS are no finer than this is useful for).
    pub min_pixel_deg: f64,
    /// Largest angle between the boresight and the nadir searched, degrees.
    pub max_off_nadir_deg: f64,
    /// Distinct candidates polished (after the search).
    pub candidates: usize,
    /// Hypotheses returned, best first.
    pub hypotheses: usize,
    /// Two candidates closer than this are the same, degrees.
    pub distinct_deg: f64,
    /// Fewest light sources a photo needs to be solved.
    pub min_light_sources: usize,
    /// Use the Earth's limb when the photo shows it.
    pub use_limb: bool,
    /// Tangent height of the photo's bright limb edge (the top of the
    /// airglow layer), km.
    pub limb_height_km: f64,
}

impl Default for BlindConfig {
    fn default() -> Self {
        BlindConfig {
            search_long_side: 64,
            polish_long_side: 128,
            min_pixel_deg: 0.35,
            max_off_nadir_deg: 80.0,
            candidates: 12,
            hypotheses: 6,
            distinct_deg: 4.0,
            min_light_sources: 6,
            use_limb: true,
            limb_height_km: 80.0,
        }
    }
}

impl BlindConfig {
    /// Check every field.
    pub fn validate(&self) -> Result<()> {
        let bad = |k: &str, m: String| Err(Error::param(format!("[blind] {k}"), m));
        if !(16..=512).contains(&self.search_long_side) {
            return bad(
                "search_long_side",
                format!("{} px is outside 16..=512", self.search_long_side),
            );
        }
        if !(32..=1024).contains(&self.polish_long_side) {
            return bad(
                "polish_long_side",
                format!("{} px is outside 32..=1024", self.polish_long_side),
            );
        }
        if !(self.min_pixel_deg.is_finite()
            && self.min_pixel_deg > 0.0
            && self.min_pixel_deg <= 5.0)
        {
            return bad(
                "min_pixel_deg",
                format!("{} is outside (0, 5]", self.min_pixel_deg),
            );
        }
        if !(self.max_off_nadir_deg.is_finite()
            && self.max_off_nadir_deg > 0.0
            && self.max_off_nadir_deg <= 90.0)
        {
            return bad(
                "max_off_nadir_deg",
                format!("{} is outside (0, 90]", self.max_off_nadir_deg),
            );
        }
        if self.candidates == 0 || self.candidates > 200 {
            return bad(
                "candidates",
                format!("{} is outside 1..=200", self.candidates),
            );
        }
        if self.hypotheses == 0 || self.hypotheses > self.candidates {
            return bad(
                "hypotheses",
                format!(
                    "{} is outside 1..=candidates ({})",
                    self.hypotheses, self.candidates
                ),
            );
        }
        if !(self.distinct_deg.is_finite() && self.distinct_deg > 0.0 && self.distinct_deg < 90.0) {
            return bad(
                "distinct_deg",
                format!("{} is outside (0, 90)", self.distinct_deg),
            );
        }
        if !(self.limb_height_km.is_finite() && (0.0..=300.0).contains(&self.limb_height_km)) {
            return bad(
                "limb_height_km",
                format!("{} is outside [0, 300]", self.limb_height_km),
            );
        }
        Ok(())
    }
}

/// Where the camera was: everything about the frame but its rotation.
#[derive(Clone, Copy, Debug)]
pub struct View {
    /// Nominal intrinsics (EXIF focal length, sensor table), full photo size.
    pub intrinsics: Intrinsics,
    pub earth: EarthModel,
    /// ISS position, ECEF metres.
    pub position_ecef_m: DVec3,
}

/// How a hypothesis was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The limb fixed the nadir; a scan about it found the rest.
    Limb,
    /// The boresight/roll search over the whole reachable sky.
    Search,
    /// A neighbouring frame's rotation, polished ([`track`]).
    Track,
}

/// One candidate rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hypothesis {
    /// Camera → ECEF (columns: camera x right, y up, z backwards).
    pub rot_cam_to_ecef: DMat3,
    /// NCC of the photo and the reference at the polish resolution.
    pub ncc: f64,
    /// (ncc − median) / robust spread of the search's per-boresight best
    /// scores: how far above chance this candidate stands.
    pub significance: f64,
    pub source: Source,
}

impl Hypothesis {
    /// The view axis (the direction the camera looks), unit ECEF.
    pub fn boresight_ecef(&self) -> DVec3 {
        -self.rot_cam_to_ecef.z_axis
    }
}

/// What the solver found out about the photo on its way.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Diagnostics {
    /// Light sources found in the photo (compact bright spots).
    pub light_sources: usize,
    /// Working angular pixel of the search and of the polish, degrees.
    pub search_pixel_deg: f64,
    pub polish_pixel_deg: f64,
    /// Boresights scored by the search.
    pub boresights: usize,
    /// Limb fit, when the photo shows the limb: inlier edge points, RMS
    /// residual (degrees) and the radial distortion it implied.
    pub limb_points: Option<usize>,
    pub limb_rms_deg: Option<f64>,
    pub limb_k1: Option<f64>,
    /// Median and robust spread of the search's per-boresight best NCC.
    pub search_median_ncc: f64,
    pub search_spread_ncc: f64,
    /// Wall time of each phase, milliseconds: photo preparation and limb,
    /// sky maps, boresight search, limb scan, polish.
    pub timings_ms: [f64; 5],
}

/// The solver's answer.
#[derive(Clone, Debug, PartialEq)]
pub enum BlindOutcome {
    /// Hypotheses, best first (at least one).
    Solved(Vec<Hypothesis>),
    /// The photo cannot be solved; the reason says why (for the frame's
    /// status), e.g. "3 light sources found, 6 needed".
    NoPointing(String),
}

/// [`solve`]'s result.
#[derive(Clone, Debug, PartialEq)]
pub struct BlindSolution {
    pub outcome: BlindOutcome,
    pub diagnostics: Diagnostics,
}

impl BlindSolution {
    /// The hypotheses (empty when there is no pointing).
    pub fn hypotheses(&self) -> &[Hypothesis] {
        match &self.outcome {
            BlindOutcome::Solved(h) => h,
            BlindOutcome::NoPointing(_) => &[],
        }
    }
}

/// The working angular pixel (radians) for a photo of `k` at `long_side`
/// pixels along its long side, never finer than `min_pixel_rad`.
pub fn working_pixel_rad(k: &Intrinsics, long_side: u32, min_pixel_rad: f64) -> f64 {
    let f = k.focal_px();
    let long = k.width_px.max(k.height_px) as f64;
    let fov = 2.0 * (0.5 * long / f).atan();
    (fov / long_side.max(1) as f64).max(min_pixel_rad)
}

/// The reference seen from one camera centre at the two working
/// resolutions of a photo's intrinsics: what [`solve_with`] compares the
/// photo with. Building it is a few tens of milliseconds; a caller solving
/// several photos from the same place (or benchmarking) can keep it.
#[derive(Clone, Debug)]
pub struct Catalogue {
    pub geometry: sky::Geometry,
    /// At the search's and at the polish's working pixel.
    pub coarse: sky::SkyMap,
    pub fine: sky::SkyMap,
    /// The intrinsics (size, focal length) it was made for.
    pub intrinsics: Intrinsics,
}

/// Working pixels (search, polish) of a photo with intrinsics `k`, radians.
pub fn working_pixels(k: &Intrinsics, cfg: &BlindConfig) -> (f64, f64) {
    let min_px = cfg.min_pixel_deg.to_radians();
    let a_search = working_pixel_rad(k, cfg.search_long_side, min_px);
    let a_polish = working_pixel_rad(k, cfg.polish_long_side, min_px * 0.5).min(a_search);
    (a_search, a_polish)
}

/// The [`Catalogue`] of `view` (its intrinsics set the resolutions).
pub fn catalogue(view: &View, texture: &Texture, cfg: &BlindConfig) -> Result<Catalogue> {
    cfg.validate()?;
    view.intrinsics.validate()?;
    let (a_search, a_polish) = working_pixels(&view.intrinsics, cfg);
    let geometry = sky::Geometry::new(&view.earth, view.position_ecef_m)?;
    Ok(Catalogue {
        geometry,
        coarse: sky::SkyMap::render(&geometry, &view.earth, texture, a_search)?,
        fine: sky::SkyMap::render(&geometry, &view.earth, texture, a_polish)?,
        intrinsics: view.intrinsics,
    })
}

/// Find the camera rotation of `photo` (see the module docs): the
/// [`catalogue`] of `view`, then [`solve_with`].
///
/// `texture` is the night-lights reference. Returns the hypotheses (best
/// first) or the reason the photo cannot be solved; errors only for invalid
/// settings or inputs (a photo whose size disagrees with `view.intrinsics`).
pub fn solve(
    photo: &RgbImage,
    view: &View,
    texture: &Texture,
    cfg: &BlindConfig,
) -> Result<BlindSolution> {
    let t0 = std::time::Instant::now();
    let cat = catalogue(view, texture, cfg)?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut sol = solve_with(photo, view, &cat, cfg)?;
    sol.diagnostics.timings_ms[1] = ms;
    Ok(sol)
}

/// [`solve`] against a catalogue made for `view` (same position and
/// intrinsics).
pub fn solve_with(
    photo: &RgbImage,
    view: &View,
    cat: &Catalogue,
    cfg: &BlindConfig,
) -> Result<BlindSolution> {
    cfg.validate()?;
    view.intrinsics.validate()?;
    let k = &view.intrinsics;
    check_photo_size(photo, k)?;
    if (
        cat.intrinsics.width_px,
        cat.intrinsics.height_px,
        cat.intrinsics.focal_m,
    ) != (k.width_px, k.height_px, k.focal_m)
        || (cat.geometry.position_ecef_m - view.position_ecef_m).length() > 1.0
    {
        return Err(Error::param(
            "blind catalogue",
            "made for another camera position or intrinsics",
        ));
    }
    let mut lap = {
        let mut last = std::time::Instant::now();
        move || {
            let now = std::time::Instant::now();
            let ms = (now - last).as_secs_f64() * 1e3;
            last = now;
            ms
        }
    };
    let linear = photo::LinearPhoto::from_rgb(photo);
    let (a_search, a_polish) = working_pixels(k, cfg);
    let mut diag = Diagnostics {
        search_pixel_deg: a_search.to_degrees(),
        polish_pixel_deg: a_polish.to_degrees(),
        ..Default::default()
    };
    let geom = &cat.geometry;

    // The limb, when the photo shows it: the nadir in the camera frame.
    let limb = if cfg.use_limb {
        limb::fit_limb(&linear, k, geom, cfg.limb_height_km * 1e3)
    } else {
        None
    };
    if let Some(l) = &limb {
        diag.limb_points = Some(l.inliers);
        diag.limb_rms_deg = Some(l.rms_rad.to_degrees());
        diag.limb_k1 = Some(l.k1);
    }
    let k_work = Intrinsics {
        k1: limb.as_ref().map_or(k.k1, |l| l.k1),
        ..*k
    };

    // The photo at the polish resolution (light sources are counted there).
    let earth_cone = limb.as_ref().map(|l| (l.nadir_cam, geom.limb_angle_rad));
    let fine = photo::WorkImage::new(&linear, &k_work, a_polish, earth_cone)?;
    diag.light_sources = fine.light_sources;
    if fine.light_sources < cfg.min_light_sources {
        diag.timings_ms[0] = lap();
        return Ok(BlindSolution {
            outcome: BlindOutcome::NoPointing(format!(
                "{} light sources found, {} needed",
                fine.light_sources, cfg.min_light_sources
            )),
            diagnostics: diag,
        });
    }
    let coarse = photo::WorkImage::new(&linear, &k_work, a_search, earth_cone)?;
    diag.timings_ms[0] = lap();

    // Candidates: the limb scan and the boresight/roll search.
    let mut cands: Vec<polish::Candidate> = Vec::new();
    let search = polar::search(
        &coarse,
        &cat.coarse,
        geom,
        cfg.max_off_nadir_deg.to_radians(),
        cfg.candidates,
        cfg.distinct_deg.to_radians(),
    )?;
    diag.timings_ms[2] = lap();
    diag.boresights = search.boresights;
    diag.search_median_ncc = search.median_ncc;
    diag.search_spread_ncc = search.spread_ncc;
    if let Some(l) = &limb {
        cands.extend(limb::scan_about_nadir(
            &coarse,
            &cat.coarse,
            geom,
            l,
            cfg.candidates,
        ));
    }
    diag.timings_ms[3] = lap();
    cands.extend(search.candidates);

    // Polish every candidate at the search resolution, then the best
    // distinct ones at the fine resolution; rank, keep the distinct best.
    let distinct = cfg.distinct_deg.to_radians();
    let rough = polish::polish_all(&coarse, &cat.coarse, &cands, a_search);
    let short = polish::distinct_best(rough, distinct, cfg.hypotheses + 2);
    let polished = polish::polish_all(&fine, &cat.fine, &short, a_polish);
    let ranked = polish::distinct_best(polished, distinct, cfg.hypotheses);
    diag.timings_ms[4] = lap();
    if ranked.is_empty() {
        return Ok(BlindSolution {
            outcome: BlindOutcome::NoPointing(
                "no rotation puts the photo on the visible Earth".to_string(),
            ),
            diagnostics: diag,
        });
    }
    let hyps = ranked
        .into_iter()
        .map(|c| Hypothesis {
            rot_cam_to_ecef: c.rot_cam_to_ecef,
            ncc: c.ncc,
            significance: if search.spread_ncc > 0.0 {
                (c.ncc - search.median_ncc) / search.spread_ncc
            } else {
                0.0
            },
            source: c.source,
        })
        .collect();
    Ok(BlindSolution {
        outcome: BlindOutcome::Solved(hyps),
        diagnostics: diag,
    })
}

/// Follow a camera from a predicted rotation (a neighbouring frame's): the
/// prediction polished by the NCC pattern search at the fine resolution,
/// with its NCC. The caller compares that NCC with the neighbour's to
/// decide whether the track holds. `view.intrinsics` should carry the
/// timelapse's fitted lens (focal length, k1).
pub fn track(
    photo: &RgbImage,
    view: &View,
    cat: &Catalogue,
    cfg: &BlindConfig,
    predicted_rot_cam_to_ecef: DMat3,
) -> Result<Hypothesis> {
    let fine = fine_image(photo, view, cfg)?;
    let (_, a_polish) = working_pixels(&view.intrinsics, cfg);
    let start = polish::Candidate {
        rot_cam_to_ecef: predicted_rot_cam_to_ecef,
        ncc: 0.0,
        source: Source::Track,
    };
    let c = polish::polish(&fine, &cat.fine, &start, a_polish);
    Ok(Hypothesis {
        rot_cam_to_ecef: c.rot_cam_to_ecef,
        ncc: c.ncc,
        significance: 0.0,
        source: Source::Track,
    })
}

/// The NCC of the photo and the reference at the fine resolution for one
/// rotation (what [`track`] compares against).
pub fn score(
    photo: &RgbImage,
    view: &View,
    cat: &Catalogue,
    cfg: &BlindConfig,
    rot_cam_to_ecef: DMat3,
) -> Result<f64> {
    let fine = fine_image(photo, view, cfg)?;
    Ok(polish::ncc(&fine, &cat.fine, &rot_cam_to_ecef))
}

/// The photo must be the size its intrinsics describe.
fn check_photo_size(photo: &RgbImage, k: &Intrinsics) -> Result<()> {
    if photo.dimensions() != (k.width_px, k.height_px) {
        return Err(Error::param(
            "photo",
            format!(
                "{}×{} px but the intrinsics are for {}×{}",
                photo.width(),
                photo.height(),
                k.width_px,
                k.height_px
            ),
        ));
    }
    Ok(())
}

fn fine_image(photo: &RgbImage, view: &View, cfg: &BlindConfig) -> Result<photo::WorkImage> {
    let k = &view.intrinsics;
    check_photo_size(photo, k)?;
    let linear = photo::LinearPhoto::from_rgb(photo);
    let (_, a_polish) = working_pixels(k, cfg);
    photo::WorkImage::new(&linear, k, a_polish, None)
}

/// Angle of the rotation taking `a` to `b`, radians.
pub fn rotation_angle_rad(a: &DMat3, b: &DMat3) -> f64 {
    let m = a.transpose() * *b;
    let tr = m.x_axis.x + m.y_axis.y + m.z_axis.z;
    ((tr - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
}

/// Re-orthonormalise a nearly orthonormal matrix (Gram–Schmidt on x, y,
/// then z = x × y).
pub fn orthonormalise(m: DMat3) -> DMat3 {
    let x = m.x_axis.normalize();
    let y = (m.y_axis - x * x.dot(m.y_axis)).normalize();
    DMat3::from_cols(x, y, x.cross(y))
}
