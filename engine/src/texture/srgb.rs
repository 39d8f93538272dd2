//! sRGB decoding and luminance (IEC 61966-2-1, ITU-R BT.709 primaries).

/// The exact sRGB electro-optical transfer function: encoded value in 0..1
/// to linear light in 0..1.
pub fn srgb_to_linear(v: f64) -> f64 {
    if v <= 0.040_45 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear luminance Y of linear RGB (BT.709 / sRGB primaries, D65).
#[inline]
pub fn luminance(r: f32, g: f32, b: f32) -> f32 {
    0.2126 * r + 0.7152 * g + 0.0722 * b
}

/// `srgb_to_linear(i / (2^bits − 1))` for every code `i` of a `bits`-bit
/// channel (8 → 256 entries, 16 → 65536).
pub fn decode_lut(bits: u32) -> Vec<f32> {
    let max = ((1u64 << bits) - 1) as f64;
    (0..=max as u64)
        .map(|i| srgb_to_linear(i as f64 / max) as f32)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eotf_reference_values() {
        let lut = decode_lut(8);
        assert_eq!(lut.len(), 256);
        assert_eq!(lut[0], 0.0);
        assert_eq!(lut[255], 1.0);
        // Code 128: ((128/255 + 0.055)/1.055)^2.4 = 0.215861 (published sRGB tables).
        assert!((lut[128] - 0.215_861).abs() < 1e-6, "{}", lut[128]);
        // The linear toe: code 10 → 10/255/12.92.
        assert!((lut[10] as f64 - 10.0 / 255.0 / 12.92).abs() < 1e-9);
        // Both branches meet at the threshold (continuity of the standard).
        let t = 0.040_45;
        assert!((t / 12.92 - ((t + 0.055) / 1.055f64).powf(2.4)).abs() < 1e-7);
        let lut16 = decode_lut(16);
        assert_eq!(lut16.len(), 65536);
        assert!((lut16[128 * 257] - lut[128]).abs() < 1e-7);
        assert!((luminance(1.0, 1.0, 1.0) - 1.0).abs() < 1e-6);
    }
}
