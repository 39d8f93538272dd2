//! Robust two-view geometry: homography (normalised DLT, 4-point minimal
//! samples) and fundamental matrix (normalised 8-point, rank 2), each fitted
//! by RANSAC with adaptive iteration count and a local least-squares
//! re-fit on the inliers (LO-RANSAC). Deterministic: a seeded local PRNG.
//!
//! Points are `(x, y)` pixels. A homography `H` maps `src` to `dst`
//! (`dst ~ H · src`); a fundamental matrix `F` satisfies `dstᵀ F src = 0`.
//! Residuals are in `dst` pixels: transfer error for `H`, Sampson distance
//! for `F`.

use nalgebra::{Matrix3, SMatrix, SymmetricEigen, Vector3};

/// RANSAC settings.
#[derive(Debug, Clone, Copy)]
pub struct RansacParams {
    /// Inlier threshold on the residual, px.
    pub threshold_px: f64,
    /// Probability of having drawn one all-inlier sample when stopping.
    pub confidence: f64,
    /// Upper bound on the number of samples drawn.
    pub max_iterations: usize,
    /// PRNG seed (the same inputs and seed give the same result).
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            threshold_px: 3.0,
            confidence: 0.999,
            max_iterations: 2000,
            seed: 0x1550_6e0,
        }
    }
}

/// A robust fit and its diagnostics.
#[derive(Debug, Clone)]
pub struct RobustFit {
    pub model: Matrix3<f64>,
    /// One flag per correspondence.
    pub inliers: Vec<bool>,
    pub inlier_count: usize,
    /// Root mean square residual of the inliers, px.
    pub rms_px: f64,
    /// Samples drawn.
    pub iterations: usize,
}

/// SplitMix64: a tiny, good-enough PRNG for sampling (no global state).
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (n > 0), by rejection to avoid modulo bias.
    pub fn below(&mut self, n: usize) -> usize {
        let n = n as u64;
        let zone = u64::MAX - u64::MAX % n;
        loop {
            let v = self.next_u64();
            if v < zone {
                return (v % n) as usize;
            }
        }
    }
    /// `k` distinct indices in `0..n` (k ≤ n).
    pub fn sample(&mut self, n: usize, k: usize, out: &mut Vec<usize>) {
        out.clear();
        while out.len() < k {
            let i = self.below(n);
            if !out.contains(&i) {
                out.push(i);
            }
        }
    }
}

