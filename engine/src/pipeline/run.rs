//! All stages of an experiment in order, with one progress callback that
//! can cancel (the C ABI hands it GDAL's `GDALProgressFunc` semantics).

use std::path::Path;

use super::context::Context;
use super::layout::{Experiment, FrameState, StatusFile};
use super::{matching, stages};
use crate::{Error, Result};

/// Share of the whole run each stage reports (orient, simulate, match,
/// georef); the match stage counts twice when the clock offset is
/// estimated (a second simulate + match pass uses it).
const WEIGHTS: [f64; 4] = [0.15, 0.1, 0.45, 0.3];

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
    let exp = Experiment::open(exp_path)?;
    let frames = exp.frames()?;
    let status_path = exp.status_json();
    let mut status = StatusFile::load(&status_path)?;
    let ctx = Context::new(exp)?;
    stages::mark_missing(&mut status, &frames);
    let passes = if ctx.exp.config.time.estimate_clock {
        2
    } else {
        1
    };
    let n = frames.len().max(1) as f64;
    let total: f64 = WEIGHTS[0] + (WEIGHTS[1] + WEIGHTS[2]) * passes as f64 + WEIGHTS[3];
    let mut done = 0.0f64;
    let result = (|| -> Result<()> {
        say(progress, done / total, "orient")?;
        stages::orient(&ctx, &frames, force)?;
        done += WEIGHTS[0];
        for pass in 0..passes {
            // The second pass must redo the renders made before the clock fit.
            let force = force || pass > 0;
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
            done += WEIGHTS[1];
            say(progress, done / total, "match")?;
            let mut k = 0.0;
            let base = done;
            matching::match_frames(&ctx, &frames, &mut status, force, |f, _| {
                k += 1.0;
                progress(
                    ((base + WEIGHTS[2] * k / n) / total).min(1.0),
                    &format!("match {}", f.id),
                )
            })?;
            done += WEIGHTS[2];
        }
        say(progress, done / total, "georef")?;
        let mut k = 0.0;
        let base = done;
        stages::georef(&ctx, &frames, &mut status, force || passes > 1, |f, _| {
            k += 1.0;
            progress(
                ((base + WEIGHTS[3] * k / n) / total).min(1.0),
                &format!("georef {}", f.id),
            )
        })?;
        say(progress, 1.0, "done")?;
        Ok(())
    })();
    status.save(&status_path)?;
    result?;
    let mut s = RunSummary {
        frames: frames.len(),
        ok: 0,
        low_confidence: 0,
        rejected: 0,
        missing: 0,
    };
    for f in &frames {
        match status.frames.get(&f.id.to_string()).map(|s| s.state) {
            Some(FrameState::Ok) | None => s.ok += 1,
            Some(FrameState::LowConfidence) => s.low_confidence += 1,
            Some(FrameState::Rejected) => s.rejected += 1,
            Some(FrameState::Missing) => s.missing += 1,
        }
    }
    Ok(s)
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
