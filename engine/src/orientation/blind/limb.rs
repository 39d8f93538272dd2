//! The Earth's limb: where a photo shows the horizon against the dark sky,
//! the horizon is a small circle on the view sphere around the nadir, of
//! known radius (the angle at which rays graze the airglow layer's top).
//! Fitting that circle to the photo's horizon points gives the nadir in the
//! camera frame — two of the three rotation angles — and the lens's radial
//! distortion bends the circle measurably on wide lenses. The third angle
//! is then a one-dimensional scan about the nadir.
//!
//! Horizon points: along lines scanned inwards from each border, the first
//! place where a line that starts dark (space) rises, and stays, above 30 %
//! of its range. The circle is found by RANSAC on pairs of points (two
//! points and the radius give the centre), then least squares of the
//! centre and k1 with a Huber loss.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use super::photo::{LinearPhoto, WorkImage, area_downsample, gauss_blur};
use super::polish::{Candidate, ncc};
use super::sky::{Geometry, SkyMap};
use super::{Source, orthonormalise, rotation_angle_rad};
use crate::camera::Intrinsics;

/// The fitted limb.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LimbFit {
    /// The nadir (the circle's centre), unit vector in the camera frame.
    pub nadir_cam: DVec3,
    /// Radial distortion that best straightens the circle (0 unless it
    /// clearly improved the fit).
    pub k1: f64,
    /// Horizon points on the circle, and all found.
    pub inliers: usize,
    pub points: usize,
    /// RMS angular residual of the inliers, radians.
    pub rms_rad: f64,
}

/// Longest side the horizon is looked for at, pixels.
const LIMB_LONG_SIDE: usize = 800;

/// Horizon points of `photo`, continuous full-size pixel coordinates.
pub fn horizon_points(photo: &LinearPhoto) -> Vec<(f64, f64)> {
    let (w0, h0) = (photo.width, photo.height);
    let s = (LIMB_LONG_SIDE as f64 / w0.max(h0) as f64).min(1.0);
    let (w, h) = (
        ((w0 as f64 * s).round() as usize).max(8),
        ((h0 as f64 * s).round() as usize).max(8),
    );
    let small = if (w, h) == (w0, h0) {
        photo.luminance.clone()
    } else {
        area_downsample(&photo.luminance, w0, h0, w, h)
    };
    let ys = gauss_blur(&small, w, h, 1.5);
    let mut sorted = ys.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let lo = sorted[sorted.len() * 2 / 100];
    let hi = sorted[(sorted.len() * 995 / 1000).min(sorted.len() - 1)];
    let dark = lo + 0.015 * (hi - lo) + 1e-4;
    let step = (w.max(h) / 200).max(2);
    let (sx, sy) = (w0 as f64 / w as f64, h0 as f64 / h as f64);
    let mut pts = Vec::new();
    let mut profile = Vec::with_capacity(w.max(h));
    let mut scan = |profile: &[f32], at: &dyn Fn(f64) -> (f64, f64)| {
        if let Some(t) = rising_edge(profile, dark) {
            let (x, y) = at(t);
            pts.push((x * sx, y * sy));
        }
    };
    for x in (0..w).step_by(step) {
        profile.clear();
        profile.extend((0..h).map(|y| ys[y * w + x]));
        scan(&profile, &|t| (x as f64 + 0.5, t + 0.5));
        profile.reverse();
        scan(&profile, &|t| (x as f64 + 0.5, h as f64 - t - 0.5));
    }
    for y in (0..h).step_by(step) {
        profile.clear();
        profile.extend_from_slice(&ys[y * w..(y + 1) * w]);
        scan(&profile, &|t| (t + 0.5, y as f64 + 0.5));
        profile.reverse();
        scan(&profile, &|t| (w as f64 - t - 0.5, y as f64 + 0.5));
    }
    pts
}

/// Position (samples, fractional) of the first rise of a profile that
/// starts dark to 30 % of its range, held for 3 samples.
fn rising_edge(p: &[f32], dark: f32) -> Option<f64> {
    const N0: usize = 6;
    if p.len() < 20 || p[..N0].iter().any(|&v| v > 3.0 * dark) {
        return None;
    }
    let mut head: Vec<f32> = p[..N0].to_vec();
    head.sort_by(|a, b| a.total_cmp(b));
    let base = 0.5 * (head[1] + head[2]);
    let mut s: Vec<f32> = p.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let span = s[p.len() * 95 / 100] - base;
    if !(span > 2.0 * dark) {
        return None;
    }
    // Sky noise from the dark start (stars are mostly blurred away).
    let mean = head.iter().sum::<f32>() / N0 as f32;
    let noise = (head.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / N0 as f32)
        .sqrt()
        .max(1e-4);
    // The first clear rise: the faint top of the airglow rather than the
    // brighter edge of the Earth below it, whichever the column shows best.
    let thr = base + (8.0 * noise).max(0.08 * span);
    let i = (0..p.len() - 2).find(|&i| p[i] > thr && p[i + 1] > thr && p[i + 2] > thr)?;
    if i == 0 {
        return Some(0.0);
    }
    let (a, b) = (p[i - 1], p[i]);
    let fr = if b != a {
        ((thr - a) / (b - a)) as f64
    } else {
        0.0
    };
    Some(i as f64 - 1.0 + fr)
}

