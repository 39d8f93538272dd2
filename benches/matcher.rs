//! DISK + LightGlue timings (tract), on the inputs that
//! `../shared/peers/onnxruntime/bench_ort.py` uses, so the two can be run
//! back to back:
//!
//! ```text
//! ISSGEO_BENCH_THREADS=1 cargo bench --bench matcher -- --warm-up-time 1 --measurement-time 10
//! python bench_ort.py <models dir with ref/> --threads 1 --lightglue lightglue_disk_fp16w.onnx
//! ```
//!
//! Inputs: `data/matcher/ref/test_640.png` (at 640² and resized to 1024²),
//! and for LightGlue the top-N DISK keypoints of the 1024² image and of a
//! copy rotated by 8° (integer keypoints, as bench_ort.py computes them).
//! `ISSGEO_BENCH_THREADS` (default 1) sets the thread count;
//! `ISSGEO_PROFILE=1` prints tract per-op timings first;
//! `ISSGEO_BENCH_LIGHTGLUE=<file>` times another LightGlue file.

use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use image::RgbImage;
use image::imageops::{FilterType, resize};
use issgeo::matcher::{Features, Matcher, MatcherConfig, guided_match};

fn threads() -> usize {
    std::env::var("ISSGEO_BENCH_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1)
}

/// The image rotated by `deg` (counter-clockwise on screen, about the
/// centre, bilinear, black outside), like PIL's `Image.rotate`.
fn rotate(img: &RgbImage, deg: f64) -> RgbImage {
    let (w, h) = img.dimensions();
    let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
    let (cx, cy) = (f64::from(w) / 2.0, f64::from(h) / 2.0);
    RgbImage::from_fn(w, h, |x, y| {
        let (dx, dy) = (f64::from(x) + 0.5 - cx, f64::from(y) + 0.5 - cy);
        // Inverse map: a counter-clockwise rotation on screen (y down).
        let (sx, sy) = (c * dx - s * dy + cx - 0.5, s * dx + c * dy + cy - 0.5);
        let (x0, y0) = (sx.floor(), sy.floor());
        if x0 < 0.0 || y0 < 0.0 || x0 + 1.0 >= f64::from(w) || y0 + 1.0 >= f64::from(h) {
            return image::Rgb([0, 0, 0]);
        }
        let (ax, ay) = (sx - x0, sy - y0);
        let (xi, yi) = (x0 as u32, y0 as u32);
        let mut out = [0u8; 3];
        for (k, o) in out.iter_mut().enumerate() {
            let g = |i: u32, j: u32| f64::from(img.get_pixel(xi + i, yi + j)[k]);
            let v = (1.0 - ay) * ((1.0 - ax) * g(0, 0) + ax * g(1, 0))
                + ay * ((1.0 - ax) * g(0, 1) + ax * g(1, 1));
            *o = v.round() as u8;
        }
        image::Rgb(out)
    })
}

fn top(f: &Features, n: usize) -> Features {
    let n = n.min(f.len());
    let mut t = f.clone();
    t.keypoints_det.truncate(n);
    t.scores.truncate(n);
    t.descriptors.truncate(n * issgeo::matcher::DESC_DIM);
    t
}

fn bench(c: &mut Criterion) {
    let base = image::open(issgeo::testing::repo_data("matcher/ref/test_640.png"))
        .expect("data/matcher/ref/test_640.png")
        .to_rgb8();
    let img1024 = resize(&base, 1024, 1024, FilterType::Triangle);
    let rot1024 = rotate(&img1024, 8.0);
    let cfg = MatcherConfig {
        long_side: 0,
        max_keypoints: 2048,
        subpixel: false,
        threads: threads(),
        matcher_path: std::env::var_os("ISSGEO_BENCH_LIGHTGLUE").map(Into::into),
        ..MatcherConfig::default()
    };
    let m = Matcher::new(cfg.clone()).expect("models");
    let f0 = m.detect(&img1024).expect("detect");
    let f1 = m.detect(&rot1024).expect("detect");
    eprintln!(
        "threads={} detector graph {:?}, keypoints {} / {}",
        threads(),
        m.detector_graph(),
        f0.len(),
        f1.len()
    );
    if std::env::var_os("ISSGEO_PROFILE").is_some() {
        for n in [1024, 2048] {
            eprintln!(
                "{}",
                m.profile(&img1024, &top(&f0, n), &top(&f1, n))
                    .expect("profile")
            );
        }
    }

    let mut g = c.benchmark_group("matcher");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    g.bench_function(BenchmarkId::new("disk", "640x640"), |b| {
        b.iter(|| m.detect(&base).unwrap())
    });
    g.bench_function(BenchmarkId::new("disk", "1024x1024"), |b| {
        b.iter(|| m.detect(&img1024).unwrap())
    });
    for n in [1024, 2048] {
        let (a, z) = (top(&f0, n), top(&f1, n));
        g.bench_function(
            BenchmarkId::new("lightglue", format!("N={} M={}", a.len(), z.len())),
            |b| b.iter(|| m.match_features(&a, &z).unwrap()),
        );
    }
    // The whole pipeline on a 1024² pair: two detections (concurrent when
    // threads ≥ 2), LightGlue at 1024 keypoints, RANSAC.
    let m1024 = Matcher::new(MatcherConfig {
        max_keypoints: 1024,
        ..cfg
    })
    .expect("models");
    g.bench_function("match_images/1024x1024_1024kp", |b| {
        b.iter(|| m1024.match_images(&rot1024, &img1024).unwrap())
    });
    // Guided matching in place of LightGlue (prediction: the true rotation).
    let (a, z) = (top(&f0, 1024), top(&f1, 1024));
    let (s, co) = (8f64.to_radians().sin(), 8f64.to_radians().cos());
    let predict = |p: (f64, f64)| {
        // f1 (rotated) → f0: rotate back about the centre.
        let (dx, dy) = (p.0 - 512.0, p.1 - 512.0);
        Some((co * dx - s * dy + 512.0, s * dx + co * dy + 512.0))
    };
    g.bench_function("guided/1024kp_r16", |b| {
        b.iter(|| guided_match(&a, &z, predict, 16.0))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
