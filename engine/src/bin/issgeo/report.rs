//! `issgeo report EXP`: quality control, mosaic, camera scene and HTML
//! report from whatever the earlier stages left in the experiment folder.

use anyhow::Result;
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
    let all = ctx.exp.frames()?;
    let mut whole = issgeo::pipeline::StatusFile::open(&ctx.exp.status_json())?;
    let p = issgeo::pipeline::run::write_products(&ctx, &all, &mut whole)?;
    for (id, why) in &p.rejected {
        println!("{id:<20} rejected  {why}");
    }
    for (what, why) in &p.notes {
        println!("{what:<15} skipped: {why}");
    }
    summary(&whole, &frames);
    if let Some(m) = &p.mosaic {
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
    if let Some(sc) = &p.scene {
        println!("scene           {}", sc.path.display());
    }
    if let Some(r) = &p.report {
        println!("report          {}", r.index.display());
    }
    Ok(())
}
