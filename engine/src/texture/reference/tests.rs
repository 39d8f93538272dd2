//! References read by window and overview against the same raster held
//! whole, on small GDAL fixtures written here.

use std::path::Path;

use super::*;
use crate::camera::{Intrinsics, OrientationMode, Pointing};
use crate::render::{RenderOptions, render, srgb_encode};

/// xorshift64*, values in [0, 1).
struct Rng(u64);
impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Night lights: a faint smooth background and a few per cent of lit
/// texels from 0.05 to 1 (what makes aliasing and seams visible).
fn lights(w: usize, h: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng(seed);
    (0..w * h)
        .map(|k| {
            let (i, j) = ((k % w) as f64, (k / w) as f64);
            let bg = 0.002 * (1.0 + (i * 0.05).sin() * (j * 0.07).cos());
            let r = rng.next_f64();
            if r < 0.04 {
                (0.05 + 0.95 * rng.next_f64()) as f32
            } else {
                bg as f32
            }
        })
        .collect()
}

fn no_black() -> ReferenceOptions {
    ReferenceOptions {
        black_level: BlackLevel::None,
        ..Default::default()
    }
}

/// A luminance COG (overviews) of `data` on geotransform `gt`.
fn cog(dir: &Path, name: &str, w: usize, h: usize, data: &[f32], gt: [f64; 6]) -> PathBuf {
    let tif = dir.join(format!("{name}.plain.tif"));
    crate::io::write_geotiff_f32(&tif, w, h, &[data], &["luminance"], Some(gt), Some(4326))
        .unwrap();
    let out = dir.join(format!("{name}.tif"));
    crate::io::refbuild::write_luminance_cog(&tif, &out, None).unwrap();
    out
}

fn intrinsics(w: u32, h: u32, focal_mm: f64) -> Intrinsics {
    Intrinsics {
        width_px: w,
        height_px: h,
        focal_m: focal_mm / 1000.0,
        sensor_width_m: 0.036,
        sensor_height_m: 0.0239,
        k1: 0.0,
    }
}

/// A camera 420 km above (lat, lon) flying north, `pitch_deg` off nadir
/// towards `yaw_deg`.
fn camera_over(lat: f64, lon: f64, yaw_deg: f64, pitch_deg: f64, k: Intrinsics) -> Camera {
    let earth = EarthModel::Wgs84;
    let g = Geodetic::from_degrees(lat, lon, 420_000.0);
    let vel = crate::earth::Enu::at(g.lat_rad, g.lon_rad).north * 7_600.0;
    let p = Pointing::from_degrees(yaw_deg, pitch_deg, 5.0, OrientationMode::North);
    Camera::place(k, &earth, earth.to_ecef(g), vel, &p)
}

/// 8-bit sRGB codes of a render (what the PNG holds).
fn codes(l: &[f32]) -> Vec<u8> {
    l.iter()
        .map(|&v| (srgb_encode(v) * 255.0 + 0.5) as u8)
        .collect()
}

/// The two renders agree: no 8-bit code differs by more than `max_code`,
/// at most `frac` of the Earth pixels differ at all, and the total light is
/// the same to 0.1 %. Returns (pixels differing, largest difference).
fn assert_same_render(a: &[f32], b: &[f32], max_code: u8, frac: f64, label: &str) -> (usize, u8) {
    let (ca, cb) = (codes(a), codes(b));
    let lit = a.iter().filter(|&&v| v > 0.0).count().max(1);
    let mut differ = 0;
    let mut worst = 0u8;
    for (x, y) in ca.iter().zip(&cb) {
        let d = x.abs_diff(*y);
        if d > 0 {
            differ += 1;
        }
        worst = worst.max(d);
    }
    let (sa, sb) = (
        a.iter().map(|&v| f64::from(v)).sum::<f64>(),
        b.iter().map(|&v| f64::from(v)).sum::<f64>(),
    );
    eprintln!(
        "{label}: {differ} of {lit} pixels differ, by ≤ {worst} codes; light {sa:.3} vs {sb:.3}"
    );
    assert!(
        worst <= max_code,
        "{label}: a pixel differs by {worst} codes"
    );
    assert!(
        differ as f64 <= frac * lit as f64,
        "{label}: {differ} of {lit} pixels differ"
    );
    assert!(
        (sa / sb - 1.0).abs() < 1e-3,
        "{label}: total light {sa} vs {sb}"
    );
    (differ, worst)
}

