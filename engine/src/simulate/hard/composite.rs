//! The hard generator's ground truth radiance: a fine regional night-lights
//! crop composited over a global texture, with the colour product's base
//! layer removed.
//!
//! **Lights only.** The Black Marble colour products paint the unlit Earth
//! in a blue base layer: the ocean is ≈ sRGB (5, 5, 15), dark land
//! ≈ (15, 14, 30), the Sahara's floor ≈ (42, 35, 51), while lights are
//! warm to white. The pipeline's own [`crate::texture`] subtracts one
//! luminance floor (its 25th percentile) and keeps the brighter land
//! floors; here the base is keyed out by its colour instead. On linear
//! (decoded) sRGB, a texel keeps the fraction
//!
//! ```text
//! f = clamp((1 − κ·B/R) / (1 − κ), 0, 1),   κ = LIGHTS_KAPPA = 0.75
//! ```
//!
//! of its luminance Y: every base colour has R/B ≤ 0.70 in linear light
//! (ocean 0.32, dark land 0.37, desert 0.70), so it gets f = 0, while lamps
//! (R ≥ B: sodium orange to white) keep all of Y; a texel mixing a faint
//! lamp with the base keeps part of it. Both the regional crop and the global texture go
//! through the same function, so there is no radiometric step at the seam.
//!
//! **Composite.** Inside the crop's bounds the crop is used; within
//! `feather_deg` of its edge (measured in degrees of latitude or longitude
//! towards the inside) it is blended linearly into the global texture,
//! which alone is used outside. Both are footprint-filtered (mip pyramids),
//! so a render that sees the crop from far away averages it like the
//! global texture does.

use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;

use crate::texture::Texture;
use crate::texture::srgb::{decode_lut, luminance};
use crate::{Error, Result};

/// κ of the base-layer key (see the module documentation).
pub const LIGHTS_KAPPA: f32 = 0.75;

/// Decoded texture images may take this much memory (16384×8192 RGB8 is
/// 400 MB).
const MAX_DECODE_BYTES: u64 = 2 << 30;

/// The light of one 8-bit sRGB texel, linear luminance (white = 1): its
/// luminance times the base-layer key `f` of the module documentation.
/// `lut` is [`decode_lut`]`(8)`.
#[inline]
pub fn lights_from_srgb8(lut: &[f32], r: u8, g: u8, b: u8) -> f32 {
    let (rl, gl, bl) = (lut[r as usize], lut[g as usize], lut[b as usize]);
    if rl <= 0.0 {
        return 0.0;
    }
    let f = ((1.0 - LIGHTS_KAPPA * bl / rl) / (1.0 - LIGHTS_KAPPA)).clamp(0.0, 1.0);
    luminance(rl, gl, bl) * f
}

/// The lon/lat box of a plate-carrée crop, degrees: west, south, east,
/// north edges (the upper-left corner of the image is (`lon0`, `lat1`)).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CropBounds {
    pub lon0_deg: f64,
    pub lat0_deg: f64,
    pub lon1_deg: f64,
    pub lat1_deg: f64,
}

