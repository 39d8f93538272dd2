//! Textured synthetic render (ray cast + footprint-filtered texture sampling)
//! at 1024×683 and 4256×2832, from a real ISS state over the western
//! Mediterranean (ISS053-E-13244's TLE and time), 46° off-nadir.
//!
//! `cargo bench --bench render -- --warm-up-time 1 --measurement-time 5`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use issgeo::camera::{Camera, Intrinsics, OrientationMode, Pointing};
use issgeo::earth::EarthModel;
use issgeo::orbit::Ephemeris;
use issgeo::render::{RenderOptions, render};
use issgeo::texture::Texture;
use issgeo_suite::data;

fn bench_render(c: &mut Criterion) {
    let eph = Ephemeris::from_paths(&[data("tle")]).expect("bundled TLEs");
    let t = chrono::DateTime::parse_from_rfc3339("2017-09-10T01:14:26Z")
        .unwrap()
        .with_timezone(&chrono::Utc);
    let state = eph.state_at(t, chrono::Duration::days(3)).expect("state");
    let texture =
        Texture::load(&data("textures/BlackMarble_VIIRS_4096x2048.jpg")).expect("texture");
    let earth = EarthModel::Wgs84;
    let pointing = Pointing::from_degrees(0.0, 46.0, 8.0, OrientationMode::North);
    let mut group = c.benchmark_group("render");
    group.sample_size(10);
    for (w, h) in [(1024u32, 683u32), (4256, 2832)] {
        let k = Intrinsics {
            width_px: w,
            height_px: h,
            focal_m: 0.024,
            sensor_width_m: 0.036,
            sensor_height_m: 0.0239,
            k1: 0.0,
        };
        let cam = Camera::place(k, &earth, state.pos_ecef_m, state.vel_ecef_m_s, &pointing);
        group.throughput(Throughput::Elements(w as u64 * h as u64));
        group.bench_function(format!("textured_{w}x{h}"), |b| {
            b.iter(|| {
                render(&cam, &earth, &texture, None, &RenderOptions::default()).expect("render")
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
