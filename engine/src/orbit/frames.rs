//! TEME → Earth-fixed: the rotation by Greenwich mean sidereal time.
//!
//! SGP4 gives positions in TEME (True Equator, Mean Equinox of date). A
//! rotation about z by GMST takes them to the *pseudo Earth-fixed* frame
//! (PEF), which this crate uses as ECEF:
//!
//! - GMST is the IAU 1982 expression (Vallado's `gstime`, the one python
//!   `sgp4` and the `sgp4` crate ship), evaluated with **UT1 = UTC**
//!   (`sgp4::iau_epoch_to_sidereal_time(sgp4::julian_years_since_j2000(t))`);
//! - polar motion (≈ 10 m at the surface) is ignored, and so is UT1 − UTC
//!   (|UT1 − UTC| < 0.9 s; −0.07 s moves the ISS about 30 m east–west).
//!
//! Both are far below SGP4's own error for the ISS (km after a day), which is
//! why the cheaper frame is good enough here. Real UT1 and polar motion, as
//! skyfield applies them, differ from these numbers by tens of metres.

use chrono::{DateTime, Utc};
use glam::DVec3;

/// Earth's rotation rate used for the transport term of the velocity,
/// rad/s (the WGS84 / WGS72 value). The IAU 1982 GMST rate is
/// 7.2921158553e-5 rad/s; the 8.6e-12 rad/s difference changes the ISS
/// velocity by 6e-5 m/s.
pub const EARTH_ROTATION_RAD_S: f64 = 7.292_115e-5;

/// Greenwich mean sidereal time at `t`, radians in [0, 2π), IAU 1982, UT1 = UTC.
pub fn gmst_rad(t: DateTime<Utc>) -> f64 {
    sgp4::iau_epoch_to_sidereal_time(sgp4::julian_years_since_j2000(&t.naive_utc()))
}

/// TEME position (m) and velocity (m/s) at `t` → pseudo Earth-fixed ECEF.
///
/// `r_ecef = R_z(−θ) · r_teme` with θ = [`gmst_rad`]`(t)`, and
/// `v_ecef = R_z(−θ) · v_teme − ω × r_ecef` with ω = (0, 0,
/// [`EARTH_ROTATION_RAD_S`]): the velocity relative to the rotating Earth.
pub fn teme_to_ecef(pos_teme_m: DVec3, vel_teme_m_s: DVec3, t: DateTime<Utc>) -> (DVec3, DVec3) {
    let (s, c) = gmst_rad(t).sin_cos();
    // R_z(−θ) applied to a vector: the frame turns with the Earth by θ.
    let rot = |v: DVec3| DVec3::new(c * v.x + s * v.y, -s * v.x + c * v.y, v.z);
    let pos_ecef_m = rot(pos_teme_m);
    let omega = DVec3::new(0.0, 0.0, EARTH_ROTATION_RAD_S);
    let vel_ecef_m_s = rot(vel_teme_m_s) - omega.cross(pos_ecef_m);
    (pos_ecef_m, vel_ecef_m_s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use chrono::TimeZone;

    #[test]
    fn gmst_at_j2000_noon_is_the_iau_constant() {
        // At 2000-01-01 12:00 UT1 the IAU 1982 series reduces to its constant
        // term 67310.54841 s = 280.46061837°.
        let t = Utc.with_ymd_and_hms(2000, 1, 1, 12, 0, 0).unwrap();
        let expected = 67_310.548_41_f64 / 240.0;
        assert!((gmst_rad(t).to_degrees() - expected).abs() < 1e-9);
    }

    #[test]
    fn gmst_advances_one_sidereal_turn_per_sidereal_day() {
        let t0 = Utc.with_ymd_and_hms(2022, 9, 17, 9, 44, 49).unwrap();
        // One mean sidereal day = 86164.0905 s.
        let t1 = t0 + chrono::Duration::microseconds(86_164_090_530);
        let d = (gmst_rad(t1) - gmst_rad(t0)).abs();
        // 1 ms of time is 7.3e-8 rad; allow 1e-7 rad.
        assert!(d.min(std::f64::consts::TAU - d) < 1e-7, "{d}");
    }

    /// A circular orbit of the ISS's size in TEME, position and exact velocity.
    fn circular(t: DateTime<Utc>, t0: DateTime<Utc>) -> (DVec3, DVec3) {
        let r = 6_790e3;
        let n = (3.986_004_418e14_f64 / (r * r * r)).sqrt();
        let inc = 51.64_f64.to_radians();
        let dt = (t - t0).num_nanoseconds().unwrap() as f64 * 1e-9;
        let (s, c) = (n * dt).sin_cos();
        let (si, ci) = inc.sin_cos();
        (
            DVec3::new(r * c, r * s * ci, r * s * si),
            DVec3::new(-r * n * s, r * n * c * ci, r * n * c * si),
        )
    }

    #[test]
    fn ecef_velocity_is_the_derivative_of_ecef_position() {
        let t0 = Utc.with_ymd_and_hms(2022, 9, 17, 9, 0, 0).unwrap();
        let pos = |t: DateTime<Utc>| {
            let (r, v) = circular(t, t0);
            teme_to_ecef(r, v, t).0
        };
        let mut worst: f64 = 0.0;
        for k in 0..50 {
            let t = t0 + chrono::Duration::seconds(k * 113);
            let (r, v) = circular(t, t0);
            let v_ecef = teme_to_ecef(r, v, t).1;
            // Fourth-order central difference, h = 4 s (truncation ~1e-7 m/s).
            let h = chrono::Duration::seconds(4);
            let fd = (pos(t - h * 2) - pos(t + h * 2) + (pos(t + h) - pos(t - h)) * 8.0) / 48.0;
            worst = worst.max((fd - v_ecef).length());
        }
        // ω = 7.292115e-5 vs the GMST rate 7.2921158553e-5 rad/s: 6e-5 m/s;
        // the rest is GMST rounding (≈1e-11 rad) seen through the difference.
        eprintln!("circular orbit: |fd(r_ecef) - v_ecef| <= {worst:.2e} m/s");
        assert!(worst < 2e-4, "{worst} m/s");
    }

    #[test]
    fn rotation_keeps_lengths_and_z() {
        let t = Utc.with_ymd_and_hms(2017, 9, 10, 1, 14, 26).unwrap();
        let r = DVec3::new(-4_000e3, 3_000e3, 4_500e3);
        let (p, v) = teme_to_ecef(r, DVec3::ZERO, t);
        assert!((p.length() - r.length()).abs() < 1e-6);
        assert_eq!(p.z, r.z);
        // A point fixed in TEME moves westwards at ω·ρ in the Earth frame.
        let rho = (r.x * r.x + r.y * r.y).sqrt();
        assert!((v.length() - EARTH_ROTATION_RAD_S * rho).abs() < 1e-9);
    }
}
