//! Unconfined compression (UCF) of a bonded soil column, the study's second virtual test (issue 4,
//! "Virtual tests"; `paper-facts.md`, "Unconfined compression").
//!
//! The lab test: soil compacted at 660 N in a split, lubricated mould (a core of 5 cm diameter and
//! 5 cm height), the press retracted at once, the core dried (in DEM: bonds formed), taken out of the
//! mould and crushed between platens at 0.5 mm/s; the force at the collapse is the UCF. The study's
//! "50 × 50 mm" is read as **diameter × height** (the text: "5 cm in diameter, 5 cm in height").
//!
//! [`run_ucs`] does the same in the DEM, in one simulation (so the contact history — the friction
//! that locks a compacted fabric — survives every stage):
//!
//! 1. **Fill**: a steel bottom platen (plane z = 0) and a mould (inside of a vertical cylinder,
//!    lubricated: its own soil–mould friction [`UcsTest::mould_friction`]); the amount of soil that
//!    makes a column of [`UcsTest::height`] at [`UcsTest::solid_fraction`] is inserted by random
//!    sequential insertion in [`UcsTest::fill_layers`] layers with settling, then settled for
//!    [`UcsTest::settle_time`].
//! 2. **Compaction**: a steel top platen moves down at [`UcsTest::compaction_speed`] until the force
//!    on it (mean over the last [`COMPACTION_WINDOW`] steps) reaches [`UcsTest::compaction_load`].
//! 3. **Release** ([`CompactionEnd::Release`], the default, as the lab: "immediately retracted"): the
//!    platen backs off at the compaction speed until the column no longer touches it, then clears
//!    it. Or [`CompactionEnd::Hold`]: held until the bonds have formed, then backed off — the bonds
//!    then lock in the Hertz pre-stress of the compaction, and the column bursts when the mould is
//!    removed (measured on the quick column), so it is an option only.
//! 4. **Bonds** form [`UcsTest::bond_formation_delay`] after the end of the planned compaction and
//!    release budget (the engine forms bonds at a fixed time, set before the run: the schedule
//!    reserves [`UcsTest::compaction_max_strain`] × height of platen travel for each).
//! 5. **Mould removed** ([`Simulation::set_wall_enabled`]); the free column settles for
//!    [`UcsTest::mould_removal_settle`].
//! 6. **Compression**: the top platen is brought fast to just above the column and moves down at
//!    [`UcsTest::compression_speed`]. The forces on both platens are averaged over every
//!    [`UcsTest::record_interval`] and recorded with the displacement, bond counts, kinetic energy
//!    and work, until the [`StopCriterion`] ends the test.
//!
//! Why release before bonding: Hertz contacts are elastic, so a DEM column compacted at the
//! study's 336 kPa stores its compaction as contact overlaps (the quick column springs back by about
//! 9 % of its height when released). Bonds formed after the release hold the relaxed, compacted
//! fabric; bonds formed under load hold a pre-stress that exceeds their strength when unconfined.
//!
//! **UCF** is the peak of the recorded (interval-averaged) top-platen force. Displacements are
//! measured from the first recorded contact (top force above [`CONTACT_FRACTION`] × the compaction
//! load); strain is displacement over the free column height (highest particle top before the
//! approach). The **stiffness** is the least-squares slope of force against displacement over the
//! rising branch between [`STIFFNESS_WINDOW`] of the peak (above the seating of the rough top, below
//! the onset of bond breakage).
//!
//! **Quasi-static check** ([`QuasiStatic`]): the simulation crushes much faster than the lab (the lab's
//! 0.5 mm/s would need hundreds of millions of steps), which is only admissible while inertia does not
//! matter. Reported at the peak, each with its threshold:
//! * kinetic energy of the particles over the work done by the top platen, ≤ [`MAX_KINETIC_TO_WORK`];
//! * inertial number I = ε̇·d·√(ρp/p) (ε̇ = v/H, d the mean diameter, p = σ/3 the mean stress of
//!   the unconfined column), ≤ [`MAX_INERTIAL_NUMBER`] (the quasi-static regime of GDR MiDi 2004);
//! * platen speed over the column's wave speed c = √(E/ρb) (E = stiffness·H/A, ρb = φρp), and the
//!   number of wave transits up to the peak, εpeak·c/v, ≥ [`MIN_WAVE_TRANSITS`] (a stress wave
//!   crossing the column that often equalises its ends to within a few per cent);
//! * the force balance of the two platens, |F_top + weight − F_bottom| / F_top ≤ [`MAX_FORCE_IMBALANCE`].
//!
//! A failed criterion adds a warning to [`UcsResult::warnings`]. [`quasi_static_check`] crushes the
//! same bonded specimen at two speeds and compares the UCF: they must agree within
//! [`QUASI_STATIC_UCF_TOLERANCE`].

use std::fmt;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::bond::{BondContactRadius, BondDiskRadius, BondParams};
use crate::error::{check, SimError};
use crate::generate::{self, Fill, RadiusDistribution, Region};
use crate::geometry::{CylinderSide, Plane, Wall};
use crate::material::{Interaction, Material, MaterialId, MaterialTable};
use crate::particles::ParticleSpec;
use crate::sim::{SimOptions, Simulation, TimeStep};
use crate::vec3::Vec3;
use core::f64::consts::PI;

/// Largest kinetic energy over platen work at the peak for a quasi-static test (a few per cent: the
/// kinetic energy includes the rattling of grains freed by bonds broken before the peak).
pub const MAX_KINETIC_TO_WORK: f64 = 0.05;
/// Largest inertial number at the peak for a quasi-static test (GDR MiDi 2004: I < 10⁻³).
pub const MAX_INERTIAL_NUMBER: f64 = 1e-3;
/// Fewest stress-wave transits of the column up to the peak for a quasi-static test.
pub const MIN_WAVE_TRANSITS: f64 = 20.0;
/// Largest relative imbalance of the platen forces at the peak for a quasi-static test.
pub const MAX_FORCE_IMBALANCE: f64 = 0.05;
/// Largest relative UCF difference between two speeds for [`quasi_static_check`] to pass.
pub const QUASI_STATIC_UCF_TOLERANCE: f64 = 0.05;
/// Steps over which the compaction force is averaged before comparing it with the load.
pub const COMPACTION_WINDOW: usize = 20;
/// First contact of the top platen: recorded force above this fraction of the compaction load.
pub const CONTACT_FRACTION: f64 = 2e-3;
/// Fractions of the peak force bounding the stiffness fit on the rising branch.
pub const STIFFNESS_WINDOW: (f64, f64) = (0.1, 0.5);
/// Gap (in mean particle radii) left between the column and the top platen after the approach.
const APPROACH_GAP: f64 = 0.02;
/// Speed of the approach through empty space (m/s): fast, it touches nothing.
const APPROACH_SPEED: f64 = 0.5;
/// A fill whose rms particle speed is above this (m/s) when the compaction starts gets a warning.
pub const SETTLED_SPEED: f64 = 0.01;

