//! The HTML report of an experiment: `report/index.html` with a table of
//! the frames (state, reason, GCPs, residuals, NCC, SSIM, QC confidence),
//! thumbnails of the comparison PNGs, a map of the ground track
//! (`track.csv`) and the frame footprints (the convex hull of each frame's
//! enabled GCPs on the ground), a histogram of the leave-one-out GCP
//! residuals and NCC / SSIM over time.
//!
//! The `report/` folder is self-contained: thumbnails are scaled copies in
//! `report/thumbs/`, figures are SVG files in `report/plots/` (drawn by
//! [`plots`]), every link is relative, so the folder opens from `file://`
//! and can be moved or zipped. Every file is written atomically,
//! `index.html` last.

pub mod plots;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use chrono::{DateTime, Utc};

use crate::pipeline::layout::{Experiment, Frame, FrameState, StatusFile};
use crate::pipeline::stages::FrameCamera;
use crate::{Error, Result};

/// What the report shows of one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRow {
    pub id: String,
    pub number: u64,
    pub state: Option<FrameState>,
    pub stage: String,
    pub reason: Option<String>,
    pub metrics: BTreeMap<String, f64>,
    pub time_utc: Option<DateTime<Utc>>,
    /// Ground footprint (lon, lat), degrees: convex hull of the enabled GCPs.
    pub footprint_deg: Vec<(f64, f64)>,
    /// Leave-one-out residuals of the enabled GCPs, px.
    pub residuals_px: Vec<f64>,
    /// Thumbnail path relative to `report/`.
    pub thumb: Option<String>,
    /// The frame's files that are present but could not be read (camera,
    /// `.points`): [`write_report`] rejects the frame with them.
    pub problems: Vec<String>,
    /// What else could not be shown (a thumbnail), printed after the reason.
    pub notes: Vec<String>,
}

/// What [`write_report`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportSummary {
    /// `report/index.html`.
    pub index: PathBuf,
    /// Frames that were ok or low-confidence and whose files could not be
    /// read by the report: (ID, reason naming the file). The report shows
    /// them rejected; the pipeline records that in `status.json`.
    pub rejected: Vec<(String, String)>,
}

/// (lat, lon) in degrees of every row of a `track.csv` (columns found by
/// name: `lat_deg`, `lon_deg`).
pub fn read_track_csv(path: &Path) -> Result<Vec<(f64, f64)>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines().enumerate();
    let [ilat, ilon] =
        crate::io::csv_columns(path, lines.next().map(|(_, h)| h), ["lat_deg", "lon_deg"])?;
    let mut out = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let get = |i: usize, name: &str| {
            f.get(i)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    Error::decode_at(path, format!("line {}", n + 1), format!("bad {name}"))
                })
        };
        out.push((get(ilat, "lat_deg")?, get(ilon, "lon_deg")?));
    }
    Ok(out)
}

/// `lon` (degrees) moved by whole turns into `[centre − 180, centre + 180)`,
/// so that a track or footprint across the antimeridian stays in one piece.
pub fn unwrap_lon(lon: f64, centre: f64) -> f64 {
    centre + (lon - centre + 180.0).rem_euclid(360.0) - 180.0
}

fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// A metric with `digits` decimals, or an en dash when absent.
fn cell(m: &BTreeMap<String, f64>, key: &str, digits: usize) -> String {
    match m.get(key) {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        _ => "–".into(),
    }
}

fn state_label(s: Option<FrameState>) -> &'static str {
    s.map_or("not processed", crate::export::scene::state_name)
}

/// Scale `src` (any PNG/JPEG) to `width` px wide into `dst`, atomically.
fn write_thumbnail(src: &Path, dst: &Path, width: u32) -> Result<()> {
    let img = image::open(src).map_err(|e| Error::decode(src, e.to_string()))?;
    let w = width.min(img.width()).max(1);
    let h = ((f64::from(img.height()) * f64::from(w) / f64::from(img.width().max(1))).round()
        as u32)
        .max(1);
    let small = img
        .resize_exact(w, h, image::imageops::FilterType::Triangle)
        .to_rgb8();
    crate::io::write_atomic(dst, |tmp| {
        small
            .save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| Error::Io {
                path: dst.to_path_buf(),
                source: std::io::Error::other(e.to_string()),
            })
    })
}

