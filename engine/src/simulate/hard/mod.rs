//! A hard synthetic generator: random scenes over the whole pointing range,
//! rendered from a texture finer than the pipeline's reference, with what
//! makes real ISS night photos difficult (`issgeo synth OUT --scenes N`).
//!
//! Where [`super::truth::generate`] renders a hand-aimed timelapse from the
//! very texture the pipeline matches against, a hard scene
//!
//! - is drawn from a seed ([`sampler::sample_params`]): yaw 0–360°, pitch
//!   0–75° off nadir, roll ±180°, 17–85 mm on a Nikon D3S/D4/D5/Z 9, 640 to
//!   1600 px wide, 1–3 frames 1 s apart, a Brown lens with `k1`, `k2` and a
//!   principal-point offset (the pipeline models only `k1`), and random
//!   exposure, blur, noise, JPEG quality, clouds, lightning and ISS
//!   structure;
//! - is placed at a real instant of a TLE history when that pointing aims
//!   inside the chosen regional crop at night ([`sampler::PassTable`]);
//! - is rendered ([`shade`], [`photo`]) from a 0.005° regional crop
//!   feathered into a global texture ([`composite::PhotoTexture`]), with
//!   the colour product's blue base keyed out, through fractal clouds, with
//!   the limb, airglow, stars, lightning, ISS structure, vignetting, blur,
//!   bloom, noise and a JPEG with the EXIF the pipeline reads;
//! - is written as an experiment a new user would write: `raw/<ID>.JPG`,
//!   `exp.toml` holding only `[experiment] mission` and `[orbit] tle`, the
//!   element sets around the scene in `iss.tle` (lines copied from the
//!   history), and `truth.json` ([`super::Truth`] with the true lens per
//!   frame and this scene's [`HardScene`]), which `issgeo eval` reads.
//!
//! Everything is a pure function of the seed, the scene index and the
//! inputs (ephemeris, textures): the same seed gives the same bytes, on any
//! number of threads.

pub mod composite;
pub mod lens;
pub mod noise;
pub mod photo;
pub mod sampler;
pub mod shade;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use chrono::{DateTime, Duration, Utc};
use glam::DVec3;

pub use composite::{
    CropBounds, PhotoTexture, REGIONS, RegionalTexture, load_global_lights, region_bounds,
};
pub use lens::{BrownLens, TrueCamera};
pub use sampler::{PassTable, SamplerOptions, SceneParams, TimeChoice, sample_params};

use self::noise::{Rng, hash2};
use self::photo::{Develop, StructurePolygon, develop, structure_polygons};
use self::shade::{CloudField, Flash, FrameShading, StarField, add_stars, shade_frame};
use super::exif_writer::{ExifFields, encode_jpeg_with_exif, round_to_ms};
use super::truth::{Degradation, FrameTruth, TRUTH_FORMAT, TimelapseSpec, Truth};
use crate::camera::{Camera, Intrinsics, OrientationMode, Pointing, sensor_size_m};
use crate::earth::{EarthModel, Geodetic};
use crate::orbit::Ephemeris;
use crate::{Error, Result};

/// Mission prefix of the hard scenes' photo IDs.
pub const MISSION: &str = "ISS998";

/// A crop the scenes may be drawn over: its name, bounds and image file.
#[derive(Clone, Debug, PartialEq)]
pub struct RegionChoice {
    pub name: String,
    pub bounds: CropBounds,
    pub path: PathBuf,
}

/// What a hard scene adds to `truth.json` (its `scene` field).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HardScene {
    /// "issgeo synth --scenes".
    pub generator: String,
    /// Seed given on the command line and this scene's index.
    pub seed: u64,
    pub index: usize,
    pub params: SceneParams,
    pub crop: CropBounds,
    /// The regional crop the photos were rendered from, and the global
    /// texture used outside it (feathered over `feather_deg`).
    pub photo_texture: PathBuf,
    pub global_texture: PathBuf,
    pub feather_deg: f64,
    pub time: TimeChoice,
    /// fBm level above which there is cloud (when the scene is cloudy).
    pub cloud_threshold: Option<f64>,
    /// ISS structure drawn over every frame (normalised image coordinates).
    pub structure: Vec<StructurePolygon>,
    pub frames: Vec<HardFrame>,
}

