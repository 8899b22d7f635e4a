//! Geometry: infinite planes, and walls (inside boxes, cylinders, triangle meshes) with prescribed
//! translation and rotation, each recording the force and torque the particles exert on it (and per
//! facet on request).
//!
//! Walls use the plane contact law unchanged: Hertz–Mindlin/JKR with R* = particle radius (the wall
//! is locally flat and rigid, as in EDEM), contact point at the closest point of the wall, tangential
//! history per (particle id, wall index, facet). When a particle moves on to another facet of the same
//! wall, the new contact takes over the history of the facet it left, so friction carries across
//! mesh edges instead of resetting.

use crate::boundary::ByParticle;

use crate::contact::ContactHistory;
use crate::error::{check, Result};
use crate::material::MaterialId;
use crate::mesh::{Mesh, MeshHit, MeshScratch};
use crate::vec3::{Rotation, Vec3};

/// An infinite one-sided plane. Particles interact with it from the side its normal points to.
///
/// Motion is prescribed: the reference `point` translates at `velocity` and the plane rotates at
/// `angular_velocity` about `point`. Force and torque (about `point`) exerted by the particles are
/// accumulated every force evaluation; rolling-friction torque is not included (EDEM's default).
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    point: Vec3,
    normal: Vec3,
    /// Material id of the plane.
    pub material: MaterialId,
    /// Translational velocity of `point` (m/s).
    pub velocity: Vec3,
    /// Angular velocity about `point` (rad/s).
    pub angular_velocity: Vec3,
    pub(crate) force: Vec3,
    pub(crate) torque: Vec3,
}

impl Plane {
    /// A plane through `point` with normal `normal` (normalised here; must be non-zero).
    pub fn new(point: Vec3, normal: Vec3, material: MaterialId) -> Result<Self> {
        let len = normal.norm();
        check(
            || "plane.normal length".to_string(),
            len,
            len > 0.0 && point.is_finite(),
            "> 0 with a finite point",
        )?;
        Ok(Plane {
            point,
            normal: normal / len,
            material,
            velocity: Vec3::ZERO,
            angular_velocity: Vec3::ZERO,
            force: Vec3::ZERO,
            torque: Vec3::ZERO,
        })
    }

    /// The same plane with a prescribed translational velocity (m/s).
    pub fn with_velocity(mut self, v: Vec3) -> Self {
        self.velocity = v;
        self
    }

    /// The same plane with a prescribed angular velocity about its point (rad/s).
    pub fn with_angular_velocity(mut self, w: Vec3) -> Self {
        self.angular_velocity = w;
        self
    }

    /// Current reference point (m).
    pub fn point(&self) -> Vec3 {
        self.point
    }

    /// Moves the plane to pass through `p` at once (scene set-up: a lid put in place or taken
    /// away); a non-finite point is ignored.
    pub fn set_point(&mut self, p: Vec3) {
        if p.is_finite() {
            self.point = p;
        }
    }

    /// Current unit normal.
    pub fn normal(&self) -> Vec3 {
        self.normal
    }

    /// Force exerted on the plane by the particles in the last force evaluation (N).
    pub fn force(&self) -> Vec3 {
        self.force
    }

    /// Torque about `point` exerted by the particles in the last force evaluation (N·m).
    pub fn torque(&self) -> Vec3 {
        self.torque
    }

    /// Velocity of the plane's material at `x` (m/s).
    #[inline]
    pub fn surface_velocity(&self, x: Vec3) -> Vec3 {
        self.velocity + self.angular_velocity.cross(x - self.point)
    }

    /// Signed distance of `x` from the plane (m), positive on the normal's side.
    #[inline]
    pub fn distance(&self, x: Vec3) -> f64 {
        (x - self.point).dot(self.normal)
    }

