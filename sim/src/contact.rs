//! Contact laws: Hertz–Mindlin (no slip) as EDEM and LIGGGHTS write it, EDEM's JKR (V1) normal
//! force, and the magnitude of EDEM's type A rolling-friction torque.
//!
//! Conventions: for a contact between bodies *i* and *j*, `n` is the unit vector from *i* towards *j*,
//! the overlap δ is positive in contact (negative = gap, meaningful only with JKR), the scalar normal
//! force `f` is positive when repulsive (the force on *i* is `−f n`), and `vrel` is the velocity of
//! *i*'s contact point minus *j*'s.
//!
//! Formulas (reference §1):
//! * Fn = (4/3) E* √R* δ^{3/2}, Sn = 2E*√(R*δ), St = 8G*√(R*δ);
//! * normal and tangential dashpots −2√(5/6)·β·√(S m*)·v with β = ln e / √(ln²e + π²);
//! * tangential spring displacement kept per contact, Ft = −St·ξ with the current St;
//! * Coulomb limit |Ft| ≤ μs |Fn| (see [`SlidingConvention`] for the sliding branch).
//!
//! sjkr (reference §2.3, LIGGGHTS' simplified JKR): an attraction k·A over the contact disc area A
//! while overlapping, k the cohesion energy density (J/m³).
//!
//! JKR (reference §2): F = −4√(πγE*) a^{3/2} + 4E*a³/(3R*), δ = a²/R* − √(4πγa/E*), zero below the
//! cut-off overlap δc of [`jkr_cutoff_overlap`]. With JKR the stiffnesses use the contact radius:
//! Sn = 2E*a, St = 8G*a (identical to Hertz when γ = 0, finite at negative overlap), and the Coulomb
//! limit and rolling torque use the repulsive part F + 3πγR* (≥ 0 on the whole curve; EDEM documents
//! that friction "depends on the positive repulsive part", realised here as μ|F_JKR + 2·F_pullout|
//! with F_pullout = (3/2)πγR*).

use crate::material::PairParams;
use crate::vec3::Vec3;
use core::f64::consts::PI;

/// What the sliding (Coulomb-limited) branch of the tangential force does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SlidingConvention {
    /// LIGGGHTS `tangential_model_history`: the *elastic* trial force −St·ξ is compared with μ|Fn|;
    /// when it exceeds it the force is μ|Fn| along the trial force, the spring is rewritten to
    /// ξ = −Ft/St and **no** tangential damping is added; while sticking the force is spring + dashpot
    /// (which may then exceed μ|Fn| by the dashpot part, as in LIGGGHTS).
    #[default]
    Liggghts,
    /// Chrono DEM-Engine: the trial force spring + dashpot is capped to μ|Fn| and the spring is
    /// back-computed from the capped total.
    DemEngine,
}

/// How the stored tangential spring is brought into the current tangent plane each step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HistoryUpdate {
    /// Remove the normal component and rescale to the previous length (a rotation for small changes of
    /// the normal; the LAMMPS `gran/*/history` form). Default.
    #[default]
    Rotate,
    /// Remove the normal component only (LIGGGHTS `tangential_model_history`).
    Project,
}

/// Rolling-resistance model.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum RollingModel {
    /// EDEM "standard" (type A, constant directional torque): τi = −μr Fn Ri ω̂i per body, with the
    /// guard that one step cannot reverse the spin. Default.
    #[default]
    ConstantTorque,
    /// Elastic-plastic spring-dashpot (LIGGGHTS `epsd`, Ai et al. 2011): rolling spring
    /// kr = 2.25 kn μr² R*² on the relative angular velocity (torsion removed), capped at
    /// μr |Fn| R*, viscous part ηr·2√(Ir kr)·ωr only while not fully mobilised,
    /// Ir = 1.4 (mi Ri² mj Rj²)/(mi Ri² + mj Rj²) (1.4 m R² against walls). Unlike LIGGGHTS the
    /// total (spring + dashpot) is also capped at μr |Fn| R*.
    Epsd {
        /// Rolling viscous damping ratio ηr (LIGGGHTS `coefficientRollingViscousDamping`), ≥ 0.
        viscous_damping: f64,
    },
}

