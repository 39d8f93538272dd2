//! `issgeo info`: what issgeo knows about a photo before any matching.

use std::path::PathBuf;

use anyhow::Result;
use issgeo::camera::{exif, sensor};
use issgeo::orbit::Ephemeris;

use crate::common::{OffsetArgs, OrbitArgs, parse_sensor_mm};

#[derive(clap::Args)]
pub struct InfoArgs {
    /// Photos (JPEG with EXIF).
    #[arg(required = true)]
    pub photos: Vec<PathBuf>,
    #[command(flatten)]
    pub orbit: OrbitArgs,
    #[command(flatten)]
    pub offset: OffsetArgs,
    /// Sensor size override, millimetres, e.g. 36x23.9.
    #[arg(long)]
    pub sensor: Option<String>,
    /// One JSON object per photo (one per line) instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: InfoArgs) -> Result<()> {
    let eph = a.orbit.load()?;
    let earth = a.orbit.earth_model()?;
    let sensor_override = a.sensor.as_deref().map(parse_sensor_mm).transpose()?;
    let mut failures = 0;
    for photo in &a.photos {
        match describe(photo, &eph, &earth, &a, sensor_override) {
            Ok(v) => {
                if a.json {
                    println!("{}", serde_json::to_string(&v)?);
                } else {
                    print_text(&v);
                }
            }
            Err(e) => {
                failures += 1;
                // Most errors already name the file; add it only where they do not.
                let msg = format!("{e:#}");
                let name = photo.display().to_string();
                if msg.contains(&name) {
                    eprintln!("issgeo: {msg}");
                } else {
                    eprintln!("issgeo: {name}: {msg}");
                }
            }
        }
    }
    if failures > 0 {
        anyhow::bail!("{failures} of {} photos failed", a.photos.len());
    }
    Ok(())
}

fn describe(
    photo: &std::path::Path,
    eph: &Ephemeris,
    earth: &issgeo::earth::EarthModel,
    a: &InfoArgs,
    sensor_override: Option<(f64, f64)>,
) -> Result<serde_json::Value> {
    let info = exif::read_photo_info(photo)?;
    let k = sensor::intrinsics_for_photo(&info, sensor_override)?;
    let t = a.offset.offset().apply(info.time_utc);
    let state = eph.state_at(t, a.orbit.max_gap())?;
    let sub = state.subpoint(earth);
    Ok(serde_json::json!({
        "photo": photo.display().to_string(),
        "utc": info.time_utc.to_rfc3339_opts(chrono::SecondsFormat::Millis, true),
        "utc_corrected": t.to_rfc3339_opts(chrono::SecondsFormat::Millis, true),
        "make": info.make,
        "model": info.model,
        "lens": info.lens,
        "focal_mm": info.focal_mm,
        "width": info.width_px,
        "height": info.height_px,
        "sensor_mm": [k.sensor_width_m * 1e3, k.sensor_height_m * 1e3],
        "hfov_deg": k.hfov_rad().to_degrees(),
        "vfov_deg": k.vfov_rad().to_degrees(),
        "focal_px": k.focal_px(),
        "tle_epoch": state.tle_epoch.to_rfc3339_opts(chrono::SecondsFormat::Millis, true),
        "tle_gap_days": state.epoch_gap_s / 86_400.0,
        "subpoint_lat_deg": sub.lat_deg(),
        "subpoint_lon_deg": sub.lon_deg(),
        "alt_km": sub.height_m / 1e3,
        "speed_km_s": state.vel_ecef_m_s.length() / 1e3,
        "earth": format!("{earth:?}"),
    }))
}

fn print_text(v: &serde_json::Value) {
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    println!("{}", v["photo"].as_str().unwrap_or(""));
    println!("  time (UTC)     {}", v["utc"].as_str().unwrap_or(""));
    println!(
        "  camera         {} {}",
        v["make"].as_str().unwrap_or("?"),
        v["model"].as_str().unwrap_or("?")
    );
    println!(
        "  image          {} x {} px, focal {:.1} mm, sensor {:.1} x {:.1} mm",
        v["width"],
        v["height"],
        f("focal_mm"),
        v["sensor_mm"][0].as_f64().unwrap_or(0.0),
        v["sensor_mm"][1].as_f64().unwrap_or(0.0)
    );
    println!(
        "  field of view  {:.2} x {:.2} deg (focal {:.1} px)",
        f("hfov_deg"),
        f("vfov_deg"),
        f("focal_px")
    );
    println!(
        "  TLE epoch      {} (gap {:+.3} days)",
        v["tle_epoch"].as_str().unwrap_or(""),
        f("tle_gap_days")
    );
    println!(
        "  ISS sub-point  {:.5} N, {:.5} E, altitude {:.2} km, speed {:.3} km/s",
        f("subpoint_lat_deg"),
        f("subpoint_lon_deg"),
        f("alt_km"),
        f("speed_km_s")
    );
}
