//! The C ABI entry points that take paths, buffers or caller numbers.
//!
//! The first input byte picks the entry point, the rest is its input:
//! - 0 `issgeo_tps_new` on fuzzed GCP arrays and regularisation, then
//!   `issgeo_tps_transform` / `issgeo_tps_gdal_transform` both ways;
//! - 1 `issgeo_ephemeris_load` on a file holding the rest of the input, then
//!   `issgeo_ephemeris_count` / `issgeo_ephemeris_state` at fuzzed times;
//! - 2 `issgeo_texture_load` on such a file, then `issgeo_render_gray8` of a
//!   small camera into a caller buffer;
//! - 3 `issgeo_photo_intrinsics` on such a file;
//! - 4 `issgeo_camera_new` from fuzzed intrinsics / state / pointing, then
//!   `issgeo_camera_size`, `_latlon` into caller buffers with fuzzed stride
//!   and length, `_pixel_to_ground`, `_ground_to_pixel`.
//!
//! Paths are the ABI, so file inputs go through a temporary file of this
//! process. Every body runs under `catch_unwind` and the library installs a
//! quiet panic hook, so an engine panic comes back as `ISSGEO_ERR_PANIC`:
//! the target turns that status into a crash. Buffers are always as large
//! as the lengths passed (the ABI trusts its caller for that), and images
//! are kept small (the caller owns their memory).
#![no_main]

use std::ffi::CString;
use std::path::PathBuf;
use std::ptr;
use std::sync::OnceLock;

use issgeo_ffi::*;
use libfuzzer_sys::fuzz_target;

/// Reads numbers from the input; past its end every read gives zero.
struct Input<'a>(&'a [u8]);

impl Input<'_> {
    fn byte(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, rest)) => {
                self.0 = rest;
                b
            }
            None => 0,
        }
    }

    fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.byte(), self.byte()])
    }

    /// Mostly a value spread over `lo..=hi` (where valid inputs live), one
    /// time in sixteen any f64 bit pattern (NaN, infinities, subnormals).
    fn f64_in(&mut self, lo: f64, hi: f64) -> f64 {
        if self.byte() < 16 {
            let mut b = [0u8; 8];
            b.iter_mut().for_each(|x| *x = self.byte());
            f64::from_le_bytes(b)
        } else {
            lo + (hi - lo) * f64::from(self.u16()) / 65535.0
        }
    }
}

/// A file of this process holding `bytes`, named `name`.
fn temp_file(name: &str, bytes: &[u8]) -> CString {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    let dir = DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("issgeo-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("temporary directory for the fuzz inputs");
        d
    });
    let p = dir.join(name);
    std::fs::write(&p, bytes).expect("write the fuzz input file");
    CString::new(p.to_str().expect("UTF-8 temp path")).expect("no NUL in the temp path")
}

/// An `ISSGEO_ERR_PANIC` status is a crash (with the library's message).
fn check(status: i32, call: &str) -> i32 {
    if status == IssgeoStatus::IssgeoErrPanic as i32 {
        // SAFETY: the library returns a NUL-terminated per-thread string.
        let msg = unsafe { std::ffi::CStr::from_ptr(issgeo_last_error_message()) };
        eprintln!(
            "{call} panicked inside the library: {}",
            msg.to_string_lossy()
        );
        std::process::abort();
    }
    status
}

const OK: i32 = IssgeoStatus::IssgeoOk as i32;

fuzz_target!(|data: &[u8]| {
    let Some((&op, rest)) = data.split_first() else {
        return;
    };
    match op % 5 {
        0 => tps(Input(rest)),
        1 => ephemeris(rest),
        2 => texture(rest),
        3 => photo(rest),
        _ => camera(&mut Input(rest)),
    }
});