/// Per-frame facts of a hard scene.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HardFrame {
    pub id: String,
    pub flashes: Vec<Flash>,
    /// Smear of the ground over the exposure, pixels (dx, dy).
    pub motion_px: [f64; 2],
    /// Shares of the Earth pixels rendered from the crop alone (weight 1)
    /// and under cloud (τ > 0.1).
    pub crop_fraction: f64,
    pub cloud_fraction: f64,
    pub stars_drawn: usize,
    /// Angle between the optical axis and the ray through the image centre,
    /// degrees: what a pinhole camera with a centred principal point must
    /// absorb in its rotation.
    pub principal_point_angle_deg: f64,
}

/// A scene ready to render: its parameters, crop and time.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenePlan {
    pub seed: u64,
    pub index: usize,
    pub params: SceneParams,
    pub region: RegionChoice,
    pub time: TimeChoice,
    /// Pointings drawn before one had a time over its crop.
    pub attempts: usize,
}

/// Plans hard scenes from one ephemeris and a set of crops.
pub struct HardGenerator<'a> {
    pub eph: &'a Ephemeris,
    pub table: PassTable,
    pub max_gap: Duration,
    pub earth: EarthModel,
    pub options: SamplerOptions,
    pub regions: Vec<RegionChoice>,
}

/// How far inside the crop the first frame's aim must be, degrees.
const AIM_MARGIN_DEG: f64 = 0.5;
/// Pointings drawn for a scene before giving up.
const MAX_ATTEMPTS: usize = 60;

impl<'a> HardGenerator<'a> {
    /// A generator over `regions` (at least one) with the ephemeris's
    /// passes sampled every 30 s.
    pub fn new(
        eph: &'a Ephemeris,
        regions: Vec<RegionChoice>,
        options: SamplerOptions,
    ) -> Result<Self> {
        if regions.is_empty() {
            return Err(Error::param("regions", "at least one crop is needed"));
        }
        let max_gap = crate::orbit::default_max_gap();
        let table = PassTable::build(eph, 30, max_gap);
        if table.is_empty() {
            return Err(Error::no_data(
                "the ephemeris holds no element set to search passes in",
            ));
        }
        Ok(HardGenerator {
            eph,
            table,
            max_gap,
            earth: EarthModel::Wgs84,
            options,
            regions,
        })
    }

    /// Draw scene `index` of `seed`: a region, a pointing and the rest, and
    /// a time at which that pointing aims inside the crop at night;
    /// another pointing is drawn while none has such a time.
    ///
    /// # Errors
    /// [`Error::NoData`] when [`MAX_ATTEMPTS`] pointings found no time.
    pub fn plan(&self, seed: u64, index: usize) -> Result<ScenePlan> {
        let scene_seed = hash2(seed, index as u64);
        for attempt in 0..MAX_ATTEMPTS {
            let mut r = Rng::new(hash2(scene_seed, attempt as u64));
            let region = &self.regions[r.int(0, self.regions.len() as u64 - 1) as usize];
            let params = sample_params(r.fork(), &region.name, &self.options);
            let mut time_rng = Rng::new(r.fork());
            let found = self.table.find_time(
                self.eph,
                self.max_gap,
                &self.earth,
                &region.bounds,
                AIM_MARGIN_DEG,
                params.yaw_deg.to_radians(),
                params.pitch_deg.to_radians(),
                params.frames,
                params.interval_s,
                &mut time_rng,
            );
            if let Some(time) = found {
                return Ok(ScenePlan {
                    seed,
                    index,
                    params,
                    region: region.clone(),
                    time,
                    attempts: attempt + 1,
                });
            }
        }
        let names: Vec<&str> = self.regions.iter().map(|r| r.name.as_str()).collect();
        Err(Error::no_data(format!(
            "scene {index}: none of {MAX_ATTEMPTS} pointings aims inside {} at night within the TLE span",
            names.join(", ")
        )))
    }

