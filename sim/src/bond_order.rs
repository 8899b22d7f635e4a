//! The bonds' storage order, and the order their loads are summed in.
//!
//! Bonds are kept sorted by their particles' storage slots, re-sorted with the particles, so the
//! bond step reads particle state nearly in storage order; in formation order (by particle ids,
//! which a fill hands out with no relation to position) every read was a cache miss. Each bond
//! keeps its rank in formation order, and each particle adds its bonds' loads in rank order (a
//! per-particle list of its bonds), so every sum, and so every bit of a run, is what it is with
//! the bonds in formation order; the thread count does not change it either. Checkpoints hold the
//! bonds in formation order.

use crate::bond::Bond;
use crate::particles::Particles;
use crate::vec3::Vec3;

/// A list entry whose bond broke.
const GONE: u32 = u32::MAX;

/// The bonds' ranks, the id → slot table and the per-particle lists (crate internal).
#[derive(Debug, Clone, Default)]
pub(crate) struct BondOrder {
    /// Per bond (parallel to the bonds): its place in formation order, compared only.
    rank: Vec<u64>,
    /// The rank the next bond formed gets.
    next_rank: u64,
    /// id → storage slot, for `slot_layout`.
    slot: Vec<u32>,
    /// The [`Particles::layout`] `slot` was built for (0: none).
    slot_layout: u64,
    /// Whether the bonds are in slot order for `slot_layout` and `ends`, `start` and `entries`
    /// are theirs.
    ready: bool,
    /// Per bond, the slots of its particles `i` and `j`: read in order, where the id → slot
    /// table would be read at random.
    ends: Vec<[u32; 2]>,
    /// Per particle slot k, its bonds are `entries[start[k]..start[k + 1]]`, in rank order, each
    /// `bond index << 1 | end` (end 0: the particle is the bond's lower-id end `i`, 1: `j`), or
    /// [`GONE`] for a bond broken since the lists were built.
    start: Vec<u32>,
    entries: Vec<u32>,
}

impl BondOrder {
    /// The order of `n` bonds given in formation order (as a checkpoint holds them).
    pub(crate) fn in_formation_order(n: usize) -> Self {
        BondOrder {
            rank: (0..n as u64).collect(),
            next_rank: n as u64,
            ..BondOrder::default()
        }
    }

    /// Per bond, the storage slots of its particles `i` and `j`. Needs [`BondOrder::prepare`].
    pub(crate) fn ends(&self) -> &[[u32; 2]] {
        debug_assert!(self.ready);
        &self.ends
    }

    /// Notes bonds appended to `bonds` since the last call (already in formation order among
    /// themselves): they rank after every existing one.
    pub(crate) fn formed(&mut self, bonds: &[Bond]) {
        let added = bonds.len() - self.rank.len();
        if added > 0 {
            self.rank.extend(self.next_rank..self.next_rank + added as u64);
            self.rank.shrink_to_fit();
            self.next_rank += added as u64;
            self.ready = false;
        }
    }

    /// Brings the slot table up to `p`'s storage order and, if either changed, sorts `bonds` by
    /// their particles' slots and lists each particle's bonds.
    pub(crate) fn prepare(&mut self, bonds: &mut [Bond], p: &Particles) {
        if self.slot_layout != p.layout {
            // A serial pass over every particle: done per storage order, not per step.
            self.slot = p.id_slots();
            self.slot_layout = p.layout;
            self.ready = false;
        }
        if self.ready {
            return;
        }
        debug_assert_eq!(bonds.len(), self.rank.len());
        let slot = &self.slot;
        // Unique per bond (a pair bonds once), so the unstable sort is deterministic.
        let mut keys: Vec<(u64, u32)> = bonds
            .iter()
            .enumerate()
            .map(|(k, b)| {
                let (si, sj) = (slot[b.i as usize] as u64, slot[b.j as usize] as u64);
                ((si.min(sj) << 32) | si.max(sj), k as u32)
            })
            .collect();
        #[cfg(test)]
        let keep = formation_order_kept();
        #[cfg(not(test))]
        let keep = false;
        if !keep && !keys.windows(2).all(|w| w[0].0 < w[1].0) {
            keys.sort_unstable();
            let mut from: Vec<u32> = keys.into_iter().map(|(_, k)| k).collect();
            permute_in_place(bonds, &mut self.rank, &mut from);
        }
        self.list(bonds, p.len());
        self.ready = true;
    }