/// Rays of normalised image points under radial distortion k1 (inverse of
/// x_d = x_u (1 + k1 r_u²)), camera frame.
fn rays(xy: &[(f64, f64)], k1: f64) -> Vec<DVec3> {
    xy.iter()
        .map(|&(x, y)| {
            let rd = (x * x + y * y).sqrt();
            let mut ru = rd;
            if k1 != 0.0 && rd > 0.0 {
                for _ in 0..8 {
                    let g = ru * (1.0 + k1 * ru * ru) - rd;
                    let dg = 1.0 + 3.0 * k1 * ru * ru;
                    ru -= g / dg;
                }
            }
            let s = if rd > 0.0 { ru / rd } else { 1.0 };
            DVec3::new(x * s, y * s, -1.0).normalize()
        })
        .collect()
}

/// The unit vectors n with n·b1 = n·b2 = cos ρ (zero or two).
fn centres(b1: DVec3, b2: DVec3, rho: f64) -> Vec<DVec3> {
    let d = b1.cross(b2);
    let dn = d.length();
    let m = b1 + b2;
    let mn = m.length();
    if dn < 1e-9 || mn < 1e-9 {
        return Vec::new();
    }
    let a = rho.cos() * mn / (1.0 + b1.dot(b2));
    if a.abs() > 1.0 {
        return Vec::new();
    }
    let t = (1.0 - a * a).sqrt();
    let (u, w) = (m / mn, d / dn);
    vec![u * a + w * t, u * a - w * t]
}

/// A small deterministic generator (SplitMix64) for the RANSAC samples.
struct SplitMix(u64);
impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Fit the limb of `photo` (intrinsics `k`, camera at `geom`) for a bright
/// edge at a tangent height near `height_m` (tried from 40 km below to
/// 50 km above, in 15 km steps; the one with the most points on the circle
/// wins). `None` when the photo shows no limb that passes the checks: ≥ 40
/// points on the circle and ≥ 10 % of all the horizon points found (scans
/// over the dark night side find lights too), RMS ≤ 0.25°, spanning ≥ 25 %
/// of the image diagonal, brighter on the Earth's side than on the sky's,
/// and continuous (a horizon point near ≥ 70 % of the circle's visible arc).
pub fn fit_limb(
    photo: &LinearPhoto,
    k: &Intrinsics,
    geom: &Geometry,
    height_m: f64,
) -> Option<LimbFit> {
    let pts = horizon_points(photo);
    if pts.len() < 40 {
        return None;
    }
    let f = k.focal_px();
    let (cx, cy) = (0.5 * k.width_px as f64, 0.5 * k.height_px as f64);
    let xy: Vec<(f64, f64)> = pts
        .iter()
        .map(|&(x, y)| ((x - cx) / f, (cy - y) / f))
        .collect();
    let mut best: Option<LimbFit> = None;
    for dh in [-40e3, -25e3, -10e3, 5e3, 20e3, 35e3, 50e3] {
        let h = (height_m + dh).max(0.0);
        if let Some(fit) = fit_limb_at(photo, &pts, &xy, k, geom, h) {
            if best.is_none_or(|b| fit.inliers > b.inliers) {
                best = Some(fit);
            }
        }
    }
    best
}

