//! Side by side with GDAL: the same GCPs and source through `gdalwarp -tps`
//! and through this module must give the same rectified image.
//!
//! The test writes the source as raw little-endian samples plus a VRT that
//! carries the GCPs (`<GCPList Projection="EPSG:4326">`, X = lon, Y = lat),
//! runs `gdalwarp -tps -r bilinear -et 0` (the exact inverse TPS at every
//! output pixel, the reference) on the grid `suggest_output_grid` chose,
//! reads GDAL's GeoTIFF back with the gdal crate and compares.
//!
//! gdalwarp missing: a notice and a skip, except with `CI=true` where it is
//! a failure (CI must have gdal-bin).

use super::synthetic::{SyntheticCamera, coordinate_bands};
use super::*;
use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

fn gdalwarp_available() -> bool {
    let ok = Command::new("gdalwarp")
        .arg("--version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        if std::env::var("CI").map(|v| v == "true").unwrap_or(false) {
            panic!("CI=true but gdalwarp (gdal-bin) is not installed");
        }
        eprintln!("notice: skipping the GDAL side-by-side test, gdalwarp not found");
    }
    ok
}

/// GCPs as they are written to the VRT and read back (so that both sides fit
/// the spline to bit-identical numbers).
fn rounded(gcps: &[Gcp]) -> Vec<Gcp> {
    let r = |v: f64, d: usize| format!("{v:.d$}").parse::<f64>().unwrap();
    gcps.iter()
        .map(|g| Gcp {
            pixel: r(g.pixel, 6),
            line: r(g.line, 6),
            lon_deg: r(g.lon_deg, 10),
            lat_deg: r(g.lat_deg, 10),
        })
        .collect()
}

/// A VRT over a raw pixel-interleaved file of `bands` samples per pixel.
fn write_vrt(
    path: &Path,
    raw_name: &str,
    w: u32,
    h: u32,
    gcps: &[Gcp],
    data_type: &str,
    bytes: usize,
    bands: usize,
    interleaved: bool,
) {
    let mut s = format!("<VRTDataset rasterXSize=\"{w}\" rasterYSize=\"{h}\">\n");
    s.push_str("  <GCPList Projection=\"EPSG:4326\" dataAxisToSRSAxisMapping=\"2,1\">\n");
    for (i, g) in gcps.iter().enumerate() {
        writeln!(
            s,
            "    <GCP Id=\"{}\" Pixel=\"{:.6}\" Line=\"{:.6}\" X=\"{:.10}\" Y=\"{:.10}\" Z=\"0\"/>",
            i + 1,
            g.pixel,
            g.line,
            g.lon_deg,
            g.lat_deg
        )
        .unwrap();
    }
    s.push_str("  </GCPList>\n");
    let (w, h) = (w as usize, h as usize);
    for b in 0..bands {
        let (image_offset, pixel_offset, line_offset) = if interleaved {
            (b * bytes, bands * bytes, bands * bytes * w)
        } else {
            (b * bytes * w * h, bytes, bytes * w)
        };
        writeln!(
            s,
            "  <VRTRasterBand dataType=\"{data_type}\" band=\"{}\" subClass=\"VRTRawRasterBand\">\n    <SourceFilename relativeToVRT=\"1\">{raw_name}</SourceFilename>\n    <ImageOffset>{image_offset}</ImageOffset>\n    <PixelOffset>{pixel_offset}</PixelOffset>\n    <LineOffset>{line_offset}</LineOffset>\n    <ByteOrder>LSB</ByteOrder>\n  </VRTRasterBand>",
            b + 1
        )
        .unwrap();
    }
    s.push_str("</VRTDataset>\n");
    std::fs::write(path, s).unwrap();
}