impl CropBounds {
    /// Parse `"lon0,lat0,lon1,lat1"` (degrees).
    pub fn parse(s: &str) -> Result<CropBounds> {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| Error::param("bounds", format!("\"{s}\": {e}")))?;
        let [lon0_deg, lat0_deg, lon1_deg, lat1_deg] = v[..] else {
            return Err(Error::param(
                "bounds",
                format!("\"{s}\" is not four numbers lon0,lat0,lon1,lat1"),
            ));
        };
        let b = CropBounds {
            lon0_deg,
            lat0_deg,
            lon1_deg,
            lat1_deg,
        };
        b.validate()?;
        Ok(b)
    }

    /// West < east within [−180, 180], south < north within [−90, 90].
    pub fn validate(&self) -> Result<()> {
        let ok = [self.lon0_deg, self.lat0_deg, self.lon1_deg, self.lat1_deg]
            .iter()
            .all(|v| v.is_finite())
            && -180.0 <= self.lon0_deg
            && self.lon0_deg < self.lon1_deg
            && self.lon1_deg <= 180.0
            && -90.0 <= self.lat0_deg
            && self.lat0_deg < self.lat1_deg
            && self.lat1_deg <= 90.0;
        if ok {
            Ok(())
        } else {
            Err(Error::param(
                "bounds",
                format!(
                    "{self:?}: need −180 ≤ lon0 < lon1 ≤ 180 and −90 ≤ lat0 < lat1 ≤ 90 (degrees)"
                ),
            ))
        }
    }

    /// Whether (lat, lon) in degrees lies inside, at least `margin_deg` from
    /// every edge.
    pub fn contains_deg(&self, lat_deg: f64, lon_deg: f64, margin_deg: f64) -> bool {
        lon_deg >= self.lon0_deg + margin_deg
            && lon_deg <= self.lon1_deg - margin_deg
            && lat_deg >= self.lat0_deg + margin_deg
            && lat_deg <= self.lat1_deg - margin_deg
    }

    /// The centre, (lat, lon) degrees.
    pub fn centre_deg(&self) -> (f64, f64) {
        (
            0.5 * (self.lat0_deg + self.lat1_deg),
            0.5 * (self.lon0_deg + self.lon1_deg),
        )
    }
}

/// The five 0.005° Black Marble crops of the shared data set
/// (`../shared/data/textures/regional_z8/BlackMarble_VIIRS_gibs_z8_<name>_0.005deg.jpg`).
pub const REGIONS: [(&str, CropBounds); 5] = [
    ("italy_wmed", bounds(0.0, 35.0, 20.0, 48.0)),
    ("us_midwest", bounds(-102.0, 32.0, -82.0, 46.0)),
    ("japan", bounds(128.0, 30.0, 146.0, 45.0)),
    ("mexico", bounds(-108.0, 14.0, -90.0, 26.0)),
    ("socal_baja", bounds(-124.0, 28.0, -108.0, 40.0)),
];

const fn bounds(lon0_deg: f64, lat0_deg: f64, lon1_deg: f64, lat1_deg: f64) -> CropBounds {
    CropBounds {
        lon0_deg,
        lat0_deg,
        lon1_deg,
        lat1_deg,
    }
}

/// The bounds of one of [`REGIONS`] by name.
pub fn region_bounds(name: &str) -> Option<CropBounds> {
    REGIONS.iter().find(|(n, _)| *n == name).map(|&(_, b)| b)
}

/// The file name of a region's crop in the shared `regional_z8` folder.
pub fn region_file_name(name: &str) -> String {
    format!("BlackMarble_VIIRS_gibs_z8_{name}_0.005deg.jpg")
}

/// One level of a regional mip pyramid, row-major from the north edge.
#[derive(Clone)]
struct Level {
    width: usize,
    height: usize,
    texels: Vec<f32>,
}

impl Level {
    /// Bilinear value at continuous texel coordinates (centres at +0.5),
    /// clamped to the edge texels.
    #[inline]
    fn bilinear(&self, x: f64, y: f64) -> f32 {
        let (w, h) = (self.width, self.height);
        let x = (x - 0.5).clamp(0.0, (w - 1) as f64);
        let y = (y - 0.5).clamp(0.0, (h - 1) as f64);
        let (i0, j0) = (x as usize, y as usize);
        let (i1, j1) = ((i0 + 1).min(w - 1), (j0 + 1).min(h - 1));
        let (fx, fy) = ((x - i0 as f64) as f32, (y - j0 as f64) as f32);
        let t = &self.texels;
        let top = t[j0 * w + i0] + fx * (t[j0 * w + i1] - t[j0 * w + i0]);
        let bot = t[j1 * w + i0] + fx * (t[j1 * w + i1] - t[j1 * w + i0]);
        top + fy * (bot - top)
    }

