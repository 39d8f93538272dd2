//! `Texture::sample` throughput: 1e6 samples per iteration.
//!
//! - `random`: positions uniform on the sphere, footprints log-uniform from
//!   0.1 to 100 level-0 texels (every mip level, cache-hostile);
//! - `coherent`: a 1000×1000 grid over 20°×20° around Paris with a
//!   footprint of one texel, in row order, as a render reads it.
//!
//! Textures: the repository fixture (4096×2048), and the shared 16384×8192
//! Black Marble when `../shared/data` is present.
//!
//! Run: `cargo bench --bench texture -- --warm-up-time 1 --measurement-time 5`

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use issgeo::texture::Texture;

const N: usize = 1_000_000;

/// xorshift64*: deterministic inputs without a dependency.
struct Rng(u64);
impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random_queries(t: &Texture) -> Vec<(f64, f64, f64)> {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    (0..N)
        .map(|_| {
            let lat = (2.0 * rng.next_f64() - 1.0).asin();
            let lon = (rng.next_f64() - 0.5) * std::f64::consts::TAU;
            let fp = t.texel_rad() * 10f64.powf(3.0 * rng.next_f64() - 1.0);
            (lat, lon, fp)
        })
        .collect()
}

fn coherent_queries(t: &Texture) -> Vec<(f64, f64, f64)> {
    let (lat0, lon0, span) = (
        48.86f64.to_radians(),
        2.35f64.to_radians(),
        20f64.to_radians(),
    );
    (0..N)
        .map(|k| {
            let (r, c) = ((k / 1000) as f64, (k % 1000) as f64);
            (
                lat0 + span * (0.5 - r / 1000.0),
                lon0 + span * (c / 1000.0 - 0.5),
                t.texel_rad(),
            )
        })
        .collect()
}

fn bench_texture(c: &mut Criterion, label: &str, t: &Texture) {
    let mut g = c.benchmark_group(format!("texture_sample/{label}"));
    g.throughput(Throughput::Elements(N as u64));
    g.sample_size(10);
    for (name, q) in [
        ("random", random_queries(t)),
        ("coherent", coherent_queries(t)),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut acc = 0f32;
                for &(lat, lon, fp) in &q {
                    acc += t.sample(black_box(lat), black_box(lon), black_box(fp));
                }
                black_box(acc)
            })
        });
    }
    g.finish();
}

fn texture(c: &mut Criterion) {
    let fixture = issgeo::testing::repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg");
    match Texture::load(&fixture) {
        Ok(t) => bench_texture(c, "4096x2048", &t),
        Err(e) => eprintln!("skipping the fixture texture: {e}"),
    }
    let big = issgeo::testing::shared_data_root()
        .join("textures/BlackMarble_VIIRS_gibs_platecarree_16384x8192.jpg");
    if Path::new(&big).exists() {
        match Texture::load(&big) {
            Ok(t) => bench_texture(c, "16384x8192", &t),
            Err(e) => eprintln!("skipping the 16384×8192 texture: {e}"),
        }
    } else {
        eprintln!(
            "notice: {} not found, 16384×8192 bench skipped",
            big.display()
        );
    }
}

criterion_group!(benches, texture);
criterion_main!(benches);
