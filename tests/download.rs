//! The downloader against a local HTTP server that fails on purpose.
//!
//! The server (plain `std::net`, one thread per connection, `Connection:
//! close`) serves JPEG fixtures at `/eol/<MISSION>/<MISSION>-E-<n>.JPG` and
//! misbehaves deterministically per frame number and attempt ([`plan`]):
//! 500, 502, 503 with Retry-After, 429, a reset in mid-body, a body shorter
//! than its Content-Length, an answer slower than the client's timeout, an
//! HTML page with status 200, 404 for numbers that do not exist. Every
//! servable frame must end complete and byte-identical, the rest reported
//! as missing or failed, with no file under the final name and no `.part`.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use issgeo::download::{DownloadOptions, DownloadReport, FrameOutcome, download_range};
use issgeo_suite::{data, run_issgeo};

const MISSION: &str = "ISS067";
const FIRST: u64 = 100;
const LAST: u64 = 139;
/// Numbers the server does not have (404).
const ABSENT: [u64; 2] = [108, 109];
/// Numbers that fail on every attempt: 500, and an HTML page with 200.
const BROKEN: [u64; 2] = [110, 111];
/// Client timeout and the delay of a "slow" answer, s.
const TIMEOUT_S: f64 = 1.0;
const SLOW_S: f64 = 3.0;
const RETRIES: u32 = 3;
/// Frames from this number on are answered after DELAY_S (so that a
/// cancelled run cannot race through all of them).
const DELAYED_FROM: u64 = 125;
const DELAY_S: f64 = 0.2;

/// What the server does for one request.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Act {
    Serve,
    Status(u16),
    /// 503 with `Retry-After: 1`.
    Unavailable,
    /// Headers and half the body, then a TCP reset (SO_LINGER 0).
    Reset,
    /// Headers with the full Content-Length, half the body, then a clean close.
    Truncate,
    /// The answer only after SLOW_S.
    Slow,
    /// The answer after DELAY_S (well within the timeout).
    Delayed,
    /// 200 with an HTML error page.
    Html,
    NotFound,
}

/// The deterministic failure plan: frame number and 0-based attempt.
fn plan(number: u64, attempt: u32) -> Act {
    match (number, attempt) {
        (101, 0 | 1) => Act::Status(500),
        (102, 0) => Act::Unavailable,
        (103, 0) => Act::Reset,
        (104, 0 | 1) => Act::Truncate,
        (105, 0) => Act::Slow,
        (106, 0) => Act::Html,
        (107, 0) => Act::Status(429),
        (108 | 109, _) => Act::NotFound,
        (110, _) => Act::Status(500),
        (111, _) => Act::Html,
        (115, 0) => Act::Status(502),
        (116, 0) => Act::Reset,
        (117, 0) => Act::Truncate,
        (118, 0 | 1 | 2) => Act::Unavailable,
        (n, _) if n >= DELAYED_FROM => Act::Delayed,
        _ => Act::Serve,
    }
}

/// Requests seen by the server.
#[derive(Default)]
struct Log {
    attempts: HashMap<u64, u32>,
    user_agents: BTreeSet<String>,
}

struct Server {
    /// The URL template of this server.
    template: String,
    content: Arc<BTreeMap<u64, Vec<u8>>>,
    log: Arc<Mutex<Log>>,
}

impl Server {
    fn attempts(&self, n: u64) -> u32 {
        self.log
            .lock()
            .unwrap()
            .attempts
            .get(&n)
            .copied()
            .unwrap_or(0)
    }
}

/// A small JPEG whose pixels depend on `n` (so every frame's bytes differ).
fn tiny_jpeg(n: u64) -> Vec<u8> {
    let img = image::RgbImage::from_fn(160, 120, |x, y| {
        let v = (x as u64 * 3 + y as u64 * 5 + n * 17) % 256;
        image::Rgb([v as u8, (255 - v) as u8, (n % 256) as u8])
    });
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode_image(&img)
        .unwrap();
    out
}

/// Every servable frame: two real photos, tiny JPEGs for the rest.
fn fixtures() -> BTreeMap<u64, Vec<u8>> {
    (FIRST..=LAST)
        .filter(|n| !ABSENT.contains(n))
        .map(|n| {
            let bytes = match n {
                100 => std::fs::read(data("photos/ISS067-E-364481.JPG")).unwrap(),
                120 => std::fs::read(data("photos/ISS053-E-13244.JPG")).unwrap(),
                _ => tiny_jpeg(n),
            };
            (n, bytes)
        })
        .collect()
}

