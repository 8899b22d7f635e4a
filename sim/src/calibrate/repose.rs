//! Static angle of repose by cylinder lift, the first virtual test of the reference study
//! (`reference/seed-paper.txt` §2.3 and §3.1; numbers in `paper-facts.md`).
//!
//! **The test.** A steel tube (42 mm inner diameter × 150 mm) stands on a steel plate; it is filled
//! with spheres of 2 mm radius to [`ReposeTest::fill_height`], then lifted at 0.01 m/s until its
//! bottom rim clears the material; the heap is left to settle until its kinetic energy falls below a
//! threshold, then measured.
//!
//! **Filling.** The engine's generator ([`generate::fill`]) inserts loose layers (random sequential
//! insertion at [`ReposeTest::fill_insert_fraction`]) inside the tube, each
//! [`ReposeTest::fill_layer_thickness`] thick and placed above the bed, which settles under gravity
//! after each layer. Layers are added until the inserted volume would fill the tube to the fill
//! height at a solid fraction of 0.66 (above any random packing of spheres, so the settled bed
//! always overshoots); the bed is then struck off level at the fill height (particles whose top
//! lies above it are removed, as a scraper would) and settled again.
//!
//! **Measuring, as the study did.** The study photographed the heap from the front and the side
//! and fitted its two contours, both flanks each; the angle is the mean of the four. Here the
//! contour is the heap's surface profile in the two orthogonal vertical planes through the tube
//! axis (x–z and y–z, [`surface_profile`]): particles whose centre lies within a thin slab around
//! the plane (±2 diameters by default) are binned along the plane's horizontal axis (one diameter
//! per bin) and each bin keeps the highest particle top (z + r). Each side of the apex (the highest
//! bin) is a flank ([`fit_flank`]) reaching out to the toe: the last bin higher than the toe height
//! (1.25 diameters: above the one-layer skirt on the plate) before a gap of empty bins; a straight
//! line is fitted (least squares) to the bins between toe and apex, leaving out [`FitOptions::apex_exclusion`] and
//! [`FitOptions::toe_exclusion`] of the flank length at the two ends (the rounded apex and the
//! skirt of the toe are not part of the slope); the flank angle is atan(|slope|) and the fit's R²
//! is kept. [`measure_heap`] does both flanks of every plane ([`ReposeTest::profile_planes`] adds
//! planes between the two). Heaps that are not cones get
//! warnings ([`ReposeWarning`]) rather than a silent number.
//!
//! **Default fill height (60 mm).** A column of radius a and height h collapsing into a cone of angle
//! θ and base radius R keeps its volume, πa²h = πR³tanθ/3; the heap is a full cone (no stump of
//! the column left inside the tube's footprint) when its apex is no higher than the column,
//! R tanθ ≤ h, i.e. R ≥ √3·a, which bounds the measurable angle by tanθ ≤ h/(√3·a). With a = 21 mm
//! and h = 60 mm that is 58.8°, far above the study's 28.7–39.7°; a 35° heap then has a base radius
//! of 48 mm (12 particle diameters of flank; 8–9 bins are fitted once the ends are left out) and a
//! 25° one 55 mm, both well on the 300 mm plate. A lower fill shortens the flanks below what a line
//! fit through 2 mm spheres can resolve; a higher one costs particles (≈1200 at 60 mm) and, above
//! all, lift time (the tube must rise past the column's remaining top at 0.01 m/s).
//!
//! **Settling.** Settled means the mean *translational* kinetic energy per particle is below
//! [`ReposeTest::settle_ke_ratio`] × m̄·g·r̄; rotation is left out because a frictionless sphere
//! keeps its spin for ever without changing the heap.
//!
//! **Stiffness.** The paper's material table is lost; the particle shear modulus defaults to
//! 1e7 Pa, a reduced value usual in soil DEM (the static angle is insensitive to G once overlaps are
//! small, and the Rayleigh step grows as 1/√G), so runs are fast. It is configurable.

use core::f64::consts::PI;
use std::fmt;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::contact::{ContactOptions, RollingModel};
use crate::doe::fit::{fit, Model};
use crate::error::{check, SimError};
use crate::generate::{self, Fill, RadiusDistribution, Region};
use crate::geometry::{CylinderSide, Plane, Wall};
use crate::material::{Interaction, Material, MaterialId, MaterialTable};
use crate::sim::{SimOptions, Simulation, TimeStep};
use crate::vec3::Vec3;

/// Solid fraction the fill aims at before striking off: above the random close packing of equal
/// spheres (0.64), so the settled bed always reaches the fill height.
const OVERFILL_SOLID_FRACTION: f64 = 0.66;

/// Most insertion layers a fill may take (a guard against a fill that cannot progress).
const MAX_FILL_LAYERS: usize = 500;

/// Most particles a repose test may need (an absurd input guard).
const MAX_REPOSE_PARTICLES: f64 = 5e6;

/// What can go wrong in a repose test.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ReposeError {
    /// Bad input (the field is named as `repose.<field>`) or an engine error during the run.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The final heap has no flank that can be fitted (no particles left, or every flank shorter
    /// than three bins).
    #[error("the heap could not be measured: {reason}")]
    Unmeasurable {
        /// Why.
        reason: String,
    },
}

/// A material of the test (EDEM style: shear modulus, Poisson ratio, density).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReposeMaterial {
    /// Shear modulus G (Pa), > 0.
    pub shear_modulus: f64,
    /// Poisson ratio ν, in (−1, 0.5).
    pub poisson_ratio: f64,
    /// Density ρ (kg/m³), > 0.
    pub density: f64,
}

impl ReposeMaterial {
    fn validate(&self, prefix: &str) -> Result<(), SimError> {
        check(
            || format!("{prefix}.shear_modulus"),
            self.shear_modulus,
            self.shear_modulus > 0.0,
            "> 0 Pa",
        )?;
        check(
            || format!("{prefix}.poisson_ratio"),
            self.poisson_ratio,
            self.poisson_ratio > -1.0 && self.poisson_ratio < 0.5,
            "in (-1, 0.5)",
        )?;
        check(
            || format!("{prefix}.density"),
            self.density,
            self.density > 0.0,
            "> 0 kg/m^3",
        )
    }

    fn material(&self, name: &str) -> Material {
        Material::new(name, self.shear_modulus, self.poisson_ratio, self.density)
    }
}

/// The calibration factors of one material pair (the JKR model's contact parameters).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReposeInteraction {
    /// Coefficient of restitution, in (0, 1].
    pub restitution: f64,
    /// Coefficient of static friction, ≥ 0.
    pub static_friction: f64,
    /// Coefficient of rolling friction (EDEM type A unless [`ReposeTest::rolling_viscous_damping`]
    /// selects EPSD), ≥ 0.
    pub rolling_friction: f64,
    /// JKR surface energy (J/m²), ≥ 0; 0 = no cohesion.
    #[serde(default)]
    pub surface_energy: f64,
}

