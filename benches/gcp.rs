//! GCP stages at production sizes: the closed-form leave-one-out residuals
//! of 2,000 GCPs (the `.points` dX/dY/residual columns) against one plain
//! TPS fit, and the fold filter on 2,000 GCPs with and without folds.
//!
//! `cargo bench --bench gcp -- --warm-up-time 1 --measurement-time 10`

use criterion::{Criterion, criterion_group, criterion_main};
use issgeo::gcp::{fold, loo};
use issgeo::warp::{self, synthetic};
use std::hint::black_box;

fn bench_gcp(c: &mut Criterion) {
    let cam = synthetic::SyntheticCamera::peer();
    let gcps = cam.gcps(2000, 3000);
    let image: Vec<(f64, f64)> = gcps.iter().map(|g| (g.pixel, g.line)).collect();
    let ground: Vec<(f64, f64)> = gcps.iter().map(|g| (g.lon_deg, g.lat_deg)).collect();
    // 20 GCPs thrown ~300 px (of ground) away: each folds its star.
    let mut folded = ground.clone();
    for i in (0..2000).step_by(100) {
        let (p, l) = (
            (gcps[i].pixel + 300.0).min(4200.0),
            (gcps[i].line - 250.0).max(30.0),
        );
        if let Some(q) = cam.pixel_to_lonlat(p, l) {
            folded[i] = q;
        }
    }
    let rep = fold::fold_filter(&image, &folded).unwrap();
    eprintln!(
        "fold filter: {} initial folds, {} GCPs removed, {} triangulations",
        rep.initial_folds,
        rep.rejected.len(),
        rep.triangulations
    );

    let mut g = c.benchmark_group("gcp_n2000");
    g.sample_size(10);
    g.bench_function("loo_closed_form", |b| {
        b.iter(|| black_box(loo::loo_residuals(&gcps, 0.0).unwrap()))
    });
    g.bench_function("tps_fit_reference", |b| {
        b.iter(|| black_box(warp::fit_ground_to_image(&gcps, 0.0).unwrap()))
    });
    g.bench_function("fold_filter_clean", |b| {
        b.iter(|| black_box(fold::fold_filter(&image, &ground).unwrap()))
    });
    g.bench_function("fold_filter_20_bad", |b| {
        b.iter(|| black_box(fold::fold_filter(&image, &folded).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench_gcp);
criterion_main!(benches);
