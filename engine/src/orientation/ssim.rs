//! Structural similarity (SSIM) of Wang, Bovik, Sheikh and Simoncelli (2004),
//! "Image quality assessment: from error visibility to structural similarity",
//! with their Gaussian window.
//!
//! Definition used (the one scikit-image implements with
//! `structural_similarity(a, b, gaussian_weights=True, sigma=1.5,
//! use_sample_covariance=False, data_range=R)`, so values agree with it):
//! - local means, variances and the covariance are weighted by a normalised
//!   Gaussian window, σ = 1.5 px, truncated at radius ⌊3.5σ + 0.5⌋ = 5 px
//!   (11 taps, applied separably along rows and columns);
//! - population moments: `σx² = E[x²] − μx²` (no N/(N−1) factor);
//! - `C1 = (K1·R)²`, `C2 = (K2·R)²` with K1 = 0.01, K2 = 0.03 and R the
//!   dynamic range of the pixel values (`data_range`, 1.0 for images in [0, 1]);
//! - the per-pixel index
//!   `S = (2μxμy + C1)(2σxy + C2) / ((μx² + μy² + C1)(σx² + σy² + C2))`;
//! - the image is extended beyond its borders by mirror reflection about the
//!   pixel edges (`d c b a | a b c d | d c b a`, scipy's `mode='reflect'`),
//!   which only affects the [`ssim_map`] within 5 px of a border;
//! - the mean SSIM ([`ssim`]) averages `S` over the pixels at least 5 px
//!   from every border (scikit-image crops `(win_size − 1) / 2` px), so it
//!   never sees the reflected border.
//!
//! Implementation: the five moment images (μx, μy, E[x²], E[y²], E[xy]) are
//! computed in one pass per row: each input row is filtered horizontally once
//! into a ring of the last 11 rows, the vertical filter combines the ring,
//! and the index is evaluated at once, so no full-size intermediate image is
//! ever stored. Rows are processed in bands in parallel (rayon); arithmetic is
//! f32, the mean is accumulated in f64 in a fixed order (results do not
//! depend on the thread count).

use crate::{Error, Result};
use rayon::prelude::*;

/// Standard deviation of the Gaussian window, pixels.
pub const SIGMA_PX: f64 = 1.5;
/// Radius of the truncated window, pixels: ⌊3.5 σ + 0.5⌋ (scipy's `truncate=3.5`).
pub const RADIUS_PX: usize = 5;
/// Side of the window, pixels (2·radius + 1). Images must be at least this large.
pub const WINDOW_PX: usize = 2 * RADIUS_PX + 1;
/// Stabiliser of the luminance term, relative to the data range.
pub const K1: f64 = 0.01;
/// Stabiliser of the contrast–structure term, relative to the data range.
pub const K2: f64 = 0.03;
/// Luminance weights (R, G, B) used to turn colour images into grayscale:
/// the ITU-R BT.709 luma coefficients as scikit-image's `rgb2gray` uses them.
pub const LUMA_WEIGHTS: [f32; 3] = [0.2125, 0.7154, 0.0721];

/// An owned single-band f32 image, row-major, `data[row * width + col]`.
#[derive(Clone, Debug, PartialEq)]
pub struct GrayF32 {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// A borrowed single-band f32 image, row-major, `data[row * width + col]`.
#[derive(Clone, Copy, Debug)]
pub struct GrayF32View<'a> {
    pub width: usize,
    pub height: usize,
    pub data: &'a [f32],
}

