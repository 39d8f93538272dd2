//! A night-lights reference of any size and extent, read through GDAL.
//!
//! A [`Reference`] is one raster GDAL opens — a GeoTIFF, a COG, a VRT that
//! places fine regional rasters over a coarse global one (later sources
//! over earlier ones), or a plain 2:1 JPEG/PNG taken as global — in
//! EPSG:4326 (see [`crate::io::reference`] for what is accepted). Its
//! *level k* is the raster reduced 2^k times by area averaging (GDAL's
//! overviews where the file has them).
//!
//! - At open, the **coarse level** K — the first level no wider than
//!   [`ReferenceOptions::coarse_max_width`] — is read whole and kept
//!   ([`Reference::coarse_global`]); it is what the black level is
//!   estimated on, what coverage is judged by, and what every frame falls
//!   back to. A raster no wider than that is simply kept whole (K = 0; the
//!   bundled 4096×2048 texture is loaded exactly as [`Texture::load`]
//!   does).
//! - Per frame, [`Reference::texture_for_camera`] casts a coarse grid of
//!   the camera's rays, takes each ray's ground footprint, and reads, for
//!   every level k < K that some ray needs (the mip level the sampler
//!   would pick for that footprint), the window around the rays needing k
//!   or finer, at level k. Windows are aligned to the coarse level's texels
//!   and keep mip levels down to K, so every window, and the coarse level
//!   under them, hold the same box averages of the raster: the stack
//!   samples what one full-resolution pyramid would, wherever the windows
//!   reach (seams differ only by the f32 rounding of the averages). The
//!   windows of one frame hold at most [`ReferenceOptions::max_window_texels`]
//!   texels (beyond that the finest levels are dropped and their rays read
//!   one level coarser). The texture is the caller's to drop: nothing is
//!   cached, memory stays flat over a timelapse.
//! - Colour (8- or 16-bit sRGB) rasters are decoded to linear luminance
//!   *before* averaging: their windows are read at level 0 and reduced
//!   here (GDAL's overviews of sRGB codes would darken the lights), and they
//!   may hold at most [`ReferenceOptions::max_colour_pixels`] pixels. Only
//!   the coarse level of a colour COG with overviews (the bundled 16k one,
//!   `issgeo reference build --jpeg-quality`) is its own overview, so that
//!   opening it stays cheap. A luminance COG from `issgeo reference build`
//!   has no such limit.
//!
//! Samples outside the raster's data are 0 (no light); a frame that sees
//! less than [`ReferenceOptions::min_coverage`] of its ground covered is an
//! error naming the file.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::io::Read;
use std::path::{Path, PathBuf};

use super::grid::east_of;
use super::{BlackLevel, GridExtent, Texture, TextureOptions, decode};
use crate::camera::Camera;
use crate::earth::{EarthModel, Geodetic, wrap_pi};
use crate::io::reference::{BandLayout, RasterInfo, WindowReader};
use crate::raycast::LatLonBounds;
use crate::{Error, Result};

/// How a [`Reference`] is read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceOptions {
    /// Widest coarse level kept in memory, texels (the coarse level is the
    /// first power-of-two reduction no wider than this).
    pub coarse_max_width: usize,
    /// Most texels the windows of one frame may hold (level 0 of each
    /// window; its mips add a third).
    pub max_window_texels: usize,
    /// Least fraction of the ground a frame sees that the reference must
    /// cover.
    pub min_coverage: f64,
    /// Floor subtracted from every texel (estimated on the coarse level).
    pub black_level: BlackLevel,
    /// Largest colour (sRGB) raster, pixels.
    pub max_colour_pixels: u64,
}

impl Default for ReferenceOptions {
    fn default() -> Self {
        ReferenceOptions {
            coarse_max_width: 4096,
            max_window_texels: 32 << 20,
            min_coverage: 0.5,
            black_level: BlackLevel::Auto,
            max_colour_pixels: crate::Limits::default().max_image_pixels,
        }
    }
}

impl ReferenceOptions {
    /// Checks the values; the error names the key (`reference.*`).
    pub fn validate(&self) -> Result<()> {
        if self.coarse_max_width < 2 {
            return Err(Error::param(
                "reference.coarse_max_width",
                format!("{} is below 2 texels", self.coarse_max_width),
            ));
        }
        if self.max_window_texels == 0 {
            return Err(Error::param("reference.max_window_texels", "must be > 0"));
        }
        if !(self.min_coverage.is_finite() && (0.0..=1.0).contains(&self.min_coverage)) {
            return Err(Error::param(
                "reference.min_coverage",
                format!("{} is outside [0, 1]", self.min_coverage),
            ));
        }
        Ok(())
    }
}

/// Linear luminance of a reference on a lon/lat window, no data as NaN
/// (what the VIIRS refinement resamples onto a frame's grid).
#[derive(Clone, Debug)]
pub struct LinearWindow {
    pub width: usize,
    pub height: usize,
    /// Row-major from the north edge; NaN where the reference has no data.
    pub values: Vec<f32>,
    /// North-up geotransform in degrees (the western edge may lie outside
    /// ±180° for a window across the antimeridian).
    pub geotransform: [f64; 6],
}

/// How a frame's footprints were met (for logs and tests).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WindowReport {
    /// (level, width, height) of every window read, finest first.
    pub windows: Vec<(usize, usize, usize)>,
    /// Fraction of the frame's sampled ground inside the reference's data.
    pub coverage: f64,
    /// Levels dropped to stay within `max_window_texels`.
    pub coarsened_by: usize,
}

