//! Particle–geometry contacts (planes and walls: boxes, cylinders, meshes), evaluated in parallel
//! over grains of particles ([`Team::grains`]) with results identical bit for bit for every thread
//! count.
//!
//! Why identical: a particle's force from geometry is the sum over planes, then walls (and per wall
//! its touched facets), in that order, whoever evaluates it; each grain writes only its own
//! particles and keeps its own contact list. The reactions on the geometry are then summed on one
//! thread, in particle order, from those lists, while another builds the next contact histories.
//! Where the CPU allows, the contacts go through the contact law eight at a time
//! ([`crate::lanes`]' `wall_law`, the scalar law's bits per lane), applied in the order they came.

use crate::team::{Parts, Team};

use crate::contact::{epsd_rolling_torque, hertz_mindlin, sjkr_wall_area, ContactHistory, ContactInput};
use crate::contact::{ContactOptions, RollingModel};
use crate::geometry::{inherit, Plane, Wall, WallContacts, WallScratch};
use crate::material::{cutoff_cbrt, MaterialId, MaterialTable, PairParams};
use crate::pairs::ParticleView;
use crate::vec3::Vec3;

/// A contact key that names its particle.
pub(crate) trait ParticleKey: Copy + Ord {
    /// The particle's id.
    fn particle(&self) -> u32;
}

/// Plane contacts: particle id << 32 | plane index.
impl ParticleKey for u64 {
    fn particle(&self) -> u32 {
        (self >> 32) as u32
    }
}

/// Wall contacts: (particle id, wall, facet).
impl ParticleKey for (u32, u32, u32) {
    fn particle(&self) -> u32 {
        self.0
    }
}

/// Contact histories by key: the last evaluation's contacts in evaluation order, each particle's
/// together, and per id where its contacts start. A lookup is an index and a short scan, and
/// recording a contact a push (no hashing or tree on the serial part of a two-thread step).
#[derive(Debug, Clone)]
pub(crate) struct ByParticle<K> {
    list: Vec<(K, ContactHistory)>,
    /// Per particle id: the index in `list` where its contacts start. Stale for ids without
    /// contacts now, which the key check in `of` catches.
    first: Vec<u32>,
}

/// Plane contact histories.
pub(crate) type PlaneContacts = ByParticle<u64>;

impl<K> Default for ByParticle<K> {
    fn default() -> Self {
        ByParticle {
            list: Vec::new(),
            first: Vec::new(),
        }
    }
}

impl<K: ParticleKey> ByParticle<K> {
    /// The contacts of particle `id`, in evaluation order.
    pub(crate) fn of(&self, id: u32) -> &[(K, ContactHistory)] {
        let Some(&start) = self.first.get(id as usize) else {
            return &[];
        };
        let rest = self.list.get(start as usize..).unwrap_or(&[]);
        let n = rest.iter().take_while(|(k, _)| k.particle() == id).count();
        &rest[..n]
    }

    /// The history of contact `key`.
    pub(crate) fn get(&self, key: &K) -> Option<&ContactHistory> {
        self.of(key.particle()).iter().find(|(k, _)| k == key).map(|(_, h)| h)
    }

    /// Empties it for a new evaluation.
    pub(crate) fn clear(&mut self) {
        self.list.clear();
    }

    /// Records contact `key`; a particle's contacts must be pushed together.
    pub(crate) fn push(&mut self, key: K, hist: ContactHistory) {
        let id = key.particle();
        if self.list.last().is_none_or(|(k, _)| k.particle() != id) {
            let id = id as usize;
            if id >= self.first.len() {
                self.first.resize(id + 1, u32::MAX);
            }
            self.first[id] = self.list.len() as u32;
        }
        self.list.push((key, hist));
    }

    /// Number of contacts.
    pub(crate) fn len(&self) -> usize {
        self.list.len()
    }

    /// Heap bytes held.
    pub(crate) fn memory_bytes(&self) -> usize {
        self.list.capacity() * core::mem::size_of::<(K, ContactHistory)>() + self.first.capacity() * 4
    }

    /// Keeps the contacts whose key `keep` accepts.
    pub(crate) fn retain(&mut self, keep: impl Fn(K) -> bool) {
        let list = core::mem::take(&mut self.list);
        for (k, h) in list.into_iter().filter(|(k, _)| keep(*k)) {
            self.push(k, h);
        }
    }

    /// The contacts, in evaluation order.
    pub(crate) fn iter(&self) -> impl Iterator<Item = &(K, ContactHistory)> {
        self.list.iter()
    }
}

impl<K: ParticleKey> FromIterator<(K, ContactHistory)> for ByParticle<K> {
    fn from_iter<I: IntoIterator<Item = (K, ContactHistory)>>(items: I) -> Self {
        let mut v: Vec<_> = items.into_iter().collect();
        // Each particle's contacts together.
        v.sort_unstable_by_key(|x| x.0);
        let mut c = ByParticle::default();
        for (k, h) in v {
            c.push(k, h);
        }
        c
    }
}

/// What a contact is with.
#[derive(Debug, Clone, Copy)]
enum Target {
    Plane(u32),
    Wall { wall: u32, facet: u32 },
}

