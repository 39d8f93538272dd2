//! Orbit stage throughput: SGP4 propagation of one ISS TLE to 100,000 times
//! over one day (as `../shared/peers/sgp4/bench_sgp4.py --n 100000` does with
//! python sgp4), and the full per-instant path used by the ground track
//! (closest set + SGP4 + TEME→ECEF + WGS84 sub-point).
//!
//! Run: `cargo bench --bench orbit -- --warm-up-time 1 --measurement-time 5`

use std::hint::black_box;
use std::path::Path;

use chrono::{DateTime, Duration, Utc};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::DVec3;
use issgeo::earth::EarthModel;
use issgeo::orbit::{Ephemeris, default_max_gap};

/// The TLE of the python peer benchmark (python-sgp4's documentation).
const TLE: &str = "1 25544U 98067A   19343.69339541  .00001764  00000-0  38792-4 0  9991\n\
                   2 25544  51.6439 211.2001 0007417  17.6667  85.6398 15.50103472202482\n";
const N: usize = 100_000;

fn times(epoch: DateTime<Utc>) -> Vec<DateTime<Utc>> {
    // Evenly over one day from the epoch: 0.864 s apart.
    (0..N as i64)
        .map(|i| epoch + Duration::nanoseconds(i * 86_400_000_000_000 / N as i64))
        .collect()
}

fn bench(c: &mut Criterion) {
    let eph = match Ephemeris::from_tle_str(TLE, Path::new("bench.tle")) {
        Ok(e) => e,
        Err(e) => panic!("bench TLE: {e}"),
    };
    let set = &eph.sets()[0];
    let ts = times(set.epoch);
    let max_gap = default_max_gap();
    let mut g = c.benchmark_group("orbit");
    g.throughput(Throughput::Elements(N as u64));
    g.sample_size(20);
    g.bench_function("sgp4_teme_1e5", |b| {
        b.iter(|| {
            let mut acc = DVec3::ZERO;
            for &t in &ts {
                if let Ok((p, _)) = set.propagate_teme(black_box(t)) {
                    acc += p;
                }
            }
            black_box(acc)
        })
    });
    g.bench_function("state_at_subpoint_wgs84_1e5", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for &t in &ts {
                if let Ok(s) = eph.state_at(black_box(t), max_gap) {
                    acc += s.subpoint(&EarthModel::Wgs84).lat_rad;
                }
            }
            black_box(acc)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