/// A ground ray of a planning grid: where, and the footprint of one output
/// pixel there (radians).
#[derive(Clone, Copy, Debug)]
struct GroundSample {
    lat: f64,
    lon: f64,
    footprint: f64,
}

/// A reference raster, its coarse level in memory (see the module docs).
#[derive(Clone, Debug)]
pub struct Reference {
    path: PathBuf,
    /// None when the whole file was decoded without GDAL (a 2:1 JPEG/PNG no
    /// wider than the coarse level, or OpenEXR).
    info: Option<RasterInfo>,
    /// Level 0 of the raster.
    extent: GridExtent,
    coarse_level: usize,
    coarse: Texture,
    /// Whether each coarse texel holds data (None: everywhere).
    coverage: Option<Vec<bool>>,
    opts: ReferenceOptions,
}

/// First bytes of the file (to tell formats GDAL is not needed for).
fn magic(path: &Path) -> Result<Vec<u8>> {
    let mut m = [0u8; 8];
    let n = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut m))
        .map_err(|e| Error::io(path, e))?;
    Ok(m[..n].to_vec())
}

impl Reference {
    /// Open a reference with the default options.
    pub fn open(path: &Path) -> Result<Reference> {
        Reference::open_with(path, &ReferenceOptions::default())
    }