    /// Builds `start`/`entries` for `bonds` (in slot order) on `n` particles.
    fn list(&mut self, bonds: &[Bond], n: usize) {
        assert!(bonds.len() < 1 << 31, "more than 2³¹ bonds");
        let slot = &self.slot;
        self.ends = bonds.iter().map(|b| [slot[b.i as usize], slot[b.j as usize]]).collect();
        let mut start = vec![0u32; n + 1];
        for &[i, j] in &self.ends {
            start[i as usize + 1] += 1;
            start[j as usize + 1] += 1;
        }
        for k in 0..n {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut entries = vec![0u32; 2 * bonds.len()];
        for (k, ij) in self.ends.iter().enumerate() {
            for (end, &s) in ij.iter().enumerate() {
                let s = &mut fill[s as usize];
                entries[*s as usize] = (k as u32) << 1 | end as u32;
                *s += 1;
            }
        }
        let rank = &self.rank;
        for k in 0..n {
            entries[start[k] as usize..start[k + 1] as usize].sort_unstable_by_key(|&e| rank[(e >> 1) as usize]);
        }
        (self.start, self.entries) = (start, entries);
    }

    /// Keeps the bonds for which `keep(k)` holds (order kept) with their ranks, for particles
    /// being removed: their storage order changes with it, so the lists are rebuilt at the next
    /// [`BondOrder::prepare`].
    pub(crate) fn retain(&mut self, bonds: &mut Vec<Bond>, mut keep: impl FnMut(usize) -> bool) {
        let mut kept = 0;
        for k in 0..bonds.len() {
            if keep(k) {
                bonds[kept] = bonds[k];
                self.rank[kept] = self.rank[k];
                kept += 1;
            }
        }
        bonds.truncate(kept);
        self.rank.truncate(kept);
        self.ready = false;
    }

    /// Removes the bonds `broken` (indices in increasing order, already
    /// [`BondOrder::mark_gone`]) from a prepared order: the last bond takes each one's place (so a
    /// break costs its two lists, not a pass over every bond; the storage order matters to no sum).
    pub(crate) fn remove(&mut self, bonds: &mut Vec<Bond>, broken: &[usize]) {
        debug_assert!(self.ready);
        for &k in broken.iter().rev() {
            let last = bonds.len() - 1;
            if k != last {
                for (end, s) in self.ends[last].into_iter().enumerate() {
                    let e = end as u32;
                    self.rename(s, (last as u32) << 1 | e, (k as u32) << 1 | e);
                }
            }
            bonds.swap_remove(k);
            self.rank.swap_remove(k);
            self.ends.swap_remove(k);
        }
    }

    /// Replaces entry `from` in particle slot `s`'s list by `to`.
    fn rename(&mut self, s: u32, from: u32, to: u32) {
        let list = &mut self.entries[self.start[s as usize] as usize..self.start[s as usize + 1] as usize];
        if let Some(e) = list.iter_mut().find(|e| **e == from) {
            *e = to;
        }
    }

    /// The place in formation order of bond `k`.
    pub(crate) fn rank(&self, k: usize) -> u64 {
        self.rank[k]
    }

    /// `bonds` in formation order (for a checkpoint).
    pub(crate) fn formation_order(&self, bonds: &[Bond]) -> Vec<Bond> {
        let mut order: Vec<usize> = (0..bonds.len()).collect();
        order.sort_unstable_by_key(|&k| self.rank[k]);
        order.into_iter().map(|k| bonds[k]).collect()
    }

    /// Panics unless every bond is listed once under each of its particles, with the right end,
    /// and every list is in rank order (tests).
    #[cfg(test)]
    pub(crate) fn check(&self, bonds: &[Bond]) {
        assert!(self.ready && self.ends.len() == bonds.len() && self.rank.len() == bonds.len());
        let mut seen = vec![0u8; bonds.len()];
        for k in 0..self.start.len() - 1 {
            let list = &self.entries[self.start[k] as usize..self.start[k + 1] as usize];
            let live: Vec<u32> = list.iter().copied().filter(|&e| e != GONE).collect();
            for &e in &live {
                let (b, end) = ((e >> 1) as usize, (e & 1) as usize);
                assert_eq!(self.ends[b][end] as usize, k, "bond {b} listed under slot {k}");
                let id = if end == 0 { bonds[b].i } else { bonds[b].j };
                assert_eq!(self.slot[id as usize] as usize, k, "bond {b}'s end {end}");
                seen[b] += 1;
            }
            assert!(live
                .windows(2)
                .all(|w| self.rank[(w[0] >> 1) as usize] < self.rank[(w[1] >> 1) as usize]));
        }
        assert!(seen.iter().all(|&s| s == 2), "a bond not listed under both ends");
    }

    /// Heap bytes held.
    pub(crate) fn memory_bytes(&self) -> usize {
        use core::mem::size_of;
        self.rank.capacity() * size_of::<u64>()
            + self.ends.capacity() * size_of::<[u32; 2]>()
            + (self.slot.capacity() + self.start.capacity() + self.entries.capacity()) * size_of::<u32>()
    }

    /// Adds to particles `lo..lo + force.len()` (radii `radius`, all particles') the loads of
    /// their bonds' last advance, in rank order, but for bonds [`BondOrder::mark_gone`]. Each load
    /// is worked out here, at each end, from the bond's state (no per-bond scratch of loads:
    /// 72 B a bond, and the same bits). Needs [`BondOrder::prepare`] since the storage order or
    /// the bonds last changed.
    pub(crate) fn apply(&self, bonds: &[Bond], radius: &[f64], lo: usize, force: &mut [Vec3], torque: &mut [Vec3]) {
        debug_assert!(self.ready);
        for (k, (f, t)) in force.iter_mut().zip(torque.iter_mut()).enumerate() {
            let (a, b) = (self.start[lo + k] as usize, self.start[lo + k + 1] as usize);
            for &e in &self.entries[a..b] {
                if e == GONE {
                    continue;
                }
                let bond = &bonds[(e >> 1) as usize];
                if e & 1 == 0 {
                    *f += bond.force();
                } else {
                    *f -= bond.force();
                }
                *t += bond.torque_on(e & 1, radius[lo + k]);
            }
        }
    }

    /// Takes the bonds `broken` out of the lists, so [`BondOrder::apply`] leaves their loads out;
    /// [`BondOrder::remove`] then removes them.
    pub(crate) fn mark_gone(&mut self, broken: &[usize]) {
        debug_assert!(self.ready);
        for &k in broken {
            for (end, s) in self.ends[k].into_iter().enumerate() {
                self.rename(s, (k as u32) << 1 | end as u32, GONE);
            }
        }
    }
}

/// Puts `from[k]`'s bond and rank at place k, cycle by cycle (a copy of the bonds would double
/// their memory for the moment: 141 MB on the study's bin). Uses up `from`.
fn permute_in_place(bonds: &mut [Bond], rank: &mut [u64], from: &mut [u32]) {
    const DONE: u32 = u32::MAX;
    for start in 0..from.len() {
        if from[start] == DONE {
            continue;
        }
        let (bond, r) = (bonds[start], rank[start]);
        let mut at = start;
        loop {
            let src = from[at] as usize;
            from[at] = DONE;
            if src == start {
                (bonds[at], rank[at]) = (bond, r);
                break;
            }
            (bonds[at], rank[at]) = (bonds[src], rank[src]);
            at = src;
        }
    }
}

/// Tests' switch: leave the bonds in formation order (the lists are still built), as they were
/// stored before [`BondOrder`]; every bit must be the same either way.
#[cfg(test)]
static FORMATION_ORDER: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

#[cfg(test)]
fn formation_order_kept() -> bool {
    FORMATION_ORDER.load(std::sync::atomic::Ordering::Relaxed)
}

#[cfg(test)]
mod tests {
    use super::FORMATION_ORDER;
    use crate::bond::{Bond, BondContactRadius, BondParams, BrokenBond};
    use crate::generate::Rng;
    use crate::lattice_bed::LatticeBed;
    use crate::output::checkpoint::checkpoint_bytes;
    use std::sync::atomic::Ordering;

