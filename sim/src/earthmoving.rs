//! Analytic draft-force estimates for soil-engaging tools (reference `dem-physics.md` §7): the
//! order-of-magnitude model the DEM soil bin's mean draft is cross-checked against.
//!
//! * [`mckyes_factors`]: the McKyes 2-D wedge factors Nγ, Nc, Nq, Nca, Na of §7.2, literally.
//! * [`narrow_tine`]: the Godwin–O'Dogherty integrated narrow-tine model of §7.4 (centre wedge plus
//!   side crescents through the effective width `w + d·(m − (m−1)/3)`, inertia over `w + 0.6·d`).
//! * [`wide_blade`]: Reece's universal earthmoving equation with McKyes factors (§7.1), per unit
//!   width times the tool width.
//!
//! # Conventions
//! * SI units; angles in radians. Rake angle α = tool face to horizontal, in (0, π/2].
//! * The failure angle β (failure plane to horizontal) is the one that minimises the *total* passive
//!   force on the face, static plus inertial:
//!   `P(β) = (γd²Nγ + c·d·Nc + q·d·Nq + ca·d·Nca)·w_eff(β) + ρv²·d·Na·w_inertia`.
//!   This is the convention that reproduces the table of §7.5 (see the test `reference_table_7_5`):
//!   minimising only the static part keeps β fixed as the speed rises and overestimates the inertia
//!   term at 2 m/s (≈ 100 N instead of the table's 94 N); minimising the bracket alone (without the
//!   β-dependent effective width) gives β ≈ 36° and P ≈ 249 N instead of 45–51° and 231–233 N; and
//!   the adhesion term ca·d·Nca belongs in the bracket (without it P = 411 N instead of 471 N at
//!   c = 2 kPa).
//! * Adhesion on the face is resolved separately as well (McKyes 1985; the "+ ca d w cot α" of §7.1):
//!   the adhesion force ca·w·d/sin α acts on the tool along the face, up and back, adding
//!   `ca·d·w·cot α` to the draft and `ca·d·w` upwards. The table of §7.5 includes it (it accounts for
//!   the 26 N and 65 N between P·sin(α+δ) and H at c = 2 and 5 kPa).
//! * Horizontal force H is the draft: positive opposes the direction of travel.
//!   `H = P·sin(α+δ) + ca·d·w·cot α`.
//! * Vertical force V is positive **upwards** on the tool: `V = −P·cos(α+δ) + ca·d·w`, so the
//!   reference's `V = −P cos(α+δ)` is negative (the soil pulls the tool down) for a forward-raked tool
//!   with α + δ < 90°, and positive (the soil lifts the tool) for α + δ > 90°.
//! * The narrow-tine model assumes crescent (upward) failure, i.e. a depth above the critical depth
//!   (d/w ≲ 6 for vertical tines, §7.4); below it soil flows around the tine and the model
//!   overestimates. This is documented, not enforced.
//!
//! The formulas of §7.4 (inertia width w + 0.6 d in particular) were read by the reference's author
//! from secondary text (§9 item 4): use the estimate as an order-of-magnitude cross-check
//! (the reference counts DEM drafts within ±30 % as consistent), not as a pass/fail oracle.

use std::f64::consts::FRAC_PI_2;
use std::f64::consts::PI;

use crate::error::{check, Result, SimError};

/// Standard gravity used to turn bulk density into unit weight γ = ρ·g (m/s²). The §7.5 table was
/// computed with this value.
pub const GRAVITY_M_PER_S2: f64 = 9.81;

/// Intervals of the coarse scan over β before the golden-section refinement; fine enough that the
/// bracket around the best sample holds a single minimum for the smooth P(β) of these models.
const COARSE_INTERVALS: usize = 512;

/// The soil-engaging part of the tool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tool {
    /// Width w of the tool face (m), > 0.
    pub width_m: f64,
    /// Rake angle α, tool face to horizontal (rad), in (0, π/2].
    pub rake_angle_rad: f64,
}

impl Tool {
    /// Rejects impossible values, naming the field.
    pub fn validate(&self) -> Result<()> {
        check(field("tool.width_m"), self.width_m, self.width_m > 0.0, "> 0 m")?;
        check(
            field("tool.rake_angle_rad"),
            self.rake_angle_rad,
            self.rake_angle_rad > 0.0 && self.rake_angle_rad <= FRAC_PI_2,
            "in (0, pi/2] rad",
        )
    }
}

/// Soil strength and state for the wedge models.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Soil {
    /// Bulk (wet) density ρ (kg/m³), > 0; the unit weight is γ = ρ·[`GRAVITY_M_PER_S2`].
    pub bulk_density_kg_per_m3: f64,
    /// Angle of internal friction φ (rad), in [0, π/2).
    pub internal_friction_rad: f64,
    /// Cohesion c (Pa), ≥ 0.
    pub cohesion_pa: f64,
    /// Soil–metal adhesion ca (Pa), ≥ 0.
    pub adhesion_pa: f64,
    /// Soil–metal friction angle δ (rad), in [0, π/2).
    pub soil_metal_friction_rad: f64,
    /// Surcharge q on the soil surface ahead of the tool (Pa), ≥ 0.
    pub surcharge_pa: f64,
}

