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

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::path::Path;

use rayon::prelude::*;

use crate::camera::Camera;
use crate::earth::EarthModel;
use crate::raycast::{LatLonMap, Terrain, latlon_map};
use crate::texture::{Texture, cos_lat};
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

/// Rows of output per rayon task: enough work (≥ a few thousand pixels) to
/// amortise the scheduling, small enough to balance two threads when the
/// limb crosses the frame.
const ROWS_PER_BAND: usize = 8;

/// Squared angular distance (radians², on the globe) from a pixel at
/// (`lat`, `lon`) with `cos_lat` = cos `lat` to a neighbour; NaN when the
/// neighbour is off the Earth. Locally flat: Δφ² + (cos φ·Δλ)², with Δλ
/// wrapped across the antimeridian (both longitudes are in [−π, π], so one
/// correction of 2π suffices). Branch-free, so that a row of them
/// vectorises.
#[inline(always)]
fn step2(lat: f64, lon: f64, cos_lat: f64, lat2: f64, lon2: f64) -> f64 {
    // Selects of constants (compare + mask) vectorise better than selects
    // of values.
    let d = lon2 - lon;
    let d = d - (if d > PI { TAU } else { 0.0 }) + (if d < -PI { TAU } else { 0.0 });
    let (dn, de) = (lat2 - lat, cos_lat * d);
    dn * dn + de * de
}

/// The squared footprint of pixel `i` (column `col`, row `row`) of a
/// `w`×`h` map, with every fallback: the larger of the steps to the right
/// and lower neighbours, each replaced by the left/upper neighbour at the
/// frame's edge or next to the limb (0 when neither is on the Earth).
/// `None` when the pixel itself is off the Earth.
fn footprint2_exact(map: &LatLonMap, col: usize, row: usize) -> Option<(f64, f64)> {
    let (w, h) = (map.width as usize, map.height as usize);
    let (lat, lon) = (&map.lat_rad, &map.lon_rad);
    let i = row * w + col;
    if lat[i].is_nan() {
        return None;
    }
    let la = lat[i].clamp(-FRAC_PI_2, FRAC_PI_2);
    let cl = cos_lat(la);
    let step = |j: usize| Some(step2(la, lon[i], cl, lat[j], lon[j])).filter(|d| !d.is_nan());
    let nx = if col + 1 < w { step(i + 1) } else { None }
        .or_else(|| if col > 0 { step(i - 1) } else { None });
    let ny = if row + 1 < h { step(i + w) } else { None }
        .or_else(|| if row > 0 { step(i - w) } else { None });
    Some((cl, nx.unwrap_or(0.0).max(ny.unwrap_or(0.0))))
}

