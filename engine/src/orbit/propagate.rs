//! One element set ready for SGP4, and the ISS state it predicts.
//!
//! SGP4 runs through the `sgp4` crate with the constants Space-Track fits
//! TLEs with: WGS72 via `Constants::from_elements_afspc_compatibility_mode`
//! (as python `sgp4`'s `WGS72` and skyfield do; the crate's WGS84 variant
//! differs by 16–29 m for the ISS). Propagation uses the "improved" mode
//! (`Constants::propagate`), python `sgp4`'s default; for a near-Earth orbit
//! like the ISS the AFSPC and improved modes give identical results.

use std::path::{Path, PathBuf};

use chrono::{DateTime, Utc};
use glam::DVec3;

use super::frames::teme_to_ecef;
use crate::earth::{EarthModel, Geodetic};
use crate::error::{Error, Result};

/// A validated element set: where it came from and the SGP4 constants
/// initialised from it.
#[derive(Clone, Debug)]
pub struct ElementSet {
    /// Object name from a 3-line TLE's name line or OMM `OBJECT_NAME`.
    pub name: Option<String>,
    /// NORAD catalogue number (25544 for the ISS).
    pub norad_id: u64,
    /// Epoch of the elements, UTC.
    pub epoch: DateTime<Utc>,
    /// The file (or the name given to an in-memory text) the set came from.
    pub source: PathBuf,
    /// 1-based line of the set in `source`: TLE line 1, or the opening `{`
    /// of an OMM object.
    pub line: usize,
    elements: sgp4::Elements,
    constants: sgp4::Constants,
}

impl ElementSet {
    /// Build from parsed elements, checking that every number is finite and
    /// in range and that SGP4 accepts the orbit. Errors name `source` and `line`.
    pub fn from_elements(
        elements: sgp4::Elements,
        source: &Path,
        line: usize,
    ) -> Result<ElementSet> {
        let loc = format!("line {line}");
        check_elements(&elements).map_err(|m| Error::decode_at(source, &loc, m))?;
        let constants = sgp4::Constants::from_elements_afspc_compatibility_mode(&elements)
            .map_err(|e| {
                Error::decode_at(source, &loc, format!("SGP4 rejects the elements: {e}"))
            })?;
        Ok(ElementSet {
            name: elements.object_name.clone(),
            norad_id: elements.norad_id,
            epoch: elements.datetime.and_utc(),
            source: source.to_path_buf(),
            line,
            elements,
            constants,
        })
    }

    /// The mean elements as parsed (degrees, revolutions per day, as in the TLE).
    pub fn elements(&self) -> &sgp4::Elements {
        &self.elements
    }

    /// `"<file>:<line>"`, for messages.
    pub fn origin(&self) -> String {
        format!("{}:{}", self.source.display(), self.line)
    }

    /// SGP4 position (m) and velocity (m/s) in TEME at `t`, however far from
    /// the epoch (see [`super::Ephemeris::state_at`] for a gap-checked state).
    pub fn propagate_teme(&self, t: DateTime<Utc>) -> Result<(DVec3, DVec3)> {
        let dt_ns = (t - self.epoch).num_nanoseconds().ok_or_else(|| {
            Error::no_data(format!(
                "{t} is too far from the epoch {} of the element set at {}",
                self.epoch,
                self.origin()
            ))
        })?;
        let minutes = dt_ns as f64 / 60e9;
        let p = self
            .constants
            .propagate(sgp4::MinutesSinceEpoch(minutes))
            .map_err(|e| {
                Error::no_data(format!(
                    "SGP4 fails at {t} with the element set at {} (epoch {}): {e}",
                    self.origin(),
                    self.epoch
                ))
            })?;
        let km = 1000.0;
        let pos = DVec3::from_array(p.position) * km;
        let vel = DVec3::from_array(p.velocity) * km;
        if !(pos.is_finite() && vel.is_finite()) {
            return Err(Error::no_data(format!(
                "SGP4 gives a non-finite state at {t} with the element set at {} (epoch {})",
                self.origin(),
                self.epoch
            )));
        }
        Ok((pos, vel))
    }