impl Soil {
    /// Rejects impossible values, naming the field.
    pub fn validate(&self) -> Result<()> {
        check(
            field("soil.bulk_density_kg_per_m3"),
            self.bulk_density_kg_per_m3,
            self.bulk_density_kg_per_m3 > 0.0,
            "> 0 kg/m^3",
        )?;
        for (name, value) in [
            ("soil.internal_friction_rad", self.internal_friction_rad),
            ("soil.soil_metal_friction_rad", self.soil_metal_friction_rad),
        ] {
            check(
                field(name),
                value,
                (0.0..FRAC_PI_2).contains(&value),
                "in [0, pi/2) rad",
            )?;
        }
        for (name, value) in [
            ("soil.cohesion_pa", self.cohesion_pa),
            ("soil.adhesion_pa", self.adhesion_pa),
            ("soil.surcharge_pa", self.surcharge_pa),
        ] {
            check(field(name), value, value >= 0.0, ">= 0 Pa")?;
        }
        Ok(())
    }

    /// Unit weight γ = ρ·g (N/m³).
    pub fn unit_weight_n_per_m3(&self) -> f64 {
        self.bulk_density_kg_per_m3 * GRAVITY_M_PER_S2
    }
}

/// The McKyes wedge factors of reference §7.2 (dimensionless) for one failure angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WedgeFactors {
    /// The common denominator D = cos(α+δ) + sin(α+δ)·cot(β+φ); the wedge is admissible (a finite,
    /// positive force fails it) only where D > 0.
    pub denominator: f64,
    /// Weight factor Nγ.
    pub n_gamma: f64,
    /// Cohesion factor Nc.
    pub n_c: f64,
    /// Surcharge factor Nq.
    pub n_q: f64,
    /// Adhesion factor Nca.
    pub n_ca: f64,
    /// Inertia factor Na (McKyes 1985); the inertial force is ρ·v²·d·w·Na.
    pub n_a: f64,
}

/// The McKyes wedge factors of reference §7.2, exactly as written there, for rake angle α, failure
/// angle β, internal friction φ and soil–metal friction δ (all rad).
///
/// Not validated: outside the admissible wedge (D ≤ 0, β ∉ (0, π/2)) the factors are meaningless and
/// may be infinite or NaN; [`narrow_tine`] and [`wide_blade`] only evaluate admissible wedges.
pub fn mckyes_factors(
    rake_angle_rad: f64,
    failure_angle_rad: f64,
    internal_friction_rad: f64,
    soil_metal_friction_rad: f64,
) -> WedgeFactors {
    let (alpha, beta) = (rake_angle_rad, failure_angle_rad);
    let cot = |x: f64| 1.0 / x.tan();
    let cot_bp = cot(beta + internal_friction_rad);
    let (cot_a, cot_b) = (cot(alpha), cot(beta));
    let ad = alpha + soil_metal_friction_rad;
    let d = ad.cos() + ad.sin() * cot_bp;
    WedgeFactors {
        denominator: d,
        n_gamma: (cot_a + cot_b) / (2.0 * d),
        n_c: (1.0 + cot_b * cot_bp) / d,
        n_q: (cot_a + cot_b) / d,
        n_ca: (1.0 - cot_a * cot_bp) / d,
        n_a: (beta.tan() + cot_bp) / (d * (1.0 + beta.tan() * cot_a)),
    }
}

/// The estimated forces on the tool and the failure geometry behind them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DraftEstimate {
    /// Draft H (N), positive against the direction of travel:
    /// `(static_n + inertia_n)·sin(α+δ) + adhesion_horizontal_n`.
    pub horizontal_n: f64,
    /// Vertical force V on the tool (N), positive **upwards**:
    /// `−(static_n + inertia_n)·cos(α+δ) + ca·d·w`.
    pub vertical_n: f64,
    /// Static passive force on the face (N), not resolved: `(γd²Nγ + c·d·Nc + q·d·Nq + ca·d·Nca)·w_eff`
    /// (the "static P" column of reference §7.5).
    pub static_n: f64,
    /// Inertial passive force on the face (N), not resolved: `ρ·v²·d·Na·w_inertia` (the "inertia"
    /// column of §7.5).
    pub inertia_n: f64,
    /// Horizontal component of the adhesion force on the face, `ca·d·w·cot α` (N).
    pub adhesion_horizontal_n: f64,
    /// The failure angle β* (rad) that minimises `static_n + inertia_n`.
    pub failure_angle_rad: f64,
    /// Width multiplying the static bracket (m): `w + d·(m − (m−1)/3)` for a narrow tine, `w` for a
    /// wide blade.
    pub effective_width_m: f64,
    /// Width multiplying the inertia term (m): `w + 0.6·d` for a narrow tine, `w` for a wide blade.
    pub inertia_width_m: f64,
    /// Rupture-distance ratio m = r/d = cot α + cot β* (the failure reaches r ahead of the tool tip).
    pub rupture_ratio: f64,
}

