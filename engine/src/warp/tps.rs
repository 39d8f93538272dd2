//! Thin-plate spline (TPS) interpolation in the plane (Duchon 1976,
//! Bookstein 1989), the transform GDAL's `-tps` uses.
//!
//! The spline maps source points `p` to targets `f(p) = a₀ + a₁x + a₂y +
//! Σᵢ wᵢ φ(|p − pᵢ|)` with `φ(r) = r² ln r`, independently for the two target
//! coordinates. The weights solve
//!
//! ```text
//! [ K + λI  P ] [w]   [t]        K_ij = φ(|p_i − p_j|),  P_i = (1, x_i, y_i)
//! [ Pᵀ      0 ] [a] = [0]
//! ```
//!
//! With λ = 0 the spline interpolates the targets exactly and is the
//! minimiser of the bending energy among all interpolants; λ > 0 trades
//! exactness for smoothness (a smoothing spline) for noisy control points.
//!
//! Numerics:
//! - Source and target coordinates are centred and scaled (isotropically,
//!   to unit RMS radius) before solving; λ is therefore dimensionless and
//!   relative to a kernel whose entries are O(1). The TPS itself is
//!   invariant under this change of frame (for λ = 0 the fitted function is
//!   the same), only the conditioning improves.
//! - The affine part is eliminated with the three Householder reflections of
//!   the QR factorisation of `P`: on the orthogonal complement of the affine
//!   functions `K` is positive definite (φ is conditionally positive definite
//!   of order 2), so the remaining (N−3)² system is solved by a blocked,
//!   multi-threaded Cholesky factorisation (N³/3 flops; N = 2000 takes a
//!   fraction of a second, N = 5000 a few seconds and 2·200 MB).
//! - Control points whose source coordinates are bit-identical are merged
//!   (their targets averaged) and reported, instead of making the system
//!   singular; fewer than three distinct or only collinear points are an
//!   error that says so.

use crate::{Error, Result};
use nalgebra::{DMatrix, DMatrixViewMut};
use rayon::prelude::*;

/// The fitted spline. Evaluate with [`Tps::eval`]; cost O(N) per point.
#[derive(Clone, Debug)]
pub struct Tps {
    src_centre: [f64; 2],
    src_scale: f64,
    dst_centre: [f64; 2],
    dst_scale: f64,
    /// Control points in the normalised source frame (structure of arrays,
    /// so that the kernel sum in [`Tps::eval`] vectorises), padded with
    /// zero-weight copies of the origin to a multiple of [`LANES`].
    nodes: Nodes,
    /// Affine part in the normalised frames: `[a₀, a₁, a₂]` per target axis.
    affine: [[f64; 3]; 2],
    /// Number of distinct control points (without padding).
    n: usize,
    lambda: f64,
}

#[derive(Clone, Debug, Default)]
struct Nodes {
    x: Vec<f64>,
    y: Vec<f64>,
    /// Weights of the two target coordinates, each multiplied by ½ because
    /// the sum uses `d² ln d² = 2 φ`.
    wx: Vec<f64>,
    wy: Vec<f64>,
}

/// Accumulators of the kernel sums (the f64 sums are split over lanes by
/// hand: the compiler may not reassociate a single sum).
const LANES: usize = 4;
/// Kernel values computed per block before they are summed.
const EVAL_BLOCK: usize = 256;

/// A fitted spline and what the fit did to the input.
#[derive(Clone, Debug)]
pub struct TpsFit {
    pub tps: Tps,
    /// `(kept, merged)` input indices: point `merged` had exactly the same
    /// source coordinates as `kept` and was folded into it (the kept point's
    /// target is the mean of the group's targets). Sorted by `merged`.
    pub merged: Vec<(usize, usize)>,
}

/// Smallest ratio of the two principal variances of the (distinct) source
/// points: below it the points are considered collinear (the narrow side is
/// under 1e-6 of the long side) and the affine part is not determined.
const COLLINEAR_EIGEN_RATIO: f64 = 1e-12;

impl Tps {
    /// Fits the spline that maps `src[i]` to `dst[i]`, with regularisation
    /// `lambda ≥ 0` (0 = exact interpolation; see the module docs for its
    /// scale). Units are the caller's: pixels, degrees, metres.
    ///
    /// Errors: different lengths, a non-finite coordinate (named by index),
    /// a negative or non-finite λ, fewer than 3 distinct source points, all
    /// source points collinear, or a system that is numerically singular.
    pub fn fit(src: &[(f64, f64)], dst: &[(f64, f64)], lambda: f64) -> Result<TpsFit> {
        let Prepared {
            u,
            t,
            merged,
            src_centre,
            src_scale,
            dst_centre,
            dst_scale,
            ..
        } = prepare(src, dst, lambda)?;
        let n = u.len();
        let (weights, affine) = solve(&u, &t, lambda)?;
        let padded = n.div_ceil(LANES) * LANES;
        let mut nodes = Nodes {
            x: vec![0.0; padded],
            y: vec![0.0; padded],
            wx: vec![0.0; padded],
            wy: vec![0.0; padded],
        };
        for (i, (p, w)) in u.iter().zip(&weights).enumerate() {
            nodes.x[i] = p[0];
            nodes.y[i] = p[1];
            nodes.wx[i] = 0.5 * w[0];
            nodes.wy[i] = 0.5 * w[1];
        }
        Ok(TpsFit {
            tps: Tps {
                src_centre,
                src_scale,
                dst_centre,
                dst_scale,
                nodes,
                affine,
                n,
                lambda,
            },
            merged,
        })
    }

