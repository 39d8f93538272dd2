//! The photo as the blind solver sees it: linear luminance resampled to a
//! working angular resolution, each working pixel's ray in the camera frame,
//! a mask of the pixels that may be compared with the reference, the
//! comparison signal (log-luminance with its large scales removed), and the
//! number of light sources.
//!
//! Working pixel (i, j) covers the full-size photo pixels
//! [i·W/w, (i+1)·W/w) × [j·H/h, (j+1)·H/h); its centre is at
//! ((i + 0.5)·W/w, (j + 0.5)·H/h) in full-size continuous coordinates
//! (pixel centres at +0.5).

use glam::DVec3;
use image::RgbImage;

use crate::camera::Intrinsics;
use crate::{Error, Result};

/// Linear luminance of a photo (sRGB decoded), full size, row-major.
#[derive(Clone, Debug)]
pub struct LinearPhoto {
    pub width: usize,
    pub height: usize,
    pub luminance: Vec<f32>,
}

impl LinearPhoto {
    pub fn from_rgb(img: &RgbImage) -> LinearPhoto {
        let lut = crate::texture::srgb::decode_lut(8);
        let luminance = img
            .pixels()
            .map(|p| {
                crate::texture::srgb::luminance(
                    lut[p[0] as usize],
                    lut[p[1] as usize],
                    lut[p[2] as usize],
                )
            })
            .collect();
        LinearPhoto {
            width: img.width() as usize,
            height: img.height() as usize,
            luminance,
        }
    }
}

/// High-pass scale of the comparison signal, working pixels (σ of the
/// Gaussian whose blur is subtracted).
pub const HIGH_PASS_SIGMA_PX: f64 = 3.0;

/// The photo at one working resolution.
#[derive(Clone, Debug)]
pub struct WorkImage {
    pub width: usize,
    pub height: usize,
    /// Working angular pixel at the image centre, radians.
    pub pixel_rad: f64,
    /// Full-size pixels per working pixel, x and y.
    pub scale: (f64, f64),
    /// Intrinsics used for the rays (nominal, with the limb's k1 if any).
    pub intrinsics: Intrinsics,
    /// Linear luminance, area-averaged.
    pub luminance: Vec<f32>,
    /// The comparison signal (see [`signal`]); 0 where masked.
    pub signal: Vec<f32>,
    /// Pixels that take part in comparisons.
    pub mask: Vec<bool>,
    /// Unit ray of each pixel centre, camera frame.
    pub rays_cam: Vec<DVec3>,
    /// Compact bright spots (local maxima of a difference of Gaussians well
    /// above the noise) inside the mask.
    pub light_sources: usize,
    /// 1.2 × the squared normalised radius of the image corners.
    max_r2: f64,
}