fn start_server() -> Server {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let content = Arc::new(fixtures());
    let log = Arc::new(Mutex::new(Log::default()));
    let (c, l) = (content.clone(), log.clone());
    std::thread::spawn(move || {
        for stream in listener.incoming().flatten() {
            let (c, l) = (c.clone(), l.clone());
            std::thread::spawn(move || {
                // A client that gave up makes the writes fail: that is fine.
                let _ = handle(stream, &c, &l);
            });
        }
    });
    Server {
        template: format!("http://{addr}/eol/{{mission}}/{{mission}}-E-{{id}}.JPG"),
        content,
        log,
    }
}

fn handle(
    mut s: TcpStream,
    content: &BTreeMap<u64, Vec<u8>>,
    log: &Mutex<Log>,
) -> std::io::Result<()> {
    s.set_read_timeout(Some(Duration::from_secs(10)))?;
    let mut reader = BufReader::new(s.try_clone()?);
    let mut request = String::new();
    reader.read_line(&mut request)?;
    let mut user_agent = String::new();
    loop {
        let mut h = String::new();
        if reader.read_line(&mut h)? == 0 || h == "\r\n" {
            break;
        }
        if let Some((k, v)) = h.split_once(':') {
            if k.eq_ignore_ascii_case("user-agent") {
                user_agent = v.trim().to_string();
            }
        }
    }
    let path = request.split_whitespace().nth(1).unwrap_or("");
    let prefix = format!("/eol/{MISSION}/{MISSION}-E-");
    let number = path
        .strip_prefix(&prefix)
        .and_then(|r| r.strip_suffix(".JPG"))
        .and_then(|n| n.parse::<u64>().ok());
    let Some(number) = number else {
        return respond(&mut s, 400, "text/plain", b"bad path", "");
    };
    let attempt = {
        let mut log = log.lock().unwrap();
        log.user_agents.insert(user_agent);
        let a = log.attempts.entry(number).or_default();
        *a += 1;
        *a - 1
    };
    let body = content.get(&number).map(Vec::as_slice).unwrap_or_default();
    let html = b"<!DOCTYPE html><html><body>The archive is busy</body></html>";
    match plan(number, attempt) {
        Act::NotFound => respond(&mut s, 404, "text/html", b"<html>not found</html>", ""),
        Act::Status(code) => respond(&mut s, code, "text/html", html, ""),
        Act::Unavailable => respond(&mut s, 503, "text/html", html, "Retry-After: 1\r\n"),
        Act::Html => respond(&mut s, 200, "text/html; charset=utf-8", html, ""),
        Act::Serve => respond(&mut s, 200, "image/jpeg", body, ""),
        Act::Slow | Act::Delayed => {
            let wait = if plan(number, attempt) == Act::Slow {
                SLOW_S
            } else {
                DELAY_S
            };
            std::thread::sleep(Duration::from_secs_f64(wait));
            respond(&mut s, 200, "image/jpeg", body, "")
        }
        Act::Reset | Act::Truncate => {
            write_head(&mut s, 200, "image/jpeg", body.len(), "")?;
            s.write_all(&body[..body.len() / 2])?;
            s.flush()?;
            if plan(number, attempt) == Act::Reset {
                socket2::SockRef::from(&s).set_linger(Some(Duration::ZERO))?;
            } else {
                s.shutdown(std::net::Shutdown::Write)?;
            }
            Ok(())
        }
    }
}

fn write_head(
    s: &mut TcpStream,
    code: u16,
    ctype: &str,
    len: usize,
    extra: &str,
) -> std::io::Result<()> {
    write!(
        s,
        "HTTP/1.1 {code} X\r\nContent-Type: {ctype}\r\nContent-Length: {len}\r\nConnection: close\r\n{extra}\r\n"
    )
}

fn respond(
    s: &mut TcpStream,
    code: u16,
    ctype: &str,
    body: &[u8],
    extra: &str,
) -> std::io::Result<()> {
    write_head(s, code, ctype, body.len(), extra)?;
    s.write_all(body)?;
    s.flush()
}

