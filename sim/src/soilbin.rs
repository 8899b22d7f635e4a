//! The soil bin (issue 5): a bed of bonded JKR soil and a digging shovel driven through it at a
//! prescribed speed and depth, with the draft (horizontal), vertical and lateral force traces.
//!
//! The procedure, in simulated time:
//! 1. **Bed, layer by layer** ([`SoilBin::layers`]): each layer's soil (the mass that fills its
//!    share of the depth at its target bulk density) is inserted loose above the bed, settles under
//!    gravity, and is pressed by a lid to its target height, as a soil bin is prepared by layered
//!    compaction. The target is [`SoilBin::bulk_density`], or rising linearly with depth to
//!    [`SoilBin::bulk_density_bottom`] at the floor. The achieved density profile is measured and
//!    reported (the compacted soil springs back a little when the lid is lifted).
//! 2. **Bonds** form at [`SoilBin::bond_time`] (the study: 1 s) between touching particles; the
//!    preparation must be over by then. Until then the step is the Rayleigh rule's; from the
//!    bonds on, at most a twentieth of their period, which is several times shorter for stiff
//!    bonds ([`SoilBinResult::bed_time_step`], [`SoilBinResult::time_step`]).
//! 3. **The cut**: the front gate is removed and the tool, waiting outside the bed with its cutting
//!    edge at the working depth, moves at the prescribed speed (and depth) profile. The force of
//!    the soil on the tool is averaged over each [`SoilBin::record_interval`].
//!
//! Geometry (x along travel, z up, floor at z = 0, the bed from x = 0 to [`SoilBin::length`] and
//! y = 0 to [`SoilBin::width`]). With [`SoilBin::periodic_sides`] the y boundaries are periodic
//! and the bed is a slice of a wider one; a blade spanning the slice then stands for the middle of
//! a wide blade, and forces scale with width: draft per metre = slice draft / slice width, and
//! the draft of a blade of width W is that times W ([`SoilBinResult::draft_per_width`],
//! [`SoilBin::report_width`]). This leaves out the blade's edge effects (side crescents of a
//! narrow tool, which add roughly the Godwin–O'Dogherty `d (m − (m−1)/3)` of effective width); a
//! narrow tool is simulated at full width with side walls instead.
//!
//! The draft is the force of the soil on the tool opposing the travel, −Fx, in N. The steady
//! mean is taken over the samples after the cutting edge has travelled [`SoilBin::steady_after`]
//! into the bed.

use std::f64::consts::PI;
use std::fmt;
use std::path::PathBuf;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::calibrate::ucs::{
    column_top, move_plane_ticking, run_for_ticking, run_ticking, time_steps, UcsBond, UcsInteraction, UcsMaterial,
};
use crate::error::{check, SimError};
use crate::generate::{self, Fill, RadiusDistribution, Region};
use crate::geometry::{Plane, Wall};
use crate::material::{MaterialId, MaterialTable};
use crate::mesh::Mesh;
use crate::output::OutputError;
use crate::periodic::Periodic;
use crate::sim::{SimOptions, Simulation, TimeStep};
use crate::vec3::Vec3;

mod checkpoint;
pub mod shear;
pub use checkpoint::{Checkpointing, ResumableRun, RunEnd, RunPoint};

/// The soil bin: bed, soil, tool and motion. Every field has a default (those of
/// [`SoilBin::coarse`]), so a TOML file names only what it changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SoilBin {
    /// Bed length along the travel (m).
    pub length: f64,
    /// Bed width (m): the slice width with periodic sides, else the bin width between side walls.
    pub width: f64,
    /// Periodic side boundaries (a slice of a wide bed) instead of steel side walls.
    pub periodic_sides: bool,
    /// Bed depth (m).
    pub depth: f64,
    /// Mean sphere radius (m).
    pub particle_radius: f64,
    /// Relative half-width of a uniform radius spread, in [0, 0.5).
    pub radius_spread: f64,
    /// Soil particle material (G, ν, ρ).
    pub soil: UcsMaterial,
    /// Tool and bin material.
    pub steel: UcsMaterial,
    /// Soil–soil contact (the calibrated JKR parameters of the moisture simulated).
    pub soil_soil: UcsInteraction,
    /// Soil–steel contact.
    pub soil_steel: UcsInteraction,
    /// Soil–soil bonds; `None` for an unbonded bed.
    pub bond: Option<UcsBond>,
    /// Bond formation time (s); the bed preparation must be over by then.
    pub bond_time: f64,
    /// Thickness of the bed's base held fixed once the bonds have formed (m), ≥ 0: the
    /// particles whose centres lie this close to the floor stand for the subsoil a field's soil
    /// is continuous with, so a strongly bonded bed cannot be lifted or tilted as one block by
    /// the tool; 0 leaves the bed free on the floor. It must stay a particle diameter below the
    /// deepest cut.
    pub fixed_base: f64,
    /// Target bulk density (kg/m³): of the whole bed, or at its surface with `bulk_density_bottom`.
    pub bulk_density: f64,
    /// Target bulk density at the floor (kg/m³), linear in depth from `bulk_density` at the
    /// surface; `None` for a uniform bed.
    pub bulk_density_bottom: Option<f64>,
    /// Layers the bed is built and compacted in, ≥ 1.
    pub layers: usize,
    /// Solid fraction of the loose insertion, in (0, 0.35].
    pub fill_solid_fraction: f64,
    /// Settling of each inserted layer before its compaction (s), ≥ 0.
    pub layer_settle_time: f64,
    /// Lid speed during compaction (m/s), > 0.
    pub compaction_speed: f64,
    /// Lid hold at the target height (s), ≥ 0.
    pub compaction_hold: f64,
    /// The tool.
    pub tool: Tool,
    /// Travel speed (m/s), > 0 (the profile's when it is given).
    pub speed: f64,
    /// Depth of the cutting edge below the bed surface (m), > 0.
    pub working_depth: f64,
    /// Optional speed and depth profile against time since the cut started (piecewise linear,
    /// held beyond its ends); replaces `speed` and `working_depth` when not empty.
    pub profile: Vec<ProfilePoint>,
    /// Duration of the cut (s), > 0.
    pub travel_time: f64,
    /// Where the cutting edge starts (m along x; < 0 is outside the bed); `None` puts the whole
    /// tool one particle diameter in front of the bed.
    pub start_x: Option<f64>,
    /// Edge travel into the bed after which the draft counts as steady (m); `None` uses the
    /// blade's horizontal length plus the working depth.
    pub steady_after: Option<f64>,
    /// Force averaging and sampling interval (s), > 0.
    pub record_interval: f64,
    /// Width the draft is scaled to in [`SoilBinResult::draft_scaled`] (m); `None` = the tool's.
    pub report_width: Option<f64>,
    /// Time step as a fraction of the Rayleigh time, in (0, 1]; at most the bond period / 20
    /// (reference §3.5), which stiff bonds make the shorter.
    pub rayleigh_fraction: f64,
    /// Engine threads (0 = all cores).
    pub threads: usize,
    /// Seed of the particle generator.
    pub seed: u64,
}

