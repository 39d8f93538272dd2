//! Refinement of candidate rotations at the fine working resolution: a
//! pattern search of the NCC between the photo's signal and the sky map's
//! over small rotations about the camera axes, then ranking.

use glam::DMat3;
use rayon::prelude::*;

use super::photo::WorkImage;
use super::sky::SkyMap;
use super::{Source, orthonormalise, rotation_angle_rad};

/// A candidate rotation with its score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    pub rot_cam_to_ecef: DMat3,
    pub ncc: f64,
    pub source: Source,
}

/// NCC of the photo's signal and the map's over the photo's mask, for the
/// camera rotation `r`. Pixels whose ray leaves the map count with the
/// map's value 0 (space). A map without contrast under the photo scores 0.
pub fn ncc(photo: &WorkImage, sky: &SkyMap, r: &DMat3) -> f64 {
    let (mut n, mut sp, mut ss, mut spp, mut sss, mut sps) = (0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0);
    for ((ray, &p), &m) in photo.rays_cam.iter().zip(&photo.signal).zip(&photo.mask) {
        if !m {
            continue;
        }
        let s = sky.signal_at(*r * *ray) as f64;
        let p = p as f64;
        n += 1.0;
        sp += p;
        ss += s;
        spp += p * p;
        sss += s * s;
        sps += p * s;
    }
    if n < 16.0 {
        return 0.0;
    }
    let vp = spp - sp * sp / n;
    let vs = sss - ss * ss / n;
    if !(vp > 1e-12 && vs > 1e-12 * n) {
        return 0.0;
    }
    (sps - sp * ss / n) / (vp * vs).sqrt()
}

/// Pattern search of [`ncc`] from `start`: rotations about the camera's
/// x, y and z axes by ±step, starting at 2 working pixels and halving to a
/// quarter pixel.
pub fn polish(photo: &WorkImage, sky: &SkyMap, start: &Candidate, pixel_rad: f64) -> Candidate {
    let mut r = start.rot_cam_to_ecef;
    let mut best = ncc(photo, sky, &r);
    let mut step = 2.0 * pixel_rad;
    let axes = [glam::DVec3::X, glam::DVec3::Y, glam::DVec3::Z];
    let mut evals = 0;
    while step >= 0.25 * pixel_rad && evals < 200 {
        let mut improved = None;
        for axis in axes {
            // The roll axis (z) moves pixels less near the centre: a larger step.
            let st = if axis == glam::DVec3::Z {
                step * 2.0
            } else {
                step
            };
            for sign in [-1.0, 1.0] {
                let trial = orthonormalise(r * DMat3::from_axis_angle(axis, sign * st));
                let v = ncc(photo, sky, &trial);
                evals += 1;
                if v > best + 1e-9 && improved.is_none_or(|(b, _)| v > b) {
                    improved = Some((v, trial));
                }
            }
        }
        match improved {
            Some((v, t)) => {
                best = v;
                r = t;
            }
            None => step *= 0.5,
        }
    }
    Candidate {
        rot_cam_to_ecef: r,
        ncc: best,
        source: start.source,
    }
}

/// Polish every candidate (in parallel; the order of the result is the
/// order of `cands`).
pub fn polish_all(
    photo: &WorkImage,
    sky: &SkyMap,
    cands: &[Candidate],
    pixel_rad: f64,
) -> Vec<Candidate> {
    cands
        .par_iter()
        .map(|c| polish(photo, sky, c, pixel_rad))
        .collect()
}

/// The `n` best candidates at least `distinct` radians apart, best first.
pub fn distinct_best(mut cands: Vec<Candidate>, distinct: f64, n: usize) -> Vec<Candidate> {
    cands.retain(|c| c.ncc.is_finite());
    cands.sort_by(|a, b| b.ncc.total_cmp(&a.ncc));
    let mut out: Vec<Candidate> = Vec::new();
    for c in cands {
        if out.len() >= n {
            break;
        }
        if out
            .iter()
            .any(|o| rotation_angle_rad(&o.rot_cam_to_ecef, &c.rot_cam_to_ecef) < distinct)
        {
            continue;
        }
        out.push(c);
    }
    out
}
