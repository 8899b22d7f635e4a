//! The simulation: particles, planes, materials, contact history, time step and the integrator.
//!
//! Integration is **velocity Verlet** (kick–drift–kick, as LIGGGHTS `fix nve/sphere`): half kick
//! with the old forces, drift of positions and geometry, force evaluation with the half-step
//! velocities (damping, tangential history increment vt·dt), second half kick. Second-order and
//! symplectic for conservative forces; EDEM's default is first-order symplectic Euler.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::bond::{bond_frequencies, Bond, BondCounts, BondInputs, BrokenBond};
use crate::bond_order::BondOrder;
use crate::boundary::{each_grain_gathering, gather_now, geometry_forces, GeoCtx, GeoScratch, PlaneContacts};
use crate::contact::{ContactHistory, ContactOptions, RollingModel};
use crate::error::{check, Result, SimError};
use crate::geometry::Plane;
use crate::geometry::{Wall, WallContacts};
use crate::material::{MaterialId, MaterialTable};
use crate::neighbour::CellGrid;
use crate::pairs::{Hot, PairCtx, PairList, ParticleView, Stale};
use crate::particles::{ParticleSpec, Particles};
use crate::periodic::Periodic;
use crate::team::{Parts, Team};
use crate::vec3::Vec3;

/// How the time step is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeStep {
    /// A fraction of the Rayleigh time of the smallest particle (EDEM's auto step uses 0.2).
    RayleighFraction(f64),
    /// A fixed step (s).
    Fixed(f64),
}

/// Options of a simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    /// Gravitational acceleration (m/s²).
    pub gravity: Vec3,
    /// Contact-law options.
    pub contact: ContactOptions,
    /// Time-step choice.
    pub time_step: TimeStep,
    /// Steps above this fraction of the Rayleigh time produce a warning (EDEM's normal range ends at 0.4).
    pub warn_rayleigh_fraction: f64,
    /// Steps above this fraction of the Rayleigh time are an error unless `allow_large_time_step`.
    pub max_rayleigh_fraction: f64,
    /// Accept a step above `max_rayleigh_fraction` (the CLI's `--force`).
    pub allow_large_time_step: bool,
    /// Largest expected impact speed (m/s), for the Hertz contact-time check; `None` skips it.
    pub expected_impact_speed: Option<f64>,
    /// Verlet skin of the particle–particle neighbour list (m, ≥ 0): the list holds every pair
    /// within the interaction range plus the skin and is rebuilt only once some particle has moved
    /// more than half the skin since the last build. `None` uses 0.1 × the largest diameter;
    /// `Some(0.0)` rebuilds whenever anything moved.
    pub neighbour_skin: Option<f64>,
    /// Worker threads for the force loop and the per-particle updates: 0 = all cores (scenes below
    /// a few thousand particles stay on one thread, where threading costs more than it gains).
    /// Results are identical bit for bit for every thread count.
    pub threads: usize,
    /// Periodic boundaries (none by default): each repeating axis must hold at least three
    /// neighbour cells (3 × (2 R_max + JKR gap + skin)).
    pub periodic: Periodic,
    /// Re-sort the particles cell by cell every this many steps (0 = never, the default), as
    /// LIGGGHTS' `atom_modify sort`: particles that are near in space stay near in memory, and
    /// the threads' index ranges stay compact regions, so few pairs cross between them. At fixed
    /// steps, so a restart sorts where the first run did. A sort changes the order of the force
    /// sums, so a run differs from an unsorted one by round-off (then chaotically).
    pub sort_every: u64,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            gravity: Vec3::new(0.0, 0.0, -9.81),
            contact: ContactOptions::default(),
            time_step: TimeStep::RayleighFraction(0.2),
            warn_rayleigh_fraction: 0.4,
            max_rayleigh_fraction: 1.0,
            allow_large_time_step: false,
            expected_impact_speed: None,
            neighbour_skin: None,
            threads: 0,
            sort_every: 0,
            periodic: Periodic::NONE,
        }
    }
}

/// What the time-step check found.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeStepReport {
    /// The step in use (s).
    pub dt: f64,
    /// Smallest Rayleigh time over the free particles (s).
    pub rayleigh: f64,
    /// Shortest Hertz contact time at `expected_impact_speed`, self-collision estimate (s).
    pub hertz_contact_time: Option<f64>,
    /// Shortest bond period T = 2π√(m*/(max(Sn, St)·A)) (reference §3.5) over the bonded material
    /// pairs, for their smallest free particles; `None` without bond parameters. A warning is given
    /// when dt > T/20.
    pub bond_period: Option<f64>,
    /// Verlet stability limit 2/ω of the fastest bond mode, rotational modes included (s); a larger
    /// step is [`SimError::BondTimeStepTooLarge`] unless `allow_large_time_step`.
    pub bond_stability_limit: Option<f64>,
    /// Human-readable warnings (empty when the step is comfortable).
    pub warnings: Vec<String>,
}

/// Rayleigh time T_R = πR√(ρ/G)/(0.1631ν + 0.8766) (s).
pub fn rayleigh_time(radius: f64, density: f64, shear_modulus: f64, poisson_ratio: f64) -> f64 {
    core::f64::consts::PI * radius * (density / shear_modulus).sqrt() / (0.1631 * poisson_ratio + 0.8766)
}

/// Hertz contact duration t_c = 2.868 (m*²/(R* E*² v))^{1/5} (s).
pub fn hertz_contact_time(m_eff: f64, r_eff: f64, e_eff: f64, speed: f64) -> f64 {
    2.868 * (m_eff * m_eff / (r_eff * e_eff * e_eff * speed)).powf(0.2)
}

/// A DEM simulation. Build with [`Simulation::new`], add particles and planes, then call
/// [`Simulation::step`].
#[derive(Debug, Clone)]
pub struct Simulation {
    materials: MaterialTable,
    options: SimOptions,
    particles: Particles,
    planes: Vec<Plane>,
    walls: Vec<Wall>,
    wall_contacts: WallContacts,
    pp_contacts: PairList,
    pw_contacts: PlaneContacts,
    scratch: GeoScratch,
    roll: Vec<f64>,
    weights: Weights,
    grid: CellGrid,
    next_id: u32,
    dt: f64,
    time: f64,
    steps: u64,
    prepared: bool,
    max_gap: f64,
    report: Option<TimeStepReport>,
    bonds: BondState,
    /// Worker team when more than one thread is configured.
    team: Option<Arc<Team>>,
    /// Fewest particles for which the team is used.
    par_min: usize,
    /// Whether any particle has an external force or torque (set by `prepare`).
    external: bool,
}

/// The team when a scene of `n` particles is large enough to use it.
fn active_team(team: &Option<Arc<Team>>, n: usize, par_min: usize) -> Option<&Team> {
    team.as_deref().filter(|_| n >= par_min)
}

/// What a force evaluation starts each body's loads from: its weight (none for a kinematic body)
/// plus its external force, its external torque, and no rolling resistance.
#[derive(Clone, Copy)]
struct BodyLoads<'a> {
    /// Each body's weight ([`Weights`]).
    weight: &'a [Vec3],
    /// External forces and torques, when any is set.
    ext: Option<(&'a [Vec3], &'a [Vec3])>,
}

impl BodyLoads<'_> {
    /// Sets body `k`'s starting loads in the force, torque and rolling slices.
    #[inline(always)]
    fn start(&self, k: usize, f: &mut [Vec3], t: &mut [Vec3], r: &mut [f64]) {
        f[k] = self.weight[k];
        t[k] = Vec3::ZERO;
        if let Some((ef, et)) = self.ext {
            f[k] += ef[k];
            t[k] = et[k];
        }
        r[k] = 0.0;
    }
}

