//! Shared helpers of the integration tests (`tests/*.rs`).
//!
//! The integration tests run the real `issgeo` binary and real C programs,
//! so they first build those artefacts with the same cargo and profile as
//! the test itself (a no-op when they are up to date).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `target/<profile>` of the running test executable.
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test>-<hash>
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_path_buf()
}

fn cargo_build(args: &[&str]) {
    let profile = profile_dir();
    let target_dir = profile.parent().expect("target dir").to_path_buf();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(repo_root())
        .arg("build")
        .args(args)
        .env("CARGO_TARGET_DIR", &target_dir);
    if profile.file_name().is_some_and(|n| n == "release") {
        cmd.arg("--release");
    }
    let status = cmd.status().expect("running cargo build");
    assert!(status.success(), "cargo build {args:?} failed");
}

/// Path of the `issgeo` binary, built on first use.
pub fn issgeo_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        cargo_build(&["-p", "issgeo", "--bin", "issgeo"]);
        profile_dir().join("issgeo")
    })
}

/// Folder holding `libissgeo.so` and `libissgeo.a`, built on first use.
pub fn ffi_lib_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        cargo_build(&["-p", "issgeo-ffi"]);
        profile_dir()
    })
}

/// Output of a command: status, stdout, stderr as text.
pub struct Output {
    pub success: bool,
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

/// Run the `issgeo` binary with `args` in `cwd`.
pub fn run_issgeo(args: &[&str], cwd: &Path) -> Output {
    let o = Command::new(issgeo_bin())
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("running issgeo");
    Output {
        success: o.status.success(),
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

/// A bundled fixture under `data/`.
pub fn data(rel: &str) -> PathBuf {
    repo_root().join("data").join(rel)
}

/// A file of the shared data set beside the repository (see `issgeo::testing`).
pub fn shared_data(rel: &str) -> Option<PathBuf> {
    issgeo::testing::shared_data(rel)
}

/// An RGBA GeoTIFF (as `georef` writes it) read back with GDAL: the image
/// and its north-up grid.
pub fn read_rgba_geotiff(path: &Path) -> (image::RgbaImage, issgeo::warp::GeoGrid) {
    let ds = gdal::Dataset::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(ds.raster_count(), 4, "{}: RGB + alpha", path.display());
    let gt = ds.geo_transform().expect("geotransform");
    let (w, h) = ds.raster_size();
    let bands: Vec<Vec<u8>> = (1..=4)
        .map(|b| {
            ds.rasterband(b)
                .expect("band")
                .read_as::<u8>((0, 0), (w, h), (w, h), None)
                .expect("read band")
                .data()
                .to_vec()
        })
        .collect();
    let rgba = image::RgbaImage::from_fn(w as u32, h as u32, |x, y| {
        let k = y as usize * w + x as usize;
        image::Rgba([bands[0][k], bands[1][k], bands[2][k], bands[3][k]])
    });
    let grid = issgeo::warp::GeoGrid {
        lon0_deg: gt[0],
        lat0_deg: gt[3],
        dlon_deg: gt[1],
        dlat_deg: gt[5],
        width: w as u32,
        height: h as u32,
    };
    (rgba, grid)
}

/// Run a command that must succeed; its stdout followed by its stderr.
/// Panics with both (and `what`) when it cannot start or fails.
pub fn run_ok(cmd: &mut Command, what: &str) -> String {
    let o = cmd
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot start: {e}"));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        o.status.success(),
        "{what} failed ({:?})\nstdout:\n{out}\nstderr:\n{err}",
        o.status
    );
    out + &err
}

/// Replace the photo at `path` by a black one of the same size with the
/// same EXIF (camera, time, focal length): a frame with no lights at all.
pub fn blacken_photo(path: &Path) {
    let info = issgeo::camera::read_photo_info(path).expect("EXIF of the photo to blacken");
    let black = image::RgbImage::new(info.width_px, info.height_px);
    let jpg = issgeo::simulate::encode_jpeg_with_exif(
        &black,
        90,
        &issgeo::simulate::ExifFields {
            make: info.make.clone().expect("EXIF Make"),
            model: info.model.clone().expect("EXIF Model"),
            time_utc: info.time_utc,
            utc_offset_s: None,
            focal_mm: info.focal_mm,
            width_px: info.width_px,
            height_px: info.height_px,
        },
    )
    .expect("encoding the black photo");
    std::fs::write(path, jpg).expect("writing the black photo");
}
