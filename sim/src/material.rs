//! Materials (shear modulus, Poisson ratio, density) and per-material-pair interactions
//! (restitution, static and rolling friction, JKR surface energy) and optional per-pair bond
//! parameters ([`BondParams`], [`MaterialTable::set_bond`]), as EDEM takes them.
//!
//! [`MaterialTable::pair`] returns the precomputed effective properties of a pair used in the
//! hot loop ([`PairParams`]): E*, G*, the restitution damping factor and the JKR cut-off.

use crate::bond::BondParams;
use crate::error::{check, Result, SimError};

/// √(5/6), the factor of the EDEM/LIGGGHTS restitution damping.
pub const SQRT_FIVE_OVER_SIX: f64 = 0.912_870_929_175_276_8;

/// A bulk or geometry material, EDEM style (shear modulus and Poisson ratio, SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    /// Name used in error messages and scene files.
    pub name: String,
    /// Shear modulus G (Pa), > 0.
    pub shear_modulus: f64,
    /// Poisson ratio ν, in (−1, 0.5).
    pub poisson_ratio: f64,
    /// Density ρ (kg/m³), > 0.
    pub density: f64,
}

impl Material {
    /// A material; call [`Material::validate`] (done by [`MaterialTable::add`]) before use.
    pub fn new(name: &str, shear_modulus: f64, poisson_ratio: f64, density: f64) -> Self {
        Material {
            name: name.to_string(),
            shear_modulus,
            poisson_ratio,
            density,
        }
    }

    /// A material given Young's modulus E instead of G (G = E / (2(1+ν))), for benchmarks quoted with E.
    pub fn from_young(name: &str, young_modulus: f64, poisson_ratio: f64, density: f64) -> Self {
        Material::new(
            name,
            young_modulus / (2.0 * (1.0 + poisson_ratio)),
            poisson_ratio,
            density,
        )
    }

    /// Young's modulus E = 2G(1+ν) (Pa).
    pub fn young_modulus(&self) -> f64 {
        2.0 * self.shear_modulus * (1.0 + self.poisson_ratio)
    }

    /// Rejects impossible values, naming the field.
    pub fn validate(&self) -> Result<()> {
        let f = |field: &str| {
            let s = format!("material \"{}\".{}", self.name, field);
            move || s
        };
        check(
            f("shear_modulus"),
            self.shear_modulus,
            self.shear_modulus > 0.0,
            "> 0 Pa",
        )?;
        check(
            f("poisson_ratio"),
            self.poisson_ratio,
            self.poisson_ratio > -1.0 && self.poisson_ratio < 0.5,
            "in (-1, 0.5)",
        )?;
        check(f("density"), self.density, self.density > 0.0, "> 0 kg/m^3")
    }
}

/// Interaction parameters of a pair of materials (EDEM's "interactions" table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interaction {
    /// Coefficient of restitution e, in (0, 1].
    pub restitution: f64,
    /// Coefficient of static (sliding) friction μs, ≥ 0.
    pub static_friction: f64,
    /// Coefficient of rolling friction μr (dimensionless, EDEM type A), ≥ 0.
    pub rolling_friction: f64,
    /// JKR surface energy γ (J/m²), ≥ 0; 0 gives plain Hertz–Mindlin.
    pub surface_energy: f64,
    /// LIGGGHTS `sjkr` cohesion energy density k (J/m³), ≥ 0: an attraction k·A over the contact
    /// disc area A while overlapping (EDEM's "Linear Cohesion V2" analogue); 0 = none.
    pub cohesion_energy_density: f64,
}

impl Interaction {
    /// An interaction without cohesion.
    pub fn new(restitution: f64, static_friction: f64, rolling_friction: f64) -> Self {
        Interaction {
            restitution,
            static_friction,
            rolling_friction,
            surface_energy: 0.0,
            cohesion_energy_density: 0.0,
        }
    }

    /// The same interaction with JKR surface energy γ (J/m²).
    pub fn with_surface_energy(mut self, gamma: f64) -> Self {
        self.surface_energy = gamma;
        self
    }

    /// The same interaction with LIGGGHTS `sjkr` cohesion of energy density `k` (J/m³).
    pub fn with_cohesion_energy_density(mut self, k: f64) -> Self {
        self.cohesion_energy_density = k;
        self
    }