/// Each body's weight, g/(1/m) (zero for a kinematic body), kept for the particles' layout and
/// the gravity it was computed for: three divisions per body and step saved (about a quarter
/// of the kick-drift pass of a small scene), the same bits.
#[derive(Debug, Clone, Default)]
struct Weights {
    key: Option<(u64, [u64; 3])>,
    of: Vec<Vec3>,
}

impl Weights {
    /// The weights of `p`'s bodies under `gravity`.
    fn get(&mut self, p: &Particles, gravity: Vec3) -> &[Vec3] {
        let key = (p.layout, [gravity.x, gravity.y, gravity.z].map(f64::to_bits));
        if self.key != Some(key) || self.of.len() != p.len() {
            self.of.clear();
            let w = |&im: &f64| if im > 0.0 { gravity / im } else { Vec3::ZERO };
            self.of.extend(p.inv_mass.iter().map(w));
            self.key = Some(key);
        }
        &self.of
    }
}

/// Ends body `k`'s step: the EDEM type A rolling torque, then with KICK the second half kick
/// (v += F·h/m, ω += T·h/I); whether its state is finite (always true without KICK).
///
/// Rolling: τ = −Σ μr Fn R_arm ω̂. Guard: the direction and the cap come from the spin the body
/// would have at the next force evaluation without rolling friction, ω_pred = ω + dt·T_other/I;
/// |τ| ≤ |ω_pred| I/dt, so one step can stop the spin but never reverse it, and a body whose
/// driving torque is below μr Fn R stays at rest instead of creeping. Branch-free (selects, `&`
/// not `&&`) so loops of it compile to vector code; a body the cap does not apply to keeps its
/// torque bit for bit.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn roll_kick_one<const KICK: bool>(
    k: usize,
    t: &mut [Vec3],
    v: &mut [Vec3],
    w: &mut [Vec3],
    x: &[Vec3],
    f: &[Vec3],
    im: &[f64],
    ii: &[f64],
    r: &[f64],
    step_dt: f64,
    h: f64,
) -> bool {
    let w_pred = w[k] + t[k] * (step_dt * ii[k]);
    let wn = w_pred.norm();
    let cap = if step_dt > 0.0 {
        wn / (ii[k] * step_dt)
    } else {
        f64::INFINITY
    };
    let capped = t[k] - w_pred * (r[k].min(cap) / wn);
    let apply = (r[k] > 0.0) & (ii[k] > 0.0) & (wn > 0.0);
    t[k] = Vec3::new(
        if apply { capped.x } else { t[k].x },
        if apply { capped.y } else { t[k].y },
        if apply { capped.z } else { t[k].z },
    );
    if !KICK {
        return true;
    }
    v[k] += f[k] * (h * im[k]);
    w[k] += t[k] * (h * ii[k]);
    // 0·a is 0 for finite a and NaN for ±∞ or NaN: the sum is 0 only if all are finite.
    let z = |a: Vec3| a.x * 0.0 + a.y * 0.0 + a.z * 0.0;
    z(x[k]) + z(v[k]) + z(w[k]) == 0.0
}

/// Bodies per block of the fused end-of-step and kick-drift pass ([`Simulation::run`]).
const DRIFT_BLOCK: usize = 64;

/// With `threads = 0`, scenes smaller than this stay on one thread (a parallel region costs a few
/// microseconds; a particle-step a fraction of one).
const AUTO_PARALLEL_MIN: usize = 4000;

/// Most time steps a run may take: beyond any real run, and where step counts stop being exact
/// in f64 (the scene and soil-bin files refuse more).
pub const MAX_STEPS: u64 = 1 << 53;

/// Particle ids one simulation may hand out (2²⁸): the bond step's id → storage-slot table is as
/// long as the largest id (4 bytes each, so at most 1 GiB), and a checkpoint announcing more is
/// refused rather than allocated.
pub const MAX_PARTICLE_IDS: u32 = 1 << 28;

/// Bonds and their bookkeeping.
#[derive(Debug, Clone, Default)]
struct BondState {
    bonds: Vec<Bond>,
    /// Per ordered material pair (a·n + b): formation done.
    formed: Vec<bool>,
    /// Whether any material pair in use has bond parameters.
    active: bool,
    /// The bonds' storage order (by their particles' slots) and each particle's bonds in
    /// formation order, for the sums.
    order: BondOrder,
    broken_total: u64,
    /// Counters and events of the current step.
    formed_step: usize,
    events: Vec<BrokenBond>,
    counts: BondCounts,
    history: Vec<BondCounts>,
}

