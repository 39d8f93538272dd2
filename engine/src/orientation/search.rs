//! Coarse-to-fine search of the camera pointing (paper §2.3).
//!
//! For a candidate (yaw ψ, pitch θ, roll ρ) the scene is rendered at a
//! reduced size and scored S = SSIM(render, photo) + α·N_matches, where
//! N_matches comes from an optional caller-supplied matcher (α = 0 or no
//! matcher gives the SSIM-only search). A coarse regular grid over the
//! configured ranges is followed by a finer grid around the best coarse
//! candidate, and finally by a parabolic refinement of each angle on the
//! finest step (so the answer is not limited to the grid step).
//!
//! The search is a pure function of its inputs; [`SearchCache`] stores the
//! result with a hash of everything that produced it.

use std::path::Path;

use sha2::{Digest, Sha256};

use crate::camera::{Camera, Intrinsics, OrientationMode, Pointing};
use crate::earth::EarthModel;
use crate::orientation::ssim::{GrayF32, ssim};
use crate::render::{RenderOptions, render, srgb_encode};
use crate::texture::Texture;
use crate::{Error, Result};

/// An inclusive range of angles in degrees sampled every `step_deg`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AngleRange {
    pub min_deg: f64,
    pub max_deg: f64,
    pub step_deg: f64,
}

impl AngleRange {
    /// The sample values, min first, max included when it falls on the grid.
    pub fn values(&self) -> Result<Vec<f64>> {
        if !(self.min_deg.is_finite() && self.max_deg.is_finite() && self.min_deg <= self.max_deg) {
            return Err(Error::param(
                "angle range",
                format!("[{}, {}] is not a range", self.min_deg, self.max_deg),
            ));
        }
        if self.min_deg == self.max_deg {
            return Ok(vec![self.min_deg]);
        }
        if !(self.step_deg.is_finite() && self.step_deg > 0.0) {
            return Err(Error::param(
                "angle step",
                format!("{} is not > 0", self.step_deg),
            ));
        }
        let n = ((self.max_deg - self.min_deg) / self.step_deg + 1e-9).floor() as usize + 1;
        if n > 10_000 {
            return Err(Error::Limits {
                message: format!(
                    "{n} samples in [{}, {}] every {}°; at most 10000",
                    self.min_deg, self.max_deg, self.step_deg
                ),
            });
        }
        Ok((0..n)
            .map(|i| self.min_deg + i as f64 * self.step_deg)
            .collect())
    }
}

/// Search settings (degrees at this edge; the defaults suit a handheld
/// oblique timelapse).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SearchConfig {
    pub mode: OrientationMode,
    /// Coarse yaw grid.
    pub yaw: AngleRange,
    /// Coarse pitch grid.
    pub pitch: AngleRange,
    /// Roll values tried at every coarse candidate (a narrow range, §2.3).
    pub roll: AngleRange,
    /// Half-width of the fine window around the coarse best, yaw/pitch/roll.
    pub fine_half_window_deg: [f64; 3],
    /// Fine step, yaw/pitch/roll.
    pub fine_step_deg: [f64; 3],
    /// Weight of the match count in the score.
    pub alpha: f64,
    /// Candidates of each grid (coarse, fine) whose match count is
    /// computed, best SSIM first (matching costs ~100× an SSIM, so the
    /// others are ranked by SSIM alone; 0 = every candidate).
    pub match_top_k: usize,
    /// Long side of the renders the search compares, pixels.
    pub render_long_side: u32,
}

impl Default for SearchConfig {
    fn default() -> Self {
        SearchConfig {
            mode: OrientationMode::North,
            yaw: AngleRange {
                min_deg: -180.0,
                max_deg: 170.0,
                step_deg: 10.0,
            },
            pitch: AngleRange {
                min_deg: 0.0,
                max_deg: 70.0,
                step_deg: 5.0,
            },
            roll: AngleRange {
                min_deg: 0.0,
                max_deg: 0.0,
                step_deg: 1.0,
            },
            fine_half_window_deg: [10.0, 5.0, 6.0],
            fine_step_deg: [2.0, 1.0, 2.0],
            alpha: 0.001,
            match_top_k: 6,
            render_long_side: 320,
        }
    }
}

/// One scored pointing.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Candidate {
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub ssim: f64,
    pub matches: usize,
    pub score: f64,
}