/// Options of the contact laws.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactOptions {
    /// Clip the net normal force so damping can never make it more attractive than the elastic
    /// (Hertz or JKR) force; with plain Hertz this is LIGGGHTS' `limitForce` (Fn ≥ 0). Off by default,
    /// as in EDEM: then the recovered restitution equals the input exactly.
    pub clip_attractive_normal: bool,
    /// Sliding-branch convention.
    pub sliding: SlidingConvention,
    /// Tangential history update.
    pub history: HistoryUpdate,
    /// Rolling-resistance model.
    pub rolling: RollingModel,
}

/// State kept per contact between steps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactHistory {
    /// Accumulated tangential spring displacement ξ (m), in the tangent plane.
    pub shear: Vec3,
    /// Elastic rolling torque on body *i* (N·m), EPSD only.
    pub rolling: Vec3,
}

/// Geometry and kinematics of one contact, as seen from body *i*.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactInput {
    /// Unit normal from *i* towards *j*.
    pub n: Vec3,
    /// Overlap δ (m), > 0 in contact.
    pub overlap: f64,
    /// Effective radius R* (m).
    pub r_eff: f64,
    /// ∛R* (m^⅓), read only when the pair has JKR cohesion (its cut-off and contact-radius solve
    /// scale with it; the caller has usually computed it for its reach test already).
    pub r_eff_cbrt: f64,
    /// Effective mass m* (kg); `f64::INFINITY` when both bodies are kinematic (no damping then).
    pub m_eff: f64,
    /// Velocity of *i*'s contact point minus that of *j* (m/s).
    pub vrel: Vec3,
    /// Contact disc area A (m²) for `sjkr` cohesion ([`sjkr_area`], [`sjkr_wall_area`]); only read
    /// when the pair has a cohesion energy density, so 0 is fine otherwise.
    pub cohesion_area: f64,
}

/// Area of the intersection disc of two spheres of radii `ri`, `rj` at centre distance `r` (m²),
/// LIGGGHTS `sjkr`: (π/4)(Ri+Rj−r)(r+Ri−Rj)(r−Ri+Rj)(r+Ri+Rj)/r², zero once apart; `inv_r` = 1/r
/// (the contact law has it already: a division saved). The reference's §2.3 writes the first
/// factor as (r−Ri−Rj), which is negative while overlapping; LIGGGHTS' source negates the whole
/// product (`- M_PI/4 * (...)`), and the disc's own geometry (π(Ri² − x²)) agrees with that.
#[inline]
pub fn sjkr_area(ri: f64, rj: f64, r: f64, inv_r: f64) -> f64 {
    let a = (ri + rj - r) * (r + ri - rj) * (r - ri + rj) * (r + ri + rj);
    (0.25 * PI * a * (inv_r * inv_r)).max(0.0)
}

/// Area of the disc cut from a sphere of radius `ri` by a wall at centre distance `r` (m²),
/// LIGGGHTS `sjkr` against walls: π(Ri² − r²).
#[inline]
pub fn sjkr_wall_area(ri: f64, r: f64) -> f64 {
    (PI * (ri * ri - r * r)).max(0.0)
}

/// Result of one contact evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactOutput {
    /// Total force on *i* (N); *j* receives the opposite.
    pub force: Vec3,
    /// Tangential part of `force` (N), for torques: τi = arm_i n × Ft, τj = arm_j n × Ft.
    pub tangential: Vec3,
    /// Net scalar normal force (N), positive = repulsive.
    pub normal: f64,
    /// Normal force used by the Coulomb limit and rolling friction (N, ≥ 0): |net| for Hertz,
    /// |net + 3πγR*| for JKR.
    pub friction_normal: f64,
    /// True when the Coulomb limit was active this step.
    pub sliding: bool,
    /// Secant normal stiffness kn = (2/3)·Sn (N/m), LIGGGHTS' `kn` (Fn,el = kn δ for Hertz).
    pub kn: f64,
}

