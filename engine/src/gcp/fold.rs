//! Fold rejection: a Delaunay triangulation (spade) of the GCPs in image
//! space; a triangle whose orientation in ground (lon, lat) space is the
//! opposite of the mesh's dominant orientation folds the mesh (the warp
//! would map it inside out). The GCP touching the most folded triangles is
//! removed and the rest re-triangulated, until no triangle folds.
//!
//! The dominant orientation is decided once, by the majority of the first
//! triangulation's triangles, so that the rule does not depend on the
//! image's row direction or on a mirrored camera. Degenerate ground
//! triangles (zero area) count as folded. Longitudes are unwrapped around
//! the first point so that a frame across the antimeridian is judged
//! correctly; a positive scale per axis (cos latitude) does not change an
//! orientation, so raw degrees are used.

use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

use super::filter::unwrap_lon_deg;
use crate::{Error, Result};

#[derive(Clone, Copy)]
struct Vertex {
    p: Point2<f64>,
    index: usize,
}

impl HasPosition for Vertex {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.p
    }
}

/// What the fold filter removed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FoldReport {
    /// Indices (into the input) of the removed GCPs, in removal order.
    pub rejected: Vec<usize>,
    /// Folded triangles of the first triangulation.
    pub initial_folds: usize,
    /// Triangulations built.
    pub triangulations: usize,
}

fn orient(a: (f64, f64), b: (f64, f64), c: (f64, f64)) -> f64 {
    (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)
}

/// Triangles of the Delaunay triangulation of `image[active]`, as input
/// indices.
fn triangulate(image: &[(f64, f64)], active: &[usize]) -> Result<Vec<[usize; 3]>> {
    let verts: Vec<Vertex> = active
        .iter()
        .map(|&i| Vertex {
            p: Point2::new(image[i].0, image[i].1),
            index: i,
        })
        .collect();
    let tri: DelaunayTriangulation<Vertex> = DelaunayTriangulation::bulk_load(verts)
        .map_err(|e| Error::param("gcps", format!("cannot triangulate the GCPs: {e:?}")))?;
    Ok(tri
        .inner_faces()
        .map(|f| f.vertices().map(|v| v.data().index))
        .collect())
}

/// Greedy fold removal over GCPs at `image[i]` (px) ↔ `ground[i]` (lon,
/// lat degrees). Stops when no triangle folds, or when fewer than three
/// GCPs are left. Errors: different lengths, a non-finite coordinate.
pub fn fold_filter(image: &[(f64, f64)], ground: &[(f64, f64)]) -> Result<FoldReport> {
    if image.len() != ground.len() {
        return Err(Error::param(
            "gcps",
            format!("{} image and {} ground points", image.len(), ground.len()),
        ));
    }
    if let Some(i) = (0..image.len()).find(|&i| {
        ![image[i].0, image[i].1, ground[i].0, ground[i].1]
            .iter()
            .all(|v| v.is_finite())
    }) {
        return Err(Error::param(
            "gcps",
            format!("GCP {i} has a non-finite coordinate"),
        ));
    }
    let mut report = FoldReport::default();
    if image.len() < 3 {
        return Ok(report);
    }
    let lon0 = ground[0].0;
    let g: Vec<(f64, f64)> = ground
        .iter()
        .map(|p| (unwrap_lon_deg(p.0, lon0), p.1))
        .collect();
    let mut active: Vec<usize> = (0..image.len()).collect();
    let mut removed = vec![false; image.len()];
    let mut sign = 0.0;
    loop {
        if active.len() < 3 {
            break;
        }
        let tris = triangulate(image, &active)?;
        report.triangulations += 1;
        let prods: Vec<f64> = tris
            .iter()
            .map(|t| {
                let si = orient(image[t[0]], image[t[1]], image[t[2]]);
                let sg = orient(g[t[0]], g[t[1]], g[t[2]]);
                si.signum() * if sg == 0.0 { 0.0 } else { sg.signum() }
            })
            .collect();
        if sign == 0.0 {
            let pos = prods.iter().filter(|p| **p > 0.0).count();
            let neg = prods.iter().filter(|p| **p < 0.0).count();
            sign = if pos >= neg { 1.0 } else { -1.0 };
        }
        let mut count = vec![0usize; image.len()];
        let mut folds = 0;
        for (t, p) in tris.iter().zip(&prods) {
            if p * sign <= 0.0 {
                folds += 1;
                for &v in t {
                    count[v] += 1;
                }
            }
        }
        if report.triangulations == 1 {
            report.initial_folds = folds;
        }
        if folds == 0 {
            break;
        }
        // Worst offender: most folded triangles. When a single GCP is bad,
        // every folded triangle contains it, so it has the highest count,
        // but a neighbour can tie with it; ties go to the GCP that agrees
        // least with a local affine fit through its neighbours, then to the
        // lowest index.
        let top = active.iter().map(|&i| count[i]).max().unwrap_or(0);
        let tied: Vec<usize> = active
            .iter()
            .copied()
            .filter(|&i| count[i] == top)
            .collect();
        let worst = if tied.len() == 1 {
            tied[0]
        } else {
            let misfit: Vec<f64> = tied
                .iter()
                .map(|&v| local_misfit(v, &tris, image, &g))
                .collect();
            let mut best = 0;
            for k in 1..tied.len() {
                if misfit[k] > misfit[best] {
                    best = k;
                }
            }
            tied[best]
        };
        removed[worst] = true;
        report.rejected.push(worst);
        active.retain(|&i| !removed[i]);
    }
    Ok(report)
}