    /// The next coarser level: 2×2 box averages (the last row or column of
    /// an odd size repeats its edge).
    fn halve(&self) -> Level {
        let (w, h) = (self.width.div_ceil(2), self.height.div_ceil(2));
        let src = &self.texels;
        let (sw, sh) = (self.width, self.height);
        let mut texels = vec![0f32; w * h];
        texels.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
            let (j0, j1) = (2 * j, (2 * j + 1).min(sh - 1));
            for (i, o) in row.iter_mut().enumerate() {
                let (i0, i1) = (2 * i, (2 * i + 1).min(sw - 1));
                *o = 0.25
                    * (src[j0 * sw + i0]
                        + src[j0 * sw + i1]
                        + src[j1 * sw + i0]
                        + src[j1 * sw + i1]);
            }
        });
        Level {
            width: w,
            height: h,
            texels,
        }
    }
}

/// A plate-carrée lights texture over a lon/lat box, with a mip pyramid.
#[derive(Clone)]
pub struct RegionalTexture {
    bounds: CropBounds,
    levels: Vec<Level>,
    /// Texel size, radians (the same along latitude and longitude).
    texel_rad: f64,
    lon0_rad: f64,
    lat1_rad: f64,
    source: PathBuf,
}

impl std::fmt::Debug for RegionalTexture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RegionalTexture")
            .field("source", &self.source)
            .field("bounds", &self.bounds)
            .field("width", &self.levels[0].width)
            .field("height", &self.levels[0].height)
            .finish()
    }
}

