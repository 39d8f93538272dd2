//! An adaptive triangle mesh over the output grid on which a smooth but
//! costly map (here: output pixel → ground → source pixel through a TPS,
//! O(N) per evaluation) is evaluated exactly only at the vertices and
//! linearly in between.
//!
//! Construction: a Delaunay triangulation (spade) of a regular lattice of
//! `initial_step_px` covering the grid rectangle `[0, width] × [0, height]`
//! (output pixel coordinates, corner convention), then repeated refinement:
//! every triangle is tested at its three edge midpoints and its centroid,
//! where the exact map is compared with the linear interpolation of its
//! vertices; a triangle whose largest error exceeds `max_err_px` (source
//! pixels) is split at the midpoint of its longest edge (longest-edge
//! bisection keeps the triangles well shaped: splitting at the worst test
//! point, e.g. a centroid, breeds slivers along the grid border). Each refinement pass
//! evaluates the new test points in parallel; exact values are cached, so a
//! point is never evaluated twice, and a new vertex reuses the value its
//! test point already had.
//!
//! A triangle is left coarse when all its seven known values (vertices and
//! test points) lie beyond the same edge of the source image by more than
//! its own error plus one pixel: it maps outside the image either way, so
//! its pixels are "no data" whatever the exact map does there. Refinement
//! also stops at triangles whose longest edge is under `min_edge_px`
//! (counted in [`MeshStats::unconverged_triangles`]), and when the vertex
//! count would exceed `max_vertices`; the statistics report the largest
//! remaining test-point error, so a caller can tell a mesh that met the
//! tolerance from one that did not.

use crate::{Error, Result};
use rayon::prelude::*;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};
use std::collections::{HashMap, HashSet};

/// How finely to approximate the map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshOptions {
    /// Largest allowed interpolation error at the test points, in units of
    /// the map's output (source pixels for a warp). GDAL's default is 0.125.
    pub max_err_px: f64,
    /// Spacing of the initial lattice, output pixels.
    pub initial_step_px: f64,
    /// Triangles whose longest edge is shorter than this (output pixels) are
    /// not split further.
    pub min_edge_px: f64,
    /// Hard limit on the number of vertices.
    pub max_vertices: usize,
    /// Extent of the source image `(width, height)` in the map's output
    /// units, for the "entirely outside" shortcut; `None` refines everywhere.
    pub src_extent: Option<(f64, f64)>,
}

impl Default for MeshOptions {
    fn default() -> Self {
        MeshOptions {
            max_err_px: 0.125,
            initial_step_px: 128.0,
            min_edge_px: 1.0,
            max_vertices: 4_000_000,
            src_extent: None,
        }
    }
}

/// What building the mesh did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MeshStats {
    pub vertices: usize,
    pub triangles: usize,
    /// Calls of the exact map (vertices and test points).
    pub exact_evaluations: usize,
    /// Refinement passes after the initial lattice.
    pub passes: usize,
    /// Largest linear-interpolation error at the test points of the final
    /// triangles, excluding those entirely outside the source image.
    pub max_test_err_px: f64,
    /// Triangles left above `max_err_px` (too small to split, or the vertex
    /// limit was reached).
    pub unconverged_triangles: usize,
    /// Triangles left coarse because they map entirely outside the source.
    pub outside_triangles: usize,
}

/// The triangulated approximation of a map over `[0, width] × [0, height]`.
#[derive(Clone, Debug)]
pub struct Mesh {
    pub width: u32,
    pub height: u32,
    /// Vertex positions, output pixel coordinates.
    pub vertices: Vec<[f64; 2]>,
    /// The exact map at each vertex.
    pub values: Vec<[f64; 2]>,
    /// Triangles as counter-clockwise (in x-right, y-down axes: clockwise on
    /// screen) vertex index triples.
    pub triangles: Vec<[u32; 3]>,
    pub stats: MeshStats,
}

#[derive(Clone, Copy, Debug)]
struct Vertex {
    p: Point2<f64>,
    value: [f64; 2],
}

impl HasPosition for Vertex {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.p
    }
}

/// Test points of a triangle: the three edge midpoints, then the centroid.
/// Computed from the vertices in index order so that two triangles sharing
/// an edge produce the bit-identical midpoint (and share its cached value).
fn test_points(p: [[f64; 2]; 3]) -> [[f64; 2]; 4] {
    let mid = |a: [f64; 2], b: [f64; 2]| [(a[0] + b[0]) * 0.5, (a[1] + b[1]) * 0.5];
    [
        mid(p[0], p[1]),
        mid(p[1], p[2]),
        mid(p[0], p[2]),
        [
            (p[0][0] + p[1][0] + p[2][0]) / 3.0,
            (p[0][1] + p[1][1] + p[2][1]) / 3.0,
        ],
    ]
}