impl Simulation {
    /// An empty simulation over `materials`.
    pub fn new(materials: MaterialTable, options: SimOptions) -> Result<Self> {
        check(
            || "gravity".into(),
            options.gravity.norm(),
            options.gravity.is_finite(),
            "finite",
        )?;
        if let Some(skin) = options.neighbour_skin {
            check(
                || "neighbour_skin".into(),
                skin,
                skin.is_finite() && skin >= 0.0,
                "finite and >= 0 m",
            )?;
        }
        if let RollingModel::Epsd { viscous_damping } = options.contact.rolling {
            check(
                || "rolling.viscous_damping".into(),
                viscous_damping,
                viscous_damping >= 0.0,
                ">= 0",
            )?;
        }
        let threads = match options.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            t => t,
        };
        // Threads the system refuses only cost speed: the ranges follow the team's actual size.
        let team = (threads > 1).then(|| Arc::new(Team::new(threads)));
        let par_min = if options.threads == 0 { AUTO_PARALLEL_MIN } else { 0 };
        Ok(Simulation {
            team,
            par_min,
            external: false,
            materials,
            options,
            particles: Particles::default(),
            planes: Vec::new(),
            walls: Vec::new(),
            wall_contacts: WallContacts::default(),
            pp_contacts: PairList::default(),
            pw_contacts: PlaneContacts::default(),
            scratch: GeoScratch::default(),
            roll: Vec::new(),
            weights: Weights::default(),
            grid: CellGrid::default(),
            next_id: 0,
            dt: 0.0,
            time: 0.0,
            steps: 0,
            prepared: false,
            max_gap: 0.0,
            report: None,
            bonds: BondState::default(),
        })
    }

    /// Adds a particle and returns its stable id (ids count up from 0 and are never reused; at most
    /// [`MAX_PARTICLE_IDS`] in one simulation). Rejects non-positive radii, non-finite state and
    /// unknown materials, naming the field.
    pub fn add_particle(&mut self, s: ParticleSpec) -> Result<u32> {
        let id = self.next_id;
        let f = |field: &'static str| move || format!("particle {id}.{field}");
        check(f("radius"), s.radius, s.radius > 0.0, "> 0 m")?;
        for (name, v) in [
            ("position", s.position),
            ("velocity", s.velocity),
            ("angular_velocity", s.angular_velocity),
        ] {
            check(f(name), v.norm(), v.is_finite(), "finite")?;
        }
        let m = self
            .materials
            .material(s.material)
            .ok_or_else(|| SimError::UnknownMaterial {
                field: format!("particle {id}.material"),
                id: s.material as usize,
                count: self.materials.len(),
            })?;
        let mass = m.density * 4.0 / 3.0 * core::f64::consts::PI * s.radius.powi(3);
        let (im, ii) = if s.fixed {
            (0.0, 0.0)
        } else {
            (1.0 / mass, 1.0 / (0.4 * mass * s.radius * s.radius))
        };
        if id >= MAX_PARTICLE_IDS {
            return Err(SimError::TooManyParticles);
        }
        self.next_id = id + 1;
        self.particles.push(id, &s, im, ii);
        self.prepared = false;
        Ok(id)
    }

    /// Adds a plane and returns its index.
    pub fn add_plane(&mut self, p: Plane) -> Result<usize> {
        if self.materials.material(p.material).is_none() {
            return Err(SimError::UnknownMaterial {
                field: format!("plane {}.material", self.planes.len()),
                id: p.material as usize,
                count: self.materials.len(),
            });
        }
        self.planes.push(p);
        self.prepared = false;
        Ok(self.planes.len() - 1)
    }

    /// The particles.
    pub fn particles(&self) -> &Particles {
        &self.particles
    }

    /// Mutable particle state (values only). Changing radii or materials is not possible here.
    pub fn particles_mut(&mut self) -> &mut Particles {
        // Forces must be re-evaluated from the edited state before the next kick.
        self.prepared = false;
        &mut self.particles
    }

    /// The planes.
    pub fn planes(&self) -> &[Plane] {
        &self.planes
    }

    /// Adds a wall (box, cylinder or mesh) and returns its index (the wall part of contact keys).
    pub fn add_wall(&mut self, w: Wall) -> Result<usize> {
        if self.materials.material(w.material).is_none() {
            return Err(SimError::UnknownMaterial {
                field: format!("wall {}.material", self.walls.len()),
                id: w.material as usize,
                count: self.materials.len(),
            });
        }
        self.walls.push(w);
        self.prepared = false;
        Ok(self.walls.len() - 1)
    }

    /// The walls, with the force and torque of the last evaluation.
    pub fn walls(&self) -> &[Wall] {
        &self.walls
    }

    /// Wall `k`, to change its prescribed motion (`velocity`, `angular_velocity`) mid-run, e.g. to
    /// start lifting a cylinder; `None` if there is no such wall.
    pub fn wall_mut(&mut self, k: usize) -> Option<&mut Wall> {
        self.walls.get_mut(k)
    }

    /// Plane `k`, to change its prescribed motion mid-run (a platen starting to move).
    pub fn plane_mut(&mut self, k: usize) -> Option<&mut Plane> {
        self.planes.get_mut(k)
    }

    /// Turns wall `k`'s contacts off (a mould removed) or back on; it keeps its index, pose and
    /// motion. Returns false if there is no such wall.
    pub fn set_wall_enabled(&mut self, k: usize, enabled: bool) -> bool {
        match self.walls.get_mut(k) {
            Some(w) => {
                w.enabled = enabled;
                true
            }
            None => false,
        }
    }

    /// Number of particle–wall contacts (walls added with [`Simulation::add_wall`]) at the last evaluation.
    pub fn wall_contact_count(&self) -> usize {
        self.wall_contacts.len()
    }

    /// The material table.
    pub fn materials(&self) -> &MaterialTable {
        &self.materials
    }

    /// The options.
    pub fn options(&self) -> &SimOptions {
        &self.options
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Number of steps taken.
    pub fn step_count(&self) -> u64 {
        self.steps
    }

    /// The time step (s), resolving and checking it first if needed.
    pub fn time_step(&mut self) -> Result<f64> {
        self.prepare()?;
        Ok(self.dt)
    }

    /// The time-step check of the current configuration.
    pub fn time_step_report(&mut self) -> Result<&TimeStepReport> {
        self.prepare()?;
        // prepare() always stores a report.
        Ok(self.report.get_or_insert_with(|| TimeStepReport {
            dt: self.dt,
            rayleigh: f64::INFINITY,
            hertz_contact_time: None,
            bond_period: None,
            bond_stability_limit: None,
            warnings: Vec::new(),
        }))
    }

    /// Changes the time-step rule; checked at the next step.
    pub fn set_time_step(&mut self, ts: TimeStep) {
        self.options.time_step = ts;
        self.prepared = false;
    }

    /// Number of particle–particle contacts (interacting pairs, JKR gaps included) at the last evaluation.
    pub fn particle_contact_count(&self) -> usize {
        self.pp_contacts.len()
    }

    /// Particle–particle contacts at the last evaluation as (lower id, higher id, history seen from
    /// the lower id), in no particular order. JKR contacts across a gap are included (check the
    /// overlap if that matters).
    pub fn particle_contacts(&self) -> impl Iterator<Item = (u32, u32, ContactHistory)> + '_ {
        let ids = &self.particles.id;
        let l = &self.pp_contacts;
        let carried = l.carry.iter().map(|(k, h)| ((k >> 32) as u32, *k as u32, *h));
        let listed = l
            .pairs
            .iter()
            .enumerate()
            .filter(|(k, _)| l.active[*k])
            .map(move |(k, &(a, b))| {
                let (x, y) = (ids[a as usize], ids[b as usize]);
                (x.min(y), x.max(y), crate::pairs::oriented(l.history(k), x > y))
            });
        carried.chain(listed)
    }

    /// Heap bytes held by the particle arrays, the contact storage and the bonds (capacities, not
    /// lengths) — everything that grows with the particle count; the cell grid is included.
    pub fn memory_bytes(&self) -> usize {
        use core::mem::size_of;
        fn cap<T>(v: &Vec<T>) -> usize {
            v.capacity() * size_of::<T>()
        }
        let p = &self.particles;
        let particles = cap(&p.id)
            + cap(&p.position)
            + cap(&p.velocity)
            + cap(&p.angular_velocity)
            + cap(&p.force)
            + cap(&p.torque)
            + cap(&p.ext_force)
            + cap(&p.ext_torque)
            + cap(&p.radius)
            + cap(&p.inv_mass)
            + cap(&p.inv_inertia)
            + cap(&p.material)
            + cap(&self.roll)
            + cap(&self.weights.of);
        let walls = self.pw_contacts.memory_bytes();
        let b = &self.bonds;
        let bonds = cap(&b.bonds) + b.order.memory_bytes();
        particles + self.pp_contacts.memory_bytes() + self.grid.memory_bytes() + walls + bonds
    }

    /// Entries of the particle–particle neighbour (Verlet) list: pairs within the interaction
    /// range plus the skin, in contact or not.
    pub fn neighbour_list_len(&self) -> usize {
        self.pp_contacts.pairs.len()
    }

    /// Number of particle–plane contacts at the last evaluation.
    pub fn plane_contact_count(&self) -> usize {
        self.pw_contacts.len()
    }

    /// Translational plus rotational kinetic energy of the free particles (J).
    pub fn kinetic_energy(&self) -> f64 {
        let p = &self.particles;
        let mut e = 0.0;
        for i in 0..p.len() {
            if p.inv_mass[i] > 0.0 {
                e += 0.5 * p.velocity[i].norm2() / p.inv_mass[i];
                e += 0.5 * p.angular_velocity[i].norm2() / p.inv_inertia[i];
            }
        }
        e
    }

    /// Reorders the particle arrays cell by cell for memory locality. Ids and contact history are kept.
    pub fn sort_spatially(&mut self) {
        let cell = self.interaction_cell(self.particles.max_radius());
        let per = self.options.periodic;
        for x in &mut self.particles.position {
            *x = per.wrap(*x);
        }
        self.grid.build(&self.particles.position, cell, &per);
        let order = self.grid.sorted_indices().to_vec();
        self.pp_contacts.invalidate(&self.particles.id);
        self.particles.permute(&order);
        self.roll.resize(self.particles.len(), 0.0);
    }

    /// The neighbour grid's cell for particles up to `rmax` (m).
    fn interaction_cell(&self, rmax: f64) -> f64 {
        (2.0 * rmax + self.max_gap).max(1e-12)
    }

    /// Resolves and checks the time step, checks every needed interaction exists and evaluates the
    /// initial forces. Called by [`Simulation::step`] when needed.
    pub fn prepare(&mut self) -> Result<()> {
        if self.prepared {
            return Ok(());
        }
        let p = &self.particles;
        // Every material that can touch another needs an interaction.
        let mut used: Vec<MaterialId> = p.material.clone();
        used.sort_unstable();
        used.dedup();
        let mut max_gap: f64 = 0.0;
        let rmax = p.max_radius();
        for (k, &a) in used.iter().enumerate() {
            for &b in &used[k..] {
                let pp = self.materials.require_pair(a, b)?;
                max_gap = max_gap.max(-pp.jkr_cutoff(rmax));
            }
            for w in &self.planes {
                self.materials.require_pair(a, w.material)?;
            }
        }
        self.max_gap = max_gap;

        // A period must hold three neighbour cells of the pair list and of bond formation, or the
        // grid could not find every pair across the seam.
        let per = self.options.periodic;
        if per.any() {
            let skin = self.options.neighbour_skin.unwrap_or(0.2 * rmax);
            let mut reach = 2.0 * rmax + max_gap + skin;
            for a in 0..self.materials.len() {
                for b in 0..self.materials.len() {
                    if let Some(bp) = self.materials.bond(a as MaterialId, b as MaterialId) {
                        reach = reach.max(bp.contact_radius.reach(rmax));
                    }
                }
            }
            for k in 0..3 {
                if let Some((lo, hi)) = per.axis(k) {
                    let name = ["x", "y", "z"][k];
                    check(
                        || format!("periodic.{name} (period, for particles up to {rmax} m)"),
                        hi - lo,
                        hi - lo >= 3.0 * reach,
                        ">= 3 x (2 R_max + JKR gap + skin)",
                    )?;
                }
            }
            for x in &mut self.particles.position {
                *x = per.wrap(*x);
            }
        }
        let p = &self.particles;

        // Time step.
        let mut rayleigh = f64::INFINITY;
        let mut t_hertz: Option<f64> = None;
        for i in 0..p.len() {
            if p.inv_mass[i] == 0.0 {
                continue;
            }
            let Some(m) = self.materials.material(p.material[i]) else {
                continue;
            };
            rayleigh = rayleigh.min(rayleigh_time(p.radius[i], m.density, m.shear_modulus, m.poisson_ratio));
            if let Some(v) = self.options.expected_impact_speed {
                // Self-collision estimate as LIGGGHTS' check/timestep/gran: m* = m, R* = R/2.
                let e_eff = self
                    .materials
                    .pair(p.material[i], p.material[i])
                    .map(|q| q.e_eff)
                    .unwrap_or(0.0);
                if e_eff > 0.0 && v > 0.0 {
                    let t = hertz_contact_time(1.0 / p.inv_mass[i], p.radius[i] / 2.0, e_eff, v);
                    t_hertz = Some(t_hertz.map_or(t, |x: f64| x.min(t)));
                }
            }
        }
        let dt = match self.options.time_step {
            TimeStep::Fixed(dt) => {
                check(|| "time_step".into(), dt, dt > 0.0, "> 0 s")?;
                dt
            }
            TimeStep::RayleighFraction(f) => {
                check(|| "time_step.rayleigh_fraction".into(), f, f > 0.0, "> 0")?;
                if !rayleigh.is_finite() {
                    return Err(SimError::InvalidParameter {
                        field: "time_step.rayleigh_fraction".into(),
                        value: f,
                        expected: "at least one free particle to take a Rayleigh time from",
                    });
                }
                f * rayleigh
            }
        };
        let mut warnings = Vec::new();
        if rayleigh.is_finite() {
            let frac = dt / rayleigh;
            if frac > self.options.max_rayleigh_fraction && !self.options.allow_large_time_step {
                return Err(SimError::TimeStepTooLarge {
                    dt,
                    limit: self.options.max_rayleigh_fraction * rayleigh,
                    rayleigh,
                    fraction: 100.0 * frac,
                });
            }
            if frac > self.options.warn_rayleigh_fraction {
                warnings.push(format!(
                    "time step {dt:e} s is {:.0} % of the Rayleigh time {rayleigh:e} s (normal range 10-40 %)",
                    100.0 * frac
                ));
            }
        }
        if let Some(t) = t_hertz {
            if dt > t / 20.0 {
                warnings.push(format!(
                    "time step {dt:e} s resolves the Hertz contact time {t:e} s in fewer than 20 steps"
                ));
            }
        }
        // EPSD rolling stiffness kr = 2.25 kn μr² R*² against the rolling inertia Ir: for two equal
        // spheres ω_r = √(2.25/5.6)·μr·ω_n, ω_n = π/t_c of the normal mode, so its period
        // 2t_c/(0.634 μr) is never shorter than the Hertz one for μr ≤ 1 (checked all the same).
        if let (RollingModel::Epsd { .. }, Some(t)) = (self.options.contact.rolling, t_hertz) {
            let mut mu_r: f64 = 0.0;
            for (k, &a) in used.iter().enumerate() {
                for &b in &used[k..] {
                    mu_r = mu_r.max(self.materials.pair(a, b).map_or(0.0, |q| q.mu_r));
                }
            }
            if mu_r > 0.0 {
                let t_roll = 2.0 * t / ((2.25f64 / 5.6).sqrt() * mu_r);
                if dt > t_roll / 20.0 {
                    warnings.push(format!(
                        "time step {dt:e} s resolves the EPSD rolling period {t_roll:e} s in fewer than 20 steps"
                    ));
                }
            }
        }
        // Bond stiffness (reference §3.5), per bonded material pair in use, for its smallest free
        // particles (shortest period: m*/A falls with the radius).
        let mut bond_period: Option<f64> = None;
        let mut bond_limit: Option<f64> = None;
        let mut active = false;
        let mut smallest: Vec<Option<usize>> = vec![None; self.materials.len()];
        for i in 0..p.len() {
            if p.inv_mass[i] > 0.0 {
                let s = &mut smallest[p.material[i] as usize];
                if s.is_none_or(|k| p.radius[i] < p.radius[k]) {
                    *s = Some(i);
                }
            }
        }
        for (k, &a) in used.iter().enumerate() {
            for &b in &used[k..] {
                let Some(bp) = self.materials.bond(a, b) else {
                    continue;
                };
                active = true;
                // A side without free particles is kinematic: infinite mass, the other side's radius.
                let side = |s: Option<usize>, o: Option<usize>| match (s, o) {
                    (Some(i), _) => Some((p.inv_mass[i], p.inv_inertia[i], p.radius[i])),
                    (None, Some(j)) => Some((0.0, 0.0, p.radius[j])),
                    (None, None) => None,
                };
                let (sa, sb) = (smallest[a as usize], smallest[b as usize]);
                let (Some(x), Some(y)) = (side(sa, sb), side(sb, sa)) else {
                    continue;
                };
                let (t, w) = bond_frequencies(bp, (x.0, y.0), (x.1, y.1), (x.2, y.2));
                bond_period = Some(bond_period.map_or(t, |q: f64| q.min(t)));
                if w > 0.0 {
                    let l = 2.0 / w;
                    bond_limit = Some(bond_limit.map_or(l, |q: f64| q.min(l)));
                }
            }
        }
        if let (Some(t), Some(l)) = (bond_period, bond_limit) {
            if dt > l && !self.options.allow_large_time_step {
                return Err(SimError::BondTimeStepTooLarge {
                    dt,
                    limit: l,
                    period: t,
                    recommended: t / 20.0,
                });
            }
        }
        if let Some(t) = bond_period {
            if dt > t / 20.0 {
                warnings.push(format!(
                    "time step {dt:e} s resolves the bond period {t:e} s in fewer than 20 steps"
                ));
            }
        }
        self.bonds.active = active;
        self.dt = dt;
        self.report = Some(TimeStepReport {
            dt,
            rayleigh,
            hertz_contact_time: t_hertz,
            bond_period,
            bond_stability_limit: bond_limit,
            warnings,
        });
        self.roll.resize(self.particles.len(), 0.0);
        self.external = self.particles.has_external_loads();
        // Initial forces: no history increment (dt = 0) since no time has passed.
        self.compute_forces(0.0, None, false);
        // Positions were checked when added; only the rolling guard is wanted here.
        let _ = self.finish_step(None);
        self.record_bond_counts();
        self.prepared = true;
        Ok(())
    }

    /// Advances one time step (velocity Verlet). Stops with [`SimError::NonFinite`] naming the
    /// particle and step if any state became NaN or infinite.
    pub fn step(&mut self) -> Result<()> {
        self.run(1)
    }

    fn record_bond_counts(&mut self) {
        let b = &mut self.bonds;
        let c = BondCounts {
            step: self.steps,
            time: self.time,
            intact: b.bonds.len(),
            broken_total: b.broken_total,
            formed: b.formed_step,
            broken: b.events.len(),
        };
        b.counts = c;
        if c.formed > 0 || c.broken > 0 {
            match b.history.last_mut() {
                Some(last) if last.step == c.step => *last = c,
                _ => b.history.push(c),
            }
        }
    }

    /// Number of intact bonds.
    pub fn bonds_intact(&self) -> usize {
        self.bonds.bonds.len()
    }

    /// Number of bonds broken since the start.
    pub fn bonds_broken(&self) -> u64 {
        self.bonds.broken_total
    }

    /// The intact bonds (loads on the lower-id particle, current bond frame), in storage order:
    /// sorted by their particles' storage slots when they last changed, each broken bond's place
    /// since taken by the last one. The order changes no result (each particle sums its bonds'
    /// loads in formation order).
    pub fn bonds(&self) -> &[Bond] {
        &self.bonds.bonds
    }

    /// Panics unless the bonds' per-particle lists are whole (tests).
    #[cfg(test)]
    pub(crate) fn check_bond_order(&self) {
        self.bonds.order.check(&self.bonds.bonds);
    }

    /// Bond counts of the last step (formed and broken during it, intact and broken totals after it).
    pub fn bond_counts(&self) -> BondCounts {
        self.bonds.counts
    }

    /// Bond counts of every step at which a bond formed or broke, in step order; counts are constant
    /// between entries, so this is the full time series of intact and broken bonds.
    pub fn bond_count_history(&self) -> &[BondCounts] {
        &self.bonds.history
    }

    /// The bonds that broke during the last step.
    pub fn bonds_broken_last_step(&self) -> &[BrokenBond] {
        &self.bonds.events
    }

    /// Runs `n` steps (velocity Verlet), stopping at the first error: the same bits as `n` calls
    /// of [`Simulation::step`], faster. Within one call, each step's second half kick runs in one
    /// pass with the next step's first (but not across a spatial sort), which saves a pass over
    /// every particle and, on a team, a synchronisation per step.
    pub fn run(&mut self, n: u64) -> Result<()> {
        if n == 0 {
            return Ok(());
        }
        self.prepare()?;
        let dt = self.dt;
        // The last step's second half kick (with its rolling torque and finite check) is due.
        let mut due = false;
        for _ in 0..n {
            let sort =
                self.options.sort_every > 0 && self.steps > 0 && self.steps.is_multiple_of(self.options.sort_every);
            if sort {
                if due {
                    self.finish_step(Some(0.5 * dt))?;
                    due = false;
                }
                self.sort_spatially();
            }
            let (moved, finite) = self.kick_drift(0.5 * dt, dt, due);
            if !finite {
                // The step that left a non-finite state: its particles as it left them (a bad
                // one skips the next drift), the step count not yet advanced.
                self.name_non_finite()?;
            }
            self.bonds.formed_step = 0;
            self.bonds.events.clear();
            for w in &mut self.planes {
                w.advance(dt);
            }
            for w in &mut self.walls {
                w.advance(dt);
            }
            self.time += dt;
            self.steps += 1;
            self.compute_forces(dt, moved, true);
            self.record_bond_counts();
            due = true;
        }
        self.finish_step(Some(0.5 * dt))
    }

    /// Keeps only the particles for which `keep(id, position)` is true (e.g. removing escaped ones);
    /// the bonds of removed particles go with them, contacts are rebuilt at the next evaluation.
    /// Ids are never reused. Returns the number removed.
    pub fn retain_particles(&mut self, mut keep: impl FnMut(u32, Vec3) -> bool) -> usize {
        let p = &self.particles;
        let order: Vec<u32> = (0..p.len() as u32)
            .filter(|&k| keep(p.id[k as usize], p.position[k as usize]))
            .collect();
        let removed = p.len() - order.len();
        if removed > 0 {
            self.pp_contacts.invalidate(&self.particles.id);
            self.particles.permute(&order);
            let ids: std::collections::HashSet<u32> = self.particles.id.iter().copied().collect();
            let b = &mut self.bonds;
            let keep: Vec<bool> = b
                .bonds
                .iter()
                .map(|b| ids.contains(&b.i) && ids.contains(&b.j))
                .collect();
            b.order.retain(&mut b.bonds, |k| keep[k]);
            self.pp_contacts
                .carry
                .retain(|&(k, _)| ids.contains(&((k >> 32) as u32)) && ids.contains(&(k as u32)));
            self.pw_contacts.retain(|k| ids.contains(&((k >> 32) as u32)));
            self.roll.resize(self.particles.len(), 0.0);
            self.prepared = false;
        }
        removed
    }

    /// First half kick and drift, fused: v += F·h/m, ω += T·h/I, x += v·dt; then each body's
    /// starting loads for the evaluation that follows ([`BodyLoads`]). With `finish`, each body
    /// first ends the last step ([`roll_kick_one`]: its rolling torque and second half kick,
    /// the same `h`) in the same pass. Returns whether any particle moved more than half the
    /// Verlet skin from the list's reference positions (`None` when the list has none to compare
    /// with), and whether the finished step left every state finite (a body that did not skips
    /// this drift, so it is named as the step left it).
    fn kick_drift(&mut self, h: f64, dt: f64, finish: bool) -> (Option<bool>, bool) {
        let par = active_team(&self.team, self.particles.len(), self.par_min);
        let per = self.options.periodic;
        let external = self.external;
        let weight = self.weights.get(&self.particles, self.options.gravity);
        let p = &mut self.particles;
        let roll = &mut self.roll;
        let (refs, hot) = self.pp_contacts.drift_views(p.layout, p.len());
        let fresh = hot.is_some();
        let hot = hot.unwrap_or_default();
        /// The kick and drift of body `k`.
        #[allow(clippy::too_many_arguments)]
        #[inline(always)]
        fn drift_one<const PER: bool, const HOT: bool>(
            k: usize,
            x: &mut [Vec3],
            v: &mut [Vec3],
            w: &mut [Vec3],
            f: &mut [Vec3],
            t: &mut [Vec3],
            r: &mut [f64],
            im: &[f64],
            ii: &[f64],
            loads: &BodyLoads<'_>,
            hot: &mut [Hot],
            h: f64,
            dt: f64,
            per: &Periodic,
        ) {
            v[k] += f[k] * (h * im[k]);
            w[k] += t[k] * (h * ii[k]);
            // The coming evaluation's starting loads, while these lines are at hand: it saves
            // that evaluation a pass over every particle (and a team sync).
            loads.start(k, f, t, r);
            x[k] += v[k] * dt;
            if PER {
                // Centres stay in the period (at fixed steps, so a restart wraps the same way).
                x[k] = per.wrap(x[k]);
            }
            if HOT {
                // The pair kernel's packed copy, while the values are at hand.
                hot[k].set_motion(x[k], v[k], w[k]);
            }
        }
        /// The kick and drift of every particle (wrapped into the period along periodic axes),
        /// with FIN after ending the last step; then whether any moved more than the list allows
        /// (or to NaN) since the last build, and whether the ended step was finite.
        #[allow(clippy::too_many_arguments)]
        #[inline(always)]
        fn drift<const PER: bool, const HOT: bool, const FIN: bool>(
            x: &mut [Vec3],
            v: &mut [Vec3],
            w: &mut [Vec3],
            f: &mut [Vec3],
            t: &mut [Vec3],
            r: &mut [f64],
            im: &[f64],
            ii: &[f64],
            loads: BodyLoads<'_>,
            hot: &mut [Hot],
            refs: Option<(&[Vec3], f64)>,
            h: f64,
            dt: f64,
            per: &Periodic,
        ) -> (bool, bool) {
            let n = x.len();
            let (v, w, f, t, r) = (&mut v[..n], &mut w[..n], &mut f[..n], &mut t[..n], &mut r[..n]);
            let (im, ii) = (&im[..n], &ii[..n]);
            let hot = if HOT { &mut hot[..n] } else { hot };
            let mut finite = true;
            // Blocks small enough to stay in L1 between the two loops, each of which then
            // compiles to vector code (one loop doing both does not).
            let mut lo = 0;
            while lo < n {
                let hi = (lo + DRIFT_BLOCK).min(n);
                let mut ok = true;
                if FIN {
                    for k in lo..hi {
                        ok &= roll_kick_one::<true>(k, t, v, w, x, f, im, ii, r, dt, h);
                    }
                    finite &= ok;
                }
                // Skip a body the step left non-finite, so it keeps that state (rare: checked
                // only in a block that has one).
                for k in lo..hi {
                    if ok || (x[k].is_finite() && v[k].is_finite() && w[k].is_finite()) {
                        drift_one::<PER, HOT>(k, x, v, w, f, t, r, im, ii, &loads, hot, h, dt, per);
                    }
                }
                lo = hi;
            }
            let mut moved = false;
            if let Some((r, lim)) = refs {
                for (&x, &r) in x.iter().zip(&r[..n]) {
                    let d2 = if PER { per.min_image(x - r) } else { x - r }.norm2();
                    // A NaN displacement forces a rebuild too.
                    moved |= (d2 > lim) | d2.is_nan();
                }
            }
            (moved, finite)
        }
        crate::isa::avx2_pass! {
            fn kernel(
                x: &mut [Vec3],
                v: &mut [Vec3],
                w: &mut [Vec3],
                f: &mut [Vec3],
                t: &mut [Vec3],
                r: &mut [f64],
                im: &[f64],
                ii: &[f64],
                loads: BodyLoads<'_>,
                hot: &mut [Hot],
                refs: Option<(&[Vec3], f64)>,
                h: f64,
                dt: f64,
                per: &Periodic,
                finish: bool,
            ) -> (bool, bool) {
                macro_rules! go {
                    ($fin:literal) => {
                        match (per.any(), !hot.is_empty()) {
                            (true, true) => drift::<true, true, $fin>(x, v, w, f, t, r, im, ii, loads, hot, refs, h, dt, per),
                            (true, false) => drift::<true, false, $fin>(x, v, w, f, t, r, im, ii, loads, hot, refs, h, dt, per),
                            (false, true) => drift::<false, true, $fin>(x, v, w, f, t, r, im, ii, loads, hot, refs, h, dt, per),
                            (false, false) => drift::<false, false, $fin>(x, v, w, f, t, r, im, ii, loads, hot, refs, h, dt, per),
                        }
                    };
                }
                if finish {
                    go!(true)
                } else {
                    go!(false)
                }
            }
        }
        let n = p.len();
        let refs = refs.filter(|r| r.0.len() == n);
        let has_refs = refs.is_some();
        let ext = external.then_some((&p.ext_force[..], &p.ext_torque[..]));
        let (moved, finite) = match par {
            None => {
                gather_now(
                    &mut self.planes,
                    &mut self.walls,
                    &mut self.pw_contacts,
                    &mut self.wall_contacts,
                    &mut self.scratch,
                );
                kernel(
                    &mut p.position,
                    &mut p.velocity,
                    &mut p.angular_velocity,
                    &mut p.force,
                    &mut p.torque,
                    roll,
                    &p.inv_mass,
                    &p.inv_inertia,
                    BodyLoads { weight, ext },
                    hot,
                    refs,
                    h,
                    dt,
                    &per,
                    finish,
                )
            }
            Some(team) => {
                let (x, v, w, hot) = (
                    Parts::new(&mut p.position),
                    Parts::new(&mut p.velocity),
                    Parts::new(&mut p.angular_velocity),
                    // Empty without the packed copy: its pieces are empty too.
                    Parts::new(hot),
                );
                let (f, t, r) = (Parts::new(&mut p.force), Parts::new(&mut p.torque), Parts::new(roll));
                let (im, ii) = (&p.inv_mass, &p.inv_inertia);
                let (moved, finite) = (AtomicBool::new(false), AtomicBool::new(true));
                let geo = (
                    &mut self.planes,
                    &mut self.walls,
                    &mut self.pw_contacts,
                    &mut self.wall_contacts,
                );
                each_grain_gathering(team, n, geo.0, geo.1, geo.2, geo.3, &mut self.scratch, &|_, lo, hi| {
                    let refs = refs.map(|(q, lim)| (&q[lo..hi], lim));
                    // SAFETY: one piece per grain, and the grains are disjoint.
                    let (x, v, w, hot) = unsafe { (x.get(lo, hi), v.get(lo, hi), w.get(lo, hi), hot.get(lo, hi)) };
                    // SAFETY: likewise.
                    let (f, t, r) = unsafe { (f.get(lo, hi), t.get(lo, hi), r.get(lo, hi)) };
                    let (im, ii) = (&im[lo..hi], &ii[lo..hi]);
                    let loads = BodyLoads {
                        weight: &weight[lo..hi],
                        ext: ext.map(|(ef, et)| (&ef[lo..hi], &et[lo..hi])),
                    };
                    let (m, ok) = kernel(x, v, w, f, t, r, im, ii, loads, hot, refs, h, dt, &per, finish);
                    if m {
                        moved.store(true, Ordering::Relaxed);
                    }
                    if !ok {
                        finite.store(false, Ordering::Relaxed);
                    }
                });
                (moved.into_inner(), finite.into_inner())
            }
        };
        if fresh {
            self.pp_contacts.mark_fresh();
        }
        (has_refs.then_some(moved), finite)
    }

    /// EDEM type A rolling friction, then (with `kick` = Some(h)) the second half kick, then the
    /// finite check, fused in one pass ([`roll_kick_one`] per body).
    fn finish_step(&mut self, kick: Option<f64>) -> Result<()> {
        let par = active_team(&self.team, self.particles.len(), self.par_min);
        let step_dt = self.dt;
        let p = &mut self.particles;
        let roll = &self.roll;
        crate::isa::avx2_pass! {
            fn kernel(
                t: &mut [Vec3],
                v: &mut [Vec3],
                w: &mut [Vec3],
                x: &[Vec3],
                f: &[Vec3],
                im: &[f64],
                ii: &[f64],
                r: &[f64],
                step_dt: f64,
                kick: Option<f64>,
            ) -> bool {
                let n = t.len();
                let (v, w, x, f, im, ii, r) = (&mut v[..n], &mut w[..n], &x[..n], &f[..n], &im[..n], &ii[..n], &r[..n]);
                let mut finite = true;
                match kick {
                    Some(h) => {
                        for k in 0..n {
                            finite &= roll_kick_one::<true>(k, t, v, w, x, f, im, ii, r, step_dt, h);
                        }
                    }
                    None => {
                        for k in 0..n {
                            roll_kick_one::<false>(k, t, v, w, x, f, im, ii, r, step_dt, 0.0);
                        }
                    }
                }
                finite
            }
        }
        let finite = match par {
            None => {
                gather_now(
                    &mut self.planes,
                    &mut self.walls,
                    &mut self.pw_contacts,
                    &mut self.wall_contacts,
                    &mut self.scratch,
                );
                kernel(
                    &mut p.torque,
                    &mut p.velocity,
                    &mut p.angular_velocity,
                    &p.position,
                    &p.force,
                    &p.inv_mass,
                    &p.inv_inertia,
                    roll,
                    step_dt,
                    kick,
                )
            }
            Some(team) => {
                let n = p.len();
                let (t, v, w) = (
                    Parts::new(&mut p.torque),
                    Parts::new(&mut p.velocity),
                    Parts::new(&mut p.angular_velocity),
                );
                let (x, f, im, ii) = (&p.position, &p.force, &p.inv_mass, &p.inv_inertia);
                let finite = AtomicBool::new(true);
                let geo = (
                    &mut self.planes,
                    &mut self.walls,
                    &mut self.pw_contacts,
                    &mut self.wall_contacts,
                );
                each_grain_gathering(team, n, geo.0, geo.1, geo.2, geo.3, &mut self.scratch, &|_, lo, hi| {
                    // SAFETY: one piece per grain, and the grains are disjoint.
                    let (t, v, w) = unsafe { (t.get(lo, hi), v.get(lo, hi), w.get(lo, hi)) };
                    let (x, f, im, ii, r) = (&x[lo..hi], &f[lo..hi], &im[lo..hi], &ii[lo..hi], &roll[lo..hi]);
                    if !kernel(t, v, w, x, f, im, ii, r, step_dt, kick) {
                        finite.store(false, Ordering::Relaxed);
                    }
                });
                finite.into_inner()
            }
        };
        if finite {
            Ok(())
        } else {
            self.name_non_finite()
        }
    }

    /// Names the first particle with a non-finite state (after the fused check found one).
    fn name_non_finite(&self) -> Result<()> {
        let p = &self.particles;
        // Name the first bad particle.
        for i in 0..p.len() {
            let bad = if !p.position[i].is_finite() {
                Some("position")
            } else if !p.velocity[i].is_finite() {
                Some("velocity")
            } else if !p.angular_velocity[i].is_finite() {
                Some("angular velocity")
            } else {
                None
            };
            if let Some(quantity) = bad {
                return Err(SimError::NonFinite {
                    step: self.steps,
                    particle_id: p.id[i],
                    index: i,
                    quantity,
                });
            }
        }
        Ok(())
    }

    /// Evaluates all forces and torques at the current positions and velocities; `dt` is the
    /// tangential-history increment time. `started`: the loads already hold each body's starting
    /// loads ([`BodyLoads`]; the step's kick sets them), else this sets them first.
    // Index loops: several struct-of-arrays fields are read and written per particle.
    #[allow(clippy::needless_range_loop)]
    fn compute_forces(&mut self, dt: f64, moved: Option<bool>, started: bool) {
        let rmax = self.particles.max_radius();
        let cell = self.interaction_cell(rmax);
        // The rolling guard always uses the integration step (also when `dt` = 0 on re-preparation).
        let step_dt = self.dt;
        let team = self.team.clone();
        let par = active_team(&team, self.particles.len(), self.par_min);
        let Simulation {
            materials,
            options,
            particles: p,
            planes,
            walls,
            wall_contacts,
            pp_contacts,
            pw_contacts,
            scratch,
            roll,
            weights,
            grid,
            bonds,
            steps,
            time,
            external,
            max_gap,
            report,
            ..
        } = self;
        let opts = options.contact;
        if !started {
            // Only on preparation (each step's kick sets them otherwise): one serial pass.
            // External loads are read only when some are set.
            let ext = external.then_some((&p.ext_force[..], &p.ext_torque[..]));
            let loads = BodyLoads {
                weight: weights.get(p, options.gravity),
                ext,
            };
            for k in 0..p.force.len() {
                loads.start(k, &mut p.force, &mut p.torque, roll);
            }
        }

        // Particle–particle, over the Verlet list (rebuilt only when it may miss a pair).
        let skin = options.neighbour_skin.unwrap_or(0.2 * rmax);
        let per = options.periodic;
        let jkr_radius = (*max_gap > 0.0).then_some(&p.radius[..]);
        match pp_contacts.stale(&p.position, cell, skin, moved, par, &per) {
            Stale::Fresh => {}
            Stale::Inner => pp_contacts.refill(&p.position, jkr_radius, &per),
            Stale::Outer => pp_contacts.rebuild(grid, &p.position, &p.id, jkr_radius, cell, skin, &per, par),
        }
        {
            let (view, force, torque) = ParticleView::split(p);
            let ctx = PairCtx {
                p: view,
                materials,
                opts,
                dt,
                max_gap: *max_gap,
                periodic: per,
            };
            pp_contacts.accumulate(ctx, force, torque, roll, par);
        }

        // Bonds: loads of the existing ones first, then formation (a new bond starts stress-free at
        // the current geometry, so it takes no increment in the step it forms).
        if bonds.active {
            update_bonds(bonds, materials, p, dt, *steps, *time, &per, par);
            let n_mat = materials.len();
            bonds.formed.resize(n_mat * n_mat, false);
            if let (Some(w), Some(r)) = (
                form_bonds(bonds, materials, p, rmax, grid, *time, step_dt, &per),
                report.as_mut(),
            ) {
                r.warnings.push(w);
            }
        }

        // Particle–geometry.
        {
            let (view, force, torque) = ParticleView::split(p);
            let ctx = GeoCtx {
                p: view,
                materials,
                opts,
                dt,
                rmax,
            };
            geometry_forces(
                ctx,
                force,
                torque,
                roll,
                planes,
                walls,
                pw_contacts,
                wall_contacts,
                scratch,
                par,
            );
        }
    }
}