/// One point of the motion profile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfilePoint {
    /// Time since the cut started (s).
    pub time: f64,
    /// Travel speed (m/s), ≥ 0.
    pub speed: f64,
    /// Depth of the cutting edge below the surface (m), ≥ 0.
    pub depth: f64,
}

/// The digging shovel: a flat blade at a rake angle behind its cutting edge, with an optional
/// vertical shank at its back, or a mesh from STL.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Tool {
    /// Blade width (m); `None` spans the bed width (one particle radius beyond each side, so a
    /// periodic slice meets a face at its seam, not an edge).
    pub width: Option<f64>,
    /// Blade length from the cutting edge up the face (m), > 0.
    pub length: f64,
    /// Rake angle, face to horizontal (degrees), in (0, 90].
    pub rake_angle_deg: f64,
    /// Vertical shank at the blade's back: its width (m); `None` for none.
    pub shank_width: Option<f64>,
    /// An STL mesh instead of the parametric blade, in the tool frame (cutting edge's middle at the
    /// origin, x along the travel, z up), in metres after `stl_scale`.
    pub stl: Option<PathBuf>,
    /// Scale applied to the STL coordinates (0.001 for a file in mm).
    pub stl_scale: f64,
}

impl Default for Tool {
    fn default() -> Self {
        Tool {
            width: None,
            length: 0.10,
            rake_angle_deg: 20.0,
            shank_width: None,
            stl: None,
            stl_scale: 1.0,
        }
    }
}

impl Default for SoilBin {
    fn default() -> Self {
        SoilBin::coarse()
    }
}

/// One recorded sample of the cut.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ToolSample {
    /// Time since the cut started (s).
    pub time: f64,
    /// Cutting-edge position along x (m).
    pub edge_x: f64,
    /// Cutting-edge depth below the bed surface (m).
    pub depth: f64,
    /// Travel speed (m/s).
    pub speed: f64,
    /// Draft −Fx (N).
    pub draft: f64,
    /// Vertical force Fz on the tool (N; > 0 lifts it).
    pub vertical: f64,
    /// Lateral force Fy (N).
    pub lateral: f64,
    /// Intact bonds.
    pub bonds_intact: usize,
}

/// What the soil bin measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SoilBinResult {
    /// The trace of the cut.
    pub samples: Vec<ToolSample>,
    /// Mean draft over the steady part (N).
    pub mean_draft: f64,
    /// Standard deviation of the draft over the steady part (N).
    pub draft_std: f64,
    /// Mean vertical force over the steady part (N).
    pub mean_vertical: f64,
    /// Samples in the steady part.
    pub steady_samples: usize,
    /// Where the steady part starts: samples with the edge at or past this x (m).
    pub steady_after_x: f64,
    /// Width of the simulated tool (m).
    pub tool_width: f64,
    /// Mean draft per metre of tool width (N/m).
    pub draft_per_width: f64,
    /// Mean draft scaled to [`SoilBin::report_width`] (N).
    pub draft_scaled: f64,
    /// The width it is scaled to (m).
    pub report_width: f64,
    /// Soil particles.
    pub particles: usize,
    /// Bonds formed.
    pub bonds_formed: usize,
    /// Particles of the fixed base (`fixed_base`).
    pub fixed_particles: usize,
    /// Bonds intact at the end.
    pub bonds_intact_end: usize,
    /// Bed surface height before the cut (m): of a uniform bed at the interior's solid fraction.
    pub surface_z: f64,
    /// Bulk density before the cut in four equal slabs from the surface down (kg/m³).
    pub bulk_density_profile: Vec<f64>,
    /// Time step of the bonded bed and the cut (s).
    pub time_step: f64,
    /// Time step of the bed's preparation, before the bonds (s): the Rayleigh rule's, longer
    /// than [`SoilBinResult::time_step`] when the bond period caps that.
    pub bed_time_step: f64,
    /// Steps in all.
    pub steps: u64,
    /// Steps of the cut alone.
    pub cut_steps: u64,
    /// Wall time (s).
    pub wall_time_s: f64,
    /// What looked wrong.
    pub warnings: Vec<String>,
}

impl SoilBinResult {
    /// The samples of the steady part (the cutting edge at or past [`Self::steady_after_x`]).
    pub fn steady(&self) -> impl Iterator<Item = &ToolSample> + '_ {
        steady_part(&self.samples, self.steady_after_x)
    }

    /// A force on the simulated tool scaled to [`Self::report_width`] (per unit width, N).
    pub fn scaled(&self, force: f64) -> f64 {
        force / self.tool_width * self.report_width
    }
}

/// The samples of `samples` with the edge at or past `x`.
fn steady_part(samples: &[ToolSample], x: f64) -> impl Iterator<Item = &ToolSample> + '_ {
    samples.iter().filter(move |s| s.edge_x >= x)
}

/// Why a soil-bin run failed.
#[derive(Debug)]
pub enum SoilBinError {
    /// Bad input (the field is named) or an engine error.
    Sim(SimError),
    /// The STL tool could not be loaded.
    Stl(String),
    /// An output (a frame) could not be written.
    Output(OutputError),
    /// A soil-bin checkpoint could not be used.
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The bed was not ready when the bonds formed.
    PreparationTooLong {
        /// Time the preparation ended (s).
        ended: f64,
        /// The bond formation time (s).
        bond_time: f64,
    },
}

impl fmt::Display for SoilBinError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SoilBinError::Sim(e) => write!(f, "{e}"),
            SoilBinError::Stl(e) => write!(f, "soilbin.tool.stl: {e}"),
            SoilBinError::Output(e) => write!(f, "{e}"),
            SoilBinError::Checkpoint { path, reason } => write!(f, "{}: {reason}", path.display()),
            SoilBinError::PreparationTooLong { ended, bond_time } => write!(
                f,
                "soilbin.bond_time = {bond_time} s: the bed preparation ended at {ended:.3} s; raise bond_time \
                 or shorten layer_settle_time / compaction_hold"
            ),
        }
    }
}

impl std::error::Error for SoilBinError {}

impl From<SimError> for SoilBinError {
    fn from(e: SimError) -> Self {
        SoilBinError::Sim(e)
    }
}

