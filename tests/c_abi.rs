//! The C ABI seen from C and C++: the generated header is fresh and compiles
//! alone (C99 and C++17, twice included, all warnings as errors); real C
//! programs are linked against libissgeo.so and libissgeo.a and run, the
//! shared one under valgrind.

use std::path::{Path, PathBuf};
use std::process::Command;

use issgeo_suite::{data, ffi_lib_dir, profile_dir, repo_root, run_ok};

const STRICT: &[&str] = &["-Wall", "-Wextra", "-Werror", "-pedantic"];

fn include_dir() -> PathBuf {
    repo_root().join("include")
}

fn static_link_flags() -> Vec<String> {
    // From `cargo rustc -p issgeo-ffi --release --crate-type staticlib -- --print native-static-libs`,
    // plus GDAL (a system library of the engine) and the C++ runtime it needs.
    [
        "-lgdal",
        "-lstdc++",
        "-lgcc_s",
        "-lutil",
        "-lrt",
        "-lpthread",
        "-lm",
        "-ldl",
        "-lc",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn compile_c(src: &Path, out: &Path, link: &[String]) {
    let mut cmd = Command::new("gcc");
    cmd.arg("-std=c99")
        .args(STRICT)
        .arg("-g")
        .arg("-I")
        .arg(include_dir())
        .arg(src)
        .arg("-o")
        .arg(out)
        .args(link);
    run_ok(&mut cmd, &format!("gcc {}", src.display()));
}

fn shared_link(lib: &Path) -> Vec<String> {
    vec![
        format!("-L{}", lib.display()),
        "-l:libissgeo.so".into(),
        format!("-Wl,-rpath,{}", lib.display()),
        "-lm".into(),
    ]
}

#[test]
fn header_is_what_cbindgen_generates() {
    let target = profile_dir().parent().unwrap().join("gen-header");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(repo_root())
        .args([
            "run",
            "--release",
            "--quiet",
            "--manifest-path",
            "tools/gen-header/Cargo.toml",
            "--target-dir",
        ])
        .arg(&target)
        .args(["--", "--check"]);
    run_ok(
        &mut cmd,
        "gen-header --check (regenerate with: cargo run --manifest-path tools/gen-header/Cargo.toml)",
    );
}

#[test]
fn header_compiles_alone_as_c99_and_cpp17() {
    let dir = tempfile::tempdir().unwrap();
    let tu = dir.path().join("tu.c");
    std::fs::write(
        &tu,
        "#include \"issgeo.h\"\n#include \"issgeo.h\"\nint main(void) { return ISSGEO_OK; }\n",
    )
    .unwrap();
    let mut c = Command::new("gcc");
    c.args(["-std=c99", "-fsyntax-only"])
        .args(STRICT)
        .arg("-I")
        .arg(include_dir())
        .arg(&tu);
    run_ok(&mut c, "gcc -std=c99 on the header");
    let tucpp = dir.path().join("tu.cpp");
    std::fs::write(
        &tucpp,
        "#include \"issgeo.h\"\n#include \"issgeo.h\"\nint main() { return ISSGEO_OK; }\n",
    )
    .unwrap();
    let mut cpp = Command::new("g++");
    cpp.args(["-std=c++17", "-fsyntax-only"])
        .args(STRICT)
        .arg("-I")
        .arg(include_dir())
        .arg(&tucpp);
    run_ok(&mut cpp, "g++ -std=c++17 on the header");
}

#[test]
fn version_from_shared_and_static_library() {
    let lib = ffi_lib_dir();
    let dir = tempfile::tempdir().unwrap();
    let src = repo_root().join("tests/c/version.c");
    let shared = dir.path().join("version_shared");
    compile_c(&src, &shared, &shared_link(lib));
    let out = run_ok(&mut Command::new(&shared), "version (shared)");
    assert_eq!(out.trim(), env!("CARGO_PKG_VERSION"));
    let stat = dir.path().join("version_static");
    let mut link = vec![lib.join("libissgeo.a").display().to_string()];
    link.extend(static_link_flags());
    compile_c(&src, &stat, &link);
    let out = run_ok(&mut Command::new(&stat), "version (static)");
    assert_eq!(out.trim(), env!("CARGO_PKG_VERSION"));
}

/// A small texture for the C program (valgrind makes big decodes slow).
fn small_texture(dir: &Path) -> PathBuf {
    let img = image::open(data("textures/BlackMarble_VIIRS_4096x2048.jpg")).unwrap();
    let small = img.resize_exact(1024, 512, image::imageops::FilterType::Triangle);
    let p = dir.join("night_1024x512.png");
    small.save(&p).unwrap();
    p
}

#[test]
fn whole_api_from_c_shared_under_valgrind_and_static() {
    let lib = ffi_lib_dir();
    let dir = tempfile::tempdir().unwrap();
    let tex = small_texture(dir.path());
    let src = repo_root().join("tests/c/api_smoke.c");
    // A minimal experiment for the pipeline's cancellation path.
    let exp = dir.path().join("exp");
    std::fs::create_dir_all(exp.join("raw")).unwrap();
    std::fs::copy(
        data("photos/ISS053-E-13244.JPG"),
        exp.join("raw/ISS053-E-13244.JPG"),
    )
    .unwrap();
    std::fs::write(
        exp.join("exp.toml"),
        format!(
            "[experiment]\nmission = \"ISS053\"\n[orbit]\ntle = [\"{}\"]\n",
            data("tle").display()
        ),
    )
    .unwrap();
    let args = [
        data("tle").display().to_string(),
        data("photos/ISS053-E-13244.JPG").display().to_string(),
        tex.display().to_string(),
        exp.display().to_string(),
    ];

    let stat = dir.path().join("api_static");
    let mut link = vec![lib.join("libissgeo.a").display().to_string()];
    link.extend(static_link_flags());
    compile_c(&src, &stat, &link);
    let out = run_ok(Command::new(&stat).args(&args), "api_smoke (static)");
    assert!(out.contains("all C API checks passed"), "{out}");

    let shared = dir.path().join("api_shared");
    compile_c(&src, &shared, &shared_link(lib));
    let out = run_ok(Command::new(&shared).args(&args), "api_smoke (shared)");
    assert!(out.contains("all C API checks passed"), "{out}");

    // Memory errors and definite leaks fail the run; thread pools that live
    // until exit are "still reachable"/"possibly lost", not errors.
    let out = run_ok(
        Command::new("valgrind")
            .args([
                "--quiet",
                "--error-exitcode=99",
                "--leak-check=full",
                "--errors-for-leak-kinds=definite",
                "--show-leak-kinds=definite",
            ])
            .arg(&shared)
            .args(&args),
        "valgrind api_smoke (shared)",
    );
    assert!(out.contains("all C API checks passed"), "{out}");
}

/// The pipeline from C (`issgeo_pipeline_run`): progress, cancellation,
/// error paths, on a 2-frame synthetic experiment with a known pointing (no
/// search) so that it stays short. Not under valgrind: the learned matcher
/// would take many minutes there; the rest of the API is run under valgrind
/// above.
#[test]
fn pipeline_from_c_with_progress_and_cancellation() {
    let dir = tempfile::tempdir().unwrap();
    let exp = dir.path().join("exp");
    let o = issgeo_suite::run_issgeo(
        &[
            "synth",
            exp.to_str().unwrap(),
            "--frames",
            "2",
            "--size",
            "480x320",
        ],
        dir.path(),
    );
    assert!(o.success, "{}{}", o.stdout, o.stderr);
    let cfg = std::fs::read_to_string(exp.join("exp.toml")).unwrap();
    // One pass (no clock fit) at the true pointing.
    let cfg = cfg.replace("estimate_clock = true", "estimate_clock = false")
        + "\n[orientation]\nrefine = false\nyaw_deg = -40.0\npitch_deg = 50.0\nroll_deg = 0.0\n";
    std::fs::write(exp.join("exp.toml"), cfg).unwrap();
    let lib = ffi_lib_dir();
    let exe = dir.path().join("pipeline_run");
    compile_c(
        &repo_root().join("tests/c/pipeline_run.c"),
        &exe,
        &shared_link(lib),
    );
    let out = run_ok(Command::new(&exe).arg(&exp), "pipeline_run");
    assert!(out.contains("pipeline C API checks passed"), "{out}");
    assert!(exp.join("geo/ISS999-E-000001_rect.tif").exists());
    let status: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(exp.join("status.json")).unwrap()).unwrap();
    assert!(status["frames"]["ISS999-E-000002"].is_object(), "{status}");
}
