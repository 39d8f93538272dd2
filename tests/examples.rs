//! The programs in `examples/` are built and run against the real library:
//! the GDAL-plugin example warps with GDAL's own warper through issgeo's
//! `GDALTransformerFunc`, and the result is checked against the known
//! mapping it was made from.

use std::path::Path;
use std::process::Command;

use gdal::Dataset;
use issgeo::warp::synthetic::SyntheticCamera;
use issgeo_suite::{ffi_lib_dir, repo_root, run_ok};

/// A smooth test picture, value of channel `c` at continuous pixel (p, l).
fn smooth(p: f64, l: f64, c: usize) -> f64 {
    let ph = c as f64 * 1.3;
    128.0 + 90.0 * (p / 37.0 + ph).sin() * (l / 29.0 - ph).cos()
}

fn build_example(src: &Path, exe: &Path) {
    let lib = ffi_lib_dir();
    let gdal = run_ok(
        Command::new("pkg-config").args(["--cflags", "--libs", "gdal"]),
        "pkg-config gdal",
    );
    let mut cc = Command::new("gcc");
    cc.args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-O1"])
        .arg("-I")
        .arg(repo_root().join("include"))
        .arg(src)
        .arg("-o")
        .arg(exe)
        .args(gdal.split_whitespace())
        .arg(format!("-L{}", lib.display()))
        .arg("-l:libissgeo.so")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .arg("-lm");
    run_ok(&mut cc, "gcc examples/georef_gdal.c");
}

#[test]
fn gdal_plugin_example_warps_through_the_issgeo_transformer() {
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("georef_gdal");
    build_example(&repo_root().join("examples/georef_gdal.c"), &exe);

    // A 426×283 oblique view (the peer camera at 1/10 size) of a smooth picture.
    let cam = SyntheticCamera::peer().scaled(0.1);
    let img = image::RgbImage::from_fn(cam.width, cam.height, |x, y| {
        let (p, l) = (x as f64 + 0.5, y as f64 + 0.5);
        image::Rgb([0, 1, 2].map(|c| smooth(p, l, c).round() as u8))
    });
    let photo = dir.path().join("photo.png");
    img.save(&photo).unwrap();
    let gcps = cam.gcps(300, 7);
    let mut csv = String::from("pixel,line,lon,lat\n");
    for g in &gcps {
        csv.push_str(&format!(
            "{},{},{},{}\n",
            g.pixel, g.line, g.lon_deg, g.lat_deg
        ));
    }
    let gcp_csv = dir.path().join("gcps.csv");
    std::fs::write(&gcp_csv, csv).unwrap();
    let out = dir.path().join("out.tif");
    let text = run_ok(
        Command::new(&exe).arg(&photo).arg(&gcp_csv).arg(&out),
        "georef_gdal",
    );
    assert!(text.contains("wrote"), "{text}");
    assert!(!dir.path().join("out.tif.tmp").exists());

    let ds = Dataset::open(&out).unwrap();
    assert_eq!(ds.raster_count(), 4);
    assert!(ds.spatial_ref().unwrap().auth_code().unwrap() == 4326);
    let gt = ds.geo_transform().unwrap();
    let (w, h) = ds.raster_size();
    let bands: Vec<Vec<u8>> = (1..=4)
        .map(|b| {
            ds.rasterband(b)
                .unwrap()
                .read_as::<u8>((0, 0), (w, h), (w, h), None)
                .unwrap()
                .data()
                .to_vec()
        })
        .collect();
    // Every opaque output pixel shows the picture where the true camera
    // sees its ground position (bilinear resampling of a smooth picture).
    let (mut n, mut sum_err, mut worst) = (0usize, 0.0f64, 0.0f64);
    for j in 0..h {
        for i in 0..w {
            let k = j * w + i;
            if bands[3][k] != 255 {
                continue;
            }
            let lon = gt[0] + (i as f64 + 0.5) * gt[1];
            let lat = gt[3] + (j as f64 + 0.5) * gt[5];
            let (p, l) = cam.lonlat_to_pixel(lon, lat);
            if p < 2.0 || l < 2.0 || p > cam.width as f64 - 2.0 || l > cam.height as f64 - 2.0 {
                continue;
            }
            for c in 0..3 {
                let e = (bands[c][k] as f64 - smooth(p, l, c)).abs();
                sum_err += e;
                worst = worst.max(e);
            }
            n += 1;
        }
    }
    let mean = sum_err / (3 * n) as f64;
    println!(
        "GDAL warp through issgeo's TPS: {w}x{h} px, {n} pixels checked, mean |error| {mean:.2}, worst {worst:.1} levels"
    );
    assert!(
        n as f64 > 0.3 * (w * h) as f64,
        "{n} of {} pixels opaque",
        w * h
    );
    assert!(mean < 2.0 && worst < 25.0, "mean {mean}, worst {worst}");
}

/// `examples/georef_photo.c`: one synthetic "photo" (EXIF, JPEG, blur,
/// noise; `issgeo synth`) georeferenced from C with libissgeo alone; the
/// GeoTIFF lines up with the night-lights texture it was made from.
#[test]
fn c_example_georeferences_one_photo_into_a_geotiff() {
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("georef_photo");
    let lib = ffi_lib_dir();
    let mut cc = Command::new("gcc");
    cc.args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-O1"])
        .arg("-I")
        .arg(repo_root().join("include"))
        .arg(repo_root().join("examples/georef_photo.c"))
        .arg("-o")
        .arg(&exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-l:libissgeo.so")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .arg("-lm");
    run_ok(&mut cc, "gcc examples/georef_photo.c");
    let exp = dir.path().join("exp");
    let o = issgeo_suite::run_issgeo(
        &[
            "synth",
            exp.to_str().unwrap(),
            "--frames",
            "1",
            "--size",
            "960x640",
        ],
        dir.path(),
    );
    assert!(o.success, "{}{}", o.stdout, o.stderr);
    let photo = exp.join("raw/ISS999-E-000001.JPG");
    let tex = repo_root().join("data/textures/BlackMarble_VIIRS_4096x2048.jpg");
    let out = dir.path().join("rect.tif");
    let text = run_ok(
        Command::new(&exe)
            .arg(&photo)
            .arg(repo_root().join("data/tle"))
            .arg(&tex)
            .args(["-40", "50", "0"])
            .arg(&out),
        "georef_photo",
    );
    println!("{text}");
    let n: usize = text
        .split_whitespace()
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    assert!(n >= 100, "{text}");
    let ds = Dataset::open(&out).unwrap();
    assert_eq!(ds.spatial_ref().unwrap().auth_code().unwrap(), 4326);
    let (rgba, grid) = issgeo_suite::read_rgba_geotiff(&out);
    let texture = issgeo::texture::Texture::load(&tex).unwrap();
    let ncc = issgeo::eval::reference_ncc(&rgba, &issgeo::eval::reference_on_grid(&texture, &grid))
        .unwrap();
    println!(
        "NCC of the C-georeferenced photo vs the texture: {:.3} over {} px",
        ncc.ncc, ncc.pixels
    );
    assert!(ncc.ncc > 0.5, "{ncc:?}");
    // Bad input from C: a missing photo is an error naming it, no output.
    let o = Command::new(&exe)
        .arg(dir.path().join("missing.JPG"))
        .arg(repo_root().join("data/tle"))
        .arg(&tex)
        .args(["-40", "50", "0"])
        .arg(dir.path().join("none.tif"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing.JPG"));
    assert!(!dir.path().join("none.tif").exists());
}