    /// Render a planned scene into `out_dir` (`raw/`, `truth.json`,
    /// `exp.toml`, `iss.tle`) from `texture` (the plan's crop over a global
    /// texture named `global_texture`).
    pub fn render(
        &self,
        plan: &ScenePlan,
        texture: &PhotoTexture,
        global_texture: &Path,
        out_dir: &Path,
    ) -> Result<Truth> {
        render_scene(self, plan, texture, global_texture, out_dir)
    }
}

/// The intrinsics of a scene's camera (sensor from the body's table, long
/// side with the image's long side), with the lens's `k1`.
pub fn scene_intrinsics(p: &SceneParams) -> Result<Intrinsics> {
    let (sw, sh) = sensor_size_m(Some(&p.make), &p.model).ok_or_else(|| {
        Error::param("model", format!("no sensor size known for \"{}\"", p.model))
    })?;
    let k = Intrinsics {
        width_px: p.width_px,
        height_px: p.height_px,
        focal_m: p.focal_mm / 1000.0,
        sensor_width_m: sw.max(sh),
        sensor_height_m: sw.min(sh),
        k1: p.lens.k1,
    };
    k.validate()?;
    Ok(k)
}

/// The true camera of a scene at an ISS state.
pub fn scene_camera(
    p: &SceneParams,
    earth: &EarthModel,
    pos_ecef_m: DVec3,
    vel_ecef_m_s: DVec3,
) -> Result<TrueCamera> {
    let pointing =
        Pointing::from_degrees(p.yaw_deg, p.pitch_deg, p.roll_deg, OrientationMode::North);
    let cam = Camera::place(
        scene_intrinsics(p)?,
        earth,
        pos_ecef_m,
        vel_ecef_m_s,
        &pointing,
    );
    let tc = TrueCamera::new(cam, p.lens);
    p.lens.validate(tc.corner_radius() * 1.02)?;
    Ok(tc)
}

fn frame_id(index: usize, k: usize) -> String {
    format!("{MISSION}-E-{:06}", 100 * index as u64 + 1 + k as u64)
}

fn seconds(s: f64) -> Duration {
    Duration::nanoseconds((s * 1e9).round() as i64)
}

/// Ground points of a coarse pixel grid of `cam` (for the cloud cover).
fn ground_samples(cam: &TrueCamera, earth: &EarthModel) -> Vec<DVec3> {
    let k = &cam.camera.intrinsics;
    let (w, h) = (k.width_px as f64, k.height_px as f64);
    let mut out = Vec::new();
    for j in 0..48 {
        for i in 0..72 {
            let (px, py) = ((i as f64 + 0.5) * w / 72.0, (j as f64 + 0.5) * h / 48.0);
            if let Some(g) = cam.pixel_to_ground(earth, px, py) {
                out.push(earth.to_ecef(g));
            }
        }
    }
    out
}

/// Lightning flashes of one frame: 1…`max` blobs at random cloud cores seen
/// in the frame (or, without a cloud core, anywhere on the ground seen).
fn pick_flashes(
    seed: u64,
    max: u32,
    cam: &TrueCamera,
    earth: &EarthModel,
    clouds: Option<&CloudField>,
) -> Vec<Flash> {
    let mut r = Rng::new(seed);
    let n = r.int(1, max.max(1) as u64);
    let k = &cam.camera.intrinsics;
    let mut out = Vec::new();
    for _ in 0..n {
        let mut best: Option<(f64, Geodetic)> = None;
        for _ in 0..200 {
            let (px, py) = (
                r.range(0.0, k.width_px as f64),
                r.range(0.0, k.height_px as f64),
            );
            let Some(g) = cam.pixel_to_ground(earth, px, py) else {
                continue;
            };
            let tau = clouds.map_or(0.0, |c| c.tau(earth.to_ecef(g), 0.0));
            if best.is_none_or(|(t, _)| tau > t) {
                best = Some((tau, g));
            }
            if clouds.is_some_and(|c| tau > 0.5 * c.tau_max) {
                break;
            }
        }
        if let Some((_, g)) = best {
            out.push(Flash {
                lat_deg: g.lat_deg(),
                lon_deg: g.lon_deg(),
                radius_km: r.range(2.5, 8.0),
                intensity: (r.range(0.4f64.ln(), 4f64.ln())).exp(),
                centre_ecef_m: earth.to_ecef(g),
            });
        }
    }
    out
}

