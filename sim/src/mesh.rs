//! Triangle meshes for walls: welded topology, sphere–triangle closest points with face/edge/vertex
//! regions, de-duplication of contacts on shared edges and vertices, and a uniform-grid broad phase.
//!
//! Contacts are two-sided (a thin sheet pushes from whichever side the sphere is on), as LIGGGHTS
//! meshes do. For one sphere the contact set is chosen hierarchically (Hu et al. 2013, Kremmer &
//! Favier 2001): every face-region contact is kept; an edge-region contact is kept only if its edge
//! belongs to no triangle with a face contact, no triangle sharing the edge is closer to the centre
//! (the point must be a local minimum of the distance), and once per edge however many triangles
//! share it; a vertex-region contact likewise with the triangles sharing the vertex and the kept
//! edges. So a sphere on a flat or convex patch feels one contact, and one in a concave corner feels
//! one per face.

use std::collections::HashMap;

use crate::error::{Result, SimError};
use crate::vec3::Vec3;

/// Where on a triangle the closest point lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Region {
    /// Interior of the face.
    Face,
    /// On edge `k` (0: v0–v1, 1: v1–v2, 2: v2–v0), not at its ends.
    Edge(u8),
    /// At vertex `k`.
    Vertex(u8),
}

/// Closest point on triangle (a, b, c) to `p` and its region (Ericson, *Real-Time Collision
/// Detection* §5.1.5). Boundary cases go to the edge/vertex region, so a point above a shared edge
/// reports the same edge from both triangles.
pub fn closest_point_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> (Vec3, Region) {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, Region::Vertex(0));
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (b, Region::Vertex(1));
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + ab * v, Region::Edge(0));
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (c, Region::Vertex(2));
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + ac * w, Region::Edge(2));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, Region::Edge(1));
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    (a + ab * v + ac * w, Region::Face)
}

/// A triangle mesh with welded vertices (bit-identical coordinates are one vertex), edge topology
/// and a uniform-grid broad phase. Coordinates are those of the owning wall's body frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    vertices: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    /// Edge ids of each triangle, in [`Region::Edge`] order.
    tri_edges: Vec<[u32; 3]>,
    /// Unit normals (right-hand rule); zero for degenerate triangles, which never touch.
    normals: Vec<Vec3>,
    grid: FacetGrid,
}

/// CSR uniform grid of triangle ids over the mesh's bounding box.
#[derive(Debug, Clone, PartialEq)]
struct FacetGrid {
    lo: Vec3,
    hi: Vec3,
    cell: f64,
    dims: [usize; 3],
    start: Vec<u32>,
    items: Vec<u32>,
}

/// One contact candidate on a mesh: the triangle reporting it and the closest point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshHit {
    /// Triangle index (the lowest one among those sharing the edge or vertex).
    pub facet: u32,
    /// Closest point on the mesh (body frame).
    pub point: Vec3,
}

/// Scratch buffers of [`Mesh::contacts`], kept between calls to avoid allocation.
#[derive(Debug, Clone, Default)]
pub struct MeshScratch {
    cand: Vec<u32>,
    raw: Vec<(u32, Vec3, Region, f64)>,
    covered_edges: Vec<u32>,
    covered_vertices: Vec<u32>,
}

