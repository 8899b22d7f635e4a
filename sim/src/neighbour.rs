//! Neighbour search by a uniform cell grid (counting sort into cells); the simulation builds its
//! Verlet pair lists from it.
//!
//! The cell edge is at least the largest interaction range (2·R_max plus the largest JKR cut-off
//! gap), so every interacting pair lies in the same or adjacent cells. The grid spans the particles'
//! bounding box; if that box is huge compared with the particle count (a few escaped particles), the
//! cells are enlarged so the grid never holds more than a few cells per particle.

use crate::vec3::Vec3;

/// A cell grid over a set of positions.
#[derive(Debug, Clone, Default)]
pub struct CellGrid {
    origin: Vec3,
    inv_cell: f64,
    dims: [usize; 3],
    cell_start: Vec<u32>,
    sorted: Vec<u32>,
    cell_of: Vec<u32>,
}

impl CellGrid {
    /// Rebuilds the grid for `pos` with cell edge at least `min_cell` (m, > 0).
    pub fn build(&mut self, pos: &[Vec3], min_cell: f64) {
        let n = pos.len();
        let mut lo = Vec3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = -lo;
        for p in pos {
            lo = Vec3::new(lo.x.min(p.x), lo.y.min(p.y), lo.z.min(p.z));
            hi = Vec3::new(hi.x.max(p.x), hi.y.max(p.y), hi.z.max(p.z));
        }
        if n == 0 || !lo.is_finite() || !hi.is_finite() {
            lo = Vec3::ZERO;
            hi = Vec3::ZERO;
        }
        let ext = hi - lo;
        let max_cells = (8 * n).max(64) as f64;
        let mut cell = min_cell.max(1e-300);
        loop {
            let d = [ext.x, ext.y, ext.z].map(|e| (e / cell).floor() + 1.0);
            if d[0] * d[1] * d[2] <= max_cells {
                self.dims = d.map(|x| x as usize);
                break;
            }
            cell *= 2.0;
        }
        self.origin = lo;
        self.inv_cell = 1.0 / cell;
        let ncell = self.dims[0] * self.dims[1] * self.dims[2];
        self.cell_start.clear();
        self.cell_start.resize(ncell + 1, 0);
        self.cell_of.clear();
        for p in pos {
            let c = self.cell_index(self.coords(*p));
            self.cell_of.push(c as u32);
            self.cell_start[c + 1] += 1;
        }
        for c in 0..ncell {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.sorted.clear();
        self.sorted.resize(n, 0);
        let mut fill: Vec<u32> = self.cell_start[..ncell].to_vec();
        for (i, &c) in self.cell_of.iter().enumerate() {
            let slot = &mut fill[c as usize];
            self.sorted[*slot as usize] = i as u32;
            *slot += 1;
        }
    }

    #[inline]
    fn coords(&self, p: Vec3) -> [usize; 3] {
        let r = (p - self.origin) * self.inv_cell;
        // Non-finite or out-of-box values clamp into the grid (NaN casts to 0).
        [
            (r.x as usize).min(self.dims[0] - 1),
            (r.y as usize).min(self.dims[1] - 1),
            (r.z as usize).min(self.dims[2] - 1),
        ]
    }

    #[inline]
    fn cell_index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Heap bytes held (capacities).
    pub fn memory_bytes(&self) -> usize {
        (self.cell_start.capacity() + self.sorted.capacity() + self.cell_of.capacity()) * 4
    }

    /// Particle indices ordered cell by cell (a locality-preserving order).
    pub fn sorted_indices(&self) -> &[u32] {
        &self.sorted
    }

    /// Calls `f(i, j)` once for every unordered pair (i < j by index) in the same or adjacent cells.
    pub fn for_each_candidate_pair(&self, mut f: impl FnMut(usize, usize)) {
        let [nx, ny, nz] = self.dims;
        for (i, &ci) in self.cell_of.iter().enumerate() {
            let ci = ci as usize;
            let (cx, cy, cz) = (ci % nx, (ci / nx) % ny, ci / (nx * ny));
            for z in cz.saturating_sub(1)..=(cz + 1).min(nz - 1) {
                for y in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
                    for x in cx.saturating_sub(1)..=(cx + 1).min(nx - 1) {
                        let c = self.cell_index([x, y, z]);
                        let (a, b) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
                        for &j in &self.sorted[a..b] {
                            let j = j as usize;
                            if j > i {
                                f(i, j);
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_every_close_pair_once() {
        // Pseudo-random cloud; compare with the all-pairs answer.
        let mut s = 12345u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let pos: Vec<Vec3> = (0..300).map(|_| Vec3::new(rnd(), rnd(), rnd() * 0.3)).collect();
        let range = 0.08;
        let mut g = CellGrid::default();
        g.build(&pos, range);
        let mut found = Vec::new();
        g.for_each_candidate_pair(|i, j| {
            if (pos[i] - pos[j]).norm() < range {
                found.push((i, j));
            }
        });
        found.sort();
        let mut brute = Vec::new();
        for i in 0..pos.len() {
            for j in i + 1..pos.len() {
                if (pos[i] - pos[j]).norm() < range {
                    brute.push((i, j));
                }
            }
        }
        assert_eq!(found, brute);
        // A far-away escaped particle must not blow up the grid.
        let mut pos2 = pos.clone();
        pos2.push(Vec3::new(1e9, 0.0, 0.0));
        g.build(&pos2, range);
        assert!(g.cell_start.len() <= 8 * pos2.len() + 1);
    }
}
