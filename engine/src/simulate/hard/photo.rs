//! From the light before the lens ([`super::shade::Layers`]) to an 8-bit
//! photograph: motion blur of the ground during the exposure, ISS structure
//! in front of the lens, vignetting, lens blur with a wide halo (bloom),
//! the gain, shot and read noise, hot pixels, a saturating tone curve and
//! the sRGB encoding. Noise comes from counter-based hashes of the pixel
//! index, so the result does not depend on the thread count.

use rayon::prelude::*;

use super::noise::{Rng, normal_at, unit_at};
use super::sampler::SceneParams;
use super::shade::Layers;

/// A polygon of ISS structure in normalised image coordinates (x right,
/// y down, 0…1 across the frame), with the edges that catch light.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StructurePolygon {
    /// A quad: base corner, along the length to the tip, across, back.
    pub vertices: Vec<[f64; 2]>,
    /// For each edge (vertex k to k + 1), the radiance of its lit rim (0 = dark).
    pub rim: Vec<f64>,
    /// Linear RGB radiance of the face (dim, lit by the Earth and the Moon).
    pub face: [f64; 3],
    /// Solar-array cells: the number of cells along and across the quad,
    /// separated by brighter frame lines (`None`: a plain face).
    pub cells: Option<[u32; 2]>,
}

/// ISS structure entering the frame from `corner` (0 top-left, 1 top-right,
/// 2 bottom-right, 3 bottom-left): one to three quads — a grey truss, a
/// solar array (dark blue cells in a lighter frame) or a gold-blanketed
/// module, the first always one of the last two — reaching 15–60 % into
/// the frame.
pub fn structure_polygons(seed: u64, corner: u8, aspect: f64) -> Vec<StructurePolygon> {
    let mut r = Rng::new(seed);
    let n = r.int(1, 3);
    let (sx, sy) = match corner % 4 {
        0 => (1.0, 1.0),
        1 => (-1.0, 1.0),
        2 => (-1.0, -1.0),
        _ => (1.0, -1.0),
    };
    let (ox, oy) = (
        if sx > 0.0 { 0.0 } else { 1.0 },
        if sy > 0.0 { 0.0 } else { 1.0 },
    );
    (0..n)
        .map(|k| {
            // The first piece is a large one (an array or a module).
            let kind = if k == 0 { r.int(1, 2) } else { r.int(0, 2) };
            // A quad from outside the corner towards the inside, at an angle
            // between the two frame edges.
            let angle = r.range(0.1, 1.45);
            // How far it reaches into the frame, and its width.
            let (inward, width) = match kind {
                0 => (r.range(0.25, 0.55), r.range(0.03, 0.08)),
                1 => (r.range(0.3, 0.6), r.range(0.12, 0.28)),
                _ => (r.range(0.15, 0.35), r.range(0.08, 0.18)),
            };
            let start = r.range(-0.2, 0.0);
            let reach = inward - start;
            let (dx, dy) = (angle.cos(), angle.sin() * aspect);
            let norm = dx.hypot(dy);
            let (dx, dy) = (dx / norm, dy / norm);
            let (nx, ny) = (-dy, dx);
            // It enters through one of the two frame edges at the corner,
            // up to 30 % of the frame away from it.
            let e = r.range(0.0, 0.3);
            let (ex, ey) = if r.chance(0.5) { (e, 0.0) } else { (0.0, e) };
            let base = [ox + sx * (ex + start * dx), oy + sy * (ey + start * dy)];
            let tip = [base[0] + sx * reach * dx, base[1] + sy * reach * dy];
            let half = 0.5 * width;
            let taper = if kind == 1 { 1.0 } else { r.range(0.6, 1.0) };
            let vertices = vec![
                [base[0] + sx * half * nx, base[1] + sy * half * ny],
                [
                    tip[0] + sx * half * taper * nx,
                    tip[1] + sy * half * taper * ny,
                ],
                [
                    tip[0] - sx * half * taper * nx,
                    tip[1] - sy * half * taper * ny,
                ],
                [base[0] - sx * half * nx, base[1] - sy * half * ny],
            ];
            let rim = (0..4)
                .map(|_| {
                    if r.chance(0.5) {
                        r.range(0.08, 0.6)
                    } else {
                        0.0
                    }
                })
                .collect();
            let level = r.range(0.004, 0.03);
            let (face, cells) = match kind {
                0 => ([level, level, 1.05 * level], None),
                1 => (
                    [0.45 * level, 0.55 * level, 0.9 * level],
                    Some([r.int(6, 16) as u32, r.int(2, 5) as u32]),
                ),
                _ => ([1.6 * level, 1.15 * level, 0.55 * level], None),
            };
            StructurePolygon {
                vertices,
                rim,
                face,
                cells,
            }
        })
        .collect()
}