/// Elastic Hertz normal force (4/3) E* √R* δ^{3/2} (N); 0 for δ ≤ 0.
#[inline]
pub fn hertz_normal_force(overlap: f64, r_eff: f64, e_eff: f64) -> f64 {
    if overlap <= 0.0 {
        0.0
    } else {
        4.0 / 3.0 * e_eff * r_eff.sqrt() * overlap * overlap.sqrt()
    }
}

/// Overlap δ(a) = a²/R* − √(4πγa/E*) of the JKR curve for contact radius `a` (m).
#[inline]
pub fn jkr_overlap(a: f64, r_eff: f64, e_eff: f64, gamma: f64) -> f64 {
    a * a / r_eff - (4.0 * PI * gamma * a / e_eff).sqrt()
}

/// JKR normal force F(a) = −4√(πγE*) a^{3/2} + 4E*a³/(3R*) (N, positive repulsive).
#[inline]
pub fn jkr_force_from_radius(a: f64, r_eff: f64, e_eff: f64, gamma: f64) -> f64 {
    jkr_force(a, r_eff, e_eff, jkr_f_unit(e_eff, gamma))
}

/// −4√(πγE*), the adhesive coefficient of the JKR force (a per-pair constant).
#[inline]
pub fn jkr_f_unit(e_eff: f64, gamma: f64) -> f64 {
    -4.0 * (PI * gamma * e_eff).sqrt()
}

/// c = √(4πγ/E*) of the contact-radius equation (a per-pair constant).
#[inline]
pub fn jkr_c(e_eff: f64, gamma: f64) -> f64 {
    (4.0 * PI * gamma / e_eff).sqrt()
}

/// The JKR force with its adhesive coefficient `f_unit` = [`jkr_f_unit`] given.
#[inline]
fn jkr_force(a: f64, r_eff: f64, e_eff: f64, f_unit: f64) -> f64 {
    f_unit * a * a.sqrt() + 4.0 * e_eff * a * a * a / (3.0 * r_eff)
}

/// EDEM's JKR cut-off: the overlap δc (m, < 0) at a_c = [(9πγR*²/(2E*))(3/4 − 1/√2)]^{1/3}; no force
/// for δ < δc. Returns 0 for γ = 0.
pub fn jkr_cutoff_overlap(r_eff: f64, e_eff: f64, gamma: f64) -> f64 {
    if gamma <= 0.0 {
        return 0.0;
    }
    let ac = (9.0 * PI * gamma * r_eff * r_eff / (2.0 * e_eff) * (0.75 - core::f64::consts::FRAC_1_SQRT_2)).cbrt();
    jkr_overlap(ac, r_eff, e_eff, gamma)
}

/// Cube root of a positive, finite, normal `x` to within 2 ulp, several times faster than the
/// correctly rounded library cube root that the JKR contact costs two of per contact per step: a
/// bit-level first guess within 4 % (the exponent divided by three) and three Halley steps (each
/// cubing the relative error). Anything else goes to `f64::cbrt`.
#[inline(always)]
pub fn cbrt(x: f64) -> f64 {
    if !(x.is_normal() && x > 0.0) {
        return x.cbrt();
    }
    let mut y = f64::from_bits(x.to_bits() / 3 + 0x2a9f_7893_782d_a1ce);
    for _ in 0..3 {
        let y3 = y * y * y;
        y *= (y3 + 2.0 * x) / (2.0 * y3 + x);
    }
    y
}

/// The stable (larger) JKR contact radius `a` (m) for overlap δ, or `None` when δ is below the
/// smallest overlap the curve reaches (≈ −1.19 δ_u, beyond EDEM's cut-off).
///
/// Solves x⁴/R* − c·x − δ = 0 for x = √a, c = √(4πγ/E*), by Newton's method started to the right of
/// the root: the function is convex and increasing there, so the iteration decreases monotonically to
/// the larger root for every δ with no bracketing failure (γ = 0 gives a = √(R*δ)).
pub fn jkr_contact_radius(overlap: f64, r_eff: f64, e_eff: f64, gamma: f64) -> Option<f64> {
    if gamma <= 0.0 {
        return if overlap > 0.0 {
            Some((r_eff * overlap).sqrt())
        } else {
            None
        };
    }
    let c = jkr_c(e_eff, gamma);
    jkr_radius_solve(overlap, r_eff, c, cbrt(c * r_eff / 4.0))
}

