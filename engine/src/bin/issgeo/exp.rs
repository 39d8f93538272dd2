//! Sub-commands that work on an experiment folder (`exp.toml` + `raw/`):
//! `orient EXP`, `simulate EXP`, `match EXP`, `georef EXP`, `eval EXP`,
//! and `config --explain`.

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use issgeo::pipeline::context::Context;
use issgeo::pipeline::layout::{Experiment, Frame, FrameState, FrameStatus, StatusFile};
use issgeo::pipeline::stages;

/// Arguments shared by the experiment sub-commands.
#[derive(clap::Args, Clone, Debug)]
pub struct ExpArgs {
    /// The experiment: its exp.toml or the folder holding it.
    pub exp: PathBuf,
    /// Redo frames whose outputs are already complete.
    #[arg(long)]
    pub force: bool,
    /// Process only frames A..B (inclusive frame numbers, e.g. 364481..364490).
    #[arg(long)]
    pub frames: Option<String>,
}

/// Open the experiment, its frames (sliced by `--frames`) and its status file.
pub fn open(a: &ExpArgs) -> Result<(Context, Vec<Frame>, StatusFile)> {
    let exp = Experiment::open(&a.exp)?;
    let mut frames = exp.frames()?;
    if let Some(r) = &a.frames {
        let (lo, hi) = r
            .split_once("..")
            .with_context(|| format!("--frames '{r}': expected A..B"))?;
        let lo: u64 = lo
            .trim()
            .parse()
            .with_context(|| format!("--frames '{r}': bad start"))?;
        let hi: u64 = hi
            .trim()
            .parse()
            .with_context(|| format!("--frames '{r}': bad end"))?;
        frames.retain(|f| (lo..=hi).contains(&f.id.number));
        if frames.is_empty() {
            anyhow::bail!("--frames {r}: no frame of the experiment is in that range");
        }
    }
    let status = StatusFile::load(&exp.status_json())?;
    let ctx = Context::new(exp)?;
    Ok((ctx, frames, status))
}

/// One status line per frame.
pub fn print_status(f: &Frame, s: &FrameStatus) {
    let state = match s.state {
        FrameState::Ok => "ok",
        FrameState::LowConfidence => "low-confidence",
        FrameState::Rejected => "rejected",
        FrameState::Missing => "missing",
    };
    let metrics: Vec<String> = s
        .metrics
        .iter()
        .filter(|(k, _)| k.as_str() != "skipped")
        .map(|(k, v)| {
            if v.fract() == 0.0 && v.abs() < 1e9 {
                format!("{k}={v:.0}")
            } else {
                format!("{k}={v:.3}")
            }
        })
        .collect();
    let skipped = if s.metrics.contains_key("skipped") {
        " (up to date)"
    } else {
        ""
    };
    println!(
        "{:<20} {:<9} {:<15}{}{}{}",
        f.id.to_string(),
        s.stage,
        state,
        s.reason
            .as_deref()
            .map(|r| format!("{r}  "))
            .unwrap_or_default(),
        metrics.join(" "),
        skipped
    );
}

