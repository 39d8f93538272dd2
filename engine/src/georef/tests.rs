//! Tests of the georeferencing outputs, side by side with GDAL's own tools
//! (gdalinfo, gdalwarp -tps) on the files written here.

use super::*;
use crate::testing::repo_data;
use crate::warp::synthetic::{SyntheticCamera, coordinate_bands};
use std::process::Command;

/// gdal-bin present? Missing: a notice and a skip, a failure under CI=true.
pub(crate) fn gdal_tools_available() -> bool {
    let ok = Command::new("gdalwarp")
        .arg("--version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        if std::env::var("CI").map(|v| v == "true").unwrap_or(false) {
            panic!("CI=true but gdalwarp (gdal-bin) is not installed");
        }
        eprintln!("notice: skipping a GDAL side-by-side test, gdalwarp not found");
    }
    ok
}

pub(crate) fn run(cmd: &mut Command) -> String {
    let o = cmd.output().unwrap();
    assert!(
        o.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `gdalwarp` onto exactly `grid` (EPSG:4326), with extra arguments.
pub(crate) fn gdalwarp_onto(src: &Path, out: &Path, grid: &GeoGrid, extra: &[&str]) {
    let (xmin, ymin, xmax, ymax) = grid.extent();
    let mut cmd = Command::new("gdalwarp");
    cmd.args(["-q", "-overwrite", "-t_srs", "EPSG:4326", "-te"])
        .args([xmin, ymin, xmax, ymax].map(|v| format!("{v:.15}")))
        .arg("-ts")
        .args([grid.width.to_string(), grid.height.to_string()])
        .args(extra)
        .arg(src)
        .arg(out);
    run(&mut cmd);
}

/// The bundled 640×426 photo and 200 GCPs of the peer camera at its size.
fn photo_and_gcps() -> (PathBuf, image::RgbImage, Vec<Gcp>) {
    let path = repo_data("photos/ISS053-E-13244.JPG");
    let photo = image::open(&path).unwrap().to_rgb8();
    let cam = SyntheticCamera::peer().scaled(f64::from(photo.width()) / 4256.0);
    assert_eq!((cam.width, cam.height), photo.dimensions());
    (path, photo, cam.gcps(200, 77))
}

#[test]
fn georeference_checks_fits_and_warps() {
    let (_, photo, gcps) = photo_and_gcps();
    let e = georeference(&photo, &gcps[..5], &GeorefOptions::default()).unwrap_err();
    assert!(e.to_string().contains("too_few_gcps"), "{e}");
    let mut bad = gcps.clone();
    bad[10].lat_deg = f64::INFINITY;
    let e = georeference(&photo, &bad, &GeorefOptions::default()).unwrap_err();
    assert!(e.to_string().contains("non_finite_gcp"), "{e}");
    let neg = GeorefOptions {
        lambda: -1.0,
        ..GeorefOptions::default()
    };
    assert!(georeference(&photo, &gcps, &neg).is_err());

    let g = georeference(&photo, &gcps, &GeorefOptions::default()).unwrap();
    assert_eq!(g.rgba.dimensions(), (g.grid.width, g.grid.height));
    assert_eq!(g.stats.gcps, 200);
    assert_eq!(g.stats.merged, 0);
    assert!(
        g.stats.gcp_rms_px < 1e-6,
        "λ = 0 interpolates: {:?}",
        g.stats
    );
    assert_eq!(g.stats.mesh.unconverged_triangles, 0);
    // The peer camera is ~137 m/px at 4256 px wide: 6.65x coarser here.
    assert!(
        (g.stats.gsd_m / (137.1 * 4256.0 / 640.0) - 1.0).abs() < 0.03,
        "{:?}",
        g.stats
    );
    // A footprint of about the photo's pixel count, as a quadrilateral-ish
    // shape inside its bounding grid.
    let n = f64::from(photo.width() * photo.height());
    let v = g.stats.valid_pixels as f64;
    assert!(v > 0.6 * n && v < 1.6 * n, "{v} valid vs {n} photo pixels");

    // Smoothing: the spline no longer passes through the GCPs exactly, but
    // stays close on these exact ones.
    let smooth = GeorefOptions {
        lambda: 1e-4,
        resampling: Resampling::Nearest,
        ..GeorefOptions::default()
    };
    let s = georeference(&photo, &gcps, &smooth).unwrap();
    assert!(
        s.stats.gcp_rms_px > 1e-6 && s.stats.gcp_rms_px < 2.0,
        "{:?}",
        s.stats
    );
    // Nearest keeps the photo's colours exactly.
    let palette: std::collections::HashSet<[u8; 3]> = photo.pixels().map(|p| p.0).collect();
    assert!(
        s.rgba
            .pixels()
            .filter(|p| p[3] == 255)
            .all(|p| palette.contains(&[p[0], p[1], p[2]]))
    );
    // A fixed grid is used as given.
    let fixed = GeorefOptions {
        grid: Some(g.grid),
        ..GeorefOptions::default()
    };
    let f = georeference(&photo, &gcps[..100], &fixed).unwrap();
    assert_eq!(f.grid, g.grid);
}

/// Everything the pipeline writes for a frame, opened with GDAL's own tools;
/// `gdalwarp -tps` on the VRT agrees with the native rectified image.
#[test]
fn outputs_open_in_gdal_and_the_vrt_redoes_the_warp() {
    if !gdal_tools_available() {
        return;
    }
    let (photo_path, photo, gcps) = photo_and_gcps();
    let dir = tempfile::tempdir().unwrap();
    let id = "ISS053-E-13244";
    let g = georeference(&photo, &gcps, &GeorefOptions::default()).unwrap();
    // A photo of another size is refused before anything is written.
    let other = repo_data("photos/ISS067-E-364481.JPG");
    assert_eq!(image::open(&other).unwrap().height(), 427);
    let e = write_outputs(dir.path(), id, &other, &g, &gcps).unwrap_err();
    assert!(e.to_string().contains("ISS067-E-364481.JPG"), "{e}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    let paths = write_outputs(dir.path(), id, &photo_path, &g, &gcps).unwrap();
    assert_eq!(paths, output_paths(dir.path(), id));
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");

    // The GeoTIFF: a COG in EPSG:4326, north-up geotransform, tiled, DEFLATE, alpha.
    let info = run(Command::new("gdalinfo").arg(&paths.rect_tif));
    for needle in [
        "ID[\"EPSG\",4326]",
        "Block=512x512",
        "LAYOUT=COG",
        "COMPRESSION=DEFLATE",
        "ColorInterp=Alpha",
        "AREA_OR_POINT=Area",
    ] {
        assert!(info.contains(needle), "gdalinfo lacks {needle}:\n{info}");
    }
    let r = crate::io::read_raster(&paths.rect_tif).unwrap();
    assert_eq!(r.geotransform, g.grid.geotransform());
    assert_eq!((r.width as u32, r.height as u32), g.rgba.dimensions());
    for (i, p) in g.rgba.pixels().enumerate().step_by(97) {
        for c in 0..4 {
            assert_eq!(r.bands[c][i], f32::from(p[c]));
        }
    }

    // The VRT: GDAL sees the photo's size and bands and our exact GCPs.
    let info = run(Command::new("gdalinfo").arg(&paths.vrt));
    assert!(info.contains("Size is 640, 426"), "{info}");
    assert!(info.contains("GCP Projection"), "{info}");
    let (back, _) = crate::io::vrt::read_gcps(&paths.vrt).unwrap();
    assert_eq!(back, gcps);

    // gdalwarp -tps on the VRT (nearest: no kernel widening where output
    // pixels are larger than the photo's) vs the native nearest warp.
    let near = georeference(
        &photo,
        &gcps,
        &GeorefOptions {
            resampling: Resampling::Nearest,
            ..GeorefOptions::default()
        },
    )
    .unwrap();
    let gdal_out = dir.path().join("gdal_near.tif");
    gdalwarp_onto(
        &paths.vrt,
        &gdal_out,
        &g.grid,
        &["-tps", "-r", "near", "-et", "0", "-dstalpha"],
    );
    let gd = crate::io::read_raster(&gdal_out).unwrap();
    let (mut n, mut sum_abs, mut alpha_mismatch) = (0usize, 0.0f64, 0usize);
    for (i, p) in near.rgba.pixels().enumerate() {
        let (a_ours, a_gdal) = (p[3] > 0, gd.bands[3][i] > 0.0);
        if a_ours != a_gdal {
            alpha_mismatch += 1;
            continue;
        }
        if a_ours {
            for c in 0..3 {
                sum_abs += f64::from((f32::from(p[c]) - gd.bands[c][i]).abs());
            }
            n += 1;
        }
    }
    let mean_abs = sum_abs / (3 * n) as f64;
    eprintln!(
        "gdalwarp -tps -r near on the VRT: {n} pixels, mean |diff| {mean_abs:.3} DN, {alpha_mismatch} coverage mismatches"
    );
    assert!(n as f64 > 0.6 * f64::from(640 * 426), "{n}");
    assert!(
        (alpha_mismatch as f64) < 0.01 * n as f64,
        "{alpha_mismatch}"
    );
    // Two JPEG decoders (libjpeg vs image-rs) and nearest picks flipping
    // where the mesh (≤ 0.125 px) and the exact spline straddle a pixel edge.
    assert!(mean_abs < 2.0, "mean |diff| {mean_abs} DN");

    // The same VRT writer over a coordinate image (each pixel holds its own
    // centre): the source position every output pixel sampled, GDAL vs the
    // native warp, in source pixels.
    let (cols, rows) = coordinate_bands(640, 426);
    let coords = dir.path().join("coords.tif");
    crate::io::write_geotiff_f32(&coords, 640, 426, &[&cols, &rows], &[], None, None).unwrap();
    let coords_vrt = dir.path().join("coords.vrt");
    write_gcp_vrt(&coords_vrt, &coords, &gcps, Some((640, 426))).unwrap();
    let gdal_coords = dir.path().join("gdal_coords.tif");
    gdalwarp_onto(
        &coords_vrt,
        &gdal_coords,
        &g.grid,
        &["-tps", "-r", "bilinear", "-et", "0", "-dstnodata", "-9999"],
    );
    let gc = crate::io::read_raster(&gdal_coords).unwrap();
    let mesh = warp::build_warp_mesh(&g.inverse, &g.grid, 640, 426, 0.125).unwrap();
    let ours = warp::resample::source_positions(&mesh);
    let (mut m, mut sum2, mut worst) = (0usize, 0.0f64, 0.0f64);
    for i in 0..gc.bands[0].len() {
        let (gp, gl) = (gc.bands[0][i], gc.bands[1][i]);
        // Where bilinear interpolation of the ramp is exact (1 px inside).
        if gp == -9999.0 || !(gp > 1.0 && gp < 639.0 && gl > 1.0 && gl < 425.0) {
            continue;
        }
        let d = (ours[2 * i] - f64::from(gp)).hypot(ours[2 * i + 1] - f64::from(gl));
        sum2 += d * d;
        worst = worst.max(d);
        m += 1;
    }
    let rms = (sum2 / m as f64).sqrt();
    eprintln!(
        "gdalwarp -tps -et 0 on the coordinate VRT: {m} pixels, RMS {rms:.4} px, max {worst:.4} px"
    );
    assert!(m as f64 > 0.5 * f64::from(640 * 426), "{m}");
    assert!(rms <= 0.25, "RMS {rms} source px vs gdalwarp -tps");
    assert!(worst < 0.5, "max {worst} source px vs gdalwarp -tps");

    // The pixel mapping: one row per GCP, geoX/geoY from the geotransform,
    // and the rectified image's inverse spline sends mapX/mapY back to
    // sourceX/sourceY.
    let csv = std::fs::read_to_string(&paths.pixel_mapping_csv).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("sourceX,sourceY,mapX,mapY,geoX,geoY"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), gcps.len());
    let gt = r.geotransform;
    for (row, gcp) in rows.iter().zip(&gcps) {
        assert!((row[0] - gcp.pixel).abs() < 1e-4 && (row[1] - gcp.line).abs() < 1e-4);
        let (lon, lat) = (gt[0] + row[4] * gt[1], gt[3] + row[5] * gt[5]);
        // 1e-4 rectified px of rounding in the CSV.
        assert!((lon - row[2]).abs() < 1e-4 * gt[1] + 1e-10, "{row:?}");
        assert!((lat - row[3]).abs() < -1e-4 * gt[5] + 1e-10, "{row:?}");
        let (p, l) = g.inverse.eval(row[2], row[3]);
        assert!((p - row[0]).abs() < 1e-3 && (l - row[1]).abs() < 1e-3);
        assert!(row[4] >= 0.0 && row[4] <= f64::from(g.grid.width));
        assert!(row[5] >= 0.0 && row[5] <= f64::from(g.grid.height));
    }
}

#[test]
fn comparison_png_shows_both_halves_with_markers() {
    let (_, photo, gcps) = photo_and_gcps();
    let g = georeference(&photo, &gcps, &GeorefOptions::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cmp.png");
    write_comparison_png(&p, &photo, &g, &gcps, 300).unwrap();
    let img = image::open(&p).unwrap().to_rgb8();
    assert_eq!(img.height(), 300);
    let wl = (640.0f64 * 300.0 / 426.0).round() as u32;
    let wr = (f64::from(g.grid.width) * 300.0 / f64::from(g.grid.height)).round() as u32;
    assert_eq!(img.width(), wl + 4 + wr);
    let count = |x0: u32, x1: u32, c: [u8; 3]| {
        (x0..x1)
            .flat_map(|x| (0..300).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == c)
            .count()
    };
    assert!(
        count(0, wl, [0, 255, 0]) > 200,
        "green GCP crosses on the photo"
    );
    assert!(
        count(wl + 4, wl + 4 + wr, [255, 40, 40]) > 200,
        "red crosses on the rectified half"
    );
    assert_eq!(count(0, wl, [255, 40, 40]), 0);
    // No-data grey fills the rectified half outside the footprint.
    assert!(count(wl + 4, wl + 4 + wr, NO_DATA_GREY) > 1000);
    assert!(comparison_due(0, 10) && comparison_due(20, 10) && !comparison_due(5, 10));
    assert!(!comparison_due(0, 0));
    assert!(comparison_image(&photo, &g, &gcps, 0).is_err());
}

/// Bilinear sample of a row-major band at continuous position (x, y)
/// (pixel centres at +0.5); NaN outside or next to no-data.
fn sample(band: &[f32], w: usize, h: usize, x: f64, y: f64) -> f64 {
    let (u, v) = (x - 0.5, y - 0.5);
    if !(u >= 0.0 && v >= 0.0 && u < (w - 1) as f64 && v < (h - 1) as f64) {
        return f64::NAN;
    }
    let (i, j) = (u.floor() as usize, v.floor() as usize);
    let (fu, fv) = (u - i as f64, v - j as f64);
    let at = |i: usize, j: usize| f64::from(band[j * w + i]);
    (1.0 - fv) * ((1.0 - fu) * at(i, j) + fu * at(i + 1, j))
        + fv * ((1.0 - fu) * at(i, j + 1) + fu * at(i + 1, j + 1))
}

/// A frame in EPSG:3035 at 250 m (the map product) and in EPSG:4326 (the
/// rectified frame) put the same ground on the same photo pixel: check
/// points on the ground go through both georeferencings (their GeoTIFFs
/// read back by GDAL, the photo's own pixel coordinates as the bands) and
/// land within 0.25 photo px of each other.
#[test]
fn map_product_in_epsg3035_at_250_m_agrees_with_the_epsg4326_frame() {
    // 640 × 426 px over southern Germany, ~265 m a pixel.
    let cam = SyntheticCamera::new(
        640, 426, 10.0, 48.5, 420e3, 15.0, 30.0, 2000.0, -0.03, 0.002,
    );
    let gcps = cam.gcps(200, 77);
    let photo = crate::warp::synthetic::night_lights_rgb(640, 426, 5);
    let g = georeference(&photo, &gcps, &GeorefOptions::default()).unwrap();
    let spec = map::MapSpec::from_config("EPSG:3035", Some(250.0))
        .unwrap()
        .unwrap();
    assert_eq!(map::MapSpec::from_config("EPSG:4326", None).unwrap(), None);
    let product = map::warp_map(
        &photo,
        &g,
        &spec,
        Resampling::Lanczos,
        0.125,
        &crate::limits::Limits::default(),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let map_tif = dir.path().join("f_map.tif");
    let tags = CogOptions {
        tags: vec![("ISSGEO_FRAME".into(), "f".into())],
        creation_options: vec!["BLOCKSIZE=256".into()],
    };
    write_map_geotiff(&map_tif, &product, &spec, &tags).unwrap();
    let info = crate::io::cog::cog_info(&map_tif).unwrap();
    assert_eq!(info.layout.as_deref(), Some("COG"));
    assert!(info.overviews >= 1, "{info:?}");
    assert!(info.crs_wkt.contains("3035"), "{}", info.crs_wkt);
    assert_eq!(info.geotransform, product.grid.geotransform());
    assert_eq!((product.grid.dx, product.grid.dy), (250.0, -250.0));
    assert!(info.metadata.contains(&"ISSGEO_FRAME=f".to_string()));
    assert!(product.valid_pixels > 100_000, "{}", product.valid_pixels);

    // The photo's pixel coordinates through both meshes, as GeoTIFFs.
    let (cols, rows) = coordinate_bands(640, 426);
    let m4326 = crate::warp::build_warp_mesh(&g.inverse, &g.grid, 640, 426, 0.125).unwrap();
    let m3035 = map::map_mesh(&g.inverse, &product.grid, &spec.crs, 640, 426, 0.125).unwrap();
    let mut read = Vec::new();
    for (mesh, epsg, gt, name) in [
        (&m4326, 4326, g.grid.geotransform(), "c4326.tif"),
        (&m3035, 3035, product.grid.geotransform(), "c3035.tif"),
    ] {
        let c = crate::warp::resample::resample_f32(&cols, 640, 426, mesh, Resampling::Bilinear)
            .unwrap();
        let r = crate::warp::resample::resample_f32(&rows, 640, 426, mesh, Resampling::Bilinear)
            .unwrap();
        let p = dir.path().join(name);
        crate::io::write_geotiff_f32(
            &p,
            mesh.width as usize,
            mesh.height as usize,
            &[&c.data, &r.data],
            &["column", "row"],
            Some(gt),
            Some(epsg),
        )
        .unwrap();
        read.push(crate::io::read_raster(&p).unwrap());
    }
    // Check points: the ground under 300 interior photo pixels.
    let u = crate::warp::synthetic::uniform(600, 9);
    let lonlat: Vec<(f64, f64)> = (0..300)
        .filter_map(|k| cam.pixel_to_lonlat(40.0 + 560.0 * u[2 * k], 40.0 + 346.0 * u[2 * k + 1]))
        .collect();
    let xy = crate::io::crs::lonlat_to_crs(&spec.crs, &lonlat).unwrap();
    let (mut worst, mut n) = (0f64, 0);
    for (&(lon, lat), &(x, y)) in lonlat.iter().zip(&xy) {
        let (a, b) = (&read[0], &read[1]);
        let pa = (
            (lon - a.geotransform[0]) / a.geotransform[1],
            (lat - a.geotransform[3]) / a.geotransform[5],
        );
        let pb = (
            (x - b.geotransform[0]) / b.geotransform[1],
            (y - b.geotransform[3]) / b.geotransform[5],
        );
        let sa = [0, 1].map(|k| sample(&a.bands[k], a.width, a.height, pa.0, pa.1));
        let sb = [0, 1].map(|k| sample(&b.bands[k], b.width, b.height, pb.0, pb.1));
        if sa.iter().chain(&sb).all(|v| v.is_finite()) {
            worst = worst.max((sa[0] - sb[0]).hypot(sa[1] - sb[1]));
            n += 1;
        }
    }
    assert!(n > 250, "{n} check points");
    assert!(worst <= 0.25, "worst disagreement {worst:.3} photo px");
    eprintln!("EPSG:3035 250 m vs EPSG:4326: {n} check points, worst {worst:.4} photo px");
}

#[test]
fn bad_map_settings_are_named() {
    for (crs, res, key) in [
        ("EPSG:999999", None, "crs"),
        ("nonsense", Some(250.0), "crs"),
        ("EPSG:3035", Some(-1.0), "resolution_m"),
        ("EPSG:3035", Some(f64::NAN), "resolution_m"),
        ("EPSG:3035", Some(f64::INFINITY), "resolution_m"),
    ] {
        let e = map::MapSpec::from_config(crs, res).unwrap_err().to_string();
        assert!(e.contains(key), "{crs} {res:?}: {e}");
    }
}