/// Similarity transform `T` (translation + isotropic scale) that moves the
/// points' centroid to the origin and their mean distance to √2 (Hartley).
fn normaliser(pts: &[(f64, f64)], idx: &[usize]) -> Option<Matrix3<f64>> {
    let n = idx.len() as f64;
    let (mut cx, mut cy) = (0.0, 0.0);
    for &i in idx {
        cx += pts[i].0;
        cy += pts[i].1;
    }
    cx /= n;
    cy /= n;
    let mean_d = idx
        .iter()
        .map(|&i| ((pts[i].0 - cx).powi(2) + (pts[i].1 - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    if !(mean_d > 1e-12) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_d;
    Some(Matrix3::new(
        s,
        0.0,
        -s * cx,
        0.0,
        s,
        -s * cy,
        0.0,
        0.0,
        1.0,
    ))
}

fn apply(t: &Matrix3<f64>, p: (f64, f64)) -> (f64, f64) {
    let v = t * Vector3::new(p.0, p.1, 1.0);
    (v.x / v.z, v.y / v.z)
}

/// Unit eigenvector of the smallest eigenvalue of a symmetric 9×9 matrix.
fn null_vector(ata: SMatrix<f64, 9, 9>) -> Option<Matrix3<f64>> {
    let eig = SymmetricEigen::new(ata);
    let (imin, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let v = eig.eigenvectors.column(imin);
    let m = Matrix3::new(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8]);
    m.iter().all(|x| x.is_finite()).then_some(m)
}

fn accumulate(ata: &mut SMatrix<f64, 9, 9>, row: &[f64; 9]) {
    for r in 0..9 {
        for c in 0..9 {
            ata[(r, c)] += row[r] * row[c];
        }
    }
}

/// Homography from `src[i] → dst[i]` for the correspondences `idx` (≥ 4),
/// by the normalised direct linear transform (least squares for > 4).
pub fn homography_dlt(
    src: &[(f64, f64)],
    dst: &[(f64, f64)],
    idx: &[usize],
) -> Option<Matrix3<f64>> {
    if idx.len() < 4 {
        return None;
    }
    let ts = normaliser(src, idx)?;
    let td = normaliser(dst, idx)?;
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for &i in idx {
        let (x, y) = apply(&ts, src[i]);
        let (u, v) = apply(&td, dst[i]);
        accumulate(&mut ata, &[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
        accumulate(&mut ata, &[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
    }
    let hn = null_vector(ata)?;
    let h = td.try_inverse()? * hn * ts;
    let scale = h[(2, 2)];
    if scale.abs() < 1e-15 {
        return None;
    }
    let h = h / scale;
    h.iter().all(|x| x.is_finite()).then_some(h)
}

/// Fundamental matrix (`dstᵀ F src = 0`, rank 2) for the correspondences
/// `idx` (≥ 8), by the normalised 8-point algorithm. Scaled to unit norm.
pub fn fundamental_8pt(
    src: &[(f64, f64)],
    dst: &[(f64, f64)],
    idx: &[usize],
) -> Option<Matrix3<f64>> {
    if idx.len() < 8 {
        return None;
    }
    let ts = normaliser(src, idx)?;
    let td = normaliser(dst, idx)?;
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for &i in idx {
        let (x, y) = apply(&ts, src[i]);
        let (u, v) = apply(&td, dst[i]);
        accumulate(&mut ata, &[u * x, u * y, u, v * x, v * y, v, x, y, 1.0]);
    }
    let fnorm = null_vector(ata)?;
    let svd = fnorm.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut s = svd.singular_values;
    // Singular values are sorted in decreasing order.
    s[2] = 0.0;
    let f = u * Matrix3::from_diagonal(&s) * vt;
    let f = td.transpose() * f * ts;
    let n = f.norm();
    (n > 0.0 && n.is_finite()).then(|| f / n)
}

/// Squared transfer error `|H·src − dst|²`, px² (∞ when `src` maps to infinity).
pub fn transfer_error2(h: &Matrix3<f64>, src: (f64, f64), dst: (f64, f64)) -> f64 {
    let v = h * Vector3::new(src.0, src.1, 1.0);
    if v.z.abs() < 1e-12 {
        return f64::INFINITY;
    }
    (v.x / v.z - dst.0).powi(2) + (v.y / v.z - dst.1).powi(2)
}

/// Squared Sampson distance of a correspondence to `F`, px².
pub fn sampson_error2(f: &Matrix3<f64>, src: (f64, f64), dst: (f64, f64)) -> f64 {
    let p = Vector3::new(src.0, src.1, 1.0);
    let q = Vector3::new(dst.0, dst.1, 1.0);
    let fp = f * p;
    let ftq = f.transpose() * q;
    let e = q.dot(&fp);
    let d = fp.x * fp.x + fp.y * fp.y + ftq.x * ftq.x + ftq.y * ftq.y;
    if d <= 0.0 { f64::INFINITY } else { e * e / d }
}

/// Twice the signed area of the triangle `abc`, px².
fn area2(a: (f64, f64), b: (f64, f64), c: (f64, f64)) -> f64 {
    (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)
}

/// Largest ratio between the local scales of a plausible homography (and
/// of a minimal sample's triangle areas, squared): photo and render show the
/// same scene at similar scales, so a model that shrinks or stretches a region
/// by more than this is a degenerate fit (e.g. matches collapsed onto a line).
pub const MAX_SCALE_RATIO: f64 = 10.0;

/// Whether a 4-point sample cannot give a plausible homography: three points
/// (nearly) collinear in either image, a triangle whose orientation flips
/// between the images (a mirror or a fold), or whose area changes by more
/// than `MAX_SCALE_RATIO²`.
fn degenerate_sample(src: &[(f64, f64)], dst: &[(f64, f64)], s: &[usize]) -> bool {
    const TRIPLETS: [[usize; 3]; 4] = [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]];
    let max_ratio = MAX_SCALE_RATIO * MAX_SCALE_RATIO;
    TRIPLETS.iter().any(|t| {
        let a = area2(src[s[t[0]]], src[s[t[1]]], src[s[t[2]]]);
        let b = area2(dst[s[t[0]]], dst[s[t[1]]], dst[s[t[2]]]);
        let ratio = b.abs() / a.abs();
        a.abs() < 1.0
            || b.abs() < 1.0
            || a.signum() != b.signum()
            || !(1.0 / max_ratio..=max_ratio).contains(&ratio)
    })
}

/// Whether a homography is plausible around `p`: it keeps the orientation
/// there and its local scales (singular values of the Jacobian) lie within
/// `[1/MAX_SCALE_RATIO, MAX_SCALE_RATIO]`.
pub fn plausible_homography(h: &Matrix3<f64>, p: (f64, f64)) -> bool {
    let v = h * Vector3::new(p.0, p.1, 1.0);
    if !(v.z.abs() > 1e-12) {
        return false;
    }
    let (u, w) = (v.x / v.z, v.y / v.z);
    // Jacobian of (x, y) ↦ (u, w).
    let j = nalgebra::Matrix2::new(
        (h[(0, 0)] - u * h[(2, 0)]) / v.z,
        (h[(0, 1)] - u * h[(2, 1)]) / v.z,
        (h[(1, 0)] - w * h[(2, 0)]) / v.z,
        (h[(1, 1)] - w * h[(2, 1)]) / v.z,
    );
    if !(j.determinant() > 0.0) {
        return false;
    }
    let sv = j.singular_values();
    let (hi, lo) = (sv.max(), sv.min());
    lo > 1.0 / MAX_SCALE_RATIO && hi < MAX_SCALE_RATIO
}

/// Iterations needed to draw an all-inlier sample of `k` with probability
/// `conf` when a fraction `w` of the data are inliers.
fn needed_iterations(w: f64, k: i32, conf: f64, cap: usize) -> usize {
    let good = w.powi(k);
    if good >= 1.0 {
        return 1;
    }
    if good <= 0.0 {
        return cap;
    }
    let n = (1.0 - conf).ln() / (1.0 - good).ln();
    if n.is_finite() {
        (n.ceil() as usize).min(cap)
    } else {
        cap
    }
}

/// The generic RANSAC loop: `fit` estimates a model from indices, `err2`
/// gives a squared residual, `minimal` is the sample size.
fn ransac(
    src: &[(f64, f64)],
    dst: &[(f64, f64)],
    minimal: usize,
    p: &RansacParams,
    fit: impl Fn(&[usize]) -> Option<Matrix3<f64>>,
    err2: impl Fn(&Matrix3<f64>, (f64, f64), (f64, f64)) -> f64,
    degenerate: impl Fn(&[usize]) -> bool,
) -> Option<RobustFit> {
    let n = src.len();
    if n < minimal || dst.len() != n {
        return None;
    }
    let thr2 = p.threshold_px * p.threshold_px;
    let score = |m: &Matrix3<f64>| -> (usize, f64) {
        // Inlier count, then the truncated squared error as a tie-break
        // (MSAC-like: among models with equal support prefer the tighter one).
        let mut count = 0;
        let mut cost = 0.0;
        for i in 0..n {
            let e = err2(m, src[i], dst[i]);
            if e < thr2 {
                count += 1;
                cost += e;
            } else {
                cost += thr2;
            }
        }
        (count, cost)
    };
    let mut rng = SplitMix64::new(p.seed);
    let mut sample = Vec::with_capacity(minimal);
    let mut best: Option<(Matrix3<f64>, usize, f64)> = None;
    let mut needed = p.max_iterations.max(1);
    let mut it = 0;
    while it < needed {
        it += 1;
        rng.sample(n, minimal, &mut sample);
        if degenerate(&sample) {
            continue;
        }
        let Some(m) = fit(&sample) else { continue };
        let (count, cost) = score(&m);
        let better = best
            .as_ref()
            .is_none_or(|b| count > b.1 || (count == b.1 && cost < b.2));
        if better {
            best = Some((m, count, cost));
            needed = needed_iterations(
                count as f64 / n as f64,
                minimal as i32,
                p.confidence,
                p.max_iterations,
            );
        }
    }
    let (mut model, mut count, mut cost) = best?;
    if count < minimal {
        return None;
    }
    // Local optimisation: least squares on the inliers while it helps.
    for _ in 0..5 {
        let idx: Vec<usize> = (0..n)
            .filter(|&i| err2(&model, src[i], dst[i]) < thr2)
            .collect();
        let Some(m) = fit(&idx) else { break };
        let (c, k) = score(&m);
        if c > count || (c == count && k < cost) {
            (model, count, cost) = (m, c, k);
        } else {
            break;
        }
    }
    let errs: Vec<f64> = (0..n).map(|i| err2(&model, src[i], dst[i])).collect();
    let inliers: Vec<bool> = errs.iter().map(|&e| e < thr2).collect();
    let inlier_count = inliers.iter().filter(|&&b| b).count();
    let sum2: f64 = errs.iter().filter(|&&e| e < thr2).sum();
    Some(RobustFit {
        model,
        inliers,
        inlier_count,
        rms_px: if inlier_count > 0 {
            (sum2 / inlier_count as f64).sqrt()
        } else {
            0.0
        },
        iterations: it,
    })
}

/// RANSAC homography `src → dst`; `None` with fewer than 4 correspondences,
/// when no non-degenerate sample gives a model, or when the best model is
/// not [`plausible_homography`] at the centroid of its inliers.
pub fn ransac_homography(
    src: &[(f64, f64)],
    dst: &[(f64, f64)],
    p: &RansacParams,
) -> Option<RobustFit> {
    ransac(
        src,
        dst,
        4,
        p,
        |idx| homography_dlt(src, dst, idx),
        transfer_error2,
        |s| degenerate_sample(src, dst, s),
    )
    .filter(|fit| {
        // Judge the model where its support is.
        let (mut cx, mut cy) = (0.0, 0.0);
        for (p, _) in src.iter().zip(&fit.inliers).filter(|(_, i)| **i) {
            cx += p.0;
            cy += p.1;
        }
        let n = fit.inlier_count.max(1) as f64;
        plausible_homography(&fit.model, (cx / n, cy / n))
    })
}

/// RANSAC fundamental matrix (`dstᵀ F src = 0`); `None` with fewer than 8
/// correspondences. Note: two views from the same centre (a render made at
/// the photo's camera position) are related by a homography and leave `F`
/// undetermined; prefer the homography there.
pub fn ransac_fundamental(
    src: &[(f64, f64)],
    dst: &[(f64, f64)],
    p: &RansacParams,
) -> Option<RobustFit> {
    ransac(
        src,
        dst,
        8,
        p,
        |idx| fundamental_8pt(src, dst, idx),
        sampson_error2,
        |_| false,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth_h() -> Matrix3<f64> {
        Matrix3::new(0.95, -0.2, 40.0, 0.18, 1.02, -25.0, 1.0e-4, -5.0e-5, 1.0)
    }

    /// A grid of points, their images under `h`, and every 4th replaced by an outlier.
    fn data(h: &Matrix3<f64>) -> (Vec<(f64, f64)>, Vec<(f64, f64)>, Vec<bool>) {
        let mut rng = SplitMix64::new(7);
        let (mut s, mut d, mut truth) = (vec![], vec![], vec![]);
        for i in 0..200 {
            let p = ((i % 20) as f64 * 30.0 + 5.0, (i / 20) as f64 * 40.0 + 3.0);
            let q = apply(h, p);
            if i % 4 == 0 {
                let r = (rng.below(640) as f64, rng.below(480) as f64);
                let good = transfer_error2(h, p, r) < 9.0;
                s.push(p);
                d.push(r);
                truth.push(good);
            } else {
                // ±0.5 px noise
                let nx = (rng.below(1001) as f64 - 500.0) / 1000.0;
                let ny = (rng.below(1001) as f64 - 500.0) / 1000.0;
                s.push(p);
                d.push((q.0 + nx, q.1 + ny));
                truth.push(true);
            }
        }
        (s, d, truth)
    }

    #[test]
    fn dlt_recovers_an_exact_homography() {
        let h = truth_h();
        let src: Vec<(f64, f64)> = vec![
            (0.0, 0.0),
            (600.0, 10.0),
            (580.0, 470.0),
            (20.0, 440.0),
            (300.0, 200.0),
        ];
        let dst: Vec<(f64, f64)> = src.iter().map(|&p| apply(&h, p)).collect();
        for idx in [vec![0, 1, 2, 3], vec![0, 1, 2, 3, 4]] {
            let e = homography_dlt(&src, &dst, &idx).unwrap();
            assert!((e - h).norm() < 1e-8, "{e}");
        }
    }

    #[test]
    fn ransac_homography_flags_the_outliers() {
        let h = truth_h();
        let (s, d, truth) = data(&h);
        let fit = ransac_homography(&s, &d, &RansacParams::default()).unwrap();
        assert_eq!(fit.inliers, truth);
        // Over the 640×480 area the fitted model stays within 0.5 px of the truth.
        for p in [(0.0, 0.0), (640.0, 0.0), (640.0, 480.0), (0.0, 480.0)] {
            assert!(transfer_error2(&fit.model, p, apply(&h, p)).sqrt() < 0.5);
        }
        assert!(fit.rms_px < 0.6, "rms {}", fit.rms_px);
        // Deterministic for a fixed seed.
        let again = ransac_homography(&s, &d, &RansacParams::default()).unwrap();
        assert_eq!(again.model, fit.model);
    }

    #[test]
    fn ransac_fundamental_fits_a_two_view_scene() {
        // Two pinhole cameras (f = 500 px, centre (320, 240)) looking at a
        // non-planar point cloud; camera 2 is translated and rotated.
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
        let r = nalgebra::Rotation3::from_euler_angles(0.02, -0.1, 0.03).into_inner();
        let t = Vector3::new(-1.0, 0.1, 0.05);
        let mut rng = SplitMix64::new(3);
        let (mut s, mut d, mut truth) = (vec![], vec![], vec![]);
        for i in 0..150 {
            let x = Vector3::new(
                rng.below(2000) as f64 / 500.0 - 2.0,
                rng.below(2000) as f64 / 660.0 - 1.5,
                5.0 + rng.below(1000) as f64 / 200.0,
            );
            let p1 = k * x;
            let p2 = k * (r * x + t);
            s.push((p1.x / p1.z, p1.y / p1.z));
            if i % 5 == 0 {
                d.push((rng.below(640) as f64, rng.below(480) as f64));
                truth.push(false);
            } else {
                d.push((p2.x / p2.z, p2.y / p2.z));
                truth.push(true);
            }
        }
        let fit = ransac_fundamental(
            &s,
            &d,
            &RansacParams {
                threshold_px: 1.0,
                ..Default::default()
            },
        )
        .unwrap();
        // Every true correspondence is an inlier; a random outlier can fall on
        // its epipolar line by chance, so allow a few.
        let missed = truth
            .iter()
            .zip(&fit.inliers)
            .filter(|(t, f)| **t && !**f)
            .count();
        let false_pos = truth
            .iter()
            .zip(&fit.inliers)
            .filter(|(t, f)| !**t && **f)
            .count();
        assert_eq!(missed, 0);
        assert!(false_pos <= 3, "{false_pos} outliers accepted");
        // Noise-free correspondences lie on their epipolar lines, up to the
        // pull of the few outliers accepted into the least-squares re-fit.
        let worst = (0..s.len())
            .filter(|&i| truth[i])
            .map(|i| sampson_error2(&fit.model, s[i], d[i]).sqrt())
            .fold(0.0, f64::max);
        assert!(worst < 0.3, "true correspondences up to {worst} px off");
        assert!(fit.model.determinant().abs() < 1e-9);
    }

    #[test]
    fn degenerate_homographies_are_refused() {
        // Correspondences collapsed onto a line in dst: no plausible model.
        let src: Vec<(f64, f64)> = (0..60)
            .map(|i| ((i % 10) as f64 * 50.0, (i / 10) as f64 * 60.0))
            .collect();
        let dst: Vec<(f64, f64)> = src
            .iter()
            .map(|p| (p.0 * 0.9 + p.1 * 0.01, 100.0 + p.0 * 0.002))
            .collect();
        assert!(ransac_homography(&src, &dst, &RansacParams::default()).is_none());
        // A mirror image is refused too.
        let mirrored: Vec<(f64, f64)> = src.iter().map(|p| (600.0 - p.0, p.1)).collect();
        assert!(ransac_homography(&src, &mirrored, &RansacParams::default()).is_none());
        // The Jacobian test itself.
        assert!(plausible_homography(&truth_h(), (300.0, 200.0)));
        let squash = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.05, 0.0, 0.0, 0.0, 1.0);
        assert!(!plausible_homography(&squash, (300.0, 200.0)));
    }

    #[test]
    fn too_few_points_give_none() {
        let p = vec![(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)];
        assert!(ransac_homography(&p, &p, &RansacParams::default()).is_none());
        assert!(ransac_fundamental(&p, &p, &RansacParams::default()).is_none());
    }
}