impl WorkImage {
    /// Resample `photo` (taken with `k`) to `pixel_rad` at the centre (never
    /// upsampling). With `earth_cone` = (nadir in the camera frame, limb
    /// angle), pixels whose ray passes above the limb are masked: sky,
    /// airglow and stars say nothing the limb fit has not used.
    pub fn new(
        photo: &LinearPhoto,
        k: &Intrinsics,
        pixel_rad: f64,
        earth_cone: Option<(DVec3, f64)>,
    ) -> Result<WorkImage> {
        let (w0, h0) = (photo.width, photo.height);
        if w0 != k.width_px as usize || h0 != k.height_px as usize || w0 == 0 || h0 == 0 {
            return Err(Error::param(
                "photo",
                format!(
                    "{w0}×{h0} px but the intrinsics are for {}×{}",
                    k.width_px, k.height_px
                ),
            ));
        }
        let px0 = 1.0 / k.focal_px();
        let s = (px0 / pixel_rad).min(1.0);
        let w = ((w0 as f64 * s).round() as usize).clamp(16, w0.max(16));
        let h = ((h0 as f64 * s).round() as usize).clamp(12, h0.max(12));
        let luminance = area_downsample(&photo.luminance, w0, h0, w, h);
        let scale = (w0 as f64 / w as f64, h0 as f64 / h as f64);
        let mut rays_cam = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                let (x, y) =
                    k.pixel_to_normalised((i as f64 + 0.5) * scale.0, (j as f64 + 0.5) * scale.1);
                rays_cam.push(DVec3::new(x, y, -1.0).normalize());
            }
        }
        let mut mask: Vec<bool> = match earth_cone {
            Some((nadir, limb)) => {
                // A margin keeps the bright limb edge itself out.
                let c = (limb - 0.75f64.to_radians()).cos();
                rays_cam.iter().map(|r| r.dot(nadir) > c).collect()
            }
            None => vec![true; w * h],
        };
        // Saturated expanses (lightning flashes, sunlit structure, the
        // moonlit limb of a cloud deck) are not in the reference.
        mask_saturated_areas(&luminance, w, h, &mut mask);
        let signal = signal(&luminance, &mask, w, h);
        let light_sources = count_light_sources(&luminance, &mask, w, h);
        let max_r2 = {
            let (x, y) = k.pixel_to_normalised(0.0, 0.0);
            let (x2, y2) = k.pixel_to_normalised(w0 as f64, h0 as f64);
            1.2 * (x * x + y * y).max(x2 * x2 + y2 * y2)
        };
        Ok(WorkImage {
            max_r2,
            width: w,
            height: h,
            pixel_rad: px0 / s,
            scale,
            intrinsics: *k,
            luminance,
            signal,
            mask,
            rays_cam,
            light_sources,
        })
    }

    /// Continuous working-pixel position of a camera-frame direction, or
    /// `None` behind the camera.
    #[inline]
    pub fn project(&self, d_cam: DVec3) -> Option<(f64, f64)> {
        if d_cam.z >= -1e-9 {
            return None;
        }
        let (x, y) = (d_cam.x / -d_cam.z, d_cam.y / -d_cam.z);
        // Far outside the image the distortion polynomial folds back in.
        if x * x + y * y > self.max_r2 {
            return None;
        }
        let (px, py) = self.intrinsics.normalised_to_pixel(x, y);
        Some((px / self.scale.0, py / self.scale.1))
    }

    /// Field angle of the largest circle about the centre inside the image
    /// (the nearer edge's midpoint), radians.
    pub fn inscribed_field_angle_rad(&self) -> f64 {
        let (w, h) = (self.width, self.height);
        let (cx, cy) = (w / 2, h / 2);
        [cy * w, cy * w + w - 1, cx, (h - 1) * w + cx]
            .iter()
            .map(|&i| (-self.rays_cam[i].z).clamp(-1.0, 1.0).acos())
            .fold(f64::INFINITY, f64::min)
    }

    /// Largest field angle of the image (its corners), radians.
    pub fn max_field_angle_rad(&self) -> f64 {
        let (w, h) = (self.width, self.height);
        [0, w - 1, w * (h - 1), w * h - 1]
            .iter()
            .map(|&i| (-self.rays_cam[i].z).clamp(-1.0, 1.0).acos())
            .fold(0.0, f64::max)
    }
}

/// ln(ε + v) minus its Gaussian blur (σ = [`HIGH_PASS_SIGMA_PX`]) computed by
/// normalised convolution over the mask, so that masked pixels (sky) do not
/// bleed into their neighbours; ε is the median of the masked values
/// (floored), which keeps dark noise from dominating. 0 outside the mask.
pub fn signal(v: &[f32], mask: &[bool], w: usize, h: usize) -> Vec<f32> {
    let mut inside: Vec<f32> = v
        .iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|(x, _)| *x)
        .collect();
    if inside.is_empty() {
        return vec![0.0; v.len()];
    }
    let mid = inside.len() / 2;
    let median = *inside.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    // The floor: a tenth of a per-cent of the brightest, so an almost black
    // photo still has a finite contrast scale.
    let max = inside.iter().copied().fold(0.0f32, f32::max);
    let eps = median.max(1e-3 * max).max(1e-6);
    signal_with_eps(v, mask, w, h, eps)
}

/// [`signal`] with a given ε.
pub fn signal_with_eps(v: &[f32], mask: &[bool], w: usize, h: usize, eps: f32) -> Vec<f32> {
    let l: Vec<f32> = v
        .iter()
        .zip(mask)
        .map(|(x, m)| if *m { (eps + x.max(0.0)).ln() } else { 0.0 })
        .collect();
    let m: Vec<f32> = mask.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect();
    let bl = gauss_blur(&l, w, h, HIGH_PASS_SIGMA_PX);
    let bm = gauss_blur(&m, w, h, HIGH_PASS_SIGMA_PX);
    l.iter()
        .zip(&bl)
        .zip(&bm)
        .zip(mask)
        .map(
            |(((x, b), n), keep)| {
                if *keep && *n > 1e-6 { x - b / n } else { 0.0 }
            },
        )
        .collect()
}

