//! Guided matching: when a pose is already known (from the orientation
//! search or the previous frame of a timelapse), the render predicts where
//! each photo keypoint should appear. Only render keypoints within a radius
//! of that prediction are candidates, and descriptors are matched by mutual
//! nearest neighbour (highest cosine) among the candidates. This replaces
//! the LightGlue inference (the detector still runs).

use std::collections::HashMap;

use super::{Features, Match};

/// Mutual-nearest-neighbour matches of `photo` keypoints to `render`
/// keypoints, restricted to pairs whose render keypoint lies within
/// `radius_px` (full-size render px) of `predict(photo_xy)`.
///
/// `predict` maps a full-size photo pixel to the full-size render pixel the
/// current pose predicts (`None`: no prediction, e.g. off the Earth).
/// Scores are descriptor cosines; all matches are flagged `inlier = false`
/// (run [`super::filter_matches`] afterwards).
pub fn guided_match(
    render: &Features,
    photo: &Features,
    predict: impl Fn((f64, f64)) -> Option<(f64, f64)>,
    radius_px: f64,
) -> Vec<Match> {
    if render.is_empty() || photo.is_empty() || !(radius_px > 0.0) {
        return Vec::new();
    }
    // Bucket the render keypoints on a grid of radius-sized cells.
    let cell = radius_px;
    let key = |p: (f64, f64)| ((p.0 / cell).floor() as i64, (p.1 / cell).floor() as i64);
    let render_px: Vec<(f64, f64)> = (0..render.len()).map(|j| render.keypoint_px(j)).collect();
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (j, p) in render_px.iter().enumerate() {
        grid.entry(key(*p)).or_default().push(j);
    }
    let r2 = radius_px * radius_px;
    let dot = |i: usize, j: usize| -> f32 {
        photo
            .descriptor(i)
            .iter()
            .zip(render.descriptor(j))
            .map(|(a, b)| a * b)
            .sum()
    };
    // Best render candidate per photo keypoint, and best photo keypoint per
    // render keypoint over all candidate pairs.
    let mut best_for_photo: Vec<Option<(usize, f32)>> = vec![None; photo.len()];
    let mut best_for_render: Vec<Option<(usize, f32)>> = vec![None; render.len()];
    for (i, best_i) in best_for_photo.iter_mut().enumerate() {
        let Some(q) = predict(photo.keypoint_px(i)) else {
            continue;
        };
        if !(q.0.is_finite() && q.1.is_finite()) {
            continue;
        }
        let (cx, cy) = key(q);
        for gy in cy - 1..=cy + 1 {
            for gx in cx - 1..=cx + 1 {
                let Some(cands) = grid.get(&(gx, gy)) else {
                    continue;
                };
                for &j in cands {
                    let p = render_px[j];
                    if (p.0 - q.0).powi(2) + (p.1 - q.1).powi(2) > r2 {
                        continue;
                    }
                    let s = dot(i, j);
                    if best_i.is_none_or(|(_, b)| s > b) {
                        *best_i = Some((j, s));
                    }
                    let bj = &mut best_for_render[j];
                    if bj.is_none_or(|(_, b)| s > b) {
                        *bj = Some((i, s));
                    }
                }
            }
        }
    }
    best_for_photo
        .iter()
        .enumerate()
        .filter_map(|(i, b)| {
            let (j, s) = (*b)?;
            (best_for_render[j]?.0 == i).then(|| Match {
                photo_xy: photo.keypoint_px(i),
                render_xy: render_px[j],
                score: s,
                inlier: false,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matcher::DESC_DIM;

    fn feats(kps: &[[f32; 2]], desc_axes: &[usize]) -> Features {
        let mut d = vec![0f32; kps.len() * DESC_DIM];
        for (i, &a) in desc_axes.iter().enumerate() {
            d[i * DESC_DIM + a] = 1.0;
        }
        Features {
            keypoints_det: kps.to_vec(),
            scores: vec![1.0; kps.len()],
            descriptors: d,
            image_size: (100, 100),
            detector_size: (100, 100),
            note: None,
        }
    }

    #[test]
    fn matches_only_within_the_radius_and_mutually() {
        // Render keypoints: A at (10,10) and B at (50,50), both with descriptor e0;
        // C at (12,10) with e1.
        let render = feats(&[[10.0, 10.0], [50.0, 50.0], [12.0, 10.0]], &[0, 0, 1]);
        // Photo keypoints, shifted by (+5, 0): p0 (e0) predicted at A, p1 (e1)
        // predicted at C, p2 (e0) predicted near A as well but farther.
        let photo = feats(&[[5.0, 10.0], [7.0, 10.0], [4.0, 11.0]], &[0, 1, 0]);
        let predict = |p: (f64, f64)| Some((p.0 + 5.0, p.1));
        let m = guided_match(&render, &photo, predict, 4.0);
        // p0 ↔ A (both e0). p2 also wants A with the same cosine but A keeps
        // its first best (p0); p1 ↔ C. B is never a candidate.
        let pairs: Vec<((f64, f64), (f64, f64))> =
            m.iter().map(|m| (m.photo_xy, m.render_xy)).collect();
        assert_eq!(
            pairs,
            vec![((5.5, 10.5), (10.5, 10.5)), ((7.5, 10.5), (12.5, 10.5))]
        );
        assert!(m.iter().all(|m| (m.score - 1.0).abs() < 1e-6));
        // A prediction 0.3 px off with a 0.1 px radius finds no candidate.
        let off = |p: (f64, f64)| Some((p.0 + 5.3, p.1));
        assert!(guided_match(&render, &photo, off, 0.1).is_empty());
        assert_eq!(guided_match(&render, &photo, off, 0.5).len(), 2);
    }
}
