//! Soil calculations of the reference study (moisture, conditioning, density, solid fraction), with the
//! moisture basis explicit everywhere.
//!
//! Gravimetric moisture has two bases that differ by much more than rounding at field moisture:
//! - **wet basis** `ω_wet = m_water / m_wet = 1 − m_dry / m_wet` (the study's Eq. 2),
//! - **dry basis** `ω_dry = m_water / m_dry = m_wet / m_dry − 1`,
//!
//! with `ω_dry = ω_wet / (1 − ω_wet)` and `ω_wet = ω_dry / (1 + ω_dry)` (as fractions). Every function
//! here takes and returns [`Moisture`], which carries its basis, so a value can never silently change
//! meaning.
//!
//! Conditioning a sample (adding water, Eq. 3; air-drying to a target mass, Eq. 4) is derived from mass
//! balance: the dry (solid) mass is conserved, only water is added or removed. The study's printed
//! `(1 + ω)` forms are exact only when ω is on a dry basis; [`printed_eq3_water`] and
//! [`printed_eq4_target`] reproduce them so the difference can be shown.
//!
//! Masses may be in any one unit (g from a balance, or kg) as long as all masses of a call share it;
//! results come back in that unit. Densities and volumes are SI (kg/m³, m³).

use serde::{Deserialize, Serialize};

/// Particle (solid) density the reference study measured by volume displacement (Eq. 1), kg/m³.
///
/// A default for the command line only; every function takes the particle density as an argument.
pub const STUDY_PARTICLE_DENSITY_KG_PER_M3: f64 = 2500.0;

/// Density of water used to convert volumetric to gravimetric moisture, kg/m³ (4–20 °C, ±0.2 %).
pub const WATER_DENSITY_KG_PER_M3: f64 = 1000.0;

/// What a soil input was wrong about. Every variant names the offending field.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SoilError {
    /// A mass, volume or density that must be strictly positive and finite was not.
    #[error("{field} must be a positive finite number, got {value}")]
    NotPositive {
        /// Name of the argument or field.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// The oven-dry mass exceeds the wet mass (the sample cannot gain mass by drying).
    #[error("{field} ({dry}) exceeds the wet mass ({wet}): drying cannot add mass")]
    DryExceedsWet {
        /// Name of the dry-mass argument or field.
        field: &'static str,
        /// Wet mass given.
        wet: f64,
        /// Dry mass given.
        dry: f64,
    },
    /// A moisture value outside its basis' physical range.
    #[error("{field} = {value} % ({basis} basis) is outside [0, {max}) %")]
    MoistureOutOfRange {
        /// Name of the argument or field.
        field: &'static str,
        /// The value given, percent.
        value: f64,
        /// Its basis.
        basis: MoistureBasis,
        /// Exclusive upper limit for the basis, percent (`inf` for dry basis).
        max: f64,
    },
    /// A displacement measurement whose water volume is not smaller than the container volume.
    #[error("{field} ({water} m³) must be smaller than the container volume ({container} m³)")]
    NoSolidVolume {
        /// Name of the water-volume argument.
        field: &'static str,
        /// Water volume given, m³.
        water: f64,
        /// Container volume given, m³.
        container: f64,
    },
    /// A bulk density at or above the particle density (solid fraction ≥ 1).
    #[error("{field} ({bulk} kg/m³) must be below the particle density ({particle} kg/m³)")]
    DenserThanSolids {
        /// Name of the bulk-density argument.
        field: &'static str,
        /// Bulk density given, kg/m³.
        bulk: f64,
        /// Particle density given, kg/m³.
        particle: f64,
    },
}

/// Which mass a gravimetric moisture is referred to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MoistureBasis {
    /// Water per wet (total) mass: the reference study's Eq. 2.
    Wet,
    /// Water per oven-dry mass: the geotechnical "water content".
    Dry,
}

impl core::fmt::Display for MoistureBasis {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            MoistureBasis::Wet => "wet",
            MoistureBasis::Dry => "dry",
        })
    }
}

impl core::str::FromStr for MoistureBasis {
    type Err = String;

    /// Parses `wet` or `dry` (case-insensitive), as the command line and run sheets spell them.
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "wet" => Ok(MoistureBasis::Wet),
            "dry" => Ok(MoistureBasis::Dry),
            other => Err(format!("moisture basis must be \"wet\" or \"dry\", got \"{other}\"")),
        }
    }
}