impl GrayF32 {
    /// An image from its pixels; fails when `data.len() != width * height`.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        check_len(width, height, data.len())?;
        Ok(GrayF32 {
            width,
            height,
            data,
        })
    }

    /// An 8-bit grayscale image scaled to [0, 1] (value / 255).
    pub fn from_gray8(img: &image::GrayImage) -> Self {
        GrayF32 {
            width: img.width() as usize,
            height: img.height() as usize,
            data: img.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect(),
        }
    }

    /// An 8-bit RGB image as luminance in [0, 1], weighted by [`LUMA_WEIGHTS`]
    /// (the same as scikit-image `rgb2gray(img_as_float(rgb))`).
    pub fn from_rgb8(img: &image::RgbImage) -> Self {
        let [wr, wg, wb] = LUMA_WEIGHTS.map(|w| w / 255.0);
        GrayF32 {
            width: img.width() as usize,
            height: img.height() as usize,
            data: img
                .as_raw()
                .chunks_exact(3)
                .map(|p| wr * f32::from(p[0]) + wg * f32::from(p[1]) + wb * f32::from(p[2]))
                .collect(),
        }
    }

    /// A borrowed view of the whole image.
    pub fn view(&self) -> GrayF32View<'_> {
        GrayF32View {
            width: self.width,
            height: self.height,
            data: &self.data,
        }
    }
}

impl<'a> GrayF32View<'a> {
    /// A view of caller-owned pixels; fails when `data.len() != width * height`.
    pub fn new(width: usize, height: usize, data: &'a [f32]) -> Result<Self> {
        check_len(width, height, data.len())?;
        Ok(GrayF32View {
            width,
            height,
            data,
        })
    }
}

fn check_len(width: usize, height: usize, len: usize) -> Result<()> {
    match width.checked_mul(height) {
        Some(n) if n == len => Ok(()),
        _ => Err(Error::param(
            "image data",
            format!("{len} values for a {width}x{height} image"),
        )),
    }
}

/// Mean SSIM of two images of the same size (see the module docs for the
/// exact definition). `data_range` is the dynamic range R of the values
/// (1.0 for images in [0, 1], 255.0 for 8-bit values).
///
/// Errors: different sizes, an image smaller than 11×11 px, a data range
/// that is not a positive finite number, or a view whose buffer does not
/// hold `width * height` values.
pub fn ssim(a: &GrayF32View<'_>, b: &GrayF32View<'_>, data_range: f32) -> Result<f64> {
    let k = Kernel::new(a, b, data_range)?;
    let (w, h) = (a.width, a.height);
    let pad = RADIUS_PX;
    // Only the rows whose windows lie inside the image enter the mean.
    let bands = bands(pad, h - pad, w);
    let row_sums: Vec<Vec<f64>> = bands
        .par_iter()
        .map_init(
            || Scratch::new(w),
            |scratch, &(y0, y1)| {
                let mut sums = Vec::with_capacity(y1 - y0);
                process_band(a, b, &k, y0, y1, scratch, |_, s| {
                    sums.push(s[pad..w - pad].iter().map(|&v| f64::from(v)).sum::<f64>());
                });
                sums
            },
        )
        .collect();
    let n = ((w - 2 * pad) * (h - 2 * pad)) as f64;
    // Row sums added in row order: the result does not depend on the
    // thread count or on how the rows were split into bands.
    Ok(row_sums.iter().flatten().sum::<f64>() / n)
}

/// The per-pixel SSIM index over the whole image (same size as the inputs;
/// scikit-image's `full=True` image). Within 5 px of a border the window
/// reaches into the mirror-reflected extension; [`ssim`] is the mean of this
/// map without that border.
pub fn ssim_map(a: &GrayF32View<'_>, b: &GrayF32View<'_>, data_range: f32) -> Result<GrayF32> {
    let k = Kernel::new(a, b, data_range)?;
    let (w, h) = (a.width, a.height);
    let mut out = vec![0.0f32; w * h];
    let bands = bands(0, h, w);
    let band_rows = bands.first().map(|&(y0, y1)| y1 - y0).unwrap_or(h);
    out.par_chunks_mut(band_rows * w)
        .zip(bands.par_iter())
        .for_each_init(
            || Scratch::new(w),
            |scratch, (chunk, &(y0, y1))| {
                process_band(a, b, &k, y0, y1, scratch, |y, s| {
                    let r = y - y0;
                    chunk[r * w..(r + 1) * w].copy_from_slice(s);
                });
            },
        );
    GrayF32::new(w, h, out)
}

