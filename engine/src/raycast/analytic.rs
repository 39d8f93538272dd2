//! Analytic ray intersection with the sphere and the WGS84 ellipsoid (paper
//! eqs. 15–16), in f64.
//!
//! The ellipsoid x²/a² + y²/a² + z²/b² = 1 becomes the sphere |p'| = a when
//! z is scaled by a/b. The scaling is linear, so the ray parameter t is the
//! same in both spaces: we solve in the scaled space and evaluate the hit
//! point on the unscaled ray.
//!
//! The quadratic a t² + 2 b' t + c = 0 is solved in its cancellation-free form
//! q = −(b' + sign(b')·√(b'² − a c)), roots q/a and c/q: for a camera 420 km
//! above the surface the textbook (−b − √disc)/2a loses about half of the
//! significant digits of the near root on oblique rays.

use glam::DVec3;

use crate::earth::EarthModel;

/// An ellipsoid of revolution centred at the origin, stored as the sphere
/// radius and the z scale that map it onto a sphere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Quadric {
    /// Equatorial semi-axis, metres (the sphere radius in scaled space).
    pub radius_m: f64,
    /// a / b: multiply z by this to turn the ellipsoid into the sphere.
    pub z_scale: f64,
}

impl Quadric {
    /// The model's surface raised by `height_m`: semi-axes (a + h, b + h).
    ///
    /// On the sphere this is exact. On WGS84 the surface of constant
    /// geodetic height h is not an ellipsoid; the one with semi-axes
    /// (a + h, b + h) touches it at the equator and the poles and departs from
    /// it by at most 1.6 cm for |h| ≤ 11 km (second order in the flattening;
    /// `raised_ellipsoid_matches_geodetic_height` measures it).
    pub fn raised(earth: &EarthModel, height_m: f64) -> Quadric {
        let (a, b) = earth.semi_axes_m();
        Quadric {
            radius_m: a + height_m,
            z_scale: (a + height_m) / (b + height_m),
        }
    }

    /// A vector mapped into the scaled (spherical) space.
    #[inline(always)]
    pub fn scale(&self, v: DVec3) -> DVec3 {
        DVec3::new(v.x, v.y, v.z * self.z_scale)
    }

    /// `c` of the quadratic for an origin already in scaled space:
    /// |o'|² − r², written as a product to avoid cancellation near the surface.
    #[inline(always)]
    pub fn c_term(&self, o_scaled: DVec3) -> f64 {
        let len = o_scaled.length();
        (len - self.radius_m) * (len + self.radius_m)
    }

    /// Both roots (t_near ≤ t_far) of |o' + t d'|² = r², or `None` when the
    /// line misses (negative discriminant). `d` need not be unit length;
    /// t is in units of |d|.
    #[inline]
    pub fn roots(&self, origin: DVec3, dir: DVec3) -> Option<(f64, f64)> {
        let o = self.scale(origin);
        let d = self.scale(dir);
        solve_stable(d.length_squared(), o.dot(d), self.c_term(o))
    }

    /// The smallest t > 0 where the ray enters or leaves the surface.
    #[inline]
    pub fn nearest_positive(&self, origin: DVec3, dir: DVec3) -> Option<f64> {
        let (t0, t1) = self.roots(origin, dir)?;
        if t0 > 0.0 {
            Some(t0)
        } else if t1 > 0.0 {
            Some(t1)
        } else {
            None
        }
    }
}

/// Roots of a t² + 2 bh t + c = 0 (note the half coefficient bh), sorted,
/// without cancellation. `None` when there is no real root or a = 0.
#[inline(always)]
pub(crate) fn solve_stable(a: f64, bh: f64, c: f64) -> Option<(f64, f64)> {
    let disc = bh * bh - a * c;
    if !(disc >= 0.0) || a <= 0.0 {
        return None;
    }
    let s = disc.sqrt();
    // q = −(bh + sign(bh)·s); |q| is a sum of same-signed terms.
    let q = -(bh + s.copysign(bh));
    if q == 0.0 {
        // bh = 0 and disc = 0, hence c = 0: the origin is on the surface and
        // the ray is tangent there; the double root is t = 0.
        return Some((0.0, 0.0));
    }
    let (r0, r1) = (q / a, c / q);
    Some(if r0 <= r1 { (r0, r1) } else { (r1, r0) })
}

