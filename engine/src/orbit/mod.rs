//! The orbit stage: ISS element sets (TLE, OMM), SGP4, TEME → Earth-fixed,
//! the sub-satellite point and the ground track.
//!
//! - [`Ephemeris`] loads element sets from TLE files (2- or 3-line, explicit
//!   `+` signs accepted, checksums verified) and CelesTrak OMM JSON, keeps
//!   them sorted by epoch and answers "where is the ISS at t" with the set
//!   whose epoch is closest to t ([`Ephemeris::state_at`]), refusing to
//!   extrapolate further than a given gap ([`DEFAULT_MAX_GAP_DAYS`]).
//! - [`IssState`] holds position and velocity in TEME (SGP4's frame) and in
//!   ECEF; [`IssState::subpoint`] gives latitude/longitude/altitude on an
//!   [`EarthModel`](crate::earth::EarthModel).
//! - [`teme_to_ecef`] is the frame change: rotation by GMST (IAU 1982) with
//!   UT1 = UTC and no polar motion, i.e. the *pseudo Earth-fixed* frame;
//!   its error (tens of metres) is far below SGP4's for the ISS (see [`frames`]).
//! - [`ground_track`] samples the sub-satellite point over a time span,
//!   [`write_track_csv`] writes `track.csv`.
//!
//! Units: metres, m/s, radians inside; TLE/OMM angles are degrees and
//! mean motions rev/day as in the formats ([`ElementSet::elements`]).

pub mod frames;
pub mod omm;
pub mod propagate;
pub mod tle;
pub mod track;

use std::path::{Path, PathBuf};

use chrono::{DateTime, Utc};

pub use frames::{EARTH_ROTATION_RAD_S, gmst_rad, teme_to_ecef};
pub use propagate::{ElementSet, IssState};
pub use track::{TrackPoint, ground_track, write_track_csv};

use crate::error::{Error, Result};

/// Default limit on |t − epoch| for [`Ephemeris::state_at`], days. SGP4's
/// error for the ISS grows by roughly 1–3 km per day from the epoch (more
/// across reboosts); beyond three days the start is too poor for matching.
pub const DEFAULT_MAX_GAP_DAYS: f64 = 3.0;

/// The NORAD catalogue number of the ISS (ZARYA).
pub const ISS_NORAD_ID: u64 = 25544;

/// [`DEFAULT_MAX_GAP_DAYS`] as a duration.
pub fn default_max_gap() -> chrono::Duration {
    chrono::Duration::seconds((DEFAULT_MAX_GAP_DAYS * 86_400.0) as i64)
}

/// A gap limit given in days (CLI, config) as a duration; must be finite and ≥ 0.
pub fn max_gap_from_days(days: f64) -> Result<chrono::Duration> {
    if !(0.0..=36_500.0).contains(&days) {
        return Err(Error::param(
            "max_gap_days",
            format!("{days} is not a number of days in [0, 36500]"),
        ));
    }
    Ok(chrono::Duration::nanoseconds(
        (days * 86_400e9).round() as i64
    ))
}

/// How element sets are loaded.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadOptions {
    /// Accept only this NORAD catalogue number; a set of any other object is
    /// an error naming it. `None` (the default) accepts whatever object the
    /// sets describe (the ISS, 25544, in this project), as long as they all
    /// describe the same one.
    pub norad_id: Option<u64>,
}

/// Element sets of one satellite, sorted by epoch.
///
/// Sets that appear twice (same epoch and same elements, as in Space-Track
/// histories) are kept once, at their first occurrence. Different sets
/// with the same epoch are all kept; [`Ephemeris::closest`] then uses the
/// one loaded last (files in the order given, directories by file name).
#[derive(Clone, Debug, Default)]
pub struct Ephemeris {
    sets: Vec<ElementSet>,
}

impl Ephemeris {
    /// Load TLE and OMM files, and directories of them (their `*.tle`,
    /// `*.txt` and `*.json` files, not recursively, in name order). A file
    /// is read as OMM JSON when it ends in `.json` or starts with `[`/`{`,
    /// as TLE text otherwise. Default [`LoadOptions`].
    pub fn from_paths<P: AsRef<Path>>(paths: &[P]) -> Result<Ephemeris> {
        Self::from_paths_with(paths, &LoadOptions::default())
    }