    /// The spline at `(x, y)` (source units), in target units.
    pub fn eval(&self, x: f64, y: f64) -> (f64, f64) {
        let u = (x - self.src_centre[0]) / self.src_scale;
        let v = (y - self.src_centre[1]) / self.src_scale;
        let mut sx = [0.0f64; LANES];
        let mut sy = [0.0f64; LANES];
        let mut k = [0.0f64; EVAL_BLOCK];
        let nd = &self.nodes;
        let mut start = 0;
        while start < nd.x.len() {
            let end = (start + EVAL_BLOCK).min(nd.x.len());
            let k = &mut k[..end - start];
            // Kernel values: a plain loop over slices, which vectorises.
            for ((kv, &x), &y) in k.iter_mut().zip(&nd.x[start..end]).zip(&nd.y[start..end]) {
                let (du, dv) = (u - x, v - y);
                let d2 = du * du + dv * dv;
                *kv = d2 * ln_nonneg(d2);
            }
            let (wx, wy) = (&nd.wx[start..end], &nd.wy[start..end]);
            for ((k4, x4), y4) in k
                .chunks_exact(LANES)
                .zip(wx.chunks_exact(LANES))
                .zip(wy.chunks_exact(LANES))
            {
                for l in 0..LANES {
                    sx[l] += x4[l] * k4[l];
                    sy[l] += y4[l] * k4[l];
                }
            }
            start = end;
        }
        let [ax, ay] = self.affine;
        let fx = ax[0] + ax[1] * u + ax[2] * v + (sx[0] + sx[1]) + (sx[2] + sx[3]);
        let fy = ay[0] + ay[1] * u + ay[2] * v + (sy[0] + sy[1]) + (sy[2] + sy[3]);
        (
            self.dst_centre[0] + self.dst_scale * fx,
            self.dst_centre[1] + self.dst_scale * fy,
        )
    }

    /// Number of distinct control points the spline goes through.
    pub fn num_points(&self) -> usize {
        self.n
    }

    /// The regularisation the spline was fitted with.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }
}

/// Validated, de-duplicated control points in the normalised frames.
struct Prepared {
    /// Distinct source points, normalised.
    u: Vec<[f64; 2]>,
    /// Their (group-mean) targets, normalised.
    t: Vec<[f64; 2]>,
    /// Their (group-mean) targets in target units.
    targets: Vec<(f64, f64)>,
    merged: Vec<(usize, usize)>,
    src_centre: [f64; 2],
    src_scale: f64,
    dst_centre: [f64; 2],
    dst_scale: f64,
}

/// Input checks, duplicate merging, normalisation and the collinearity
/// check shared by [`Tps::fit`] and [`Tps::leave_one_out`].
fn prepare(src: &[(f64, f64)], dst: &[(f64, f64)], lambda: f64) -> Result<Prepared> {
    if src.len() != dst.len() {
        return Err(Error::param(
            "control points",
            format!("{} source and {} target points", src.len(), dst.len()),
        ));
    }
    if !(lambda.is_finite() && lambda >= 0.0) {
        return Err(Error::param(
            "lambda",
            format!("{lambda} is not a finite number ≥ 0"),
        ));
    }
    for (i, (s, d)) in src.iter().zip(dst).enumerate() {
        if ![s.0, s.1, d.0, d.1].iter().all(|v| v.is_finite()) {
            return Err(Error::param(
                "control points",
                format!("point {i} has a non-finite coordinate: {s:?} -> {d:?}"),
            ));
        }
    }
    let (pts, targets, merged) = merge_duplicates(src, dst);
    let n = pts.len();
    if n < 3 {
        return Err(Error::param(
            "control points",
            format!(
                "a thin-plate spline needs at least 3 distinct, non-collinear points; got {n} distinct of {}",
                src.len()
            ),
        ));
    }
    let (src_centre, src_scale) = centre_and_scale(&pts);
    let (dst_centre, dst_scale) = centre_and_scale(&targets);
    let norm = |p: &(f64, f64), c: [f64; 2], s: f64| [(p.0 - c[0]) / s, (p.1 - c[1]) / s];
    let u: Vec<[f64; 2]> = pts.iter().map(|p| norm(p, src_centre, src_scale)).collect();
    let t: Vec<[f64; 2]> = targets
        .iter()
        .map(|p| norm(p, dst_centre, dst_scale))
        .collect();
    check_not_collinear(&u)?;
    Ok(Prepared {
        u,
        t,
        targets,
        merged,
        src_centre,
        src_scale,
        dst_centre,
        dst_scale,
    })
}

/// Natural logarithm for `x ≥ 0` without branches (so that it vectorises):
/// `x = 2ᵉ·m` with `m ∈ [√½, √2)`, `ln m = 2 atanh((m−1)/(m+1))` by its
/// series to z⁹ (relative error < 1e-15 there). For `x = 0` it returns a
/// finite value near −709, so `x · ln(x)` is 0 as the kernel needs.
#[inline(always)]
fn ln_nonneg(x: f64) -> f64 {
    const SQRT_HALF_BITS: u64 = 0x3FE6_A09E_667F_3BCD;
    const BIAS: u64 = 1023;
    let bits = x.to_bits();
    // Biased exponent of x/√½, i.e. e + 1023 with x = 2ᵉ·m, m ∈ [√½, √2).
    let eb = bits.wrapping_sub(SQRT_HALF_BITS).wrapping_add(BIAS << 52) >> 52;
    let m = f64::from_bits(bits.wrapping_sub(eb.wrapping_sub(BIAS) << 52));
    // e as f64 via the 2⁵² magic constant (no integer→float conversion).
    let e = f64::from_bits(0x4330_0000_0000_0000 | eb) - (4_503_599_627_370_496.0 + BIAS as f64);
    let s = (m - 1.0) / (m + 1.0);
    let z = s * s;
    // 1 + z/3 + z²/5 + … + z⁹/19 by Horner, coefficients folded at compile time.
    const C: [f64; 10] = {
        let mut c = [0.0; 10];
        let mut k = 0;
        while k < 10 {
            c[k] = 1.0 / (2 * k + 1) as f64;
            k += 1;
        }
        c
    };
    let mut p = C[9];
    let mut k = 9;
    while k > 0 {
        k -= 1;
        p = p * z + C[k];
    }
    e * std::f64::consts::LN_2 + 2.0 * s * p
}

