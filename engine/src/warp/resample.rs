//! Rasterising the mesh over the output grid and resampling the source.
//!
//! Every output pixel centre `(i + 0.5, j + 0.5)` lies in exactly one mesh
//! triangle (shared edges are assigned by a half-open rule computed
//! identically on both sides, so there are neither gaps nor double writes);
//! inside a triangle the source position is the triangle's affine map,
//! advanced incrementally along each row. A pixel is valid when its source
//! position `(sx, sy)` falls inside the source image, `0 ≤ sx < width` and
//! `0 ≤ sy < height` (pixel-corner convention, as GDAL); invalid pixels get
//! alpha 0 (RGB 0) or NaN.
//!
//! Resampling: nearest (the pixel containing the position), bilinear
//! between the four nearest pixel centres, cubic (Keys' convolution with
//! a = −0.5, as GDAL's "cubic", 4×4 pixels) or Lanczos (a = 3, 6×6 pixels,
//! weights normalised to sum 1, as GDAL's "lanczos"), the image edge
//! replicated beyond the border. 8-bit results are clamped to [0, 255] and
//! rounded to nearest.
//! The bilinear kernel is always 2×2: unlike gdalwarp, which widens it to
//! antialias where output pixels are larger than source pixels (scale
//! < 0.95), so the two differ there by that extra blur (tested side by side
//! at twice the photo's resolution, where both use the 2×2 kernel).

use super::mesh::Mesh;
use crate::{Error, Result};
use rayon::prelude::*;

/// How source pixels are interpolated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Resampling {
    Nearest,
    #[default]
    Bilinear,
    /// Keys' cubic convolution, a = −0.5 (Catmull–Rom), 4×4 pixels.
    Cubic,
    /// Lanczos windowed sinc, a = 3, 6×6 pixels.
    Lanczos,
}

impl Resampling {
    /// The names accepted by [`Resampling::parse`], GDAL's spelling.
    pub const NAMES: [&'static str; 4] = ["nearest", "bilinear", "cubic", "lanczos"];

    /// The kernel of a GDAL-style name ("nearest" or "near", "bilinear",
    /// "cubic", "lanczos"), case-insensitive.
    pub fn parse(name: &str) -> Option<Resampling> {
        match name.trim().to_ascii_lowercase().as_str() {
            "nearest" | "near" => Some(Resampling::Nearest),
            "bilinear" => Some(Resampling::Bilinear),
            "cubic" => Some(Resampling::Cubic),
            "lanczos" => Some(Resampling::Lanczos),
            _ => None,
        }
    }

    /// GDAL's name of the kernel.
    pub fn name(self) -> &'static str {
        match self {
            Resampling::Nearest => "nearest",
            Resampling::Bilinear => "bilinear",
            Resampling::Cubic => "cubic",
            Resampling::Lanczos => "lanczos",
        }
    }

    /// Half the kernel's width in pixels for the convolution kernels.
    fn half_taps(self) -> usize {
        match self {
            Resampling::Lanczos => 3,
            _ => 2,
        }
    }
}

/// Most taps per axis of a convolution kernel (Lanczos 3).
const MAX_TAPS: usize = 6;

/// Weight of the convolution kernel at distance `d` (pixels).
#[inline]
fn kernel_weight(r: Resampling, d: f64) -> f64 {
    let x = d.abs();
    match r {
        Resampling::Lanczos => {
            if x < 1e-12 {
                1.0
            } else if x < 3.0 {
                let px = std::f64::consts::PI * x;
                3.0 * px.sin() * (px / 3.0).sin() / (px * px)
            } else {
                0.0
            }
        }
        _ => {
            // Keys (1981), a = −0.5.
            let a = -0.5;
            if x < 1.0 {
                ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
            } else if x < 2.0 {
                ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a
            } else {
                0.0
            }
        }
    }
}

/// Source indices (edge replicated) and normalised weights of the
/// convolution kernel `r` at continuous position `s ∈ [0, n)`; the first
/// `2·half_taps` entries are used.
#[inline]
fn kernel_axis(s: f64, n: usize, r: Resampling) -> ([usize; MAX_TAPS], [f32; MAX_TAPS]) {
    let half = r.half_taps() as isize;
    // Position in pixel-centre coordinates; taps at i − half + 1 ..= i + half.
    let c = s - 0.5;
    let i = c.floor() as isize;
    let t = c - i as f64;
    let mut idx = [0usize; MAX_TAPS];
    let mut w = [0f64; MAX_TAPS];
    let mut sum = 0.0;
    for k in 0..(2 * half) as usize {
        let off = k as isize - half + 1;
        idx[k] = (i + off).clamp(0, n as isize - 1) as usize;
        w[k] = kernel_weight(r, t - off as f64);
        sum += w[k];
    }
    (idx, w.map(|v| (v / sum) as f32))
}