impl Mesh {
    /// A mesh from triangles (vertex triples). Rejects an empty list and non-finite coordinates,
    /// naming the triangle. Degenerate (zero-area) triangles are kept, so facet indices match the
    /// input, but never produce contacts.
    pub fn new(triangles: &[[Vec3; 3]]) -> Result<Self> {
        if triangles.is_empty() {
            return Err(SimError::InvalidParameter {
                field: "mesh triangle count".into(),
                value: 0.0,
                expected: ">= 1",
            });
        }
        let mut index: HashMap<[u64; 3], u32> = HashMap::new();
        let mut vertices = Vec::new();
        let mut tris = Vec::with_capacity(triangles.len());
        for (t, tri) in triangles.iter().enumerate() {
            let mut ids = [0u32; 3];
            for (k, v) in tri.iter().enumerate() {
                if !v.is_finite() {
                    return Err(SimError::InvalidParameter {
                        field: format!("mesh triangle {t} vertex {k}"),
                        value: v.norm(),
                        expected: "finite coordinates",
                    });
                }
                // +0.0 and −0.0 are the same point.
                let key = [(v.x + 0.0).to_bits(), (v.y + 0.0).to_bits(), (v.z + 0.0).to_bits()];
                let next = vertices.len() as u32;
                ids[k] = *index.entry(key).or_insert_with(|| {
                    vertices.push(*v);
                    next
                });
            }
            tris.push(ids);
        }
        let mut edge_index: HashMap<(u32, u32), u32> = HashMap::new();
        let mut tri_edges = Vec::with_capacity(tris.len());
        let mut normals = Vec::with_capacity(tris.len());
        for ids in &tris {
            let mut e = [0u32; 3];
            for k in 0..3 {
                let (a, b) = (ids[k], ids[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                let next = edge_index.len() as u32;
                e[k] = *edge_index.entry(key).or_insert(next);
            }
            tri_edges.push(e);
            let [a, b, c] = ids.map(|i| vertices[i as usize]);
            let cr = (b - a).cross(c - a);
            let len = cr.norm();
            // Relative area threshold: slivers this thin have no usable normal.
            let scale = (b - a).norm2().max((c - a).norm2());
            let degenerate =
                len.is_nan() || len <= 1e-14 * scale || ids[0] == ids[1] || ids[1] == ids[2] || ids[0] == ids[2];
            normals.push(if degenerate { Vec3::ZERO } else { cr / len });
        }
        let grid = FacetGrid::build(&vertices, &tris, &normals);
        Ok(Mesh {
            vertices,
            triangles: tris,
            tri_edges,
            normals,
            grid,
        })
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.triangles.len()
    }

    /// Always false: a mesh has at least one triangle.
    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// The welded vertices (body frame).
    pub fn vertices(&self) -> &[Vec3] {
        &self.vertices
    }

    /// Vertex indices of each triangle.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Unit normal of each triangle (zero for degenerate ones).
    pub fn normals(&self) -> &[Vec3] {
        &self.normals
    }

    /// Axis-aligned bounding box (body frame) as (min, max).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        (self.grid.lo, self.grid.hi)
    }

    /// Vertices of triangle `t`.
    pub fn triangle(&self, t: usize) -> [Vec3; 3] {
        self.triangles[t].map(|i| self.vertices[i as usize])
    }

    /// The same mesh with every vertex moved by `-by` (used to put the body origin at a pivot).
    pub(crate) fn shifted(&self, by: Vec3) -> Result<Mesh> {
        let tris: Vec<[Vec3; 3]> = (0..self.len()).map(|t| self.triangle(t).map(|v| v - by)).collect();
        // Same topology up to welding of points that became bit-identical after the shift; fails
        // only if a coordinate overflows.
        Mesh::new(&tris)
    }

    /// Contacts of a sphere centred at `x` (body frame) within distance `reach`, de-duplicated on
    /// shared edges and vertices (module docs); appended to `out`.
    pub fn contacts(&self, x: Vec3, reach: f64, s: &mut MeshScratch, out: &mut Vec<MeshHit>) {
        s.cand.clear();
        self.grid.query(x, reach, &mut s.cand);
        if s.cand.is_empty() {
            return;
        }
        s.cand.sort_unstable();
        s.cand.dedup();
        s.raw.clear();
        let r2 = reach * reach;
        for &t in &s.cand {
            if self.normals[t as usize] == Vec3::ZERO {
                continue;
            }
            let [a, b, c] = self.triangle(t as usize);
            let (q, region) = closest_point_on_triangle(x, a, b, c);
            let d2 = (q - x).norm2();
            if d2 < r2 && d2 > 0.0 {
                s.raw.push((t, q, region, d2));
            }
        }
        s.covered_edges.clear();
        s.covered_vertices.clear();
        let start = out.len();
        // Faces first: they cover their edges and vertices.
        for &(t, q, region, _) in &s.raw {
            if region == Region::Face {
                s.covered_edges.extend_from_slice(&self.tri_edges[t as usize]);
                s.covered_vertices.extend_from_slice(&self.triangles[t as usize]);
                out.push(MeshHit { facet: t, point: q });
            }
        }
        // Edges: candidates are in ascending triangle order, so the lowest sharing triangle wins.
        // An edge or vertex point is a real (locally closest) contact only if no triangle sharing that
        // edge or vertex comes closer to the centre; e.g. on a flat patch the sphere above one edge is
        // also within reach of the neighbouring edges, whose points are not local minima.
        let tol = 1e-12 * r2;
        let beaten = |raw: &[(u32, Vec3, Region, f64)], d2: f64, shares: &dyn Fn(u32) -> bool| {
            raw.iter().any(|&(t2, _, _, d2b)| d2b < d2 - tol && shares(t2))
        };
        for &(t, q, region, d2) in &s.raw {
            if let Region::Edge(k) = region {
                let e = self.tri_edges[t as usize][k as usize];
                if s.covered_edges.contains(&e) || beaten(&s.raw, d2, &|t2| self.tri_edges[t2 as usize].contains(&e)) {
                    continue;
                }
                s.covered_edges.push(e);
                let tri = self.triangles[t as usize];
                s.covered_vertices.push(tri[k as usize]);
                s.covered_vertices.push(tri[(k as usize + 1) % 3]);
                out.push(MeshHit { facet: t, point: q });
            }
        }
        for &(t, q, region, d2) in &s.raw {
            if let Region::Vertex(k) = region {
                let v = self.triangles[t as usize][k as usize];
                if s.covered_vertices.contains(&v) || beaten(&s.raw, d2, &|t2| self.triangles[t2 as usize].contains(&v))
                {
                    continue;
                }
                s.covered_vertices.push(v);
                out.push(MeshHit { facet: t, point: q });
            }
        }
        // Round-off can put a point exactly on a shared edge into the face region of both
        // triangles: drop contacts at (numerically) the same point.
        let tol2 = (1e-9 * reach).powi(2);
        let mut k = start + 1;
        while k < out.len() {
            if out[start..k].iter().any(|h| (h.point - out[k].point).norm2() <= tol2) {
                out.remove(k);
            } else {
                k += 1;
            }
        }
    }
}

impl FacetGrid {
    fn build(vertices: &[Vec3], tris: &[[u32; 3]], normals: &[Vec3]) -> FacetGrid {
        let mut lo = Vec3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = -lo;
        for v in vertices {
            for k in 0..3 {
                lo_hi(&mut lo, &mut hi, k, v[k]);
            }
        }
        // Cell edge ≈ mean triangle extent, capped so the grid has at most ~4 cells per triangle
        // and 128 per axis.
        let mut ext = 0.0;
        for t in tris {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            ext += (b - a).norm().max((c - a).norm()).max((c - b).norm());
        }
        let size = hi - lo;
        let span = size.x.max(size.y).max(size.z).max(1e-12);
        let mut cell = (ext / tris.len() as f64).max(span / 128.0).max(1e-12);
        let dims_of = |cell: f64| [0, 1, 2].map(|k| ((size[k] / cell).floor() as usize + 1).min(128));
        let mut dims = dims_of(cell);
        while dims[0] * dims[1] * dims[2] > 4 * tris.len() + 8 {
            cell *= 1.5;
            dims = dims_of(cell);
        }
        let ncell = dims[0] * dims[1] * dims[2];
        let mut g = FacetGrid {
            lo,
            hi,
            cell,
            dims,
            start: vec![0; ncell + 1],
            items: Vec::new(),
        };
        // Two passes (count, fill) over the cells each triangle's box overlaps.
        let ranges: Vec<Option<[(usize, usize); 3]>> = tris
            .iter()
            .zip(normals)
            .map(|(t, n)| {
                if *n == Vec3::ZERO {
                    return None;
                }
                let [a, b, c] = t.map(|i| vertices[i as usize]);
                let mut tlo = a;
                let mut thi = a;
                for v in [b, c] {
                    for k in 0..3 {
                        lo_hi(&mut tlo, &mut thi, k, v[k]);
                    }
                }
                Some([0, 1, 2].map(|k| (g.coord(k, tlo[k]), g.coord(k, thi[k]))))
            })
            .collect();
        for r in ranges.iter().flatten() {
            for_cells(r, g.dims, |c| g.start[c + 1] += 1);
        }
        for c in 0..ncell {
            g.start[c + 1] += g.start[c];
        }
        let mut fill = g.start.clone();
        g.items = vec![0; g.start[ncell] as usize];
        for (t, r) in ranges.iter().enumerate() {
            if let Some(r) = r {
                for_cells(r, g.dims, |c| {
                    g.items[fill[c] as usize] = t as u32;
                    fill[c] += 1;
                });
            }
        }
        g
    }

