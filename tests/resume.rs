//! `issgeo run` is resumable and deterministic (issues "pipeline" and
//! "hostile input"): a run killed with SIGKILL at three points (in the
//! first match pass, in the second simulate pass, in georef) and then rerun
//! gives byte-identical files to an uninterrupted run, and a run on one
//! thread gives byte-identical files to one on two threads.
//!
//! The experiment is a small synthetic timelapse (2 frames of 640×426, the
//! clock offset estimated, so both passes of the match run) with a fixed
//! pointing, to keep the test short.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use issgeo_suite::{issgeo_bin, run_issgeo};

/// Every copy of the experiment is a folder named `exp` (the report names
/// its folder).
///
/// Every file under `root` (relative path → bytes), except the status
/// lock; the experiment's own path inside files (the geolocation VRTs name
/// their arrays by absolute path) is replaced by `<EXP>`.
fn snapshot(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let root_str = root.to_str().unwrap().as_bytes().to_vec();
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if !p.to_string_lossy().ends_with(".lock") {
                let bytes = std::fs::read(&p).unwrap();
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    replace(&bytes, &root_str, b"<EXP>"),
                );
            }
        }
    }
    out
}

fn replace(hay: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(hay.len());
    let mut i = 0;
    while i < hay.len() {
        if hay[i..].starts_with(from) {
            out.extend_from_slice(to);
            i += from.len();
        } else {
            out.push(hay[i]);
            i += 1;
        }
    }
    out
}

fn assert_same(a: &BTreeMap<PathBuf, Vec<u8>>, b: &BTreeMap<PathBuf, Vec<u8>>, what: &str) {
    let ka: Vec<_> = a.keys().collect();
    let kb: Vec<_> = b.keys().collect();
    assert_eq!(ka, kb, "{what}: different sets of files");
    for (k, v) in a {
        assert!(
            v == &b[k],
            "{what}: {} differs ({} vs {} bytes)",
            k.display(),
            v.len(),
            b[k].len()
        );
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dest = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dest);
        } else {
            std::fs::copy(&p, &dest).unwrap();
        }
    }
}

fn run(exp: &Path, jobs: &str, cwd: &Path) {
    let o = run_issgeo(&["--jobs", jobs, "run", exp.to_str().unwrap()], cwd);
    assert!(o.success, "run failed:\n{}\n{}", o.stdout, o.stderr);
}

#[test]
fn killed_runs_resume_to_identical_files_and_thread_count_does_not_matter() {
    let dir = tempfile::tempdir().unwrap();
    let pristine = dir.path().join("pristine");
    let o = run_issgeo(
        &[
            "synth",
            pristine.to_str().unwrap(),
            "--frames",
            "2",
            "--size",
            "640x426",
        ],
        dir.path(),
    );
    assert!(o.success, "{}", o.stderr);
    let mut toml = std::fs::read_to_string(pristine.join("exp.toml")).unwrap();
    toml.push_str(
        "\n[orientation]\nrefine = false\nyaw_deg = -40.0\npitch_deg = 50.0\nroll_deg = 0.0\n\n\
         [matcher]\nlong_side = 640\n",
    );
    std::fs::write(pristine.join("exp.toml"), toml).unwrap();

    // Uninterrupted, two threads: the reference.
    let reference = dir.path().join("reference/exp");
    copy_dir(&pristine, &reference);
    run(&reference, "2", dir.path());
    let want = snapshot(&reference);
    for f in ["clock.json", "status.json", "geo/ISS999-E-000002_rect.tif"] {
        assert!(want.contains_key(Path::new(f)), "{f} missing");
    }
    // A rerun of a finished run changes nothing.
    run(&reference, "2", dir.path());
    assert_same(&want, &snapshot(&reference), "rerun of a finished run");

    // One thread: the same bytes.
    let one = dir.path().join("one-thread/exp");
    copy_dir(&pristine, &one);
    run(&one, "1", dir.path());
    assert_same(&want, &snapshot(&one), "1 thread vs 2 threads");

    // Killed after the k-th progress line (+ a delay, to land inside a
    // step), then rerun.
    for (k, delay_ms) in [(6usize, 300u64), (10, 200), (15, 100)] {
        let exp = dir.path().join(format!("killed-{k}/exp"));
        copy_dir(&pristine, &exp);
        let mut child = Command::new(issgeo_bin())
            .args(["--jobs", "2", "run", exp.to_str().unwrap()])
            .current_dir(dir.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let mut seen = Vec::new();
        while seen.len() < k {
            match lines.next() {
                Some(Ok(l)) => seen.push(l),
                _ => break,
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        child.kill().unwrap(); // SIGKILL
        let st = child.wait().unwrap();
        println!(
            "kill after line {k} (+{delay_ms} ms): {:?}, last line {:?}",
            st,
            seen.last()
        );
        run(&exp, "2", dir.path());
        assert_same(&want, &snapshot(&exp), &format!("killed after line {k}"));
    }
}