    fn validate(&self, pair: &str) -> Result<()> {
        let f = |field: &str| {
            let s = format!("interaction {pair}.{field}");
            move || s
        };
        check(
            f("restitution"),
            self.restitution,
            self.restitution > 0.0 && self.restitution <= 1.0,
            "in (0, 1]",
        )?;
        check(
            f("static_friction"),
            self.static_friction,
            self.static_friction >= 0.0,
            ">= 0",
        )?;
        check(
            f("rolling_friction"),
            self.rolling_friction,
            self.rolling_friction >= 0.0,
            ">= 0",
        )?;
        check(
            f("surface_energy"),
            self.surface_energy,
            self.surface_energy >= 0.0,
            ">= 0 J/m^2",
        )?;
        check(
            f("cohesion_energy_density"),
            self.cohesion_energy_density,
            self.cohesion_energy_density >= 0.0 && self.cohesion_energy_density.is_finite(),
            "finite and >= 0 J/m^3",
        )
    }
}

/// Index of a material in a [`MaterialTable`].
pub type MaterialId = u16;

/// Precomputed effective properties of a material pair, used per contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairParams {
    /// Effective Young's modulus E*: 1/E* = (1−νi²)/Ei + (1−νj²)/Ej (Pa).
    pub e_eff: f64,
    /// Effective shear modulus G* as LIGGGHTS `createGeff`: 1/G* = (2−νi)/Gi + (2−νj)/Gj (Pa).
    pub g_eff: f64,
    /// Restitution damping factor −2√(5/6)·β ≥ 0 with β = ln e / √(ln²e + π²).
    pub damping: f64,
    /// Static friction μs.
    pub mu_s: f64,
    /// Rolling friction μr.
    pub mu_r: f64,
    /// JKR surface energy γ (J/m²).
    pub gamma: f64,
    /// JKR cut-off overlap for R* = 1 m (m, ≤ 0); scales as R*^(1/3). 0 without cohesion.
    pub jkr_cutoff_unit: f64,
    /// JKR c = √(4πγ/E*) of the contact-radius equation x⁴/R* − c·x = δ, x = √a (0 without cohesion).
    pub jkr_c: f64,
    /// (c/4)^(1/3): the curve's turning point x_m = (cR*/4)^(1/3) is this times R*^(1/3).
    pub jkr_xm_unit: f64,
    /// −4√(πγE*), the adhesive coefficient of the JKR force F = −4√(πγE*) a^{3/2} + 4E*a³/(3R*).
    pub jkr_f_unit: f64,
    /// `sjkr` cohesion energy density k (J/m³); 0 = none.
    pub cohesion_k: f64,
    /// √(St/Sn) = √(4G*/E*): the tangential dashpot is this times the normal one.
    pub damping_t_ratio: f64,
}

impl PairParams {
    /// JKR cut-off overlap δc (m, ≤ 0) for effective radius `r_eff`: the force is zero for δ < δc.
    #[inline]
    pub fn jkr_cutoff(&self, r_eff: f64) -> f64 {
        if self.gamma > 0.0 {
            self.jkr_cutoff_unit * cutoff_cbrt(r_eff)
        } else {
            0.0
        }
    }

    /// [`PairParams::jkr_cutoff`] from R*^(1/3) already at hand.
    #[inline]
    pub fn jkr_cutoff_from_cbrt(&self, r_eff_cbrt: f64) -> f64 {
        self.jkr_cutoff_unit * r_eff_cbrt
    }
}

/// The cube root of the cut-off, out of line: inlined, LLVM hoists it (pure arithmetic) out of
/// loops where it is loop-invariant but conditional, and then pays it for every particle of a
/// plane loop even when no pair has cohesion (measured: 5 % of a bed's step).
#[inline(never)]
pub(crate) fn cutoff_cbrt(r_eff: f64) -> f64 {
    crate::contact::cbrt(r_eff)
}

/// β = ln e / √(ln²e + π²) (≤ 0), the damping ratio of the restitution-based dashpot.
pub fn restitution_beta(e: f64) -> f64 {
    let l = e.ln();
    l / (l * l + core::f64::consts::PI * core::f64::consts::PI).sqrt()
}

/// The set of materials and their pairwise interactions.
#[derive(Debug, Clone, Default)]
pub struct MaterialTable {
    materials: Vec<Material>,
    // Row-major n×n, symmetric; None = not defined.
    interactions: Vec<Option<Interaction>>,
    pairs: Vec<Option<PairParams>>,
    bonds: Vec<Option<BondParams>>,
}