impl SoilBin {
    /// The reference study's configuration: a 1000 × 1000 × 400 mm bin of 5 mm spheres (its
    /// solid fraction ≈ 0.60 at the particle density of 2500 kg/m³: 1500 kg/m³), bonds at 1.2 s
    /// (the study's 1 s is before our layered compaction of this bed ends, at 1.016 s),
    /// the tool at 0.2 m/s for 6 s. The shovel's geometry is not given by the study: a 0.30 m
    /// blade, 0.15 m long at 20° with a 40 mm shank, 0.15 m deep (the analytic surrogate's).
    /// 0.2 m/s × 6 s = 1.2 m of travel exceeds the 1 m bin (paper-facts.md), so the edge starts
    /// 0.25 m before the bed and stops 5 cm short of the far wall. About 460 000 particles: a
    /// benchmark, not a test.
    pub fn study() -> Self {
        SoilBin {
            length: 1.0,
            width: 1.0,
            periodic_sides: false,
            depth: 0.4,
            // Two 0.2 m layers. Their preparation ends at 1.016 s (measured 2026-12-24), after the
            // study's 1 s, so the bonds form at 1.2 s: the bed is at rest by then.
            layers: 2,
            layer_settle_time: 0.3,
            bond_time: 1.2,
            tool: Tool {
                width: Some(0.30),
                length: 0.15,
                rake_angle_deg: 20.0,
                shank_width: Some(0.04),
                ..Tool::default()
            },
            working_depth: 0.15,
            travel_time: 6.0,
            start_x: Some(-0.25),
            report_width: Some(0.30),
            ..SoilBin::coarse()
        }
    }

    /// A slice of the study's bed that runs in minutes on two cores: 5 mm spheres in a periodic
    /// slice 60 mm wide, 0.5 m long and 0.16 m deep (about 5 300 particles), a blade 0.08 m long
    /// at 20° spanning the slice, 0.08 m deep at 0.2 m/s for 2 s (0.4 m of travel, the last
    /// 0.16 m steady), the draft scaled to the study preset's 0.30 m blade. Soil: the placeholders of
    /// the calibration's defaults (G = 1e7 Pa as the angle-of-repose calibration, ν = 0.3,
    /// ρ = 2500 kg/m³; e = 0.5, μs = 0.5, μr = 0.1, γ = 0.06 J/m²) until a calibrated set is
    /// applied; bonds Sn = St = 1e9 N/m³, σc = τc = 2e4 Pa, RB = 2.5 mm (representative of the
    /// ranges in the reference §4.2, not calibrated: the study's UCF data are lost). The bottom
    /// 10 mm of the bed (one diameter) is held fixed as the subsoil (`fixed_base`; before
    /// 2026-12-23 the bed was free, and deep cuts in strong bonds lifted it whole).
    pub fn coarse() -> Self {
        SoilBin {
            length: 0.5,
            width: 0.06,
            periodic_sides: true,
            depth: 0.16,
            particle_radius: 0.005,
            radius_spread: 0.0,
            soil: UcsMaterial {
                shear_modulus: 1e7,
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
                surface_energy: 0.06,
            },
            soil_steel: UcsInteraction {
                restitution: 0.5,
                static_friction: 0.5,
                rolling_friction: 0.05,
                surface_energy: 0.0,
            },
            bond: Some(UcsBond {
                normal_stiffness: 1e9,
                shear_stiffness: 1e9,
                critical_normal_stress: 2e4,
                critical_shear_stress: 2e4,
                disk_radius: 2.5e-3,
                contact_radius_scale: 1.05,
            }),
            bond_time: 1.0,
            fixed_base: 0.01,
            bulk_density: 1450.0,
            bulk_density_bottom: None,
            layers: 2,
            fill_solid_fraction: 0.3,
            layer_settle_time: 0.2,
            compaction_speed: 0.2,
            compaction_hold: 0.02,
            tool: Tool {
                length: 0.08,
                ..Tool::default()
            },
            speed: 0.2,
            working_depth: 0.08,
            profile: Vec::new(),
            travel_time: 2.0,
            start_x: None,
            steady_after: None,
            record_interval: 0.01,
            report_width: Some(0.30),
            rayleigh_fraction: 0.2,
            threads: 0,
            seed: 1,
        }
    }

    /// Rejects impossible settings, naming the field.
    pub fn validate(&self) -> Result<(), SimError> {
        let f = |name: &str| {
            let s = format!("soilbin.{name}");
            move || s
        };
        let pos = [
            ("length", self.length, "> 0 m"),
            ("width", self.width, "> 0 m"),
            ("depth", self.depth, "> 0 m"),
            ("particle_radius", self.particle_radius, "> 0 m"),
            ("bond_time", self.bond_time, "> 0 s"),
            ("bulk_density", self.bulk_density, "> 0 kg/m^3"),
            ("compaction_speed", self.compaction_speed, "> 0 m/s"),
            ("speed", self.speed, "> 0 m/s"),
            ("working_depth", self.working_depth, "> 0 m"),
            ("travel_time", self.travel_time, "> 0 s"),
            ("record_interval", self.record_interval, "> 0 s"),
            ("tool.length", self.tool.length, "> 0 m"),
            ("tool.stl_scale", self.tool.stl_scale, "> 0"),
        ];
        for (name, v, expected) in pos {
            check(f(name), v, v > 0.0, expected)?;
        }
        let nonneg = [
            ("layer_settle_time", self.layer_settle_time, ">= 0 s"),
            ("compaction_hold", self.compaction_hold, ">= 0 s"),
            ("fixed_base", self.fixed_base, ">= 0 m"),
        ];
        for (name, v, expected) in nonneg {
            check(f(name), v, v >= 0.0, expected)?;
        }
        check(
            f("radius_spread"),
            self.radius_spread,
            (0.0..0.5).contains(&self.radius_spread),
            "in [0, 0.5)",
        )?;
        check(
            f("fill_solid_fraction"),
            self.fill_solid_fraction,
            self.fill_solid_fraction > 0.0 && self.fill_solid_fraction <= 0.35,
            "in (0, 0.35]",
        )?;
        check(
            f("rayleigh_fraction"),
            self.rayleigh_fraction,
            self.rayleigh_fraction > 0.0 && self.rayleigh_fraction <= 1.0,
            "in (0, 1]",
        )?;
        check(
            f("layers"),
            self.layers as f64,
            (1..=crate::generate::MAX_FILL_LAYERS).contains(&self.layers),
            "in 1..=10000",
        )?;
        // The trace is kept in memory: 10^7 samples is about 700 MB.
        check(
            f("travel_time"),
            self.travel_time,
            self.travel_time / self.record_interval <= 1e7,
            "at most 1e7 record intervals",
        )?;
        check(
            f("tool.rake_angle_deg"),
            self.tool.rake_angle_deg,
            self.tool.rake_angle_deg > 0.0 && self.tool.rake_angle_deg <= 90.0,
            "in (0, 90]",
        )?;
        if let Some(b) = self.bulk_density_bottom {
            check(f("bulk_density_bottom"), b, b > 0.0, "> 0 kg/m^3")?;
        }
        for (name, w) in [
            ("tool.width", self.tool.width),
            ("tool.shank_width", self.tool.shank_width),
        ] {
            if let Some(w) = w {
                check(f(name), w, w > 0.0, "> 0 m")?;
            }
        }
        let dmax = 2.0 * self.particle_radius * (1.0 + self.radius_spread);
        check(
            f("working_depth"),
            self.working_depth,
            self.working_depth < self.depth - dmax,
            "< depth - one particle diameter",
        )?;
        for (k, p) in self.profile.iter().enumerate() {
            check(|| format!("soilbin.profile[{k}].time"), p.time, p.time >= 0.0, ">= 0 s")?;
            check(
                || format!("soilbin.profile[{k}].speed"),
                p.speed,
                p.speed >= 0.0,
                ">= 0 m/s",
            )?;
            check(
                || format!("soilbin.profile[{k}].depth"),
                p.depth,
                p.depth >= 0.0 && p.depth < self.depth - dmax,
                "in [0, depth - one particle diameter)",
            )?;
            if k > 0 && p.time <= self.profile[k - 1].time {
                return Err(SimError::InvalidParameter {
                    field: format!("soilbin.profile[{k}].time"),
                    value: p.time,
                    expected: "increasing",
                });
            }
        }
        check(
            f("fixed_base"),
            self.fixed_base,
            self.fixed_base <= self.depth - self.deepest_cut() - dmax,
            "<= depth - the deepest cut - one particle diameter",
        )?;
        for (name, v, ok, expected) in [
            (
                "start_x",
                self.start_x,
                self.start_x.is_none_or(|x| x < self.length),
                "finite and < length",
            ),
            (
                "steady_after",
                self.steady_after,
                self.steady_after.is_none_or(|x| x >= 0.0),
                ">= 0 m",
            ),
            (
                "report_width",
                self.report_width,
                self.report_width.is_none_or(|x| x > 0.0),
                "> 0 m",
            ),
        ] {
            if let Some(v) = v {
                check(f(name), v, ok, expected)?;
            }
        }
        if self.periodic_sides {
            // Three neighbour cells of 2 R_max plus skin and the JKR gap (the engine's own check,
            // with a margin for the gap), named as the user wrote it.
            check(
                f("width"),
                self.width,
                self.width >= 3.6 * dmax,
                ">= 3.6 particle diameters with periodic_sides",
            )?;
        }
        if self.tool.stl.is_some() {
            // The parametric blade's lengths say nothing of a mesh's extent.
            for (name, given) in [
                ("start_x", self.start_x.is_some()),
                ("steady_after", self.steady_after.is_some()),
                ("tool.width", self.tool.width.is_some()),
            ] {
                if !given {
                    return Err(SimError::InvalidParameter {
                        field: format!("soilbin.{name}"),
                        value: f64::NAN,
                        expected: "given when tool.stl is (the mesh's extent is not the blade's)",
                    });
                }
            }
        }
        for (name, v) in [("soil_soil", &self.soil_soil), ("soil_steel", &self.soil_steel)] {
            check(
                || format!("soilbin.{name}.restitution"),
                v.restitution,
                v.restitution > 0.0 && v.restitution <= 1.0,
                "in (0, 1]",
            )?;
        }
        Ok(())
    }