/// How far GCP `v`'s ground position is from the affine fit (image →
/// ground, least squares) through its Delaunay neighbours, evaluated at its
/// image position; degrees of latitude (longitude scaled by cos latitude).
/// 0 when the neighbours do not determine a fit.
fn local_misfit(v: usize, tris: &[[usize; 3]], image: &[(f64, f64)], g: &[(f64, f64)]) -> f64 {
    let mut nb: Vec<usize> = tris
        .iter()
        .filter(|t| t.contains(&v))
        .flat_map(|t| t.iter().copied())
        .filter(|&i| i != v)
        .collect();
    nb.sort_unstable();
    nb.dedup();
    if nb.len() < 3 {
        return 0.0;
    }
    let k = g[v].1.to_radians().cos();
    // Centred at v, so the fitted value at v is the intercept.
    let (mut ata, mut atb) = (
        nalgebra::Matrix3::<f64>::zeros(),
        [nalgebra::Vector3::<f64>::zeros(); 2],
    );
    for &i in &nb {
        let a = nalgebra::Vector3::new(1.0, image[i].0 - image[v].0, image[i].1 - image[v].1);
        ata += a * a.transpose();
        atb[0] += a * (g[i].0 * k);
        atb[1] += a * g[i].1;
    }
    let Some(inv) = ata.try_inverse() else {
        return 0.0;
    };
    let (cx, cy) = ((inv * atb[0])[0], (inv * atb[1])[0]);
    (g[v].0 * k - cx).hypot(g[v].1 - cy)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth, orientation-preserving (image y down ↔ lat up) mapping.
    fn ground_of(p: (f64, f64)) -> (f64, f64) {
        (
            10.0 + 0.001 * p.0 + 1e-7 * p.0 * p.1,
            45.0 - 0.0008 * p.1 + 2e-8 * p.0 * p.0,
        )
    }

    #[test]
    fn removes_exactly_the_displaced_gcps() {
        let r = crate::testing::uniform_f64(1000, 12);
        let image: Vec<_> = (0..500)
            .map(|i| (r[2 * i] * 2000.0, r[2 * i + 1] * 1300.0))
            .collect();
        let mut ground: Vec<_> = image.iter().map(|&p| ground_of(p)).collect();
        assert_eq!(
            fold_filter(&image, &ground).unwrap().rejected,
            Vec::<usize>::new()
        );
        // Throw five interior GCPs ~400 px (of ground) away: each folds its star.
        let bad: Vec<usize> = (0..500)
            .filter(|&i| {
                let (x, y) = image[i];
                (500.0..1500.0).contains(&x) && (300.0..1000.0).contains(&y)
            })
            .step_by(30)
            .take(5)
            .collect();
        assert_eq!(bad.len(), 5);
        for &i in &bad {
            let q = (image[i].0 + 300.0, image[i].1 - 260.0);
            ground[i] = ground_of(q);
        }
        let rep = fold_filter(&image, &ground).unwrap();
        let mut got = rep.rejected.clone();
        got.sort_unstable();
        assert_eq!(got, bad, "{rep:?} bad {bad:?}");
        assert!(rep.initial_folds >= 5);
        assert_eq!(rep.triangulations, 6);
        // A mirrored ground (lon negated) is a consistent orientation too.
        let mirrored: Vec<_> = ground.iter().map(|g| (-g.0, g.1)).collect();
        let mut got = fold_filter(&image, &mirrored).unwrap().rejected;
        got.sort_unstable();
        assert_eq!(got, bad);
        // Across the antimeridian.
        let wrapped: Vec<_> = ground
            .iter()
            .map(|g| (unwrap_lon_deg(g.0 + 169.5, 0.0), g.1))
            .collect();
        assert!(wrapped.iter().any(|g| g.0 < 0.0) && wrapped.iter().any(|g| g.0 > 0.0));
        let mut got = fold_filter(&image, &wrapped).unwrap().rejected;
        got.sort_unstable();
        assert_eq!(got, bad);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(fold_filter(&[(0.0, 0.0)], &[]).is_err());
        let e = fold_filter(&[(0.0, 0.0), (f64::NAN, 1.0)], &[(0.0, 0.0), (1.0, 1.0)]).unwrap_err();
        assert!(e.to_string().contains("GCP 1"), "{e}");
        assert!(fold_filter(&[], &[]).unwrap().rejected.is_empty());
    }
}