    /// A plane with every field given verbatim (checkpoint restore; no normalisation, so the
    /// restored state is bit-identical).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn from_raw(
        point: Vec3,
        normal: Vec3,
        material: MaterialId,
        velocity: Vec3,
        angular_velocity: Vec3,
        force: Vec3,
        torque: Vec3,
    ) -> Self {
        Plane {
            point,
            normal,
            material,
            velocity,
            angular_velocity,
            force,
            torque,
        }
    }

    pub(crate) fn advance(&mut self, dt: f64) {
        self.point += self.velocity * dt;
        if self.angular_velocity != Vec3::ZERO {
            self.normal = self.normal.rotated(self.angular_velocity * dt);
            // Renormalise so round-off cannot accumulate over millions of steps.
            if let Some(n) = self.normal.normalized() {
                self.normal = n;
            }
        }
    }
}

/// A face of an inside box, as its facet index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxFace {
    /// The face at the body-frame minimum x (facet 0).
    XMin = 0,
    /// Maximum x (facet 1).
    XMax = 1,
    /// Minimum y (facet 2).
    YMin = 2,
    /// Maximum y (facet 3).
    YMax = 3,
    /// Minimum z, the floor (facet 4).
    ZMin = 4,
    /// Maximum z, the lid (facet 5).
    ZMax = 5,
}

/// Which side of a cylinder's lateral surface particles are on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CylinderSide {
    /// Particles inside the tube (a container or the angle-of-repose tube).
    Inside,
    /// Particles outside (a pile, a roller).
    Outside,
}

/// The shape of a [`Wall`], in its body frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// The inside of a box centred on the body origin with half-extents `half`; facets are the six
    /// faces ([`BoxFace`]), `open[k]` removes face k. Only particles whose centre is strictly inside
    /// the box touch it (one escaped through an open face is ignored; the rims of open faces are not
    /// modelled).
    InsideBox {
        /// Half-extents along the body axes (m).
        half: Vec3,
        /// Faces left out, by facet index.
        open: [bool; 6],
    },
    /// A finite open tube (zero-thickness lateral surface) with its axis along body z from z = 0 to
    /// `height`. Facet 0 is the lateral surface (one-sided, from `side`); facets 1 and 2 are the
    /// bottom and top rim circles, touched from any side (what a lifted tube's edge does to a pile).
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Height (m).
        height: f64,
        /// Side the particles are on.
        side: CylinderSide,
    },
    /// A triangle mesh (two-sided triangles; facets are triangles).
    Mesh(Box<Mesh>),
}

/// A rigid wall with prescribed motion: the body origin translates at `velocity` and the body rotates
/// at `angular_velocity` about it. The force and the torque about the (current) origin exerted by the
/// particles are recorded every force evaluation; rolling-friction torque is not included (EDEM's
/// default), as for [`Plane`].
#[derive(Debug, Clone, PartialEq)]
pub struct Wall {
    shape: Shape,
    pub(crate) origin: Vec3,
    /// Body axes in world coordinates (orthonormal, right-handed).
    pub(crate) axes: [Vec3; 3],
    /// Body-frame bounding box (min, max), for the broad phase.
    bounds: (Vec3, Vec3),
    /// Material id of the wall.
    pub material: MaterialId,
    /// Translational velocity of the origin (m/s).
    pub velocity: Vec3,
    /// Angular velocity about the origin (rad/s).
    pub angular_velocity: Vec3,
    pub(crate) record_facets: bool,
    pub(crate) force: Vec3,
    pub(crate) torque: Vec3,
    pub(crate) facet_forces: Vec<Vec3>,
    /// Whether particles see the wall (a removed mould keeps its index and pose but no contacts).
    pub(crate) enabled: bool,
}

const IDENTITY: [Vec3; 3] = [
    Vec3::new(1.0, 0.0, 0.0),
    Vec3::new(0.0, 1.0, 0.0),
    Vec3::new(0.0, 0.0, 1.0),
];

impl Wall {
    fn build(shape: Shape, origin: Vec3, axes: [Vec3; 3], bounds: (Vec3, Vec3), material: MaterialId) -> Wall {
        Wall {
            shape,
            origin,
            axes,
            bounds,
            material,
            velocity: Vec3::ZERO,
            angular_velocity: Vec3::ZERO,
            record_facets: false,
            force: Vec3::ZERO,
            torque: Vec3::ZERO,
            facet_forces: Vec::new(),
            enabled: true,
        }
    }

