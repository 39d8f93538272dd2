//! Filters across a timelapse (DESIGN §3): per track, low-order polynomials
//! of latitude and longitude against time with sigma rejection on the
//! haversine residuals (km) and optional imputation of short gaps; per
//! frame, a spatial filter that drops GCPs with too few neighbours within a
//! radius (km).

use std::collections::HashMap;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::grid::{Rejection, TrackedGcp};
use crate::earth::{SPHERE_RADIUS_M, haversine_m};
use crate::warp::Gcp;
use crate::{Error, Result};

/// The temporal filter of each track.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TemporalConfig {
    /// Degree of the polynomials lat(t), lon(t) (0–3).
    pub degree: usize,
    /// A point is rejected when its residual exceeds `sigma · σ`, σ being
    /// the robust scale of the kept points' residual lengths, median /
    /// √(2 ln 2) (the Rayleigh scale of 2-D Gaussian errors). A median,
    /// not the RMS: with the RMS a single outlier of a short track inflates
    /// σ enough to hide itself (its z-score cannot exceed (n−1)/√n, 3.0 for
    /// n = 11).
    pub sigma: f64,
    /// Residuals below this are never rejected, km.
    pub min_reject_km: f64,
    /// Most rejection rounds per track.
    pub max_iterations: usize,
    /// Tracks with fewer enabled points than `degree + 2 + min_extra_points`
    /// are left alone (too short to tell an outlier).
    pub min_extra_points: usize,
    /// Fill short gaps of a track from its fit.
    pub impute: bool,
    /// Longest gap that is filled: the time between the kept observations
    /// on either side of it, seconds. Only gaps inside a track's time span
    /// are filled (no extrapolation).
    pub max_gap_s: f64,
}

impl Default for TemporalConfig {
    fn default() -> Self {
        TemporalConfig {
            degree: 2,
            sigma: 3.0,
            min_reject_km: 0.5,
            max_iterations: 5,
            min_extra_points: 1,
            impute: false,
            max_gap_s: 10.0,
        }
    }
}

/// The spatial neighbour filter of each frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpatialConfig {
    /// Neighbourhood radius, km (great circle).
    pub radius_km: f64,
    /// GCPs with fewer other enabled GCPs within the radius are disabled.
    pub min_neighbours: usize,
}

impl Default for SpatialConfig {
    fn default() -> Self {
        SpatialConfig {
            radius_km: 100.0,
            min_neighbours: 1,
        }
    }
}

/// What the temporal filter did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TemporalStats {
    pub tracks: usize,
    /// Tracks too short to be judged.
    pub short_tracks: usize,
    pub rejected: usize,
    pub imputed: usize,
}

/// Least-squares polynomial of `degree` through (t, y); `t` should be
/// normalised. Returns coefficients of 1, t, t², …
fn polyfit(t: &[f64], y: &[f64], degree: usize) -> Option<Vec<f64>> {
    let a = DMatrix::from_fn(t.len(), degree + 1, |i, j| t[i].powi(j as i32));
    let b = DMatrix::from_column_slice(y.len(), 1, y);
    let svd = a.svd(true, true);
    let smax = svd.singular_values.max();
    if !(svd.singular_values.min() > 1e-10 * smax) {
        return None;
    }
    svd.solve(&b, 0.0).ok().map(|x| x.iter().copied().collect())
}

fn polyval(c: &[f64], t: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, v| acc * t + v)
}

/// `lon` shifted by whole turns to within ±180° of `reference`, degrees.
pub fn unwrap_lon_deg(lon: f64, reference: f64) -> f64 {
    lon - 360.0 * ((lon - reference) / 360.0).round()
}

fn haversine_km(a: (f64, f64), b: (f64, f64)) -> f64 {
    // (lat, lon) degrees
    haversine_m(
        a.0.to_radians(),
        a.1.to_radians(),
        b.0.to_radians(),
        b.1.to_radians(),
    ) / 1000.0
}