/// Row bands `[y0, y1)` covering `[start, end)`; equal heights except the
/// last. Bands are tall enough that the 10 extra rows each band filters
/// horizontally to prime its ring stay a small overhead.
fn bands(start: usize, end: usize, width: usize) -> Vec<(usize, usize)> {
    let rows = end - start;
    let threads = rayon::current_num_threads().max(1);
    // About 4 bands per thread for load balance, at least 32 rows each,
    // and at least ~64k pixels per band so tiny images do not fan out.
    let min_rows = (65_536 / width.max(1)).max(32);
    let band = rows.div_ceil(4 * threads).max(min_rows).min(rows.max(1));
    (start..end)
        .step_by(band)
        .map(|y0| (y0, (y0 + band).min(end)))
        .collect()
}

/// The normalised 11-tap Gaussian, computed in f64 as scipy does, used in f32.
fn gaussian_taps() -> [f32; WINDOW_PX] {
    let mut t = [0.0f64; WINDOW_PX];
    for (i, v) in t.iter_mut().enumerate() {
        let x = i as f64 - RADIUS_PX as f64;
        *v = (-0.5 * x * x / (SIGMA_PX * SIGMA_PX)).exp();
    }
    let s: f64 = t.iter().sum();
    t.map(|v| (v / s) as f32)
}

/// Validated inputs and constants of one SSIM evaluation.
struct Kernel {
    taps: [f32; WINDOW_PX],
    c1: f32,
    c2: f32,
}

impl Kernel {
    fn new(a: &GrayF32View<'_>, b: &GrayF32View<'_>, data_range: f32) -> Result<Self> {
        check_len(a.width, a.height, a.data.len())?;
        check_len(b.width, b.height, b.data.len())?;
        if (a.width, a.height) != (b.width, b.height) {
            return Err(Error::param(
                "images",
                format!(
                    "sizes differ: {}x{} and {}x{}",
                    a.width, a.height, b.width, b.height
                ),
            ));
        }
        if a.width < WINDOW_PX || a.height < WINDOW_PX {
            return Err(Error::param(
                "images",
                format!(
                    "{}x{} is smaller than the {WINDOW_PX}x{WINDOW_PX} px SSIM window",
                    a.width, a.height
                ),
            ));
        }
        if !(data_range.is_finite() && data_range > 0.0) {
            return Err(Error::param(
                "data_range",
                format!("{data_range} is not a positive finite number"),
            ));
        }
        let r = f64::from(data_range);
        Ok(Kernel {
            taps: gaussian_taps(),
            c1: ((K1 * r) * (K1 * r)) as f32,
            c2: ((K2 * r) * (K2 * r)) as f32,
        })
    }
}

/// Number of moment images: μx, μy, E[x²], E[y²], E[xy].
const MOMENTS: usize = 5;

/// Per-thread working memory (reused across the bands a thread processes).
struct Scratch {
    width: usize,
    /// Padded input rows: x, y, x², y², xy, each `width + 2·RADIUS` long.
    padded: Vec<f32>,
    /// Horizontally filtered rows, `WINDOW_PX` slots × `MOMENTS` × width.
    ring: Vec<f32>,
    /// Vertically filtered moments of the current output row, `MOMENTS` × width.
    moments: Vec<f32>,
    /// SSIM index of the current output row.
    row: Vec<f32>,
}

impl Scratch {
    fn new(width: usize) -> Self {
        Scratch {
            width,
            padded: vec![0.0; MOMENTS * (width + 2 * RADIUS_PX)],
            ring: vec![0.0; WINDOW_PX * MOMENTS * width],
            moments: vec![0.0; MOMENTS * width],
            row: vec![0.0; width],
        }
    }
}

