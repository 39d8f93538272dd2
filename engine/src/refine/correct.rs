//! Flow-based correction of the GCPs (paper §2.8.2) and the
//! `_corrected.points` rows.
//!
//! For each row of a frame's `.points` file, its position in the rectified
//! image `(x_geo, y_geo)` comes from its lon/lat through the rectified
//! grid's geotransform (the `geoX, geoY` of `<id>_pixel_mapping.csv` are the
//! same numbers). The flow `(u, v)` is looked up there (bilinear) and the
//! point moved to `(x_geo + u, y_geo + v)`, which goes back to lon/lat
//! through the geotransform. The photo pixel (sourceX/sourceY) and the
//! enable flag are kept. A point outside the flow window, moved outside it,
//! or where the flow cannot be trusted (no data, flat area) is left as it
//! was, with its flag saying why.

use crate::Result;
use crate::gcp::grid::TrackedGcp;
use crate::gcp::{PointsFile, PointsRow};
use crate::warp::GeoGrid;

use super::prepare::PixelWindow;

/// What happened to a GCP.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CorrectionFlag {
    /// Moved by the flow.
    Corrected,
    /// Outside the flow window, or moved outside it: unchanged.
    OutsideWindow,
    /// No usable flow there (no data, flat area): unchanged.
    NoFlow,
}

impl CorrectionFlag {
    /// The value of the `flag` column.
    pub fn as_str(self) -> &'static str {
        match self {
            CorrectionFlag::Corrected => "corrected",
            CorrectionFlag::OutsideWindow => "outside_window",
            CorrectionFlag::NoFlow => "no_flow",
        }
    }
}

/// Counts and sizes of a frame's corrections.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct CorrectionSummary {
    pub corrected: usize,
    pub outside_window: usize,
    pub no_flow: usize,
    /// Median and largest |(u, v)| of the corrected points, rectified px
    /// (0 when none).
    pub median_shift_px: f64,
    pub max_shift_px: f64,
}

/// The correction of one point at rectified position `(gx, gy)`:
/// `flow(x, y)` and `usable(x, y)` take window coordinates (0 at the
/// window's top-left corner). Returns the new rectified position, `(u, v)`
/// (0 when not corrected) and the flag.
pub fn correct_position(
    gx: f64,
    gy: f64,
    window: &PixelWindow,
    flow: &dyn Fn(f64, f64) -> Option<[f64; 2]>,
    usable: &dyn Fn(f64, f64) -> bool,
) -> ((f64, f64), [f64; 2], CorrectionFlag) {
    let (lx, ly) = (gx - window.x0 as f64, gy - window.y0 as f64);
    let unchanged = |flag| ((gx, gy), [0.0, 0.0], flag);
    if !window.contains_local(lx, ly) {
        return unchanged(CorrectionFlag::OutsideWindow);
    }
    let Some([u, v]) = flow(lx, ly).filter(|f| f[0].is_finite() && f[1].is_finite()) else {
        return unchanged(CorrectionFlag::NoFlow);
    };
    if !usable(lx, ly) {
        return unchanged(CorrectionFlag::NoFlow);
    }
    if !window.contains_local(lx + u, ly + v) {
        return unchanged(CorrectionFlag::OutsideWindow);
    }
    ((gx + u, gy + v), [u, v], CorrectionFlag::Corrected)
}

