//! Helpers for tests that read the large real data set in `../shared/data`
//! (beside the repository). Not part of the stable API.
//!
//! Policy: such tests run whenever the folder exists; when it is missing they
//! **fail** in CI (`CI=true`) and elsewhere print a one-line notice and skip.

use std::path::PathBuf;

/// The root of the shared data set: `$ISSGEO_SHARED_DATA`, or
/// `<repository>/../shared/data`.
pub fn shared_data_root() -> PathBuf {
    if let Some(p) = std::env::var_os("ISSGEO_SHARED_DATA") {
        return PathBuf::from(p);
    }
    repo_root().join("..").join("shared").join("data")
}

/// The repository root (the folder holding the workspace Cargo.toml).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A file or folder of the shared data set, or `None` (after a one-line
/// notice on stderr) when the data set is absent outside CI.
///
/// # Panics
/// When the data set is absent and `CI=true`: CI must have it.
pub fn shared_data(rel: &str) -> Option<PathBuf> {
    let p = shared_data_root().join(rel);
    if p.exists() {
        return Some(p);
    }
    if std::env::var("CI").map(|v| v == "true").unwrap_or(false) {
        panic!(
            "CI=true but the shared data file {} is missing",
            p.display()
        );
    }
    eprintln!("notice: skipping, shared data not found: {}", p.display());
    None
}

/// A file under the repository's own `data/` folder (always present).
pub fn repo_data(rel: &str) -> PathBuf {
    repo_root().join("data").join(rel)
}

/// One step of splitmix64: the small deterministic generator the tests and
/// benches share (no global state; the caller owns `state`).
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut x = *state;
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// `n` splitmix64 values in [0, 1) as f64 (53-bit mantissa), deterministic for a seed.
pub fn uniform_f64(n: usize, seed: u64) -> Vec<f64> {
    let mut z = seed;
    (0..n)
        .map(|_| (splitmix64(&mut z) >> 11) as f64 / (1u64 << 53) as f64)
        .collect()
}

/// `n` splitmix64 values in [0, 1) as f32 (24-bit mantissa), deterministic for a seed.
pub fn uniform_f32(n: usize, seed: u64) -> Vec<f32> {
    let mut z = seed;
    (0..n)
        .map(|_| (splitmix64(&mut z) >> 40) as f32 / (1u64 << 24) as f32)
        .collect()
}
