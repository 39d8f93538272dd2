//! The boresight/roll search over the whole reachable sky.
//!
//! Rotations are parametrised by the boresight b (the direction the camera
//! looks, ECEF) and the roll about it. The photo is resampled once on a
//! polar grid around its centre: ring k at field angle ρₖ, azimuth
//! φₘ = 2πm/A (camera frame: x right, y up, looking along −z, so the ray is
//! (sin ρ cos φ, sin ρ sin φ, −cos ρ)). For a boresight b with a tangent
//! basis (e₁, e₂) (e₁ × e₂ = −b), the sky map is sampled on the same grid,
//! cos ρₖ·b + sin ρₖ·(cos φₘ e₁ + sin φₘ e₂). A camera with boresight b and
//! roll σ sees at photo azimuth φ what the sky has at φ + σ, so every roll
//! σ = 2πs/A is a circular shift s of the sky's rings, and the masked
//! NCC over all shifts comes from three circular cross-correlations summed
//! over the rings (FFT, one forward transform per ring, two inverse per
//! boresight). Samples are weighted by sin ρₖ, the area a ring stands for.
//!
//! Boresights are a Fibonacci lattice on the sphere, kept within
//! `max_off_nadir` of the nadir, spaced like the working pixels.

use std::sync::Arc;

use glam::{DMat3, DVec3};
use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use super::photo::WorkImage;
use super::polish::Candidate;
use super::sky::{Geometry, SkyMap};
use super::{Source, rotation_angle_rad};
use crate::Result;

/// Ring spacing of the polar grid, working pixels.
pub const RING_STEP_PX: f64 = 1.25;
/// Azimuth step at the outermost ring, working pixels (sets A).
pub const OUTER_STEP_PX: f64 = 2.5;
/// Boresight lattice spacing, working pixels.
pub const LATTICE_STEP_PX: f64 = 1.5;

/// The photo on its polar grid, with the spectra the search correlates.
pub struct PolarPhoto {
    /// Ring field angles, radians, and their sines and cosines.
    pub rho: Vec<f64>,
    sin_rho: Vec<f64>,
    cos_rho: Vec<f64>,
    /// Azimuth samples per ring (a power of two).
    pub n_azimuth: usize,
    cos_phi: Vec<f64>,
    sin_phi: Vec<f64>,
    /// conj(FFT(w·M·P)) and conj(FFT(w·M)) per ring.
    fp: Vec<Vec<Complex<f64>>>,
    fm: Vec<Vec<Complex<f64>>>,
    sum_m: f64,
    sum_p: f64,
    var_p: f64,
    fft: Arc<dyn Fft<f64>>,
    ifft: Arc<dyn Fft<f64>>,
}