/// Merges points with bit-identical source coordinates, averaging their
/// targets. Returns the distinct points (in order of first occurrence),
/// their targets and the `(kept, merged)` index pairs.
#[allow(clippy::type_complexity)]
fn merge_duplicates(
    src: &[(f64, f64)],
    dst: &[(f64, f64)],
) -> (Vec<(f64, f64)>, Vec<(f64, f64)>, Vec<(usize, usize)>) {
    // +0.0 and −0.0 compare equal but differ in bits: normalise them first.
    let canon = |v: f64| if v == 0.0 { 0.0 } else { v };
    let src: Vec<(f64, f64)> = src.iter().map(|p| (canon(p.0), canon(p.1))).collect();
    let mut order: Vec<usize> = (0..src.len()).collect();
    order.sort_by_key(|&i| (key_of(&src, i), i));
    let mut group_of = vec![usize::MAX; src.len()];
    let mut merged = Vec::new();
    let mut g = 0;
    while g < order.len() {
        let mut e = g + 1;
        while e < order.len() && key_of(&src, order[e]) == key_of(&src, order[g]) {
            e += 1;
        }
        let kept = order[g]; // smallest index of the group (stable sort by index)
        for &i in &order[g..e] {
            group_of[i] = kept;
            if i != kept {
                merged.push((kept, i));
            }
        }
        g = e;
    }
    merged.sort_by_key(|&(_, m)| m);
    let mut pts = Vec::new();
    let mut targets = Vec::new();
    let mut slot = vec![usize::MAX; src.len()];
    let mut count = Vec::new();
    for i in 0..src.len() {
        let k = group_of[i];
        if slot[k] == usize::MAX {
            slot[k] = pts.len();
            pts.push(src[k]);
            targets.push((0.0, 0.0));
            count.push(0usize);
        }
        let s = slot[k];
        targets[s].0 += dst[i].0;
        targets[s].1 += dst[i].1;
        count[s] += 1;
    }
    for (t, &c) in targets.iter_mut().zip(&count) {
        t.0 /= c as f64;
        t.1 /= c as f64;
    }
    (pts, targets, merged)
}

fn key_of(src: &[(f64, f64)], i: usize) -> (u64, u64) {
    (src[i].0.to_bits(), src[i].1.to_bits())
}

/// Mean and RMS distance from the mean (1 when all points coincide).
fn centre_and_scale(p: &[(f64, f64)]) -> ([f64; 2], f64) {
    let n = p.len() as f64;
    let cx = p.iter().map(|q| q.0).sum::<f64>() / n;
    let cy = p.iter().map(|q| q.1).sum::<f64>() / n;
    let ms = p
        .iter()
        .map(|q| (q.0 - cx).powi(2) + (q.1 - cy).powi(2))
        .sum::<f64>()
        / n;
    let s = ms.sqrt();
    ([cx, cy], if s > 0.0 && s.is_finite() { s } else { 1.0 })
}

/// Fails when the normalised points (unit RMS radius) lie on a line.
fn check_not_collinear(u: &[[f64; 2]]) -> Result<()> {
    let n = u.len() as f64;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in u {
        sxx += p[0] * p[0];
        syy += p[1] * p[1];
        sxy += p[0] * p[1];
    }
    let (sxx, syy, sxy) = (sxx / n, syy / n, sxy / n);
    let tr = sxx + syy;
    let disc = ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt();
    let (lmax, lmin) = (0.5 * (tr + disc), 0.5 * (tr - disc));
    if lmin <= COLLINEAR_EIGEN_RATIO * lmax {
        return Err(Error::param(
            "control points",
            format!(
                "all {} distinct points are collinear (their spread across the line is {:.1e} of the spread along it); a thin-plate spline needs points off a single line",
                u.len(),
                (lmin.max(0.0) / lmax).sqrt()
            ),
        ));
    }
    Ok(())
}

/// A Householder reflection `H = I − τ v vᵀ` (v has zeros above its pivot).
struct Reflector {
    v: Vec<f64>,
    tau: f64,
}

impl Reflector {
    /// The reflection that maps `x[k..]` onto a multiple of e_k; returns it
    /// and that multiple (the diagonal entry of R).
    fn new(x: &[f64], k: usize) -> (Self, f64) {
        let n = x.len();
        let norm = x[k..].iter().map(|v| v * v).sum::<f64>().sqrt();
        let mut v = vec![0.0; n];
        if norm == 0.0 {
            return (Reflector { v, tau: 0.0 }, 0.0);
        }
        // alpha has the opposite sign of x_k to avoid cancellation.
        let alpha = if x[k] > 0.0 { -norm } else { norm };
        v[k..].copy_from_slice(&x[k..]);
        v[k] -= alpha;
        let vnorm2 = v[k..].iter().map(|t| t * t).sum::<f64>();
        (
            Reflector {
                v,
                tau: 2.0 / vnorm2,
            },
            alpha,
        )
    }

    /// x ← H x.
    fn apply(&self, x: &mut [f64]) {
        let d = self.tau * self.v.iter().zip(x.iter()).map(|(a, b)| a * b).sum::<f64>();
        for (xi, vi) in x.iter_mut().zip(&self.v) {
            *xi -= d * vi;
        }
    }

    /// A ← H A H for a symmetric A (column-major), as a rank-2 update:
    /// p = τ A v, q = p − ½ τ (vᵀp) v, A ← A − v qᵀ − q vᵀ.
    fn apply_two_sided(&self, a: &mut DMatrix<f64>) {
        let n = a.nrows();
        let v = &self.v;
        let tau = self.tau;
        if tau == 0.0 {
            return;
        }
        let p: Vec<f64> = a
            .as_slice()
            .par_chunks(n)
            .map(|col| tau * col.iter().zip(v).map(|(x, y)| x * y).sum::<f64>())
            .collect();
        let vp: f64 = v.iter().zip(&p).map(|(x, y)| x * y).sum();
        let q: Vec<f64> = p
            .iter()
            .zip(v)
            .map(|(pi, vi)| pi - 0.5 * tau * vp * vi)
            .collect();
        a.as_mut_slice()
            .par_chunks_mut(n)
            .enumerate()
            .for_each(|(j, col)| {
                let (vj, qj) = (v[j], q[j]);
                for (i, c) in col.iter_mut().enumerate() {
                    *c -= v[i] * qj + q[i] * vj;
                }
            });
    }
}

/// Solves the TPS system in the normalised frame. Returns the kernel weights
/// (per point, two target axes) and the affine coefficients.
#[allow(clippy::type_complexity)]
fn solve(u: &[[f64; 2]], t: &[[f64; 2]], lambda: f64) -> Result<(Vec<[f64; 2]>, [[f64; 3]; 2])> {
    let f = factor(u, lambda)?;
    Ok(solve_factored(&f, t))
}

/// The TPS system of a set of normalised source points, factorised once
/// (it does not depend on the targets).
struct Factored {
    n: usize,
    /// The three reflections of the QR factorisation of P: Q = H₀H₁H₂.
    refl: Vec<Reflector>,
    /// R of that factorisation.
    r: [[f64; 3]; 3],
    /// Qᵀ (K + λI) Q; its first three rows hold B12.
    k: DMatrix<f64>,
    /// Lower Cholesky factor of the (n−3)² block B22 (strict upper triangle
    /// stale); `None` when n = 3.
    l: Option<DMatrix<f64>>,
}