/// Which width law the wedge is integrated over.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Geometry {
    /// 2-D wedge over the tool width (§7.1).
    WideBlade,
    /// Centre wedge plus side crescents (Godwin–O'Dogherty, §7.4).
    NarrowTine,
}

/// Godwin–O'Dogherty narrow-tine estimate (reference §7.4) at working depth `depth_m` (m) and speed
/// `speed_m_per_s` (m/s), with the failure angle minimising the total passive force (see the module
/// documentation for the conventions and the sign of the vertical force).
///
/// ```
/// use shovel_sim::earthmoving::{narrow_tine, Soil, Tool};
///
/// let tool = Tool { width_m: 0.10, rake_angle_rad: 30f64.to_radians() };
/// let soil = Soil {
///     bulk_density_kg_per_m3: 1500.0,
///     internal_friction_rad: 32f64.to_radians(),
///     cohesion_pa: 2000.0,
///     adhesion_pa: 1000.0,
///     soil_metal_friction_rad: 20f64.to_radians(),
///     surcharge_pa: 0.0,
/// };
/// let est = narrow_tine(&tool, &soil, 0.15, 1.0)?;
/// assert!((est.horizontal_n - 405.0).abs() < 8.0); // reference §7.5
/// # Ok::<(), shovel_sim::SimError>(())
/// ```
pub fn narrow_tine(tool: &Tool, soil: &Soil, depth_m: f64, speed_m_per_s: f64) -> Result<DraftEstimate> {
    estimate(tool, soil, depth_m, speed_m_per_s, Geometry::NarrowTine)
}

/// Wide-blade (2-D) estimate: Reece's universal earthmoving equation with the McKyes factors
/// (reference §7.1–7.2), per unit width times the tool width, inertia `ρ·v²·d·w·Na`, failure angle
/// minimising the total passive force. Same conventions as [`narrow_tine`].
pub fn wide_blade(tool: &Tool, soil: &Soil, depth_m: f64, speed_m_per_s: f64) -> Result<DraftEstimate> {
    estimate(tool, soil, depth_m, speed_m_per_s, Geometry::WideBlade)
}

/// Mohr–Coulomb cohesion c (Pa) of a soil whose unconfined compressive strength is `q_u_pa` and
/// whose angle of internal friction is `internal_friction_rad`: the circle from 0 to q_u touches
/// τ = c + σ·tan φ, so q_u = 2c·cos φ / (1 − sin φ). Lets a bonded DEM soil's unconfined
/// compression test stand for its cohesion in the wedge models.
pub fn cohesion_from_unconfined(q_u_pa: f64, internal_friction_rad: f64) -> f64 {
    let (s, c) = internal_friction_rad.sin_cos();
    q_u_pa * (1.0 - s) / (2.0 * c)
}

/// A validated load case: everything but the failure angle.
#[derive(Debug, Clone, Copy)]
struct Case {
    tool: Tool,
    soil: Soil,
    depth_m: f64,
    speed_m_per_s: f64,
    geometry: Geometry,
}

/// The passive forces for one failure angle.
#[derive(Debug, Clone, Copy)]
struct Passive {
    static_n: f64,
    inertia_n: f64,
    effective_width_m: f64,
    inertia_width_m: f64,
    rupture_ratio: f64,
}

impl Passive {
    fn total_n(&self) -> f64 {
        self.static_n + self.inertia_n
    }
}

impl Case {
    fn new(tool: &Tool, soil: &Soil, depth_m: f64, speed_m_per_s: f64, geometry: Geometry) -> Result<Case> {
        tool.validate()?;
        soil.validate()?;
        check(field("depth_m"), depth_m, depth_m > 0.0, "> 0 m")?;
        check(field("speed_m_per_s"), speed_m_per_s, speed_m_per_s >= 0.0, ">= 0 m/s")?;
        Ok(Case {
            tool: *tool,
            soil: *soil,
            depth_m,
            speed_m_per_s,
            geometry,
        })
    }

    /// The admissible failure angles are (0, β_max): β < π/2 and D > 0, where
    /// D = sin(α+δ+β+φ)/sin(β+φ) > 0 ⇔ α+δ+β+φ < π.
    fn max_failure_angle_rad(&self) -> f64 {
        let rest = self.tool.rake_angle_rad + self.soil.soil_metal_friction_rad + self.soil.internal_friction_rad;
        FRAC_PI_2.min(PI - rest)
    }