    /// The inside of the axis-aligned box [`min`, `max`] (a soil bin, a closed container), body
    /// origin at its centre. All six faces present; see [`Wall::with_open_face`].
    pub fn inside_box(min: Vec3, max: Vec3, material: MaterialId) -> Result<Wall> {
        let size = max - min;
        check(
            || "box size (smallest of max − min)".into(),
            size.x.min(size.y).min(size.z),
            size.x > 0.0 && size.y > 0.0 && size.z > 0.0 && min.is_finite(),
            "> 0 along every axis, finite corners",
        )?;
        let half = size * 0.5;
        Ok(Wall::build(
            Shape::InsideBox { half, open: [false; 6] },
            min + half,
            IDENTITY,
            (-half, half),
            material,
        ))
    }

    /// The same box without face `f` (e.g. [`BoxFace::ZMax`] for an open-top bin). No effect on other
    /// shapes.
    pub fn with_open_face(mut self, f: BoxFace) -> Self {
        if let Shape::InsideBox { open, .. } = &mut self.shape {
            open[f as usize] = true;
        }
        self
    }

    /// A finite tube of `radius` and `height` whose axis starts at `base` and points along `axis`
    /// (any direction, normalised here); body origin at `base`.
    pub fn cylinder(
        base: Vec3,
        axis: Vec3,
        radius: f64,
        height: f64,
        side: CylinderSide,
        material: MaterialId,
    ) -> Result<Wall> {
        check(|| "cylinder.radius".into(), radius, radius > 0.0, "> 0 m")?;
        check(|| "cylinder.height".into(), height, height > 0.0, "> 0 m")?;
        let len = axis.norm();
        check(
            || "cylinder.axis length".into(),
            len,
            len > 0.0 && base.is_finite(),
            "> 0 with a finite base",
        )?;
        let ez = axis / len;
        // Any unit vector perpendicular to the axis: cross with the least-aligned world axis.
        let helper = if ez.x.abs() <= ez.y.abs() && ez.x.abs() <= ez.z.abs() {
            Vec3::new(1.0, 0.0, 0.0)
        } else if ez.y.abs() <= ez.z.abs() {
            Vec3::new(0.0, 1.0, 0.0)
        } else {
            Vec3::new(0.0, 0.0, 1.0)
        };
        let ex = ez.cross(helper).normalized().unwrap_or(Vec3::new(1.0, 0.0, 0.0));
        let ey = ez.cross(ex);
        Ok(Wall::build(
            Shape::Cylinder { radius, height, side },
            base,
            [ex, ey, ez],
            (Vec3::new(-radius, -radius, 0.0), Vec3::new(radius, radius, height)),
            material,
        ))
    }

    /// A triangle mesh given in world coordinates; the body origin (centre of rotation and of the
    /// recorded torque) is `pivot`.
    pub fn mesh(mesh: Mesh, pivot: Vec3, material: MaterialId) -> Result<Wall> {
        check(|| "mesh pivot".into(), pivot.norm(), pivot.is_finite(), "finite")?;
        let m = if pivot == Vec3::ZERO {
            mesh
        } else {
            mesh.shifted(pivot)?
        };
        let bounds = m.bounds();
        Ok(Wall::build(Shape::Mesh(Box::new(m)), pivot, IDENTITY, bounds, material))
    }

    /// The same wall with a prescribed translational velocity (m/s).
    pub fn with_velocity(mut self, v: Vec3) -> Self {
        self.velocity = v;
        self
    }

    /// The same wall with a prescribed angular velocity about its origin (rad/s).
    pub fn with_angular_velocity(mut self, w: Vec3) -> Self {
        self.angular_velocity = w;
        self
    }

    /// The same wall recording the force on each facet ([`Wall::facet_forces`]).
    pub fn with_facet_forces(mut self) -> Self {
        self.record_facets = true;
        // Zeros until the first evaluation, so the length is known from the start (output layouts).
        self.facet_forces = vec![Vec3::ZERO; self.facet_count()];
        self
    }

