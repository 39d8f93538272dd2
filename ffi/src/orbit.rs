//! Orbit: TLE/OMM files → ISS state at a time.

use std::ffi::c_char;

use chrono::{DateTime, Utc};
use engine::earth::EarthModel;
use engine::orbit::Ephemeris;

use crate::status::{FfiResult, c_path, guard, invalid, non_null};

/// Loaded ISS element sets (opaque).
pub struct IssgeoEphemeris(pub(crate) Ephemeris);

/// Earth model: the WGS84 ellipsoid (geodetic latitude).
pub const ISSGEO_EARTH_WGS84: i32 = 0;
/// Earth model: the paper's sphere of radius 6 371 km.
pub const ISSGEO_EARTH_SPHERE: i32 = 1;

pub(crate) fn earth_model(code: i32) -> FfiResult<EarthModel> {
    match code {
        ISSGEO_EARTH_WGS84 => Ok(EarthModel::Wgs84),
        ISSGEO_EARTH_SPHERE => Ok(EarthModel::PAPER_SPHERE),
        other => Err(invalid(format!(
            "earth model {other} is neither ISSGEO_EARTH_WGS84 (0) nor ISSGEO_EARTH_SPHERE (1)"
        ))),
    }
}

/// The ISS at one instant.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct IssgeoIssState {
    /// The instant, UNIX seconds (UTC).
    pub unix_time_s: f64,
    /// Epoch of the element set used, UNIX seconds (UTC).
    pub tle_epoch_unix_s: f64,
    /// Instant minus epoch, seconds.
    pub epoch_gap_s: f64,
    /// Position, Earth-fixed (ECEF, pseudo Earth-fixed by GMST), metres.
    pub pos_ecef_m: [f64; 3],
    /// Velocity relative to the rotating Earth, ECEF, m/s.
    pub vel_ecef_m_s: [f64; 3],
    /// Sub-satellite latitude, degrees (geodetic on WGS84, spherical on the sphere).
    pub subpoint_lat_deg: f64,
    /// Sub-satellite longitude, degrees east, in (−180, 180].
    pub subpoint_lon_deg: f64,
    /// Height above the Earth model, metres.
    pub altitude_m: f64,
}

pub(crate) fn unix_to_utc(t: f64) -> FfiResult<DateTime<Utc>> {
    if !t.is_finite() || t.abs() > 1.0e11 {
        return Err(invalid(format!("time {t} s is not a UNIX time")));
    }
    let secs = t.floor();
    let nanos = ((t - secs) * 1e9).round().min(999_999_999.0) as u32;
    DateTime::from_timestamp(secs as i64, nanos)
        .ok_or_else(|| invalid(format!("time {t} s is out of range")))
}

pub(crate) fn utc_to_unix(t: DateTime<Utc>) -> f64 {
    t.timestamp() as f64 + t.timestamp_subsec_nanos() as f64 * 1e-9
}

/// Load TLE (2- or 3-line) or CelesTrak OMM JSON files or folders.
///
/// `paths` is an array of `count` NUL-terminated UTF-8 paths. On success
/// `*out` receives a new handle that the caller frees with
/// [`issgeo_ephemeris_free`]; on failure `*out` is untouched.
///
/// # Safety
/// `paths` must point to `count` valid C strings; `out` must be writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_ephemeris_load(
    paths: *const *const c_char,
    count: usize,
    out: *mut *mut IssgeoEphemeris,
) -> i32 {
    guard(|| {
        non_null(paths, "paths")?;
        non_null(out, "out")?;
        if count == 0 || count > 100_000 {
            return Err(invalid(format!("path count {count} is not in 1..=100000")));
        }
        let mut list = Vec::with_capacity(count);
        for i in 0..count {
            // SAFETY: the caller guarantees `count` readable entries.
            let p = unsafe { *paths.add(i) };
            // SAFETY: each entry is NULL or a C string (checked by c_path).
            list.push(unsafe { c_path(p, &format!("paths[{i}]")) }?);
        }
        let eph = Ephemeris::from_paths(&list)?;
        // SAFETY: `out` is non-NULL and writable by contract.
        unsafe { *out = Box::into_raw(Box::new(IssgeoEphemeris(eph))) };
        Ok(())
    })
}

/// Number of element sets loaded. `*count` is written on success.
///
/// # Safety
/// `eph` must be a live handle or NULL; `count` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_ephemeris_count(
    eph: *const IssgeoEphemeris,
    count: *mut usize,
) -> i32 {
    guard(|| {
        non_null(eph, "eph")?;
        non_null(count, "count")?;
        // SAFETY: both checked non-NULL; `eph` is a live handle by contract.
        unsafe { *count = (*eph).0.len() };
        Ok(())
    })
}

/// The ISS state at `unix_time_s` from the element set closest in epoch.
///
/// `max_gap_days` is the largest allowed |time − epoch| (3 is the usual
/// choice); a larger gap is `ISSGEO_ERR_NO_DATA`. `earth` is
/// `ISSGEO_EARTH_WGS84` or `ISSGEO_EARTH_SPHERE` (for the sub-point).
///
/// # Safety
/// `eph` must be a live handle; `out` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_ephemeris_state(
    eph: *const IssgeoEphemeris,
    unix_time_s: f64,
    max_gap_days: f64,
    earth: i32,
    out: *mut IssgeoIssState,
) -> i32 {
    guard(|| {
        non_null(eph, "eph")?;
        non_null(out, "out")?;
        let earth = earth_model(earth)?;
        let t = unix_to_utc(unix_time_s)?;
        let gap = engine::orbit::max_gap_from_days(max_gap_days)?;
        // SAFETY: `eph` is a live handle by contract.
        let s = unsafe { &(*eph).0 }.state_at(t, gap)?;
        let sub = s.subpoint(&earth);
        let state = IssgeoIssState {
            unix_time_s,
            tle_epoch_unix_s: utc_to_unix(s.tle_epoch),
            epoch_gap_s: s.epoch_gap_s,
            pos_ecef_m: s.pos_ecef_m.to_array(),
            vel_ecef_m_s: s.vel_ecef_m_s.to_array(),
            subpoint_lat_deg: sub.lat_deg(),
            subpoint_lon_deg: sub.lon_deg(),
            altitude_m: sub.height_m,
        };
        // SAFETY: `out` checked non-NULL.
        unsafe { *out = state };
        Ok(())
    })
}

/// Free an ephemeris handle. NULL is a no-op.
///
/// # Safety
/// `eph` must be NULL or a handle from [`issgeo_ephemeris_load`] not yet freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_ephemeris_free(eph: *mut IssgeoEphemeris) {
    if !eph.is_null() {
        // SAFETY: created by Box::into_raw in issgeo_ephemeris_load, freed once.
        drop(unsafe { Box::from_raw(eph) });
    }
}
