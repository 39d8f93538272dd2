//! Packaging of the C library and its non-C consumers: `make install` into a
//! prefix (and a DESTDIR stage), C clients built with nothing but
//! `pkg-config` (shared and static), the exported symbols against the
//! header, and the Python `ctypes` module run by the system Python.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use issgeo_suite::{data, ffi_lib_dir, profile_dir, repo_root, run_ok};

const STRICT: &[&str] = &["-Wall", "-Wextra", "-Werror", "-pedantic"];
const VERSION: &str = env!("CARGO_PKG_VERSION");

/// `make TARGET VARS...` at the repository root, with the same cargo and
/// target directory as this test.
fn make(target: &str, vars: &[(&str, &Path)]) -> String {
    let target_dir = profile_dir().parent().unwrap().to_path_buf();
    let mut cmd = Command::new("make");
    cmd.arg("-C")
        .arg(repo_root())
        .arg(target)
        .env("CARGO_TARGET_DIR", &target_dir)
        .env_remove("MAKEFLAGS");
    for (k, v) in vars {
        cmd.arg(format!("{k}={}", v.display()));
    }
    run_ok(&mut cmd, &format!("make {target}"))
}

fn installed_files(root: &Path) -> [PathBuf; 4] {
    [
        root.join("include/issgeo.h"),
        root.join("lib/libissgeo.so"),
        root.join("lib/libissgeo.a"),
        root.join("lib/pkgconfig/issgeo.pc"),
    ]
}

fn pkg_config(pc_dir: &Path, args: &[&str]) -> Vec<String> {
    let out = run_ok(
        Command::new("pkg-config")
            .args(args)
            .env("PKG_CONFIG_PATH", pc_dir),
        &format!("pkg-config {args:?}"),
    );
    out.split_whitespace().map(str::to_string).collect()
}

fn gcc(src: &Path, exe: &Path, flags: &[String]) {
    let mut cmd = Command::new("gcc");
    cmd.arg("-std=c99")
        .args(STRICT)
        .arg(src)
        .arg("-o")
        .arg(exe)
        .args(flags);
    run_ok(&mut cmd, &format!("gcc {} {flags:?}", src.display()));
}

fn needed_libs(exe: &Path) -> Vec<String> {
    let out = run_ok(Command::new("readelf").arg("-d").arg(exe), "readelf -d");
    out.lines()
        .filter(|l| l.contains("(NEEDED)"))
        .filter_map(|l| l.split('[').nth(1))
        .map(|s| s.trim_end_matches(']').to_string())
        .collect()
}

