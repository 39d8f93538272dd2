//! Polynomial expansion (Farnebäck 2003, §2): around each pixel,
//! `f(x, y) ≈ c + bₓx + b_y y + a₁₁x² + a₂₂y² + 2a₁₂xy` (x rightwards,
//! y downwards, px from the pixel centre), fitted by weighted least squares
//! over `|x|, |y| ≤ n` with the Gaussian applicability
//! `w(x, y) = g(x) g(y)`, `g(t) = exp(−t²/2σ²)`.
//!
//! Because the applicability and the basis {1, x, y, x², y², xy} are
//! separable, the projections `Σ w·basis·f` are two passes of 1-D
//! correlations: along rows with g, t·g, t²·g, then along columns. With the
//! 1-D moments m₀ = Σg, m₂ = Σt²g, m₄ = Σt⁴g the normal matrix is
//! block-diagonal: x, y and xy decouple (`bₓ = Σwxf / m₀m₂`,
//! `2a₁₂ = Σwxyf / m₂²`) and {1, x², y²} form one 3×3 block, inverted once.
//! Pixels outside the image are replicated edge pixels.

use super::pyramid::{Plane, pad_row};
use rayon::prelude::*;

/// Largest accepted `poly_n` (half-width of the neighbourhood, px).
pub const MAX_POLY_N: usize = 32;

/// Expansion coefficients of one pixel: `[bₓ, b_y, a₁₁, a₂₂, a₁₂]`, i.e.
/// `b = (bₓ, b_y)` and the symmetric `A = [[a₁₁, a₁₂], [a₁₂, a₂₂]]`.
pub type Coeffs = [f32; 5];

/// The 1-D filters and the solved normal equations for one (n, σ).
#[derive(Clone, Debug)]
pub struct PolyBasis {
    /// Half-width n.
    pub n: usize,
    g: Vec<f32>,
    tg: Vec<f32>,
    ttg: Vec<f32>,
    /// 1 / (m₀ m₂): turns Σwxf into bₓ.
    inv_b: f32,
    /// 1 / (2 m₂²): turns Σwxyf into a₁₂.
    inv_a12: f32,
    /// Rows of the inverse 3×3 block giving a₁₁ and a₂₂ from (Σwf, Σwx²f, Σwy²f).
    a11_row: [f32; 3],
    a22_row: [f32; 3],
}

impl PolyBasis {
    /// The basis for half-width `n ≥ 1` px and applicability σ > 0 px.
    pub fn new(n: usize, sigma: f64) -> Self {
        let r = n as i64;
        let g64: Vec<f64> = (-r..=r)
            .map(|t| (-(t * t) as f64 / (2.0 * sigma * sigma)).exp())
            .collect();
        // Normalised so that the projections stay of the order of the pixel values.
        let sum: f64 = g64.iter().sum();
        let g64: Vec<f64> = g64.iter().map(|v| v / sum).collect();
        let ts: Vec<f64> = (-r..=r).map(|t| t as f64).collect();
        let m0: f64 = g64.iter().sum();
        let m2: f64 = g64.iter().zip(&ts).map(|(g, t)| g * t * t).sum();
        let m4: f64 = g64.iter().zip(&ts).map(|(g, t)| g * t.powi(4)).sum();
        // Normal matrix of {1, x², y²}.
        let m = [
            [m0 * m0, m0 * m2, m0 * m2],
            [m0 * m2, m0 * m4, m2 * m2],
            [m0 * m2, m2 * m2, m0 * m4],
        ];
        let inv = invert3(&m);
        PolyBasis {
            n,
            g: g64.iter().map(|&v| v as f32).collect(),
            tg: g64.iter().zip(&ts).map(|(g, t)| (g * t) as f32).collect(),
            ttg: g64
                .iter()
                .zip(&ts)
                .map(|(g, t)| (g * t * t) as f32)
                .collect(),
            inv_b: (1.0 / (m0 * m2)) as f32,
            inv_a12: (1.0 / (2.0 * m2 * m2)) as f32,
            a11_row: inv[1].map(|v| v as f32),
            a22_row: inv[2].map(|v| v as f32),
        }
    }
}

/// Inverse of a non-singular 3×3 matrix (cofactors; the block is well
/// conditioned for every n ≥ 1, σ > 0).
fn invert3(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let c =
        |r0: usize, r1: usize, c0: usize, c1: usize| m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0];
    let cof = [
        [c(1, 2, 1, 2), -c(1, 2, 0, 2), c(1, 2, 0, 1)],
        [-c(0, 2, 1, 2), c(0, 2, 0, 2), -c(0, 2, 0, 1)],
        [c(0, 1, 1, 2), -c(0, 1, 0, 2), c(0, 1, 0, 1)],
    ];
    let det = m[0][0] * cof[0][0] + m[0][1] * cof[0][1] + m[0][2] * cof[0][2];
    // inverse = adjugate / det, adjugate = cofactorᵀ
    let mut inv = [[0.0; 3]; 3];
    for (i, row) in inv.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = cof[j][i] / det;
        }
    }
    inv
}