    /// A bonded lattice bed with ids shuffled (as a fill gives them), weak enough that its own
    /// weight breaks bonds, re-sorted every 40 steps, some particles removed halfway. Returns the
    /// final checkpoint, every break in step order, and the share of consecutive bonds in slot order.
    fn sagging(threads: usize) -> (Vec<u8>, Vec<BrokenBond>, f64) {
        let mut bed = LatticeBed::anchor([10, 10, 6]);
        bed.threads = threads;
        let mut at = bed.lattice();
        let mut rng = Rng::new(3);
        for k in (1..at.len()).rev() {
            at.swap(k, ((rng.uniform() * (k + 1) as f64) as usize).min(k));
        }
        let mut sim = bed
            .build_from_with(&at, |t, o| {
                o.sort_every = 40;
                t.set_bond(
                    0,
                    0,
                    BondParams::new(1e8, 1e8, 150.0, 150.0).with_contact_radius(BondContactRadius::Scale(1.4)),
                )
            })
            .unwrap();
        let mut breaks = Vec::new();
        for step in 0..600 {
            if step == 300 {
                assert!(sim.retain_particles(|id, _| id % 29 != 0) > 0);
            }
            sim.step().unwrap();
            sim.check_bond_order();
            breaks.extend_from_slice(sim.bonds_broken_last_step());
        }
        let slot = sim.particles().id_slots();
        let keys: Vec<(u32, u32)> = sim
            .bonds()
            .iter()
            .map(|b| {
                let (i, j) = b.ids();
                let (a, b) = (slot[i as usize], slot[j as usize]);
                (a.min(b), a.max(b))
            })
            .collect();
        let ascending = keys.windows(2).filter(|w| w[0] < w[1]).count();
        (
            checkpoint_bytes(&sim),
            breaks,
            ascending as f64 / (keys.len() - 1) as f64,
        )
    }