/// First point where the ray from `origin_ecef_m` along `dir_ecef` (any
/// length) meets the model's surface, ECEF metres; `None` when it misses or
/// the surface is behind the origin.
///
/// A ray from inside the Earth returns the exit point. A ray whose origin
/// lies on the surface returns the far root if that one is in front.
pub fn intersect(earth: &EarthModel, origin_ecef_m: DVec3, dir_ecef: DVec3) -> Option<DVec3> {
    intersect_height(earth, origin_ecef_m, dir_ecef, 0.0)
}

/// As [`intersect`], for the surface raised by `height_m` (negative lowers
/// it): the sphere of radius R + h, or the ellipsoid with semi-axes
/// (a + h, b + h) (within 1.6 cm of constant geodetic height h for
/// |h| ≤ 11 km).
/// Used to bracket terrain between its lowest and highest point.
pub fn intersect_height(
    earth: &EarthModel,
    origin_ecef_m: DVec3,
    dir_ecef: DVec3,
    height_m: f64,
) -> Option<DVec3> {
    let t = Quadric::raised(earth, height_m).nearest_positive(origin_ecef_m, dir_ecef)?;
    Some(origin_ecef_m + t * dir_ecef)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::earth::{Enu, Geodetic, WGS84_A_M, WGS84_B_M};

    const ISS_ALT_M: f64 = 420_000.0;

    fn models() -> [EarthModel; 2] {
        [EarthModel::PAPER_SPHERE, EarthModel::Wgs84]
    }

    /// Implicit-surface residual converted to metres along the normal.
    fn residual_m(earth: &EarthModel, p: DVec3) -> f64 {
        let (a, b) = earth.semi_axes_m();
        let s = DVec3::new(p.x, p.y, p.z * a / b);
        // |s| − a is the distance in scaled space; along the normal the scale
        // changes lengths by at most a/b − 1 ≈ 0.3 %, irrelevant at mm level.
        s.length() - a
    }

    #[test]
    fn oblique_rays_from_iss_altitude_hit_the_surface_within_a_millimetre() {
        for earth in models() {
            for &lat in &[-75.0, -30.0, 0.0, 19.2, 45.0, 51.6, 88.0] {
                for &lon in &[-170.0, -98.7, 0.0, 12.0, 140.0] {
                    let g = Geodetic::from_degrees(lat, lon, ISS_ALT_M);
                    let o = earth.to_ecef(g);
                    let enu = Enu::at(g.lat_rad, g.lon_rad);
                    // Off-nadir angles up to 65° (the limb is at about 70°).
                    for &off_deg in &[0.0f64, 10.0, 30.0, 50.0, 65.0] {
                        for &az_deg in &[0.0f64, 77.0, 200.0] {
                            let (so, co) = off_deg.to_radians().sin_cos();
                            let (sa, ca) = az_deg.to_radians().sin_cos();
                            let d = -enu.up * co + (enu.north * ca + enu.east * sa) * so;
                            let p = intersect(&earth, o, d).expect("ray towards the Earth hits");
                            let r = residual_m(&earth, p);
                            assert!(r.abs() < 1e-3, "{earth:?} {lat} {lon} off {off_deg}: {r} m");
                            // The hit is in front of the camera.
                            assert!((p - o).dot(d) > 0.0);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn nadir_ray_hits_the_subpoint() {
        for earth in models() {
            for &lat in &[-60.0, 0.0, 33.3, 51.6] {
                let g = Geodetic::from_degrees(lat, 42.0, ISS_ALT_M);
                let o = earth.to_ecef(g);
                let p = intersect(&earth, o, -earth.up(g.lat_rad, g.lon_rad) * 3.0).unwrap();
                let sub = earth.to_ecef(Geodetic { height_m: 0.0, ..g });
                assert!(
                    (p - sub).length() < 1e-3,
                    "{earth:?} {lat}: {} m",
                    (p - sub).length()
                );
                assert!(((p - o).length() - ISS_ALT_M).abs() < 1e-3);
            }
        }
    }

    #[test]
    fn rays_pointing_away_or_past_the_earth_miss() {
        for earth in models() {
            let g = Geodetic::from_degrees(10.0, 20.0, ISS_ALT_M);
            let o = earth.to_ecef(g);
            let up = earth.up(g.lat_rad, g.lon_rad);
            assert!(intersect(&earth, o, up).is_none(), "zenith");
            assert!(
                intersect(&earth, o, Enu::at(g.lat_rad, g.lon_rad).east).is_none(),
                "horizontal"
            );
            assert!(
                intersect(&earth, o, DVec3::ZERO).is_none(),
                "zero direction"
            );
        }
    }

    #[test]
    fn limb_rays_just_inside_hit_and_just_outside_miss() {
        // Sphere: the tangent from altitude H touches at off-nadir angle
        // asin(R / (R + H)). Aim the ray so that its closest approach to the
        // centre is R ∓ 1 m.
        let r = crate::earth::SPHERE_RADIUS_M;
        let earth = EarthModel::PAPER_SPHERE;
        let o = DVec3::new(r + ISS_ALT_M, 0.0, 0.0);
        for (miss_m, should_hit) in [(-1.0, true), (1.0, false), (-0.01, true), (0.01, false)] {
            let s = (r + miss_m) / (r + ISS_ALT_M);
            let d = DVec3::new(-(1.0 - s * s).sqrt(), s, 0.0);
            let hit = intersect(&earth, o, d);
            assert_eq!(hit.is_some(), should_hit, "closest approach R{miss_m:+} m");
            if let Some(p) = hit {
                assert!((p.length() - r).abs() < 1e-3, "{}", p.length() - r);
                // Grazing: the hit is close to the tangent point at distance √((R+H)² − R²).
                let tangent = ((r + ISS_ALT_M).powi(2) - r * r).sqrt();
                assert!(((p - o).length() - tangent).abs() < 5_000.0);
            }
        }
        // Ellipsoid: a tangent ray along +y from a point over the pole grazes
        // the polar radius b in the scaled problem's terms. Scan the limb
        // over the equator in the x–z plane instead: the closest approach
        // of the ray x = a ∓ 1 m, moving along z, decides.
        let earth = EarthModel::Wgs84;
        for (dx, should_hit) in [(-1.0, true), (1.0, false)] {
            let o = DVec3::new(WGS84_A_M + dx, 0.0, WGS84_B_M + ISS_ALT_M);
            let hit = intersect(&earth, o, DVec3::new(0.0, 0.0, -1.0));
            assert_eq!(hit.is_some(), should_hit, "x = a{dx:+} m");
            if let Some(p) = hit {
                assert!(residual_m(&earth, p).abs() < 1e-3);
            }
        }
    }

    #[test]
    fn ray_from_inside_returns_the_exit_point() {
        for earth in models() {
            let p = intersect(&earth, DVec3::ZERO, DVec3::new(0.0, 0.0, 2.0)).unwrap();
            let (_, b) = earth.semi_axes_m();
            assert!((p.z - b).abs() < 1e-6);
        }
    }

    #[test]
    fn stable_roots_match_textbook_formula_where_it_is_well_conditioned() {
        // a t² + 2bh t + c with well separated roots 3 and −5: t² + 2t − 15.
        let (t0, t1) = solve_stable(1.0, 1.0, -15.0).unwrap();
        assert!((t0 + 5.0).abs() < 1e-12 && (t1 - 3.0).abs() < 1e-12);
        assert!(solve_stable(1.0, 0.0, 1.0).is_none());
        // Near root of an ill-conditioned case: c tiny relative to bh².
        let (t0, _) = solve_stable(1.0, -1e8, 1.0).unwrap();
        assert!((t0 - 5e-9).abs() < 1e-22, "{t0}");
    }

    #[test]
    fn raised_ellipsoid_matches_geodetic_height() {
        // Distance between the point at geodetic height h and the ellipsoid
        // (a + h, b + h), along the ray from the centre.
        let mut worst: f64 = 0.0;
        for &h in &[-11_000.0, -500.0, 0.0, 3_000.0, 9_000.0] {
            let q = Quadric::raised(&EarthModel::Wgs84, h);
            for i in 0..=90 {
                let g = Geodetic::from_degrees(i as f64, 0.0, h);
                let p = EarthModel::Wgs84.to_ecef(g);
                let t = q.nearest_positive(DVec3::ZERO, p.normalize()).unwrap();
                worst = worst.max((t - p.length()).abs());
            }
        }
        eprintln!("worst departure {worst} m");
        assert!(worst < 0.02, "worst departure {worst} m");
    }

    #[test]
    fn raised_surface_moves_the_nadir_hit_by_the_height() {
        for earth in models() {
            let g = Geodetic::from_degrees(45.0, 7.0, ISS_ALT_M);
            let o = earth.to_ecef(g);
            let down = -earth.up(g.lat_rad, g.lon_rad);
            let p0 = intersect(&earth, o, down).unwrap();
            let p1 = intersect_height(&earth, o, down, 4_000.0).unwrap();
            // Exact on the sphere; within the (a + h, b + h) approximation
            // (0.6 cm at 4 km) on WGS84.
            assert!(((p0 - p1).length() - 4_000.0).abs() < 0.01);
            let h = earth.to_geodetic(p1).height_m;
            assert!((h - 4_000.0).abs() < 0.01, "{h}");
        }
    }
}
