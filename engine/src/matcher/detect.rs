//! Image preparation for the detector and keypoint/descriptor extraction from
//! its dense outputs. Pure functions over plain slices (no tract here).
//!
//! Coordinates in this file are *detector pixel indices*: `(x, y) = (column,
//! row)` of the resized image, the convention the models were trained with
//! (pixel centres at integer values). Conversion to the crate's +0.5 pixel
//! convention in the full-size image happens in [`super::Features`].

use image::RgbImage;
use image::imageops::{FilterType, resize};

use super::models::{DESC_DIM, DescriptorHead};

/// The detector's padded input must be a multiple of this (4 poolings by 2).
pub const PAD_MULTIPLE: u32 = 16;

/// Size `(w, h)` the detector sees for an image of `w × h` px when its long
/// side is resized to `long_side` (0: native size). Rounds to whole pixels.
pub fn detector_size(w: u32, h: u32, long_side: u32) -> (u32, u32) {
    let long = w.max(h);
    if long_side == 0 || long == long_side || long == 0 {
        return (w, h);
    }
    let s = f64::from(long_side) / f64::from(long);
    let r = |v: u32| ((f64::from(v) * s).round() as u32).max(1);
    if w >= h {
        (long_side, r(h))
    } else {
        (r(w), long_side)
    }
}

/// `n` rounded up to a multiple of [`PAD_MULTIPLE`].
pub fn padded(n: u32) -> u32 {
    n.div_ceil(PAD_MULTIPLE) * PAD_MULTIPLE
}

/// The detector input: the image resized to `wd × hd` (triangle filter, whose
/// support widens when shrinking, so it anti-aliases), as planar RGB/255 in
/// `[1, 3, hp, wp]` with zero padding at the bottom and right.
pub fn prepare_input(img: &RgbImage, wd: u32, hd: u32) -> (Vec<f32>, usize, usize) {
    let resized;
    let src = if img.dimensions() == (wd, hd) {
        img
    } else {
        resized = resize(img, wd, hd, FilterType::Triangle);
        &resized
    };
    let (hp, wp) = (padded(hd) as usize, padded(wd) as usize);
    let plane = hp * wp;
    let mut data = vec![0f32; 3 * plane];
    for (x, y, p) in src.enumerate_pixels() {
        let o = y as usize * wp + x as usize;
        for c in 0..3 {
            data[c * plane + o] = f32::from(p[c]) / 255.0;
        }
    }
    (data, hp, wp)
}

/// Whether every pixel of the image has the same value (nothing to detect).
pub fn is_uniform(img: &RgbImage) -> bool {
    let mut px = img.pixels();
    match px.next() {
        Some(first) => px.all(|p| p == first),
        None => true,
    }
}

/// Keypoint selection parameters (see [`super::MatcherConfig`]).
#[derive(Debug, Clone, Copy)]
pub struct KeypointParams {
    pub max_keypoints: usize,
    pub nms_radius: usize,
    pub score_threshold: f32,
    pub border_px: usize,
}

/// A selected heatmap maximum: integer pixel and logit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    pub x: usize,
    pub y: usize,
    pub score: f32,
}

/// Strict local maxima of the heatmap (`heat[y · stride + x]`, `w × h` valid
/// pixels): a pixel is kept when its value is strictly greater than every
/// other value in its `(2r+1)²` window, greater than the threshold, and at
/// least `max(border, r)` px from every edge. Returns the `max_keypoints`
/// strongest, by decreasing score (ties: row-major order).
pub fn select_peaks(
    heat: &[f32],
    stride: usize,
    w: usize,
    h: usize,
    p: &KeypointParams,
) -> Vec<Peak> {
    let r = p.nms_radius;
    let b = p.border_px.max(r);
    let mut peaks = Vec::new();
    if w <= 2 * b || h <= 2 * b || p.max_keypoints == 0 {
        return peaks;
    }
    for y in b..h - b {
        let row = &heat[y * stride..];
        for x in b..w - b {
            let v = row[x];
            // NaN fails this test too.
            if !(v > p.score_threshold) {
                continue;
            }
            let mut is_max = true;
            'win: for yy in y - r..=y + r {
                let wrow = &heat[yy * stride..];
                for xx in x - r..=x + r {
                    if (yy != y || xx != x) && !(wrow[xx] < v) {
                        is_max = false;
                        break 'win;
                    }
                }
            }
            if is_max {
                peaks.push(Peak { x, y, score: v });
            }
        }
    }
    let order = |a: &Peak, b: &Peak| {
        b.score
            .total_cmp(&a.score)
            .then((a.y, a.x).cmp(&(b.y, b.x)))
    };
    if peaks.len() > p.max_keypoints {
        peaks.select_nth_unstable_by(p.max_keypoints - 1, order);
        peaks.truncate(p.max_keypoints);
    }
    peaks.sort_by(order);
    peaks
}