/// Gather what the report shows of each frame. Files that are absent leave
/// their parts empty; a camera or `.points` file that is present but
/// unreadable is one of the row's [`FrameRow::problems`], a comparison PNG
/// that cannot be made into a thumbnail one of its notes; the other frames
/// go on. Thumbnails are written into `report_dir/thumbs/`.
pub fn collect_rows(
    exp: &Experiment,
    frames: &[Frame],
    status: &StatusFile,
    report_dir: &Path,
) -> Result<Vec<FrameRow>> {
    let thumb_px = exp.config.export.thumbnail_px;
    let mut rows = Vec::with_capacity(frames.len());
    for f in frames {
        let id = f.id.to_string();
        let s = status.frames.get(&id);
        let cam = [exp.camera_json(&f.id), exp.sim_camera_json(&f.id)]
            .into_iter()
            .find(|p| p.exists());
        let (mut problems, mut notes) = (Vec::new(), Vec::new());
        let time_utc = match cam.map(|p| FrameCamera::load(&p)) {
            Some(Ok(c)) => Some(c.time_utc),
            Some(Err(e)) => {
                problems.push(e.to_string());
                None
            }
            None => None,
        };
        let points = exp.points(&f.id);
        let (mut footprint_deg, mut residuals_px) = (Vec::new(), Vec::new());
        let pf = if points.exists() {
            crate::gcp::read_points(&points)
                .map_err(|e| problems.push(e.to_string()))
                .ok()
        } else {
            None
        };
        if let Some(pf) = pf {
            let enabled: Vec<_> = pf.rows.iter().filter(|r| r.enable).collect();
            if let Some(first) = enabled.first() {
                let c = first.map_x;
                let lonlat: Vec<(f64, f64)> = enabled
                    .iter()
                    .map(|r| (unwrap_lon(r.map_x, c), r.map_y))
                    .collect();
                footprint_deg = crate::gcp::grid::convex_hull(&lonlat);
            }
            residuals_px = enabled
                .iter()
                .map(|r| r.residual)
                .filter(|v| v.is_finite())
                .collect();
        }
        let mut thumb = None;
        for (suffix, tag) in [("_compare.png", "compare"), ("_overlay.png", "overlay")] {
            let src = exp.geo_dir().join(format!("{id}{suffix}"));
            if src.exists() {
                let rel = format!("thumbs/{id}_{tag}.png");
                match write_thumbnail(&src, &report_dir.join(&rel), thumb_px) {
                    Ok(()) => {
                        thumb = Some(rel);
                        break;
                    }
                    Err(e) => notes.push(format!("no thumbnail: {e}")),
                }
            }
        }
        rows.push(FrameRow {
            id,
            number: f.id.number,
            state: s.map(|s| s.state),
            stage: s.map_or_else(String::new, |s| s.stage.clone()),
            reason: s.and_then(|s| s.reason.clone()),
            metrics: s.map(|s| s.metrics.clone()).unwrap_or_default(),
            time_utc,
            footprint_deg,
            residuals_px,
            thumb,
            problems,
            notes,
        });
    }
    Ok(rows)
}

/// The three figures: map, residual histogram, NCC/SSIM series.
fn figures(rows: &[FrameRow], track: &[(f64, f64)]) -> Result<[(String, String); 3]> {
    // One centre longitude for the whole map.
    let centre = track
        .first()
        .map(|p| p.1)
        .or_else(|| {
            rows.iter()
                .find_map(|r| r.footprint_deg.first().map(|p| p.0))
        })
        .unwrap_or(0.0);
    let track_deg: Vec<(f64, f64)> = track
        .iter()
        .map(|&(lat, lon)| (unwrap_lon(lon, centre), lat))
        .collect();
    let frames: Vec<plots::MapFrame> = rows
        .iter()
        .filter(|r| r.footprint_deg.len() >= 3)
        .map(|r| plots::MapFrame {
            state: r.state,
            outline_deg: r
                .footprint_deg
                .iter()
                .map(|&(lon, lat)| (unwrap_lon(lon, centre), lat))
                .collect(),
        })
        .collect();
    let map = plots::map_svg(&track_deg, &frames, (760, 460))?;
    let residuals: Vec<f64> = rows
        .iter()
        .flat_map(|r| r.residuals_px.iter().copied())
        .collect();
    let hist = plots::histogram_svg(&residuals, 30, (760, 320))?;
    let t0 = rows.iter().filter_map(|r| r.time_utc).min();
    let (x, x_desc): (Vec<f64>, &str) = match t0 {
        Some(t0)
            if rows.iter().all(|r| {
                r.time_utc.is_some() || r.state.is_none_or(|s| s == FrameState::Missing)
            }) =>
        {
            (
                rows.iter()
                    .map(|r| r.time_utc.map_or(f64::NAN, |t| (t - t0).as_seconds_f64()))
                    .collect(),
                "time since the first frame (s)",
            )
        }
        _ => (
            rows.iter().map(|r| r.number as f64).collect(),
            "frame number",
        ),
    };
    let get = |k: &str| -> Vec<f64> {
        rows.iter()
            .map(|r| r.metrics.get(k).copied().unwrap_or(f64::NAN))
            .collect()
    };
    let series = plots::series_svg(&x, &get("ncc_viirs"), &get("qc_ssim"), x_desc, (760, 320))?;
    Ok([
        ("plots/map.svg".into(), map),
        ("plots/residuals.svg".into(), hist),
        ("plots/ncc.svg".into(), series),
    ])
}