    /// Sets the soil–soil contact parameter `name` (a calibrated set's or the moisture model's:
    /// `restitution`, `static_friction`, `rolling_friction`, `surface_energy`).
    pub fn set_soil_parameter(&mut self, name: &str, value: f64) -> Result<(), String> {
        let s = &mut self.soil_soil;
        match name {
            "restitution" => s.restitution = value,
            "static_friction" => s.static_friction = value,
            "rolling_friction" => s.rolling_friction = value,
            "surface_energy" => s.surface_energy = value,
            other => {
                return Err(format!(
                "parameter {other}: the soil bin takes restitution, static_friction, rolling_friction, surface_energy"
            ))
            }
        }
        Ok(())
    }

    /// The rake angle (rad).
    fn rake(&self) -> f64 {
        self.tool.rake_angle_deg.to_radians()
    }

    /// The deepest the cutting edge goes (m): of the profile when it is given, else the working
    /// depth.
    pub fn deepest_cut(&self) -> f64 {
        if self.profile.is_empty() {
            self.working_depth
        } else {
            self.profile.iter().map(|p| p.depth).fold(0.0, f64::max)
        }
    }

    /// Horizontal length of the blade behind its edge (m).
    pub fn blade_run(&self) -> f64 {
        self.tool.length * self.rake().cos()
    }

    /// The simulated tool's width (m).
    pub fn tool_width(&self) -> f64 {
        self.tool.width.unwrap_or(self.width)
    }

    /// Speed and depth at time `t` since the cut started.
    pub fn motion_at(&self, t: f64) -> (f64, f64) {
        let p = &self.profile;
        if p.is_empty() {
            return (self.speed, self.working_depth);
        }
        if t <= p[0].time {
            return (p[0].speed, p[0].depth);
        }
        for w in p.windows(2) {
            if t <= w[1].time {
                let a = (t - w[0].time) / (w[1].time - w[0].time);
                return (
                    w[0].speed + a * (w[1].speed - w[0].speed),
                    w[0].depth + a * (w[1].depth - w[0].depth),
                );
            }
        }
        let last = p[p.len() - 1];
        (last.speed, last.depth)
    }

    /// Target bulk density at height `z` above the floor (kg/m³).
    fn target_density(&self, z: f64) -> f64 {
        match self.bulk_density_bottom {
            None => self.bulk_density,
            Some(b) => b + (self.bulk_density - b) * (z / self.depth).clamp(0.0, 1.0),
        }
    }

    /// The tool's triangles in the tool frame (cutting edge's middle at the origin).
    fn tool_triangles(&self) -> Result<Vec<[Vec3; 3]>, SoilBinError> {
        if let Some(path) = &self.tool.stl {
            let tris = crate::stl::read_stl(path).map_err(|e| SoilBinError::Stl(e.to_string()))?;
            let s = self.tool.stl_scale;
            return Ok(tris.iter().map(|t| t.map(|v| v * s)).collect());
        }
        // Beyond the bed by one radius on each side when the blade spans it.
        let half = self
            .tool
            .width
            .map_or(0.5 * self.width + self.particle_radius, |w| 0.5 * w);
        let (c, s) = (self.rake().cos(), self.rake().sin());
        let l = self.tool.length;
        let back = Vec3::new(-l * c, 0.0, l * s);
        let quad = |a: Vec3, b: Vec3, c: Vec3, d: Vec3| [[a, b, c], [a, c, d]];
        let e0 = Vec3::new(0.0, -half, 0.0);
        let e1 = Vec3::new(0.0, half, 0.0);
        let mut t: Vec<[Vec3; 3]> = quad(e0, e1, e1 + back, e0 + back).to_vec();
        if let Some(w) = self.tool.shank_width {
            // Up to well above the surface, whatever the depth profile.
            let top = self.depth + 0.1;
            let (a, b) = (Vec3::new(back.x, -0.5 * w, back.z), Vec3::new(back.x, 0.5 * w, back.z));
            let up = Vec3::new(0.0, 0.0, top);
            t.extend(quad(a, b, b + up, a + up));
        }
        Ok(t)
    }

    fn materials(&self) -> Result<(MaterialTable, [MaterialId; 2]), SimError> {
        let mut t = MaterialTable::new();
        let soil = t.add(self.soil.to_material("soil"))?;
        let steel = t.add(self.steel.to_material("steel"))?;
        t.set_interaction(soil, soil, self.soil_soil.to_interaction())?;
        t.set_interaction(soil, steel, self.soil_steel.to_interaction())?;
        t.set_interaction(steel, steel, self.soil_steel.to_interaction())?;
        if let Some(b) = &self.bond {
            t.set_bond(soil, soil, b.params(self.bond_time))?;
        }
        Ok((t, [soil, steel]))
    }