#[test]
fn regional_windows_at_several_levels_render_as_the_whole_raster() {
    // 0.01° (1.1 km) over 0…30.72° E, 29.52…50° N; a camera over it 60°
    // off nadir sees footprints from ~0.7 km (level 0) to tens of km. The
    // size is a multiple of 2^K (K = 4 here), as 16384, 72000 or 86400
    // are of 32: then every window's pyramid and the whole raster's hold
    // the same boxes.
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (3072, 2048);
    let data = lights(w, h, 1);
    let gt = [0.0, 0.01, 0.0, 50.0, 0.0, -0.01];
    let path = cog(dir.path(), "regional", w, h, &data, gt);
    let opts = ReferenceOptions {
        coarse_max_width: 256,
        ..no_black()
    };
    let r = Reference::open_with(&path, &opts).unwrap();
    assert_eq!(r.coarse_level(), 4);
    assert_eq!(r.info().unwrap().overviews, 3);
    let whole = Texture::from_grid(
        GridExtent::from_geotransform_deg(gt, w, h),
        data,
        &path,
        None,
        0.0,
    )
    .unwrap();
    let earth = EarthModel::Wgs84;
    let cam = camera_over(38.0, 12.0, 30.0, 60.0, intrinsics(640, 427, 28.0));
    let (t, report) = r.texture_for_camera_with_report(&cam, &earth).unwrap();
    eprintln!("{report:?}");
    assert!(report.windows.len() >= 3, "{report:?}");
    assert_eq!(report.windows[0].0, 0, "the finest window is level 0");
    assert!(report.coverage > 0.5 && report.coverage < 1.0, "{report:?}");
    // The windows are what the frame sees, not the raster.
    assert!(t.texel_count() < w * h, "{} texels", t.texel_count());
    let o = RenderOptions::default();
    let a = render(&cam, &earth, &t, None, &o).unwrap();
    let b = render(&cam, &earth, &whole, None, &o).unwrap();
    assert_same_render(&a.luminance, &b.luminance, 1, 0.002, "regional");
}

#[test]
fn global_windows_across_the_dateline_and_near_a_pole_render_as_the_whole_raster() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (2048, 1024);
    let data = lights(w, h, 2);
    let gt = [-180.0, 360.0 / w as f64, 0.0, 90.0, 0.0, -180.0 / h as f64];
    let path = cog(dir.path(), "global", w, h, &data, gt);
    let opts = ReferenceOptions {
        coarse_max_width: 256,
        ..no_black()
    };
    let r = Reference::open_with(&path, &opts).unwrap();
    assert_eq!(r.coarse_level(), 3);
    let whole = Texture::from_luminance(w, h, data, &path).unwrap();
    let earth = EarthModel::Wgs84;
    let o = RenderOptions::default();
    for (label, cam) in [
        // Looking east across the antimeridian, small frame: 10–100 km
        // footprints over 18 km texels.
        (
            "dateline",
            camera_over(-30.0, 179.5, -90.0, 55.0, intrinsics(120, 80, 24.0)),
        ),
        (
            "pole",
            camera_over(84.0, 20.0, 0.0, 55.0, intrinsics(120, 80, 24.0)),
        ),
    ] {
        let (t, report) = r.texture_for_camera_with_report(&cam, &earth).unwrap();
        eprintln!("{label}: {report:?}");
        assert!(!report.windows.is_empty(), "{label}: {report:?}");
        let a = render(&cam, &earth, &t, None, &o).unwrap();
        let b = render(&cam, &earth, &whole, None, &o).unwrap();
        assert_same_render(&a.luminance, &b.luminance, 1, 0.002, label);
    }
    // A window that crosses the antimeridian is one grid with both sides.
    let cam = camera_over(-30.0, 179.5, -90.0, 55.0, intrinsics(120, 80, 24.0));
    let t = r.texture_for_camera(&cam, &earth).unwrap();
    let e = t.grid_extent(0).unwrap();
    assert!(
        e.lon_west_rad.to_degrees() < 180.0
            && (e.lon_west_rad + e.lon_span_rad).to_degrees() > 180.0,
        "{e:?}"
    );
}

