//! `issgeo match`: learned matches between a photo and its synthetic render.

use std::path::PathBuf;

use anyhow::Result;
use issgeo::matcher::{MatcherConfig, run_match_cli};

#[derive(clap::Args)]
pub struct MatchArgs {
    /// The real photo.
    #[arg(long)]
    pub photo: PathBuf,
    /// Its synthetic render (from `issgeo render`).
    #[arg(long)]
    pub render: PathBuf,
    /// Output CSV: photo_x,photo_y,render_x,render_y,score,inlier (full-size pixels, centres at +0.5).
    #[arg(long)]
    pub out: PathBuf,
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
    #[arg(long, default_value_t = 3.0)]
    pub ransac_px: f64,
}

pub fn run(a: MatchArgs, threads: usize) -> Result<()> {
    let cfg = MatcherConfig {
        long_side: a.long_side,
        max_keypoints: a.max_keypoints,
        ransac_px: a.ransac_px,
        threads,
        ..MatcherConfig::default()
    };
    let s = run_match_cli(&a.photo, &a.render, &a.out, a.png.as_deref(), cfg)?;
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
    println!("wrote           {}", a.out.display());
    if let Some(p) = &a.png {
        println!("wrote           {}", p.display());
    }
    Ok(())
}