/// The root of [`jkr_contact_radius`] with its constants at hand: c = √(4πγ/E*) and the turning
/// point x_m = (cR*/4)^(1/3) (γ > 0).
#[inline]
fn jkr_radius_solve(overlap: f64, r_eff: f64, c: f64, xm: f64) -> Option<f64> {
    // One division for the solve: every iteration's x⁴/R* and 4x³/R* multiply by 1/R*.
    let inv_r = 1.0 / r_eff;
    let g = |x: f64| x * x * x * x * inv_r - c * x - overlap;
    // Minimum of g at x_m: no root if g(x_m) > 0.
    if g(xm) > 0.0 {
        return None;
    }
    // Start where x⁴/R ≥ max(2δ, 2cx) ≥ δ + cx, i.e. g ≥ 0 and x ≥ x_m ((2cR)^{1/3} = 2 x_m).
    let mut x = (2.0 * r_eff * overlap.max(0.0)).sqrt().sqrt().max(2.0 * xm);
    // Two fixed-point steps x ← (R(δ + c x))^{1/4} tighten the start and keep it right of the
    // root: with g(x) ≥ 0 the new x⁴/R = δ + c x ≥ δ + c x_root, and ≤ x⁴/R of the old.
    for _ in 0..2 {
        let y = (r_eff * (overlap + c * x)).max(0.0).sqrt().sqrt();
        if y >= xm && y <= x {
            x = y;
        }
    }
    for _ in 0..100 {
        let gx = g(x);
        let dg = 4.0 * x * x * x * inv_r - c;
        if dg <= 0.0 {
            break;
        }
        let step = gx / dg;
        x -= step;
        if step.abs() <= 1e-15 * x {
            break;
        }
    }
    let x = x.max(xm);
    Some(x * x)
}

/// JKR normal force (N, positive repulsive) at overlap δ; 0 below the cut-off δc.
pub fn jkr_normal_force(overlap: f64, r_eff: f64, e_eff: f64, gamma: f64) -> f64 {
    if gamma <= 0.0 {
        return hertz_normal_force(overlap, r_eff, e_eff);
    }
    if overlap < jkr_cutoff_overlap(r_eff, e_eff, gamma) {
        return 0.0;
    }
    match jkr_contact_radius(overlap, r_eff, e_eff, gamma) {
        Some(a) => jkr_force_from_radius(a, r_eff, e_eff, gamma),
        None => 0.0,
    }
}