/// Rows per band of the parallel rasteriser.
const BAND_ROWS: usize = 16;

/// One triangle ready for scan conversion.
#[derive(Clone, Copy, Debug)]
struct RasterTri {
    /// Vertices sorted by (y, x): top, middle, bottom.
    p: [[f64; 2]; 3],
    /// Source position `(a₀x + a₁y + a₂, a₃x + a₄y + a₅)` at output `(x, y)`.
    a: [f64; 6],
    /// Output rows `j0..j1` whose centres the triangle spans.
    j0: usize,
    j1: usize,
}

fn raster_triangles(mesh: &Mesh) -> Vec<RasterTri> {
    let h = mesh.height as usize;
    mesh.triangles
        .iter()
        .filter_map(|t| {
            let mut p = t.map(|i| mesh.vertices[i as usize]);
            let mut v = t.map(|i| mesh.values[i as usize]);
            // Sort the vertices (and values) by (y, x).
            let mut order = [0usize, 1, 2];
            order.sort_by(|&a, &b| {
                (p[a][1], p[a][0])
                    .partial_cmp(&(p[b][1], p[b][0]))
                    .unwrap_or(std::cmp::Ordering::Equal)
            });
            p = order.map(|i| p[i]);
            v = order.map(|i| v[i]);
            let (e1, e2) = (
                [p[1][0] - p[0][0], p[1][1] - p[0][1]],
                [p[2][0] - p[0][0], p[2][1] - p[0][1]],
            );
            let det = e1[0] * e2[1] - e2[0] * e1[1];
            if det.abs() < 1e-12 {
                return None;
            }
            // Gradient of each source coordinate from the two edge differences.
            let grad = |f0: f64, f1: f64, f2: f64| {
                let (d1, d2) = (f1 - f0, f2 - f0);
                let gx = (d1 * e2[1] - d2 * e1[1]) / det;
                let gy = (d2 * e1[0] - d1 * e2[0]) / det;
                (gx, gy, f0 - gx * p[0][0] - gy * p[0][1])
            };
            let (ax, bx, cx) = grad(v[0][0], v[1][0], v[2][0]);
            let (ay, by, cy) = grad(v[0][1], v[1][1], v[2][1]);
            let j0 = ((p[0][1] - 0.5).ceil().max(0.0) as usize).min(h);
            let j1 = ((p[2][1] - 0.5).ceil().max(0.0) as usize).min(h);
            (j1 > j0).then_some(RasterTri {
                p,
                a: [ax, bx, cx, ay, by, cy],
                j0,
                j1,
            })
        })
        .collect()
}

/// x of the edge `p → q` (p above q) at height `y`. Two triangles sharing
/// the edge evaluate exactly this expression with the same operands.
#[inline]
fn edge_x(p: [f64; 2], q: [f64; 2], y: f64) -> f64 {
    p[0] + (y - p[1]) * ((q[0] - p[0]) / (q[1] - p[1]))
}

