//! `issgeo match`: learned matches between a photo and its synthetic render.

use std::path::PathBuf;

use anyhow::Result;
use issgeo::matcher::{MatcherConfig, run_match_cli};

#[derive(clap::Args)]
pub struct MatchArgs {
    /// An experiment (exp.toml or its folder): match every frame to its
    /// render, fit its camera and write gcps/<id>.points; the other options
    /// are for a single pair.
    pub exp: Option<PathBuf>,
    /// Redo an experiment's frames even when their GCPs are up to date.
    #[arg(long, requires = "exp")]
    pub force: bool,
    /// Only frames A..B of the experiment.
    #[arg(long, requires = "exp")]
    pub frames: Option<String>,
    /// The real photo.
    #[arg(long, required_unless_present = "exp")]
    pub photo: Option<PathBuf>,
    /// Its synthetic render (from `issgeo render`).
    #[arg(long, required_unless_present = "exp")]
    pub render: Option<PathBuf>,
    /// Output CSV: photo_x,photo_y,render_x,render_y,score,inlier (full-size pixels, centres at +0.5).
    #[arg(long, required_unless_present = "exp")]
    pub out: Option<PathBuf>,
    /// Also draw the matches into this PNG.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Long side the detector sees, pixels.
    #[arg(long, default_value_t = 1024)]
    pub long_side: u32,
    /// Keypoints kept per image.
    #[arg(long, default_value_t = 1024)]
    pub max_keypoints: usize,
    /// RANSAC threshold, pixels of the render.
    #[arg(long, default_value_t = 3.0, value_parser = crate::common::finite_above(0.0, 1000.0))]
    pub ransac_px: f64,
}

pub fn run(a: MatchArgs, threads: usize) -> Result<()> {
    if let Some(exp) = &a.exp {
        return crate::exp::match_frames(&crate::exp::ExpArgs {
            exp: exp.clone(),
            force: a.force,
            frames: a.frames.clone(),
        });
    }
    let (Some(photo), Some(render), Some(out)) = (a.photo.clone(), a.render.clone(), a.out.clone())
    else {
        anyhow::bail!("give an experiment, or --photo, --render and --out");
    };
    let cfg = MatcherConfig {
        long_side: a.long_side,
        max_keypoints: a.max_keypoints,
        ransac_px: a.ransac_px,
        threads,
        ..MatcherConfig::default()
    };
    let s = run_match_cli(&photo, &render, &out, a.png.as_deref(), cfg)?;
    println!(
        "keypoints       photo {}, render {}",
        s.photo_keypoints, s.render_keypoints
    );
    println!(
        "matches         {} ({} inliers, homography RMS {:.2} px)",
        s.matches, s.inliers, s.homography_rms_px
    );
    if let Some(n) = &s.note {
        println!("note            {n}");
    }
    println!(
        "time            {:.1} s (models {:.1} s)",
        s.total_s, s.load_s
    );
    println!("wrote           {}", out.display());
    if let Some(p) = &a.png {
        println!("wrote           {}", p.display());
    }
    Ok(())
}
