//! A smooth model from real (photo) pixels to synthetic (render) pixels:
//! a 2-D polynomial of degree 1–3 fitted by least squares to the matcher's
//! inliers, made robust by iterative sigma clipping (DESIGN §3: "a smooth
//! transform (polynomial) from real to synthetic pixels is fitted to the
//! inliers").
//!
//! Numerics: photo coordinates are centred and scaled to unit RMS radius
//! before the monomials are formed, so that the Vandermonde matrix of a
//! degree-3 fit over a 4256 px frame stays well conditioned; the system is
//! solved by SVD, whose singular values also reveal degenerate point sets.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// How the pixel model is fitted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelConfig {
    /// Polynomial degree, 1 (affine) to 3.
    pub degree: u8,
    /// Clipping rule: a match is rejected when its residual exceeds
    /// `clip_sigma · σ`, σ being the robust scale of the residual lengths
    /// (median / √(2 ln 2), the Rayleigh scale of 2-D Gaussian errors).
    pub clip_sigma: f64,
    /// Residuals below this are never rejected, render px (keeps
    /// near-perfect matches from being clipped by a tiny σ).
    pub min_clip_px: f64,
    /// Most clipping rounds (each refits on the kept matches).
    pub max_iterations: usize,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            degree: 2,
            clip_sigma: 3.0,
            min_clip_px: 1.0,
            max_iterations: 10,
        }
    }
}

/// Residual statistics of the final fit over the matches it kept, render px.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelStats {
    /// Matches given to the fit.
    pub n_input: usize,
    /// Matches the final fit used (not clipped).
    pub n_used: usize,
    pub rms_px: f64,
    pub median_px: f64,
    pub max_px: f64,
    /// Clipping rounds run.
    pub iterations: usize,
}

/// A fitted polynomial photo px → render px (continuous pixels, +0.5
/// centre convention on both sides).
#[derive(Clone, Debug, PartialEq)]
pub struct PixelModel {
    degree: u8,
    centre: [f64; 2],
    scale: f64,
    /// Coefficients of the monomials (see [`monomials`]) for render x and y.
    coef_x: Vec<f64>,
    coef_y: Vec<f64>,
    /// Which input matches the final fit used.
    pub used: Vec<bool>,
    pub stats: ModelStats,
}

/// Number of monomials xⁱyʲ with i + j ≤ degree.
pub fn num_coefficients(degree: u8) -> usize {
    let d = usize::from(degree);
    (d + 1) * (d + 2) / 2
}

/// Fewest matches a fit of `degree` accepts: the number of coefficients plus
/// three, so that the residual spread (and hence the clipping) is estimated
/// from a few redundant matches.
pub fn min_points(degree: u8) -> usize {
    num_coefficients(degree) + 3
}

/// The monomials of (u, v) up to `degree`, ordered by total degree:
/// 1, u, v, u², uv, v², u³, u²v, uv², v³.
fn monomials(u: f64, v: f64, degree: u8, out: &mut [f64]) {
    let mut k = 0;
    for d in 0..=degree {
        for j in 0..=d {
            out[k] = u.powi(i32::from(d - j)) * v.powi(i32::from(j));
            k += 1;
        }
    }
}

/// Ratio of the principal variances below which points count as collinear
/// (the spread across the line is under 1e-6 of the spread along it).
const COLLINEAR_EIGEN_RATIO: f64 = 1e-12;

/// True when the points lie on one line (or coincide), up to
/// [`COLLINEAR_EIGEN_RATIO`] of the principal variances.
pub fn collinear(points: &[(f64, f64)]) -> bool {
    let n = points.len() as f64;
    if points.len() < 3 {
        return true;
    }
    let cx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let cy = points.iter().map(|p| p.1).sum::<f64>() / n;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p.0 - cx, p.1 - cy);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    let tr = sxx + syy;
    let disc = ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt();
    let (lmax, lmin) = (0.5 * (tr + disc), 0.5 * (tr - disc));
    !(lmax > 0.0) || lmin <= COLLINEAR_EIGEN_RATIO * lmax
}

impl PixelModel {
    /// Render pixel predicted for photo pixel (x, y).
    pub fn eval(&self, x: f64, y: f64) -> (f64, f64) {
        let mut m = [0.0f64; 10];
        let nc = self.coef_x.len();
        monomials(
            (x - self.centre[0]) / self.scale,
            (y - self.centre[1]) / self.scale,
            self.degree,
            &mut m[..nc],
        );
        let dot = |c: &[f64]| c.iter().zip(&m[..nc]).map(|(a, b)| a * b).sum::<f64>();
        (dot(&self.coef_x), dot(&self.coef_y))
    }

    pub fn degree(&self) -> u8 {
        self.degree
    }
}

