//! Downloading the photos of a timelapse from the EOL archive
//! (`https://eol.jsc.nasa.gov`), for `issgeo download` and for `issgeo run`
//! when `[download] enabled = true`.
//!
//! One photo is one HTTP GET of a URL made from a template
//! ([`DownloadOptions::url_template`]). What the downloader guarantees:
//! - a file under its final name (`raw/<MISSION>-E-<n>.JPG`) is always a
//!   complete JPEG: the body goes to `<name>.part`, is checked (length equal
//!   to `Content-Length`, JPEG start and end markers, a header that decodes)
//!   and only then renamed; a failed frame leaves no `.part` behind;
//! - photos already complete on disk are skipped (an incomplete one is
//!   fetched again and replaced);
//! - HTTP 404/410 means "this number does not exist" (a gap of the
//!   timelapse): reported as missing, asked once;
//! - HTTP 5xx, 429, 408, connection errors, resets, timeouts, truncated
//!   bodies and a 200 whose body is not a JPEG (an HTML error page) are
//!   retried with exponential backoff and jitter; the jitter is a pure
//!   function of (seed, frame number, attempt), so runs are reproducible and
//!   no random state is shared between threads;
//! - other HTTP errors (403, 400, …) fail the frame at once.

use std::collections::BTreeMap;
use std::io::{BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::pipeline::layout::FrameId;
use crate::{Error, Result};

/// The EOL "large" image of a photo (the full-resolution original as
/// archived; "small" is the 640 px preview under `.../ESC/small/...`).
pub const EOL_LARGE_URL: &str =
    "https://eol.jsc.nasa.gov/DatabaseImages/ESC/large/{mission}/{mission}-E-{id}.JPG";

/// How photos are fetched (`[download]` of `exp.toml`, and the flags of
/// `issgeo download`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DownloadOptions {
    /// `issgeo run` downloads the frames of `[first, last]` missing from
    /// `raw/` before the orientation (the `download` command ignores this).
    pub enabled: bool,
    /// URL of one photo: `{mission}` is replaced by the mission ("ISS067"),
    /// `{id}` by the frame number without zero padding ("338200").
    pub url_template: String,
    /// Parallel downloads.
    pub jobs: usize,
    /// Retries after the first attempt of a frame.
    pub retries: u32,
    /// Wait before the first retry, s; doubled at each further retry, with a
    /// random factor in [0.5, 1) (and at least the server's `Retry-After`).
    pub backoff_s: f64,
    /// Longest wait between two attempts, s (also caps `Retry-After`).
    pub backoff_max_s: f64,
    /// Time allowed for one request, from connecting to the last byte, s.
    pub timeout_s: f64,
    /// Larger bodies are refused, MB (10⁶ bytes).
    pub max_file_mb: f64,
    /// `User-Agent` header (empty: `issgeo/<version>`).
    pub user_agent: String,
    /// Seed of the backoff jitter.
    pub seed: u64,
}

impl Default for DownloadOptions {
    fn default() -> Self {
        DownloadOptions {
            enabled: false,
            url_template: EOL_LARGE_URL.into(),
            // A few parallel requests: a public archive, not a benchmark.
            jobs: 4,
            retries: 5,
            backoff_s: 1.0,
            backoff_max_s: 60.0,
            // The EOL originals are 3–25 MB; slow links need minutes.
            timeout_s: 300.0,
            max_file_mb: 200.0,
            user_agent: String::new(),
            seed: 0,
        }
    }
}

/// The placeholders a URL template may use.
const PLACEHOLDERS: [&str; 2] = ["mission", "id"];

