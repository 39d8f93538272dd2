//! All stages of an experiment in order, with one progress callback that
//! can cancel (the C ABI hands it GDAL's `GDALProgressFunc` semantics).

use std::path::Path;

use super::context::Context;
use super::layout::{Experiment, FrameState, StatusFile};
use super::{matching, stages};
use crate::{Error, Result};

/// Share of the whole run each stage reports (orient, simulate, match,
/// georef, refine); simulate and match count twice when the clock offset
/// is estimated (a second simulate + match pass uses it).
const WEIGHTS: [f64; 5] = [0.15, 0.1, 0.4, 0.2, 0.15];

/// What to run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunOptions {
    /// Redo up-to-date outputs.
    pub force: bool,
    /// Process only the frames numbered in `[first, last]` (inclusive): a
    /// shard of the timelapse. The pointing is still estimated on the whole
    /// timelapse (every shard finds the same cached `orientation.json`), and
    /// `status.json` is merged under a lock, so shards may run at once.
    pub frames: Option<(u64, u64)>,
}

/// With `[download] enabled`, fetch the photos of `[experiment] first..last`
/// (or of the slice) that are not complete in `raw/` yet. Frames that
/// cannot be fetched are only reported: they become `missing` frames.
fn download_missing(
    exp: &Experiment,
    slice: Option<(u64, u64)>,
    progress: &mut dyn FnMut(f64, &str) -> bool,
) -> Result<()> {
    let cfg = &exp.config;
    if !cfg.download.enabled {
        return Ok(());
    }
    let (mut first, mut last) = (cfg.experiment.first, cfg.experiment.last);
    if let Some((lo, hi)) = slice {
        first = first.max(lo);
        last = last.min(hi);
    }
    if first > last {
        return Ok(());
    }
    let raw = exp.raw_dir();
    let mut cancelled = false;
    let report = crate::download::download_range(
        &cfg.download,
        &cfg.experiment.mission,
        first,
        last,
        &raw,
        &mut |p| {
            let go = progress(
                0.0,
                &format!("download {}/{} (frame {})", p.done, p.total, p.frame.number),
            );
            cancelled |= !go;
            go
        },
    )?;
    if cancelled {
        return Err(Error::cancelled("stopped while downloading"));
    }
    progress(
        0.0,
        &format!("download {}", report.summary().lines().next().unwrap_or("")),
    );
    Ok(())
}

/// Whether `clock.json` exists and is newer than the timelapse's photos,
/// `orientation.json` and the configuration.
fn clock_up_to_date(ctx: &Context, frames: &[super::layout::Frame]) -> bool {
    let exp = &ctx.exp;
    let orient = exp.orientation_json();
    let mut inputs: Vec<&Path> = vec![&orient, &exp.config_path];
    inputs.extend(frames.iter().filter_map(|f| f.photo.as_deref()));
    stages::up_to_date(&exp.clock_json(), &inputs)
}

/// What a run did.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    pub frames: usize,
    pub ok: usize,
    pub low_confidence: usize,
    pub rejected: usize,
    pub missing: usize,
}

/// Run orient, simulate, match (twice with `[time] estimate_clock`: the
/// second pass renders at the estimated clock) and georef on the experiment
/// at `exp_path`. `progress(fraction, message)` is called before each stage
/// and after each frame; returning `false` stops the run with
/// [`Error::Cancelled`] (files already written stay valid: every output is
/// atomic, and `status.json` is saved with what was done). `force` redoes
/// up-to-date outputs.
pub fn run(
    exp_path: &Path,
    force: bool,
    progress: &mut dyn FnMut(f64, &str) -> bool,
) -> Result<RunSummary> {
    let opts = RunOptions {
        force,
        ..Default::default()
    };
    run_with(exp_path, &opts, progress)
}