    /// [`Ephemeris::from_paths`] with options.
    pub fn from_paths_with<P: AsRef<Path>>(paths: &[P], opts: &LoadOptions) -> Result<Ephemeris> {
        let mut sets = Vec::new();
        for p in paths {
            let p = p.as_ref();
            let meta = std::fs::metadata(p).map_err(|e| Error::io(p, e))?;
            if meta.is_dir() {
                let files = element_files_in(p)?;
                if files.is_empty() {
                    return Err(Error::decode(
                        p,
                        "directory holds no .tle, .txt or .json file",
                    ));
                }
                for f in files {
                    sets.extend(load_file(&f)?);
                }
            } else {
                sets.extend(load_file(p)?);
            }
        }
        Self::from_sets(sets, opts)
    }

    /// Parse TLE text held in memory; `source` names it in messages and in
    /// [`ElementSet::source`]. Empty text gives an empty ephemeris.
    pub fn from_tle_str(text: &str, source: &Path) -> Result<Ephemeris> {
        Self::from_sets(parse_tle_sets(text, source)?, &LoadOptions::default())
    }

    /// Parse OMM JSON held in memory (see [`omm`]).
    pub fn from_omm_json_str(text: &str, source: &Path) -> Result<Ephemeris> {
        Self::from_sets(omm::parse_omm_json(text, source)?, &LoadOptions::default())
    }

    /// Build from sets (any order), applying `opts` and the one-satellite rule.
    pub fn from_sets(mut sets: Vec<ElementSet>, opts: &LoadOptions) -> Result<Ephemeris> {
        if let Some(first) = sets.first() {
            let (wanted, why) = match opts.norad_id {
                Some(id) => (id, "the NORAD id filter".to_string()),
                None => (
                    first.norad_id,
                    format!(
                        "the first set ({}, NORAD {})",
                        first.origin(),
                        first.norad_id
                    ),
                ),
            };
            if let Some(odd) = sets.iter().find(|s| s.norad_id != wanted) {
                return Err(Error::decode_at(
                    &odd.source,
                    format!("line {}", odd.line),
                    format!(
                        "element set of NORAD {}{} does not match {why}, which asks for {wanted}",
                        odd.norad_id,
                        odd.name
                            .as_deref()
                            .map(|n| format!(" ({n})"))
                            .unwrap_or_default()
                    ),
                ));
            }
        }
        // Stable: sets with equal epochs stay in load order.
        sets.sort_by_key(|s| s.epoch);
        sets.dedup_by(|later, earlier| same_elements(later.elements(), earlier.elements()));
        Ok(Ephemeris { sets })
    }

    /// Number of element sets.
    pub fn len(&self) -> usize {
        self.sets.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sets.is_empty()
    }

    /// All sets, sorted by epoch.
    pub fn sets(&self) -> &[ElementSet] {
        &self.sets
    }

    /// Epochs of the first and last set.
    pub fn span(&self) -> Option<(DateTime<Utc>, DateTime<Utc>)> {
        Some((self.sets.first()?.epoch, self.sets.last()?.epoch))
    }

    /// The set whose epoch is closest to `t`. On a tie between a set before
    /// and one after `t`, the later one wins: a TLE is fitted to observations
    /// made before its epoch, so propagating backwards stays inside the fit.
    /// Among sets with one epoch, the last loaded wins.
    pub fn closest(&self, t: DateTime<Utc>) -> Result<&ElementSet> {
        if self.sets.is_empty() {
            return Err(Error::no_data(format!(
                "no element sets loaded to propagate to {t}"
            )));
        }
        // First index with epoch > t.
        let after = self.sets.partition_point(|s| s.epoch <= t);
        let pick = if after == 0 {
            self.last_with_epoch(0)
        } else if after == self.sets.len() {
            after - 1
        } else {
            let before_gap = t - self.sets[after - 1].epoch;
            let after_gap = self.sets[after].epoch - t;
            if after_gap <= before_gap {
                self.last_with_epoch(after)
            } else {
                after - 1
            }
        };
        Ok(&self.sets[pick])
    }

