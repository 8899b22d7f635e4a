//! Particle–particle contacts: the Verlet (skin) pair list with its contact history, and the force
//! loop over it — on one thread or several, with results identical bit for bit for every thread
//! count.
//!
//! Why identical: a particle's force is its pair contributions added in pair-list order. The list
//! is sorted by (a, b), so with the particles cut into contiguous index ranges (one per thread),
//! the contributions to a particle of range r arrive in the order: pairs whose other end lies in a
//! lower range, then pairs inside r, then pairs reaching into a higher range. The few pairs that
//! cross ranges are evaluated first into a buffer; each thread then adds, for its own particles
//! only, the lower-range crossings, its inner pairs (evaluated and added directly, the plain loop)
//! and its upper-range crossings — the same additions in the same order as one thread makes.

use crate::team::Team;
use std::time::Instant;

use crate::contact::RollingModel;
use crate::contact::{epsd_rolling_torque, hertz_mindlin, sjkr_area, ContactHistory, ContactInput, ContactOptions};
use crate::material::{cutoff_cbrt, MaterialTable, PairParams};
use crate::neighbour::CellGrid;
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::vec3::Vec3;

/// A history seen from the other body: the tangential spring and rolling moment change sign.
/// The list keeps histories oriented from its lower storage index to the higher (so the hot loop
/// needs no reordering); carried and exported ones from the lower id to the higher.
#[inline]
pub(crate) fn oriented(h: ContactHistory, flip: bool) -> ContactHistory {
    if flip {
        ContactHistory {
            shear: -h.shear,
            rolling: -h.rolling,
        }
    } else {
        h
    }
}

/// Contact key of an id pair: lower id in the high half.
#[inline]
pub(crate) fn pair_key(a: u32, b: u32) -> u64 {
    ((a.min(b) as u64) << 32) | a.max(b) as u64
}

/// Whether any of `pos` is more than √`lim2` (or NaN) from its `refs` entry.
fn any_moved(pos: &[Vec3], refs: &[Vec3], lim2: f64, team: Option<&Team>, periodic: &Periodic) -> bool {
    // A NaN displacement forces a rebuild too.
    let moved = |p: &Vec3, q: &Vec3| {
        let d2 = periodic.min_image(*p - *q).norm2();
        d2 > lim2 || d2.is_nan()
    };
    match team {
        None => pos.iter().zip(refs).any(|(p, q)| moved(p, q)),
        Some(team) => {
            let chunk = team.chunk(pos.len());
            let ranges = pos.chunks(chunk).zip(refs.chunks(chunk)).collect();
            team.map(ranges, |_, (p, q): (&[Vec3], &[Vec3])| {
                p.iter().zip(q).any(|(p, q)| moved(p, q))
            })
            .contains(&true)
        }
    }
}

/// Particle–particle contact storage: a Verlet (skin) pair list with the history of every entry
/// kept alongside it (no hashing per pair and step), plus the contacts carried over by id pair
/// while the list is invalid (after re-sorting, removal, checkpoint import). The contacts are
/// always `carry` ∪ the active list entries; one of the two is empty.
///
/// The list has two levels. The outer list holds the pairs within range + skin, searched on the
/// cell grid; the evaluated list ([`PairList::pairs`]) holds those of the outer within range +
/// a quarter of the skin, refilled from the outer (a linear pass, histories merged over) once
/// a particle has moved an eighth of the skin, while the outer lasts until one has moved 3/8 of
/// it. In a resting bed about half the entries of a one-level list are apart, and each costs a
/// distance test per step; the inner list drops most. The force sums do not change: both lists
/// are sorted, so the pairs in contact are met in the same order. A scene whose outer list
/// lasted fewer than [`TWO_LEVEL_MIN_STEPS`] evaluations uses one level (inner skin = skin).
/// Reference positions of a list and the squared displacement (m²) beyond which it is stale.
pub(crate) type Reference<'a> = Option<(&'a [Vec3], f64)>;

/// A two-level list pays when its outer list lasts at least this many evaluations; a faster
/// scene uses one level.
pub(crate) const TWO_LEVEL_MIN_STEPS: u64 = 40;

/// Whether lists may have two levels (a test can force one; the bits are the same).
fn two_level_allowed() -> bool {
    #[cfg(test)]
    if tests::ONE_LEVEL.load(std::sync::atomic::Ordering::Relaxed) {
        return false;
    }
    true
}

/// Whether a rebuild of a valid list carries its histories by id pair, as after a re-sort (a
/// test can force it; the particles' bits are the same).
fn carry_always() -> bool {
    #[cfg(test)]
    if tests::CARRY.load(std::sync::atomic::Ordering::Relaxed) {
        return true;
    }
    false
}

/// What the pair list needs before the next evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Stale {
    /// Nothing: no pair can have come into range.
    Fresh,
    /// A refill of the evaluated list from the outer list.
    Inner,
    /// A new grid search.
    Outer,
}

#[derive(Debug, Clone, Default)]
pub(crate) struct PairList {
    /// Candidate pairs (a < b, storage indices), sorted: the force sums then depend only on the
    /// storage order and the interacting pairs, not on when the list was built.
    pub(crate) pairs: Vec<(u32, u32)>,
    /// History per entry (default when not in contact).
    /// Tangential spring per entry (zero when not in contact).
    pub(crate) shear: Vec<Vec3>,
    /// Elastic rolling moment per entry (EPSD only; stays zero with type A, and is then never
    /// read or written by the force loop: half the history traffic saved).
    pub(crate) rolling: Vec<Vec3>,
    /// Entry in contact at the last evaluation.
    pub(crate) active: Vec<bool>,
    /// ∛R* per entry when the scene has JKR pairs (empty otherwise): the cut-off reach and the
    /// contact law need it at every step, the radii change only with a rebuild.
    cbrt: Vec<f64>,
    pub(crate) n_active: usize,
    /// Positions at the last fill of `pairs`.
    ref_pos: Vec<Vec3>,
    /// Interaction range the list was built for (m), skin excluded.
    built_range: f64,
    /// Skin the list was built with (m).
    built_skin: f64,
    /// Skin of `pairs` (m): `built_skin` / 4, or `built_skin` (one level).
    inner_skin: f64,
    /// The outer list: candidate pairs within range + skin at the last grid search, sorted.
    outer: Vec<(u32, u32)>,
    /// Positions at the last grid search.
    outer_pos: Vec<Vec3>,
    /// Evaluations since the last grid search.
    outer_age: u64,
    valid: bool,
    /// (key, history) sorted by key, waiting for the next build.
    pub(crate) carry: Vec<(u64, ContactHistory)>,
    /// Per thread block: the crossing pairs' contributions of the current evaluation (scratch).
    cross: Vec<Vec<(u32, u32, Contribution)>>,
    /// Packed particle state of the current evaluation (scratch).
    hot: Vec<Hot>,
    /// Counts the fills of `pairs` (a new list each).
    version: u64,
    /// How the threads share the list.
    balance: Balance,
    /// [`crate::particles::Particles::layout`] of the radii, masses and materials in `hot`.
    hot_layout: Option<u64>,
    /// `hot` holds the current positions and velocities too (the drift wrote them): the next
    /// evaluation need not pack.
    hot_fresh: bool,
}

impl PairList {
    /// Moves the active contacts into `carry` (keyed by the ids of the current storage order) and
    /// empties the list.
    pub(crate) fn invalidate(&mut self, ids: &[u32]) {
        if self.valid {
            for (k, &(a, b)) in self.pairs.iter().enumerate() {
                if self.active[k] {
                    let (ia, ib) = (ids[a as usize], ids[b as usize]);
                    self.carry.push((pair_key(ia, ib), oriented(self.history(k), ia > ib)));
                }
            }
            self.carry.sort_unstable_by_key(|x| x.0);
        }
        self.pairs.clear();
        self.shear.clear();
        self.rolling.clear();
        self.active.clear();
        self.cbrt.clear();
        self.n_active = 0;
        self.valid = false;
    }

