//! Rendering from a tiled reference read by window ([`Reference`]), over
//! the western Mediterranean from a real ISS state (ISS053-E-13244's TLE
//! and time, 46° off nadir, 24 mm), as `benches/render.rs` does from the
//! bundled texture held whole.
//!
//! The reference: when `../shared/data` is present, a VRT of the 0.005°
//! Italy crop (Black Marble z8) over the 16384×8192 Black Marble mosaic,
//! both as luminance COGs made by `issgeo reference build`'s code (built
//! once into `target/bench-fixtures/`, ~30 s); otherwise a luminance COG of
//! the bundled 4096×2048 texture read with a 1024-wide coarse level, so
//! that it too is read by window.
//!
//! - `warm_WxH`: [`render`] from the frame's texture already read (what
//!   every render after the first of a frame costs; target ≤ 40 ms at
//!   1024×683);
//! - `cold_WxH`: [`Reference::texture_for_camera`] (plan, GDAL window reads
//!   at the levels the footprints need, mips) and the render: the first
//!   render of a frame;
//! - `windows_WxH`: the window reads alone;
//! - `whole_warm_1024x683`: the old path for comparison, the global image
//!   (the 16k mosaic, or the bundled texture) decoded whole into memory.
//!
//! `cargo bench --bench reference -- --warm-up-time 1 --measurement-time 5`

use std::path::Path;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use issgeo::camera::{Camera, Intrinsics, OrientationMode, Pointing};
use issgeo::earth::EarthModel;
use issgeo::orbit::Ephemeris;
use issgeo::render::{RenderOptions, render};
use issgeo::texture::build::{BuildOptions, BuildSource, build_reference};
use issgeo::texture::{Reference, ReferenceOptions, Texture};
use issgeo_suite::{data, shared_data};

/// Build (once) and open the bench reference; its description and the
/// global image it was made from (rendered whole for comparison).
fn reference() -> (Reference, String, std::path::PathBuf) {
    let dir = issgeo_suite::repo_root().join("target/bench-fixtures/reference");
    std::fs::create_dir_all(&dir).expect("fixture folder");
    let big = shared_data("textures/BlackMarble_VIIRS_gibs_platecarree_16384x8192.jpg");
    let italy =
        shared_data("textures/regional_z8/BlackMarble_VIIRS_gibs_z8_italy_wmed_0.005deg.jpg");
    let build = |out: &Path, sources: Vec<BuildSource>| {
        if !out.exists() {
            eprintln!("building the bench reference {} (once)", out.display());
            build_reference(&sources, out, &BuildOptions::default(), &mut |_, _| true)
                .expect("reference build");
        }
    };
    match (big, italy) {
        (Some(big), Some(italy)) => {
            let whole = big.clone();
            let out = dir.join("bm16k_italy.vrt");
            build(
                &out,
                vec![
                    BuildSource {
                        path: big,
                        bounds_deg: None,
                    },
                    BuildSource {
                        path: italy,
                        bounds_deg: Some([0.0, 35.0, 20.0, 48.0]),
                    },
                ],
            );
            let r = Reference::open(&out).expect("open the VRT");
            (r, "VRT: Italy 0.005° over the 16k mosaic".into(), whole)
        }
        _ => {
            let out = dir.join("bundled4096.tif");
            build(
                &out,
                vec![BuildSource {
                    path: data("textures/BlackMarble_VIIRS_4096x2048.jpg"),
                    bounds_deg: None,
                }],
            );
            let opts = ReferenceOptions {
                coarse_max_width: 1024,
                ..Default::default()
            };
            let r = Reference::open_with(&out, &opts).expect("open the COG");
            (
                r,
                "COG of the bundled 4096×2048, coarse level 1024".into(),
                data("textures/BlackMarble_VIIRS_4096x2048.jpg"),
            )
        }
    }
}

fn camera(w: u32, h: u32, eph: &Ephemeris, earth: &EarthModel) -> Camera {
    let t = chrono::DateTime::parse_from_rfc3339("2017-09-10T01:14:26Z")
        .unwrap()
        .with_timezone(&chrono::Utc);
    let state = eph.state_at(t, chrono::Duration::days(3)).expect("state");
    let k = Intrinsics {
        width_px: w,
        height_px: h,
        focal_m: 0.024,
        sensor_width_m: 0.036,
        sensor_height_m: 0.0239,
        k1: 0.0,
    };
    let pointing = Pointing::from_degrees(0.0, 46.0, 8.0, OrientationMode::North);
    Camera::place(k, earth, state.pos_ecef_m, state.vel_ecef_m_s, &pointing)
}

fn bench_reference(c: &mut Criterion) {
    let eph = Ephemeris::from_paths(&[data("tle")]).expect("bundled TLEs");
    let earth = EarthModel::Wgs84;
    let (r, what, whole_path) = reference();
    eprintln!("reference: {what}");
    let opts = RenderOptions::default();
    let mut group = c.benchmark_group("reference");
    group.sample_size(10);
    for (w, h) in [(1024u32, 683u32), (4256, 2832)] {
        let cam = camera(w, h, &eph, &earth);
        let (t, report) = r
            .texture_for_camera_with_report(&cam, &earth)
            .expect("windows");
        eprintln!(
            "{w}x{h}: windows (level, width, height) {:?}, {} texels with mips ({:.0} MB)",
            report.windows,
            t.texel_count(),
            t.texel_count() as f64 * 4.0 / 1e6
        );
        group.throughput(Throughput::Elements(u64::from(w) * u64::from(h)));
        group.bench_function(format!("warm_{w}x{h}"), |b| {
            b.iter(|| render(&cam, &earth, &t, None, &opts).expect("render"))
        });
        group.bench_function(format!("cold_{w}x{h}"), |b| {
            b.iter(|| {
                let t = r.texture_for_camera(&cam, &earth).expect("windows");
                render(&cam, &earth, &t, None, &opts).expect("render")
            })
        });
        group.bench_function(format!("windows_{w}x{h}"), |b| {
            b.iter(|| r.texture_for_camera(&cam, &earth).expect("windows"))
        });
    }
    // The old path in the same run (the machine's load moves both alike):
    // the global image decoded whole into one texture.
    let whole = Texture::load(&whole_path).expect("whole texture");
    let cam = camera(1024, 683, &eph, &earth);
    group.throughput(Throughput::Elements(1024 * 683));
    group.bench_function("whole_warm_1024x683", |b| {
        b.iter(|| render(&cam, &earth, &whole, None, &opts).expect("render"))
    });
    group.finish();
}

criterion_group!(benches, bench_reference);
criterion_main!(benches);