/// One particle–geometry contact of this evaluation: the force on the particle, the contact point
/// and the updated history.
#[derive(Debug, Clone, Copy)]
struct Touch {
    id: u32,
    target: Target,
    force: Vec3,
    xc: Vec3,
    hist: ContactHistory,
}

/// The geometry pass's results for a range of particles: per particle (from the range's first)
/// force, torque and type A rolling magnitude, and the range's contacts in evaluation order.
struct Acc<'a> {
    force: &'a mut [Vec3],
    torque: &'a mut [Vec3],
    roll: &'a mut [f64],
    out: &'a mut Vec<Touch>,
}

/// Everything the geometry pass reads.
#[derive(Clone, Copy)]
pub(crate) struct GeoCtx<'a> {
    pub(crate) p: ParticleView<'a>,
    pub(crate) materials: &'a MaterialTable,
    pub(crate) opts: ContactOptions,
    pub(crate) dt: f64,
    /// The largest particle radius (m).
    pub(crate) rmax: f64,
}

/// A contact of particle `i` (the range's `k`-th) with a wall surface (plane, box face, cylinder or
/// mesh facet), ready for the contact law.
#[derive(Clone, Copy)]
struct Side<'a> {
    k: usize,
    i: usize,
    target: Target,
    pair: &'a PairParams,
    input: ContactInput,
    /// The contact point (m) and the centre–surface distance, the torque arm (m).
    xc: Vec3,
    arm: f64,
    wall_omega: Vec3,
    hist: ContactHistory,
}

/// The particle side of a contact with a wall surface: the contact at the surface point
/// `xc = x + n·dist` of particle `i`, the surface moving as `surface_velocity` says there.
#[allow(clippy::too_many_arguments)]
#[inline]
fn particle_side<'a>(
    c: &GeoCtx<'a>,
    (k, i): (usize, usize),
    target: Target,
    pair: &'a PairParams,
    n: Vec3,
    dist: f64,
    r_eff_cbrt: f64,
    surface_velocity: impl Fn(Vec3) -> Vec3,
    wall_omega: Vec3,
    hist: ContactHistory,
) -> Side<'a> {
    let p = &c.p;
    let ri = p.radius[i];
    let (overlap, arm) = (ri - dist, dist);
    let xc = p.position[i] + n * arm;
    let vrel = p.velocity[i] + p.angular_velocity[i].cross(n * arm) - surface_velocity(xc);
    let m_eff = if p.inv_mass[i] > 0.0 {
        1.0 / p.inv_mass[i]
    } else {
        f64::INFINITY
    };
    let input = ContactInput {
        n,
        overlap,
        r_eff: ri,
        r_eff_cbrt,
        m_eff,
        vrel,
        cohesion_area: if pair.cohesion_k > 0.0 {
            sjkr_wall_area(ri, arm)
        } else {
            0.0
        },
    };
    Side {
        k,
        i,
        target,
        pair,
        input,
        xc,
        arm,
        wall_omega,
        hist,
    }
}

/// Runs the scalar contact law on `s` and, in contact, adds the force, the tangential torque and
/// the rolling resistance to its particle and the contact to `acc.out`.
#[inline]
fn scalar_side(c: &GeoCtx<'_>, s: Side<'_>, acc: &mut Acc<'_>) {
    let (p, pair, n, arm, k) = (&c.p, s.pair, s.input.n, s.arm, s.k);
    let mut hist = s.hist;
    let Some(out) = hertz_mindlin(pair, &s.input, c.dt, &mut hist, &c.opts) else {
        return;
    };
    acc.force[k] += out.force;
    acc.torque[k] += n.cross(out.tangential) * arm;
    match c.opts.rolling {
        RollingModel::ConstantTorque => acc.roll[k] += pair.mu_r * out.friction_normal * arm,
        RollingModel::Epsd { viscous_damping } => {
            let (i, ri) = (s.i, s.input.r_eff);
            let inv_ir = p.inv_mass[i] / (1.4 * ri * ri);
            let wr = p.angular_velocity[i] - s.wall_omega;
            acc.torque[k] += epsd_rolling_torque(
                pair,
                &out,
                n,
                ri,
                wr,
                inv_ir,
                viscous_damping,
                c.dt,
                &mut hist,
                c.opts.history,
            );
        }
    }
    acc.out.push(Touch {
        id: p.id[s.i],
        target: s.target,
        force: out.force,
        xc: s.xc,
        hist,
    });
}

/// The eight-lane wall law this pass may use: the widest the CPU runs (a test's choice in tests),
/// for type A rolling without the normal-force clip.
fn wall_lanes(opts: &ContactOptions) -> Option<crate::lanes::Isa> {
    #[cfg(test)]
    let isa = tests::CHOICE.get();
    #[cfg(not(test))]
    let isa = crate::lanes::available();
    isa.filter(|_| !matches!(opts.rolling, RollingModel::Epsd { .. }) && !opts.clip_attractive_normal)
}

