//! Thin-plate spline georeferencing warp of a 4256×2832 RGB frame with 2,000
//! GCPs onto its ~5250×4810 EPSG:4326 grid (the peer camera of
//! ../shared/peers/gdal_tps, whose `gdalwarp -tps -r bilinear -multi -wo
//! NUM_THREADS=2` run is the baseline), split into its stages and end to end.
//!
//! `cargo bench --bench tps -- --warm-up-time 1 --measurement-time 10`

use criterion::{Criterion, criterion_group, criterion_main};
use issgeo::warp::{self, Resampling, synthetic};
use std::hint::black_box;

fn bench_tps(c: &mut Criterion) {
    let cam = synthetic::SyntheticCamera::peer();
    let gcps = cam.gcps(2000, 3000);
    let photo = synthetic::night_lights_rgb(cam.width, cam.height, 1);
    let grid = warp::suggest_output_grid(&gcps, cam.width, cam.height).unwrap();
    let inverse = warp::fit_ground_to_image(&gcps, 0.0).unwrap().tps;
    let mesh = warp::build_warp_mesh(&inverse, &grid, cam.width, cam.height, 0.125).unwrap();
    eprintln!("grid {}x{}, mesh {:?}", grid.width, grid.height, mesh.stats);

    let mut g = c.benchmark_group("tps_4256x2832_n2000");
    g.sample_size(10);
    g.bench_function("fit_inverse", |b| {
        b.iter(|| black_box(warp::fit_ground_to_image(&gcps, 0.0).unwrap()))
    });
    g.bench_function("mesh", |b| {
        b.iter(|| {
            black_box(warp::build_warp_mesh(&inverse, &grid, cam.width, cam.height, 0.125).unwrap())
        })
    });
    g.bench_function("resample_bilinear", |b| {
        b.iter(|| {
            black_box(warp::resample::resample_rgb(&photo, &mesh, Resampling::Bilinear).unwrap())
        })
    });
    // What gdalwarp -tps does: fit both splines (GDAL solves forward and
    // inverse), then warp onto the given grid.
    g.bench_function("fit_both_and_warp", |b| {
        b.iter(|| {
            let forward = warp::fit_image_to_ground(&gcps, 0.0).unwrap().tps;
            let inverse = warp::fit_ground_to_image(&gcps, 0.0).unwrap().tps;
            black_box(&forward);
            black_box(warp::warp_rgb(&photo, &inverse, &grid, Resampling::Bilinear, 0.125).unwrap())
        })
    });
    // The pipeline's use: the forward spline chooses the grid, the inverse warps.
    g.bench_function("suggest_grid_fit_and_warp", |b| {
        b.iter(|| {
            let grid = warp::suggest_output_grid(&gcps, cam.width, cam.height).unwrap();
            let inverse = warp::fit_ground_to_image(&gcps, 0.0).unwrap().tps;
            black_box(warp::warp_rgb(&photo, &inverse, &grid, Resampling::Bilinear, 0.125).unwrap())
        })
    });
    g.finish();
}

criterion_group!(benches, bench_tps);
criterion_main!(benches);