/// Mask saturated connected areas larger than 0.3 % of the image (dilated
/// by one pixel): a city core is a few saturated pixels, a lightning flash
/// or a lit module is a large blob.
fn mask_saturated_areas(v: &[f32], w: usize, h: usize, mask: &mut [bool]) {
    let sat = 0.92f32;
    let min_area = ((w * h) as f64 * 0.003).ceil() as usize;
    let mut label = vec![false; w * h];
    let mut seen = vec![false; w * h];
    let mut stack = Vec::new();
    let mut blob = Vec::new();
    for start in 0..w * h {
        if seen[start] || v[start] < sat {
            continue;
        }
        blob.clear();
        stack.push(start);
        seen[start] = true;
        while let Some(p) = stack.pop() {
            blob.push(p);
            let (x, y) = (p % w, p / w);
            let mut push = |q: usize| {
                if !seen[q] && v[q] >= sat {
                    seen[q] = true;
                    stack.push(q);
                }
            };
            if x > 0 {
                push(p - 1);
            }
            if x + 1 < w {
                push(p + 1);
            }
            if y > 0 {
                push(p - w);
            }
            if y + 1 < h {
                push(p + w);
            }
        }
        if blob.len() >= min_area {
            for &p in &blob {
                label[p] = true;
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            if !label[y * w + x] {
                continue;
            }
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                    if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                        mask[yy as usize * w + xx as usize] = false;
                    }
                }
            }
        }
    }
}

/// Light sources: 3×3 local maxima of G(σ = 1) − G(σ = 3) of the linear
/// luminance that stand 6 robust noise levels (MAD) above zero, and above 2 %
/// of the image's bright end, inside the mask.
pub fn count_light_sources(v: &[f32], mask: &[bool], w: usize, h: usize) -> usize {
    if w < 3 || h < 3 {
        return 0;
    }
    let g1 = gauss_blur(v, w, h, 1.0);
    let g3 = gauss_blur(v, w, h, 3.0);
    let r: Vec<f32> = g1.iter().zip(&g3).map(|(a, b)| a - b).collect();
    let mut absr: Vec<f32> = r
        .iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|(x, _)| x.abs())
        .collect();
    if absr.is_empty() {
        return 0;
    }
    let mid = absr.len() / 2;
    let mad = *absr.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    let mut bright: Vec<f32> = v
        .iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|(x, _)| *x)
        .collect();
    let k = ((bright.len() as f64) * 0.999) as usize;
    let k = k.min(bright.len() - 1);
    let p999 = *bright.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1;
    let thr = (6.0 * 1.4826 * mad).max(0.02 * p999).max(2e-3);
    let mut n = 0;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            let c = r[i];
            if !mask[i] || c <= thr {
                continue;
            }
            let mut peak = true;
            'nb: for dy in [-1i64, 0, 1] {
                for dx in [-1i64, 0, 1] {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let j = (y as i64 + dy) as usize * w + (x as i64 + dx) as usize;
                    // Ties go to the first in scan order.
                    if r[j] > c || (r[j] == c && j < i) {
                        peak = false;
                        break 'nb;
                    }
                }
            }
            if peak {
                n += 1;
            }
        }
    }
    n
}

/// Separable Gaussian blur with mirrored borders (σ in pixels, radius ⌈3σ⌉).
pub fn gauss_blur(v: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as usize;
    let kern: Vec<f32> = {
        let k: Vec<f64> = (0..=2 * r)
            .map(|i| {
                let x = i as f64 - r as f64;
                (-0.5 * x * x / (sigma * sigma)).exp()
            })
            .collect();
        let s: f64 = k.iter().sum();
        k.iter().map(|x| (x / s) as f32).collect()
    };
    let mirror = |i: i64, n: usize| -> usize {
        let n = n as i64;
        let mut i = i;
        // Reflect about the pixel edges (d c b a | a b c d | d c b a),
        // repeatedly for kernels wider than the image.
        loop {
            if i < 0 {
                i = -i - 1;
            } else if i >= n {
                i = 2 * n - i - 1;
            } else {
                return i as usize;
            }
        }
    };
    let mut tmp = vec![0.0f32; w * h];
    for y in 0..h {
        let row = &v[y * w..(y + 1) * w];
        for x in 0..w {
            let mut acc = 0.0f32;
            for (t, kv) in kern.iter().enumerate() {
                acc += kv * row[mirror(x as i64 + t as i64 - r as i64, w)];
            }
            tmp[y * w + x] = acc;
        }
    }
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0f32;
            for (t, kv) in kern.iter().enumerate() {
                acc += kv * tmp[mirror(y as i64 + t as i64 - r as i64, h) * w + x];
            }
            out[y * w + x] = acc;
        }
    }
    out
}

