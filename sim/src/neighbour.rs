//! Neighbour search by a uniform cell grid (counting sort into cells); the simulation builds its
//! Verlet pair lists from it.
//!
//! The cell edge is at least the largest interaction range (2·R_max plus the largest JKR cut-off
//! gap), so every interacting pair lies in the same or adjacent cells. The grid spans the particles'
//! bounding box; if that box is huge compared with the particle count (a few escaped particles), the
//! cells are enlarged so the grid never holds more than a few cells per particle. Along a periodic
//! axis the grid spans the period exactly with a whole number (≥ 3) of cells, and neighbour cells
//! wrap around.

use crate::periodic::Periodic;
use crate::vec3::Vec3;

/// A cell grid over a set of positions.
#[derive(Debug, Clone, Default)]
pub struct CellGrid {
    origin: Vec3,
    /// 1 / cell edge per axis (a periodic axis divides its period evenly).
    inv_cell: Vec3,
    dims: [usize; 3],
    /// Which axes wrap.
    wraps: [bool; 3],
    cell_start: Vec<u32>,
    sorted: Vec<u32>,
    cell_of: Vec<u32>,
}

impl CellGrid {
    /// Rebuilds the grid for `pos` with cell edge at least `min_cell` (m, > 0). Along the periodic
    /// axes of `periodic` the positions must lie in the period; an axis whose period holds fewer
    /// than three cells of `min_cell` is gridded as if it did not repeat (the simulation rejects
    /// such a period before it gets here).
    pub fn build(&mut self, pos: &[Vec3], min_cell: f64, periodic: &Periodic) {
        let n = pos.len();
        let mut lo = Vec3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = -lo;
        for p in pos {
            lo = Vec3::new(lo.x.min(p.x), lo.y.min(p.y), lo.z.min(p.z));
            hi = Vec3::new(hi.x.max(p.x), hi.y.max(p.y), hi.z.max(p.z));
        }
        // An extent that overflows (particles near ±1e308) is treated as none: the cell doubling
        // below must reach a finite size.
        if n == 0 || !lo.is_finite() || !hi.is_finite() || !(hi - lo).is_finite() {
            lo = Vec3::ZERO;
            hi = Vec3::ZERO;
        }
        let min_cell = min_cell.max(1e-300);
        let per = [0, 1, 2].map(|k| periodic.axis(k).filter(|(a, b)| b - a >= 3.0 * min_cell));
        for (k, a) in per.iter().enumerate() {
            if let Some((a, b)) = *a {
                lo[k] = a;
                hi[k] = b;
            }
        }
        let ext = hi - lo;
        let max_cells = (8 * n).max(64) as f64;
        let mut cell = min_cell;
        loop {
            let d = [0, 1, 2].map(|k| match per[k] {
                Some(_) => (ext[k] / cell).floor().max(3.0),
                None => (ext[k] / cell).floor() + 1.0,
            });
            // Periodic axes cannot coarsen below three cells, so stop once they are all there is.
            let coarsest = (0..3).all(|k| per[k].is_some() && d[k] <= 3.0);
            if d[0] * d[1] * d[2] <= max_cells || coarsest {
                self.dims = d.map(|x| x as usize);
                break;
            }
            cell *= 2.0;
        }
        self.origin = lo;
        self.wraps = per.map(|p| p.is_some());
        self.inv_cell = Vec3::from([0, 1, 2].map(|k| match per[k] {
            Some(_) => self.dims[k] as f64 / ext[k],
            None => 1.0 / cell,
        }));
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
        let d = p - self.origin;
        let r = Vec3::new(d.x * self.inv_cell.x, d.y * self.inv_cell.y, d.z * self.inv_cell.z);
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

    /// The cell coordinates next to `c` along axis `k` (itself included), wrapped on a periodic
    /// axis, and how many there are.
    #[inline]
    fn neighbours(&self, k: usize, c: usize) -> ([usize; 3], usize) {
        let n = self.dims[k];
        if self.wraps[k] {
            ([(c + n - 1) % n, c, (c + 1) % n], 3)
        } else {
            let mut out = [0; 3];
            let mut m = 0;
            for x in c.saturating_sub(1)..=(c + 1).min(n - 1) {
                out[m] = x;
                m += 1;
            }
            (out, m)
        }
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
    pub fn for_each_candidate_pair(&self, f: impl FnMut(usize, usize)) {
        self.for_each_candidate_pair_from(0..self.cell_of.len(), f)
    }

    /// [`CellGrid::for_each_candidate_pair`] for the pairs whose lower index is in `first`, in
    /// increasing order of it (so ranges can be searched on different threads).
    pub fn for_each_candidate_pair_from(&self, first: std::ops::Range<usize>, mut f: impl FnMut(usize, usize)) {
        let [nx, ny, _] = self.dims;
        let first = first.start.min(self.cell_of.len())..first.end.min(self.cell_of.len());
        for (i, &ci) in self.cell_of[first.clone()].iter().enumerate() {
            let i = i + first.start;
            let ci = ci as usize;
            let xs = self.neighbours(0, ci % nx);
            let ys = self.neighbours(1, (ci / nx) % ny);
            let zs = self.neighbours(2, ci / (nx * ny));
            for &z in &zs.0[..zs.1] {
                for &y in &ys.0[..ys.1] {
                    for &x in &xs.0[..xs.1] {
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
    fn positions_whose_extent_overflows_are_gridded_not_looped_on() {
        // hi − lo overflows to infinity; the cell doubling used to chase it for ever.
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let pos = [
                Vec3::new(-1e308, 0.0, 0.0),
                Vec3::new(1e308, 0.0, 0.0),
                Vec3::new(1e308, 1e-3, 0.0),
            ];
            let mut g = CellGrid::default();
            g.build(&pos, 1e-3, &Periodic::NONE);
            let mut pairs = Vec::new();
            g.for_each_candidate_pair(|i, j| pairs.push((i.min(j), i.max(j))));
            let _ = tx.send(pairs);
        });
        let pairs = rx
            .recv_timeout(std::time::Duration::from_secs(10))
            .expect("build returns");
        // Every particle lands in a cell; the close pair is still a candidate.
        assert!(pairs.contains(&(1, 2)), "{pairs:?}");
    }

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
        g.build(&pos, range, &Periodic::NONE);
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
        // Periodic along y over [0, 1): pairs across the seam by their shortest image.
        let per = Periodic::y(0.0, 1.0).unwrap();
        g.build(&pos, range, &per);
        let mut found_p = Vec::new();
        g.for_each_candidate_pair(|i, j| {
            if per.min_image(pos[j] - pos[i]).norm() < range {
                found_p.push((i, j));
            }
        });
        found_p.sort();
        let mut brute_p = Vec::new();
        for i in 0..pos.len() {
            for j in i + 1..pos.len() {
                if per.min_image(pos[j] - pos[i]).norm() < range {
                    brute_p.push((i, j));
                }
            }
        }
        assert!(brute_p.len() > brute.len(), "the seam adds pairs");
        assert_eq!(found_p, brute_p);
        // Three cells exactly: every cell's neighbours are the whole axis, each pair once.
        let per3 = Periodic::y(0.0, 3.0 * range).unwrap();
        let pos3: Vec<Vec3> = pos.iter().map(|p| Vec3::new(p.x, p.y * 3.0 * range, p.z)).collect();
        g.build(&pos3, range, &per3);
        let mut found3 = Vec::new();
        g.for_each_candidate_pair(|i, j| {
            if per3.min_image(pos3[j] - pos3[i]).norm() < range {
                found3.push((i, j));
            }
        });
        let n3 = found3.len();
        found3.sort();
        found3.dedup();
        assert_eq!(found3.len(), n3, "no pair twice");
        let brute3 = (0..pos3.len())
            .flat_map(|i| (i + 1..pos3.len()).map(move |j| (i, j)))
            .filter(|&(i, j)| per3.min_image(pos3[j] - pos3[i]).norm() < range)
            .count();
        assert_eq!(n3, brute3);
        // A far-away escaped particle must not blow up the grid.
        let mut pos2 = pos.clone();
        pos2.push(Vec3::new(1e9, 0.0, 0.0));
        g.build(&pos2, range, &Periodic::NONE);
        assert!(g.cell_start.len() <= 8 * pos2.len() + 1);
    }
}
