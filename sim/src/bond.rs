//! Bonded particle model: EDEM "Hertz-Mindlin with Bonding" (legacy, fixed formation time), the
//! Potyondy & Cundall (2004) parallel bond as reference §3 states it.
//!
//! **Formation** (§3.1). At the first force evaluation at or after the pair's
//! [`BondParams::formation_time`], every pair of particles of the two materials whose *contact
//! spheres* overlap (centre distance ≤ Rc,i + Rc,j, see [`BondContactRadius`]) is bonded, once; no
//! bond of that material pair is formed afterwards (particles added later never bond). A new bond
//! carries no force or moment: the geometry at formation is its stress-free reference.
//!
//! **Bond disk** (§3.1, §3.2): radius RB ([`BondDiskRadius`]: EDEM V2 "bonded disk scale" × min(Ri, Rj)
//! or the legacy absolute radius), area A = πRB², polar moment J = πRB⁴/2, bending moment of area
//! I = J/2 = πRB⁴/4.
//!
//! **Incremental update** (§3.2), every step δt, for bodies *i*, *j* with unit normal n from *i* to
//! *j*, contact point in the middle of the overlap or gap (as the base contact), relative velocity
//! v = (velocity of *i*'s contact point) − (velocity of *j*'s), relative angular velocity ω = ωi − ωj:
//! * normal force (scalar, positive = compression): Fn += Sn·A·(v·n)·δt (the reference's
//!   δFn = −vn Sn A δt with vn the separation rate);
//! * shear force on *i*: Ft += −St·A·vt·δt, vt = v − (v·n)n;
//! * twisting moment on *i* (about n): Mn += −St·J·(ω·n)·δt;
//! * bending moment on *i*: Mb += −Sn·I·ωt·δt, ωt = ω − (ω·n)n.
//!
//! Before each increment the stored shear force and bending moment are carried with the bond frame
//! (not stated by EDEM; standard in PFC and the LIGGGHTS bond forks, §3.2): rotated by the rotation
//! taking the previous normal to the current one, then about the current normal by the pair's mean
//! spin ½(ωi + ωj)·n·δt. A rigid motion of the pair thus leaves the bond loads unchanged in the bond
//! frame. *i* receives force −Fn n + Ft and moment Mn n + Mb plus the torque of Ft about its centre;
//! *j* the opposite force and moment plus the torque of −Ft about its centre (angular momentum is
//! conserved).
//!
//! **Breakage** (§3.3), after the update: with the tensile normal force −Fn (negative in
//! compression, so compression offsets bending, as Potyondy–Cundall's σ = −F̄n/A + |M̄s|R̄/I),
//! σ = −Fn/A + |Mb|·RB/I and τ = |Ft|/A + |Mn|·RB/J. The bond breaks permanently when σ > σc or
//! τ > τc; a bond that breaks contributes no load in the step it breaks. The pair then interacts only
//! through the base contact.
//!
//! **With the base contact** (§3.2): bond loads are *added* to the Hertz–Mindlin (and JKR) contact of
//! the same pair, which is evaluated as for unbonded pairs (overlapping bonded particles feel both;
//! EDEM has no LIGGGHTS-style `disableNormalWhenBonded`). Bonds are kept in their own list, so a
//! stretched bond acts at any distance until it breaks.
//!
//! Units (§3.4): stiffness per unit area N/m³, critical stresses Pa, radii m, time s.

use crate::error::{check, Result};
use crate::material::MaterialTable;
use crate::particles::Particles;
use crate::periodic::Periodic;
use crate::vec3::{Rotation, Vec3};
use core::f64::consts::PI;

/// Radius RB of the bond's cross-section (the "bonded disk").
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BondDiskRadius {
    /// EDEM Bonding V2 "bonded disk scale": RB = scale × min(Ri, Rj), scale > 0.
    Scale(f64),
    /// EDEM legacy "bonded disk radius": RB in m, > 0, the same for every bond of the pair.
    Absolute(f64),
}

