use super::synth::{pair, texture, warp_pair};
use super::*;

/// OpenCV's end-point errors on the pair of [`smooth_field_no_worse_than_opencv`], px.
const OPENCV_EPE_MEAN_512: f64 = 0.0523;
const OPENCV_EPE_P95_512: f64 = 0.1098;

fn gray(s: usize, data: Vec<f32>) -> GrayF32 {
    GrayF32 {
        width: s,
        height: s,
        data,
    }
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

/// The peer's smooth field on a 512² pair (|f| up to ~4 px, with 4× the
/// gradients of the 2048² benchmark since the field scales with S): the
/// acceptance criterion is an end-point error no worse than OpenCV's on the
/// same input. OpenCV 5.1.0 `calcOpticalFlowFarneback(prev, next, None,
/// 0.5, 5, 31, 5, 7, 1.5, 0)` on this very pair (8-bit PNGs written by
/// `ISSGEO_FLOW_DUMP=/tmp/flowpairs cargo bench --bench flow -- --list`;
/// EPE over the interior, 64 px border dropped, as the peer script does):
/// mean 0.0523 px, p95 0.1098 px. This implementation measured 0.0473 /
/// 0.1013 px.
#[test]
fn smooth_field_no_worse_than_opencv() {
    let (prev, next, truth) = pair(512, 7);
    let flow = farneback(&prev, &next, &FarnebackParams::default()).unwrap();
    let e = flow.epe(&truth, 64).unwrap();
    assert!(
        e.mean <= OPENCV_EPE_MEAN_512 && e.p95 <= OPENCV_EPE_P95_512,
        "{e:?}"
    );
}

/// A constant sub-pixel shift is recovered everywhere in the interior.
#[test]
fn constant_shift_recovered() {
    let s = 256;
    let (prev, next, truth) = warp_pair(texture(s, 3), s, |_, _| [1.3, -0.7]);
    assert_eq!(truth.uv[0], [1.3, -0.7]);
    let flow = farneback(&prev, &next, &FarnebackParams::default()).unwrap();
    let e = flow.epe(&truth, 32).unwrap();
    // Cubic resampling and 8-bit rounding limit the match to a few
    // hundredths of a pixel.
    assert!(e.mean < 0.02 && e.max < 0.1, "{e:?}");
}

/// Identical images: zero flow up to rounding (the bilinear sample at the
/// last column/row is `c₀ + (c₁ − c₀)·1`, not exactly `c₁`).
#[test]
fn identical_images_give_zero_flow() {
    let s = 128;
    let img = gray(s, texture(s, 5));
    let flow = farneback(&img, &img, &FarnebackParams::default()).unwrap();
    let max = flow.uv.iter().map(|v| v[0].hypot(v[1])).fold(0.0, f32::max);
    assert!(max < 1e-4, "max |flow| {max} px");
}

/// Night images have large exactly-dark areas (sea). The flow there must be
/// finite, zero away from the coast (up to the f64 rounding of the running
/// window sums, ~1e-13 px), and the land must not be disturbed.
#[test]
fn dark_areas_give_finite_zero_flow() {
    let s = 256;
    let coast = 150;
    let mut img = texture(s, 11);
    for (i, v) in img.iter_mut().enumerate() {
        if i % s >= coast {
            *v = 0.0;
        }
    }
    let (prev, next, _) = warp_pair(img, s, |_, _| [1.0, 0.5]);
    let flow = farneback(&prev, &next, &FarnebackParams::default()).unwrap();
    assert!(flow.uv.iter().all(|v| v[0].is_finite() && v[1].is_finite()));
    let p = FarnebackParams::default();
    // Farther than the polynomial neighbourhood, the window radius and a
    // 2 px prior displacement from the coast: no texture reaches the window.
    let far = coast + p.poly_n + p.winsize / 2 + 2 + p.poly_n;
    for y in 0..s {
        for x in far..s {
            let [u, v] = flow.uv[y * s + x];
            assert!(
                u.abs() < 1e-6 && v.abs() < 1e-6,
                "sea pixel ({x}, {y}): {u} {v}"
            );
        }
        for x in 32..coast - 32 {
            let [u, v] = flow.uv[y * s + x];
            if (32..s - 32).contains(&y) {
                assert!(
                    (u - 1.0).abs() < 0.05 && (v - 0.5).abs() < 0.05,
                    "land ({x}, {y}): {u} {v}"
                );
            }
        }
    }
    // Between, the flow decays smoothly: never beyond the land's magnitude.
    let max = flow.uv.iter().map(|v| v[0].hypot(v[1])).fold(0.0, f32::max);
    assert!(max < 1.5, "max |flow| {max}");
}

/// Inputs in [0, 1] and in [0, 255] give the same flow, and so do 1 and 2
/// threads (bands of fixed height).
#[test]
fn independent_of_intensity_scale_and_threads() {
    let s = 192;
    let (prev, next, _) = pair(s, 2);
    let p = FarnebackParams {
        levels: 3,
        ..Default::default()
    };
    let a = in_pool(1, || farneback(&prev, &next, &p).unwrap());
    let b = in_pool(2, || farneback(&prev, &next, &p).unwrap());
    assert_eq!(a, b);
    let unit = |g: &GrayF32| gray(s, g.data.iter().map(|v| v / 255.0).collect());
    let c = farneback(&unit(&prev), &unit(&next), &p).unwrap();
    let worst =
        a.uv.iter()
            .zip(&c.uv)
            .map(|(x, y)| (x[0] - y[0]).abs().max((x[1] - y[1]).abs()))
            .fold(0.0, f32::max);
    assert!(worst < 1e-3, "{worst} px");
}

/// The Gaussian window also recovers the smooth field.
#[test]
fn gaussian_window_recovers_the_field() {
    let (prev, next, truth) = pair(256, 9);
    let p = FarnebackParams {
        gaussian_window: true,
        levels: 4,
        ..Default::default()
    };
    let e = farneback(&prev, &next, &p)
        .unwrap()
        .epe(&truth, 32)
        .unwrap();
    assert!(e.mean < 0.1, "{e:?}");
}

#[test]
fn errors_are_named() {
    let img = gray(64, texture(64, 1));
    let ok = FarnebackParams::default();
    let err =
        |a: &GrayF32, b: &GrayF32, p: &FarnebackParams| farneback(a, b, p).unwrap_err().to_string();
    let cases: Vec<(FarnebackParams, &str)> = vec![
        (
            FarnebackParams {
                pyr_scale: 1.0,
                ..ok.clone()
            },
            "invalid pyr_scale",
        ),
        (
            FarnebackParams {
                pyr_scale: 0.0,
                ..ok.clone()
            },
            "invalid pyr_scale",
        ),
        (
            FarnebackParams {
                pyr_scale: f64::NAN,
                ..ok.clone()
            },
            "invalid pyr_scale",
        ),
        (
            FarnebackParams {
                levels: 0,
                ..ok.clone()
            },
            "invalid levels",
        ),
        (
            FarnebackParams {
                winsize: 30,
                ..ok.clone()
            },
            "invalid winsize",
        ),
        (
            FarnebackParams {
                winsize: 1,
                ..ok.clone()
            },
            "invalid winsize",
        ),
        (
            FarnebackParams {
                iterations: 0,
                ..ok.clone()
            },
            "invalid iterations",
        ),
        (
            FarnebackParams {
                poly_n: 0,
                ..ok.clone()
            },
            "invalid poly_n",
        ),
        (
            FarnebackParams {
                poly_n: 33,
                ..ok.clone()
            },
            "invalid poly_n",
        ),
        (
            FarnebackParams {
                poly_sigma: -1.0,
                ..ok.clone()
            },
            "invalid poly_sigma",
        ),
        (
            FarnebackParams {
                poly_sigma: f64::INFINITY,
                ..ok.clone()
            },
            "invalid poly_sigma",
        ),
    ];
    for (p, want) in cases {
        let e = err(&img, &img, &p);
        assert!(e.contains(want), "{e:?} should contain {want:?}");
    }
    let small = gray(20, texture(20, 1));
    assert!(err(&small, &small, &ok).contains("smaller than the 31x31 px window"));
    let flat = GrayF32 {
        width: 40,
        height: 14,
        data: vec![0.0; 560],
    };
    let p = FarnebackParams {
        winsize: 5,
        ..ok.clone()
    };
    assert!(
        err(&flat, &flat, &p)
            .contains("40x14 px is smaller than the 15x15 px window (winsize 5, poly_n 7)")
    );
    let wide = GrayF32 {
        width: 40,
        height: 32,
        data: vec![0.0; 1280],
    };
    assert!(err(&img, &wide, &ok).contains("invalid next: 40x32 px, prev is 64x64 px"));
    let short = GrayF32 {
        width: 64,
        height: 64,
        data: vec![0.0; 10],
    };
    assert!(err(&short, &img, &ok).contains("invalid prev: 10 values for a 64x64 image"));
    let mut nan = img.clone();
    nan.data[3 * 64 + 5] = f32::NAN;
    assert!(err(&img, &nan, &ok).contains("next: non-finite value NaN at pixel (col 5, row 3)"));
}

#[test]
fn flow_field_at_is_bilinear_between_centres() {
    let f = FlowField::new(
        2,
        2,
        vec![[0.0, 0.0], [1.0, 10.0], [2.0, 20.0], [3.0, 30.0]],
    )
    .unwrap();
    assert_eq!(f.at(0.5, 0.5), Some([0.0, 0.0]));
    assert_eq!(f.at(1.0, 1.0), Some([1.5, 15.0]));
    assert_eq!(f.at(1.5, 0.5), Some([1.0, 10.0]));
    // Within half a pixel of the border: the edge values.
    assert_eq!(f.at(0.0, 2.0), Some([2.0, 20.0]));
    assert_eq!(f.at(-0.01, 1.0), None);
    assert_eq!(f.at(1.0, 2.01), None);
    assert_eq!(f.at(f64::NAN, 1.0), None);
    assert!(FlowField::new(2, 2, vec![[0.0; 2]; 3]).is_err());
}

#[test]
fn params_deserialise_with_defaults_and_reject_unknown_fields() {
    let p: FarnebackParams = toml::from_str("winsize = 15\ngaussian_window = true").unwrap();
    assert_eq!(
        p,
        FarnebackParams {
            winsize: 15,
            gaussian_window: true,
            ..Default::default()
        }
    );
    let e = toml::from_str::<FarnebackParams>("win_size = 15")
        .unwrap_err()
        .to_string();
    assert!(e.contains("win_size"), "{e}");
}
