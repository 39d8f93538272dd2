//! Dense optical flow: Farnebäck's two-frame motion estimation based on
//! polynomial expansion (G. Farnebäck, "Two-frame motion estimation based on
//! polynomial expansion", SCIA 2003), the algorithm the paper (§2.8.1) runs
//! through OpenCV's `calcOpticalFlowFarneback` to align a georeferenced ISS
//! frame to its VIIRS subset. Implemented here from the paper's mathematics.
//!
//! # Method
//! 1. **Polynomial expansion** ([`poly`]): around every pixel both images are
//!    approximated by `f(x) ≈ xᵀA x + bᵀx + c` (x in pixels, relative to the
//!    pixel centre), a weighted least-squares fit over a `(2·poly_n+1)²`
//!    neighbourhood with a Gaussian applicability of σ = `poly_sigma` px.
//!    Basis and applicability are separable, so the six projections are two
//!    1-D correlation passes and the fit is a fixed 6×6 solve (block-diagonal,
//!    inverted once).
//! 2. **Displacement** ([`estimate`]): a pure translation `next(x) = prev(x − d)`
//!    gives `A₂ = A₁` and `b₂ = b₁ − 2A₁d`. With a prior flow `d̃` and the
//!    expansion of `next` sampled at `x + d̃(x)` (bilinear),
//!    `A = (A₁ + A₂)/2`, `Δb = −½(b₂ − b₁) + A d̃`, and `A d = Δb` is solved in
//!    the least-squares sense over a window around each pixel:
//!    `d = (Σ w AᵀA + λI)⁻¹ Σ w AᵀΔb`, with `w` a `winsize²` box (or Gaussian)
//!    window. This is repeated `iterations` times per level.
//! 3. **Pyramid** ([`pyramid`]): `levels` layers (the full-resolution image is
//!    layer 0), each `pyr_scale` times the size of the one below, anti-aliased
//!    with a Gaussian; the flow estimated on a coarse layer (starting from
//!    zero) is upsampled and rescaled as the prior of the next finer one.
//!
//! # Conventions
//! - The flow `f` lives on `prev`'s grid and satisfies `prev(p) ≈ next(p + f(p))`
//!   (OpenCV's convention); `uv[row * width + col] = [u, v]`, u to the right
//!   and v downwards, in pixels.
//! - Intensities: only the pair's common scale matters. Both images are
//!   mapped by `(v − min) · 255 / (max − min)` over the pair before the expansion, so
//!   inputs in [0, 1] and in [0, 255] give the same flow, and the
//!   regulariser [`REGULARIZATION`] is in those 8-bit-like units.
//! - Borders: the images are extended by edge replication for the
//!   expansion and the pyramid; a pixel whose `x + d̃` falls outside `next` is
//!   "no data" (it contributes nothing to its neighbours' windows), and the
//!   window sums are normalised by the weight of the window that lies inside
//!   the image.
//! - Textureless areas (the sea in a night image, exactly zero): there
//!   `A = 0` and `Δb = 0`, so the regularised solve gives `d = 0` — the flow
//!   is finite everywhere and is exactly zero farther than about
//!   `winsize/2 + poly_n` px from any texture; closer to texture it is the
//!   window-weighted extension of the textured area's flow (smooth, never NaN).
//! - Results do not depend on the thread count: the work is split into bands
//!   of a fixed height.

pub mod npy;
pub mod poly;
pub mod pyramid;
#[doc(hidden)]
pub mod synth;

mod estimate;

pub use crate::orientation::ssim::GrayF32;
pub use npy::{read_flow_npy, write_flow_npy};

use crate::{Error, Result};

/// Tikhonov regulariser of the 2×2 solve, added to the diagonal of the
/// window mean of `AᵀA` (units: (grey level / px²)², on the 0–255 scale the
/// pair is normalised to). Typical textured windows have means of 1–100, so
/// it biases textured areas by < 0.1 %; where there is no texture at all it
/// turns the solve's 0/0 into a zero flow instead of a NaN.
pub const REGULARIZATION: f64 = 1e-3;