/// A gravimetric moisture content in percent with its basis.
///
/// Valid ranges: wet basis `[0, 100)` % (100 % would be water without soil); dry basis `[0, ∞)` %
/// (organic soils exceed 100 %). Construct with [`Moisture::new`], which checks them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Moisture {
    /// Moisture content, percent.
    pub value_pct: f64,
    /// The mass it is referred to.
    pub basis: MoistureBasis,
}

impl Moisture {
    /// A checked moisture; `field` names the input in the error.
    pub fn checked(value_pct: f64, basis: MoistureBasis, field: &'static str) -> Result<Self, SoilError> {
        let max = match basis {
            MoistureBasis::Wet => 100.0,
            MoistureBasis::Dry => f64::INFINITY,
        };
        // `contains` is false for NaN too.
        if !value_pct.is_finite() || !(0.0..max).contains(&value_pct) {
            return Err(SoilError::MoistureOutOfRange {
                field,
                value: value_pct,
                basis,
                max,
            });
        }
        Ok(Moisture { value_pct, basis })
    }

    /// A checked moisture (the error names the field `moisture`).
    pub fn new(value_pct: f64, basis: MoistureBasis) -> Result<Self, SoilError> {
        Self::checked(value_pct, basis, "moisture")
    }

    /// A wet-basis moisture, checked.
    pub fn wet(value_pct: f64) -> Result<Self, SoilError> {
        Self::new(value_pct, MoistureBasis::Wet)
    }

    /// A dry-basis moisture, checked.
    pub fn dry(value_pct: f64) -> Result<Self, SoilError> {
        Self::new(value_pct, MoistureBasis::Dry)
    }

    /// The same moisture on the given basis: `w_dry = w_wet / (1 − w_wet)`, `w_wet = w_dry / (1 + w_dry)`.
    pub fn to_basis(self, basis: MoistureBasis) -> Moisture {
        let w = self.value_pct / 100.0;
        let value = match (self.basis, basis) {
            (MoistureBasis::Wet, MoistureBasis::Dry) => w / (1.0 - w),
            (MoistureBasis::Dry, MoistureBasis::Wet) => w / (1.0 + w),
            _ => w,
        };
        Moisture {
            value_pct: value * 100.0,
            basis,
        }
    }

    /// Wet-basis fraction (0–1).
    pub fn wet_fraction(self) -> f64 {
        self.to_basis(MoistureBasis::Wet).value_pct / 100.0
    }

    /// Dry-basis fraction (0–∞).
    pub fn dry_fraction(self) -> f64 {
        self.to_basis(MoistureBasis::Dry).value_pct / 100.0
    }
}

impl core::fmt::Display for Moisture {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{} % ({} basis)", self.value_pct, self.basis)
    }
}

fn positive(value: f64, field: &'static str) -> Result<f64, SoilError> {
    if value > 0.0 && value.is_finite() {
        Ok(value)
    } else {
        Err(SoilError::NotPositive { field, value })
    }
}

/// Moisture from the masses before and after oven-drying (105 °C, 8 h in the study), on `basis`.
///
/// Wet basis is the study's Eq. 2, `ω = (1 − m_dry / m_wet) · 100 %`; dry basis is
/// `(m_wet − m_dry) / m_dry · 100 %`. Masses exclude the container (tare it first), same unit.
pub fn moisture_from_masses(wet_mass: f64, dry_mass: f64, basis: MoistureBasis) -> Result<Moisture, SoilError> {
    let wet = positive(wet_mass, "wet_mass")?;
    let dry = positive(dry_mass, "dry_mass")?;
    if dry > wet {
        return Err(SoilError::DryExceedsWet {
            field: "dry_mass",
            wet,
            dry,
        });
    }
    let value = match basis {
        MoistureBasis::Wet => (1.0 - dry / wet) * 100.0,
        MoistureBasis::Dry => (wet - dry) / dry * 100.0,
    };
    Ok(Moisture {
        value_pct: value,
        basis,
    })
}

/// Dry (solid) mass of a sample of `mass` at `moisture`: `m (1 − ω_wet) = m / (1 + ω_dry)`.
pub fn dry_mass(mass: f64, moisture: Moisture) -> Result<f64, SoilError> {
    let m = positive(mass, "mass")?;
    let w = Moisture::checked(moisture.value_pct, moisture.basis, "moisture")?;
    Ok(m * (1.0 - w.wet_fraction()))
}