    /// For the drift: the reference positions of the evaluated list and the squared displacement
    /// (m²) beyond which it must be refilled, when it is valid; and the packed state to write the new positions
    /// and velocities into when the rest of it is still that of `layout` with `n` particles
    /// (then call [`PairList::mark_fresh`]).
    pub(crate) fn drift_views(&mut self, layout: u64, n: usize) -> (Reference<'_>, Option<&mut [Hot]>) {
        let lim = self.inner_limit2();
        let refs = self.valid.then_some((&self.ref_pos[..], lim));
        let hot = (self.hot.len() == n && self.hot_layout == Some(layout)).then_some(&mut self.hot[..]);
        (refs, hot)
    }

    /// The squared displacement (m²) after which the evaluated list needs a refill: half its skin.
    fn inner_limit2(&self) -> f64 {
        0.25 * self.inner_skin * self.inner_skin
    }

    /// The drift wrote the current positions and velocities into the packed state.
    pub(crate) fn mark_fresh(&mut self) {
        self.hot_fresh = true;
    }

    /// Whether the evaluated list may miss a pair within `range` of each other now, and if so
    /// whether the outer list still holds every such pair; `moved` is the result of the
    /// displacement check against [`PairList::drift_views`]' reference when the caller already made it.
    pub(crate) fn stale(
        &self,
        pos: &[Vec3],
        range: f64,
        skin: f64,
        moved: Option<bool>,
        team: Option<&Team>,
        periodic: &Periodic,
    ) -> Stale {
        if !self.valid || pos.len() != self.ref_pos.len() || range > self.built_range || skin != self.built_skin {
            return Stale::Outer;
        }
        if !moved.unwrap_or_else(|| any_moved(pos, &self.ref_pos, self.inner_limit2(), team, periodic)) {
            return Stale::Fresh;
        }
        // The outer list holds every pair within range + inner skin while no particle has moved
        // (skin − inner skin)/2 since the search.
        let outer = 0.5 * (self.built_skin - self.inner_skin);
        if outer > 0.0 && !any_moved(pos, &self.outer_pos, outer * outer, team, periodic) {
            Stale::Inner
        } else {
            Stale::Outer
        }
    }

    /// Rebuilds the list for pairs within `range + skin` by a grid search, carrying the history
    /// over by id pair; `jkr_radius` (the radii, when the scene has JKR pairs) also caches each
    /// entry's ∛R*.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn rebuild(
        &mut self,
        grid: &mut CellGrid,
        pos: &[Vec3],
        ids: &[u32],
        jkr_radius: Option<&[f64]>,
        range: f64,
        skin: f64,
        periodic: &Periodic,
        team: Option<&Team>,
    ) {
        // One level for a scene whose last outer list did not last (flowing fast).
        let two_level = (!self.valid || self.outer_age >= TWO_LEVEL_MIN_STEPS) && two_level_allowed();
        #[cfg(test)]
        tests::SEARCHES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        // A list still valid in this storage order keeps its histories for the refill below,
        // which merges them by entry in one pass. Only a re-sort or a removal (which invalidated
        // the list) makes them go by id pair through `carry`: on a study-sized bed, carrying
        // every rebuild's histories so took half a second, on one thread, per rebuild.
        if !self.valid || carry_always() {
            self.invalidate(ids);
        }
        let reach = range + skin;
        let reach2 = reach * reach;
        grid.build(pos, reach, periodic);
        let grid = &*grid;
        // The pairs whose first particle is in `first`, sorted: ranges searched apart and
        // concatenated in order give the one sorted list.
        let search = |first: std::ops::Range<usize>, pairs: &mut Vec<(u32, u32)>| {
            grid.for_each_candidate_pair_from(first, |a, b| {
                let d2 = periodic.min_image(pos[b] - pos[a]).norm2();
                // NaN pairs are kept: the force loop rejects them and the NaN check reports them.
                if d2 < reach2 || d2.is_nan() {
                    pairs.push((a as u32, b as u32));
                }
            });
            pairs.sort_unstable();
        };
        self.outer.clear();
        match team {
            Some(team) if team.threads() > 1 => {
                let chunk = team.chunk(pos.len());
                let ranges = (0..team.threads()).map(|r| r * chunk..(r + 1) * chunk).collect();
                let found = team.map(ranges, |_, first| {
                    let mut v = Vec::new();
                    search(first, &mut v);
                    v
                });
                self.outer.extend(found.into_iter().flatten());
            }
            _ => search(0..pos.len(), &mut self.outer),
        }
        self.outer_pos.clear();
        self.outer_pos.extend_from_slice(pos);
        self.outer_age = 0;
        self.built_range = range;
        self.built_skin = skin;
        self.inner_skin = if two_level { 0.25 * skin } else { skin };
        self.refill(pos, jkr_radius, periodic);
        if !self.carry.is_empty() {
            let carry = &self.carry;
            // Entries `pairs` with their block of histories: a search each in `carry`,
            // independent of the others, so the threads share them.
            let lookup = |pairs: &[(u32, u32)], hist: &mut Hist<'_>| {
                for (k, &(a, b)) in pairs.iter().enumerate() {
                    let (ia, ib) = (ids[a as usize], ids[b as usize]);
                    if let Ok(x) = carry.binary_search_by_key(&pair_key(ia, ib), |c| c.0) {
                        let h = oriented(carry[x].1, ia > ib);
                        hist.shear[k] = h.shear;
                        hist.rolling[k] = h.rolling;
                        // Marked in contact so the evaluation resets the history if it has ended.
                        hist.active[k] = true;
                    }
                }
            };
            let np = self.pairs.len();
            let threads = team.map_or(1, Team::threads);
            let chunk = np.div_ceil(threads).max(1);
            let bounds: Vec<usize> = (0..=threads).map(|r| (r * chunk).min(np)).collect();
            let parts = blocks(
                &mut self.shear,
                &mut self.rolling,
                &mut self.active,
                &self.cbrt,
                &bounds,
            );
            let pairs = &self.pairs;
            match team {
                Some(team) if threads > 1 => {
                    let ranges = parts.into_iter().zip(bounds.windows(2)).collect();
                    team.map(ranges, |_, (mut hist, w): (Hist<'_>, &[usize])| {
                        lookup(&pairs[w[0]..w[1]], &mut hist)
                    });
                }
                _ => parts.into_iter().for_each(|mut hist| lookup(pairs, &mut hist)),
            }
        }
        // Carried contacts not in the list are out of range: they end here, as they would have.
        self.carry.clear();
    }

    /// Refills the evaluated list with the outer list's pairs within range + inner skin at
    /// `pos`, merging the histories of the entries both lists hold (both sorted); an entry
    /// dropped is out of range, so its contact ends as it would have at the evaluation.
    pub(crate) fn refill(&mut self, pos: &[Vec3], jkr_radius: Option<&[f64]>, periodic: &Periodic) {
        #[cfg(test)]
        tests::REFILLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let reach = self.built_range + self.inner_skin;
        let reach2 = reach * reach;
        // Fresh vectors (the old ones go at the end): a spare set kept would cost memory.
        let cap = self.pairs.len() + self.pairs.len() / 8 + 16;
        let mut pairs = Vec::with_capacity(cap);
        let mut shear = Vec::with_capacity(cap);
        let mut rolling = Vec::with_capacity(cap);
        let mut active = Vec::with_capacity(cap);
        let mut old = 0;
        let mut n_active = 0;
        for &(a, b) in &self.outer {
            let d2 = periodic.min_image(pos[b as usize] - pos[a as usize]).norm2();
            if !(d2 < reach2 || d2.is_nan()) {
                continue;
            }
            while old < self.pairs.len() && self.pairs[old] < (a, b) {
                old += 1;
            }
            pairs.push((a, b));
            if old < self.pairs.len() && self.pairs[old] == (a, b) {
                shear.push(self.shear[old]);
                rolling.push(self.rolling[old]);
                active.push(self.active[old]);
                n_active += usize::from(self.active[old]);
            } else {
                shear.push(Vec3::ZERO);
                rolling.push(Vec3::ZERO);
                active.push(false);
            }
        }
        (self.pairs, self.shear, self.rolling, self.active) = (pairs, shear, rolling, active);
        self.version += 1;
        self.n_active = n_active;
        self.cbrt.clear();
        if let Some(r) = jkr_radius {
            // The same expression as the contact law's, so the cached root is the same bits.
            self.cbrt.extend(self.pairs.iter().map(|&(a, b)| {
                let (ri, rj) = (r[a as usize], r[b as usize]);
                cutoff_cbrt(ri * rj / (ri + rj))
            }));
        }
        self.ref_pos.clear();
        self.ref_pos.extend_from_slice(pos);
        self.valid = true;
    }

    /// An empty (invalid) list carrying `carry` (sorted by key) to its first build.
    pub(crate) fn with_carry(carry: Vec<(u64, ContactHistory)>) -> Self {
        PairList {
            carry,
            ..PairList::default()
        }
    }

    /// The history of entry `k`.
    pub(crate) fn history(&self, k: usize) -> ContactHistory {
        ContactHistory {
            shear: self.shear[k],
            rolling: self.rolling[k],
        }
    }

    /// Heap bytes held (capacities).
    pub(crate) fn memory_bytes(&self) -> usize {
        use core::mem::size_of;
        self.pairs.capacity() * size_of::<(u32, u32)>()
            + (self.shear.capacity() + self.rolling.capacity()) * size_of::<Vec3>()
            + self.active.capacity()
            + self.cbrt.capacity() * size_of::<f64>()
            + (self.ref_pos.capacity() + self.outer_pos.capacity()) * size_of::<Vec3>()
            + self.outer.capacity() * size_of::<(u32, u32)>()
            + self.hot.capacity() * size_of::<Hot>()
            + self.carry.capacity() * size_of::<(u64, ContactHistory)>()
            + self
                .cross
                .iter()
                .map(|c| c.capacity() * size_of::<(u32, u32, Contribution)>())
                .sum::<usize>()
    }

    /// Number of contacts.
    pub(crate) fn len(&self) -> usize {
        self.carry.len() + self.n_active
    }

    /// Contacts as (key, history), sorted by key.
    pub(crate) fn sorted(&self, ids: &[u32]) -> Vec<(u64, ContactHistory)> {
        let mut v = self.carry.clone();
        for (k, &(a, b)) in self.pairs.iter().enumerate() {
            if self.active[k] {
                let (ia, ib) = (ids[a as usize], ids[b as usize]);
                v.push((pair_key(ia, ib), oriented(self.history(k), ia > ib)));
            }
        }
        v.sort_unstable_by_key(|x| x.0);
        v
    }
}

