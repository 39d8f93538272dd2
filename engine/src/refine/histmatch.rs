//! Histogram (CDF) matching of 8-bit grey images over a validity mask.

use crate::{Error, Result};

/// The sRGB-coded grey of every pixel of an RGBA image (BT.709 weights on
/// the codes, rounded), and whether its alpha is > 0.
pub fn grey_of_rgba(rgba: &image::RgbaImage) -> (Vec<u8>, Vec<bool>) {
    rgba.pixels()
        .map(|p| {
            let [r, g, b, a] = p.0;
            let y = 0.2126 * f64::from(r) + 0.7152 * f64::from(g) + 0.0722 * f64::from(b);
            (y.round().clamp(0.0, 255.0) as u8, a > 0)
        })
        .unzip()
}

/// Cumulative distribution of the levels of `v` where `valid`, as
/// fractions; `None` when no pixel is valid.
fn cdf(v: &[u8], valid: &[bool]) -> Option<[f64; 256]> {
    let mut hist = [0u64; 256];
    let mut n = 0u64;
    for (&x, &ok) in v.iter().zip(valid) {
        if ok {
            hist[usize::from(x)] += 1;
            n += 1;
        }
    }
    if n == 0 {
        return None;
    }
    let mut out = [0.0; 256];
    let mut acc = 0u64;
    for (o, h) in out.iter_mut().zip(hist) {
        acc += h;
        *o = acc as f64 / n as f64;
    }
    Some(out)
}

/// The look-up table that maps the grey levels of `source` onto those of
/// `reference` so that the source's distribution over the `valid` pixels
/// matches the reference's over the same pixels: level `s` goes to the
/// smallest reference level `r` with `CDF_ref(r) ≥ CDF_src(s)`. Monotone
/// non-decreasing. Applied to every pixel by [`apply_lut`].
///
/// # Errors
/// Different lengths, or no valid pixel.
pub fn match_histogram(source: &[u8], reference: &[u8], valid: &[bool]) -> Result<[u8; 256]> {
    if source.len() != reference.len() || source.len() != valid.len() {
        return Err(Error::param(
            "histogram matching",
            format!(
                "{} source, {} reference and {} mask values",
                source.len(),
                reference.len(),
                valid.len()
            ),
        ));
    }
    let (Some(cs), Some(cr)) = (cdf(source, valid), cdf(reference, valid)) else {
        return Err(Error::no_data(
            "histogram matching: no pixel is valid in both images",
        ));
    };
    let mut lut = [0u8; 256];
    let mut r = 0usize;
    for (s, l) in lut.iter_mut().enumerate() {
        // Both CDFs are non-decreasing, so r only moves forward.
        while r < 255 && cr[r] < cs[s] - 1e-12 {
            r += 1;
        }
        *l = r as u8;
    }
    Ok(lut)
}

/// `lut[v]` for every value.
pub fn apply_lut(v: &[u8], lut: &[u8; 256]) -> Vec<u8> {
    v.iter().map(|&x| lut[usize::from(x)]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cdf_distance(a: &[u8], b: &[u8], valid: &[bool]) -> f64 {
        let (ca, cb) = (cdf(a, valid).unwrap(), cdf(b, valid).unwrap());
        ca.iter()
            .zip(&cb)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn matched_histogram_follows_the_reference_over_valid_pixels() {
        let n = 20_000;
        // Source: a dim linear ramp; reference: a squared, brighter ramp in
        // another order; the last quarter is invalid and full of 255s.
        let src: Vec<u8> = (0..n).map(|i| ((i * 97 % n) * 120 / n) as u8).collect();
        let refr: Vec<u8> = (0..n)
            .map(|i| {
                let t = (i * 31 % n) as f64 / n as f64;
                (t * t * 255.0) as u8
            })
            .collect();
        let mut valid = vec![true; n];
        let (mut s2, mut r2) = (src.clone(), refr.clone());
        for k in 3 * n / 4..n {
            valid[k] = false;
            s2[k] = 255;
            r2[k] = 0;
        }
        let before = cdf_distance(&s2, &r2, &valid);
        let lut = match_histogram(&s2, &r2, &valid).unwrap();
        assert!(lut.windows(2).all(|w| w[0] <= w[1]), "monotone");
        let out = apply_lut(&s2, &lut);
        let after = cdf_distance(&out, &r2, &valid);
        // 120 source levels onto 256: within about one source level's mass.
        assert!(before > 0.3 && after < 2.0 / 120.0, "{before} → {after}");
        // The same image maps onto itself.
        let same = match_histogram(&r2, &r2, &valid).unwrap();
        let used: Vec<u8> = r2
            .iter()
            .zip(&valid)
            .filter(|p| *p.1)
            .map(|p| *p.0)
            .collect();
        assert!(used.iter().all(|&v| same[usize::from(v)] == v));
    }

    #[test]
    fn empty_masks_and_sizes_are_errors() {
        let v = vec![1u8; 10];
        assert!(match_histogram(&v, &v, &[false; 10]).is_err());
        assert!(match_histogram(&v, &v[1..], &[true; 10]).is_err());
    }

    #[test]
    fn grey_and_alpha_of_rgba() {
        let img = image::RgbaImage::from_fn(2, 1, |x, _| {
            if x == 0 {
                image::Rgba([255, 255, 255, 255])
            } else {
                image::Rgba([100, 0, 0, 0])
            }
        });
        let (g, a) = grey_of_rgba(&img);
        assert_eq!(g, vec![255, 21]);
        assert_eq!(a, vec![true, false]);
    }
}