    fn coord(&self, k: usize, x: f64) -> usize {
        let c = ((x - self.lo[k]) / self.cell).floor();
        if c.is_nan() || c < 0.0 {
            0
        } else {
            (c as usize).min(self.dims[k] - 1)
        }
    }

    /// Appends the triangles in the cells the sphere's box overlaps (with repeats).
    fn query(&self, x: Vec3, r: f64, out: &mut Vec<u32>) {
        for k in 0..3 {
            // Also rejects NaN.
            if !(x[k] + r >= self.lo[k] && x[k] - r <= self.hi[k]) {
                return;
            }
        }
        let range = [0, 1, 2].map(|k| (self.coord(k, x[k] - r), self.coord(k, x[k] + r)));
        for_cells(&range, self.dims, |c| {
            out.extend_from_slice(&self.items[self.start[c] as usize..self.start[c + 1] as usize]);
        });
    }
}

fn lo_hi(lo: &mut Vec3, hi: &mut Vec3, k: usize, v: f64) {
    let set = |w: &mut Vec3, val: f64| match k {
        0 => w.x = val,
        1 => w.y = val,
        _ => w.z = val,
    };
    if v < lo[k] {
        set(lo, v);
    }
    if v > hi[k] {
        set(hi, v);
    }
}

fn for_cells(r: &[(usize, usize); 3], dims: [usize; 3], mut f: impl FnMut(usize)) {
    for z in r[2].0..=r[2].1 {
        for y in r[1].0..=r[1].1 {
            for x in r[0].0..=r[0].1 {
                f((z * dims[1] + y) * dims[0] + x);
            }
        }
    }
}

/// The 12 outward-wound triangles of the axis-aligned box `lo`–`hi` (two per face): a box as a mesh,
/// e.g. for a mesh wall or an STL file.
pub fn box_triangles(lo: Vec3, hi: Vec3) -> Vec<[Vec3; 3]> {
    let c = |i: usize| {
        Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        )
    };
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let mut t = Vec::with_capacity(12);
    for q in quads {
        t.push([c(q[0]), c(q[1]), c(q[2])]);
        t.push([c(q[0]), c(q[2]), c(q[3])]);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closest_point_regions() {
        let (a, b, c) = (Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0));
        let (q, r) = closest_point_on_triangle(Vec3::new(0.2, 0.2, 1.0), a, b, c);
        assert_eq!(r, Region::Face);
        assert!((q - Vec3::new(0.2, 0.2, 0.0)).norm() < 1e-15);
        let (q, r) = closest_point_on_triangle(Vec3::new(0.5, -1.0, 0.0), a, b, c);
        assert_eq!(r, Region::Edge(0));
        assert!((q - Vec3::new(0.5, 0.0, 0.0)).norm() < 1e-15);
        let (q, r) = closest_point_on_triangle(Vec3::new(1.0, 1.0, 0.0), a, b, c);
        assert_eq!(r, Region::Edge(1));
        assert!((q - Vec3::new(0.5, 0.5, 0.0)).norm() < 1e-15);
        assert_eq!(
            closest_point_on_triangle(Vec3::new(-1.0, 0.5, 0.0), a, b, c).1,
            Region::Edge(2)
        );
        assert_eq!(
            closest_point_on_triangle(Vec3::new(-1.0, -1.0, 0.0), a, b, c).1,
            Region::Vertex(0)
        );
        assert_eq!(
            closest_point_on_triangle(Vec3::new(2.0, -0.1, 0.0), a, b, c).1,
            Region::Vertex(1)
        );
        assert_eq!(
            closest_point_on_triangle(Vec3::new(-0.1, 2.0, 0.0), a, b, c).1,
            Region::Vertex(2)
        );
    }

