//! Particle storage, struct-of-arrays for the hot loop.
//!
//! Each particle has a stable `id` (its insertion order) and a storage index that changes when the
//! arrays are re-sorted for locality; contact history is keyed by ids so it survives re-sorting.

use crate::material::MaterialId;
use crate::vec3::Vec3;

/// Description of one particle to add (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParticleSpec {
    /// Centre position (m).
    pub position: Vec3,
    /// Velocity (m/s).
    pub velocity: Vec3,
    /// Angular velocity (rad/s).
    pub angular_velocity: Vec3,
    /// Radius (m), > 0.
    pub radius: f64,
    /// Material id.
    pub material: MaterialId,
    /// Kinematic particle: infinite mass and inertia, moves at its prescribed velocity.
    pub fixed: bool,
}

impl ParticleSpec {
    /// A free particle at rest.
    pub fn new(position: Vec3, radius: f64, material: MaterialId) -> Self {
        ParticleSpec {
            position,
            velocity: Vec3::ZERO,
            angular_velocity: Vec3::ZERO,
            radius,
            material,
            fixed: false,
        }
    }

    /// The same particle with velocity `v`.
    pub fn with_velocity(mut self, v: Vec3) -> Self {
        self.velocity = v;
        self
    }

    /// The same particle with angular velocity `w`.
    pub fn with_angular_velocity(mut self, w: Vec3) -> Self {
        self.angular_velocity = w;
        self
    }

    /// The same particle made kinematic (prescribed constant velocity, unaffected by forces).
    pub fn fixed(mut self) -> Self {
        self.fixed = true;
        self
    }
}

/// Struct-of-arrays particle state. All arrays have the same length; only values can be changed
/// from outside (through the `_mut` slices), never lengths.
#[derive(Debug, Clone, Default)]
pub struct Particles {
    pub(crate) id: Vec<u32>,
    pub(crate) position: Vec<Vec3>,
    pub(crate) velocity: Vec<Vec3>,
    pub(crate) angular_velocity: Vec<Vec3>,
    pub(crate) force: Vec<Vec3>,
    pub(crate) torque: Vec<Vec3>,
    pub(crate) ext_force: Vec<Vec3>,
    pub(crate) ext_torque: Vec<Vec3>,
    pub(crate) radius: Vec<f64>,
    pub(crate) inv_mass: Vec<f64>,
    pub(crate) inv_inertia: Vec<f64>,
    pub(crate) material: Vec<MaterialId>,
    /// The largest of `radius` (0 when empty), kept up to date by every change of the radii:
    /// it is read every step, and a scan of 100 000 radii was a serial 0.4 % of a two-thread step.
    pub(crate) max_radius: f64,
    /// Identifies the ids, radii, masses and materials by storage index: a fresh value from a
    /// global counter at every change of them (push, permute), so equal values mean equal data.
    pub(crate) layout: u64,
}

/// Source of [`Particles::layout`] values.
static LAYOUTS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