fn tps(mut inp: Input<'_>) {
    let lambda = inp.f64_in(0.0, 10.0);
    let n = usize::from(inp.byte() % 48);
    let gcps: Vec<IssgeoGcp> = (0..n)
        .map(|i| IssgeoGcp {
            id: i as i64,
            pixel: inp.f64_in(-10.0, 5000.0),
            line: inp.f64_in(-10.0, 4000.0),
            x: inp.f64_in(-180.0, 180.0),
            y: inp.f64_in(-90.0, 90.0),
            z: 0.0,
        })
        .collect();
    let mut handle = ptr::null_mut();
    // SAFETY: `gcps` holds `n` elements; `handle` is writable.
    let s = unsafe { issgeo_tps_new(gcps.as_ptr(), n, lambda, &mut handle) };
    if check(s, "issgeo_tps_new") != OK {
        return;
    }
    let mut merged = 0usize;
    // SAFETY: live handle, writable output.
    check(
        unsafe { issgeo_tps_merged_count(handle, &mut merged) },
        "merged_count",
    );
    let k = usize::from(inp.byte() % 8) + 1;
    let mut xs: Vec<f64> = (0..k).map(|_| inp.f64_in(-200.0, 5000.0)).collect();
    let mut ys: Vec<f64> = (0..k).map(|_| inp.f64_in(-100.0, 4000.0)).collect();
    let mut ok = vec![0i32; k];
    for dst_to_src in [0, 1] {
        // SAFETY: live handle; `k` elements in each array.
        unsafe {
            check(
                issgeo_tps_transform(handle, dst_to_src, k, xs.as_mut_ptr(), ys.as_mut_ptr()),
                "issgeo_tps_transform",
            );
            if issgeo_tps_gdal_transform(
                handle.cast(),
                dst_to_src,
                k as i32,
                xs.as_mut_ptr(),
                ys.as_mut_ptr(),
                ptr::null_mut(),
                ok.as_mut_ptr(),
            ) != 1
            {
                panic!("issgeo_tps_gdal_transform failed on a live handle");
            }
        }
    }
    // SAFETY: created above, freed once.
    unsafe { issgeo_tps_free(handle) };
}

fn ephemeris(bytes: &[u8]) {
    let name = if bytes.first() == Some(&b'[') {
        "eph.json"
    } else {
        "eph.tle"
    };
    let path = temp_file(name, bytes);
    let paths = [path.as_ptr()];
    let mut eph = ptr::null_mut();
    // SAFETY: one valid C string; `eph` writable.
    let s = unsafe { issgeo_ephemeris_load(paths.as_ptr(), 1, &mut eph) };
    if check(s, "issgeo_ephemeris_load") != OK {
        return;
    }
    let mut count = 0usize;
    // SAFETY: live handle.
    check(
        unsafe { issgeo_ephemeris_count(eph, &mut count) },
        "ephemeris_count",
    );
    // Around the epochs of the seeds (2017-01-25, 2024-10-19), far away, and
    // one time taken from the input's tail.
    let mut tail = Input(&bytes[bytes.len().saturating_sub(9)..]);
    for t in [
        1.4853e9,
        1.7293e9,
        0.0,
        -1.0e10,
        tail.f64_in(-1.0e10, 1.0e10),
    ] {
        for (gap_days, earth) in [(3.0, ISSGEO_EARTH_WGS84), (1.0e4, ISSGEO_EARTH_SPHERE)] {
            let mut st = IssgeoIssState::default();
            // SAFETY: live handle; `st` writable.
            let s = unsafe { issgeo_ephemeris_state(eph, t, gap_days, earth, &mut st) };
            check(s, "issgeo_ephemeris_state");
        }
    }
    // SAFETY: created above, freed once.
    unsafe { issgeo_ephemeris_free(eph) };
}

/// A 32×24 camera 420 km above (0°N, 0°E), looking down.
fn small_camera() -> *mut IssgeoCamera {
    let k = IssgeoIntrinsics {
        width_px: 32,
        height_px: 24,
        focal_mm: 28.0,
        sensor_width_mm: 35.9,
        sensor_height_mm: 23.9,
        k1: 0.0,
    };
    let st = IssgeoIssState {
        pos_ecef_m: [6_798_137.0, 0.0, 0.0],
        vel_ecef_m_s: [0.0, 4_900.0, 5_800.0],
        ..Default::default()
    };
    let p = IssgeoPointing {
        mode: ISSGEO_MODE_NORTH,
        ..Default::default()
    };
    let mut cam = ptr::null_mut();
    // SAFETY: valid inputs, writable output.
    let s = unsafe { issgeo_camera_new(&k, &st, &p, ISSGEO_EARTH_WGS84, &mut cam) };
    assert_eq!(s, OK, "the fixed camera must be valid");
    cam
}

fn texture(bytes: &[u8]) {
    let path = temp_file("texture.img", bytes);
    let mut tex = ptr::null_mut();
    // SAFETY: valid C string; `tex` writable.
    let s = unsafe { issgeo_texture_load(path.as_ptr(), &mut tex) };
    if check(s, "issgeo_texture_load") != OK {
        return;
    }
    let cam = small_camera();
    let (w, h, stride) = (32usize, 24usize, 40usize);
    let mut pixels = vec![0u8; stride * h];
    // SAFETY: live handles; `pixels` holds the length passed.
    let s = unsafe {
        issgeo_render_gray8(
            cam,
            tex,
            1.0,
            pixels.as_mut_ptr(),
            stride,
            stride * (h - 1) + w,
        )
    };
    check(s, "issgeo_render_gray8");
    // SAFETY: created above, freed once.
    unsafe {
        issgeo_camera_free(cam);
        issgeo_texture_free(tex);
    }
}