    /// Mean particle volume (m³) of the radius distribution.
    fn mean_particle_volume(&self) -> f64 {
        let s = self.radius_spread;
        4.0 / 3.0 * PI * self.particle_radius.powi(3) * (1.0 + s * s)
    }

    /// Where the cutting edge starts (m along x).
    pub fn start_x(&self) -> f64 {
        self.start_x.unwrap_or(-(self.blade_run() + 2.0 * self.particle_radius))
    }

    /// Edge travel into the bed after which the draft counts as steady (m).
    pub fn steady_after(&self) -> f64 {
        self.steady_after.unwrap_or(self.blade_run() + self.working_depth)
    }

    /// Particles the bed will hold (about).
    pub fn particle_count(&self) -> usize {
        let m = (0..self.layers)
            .map(|k| {
                let h = self.depth / self.layers as f64;
                self.target_density((k as f64 + 0.5) * h) * h
            })
            .sum::<f64>()
            * self.length
            * self.width;
        (m / self.soil.density / self.mean_particle_volume()).round() as usize
    }
}

/// A bed prepared and bonded, ready for cuts: the procedure's steps 1 and 2, shared by every run
/// of the same bed (a design's runs at one moisture differ only in the tool's motion).
#[derive(Debug, Clone)]
pub struct PreparedBed {
    meta: BedMeta,
    sim: Simulation,
}

/// What a prepared bed is besides its simulation (kept in a soil-bin checkpoint).
#[derive(Debug, Clone, PartialEq)]
struct BedMeta {
    /// The bin it was prepared for.
    bin: SoilBin,
    gate: usize,
    steel: MaterialId,
    /// The preparation's time step (s).
    bed_time_step: f64,
    surface_z: f64,
    profile: Vec<f64>,
    bonds_formed: usize,
    fixed_particles: usize,
    warnings: Vec<String>,
    wall_time_s: f64,
}

impl PreparedBed {
    /// Bed surface height (m).
    pub fn surface_z(&self) -> f64 {
        self.meta.surface_z
    }

    /// Whether `bin` describes this bed (every field but the tool, its motion and the
    /// recording), so [`cut`] can run it here.
    pub fn fits(&self, bin: &SoilBin) -> bool {
        bed_fields(&self.meta.bin) == bed_fields(bin)
    }
}

/// `bin` without the fields a cut may change (the tool, its motion, the recording, threads).
fn bed_fields(b: &SoilBin) -> SoilBin {
    SoilBin {
        tool: Tool::default(),
        speed: 1.0,
        working_depth: 0.0,
        profile: Vec::new(),
        travel_time: 1.0,
        start_x: None,
        steady_after: None,
        record_interval: 1.0,
        report_width: None,
        threads: 0,
        ..b.clone()
    }
}

/// Runs the soil bin.
pub fn run_soil_bin(bin: &SoilBin) -> Result<SoilBinResult, SoilBinError> {
    run_soil_bin_with(bin, |_, _, _| {}, |_| Ok(()))
}

/// What a soil-bin run is doing when it reports its progress.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Filling, compacting and bonding the bed.
    Bed,
    /// Cutting.
    Cut,
}

/// [`run_soil_bin`] calling `progress(stage, simulated time, end time of the run)` as it goes
/// (every few hundred steps while the bed is built, every recorded interval of the cut) and
/// `sample(simulation)` (to write frames, say) every recorded interval of the cut; an error from
/// `sample` stops the run.
pub fn run_soil_bin_with(
    bin: &SoilBin,
    mut progress: impl FnMut(Stage, f64, f64),
    mut sample: impl FnMut(&Simulation) -> Result<(), OutputError>,
) -> Result<SoilBinResult, SoilBinError> {
    match drive(bin, Start::Fresh, &mut progress, &mut sample, &mut |_, _| Ok(Flow::Go))? {
        RunEnd::Finished(r) => Ok(r),
        RunEnd::Stopped(_) => unreachable!("a run without checkpoints does not stop"),
    }
}

/// Where a run starts: afresh, or where a checkpoint left it.
#[derive(Debug)]
enum Start {
    Fresh,
    Layers(Layers, Simulation, Frame),
    Cut(Box<BedMeta>, CutState, Simulation),
}

/// Runs `bin` from `start` to the end of the cut, offering `save` every checkpoint.
fn drive(
    bin: &SoilBin,
    start: Start,
    progress: &mut dyn FnMut(Stage, f64, f64),
    sample: &mut dyn FnMut(&Simulation) -> Result<(), OutputError>,
    save: &mut Saver<'_>,
) -> Result<RunEnd, SoilBinError> {
    let (meta, mut st, mut sim) = match start {
        Start::Cut(meta, st, sim) => (*meta, st, sim),
        start => {
            let (mut sim, frame, mut layers) = match start {
                Start::Layers(layers, sim, frame) => (sim, frame, layers),
                _ => {
                    let (sim, frame) = empty_bed(bin)?;
                    (sim, frame, Layers::default())
                }
            };
            let end = run_end(bin);
            let tick = &mut |s: &Simulation| progress(Stage::Bed, s.time(), end);
            if let Flow::Stop(p) = build_layers(&mut sim, bin, &frame, &mut layers, tick, save)? {
                return Ok(RunEnd::Stopped(p));
            }
            let meta = bond_bed(&mut sim, bin, &frame, layers, tick)?;
            let st = start_cut(&meta, &mut sim, bin)?;
            if let Flow::Stop(p) = save(&sim, Point::Cut(&meta, &st))? {
                return Ok(RunEnd::Stopped(p));
            }
            (meta, st, sim)
        }
    };
    cut_steps(
        &meta,
        &mut sim,
        bin,
        &mut st,
        Instant::now(),
        &mut |t, e| progress(Stage::Cut, t, e),
        sample,
        save,
    )
}

/// Simulated time at which a run of `bin` ends (s).
fn run_end(bin: &SoilBin) -> f64 {
    bin.bond_time + BOND_REST + bin.travel_time
}

/// Steps between the soil bin's spatial re-sorts (see `SimOptions::sort_every`).
const SORT_EVERY: u64 = 1000;

/// Rest after the bonds form, before the cut, s.
const BOND_REST: f64 = 0.02;

/// Steps 1 and 2 of the procedure: the bed, compacted and bonded.
pub fn prepare_bed(bin: &SoilBin) -> Result<PreparedBed, SoilBinError> {
    prepare_bed_with(bin, |_| {})
}

/// [`prepare_bed`] calling `progress(simulated time)` every few hundred steps (a study-sized bed
/// takes hours).
pub fn prepare_bed_with(bin: &SoilBin, mut progress: impl FnMut(f64)) -> Result<PreparedBed, SoilBinError> {
    let tick = &mut |sim: &Simulation| progress(sim.time());
    let (mut sim, frame) = empty_bed(bin)?;
    let mut layers = Layers::default();
    build_layers(&mut sim, bin, &frame, &mut layers, tick, &mut |_, _| Ok(Flow::Go))?;
    let meta = bond_bed(&mut sim, bin, &frame, layers, tick)?;
    Ok(PreparedBed { meta, sim })
}

