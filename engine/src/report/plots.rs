//! The report's figures as SVG text, drawn with plotters' SVG backend
//! (text is left to the browser's fonts: no font files are read).

use plotters::prelude::*;

use crate::pipeline::layout::FrameState;
use crate::{Error, Result};

/// Colour of a frame state on the map (and in the HTML table).
pub fn state_rgb(s: Option<FrameState>) -> RGBColor {
    match s {
        Some(FrameState::Ok) => RGBColor(0x2e, 0x9d, 0x4f),
        Some(FrameState::LowConfidence) => RGBColor(0xe6, 0x95, 0x00),
        Some(FrameState::Rejected) => RGBColor(0xcc, 0x33, 0x33),
        Some(FrameState::Missing) | None => RGBColor(0x88, 0x88, 0x88),
    }
}

/// Colour of the ground track.
pub const TRACK_RGB: RGBColor = RGBColor(0x10, 0x5a, 0xc8);
/// Colour of the NCC series and the histogram bars.
pub const NCC_RGB: RGBColor = RGBColor(0x7a, 0x2e, 0xb8);
/// Colour of the SSIM series.
pub const SSIM_RGB: RGBColor = RGBColor(0x10, 0x9a, 0xa0);

fn plot_err<E: std::error::Error + Send + Sync>(what: &str, e: DrawingAreaErrorKind<E>) -> Error {
    Error::param(what, e.to_string())
}

/// `[lo, hi]` of finite values widened by `pad` (fraction of the span, at
/// least `min_span`), or `default` when there are none.
pub fn padded_range(
    values: impl Iterator<Item = f64>,
    pad: f64,
    min_span: f64,
    default: (f64, f64),
) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return default;
    }
    let span = (hi - lo).max(min_span);
    let mid = 0.5 * (lo + hi);
    (
        mid - 0.5 * span * (1.0 + 2.0 * pad),
        mid + 0.5 * span * (1.0 + 2.0 * pad),
    )
}

/// A footprint on the map.
pub struct MapFrame {
    pub state: Option<FrameState>,
    /// Polygon (lon, lat), degrees, longitudes unwrapped around the map's centre.
    pub outline_deg: Vec<(f64, f64)>,
}

/// Map of the ground track (polyline of (lon, lat), degrees, unwrapped)
/// and the frame footprints, coloured by state.
pub fn map_svg(track_deg: &[(f64, f64)], frames: &[MapFrame], size: (u32, u32)) -> Result<String> {
    let all = || {
        track_deg
            .iter()
            .chain(frames.iter().flat_map(|f| f.outline_deg.iter()))
    };
    let (x0, x1) = padded_range(all().map(|p| p.0), 0.05, 1.0, (-180.0, 180.0));
    let (y0, y1) = padded_range(all().map(|p| p.1), 0.05, 1.0, (-90.0, 90.0));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err("map", e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption("Ground track and frame footprints", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| plot_err("map", e))?;
        chart
            .configure_mesh()
            .x_desc("longitude (deg)")
            .y_desc("latitude (deg)")
            .light_line_style(RGBColor(0xee, 0xee, 0xee))
            .draw()
            .map_err(|e| plot_err("map", e))?;
        for f in frames.iter().filter(|f| f.outline_deg.len() >= 3) {
            let c = state_rgb(f.state);
            chart
                .draw_series(std::iter::once(Polygon::new(
                    f.outline_deg.clone(),
                    c.mix(0.25).filled(),
                )))
                .map_err(|e| plot_err("map", e))?;
            let mut ring = f.outline_deg.clone();
            ring.push(f.outline_deg[0]);
            chart
                .draw_series(std::iter::once(PathElement::new(ring, c.stroke_width(2))))
                .map_err(|e| plot_err("map", e))?;
        }
        if !track_deg.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    track_deg.iter().copied(),
                    TRACK_RGB.stroke_width(3),
                ))
                .map_err(|e| plot_err("map", e))?;
            chart
                .draw_series(
                    track_deg
                        .iter()
                        .map(|&p| Circle::new(p, 3, TRACK_RGB.filled())),
                )
                .map_err(|e| plot_err("map", e))?;
        }
        root.present().map_err(|e| plot_err("map", e))?;
    }
    Ok(svg)
}

