//! Shapes of the Earth and conversions between Earth-fixed frames.
//!
//! Conventions (stated once, used everywhere):
//! - `ecef`: Earth-centred, Earth-fixed Cartesian coordinates in **metres**
//!   (x towards lat 0 / lon 0, z towards the north pole), `glam::DVec3`.
//! - [`Geodetic`]: latitude and longitude in **radians**, height in metres
//!   above the model's surface. Longitudes are wrapped to (−π, π].
//! - On [`EarthModel::Sphere`] (the paper's reference mode, R = 6371 km)
//!   latitude is the spherical (geocentric) one and
//!   `x = r (cosφ cosλ, cosφ sinλ, sinφ)` (paper eq. 2).
//!   On [`EarthModel::Wgs84`] latitude is geodetic (the ellipsoid normal).

use glam::DVec3;

/// Mean Earth radius used by the paper, metres.
pub const SPHERE_RADIUS_M: f64 = 6_371_000.0;
/// WGS84 semi-major axis, metres.
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// WGS84 semi-minor axis, metres.
pub const WGS84_B_M: f64 = WGS84_A_M * (1.0 - WGS84_F);

/// A point given by latitude/longitude (radians) and height (metres).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Geodetic {
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub height_m: f64,
}

impl Geodetic {
    /// From degrees and metres (for the edges of the program: CLI, files).
    pub fn from_degrees(lat_deg: f64, lon_deg: f64, height_m: f64) -> Self {
        Geodetic {
            lat_rad: lat_deg.to_radians(),
            lon_rad: lon_deg.to_radians(),
            height_m,
        }
    }
    pub fn lat_deg(&self) -> f64 {
        self.lat_rad.to_degrees()
    }
    pub fn lon_deg(&self) -> f64 {
        self.lon_rad.to_degrees()
    }
}

/// The local North–East–Up frame at a point (paper eqs. 4–6), unit vectors in ECEF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Enu {
    pub east: DVec3,
    pub north: DVec3,
    pub up: DVec3,
}

impl Enu {
    /// The frame at latitude/longitude (radians) of the model's normal.
    pub fn at(lat_rad: f64, lon_rad: f64) -> Self {
        let (sp, cp) = lat_rad.sin_cos();
        let (sl, cl) = lon_rad.sin_cos();
        Enu {
            up: DVec3::new(cp * cl, cp * sl, sp),
            east: DVec3::new(-sl, cl, 0.0),
            north: DVec3::new(-sp * cl, -sp * sl, cp),
        }
    }
}

/// The surface the rays hit and the latitudes are measured on.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum EarthModel {
    /// A sphere of the given radius (the paper's mode: 6 371 000 m).
    Sphere { radius_m: f64 },
    /// The WGS84 ellipsoid.
    Wgs84,
}

impl Default for EarthModel {
    fn default() -> Self {
        EarthModel::Wgs84
    }
}

impl EarthModel {
    /// The paper's reference sphere.
    pub const PAPER_SPHERE: EarthModel = EarthModel::Sphere {
        radius_m: SPHERE_RADIUS_M,
    };

    /// Equatorial and polar semi-axes (a, b) in metres.
    pub fn semi_axes_m(&self) -> (f64, f64) {
        match *self {
            EarthModel::Sphere { radius_m } => (radius_m, radius_m),
            EarthModel::Wgs84 => (WGS84_A_M, WGS84_B_M),
        }
    }

    /// Geodetic (or spherical) coordinates → ECEF metres.
    pub fn to_ecef(&self, g: Geodetic) -> DVec3 {
        let (sp, cp) = g.lat_rad.sin_cos();
        let (sl, cl) = g.lon_rad.sin_cos();
        match *self {
            EarthModel::Sphere { radius_m } => {
                let r = radius_m + g.height_m;
                DVec3::new(r * cp * cl, r * cp * sl, r * sp)
            }
            EarthModel::Wgs84 => {
                let e2 = WGS84_F * (2.0 - WGS84_F);
                let n = WGS84_A_M / (1.0 - e2 * sp * sp).sqrt();
                DVec3::new(
                    (n + g.height_m) * cp * cl,
                    (n + g.height_m) * cp * sl,
                    (n * (1.0 - e2) + g.height_m) * sp,
                )
            }
        }
    }

    /// ECEF metres → geodetic (or spherical) coordinates.
    ///
    /// WGS84 uses Bowring's method with two refinements, which is accurate to
    /// well below a millimetre from the surface up to the ISS altitude.
    pub fn to_geodetic(&self, p: DVec3) -> Geodetic {
        let lon = p.y.atan2(p.x);
        let rho = (p.x * p.x + p.y * p.y).sqrt();
        match *self {
            EarthModel::Sphere { radius_m } => Geodetic {
                lat_rad: p.z.atan2(rho),
                lon_rad: lon,
                height_m: p.length() - radius_m,
            },
            EarthModel::Wgs84 => {
                let a = WGS84_A_M;
                let b = WGS84_B_M;
                let e2 = WGS84_F * (2.0 - WGS84_F);
                let ep2 = (a * a - b * b) / (b * b);
                // Bowring's initial parametric latitude, then two Newton-like refinements.
                let mut beta = (a * p.z).atan2(b * rho);
                let mut lat = 0.0;
                for _ in 0..2 {
                    let (sb, cb) = beta.sin_cos();
                    lat = (p.z + ep2 * b * sb * sb * sb).atan2(rho - e2 * a * cb * cb * cb);
                    beta = ((1.0 - WGS84_F) * lat.sin()).atan2(lat.cos());
                }
                let (sp, cp) = lat.sin_cos();
                let n = a / (1.0 - e2 * sp * sp).sqrt();
                // Height from whichever of rho and z is better conditioned.
                let h = if cp.abs() > 0.1 {
                    rho / cp - n
                } else {
                    p.z / sp - n * (1.0 - e2)
                };
                Geodetic {
                    lat_rad: lat,
                    lon_rad: lon,
                    height_m: h,
                }
            }
        }
    }