/// Whether (x, y) is inside the polygon (even–odd rule).
fn inside(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut c = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a[1] > y) != (b[1] > y) && x < (b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0] {
            c = !c;
        }
    }
    c
}

/// Distance from (x, y) to the segment a–b.
fn segment_distance(a: [f64; 2], b: [f64; 2], x: f64, y: f64) -> f64 {
    let (vx, vy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = vx * vx + vy * vy;
    let t = if l2 > 0.0 {
        (((x - a[0]) * vx + (y - a[1]) * vy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (x - a[0] - t * vx).hypot(y - a[1] - t * vy)
}

/// Coverage (0…1, 4×4 samples per pixel) and premultiplied linear-RGB
/// radiance of the structure, at the image's pixel size; rims and
/// solar-array frame lines are 1.5 px wide.
fn rasterise(polys: &[StructurePolygon], w: usize, h: usize) -> (Vec<f32>, [Vec<f32>; 3]) {
    let mut alpha = vec![0f32; w * h];
    let mut light = [vec![0f32; w * h], vec![0f32; w * h], vec![0f32; w * h]];
    let (wf, hf) = (w as f64, h as f64);
    for p in polys {
        let px: Vec<[f64; 2]> = p.vertices.iter().map(|v| [v[0] * wf, v[1] * hf]).collect();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for v in &px {
            x0 = x0.min(v[0]);
            y0 = y0.min(v[1]);
            x1 = x1.max(v[0]);
            y1 = y1.max(v[1]);
        }
        let (c0, c1) = ((x0.floor().max(0.0)) as usize, (x1.ceil().min(wf)) as usize);
        let (r0, r1) = ((y0.floor().max(0.0)) as usize, (y1.ceil().min(hf)) as usize);
        // Local axes of the quad for the cells: along (0 → 1), across (0 → 3).
        let along = [px[1][0] - px[0][0], px[1][1] - px[0][1]];
        let across = [px[3][0] - px[0][0], px[3][1] - px[0][1]];
        let la2 = (along[0] * along[0] + along[1] * along[1]).max(1e-9);
        let lc2 = (across[0] * across[0] + across[1] * across[1]).max(1e-9);
        let cell_line = |x: f64, y: f64| -> bool {
            let Some([na, nc]) = p.cells else {
                return false;
            };
            let (dx, dy) = (x - px[0][0], y - px[0][1]);
            let u = (dx * along[0] + dy * along[1]) / la2 * na as f64;
            let v = (dx * across[0] + dy * across[1]) / lc2 * nc as f64;
            let (du, dv) = (u - u.round(), v - v.round());
            // Lines 1.5 px wide: the cell sizes in pixels.
            let (cu, cv) = (la2.sqrt() / na as f64, lc2.sqrt() / nc as f64);
            du.abs() * cu < 0.75 || dv.abs() * cv < 0.75
        };
        for row in r0..r1 {
            for col in c0..c1 {
                let mut cover = 0u32;
                let mut rim = 0f64;
                let mut lines = 0u32;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let (x, y) = (
                            col as f64 + (sx as f64 + 0.5) / 4.0,
                            row as f64 + (sy as f64 + 0.5) / 4.0,
                        );
                        if inside(&px, x, y) {
                            cover += 1;
                            lines += cell_line(x, y) as u32;
                            for (k, &rv) in p.rim.iter().enumerate() {
                                if rv > 0.0
                                    && segment_distance(px[k], px[(k + 1) % px.len()], x, y) < 1.5
                                {
                                    rim = rim.max(rv);
                                }
                            }
                        }
                    }
                }
                if cover == 0 {
                    continue;
                }
                let a = cover as f32 / 16.0;
                // A gentle gradient across the frame makes the face less flat;
                // frame lines of an array are three times the cells' light.
                let shade =
                    (0.7 + 0.6 * (col as f64 / wf)) * (1.0 + 2.0 * lines as f64 / cover as f64);
                let i = row * w + col;
                let prev = alpha[i];
                alpha[i] = prev + a * (1.0 - prev);
                for c in 0..3 {
                    let v = (p.face[c] * shade).max(rim);
                    light[c][i] = light[c][i] * (1.0 - a) + a * v as f32;
                }
            }
        }
    }
    (alpha, light)
}

/// Separable Gaussian blur of a plane (kernel to 3σ, edges clamped).
pub fn gaussian_blur(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 || w == 0 || h == 0 {
        return src.to_vec();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-((i * i) as f64) / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    let mut tmp = vec![0f32; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        let row = &src[y * w..(y + 1) * w];
        for (x, o) in out.iter_mut().enumerate() {
            *o = k
                .iter()
                .enumerate()
                .map(|(j, kv)| kv * row[clamp(x as isize + j as isize - r, w)])
                .sum();
        }
    });
    let mut out = vec![0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, o)| {
        for (j, kv) in k.iter().enumerate() {
            let sr = &tmp[clamp(y as isize + j as isize - r, h) * w..][..w];
            for (v, s) in o.iter_mut().zip(sr) {
                *v += kv * s;
            }
        }
    });
    out
}

/// Three passes of a box blur of radius `r` (≈ a Gaussian of σ ≈ r·√((2r+1)²−1)/√12·…):
/// a cheap wide halo.
fn box_blur3(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let mut a = src.to_vec();
    for _ in 0..3 {
        a = box_rows(&a, w, h, r);
        a = transpose(&box_rows(&transpose(&a, w, h), h, w, r), h, w);
    }
    a
}

fn box_rows(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let mut out = vec![0f32; w * h];
    let n = (2 * r + 1) as f32;
    out.par_chunks_mut(w).enumerate().for_each(|(y, o)| {
        let row = &src[y * w..(y + 1) * w];
        let at = |i: isize| row[i.clamp(0, w as isize - 1) as usize];
        let mut acc: f32 = (-(r as isize)..=r as isize).map(at).sum();
        for (x, v) in o.iter_mut().enumerate() {
            *v = acc / n;
            let x = x as isize;
            acc += at(x + r as isize + 1) - at(x - r as isize);
        }
    });
    out
}

fn transpose(src: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut out = vec![0f32; w * h];
    out.par_chunks_mut(h).enumerate().for_each(|(x, col)| {
        for (y, v) in col.iter_mut().enumerate() {
            *v = src[y * w + x];
        }
    });
    out
}

/// 4×4 box averages of a plane (the last block of an odd size is partial).
fn shrink4(src: &[f32], w: usize, h: usize) -> (Vec<f32>, usize, usize) {
    let (sw, sh) = (w.div_ceil(4), h.div_ceil(4));
    let mut out = vec![0f32; sw * sh];
    out.par_chunks_mut(sw).enumerate().for_each(|(j, row)| {
        for (i, o) in row.iter_mut().enumerate() {
            let (mut s, mut n) = (0f32, 0u32);
            for y in 4 * j..(4 * j + 4).min(h) {
                for x in 4 * i..(4 * i + 4).min(w) {
                    s += src[y * w + x];
                    n += 1;
                }
            }
            *o = s / n.max(1) as f32;
        }
    });
    (out, sw, sh)
}

/// Bilinear value of a plane at continuous coordinates (centres +0.5),
/// edges repeated.
#[inline]
fn bilinear_clamped(p: &[f32], w: usize, h: usize, x: f64, y: f64) -> f32 {
    let x = (x - 0.5).clamp(0.0, (w - 1) as f64);
    let y = (y - 0.5).clamp(0.0, (h - 1) as f64);
    let (i0, j0) = (x as usize, y as usize);
    let (i1, j1) = ((i0 + 1).min(w - 1), (j0 + 1).min(h - 1));
    let (fx, fy) = ((x - i0 as f64) as f32, (y - j0 as f64) as f32);
    let top = p[j0 * w + i0] + fx * (p[j0 * w + i1] - p[j0 * w + i0]);
    let bot = p[j1 * w + i0] + fx * (p[j1 * w + i1] - p[j1 * w + i0]);
    top + fy * (bot - top)
}

/// sRGB encoding of [0, 1] by a 4097-entry table with linear interpolation
/// (within 2e-4 of [`crate::render::srgb_encode`] above the toe).
struct SrgbTable(Vec<f32>);

impl SrgbTable {
    fn new() -> SrgbTable {
        SrgbTable(
            (0..=4096)
                .map(|i| crate::render::srgb_encode(i as f32 / 4096.0))
                .collect(),
        )
    }
    #[inline]
    fn encode(&self, x: f32) -> f32 {
        let t = x.clamp(0.0, 1.0) * 4096.0;
        let i = (t as usize).min(4095);
        let f = t - i as f32;
        self.0[i] + f * (self.0[i + 1] - self.0[i])
    }
}

/// Bilinear value of a plane at continuous coordinates (centres +0.5), 0
/// outside.
#[inline]
fn bilinear(p: &[f32], w: usize, h: usize, x: f64, y: f64) -> f32 {
    let (x, y) = (x - 0.5, y - 0.5);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
    let at = |i: f64, j: f64| -> f32 {
        if i < 0.0 || j < 0.0 || i >= w as f64 || j >= h as f64 {
            0.0
        } else {
            p[j as usize * w + i as usize]
        }
    };
    let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1.0, y0) * fx;
    let bot = at(x0, y0 + 1.0) * (1.0 - fx) + at(x0 + 1.0, y0 + 1.0) * fx;
    top * (1.0 - fy) + bot * fy
}

