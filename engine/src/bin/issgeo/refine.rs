//! `issgeo refine EXP`: the VIIRS refinement of an experiment (paper §2.8):
//! viirs/<id>_viirs.tif, flow/<id>_flow.npy (+ .json), gcps/<id>_corrected.points
//! and the second georeferencing in geo2/.

use anyhow::Result;
use issgeo::pipeline::refine;
use issgeo::pipeline::stages;

use crate::exp::{ExpArgs, open, print_status, summary};

pub fn run(a: &ExpArgs) -> Result<()> {
    let (ctx, frames, mut status) = open(a)?;
    if !ctx.exp.config.flow.enabled {
        println!("refinement      disabled ([flow] enabled = false)");
        return Ok(());
    }
    stages::mark_missing(&mut status, &frames)?;
    let r = refine::refine(&ctx, &frames, &mut status, a.force, |f, s| {
        print_status(f, s);
        true
    });
    status.save(&ctx.exp.status_json())?;
    r?;
    summary(&status, &frames);
    println!("reference       {}", refine::reference_path(&ctx).display());
    println!(
        "outputs         {}, {}, gcps/*_corrected.points, {}",
        ctx.exp.root.join("viirs").display(),
        ctx.exp.root.join("flow").display(),
        refine::geo2_dir(&ctx.exp).display()
    );
    Ok(())
}