/// [`fit_limb`] at one tangent height.
fn fit_limb_at(
    photo: &LinearPhoto,
    pts: &[(f64, f64)],
    xy: &[(f64, f64)],
    k: &Intrinsics,
    geom: &Geometry,
    height_m: f64,
) -> Option<LimbFit> {
    let rho = geom.tangent_angle_rad(height_m);
    let b0 = rays(xy, k.k1);
    let tol = 0.6f64.to_radians();
    let count = |n: DVec3, b: &[DVec3], tol: f64| -> usize {
        b.iter()
            .filter(|d| (d.dot(n).clamp(-1.0, 1.0).acos() - rho).abs() < tol)
            .count()
    };
    let mut rng = SplitMix(0x5eed_11a1);
    let mut best: Option<(usize, DVec3)> = None;
    for _ in 0..1500 {
        let i = rng.below(b0.len());
        let j = rng.below(b0.len());
        if i == j {
            continue;
        }
        for n in centres(b0[i], b0[j], rho) {
            let c = count(n, &b0, tol);
            if best.is_none_or(|(bc, _)| c > bc) {
                best = Some((c, n));
            }
        }
    }
    let (_, n0) = best?;
    let inl: Vec<usize> = (0..b0.len())
        .filter(|&i| (b0[i].dot(n0).clamp(-1.0, 1.0).acos() - rho).abs() < tol)
        .collect();
    let sub: Vec<(f64, f64)> = inl.iter().map(|&i| xy[i]).collect();
    let (n_fix, rms_fix) = least_squares(&sub, n0, rho, k.k1, false);
    let (n_k1, rms_k1, k1) = {
        let (n, r) = least_squares(&sub, n0, rho, k.k1, true);
        (n.0, r, n.1)
    };
    let (nadir, k1, _) = if rms_k1 < 0.8 * rms_fix && k1.abs() <= 0.15 {
        (n_k1, k1, rms_k1)
    } else {
        (n_fix.0, k.k1, rms_fix)
    };
    // Final inliers and RMS under the chosen model.
    let b = rays(xy, k1);
    let res: Vec<f64> = b
        .iter()
        .map(|d| d.dot(nadir).clamp(-1.0, 1.0).acos() - rho)
        .collect();
    let inliers: Vec<usize> = (0..b.len())
        .filter(|&i| res[i].abs() < 0.3f64.to_radians())
        .collect();
    let rms = (inliers.iter().map(|&i| res[i] * res[i]).sum::<f64>() / inliers.len().max(1) as f64)
        .sqrt();
    if inliers.len() < 40 || inliers.len() * 10 < pts.len() || rms > 0.25f64.to_radians() {
        return None;
    }
    // Span: the inliers' extent across the image.
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &i in &inliers {
        xmin = xmin.min(pts[i].0);
        xmax = xmax.max(pts[i].0);
        ymin = ymin.min(pts[i].1);
        ymax = ymax.max(pts[i].1);
    }
    let span = ((xmax - xmin).powi(2) + (ymax - ymin).powi(2)).sqrt();
    let diag = ((k.width_px as f64).powi(2) + (k.height_px as f64).powi(2)).sqrt();
    if span < 0.25 * diag {
        return None;
    }
    // A limb is a continuous edge: along the fitted circle, within the
    // image, most places have a horizon point close by (a coastline or a
    // row of towns that happens to fit gives scattered points).
    let inlier_pts: Vec<(f64, f64)> = inliers.iter().map(|&i| pts[i]).collect();
    let cover = coverage(&inlier_pts, k, k1, nadir, rho, diag);
    if cover < 0.7 {
        return None;
    }
    if !earth_side_is_brighter(photo, k, k1, nadir, rho) {
        return None;
    }
    Some(LimbFit {
        nadir_cam: nadir,
        k1,
        inliers: inliers.len(),
        points: pts.len(),
        rms_rad: rms,
    })
}

/// Fraction of the fitted circle's visible arc (sampled every 1 % of the
/// image diagonal) with a horizon point within 1.5 % of the diagonal.
fn coverage(inl: &[(f64, f64)], k: &Intrinsics, k1: f64, n: DVec3, rho: f64, diag: f64) -> f64 {
    let kk = Intrinsics { k1, ..*k };
    let (u, v) = super::polar::tangent_basis(n);
    let (sr, cr) = rho.sin_cos();
    let (w, h) = (k.width_px as f64, k.height_px as f64);
    let r_max2 = {
        let (x, y) = k.pixel_to_normalised(0.0, 0.0);
        1.1 * (x * x + y * y)
    };
    let mut arc: Vec<(f64, f64)> = Vec::new();
    let steps = 20_000;
    for i in 0..steps {
        let t = std::f64::consts::TAU * i as f64 / steps as f64;
        let d = n * cr + (u * t.cos() + v * t.sin()) * sr;
        if d.z >= -1e-6 {
            continue;
        }
        let (x, y) = (d.x / -d.z, d.y / -d.z);
        // Beyond the corners the distortion polynomial folds back.
        if x * x + y * y > r_max2 {
            continue;
        }
        let (px, py) = kk.normalised_to_pixel(x, y);
        if !(0.0..w).contains(&px) || !(0.0..h).contains(&py) {
            continue;
        }
        if arc
            .last()
            .is_none_or(|&(x, y)| ((x - px).powi(2) + (y - py).powi(2)).sqrt() >= 0.01 * diag)
        {
            arc.push((px, py));
        }
    }
    if arc.is_empty() {
        return 0.0;
    }
    let r2 = (0.015 * diag).powi(2);
    let hits = arc
        .iter()
        .filter(|&&(x, y)| {
            inl.iter()
                .any(|&(a, b)| (a - x).powi(2) + (b - y).powi(2) <= r2)
        })
        .count();
    hits as f64 / arc.len() as f64
}