/// Advances every bond by `dt`, applies the loads of the intact ones and removes the broken ones.
/// The bonds are advanced in parallel (each reads the particle state and writes only itself);
/// then each thread adds to its own particles their bonds' loads in formation order
/// ([`crate::bond_order`]), so each particle's sum is the same for every thread count and
/// storage order.
#[allow(clippy::too_many_arguments)]
fn update_bonds(
    b: &mut BondState,
    materials: &MaterialTable,
    p: &mut Particles,
    dt: f64,
    step: u64,
    time: f64,
    per: &Periodic,
    team: Option<&Team>,
) {
    b.order.prepare(&mut b.bonds, p);
    let inputs = BondInputs { p: &*p, materials, per };
    let nb = b.bonds.len();
    let n = p.len();
    // The bonds that broke, with how, noted by the threads as they find them (a scan of every
    // bond after the parallel loop would keep the other threads waiting).
    let broke = std::sync::Mutex::new(Vec::new());
    let ends = b.order.ends();
    let run = |bonds: &mut [Bond], ends: &[[u32; 2]], lo: usize| {
        let mut mine = Vec::new();
        crate::bond_lanes::advance_all(bonds, ends, &inputs, dt, &mut mine);
        if !mine.is_empty() {
            let mut broke = broke.lock().unwrap_or_else(|e| e.into_inner());
            broke.extend(mine.into_iter().map(|(k, mode)| (lo + k, mode)));
        }
    };
    let threaded = team.filter(|_| nb >= 1024);
    match threaded {
        Some(team) => {
            let bonds = Parts::new(&mut b.bonds);
            team.each_grain(nb, &|_, lo, hi| {
                // SAFETY: one piece per grain, and the grains are disjoint.
                run(unsafe { bonds.get(lo, hi) }, &ends[lo..hi], lo);
            });
        }
        None => run(&mut b.bonds, ends, 0),
    }
    let mut broke = broke.into_inner().unwrap_or_else(|e| e.into_inner());
    // Grains finish in any order.
    broke.sort_unstable_by_key(|&(k, _)| k);
    let broken: Vec<usize> = broke.iter().map(|&(k, _)| k).collect();
    b.order.mark_gone(&broken);
    let (order, bonds, radius) = (&b.order, &b.bonds, &p.radius);
    match threaded {
        Some(team) => {
            let chunk = team.chunk(n);
            let ranges = p.force.chunks_mut(chunk).zip(p.torque.chunks_mut(chunk)).collect();
            team.map(ranges, |r, (f, t)| order.apply(bonds, radius, r * chunk, f, t));
        }
        None => order.apply(bonds, radius, 0, &mut p.force, &mut p.torque),
    }
    if broke.is_empty() {
        return;
    }
    // The step's breaks in formation order, as the bonds were once stored.
    let mut events = Vec::new();
    for &(k, mode) in &broke {
        let bond = &b.bonds[k];
        b.broken_total += 1;
        let e = BrokenBond {
            ids: (bond.i, bond.j),
            step,
            time,
            mode,
            normal_stress: bond.normal_stress(),
            shear_stress: bond.shear_stress(),
        };
        events.push((b.order.rank(k), e));
    }
    events.sort_unstable_by_key(|e| e.0);
    b.events.extend(events.into_iter().map(|e| e.1));
    b.order.remove(&mut b.bonds, &broken);
}

