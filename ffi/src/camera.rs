//! Camera: intrinsics from EXIF or explicit values, pointing, ray casting.

use std::ffi::c_char;

use engine::camera::{Camera, Intrinsics, OrientationMode, Pointing, exif, sensor};
use engine::earth::{EarthModel, Geodetic};
use glam::DVec3;

use crate::orbit::{IssgeoIssState, earth_model, utc_to_unix};
use crate::status::{Failure, FfiResult, IssgeoStatus, c_path, guard, invalid, non_null};

/// Pinhole intrinsics (units as in EXIF: millimetres).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct IssgeoIntrinsics {
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Focal length, mm.
    pub focal_mm: f64,
    /// Sensor width (along the image width), mm.
    pub sensor_width_mm: f64,
    /// Sensor height, mm.
    pub sensor_height_mm: f64,
    /// Radial distortion k1 on normalised coordinates (0 = pinhole).
    pub k1: f64,
}

impl IssgeoIntrinsics {
    fn to_engine(self) -> FfiResult<Intrinsics> {
        let k = Intrinsics {
            width_px: self.width_px,
            height_px: self.height_px,
            focal_m: self.focal_mm * 1e-3,
            sensor_width_m: self.sensor_width_mm * 1e-3,
            sensor_height_m: self.sensor_height_mm * 1e-3,
            k1: self.k1,
        };
        k.validate()?;
        Ok(k)
    }
}

/// North mode: pitch tilts the view from the nadir towards geographic north.
pub const ISSGEO_MODE_NORTH: i32 = 0;
/// Forward mode: pitch tilts it towards the ground track.
pub const ISSGEO_MODE_FORWARD: i32 = 1;

/// Camera pointing in the local North–East–Up frame, degrees.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct IssgeoPointing {
    /// Yaw about Up; positive turns the line of sight from north towards west.
    pub yaw_deg: f64,
    /// Off-nadir angle.
    pub pitch_deg: f64,
    /// Roll about the viewing direction.
    pub roll_deg: f64,
    /// `ISSGEO_MODE_NORTH` or `ISSGEO_MODE_FORWARD`.
    pub mode: i32,
}

/// A placed camera (opaque): intrinsics, ISS position, pointing, Earth model.
pub struct IssgeoCamera {
    pub(crate) camera: Camera,
    pub(crate) earth: EarthModel,
}

/// Read a photo's EXIF: its intrinsics (sensor from the camera model, or
/// `sensor_override_mm` = {width, height} when not NULL) and its UTC time.
/// `*out` and `*unix_time_s` are written on success only.
///
/// # Safety
/// `photo` is a C string; `sensor_override_mm` NULL or 2 doubles; outputs writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_photo_intrinsics(
    photo: *const c_char,
    sensor_override_mm: *const f64,
    out: *mut IssgeoIntrinsics,
    unix_time_s: *mut f64,
) -> i32 {
    guard(|| {
        // SAFETY: `photo` is NULL or a C string (checked).
        let path = unsafe { c_path(photo, "photo") }?;
        non_null(out, "out")?;
        non_null(unix_time_s, "unix_time_s")?;
        let sensor = if sensor_override_mm.is_null() {
            None
        } else {
            // SAFETY: non-NULL, two readable doubles by contract.
            let s = unsafe { std::slice::from_raw_parts(sensor_override_mm, 2) };
            Some((s[0], s[1]))
        };
        let info = exif::read_photo_info(&path)?;
        let k = sensor::intrinsics_for_photo(&info, sensor)?;
        let r = IssgeoIntrinsics {
            width_px: k.width_px,
            height_px: k.height_px,
            focal_mm: k.focal_m * 1e3,
            sensor_width_mm: k.sensor_width_m * 1e3,
            sensor_height_mm: k.sensor_height_m * 1e3,
            k1: k.k1,
        };
        // SAFETY: both checked non-NULL.
        unsafe {
            *out = r;
            *unix_time_s = utc_to_unix(info.time_utc);
        }
        Ok(())
    })
}