    /// Open a reference: check it, read its coarse level, estimate the
    /// black level (see the module docs).
    ///
    /// # Errors
    /// The file is missing, not a reference GDAL reads (CRS, bands,
    /// georeferencing: the message names the file and what is wrong), a
    /// colour raster above `max_colour_pixels`, or unreadable pixels.
    pub fn open_with(path: &Path, opts: &ReferenceOptions) -> Result<Reference> {
        opts.validate()?;
        let m = magic(path)?;
        let is_exr = m.starts_with(&[0x76, 0x2F, 0x31, 0x01]);
        let is_image = m.starts_with(&[0xFF, 0xD8, 0xFF]) || m.starts_with(b"\x89PNG");
        let small_plain = is_image
            && image::ImageReader::open(path)
                .and_then(|r| r.with_guessed_format())
                .ok()
                .and_then(|r| r.into_dimensions().ok())
                .is_some_and(|(w, h)| w == 2 * h && w as usize <= opts.coarse_max_width);
        if is_exr || small_plain {
            // Decoded whole, exactly as `Texture::load` does.
            let t = Texture::load_with(
                path,
                &TextureOptions {
                    black_level: opts.black_level,
                    max_width: None,
                },
            )?;
            return Ok(Reference {
                path: path.to_path_buf(),
                info: None,
                extent: GridExtent::global(t.width(), t.height()),
                coarse_level: 0,
                coarse: t,
                coverage: None,
                opts: *opts,
            });
        }
        let reader = WindowReader::open(path)?;
        let info = reader.info().clone();
        if let BandLayout::Srgb { .. } = info.layout {
            let px = info.width as u64 * info.height as u64;
            if px > opts.max_colour_pixels {
                return Err(Error::Limits {
                    message: format!(
                        "{}: a {}×{} colour (sRGB) reference is decoded window by window at full \
                         resolution and may have at most {} pixels ([limits] max_image_pixels); \
                         `issgeo reference build` turns it into a luminance COG with overviews",
                        path.display(),
                        info.width,
                        info.height,
                        opts.max_colour_pixels
                    ),
                });
            }
        }
        let extent = GridExtent::from_geotransform_deg(info.geotransform, info.width, info.height);
        extent.validate(path)?;
        let mut k = 0;
        while info.width.div_ceil(1 << k) > opts.coarse_max_width {
            k += 1;
        }
        let (cw, ch) = (info.width.div_ceil(1 << k), info.height.div_ceil(1 << k));
        let mut values = read_coarse(&reader, k)?;
        let coverage: Vec<bool> = values.iter().map(|v| v.is_finite()).collect();
        if !coverage.iter().any(|&c| c) {
            return Err(Error::no_data(format!(
                "{}: no pixel holds data (all nodata or transparent)",
                path.display()
            )));
        }
        let black_level = super::resolve_black_level(opts.black_level, &values)?;
        finish_values(&mut values, black_level);
        let coarse = Texture::from_grid(
            GridExtent {
                width: cw,
                height: ch,
                ..extent
            },
            values,
            path,
            None,
            black_level,
        )?;
        let all = coverage.iter().all(|&c| c);
        Ok(Reference {
            path: path.to_path_buf(),
            info: Some(info),
            extent,
            coarse_level: k,
            coarse,
            coverage: (!all).then_some(coverage),
            opts: *opts,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What GDAL says about the raster (None when it was decoded whole
    /// without GDAL).
    pub fn info(&self) -> Option<&RasterInfo> {
        self.info.as_ref()
    }

    /// Placement of the raster's level 0.
    pub fn extent(&self) -> GridExtent {
        self.extent
    }

    /// The level kept in memory (0: the whole raster is).
    pub fn coarse_level(&self) -> usize {
        self.coarse_level
    }

    /// The black level subtracted from every texel.
    pub fn black_level(&self) -> f32 {
        self.coarse.black_level()
    }

    /// Whether the raster had no georeferencing and was taken as global.
    pub fn assumed_global(&self) -> bool {
        self.info.as_ref().is_none_or(|i| i.assumed_global)
    }

    /// The options it was opened with.
    pub fn options(&self) -> &ReferenceOptions {
        &self.opts
    }

    /// The coarse level of the whole raster (≤ `coarse_max_width` texels
    /// wide), always in memory: sample it anywhere on the globe (0 where
    /// the raster has no data) at footprints of about its texel
    /// ([`Texture::texel_rad`]) or more — e.g. over the whole Earth disc
    /// visible from the ISS. Cheap to clone (shared grids).
    pub fn coarse_global(&self) -> &Texture {
        &self.coarse
    }

    /// Fraction of `points` (lat, lon radians) where the raster has data.
    pub fn coverage_of(&self, points: impl IntoIterator<Item = (f64, f64)>) -> f64 {
        let (mut n, mut have) = (0usize, 0usize);
        for (lat, lon) in points {
            n += 1;
            if self.covers(lat, lon) {
                have += 1;
            }
        }
        if n == 0 { 0.0 } else { have as f64 / n as f64 }
    }

    /// Whether the raster has data at (`lat`, `lon`), radians.
    pub fn covers(&self, lat: f64, lon: f64) -> bool {
        let e = self.coarse.grid_extent(0).unwrap_or(self.extent);
        if !e.contains(lat, lon) {
            return false;
        }
        let Some(cov) = &self.coverage else {
            return true;
        };
        let col = ((east_of(lon, e.lon_west_rad) / e.dlon_rad()) as usize).min(e.width - 1);
        let row = (((e.lat_north_rad - lat) / e.dlat_rad()).max(0.0) as usize).min(e.height - 1);
        cov[row * e.width + col]
    }

    /// The texture a render of `camera` needs: windows at the levels its
    /// pixels' footprints need over the coarse level (see the module docs).
    ///
    /// # Errors
    /// [`Error::NoData`] naming the file when the reference covers less
    /// than `min_coverage` of the ground the camera sees, or the camera
    /// sees no Earth; GDAL errors reading a window (naming the file, and
    /// the source of a VRT that fails).
    pub fn texture_for_camera(&self, camera: &Camera, earth: &EarthModel) -> Result<Texture> {
        self.texture_for_camera_with_report(camera, earth)
            .map(|(t, _)| t)
    }

    /// [`Reference::texture_for_camera`] and what it read.
    pub fn texture_for_camera_with_report(
        &self,
        camera: &Camera,
        earth: &EarthModel,
    ) -> Result<(Texture, WindowReport)> {
        let (plans, mut report) = self.plan_for_camera(camera, earth)?;
        if plans.is_empty() && self.coarse_level == 0 {
            return Ok((self.coarse.clone(), report));
        }
        let windows = self.read_plans(&plans)?;
        report.windows = plans
            .iter()
            .map(|p| (p.level, p.cols(), p.rows()))
            .collect();
        Ok((Texture::stacked(&windows, &self.coarse), report))
    }

    /// The level-0 texel (radians north–south) of the finest level a render
    /// of `camera` reads — what [`Reference::texture_for_camera`] would
    /// give as [`Texture::texel_rad`] — without reading a pixel: e.g. to
    /// choose the scale at which that render is matched.
    ///
    /// # Errors
    /// As [`Reference::texture_for_camera`] (coverage, no Earth in view).
    pub fn render_texel_rad(&self, camera: &Camera, earth: &EarthModel) -> Result<f64> {
        let (plans, _) = self.plan_for_camera(camera, earth)?;
        Ok(plans
            .iter()
            .map(|p| p.level)
            .min()
            .map_or(self.coarse.texel_rad(), |l| {
                self.extent.dlat_rad() * (1u64 << l) as f64
            }))
    }

    /// The windows (finest level first) a render of `camera` reads, within
    /// the budget; none when the coarse level is the raster itself.
    fn plan_for_camera(
        &self,
        camera: &Camera,
        earth: &EarthModel,
    ) -> Result<(Vec<WindowPlan>, WindowReport)> {
        let (samples, spacing) = ground_samples(camera, earth)?;
        let coverage = self.coverage_of(samples.iter().map(|s| (s.lat, s.lon)));
        if coverage < self.opts.min_coverage {
            let b = bounds_of(&samples, camera, earth, 0.0);
            return Err(Error::no_data(format!(
                "{} covers {:.1}% of the ground the frame sees (lat {:.2}..{:.2}°, lon \
                 {:.2}..{:.2}°), less than the {:.0}% needed ([reference] min_coverage); its \
                 data spans lat {:.2}..{:.2}°, lon {:.2}..{:.2}°",
                self.path.display(),
                100.0 * coverage,
                b.0.to_degrees(),
                b.1.to_degrees(),
                b.2.to_degrees(),
                b.3.to_degrees(),
                100.0 * self.opts.min_coverage,
                self.extent.lat_south_rad().to_degrees(),
                self.extent.lat_north_rad.to_degrees(),
                self.extent.lon_west_rad.to_degrees(),
                (self.extent.lon_west_rad + self.extent.lon_span_rad).to_degrees(),
            )));
        }
        let mut report = WindowReport {
            coverage,
            ..Default::default()
        };
        if self.coarse_level == 0 {
            return Ok((Vec::new(), report));
        }
        let pole = pole_seen(camera, earth);
        // The level each ray needs: the finer of the two the sampler blends
        // for its north–south footprint (the east–west one only ever makes
        // it coarser).
        let dlat0 = self.extent.dlat_rad();
        let needed: Vec<usize> = samples
            .iter()
            .map(|s| level_for(s.footprint, dlat0).min(self.coarse_level))
            .collect();
        let mut floor = needed.iter().copied().min().unwrap_or(self.coarse_level);
        loop {
            let plans = self.plan(&samples, &needed, floor, spacing, pole);
            let texels: usize = plans.iter().map(|p| p.texels()).sum();
            if texels <= self.opts.max_window_texels || floor >= self.coarse_level {
                report.coarsened_by =
                    floor - needed.iter().copied().min().unwrap_or(self.coarse_level);
                return Ok((plans, report));
            }
            floor += 1;
        }
    }

    /// The texture for sampling the lon/lat `bounds` (radians: lat_min,
    /// lat_max, lon_min, lon_max; lon_max may exceed π across the
    /// antimeridian) at footprints of `texel_rad` or more: one window at
    /// the level of that texel (or coarser, within `max_window_texels`)
    /// over the coarse level. E.g. a rectified frame's grid, or the whole
    /// disc a blind pointing search may see ([`visible_disc_bounds`]).
    ///
    /// # Errors
    /// GDAL errors reading the window.
    pub fn texture_for_region(&self, bounds: LatLonBounds, texel_rad: f64) -> Result<Texture> {
        if self.coarse_level == 0 {
            return Ok(self.coarse.clone());
        }
        let mut level = level_for(texel_rad, self.extent.dlat_rad()).min(self.coarse_level);
        // Room for the filter of every footprint up to the coarse level's
        // texel (1.5 of its texels, plus half the east–west extent), so
        // that inside `bounds` no sample falls to the coarse level early.
        let coarse_texel = self.extent.dlat_rad() * (1u64 << self.coarse_level) as f64;
        let bounds = widen(bounds, 3.0 * coarse_texel);
        while level < self.coarse_level {
            let plan = self.region_plan(bounds, level);
            match plan {
                None => break,
                Some(p) if p.texels() <= self.opts.max_window_texels => {
                    let w = self.read_plans(std::slice::from_ref(&p))?;
                    return Ok(Texture::stacked(&w, &self.coarse));
                }
                Some(_) => level += 1,
            }
        }
        Ok(self.coarse.clone())
    }

    /// Linear luminance (black level subtracted, no data NaN) over the
    /// lon/lat `bounds` at the finest level whose texel is at most
    /// `texel_rad` (at least level 0, at most the coarse level): what the
    /// VIIRS refinement resamples onto a frame's grid. Nothing outside the
    /// raster is read; the window may be empty of data.
    ///
    /// # Errors
    /// [`Error::NoData`] naming the file when the bounds miss the raster;
    /// GDAL errors reading it.
    pub fn linear_window(&self, bounds: LatLonBounds, texel_rad: f64) -> Result<LinearWindow> {
        let level = level_for(texel_rad, self.extent.dlat_rad()).min(self.coarse_level);
        let texel = self.extent.dlat_rad() * (1u64 << level) as f64;
        let plan = self
            .region_plan(widen(bounds, 2.0 * texel), level)
            .ok_or_else(|| {
                Error::no_data(format!(
                    "{} does not cover lat {:.4}..{:.4}°, lon {:.4}..{:.4}° (its extent is lat \
                 {:.4}..{:.4}°, lon {:.4}..{:.4}°)",
                    self.path.display(),
                    bounds.0.to_degrees(),
                    bounds.1.to_degrees(),
                    bounds.2.to_degrees(),
                    bounds.3.to_degrees(),
                    self.extent.lat_south_rad().to_degrees(),
                    self.extent.lat_north_rad.to_degrees(),
                    self.extent.lon_west_rad.to_degrees(),
                    (self.extent.lon_west_rad + self.extent.lon_span_rad).to_degrees()
                ))
            })?;
        let values = if level == self.coarse_level {
            self.coarse_values(&plan)
        } else {
            let mut v = self.read_plan_values(&plan)?;
            let b = self.black_level();
            for x in &mut v {
                if x.is_finite() {
                    *x = (*x - b).max(0.0);
                }
            }
            v
        };
        let e = plan.extent(&self.extent);
        Ok(LinearWindow {
            width: e.width,
            height: e.height,
            values,
            geotransform: [
                e.lon_west_rad.to_degrees(),
                e.dlon_rad().to_degrees(),
                0.0,
                e.lat_north_rad.to_degrees(),
                0.0,
                -e.dlat_rad().to_degrees(),
            ],
        })
    }

    /// Windows for `samples` with levels `needed` (each at least `floor`).
    fn plan(
        &self,
        samples: &[GroundSample],
        needed: &[usize],
        floor: usize,
        spacing: f64,
        pole: Option<f64>,
    ) -> Vec<WindowPlan> {
        let mut plans = Vec::new();
        for level in floor..self.coarse_level {
            // A window at a level some ray needs, around every ray that
            // needs it or finer.
            if !needed.iter().any(|&n| n.max(floor) == level) {
                continue;
            }
            let members: Vec<GroundSample> = samples
                .iter()
                .zip(needed)
                .filter(|(_, n)| (**n).max(floor) <= level)
                .map(|(s, _)| *s)
                .collect();
            let fp_max = members.iter().map(|s| s.footprint).fold(0.0, f64::max);
            let texel = self.extent.dlat_rad() * (1u64 << level) as f64;
            // Rays are `spacing` output pixels apart: the pixels between
            // them reach that many footprints further, and a filter reaches
            // its taps' bilinear neighbours at the next level.
            let margin = (spacing + 2.0) * fp_max + 4.0 * texel;
            let b = lat_lon_bounds(&members, margin, pole);
            if let Some(p) = self.region_plan(b, level) {
                plans.push(p);
            }
        }
        plans
    }

    /// The window of level `level` over `bounds`, aligned to the coarse
    /// level's texels and clipped to the raster; None when they miss it.
    fn region_plan(&self, bounds: LatLonBounds, level: usize) -> Option<WindowPlan> {
        let e = &self.extent;
        let (lat_min, lat_max, lon_min, lon_max) = bounds;
        let scale = (1usize << level) as f64;
        let (tlat, tlon) = (e.dlat_rad() * scale, e.dlon_rad() * scale);
        let (wl, hl) = (e.width.div_ceil(1 << level), e.height.div_ceil(1 << level));
        let align = 1usize << (self.coarse_level - level);
        let floor_to = |v: i64| v.div_euclid(align as i64) * align as i64;
        let ceil_to = |v: i64| (v + align as i64 - 1).div_euclid(align as i64) * align as i64;
        let r0 = floor_to(((e.lat_north_rad - lat_max) / tlat).floor() as i64).max(0);
        let r1 = ceil_to(((e.lat_north_rad - lat_min) / tlat).ceil() as i64).min(hl as i64);
        if r1 <= r0 {
            return None;
        }
        let span = lon_max - lon_min;
        let (c0, c1) = if e.wraps() {
            if span >= TAU - 1e-12 {
                (0, wl as i64)
            } else {
                let c = (east_of(lon_min, e.lon_west_rad) / tlon).floor() as i64;
                let (c0, c1) = (floor_to(c), ceil_to(c + (span / tlon).ceil() as i64 + 1));
                if c1 - c0 >= wl as i64 {
                    (0, wl as i64)
                } else {
                    (c0, c1)
                }
            }
        } else {
            // Longitudes in the raster's own frame, continuous across ±π
            // around its centre.
            let mid = e.lon_west_rad + 0.5 * e.lon_span_rad;
            let rel = |lon: f64| wrap_pi(lon - mid) + 0.5 * e.lon_span_rad;
            let (a, b) = if span >= TAU - 1e-12 {
                (0.0, e.lon_span_rad)
            } else {
                let a = rel(lon_min);
                (a, a + span)
            };
            let c0 = floor_to((a / tlon).floor() as i64).max(0);
            let c1 = ceil_to((b / tlon).ceil() as i64).min(wl as i64);
            if c1 <= c0 {
                return None;
            }
            (c0, c1)
        };
        Some(WindowPlan {
            level,
            c0,
            c1,
            r0: r0 as usize,
            r1: r1 as usize,
            level_width: wl,
            wraps: e.wraps(),
            raster_width: e.width,
            raster_height: e.height,
        })
    }

    /// Read every planned window as a texture (black level subtracted, no
    /// data 0), finest first; one GDAL open for all of them.
    fn read_plans(&self, plans: &[WindowPlan]) -> Result<Vec<Texture>> {
        if plans.is_empty() {
            return Ok(Vec::new());
        }
        let reader = WindowReader::open(&self.path)?;
        let b = self.black_level();
        plans
            .iter()
            .map(|p| {
                let mut v = read_plan_with(&reader, p)?;
                finish_values(&mut v, b);
                Texture::window(
                    p.extent(&self.extent),
                    v,
                    &self.path,
                    Some(self.coarse_level - p.level),
                    b,
                    p.data_edges(),
                )
            })
            .collect()
    }

    fn read_plan_values(&self, plan: &WindowPlan) -> Result<Vec<f32>> {
        let reader = WindowReader::open(&self.path)?;
        read_plan_with(&reader, plan)
    }

    /// A window of the coarse level (from memory), no data NaN.
    fn coarse_values(&self, plan: &WindowPlan) -> Vec<f32> {
        let Some((w, _, data)) = self.coarse.level(0) else {
            return Vec::new();
        };
        let mut out = Vec::with_capacity(plan.cols() * plan.rows());
        for r in plan.r0..plan.r1 {
            for c in plan.columns() {
                let k = r * w + c;
                let have = self.coverage.as_ref().is_none_or(|cov| cov[k]);
                out.push(if have { data[k] } else { f32::NAN });
            }
        }
        out
    }
}

/// `bounds` widened by `margin_rad` north–south and by margin / cos φ
/// east–west (all longitudes near a pole).
fn widen(bounds: LatLonBounds, margin_rad: f64) -> LatLonBounds {
    let (a, b, c, d) = bounds;
    let (a, b) = (
        (a - margin_rad).max(-FRAC_PI_2),
        (b + margin_rad).min(FRAC_PI_2),
    );
    let edge = a.abs().max(b.abs());
    if edge >= FRAC_PI_2 - 1e-6 {
        return (a, b, -PI, PI);
    }
    let m = margin_rad / edge.cos();
    if d - c + 2.0 * m >= TAU {
        return (a, b, -PI, PI);
    }
    (a, b, c - m, d + m)
}

/// NaN (no data) → 0 after subtracting the black level.
fn finish_values(v: &mut [f32], black_level: f32) {
    for x in v.iter_mut() {
        *x = if x.is_finite() {
            (*x - black_level).max(0.0)
        } else {
            0.0
        };
    }
}

/// The level whose texel (2^k · `dlat0`) is the largest not above
/// `footprint` (0 for finer footprints).
fn level_for(footprint: f64, dlat0: f64) -> usize {
    let r = footprint / dlat0;
    if !(r >= 2.0) {
        return 0;
    }
    (r.log2().floor() as usize).min(62)
}

/// A window of one level: texel columns `[c0, c1)` (may pass the raster's
/// last column on a wrapping raster: they continue from column 0) and rows
/// `[r0, r1)` of level `level`.
#[derive(Clone, Debug, PartialEq)]
struct WindowPlan {
    level: usize,
    c0: i64,
    c1: i64,
    r0: usize,
    r1: usize,
    level_width: usize,
    wraps: bool,
    raster_width: usize,
    raster_height: usize,
}

impl WindowPlan {
    fn cols(&self) -> usize {
        (self.c1 - self.c0) as usize
    }
    fn rows(&self) -> usize {
        self.r1 - self.r0
    }
    fn texels(&self) -> usize {
        self.cols() * self.rows()
    }
    /// The level's columns in order (wrapped).
    fn columns(&self) -> impl Iterator<Item = usize> + '_ {
        (self.c0..self.c1).map(|c| c.rem_euclid(self.level_width as i64) as usize)
    }
    /// Column pieces `[a, b)` of the level, in order, each inside it.
    fn pieces(&self) -> Vec<(usize, usize)> {
        let w = self.level_width as i64;
        let mut out = Vec::new();
        let mut c = self.c0;
        while c < self.c1 {
            let start = c.rem_euclid(w);
            let len = (w - start).min(self.c1 - c);
            out.push((start as usize, (start + len) as usize));
            c += len;
        }
        out
    }
    /// Level-0 pixels `[a, b)` under level columns `[ca, cb)` (clipped).
    fn level0_cols(&self, ca: usize, cb: usize) -> (usize, usize) {
        let s = 1usize << self.level;
        (
            (ca * s).min(self.raster_width),
            (cb * s).min(self.raster_width),
        )
    }
    fn level0_rows(&self) -> (usize, usize) {
        let s = 1usize << self.level;
        (
            (self.r0 * s).min(self.raster_height),
            (self.r1 * s).min(self.raster_height),
        )
    }
    /// Which of the window's edges (north, south, west, east) are the
    /// raster's.
    fn data_edges(&self) -> [bool; 4] {
        let full = self.wraps && self.cols() >= self.level_width;
        let edge_cols = !self.wraps || full;
        [
            self.r0 == 0,
            self.r1 >= self.raster_height.div_ceil(1 << self.level),
            edge_cols && self.c0 <= 0,
            edge_cols && self.c1 >= self.level_width as i64,
        ]
    }

    /// Where the window lies (level-0 texel edges of the raster `e`).
    fn extent(&self, e: &GridExtent) -> GridExtent {
        let (y0, y1) = self.level0_rows();
        let s = (1usize << self.level) as f64;
        let cols0: f64 = self
            .pieces()
            .iter()
            .map(|&(a, b)| {
                let (x0, x1) = self.level0_cols(a, b);
                (x1 - x0) as f64
            })
            .sum();
        let full = self.wraps && self.cols() >= self.level_width;
        GridExtent {
            lon_west_rad: e.lon_west_rad + self.c0 as f64 * s * e.dlon_rad(),
            lat_north_rad: e.lat_north_rad - y0 as f64 * e.dlat_rad(),
            lon_span_rad: if full {
                e.lon_span_rad
            } else {
                cols0 * e.dlon_rad()
            },
            lat_span_rad: (y1 - y0) as f64 * e.dlat_rad(),
            width: self.cols(),
            height: self.rows(),
        }
    }
}

/// Read a planned window: linear luminance, no data NaN, row-major.
fn read_plan_with(reader: &WindowReader, p: &WindowPlan) -> Result<Vec<f32>> {
    let (y0, y1) = p.level0_rows();
    let pieces: Vec<Vec<f32>> = p
        .pieces()
        .iter()
        .map(|&(a, b)| {
            let (x0, x1) = p.level0_cols(a, b);
            read_level(reader, p.level, x0, y0, x1 - x0, y1 - y0)
        })
        .collect::<Result<_>>()?;
    if pieces.len() == 1 {
        return Ok(pieces.into_iter().next().unwrap_or_default());
    }
    let widths: Vec<usize> = p.pieces().iter().map(|&(a, b)| b - a).collect();
    let mut out = Vec::with_capacity(p.texels());
    for r in 0..p.rows() {
        for (piece, &w) in pieces.iter().zip(&widths) {
            out.extend_from_slice(&piece[r * w..(r + 1) * w]);
        }
    }
    Ok(out)
}

/// The level-0 pixels `[x, x + w) × [y, y + h)` reduced 2^level times:
/// linear luminance, no data NaN, ⌈w/2^level⌉ × ⌈h/2^level⌉ values.
/// Luminance rasters are reduced by GDAL (overviews); colour ones are read
/// at level 0 in strips, decoded, and box-averaged here.
fn read_level(
    reader: &WindowReader,
    level: usize,
    x: usize,
    y: usize,
    w: usize,
    h: usize,
) -> Result<Vec<f32>> {
    let info = reader.info();
    let f = 1usize << level;
    let (ow, oh) = (w.div_ceil(f), h.div_ceil(f));
    match info.layout {
        BandLayout::Luminance { .. } => {
            let bands = reader.read(x, y, w, h, ow, oh)?;
            decode::luminance_of_bands(&bands, info.layout, info.nodata, &info.path)
        }
        BandLayout::Srgb { .. } => {
            // Output rows per strip: ~8 M level-0 pixels a strip.
            let per_strip = ((8usize << 20) / (w * f).max(1)).max(1);
            let mut out = Vec::with_capacity(ow * oh);
            let mut orow = 0;
            while orow < oh {
                let n = per_strip.min(oh - orow);
                let (sy, ey) = (y + orow * f, (y + (orow + n) * f).min(y + h));
                let bands = reader.read(x, sy, w, ey - sy, w, ey - sy)?;
                let lum = decode::luminance_of_bands(&bands, info.layout, info.nodata, &info.path)?;
                out.extend(box_reduce(&lum, w, ey - sy, f));
                orow += n;
            }
            Ok(out)
        }
    }
}

/// The whole raster reduced 2^`level` times (the coarse level, see
/// [`read_level`]), except that a colour raster with an overview that
/// small gives that overview as it is (GDAL's averages of sRGB codes, as a
/// colour texture's own reductions are): opening a large colour COG then
/// decodes its coarse overview, not every pixel.
fn read_coarse(reader: &WindowReader, level: usize) -> Result<Vec<f32>> {
    let info = reader.info();
    let (w, h) = (info.width, info.height);
    match info.layout {
        BandLayout::Srgb { .. } if level > 0 && info.overviews >= level => {
            let f = 1usize << level;
            let bands = reader.read(0, 0, w, h, w.div_ceil(f), h.div_ceil(f))?;
            decode::luminance_of_bands(&bands, info.layout, info.nodata, &info.path)
        }
        _ => read_level(reader, level, 0, 0, w, h),
    }
}

/// Mean of the finite values of every `f`×`f` block (partial at the right
/// and bottom edges), NaN where a block has none.
fn box_reduce(v: &[f32], w: usize, h: usize, f: usize) -> Vec<f32> {
    if f == 1 {
        return v.to_vec();
    }
    let (ow, oh) = (w.div_ceil(f), h.div_ceil(f));
    let mut sum = vec![0f64; ow * oh];
    let mut n = vec![0u32; ow * oh];
    for r in 0..h {
        let orow = (r / f) * ow;
        for (c, &x) in v[r * w..(r + 1) * w].iter().enumerate() {
            if x.is_finite() {
                sum[orow + c / f] += f64::from(x);
                n[orow + c / f] += 1;
            }
        }
    }
    sum.iter()
        .zip(&n)
        .map(|(&s, &k)| {
            if k > 0 {
                (s / f64::from(k)) as f32
            } else {
                f32::NAN
            }
        })
        .collect()
}

/// Rays of a coarse grid over the camera's image (about 128 on the long
/// side): where each hits the Earth and the footprint of one output pixel
/// there; and the grid's spacing in output pixels.
fn ground_samples(camera: &Camera, earth: &EarthModel) -> Result<(Vec<GroundSample>, f64)> {
    let k = camera.intrinsics;
    k.validate()?;
    let long = k.width_px.max(k.height_px) as f64;
    let s = (long / 128.0).max(1.0);
    let (sw, sh) = (
        ((k.width_px as f64 / s).round() as u32).max(2),
        ((k.height_px as f64 / s).round() as u32).max(2),
    );
    let small = Camera {
        intrinsics: k.resized(sw, sh),
        ..*camera
    };
    let spacing = k.width_px as f64 / sw as f64;
    let map = crate::raycast::latlon_map(&small, earth, None);
    let (w, h) = (sw as usize, sh as usize);
    let at = |c: usize, r: usize| {
        let i = r * w + c;
        let (la, lo) = (map.lat_rad[i], map.lon_rad[i]);
        (!la.is_nan()).then_some((la, lo))
    };
    let dist = |a: (f64, f64), b: (f64, f64)| {
        let d = wrap_pi(b.1 - a.1);
        ((b.0 - a.0).powi(2) + (a.0.cos() * d).powi(2)).sqrt()
    };
    let mut out = Vec::new();
    for r in 0..h {
        for c in 0..w {
            let Some(p) = at(c, r) else { continue };
            let nx = if c + 1 < w { at(c + 1, r) } else { None }
                .or_else(|| if c > 0 { at(c - 1, r) } else { None });
            let ny = if r + 1 < h { at(c, r + 1) } else { None }
                .or_else(|| if r > 0 { at(c, r - 1) } else { None });
            let step = nx
                .map(|q| dist(p, q))
                .unwrap_or(0.0)
                .max(ny.map(|q| dist(p, q)).unwrap_or(0.0));
            out.push(GroundSample {
                lat: p.0,
                lon: p.1,
                footprint: step / spacing,
            });
        }
    }
    if out.is_empty() {
        return Err(Error::no_data(
            "the camera sees no Earth: there is nothing to read from the reference",
        ));
    }
    Ok((out, spacing))
}

/// The latitude of a pole inside the camera's frame, if one is.
fn pole_seen(camera: &Camera, earth: &EarthModel) -> Option<f64> {
    let (w, h) = (
        camera.intrinsics.width_px as f64,
        camera.intrinsics.height_px as f64,
    );
    [FRAC_PI_2, -FRAC_PI_2].into_iter().find(|&lat| {
        crate::raycast::ground_to_pixel(
            camera,
            earth,
            None,
            Geodetic {
                lat_rad: lat,
                lon_rad: 0.0,
                height_m: 0.0,
            },
        )
        .is_some_and(|(x, y)| (0.0..=w).contains(&x) && (0.0..=h).contains(&y))
    })
}

/// Bounds (see [`LatLonBounds`]) of the samples, widened by `margin_rad`
/// (north–south; east–west by margin / cos φ): all longitudes when a pole
/// is seen or the samples come close to one.
fn lat_lon_bounds(samples: &[GroundSample], margin_rad: f64, pole: Option<f64>) -> LatLonBounds {
    let lat_min = samples.iter().map(|s| s.lat).fold(f64::INFINITY, f64::min) - margin_rad;
    let lat_max = samples
        .iter()
        .map(|s| s.lat)
        .fold(f64::NEG_INFINITY, f64::max)
        + margin_rad;
    let edge = lat_min.abs().max(lat_max.abs());
    // The samples reach a pole, or one the frame sees lies within two
    // margins of them (the sample grid need not pass over it).
    let north = lat_max >= FRAC_PI_2 - 1e-3
        || pole.is_some_and(|p| p > 0.0 && FRAC_PI_2 - lat_max <= 2.0 * margin_rad);
    let south = lat_min <= -FRAC_PI_2 + 1e-3
        || pole.is_some_and(|p| p < 0.0 && lat_min + FRAC_PI_2 <= 2.0 * margin_rad);
    if north || south {
        let a = if south { -FRAC_PI_2 } else { lat_min };
        let b = if north { FRAC_PI_2 } else { lat_max };
        return (a, b, -PI, PI);
    }
    // The shortest arc holding every longitude: the complement of the
    // largest gap between them.
    let mut lons: Vec<f64> = samples.iter().map(|s| wrap_pi(s.lon)).collect();
    lons.sort_by(f64::total_cmp);
    let mut gap = (lons[0] + TAU - lons[lons.len() - 1], lons[0]);
    for w in lons.windows(2) {
        if w[1] - w[0] > gap.0 {
            gap = (w[1] - w[0], w[1]);
        }
    }
    let (west, arc) = (gap.1, TAU - gap.0);
    let m_lon = margin_rad / edge.cos().max(0.05);
    if arc + 2.0 * m_lon >= TAU {
        return (lat_min, lat_max, -PI, PI);
    }
    (lat_min, lat_max, west - m_lon, west + arc + m_lon)
}

/// Bounds of a frame's ground samples for messages (degrees later).
fn bounds_of(
    samples: &[GroundSample],
    camera: &Camera,
    earth: &EarthModel,
    margin: f64,
) -> LatLonBounds {
    lat_lon_bounds(samples, margin, pole_seen(camera, earth))
}

/// The lon/lat bounds (see [`LatLonBounds`]) of a north-up degree grid
/// (a rectified frame's) and its pixel size north–south, radians: what
/// [`Reference::texture_for_region`] and [`Reference::linear_window`] take.
pub fn grid_region(grid: &crate::warp::GeoGrid) -> (LatLonBounds, f64) {
    let (lon_a, lat_a) = grid.pixel_to_lonlat(0.0, 0.0);
    let (lon_b, lat_b) = grid.pixel_to_lonlat(grid.width as f64, grid.height as f64);
    (
        (
            lat_a.min(lat_b).to_radians(),
            lat_a.max(lat_b).to_radians(),
            lon_a.min(lon_b).to_radians(),
            lon_a.max(lon_b).to_radians(),
        ),
        grid.dlat_deg.abs().min(grid.dlon_deg.abs()).to_radians(),
    )
}

/// Bounds of the Earth's surface visible from `position_ecef_m` (the
/// horizon circle: every point whose zenith the camera is above), as
/// [`LatLonBounds`], widened by `margin_rad`; all longitudes when the disc
/// holds a pole. On the sphere of the position's geocentric radius —
/// within a few kilometres of the ellipsoid's horizon at the ISS.
pub fn visible_disc_bounds(
    earth: &EarthModel,
    position_ecef_m: glam::DVec3,
    margin_rad: f64,
) -> LatLonBounds {
    let g = earth.to_geodetic(position_ecef_m);
    let r = position_ecef_m.length();
    let re = (r - g.height_m).max(1.0);
    // Central angle from the sub-point to the horizon.
    let rho = (re / r).clamp(-1.0, 1.0).acos() + margin_rad;
    let (lat, lon) = (g.lat_rad, g.lon_rad);
    let (lat_min, lat_max) = (lat - rho, lat + rho);
    if lat_max >= FRAC_PI_2 || lat_min <= -FRAC_PI_2 {
        return (lat_min.max(-FRAC_PI_2), lat_max.min(FRAC_PI_2), -PI, PI);
    }
    // Largest longitude offset on a spherical cap of radius rho.
    let dlon = (rho.sin() / lat.cos()).clamp(-1.0, 1.0).asin();
    (lat_min, lat_max, lon - dlon, lon + dlon)
}

#[cfg(test)]
mod tests;