/// Wall contacts on their way to the contact law: at once by the scalar law, or eight at a time
/// (one material pair per batch) by the eight-lane law, which gives the same bits. Batches are
/// applied in the order their contacts came, so every particle's sums and the contact list keep
/// their order.
struct Laws<'a> {
    #[cfg(target_arch = "x86_64")]
    lanes: Option<Lanes<'a>>,
    #[cfg(not(target_arch = "x86_64"))]
    lanes: Option<core::marker::PhantomData<&'a ()>>,
}

/// A batch of wall contacts for the eight-lane law.
#[cfg(target_arch = "x86_64")]
struct Lanes<'a> {
    isa: crate::lanes::Isa,
    batch: crate::lanes::WallBatch,
    out: crate::lanes::Out,
    pair: Option<&'a PairParams>,
    /// Per pending lane: range index, particle id, target, contact point, rolling history.
    pend: [(usize, u32, Target, Vec3, Vec3); crate::lanes::LANES],
    np: usize,
}

impl<'a> Laws<'a> {
    fn new(opts: &ContactOptions) -> Self {
        #[cfg(target_arch = "x86_64")]
        let lanes = wall_lanes(opts).map(|isa| Lanes {
            isa,
            batch: Default::default(),
            out: Default::default(),
            pair: None,
            pend: [(0, 0, Target::Plane(0), Vec3::ZERO, Vec3::ZERO); crate::lanes::LANES],
            np: 0,
        });
        #[cfg(not(target_arch = "x86_64"))]
        let lanes = wall_lanes(opts).map(|_| core::marker::PhantomData);
        Laws { lanes }
    }

    /// Evaluates `s` now or queues it.
    #[inline]
    fn add(&mut self, c: &GeoCtx<'_>, s: Side<'a>, acc: &mut Acc<'_>) {
        #[cfg(target_arch = "x86_64")]
        if let Some(q) = &mut self.lanes {
            if q.pair.is_some_and(|p| !core::ptr::eq(p, s.pair)) {
                q.flush(c, acc);
            }
            let (b, l) = (&mut q.batch, q.np);
            for a in 0..3 {
                b.n[a][l] = s.input.n[a];
                b.vrel[a][l] = s.input.vrel[a];
                b.shear[a][l] = s.hist.shear[a];
            }
            b.overlap[l] = s.input.overlap;
            b.r[l] = s.input.r_eff;
            b.r3[l] = s.input.r_eff_cbrt;
            b.m_eff[l] = s.input.m_eff;
            b.area[l] = s.input.cohesion_area;
            b.arm[l] = s.arm;
            q.pend[l] = (s.k, c.p.id[s.i], s.target, s.xc, s.hist.rolling);
            q.pair = Some(s.pair);
            q.np += 1;
            if q.np == crate::lanes::LANES {
                q.flush(c, acc);
            }
            return;
        }
        scalar_side(c, s, acc);
    }

    /// Evaluates what is queued.
    fn finish(&mut self, c: &GeoCtx<'_>, acc: &mut Acc<'_>) {
        #[cfg(target_arch = "x86_64")]
        if let Some(q) = &mut self.lanes {
            q.flush(c, acc);
        }
        let _ = (c, acc);
    }
}

#[cfg(target_arch = "x86_64")]
impl Lanes<'_> {
    /// Runs the law on the pending lanes and applies them in order.
    fn flush(&mut self, c: &GeoCtx<'_>, acc: &mut Acc<'_>) {
        use crate::lanes::{x86, Isa};
        let Some(pair) = self.pair.take() else { return };
        let np = core::mem::take(&mut self.np);
        self.batch.live = ((1u16 << np) - 1) as u8;
        #[cfg(test)]
        tests::BATCHES.add(self.isa, 1);
        // SAFETY: `wall_lanes` found `isa` on this CPU.
        unsafe {
            match self.isa {
                Isa::Avx512 => x86::avx512::wall_law(pair, &c.opts, c.dt, &self.batch, &mut self.out),
                Isa::Avx2 => x86::avx2::wall_law(pair, &c.opts, c.dt, &self.batch, &mut self.out),
            }
        }
        let o = &self.out;
        for (l, &(k, id, target, xc, rolling)) in self.pend[..np].iter().enumerate() {
            if o.contact >> l & 1 == 0 {
                continue;
            }
            let v3 = |x: &crate::lanes::L3| Vec3::new(x[0][l], x[1][l], x[2][l]);
            let force = v3(&o.f_a);
            acc.force[k] += force;
            acc.torque[k] += v3(&o.t_a);
            acc.roll[k] += o.roll_a[l];
            acc.out.push(Touch {
                id,
                target,
                force,
                xc,
                hist: ContactHistory {
                    shear: v3(&o.shear),
                    rolling,
                },
            });
        }
    }
}

/// Whether a sphere at centre distance `dist` from a surface interacts with it (one-sided: centres
/// behind the surface are ignored; JKR reaches across its cut-off gap).
#[inline]
fn interacts(pair: &PairParams, ri: f64, dist: f64, r3: &mut RadiusCbrt) -> bool {
    if dist.is_nan() || dist <= 0.0 {
        return false;
    }
    let overlap = ri - dist;
    if pair.gamma == 0.0 {
        overlap > 0.0
    } else {
        overlap >= r3.cutoff(pair)
    }
}