    /// The shape (body frame).
    pub fn shape(&self) -> &Shape {
        &self.shape
    }

    /// Number of facets: 6 for a box, 3 for a cylinder (side, bottom rim, top rim), the triangle
    /// count for a mesh.
    pub fn facet_count(&self) -> usize {
        match &self.shape {
            Shape::InsideBox { .. } => 6,
            Shape::Cylinder { .. } => 3,
            Shape::Mesh(m) => m.len(),
        }
    }

    /// Current body origin (m).
    pub fn origin(&self) -> Vec3 {
        self.origin
    }

    /// Current body axes in world coordinates.
    pub fn axes(&self) -> [Vec3; 3] {
        self.axes
    }

    /// Whether particles interact with the wall (see [`crate::Simulation::set_wall_enabled`]).
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// Force exerted on the wall by the particles in the last force evaluation (N).
    pub fn force(&self) -> Vec3 {
        self.force
    }

    /// Torque about the origin exerted by the particles in the last force evaluation (N·m).
    pub fn torque(&self) -> Vec3 {
        self.torque
    }

    /// Force on each facet in the last evaluation (N), when requested with
    /// [`Wall::with_facet_forces`] (length [`Wall::facet_count`], zeros before the first
    /// evaluation); a contact on a shared edge or vertex counts for the lowest facet index sharing it.
    pub fn facet_forces(&self) -> Option<&[Vec3]> {
        self.record_facets.then_some(&self.facet_forces[..])
    }

    /// Body-frame coordinates of world point `x`.
    #[inline]
    pub fn to_body(&self, x: Vec3) -> Vec3 {
        let d = x - self.origin;
        Vec3::new(d.dot(self.axes[0]), d.dot(self.axes[1]), d.dot(self.axes[2]))
    }

