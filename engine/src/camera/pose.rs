//! Camera orientation in the local N–E–U frame: paper §2.2.3, eqs. 4–12.
//!
//! Angles are radians. Sign conventions:
//! - **pitch** θ: off-nadir angle; 0 looks straight down, positive lifts the
//!   line of sight from the nadir D towards the horizontal reference H0
//!   (north in North mode, the ground-projected velocity in Forward mode).
//! - **yaw** ϕ: rotation about Up by the right-hand rule (Rodrigues, eq. 9),
//!   so with Up towards the viewer a positive yaw turns the line of sight
//!   counter-clockwise: from north towards **west** in North mode.
//! - **roll** ρ: rotation of the image axes about the viewing direction
//!   (eqs. 10–11); positive roll turns the image's up vector towards its
//!   right vector (the scene appears rotated counter-clockwise in the image).

use glam::{DMat3, DVec3};

use crate::earth::{EarthModel, Enu};

/// Which horizontal direction pitch is measured towards.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum OrientationMode {
    /// Pitch lifts the line of sight from the nadir towards geographic north.
    #[default]
    North,
    /// Pitch lifts it towards the ISS velocity projected on the local tangent plane.
    Forward,
}

impl std::str::FromStr for OrientationMode {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "north" => Ok(OrientationMode::North),
            "forward" => Ok(OrientationMode::Forward),
            other => Err(crate::Error::param(
                "orientation mode",
                format!("'{other}' is neither 'north' nor 'forward'"),
            )),
        }
    }
}

/// Yaw, pitch and roll of the handheld camera, radians.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pointing {
    pub yaw_rad: f64,
    pub pitch_rad: f64,
    pub roll_rad: f64,
    pub mode: OrientationMode,
}

impl Pointing {
    /// From degrees (for the CLI and configuration files).
    pub fn from_degrees(
        yaw_deg: f64,
        pitch_deg: f64,
        roll_deg: f64,
        mode: OrientationMode,
    ) -> Self {
        Pointing {
            yaw_rad: yaw_deg.to_radians(),
            pitch_rad: pitch_deg.to_radians(),
            roll_rad: roll_deg.to_radians(),
            mode,
        }
    }
}

/// Rodrigues rotation matrix about unit axis `k` by `angle` (eq. 9):
/// R = cosϕ I + (1 − cosϕ) k kᵀ + sinϕ [k]×.
pub fn rodrigues(k: DVec3, angle: f64) -> DMat3 {
    let (s, c) = angle.sin_cos();
    let kkt = DMat3::from_cols(k * k.x, k * k.y, k * k.z);
    let kx = DMat3::from_cols(
        DVec3::new(0.0, k.z, -k.y),
        DVec3::new(-k.z, 0.0, k.x),
        DVec3::new(k.y, -k.x, 0.0),
    );
    DMat3::IDENTITY * c + kkt * (1.0 - c) + kx * s
}

/// The horizontal reference direction H0: north, or the unit projection of
/// the velocity on the tangent plane, F = v − (v·U)U (Forward mode).
/// Falls back to north when the velocity is vertical or zero.
pub fn horizontal_reference(enu: &Enu, mode: OrientationMode, velocity_ecef: DVec3) -> DVec3 {
    match mode {
        OrientationMode::North => enu.north,
        OrientationMode::Forward => {
            let f = velocity_ecef - velocity_ecef.dot(enu.up) * enu.up;
            f.try_normalize().unwrap_or(enu.north)
        }
    }
}

/// The paper's initial up vector u0 = U − (U·d0)d0, normalised, in closed
/// form. With d0 = cosθ·D + sinθ·H0 (D = −U, H0 ⟂ U), U·d0 = −cosθ and
/// u0 ∝ sinθ·(sinθ·U + cosθ·H0): the unit vector is
/// sign(sinθ)·(sinθ·U + cosθ·H0), orthogonal to d0 by construction for
/// every θ (the numerical form normalises rounding noise at θ = 0, where it
/// vanishes), and H0, its limit as θ → 0⁺, at θ = 0.
fn initial_up(up: DVec3, h0: DVec3, pitch_rad: f64) -> DVec3 {
    let (st, ct) = pitch_rad.sin_cos();
    let v = st * up + ct * h0;
    if st == 0.0 {
        h0
    } else if st > 0.0 {
        v
    } else {
        -v
    }
}

