//! Farnebäck dense optical flow on S×S pairs (S = 2048 by default) at 1 and
//! 2 threads, against OpenCV's calcOpticalFlowFarneback with the same
//! parameters (../shared/peers/farneback/bench_farneback.py).
//!
//! Inputs: the synthetic pair of `issgeo::flow::synth` (the peer's
//! construction with this crate's noise), or, when `ISSGEO_FLOW_PAIRS` names
//! a directory written by `bench_farneback.py --save-inputs DIR`, the
//! peer's own `prev_S.png`, `next_S.png` and `flow_true_S.npy` (the very
//! inputs OpenCV was timed on). `ISSGEO_FLOW_SIZES=2048,4096` picks sizes.
//! The end-point error against the true flow (64 px border dropped, as the
//! peer) is printed once per input.
//!
//! `ISSGEO_FLOW_DUMP=DIR` first writes the synthetic pairs of sizes 512 and
//! 2048 in the peer's file layout (for running OpenCV on them).
//!
//! `cargo bench --bench flow -- --warm-up-time 1 --measurement-time 10`

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use issgeo::flow::{
    FarnebackParams, FlowField, GrayF32, farneback, read_flow_npy, synth, write_flow_npy,
};
use std::hint::black_box;
use std::path::Path;

fn to_png(path: &Path, img: &GrayF32) {
    let bytes: Vec<u8> = img
        .data
        .iter()
        .map(|&v| v.round().clamp(0.0, 255.0) as u8)
        .collect();
    image::GrayImage::from_raw(img.width as u32, img.height as u32, bytes)
        .expect("buffer size")
        .save(path)
        .expect("write png");
}

fn from_png(path: &Path) -> GrayF32 {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_luma8();
    GrayF32 {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img.as_raw().iter().map(|&v| f32::from(v)).collect(),
    }
}

fn inputs(s: usize) -> (GrayF32, GrayF32, FlowField, String) {
    match std::env::var_os("ISSGEO_FLOW_PAIRS") {
        Some(dir) => {
            let dir = Path::new(&dir);
            let truth = read_flow_npy(&dir.join(format!("flow_true_{s}.npy"))).expect("true flow");
            (
                from_png(&dir.join(format!("prev_{s}.png"))),
                from_png(&dir.join(format!("next_{s}.png"))),
                truth,
                format!("peer pair {}", dir.display()),
            )
        }
        None => {
            let (a, b, t) = synth::pair(s, 7);
            (
                a,
                b,
                t,
                "synthetic pair (issgeo::flow::synth, seed 7)".into(),
            )
        }
    }
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
}

fn bench_flow(c: &mut Criterion) {
    if let Some(dir) = std::env::var_os("ISSGEO_FLOW_DUMP") {
        let dir = Path::new(&dir);
        std::fs::create_dir_all(dir).expect("dump dir");
        for s in [512usize, 2048] {
            let (a, b, t) = synth::pair(s, 7);
            to_png(&dir.join(format!("prev_{s}.png")), &a);
            to_png(&dir.join(format!("next_{s}.png")), &b);
            write_flow_npy(&dir.join(format!("flow_true_{s}.npy")), &t).expect("write npy");
        }
        eprintln!("wrote the synthetic pairs to {}", dir.display());
    }
    let sizes: Vec<usize> = std::env::var("ISSGEO_FLOW_SIZES")
        .unwrap_or_else(|_| "2048".into())
        .split(',')
        .map(|v| {
            v.trim()
                .parse()
                .expect("ISSGEO_FLOW_SIZES: comma-separated sizes")
        })
        .collect();
    let params = FarnebackParams::default();
    let mut g = c.benchmark_group("farneback");
    g.sample_size(10);
    for s in sizes {
        let (prev, next, truth, what) = inputs(s);
        for threads in [1usize, 2] {
            let p = pool(threads);
            let flow = p.install(|| farneback(&prev, &next, &params).expect("flow"));
            let e = flow.epe(&truth, 64).expect("epe");
            eprintln!(
                "{s}x{s} {what}, {threads} thread(s): EPE mean {:.4} rms {:.4} p95 {:.4} max {:.3} px",
                e.mean, e.rms, e.p95, e.max
            );
            g.bench_with_input(
                BenchmarkId::new(format!("{s}"), format!("{threads}thr")),
                &s,
                |bench, _| {
                    bench.iter(|| {
                        p.install(|| black_box(farneback(&prev, &next, &params).expect("flow")))
                    })
                },
            );
        }
    }
    g.finish();
}

criterion_group!(benches, bench_flow);
criterion_main!(benches);