/// The result of conditioning a sample from one moisture to another (CLI-ready, serialisable).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Conditioning {
    /// Sample mass now (the study's m5).
    pub mass: f64,
    /// Moisture now.
    pub from: Moisture,
    /// Target moisture.
    pub to: Moisture,
    /// Dry (solid) mass, conserved by conditioning.
    pub dry_mass: f64,
    /// Sample mass at the target moisture (the study's m7, Eq. 4).
    pub target_mass: f64,
    /// Water to add (the study's m6, Eq. 3); negative means that much must evaporate (air-dry).
    pub water_to_add: f64,
}

/// Conditions `mass` of soil from moisture `from` to `to` by mass balance (dry mass conserved).
///
/// `from` and `to` may be on different bases. On a wet basis `m_target = m (1 − ω1) / (1 − ω2)`; on a
/// dry basis `m_target = m (1 + ω2) / (1 + ω1)`; `water = m_target − m`. The study's printed Eqs. 3
/// and 4 use the `(1 + ω)` forms: exact on a dry basis only, while its ω (Eq. 2) is wet basis. At
/// 5 → 12 % wet basis the printed Eq. 3 asks for 16 % less water than the mass balance.
pub fn condition(mass: f64, from: Moisture, to: Moisture) -> Result<Conditioning, SoilError> {
    let m = positive(mass, "mass")?;
    let from = Moisture::checked(from.value_pct, from.basis, "from")?;
    let to = Moisture::checked(to.value_pct, to.basis, "to")?;
    let solids = m * (1.0 - from.wet_fraction());
    let target = solids / (1.0 - to.wet_fraction());
    Ok(Conditioning {
        mass: m,
        from,
        to,
        dry_mass: solids,
        target_mass: target,
        water_to_add: target - m,
    })
}

/// Water to add to `mass` at `from` to reach `to` (Eq. 3 by mass balance); negative: water to remove.
pub fn water_to_add(mass: f64, from: Moisture, to: Moisture) -> Result<f64, SoilError> {
    Ok(condition(mass, from, to)?.water_to_add)
}

/// Mass at which a sample of `mass` at `from` has reached `to` (Eq. 4 by mass balance), e.g. the
/// weight to air-dry a compacted column down to.
pub fn target_mass(mass: f64, from: Moisture, to: Moisture) -> Result<f64, SoilError> {
    Ok(condition(mass, from, to)?.target_mass)
}

/// The study's Eq. 3 as printed, `m6 = m5 (ω2 − ω1) / (1 + ω1)`, with ω as fractions of the percent
/// values given. Exact only if both ω are dry basis; for comparison, not for use.
pub fn printed_eq3_water(mass: f64, w1_pct: f64, w2_pct: f64) -> f64 {
    mass * (w2_pct - w1_pct) / 100.0 / (1.0 + w1_pct / 100.0)
}

/// The study's Eq. 4 as printed, `m7 = m5 (1 + ω2) / (1 + ω1)`. Exact only on a dry basis.
pub fn printed_eq4_target(mass: f64, w1_pct: f64, w2_pct: f64) -> f64 {
    mass * (1.0 + w2_pct / 100.0) / (1.0 + w1_pct / 100.0)
}

/// Bulk densities of a core sample (CLI-ready, serialisable).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CoreDensity {
    /// Core mass as sampled (wet), kg.
    pub wet_mass_kg: f64,
    /// Core volume, m³.
    pub volume_m3: f64,
    /// Moisture of the core.
    pub moisture: Moisture,
    /// Wet (total) bulk density, kg/m³.
    pub wet_kg_per_m3: f64,
    /// Dry bulk density, kg/m³: `ρ_wet (1 − ω_wet) = ρ_wet / (1 + ω_dry)`.
    pub dry_kg_per_m3: f64,
}