impl ReposeInteraction {
    fn validate(&self, prefix: &str) -> Result<(), SimError> {
        check(
            || format!("{prefix}.restitution"),
            self.restitution,
            self.restitution > 0.0 && self.restitution <= 1.0,
            "in (0, 1]",
        )?;
        check(
            || format!("{prefix}.static_friction"),
            self.static_friction,
            self.static_friction >= 0.0,
            ">= 0",
        )?;
        check(
            || format!("{prefix}.rolling_friction"),
            self.rolling_friction,
            self.rolling_friction >= 0.0,
            ">= 0",
        )?;
        check(
            || format!("{prefix}.surface_energy"),
            self.surface_energy,
            self.surface_energy >= 0.0,
            ">= 0 J/m^2",
        )
    }

    fn interaction(&self) -> Interaction {
        Interaction::new(self.restitution, self.static_friction, self.rolling_friction)
            .with_surface_energy(self.surface_energy)
    }
}

/// How flanks are delimited and fitted, and when a heap is flagged (dimensionless settings; the
/// lengths are in [`MeasureOptions`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitOptions {
    /// Share of the flank's horizontal length (apex to toe) left out next to the apex (default 0.1:
    /// the apex of a heap of spheres is rounded over about one diameter).
    pub apex_exclusion: f64,
    /// Share of the flank length left out next to the toe (default 0.1: the toe is a skirt of one
    /// or two layers that flattens the slope).
    pub toe_exclusion: f64,
    /// Empty bins tolerated inside a flank (default 1); a longer gap ends it (particles that
    /// rolled away from the heap are not part of the flank).
    pub max_gap_bins: usize,
    /// A flank fit with R² below this is flagged non-conical (default 0.8: the flanks of heaps of a
    /// few layers of spheres are rough; a flat top or a standing column scores far lower).
    pub min_r2: f64,
    /// A flank whose fitted line, extended to the tube axis, passes above the heap height by more
    /// than this share of the heap height is flagged non-conical (default 0.3: a flat top).
    pub max_apex_excess: f64,
    /// Flank angles spreading over more than this (degrees) are flagged (default 5°).
    pub max_flank_spread_deg: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            apex_exclusion: 0.1,
            toe_exclusion: 0.1,
            max_gap_bins: 1,
            min_r2: 0.8,
            max_apex_excess: 0.3,
            max_flank_spread_deg: 5.0,
        }
    }
}

impl FitOptions {
    fn validate(&self, prefix: &str) -> Result<(), SimError> {
        check(
            || format!("{prefix}.apex_exclusion"),
            self.apex_exclusion,
            (0.0..0.5).contains(&self.apex_exclusion),
            "in [0, 0.5)",
        )?;
        check(
            || format!("{prefix}.toe_exclusion"),
            self.toe_exclusion,
            (0.0..0.5).contains(&self.toe_exclusion),
            "in [0, 0.5)",
        )?;
        check(
            || format!("{prefix}.toe_exclusion"),
            self.toe_exclusion,
            self.apex_exclusion + self.toe_exclusion < 0.9,
            "with apex_exclusion + toe_exclusion < 0.9",
        )?;
        check(
            || format!("{prefix}.min_r2"),
            self.min_r2,
            (0.0..=1.0).contains(&self.min_r2),
            "in [0, 1]",
        )?;
        check(
            || format!("{prefix}.max_apex_excess"),
            self.max_apex_excess,
            self.max_apex_excess > 0.0,
            "> 0",
        )?;
        check(
            || format!("{prefix}.max_flank_spread_deg"),
            self.max_flank_spread_deg,
            self.max_flank_spread_deg > 0.0,
            "> 0 degrees",
        )
    }
}

/// Lengths and settings of the heap measurement ([`measure_heap`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeasureOptions {
    /// Width of a horizontal bin of the profile (m), > 0.
    pub bin_width: f64,
    /// Half-thickness of the slab around each vertical plane (m), > 0: particles whose centre is
    /// within this distance of the plane make its profile.
    pub slab_half_width: f64,
    /// Vertical planes through the axis, evenly spaced over half a turn
    /// ([`ProfilePlane::evenly_spaced`]), ≥ 1; 2 are the study's front and side views.
    pub planes: usize,
    /// Toe height (m), ≥ 0: the flank ends at its last bin higher than this (the bins beyond are the
    /// one-layer skirt on the plate, whose top is one diameter). A heap no higher than this is a
    /// flat layer and its flanks are its whole contiguous extent.
    pub toe_height: f64,
    /// Flank delimitation, fit and warning thresholds.
    pub fit: FitOptions,
}

impl MeasureOptions {
    /// Bins one mean particle diameter `d` wide in slabs of ±2`d`, toe height 1.25 `d` (a quarter
    /// diameter above a single layer of spheres), default fit settings.
    pub fn for_diameter(d: f64) -> Self {
        MeasureOptions {
            bin_width: d,
            slab_half_width: 2.0 * d,
            planes: 2,
            toe_height: 1.25 * d,
            fit: FitOptions::default(),
        }
    }

    /// Rejects impossible settings, naming the field under `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<(), SimError> {
        check(
            || format!("{prefix}.bin_width"),
            self.bin_width,
            self.bin_width > 0.0,
            "> 0 m",
        )?;
        check(
            || format!("{prefix}.slab_half_width"),
            self.slab_half_width,
            self.slab_half_width > 0.0,
            "> 0 m",
        )?;
        check(
            || format!("{prefix}.planes"),
            self.planes as f64,
            self.planes >= 1,
            ">= 1",
        )?;
        check(
            || format!("{prefix}.toe_height"),
            self.toe_height,
            self.toe_height >= 0.0,
            ">= 0 m",
        )?;
        self.fit.validate(&format!("{prefix}.fit"))
    }
}

