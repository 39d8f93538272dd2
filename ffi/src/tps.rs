//! Thin-plate splines through GCPs, both directions, and a transformer with
//! GDAL's `GDALTransformerFunc` signature for `GDALSuggestedWarpOutput` /
//! `GDALCreateGenImgProjTransformer`-free warps in GDAL plugins.

use std::ffi::{c_int, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};

use engine::warp::{Gcp, Tps, fit_ground_to_image, fit_image_to_ground};

use crate::status::{FfiResult, guard, invalid, non_null};

/// A ground control point, shaped like GDAL's `GDAL_GCP` (without strings):
/// `pixel`/`line` in the photo (pixel centres at +0.5), `x` = longitude and
/// `y` = latitude in degrees (EPSG:4326), `z` = height in metres (unused by
/// the spline).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IssgeoGcp {
    /// The caller's identifier (e.g. the GCP track); not interpreted.
    pub id: i64,
    pub pixel: f64,
    pub line: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// The two splines of a GCP set (opaque): photo (pixel, line) → (lon, lat)
/// and back, fitted with the same regularisation.
pub struct IssgeoTps {
    forward: Tps,
    inverse: Tps,
    merged: usize,
}

/// Most GCPs accepted by [`issgeo_tps_new`]: the fit is O(n³) in time and
/// O(n²) in memory (20,000 points ≈ 3.2 GB).
pub const ISSGEO_TPS_MAX_GCPS: usize = 20_000;

/// Fit the thin-plate splines through `count` GCPs with regularisation
/// `lambda` ≥ 0 (0 = interpolating, as `gdalwarp -tps`). GCPs with the same
/// pixel (or the same ground point) are merged, not refused; the number
/// merged is given by [`issgeo_tps_merged_count`]. Fewer than 3 distinct
/// points, collinear points or non-finite values are errors. The caller frees
/// `*out` with [`issgeo_tps_free`].
///
/// # Safety
/// `gcps` points to `count` readable `IssgeoGcp`; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_tps_new(
    gcps: *const IssgeoGcp,
    count: usize,
    lambda: f64,
    out: *mut *mut IssgeoTps,
) -> i32 {
    guard(|| {
        non_null(gcps, "gcps")?;
        non_null(out, "out")?;
        if count > ISSGEO_TPS_MAX_GCPS {
            return Err(crate::status::Failure(
                crate::status::IssgeoStatus::IssgeoErrLimits,
                format!("{count} GCPs is over the limit of {ISSGEO_TPS_MAX_GCPS}"),
            ));
        }
        // SAFETY: non-NULL, `count` elements by the caller's contract.
        let g = unsafe { std::slice::from_raw_parts(gcps, count) };
        let list: Vec<Gcp> = g
            .iter()
            .map(|p| Gcp {
                pixel: p.pixel,
                line: p.line,
                lon_deg: p.x,
                lat_deg: p.y,
            })
            .collect();
        let fwd = fit_image_to_ground(&list, lambda)?;
        let inv = fit_ground_to_image(&list, lambda)?;
        let tps = IssgeoTps {
            merged: fwd.merged.len().max(inv.merged.len()),
            forward: fwd.tps,
            inverse: inv.tps,
        };
        // SAFETY: checked non-NULL.
        unsafe { *out = Box::into_raw(Box::new(tps)) };
        Ok(())
    })
}

/// How many input GCPs were merged into others by [`issgeo_tps_new`].
///
/// # Safety
/// `tps` is a live handle; `out` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_tps_merged_count(tps: *const IssgeoTps, out: *mut usize) -> i32 {
    guard(|| {
        non_null(tps, "tps")?;
        non_null(out, "out")?;
        // SAFETY: live handle and writable output by contract.
        unsafe { *out = (*tps).merged };
        Ok(())
    })
}

