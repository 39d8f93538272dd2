//! Synthetic render into a caller buffer.

use std::ffi::c_char;

use engine::render::{RenderOptions, render};
use engine::texture::Texture;

use crate::camera::{IssgeoCamera, check_buffer};
use crate::status::{c_path, guard, invalid, non_null};

/// A night-lights texture (opaque).
pub struct IssgeoTexture(pub(crate) Texture);

/// Load an equirectangular (2:1) night-lights texture: JPEG, PNG, EXR or any
/// GDAL raster on a global lon/lat grid. Free with [`issgeo_texture_free`].
///
/// # Safety
/// `path` a C string; `out` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_texture_load(
    path: *const c_char,
    out: *mut *mut IssgeoTexture,
) -> i32 {
    guard(|| {
        // SAFETY: NULL or a C string (checked).
        let p = unsafe { c_path(path, "path") }?;
        non_null(out, "out")?;
        let t = Texture::load(&p)?;
        // SAFETY: checked non-NULL.
        unsafe { *out = Box::into_raw(Box::new(IssgeoTexture(t))) };
        Ok(())
    })
}

/// Free a texture. NULL is a no-op.
///
/// # Safety
/// NULL or a live handle from [`issgeo_texture_load`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_texture_free(t: *mut IssgeoTexture) {
    if !t.is_null() {
        // SAFETY: created by Box::into_raw, freed once.
        drop(unsafe { Box::from_raw(t) });
    }
}

/// Render the camera's synthetic night view as 8-bit sRGB grey into `pixels`
/// (`height` rows of `stride_bytes` bytes, `buffer_len` ≥
/// stride·(height−1) + width). `exposure` is a linear gain (1 = texture as is).
///
/// # Safety
/// Handles live; `pixels` holds `buffer_len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_render_gray8(
    cam: *const IssgeoCamera,
    texture: *const IssgeoTexture,
    exposure: f32,
    pixels: *mut u8,
    stride_bytes: usize,
    buffer_len: usize,
) -> i32 {
    guard(|| {
        non_null(cam, "cam")?;
        non_null(texture, "texture")?;
        non_null(pixels, "pixels")?;
        if !(exposure.is_finite() && exposure > 0.0) {
            return Err(invalid(format!("exposure {exposure} is not > 0")));
        }
        // SAFETY: live handles by contract.
        let (c, t) = unsafe { (&*cam, &(*texture).0) };
        let (w, h) = (
            c.camera.intrinsics.width_px as usize,
            c.camera.intrinsics.height_px as usize,
        );
        check_buffer(w, h, stride_bytes, buffer_len)?;
        let r = render(&c.camera, &c.earth, t, None, &RenderOptions { exposure })?;
        let img = r.to_gray8();
        // SAFETY: non-NULL and `buffer_len` writable bytes by contract.
        let dst = unsafe { std::slice::from_raw_parts_mut(pixels, buffer_len) };
        for (row, line) in img.as_raw().chunks_exact(w).enumerate() {
            dst[row * stride_bytes..row * stride_bytes + w].copy_from_slice(line);
        }
        Ok(())
    })
}