impl MaterialTable {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a validated material and returns its id.
    pub fn add(&mut self, m: Material) -> Result<MaterialId> {
        m.validate()?;
        let n = self.materials.len();
        if n >= MaterialId::MAX as usize {
            return Err(SimError::InvalidParameter {
                field: "material count".into(),
                value: n as f64,
                expected: "< 65535",
            });
        }
        self.materials.push(m);
        // Grow the square tables, keeping existing entries.
        let mut inter = vec![None; (n + 1) * (n + 1)];
        let mut pairs = vec![None; (n + 1) * (n + 1)];
        let mut bonds = vec![None; (n + 1) * (n + 1)];
        for i in 0..n {
            for j in 0..n {
                inter[i * (n + 1) + j] = self.interactions[i * n + j];
                pairs[i * (n + 1) + j] = self.pairs[i * n + j];
                bonds[i * (n + 1) + j] = self.bonds[i * n + j];
            }
        }
        self.interactions = inter;
        self.pairs = pairs;
        self.bonds = bonds;
        Ok(n as MaterialId)
    }

    /// Number of materials.
    pub fn len(&self) -> usize {
        self.materials.len()
    }

    /// True when no material is defined.
    pub fn is_empty(&self) -> bool {
        self.materials.is_empty()
    }

    /// The material with id `id`, if any.
    pub fn material(&self, id: MaterialId) -> Option<&Material> {
        self.materials.get(id as usize)
    }

    /// Id of the material named `name`.
    pub fn id_of(&self, name: &str) -> Option<MaterialId> {
        self.materials
            .iter()
            .position(|m| m.name == name)
            .map(|i| i as MaterialId)
    }

    fn check_id(&self, id: MaterialId, field: &str) -> Result<()> {
        if (id as usize) < self.materials.len() {
            Ok(())
        } else {
            Err(SimError::UnknownMaterial {
                field: field.to_string(),
                id: id as usize,
                count: self.materials.len(),
            })
        }
    }

    /// Defines (or replaces) the interaction between materials `a` and `b` (symmetric).
    pub fn set_interaction(&mut self, a: MaterialId, b: MaterialId, it: Interaction) -> Result<()> {
        self.check_id(a, "interaction.a")?;
        self.check_id(b, "interaction.b")?;
        let (ma, mb) = (&self.materials[a as usize], &self.materials[b as usize]);
        it.validate(&format!("\"{}\"-\"{}\"", ma.name, mb.name))?;
        let p = pair_params(ma, mb, &it);
        let n = self.materials.len();
        for (i, j) in [(a as usize, b as usize), (b as usize, a as usize)] {
            self.interactions[i * n + j] = Some(it);
            self.pairs[i * n + j] = Some(p);
        }
        Ok(())
    }

    /// The interaction between `a` and `b`, if defined.
    pub fn interaction(&self, a: MaterialId, b: MaterialId) -> Option<&Interaction> {
        let n = self.materials.len();
        self.interactions
            .get(a as usize * n + b as usize)
            .and_then(|x| x.as_ref())
    }

    /// Precomputed pair parameters of `a` and `b`, if the interaction is defined.
    #[inline]
    pub fn pair(&self, a: MaterialId, b: MaterialId) -> Option<&PairParams> {
        let n = self.materials.len();
        self.pairs.get(a as usize * n + b as usize).and_then(|x| x.as_ref())
    }

    /// Defines (or replaces) the bond parameters of materials `a` and `b` (symmetric): particles of
    /// these materials within the contact radius bond at the formation time (see [`crate::bond`]).
    /// The pair also needs an ordinary [`Interaction`] (the base contact acts alongside the bond).
    pub fn set_bond(&mut self, a: MaterialId, b: MaterialId, bond: BondParams) -> Result<()> {
        self.check_id(a, "bond.a")?;
        self.check_id(b, "bond.b")?;
        let (ma, mb) = (&self.materials[a as usize], &self.materials[b as usize]);
        bond.validate(&format!("\"{}\"-\"{}\"", ma.name, mb.name))?;
        let n = self.materials.len();
        for (i, j) in [(a as usize, b as usize), (b as usize, a as usize)] {
            self.bonds[i * n + j] = Some(bond);
        }
        Ok(())
    }

    /// Bond parameters of `a` and `b`, if defined.
    #[inline]
    pub fn bond(&self, a: MaterialId, b: MaterialId) -> Option<&BondParams> {
        let n = self.materials.len();
        self.bonds.get(a as usize * n + b as usize).and_then(|x| x.as_ref())
    }