/// The planes, materials and time steps of a bed's simulation.
#[derive(Debug)]
struct Frame {
    gate: usize,
    lid: usize,
    soil: MaterialId,
    steel: MaterialId,
    /// The step before the bonds and the step with them (s).
    steps: (f64, f64),
}

impl Frame {
    /// Puts `sim` (built by [`empty_bed`]) on the bonded step, if it differs from the bed's.
    fn to_bonded_step(&self, sim: &mut Simulation) {
        let (bed, bonded) = self.steps;
        if bonded < bed {
            sim.set_time_step(TimeStep::Fixed(bonded));
        }
    }
}

/// The bed's simulation before any particle: materials, options and planes (what the bed is
/// built in, and what a soil-bin checkpoint is restored into).
fn empty_bed(bin: &SoilBin) -> Result<(Simulation, Frame), SoilBinError> {
    bin.validate()?;
    let (table, [soil, steel]) = bin.materials()?;
    let periodic = if bin.periodic_sides {
        Periodic::y(0.0, bin.width)?
    } else {
        Periodic::NONE
    };
    let mut options = SimOptions {
        time_step: TimeStep::RayleighFraction(bin.rayleigh_fraction),
        threads: bin.threads,
        periodic,
        // Insertion leaves the particles in random order and the cut stirs them: without
        // re-sorting, half the pairs cross between two threads' ranges.
        sort_every: SORT_EVERY,
        ..SimOptions::default()
    };
    let r_min = bin.particle_radius * (1.0 - bin.radius_spread);
    let steps = time_steps(&table, options, soil, r_min)?;
    options.time_step = TimeStep::Fixed(steps.0);
    let mut sim = Simulation::new(table, options)?;
    let z_up = Vec3::new(0.0, 0.0, 1.0);
    sim.add_plane(Plane::new(Vec3::ZERO, z_up, steel)?)?;
    sim.add_plane(Plane::new(
        Vec3::new(bin.length, 0.0, 0.0),
        Vec3::new(-1.0, 0.0, 0.0),
        steel,
    )?)?;
    let gate = sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0), steel)?)?;
    if !bin.periodic_sides {
        sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 1.0, 0.0), steel)?)?;
        sim.add_plane(Plane::new(
            Vec3::new(0.0, bin.width, 0.0),
            Vec3::new(0.0, -1.0, 0.0),
            steel,
        )?)?;
    }
    let lid = sim.add_plane(Plane::new(Vec3::new(0.0, 0.0, 10.0), -z_up, steel)?)?;
    // Loaded first so a bad STL fails before the bed is built.
    bin.tool_triangles()?;
    Ok((
        sim,
        Frame {
            gate,
            lid,
            soil,
            steel,
            steps,
        },
    ))
}

/// Where the layered preparation of step 1 stands.
#[derive(Debug, Clone, PartialEq, Default)]
struct Layers {
    /// Layers built.
    done: usize,
    /// Compaction height of the last one (m).
    top: f64,
    warnings: Vec<String>,
    /// Wall time spent on them (s), over every part of a resumed run.
    wall_time_s: f64,
}

/// Whether a run goes on after a checkpoint.
enum Flow {
    Go,
    /// Stopped there.
    Stop(RunPoint),
}

/// A place a run may be checkpointed, handed to the saver.
enum Point<'a> {
    /// After a layer of the bed.
    Layer(&'a Layers),
    /// During the cut (before its first step too).
    Cut(&'a BedMeta, &'a CutState),
}

type Saver<'s> = dyn FnMut(&Simulation, Point<'_>) -> Result<Flow, SoilBinError> + 's;

/// Step 1, from layer `at.done` on, calling `save` after each layer.
fn build_layers(
    sim: &mut Simulation,
    bin: &SoilBin,
    frame: &Frame,
    at: &mut Layers,
    tick: &mut dyn FnMut(&Simulation),
    save: &mut Saver<'_>,
) -> Result<Flow, SoilBinError> {
    let lid = frame.lid;
    let area = bin.length * bin.width;
    let h = bin.depth / bin.layers as f64;
    let radii = if bin.radius_spread > 0.0 {
        RadiusDistribution::Uniform {
            min: bin.particle_radius * (1.0 - bin.radius_spread),
            max: bin.particle_radius * (1.0 + bin.radius_spread),
        }
    } else {
        RadiusDistribution::Constant(bin.particle_radius)
    };
    let rmax = bin.particle_radius * (1.0 + bin.radius_spread);
    while at.done < bin.layers {
        let (k, top) = (at.done, at.top);
        let started = Instant::now();
        let target = bin.target_density((k as f64 + 0.5) * h);
        let solid = target * area * h / bin.soil.density;
        let slab = solid / (area * bin.fill_solid_fraction);
        let region = Region::Box {
            min: Vec3::new(0.0, 0.0, top),
            max: Vec3::new(bin.length, bin.width, top + slab + 2.0 * rmax),
        };
        let mut fill = Fill::new(
            region,
            radii.clone(),
            frame.soil,
            solid / region.volume(),
            bin.seed + k as u64,
        );
        fill.max_attempts = 1000;
        let rep = generate::fill(sim, &fill)?;
        if rep.not_placed > 0 {
            at.warnings
                .push(format!("layer {k}: {} particles found no place", rep.not_placed));
        }
        // The lid waits above the loose layer, then presses it to the layer's height.
        let lid_z = top + slab + 2.0 * rmax + rmax;
        sim.plane_mut(lid).expect("lid").set_point(Vec3::new(0.0, 0.0, lid_z));
        run_for_ticking(sim, bin.layer_settle_time, tick)?;
        let goal = top + h;
        let highest = column_top(sim);
        let start = highest.min(lid_z);
        sim.plane_mut(lid).expect("lid").set_point(Vec3::new(0.0, 0.0, start));
        if goal < start {
            move_plane_ticking(sim, lid, goal - start, bin.compaction_speed, tick)?;
            run_for_ticking(sim, bin.compaction_hold, tick)?;
            // Backs off slowly by one radius (a sudden release would throw grains), then goes.
            move_plane_ticking(sim, lid, rmax, bin.compaction_speed, tick)?;
        } else {
            at.warnings.push(format!(
                "layer {k}: settled below its target height ({highest:.4} m ≤ {goal:.4} m): denser than {target} kg/m^3"
            ));
        }
        sim.plane_mut(lid).expect("lid").set_point(Vec3::new(0.0, 0.0, 10.0));
        at.top = goal;
        at.done += 1;
        at.wall_time_s += started.elapsed().as_secs_f64();
        if let stop @ Flow::Stop(_) = save(sim, Point::Layer(at))? {
            return Ok(stop);
        }
    }
    Ok(Flow::Go)
}