impl RegionalTexture {
    /// A texture from lights values (row-major from the north-west corner)
    /// covering `bounds`. The texels must be square in degrees (within 1 %).
    ///
    /// # Errors
    /// Invalid bounds, a size that does not match the data, non-finite or
    /// negative values, or texels that are not square; the error names
    /// `source`.
    pub fn from_lights(
        width: usize,
        height: usize,
        texels: Vec<f32>,
        bounds: CropBounds,
        source: &Path,
    ) -> Result<RegionalTexture> {
        bounds
            .validate()
            .map_err(|e| Error::decode_at(source, "bounds", e.to_string()))?;
        if width < 2 || height < 2 || width.checked_mul(height) != Some(texels.len()) {
            return Err(Error::decode(
                source,
                format!("{width}×{height} texture with {} values", texels.len()),
            ));
        }
        if let Some(bad) = texels.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::decode_at(
                source,
                format!("texel ({}, {})", bad % width, bad / width),
                format!("value {} is not a finite light ≥ 0", texels[bad]),
            ));
        }
        let dx = (bounds.lon1_deg - bounds.lon0_deg) / width as f64;
        let dy = (bounds.lat1_deg - bounds.lat0_deg) / height as f64;
        if (dx / dy - 1.0).abs() > 0.01 {
            return Err(Error::decode(
                source,
                format!(
                    "{width}×{height} texels over {:.4}° × {:.4}° are not square ({dx:.6}° × {dy:.6}°): \
                     wrong bounds for this image?",
                    bounds.lon1_deg - bounds.lon0_deg,
                    bounds.lat1_deg - bounds.lat0_deg
                ),
            ));
        }
        let mut levels = vec![Level {
            width,
            height,
            texels,
        }];
        while let Some(last) = levels.last().filter(|l| l.width > 2 || l.height > 2) {
            let next = last.halve();
            levels.push(next);
        }
        Ok(RegionalTexture {
            bounds,
            levels,
            texel_rad: (0.5 * (dx + dy)).to_radians(),
            lon0_rad: bounds.lon0_deg.to_radians(),
            lat1_rad: bounds.lat1_deg.to_radians(),
            source: source.to_path_buf(),
        })
    }

    /// Load an 8-bit sRGB image (JPEG or PNG) covering `bounds` and key out
    /// its base layer ([`lights_from_srgb8`]).
    pub fn load(path: &Path, bounds: CropBounds) -> Result<RegionalTexture> {
        let (w, h, lights) = read_lights(path)?;
        RegionalTexture::from_lights(w, h, lights, bounds, path)
    }

    pub fn bounds(&self) -> CropBounds {
        self.bounds
    }

    pub fn source(&self) -> &Path {
        &self.source
    }

    /// Level-0 size (width, height) in texels.
    pub fn size(&self) -> (usize, usize) {
        (self.levels[0].width, self.levels[0].height)
    }

    /// Texel size, radians.
    pub fn texel_rad(&self) -> f64 {
        self.texel_rad
    }

    /// Level-0 texel value at column `i`, row `j` (from the north-west corner).
    pub fn texel(&self, i: usize, j: usize) -> Option<f32> {
        let l = &self.levels[0];
        (i < l.width && j < l.height).then(|| l.texels[j * l.width + i])
    }

    /// Latitude and longitude (radians) of the centre of texel (i, j).
    pub fn texel_centre_rad(&self, i: usize, j: usize) -> (f64, f64) {
        (
            self.lat1_rad - (j as f64 + 0.5) * self.texel_rad,
            self.lon0_rad + (i as f64 + 0.5) * self.texel_rad,
        )
    }

    /// Filtered lights at (`lat_rad`, `lon_rad`) for a footprint of
    /// `footprint_rad` on the globe (as [`Texture::sample`]): trilinear,
    /// with up to four taps along the parallel where the footprint is wider
    /// east–west than north–south in texels. Outside the bounds the edge
    /// texels repeat.
    pub fn sample(&self, lat_rad: f64, lon_rad: f64, footprint_rad: f64) -> f32 {
        if !(lat_rad.is_finite() && lon_rad.is_finite()) {
            return 0.0;
        }
        let lat = lat_rad.clamp(-FRAC_PI_2, FRAC_PI_2);
        // Longitude east of the crop's west edge, wrapped to (−π, π] (crops
        // do not cross the antimeridian; points west of it clamp to the edge).
        let dlon = crate::earth::wrap_pi(lon_rad - self.lon0_rad);
        let u = dlon / self.texel_rad;
        let v = (self.lat1_rad - lat) / self.texel_rad;
        let fp = if footprint_rad > 0.0 {
            footprint_rad
        } else {
            0.0
        };
        let ns = fp / self.texel_rad;
        let ew = ns / lat.cos().max(1e-6);
        let taps = if ew > 1.5 * ns.max(1.0) {
            ((ew / ns.max(1.0)).round() as usize).clamp(1, 4)
        } else {
            1
        };
        let size = ns.max(ew / taps as f64);
        let lod = if size > 1.0 { size.log2() } else { 0.0 };
        let last = self.levels.len() - 1;
        let (k, t) = if lod >= last as f64 {
            (last, 0.0)
        } else {
            let k = lod.floor() as usize;
            (k, (lod - k as f64) as f32)
        };
        let at = |u: f64| -> f32 {
            let s = (1u64 << k) as f64;
            let a = self.levels[k].bilinear(u / s, v / s);
            if t > 0.0 {
                let s2 = 2.0 * s;
                a + t * (self.levels[k + 1].bilinear(u / s2, v / s2) - a)
            } else {
                a
            }
        };
        if taps == 1 {
            return at(u);
        }
        let step = ew / taps as f64;
        let first = u - 0.5 * ew + 0.5 * step;
        (0..taps).map(|m| at(first + m as f64 * step)).sum::<f32>() / taps as f32
    }
}

/// The composite the photos are rendered from: a regional crop, feathered
/// into a global texture outside it.
#[derive(Clone, Debug)]
pub struct PhotoTexture {
    pub regional: Arc<RegionalTexture>,
    pub global: Arc<Texture>,
    feather_rad: f64,
}

