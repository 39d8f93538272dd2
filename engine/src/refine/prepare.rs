//! The inputs of the ISS → VIIRS optical flow: the window, the two images
//! and where a flow vector can be trusted.

use crate::orientation::ssim::GrayF32;
use crate::{Error, Result};

/// The flow window in normalised coordinates of the rectified image,
/// `[x0, x1] × [y0, y1]` with 0 ≤ x0 < x1 ≤ 1 and 0 ≤ y0 < y1 ≤ 1 (x to the
/// east, y down). The paper's example `x ∈ [0, 0.7], y ∈ [0.5, 1]` is the
/// lower-left part of the image.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlowWindow {
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
}

impl Default for FlowWindow {
    /// The whole image.
    fn default() -> Self {
        FlowWindow {
            x0: 0.0,
            x1: 1.0,
            y0: 0.0,
            y1: 1.0,
        }
    }
}

/// A window in whole pixels: columns `x0..x1`, rows `y0..y1` (end exclusive).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PixelWindow {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl PixelWindow {
    pub fn width(&self) -> usize {
        self.x1 - self.x0
    }
    pub fn height(&self) -> usize {
        self.y1 - self.y0
    }
    /// Whether the continuous position `(x, y)` (window coordinates, 0 at the
    /// window's top-left corner) lies inside the window.
    pub fn contains_local(&self, x: f64, y: f64) -> bool {
        x >= 0.0 && y >= 0.0 && x < self.width() as f64 && y < self.height() as f64
    }
}

impl FlowWindow {
    /// Checks the ranges; the error names the key.
    pub fn validate(&self) -> Result<()> {
        let ok = |a: f64, b: f64| a.is_finite() && b.is_finite() && 0.0 <= a && a < b && b <= 1.0;
        if !ok(self.x0, self.x1) {
            return Err(Error::param(
                "flow.window",
                format!("x0 = {}, x1 = {}: need 0 ≤ x0 < x1 ≤ 1", self.x0, self.x1),
            ));
        }
        if !ok(self.y0, self.y1) {
            return Err(Error::param(
                "flow.window",
                format!("y0 = {}, y1 = {}: need 0 ≤ y0 < y1 ≤ 1", self.y0, self.y1),
            ));
        }
        Ok(())
    }

    /// Pixel bounds in a `w`×`h` image: `⌊W·x0⌋..⌊W·x1⌋`, `⌊H·y0⌋..⌊H·y1⌋`
    /// (the paper's).
    ///
    /// # Errors
    /// Invalid fractions, or a window with no whole pixel (e.g. 0.1 wide in
    /// a 5-pixel image).
    pub fn pixel_bounds(&self, w: usize, h: usize) -> Result<PixelWindow> {
        self.validate()?;
        let px = |f: f64, n: usize| ((n as f64 * f).floor() as usize).min(n);
        let p = PixelWindow {
            x0: px(self.x0, w),
            x1: px(self.x1, w),
            y0: px(self.y0, h),
            y1: px(self.y1, h),
        };
        if p.x1 <= p.x0 || p.y1 <= p.y0 {
            return Err(Error::param(
                "flow.window",
                format!(
                    "[{}, {}] × [{}, {}] of a {w}×{h} image is empty (columns {}..{}, rows {}..{})",
                    self.x0, self.x1, self.y0, self.y1, p.x0, p.x1, p.y0, p.y1
                ),
            ));
        }
        Ok(p)
    }
}

/// The two images of the flow on the window and their validity.
#[derive(Clone, Debug)]
pub struct FlowInputs {
    pub window: PixelWindow,
    /// The histogram-matched rectified photo, [0, 1] (first image).
    pub prev: GrayF32,
    /// The normalised reference, [0, 1] (second image).
    pub next: GrayF32,
    /// Pixels where the photo has data and the reference covers.
    pub valid: Vec<bool>,
    /// Fraction of the window's pixels that are valid.
    pub valid_fraction: f64,
}