/// Pyramid layers are not made smaller than this (px, smaller side):
/// coarser layers carry too few pixels for a stable window estimate.
pub const MIN_LEVEL_SIDE_PX: usize = 32;

/// Parameters of [`farneback`]; field names and meanings follow OpenCV's
/// `calcOpticalFlowFarneback`. The defaults are the paper's intent (smooth,
/// large-scale displacements, high-frequency noise ignored) and equal the
/// settings of the peer benchmark (shared/peers/farneback/bench_farneback.py).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FarnebackParams {
    /// Size ratio of each pyramid layer to the one below, in (0, 1).
    /// Default 0.5 (each layer half the size: the classical pyramid).
    pub pyr_scale: f64,
    /// Number of pyramid layers including the full-resolution image
    /// (1 = no pyramid). Layers smaller than [`MIN_LEVEL_SIDE_PX`] are
    /// skipped. Default 5 (coarsest layer 1/16 of the size, so
    /// displacements of tens of pixels are caught).
    pub levels: usize,
    /// Side of the averaging window, px, odd. Larger windows give smoother,
    /// more robust flow. Default 31 (smooth, large-scale flow).
    pub winsize: usize,
    /// Iterations per pyramid layer. Default 5.
    pub iterations: usize,
    /// Half-width of the polynomial-expansion neighbourhood, px: the fit uses
    /// `(2·poly_n + 1)²` pixels. Default 7.
    pub poly_n: usize,
    /// Standard deviation of the Gaussian applicability of the polynomial
    /// expansion, px. Default 1.5 (OpenCV's recommendation for poly_n = 7).
    pub poly_sigma: f64,
    /// Average over a Gaussian window (σ = winsize / 6, truncated at the
    /// window's side) instead of a box. Default false (box: faster).
    pub gaussian_window: bool,
}

impl Default for FarnebackParams {
    fn default() -> Self {
        FarnebackParams {
            pyr_scale: 0.5,
            levels: 5,
            winsize: 31,
            iterations: 5,
            poly_n: 7,
            poly_sigma: 1.5,
            gaussian_window: false,
        }
    }
}

impl FarnebackParams {
    /// Checks every field; the error names the first invalid one.
    pub fn validate(&self) -> Result<()> {
        if !(self.pyr_scale.is_finite() && self.pyr_scale > 0.0 && self.pyr_scale < 1.0) {
            return Err(Error::param(
                "pyr_scale",
                format!("{} is not in (0, 1)", self.pyr_scale),
            ));
        }
        if self.levels == 0 {
            return Err(Error::param("levels", "must be at least 1"));
        }
        if self.winsize < 3 || self.winsize % 2 == 0 || self.winsize > 1001 {
            return Err(Error::param(
                "winsize",
                format!(
                    "{} px: must be odd, 3..=1001 (a window centred on the pixel)",
                    self.winsize
                ),
            ));
        }
        if self.iterations == 0 || self.iterations > 1000 {
            return Err(Error::param(
                "iterations",
                format!("{}: must be 1..=1000", self.iterations),
            ));
        }
        if self.poly_n == 0 || self.poly_n > poly::MAX_POLY_N {
            return Err(Error::param(
                "poly_n",
                format!("{}: must be 1..={}", self.poly_n, poly::MAX_POLY_N),
            ));
        }
        if !(self.poly_sigma.is_finite() && self.poly_sigma > 0.0) {
            return Err(Error::param(
                "poly_sigma",
                format!("{} is not a positive number of pixels", self.poly_sigma),
            ));
        }
        Ok(())
    }
}

/// A dense flow field on a `width × height` grid, row-major:
/// `uv[row * width + col] = [u, v]` px (u rightwards, v downwards).
#[derive(Clone, Debug, PartialEq)]
pub struct FlowField {
    pub width: usize,
    pub height: usize,
    pub uv: Vec<[f32; 2]>,
}

