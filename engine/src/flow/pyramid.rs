//! Image pyramid and flow upsampling for [`super::farneback`].
//!
//! Layer `k` has `round(W · pyr_scale^k) × round(H · pyr_scale^k)` pixels. It is
//! made from layer `k − 1` by a separable Gaussian blur (edge replication)
//! of σ = √(1/r² − 1) / √3 px (r = pyr_scale; σ = 1 px for r = 0.5, the
//! spread of the classical 5-tap binomial pyramid kernel) followed by
//! bilinear resampling at the layer's pixel centres
//! (`x_fine = (x + 0.5) · W_fine / W_coarse − 0.5`, so for r = 0.5 each coarse
//! pixel also averages a 2×2 block).

use super::{GrayF32, MIN_LEVEL_SIDE_PX};
use rayon::prelude::*;

/// One single-band f32 layer, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// Sizes of the pyramid layers, finest first: at most `levels`, stopping
/// before a layer whose smaller side would be below [`MIN_LEVEL_SIDE_PX`]
/// (layer 0, the input, is always there).
pub fn level_sizes(
    width: usize,
    height: usize,
    pyr_scale: f64,
    levels: usize,
) -> Vec<(usize, usize)> {
    let mut sizes = vec![(width, height)];
    for k in 1..levels {
        let s = pyr_scale.powi(k as i32);
        let w = (width as f64 * s).round() as usize;
        let h = (height as f64 * s).round() as usize;
        if w.min(h) < MIN_LEVEL_SIDE_PX {
            break;
        }
        sizes.push((w, h));
    }
    sizes
}

/// The pyramid of `img` mapped by `(v − offset) · scale`, one layer per size.
pub fn build(
    img: &GrayF32,
    offset: f32,
    scale: f32,
    sizes: &[(usize, usize)],
    pyr_scale: f64,
) -> Vec<Plane> {
    let mut out = Vec::with_capacity(sizes.len());
    out.push(Plane {
        width: img.width,
        height: img.height,
        data: img.data.par_iter().map(|&v| (v - offset) * scale).collect(),
    });
    if sizes.len() > 1 {
        let sigma = ((1.0 / (pyr_scale * pyr_scale) - 1.0).sqrt() / 3f64.sqrt()).max(1e-3);
        let taps = gaussian_taps(sigma, (3.0 * sigma).ceil() as usize);
        for &(w, h) in &sizes[1..] {
            let below = out.last().map(|p| blur(p, &taps));
            if let Some(b) = below {
                out.push(resample(&b, w, h));
            }
        }
    }
    out
}

/// Normalised Gaussian taps `g[k]`, k = −radius..=radius, σ in px.
pub fn gaussian_taps(sigma: f64, radius: usize) -> Vec<f32> {
    let r = radius as i64;
    let g: Vec<f64> = (-r..=r)
        .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = g.iter().sum();
    g.iter().map(|v| (v / sum) as f32).collect()
}

/// Separable blur with the symmetric `taps`, edges replicated.
pub fn blur(src: &Plane, taps: &[f32]) -> Plane {
    let (w, h) = (src.width, src.height);
    let r = taps.len() / 2;
    let mut tmp = vec![0.0f32; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each_init(
        || vec![0.0f32; w + 2 * r],
        |pad, (y, out)| {
            pad_row(&src.data[y * w..(y + 1) * w], r, pad);
            out.fill(0.0);
            for (k, &t) in taps.iter().enumerate() {
                for (o, &v) in out.iter_mut().zip(&pad[k..k + w]) {
                    *o += t * v;
                }
            }
        },
    );
    let mut data = vec![0.0f32; w * h];
    data.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        out.fill(0.0);
        for (k, &t) in taps.iter().enumerate() {
            let yy = (y + k).saturating_sub(r).min(h - 1);
            for (o, &v) in out.iter_mut().zip(&tmp[yy * w..(yy + 1) * w]) {
                *o += t * v;
            }
        }
    });
    Plane {
        width: w,
        height: h,
        data,
    }
}

/// `row` extended by `r` replicated values on each side into `pad`
/// (`pad.len() == row.len() + 2r`).
pub(super) fn pad_row(row: &[f32], r: usize, pad: &mut [f32]) {
    let w = row.len();
    let (first, last) = (row[0], row[w - 1]);
    pad[..r].fill(first);
    pad[r..r + w].copy_from_slice(row);
    pad[r + w..].fill(last);
}

/// Source index pairs and weights for resampling `n_src` samples to `n_dst`
/// at matching pixel centres (bilinear, edges clamped).
fn resample_axis(n_src: usize, n_dst: usize) -> Vec<(usize, usize, f32)> {
    let ratio = n_src as f64 / n_dst as f64;
    (0..n_dst)
        .map(|i| {
            let s = ((i as f64 + 0.5) * ratio - 0.5).clamp(0.0, (n_src - 1) as f64);
            let i0 = s.floor() as usize;
            let i1 = (i0 + 1).min(n_src - 1);
            (i0, i1, (s - i0 as f64) as f32)
        })
        .collect()
}

/// Bilinear resampling of `src` to `w × h` at matching pixel centres.
pub fn resample(src: &Plane, w: usize, h: usize) -> Plane {
    let xs = resample_axis(src.width, w);
    let ys = resample_axis(src.height, h);
    let sw = src.width;
    let mut data = vec![0.0f32; w * h];
    data.par_chunks_mut(w)
        .zip(ys.par_iter())
        .for_each(|(out, &(y0, y1, fy))| {
            let r0 = &src.data[y0 * sw..(y0 + 1) * sw];
            let r1 = &src.data[y1 * sw..(y1 + 1) * sw];
            for (o, &(x0, x1, fx)) in out.iter_mut().zip(&xs) {
                let top = r0[x0] + (r0[x1] - r0[x0]) * fx;
                let bottom = r1[x0] + (r1[x1] - r1[x0]) * fx;
                *o = top + (bottom - top) * fy;
            }
        });
    Plane {
        width: w,
        height: h,
        data,
    }
}

/// The flow of a coarse layer (`from` = (w, h)) as the prior of a finer
/// one (`to`): bilinear at matching pixel centres, vectors multiplied by
/// the size ratio of each axis.
pub fn upsample_flow(flow: &[[f32; 2]], from: (usize, usize), to: (usize, usize)) -> Vec<[f32; 2]> {
    let (cw, ch) = from;
    let (w, h) = to;
    let xs = resample_axis(cw, w);
    let ys = resample_axis(ch, h);
    let su = (w as f64 / cw as f64) as f32;
    let sv = (h as f64 / ch as f64) as f32;
    let mut out = vec![[0.0f32; 2]; w * h];
    out.par_chunks_mut(w)
        .zip(ys.par_iter())
        .for_each(|(row, &(y0, y1, fy))| {
            let r0 = &flow[y0 * cw..(y0 + 1) * cw];
            let r1 = &flow[y1 * cw..(y1 + 1) * cw];
            for (o, &(x0, x1, fx)) in row.iter_mut().zip(&xs) {
                for c in 0..2 {
                    let top = r0[x0][c] + (r0[x1][c] - r0[x0][c]) * fx;
                    let bottom = r1[x0][c] + (r1[x1][c] - r1[x0][c]) * fx;
                    o[c] = (top + (bottom - top) * fy) * if c == 0 { su } else { sv };
                }
            }
        });
    out
}