/// [`run`] with every option.
pub fn run_with(
    exp_path: &Path,
    opts: &RunOptions,
    progress: &mut dyn FnMut(f64, &str) -> bool,
) -> Result<RunSummary> {
    let force = opts.force;
    let exp = Experiment::open(exp_path)?;
    download_missing(&exp, opts.frames, progress)?;
    let all_frames = exp.frames()?;
    let frames = match opts.frames {
        None => all_frames.clone(),
        Some(r) => slice(&all_frames, r)?,
    };
    // What a killed run may have left: temporary files of dead processes.
    for sub in [
        "", "orient", "sim", "gcps", "geo", "geo2", "viirs", "flow", "report", "scene",
    ] {
        crate::io::sweep_stale_temps(&exp.root.join(sub))?;
    }
    let status_path = exp.status_json();
    let mut status = StatusFile::open(&status_path)?;
    let ctx = Context::new(exp)?;
    if ctx.exp.config.flow.enabled {
        // Found missing only after hours of matching otherwise.
        super::refine::existing_reference(&ctx)?;
    }
    stages::mark_missing(&mut status, &frames)?;
    let estimate = ctx.exp.config.time.estimate_clock;
    let clock_path = ctx.exp.clock_json();
    let clock_fresh = estimate && clock_up_to_date(&ctx, &all_frames);
    if opts.frames.is_some() && estimate && !clock_fresh {
        // One clock offset is fitted to the whole timelapse: a shard uses
        // the one in clock.json and cannot estimate its own.
        return Err(Error::param(
            "--frames",
            format!(
                "[time] estimate_clock fits one clock offset to the whole timelapse, and {} \
                 is missing or older than its inputs: run the whole timelapse once (or \
                 `issgeo orient EXP && issgeo simulate EXP && issgeo match EXP`) first, or set \
                 estimate_clock = false",
                clock_path.display()
            ),
        ));
    }
    // With `[time] estimate_clock`, pass 1 renders at the configured time
    // offsets only and fits the clock offset (clock.json); pass 2 renders at
    // that clock and makes the GCPs. A clock.json newer than its inputs is
    // pass 1's result, so a rerun or a resumed run goes straight to pass 2
    // and gives the same files as an uninterrupted run.
    let clock_pass = estimate && (force || !clock_fresh);
    let passes = if clock_pass { 2 } else { 1 };
    let n = frames.len().max(1) as f64;
    let total: f64 =
        WEIGHTS[0] + (WEIGHTS[1] + WEIGHTS[2]) * passes as f64 + WEIGHTS[3] + WEIGHTS[4];
    let mut done = 0.0f64;
    let result = (|| -> Result<()> {
        say(progress, done / total, "orient")?;
        // Blind: every frame of the slice on its own (tracking from its
        // neighbour); search/fixed: one pointing for the whole timelapse,
        // whatever the slice.
        let orient_frames = match ctx.exp.config.orientation_method() {
            super::config::OrientationMethod::Blind => &frames,
            _ => &all_frames,
        };
        let mut k = 0.0;
        let base = done;
        super::orient::orient_frames(&ctx, orient_frames, &mut status, force, |f, _| {
            k += 1.0;
            progress(
                ((base + WEIGHTS[0] * k / n) / total).min(1.0),
                &format!("orient {}", f.id),
            )
        })?;
        done += WEIGHTS[0];
        if clock_pass && clock_path.exists() {
            // Stale: pass 1 must render without it.
            std::fs::remove_file(&clock_path).map_err(|e| Error::io(&clock_path, e))?;
        }
        for pass in 0..passes {
            let estimate_now = clock_pass && pass == 0;
            say(progress, done / total, "simulate")?;
            let mut k = 0.0;
            let base = done;
            stages::simulate(&ctx, &frames, &mut status, force, |f, _| {
                k += 1.0;
                progress(
                    ((base + WEIGHTS[1] * k / n) / total).min(1.0),
                    &format!("simulate {}", f.id),
                )
            })?;
            stages::write_track(&ctx, &all_frames)?;
            done += WEIGHTS[1];
            say(progress, done / total, "match")?;
            let mut k = 0.0;
            let base = done;
            matching::match_frames_with(
                &ctx,
                &frames,
                &mut status,
                force,
                estimate_now,
                |f, _| {
                    k += 1.0;
                    progress(
                        ((base + WEIGHTS[2] * k / n) / total).min(1.0),
                        &format!("match {}", f.id),
                    )
                },
            )?;
            done += WEIGHTS[2];
        }
        say(progress, done / total, "georef")?;
        let mut k = 0.0;
        let base = done;
        stages::georef(&ctx, &frames, &mut status, force, |f, _| {
            k += 1.0;
            progress(
                ((base + WEIGHTS[3] * k / n) / total).min(1.0),
                &format!("georef {}", f.id),
            )
        })?;
        done += WEIGHTS[3];
        if ctx.exp.config.flow.enabled {
            say(progress, done / total, "refine")?;
            let mut k = 0.0;
            let base = done;
            super::refine::refine(&ctx, &frames, &mut status, force, |f, _| {
                k += 1.0;
                progress(
                    ((base + WEIGHTS[4] * k / n) / total).min(1.0),
                    &format!("refine {}", f.id),
                )
            })?;
        }
        done += WEIGHTS[4];
        // Quality control, then what is made from the accepted frames.
        let cfg = &ctx.exp.config;
        if cfg.qc.enabled {
            say(progress, done / total, "qc")?;
            super::qc::assess(&ctx, &frames, &mut status)?;
        }
        // The products of the whole timelapse come from its whole status
        // (other shards' frames included).
        say(progress, done / total, "mosaic, scene, report")?;
        let mut whole = StatusFile::open(&status_path)?;
        write_products(&ctx, &all_frames, &mut whole)?;
        say(progress, 1.0, "done")?;
        Ok(())
    })();
    result?;
    // What the stages and the products recorded for the frames of this run.
    let status = StatusFile::load(&status_path)?;
    Ok(RunSummary::of(&status, &frames))
}