/// The static angle-of-repose test: geometry, particles, contact parameters, procedure and
/// numerics. Every field has a default (those of [`ReposeTest::study`]), so a TOML or JSON file
/// names only what it changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReposeTest {
    /// Inner diameter of the tube (m); study 0.042.
    pub cylinder_inner_diameter: f64,
    /// Height of the tube (m); study 0.150.
    pub cylinder_height: f64,
    /// Level of the struck-off fill above the plate (m), ≤ the tube height; default 0.060 (see the
    /// module documentation for why).
    pub fill_height: f64,
    /// Mean particle radius (m); study 0.002.
    pub particle_radius: f64,
    /// Relative radius spread s: radii uniform in [r(1 − s), r(1 + s)], in [0, 0.9); default 0
    /// (monodisperse, as the study).
    pub radius_spread: f64,
    /// Particle material; default G = 1e7 Pa (a reduced, soil-DEM-typical value, so runs are fast;
    /// the paper's value is lost), ν = 0.3, ρ = 2500 kg/m³ (the study's particle density).
    pub particle: ReposeMaterial,
    /// Tube and plate material; default steel G = 7.9e10 Pa, ν = 0.3, ρ = 7800 kg/m³.
    pub steel: ReposeMaterial,
    /// Soil–soil calibration factors; default e = 0.5, μs = 0.5, μr = 0.1, γ = 0 (placeholders of
    /// the usual sandy-soil ranges, not the study's calibrated values, which are lost).
    pub soil_soil: ReposeInteraction,
    /// Soil–steel factors; default e = 0.5, μs = 0.5, μr = 0.05, γ = 0 (placeholders likewise).
    pub soil_steel: ReposeInteraction,
    /// `None` (default): EDEM's type A constant rolling torque, the model of the study's EDEM runs;
    /// `Some(ηr)`: the EPSD rolling model with viscous damping ratio ηr ≥ 0.
    pub rolling_viscous_damping: Option<f64>,
    /// Lifting speed of the tube (m/s); study 0.01.
    pub lift_speed: f64,
    /// Largest lift (m): the tube stops there even if material still reaches its rim (a warning);
    /// default the tube height.
    pub max_lift_height: f64,
    /// The lift stops when the tube's bottom rim is this many mean diameters above the highest
    /// particle top (default 1).
    pub lift_clearance_diameters: f64,
    /// Half-width of the square plate (m), larger than the tube radius; particles whose centre
    /// leaves it fall off and are removed (counted, with a warning). Default 0.15.
    pub plate_half_width: f64,
    /// Thickness of one insertion layer (m), ≥ one largest diameter; default 0.03.
    pub fill_layer_thickness: f64,
    /// Solid fraction of each loose insertion layer, in (0, 0.35] (random insertion jams near
    /// 0.38); default 0.3.
    pub fill_insert_fraction: f64,
    /// Settled when the mean kinetic energy per particle is below this share of m̄·g·r̄ (the energy
    /// to lift a mean particle by its radius); default 1e-4 (a mean speed of about
    /// √(2e-4·g·r) ≈ 2 mm/s for 2 mm spheres).
    pub settle_ke_ratio: f64,
    /// Simulated time between settling checks (s; the removal of particles off the plate and the
    /// lift's clearance check happen at the same times); default 0.01.
    pub settle_check_interval: f64,
    /// Shortest settling after each fill layer and after the lift (s); default 0.05.
    pub settle_min_time: f64,
    /// Longest settling after each fill layer and after striking off (s); default 1.
    pub fill_settle_max_time: f64,
    /// Longest settling after the lift (s); default 10 (the study let its heaps rest 5–10 s).
    pub settle_max_time: f64,
    /// Time step as a fraction of the Rayleigh time; default 0.3 (quasi-static flow, impact speeds
    /// below 1 m/s; the engine warns above 0.4).
    pub rayleigh_fraction: f64,
    /// Profile bin width in mean diameters (default 1).
    pub bin_width_diameters: f64,
    /// Half-thickness of the profile slabs in mean diameters (default 2). For a cone the highest top
    /// at abscissa s over a slab is the one in the plane itself (the surface at distance
    /// √(s² + p²) from the axis is lower), so a wider slab adds no bias, only more candidates for
    /// the surface particle of each bin (fewer holes in the profile); a photograph's silhouette,
    /// the study's contour, is the infinitely wide slab.
    pub slab_half_width_diameters: f64,
    /// Vertical planes the heap is profiled in, evenly spaced over half a turn, ≥ 1 (default 2:
    /// the study's front and side views). Each plane's two flanks scatter far more than the heap's
    /// mean slope (a single flank by several degrees), so more planes measure the same angle (the
    /// heap has no preferred direction) with less scatter per packing — less than one might hope:
    /// docs/calibration.md. The flank-spread warning compares every flank, so with more planes it
    /// fires more often.
    pub profile_planes: usize,
    /// Toe height in mean diameters (default 1.25: a quarter diameter above one layer; keep it
    /// above 1 + `radius_spread`).
    pub toe_height_diameters: f64,
    /// Flank fit settings and warning thresholds.
    pub fit: FitOptions,
    /// Worker threads of the engine (0 = all cores; see [`SimOptions::threads`]).
    pub threads: usize,
    /// Seed of the particle generator.
    pub seed: u64,
}

impl Default for ReposeTest {
    fn default() -> Self {
        ReposeTest::study()
    }
}

impl ReposeTest {
    /// The study's geometry: 42 mm × 150 mm steel tube on a steel plate, 2 mm spheres, lift at
    /// 0.01 m/s; the other values as documented on the fields.
    pub fn study() -> Self {
        ReposeTest {
            cylinder_inner_diameter: 0.042,
            cylinder_height: 0.150,
            fill_height: 0.060,
            particle_radius: 0.002,
            radius_spread: 0.0,
            particle: ReposeMaterial {
                shear_modulus: 1e7,
                poisson_ratio: 0.3,
                density: 2500.0,
            },
            steel: ReposeMaterial {
                shear_modulus: 7.9e10,
                poisson_ratio: 0.3,
                density: 7800.0,
            },
            soil_soil: ReposeInteraction {
                restitution: 0.5,
                static_friction: 0.5,
                rolling_friction: 0.1,
                surface_energy: 0.0,
            },
            soil_steel: ReposeInteraction {
                restitution: 0.5,
                static_friction: 0.5,
                rolling_friction: 0.05,
                surface_energy: 0.0,
            },
            rolling_viscous_damping: None,
            lift_speed: 0.01,
            max_lift_height: 0.150,
            lift_clearance_diameters: 1.0,
            plate_half_width: 0.15,
            fill_layer_thickness: 0.03,
            fill_insert_fraction: 0.3,
            settle_ke_ratio: 1e-4,
            settle_check_interval: 0.01,
            settle_min_time: 0.05,
            fill_settle_max_time: 1.0,
            settle_max_time: 10.0,
            rayleigh_fraction: 0.3,
            bin_width_diameters: 1.0,
            slab_half_width_diameters: 2.0,
            profile_planes: 2,
            toe_height_diameters: 1.25,
            fit: FitOptions::default(),
            threads: 0,
            seed: 1,
        }
    }

    /// A reduced scene for tests, a few seconds in a debug build: the study's shape at half the
    /// scale (20 mm tube, 1 mm spheres: the same 10 diameters across), a 20 mm fill (≈ 750
    /// particles; cone-measurable up to 49°), G = 1e6 Pa and 35 % of the Rayleigh time, the tube
    /// lifted at 0.05 m/s (5× the study's speed: the collapse of a frictional heap at these speeds
    /// is still quasi-static, and it keeps the test short), one thread, settling capped at 1 s.
    pub fn quick() -> Self {
        let mut t = ReposeTest::study();
        t.cylinder_inner_diameter = 0.020;
        t.cylinder_height = 0.050;
        t.fill_height = 0.020;
        t.particle_radius = 0.001;
        t.particle.shear_modulus = 1e6;
        t.lift_speed = 0.05;
        t.max_lift_height = 0.050;
        t.plate_half_width = 0.06;
        t.fill_layer_thickness = 0.025;
        t.fill_settle_max_time = 0.3;
        t.settle_max_time = 1.0;
        t.rayleigh_fraction = 0.35;
        t.threads = 1;
        t
    }