/// Compaction height of the first `done` layers (m), summed as [`build_layers`] sums it.
fn layers_top(bin: &SoilBin, done: usize) -> f64 {
    let h = bin.depth / bin.layers as f64;
    (0..done).fold(0.0, |top, _| top + h)
}

/// Step 2 on a bed whose layers are built: the bonds form, the base is fixed, the bed measured.
fn bond_bed(
    sim: &mut Simulation,
    bin: &SoilBin,
    frame: &Frame,
    layers: Layers,
    tick: &mut dyn FnMut(&Simulation),
) -> Result<BedMeta, SoilBinError> {
    let started = Instant::now();
    let Layers { top, mut warnings, .. } = layers;
    let prepared = sim.time();
    if prepared > bin.bond_time {
        return Err(SoilBinError::PreparationTooLong {
            ended: prepared,
            bond_time: bin.bond_time,
        });
    }
    // 2. Bonds form at bond_time; a short rest after them.
    let (bed_dt, bonded_dt) = frame.steps;
    if bonded_dt < bed_dt {
        // The bed's step until at least 0.001 of a step before bond_time (the engine forms the
        // bonds once its time is within 1e-6 of a step of it), then the bonded step.
        let n = ((bin.bond_time - prepared) / bed_dt - 1e-3).ceil().max(1.0) as u64 - 1;
        run_ticking(sim, n, tick)?;
        frame.to_bonded_step(sim);
        run_for_ticking(sim, bin.bond_time - sim.time() + BOND_REST, tick)?;
    } else {
        run_for_ticking(sim, bin.bond_time - prepared + BOND_REST, tick)?;
    }
    let base: Vec<usize> = (0..sim.particles().len())
        .filter(|&i| sim.particles().positions()[i].z < bin.fixed_base)
        .collect();
    let fixed_particles = base.len();
    if bin.fixed_base > 0.0 && base.is_empty() {
        warnings.push(format!(
            "fixed_base = {} m holds no particle (no centre that low): the bed is free on the floor",
            bin.fixed_base
        ));
    }
    let base_top = base
        .iter()
        .map(|&i| sim.particles().positions()[i].z + sim.particles().radii()[i])
        .fold(0.0, f64::max);
    let p = sim.particles_mut();
    for i in base {
        p.fix(i);
    }
    let bonds_formed = sim.bonds_intact();
    // The engine's time-step warnings (none with the bond-period cap) belong in the result.
    warnings.extend(sim.time_step_report()?.warnings.iter().cloned());
    let surface_z = surface(sim, bin, top);
    if base_top > surface_z - bin.deepest_cut() {
        warnings.push(format!(
            "the fixed base reaches {base_top:.4} m, above the deepest cut's edge at {:.4} m: the tool will hit it (lower fixed_base)",
            surface_z - bin.deepest_cut()
        ));
    }
    let profile = density_profile(sim, bin, surface_z);
    Ok(BedMeta {
        bin: bin.clone(),
        gate: frame.gate,
        steel: frame.steel,
        bed_time_step: frame.steps.0,
        surface_z,
        profile,
        bonds_formed,
        fixed_particles,
        warnings,
        wall_time_s: layers.wall_time_s + started.elapsed().as_secs_f64(),
    })
}

/// Step 3 on a copy of `bed`: the cut of `bin` (which must [fit](PreparedBed::fits) the bed).
pub fn cut(bed: &PreparedBed, bin: &SoilBin) -> Result<SoilBinResult, SoilBinError> {
    cut_with(bed, bin, |_, _| {}, |_| Ok(()))
}

/// [`cut`] calling `progress(simulated time, end time)` and `sample(simulation)` every recorded
/// interval, as [`run_soil_bin_with`].
pub fn cut_with(
    bed: &PreparedBed,
    bin: &SoilBin,
    mut progress: impl FnMut(f64, f64),
    mut sample: impl FnMut(&Simulation) -> Result<(), OutputError>,
) -> Result<SoilBinResult, SoilBinError> {
    bin.validate()?;
    if !bed.fits(bin) {
        return Err(SoilBinError::Sim(SimError::InvalidParameter {
            field: "soilbin (bed fields differ from the prepared bed's)".into(),
            value: f64::NAN,
            expected: "the bed it was prepared for",
        }));
    }
    let started = Instant::now();
    let mut sim = bed.sim.clone();
    let mut state = start_cut(&bed.meta, &mut sim, bin)?;
    let never = &mut |_: &Simulation, _: Point<'_>| Ok(Flow::Go);
    match cut_steps(
        &bed.meta,
        &mut sim,
        bin,
        &mut state,
        started,
        &mut progress,
        &mut sample,
        never,
    )? {
        RunEnd::Finished(r) => Ok(r),
        RunEnd::Stopped(_) => unreachable!("a cut without checkpoints does not stop"),
    }
}

/// Where the cut stands (kept in a soil-bin checkpoint).
#[derive(Debug, Clone, PartialEq)]
struct CutState {
    /// The tool's wall index.
    tool: usize,
    /// Steps of the cut taken.
    step: u64,
    /// Cutting-edge position after them (m).
    edge: Vec3,
    /// The simulation's step count and time when the cut began, and its end time (s).
    steps_before: u64,
    end_time: f64,
    /// Tool force summed over the steps of the sample being recorded, and their count (zero at
    /// a checkpoint, which comes at a recorded sample).
    acc: Vec3,
    n_acc: u64,
    samples: Vec<ToolSample>,
    /// Wall time of the cut so far (s), over every part of a resumed run.
    wall_time_s: f64,
}

/// The start of step 3 on `sim` (the bed of `meta`): the gate goes, the tool comes in at its
/// depth, outside the bed.
fn start_cut(meta: &BedMeta, sim: &mut Simulation, bin: &SoilBin) -> Result<CutState, SoilBinError> {
    let tool_frame = bin.tool_triangles()?;
    sim.plane_mut(meta.gate)
        .expect("gate")
        .set_point(Vec3::new(-100.0, 0.0, 0.0));
    let (_, d0) = bin.motion_at(0.0);
    let edge = Vec3::new(bin.start_x(), 0.5 * bin.width, meta.surface_z - d0);
    let world: Vec<[Vec3; 3]> = tool_frame.iter().map(|t| t.map(|v| v + edge)).collect();
    let tool = sim.add_wall(Wall::mesh(Mesh::new(&world)?, edge, meta.steel)?)?;
    Ok(CutState {
        tool,
        step: 0,
        edge,
        steps_before: sim.step_count(),
        end_time: sim.time() + bin.travel_time,
        acc: Vec3::ZERO,
        n_acc: 0,
        samples: Vec::new(),
        wall_time_s: 0.0,
    })
}

/// Steps per recorded sample and steps of the whole cut at time step `dt`.
fn cut_plan(bin: &SoilBin, dt: f64) -> Result<(u64, u64), SoilBinError> {
    let per_sample = ((bin.record_interval / dt).round() as u64).max(1);
    let total = (bin.travel_time / dt).ceil();
    check(
        || "soilbin.travel_time".into(),
        bin.travel_time,
        total <= crate::sim::MAX_STEPS as f64,
        "at most 2^53 time steps",
    )?;
    Ok((per_sample, total as u64))
}