fn options(server: &Server) -> DownloadOptions {
    DownloadOptions {
        url_template: server.template.clone(),
        jobs: 4,
        retries: RETRIES,
        backoff_s: 0.01,
        backoff_max_s: 0.05,
        timeout_s: TIMEOUT_S,
        seed: 1,
        ..Default::default()
    }
}

fn final_name(dir: &Path, n: u64) -> std::path::PathBuf {
    dir.join(format!("{MISSION}-E-{n}.JPG"))
}

fn part_files(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".part"))
        .collect()
}

fn numbers(r: &DownloadReport, f: impl Fn(&FrameOutcome) -> bool) -> Vec<u64> {
    r.frames
        .iter()
        .filter(|x| f(&x.outcome))
        .map(|x| x.number)
        .collect()
}

fn run(opts: &DownloadOptions, dir: &Path) -> DownloadReport {
    let mut seen = 0;
    let report = download_range(opts, MISSION, FIRST, LAST, dir, &mut |p| {
        seen += 1;
        assert_eq!((p.done, p.total), (seen, (LAST - FIRST + 1) as usize));
        true
    })
    .unwrap();
    assert_eq!(seen as u64, LAST - FIRST + 1, "one progress call per frame");
    report
}

#[test]
fn survives_every_failure_mode_and_downloads_everything_else() {
    let server = start_server();
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    std::fs::create_dir_all(&raw).unwrap();
    // Left by an interrupted earlier run: a truncated photo under its final
    // name, a complete one, and a stray .part of a frame that does not exist.
    let c112 = &server.content[&112];
    std::fs::write(final_name(&raw, 112), &c112[..c112.len() * 2 / 3]).unwrap();
    std::fs::write(final_name(&raw, 113), &server.content[&113]).unwrap();
    std::fs::write(raw.join(format!("{MISSION}-E-108.JPG.part")), b"junk").unwrap();

    let opts = options(&server);
    let report = run(&opts, &raw);
    println!("first run: {}", report.summary());

    assert_eq!(
        numbers(&report, |o| matches!(
            o,
            FrameOutcome::Missing { status: 404 }
        )),
        ABSENT
    );
    assert_eq!(
        numbers(&report, |o| matches!(o, FrameOutcome::Failed { .. })),
        BROKEN
    );
    assert_eq!(numbers(&report, |o| *o == FrameOutcome::Skipped), [113]);
    for r in &report.frames {
        match (&r.outcome, r.number) {
            (FrameOutcome::Failed { reason, attempts }, 110) => {
                assert_eq!(*attempts, RETRIES + 1);
                assert!(reason.contains("HTTP 500"), "{reason}");
            }
            (FrameOutcome::Failed { reason, attempts }, 111) => {
                assert_eq!(*attempts, RETRIES + 1);
                assert!(
                    reason.contains("not a JPEG") && reason.contains("text/html"),
                    "{reason}"
                );
            }
            (FrameOutcome::Downloaded { bytes, attempts }, n) => {
                let expected_attempts = match n {
                    101 | 104 => 3,
                    102 | 103 | 105 | 106 | 107 | 115 | 116 | 117 => 2,
                    118 => 4,
                    _ => 1,
                };
                assert_eq!(*attempts, expected_attempts, "frame {n}");
                assert_eq!(*bytes as usize, server.content[&n].len(), "frame {n}");
            }
            _ => {}
        }
    }
    // Every servable frame is on disk, complete and byte-identical.
    for (n, bytes) in server.content.iter() {
        if BROKEN.contains(n) {
            continue;
        }
        let got = std::fs::read(final_name(&raw, *n)).unwrap_or_default();
        assert!(
            got == *bytes,
            "frame {n}: {} of {} bytes",
            got.len(),
            bytes.len()
        );
    }
    // Nothing under the final name of missing or failed frames, no .part.
    for n in ABSENT.iter().chain(&BROKEN) {
        assert!(!final_name(&raw, *n).exists(), "frame {n}");
    }
    assert_eq!(part_files(&raw), Vec::<String>::new());
    // 404 is asked once, a broken frame retries+1 times, a complete file
    // not at all; the User-Agent names issgeo.
    assert_eq!(server.attempts(108), 1);
    assert_eq!(server.attempts(110), RETRIES + 1);
    assert_eq!(server.attempts(113), 0);
    let uas = server.log.lock().unwrap().user_agents.clone();
    assert!(uas.iter().all(|u| u.starts_with("issgeo/")), "{uas:?}");

    // Second run: every complete photo skipped without a request.
    let before = server.attempts(100);
    let again = run(&opts, &raw);
    println!("second run: {}", again.summary());
    let servable = server.content.len() - BROKEN.len();
    assert_eq!(
        (
            again.downloaded(),
            again.skipped(),
            again.missing(),
            again.failed()
        ),
        (0, servable, ABSENT.len(), BROKEN.len())
    );
    assert_eq!(server.attempts(100), before);
    assert!(!again.is_success());
    assert_eq!(part_files(&raw), Vec::<String>::new());
}