/// Runs `gdalwarp -tps -r bilinear -et 0` onto `grid`, returning GDAL's grid
/// (from its geotransform) and the dataset.
fn gdalwarp(vrt: &Path, out: &Path, grid: &GeoGrid, extra: &[&str]) -> (GeoGrid, gdal::Dataset) {
    let (xmin, ymin, xmax, ymax) = grid.extent();
    let mut cmd = Command::new("gdalwarp");
    cmd.args([
        "-q",
        "-overwrite",
        "-tps",
        "-r",
        "bilinear",
        "-et",
        "0",
        "-t_srs",
        "EPSG:4326",
        "-te",
    ])
    .args([xmin, ymin, xmax, ymax].map(|v| format!("{v:.15}")))
    .arg("-ts")
    .args([grid.width.to_string(), grid.height.to_string()])
    .args(extra)
    .arg(vrt)
    .arg(out);
    let o = cmd.output().unwrap();
    assert!(
        o.status.success(),
        "gdalwarp failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let ds = gdal::Dataset::open(out).unwrap();
    let gt = ds.geo_transform().unwrap();
    let (w, h) = ds.raster_size();
    assert_eq!((w as u32, h as u32), (grid.width, grid.height));
    let g = GeoGrid {
        lon0_deg: gt[0],
        lat0_deg: gt[3],
        dlon_deg: gt[1],
        dlat_deg: gt[5],
        width: w as u32,
        height: h as u32,
    };
    assert_eq!((gt[2], gt[4]), (0.0, 0.0));
    assert!((g.dlon_deg / grid.dlon_deg - 1.0).abs() < 1e-9);
    assert!((g.dlat_deg / grid.dlat_deg - 1.0).abs() < 1e-9);
    (g, ds)
}

fn band_f32(ds: &gdal::Dataset, b: usize) -> Vec<f32> {
    let (w, h) = ds.raster_size();
    ds.rasterband(b)
        .unwrap()
        .read_as::<f32>((0, 0), (w, h), (w, h), None)
        .unwrap()
        .data()
        .to_vec()
}

/// The source position each output pixel sampled, GDAL vs this module, on
/// a 1064×708 frame of the peer camera with 300 random GCPs: ≤ 0.25 px RMS
/// (the goal of the issue), and the same pixels covered.
#[test]
fn coordinate_image_agrees_with_gdalwarp_tps() {
    if !gdalwarp_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let cam = SyntheticCamera::peer().scaled(0.25);
    let (sw, sh) = (cam.width, cam.height);
    let gcps = rounded(&cam.gcps(300, 1300));
    let (cols, rows) = coordinate_bands(sw, sh);
    let mut raw = Vec::with_capacity(8 * cols.len());
    for v in cols.iter().chain(&rows) {
        raw.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(dir.path().join("coords.raw"), raw).unwrap();
    let vrt = dir.path().join("coords.vrt");
    write_vrt(&vrt, "coords.raw", sw, sh, &gcps, "Float32", 4, 2, false);
    let grid = suggest_output_grid(&gcps, sw, sh).unwrap();
    let (grid, ds) = gdalwarp(
        &vrt,
        &dir.path().join("gdal.tif"),
        &grid,
        &["-dstnodata", "-9999"],
    );
    let (gp, gl) = (band_f32(&ds, 1), band_f32(&ds, 2));

    let inverse = fit_ground_to_image(&gcps, 0.0).unwrap().tps;
    let mesh = build_warp_mesh(&inverse, &grid, sw, sh, 0.125).unwrap();
    let mp = resample::resample_f32(&cols, sw, sh, &mesh, Resampling::Bilinear).unwrap();
    let ml = resample::resample_f32(&rows, sw, sh, &mesh, Resampling::Bilinear).unwrap();

    let (mut n, mut sum2, mut worst, mut only_one) = (0usize, 0.0f64, 0.0f64, 0usize);
    let mut gdal_valid = 0usize;
    for i in 0..gp.len() {
        let g_ok = gp[i] != -9999.0 && gl[i] != -9999.0;
        gdal_valid += usize::from(g_ok);
        // Where bilinear interpolation of the ramp is exact for both (at
        // least 1 px from the source border).
        let interior = g_ok
            && gp[i] > 1.0
            && gp[i] < sw as f32 - 1.0
            && gl[i] > 1.0
            && gl[i] < sh as f32 - 1.0;
        if !interior {
            continue;
        }
        if mp.data[i].is_nan() || ml.data[i].is_nan() {
            only_one += 1;
            continue;
        }
        let d = f64::from(mp.data[i] - gp[i]).hypot(f64::from(ml.data[i] - gl[i]));
        sum2 += d * d;
        worst = worst.max(d);
        n += 1;
    }
    let rms = (sum2 / n as f64).sqrt();
    eprintln!(
        "GDAL side by side: {n} pixels, RMS {rms:.4} px, max {worst:.4} px; mesh {} vertices, {} triangles",
        mesh.stats.vertices, mesh.stats.triangles
    );
    assert!(
        n as f64 > 0.9 * gdal_valid as f64,
        "{n} of {gdal_valid} GDAL pixels compared"
    );
    assert_eq!(
        only_one, 0,
        "pixels GDAL covers well inside the source that we leave empty"
    );
    assert!(rms <= 0.25, "RMS {rms} px vs gdalwarp -tps -et 0");
    assert!(worst < 0.5, "max {worst} px vs gdalwarp -tps -et 0");
}

/// The rectified RGB of a real photo (ISS053-E-13244, 640×426) through the
/// same GCP machinery, GDAL vs this module: colours agree to within
/// rounding and the 0.125 px mesh tolerance.
#[test]
fn rectified_photo_agrees_with_gdalwarp_tps() {
    if !gdalwarp_available() {
        return;
    }
    let Some(path) =
        crate::testing::shared_data("iss/eol_small_night_sprites_lightning/ISS053-E-13244.JPG")
    else {
        return;
    };
    let photo = image::open(&path).unwrap().to_rgb8();
    let cam = SyntheticCamera::peer().scaled(f64::from(photo.width()) / 4256.0);
    assert_eq!((cam.width, cam.height), photo.dimensions());
    let dir = tempfile::tempdir().unwrap();
    // GDAL reads the very pixels we decoded (no second JPEG decoder).
    std::fs::write(dir.path().join("photo.raw"), photo.as_raw()).unwrap();
    let gcps = rounded(&cam.gcps(200, 77));
    let vrt = dir.path().join("photo.vrt");
    write_vrt(
        &vrt,
        "photo.raw",
        cam.width,
        cam.height,
        &gcps,
        "Byte",
        1,
        3,
        true,
    );
    // At twice the photo's resolution: where output pixels are larger than
    // source pixels (scale < 0.95) gdalwarp widens its bilinear kernel to
    // antialias, which is another filter than the 2x2 bilinear compared here.
    let g = suggest_output_grid(&gcps, cam.width, cam.height).unwrap();
    let grid = GeoGrid {
        dlon_deg: g.dlon_deg / 2.0,
        dlat_deg: g.dlat_deg / 2.0,
        width: 2 * g.width,
        height: 2 * g.height,
        ..g
    };
    let (grid, ds) = gdalwarp(&vrt, &dir.path().join("gdal.tif"), &grid, &["-dstalpha"]);
    let bands: Vec<Vec<f32>> = (1..=4).map(|b| band_f32(&ds, b)).collect();

    let inverse = fit_ground_to_image(&gcps, 0.0).unwrap().tps;
    let ours = warp_rgb(&photo, &inverse, &grid, Resampling::Bilinear, 0.125).unwrap();
    let (mut n, mut sum_abs, mut big, mut alpha_mismatch) = (0usize, 0.0f64, 0usize, 0usize);
    for (i, p) in ours.rgba.pixels().enumerate() {
        let (a_ours, a_gdal) = (p[3] > 0, bands[3][i] > 0.0);
        if a_ours != a_gdal {
            alpha_mismatch += 1;
            continue;
        }
        if !a_ours {
            continue;
        }
        for c in 0..3 {
            let d = (f32::from(p[c]) - bands[c][i]).abs();
            sum_abs += f64::from(d);
            big += usize::from(d > 8.0);
        }
        n += 1;
    }
    let mean_abs = sum_abs / (3 * n) as f64;
    eprintln!(
        "GDAL RGB side by side: {n} pixels, mean |diff| {mean_abs:.3} DN, {big} channel values > 8 DN apart, {alpha_mismatch} alpha mismatches"
    );
    assert!(n > 800_000, "{n} pixels");
    // Only a thin rim at the photo border can disagree on coverage.
    assert!(
        (alpha_mismatch as f64) < 0.005 * n as f64,
        "{alpha_mismatch} alpha mismatches"
    );
    assert!(mean_abs < 0.5, "mean |diff| {mean_abs} DN");
    assert!(
        (big as f64) < 1e-3 * (3 * n) as f64,
        "{big} values differ by > 8 DN"
    );
}
