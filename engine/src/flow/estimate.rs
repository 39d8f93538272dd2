//! One Farnebäck iteration on one pyramid layer (Farnebäck 2003, §3–4).
//!
//! Phase 1 (per pixel): with the prior `d̃ = flow(x)`, the expansion of
//! `next` at `x + d̃` (bilinear), `A = (A₁ + A₂)/2` and
//! `Δb = −½(b₂ − b₁) + A d̃`; store the five distinct entries of `AᵀA` and
//! `AᵀΔb`. A pixel whose `x + d̃` lies outside `next` stores zeros (no data).
//! Phase 2 (per pixel): window means of those five values (box: running
//! sums in f64, so long add/subtract chains do not drift; Gaussian: direct
//! weighted sums), normalised by the window weight inside the image, then
//! `d = (G + λI)⁻¹ h` with λ = [`super::REGULARIZATION`].

use super::REGULARIZATION;
use super::poly::Coeffs;
use rayon::prelude::*;

/// Rows per parallel band of phase 2. Fixed (not derived from the thread
/// count) so that the result does not depend on the number of threads.
const BAND_ROWS: usize = 64;

/// The averaging window of phase 2.
#[derive(Clone, Debug)]
pub(super) enum Window {
    /// Box of side 2r + 1.
    Box { r: usize },
    /// Gaussian taps, k = −r..=r (not normalised: the sums are divided by
    /// the weight inside the image).
    Gauss { taps: Vec<f64> },
}

impl Window {
    /// The window for an odd `winsize`; a Gaussian one has σ = winsize / 6.
    pub(super) fn new(winsize: usize, gaussian: bool) -> Self {
        let r = winsize / 2;
        if gaussian {
            let sigma = winsize as f64 / 6.0;
            let taps = (-(r as i64)..=r as i64)
                .map(|k| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp())
                .collect();
            Window::Gauss { taps }
        } else {
            Window::Box { r }
        }
    }
}

/// Buffers reused across iterations and layers.
#[derive(Default)]
pub(super) struct Scratch {
    m: Vec<[f32; 5]>,
}

/// One iteration: updates `flow` (w × h, row-major) in place.
pub(super) fn iterate(
    r1: &[Coeffs],
    r2: &[Coeffs],
    w: usize,
    h: usize,
    flow: &mut [[f32; 2]],
    window: &Window,
    scratch: &mut Scratch,
) {
    scratch.m.resize(w * h, [0.0; 5]);
    let m = &mut scratch.m[..w * h];
    m.par_chunks_mut(w)
        .zip(flow.par_chunks(w))
        .enumerate()
        .for_each(|(y, (mrow, frow))| update_row(r1, r2, w, h, y, frow, mrow));
    let m = &scratch.m[..w * h];
    flow.par_chunks_mut(BAND_ROWS * w)
        .enumerate()
        .for_each_init(
            || (vec![[0.0f64; 5]; w], Vec::new()),
            |(vs, hs), (band, out)| {
                let y0 = band * BAND_ROWS;
                let y1 = (y0 + BAND_ROWS).min(h);
                match window {
                    Window::Box { r } => box_band(m, w, h, *r, y0, y1, vs, out),
                    Window::Gauss { taps } => gauss_band(m, w, h, taps, y0, y1, vs, hs, out),
                }
            },
        );
}

/// Phase 1 for row `y`.
fn update_row(
    r1: &[Coeffs],
    r2: &[Coeffs],
    w: usize,
    h: usize,
    y: usize,
    frow: &[[f32; 2]],
    mrow: &mut [[f32; 5]],
) {
    let (xmax, ymax) = ((w - 1) as f32, (h - 1) as f32);
    let p1row = &r1[y * w..(y + 1) * w];
    for x in 0..w {
        let [dx, dy] = frow[x];
        let sx = x as f32 + dx;
        let sy = y as f32 + dy;
        // Also false for NaN.
        if !(sx >= 0.0 && sy >= 0.0 && sx <= xmax && sy <= ymax) {
            mrow[x] = [0.0; 5];
            continue;
        }
        let x0 = (sx as usize).min(w - 2);
        let y0 = (sy as usize).min(h - 2);
        let fx = sx - x0 as f32;
        let fy = sy - y0 as f32;
        let i = y0 * w + x0;
        let (c00, c01, c10, c11) = (&r2[i], &r2[i + 1], &r2[i + w], &r2[i + w + 1]);
        let mut q = [0.0f32; 5];
        for c in 0..5 {
            let top = c00[c] + (c01[c] - c00[c]) * fx;
            let bottom = c10[c] + (c11[c] - c10[c]) * fx;
            q[c] = top + (bottom - top) * fy;
        }
        let p = &p1row[x];
        let a11 = 0.5 * (p[2] + q[2]);
        let a22 = 0.5 * (p[3] + q[3]);
        let a12 = 0.5 * (p[4] + q[4]);
        let db1 = -0.5 * (q[0] - p[0]) + a11 * dx + a12 * dy;
        let db2 = -0.5 * (q[1] - p[1]) + a12 * dx + a22 * dy;
        mrow[x] = [
            a11 * a11 + a12 * a12,
            a12 * (a11 + a22),
            a12 * a12 + a22 * a22,
            a11 * db1 + a12 * db2,
            a12 * db1 + a22 * db2,
        ];
    }
}