    /// The in-place permutation puts every bond and rank where a copy would, for random
    /// permutations with cycles of every length (fixed points included).
    #[test]
    fn the_in_place_permutation_is_the_copy() {
        let mut rng = Rng::new(11);
        for n in [0usize, 1, 2, 7, 1000] {
            let mut from: Vec<u32> = (0..n as u32).collect();
            for k in (1..n).rev() {
                from.swap(k, ((rng.uniform() * (k + 1) as f64) as usize).min(k));
            }
            let bonds: Vec<Bond> = (0..n as u32)
                .map(|k| Bond::new(k, k + 1, crate::vec3::Vec3::new(1.0, 0.0, 0.0), k as f64))
                .collect();
            let rank: Vec<u64> = (0..n as u64).map(|k| 3 * k).collect();
            let want: Vec<(Bond, u64)> = from.iter().map(|&k| (bonds[k as usize], rank[k as usize])).collect();
            let (mut b, mut r, mut f) = (bonds.clone(), rank.clone(), from.clone());
            super::permute_in_place(&mut b, &mut r, &mut f);
            let got: Vec<(Bond, u64)> = b.into_iter().zip(r).collect();
            assert!(got == want, "{n} bonds");
        }
    }

    /// Bonds sorted by slot give the bits of bonds in formation order: the same checkpoint (which
    /// holds every particle, contact and bond) and the same breaks in the same order, on one
    /// thread and on two, through re-sorts, breaks and removed particles; and the lists stay
    /// whole through every step's breaks.
    #[test]
    fn bonds_in_slot_order_give_the_bits_of_formation_order() {
        for threads in [1, 2] {
            FORMATION_ORDER.store(true, Ordering::Relaxed);
            let (kept, kept_breaks, kept_ascending) = sagging(threads);
            FORMATION_ORDER.store(false, Ordering::Relaxed);
            let (sorted, sorted_breaks, ascending) = sagging(threads);
            assert!(
                kept_ascending < 0.6 && ascending > 0.7,
                "{threads} threads: the bonds were not re-ordered ({kept_ascending}, {ascending} in slot order)"
            );
            assert!(kept_breaks.len() > 100, "{} breaks", kept_breaks.len());
            assert!(kept_breaks == sorted_breaks, "{threads} threads: the breaks differ");
            assert!(kept == sorted, "{threads} threads: the checkpoints differ");
        }
    }
}