impl PhotoTexture {
    /// The default feather width, degrees (≈ 28 km of latitude).
    pub const DEFAULT_FEATHER_DEG: f64 = 0.25;

    /// # Errors
    /// A feather that is not positive and finite or wider than a third of
    /// the crop.
    pub fn new(
        regional: Arc<RegionalTexture>,
        global: Arc<Texture>,
        feather_deg: f64,
    ) -> Result<PhotoTexture> {
        let b = regional.bounds();
        let narrow = (b.lon1_deg - b.lon0_deg).min(b.lat1_deg - b.lat0_deg);
        if !(feather_deg.is_finite() && feather_deg > 0.0 && feather_deg <= narrow / 3.0) {
            return Err(Error::param(
                "feather_deg",
                format!(
                    "{feather_deg} is not in (0, {:.3}] (a third of the crop)",
                    narrow / 3.0
                ),
            ));
        }
        Ok(PhotoTexture {
            regional,
            global,
            feather_rad: feather_deg.to_radians(),
        })
    }

    pub fn feather_deg(&self) -> f64 {
        self.feather_rad.to_degrees()
    }

    /// Weight of the crop at (lat, lon), radians: 1 inside it farther than
    /// the feather from every edge, 0 outside, linear in between.
    pub fn crop_weight(&self, lat_rad: f64, lon_rad: f64) -> f64 {
        let b = self.regional.bounds();
        let lat = lat_rad.to_degrees();
        let lon = lon_rad.to_degrees();
        let d = (lon - b.lon0_deg)
            .min(b.lon1_deg - lon)
            .min(lat - b.lat0_deg)
            .min(b.lat1_deg - lat);
        (d.to_radians() / self.feather_rad).clamp(0.0, 1.0)
    }

    /// Filtered lights at (`lat_rad`, `lon_rad`) for a footprint of
    /// `footprint_rad` (see [`RegionalTexture::sample`], [`Texture::sample`]).
    pub fn sample(&self, lat_rad: f64, lon_rad: f64, footprint_rad: f64) -> f32 {
        let w = self.crop_weight(lat_rad, lon_rad) as f32;
        if w >= 1.0 {
            self.regional.sample(lat_rad, lon_rad, footprint_rad)
        } else if w <= 0.0 {
            self.global.sample(lat_rad, lon_rad, footprint_rad)
        } else {
            w * self.regional.sample(lat_rad, lon_rad, footprint_rad)
                + (1.0 - w) * self.global.sample(lat_rad, lon_rad, footprint_rad)
        }
    }
}

/// Load a global 2:1 plate-carrée 8-bit sRGB image (JPEG/PNG) as a lights
/// [`Texture`] (base layer keyed out, no further black level).
pub fn load_global_lights(path: &Path) -> Result<Texture> {
    let (w, h, lights) = read_lights(path)?;
    Texture::from_luminance(w, h, lights, path)
}