/// Gauss–Newton with Huber weights (scale 0.1°) of the circle centre (two
/// tangent offsets) and optionally k1. Returns ((centre, k1), RMS).
fn least_squares(
    xy: &[(f64, f64)],
    n0: DVec3,
    rho: f64,
    k1_0: f64,
    fit_k1: bool,
) -> ((DVec3, f64), f64) {
    let (e1, e2) = super::polar::tangent_basis(n0);
    let centre = |p: [f64; 3]| (n0 + e1 * p[0] + e2 * p[1]).normalize();
    let resid = |p: [f64; 3]| -> Vec<f64> {
        let c = centre(p);
        rays(xy, p[2])
            .iter()
            .map(|d| d.dot(c).clamp(-1.0, 1.0).acos() - rho)
            .collect()
    };
    let mut p = [0.0, 0.0, k1_0];
    let np = if fit_k1 { 3 } else { 2 };
    let scale = 0.1f64.to_radians();
    for _ in 0..12 {
        let r = resid(p);
        let w: Vec<f64> = r
            .iter()
            .map(|x| {
                if x.abs() <= scale {
                    1.0
                } else {
                    scale / x.abs()
                }
            })
            .collect();
        let mut jac = vec![[0.0f64; 3]; r.len()];
        for q in 0..np {
            let h = if q == 2 { 1e-4 } else { 1e-6 };
            let mut pp = p;
            pp[q] += h;
            let rp = resid(pp);
            for i in 0..r.len() {
                jac[i][q] = (rp[i] - r[i]) / h;
            }
        }
        let mut a = [[0.0f64; 3]; 3];
        let mut g = [0.0f64; 3];
        for i in 0..r.len() {
            for u in 0..np {
                g[u] += w[i] * jac[i][u] * r[i];
                for v in 0..np {
                    a[u][v] += w[i] * jac[i][u] * jac[i][v];
                }
            }
        }
        for (u, row) in a.iter_mut().enumerate().take(np) {
            row[u] *= 1.0 + 1e-9;
            row[u] += 1e-12;
        }
        let m = nalgebra::DMatrix::from_fn(np, np, |u, v| a[u][v]);
        let b = nalgebra::DVector::from_fn(np, |u, _| -g[u]);
        let Some(d) = m.lu().solve(&b) else {
            break;
        };
        for q in 0..np {
            p[q] += d[q];
        }
        if d.norm() < 1e-10 {
            break;
        }
    }
    let r = resid(p);
    let inl: Vec<f64> = r
        .iter()
        .copied()
        .filter(|x| x.abs() < 0.3f64.to_radians())
        .collect();
    let rms = if inl.is_empty() {
        f64::INFINITY
    } else {
        (inl.iter().map(|x| x * x).sum::<f64>() / inl.len() as f64).sqrt()
    };
    ((centre(p), p[2]), rms)
}

/// Mean luminance of photo pixels within 2° inside the circle (the Earth's
/// side, where the airglow and the lit Earth are) against 2° outside it.
fn earth_side_is_brighter(
    photo: &LinearPhoto,
    k: &Intrinsics,
    k1: f64,
    n: DVec3,
    rho: f64,
) -> bool {
    let kk = Intrinsics { k1, ..*k };
    let step = (photo.width.max(photo.height) / 160).max(1);
    let band = 2f64.to_radians();
    let (mut inside, mut ni, mut outside, mut no) = (0.0f64, 0usize, 0.0f64, 0usize);
    for y in (0..photo.height).step_by(step) {
        for x in (0..photo.width).step_by(step) {
            let (u, v) = kk.pixel_to_normalised(x as f64 + 0.5, y as f64 + 0.5);
            let d = DVec3::new(u, v, -1.0).normalize();
            let a = d.dot(n).clamp(-1.0, 1.0).acos() - rho;
            let l = photo.luminance[y * photo.width + x] as f64;
            if (-band..0.0).contains(&a) {
                inside += l;
                ni += 1;
            } else if (0.0..band).contains(&a) {
                outside += l;
                no += 1;
            }
        }
    }
    ni > 0 && no > 0 && inside / ni as f64 > 2.0 * outside / no as f64
}

