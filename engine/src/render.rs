//! Synthetic night view: camera + Earth + night-lights texture (paper §2.4).
//!
//! The renderer is a ray caster: every pixel centre (+0.5) is cast onto the
//! Earth model (and terrain if given) by [`crate::raycast::latlon_map`], the
//! texture is sampled at the hit with a footprint equal to the ground size of
//! the pixel (so that a pixel covering many texels near the limb averages them
//! instead of aliasing), and rays that miss the Earth stay black (the
//! paper's black background, emission-only texture, no atmosphere).
//!
//! Radiometry: the texture is linear luminance; a render is linear luminance
//! times `exposure`, written as sRGB-encoded 8- or 16-bit grey PNG.

use std::path::Path;

use rayon::prelude::*;

use crate::camera::Camera;
use crate::earth::EarthModel;
use crate::raycast::{LatLonMap, Terrain, latlon_map};
use crate::texture::Texture;
use crate::{Error, Result};

/// Options of a render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Linear gain applied to the texture luminance before encoding.
    pub exposure: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions { exposure: 1.0 }
    }
}

/// A rendered frame: linear luminance and the per-pixel latitude/longitude.
#[derive(Clone, Debug)]
pub struct Render {
    pub width: u32,
    pub height: u32,
    /// Linear luminance, row-major; 0 where the ray misses the Earth.
    pub luminance: Vec<f32>,
    /// Latitude/longitude of every pixel centre (NaN off-Earth).
    pub latlon: LatLonMap,
}

/// Angular footprint (radians on the globe) of each pixel, from the lat/lon
/// differences to its right and lower neighbours (the local Jacobian of the
/// pixel → ground mapping, so distortion, obliquity and terrain are all in it).
fn footprints(map: &LatLonMap) -> Vec<f32> {
    let (w, h) = (map.width as usize, map.height as usize);
    let mut out = vec![0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(row, line)| {
        let at = |c: usize, r: usize| (map.lat_rad[r * w + c], map.lon_rad[r * w + c]);
        for (col, o) in line.iter_mut().enumerate() {
            let (la, lo) = at(col, row);
            if la.is_nan() {
                continue;
            }
            let cl = la.cos();
            let step = |la2: f64, lo2: f64| -> Option<f64> {
                if la2.is_nan() {
                    return None;
                }
                let dlon = crate::earth::wrap_pi(lo2 - lo) * cl;
                Some((la2 - la).hypot(dlon))
            };
            let nx = if col + 1 < w {
                step(at(col + 1, row).0, at(col + 1, row).1)
            } else {
                None
            }
            .or_else(|| {
                if col > 0 {
                    step(at(col - 1, row).0, at(col - 1, row).1)
                } else {
                    None
                }
            });
            let ny = if row + 1 < h {
                step(at(col, row + 1).0, at(col, row + 1).1)
            } else {
                None
            }
            .or_else(|| {
                if row > 0 {
                    step(at(col, row - 1).0, at(col, row - 1).1)
                } else {
                    None
                }
            });
            *o = nx.unwrap_or(0.0).max(ny.unwrap_or(0.0)) as f32;
        }
    });
    out
}

/// Render the synthetic view of `camera`.
pub fn render(
    camera: &Camera,
    earth: &EarthModel,
    texture: &Texture,
    terrain: Option<&Terrain>,
    opts: &RenderOptions,
) -> Result<Render> {
    camera.intrinsics.validate()?;
    if !(opts.exposure.is_finite() && opts.exposure > 0.0) {
        return Err(Error::param(
            "exposure",
            format!("{} is not > 0", opts.exposure),
        ));
    }
    let latlon = latlon_map(camera, earth, terrain);
    let fp = footprints(&latlon);
    let w = latlon.width as usize;
    let mut luminance = vec![0f32; latlon.lat_rad.len()];
    luminance
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(row, line)| {
            for (col, o) in line.iter_mut().enumerate() {
                let i = row * w + col;
                let la = latlon.lat_rad[i];
                if la.is_nan() {
                    continue;
                }
                *o = texture.sample(la, latlon.lon_rad[i], fp[i] as f64) * opts.exposure;
            }
        });
    Ok(Render {
        width: latlon.width,
        height: latlon.height,
        luminance,
        latlon,
    })
}

/// sRGB encoding of a linear value in [0, 1].
#[inline]
pub fn srgb_encode(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

impl Render {
    /// 8-bit sRGB grey image of the render.
    pub fn to_gray8(&self) -> image::GrayImage {
        let data = self
            .luminance
            .par_iter()
            .map(|&l| (srgb_encode(l) * 255.0 + 0.5) as u8)
            .collect();
        image::GrayImage::from_raw(self.width, self.height, data).expect("buffer size matches")
    }

    /// 16-bit sRGB grey image of the render.
    pub fn to_gray16(&self) -> image::ImageBuffer<image::Luma<u16>, Vec<u16>> {
        let data = self
            .luminance
            .par_iter()
            .map(|&l| (srgb_encode(l) * 65535.0 + 0.5) as u16)
            .collect();
        image::ImageBuffer::from_raw(self.width, self.height, data).expect("buffer size matches")
    }

    /// Write the render as PNG (8 or 16 bits), atomically.
    pub fn write_png(&self, path: &Path, bits: u8) -> Result<()> {
        let enc = |tmp: &Path| -> Result<()> {
            let r = match bits {
                8 => self
                    .to_gray8()
                    .save_with_format(tmp, image::ImageFormat::Png),
                16 => self
                    .to_gray16()
                    .save_with_format(tmp, image::ImageFormat::Png),
                other => {
                    return Err(Error::param(
                        "PNG bit depth",
                        format!("{other} is neither 8 nor 16"),
                    ));
                }
            };
            r.map_err(|e| Error::Io {
                path: path.to_path_buf(),
                source: std::io::Error::other(e.to_string()),
            })
        };
        crate::io::write_atomic(path, enc)
    }

    /// Write the per-pixel geolocation as a 2-band Float64 GeoTIFF in image
    /// coordinates: band 1 = longitude, band 2 = latitude, degrees, NaN off-Earth
    /// (the X/Y geolocation arrays that `gdalwarp -geoloc` reads).
    pub fn write_latlon_geotiff(&self, path: &Path) -> Result<()> {
        let lon: Vec<f64> = self
            .latlon
            .lon_rad
            .par_iter()
            .map(|v| v.to_degrees())
            .collect();
        let lat: Vec<f64> = self
            .latlon
            .lat_rad
            .par_iter()
            .map(|v| v.to_degrees())
            .collect();
        crate::io::write_geotiff_f64(
            path,
            self.width as usize,
            self.height as usize,
            &[&lon, &lat],
            &["longitude_deg", "latitude_deg"],
            None,
            None,
        )
    }
}