fn transform_in_place(t: &IssgeoTps, dst_to_src: bool, x: &mut [f64], y: &mut [f64]) {
    let s = if dst_to_src { &t.inverse } else { &t.forward };
    for (xi, yi) in x.iter_mut().zip(y.iter_mut()) {
        let (a, b) = s.eval(*xi, *yi);
        *xi = a;
        *yi = b;
    }
}

/// Transform `count` points in place: photo (pixel, line) → (lon, lat)
/// degrees when `dst_to_src` is 0, (lon, lat) → (pixel, line) otherwise.
/// Non-finite inputs are an error and nothing is written.
///
/// # Safety
/// `tps` is a live handle; `x` and `y` point to `count` writable doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_tps_transform(
    tps: *const IssgeoTps,
    dst_to_src: i32,
    count: usize,
    x: *mut f64,
    y: *mut f64,
) -> i32 {
    guard(|| -> FfiResult {
        non_null(tps, "tps")?;
        if count == 0 {
            return Ok(());
        }
        non_null(x, "x")?;
        non_null(y, "y")?;
        // SAFETY: `count` writable doubles each by contract; not aliased
        // with each other (the caller passes two arrays).
        let (xs, ys) = unsafe {
            (
                std::slice::from_raw_parts_mut(x, count),
                std::slice::from_raw_parts_mut(y, count),
            )
        };
        if let Some(i) = (0..count).find(|&i| !(xs[i].is_finite() && ys[i].is_finite())) {
            return Err(invalid(format!("point {i} is not finite")));
        }
        // SAFETY: live handle.
        transform_in_place(unsafe { &*tps }, dst_to_src != 0, xs, ys);
        Ok(())
    })
}

/// A transformer with the signature of GDAL's `GDALTransformerFunc`; pass
/// it with the `IssgeoTps*` handle as `pTransformerArg`. Source = photo
/// (pixel, line), destination = EPSG:4326 (x = lon, y = lat, degrees).
/// `z` is left as is (it may be NULL). Per-point success goes to
/// `success` (non-finite inputs fail); returns 1 (TRUE) when the call as a
/// whole worked, 0 on a NULL handle/array or an internal error (no panic
/// leaves the function).
///
/// # Safety
/// `arg` is a live `IssgeoTps*`; `x`, `y`, `success` point to `n` elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_tps_gdal_transform(
    arg: *mut c_void,
    dst_to_src: c_int,
    n: c_int,
    x: *mut f64,
    y: *mut f64,
    z: *mut f64,
    success: *mut c_int,
) -> c_int {
    let _ = z;
    if arg.is_null() || n < 0 || (n > 0 && (x.is_null() || y.is_null() || success.is_null())) {
        return 0;
    }
    let n = n as usize;
    let r = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: live handle and `n` elements per array by contract.
        let t = unsafe { &*(arg as *const IssgeoTps) };
        // SAFETY: each array holds `n` writable elements (checked non-NULL).
        let (xs, ys, ok) = unsafe {
            (
                std::slice::from_raw_parts_mut(x, n),
                std::slice::from_raw_parts_mut(y, n),
                std::slice::from_raw_parts_mut(success, n),
            )
        };
        let s = if dst_to_src != 0 {
            &t.inverse
        } else {
            &t.forward
        };
        for i in 0..n {
            if xs[i].is_finite() && ys[i].is_finite() {
                let (a, b) = s.eval(xs[i], ys[i]);
                xs[i] = a;
                ys[i] = b;
                ok[i] = 1;
            } else {
                ok[i] = 0;
            }
        }
    }));
    c_int::from(r.is_ok())
}

/// Free a spline handle (NULL is a no-op).
///
/// # Safety
/// `tps` is NULL or a handle from [`issgeo_tps_new`], not used afterwards.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_tps_free(tps: *mut IssgeoTps) {
    if !tps.is_null() {
        // SAFETY: created by Box::into_raw in issgeo_tps_new.
        drop(unsafe { Box::from_raw(tps) });
    }
}