/// Fits the robust polynomial mapping `photo[i]` → `render[i]`.
///
/// Errors: different lengths, a non-finite coordinate (by index), a degree
/// outside 1–3, fewer than [`min_points`] matches (the count is named), all
/// photo points on one line, or a point set on which the polynomial is not
/// determined (e.g. on a conic for degree 2).
pub fn fit_pixel_model(
    photo: &[(f64, f64)],
    render: &[(f64, f64)],
    cfg: &ModelConfig,
) -> Result<PixelModel> {
    if !(1..=3).contains(&cfg.degree) {
        return Err(Error::param(
            "model.degree",
            format!("{} is outside 1..=3", cfg.degree),
        ));
    }
    if !(cfg.clip_sigma.is_finite() && cfg.clip_sigma > 0.0) || !(cfg.min_clip_px >= 0.0) {
        return Err(Error::param(
            "model.clip_sigma / min_clip_px",
            format!(
                "need clip_sigma > 0 and min_clip_px ≥ 0; got {} and {}",
                cfg.clip_sigma, cfg.min_clip_px
            ),
        ));
    }
    if photo.len() != render.len() {
        return Err(Error::param(
            "matches",
            format!("{} photo and {} render points", photo.len(), render.len()),
        ));
    }
    for (i, (p, r)) in photo.iter().zip(render).enumerate() {
        if ![p.0, p.1, r.0, r.1].iter().all(|v| v.is_finite()) {
            return Err(Error::param(
                "matches",
                format!("match {i} has a non-finite coordinate: {p:?} -> {r:?}"),
            ));
        }
    }
    let need = min_points(cfg.degree);
    if photo.len() < need {
        return Err(Error::no_data(format!(
            "too few matches for a degree-{} pixel model: {} (need at least {need})",
            cfg.degree,
            photo.len()
        )));
    }
    if collinear(photo) {
        return Err(Error::no_data(format!(
            "all {} matched photo points are collinear: no 2-D pixel model is determined",
            photo.len()
        )));
    }
    let mut used = vec![true; photo.len()];
    let mut iterations = 0;
    loop {
        let model = fit_once(photo, render, &used, cfg.degree)?;
        iterations += 1;
        let resid: Vec<f64> = photo
            .iter()
            .zip(render)
            .map(|(p, r)| {
                let q = model.eval(p.0, p.1);
                (q.0 - r.0).hypot(q.1 - r.1)
            })
            .collect();
        let mut kept: Vec<f64> = resid
            .iter()
            .zip(&used)
            .filter(|(_, u)| **u)
            .map(|(r, _)| *r)
            .collect();
        kept.sort_by(f64::total_cmp);
        let sigma = kept[kept.len() / 2] / (2.0 * std::f64::consts::LN_2).sqrt();
        let threshold = (cfg.clip_sigma * sigma).max(cfg.min_clip_px);
        let next: Vec<bool> = resid.iter().map(|&r| r <= threshold).collect();
        let n_next = next.iter().filter(|u| **u).count();
        let done = next == used || iterations >= cfg.max_iterations || n_next < need;
        if done {
            let stats = stats_of(&resid, &used, photo.len(), iterations);
            return Ok(PixelModel {
                used,
                stats,
                ..model
            });
        }
        used = next;
    }
}