    /// A world-frame box holding every point within `pad` of the wall's body-frame bounds (so a
    /// particle outside it, with its reach ≤ `pad`, is outside what [`Wall::contacts`] tests): the
    /// box of the padded bounds' eight corners, widened by a hair for the rounding of
    /// [`Wall::to_body`].
    pub(crate) fn world_box(&self, pad: f64) -> (Vec3, Vec3) {
        let (lo, hi) = self.bounds;
        let (lo, hi) = (lo - Vec3::new(pad, pad, pad), hi + Vec3::new(pad, pad, pad));
        let mut b = (
            Vec3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY),
            -Vec3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY),
        );
        for c in 0..8 {
            let l = Vec3::new(
                if c & 1 == 0 { lo.x } else { hi.x },
                if c & 2 == 0 { lo.y } else { hi.y },
                if c & 4 == 0 { lo.z } else { hi.z },
            );
            let w = self.to_world(l);
            b = (
                Vec3::new(b.0.x.min(w.x), b.0.y.min(w.y), b.0.z.min(w.z)),
                Vec3::new(b.1.x.max(w.x), b.1.y.max(w.y), b.1.z.max(w.z)),
            );
        }
        let size = (b.1 - b.0).norm() + self.origin.norm();
        let hair = Vec3::new(1.0, 1.0, 1.0) * (1e-9 * size);
        (b.0 - hair, b.1 + hair)
    }

    /// World coordinates of body point `l`.
    #[inline]
    pub fn to_world(&self, l: Vec3) -> Vec3 {
        self.origin + self.axes[0] * l.x + self.axes[1] * l.y + self.axes[2] * l.z
    }

    /// Velocity of the wall's material at world point `x` (m/s).
    #[inline]
    pub fn surface_velocity(&self, x: Vec3) -> Vec3 {
        self.velocity + self.angular_velocity.cross(x - self.origin)
    }

    /// The mesh's triangles in world coordinates at the current pose (`None` for other shapes), for
    /// output.
    pub fn world_triangles(&self) -> Option<Vec<[Vec3; 3]>> {
        match &self.shape {
            Shape::Mesh(m) => Some((0..m.len()).map(|t| m.triangle(t).map(|v| self.to_world(v))).collect()),
            _ => None,
        }
    }

    pub(crate) fn advance(&mut self, dt: f64) {
        self.origin += self.velocity * dt;
        if self.angular_velocity != Vec3::ZERO {
            let th = self.angular_velocity * dt;
            let [a, b, _] = self.axes;
            // Gram–Schmidt after rotating, so round-off cannot skew the frame over long runs.
            let turn = Rotation::new(th);
            let a = turn.apply(a).normalized().unwrap_or(a);
            let b = turn.apply(b);
            let b = (b - a * b.dot(a)).normalized().unwrap_or(b);
            self.axes = [a, b, a.cross(b)];
        }
    }

    /// Whether body point `x` is certainly more than `reach` inside a cylinder's side, with
    /// 0 ≤ z ≤ height (false for other shapes): most particles inside a cylinder are, and need no root or
    /// division. True for a reach implies true for every smaller one. The margin keeps the answer
    /// that of the exact test of [`Wall::contacts`] (whose distance is |radius − ρ| to rounding).
    #[inline]
    pub(crate) fn clear_of_side(&self, x: Vec3, reach: f64) -> bool {
        match &self.shape {
            Shape::Cylinder {
                radius,
                height,
                side: CylinderSide::Inside,
            } if x.z >= 0.0 && x.z <= *height && *radius > reach => {
                let r_in = radius - reach;
                // The margin scales with the radius, as the rounding of |radius − ρ| does.
                x.x * x.x + x.y * x.y < r_in * r_in - 1e-9 * radius * radius
            }
            _ => false,
        }
    }

    /// Contacts of a sphere at body-frame `x` within `reach` of the surface: (facet, closest body
    /// point). Appended to `out`.
    pub(crate) fn contacts(&self, x: Vec3, reach: f64, scratch: &mut MeshScratch, out: &mut Vec<MeshHit>) {
        let (lo, hi) = self.bounds;
        for k in 0..3 {
            // Also rejects NaN.
            if !(x[k] + reach >= lo[k] && x[k] - reach <= hi[k]) {
                return;
            }
        }
        match &self.shape {
            Shape::InsideBox { half, open } => {
                if !(x.x.abs() < half.x && x.y.abs() < half.y && x.z.abs() < half.z) {
                    return;
                }
                for (f, closed) in open.iter().map(|o| !o).enumerate() {
                    let k = f / 2;
                    let s = if f % 2 == 0 { -1.0 } else { 1.0 };
                    let dist = half[k] - s * x[k];
                    if closed && dist < reach {
                        let mut q = [x.x, x.y, x.z];
                        q[k] = s * half[k];
                        out.push(MeshHit {
                            facet: f as u32,
                            point: q.into(),
                        });
                    }
                }
            }
            Shape::Cylinder { radius, height, side } => {
                if self.clear_of_side(x, reach) {
                    return;
                }
                let rho = (x.x * x.x + x.y * x.y).sqrt();
                if rho.is_nan() || rho <= 0.0 {
                    return;
                }
                let (facet, z) = if x.z < 0.0 {
                    (1, 0.0)
                } else if x.z > *height {
                    (2, *height)
                } else {
                    let on_side = match side {
                        CylinderSide::Inside => rho < *radius,
                        CylinderSide::Outside => rho > *radius,
                    };
                    if !on_side {
                        return;
                    }
                    (0, x.z)
                };
                let s = radius / rho;
                let q = Vec3::new(x.x * s, x.y * s, z);
                if (q - x).norm2() < reach * reach {
                    out.push(MeshHit { facet, point: q });
                }
            }
            Shape::Mesh(m) => m.contacts(x, reach, scratch, out),
        }
    }
}

/// Tangential history of wall contacts, keyed by (particle id, wall index, facet), and scratch.
#[derive(Debug, Clone, Default)]
pub(crate) struct WallContacts {
    /// By (particle id, wall, facet), each particle's together.
    pub(crate) map: ByParticle<(u32, u32, u32)>,
    pub(crate) next: ByParticle<(u32, u32, u32)>,
}