#[test]
fn make_install_then_pkg_config_clients_shared_and_static() {
    let dir = tempfile::tempdir().unwrap();
    let prefix = dir.path().join("prefix");
    make("install", &[("PREFIX", &prefix)]);
    for f in installed_files(&prefix) {
        assert!(f.is_file(), "{} not installed", f.display());
    }
    assert_eq!(
        std::fs::read(prefix.join("include/issgeo.h")).unwrap(),
        std::fs::read(repo_root().join("include/issgeo.h")).unwrap(),
        "installed header differs from include/issgeo.h"
    );
    let pc_dir = prefix.join("lib/pkgconfig");
    assert_eq!(pkg_config(&pc_dir, &["--modversion", "issgeo"]), [VERSION]);
    let libdir = prefix.join("lib");
    assert_eq!(
        pkg_config(&pc_dir, &["--variable=libdir", "issgeo"]),
        [libdir.display().to_string()]
    );

    let src = repo_root().join("tests/c/install_client.c");
    // Shared: exactly `pkg-config --cflags --libs issgeo`; the loader finds
    // the installed library through LD_LIBRARY_PATH.
    let shared = dir.path().join("client_shared");
    gcc(
        &src,
        &shared,
        &pkg_config(&pc_dir, &["--cflags", "--libs", "issgeo"]),
    );
    assert!(
        needed_libs(&shared).iter().any(|l| l == "libissgeo.so"),
        "{:?}",
        needed_libs(&shared)
    );
    let ldd = run_ok(
        Command::new("ldd")
            .arg(&shared)
            .env("LD_LIBRARY_PATH", &libdir),
        "ldd client_shared",
    );
    let resolved = ldd
        .lines()
        .find(|l| l.contains("libissgeo.so"))
        .unwrap_or_default();
    assert!(
        resolved.contains(&libdir.join("libissgeo.so").display().to_string()),
        "libissgeo.so resolves to: {resolved}"
    );
    let out = run_ok(
        Command::new(&shared)
            .arg(VERSION)
            .env("LD_LIBRARY_PATH", &libdir),
        "client_shared",
    );
    println!("shared client:\n{out}");
    assert!(out.contains("install client checks passed"), "{out}");

    // Static: `pkg-config --static --libs issgeo`, with -lissgeo taken from
    // the archive (the linker prefers the .so next to it otherwise).
    let mut flags = pkg_config(&pc_dir, &["--cflags", "issgeo"]);
    let libs = pkg_config(&pc_dir, &["--static", "--libs", "issgeo"]);
    assert!(libs.iter().any(|f| f == "-lgdal"), "{libs:?}");
    assert!(libs.iter().any(|f| f == "-lstdc++"), "{libs:?}");
    flags.extend(libs.into_iter().map(|f| {
        if f == "-lissgeo" {
            "-l:libissgeo.a".to_string()
        } else {
            f
        }
    }));
    let stat = dir.path().join("client_static");
    gcc(&src, &stat, &flags);
    let needed = needed_libs(&stat);
    assert!(
        !needed.iter().any(|l| l.contains("issgeo")),
        "static client still needs {needed:?}"
    );
    let out = run_ok(Command::new(&stat).arg(VERSION), "client_static");
    assert!(out.contains("install client checks passed"), "{out}");

    // The Python module, copied away from the repository, finds the
    // installed library through the system loader, then next to itself.
    let module_dir = dir.path().join("plugin");
    std::fs::create_dir(&module_dir).unwrap();
    std::fs::copy(
        repo_root().join("examples/python/issgeo.py"),
        module_dir.join("issgeo.py"),
    )
    .unwrap();
    let probe = "import issgeo\n\
        maps = [l.split()[-1] for l in open('/proc/self/maps') if 'libissgeo' in l]\n\
        print(issgeo.library_path, sorted(set(maps))[0], issgeo.version())\n";
    let python = |extra_env: Option<(&str, &Path)>| {
        let mut cmd = Command::new(python3());
        cmd.args(["-B", "-c", probe])
            .current_dir(&module_dir)
            .env_remove("ISSGEO_LIB")
            .env_remove("CARGO_TARGET_DIR");
        if let Some((k, v)) = extra_env {
            cmd.env(k, v);
        }
        run_ok(&mut cmd, "python3 -c 'import issgeo'")
    };
    let installed_so = libdir.join("libissgeo.so").display().to_string();
    let out = python(Some(("LD_LIBRARY_PATH", &libdir)));
    assert_eq!(
        out.split_whitespace().collect::<Vec<_>>(),
        ["libissgeo.so", installed_so.as_str(), VERSION],
        "through the loader"
    );
    std::os::unix::fs::symlink(libdir.join("libissgeo.so"), module_dir.join("libissgeo.so"))
        .unwrap();
    let beside = module_dir.join("libissgeo.so").display().to_string();
    let out = python(None);
    assert_eq!(
        out.split_whitespace().next(),
        Some(beside.as_str()),
        "next to the module: {out}"
    );

    make("uninstall", &[("PREFIX", &prefix)]);
    for f in installed_files(&prefix) {
        assert!(!f.exists(), "{} left after uninstall", f.display());
    }
}

#[test]
fn destdir_install_strip_is_staged_and_names_the_final_prefix() {
    let dir = tempfile::tempdir().unwrap();
    let stage = dir.path().join("stage");
    let prefix = Path::new("/opt/issgeo-test-prefix");
    make("install-strip", &[("PREFIX", prefix), ("DESTDIR", &stage)]);
    assert!(!prefix.exists(), "DESTDIR install wrote to the real prefix");
    let root = stage.join(prefix.strip_prefix("/").unwrap());
    for f in installed_files(&root) {
        assert!(f.is_file(), "{} not staged", f.display());
    }
    let pc = std::fs::read_to_string(root.join("lib/pkgconfig/issgeo.pc")).unwrap();
    assert!(
        pc.contains(&format!("prefix={}\n", prefix.display())),
        "{pc}"
    );
    assert!(pc.contains(&format!("Version: {VERSION}\n")), "{pc}");
    assert!(!pc.contains('@'), "unfilled template variable in:\n{pc}");
    let so = root.join("lib/libissgeo.so");
    let sections = run_ok(Command::new("readelf").arg("-S").arg(&so), "readelf -S");
    assert!(
        !sections.contains(".debug_"),
        "install-strip left debug sections"
    );
    println!(
        "install-strip: libissgeo.so {:.1} MB, libissgeo.a {:.1} MB",
        file_size_mb(&so),
        file_size_mb(&root.join("lib/libissgeo.a"))
    );

    // The staged files work where they are: pkg-config with the stage as
    // sysroot, the stripped library still exports the API.
    let src = repo_root().join("tests/c/install_client.c");
    let exe = dir.path().join("client_staged");
    let out = run_ok(
        Command::new("pkg-config")
            .args(["--cflags", "--libs", "issgeo"])
            .env("PKG_CONFIG_PATH", root.join("lib/pkgconfig"))
            .env("PKG_CONFIG_SYSROOT_DIR", &stage),
        "pkg-config with a sysroot",
    );
    let flags: Vec<String> = out.split_whitespace().map(str::to_string).collect();
    gcc(&src, &exe, &flags);
    let out = run_ok(
        Command::new(&exe)
            .arg(VERSION)
            .env("LD_LIBRARY_PATH", root.join("lib")),
        "client against the staged, stripped library",
    );
    assert!(out.contains("install client checks passed"), "{out}");

    make("uninstall", &[("PREFIX", prefix), ("DESTDIR", &stage)]);
    for f in installed_files(&root) {
        assert!(!f.exists(), "{} left after uninstall", f.display());
    }
}

