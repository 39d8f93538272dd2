//! Ray casting throughput: a whole-frame latitude/longitude map from 420 km,
//! 30° off nadir (Nikon D3S, 28 mm), on the sphere, the WGS84 ellipsoid and
//! terrain. Throughput is in pixels (one ray each).
//!
//! Run: `cargo bench --bench raycast -- --warm-up-time 1 --measurement-time 5`
//!
//! The machine is shared: besides wall-clock time, the `cpu_*` groups
//! measure the CPU time of the whole process (all threads, from
//! /proc/self/task/*/schedstat), which other processes do not inflate;
//! their throughput unit is rays per CPU-second (×2 for two idle cores).
//!
//! Terrain cases: a synthetic 30″ (≈ 0.9 km) DEM over the frame's footprint
//! (the density of SRTM30 / Copernicus GLO-90 resampled), and the real ETOPO20
//! fixture of the repository (20′ cells, Mexico).

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use issgeo::camera::{Camera, Intrinsics, OrientationMode, Pointing};
use issgeo::earth::{EarthModel, Enu, Geodetic};
use issgeo::raycast::{DemGrid, Terrain, footprint_bounds, latlon_map, latlon_map_into};

/// Camera 420 km above Mexico City, pitched 30° towards the north-east.
fn camera(earth: &EarthModel, width_px: u32, height_px: u32) -> Camera {
    let k = Intrinsics {
        width_px,
        height_px,
        focal_m: 0.028,
        sensor_width_m: 0.036,
        sensor_height_m: 0.0239,
        k1: 0.0,
    };
    let sub = Geodetic::from_degrees(19.4, -99.1, 420_000.0);
    let enu = Enu::at(sub.lat_rad, sub.lon_rad);
    let vel = (enu.north * 0.8 + enu.east * 0.6) * 7_660.0;
    let p = Pointing::from_degrees(-45.0, 30.0, 0.0, OrientationMode::North);
    Camera::place(k, earth, earth.to_ecef(sub), vel, &p)
}

/// Rolling hills 0…3 000 m at `step_deg` over the camera's footprint.
fn synthetic_terrain(cam: &Camera, earth: &EarthModel, step_deg: f64) -> Terrain {
    let (lat0, lat1, lon0, lon1) =
        footprint_bounds(cam, earth, 0.2f64.to_radians()).expect("footprint");
    let step = step_deg.to_radians();
    let rows = ((lat1 - lat0) / step).ceil() as usize + 1;
    let cols = ((lon1 - lon0) / step).ceil() as usize + 1;
    let mut heights_m = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        for c in 0..cols {
            let (lat, lon) = (lat1 - r as f64 * step, lon0 + c as f64 * step);
            let h = 1_500.0
                + 900.0 * (lat * 170.0).sin() * (lon * 130.0).cos()
                + 600.0 * (lat * 900.0 + lon * 700.0).sin();
            heights_m.push(h as f32);
        }
    }
    let dem = DemGrid {
        lat0_rad: lat1,
        lon0_rad: lon0,
        dlat_rad: step,
        dlon_rad: step,
        rows,
        cols,
        heights_m,
        nodata: None,
    };
    Terrain::from_dem(&dem, earth, None).expect("terrain")
}

fn etopo_terrain(cam: &Camera, earth: &EarthModel) -> Terrain {
    let path = issgeo::testing::repo_data("dem/mexico_etopo20.tif");
    let bounds = footprint_bounds(cam, earth, 0.5f64.to_radians()).expect("footprint");
    let mut dem = issgeo::io::dem::read_dem(&path, Some(bounds)).expect("ETOPO20 fixture");
    dem.clamp_min_height(0.0);
    Terrain::from_dem(&dem, earth, Some(bounds)).expect("terrain")
}