    fn passive(&self, beta: f64) -> Passive {
        let (t, s, d) = (&self.tool, &self.soil, self.depth_m);
        let f = mckyes_factors(
            t.rake_angle_rad,
            beta,
            s.internal_friction_rad,
            s.soil_metal_friction_rad,
        );
        let rupture_ratio = 1.0 / t.rake_angle_rad.tan() + 1.0 / beta.tan();
        let (effective_width_m, inertia_width_m) = match self.geometry {
            Geometry::WideBlade => (t.width_m, t.width_m),
            Geometry::NarrowTine => (
                t.width_m + d * (rupture_ratio - (rupture_ratio - 1.0) / 3.0),
                t.width_m + 0.6 * d,
            ),
        };
        let bracket = s.unit_weight_n_per_m3() * d * d * f.n_gamma
            + s.cohesion_pa * d * f.n_c
            + s.surcharge_pa * d * f.n_q
            + s.adhesion_pa * d * f.n_ca;
        // (γ/g)·v² = ρ·v²: the inertial term of §7.2.
        let inertia_n = s.bulk_density_kg_per_m3 * self.speed_m_per_s.powi(2) * d * f.n_a * inertia_width_m;
        Passive {
            static_n: bracket * effective_width_m,
            inertia_n,
            effective_width_m,
            inertia_width_m,
            rupture_ratio,
        }
    }

    /// The objective minimised over β: the total passive force, +∞ outside the admissible wedge so
    /// the minimiser never settles there.
    fn objective(&self, beta: f64) -> f64 {
        let d = mckyes_factors(
            self.tool.rake_angle_rad,
            beta,
            self.soil.internal_friction_rad,
            self.soil.soil_metal_friction_rad,
        )
        .denominator;
        let total = self.passive(beta).total_n();
        if d > 0.0 && total.is_finite() {
            total
        } else {
            f64::INFINITY
        }
    }
}

fn estimate(tool: &Tool, soil: &Soil, depth_m: f64, speed_m_per_s: f64, geometry: Geometry) -> Result<DraftEstimate> {
    let case = Case::new(tool, soil, depth_m, speed_m_per_s, geometry)?;
    let beta_max = case.max_failure_angle_rad();
    let no_wedge = || SimError::InvalidParameter {
        field: "earthmoving: tool.rake_angle_rad + soil.soil_metal_friction_rad + soil.internal_friction_rad".into(),
        value: tool.rake_angle_rad + soil.soil_metal_friction_rad + soil.internal_friction_rad,
        expected: "< pi rad (otherwise no failure wedge is admissible)",
    };
    // A sliver of admissible angles next to β = 0 would only give astronomically large forces.
    if beta_max.is_nan() || beta_max <= 1e-9 {
        return Err(no_wedge());
    }
    let (beta, total) = minimise(|b| case.objective(b), 0.0, beta_max);
    if !total.is_finite() {
        return Err(no_wedge());
    }
    let p = case.passive(beta);
    let alpha = tool.rake_angle_rad;
    let ad = alpha + soil.soil_metal_friction_rad;
    let adhesion_n = soil.adhesion_pa * depth_m * tool.width_m;
    let adhesion_horizontal_n = adhesion_n / alpha.tan();
    Ok(DraftEstimate {
        horizontal_n: p.total_n() * ad.sin() + adhesion_horizontal_n,
        vertical_n: -p.total_n() * ad.cos() + adhesion_n,
        static_n: p.static_n,
        inertia_n: p.inertia_n,
        adhesion_horizontal_n,
        failure_angle_rad: beta,
        effective_width_m: p.effective_width_m,
        inertia_width_m: p.inertia_width_m,
        rupture_ratio: p.rupture_ratio,
    })
}

/// Minimises `f` over the open interval (lo, hi): a coarse scan of the interior points, then a
/// golden-section search in the two intervals around the best sample. Never evaluates the end points
/// (where the wedge factors are singular). Returns (argmin, min); min is +∞ if `f` is nowhere finite.
fn minimise(f: impl Fn(f64) -> f64, lo: f64, hi: f64) -> (f64, f64) {
    let step = (hi - lo) / COARSE_INTERVALS as f64;
    let mut best = (lo + 0.5 * (hi - lo), f64::INFINITY);
    let mut best_i = COARSE_INTERVALS / 2;
    for i in 1..COARSE_INTERVALS {
        let x = lo + step * i as f64;
        let y = f(x);
        // `<` skips NaN; ties keep the first sample.
        if y < best.1 {
            best = (x, y);
            best_i = i;
        }
    }
    if !best.1.is_finite() {
        return best;
    }
    let (mut a, mut b) = (lo + step * (best_i - 1) as f64, lo + step * (best_i + 1) as f64);
    let inv_phi = (5f64.sqrt() - 1.0) / 2.0;
    let mut c = b - inv_phi * (b - a);
    let mut d = a + inv_phi * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    // 0.618^80 shrinks the 2-step bracket far below f64 resolution of β; the loop also stops there.
    for _ in 0..80 {
        if b - a <= 4.0 * f64::EPSILON * b.abs() {
            break;
        }
        if fc < fd {
            (b, d, fd) = (d, c, fc);
            c = b - inv_phi * (b - a);
            fc = f(c);
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + inv_phi * (b - a);
            fd = f(d);
        }
    }
    // Keep the scan's sample if the refinement did not beat it (non-unimodal bracket, NaN).
    for (x, y) in [(c, fc), (d, fd)] {
        if y < best.1 {
            best = (x, y);
        }
    }
    best
}