/// scipy's `reflect` extension (`d c b a | a b c d | d c b a`) of index `i`
/// into `0..n`; valid for `-n <= i < 2n` (the window radius is < n).
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let r = if i < 0 {
        -i - 1
    } else if i >= n {
        2 * n - i - 1
    } else {
        i
    };
    r as usize
}

/// Computes the SSIM index of output rows `y0..y1` and hands each row to `emit`.
fn process_band(
    a: &GrayF32View<'_>,
    b: &GrayF32View<'_>,
    k: &Kernel,
    y0: usize,
    y1: usize,
    s: &mut Scratch,
    mut emit: impl FnMut(usize, &[f32]),
) {
    let r = RADIUS_PX as isize;
    let (y0i, y1i) = (y0 as isize, y1 as isize);
    // Prime the ring with the rows the first output row needs above it.
    for vy in (y0i - r)..(y0i + r) {
        filter_row_horizontally(a, b, &k.taps, vy, s);
    }
    for y in y0i..y1i {
        filter_row_horizontally(a, b, &k.taps, y + r, s);
        filter_vertically(&k.taps, y, s);
        ssim_row(k, s);
        emit(y as usize, &s.row);
    }
}

/// Ring slot of (virtual, possibly out-of-image) row `vy`.
fn slot(vy: isize) -> usize {
    vy.rem_euclid(WINDOW_PX as isize) as usize
}

/// Filters row `vy` (reflected into the image) of x, y, x², y² and xy
/// horizontally and stores the five results in the ring.
fn filter_row_horizontally(
    a: &GrayF32View<'_>,
    b: &GrayF32View<'_>,
    taps: &[f32; WINDOW_PX],
    vy: isize,
    s: &mut Scratch,
) {
    let w = s.width;
    let y = reflect(vy, a.height);
    let ra = &a.data[y * w..(y + 1) * w];
    let rb = &b.data[y * w..(y + 1) * w];
    let pw = w + 2 * RADIUS_PX;
    let (px, rest) = s.padded.split_at_mut(pw);
    let (py, rest) = rest.split_at_mut(pw);
    let (pxx, rest) = rest.split_at_mut(pw);
    let (pyy, pxy) = rest.split_at_mut(pw);
    pad_reflect(ra, px);
    pad_reflect(rb, py);
    for i in 0..pw {
        let (u, v) = (px[i], py[i]);
        pxx[i] = u * u;
        pyy[i] = v * v;
        pxy[i] = u * v;
    }
    let base = slot(vy) * MOMENTS * w;
    let out = &mut s.ring[base..base + MOMENTS * w];
    for (m, src) in [&*px, &*py, &*pxx, &*pyy, &*pxy].into_iter().enumerate() {
        convolve_row(src, &mut out[m * w..(m + 1) * w], taps);
    }
}

/// `dst[i] = row[i]` shifted by the window radius, with reflected margins.
fn pad_reflect(row: &[f32], dst: &mut [f32]) {
    let w = row.len();
    let r = RADIUS_PX;
    dst[r..r + w].copy_from_slice(row);
    for i in 0..r {
        dst[r - 1 - i] = row[reflect(i as isize, w)];
        dst[r + w + i] = row[reflect((w + i) as isize, w)];
    }
}

/// `dst[x] = Σ_i taps[i] · src[x + i]` for a symmetric kernel; `src` holds
/// `dst.len() + 2·RADIUS` values. Written as whole-row passes so that the
/// compiler vectorises them.
fn convolve_row(src: &[f32], dst: &mut [f32], taps: &[f32; WINDOW_PX]) {
    let w = dst.len();
    let r = RADIUS_PX;
    let centre = taps[r];
    for (d, &v) in dst.iter_mut().zip(&src[r..r + w]) {
        *d = centre * v;
    }
    for (i, &t) in taps.iter().enumerate().take(r) {
        let left = &src[i..i + w];
        let right = &src[2 * r - i..2 * r - i + w];
        for ((d, &l), &rr) in dst.iter_mut().zip(left).zip(right) {
            *d += t * (l + rr);
        }
    }
}