impl DownloadOptions {
    /// Check every value; the error names the key (`download.<key>`).
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, msg: String| Err(Error::param(format!("download.{key}"), msg));
        check_template(&self.url_template)
            .or_else(|m| bad("url_template", format!("'{}': {m}", self.url_template)))?;
        if !(1..=64).contains(&self.jobs) {
            return bad("jobs", format!("{} is outside 1..=64", self.jobs));
        }
        for (key, v) in [
            ("backoff_s", self.backoff_s),
            ("backoff_max_s", self.backoff_max_s),
        ] {
            if !(v >= 0.0 && v <= 86_400.0) {
                return bad(key, format!("{v} is outside [0, 86400] s"));
            }
        }
        if !(self.timeout_s > 0.0 && self.timeout_s <= 86_400.0) {
            return bad(
                "timeout_s",
                format!("{} is outside (0, 86400] s", self.timeout_s),
            );
        }
        if !(self.max_file_mb > 0.0 && self.max_file_mb.is_finite()) {
            return bad("max_file_mb", format!("{} must be > 0", self.max_file_mb));
        }
        if self.user_agent.contains(['\r', '\n']) {
            return bad("user_agent", "must be one line".into());
        }
        Ok(())
    }

    /// The URL of frame `number` of `mission`.
    pub fn url(&self, mission: &str, number: u64) -> String {
        self.url_template
            .replace("{mission}", mission)
            .replace("{id}", &number.to_string())
    }

    fn user_agent_header(&self) -> String {
        if self.user_agent.is_empty() {
            format!("issgeo/{}", crate::VERSION)
        } else {
            self.user_agent.clone()
        }
    }
}

/// `Ok` when `t` is an http(s) URL using only known placeholders, `{id}` among them.
fn check_template(t: &str) -> std::result::Result<(), String> {
    if !(t.starts_with("http://") || t.starts_with("https://")) {
        return Err("must start with http:// or https://".into());
    }
    let mut rest = t;
    let mut has_id = false;
    while let Some(open) = rest.find('{') {
        if rest[..open].contains('}') {
            return Err("a '}' without its '{'".into());
        }
        let after = &rest[open + 1..];
        let close = after
            .find('}')
            .ok_or_else(|| "a '{' without its '}'".to_string())?;
        let name = &after[..close];
        if !PLACEHOLDERS.contains(&name) {
            return Err(format!(
                "unknown placeholder {{{name}}} (known: {{mission}}, {{id}})"
            ));
        }
        has_id |= name == "id";
        rest = &after[close + 1..];
    }
    if rest.contains('}') {
        return Err("a '}' without its '{'".into());
    }
    if !has_id {
        return Err("has no {id} (the frame number)".into());
    }
    Ok(())
}

/// What happened to one frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum FrameOutcome {
    /// Fetched, checked and renamed to its final name.
    Downloaded { bytes: u64, attempts: u32 },
    /// A complete JPEG was already there.
    Skipped,
    /// The server says the photo does not exist (HTTP 404 or 410).
    Missing { status: u16 },
    /// Not obtained; `reason` says why (the last error seen).
    Failed { reason: String, attempts: u32 },
}

/// One frame of a [`DownloadReport`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameResult {
    pub number: u64,
    pub url: String,
    /// The final file name (present only when downloaded or skipped).
    pub path: PathBuf,
    pub outcome: FrameOutcome,
}

/// Everything [`download_range`] did, frames in number order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DownloadReport {
    pub frames: Vec<FrameResult>,
    /// Wall-clock time of the whole range, s.
    pub elapsed_s: f64,
}

impl DownloadReport {
    fn count(&self, f: impl Fn(&FrameOutcome) -> bool) -> usize {
        self.frames.iter().filter(|r| f(&r.outcome)).count()
    }
    pub fn downloaded(&self) -> usize {
        self.count(|o| matches!(o, FrameOutcome::Downloaded { .. }))
    }
    pub fn skipped(&self) -> usize {
        self.count(|o| matches!(o, FrameOutcome::Skipped))
    }
    pub fn missing(&self) -> usize {
        self.count(|o| matches!(o, FrameOutcome::Missing { .. }))
    }
    pub fn failed(&self) -> usize {
        self.count(|o| matches!(o, FrameOutcome::Failed { .. }))
    }
    /// Bytes downloaded (skipped files not counted).
    pub fn bytes(&self) -> u64 {
        self.frames
            .iter()
            .map(|r| match r.outcome {
                FrameOutcome::Downloaded { bytes, .. } => bytes,
                _ => 0,
            })
            .sum()
    }
    /// True when no frame failed (missing frames do not exist, so they are
    /// not failures).
    pub fn is_success(&self) -> bool {
        self.failed() == 0
    }