    /// Mean particle diameter (m).
    pub fn mean_diameter(&self) -> f64 {
        2.0 * self.particle_radius
    }

    /// The measurement settings in metres.
    pub fn measure_options(&self) -> MeasureOptions {
        let d = self.mean_diameter();
        MeasureOptions {
            bin_width: self.bin_width_diameters * d,
            slab_half_width: self.slab_half_width_diameters * d,
            planes: self.profile_planes,
            toe_height: self.toe_height_diameters * d,
            fit: self.fit,
        }
    }

    fn radii(&self) -> RadiusDistribution {
        let r = self.particle_radius;
        if self.radius_spread > 0.0 {
            RadiusDistribution::Uniform {
                min: r * (1.0 - self.radius_spread),
                max: r * (1.0 + self.radius_spread),
            }
        } else {
            RadiusDistribution::Constant(r)
        }
    }

    /// Rejects impossible tests, naming the field (`repose.<field>`).
    pub fn validate(&self) -> Result<(), SimError> {
        let f = |s: &'static str| move || format!("repose.{s}");
        let pos = |name: &'static str, v: f64| check(f(name), v, v > 0.0, "> 0");
        pos("cylinder_inner_diameter", self.cylinder_inner_diameter)?;
        pos("cylinder_height", self.cylinder_height)?;
        pos("fill_height", self.fill_height)?;
        pos("particle_radius", self.particle_radius)?;
        check(
            f("profile_planes"),
            self.profile_planes as f64,
            self.profile_planes >= 1,
            ">= 1",
        )?;
        check(
            f("radius_spread"),
            self.radius_spread,
            (0.0..0.9).contains(&self.radius_spread),
            "in [0, 0.9)",
        )?;
        let r_max = self.particle_radius * (1.0 + self.radius_spread);
        let a = 0.5 * self.cylinder_inner_diameter;
        check(
            f("cylinder_inner_diameter"),
            self.cylinder_inner_diameter,
            self.cylinder_inner_diameter >= 4.0 * r_max,
            ">= two largest particle diameters",
        )?;
        check(
            f("fill_height"),
            self.fill_height,
            self.fill_height <= self.cylinder_height,
            "<= cylinder_height (the fill must fit in the tube)",
        )?;
        check(
            f("fill_height"),
            self.fill_height,
            self.fill_height >= 2.0 * r_max,
            ">= one largest particle diameter",
        )?;
        let n = OVERFILL_SOLID_FRACTION * PI * a * a * self.fill_height
            / (4.0 / 3.0 * PI * (self.particle_radius * (1.0 - self.radius_spread)).powi(3));
        check(
            f("fill_height"),
            self.fill_height,
            n < MAX_REPOSE_PARTICLES,
            "needing fewer than 5e6 particles",
        )?;
        self.particle.validate("repose.particle")?;
        self.steel.validate("repose.steel")?;
        self.soil_soil.validate("repose.soil_soil")?;
        self.soil_steel.validate("repose.soil_steel")?;
        if let Some(eta) = self.rolling_viscous_damping {
            check(f("rolling_viscous_damping"), eta, eta >= 0.0, ">= 0")?;
        }
        pos("lift_speed", self.lift_speed)?;
        check(
            f("max_lift_height"),
            self.max_lift_height,
            self.max_lift_height >= self.fill_height,
            ">= fill_height",
        )?;
        check(
            f("lift_clearance_diameters"),
            self.lift_clearance_diameters,
            self.lift_clearance_diameters >= 0.0,
            ">= 0",
        )?;
        check(
            f("plate_half_width"),
            self.plate_half_width,
            self.plate_half_width > a + 2.0 * r_max,
            "> the tube radius plus a diameter",
        )?;
        check(
            f("fill_layer_thickness"),
            self.fill_layer_thickness,
            self.fill_layer_thickness >= 2.0 * r_max,
            ">= one largest particle diameter",
        )?;
        check(
            f("fill_insert_fraction"),
            self.fill_insert_fraction,
            self.fill_insert_fraction > 0.0 && self.fill_insert_fraction <= 0.35,
            "in (0, 0.35]",
        )?;
        pos("settle_ke_ratio", self.settle_ke_ratio)?;
        pos("settle_check_interval", self.settle_check_interval)?;
        check(
            f("settle_min_time"),
            self.settle_min_time,
            self.settle_min_time >= 0.0,
            ">= 0 s",
        )?;
        pos("fill_settle_max_time", self.fill_settle_max_time)?;
        pos("settle_max_time", self.settle_max_time)?;
        check(
            f("rayleigh_fraction"),
            self.rayleigh_fraction,
            self.rayleigh_fraction > 0.0 && self.rayleigh_fraction <= 1.0,
            "in (0, 1]",
        )?;
        pos("bin_width_diameters", self.bin_width_diameters)?;
        pos("slab_half_width_diameters", self.slab_half_width_diameters)?;
        check(
            f("toe_height_diameters"),
            self.toe_height_diameters,
            self.toe_height_diameters >= 0.0,
            ">= 0",
        )?;
        self.fit.validate("repose.fit")
    }
}

/// A vertical plane through the heap axis, by the azimuth of its horizontal axis: the profile's
/// abscissa runs along (cos a, sin a) from the heap axis. The study's front and side views are
/// [`ProfilePlane::XZ`] (0°) and [`ProfilePlane::YZ`] (90°).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProfilePlane {
    /// Azimuth of the abscissa from the x axis (degrees, in [0, 180)).
    pub azimuth_deg: f64,
}

impl ProfilePlane {
    /// The x–z plane (the "front" view); the abscissa is x − x_axis.
    pub const XZ: ProfilePlane = ProfilePlane { azimuth_deg: 0.0 };
    /// The y–z plane (the "side" view); the abscissa is y − y_axis.
    pub const YZ: ProfilePlane = ProfilePlane { azimuth_deg: 90.0 };

    /// `n` planes evenly spaced over half a turn from the x–z plane: for `n` = 2 the study's two
    /// orthogonal views; every even `n` includes both.
    pub fn evenly_spaced(n: usize) -> Vec<ProfilePlane> {
        (0..n)
            .map(|k| ProfilePlane {
                azimuth_deg: 180.0 * k as f64 / n as f64,
            })
            .collect()
    }