impl BondDiskRadius {
    /// RB (m) for a pair of radii `ri`, `rj`.
    pub fn resolve(self, ri: f64, rj: f64) -> f64 {
        match self {
            BondDiskRadius::Scale(s) => s * ri.min(rj),
            BondDiskRadius::Absolute(r) => r,
        }
    }
}

/// Contact radius Rc used at formation: two particles bond when their centre distance is at most
/// Rc,i + Rc,j (times 1 + 10⁻⁹, so exactly touching spheres bond despite rounding).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BondContactRadius {
    /// Rc = scale × R, scale ≥ 1 (EDEM requires the contact radius to exceed the physical one).
    Scale(f64),
    /// EDEM legacy "contact radius" in m, > 0; a particle's contact radius is max(Rc, R), so touching
    /// particles are always candidates.
    Absolute(f64),
}

impl BondContactRadius {
    /// Rc (m) of a particle of radius `r`.
    pub fn resolve(self, r: f64) -> f64 {
        match self {
            BondContactRadius::Scale(s) => s * r,
            BondContactRadius::Absolute(rc) => rc.max(r),
        }
    }

    /// Largest formation reach Rc,i + Rc,j for particles of radius at most `rmax` (m).
    pub fn reach(self, rmax: f64) -> f64 {
        2.0 * self.resolve(rmax)
    }
}

/// Bond parameters of a material pair (EDEM "Bonding" inputs), set with
/// [`MaterialTable::set_bond`](crate::MaterialTable::set_bond).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BondParams {
    /// Normal stiffness per unit area Sn (N/m³), > 0.
    pub normal_stiffness: f64,
    /// Shear stiffness per unit area St (N/m³), > 0.
    pub shear_stiffness: f64,
    /// Critical normal stress σc (Pa), > 0.
    pub critical_normal_stress: f64,
    /// Critical shear stress τc (Pa), > 0.
    pub critical_shear_stress: f64,
    /// Bond disk radius rule (default: scale 1, RB = min(Ri, Rj)).
    pub disk_radius: BondDiskRadius,
    /// Contact radius for formation (default: scale 1, touching or overlapping pairs).
    pub contact_radius: BondContactRadius,
    /// Bond formation time (s), ≥ 0 (default 0: bonds form at the first force evaluation).
    pub formation_time: f64,
}

impl BondParams {
    /// Bond parameters with RB = min(Ri, Rj), bonding touching pairs at t = 0.
    pub fn new(
        normal_stiffness: f64,
        shear_stiffness: f64,
        critical_normal_stress: f64,
        critical_shear_stress: f64,
    ) -> Self {
        BondParams {
            normal_stiffness,
            shear_stiffness,
            critical_normal_stress,
            critical_shear_stress,
            disk_radius: BondDiskRadius::Scale(1.0),
            contact_radius: BondContactRadius::Scale(1.0),
            formation_time: 0.0,
        }
    }

    /// The same with bond disk radius rule `r`.
    pub fn with_disk_radius(mut self, r: BondDiskRadius) -> Self {
        self.disk_radius = r;
        self
    }

    /// The same with contact radius rule `r`.
    pub fn with_contact_radius(mut self, r: BondContactRadius) -> Self {
        self.contact_radius = r;
        self
    }

    /// The same with bond formation time `t` (s).
    pub fn with_formation_time(mut self, t: f64) -> Self {
        self.formation_time = t;
        self
    }

    /// Rejects impossible values; `pair` names the material pair in the error.
    pub fn validate(&self, pair: &str) -> Result<()> {
        let f = |field: &str| {
            let s = format!("bond {pair}.{field}");
            move || s
        };
        let pos = [
            ("normal_stiffness", self.normal_stiffness, "> 0 N/m^3"),
            ("shear_stiffness", self.shear_stiffness, "> 0 N/m^3"),
            ("critical_normal_stress", self.critical_normal_stress, "> 0 Pa"),
            ("critical_shear_stress", self.critical_shear_stress, "> 0 Pa"),
        ];
        for (name, v, expected) in pos {
            check(f(name), v, v > 0.0, expected)?;
        }
        match self.disk_radius {
            BondDiskRadius::Scale(s) => check(f("disk_radius.scale"), s, s > 0.0, "> 0")?,
            BondDiskRadius::Absolute(r) => check(f("disk_radius"), r, r > 0.0, "> 0 m")?,
        }
        match self.contact_radius {
            BondContactRadius::Scale(s) => check(f("contact_radius.scale"), s, s >= 1.0, ">= 1")?,
            BondContactRadius::Absolute(r) => check(f("contact_radius"), r, r > 0.0, "> 0 m")?,
        }
        check(
            f("formation_time"),
            self.formation_time,
            self.formation_time >= 0.0,
            ">= 0 s",
        )
    }
}