/// The HTML text of the report.
pub fn render_html(title: &str, rows: &[FrameRow], figures: &[&str], notes: &[String]) -> String {
    let count = |s: FrameState| rows.iter().filter(|r| r.state == Some(s)).count();
    let mut h = String::with_capacity(4096 + 600 * rows.len());
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n\
         <title>{t}</title>\n<style>\n\
         body{{font-family:sans-serif;margin:16px;color:#222;background:#fff}}\n\
         h1{{font-size:22px}} h2{{font-size:18px;margin-top:28px}}\n\
         .summary span{{display:inline-block;margin-right:14px;padding:4px 10px;border-radius:4px;color:#fff}}\n\
         .ok{{background:#2e9d4f}} .low_confidence{{background:#e69500}} .rejected{{background:#cc3333}}\n\
         .missing,.not{{background:#888}}\n\
         table{{border-collapse:collapse;font-size:13px}} th,td{{border:1px solid #ccc;padding:3px 6px;vertical-align:top}}\n\
         th{{background:#f0f0f0}} td.num{{text-align:right;font-variant-numeric:tabular-nums}}\n\
         td.state{{color:#fff;font-weight:bold}} td.reason{{max-width:360px}}\n\
         img.fig{{display:block;margin:8px 0;border:1px solid #ddd}} img.thumb{{display:block}}\n\
         </style></head><body>\n<h1>{t}</h1>\n<p class=\"summary\">\
         <span class=\"ok\">{ok} ok</span><span class=\"low_confidence\">{low} low confidence</span>\
         <span class=\"rejected\">{rej} rejected</span><span class=\"missing\">{mis} missing</span>\
         <span class=\"not\">{not} not processed</span></p>\n",
        t = escape(title),
        ok = count(FrameState::Ok),
        low = count(FrameState::LowConfidence),
        rej = count(FrameState::Rejected),
        mis = count(FrameState::Missing),
        not = rows.iter().filter(|r| r.state.is_none()).count(),
    );
    for n in notes {
        let _ = writeln!(h, "<p>{}</p>", escape(n));
    }
    h.push_str("<h2>Figures</h2>\n");
    for f in figures {
        let _ = writeln!(
            h,
            "<img class=\"fig\" src=\"{}\" alt=\"{}\">",
            escape(f),
            escape(f)
        );
    }
    h.push_str(
        "<h2>Frames</h2>\n<table>\n<tr><th>frame</th><th>comparison</th><th>state</th><th>stage</th>\
         <th>reason</th><th>GCPs</th><th>inliers</th><th>inlier hull %</th><th>fit RMS px</th>\
         <th>LOO RMS px</th><th>LOO median px</th><th>NCC</th><th>SSIM</th><th>QC confidence</th></tr>\n",
    );
    for r in rows {
        let class = r.state.map_or("not", crate::export::scene::state_name);
        let thumb = r.thumb.as_ref().map_or_else(
            || "–".to_string(),
            |t| {
                format!(
                    "<a href=\"{0}\"><img class=\"thumb\" src=\"{0}\" alt=\"{1}\"></a>",
                    escape(t),
                    escape(&r.id)
                )
            },
        );
        let hull = r
            .metrics
            .get("qc_hull_fraction")
            .filter(|v| v.is_finite())
            .map_or_else(|| "–".to_string(), |v| format!("{:.1}", 100.0 * v));
        let _ = writeln!(
            h,
            "<tr id=\"{id}\"><td>{id}</td><td>{thumb}</td><td class=\"state {class}\">{state}</td><td>{stage}</td>\
             <td class=\"reason\">{reason}</td><td class=\"num\">{gcps}</td><td class=\"num\">{inl}</td>\
             <td class=\"num\">{hull}</td><td class=\"num\">{fit}</td><td class=\"num\">{loo}</td>\
             <td class=\"num\">{med}</td><td class=\"num\">{ncc}</td><td class=\"num\">{ssim}</td>\
             <td class=\"num\">{conf}</td></tr>",
            id = escape(&r.id),
            state = state_label(r.state),
            stage = escape(&r.stage),
            reason = escape(
                &r.reason
                    .iter()
                    .cloned()
                    .chain(r.notes.iter().map(|n| format!("(report: {n})")))
                    .collect::<Vec<_>>()
                    .join(" ")
            ),
            gcps = cell(&r.metrics, "gcps", 0),
            inl = cell(&r.metrics, "inliers", 0),
            fit = cell(&r.metrics, "fit_rms_px", 2),
            loo = cell(&r.metrics, "qc_loo_rms_px", 2),
            med = cell(&r.metrics, "qc_loo_median_px", 2),
            ncc = cell(&r.metrics, "ncc_viirs", 3),
            ssim = cell(&r.metrics, "qc_ssim", 3),
            conf = cell(&r.metrics, "qc_confidence", 2),
        );
    }
    h.push_str("</table>\n</body></html>\n");
    h
}

/// Write `report/index.html` (and its thumbnails and figures) for an
/// experiment from the files that exist and `status`. A frame that was ok
/// or low-confidence and whose camera or `.points` file cannot be read is
/// shown rejected and returned in [`ReportSummary::rejected`] (the caller
/// records it); an unreadable `track.csv` is a note on the page. Errors are
/// what concerns the whole report: its folder or files cannot be written.
pub fn write_report(
    exp: &Experiment,
    frames: &[Frame],
    status: &StatusFile,
) -> Result<ReportSummary> {
    let dir = exp.root.join("report");
    std::fs::create_dir_all(dir.join("plots")).map_err(|e| Error::io(&dir, e))?;
    let mut rows = collect_rows(exp, frames, status, &dir)?;
    let mut rejected = Vec::new();
    for r in rows.iter_mut().filter(|r| !r.problems.is_empty()) {
        let why = format!("report: {}", r.problems.join("; "));
        if matches!(
            r.state,
            Some(FrameState::Ok | FrameState::LowConfidence) | None
        ) {
            r.state = Some(FrameState::Rejected);
            r.stage = "report".into();
            r.reason = Some(why.clone());
            rejected.push((r.id.clone(), why));
        } else {
            r.notes.push(why);
        }
    }
    let mut notes = Vec::new();
    let track_path = exp.track_csv();
    let track = if track_path.exists() {
        read_track_csv(&track_path).unwrap_or_else(|e| {
            notes.push(format!("No ground track on the map: {e}"));
            Vec::new()
        })
    } else {
        Vec::new()
    };
    let figs = figures(&rows, &track)?;
    for (rel, svg) in &figs {
        crate::io::write_bytes_atomic(&dir.join(rel), svg.as_bytes())?;
    }
    let geo = exp.geo_dir();
    for (name, what) in [
        ("mosaic.vrt", "GDAL mosaic of the accepted frames"),
        ("mosaic_cog.tif", "Cloud-Optimised GeoTIFF of the mosaic"),
    ] {
        if geo.join(name).exists() {
            notes.push(format!("{what}: geo/{name} (in the experiment folder)"));
        }
    }
    if exp.root.join("scene").join("scene.json").exists() {
        notes
            .push("Camera poses: scene/scene.json (Blender: scripts/blender_scene.py)".to_string());
    }
    let title = format!(
        "issgeo report: {}",
        exp.root
            .canonicalize()
            .unwrap_or_else(|_| exp.root.clone())
            .file_name()
            .map_or_else(|| "experiment".into(), |n| n.to_string_lossy().into_owned())
    );
    let fig_paths: Vec<&str> = figs.iter().map(|(p, _)| p.as_str()).collect();
    let html = render_html(&title, &rows, &fig_paths, &notes);
    let index = dir.join("index.html");
    crate::io::write_bytes_atomic(&index, html.as_bytes())?;
    Ok(ReportSummary { index, rejected })
}

#[cfg(test)]
pub(crate) mod tests;