    /// (cos a, sin a), exact at 0° and 90° so the study's planes bin exactly x and y.
    fn direction(self) -> (f64, f64) {
        match self.azimuth_deg {
            0.0 => (1.0, 0.0),
            90.0 => (0.0, 1.0),
            a => {
                let (s, c) = a.to_radians().sin_cos();
                (c, s)
            }
        }
    }
}

impl fmt::Display for ProfilePlane {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.azimuth_deg {
            0.0 => f.write_str("x–z"),
            90.0 => f.write_str("y–z"),
            a => write!(f, "{a:.1}°"),
        }
    }
}

/// A side of the apex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlankSide {
    /// Towards negative abscissa.
    Negative,
    /// Towards positive abscissa.
    Positive,
}

/// One occupied bin of a profile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProfilePoint {
    /// Bin index: the bin spans [bin·w, (bin + 1)·w) of the abscissa.
    pub bin: i64,
    /// Abscissa of the bin centre, from the heap axis (m).
    pub s: f64,
    /// Highest particle top in the bin, above the plate (m).
    pub top: f64,
}

/// The surface profile of a heap in one vertical plane: occupied bins in increasing abscissa.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    /// The plane.
    pub plane: ProfilePlane,
    /// Bin width (m).
    pub bin_width: f64,
    /// The occupied bins, sorted by abscissa.
    pub points: Vec<ProfilePoint>,
}

/// The top-surface profile of the spheres (`positions`, `radii`) in `plane` through the vertical
/// axis at `axis` = (x, y), heights measured from the plate at `base_z`: particles whose centre is
/// within `slab_half_width` of the plane are binned by abscissa into bins `bin_width` wide, each
/// bin keeping the highest top z + r. Non-finite positions are skipped; `bin_width` and
/// `slab_half_width` must be > 0 (else the profile is empty).
pub fn surface_profile(
    positions: &[Vec3],
    radii: &[f64],
    axis: (f64, f64),
    base_z: f64,
    plane: ProfilePlane,
    bin_width: f64,
    slab_half_width: f64,
) -> Profile {
    let mut bins = std::collections::BTreeMap::<i64, f64>::new();
    let (c, sn) = plane.direction();
    if bin_width > 0.0 && slab_half_width > 0.0 {
        for (p, &r) in positions.iter().zip(radii) {
            if !p.is_finite() || !r.is_finite() {
                continue;
            }
            let (dx, dy) = (p.x - axis.0, p.y - axis.1);
            let (s, off) = (dx * c + dy * sn, dy * c - dx * sn);
            if off.abs() > slab_half_width {
                continue;
            }
            let top = p.z + r - base_z;
            // Absurdly far particles land in an extreme bin, harmlessly: clamped well inside i64,
            // so differences of bin numbers cannot overflow.
            const FAR: f64 = (1u64 << 40) as f64;
            let k = (s / bin_width).floor().clamp(-FAR, FAR) as i64;
            let e = bins.entry(k).or_insert(f64::NEG_INFINITY);
            *e = e.max(top);
        }
    }
    Profile {
        plane,
        bin_width,
        points: bins
            .into_iter()
            .map(|(bin, top)| ProfilePoint {
                bin,
                s: (bin as f64 + 0.5) * bin_width,
                top,
            })
            .collect(),
    }
}

/// A straight-line fit top = intercept + slope·s to a flank.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LineFit {
    /// Slope (dimensionless).
    pub slope: f64,
    /// Height at the heap axis s = 0 (m).
    pub intercept: f64,
    /// Coefficient of determination; 0 by convention when the fitted heights do not vary.
    pub r2: f64,
    /// atan(|slope|) in degrees: the flank's angle of repose.
    pub angle_deg: f64,
}

/// One flank of a profile: where it runs and the line fitted to it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlankFit {
    /// The profile's plane.
    pub plane: ProfilePlane,
    /// The side of the apex.
    pub side: FlankSide,
    /// Abscissa of the apex bin centre (m).
    pub apex_s: f64,
    /// Height of the apex bin (m).
    pub apex_top: f64,
    /// Abscissa of the toe bin centre (m).
    pub toe_s: f64,
    /// Occupied bins between apex and toe, both included.
    pub flank_points: usize,
    /// Bins used by the fit (the ends excluded).
    pub points: usize,
    /// The fit; `None` with fewer than three bins to fit.
    pub line: Option<LineFit>,
}

impl FlankFit {
    /// Distance from the axis to where the flank meets the plate (m): the root of the fitted line
    /// (the base of the fitted cone), or, without a sloping fit on the flank's side, the outer edge
    /// of the toe bin (`bin_width` wide).
    pub fn base_distance(&self, bin_width: f64) -> f64 {
        let toe = self.toe_s.abs() + 0.5 * bin_width;
        match self.line {
            Some(l) if l.slope.abs() > 1e-3 => {
                let root = -l.intercept / l.slope;
                let outward = match self.side {
                    FlankSide::Negative => root < self.apex_s,
                    FlankSide::Positive => root > self.apex_s,
                };
                if outward && root.is_finite() {
                    root.abs()
                } else {
                    toe
                }
            }
            _ => toe,
        }
    }
}

/// Delimits the flank of `profile` on `side` of its apex (the highest bin; the one nearest the
/// axis among equal ones) and fits a line to it, leaving out the end shares of `opts`. The flank
/// runs outward from the apex up to a gap of more than `opts.max_gap_bins` empty bins; its toe is
/// the last bin higher than `toe_height` (the whole run when the apex is not higher: a flat
/// layer). `None` if the profile is empty.
pub fn fit_flank(profile: &Profile, side: FlankSide, toe_height: f64, opts: &FitOptions) -> Option<FlankFit> {
    let pts = &profile.points;
    let apex = pts
        .iter()
        .enumerate()
        .max_by(|(_, a), (_, b)| a.top.total_cmp(&b.top).then(b.s.abs().total_cmp(&a.s.abs())))?
        .0;
    // Walk outward from the apex until a gap of more than max_gap_bins empty bins.
    let mut flank = vec![pts[apex]];
    let step = |i: usize| -> Option<usize> {
        match side {
            FlankSide::Negative => i.checked_sub(1),
            FlankSide::Positive => (i + 1 < pts.len()).then_some(i + 1),
        }
    };
    let mut i = apex;
    while let Some(j) = step(i) {
        let gap = (pts[j].bin - pts[i].bin).unsigned_abs().saturating_sub(1);
        if gap > opts.max_gap_bins as u64 {
            break;
        }
        flank.push(pts[j]);
        i = j;
    }
    // Cut the one-layer skirt beyond the last bin above the toe height (the apex is always kept).
    if pts[apex].top > toe_height {
        let last = flank.iter().rposition(|p| p.top > toe_height).unwrap_or(0);
        flank.truncate(last + 1);
    }
    let (a, t) = (pts[apex], *flank.last().unwrap_or(&pts[apex]));
    let length = (t.s - a.s).abs();
    let (lo, hi) = (opts.apex_exclusion * length, (1.0 - opts.toe_exclusion) * length);
    // A hair of tolerance keeps bins that sit exactly on a window end.
    let tol = 1e-9 * profile.bin_width;
    let window: Vec<ProfilePoint> = flank
        .iter()
        .copied()
        .filter(|p| {
            let d = (p.s - a.s).abs();
            d >= lo - tol && d <= hi + tol
        })
        .collect();
    let line = line_fit(&window);
    Some(FlankFit {
        plane: profile.plane,
        side,
        apex_s: a.s,
        apex_top: a.top,
        toe_s: t.s,
        flank_points: flank.len(),
        points: window.len(),
        line,
    })
}