/// Elastic constants of a material (EDEM inputs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UcsMaterial {
    /// Shear modulus G (Pa), > 0.
    pub shear_modulus: f64,
    /// Poisson's ratio ν, in (−1, 0.5).
    pub poisson_ratio: f64,
    /// Density (kg/m³), > 0.
    pub density: f64,
}

impl UcsMaterial {
    pub(crate) fn to_material(self, name: &str) -> Material {
        Material::new(name, self.shear_modulus, self.poisson_ratio, self.density)
    }
}

/// Contact parameters of a material pair (Hertz–Mindlin with JKR).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UcsInteraction {
    /// Coefficient of restitution, in (0, 1].
    pub restitution: f64,
    /// Static friction coefficient, ≥ 0.
    pub static_friction: f64,
    /// Rolling friction coefficient (EDEM type A), ≥ 0.
    pub rolling_friction: f64,
    /// JKR surface energy γ (J/m²), ≥ 0.
    #[serde(default)]
    pub surface_energy: f64,
}

impl UcsInteraction {
    pub(crate) fn to_interaction(self) -> Interaction {
        Interaction::new(self.restitution, self.static_friction, self.rolling_friction)
            .with_surface_energy(self.surface_energy)
    }
}

/// The bonding model's five calibration factors (the study's Z1–Z5) and the formation reach.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UcsBond {
    /// Normal stiffness per unit area Sn (N/m³), > 0.
    pub normal_stiffness: f64,
    /// Shear (tangential) stiffness per unit area St (N/m³), > 0.
    pub shear_stiffness: f64,
    /// Critical normal stress σc (Pa), > 0.
    pub critical_normal_stress: f64,
    /// Critical shear stress τc (Pa), > 0.
    pub critical_shear_stress: f64,
    /// Bonded disk radius RB (m, EDEM legacy absolute radius), > 0.
    pub disk_radius: f64,
    /// Contact radius over the particle radius, ≥ 1: pairs whose centres are within the sum of the
    /// contact radii bond (default 1.05: touching pairs and those a hair apart after the release).
    #[serde(default = "default_contact_radius_scale")]
    pub contact_radius_scale: f64,
}

impl UcsBond {
    /// Sets the field `name` — as a bond calibration's factors and moisture model name them — to
    /// `value`.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), String> {
        let field = match name {
            "normal_stiffness" => &mut self.normal_stiffness,
            "shear_stiffness" => &mut self.shear_stiffness,
            "critical_normal_stress" => &mut self.critical_normal_stress,
            "critical_shear_stress" => &mut self.critical_shear_stress,
            "disk_radius" => &mut self.disk_radius,
            "contact_radius_scale" => &mut self.contact_radius_scale,
            other => {
                return Err(format!(
                    "bond parameter {other}: expected normal_stiffness, shear_stiffness, critical_normal_stress, \
                     critical_shear_stress, disk_radius or contact_radius_scale"
                ))
            }
        };
        *field = value;
        Ok(())
    }

    /// The same bonded material made of particles `ratio` times larger: the disk radius grows with
    /// the particles and the stiffness per area shrinks by the same factor, so the assembly keeps
    /// its modulus (a parallel bond's k̄ = Ē / (R_A + R_B), Potyondy & Cundall 2004); the critical
    /// stresses, which set its strength, are kept.
    pub fn scaled(&self, ratio: f64) -> UcsBond {
        UcsBond {
            normal_stiffness: self.normal_stiffness / ratio,
            shear_stiffness: self.shear_stiffness / ratio,
            disk_radius: self.disk_radius * ratio,
            ..*self
        }
    }

    /// The engine's bond parameters, forming at `formation` (s).
    pub(crate) fn params(&self, formation: f64) -> BondParams {
        BondParams::new(
            self.normal_stiffness,
            self.shear_stiffness,
            self.critical_normal_stress,
            self.critical_shear_stress,
        )
        .with_disk_radius(BondDiskRadius::Absolute(self.disk_radius))
        .with_contact_radius(BondContactRadius::Scale(self.contact_radius_scale))
        .with_formation_time(formation)
    }
}

fn default_contact_radius_scale() -> f64 {
    1.05
}

/// What the top platen does once the compaction load is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CompactionEnd {
    /// Withdrawn at once, the column relaxes before the bonds form (the lab: "immediately retracted
    /// to completely release the pressure").
    Release,
    /// Stopped and held in place until the bonds have formed, then withdrawn.
    Hold,
}

/// When the compression ends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StopCriterion {
    /// Axial strain (from first contact) at which the test ends in any case, in (0, 1) (default 0.1).
    pub max_strain: f64,
    /// The test ends once the force has fallen below this fraction of the peak ... (default 0.7).
    pub post_peak_fraction: f64,
    /// ... at least this much strain after the peak (default 0.01), so a seating spike of a single
    /// protruding grain does not end the test.
    pub post_peak_strain: f64,
}

impl Default for StopCriterion {
    fn default() -> Self {
        StopCriterion {
            max_strain: 0.1,
            post_peak_fraction: 0.7,
            post_peak_strain: 0.01,
        }
    }
}