/// A particle's ∛R (R* = R against a wall), computed at most once per evaluation and only when a
/// JKR pair asks for it (the cut-off reach, the interaction test and the contact law all need it).
struct RadiusCbrt {
    radius: f64,
    value: Option<f64>,
}

impl RadiusCbrt {
    fn new(radius: f64) -> Self {
        RadiusCbrt { radius, value: None }
    }

    /// ∛R for a JKR pair, 0 otherwise (not read then).
    #[inline]
    fn of(&mut self, pair: &PairParams) -> f64 {
        if pair.gamma > 0.0 {
            *self.value.get_or_insert_with(|| cutoff_cbrt(self.radius))
        } else {
            0.0
        }
    }

    /// The JKR cut-off overlap against a wall (m, ≤ 0; 0 without JKR).
    #[inline]
    fn cutoff(&mut self, pair: &PairParams) -> f64 {
        pair.jkr_cutoff_from_cbrt(self.of(pair))
    }
}
crate::isa::avx2_pass! {
    /// Sets bit w of `near[k]` for each plane w (of at most 64) that particle k (centre `pos[k]`,
    /// radius `rad[k]`) is on the front side of and within its gap of: a tight loop over all
    /// particles. (Compiled with AVX-512 it measured 6 % slower in all: it slowed the pair loop
    /// that follows.)
    fn flag_near_planes(planes: &[Plane], plane_gap: &[f64], pos: &[Vec3], rad: &[f64], near: &mut [u64]) -> () {
        // In blocks that stay in L1 across the planes.
        for ((near, pos), rad) in near.chunks_mut(512).zip(pos.chunks(512)).zip(rad.chunks(512)) {
            for (w_idx, (w, &gap)) in planes.iter().zip(plane_gap).enumerate() {
                for ((m, &x), &ri) in near.iter_mut().zip(pos).zip(rad) {
                    let dist = w.distance(x);
                    *m |= u64::from((dist > 0.0) & (dist - ri <= gap)) << w_idx;
                }
            }
        }
    }
}

/// Whether `x` lies in the box (lo, hi), faces included (NaN does not).
#[inline(always)]
fn in_box(x: Vec3, (lo, hi): (Vec3, Vec3)) -> bool {
    x.x >= lo.x && x.x <= hi.x && x.y >= lo.y && x.y <= hi.y && x.z >= lo.z && x.z <= hi.z
}

crate::isa::avx2_pass! {
    /// Sets bit w of `near[k]` for each enabled wall w (of at most 64) that particle k (centre
    /// `pos[k]`) may touch: inside the wall's padded world box `wall_box[w]` and not certainly
    /// clear of a cylinder's side by the pad `wall_pad[w]` ([`Wall::clear_of_side`]; a particle's
    /// reach is at most the pad, so [`Wall::contacts`] would find nothing for the others).
    fn flag_near_walls(walls: &[Wall], wall_box: &[(Vec3, Vec3)], wall_pad: &[f64], pos: &[Vec3], near: &mut [u64]) -> () {
        for (w_idx, w) in walls.iter().enumerate().filter(|(_, w)| w.enabled) {
            let ((lo, hi), pad) = (wall_box[w_idx], wall_pad[w_idx]);
            for (m, &x) in near.iter_mut().zip(pos) {
                if in_box(x, (lo, hi)) && !w.clear_of_side(w.to_body(x), pad) {
                    *m |= 1 << w_idx;
                }
            }
        }
    }
}

crate::isa::avx2_pass! {
    /// The contacts of particles `lo..lo + force.len()` with every plane and wall.
    fn range_contacts(
        c: &GeoCtx<'_>,
        lo: usize,
        force: &mut [Vec3],
        torque: &mut [Vec3],
        roll: &mut [f64],
        planes: &[Plane],
        plane_gap: &[f64],
        walls: &[Wall],
        wall_box: &[(Vec3, Vec3)],
        wall_pad: &[f64],
        plane_hist: &PlaneContacts,
        wall_hist: &WallContacts,
        scratch: &mut WallScratch,
        out: &mut Vec<Touch>,
    ) -> () {
        range_contacts_any(c, lo, force, torque, roll, planes, plane_gap, walls, wall_box, wall_pad, plane_hist, wall_hist, scratch, out)
    }
}