/// End-point-error statistics of a flow against a reference, px.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpeStats {
    pub mean: f64,
    pub rms: f64,
    pub p95: f64,
    pub max: f64,
    /// Number of pixels compared.
    pub count: usize,
}

impl FlowField {
    /// A field from its vectors; fails when `uv.len() != width * height`.
    pub fn new(width: usize, height: usize, uv: Vec<[f32; 2]>) -> Result<Self> {
        match width.checked_mul(height) {
            Some(n) if n == uv.len() => Ok(FlowField { width, height, uv }),
            _ => Err(Error::param(
                "flow field",
                format!("{} vectors for a {width}x{height} grid", uv.len()),
            )),
        }
    }

    /// A zero field.
    pub fn zeros(width: usize, height: usize) -> Self {
        FlowField {
            width,
            height,
            uv: vec![[0.0; 2]; width * height],
        }
    }

    /// The flow at pixel position `(x, y)` (pixel centres at +0.5), bilinear
    /// between the four nearest centres (the edge values within half a pixel
    /// of the border); `None` outside `[0, width] × [0, height]` or for
    /// non-finite coordinates.
    pub fn at(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        let (w, h) = (self.width, self.height);
        if w == 0 || h == 0 || !(x >= 0.0 && y >= 0.0 && x <= w as f64 && y <= h as f64) {
            return None;
        }
        let sx = (x - 0.5).clamp(0.0, (w - 1) as f64);
        let sy = (y - 0.5).clamp(0.0, (h - 1) as f64);
        let x0 = (sx.floor() as usize).min(w.saturating_sub(2));
        let y0 = (sy.floor() as usize).min(h.saturating_sub(2));
        let x1 = (x0 + 1).min(w - 1);
        let y1 = (y0 + 1).min(h - 1);
        let (fx, fy) = (sx - x0 as f64, sy - y0 as f64);
        let g = |xx: usize, yy: usize, c: usize| f64::from(self.uv[yy * w + xx][c]);
        let mut out = [0.0; 2];
        for (c, o) in out.iter_mut().enumerate() {
            let top = g(x0, y0, c) * (1.0 - fx) + g(x1, y0, c) * fx;
            let bottom = g(x0, y1, c) * (1.0 - fx) + g(x1, y1, c) * fx;
            *o = top * (1.0 - fy) + bottom * fy;
        }
        Some(out)
    }