/// Average of a plane over a straight smear of `motion_px` (dx, dy) centred
/// on each pixel: the ground moving during the exposure.
fn motion_blur(p: &[f32], w: usize, h: usize, motion_px: (f64, f64)) -> Vec<f32> {
    let len = motion_px.0.hypot(motion_px.1);
    if len < 0.3 {
        return p.to_vec();
    }
    let taps = (2.0 * len).ceil() as usize + 1;
    let mut out = vec![0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, o)| {
        for (x, v) in o.iter_mut().enumerate() {
            let mut s = 0f32;
            for k in 0..taps {
                let f = k as f64 / (taps - 1) as f64 - 0.5;
                s += bilinear(
                    p,
                    w,
                    h,
                    x as f64 + 0.5 + f * motion_px.0,
                    y as f64 + 0.5 + f * motion_px.1,
                );
            }
            *v = s / taps as f32;
        }
    });
    out
}

/// Everything the development of a frame needs besides the layers.
pub struct Develop<'a> {
    pub params: &'a SceneParams,
    /// Smear of the ground over the exposure, pixels.
    pub motion_px: (f64, f64),
    pub structure: &'a [StructurePolygon],
    /// Seed of this frame's noise; hot pixels use the scene's seed.
    pub frame_seed: u64,
    /// Normalised radius of each pixel from the principal point is
    /// `hypot(x − cx, y − cy) / focal_px`.
    pub principal_px: (f64, f64),
    pub focal_px: f64,
}