/// Evaluates the Hertz–Mindlin (no slip) contact, with JKR cohesion when `p.gamma > 0`, updating
/// the tangential history by `vt·dt`. Returns `None` when the bodies do not interact (δ ≤ 0 without
/// cohesion, δ < δc with it); the caller then drops the history.
// Always inlined: it is the body of the hot loop, and a call passes its inputs and outputs through
// the stack.
#[inline(always)]
pub fn hertz_mindlin(
    p: &PairParams,
    c: &ContactInput,
    dt: f64,
    hist: &mut ContactHistory,
    opts: &ContactOptions,
) -> Option<ContactOutput> {
    let delta = c.overlap;
    let (f_el, sn, st, repulsive_offset) = if p.gamma > 0.0 {
        // One cube root per contact: the cut-off and the curve's turning point both scale as ∛R*.
        let r3 = c.r_eff_cbrt;
        if delta < p.jkr_cutoff_from_cbrt(r3) {
            return None;
        }
        let a = jkr_radius_solve(delta, c.r_eff, p.jkr_c, p.jkr_xm_unit * r3)?;
        let f = jkr_force(a, c.r_eff, p.e_eff, p.jkr_f_unit);
        (f, 2.0 * p.e_eff * a, 8.0 * p.g_eff * a, 3.0 * PI * p.gamma * c.r_eff)
    } else {
        if delta <= 0.0 {
            return None;
        }
        let sq = (c.r_eff * delta).sqrt();
        let sn = 2.0 * p.e_eff * sq;
        (2.0 / 3.0 * sn * delta, sn, 8.0 * p.g_eff * sq, 0.0)
    };

    let un = c.vrel.dot(c.n); // > 0 while approaching
    let finite_m = c.m_eff.is_finite();
    let gn = if finite_m {
        p.damping * (sn * c.m_eff).sqrt()
    } else {
        0.0
    };
    let mut f = f_el + gn * un;
    if opts.clip_attractive_normal {
        f = f.max(f_el.min(0.0));
    }
    let friction_normal = (f + repulsive_offset).abs();
    // sjkr cohesion as LIGGGHTS adds it: after damping, not counted in the Coulomb limit
    // (`tangential_reduce off`, its default) nor in the rolling torque.
    if p.cohesion_k > 0.0 && delta > 0.0 {
        f -= p.cohesion_k * c.cohesion_area;
    }

    // Tangential spring: bring into the current tangent plane, then accumulate.
    let vt = c.vrel - c.n * un;
    let mut s = to_tangent_plane(hist.shear, c.n, opts.history);
    s += vt * dt;
    let ft_el = s * (-st);
    // √(St m*) = √(Sn m*)·√(St/Sn), the ratio a per-pair constant (one square root saved).
    let gt = gn * p.damping_t_ratio;
    let ft_damp = vt * (-gt);
    let limit = p.mu_s * friction_normal;
    let mut sliding = false;
    let ft = if limit <= 0.0 {
        // No friction (μs = 0 or no repulsive load): no tangential force at all, not even the
        // dashpot that the sticking branch would otherwise add on a fresh contact.
        s = Vec3::ZERO;
        sliding = true;
        Vec3::ZERO
    } else {
        match opts.sliding {
            SlidingConvention::Liggghts => {
                let m2 = ft_el.norm2();
                if m2 > limit * limit {
                    sliding = true;
                    let ft = ft_el * (limit / m2.sqrt());
                    s = if st > 0.0 { ft * (-1.0 / st) } else { Vec3::ZERO };
                    ft
                } else {
                    ft_el + ft_damp
                }
            }
            SlidingConvention::DemEngine => {
                let trial = ft_el + ft_damp;
                let m2 = trial.norm2();
                if m2 > limit * limit {
                    sliding = true;
                    let ft = trial * (limit / m2.sqrt());
                    s = if st > 0.0 {
                        (ft - ft_damp) * (-1.0 / st)
                    } else {
                        Vec3::ZERO
                    };
                    ft
                } else {
                    trial
                }
            }
        }
    };
    hist.shear = s;
    Some(ContactOutput {
        force: ft - c.n * f,
        tangential: ft,
        normal: f,
        friction_normal,
        sliding,
        kn: 2.0 / 3.0 * sn,
    })
}

/// Brings a stored tangent-plane vector into the plane normal to `n` as [`HistoryUpdate`] says.
#[inline]
fn to_tangent_plane(v: Vec3, n: Vec3, mode: HistoryUpdate) -> Vec3 {
    let mut s = v - n * v.dot(n);
    if mode == HistoryUpdate::Rotate {
        let (l_new, l_old) = (s.norm2(), v.norm2());
        if l_new > 0.0 {
            s *= (l_old / l_new).sqrt();
        }
    }
    s
}