impl PolarPhoto {
    /// Resample `photo` around its centre. `None` when too little of the
    /// photo is usable (fewer than 64 valid samples or no contrast).
    pub fn new(photo: &WorkImage) -> Option<PolarPhoto> {
        let a = photo.pixel_rad;
        let rho_max = photo.max_field_angle_rad();
        let k = ((rho_max / (RING_STEP_PX * a)).floor() as usize).max(2);
        let rho: Vec<f64> = (1..=k).map(|i| i as f64 * RING_STEP_PX * a).collect();
        let n_az = ((std::f64::consts::TAU * rho_max / (OUTER_STEP_PX * a)).ceil() as usize)
            .next_power_of_two()
            .clamp(32, 512);
        let cos_phi: Vec<f64> = (0..n_az)
            .map(|m| (std::f64::consts::TAU * m as f64 / n_az as f64).cos())
            .collect();
        let sin_phi: Vec<f64> = (0..n_az)
            .map(|m| (std::f64::consts::TAU * m as f64 / n_az as f64).sin())
            .collect();
        let mut planner = FftPlanner::<f64>::new();
        let fft = planner.plan_fft_forward(n_az);
        let ifft = planner.plan_fft_inverse(n_az);
        let (w, h) = (photo.width, photo.height);
        let mut fp = Vec::with_capacity(k);
        let mut fm = Vec::with_capacity(k);
        let (mut sum_m, mut sum_p, mut sum_pp, mut valid) = (0.0, 0.0, 0.0, 0usize);
        for &r in &rho {
            let (sr, cr) = r.sin_cos();
            let wk = sr;
            let mut bp: Vec<Complex<f64>> = Vec::with_capacity(n_az);
            let mut bm: Vec<Complex<f64>> = Vec::with_capacity(n_az);
            for m in 0..n_az {
                let d = DVec3::new(sr * cos_phi[m], sr * sin_phi[m], -cr);
                let (p, ok) = match photo.project(d) {
                    Some((x, y)) => sample_masked(&photo.signal, &photo.mask, w, h, x, y),
                    None => (0.0, false),
                };
                if ok {
                    valid += 1;
                    sum_m += wk;
                    sum_p += wk * p;
                    sum_pp += wk * p * p;
                    bp.push(Complex::new(wk * p, 0.0));
                    bm.push(Complex::new(wk, 0.0));
                } else {
                    bp.push(Complex::new(0.0, 0.0));
                    bm.push(Complex::new(0.0, 0.0));
                }
            }
            fft.process(&mut bp);
            fft.process(&mut bm);
            fp.push(bp.iter().map(|c| c.conj()).collect());
            fm.push(bm.iter().map(|c| c.conj()).collect());
        }
        let var_p = sum_pp - sum_p * sum_p / sum_m.max(1e-12);
        if valid < 64 || !(var_p > 1e-12) {
            return None;
        }
        Some(PolarPhoto {
            sin_rho: rho.iter().map(|r| r.sin()).collect(),
            cos_rho: rho.iter().map(|r| r.cos()).collect(),
            rho,
            n_azimuth: n_az,
            cos_phi,
            sin_phi,
            fp,
            fm,
            sum_m,
            sum_p,
            var_p,
            fft,
            ifft,
        })
    }

    /// The best roll of boresight `b`: (NCC, shift). `var_floor` bounds the
    /// sky's variance under the photo from below, so that a boresight that
    /// sees mostly empty space cannot win by dividing by nothing.
    pub fn best_roll(
        &self,
        sky: &SkyMap,
        b: DVec3,
        var_floor: f64,
        scratch: &mut Scratch,
    ) -> (f64, usize) {
        let n = self.n_azimuth;
        let (e1, e2) = tangent_basis(b);
        scratch.reset(n);
        for (k, (&sr, &cr)) in self.sin_rho.iter().zip(&self.cos_rho).enumerate() {
            let centre = b * cr;
            let u1 = e1 * sr;
            let u2 = e2 * sr;
            for m in 0..n {
                let d = centre + u1 * self.cos_phi[m] + u2 * self.sin_phi[m];
                let s = sky.signal_at(d) as f64;
                scratch.ring[m] = Complex::new(s, s * s);
            }
            self.fft.process(&mut scratch.ring);
            // Separate the spectra of S (real part) and S² (imaginary part):
            // FS[j] = (Z[j] + conj Z[−j]) / 2, FS2[j] = (Z[j] − conj Z[−j]) / 2i.
            let (fp, fm) = (&self.fp[k], &self.fm[k]);
            for j in 0..n {
                let z = scratch.ring[j];
                let zc = scratch.ring[(n - j) % n].conj();
                let fs = (z + zc) * 0.5;
                let fs2 = (z - zc) * Complex::new(0.0, -0.5);
                scratch.zc[j] += fp[j] * fs + Complex::new(0.0, 1.0) * (fm[j] * fs);
                scratch.zb[j] += fm[j] * fs2;
            }
        }
        self.ifft.process(&mut scratch.zc);
        self.ifft.process(&mut scratch.zb);
        let inv_n = 1.0 / n as f64;
        let mut best = (f64::NEG_INFINITY, 0usize);
        for s in 0..n {
            let c = scratch.zc[s].re * inv_n;
            let a = scratch.zc[s].im * inv_n;
            let b2 = scratch.zb[s].re * inv_n;
            let num = c - self.sum_p * a / self.sum_m;
            let var_s = (b2 - a * a / self.sum_m).max(var_floor);
            let ncc = num / (self.var_p * var_s).sqrt();
            if ncc > best.0 {
                best = (ncc, s);
            }
        }
        best
    }