/// Which critical stress a bond exceeded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BreakMode {
    /// σ = −Fn/A + |Mb|RB/I exceeded σc (checked first when both are exceeded).
    Normal,
    /// τ = |Ft|/A + |Mn|RB/J exceeded τc.
    Shear,
}

/// One intact bond. Loads are those acting on the lower-id particle *i*, in the current bond frame.
/// Equality compares its state, not the scratch of its last advance.
#[derive(Debug, Clone, Copy)]
pub struct Bond {
    pub(crate) i: u32,
    pub(crate) j: u32,
    pub(crate) radius: f64,
    pub(crate) normal: Vec3,
    pub(crate) fn_: f64,
    pub(crate) ft: Vec3,
    pub(crate) mn: f64,
    pub(crate) mb: Vec3,
    /// r_i + r_j − |d| at the last advance (m; negative for a gap): the contact arms of the loads
    /// ([`Bond::torque_on`]). Scratch: a restored bond gets it at its next advance.
    pub(crate) overlap: f64,
}

/// Kinematics of a bonded pair at one evaluation (crate internal).
#[derive(Debug, Clone, Copy)]
pub(crate) struct BondKinematics {
    /// Current unit normal from *i* to *j*.
    pub n: Vec3,
    /// Mid-step normal, normalised n_old + n.
    pub n_mid: Vec3,
    /// Velocity of *i*'s contact point minus *j*'s.
    pub vrel: Vec3,
    /// ωi − ωj.
    pub wrel: Vec3,
    /// ½(ωi + ωj), for the frame's spin about n.
    pub wmean: Vec3,
}

impl PartialEq for Bond {
    fn eq(&self, o: &Bond) -> bool {
        let Bond {
            i,
            j,
            radius,
            normal,
            fn_,
            ft,
            mn,
            mb,
            overlap: _,
        } = *self;
        (i, j, radius, normal, fn_, ft, mn, mb) == (o.i, o.j, o.radius, o.normal, o.fn_, o.ft, o.mn, o.mb)
    }
}

impl Bond {
    /// A stress-free bond between particles with ids `i` < `j`, normal `n`, disk radius `radius`.
    pub(crate) fn new(i: u32, j: u32, n: Vec3, radius: f64) -> Self {
        Bond {
            i,
            j,
            radius,
            normal: n,
            fn_: 0.0,
            ft: Vec3::ZERO,
            mn: 0.0,
            mb: Vec3::ZERO,
            overlap: 0.0,
        }
    }

    /// Stable ids (lower, higher) of the bonded particles.
    pub fn ids(&self) -> (u32, u32) {
        (self.i, self.j)
    }

    /// Bond disk radius RB (m).
    pub fn disk_radius(&self) -> f64 {
        self.radius
    }

    /// Cross-section area A = πRB² (m²).
    pub fn area(&self) -> f64 {
        PI * self.radius * self.radius
    }

    /// Polar moment of area J = πRB⁴/2 (m⁴).
    pub fn polar_moment(&self) -> f64 {
        0.5 * PI * self.radius.powi(4)
    }

    /// Bending moment of area I = J/2 = πRB⁴/4 (m⁴).
    pub fn bending_moment_of_area(&self) -> f64 {
        0.25 * PI * self.radius.powi(4)
    }

    /// Bond normal n (unit, from the lower-id particle to the other) at the last evaluation.
    pub fn normal(&self) -> Vec3 {
        self.normal
    }

    /// Scalar normal force Fn (N), positive in compression, negative in tension.
    pub fn normal_force(&self) -> f64 {
        self.fn_
    }