/// The expansion of every pixel of `img`, row-major.
pub fn expand(img: &Plane, basis: &PolyBasis) -> Vec<Coeffs> {
    let (w, h) = (img.width, img.height);
    let n = basis.n;
    let taps = 2 * n + 1;
    // Row pass: correlations with g, t·g, t²·g along x.
    let mut h0 = vec![0.0f32; w * h];
    let mut h1 = vec![0.0f32; w * h];
    let mut h2 = vec![0.0f32; w * h];
    h0.par_chunks_mut(w)
        .zip(h1.par_chunks_mut(w))
        .zip(h2.par_chunks_mut(w))
        .enumerate()
        .for_each_init(
            || vec![0.0f32; w + 2 * n],
            |pad, (y, ((o0, o1), o2))| {
                pad_row(&img.data[y * w..(y + 1) * w], n, pad);
                o0.fill(0.0);
                o1.fill(0.0);
                o2.fill(0.0);
                for k in 0..taps {
                    let (t0, t1, t2) = (basis.g[k], basis.tg[k], basis.ttg[k]);
                    let src = &pad[k..k + w];
                    for x in 0..w {
                        let v = src[x];
                        o0[x] += t0 * v;
                        o1[x] += t1 * v;
                        o2[x] += t2 * v;
                    }
                }
            },
        );
    // Column pass and solve.
    let mut out = vec![[0.0f32; 5]; w * h];
    out.par_chunks_mut(w).enumerate().for_each_init(
        || vec![[0.0f32; 6]; w],
        |acc, (y, row)| {
            acc.fill([0.0; 6]);
            for k in 0..taps {
                let yy = (y + k).saturating_sub(n).min(h - 1);
                let (t0, t1, t2) = (basis.g[k], basis.tg[k], basis.ttg[k]);
                let r0 = &h0[yy * w..(yy + 1) * w];
                let r1 = &h1[yy * w..(yy + 1) * w];
                let r2 = &h2[yy * w..(yy + 1) * w];
                for x in 0..w {
                    let (v0, v1, v2) = (r0[x], r1[x], r2[x]);
                    let a = &mut acc[x];
                    a[0] += t0 * v0; // Σ w f
                    a[1] += t0 * v1; // Σ w x f
                    a[2] += t1 * v0; // Σ w y f
                    a[3] += t0 * v2; // Σ w x² f
                    a[4] += t2 * v0; // Σ w y² f
                    a[5] += t1 * v1; // Σ w x y f
                }
            }
            for (o, a) in row.iter_mut().zip(acc.iter()) {
                let [p1, px, py, pxx, pyy, pxy] = *a;
                let r11 = basis.a11_row;
                let r22 = basis.a22_row;
                *o = [
                    px * basis.inv_b,
                    py * basis.inv_b,
                    r11[0] * p1 + r11[1] * pxx + r11[2] * pyy,
                    r22[0] * p1 + r22[1] * pxx + r22[2] * pyy,
                    pxy * basis.inv_a12,
                ];
            }
        },
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A quadratic surface is reproduced exactly (away from the replicated
    /// border): the expansion is a least-squares fit of the same basis.
    #[test]
    fn quadratic_surface_recovered() {
        let (w, h) = (40usize, 36usize);
        let (c, bx, by, a11, a22, a12) = (3.0, 0.7, -1.2, 0.05, -0.03, 0.02);
        let data: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                (c + bx * x + by * y + a11 * x * x + a22 * y * y + 2.0 * a12 * x * y) as f32
            })
            .collect();
        let basis = PolyBasis::new(3, 1.5);
        let r = expand(
            &Plane {
                width: w,
                height: h,
                data,
            },
            &basis,
        );
        let (x, y) = (20usize, 17usize);
        let got = r[y * w + x];
        // Local gradient at (x, y): b = ∇f(x, y).
        let want = [
            bx + 2.0 * a11 * x as f64 + 2.0 * a12 * y as f64,
            by + 2.0 * a22 * y as f64 + 2.0 * a12 * x as f64,
            a11,
            a22,
            a12,
        ];
        for (g, w) in got.iter().zip(want) {
            assert!(
                (f64::from(*g) - w).abs() < 2e-3 * w.abs().max(0.05),
                "{got:?} vs {want:?}"
            );
        }
    }
}
