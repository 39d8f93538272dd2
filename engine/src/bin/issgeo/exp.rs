//! Sub-commands that work on an experiment folder (`exp.toml` + `raw/`):
//! `orient EXP`, `simulate EXP`, `match EXP`, `georef EXP`, `eval EXP`,
//! and `config --explain`.

use std::path::PathBuf;

use anyhow::Result;
use issgeo::pipeline::context::Context;
use issgeo::pipeline::layout::{Experiment, Frame, FrameState, FrameStatus, StatusFile};
use issgeo::pipeline::{run, stages};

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
        frames = run::slice(&frames, run::parse_frame_range(r)?)?;
    }
    let status = StatusFile::open(&exp.status_json())?;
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
    let (ctx, frames, mut status) = open(a)?;
    stages::mark_missing(&mut status, &frames)?;
    let t = std::time::Instant::now();
    issgeo::pipeline::orient::orient_frames(&ctx, &frames, &mut status, a.force, |f, s| {
        print_status(f, s);
        true
    })?;
    let summary = ctx.exp.orientation_json();
    if frames.iter().any(|f| f.photo.is_some()) && !summary.exists() {
        anyhow::bail!(
            "no frame could be oriented ({} gives each frame's reason)",
            ctx.exp.status_json().display()
        );
    }
    if let Ok(o) = issgeo::pipeline::stages::Orientation::load(&summary) {
        println!(
            "pointing        yaw {:.3} pitch {:.3} roll {:.3} deg ({:?} mode), focal ×{:.4}, k1 {:.4} on {}",
            o.yaw_deg, o.pitch_deg, o.roll_deg, o.mode, o.focal_scale, o.k1, o.frame
        );
        println!(
            "method          {} ({} matches, refinement RMS {:.2} px)",
            o.method, o.matches, o.rms_px
        );
    }
    println!(
        "wrote           {} and {} in {:.1} s",
        ctx.exp.orientation_json().display(),
        ctx.exp.root.join("orient").display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

pub fn simulate(a: &ExpArgs) -> Result<()> {
    let (ctx, frames, mut status) = open(a)?;
    stages::mark_missing(&mut status, &frames)?;
    stages::simulate(&ctx, &frames, &mut status, a.force, |f, s| {
        print_status(f, s);
        true
    })?;
    stages::write_track(&ctx, &ctx.exp.frames()?)?;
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
    stages::mark_missing(&mut status, &frames)?;
    let r =
        issgeo::pipeline::matching::match_frames(&ctx, &frames, &mut status, a.force, |f, s| {
            print_status(f, s);
            true
        });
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
    stages::mark_missing(&mut status, &frames)?;
    let r = stages::georef(&ctx, &frames, &mut status, a.force, |f, s| {
        print_status(f, s);
        true
    });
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

/// `issgeo run EXP`: every stage in order, with a progress bar on a
/// terminal (one line per stage otherwise), then a status line per frame
/// and "N of M frames georeferenced (…)". Exit status 0 when at least one
/// frame was georeferenced (ok or low confidence), 2 when none was (the
/// run itself went through: status.json says why for each frame); an error
/// of the whole timelapse (exp.toml, TLEs, no photo, cancel) is an `Err`
/// (exit status 1, as every command).
pub fn run_all(a: &ExpArgs) -> Result<std::process::ExitCode> {
    let opts = run::RunOptions {
        force: a.force,
        frames: a
            .frames
            .as_deref()
            .map(run::parse_frame_range)
            .transpose()?,
    };
    let t = std::time::Instant::now();
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let bar = crate::common::progress_bar();
    let mut last = String::new();
    let r = run::run_with(&a.exp, &opts, &mut |frac, msg| {
        bar.set_position((1000.0 * frac).round() as u64);
        bar.set_message(msg.to_string());
        // Without a terminal (logs, batch jobs): one line per step.
        if !tty && msg != last {
            println!("[{:5.1}%] {msg}", 100.0 * frac);
            last = msg.to_string();
        }
        true
    });
    bar.finish_and_clear();
    let s = r?;
    let exp = Experiment::open(&a.exp)?;
    let status = StatusFile::load(&exp.status_json())?;
    let mut frames = exp.frames()?;
    if let Some(r) = opts.frames {
        frames = run::slice(&frames, r)?;
    }
    for f in &frames {
        if let Some(st) = status.frames.get(&f.id.to_string()) {
            print_status(f, st);
        }
    }
    println!(
        "frames          {} in {:.1} s (status.json, report/index.html)",
        s.line(),
        t.elapsed().as_secs_f64()
    );
    if s.georeferenced() == 0 {
        eprintln!(
            "issgeo: no frame could be georeferenced ({}); status.json gives each frame's reason",
            s.line()
        );
        return Ok(std::process::ExitCode::from(2));
    }
    Ok(std::process::ExitCode::SUCCESS)
}