#[test]
fn a_regional_raster_over_a_global_one_joins_without_seams() {
    // A VRT of a 0.125° regional raster (with its own lights) placed over
    // a 1° global one: the render through windows equals the render of
    // the VRT read whole, across the regional edge.
    let dir = tempfile::tempdir().unwrap();
    let global = lights(360, 180, 3);
    let g = cog(
        dir.path(),
        "g",
        360,
        180,
        &global,
        [-180.0, 1.0, 0.0, 90.0, 0.0, -1.0],
    );
    let (rw, rh) = (160, 128);
    let regional = lights(rw, rh, 4);
    let rg = cog(
        dir.path(),
        "r",
        rw,
        rh,
        &regional,
        [5.0, 0.125, 0.0, 50.0, 0.0, -0.125],
    );
    let vrt = dir.path().join("ref.vrt");
    crate::io::refbuild::write_reference_vrt(&vrt, &[g, rg]).unwrap();
    let info = crate::io::reference::reference_info(&vrt).unwrap();
    assert_eq!((info.width, info.height), (2880, 1440));
    let opts = ReferenceOptions {
        coarse_max_width: 360,
        ..no_black()
    };
    let r = Reference::open_with(&vrt, &opts).unwrap();
    assert_eq!(r.coarse_level(), 3);
    // The whole VRT at full resolution (4 M texels: fine for a test).
    let reader = WindowReader::open(&vrt).unwrap();
    let bands = reader.read(0, 0, 2880, 1440, 2880, 1440).unwrap();
    let full: Vec<f32> = bands[0]
        .iter()
        .map(|v| if v.is_finite() { v.max(0.0) } else { 0.0 })
        .collect();
    // The regional lights are there at full resolution.
    let at = |lon: f64, lat: f64| {
        full[((90.0 - lat) * 8.0) as usize * 2880 + ((lon + 180.0) * 8.0) as usize]
    };
    let k = regional.iter().position(|&v| v > 0.5).unwrap();
    let (ri, rj) = ((k % rw) as f64, (k / rw) as f64);
    assert_eq!(
        at(5.0 + (ri + 0.5) * 0.125, 50.0 - (rj + 0.5) * 0.125),
        regional[k]
    );
    let whole = Texture::from_luminance(2880, 1440, full, &vrt).unwrap();
    let earth = EarthModel::Wgs84;
    // Over the regional raster's south-east corner (25° E, 34° N), looking
    // south-east: its edges cross the frame.
    let cam = camera_over(37.0, 22.0, -135.0, 40.0, intrinsics(200, 133, 35.0));
    let (t, report) = r.texture_for_camera_with_report(&cam, &earth).unwrap();
    eprintln!("{report:?}");
    assert!(!report.windows.is_empty());
    let o = RenderOptions::default();
    let a = render(&cam, &earth, &t, None, &o).unwrap();
    let b = render(&cam, &earth, &whole, None, &o).unwrap();
    // Both sides of the edge are in the frame.
    let inside = a
        .latlon
        .lat_rad
        .iter()
        .zip(&a.latlon.lon_rad)
        .filter(|(la, lo)| {
            let (la, lo) = (la.to_degrees(), lo.to_degrees());
            (34.0..50.0).contains(&la) && (5.0..25.0).contains(&lo)
        })
        .count();
    let n = a.latlon.lat_rad.iter().filter(|v| !v.is_nan()).count();
    assert!(
        inside > n / 10 && inside < n * 9 / 10,
        "{inside} of {n} pixels inside the regional raster"
    );
    assert_same_render(&a.luminance, &b.luminance, 1, 0.002, "regional over global");
}

