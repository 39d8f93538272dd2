//! Leave-one-out residuals of the GCPs for the `.points` columns dX, dY,
//! residual: for GCP i, the pixel predicted at its ground position by the
//! ground → image thin-plate spline fitted to all the *other* enabled GCPs,
//! minus its own pixel. This is what a user checking the GCPs in QGIS wants
//! to see (how far off the warp would be at a point it was not told), and
//! unlike the residual of the spline through all points (0 for λ = 0) it
//! is not trivially zero.
//!
//! The residuals come in closed form from one factorisation
//! ([`Tps::leave_one_out`]), O(n³) once instead of n refits. A disabled GCP
//! is not part of the spline at all, so its residual is the plain
//! prediction error of the spline through the enabled GCPs.
//!
//! Sign and axes: `dx_px` = predicted column − column, `dy_px` = predicted
//! row − row (rows grow downwards). The `.points` dY is along sourceY = −row,
//! so [`points_rows`] writes dY = −dy_px.

use super::filter::unwrap_lon_deg;
use super::grid::TrackedGcp;
use super::points::PointsRow;
use crate::warp::{Gcp, Tps};
use crate::{Error, Result};

/// Ground (lon unwrapped around the first GCP, lat) and image positions.
fn planes(gcps: &[Gcp], lon_ref: f64) -> (Vec<(f64, f64)>, Vec<(f64, f64)>) {
    (
        gcps.iter()
            .map(|g| (unwrap_lon_deg(g.lon_deg, lon_ref), g.lat_deg))
            .collect(),
        gcps.iter().map(|g| (g.pixel, g.line)).collect(),
    )
}

/// Leave-one-out residuals `(dx_px, dy_px)` of every GCP (see the module
/// docs), for the spline with regularisation `lambda` (as
/// [`Tps::fit`]). GCPs with the same ground position are left out as a
/// group. Errors: those of [`Tps::fit`], and a GCP without which the others
/// are collinear (its residual is not determined; it is named).
pub fn loo_residuals(gcps: &[Gcp], lambda: f64) -> Result<Vec<(f64, f64)>> {
    let lon_ref = gcps.first().map(|g| g.lon_deg).unwrap_or(0.0);
    let (ground, image) = planes(gcps, lon_ref);
    let loo = Tps::leave_one_out(&ground, &image, lambda)?;
    if let Some(i) = loo
        .residuals
        .iter()
        .position(|r| !(r.0.is_finite() && r.1.is_finite()))
    {
        return Err(Error::no_data(format!(
            "the leave-one-out residual of GCP {i} (pixel {:.1}, {:.1}) is not determined: without it the other {} GCPs lie on one line",
            gcps[i].pixel,
            gcps[i].line,
            gcps.len() - 1
        )));
    }
    Ok(loo.residuals)
}