fn stats_of(resid: &[f64], used: &[bool], n_input: usize, iterations: usize) -> ModelStats {
    let mut r: Vec<f64> = resid
        .iter()
        .zip(used)
        .filter(|(_, u)| **u)
        .map(|(r, _)| *r)
        .collect();
    r.sort_by(f64::total_cmp);
    let n = r.len().max(1) as f64;
    ModelStats {
        n_input,
        n_used: r.len(),
        rms_px: (r.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
        median_px: r.get(r.len() / 2).copied().unwrap_or(0.0),
        max_px: r.last().copied().unwrap_or(0.0),
        iterations,
    }
}

/// Plain least squares on the `used` matches.
fn fit_once(
    photo: &[(f64, f64)],
    render: &[(f64, f64)],
    used: &[bool],
    degree: u8,
) -> Result<PixelModel> {
    let pts: Vec<(f64, f64)> = photo
        .iter()
        .zip(used)
        .filter(|(_, u)| **u)
        .map(|(p, _)| *p)
        .collect();
    let tgt: Vec<(f64, f64)> = render
        .iter()
        .zip(used)
        .filter(|(_, u)| **u)
        .map(|(p, _)| *p)
        .collect();
    let n = pts.len() as f64;
    let cx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let cy = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let ms = pts
        .iter()
        .map(|p| (p.0 - cx).powi(2) + (p.1 - cy).powi(2))
        .sum::<f64>()
        / n;
    let scale = if ms > 0.0 { ms.sqrt() } else { 1.0 };
    let nc = num_coefficients(degree);
    let mut a = DMatrix::<f64>::zeros(pts.len(), nc);
    let mut row = [0.0f64; 10];
    for (i, p) in pts.iter().enumerate() {
        monomials(
            (p.0 - cx) / scale,
            (p.1 - cy) / scale,
            degree,
            &mut row[..nc],
        );
        for (j, v) in row[..nc].iter().enumerate() {
            a[(i, j)] = *v;
        }
    }
    let b = DMatrix::<f64>::from_fn(
        pts.len(),
        2,
        |i, k| if k == 0 { tgt[i].0 } else { tgt[i].1 },
    );
    let svd = a.svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if !(smin > 1e-9 * smax) {
        return Err(Error::no_data(format!(
            "the degree-{degree} pixel model is not determined by these {} matches (singular values {smin:.2e} of {smax:.2e}: points on a curve of degree ≤ {degree}?); use a lower degree",
            pts.len()
        )));
    }
    let x = svd
        .solve(&b, 0.0)
        .map_err(|e| Error::no_data(format!("pixel model least squares failed: {e}")))?;
    let col = |k: usize| -> Vec<f64> { DVector::from(x.column(k)).iter().copied().collect() };
    Ok(PixelModel {
        degree,
        centre: [cx, cy],
        scale,
        coef_x: col(0),
        coef_y: col(1),
        used: used.to_vec(),
        stats: ModelStats {
            n_input: photo.len(),
            n_used: pts.len(),
            rms_px: 0.0,
            median_px: 0.0,
            max_px: 0.0,
            iterations: 0,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points(n: usize, seed: u64, w: f64, h: f64) -> Vec<(f64, f64)> {
        let r = crate::testing::uniform_f64(2 * n, seed);
        (0..n).map(|i| (r[2 * i] * w, r[2 * i + 1] * h)).collect()
    }

    /// A cubic photo → render map of a few tens of px over a 4256×2832 frame.
    fn truth(p: (f64, f64)) -> (f64, f64) {
        let (u, v) = (p.0 / 4256.0 - 0.5, p.1 / 2832.0 - 0.5);
        (
            p.0 + 12.0 + 30.0 * u * u - 20.0 * u * v + 15.0 * u * u * u,
            p.1 - 7.0 + 25.0 * v * v + 10.0 * u * v * v,
        )
    }

    #[test]
    fn recovers_a_cubic_through_outliers() {
        let photo = points(400, 1, 4256.0, 2832.0);
        let noise = crate::testing::uniform_f64(800, 2);
        let mut render: Vec<_> = photo
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                let t = truth(p);
                // ±0.5 px uniform noise
                (t.0 + noise[2 * i] - 0.5, t.1 + noise[2 * i + 1] - 0.5)
            })
            .collect();
        // 10 % gross outliers, 20–80 px off.
        for i in (0..400).step_by(10) {
            render[i].0 += 20.0 + 60.0 * noise[i];
            render[i].1 -= 30.0;
        }
        let cfg = ModelConfig {
            degree: 3,
            ..ModelConfig::default()
        };
        let m = fit_pixel_model(&photo, &render, &cfg).unwrap();
        for i in 0..400 {
            assert_eq!(m.used[i], i % 10 != 0, "match {i}");
        }
        assert_eq!(m.stats.n_used, 360);
        // Uniform ±0.5 px per axis: RMS length √(2/12) ≈ 0.41 px.
        assert!((m.stats.rms_px - 0.41).abs() < 0.06, "{:?}", m.stats);
        for p in points(100, 3, 4256.0, 2832.0) {
            let (e, t) = (m.eval(p.0, p.1), truth(p));
            assert!((e.0 - t.0).hypot(e.1 - t.1) < 0.2, "{p:?}: {e:?} vs {t:?}");
        }
        // Degree 1 cannot follow the cubic: its residuals are larger.
        let lin = fit_pixel_model(
            &photo,
            &render,
            &ModelConfig {
                degree: 1,
                ..ModelConfig::default()
            },
        )
        .unwrap();
        assert!(lin.stats.rms_px > 1.0, "{:?}", lin.stats);
    }

    #[test]
    fn degenerate_inputs_are_named() {
        let cfg = ModelConfig::default();
        let few = points(8, 4, 100.0, 100.0);
        let e = fit_pixel_model(&few, &few, &cfg).unwrap_err().to_string();
        assert!(
            e.contains("too few matches") && e.contains(": 8 (need at least 9)"),
            "{e}"
        );
        let line: Vec<_> = (0..50).map(|i| (i as f64, 3.0 * i as f64 + 2.0)).collect();
        let e = fit_pixel_model(&line, &line, &cfg).unwrap_err().to_string();
        assert!(e.contains("collinear") && e.contains("50"), "{e}");
        // On a circle a quadratic is not determined (x² + y² = r²).
        let circle: Vec<_> = (0..40)
            .map(|i| {
                let a = i as f64 * 0.157;
                (500.0 + 100.0 * a.cos(), 400.0 + 100.0 * a.sin())
            })
            .collect();
        let e = fit_pixel_model(&circle, &circle, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not determined"), "{e}");
        assert!(
            fit_pixel_model(
                &circle,
                &circle,
                &ModelConfig {
                    degree: 1,
                    ..cfg.clone()
                }
            )
            .is_ok()
        );
        let e = fit_pixel_model(
            &few,
            &few,
            &ModelConfig {
                degree: 4,
                ..cfg.clone()
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("degree"), "{e}");
        let mut nan = points(20, 5, 10.0, 10.0);
        nan[7].1 = f64::NAN;
        let e = fit_pixel_model(&nan, &nan, &cfg).unwrap_err().to_string();
        assert!(e.contains("match 7"), "{e}");
    }
}