/// Histogram of residuals (px) in `bins` bins from 0 to the 99th
/// percentile (larger values go to the last bin).
pub fn histogram_svg(values_px: &[f64], bins: usize, size: (u32, u32)) -> Result<String> {
    let mut v: Vec<f64> = values_px
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    v.sort_by(f64::total_cmp);
    let bins = bins.max(1);
    let top = v
        .get(((v.len() as f64 * 0.99) as usize).min(v.len().saturating_sub(1)))
        .copied()
        .unwrap_or(1.0)
        .max(1e-3);
    let width = top / bins as f64;
    let mut counts = vec![0usize; bins];
    for x in &v {
        let b = ((x / width) as usize).min(bins - 1);
        counts[b] += 1;
    }
    let ymax = counts.iter().copied().max().unwrap_or(0).max(1) as f64 * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err("histogram", e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("Leave-one-out GCP residuals ({} GCPs)", v.len()),
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..top, 0.0..ymax)
            .map_err(|e| plot_err("histogram", e))?;
        chart
            .configure_mesh()
            .x_desc("residual (px)")
            .y_desc("GCPs")
            .disable_x_mesh()
            .draw()
            .map_err(|e| plot_err("histogram", e))?;
        chart
            .draw_series(counts.iter().enumerate().map(|(i, &c)| {
                let x = i as f64 * width;
                Rectangle::new([(x, 0.0), (x + width * 0.92, c as f64)], NCC_RGB.filled())
            }))
            .map_err(|e| plot_err("histogram", e))?;
        root.present().map_err(|e| plot_err("histogram", e))?;
    }
    Ok(svg)
}

/// NCC (and SSIM) per frame against `x` (seconds since the first frame,
/// or the frame number): one line with dots per series; NaN values are
/// gaps.
pub fn series_svg(
    x: &[f64],
    ncc: &[f64],
    ssim: &[f64],
    x_desc: &str,
    size: (u32, u32),
) -> Result<String> {
    let (x0, x1) = padded_range(x.iter().copied(), 0.03, 1.0, (0.0, 1.0));
    let (y0, y1) = padded_range(ncc.iter().chain(ssim).copied(), 0.1, 0.2, (0.0, 1.0));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err("series", e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "NCC vs reference and SSIM vs render, per frame",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| plot_err("series", e))?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc("score")
            .light_line_style(RGBColor(0xee, 0xee, 0xee))
            .draw()
            .map_err(|e| plot_err("series", e))?;
        for (ys, colour, name) in [
            (ncc, NCC_RGB, "NCC (ncc_viirs)"),
            (ssim, SSIM_RGB, "SSIM (qc_ssim)"),
        ] {
            let pts: Vec<(f64, f64)> = x
                .iter()
                .zip(ys)
                .filter(|(a, b)| a.is_finite() && b.is_finite())
                .map(|(&a, &b)| (a, b))
                .collect();
            if pts.is_empty() {
                continue;
            }
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(|e| plot_err("series", e))?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| plot_err("series", e))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| plot_err("series", e))?;
        root.present().map_err(|e| plot_err("series", e))?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_pad_and_default() {
        assert_eq!(
            padded_range([].into_iter(), 0.1, 1.0, (0.0, 1.0)),
            (0.0, 1.0)
        );
        let (lo, hi) = padded_range([2.0, 4.0, f64::NAN].into_iter(), 0.25, 0.1, (0.0, 1.0));
        assert!(
            (lo - 1.5).abs() < 1e-12 && (hi - 4.5).abs() < 1e-12,
            "{lo} {hi}"
        );
        // A single value gets the minimum span.
        let (lo, hi) = padded_range([5.0].into_iter(), 0.0, 2.0, (0.0, 1.0));
        assert_eq!((lo, hi), (4.0, 6.0));
    }

    #[test]
    fn svgs_hold_the_data() {
        let map = map_svg(
            &[(10.0, 45.0), (12.0, 46.0)],
            &[MapFrame {
                state: Some(FrameState::Ok),
                outline_deg: vec![(10.0, 44.0), (11.0, 44.0), (11.0, 45.0)],
            }],
            (400, 300),
        )
        .unwrap();
        assert!(map.starts_with("<svg") && map.contains("polygon"), "{map}");
        assert!(
            map.contains("#105AC8") || map.contains("#105ac8"),
            "track colour"
        );
        let h = histogram_svg(&[0.1, 0.2, 0.2, 1.5, 9.0], 10, (400, 300)).unwrap();
        assert!(h.contains("5 GCPs") && h.contains("rect"), "{h}");
        let s = series_svg(
            &[0.0, 1.0, 2.0],
            &[0.5, f64::NAN, 0.6],
            &[0.2, 0.3, 0.25],
            "t (s)",
            (400, 300),
        )
        .unwrap();
        assert!(
            s.contains("NCC (ncc_viirs)") && s.contains("SSIM (qc_ssim)"),
            "{s}"
        );
    }
}
