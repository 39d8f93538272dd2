//! `issgeo demo`: the pipeline on the sample bundled in `data/`.
//!
//! Today the pipeline runs up to the learned matches: for each bundled photo
//! it prints what `info` knows, estimates the pointing by the coarse-to-fine
//! SSIM search (`orient`, cached), renders the view from the ISS at that
//! pointing, writes a side-by-side PNG (photo | render), and matches the photo
//! to the render with DISK + LightGlue (`match`: CSV and a drawing).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::common::{OffsetArgs, OrbitArgs, bundled};
use crate::render::RenderArgs;

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Output folder.
    #[arg(long, default_value = "issgeo-demo")]
    pub out: PathBuf,
}

/// The bundled sample: photo, and the search window (yaw, pitch, roll as
/// MIN:MAX:STEP degrees, North mode) around a pointing read off the photo by
/// eye (the horizon near the top, the Gulf of Lion ahead: about 0/46/8).
const SAMPLE: &[(&str, &str, &str, &str)] = &[(
    "photos/ISS053-E-13244.JPG",
    "-60:60:10",
    "20:70:5",
    "-10:10:5",
)];

pub fn run(a: DemoArgs) -> Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    for &(rel, yaw_range, pitch_range, roll_range) in SAMPLE {
        let photo = bundled(rel);
        println!("== {}", photo.display());
        let orbit = OrbitArgs {
            tle: vec![],
            max_gap_days: issgeo::orbit::DEFAULT_MAX_GAP_DAYS,
            allow_gap: false,
            earth: "wgs84".into(),
        };
        crate::info::run(crate::info::InfoArgs {
            photos: vec![photo.clone()],
            orbit: orbit.clone(),
            offset: OffsetArgs::default(),
            sensor: None,
            json: false,
        })?;
        crate::orient::run(crate::orient::OrientArgs {
            exp: None,
            redo: false,
            photo: Some(photo.clone()),
            texture: None,
            mode: "north".into(),
            yaw: yaw_range.into(),
            pitch: pitch_range.into(),
            roll: roll_range.into(),
            long_side: 320,
            sensor: None,
            out: Some(a.out.clone()),
            force: false,
            orbit: orbit.clone(),
            offset: OffsetArgs::default(),
        })?;
        let cached: issgeo::orientation::search::SearchCache = serde_json::from_str(
            &std::fs::read_to_string(a.out.join("orientation.json"))
                .context("reading orientation.json")?,
        )?;
        let (yaw, pitch, roll) = (
            cached.result.best.yaw_deg,
            cached.result.best.pitch_deg,
            cached.result.best.roll_deg,
        );
        crate::render::run(RenderArgs {
            photo: Some(photo.clone()),
            time: None,
            focal: None,
            size: None,
            sensor: None,
            scale: 1.0,
            yaw,
            pitch,
            roll,
            mode: "north".into(),
            k1: 0.0,
            texture: None,
            dem: None,
            exposure: 1.0,
            bits: 8,
            out: a.out.clone(),
            orbit,
            offset: OffsetArgs::default(),
        })?;
        let stem = photo
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let sim = a.out.join(format!("{stem}_sim.png"));
        let pair = a.out.join(format!("{stem}_photo_vs_sim.png"));
        side_by_side(&photo, &sim, &pair)?;
        println!("wrote           {}", pair.display());
        crate::match_cmd::run(
            crate::match_cmd::MatchArgs {
                photo: photo.clone(),
                render: sim.clone(),
                out: a.out.join(format!("{stem}_matches.csv")),
                png: Some(a.out.join(format!("{stem}_matches.png"))),
                long_side: 640,
                max_keypoints: 1024,
                ransac_px: 3.0,
            },
            0,
        )?;
    }
    println!("\ndemo outputs are in {}", a.out.display());
    Ok(())
}

/// Photo (grey) and render next to each other, same height.
fn side_by_side(photo: &Path, sim: &Path, out: &Path) -> Result<()> {
    let p = image::open(photo)
        .with_context(|| format!("reading {}", photo.display()))?
        .to_luma8();
    let s = image::open(sim)
        .with_context(|| format!("reading {}", sim.display()))?
        .to_luma8();
    let s = image::imageops::resize(
        &s,
        p.width(),
        p.height(),
        image::imageops::FilterType::Triangle,
    );
    let mut canvas = image::GrayImage::new(p.width() * 2 + 8, p.height());
    image::imageops::replace(&mut canvas, &p, 0, 0);
    image::imageops::replace(&mut canvas, &s, (p.width() + 8) as i64, 0);
    issgeo::io::write_atomic(out, |tmp| {
        canvas
            .save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| issgeo::Error::Io {
                path: out.to_path_buf(),
                source: std::io::Error::other(e.to_string()),
            })
    })?;
    Ok(())
}