/// [`range_contacts`] for any instruction set.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn range_contacts_any(
    c: &GeoCtx<'_>,
    lo: usize,
    force: &mut [Vec3],
    torque: &mut [Vec3],
    roll: &mut [f64],
    planes: &[Plane],
    plane_gap: &[f64],
    walls: &[Wall],
    wall_box: &[(Vec3, Vec3)],
    wall_pad: &[f64],
    plane_hist: &PlaneContacts,
    wall_hist: &WallContacts,
    scratch: &mut WallScratch,
    out: &mut Vec<Touch>,
) {
    let p = &c.p;
    let n = force.len();
    // Most particles are far from every plane: the reach test runs plane by plane over the range
    // first (a tight loop), and the particle loop below visits only the planes it flagged, in
    // plane order as before. Beyond 64 planes every plane is visited.
    let near = &mut scratch.near;
    near.clear();
    let many = planes.len() > 64;
    if !many {
        near.resize(n, 0);
        flag_near_planes(planes, plane_gap, &p.position[lo..lo + n], &p.radius[lo..lo + n], near);
    } else {
        near.resize(n, u64::MAX);
    }
    // Likewise the walls each particle may touch (beyond 64 walls, every one).
    let near_walls = &mut scratch.near_walls;
    near_walls.clear();
    let many_walls = walls.len() > 64;
    if !many_walls {
        near_walls.resize(n, 0);
        flag_near_walls(walls, wall_box, wall_pad, &p.position[lo..lo + n], near_walls);
    } else {
        near_walls.resize(n, u64::MAX);
    }
    let mut acc = Acc {
        force,
        torque,
        roll,
        out,
    };
    let mut laws = Laws::new(&c.opts);
    for k in 0..n {
        if scratch.near[k] == 0 && scratch.near_walls[k] == 0 {
            continue;
        }
        let i = lo + k;
        let ri = p.radius[i];
        let mut r3 = RadiusCbrt::new(ri);
        let (mut bits, mut next) = (scratch.near[k], 0);
        loop {
            // The next flagged plane (or, beyond 64 planes, the next plane).
            let w_idx = if many {
                next += 1;
                next - 1
            } else {
                let w = bits.trailing_zeros() as usize;
                bits &= bits.wrapping_sub(1);
                w
            };
            let Some(w) = planes.get(w_idx) else { break };
            let dist = w.distance(p.position[i]);
            if !(dist > 0.0 && dist - ri <= plane_gap[w_idx]) {
                continue;
            }
            let Some(pair) = c.materials.pair(p.material[i], w.material) else {
                continue;
            };
            if !interacts(pair, ri, dist, &mut r3) {
                continue;
            }
            let key = ((p.id[i] as u64) << 32) | w_idx as u64;
            let hist = plane_hist.get(&key).copied().unwrap_or_default();
            let target = Target::Plane(w_idx as u32);
            let sv = |x| w.surface_velocity(x);
            let s = particle_side(
                c,
                (k, i),
                target,
                pair,
                -w.normal(),
                dist,
                r3.of(pair),
                sv,
                w.angular_velocity,
                hist,
            );
            laws.add(c, s, &mut acc);
        }
        for (w_idx, w) in walls.iter().enumerate() {
            if !w.enabled || (!many_walls && scratch.near_walls[k] & (1 << w_idx) == 0) {
                continue;
            }
            let Some(pair) = c.materials.pair(p.material[i], w.material) else {
                continue;
            };
            // Outside the wall's world box (padded by the largest reach): no contact, and no
            // transform to its body frame (the pre-pass tested it for at most 64 walls).
            let x = p.position[i];
            if many_walls && !in_box(x, wall_box[w_idx]) {
                continue;
            }
            let reach = ri - r3.cutoff(pair);
            let xl = w.to_body(x);
            scratch.hits.clear();
            scratch.claimed.clear();
            w.contacts(xl, reach, &mut scratch.mesh, &mut scratch.hits);
            for h in 0..scratch.hits.len() {
                let hit = scratch.hits[h];
                let d = hit.point - xl;
                let dist = d.norm();
                if !interacts(pair, ri, dist, &mut r3) {
                    continue;
                }
                // Unit normal from the particle towards the wall, in world coordinates.
                let n = w.axes[0] * (d.x / dist) + w.axes[1] * (d.y / dist) + w.axes[2] * (d.z / dist);
                let key = (p.id[i], w_idx as u32, hit.facet);
                let hist = match wall_hist.map.get(&key) {
                    Some(h) => *h,
                    None => inherit(wall_hist.map.of(key.0), &scratch.hits, &mut scratch.claimed, key),
                };
                let target = Target::Wall {
                    wall: w_idx as u32,
                    facet: hit.facet,
                };
                let sv = |x| w.surface_velocity(x);
                let s = particle_side(
                    c,
                    (k, i),
                    target,
                    pair,
                    n,
                    dist,
                    r3.of(pair),
                    sv,
                    w.angular_velocity,
                    hist,
                );
                laws.add(c, s, &mut acc);
            }
        }
    }
    laws.finish(c, &mut acc);
}

/// Scratch of the geometry pass, kept between evaluations.
#[derive(Debug, Clone, Default)]
pub(crate) struct GeoScratch {
    /// Per thread.
    per_thread: Vec<WallScratch>,
    /// The contacts of each grain of particles, in particle order.
    per_grain: Vec<Vec<Touch>>,
    next_planes: PlaneContacts,
    /// Per plane: the widest JKR gap (m, ≥ 0) across which any particle material reaches it.
    plane_gap: Vec<f64>,
    /// Per wall: its world box padded by the largest reach of any particle, and that reach.
    wall_box: Vec<(Vec3, Vec3)>,
    wall_pad: Vec<f64>,
    /// The last pass's reactions and histories are still to gather ([`each_grain_gathering`]).
    pending: bool,
}