/// The pixel whose ground point anchors the motion blur: the principal
/// point when its ray hits the Earth, else the lowest-incidence point of a
/// coarse grid.
fn anchor_ground(cam: &TrueCamera, earth: &EarthModel) -> Option<DVec3> {
    let k = &cam.camera.intrinsics;
    let (cx, cy) = (
        0.5 * k.width_px as f64 + cam.lens.principal_dx_px,
        0.5 * k.height_px as f64 + cam.lens.principal_dy_px,
    );
    if let Some(g) = cam.pixel_to_ground(earth, cx, cy) {
        return Some(earth.to_ecef(g));
    }
    ground_samples(cam, earth).into_iter().min_by(|a, b| {
        let o = cam.camera.position_ecef_m;
        (*a - o).length().total_cmp(&(*b - o).length())
    })
}

/// What every frame of a scene shares: stars, structure, clouds, noises.
struct SceneContext {
    stars: StarField,
    structure: Vec<StructurePolygon>,
    clouds: Option<CloudField>,
    lamps: noise::Noise,
    detail: noise::Noise,
}

impl SceneContext {
    fn new(g: &HardGenerator<'_>, plan: &ScenePlan) -> Result<SceneContext> {
        let p = &plan.params;
        let seed = p.seed;
        let structure = match p.structure_corner {
            Some(c) => structure_polygons(
                hash2(seed, 0x155),
                c,
                p.width_px as f64 / p.height_px as f64,
            ),
            None => Vec::new(),
        };
        // The cloud cover is that of the first frame's ground.
        let clouds = match p.clouds {
            Some(c) => {
                let s = g.eph.state_at(plan.time.start_utc, g.max_gap)?;
                let cam = scene_camera(p, &g.earth, s.pos_ecef_m, s.vel_ecef_m_s)?;
                Some(CloudField::new(
                    hash2(seed, 0xC10D),
                    c.scale_km * 1000.0,
                    c.tau_max,
                    &ground_samples(&cam, &g.earth),
                    c.cover,
                ))
            }
            None => None,
        };
        Ok(SceneContext {
            stars: StarField::new(hash2(seed, 0x57A2), p.stars as usize, p.exposure_s),
            structure,
            clouds,
            lamps: noise::Noise::new(hash2(seed, 0x1A3B)),
            detail: noise::Noise::new(hash2(seed, 0x1A3C)),
        })
    }
}

/// One rendered frame of a scene: the photo and its truth.
#[derive(Clone, Debug)]
pub struct RenderedFrame {
    pub image: image::RgbImage,
    pub truth: FrameTruth,
    pub extra: HardFrame,
}

impl<'a> HardGenerator<'a> {
    /// Render frame `k` of a planned scene from `texture` (no file written).
    pub fn render_frame(
        &self,
        plan: &ScenePlan,
        texture: &PhotoTexture,
        k: usize,
    ) -> Result<RenderedFrame> {
        if k >= plan.params.frames {
            return Err(Error::param(
                "frame",
                format!("{k} is not below the scene's {} frames", plan.params.frames),
            ));
        }
        let ctx = SceneContext::new(self, plan)?;
        render_one(self, plan, texture, &ctx, k)
    }
}