/// `.points` rows for a frame's GCPs: enabled GCPs carry their
/// leave-one-out residual, disabled ones the prediction error of the spline
/// through the enabled GCPs (see the module docs). Needs at least four
/// enabled, non-collinear GCPs.
pub fn points_rows(gcps: &[TrackedGcp], lambda: f64) -> Result<Vec<PointsRow>> {
    let enabled: Vec<Gcp> = gcps.iter().filter(|g| g.enabled).map(|g| g.gcp).collect();
    let loo = loo_residuals(&enabled, lambda)?;
    let disabled: Vec<Gcp> = gcps.iter().filter(|g| !g.enabled).map(|g| g.gcp).collect();
    let mut out_of_sample = Vec::with_capacity(disabled.len());
    if !disabled.is_empty() {
        let lon_ref = enabled[0].lon_deg;
        let (ground, image) = planes(&enabled, lon_ref);
        let tps = Tps::fit(&ground, &image, lambda)?.tps;
        for g in &disabled {
            let (p, l) = tps.eval(unwrap_lon_deg(g.lon_deg, lon_ref), g.lat_deg);
            out_of_sample.push((p - g.pixel, l - g.line));
        }
    }
    let (mut ie, mut id) = (0, 0);
    Ok(gcps
        .iter()
        .map(|g| {
            let (dx, dy) = if g.enabled {
                ie += 1;
                loo[ie - 1]
            } else {
                id += 1;
                out_of_sample[id - 1]
            };
            PointsRow::from_gcp(&g.gcp, g.enabled, dx, -dy)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::warp::synthetic::SyntheticCamera;

    /// The closed form against 60 explicit refits without each GCP.
    #[test]
    fn closed_form_matches_brute_force_refits() {
        let cam = SyntheticCamera::peer();
        let gcps = cam.gcps(60, 5);
        let loo = loo_residuals(&gcps, 0.0).unwrap();
        let mut worst: f64 = 0.0;
        for i in 0..gcps.len() {
            let rest: Vec<Gcp> = (0..gcps.len())
                .filter(|&j| j != i)
                .map(|j| gcps[j])
                .collect();
            let tps = crate::warp::fit_ground_to_image(&rest, 0.0).unwrap().tps;
            let (p, l) = tps.eval(gcps[i].lon_deg, gcps[i].lat_deg);
            let want = (p - gcps[i].pixel, l - gcps[i].line);
            worst = worst
                .max((loo[i].0 - want.0).abs())
                .max((loo[i].1 - want.1).abs());
        }
        assert!(worst < 1e-6, "worst difference {worst:.2e} px");
        // The residuals are real: 60 GCPs on an oblique 4256×2832 frame
        // leave the spline several px off between them.
        let rms = (loo.iter().map(|r| r.0 * r.0 + r.1 * r.1).sum::<f64>() / 60.0).sqrt();
        assert!(rms > 0.5, "LOO RMS {rms} px");
    }

    #[test]
    fn a_bad_gcp_stands_out_and_disabled_ones_are_predicted() {
        let cam = SyntheticCamera::peer().scaled(0.25);
        let gcps = cam.gcps(400, 8);
        let mut tracked: Vec<TrackedGcp> = gcps
            .iter()
            .enumerate()
            .map(|(i, g)| TrackedGcp {
                track: (i as u32, 0),
                gcp: *g,
                enabled: i % 50 != 0,
                reason: None,
                imputed: false,
            })
            .collect();
        // GCP 7 is 0.1° off on the ground (11 km, ~20 px at ~550 m/px).
        tracked[7].gcp.lat_deg += 0.1;
        let rows = points_rows(&tracked, 0.0).unwrap();
        let worst = rows
            .iter()
            .enumerate()
            .filter(|(_, r)| r.enable)
            .max_by(|a, b| a.1.residual.total_cmp(&b.1.residual))
            .unwrap();
        assert_eq!(worst.0, 7);
        assert!(worst.1.residual > 10.0, "{:?}", worst.1);
        let good: Vec<f64> = rows
            .iter()
            .enumerate()
            .filter(|(i, r)| r.enable && *i != 7)
            .map(|(_, r)| r.residual)
            .collect();
        let mut sorted = good.clone();
        sorted.sort_by(f64::total_cmp);
        assert!(
            sorted[sorted.len() / 2] < 1.0,
            "median {} px",
            sorted[sorted.len() / 2]
        );
        // Disabled GCPs: the spline through the enabled ones, at their ground point.
        let enabled: Vec<Gcp> = tracked
            .iter()
            .filter(|g| g.enabled)
            .map(|g| g.gcp)
            .collect();
        let tps = crate::warp::fit_ground_to_image(&enabled, 0.0).unwrap().tps;
        for i in (0..400).step_by(50) {
            let g = tracked[i].gcp;
            let (p, l) = tps.eval(g.lon_deg, g.lat_deg);
            assert!(!rows[i].enable);
            assert!((rows[i].dx - (p - g.pixel)).abs() < 1e-9);
            // .points dY is along sourceY = −row.
            assert!((rows[i].dy + (l - g.line)).abs() < 1e-9);
            assert_eq!(rows[i].source_y, -g.line);
        }
    }

    #[test]
    fn undetermined_residuals_are_errors() {
        // Five GCPs on a line and one off it: without the sixth the rest are collinear.
        let mut g: Vec<Gcp> = (0..5)
            .map(|i| Gcp {
                pixel: 10.0 * i as f64,
                line: 5.0 * i as f64,
                lon_deg: 0.1 * i as f64,
                lat_deg: 0.05 * i as f64,
            })
            .collect();
        g.push(Gcp {
            pixel: 3.0,
            line: 40.0,
            lon_deg: 0.03,
            lat_deg: 0.4,
        });
        let e = loo_residuals(&g, 0.0).unwrap_err().to_string();
        assert!(e.contains("GCP 5") && e.contains("one line"), "{e}");
    }
}
