//! `issgeo synth`: a synthetic timelapse with known truth, laid out as an
//! experiment (raw/ photos with EXIF, exp.toml, truth.json) so that the
//! whole pipeline and `issgeo eval` can run on it.

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use issgeo::camera::{OrientationMode, Pointing};
use issgeo::orbit::Ephemeris;
use issgeo::simulate::{TimelapseSpec, generate};
use issgeo::texture::Texture;

use crate::common::{bundled, parse_size};

#[derive(clap::Args)]
pub struct SynthArgs {
    /// Experiment folder to create.
    pub out: PathBuf,
    /// Number of frames.
    #[arg(long, default_value_t = 3)]
    pub frames: usize,
    /// Seconds between frames.
    #[arg(long, default_value_t = 1.0)]
    pub interval_s: f64,
    /// Image size.
    #[arg(long, default_value = "1424x948")]
    pub size: String,
    /// True pointing of the first frame, degrees (North mode).
    #[arg(long, default_value_t = -40.0, allow_hyphen_values = true)]
    pub yaw: f64,
    #[arg(long, default_value_t = 50.0)]
    pub pitch: f64,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub roll: f64,
    /// Lens distortion k1 of the "photos".
    #[arg(long, default_value_t = -0.01, allow_hyphen_values = true)]
    pub k1: f64,
    /// Camera clock error: EXIF time = true time − this, seconds.
    #[arg(long, default_value_t = 1.5, allow_hyphen_values = true)]
    pub clock_offset_s: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(a: SynthArgs) -> Result<()> {
    let (w, h) = parse_size(&a.size)?;
    let spec = TimelapseSpec {
        frames: a.frames,
        interval_s: a.interval_s,
        width_px: w,
        height_px: h,
        k1: a.k1,
        pointing: Pointing::from_degrees(a.yaw, a.pitch, a.roll, OrientationMode::North),
        clock_offset_s: a.clock_offset_s,
        seed: a.seed,
        ..TimelapseSpec::default()
    };
    let eph = Ephemeris::from_paths(&[bundled("tle")]).context("loading the bundled TLEs")?;
    let tex = Texture::load(&bundled("textures/BlackMarble_VIIRS_4096x2048.jpg"))?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let truth = generate(&spec, &eph, &tex, &a.out)?;
    // The experiment: a search window 20° wide around a guess 10° off the
    // truth in yaw and 5° in pitch (what an operator reading the photo by
    // eye would give), and the clock estimated from the matches.
    let exp = format!(
        "# Synthetic timelapse made by `issgeo synth` (truth in truth.json).\n\
         [experiment]\nmission = \"ISS999\"\n\n\
         [time]\nestimate_clock = true\n\n\
         [search]\nyaw = {{ min_deg = {:.1}, max_deg = {:.1}, step_deg = 10.0 }}\n\
         pitch = {{ min_deg = {:.1}, max_deg = {:.1}, step_deg = 5.0 }}\n\
         fine_half_window_deg = [6.0, 4.0, 0.0]\nfine_step_deg = [2.0, 1.0, 1.0]\n\
         match_top_k = 3\n\n\
         [refine]\nfit_k1 = true\n\n[fit]\nfit_k1 = true\n",
        a.yaw - 20.0,
        a.yaw + 20.0,
        a.pitch - 10.0,
        a.pitch + 10.0,
    );
    issgeo::io::write_bytes_atomic(&a.out.join("exp.toml"), exp.as_bytes())?;
    println!(
        "wrote           {} frames, truth.json and exp.toml in {}",
        truth.frames.len(),
        a.out.display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// The experiment (exp.toml or its folder).
    pub exp: PathBuf,
    /// The truth (default: truth.json in the experiment folder).
    #[arg(long)]
    pub truth: Option<PathBuf>,
}

/// Check-point errors of the experiment's `.points` files against the truth.
pub fn eval(a: EvalArgs) -> Result<()> {
    let exp = issgeo::pipeline::Experiment::open(&a.exp)?;
    let truth_path = a
        .truth
        .clone()
        .unwrap_or_else(|| exp.root.join("truth.json"));
    let truth = issgeo::simulate::load_truth(&truth_path)?;
    let report =
        issgeo::eval::evaluate_truth(&truth, &issgeo::eval::EvalOptions::default(), |f| {
            let id = issgeo::pipeline::FrameId::parse(&f.id)
                .ok_or_else(|| issgeo::Error::no_data(format!("'{}' is not a photo ID", f.id)))?;
            Ok(issgeo::gcp::read_points(&exp.points(&id))?.enabled_gcps())
        })?;
    print!("{report}");
    let out = exp.root.join("eval.json");
    report.write_json(&out)?;
    println!("wrote           {}", out.display());
    Ok(())
}