/// An unconfined compression test. All values SI; the defaults ([`Default`] = [`UcsTest::study`])
/// are the study's geometry and loads, with placeholder material and bond values (the study's Table
/// 3 and its calibrated bond parameters are unknown; `paper-facts.md`).
///
/// In TOML every field may be left out (its default is used); unknown fields are errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UcsTest {
    /// Column (mould inner) diameter (m); default 0.05 (the study's "50 × 50 mm" as diameter × height).
    pub diameter: f64,
    /// Target column height after compaction (m); default 0.05. The amount of soil is
    /// `solid_fraction` × the column volume; the height reached is measured and reported.
    pub height: f64,
    /// Mean sphere radius (m); default 0.002 (the study's 2 mm spheres).
    pub particle_radius: f64,
    /// Relative half-width of a uniform radius spread, in [0, 0.5); default 0 (monodisperse).
    pub radius_spread: f64,
    /// Solid fraction of the compacted column that sets the amount of soil, in (0, 0.74); default
    /// 0.59 (the study's bulk density 1.45–1.49 g/cm³ over its particle density 2500 kg/m³).
    pub solid_fraction: f64,
    /// Soil particle material; default G = 5e7 Pa (a typical DEM soil value, reference §4.2),
    /// ν = 0.3, ρ = 2500 kg/m³ (the study's particle density).
    pub soil: UcsMaterial,
    /// Platen (steel) material; default G = 7.9e10 Pa, ν = 0.3, ρ = 7800 kg/m³.
    pub steel: UcsMaterial,
    /// Soil–soil contact; default e = 0.5, μs = 0.5, μr = 0.1, γ = 0.5 J/m² (placeholders within
    /// the ranges of reference §4.2).
    pub soil_soil: UcsInteraction,
    /// Soil–steel (platens) contact; default e = 0.5, μs = 0.5, μr = 0.05, γ = 0.
    pub soil_steel: UcsInteraction,
    /// Soil–mould static friction (the lab lubricated the mould), ≥ 0; default 0.1. The mould is
    /// otherwise steel with the soil–steel restitution and rolling friction and no cohesion.
    pub mould_friction: f64,
    /// Bond parameters; `None` for an unbonded column. Default Sn = St = 1e10 N/m³,
    /// σc = τc = 1e6 Pa, RB = 1 mm, contact radius 1.05 R (placeholders within reference §4.2).
    pub bond: Option<UcsBond>,
    /// Time from the end of compaction to bond formation (s), > 0; default 0.02.
    pub bond_formation_delay: f64,
    /// Compaction load (N), > 0; default 660 (the study).
    pub compaction_load: f64,
    /// Top platen speed during compaction (m/s), > 0; default 0.05.
    pub compaction_speed: f64,
    /// Compaction travel budget as a strain of `height`, in (0, 0.5]; default 0.3. The platen must
    /// reach the load within this travel (at `compaction_speed`) after touching the fill; the bond
    /// formation time is planned after it, so a slack budget costs simulated time.
    pub compaction_max_strain: f64,
    /// What the top platen does at the compaction load; default [`CompactionEnd::Release`].
    pub compaction_end: CompactionEnd,
    /// Solid fraction of the random insertion, in (0, 0.35]; default 0.3 (RSA jams near 0.38).
    pub fill_solid_fraction: f64,
    /// Layers of the fill, ≥ 1; default 3.
    pub fill_layers: usize,
    /// Settling after each layer (s), ≥ 0; default 0.05.
    pub layer_settle_time: f64,
    /// Settling after the fill, before the compaction (s), ≥ 0; default 0.1. A warning is given when
    /// the rms particle speed √(2 KE / M) is then above [`SETTLED_SPEED`].
    pub settle_time: f64,
    /// Settling of the free column after the mould is removed (s), ≥ 0; default 0.01.
    pub mould_removal_settle: f64,
    /// Top platen speed during compression (m/s), > 0; default 0.02 (the lab's 0.5 mm/s would take
    /// 40× more steps; see the quasi-static check).
    pub compression_speed: f64,
    /// Interval of the recorded force–displacement samples (s), > 0; default 1e-4.
    pub record_interval: f64,
    /// When the compression ends.
    pub stop: StopCriterion,
    /// Time step as a fraction of the Rayleigh time, in (0, 1]; default 0.2 (EDEM's auto step). With
    /// bonds the step is at most the bond period / 20 (reference §3.5).
    pub rayleigh_fraction: f64,
    /// Worker threads (0 = all cores, single-threaded below a few thousand particles); results do
    /// not depend on it.
    pub threads: usize,
    /// Seed of the particle generator.
    pub seed: u64,
}

impl Default for UcsTest {
    fn default() -> Self {
        UcsTest::study()
    }
}

impl UcsTest {
    /// The study's test: a 50 mm × 50 mm (diameter × height) column of 2 mm spheres compacted at 660 N,
    /// crushed at 20 mm/s (about 1800 particles).
    pub fn study() -> Self {
        UcsTest {
            diameter: 0.05,
            height: 0.05,
            particle_radius: 2e-3,
            radius_spread: 0.0,
            solid_fraction: 0.59,
            soil: UcsMaterial {
                shear_modulus: 5e7,
                poisson_ratio: 0.3,
                density: 2500.0,
            },
            steel: UcsMaterial {
                shear_modulus: 7.9e10,
                poisson_ratio: 0.3,
                density: 7800.0,
            },
            soil_soil: UcsInteraction {
                restitution: 0.5,
                static_friction: 0.5,
                rolling_friction: 0.1,
                surface_energy: 0.5,
            },
            soil_steel: UcsInteraction {
                restitution: 0.5,
                static_friction: 0.5,
                rolling_friction: 0.05,
                surface_energy: 0.0,
            },
            mould_friction: 0.1,
            bond: Some(UcsBond {
                normal_stiffness: 1e10,
                shear_stiffness: 1e10,
                critical_normal_stress: 1e6,
                critical_shear_stress: 1e6,
                disk_radius: 1e-3,
                contact_radius_scale: default_contact_radius_scale(),
            }),
            bond_formation_delay: 0.02,
            compaction_load: 660.0,
            compaction_speed: 0.05,
            compaction_end: CompactionEnd::Release,
            compaction_max_strain: 0.3,
            fill_solid_fraction: 0.3,
            fill_layers: 3,
            layer_settle_time: 0.05,
            settle_time: 0.1,
            mould_removal_settle: 0.01,
            compression_speed: 0.02,
            record_interval: 1e-4,
            stop: StopCriterion::default(),
            rayleigh_fraction: 0.2,
            threads: 0,
            seed: 1,
        }
    }

    /// A small column for tests: 20 mm × 20 mm of 1.5 mm spheres (about 240), the study's compaction
    /// pressure (660 N × (20/50)²), no JKR cohesion, one thread; about ten seconds in a debug build.
    /// Its solid fraction is 0.53: a mould only 6.7 particle diameters wide packs looser (wall
    /// effect), and 0.59 would overshoot the height by about 12 %.
    pub fn quick() -> Self {
        let s = UcsTest::study();
        UcsTest {
            diameter: 0.02,
            height: 0.02,
            particle_radius: 1.5e-3,
            solid_fraction: 0.53,
            radius_spread: 0.1,
            compaction_load: 660.0 * 0.16,
            soil_soil: UcsInteraction {
                surface_energy: 0.0,
                ..s.soil_soil
            },
            bond: s.bond.map(|b| UcsBond {
                disk_radius: 0.75e-3,
                ..b
            }),
            fill_layers: 2,
            layer_settle_time: 0.03,
            settle_time: 0.06,
            compaction_speed: 0.1,
            bond_formation_delay: 0.01,
            mould_removal_settle: 0.005,
            threads: 1,
            ..s
        }
    }