/// Place a camera at the ISS state `state` with `pointing` (paper eqs. 4–12).
/// `earth` is `ISSGEO_EARTH_WGS84` or `ISSGEO_EARTH_SPHERE`. The caller frees
/// `*out` with [`issgeo_camera_free`].
///
/// # Safety
/// Pointers must be valid; `out` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_camera_new(
    intrinsics: *const IssgeoIntrinsics,
    state: *const IssgeoIssState,
    pointing: *const IssgeoPointing,
    earth: i32,
    out: *mut *mut IssgeoCamera,
) -> i32 {
    guard(|| {
        non_null(intrinsics, "intrinsics")?;
        non_null(state, "state")?;
        non_null(pointing, "pointing")?;
        non_null(out, "out")?;
        // SAFETY: all three checked non-NULL and readable by contract.
        let (k, s, p) = unsafe { (*intrinsics, *state, *pointing) };
        let k = k.to_engine()?;
        let earth = earth_model(earth)?;
        let mode = match p.mode {
            ISSGEO_MODE_NORTH => OrientationMode::North,
            ISSGEO_MODE_FORWARD => OrientationMode::Forward,
            m => {
                return Err(invalid(format!(
                    "pointing mode {m} is neither north (0) nor forward (1)"
                )));
            }
        };
        for (name, v) in [
            ("yaw_deg", p.yaw_deg),
            ("pitch_deg", p.pitch_deg),
            ("roll_deg", p.roll_deg),
        ] {
            if !v.is_finite() || v.abs() > 360.0 {
                return Err(invalid(format!(
                    "{name} = {v} is not an angle in [-360, 360]"
                )));
            }
        }
        let pos = DVec3::from_array(s.pos_ecef_m);
        let vel = DVec3::from_array(s.vel_ecef_m_s);
        if !pos.is_finite() || pos.length() < 6.0e6 || pos.length() > 5.0e7 {
            return Err(invalid(format!(
                "state position {:?} m is not an orbit",
                s.pos_ecef_m
            )));
        }
        if !vel.is_finite() {
            return Err(invalid("state velocity is not finite"));
        }
        let pointing = Pointing::from_degrees(p.yaw_deg, p.pitch_deg, p.roll_deg, mode);
        let camera = Camera::place(k, &earth, pos, vel, &pointing);
        // SAFETY: checked non-NULL.
        unsafe { *out = Box::into_raw(Box::new(IssgeoCamera { camera, earth })) };
        Ok(())
    })
}

/// Free a camera. NULL is a no-op.
///
/// # Safety
/// `cam` must be NULL or a live handle from [`issgeo_camera_new`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_camera_free(cam: *mut IssgeoCamera) {
    if !cam.is_null() {
        // SAFETY: created by Box::into_raw, freed once.
        drop(unsafe { Box::from_raw(cam) });
    }
}

/// Latitude and longitude (degrees) of every pixel centre, into caller
/// buffers of `height` rows of `stride` doubles each (`stride` ≥ width;
/// `buffer_len` ≥ stride·(height−1) + width, in doubles). Off-Earth pixels
/// are NaN. Either buffer may be NULL if not wanted, not both.
///
/// # Safety
/// Non-NULL buffers must hold `buffer_len` doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_camera_latlon(
    cam: *const IssgeoCamera,
    lat_deg: *mut f64,
    lon_deg: *mut f64,
    stride: usize,
    buffer_len: usize,
) -> i32 {
    guard(|| {
        non_null(cam, "cam")?;
        if lat_deg.is_null() && lon_deg.is_null() {
            return Err(Failure(
                IssgeoStatus::IssgeoErrNullPointer,
                "lat_deg and lon_deg are both NULL".into(),
            ));
        }
        // SAFETY: live handle by contract.
        let c = unsafe { &*cam };
        let (w, h) = (
            c.camera.intrinsics.width_px as usize,
            c.camera.intrinsics.height_px as usize,
        );
        check_buffer(w, h, stride, buffer_len)?;
        let map = engine::raycast::latlon_map(&c.camera, &c.earth, None);
        for (ptr, src) in [(lat_deg, &map.lat_rad), (lon_deg, &map.lon_rad)] {
            if ptr.is_null() {
                continue;
            }
            // SAFETY: non-NULL, `buffer_len` writable doubles by contract.
            let dst = unsafe { std::slice::from_raw_parts_mut(ptr, buffer_len) };
            for row in 0..h {
                for col in 0..w {
                    dst[row * stride + col] = src[row * w + col].to_degrees();
                }
            }
        }
        Ok(())
    })
}

