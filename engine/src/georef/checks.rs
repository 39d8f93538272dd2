//! The checks a GCP list must pass before it is warped (the reference
//! pipeline's, DESIGN §3, plus two it leaves to GDAL's failure modes):
//!
//! 1. every coordinate finite, latitudes in [−90°, 90°], longitudes in
//!    [−540°, 540°] (unwrapped longitudes may leave ±180°);
//! 2. at least [`CheckOptions::min_gcps`] (6) distinct source positions;
//! 3. a span under [`CheckOptions::max_span_deg`] (60°) in latitude and in
//!    longitude;
//! 4. not (nearly) collinear, in the image and on the ground: the ratio of
//!    the principal standard deviations (minor / major axis of the points'
//!    covariance ellipse) is at least [`CheckOptions::min_spread_ratio`]; a
//!    thin strip of points determines the spline only along itself;
//! 5. an output grid of at most [`crate::warp::MAX_OUTPUT_SIDE_PX`] a side
//!    ([`check_output_grid`], which needs the photo size).
//!
//! Each failure is its own [`GcpCheckError`] variant with a stable
//! [`GcpCheckError::status`] code, which the pipeline turns into a
//! per-frame status; `From<GcpCheckError> for Error` keeps the code at the
//! start of the message.

use crate::warp::{self, Gcp, GeoGrid};
use crate::{Error, Result};

/// Thresholds of the checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CheckOptions {
    /// Fewest distinct GCPs (the reference pipeline's 6).
    pub min_gcps: usize,
    /// Largest span in latitude and in longitude, degrees (exclusive: a
    /// span equal to it is refused, as in the reference pipeline).
    pub max_span_deg: f64,
    /// Smallest minor/major ratio of the principal standard deviations of
    /// the points, in the image and on the ground (longitude scaled by the
    /// cosine of the mean latitude).
    pub min_spread_ratio: f64,
}

impl Default for CheckOptions {
    fn default() -> Self {
        CheckOptions {
            min_gcps: 6,
            max_span_deg: 60.0,
            min_spread_ratio: 0.01,
        }
    }
}

/// Why a GCP list cannot be warped.
#[derive(Clone, Debug, PartialEq)]
pub enum GcpCheckError {
    /// A coordinate is NaN or infinite. `index` counts from 0.
    NonFinite {
        index: usize,
        field: &'static str,
        value: f64,
    },
    /// A latitude beyond a pole or a longitude beyond ±540°.
    OutOfRange {
        index: usize,
        field: &'static str,
        value: f64,
    },
    /// Fewer distinct source positions than required.
    TooFew { distinct: usize, min: usize },
    /// The GCPs span `span_deg` or more of `axis` ("latitude" / "longitude").
    SpanTooLarge {
        axis: &'static str,
        span_deg: f64,
        max_deg: f64,
    },
    /// The points lie (nearly) on a line in `space` ("image" / "ground").
    Collinear {
        space: &'static str,
        spread_ratio: f64,
        min_ratio: f64,
    },
    /// The output grid would exceed the size limit.
    OutputTooLarge { message: String },
    /// The spline cannot be fitted or gives no usable footprint.
    Unfittable { message: String },
}

impl GcpCheckError {
    /// A stable machine-readable code for per-frame status lines.
    pub fn status(&self) -> &'static str {
        match self {
            GcpCheckError::NonFinite { .. } => "non_finite_gcp",
            GcpCheckError::OutOfRange { .. } => "gcp_out_of_range",
            GcpCheckError::TooFew { .. } => "too_few_gcps",
            GcpCheckError::SpanTooLarge { .. } => "gcp_span_too_large",
            GcpCheckError::Collinear { .. } => "collinear_gcps",
            GcpCheckError::OutputTooLarge { .. } => "output_too_large",
            GcpCheckError::Unfittable { .. } => "gcps_unfittable",
        }
    }
}

impl std::fmt::Display for GcpCheckError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GcpCheckError::NonFinite {
                index,
                field,
                value,
            } => write!(f, "GCP {} has a non-finite {field} ({value})", index + 1),
            GcpCheckError::OutOfRange {
                index,
                field,
                value,
            } => write!(f, "GCP {} has {field} {value}°, out of range", index + 1),
            GcpCheckError::TooFew { distinct, min } => write!(
                f,
                "{distinct} distinct GCPs, at least {min} are needed to warp"
            ),
            GcpCheckError::SpanTooLarge {
                axis,
                span_deg,
                max_deg,
            } => write!(
                f,
                "the GCPs span {span_deg:.2}° of {axis}, the limit is < {max_deg}° (mismatched points?)"
            ),
            GcpCheckError::Collinear {
                space,
                spread_ratio,
                min_ratio,
            } => write!(
                f,
                "the GCPs are (nearly) collinear in the {space}: spread ratio {spread_ratio:.2e} < {min_ratio}"
            ),
            GcpCheckError::OutputTooLarge { message } => write!(f, "{message}"),
            GcpCheckError::Unfittable { message } => {
                write!(f, "no spline through the GCPs: {message}")
            }
        }
    }
}