/// Forms the bonds of every material pair whose formation time has come and that has not formed yet.
/// Returns a warning when the step `dt` is above the new bond network's stability bound: a particle
/// held by several bonds vibrates faster than one bonded pair (whose limit the time-step check
/// takes), and the Gershgorin bound on the network's highest frequency is √(Σ ω²) over each
/// particle's bonds.
#[allow(clippy::too_many_arguments)]
fn form_bonds(
    b: &mut BondState,
    materials: &MaterialTable,
    p: &Particles,
    rmax: f64,
    grid: &mut CellGrid,
    time: f64,
    dt: f64,
    per: &Periodic,
) -> Option<String> {
    let n_mat = materials.len();
    // Pending material pairs and the largest formation reach among them (particles up to `rmax`).
    let mut reach: f64 = 0.0;
    let mut pending = vec![false; n_mat * n_mat];
    let mut any = false;
    for a in 0..n_mat {
        for c in 0..n_mat {
            if let Some(bp) = materials.bond(a as MaterialId, c as MaterialId) {
                // Tolerance so a formation time that is a multiple of dt is not missed by rounding.
                if !b.formed[a * n_mat + c] && time + 1e-6 * dt >= bp.formation_time {
                    pending[a * n_mat + c] = true;
                    any = true;
                    reach = reach.max(bp.contact_radius.reach(rmax));
                }
            }
        }
    }
    if !any {
        return None;
    }
    grid.build(&p.position, reach.max(1e-12), per);
    let start = b.bonds.len();
    // Per particle: the sum of its new bonds' squared frequencies, and their number.
    let mut w2 = vec![0.0; p.len()];
    let mut held = vec![0u32; p.len()];
    grid.for_each_candidate_pair(|x, y| {
        let (i, j) = if p.id[x] < p.id[y] { (x, y) } else { (y, x) };
        let (mi, mj) = (p.material[i] as usize, p.material[j] as usize);
        if !pending[mi * n_mat + mj] {
            return;
        }
        let Some(bp) = materials.bond(p.material[i], p.material[j]) else {
            return;
        };
        let d = per.min_image(p.position[j] - p.position[i]);
        let dist = d.norm();
        let lim = (bp.contact_radius.resolve(p.radius[i]) + bp.contact_radius.resolve(p.radius[j])) * (1.0 + 1e-9);
        let Some(n) = d.normalized() else {
            return;
        };
        if dist <= lim {
            let rb = bp.disk_radius.resolve(p.radius[i], p.radius[j]);
            b.bonds.push(Bond::new(p.id[i], p.id[j], n, rb));
            let (_, w) = bond_frequencies(
                bp,
                (p.inv_mass[x], p.inv_mass[y]),
                (p.inv_inertia[x], p.inv_inertia[y]),
                (p.radius[x], p.radius[y]),
            );
            for k in [x, y] {
                w2[k] += w * w;
                held[k] += 1;
            }
        }
    });
    // Formation order by ids, independent of the storage order.
    b.bonds[start..].sort_unstable_by_key(|x| (x.i, x.j));
    // Formation is rare and the bonds many: give back what the pushes reserved beyond them.
    b.bonds.shrink_to_fit();
    b.order.formed(&b.bonds);
    b.order.prepare(&mut b.bonds, p);
    b.formed_step += b.bonds.len() - start;
    for (k, &q) in pending.iter().enumerate() {
        if q {
            b.formed[k] = true;
        }
    }
    let (k, w2max) = w2
        .iter()
        .enumerate()
        .fold((0, 0.0), |m, (k, &v)| if v > m.1 { (k, v) } else { m });
    let bound = 2.0 / w2max.sqrt();
    (w2max > 0.0 && dt > bound).then(|| {
        format!(
            "bonds formed at {time:.4} s: particle {} holds {} of them, and the network's stability bound \
             {bound:.3e} s (Gershgorin, over each particle's bonds) is below the time step {dt:.3e} s — \
             bonds may break from numerical instability; lower the step (bond period / 20 is the reference's)",
            p.id[k], held[k]
        )
    })
}