/// A layout value not used before.
pub(crate) fn new_layout() -> u64 {
    LAYOUTS.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

impl Particles {
    /// The id → storage index table: entry `id` holds its particle's index, `u32::MAX` for an id
    /// not in use; as long as the largest id.
    pub(crate) fn id_slots(&self) -> Vec<u32> {
        let mut slot = vec![u32::MAX; self.id.iter().map(|&x| x as usize + 1).max().unwrap_or(0)];
        for (k, &id) in self.id.iter().enumerate() {
            slot[id as usize] = k as u32;
        }
        slot
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.id.len()
    }

    /// The largest radius (m; 0 without particles).
    pub fn max_radius(&self) -> f64 {
        self.max_radius
    }

    /// Recomputes [`Particles::max_radius`] from the radii (after they were replaced).
    pub(crate) fn refresh_max_radius(&mut self) {
        // Four running maxima (`f64::max` is exact in any order: the same value, faster).
        let mut m = [0.0f64; 4];
        let mut chunks = self.radius.chunks_exact(4);
        for c in &mut chunks {
            for k in 0..4 {
                m[k] = m[k].max(c[k]);
            }
        }
        let tail = chunks.remainder().iter().cloned().fold(0.0, f64::max);
        self.max_radius = m.iter().cloned().fold(tail, f64::max);
    }

    /// True when there is no particle.
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    pub(crate) fn push(&mut self, id: u32, s: &ParticleSpec, inv_mass: f64, inv_inertia: f64) {
        self.id.push(id);
        self.position.push(s.position);
        self.velocity.push(s.velocity);
        self.angular_velocity.push(s.angular_velocity);
        self.force.push(Vec3::ZERO);
        self.torque.push(Vec3::ZERO);
        self.ext_force.push(Vec3::ZERO);
        self.ext_torque.push(Vec3::ZERO);
        self.radius.push(s.radius);
        self.max_radius = self.max_radius.max(s.radius);
        self.layout = new_layout();
        self.inv_mass.push(inv_mass);
        self.inv_inertia.push(inv_inertia);
        self.material.push(s.material);
    }

    /// Stable ids by storage index.
    pub fn ids(&self) -> &[u32] {
        &self.id
    }

    /// Storage index of the particle with stable id `id` (linear search).
    pub fn index_of(&self, id: u32) -> Option<usize> {
        self.id.iter().position(|&x| x == id)
    }

    /// Centre positions (m).
    pub fn positions(&self) -> &[Vec3] {
        &self.position
    }

    /// Mutable centre positions (m).
    pub fn positions_mut(&mut self) -> &mut [Vec3] {
        &mut self.position
    }

    /// Velocities (m/s) at the end of the last step.
    pub fn velocities(&self) -> &[Vec3] {
        &self.velocity
    }

    /// Mutable velocities (m/s).
    pub fn velocities_mut(&mut self) -> &mut [Vec3] {
        &mut self.velocity
    }

    /// Angular velocities (rad/s).
    pub fn angular_velocities(&self) -> &[Vec3] {
        &self.angular_velocity
    }

    /// Mutable angular velocities (rad/s).
    pub fn angular_velocities_mut(&mut self) -> &mut [Vec3] {
        &mut self.angular_velocity
    }

    /// Total force on each particle from the last force evaluation, gravity, bonds and external force
    /// included (N).
    pub fn forces(&self) -> &[Vec3] {
        &self.force
    }

    /// Total torque on each particle from the last force evaluation (N·m), rolling friction, bonds and
    /// external torque included.
    pub fn torques(&self) -> &[Vec3] {
        &self.torque
    }

    /// Constant external forces (N), added to every force evaluation (zero unless set); e.g. a test
    /// load. Kinematic particles do not move under it (it still shows in [`Particles::forces`]).
    pub fn external_forces(&self) -> &[Vec3] {
        &self.ext_force
    }

    /// Mutable external forces (N).
    pub fn external_forces_mut(&mut self) -> &mut [Vec3] {
        &mut self.ext_force
    }

    /// Constant external torques (N·m), added to every force evaluation (zero unless set).
    pub fn external_torques(&self) -> &[Vec3] {
        &self.ext_torque
    }

    /// Mutable external torques (N·m).
    pub fn external_torques_mut(&mut self) -> &mut [Vec3] {
        &mut self.ext_torque
    }

    /// Whether any particle has a non-zero external force or torque.
    pub fn has_external_loads(&self) -> bool {
        self.ext_force.iter().chain(&self.ext_torque).any(|v| *v != Vec3::ZERO)
    }

    /// Radii (m).
    pub fn radii(&self) -> &[f64] {
        &self.radius
    }

    /// Inverse masses (1/kg); 0 for kinematic particles.
    pub fn inv_masses(&self) -> &[f64] {
        &self.inv_mass
    }

    /// Inverse moments of inertia 1/(2/5 m R²) (1/(kg m²)); 0 for kinematic particles.
    pub fn inv_inertias(&self) -> &[f64] {
        &self.inv_inertia
    }

    /// Makes particle `i` kinematic and at rest from now on (the [`ParticleSpec::fixed`] state,
    /// set after creation): it keeps its place while its contacts and bonds still act on the
    /// others.
    pub fn fix(&mut self, i: usize) {
        self.inv_mass[i] = 0.0;
        self.inv_inertia[i] = 0.0;
        self.velocity[i] = Vec3::ZERO;
        self.angular_velocity[i] = Vec3::ZERO;
        // The masses by storage index changed.
        self.layout = new_layout();
    }

    /// Material ids.
    pub fn materials(&self) -> &[MaterialId] {
        &self.material
    }

    /// Applies the permutation `order` (new index k holds old index `order[k]`) to every array.
    pub(crate) fn permute(&mut self, order: &[u32]) {
        fn apply<T: Copy>(v: &mut Vec<T>, order: &[u32]) {
            let new: Vec<T> = order.iter().map(|&k| v[k as usize]).collect();
            *v = new;
        }
        apply(&mut self.id, order);
        apply(&mut self.position, order);
        apply(&mut self.velocity, order);
        apply(&mut self.angular_velocity, order);
        apply(&mut self.force, order);
        apply(&mut self.torque, order);
        apply(&mut self.ext_force, order);
        apply(&mut self.ext_torque, order);
        apply(&mut self.radius, order);
        apply(&mut self.inv_mass, order);
        apply(&mut self.inv_inertia, order);
        apply(&mut self.material, order);
        self.refresh_max_radius();
        self.layout = new_layout();
    }
}