fn render_one(
    g: &HardGenerator<'_>,
    plan: &ScenePlan,
    texture: &PhotoTexture,
    ctx: &SceneContext,
    k: usize,
) -> Result<RenderedFrame> {
    let p = &plan.params;
    let earth = g.earth;
    let intrinsics = scene_intrinsics(p)?;
    let seed = p.seed;
    let id = frame_id(plan.index, k);
    let t = plan.time.start_utc + seconds(k as f64 * p.interval_s);
    let state = g.eph.state_at(t, g.max_gap)?;
    let cam = scene_camera(p, &earth, state.pos_ecef_m, state.vel_ecef_m_s)?;
    let flashes = match p.lightning_max_flashes {
        Some(m) => pick_flashes(
            hash2(seed, 0xF1A5 + k as u64),
            m,
            &cam,
            &earth,
            ctx.clouds.as_ref(),
        ),
        None => Vec::new(),
    };
    let shading = FrameShading {
        cam,
        earth,
        texture,
        clouds: ctx.clouds.as_ref(),
        moon: p.moon,
        led_share: p.led_share,
        airglow: p.airglow,
        flashes: &flashes,
        lamps: ctx.lamps.clone(),
        detail: ctx.detail.clone(),
        focal_px: intrinsics.focal_px(),
    };
    let mut layers = shade_frame(&shading);
    let stars_drawn = add_stars(
        &mut layers,
        &ctx.stars,
        &cam,
        &earth,
        crate::orbit::gmst_rad(t),
    );
    // The ground's smear: where the anchor point moves in the image between
    // the start and the end of the exposure (centred on t).
    let motion = match anchor_ground(&cam, &earth) {
        Some(gp) => {
            let at = |dt: f64| -> Option<(f64, f64)> {
                let s = g.eph.state_at(t + seconds(dt), g.max_gap).ok()?;
                scene_camera(p, &earth, s.pos_ecef_m, s.vel_ecef_m_s)
                    .ok()?
                    .project_ecef(gp)
            };
            match (at(-0.5 * p.exposure_s), at(0.5 * p.exposure_s)) {
                (Some(a), Some(b)) => (b.0 - a.0, b.1 - a.1),
                _ => (0.0, 0.0),
            }
        }
        None => (0.0, 0.0),
    };
    let image = develop(
        &layers,
        &Develop {
            params: p,
            motion_px: motion,
            structure: &ctx.structure,
            frame_seed: hash2(seed, 0xF0 + k as u64),
            principal_px: (
                0.5 * p.width_px as f64 + p.lens.principal_dx_px,
                0.5 * p.height_px as f64 + p.lens.principal_dy_px,
            ),
            focal_px: intrinsics.focal_px(),
        },
    );
    let hits: Vec<usize> = (0..layers.lat_rad.len())
        .filter(|&i| !layers.lat_rad[i].is_nan())
        .collect();
    let n_hit = hits.len().max(1) as f64;
    let in_crop = hits
        .iter()
        .filter(|&&i| texture.crop_weight(layers.lat_rad[i], layers.lon_rad[i]) >= 1.0)
        .count();
    let cloudy = hits.iter().filter(|&&i| layers.tau[i] > 0.1).count();
    let centre_ray = cam.ray_dir_ecef(0.5 * p.width_px as f64, 0.5 * p.height_px as f64);
    let pp_angle = centre_ray
        .dot(cam.camera.forward_ecef())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();
    let sub = earth.to_geodetic(state.pos_ecef_m);
    let rc = cam.camera.rot_cam_to_ecef;
    let truth = FrameTruth {
        id: id.clone(),
        file: format!("raw/{id}.JPG"),
        time_utc: t,
        exif_time_utc: round_to_ms(t),
        tle_epoch_utc: state.tle_epoch,
        position_ecef_m: state.pos_ecef_m.to_array(),
        velocity_ecef_m_s: state.vel_ecef_m_s.to_array(),
        rot_cam_to_ecef_cols: [
            rc.x_axis.to_array(),
            rc.y_axis.to_array(),
            rc.z_axis.to_array(),
        ],
        intrinsics: cam.camera.intrinsics,
        pointing: Pointing::from_degrees(
            p.yaw_deg,
            p.pitch_deg,
            p.roll_deg,
            OrientationMode::North,
        ),
        subpoint_lat_deg: sub.lat_deg(),
        subpoint_lon_deg: sub.lon_deg(),
        alt_km: sub.height_m / 1000.0,
        earth_fraction: hits.len() as f64 / layers.lat_rad.len().max(1) as f64,
        lens: Some(p.lens),
    };
    let extra = HardFrame {
        id,
        flashes,
        motion_px: [motion.0, motion.1],
        crop_fraction: in_crop as f64 / n_hit,
        cloud_fraction: cloudy as f64 / n_hit,
        stars_drawn,
        principal_point_angle_deg: pp_angle,
    };
    Ok(RenderedFrame {
        image,
        truth,
        extra,
    })
}