    /// Rejects impossible values; the error names the field (`ucs.<field>`).
    pub fn validate(&self) -> Result<(), SimError> {
        let f = |name: &str| {
            let s = format!("ucs.{name}");
            move || s
        };
        let pos = [
            ("diameter", self.diameter, "> 0 m"),
            ("height", self.height, "> 0 m"),
            ("particle_radius", self.particle_radius, "> 0 m"),
            ("bond_formation_delay", self.bond_formation_delay, "> 0 s"),
            ("compaction_load", self.compaction_load, "> 0 N"),
            ("compaction_speed", self.compaction_speed, "> 0 m/s"),
            ("compression_speed", self.compression_speed, "> 0 m/s"),
            ("record_interval", self.record_interval, "> 0 s"),
        ];
        for (name, v, expected) in pos {
            check(f(name), v, v > 0.0, expected)?;
        }
        let nonneg = [
            ("mould_friction", self.mould_friction, ">= 0"),
            ("layer_settle_time", self.layer_settle_time, ">= 0 s"),
            ("settle_time", self.settle_time, ">= 0 s"),
            ("mould_removal_settle", self.mould_removal_settle, ">= 0 s"),
        ];
        for (name, v, expected) in nonneg {
            check(f(name), v, v >= 0.0, expected)?;
        }
        let rs = self.radius_spread;
        check(f("radius_spread"), rs, (0.0..0.5).contains(&rs), "in [0, 0.5)")?;
        let phi = self.solid_fraction;
        check(f("solid_fraction"), phi, phi > 0.0 && phi < 0.74, "in (0, 0.74)")?;
        let pf = self.fill_solid_fraction;
        check(f("fill_solid_fraction"), pf, pf > 0.0 && pf <= 0.35, "in (0, 0.35]")?;
        let cs = self.compaction_max_strain;
        check(f("compaction_max_strain"), cs, cs > 0.0 && cs <= 0.5, "in (0, 0.5]")?;
        let rf = self.rayleigh_fraction;
        check(f("rayleigh_fraction"), rf, rf > 0.0 && rf <= 1.0, "in (0, 1]")?;
        check(f("fill_layers"), self.fill_layers as f64, self.fill_layers >= 1, ">= 1")?;
        let rmax = self.particle_radius * (1.0 + rs);
        check(
            f("diameter"),
            self.diameter,
            self.diameter >= 4.0 * rmax,
            "at least two largest particle diameters",
        )?;
        check(
            f("height"),
            self.height,
            self.height >= 4.0 * rmax,
            "at least two largest particle diameters",
        )?;
        let st = &self.stop;
        check(
            f("stop.max_strain"),
            st.max_strain,
            st.max_strain > 0.0 && st.max_strain < 1.0,
            "in (0, 1)",
        )?;
        check(
            f("stop.post_peak_fraction"),
            st.post_peak_fraction,
            st.post_peak_fraction > 0.0 && st.post_peak_fraction < 1.0,
            "in (0, 1)",
        )?;
        check(
            f("stop.post_peak_strain"),
            st.post_peak_strain,
            st.post_peak_strain >= 0.0 && st.post_peak_strain < st.max_strain,
            ">= 0 and < stop.max_strain",
        )?;
        if let Some(b) = &self.bond {
            let pos = [
                ("bond.normal_stiffness", b.normal_stiffness, "> 0 N/m^3"),
                ("bond.shear_stiffness", b.shear_stiffness, "> 0 N/m^3"),
                ("bond.critical_normal_stress", b.critical_normal_stress, "> 0 Pa"),
                ("bond.critical_shear_stress", b.critical_shear_stress, "> 0 Pa"),
                ("bond.disk_radius", b.disk_radius, "> 0 m"),
            ];
            for (name, v, expected) in pos {
                check(f(name), v, v > 0.0, expected)?;
            }
            check(
                f("bond.contact_radius_scale"),
                b.contact_radius_scale,
                b.contact_radius_scale >= 1.0,
                ">= 1",
            )?;
        }
        // Materials and interactions: the table's own checks, renamed to our fields.
        self.materials(None).map(|_| ()).map_err(rename)
    }

    /// Soil particles in the column: solid fraction × column volume over the mean particle volume.
    pub fn particle_count(&self) -> usize {
        let v_col = PI * 0.25 * self.diameter * self.diameter * self.height;
        (self.solid_fraction * v_col / self.mean_particle_volume()).round() as usize
    }

    fn radii(&self) -> RadiusDistribution {
        if self.radius_spread > 0.0 {
            RadiusDistribution::Uniform {
                min: self.particle_radius * (1.0 - self.radius_spread),
                max: self.particle_radius * (1.0 + self.radius_spread),
            }
        } else {
            RadiusDistribution::Constant(self.particle_radius)
        }
    }

    /// Mean particle volume of the radius distribution (m³).
    fn mean_particle_volume(&self) -> f64 {
        // E[r³] of a uniform distribution on R(1 ± s): R³(1 + s²).
        let s = self.radius_spread;
        4.0 / 3.0 * PI * self.particle_radius.powi(3) * (1.0 + s * s)
    }

    /// The material table (soil, steel, mould), with the soil–soil bond forming at `formation`.
    fn materials(&self, formation: Option<f64>) -> Result<(MaterialTable, [MaterialId; 3]), SimError> {
        let mut t = MaterialTable::new();
        let soil = t.add(self.soil.to_material("soil"))?;
        let steel = t.add(self.steel.to_material("steel"))?;
        let mould = t.add(self.steel.to_material("mould"))?;
        t.set_interaction(soil, soil, self.soil_soil.to_interaction())?;
        t.set_interaction(soil, steel, self.soil_steel.to_interaction())?;
        let m = Interaction::new(
            self.soil_steel.restitution,
            self.mould_friction,
            self.soil_steel.rolling_friction,
        );
        t.set_interaction(soil, mould, m)?;
        if let (Some(b), Some(time)) = (&self.bond, formation) {
            t.set_bond(soil, soil, b.params(time))?;
        }
        Ok((t, [soil, steel, mould]))
    }

    fn options(&self) -> SimOptions {
        SimOptions {
            time_step: TimeStep::RayleighFraction(self.rayleigh_fraction),
            threads: self.threads,
            ..SimOptions::default()
        }
    }
}

/// Maps the material table's field names ("material \"soil\"...", "interaction ...") to ours.
fn rename(e: SimError) -> SimError {
    match e {
        SimError::InvalidParameter { field, value, expected } => {
            let field = [
                ("material \"soil\"", "ucs.soil"),
                ("material \"steel\"", "ucs.steel"),
                ("material \"mould\"", "ucs.steel"),
                ("interaction \"soil\"-\"soil\"", "ucs.soil_soil"),
                ("interaction \"soil\"-\"steel\"", "ucs.soil_steel"),
                ("interaction \"soil\"-\"mould\"", "ucs.mould_friction/soil_steel"),
            ]
            .iter()
            .find(|(from, _)| field.starts_with(from))
            .map_or(field.clone(), |(from, to)| format!("{to}{}", &field[from.len()..]));
            SimError::InvalidParameter { field, value, expected }
        }
        other => other,
    }
}

/// What can go wrong in a UCF test.
#[derive(Debug, Clone, PartialEq)]
pub enum UcsError {
    /// Bad input (the field is named) or an engine error during the run.
    Sim(SimError),
    /// The top platen went down to half the target height without reaching the compaction load.
    CompactionNotReached {
        /// Largest averaged force reached (N).
        reached: f64,
        /// The compaction load (N).
        load: f64,
    },
}

impl fmt::Display for UcsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            UcsError::Sim(e) => write!(f, "{e}"),
            UcsError::CompactionNotReached { reached, load } => write!(
                f,
                "compaction: the top platen ran out of travel (half the column height) or time (ucs.compaction_max_strain) at \
                 {reached:.3} N, below the compaction load {load} N"
            ),
        }
    }
}

impl std::error::Error for UcsError {}

impl From<SimError> for UcsError {
    fn from(e: SimError) -> Self {
        UcsError::Sim(e)
    }
}