fn factor(u: &[[f64; 2]], lambda: f64) -> Result<Factored> {
    let n = u.len();
    // QR of P = [1, x, y] by three reflections.
    let mut cols: [Vec<f64>; 3] = [
        vec![1.0; n],
        u.iter().map(|p| p[0]).collect(),
        u.iter().map(|p| p[1]).collect(),
    ];
    let mut refl = Vec::with_capacity(3);
    let mut r = [[0.0f64; 3]; 3];
    for k in 0..3 {
        let (h, diag) = Reflector::new(&cols[k], k);
        r[k][k] = diag;
        for col in cols.iter_mut().skip(k + 1) {
            h.apply(col);
        }
        for j in k + 1..3 {
            r[k][j] = cols[j][k];
        }
        refl.push(h);
    }
    // The collinearity check ran before; a tiny pivot here would mean the
    // same thing, so guard anyway rather than divide by ~0.
    let rmax = r[0][0].abs();
    if r.iter()
        .enumerate()
        .any(|(k, row)| row[k].abs() <= 1e-12 * rmax)
    {
        return Err(Error::param(
            "control points",
            "the affine part of the thin-plate spline is not determined (collinear points)",
        ));
    }
    // K + λI, then Qᵀ (K + λI) Q.
    let xs: Vec<f64> = u.iter().map(|p| p[0]).collect();
    let ys: Vec<f64> = u.iter().map(|p| p[1]).collect();
    let mut k = DMatrix::<f64>::zeros(n, n);
    k.as_mut_slice()
        .par_chunks_mut(n)
        .enumerate()
        .for_each(|(j, col)| {
            let (xj, yj) = (xs[j], ys[j]);
            for ((c, &x), &y) in col.iter_mut().zip(&xs).zip(&ys) {
                let (dx, dy) = (x - xj, y - yj);
                let d2 = dx * dx + dy * dy;
                *c = 0.5 * d2 * ln_nonneg(d2);
            }
            col[j] = lambda;
        });
    for h in &refl {
        h.apply_two_sided(&mut k);
    }
    // The (n−3)² block is positive definite: Cholesky.
    let m = n - 3;
    let l = if m > 0 {
        let mut b22 = k.view((3, 3), (m, m)).into_owned();
        cholesky_in_place(&mut b22).map_err(|col| {
            Error::param(
                "control points",
                format!(
                    "the thin-plate spline system is numerically singular (pivot {col} of {m} not positive): nearly coincident points with different targets? Use lambda > 0"
                ),
            )
        })?;
        Some(b22)
    } else {
        None
    };
    Ok(Factored { n, refl, r, k, l })
}

/// Weights and affine part for the normalised targets `t`.
#[allow(clippy::type_complexity)]
fn solve_factored(f: &Factored, t: &[[f64; 2]]) -> (Vec<[f64; 2]>, [[f64; 3]; 2]) {
    let (n, refl, r, k) = (f.n, &f.refl, &f.r, &f.k);
    // Qᵀ t for both target axes.
    let mut rhs: [Vec<f64>; 2] = [
        t.iter().map(|p| p[0]).collect(),
        t.iter().map(|p| p[1]).collect(),
    ];
    for h in refl {
        for r in rhs.iter_mut() {
            h.apply(r);
        }
    }
    let m = n - 3;
    let mut c = vec![[0.0f64; 2]; m];
    if let Some(b22) = &f.l {
        let mut y = DMatrix::<f64>::from_fn(m, 2, |i, a| rhs[a][i + 3]);
        b22.solve_lower_triangular_mut(&mut y);
        b22.tr_solve_lower_triangular_mut(&mut y);
        for (i, ci) in c.iter_mut().enumerate() {
            *ci = [y[(i, 0)], y[(i, 1)]];
        }
    }
    // Affine part: R a = (Qᵀt)[0..3] − B12 c.
    let mut affine = [[0.0f64; 3]; 2];
    for ax in 0..2 {
        let mut top = [0.0f64; 3];
        for (row, tv) in top.iter_mut().enumerate() {
            let b12c: f64 = (0..m).map(|j| k[(row, j + 3)] * c[j][ax]).sum();
            *tv = rhs[ax][row] - b12c;
        }
        for row in (0..3).rev() {
            let s: f64 = (row + 1..3).map(|j| r[row][j] * affine[ax][j]).sum();
            affine[ax][row] = (top[row] - s) / r[row][row];
        }
    }
    // Kernel weights w = Q [0; c] = H₀ H₁ H₂ [0; c].
    let mut w: [Vec<f64>; 2] = [vec![0.0; n], vec![0.0; n]];
    for (i, ci) in c.iter().enumerate() {
        w[0][i + 3] = ci[0];
        w[1][i + 3] = ci[1];
    }
    for h in refl.iter().rev() {
        for wa in w.iter_mut() {
            h.apply(wa);
        }
    }
    ((0..n).map(|i| [w[0][i], w[1][i]]).collect(), affine)
}

/// Leave-one-out residuals of a thin-plate spline (see [`Tps::leave_one_out`]).
#[derive(Clone, Debug)]
pub struct TpsLoo {
    /// Per input point: the target predicted at its source position by the
    /// spline fitted without it, minus its own target, in target units.
    /// NaN when the remaining points do not determine a spline (with it
    /// removed they are collinear, or fewer than three).
    pub residuals: Vec<(f64, f64)>,
    /// `(kept, merged)` input indices as in [`TpsFit::merged`]. A point that
    /// shares its source position with others is left out together with its
    /// whole group (leaving only one out would leave its twin in place).
    pub merged: Vec<(usize, usize)>,
}