#[test]
fn a_plain_2_to_1_jpeg_is_the_texture_it_always_was() {
    let p = crate::testing::repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg");
    let r = Reference::open(&p).unwrap();
    let t = Texture::load(&p).unwrap();
    assert_eq!(r.coarse_level(), 0);
    assert!(r.info().is_none() && r.assumed_global());
    assert_eq!(r.black_level(), t.black_level());
    let earth = EarthModel::Wgs84;
    let cam = camera_over(45.0, 9.0, 0.0, 40.0, intrinsics(160, 107, 24.0));
    let f = r.texture_for_camera(&cam, &earth).unwrap();
    assert_eq!(f.grid_count(), 1);
    let o = RenderOptions::default();
    let a = render(&cam, &earth, &f, None, &o).unwrap();
    let b = render(&cam, &earth, &t, None, &o).unwrap();
    assert_eq!(a.luminance, b.luminance);
}

#[test]
fn colour_rasters_are_decoded_before_they_are_averaged() {
    // An 8-bit sRGB GeoTIFF (no overviews) read at a coarse level: the mean
    // of the linear light, not of the codes (which is darker: a 255 code
    // among three 0s is 0.25 of white, a 64 code only 0.05).
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (512, 256);
    let mut rng = Rng(9);
    let rgb: Vec<u8> = (0..w * h)
        .flat_map(|_| {
            let v = if rng.next_f64() < 0.1 { 255 } else { 0 };
            [v, v, v, 255]
        })
        .collect();
    let p = dir.path().join("colour.tif");
    let gt = [-180.0, 360.0 / w as f64, 0.0, 90.0, 0.0, -180.0 / h as f64];
    crate::io::write_geotiff_rgba(&p, w, h, &rgb, Some(gt), Some(4326)).unwrap();
    let opts = ReferenceOptions {
        coarse_max_width: 128,
        ..no_black()
    };
    let r = Reference::open_with(&p, &opts).unwrap();
    assert_eq!(r.coarse_level(), 2);
    let lin: Vec<f32> = rgb
        .chunks(4)
        .map(|px| if px[0] == 255 { 1.0 } else { 0.0 })
        .collect();
    let whole = Texture::from_luminance(w, h, lin, &p).unwrap();
    let (cw, _, coarse) = r.coarse_global().level(0).unwrap();
    let (_, _, want) = whole.level(2).unwrap();
    assert_eq!(cw, 128);
    let worst = coarse
        .iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(worst < 1e-6, "coarse level vs linear mip: {worst}");
    // Too many colour pixels for the limit: refused, naming the file.
    let small = ReferenceOptions {
        max_colour_pixels: 1000,
        ..opts
    };
    let e = Reference::open_with(&p, &small).unwrap_err().to_string();
    assert!(
        e.contains("colour.tif") && e.contains("reference build"),
        "{e}"
    );
}

#[test]
fn a_frame_the_reference_does_not_cover_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (200, 130);
    let path = cog(
        dir.path(),
        "italy",
        w,
        h,
        &lights(w, h, 5),
        [0.0, 0.1, 0.0, 48.0, 0.0, -0.1],
    );
    let r = Reference::open_with(&path, &no_black()).unwrap();
    let earth = EarthModel::Wgs84;
    // Over the US Midwest.
    let cam = camera_over(40.0, -92.0, 0.0, 30.0, intrinsics(160, 107, 24.0));
    let e = r.texture_for_camera(&cam, &earth).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, Error::NoData { .. }), "{e:?}");
    assert!(
        msg.contains("italy.tif") && msg.contains("covers 0.0%"),
        "{msg}"
    );
    // Over Italy it is fine, and the coverage of the visible ground is
    // judged from the raster's data, not its box.
    let cam = camera_over(42.0, 12.0, 0.0, 10.0, intrinsics(160, 107, 24.0));
    r.texture_for_camera(&cam, &earth).unwrap();
    assert!(r.covers(42f64.to_radians(), 12f64.to_radians()));
    assert!(!r.covers(42f64.to_radians(), 22f64.to_radians()));
}