/// Names of the functions declared in a C header (comments removed).
fn header_functions(header: &str) -> BTreeSet<String> {
    let mut code = String::new();
    let mut rest = header;
    while let Some(i) = rest.find("/*") {
        code.push_str(&rest[..i]);
        rest = rest[i..].find("*/").map_or("", |j| &rest[i + j + 2..]);
    }
    code.push_str(rest);
    let code: String = code
        .lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n");
    let mut names = BTreeSet::new();
    for (i, _) in code.match_indices("issgeo_") {
        let ident: String = code[i..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        let after = code[i + ident.len()..].trim_start();
        if after.starts_with('(') {
            names.insert(ident);
        }
    }
    names
}

fn file_size_mb(p: &Path) -> f64 {
    std::fs::metadata(p).unwrap().len() as f64 / 1e6
}

#[test]
fn exported_symbols_are_exactly_the_header_functions() {
    let lib = ffi_lib_dir().join("libissgeo.so");
    let header = std::fs::read_to_string(repo_root().join("include/issgeo.h")).unwrap();
    let declared = header_functions(&header);
    assert!(declared.contains("issgeo_version") && declared.contains("issgeo_tps_free"));

    let nm = run_ok(
        Command::new("nm").args(["-D", "--defined-only"]).arg(&lib),
        "nm -D --defined-only libissgeo.so",
    );
    let mut exported = BTreeSet::new();
    let mut others = Vec::new();
    for line in nm.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let (kind, name) = match f.as_slice() {
            [_, k, n] => (*k, *n),
            _ => continue,
        };
        if kind == "T" && name.starts_with("issgeo_") {
            exported.insert(name.to_string());
        } else {
            others.push(line.to_string());
        }
    }
    println!("nm -D --defined-only {}:\n{nm}", lib.display());
    assert!(
        others.is_empty(),
        "exported beyond the issgeo_* functions (Rust symbols leak?):\n{}",
        others.join("\n")
    );
    let missing: Vec<_> = declared.difference(&exported).collect();
    let undeclared: Vec<_> = exported.difference(&declared).collect();
    assert!(missing.is_empty(), "declared, not exported: {missing:?}");
    assert!(
        undeclared.is_empty(),
        "exported, not declared: {undeclared:?}"
    );

    let dir = tempfile::tempdir().unwrap();
    let stripped = dir.path().join("libissgeo.so");
    run_ok(
        Command::new("strip")
            .arg("--strip-debug")
            .arg(&lib)
            .arg("-o")
            .arg(&stripped),
        "strip --strip-debug",
    );
    println!(
        "{} exported functions, all declared in include/issgeo.h",
        exported.len()
    );
    println!(
        "libissgeo.so {:.1} MB ({:.1} MB with --strip-debug), libissgeo.a {:.1} MB; release profile with line tables",
        file_size_mb(&lib),
        file_size_mb(&stripped),
        file_size_mb(&ffi_lib_dir().join("libissgeo.a")),
    );
    println!("libissgeo.so needs: {:?}", needed_libs(&lib));
}

/// The system Python (Debian's), else the first `python3` on PATH.
fn python3() -> PathBuf {
    let system = PathBuf::from("/usr/bin/python3");
    if system.is_file() {
        system
    } else {
        PathBuf::from("python3")
    }
}

#[test]
fn python_ctypes_module_against_the_built_library() {
    let lib = ffi_lib_dir().join("libissgeo.so");
    let dir = tempfile::tempdir().unwrap();
    // A small texture, made as in tests/c_abi.rs.
    let img = image::open(data("textures/BlackMarble_VIIRS_4096x2048.jpg")).unwrap();
    let small = img.resize_exact(1024, 512, image::imageops::FilterType::Triangle);
    let tex = dir.path().join("night_1024x512.png");
    small.save(&tex).unwrap();

    let out = run_ok(
        Command::new(python3())
            .arg("-B")
            .arg(repo_root().join("examples/python/test_issgeo.py"))
            .env("ISSGEO_LIB", &lib)
            .env("ISSGEO_TEST_TLE", data("tle"))
            .env("ISSGEO_TEST_PHOTO", data("photos/ISS053-E-13244.JPG"))
            .env("ISSGEO_TEST_TEXTURE", &tex)
            .env("ISSGEO_TEST_VERSION", VERSION),
        "python3 examples/python/test_issgeo.py",
    );
    println!("{out}");
    assert!(out.contains("all Python API checks passed"), "{out}");
}
