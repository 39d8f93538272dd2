//! Matching a photo to its render into GCPs, and the first georeferencing
//! of a photo from GCPs into a GeoTIFF.

use std::ffi::c_char;

use engine::render::{RenderOptions, render};

use crate::camera::IssgeoCamera;
use crate::render::IssgeoTexture;
use crate::status::{Failure, FfiResult, IssgeoStatus, c_path, guard, invalid, non_null};
use crate::tps::IssgeoGcp;

fn load_photo(path: &std::path::Path) -> FfiResult<image::RgbImage> {
    let bytes = std::fs::read(path).map_err(|e| engine::Error::io(path, e))?;
    engine::camera::verify_jpeg(&bytes, path)?;
    Ok(image::load_from_memory(&bytes)
        .map_err(|e| engine::Error::decode(path, e.to_string()))?
        .to_rgb8())
}

/// Match the photo at `photo` (JPEG) to the synthetic view of `camera` over
/// `texture` with the learned matcher (DISK + LightGlue; models from
/// `models_dir`, or the default search when NULL), and turn the matcher's
/// RANSAC inliers into GCPs: `pixel`/`line` in the photo, `x`/`y` =
/// lon/lat (degrees) where the matched render pixel's ray meets the Earth,
/// `z` = 0, `id` = the match's index. `camera`'s intrinsics must have the
/// photo's size (from `issgeo_photo_intrinsics`).
///
/// `*count` is always set to the number of GCPs found (on success, or with
/// `ISSGEO_ERR_BUFFER_TOO_SMALL` when `capacity` is less, so the caller can
/// retry); `out` receives them only when they fit. Zero matches is not an
/// error (count 0). `out` may be NULL when `capacity` is 0.
///
/// # Safety
/// `camera`, `texture` live handles; `photo` (and `models_dir` if not NULL)
/// C strings; `out` holds `capacity` elements; `count` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_match_gcps(
    camera: *const IssgeoCamera,
    texture: *const IssgeoTexture,
    photo: *const c_char,
    models_dir: *const c_char,
    out: *mut IssgeoGcp,
    capacity: usize,
    count: *mut usize,
) -> i32 {
    guard(|| {
        non_null(camera, "camera")?;
        non_null(texture, "texture")?;
        non_null(count, "count")?;
        if capacity > 0 {
            non_null(out, "out")?;
        }
        // SAFETY: C strings by contract (checked for NULL).
        let path = unsafe { c_path(photo, "photo") }?;
        let models = if models_dir.is_null() {
            engine::matcher::default_models_dir()
        } else {
            // SAFETY: non-NULL C string by contract.
            unsafe { c_path(models_dir, "models_dir") }?
        };
        // SAFETY: live handles by contract.
        let (cam, tex) = unsafe { (&*camera, &(*texture).0) };
        let img = load_photo(&path)?;
        let k = cam.camera.intrinsics;
        if img.dimensions() != (k.width_px, k.height_px) {
            return Err(invalid(format!(
                "{} is {}×{} px but the camera is {}×{}",
                path.display(),
                img.width(),
                img.height(),
                k.width_px,
                k.height_px
            )));
        }
        let r = render(
            &cam.camera,
            &cam.earth,
            tex,
            None,
            &RenderOptions::default(),
        )?;
        let sim = image::DynamicImage::ImageLuma8(r.to_gray8()).to_rgb8();
        let m = engine::matcher::Matcher::new(engine::matcher::MatcherConfig {
            detector_path: Some(models.join(engine::matcher::DETECTOR_FILE)),
            matcher_path: Some(models.join(engine::matcher::MATCHER_FILE)),
            threads: rayon::current_num_threads(),
            ..Default::default()
        })?;
        let set = m.match_images(&sim, &img)?;
        let mut gcps = Vec::new();
        for (i, mm) in set.matches.iter().enumerate().filter(|(_, m)| m.inlier) {
            if let Some(g) = engine::raycast::pixel_to_ground(
                &cam.camera,
                &cam.earth,
                None,
                mm.render_xy.0,
                mm.render_xy.1,
            ) {
                gcps.push(IssgeoGcp {
                    id: i as i64,
                    pixel: mm.photo_xy.0,
                    line: mm.photo_xy.1,
                    x: g.lon_deg(),
                    y: g.lat_deg(),
                    z: 0.0,
                });
            }
        }
        // SAFETY: writable by contract.
        unsafe { *count = gcps.len() };
        if gcps.len() > capacity {
            return Err(Failure(
                IssgeoStatus::IssgeoErrBufferTooSmall,
                format!("{} GCPs do not fit in {capacity}", gcps.len()),
            ));
        }
        if !gcps.is_empty() {
            // SAFETY: `out` holds `capacity` ≥ len elements.
            unsafe { std::ptr::copy_nonoverlapping(gcps.as_ptr(), out, gcps.len()) };
        }
        Ok(())
    })
}

/// Georeference the photo at `photo` with `count` GCPs (TPS with
/// regularisation `lambda`, 0 = interpolating; bilinear) into an RGB + alpha
/// GeoTIFF at `out_tif` in EPSG:4326 at the photo's ground resolution,
/// written atomically. The paper's checks apply (≥ 6 GCPs, span < 60°,
/// not collinear, output ≤ 50,000 px a side): a failing check is
/// `ISSGEO_ERR_INVALID_ARGUMENT` (or `ISSGEO_ERR_LIMITS`) with the reason.
///
/// # Safety
/// `photo`, `out_tif` C strings; `gcps` holds `count` elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn issgeo_georef_write(
    photo: *const c_char,
    gcps: *const IssgeoGcp,
    count: usize,
    lambda: f64,
    out_tif: *const c_char,
) -> i32 {
    guard(|| {
        // SAFETY: C strings by contract (checked for NULL).
        let (path, out) = unsafe { (c_path(photo, "photo")?, c_path(out_tif, "out_tif")?) };
        non_null(gcps, "gcps")?;
        // SAFETY: `count` readable elements by contract.
        let g = unsafe { std::slice::from_raw_parts(gcps, count) };
        let list: Vec<engine::warp::Gcp> = g
            .iter()
            .map(|p| engine::warp::Gcp {
                pixel: p.pixel,
                line: p.line,
                lon_deg: p.x,
                lat_deg: p.y,
            })
            .collect();
        let img = load_photo(&path)?;
        let opts = engine::georef::GeorefOptions {
            lambda,
            ..Default::default()
        };
        let r = engine::georef::georeference(&img, &list, &opts)?;
        // A Cloud-Optimised GeoTIFF that says which library made it.
        let cog = engine::georef::CogOptions {
            tags: vec![
                (
                    "TIFFTAG_SOFTWARE".into(),
                    format!("issgeo {}", engine::export::gis::VERSION),
                ),
                ("ISSGEO_VERSION".into(), engine::export::gis::VERSION.into()),
            ],
            creation_options: Vec::new(),
        };
        engine::georef::write_rectified_geotiff(&out, &r, &cog)?;
        Ok(())
    })
}