/// The steps of the cut from `st` on (wall time counted from `started`), offering `save` every
/// recorded sample.
#[allow(clippy::too_many_arguments)]
fn cut_steps(
    meta: &BedMeta,
    sim: &mut Simulation,
    bin: &SoilBin,
    st: &mut CutState,
    started: Instant,
    progress: &mut dyn FnMut(f64, f64),
    sample: &mut dyn FnMut(&Simulation) -> Result<(), OutputError>,
    save: &mut Saver<'_>,
) -> Result<RunEnd, SoilBinError> {
    let wall_before = st.wall_time_s;
    let surface_z = meta.surface_z;
    let dt = sim.time_step()?;
    let (per_sample, total) = cut_plan(bin, dt)?;
    st.samples
        .reserve(((total / per_sample) as usize + 1).saturating_sub(st.samples.len()));
    let t_end = st.end_time;
    let tool = st.tool;
    while st.step < total {
        let s = st.step;
        let t = (s + 1) as f64 * dt;
        let (v, d) = bin.motion_at(t);
        // Velocity that puts the edge exactly on the profile at the end of this step.
        let next = Vec3::new(st.edge.x + v * dt, st.edge.y, surface_z - d);
        let w = sim.wall_mut(tool).expect("tool");
        w.velocity = (next - w.origin()) * (1.0 / dt);
        sim.step()?;
        st.edge = next;
        st.step += 1;
        st.acc += sim.walls()[tool].force();
        st.n_acc += 1;
        if st.n_acc == per_sample || st.step == total {
            let f = st.acc * (1.0 / st.n_acc as f64);
            st.samples.push(ToolSample {
                time: t,
                edge_x: st.edge.x,
                depth: d,
                speed: v,
                draft: -f.x,
                vertical: f.z,
                lateral: f.y,
                bonds_intact: sim.bonds_intact(),
            });
            st.acc = Vec3::ZERO;
            st.n_acc = 0;
            progress(sim.time(), t_end);
            sample(sim).map_err(SoilBinError::Output)?;
            st.wall_time_s = wall_before + started.elapsed().as_secs_f64();
            if st.step < total {
                if let Flow::Stop(p) = save(sim, Point::Cut(meta, st))? {
                    return Ok(RunEnd::Stopped(p));
                }
            }
        }
    }
    st.wall_time_s = wall_before + started.elapsed().as_secs_f64();
    Ok(RunEnd::Finished(cut_result(meta, sim, bin, st, dt)))
}

/// The result of a finished cut.
fn cut_result(meta: &BedMeta, sim: &Simulation, bin: &SoilBin, st: &CutState, dt: f64) -> SoilBinResult {
    let rmax = bin.particle_radius * (1.0 + bin.radius_spread);
    let mut warnings = meta.warnings.clone();
    let samples = &st.samples;
    let cut_steps = sim.step_count() - st.steps_before;
    let steady_x = bin.steady_after();
    let steady: Vec<&ToolSample> = steady_part(samples, steady_x).collect();
    if steady.len() < 10 {
        warnings.push(format!(
            "only {} samples after the edge passed x = {steady_x:.3} m: lengthen travel_time or lower steady_after",
            steady.len()
        ));
    }
    let mean = |f: &dyn Fn(&ToolSample) -> f64| {
        if steady.is_empty() {
            f64::NAN
        } else {
            steady.iter().map(|s| f(s)).sum::<f64>() / steady.len() as f64
        }
    };
    let mean_draft = mean(&|s| s.draft);
    let draft_std = if steady.len() > 1 {
        (steady.iter().map(|s| (s.draft - mean_draft).powi(2)).sum::<f64>() / (steady.len() - 1) as f64).sqrt()
    } else {
        f64::NAN
    };
    let tool_width = bin.tool_width();
    let report_width = bin.report_width.unwrap_or(tool_width);
    let draft_per_width = mean_draft / tool_width;
    if st.edge.x + rmax > bin.length {
        warnings.push("the tool reached the far wall".into());
    }
    SoilBinResult {
        mean_draft,
        draft_std,
        mean_vertical: mean(&|s| s.vertical),
        steady_samples: steady.len(),
        steady_after_x: steady_x,
        samples: samples.clone(),
        tool_width,
        draft_per_width,
        draft_scaled: draft_per_width * report_width,
        report_width,
        particles: sim.particles().len(),
        bonds_formed: meta.bonds_formed,
        fixed_particles: meta.fixed_particles,
        bonds_intact_end: sim.bonds_intact(),
        surface_z: meta.surface_z,
        bulk_density_profile: meta.profile.clone(),
        time_step: dt,
        bed_time_step: meta.bed_time_step,
        steps: sim.step_count(),
        cut_steps,
        wall_time_s: meta.wall_time_s + st.wall_time_s,
        warnings,
    }
}

/// Bed surface: the height of a uniform bed with all the particles at the solid fraction of the
/// bed's interior (between 20 % and 70 % of the compaction height `top`, away from the end walls).
/// The highest particle tops overstate it by up to a diameter on a bed of spheres.
fn surface(sim: &Simulation, bin: &SoilBin, top: f64) -> f64 {
    let p = sim.particles();
    let (x0, x1) = (0.1 * bin.length, 0.9 * bin.length);
    let (z0, z1) = (0.2 * top, 0.7 * top);
    let mut inside = 0.0;
    let mut all = 0.0;
    for (x, r) in p.positions().iter().zip(p.radii()) {
        let v = 4.0 / 3.0 * PI * r.powi(3);
        all += v;
        if x.x >= x0 && x.x < x1 && x.z >= z0 && x.z < z1 {
            inside += v;
        }
    }
    let phi = inside / ((x1 - x0) * bin.width * (z1 - z0));
    if phi > 0.0 {
        all / (bin.length * bin.width * phi)
    } else {
        column_top(sim)
    }
}

/// Bulk density in four equal slabs from the surface down (kg/m³), counting each particle's mass
/// in the slab holding its centre, over the bed away from the end walls.
fn density_profile(sim: &Simulation, bin: &SoilBin, surface_z: f64) -> Vec<f64> {
    let slabs = 4;
    let dz = surface_z / slabs as f64;
    let (x0, x1) = (0.1 * bin.length, 0.9 * bin.length);
    let mut mass = vec![0.0; slabs];
    let p = sim.particles();
    for (x, r) in p.positions().iter().zip(p.radii()) {
        if x.x < x0 || x.x > x1 || x.z < 0.0 || x.z >= surface_z {
            continue;
        }
        // From the surface down.
        let k = (((surface_z - x.z) / dz) as usize).min(slabs - 1);
        mass[k] += bin.soil.density * 4.0 / 3.0 * PI * r.powi(3);
    }
    let vol = (x1 - x0) * bin.width * dz;
    mass.into_iter().map(|m| m / vol).collect()
}