/// Adds every particle–plane and particle–wall contact force to the particles, records the
/// reactions (force, torque about the plane point or wall origin, per facet when asked) on the
/// geometry and replaces the contact histories. `team` = `None` runs on this thread; with a team
/// the reactions and histories are gathered by the team's next loop, which must be one of
/// [`each_grain_gathering`] (or [`gather_now`]) before anything reads them.
#[allow(clippy::too_many_arguments)]
pub(crate) fn geometry_forces(
    c: GeoCtx<'_>,
    force: &mut [Vec3],
    torque: &mut [Vec3],
    roll: &mut [f64],
    planes: &mut [Plane],
    walls: &mut [Wall],
    plane_hist: &mut PlaneContacts,
    wall_hist: &mut WallContacts,
    scratch: &mut GeoScratch,
    team: Option<&Team>,
) {
    // The last pass's, if no loop gathered them (this pass reads its histories).
    gather_now(planes, walls, plane_hist, wall_hist, scratch);
    let n = force.len();
    let team = team.filter(|t| t.threads() > 1);
    let grain = team.map_or(n, |t| t.grain_for(n)).max(1);
    scratch
        .per_thread
        .resize_with(team.map_or(1, |t| t.threads()), Default::default);
    // Every buffer is rewritten below: one per grain, or one for the whole range.
    scratch
        .per_grain
        .resize_with(team.map_or(1, |_| n.div_ceil(grain)), Vec::new);
    let rmax = c.rmax;
    scratch.plane_gap.clear();
    // The widest JKR gap (m, ≥ 0) across which any particle material reaches geometry of
    // `material`: the cut-off gap grows with R* (= the particle radius against a wall).
    let widest_gap = |material: MaterialId| {
        (0..c.materials.len())
            .filter_map(|m| c.materials.pair(m as MaterialId, material))
            .map(|pair| -pair.jkr_cutoff(rmax))
            .fold(0.0, f64::max)
    };
    for w in planes.iter() {
        scratch.plane_gap.push(widest_gap(w.material));
    }
    scratch.wall_box.clear();
    scratch.wall_pad.clear();
    for w in walls.iter() {
        let pad = rmax + widest_gap(w.material);
        scratch.wall_box.push(w.world_box(pad));
        scratch.wall_pad.push(pad);
    }
    {
        let (planes, walls, ph, wh) = (&*planes, &*walls, &*plane_hist, &*wall_hist);
        let (gap, wall_box, wall_pad) = (&scratch.plane_gap, &scratch.wall_box, &scratch.wall_pad);
        match team {
            Some(team) => {
                let (f, t, ro) = (Parts::new(force), Parts::new(torque), Parts::new(roll));
                let (ws, outs) = (Parts::new(&mut scratch.per_thread), Parts::new(&mut scratch.per_grain));
                team.grains(n, grain, &|r, lo, hi| {
                    // SAFETY: the grain's own particles and contact list, the thread's own scratch.
                    let (f, t, ro) = unsafe { (f.get(lo, hi), t.get(lo, hi), ro.get(lo, hi)) };
                    let (ws, out) = unsafe { (&mut ws.get(r, r + 1)[0], &mut outs.get(lo / grain, lo / grain + 1)[0]) };
                    out.clear();
                    range_contacts(
                        &c, lo, f, t, ro, planes, gap, walls, wall_box, wall_pad, ph, wh, ws, out,
                    );
                });
            }
            None => {
                let out = &mut scratch.per_grain[0];
                out.clear();
                range_contacts(
                    &c,
                    0,
                    force,
                    torque,
                    roll,
                    planes,
                    gap,
                    walls,
                    wall_box,
                    wall_pad,
                    ph,
                    wh,
                    &mut scratch.per_thread[0],
                    out,
                );
            }
        }
    }
    scratch.pending = true;
    if team.is_none() {
        gather_now(planes, walls, plane_hist, wall_hist, scratch);
    }
    // With a team, the team's next loop gathers them (`each_grain_gathering`), beside its work.
}

/// Wall contact histories by (particle id, wall, facet).
type WallHistories = ByParticle<(u32, u32, u32)>;

/// The two jobs a geometry pass leaves: the reactions on the geometry (job 0) and the next
/// contact histories (job 1), each one pass in particle order over the pass's contacts.
struct Gather<'a> {
    reactions: std::sync::Mutex<(&'a mut [Plane], &'a mut [Wall])>,
    histories: std::sync::Mutex<(&'a mut PlaneContacts, &'a mut WallHistories)>,
    touches: &'a [Vec<Touch>],
}

impl<'a> Gather<'a> {
    fn new(
        planes: &'a mut [Plane],
        walls: &'a mut [Wall],
        wall_hist: &'a mut WallContacts,
        scratch: &'a mut GeoScratch,
    ) -> Self {
        Gather {
            reactions: std::sync::Mutex::new((planes, walls)),
            histories: std::sync::Mutex::new((&mut scratch.next_planes, &mut wall_hist.next)),
            touches: &scratch.per_grain,
        }
    }

