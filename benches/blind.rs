//! The blind pointing solve of one photo (`orientation::blind`), on the
//! bundled real photo ISS029-E-28787 (640×426, 17 mm, the limb in view)
//! with its bundled TLE and the bundled 4096×2048 reference:
//! - `catalogue`: the reference seen from the ISS at both working
//!   resolutions (made once per frame);
//! - `solve_with`: everything else, the catalogue given (cached);
//! - `solve`: both (the per-frame cost of a timelapse's blind solve);
//! and the same on a synthetic 1600×1066 frame made by `issgeo synth`'s
//! generator (28 mm, no limb), where the search does the work.
//!
//! `cargo bench --bench blind -- --warm-up-time 1 --measurement-time 10`
//! (`ISSGEO_BENCH_THREADS=1` for one thread; default: all cores).

use criterion::{Criterion, criterion_group, criterion_main};
use issgeo::camera::{exif, sensor};
use issgeo::orientation::blind::{self, BlindConfig, View};
use issgeo::texture::Texture;
use std::hint::black_box;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

struct Case {
    name: &'static str,
    photo: image::RgbImage,
    view: View,
}

fn real_case() -> Case {
    let path = root().join("data/photos/ISS029-E-28787.JPG");
    let info = exif::read_photo_info(&path).expect("EXIF of the bundled photo");
    let k = sensor::intrinsics_for_photo(&info, None).expect("intrinsics");
    let eph = issgeo::orbit::Ephemeris::from_paths(&[root().join("data/tle")]).expect("TLEs");
    let st = eph
        .state_at(info.time_utc, chrono::Duration::days(3))
        .expect("ISS state");
    Case {
        name: "ISS029-E-28787_640px_17mm",
        photo: issgeo::pipeline::stages::load_photo(&path).expect("photo"),
        view: View {
            intrinsics: k,
            earth: issgeo::earth::EarthModel::Wgs84,
            position_ecef_m: st.pos_ecef_m,
        },
    }
}

fn synthetic_case(tex: &Texture) -> Case {
    let dir = tempfile::tempdir().expect("temp dir");
    let eph = issgeo::orbit::Ephemeris::from_paths(&[root().join("data/tle")]).expect("TLEs");
    let spec = issgeo::simulate::TimelapseSpec {
        frames: 1,
        width_px: 1600,
        height_px: 1066,
        ..Default::default()
    };
    let truth = issgeo::simulate::generate(&spec, &eph, tex, dir.path()).expect("synthetic frame");
    let f = &truth.frames[0];
    let photo_path = dir.path().join(&f.file);
    let info = exif::read_photo_info(&photo_path).expect("EXIF");
    let k = sensor::intrinsics_for_photo(&info, None).expect("intrinsics");
    let st = eph
        .state_at(info.time_utc, chrono::Duration::days(3))
        .expect("ISS state");
    Case {
        name: "synthetic_1600px_28mm",
        photo: issgeo::pipeline::stages::load_photo(&photo_path).expect("photo"),
        view: View {
            intrinsics: k,
            earth: issgeo::earth::EarthModel::Wgs84,
            position_ecef_m: st.pos_ecef_m,
        },
    }
}

fn bench(c: &mut Criterion) {
    if let Ok(n) = std::env::var("ISSGEO_BENCH_THREADS") {
        if let Ok(n) = n.parse::<usize>() {
            let _ = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build_global();
        }
    }
    let tex = Texture::load(&root().join("data/textures/BlackMarble_VIIRS_4096x2048.jpg"))
        .expect("bundled texture");
    let cfg = BlindConfig::default();
    let mut g = c.benchmark_group("blind");
    g.sample_size(10);
    for case in [real_case(), synthetic_case(&tex)] {
        let cat = blind::catalogue(&case.view, &tex, &cfg).expect("catalogue");
        g.bench_function(format!("catalogue/{}", case.name), |b| {
            b.iter(|| black_box(blind::catalogue(&case.view, &tex, &cfg).expect("catalogue")))
        });
        g.bench_function(format!("solve_with/{}", case.name), |b| {
            b.iter(|| {
                black_box(blind::solve_with(&case.photo, &case.view, &cat, &cfg).expect("solve"))
            })
        });
        g.bench_function(format!("solve/{}", case.name), |b| {
            b.iter(|| black_box(blind::solve(&case.photo, &case.view, &tex, &cfg).expect("solve")))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