    /// The full state at `t` from this set (no limit on the epoch gap).
    pub fn state_at(&self, t: DateTime<Utc>) -> Result<IssState> {
        let (pos_teme_m, vel_teme_m_s) = self.propagate_teme(t)?;
        let (pos_ecef_m, vel_ecef_m_s) = teme_to_ecef(pos_teme_m, vel_teme_m_s, t);
        Ok(IssState {
            time: t,
            tle_epoch: self.epoch,
            epoch_gap_s: signed_seconds(t - self.epoch),
            pos_teme_m,
            vel_teme_m_s,
            pos_ecef_m,
            vel_ecef_m_s,
        })
    }
}

/// Seconds of a duration as f64, to the nanosecond.
pub(crate) fn signed_seconds(d: chrono::Duration) -> f64 {
    d.num_seconds() as f64 + f64::from(d.subsec_nanos()) * 1e-9
}

/// Ranges that every set must satisfy (whatever its text format), so that
/// SGP4 never sees NaN, infinity or a nonsense orbit.
fn check_elements(e: &sgp4::Elements) -> std::result::Result<(), String> {
    let finite = [
        ("mean motion", e.mean_motion),
        ("eccentricity", e.eccentricity),
        ("inclination", e.inclination),
        ("right ascension of the ascending node", e.right_ascension),
        ("argument of perigee", e.argument_of_perigee),
        ("mean anomaly", e.mean_anomaly),
        ("BSTAR", e.drag_term),
        ("first derivative of mean motion", e.mean_motion_dot),
        ("second derivative of mean motion", e.mean_motion_ddot),
    ];
    for (name, v) in finite {
        if !v.is_finite() {
            return Err(format!("{name} is not a finite number ({v})"));
        }
    }
    let ranges = [
        ("mean motion (rev/day)", e.mean_motion, 1e-3, 20.0),
        ("eccentricity", e.eccentricity, 0.0, 0.999_999),
        ("inclination (deg)", e.inclination, 0.0, 180.0),
        (
            "right ascension of the ascending node (deg)",
            e.right_ascension,
            0.0,
            360.0,
        ),
        (
            "argument of perigee (deg)",
            e.argument_of_perigee,
            0.0,
            360.0,
        ),
        ("mean anomaly (deg)", e.mean_anomaly, 0.0, 360.0),
        // Generous bounds: the ISS's worst post-burn BSTAR is -0.114; a
        // larger magnitude is a corrupt field and makes SGP4 return NaN.
        ("BSTAR (1/earth radii)", e.drag_term, -1.0, 1.0),
        (
            "first derivative of mean motion (ṅ/2, rev/day²)",
            e.mean_motion_dot,
            -1.0,
            1.0,
        ),
        (
            "second derivative of mean motion (n̈/6, rev/day³)",
            e.mean_motion_ddot,
            -1.0,
            1.0,
        ),
    ];
    for (name, v, lo, hi) in ranges {
        if !(lo..=hi).contains(&v) {
            return Err(format!("{name} {v} is outside [{lo}, {hi}]"));
        }
    }
    Ok(())
}

/// The ISS state at one instant.
///
/// TEME is SGP4's output frame (True Equator, Mean Equinox of date); ECEF is
/// the pseudo Earth-fixed frame of [`teme_to_ecef`] (UT1 = UTC, no polar motion).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IssState {
    /// The instant, UTC.
    pub time: DateTime<Utc>,
    /// Epoch of the element set used.
    pub tle_epoch: DateTime<Utc>,
    /// `time − tle_epoch`, seconds (positive = propagated forward).
    pub epoch_gap_s: f64,
    pub pos_teme_m: DVec3,
    pub vel_teme_m_s: DVec3,
    pub pos_ecef_m: DVec3,
    /// Velocity relative to the rotating Earth, m/s.
    pub vel_ecef_m_s: DVec3,
}

impl IssState {
    /// The sub-satellite point on `earth` (geodetic latitude on WGS84,
    /// geocentric on the sphere), `height_m` = altitude above the model.
    pub fn subpoint(&self, earth: &EarthModel) -> Geodetic {
        earth.to_geodetic(self.pos_ecef_m)
    }
}