/// (width, height, lights) of an 8-bit sRGB JPEG or PNG.
fn read_lights(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let reader = || crate::texture::decode::limited_reader(&bytes, path, MAX_DECODE_BYTES);
    match reader()?.format() {
        Some(image::ImageFormat::Jpeg) => crate::camera::exif::check_jpeg_structure(&bytes, path)?,
        Some(image::ImageFormat::Png) => {}
        _ => return Err(Error::decode(path, "not a JPEG or PNG image")),
    }
    let img = reader()?.decode().map_err(|e| match e {
        image::ImageError::Limits(l) => Error::Limits {
            message: format!("{}: {l}", path.display()),
        },
        other => Error::decode(path, other.to_string()),
    })?;
    let rgb = img.into_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let lut = decode_lut(8);
    let raw = rgb.as_raw();
    let mut out = vec![0f32; w * h];
    out.par_chunks_mut(w.max(1))
        .zip(raw.par_chunks(3 * w.max(1)))
        .for_each(|(o, px)| {
            for (v, p) in o.iter_mut().zip(px.chunks_exact(3)) {
                *v = lights_from_srgb8(&lut, p[0], p[1], p[2]);
            }
        });
    Ok((w, h, out))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::testing::repo_data;

    #[test]
    fn the_base_layer_is_keyed_out_and_lamps_keep_their_luminance() {
        let lut = decode_lut(8);
        for (r, g, b) in [(5, 5, 15), (15, 14, 30), (0, 0, 0), (2, 3, 9)] {
            assert_eq!(lights_from_srgb8(&lut, r, g, b), 0.0, "({r}, {g}, {b})");
        }
        // The Sahara floor is keyed out too (R/B = 0.70 in linear light).
        assert_eq!(lights_from_srgb8(&lut, 42, 35, 51), 0.0);
        // Half of R = B: a faint town on the base keeps some of its light.
        let mixed = lights_from_srgb8(&lut, 60, 55, 62);
        assert!(
            mixed > 0.0 && mixed < luminance(lut[60], lut[55], lut[62]),
            "{mixed}"
        );
        assert_eq!(lights_from_srgb8(&lut, 255, 255, 255), 1.0);
        let warm = lights_from_srgb8(&lut, 255, 180, 90);
        let y = luminance(lut[255], lut[180], lut[90]);
        assert!((warm - y).abs() < 1e-6, "{warm} vs {y}");
    }

    #[test]
    fn bounds_parse_and_refuse_nonsense() {
        let b = CropBounds::parse("7,43,13,46.5").unwrap();
        assert_eq!(b, bounds(7.0, 43.0, 13.0, 46.5));
        for bad in ["7,43,13", "13,43,7,46.5", "7,43,13,x", "7,95,13,96"] {
            assert!(CropBounds::parse(bad).is_err(), "{bad}");
        }
        assert!(b.contains_deg(45.0, 9.0, 0.5));
        assert!(!b.contains_deg(46.2, 9.0, 0.5));
        assert_eq!(region_bounds("japan").unwrap().lon0_deg, 128.0);
        assert!(region_bounds("mars").is_none());
    }

    #[test]
    fn non_square_texels_and_bad_values_are_refused() {
        let b = bounds(0.0, 0.0, 2.0, 1.0);
        let p = Path::new("t");
        assert!(RegionalTexture::from_lights(4, 2, vec![0.0; 8], b, p).is_ok());
        let e = RegionalTexture::from_lights(4, 4, vec![0.0; 16], b, p).unwrap_err();
        assert!(e.to_string().contains("not square"), "{e}");
        let mut v = vec![0.0; 8];
        v[3] = f32::NAN;
        assert!(RegionalTexture::from_lights(4, 2, v, b, p).is_err());
        assert!(RegionalTexture::from_lights(4, 2, vec![0.0; 7], b, p).is_err());
    }

    /// A synthetic crop with one lit texel: point sampling finds it at its
    /// centre, a wide footprint spreads it (the mean is kept), and the
    /// composite uses the crop inside, the global texture outside and a
    /// linear mix over the feather.
    #[test]
    fn composite_uses_the_crop_inside_the_global_outside_and_feathers_the_seam() {
        // 0.01° texels over lon 10…12, lat 44…45.
        let (w, h) = (200usize, 100usize);
        let b = bounds(10.0, 44.0, 12.0, 45.0);
        let mut v = vec![0.2f32; w * h];
        v[50 * w + 120] = 5.0;
        let reg = RegionalTexture::from_lights(w, h, v, b, Path::new("crop")).unwrap();
        let (lat, lon) = reg.texel_centre_rad(120, 50);
        assert!(
            (lat.to_degrees() - 44.495).abs() < 1e-9 && (lon.to_degrees() - 11.205).abs() < 1e-9
        );
        assert!((reg.sample(lat, lon, 1e-9) - 5.0).abs() < 1e-5);
        // Half a texel east: halfway between 5.0 and 0.2.
        let half = 0.5 * reg.texel_rad();
        assert!((reg.sample(lat, lon + half, 1e-9) - 2.6).abs() < 1e-4);
        // A footprint of 8 texels: level 3, the spike spread over 64 texels.
        let wide = reg.sample(lat, lon, 8.0 * reg.texel_rad());
        assert!(wide > 0.2 && wide < 0.4, "{wide}");

        let global = Texture::from_luminance(64, 32, vec![0.7; 64 * 32], Path::new("g")).unwrap();
        let tex = PhotoTexture::new(Arc::new(reg), Arc::new(global), 0.2).unwrap();
        let at = |lat: f64, lon: f64| tex.sample(lat.to_radians(), lon.to_radians(), 1e-7);
        // Outside: exactly the global texture.
        assert_eq!(at(44.5, 9.5), 0.7);
        assert_eq!(at(45.3, 11.0), 0.7);
        // Deep inside: exactly the crop.
        assert_eq!(at(44.5, 10.6), 0.2);
        // Across the west seam: linear from 0.7 to 0.2 over 0.2°.
        let lons = [10.0, 10.05, 10.1, 10.15, 10.2];
        let vals: Vec<f32> = lons.iter().map(|&lo| at(44.5, lo)).collect();
        for (k, v) in vals.iter().enumerate() {
            let want = 0.7 - 0.5 * (k as f32 / 4.0);
            assert!((v - want).abs() < 1e-5, "lon {}: {v} vs {want}", lons[k]);
        }
        assert!(PhotoTexture::new(tex.regional.clone(), tex.global.clone(), 0.0).is_err());
        assert!(PhotoTexture::new(tex.regional.clone(), tex.global.clone(), 1.0).is_err());
    }

    /// The committed fixture: a cut of the Italy crop. Milan is lit, the
    /// Ligurian Sea is dark, and the texels are square.
    #[test]
    fn fixture_crop_has_milan_lit_and_the_sea_dark() {
        let reg = RegionalTexture::load(&repo_data(FIXTURE_CROP), FIXTURE_BOUNDS).unwrap();
        assert_eq!(reg.size(), (1200, 700));
        let at = |lat: f64, lon: f64| reg.sample(lat.to_radians(), lon.to_radians(), 1e-9);
        assert!(at(45.464, 9.190) > 0.5, "Milan {}", at(45.464, 9.190));
        assert!(at(43.6, 8.5) < 0.002, "Ligurian Sea {}", at(43.6, 8.5));
    }

    /// The committed cut of the Italy crop (see data/textures/README.md).
    pub(crate) const FIXTURE_CROP: &str = "textures/BlackMarble_VIIRS_z8_north_italy_0.005deg.jpg";
    pub(crate) const FIXTURE_BOUNDS: CropBounds = bounds(7.0, 43.0, 13.0, 46.5);

    /// Every shared regional crop loads with square texels and has its
    /// biggest city lit (shared-data policy).
    #[test]
    fn shared_regional_crops_load_with_their_bounds() {
        let cities = [
            ("italy_wmed", 45.464f64, 9.190f64),
            ("us_midwest", 41.878, -87.630),
            ("japan", 35.690, 139.692),
            ("mexico", 19.433, -99.133),
            ("socal_baja", 34.052, -118.244),
        ];
        for (name, lat, lon) in cities {
            let Some(p) = crate::testing::shared_data(&format!(
                "textures/regional_z8/{}",
                region_file_name(name)
            )) else {
                return;
            };
            let reg = RegionalTexture::load(&p, region_bounds(name).unwrap()).unwrap();
            let v = reg.sample(lat.to_radians(), lon.to_radians(), 2e-4);
            assert!(v > 0.3, "{name}: {v}");
        }
    }
}
