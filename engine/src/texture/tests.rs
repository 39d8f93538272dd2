use std::f64::consts::{FRAC_PI_2, PI, TAU};

use super::srgb::{decode_lut, luminance};
use super::*;
use crate::testing::{repo_data, shared_data};

/// A small deterministic generator (xorshift64*), values in [0, 1).
struct Rng(u64);
impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random_texture(w: usize, h: usize, seed: u64) -> Texture {
    let mut rng = Rng(seed);
    let data = (0..w * h).map(|_| rng.next_f64() as f32).collect();
    Texture::from_luminance(w, h, data, Path::new("random")).unwrap()
}

/// (lat, lon) in radians of the centre of texel (i, j) of a w×h grid.
fn centre(w: usize, h: usize, i: usize, j: usize) -> (f64, f64) {
    (
        (90.0 - (j as f64 + 0.5) * 180.0 / h as f64).to_radians(),
        (-180.0 + (i as f64 + 0.5) * 360.0 / w as f64).to_radians(),
    )
}

fn texel(t: &Texture, i: usize, j: usize) -> f32 {
    let (w, _, d) = t.level(0).unwrap();
    d[j * w + i]
}

const TINY: f64 = 1e-9;

#[test]
fn grid_must_be_2_to_1() {
    let e =
        Texture::from_luminance(300, 100, vec![0.0; 30_000], Path::new("wide.exr")).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("wide.exr") && msg.contains("300×100") && msg.contains("2:1"),
        "{msg}"
    );
    assert!(Texture::from_luminance(0, 0, vec![], Path::new("empty")).is_err());
    assert!(Texture::from_luminance(8, 4, vec![0.0; 31], Path::new("short")).is_err());
    let mut nan = vec![0.0; 32];
    nan[9] = f32::NAN;
    let e = Texture::from_luminance(8, 4, nan, Path::new("nan.tif"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nan.tif") && e.contains("texel (1, 1)"), "{e}");

    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("crop.png");
    image::RgbImage::new(30, 20).save(&p).unwrap();
    let e = Texture::load(&p).unwrap_err();
    assert!(matches!(e, Error::Decode { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains("crop.png") && msg.contains("30×20"), "{msg}");
}

#[test]
fn unknown_or_missing_files_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("lights.jpg");
    std::fs::write(&p, "not an image").unwrap();
    let msg = Texture::load(&p).unwrap_err().to_string();
    assert!(
        msg.contains("lights.jpg")
            && msg.contains("not a JPEG, PNG, OpenEXR or GDAL-readable raster"),
        "{msg}"
    );
    assert!(matches!(
        Texture::load(&dir.path().join("absent.png")),
        Err(Error::Io { .. })
    ));
    // Truncated files fail, naming the file (the JPEG decoder alone would
    // pad the missing rows with grey).
    let bytes = std::fs::read(repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg")).unwrap();
    let cut = dir.path().join("cut.jpg");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = Texture::load(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.jpg") && e.contains("truncated"), "{e}");
    let png = dir.path().join("full.png");
    image::RgbImage::from_fn(64, 32, |i, j| image::Rgb([(i * 4) as u8, (j * 8) as u8, 7]))
        .save(&png)
        .unwrap();
    let bytes = std::fs::read(&png).unwrap();
    let cut = dir.path().join("cut.png");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let e = Texture::load(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.png"), "{e}");
}

#[test]
fn texel_centres_give_texel_values_and_midpoints_interpolate() {
    let (w, h) = (64, 32);
    let t = random_texture(w, h, 7);
    for j in 0..h {
        for i in 0..w {
            let (lat, lon) = centre(w, h, i, j);
            assert!(
                (t.sample(lat, lon, TINY) - texel(&t, i, j)).abs() < 1e-6,
                "({i}, {j})"
            );
        }
    }
    // Half-way between two centres in longitude and in latitude.
    let (lat, lon) = centre(w, h, 10, 5);
    let east = t.sample(lat, lon + (180.0 / w as f64).to_radians(), TINY);
    assert!((east - 0.5 * (texel(&t, 10, 5) + texel(&t, 11, 5))).abs() < 1e-6);
    let south = t.sample(lat - (90.0 / h as f64).to_radians(), lon, TINY);
    assert!((south - 0.5 * (texel(&t, 10, 5) + texel(&t, 10, 6))).abs() < 1e-6);
    assert_eq!(t.sample(f64::NAN, 0.0, TINY), 0.0);
}

#[test]
fn longitude_wraps_continuously_at_the_dateline() {
    let (w, h) = (128, 64);
    let t = random_texture(w, h, 11);
    let (eps, seam) = (0.001f64.to_radians(), PI);
    for j in 0..h {
        let (lat, _) = centre(w, h, 0, j);
        // Exactly on the antimeridian both sides meet half-way between the
        // last and the first column.
        let mid = 0.5 * (texel(&t, w - 1, j) + texel(&t, 0, j));
        assert!((t.sample(lat, seam, TINY) - mid).abs() < 1e-6);
        assert!((t.sample(lat, -seam, TINY) - mid).abs() < 1e-6);
        // 0.002° apart across the seam on a 2.8° grid: at most 0.002/2.8 of
        // the texel contrast (≤ 1) apart, at every mip level.
        for fp in [TINY, 4.0 * t.texel_rad(), 30.0 * t.texel_rad()] {
            let (a, b) = (
                t.sample(lat, seam - eps, fp),
                t.sample(lat, -seam + eps, fp),
            );
            assert!((a - b).abs() < 1e-3, "row {j} fp {fp}: {a} vs {b}");
            let c = t.sample(lat, seam - eps + 4.0 * TAU, fp);
            assert!((a - c).abs() < 1e-4);
        }
    }
}

#[test]
fn latitude_clamps_at_the_poles() {
    let (w, h) = (32, 16);
    let data: Vec<f32> = (0..w * h)
        .map(|k| (k / w) as f32 + 0.01 * (k % w) as f32)
        .collect();
    let t = Texture::from_luminance(w, h, data, Path::new("rows")).unwrap();
    let (_, lon) = centre(w, h, 3, 0);
    // Above the first row's centre the first row's values (88.8° here).
    assert!((t.sample(1.55, lon, TINY) - texel(&t, 3, 0)).abs() < 1e-6);
    assert!((t.sample(-1.55, lon, TINY) - texel(&t, 3, h - 1)).abs() < 1e-6);
    // Beyond ±90° is the pole itself.
    for fp in [TINY, 0.1, 1.0] {
        assert_eq!(
            t.sample(FRAC_PI_2 + 0.2, lon, fp),
            t.sample(FRAC_PI_2, lon, fp)
        );
        assert_eq!(t.sample(-3.0, lon, fp), t.sample(-FRAC_PI_2, lon, fp));
    }
    // Exactly at the pole any footprint spans the whole parallel: the mean
    // of the polar rows (level 1, the coarser level the 16 taps allow here).
    let (_, _, d) = t.level(0).unwrap();
    let polar_mean = d[..2 * w].iter().sum::<f32>() / (2 * w) as f32;
    assert!((t.sample(FRAC_PI_2, lon, TINY) - polar_mean).abs() < 1e-5);
}

#[test]
fn high_latitudes_filter_east_west_without_blurring_north_south() {
    let (w, h) = (256, 128);
    let rows: Vec<f32> = (0..w * h).map(|k| ((k / w) % 2) as f32).collect();
    let cols: Vec<f32> = (0..w * h).map(|k| ((k % w) % 2) as f32).collect();
    let rows = Texture::from_luminance(w, h, rows, Path::new("rows")).unwrap();
    let cols = Texture::from_luminance(w, h, cols, Path::new("cols")).unwrap();
    // Just under one texel north–south: level 0, no blend with level 1.
    let fp = 0.9 * rows.texel_rad();
    let mut rng = Rng(23);
    for j in [13, 14, 114] {
        // Rows near ±70°: the footprint spans ~2.7 texels east–west.
        let (lat, _) = centre(w, h, 0, j);
        assert!(lat.cos() < 0.35, "{lat}");
        let mut dev_sum = 0.0;
        for _ in 0..200 {
            let lon = (rng.next_f64() - 0.5) * TAU;
            // North–south detail stays (a row centre gives its row's value)…
            assert!((rows.sample(lat, lon, fp) - (j % 2) as f32).abs() < 1e-6);
            // …while east–west detail finer than the footprint is averaged:
            // a box of 2.7 texels leaves at most ±0.14 of this pattern, three
            // bilinear taps at most ±0.25, one tap would range over 0…1.
            let v = cols.sample(lat, lon, fp);
            assert!((v - 0.5).abs() < 0.26, "row {j} lon {lon}: {v}");
            dev_sum += (v - 0.5).abs();
            assert!((cols.sample(lat, lon, 2.5 * fp) - 0.5).abs() < 1e-6);
        }
        assert!(
            dev_sum / 200.0 < 0.12,
            "row {j}: mean deviation {}",
            dev_sum / 200.0
        );
    }
}

#[test]
fn constant_texture_samples_to_the_constant_at_every_footprint() {
    let t = Texture::from_luminance(256, 128, vec![0.37; 256 * 128], Path::new("c")).unwrap();
    let mut rng = Rng(3);
    for k in -8..=1 {
        let fp = 10f64.powi(k);
        for _ in 0..200 {
            let lat = (rng.next_f64() - 0.5) * PI;
            let lon = (rng.next_f64() - 0.5) * 4.0 * PI;
            assert!(
                (t.sample(lat, lon, fp) - 0.37).abs() < 1e-6,
                "fp {fp} at {lat}, {lon}"
            );
        }
    }
}

#[test]
fn checkerboard_filters_to_its_mean_and_keeps_texels_when_magnified() {
    let (w, h) = (256, 128);
    let data: Vec<f32> = (0..w * h).map(|k| ((k % w + k / w) % 2) as f32).collect();
    let t = Texture::from_luminance(w, h, data, Path::new("checker")).unwrap();
    let mut rng = Rng(5);
    // A footprint of two texels or more: level ≥ 1, where every texel is
    // the 2×2 mean. No aliasing anywhere, at any latitude.
    for texels in [2.0, 3.0, 10.0, 100.0] {
        for _ in 0..500 {
            let lat = (rng.next_f64() - 0.5) * PI;
            let lon = (rng.next_f64() - 0.5) * TAU;
            let v = t.sample(lat, lon, texels * t.texel_rad());
            assert!(
                (v - 0.5).abs() < 1e-6,
                "{texels} texels at {lat}, {lon}: {v}"
            );
        }
    }
    // Half a level near the equator: between the bilinear level 0 and the mean.
    for _ in 0..500 {
        let lat = (rng.next_f64() - 0.5) * 0.6;
        let lon = (rng.next_f64() - 0.5) * TAU;
        let v = t.sample(lat, lon, 2f64.sqrt() * t.texel_rad());
        assert!((0.25 - 1e-6..=0.75 + 1e-6).contains(&v), "{v}");
    }
    // Tiny footprint at texel centres: the texels themselves.
    for (i, j) in [(0, 0), (1, 0), (17, 64), (255, 127), (128, 3)] {
        let (lat, lon) = centre(w, h, i, j);
        assert!((t.sample(lat, lon, TINY) - ((i + j) % 2) as f32).abs() < 1e-6);
    }
}

#[test]
fn mip_levels_halve_and_preserve_the_mean() {
    let t = random_texture(200, 100, 13);
    let sizes: Vec<(usize, usize)> = (0..t.level_count())
        .map(|k| {
            let (w, h, _) = t.level(k).unwrap();
            (w, h)
        })
        .collect();
    assert_eq!(
        sizes,
        vec![
            (200, 100),
            (100, 50),
            (50, 25),
            (25, 13),
            (13, 7),
            (7, 4),
            (4, 2),
            (2, 1),
            (1, 1)
        ]
    );
    let mean = |k: usize| {
        let (_, _, d) = t.level(k).unwrap();
        d.iter().map(|&x| x as f64).sum::<f64>() / d.len() as f64
    };
    for k in 1..t.level_count() {
        assert!(
            (mean(k) - mean(0)).abs() < 1e-5,
            "level {k}: {} vs {}",
            mean(k),
            mean(0)
        );
    }
    // An exact halving is the 2×2 box.
    let (w1, _, d1) = t.level(1).unwrap();
    let box00 = 0.25 * (texel(&t, 0, 0) + texel(&t, 1, 0) + texel(&t, 0, 1) + texel(&t, 1, 1));
    assert!((d1[0] - box00).abs() < 1e-6 && w1 == 100);
}

#[test]
fn black_level_options() {
    // 70 % ocean at 0.02, 20 % land at 0.05, 10 % lights at 0.5.
    let (w, h) = (40, 20);
    let data: Vec<f32> = (0..w * h)
        .map(|k| match k % 10 {
            0 => 0.5,
            1 | 2 => 0.05,
            _ => 0.02,
        })
        .collect();
    let src = Path::new("floor");
    let with = |b: BlackLevel| {
        Texture::from_luminance_with(
            w,
            h,
            data.clone(),
            src,
            &TextureOptions {
                black_level: b,
                max_width: None,
            },
        )
    };
    let auto = with(BlackLevel::Auto).unwrap();
    assert!((auto.black_level() - 0.02).abs() < 1e-7);
    assert_eq!((texel(&auto, 0, 0), texel(&auto, 3, 0)), (0.48, 0.0));
    assert!((texel(&auto, 1, 0) - 0.03).abs() < 1e-7);
    let fixed = with(BlackLevel::Fixed(0.1)).unwrap();
    assert_eq!(
        (
            texel(&fixed, 0, 0),
            texel(&fixed, 1, 0),
            texel(&fixed, 3, 0)
        ),
        (0.4, 0.0, 0.0)
    );
    let none = with(BlackLevel::None).unwrap();
    assert_eq!((none.black_level(), texel(&none, 3, 0)), (0.0, 0.02));
    assert!(with(BlackLevel::Fixed(f32::NAN)).is_err());
    // A product whose background is already 0 loses nothing.
    let dark: Vec<f32> = (0..w * h)
        .map(|k| if k % 10 == 0 { 0.5 } else { 0.0 })
        .collect();
    let t = Texture::from_luminance_with(w, h, dark, src, &TextureOptions::default()).unwrap();
    assert_eq!((t.black_level(), texel(&t, 0, 0)), (0.0, 0.5));
}

#[test]
fn max_width_downsamples_by_area() {
    let mut rng = Rng(17);
    let data: Vec<f32> = (0..64 * 32).map(|_| rng.next_f64() as f32).collect();
    let mean = |d: &[f32]| d.iter().map(|&x| x as f64).sum::<f64>() / d.len() as f64;
    let opts = |m| TextureOptions {
        black_level: BlackLevel::None,
        max_width: Some(m),
    };
    let t = Texture::from_luminance_with(64, 32, data.clone(), Path::new("d"), &opts(17)).unwrap();
    assert_eq!((t.width(), t.height()), (16, 8));
    assert!((mean(t.level(0).unwrap().2) - mean(&data)).abs() < 1e-6);
    let (a, b) = (
        data[0] + data[1] + data[2] + data[3],
        data[64] + data[65] + data[66] + data[67],
    );
    let c = data[128..132].iter().sum::<f32>() + data[192..196].iter().sum::<f32>();
    assert!((texel(&t, 0, 0) - (a + b + c) / 16.0).abs() < 1e-6);
    let same =
        Texture::from_luminance_with(64, 32, data.clone(), Path::new("d"), &opts(1000)).unwrap();
    assert_eq!(same.width(), 64);
    assert!(Texture::from_luminance_with(64, 32, data, Path::new("d"), &opts(1)).is_err());
}

#[test]
fn png_and_exr_files_decode_to_linear_luminance() {
    let dir = tempfile::tempdir().unwrap();
    let none = TextureOptions {
        black_level: BlackLevel::None,
        max_width: None,
    };
    let lut = decode_lut(8);
    let rgb = |i: u32, j: u32| [(i * 13) as u8, (j * 29) as u8, ((i + j) * 7) as u8];
    let p = dir.path().join("rgb.png");
    image::RgbImage::from_fn(16, 8, |i, j| image::Rgb(rgb(i, j)))
        .save(&p)
        .unwrap();
    let t = Texture::load_with(&p, &none).unwrap();
    for (i, j) in [(0, 0), (5, 3), (15, 7)] {
        let c = rgb(i, j).map(|v| lut[v as usize]);
        assert!((texel(&t, i as usize, j as usize) - luminance(c[0], c[1], c[2])).abs() < 1e-7);
    }
    // Alpha multiplies the light.
    let p = dir.path().join("rgba.png");
    image::RgbaImage::from_fn(16, 8, |i, _| {
        image::Rgba([255, 255, 255, if i < 8 { 0 } else { 255 }])
    })
    .save(&p)
    .unwrap();
    let t = Texture::load_with(&p, &none).unwrap();
    assert_eq!((texel(&t, 0, 0), texel(&t, 8, 0)), (0.0, 1.0));
    // 16-bit grey.
    let p = dir.path().join("grey16.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(16, 8, |_, _| {
        image::Luma([32768u16])
    })
    .save(&p)
    .unwrap();
    let t = Texture::load_with(&p, &none).unwrap();
    assert!((texel(&t, 2, 2) as f64 - srgb::srgb_to_linear(32768.0 / 65535.0)).abs() < 1e-6);
    // OpenEXR RGB: linear, no transfer function.
    let p = dir.path().join("rgb.exr");
    exr::prelude::write_rgb_file(&p, 16, 8, |x, y| (x as f32, y as f32, 2.0f32)).unwrap();
    let t = Texture::load_with(&p, &none).unwrap();
    assert!((texel(&t, 3, 5) - luminance(3.0, 5.0, 2.0)).abs() < 1e-5);
    // OpenEXR with a single Y channel.
    use exr::prelude::*;
    let y: Vec<f32> = (0..16 * 8).map(|k| k as f32 * 0.5).collect();
    let chans = AnyChannels::sort(vec![AnyChannel::new("Y", FlatSamples::F32(y))].into());
    let layer = Layer::new(
        (16, 8),
        LayerAttributes::named("lights"),
        Encoding::default(),
        chans,
    );
    let p = dir.path().join("y.exr");
    Image::from_layer(layer).write().to_file(&p).unwrap();
    let t = Texture::load_with(&p, &none).unwrap();
    assert_eq!(texel(&t, 3, 2), (2 * 16 + 3) as f32 * 0.5);
}

/// Paris (48.86 N, 2.35 E) against the open Atlantic (45 N, 30 W).
fn check_paris_vs_atlantic(t: &Texture) {
    let fp = t.texel_rad();
    let paris = t.sample(48.86f64.to_radians(), 2.35f64.to_radians(), fp);
    let atlantic = t.sample(45f64.to_radians(), (-30f64).to_radians(), fp);
    // The ocean floor (≈ sRGB (5, 5, 15) = 0.00175) is gone; Paris is lit.
    assert!(atlantic < 1e-4, "Atlantic {atlantic}");
    assert!(paris > 0.3, "Paris {paris}");
    assert!(
        (t.black_level() - 0.001_75).abs() < 2e-4,
        "black level {}",
        t.black_level()
    );
}

#[test]
fn black_marble_fixture_paris_is_lit_and_the_ocean_is_black() {
    let t = Texture::load(&repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg")).unwrap();
    assert_eq!((t.width(), t.height(), t.level_count()), (4096, 2048, 13));
    check_paris_vs_atlantic(&t);
}

#[test]
fn black_marble_shared_8192_paris_is_lit_and_the_ocean_is_black() {
    let Some(p) = shared_data("textures/BlackMarble_VIIRS_gibs_platecarree_8192x4096.jpg") else {
        return;
    };
    let t = Texture::load(&p).unwrap();
    assert_eq!((t.width(), t.height()), (8192, 4096));
    check_paris_vs_atlantic(&t);
    let small = Texture::load_with(
        &p,
        &TextureOptions {
            max_width: Some(2048),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!((small.width(), small.height()), (2048, 1024));
    check_paris_vs_atlantic(&small);
}

#[test]
fn geotiff_global_grids_load_and_others_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let none = TextureOptions {
        black_level: BlackLevel::None,
        max_width: None,
    };
    let (w, h) = (16usize, 8usize);
    let gt = [-180.0, 360.0 / w as f64, 0.0, 90.0, 0.0, -180.0 / h as f64];
    // One band of radiance with a NaN (nodata) texel.
    let mut rad: Vec<f32> = (0..w * h).map(|k| k as f32 * 0.25).collect();
    rad[5] = f32::NAN;
    let p = dir.path().join("radiance.tif");
    crate::io::write_geotiff_f32(&p, w, h, &[&rad], &["radiance"], Some(gt), Some(4326)).unwrap();
    let t = Texture::load_with(&p, &none).unwrap();
    assert_eq!((t.width(), t.height()), (w, h));
    assert_eq!(
        (texel(&t, 3, 2), texel(&t, 5, 0)),
        ((2 * w + 3) as f32 * 0.25, 0.0)
    );
    // A 0…360° grid is rotated to start at the antimeridian.
    let p = dir.path().join("greenwich.tif");
    let gt0 = [0.0, gt[1], 0.0, 90.0, 0.0, gt[5]];
    crate::io::write_geotiff_f32(&p, w, h, &[&rad], &[], Some(gt0), Some(4326)).unwrap();
    let t = Texture::load_with(&p, &none).unwrap();
    assert_eq!(texel(&t, w / 2 + 3, 2), (2 * w + 3) as f32 * 0.25);
    // RGBA 8-bit: sRGB-decoded luminance times alpha.
    let rgba: Vec<u8> = (0..w * h)
        .flat_map(|k| [200, 100, 50, if k % 2 == 0 { 255 } else { 0 }])
        .collect();
    let p = dir.path().join("colour.tif");
    crate::io::write_geotiff_rgba(&p, w, h, &rgba, Some(gt), Some(4326)).unwrap();
    let t = Texture::load_with(&p, &none).unwrap();
    let lut = decode_lut(8);
    assert!((texel(&t, 0, 0) - luminance(lut[200], lut[100], lut[50])).abs() < 1e-6);
    assert_eq!(texel(&t, 1, 0), 0.0);
    // A regional crop is not a global texture.
    let p = dir.path().join("crop.tif");
    let crop = [0.0, 0.005, 0.0, 48.0, 0.0, -0.005];
    crate::io::write_geotiff_f32(&p, w, h, &[&rad], &[], Some(crop), Some(4326)).unwrap();
    let msg = Texture::load(&p).unwrap_err().to_string();
    assert!(
        msg.contains("crop.tif") && msg.contains("not a global lon/lat grid"),
        "{msg}"
    );
    // Nor is a projected one (web mercator).
    let p = dir.path().join("mercator.tif");
    crate::io::write_geotiff_f32(&p, w, h, &[&rad], &[], Some(gt), Some(3857)).unwrap();
    let msg = Texture::load(&p).unwrap_err().to_string();
    assert!(
        msg.contains("mercator.tif") && msg.contains("projected"),
        "{msg}"
    );
}

#[test]
fn fast_helpers_match_libm() {
    // log2: exact at powers of two (whole mip levels), ≤ 2e-5 of a level
    // elsewhere, continuous across octaves.
    for e in -20..=20 {
        let x = 2f32.powi(e);
        assert_eq!(fast_log2(x), e as f32);
        let below = fast_log2(x * (1.0 - f32::EPSILON));
        assert!((below - e as f32).abs() < 2e-5, "{e}: {below}");
    }
    let mut rng = Rng(29);
    for _ in 0..100_000 {
        let x = 2f64.powf(40.0 * rng.next_f64() - 20.0) as f32;
        assert!((fast_log2(x) - x.log2()).abs() < 2e-5, "{x}");
    }
    // cos φ: within 1e-9, exactly 0 at the poles, relative accuracy kept
    // near them (the east–west footprint is fp / cos φ).
    for k in 0..=100_000 {
        let lat = -FRAC_PI_2 + PI * k as f64 / 100_000.0;
        let (c, want) = (cos_lat(lat), lat.cos());
        assert!((c - want).abs() < 1e-9, "{lat}: {c} vs {want}");
        if want > 1e-12 {
            assert!((c / want - 1.0).abs() < 1e-9, "{lat}: {c} vs {want}");
        }
    }
    assert_eq!((cos_lat(FRAC_PI_2), cos_lat(-FRAC_PI_2)), (0.0, 0.0));
    // x − ⌊x⌋ for the values the sampler wraps.
    for x in [
        0.0,
        0.25,
        0.999,
        1.0,
        1.5,
        -0.25,
        -1.0,
        -3.75,
        7.125,
        1e12 + 0.5,
        -1e12 - 0.5,
    ] {
        let (f, want) = (fract_floor(x), x - x.floor());
        assert!(
            (f - want).abs() < 1e-12 && (0.0..1.0).contains(&f),
            "{x}: {f}"
        );
    }
    assert_eq!(fract_floor(1e300), 0.0);
}

/// The sampler as its documentation states it, written plainly (libm
/// floor/log2/cos, f64 throughout, one bilinear lookup per tap and level).
fn reference_sample(t: &Texture, lat_rad: f64, lon_rad: f64, footprint_rad: f64) -> f32 {
    let bilinear = |k: usize, u: f64, v: f64| -> f64 {
        let (w, h, d) = t.level(k).unwrap();
        let x = u * w as f64 - 0.5;
        let y = (v * h as f64 - 0.5).clamp(0.0, (h - 1) as f64);
        let (fx, fy) = (x - x.floor(), y - y.floor());
        let i0 = (x.floor() as i64).rem_euclid(w as i64) as usize;
        let i1 = (i0 + 1) % w;
        let j0 = y.floor() as usize;
        let j1 = (j0 + 1).min(h - 1);
        let at = |i: usize, j: usize| d[j * w + i] as f64;
        let top = at(i0, j0) * (1.0 - fx) + at(i1, j0) * fx;
        let bottom = at(i0, j1) * (1.0 - fx) + at(i1, j1) * fx;
        top * (1.0 - fy) + bottom * fy
    };
    let lat = lat_rad.clamp(-FRAC_PI_2, FRAC_PI_2);
    let fp = footprint_rad.max(0.0);
    let t0 = t.texel_rad();
    let ns = fp / t0;
    let ew_rad = (fp / lat.cos().max(1e-300)).min(TAU);
    let ew = ew_rad / t0;
    let ratio = ew / ns.max(1.0);
    let taps = if ratio > 1.5 {
        (ratio - 0.5).ceil().min(Texture::MAX_ANISOTROPY as f64) as usize
    } else {
        1
    };
    let lod = ns.max(ew / taps as f64).log2();
    let last = t.level_count() - 1;
    let trilinear = |u: f64, v: f64| -> f64 {
        if !(lod > 0.0) {
            bilinear(0, u, v)
        } else if lod >= last as f64 {
            bilinear(last, u, v)
        } else {
            let k = lod.floor() as usize;
            let f = lod - k as f64;
            bilinear(k, u, v) * (1.0 - f) + bilinear(k + 1, u, v) * f
        }
    };
    let v = (FRAC_PI_2 - lat) / PI;
    let u = (lon_rad + PI) / TAU;
    let step = ew_rad / (TAU * taps as f64);
    let first = u - 0.5 * ew_rad / TAU + 0.5 * step;
    let sum: f64 = (0..taps)
        .map(|m| {
            let um = if taps == 1 {
                u
            } else {
                first + m as f64 * step
            };
            trilinear(um - um.floor(), v)
        })
        .sum();
    (sum / taps as f64) as f32
}

#[test]
fn fast_sampler_matches_the_plain_reference() {
    // Random positions (all latitudes, longitudes over several turns) and
    // footprints from 1/100 to 1000 texels: every path of the sampler
    // (magnified, one tap, anisotropic, coarsest level, poles).
    for (t, label) in [
        (random_texture(128, 64, 31), "random 128×64"),
        (
            Texture::load(&repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg")).unwrap(),
            "Black Marble",
        ),
    ] {
        let mut rng = Rng(37);
        let mut worst = 0f32;
        for k in 0..200_000 {
            let lat = if k % 50 == 0 {
                FRAC_PI_2 * (1.0 - 1e-4 * rng.next_f64())
            } else {
                (2.0 * rng.next_f64() - 1.0).asin()
            };
            let lon = (rng.next_f64() - 0.5) * 3.0 * TAU;
            let fp = t.texel_rad() * 10f64.powf(5.0 * rng.next_f64() - 2.0);
            let (a, b) = (t.sample(lat, lon, fp), reference_sample(&t, lat, lon, fp));
            // f32 blending and the 2e-5-of-a-level log2: a few 1e-6 of the
            // texel contrast (≤ 1 here).
            worst = worst.max((a - b).abs());
            assert!(
                (a - b).abs() < 1e-4,
                "{label}: {lat}, {lon}, {fp}: {a} vs {b}"
            );
        }
        eprintln!("{label}: worst |fast − reference| {worst:.2e}");
    }
}