/// Shade `out.len() / width` output rows starting at `row0` into `out`
/// (row-major, pre-filled with 0 = off-Earth).
///
/// Each pixel's footprint is the angular distance to its right and lower
/// neighbours in the lat/lon map (the local Jacobian of the pixel → ground
/// mapping, so distortion, obliquity and terrain are all in it), the larger
/// of the two. It is computed here, a row at a time into a row-sized
/// scratch, so the map is read once and no frame-sized footprint array is
/// stored. The row pass is branch-free (it vectorises); a NaN in it marks
/// the few pixels that need the fallbacks of [`footprint2_exact`] (last
/// row and column, next to the limb) or are off the Earth.
fn shade_band(map: &LatLonMap, texture: &Texture, gain: f32, row0: usize, out: &mut [f32]) {
    let (w, h) = (map.width as usize, map.height as usize);
    let (lat, lon) = (&map.lat_rad[..], &map.lon_rad[..]);
    // The last column is never written, so its NaN sends it to the exact
    // path, as it does the whole last row.
    let mut cos = vec![0f64; w];
    let mut fp2 = vec![f64::NAN; w];
    for (r, line) in out.chunks_mut(w).enumerate() {
        let row = row0 + r;
        let here = row * w;
        if row + 1 == h {
            fp2.fill(f64::NAN);
        } else {
            let (la, lo) = (&lat[here..here + w], &lon[here..here + w]);
            let (la_s, lo_s) = (&lat[here + w..here + 2 * w], &lon[here + w..here + 2 * w]);
            for c in 0..w - 1 {
                let phi = la[c].clamp(-FRAC_PI_2, FRAC_PI_2);
                let cl = cos_lat(phi);
                let right = step2(phi, lo[c], cl, la[c + 1], lo[c + 1]);
                let down = step2(phi, lo[c], cl, la_s[c], lo_s[c]);
                let m = if right > down { right } else { down };
                cos[c] = cl;
                // A NaN anywhere (this pixel or a neighbour off the Earth)
                // sends the pixel to the exact path.
                fp2[c] = if (right + down).is_nan() { f64::NAN } else { m };
            }
        }
        for (col, o) in line.iter_mut().enumerate() {
            let i = here + col;
            let (cl, f2) = if !fp2[col].is_nan() {
                (cos[col], fp2[col])
            } else {
                match footprint2_exact(map, col, row) {
                    Some(v) => v,
                    None => continue,
                }
            };
            let phi = lat[i].clamp(-FRAC_PI_2, FRAC_PI_2);
            *o = texture.sample_clamped(phi, lon[i], cl, f2) * gain;
        }
    }
}

/// Linear luminance of every pixel of a lat/lon map (row-major, 0 off the
/// Earth): the texture sampled at each pixel's latitude/longitude with the
/// pixel's footprint on the ground (see [`render`]), times `opts.exposure`.
///
/// [`render`] is `latlon_map` followed by this; call it directly to shade a
/// map again (another texture or exposure) without casting the rays again.
/// The map follows [`LatLonMap`]'s conventions (NaN off the Earth, and
/// longitudes in [−π, π] as the ray caster gives them: the footprint takes
/// neighbour differences modulo 2π once). Other values do not panic; they
/// give a wrong footprint (a blurrier pixel) or a black one.
///
/// # Errors
/// [`Error::Parameter`] when the exposure is not a finite positive number.
pub fn shade(latlon: &LatLonMap, texture: &Texture, opts: &RenderOptions) -> Result<Vec<f32>> {
    check_exposure(opts)?;
    let w = latlon.width as usize;
    let n = w * latlon.height as usize;
    if latlon.lat_rad.len() != n || latlon.lon_rad.len() != n {
        return Err(Error::param(
            "lat/lon map",
            format!(
                "{}×{} map with {} latitudes and {} longitudes",
                latlon.width,
                latlon.height,
                latlon.lat_rad.len(),
                latlon.lon_rad.len()
            ),
        ));
    }
    // Zeroed allocation is mapped lazily, so the first writes happen in
    // parallel inside the bands; 0 is also the off-Earth value.
    let mut luminance = vec![0f32; n];
    if n == 0 {
        return Ok(luminance);
    }
    luminance
        .par_chunks_mut(ROWS_PER_BAND * w)
        .enumerate()
        .for_each(|(b, band)| shade_band(latlon, texture, opts.exposure, b * ROWS_PER_BAND, band));
    Ok(luminance)
}

fn check_exposure(opts: &RenderOptions) -> Result<()> {
    if opts.exposure.is_finite() && opts.exposure > 0.0 {
        Ok(())
    } else {
        Err(Error::param(
            "exposure",
            format!("{} is not > 0", opts.exposure),
        ))
    }
}