/// Per-thread scratch of the wall contact search.
#[derive(Debug, Clone, Default)]
pub(crate) struct WallScratch {
    /// Previous-step facets already handed over to a new contact of the current particle.
    pub(crate) claimed: Vec<u32>,
    pub(crate) hits: Vec<MeshHit>,
    pub(crate) mesh: MeshScratch,
    /// Per particle of a range, bit w set when plane w is within its reach (planes 0..64).
    pub(crate) near: Vec<u64>,
    /// Per particle of a range, bit w set when it may touch wall w (walls 0..64).
    pub(crate) near_walls: Vec<u64>,
}

impl WallContacts {
    /// Number of wall contacts at the last evaluation.
    pub(crate) fn len(&self) -> usize {
        self.map.len()
    }
}

/// History for a new contact `key` = (particle, wall, facet): that of a previous-step contact of the
/// same particle and wall on a facet no longer touched (the sphere moved on to a neighbouring facet,
/// so the tangential spring carries over and is rotated into the new tangent plane by the contact
/// law), or a fresh one.
/// `previous` are the particle's contacts of the previous step; of those free, the lowest facet's
/// is taken.
pub(crate) fn inherit(
    previous: &[((u32, u32, u32), ContactHistory)],
    hits: &[MeshHit],
    claimed: &mut Vec<u32>,
    key: (u32, u32, u32),
) -> ContactHistory {
    let (_, wall, _) = key;
    let free = previous
        .iter()
        .filter(|((_, w, f), _)| *w == wall && !claimed.contains(f) && !hits.iter().any(|x| x.facet == *f))
        .min_by_key(|((_, _, f), _)| *f);
    match free {
        Some(&((_, _, f), h)) => {
            claimed.push(f);
            h
        }
        None => ContactHistory::default(),
    }
}

/// Dynamic state of a wall, for checkpoints (the shape and flags come from the scene).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct WallState {
    pub origin: Vec3,
    pub axes: [Vec3; 3],
    pub velocity: Vec3,
    pub angular_velocity: Vec3,
    pub force: Vec3,
    pub torque: Vec3,
    pub enabled: bool,
    pub facet_forces: Vec<Vec3>,
}

// Checkpoint support (crate::output::checkpoint): state captured and restored verbatim.
impl Wall {
    pub(crate) fn state(&self) -> WallState {
        WallState {
            origin: self.origin,
            axes: self.axes,
            velocity: self.velocity,
            angular_velocity: self.angular_velocity,
            force: self.force,
            torque: self.torque,
            enabled: self.enabled,
            facet_forces: self.facet_forces.clone(),
        }
    }

    pub(crate) fn set_state(&mut self, s: WallState) {
        self.origin = s.origin;
        self.axes = s.axes;
        self.velocity = s.velocity;
        self.angular_velocity = s.angular_velocity;
        self.force = s.force;
        self.torque = s.torque;
        self.enabled = s.enabled;
        self.facet_forces = s.facet_forces;
    }

    /// What a checkpoint requires to be the same in the simulation restored into.
    pub(crate) fn static_description(&self) -> String {
        format!(
            "{:?}|{}|{:?}|{}",
            self.shape, self.material, self.bounds, self.record_facets
        )
    }
}

impl WallContacts {
    /// Contact history, sorted by key.
    pub(crate) fn history(&self) -> Vec<((u32, u32, u32), ContactHistory)> {
        let mut v: Vec<_> = self.map.iter().copied().collect();
        v.sort_unstable_by_key(|x| x.0);
        v
    }