    /// Index of the last set whose epoch equals that of set `i`.
    fn last_with_epoch(&self, i: usize) -> usize {
        let e = self.sets[i].epoch;
        self.sets.partition_point(|s| s.epoch <= e) - 1
    }

    /// The ISS state at `t` from the closest set. If |t − epoch| exceeds
    /// `max_gap` this is [`Error::NoData`] naming the time, the nearest
    /// epoch, the gap and the limit.
    pub fn state_at(&self, t: DateTime<Utc>, max_gap: chrono::Duration) -> Result<IssState> {
        if max_gap < chrono::Duration::zero() {
            return Err(Error::param("max_gap", format!("{max_gap} is negative")));
        }
        let set = self.closest(t)?;
        let gap = t - set.epoch;
        if gap.abs() > max_gap {
            return Err(Error::no_data(format!(
                "no element set within {} of {}: the nearest epoch is {} ({}), {} {}",
                fmt_days(max_gap),
                t.to_rfc3339_opts(chrono::SecondsFormat::AutoSi, true),
                set.epoch
                    .to_rfc3339_opts(chrono::SecondsFormat::AutoSi, true),
                set.origin(),
                fmt_days(gap.abs()),
                if gap > chrono::Duration::zero() {
                    "earlier"
                } else {
                    "later"
                },
            )));
        }
        set.state_at(t)
    }
}

/// "2.250 days (54.0 h)".
fn fmt_days(d: chrono::Duration) -> String {
    let s = propagate::signed_seconds(d);
    format!("{:.3} days ({:.1} h)", s / 86_400.0, s / 3_600.0)
}

/// Same satellite, epoch and mean elements (the name may differ).
fn same_elements(a: &sgp4::Elements, b: &sgp4::Elements) -> bool {
    a.norad_id == b.norad_id
        && a.datetime == b.datetime
        && a.mean_motion == b.mean_motion
        && a.eccentricity == b.eccentricity
        && a.inclination == b.inclination
        && a.right_ascension == b.right_ascension
        && a.argument_of_perigee == b.argument_of_perigee
        && a.mean_anomaly == b.mean_anomaly
        && a.drag_term == b.drag_term
        && a.mean_motion_dot == b.mean_motion_dot
        && a.mean_motion_ddot == b.mean_motion_ddot
}

/// The `*.tle`, `*.txt`, `*.json` files of a directory, sorted by name.
fn element_files_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let path = entry.path();
        let wanted = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| matches!(e.to_ascii_lowercase().as_str(), "tle" | "txt" | "json"))
            .unwrap_or(false);
        if wanted && path.is_file() {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

/// Read one TLE or OMM file; a file without any set is an error.
fn load_file(path: &Path) -> Result<Vec<ElementSet>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        Error::decode(
            path,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })?;
    let is_json = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.eq_ignore_ascii_case("json"))
        .unwrap_or(false)
        || matches!(text.trim_start().chars().next(), Some('[' | '{'));
    let sets = if is_json {
        omm::parse_omm_json(&text, path)?
    } else {
        parse_tle_sets(&text, path)?
    };
    if sets.is_empty() {
        return Err(Error::decode(path, "no element sets found"));
    }
    Ok(sets)
}

/// TLE text → element sets (validated, then handed to the `sgp4` crate).
fn parse_tle_sets(text: &str, source: &Path) -> Result<Vec<ElementSet>> {
    tle::parse_tle_text(text, source)?
        .into_iter()
        .map(|raw| {
            let elements = sgp4::Elements::from_tle(
                raw.name.clone(),
                raw.line1.as_bytes(),
                raw.line2.as_bytes(),
            )
            .map_err(|e| {
                Error::decode_at(
                    source,
                    format!("line {}", raw.line),
                    format!("TLE rejected: {e}"),
                )
            })?;
            ElementSet::from_elements(elements, source, raw.line)
        })
        .collect()
}

#[cfg(test)]
mod tests;