/// Camera-to-ECEF rotation R_cam = [x_cam y_cam z_cam] (eq. 12) for a camera
/// above the sub-satellite point (`lat_rad`, `lon_rad`) of `earth`.
///
/// `velocity_ecef` is only used in Forward mode (any unit). The initial up
/// vector u0 of eq. 7 is taken in closed form ([`initial_up`]): equal to
/// the paper's for pitch ≠ 0 and H0 at pitch 0 (where the paper's vanishes),
/// so that the result is a proper rotation for every pointing.
pub fn camera_rotation(
    earth: &EarthModel,
    lat_rad: f64,
    lon_rad: f64,
    velocity_ecef: DVec3,
    pointing: &Pointing,
) -> DMat3 {
    let _ = earth; // both models share the normal-based N–E–U frame of eqs. 4–6
    let enu = Enu::at(lat_rad, lon_rad);
    let u = enu.up;
    let d = -u; // nadir D
    let h0 = horizontal_reference(&enu, pointing.mode, velocity_ecef);
    let (st, ct) = pointing.pitch_rad.sin_cos();
    let d0 = ct * d + st * h0; // eq. 7
    let u0 = initial_up(u, h0, pointing.pitch_rad);
    let ry = rodrigues(u, pointing.yaw_rad); // eqs. 8–9
    let d1 = ry * d0;
    let u1 = ry * u0;
    let r1 = d1.cross(u1);
    let (sr, cr) = pointing.roll_rad.sin_cos();
    let up = cr * u1 + sr * r1; // eq. 10
    let right = -sr * u1 + cr * r1; // eq. 11
    DMat3::from_cols(right, up, -d1) // eq. 12
}

/// Largest deviation of a 3×3 matrix from a proper rotation: the largest
/// |RᵀR − I| entry, or |det R − 1| when larger (NaN when an entry is not
/// finite). A rotation built in f64 scores ~1e-15.
pub fn rotation_error(m: DMat3) -> f64 {
    if !m.to_cols_array().iter().all(|v| v.is_finite()) {
        return f64::NAN;
    }
    let ortho = (m.transpose() * m - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |acc, v| acc.max(v.abs()));
    ortho.max((m.determinant() - 1.0).abs())
}

/// Largest [`rotation_error`] accepted as a rotation (a rotation read back
/// from JSON or fitted in f64 is within 1e-12).
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// `Ok` when `m` is a proper rotation within [`ROTATION_TOLERANCE`];
/// otherwise an error naming `what` and how far it is.
pub fn check_rotation(m: DMat3, what: &str) -> crate::Result<()> {
    let err = rotation_error(m);
    if err <= ROTATION_TOLERANCE {
        return Ok(());
    }
    let ortho = (m.transpose() * m - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |acc, v| acc.max(v.abs()));
    Err(crate::Error::param(
        what,
        format!(
            "not a rotation (|RᵀR − I| = {ortho:.2e}, det = {:.6}; a proper rotation has 0 and \
             1, within {ROTATION_TOLERANCE:.0e})",
            m.determinant()
        ),
    ))
}

/// Below this sine of the off-nadir angle the view axis is taken as the
/// nadir (or the zenith): yaw and roll are then one rotation about Up, and
/// the pitch returned is exactly 0 (or π). The rotation it rebuilds differs
/// from the input by at most this much.
const SIN_PITCH_DEGENERATE: f64 = 1e-12;