/// Calls `put(row_chunk, j - row0, i, sx, sy)` for every output pixel
/// `(i, j)` with the source position of its centre. `out` holds the image,
/// `channels` values per pixel, row-major; bands of rows run in parallel.
fn rasterize<T, F>(mesh: &Mesh, out: &mut [T], channels: usize, put: F)
where
    T: Send,
    F: Fn(&mut [T], f64, f64) + Sync,
{
    let (w, h) = (mesh.width as usize, mesh.height as usize);
    let tris = raster_triangles(mesh);
    let nbands = h.div_ceil(BAND_ROWS);
    let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); nbands];
    for (k, t) in tris.iter().enumerate() {
        for b in buckets
            .iter_mut()
            .take((t.j1 - 1) / BAND_ROWS + 1)
            .skip(t.j0 / BAND_ROWS)
        {
            b.push(k as u32);
        }
    }
    let row_len = w * channels;
    out.par_chunks_mut(BAND_ROWS * row_len)
        .zip(buckets.par_iter())
        .enumerate()
        .for_each(|(b, (chunk, list))| {
            let r0 = b * BAND_ROWS;
            let r1 = (r0 + BAND_ROWS).min(h);
            for &k in list {
                let t = &tris[k as usize];
                let [top, mid, bot] = t.p;
                for j in t.j0.max(r0)..t.j1.min(r1) {
                    let yc = j as f64 + 0.5;
                    let xa = edge_x(top, bot, yc);
                    let xb = if yc < mid[1] {
                        edge_x(top, mid, yc)
                    } else {
                        edge_x(mid, bot, yc)
                    };
                    let (xl, xr) = if xa <= xb { (xa, xb) } else { (xb, xa) };
                    let i0 = ((xl - 0.5).ceil().max(0.0) as usize).min(w);
                    let i1 = ((xr - 0.5).ceil().max(0.0) as usize).min(w);
                    if i1 <= i0 {
                        continue;
                    }
                    let x0 = i0 as f64 + 0.5;
                    let mut sx = t.a[0] * x0 + t.a[1] * yc + t.a[2];
                    let mut sy = t.a[3] * x0 + t.a[4] * yc + t.a[5];
                    let row = &mut chunk[(j - r0) * row_len..(j - r0 + 1) * row_len];
                    for px in row[i0 * channels..i1 * channels].chunks_exact_mut(channels) {
                        put(px, sx, sy);
                        sx += t.a[0];
                        sy += t.a[3];
                    }
                }
            }
        });
}

/// Integer neighbours and weights for bilinear sampling at `s ∈ [0, n)`
/// along an axis of `n` pixels: `(i0, i1, f)` with value
/// `(1−f)·v[i0] + f·v[i1]`, the edge pixel repeated in the outer half pixel.
#[inline]
fn bilinear_axis(s: f64, n: usize) -> (usize, usize, f32) {
    // floor(s − 0.5) by truncation of the positive s + 0.5 (f64::floor is a
    // libm call on the baseline x86-64 target).
    let i = (s + 0.5) as isize - 1;
    let f = (s - 0.5 - i as f64) as f32;
    let i0 = i.clamp(0, n as isize - 1) as usize;
    let i1 = (i + 1).clamp(0, n as isize - 1) as usize;
    (i0, i1, f)
}

#[inline]
fn inside(sx: f64, sy: f64, w: usize, h: usize) -> bool {
    sx >= 0.0 && sx < w as f64 && sy >= 0.0 && sy < h as f64
}

/// Resamples an 8-bit image with `C` channels into RGBA output: colour from
/// the first 3 channels, alpha 255 (or the source alpha when `C == 4`)
/// where valid, all zero elsewhere.
fn resample_u8<const C: usize>(
    src: &[u8],
    sw: usize,
    sh: usize,
    mesh: &Mesh,
    resampling: Resampling,
) -> Vec<u8> {
    let mut out = vec![0u8; mesh.width as usize * mesh.height as usize * 4];
    let stride = sw * C;
    match resampling {
        Resampling::Nearest => rasterize(mesh, &mut out, 4, |px, sx, sy| {
            if inside(sx, sy, sw, sh) {
                let o = sy as usize * stride + sx as usize * C;
                px[..3].copy_from_slice(&src[o..o + 3]);
                px[3] = if C == 4 { src[o + 3] } else { 255 };
            }
        }),
        Resampling::Bilinear => rasterize(mesh, &mut out, 4, |px, sx, sy| {
            if inside(sx, sy, sw, sh) {
                let (x0, x1, fx) = bilinear_axis(sx, sw);
                let (y0, y1, fy) = bilinear_axis(sy, sh);
                let (row0, row1) = (&src[y0 * stride..][..stride], &src[y1 * stride..][..stride]);
                let (p00, p01) = (&row0[x0 * C..][..C], &row0[x1 * C..][..C]);
                let (p10, p11) = (&row1[x0 * C..][..C], &row1[x1 * C..][..C]);
                let w00 = (1.0 - fx) * (1.0 - fy);
                let w01 = fx * (1.0 - fy);
                let w10 = (1.0 - fx) * fy;
                let w11 = fx * fy;
                for c in 0..C {
                    let v = w00 * f32::from(p00[c])
                        + w01 * f32::from(p01[c])
                        + w10 * f32::from(p10[c])
                        + w11 * f32::from(p11[c]);
                    // v ∈ [0, 255]: round to nearest.
                    px[c] = (v + 0.5) as u8;
                }
                if C == 3 {
                    px[3] = 255;
                }
            }
        }),
        Resampling::Cubic | Resampling::Lanczos => {
            let taps = 2 * resampling.half_taps();
            rasterize(mesh, &mut out, 4, |px, sx, sy| {
                if inside(sx, sy, sw, sh) {
                    let (xi, xw) = kernel_axis(sx, sw, resampling);
                    let (yi, yw) = kernel_axis(sy, sh, resampling);
                    let mut acc = [0f32; C];
                    for (&y, &wy) in yi[..taps].iter().zip(&yw[..taps]) {
                        let row = &src[y * stride..][..stride];
                        let mut racc = [0f32; C];
                        for (&x, &wx) in xi[..taps].iter().zip(&xw[..taps]) {
                            let p = &row[x * C..][..C];
                            for c in 0..C {
                                racc[c] += wx * f32::from(p[c]);
                            }
                        }
                        for c in 0..C {
                            acc[c] += wy * racc[c];
                        }
                    }
                    for c in 0..C {
                        px[c] = (acc[c].clamp(0.0, 255.0) + 0.5) as u8;
                    }
                    if C == 3 {
                        px[3] = 255;
                    }
                }
            })
        }
    }
    out
}

