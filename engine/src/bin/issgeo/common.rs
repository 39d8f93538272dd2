//! Options shared by several sub-commands.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use chrono::{DateTime, Utc};
use issgeo::camera::exif::TimeOffset;
use issgeo::earth::EarthModel;

/// The repository's bundled data folder (used for defaults when run from a checkout).
pub fn bundled(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("data")
        .join(rel)
}

/// A path in the shared data set beside the repository
/// (`$ISSGEO_SHARED_DATA` or `<repository>/../shared/data`), which may not exist.
pub fn shared_data(rel: &str) -> PathBuf {
    match std::env::var_os("ISSGEO_SHARED_DATA") {
        Some(p) => PathBuf::from(p).join(rel),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join("..")
            .join("shared")
            .join("data")
            .join(rel),
    }
}

#[derive(clap::Args, Clone, Debug)]
pub struct OrbitArgs {
    /// TLE / OMM files or folders (default: the bundled data/tle).
    #[arg(long = "tle", num_args = 1..)]
    pub tle: Vec<PathBuf>,
    /// Largest allowed gap between the photo time and the TLE epoch, days.
    #[arg(
        long,
        allow_hyphen_values = true,
        default_value_t = issgeo::orbit::DEFAULT_MAX_GAP_DAYS,
        value_parser = finite_above(0.0, 36_500.0),
    )]
    pub max_gap_days: f64,
    /// Accept any gap (it is still reported).
    #[arg(long)]
    pub allow_gap: bool,
    /// Earth model: wgs84 (default) or sphere (the paper's R = 6371 km).
    #[arg(long, default_value = "wgs84")]
    pub earth: String,
    /// NORAD catalogue number the element sets must describe (the ISS):
    /// a set of any other object is an error naming it.
    #[arg(long, default_value_t = issgeo::orbit::ISS_NORAD_ID)]
    pub norad_id: u64,
}

impl OrbitArgs {
    pub fn tle_paths(&self) -> Vec<PathBuf> {
        if self.tle.is_empty() {
            vec![bundled("tle")]
        } else {
            self.tle.clone()
        }
    }
    /// The element sets of [`OrbitArgs::tle_paths`], of `--norad-id` only.
    pub fn load(&self) -> Result<issgeo::orbit::Ephemeris> {
        let opts = issgeo::orbit::LoadOptions {
            norad_id: Some(self.norad_id),
        };
        issgeo::orbit::Ephemeris::from_paths_with(&self.tle_paths(), &opts).context("loading TLEs")
    }
    pub fn max_gap(&self) -> chrono::Duration {
        if self.allow_gap {
            chrono::Duration::days(365_000)
        } else {
            chrono::Duration::milliseconds((self.max_gap_days * 86_400_000.0) as i64)
        }
    }
    pub fn earth_model(&self) -> Result<EarthModel> {
        match self.earth.to_ascii_lowercase().as_str() {
            "wgs84" => Ok(EarthModel::Wgs84),
            "sphere" => Ok(EarthModel::PAPER_SPHERE),
            other => bail!("--earth: '{other}' is neither 'wgs84' nor 'sphere'"),
        }
    }
}

#[derive(clap::Args, Clone, Debug, Default)]
pub struct OffsetArgs {
    /// Clock offset added to the photo time, seconds (at most a year of
    /// the three together).
    #[arg(
        long,
        default_value_t = 0.0,
        allow_hyphen_values = true,
        value_parser = finite_in(-31_622_400.0, 31_622_400.0),
    )]
    pub offset_s: f64,
    /// Clock offset, minutes.
    #[arg(
        long,
        default_value_t = 0.0,
        allow_hyphen_values = true,
        value_parser = finite_in(-527_040.0, 527_040.0),
    )]
    pub offset_min: f64,
    /// Clock offset, hours.
    #[arg(
        long,
        default_value_t = 0.0,
        allow_hyphen_values = true,
        value_parser = finite_in(-8_784.0, 8_784.0),
    )]
    pub offset_h: f64,
}

impl OffsetArgs {
    pub fn offset(&self) -> TimeOffset {
        TimeOffset {
            seconds: self.offset_s,
            minutes: self.offset_min,
            hours: self.offset_h,
        }
    }
}

/// A clap value parser: a finite number in `[lo, hi]` (clap's error then
/// names the flag; `nan` and `inf` parse as f64 and are refused here).
pub fn finite_in(
    lo: f64,
    hi: f64,
) -> impl Fn(&str) -> std::result::Result<f64, String> + Clone + Send + Sync + 'static {
    move |s: &str| number_in(s, lo, hi, true)
}

/// [`finite_in`] with an open lower end: a finite number in `(lo, hi]`.
pub fn finite_above(
    lo: f64,
    hi: f64,
) -> impl Fn(&str) -> std::result::Result<f64, String> + Clone + Send + Sync + 'static {
    move |s: &str| number_in(s, lo, hi, false)
}

fn number_in(s: &str, lo: f64, hi: f64, lo_closed: bool) -> std::result::Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a number"))?;
    let above = if lo_closed { v >= lo } else { v > lo };
    if v.is_finite() && above && v <= hi {
        Ok(v)
    } else {
        let open = if lo_closed { '[' } else { '(' };
        Err(format!(
            "{v} is outside {open}{lo}, {hi}] (finite numbers only)"
        ))
    }
}

/// Parse "36x23.9" (millimetres) into metres.
pub fn parse_sensor_mm(s: &str) -> Result<(f64, f64)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--sensor '{s}': expected WIDTHxHEIGHT in mm"))?;
    let w: f64 = w
        .trim()
        .parse()
        .with_context(|| format!("--sensor '{s}': bad width"))?;
    let h: f64 = h
        .trim()
        .parse()
        .with_context(|| format!("--sensor '{s}': bad height"))?;
    if !(w > 0.0 && h > 0.0) {
        bail!("--sensor '{s}': sizes must be > 0");
    }
    Ok((w, h))
}

/// Parse "4256x2832" pixels.
pub fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--size '{s}': expected WIDTHxHEIGHT"))?;
    let w: u32 = w
        .trim()
        .parse()
        .with_context(|| format!("--size '{s}': bad width"))?;
    let h: u32 = h
        .trim()
        .parse()
        .with_context(|| format!("--size '{s}': bad height"))?;
    if w == 0 || h == 0 {
        bail!("--size '{s}': sizes must be > 0");
    }
    Ok((w, h))
}

/// Parse an RFC 3339 / ISO 8601 UTC time ("2022-09-17T09:44:49.5Z"; a missing zone means UTC).
pub fn parse_time(s: &str) -> Result<DateTime<Utc>> {
    if let Ok(t) = DateTime::parse_from_rfc3339(s) {
        return Ok(t.with_timezone(&Utc));
    }
    for fmt in ["%Y-%m-%dT%H:%M:%S%.f", "%Y-%m-%d %H:%M:%S%.f"] {
        if let Ok(t) = chrono::NaiveDateTime::parse_from_str(s, fmt) {
            return Ok(t.and_utc());
        }
    }
    bail!("--time '{s}': expected an ISO 8601 time such as 2022-09-17T09:44:49Z")
}

/// A progress bar over 0..1000 (a fraction in thousandths) on stderr when
/// it is a terminal; hidden otherwise (logs and pipes get the text lines).
pub fn progress_bar() -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(1000);
    if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {percent:>3}% {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}