fn bench_latlon_map(c: &mut Criterion) {
    let wgs84 = EarthModel::Wgs84;
    let fine = synthetic_terrain(&camera(&wgs84, 4256, 2832), &wgs84, 30.0 / 3600.0);
    let etopo = etopo_terrain(&camera(&wgs84, 4256, 2832), &wgs84);
    eprintln!(
        "terrain 30\": {} triangles, heights {:?} m, vertex rounding {:.4} m; ETOPO20: {} triangles",
        fine.triangle_count(),
        fine.height_range_m(),
        fine.vertex_rounding_m(),
        etopo.triangle_count()
    );
    for (w, h) in [(1024u32, 683u32), (4256, 2832)] {
        let mut group = c.benchmark_group(format!("latlon_map_{w}x{h}"));
        group.throughput(Throughput::Elements(w as u64 * h as u64));
        group.sample_size(10);
        let cases: [(&str, EarthModel, Option<&Terrain>); 4] = [
            ("sphere", EarthModel::PAPER_SPHERE, None),
            ("ellipsoid", wgs84, None),
            ("terrain_30arcsec", wgs84, Some(&fine)),
            ("terrain_etopo20", wgs84, Some(&etopo)),
        ];
        for (name, earth, terrain) in cases {
            let cam = camera(&earth, w, h);
            group.bench_function(BenchmarkId::from_parameter(name), |b| {
                b.iter(|| latlon_map(&cam, &earth, terrain))
            });
        }
        // The same into reused buffers: without the 2 × 8 bytes per pixel of
        // fresh (page-faulted) memory that `latlon_map` returns.
        for (name, earth) in [
            ("sphere_into", EarthModel::PAPER_SPHERE),
            ("ellipsoid_into", wgs84),
        ] {
            let cam = camera(&earth, w, h);
            let mut map = latlon_map(&cam, &earth, None);
            group.bench_function(BenchmarkId::from_parameter(name), |b| {
                b.iter(|| latlon_map_into(&cam, &earth, None, &mut map))
            });
        }
        group.finish();
    }
}

/// CPU time of this process (all threads), nanoseconds.
fn process_cpu_ns() -> u64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0;
    };
    tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum()
}

/// Criterion measurement: process CPU time instead of wall-clock time.
struct CpuTime;

impl Measurement for CpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        process_cpu_ns()
    }
    fn end(&self, start: u64) -> u64 {
        process_cpu_ns().saturating_sub(start)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &CpuFormatter
    }
}

struct CpuFormatter;

impl ValueFormatter for CpuFormatter {
    fn scale_values(&self, _typical_ns: f64, values: &mut [f64]) -> &'static str {
        values.iter_mut().for_each(|v| *v /= 1e6);
        "ms-cpu"
    }
    fn scale_throughputs(
        &self,
        _typical: f64,
        throughput: &Throughput,
        values: &mut [f64],
    ) -> &'static str {
        let n = match throughput {
            Throughput::Elements(n) => *n as f64,
            _ => return "?",
        };
        values.iter_mut().for_each(|v| *v = n * 1e3 / *v);
        "Mrays/cpu-s"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

fn bench_cpu(c: &mut Criterion<CpuTime>) {
    let wgs84 = EarthModel::Wgs84;
    let fine = synthetic_terrain(&camera(&wgs84, 4256, 2832), &wgs84, 30.0 / 3600.0);
    let etopo = etopo_terrain(&camera(&wgs84, 4256, 2832), &wgs84);
    for (w, h) in [(1024u32, 683u32), (4256, 2832)] {
        let mut group = c.benchmark_group(format!("cpu_latlon_map_{w}x{h}"));
        group.throughput(Throughput::Elements(w as u64 * h as u64));
        group.sample_size(10);
        for (name, earth) in [
            ("sphere_into", EarthModel::PAPER_SPHERE),
            ("ellipsoid_into", wgs84),
        ] {
            let cam = camera(&earth, w, h);
            let mut map = latlon_map(&cam, &earth, None);
            group.bench_function(BenchmarkId::from_parameter(name), |b| {
                b.iter(|| latlon_map_into(&cam, &earth, None, &mut map))
            });
        }
        if w == 1024 {
            for (name, terrain) in [("terrain_30arcsec", &fine), ("terrain_etopo20", &etopo)] {
                let cam = camera(&wgs84, w, h);
                let mut map = latlon_map(&cam, &wgs84, Some(terrain));
                group.bench_function(BenchmarkId::from_parameter(name), |b| {
                    b.iter(|| latlon_map_into(&cam, &wgs84, Some(terrain), &mut map))
                });
            }
        }
        group.finish();
    }
}

criterion_group!(benches, bench_latlon_map);
criterion_group! {
    name = cpu;
    config = Criterion::default().with_measurement(CpuTime);
    targets = bench_cpu
}
criterion_main!(benches, cpu);