/// What one pair adds to its two particles (storage indices a < b).
#[derive(Debug, Clone, Copy, Default)]
struct Contribution {
    /// Force on a (b receives the opposite).
    f_a: Vec3,
    /// Torque of the tangential force on a and on b.
    t_a: Vec3,
    t_b: Vec3,
    /// EPSD rolling torque on a (b receives the opposite); zero with type A.
    m_a: Vec3,
    /// Type A rolling-torque magnitudes μr·Fn·arm for a and b.
    roll_a: f64,
    roll_b: f64,
}

/// Force, torque and rolling accumulators of the particles `lo..lo + force.len()`.
struct Acc<'a> {
    lo: usize,
    force: &'a mut [Vec3],
    torque: &'a mut [Vec3],
    roll: &'a mut [f64],
    epsd: bool,
}

impl Acc<'_> {
    #[inline(always)]
    fn add_a(&mut self, a: usize, c: &Contribution) {
        let k = a - self.lo;
        self.force[k] += c.f_a;
        self.torque[k] += c.t_a;
        if self.epsd {
            self.torque[k] += c.m_a;
        }
        self.roll[k] += c.roll_a;
    }

    #[inline(always)]
    fn add_b(&mut self, b: usize, c: &Contribution) {
        let k = b - self.lo;
        self.force[k] -= c.f_a;
        self.torque[k] += c.t_b;
        if self.epsd {
            self.torque[k] -= c.m_a;
        }
        self.roll[k] += c.roll_b;
    }
}

/// The read-only particle arrays of a force evaluation.
#[derive(Clone, Copy)]
pub(crate) struct ParticleView<'a> {
    pub(crate) id: &'a [u32],
    pub(crate) position: &'a [Vec3],
    pub(crate) velocity: &'a [Vec3],
    pub(crate) angular_velocity: &'a [Vec3],
    pub(crate) radius: &'a [f64],
    pub(crate) inv_mass: &'a [f64],
    pub(crate) material: &'a [crate::material::MaterialId],
    /// [`Particles::layout`].
    pub(crate) layout: u64,
}

impl<'a> ParticleView<'a> {
    /// The view of `p`'s arrays with its force, torque (and nothing else) handed out mutably.
    pub(crate) fn split(p: &'a mut Particles) -> (ParticleView<'a>, &'a mut [Vec3], &'a mut [Vec3]) {
        let Particles {
            id,
            position,
            velocity,
            angular_velocity,
            force,
            torque,
            radius,
            inv_mass,
            material,
            layout,
            ..
        } = p;
        (
            ParticleView {
                id,
                position,
                velocity,
                angular_velocity,
                radius,
                inv_mass,
                material,
                layout: *layout,
            },
            force,
            torque,
        )
    }
}

/// Everything a pair evaluation reads.
#[derive(Clone, Copy)]
pub(crate) struct PairCtx<'a> {
    /// The particle state read by the contact law (forces and torques are written separately).
    pub(crate) p: ParticleView<'a>,
    pub(crate) materials: &'a MaterialTable,
    pub(crate) opts: ContactOptions,
    /// Tangential-history increment time (s).
    pub(crate) dt: f64,
    /// Widest JKR cut-off gap of any particle pair in the scene (m, ≥ 0).
    pub(crate) max_gap: f64,
    /// Periodic boundaries: separations are shortest images.
    pub(crate) periodic: Periodic,
}

/// What the contact law reads of one particle, packed together (96 bytes): a pair then touches
/// one or two cache lines per particle instead of one per array.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Hot {
    position: Vec3,
    radius: f64,
    velocity: Vec3,
    inv_mass: f64,
    angular_velocity: Vec3,
    material: crate::material::MaterialId,
}

impl Hot {
    /// Sets the state the drift changes (the rest stays as packed).
    #[inline(always)]
    pub(crate) fn set_motion(&mut self, x: Vec3, v: Vec3, w: Vec3) {
        self.position = x;
        self.velocity = v;
        self.angular_velocity = w;
    }

    /// Packs `p[lo..lo + out.len()]` into `out`.
    fn pack(p: &ParticleView<'_>, lo: usize, out: &mut [Hot]) {
        let r = lo..lo + out.len();
        pack_range(
            out,
            &p.position[r.clone()],
            &p.radius[r.clone()],
            &p.velocity[r.clone()],
            &p.inv_mass[r.clone()],
            &p.angular_velocity[r.clone()],
            &p.material[r],
        )
    }
}

crate::isa::avx2_pass! {
    /// [`Hot::pack`] over slices of equal length.
    fn pack_range(
        out: &mut [Hot],
        x: &[Vec3],
        r: &[f64],
        v: &[Vec3],
        im: &[f64],
        w: &[Vec3],
        m: &[crate::material::MaterialId],
    ) -> () {
        let n = out.len();
        let (x, r, v, im, w, m) = (&x[..n], &r[..n], &v[..n], &im[..n], &w[..n], &m[..n]);
        for k in 0..n {
            out[k] = Hot {
                position: x[k],
                radius: r[k],
                velocity: v[k],
                inv_mass: im[k],
                angular_velocity: w[k],
                material: m[k],
            };
        }
    }
}

/// A block of list entries' histories and flags.
struct Hist<'a> {
    shear: &'a mut [Vec3],
    rolling: &'a mut [Vec3],
    active: &'a mut [bool],
    cbrt: &'a [f64],
}