    /// End-point error `|self − reference|` over the pixels at least
    /// `border_px` from every edge (the peer benchmark drops 64 px).
    pub fn epe(&self, reference: &FlowField, border_px: usize) -> Result<EpeStats> {
        if (self.width, self.height) != (reference.width, reference.height) {
            return Err(Error::param(
                "reference flow",
                format!(
                    "{}x{} grid, the flow is {}x{}",
                    reference.width, reference.height, self.width, self.height
                ),
            ));
        }
        let (w, h) = (self.width, self.height);
        if 2 * border_px >= w || 2 * border_px >= h {
            return Err(Error::param(
                "border_px",
                format!("{border_px} px leaves nothing of a {w}x{h} grid"),
            ));
        }
        let mut e: Vec<f64> = Vec::with_capacity((w - 2 * border_px) * (h - 2 * border_px));
        for y in border_px..h - border_px {
            for x in border_px..w - border_px {
                let a = self.uv[y * w + x];
                let b = reference.uv[y * w + x];
                e.push(f64::from(a[0] - b[0]).hypot(f64::from(a[1] - b[1])));
            }
        }
        let n = e.len();
        let mean = e.iter().sum::<f64>() / n as f64;
        let rms = (e.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        let max = e.iter().cloned().fold(0.0, f64::max);
        e.sort_by(f64::total_cmp);
        // Linear interpolation between order statistics (numpy's default).
        let pos = 0.95 * (n - 1) as f64;
        let lo = pos.floor() as usize;
        let hi = (lo + 1).min(n - 1);
        let p95 = e[lo] + (e[hi] - e[lo]) * (pos - lo as f64);
        Ok(EpeStats {
            mean,
            rms,
            p95,
            max,
            count: n,
        })
    }
}

/// Dense flow `f` on `prev`'s grid such that `prev(p) ≈ next(p + f(p))`
/// (see the module docs for the method and conventions).
///
/// Errors: invalid parameters (named), images of different sizes, an image
/// smaller than the `winsize` window or the `2·poly_n + 1` expansion
/// neighbourhood, a buffer that does not hold `width * height` values, and
/// non-finite pixel values (the first one is named).
pub fn farneback(prev: &GrayF32, next: &GrayF32, params: &FarnebackParams) -> Result<FlowField> {
    params.validate()?;
    check_image("prev", prev)?;
    check_image("next", next)?;
    if (prev.width, prev.height) != (next.width, next.height) {
        return Err(Error::param(
            "next",
            format!(
                "{}x{} px, prev is {}x{} px",
                next.width, next.height, prev.width, prev.height
            ),
        ));
    }
    let (w, h) = (prev.width, prev.height);
    let need = params.winsize.max(2 * params.poly_n + 1);
    if w < need || h < need {
        return Err(Error::param(
            "prev",
            format!(
                "{w}x{h} px is smaller than the {need}x{need} px window (winsize {}, poly_n {})",
                params.winsize, params.poly_n
            ),
        ));
    }
    let (offset, scale) = intensity_map(prev, next);
    let sizes = pyramid::level_sizes(w, h, params.pyr_scale, params.levels);
    let prev_pyr = pyramid::build(prev, offset, scale, &sizes, params.pyr_scale);
    let next_pyr = pyramid::build(next, offset, scale, &sizes, params.pyr_scale);
    let basis = poly::PolyBasis::new(params.poly_n, params.poly_sigma);
    let window = estimate::Window::new(params.winsize, params.gaussian_window);

    let mut flow: Vec<[f32; 2]> = Vec::new();
    let mut flow_size = (0, 0);
    let mut scratch = estimate::Scratch::default();
    for k in (0..sizes.len()).rev() {
        let (lw, lh) = sizes[k];
        flow = if flow.is_empty() {
            vec![[0.0; 2]; lw * lh]
        } else {
            pyramid::upsample_flow(&flow, flow_size, (lw, lh))
        };
        flow_size = (lw, lh);
        let r1 = poly::expand(&prev_pyr[k], &basis);
        let r2 = poly::expand(&next_pyr[k], &basis);
        for _ in 0..params.iterations {
            estimate::iterate(&r1, &r2, lw, lh, &mut flow, &window, &mut scratch);
        }
    }
    Ok(FlowField {
        width: w,
        height: h,
        uv: flow,
    })
}

/// Length and finiteness of one input image.
fn check_image(name: &str, img: &GrayF32) -> Result<()> {
    match img.width.checked_mul(img.height) {
        Some(n) if n == img.data.len() => {}
        _ => {
            return Err(Error::param(
                name,
                format!(
                    "{} values for a {}x{} image",
                    img.data.len(),
                    img.width,
                    img.height
                ),
            ));
        }
    }
    if let Some(i) = img.data.iter().position(|v| !v.is_finite()) {
        let w = img.width.max(1);
        return Err(Error::no_data(format!(
            "{name}: non-finite value {} at pixel (col {}, row {})",
            img.data[i],
            i % w,
            i / w
        )));
    }
    Ok(())
}

/// `(offset, scale)` such that `(v − offset) · scale` maps the pair's range
/// `[min, max]` to `[0, 255]` (scale 1 for a constant pair).
fn intensity_map(prev: &GrayF32, next: &GrayF32) -> (f32, f32) {
    let (lo, hi) = prev
        .data
        .iter()
        .chain(&next.data)
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    let range = f64::from(hi) - f64::from(lo);
    let scale = (255.0 / range) as f32;
    if range > 0.0 && scale.is_finite() {
        (lo, scale)
    } else {
        (lo, 1.0)
    }
}

#[cfg(test)]
mod tests;
