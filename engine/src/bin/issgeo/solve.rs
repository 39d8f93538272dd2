//! `issgeo solve`: the blind pointing of one photo (no window, no hint):
//! the ranked rotation hypotheses of `orientation::blind`, with a render
//! of each and a JSON record.

use std::path::PathBuf;

use anyhow::{Context, Result};
use issgeo::camera::{Camera, exif, sensor};
use issgeo::orientation::blind::{self, BlindConfig, BlindOutcome, View};
use issgeo::render::{RenderOptions, render};
use issgeo::texture::Reference;

use crate::common::{OffsetArgs, OrbitArgs, bundled, parse_sensor_mm};

#[derive(clap::Args)]
pub struct SolveArgs {
    /// The photo (JPEG with EXIF).
    #[arg(long)]
    pub photo: PathBuf,
    /// Night-lights texture (default: the bundled one).
    #[arg(long)]
    pub texture: Option<PathBuf>,
    /// Sensor size override, mm (e.g. 36x23.9).
    #[arg(long)]
    pub sensor: Option<String>,
    /// Folder for blind.json and a render per hypothesis (none: print only).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub orbit: OrbitArgs,
    #[command(flatten)]
    pub offset: OffsetArgs,
}

pub fn run(a: SolveArgs) -> Result<()> {
    let earth = a.orbit.earth_model()?;
    let info = exif::read_photo_info(&a.photo)?;
    let sensor_override = a.sensor.as_deref().map(parse_sensor_mm).transpose()?;
    let k = sensor::intrinsics_for_photo(&info, sensor_override)?;
    let t = a.offset.offset().apply(info.time_utc);
    let eph = a.orbit.load()?;
    let state = eph.state_at(t, a.orbit.max_gap())?;
    let tex_path = a
        .texture
        .clone()
        .unwrap_or_else(|| bundled(issgeo::pipeline::context::DEFAULT_REFERENCE));
    // The blind search samples the coarse level over the visible disc; each
    // hypothesis is rendered from the windows its camera sees.
    let reference = Reference::open(&tex_path)?;
    let texture = reference.coarse_global();
    let photo = issgeo::pipeline::stages::load_photo(&a.photo)?;
    let view = View {
        intrinsics: k,
        earth,
        position_ecef_m: state.pos_ecef_m,
    };
    let started = std::time::Instant::now();
    let sol = blind::solve(&photo, &view, texture, &BlindConfig::default())
        .with_context(|| format!("blind pointing of {}", a.photo.display()))?;
    let elapsed = started.elapsed().as_secs_f64();
    let d = &sol.diagnostics;
    println!(
        "photo           {} ({}×{}, {:.1} mm)",
        a.photo.display(),
        k.width_px,
        k.height_px,
        k.focal_m * 1e3
    );
    println!(
        "light sources   {}   search {:.2}°/px over {} boresights, polish {:.2}°/px",
        d.light_sources, d.search_pixel_deg, d.boresights, d.polish_pixel_deg
    );
    match (d.limb_points, d.limb_rms_deg, d.limb_k1) {
        (Some(n), Some(r), Some(k1)) => {
            println!("limb            {n} points, RMS {r:.3}°, k1 {k1:+.4}")
        }
        _ => println!("limb            not found"),
    }
    println!(
        "search NCC      median {:.3}, spread {:.3}; solved in {:.2} s",
        d.search_median_ncc, d.search_spread_ncc, elapsed
    );
    let tm = d.timings_ms;
    println!(
        "timings         photo+limb {:.0} ms, sky maps {:.0} ms, search {:.0} ms, limb scan {:.0} ms, polish {:.0} ms",
        tm[0], tm[1], tm[2], tm[3], tm[4]
    );
    let hyps = match &sol.outcome {
        BlindOutcome::NoPointing(why) => {
            println!("no pointing     {why}");
            Vec::new()
        }
        BlindOutcome::Solved(h) => h.clone(),
    };
    let mut records = Vec::new();
    for (i, h) in hyps.iter().enumerate() {
        let cam = Camera {
            intrinsics: k,
            position_ecef_m: state.pos_ecef_m,
            rot_cam_to_ecef: h.rot_cam_to_ecef,
        };
        let centre = issgeo::raycast::intersect(&earth, state.pos_ecef_m, cam.forward_ecef())
            .map(|p| earth.to_geodetic(p));
        let off_nadir = cam
            .forward_ecef()
            .dot(-state.pos_ecef_m.normalize())
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        println!(
            "hypothesis {i}    NCC {:.3}  significance {:5.1}  {:?}  off-nadir {off_nadir:5.1}°  centre {}",
            h.ncc,
            h.significance,
            h.source,
            centre.map_or("off the Earth".into(), |g| format!(
                "{:.3} N {:.3} E",
                g.lat_deg(),
                g.lon_deg()
            ))
        );
        records.push(serde_json::json!({
            "rank": i,
            "ncc": h.ncc,
            "significance": h.significance,
            "source": h.source,
            "rot_cam_to_ecef": h.rot_cam_to_ecef.to_cols_array(),
            "off_nadir_deg": off_nadir,
        }));
        if let Some(out) = &a.out {
            std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
            let t = reference.texture_for_camera(&cam, &earth)?;
            let r = render(&cam, &earth, &t, None, &RenderOptions::default())?;
            r.write_png(&out.join(format!("hypothesis_{i}.png")), 8)?;
        }
    }
    if let Some(out) = &a.out {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let j = serde_json::json!({
            "photo": a.photo,
            "time_utc": t,
            "position_ecef_m": state.pos_ecef_m.to_array(),
            "diagnostics": d,
            "no_pointing": match &sol.outcome { BlindOutcome::NoPointing(w) => Some(w.clone()), _ => None },
            "hypotheses": records,
            "seconds": elapsed,
        });
        let p = out.join("blind.json");
        issgeo::io::write_bytes_atomic(&p, serde_json::to_string_pretty(&j)?.as_bytes())?;
        println!("wrote           {}", p.display());
    }
    Ok(())
}