pub(crate) fn check_buffer(w: usize, h: usize, stride: usize, len: usize) -> FfiResult<()> {
    if stride < w {
        return Err(invalid(format!(
            "stride {stride} is less than the image width {w}"
        )));
    }
    let need = stride
        .checked_mul(h.saturating_sub(1))
        .and_then(|v| v.checked_add(w))
        .unwrap_or(usize::MAX);
    if len < need {
        return Err(Failure(
            IssgeoStatus::IssgeoErrBufferTooSmall,
            format!("buffer of {len} elements; {w}x{h} with stride {stride} needs {need}"),
        ));
    }
    Ok(())
}

/// The image size of a camera. Outputs written on success.
///
/// # Safety
/// `cam` a live handle; outputs writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_camera_size(
    cam: *const IssgeoCamera,
    width: *mut u32,
    height: *mut u32,
) -> i32 {
    guard(|| {
        non_null(cam, "cam")?;
        non_null(width, "width")?;
        non_null(height, "height")?;
        // SAFETY: all checked non-NULL.
        unsafe {
            *width = (*cam).camera.intrinsics.width_px;
            *height = (*cam).camera.intrinsics.height_px;
        }
        Ok(())
    })
}

/// The ground point seen at continuous pixel position (`px`, `py`) (pixel
/// centres at +0.5). `ISSGEO_ERR_NO_DATA` when the ray misses the Earth.
///
/// # Safety
/// `cam` a live handle; outputs writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_camera_pixel_to_ground(
    cam: *const IssgeoCamera,
    px: f64,
    py: f64,
    lat_deg: *mut f64,
    lon_deg: *mut f64,
) -> i32 {
    guard(|| {
        non_null(cam, "cam")?;
        non_null(lat_deg, "lat_deg")?;
        non_null(lon_deg, "lon_deg")?;
        if !px.is_finite() || !py.is_finite() {
            return Err(invalid("pixel position is not finite"));
        }
        // SAFETY: live handle by contract.
        let c = unsafe { &*cam };
        let g = engine::raycast::pixel_to_ground(&c.camera, &c.earth, None, px, py).ok_or_else(
            || {
                Failure(
                    IssgeoStatus::IssgeoErrNoData,
                    format!("the ray through pixel ({px}, {py}) misses the Earth"),
                )
            },
        )?;
        // SAFETY: checked non-NULL.
        unsafe {
            *lat_deg = g.lat_deg();
            *lon_deg = g.lon_deg();
        }
        Ok(())
    })
}

/// The continuous pixel position of a ground point (height 0 on the Earth
/// model). `ISSGEO_ERR_NO_DATA` when it is behind the camera or hidden by
/// the Earth. The position may lie outside the image.
///
/// # Safety
/// `cam` a live handle; outputs writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_camera_ground_to_pixel(
    cam: *const IssgeoCamera,
    lat_deg: f64,
    lon_deg: f64,
    px: *mut f64,
    py: *mut f64,
) -> i32 {
    guard(|| {
        non_null(cam, "cam")?;
        non_null(px, "px")?;
        non_null(py, "py")?;
        if !lat_deg.is_finite() || lat_deg.abs() > 90.0 || !lon_deg.is_finite() {
            return Err(invalid(format!(
                "({lat_deg}, {lon_deg}) is not a latitude/longitude"
            )));
        }
        // SAFETY: live handle by contract.
        let c = unsafe { &*cam };
        let g = Geodetic::from_degrees(lat_deg, lon_deg, 0.0);
        let (x, y) =
            engine::raycast::ground_to_pixel(&c.camera, &c.earth, None, g).ok_or_else(|| {
                Failure(
                    IssgeoStatus::IssgeoErrNoData,
                    format!("({lat_deg}, {lon_deg}) is not visible from the camera"),
                )
            })?;
        // SAFETY: checked non-NULL.
        unsafe {
            *px = x;
            *py = y;
        }
        Ok(())
    })
}