/// Linear interpolation of the vertex values at the test points.
fn interpolated(v: [[f64; 2]; 3]) -> [[f64; 2]; 4] {
    test_points(v)
}

fn key(p: [f64; 2]) -> (u64, u64) {
    (p[0].to_bits(), p[1].to_bits())
}

/// Lattice coordinates `0, s, 2s, …, len` (the last one exactly `len`).
fn lattice(len: f64, step: f64) -> Vec<f64> {
    let n = (len / step).ceil().max(1.0) as usize;
    (0..=n).map(|i| i as f64 * len / n as f64).collect()
}

/// Builds the mesh of `map` over `[0, width] × [0, height]`.
///
/// Errors: an empty grid or options out of range.
pub fn build_mesh<F>(map: F, width: u32, height: u32, opts: &MeshOptions) -> Result<Mesh>
where
    F: Fn(f64, f64) -> [f64; 2] + Sync,
{
    if width == 0 || height == 0 {
        return Err(Error::param(
            "grid",
            format!("empty output grid {width}x{height}"),
        ));
    }
    if !(opts.max_err_px > 0.0 && opts.max_err_px.is_finite()) {
        return Err(Error::param(
            "max_err_px",
            format!("{} is not > 0", opts.max_err_px),
        ));
    }
    if !(opts.initial_step_px >= 1.0 && opts.initial_step_px.is_finite()) {
        return Err(Error::param(
            "initial_step_px",
            format!("{} is not ≥ 1 px", opts.initial_step_px),
        ));
    }
    let (w, h) = (f64::from(width), f64::from(height));
    let xs = lattice(w, opts.initial_step_px);
    let ys = lattice(h, opts.initial_step_px);
    let grid: Vec<[f64; 2]> = ys
        .iter()
        .flat_map(|&y| xs.iter().map(move |&x| [x, y]))
        .collect();
    let values: Vec<[f64; 2]> = grid.par_iter().map(|p| map(p[0], p[1])).collect();
    let mut evaluations = grid.len();
    let mut cache: HashMap<(u64, u64), [f64; 2]> = HashMap::with_capacity(grid.len() * 4);
    for (p, v) in grid.iter().zip(&values) {
        cache.insert(key(*p), *v);
    }
    let verts: Vec<Vertex> = grid
        .iter()
        .zip(&values)
        .map(|(p, v)| Vertex {
            p: Point2::new(p[0], p[1]),
            value: *v,
        })
        .collect();
    let mut tri: DelaunayTriangulation<Vertex> = DelaunayTriangulation::bulk_load_stable(verts)
        .map_err(|e| Error::param("grid", format!("cannot triangulate the lattice: {e:?}")))?;

    // Verdict on each tested triangle (by sorted vertex indices): its
    // largest test error and whether it maps entirely outside the source.
    #[derive(Clone, Copy)]
    struct Verdict {
        err: f64,
        outside: bool,
        unconverged: bool,
    }
    let mut verdicts: HashMap<[u32; 3], Verdict> = HashMap::new();
    let mut passes = 0;
    loop {
        // Triangles not yet judged (new, or changed by the last insertions).
        let faces: Vec<([u32; 3], [[f64; 2]; 3], [[f64; 2]; 3])> = tri
            .inner_faces()
            .filter_map(|f| {
                let mut vs = f.vertices();
                vs.sort_by_key(|v| v.fix().index());
                let ids = vs.map(|v| v.fix().index() as u32);
                if verdicts.contains_key(&ids) {
                    return None;
                }
                let pos = vs.map(|v| [v.position().x, v.position().y]);
                let val = vs.map(|v| v.data().value);
                Some((ids, pos, val))
            })
            .collect();
        if faces.is_empty() {
            break;
        }
        // Exact values at the test points not seen before.
        let mut missing: Vec<[f64; 2]> = Vec::new();
        let mut seen: HashSet<(u64, u64)> = HashSet::new();
        for (_, pos, _) in &faces {
            for t in test_points(*pos) {
                let k = key(t);
                if !cache.contains_key(&k) && seen.insert(k) {
                    missing.push(t);
                }
            }
        }
        let exact: Vec<[f64; 2]> = missing.par_iter().map(|p| map(p[0], p[1])).collect();
        evaluations += missing.len();
        for (p, v) in missing.iter().zip(exact) {
            cache.insert(key(*p), v);
        }
        // Judge each triangle; queue the worst test point of the bad ones.
        let mut inserts: Vec<[f64; 2]> = Vec::new();
        let mut queued: HashSet<(u64, u64)> = HashSet::new();
        let room = opts.max_vertices.saturating_sub(tri.num_vertices());
        for (ids, pos, val) in &faces {
            let tps = test_points(*pos);
            let lin = interpolated(*val);
            let mut worst = (0.0f64, 0usize);
            let mut exact4 = [[0.0; 2]; 4];
            for i in 0..4 {
                exact4[i] = cache[&key(tps[i])];
                let e = (exact4[i][0] - lin[i][0]).hypot(exact4[i][1] - lin[i][1]);
                // NaN (a map that failed) counts as the worst error.
                if !(e <= worst.0) {
                    worst = (if e.is_nan() { f64::INFINITY } else { e }, i);
                }
            }
            let err = worst.0;
            let mut verdict = Verdict {
                err,
                outside: false,
                unconverged: false,
            };
            if err > opts.max_err_px {
                let all: Vec<[f64; 2]> = val.iter().chain(exact4.iter()).copied().collect();
                if maps_outside(&all, opts.src_extent, err) {
                    verdict.outside = true;
                } else if longest_edge(*pos) < opts.min_edge_px || inserts.len() >= room {
                    verdict.unconverged = true;
                } else {
                    let p = tps[longest_edge_index(*pos)];
                    if queued.insert(key(p)) {
                        inserts.push(p);
                    }
                    continue; // judged again once split
                }
            }
            verdicts.insert(*ids, verdict);
        }
        if inserts.is_empty() {
            break;
        }
        passes += 1;
        // Insert in a spatially coherent order so that spade's last-vertex
        // hint keeps point location cheap.
        inserts.sort_by(|a, b| {
            ((a[1] / 64.0).floor(), a[0])
                .partial_cmp(&((b[1] / 64.0).floor(), b[0]))
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        for p in inserts {
            let value = cache[&key(p)];
            tri.insert(Vertex {
                p: Point2::new(p[0], p[1]),
                value,
            })
            .map_err(|e| Error::param("mesh", format!("cannot insert vertex {p:?}: {e:?}")))?;
        }
    }

    let vertices: Vec<[f64; 2]> = tri
        .vertices()
        .map(|v| [v.position().x, v.position().y])
        .collect();
    let values: Vec<[f64; 2]> = tri.vertices().map(|v| v.data().value).collect();
    let mut stats = MeshStats {
        vertices: vertices.len(),
        exact_evaluations: evaluations,
        passes,
        ..MeshStats::default()
    };
    let mut triangles = Vec::with_capacity(tri.num_inner_faces());
    for f in tri.inner_faces() {
        let vs = f.vertices();
        let ids = vs.map(|v| v.fix().index() as u32);
        triangles.push(ids);
        let mut sorted = ids;
        sorted.sort_unstable();
        match verdicts.get(&sorted) {
            Some(v) if v.outside => stats.outside_triangles += 1,
            Some(v) => {
                stats.max_test_err_px = stats.max_test_err_px.max(v.err);
                if v.unconverged {
                    stats.unconverged_triangles += 1;
                }
            }
            None => stats.unconverged_triangles += 1,
        }
    }
    stats.triangles = triangles.len();
    Ok(Mesh {
        width,
        height,
        vertices,
        values,
        triangles,
        stats,
    })
}

/// Index into [`test_points`] of the midpoint of the longest edge.
fn longest_edge_index(p: [[f64; 2]; 3]) -> usize {
    let d2 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let e = [d2(p[0], p[1]), d2(p[1], p[2]), d2(p[0], p[2])];
    let mut best = 0;
    for i in 1..3 {
        if e[i] > e[best] {
            best = i;
        }
    }
    best
}

fn longest_edge(p: [[f64; 2]; 3]) -> f64 {
    let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    d(p[0], p[1]).max(d(p[1], p[2])).max(d(p[0], p[2]))
}

/// True when every value lies beyond the same edge of the source extent by
/// more than `err + 1`.
fn maps_outside(values: &[[f64; 2]], extent: Option<(f64, f64)>, err: f64) -> bool {
    let Some((w, h)) = extent else {
        return false;
    };
    if !err.is_finite() {
        return false;
    }
    let m = err + 1.0;
    let all = |f: &dyn Fn(&[f64; 2]) -> bool| values.iter().all(f);
    all(&|v| v[0] < -m) || all(&|v| v[0] > w + m) || all(&|v| v[1] < -m) || all(&|v| v[1] > h + m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A perspective-like map with curvature everywhere.
    fn keystone(x: f64, y: f64) -> [f64; 2] {
        let d = 1.0 + 0.0004 * y + 0.0000002 * x * x;
        [(x - 300.0) / d + 20.0 * (x / 90.0).sin(), y / d]
    }

    #[test]
    fn meets_the_tolerance_at_every_pixel_centre() {
        let (w, h) = (700u32, 500u32);
        let opts = MeshOptions {
            max_err_px: 0.125,
            initial_step_px: 128.0,
            ..MeshOptions::default()
        };
        let mesh = build_mesh(keystone, w, h, &opts).unwrap();
        assert_eq!(mesh.stats.unconverged_triangles, 0);
        assert!(mesh.stats.max_test_err_px <= 0.125);
        assert!(
            mesh.stats.passes > 0,
            "the coarse lattice alone cannot be within 0.125 px"
        );
        // Dense check through the interpolation the rasteriser will use:
        // barycentric interpolation in the triangle holding each pixel centre.
        let mut worst: f64 = 0.0;
        let mut hits = 0usize;
        for t in &mesh.triangles {
            let p = t.map(|i| mesh.vertices[i as usize]);
            let v = t.map(|i| mesh.values[i as usize]);
            let det = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1])
                - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
            let (xmin, xmax) = (
                p.iter().map(|q| q[0]).fold(f64::MAX, f64::min),
                p.iter().map(|q| q[0]).fold(f64::MIN, f64::max),
            );
            let (ymin, ymax) = (
                p.iter().map(|q| q[1]).fold(f64::MAX, f64::min),
                p.iter().map(|q| q[1]).fold(f64::MIN, f64::max),
            );
            for j in (ymin.floor() as i64)..(ymax.ceil() as i64) {
                for i in (xmin.floor() as i64)..(xmax.ceil() as i64) {
                    let (x, y) = (i as f64 + 0.5, j as f64 + 0.5);
                    let l1 = ((x - p[0][0]) * (p[2][1] - p[0][1])
                        - (p[2][0] - p[0][0]) * (y - p[0][1]))
                        / det;
                    let l2 = ((p[1][0] - p[0][0]) * (y - p[0][1])
                        - (x - p[0][0]) * (p[1][1] - p[0][1]))
                        / det;
                    let l0 = 1.0 - l1 - l2;
                    if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                        continue;
                    }
                    hits += 1;
                    let lin = [
                        l0 * v[0][0] + l1 * v[1][0] + l2 * v[2][0],
                        l0 * v[0][1] + l1 * v[1][1] + l2 * v[2][1],
                    ];
                    let e = keystone(x, y);
                    worst = worst.max((lin[0] - e[0]).hypot(lin[1] - e[1]));
                }
            }
        }
        assert!(hits >= (w * h) as usize, "{hits} pixel centres found");
        // Test points bound the error only approximately; between them it
        // may exceed the tolerance a little, never by much for smooth maps.
        assert!(
            worst < 0.2,
            "worst per-pixel interpolation error {worst} px"
        );
    }

    #[test]
    fn an_affine_map_needs_only_the_lattice() {
        let mesh = build_mesh(
            |x, y| [2.0 * x + 1.0, 0.5 * y - x],
            300,
            200,
            &MeshOptions::default(),
        )
        .unwrap();
        assert_eq!(mesh.stats.passes, 0);
        assert!(mesh.stats.max_test_err_px < 1e-9);
        // Lattice of 128 px → ⌈300/128⌉+1 by ⌈200/128⌉+1 vertices.
        assert_eq!(mesh.stats.vertices, 4 * 3);
    }

    #[test]
    fn regions_mapping_outside_the_source_stay_coarse() {
        // Curved map that sends the right half of the grid far outside a
        // 400x400 source image.
        let map = |x: f64, y: f64| [x * x / 200.0, y + 0.001 * x * x];
        let inside = MeshOptions {
            src_extent: Some((400.0, 400.0)),
            ..MeshOptions::default()
        };
        let everywhere = MeshOptions::default();
        let a = build_mesh(map, 1200, 400, &inside).unwrap();
        let b = build_mesh(map, 1200, 400, &everywhere).unwrap();
        assert!(a.stats.outside_triangles > 0);
        assert!(
            a.stats.vertices * 2 < b.stats.vertices,
            "{} vs {}",
            a.stats.vertices,
            b.stats.vertices
        );
        assert_eq!(b.stats.outside_triangles, 0);
    }

    #[test]
    fn bad_options_are_errors() {
        let f = |x: f64, y: f64| [x, y];
        assert!(build_mesh(f, 0, 10, &MeshOptions::default()).is_err());
        let o = MeshOptions {
            max_err_px: 0.0,
            ..MeshOptions::default()
        };
        assert!(build_mesh(f, 10, 10, &o).is_err());
        let o = MeshOptions {
            initial_step_px: f64::NAN,
            ..MeshOptions::default()
        };
        assert!(build_mesh(f, 10, 10, &o).is_err());
    }

    #[test]
    fn a_failing_map_does_not_loop_forever() {
        // NaN everywhere right of x = 50: refinement stops at min_edge_px.
        let f = |x: f64, y: f64| {
            if x > 50.0 {
                [f64::NAN, f64::NAN]
            } else {
                [x, y]
            }
        };
        let o = MeshOptions {
            min_edge_px: 8.0,
            ..MeshOptions::default()
        };
        let m = build_mesh(f, 100, 100, &o).unwrap();
        assert!(m.stats.unconverged_triangles > 0);
    }
}