/// Checkpoint support: the whole mutable state, captured and restored verbatim (see
/// [`crate::output::checkpoint`]). Scratch buffers (grid, `roll`, bond slots) are rebuilt when
/// needed and are not part of it; nor is the Verlet pair list (the contacts are saved by
/// id pair and rebuilt into a fresh list at the next evaluation, which gives the same sums).
impl Simulation {
    pub(crate) fn export_state(&self) -> crate::output::checkpoint::SimState {
        let b = &self.bonds;
        let pp = self.pp_contacts.sorted(&self.particles.id);
        let mut pw: Vec<(u64, ContactHistory)> = self.pw_contacts.iter().copied().collect();
        // Sorted by key, as the file has always been.
        pw.sort_unstable_by_key(|x| x.0);
        crate::output::checkpoint::SimState {
            particles: self.particles.clone(),
            planes: self.planes.clone(),
            walls: self.walls.iter().map(|w| w.state()).collect(),
            wall_contacts: self.wall_contacts.history(),
            pp_contacts: pp,
            pw_contacts: pw,
            next_id: self.next_id,
            dt: self.dt,
            time: self.time,
            steps: self.steps,
            prepared: self.prepared,
            max_gap: self.max_gap,
            report: self.report.clone(),
            bonds: b.order.formation_order(&b.bonds),
            bonds_formed: b.formed.clone(),
            bonds_active: b.active,
            broken_total: b.broken_total,
            formed_step: b.formed_step,
            events: b.events.clone(),
            counts: b.counts,
            history: b.history.clone(),
        }
    }

