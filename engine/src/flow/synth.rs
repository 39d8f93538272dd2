//! Synthetic image pairs with a known flow, for tests and benchmarks; the
//! same construction as the peer benchmark
//! (shared/peers/farneback/bench_farneback.py), with this crate's own noise.
//!
//! `prev` = band-limited multi-scale Gaussian noise (blurred with σ = 1.2,
//! 3, 8, 24 px, amplitudes 1, 1.5, 2, 3 after normalising each to unit
//! variance; then mean 100, sd 30 grey levels) plus sparse bright blobs
//! (one per 2000 px, Gamma(2, 400) amplitudes, blurred with σ = 2 px),
//! clipped to [0, 255]. `next(q) = prev(q − g(q))` with the analytic smooth
//! field [`displacement`] (Catmull-Rom cubic, mirrored borders). The true
//! flow on prev's grid is `f(p) = g(p + f(p))`, solved by fixed-point
//! iteration. Both images are rounded to 8 bits, as the peer does.

use super::pyramid::{Plane, blur, gaussian_taps};
use super::{FlowField, GrayF32};
use crate::testing::splitmix64;
use rayon::prelude::*;

/// The peer's analytic displacement g(x, y) in px for an S×S image
/// (|g| up to ~4 px, wavelengths ~0.9–1.4 S); x, y are pixel indices.
pub fn displacement(x: f64, y: f64, s: f64) -> [f64; 2] {
    use std::f64::consts::TAU;
    let (u, v) = (x / s, y / s);
    [
        2.5 * (TAU * (1.1 * u + 0.15)).sin() * (TAU * 0.7 * v).cos() + 1.0,
        2.0 * (TAU * (0.9 * u - 0.05)).cos() * (TAU * (1.3 * v + 0.1)).sin() - 0.5,
    ]
}

/// The textured `prev` image (before rounding), `s × s`, values in [0, 255].
pub fn texture(s: usize, seed: u64) -> Vec<f32> {
    let mut state = seed;
    let mut img = vec![0.0f32; s * s];
    for (sigma, amp) in [(1.2, 1.0f32), (3.0, 1.5), (8.0, 2.0), (24.0, 3.0)] {
        let noise = Plane {
            width: s,
            height: s,
            data: (0..s * s).map(|_| normal(&mut state) as f32).collect(),
        };
        let b = blur(&noise, &gaussian_taps(sigma, (4.0 * sigma).ceil() as usize));
        let sd = std_dev(&b.data);
        for (v, n) in img.iter_mut().zip(&b.data) {
            *v += amp * n / sd;
        }
    }
    let sd = std_dev(&img);
    let mut pts = vec![0.0f32; s * s];
    for _ in 0..s * s / 2000 {
        let y = (splitmix64(&mut state) % s as u64) as usize;
        let x = (splitmix64(&mut state) % s as u64) as usize;
        // Gamma(2, 400) = 400 · (sum of two unit exponentials).
        let g = -400.0 * (uniform(&mut state).ln() + uniform(&mut state).ln());
        pts[y * s + x] += g as f32;
    }
    let pts = blur(
        &Plane {
            width: s,
            height: s,
            data: pts,
        },
        &gaussian_taps(2.0, 8),
    );
    img.iter()
        .zip(&pts.data)
        .map(|(&v, &p)| (100.0 + 30.0 * v / sd + p).clamp(0.0, 255.0))
        .collect()
}

/// `(prev, next, true flow)` for an `s × s` pair (values 0–255, integers)
/// moved by the peer's [`displacement`].
pub fn pair(s: usize, seed: u64) -> (GrayF32, GrayF32, FlowField) {
    let sf = s as f64;
    warp_pair(texture(s, seed), s, |x, y| displacement(x, y, sf))
}

/// `(prev, next, true flow)` for the s × s image `prev` (values 0–255) and
/// `next(q) = prev(q − g(q))`; both rounded to integers.
pub fn warp_pair(
    prev: Vec<f32>,
    s: usize,
    g: impl Fn(f64, f64) -> [f64; 2] + Sync,
) -> (GrayF32, GrayF32, FlowField) {
    let mut next = vec![0.0f32; s * s];
    next.par_chunks_mut(s).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let d = g(x as f64, y as f64);
            *o = cubic(&prev, s, x as f64 - d[0], y as f64 - d[1]);
        }
    });
    let truth: Vec<[f32; 2]> = (0..s * s)
        .into_par_iter()
        .map(|i| {
            let (x, y) = ((i % s) as f64, (i / s) as f64);
            let mut f = g(x, y);
            for _ in 0..30 {
                f = g(x + f[0], y + f[1]);
            }
            [f[0] as f32, f[1] as f32]
        })
        .collect();
    let round =
        |v: Vec<f32>| -> Vec<f32> { v.into_iter().map(|p| p.round().clamp(0.0, 255.0)).collect() };
    (
        GrayF32 {
            width: s,
            height: s,
            data: round(prev),
        },
        GrayF32 {
            width: s,
            height: s,
            data: round(next),
        },
        FlowField {
            width: s,
            height: s,
            uv: truth,
        },
    )
}

/// `img` (s × s) at index position (x, y), Catmull-Rom cubic, mirrored
/// borders (`c b a | a b c`).
fn cubic(img: &[f32], s: usize, x: f64, y: f64) -> f32 {
    let mirror = |i: i64| -> usize {
        let n = s as i64;
        let m = i.rem_euclid(2 * n);
        (if m < n { m } else { 2 * n - 1 - m }) as usize
    };
    let weights = |t: f64| -> [f64; 4] {
        // Keys (1981) kernel with a = −0.5 at offsets −1, 0, 1, 2.
        let t2 = t * t;
        let t3 = t2 * t;
        [
            -0.5 * t3 + t2 - 0.5 * t,
            1.5 * t3 - 2.5 * t2 + 1.0,
            -1.5 * t3 + 2.0 * t2 + 0.5 * t,
            0.5 * t3 - 0.5 * t2,
        ]
    };
    let (xf, yf) = (x.floor(), y.floor());
    let (wx, wy) = (weights(x - xf), weights(y - yf));
    let (xi, yi) = (xf as i64, yf as i64);
    let mut acc = 0.0;
    for (j, wyj) in wy.iter().enumerate() {
        let row = mirror(yi - 1 + j as i64) * s;
        let mut r = 0.0;
        for (i, wxi) in wx.iter().enumerate() {
            r += wxi * f64::from(img[row + mirror(xi - 1 + i as i64)]);
        }
        acc += wyj * r;
    }
    acc as f32
}

fn uniform(state: &mut u64) -> f64 {
    // (0, 1]: safe for ln.
    ((splitmix64(state) >> 11) as f64 + 1.0) / (1u64 << 53) as f64
}

/// A standard normal deviate (Box–Muller).
fn normal(state: &mut u64) -> f64 {
    let (u1, u2) = (uniform(state), uniform(state));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn std_dev(v: &[f32]) -> f32 {
    let n = v.len() as f64;
    let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    let var = v
        .iter()
        .map(|&x| (f64::from(x) - mean).powi(2))
        .sum::<f64>()
        / n;
    var.sqrt() as f32
}