impl Tps {
    /// Leave-one-out cross-validation residuals of the spline
    /// [`Tps::fit`]`(src, dst, lambda)` would give, in closed form (Rippa
    /// 1999, extended to the affine-augmented, regularised system): with
    /// `A = [K + λI, P; Pᵀ, 0]` and the fitted kernel weights `w`, the
    /// spline fitted without point i predicts `t_i − w_i / (A⁻¹)_ii` at
    /// `p_i`. The kernel block of `A⁻¹` is `Z B⁻¹ Zᵀ` with `Z` the last n−3
    /// columns of the QR factor of `P` and `B = Zᵀ(K + λI)Z`, so the whole
    /// set costs one factorisation plus one triangular inverse, O(n³) once
    /// instead of n refits.
    ///
    /// λ keeps its meaning in the normalised frame of the *whole* set: a
    /// refit of the other n−1 points by [`Tps::fit`] normalises them a
    /// little differently, which changes nothing for λ = 0 (the spline is
    /// invariant under that change of frame) and rescales λ slightly for
    /// λ > 0. Errors are those of [`Tps::fit`].
    pub fn leave_one_out(src: &[(f64, f64)], dst: &[(f64, f64)], lambda: f64) -> Result<TpsLoo> {
        let p = prepare(src, dst, lambda)?;
        let f = factor(&p.u, lambda)?;
        let (w, _) = solve_factored(&f, &p.t);
        let h = kernel_block_inverse_diagonal(&f);
        let hmax = h.iter().cloned().fold(0.0f64, f64::max);
        // Prediction without each distinct point, target units.
        let predicted: Vec<(f64, f64)> = (0..f.n)
            .map(|i| {
                if !(h[i] > 1e-13 * hmax) {
                    return (f64::NAN, f64::NAN);
                }
                let (ex, ey) = (-w[i][0] / h[i], -w[i][1] / h[i]);
                (
                    p.targets[i].0 + p.dst_scale * ex,
                    p.targets[i].1 + p.dst_scale * ey,
                )
            })
            .collect();
        // Input index → distinct slot (slots are in order of first occurrence
        // and a group's kept index is its smallest, see merge_duplicates).
        let mut group_of: Vec<usize> = (0..src.len()).collect();
        for &(kept, m) in &p.merged {
            group_of[m] = kept;
        }
        let mut slot = vec![usize::MAX; src.len()];
        let mut next = 0;
        let residuals = (0..src.len())
            .map(|i| {
                let g = group_of[i];
                if slot[g] == usize::MAX {
                    slot[g] = next;
                    next += 1;
                }
                let q = predicted[slot[g]];
                (q.0 - dst[i].0, q.1 - dst[i].1)
            })
            .collect();
        Ok(TpsLoo {
            residuals,
            merged: p.merged,
        })
    }
}

/// The diagonal of the kernel block `Z B⁻¹ Zᵀ` of the inverse of the full
/// TPS system: with `B = L Lᵀ` and `X = L⁻¹`, entry i is the squared norm of
/// row i of `Q [0; Xᵀ]`. All zero when n = 3 (no kernel degrees of freedom).
fn kernel_block_inverse_diagonal(f: &Factored) -> Vec<f64> {
    let n = f.n;
    let Some(l) = &f.l else {
        return vec![0.0; n];
    };
    let xt = lower_triangular_inverse(l.as_view()).transpose();
    let m = xt.ncols();
    // Partial sums over fixed blocks of columns, added in block order: the
    // result does not depend on the thread count (a rayon fold/reduce
    // would split the work, and round the sums, differently on 1 and 2
    // threads, and the outputs must be byte-identical).
    const COLS: usize = 32;
    let partials: Vec<Vec<f64>> = (0..m.div_ceil(COLS))
        .into_par_iter()
        .map(|b| {
            let mut acc = vec![0.0f64; n];
            let mut col = vec![0.0f64; n];
            for j in b * COLS..((b + 1) * COLS).min(m) {
                col.iter_mut().for_each(|v| *v = 0.0);
                col[3..=3 + j].copy_from_slice(&xt.column(j).as_slice()[..=j]);
                for h in f.refl.iter().rev() {
                    h.apply(&mut col);
                }
                for (a, c) in acc.iter_mut().zip(&col) {
                    *a += c * c;
                }
            }
            acc
        })
        .collect();
    let mut diag = vec![0.0f64; n];
    for p in &partials {
        diag.iter_mut().zip(p).for_each(|(x, y)| *x += y);
    }
    diag
}

/// Inverse of a lower-triangular matrix whose strict upper triangle may hold
/// stale values (only the lower triangle is read); the result is clean
/// (zeros above the diagonal). Recursive on 2×2 blocks,
/// `[L₁₁ 0; L₂₁ L₂₂]⁻¹ = [X₁₁ 0; −X₂₂ L₂₁ X₁₁, X₂₂]`, so that the work is
/// in matrix products (~2m³/3 flops).
fn lower_triangular_inverse(l: nalgebra::DMatrixView<f64>) -> DMatrix<f64> {
    let m = l.nrows();
    if m <= 64 {
        let mut x = DMatrix::<f64>::zeros(m, m);
        for j in 0..m {
            x[(j, j)] = 1.0 / l[(j, j)];
            for i in j + 1..m {
                let s: f64 = (j..i).map(|k| l[(i, k)] * x[(k, j)]).sum();
                x[(i, j)] = -s / l[(i, i)];
            }
        }
        return x;
    }
    let h = m / 2;
    let (x11, x22) = rayon::join(
        || lower_triangular_inverse(l.view((0, 0), (h, h))),
        || lower_triangular_inverse(l.view((h, h), (m - h, m - h))),
    );
    let t = par_mul(l.view((h, 0), (m - h, h)), x11.as_view());
    let x21 = par_mul(x22.as_view(), t.as_view());
    let mut x = DMatrix::<f64>::zeros(m, m);
    x.view_mut((0, 0), (h, h)).copy_from(&x11);
    x.view_mut((h, h), (m - h, m - h)).copy_from(&x22);
    x.view_mut((h, 0), (m - h, h)).copy_from(&(-x21));
    x
}

/// `a · b`, spread over threads by column blocks of the result.
fn par_mul(a: nalgebra::DMatrixView<f64>, b: nalgebra::DMatrixView<f64>) -> DMatrix<f64> {
    const COLS: usize = 64;
    let r = a.nrows();
    let mut out = DMatrix::<f64>::zeros(r, b.ncols());
    if r == 0 {
        return out;
    }
    out.as_mut_slice()
        .par_chunks_mut(r * COLS)
        .enumerate()
        .for_each(|(k, chunk)| {
            let cols = chunk.len() / r;
            let mut o = DMatrixViewMut::from_slice(chunk, r, cols);
            o.gemm(1.0, &a, &b.columns(k * COLS, cols), 0.0);
        });
    out
}

/// Block size of the Cholesky factorisation (columns per panel).
const CHOL_BLOCK: usize = 96;