/// One recorded sample of the compression (forces averaged over the interval that ends here).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UcsSample {
    /// Simulated time since the compression started (s).
    pub time: f64,
    /// Top platen travel since the compression started, interval mean (m).
    pub displacement: f64,
    /// Mean force of the column on the top platen over the interval (N, compression positive).
    pub force_top: f64,
    /// Mean force of the column on the bottom platen over the interval (N).
    pub force_bottom: f64,
    /// Intact bonds at the sample.
    pub bonds_intact: usize,
    /// Bonds broken since formation at the sample.
    pub bonds_broken: u64,
    /// Kinetic energy of the particles at the sample (J).
    pub kinetic_energy: f64,
    /// Work done by the top platen on the column since the compression started (J).
    pub work: f64,
}

/// The quasi-static diagnostics at the peak (see the module documentation for the thresholds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct QuasiStatic {
    /// Kinetic energy of the particles over the platen work, at the peak.
    pub kinetic_to_work: f64,
    /// Inertial number ε̇ d √(ρp / p) at the peak, p = σ/3.
    pub inertial_number: f64,
    /// Platen speed over the column's wave speed √(E/ρb) (`None` without a stiffness).
    pub platen_to_wave_speed: Option<f64>,
    /// Stress-wave transits of the column up to the peak, εpeak c / v.
    pub wave_transits_to_peak: Option<f64>,
    /// |F_top + weight − F_bottom| / F_top at the peak.
    pub force_imbalance: f64,
    /// All criteria met.
    pub ok: bool,
}

/// Why the compression ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The force fell below the post-peak fraction of the peak.
    PostPeak,
    /// The strain limit was reached.
    MaxStrain,
}

/// The outcome of a UCF test.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UcsResult {
    /// Unconfined compressive force: peak of the recorded top-platen force (N).
    pub ucf: f64,
    /// Displacement at the peak, from the first contact (m).
    pub displacement_at_peak: f64,
    /// Axial strain at the peak (displacement at peak / column height).
    pub strain_at_peak: f64,
    /// Initial slope of force against displacement (N/m), fitted between [`STIFFNESS_WINDOW`] of the
    /// peak on the rising branch; `None` with fewer than two samples there.
    pub stiffness: Option<f64>,
    /// Nominal stress at the peak, UCF / (π D²/4) (Pa).
    pub ucs_stress: f64,
    /// Top platen travel at the first contact, from the compression start (m).
    pub contact_displacement: f64,
    /// The force–displacement curve.
    pub curve: Vec<UcsSample>,
    /// Bonds formed.
    pub bonds_formed: usize,
    /// Bonds intact when the compression started.
    pub bonds_intact_start: usize,
    /// Bonds broken during the compression up to the peak.
    pub bonds_broken_at_peak: u64,
    /// Bonds broken during the compression up to its end.
    pub bonds_broken_end: u64,
    /// Bonds broken before the compression (mould removal, release).
    pub bonds_broken_before: u64,
    /// Soil particles.
    pub particles: usize,
    /// Free column height before the compression: highest particle top (m).
    pub column_height: f64,
    /// Top platen height at the compaction load (m).
    pub compaction_height: f64,
    /// Solid fraction at the compaction load.
    pub solid_fraction: f64,
    /// Compression speed (m/s).
    pub compression_speed: f64,
    /// Time step of the bonded stage (s).
    pub time_step: f64,
    /// Steps of the whole test (compaction included).
    pub steps: u64,
    /// Steps of the compression alone.
    pub compression_steps: u64,
    /// Wall time of the whole test (s).
    pub wall_time_s: f64,
    /// Quasi-static diagnostics.
    pub quasi_static: QuasiStatic,
    /// Why the compression ended.
    pub stop_reason: StopReason,
    /// What looked wrong (not quasi-static, column height off target, ...).
    pub warnings: Vec<String>,
}

/// The two-speed check of [`quasi_static_check`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QuasiStaticCheck {
    /// The two compression speeds (m/s).
    pub speeds: [f64; 2],
    /// UCF at each speed (N).
    pub ucf: [f64; 2],
    /// |UCF₁ − UCF₂| / max(UCF₁, UCF₂).
    pub relative_difference: f64,
    /// [`QUASI_STATIC_UCF_TOLERANCE`].
    pub tolerance: f64,
    /// `relative_difference` ≤ `tolerance`.
    pub passed: bool,
    /// The two full results.
    pub results: Vec<UcsResult>,
}

/// Force of the particles on plane `p` along its inward normal (N; positive when pushed).
fn load(p: &Plane) -> f64 {
    -p.force().dot(p.normal())
}

fn plane_load(sim: &Simulation, k: usize) -> f64 {
    sim.planes().get(k).map_or(0.0, load)
}

fn set_plane_velocity(sim: &mut Simulation, k: usize, v: Vec3) {
    if let Some(p) = sim.plane_mut(k) {
        p.velocity = v;
    }
}

/// Highest particle top (m).
pub(crate) fn column_top(sim: &Simulation) -> f64 {
    let p = sim.particles();
    p.positions()
        .iter()
        .zip(p.radii())
        .map(|(x, r)| x.z + r)
        .fold(f64::NEG_INFINITY, f64::max)
}

fn total_mass(sim: &Simulation) -> f64 {
    sim.particles()
        .inv_masses()
        .iter()
        .filter(|&&m| m > 0.0)
        .map(|m| 1.0 / m)
        .sum()
}

pub(crate) fn run_for(sim: &mut Simulation, seconds: f64) -> Result<u64, SimError> {
    run_for_ticking(sim, seconds, &mut |_| {})
}

/// Steps between the calls of a `tick` (the same steps as one `run`: stepping is stepping).
const TICK_STEPS: u64 = 500;

/// `sim.run(n)`, calling `tick` every [`TICK_STEPS`] steps and at the end.
pub(crate) fn run_ticking(sim: &mut Simulation, n: u64, tick: &mut dyn FnMut(&Simulation)) -> Result<(), SimError> {
    let mut left = n;
    while left > 0 {
        let k = left.min(TICK_STEPS);
        sim.run(k)?;
        left -= k;
        tick(sim);
    }
    Ok(())
}

/// [`run_for`] calling `tick` (progress, say) as it goes.
pub(crate) fn run_for_ticking(
    sim: &mut Simulation,
    seconds: f64,
    tick: &mut dyn FnMut(&Simulation),
) -> Result<u64, SimError> {
    let dt = sim.time_step()?;
    let n = (seconds / dt).ceil() as u64;
    run_ticking(sim, n, tick)?;
    Ok(n)
}

/// Moves plane `k` by `dz` along z at about `speed`, stepping the simulation; the travel is exact.
pub(crate) fn move_plane(sim: &mut Simulation, k: usize, dz: f64, speed: f64) -> Result<u64, SimError> {
    move_plane_ticking(sim, k, dz, speed, &mut |_| {})
}

/// [`move_plane`] calling `tick` as it goes.
pub(crate) fn move_plane_ticking(
    sim: &mut Simulation,
    k: usize,
    dz: f64,
    speed: f64,
    tick: &mut dyn FnMut(&Simulation),
) -> Result<u64, SimError> {
    let dt = sim.time_step()?;
    let n = (dz.abs() / (speed * dt)).ceil() as u64;
    if n == 0 {
        return Ok(0);
    }
    set_plane_velocity(sim, k, Vec3::new(0.0, 0.0, dz / (n as f64 * dt)));
    run_ticking(sim, n, tick)?;
    set_plane_velocity(sim, k, Vec3::ZERO);
    Ok(n)
}