    /// Shear force on the lower-id particle (N), perpendicular to [`Bond::normal`].
    pub fn shear_force(&self) -> Vec3 {
        self.ft
    }

    /// Twisting moment on the lower-id particle about [`Bond::normal`] (N·m, signed).
    pub fn twisting_moment(&self) -> f64 {
        self.mn
    }

    /// Bending moment on the lower-id particle (N·m), perpendicular to [`Bond::normal`].
    pub fn bending_moment(&self) -> Vec3 {
        self.mb
    }

    /// Total force the bond exerts on the lower-id particle (N).
    pub fn force(&self) -> Vec3 {
        self.ft - self.normal * self.fn_
    }

    /// Torque of the last advance on the particle at `end` (0: *i*, 1: *j*) of radius `radius`
    /// (N·m): the shear force's about its centre, at the contact arm r − overlap/2 along the
    /// normal, plus the twisting and bending moments (with the sign of that end).
    pub(crate) fn torque_on(&self, end: u32, radius: f64) -> Vec3 {
        let n = self.normal;
        let m = n * self.mn + self.mb;
        let tf = n.cross(self.ft);
        let arm = radius - 0.5 * self.overlap;
        if end == 0 {
            tf * arm + m
        } else {
            tf * arm - m
        }
    }

    /// Maximum normal stress σ = −Fn/A + |Mb|RB/I (Pa; tension positive).
    pub fn normal_stress(&self) -> f64 {
        self.stresses().0
    }

    /// Maximum shear stress τ = |Ft|/A + |Mn|RB/J (Pa).
    pub fn shear_stress(&self) -> f64 {
        self.stresses().1
    }

    /// (σ, τ) with one division: 1/A = 1/(π RB²), RB/I = 4/(A·RB) and RB/J = 2/(A·RB).
    fn stresses(&self) -> (f64, f64) {
        let inv_r = 1.0 / self.radius;
        let inv_a = inv_r * inv_r * (1.0 / PI);
        let arm = inv_a * inv_r;
        (
            -self.fn_ * inv_a + self.mb.norm() * (4.0 * arm),
            self.ft.norm() * inv_a + self.mn.abs() * (2.0 * arm),
        )
    }

    /// Advances the bond by `dt` with the pair's kinematics `k`; returns the break mode if a critical
    /// stress is now exceeded (the caller then removes the bond and applies nothing).
    /// `bond_lanes` repeats these operations in the same order over eight bonds; a change here
    /// must be made there too (its test compares the bits).
    pub(crate) fn update(&mut self, p: &BondParams, k: &BondKinematics, dt: f64) -> Option<BreakMode> {
        let n = k.n;
        // Carry the stored tangential vectors with the frame: n_old → n, then spin about n.
        let rot = rotation_between(self.normal, n);
        let spin = Rotation::new(n * (k.wmean.dot(n) * dt));
        let carry = |v: Vec3, rot: &Rotation| {
            let v = spin.apply(rot.apply(v));
            // Remove the rounding drift out of the tangent plane.
            v - n * v.dot(n)
        };
        let (full, half) = Rotation::with_half(rot);
        self.ft = carry(self.ft, &full);
        self.mb = carry(self.mb, &full);
        self.normal = n;

        // Increments split along the mid-step normal (the step's velocities are chord velocities:
        // a rigid rotation then has exactly no normal rate), then brought into the current plane.
        let h = k.n_mid;
        let a = self.area();
        let j = self.polar_moment();
        let i = 0.5 * j;
        let un = k.vrel.dot(h);
        let vt = k.vrel - h * un;
        let wn = k.wrel.dot(h);
        let wt = k.wrel - h * wn;
        self.fn_ += p.normal_stiffness * a * un * dt;
        self.ft += carry(vt * (-p.shear_stiffness * a * dt), &half);
        self.mn += -p.shear_stiffness * j * wn * dt;
        self.mb += carry(wt * (-p.normal_stiffness * i * dt), &half);

        let (sigma, tau) = self.stresses();
        if sigma > p.critical_normal_stress {
            Some(BreakMode::Normal)
        } else if tau > p.critical_shear_stress {
            Some(BreakMode::Shear)
        } else {
            None
        }
    }
}

