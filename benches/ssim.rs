//! SSIM (Gaussian window, σ = 1.5) on S×S grayscale pairs in [0, 1], S = 1024 and
//! 2048: a textured image and a blurred, noisy copy, as in
//! ../shared/peers/ssim/bench_ssim.py (whose `gaussian` variant is the same
//! computation in scikit-image).
//!
//! `cargo bench --bench ssim -- --warm-up-time 1 --measurement-time 5`

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use issgeo::orientation::ssim::{GrayF32, ssim};
use std::hint::black_box;

/// splitmix64 values in [0, 1).
fn noise(n: usize, seed: u64) -> Vec<f32> {
    issgeo::testing::uniform_f32(n, seed)
}

/// Box blur of radius `r` along rows then columns (edges clamped).
fn box_blur(img: &[f32], s: usize, r: usize) -> Vec<f32> {
    let pass = |src: &[f32], stride_along: usize, stride_across: usize| {
        let mut out = vec![0.0f32; src.len()];
        for line in 0..s {
            for i in 0..s {
                let lo = i.saturating_sub(r);
                let hi = (i + r).min(s - 1);
                let sum: f32 = (lo..=hi)
                    .map(|k| src[line * stride_across + k * stride_along])
                    .sum();
                out[line * stride_across + i * stride_along] = sum / (hi - lo + 1) as f32;
            }
        }
        out
    };
    let h = pass(img, 1, s);
    pass(&h, s, 1)
}

/// Multi-scale texture in [0, 1] and a softened, noisy copy.
fn pair(s: usize) -> (GrayF32, GrayF32) {
    let mut a = vec![0.0f32; s * s];
    for (k, (r, amp)) in [(1usize, 0.5f32), (4, 1.0), (16, 2.0)]
        .into_iter()
        .enumerate()
    {
        let n = box_blur(&noise(s * s, 3 + k as u64), s, r);
        for (v, e) in a.iter_mut().zip(&n) {
            *v += amp * (e - 0.5) * r as f32;
        }
    }
    let (lo, hi) = a
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
    a.iter_mut().for_each(|v| *v = (*v - lo) / (hi - lo));
    let e = noise(s * s, 99);
    let b: Vec<f32> = box_blur(&a, s, 1)
        .iter()
        .zip(&e)
        .map(|(&v, &n)| (v + 0.035 * (n - 0.5)).clamp(0.0, 1.0))
        .collect();
    (
        GrayF32 {
            width: s,
            height: s,
            data: a,
        },
        GrayF32 {
            width: s,
            height: s,
            data: b,
        },
    )
}

fn bench_ssim(c: &mut Criterion) {
    let mut g = c.benchmark_group("ssim_gaussian");
    g.sample_size(20);
    for s in [1024usize, 2048] {
        let (a, b) = pair(s);
        g.bench_with_input(BenchmarkId::from_parameter(s), &s, |bench, _| {
            bench.iter(|| black_box(ssim(&a.view(), &b.view(), 1.0).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_ssim);
criterion_main!(benches);
