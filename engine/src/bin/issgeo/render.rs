//! `issgeo render`: the synthetic night view of a photo's camera.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use issgeo::camera::{Camera, Intrinsics, OrientationMode, Pointing, exif, sensor};
use issgeo::render::{RenderOptions, render};
use issgeo::texture::Reference;

use crate::common::{
    OffsetArgs, OrbitArgs, bundled, finite_above, finite_in, parse_sensor_mm, parse_size,
    parse_time,
};

#[derive(clap::Args)]
pub struct RenderArgs {
    /// Take time, focal length, size and camera from this photo's EXIF.
    #[arg(long, conflicts_with_all = ["time", "focal", "size"])]
    pub photo: Option<PathBuf>,
    /// UTC time (ISO 8601) when no photo is given.
    #[arg(long, requires_all = ["focal", "size"])]
    pub time: Option<String>,
    /// Focal length, mm, when no photo is given.
    #[arg(long, value_parser = finite_above(0.0, 10_000.0))]
    pub focal: Option<f64>,
    /// Image size WIDTHxHEIGHT, px, when no photo is given.
    #[arg(long)]
    pub size: Option<String>,
    /// Sensor size WIDTHxHEIGHT, mm (default: from the camera model; 36x23.9 without a photo).
    #[arg(long)]
    pub sensor: Option<String>,
    /// Scale the output size (e.g. 0.5 renders at half the photo's size).
    #[arg(long, default_value_t = 1.0, value_parser = finite_above(0.0, 4.0))]
    pub scale: f64,
    /// Yaw, degrees (about Up; positive turns north towards west).
    #[arg(
        long,
        default_value_t = 0.0,
        allow_hyphen_values = true,
        value_parser = finite_in(-360.0, 360.0),
    )]
    pub yaw: f64,
    /// Pitch (off-nadir angle), degrees.
    #[arg(
        long,
        default_value_t = 0.0,
        allow_hyphen_values = true,
        value_parser = finite_in(-90.0, 90.0),
    )]
    pub pitch: f64,
    /// Roll about the view axis, degrees.
    #[arg(
        long,
        default_value_t = 0.0,
        allow_hyphen_values = true,
        value_parser = finite_in(-360.0, 360.0),
    )]
    pub roll: f64,
    /// Orientation mode: north or forward.
    #[arg(long, default_value = "north")]
    pub mode: String,
    /// Radial distortion k1 of the lens (0 = pinhole).
    #[arg(
        long,
        default_value_t = 0.0,
        allow_hyphen_values = true,
        value_parser = finite_in(-1.0, 1.0),
    )]
    pub k1: f64,
    /// Night-lights reference: a 2:1 plate carrée JPEG/PNG/EXR, or any EPSG:4326 raster GDAL
    /// reads (GeoTIFF, COG, VRT), read by window for this view. Default: the bundled one.
    #[arg(long)]
    pub texture: Option<PathBuf>,
    /// Optional DEM (any GDAL raster in EPSG:4326) for terrain displacement.
    #[arg(long)]
    pub dem: Option<PathBuf>,
    /// Linear exposure gain.
    #[arg(long, default_value_t = 1.0, value_parser = finite_above(0.0, 1e6))]
    pub exposure: f64,
    /// PNG bit depth: 8 or 16.
    #[arg(long, default_value_t = 8)]
    pub bits: u8,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub orbit: OrbitArgs,
    #[command(flatten)]
    pub offset: OffsetArgs,
}