/// Lifts plane `k` at `speed` until the particles have not touched it for [`COMPACTION_WINDOW`]
/// steps (a slow unloading, as a press backing off), then fast to `clearance` above its start.
fn withdraw(sim: &mut Simulation, k: usize, speed: f64, clearance: f64) -> Result<(), SimError> {
    let z0 = sim.planes()[k].point().z;
    set_plane_velocity(sim, k, Vec3::new(0.0, 0.0, speed));
    let mut free = 0;
    while free < COMPACTION_WINDOW && sim.planes()[k].point().z - z0 < clearance {
        sim.step()?;
        free = if plane_load(sim, k) == 0.0 { free + 1 } else { 0 };
    }
    set_plane_velocity(sim, k, Vec3::ZERO);
    let left = clearance - (sim.planes()[k].point().z - z0);
    if left > 0.0 {
        move_plane(sim, k, left, APPROACH_SPEED)?;
    }
    Ok(())
}

/// The time step of a bonded bed: the options' step for particles of `radius` (the smallest) of
/// `material`, at most the bond period / 20 (reference §3.5), both taken from the engine's own
/// check on a one-particle probe. The pair check alone is not enough: a particle held by six or
/// more bonds vibrates faster than one pair, and a step near the pair's limit breaks the bonds of
/// a bed as they form.
pub(crate) fn bonded_time_step(
    table: &MaterialTable,
    options: SimOptions,
    material: MaterialId,
    radius: f64,
) -> Result<f64, SimError> {
    Ok(time_steps(table, options, material, radius)?.1)
}

/// The step of `options`' rule without bonds and [`bonded_time_step`] (s): they differ when
/// the bonds are stiff enough that their period, not the Rayleigh time, sets the step.
pub(crate) fn time_steps(
    table: &MaterialTable,
    options: SimOptions,
    material: MaterialId,
    radius: f64,
) -> Result<(f64, f64), SimError> {
    let mut probe = Simulation::new(table.clone(), options)?;
    probe.add_particle(ParticleSpec::new(Vec3::ZERO, radius, material))?;
    let report = probe.time_step_report()?;
    Ok((
        report.dt,
        report.bond_period.map_or(report.dt, |p| report.dt.min(p / 20.0)),
    ))
}

/// Runs `sim` until its time reaches `until` (s).
fn run_until(sim: &mut Simulation, until: f64) -> Result<(), SimError> {
    while sim.time() < until {
        sim.step()?;
    }
    Ok(())
}

/// Everything up to the compression: fill, settle, compact, bond, remove the mould, settle. One
/// simulation throughout, so the contact history (friction that locks the compacted fabric)
/// survives every stage; the bond formation time is planned in advance from the stage durations.
fn make_specimen(t: &UcsTest) -> Result<Specimen, UcsError> {
    t.validate()?;
    let start = Instant::now();
    let radius = 0.5 * t.diameter;
    // Loose fill: the column's soil at the insertion solid fraction needs this much mould.
    let fill_height = t.height * t.solid_fraction / t.fill_solid_fraction;
    // The schedule (absolute times): fill and settle, compaction within its travel budget, then
    // the bonds form `bond_formation_delay` later.
    let settled_at = t.fill_layers as f64 * t.layer_settle_time + t.settle_time;
    let compaction_budget = t.compaction_max_strain * t.height / t.compaction_speed;
    // Release: the platen backs off at the compaction speed until the column no longer touches it
    // (it springs back by less than the compaction travel), then fast by a diameter.
    let release_budget = match t.compaction_end {
        CompactionEnd::Release => {
            t.compaction_max_strain * t.height / t.compaction_speed + 3.0 * t.particle_radius / APPROACH_SPEED
        }
        CompactionEnd::Hold => 0.0,
    };
    let formation = settled_at + compaction_budget + release_budget + t.bond_formation_delay;
    let (table, [soil, steel, mould]) = t.materials(Some(formation))?;
    let dt = bonded_time_step(&table, t.options(), soil, t.particle_radius * (1.0 - t.radius_spread))?;
    let mut sim = Simulation::new(
        table,
        SimOptions {
            time_step: TimeStep::Fixed(dt),
            ..t.options()
        },
    )?;
    let bottom = sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), steel)?)?;
    let mould_k = sim.add_wall(Wall::cylinder(
        Vec3::ZERO,
        Vec3::new(0.0, 0.0, 1.0),
        radius,
        fill_height,
        CylinderSide::Inside,
        mould,
    )?)?;
    let fill = Fill::new(
        Region::Cylinder {
            center_x: 0.0,
            center_y: 0.0,
            radius,
            z_min: 0.0,
            z_max: fill_height,
        },
        t.radii(),
        soil,
        t.fill_solid_fraction,
        t.seed,
    );
    let reports = generate::fill_in_layers(&mut sim, &fill, t.fill_layers, t.layer_settle_time)?;
    let mut warnings: Vec<String> = sim
        .time_step_report()?
        .warnings
        .iter()
        .map(|w| format!("time step: {w}"))
        .collect();
    let not_placed: usize = reports.iter().map(|r| r.not_placed).sum();
    if not_placed > 0 {
        warnings.push(format!(
            "fill: {not_placed} drawn particles found no place (lower ucs.fill_solid_fraction)"
        ));
    }
    sim.sort_spatially();
    run_until(&mut sim, settled_at)?;
    let mass = total_mass(&sim);
    let v_rms = (2.0 * sim.kinetic_energy() / mass).sqrt();
    if v_rms > SETTLED_SPEED {
        warnings.push(format!(
            "fill: rms particle speed {v_rms:.3e} m/s > {SETTLED_SPEED} m/s when compaction starts \
             (raise ucs.settle_time)"
        ));
    }

    // Compaction: a top platen just above the settled fill, moving down until the load.
    let gap = APPROACH_GAP * t.particle_radius;
    let top_z = column_top(&sim) + gap;
    let top = sim.add_plane(
        Plane::new(Vec3::new(0.0, 0.0, top_z), Vec3::new(0.0, 0.0, -1.0), steel)?.with_velocity(Vec3::new(
            0.0,
            0.0,
            -t.compaction_speed,
        )),
    )?;
    let mut window = [0.0; COMPACTION_WINDOW];
    let mut k = 0usize;
    let mut best: f64 = 0.0;
    let mut touch_z: Option<f64> = None;
    loop {
        sim.step()?;
        let f = plane_load(&sim, top);
        window[k % COMPACTION_WINDOW] = f;
        k += 1;
        let z = sim.planes()[top].point().z;
        if f > 0.0 && touch_z.is_none() {
            touch_z = Some(z);
        }
        if k >= COMPACTION_WINDOW {
            let mean = window.iter().sum::<f64>() / COMPACTION_WINDOW as f64;
            best = best.max(mean);
            if mean >= t.compaction_load {
                break;
            }
        }
        // Out of travel, or out of time before the planned bond formation.
        if z < 0.5 * t.height || sim.time() >= settled_at + compaction_budget {
            return Err(UcsError::CompactionNotReached {
                reached: best,
                load: t.compaction_load,
            });
        }
    }
    set_plane_velocity(&mut sim, top, Vec3::ZERO);
    let compaction_height = sim.planes()[top].point().z;
    let compaction_travel = touch_z.map_or(0.0, |z| z - compaction_height);
    let v_particles: f64 = sim.particles().radii().iter().map(|r| 4.0 / 3.0 * PI * r.powi(3)).sum();
    let solid_fraction = v_particles / (PI * radius * radius * compaction_height);
    let off = compaction_height / t.height - 1.0;
    if off.abs() > 0.05 {
        warnings.push(format!(
            "compaction: column height {:.2} mm is {:+.1} % off the target {:.2} mm (solid fraction reached \
             {solid_fraction:.3}, ucs.solid_fraction {})",
            compaction_height * 1e3,
            100.0 * off,
            t.height * 1e3,
            t.solid_fraction
        ));
    }
    // Withdrawn far enough that the relaxing column (it springs back by less than the compaction
    // travel) cannot reach it.
    let clearance = compaction_travel + 2.0 * t.particle_radius;
    if t.compaction_end == CompactionEnd::Release {
        withdraw(&mut sim, top, t.compaction_speed, clearance)?;
        if sim.time() > formation {
            warnings.push("release: the platen was still withdrawing when the bonds formed".into());
        }
    }
    // Bond formation at the first evaluation at or after `formation`; one step more counts them.
    run_until(&mut sim, formation)?;
    sim.step()?;
    let bonds_formed = sim.bond_count_history().iter().map(|b| b.formed).sum();
    if t.bond.is_some() && bonds_formed == 0 {
        warnings.push("bonds: none formed (raise ucs.bond.contact_radius_scale)".into());
    }
    if t.compaction_end == CompactionEnd::Hold {
        withdraw(&mut sim, top, t.compaction_speed, clearance)?;
    }
    sim.set_wall_enabled(mould_k, false);
    run_for(&mut sim, t.mould_removal_settle)?;
    let column_height = column_top(&sim);
    Ok(Specimen {
        sim,
        top,
        bottom,
        bonds_formed,
        column_height,
        warnings,
        start,
        compaction_height,
        solid_fraction,
    })
}