#[test]
fn a_corrupt_tile_inside_a_vrt_names_the_tile() {
    let dir = tempfile::tempdir().unwrap();
    let good = cog(
        dir.path(),
        "good",
        256,
        128,
        &lights(256, 128, 6),
        [-180.0, 1.40625, 0.0, 90.0, 0.0, -1.40625],
    );
    let (w, h) = (1024, 1024);
    let bad = cog(
        dir.path(),
        "bad_tile",
        w,
        h,
        &lights(w, h, 7),
        [0.0, 0.01, 0.0, 50.0, 0.0, -0.01],
    );
    let vrt = dir.path().join("ref.vrt");
    crate::io::refbuild::write_reference_vrt(&vrt, &[good, bad.clone()]).unwrap();
    // Overwrite the middle of the file (tile data) with garbage.
    let mut bytes = std::fs::read(&bad).unwrap();
    let n = bytes.len();
    for b in &mut bytes[n / 3..2 * n / 3] {
        *b = 0x5A;
    }
    std::fs::write(&bad, bytes).unwrap();
    let opts = ReferenceOptions {
        coarse_max_width: 512,
        ..no_black()
    };
    let msg = match Reference::open_with(&vrt, &opts) {
        Err(e) => e.to_string(),
        Ok(r) => {
            // The coarse level may come from intact overviews; the frame's
            // windows then hit the corrupt tiles.
            let earth = EarthModel::Wgs84;
            let cam = camera_over(45.0, 5.0, 0.0, 0.0, intrinsics(400, 267, 50.0));
            r.texture_for_camera(&cam, &earth).unwrap_err().to_string()
        }
    };
    assert!(
        msg.contains("ref.vrt") && msg.contains("bad_tile.tif"),
        "{msg}"
    );
}

#[test]
fn region_textures_and_linear_windows_read_the_level_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (3072, 2048);
    let data = lights(w, h, 8);
    let gt = [0.0, 0.01, 0.0, 50.0, 0.0, -0.01];
    let path = cog(dir.path(), "regional", w, h, &data, gt);
    let opts = ReferenceOptions {
        coarse_max_width: 256,
        ..no_black()
    };
    let r = Reference::open_with(&path, &opts).unwrap();
    let d = 0.01f64.to_radians();
    let bounds = (
        40f64.to_radians(),
        41f64.to_radians(),
        10f64.to_radians(),
        11.5f64.to_radians(),
    );
    // At the raster's texel: level 0, the raster's own values.
    let lw = r.linear_window(bounds, d).unwrap();
    assert!((lw.geotransform[1] - 0.01).abs() < 1e-12);
    let c = ((lw.geotransform[0] - gt[0]) / 0.01).round() as usize;
    let rr = ((gt[3] - lw.geotransform[3]) / 0.01).round() as usize;
    for (j, i) in [(0, 0), (17, 33), (lw.height - 1, lw.width - 1)] {
        assert_eq!(lw.values[j * lw.width + i], data[(rr + j) * w + c + i]);
    }
    // At 4 texels: level 2, the 4×4 means.
    let lw2 = r.linear_window(bounds, 4.5 * d).unwrap();
    assert!((lw2.geotransform[1] - 0.04).abs() < 1e-12);
    let c2 = ((lw2.geotransform[0] - gt[0]) / 0.01).round() as usize;
    let r2 = ((gt[3] - lw2.geotransform[3]) / 0.01).round() as usize;
    let mean: f64 = (0..4)
        .flat_map(|y| (0..4).map(move |x| (x, y)))
        .map(|(x, y)| f64::from(data[(r2 + y) * w + c2 + x]))
        .sum::<f64>()
        / 16.0;
    assert!(
        (f64::from(lw2.values[0]) - mean).abs() < 1e-5,
        "{} vs {mean}",
        lw2.values[0]
    );
    // Partly outside the raster: only its part is read.
    let off = (
        45f64.to_radians(),
        55f64.to_radians(),
        25f64.to_radians(),
        35f64.to_radians(),
    );
    let lw3 = r.linear_window(off, d).unwrap();
    assert!(lw3.geotransform[0] + lw3.width as f64 * 0.01 <= 30.72 + 1e-9);
    assert!(lw3.geotransform[3] <= 50.0 + 1e-9);
    let away = (
        -10f64.to_radians(),
        -5f64.to_radians(),
        100f64.to_radians(),
        110f64.to_radians(),
    );
    let e = r.linear_window(away, d).unwrap_err().to_string();
    assert!(
        e.contains("regional.tif") && e.contains("does not cover"),
        "{e}"
    );
    // A region texture samples like the whole raster inside the region.
    let whole = Texture::from_grid(
        GridExtent::from_geotransform_deg(gt, w, h),
        data,
        &path,
        None,
        0.0,
    )
    .unwrap();
    let t = r.texture_for_region(bounds, 2.0 * d).unwrap();
    assert_eq!(t.grid_count(), 2);
    let mut rng = Rng(3);
    for _ in 0..2000 {
        let lat = bounds.0 + (bounds.1 - bounds.0) * rng.next_f64();
        let lon = bounds.2 + (bounds.3 - bounds.2) * rng.next_f64();
        let fp = d * (2.0 + 30.0 * rng.next_f64());
        let (a, b) = (t.sample(lat, lon, fp), whole.sample(lat, lon, fp));
        assert!((a - b).abs() < 1e-5, "{a} vs {b} at fp {fp}");
    }
}