fn render_scene(
    g: &HardGenerator<'_>,
    plan: &ScenePlan,
    texture: &PhotoTexture,
    global_texture: &Path,
    out_dir: &Path,
) -> Result<Truth> {
    let p = &plan.params;
    let earth = g.earth;
    let seed = p.seed;
    let ctx = SceneContext::new(g, plan)?;
    std::fs::create_dir_all(out_dir.join("raw")).map_err(|e| Error::io(out_dir.join("raw"), e))?;
    let mut frames = Vec::new();
    let mut extras = Vec::new();
    for k in 0..p.frames {
        let f = render_one(g, plan, texture, &ctx, k)?;
        let fields = ExifFields {
            make: p.make.clone(),
            model: p.model.clone(),
            time_utc: f.truth.exif_time_utc,
            utc_offset_s: None,
            focal_mm: p.focal_mm,
            width_px: p.width_px,
            height_px: p.height_px,
        };
        let bytes = encode_jpeg_with_exif(&f.image, p.jpeg_quality, &fields)?;
        crate::io::write_bytes_atomic(&out_dir.join(&f.truth.file), &bytes)?;
        frames.push(f.truth);
        extras.push(f.extra);
    }
    let spec = TimelapseSpec {
        start_utc: plan.time.start_utc,
        frames: p.frames,
        interval_s: p.interval_s,
        width_px: p.width_px,
        height_px: p.height_px,
        focal_mm: p.focal_mm,
        make: p.make.clone(),
        model: p.model.clone(),
        k1: p.lens.k1,
        pointing: Pointing::from_degrees(
            p.yaw_deg,
            p.pitch_deg,
            p.roll_deg,
            OrientationMode::North,
        ),
        drift_rad_per_frame: [0.0; 3],
        clock_offset_s: 0.0,
        degradation: Degradation {
            blur_sigma_px: p.blur_sigma_px,
            gamma: 1.0,
            noise_sigma_dn: (p.read_noise * 255.0 * 12.92).min(255.0),
            jpeg_quality: p.jpeg_quality,
        },
        exposure: p.gain as f32,
        earth,
        id_prefix: format!("{MISSION}-E-"),
        first_number: (100 * plan.index + 1) as u32,
        seed,
    };
    let truth = Truth {
        format: TRUTH_FORMAT.into(),
        spec,
        texture: texture.regional.source().to_path_buf(),
        frames,
        scene: Some(Box::new(HardScene {
            generator: "issgeo synth --scenes".into(),
            seed: plan.seed,
            index: plan.index,
            params: p.clone(),
            crop: plan.region.bounds,
            photo_texture: texture.regional.source().to_path_buf(),
            global_texture: global_texture.to_path_buf(),
            feather_deg: texture.feather_deg(),
            time: plan.time,
            cloud_threshold: ctx.clouds.as_ref().map(|c| c.threshold),
            structure: ctx.structure,
            frames: extras,
        })),
    };
    let json = serde_json::to_vec_pretty(&truth)
        .map_err(|e| Error::param("truth.json", format!("serialisation failed: {e}")))?;
    crate::io::write_bytes_atomic(&out_dir.join("truth.json"), &json)?;
    let t_last = plan.time.start_utc + seconds((p.frames.max(1) - 1) as f64 * p.interval_s);
    let tle = tle_text_around(g.eph, plan.time.start_utc, t_last, g.max_gap)?;
    crate::io::write_bytes_atomic(&out_dir.join("iss.tle"), tle.as_bytes())?;
    crate::io::write_bytes_atomic(
        &out_dir.join("exp.toml"),
        default_experiment_toml().as_bytes(),
    )?;
    Ok(truth)
}