fn photo(bytes: &[u8]) {
    let path = temp_file("photo.JPG", bytes);
    let mut k = IssgeoIntrinsics::default();
    let mut t = 0.0f64;
    let sensor = [35.9f64, 23.9];
    for override_mm in [ptr::null(), sensor.as_ptr()] {
        // SAFETY: valid C string; NULL or two doubles; outputs writable.
        let s = unsafe { issgeo_photo_intrinsics(path.as_ptr(), override_mm, &mut k, &mut t) };
        if check(s, "issgeo_photo_intrinsics") != OK {
            return;
        }
    }
}

fn camera(inp: &mut Input<'_>) {
    let k = IssgeoIntrinsics {
        // Small images only: the caller allocates the per-pixel buffers.
        width_px: u32::from(inp.u16() % 49),
        height_px: u32::from(inp.u16() % 49),
        focal_mm: inp.f64_in(-1.0, 1200.0),
        sensor_width_mm: inp.f64_in(-1.0, 60.0),
        sensor_height_mm: inp.f64_in(-1.0, 60.0),
        k1: inp.f64_in(-1.0, 1.0),
    };
    let r = 6.371e6 + inp.f64_in(-1.0e6, 4.0e7);
    let (lat, lon) = (inp.f64_in(-1.6, 1.6), inp.f64_in(-3.2, 3.2));
    let st = IssgeoIssState {
        pos_ecef_m: [
            r * lat.cos() * lon.cos(),
            r * lat.cos() * lon.sin(),
            r * lat.sin(),
        ],
        vel_ecef_m_s: [
            inp.f64_in(-8e3, 8e3),
            inp.f64_in(-8e3, 8e3),
            inp.f64_in(-8e3, 8e3),
        ],
        ..Default::default()
    };
    let p = IssgeoPointing {
        yaw_deg: inp.f64_in(-400.0, 400.0),
        pitch_deg: inp.f64_in(-400.0, 400.0),
        roll_deg: inp.f64_in(-400.0, 400.0),
        mode: i32::from(inp.byte() % 3),
    };
    let earth = i32::from(inp.byte() % 3);
    let mut cam = ptr::null_mut();
    // SAFETY: valid inputs, writable output.
    let s = unsafe { issgeo_camera_new(&k, &st, &p, earth, &mut cam) };
    if check(s, "issgeo_camera_new") != OK {
        return;
    }
    let (mut w, mut h) = (0u32, 0u32);
    // SAFETY: live handle, writable outputs.
    check(
        unsafe { issgeo_camera_size(cam, &mut w, &mut h) },
        "issgeo_camera_size",
    );
    assert_eq!((w, h), (k.width_px, k.height_px));
    let (w, h) = (w as usize, h as usize);
    let stride = w + usize::from(inp.byte() % 4);
    // Sometimes one element short of what the size needs (must be refused).
    let need = stride * h.saturating_sub(1) + w;
    let len = need.saturating_sub(usize::from(inp.byte() % 2));
    let mut lat_buf = vec![0.0f64; len.max(1)];
    let mut lon_buf = vec![0.0f64; len.max(1)];
    let which = inp.byte() % 3;
    let lat_ptr = if which == 1 {
        ptr::null_mut()
    } else {
        lat_buf.as_mut_ptr()
    };
    let lon_ptr = if which == 2 {
        ptr::null_mut()
    } else {
        lon_buf.as_mut_ptr()
    };
    // SAFETY: live handle; non-NULL buffers hold `len` doubles.
    let s = unsafe { issgeo_camera_latlon(cam, lat_ptr, lon_ptr, stride, len) };
    if check(s, "issgeo_camera_latlon") == OK {
        assert!(len >= need, "a buffer of {len} < {need} was accepted");
    }
    for _ in 0..4 {
        let (px, py) = (inp.f64_in(-50.0, 100.0), inp.f64_in(-50.0, 100.0));
        let (mut la, mut lo) = (0.0, 0.0);
        // SAFETY: live handle, writable outputs.
        check(
            unsafe { issgeo_camera_pixel_to_ground(cam, px, py, &mut la, &mut lo) },
            "issgeo_camera_pixel_to_ground",
        );
        let (glat, glon) = (inp.f64_in(-100.0, 100.0), inp.f64_in(-400.0, 400.0));
        let (mut x, mut y) = (0.0, 0.0);
        // SAFETY: live handle, writable outputs.
        check(
            unsafe { issgeo_camera_ground_to_pixel(cam, glat, glon, &mut x, &mut y) },
            "issgeo_camera_ground_to_pixel",
        );
    }
    // SAFETY: created above, freed once.
    unsafe { issgeo_camera_free(cam) };
}