/// The temporal filter over a timelapse: `frames[k]` are the GCPs of the
/// frame taken `times_s[k]` seconds after any fixed epoch (strictly
/// increasing; a frame that failed is simply absent). Disables
/// outliers (reason [`Rejection::TemporalOutlier`]) and, with
/// `cfg.impute`, fills short gaps: a track's temporal outlier is moved to
/// its fitted position and re-enabled, a track absent from a frame gets a
/// new GCP there; both are flagged `imputed`. Only enabled, non-imputed
/// GCPs are judged and fitted; GCPs disabled for another reason are left
/// alone.
pub fn temporal_filter(
    times_s: &[f64],
    frames: &mut [Vec<TrackedGcp>],
    cfg: &TemporalConfig,
) -> Result<TemporalStats> {
    if times_s.len() != frames.len() {
        return Err(Error::param(
            "timelapse",
            format!("{} times for {} frames", times_s.len(), frames.len()),
        ));
    }
    if let Some(i) = times_s.iter().position(|t| !t.is_finite()) {
        return Err(Error::param(
            "timelapse",
            format!("frame {i} has a non-finite time"),
        ));
    }
    // Gaps are found between neighbouring frames, so the order matters.
    if let Some(i) = (1..times_s.len()).find(|&i| !(times_s[i] > times_s[i - 1])) {
        return Err(Error::param(
            "timelapse",
            format!(
                "frames must be in strictly increasing time order; frame {i} ({} s) follows frame {} ({} s)",
                times_s[i],
                i - 1,
                times_s[i - 1]
            ),
        ));
    }
    if cfg.degree > 3 || !(cfg.sigma > 0.0) || !(cfg.min_reject_km >= 0.0) {
        return Err(Error::param(
            "temporal filter",
            format!(
                "need degree ≤ 3, sigma > 0, min_reject_km ≥ 0; got {}, {}, {}",
                cfg.degree, cfg.sigma, cfg.min_reject_km
            ),
        ));
    }
    let t_mean = times_s.iter().sum::<f64>() / times_s.len().max(1) as f64;
    let t_scale = times_s
        .iter()
        .map(|t| (t - t_mean).abs())
        .fold(0.0f64, f64::max)
        .max(1e-9);
    let tn = |k: usize| (times_s[k] - t_mean) / t_scale;
    // Track id → (frame, index in frame) of every entry, in frame order.
    let mut tracks: HashMap<(u32, u32), Vec<(usize, usize)>> = HashMap::new();
    for (k, frame) in frames.iter().enumerate() {
        for (i, g) in frame.iter().enumerate() {
            tracks.entry(g.track).or_default().push((k, i));
        }
    }
    let mut ids: Vec<(u32, u32)> = tracks.keys().copied().collect();
    ids.sort_unstable();
    let mut stats = TemporalStats {
        tracks: ids.len(),
        ..TemporalStats::default()
    };
    let min_len = cfg.degree + 2 + cfg.min_extra_points;
    for id in ids {
        let entries = &tracks[&id];
        let obs: Vec<(usize, usize)> = entries
            .iter()
            .copied()
            .filter(|&(k, i)| frames[k][i].enabled && !frames[k][i].imputed)
            .collect();
        if obs.len() < min_len {
            stats.short_tracks += 1;
            continue;
        }
        let lon_ref = frames[obs[0].0][obs[0].1].gcp.lon_deg;
        let t: Vec<f64> = obs.iter().map(|&(k, _)| tn(k)).collect();
        let lat: Vec<f64> = obs.iter().map(|&(k, i)| frames[k][i].gcp.lat_deg).collect();
        let lon: Vec<f64> = obs
            .iter()
            .map(|&(k, i)| unwrap_lon_deg(frames[k][i].gcp.lon_deg, lon_ref))
            .collect();
        let mut kept = vec![true; obs.len()];
        let mut fit = None;
        for _ in 0..cfg.max_iterations.max(1) {
            let sel = |v: &[f64]| -> Vec<f64> {
                v.iter()
                    .zip(&kept)
                    .filter(|(_, k)| **k)
                    .map(|(x, _)| *x)
                    .collect()
            };
            let (ts, las, los) = (sel(&t), sel(&lat), sel(&lon));
            let (Some(cla), Some(clo)) = (
                polyfit(&ts, &las, cfg.degree),
                polyfit(&ts, &los, cfg.degree),
            ) else {
                break;
            };
            let resid: Vec<f64> = (0..obs.len())
                .map(|j| haversine_km((lat[j], lon[j]), (polyval(&cla, t[j]), polyval(&clo, t[j]))))
                .collect();
            fit = Some((cla, clo));
            let mut kr: Vec<f64> = resid
                .iter()
                .zip(&kept)
                .filter(|(_, k)| **k)
                .map(|(r, _)| *r)
                .collect();
            kr.sort_by(f64::total_cmp);
            let sigma = kr[kr.len() / 2] / (2.0 * std::f64::consts::LN_2).sqrt();
            let thr = (cfg.sigma * sigma).max(cfg.min_reject_km);
            let next: Vec<bool> = resid.iter().map(|&r| r <= thr).collect();
            if next == kept || next.iter().filter(|k| **k).count() < min_len {
                break;
            }
            kept = next;
        }
        let Some((cla, clo)) = fit else {
            stats.short_tracks += 1;
            continue;
        };
        for (j, &(k, i)) in obs.iter().enumerate() {
            if !kept[j] {
                let g = &mut frames[k][i];
                g.enabled = false;
                g.reason = Some(Rejection::TemporalOutlier);
                stats.rejected += 1;
            }
        }
        if !cfg.impute {
            continue;
        }
        let kept_frames: Vec<usize> = obs
            .iter()
            .zip(&kept)
            .filter(|(_, k)| **k)
            .map(|(o, _)| o.0)
            .collect();
        let pixel = frames[obs[0].0][obs[0].1].gcp;
        for w in kept_frames.windows(2) {
            let (a, b) = (w[0], w[1]);
            if b <= a + 1 || times_s[b] - times_s[a] > cfg.max_gap_s {
                continue;
            }
            for k in a + 1..b {
                let lat_k = polyval(&cla, tn(k));
                let lon_k = crate::earth::wrap_pi(polyval(&clo, tn(k)).to_radians()).to_degrees();
                let existing = entries.iter().find(|&&(kk, _)| kk == k).map(|&(_, i)| i);
                match existing {
                    Some(i) => {
                        let g = &mut frames[k][i];
                        if g.reason != Some(Rejection::TemporalOutlier) {
                            continue;
                        }
                        g.gcp.lat_deg = lat_k;
                        g.gcp.lon_deg = lon_k;
                        g.enabled = true;
                        g.reason = None;
                        g.imputed = true;
                    }
                    None => frames[k].push(TrackedGcp {
                        track: id,
                        gcp: Gcp {
                            lat_deg: lat_k,
                            lon_deg: lon_k,
                            ..pixel
                        },
                        enabled: true,
                        reason: None,
                        imputed: true,
                    }),
                }
                stats.imputed += 1;
            }
        }
    }
    Ok(stats)
}