/// EPSD rolling torque on body *i* (N·m; *j* receives the opposite), updating the stored elastic
/// part. `omega_rel` = ωi − ωj, `inv_inertia_red` = 1/Ir (0 when both bodies are kinematic),
/// `out` the contact's normal evaluation of this step.
#[allow(clippy::too_many_arguments)]
pub fn epsd_rolling_torque(
    p: &PairParams,
    out: &ContactOutput,
    n: Vec3,
    r_eff: f64,
    omega_rel: Vec3,
    inv_inertia_red: f64,
    viscous_damping: f64,
    dt: f64,
    hist: &mut ContactHistory,
    mode: HistoryUpdate,
) -> Vec3 {
    let kr = 2.25 * out.kn * p.mu_r * p.mu_r * r_eff * r_eff;
    let wr = omega_rel - n * omega_rel.dot(n);
    let mut m = to_tangent_plane(hist.rolling, n, mode) - wr * (kr * dt);
    let m_max = p.mu_r * out.friction_normal * r_eff;
    let m2 = m.norm2();
    let total = if m2 > m_max * m_max {
        m = if m2 > 0.0 { m * (m_max / m2.sqrt()) } else { Vec3::ZERO };
        m
    } else if inv_inertia_red > 0.0 {
        // Unlike LIGGGHTS, the total is capped too: the dashpot of a freshly loaded, fast-spinning
        // contact must not exceed the mobilised moment.
        let t = m - wr * (viscous_damping * 2.0 * (kr / inv_inertia_red).sqrt());
        let t2 = t.norm2();
        if t2 > m_max * m_max {
            t * (m_max / t2.sqrt())
        } else {
            t
        }
    } else {
        m
    };
    hist.rolling = m;
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sjkr_area_is_the_intersection_disc() {
        // The disc between two overlapping spheres: radius² Ri² − x², x = (r² + Ri² − Rj²)/2r
        // from the first centre.
        for (ri, rj) in [(2e-3, 2e-3), (1e-3, 3e-3), (5e-3, 2.5e-3)] {
            for frac in [1e-6, 1e-3, 0.05, 0.3] {
                let r: f64 = (ri + rj) * (1.0 - frac);
                let x = (r * r + ri * ri - rj * rj) / (2.0 * r);
                let disc = PI * (ri * ri - x * x);
                let area = sjkr_area(ri, rj, r, 1.0 / r);
                assert!(
                    disc > 0.0 && (area - disc).abs() <= 1e-9 * disc,
                    "{ri} {rj} {r}: {area} vs {disc}"
                );
            }
            // Apart or just touching: no disc.
            assert_eq!(sjkr_area(ri, rj, ri + rj, 1.0 / (ri + rj)), 0.0);
            assert_eq!(sjkr_area(ri, rj, 1.01 * (ri + rj), 1.0 / (1.01 * (ri + rj))), 0.0);
        }
    }

    #[test]
    fn the_fast_cube_root_is_within_two_ulp() {
        let mut x = 1e-300;
        let mut worst: f64 = 0.0;
        while x < 1e300 {
            for f in [1.0, 1.37, 2.0, 3.99, 7.5] {
                let v = x * f;
                let e = (cbrt(v) - v.cbrt()).abs() / v.cbrt();
                worst = worst.max(e);
            }
            x *= 9.7;
        }
        assert!(worst <= 2.0 * f64::EPSILON, "{worst:e}");
        assert_eq!(cbrt(0.0), 0.0);
        assert_eq!(cbrt(-8.0), -2.0);
        assert!(cbrt(f64::NAN).is_nan());
    }

    #[test]
    fn jkr_radius_inverts_overlap_everywhere() {
        let (r, e, g) = (5e-4, 1.4e7, 5.0);
        let dc = jkr_cutoff_overlap(r, e, g);
        assert!(dc < 0.0);
        for k in 0..=200 {
            let d = dc + (k as f64) * (1e-5 - dc) / 200.0;
            let a = jkr_contact_radius(d, r, e, g).unwrap();
            let back = jkr_overlap(a, r, e, g);
            assert!((back - d).abs() <= 1e-9 * dc.abs(), "δ={d} back={back}");
            // Stable branch: dδ/da > 0.
            let dda = 2.0 * a / r - 0.5 * (4.0 * PI * g / (e * a)).sqrt();
            assert!(dda > 0.0);
        }
    }

    #[test]
    fn jkr_reduces_to_hertz() {
        let (r, e) = (1e-3, 1e8);
        let f = jkr_normal_force(1e-6, r, e, 0.0);
        assert!((f - 4.0 / 3.0 * e * r.sqrt() * 1e-9).abs() < 1e-12 * f);
    }
}
