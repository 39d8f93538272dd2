//! The ISS ground track: sub-satellite points sampled over a time span, and
//! its CSV form (`track.csv` of an experiment directory).

use std::io::Write;
use std::path::Path;

use chrono::{DateTime, Utc};
use glam::DVec3;

use super::Ephemeris;
use crate::earth::EarthModel;
use crate::error::{Error, Result};

/// Most points [`ground_track`] will produce (10 M points ≈ 0.6 GB), so that
/// a mistyped step cannot exhaust memory.
pub const MAX_TRACK_POINTS: usize = 10_000_000;

/// One sample of the ground track.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackPoint {
    pub time: DateTime<Utc>,
    /// Latitude of the sub-satellite point on the chosen Earth model, radians.
    pub lat_rad: f64,
    /// Longitude, radians in (−π, π].
    pub lon_rad: f64,
    /// Height of the ISS above the Earth model, metres.
    pub alt_m: f64,
    /// ISS velocity relative to the rotating Earth, ECEF, m/s.
    pub vel_ecef_m_s: DVec3,
}

/// Sample the track from `start` to `end` inclusive (the last sample is the
/// last `start + k·step` not after `end`), each point propagated with the
/// element set closest to its own time and refused beyond `max_gap`
/// (see [`Ephemeris::state_at`]). `step` must be positive and `end ≥ start`.
pub fn ground_track(
    eph: &Ephemeris,
    start: DateTime<Utc>,
    end: DateTime<Utc>,
    step: chrono::Duration,
    earth: &EarthModel,
    max_gap: chrono::Duration,
) -> Result<Vec<TrackPoint>> {
    if step <= chrono::Duration::zero() {
        return Err(Error::param("step", format!("{step} must be positive")));
    }
    if end < start {
        return Err(Error::param(
            "end",
            format!("{end} is before the start {start}"),
        ));
    }
    let span_ns = (end - start).num_nanoseconds();
    let step_ns = step.num_nanoseconds();
    let count = match (span_ns, step_ns) {
        (Some(s), Some(d)) => (s / d) as u128 + 1,
        // Spans beyond ±292 years: count in whole milliseconds.
        _ => ((end - start).num_milliseconds() / step.num_milliseconds().max(1)) as u128 + 1,
    };
    if count > MAX_TRACK_POINTS as u128 {
        return Err(Error::Limits {
            message: format!(
                "a track from {start} to {end} every {step} has {count} points, more than {MAX_TRACK_POINTS}"
            ),
        });
    }
    let mut out = Vec::with_capacity(count as usize);
    let mut t = start;
    while t <= end {
        let state = eph.state_at(t, max_gap)?;
        let g = state.subpoint(earth);
        out.push(TrackPoint {
            time: t,
            lat_rad: g.lat_rad,
            lon_rad: g.lon_rad,
            alt_m: g.height_m,
            vel_ecef_m_s: state.vel_ecef_m_s,
        });
        t += step;
    }
    Ok(out)
}

/// The header line of [`write_track_csv`].
pub const TRACK_CSV_HEADER: &str =
    "time_utc,lat_deg,lon_deg,alt_km,vx_ecef_m_s,vy_ecef_m_s,vz_ecef_m_s";

/// Write a track as CSV: [`TRACK_CSV_HEADER`], then one row per point with
/// the time in RFC 3339 UTC (`2022-09-17T09:44:49.030Z`), latitude and
/// longitude in degrees (1e-8° ≈ 1 mm), altitude in km (to the mm) and the
/// ECEF velocity in m/s. Written to `<name>.tmp` and renamed, so the file is
/// either complete or absent.
pub fn write_track_csv(path: &Path, track: &[TrackPoint]) -> Result<()> {
    let mut text = String::with_capacity(80 * (track.len() + 1));
    text.push_str(TRACK_CSV_HEADER);
    text.push('\n');
    for p in track {
        text.push_str(&format!(
            "{},{:.8},{:.8},{:.6},{:.4},{:.4},{:.4}\n",
            p.time.to_rfc3339_opts(chrono::SecondsFormat::AutoSi, true),
            p.lat_rad.to_degrees(),
            p.lon_rad.to_degrees(),
            p.alt_m / 1000.0,
            p.vel_ecef_m_s.x,
            p.vel_ecef_m_s.y,
            p.vel_ecef_m_s.z,
        ));
    }
    write_atomic(path, text.as_bytes())
}

/// Write `bytes` to `<path>.tmp` next to `path`, flush it to disk, rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let file_name = path
        .file_name()
        .ok_or_else(|| Error::param("path", format!("{} names no file", path.display())))?;
    let mut tmp_name = file_name.to_os_string();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        f.write_all(bytes).map_err(|e| Error::io(&tmp, e))?;
        f.sync_all().map_err(|e| Error::io(&tmp, e))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    })();
    if result.is_err() {
        // Best effort: never leave a half-written temporary behind.
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