/// Area-average `src` (w0 × h0) down to w1 × h1 (w1 ≤ w0, h1 ≤ h0), exact
/// fractional coverage, separable.
pub fn area_downsample(src: &[f32], w0: usize, h0: usize, w1: usize, h1: usize) -> Vec<f32> {
    let weights = |n0: usize, n1: usize| -> Vec<Vec<(usize, f32)>> {
        let r = n0 as f64 / n1 as f64;
        (0..n1)
            .map(|i| {
                let (a, b) = (i as f64 * r, (i + 1) as f64 * r);
                let mut v = Vec::new();
                let mut p = a.floor() as usize;
                while (p as f64) < b && p < n0 {
                    let lo = a.max(p as f64);
                    let hi = b.min(p as f64 + 1.0);
                    if hi > lo {
                        v.push((p, ((hi - lo) / r) as f32));
                    }
                    p += 1;
                }
                v
            })
            .collect()
    };
    let wx = weights(w0, w1);
    let wy = weights(h0, h1);
    let mut tmp = vec![0.0f32; w1 * h0];
    for y in 0..h0 {
        let row = &src[y * w0..(y + 1) * w0];
        for (x, ws) in wx.iter().enumerate() {
            tmp[y * w1 + x] = ws.iter().map(|&(p, c)| c * row[p]).sum();
        }
    }
    let mut out = vec![0.0f32; w1 * h1];
    for (y, ws) in wy.iter().enumerate() {
        for x in 0..w1 {
            out[y * w1 + x] = ws.iter().map(|&(p, c)| c * tmp[p * w1 + x]).sum();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_downsample_keeps_the_mean_and_averages_blocks() {
        let (w0, h0) = (9, 6);
        let src: Vec<f32> = (0..w0 * h0).map(|i| (i % 7) as f32).collect();
        let out = area_downsample(&src, w0, h0, 3, 2);
        let m0: f32 = src.iter().sum::<f32>() / src.len() as f32;
        let m1: f32 = out.iter().sum::<f32>() / out.len() as f32;
        assert!((m0 - m1).abs() < 1e-5);
        // Block (0, 0) = mean of the 3×3 top-left block.
        let b: f32 = (0..3)
            .flat_map(|y| (0..3).map(move |x| (y * w0 + x) % 7))
            .map(|v| v as f32)
            .sum::<f32>()
            / 9.0;
        assert!((out[0] - b).abs() < 1e-5);
    }

    #[test]
    fn blur_preserves_constants_and_spreads_a_spike() {
        let (w, h) = (20, 15);
        let c = vec![2.5f32; w * h];
        assert!(
            gauss_blur(&c, w, h, 2.0)
                .iter()
                .all(|v| (v - 2.5).abs() < 1e-5)
        );
        let mut s = vec![0.0f32; w * h];
        s[7 * w + 10] = 1.0;
        let b = gauss_blur(&s, w, h, 1.0);
        let total: f32 = b.iter().sum();
        assert!((total - 1.0).abs() < 1e-4);
        assert!(b[7 * w + 10] > b[7 * w + 11] && b[7 * w + 11] > b[7 * w + 12]);
    }

    #[test]
    fn light_sources_are_counted_and_noise_is_not() {
        let (w, h) = (64, 48);
        let mut v = vec![0.01f32; w * h];
        // Deterministic noise of ±0.002.
        for (i, x) in v.iter_mut().enumerate() {
            *x += 0.002 * (((i * 7919) % 101) as f32 / 50.0 - 1.0);
        }
        let spots = [(10, 10), (30, 12), (50, 30), (20, 40), (40, 20)];
        for &(x, y) in &spots {
            v[y * w + x] += 0.5;
        }
        let mask = vec![true; w * h];
        assert_eq!(count_light_sources(&v, &mask, w, h), spots.len());
        let black = vec![0.0f32; w * h];
        assert_eq!(count_light_sources(&black, &mask, w, h), 0);
    }

    #[test]
    fn large_saturated_blobs_are_masked_small_ones_kept() {
        let (w, h) = (100, 60);
        let mut v = vec![0.0f32; w * h];
        for y in 10..30 {
            for x in 10..40 {
                v[y * w + x] = 1.0; // 600 px: a flash
            }
        }
        v[50 * w + 80] = 1.0; // a city core
        let mut mask = vec![true; w * h];
        mask_saturated_areas(&v, w, h, &mut mask);
        assert!(!mask[20 * w + 20] && !mask[9 * w + 20], "flash and its rim");
        assert!(mask[50 * w + 80]);
        assert!(mask[5 * w + 5]);
    }
}