pub fn run(a: RenderArgs) -> Result<()> {
    let earth = a.orbit.earth_model()?;
    let sensor_override = a.sensor.as_deref().map(parse_sensor_mm).transpose()?;
    let (name, time, mut k) = if let Some(photo) = &a.photo {
        let info = exif::read_photo_info(photo)?;
        let k = sensor::intrinsics_for_photo(&info, sensor_override)?;
        let stem = photo
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "render".into());
        (stem, info.time_utc, k)
    } else {
        let Some(t) = a.time.as_deref() else {
            bail!("give --photo, or --time with --focal and --size")
        };
        let t = parse_time(t)?;
        let (w, h) = parse_size(a.size.as_deref().unwrap_or_default())?;
        let focal_mm = a.focal.context("--focal is required with --time")?;
        let (sw, sh) = sensor_override.unwrap_or((36.0, 23.9));
        let k = Intrinsics {
            width_px: w,
            height_px: h,
            focal_m: focal_mm * 1e-3,
            sensor_width_m: sw * 1e-3,
            sensor_height_m: sh * 1e-3,
            k1: 0.0,
        };
        (format!("render_{}", t.format("%Y%m%dT%H%M%S")), t, k)
    };
    if !(a.scale > 0.0 && a.scale <= 4.0) {
        bail!("--scale {} is outside (0, 4]", a.scale);
    }
    k.k1 = a.k1;
    if a.scale != 1.0 {
        let w = ((k.width_px as f64 * a.scale).round() as u32).max(1);
        let h = ((k.height_px as f64 * a.scale).round() as u32).max(1);
        k = k.resized(w, h);
    }
    k.validate()?;
    let mode: OrientationMode = a.mode.parse()?;
    let pointing = Pointing::from_degrees(a.yaw, a.pitch, a.roll, mode);
    let t = a.offset.offset().apply(time);

    let eph = a.orbit.load()?;
    let state = eph.state_at(t, a.orbit.max_gap())?;
    let camera = Camera::place(k, &earth, state.pos_ecef_m, state.vel_ecef_m_s, &pointing);
    let tex_path = a
        .texture
        .clone()
        .unwrap_or_else(|| bundled(issgeo::pipeline::context::DEFAULT_REFERENCE));
    let reference = Reference::open(&tex_path)?;
    let (texture, windows) = reference.texture_for_camera_with_report(&camera, &earth)?;
    let terrain = match &a.dem {
        Some(p) => {
            let dem = issgeo::io::dem::read_dem(p, None)?;
            // Terrain errors (every height missing, too big) know no file name.
            let t = issgeo::raycast::Terrain::from_dem(&dem, &earth, None)
                .with_context(|| format!("DEM {}", p.display()))?;
            if t.holes_filled() > 0 {
                println!(
                    "DEM holes       {} cells without a height filled from the nearest one ({})",
                    t.holes_filled(),
                    p.display()
                );
            }
            Some(t)
        }
        None => None,
    };
    let started = std::time::Instant::now();
    let r = render(
        &camera,
        &earth,
        &texture,
        terrain.as_ref(),
        &RenderOptions {
            exposure: a.exposure as f32,
        },
    )?;
    let elapsed = started.elapsed();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let png = a.out.join(format!("{name}_sim.png"));
    let tif = a.out.join(format!("{name}_latlon.tif"));
    r.write_png(&png, a.bits)?;
    r.write_latlon_geotiff(&tif)?;
    let sub = state.subpoint(&earth);
    let centre = r.latlon.get(r.width / 2, r.height / 2);
    println!(
        "time (UTC)      {}",
        t.to_rfc3339_opts(chrono::SecondsFormat::Millis, true)
    );
    println!(
        "ISS sub-point   {:.4} N {:.4} E, {:.1} km (TLE gap {:+.2} d)",
        sub.lat_deg(),
        sub.lon_deg(),
        sub.height_m / 1e3,
        state.epoch_gap_s / 86_400.0
    );
    println!(
        "pointing        yaw {} pitch {} roll {} deg, {:?} mode",
        a.yaw, a.pitch, a.roll, mode
    );
    match centre {
        Some((la, lo)) => println!(
            "image centre    {:.4} N {:.4} E",
            la.to_degrees(),
            lo.to_degrees()
        ),
        None => println!("image centre    off the Earth"),
    }
    println!(
        "rays on Earth   {:.1} % of {} x {} in {:.0} ms",
        100.0 * r.latlon.hit_fraction(),
        r.width,
        r.height,
        elapsed.as_secs_f64() * 1e3
    );
    println!(
        "reference       {} ({} window(s) read: {:?}, coverage {:.1} %)",
        tex_path.display(),
        windows.windows.len(),
        windows.windows,
        100.0 * windows.coverage
    );
    println!("wrote           {}", png.display());
    println!("wrote           {}", tif.display());
    Ok(())
}
