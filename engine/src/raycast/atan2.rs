//! A branch-free f64 `atan2` for the per-pixel loops.
//!
//! `f64::atan2` is a libm call (15–45 ns here, and it stops the compiler
//! from vectorising the loop around it); latitude and longitude need two
//! per pixel. This one uses only arithmetic, comparisons and selects, so a
//! loop over pixels compiles to packed SSE2 code, and it is accurate to a
//! few 1e-16 rad (about 1 nm on the ground; `matches_std_atan2` measures it).
//!
//! Method: fold (y, x) into the first octant, 0 ≤ t = min/max ≤ 1; shift by
//! c ∈ {0, π/8, π/4} with atan t = c + atan((t − tan c)/(1 + t·tan c)),
//! which leaves |u| ≤ tan(π/16) ≈ 0.199; then the Taylor series of atan u to
//! u²¹ (truncation error u²²/23 < 2e-17 relative); unfold.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, FRAC_PI_8, PI};

/// tan(π/16) and tan(3π/16): the thresholds between the three shifts.
const TAN_PI_16: f64 = 0.198_912_367_379_658;
const TAN_3PI_16: f64 = 0.668_178_637_919_298_9;
/// tan(π/8) = √2 − 1.
const TAN_PI_8: f64 = 0.414_213_562_373_095_05;

/// atan2(y, x) in radians, in [−π, π], with the same signed-zero and quadrant
/// conventions as `f64::atan2` for finite inputs; atan2(0, 0) = 0 (or ±π for
/// x = −0). NaN in, NaN out.
#[inline(always)]
pub fn atan2(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let swap = ay > ax;
    let num = if swap { ax } else { ay };
    let den = if swap { ay } else { ax };
    let den = if den == 0.0 { 1.0 } else { den };
    let hi = num > TAN_3PI_16 * den;
    let mid = num > TAN_PI_16 * den;
    let tc = if hi {
        1.0
    } else if mid {
        TAN_PI_8
    } else {
        0.0
    };
    let c = if hi {
        FRAC_PI_4
    } else if mid {
        FRAC_PI_8
    } else {
        0.0
    };
    // u = (t − tan c)/(1 + t tan c) with t = num/den, in one division.
    let u = (num - tc * den) / (den + tc * num);
    let u2 = u * u;
    let mut p = 1.0 / 21.0;
    p = p * u2 - 1.0 / 19.0;
    p = p * u2 + 1.0 / 17.0;
    p = p * u2 - 1.0 / 15.0;
    p = p * u2 + 1.0 / 13.0;
    p = p * u2 - 1.0 / 11.0;
    p = p * u2 + 1.0 / 9.0;
    p = p * u2 - 1.0 / 7.0;
    p = p * u2 + 1.0 / 5.0;
    p = p * u2 - 1.0 / 3.0;
    let r = c + (u + u * (u2 * p));
    let r = if swap { FRAC_PI_2 - r } else { r };
    let r = if x.is_sign_negative() { PI - r } else { r };
    r.copysign(y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_std_atan2() {
        // Deterministic spread over every octant and many magnitudes.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut worst: f64 = 0.0;
        for _ in 0..2_000_000 {
            let y = (next() - 0.5) * 10f64.powf(next() * 14.0 - 4.0);
            let x = (next() - 0.5) * 10f64.powf(next() * 14.0 - 4.0);
            worst = worst.max((atan2(y, x) - y.atan2(x)).abs());
        }
        // Near the octant and shift boundaries.
        for k in 0..=16 {
            let a = k as f64 * PI / 8.0 - PI;
            for d in [-1e-9, -1e-15, 0.0, 1e-15, 1e-9] {
                let (s, c) = (a + d).sin_cos();
                worst = worst.max((atan2(s, c) - s.atan2(c)).abs());
            }
        }
        for t in [TAN_PI_16, TAN_3PI_16, TAN_PI_8, 1.0] {
            for d in [-1e-12, 0.0, 1e-12] {
                worst = worst.max((atan2(t + d, 1.0) - (t + d).atan2(1.0)).abs());
            }
        }
        eprintln!("worst |atan2 − std| = {worst:e} rad");
        assert!(worst < 1e-15, "{worst:e}");
    }

    #[test]
    fn special_values_follow_std() {
        for (y, x) in [
            (0.0, 0.0),
            (-0.0, 0.0),
            (0.0, -0.0),
            (-0.0, -0.0),
            (0.0, 5.0),
            (-0.0, 5.0),
            (0.0, -5.0),
            (-0.0, -5.0),
            (3.0, 0.0),
            (-3.0, 0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
        ] {
            let (a, b) = (atan2(y, x), f64::atan2(y, x));
            assert!(
                (a - b).abs() < 1e-15 && a.is_sign_negative() == b.is_sign_negative(),
                "{y},{x}: {a} vs {b}"
            );
        }
        assert!(atan2(f64::NAN, 1.0).is_nan());
        assert!(atan2(1.0, f64::NAN).is_nan());
    }
}