/// The outcome of a search.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SearchResult {
    pub mode: OrientationMode,
    /// Best after the parabolic refinement.
    pub best: Candidate,
    /// Best of the coarse grid.
    pub coarse_best: Candidate,
    /// Number of renders scored.
    pub evaluations: usize,
}

impl SearchResult {
    /// The pointing found (radians inside).
    pub fn pointing(&self) -> Pointing {
        Pointing::from_degrees(
            self.best.yaw_deg,
            self.best.pitch_deg,
            self.best.roll_deg,
            self.mode,
        )
    }
}

/// What the search needs to render a candidate.
pub struct Scene<'a> {
    pub intrinsics: Intrinsics,
    pub earth: EarthModel,
    pub position_ecef_m: glam::DVec3,
    pub velocity_ecef_m_s: glam::DVec3,
    pub texture: &'a Texture,
}

/// Grey photo prepared for comparison: resized to the search size, values in [0, 1].
pub fn prepare_photo(photo: &image::GrayImage, width: u32, height: u32) -> GrayF32 {
    let small =
        image::imageops::resize(photo, width, height, image::imageops::FilterType::Triangle);
    GrayF32::from_gray8(&small)
}

/// The size (w, h) the search renders at for an image of `w0` × `h0`.
pub fn search_size(w0: u32, h0: u32, long_side: u32) -> (u32, u32) {
    let long = w0.max(h0).max(1) as f64;
    let s = (long_side as f64 / long).min(1.0);
    (
        ((w0 as f64 * s).round() as u32).max(16),
        ((h0 as f64 * s).round() as u32).max(16),
    )
}

/// Render a candidate and return it as sRGB grey in [0, 1] (the photo's scale).
pub fn render_gray(scene: &Scene<'_>, k: Intrinsics, p: &Pointing) -> Result<GrayF32> {
    let cam = Camera::place(
        k,
        &scene.earth,
        scene.position_ecef_m,
        scene.velocity_ecef_m_s,
        p,
    );
    let r = render(
        &cam,
        &scene.earth,
        scene.texture,
        None,
        &RenderOptions::default(),
    )?;
    GrayF32::new(
        r.width as usize,
        r.height as usize,
        r.luminance.iter().map(|&l| srgb_encode(l)).collect(),
    )
}