/// Cut the window out of the rectified photo (`grey` + `alpha`, full grid)
/// and the normalised reference (`reference` + `covered`), match the
/// photo's histogram to the reference's over the pixels valid in both
/// ([`super::histmatch`]), and fill the invalid pixels of each image with
/// the other's value, so that they carry no motion of their own.
///
/// # Errors
/// Sizes that disagree, no valid pixel in the window.
pub fn flow_inputs(
    grey: &[u8],
    alpha: &[bool],
    reference: &[u8],
    covered: &[bool],
    width: usize,
    window: PixelWindow,
) -> Result<FlowInputs> {
    let n = grey.len();
    if alpha.len() != n || reference.len() != n || covered.len() != n || width == 0 {
        return Err(Error::param(
            "flow inputs",
            format!(
                "{n} grey, {} alpha, {} reference, {} covered values, width {width}",
                alpha.len(),
                reference.len(),
                covered.len()
            ),
        ));
    }
    let height = n / width;
    if window.x1 > width || window.y1 > height {
        return Err(Error::param(
            "flow window",
            format!("{window:?} is outside the {width}×{height} image"),
        ));
    }
    let (ww, wh) = (window.width(), window.height());
    let mut g = Vec::with_capacity(ww * wh);
    let mut r = Vec::with_capacity(ww * wh);
    let mut a = Vec::with_capacity(ww * wh);
    let mut c = Vec::with_capacity(ww * wh);
    for y in window.y0..window.y1 {
        let row = y * width;
        g.extend_from_slice(&grey[row + window.x0..row + window.x1]);
        r.extend_from_slice(&reference[row + window.x0..row + window.x1]);
        a.extend_from_slice(&alpha[row + window.x0..row + window.x1]);
        c.extend_from_slice(&covered[row + window.x0..row + window.x1]);
    }
    let valid: Vec<bool> = a.iter().zip(&c).map(|(&a, &c)| a && c).collect();
    let count = valid.iter().filter(|v| **v).count();
    if count == 0 {
        return Err(Error::no_data(
            "no pixel of the flow window has both photo data and reference coverage",
        ));
    }
    let lut = super::histmatch::match_histogram(&g, &r, &valid)?;
    let matched = super::histmatch::apply_lut(&g, &lut);
    let mut prev = Vec::with_capacity(ww * wh);
    let mut next = Vec::with_capacity(ww * wh);
    for k in 0..ww * wh {
        let m = f32::from(matched[k]) / 255.0;
        let v = f32::from(r[k]) / 255.0;
        let (p, q) = match (a[k], c[k]) {
            (true, true) => (m, v),
            (true, false) => (m, m),
            (false, true) => (v, v),
            (false, false) => (0.0, 0.0),
        };
        prev.push(p);
        next.push(q);
    }
    Ok(FlowInputs {
        window,
        prev: GrayF32::new(ww, wh, prev)?,
        next: GrayF32::new(ww, wh, next)?,
        valid,
        valid_fraction: count as f64 / (ww * wh) as f64,
    })
}

