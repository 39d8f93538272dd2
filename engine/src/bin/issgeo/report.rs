//! `issgeo report EXP`: quality control, mosaic, camera scene and HTML
//! report from whatever the earlier stages left in the experiment folder.

use anyhow::Result;
use issgeo::Error;
use issgeo::pipeline::{qc, stages};

use crate::exp::{ExpArgs, open, print_status, summary};

#[derive(clap::Args)]
pub struct ReportArgs {
    #[command(flatten)]
    pub exp: ExpArgs,
    /// Keep status.json as it is (no quality control).
    #[arg(long)]
    pub no_qc: bool,
}

/// Run a step that may have nothing to work on: `NoData` is a note, not a failure.
fn optional<T>(what: &str, r: issgeo::Result<T>) -> Result<Option<T>> {
    match r {
        Ok(v) => Ok(Some(v)),
        Err(Error::NoData { message }) => {
            println!("{what:<15} skipped: {message}");
            Ok(None)
        }
        Err(e) => Err(e.into()),
    }
}

pub fn run(a: &ReportArgs) -> Result<()> {
    let (ctx, frames, mut status) = open(&a.exp)?;
    stages::mark_missing(&mut status, &frames)?;
    if !a.no_qc {
        let q = qc::assess(&ctx, &frames, &mut status)?;
        status.save(&ctx.exp.status_json())?;
        for f in &frames {
            if let Some(s) = status
                .frames
                .get(&f.id.to_string())
                .filter(|s| s.stage == "qc")
            {
                print_status(f, s);
            }
        }
        println!(
            "qc              {} assessed: {} ok, {} low-confidence, {} rejected ({} not assessed)",
            q.assessed, q.ok, q.low_confidence, q.rejected, q.not_assessed
        );
    }
    summary(&status, &frames);
    let exp = &ctx.exp;
    if let Some(m) = optional(
        "mosaic",
        issgeo::export::mosaic::write_mosaic(exp, &frames, &status),
    )? {
        let (w, s, e, n) = m.bounds_deg;
        println!(
            "mosaic          {} ({} frames, {} left out; lon {w:.3}..{e:.3}, lat {s:.3}..{n:.3} deg)",
            m.vrt.display(),
            m.included.len(),
            m.excluded.len()
        );
        if let Some(c) = &m.cog {
            println!("cog             {}", c.display());
        }
    }
    if let Some(p) = optional(
        "scene",
        issgeo::export::scene::write_scene(&ctx, &frames, &status),
    )? {
        println!("scene           {}", p.display());
    }
    let index = issgeo::report::write_report(exp, &frames, &status)?;
    println!("report          {}", index.display());
    Ok(())
}