    /// The camera → ECEF rotation of boresight `b` at roll shift `s`.
    pub fn rotation(&self, b: DVec3, s: usize) -> DMat3 {
        rotation_of(b, std::f64::consts::TAU * s as f64 / self.n_azimuth as f64)
    }

    /// Σ w·M over the grid (the weight of the valid samples).
    pub fn weight(&self) -> f64 {
        self.sum_m
    }
}

/// Buffers of one thread's [`PolarPhoto::best_roll`] calls.
pub struct Scratch {
    ring: Vec<Complex<f64>>,
    zc: Vec<Complex<f64>>,
    zb: Vec<Complex<f64>>,
}

impl Scratch {
    pub fn new(n: usize) -> Scratch {
        Scratch {
            ring: vec![Complex::new(0.0, 0.0); n],
            zc: vec![Complex::new(0.0, 0.0); n],
            zb: vec![Complex::new(0.0, 0.0); n],
        }
    }
    fn reset(&mut self, n: usize) {
        for v in [&mut self.ring, &mut self.zc, &mut self.zb] {
            v.clear();
            v.resize(n, Complex::new(0.0, 0.0));
        }
    }
}

/// A tangent basis (e₁, e₂) of `b` with e₁ × e₂ = −b, chosen continuously
/// away from the ±z axis.
pub fn tangent_basis(b: DVec3) -> (DVec3, DVec3) {
    let a = if b.z.abs() < 0.9 { DVec3::Z } else { DVec3::X };
    let e1 = b.cross(a).normalize();
    let e2 = e1.cross(b);
    (e1, e2)
}

/// Camera → ECEF rotation looking along `b` with roll angle `sigma` from
/// the tangent basis: camera x = cos σ e₁ + sin σ e₂, y = −sin σ e₁ + cos σ e₂,
/// z = −b.
pub fn rotation_of(b: DVec3, sigma: f64) -> DMat3 {
    let (e1, e2) = tangent_basis(b);
    let (s, c) = sigma.sin_cos();
    DMat3::from_cols(e1 * c + e2 * s, e2 * c - e1 * s, -b)
}

/// Bilinear sample of `v` at continuous working-pixel (x, y) (pixel centres
/// at +0.5), valid when all four taps are inside the mask.
#[inline]
fn sample_masked(v: &[f32], mask: &[bool], w: usize, h: usize, x: f64, y: f64) -> (f64, bool) {
    let (fx, fy) = (x - 0.5, y - 0.5);
    if !(fx >= 0.0 && fy >= 0.0) {
        return (0.0, false);
    }
    let (x0, y0) = (fx as usize, fy as usize);
    if x0 + 1 >= w || y0 + 1 >= h {
        return (0.0, false);
    }
    let i = y0 * w + x0;
    if !(mask[i] && mask[i + 1] && mask[i + w] && mask[i + w + 1]) {
        return (0.0, false);
    }
    let (a, b) = ((fx - x0 as f64) as f32, (fy - y0 as f64) as f32);
    let top = v[i] + a * (v[i + 1] - v[i]);
    let bot = v[i + w] + a * (v[i + w + 1] - v[i + w]);
    ((top + b * (bot - top)) as f64, true)
}