    /// Runs job `r` (none for r ≥ 2).
    fn run(&self, r: usize) {
        let touches = || self.touches.iter().flatten();
        match r {
            0 => {
                let mut g = self.reactions.lock().unwrap_or_else(|e| e.into_inner());
                let (planes, walls) = &mut *g;
                for w in planes.iter_mut() {
                    w.force = Vec3::ZERO;
                    w.torque = Vec3::ZERO;
                }
                for w in walls.iter_mut() {
                    w.force = Vec3::ZERO;
                    w.torque = Vec3::ZERO;
                    if w.record_facets {
                        w.facet_forces.clear();
                        w.facet_forces.resize(w.facet_count(), Vec3::ZERO);
                    }
                }
                for t in touches() {
                    match t.target {
                        Target::Plane(k) => {
                            let w = &mut planes[k as usize];
                            w.force -= t.force;
                            w.torque += (t.xc - w.point()).cross(-t.force);
                        }
                        Target::Wall { wall, facet } => {
                            let w = &mut walls[wall as usize];
                            w.force -= t.force;
                            w.torque += (t.xc - w.origin).cross(-t.force);
                            if let Some(f) = w.facet_forces.get_mut(facet as usize) {
                                *f -= t.force;
                            }
                        }
                    }
                }
            }
            1 => {
                let mut g = self.histories.lock().unwrap_or_else(|e| e.into_inner());
                let (next, walls_next) = &mut *g;
                next.clear();
                walls_next.clear();
                for t in touches() {
                    match t.target {
                        Target::Plane(k) => next.push(((t.id as u64) << 32) | k as u64, t.hist),
                        Target::Wall { wall, facet } => walls_next.push((t.id, wall, facet), t.hist),
                    }
                }
            }
            _ => {}
        }
    }
}

/// The gathered histories replace the old ones.
fn gathered(plane_hist: &mut PlaneContacts, wall_hist: &mut WallContacts, scratch: &mut GeoScratch) {
    core::mem::swap(plane_hist, &mut scratch.next_planes);
    core::mem::swap(&mut wall_hist.map, &mut wall_hist.next);
    scratch.pending = false;
}

/// Gathers the last geometry pass's reactions and histories on this thread, if it left them.
pub(crate) fn gather_now(
    planes: &mut [Plane],
    walls: &mut [Wall],
    plane_hist: &mut PlaneContacts,
    wall_hist: &mut WallContacts,
    scratch: &mut GeoScratch,
) {
    if !scratch.pending {
        return;
    }
    {
        let g = Gather::new(planes, walls, wall_hist, scratch);
        g.run(0);
        g.run(1);
    }
    gathered(plane_hist, wall_hist, scratch);
}

