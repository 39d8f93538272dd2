//! `issgeo synth`: a synthetic timelapse with known truth, laid out as an
//! experiment (raw/ photos with EXIF, exp.toml, truth.json) so that the
//! whole pipeline and `issgeo eval` can run on it.

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use issgeo::camera::{OrientationMode, Pointing};
use issgeo::orbit::Ephemeris;
use issgeo::simulate::{TimelapseSpec, generate};
use issgeo::texture::Texture;

use crate::common::{bundled, parse_size, shared_data};

const HAND_AIMED: [&str; 8] = [
    "frames",
    "interval_s",
    "size",
    "yaw",
    "pitch",
    "roll",
    "k1",
    "clock_offset_s",
];

#[derive(clap::Args)]
pub struct SynthArgs {
    /// Experiment folder to create (with --scenes: the folder of the
    /// scene folders OUT/scene_000, OUT/scene_001, …).
    pub out: PathBuf,
    /// Hard mode: this many random scenes over the whole pointing range,
    /// rendered from a regional 0.005° crop (finer than the pipeline's
    /// reference) with clouds, limb, airglow, stars, lightning, ISS
    /// structure and a Brown k1/k2 lens with a principal-point offset, each
    /// an experiment with only [experiment] mission and [orbit] tle.
    #[arg(long, conflicts_with_all = HAND_AIMED)]
    pub scenes: Option<usize>,
    /// Hard mode: draw every scene over this regional crop (italy_wmed,
    /// us_midwest, japan, mexico, socal_baja; default: any of them).
    #[arg(long, requires = "scenes")]
    pub region: Option<String>,
    /// Hard mode: render from this plate-carrée crop instead (8-bit sRGB
    /// JPEG/PNG), covering --photo-texture-bounds.
    #[arg(long, requires_all = ["scenes", "photo_texture_bounds"], conflicts_with = "region")]
    pub photo_texture: Option<PathBuf>,
    /// Bounds of --photo-texture: lon0,lat0,lon1,lat1 in degrees (west,
    /// south, east, north; the image's upper-left corner is lon0,lat1).
    #[arg(long, requires = "photo_texture", allow_hyphen_values = true)]
    pub photo_texture_bounds: Option<String>,
    /// Hard mode: the folder of the regional crops (default:
    /// ../shared/data/textures/regional_z8 beside the repository).
    #[arg(long, requires = "scenes")]
    pub regional_dir: Option<PathBuf>,
    /// Hard mode: the global texture used outside the crop (default: the
    /// shared 16384×8192 Black Marble when present, else the bundled one).
    #[arg(long, requires = "scenes")]
    pub global_texture: Option<PathBuf>,
    /// Hard mode: TLE text files or folders whose history the scene times
    /// are drawn from (default: the shared 2017-H1 and 2024-25 histories
    /// when present, else the bundled TLE files).
    #[arg(long = "tle", num_args = 1.., requires = "scenes")]
    pub tle: Vec<PathBuf>,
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
    /// Seed of the noise (with --scenes: of everything).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(a: SynthArgs) -> Result<()> {
    if let Some(n) = a.scenes {
        return run_hard(&a, n);
    }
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

/// `issgeo synth OUT --scenes N`: plan, render and write every scene, then
/// a contact sheet of their first frames.
fn run_hard(a: &SynthArgs, n: usize) -> Result<()> {
    use issgeo::simulate::hard::{
        CropBounds, HardGenerator, PhotoTexture, REGIONS, RegionChoice, RegionalTexture,
        SamplerOptions, composite::region_file_name, contact_sheet, load_global_lights,
    };
    use std::collections::HashMap;
    use std::sync::Arc;

    if n == 0 {
        anyhow::bail!("--scenes: need at least one scene");
    }
    let regions: Vec<RegionChoice> = match (&a.photo_texture, &a.photo_texture_bounds) {
        (Some(path), Some(b)) => vec![RegionChoice {
            name: "custom".into(),
            bounds: CropBounds::parse(b).context("--photo-texture-bounds")?,
            path: path.clone(),
        }],
        _ => {
            let dir = a
                .regional_dir
                .clone()
                .unwrap_or_else(|| shared_data("textures/regional_z8"));
            let all: Vec<RegionChoice> = REGIONS
                .iter()
                .map(|(name, bounds)| RegionChoice {
                    name: name.to_string(),
                    bounds: *bounds,
                    path: dir.join(region_file_name(name)),
                })
                .collect();
            let chosen: Vec<RegionChoice> = match &a.region {
                Some(r) => {
                    let Some(c) = all.iter().find(|c| &c.name == r) else {
                        let names: Vec<&str> = REGIONS.iter().map(|(n, _)| *n).collect();
                        anyhow::bail!("--region: '{r}' is none of {}", names.join(", "));
                    };
                    vec![c.clone()]
                }
                None => all.into_iter().filter(|c| c.path.is_file()).collect(),
            };
            if let Some(missing) = chosen.iter().find(|c| !c.path.is_file()) {
                anyhow::bail!("regional crop {} not found", missing.path.display());
            }
            if chosen.is_empty() {
                anyhow::bail!(
                    "no regional crop found in {} (give --regional-dir or --photo-texture)",
                    dir.display()
                );
            }
            chosen
        }
    };
    let global_path = a.global_texture.clone().unwrap_or_else(|| {
        let shared = shared_data("textures/BlackMarble_VIIRS_gibs_platecarree_16384x8192.jpg");
        if shared.is_file() {
            shared
        } else {
            bundled("textures/BlackMarble_VIIRS_4096x2048.jpg")
        }
    });
    let tle_paths: Vec<PathBuf> = if !a.tle.is_empty() {
        a.tle.clone()
    } else {
        let shared: Vec<PathBuf> = [
            "tle/iss_25544_2017-01-01_2017-06-30_spacetrack.txt",
            "tle/iss_25544_from_omm_2024-09-15_2025-03-09.tle",
        ]
        .iter()
        .map(|r| shared_data(r))
        .filter(|p| p.is_file())
        .collect();
        if shared.is_empty() {
            let dir = bundled("tle");
            let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
                .with_context(|| format!("reading {}", dir.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "tle" || x == "txt"))
                .collect();
            v.sort();
            v
        } else {
            shared
        }
    };
    let eph = Ephemeris::from_paths(&tle_paths).context("loading the TLE history")?;
    println!(
        "passes          {} element sets from {}",
        eph.len(),
        tle_paths
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let generator = HardGenerator::new(&eph, regions, SamplerOptions::default())?;
    println!("global texture  {}", global_path.display());
    let global = Arc::new(load_global_lights(&global_path)?);
    let mut crops: HashMap<String, Arc<RegionalTexture>> = HashMap::new();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut firsts = Vec::new();
    for i in 0..n {
        let plan = generator.plan(a.seed, i)?;
        let reg = match crops.get(&plan.region.name) {
            Some(r) => r.clone(),
            None => {
                let r = Arc::new(RegionalTexture::load(
                    &plan.region.path,
                    plan.region.bounds,
                )?);
                crops.insert(plan.region.name.clone(), r.clone());
                r
            }
        };
        let texture = PhotoTexture::new(reg, global.clone(), PhotoTexture::DEFAULT_FEATHER_DEG)?;
        let dir = a.out.join(format!("scene_{i:03}"));
        let t0 = std::time::Instant::now();
        let truth = generator.render(&plan, &texture, &global_path, &dir)?;
        let p = &plan.params;
        println!(
            "scene {i:3}       {} {} {} {:.0} mm {}×{} yaw {:.0}° pitch {:.0}° roll {:.0}°, {} frame(s){}{}{} in {:.1} s → {}",
            plan.region.name,
            plan.time.start_utc.format("%Y-%m-%d %H:%M:%S"),
            p.model,
            p.focal_mm,
            p.width_px,
            p.height_px,
            p.yaw_deg,
            p.pitch_deg,
            p.roll_deg,
            p.frames,
            p.clouds
                .map(|c| format!(", {:.0} % cloud", 100.0 * c.cover))
                .unwrap_or_default(),
            if p.lightning_max_flashes.is_some() {
                ", lightning"
            } else {
                ""
            },
            if p.structure_corner.is_some() {
                ", ISS structure"
            } else {
                ""
            },
            t0.elapsed().as_secs_f64(),
            dir.display()
        );
        let first = dir.join(&truth.frames[0].file);
        firsts.push(
            image::open(&first)
                .with_context(|| format!("reading back {}", first.display()))?
                .to_rgb8(),
        );
    }
    let sheet = contact_sheet(&firsts, 320, 6);
    let path = a.out.join("contact.png");
    issgeo::io::write_atomic(&path, |tmp| {
        sheet
            .save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| issgeo::Error::Io {
                path: path.clone(),
                source: std::io::Error::other(e.to_string()),
            })
    })?;
    println!(
        "wrote           {n} scenes and {} in {}",
        path.display(),
        a.out.display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// The experiment(s) (exp.toml or its folder); with several, a summary
    /// of the pointing over all their frames closes the output.
    #[arg(required = true)]
    pub exp: Vec<PathBuf>,
    /// The truth (default: truth.json in the experiment folder; only with
    /// one experiment).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Whose pointing is scored: the match stage's fitted camera
    /// (`gcps/<id>_camera.json`), the orient stage's record
    /// (`orient/<id>.json`), or `auto` (the camera when it exists, else the
    /// orient record).
    #[arg(long, value_enum, default_value_t = PointingFrom::Auto)]
    pub pointing_from: PointingFrom,
}

/// Which stage's pointing `issgeo eval` scores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PointingFrom {
    Auto,
    Camera,
    Orient,
}

/// Check-point errors of the experiment's `.points` files against the
/// truth, and the pointing error of every frame (see [`PointingFrom`]).
pub fn eval(a: EvalArgs) -> Result<()> {
    if a.truth.is_some() && a.exp.len() > 1 {
        return Err(issgeo::Error::param(
            "--truth",
            "only with one experiment (each has its truth.json)",
        )
        .into());
    }
    let mut all = Vec::new();
    for e in &a.exp {
        let report = eval_one(e, a.truth.as_deref(), a.pointing_from)?;
        if let Some(p) = report.pointing {
            all.extend(p.frames);
        }
    }
    if a.exp.len() > 1 {
        let s = issgeo::eval::PointingSummary::new(all);
        let mut e: Vec<f64> = s.frames.iter().filter_map(|f| f.error_deg).collect();
        e.sort_by(f64::total_cmp);
        let q = |p: f64| -> String {
            if e.is_empty() {
                "-".into()
            } else {
                format!("{:.3}", e[((e.len() - 1) as f64 * p).round() as usize])
            }
        };
        println!(
            "all             {} experiments, {} frames: pointing within {:.1}° for {} ({:.0} %), \
             {} with a pointing; against the centred truth {}, boresight {}; \
             error quartiles {} / {} / {}°, max {}°",
            a.exp.len(),
            s.frames.len(),
            s.threshold_deg,
            s.within_threshold,
            100.0 * s.share_within_threshold,
            s.with_camera,
            s.centred_within_threshold,
            s.boresight_within_threshold,
            q(0.25),
            q(0.5),
            q(0.75),
            q(1.0),
        );
    }
    Ok(())
}

fn eval_one(
    exp: &std::path::Path,
    truth: Option<&std::path::Path>,
    from: PointingFrom,
) -> Result<issgeo::eval::EvalReport> {
    let exp = issgeo::pipeline::Experiment::open(exp)?;
    let truth_path = truth
        .map(std::path::Path::to_path_buf)
        .unwrap_or_else(|| exp.root.join("truth.json"));
    let truth = issgeo::simulate::load_truth(&truth_path)?;
    let frame_id = |f: &issgeo::simulate::FrameTruth| {
        issgeo::pipeline::FrameId::parse(&f.id)
            .ok_or_else(|| issgeo::Error::no_data(format!("'{}' is not a photo ID", f.id)))
    };
    let report = issgeo::eval::evaluate_truth_with_pointing(
        &truth,
        &issgeo::eval::EvalOptions::default(),
        |f| {
            let p = exp.points(&frame_id(f)?);
            if !p.is_file() {
                return Err(issgeo::Error::no_data(format!(
                    "{} does not exist",
                    p.display()
                )));
            }
            Ok(issgeo::gcp::read_points(&p)?.enabled_gcps())
        },
        |f| {
            let id = frame_id(f)?;
            let cam = exp.camera_json(&id);
            let rec = exp.frame_pointing_json(&id);
            let use_camera = match from {
                PointingFrom::Camera => true,
                PointingFrom::Orient => false,
                PointingFrom::Auto => cam.is_file(),
            };
            let path = if use_camera { &cam } else { &rec };
            if !path.is_file() {
                return Err(issgeo::Error::no_data(format!(
                    "{} does not exist",
                    path.display()
                )));
            }
            if use_camera {
                Ok(issgeo::pipeline::stages::FrameCamera::load(path)?
                    .camera()
                    .rot_cam_to_ecef)
            } else {
                Ok(glam::DMat3::from_cols_array(
                    &issgeo::pipeline::orient::FramePointing::load(path)?.rot_cam_to_ecef,
                ))
            }
        },
    )?;
    println!("experiment      {}", exp.root.display());
    print!("{report}");
    let out = exp.root.join("eval.json");
    report.write_json(&out)?;
    println!("wrote           {}", out.display());
    Ok(report)
}