    pub(crate) fn import_state(&mut self, s: crate::output::checkpoint::SimState) {
        self.roll = vec![0.0; s.particles.len()];
        self.particles = s.particles;
        self.external = self.particles.has_external_loads();
        self.planes = s.planes;
        // Same walls (shapes checked by the checkpoint's fingerprint): only their motion state.
        for (w, ws) in self.walls.iter_mut().zip(s.walls) {
            w.set_state(ws);
        }
        self.wall_contacts.set_history(s.wall_contacts);
        let mut carry = s.pp_contacts;
        carry.sort_unstable_by_key(|x| x.0);
        self.pp_contacts = PairList::with_carry(carry);
        self.pw_contacts = s.pw_contacts.into_iter().collect();
        self.scratch = GeoScratch::default();
        self.next_id = s.next_id;
        self.dt = s.dt;
        self.time = s.time;
        self.steps = s.steps;
        self.prepared = s.prepared;
        self.max_gap = s.max_gap;
        self.report = s.report;
        self.bonds = BondState {
            order: BondOrder::in_formation_order(s.bonds.len()),
            bonds: s.bonds,
            formed: s.bonds_formed,
            active: s.bonds_active,
            broken_total: s.broken_total,
            formed_step: s.formed_step,
            events: s.events,
            counts: s.counts,
            history: s.history,
        };
        // In storage order now, as in the run that wrote the checkpoint.
        self.bonds.order.prepare(&mut self.bonds.bonds, &self.particles);
    }
}