    /// A few lines for people: the counts, then the missing numbers and
    /// every failure with its reason.
    pub fn summary(&self) -> String {
        let mb = self.bytes() as f64 / 1e6;
        let mut s = format!(
            "downloaded {} ({mb:.1} MB, {:.1} MB/s), skipped {}, missing {}, failed {} in {:.1} s",
            self.downloaded(),
            mb / self.elapsed_s.max(1e-3),
            self.skipped(),
            self.missing(),
            self.failed(),
            self.elapsed_s
        );
        let missing: Vec<(u64, u16)> = self
            .frames
            .iter()
            .filter_map(|r| match r.outcome {
                FrameOutcome::Missing { status } => Some((r.number, status)),
                _ => None,
            })
            .collect();
        if !missing.is_empty() {
            s += &format!("\nmissing (not on the server): {}", runs(&missing));
        }
        for r in &self.frames {
            if let FrameOutcome::Failed { reason, attempts } = &r.outcome {
                s += &format!(
                    "\nfailed {} after {attempts} attempt(s): {reason} [{}]",
                    r.number, r.url
                );
            }
        }
        s
    }
}

/// `(number, status)` pairs (ascending) as "3-7 (404), 9 (410)": runs of
/// consecutive numbers with one status, so a gap of hundreds stays one line.
fn runs(items: &[(u64, u16)]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < items.len() {
        let (start, status) = items[i];
        let mut j = i;
        while j + 1 < items.len() && items[j + 1] == (items[j].0 + 1, status) {
            j += 1;
        }
        let end = items[j].0;
        parts.push(if end == start {
            format!("{start} ({status})")
        } else {
            format!("{start}-{end} ({status})")
        });
        i = j + 1;
    }
    parts.join(", ")
}

/// Passed to the progress callback after each frame.
#[derive(Clone, Copy, Debug)]
pub struct DownloadProgress<'a> {
    /// Frames finished so far (this one included) and in all.
    pub done: usize,
    pub total: usize,
    pub frame: &'a FrameResult,
}