/// Candidates from a scan of the rotation about the nadir: the camera is
/// turned so that the limb's nadir is the true nadir, then about it in steps
/// that move the image by half a working pixel. The `n` best distinct local
/// maxima of the NCC.
pub fn scan_about_nadir(
    photo: &WorkImage,
    sky: &SkyMap,
    geom: &Geometry,
    limb: &LimbFit,
    n: usize,
) -> Vec<Candidate> {
    let c = geom.nadir_ecef;
    let r0 = rotation_between(limb.nadir_cam, c);
    // Angle between the view axis and the nadir: how far a turn about the
    // nadir moves the image centre.
    let off = (-DVec3::Z).dot(limb.nadir_cam).clamp(-1.0, 1.0).acos();
    let step = 0.5 * photo.pixel_rad / off.sin().max(0.3);
    let count = ((std::f64::consts::TAU / step).ceil() as usize).max(8);
    let scores: Vec<(f64, DMat3)> = (0..count)
        .into_par_iter()
        .map(|i| {
            let psi = i as f64 * std::f64::consts::TAU / count as f64;
            let r = orthonormalise(DMat3::from_axis_angle(c, psi) * r0);
            (ncc(photo, sky, &r), r)
        })
        .collect();
    // Local maxima (circular), best first, distinct by 4 working pixels.
    let mut idx: Vec<usize> = (0..count)
        .filter(|&i| {
            let (a, b) = ((i + count - 1) % count, (i + 1) % count);
            scores[i].0 >= scores[a].0 && scores[i].0 >= scores[b].0
        })
        .collect();
    idx.sort_by(|&a, &b| scores[b].0.total_cmp(&scores[a].0));
    let mut out: Vec<Candidate> = Vec::new();
    for i in idx {
        if out.len() >= n {
            break;
        }
        let r = scores[i].1;
        if out
            .iter()
            .any(|o| rotation_angle_rad(&o.rot_cam_to_ecef, &r) < 4.0 * photo.pixel_rad)
        {
            continue;
        }
        out.push(Candidate {
            rot_cam_to_ecef: r,
            ncc: scores[i].0,
            source: Source::Limb,
        });
    }
    out
}

/// The rotation taking unit vector `a` to unit vector `b` (about a × b).
pub fn rotation_between(a: DVec3, b: DVec3) -> DMat3 {
    let v = a.cross(b);
    let s = v.length();
    let c = a.dot(b);
    if s < 1e-12 {
        if c > 0.0 {
            return DMat3::IDENTITY;
        }
        // Opposite: a half turn about any axis perpendicular to a.
        let (e1, _) = super::polar::tangent_basis(a);
        return DMat3::from_axis_angle(e1, std::f64::consts::PI);
    }
    DMat3::from_axis_angle(v / s, s.atan2(c))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_point_centres_lie_at_the_radius_from_both() {
        let b1 = DVec3::new(0.3, 0.4, -0.8).normalize();
        let b2 = DVec3::new(-0.5, 0.3, -0.7).normalize();
        let rho = 0.9;
        let cs = centres(b1, b2, rho);
        assert_eq!(cs.len(), 2);
        for c in cs {
            assert!((c.length() - 1.0).abs() < 1e-12);
            assert!((c.dot(b1) - rho.cos()).abs() < 1e-12);
            assert!((c.dot(b2) - rho.cos()).abs() < 1e-12);
        }
    }

    #[test]
    fn rotation_between_maps_a_to_b() {
        for (a, b) in [
            (DVec3::X, DVec3::Y),
            (
                DVec3::new(0.2, -0.3, 0.9).normalize(),
                DVec3::new(-0.7, 0.1, 0.2).normalize(),
            ),
            (DVec3::Z, -DVec3::Z),
            (DVec3::Z, DVec3::Z),
        ] {
            let r = rotation_between(a, b);
            assert!((r * a - b).length() < 1e-12);
            assert!((r.determinant() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn rays_invert_the_distortion_model() {
        let k = Intrinsics {
            width_px: 1600,
            height_px: 1066,
            focal_m: 0.024,
            sensor_width_m: 0.0359,
            sensor_height_m: 0.0239,
            k1: -0.06,
        };
        let (px, py) = (1500.0, 100.0);
        let (x, y) = k.pixel_to_normalised(px, py);
        let f = k.focal_px();
        let xd = (px - 800.0) / f;
        let yd = (533.0 - py) / f;
        let r = rays(&[(xd, yd)], -0.06)[0];
        let expect = DVec3::new(x, y, -1.0).normalize();
        assert!((r - expect).length() < 1e-9);
    }
}
