//! `issgeo download`: fetch a range of photos from the EOL archive into a
//! folder (skipping complete ones), with a progress bar and a summary.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::{Result, bail};
use issgeo::download::{DownloadOptions, DownloadProgress, FrameOutcome, download_range};

#[derive(clap::Args, Clone, Debug)]
pub struct DownloadArgs {
    /// Mission prefix of the photo IDs, e.g. ISS067.
    #[arg(long)]
    pub mission: String,
    /// First and last frame number (inclusive).
    #[arg(long)]
    pub first: u64,
    #[arg(long)]
    pub last: u64,
    /// Folder of the photos (created if needed).
    #[arg(long, default_value = "raw")]
    pub out: PathBuf,
    /// URL template: {mission} and {id} (frame number) are replaced
    /// [default: the EOL "large" image].
    #[arg(long)]
    pub url: Option<String>,
    /// Retries per frame after the first attempt [default: 5].
    #[arg(long)]
    pub retries: Option<u32>,
    /// Wait before the first retry, s; doubles each retry [default: 1].
    #[arg(long)]
    pub backoff_s: Option<f64>,
    /// Longest wait between attempts, s [default: 60].
    #[arg(long)]
    pub backoff_max_s: Option<f64>,
    /// Time allowed for one request, s [default: 300].
    #[arg(long)]
    pub timeout_s: Option<f64>,
    /// User-Agent header [default: issgeo/<version>].
    #[arg(long)]
    pub user_agent: Option<String>,
    /// Seed of the backoff jitter [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// No progress bar (it is also hidden when stderr is not a terminal).
    #[arg(long)]
    pub quiet: bool,
}

/// Options from the flags; `jobs` is the global `--jobs` (default 4).
fn options(a: &DownloadArgs, jobs: Option<usize>) -> DownloadOptions {
    let d = DownloadOptions::default();
    DownloadOptions {
        enabled: true,
        url_template: a.url.clone().unwrap_or(d.url_template),
        jobs: jobs.unwrap_or(d.jobs),
        retries: a.retries.unwrap_or(d.retries),
        backoff_s: a.backoff_s.unwrap_or(d.backoff_s),
        backoff_max_s: a.backoff_max_s.unwrap_or(d.backoff_max_s),
        timeout_s: a.timeout_s.unwrap_or(d.timeout_s),
        max_file_mb: d.max_file_mb,
        user_agent: a.user_agent.clone().unwrap_or(d.user_agent),
        seed: a.seed.unwrap_or(d.seed),
    }
}

pub fn run(a: DownloadArgs, jobs: Option<usize>) -> Result<()> {
    let opts = options(&a, jobs);
    let total = a.last.saturating_sub(a.first) + 1;
    let bar = if a.quiet || !std::io::stderr().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        let style = indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} frames {elapsed}/{eta} {msg}",
        )?;
        indicatif::ProgressBar::new(total).with_style(style)
    };
    let mut progress = |p: DownloadProgress<'_>| {
        bar.set_position(p.done as u64);
        let msg = match &p.frame.outcome {
            FrameOutcome::Downloaded { bytes, .. } => {
                format!("{} {:.1} MB", p.frame.number, *bytes as f64 / 1e6)
            }
            FrameOutcome::Skipped => format!("{} already there", p.frame.number),
            FrameOutcome::Missing { status } => {
                format!("{} missing ({status})", p.frame.number)
            }
            FrameOutcome::Failed { reason, .. } => {
                bar.println(format!("{}: failed: {reason}", p.frame.number));
                format!("{} failed", p.frame.number)
            }
        };
        bar.set_message(msg);
        true
    };
    let report = download_range(&opts, &a.mission, a.first, a.last, &a.out, &mut progress)?;
    bar.finish_and_clear();
    println!("{}", report.summary());
    if !report.is_success() {
        bail!(
            "{} of {} frames failed (run again to retry them)",
            report.failed(),
            report.frames.len()
        );
    }
    Ok(())
}
