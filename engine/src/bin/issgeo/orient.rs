//! `issgeo orient`: the camera pointing of a photo by the coarse-to-fine
//! search of paper §2.3, cached in `orientation.json`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use issgeo::camera::{OrientationMode, exif, sensor};
use issgeo::orientation::search::{self, AngleRange, Scene, SearchConfig};
use issgeo::texture::Reference;

use crate::common::{OffsetArgs, OrbitArgs, bundled, parse_sensor_mm};

#[derive(clap::Args)]
pub struct OrientArgs {
    /// An experiment (exp.toml or its folder): orient its timelapse with the
    /// settings of its [search] and [refine] sections; the other options
    /// are for a single photo.
    pub exp: Option<PathBuf>,
    /// Redo an experiment's orientation even when orientation.json matches.
    #[arg(long, requires = "exp")]
    pub redo: bool,
    /// The (first) photo of the timelapse.
    #[arg(long, required_unless_present = "exp")]
    pub photo: Option<PathBuf>,
    /// Night-lights texture (default: the bundled one).
    #[arg(long)]
    pub texture: Option<PathBuf>,
    /// Orientation mode: north or forward.
    #[arg(long, default_value = "north")]
    pub mode: String,
    /// Coarse yaw grid MIN:MAX:STEP, degrees.
    #[arg(long, default_value = "-180:170:10", allow_hyphen_values = true)]
    pub yaw: String,
    /// Coarse pitch grid MIN:MAX:STEP, degrees.
    #[arg(long, default_value = "0:70:5", allow_hyphen_values = true)]
    pub pitch: String,
    /// Roll grid MIN:MAX:STEP, degrees (a single value fixes it).
    #[arg(long, default_value = "0:0:1", allow_hyphen_values = true)]
    pub roll: String,
    /// Long side of the search renders, pixels.
    #[arg(long, default_value_t = 320)]
    pub long_side: u32,
    /// Sensor size override, mm (e.g. 36x23.9).
    #[arg(long)]
    pub sensor: Option<String>,
    /// Folder for orientation.json (the cache).
    #[arg(long, required_unless_present = "exp")]
    pub out: Option<PathBuf>,
    /// Ignore a cached result.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub orbit: OrbitArgs,
    #[command(flatten)]
    pub offset: OffsetArgs,
}

fn parse_range(s: &str, what: &str) -> Result<AngleRange> {
    let v: Vec<&str> = s.split(':').collect();
    if v.len() != 3 {
        bail!("--{what} '{s}': expected MIN:MAX:STEP in degrees");
    }
    let f = |x: &str, lo: f64, hi: f64| {
        let v = x
            .trim()
            .parse::<f64>()
            .with_context(|| format!("--{what} '{s}': '{x}' is not a number"))?;
        if !(v.is_finite() && v >= lo && v <= hi) {
            bail!("--{what} '{s}': {v} is outside [{lo}, {hi}] degrees");
        }
        Ok(v)
    };
    let step = f(v[2], 0.0, 360.0)?;
    if step <= 0.0 {
        bail!("--{what} '{s}': the step {step} must be > 0 degrees");
    }
    let lim = if what == "pitch" { 90.0 } else { 360.0 };
    Ok(AngleRange {
        min_deg: f(v[0], -lim, lim)?,
        max_deg: f(v[1], -lim, lim)?,
        step_deg: step,
    })
}

pub fn run(a: OrientArgs) -> Result<()> {
    if let Some(exp) = &a.exp {
        return crate::exp::orient(&crate::exp::ExpArgs {
            exp: exp.clone(),
            force: a.redo,
            frames: None,
        });
    }
    let (Some(photo), Some(out)) = (a.photo.clone(), a.out.clone()) else {
        bail!("give an experiment, or --photo and --out");
    };
    let (photo_path, out_dir) = (photo, out);
    let earth = a.orbit.earth_model()?;
    let info = exif::read_photo_info(&photo_path)?;
    let sensor_override = a.sensor.as_deref().map(parse_sensor_mm).transpose()?;
    let k = sensor::intrinsics_for_photo(&info, sensor_override)?;
    let t = a.offset.offset().apply(info.time_utc);
    let eph = a.orbit.load()?;
    let state = eph.state_at(t, a.orbit.max_gap())?;
    let tex_path = a
        .texture
        .clone()
        .unwrap_or_else(|| bundled(issgeo::pipeline::context::DEFAULT_REFERENCE));
    // The whole disc the ISS sees, at the footprint of a nadir pixel of
    // the search renders.
    let reference = Reference::open(&tex_path)?;
    let height_m = earth.to_geodetic(state.pos_ecef_m).height_m.max(1.0);
    let footprint_rad = height_m * k.sensor_width_m.max(k.sensor_height_m)
        / k.focal_m
        / f64::from(a.long_side.max(1))
        / 6_371_000.0;
    let disc = issgeo::texture::visible_disc_bounds(&earth, state.pos_ecef_m, 0.0);
    let texture = reference.texture_for_region(disc, footprint_rad)?;
    let mode: OrientationMode = a.mode.parse()?;
    let cfg = SearchConfig {
        mode,
        yaw: parse_range(&a.yaw, "yaw")?,
        pitch: parse_range(&a.pitch, "pitch")?,
        roll: parse_range(&a.roll, "roll")?,
        render_long_side: a.long_side,
        alpha: 0.0,
        ..SearchConfig::default()
    };
    let scene = Scene {
        intrinsics: k,
        earth,
        position_ecef_m: state.pos_ecef_m,
        velocity_ecef_m_s: state.vel_ecef_m_s,
        texture: &texture,
    };
    let bytes =
        std::fs::read(&photo_path).with_context(|| format!("reading {}", photo_path.display()))?;
    let tex_id = format!(
        "{}:{}",
        tex_path.display(),
        std::fs::metadata(&tex_path).map(|m| m.len()).unwrap_or(0)
    );
    let hash = search::inputs_hash(&bytes, &scene, &tex_id, &cfg);
    let cache = out_dir.join("orientation.json");
    let started = std::time::Instant::now();
    let result = match (a.force, search::load_cache(&cache, &hash)) {
        (false, Some(r)) => {
            println!("cached          {}", cache.display());
            r
        }
        _ => {
            let photo = image::open(&photo_path)
                .with_context(|| format!("decoding {}", photo_path.display()))?
                .to_luma8();
            let (w, h) = search::search_size(k.width_px, k.height_px, a.long_side);
            let gray = search::prepare_photo(&photo, w, h);
            let r = search::search(&scene, &gray, &cfg, None)?;
            search::save_cache(&cache, &hash, &r)?;
            r
        }
    };
    let b = result.best;
    println!(
        "pointing        yaw {:.2} pitch {:.2} roll {:.2} deg ({:?} mode)",
        b.yaw_deg, b.pitch_deg, b.roll_deg, result.mode
    );
    println!(
        "score           SSIM {:.4} (coarse best {:.4} at yaw {:.1} pitch {:.1})",
        b.ssim, result.coarse_best.ssim, result.coarse_best.yaw_deg, result.coarse_best.pitch_deg
    );
    println!(
        "renders         {} in {:.1} s",
        result.evaluations,
        started.elapsed().as_secs_f64()
    );
    println!("wrote           {}", cache.display());
    Ok(())
}