/// `d = (G + λI)⁻¹ h` from the window means `g = [G₁₁, G₁₂, G₂₂, h₁, h₂]`.
#[inline]
fn solve(g: &[f64; 5], inv_weight: f64) -> [f32; 2] {
    let a = g[0] * inv_weight + REGULARIZATION;
    let b = g[1] * inv_weight;
    let c = g[2] * inv_weight + REGULARIZATION;
    let (h1, h2) = (g[3] * inv_weight, g[4] * inv_weight);
    // G is a sum of AᵀA (positive semi-definite), so det ≥ λ² > 0.
    let det = a * c - b * b;
    [
        ((c * h1 - b * h2) / det) as f32,
        ((a * h2 - b * h1) / det) as f32,
    ]
}

#[inline]
fn add_row(acc: &mut [[f64; 5]], row: &[[f32; 5]]) {
    for (a, v) in acc.iter_mut().zip(row) {
        for c in 0..5 {
            a[c] += f64::from(v[c]);
        }
    }
}

#[inline]
fn sub_row(acc: &mut [[f64; 5]], row: &[[f32; 5]]) {
    for (a, v) in acc.iter_mut().zip(row) {
        for c in 0..5 {
            a[c] -= f64::from(v[c]);
        }
    }
}

/// Phase 2 with a (2r+1)² box for rows `y0..y1`; `out` holds those rows.
#[allow(clippy::too_many_arguments)]
fn box_band(
    m: &[[f32; 5]],
    w: usize,
    h: usize,
    r: usize,
    y0: usize,
    y1: usize,
    vs: &mut [[f64; 5]],
    out: &mut [[f32; 2]],
) {
    let row = |y: usize| &m[y * w..(y + 1) * w];
    vs.fill([0.0; 5]);
    for yy in y0.saturating_sub(r)..=(y0 + r).min(h - 1) {
        add_row(vs, row(yy));
    }
    for y in y0..y1 {
        let ny = ((y + r).min(h - 1) - y.saturating_sub(r) + 1) as f64;
        let orow = &mut out[(y - y0) * w..(y - y0 + 1) * w];
        let mut acc = [0.0f64; 5];
        for v in &vs[..=r.min(w - 1)] {
            for c in 0..5 {
                acc[c] += v[c];
            }
        }
        for x in 0..w {
            let nx = ((x + r).min(w - 1) - x.saturating_sub(r) + 1) as f64;
            orow[x] = solve(&acc, 1.0 / (nx * ny));
            if x + r + 1 < w {
                let v = &vs[x + r + 1];
                for c in 0..5 {
                    acc[c] += v[c];
                }
            }
            if x >= r {
                let v = &vs[x - r];
                for c in 0..5 {
                    acc[c] -= v[c];
                }
            }
        }
        if y + 1 < y1 {
            if y + r + 1 < h {
                add_row(vs, row(y + r + 1));
            }
            if y >= r {
                sub_row(vs, row(y - r));
            }
        }
    }
}

/// Phase 2 with a separable Gaussian window for rows `y0..y1`.
#[allow(clippy::too_many_arguments)]
fn gauss_band(
    m: &[[f32; 5]],
    w: usize,
    h: usize,
    taps: &[f64],
    y0: usize,
    y1: usize,
    vs: &mut [[f64; 5]],
    hs: &mut Vec<f64>,
    out: &mut [[f32; 2]],
) {
    let r = taps.len() / 2;
    // Weight of the horizontal window inside the image, per column.
    hs.clear();
    hs.extend((0..w).map(|x| {
        (0..taps.len())
            .filter(|&k| x + k >= r && x + k - r < w)
            .map(|k| taps[k])
            .sum::<f64>()
    }));
    for y in y0..y1 {
        vs.fill([0.0; 5]);
        let mut wy = 0.0;
        for (k, &t) in taps.iter().enumerate() {
            if y + k < r || y + k - r >= h {
                continue;
            }
            let yy = y + k - r;
            wy += t;
            for (a, v) in vs.iter_mut().zip(&m[yy * w..(yy + 1) * w]) {
                for c in 0..5 {
                    a[c] += t * f64::from(v[c]);
                }
            }
        }
        let orow = &mut out[(y - y0) * w..(y - y0 + 1) * w];
        for x in 0..w {
            let mut acc = [0.0f64; 5];
            let k0 = r.saturating_sub(x);
            let k1 = (w - 1 + r - x).min(2 * r);
            for k in k0..=k1 {
                let v = &vs[x + k - r];
                for c in 0..5 {
                    acc[c] += taps[k] * v[c];
                }
            }
            orow[x] = solve(&acc, 1.0 / (hs[x] * wy));
        }
    }
}