    /// Latitude/longitude of a point known to lie on the model's surface
    /// (height 0), from the surface normal: exact and cheaper than
    /// [`EarthModel::to_geodetic`]. This is the ray caster's per-pixel path.
    #[inline]
    pub fn surface_lat_lon(&self, p: DVec3) -> (f64, f64) {
        let lon = p.y.atan2(p.x);
        let rho = (p.x * p.x + p.y * p.y).sqrt();
        let lat = match *self {
            EarthModel::Sphere { .. } => p.z.atan2(rho),
            EarthModel::Wgs84 => {
                // Normal of x²/a² + y²/a² + z²/b² = 1 is (x/a², y/a², z/b²).
                let k = (WGS84_A_M * WGS84_A_M) / (WGS84_B_M * WGS84_B_M);
                (p.z * k).atan2(rho)
            }
        };
        (lat, lon)
    }

    /// Unit outward normal at a latitude/longitude (eq. 4's U on the sphere).
    pub fn up(&self, lat_rad: f64, lon_rad: f64) -> DVec3 {
        Enu::at(lat_rad, lon_rad).up
    }

    /// The point below `p` on the surface: sub-satellite point and height.
    pub fn subpoint(&self, p_ecef_m: DVec3) -> Geodetic {
        self.to_geodetic(p_ecef_m)
    }
}

/// Great-circle distance in metres on the paper's sphere between two points
/// (haversine), for residuals and filters.
pub fn haversine_m(lat1_rad: f64, lon1_rad: f64, lat2_rad: f64, lon2_rad: f64) -> f64 {
    let dlat = lat2_rad - lat1_rad;
    let dlon = lon2_rad - lon1_rad;
    let h =
        (dlat * 0.5).sin().powi(2) + lat1_rad.cos() * lat2_rad.cos() * (dlon * 0.5).sin().powi(2);
    2.0 * SPHERE_RADIUS_M * h.sqrt().min(1.0).asin()
}

/// Wrap an angle in radians to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut x = a % two_pi;
    if x <= -std::f64::consts::PI {
        x += two_pi;
    } else if x > std::f64::consts::PI {
        x -= two_pi;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wgs84_round_trip_surface_to_iss_altitude() {
        for &lat in &[-89.9, -60.0, -10.0, 0.0, 0.5, 35.5, 51.6, 89.99] {
            for &lon in &[-179.9, -90.0, 0.0, 10.0, 136.7, 180.0] {
                for &h in &[-400.0, 0.0, 2_000.0, 420_000.0] {
                    let g = Geodetic::from_degrees(lat, lon, h);
                    let p = EarthModel::Wgs84.to_ecef(g);
                    let back = EarthModel::Wgs84.to_geodetic(p);
                    let q = EarthModel::Wgs84.to_ecef(back);
                    assert!(
                        (p - q).length() < 1e-3,
                        "{lat} {lon} {h}: {}",
                        (p - q).length()
                    );
                    assert!((back.height_m - h).abs() < 1e-3);
                }
            }
        }
    }

    #[test]
    fn surface_lat_lon_matches_full_conversion() {
        for &lat in &[-70.0, -20.0, 0.0, 45.0, 80.0] {
            let g = Geodetic::from_degrees(lat, 33.0, 0.0);
            for m in [EarthModel::Wgs84, EarthModel::PAPER_SPHERE] {
                let (la, lo) = m.surface_lat_lon(m.to_ecef(g));
                assert!((la - g.lat_rad).abs() < 1e-12);
                assert!((lo - g.lon_rad).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn enu_is_orthonormal_and_right_handed() {
        let f = Enu::at(0.7, -2.1);
        assert!((f.east.length() - 1.0).abs() < 1e-15);
        assert!(f.east.dot(f.north).abs() < 1e-15);
        assert!((f.east.cross(f.north) - f.up).length() < 1e-15);
    }

    #[test]
    fn sphere_is_paper_eq2() {
        let g = Geodetic::from_degrees(30.0, 60.0, 0.0);
        let p = EarthModel::PAPER_SPHERE.to_ecef(g);
        let r = SPHERE_RADIUS_M;
        let e = DVec3::new(
            r * 30f64.to_radians().cos() * 60f64.to_radians().cos(),
            r * 30f64.to_radians().cos() * 60f64.to_radians().sin(),
            r * 30f64.to_radians().sin(),
        );
        assert!((p - e).length() < 1e-6);
    }

    #[test]
    fn haversine_one_degree_of_latitude() {
        let d = haversine_m(0.0, 0.0, 1f64.to_radians(), 0.0);
        assert!((d - 111_194.9).abs() < 1.0);
    }
}