/// Combines the ring rows `y − 5 ..= y + 5` into the moments of output row `y`.
fn filter_vertically(taps: &[f32; WINDOW_PX], y: isize, s: &mut Scratch) {
    let w = s.width;
    let r = RADIUS_PX as isize;
    let mw = MOMENTS * w;
    let centre = slot(y) * mw;
    s.moments.copy_from_slice(&s.ring[centre..centre + mw]);
    let c = taps[RADIUS_PX];
    for m in s.moments.iter_mut() {
        *m *= c;
    }
    for i in 0..RADIUS_PX {
        let t = taps[i];
        let up = slot(y - r + i as isize) * mw;
        let down = slot(y + r - i as isize) * mw;
        let (u, d) = (&s.ring[up..up + mw], &s.ring[down..down + mw]);
        for ((m, &a), &b) in s.moments.iter_mut().zip(u).zip(d) {
            *m += t * (a + b);
        }
    }
}

/// The SSIM index of the current row from its five moments.
fn ssim_row(k: &Kernel, s: &mut Scratch) {
    let w = s.width;
    let (c1, c2) = (k.c1, k.c2);
    let m = &s.moments;
    let (mx, rest) = m.split_at(w);
    let (my, rest) = rest.split_at(w);
    let (exx, rest) = rest.split_at(w);
    let (eyy, exy) = rest.split_at(w);
    for i in 0..w {
        let (ux, uy) = (mx[i], my[i]);
        let vx = exx[i] - ux * ux;
        let vy = eyy[i] - uy * uy;
        let vxy = exy[i] - ux * uy;
        let num = (2.0 * ux * uy + c1) * (2.0 * vxy + c2);
        let den = (ux * ux + uy * uy + c1) * (vx + vy + c2);
        s.row[i] = num / den;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-random values in [0, 1) (splitmix64).
    fn noise(n: usize, seed: u64) -> Vec<f32> {
        crate::testing::uniform_f32(n, seed)
    }

    /// Direct (non-separable) f64 SSIM map with explicit reflection: an
    /// independent reference for the fast separable version.
    fn reference_map(a: &[f32], b: &[f32], w: usize, h: usize, range: f64) -> Vec<f64> {
        let t: Vec<f64> = gaussian_taps().iter().map(|&v| f64::from(v)).collect();
        let (c1, c2) = ((K1 * range).powi(2), (K2 * range).powi(2));
        let r = RADIUS_PX as isize;
        let mut out = vec![0.0; w * h];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let mut m = [0.0f64; 5];
                for dy in -r..=r {
                    for dx in -r..=r {
                        let wgt = t[(dy + r) as usize] * t[(dx + r) as usize];
                        let i = reflect(y + dy, h) * w + reflect(x + dx, w);
                        let (u, v) = (f64::from(a[i]), f64::from(b[i]));
                        m[0] += wgt * u;
                        m[1] += wgt * v;
                        m[2] += wgt * u * u;
                        m[3] += wgt * v * v;
                        m[4] += wgt * u * v;
                    }
                }
                let (vx, vy, vxy) = (m[2] - m[0] * m[0], m[3] - m[1] * m[1], m[4] - m[0] * m[1]);
                out[y as usize * w + x as usize] = ((2.0 * m[0] * m[1] + c1) * (2.0 * vxy + c2))
                    / ((m[0] * m[0] + m[1] * m[1] + c1) * (vx + vy + c2));
            }
        }
        out
    }

    /// A smooth-ish test pattern plus noise, and a degraded copy.
    fn pair(w: usize, h: usize) -> (GrayF32, GrayF32) {
        let n = noise(w * h, 7);
        let a: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                0.5 + 0.3 * (0.21 * x).sin() * (0.13 * y).cos() + 0.2 * (n[i] - 0.5)
            })
            .collect();
        let n2 = noise(w * h, 99);
        let b: Vec<f32> = a
            .iter()
            .zip(&n2)
            .map(|(&v, &e)| (0.9 * v.powf(1.3) + 0.1 * e).clamp(0.0, 1.0))
            .collect();
        (
            GrayF32::new(w, h, a).unwrap(),
            GrayF32::new(w, h, b).unwrap(),
        )
    }

    #[test]
    fn taps_are_normalised_and_gaussian() {
        let t = gaussian_taps();
        let s: f32 = t.iter().sum();
        assert!((s - 1.0).abs() < 1e-6);
        // Ratio of neighbouring taps is exp(-(2i+1)/(2σ²)).
        let ratio = f64::from(t[6] / t[5]);
        assert!((ratio - (-1.0f64 / (2.0 * 2.25)).exp()).abs() < 1e-6);
        assert_eq!(t[0], t[10]);
    }

    #[test]
    fn map_matches_direct_reference_including_reflected_borders() {
        // Odd sizes, several bands, borders everywhere.
        let (w, h) = (37, 29);
        let (a, b) = pair(w, h);
        let fast = ssim_map(&a.view(), &b.view(), 1.0).unwrap();
        let slow = reference_map(&a.data, &b.data, w, h, 1.0);
        let max_diff = fast
            .data
            .iter()
            .zip(&slow)
            .map(|(&f, &s)| (f64::from(f) - s).abs())
            .fold(0.0, f64::max);
        // f32 moments lose ~1e-5 to the cancellation in E[x²] − μ² on this
        // noisy pattern; a wrong border rule or window would differ by > 1e-2.
        assert!(max_diff < 1e-4, "max |fast - direct| = {max_diff}");
        // The mean excludes the 5 px border exactly like scikit-image's crop.
        let pad = RADIUS_PX;
        let mut sum = 0.0;
        for y in pad..h - pad {
            for x in pad..w - pad {
                sum += slow[y * w + x];
            }
        }
        let expect = sum / ((w - 2 * pad) * (h - 2 * pad)) as f64;
        let got = ssim(&a.view(), &b.view(), 1.0).unwrap();
        assert!((got - expect).abs() < 1e-6, "{got} vs {expect}");
    }

    #[test]
    fn identical_images_score_one_and_order_does_not_matter() {
        let (a, b) = pair(64, 48);
        let same = ssim(&a.view(), &a.view(), 1.0).unwrap();
        assert!((same - 1.0).abs() < 1e-6, "{same}");
        let ab = ssim(&a.view(), &b.view(), 1.0).unwrap();
        let ba = ssim(&b.view(), &a.view(), 1.0).unwrap();
        assert!(ab < 0.99, "degraded copy must score below 1: {ab}");
        assert!((ab - ba).abs() < 1e-7);
    }

    #[test]
    fn data_range_scales_like_the_values() {
        // SSIM of (255·a, 255·b) with R = 255 equals SSIM of (a, b) with R = 1.
        let (a, b) = pair(40, 40);
        let scale = |g: &GrayF32| {
            GrayF32::new(
                g.width,
                g.height,
                g.data.iter().map(|v| v * 255.0).collect(),
            )
            .unwrap()
        };
        let s1 = ssim(&a.view(), &b.view(), 1.0).unwrap();
        let s255 = ssim(&scale(&a).view(), &scale(&b).view(), 255.0).unwrap();
        assert!((s1 - s255).abs() < 1e-5, "{s1} vs {s255}");
    }

    #[test]
    fn result_does_not_depend_on_thread_count() {
        let (a, b) = pair(300, 257);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| ssim(&a.view(), &b.view(), 1.0).unwrap());
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap()
            .install(|| ssim(&a.view(), &b.view(), 1.0).unwrap());
        // Band boundaries differ with the thread count; row sums are added
        // in row order, so the result is bit-identical.
        assert_eq!(one, three);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let (a, _) = pair(20, 20);
        let (c, _) = pair(20, 21);
        assert!(ssim(&a.view(), &c.view(), 1.0).is_err());
        assert!(ssim(&a.view(), &a.view(), 0.0).is_err());
        assert!(ssim(&a.view(), &a.view(), f32::NAN).is_err());
        let small = GrayF32::new(10, 30, vec![0.5; 300]).unwrap();
        assert!(ssim(&small.view(), &small.view(), 1.0).is_err());
        assert!(GrayF32::new(3, 3, vec![0.0; 8]).is_err());
        assert!(GrayF32View::new(3, 3, &[0.0; 10]).is_err());
        let broken = GrayF32View {
            width: 20,
            height: 20,
            data: &a.data[..399],
        };
        assert!(ssim(&broken, &a.view(), 1.0).is_err());
    }

    fn fixture_rgb(name: &str) -> GrayF32 {
        let p = crate::testing::repo_data(&format!("ssim/{name}"));
        GrayF32::from_rgb8(&image::open(&p).unwrap().to_rgb8())
    }

    /// Real photos (ISS066-E-24523 and ISS066-E-24524, 1.2 s apart, city
    /// lights and a sprite under a thunderstorm) and a blurred, gamma'd,
    /// noisy 8-bit copy of the first; see data/ssim/README.md. Reference
    /// values from scikit-image 0.26.0 (numpy 2.4.6, scipy 1.17.1), printed by
    /// `data/ssim/make_fixtures_and_reference.py`, i.e.
    /// `structural_similarity(rgb2gray(a), rgb2gray(b), gaussian_weights=True,
    /// sigma=1.5, use_sample_covariance=False, data_range=1.0)` on the PNGs
    /// (the degraded copy read as `u8 / 255`), and `full=True` for the map.
    #[test]
    fn agrees_with_scikit_image_on_real_photos() {
        let a = fixture_rgb("ISS066-E-24523.png");
        let b = fixture_rgb("ISS066-E-24524.png");
        let d = GrayF32::from_gray8(
            &image::open(crate::testing::repo_data(
                "ssim/ISS066-E-24523_degraded.png",
            ))
            .unwrap()
            .to_luma8(),
        );
        assert_eq!((a.width, a.height), (640, 427));
        let cases = [
            (&a, &b, 1.0, 0.8537584904008766),
            (&a, &d, 1.0, 0.5779576219372741),
            (&b, &d, 0.5, 0.3382392123746811),
        ];
        for (x, y, range, skimage) in cases {
            let got = ssim(&x.view(), &y.view(), range).unwrap();
            assert!(
                (got - skimage).abs() < 1e-4,
                "data_range {range}: {got} vs scikit-image {skimage}"
            );
        }
        let map = ssim_map(&a.view(), &d.view(), 1.0).unwrap();
        for (row, col, skimage) in [
            (0, 0, 0.3854794656481919),
            (426, 639, 0.4428692753090878),
            (2, 637, 0.4055236506469553),
            (200, 300, 0.6279325143048803),
        ] {
            let got = f64::from(map.data[row * map.width + col]);
            assert!(
                (got - skimage).abs() < 1e-4,
                "map[{row}, {col}]: {got} vs scikit-image {skimage}"
            );
        }
    }

    #[test]
    fn rgb_conversion_uses_bt709_luma() {
        let img = image::RgbImage::from_raw(2, 1, vec![255, 0, 0, 10, 200, 30]).unwrap();
        let g = GrayF32::from_rgb8(&img);
        assert!((g.data[0] - 0.2125).abs() < 1e-6);
        let expect = (0.2125 * 10.0 + 0.7154 * 200.0 + 0.0721 * 30.0) / 255.0;
        assert!((g.data[1] - expect).abs() < 1e-6);
        let gray = image::GrayImage::from_raw(1, 1, vec![51]).unwrap();
        assert!((GrayF32::from_gray8(&gray).data[0] - 0.2).abs() < 1e-7);
    }
}