/// Wet and dry bulk density of a core of `wet_mass_kg` filling `volume_m3` at `moisture`.
///
/// The study's cores are 5 cm × 5 cm cylinders (98.2 cm³) and a 100 cm³ sampler.
pub fn core_density(wet_mass_kg: f64, volume_m3: f64, moisture: Moisture) -> Result<CoreDensity, SoilError> {
    let m = positive(wet_mass_kg, "wet_mass_kg")?;
    let v = positive(volume_m3, "volume_m3")?;
    let w = Moisture::checked(moisture.value_pct, moisture.basis, "moisture")?;
    let wet = m / v;
    Ok(CoreDensity {
        wet_mass_kg: m,
        volume_m3: v,
        moisture: w,
        wet_kg_per_m3: wet,
        dry_kg_per_m3: wet * (1.0 - w.wet_fraction()),
    })
}

/// Volume of a cylindrical core, m³, from its inner diameter and height in metres.
pub fn cylinder_volume_m3(diameter_m: f64, height_m: f64) -> Result<f64, SoilError> {
    let d = positive(diameter_m, "diameter_m")?;
    let h = positive(height_m, "height_m")?;
    Ok(core::f64::consts::PI * d * d / 4.0 * h)
}

/// Solid (volume) fraction `ρ_dry / ρ_s` of soil at a dry bulk density, given the particle density
/// (2500 kg/m³ in the study: [`STUDY_PARTICLE_DENSITY_KG_PER_M3`]). Porosity is one minus this.
pub fn solid_fraction(dry_bulk_kg_per_m3: f64, particle_kg_per_m3: f64) -> Result<f64, SoilError> {
    let bulk = positive(dry_bulk_kg_per_m3, "dry_bulk_density")?;
    let particle = positive(particle_kg_per_m3, "particle_density")?;
    if bulk >= particle {
        return Err(SoilError::DenserThanSolids {
            field: "dry_bulk_density",
            bulk,
            particle,
        });
    }
    Ok(bulk / particle)
}

/// Particle density by volume displacement, the study's Eq. 1: `ρ_s = (m1 − m2) / (V1 − V2)`.
///
/// `m1` container with soil, `m2` empty container (kg); `V1` container volume, `V2` water volume
/// that filled it up over the soil (m³).
pub fn particle_density_displacement(
    container_with_soil_kg: f64,
    container_kg: f64,
    container_volume_m3: f64,
    water_volume_m3: f64,
) -> Result<f64, SoilError> {
    let m1 = positive(container_with_soil_kg, "container_with_soil_kg")?;
    let m2 = positive(container_kg, "container_kg")?;
    let v1 = positive(container_volume_m3, "container_volume_m3")?;
    let v2 = positive(water_volume_m3, "water_volume_m3")?;
    if m1 <= m2 {
        return Err(SoilError::NotPositive {
            field: "soil mass (container_with_soil_kg - container_kg)",
            value: m1 - m2,
        });
    }
    if v2 >= v1 {
        return Err(SoilError::NoSolidVolume {
            field: "water_volume_m3",
            water: v2,
            container: v1,
        });
    }
    Ok((m1 - m2) / (v1 - v2))
}