/// Field-name closure for [`check`], prefixed with the module so the user knows which model complained.
fn field(name: &str) -> impl FnOnce() -> String + '_ {
    move || format!("earthmoving: {name}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deg(x: f64) -> f64 {
        x.to_radians()
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-300)
    }

    /// The §7.5 soil: ρ = 1500 kg/m³, φ = 32°, δ = 20°, ca = c/2, no surcharge.
    fn soil_7_5(cohesion_pa: f64) -> Soil {
        Soil {
            bulk_density_kg_per_m3: 1500.0,
            internal_friction_rad: deg(32.0),
            cohesion_pa,
            adhesion_pa: 0.5 * cohesion_pa,
            soil_metal_friction_rad: deg(20.0),
            surcharge_pa: 0.0,
        }
    }

    fn shovel_7_5() -> Tool {
        Tool {
            width_m: 0.10,
            rake_angle_rad: deg(30.0),
        }
    }

    /// Closed forms derived by hand from §7.2 with cot x = cos x / sin x and the angle-sum
    /// identities: D = sin(α+β+δ+φ)/sin(β+φ), cot α + cot β = sin(α+β)/(sin α sin β),
    /// 1 + cot β cot(β+φ) = cos φ/(sin β sin(β+φ)), 1 − cot α cot(β+φ) = −cos(α+β+φ)/(sin α sin(β+φ)),
    /// tan β + cot(β+φ) = cos φ/(cos β sin(β+φ)), 1 + tan β cot α = sin(α+β)/(sin α cos β).
    #[test]
    fn factors_match_hand_derived_closed_forms() {
        let mut checked = 0;
        for a in [10.0, 30.0, 45.0, 60.0, 90.0] {
            for b in [5.0, 20.0, 40.0, 60.0, 85.0] {
                for p in [0.0, 15.0, 32.0, 45.0] {
                    for dl in [0.0, 10.0, 20.0, 30.0] {
                        let (a, b, p, dl) = (deg(a), deg(b), deg(p), deg(dl));
                        let s = (a + b + dl + p).sin();
                        if s <= 0.05 {
                            continue; // outside the admissible wedge (or too close to its edge)
                        }
                        let f = mckyes_factors(a, b, p, dl);
                        let d = s / (b + p).sin();
                        let n_gamma = (a + b).sin() * (b + p).sin() / (2.0 * a.sin() * b.sin() * s);
                        let n_c = p.cos() / (b.sin() * s);
                        let n_ca = -(a + b + p).cos() / (a.sin() * s);
                        let n_a = p.cos() * a.sin() / ((a + b).sin() * s);
                        for (got, want) in [
                            (f.denominator, d),
                            (f.n_gamma, n_gamma),
                            (f.n_c, n_c),
                            (f.n_q, 2.0 * n_gamma),
                            (f.n_ca, n_ca),
                            (f.n_a, n_a),
                        ] {
                            assert!((got - want).abs() <= 1e-11 * want.abs().max(1.0), "{got} vs {want}");
                        }
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 300, "only {checked} admissible combinations");

        // Vertical smooth face in frictionless soil (α = 90°, δ = φ = 0): D = cot β, so Nγ = 1/2,
        // Nc = 2/sin 2β, Nq = 1, Nca = tan β, Na = sec² β.
        for b in [10.0, 30.0, 45.0, 70.0] {
            let b = deg(b);
            let f = mckyes_factors(FRAC_PI_2, b, 0.0, 0.0);
            for (got, want) in [
                (f.n_gamma, 0.5),
                (f.n_c, 2.0 / (2.0 * b).sin()),
                (f.n_q, 1.0),
                (f.n_ca, b.tan()),
                (f.n_a, 1.0 / b.cos().powi(2)),
            ] {
                assert!((got - want).abs() <= 1e-12 * want.abs().max(1.0), "{got} vs {want}");
            }
        }
    }

    /// A vertical face (α = 90°) on a level surface is the classical retaining-wall problem: the
    /// minimised wedge must give Rankine's passive force for a smooth wall,
    /// P/w = ½γd²Kp + 2cd√Kp + q·d·Kp with Kp = tan²(45° + φ/2) on the plane β* = 45° − φ/2, and
    /// Coulomb's passive coefficient for a rough wall (c = q = 0),
    /// Kp = cos²φ / (cos δ [1 − √(sin(φ+δ) sin φ / cos δ)]²).
    #[test]
    fn wide_blade_reproduces_rankine_and_coulomb_passive_pressure() {
        let tool = Tool {
            width_m: 1.0,
            rake_angle_rad: FRAC_PI_2,
        };
        let (d, rho) = (0.2, 1600.0);
        let gamma = rho * GRAVITY_M_PER_S2;
        for phi_deg in [0.0, 20.0, 30.0, 40.0] {
            let phi = deg(phi_deg);
            let soil = Soil {
                bulk_density_kg_per_m3: rho,
                internal_friction_rad: phi,
                cohesion_pa: 3000.0,
                adhesion_pa: 0.0,
                soil_metal_friction_rad: 0.0,
                surcharge_pa: 500.0,
            };
            let kp = (PI / 4.0 + phi / 2.0).tan().powi(2);
            let want = 0.5 * gamma * d * d * kp + 2.0 * soil.cohesion_pa * d * kp.sqrt() + soil.surcharge_pa * d * kp;
            let est = wide_blade(&tool, &soil, d, 0.0).unwrap();
            assert!(
                close(est.static_n, want, 1e-9),
                "phi {phi_deg}: {} vs {want}",
                est.static_n
            );
            assert!(close(est.horizontal_n, want, 1e-9));
            assert!((est.failure_angle_rad - (PI / 4.0 - phi / 2.0)).abs() < 1e-6);
            assert_eq!(est.inertia_n, 0.0);
        }
        for (phi_deg, delta_deg) in [(30.0, 15.0), (35.0, 20.0), (20.0, 10.0)] {
            let (phi, delta) = (deg(phi_deg), deg(delta_deg));
            let soil = Soil {
                bulk_density_kg_per_m3: rho,
                internal_friction_rad: phi,
                cohesion_pa: 0.0,
                adhesion_pa: 0.0,
                soil_metal_friction_rad: delta,
                surcharge_pa: 0.0,
            };
            let kp = phi.cos().powi(2)
                / (delta.cos() * (1.0 - ((phi + delta).sin() * phi.sin() / delta.cos()).sqrt()).powi(2));
            let want = 0.5 * gamma * d * d * kp;
            let est = wide_blade(&tool, &soil, d, 0.0).unwrap();
            assert!(close(est.static_n, want, 1e-9), "{} vs {want}", est.static_n);
            // The resultant is inclined at δ to the face normal: H = P cos δ, and it lifts the tool.
            assert!(close(est.horizontal_n, want * delta.cos(), 1e-9));
            assert!(close(est.vertical_n, want * delta.sin(), 1e-9));
        }
    }

    /// Golden section after the coarse scan must find the same minimum as a dense brute-force grid.
    #[test]
    fn minimiser_matches_dense_grid() {
        let mut cases = Vec::new();
        for (a, p, dl, c, v) in [
            (30.0, 32.0, 20.0, 0.0, 0.5),
            (30.0, 32.0, 20.0, 5000.0, 2.0),
            (15.0, 25.0, 15.0, 1000.0, 4.0),
            (60.0, 40.0, 25.0, 8000.0, 1.0),
            (90.0, 35.0, 30.0, 2000.0, 3.0),
            (90.0, 10.0, 5.0, 20000.0, 0.0),
        ] {
            let tool = Tool {
                width_m: 0.05,
                rake_angle_rad: deg(a),
            };
            let soil = Soil {
                bulk_density_kg_per_m3: 1400.0,
                internal_friction_rad: deg(p),
                cohesion_pa: c,
                adhesion_pa: 0.4 * c,
                soil_metal_friction_rad: deg(dl),
                surcharge_pa: 300.0,
            };
            for g in [Geometry::NarrowTine, Geometry::WideBlade] {
                cases.push(Case::new(&tool, &soil, 0.12, v, g).unwrap());
            }
        }
        for case in cases {
            let hi = case.max_failure_angle_rad();
            let (beta, min) = minimise(|b| case.objective(b), 0.0, hi);
            let n = 200_000;
            let (grid_beta, grid_min) = (1..n)
                .map(|i| hi * i as f64 / n as f64)
                .map(|b| (b, case.objective(b)))
                .fold((0.0, f64::INFINITY), |acc, x| if x.1 < acc.1 { x } else { acc });
            assert!(min <= grid_min * (1.0 + 1e-12), "{case:?}: {min} > grid {grid_min}");
            assert!(
                min >= grid_min * (1.0 - 1e-6),
                "{case:?}: {min} far below grid {grid_min}"
            );
            assert!(
                (beta - grid_beta).abs() < 1e-3,
                "{case:?}: beta {beta} vs grid {grid_beta}"
            );
        }
    }

    #[test]
    fn draft_rises_with_depth_speed_and_cohesion() {
        let tool = shovel_7_5();
        let base = soil_7_5(2000.0);
        let h = |soil: &Soil, d: f64, v: f64| narrow_tine(&tool, soil, d, v).unwrap().horizontal_n;
        let series = |values: Vec<f64>| {
            assert!(values.windows(2).all(|w| w[1] > w[0]), "not increasing: {values:?}");
        };
        series((1..=12).map(|i| h(&base, 0.025 * i as f64, 1.0)).collect());
        series((0..=12).map(|i| h(&base, 0.15, 0.25 * i as f64)).collect());
        series((0..=10).map(|i| h(&soil_7_5(1000.0 * i as f64), 0.15, 1.0)).collect());
        // Wide blade: per-width force grows with depth too.
        let wide = |d: f64| wide_blade(&tool, &base, d, 1.0).unwrap().horizontal_n;
        series((1..=12).map(|i| wide(0.025 * i as f64)).collect());
    }

    /// The forward-raked shovel (α + δ = 50°) is pulled down by cohesionless soil; a vertical rough
    /// tine (α + δ > 90°) is lifted.
    #[test]
    fn vertical_force_sign() {
        let down = narrow_tine(&shovel_7_5(), &soil_7_5(0.0), 0.15, 1.0).unwrap();
        assert!(down.vertical_n < 0.0);
        let vertical = Tool {
            width_m: 0.10,
            rake_angle_rad: FRAC_PI_2,
        };
        let up = narrow_tine(&vertical, &soil_7_5(0.0), 0.15, 1.0).unwrap();
        assert!(up.vertical_n > 0.0);
    }

    /// Reference §7.5: every entry of the illustrative table (shovel w = 0.10 m, d = 0.15 m, α = 30°,
    /// φ = 32°, δ = 20°, ρ = 1500 kg/m³, ca = c/2). The table is an independent computation by the
    /// reference's author with §7.2 + §7.4 (β minimised); it is not the study's data and not our
    /// output. Its values are rounded to the printed digit, so the tolerance is 2 % beyond the rounding
    /// interval: |got − table| ≤ 2 %·table + half a unit of the last printed digit. (One entry needs the
    /// rounding allowance: the inertia at c = 0, 1 m/s is 24.50 N against the printed 25, 2.02 %.)
    /// Where the table gives a range over the three speeds ("51–45"), the first end belongs to
    /// 0.5 m/s and the second to 2 m/s, and 1 m/s must lie between them.
    #[test]
    fn reference_table_7_5() {
        struct Row {
            c_kpa: f64,
            beta_deg: (f64, f64),
            width_m: (f64, f64),
            static_n: (f64, f64),
            inertia_n: [f64; 3],
            h_n: [f64; 3],
        }
        let rows = [
            Row {
                c_kpa: 0.0,
                beta_deg: (51.0, 45.0),
                width_m: (0.41, 0.42),
                static_n: (231.0, 233.0),
                inertia_n: [6.0, 25.0, 94.0],
                h_n: [182.0, 196.0, 251.0],
            },
            Row {
                c_kpa: 2.0,
                beta_deg: (46.0, 44.0),
                width_m: (0.42, 0.43),
                static_n: (471.0, 471.0),
                inertia_n: [6.0, 24.0, 94.0],
                h_n: [391.0, 405.0, 458.0],
            },
            Row {
                c_kpa: 5.0,
                beta_deg: (45.0, 44.0),
                width_m: (0.43, 0.43),
                static_n: (826.0, 826.0),
                inertia_n: [6.0, 23.0, 93.0],
                h_n: [702.0, 716.0, 770.0],
            },
        ];
        // `half_unit`: half of the table's last printed digit for that column.
        let ok = |got: f64, want: f64, half_unit: f64| (got - want).abs() <= 0.02 * want.abs() + half_unit;
        let within = |got: f64, ends: (f64, f64), half_unit: f64| {
            let (lo, hi) = (ends.0.min(ends.1), ends.0.max(ends.1));
            got >= lo - 0.02 * lo - half_unit && got <= hi + 0.02 * hi + half_unit
        };
        for row in &rows {
            let soil = soil_7_5(1000.0 * row.c_kpa);
            let est: Vec<DraftEstimate> = [0.5, 1.0, 2.0]
                .iter()
                .map(|&v| narrow_tine(&shovel_7_5(), &soil, 0.15, v).unwrap())
                .collect();
            let c = row.c_kpa;
            for (v, e) in [0.5, 1.0, 2.0].iter().zip(&est) {
                // Shown with --nocapture, for the comparison against the printed table.
                eprintln!(
                    "c = {c} kPa, v = {v} m/s: beta* = {:.2} deg, w_eff = {:.4} m, P = {:.1} N, inertia = {:.2} N, H = {:.1} N",
                    e.failure_angle_rad.to_degrees(),
                    e.effective_width_m,
                    e.static_n,
                    e.inertia_n,
                    e.horizontal_n
                );
            }
            let beta: Vec<f64> = est.iter().map(|e| e.failure_angle_rad.to_degrees()).collect();
            let ends = |col: (f64, f64), got: [f64; 3], half_unit: f64, name: &str| {
                assert!(
                    ok(got[0], col.0, half_unit),
                    "c = {c} kPa, 0.5 m/s, {name}: {} vs {}",
                    got[0],
                    col.0
                );
                assert!(
                    ok(got[2], col.1, half_unit),
                    "c = {c} kPa, 2 m/s, {name}: {} vs {}",
                    got[2],
                    col.1
                );
                assert!(
                    within(got[1], col, half_unit),
                    "c = {c} kPa, 1 m/s, {name}: {} vs {col:?}",
                    got[1]
                );
            };
            ends(row.beta_deg, [beta[0], beta[1], beta[2]], 0.5, "beta*");
            ends(
                row.width_m,
                [0, 1, 2].map(|i| est[i].effective_width_m),
                0.005,
                "effective width",
            );
            ends(row.static_n, [0, 1, 2].map(|i| est[i].static_n), 0.5, "static P");
            for ((e, &inertia), &h) in est.iter().zip(&row.inertia_n).zip(&row.h_n) {
                assert!(ok(e.inertia_n, inertia, 0.5), "c = {c}: inertia {e:?} vs {inertia}");
                assert!(ok(e.horizontal_n, h, 0.5), "c = {c}: H {e:?} vs {h}");
            }
        }
    }

    #[test]
    fn invalid_inputs_are_errors_naming_the_field() {
        let tool = shovel_7_5();
        let soil = soil_7_5(1000.0);
        let field_of = |r: Result<DraftEstimate>| match r {
            Err(SimError::InvalidParameter { field, .. }) => field,
            other => panic!("expected InvalidParameter, got {other:?}"),
        };
        let bad_tools = [
            (Tool { width_m: 0.0, ..tool }, "tool.width_m"),
            (
                Tool {
                    width_m: f64::NAN,
                    ..tool
                },
                "tool.width_m",
            ),
            (
                Tool {
                    rake_angle_rad: 0.0,
                    ..tool
                },
                "tool.rake_angle_rad",
            ),
            (
                Tool {
                    rake_angle_rad: 2.0,
                    ..tool
                },
                "tool.rake_angle_rad",
            ),
        ];
        for (t, name) in bad_tools {
            assert!(field_of(narrow_tine(&t, &soil, 0.15, 1.0)).contains(name));
            assert!(field_of(wide_blade(&t, &soil, 0.15, 1.0)).contains(name));
        }
        let bad_soils = [
            (
                Soil {
                    bulk_density_kg_per_m3: -1.0,
                    ..soil
                },
                "bulk_density",
            ),
            (
                Soil {
                    internal_friction_rad: FRAC_PI_2,
                    ..soil
                },
                "internal_friction",
            ),
            (
                Soil {
                    soil_metal_friction_rad: -0.1,
                    ..soil
                },
                "soil_metal_friction",
            ),
            (
                Soil {
                    cohesion_pa: -1.0,
                    ..soil
                },
                "cohesion",
            ),
            (
                Soil {
                    adhesion_pa: f64::INFINITY,
                    ..soil
                },
                "adhesion",
            ),
            (
                Soil {
                    surcharge_pa: f64::NAN,
                    ..soil
                },
                "surcharge",
            ),
        ];
        for (s, name) in bad_soils {
            assert!(field_of(narrow_tine(&tool, &s, 0.15, 1.0)).contains(name));
        }
        assert!(field_of(narrow_tine(&tool, &soil, 0.0, 1.0)).contains("depth_m"));
        assert!(field_of(narrow_tine(&tool, &soil, 0.15, -1.0)).contains("speed"));
        assert!(field_of(narrow_tine(&tool, &soil, 0.15, f64::INFINITY)).contains("speed"));
        // α + δ + φ ≥ π: no wedge can fail.
        let rough = Soil {
            internal_friction_rad: deg(45.0),
            soil_metal_friction_rad: deg(45.0),
            ..soil
        };
        let vertical = Tool {
            rake_angle_rad: FRAC_PI_2,
            ..tool
        };
        assert!(field_of(narrow_tine(&vertical, &rough, 0.15, 1.0)).contains("rake_angle_rad +"));
    }

    #[test]
    fn the_unconfined_circle_touches_the_failure_line_at_the_cohesion_given() {
        for (q_u, phi_deg) in [(117e3, 33.0), (20e3, 0.0), (5e3, 40.0)] {
            let phi = f64::to_radians(phi_deg);
            let c = cohesion_from_unconfined(q_u, phi);
            // Distance from the circle's centre (q_u/2, 0) to τ = c + σ tan φ equals its radius.
            let distance = (c + 0.5 * q_u * phi.tan()) * phi.cos();
            assert!(
                (distance - 0.5 * q_u).abs() < 1e-9 * q_u,
                "{q_u} Pa, {phi_deg}°: c = {c}"
            );
        }
    }
}