/// The inverse of [`camera_rotation`]: the yaw, pitch and roll (radians, in
/// `mode`) that give `rot_cam_to_ecef` above the sub-satellite point
/// (`lat_rad`, `lon_rad`), with `velocity_ecef` the ISS velocity (Forward
/// mode only, any unit). `camera_rotation(…, &pointing)` reproduces the
/// rotation to ~1e-12 (entry-wise) for every proper rotation.
///
/// The pointing returned is canonical: pitch θ ∈ [0, π] (a negative pitch
/// is the same view as yaw + π with −pitch and roll + π, and is returned
/// that way), yaw and roll in (−π, π]. With the view axis at the nadir
/// (θ = 0) yaw and roll both turn the image about the view axis and only
/// their difference is determined: roll 0 is returned with the yaw that
/// reproduces the rotation; the same at the zenith (θ = π).
///
/// # Errors
/// `rot_cam_to_ecef` is not a proper rotation within
/// [`ROTATION_TOLERANCE`] (a reflection, a scaled or non-finite matrix).
pub fn pointing_from_rotation(
    lat_rad: f64,
    lon_rad: f64,
    velocity_ecef: DVec3,
    rot_cam_to_ecef: DMat3,
    mode: OrientationMode,
) -> crate::Result<Pointing> {
    check_rotation(rot_cam_to_ecef, "rot_cam_to_ecef")?;
    let enu = Enu::at(lat_rad, lon_rad);
    let u = enu.up;
    let h0 = horizontal_reference(&enu, mode, velocity_ecef);
    // The yaw angle about U that turns the horizontal unit vector `from`
    // onto the horizontal vector `to` (right-handed about Up).
    let yaw_between = |from: DVec3, to: DVec3| from.cross(to).dot(u).atan2(from.dot(to));
    let view = -rot_cam_to_ecef.z_axis; // d1
    let image_up = rot_cam_to_ecef.y_axis;
    // Yaw about U keeps the vertical component: d1·D = d0·D = cos θ.
    let cos_pitch = -view.dot(u);
    let horizontal = view - view.dot(u) * u; // sin θ · Ry·H0
    let sin_pitch = horizontal.length();
    if sin_pitch < SIN_PITCH_DEGENERATE {
        // Nadir: u0 = H0, so image up = Ry·H0 with roll 0. Zenith: θ = π,
        // u0 = sign(sin π)(sin π·U − H0) ≈ −H0 as camera_rotation makes it.
        let (pitch_rad, u0) = if cos_pitch > 0.0 {
            (0.0, h0)
        } else {
            (
                std::f64::consts::PI,
                initial_up(u, h0, std::f64::consts::PI),
            )
        };
        let up_h = image_up - image_up.dot(u) * u;
        return Ok(Pointing {
            yaw_rad: yaw_between(u0, up_h),
            pitch_rad,
            roll_rad: 0.0,
            mode,
        });
    }
    let pitch_rad = sin_pitch.atan2(cos_pitch);
    let yaw_rad = yaw_between(h0, horizontal);
    // Rebuild u1 and r1 of eqs. 8–11 and read the roll off the image's up.
    let ry = rodrigues(u, yaw_rad);
    let d1 = ry * (cos_pitch * -u + sin_pitch * h0);
    let u1 = ry * initial_up(u, h0, pitch_rad);
    let r1 = d1.cross(u1);
    let roll_rad = image_up.dot(r1).atan2(image_up.dot(u1));
    Ok(Pointing {
        yaw_rad,
        pitch_rad,
        roll_rad,
        mode,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const LAT: f64 = 0.6;
    const LON: f64 = -1.7;

    fn rot(p: Pointing) -> DMat3 {
        // A velocity heading north-east.
        let enu = Enu::at(LAT, LON);
        let v = (enu.north + enu.east) * 7660.0 + enu.up * 3.0;
        camera_rotation(&EarthModel::Wgs84, LAT, LON, v, &p)
    }

    fn assert_orthonormal(m: DMat3) {
        let i = m.transpose() * m;
        for c in 0..3 {
            for r in 0..3 {
                let e = if c == r { 1.0 } else { 0.0 };
                assert!((i.col(c)[r] - e).abs() < 1e-12);
            }
        }
        assert!((m.determinant() - 1.0).abs() < 1e-12, "right-handed");
    }

    #[test]
    fn bases_are_orthonormal_and_right_handed() {
        for yaw in [-3.0, -0.4, 0.0, 1.2] {
            for pitch in [0.0, 0.3, 1.2] {
                for roll in [-0.5, 0.0, 0.2] {
                    for mode in [OrientationMode::North, OrientationMode::Forward] {
                        assert_orthonormal(rot(Pointing {
                            yaw_rad: yaw,
                            pitch_rad: pitch,
                            roll_rad: roll,
                            mode,
                        }));
                    }
                }
            }
        }
    }

    #[test]
    fn pitch_zero_is_nadir() {
        let m = rot(Pointing::default());
        let enu = Enu::at(LAT, LON);
        assert!((-m.z_axis - (-enu.up)).length() < 1e-12);
        // Image up is north at nadir in North mode.
        assert!((m.y_axis - enu.north).length() < 1e-12);
    }

    #[test]
    fn north_mode_tilts_towards_north() {
        let p = Pointing {
            pitch_rad: 0.5,
            ..Default::default()
        };
        let f = -rot(p).z_axis;
        let enu = Enu::at(LAT, LON);
        assert!((f.dot(-enu.up) - 0.5f64.cos()).abs() < 1e-12);
        assert!((f.dot(enu.north) - 0.5f64.sin()).abs() < 1e-12);
        assert!(f.dot(enu.east).abs() < 1e-12);
        // The image's up points away from the ground (towards the horizon).
        assert!(rot(p).y_axis.dot(enu.up) > 0.0);
    }

    #[test]
    fn forward_mode_tilts_towards_ground_track() {
        let p = Pointing {
            pitch_rad: 0.5,
            mode: OrientationMode::Forward,
            ..Default::default()
        };
        let f = -rot(p).z_axis;
        let enu = Enu::at(LAT, LON);
        let ne = (enu.north + enu.east).normalize();
        assert!((f.dot(ne) - 0.5f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn positive_yaw_turns_north_towards_west() {
        let p = Pointing {
            pitch_rad: 0.5,
            yaw_rad: 0.3,
            ..Default::default()
        };
        let f = -rot(p).z_axis;
        let enu = Enu::at(LAT, LON);
        assert!(f.dot(enu.east) < 0.0, "yaw sign: +yaw turns towards west");
        assert!((f.dot(enu.east) + 0.5f64.sin() * 0.3f64.sin()).abs() < 1e-12);
        // Yaw leaves the off-nadir angle unchanged.
        assert!((f.dot(-enu.up) - 0.5f64.cos()).abs() < 1e-12);
    }

    #[test]
    fn roll_keeps_view_axis_and_rotates_up_towards_right() {
        let base = rot(Pointing {
            pitch_rad: 0.4,
            ..Default::default()
        });
        let rolled = rot(Pointing {
            pitch_rad: 0.4,
            roll_rad: 0.25,
            ..Default::default()
        });
        assert!((base.z_axis - rolled.z_axis).length() < 1e-12);
        assert!((rolled.y_axis.dot(base.x_axis) - 0.25f64.sin()).abs() < 1e-12);
    }

    /// Sub-satellite points and velocities the sweeps run over: mid
    /// latitude heading north-east, the equator heading east, the north
    /// pole, and a vertical velocity (Forward mode falls back to north).
    fn sites() -> Vec<(f64, f64, DVec3)> {
        let mut v = Vec::new();
        for (lat, lon) in [(LAT, LON), (0.0, 0.3), (std::f64::consts::FRAC_PI_2, 1.1)] {
            let enu = Enu::at(lat, lon);
            v.push((lat, lon, (enu.north + enu.east) * 7660.0 + enu.up * 3.0));
        }
        let enu = Enu::at(-0.9, 2.8);
        v.push((-0.9, 2.8, enu.up * 10.0));
        v
    }

    const PI: f64 = std::f64::consts::PI;
    const YAWS: [f64; 7] = [-PI, -2.0, -0.4, 0.0, 1e-12, 1.2, PI];
    const PITCHES: [f64; 12] = [
        0.0,
        1e-12,
        -1e-12,
        1e-7,
        -0.3,
        0.3,
        1.2,
        1.5707963267948966,
        2.5,
        -2.5,
        3.1,
        -1.2,
    ];
    const ROLLS: [f64; 6] = [-PI, -0.5, 0.0, 1e-12, 0.2, PI];
    const MODES: [OrientationMode; 2] = [OrientationMode::North, OrientationMode::Forward];

    /// Every (site, pointing) of the sweep.
    fn sweep() -> Vec<(f64, f64, DVec3, Pointing)> {
        let mut out = Vec::new();
        for (lat, lon, v) in sites() {
            for yaw_rad in YAWS {
                for pitch_rad in PITCHES {
                    for roll_rad in ROLLS {
                        for mode in MODES {
                            out.push((
                                lat,
                                lon,
                                v,
                                Pointing {
                                    yaw_rad,
                                    pitch_rad,
                                    roll_rad,
                                    mode,
                                },
                            ));
                        }
                    }
                }
            }
        }
        out
    }

    fn max_diff(a: DMat3, b: DMat3) -> f64 {
        (a - b)
            .to_cols_array()
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()))
    }

    fn wrap(a: f64) -> f64 {
        (a + PI).rem_euclid(2.0 * PI) - PI
    }

    #[test]
    fn every_pose_of_the_sweep_is_a_proper_rotation() {
        for (lat, lon, v, p) in sweep() {
            let m = camera_rotation(&EarthModel::Wgs84, lat, lon, v, &p);
            assert!(
                rotation_error(m) < 1e-14,
                "{p:?} at {lat}, {lon}: {}",
                rotation_error(m)
            );
            assert_orthonormal(m);
            // The view axis is off the nadir by |pitch| (mod 2π), whatever
            // the yaw and roll.
            let enu = Enu::at(lat, lon);
            let cos_off_nadir = (-m.z_axis).dot(-enu.up);
            assert!((cos_off_nadir - p.pitch_rad.cos()).abs() < 1e-12, "{p:?}");
        }
    }

    #[test]
    fn closed_form_up_vector_is_the_papers_away_from_the_nadir() {
        for (lat, lon, v) in sites() {
            let enu = Enu::at(lat, lon);
            for mode in MODES {
                let h0 = horizontal_reference(&enu, mode, v);
                for pitch in PITCHES.into_iter().chain([0.01, -0.01, 0.7, 2.0]) {
                    let (st, ct) = pitch.sin_cos();
                    let d0 = ct * -enu.up + st * h0;
                    let u0 = initial_up(enu.up, h0, pitch);
                    assert!(u0.dot(d0).abs() < 1e-15, "u0 ⟂ d0 at pitch {pitch}");
                    assert!((u0.length() - 1.0).abs() < 1e-15);
                    if st.abs() > 1e-3 {
                        // The paper's u0 = U − (U·d0)d0, normalised.
                        let paper = (enu.up - enu.up.dot(d0) * d0).normalize();
                        assert!((u0 - paper).length() < 1e-12, "pitch {pitch}");
                    }
                }
                // The limit at pitch 0 is H0; the numerical form is noise there.
                assert_eq!(initial_up(enu.up, h0, 0.0), h0);
            }
        }
    }

    #[test]
    fn pitch_exactly_zero_was_the_degenerate_case() {
        // The numerical form U − (U·d0)d0 at pitch 0 is 0 when |U|² rounds
        // to 1 and ±1e-16·U otherwise, which normalises to a vector along
        // the view axis: what made `rot_cam_to_ecef is not a rotation` stop
        // a run. Over a grid of sub-satellite points, find where.
        let mut degenerate = 0;
        for i in 0..60 {
            for j in 0..60 {
                let (lat, lon) = (-1.5 + 0.05 * f64::from(i), -3.1 + 0.103 * f64::from(j));
                let enu = Enu::at(lat, lon);
                let d0 = -enu.up;
                if let Some(n) = (enu.up - enu.up.dot(d0) * d0).try_normalize() {
                    if n.dot(d0).abs() > 0.5 {
                        degenerate += 1;
                    }
                }
                for mode in MODES {
                    let p = Pointing {
                        yaw_rad: 0.4,
                        roll_rad: -0.2,
                        mode,
                        ..Default::default()
                    };
                    let v = (enu.north + enu.east) * 7660.0;
                    let m = camera_rotation(&EarthModel::Wgs84, lat, lon, v, &p);
                    assert!(rotation_error(m) < 1e-14, "{lat}, {lon}");
                    assert!(((-m.z_axis) + enu.up).length() < 1e-15, "nadir");
                    // Yaw and roll both turn the image about the view axis.
                    let q = Pointing {
                        yaw_rad: 0.6,
                        roll_rad: 0.0,
                        ..p
                    };
                    let other = camera_rotation(&EarthModel::Wgs84, lat, lon, v, &q);
                    assert!(max_diff(m, other) < 1e-12);
                }
            }
        }
        assert!(
            degenerate > 100,
            "the numerical form degenerates at {degenerate} points"
        );
    }

    #[test]
    fn pointing_from_rotation_round_trips_the_sweep() {
        for (lat, lon, v, p) in sweep() {
            let m = camera_rotation(&EarthModel::Wgs84, lat, lon, v, &p);
            let q = pointing_from_rotation(lat, lon, v, m, p.mode).unwrap();
            assert_eq!(q.mode, p.mode);
            assert!((0.0..=PI).contains(&q.pitch_rad), "{q:?}");
            assert!(q.yaw_rad.abs() <= PI && q.roll_rad.abs() <= PI, "{q:?}");
            let back = camera_rotation(&EarthModel::Wgs84, lat, lon, v, &q);
            assert!(
                max_diff(m, back) < 1e-9,
                "{p:?} -> {q:?}: {}",
                max_diff(m, back)
            );
            let (sp, _) = p.pitch_rad.sin_cos();
            if sp > 1e-6 && p.pitch_rad > 0.0 && p.pitch_rad < PI {
                // Away from the nadir and zenith the pointing itself comes back.
                assert!(wrap(q.yaw_rad - p.yaw_rad).abs() < 1e-9, "{p:?} -> {q:?}");
                assert!((q.pitch_rad - p.pitch_rad).abs() < 1e-9, "{p:?} -> {q:?}");
                assert!(wrap(q.roll_rad - p.roll_rad).abs() < 1e-9, "{p:?} -> {q:?}");
            }
            if p.pitch_rad == 0.0 {
                assert_eq!((q.pitch_rad, q.roll_rad), (0.0, 0.0), "{p:?} -> {q:?}");
            }
        }
    }

    #[test]
    fn pointing_from_rotation_round_trips_arbitrary_rotations() {
        // Deterministic pseudo-random unit quaternions (a 64-bit LCG).
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let enu_up = |lat: f64, lon: f64| Enu::at(lat, lon).up;
        for (lat, lon, v) in sites() {
            for mode in MODES {
                for _ in 0..400 {
                    let q = glam::DQuat::from_xyzw(next(), next(), next(), next()).normalize();
                    let m = DMat3::from_quat(q);
                    let p = pointing_from_rotation(lat, lon, v, m, mode).unwrap();
                    let back = camera_rotation(&EarthModel::Wgs84, lat, lon, v, &p);
                    assert!(max_diff(m, back) < 1e-9, "{q:?}: {}", max_diff(m, back));
                }
                // The view axis exactly at the nadir and at the zenith, with
                // the image turned about it.
                for turn in [0.0, 0.8, -2.9] {
                    let base = camera_rotation(
                        &EarthModel::Wgs84,
                        lat,
                        lon,
                        v,
                        &Pointing {
                            mode,
                            ..Default::default()
                        },
                    );
                    for flip in [DMat3::IDENTITY, DMat3::from_rotation_x(PI)] {
                        let m = DMat3::from_axis_angle(enu_up(lat, lon), turn) * base * flip;
                        let p = pointing_from_rotation(lat, lon, v, m, mode).unwrap();
                        assert_eq!(p.roll_rad, 0.0);
                        let back = camera_rotation(&EarthModel::Wgs84, lat, lon, v, &p);
                        assert!(max_diff(m, back) < 1e-9, "turn {turn}: {p:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn pointing_from_rotation_refuses_what_is_not_a_rotation() {
        let (lat, lon, v) = sites()[0];
        let good = rot(Pointing {
            yaw_rad: 0.3,
            pitch_rad: 0.8,
            roll_rad: -0.1,
            ..Default::default()
        });
        let degenerate = DMat3::from_cols(good.z_axis, good.z_axis, good.z_axis);
        let mut nan = good;
        nan.x_axis.y = f64::NAN;
        for (what, m) in [
            ("scaled", good * 2.0),
            ("reflection", -good),
            ("degenerate", degenerate),
            ("NaN", nan),
        ] {
            let e = pointing_from_rotation(lat, lon, v, m, OrientationMode::North)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("rot_cam_to_ecef") && e.contains("not a rotation"),
                "{what}: {e}"
            );
            assert!(check_rotation(m, "x").is_err(), "{what}");
        }
        assert!(check_rotation(good, "x").is_ok());
    }

    #[test]
    fn rodrigues_matches_glam_axis_angle() {
        let k = DVec3::new(0.3, -0.5, 0.8).normalize();
        let a = rodrigues(k, 0.77);
        let b = DMat3::from_axis_angle(k, 0.77);
        for c in 0..3 {
            assert!((a.col(c) - b.col(c)).length() < 1e-12);
        }
    }
}