/// Gravimetric (dry-basis) moisture from a volumetric water content (e.g. a TDR reading), percent by
/// volume: `ω_dry = θ ρ_w / ρ_dry`.
pub fn gravimetric_from_volumetric(theta_pct: f64, dry_bulk_kg_per_m3: f64) -> Result<Moisture, SoilError> {
    let bulk = positive(dry_bulk_kg_per_m3, "dry_bulk_density")?;
    if !(0.0..100.0).contains(&theta_pct) {
        return Err(SoilError::MoistureOutOfRange {
            field: "volumetric_water_content",
            value: theta_pct,
            basis: MoistureBasis::Dry,
            max: 100.0,
        });
    }
    Moisture::checked(
        theta_pct * WATER_DENSITY_KG_PER_M3 / bulk,
        MoistureBasis::Dry,
        "volumetric_water_content",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * b.abs().max(1.0)
    }

    #[test]
    fn basis_conversion_round_trips() {
        // 20 % wet: 20 g water per 80 g solids = 25 % dry.
        let w = Moisture::wet(20.0).unwrap();
        assert!(close(w.to_basis(MoistureBasis::Dry).value_pct, 25.0));
        let d = Moisture::dry(25.0).unwrap();
        assert!(close(d.to_basis(MoistureBasis::Wet).value_pct, 20.0));
        assert_eq!(w.to_basis(MoistureBasis::Wet), w);
        // The field moisture of the study, 9.56 % wet = 0.0956 / 0.9044 dry.
        let f = Moisture::wet(9.56).unwrap().to_basis(MoistureBasis::Dry);
        assert!(close(f.value_pct, 9.56 / 0.9044));
    }

    #[test]
    fn moisture_from_oven_masses() {
        // Eq. 2: 100 g wet, 90.44 g dry → 9.56 % wet; 9.56 / 90.44 dry.
        let w = moisture_from_masses(100.0, 90.44, MoistureBasis::Wet).unwrap();
        assert!(close(w.value_pct, 9.56));
        let d = moisture_from_masses(100.0, 90.44, MoistureBasis::Dry).unwrap();
        assert!(close(d.value_pct, 9.56 / 90.44 * 100.0));
        assert!(close(
            moisture_from_masses(5.0, 5.0, MoistureBasis::Wet).unwrap().value_pct,
            0.0
        ));
    }

    #[test]
    fn impossible_masses_name_the_field() {
        let e = moisture_from_masses(90.0, 100.0, MoistureBasis::Wet).unwrap_err();
        assert!(matches!(e, SoilError::DryExceedsWet { field: "dry_mass", .. }));
        assert!(e.to_string().contains("dry_mass"), "{e}");
        let e = moisture_from_masses(0.0, 1.0, MoistureBasis::Wet).unwrap_err();
        assert!(e.to_string().starts_with("wet_mass"), "{e}");
        let e = moisture_from_masses(10.0, -1.0, MoistureBasis::Dry).unwrap_err();
        assert!(e.to_string().starts_with("dry_mass"), "{e}");
        let e = moisture_from_masses(f64::NAN, 1.0, MoistureBasis::Dry).unwrap_err();
        assert!(matches!(e, SoilError::NotPositive { field: "wet_mass", .. }));
        let e = condition(-5.0, Moisture::wet(5.0).unwrap(), Moisture::wet(12.0).unwrap()).unwrap_err();
        assert!(e.to_string().starts_with("mass"), "{e}");
    }

    #[test]
    fn moisture_range_is_checked_per_basis() {
        assert!(Moisture::wet(100.0).is_err());
        assert!(Moisture::wet(-0.1).is_err());
        assert!(Moisture::wet(f64::NAN).is_err());
        assert!(Moisture::wet(99.9).is_ok());
        assert!(Moisture::dry(150.0).is_ok());
        assert!(Moisture::dry(f64::INFINITY).is_err());
        // A hand-built invalid moisture is caught by the functions, naming the argument.
        let bad = Moisture {
            value_pct: 120.0,
            basis: MoistureBasis::Wet,
        };
        let e = condition(1000.0, Moisture::wet(5.0).unwrap(), bad).unwrap_err();
        assert!(matches!(e, SoilError::MoistureOutOfRange { field: "to", .. }));
        assert!(e.to_string().contains("to = 120"), "{e}");
    }

    #[test]
    fn adding_water_wet_basis_by_mass_balance() {
        // 1000 g at 5 % wet holds 950 g solids; at 12 % wet those are 88 % of 950/0.88 g.
        let c = condition(1000.0, Moisture::wet(5.0).unwrap(), Moisture::wet(12.0).unwrap()).unwrap();
        assert!(close(c.dry_mass, 950.0));
        assert!(close(c.target_mass, 1_079.545_454_545_454_5));
        assert!(close(c.water_to_add, 79.545_454_545_454_5));
        // The printed Eq. 3 with these wet-basis values: 1000 · 0.07 / 1.05 = 66.67 g, too little.
        assert!(close(printed_eq3_water(1000.0, 5.0, 12.0), 200.0 / 3.0));
        // Check: the conditioned sample really is at 12 % wet.
        let w = moisture_from_masses(c.target_mass, c.dry_mass, MoistureBasis::Wet).unwrap();
        assert!(close(w.value_pct, 12.0));
    }

    #[test]
    fn printed_equations_are_exact_on_dry_basis() {
        // 1000 g at 5 % dry: solids 1000/1.05; at 12 % dry the mass is 1.12 of that.
        let c = condition(1000.0, Moisture::dry(5.0).unwrap(), Moisture::dry(12.0).unwrap()).unwrap();
        assert!(close(c.target_mass, 1120.0 / 1.05));
        assert!(close(c.target_mass, printed_eq4_target(1000.0, 5.0, 12.0)));
        assert!(close(c.water_to_add, printed_eq3_water(1000.0, 5.0, 12.0)));
    }

    #[test]
    fn air_drying_target_mass() {
        // A 200 g column at 20 % wet (160 g solids) is at 8 % wet when it weighs 160/0.92 g.
        let m = target_mass(200.0, Moisture::wet(20.0).unwrap(), Moisture::wet(8.0).unwrap()).unwrap();
        assert!(close(m, 160.0 / 0.92));
        let water = water_to_add(200.0, Moisture::wet(20.0).unwrap(), Moisture::wet(8.0).unwrap()).unwrap();
        assert!(water < 0.0 && close(water, 160.0 / 0.92 - 200.0));
        // Mixed bases: 20 % wet = 25 % dry, so going "to 25 % dry" changes nothing.
        let c = condition(200.0, Moisture::wet(20.0).unwrap(), Moisture::dry(25.0).unwrap()).unwrap();
        assert!(c.water_to_add.abs() < 1e-9 && close(c.target_mass, 200.0));
    }

    #[test]
    fn core_bulk_density_and_solid_fraction() {
        // 1.45 g/cm³ dry in a 100 cm³ core at 9.56 % wet: 145 g solids, 145/0.9044 g wet.
        let wet_kg = 0.145 / (1.0 - 0.0956);
        let c = core_density(wet_kg, 100e-6, Moisture::wet(9.56).unwrap()).unwrap();
        assert!(close(c.dry_kg_per_m3, 1450.0));
        assert!(close(c.wet_kg_per_m3, 1450.0 / 0.9044));
        // Same via dry basis: the result does not depend on the basis of the input.
        let d = core_density(
            wet_kg,
            100e-6,
            Moisture::wet(9.56).unwrap().to_basis(MoistureBasis::Dry),
        )
        .unwrap();
        assert!(close(d.dry_kg_per_m3, 1450.0));
        // 1.49 g/cm³ over 2500 kg/m³ solids: 0.596, the study's bin solid fraction ≈ 0.60.
        assert!(close(solid_fraction(1490.0, 2500.0).unwrap(), 0.596));
        assert!(close(
            solid_fraction(1450.0, STUDY_PARTICLE_DENSITY_KG_PER_M3).unwrap(),
            0.58
        ));
        let e = solid_fraction(2600.0, 2500.0).unwrap_err();
        assert!(e.to_string().starts_with("dry_bulk_density"), "{e}");
        assert!(core_density(0.1, 0.0, Moisture::wet(1.0).unwrap())
            .unwrap_err()
            .to_string()
            .starts_with("volume_m3"));
        // 5 cm × 5 cm cylinder: π · 0.025² · 0.05 m³.
        assert!(close(
            cylinder_volume_m3(0.05, 0.05).unwrap(),
            core::f64::consts::PI * 0.025 * 0.025 * 0.05
        ));
    }

    #[test]
    fn particle_density_by_displacement() {
        // 0.25 kg of soil in a 200 cm³ container that took 100 cm³ of water: 0.25 kg / 100 cm³.
        let rho = particle_density_displacement(0.35, 0.10, 200e-6, 100e-6).unwrap();
        assert!(close(rho, 2500.0));
        assert!(particle_density_displacement(0.35, 0.10, 100e-6, 100e-6).is_err());
        assert!(particle_density_displacement(0.10, 0.35, 200e-6, 100e-6).is_err());
    }

    #[test]
    fn volumetric_to_gravimetric() {
        // θ = 14.5 % at 1450 kg/m³ dry: 145 kg water per 1450 kg solids = 10 % dry basis.
        let w = gravimetric_from_volumetric(14.5, 1450.0).unwrap();
        assert_eq!(w.basis, MoistureBasis::Dry);
        assert!(close(w.value_pct, 10.0));
        assert!(gravimetric_from_volumetric(-1.0, 1450.0).is_err());
    }

    #[test]
    fn basis_parses_and_serialises_lowercase() {
        assert_eq!("Wet".parse::<MoistureBasis>(), Ok(MoistureBasis::Wet));
        assert_eq!("dry".parse::<MoistureBasis>(), Ok(MoistureBasis::Dry));
        assert!("volumetric".parse::<MoistureBasis>().is_err());
        let j = serde_json::to_string(&Moisture::wet(9.56).unwrap()).unwrap();
        assert_eq!(j, r#"{"value_pct":9.56,"basis":"wet"}"#);
    }
}