/// Sub-pixel position of a peak from a separable quadratic fit of the
/// heatmap through the peak and its 4-neighbours. The offset is clamped to
/// ±0.5 px (the peak is a strict maximum, so the fit's vertex lies within
/// half a pixel unless the neighbourhood is flat).
pub fn refine_peak(heat: &[f32], stride: usize, peak: &Peak) -> [f32; 2] {
    let at = |x: usize, y: usize| f64::from(heat[y * stride + x]);
    let (x, y) = (peak.x, peak.y);
    let c = at(x, y);
    let offset = |m: f64, p: f64| {
        let curv = m - 2.0 * c + p;
        if curv < 0.0 {
            (0.5 * (m - p) / curv).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let dx = offset(at(x - 1, y), at(x + 1, y));
    let dy = offset(at(x, y - 1), at(x, y + 1));
    [(x as f64 + dx) as f32, (y as f64 + dy) as f32]
}

/// Descriptors read from a dense `[DESC_DIM, hp, wp]` map at the peaks,
/// `[n · DESC_DIM]`, not normalised.
pub fn sample_dense(map: &[f32], hp: usize, wp: usize, peaks: &[Peak]) -> Vec<f32> {
    let plane = hp * wp;
    let mut out = Vec::with_capacity(peaks.len() * DESC_DIM);
    for pk in peaks {
        let o = pk.y * wp + pk.x;
        out.extend((0..DESC_DIM).map(|c| map[c * plane + o]));
    }
    out
}

/// Descriptors computed by the split-off convolution head from its input
/// feature map (`[C, hp, wp]`) at the peaks, `[n · DESC_DIM]`, not
/// normalised. Outside the map the input is zero (the convolution's padding).
pub fn sample_head(
    map: &[f32],
    hp: usize,
    wp: usize,
    head: &DescriptorHead,
    peaks: &[Peak],
) -> Vec<f32> {
    let (c, k) = (head.in_channels, head.kernel);
    let pad = (k / 2) as isize;
    let taps = c * k * k;
    let plane = hp * wp;
    // Gather each keypoint's receptive field, then one matrix product.
    let mut patches = vec![0f32; peaks.len() * taps];
    for (i, pk) in peaks.iter().enumerate() {
        let dst = &mut patches[i * taps..(i + 1) * taps];
        for ky in 0..k {
            let yy = pk.y as isize + ky as isize - pad;
            if yy < 0 || yy >= hp as isize {
                continue;
            }
            for kx in 0..k {
                let xx = pk.x as isize + kx as isize - pad;
                if xx < 0 || xx >= wp as isize {
                    continue;
                }
                let o = yy as usize * wp + xx as usize;
                for ch in 0..c {
                    dst[(ch * k + ky) * k + kx] = map[ch * plane + o];
                }
            }
        }
    }
    super::tail::head_product(&patches, head, peaks.len())
}

/// Divides each `dim`-wide row by its L2 norm (rows of zeros stay zero).
pub fn l2_normalise_rows(v: &mut [f32], dim: usize) {
    for row in v.chunks_exact_mut(dim) {
        let n = row
            .iter()
            .map(|x| f64::from(*x) * f64::from(*x))
            .sum::<f64>()
            .sqrt();
        if n > 0.0 {
            let inv = (1.0 / n) as f32;
            row.iter_mut().for_each(|x| *x *= inv);
        }
    }
}

/// LightGlue's keypoint normalisation: `(k − [w/2, h/2]) / (max(w, h)/2)`
/// with `k` in detector pixel indices and `(w, h)` the unpadded detector size.
pub fn normalise_keypoints(kps: &[[f32; 2]], w: u32, h: u32) -> Vec<f32> {
    let (cx, cy) = (f64::from(w) / 2.0, f64::from(h) / 2.0);
    let s = f64::from(w.max(h)) / 2.0;
    kps.iter()
        .flat_map(|k| {
            [
                ((f64::from(k[0]) - cx) / s) as f32,
                ((f64::from(k[1]) - cy) / s) as f32,
            ]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(n: usize) -> KeypointParams {
        KeypointParams {
            max_keypoints: n,
            nms_radius: 2,
            score_threshold: 0.0,
            border_px: 2,
        }
    }

    #[test]
    fn detector_size_keeps_aspect_and_long_side() {
        assert_eq!(detector_size(640, 426, 1024), (1024, 682));
        assert_eq!(detector_size(426, 640, 1024), (682, 1024));
        assert_eq!(detector_size(4256, 2832, 1024), (1024, 681));
        assert_eq!(detector_size(640, 426, 0), (640, 426));
        assert_eq!(padded(426), 432);
        assert_eq!(padded(432), 432);
    }

    #[test]
    fn prepare_pads_bottom_right_with_zeros() {
        let img = RgbImage::from_pixel(20, 18, image::Rgb([255, 51, 0]));
        let (d, hp, wp) = prepare_input(&img, 20, 18);
        assert_eq!((hp, wp), (32, 32));
        let plane = hp * wp;
        assert_eq!(d[0], 1.0);
        assert!((d[plane] - 0.2).abs() < 1e-6);
        assert_eq!(d[2 * plane], 0.0);
        assert_eq!(d[17 * wp + 19], 1.0);
        assert_eq!(d[18 * wp], 0.0);
        assert_eq!(d[20], 0.0);
    }

    #[test]
    fn nms_is_strict_and_respects_border_and_threshold() {
        let (w, h) = (20, 16);
        let mut heat = vec![-1f32; w * h];
        heat[5 * w + 5] = 3.0; // peak
        heat[5 * w + 7] = 2.0; // suppressed by the peak 2 px away
        heat[10 * w + 10] = 1.5; // plateau of two equal values: neither is strict
        heat[10 * w + 11] = 1.5;
        heat[w + 8] = 9.0; // 1 px from the top edge: excluded
        heat[12 * w + 15] = 1.0; // kept
        heat[3 * w + 15] = -0.5; // below the threshold
        let peaks = select_peaks(&heat, w, w, h, &params(10));
        let got: Vec<(usize, usize)> = peaks.iter().map(|p| (p.x, p.y)).collect();
        assert_eq!(got, vec![(5, 5), (15, 12)]);
        let top1 = select_peaks(&heat, w, w, h, &params(1));
        assert_eq!(top1.len(), 1);
        assert_eq!((top1[0].x, top1[0].y), (5, 5));
    }

    #[test]
    fn quadratic_refinement_finds_the_vertex() {
        // A paraboloid with its vertex at (7.3, 6.8).
        let (w, h) = (16, 16);
        let heat: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                10.0 - (x - 7.3).powi(2) - 2.0 * (y - 6.8).powi(2)
            })
            .collect();
        let pk = select_peaks(&heat, w, w, h, &params(1))[0];
        assert_eq!((pk.x, pk.y), (7, 7));
        let [x, y] = refine_peak(&heat, w, &pk);
        assert!((x - 7.3).abs() < 1e-4 && (y - 6.8).abs() < 1e-4, "{x} {y}");
    }

    #[test]
    fn head_sampling_equals_a_direct_convolution() {
        let (c, k, hp, wp) = (3, 5, 8, 9);
        let map: Vec<f32> = (0..c * hp * wp)
            .map(|i| ((i * 37 % 11) as f32) - 5.0)
            .collect();
        let weights: Vec<f32> = (0..DESC_DIM * c * k * k)
            .map(|i| ((i * 13 % 7) as f32) * 0.1 - 0.3)
            .collect();
        let bias: Vec<f32> = (0..DESC_DIM).map(|i| i as f32 * 0.01).collect();
        let head = DescriptorHead {
            weights,
            bias,
            in_channels: c,
            kernel: k,
        };
        // One interior peak and one at the corner (zero padding used).
        let peaks = [
            Peak {
                x: 4,
                y: 3,
                score: 1.0,
            },
            Peak {
                x: 0,
                y: 7,
                score: 1.0,
            },
        ];
        let got = sample_head(&map, hp, wp, &head, &peaks);
        for (i, pk) in peaks.iter().enumerate() {
            for o in 0..DESC_DIM {
                let mut acc = f64::from(head.bias[o]);
                for ch in 0..c {
                    for ky in 0..k {
                        for kx in 0..k {
                            let (yy, xx) = (
                                pk.y as isize + ky as isize - 2,
                                pk.x as isize + kx as isize - 2,
                            );
                            if yy >= 0 && xx >= 0 && (yy as usize) < hp && (xx as usize) < wp {
                                let wv = head.weights[o * c * k * k + (ch * k + ky) * k + kx];
                                acc += f64::from(wv)
                                    * f64::from(map[ch * hp * wp + yy as usize * wp + xx as usize]);
                            }
                        }
                    }
                }
                let g = f64::from(got[i * DESC_DIM + o]);
                assert!((g - acc).abs() < 1e-4, "kp {i} ch {o}: {g} vs {acc}");
            }
        }
    }

    #[test]
    fn keypoint_normalisation_uses_the_long_side() {
        let n = normalise_keypoints(&[[0.0, 0.0], [100.0, 50.0], [200.0, 100.0]], 200, 100);
        assert_eq!(n, vec![-1.0, -0.5, 0.0, 0.0, 1.0, 0.5]);
    }
}