/// `team.each_grain(n, f)`, the last geometry pass's two gathering jobs (if it left them) run
/// first by threads 0 and 1: they share this loop instead of taking one of their own.
#[allow(clippy::too_many_arguments)]
pub(crate) fn each_grain_gathering(
    team: &Team,
    n: usize,
    planes: &mut [Plane],
    walls: &mut [Wall],
    plane_hist: &mut PlaneContacts,
    wall_hist: &mut WallContacts,
    scratch: &mut GeoScratch,
    f: &(dyn Fn(usize, usize, usize) + Sync),
) {
    if !scratch.pending {
        return team.each_grain(n, f);
    }
    {
        let g = Gather::new(planes, walls, wall_hist, scratch);
        team.each_grain_after(n, &|r| g.run(r), f);
    }
    gathered(plane_hist, wall_hist, scratch);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::{HistoryUpdate, SlidingConvention};
    use crate::generate::Rng;
    use crate::geometry::CylinderSide;
    use crate::material::{Interaction, Material};
    use crate::{ParticleSpec, SimOptions, Simulation};

    /// The wall law the geometry pass uses: a test's choice of the scalar law or one instruction
    /// set's eight lanes (all give the same bits, so other tests see no difference).
    pub(super) static CHOICE: crate::lanes::TestChoice = crate::lanes::TestChoice::new();
    /// Batches the eight-lane wall law has evaluated.
    pub(super) static BATCHES: crate::lanes::PerIsa = crate::lanes::PerIsa::new();

    /// 150 spheres (random radii, velocities and spins; one fixed; a second material) falling
    /// into a rising tube on a turning floor, beside a tilted plane, for `threads`; the bits of
    /// the particles' state and of every plane's and wall's force and torque.
    fn tube(contact: ContactOptions, mu_s: f64, sjkr: f64, gamma: f64, threads: usize) -> Vec<u64> {
        let mut t = MaterialTable::new();
        let soil = t.add(Material::new("soil", 1e7, 0.3, 2500.0)).unwrap();
        let clod = t.add(Material::new("clod", 3e7, 0.25, 2000.0)).unwrap();
        let steel = t.add(Material::new("steel", 7e10, 0.3, 7800.0)).unwrap();
        let it = Interaction::new(0.4, mu_s, 0.3)
            .with_cohesion_energy_density(sjkr)
            .with_surface_energy(gamma);
        for (x, y) in [(soil, soil), (soil, clod), (clod, clod), (soil, steel)] {
            t.set_interaction(x, y, it).unwrap();
        }
        // Clod–steel without cohesion: a second material pair against the same walls.
        t.set_interaction(clod, steel, Interaction::new(0.6, 0.5, 0.1)).unwrap();
        let opts = SimOptions {
            contact,
            threads,
            ..SimOptions::default()
        };
        let mut sim = Simulation::new(t, opts).unwrap();
        let up = Vec3::new(0.0, 0.0, 1.0);
        let floor = Plane::new(Vec3::ZERO, up, steel)
            .unwrap()
            .with_angular_velocity(up * 3.0);
        sim.add_plane(floor).unwrap();
        let tilted = Plane::new(Vec3::new(0.0095, 0.0, 0.0), Vec3::new(-1.0, 0.0, 0.4), steel).unwrap();
        sim.add_plane(tilted).unwrap();
        let tube = Wall::cylinder(Vec3::ZERO, up, 0.0105, 0.05, CylinderSide::Inside, steel).unwrap();
        sim.add_wall(tube.with_velocity(up * 0.05)).unwrap();
        let mut rng = Rng::new(11);
        let mut u = |s: f64| s * (2.0 * rng.uniform() - 1.0);
        for i in 0..150 {
            let (x, y, z) = ((i % 5) as f64 - 2.0, ((i / 5) % 5) as f64 - 2.0, (i / 25) as f64);
            let pos = Vec3::new(x * 4.1e-3, y * 4.1e-3, 2.1e-3 + z * 4.1e-3) + Vec3::new(u(2e-4), u(2e-4), u(1e-4));
            let mat = if i % 7 == 0 { clod } else { soil };
            let mut p = ParticleSpec::new(pos, 2e-3 + u(1e-4), mat)
                .with_velocity(Vec3::new(u(0.2), u(0.2), u(0.2) - 0.1))
                .with_angular_velocity(Vec3::new(u(80.0), u(80.0), u(80.0)));
            if i == 12 {
                p = p.fixed();
            }
            sim.add_particle(p).unwrap();
        }
        sim.run(1000).unwrap();
        let p = sim.particles();
        let mut v: Vec<Vec3> = [p.positions(), p.velocities(), p.angular_velocities()].concat();
        v.extend(sim.planes().iter().flat_map(|w| [w.force(), w.torque()]));
        v.extend(sim.walls().iter().flat_map(|w| [w.force(), w.torque()]));
        v.iter().flat_map(|v| [v.x, v.y, v.z]).map(f64::to_bits).collect()
    }

    #[test]
    fn the_eight_lane_wall_law_gives_the_scalar_laws_bits() {
        let models = [
            (SlidingConvention::Liggghts, HistoryUpdate::Project, 0.5, 0.0, 0.0),
            (SlidingConvention::DemEngine, HistoryUpdate::Rotate, 0.3, 2e5, 0.0),
            (SlidingConvention::Liggghts, HistoryUpdate::Rotate, 0.0, 0.0, 0.0),
            (SlidingConvention::Liggghts, HistoryUpdate::Project, 0.5, 0.0, 0.5),
            (SlidingConvention::DemEngine, HistoryUpdate::Rotate, 0.3, 1e5, 2.0),
        ];
        let mut check = crate::lanes::AgainstScalar::new(&CHOICE, [&BATCHES]);
        check.check_contact_models(models, |contact, mu_s, sjkr, gamma, threads| {
            tube(contact, mu_s, sjkr, gamma, threads)
        });
        check.assert_each_ran("eight-lane wall batches evaluated");
    }

    fn h(x: f64) -> ContactHistory {
        ContactHistory {
            shear: Vec3::new(x, 0.0, 0.0),
            rolling: Vec3::ZERO,
        }
    }

    const fn key(id: u64, plane: u64) -> u64 {
        (id << 32) | plane
    }

    #[test]
    fn plane_contacts_find_this_evaluations_contacts_and_nothing_stale() {
        let mut c = PlaneContacts::default();
        c.push(key(5, 0), h(1.0));
        c.push(key(5, 2), h(2.0));
        c.push(key(9, 1), h(3.0));
        assert_eq!(c.get(&key(5, 2)), Some(&h(2.0)));
        assert_eq!(c.get(&key(9, 1)), Some(&h(3.0)));
        assert_eq!(c.get(&key(5, 1)), None);
        assert_eq!(c.get(&key(700, 0)), None);
        // The next evaluation: particle 5 has left both planes; its start index is stale.
        c.clear();
        c.push(key(9, 1), h(4.0));
        assert_eq!(c.get(&key(5, 0)), None);
        assert_eq!(c.get(&key(9, 1)), Some(&h(4.0)));
        assert_eq!(c.len(), 1);
        // Restored from an unsorted list, then particle 9 removed.
        let mut c: PlaneContacts = [(key(9, 3), h(5.0)), (key(2, 0), h(6.0)), (key(9, 0), h(7.0))]
            .into_iter()
            .collect();
        assert_eq!(c.get(&key(9, 3)), Some(&h(5.0)));
        assert_eq!(c.get(&key(9, 0)), Some(&h(7.0)));
        c.retain(|k| k >> 32 != 9);
        assert_eq!(c.get(&key(9, 3)), None);
        assert_eq!(c.get(&key(2, 0)), Some(&h(6.0)));
        assert_eq!(c.iter().count(), 1);
    }
}