/// Least-squares line through the points (the DOE module's OLS with the model top = b0 + b1·s).
fn line_fit(pts: &[ProfilePoint]) -> Option<LineFit> {
    if pts.len() < 3 {
        return None;
    }
    let runs: Vec<Vec<f64>> = pts.iter().map(|p| vec![p.s]).collect();
    let y: Vec<f64> = pts.iter().map(|p| p.top).collect();
    let f = fit(&runs, &y, &Model::linear(1)).ok()?;
    let (intercept, slope) = (f.coefficients[0].estimate, f.coefficients[1].estimate);
    Some(LineFit {
        slope,
        intercept,
        r2: f.stats.r_squared.unwrap_or(0.0),
        angle_deg: slope.abs().atan().to_degrees(),
    })
}

/// A warning about a run or its heap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ReposeWarning {
    /// A flank is not a straight cone generator: its fit has a poor R², or its line extended to
    /// the axis passes well above the heap (a flat top).
    NonConical {
        /// The profile plane.
        plane: ProfilePlane,
        /// The flank.
        side: FlankSide,
        /// The fit's R² (`None` if it could not be fitted).
        r2: Option<f64>,
        /// (line height at the axis − heap height) / heap height.
        apex_excess: Option<f64>,
    },
    /// A flank had fewer than three bins to fit; it is left out of the mean.
    FitFailed {
        /// The profile plane.
        plane: ProfilePlane,
        /// The flank.
        side: FlankSide,
        /// Bins in the fit window.
        points: usize,
    },
    /// The fitted flank angles spread widely (an asymmetric or irregular heap).
    FlankSpread {
        /// Smallest flank angle (degrees).
        min_deg: f64,
        /// Largest flank angle (degrees).
        max_deg: f64,
    },
    /// The column did not collapse into a heap (a cohesive column standing where the tube was).
    ColumnStanding {
        /// Heap height (m).
        heap_height: f64,
        /// Share of the particles still within the tube's radius of the axis.
        footprint_share: f64,
    },
    /// Particles fell off the plate and were removed.
    ParticlesLost {
        /// How many.
        count: usize,
    },
    /// A settling phase hit its time limit above the kinetic-energy threshold.
    NotSettled {
        /// `fill` or `heap`.
        phase: String,
        /// Mean kinetic energy per particle at the end (J).
        ke_per_particle: f64,
        /// The threshold (J).
        threshold: f64,
    },
    /// The tube reached `max_lift_height` with material still at its rim.
    CylinderNotCleared {
        /// The lift (m).
        lift_height: f64,
    },
    /// The fill could not reach the fill height (the tube filled up or no particle could be placed).
    FillShort {
        /// The settled bed's highest particle top before striking off (m).
        reached: f64,
    },
}

impl fmt::Display for ReposeWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReposeWarning::NonConical {
                plane,
                side,
                r2,
                apex_excess,
            } => write!(
                f,
                "heap not conical: flank {plane}/{side:?} R² = {}, line above the apex by {}",
                r2.map_or("n/a".into(), |v| format!("{v:.3}")),
                apex_excess.map_or("n/a".into(), |v| format!("{:.0} %", 100.0 * v))
            ),
            ReposeWarning::FitFailed { plane, side, points } => {
                write!(f, "flank {plane}/{side:?} has only {points} bins to fit; left out")
            }
            ReposeWarning::FlankSpread { min_deg, max_deg } => {
                write!(f, "flank angles spread from {min_deg:.1}° to {max_deg:.1}°")
            }
            ReposeWarning::ColumnStanding {
                heap_height,
                footprint_share,
            } => write!(
                f,
                "the column did not collapse (height {:.1} mm, {:.0} % of the particles on the tube's footprint)",
                heap_height * 1e3,
                footprint_share * 100.0
            ),
            ReposeWarning::ParticlesLost { count } => write!(f, "{count} particles fell off the plate"),
            ReposeWarning::NotSettled {
                phase,
                ke_per_particle,
                threshold,
            } => write!(
                f,
                "{phase} did not settle: kinetic energy {ke_per_particle:.3e} J per particle > {threshold:.3e} J"
            ),
            ReposeWarning::CylinderNotCleared { lift_height } => write!(
                f,
                "material still reaches the tube after lifting it {:.1} mm",
                lift_height * 1e3
            ),
            ReposeWarning::FillShort { reached } => {
                write!(f, "the fill reached only {:.1} mm before striking off", reached * 1e3)
            }
        }
    }
}

/// What [`measure_heap`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeapMeasurement {
    /// Mean of the fitted flank angles (degrees).
    pub angle_deg: f64,
    /// The flanks, negative then positive side of each plane in turn (for the study's two planes:
    /// x–z −, x–z +, y–z −, y–z +).
    pub flanks: Vec<FlankFit>,
    /// One profile per plane (for the study's two: x–z, y–z).
    pub profiles: Vec<Profile>,
    /// Highest particle top above the plate (m).
    pub heap_height: f64,
    /// Mean over the flanks of [`FlankFit::base_distance`] (m).
    pub base_radius: f64,
    /// Non-conical flanks, failed fits, spread between flanks.
    pub warnings: Vec<ReposeWarning>,
}