/// In-place lower Cholesky factorisation `A = L Lᵀ` of a symmetric positive
/// definite matrix (only the lower triangle is read; the strict upper
/// triangle is left with stale values). Right-looking and blocked: the
/// trailing updates are matrix products (matrixmultiply through nalgebra),
/// spread over threads by column blocks. Returns the index of the first
/// non-positive pivot on failure.
fn cholesky_in_place(a: &mut DMatrix<f64>) -> std::result::Result<(), usize> {
    let n = a.nrows();
    let mut k0 = 0;
    while k0 < n {
        let kb = CHOL_BLOCK.min(n - k0);
        // 1. The diagonal block, unblocked.
        for j in k0..k0 + kb {
            let mut d = a[(j, j)];
            for l in k0..j {
                d -= a[(j, l)] * a[(j, l)];
            }
            if !(d > 0.0) || !d.is_finite() {
                return Err(j);
            }
            let d = d.sqrt();
            a[(j, j)] = d;
            for i in j + 1..k0 + kb {
                let mut s = a[(i, j)];
                for l in k0..j {
                    s -= a[(i, l)] * a[(j, l)];
                }
                a[(i, j)] = s / d;
            }
        }
        let rest = n - k0 - kb;
        if rest == 0 {
            break;
        }
        // 2. The panel below: L21 = A21 L11⁻ᵀ, i.e. L11 L21ᵀ = A21ᵀ.
        let l11 = a.view((k0, k0), (kb, kb)).into_owned();
        let mut l21t = a.view((k0 + kb, k0), (rest, kb)).transpose();
        l21t.as_mut_slice()
            .par_chunks_mut(kb * 64)
            .for_each(|chunk| {
                let cols = chunk.len() / kb;
                let mut v = DMatrixViewMut::from_slice(chunk, kb, cols);
                l11.solve_lower_triangular_mut(&mut v);
            });
        let l21 = l21t.transpose();
        a.view_mut((k0 + kb, k0), (rest, kb)).copy_from(&l21);
        // 3. Trailing update of the lower triangle: A22 −= L21 L21ᵀ, by
        //    column blocks (each block from its diagonal down).
        let t0 = k0 + kb;
        let data = &mut a.as_mut_slice()[t0 * n..];
        data.par_chunks_mut(n * CHOL_BLOCK)
            .enumerate()
            .for_each(|(b, chunk)| {
                let c0 = b * CHOL_BLOCK; // column offset inside the trailing block
                let cols = chunk.len() / n;
                let mut full = DMatrixViewMut::from_slice(chunk, n, cols);
                let mut target = full.view_mut((t0 + c0, 0), (n - t0 - c0, cols));
                let left = l21.view((c0, 0), (rest - c0, kb));
                let right = l21t.view((0, c0), (kb, cols));
                target.gemm(-1.0, &left, &right, 1.0);
            });
        k0 += kb;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The TPS kernel φ(r) = r² ln r written with d = r²: ½ d ln d.
    fn kernel(a: [f64; 2], b: [f64; 2]) -> f64 {
        let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
        let d2 = dx * dx + dy * dy;
        0.5 * d2 * ln_nonneg(d2)
    }

    /// splitmix64 values in [0, 1).
    fn uniform(n: usize, seed: u64) -> Vec<f64> {
        crate::testing::uniform_f64(n, seed)
    }

    fn random_points(n: usize, seed: u64, w: f64, h: f64) -> Vec<(f64, f64)> {
        let r = uniform(2 * n, seed);
        (0..n).map(|i| (r[2 * i] * w, r[2 * i + 1] * h)).collect()
    }

    /// A smooth non-linear map, pixel-like units.
    fn wavy(p: (f64, f64)) -> (f64, f64) {
        (
            1.3 * p.0 + 0.2 * p.1 + 40.0 * (p.0 / 300.0).sin(),
            -0.1 * p.0 + 0.9 * p.1 + 25.0 * (p.1 / 200.0).cos() + 1e-4 * p.0 * p.1,
        )
    }

    #[test]
    fn fast_ln_matches_std() {
        let mut worst: f64 = 0.0;
        for &x in &[
            1e-300, 1e-30, 1e-9, 0.1, 0.5, 0.70710678, 0.7071068, 1.0, 1.4142135, 1.4142136, 2.0,
            3.0, 10.0, 1e5, 1e30, 1e300,
        ] {
            let err = (ln_nonneg(x) - x.ln()).abs() / x.ln().abs().max(1.0);
            worst = worst.max(err);
        }
        for v in uniform(100_000, 5) {
            let x = (v * 60.0 - 30.0).exp();
            let err = (ln_nonneg(x) - x.ln()).abs() / x.ln().abs().max(1.0);
            worst = worst.max(err);
        }
        assert!(worst < 4e-16, "worst relative error {worst}");
        assert_eq!(0.0 * ln_nonneg(0.0), 0.0);
        assert!(ln_nonneg(0.0).is_finite());
    }

    #[test]
    fn interpolates_the_control_points_exactly() {
        let src = random_points(1000, 1, 4000.0, 2500.0);
        let dst: Vec<_> = src.iter().map(|&p| wavy(p)).collect();
        let fit = Tps::fit(&src, &dst, 0.0).unwrap();
        assert!(fit.merged.is_empty());
        for (s, d) in src.iter().zip(&dst) {
            let e = fit.tps.eval(s.0, s.1);
            // 1e-6 px at coordinates of a few thousand px.
            assert!(
                (e.0 - d.0).abs() < 1e-6 && (e.1 - d.1).abs() < 1e-6,
                "{e:?} vs {d:?}"
            );
        }
        // Between the points it follows the smooth map closely.
        let probe = random_points(200, 2, 4000.0, 2500.0);
        let inside: Vec<_> = probe
            .iter()
            .filter(|p| p.0 > 300.0 && p.0 < 3700.0 && p.1 > 300.0 && p.1 < 2200.0)
            .collect();
        let rms = (inside
            .iter()
            .map(|&&p| {
                let (e, t) = (fit.tps.eval(p.0, p.1), wavy(p));
                (e.0 - t.0).powi(2) + (e.1 - t.1).powi(2)
            })
            .sum::<f64>()
            / inside.len() as f64)
            .sqrt();
        // 1000 points, ~100 px apart, on a map with 40 px waves.
        assert!(rms < 0.5, "interior RMS {rms} px");
    }

    #[test]
    fn reproduces_affine_maps_everywhere() {
        let src = random_points(50, 3, 100.0, 80.0);
        let aff = |p: (f64, f64)| (3.0 + 0.5 * p.0 - 1.5 * p.1, -7.0 + 2.0 * p.0 + 0.25 * p.1);
        let dst: Vec<_> = src.iter().map(|&p| aff(p)).collect();
        let tps = Tps::fit(&src, &dst, 0.0).unwrap().tps;
        for p in [(-500.0, 30.0), (50.0, 40.0), (1e3, -2e3)] {
            let (e, t) = (tps.eval(p.0, p.1), aff(p));
            assert!(
                (e.0 - t.0).abs() < 1e-7 * (1.0 + t.0.abs()),
                "{e:?} vs {t:?}"
            );
            assert!(
                (e.1 - t.1).abs() < 1e-7 * (1.0 + t.1.abs()),
                "{e:?} vs {t:?}"
            );
        }
    }

    /// Dense LU of the full (N+3)² system without any of the tricks: the
    /// QR/Cholesky route must give the same spline.
    #[test]
    fn agrees_with_a_plain_lu_solve_of_the_full_system() {
        for &(n, lambda) in &[(40usize, 0.0), (250, 0.0), (120, 0.05)] {
            let src = random_points(n, 10 + n as u64, 1.0, 1.0);
            let dst: Vec<_> = src
                .iter()
                .map(|&p| wavy((p.0 * 900.0, p.1 * 700.0)))
                .collect();
            let tps = Tps::fit(&src, &dst, lambda).unwrap().tps;
            // Same normalisation as the fit, so that λ means the same.
            let (c, s) = centre_and_scale(&src);
            let u: Vec<[f64; 2]> = src
                .iter()
                .map(|p| [(p.0 - c[0]) / s, (p.1 - c[1]) / s])
                .collect();
            let (dc, ds) = centre_and_scale(&dst);
            let mut a = DMatrix::<f64>::zeros(n + 3, n + 3);
            let mut b = DMatrix::<f64>::zeros(n + 3, 2);
            for i in 0..n {
                for j in 0..n {
                    a[(i, j)] = if i == j { lambda } else { kernel(u[i], u[j]) };
                }
                let p = [1.0, u[i][0], u[i][1]];
                for (k, &pk) in p.iter().enumerate() {
                    a[(i, n + k)] = pk;
                    a[(n + k, i)] = pk;
                }
                b[(i, 0)] = (dst[i].0 - dc[0]) / ds;
                b[(i, 1)] = (dst[i].1 - dc[1]) / ds;
            }
            let x = a.lu().solve(&b).unwrap();
            for p in random_points(30, 99, 1.2, 1.2) {
                let q = [(p.0 - 0.1 - c[0]) / s, (p.1 - 0.1 - c[1]) / s];
                let mut f = [0.0; 2];
                for ax in 0..2 {
                    f[ax] = x[(n, ax)] + x[(n + 1, ax)] * q[0] + x[(n + 2, ax)] * q[1];
                    for i in 0..n {
                        f[ax] += x[(i, ax)] * kernel(q, u[i]);
                    }
                }
                let want = (dc[0] + ds * f[0], dc[1] + ds * f[1]);
                let got = tps.eval(p.0 - 0.1, p.1 - 0.1);
                assert!(
                    (got.0 - want.0).abs() < 1e-6 && (got.1 - want.1).abs() < 1e-6,
                    "n={n} λ={lambda}: {got:?} vs LU {want:?}"
                );
            }
        }
    }

    /// The closed-form leave-one-out residuals equal n explicit refits
    /// without each point, solved in the full set's normalised frame (so
    /// that λ > 0 means the same), evaluated at the left-out point.
    #[test]
    fn leave_one_out_matches_explicit_refits_with_regularisation() {
        for &(n, lambda) in &[(60usize, 0.0), (60, 0.05), (130, 1.0)] {
            let src = random_points(n, 40 + n as u64, 1500.0, 900.0);
            let dst: Vec<_> = src.iter().map(|&p| wavy(p)).collect();
            let loo = Tps::leave_one_out(&src, &dst, lambda).unwrap();
            let p = prepare(&src, &dst, lambda).unwrap();
            for i in 0..n {
                let u: Vec<[f64; 2]> = (0..n).filter(|&j| j != i).map(|j| p.u[j]).collect();
                let t: Vec<[f64; 2]> = (0..n).filter(|&j| j != i).map(|j| p.t[j]).collect();
                let (w, a) = solve(&u, &t, lambda).unwrap();
                let q = p.u[i];
                let mut f = [0.0; 2];
                for ax in 0..2 {
                    f[ax] = a[ax][0] + a[ax][1] * q[0] + a[ax][2] * q[1];
                    for (uj, wj) in u.iter().zip(&w) {
                        f[ax] += wj[ax] * kernel(q, *uj);
                    }
                }
                let want = (
                    p.dst_centre[0] + p.dst_scale * f[0] - dst[i].0,
                    p.dst_centre[1] + p.dst_scale * f[1] - dst[i].1,
                );
                let got = loo.residuals[i];
                assert!(
                    (got.0 - want.0).abs() < 1e-6 && (got.1 - want.1).abs() < 1e-6,
                    "n={n} λ={lambda} point {i}: {got:?} vs refit {want:?}"
                );
            }
        }
    }

    #[test]
    fn blocked_triangular_inverse_is_an_inverse() {
        let n = 301;
        let r = uniform(n * n, 8);
        // Lower triangle well conditioned; junk above the diagonal must be ignored.
        let l = DMatrix::from_fn(n, n, |i, j| {
            if i == j {
                2.0 + r[i * n + j]
            } else if i > j {
                0.2 * (r[i * n + j] - 0.5)
            } else {
                1e9
            }
        });
        let x = lower_triangular_inverse(l.as_view());
        let clean = DMatrix::from_fn(n, n, |i, j| if i >= j { l[(i, j)] } else { 0.0 });
        let e = (&clean * &x - DMatrix::<f64>::identity(n, n)).abs().max();
        assert!(e < 1e-10, "|L·L⁻¹ − I|max = {e}");
        assert!((0..n).all(|j| (0..j).all(|i| x[(i, j)] == 0.0)));
    }

    #[test]
    fn leave_one_out_leaves_a_duplicate_group_out_together() {
        let mut src = random_points(30, 77, 100.0, 100.0);
        let mut dst: Vec<_> = src.iter().map(|&p| wavy(p)).collect();
        src.push(src[4]);
        dst.push((dst[4].0 + 1.0, dst[4].1));
        let loo = Tps::leave_one_out(&src, &dst, 0.0).unwrap();
        assert_eq!(loo.merged, vec![(4, 30)]);
        // Without the group, the spline of the other 29 points.
        let others: Vec<usize> = (0..30).filter(|&j| j != 4).collect();
        let s: Vec<_> = others.iter().map(|&j| src[j]).collect();
        let d: Vec<_> = others.iter().map(|&j| dst[j]).collect();
        let refit = Tps::fit(&s, &d, 0.0).unwrap().tps;
        let q = refit.eval(src[4].0, src[4].1);
        for (i, r) in [(4usize, loo.residuals[4]), (30, loo.residuals[30])] {
            assert!((r.0 - (q.0 - dst[i].0)).abs() < 1e-6, "{i}: {r:?}");
            assert!((r.1 - (q.1 - dst[i].1)).abs() < 1e-6, "{i}: {r:?}");
        }
        // Three points: nothing is left to fit without one of them.
        let p = vec![(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)];
        let l = Tps::leave_one_out(&p, &p, 0.0).unwrap();
        assert!(l.residuals.iter().all(|r| r.0.is_nan() && r.1.is_nan()));
    }

    #[test]
    fn blocked_cholesky_matches_nalgebra() {
        let n = 317; // several blocks and a ragged last one
        let r = uniform(n * n, 4);
        let m = DMatrix::from_fn(n, n, |i, j| r[i * n + j] - 0.5);
        let spd = &m * m.transpose() + DMatrix::<f64>::identity(n, n) * (n as f64);
        let mut mine = spd.clone();
        cholesky_in_place(&mut mine).unwrap();
        let reference = spd.clone().cholesky().unwrap().l();
        for j in 0..n {
            for i in j..n {
                assert!(
                    (mine[(i, j)] - reference[(i, j)]).abs() < 1e-10,
                    "({i},{j})"
                );
            }
        }
        let mut not_spd = spd;
        not_spd[(200, 200)] = -1e6;
        assert_eq!(cholesky_in_place(&mut not_spd), Err(200));
    }

    #[test]
    fn duplicates_are_merged_and_reported() {
        let mut src = random_points(20, 5, 10.0, 10.0);
        let mut dst: Vec<_> = src.iter().map(|&p| wavy(p)).collect();
        // Point 20 repeats point 3 with another target, point 21 repeats 7 exactly.
        src.push(src[3]);
        dst.push((dst[3].0 + 2.0, dst[3].1 - 4.0));
        src.push(src[7]);
        dst.push(dst[7]);
        let fit = Tps::fit(&src, &dst, 0.0).unwrap();
        assert_eq!(fit.merged, vec![(3, 20), (7, 21)]);
        assert_eq!(fit.tps.num_points(), 20);
        let e = fit.tps.eval(src[3].0, src[3].1);
        assert!((e.0 - (dst[3].0 + 1.0)).abs() < 1e-8 && (e.1 - (dst[3].1 - 2.0)).abs() < 1e-8);
        // −0.0 and +0.0 are the same coordinate.
        let s = vec![(0.0, 0.0), (-0.0, 0.0), (1.0, 0.0), (0.0, 1.0)];
        let d = vec![(0.0, 0.0), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0)];
        assert_eq!(Tps::fit(&s, &d, 0.0).unwrap().merged, vec![(0, 1)]);
    }

    #[test]
    fn degenerate_inputs_are_clear_errors() {
        let msg = |r: Result<TpsFit>| r.unwrap_err().to_string();
        let line: Vec<_> = (0..10).map(|i| (i as f64, 2.0 * i as f64 + 1.0)).collect();
        let m = msg(Tps::fit(&line, &line, 0.0));
        assert!(m.contains("collinear"), "{m}");
        let two = vec![(0.0, 0.0), (1.0, 1.0), (0.0, 0.0)];
        let m = msg(Tps::fit(&two, &two, 0.0));
        assert!(
            m.contains("at least 3 distinct") && m.contains("got 2"),
            "{m}"
        );
        let p = vec![(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)];
        let nan = vec![(0.0, 0.0), (f64::NAN, 0.0), (0.0, 1.0)];
        let m = msg(Tps::fit(&p, &nan, 0.0));
        assert!(m.contains("point 1"), "{m}");
        assert!(Tps::fit(&p, &p[..2], 0.0).is_err());
        assert!(Tps::fit(&p, &p, -1.0).is_err());
        // Three non-collinear points: the affine map through them.
        let fit = Tps::fit(&p, &[(1.0, 1.0), (3.0, 1.0), (1.0, 4.0)], 0.0).unwrap();
        let e = fit.tps.eval(1.0, 1.0);
        assert!((e.0 - 3.0).abs() < 1e-12 && (e.1 - 4.0).abs() < 1e-12);
    }

    #[test]
    fn regularisation_smooths_towards_the_affine_fit() {
        let src = random_points(200, 6, 1000.0, 1000.0);
        let noise = uniform(400, 7);
        let dst: Vec<_> = src
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                (
                    2.0 * p.0 + 10.0 * (noise[2 * i] - 0.5),
                    p.1 + 10.0 * (noise[2 * i + 1] - 0.5),
                )
            })
            .collect();
        let resid = |lambda: f64| {
            let tps = Tps::fit(&src, &dst, lambda).unwrap().tps;
            src.iter()
                .zip(&dst)
                .map(|(s, d)| {
                    let e = tps.eval(s.0, s.1);
                    ((e.0 - d.0).powi(2) + (e.1 - d.1).powi(2)).sqrt()
                })
                .sum::<f64>()
                / src.len() as f64
        };
        let (r0, r1, r2) = (resid(0.0), resid(0.1), resid(1e6));
        assert!(r0 < 1e-6, "exact fit residual {r0}");
        assert!(
            r1 > 0.5 && r1 < r2,
            "λ=0.1 residual {r1}, λ=1e6 residual {r2}"
        );
        // λ → ∞ leaves the least-squares affine fit; the noise is uniform ±5
        // in each axis, mean distance ≈ 3.8.
        assert!((r2 - 3.83).abs() < 0.6, "{r2}");
    }
}