/// The coarse-to-fine search. `matches` (optional) counts feature matches
/// between a candidate render (grey, [0, 1]) and the photo; it is only called
/// when `cfg.alpha > 0`.
pub fn search(
    scene: &Scene<'_>,
    photo: &GrayF32,
    cfg: &SearchConfig,
    matches: Option<&dyn Fn(&GrayF32) -> Result<usize>>,
) -> Result<SearchResult> {
    if !(cfg.alpha.is_finite() && cfg.alpha >= 0.0) {
        return Err(Error::param("alpha", format!("{} is not ≥ 0", cfg.alpha)));
    }
    let k = scene
        .intrinsics
        .resized(photo.width as u32, photo.height as u32);
    k.validate()?;
    let mut evaluations = 0usize;
    let use_matches = matches.is_some() && cfg.alpha > 0.0;
    // SSIM of a candidate; its image is kept for a later match count.
    let mut ssim_of = |y: f64, p: f64, r: f64| -> Result<(Candidate, GrayF32)> {
        evaluations += 1;
        let pt = Pointing::from_degrees(y, p, r, cfg.mode);
        let img = render_gray(scene, k, &pt)?;
        let s = ssim(&img.view(), &photo.view(), 1.0)?;
        Ok((
            Candidate {
                yaw_deg: y,
                pitch_deg: p,
                roll_deg: r,
                ssim: s,
                matches: 0,
                score: s,
            },
            img,
        ))
    };
    // Score a grid: SSIM everywhere, then S = SSIM + α·N for the best
    // `match_top_k` by SSIM (re-rendered for matching rather than keeping
    // every image). Returns the best by S.
    let score_grid = |points: &[(f64, f64, f64)],
                      ssim_of: &mut dyn FnMut(f64, f64, f64) -> Result<(Candidate, GrayF32)>|
     -> Result<Option<Candidate>> {
        let mut scored = Vec::with_capacity(points.len());
        for &(y, p, r) in points {
            scored.push(ssim_of(y, p, r)?.0);
        }
        scored.sort_by(|a, b| b.ssim.total_cmp(&a.ssim));
        if let (true, Some(f)) = (use_matches, matches) {
            let n = if cfg.match_top_k == 0 {
                scored.len()
            } else {
                cfg.match_top_k.min(scored.len())
            };
            for c in scored.iter_mut().take(n) {
                let pt = Pointing::from_degrees(c.yaw_deg, c.pitch_deg, c.roll_deg, cfg.mode);
                let img = render_gray(scene, k, &pt)?;
                c.matches = f(&img)?;
                c.score = c.ssim + cfg.alpha * c.matches as f64;
            }
        }
        Ok(scored
            .into_iter()
            .max_by(|a, b| a.score.total_cmp(&b.score)))
    };

    // Coarse grid.
    let mut coarse = Vec::new();
    for &y in &cfg.yaw.values()? {
        for &p in &cfg.pitch.values()? {
            for &r in &cfg.roll.values()? {
                coarse.push((y, p, r));
            }
        }
    }
    let coarse_best = score_grid(&coarse, &mut ssim_of)?
        .ok_or_else(|| Error::no_data("the coarse grid is empty"))?;

    // Fine grid around the coarse best.
    let around = |centre: f64, i: usize| AngleRange {
        min_deg: centre - cfg.fine_half_window_deg[i],
        max_deg: centre + cfg.fine_half_window_deg[i],
        step_deg: cfg.fine_step_deg[i],
    };
    let roll_fixed = cfg.roll.min_deg == cfg.roll.max_deg;
    let rolls = if roll_fixed {
        vec![coarse_best.roll_deg]
    } else {
        around(coarse_best.roll_deg, 2).values()?
    };
    let mut fine = Vec::new();
    for &y in &around(coarse_best.yaw_deg, 0).values()? {
        for &p in &around(coarse_best.pitch_deg, 1).values()? {
            for &r in &rolls {
                fine.push((y, p, r));
            }
        }
    }
    let mut best = coarse_best;
    if let Some(c) = score_grid(&fine, &mut ssim_of)? {
        if c.score > best.score {
            best = c;
        }
    }
    // The parabolic steps compare neighbours at the best candidate's match
    // count (counting matches at every half step would cost ~100 SSIMs each;
    // N is piecewise constant at that scale anyway).
    let n_best = best.matches;
    let mut score = |y: f64, p: f64, r: f64| -> Result<Candidate> {
        let (mut c, _) = ssim_of(y, p, r)?;
        c.matches = n_best;
        c.score = c.ssim
            + if use_matches {
                cfg.alpha * n_best as f64
            } else {
                0.0
            };
        Ok(c)
    };

    // Parabolic refinement along each axis on the fine step, twice round.
    let axes = if roll_fixed { 2 } else { 3 };
    for _ in 0..2 {
        for axis in 0..axes {
            let h = cfg.fine_step_deg[axis] / 2.0;
            let at = |c: &Candidate, d: f64| -> (f64, f64, f64) {
                let mut v = [c.yaw_deg, c.pitch_deg, c.roll_deg];
                v[axis] += d;
                (v[0], v[1], v[2])
            };
            let (y0, p0, r0) = at(&best, -h);
            let (y1, p1, r1) = at(&best, h);
            let lo = score(y0, p0, r0)?;
            let hi = score(y1, p1, r1)?;
            let denom = lo.score - 2.0 * best.score + hi.score;
            if denom < 0.0 {
                let d = (0.5 * h * (lo.score - hi.score) / denom).clamp(-h, h);
                let (y, p, r) = at(&best, d);
                let c = score(y, p, r)?;
                if c.score > best.score {
                    best = c;
                }
            }
            for c in [lo, hi] {
                if c.score > best.score {
                    best = c;
                }
            }
        }
    }
    Ok(SearchResult {
        mode: cfg.mode,
        best,
        coarse_best,
        evaluations,
    })
}

/// A cached search result with the hash of its inputs.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SearchCache {
    pub inputs_sha256: String,
    pub result: SearchResult,
}