/// Develop the layers into an 8-bit sRGB photograph.
pub fn develop(layers: &Layers, d: &Develop<'_>) -> image::RgbImage {
    let (w, h) = (layers.width, layers.height);
    let p = d.params;
    let (alpha, light) = if d.structure.is_empty() {
        (Vec::new(), [Vec::new(), Vec::new(), Vec::new()])
    } else {
        let (a, l) = rasterise(d.structure, w, h);
        // The structure is close to the lens: out of focus.
        let sigma = 0.8 + 0.0015 * w as f64;
        let [l0, l1, l2] = l;
        (
            gaussian_blur(&a, w, h, sigma),
            [
                gaussian_blur(&l0, w, h, sigma),
                gaussian_blur(&l1, w, h, sigma),
                gaussian_blur(&l2, w, h, sigma),
            ],
        )
    };
    let halo_r = ((0.004 * w as f64).round() as usize).max(2);
    let planes: Vec<Vec<f32>> = (0..3)
        .map(|c| {
            let ground = motion_blur(&layers.ground[c], w, h, d.motion_px);
            let mut v: Vec<f32> = ground
                .iter()
                .zip(&layers.sky[c])
                .map(|(g, s)| g + s)
                .collect();
            if !alpha.is_empty() {
                for ((v, a), l) in v.iter_mut().zip(&alpha).zip(&light[c]) {
                    *v = *v * (1.0 - a) + l;
                }
            }
            // Vignetting: cos⁴ of the field angle, blended by its depth.
            v.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
                for (x, val) in row.iter_mut().enumerate() {
                    let rx = (x as f64 + 0.5 - d.principal_px.0) / d.focal_px;
                    let ry = (y as f64 + 0.5 - d.principal_px.1) / d.focal_px;
                    let c2 = 1.0 / (1.0 + rx * rx + ry * ry);
                    *val *= (1.0 - p.vignetting + p.vignetting * c2 * c2) as f32;
                }
            });
            let sharp = gaussian_blur(&v, w, h, p.blur_sigma_px);
            // The halo is smooth: computed on a 4× smaller image.
            let (small, sw, sh) = shrink4(&sharp, w, h);
            let halo = box_blur3(&small, sw, sh, halo_r.div_ceil(4));
            let b = p.bloom as f32;
            let mut out = sharp;
            out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
                let sy = (y as f64 + 0.5) / 4.0;
                for (x, v) in row.iter_mut().enumerate() {
                    let hv = bilinear_clamped(&halo, sw, sh, (x as f64 + 0.5) / 4.0, sy);
                    *v = (1.0 - b) * *v + b * hv;
                }
            });
            out
        })
        .collect();
    let gain = p.gain as f32;
    let mut hot = Rng::new(p.seed ^ 0x4807);
    let hot_pixels: Vec<(usize, f32)> = (0..p.hot_pixels)
        .map(|_| {
            (
                hot.int(0, (w * h - 1) as u64) as usize,
                hot.range(0.05, 0.8) as f32,
            )
        })
        .collect();
    let seed = d.frame_seed;
    let srgb = SrgbTable::new();
    let mut img = image::RgbImage::new(w as u32, h as u32);
    img.as_mut()
        .par_chunks_mut(3 * w)
        .enumerate()
        .for_each(|(y, row)| {
            for x in 0..w {
                let i = y * w + x;
                // A luminance component common to the channels and a chroma part.
                let common = normal_at(seed, (3 * w * h + i) as u64);
                for c in 0..3 {
                    let s = (planes[c][i] * gain).max(0.0);
                    let sd = (p.read_noise as f32).hypot((p.shot_noise as f32 * s).sqrt());
                    let n = normal_at(seed, (3 * i + c) as u64);
                    let v = s + sd * (0.75 * n + 0.66 * common);
                    // Saturating tone curve, then the sRGB encoding with a
                    // sub-code dither.
                    let tone = 1.0 - (-v.max(0.0)).exp();
                    let code =
                        srgb.encode(tone) * 255.0 + unit_at(seed ^ 0xD1, (3 * i + c) as u64) as f32;
                    row[3 * x + c] = code.clamp(0.0, 255.0) as u8;
                }
            }
        });
    for (i, v) in hot_pixels {
        let px = img.get_pixel_mut((i % w) as u32, (i / w) as u32);
        for c in 0..3 {
            let add = (crate::render::srgb_encode(v) * 255.0) as u16;
            px.0[c] = (px.0[c] as u16 + add).min(255) as u8;
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blurs_keep_the_total_and_spread_as_asked() {
        let (w, h) = (41, 41);
        let mut v = vec![0f32; w * h];
        v[20 * w + 20] = 1.0;
        let g = gaussian_blur(&v, w, h, 2.0);
        assert!((g.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        let var: f32 = (0..w * h)
            .map(|i| g[i] * ((i % w) as f32 - 20.0).powi(2))
            .sum();
        assert!((var - 4.0).abs() < 0.05, "{var}");
        let b = box_blur3(&v, w, h, 2);
        assert!((b.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        assert!(b[20 * w + 20] < 0.1 && b[20 * w + 20] == b.iter().cloned().fold(0.0, f32::max));
        // A smear of 6 px along x: the spot becomes a line of that length.
        let m = motion_blur(&v, w, h, (6.0, 0.0));
        assert!((m.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        assert!(m[20 * w + 17] > 0.0 && m[20 * w + 23] > 0.0 && m[20 * w + 25] == 0.0);
        assert!(m[19 * w + 20] == 0.0);
    }

    #[test]
    fn structure_enters_from_its_corner() {
        let mut total = 0.0;
        for seed in 0..40u64 {
            let corner = (seed % 4) as u8;
            let polys = structure_polygons(seed, corner, 1.5);
            let (a, _) = rasterise(&polys, 150, 100);
            let covered = a.iter().filter(|&&v| v > 0.5).count();
            assert!(
                covered > 20 && covered < 150 * 100 / 2,
                "seed {seed}, corner {corner}: {covered}"
            );
            total += covered as f64 / (150.0 * 100.0);
            // Most of the structure lies in the corner's quadrant.
            let (qx, qy) = ([0, 1, 1, 0][corner as usize], [0, 0, 1, 1][corner as usize]);
            let in_q = (0..150 * 100)
                .filter(|&i| a[i] > 0.5 && (i % 150) / 75 == qx && (i / 150) / 50 == qy)
                .count();
            assert!(in_q * 2 > covered, "seed {seed}: {in_q} of {covered}");
        }
        let mean = total / 40.0;
        assert!(mean > 0.03 && mean < 0.25, "mean cover {mean}");
    }
}