impl RunSummary {
    /// The counts of `frames` in `status` (a frame without a record counts
    /// as ok, as before any stage judged it).
    pub fn of(status: &StatusFile, frames: &[super::layout::Frame]) -> RunSummary {
        let mut s = RunSummary {
            frames: frames.len(),
            ok: 0,
            low_confidence: 0,
            rejected: 0,
            missing: 0,
        };
        for f in frames {
            match status.frames.get(&f.id.to_string()).map(|s| s.state) {
                Some(FrameState::Ok) | None => s.ok += 1,
                Some(FrameState::LowConfidence) => s.low_confidence += 1,
                Some(FrameState::Rejected) => s.rejected += 1,
                Some(FrameState::Missing) => s.missing += 1,
            }
        }
        s
    }

    /// Frames georeferenced: ok or low-confidence.
    pub fn georeferenced(&self) -> usize {
        self.ok + self.low_confidence
    }

    /// "N of M frames georeferenced (k low confidence, r rejected, m missing)".
    pub fn line(&self) -> String {
        format!(
            "{} of {} frames georeferenced ({} low confidence, {} rejected, {} missing)",
            self.georeferenced(),
            self.frames,
            self.low_confidence,
            self.rejected,
            self.missing
        )
    }
}

/// What [`write_products`] made.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Products {
    /// None when no frame was accepted (see `notes`).
    pub mosaic: Option<crate::export::mosaic::MosaicSummary>,
    /// None when no frame has a usable camera (see `notes`).
    pub scene: Option<crate::export::scene::SceneSummary>,
    pub report: Option<crate::report::ReportSummary>,
    /// The GeoPackage and STAC JSON (`geo/experiment.gpkg`,
    /// `geo/collection.json`, `geo/<id>_item.json`).
    pub gis: Option<crate::export::gis::GisSummary>,
    /// Products not made, with why (nothing to make them from): ("scene"
    /// or "mosaic", the message).
    pub notes: Vec<(&'static str, String)>,
    /// Frames these steps rejected, with the reason recorded in `status`.
    pub rejected: Vec<(String, String)>,
}

/// Mark a frame that was ok or low-confidence (or had no record) rejected
/// by `stage` with `reason`; a frame already rejected or missing keeps its
/// record (its reason says why it failed first). Returns whether it changed.
fn reject_frame(
    status: &mut StatusFile,
    frames: &[super::layout::Frame],
    id: &str,
    stage: &str,
    reason: &str,
) -> Result<bool> {
    let Some(f) = frames.iter().find(|f| f.id.to_string() == id) else {
        return Ok(false);
    };
    let mut s = match status.frames.get(id) {
        Some(s) if !matches!(s.state, FrameState::Ok | FrameState::LowConfidence) => {
            return Ok(false);
        }
        Some(s) => s.clone(),
        None => super::layout::FrameStatus::ok(stage),
    };
    s.state = FrameState::Rejected;
    s.stage = stage.into();
    s.reason = Some(reason.to_string());
    s.metrics.remove("skipped");
    status.set(&f.id, s)?;
    Ok(true)
}

/// Remove `path` if it exists.
fn remove_stale(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(path, e)),
        _ => Ok(()),
    }
}