/// SHA-256 over everything a search depends on: the photo's bytes, the
/// scene (intrinsics, ISS state, Earth model), the texture's identity and the
/// configuration.
pub fn inputs_hash(
    photo_bytes: &[u8],
    scene: &Scene<'_>,
    texture_id: &str,
    cfg: &SearchConfig,
) -> String {
    let mut h = Sha256::new();
    h.update(photo_bytes);
    h.update(serde_json::to_vec(&scene.intrinsics).unwrap_or_default());
    h.update(serde_json::to_vec(&scene.earth).unwrap_or_default());
    for v in [scene.position_ecef_m, scene.velocity_ecef_m_s] {
        for c in v.to_array() {
            h.update(c.to_le_bytes());
        }
    }
    h.update(texture_id.as_bytes());
    h.update(serde_json::to_vec(cfg).unwrap_or_default());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// The cached result at `path` when its hash is `hash`; `None` when the file
/// is missing, unreadable or was made from other inputs.
pub fn load_cache(path: &Path, hash: &str) -> Option<SearchResult> {
    let text = std::fs::read_to_string(path).ok()?;
    let c: SearchCache = serde_json::from_str(&text).ok()?;
    (c.inputs_sha256 == hash).then_some(c.result)
}

/// Write the cache atomically.
pub fn save_cache(path: &Path, hash: &str, result: &SearchResult) -> Result<()> {
    let c = SearchCache {
        inputs_sha256: hash.to_string(),
        result: result.clone(),
    };
    let text = serde_json::to_string_pretty(&c)
        .map_err(|e| Error::param("orientation cache", e.to_string()))?;
    crate::io::write_bytes_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::earth::{Enu, Geodetic};

    fn texture() -> Texture {
        Texture::load(&crate::testing::repo_data(
            "textures/BlackMarble_VIIRS_4096x2048.jpg",
        ))
        .unwrap()
    }

    fn scene(tex: &Texture) -> Scene<'_> {
        // 410 km over the western Mediterranean (ISS053-E-13244's sub-point), moving north-east.
        let earth = EarthModel::Wgs84;
        let g = Geodetic::from_degrees(38.77, 6.59, 410_000.0);
        let enu = Enu::at(g.lat_rad, g.lon_rad);
        Scene {
            intrinsics: Intrinsics {
                width_px: 640,
                height_px: 426,
                focal_m: 0.024,
                sensor_width_m: 0.036,
                sensor_height_m: 0.0239,
                k1: 0.0,
            },
            earth,
            position_ecef_m: earth.to_ecef(g),
            velocity_ecef_m_s: (enu.north + enu.east) * 5000.0,
            texture: tex,
        }
    }

    #[test]
    fn angle_ranges() {
        let r = AngleRange {
            min_deg: -10.0,
            max_deg: 10.0,
            step_deg: 5.0,
        };
        assert_eq!(r.values().unwrap(), vec![-10.0, -5.0, 0.0, 5.0, 10.0]);
        assert_eq!(
            AngleRange {
                min_deg: 3.0,
                max_deg: 3.0,
                step_deg: 0.0
            }
            .values()
            .unwrap(),
            vec![3.0]
        );
        assert!(
            AngleRange {
                min_deg: 1.0,
                max_deg: 0.0,
                step_deg: 1.0
            }
            .values()
            .is_err()
        );
        assert!(
            AngleRange {
                min_deg: 0.0,
                max_deg: 1.0,
                step_deg: 0.0
            }
            .values()
            .is_err()
        );
        assert!(
            AngleRange {
                min_deg: 0.0,
                max_deg: 1e6,
                step_deg: 1e-3
            }
            .values()
            .is_err()
        );
    }

    #[test]
    fn recovers_a_known_pointing_from_a_degraded_render() {
        let tex = texture();
        let sc = scene(&tex);
        let (w, h) = search_size(640, 426, 240);
        let k = sc.intrinsics.resized(w, h);
        let truth = Pointing::from_degrees(12.37, 43.62, 0.0, OrientationMode::North);
        // The "photo": the true render, blurred, gamma-changed and noised.
        let clean = render_gray(&sc, k, &truth).unwrap();
        let mut img = image::GrayImage::from_fn(w, h, |x, y| {
            image::Luma([(clean.data[(y * w + x) as usize].powf(0.8) * 255.0) as u8])
        });
        img = image::imageops::blur(&img, 1.0);
        let mut state = 12345u64;
        for p in img.pixels_mut() {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let n = ((state >> 33) % 13) as i32 - 6;
            p.0[0] = (p.0[0] as i32 + n).clamp(0, 255) as u8;
        }
        let photo = GrayF32::from_gray8(&img);
        let cfg = SearchConfig {
            yaw: AngleRange {
                min_deg: -10.0,
                max_deg: 30.0,
                step_deg: 10.0,
            },
            pitch: AngleRange {
                min_deg: 30.0,
                max_deg: 60.0,
                step_deg: 10.0,
            },
            fine_half_window_deg: [6.0, 6.0, 0.0],
            fine_step_deg: [1.0, 1.0, 1.0],
            render_long_side: 240,
            ..SearchConfig::default()
        };
        let r = search(&sc, &photo, &cfg, None).unwrap();
        // Off the grid in both angles: the parabolic step must find it.
        assert!((r.best.yaw_deg - 12.37).abs() < 0.1, "{:?}", r.best);
        assert!((r.best.pitch_deg - 43.62).abs() < 0.1, "{:?}", r.best);
        assert!(r.best.score >= r.coarse_best.score);
    }

    #[test]
    fn match_counts_only_for_the_top_k_and_they_can_change_the_winner() {
        let tex = texture();
        let sc = scene(&tex);
        let (w, h) = search_size(640, 426, 160);
        let k = sc.intrinsics.resized(w, h);
        let truth = Pointing::from_degrees(10.0, 40.0, 0.0, OrientationMode::North);
        let photo = render_gray(&sc, k, &truth).unwrap();
        let cfg = SearchConfig {
            yaw: AngleRange {
                min_deg: -20.0,
                max_deg: 40.0,
                step_deg: 10.0,
            },
            pitch: AngleRange {
                min_deg: 30.0,
                max_deg: 50.0,
                step_deg: 10.0,
            },
            fine_half_window_deg: [2.0, 2.0, 0.0],
            fine_step_deg: [2.0, 2.0, 1.0],
            render_long_side: 160,
            alpha: 0.01,
            match_top_k: 3,
            ..SearchConfig::default()
        };
        // A "matcher" that finds many matches only in renders much darker
        // than the photo's: it must be consulted 3 + 3 times, and a large
        // enough α lets it overrule SSIM.
        let calls = std::cell::Cell::new(0usize);
        let mean =
            |g: &GrayF32| g.data.iter().map(|&v| v as f64).sum::<f64>() / g.data.len() as f64;
        let m_photo = mean(&photo);
        let counter = |g: &GrayF32| -> Result<usize> {
            calls.set(calls.get() + 1);
            Ok(if mean(g) < 0.9 * m_photo { 1000 } else { 10 })
        };
        let r = search(&sc, &photo, &cfg, Some(&counter)).unwrap();
        assert_eq!(calls.get(), 6);
        assert_eq!(
            r.best.score,
            r.best.ssim + cfg.alpha * r.best.matches as f64
        );
        assert!(r.best.matches > 0);
        let ssim_only = search(
            &sc,
            &photo,
            &SearchConfig {
                alpha: 0.0,
                ..cfg.clone()
            },
            Some(&counter),
        )
        .unwrap();
        assert_eq!(calls.get(), 6, "α = 0 never matches");
        assert!(
            (ssim_only.best.yaw_deg - 10.0).abs() < 1.0,
            "{:?}",
            ssim_only.best
        );
        if r.best.matches == 1000 {
            assert_ne!(
                (r.best.yaw_deg, r.best.pitch_deg),
                (ssim_only.best.yaw_deg, ssim_only.best.pitch_deg)
            );
        }
    }

    #[test]
    fn cache_round_trip_and_hash_sensitivity() {
        let tex = texture();
        let sc = scene(&tex);
        let cfg = SearchConfig::default();
        let h1 = inputs_hash(b"photo", &sc, "tex", &cfg);
        let h2 = inputs_hash(b"photo2", &sc, "tex", &cfg);
        let cfg2 = SearchConfig {
            alpha: 0.5,
            ..cfg.clone()
        };
        assert_ne!(h1, h2);
        assert_ne!(h1, inputs_hash(b"photo", &sc, "tex", &cfg2));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("orientation.json");
        let c = Candidate {
            yaw_deg: 1.0,
            pitch_deg: 2.0,
            roll_deg: 3.0,
            ssim: 0.5,
            matches: 7,
            score: 0.507,
        };
        let res = SearchResult {
            mode: OrientationMode::Forward,
            best: c,
            coarse_best: c,
            evaluations: 9,
        };
        save_cache(&p, &h1, &res).unwrap();
        assert_eq!(load_cache(&p, &h1), Some(res));
        assert_eq!(load_cache(&p, &h2), None);
        std::fs::write(&p, b"{ not json").unwrap();
        assert_eq!(load_cache(&p, &h1), None);
    }
}