/// The output of a warp to 8-bit RGBA.
#[derive(Clone, Debug)]
pub struct WarpResult {
    /// Colour and alpha (255 where the source covers the pixel, 0 elsewhere,
    /// or the resampled source alpha).
    pub rgba: image::RgbaImage,
    pub stats: WarpStats,
}

/// The output of a warp of one f32 band.
#[derive(Clone, Debug)]
pub struct WarpF32 {
    pub width: u32,
    pub height: u32,
    /// Row-major values; NaN where the source does not cover the pixel (or
    /// a NaN source value was sampled).
    pub data: Vec<f32>,
    pub stats: WarpStats,
}

/// What a warp did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WarpStats {
    pub mesh: super::mesh::MeshStats,
    /// Output pixels the source covers (for RGBA: with non-zero alpha; for
    /// f32: not NaN).
    pub valid_pixels: usize,
}

/// Resamples an RGB image through `mesh` (whose values are source pixel
/// positions).
pub fn resample_rgb(
    src: &image::RgbImage,
    mesh: &Mesh,
    resampling: Resampling,
) -> Result<WarpResult> {
    let (sw, sh) = (src.width() as usize, src.height() as usize);
    check_source(sw, sh)?;
    let out = resample_u8::<3>(src.as_raw(), sw, sh, mesh, resampling);
    rgba_result(out, mesh)
}

/// Resamples an RGBA image through `mesh`; the source alpha is resampled
/// like the colour and is 0 outside the source.
pub fn resample_rgba(
    src: &image::RgbaImage,
    mesh: &Mesh,
    resampling: Resampling,
) -> Result<WarpResult> {
    let (sw, sh) = (src.width() as usize, src.height() as usize);
    check_source(sw, sh)?;
    let out = resample_u8::<4>(src.as_raw(), sw, sh, mesh, resampling);
    rgba_result(out, mesh)
}

/// Resamples one f32 band (`width × height`, row-major) through `mesh`.
pub fn resample_f32(
    src: &[f32],
    width: u32,
    height: u32,
    mesh: &Mesh,
    resampling: Resampling,
) -> Result<WarpF32> {
    let (sw, sh) = (width as usize, height as usize);
    check_source(sw, sh)?;
    if src.len() != sw * sh {
        return Err(Error::param(
            "source band",
            format!("{} values for a {width}x{height} band", src.len()),
        ));
    }
    let mut out = vec![f32::NAN; mesh.width as usize * mesh.height as usize];
    match resampling {
        Resampling::Nearest => rasterize(mesh, &mut out, 1, |px, sx, sy| {
            if inside(sx, sy, sw, sh) {
                px[0] = src[sy as usize * sw + sx as usize];
            }
        }),
        Resampling::Bilinear => rasterize(mesh, &mut out, 1, |px, sx, sy| {
            if inside(sx, sy, sw, sh) {
                let (x0, x1, fx) = bilinear_axis(sx, sw);
                let (y0, y1, fy) = bilinear_axis(sy, sh);
                let top = (1.0 - fx) * src[y0 * sw + x0] + fx * src[y0 * sw + x1];
                let bot = (1.0 - fx) * src[y1 * sw + x0] + fx * src[y1 * sw + x1];
                px[0] = (1.0 - fy) * top + fy * bot;
            }
        }),
        Resampling::Cubic | Resampling::Lanczos => {
            let taps = 2 * resampling.half_taps();
            rasterize(mesh, &mut out, 1, |px, sx, sy| {
                if inside(sx, sy, sw, sh) {
                    let (xi, xw) = kernel_axis(sx, sw, resampling);
                    let (yi, yw) = kernel_axis(sy, sh, resampling);
                    let mut acc = 0f32;
                    for (&y, &wy) in yi[..taps].iter().zip(&yw[..taps]) {
                        let row = &src[y * sw..][..sw];
                        let r: f32 = xi[..taps]
                            .iter()
                            .zip(&xw[..taps])
                            .map(|(&x, &wx)| wx * row[x])
                            .sum();
                        acc += wy * r;
                    }
                    px[0] = acc;
                }
            })
        }
    }
    let valid_pixels = out.iter().filter(|v| !v.is_nan()).count();
    Ok(WarpF32 {
        width: mesh.width,
        height: mesh.height,
        data: out,
        stats: WarpStats {
            mesh: mesh.stats,
            valid_pixels,
        },
    })
}

