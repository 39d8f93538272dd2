//! The C ABI seen from C: compile real C programs against include/issgeo.h and
//! link them against the built libissgeo.so and libissgeo.a.

use std::path::Path;
use std::process::Command;

use issgeo_suite::{ffi_lib_dir, repo_root};

fn compile(src: &Path, out: &Path, link: &[&str]) {
    let include = repo_root().join("include");
    let status = Command::new("gcc")
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"])
        .arg("-I")
        .arg(&include)
        .arg(src)
        .arg("-o")
        .arg(out)
        .args(link)
        .status()
        .expect("running gcc");
    assert!(status.success(), "gcc failed for {}", src.display());
}

#[test]
fn version_from_shared_and_static_library() {
    let lib = ffi_lib_dir();
    let dir = tempfile::tempdir().unwrap();
    let src = repo_root().join("tests/c/version.c");

    let shared = dir.path().join("version_shared");
    compile(
        &src,
        &shared,
        &[
            &format!("-L{}", lib.display()),
            "-l:libissgeo.so",
            &format!("-Wl,-rpath,{}", lib.display()),
        ],
    );
    let o = Command::new(&shared).output().unwrap();
    assert!(o.status.success());
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        env!("CARGO_PKG_VERSION")
    );

    let stat = dir.path().join("version_static");
    let a = lib.join("libissgeo.a");
    compile(
        &src,
        &stat,
        &[
            a.to_str().unwrap(),
            "-lgdal",
            "-lstdc++",
            "-lgcc_s",
            "-lutil",
            "-lrt",
            "-lpthread",
            "-lm",
            "-ldl",
            "-lc",
        ],
    );
    let o = Command::new(&stat).output().unwrap();
    assert!(o.status.success());
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        env!("CARGO_PKG_VERSION")
    );
}