impl Hist<'_> {
    /// Entry `k` is out of contact: its history goes (EPSD's rolling moment too).
    #[inline(always)]
    fn release<const EPSD: bool>(&mut self, k: usize) {
        if self.active[k] {
            self.shear[k] = Vec3::ZERO;
            if EPSD {
                self.rolling[k] = Vec3::ZERO;
            }
            self.active[k] = false;
        }
    }

    /// Evaluates entry `k` = (a, b), `dist2` = |`d`|² apart, by the scalar law, updates its
    /// history and hands the contact to `sink`; returns 1 when in contact.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn settle<const EPSD: bool>(
        &mut self,
        ctx: &Kernel<'_>,
        k: usize,
        a: usize,
        b: usize,
        d: Vec3,
        dist2: f64,
        sink: &mut impl Sink,
    ) -> usize {
        let mut h = ContactHistory {
            shear: self.shear[k],
            rolling: if EPSD { self.rolling[k] } else { Vec3::ZERO },
        };
        match ctx.contact::<EPSD>(&ctx.hot[a], &ctx.hot[b], d, dist2, &mut h, self.cbrt.get(k)) {
            Some(c) => {
                self.shear[k] = h.shear;
                if EPSD {
                    self.rolling[k] = h.rolling;
                }
                self.active[k] = true;
                sink.put(a, b, &c);
                1
            }
            None => {
                self.release::<EPSD>(k);
                0
            }
        }
    }
}

/// The pair kernel: packed particle state plus the laws.
#[derive(Clone, Copy)]
struct Kernel<'a> {
    hot: &'a [Hot],
    materials: &'a MaterialTable,
    opts: ContactOptions,
    dt: f64,
    /// Widest JKR cut-off gap of any pair in the scene (m, ≥ 0).
    max_gap: f64,
    periodic: Periodic,
}

impl Kernel<'_> {
    /// Evaluates pair (a, b) whose centres are `dist2` apart (squared, `d` from a to b), already
    /// within the scene's widest reach; `None` when they do not interact.
    #[inline(always)]
    fn contact<const EPSD: bool>(
        &self,
        pi: &Hot,
        pj: &Hot,
        d: Vec3,
        dist2: f64,
        hist: &mut ContactHistory,
        cbrt: Option<&f64>,
    ) -> Option<Contribution> {
        let pair = self.materials.pair(pi.material, pj.material)?;
        let (ri, rj) = (pi.radius, pj.radius);
        let sum = ri + rj;
        // Without JKR the reach is the radii sum (the caller's test, for a scene without JKR).
        // Written so a NaN distance is rejected too (the NaN check names it).
        let (jkr_r_eff, r_eff_cbrt) = if pair.gamma == 0.0 {
            if dist2.is_nan() || dist2 >= sum * sum {
                return None;
            }
            (None, 0.0)
        } else {
            let r_eff = ri * rj / sum;
            let r3 = cbrt.map_or_else(|| cutoff_cbrt(r_eff), |&c| c);
            let reach = sum - pair.jkr_cutoff_from_cbrt(r3);
            if dist2.is_nan() || dist2 >= reach * reach {
                return None;
            }
            (Some(r_eff), r3)
        };
        if dist2 == 0.0 {
            return None;
        }
        let dist = dist2.sqrt();
        let inv_m = pi.inv_mass + pj.inv_mass;
        // 1/dist, R* = ri rj/(ri + rj) and m* = 1/(1/mi + 1/mj) from one division.
        let (inv_dist, r_eff, m_eff) = if inv_m > 0.0 {
            let q = 1.0 / (dist * sum * inv_m);
            (q * sum * inv_m, ri * rj * (q * dist * inv_m), q * dist * sum)
        } else {
            (1.0 / dist, ri * rj / sum, f64::INFINITY)
        };
        let r_eff = jkr_r_eff.unwrap_or(r_eff);
        let n = d * inv_dist;
        let overlap = sum - dist;
        // Contact point in the middle of the overlap (or gap).
        let (arm_i, arm_j) = (ri - 0.5 * overlap, rj - 0.5 * overlap);
        let vrel = (pi.velocity + pi.angular_velocity.cross(n * arm_i))
            - (pj.velocity + pj.angular_velocity.cross(n * (-arm_j)));
        let input = ContactInput {
            n,
            overlap,
            r_eff,
            r_eff_cbrt,
            m_eff,
            vrel,
            cohesion_area: if pair.cohesion_k > 0.0 {
                sjkr_area(ri, rj, dist, inv_dist)
            } else {
                0.0
            },
        };
        let out = hertz_mindlin(pair, &input, self.dt, hist, &self.opts)?;
        let tf = n.cross(out.tangential);
        let (mut m, mut roll_i, mut roll_j) = (Vec3::ZERO, 0.0, 0.0);
        match self.opts.rolling {
            RollingModel::Epsd { viscous_damping } if EPSD => {
                // 1/Ir = (1/1.4)(1/(mi Ri²) + 1/(mj Rj²)).
                let inv_ir = (pi.inv_mass / (ri * ri) + pj.inv_mass / (rj * rj)) / 1.4;
                let wr = pi.angular_velocity - pj.angular_velocity;
                m = epsd_rolling_torque(
                    pair,
                    &out,
                    n,
                    r_eff,
                    wr,
                    inv_ir,
                    viscous_damping,
                    self.dt,
                    hist,
                    self.opts.history,
                );
            }
            _ => {
                roll_i = pair.mu_r * out.friction_normal * arm_i;
                roll_j = pair.mu_r * out.friction_normal * arm_j;
            }
        }
        Some(Contribution {
            f_a: out.force,
            t_a: tf * arm_i,
            t_b: tf * arm_j,
            m_a: m,
            roll_a: roll_i,
            roll_b: roll_j,
        })
    }
}

/// The histories and flags (and cached roots, when there are any) cut into pair blocks at
/// `bounds`.
fn blocks<'a>(
    shear: &'a mut [Vec3],
    rolling: &'a mut [Vec3],
    active: &'a mut [bool],
    cbrt: &'a [f64],
    bounds: &[usize],
) -> Vec<Hist<'a>> {
    split_at_bounds(shear, bounds)
        .into_iter()
        .zip(split_at_bounds(rolling, bounds))
        .zip(split_at_bounds(active, bounds))
        .zip(bounds.windows(2))
        .map(|(((shear, rolling), active), w)| Hist {
            shear,
            rolling,
            active,
            cbrt: cbrt.get(w[0]..w[1]).unwrap_or(&[]),
        })
        .collect()
}

/// An entry in contact costs the law's evaluation on top of the walk over the list: about this many
/// entries out of contact. Only the first split of a list rests on it; the measured speeds
/// correct it.
const CONTACT_COST: u32 = 4;

/// Weight of one evaluation's measured speed in a thread's running estimate.
const SPEED_WEIGHT: f64 = 0.1;

/// A block boundary moves only when the balanced one is this fraction of the list away (a new
/// split rescans each block for its first crossing).
const SPLIT_SLACK: f64 = 0.002;

/// How a multi-threaded evaluation cuts the list: particle bounds `pb` (`threads` + 1, first 0,
/// last n), the list entries where each block starts `kb`, and each block's first entry that may
/// cross into a higher block `from` (all but the last block).
#[derive(Debug, Clone, Default)]
struct Split {
    pb: Vec<usize>,
    kb: Vec<usize>,
    from: Vec<usize>,
}

/// The cut of the list between the threads, balanced by each thread's measured speed: a vCPU that
/// runs slower for a while (a shared host's neighbours, frequency) gets a shorter block, not a
/// longer wait for the other. Any cut gives the same bits (each particle's contributions are
/// added in list order, whatever the blocks), so only the speed depends on it.
#[derive(Debug, Clone, Default)]
struct Balance {
    /// (list version, threads, particles) of `prefix`.
    key: (u64, usize, usize),
    /// `prefix[k]`: cost of the entries before k (`np` + 1 values).
    prefix: Vec<u32>,
    /// Each thread's running speed estimate (cost per ns of its block).
    speed: Vec<f64>,
    split: Split,
}