impl FlowInputs {
    /// Whether a flow vector at window position `(x, y)` (continuous) can be
    /// trusted: the pixel is valid, at least half of the `(2r+1)²`
    /// neighbourhood is valid, and both images vary there (standard deviation
    /// of the valid neighbours ≥ `min_contrast`, in [0, 1] grey): a flat
    /// area (ocean, cloud deck, all-black reference) gives no flow.
    pub fn usable_at(&self, x: f64, y: f64, radius: usize, min_contrast: f64) -> bool {
        let (w, h) = (self.window.width(), self.window.height());
        if !self.window.contains_local(x, y) {
            return false;
        }
        let (cx, cy) = (x.floor() as usize, y.floor() as usize);
        if !self.valid[cy * w + cx] {
            return false;
        }
        let (xa, xb) = (cx.saturating_sub(radius), (cx + radius + 1).min(w));
        let (ya, yb) = (cy.saturating_sub(radius), (cy + radius + 1).min(h));
        let (mut n, mut sp, mut spp, mut sq, mut sqq) = (0usize, 0.0, 0.0, 0.0, 0.0);
        for yy in ya..yb {
            for xx in xa..xb {
                let k = yy * w + xx;
                if self.valid[k] {
                    let (p, q) = (f64::from(self.prev.data[k]), f64::from(self.next.data[k]));
                    n += 1;
                    sp += p;
                    spp += p * p;
                    sq += q;
                    sqq += q * q;
                }
            }
        }
        let side = (2 * radius + 1) * (2 * radius + 1);
        if 2 * n < side || n < 2 {
            return false;
        }
        let nf = n as f64;
        let sd = |s: f64, ss: f64| ((ss / nf - (s / nf).powi(2)).max(0.0)).sqrt();
        sd(sp, spp) >= min_contrast && sd(sq, sqq) >= min_contrast
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_bounds_follow_the_paper_and_empty_windows_are_errors() {
        let w = FlowWindow {
            x0: 0.0,
            x1: 0.7,
            y0: 0.5,
            y1: 1.0,
        };
        assert_eq!(
            w.pixel_bounds(101, 51).unwrap(),
            PixelWindow {
                x0: 0,
                x1: 70,
                y0: 25,
                y1: 51
            }
        );
        let thin = FlowWindow {
            x0: 0.5,
            x1: 0.55,
            ..w
        };
        let e = thin.pixel_bounds(10, 10).unwrap_err().to_string();
        assert!(e.contains("empty") && e.contains("flow.window"), "{e}");
        for bad in [
            FlowWindow {
                x0: 0.6,
                x1: 0.5,
                ..w
            },
            FlowWindow { y1: 1.5, ..w },
            FlowWindow { x0: f64::NAN, ..w },
        ] {
            assert!(bad.pixel_bounds(100, 100).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn inputs_are_cut_matched_and_filled() {
        let (w, h) = (40, 30);
        let n = w * h;
        // Photo: dim ramp; reference: bright ramp; the left 10 columns have
        // no photo, the bottom 5 rows no reference.
        let grey: Vec<u8> = (0..n).map(|k| ((k % w) * 2) as u8).collect();
        let reference: Vec<u8> = (0..n).map(|k| ((k % w) * 6) as u8).collect();
        let alpha: Vec<bool> = (0..n).map(|k| k % w >= 10).collect();
        let covered: Vec<bool> = (0..n).map(|k| k / w < 25).collect();
        let win = FlowWindow::default().pixel_bounds(w, h).unwrap();
        let f = flow_inputs(&grey, &alpha, &reference, &covered, w, win).unwrap();
        assert!((f.valid_fraction - (30.0 * 25.0) / n as f64).abs() < 1e-12);
        // Matched: the photo's valid pixels take the reference's levels.
        let k = 5 * w + 20;
        assert!((f.prev.data[k] - f.next.data[k]).abs() < 1.5 / 255.0);
        // No photo → the reference's value; no reference → the photo's.
        assert_eq!(f.prev.data[5 * w + 3], f.next.data[5 * w + 3]);
        assert_eq!(f.prev.data[27 * w + 20], f.next.data[27 * w + 20]);
        // Contrast: the ramp varies along x; a flat patch does not.
        assert!(f.usable_at(20.5, 10.5, 3, 0.01));
        assert!(!f.usable_at(2.5, 10.5, 3, 0.01), "no photo");
        assert!(!f.usable_at(20.5, 28.5, 3, 0.01), "no reference");
        assert!(!f.usable_at(-1.0, 10.0, 3, 0.01));
        let flat = vec![0u8; n];
        let f = flow_inputs(&grey, &alpha, &flat, &covered, w, win).unwrap();
        assert!(!f.usable_at(20.5, 10.5, 3, 0.01), "flat reference");
        // Nothing valid in the window.
        let sub = FlowWindow {
            x0: 0.0,
            x1: 0.2,
            ..FlowWindow::default()
        }
        .pixel_bounds(w, h)
        .unwrap();
        assert!(flow_inputs(&grey, &alpha, &reference, &covered, w, sub).is_err());
    }
}