/// What a bond's step reads besides the bond and its particles' storage slots (crate internal):
/// the particles, the bond parameters and the periodic images.
pub(crate) struct BondInputs<'a> {
    pub p: &'a Particles,
    pub materials: &'a MaterialTable,
    pub per: &'a Periodic,
}

/// Advances `bond`, whose particles are in slots `ends`, by `dt` on the particles of `c`; returns
/// how it broke, if it did. Its loads are then [`Bond::force`] and [`Bond::torque_on`].
pub(crate) fn advance(bond: &mut Bond, ends: [u32; 2], c: &BondInputs<'_>, dt: f64) -> Option<BreakMode> {
    let pp = c.p;
    let (i, j) = (ends[0] as usize, ends[1] as usize);
    // The table cannot change after construction, so a formed bond always finds its parameters;
    // were one not to, it would carry no load.
    let Some(params) = c.materials.bond(pp.material[i], pp.material[j]) else {
        (bond.fn_, bond.ft, bond.mn, bond.mb) = (0.0, Vec3::ZERO, 0.0, Vec3::ZERO);
        return None;
    };
    let d = c.per.min_image(pp.position[j] - pp.position[i]);
    let dist = d.norm();
    // Coincident centres (or NaN, reported by the NaN check): keep the previous normal.
    let n = d.normalized_fast().unwrap_or(bond.normal);
    let overlap = pp.radius[i] + pp.radius[j] - dist;
    bond.overlap = overlap;
    let (arm_i, arm_j) = (pp.radius[i] - 0.5 * overlap, pp.radius[j] - 0.5 * overlap);
    // Velocities are mid-step values: take the contact arms along the mid-step normal.
    let n_mid = (bond.normal + n).normalized_fast().unwrap_or(n);
    let kin = BondKinematics {
        n,
        n_mid,
        vrel: (pp.velocity[i] + pp.angular_velocity[i].cross(n_mid * arm_i))
            - (pp.velocity[j] + pp.angular_velocity[j].cross(n_mid * (-arm_j))),
        wrel: pp.angular_velocity[i] - pp.angular_velocity[j],
        wmean: (pp.angular_velocity[i] + pp.angular_velocity[j]) * 0.5,
    };
    bond.update(params, &kin, dt)
}

/// Rotation vector (axis × angle) of the shortest rotation taking unit `a` to unit `b`.
pub(crate) fn rotation_between(a: Vec3, b: Vec3) -> Vec3 {
    let axis = a.cross(b);
    let s = axis.norm();
    let c = a.dot(b);
    if s > 0.0 {
        // atan2(s, c) / s; for the small turns of one step the series of atan(t)/t, t = s/c, is
        // exact to rounding (next term t⁶/7 < 1e-20) and avoids atan2.
        let ratio = if s < 1e-3 && c > 0.0 {
            let inv_c = 1.0 / c;
            let t = s * inv_c;
            let t2 = t * t;
            (1.0 - t2 * (1.0 / 3.0 - t2 * (1.0 / 5.0))) * inv_c
        } else {
            s.atan2(c) / s
        };
        axis * ratio
    } else {
        Vec3::ZERO
    }
}

/// A bond that broke.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrokenBond {
    /// Stable ids (lower, higher) of the formerly bonded particles.
    pub ids: (u32, u32),
    /// Step counter at which it broke.
    pub step: u64,
    /// Simulated time at which it broke (s).
    pub time: f64,
    /// Which critical stress was exceeded.
    pub mode: BreakMode,
    /// σ at breakage (Pa).
    pub normal_stress: f64,
    /// τ at breakage (Pa).
    pub shear_stress: f64,
}

/// Bond counts after one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BondCounts {
    /// Step counter (0 = the initial force evaluation).
    pub step: u64,
    /// Simulated time (s).
    pub time: f64,
    /// Intact bonds after the step.
    pub intact: usize,
    /// Bonds broken since the start, this step included.
    pub broken_total: u64,
    /// Bonds formed during this step.
    pub formed: usize,
    /// Bonds broken during this step.
    pub broken: usize,
}