#[test]
fn the_window_budget_coarsens_the_finest_levels_first() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (3072, 2048);
    let path = cog(
        dir.path(),
        "regional",
        w,
        h,
        &lights(w, h, 10),
        [0.0, 0.01, 0.0, 50.0, 0.0, -0.01],
    );
    let earth = EarthModel::Wgs84;
    let cam = camera_over(38.0, 12.0, 30.0, 60.0, intrinsics(640, 427, 28.0));
    let roomy = Reference::open_with(
        &path,
        &ReferenceOptions {
            coarse_max_width: 256,
            ..no_black()
        },
    )
    .unwrap();
    let (_, full) = roomy.texture_for_camera_with_report(&cam, &earth).unwrap();
    let total: usize = full.windows.iter().map(|w| w.1 * w.2).sum();
    let tight = Reference::open_with(
        &path,
        &ReferenceOptions {
            coarse_max_width: 256,
            max_window_texels: total / 3,
            ..no_black()
        },
    )
    .unwrap();
    let (t, r) = tight.texture_for_camera_with_report(&cam, &earth).unwrap();
    // What a render reads, known without reading it (the matcher's scale).
    assert_eq!(tight.render_texel_rad(&cam, &earth).unwrap(), t.texel_rad());
    assert_eq!(
        roomy.render_texel_rad(&cam, &earth).unwrap(),
        roomy.texture_for_camera(&cam, &earth).unwrap().texel_rad()
    );
    assert!(
        tight.render_texel_rad(&cam, &earth).unwrap()
            > roomy.render_texel_rad(&cam, &earth).unwrap()
    );
    assert!(r.coarsened_by >= 1, "{r:?}");
    assert!(r.windows.iter().map(|w| w.1 * w.2).sum::<usize>() <= total / 3);
    assert!(r.windows[0].0 >= 1, "{r:?}");
    // Still a full render: nothing is black that was lit.
    let o = RenderOptions::default();
    let a = render(&cam, &earth, &t, None, &o).unwrap();
    let lit = a.luminance.iter().filter(|&&v| v > 0.0).count();
    assert!(lit > a.luminance.len() / 4, "{lit} lit pixels");
}

#[test]
fn the_visible_disc_from_the_iss_is_about_20_degrees_around_the_sub_point() {
    let earth = EarthModel::Wgs84;
    let g = Geodetic::from_degrees(40.0, -90.0, 420_000.0);
    let (a, b, c, d) = visible_disc_bounds(&earth, earth.to_ecef(g), 0.0);
    // Horizon at 420 km: acos(R / (R + h)) ≈ 20.4°.
    assert!(
        (40.0 - a.to_degrees() - 20.4).abs() < 0.3,
        "{}",
        a.to_degrees()
    );
    assert!((b.to_degrees() - 40.0 - 20.4).abs() < 0.3);
    assert!(c.to_degrees() < -90.0 - 26.0 && d.to_degrees() > -90.0 + 26.0);
    let polar = Geodetic::from_degrees(80.0, 0.0, 420_000.0);
    let (_, b, c, d) = visible_disc_bounds(&earth, earth.to_ecef(polar), 0.0);
    assert_eq!((b, c, d), (FRAC_PI_2, -PI, PI));
}