impl Balance {
    /// The split for evaluating list `version`: refreshed for a new list or team, moved when the
    /// speeds call for a boundary more than [`SPLIT_SLACK`] of the list away.
    fn split(&mut self, version: u64, pairs: &[(u32, u32)], active: &[bool], threads: usize, n: usize) -> &Split {
        let key = (version, threads, n);
        let fresh = self.key != key || self.prefix.len() != pairs.len() + 1;
        if fresh {
            self.key = key;
            self.prefix.clear();
            self.prefix.reserve(pairs.len() + 1);
            let mut acc = 0u32;
            self.prefix.push(0);
            for &a in active {
                acc = acc.saturating_add(1 + CONTACT_COST * u32::from(a));
                self.prefix.push(acc);
            }
        }
        if self.speed.len() != threads {
            // Unknown until measured: equal shares.
            self.speed = vec![0.0; threads];
        }
        #[cfg(test)]
        if tests::SKEWED.load(std::sync::atomic::Ordering::Relaxed) {
            // Thread r as if 1 + 3r times as fast: a lopsided cut that moves with the list.
            self.speed = (0..threads).map(|r| 1.0 + 3.0 * r as f64).collect();
        }
        // Entry bounds giving each thread a share of the cost in proportion to its speed.
        let total = f64::from(*self.prefix.last().unwrap_or(&0));
        let known = self.speed.iter().all(|&v| v > 0.0);
        let speed = |r: usize| if known { self.speed[r] } else { 1.0 };
        let sum: f64 = (0..threads).map(speed).sum();
        let mut want = Vec::with_capacity(threads + 1);
        let mut cum = 0.0;
        want.push(0);
        for r in 1..threads {
            cum += speed(r - 1);
            let c = total * cum / sum;
            want.push(self.prefix.partition_point(|&p| f64::from(p) < c).min(pairs.len()));
        }
        want.push(pairs.len());
        let slack = (SPLIT_SLACK * pairs.len() as f64) as usize;
        let keep = !fresh
            && self.split.kb.len() == threads + 1
            && want.iter().zip(&self.split.kb).all(|(&w, &k)| w.abs_diff(k) <= slack);
        if !keep {
            self.split = Split::new(pairs, &want, n);
        }
        &self.split
    }

    /// Takes the phase-2 times (ns) of the blocks of the current split into the speed estimates.
    fn measured(&mut self, nanos: &[u64]) {
        let kb = &self.split.kb;
        for (r, &t) in nanos.iter().enumerate() {
            let cost = f64::from(self.prefix[kb[r + 1]] - self.prefix[kb[r]]);
            if cost <= 0.0 || t == 0 {
                continue;
            }
            let v = cost / t as f64;
            let s = &mut self.speed[r];
            if *s > 0.0 {
                // One slow evaluation (an interrupt, a lost core) moves the estimate at most twofold.
                *s += SPEED_WEIGHT * (v.clamp(0.5 * *s, 2.0 * *s) - *s);
            } else {
                *s = v;
            }
        }
    }
}

impl Split {
    /// The split at (about) the entry bounds `want`, moved to the next particle boundary so that
    /// each block owns its particles' entries.
    fn new(pairs: &[(u32, u32)], want: &[usize], n: usize) -> Split {
        let threads = want.len() - 1;
        let mut pb = vec![0usize; threads + 1];
        pb[threads] = n;
        for r in 1..threads {
            let first = pairs.get(want[r]).map_or(n, |q| q.0 as usize);
            pb[r] = first.clamp(pb[r - 1], n);
        }
        let kb: Vec<usize> = pb
            .iter()
            .map(|&x| pairs.partition_point(|q| (q.0 as usize) < x))
            .collect();
        let from = (0..threads - 1)
            .map(|r| {
                kb[r]
                    + pairs[kb[r]..kb[r + 1]]
                        .iter()
                        .position(|q| q.1 as usize >= pb[r + 1])
                        .unwrap_or(kb[r + 1] - kb[r])
            })
            .collect();
        Split { pb, kb, from }
    }
}

/// Cuts `s` at the (ascending) `bounds` (first 0, last `s.len()`) into `bounds.len() − 1` blocks.
fn split_at_bounds<'a, T>(mut s: &'a mut [T], bounds: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(bounds.len().saturating_sub(1));
    for w in bounds.windows(2) {
        let (head, tail) = s.split_at_mut(w[1] - w[0]);
        out.push(head);
        s = tail;
    }
    out
}

/// Where a pair loop puts its contacts.
trait Sink {
    fn put(&mut self, a: usize, b: usize, c: &Contribution);
}

impl Sink for Acc<'_> {
    #[inline(always)]
    fn put(&mut self, a: usize, b: usize, c: &Contribution) {
        self.add_a(a, c);
        self.add_b(b, c);
    }
}

impl Sink for Vec<(u32, u32, Contribution)> {
    #[inline(always)]
    fn put(&mut self, a: usize, b: usize, c: &Contribution) {
        self.push((a as u32, b as u32, *c));
    }
}

/// Evaluates the entries of `pairs` whose second particle `take`s, updating their histories
/// (reset when out of contact), and hands each contact to `sink` in list order; returns how
/// many are in contact. Specialised for EPSD rolling (whose history it reads) or not, so the
/// loop carries no more live state than the scene's models need; apart entries are rejected on
/// the scene's widest reach before anything else is read.
#[inline(always)]
fn pairs_body<const EPSD: bool>(
    ctx: &Kernel<'_>,
    pairs: &[(u32, u32)],
    hist: &mut Hist<'_>,
    take: impl Fn(usize) -> bool,
    sink: &mut impl Sink,
) -> usize {
    let hot = ctx.hot;
    let mut count = 0;
    for (k, &(a, b)) in pairs.iter().enumerate() {
        let (a, b) = (a as usize, b as usize);
        if !take(b) {
            continue;
        }
        let (pi, pj) = (&hot[a], &hot[b]);
        let d = ctx.periodic.min_image(pj.position - pi.position);
        let dist2 = d.norm2();
        let outer = pi.radius + pj.radius + ctx.max_gap;
        if dist2 < outer * outer {
            count += hist.settle::<EPSD>(ctx, k, a, b, d, dist2, sink);
        } else {
            // Apart, or a NaN distance (rejected here; the NaN check names it).
            hist.release::<EPSD>(k);
        }
    }
    count
}

/// [`pairs_body`] for the scene's rolling model.
#[inline(always)]
fn scalar_body(
    ctx: &Kernel<'_>,
    pairs: &[(u32, u32)],
    hist: &mut Hist<'_>,
    take: impl Fn(usize) -> bool,
    sink: &mut impl Sink,
) -> usize {
    if matches!(ctx.opts.rolling, RollingModel::Epsd { .. }) {
        pairs_body::<true>(ctx, pairs, hist, take, sink)
    } else {
        pairs_body::<false>(ctx, pairs, hist, take, sink)
    }
}

/// The eight-lane law ([`crate::lanes`]) that covers this evaluation, if one does: type A rolling,
/// no normal-force clip, and a CPU that has AVX-512F or AVX2.
fn lanes_cover(ctx: &Kernel<'_>) -> Option<crate::lanes::Isa> {
    #[cfg(test)]
    let isa = tests::CHOICE.get();
    #[cfg(not(test))]
    let isa = crate::lanes::available();
    isa.filter(|_| !matches!(ctx.opts.rolling, RollingModel::Epsd { .. }) && !ctx.opts.clip_attractive_normal)
}