/// Fetch frames `first..=last` of `mission` into `out_dir` (created if
/// needed), `opts.jobs` at a time. `progress` runs on the calling thread
/// after each frame; returning `false` cancels (frames in flight finish,
/// then [`Error::Cancelled`]).
///
/// A photo of the range already in `out_dir` under another spelling
/// (`.jpg`, zero-padded number) is checked and, when incomplete, replaced
/// under that same name, so that `raw/` never holds two files of one frame.
/// Per-frame problems are in the report; `Err` is kept for bad options, an
/// unusable `out_dir` and cancellation.
pub fn download_range(
    opts: &DownloadOptions,
    mission: &str,
    first: u64,
    last: u64,
    out_dir: &Path,
    progress: &mut dyn FnMut(DownloadProgress<'_>) -> bool,
) -> Result<DownloadReport> {
    opts.validate()?;
    if mission.is_empty() || !mission.bytes().all(|b| b.is_ascii_alphanumeric()) {
        return Err(Error::param(
            "mission",
            format!("'{mission}' must be letters and digits, e.g. ISS067"),
        ));
    }
    if first > last {
        return Err(Error::param(
            "first",
            format!("first {first} is after last {last}"),
        ));
    }
    let count = last - first + 1;
    if count > 1_000_000 {
        return Err(Error::param(
            "last",
            format!("{count} frames in [{first}, {last}]: more than 10^6"),
        ));
    }
    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    let existing = existing_photos(out_dir, mission, first, last)?;
    let tasks: Vec<(u64, PathBuf, String)> = (first..=last)
        .map(|n| {
            let path = existing
                .get(&n)
                .cloned()
                .unwrap_or_else(|| out_dir.join(format!("{mission}-E-{n}.JPG")));
            (n, path, opts.url(mission, n))
        })
        .collect();

    let agent = make_agent(opts);
    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let cancel = AtomicBool::new(false);
    let total = tasks.len();
    let mut results: Vec<Option<FrameResult>> = vec![None; total];
    let mut cancelled = false;
    std::thread::scope(|scope| {
        let (tx, rx) = mpsc::channel::<(usize, FrameResult)>();
        for _ in 0..opts.jobs.min(total) {
            let tx = tx.clone();
            let (agent, tasks, next, cancel) = (&agent, &tasks, &next, &cancel);
            scope.spawn(move || {
                loop {
                    if cancel.load(Ordering::Relaxed) {
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some((number, path, url)) = tasks.get(i) else {
                        break;
                    };
                    let outcome = fetch_frame(agent, opts, *number, url, path, cancel);
                    let result = FrameResult {
                        number: *number,
                        url: url.clone(),
                        path: path.clone(),
                        outcome,
                    };
                    if tx.send((i, result)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut done = 0;
        for (i, result) in rx {
            done += 1;
            let keep_going = progress(DownloadProgress {
                done,
                total,
                frame: &result,
            });
            if !keep_going && !cancelled {
                cancelled = true;
                cancel.store(true, Ordering::Relaxed);
            }
            results[i] = Some(result);
        }
    });
    if cancelled {
        let done = results.iter().filter(|r| r.is_some()).count();
        return Err(Error::cancelled(format!(
            "download of {mission} [{first}, {last}] after {done} of {total} frames"
        )));
    }
    Ok(DownloadReport {
        frames: results.into_iter().flatten().collect(),
        elapsed_s: started.elapsed().as_secs_f64(),
    })
}

/// Photos of `mission` in `[first, last]` already in `dir`, by number.
fn existing_photos(
    dir: &Path,
    mission: &str,
    first: u64,
    last: u64,
) -> Result<BTreeMap<u64, PathBuf>> {
    let mut found = BTreeMap::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        let is_jpeg = path
            .extension()
            .and_then(|s| s.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("jpg") || e.eq_ignore_ascii_case("jpeg"));
        let id = path
            .file_stem()
            .and_then(|s| s.to_str())
            .and_then(FrameId::parse);
        if let (true, Some(id)) = (is_jpeg, id) {
            if id.mission.eq_ignore_ascii_case(mission) && (first..=last).contains(&id.number) {
                found.insert(id.number, path);
            }
        }
    }
    Ok(found)
}

/// One HTTP agent for all workers (it pools connections). Status codes
/// are handled here, not turned into errors.
fn make_agent(opts: &DownloadOptions) -> ureq::Agent {
    // rustls on *ring*, passed explicitly: no process-wide provider. rustls
    // deprecates *ring* for lacking post-quantum key exchange, which public
    // photos do not need; the alternative (aws-lc-rs) builds a large C library.
    #[allow(deprecated)]
    let provider = rustls::crypto::ring::default_provider();
    let tls = ureq::tls::TlsConfig::builder()
        .unversioned_rustls_crypto_provider(Arc::new(provider))
        .build();
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs_f64(opts.timeout_s)))
        .user_agent(opts.user_agent_header())
        .max_idle_connections_per_host(opts.jobs)
        .tls_config(tls)
        .build()
        .new_agent()
}

/// The temporary name of a download in progress.
pub fn part_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".part");
    path.with_file_name(name)
}

/// Why one attempt did not produce the photo.
#[derive(Debug, PartialEq)]
enum AttemptError {
    /// Worth another attempt (after at least `retry_after_s` when given).
    Retry {
        reason: String,
        retry_after_s: Option<f64>,
    },
    /// The photo does not exist.
    Missing(u16),
    /// Retrying will not help.
    Fatal(String),
}

/// All attempts for one frame.
fn fetch_frame(
    agent: &ureq::Agent,
    opts: &DownloadOptions,
    number: u64,
    url: &str,
    path: &Path,
    cancel: &AtomicBool,
) -> FrameOutcome {
    let part = part_path(path);
    // A `.part` of an interrupted earlier run is never resumed.
    let _ = std::fs::remove_file(&part);
    if path.exists() && check_jpeg_file(path).is_ok() {
        return FrameOutcome::Skipped;
    }
    let max_bytes = (opts.max_file_mb * 1e6) as u64;
    let mut attempts = 0;
    let failed = |reason: String, attempts: u32| {
        let _ = std::fs::remove_file(&part);
        FrameOutcome::Failed { reason, attempts }
    };
    loop {
        attempts += 1;
        let err = match attempt(agent, url, &part, max_bytes) {
            Ok(bytes) => {
                return match std::fs::rename(&part, path) {
                    Ok(()) => FrameOutcome::Downloaded { bytes, attempts },
                    Err(e) => failed(format!("renaming {}: {e}", part.display()), attempts),
                };
            }
            Err(e) => e,
        };
        let _ = std::fs::remove_file(&part);
        match err {
            AttemptError::Missing(status) => return FrameOutcome::Missing { status },
            AttemptError::Fatal(reason) => return failed(reason, attempts),
            AttemptError::Retry {
                reason,
                retry_after_s,
            } => {
                if attempts > opts.retries {
                    return failed(reason, attempts);
                }
                let wait = backoff_s(opts, number, attempts - 1, retry_after_s);
                if !sleep_unless_cancelled(wait, cancel) {
                    return failed(format!("cancelled (last error: {reason})"), attempts);
                }
            }
        }
    }
}

/// Sleep `s` seconds in short slices; `false` when cancelled meanwhile.
fn sleep_unless_cancelled(s: f64, cancel: &AtomicBool) -> bool {
    let until = Instant::now() + Duration::from_secs_f64(s);
    loop {
        if cancel.load(Ordering::Relaxed) {
            return false;
        }
        let now = Instant::now();
        if now >= until {
            return true;
        }
        std::thread::sleep((until - now).min(Duration::from_millis(100)));
    }
}

/// Wait before attempt `failed_attempt + 1` (0 = after the first attempt), s:
/// `backoff_s · 2^failed_attempt · (0.5 + 0.5·u)` with `u` in [0, 1) from
/// (seed, frame, attempt), raised to the server's `Retry-After`, capped at
/// `backoff_max_s`. The jitter keeps parallel workers that failed together
/// from retrying in lock step.
pub fn backoff_s(
    opts: &DownloadOptions,
    number: u64,
    failed_attempt: u32,
    retry_after_s: Option<f64>,
) -> f64 {
    let exp = opts.backoff_s * 2f64.powi(failed_attempt.min(60) as i32);
    let u = unit_random(opts.seed, number, failed_attempt);
    let jittered = exp * (0.5 + 0.5 * u);
    let wait = retry_after_s.map_or(jittered, |r| jittered.max(r));
    wait.min(opts.backoff_max_s)
}

/// A number in [0, 1) from (seed, frame, attempt): SplitMix64 (Steele,
/// Lea & Flood 2014) over a mix of the three, a stateless seeded generator.
fn unit_random(seed: u64, number: u64, attempt: u32) -> f64 {
    let mut z = seed
        ^ number.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ u64::from(attempt).wrapping_mul(0xD1B5_4A32_D192_ED03);
    for _ in 0..2 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// One GET of `url` into `part`; the byte count when `part` holds a
/// complete JPEG.
fn attempt(
    agent: &ureq::Agent,
    url: &str,
    part: &Path,
    max_bytes: u64,
) -> std::result::Result<u64, AttemptError> {
    let mut resp = agent.get(url).call().map_err(classify_transport)?;
    let status = resp.status().as_u16();
    let header = |name: &str| {
        resp.headers()
            .get(name)
            .and_then(|v| v.to_str().ok())
            .map(str::to_string)
    };
    let content_type = header("content-type").unwrap_or_else(|| "no Content-Type".into());
    match status {
        200 => {}
        404 | 410 => return Err(AttemptError::Missing(status)),
        408 | 429 | 500..=599 => {
            let retry_after_s = header("retry-after")
                .as_deref()
                .and_then(|v| parse_retry_after(v, chrono::Utc::now()));
            return Err(AttemptError::Retry {
                reason: format!("HTTP {status}"),
                retry_after_s,
            });
        }
        _ => return Err(AttemptError::Fatal(format!("HTTP {status}"))),
    }
    let expected = resp.body().content_length();
    if let Some(n) = expected.filter(|&n| n > max_bytes) {
        return Err(AttemptError::Fatal(format!(
            "Content-Length {n} is above the {max_bytes}-byte limit"
        )));
    }
    let local = |e: std::io::Error| AttemptError::Fatal(format!("{}: {e}", part.display()));
    let file = std::fs::File::create(part).map_err(local)?;
    let mut out = std::io::BufWriter::with_capacity(1 << 16, file);
    let mut reader = resp.body_mut().with_config().limit(max_bytes).reader();
    let mut buf = vec![0u8; 1 << 16];
    let mut got: u64 = 0;
    loop {
        let n = match reader.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => {
                let of = expected.map(|n| format!(" of {n}")).unwrap_or_default();
                return Err(AttemptError::Retry {
                    reason: format!("body broken after {got}{of} bytes: {e}"),
                    retry_after_s: None,
                });
            }
        };
        out.write_all(&buf[..n]).map_err(local)?;
        got += n as u64;
    }
    let file = out.into_inner().map_err(|e| local(e.into_error()))?;
    file.sync_all().map_err(local)?;
    drop(file);
    if let Some(n) = expected.filter(|&n| n != got) {
        return Err(AttemptError::Retry {
            reason: format!("truncated body: {got} of {n} bytes"),
            retry_after_s: None,
        });
    }
    check_jpeg_file(part).map_err(|why| AttemptError::Retry {
        reason: format!("HTTP 200 but not a JPEG ({content_type}): {why}"),
        retry_after_s: None,
    })?;
    Ok(got)
}

/// Transport errors: retried, except those that cannot heal (a bad URL).
fn classify_transport(e: ureq::Error) -> AttemptError {
    match e {
        ureq::Error::BadUri(_) | ureq::Error::Http(_) | ureq::Error::RequireHttpsOnly(_) => {
            AttemptError::Fatal(e.to_string())
        }
        _ => AttemptError::Retry {
            reason: e.to_string(),
            retry_after_s: None,
        },
    }
}

/// `Retry-After` (RFC 9110 §10.2.3): delay seconds or an HTTP date; s from `now`.
fn parse_retry_after(v: &str, now: chrono::DateTime<chrono::Utc>) -> Option<f64> {
    let v = v.trim();
    if let Ok(s) = v.parse::<u64>() {
        return Some(s as f64);
    }
    let at = chrono::DateTime::parse_from_rfc2822(v).ok()?;
    let dt = at.with_timezone(&chrono::Utc) - now;
    Some((dt.num_milliseconds() as f64 / 1e3).max(0.0))
}

/// `Ok(length)` when `path` is a complete JPEG: it starts with SOI, ends
/// with EOI (after any zero padding) and its header decodes; otherwise why
/// not, for people ("starts with \"<!DOCTYPE html\"").
pub fn check_jpeg_file(path: &Path) -> std::result::Result<u64, String> {
    let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let len = f.metadata().map_err(|e| e.to_string())?.len();
    let mut head = [0u8; 16];
    let n_head = f.read(&mut head).map_err(|e| e.to_string())?;
    if n_head < 2 || head[..2] != [0xFF, 0xD8] {
        let text: String = String::from_utf8_lossy(&head[..n_head])
            .chars()
            .map(|c| if c.is_control() { ' ' } else { c })
            .collect();
        return Err(format!(
            "{len} bytes starting with {:?}, not the JPEG start marker",
            text.trim()
        ));
    }
    let tail_len = len.min(64);
    f.seek(SeekFrom::End(-(tail_len as i64)))
        .map_err(|e| e.to_string())?;
    let mut tail = vec![0u8; tail_len as usize];
    f.read_exact(&mut tail).map_err(|e| e.to_string())?;
    let end = tail.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    if end < 2 || tail[end - 2..end] != [0xFF, 0xD9] {
        return Err(format!(
            "{len} bytes without the JPEG end marker (truncated)"
        ));
    }
    f.seek(SeekFrom::Start(0)).map_err(|e| e.to_string())?;
    image::ImageReader::with_format(BufReader::new(f), image::ImageFormat::Jpeg)
        .into_dimensions()
        .map_err(|e| format!("JPEG header does not decode: {e}"))?;
    Ok(len)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn photo() -> PathBuf {
        crate::testing::repo_data("photos/ISS067-E-364481.JPG")
    }

    #[test]
    fn template_expands_to_the_eol_name() {
        let o = DownloadOptions::default();
        assert_eq!(
            o.url("ISS067", 338200),
            "https://eol.jsc.nasa.gov/DatabaseImages/ESC/large/ISS067/ISS067-E-338200.JPG"
        );
        o.validate().unwrap();
    }

    #[test]
    fn bad_options_name_their_key() {
        for (o, key) in [
            (
                DownloadOptions {
                    url_template: "https://x/{mision}/{id}".into(),
                    ..Default::default()
                },
                "download.url_template",
            ),
            (
                DownloadOptions {
                    url_template: "https://x/{mission}.JPG".into(),
                    ..Default::default()
                },
                "download.url_template",
            ),
            (
                DownloadOptions {
                    url_template: "ftp://x/{id}".into(),
                    ..Default::default()
                },
                "download.url_template",
            ),
            (
                DownloadOptions {
                    jobs: 0,
                    ..Default::default()
                },
                "download.jobs",
            ),
            (
                DownloadOptions {
                    timeout_s: 0.0,
                    ..Default::default()
                },
                "download.timeout_s",
            ),
            (
                DownloadOptions {
                    backoff_s: f64::NAN,
                    ..Default::default()
                },
                "download.backoff_s",
            ),
        ] {
            let e = o.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
    }

    #[test]
    fn backoff_doubles_with_jitter_and_caps() {
        let o = DownloadOptions {
            backoff_s: 1.0,
            backoff_max_s: 20.0,
            seed: 7,
            ..Default::default()
        };
        for n in [1u64, 338_200, 338_201] {
            for a in 0..8u32 {
                let w = backoff_s(&o, n, a, None);
                let base = 2f64.powi(a as i32);
                assert!(w <= 20.0, "{w}");
                if base * 0.5 < 20.0 {
                    assert!(w >= base * 0.5 && w < base, "attempt {a}: {w} vs {base}");
                }
                // Deterministic for one seed.
                assert_eq!(w, backoff_s(&o, n, a, None));
            }
        }
        // Different frames retry at different times (no lock step) …
        let waits: Vec<f64> = (0..50).map(|n| backoff_s(&o, n, 3, None)).collect();
        let spread = waits.iter().cloned().fold(f64::MIN, f64::max)
            - waits.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread > 1.0, "jitter spread {spread} s of an 8 s backoff");
        // … and another seed gives other waits.
        let other = DownloadOptions {
            seed: 8,
            ..o.clone()
        };
        assert_ne!(backoff_s(&o, 5, 2, None), backoff_s(&other, 5, 2, None));
        // Retry-After raises the wait, the cap still holds.
        assert_eq!(backoff_s(&o, 5, 0, Some(7.0)), 7.0);
        assert_eq!(backoff_s(&o, 5, 0, Some(1e6)), 20.0);
    }

    #[test]
    fn missing_numbers_are_listed_as_runs() {
        assert_eq!(
            runs(&[
                (3, 404),
                (4, 404),
                (5, 404),
                (6, 410),
                (9, 404),
                (11, 404),
                (12, 404)
            ]),
            "3-5 (404), 6 (410), 9 (404), 11-12 (404)"
        );
        assert_eq!(runs(&[]), "");
    }

    #[test]
    fn retry_after_seconds_and_dates() {
        let now = chrono::DateTime::parse_from_rfc3339("2026-12-12T18:00:00Z")
            .unwrap()
            .with_timezone(&chrono::Utc);
        assert_eq!(parse_retry_after(" 120 ", now), Some(120.0));
        assert_eq!(
            parse_retry_after("Sat, 12 Dec 2026 18:00:30 GMT", now),
            Some(30.0)
        );
        assert_eq!(
            parse_retry_after("Sat, 12 Dec 2026 17:00:00 GMT", now),
            Some(0.0)
        );
        assert_eq!(parse_retry_after("soon", now), None);
    }

    #[test]
    fn jpeg_check_accepts_photos_and_rejects_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        let good = std::fs::read(photo()).unwrap();
        assert_eq!(check_jpeg_file(&photo()), Ok(good.len() as u64));
        let write = |name: &str, bytes: &[u8]| {
            let p = dir.path().join(name);
            std::fs::write(&p, bytes).unwrap();
            p
        };
        // Zero padding after EOI is tolerated.
        let mut padded = good.clone();
        padded.extend_from_slice(&[0; 10]);
        assert!(check_jpeg_file(&write("pad.JPG", &padded)).is_ok());
        let e = check_jpeg_file(&write("half.JPG", &good[..good.len() / 2])).unwrap_err();
        assert!(e.contains("end marker"), "{e}");
        let e =
            check_jpeg_file(&write("page.JPG", b"<!DOCTYPE html><html>busy</html>")).unwrap_err();
        assert!(e.contains("<!DOCTYPE html>"), "{e}");
        // SOI … EOI around garbage: the header must decode too.
        let e =
            check_jpeg_file(&write("fake.JPG", &[0xFF, 0xD8, 1, 2, 3, 4, 0xFF, 0xD9])).unwrap_err();
        assert!(e.contains("header"), "{e}");
        assert!(check_jpeg_file(&write("empty.JPG", b"")).is_err());
    }

    #[test]
    fn existing_photos_match_mission_range_and_spelling() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "ISS067-E-000010.jpg",
            "ISS067-E-11.JPG",
            "ISS067-E-11.JPG.part",
            "ISS066-E-12.JPG",
            "ISS067-E-99.JPG",
            "notes.txt",
        ] {
            std::fs::write(dir.path().join(name), b"x").unwrap();
        }
        let found = existing_photos(dir.path(), "iss067", 10, 20).unwrap();
        let names: Vec<(u64, String)> = found
            .iter()
            .map(|(n, p)| (*n, p.file_name().unwrap().to_string_lossy().into_owned()))
            .collect();
        assert_eq!(
            names,
            vec![
                (10, "ISS067-E-000010.jpg".to_string()),
                (11, "ISS067-E-11.JPG".to_string())
            ]
        );
        assert_eq!(
            part_path(Path::new("raw/ISS067-E-11.JPG")),
            Path::new("raw/ISS067-E-11.JPG.part")
        );
    }

    #[test]
    fn bad_range_and_mission_are_refused_before_any_request() {
        let dir = tempfile::tempdir().unwrap();
        let o = DownloadOptions {
            url_template: "http://127.0.0.1:9/{mission}/{id}".into(),
            ..Default::default()
        };
        let mut p = |_: DownloadProgress<'_>| true;
        let e = download_range(&o, "ISS067", 5, 4, dir.path(), &mut p).unwrap_err();
        assert!(e.to_string().contains("first"), "{e}");
        let e = download_range(&o, "ISS/../x", 1, 2, dir.path(), &mut p).unwrap_err();
        assert!(e.to_string().contains("mission"), "{e}");
    }
}