pub fn orient(a: &ExpArgs) -> Result<()> {
    let (ctx, frames, _) = open(a)?;
    let t = std::time::Instant::now();
    let (o, cached) = stages::orient(&ctx, &frames, a.force)?;
    println!(
        "pointing        yaw {:.3} pitch {:.3} roll {:.3} deg ({:?} mode), focal ×{:.4}, k1 {:.4}",
        o.yaw_deg, o.pitch_deg, o.roll_deg, o.mode, o.focal_scale, o.k1
    );
    println!(
        "method          {} on {} (SSIM {:.4}, {} matches, refinement RMS {:.2} px, {} renders)",
        o.method, o.frame, o.ssim, o.matches, o.rms_px, o.evaluations
    );
    if cached {
        println!("cached          {}", ctx.exp.orientation_json().display());
    } else {
        println!(
            "wrote           {} in {:.1} s",
            ctx.exp.orientation_json().display(),
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

pub fn simulate(a: &ExpArgs) -> Result<()> {
    let (ctx, frames, mut status) = open(a)?;
    stages::mark_missing(&mut status, &frames);
    stages::simulate(&ctx, &frames, &mut status, a.force, |f, s| {
        print_status(f, s);
        true
    })?;
    status.save(&ctx.exp.status_json())?;
    println!("wrote           {}", ctx.exp.track_csv().display());
    Ok(())
}

#[derive(clap::Args)]
pub struct ConfigArgs {
    /// Print the documented configuration with every key and its default.
    #[arg(long)]
    pub explain: bool,
    /// Check an exp.toml and print it with every default filled in.
    pub check: Option<PathBuf>,
}

pub fn config(a: &ConfigArgs) -> Result<()> {
    if let Some(p) = &a.check {
        let e = Experiment::open(p)?;
        print!("{}", e.config.to_toml()?);
        return Ok(());
    }
    if a.explain {
        print!("{}", issgeo::pipeline::config::EXAMPLE);
        return Ok(());
    }
    anyhow::bail!("give --explain, or an exp.toml to check")
}

pub fn match_frames(a: &ExpArgs) -> Result<()> {
    let (ctx, frames, mut status) = open(a)?;
    stages::mark_missing(&mut status, &frames);
    let r =
        issgeo::pipeline::matching::match_frames(&ctx, &frames, &mut status, a.force, |f, s| {
            print_status(f, s);
            true
        });
    status.save(&ctx.exp.status_json())?;
    r?;
    if let Ok(c) = std::fs::read_to_string(ctx.exp.clock_json()) {
        if let Ok(c) = serde_json::from_str::<stages::ClockOffset>(&c) {
            println!(
                "clock offset    {:+.3} ± {:.3} s over {} frames ({} observations)",
                c.offset_s, c.sigma_s, c.frames, c.observations
            );
        }
    }
    summary(&status, &frames);
    Ok(())
}

pub fn georef(a: &ExpArgs) -> Result<()> {
    let (ctx, frames, mut status) = open(a)?;
    stages::mark_missing(&mut status, &frames);
    let r = stages::georef(&ctx, &frames, &mut status, a.force, |f, s| {
        print_status(f, s);
        true
    });
    status.save(&ctx.exp.status_json())?;
    r?;
    summary(&status, &frames);
    println!("outputs         {}", ctx.exp.geo_dir().display());
    Ok(())
}

/// Counts of frame states.
pub fn summary(status: &StatusFile, frames: &[Frame]) {
    let mut n = [0usize; 4];
    for f in frames {
        match status.frames.get(&f.id.to_string()).map(|s| s.state) {
            Some(FrameState::Ok) | None => n[0] += 1,
            Some(FrameState::LowConfidence) => n[1] += 1,
            Some(FrameState::Rejected) => n[2] += 1,
            Some(FrameState::Missing) => n[3] += 1,
        }
    }
    println!(
        "frames          {} ok, {} low-confidence, {} rejected, {} missing",
        n[0], n[1], n[2], n[3]
    );
}

/// `issgeo run EXP`: every stage in order.
pub fn run_all(a: &ExpArgs) -> Result<()> {
    if a.frames.is_some() {
        anyhow::bail!("--frames is not supported by `run` yet; run the stages one by one");
    }
    let t = std::time::Instant::now();
    let mut last = String::new();
    let s = issgeo::pipeline::run::run(&a.exp, a.force, &mut |frac, msg| {
        let stage = msg.split_whitespace().next().unwrap_or("").to_string();
        if stage != last {
            println!("[{:5.1}%] {msg}", 100.0 * frac);
            last = stage;
        }
        true
    })?;
    println!(
        "frames          {} ok, {} low-confidence, {} rejected, {} missing, in {:.1} s (status.json)",
        s.ok,
        s.low_confidence,
        s.rejected,
        s.missing,
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