/// Render the synthetic view of `camera`.
///
/// # Errors
/// [`Error::Parameter`] for invalid intrinsics or exposure.
pub fn render(
    camera: &Camera,
    earth: &EarthModel,
    texture: &Texture,
    terrain: Option<&Terrain>,
    opts: &RenderOptions,
) -> Result<Render> {
    camera.intrinsics.validate()?;
    check_exposure(opts)?;
    let latlon = latlon_map(camera, earth, terrain);
    let luminance = shade(&latlon, texture, opts)?;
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
    /// Number of pixels `width × height`.
    fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// 8-bit sRGB grey image of the render. (A `luminance` buffer of the
    /// wrong length — the fields are public — is cut or padded with black.)
    pub fn to_gray8(&self) -> image::GrayImage {
        let mut data: Vec<u8> = self
            .luminance
            .par_iter()
            .map(|&l| (srgb_encode(l) * 255.0 + 0.5) as u8)
            .collect();
        data.resize(self.pixel_count(), 0);
        // The length now matches, so from_raw cannot fail; no panic path either way.
        image::GrayImage::from_raw(self.width, self.height, data)
            .unwrap_or_else(|| image::GrayImage::new(self.width, self.height))
    }

    /// 16-bit sRGB grey image of the render (see [`Render::to_gray8`]).
    pub fn to_gray16(&self) -> image::ImageBuffer<image::Luma<u16>, Vec<u16>> {
        let mut data: Vec<u16> = self
            .luminance
            .par_iter()
            .map(|&l| (srgb_encode(l) * 65535.0 + 0.5) as u16)
            .collect();
        data.resize(self.pixel_count(), 0);
        image::ImageBuffer::from_raw(self.width, self.height, data)
            .unwrap_or_else(|| image::ImageBuffer::new(self.width, self.height))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Intrinsics, OrientationMode, Pointing};
    use crate::earth::Geodetic;
    use crate::orbit::Ephemeris;
    use crate::raycast::pixel_to_ground;
    use crate::testing::repo_data;

    /// The bundled photo ISS053-E-13244's geometry (bundled TLEs, 24 mm on
    /// 36×23.9 mm, yaw 0 / pitch 46 / roll 8 in North mode, as the demo
    /// reads it off the photo) at `w`×`h`: the western Mediterranean at
    /// night with the limb across the top of the frame.
    fn photo_camera(w: u32, h: u32) -> Camera {
        let eph = Ephemeris::from_paths(&[repo_data("tle")]).unwrap();
        let t = chrono::DateTime::parse_from_rfc3339("2017-09-10T01:14:26Z")
            .unwrap()
            .with_timezone(&chrono::Utc);
        let s = eph.state_at(t, chrono::Duration::days(3)).unwrap();
        let k = Intrinsics {
            width_px: w,
            height_px: h,
            focal_m: 0.024,
            sensor_width_m: 0.036,
            sensor_height_m: 0.0239,
            k1: 0.0,
        };
        let p = Pointing::from_degrees(0.0, 46.0, 8.0, OrientationMode::North);
        Camera::place(k, &EarthModel::Wgs84, s.pos_ecef_m, s.vel_ecef_m_s, &p)
    }

    /// A camera 420 km above (lat, lon) flying north, pitched 60° off nadir
    /// towards `yaw_deg`: with a 65° wide lens the limb is in the frame.
    fn camera_over(lat: f64, lon: f64, yaw_deg: f64, w: u32, h: u32) -> Camera {
        let earth = EarthModel::Wgs84;
        let g = Geodetic::from_degrees(lat, lon, 420_000.0);
        let vel = crate::earth::Enu::at(g.lat_rad, g.lon_rad).north * 7_600.0;
        let k = Intrinsics {
            width_px: w,
            height_px: h,
            focal_m: 0.028,
            sensor_width_m: 0.036,
            sensor_height_m: 0.0239,
            k1: 0.0,
        };
        let p = Pointing::from_degrees(yaw_deg, 60.0, 5.0, OrientationMode::North);
        Camera::place(k, &earth, earth.to_ecef(g), vel, &p)
    }

    fn black_marble() -> Texture {
        Texture::load(&repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg")).unwrap()
    }

    fn pearson(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len() as f64;
        let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
        let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
        for (x, y) in a.iter().zip(b) {
            sab += (x - ma) * (y - mb);
            saa += (x - ma) * (x - ma);
            sbb += (y - mb) * (y - mb);
        }
        sab / (saa * sbb).sqrt()
    }

    #[test]
    fn constant_texture_renders_the_constant_on_earth_and_black_off_it() {
        let t = Texture::from_luminance(256, 128, vec![0.37; 256 * 128], Path::new("c")).unwrap();
        let opts = RenderOptions { exposure: 2.0 };
        let cams = [
            ("photo", photo_camera(640, 426)),
            // Across the antimeridian, and over the pole's parallels.
            ("dateline", camera_over(-30.0, 179.8, 90.0, 320, 213)),
            ("arctic", camera_over(84.0, 20.0, 0.0, 320, 213)),
        ];
        for (label, cam) in cams {
            let r = render(&cam, &EarthModel::Wgs84, &t, None, &opts).unwrap();
            let (mut hit, mut off) = (0, 0);
            for (i, &v) in r.luminance.iter().enumerate() {
                if r.latlon.lat_rad[i].is_nan() {
                    assert_eq!(v, 0.0, "{label}: off-Earth pixel {i} is {v}");
                    off += 1;
                } else {
                    assert!((v - 0.74).abs() < 1e-6, "{label}: pixel {i} is {v}");
                    hit += 1;
                }
            }
            // Both kinds are present: the limb crosses every one of these frames.
            assert!(hit > 1000 && off > 1000, "{label}: {hit} hit, {off} off");
        }
    }

    #[test]
    fn scene_render_has_its_lights_where_the_texture_has_them() {
        // Reference: an independent ray per pixel (`pixel_to_ground`), the
        // texture point-sampled there. The render filters by the pixel's
        // footprint (≈ 1.3 km at nadir for a 9.8 km texel, so mostly
        // magnified), so the two agree except for the filtering near the limb.
        let (w, h) = (640u32, 426u32);
        let cam = photo_camera(w, h);
        let earth = EarthModel::Wgs84;
        let tex = black_marble();
        let r = render(&cam, &earth, &tex, None, &RenderOptions::default()).unwrap();
        let (mut got, mut want, mut mirrored) = (vec![], vec![], vec![]);
        for row in 0..h {
            for col in 0..w {
                let i = (row * w + col) as usize;
                let g = pixel_to_ground(&cam, &earth, None, col as f64 + 0.5, row as f64 + 0.5);
                assert_eq!(
                    g.is_some(),
                    !r.latlon.lat_rad[i].is_nan(),
                    "pixel {col}, {row}"
                );
                let Some(g) = g else { continue };
                got.push(r.luminance[i] as f64);
                want.push(tex.sample(g.lat_rad, g.lon_rad, 1e-9) as f64);
                // The same pixel of the left–right mirrored render: a
                // control that the comparison can tell geometry apart.
                mirrored.push(r.luminance[(row * w + (w - 1 - col)) as usize] as f64);
            }
        }
        let lit = want.iter().filter(|&&v| v > 0.1).count();
        assert!(
            lit > 500,
            "only {lit} lit pixels in the reference: not a night scene"
        );
        let c = pearson(&got, &want);
        let c_mirror = pearson(&mirrored, &want);
        eprintln!(
            "{} hit pixels, {lit} lit; correlation {c:.4}, mirrored {c_mirror:.4}",
            got.len()
        );
        assert!(c > 0.9, "render vs point-sampled texture: correlation {c}");
        assert!(c_mirror < 0.5, "mirrored control correlates at {c_mirror}");
        // Radiometry: the render's total light is the texture's (filtering
        // moves light between pixels, it does not create or remove it).
        let (sg, sw) = (got.iter().sum::<f64>(), want.iter().sum::<f64>());
        assert!((sg / sw - 1.0).abs() < 0.05, "total light {sg} vs {sw}");
    }

    #[test]
    fn texels_finer_than_the_pixels_average_instead_of_aliasing() {
        // A 9.8 km checkerboard seen through 24×16 pixels of 30–150 km: every
        // pixel must be the mean, 0.5, where point sampling gives 0 or 1.
        let (tw, th) = (4096, 2048);
        let data: Vec<f32> = (0..tw * th)
            .map(|k| ((k % tw + k / tw) % 2) as f32)
            .collect();
        let tex = Texture::from_luminance(tw, th, data, Path::new("checker")).unwrap();
        let earth = EarthModel::Wgs84;
        let cam = photo_camera(24, 16);
        let r = render(&cam, &earth, &tex, None, &RenderOptions::default()).unwrap();
        let (mut n, mut close, mut point_dev) = (0, 0, 0.0);
        for (i, &v) in r.luminance.iter().enumerate() {
            let (la, lo) = (r.latlon.lat_rad[i], r.latlon.lon_rad[i]);
            if la.is_nan() {
                continue;
            }
            n += 1;
            if (v - 0.5).abs() < 0.01 {
                close += 1;
            }
            point_dev += (tex.sample(la, lo, 1e-9) - 0.5).abs() as f64;
        }
        assert!(n > 200, "{n} hit pixels");
        assert_eq!(close, n, "{close} of {n} pixels are the mean");
        // The control: unfiltered, the same pixels alias (bilinear point
        // samples of a checkerboard deviate from its mean by 1/8 on average).
        let point_dev = point_dev / n as f64;
        assert!(point_dev > 0.08, "point sampling deviates {point_dev}");
    }

    /// [`shade`] with the exact per-pixel footprint for every pixel.
    fn shade_reference(map: &LatLonMap, t: &Texture) -> Vec<f32> {
        let (w, h) = (map.width as usize, map.height as usize);
        let mut out = vec![0f32; w * h];
        for row in 0..h {
            for col in 0..w {
                if let Some((cl, f2)) = footprint2_exact(map, col, row) {
                    let i = row * w + col;
                    out[i] = t.sample_clamped(map.lat_rad[i], map.lon_rad[i], cl, f2);
                }
            }
        }
        out
    }

    #[test]
    fn vectorised_footprints_match_the_exact_ones() {
        // The row pass must give every pixel the footprint the fallback
        // rules give it: same texture lookup, bit for bit.
        let tex = black_marble();
        for cam in [
            photo_camera(300, 200),
            camera_over(-30.0, 179.8, 90.0, 301, 199),
            camera_over(84.0, 20.0, 0.0, 160, 107),
        ] {
            let map = latlon_map(&cam, &EarthModel::Wgs84, None);
            let fast = shade(&map, &tex, &RenderOptions::default()).unwrap();
            assert_eq!(fast, shade_reference(&map, &tex));
        }
    }

    #[test]
    fn bad_exposure_and_mismatched_maps_are_refused() {
        let t = Texture::from_luminance(8, 4, vec![1.0; 32], Path::new("c")).unwrap();
        let map = LatLonMap::new(4, 3);
        for e in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            let err = shade(&map, &t, &RenderOptions { exposure: e }).unwrap_err();
            assert!(err.to_string().contains("exposure"), "{err}");
        }
        let mut bad = map.clone();
        bad.lon_rad.pop();
        let err = shade(&bad, &t, &RenderOptions::default()).unwrap_err();
        assert!(err.to_string().contains("4×3 map"), "{err}");
        // All off-Earth: black, and an empty map is fine.
        assert_eq!(
            shade(&map, &t, &RenderOptions::default()).unwrap(),
            vec![0.0; 12]
        );
        assert!(
            shade(&LatLonMap::new(0, 0), &t, &RenderOptions::default())
                .unwrap()
                .is_empty()
        );
    }
}
