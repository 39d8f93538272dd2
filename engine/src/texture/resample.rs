//! Area-weighted (box) resampling of a global grid, used for the mip
//! pyramid and for downsampling at load.
//!
//! Output texel `o` of an axis of `dst` texels covers exactly the input
//! interval `[o·src/dst, (o+1)·src/dst)`, so every input texel contributes
//! its overlapping area and the mean over the globe is preserved. For an
//! exact factor of two this is the 2×2 box average; it needs no wrap in
//! longitude because the intervals tile `[0, src)` exactly.

use rayon::prelude::*;

/// For every output index: the first input index and the weights (summing
/// to one) of the consecutive input texels it covers.
fn area_taps(src: usize, dst: usize) -> Vec<(usize, Vec<f32>)> {
    let scale = src as f64 / dst as f64;
    (0..dst)
        .map(|o| {
            let (a, b) = (o as f64 * scale, (o + 1) as f64 * scale);
            let first = a.floor() as usize;
            let last = (b.ceil() as usize).min(src);
            let w = (first..last)
                .map(|i| ((b.min(i as f64 + 1.0) - a.max(i as f64)) / scale) as f32)
                .collect();
            (first, w)
        })
        .collect()
}

/// Resample a row-major `sw`×`sh` grid to `dw`×`dh` by area averaging
/// (`dw ≤ sw`, `dh ≤ sh`, all > 0).
pub fn resample_area(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<f32> {
    debug_assert_eq!(src.len(), sw * sh);
    if (sw, sh) == (dw, dh) {
        return src.to_vec();
    }
    let htaps = area_taps(sw, dw);
    let mut tmp = vec![0f32; sh * dw];
    tmp.par_chunks_mut(dw)
        .zip(src.par_chunks(sw))
        .for_each(|(out, row)| {
            for (o, (first, w)) in out.iter_mut().zip(&htaps) {
                *o = w.iter().zip(&row[*first..]).map(|(w, v)| w * v).sum();
            }
        });
    let vtaps = area_taps(sh, dh);
    let mut out = vec![0f32; dh * dw];
    out.par_chunks_mut(dw)
        .zip(vtaps.par_iter())
        .for_each(|(orow, (first, w))| {
            for (k, wk) in w.iter().enumerate() {
                let irow = &tmp[(first + k) * dw..(first + k + 1) * dw];
                for (o, v) in orow.iter_mut().zip(irow) {
                    *o += wk * v;
                }
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn factor_two_is_the_box_average() {
        let src: Vec<f32> = (0..16).map(|i| i as f32).collect(); // 4×4
        let out = resample_area(&src, 4, 4, 2, 2);
        assert_eq!(out, vec![2.5, 4.5, 10.5, 12.5]);
    }

    #[test]
    fn odd_sizes_keep_the_mean_and_weights_sum_to_one() {
        for (s, d) in [(25, 13), (7, 3), (100, 1), (9, 9), (4096, 1000)] {
            for (_, w) in area_taps(s, d) {
                assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            }
        }
        let (sw, sh, dw, dh) = (50, 25, 25, 13);
        let src: Vec<f32> = (0..sw * sh)
            .map(|i| ((i * 37) % 101) as f32 / 101.0)
            .collect();
        let out = resample_area(&src, sw, sh, dw, dh);
        let mean = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
        assert!((mean(&src) - mean(&out)).abs() < 1e-6);
    }
}