/// The products of a timelapse from `status` (the whole timelapse's, opened
/// for saving): `scene/scene.json`, `geo/mosaic.vrt` (and its COG),
/// `report/index.html`, and the GIS files (`geo/experiment.gpkg`, STAC
/// `geo/collection.json` and `geo/<id>_item.json`, [`crate::export::gis`]). A frame whose files one of them cannot use (a
/// camera that is not a rotation, a rectified raster GDAL cannot open, an
/// unreadable camera or `.points` file) is left out of it and recorded
/// `rejected` (stages "scene", "mosaic", "report") with the reason; the
/// products are then made again so that all of them agree with
/// `status.json`. A product with nothing to make it from is a note, and its
/// file from an earlier run is removed (it would show frames no longer
/// accepted). Errors are what concerns the whole timelapse: a product that
/// cannot be written.
pub fn write_products(
    ctx: &Context,
    frames: &[super::layout::Frame],
    status: &mut StatusFile,
) -> Result<Products> {
    // Each pass rejects only frames that were accepted, so the second pass
    // rejects none and its products agree with the final status.
    let mut rejected = Vec::new();
    let mut pass = 0;
    loop {
        pass += 1;
        let mut p = Products::default();
        let mut changed = false;
        match crate::export::scene::write_scene(ctx, frames, status) {
            Ok(sc) => {
                for (id, why) in &sc.skipped {
                    if reject_frame(status, frames, id, "scene", why)? {
                        rejected.push((id.clone(), why.clone()));
                        changed = true;
                    }
                }
                p.scene = Some(sc);
            }
            Err(Error::NoData { message }) => {
                // A scene of earlier cameras would contradict status.json.
                remove_stale(&ctx.exp.root.join("scene").join("scene.json"))?;
                p.notes.push(("scene", message));
            }
            Err(e) => return Err(e),
        }
        match crate::export::mosaic::write_mosaic(&ctx.exp, frames, status) {
            Ok(m) => {
                for (id, why) in &m.failed {
                    if reject_frame(status, frames, id, "mosaic", why)? {
                        rejected.push((id.clone(), why.clone()));
                        changed = true;
                    }
                }
                p.mosaic = Some(m);
            }
            Err(Error::NoData { message }) => {
                // A mosaic of frames no longer accepted would contradict
                // status.json (and the report would link it).
                for name in ["mosaic.vrt", "mosaic_cog.tif"] {
                    remove_stale(&ctx.exp.geo_dir().join(name))?;
                }
                p.notes.push(("mosaic", message));
            }
            Err(e) => return Err(e),
        }
        let r = crate::report::write_report(&ctx.exp, frames, status)?;
        for (id, why) in &r.rejected {
            if reject_frame(status, frames, id, "report", why)? {
                rejected.push((id.clone(), why.clone()));
                changed = true;
            }
        }
        p.report = Some(r);
        // A third pass would only follow files changing under the run.
        if !changed || pass == 3 {
            p.rejected = rejected;
            // Last: its collection lists the mosaic, and its QC attributes
            // are the final status.
            let gis = crate::export::gis::write_gis(&ctx.exp, frames, status)?;
            p.notes.extend(gis.notes.iter().map(|n| ("gis", n.clone())));
            p.gis = Some(gis);
            return Ok(p);
        }
    }
}

/// Report `fraction` (clamped to [0, 1]); `Err(Cancelled)` when the
/// callback says stop.
fn say(progress: &mut dyn FnMut(f64, &str) -> bool, fraction: f64, msg: &str) -> Result<()> {
    if progress(fraction.clamp(0.0, 1.0), msg) {
        Ok(())
    } else {
        Err(Error::cancelled(format!("stopped before {msg}")))
    }
}

/// The frames of `all` numbered in `[lo, hi]`; an error when none is.
pub fn slice(
    all: &[super::layout::Frame],
    (lo, hi): (u64, u64),
) -> Result<Vec<super::layout::Frame>> {
    let v: Vec<_> = all
        .iter()
        .filter(|f| (lo..=hi).contains(&f.id.number))
        .cloned()
        .collect();
    if v.is_empty() {
        return Err(Error::param(
            "--frames",
            format!("no frame of the experiment is numbered in {lo}..{hi}"),
        ));
    }
    Ok(v)
}

/// Parse a frame range `A..B` (inclusive frame numbers).
pub fn parse_frame_range(s: &str) -> Result<(u64, u64)> {
    let bad = |what: &str| {
        Error::param(
            "--frames",
            format!("'{s}': {what} (expected A..B, e.g. 364481..364490)"),
        )
    };
    let (lo, hi) = s.split_once("..").ok_or_else(|| bad("no '..'"))?;
    let lo: u64 = lo.trim().parse().map_err(|_| bad("bad first number"))?;
    let hi: u64 = hi.trim().parse().map_err(|_| bad("bad last number"))?;
    if lo > hi {
        return Err(bad("first is after last"));
    }
    Ok((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_ranges_parse_and_bad_ones_are_named() {
        assert_eq!(parse_frame_range("10..12").unwrap(), (10, 12));
        assert_eq!(parse_frame_range(" 5 .. 5 ").unwrap(), (5, 5));
        for bad in ["10", "a..3", "3..b", "9..2", ""] {
            let e = parse_frame_range(bad).unwrap_err().to_string();
            assert!(e.contains("--frames") && e.contains(bad), "{e}");
        }
    }
}
