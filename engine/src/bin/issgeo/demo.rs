//! `issgeo demo`: the whole pipeline on the sample bundled in `data/`.
//!
//! 1. A synthetic timelapse with known truth (`issgeo synth`: real orbit,
//!    the bundled VIIRS texture, a 28 mm lens with distortion, a camera
//!    clock 1.5 s off, blur, noise and JPEG), run end to end by
//!    `issgeo run`, then scored against its truth in metres (`issgeo eval`).
//! 2. A real ISS night photo, ISS029-E-28787 (2011, central US) with the
//!    TLE closest to it, run end to end the same way; its score is the
//!    log-luminance NCC of the GeoTIFF against the night-lights reference.
//!
//! No real sequence in the bundled data is long enough for a timelapse, so
//! the timelapse part is synthetic. Every step skips what is up to date, so
//! a second `issgeo demo` only prints the results again.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, FromArgMatches};

use crate::common::bundled;
use crate::exp::{ExpArgs, run_all};

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Output folder.
    #[arg(long, default_value = "issgeo-demo")]
    pub out: PathBuf,
    /// Frames of the synthetic timelapse.
    #[arg(long, default_value_t = 4)]
    pub frames: usize,
    /// Redo everything.
    #[arg(long)]
    pub force: bool,
}

/// The real photo of the demo and its TLE: nothing else is given, the
/// pointing is solved blind (`orientation::blind`).
const REAL_PHOTO: &str = "photos/ISS029-E-28787.JPG";
const REAL_TLE: &str = "tle/iss_25544_2011-10-17_quoted.tle";

pub fn run(a: DemoArgs) -> Result<()> {
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;

    println!(
        "== 1/2 synthetic timelapse with known truth ({} frames)",
        a.frames
    );
    let synth_dir = a.out.join("synthetic");
    if a.force || !synth_dir.join("exp.toml").exists() {
        let n = a.frames.to_string();
        let argv = ["synth", path_str(&synth_dir)?, "--frames", &n];
        let m = crate::synth::SynthArgs::augment_args(clap::Command::new("synth"))
            .try_get_matches_from(argv)?;
        crate::synth::run(crate::synth::SynthArgs::from_arg_matches(&m)?)?;
    }
    run_all(&ExpArgs {
        exp: synth_dir.clone(),
        force: a.force,
        frames: None,
    })?;
    crate::synth::eval(crate::synth::EvalArgs {
        exp: vec![synth_dir.clone()],
        truth: None,
        pointing_from: crate::synth::PointingFrom::Auto,
    })?;

    println!("\n== 2/2 real photo {REAL_PHOTO}");
    let real_dir = a.out.join("real-ISS029-E-28787");
    write_real_experiment(&real_dir)?;
    run_all(&ExpArgs {
        exp: real_dir.clone(),
        force: a.force,
        frames: None,
    })?;

    println!(
        "\ndemo finished in {:.0} s; outputs:",
        t0.elapsed().as_secs_f64()
    );
    for dir in [&synth_dir, &real_dir] {
        println!("  {}", dir.display());
        for rel in ["geo", "geo2", "report/index.html"] {
            let p = dir.join(rel);
            if p.exists() {
                println!("    {}", p.display());
            }
        }
    }
    Ok(())
}

/// The real photo's experiment folder: the photo in raw/, and an exp.toml
/// with the mission and the bundled TLE only, as a new user would write it
/// (no pointing window: the orient stage solves the pointing blind).
fn write_real_experiment(dir: &Path) -> Result<()> {
    let raw = dir.join("raw");
    std::fs::create_dir_all(&raw).with_context(|| format!("creating {}", raw.display()))?;
    let photo = bundled(REAL_PHOTO);
    let dest = raw.join("ISS029-E-28787.JPG");
    if !dest.exists() {
        std::fs::copy(&photo, &dest)
            .with_context(|| format!("copying {} to {}", photo.display(), dest.display()))?;
    }
    let tle = bundled(REAL_TLE);
    let exp = format!(
        "# Made by `issgeo demo`: one real ISS night photo, run end to end.\n\
         [experiment]\nmission = \"ISS029\"\n\n\
         [orbit]\ntle = [{tle:?}]\n",
        tle = path_str(&tle)?
    );
    let path = dir.join("exp.toml");
    // Rewritten only when different, so that a rerun finds its outputs up to date.
    if std::fs::read_to_string(&path).ok().as_deref() != Some(exp.as_str()) {
        issgeo::io::write_bytes_atomic(&path, exp.as_bytes())?;
    }
    Ok(())
}

fn path_str(p: &Path) -> Result<&str> {
    p.to_str()
        .with_context(|| format!("{} is not valid UTF-8", p.display()))
}