/// A bonded column out of its mould, ready to be crushed.
#[derive(Debug, Clone)]
struct Specimen {
    sim: Simulation,
    top: usize,
    bottom: usize,
    bonds_formed: usize,
    column_height: f64,
    warnings: Vec<String>,
    start: Instant,
    compaction_height: f64,
    solid_fraction: f64,
}

/// `x` ≤ `limit`, false for NaN (a diagnostic that could not be computed fails).
fn within(x: f64, limit: f64) -> bool {
    x <= limit
}

/// Least-squares slope of y on x.
fn slope(pts: &[(f64, f64)]) -> Option<f64> {
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// Stage 2, the compression of a specimen at `speed`.
fn compress(t: &UcsTest, mut s: Specimen, speed: f64) -> Result<UcsResult, UcsError> {
    check(|| "ucs.compression_speed".into(), speed, speed > 0.0, "> 0 m/s")?;
    let sim = &mut s.sim;
    let top = s.top;
    let broken_before = sim.bonds_broken();
    let bonds_intact_start = sim.bonds_intact();
    // Approach through empty space, fast, to a small gap.
    let gap = sim.planes()[top].point().z - column_top(sim);
    let target_gap = APPROACH_GAP * t.particle_radius;
    if gap > target_gap {
        move_plane(sim, top, -(gap - target_gap), APPROACH_SPEED.max(speed))?;
    } else {
        s.warnings.push(format!(
            "compression: the column touched the withdrawn platen before the approach (gap {:.3} mm)",
            gap * 1e3
        ));
    }
    let dt = sim.time_step()?;
    let per_sample = ((t.record_interval / dt).round() as u64).max(1);
    let h = s.column_height;
    let max_u = (t.stop.max_strain * h).max(0.0);
    set_plane_velocity(sim, top, Vec3::new(0.0, 0.0, -speed));
    let steps0 = sim.step_count();
    let mut curve: Vec<UcsSample> = Vec::new();
    let (mut u, mut work, mut time) = (0.0, 0.0, 0.0);
    let mut contact: Option<f64> = None;
    let mut peak: Option<usize> = None;
    let contact_force = CONTACT_FRACTION * t.compaction_load;
    let stop_reason = loop {
        let (mut sum_top, mut sum_bot, mut sum_u) = (0.0, 0.0, 0.0);
        for _ in 0..per_sample {
            sim.step()?;
            u += speed * dt;
            time += dt;
            let f = plane_load(sim, top);
            work += f * speed * dt;
            sum_top += f;
            sum_bot += plane_load(sim, s.bottom);
            sum_u += u;
        }
        let n = per_sample as f64;
        let sample = UcsSample {
            time,
            displacement: sum_u / n,
            force_top: sum_top / n,
            force_bottom: sum_bot / n,
            bonds_intact: sim.bonds_intact(),
            bonds_broken: sim.bonds_broken() - broken_before,
            kinetic_energy: sim.kinetic_energy(),
            work,
        };
        curve.push(sample);
        let k = curve.len() - 1;
        if contact.is_none() && sample.force_top > contact_force {
            contact = Some(sample.displacement);
        }
        if peak.is_none_or(|p| sample.force_top > curve[p].force_top) {
            peak = Some(k);
        }
        let u0 = contact.unwrap_or(0.0);
        if let (Some(p), Some(_)) = (peak, contact) {
            let fp = curve[p].force_top;
            let past = sample.displacement - curve[p].displacement;
            if fp > contact_force
                && sample.force_top < t.stop.post_peak_fraction * fp
                && past >= t.stop.post_peak_strain * h
            {
                break StopReason::PostPeak;
            }
        }
        if u - u0 >= max_u {
            break StopReason::MaxStrain;
        }
    };
    let compression_steps = sim.step_count() - steps0;
    let p = peak.unwrap_or(0);
    let ps = curve[p];
    let u0 = contact.unwrap_or(0.0);
    let ucf = ps.force_top;
    let fit: Vec<(f64, f64)> = curve[..=p]
        .iter()
        .filter(|c| c.force_top >= STIFFNESS_WINDOW.0 * ucf && c.force_top <= STIFFNESS_WINDOW.1 * ucf)
        .map(|c| (c.displacement, c.force_top))
        .collect();
    let stiffness = slope(&fit);
    let area = PI * 0.25 * t.diameter * t.diameter;
    let disp_peak = ps.displacement - u0;
    let strain = disp_peak / h;

    // Quasi-static diagnostics at the peak.
    let weight = total_mass(sim) * sim.options().gravity.norm();
    let kinetic_to_work = if ps.work > 0.0 {
        ps.kinetic_energy / ps.work
    } else {
        f64::INFINITY
    };
    let d = 2.0 * t.particle_radius;
    let p_mean = ucf / area / 3.0;
    let inertial_number = if p_mean > 0.0 {
        speed / h * d * (t.soil.density / p_mean).sqrt()
    } else {
        f64::INFINITY
    };
    let rho_b = s.solid_fraction * t.soil.density;
    let wave = stiffness.filter(|k| *k > 0.0).map(|k| (k * h / area / rho_b).sqrt());
    let platen_to_wave_speed = wave.map(|c| speed / c);
    let wave_transits_to_peak = wave.map(|c| strain.max(0.0) * c / speed);
    let force_imbalance = if ucf > 0.0 {
        (ps.force_top + weight - ps.force_bottom).abs() / ucf
    } else {
        f64::INFINITY
    };
    let mut warnings = std::mem::take(&mut s.warnings);
    let mut ok = true;
    let mut flag = |bad: bool, what: String| {
        if bad {
            ok = false;
            warnings.push(format!("not quasi-static: {what}"));
        }
    };
    flag(
        !within(kinetic_to_work, MAX_KINETIC_TO_WORK),
        format!("kinetic energy / work = {kinetic_to_work:.3e} > {MAX_KINETIC_TO_WORK}"),
    );
    flag(
        !within(inertial_number, MAX_INERTIAL_NUMBER),
        format!("inertial number = {inertial_number:.3e} > {MAX_INERTIAL_NUMBER}"),
    );
    flag(
        !wave_transits_to_peak.is_some_and(|n| n >= MIN_WAVE_TRANSITS),
        format!("wave transits to the peak = {wave_transits_to_peak:.3?} < {MIN_WAVE_TRANSITS}"),
    );
    flag(
        !within(force_imbalance, MAX_FORCE_IMBALANCE),
        format!("platen force imbalance = {force_imbalance:.3e} > {MAX_FORCE_IMBALANCE}"),
    );
    if contact.is_none() {
        warnings.push(format!(
            "compression: the top force never exceeded the contact threshold {contact_force:.3} N"
        ));
    }
    if stop_reason == StopReason::MaxStrain && t.bond.is_some() {
        warnings.push("compression: ended at the strain limit before a post-peak drop".into());
    }
    Ok(UcsResult {
        ucf,
        displacement_at_peak: disp_peak,
        strain_at_peak: strain,
        stiffness,
        ucs_stress: ucf / area,
        contact_displacement: u0,
        bonds_formed: s.bonds_formed,
        bonds_intact_start,
        bonds_broken_at_peak: ps.bonds_broken,
        bonds_broken_end: curve.last().map_or(0, |c| c.bonds_broken),
        bonds_broken_before: broken_before,
        curve,
        particles: sim.particles().len(),
        column_height: h,
        compaction_height: s.compaction_height,
        solid_fraction: s.solid_fraction,
        compression_speed: speed,
        time_step: dt,
        steps: sim.step_count(),
        compression_steps,
        wall_time_s: s.start.elapsed().as_secs_f64(),
        quasi_static: QuasiStatic {
            kinetic_to_work,
            inertial_number,
            platen_to_wave_speed,
            wave_transits_to_peak,
            force_imbalance,
            ok,
        },
        stop_reason,
        warnings,
    })
}

/// Runs the whole test (see the module documentation).
pub fn run_ucs(t: &UcsTest) -> Result<UcsResult, UcsError> {
    let s = make_specimen(t)?;
    compress(t, s, t.compression_speed)
}

/// Crushes one bonded specimen (compacted, bonded and freed once) at the two `speeds` (m/s) and
/// compares the UCF: passed when they differ by at most [`QUASI_STATIC_UCF_TOLERANCE`] (5 %) of the
/// larger. `t.compression_speed` is not used.
pub fn quasi_static_check(t: &UcsTest, speeds: [f64; 2]) -> Result<QuasiStaticCheck, UcsError> {
    for (k, v) in speeds.iter().enumerate() {
        check(|| format!("speeds[{k}]"), *v, *v > 0.0, "> 0 m/s")?;
    }
    let s = make_specimen(t)?;
    let mut results = Vec::with_capacity(2);
    for v in speeds {
        results.push(compress(t, s.clone(), v)?);
    }
    let ucf = [results[0].ucf, results[1].ucf];
    let relative_difference = (ucf[0] - ucf[1]).abs() / ucf[0].max(ucf[1]);
    Ok(QuasiStaticCheck {
        speeds,
        ucf,
        relative_difference,
        tolerance: QUASI_STATIC_UCF_TOLERANCE,
        passed: relative_difference <= QUASI_STATIC_UCF_TOLERANCE,
        results,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bond_scaled_to_larger_particles_keeps_its_strength_and_the_assemblys_modulus() {
        let mut b = UcsTest::study().bond.unwrap();
        b.set("critical_normal_stress", 3e5).unwrap();
        b.set("disk_radius", 1e-3).unwrap();
        assert!(b.set("stiffness", 1.0).unwrap_err().contains("stiffness"));
        let s = b.scaled(2.5);
        assert_eq!(s.critical_normal_stress, 3e5);
        assert_eq!(s.critical_shear_stress, b.critical_shear_stress);
        assert_eq!(s.disk_radius, 2.5e-3);
        // A chain of bonded spheres of radius r, one bond per (2r)² of cross-section: its modulus
        // Sn·πRB²/(2r) and its strength σc·πRB²/(2r)² are the same at both sizes.
        let pi = core::f64::consts::PI;
        let modulus = |b: &UcsBond, r: f64| b.normal_stiffness * pi * b.disk_radius.powi(2) / (2.0 * r);
        let strength = |b: &UcsBond, r: f64| b.critical_normal_stress * pi * b.disk_radius.powi(2) / (2.0 * r).powi(2);
        let r = 2e-3;
        assert!((modulus(&s, 2.5 * r) / modulus(&b, r) - 1.0).abs() < 1e-12);
        assert!((strength(&s, 2.5 * r) / strength(&b, r) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn presets_validate_and_round_trip_toml() {
        for t in [UcsTest::study(), UcsTest::quick()] {
            t.validate().unwrap();
            let text = toml::to_string(&t).unwrap();
            let back: UcsTest = toml::from_str(&text).unwrap();
            assert_eq!(back, t);
        }
        // Every field may be left out; unknown ones are errors.
        let t: UcsTest = toml::from_str("compression_speed = 0.01").unwrap();
        assert_eq!(t.compression_speed, 0.01);
        assert_eq!(t.diameter, UcsTest::study().diameter);
        assert!(toml::from_str::<UcsTest>("speed = 1.0").is_err());
    }

    #[test]
    fn slope_of_a_line() {
        let pts: Vec<(f64, f64)> = (0..5).map(|k| (k as f64, 3.0 * k as f64 + 1.0)).collect();
        assert!((slope(&pts).unwrap() - 3.0).abs() < 1e-12);
        assert_eq!(slope(&pts[..1]), None);
    }
}