/// Fibonacci-lattice directions within `max_angle` of `centre`, about
/// `spacing` apart (radians).
pub fn boresight_lattice(centre: DVec3, max_angle: f64, spacing: f64) -> Vec<DVec3> {
    let n_sphere = ((4.0 * std::f64::consts::PI / (spacing * spacing)).ceil() as usize).max(16);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let cmin = max_angle.cos();
    // Lattice around +z, rotated onto `centre`.
    let (e1, e2) = {
        let (a, b) = tangent_basis(centre);
        (a, b)
    };
    let mut out = Vec::new();
    for i in 0..n_sphere {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n_sphere as f64;
        if z < cmin {
            break;
        }
        let r = (1.0 - z * z).max(0.0).sqrt();
        let (s, c) = (i as f64 * golden).sin_cos();
        out.push(centre * z + e1 * (r * c) + e2 * (r * s));
    }
    out
}

/// Luminance above which a map pixel counts as lit: a tenth of the 99th
/// percentile of the Earth's pixels (0 when the Earth shows nothing).
fn lit_threshold(sky: &SkyMap) -> f32 {
    let mut v: Vec<f32> = sky
        .luminance
        .iter()
        .zip(&sky.hit)
        .filter(|(_, h)| **h)
        .map(|(l, _)| *l)
        .collect();
    if v.is_empty() {
        return f32::INFINITY;
    }
    let k = ((v.len() as f64 * 0.99) as usize).min(v.len() - 1);
    0.1 * *v.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
}

/// Offsets (ρ, φ) of the probe directions: the centre and rings at ⅓, ⅔
/// and 1 of `radius`, 6, 12 and 18 directions.
fn probe_pattern(radius: f64) -> Vec<(f64, f64)> {
    let mut v = vec![(0.0, 0.0)];
    for (i, n) in [(1.0, 6), (2.0, 12), (3.0, 18)] {
        for m in 0..n {
            v.push((
                radius * i / 3.0,
                std::f64::consts::TAU * m as f64 / n as f64,
            ));
        }
    }
    v
}

fn sees_lights(sky: &SkyMap, b: DVec3, probe: &[(f64, f64)], lit: f32) -> bool {
    let (e1, e2) = tangent_basis(b);
    probe.iter().any(|&(r, p)| {
        let (sr, cr) = r.sin_cos();
        let d = b * cr + (e1 * p.cos() + e2 * p.sin()) * sr;
        sky.luminance_at(d) >= lit
    })
}

/// What [`search`] found.
pub struct SearchResult {
    /// Distinct candidates, best NCC first.
    pub candidates: Vec<Candidate>,
    /// Boresights scored.
    pub boresights: usize,
    /// Median and robust spread (1.4826 MAD) of the per-boresight best NCC.
    pub median_ncc: f64,
    pub spread_ncc: f64,
}

/// Score every boresight within `max_off_nadir` of the nadir at every roll
/// and return the `n_candidates` best distinct rotations.
pub fn search(
    photo: &WorkImage,
    sky: &SkyMap,
    geom: &Geometry,
    max_off_nadir: f64,
    n_candidates: usize,
    distinct: f64,
) -> Result<SearchResult> {
    let Some(polar) = PolarPhoto::new(photo) else {
        return Ok(SearchResult {
            candidates: Vec::new(),
            boresights: 0,
            median_ncc: 0.0,
            spread_ncc: 0.0,
        });
    };
    let all = boresight_lattice(
        geom.nadir_ecef,
        max_off_nadir,
        LATTICE_STEP_PX * photo.pixel_rad,
    );
    // A boresight whose view holds no lit texel at all cannot match a photo
    // of lights: a handful of lookups decide it before the full polar grid.
    let lit = lit_threshold(sky);
    let probe = probe_pattern(0.8 * photo.inscribed_field_angle_rad());
    let bores: Vec<DVec3> = all
        .into_iter()
        .filter(|&b| sees_lights(sky, b, &probe, lit))
        .collect();
    // Variance floor: a quarter of the variance the lit Earth has on the map.
    let (mut s2, mut nh) = (0.0f64, 0usize);
    for (v, h) in sky.signal.iter().zip(&sky.hit) {
        if *h {
            s2 += (*v as f64) * (*v as f64);
            nh += 1;
        }
    }
    let var_floor = 0.25 * s2 / nh.max(1) as f64 * polar.weight();
    let n = polar.n_azimuth;
    let scores: Vec<(f64, usize)> = bores
        .par_chunks(64)
        .flat_map_iter(|chunk| {
            let mut scratch = Scratch::new(n);
            chunk
                .iter()
                .map(|&b| polar.best_roll(sky, b, var_floor, &mut scratch))
                .collect::<Vec<_>>()
        })
        .collect();
    let mut vals: Vec<f64> = scores
        .iter()
        .map(|s| s.0)
        .filter(|v| v.is_finite())
        .collect();
    let (median, spread) = median_spread(&mut vals);
    let mut order: Vec<usize> = (0..bores.len()).collect();
    order.sort_by(|&a, &b| scores[b].0.total_cmp(&scores[a].0).then(a.cmp(&b)));
    let mut candidates: Vec<Candidate> = Vec::new();
    for i in order {
        if candidates.len() >= n_candidates || !scores[i].0.is_finite() {
            break;
        }
        let r = polar.rotation(bores[i], scores[i].1);
        if candidates
            .iter()
            .any(|c| rotation_angle_rad(&c.rot_cam_to_ecef, &r) < distinct)
        {
            continue;
        }
        candidates.push(Candidate {
            rot_cam_to_ecef: r,
            ncc: scores[i].0,
            source: Source::Search,
        });
    }
    Ok(SearchResult {
        candidates,
        boresights: bores.len(),
        median_ncc: median,
        spread_ncc: spread,
    })
}