/// Measures the heap of spheres (`positions`, `radii`) around the vertical axis at `axis` = (x, y)
/// on the plate at `base_z`: the profiles of `opts.planes`, their flank fits, the mean angle and the
/// warnings of [`FitOptions`]. An error if no flank can be fitted.
pub fn measure_heap(
    positions: &[Vec3],
    radii: &[f64],
    axis: (f64, f64),
    base_z: f64,
    opts: &MeasureOptions,
) -> Result<HeapMeasurement, ReposeError> {
    opts.validate("measure")?;
    let heap_height = positions
        .iter()
        .zip(radii)
        .filter(|(p, r)| p.is_finite() && r.is_finite())
        .map(|(p, r)| p.z + r - base_z)
        .fold(f64::NEG_INFINITY, f64::max);
    if !heap_height.is_finite() {
        return Err(ReposeError::Unmeasurable {
            reason: "no particles".into(),
        });
    }
    let profiles: Vec<Profile> = ProfilePlane::evenly_spaced(opts.planes)
        .into_iter()
        .map(|pl| surface_profile(positions, radii, axis, base_z, pl, opts.bin_width, opts.slab_half_width))
        .collect();
    let mut flanks = Vec::with_capacity(2 * profiles.len());
    for p in &profiles {
        for side in [FlankSide::Negative, FlankSide::Positive] {
            flanks.extend(fit_flank(p, side, opts.toe_height, &opts.fit));
        }
    }
    let mut warnings = Vec::new();
    let mut angles = Vec::with_capacity(flanks.len());
    for fl in &flanks {
        match fl.line {
            None => warnings.push(ReposeWarning::FitFailed {
                plane: fl.plane,
                side: fl.side,
                points: fl.points,
            }),
            Some(l) => {
                angles.push(l.angle_deg);
                let excess = (l.intercept - heap_height) / heap_height;
                if l.r2 < opts.fit.min_r2 || excess > opts.fit.max_apex_excess {
                    warnings.push(ReposeWarning::NonConical {
                        plane: fl.plane,
                        side: fl.side,
                        r2: Some(l.r2),
                        apex_excess: Some(excess),
                    });
                }
            }
        }
    }
    if angles.is_empty() {
        return Err(ReposeError::Unmeasurable {
            reason: format!(
                "no flank has three bins to fit ({} flanks, heap height {:.2e} m)",
                flanks.len(),
                heap_height
            ),
        });
    }
    let (min, max) = angles
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    if max - min > opts.fit.max_flank_spread_deg {
        warnings.push(ReposeWarning::FlankSpread {
            min_deg: min,
            max_deg: max,
        });
    }
    let base_radius = flanks.iter().map(|f| f.base_distance(opts.bin_width)).sum::<f64>() / flanks.len() as f64;
    Ok(HeapMeasurement {
        angle_deg: angles.iter().sum::<f64>() / angles.len() as f64,
        flanks,
        profiles,
        heap_height,
        base_radius,
        warnings,
    })
}

/// The outcome of a repose test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReposeResult {
    /// Static angle of repose: the mean of the fitted flank angles (degrees).
    pub angle_deg: f64,
    /// The flanks (for the study's two planes x–z −, x–z +, y–z −, y–z +) with their fits, R² and
    /// bin counts.
    pub flanks: Vec<FlankFit>,
    /// One profile per plane (for the study's two: x–z, y–z; for the report).
    pub profiles: Vec<Profile>,
    /// Heap height above the plate (m).
    pub heap_height: f64,
    /// Heap base radius, the mean of [`FlankFit::base_distance`] (m).
    pub base_radius: f64,
    /// Particles in the heap at the end.
    pub particles: usize,
    /// Particles that fell off the plate.
    pub particles_lost: usize,
    /// Solid fraction of the struck-off fill before the lift.
    pub fill_solid_fraction: f64,
    /// How far the tube was lifted (m).
    pub lift_height: f64,
    /// Simulated time (s).
    pub simulated_time: f64,
    /// Steps taken.
    pub steps: u64,
    /// The time step (s).
    pub time_step: f64,
    /// Wall-clock time of the run (s).
    pub wall_time_s: f64,
    /// Everything suspicious about the run and the heap.
    pub warnings: Vec<ReposeWarning>,
}

impl ReposeResult {
    /// Smallest R² of the fitted flanks (`None` if none was fitted).
    pub fn min_r2(&self) -> Option<f64> {
        self.flanks
            .iter()
            .filter_map(|f| f.line.map(|l| l.r2))
            .min_by(|a, b| a.total_cmp(b))
    }
}

/// The running scene: simulation, tube index and the settling bookkeeping.
struct Run {
    sim: Simulation,
    tube: usize,
    check_steps: u64,
    /// Kinetic energy per particle below which the bed is settled (J).
    threshold: f64,
    plate_min: Vec3,
    plate_max: Vec3,
    lost: usize,
}

impl Run {
    /// Mean translational kinetic energy per free particle (J). Rotation is left out on purpose:
    /// without friction a sphere keeps its spin for ever (nothing can brake it), yet a spinning
    /// sphere at rest does not change the heap.
    fn ke_per_particle(&self) -> f64 {
        let p = self.sim.particles();
        let (mut e, mut n) = (0.0, 0usize);
        for (v, &im) in p.velocities().iter().zip(p.inv_masses()) {
            if im > 0.0 {
                e += 0.5 * v.norm2() / im;
                n += 1;
            }
        }
        if n == 0 {
            0.0
        } else {
            e / n as f64
        }
    }

    fn max_top(&self) -> f64 {
        let p = self.sim.particles();
        p.positions()
            .iter()
            .zip(p.radii())
            .map(|(x, r)| x.z + r)
            .fold(0.0, f64::max)
    }

    /// One check interval of steps, then the particles off the plate are removed.
    fn advance(&mut self) -> Result<(), SimError> {
        self.sim.run(self.check_steps)?;
        self.lost += generate::remove_escaped(&mut self.sim, self.plate_min, self.plate_max).len();
        Ok(())
    }

    /// Runs until settled (after at least `min_time`) or `max_time`; returns whether it settled
    /// and the final kinetic energy per particle.
    fn settle(&mut self, min_time: f64, max_time: f64) -> Result<(bool, f64), SimError> {
        let t0 = self.sim.time();
        loop {
            self.advance()?;
            let e = self.ke_per_particle();
            let elapsed = self.sim.time() - t0;
            if elapsed >= min_time && e < self.threshold {
                return Ok((true, e));
            }
            if elapsed >= max_time {
                return Ok((false, e));
            }
        }
    }
}