/// [`pairs_body`] (without EPSD) for evaluations [`lanes_cover`]: the entries in reach whose
/// bodies are both dynamic and whose material pair is the batch's are evaluated eight at a time
/// by the eight-lane law of `isa`; any other entry first settles the pending ones by the scalar law,
/// so the contributions reach `sink` in list order and every sum keeps its bits.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn lanes_body(
    ctx: &Kernel<'_>,
    pairs: &[(u32, u32)],
    hist: &mut Hist<'_>,
    take: impl Fn(usize) -> bool,
    sink: &mut impl Sink,
    isa: crate::lanes::Isa,
) -> usize {
    use crate::lanes::{x86, Batch, Isa, Out, LANES};
    const PREFETCH: usize = 16;
    let hot = ctx.hot;
    let mut count = 0;
    let mut batch = Batch::default();
    let mut out = Out::default();
    // Entry, first and second particle of each pending lane.
    let mut pend = [(0usize, 0usize, 0usize); LANES];
    let mut np = 0;
    let mut bpair: Option<&PairParams> = None;
    // The pending lanes by the scalar law, from the separations the batch holds.
    let settle = |hist: &mut Hist<'_>, batch: &Batch, pend: &[(usize, usize, usize)], sink: &mut _| {
        let mut count = 0;
        for (l, &(k, a, b)) in pend.iter().enumerate() {
            let d = Vec3::new(batch.d[0][l], batch.d[1][l], batch.d[2][l]);
            count += hist.settle::<false>(ctx, k, a, b, d, batch.dist2[l], sink);
        }
        count
    };
    for (k, &(a, b)) in pairs.iter().enumerate() {
        // The second particle of an entry a few ahead, on its way to the cache.
        if let Some(&(_, b)) = pairs.get(k + PREFETCH).filter(|e| take(e.1 as usize)) {
            let p = (&hot[b as usize] as *const Hot).cast::<i8>();
            // SAFETY: prefetching has no effect on memory; both lines of an element of `hot`.
            unsafe {
                core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(p);
                core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(p.wrapping_add(64));
            }
        }
        let (a, b) = (a as usize, b as usize);
        if !take(b) {
            continue;
        }
        let (pi, pj) = (&hot[a], &hot[b]);
        let d = ctx.periodic.min_image(pj.position - pi.position);
        let dist2 = d.norm2();
        let outer = pi.radius + pj.radius + ctx.max_gap;
        let in_reach = dist2 < outer * outer;
        if !in_reach {
            // Apart, or a NaN distance (rejected here; the NaN check names it).
            hist.release::<false>(k);
            continue;
        }
        let pair = ctx.materials.pair(pi.material, pj.material);
        let fits = match (pair, bpair) {
            (Some(p), Some(q)) => core::ptr::eq(p, q),
            (Some(_), None) => true,
            (None, _) => false,
        } && pi.inv_mass + pj.inv_mass > 0.0;
        if !fits {
            count += settle(hist, &batch, &pend[..np], sink);
            (np, bpair) = (0, None);
            count += hist.settle::<false>(ctx, k, a, b, d, dist2, sink);
            continue;
        }
        bpair = pair;
        let l = np;
        for c in 0..3 {
            batch.d[c][l] = d[c];
            batch.vi[c][l] = pi.velocity[c];
            batch.vj[c][l] = pj.velocity[c];
            batch.wi[c][l] = pi.angular_velocity[c];
            batch.wj[c][l] = pj.angular_velocity[c];
            batch.shear[c][l] = hist.shear[k][c];
        }
        batch.dist2[l] = dist2;
        // The entry's cached ∛R* (or the scalar law's own), for a JKR pair.
        batch.r3[l] = match (hist.cbrt.get(k), bpair) {
            (Some(&c), _) => c,
            (None, Some(p)) if p.gamma != 0.0 => {
                let (ri, rj) = (pi.radius, pj.radius);
                cutoff_cbrt(ri * rj / (ri + rj))
            }
            _ => 0.0,
        };
        batch.ri[l] = pi.radius;
        batch.rj[l] = pj.radius;
        batch.inv_mi[l] = pi.inv_mass;
        batch.inv_mj[l] = pj.inv_mass;
        pend[l] = (k, a, b);
        np += 1;
        if np == LANES {
            let p = bpair.expect("a full batch has its pair");
            #[cfg(test)]
            tests::BATCHES.add(isa, 1);
            // SAFETY: `lanes_cover` found `isa` on this CPU.
            unsafe {
                match isa {
                    Isa::Avx512 => x86::avx512::law(p, &ctx.opts, ctx.dt, &batch, &mut out),
                    Isa::Avx2 => x86::avx2::law(p, &ctx.opts, ctx.dt, &batch, &mut out),
                }
            };
            for (l, &(k, a, b)) in pend.iter().enumerate() {
                let v3 = |x: &crate::lanes::L3| Vec3::new(x[0][l], x[1][l], x[2][l]);
                if out.contact >> l & 1 != 0 {
                    hist.shear[k] = v3(&out.shear);
                    hist.active[k] = true;
                    let c = Contribution {
                        f_a: v3(&out.f_a),
                        t_a: v3(&out.t_a),
                        t_b: v3(&out.t_b),
                        m_a: Vec3::ZERO,
                        roll_a: out.roll_a[l],
                        roll_b: out.roll_b[l],
                    };
                    sink.put(a, b, &c);
                    count += 1;
                } else {
                    hist.release::<false>(k);
                }
            }
            (np, bpair) = (0, None);
        }
    }
    count + settle(hist, &batch, &pend[..np], sink)
}

/// The loops compiled for the CPU's widest instructions, chosen at run time so one binary runs
/// everywhere: the eight-lane law ([`lanes_cover`]) with AVX-512F or AVX2, else the scalar law
/// with AVX2 (three-operand instructions, more registers: ~15 % faster on the machines measured)
/// or baseline x86-64. No FMA contraction happens in any (Rust never fuses `a * b + c`
/// implicitly), so all give the same bits.
#[cfg(target_arch = "x86_64")]
mod wide {
    use super::*;
    use crate::lanes::Isa;