/// Disables (reason [`Rejection::Isolated`]) the enabled GCPs of one frame
/// that have fewer than `cfg.min_neighbours` other enabled GCPs within
/// `cfg.radius_km` (great circle). One pass: neighbours are counted among
/// the GCPs enabled on entry. Points are hashed into cubes of the radius in
/// Earth-centred coordinates (a chord is never longer than its arc, so all
/// neighbours lie in the 27 surrounding cubes): O(n) for a spread-out frame.
/// Returns how many were disabled.
pub fn spatial_filter(gcps: &mut [TrackedGcp], cfg: &SpatialConfig) -> Result<usize> {
    if !(cfg.radius_km.is_finite() && cfg.radius_km > 0.0) {
        return Err(Error::param(
            "spatial_filter.radius_km",
            format!("{} is not > 0", cfg.radius_km),
        ));
    }
    let r_km = SPHERE_RADIUS_M / 1000.0;
    let idx: Vec<usize> = (0..gcps.len()).filter(|&i| gcps[i].enabled).collect();
    let xyz: Vec<[f64; 3]> = idx
        .iter()
        .map(|&i| {
            let (la, lo) = (
                gcps[i].gcp.lat_deg.to_radians(),
                gcps[i].gcp.lon_deg.to_radians(),
            );
            [
                r_km * la.cos() * lo.cos(),
                r_km * la.cos() * lo.sin(),
                r_km * la.sin(),
            ]
        })
        .collect();
    let cell = |p: &[f64; 3]| {
        let c = |v: f64| (v / cfg.radius_km).floor() as i64;
        (c(p[0]), c(p[1]), c(p[2]))
    };
    let mut hash: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
    for (j, p) in xyz.iter().enumerate() {
        hash.entry(cell(p)).or_default().push(j);
    }
    let isolated: Vec<usize> = (0..idx.len())
        .filter(|&j| {
            let (cx, cy, cz) = cell(&xyz[j]);
            let gj = (gcps[idx[j]].gcp.lat_deg, gcps[idx[j]].gcp.lon_deg);
            let mut count = 0;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let Some(v) = hash.get(&(cx + dx, cy + dy, cz + dz)) else {
                            continue;
                        };
                        for &o in v {
                            if o == j || count >= cfg.min_neighbours {
                                continue;
                            }
                            let go = (gcps[idx[o]].gcp.lat_deg, gcps[idx[o]].gcp.lon_deg);
                            if haversine_km(gj, go) <= cfg.radius_km {
                                count += 1;
                            }
                        }
                    }
                }
            }
            count < cfg.min_neighbours
        })
        .collect();
    for &j in &isolated {
        gcps[idx[j]].enabled = false;
        gcps[idx[j]].reason = Some(Rejection::Isolated);
    }
    Ok(isolated.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gcp(track: (u32, u32), lat: f64, lon: f64) -> TrackedGcp {
        TrackedGcp {
            track,
            gcp: Gcp {
                pixel: f64::from(track.0) * 10.0 + 0.5,
                line: f64::from(track.1) * 10.0 + 0.5,
                lon_deg: lon,
                lat_deg: lat,
            },
            enabled: true,
            reason: None,
            imputed: false,
        }
    }

    /// Ground track of grid point `c` at time t: moves ~7 km/s, curving.
    fn truth(c: u32, t: f64) -> (f64, f64) {
        let lat = 40.0 + 0.05 * f64::from(c) + 0.06 * t - 1e-4 * t * t;
        let lon = 179.5 + 0.03 * f64::from(c) + 0.04 * t; // crosses the antimeridian
        (lat, crate::earth::wrap_pi(lon.to_radians()).to_degrees())
    }

    #[test]
    fn temporal_filter_rejects_outliers_and_fills_gaps() {
        let times: Vec<f64> = (0..30).map(|k| 2.0 * k as f64).collect();
        let noise = crate::testing::uniform_f64(30 * 5 * 2, 3);
        let mut frames: Vec<Vec<TrackedGcp>> = times
            .iter()
            .enumerate()
            .map(|(k, &t)| {
                (0..5u32)
                    .filter(|&c| !(c == 2 && (k == 10 || k == 11))) // a 3-frame gap...
                    .filter(|&c| !(c == 2 && k == 12))
                    .filter(|&c| !(c == 3 && (5..25).contains(&k))) // ...and a long one
                    .map(|c| {
                        let (la, lo) = truth(c, t);
                        // ~±50 m of noise
                        let n = 2 * (k * 5 + c as usize);
                        gcp(
                            (c, 0),
                            la + 9e-4 * (noise[n] - 0.5),
                            lo + 9e-4 * (noise[n + 1] - 0.5),
                        )
                    })
                    .collect()
            })
            .collect();
        // Outliers 20 km off in track 1 (frames 7 and 20) and track 4 (frame 0).
        frames[7][1].gcp.lat_deg += 0.18;
        frames[20][1].gcp.lon_deg -= 0.25;
        frames[0][4].gcp.lat_deg -= 0.2;
        let cfg = TemporalConfig {
            impute: true,
            max_gap_s: 8.0,
            ..TemporalConfig::default()
        };
        let stats = temporal_filter(&times, &mut frames, &cfg).unwrap();
        assert_eq!(stats.tracks, 5);
        assert_eq!(stats.rejected, 3, "{stats:?}");
        let find = |k: usize, c: u32| frames[k].iter().find(|g| g.track == (c, 0)).copied();
        for (k, c) in [(7, 1), (20, 1)] {
            // Interior outliers are re-enabled at their fitted position.
            let g = find(k, c).unwrap();
            assert!(g.enabled && g.imputed && g.reason.is_none());
            let (la, lo) = truth(c, times[k]);
            assert!(haversine_km((g.gcp.lat_deg, g.gcp.lon_deg), (la, lo)) < 0.1);
        }
        // The first frame has no observation before it: not imputed.
        let g = find(0, 4).unwrap();
        assert!(!g.enabled && g.reason == Some(Rejection::TemporalOutlier));
        // The 3-frame gap (8 s between kept observations) is filled, the
        // 20-frame gap (42 s) is not.
        for k in 10..13 {
            let g = find(k, 2).unwrap();
            assert!(g.imputed && g.enabled);
            let (la, lo) = truth(2, times[k]);
            assert!(haversine_km((g.gcp.lat_deg, g.gcp.lon_deg), (la, lo)) < 0.1);
            assert_eq!((g.gcp.pixel, g.gcp.line), (20.5, 0.5));
        }
        assert!(find(15, 3).is_none());
        let mut two = vec![Vec::new(), Vec::new()];
        assert!(temporal_filter(&[1.0, 1.0], &mut two, &cfg).is_err());
        assert_eq!(stats.imputed, 2 + 3);
        // Nothing else was touched.
        let enabled: usize = frames
            .iter()
            .map(|f| f.iter().filter(|g| g.enabled).count())
            .sum();
        // 150 slots − 23 missing + 3 imputed − 1 rejected at the start.
        assert_eq!(enabled, 30 * 5 - 23 + 3 - 1);
    }

    #[test]
    fn spatial_filter_drops_isolated_points() {
        // A 20×20 cluster 5 km apart, two strays 300 km away, one of them
        // with a companion 50 km off.
        let mut g = Vec::new();
        for i in 0..20u32 {
            for j in 0..20u32 {
                g.push(gcp(
                    (i, j),
                    10.0 + 0.045 * f64::from(i),
                    20.0 + 0.045 * f64::from(j),
                ));
            }
        }
        g.push(gcp((100, 0), 13.0, 20.0));
        g.push(gcp((101, 0), 10.0, 23.5));
        g.push(gcp((102, 0), 10.45, 23.5));
        let cfg = SpatialConfig {
            radius_km: 60.0,
            min_neighbours: 1,
        };
        assert_eq!(spatial_filter(&mut g, &cfg).unwrap(), 1);
        assert!(!g[400].enabled && g[400].reason == Some(Rejection::Isolated));
        assert!(g[401].enabled && g[402].enabled);
        let cfg2 = SpatialConfig {
            radius_km: 60.0,
            min_neighbours: 2,
        };
        assert_eq!(spatial_filter(&mut g, &cfg2).unwrap(), 2);
        assert_eq!(g.iter().filter(|x| x.enabled).count(), 400);
        // Same answer as the O(n²) definition on a random cloud.
        let r = crate::testing::uniform_f64(2000, 4);
        let mut cloud: Vec<_> = (0..1000u32)
            .map(|i| {
                gcp(
                    (i, 0),
                    50.0 + 3.0 * r[2 * i as usize],
                    -3.0 + 5.0 * r[2 * i as usize + 1],
                )
            })
            .collect();
        let cfg3 = SpatialConfig {
            radius_km: 12.0,
            min_neighbours: 3,
        };
        let brute: Vec<bool> = (0..cloud.len())
            .map(|i| {
                let a = (cloud[i].gcp.lat_deg, cloud[i].gcp.lon_deg);
                (0..cloud.len())
                    .filter(|&j| j != i)
                    .filter(|&j| {
                        haversine_km(a, (cloud[j].gcp.lat_deg, cloud[j].gcp.lon_deg)) <= 12.0
                    })
                    .count()
                    >= 3
            })
            .collect();
        let n = spatial_filter(&mut cloud, &cfg3).unwrap();
        assert!(n > 10 && n < 990, "{n} isolated");
        for (c, b) in cloud.iter().zip(&brute) {
            assert_eq!(c.enabled, *b);
        }
    }
}