#[test]
fn cancelling_stops_early_and_leaves_no_partial_file() {
    let server = start_server();
    let dir = tempfile::tempdir().unwrap();
    let opts = DownloadOptions {
        jobs: 2,
        ..options(&server)
    };
    let e = download_range(&opts, MISSION, DELAYED_FROM, LAST, dir.path(), &mut |_| {
        false
    })
    .unwrap_err();
    assert!(matches!(e, issgeo::Error::Cancelled { .. }), "{e}");
    let files = std::fs::read_dir(dir.path()).unwrap().count();
    let total = (LAST - DELAYED_FROM + 1) as usize;
    // The frames in flight finish (at most two per worker race the flag),
    // no new ones start.
    assert!(
        (1..=2 * opts.jobs).contains(&files),
        "{files} of {total} frames downloaded after cancelling at the first"
    );
    assert_eq!(part_files(dir.path()), Vec::<String>::new());
}

#[test]
fn cli_downloads_summarises_and_fails_when_frames_fail() {
    let server = start_server();
    let dir = tempfile::tempdir().unwrap();
    let common = |first: &str, last: &str| -> Vec<String> {
        [
            "download",
            "--mission",
            MISSION,
            "--first",
            first,
            "--last",
            last,
            "--out",
            "raw",
            "--url",
            &server.template,
            "--jobs",
            "4",
            "--retries",
            "3",
            "--backoff-s",
            "0.01",
            "--backoff-max-s",
            "0.05",
            "--timeout-s",
            "1",
            "--quiet",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let args = common(&FIRST.to_string(), &LAST.to_string());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run_issgeo(&args, dir.path());
    println!("{}{}", out.stdout, out.stderr);
    assert!(!out.success, "two frames fail: the exit code says so");
    assert_eq!(out.code, Some(1));
    let servable = server.content.len() - BROKEN.len();
    assert!(
        out.stdout.contains(&format!("downloaded {servable} "))
            && out.stdout.contains("skipped 0, missing 2, failed 2"),
        "{}",
        out.stdout
    );
    assert!(
        out.stdout
            .contains("missing (not on the server): 108-109 (404)")
    );
    assert!(
        out.stdout
            .contains("failed 110 after 4 attempt(s): HTTP 500")
    );
    assert!(
        out.stderr.contains("2 of 40 frames failed"),
        "{}",
        out.stderr
    );
    let raw = dir.path().join("raw");
    for (n, bytes) in server.content.iter() {
        if !BROKEN.contains(n) {
            assert!(
                std::fs::read(final_name(&raw, *n)).unwrap() == *bytes,
                "{n}"
            );
        }
    }
    assert_eq!(part_files(&raw), Vec::<String>::new());

    // A range without broken frames: everything skipped, exit code 0.
    let args = common("112", "107");
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run_issgeo(&args, dir.path());
    assert!(
        !out.success && out.stderr.contains("first"),
        "{}",
        out.stderr
    );
    let args = common("100", "107");
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run_issgeo(&args, dir.path());
    assert!(out.success, "{}{}", out.stdout, out.stderr);
    assert!(
        out.stdout.contains("downloaded 0 (0.0 MB")
            && out.stdout.contains("skipped 8, missing 0, failed 0"),
        "{}",
        out.stdout
    );

    // A bad template is refused with its key.
    let mut args = common("100", "101");
    let i = args.iter().position(|a| a == "--url").unwrap();
    args[i + 1] = "http://x/{mission}/{number}.JPG".into();
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run_issgeo(&args, dir.path());
    assert!(
        !out.success && out.stderr.contains("download.url_template"),
        "{}",
        out.stderr
    );
}