    #[target_feature(enable = "avx2,avx512f")]
    pub(super) fn lanes512(
        ctx: &Kernel<'_>,
        pairs: &[(u32, u32)],
        hist: &mut Hist<'_>,
        take: impl Fn(usize) -> bool,
        sink: &mut impl Sink,
    ) -> usize {
        lanes_body(ctx, pairs, hist, take, sink, Isa::Avx512)
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn lanes256(
        ctx: &Kernel<'_>,
        pairs: &[(u32, u32)],
        hist: &mut Hist<'_>,
        take: impl Fn(usize) -> bool,
        sink: &mut impl Sink,
    ) -> usize {
        lanes_body(ctx, pairs, hist, take, sink, Isa::Avx2)
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn scalar(
        ctx: &Kernel<'_>,
        pairs: &[(u32, u32)],
        hist: &mut Hist<'_>,
        take: impl Fn(usize) -> bool,
        sink: &mut impl Sink,
    ) -> usize {
        scalar_body(ctx, pairs, hist, take, sink)
    }
}

/// Evaluates the entries of `pairs` whose second particle `take`s into `sink`, by the widest
/// loop this CPU and scene allow; returns how many are in contact.
fn evaluate(
    ctx: &Kernel<'_>,
    pairs: &[(u32, u32)],
    hist: &mut Hist<'_>,
    take: impl Fn(usize) -> bool,
    sink: &mut impl Sink,
) -> usize {
    #[cfg(target_arch = "x86_64")]
    {
        use crate::lanes::Isa;
        match lanes_cover(ctx) {
            // SAFETY: the CPU supports AVX-512F and AVX2 (`lanes_cover` found AVX-512F, which
            // implies AVX2).
            Some(Isa::Avx512) => return unsafe { wide::lanes512(ctx, pairs, hist, take, sink) },
            // SAFETY: the CPU supports AVX2 (`lanes_cover` found it).
            Some(Isa::Avx2) => return unsafe { wide::lanes256(ctx, pairs, hist, take, sink) },
            None => {}
        }
        if crate::isa::has_avx2() {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { wide::scalar(ctx, pairs, hist, take, sink) };
        }
    }
    scalar_body(ctx, pairs, hist, take, sink)
}

/// Evaluates the pairs of `pairs` whose second particle is below `hi` and adds them to `acc`
/// (in list order); returns how many are in contact. The plain loop.
fn inner_pairs(ctx: &Kernel<'_>, pairs: &[(u32, u32)], hist: &mut Hist<'_>, hi: usize, acc: &mut Acc<'_>) -> usize {
    evaluate(ctx, pairs, hist, |b| b < hi, acc)
}

/// Evaluates the pairs of `pairs` whose second particle is at or above `hi` into `buf`; returns
/// how many are in contact.
fn crossing_pairs(
    ctx: &Kernel<'_>,
    pairs: &[(u32, u32)],
    hist: &mut Hist<'_>,
    hi: usize,
    buf: &mut Vec<(u32, u32, Contribution)>,
) -> usize {
    buf.clear();
    evaluate(ctx, pairs, hist, |b| b >= hi, buf)
}

impl PairList {
    /// Adds every pair's force and torque to `force`, `torque` (and the type A rolling magnitudes
    /// to `roll`), updating the contact history; `team` = `None` runs the plain loop on this thread.
    pub(crate) fn accumulate(
        &mut self,
        ctx: PairCtx<'_>,
        force: &mut [Vec3],
        torque: &mut [Vec3],
        roll: &mut [f64],
        team: Option<&Team>,
    ) {
        let epsd = matches!(ctx.opts.rolling, RollingModel::Epsd { .. });
        let threads = team.map_or(1, |p| p.threads()).max(1);
        let n = force.len();
        let np = self.pairs.len();
        self.outer_age += 1;
        if !(self.hot_fresh && self.hot.len() == n && self.hot_layout == Some(ctx.p.layout)) {
            self.hot.resize(n, Hot::default());
            match team {
                Some(team) if threads > 1 => {
                    let chunk = team.chunk(n);
                    let ranges = self.hot.chunks_mut(chunk).collect();
                    team.map(ranges, |r, out| Hot::pack(&ctx.p, r * chunk, out));
                }
                _ => Hot::pack(&ctx.p, 0, &mut self.hot),
            }
            self.hot_layout = Some(ctx.p.layout);
        }
        self.hot_fresh = false;
        let ctx = Kernel {
            hot: &self.hot,
            materials: ctx.materials,
            opts: ctx.opts,
            dt: ctx.dt,
            max_gap: ctx.max_gap,
            periodic: ctx.periodic,
        };
        let (Some(team), true) = (team, threads > 1 && np >= 2 * threads) else {
            let mut acc = Acc {
                lo: 0,
                force,
                torque,
                roll,
                epsd,
            };
            let mut hist = Hist {
                shear: &mut self.shear,
                rolling: &mut self.rolling,
                active: &mut self.active,
                cbrt: &self.cbrt,
            };
            self.n_active = inner_pairs(&ctx, &self.pairs, &mut hist, usize::MAX, &mut acc);
            return;
        };
        let Split { pb, kb, from } = self.balance.split(self.version, &self.pairs, &self.active, threads, n);
        let pairs = &self.pairs;
        self.cross.resize_with((threads - 1) * threads, Vec::new);
        let cross = &mut self.cross;
        let mut counts = vec![0usize; threads];
        let ctx = &ctx;
        {
            // Phase 1: the pairs that reach into a higher range, into buffers. Each block but the
            // last (which has none) is cut into `threads` runs of entries, and run s of every
            // block goes to thread s, so the crossings are shared evenly; the buffers in (block,
            // run) order hold them in list order. The crossings sit at the end of a block (the
            // list is sorted by first particle, and partners are near in storage order), so the
            // runs share the entries from a block's first crossing on; the entries before it are
            // no run's.
            let nb = threads - 1;
            let mut fine = Vec::with_capacity(nb * (threads + 1) + 2);
            for r in 0..nb {
                fine.push(kb[r]);
                fine.extend((0..threads).map(|s| from[r] + (kb[r + 1] - from[r]) * s / threads));
            }
            fine.extend([kb[nb], np]);
            let mut runs: Vec<_> = blocks(&mut self.shear, &mut self.rolling, &mut self.active, &self.cbrt, &fine)
                .into_iter()
                .enumerate()
                .take(nb * (threads + 1))
                .filter(|(i, _)| i % (threads + 1) != 0)
                .zip(cross.iter_mut())
                .map(|((i, hist), buf)| {
                    (
                        i % (threads + 1) - 1,
                        i / (threads + 1),
                        (fine[i], fine[i + 1]),
                        hist,
                        buf,
                    )
                })
                .collect();
            runs.sort_by_key(|x| (x.0, x.1));
            let found = team.map(runs, |_, (_, r, (lo, hi), mut hist, buf)| {
                crossing_pairs(ctx, &pairs[lo..hi], &mut hist, pb[r + 1], buf)
            });
            counts[0] += found.iter().sum::<usize>();
            // Phase 2: each range adds its lower crossings, its inner pairs, its upper crossings.
            let cross = &*cross;
            let f_blocks = split_at_bounds(force, pb);
            let t_blocks = split_at_bounds(torque, pb);
            let r_blocks = split_at_bounds(roll, pb);
            let ranges = blocks(&mut self.shear, &mut self.rolling, &mut self.active, &self.cbrt, kb)
                .into_iter()
                .zip(f_blocks)
                .zip(t_blocks)
                .zip(r_blocks)
                .zip(counts.iter_mut())
                .collect();
            let nanos = team.map(ranges, |r, ((((mut hist, force), torque), roll), count)| {
                let start = Instant::now();
                let (lo, hi) = (pb[r], pb[r + 1]);
                let mut acc = Acc {
                    lo,
                    force,
                    torque,
                    roll,
                    epsd,
                };
                for buf in &cross[..r * threads] {
                    for (_, b, c) in buf {
                        let b = *b as usize;
                        if (lo..hi).contains(&b) {
                            acc.add_b(b, c);
                        }
                    }
                }
                *count += inner_pairs(ctx, &pairs[kb[r]..kb[r + 1]], &mut hist, hi, &mut acc);
                for buf in cross.get(r * threads..(r + 1) * threads).unwrap_or(&[]) {
                    for (a, _, c) in buf {
                        acc.add_a(*a as usize, c);
                    }
                }
                start.elapsed().as_nanos() as u64
            });
            self.balance.measured(&nanos);
        }
        self.n_active = counts.iter().sum();
    }
}

#[cfg(test)]
mod tests {
    use crate::generate::Rng;
    use crate::*;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

    /// The law the pair loop uses: a test's choice of the scalar law or one instruction set's
    /// eight lanes (all give the same bits, so other tests see no difference).
    pub(super) static CHOICE: crate::lanes::TestChoice = crate::lanes::TestChoice::new();
    /// Batches the eight-lane law has evaluated.
    pub(super) static BATCHES: crate::lanes::PerIsa = crate::lanes::PerIsa::new();
    /// Forces one-level pair lists (same bits).
    pub(super) static ONE_LEVEL: AtomicBool = AtomicBool::new(false);
    /// Carries every rebuild's histories by id pair (same particle bits).
    pub(super) static CARRY: AtomicBool = AtomicBool::new(false);
    /// Fills of evaluated lists (from the outer list or after a grid search).
    pub(super) static REFILLS: AtomicUsize = AtomicUsize::new(0);
    /// Grid searches.
    pub(super) static SEARCHES: AtomicUsize = AtomicUsize::new(0);
    /// Cuts multi-threaded evaluations as if the threads' speeds were 1, 4, 7, … (same bits).
    pub(super) static SKEWED: AtomicBool = AtomicBool::new(false);

    /// How a test cluster starts and how long it runs.
    #[derive(Clone, Copy)]
    struct Motion {
        steps: u64,
        /// Lattice spacing (m; the radii are 2 mm ± 0.1 mm).
        spacing: f64,
        /// Largest initial speed per axis (m/s; spins 400/m times that).
        speed: f64,
    }

    /// Overlapping spheres flying apart and jostling: every branch of the laws.
    const JOSTLE: Motion = Motion {
        steps: 150,
        spacing: 3.95e-3,
        speed: 0.2,
    };

    /// Spheres a little apart drifting into contact: lists that last, refilled between searches.
    const DRIFT: Motion = Motion {
        steps: 600,
        spacing: 4.4e-3,
        speed: 0.05,
    };

    /// A cluster of 216 spheres on a jittered lattice (random radii, velocities and spins, one
    /// fixed sphere, a second material pair; JKR with `gamma` > 0) started and run as `m`
    /// says; the state's bits.
    fn cluster(contact: ContactOptions, mu_s: f64, sjkr: f64, gamma: f64, threads: usize, m: Motion) -> Vec<u64> {
        let mut t = MaterialTable::new();
        let a = t.add(Material::new("a", 1e7, 0.3, 2500.0)).unwrap();
        let b = t.add(Material::new("b", 3e7, 0.25, 2000.0)).unwrap();
        let it = Interaction::new(0.4, mu_s, 0.3)
            .with_cohesion_energy_density(sjkr)
            .with_surface_energy(gamma);
        for (x, y) in [(a, a), (a, b), (b, b)] {
            t.set_interaction(x, y, it).unwrap();
        }
        let opts = SimOptions {
            gravity: Vec3::ZERO,
            contact,
            threads,
            ..SimOptions::default()
        };
        let mut sim = Simulation::new(t, opts).unwrap();
        let mut rng = Rng::new(7);
        let mut u = |s: f64| s * (2.0 * rng.uniform() - 1.0);
        for i in 0..216 {
            let (x, y, z) = ((i % 6) as f64, ((i / 6) % 6) as f64, (i / 36) as f64);
            let pos = Vec3::new(x, y, z) * m.spacing + Vec3::new(u(1e-4), u(1e-4), u(1e-4));
            let mat = if i % 7 == 0 { b } else { a };
            let mut p = ParticleSpec::new(pos, 2e-3 + u(1e-4), mat)
                .with_velocity(Vec3::new(u(m.speed), u(m.speed), u(m.speed)))
                .with_angular_velocity(Vec3::new(u(400.0 * m.speed), u(400.0 * m.speed), u(400.0 * m.speed)));
            if i == 100 {
                p = p.fixed();
            }
            sim.add_particle(p).unwrap();
        }
        sim.run(m.steps).unwrap();
        let p = sim.particles();
        [p.positions(), p.velocities(), p.angular_velocities()]
            .iter()
            .flat_map(|v| v.iter().flat_map(|v| [v.x, v.y, v.z]))
            .map(f64::to_bits)
            .collect()
    }

    #[test]
    fn the_eight_lane_law_gives_the_scalar_laws_bits() {
        let models = [
            (SlidingConvention::Liggghts, HistoryUpdate::Project, 0.5, 1e5),
            (SlidingConvention::Liggghts, HistoryUpdate::Rotate, 0.5, 0.0),
            (SlidingConvention::DemEngine, HistoryUpdate::Rotate, 0.3, 2e5),
            (SlidingConvention::DemEngine, HistoryUpdate::Project, 0.0, 0.0),
        ];
        let jkr = [
            (SlidingConvention::Liggghts, HistoryUpdate::Project, 0.5, 0.0, 0.5),
            (SlidingConvention::DemEngine, HistoryUpdate::Rotate, 0.3, 1e5, 2.0),
        ];
        let models = models.iter().map(|&(a, b, c, d)| (a, b, c, d, 0.0)).chain(jkr);
        let mut check = crate::lanes::AgainstScalar::new(&CHOICE, [&BATCHES]);
        check.check_contact_models(models, |contact, mu_s, sjkr, gamma, threads| {
            cluster(contact, mu_s, sjkr, gamma, threads, JOSTLE)
        });
        check.assert_each_ran("eight-lane batches evaluated");
    }

    /// The two-level list (refills from the outer list between grid searches) evaluates the
    /// same contacts in the same order as a one-level list: the same bits, on one and two
    /// threads, through refills and grid searches; and a fast scene falls back to one level.
    #[test]
    fn the_two_level_list_gives_the_one_level_bits() {
        let contact = ContactOptions::default();
        for threads in [1, 2] {
            for gamma in [0.0, 1.0] {
                ONE_LEVEL.store(true, Ordering::Relaxed);
                let one = cluster(contact, 0.5, 0.0, gamma, threads, DRIFT);
                ONE_LEVEL.store(false, Ordering::Relaxed);
                let before = (REFILLS.load(Ordering::Relaxed), SEARCHES.load(Ordering::Relaxed));
                let two = cluster(contact, 0.5, 0.0, gamma, threads, DRIFT);
                let fills = REFILLS.load(Ordering::Relaxed) - before.0;
                let searches = SEARCHES.load(Ordering::Relaxed) - before.1;
                assert!(one == two, "γ {gamma}, {threads} threads: the lists differ");
                // Refills from the outer list happened (other tests running at the same time
                // may add to both counts, never to make this pass wrongly often).
                eprintln!("γ {gamma}, {threads} threads: {fills} fills, {searches} grid searches");
                assert!(
                    fills > searches + 2 && searches > 1,
                    "{fills} fills, {searches} searches"
                );
            }
        }
        // An outer list that lasted fewer than TWO_LEVEL_MIN_STEPS evaluations: one level next.
        let pos: Vec<Vec3> = (0..40).map(|i| Vec3::new(i as f64 * 1e-3, 0.0, 0.0)).collect();
        let ids: Vec<u32> = (0..40).collect();
        let (mut list, mut grid) = (super::PairList::default(), crate::neighbour::CellGrid::default());
        let per = Periodic::default();
        list.rebuild(&mut grid, &pos, &ids, None, 2e-3, 4e-4, &per, None);
        assert_eq!(list.inner_skin, 1e-4);
        list.outer_age = super::TWO_LEVEL_MIN_STEPS - 1;
        list.rebuild(&mut grid, &pos, &ids, None, 2e-3, 4e-4, &per, None);
        assert_eq!(list.inner_skin, 4e-4);
        list.outer_age = super::TWO_LEVEL_MIN_STEPS;
        list.rebuild(&mut grid, &pos, &ids, None, 2e-3, 4e-4, &per, None);
        assert_eq!(list.inner_skin, 1e-4);
    }

    /// A rebuild hands a valid list's histories to the refill (merged by entry) instead of
    /// carrying them by id pair: the same particles' bits through the grid searches of a jostling
    /// and a drifting cluster, on one and two threads (where carried histories are looked up
    /// in parallel).
    #[test]
    fn a_rebuild_merges_the_histories_it_used_to_carry_to_the_same_bits() {
        let contact = ContactOptions::default();
        for threads in [1, 2] {
            for motion in [JOSTLE, DRIFT] {
                CARRY.store(true, Ordering::Relaxed);
                let carried = cluster(contact, 0.5, 0.0, 1.0, threads, motion);
                CARRY.store(false, Ordering::Relaxed);
                let before = SEARCHES.load(Ordering::Relaxed);
                let merged = cluster(contact, 0.5, 0.0, 1.0, threads, motion);
                let searches = SEARCHES.load(Ordering::Relaxed) - before;
                assert!(searches > 1, "{searches} grid searches");
                assert!(
                    carried == merged,
                    "{threads} threads, {} steps: the states differ",
                    motion.steps
                );
            }
        }
    }

    /// The cut between the threads follows their measured speeds, and any cut gives the same
    /// bits: a drifting cluster on two and three threads cut as if the threads' speeds were 1, 4
    /// (and 7) gives the one-thread state.
    #[test]
    fn any_cut_between_the_threads_gives_the_same_bits() {
        let contact = ContactOptions::default();
        for gamma in [0.0, 1.0] {
            let one = cluster(contact, 0.5, 0.0, gamma, 1, DRIFT);
            SKEWED.store(true, Ordering::Relaxed);
            let skewed: Vec<_> = [2, 3].map(|t| cluster(contact, 0.5, 0.0, gamma, t, DRIFT)).into();
            SKEWED.store(false, Ordering::Relaxed);
            for (t, s) in [2, 3].iter().zip(&skewed) {
                assert!(one == *s, "γ {gamma}, {t} threads cut lopsided: the state differs");
            }
        }
    }

    /// A thread measured slower gets a shorter block; a new list keeps the speeds learnt.
    #[test]
    fn a_slower_thread_gets_a_shorter_block() {
        let n = 1000usize;
        let pairs: Vec<(u32, u32)> = (0..n as u32 - 1)
            .flat_map(|a| [(a, a + 1), (a, (a + 2).min(999))])
            .collect();
        let active = vec![false; pairs.len()];
        let mut b = super::Balance::default();
        let even = b.split(1, &pairs, &active, 2, n).clone();
        assert!(even.pb[1].abs_diff(n / 2) <= 1, "{:?}", even.pb);
        for _ in 0..100 {
            // Thread 1 takes three times as long per entry.
            let kb = b.split(1, &pairs, &active, 2, n).kb.clone();
            b.measured(&[(kb[1] - kb[0]) as u64, 3 * (kb[2] - kb[1]) as u64]);
        }
        let cut = b.split(2, &pairs, &active, 2, n).clone();
        // Equal times: block 1 a quarter of the entries.
        assert!(cut.pb[1].abs_diff(3 * n / 4) <= 10, "{:?}", cut.pb);
        // Contacts weigh CONTACT_COST more: the first half in contact moves the cut into it.
        let mut b = super::Balance::default();
        let half: Vec<bool> = (0..pairs.len()).map(|k| k < pairs.len() / 2).collect();
        let c = b.split(1, &pairs, &half, 2, n).clone();
        let (heavy, light) = (1 + super::CONTACT_COST as usize, 1);
        let expect = n * (heavy + light) / (4 * heavy);
        assert!(c.pb[1].abs_diff(expect) <= 2, "{:?}, expected {expect}", c.pb);
        assert_eq!(c.kb, vec![0, 2 * c.pb[1], pairs.len()]);
    }
}