/// The experiment a new user writes: the mission and the TLE file, nothing
/// else (no search window, no hints).
pub fn default_experiment_toml() -> String {
    format!(
        "# A hard synthetic scene made by `issgeo synth --scenes` (truth in truth.json).\n\
         [experiment]\nmission = \"{MISSION}\"\n\n[orbit]\ntle = [\"iss.tle\"]\n"
    )
}

/// The element sets of `eph` whose epochs lie within `max_gap` of
/// [`t0`, `t1`] (and the one closest to `t0` in any case), as TLE text: the
/// lines copied from their source files, name lines included.
///
/// # Errors
/// A set that does not come from TLE text (OMM JSON has no lines to copy),
/// or a source file that cannot be read or no longer holds the set.
pub fn tle_text_around(
    eph: &Ephemeris,
    t0: DateTime<Utc>,
    t1: DateTime<Utc>,
    max_gap: Duration,
) -> Result<String> {
    let closest = eph.closest(t0)?.epoch;
    let mut files: HashMap<PathBuf, Vec<String>> = HashMap::new();
    let mut out = String::new();
    for s in eph.sets() {
        if !(s.epoch == closest || (s.epoch >= t0 - max_gap && s.epoch <= t1 + max_gap)) {
            continue;
        }
        if !files.contains_key(&s.source) {
            let text = std::fs::read_to_string(&s.source).map_err(|e| Error::io(&s.source, e))?;
            files.insert(
                s.source.clone(),
                text.lines().map(|l| l.trim_end().to_string()).collect(),
            );
        }
        let lines = &files[&s.source];
        let at = |n: usize| {
            lines
                .get(n.wrapping_sub(1))
                .map(String::as_str)
                .unwrap_or("")
        };
        let (l1, l2) = (at(s.line), at(s.line + 1));
        if !(l1.starts_with("1 ") && l2.starts_with("2 ")) {
            return Err(Error::decode_at(
                &s.source,
                format!("line {}", s.line),
                "the element set is not a two-line TLE here (the hard generator copies TLE text; OMM JSON is not supported)",
            ));
        }
        if s.name.is_some() && s.line > 1 {
            out.push_str(at(s.line - 1));
            out.push('\n');
        }
        out.push_str(l1);
        out.push('\n');
        out.push_str(l2);
        out.push('\n');
    }
    Ok(out)
}

/// A contact sheet: the images scaled to `tile_w` px wide (keeping each
/// aspect, tiles as tall as the tallest), `columns` per row, on black.
pub fn contact_sheet(images: &[image::RgbImage], tile_w: u32, columns: u32) -> image::RgbImage {
    let columns = columns.max(1);
    let tiles: Vec<image::RgbImage> = images
        .iter()
        .map(|im| {
            let h = ((im.height() as f64 * tile_w as f64 / im.width().max(1) as f64).round()
                as u32)
                .max(1);
            image::imageops::resize(im, tile_w, h, image::imageops::FilterType::Triangle)
        })
        .collect();
    let tile_h = tiles.iter().map(|t| t.height()).max().unwrap_or(1);
    let rows = (tiles.len() as u32).div_ceil(columns).max(1);
    let mut sheet = image::RgbImage::new(columns * tile_w, rows * tile_h);
    for (k, t) in tiles.iter().enumerate() {
        let (c, r) = (k as u32 % columns, k as u32 / columns);
        image::imageops::overlay(&mut sheet, t, (c * tile_w) as i64, (r * tile_h) as i64);
    }
    sheet
}

#[cfg(test)]
mod tests;