    pub(crate) fn set_history(&mut self, h: Vec<((u32, u32, u32), ContactHistory)>) {
        self.map = h.into_iter().collect();
        self.next.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cylinder_finds_the_side_exactly_within_reach_early_out_or_not() {
        // Points inside the tube at every radius up to the wall, at the reach's boundary and away
        // from it: a hit exactly when the side is nearer than the reach, at the radial point.
        let (radius, height) = (0.021, 0.15);
        let w = Wall::cylinder(
            Vec3::ZERO,
            Vec3::new(0.0, 0.0, 1.0),
            radius,
            height,
            CylinderSide::Inside,
            0,
        )
        .unwrap();
        let mut scratch = MeshScratch::default();
        let mut hits = Vec::new();
        let mut rng = crate::generate::Rng::new(7);
        for k in 0..20_000 {
            let reach = 0.002 * (0.5 + rng.uniform());
            // A third anywhere, a third within 1e-12 m of the reach's boundary, a third about the
            // edge of the early answer (1e-9 radius² below (radius − reach)²).
            let rho = match k % 3 {
                0 => radius * rng.uniform(),
                1 => radius - reach + 1e-12 * (2.0 * rng.uniform() - 1.0),
                _ => {
                    let r_in = radius - reach;
                    (r_in * r_in - 1e-9 * radius * radius * (0.5 + rng.uniform())).sqrt()
                }
            };
            let phi = std::f64::consts::TAU * rng.uniform();
            let x = Vec3::new(rho * phi.cos(), rho * phi.sin(), 0.01 + 0.13 * rng.uniform());
            hits.clear();
            w.contacts(x, reach, &mut scratch, &mut hits);
            let rho = (x.x * x.x + x.y * x.y).sqrt();
            let q = Vec3::new(x.x * (radius / rho), x.y * (radius / rho), x.z);
            let want = (q - x).norm2() < reach * reach;
            assert_eq!(hits.len(), usize::from(want), "ρ = {rho}, reach = {reach}");
            if want {
                assert_eq!((hits[0].facet, hits[0].point), (0, q));
            }
            // Clear of the side by a pad is clear by any smaller reach: what lets the geometry
            // pass skip the wall for a particle flagged clear by the largest reach.
            let pad = reach * (1.0 + rng.uniform());
            if w.clear_of_side(x, pad) {
                assert!(
                    w.clear_of_side(x, reach) && hits.is_empty(),
                    "ρ = {rho}, reach {reach}, pad {pad}"
                );
            }
        }
    }

    #[test]
    fn the_world_box_holds_every_point_within_the_pad_of_a_turned_wall() {
        let mut rng = crate::generate::Rng::new(3);
        for _ in 0..200 {
            let axis = Vec3::new(rng.uniform() - 0.5, rng.uniform() - 0.5, rng.uniform() - 0.5);
            let base = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 10.0;
            let w = Wall::cylinder(base, axis, 0.02, 0.15, CylinderSide::Inside, 0).unwrap();
            let pad = 0.003;
            let (lo, hi) = w.world_box(pad);
            for _ in 0..50 {
                // A body-frame point anywhere within the pad of the bounds, on their faces too.
                let l = Vec3::new(
                    -0.023 + 0.046 * rng.uniform().round(),
                    -0.023 + 0.046 * rng.uniform(),
                    -0.003 + 0.156 * rng.uniform(),
                );
                let x = w.to_world(l);
                assert!(
                    x.x >= lo.x && x.x <= hi.x && x.y >= lo.y && x.y <= hi.y && x.z >= lo.z && x.z <= hi.z,
                    "{x:?} outside {lo:?}–{hi:?}"
                );
            }
        }
    }

    #[test]
    fn prescribed_rotation_and_translation() {
        let w = 2.0; // rad/s about y
        let mut p = Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), 0)
            .unwrap()
            .with_velocity(Vec3::new(0.1, 0.0, 0.0))
            .with_angular_velocity(Vec3::new(0.0, w, 0.0));
        let dt = 1e-4;
        for _ in 0..5000 {
            p.advance(dt);
        }
        // After 0.5 s: normal turned by ωt = 1 rad about y, point moved 0.05 m.
        let t: f64 = 0.5;
        let want = Vec3::new((w * t).sin(), 0.0, (w * t).cos());
        assert!((p.normal() - want).norm() < 1e-9);
        assert!((p.point().x - 0.05).abs() < 1e-12);
        // Surface velocity: v + ω × (x − point).
        let v = p.surface_velocity(p.point() + Vec3::new(0.0, 0.0, 1.0));
        assert!((v - Vec3::new(0.1 + w, 0.0, 0.0)).norm() < 1e-12);
    }
}