/// The source position of every output pixel centre as the mesh
/// interpolates it (NaN-free; positions outside the source included):
/// `(sx, sy)` interleaved, row-major. For diagnostics and tests.
pub fn source_positions(mesh: &Mesh) -> Vec<f64> {
    let mut out = vec![f64::NAN; mesh.width as usize * mesh.height as usize * 2];
    rasterize(mesh, &mut out, 2, |px, sx, sy| {
        px[0] = sx;
        px[1] = sy;
    });
    out
}

fn check_source(w: usize, h: usize) -> Result<()> {
    if w == 0 || h == 0 {
        return Err(Error::param("source image", format!("empty image {w}x{h}")));
    }
    Ok(())
}

fn rgba_result(out: Vec<u8>, mesh: &Mesh) -> Result<WarpResult> {
    let valid_pixels = out.chunks_exact(4).filter(|p| p[3] != 0).count();
    let rgba = image::RgbaImage::from_raw(mesh.width, mesh.height, out)
        .ok_or_else(|| Error::param("output grid", "buffer size does not match the grid"))?;
    Ok(WarpResult {
        rgba,
        stats: WarpStats {
            mesh: mesh.stats,
            valid_pixels,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::super::mesh::{MeshOptions, build_mesh};
    use super::*;

    #[test]
    fn every_pixel_is_written_exactly_once() {
        // A curved map: the mesh is irregular after refinement.
        let map = |x: f64, y: f64| [x + 30.0 * (y / 50.0).sin(), y + 0.002 * x * x];
        let opts = MeshOptions {
            initial_step_px: 37.0,
            ..MeshOptions::default()
        };
        let mesh = build_mesh(map, 333, 211, &opts).unwrap();
        assert!(mesh.stats.passes > 0);
        let mut count = vec![0u32; 333 * 211];
        rasterize(&mesh, &mut count, 1, |px, _, _| px[0] += 1);
        let bad: Vec<_> = count
            .iter()
            .enumerate()
            .filter(|(_, c)| **c != 1)
            .take(5)
            .collect();
        assert!(bad.is_empty(), "pixels written != once: {bad:?}");
        // And the parallel rasteriser gives positions close to the exact map.
        let pos = source_positions(&mesh);
        let mut worst: f64 = 0.0;
        for j in 0..211 {
            for i in 0..333 {
                let e = map(i as f64 + 0.5, j as f64 + 0.5);
                let k = 2 * (j * 333 + i);
                worst = worst.max((pos[k] - e[0]).hypot(pos[k + 1] - e[1]));
            }
        }
        assert!(worst < 0.2, "worst {worst} px");
    }

    /// Identity-like map (a pure shift by whole pixels): resampling must
    /// reproduce the source exactly, for both kernels.
    #[test]
    fn a_whole_pixel_shift_copies_pixels() {
        let src = image::RgbImage::from_fn(40, 30, |x, y| {
            image::Rgb([x as u8 * 3, y as u8 * 5, (x * y) as u8])
        });
        let mesh = build_mesh(|x, y| [x + 5.0, y - 3.0], 50, 40, &MeshOptions::default()).unwrap();
        for r in [
            Resampling::Nearest,
            Resampling::Bilinear,
            Resampling::Cubic,
            Resampling::Lanczos,
        ] {
            let out = resample_rgb(&src, &mesh, r).unwrap();
            for (x, y, p) in out.rgba.enumerate_pixels() {
                let (sx, sy) = (x as i64 + 5, y as i64 - 3);
                if (0..40).contains(&sx) && (0..30).contains(&sy) {
                    let s = src.get_pixel(sx as u32, sy as u32);
                    assert_eq!(p.0, [s[0], s[1], s[2], 255], "{r:?} at {x},{y}");
                } else {
                    assert_eq!(p.0, [0, 0, 0, 0], "{r:?} at {x},{y}");
                }
            }
            // Columns 0..=34 and rows 3..=32 map inside the 40x30 source.
            assert_eq!(out.stats.valid_pixels, 35 * 30);
        }
    }

    #[test]
    fn bilinear_reproduces_a_linear_ramp() {
        // Source value = its own x coordinate at pixel centres; sampling at
        // any interior position returns that position.
        let (w, h) = (64u32, 48u32);
        let ramp: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 + 0.5).collect();
        let map = |x: f64, y: f64| [0.7 * x + 0.1 * y + 3.3, 0.2 * x + 0.6 * y + 1.1];
        let mesh = build_mesh(map, 80, 70, &MeshOptions::default()).unwrap();
        let out = resample_f32(&ramp, w, h, &mesh, Resampling::Bilinear).unwrap();
        let mut n = 0;
        for j in 0..70 {
            for i in 0..80 {
                let [sx, sy] = map(i as f64 + 0.5, j as f64 + 0.5);
                let v = out.data[j * 80 + i];
                if sx >= 0.5 && sx <= w as f64 - 0.5 && sy >= 0.0 && sy < h as f64 {
                    assert!((f64::from(v) - sx).abs() < 1e-4, "({i},{j}): {v} vs {sx}");
                    n += 1;
                } else if !(sx >= 0.0 && sx < w as f64 && sy >= 0.0 && sy < h as f64) {
                    assert!(v.is_nan());
                }
            }
        }
        assert!(n > 1000);
        assert!(resample_f32(&ramp[1..], w, h, &mesh, Resampling::Bilinear).is_err());
    }

    #[test]
    fn cubic_and_lanczos_reproduce_a_ramp_inside_and_parse_by_name() {
        // Keys' cubic reproduces polynomials up to degree 2; normalised
        // Lanczos 3 a linear ramp to a small fraction of a pixel.
        let (w, h) = (64u32, 48u32);
        let ramp: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 + 0.5).collect();
        let map = |x: f64, y: f64| [0.7 * x + 0.1 * y + 3.3, 0.2 * x + 0.6 * y + 1.1];
        let mesh = build_mesh(map, 80, 70, &MeshOptions::default()).unwrap();
        for (r, tol) in [(Resampling::Cubic, 1e-3), (Resampling::Lanczos, 0.02)] {
            let out = resample_f32(&ramp, w, h, &mesh, r).unwrap();
            let mut n = 0;
            for j in 0..70 {
                for i in 0..80 {
                    let [sx, sy] = map(i as f64 + 0.5, j as f64 + 0.5);
                    if sx >= 3.5 && sx <= w as f64 - 3.5 && sy >= 0.0 && sy < h as f64 {
                        let v = f64::from(out.data[j * 80 + i]);
                        assert!((v - sx).abs() < tol, "{r:?} ({i},{j}): {v} vs {sx}");
                        n += 1;
                    }
                }
            }
            assert!(n > 1000);
        }
        for name in Resampling::NAMES {
            assert_eq!(Resampling::parse(name).unwrap().name(), name);
        }
        assert_eq!(Resampling::parse("NEAR"), Some(Resampling::Nearest));
        assert_eq!(Resampling::parse("bicubic"), None);
    }

    #[test]
    fn rgba_source_alpha_is_carried() {
        let src = image::RgbaImage::from_fn(20, 20, |x, _| {
            image::Rgba([10, 20, 30, if x < 10 { 0 } else { 200 }])
        });
        let mesh = build_mesh(|x, y| [x, y], 20, 20, &MeshOptions::default()).unwrap();
        let out = resample_rgba(&src, &mesh, Resampling::Nearest).unwrap();
        assert_eq!(out.rgba.get_pixel(3, 3).0, [10, 20, 30, 0]);
        assert_eq!(out.rgba.get_pixel(15, 3).0, [10, 20, 30, 200]);
    }
}
