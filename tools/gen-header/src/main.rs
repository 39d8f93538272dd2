//! `cargo run --manifest-path tools/gen-header/Cargo.toml` rewrites
//! include/issgeo.h from the ffi crate; with `--check` it exits 1 when the
//! committed header differs from what cbindgen generates now.

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let check = std::env::args().any(|a| a == "--check");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let ffi = root.join("ffi");
    let header = root.join("include/issgeo.h");
    let config = match cbindgen::Config::from_file(ffi.join("cbindgen.toml")) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("gen-header: {e}");
            return ExitCode::from(2);
        }
    };
    let bindings = match cbindgen::Builder::new().with_crate(&ffi).with_config(config).generate() {
        Ok(b) => b,
        Err(e) => {
            eprintln!("gen-header: cbindgen failed: {e}");
            return ExitCode::from(2);
        }
    };
    let mut text = Vec::new();
    bindings.write(&mut text);
    if check {
        let current = std::fs::read(&header).unwrap_or_default();
        if current != text {
            eprintln!("gen-header: {} is stale; run: cargo run --manifest-path tools/gen-header/Cargo.toml", header.display());
            return ExitCode::from(1);
        }
        println!("gen-header: {} is up to date", header.display());
    } else if let Err(e) = std::fs::write(&header, &text) {
        eprintln!("gen-header: writing {}: {e}", header.display());
        return ExitCode::from(2);
    }
    ExitCode::SUCCESS
}