impl std::error::Error for GcpCheckError {}

impl From<GcpCheckError> for Error {
    fn from(e: GcpCheckError) -> Self {
        let message = format!("{}: {e}", e.status());
        match e {
            GcpCheckError::OutputTooLarge { .. } => Error::Limits { message },
            _ => Error::param("gcps", message),
        }
    }
}

/// What the checks measured on an accepted list.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CheckSummary {
    pub distinct: usize,
    pub lat_span_deg: f64,
    pub lon_span_deg: f64,
    pub image_spread_ratio: f64,
    pub ground_spread_ratio: f64,
}

/// Minor/major ratio of the principal standard deviations of 2-D points
/// (0 for fewer than 2 points or coincident points).
pub fn spread_ratio(points: impl Iterator<Item = (f64, f64)> + Clone) -> f64 {
    let n = points.clone().count() as f64;
    if n < 2.0 {
        return 0.0;
    }
    let (mx, my) = points
        .clone()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (x, y) in points {
        let (dx, dy) = (x - mx, y - my);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    // Eigenvalues of [[sxx, sxy], [sxy, syy]].
    let tr = sxx + syy;
    let disc = ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt();
    let (l_max, l_min) = (0.5 * (tr + disc), (0.5 * (tr - disc)).max(0.0));
    if l_max <= 0.0 {
        return 0.0;
    }
    (l_min / l_max).sqrt()
}

/// Checks 1–4 of the module docs.
pub fn check_gcps(gcps: &[Gcp], opts: &CheckOptions) -> Result<CheckSummary, GcpCheckError> {
    for (index, g) in gcps.iter().enumerate() {
        for (field, value) in [
            ("pixel", g.pixel),
            ("line", g.line),
            ("longitude", g.lon_deg),
            ("latitude", g.lat_deg),
        ] {
            if !value.is_finite() {
                return Err(GcpCheckError::NonFinite {
                    index,
                    field,
                    value,
                });
            }
        }
        if g.lat_deg.abs() > 90.0 {
            return Err(GcpCheckError::OutOfRange {
                index,
                field: "latitude",
                value: g.lat_deg,
            });
        }
        if g.lon_deg.abs() > 540.0 {
            return Err(GcpCheckError::OutOfRange {
                index,
                field: "longitude",
                value: g.lon_deg,
            });
        }
    }
    let mut keys: Vec<(u64, u64)> = gcps
        .iter()
        .map(|g| (g.pixel.to_bits(), g.line.to_bits()))
        .collect();
    keys.sort_unstable();
    keys.dedup();
    let distinct = keys.len();
    if distinct < opts.min_gcps {
        return Err(GcpCheckError::TooFew {
            distinct,
            min: opts.min_gcps,
        });
    }
    let span = |f: fn(&Gcp) -> f64| {
        let (lo, hi) = gcps
            .iter()
            .map(f)
            .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        hi - lo
    };
    let lat_span_deg = span(|g| g.lat_deg);
    let lon_span_deg = span(|g| g.lon_deg);
    for (axis, span_deg) in [("latitude", lat_span_deg), ("longitude", lon_span_deg)] {
        if span_deg >= opts.max_span_deg {
            return Err(GcpCheckError::SpanTooLarge {
                axis,
                span_deg,
                max_deg: opts.max_span_deg,
            });
        }
    }
    let image_spread_ratio = spread_ratio(gcps.iter().map(|g| (g.pixel, g.line)));
    let lat_mean = gcps.iter().map(|g| g.lat_deg).sum::<f64>() / gcps.len() as f64;
    let k = lat_mean.to_radians().cos();
    let ground_spread_ratio = spread_ratio(gcps.iter().map(|g| (g.lon_deg * k, g.lat_deg)));
    for (space, spread_ratio) in [
        ("image", image_spread_ratio),
        ("ground", ground_spread_ratio),
    ] {
        if spread_ratio < opts.min_spread_ratio {
            return Err(GcpCheckError::Collinear {
                space,
                spread_ratio,
                min_ratio: opts.min_spread_ratio,
            });
        }
    }
    Ok(CheckSummary {
        distinct,
        lat_span_deg,
        lon_span_deg,
        image_spread_ratio,
        ground_spread_ratio,
    })
}

/// Check 5: the output grid [`warp::suggest_output_grid_from`] chooses for
/// a `image_w × image_h` photo with the forward spline (source pixel →
/// lon/lat) fitted to the GCPs with `lambda`; the grid, or why there is none.
pub fn check_output_grid(
    gcps: &[Gcp],
    image_w: u32,
    image_h: u32,
    lambda: f64,
) -> Result<(GeoGrid, warp::Tps), GcpCheckError> {
    let forward = warp::fit_image_to_ground(gcps, lambda)
        .map_err(|e| GcpCheckError::Unfittable {
            message: e.to_string(),
        })?
        .tps;
    match warp::suggest_output_grid_from(&forward, image_w, image_h) {
        Ok(grid) => Ok((grid, forward)),
        Err(Error::Limits { message }) => Err(GcpCheckError::OutputTooLarge { message }),
        Err(e) => Err(GcpCheckError::Unfittable {
            message: e.to_string(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::warp::synthetic::SyntheticCamera;

    fn good() -> Vec<Gcp> {
        SyntheticCamera::peer().scaled(0.25).gcps(40, 5)
    }

    #[test]
    fn a_normal_list_passes() {
        let s = check_gcps(&good(), &CheckOptions::default()).unwrap();
        assert_eq!(s.distinct, 40);
        // The peer footprint is ~680 x 420 km: a few degrees.
        assert!(s.lat_span_deg > 1.0 && s.lat_span_deg < 8.0, "{s:?}");
        assert!(s.image_spread_ratio > 0.3, "{s:?}");
        let cam = SyntheticCamera::peer().scaled(0.25);
        let (grid, _) = check_output_grid(&good(), cam.width, cam.height, 0.0).unwrap();
        assert!(grid.width > 100 && grid.width < 5000, "{grid:?}");
    }

    #[test]
    fn each_failure_has_its_own_status() {
        let opts = CheckOptions::default();
        let status = |g: &[Gcp]| check_gcps(g, &opts).unwrap_err().status();

        let mut g = good();
        g[7].lon_deg = f64::NAN;
        let e = check_gcps(&g, &opts).unwrap_err();
        assert_eq!(e.status(), "non_finite_gcp");
        assert!(e.to_string().contains("GCP 8") && e.to_string().contains("longitude"));

        let mut g = good();
        g[2].lat_deg = 91.0;
        assert_eq!(status(&g), "gcp_out_of_range");

        // Five distinct points, the sixth a duplicate: too few.
        let mut g: Vec<Gcp> = good().into_iter().take(5).collect();
        g.push(g[0]);
        let e = check_gcps(&g, &opts).unwrap_err();
        assert_eq!(
            e,
            GcpCheckError::TooFew {
                distinct: 5,
                min: 6
            }
        );
        assert!(e.to_string().contains("at least 6"));

        let mut g = good();
        g[0].lat_deg = g[1].lat_deg + 60.0;
        if g[0].lat_deg > 90.0 {
            g[0].lat_deg = g[1].lat_deg - 60.0;
        }
        assert_eq!(status(&g), "gcp_span_too_large");
        let mut g = good();
        g[0].lon_deg += 70.0;
        let e = check_gcps(&g, &opts).unwrap_err();
        assert!(e.to_string().contains("longitude"), "{e}");

        // All on a line in the image (ground positions still spread).
        let mut g = good();
        for (i, p) in g.iter_mut().enumerate() {
            p.pixel = 10.0 + 20.0 * i as f64;
            p.line = 3.0 + 10.0 * i as f64 + 1e-3 * (i % 2) as f64;
        }
        let e = check_gcps(&g, &opts).unwrap_err();
        assert_eq!(e.status(), "collinear_gcps");
        assert!(e.to_string().contains("image"), "{e}");
        // Collinear on the ground only.
        let mut g = good();
        for (i, p) in g.iter_mut().enumerate() {
            p.lon_deg = 10.0 + 0.01 * i as f64;
            p.lat_deg = 45.0 + 0.02 * i as f64;
        }
        let e = check_gcps(&g, &opts).unwrap_err();
        assert!(e.to_string().contains("ground"), "{e}");

        // Into the crate error: the code stays in the message.
        let e: Error = GcpCheckError::TooFew {
            distinct: 2,
            min: 6,
        }
        .into();
        assert!(e.to_string().contains("too_few_gcps"), "{e}");
        let e: Error = GcpCheckError::OutputTooLarge {
            message: "x".into(),
        }
        .into();
        assert!(matches!(e, Error::Limits { .. }));
    }

    #[test]
    fn absurd_output_grids_are_output_too_large() {
        // Tiny pixel steps along x, 50° of latitude along y (as in warp's test),
        // plus more points so the list passes checks 1–4.
        let mut g = Vec::new();
        for j in 0..3 {
            for i in 0..3 {
                g.push(Gcp {
                    pixel: 50.0 * f64::from(i),
                    line: 50.0 * f64::from(j),
                    lon_deg: 5e-6 * f64::from(i) + 1e-7 * f64::from(j),
                    lat_deg: 10.0 - 25.0 * f64::from(j) + 1e-6 * f64::from(i),
                });
            }
        }
        let opts = CheckOptions {
            min_spread_ratio: 0.0,
            ..CheckOptions::default()
        };
        check_gcps(&g, &opts).unwrap();
        let e = check_output_grid(&g, 100, 100, 0.0).unwrap_err();
        assert_eq!(e.status(), "output_too_large", "{e}");
    }
}