    /// Errors unless the interaction of `a` and `b` is defined.
    pub fn require_pair(&self, a: MaterialId, b: MaterialId) -> Result<&PairParams> {
        self.check_id(a, "material")?;
        self.check_id(b, "material")?;
        self.pair(a, b).ok_or_else(|| SimError::MissingInteraction {
            a: self.materials[a as usize].name.clone(),
            b: self.materials[b as usize].name.clone(),
        })
    }
}

fn pair_params(a: &Material, b: &Material, it: &Interaction) -> PairParams {
    let (ea, eb) = (a.young_modulus(), b.young_modulus());
    let (na, nb) = (a.poisson_ratio, b.poisson_ratio);
    let e_eff = 1.0 / ((1.0 - na * na) / ea + (1.0 - nb * nb) / eb);
    let g_eff = 1.0 / ((2.0 - na) / a.shear_modulus + (2.0 - nb) / b.shear_modulus);
    let damping = -2.0 * SQRT_FIVE_OVER_SIX * restitution_beta(it.restitution);
    let gamma = it.surface_energy;
    let jkr_cutoff_unit = if gamma > 0.0 {
        crate::contact::jkr_cutoff_overlap(1.0, e_eff, gamma)
    } else {
        0.0
    };
    let jkr_c = crate::contact::jkr_c(e_eff, gamma);
    PairParams {
        e_eff,
        g_eff,
        damping,
        mu_s: it.static_friction,
        mu_r: it.rolling_friction,
        gamma,
        jkr_cutoff_unit,
        jkr_c,
        jkr_xm_unit: (jkr_c / 4.0).cbrt(),
        jkr_f_unit: crate::contact::jkr_f_unit(e_eff, gamma),
        cohesion_k: it.cohesion_energy_density,
        damping_t_ratio: (4.0 * g_eff / e_eff).sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn effective_moduli_identical_materials() {
        let mut t = MaterialTable::new();
        let s = t.add(Material::new("soil", 1e7, 0.3, 2500.0)).unwrap();
        t.set_interaction(s, s, Interaction::new(0.5, 0.5, 0.1)).unwrap();
        let p = t.pair(s, s).unwrap();
        let e = 2.0 * 1e7 * 1.3;
        assert!((p.e_eff - e / (2.0 * (1.0 - 0.09))).abs() < 1e-6 * p.e_eff);
        // Identical materials: G* = G / (2(2 − ν)).
        assert!((p.g_eff - 1e7 / (2.0 * 1.7)).abs() < 1e-6 * p.g_eff);
        // e = 1 gives no damping.
        t.set_interaction(s, s, Interaction::new(1.0, 0.5, 0.1)).unwrap();
        assert_eq!(t.pair(s, s).unwrap().damping, 0.0);
    }

    #[test]
    fn invalid_inputs_name_the_field() {
        let mut t = MaterialTable::new();
        let err = t.add(Material::new("clay", 1e7, 0.5, 2500.0)).unwrap_err();
        assert!(err.to_string().contains("material \"clay\".poisson_ratio"), "{err}");
        let err = t.add(Material::new("clay", -1.0, 0.3, 2500.0)).unwrap_err();
        assert!(err.to_string().contains("shear_modulus"), "{err}");
        let err = t.add(Material::new("clay", 1e7, 0.3, f64::NAN)).unwrap_err();
        assert!(err.to_string().contains("density"), "{err}");
        let s = t.add(Material::new("soil", 1e7, 0.3, 2500.0)).unwrap();
        let err = t.set_interaction(s, s, Interaction::new(0.0, 0.5, 0.1)).unwrap_err();
        assert!(err.to_string().contains("restitution"), "{err}");
        let err = t.set_interaction(s, s, Interaction::new(1.2, 0.5, 0.1)).unwrap_err();
        assert!(err.to_string().contains("restitution"), "{err}");
        let err = t.set_interaction(s, s, Interaction::new(0.5, -0.5, 0.1)).unwrap_err();
        assert!(err.to_string().contains("static_friction"), "{err}");
        let err = t.set_interaction(s, 7, Interaction::new(0.5, 0.5, 0.1)).unwrap_err();
        assert!(matches!(err, SimError::UnknownMaterial { .. }));
        let steel = t.add(Material::new("steel", 7e10, 0.3, 7800.0)).unwrap();
        let err = t.require_pair(s, steel).unwrap_err();
        assert!(err.to_string().contains("\"soil\" and \"steel\""), "{err}");
    }
}