    #[test]
    fn grid_finds_every_touching_triangle() {
        // A 10 × 10 grid of squares (200 triangles) in z = 0; brute force against the broad phase.
        let mut tris = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                let p = |a: usize, b: usize| Vec3::new(a as f64, b as f64, 0.0);
                tris.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)]);
                tris.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)]);
            }
        }
        let m = Mesh::new(&tris).unwrap();
        assert_eq!(m.vertices().len(), 121);
        let mut s = MeshScratch::default();
        for k in 0..500 {
            let f = k as f64;
            let x = Vec3::new(
                (f * 0.731).rem_euclid(11.0) - 0.5,
                (f * 0.377).rem_euclid(11.0) - 0.5,
                0.3,
            );
            let mut cand = Vec::new();
            m.grid.query(x, 0.7, &mut cand);
            for t in 0..m.len() {
                let [a, b, c] = m.triangle(t);
                let (q, _) = closest_point_on_triangle(x, a, b, c);
                if (q - x).norm() < 0.7 {
                    assert!(cand.contains(&(t as u32)), "{t} missing at {x:?}");
                }
            }
            // A flat mesh gives exactly one contact, at the foot of the perpendicular (or the
            // nearest boundary point off the mesh).
            let mut out = Vec::new();
            m.contacts(x, 0.7, &mut s, &mut out);
            let inside = (0.0..=10.0).contains(&x.x) && (0.0..=10.0).contains(&x.y);
            if inside {
                assert_eq!(out.len(), 1, "{x:?}: {out:?}");
                assert!((out[0].point - Vec3::new(x.x, x.y, 0.0)).norm() < 1e-12);
            } else {
                assert!(out.len() <= 1, "{x:?}: {out:?}");
            }
        }
    }
}