/// Median and 1.4826 × median absolute deviation (0, 0 when empty).
pub fn median_spread(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let med = v[v.len() / 2];
    let mut dev: Vec<f64> = v.iter().map(|x| (x - med).abs()).collect();
    dev.sort_by(|a, b| a.total_cmp(b));
    (med, 1.4826 * dev[dev.len() / 2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_of_is_a_proper_rotation_looking_along_b() {
        for b in [
            DVec3::new(0.3, -0.2, 0.9).normalize(),
            DVec3::Z,
            -DVec3::Z,
            DVec3::new(1.0, 1e-9, 0.0).normalize(),
        ] {
            for sigma in [0.0, 1.0, -2.5, 3.14159] {
                let r = rotation_of(b, sigma);
                let i = r.transpose() * r;
                assert!((i - DMat3::IDENTITY).abs_diff_eq(DMat3::ZERO, 1e-12));
                assert!((r.determinant() - 1.0).abs() < 1e-12);
                assert!((-r.z_axis - b).length() < 1e-12);
            }
        }
    }

    #[test]
    fn lattice_covers_the_cap_evenly() {
        let c = DVec3::new(0.2, 0.5, -0.8).normalize();
        let spacing = 2f64.to_radians();
        let pts = boresight_lattice(c, 60f64.to_radians(), spacing);
        // Expected count: cap area / spacing².
        let area = 2.0 * std::f64::consts::PI * (1.0 - 60f64.to_radians().cos());
        let expected = area / (spacing * spacing);
        assert!(
            (pts.len() as f64 / expected - 1.0).abs() < 0.05,
            "{}",
            pts.len()
        );
        assert!(
            pts.iter()
                .all(|p| p.dot(c) >= 60f64.to_radians().cos() - 1e-12)
        );
        // Every direction of the cap has a lattice point within ~a spacing.
        for t in [0.1, 0.4, 0.9] {
            let d = (c + DVec3::new(t, -t, 0.3) * 0.5).normalize();
            if d.dot(c) < 55f64.to_radians().cos() {
                continue;
            }
            let best = pts
                .iter()
                .map(|p| p.dot(d).clamp(-1.0, 1.0).acos())
                .fold(9.0, f64::min);
            assert!(best < spacing, "{best}");
        }
    }

    #[test]
    fn median_spread_of_a_known_sample() {
        let mut v = vec![1.0, 2.0, 3.0, 4.0, 100.0];
        let (m, s) = median_spread(&mut v);
        assert_eq!(m, 3.0);
        assert!((s - 1.4826).abs() < 1e-12);
    }
}