/// The `_corrected.points` file of `file` (see the module docs): rows in
/// the same order with updated mapX/mapY, the input's extra columns (other
/// than `u`, `v`, `flag`) kept, then `u`, `v` (rectified px, 4 decimals) and
/// `flag` ([`CorrectionFlag::as_str`]); dX, dY, residual are the
/// leave-one-out residuals of the corrected GCPs with TPS regularisation
/// `lambda` ([`crate::gcp::loo::points_rows`]). With `disable_uncorrected`
/// the rows that could not be corrected keep their coordinates but are
/// disabled (`enable = 0`), so that a second georeferencing uses only the
/// points the reference confirmed: an uncorrected point still carries the
/// first pass's error, and an interpolating spline would keep it there.
///
/// # Errors
/// Those of the leave-one-out residuals (fewer than 4 enabled GCPs,
/// collinear GCPs, a singular spline).
pub fn correct_points(
    file: &PointsFile,
    grid: &GeoGrid,
    window: &PixelWindow,
    flow: &dyn Fn(f64, f64) -> Option<[f64; 2]>,
    usable: &dyn Fn(f64, f64) -> bool,
    lambda: f64,
    disable_uncorrected: bool,
) -> Result<(PointsFile, CorrectionSummary)> {
    let mut summary = CorrectionSummary::default();
    let mut shifts = Vec::new();
    let mut tracked = Vec::with_capacity(file.rows.len());
    let mut diag = Vec::with_capacity(file.rows.len());
    for (k, r) in file.rows.iter().enumerate() {
        let (gx, gy) = grid.lonlat_to_pixel(r.map_x, r.map_y);
        let ((nx, ny), uv, flag) = correct_position(gx, gy, window, flow, usable);
        let mut g = r.gcp();
        match flag {
            CorrectionFlag::Corrected => {
                let (lon, lat) = grid.pixel_to_lonlat(nx, ny);
                g.lon_deg = lon;
                g.lat_deg = lat;
                summary.corrected += 1;
                shifts.push(uv[0].hypot(uv[1]));
            }
            CorrectionFlag::OutsideWindow => summary.outside_window += 1,
            CorrectionFlag::NoFlow => summary.no_flow += 1,
        }
        tracked.push(TrackedGcp {
            track: (k as u32, 0),
            gcp: g,
            enabled: r.enable && (flag == CorrectionFlag::Corrected || !disable_uncorrected),
            reason: None,
            imputed: false,
        });
        diag.push((uv, flag));
    }
    if !shifts.is_empty() {
        shifts.sort_by(f64::total_cmp);
        summary.median_shift_px = shifts[shifts.len() / 2];
        summary.max_shift_px = shifts[shifts.len() - 1];
    }
    let rows = crate::gcp::loo::points_rows(&tracked, lambda)?;
    let keep: Vec<usize> = file
        .extra_columns
        .iter()
        .enumerate()
        .filter(|(_, c)| !["u", "v", "flag"].iter().any(|x| c.eq_ignore_ascii_case(x)))
        .map(|(i, _)| i)
        .collect();
    let mut extra_columns: Vec<String> = keep
        .iter()
        .map(|&i| file.extra_columns[i].clone())
        .collect();
    extra_columns.extend(["u", "v", "flag"].map(String::from));
    let rows: Vec<PointsRow> = rows
        .into_iter()
        .zip(&file.rows)
        .zip(&diag)
        .map(|((mut row, orig), (uv, flag))| {
            row.extra = keep
                .iter()
                .map(|&i| orig.extra.get(i).cloned().unwrap_or_default())
                .collect();
            row.extra.push(format!("{:.4}", uv[0]));
            row.extra.push(format!("{:.4}", uv[1]));
            row.extra.push(flag.as_str().to_string());
            row
        })
        .collect();
    Ok((
        PointsFile {
            crs: file.crs.clone(),
            extra_columns,
            rows,
            merged: Vec::new(),
        },
        summary,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gcp::{read_points, write_points};
    use crate::warp::Gcp;

    fn grid() -> GeoGrid {
        GeoGrid {
            lon0_deg: 10.0,
            lat0_deg: 46.0,
            dlon_deg: 0.01,
            dlat_deg: -0.01,
            width: 200,
            height: 100,
        }
    }

    /// A 10×6 lattice of GCPs on the grid (photo pixel ≈ 3× the rectified one).
    fn file(g: &GeoGrid) -> PointsFile {
        let mut rows = Vec::new();
        for j in 0..6 {
            for i in 0..10 {
                let (gx, gy) = (10.0 + 20.0 * i as f64, 5.0 + 18.0 * j as f64);
                let (lon, lat) = g.pixel_to_lonlat(gx, gy);
                let gcp = Gcp {
                    pixel: 3.0 * gx + 0.1 * gy,
                    line: 3.0 * gy,
                    lon_deg: lon,
                    lat_deg: lat,
                };
                rows.push(PointsRow::from_gcp(&gcp, (i + j) % 7 != 3, 0.0, 0.0));
            }
        }
        PointsFile {
            rows,
            ..PointsFile::default()
        }
    }

    #[test]
    fn points_move_by_the_flow_and_the_rest_is_flagged() {
        let g = grid();
        let f = file(&g);
        // Window: columns 50..200, rows 0..100; flow (2, −1) px, none left of
        // window column 20 (rectified 70), flat (unusable) below row 80.
        let win = PixelWindow {
            x0: 50,
            y0: 0,
            x1: 200,
            y1: 100,
        };
        let flow = |x: f64, _y: f64| if x < 20.0 { None } else { Some([2.0, -1.0]) };
        let usable = |_x: f64, y: f64| y < 80.0;
        let (out, s) = correct_points(&f, &g, &win, &flow, &usable, 0.0, false).unwrap();
        assert_eq!(out.extra_columns, ["u", "v", "flag"]);
        assert_eq!(s.corrected + s.outside_window + s.no_flow, f.rows.len());
        for (o, r) in out.rows.iter().zip(&f.rows) {
            let (gx, gy) = g.lonlat_to_pixel(r.map_x, r.map_y);
            let (nx, ny) = g.lonlat_to_pixel(o.map_x, o.map_y);
            let flag = o.extra[2].as_str();
            let expect = if gx < 50.0 {
                "outside_window"
            } else if gx < 70.0 || gy >= 80.0 {
                "no_flow"
            } else if gx + 2.0 >= 200.0 || gy - 1.0 < 0.0 {
                "outside_window"
            } else {
                "corrected"
            };
            assert_eq!(flag, expect, "point at ({gx}, {gy})");
            if flag == "corrected" {
                assert!((nx - gx - 2.0).abs() < 1e-6 && (ny - gy + 1.0).abs() < 1e-6);
                assert_eq!(
                    (o.extra[0].as_str(), o.extra[1].as_str()),
                    ("2.0000", "-1.0000")
                );
            } else {
                assert!((nx - gx).abs() < 1e-9 && (ny - gy).abs() < 1e-9);
                assert_eq!(o.extra[0], "0.0000");
            }
            // The photo side and the enable flag are kept.
            assert_eq!(
                (o.source_x, o.source_y, o.enable),
                (r.source_x, r.source_y, r.enable)
            );
        }
        assert!(
            s.corrected > 20 && s.outside_window > 5 && s.no_flow > 5,
            "{s:?}"
        );
        assert!((s.median_shift_px - 5f64.sqrt()).abs() < 1e-9);
        // Leave-one-out residuals of the corrected set are real numbers, and
        // the file reads back with its extra columns.
        assert!(out.rows.iter().any(|r| r.enable && r.residual > 0.0));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x_corrected.points");
        write_points(&p, &out).unwrap();
        let back = read_points(&p).unwrap();
        assert_eq!(back.extra_columns, ["u", "v", "flag"]);
        assert_eq!(back.rows.len(), out.rows.len());
        assert_eq!(back.enabled_gcps(), out.enabled_gcps());
        // Correcting a corrected file replaces u, v, flag instead of adding more.
        let (again, _) = correct_points(&back, &g, &win, &flow, &usable, 0.0, false).unwrap();
        assert_eq!(again.extra_columns, ["u", "v", "flag"]);
        // Disabling the uncorrected rows keeps their coordinates.
        let (only, s2) = correct_points(&f, &g, &win, &flow, &usable, 0.0, true).unwrap();
        assert_eq!(s2, s);
        for (o, a) in only.rows.iter().zip(&out.rows) {
            assert_eq!((o.map_x, o.map_y), (a.map_x, a.map_y));
            assert_eq!(o.enable, a.enable && a.extra[2] == "corrected");
        }
    }

    #[test]
    fn a_point_is_unchanged_where_the_flow_is_not_finite() {
        let win = PixelWindow {
            x0: 0,
            y0: 0,
            x1: 10,
            y1: 10,
        };
        let nan = |_: f64, _: f64| Some([f64::NAN, 0.0]);
        let yes = |_: f64, _: f64| true;
        let (p, uv, flag) = correct_position(5.0, 5.0, &win, &nan, &yes);
        assert_eq!(
            (p, uv, flag),
            ((5.0, 5.0), [0.0, 0.0], CorrectionFlag::NoFlow)
        );
    }
}