/// Runs the angle-of-repose test: builds the scene, fills and settles the tube, lifts it, lets the
/// heap settle and measures it ([`measure_heap`] about the tube axis).
pub fn run_repose(test: &ReposeTest) -> Result<ReposeResult, ReposeError> {
    test.validate()?;
    let clock = Instant::now();
    let mut warnings = Vec::new();

    let mut mats = MaterialTable::new();
    let soil: MaterialId = mats.add(test.particle.material("soil"))?;
    let steel = mats.add(test.steel.material("steel"))?;
    mats.set_interaction(soil, soil, test.soil_soil.interaction())?;
    mats.set_interaction(soil, steel, test.soil_steel.interaction())?;
    let rolling = match test.rolling_viscous_damping {
        None => RollingModel::ConstantTorque,
        Some(viscous_damping) => RollingModel::Epsd { viscous_damping },
    };
    let options = SimOptions {
        time_step: TimeStep::RayleighFraction(test.rayleigh_fraction),
        contact: ContactOptions {
            rolling,
            ..ContactOptions::default()
        },
        threads: test.threads,
        // The heap flows the whole run (filling, then the lift): a skin of half the largest radius
        // rebuilds the pair list less often than the default fifth, for about 3 % less time at the
        // study's geometry (0.2 r: 18.5 / 18.7 s; 0.4 r: 17.8; 0.5 r: 18.0; 0.6 r: 17.6 / 17.9;
        // 0.8 r: 18.6; one run each, 0.4–0.6 r alike), the same bits (the lists are sorted).
        neighbour_skin: Some(0.5 * test.radii().max_radius()),
        ..SimOptions::default()
    };
    let g = options.gravity.norm();
    let mut sim = Simulation::new(mats, options)?;
    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), steel)?)?;
    let a = 0.5 * test.cylinder_inner_diameter;
    let tube = sim.add_wall(Wall::cylinder(
        Vec3::ZERO,
        Vec3::new(0.0, 0.0, 1.0),
        a,
        test.cylinder_height,
        CylinderSide::Inside,
        steel,
    )?)?;

    let radii = test.radii();
    let r_mean = radii.mean();
    let m_mean = test.particle.density * 4.0 / 3.0 * PI * r_mean.powi(3);
    let w = test.plate_half_width;
    let z_far = 10.0 * (test.cylinder_height + test.max_lift_height);
    let mut run = Run {
        sim,
        tube,
        check_steps: 1,
        threshold: test.settle_ke_ratio * m_mean * g * r_mean,
        plate_min: Vec3::new(-w, -w, -z_far),
        plate_max: Vec3::new(w, w, z_far),
        lost: 0,
    };

    // Fill: loose layers above the bed until the tube would be overfilled, each settled.
    let target = OVERFILL_SOLID_FRACTION * PI * a * a * test.fill_height;
    let r_max = radii.max_radius();
    let mut inserted = 0.0;
    let mut layer = 0;
    while inserted < target && layer < MAX_FILL_LAYERS {
        let z0 = run.max_top();
        let z1 = (z0 + test.fill_layer_thickness).min(test.cylinder_height);
        if z1 - z0 < 2.0 * r_max {
            break;
        }
        let slab = PI * a * a * (z1 - z0);
        let phi = test.fill_insert_fraction.min((target - inserted) / slab);
        let region = Region::Cylinder {
            center_x: 0.0,
            center_y: 0.0,
            radius: a,
            z_min: z0,
            z_max: z1,
        };
        let fill = Fill::new(region, radii.clone(), soil, phi, test.seed.wrapping_add(layer as u64));
        let report = generate::fill(&mut run.sim, &fill)?;
        if report.inserted == 0 {
            break;
        }
        inserted += report.solid_fraction * slab;
        layer += 1;
        if layer == 1 {
            // The step is known once there are particles.
            let dt = run.sim.time_step()?;
            run.check_steps = ((test.settle_check_interval / dt).ceil() as u64).max(1);
        }
        // Layers that do not settle in time are caught by the final settling after striking off.
        run.settle(test.settle_min_time, test.fill_settle_max_time)?;
    }
    let reached = run.max_top();
    if reached < test.fill_height {
        warnings.push(ReposeWarning::FillShort { reached });
    }
    // Strike off level at the fill height, then let the bed come to rest again.
    let h = test.fill_height;
    {
        let p = run.sim.particles();
        let keep: std::collections::HashSet<u32> = p
            .ids()
            .iter()
            .zip(p.positions().iter().zip(p.radii()))
            .filter(|(_, (x, r))| x.z + **r <= h)
            .map(|(id, _)| *id)
            .collect();
        run.sim.retain_particles(|id, _| keep.contains(&id));
    }
    if run.sim.particles().is_empty() {
        return Err(ReposeError::Unmeasurable {
            reason: "no particle below the fill height after filling".into(),
        });
    }
    let fill_settled = run.settle(test.settle_min_time, test.fill_settle_max_time)?;
    if !fill_settled.0 {
        warnings.push(ReposeWarning::NotSettled {
            phase: "fill".into(),
            ke_per_particle: fill_settled.1,
            threshold: run.threshold,
        });
    }
    let fill_volume: f64 = run
        .sim
        .particles()
        .radii()
        .iter()
        .map(|r| 4.0 / 3.0 * PI * r.powi(3))
        .sum();
    let fill_solid_fraction = fill_volume / (PI * a * a * h);

    // Lift until the bottom rim clears the material by the clearance.
    let clearance = test.lift_clearance_diameters * 2.0 * r_mean;
    let lift_start = run.sim.walls()[tube].origin().z;
    if let Some(wall) = run.sim.wall_mut(tube) {
        wall.velocity = Vec3::new(0.0, 0.0, test.lift_speed);
    }
    let lift_height = loop {
        run.advance()?;
        let lifted = run.sim.walls()[run.tube].origin().z - lift_start;
        if lift_start + lifted >= run.max_top() + clearance {
            break lifted;
        }
        if lifted >= test.max_lift_height {
            warnings.push(ReposeWarning::CylinderNotCleared { lift_height: lifted });
            break lifted;
        }
    };
    if let Some(wall) = run.sim.wall_mut(tube) {
        wall.velocity = Vec3::ZERO;
    }
    // Out of reach now; disabled, it costs nothing (and anything stuck to it falls).
    run.sim.set_wall_enabled(tube, false);
    let (settled, ke) = run.settle(test.settle_min_time, test.settle_max_time)?;
    if !settled {
        warnings.push(ReposeWarning::NotSettled {
            phase: "heap".into(),
            ke_per_particle: ke,
            threshold: run.threshold,
        });
    }

    let p = run.sim.particles();
    let m = measure_heap(p.positions(), p.radii(), (0.0, 0.0), 0.0, &test.measure_options())?;
    warnings.extend(m.warnings);
    // A column that kept most of its height with nine tenths of its particles still on the tube's
    // footprint did not collapse (a full cone of the same volume has R ≥ √3·a and holds at most
    // 3(a/R)² − 2(a/R)³ ≤ 62 % of its volume within r ≤ a).
    let p = run.sim.particles();
    let on_footprint = p
        .positions()
        .iter()
        .zip(p.radii())
        .filter(|(x, r)| x.x.hypot(x.y) <= a + **r)
        .count();
    if m.heap_height > 0.8 * h && on_footprint as f64 > 0.9 * p.len() as f64 {
        warnings.push(ReposeWarning::ColumnStanding {
            heap_height: m.heap_height,
            footprint_share: on_footprint as f64 / p.len() as f64,
        });
    }
    if run.lost > 0 {
        warnings.push(ReposeWarning::ParticlesLost { count: run.lost });
    }
    let time_step = run.sim.time_step()?;
    Ok(ReposeResult {
        angle_deg: m.angle_deg,
        flanks: m.flanks,
        profiles: m.profiles,
        heap_height: m.heap_height,
        base_radius: m.base_radius,
        particles: run.sim.particles().len(),
        particles_lost: run.lost,
        fill_solid_fraction,
        lift_height,
        simulated_time: run.sim.time(),
        steps: run.sim.step_count(),
        time_step,
        wall_time_s: clock.elapsed().as_secs_f64(),
        warnings,
    })
}