/// Stiffness and stability estimate of a bond between two particles (crate internal).
///
/// Returns (reference period, fastest angular frequency): the period
/// T = 2π√(m*/(max(Sn, St)·A)) of reference §3.5 (m* = mi mj/(mi + mj), translational modes), and an
/// upper estimate of the fastest frequency including the rotational modes, ω² = max over
/// {max(Sn,St)A/m*, St·A(Ri²/Ii + Rj²/Ij) + max(Sn·I, St·J)(1/Ii + 1/Ij)} — the shear spring acting
/// through the lever arms makes the rotational modes up to ≈ 1.8× faster than the axial one.
pub(crate) fn bond_frequencies(p: &BondParams, inv_m: (f64, f64), inv_i: (f64, f64), radii: (f64, f64)) -> (f64, f64) {
    let rb = p.disk_radius.resolve(radii.0, radii.1);
    let a = PI * rb * rb;
    let j = 0.5 * PI * rb.powi(4);
    let k = p.normal_stiffness.max(p.shear_stiffness) * a;
    let w_trans2 = k * (inv_m.0 + inv_m.1);
    let w_rot2 = p.shear_stiffness * a * (radii.0 * radii.0 * inv_i.0 + radii.1 * radii.1 * inv_i.1)
        + (p.normal_stiffness * 0.5 * j).max(p.shear_stiffness * j) * (inv_i.0 + inv_i.1);
    let period = if w_trans2 > 0.0 {
        2.0 * PI / w_trans2.sqrt()
    } else {
        f64::INFINITY
    };
    (period, w_trans2.max(w_rot2).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_fields() {
        let ok = BondParams::new(1e9, 1e9, 1e5, 1e5);
        assert!(ok.validate("a-b").is_ok());
        let e = BondParams::new(-1.0, 1e9, 1e5, 1e5).validate("a-b").unwrap_err();
        assert!(e.to_string().contains("bond a-b.normal_stiffness"), "{e}");
        let e = ok
            .with_contact_radius(BondContactRadius::Scale(0.9))
            .validate("a-b")
            .unwrap_err();
        assert!(e.to_string().contains("contact_radius.scale"), "{e}");
        let e = ok.with_formation_time(f64::NAN).validate("a-b").unwrap_err();
        assert!(e.to_string().contains("formation_time"), "{e}");
    }

    #[test]
    fn reference_period_table() {
        // Reference §3.5: R = 1 mm, ρ = 2500, m* = m/2, RB = R: T/20 = 4.1e-4 s (Sn = 1e6), 1.3e-5 s (1e9).
        let m = 2500.0 * 4.0 / 3.0 * PI * 1e-9;
        let ii = 1.0 / (0.4 * m * 1e-6);
        for (sn, want) in [(1e6, 4.1e-4), (1e9, 1.3e-5)] {
            let p = BondParams::new(sn, sn, 1e5, 1e5);
            let (t, _) = bond_frequencies(&p, (1.0 / m, 1.0 / m), (ii, ii), (1e-3, 1e-3));
            assert!((t / 20.0 - want).abs() < 0.03 * want, "{t}");
        }
    }

    #[test]
    fn the_stresses_are_the_closed_forms() {
        let mut b = Bond::new(0, 1, Vec3::new(0.0, 0.0, 1.0), 1.7e-3);
        (b.fn_, b.ft, b.mn, b.mb) = (-2.5, Vec3::new(0.4, -1.1, 0.0), 3e-4, Vec3::new(-2e-4, 5e-4, 0.0));
        let r: f64 = 1.7e-3;
        let a = PI * r * r;
        let (i, j) = (PI * r.powi(4) / 4.0, PI * r.powi(4) / 2.0);
        let sigma = 2.5 / a + b.mb.norm() * r / i;
        let tau = b.ft.norm() / a + 3e-4 * r / j;
        assert!(
            (b.normal_stress() - sigma).abs() < 1e-13 * sigma,
            "{} {sigma}",
            b.normal_stress()
        );
        assert!(
            (b.shear_stress() - tau).abs() < 1e-13 * tau,
            "{} {tau}",
            b.shear_stress()
        );
    }
}
