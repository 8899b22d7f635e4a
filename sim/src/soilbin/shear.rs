//! A direct shear test of the soil bin's own soil: its Mohr–Coulomb cohesion c and internal
//! friction angle φ, measured the way a soil laboratory measures them (ASTM D3080), so the
//! analytic earthmoving estimate (`dem-physics.md` §7) can be given the strength of the soil the
//! DEM actually cuts instead of an assumed one.
//!
//! The procedure, for each normal stress σₙ of [`ShearTest::normal_stresses`]:
//! 1. **Specimen**: a square box of side L and height 2h filled with the bin's soil exactly as
//!    the bin's bed is built ([`prepare_bed`](super::prepare_bed): layered insertion, settling and
//!    compaction to the bin's bulk density — the mean of its surface and floor targets — then the
//!    bonds at the bin's bond time). The bottom layer of particles (centres within one diameter
//!    of the floor) is held fixed: the rough base plate. One specimen serves every normal stress.
//! 2. **Split box**: the bed's side walls become two boxes, the lower one (z < h) fixed and the
//!    upper one (h < z) free to slide along x, each with a horizontal rim at z = h where the
//!    other one's soil passes over it (the lower box's on the leading side, the upper box's on
//!    the trailing side). The walls are lubricated ([`ShearTest::wall_friction`]).
//! 3. **Consolidation**: a loading platen (the lid, steel) is servo-controlled to the normal
//!    force N = σₙ L² (constant, as a dead-weight hanger) for [`ShearTest::consolidation_time`].
//! 4. **Shear**: the upper box and the platen move along x at [`ShearTest::shear_speed`] to a
//!    displacement of [`ShearTest::max_displacement`] × L, the platen still holding N.
//!
//! **Stresses on the shear plane** (z = h), from the force balance of the soil above it (whose
//! inertia the quasi-static speed makes negligible): the shear force is what the upper box, the
//! platen and the leading rim push it with, T = −(F_box + F_platen + F_rim)·x̂; the normal force
//! is the platen's load plus the weight of the particles above the plane less what the upper
//! box's walls and the rim carry, S = (F_box + F_platen + F_rim)·ẑ + W. Both are divided by the
//! area the halves still share, A = L (L − δ) (the laboratory's area correction). The **peak**
//! is the largest shear stress of the curve smoothed over [`ShearTest::smoothing`] samples (a
//! single sample's clod would otherwise set it); when the curve has no peak before the end, the
//! stress there is the failure (ASTM D3080's 10 %), with a warning.
//!
//! Where the rims carry the upper soil that overhangs the lower box, the platen's load they take
//! does not reach the plane: σ on the plane then stays near N / L² however far the box has slid,
//! while N / A, the laboratory's corrected stress, grows with δ. The balance gives the former.
//!
//! **Mohr–Coulomb**: τ = c + σ tan φ fitted by least squares (the DOE module's OLS) to the
//! peaks (σ at the peak, τ at the peak), with the standard errors of c and tan φ and R².
//!
//! **Quasi-static check**: the inertial number I = γ̇ d √(ρₚ/σ), with the shear rate over a band
//! of [`SHEAR_BAND_DIAMETERS`] particle diameters, γ̇ = v / (10 d), at most
//! [`MAX_INERTIAL_NUMBER`] (the one the UCF test uses); a faster test gets a warning.

use std::f64::consts::PI;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{prepare_bed_with, SoilBin, SoilBinError, Tool};
use crate::calibrate::ucs::{column_top, UcsInteraction, MAX_INERTIAL_NUMBER};
use crate::doe::fit::{fit, Model};
use crate::error::{check, SimError};
use crate::geometry::{BoxFace, Wall};
use crate::mesh::Mesh;
use crate::sim::Simulation;
use crate::vec3::Vec3;

/// Width of the shear band the inertial number's shear rate is taken over, in particle diameters
/// (DEM direct shear bands are 5–15 diameters thick).
pub const SHEAR_BAND_DIAMETERS: f64 = 10.0;

/// The direct shear test. Every field has a default, so a TOML table names only what it changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShearTest {
    /// Inner side L of the square box (m); `None`: 20 particle diameters (ASTM D3080 asks for
    /// at least 10 largest grains).
    pub side: Option<f64>,
    /// Height h of each half of the box (m); `None`: 4 particle diameters (the specimen, 2h,
    /// at least the 6 grains ASTM D3080 asks for).
    pub half_height: Option<f64>,
    /// Normal stresses σₙ of the tests (Pa), each > 0; at least two for a fit (three for its
    /// standard errors). Default 1, 2, 4 and 8 kPa: the overburden ρ g z of a cut from about 7 to
    /// 55 cm deep in a soil of 1.5 t/m³.
    pub normal_stresses: Vec<f64>,
    /// Speed of the upper box (m/s), > 0; default 5 mm/s (I ≈ 8·10⁻⁴ at 1 kPa and ρₚ = 2500 kg/m³;
    /// the laboratory's is about 1 mm/min).
    pub shear_speed: f64,
    /// Largest shear displacement over the side, in (0, 0.5); default 0.1 (ASTM D3080 takes the
    /// stress at 10 % as the failure when there is no peak before).
    pub max_displacement: f64,
    /// Time under the normal load before the shear (s), ≥ 0; default 0.05. A specimen that still
    /// settles gets more, in spans of it, until the platen carries the load within 10 % over the
    /// last tenth of a span ([`MAX_CONSOLIDATION_SPANS`] at most).
    pub consolidation_time: f64,
    /// Static friction of the soil on the box walls, the platen and the floor, ≥ 0; default 0.1
    /// (lubricated, as the UCF mould).
    pub wall_friction: f64,
    /// Interval of the recorded samples (s), > 0; default 0.01 (0.05 mm at the default speed).
    pub record_interval: f64,
    /// Samples of the centred moving average the peak is taken on, ≥ 1 (odd: one more is used
    /// when even); default 21 (1 mm at the defaults).
    pub smoothing: usize,
}

impl Default for ShearTest {
    fn default() -> Self {
        ShearTest {
            side: None,
            half_height: None,
            normal_stresses: vec![1e3, 2e3, 4e3, 8e3],
            shear_speed: 0.005,
            max_displacement: 0.1,
            consolidation_time: 0.05,
            wall_friction: 0.1,
            record_interval: 0.01,
            smoothing: 21,
        }
    }
}

impl ShearTest {
    /// The box side L for `bin`'s particles (m).
    pub fn side_for(&self, bin: &SoilBin) -> f64 {
        self.side.unwrap_or(40.0 * bin.particle_radius)
    }

    /// The half height h for `bin`'s particles (m).
    pub fn half_height_for(&self, bin: &SoilBin) -> f64 {
        self.half_height.unwrap_or(8.0 * bin.particle_radius)
    }

    /// Rejects impossible settings, naming the field (`shear.<field>`).
    pub fn validate(&self, bin: &SoilBin) -> Result<(), SimError> {
        let f = |name: &str| {
            let s = format!("shear.{name}");
            move || s
        };
        let dmax = 2.0 * bin.particle_radius * (1.0 + bin.radius_spread);
        let (side, h) = (self.side_for(bin), self.half_height_for(bin));
        check(
            f("side"),
            side,
            side >= 4.0 * dmax,
            "at least four largest particle diameters",
        )?;
        check(
            f("half_height"),
            h,
            h >= 2.0 * dmax,
            "at least two largest particle diameters",
        )?;
        for (name, v, expected) in [
            ("shear_speed", self.shear_speed, "> 0 m/s"),
            ("record_interval", self.record_interval, "> 0 s"),
        ] {
            check(f(name), v, v > 0.0, expected)?;
        }
        for (name, v) in [
            ("consolidation_time", self.consolidation_time),
            ("wall_friction", self.wall_friction),
        ] {
            check(f(name), v, v >= 0.0, ">= 0")?;
        }
        let m = self.max_displacement;
        check(f("max_displacement"), m, m > 0.0 && m < 0.5, "in (0, 0.5)")?;
        check(
            f("smoothing"),
            self.smoothing as f64,
            self.smoothing >= 1,
            ">= 1 sample",
        )?;
        // The shear must be long enough to hold a smoothed peak.
        let samples = m * side / (self.shear_speed * self.record_interval);
        check(
            f("record_interval"),
            self.record_interval,
            samples >= 2.0 * self.smoothing as f64 && samples <= 1e7,
            "giving 2 × smoothing to 1e7 samples over the shear",
        )?;
        check(
            f("normal_stresses"),
            self.normal_stresses.len() as f64,
            self.normal_stresses.len() >= 2,
            "at least two stresses",
        )?;
        for (k, &s) in self.normal_stresses.iter().enumerate() {
            check(|| format!("shear.normal_stresses[{k}]"), s, s > 0.0, "> 0 Pa")?;
        }
        Ok(())
    }

    /// The bin whose bed is this test's specimen: `bin`'s soil in the box, uniform at the mean of
    /// its density targets, one layer per layer thickness of `bin`, side walls (no periodicity)
    /// with the test's wall friction, the bottom layer fixed. The tool fields are placeholders
    /// (the specimen is never cut).
    pub fn specimen_bin(&self, bin: &SoilBin) -> SoilBin {
        let (side, h) = (self.side_for(bin), self.half_height_for(bin));
        let depth = 2.0 * h;
        let dmax = 2.0 * bin.particle_radius * (1.0 + bin.radius_spread);
        let layer = bin.depth / bin.layers as f64;
        SoilBin {
            length: side,
            width: side,
            periodic_sides: false,
            depth,
            layers: ((depth / layer).round() as usize).max(1),
            bulk_density: 0.5 * (bin.bulk_density + bin.bulk_density_bottom.unwrap_or(bin.bulk_density)),
            bulk_density_bottom: None,
            fixed_base: dmax,
            soil_steel: UcsInteraction {
                static_friction: self.wall_friction,
                ..bin.soil_steel
            },
            tool: Tool::default(),
            working_depth: h,
            profile: Vec::new(),
            start_x: None,
            steady_after: None,
            ..bin.clone()
        }
    }
}

/// One recorded sample of a shear (forces averaged over the interval that ends here).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ShearSample {
    /// Shear displacement δ of the upper box (m).
    pub displacement: f64,
    /// Shear stress on the shear plane (Pa).
    pub shear_stress: f64,
    /// Normal stress on the shear plane (Pa).
    pub normal_stress: f64,
    /// Platen height over its height at the start of the shear (m): dilation positive.
    pub dilation: f64,
    /// Intact bonds.
    pub bonds_intact: usize,
}

/// The shear at one normal stress.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShearRun {
    /// The normal stress asked for, N / L² (Pa).
    pub target_normal_stress: f64,
    /// Peak shear stress (Pa), on the smoothed curve.
    pub peak_shear_stress: f64,
    /// Normal stress on the shear plane at the peak (Pa), smoothed alike.
    pub normal_stress_at_peak: f64,
    /// Displacement at the peak (m).
    pub displacement_at_peak: f64,
    /// Whether the curve still rose at the largest displacement (no peak: the end was taken).
    pub peak_at_end: bool,
    /// Mean shear stress over the last fifth of the displacement (Pa).
    pub end_shear_stress: f64,
    /// Dilation at the peak (m).
    pub dilation_at_peak: f64,
    /// Bonds broken during the shear.
    pub bonds_broken: u64,
    /// Inertial number at the peak (see the module documentation).
    pub inertial_number: f64,
    /// Mean platen load over the shear against the asked N, relative: the servo's error.
    pub load_error: f64,
    /// Particles that left the box.
    pub escaped: usize,
    /// The curve.
    pub curve: Vec<ShearSample>,
    /// What looked wrong.
    pub warnings: Vec<String>,
}

/// A line τ = c + σ tan φ fitted to the peaks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MohrCoulomb {
    /// Cohesion c (Pa): the intercept.
    pub cohesion_pa: f64,
    /// Standard error of c (Pa); `None` with two points.
    pub cohesion_se_pa: Option<f64>,
    /// Internal friction angle φ = atan(slope) (degrees).
    pub friction_angle_deg: f64,
    /// Standard error of tan φ; `None` with two points.
    pub tan_friction_se: Option<f64>,
    /// Coefficient of determination of the line.
    pub r2: f64,
}

/// Fits τ = c + σ tan φ to `(σ, τ)` points (Pa) by least squares; `None` with fewer than two
/// points or all σ equal.
pub fn mohr_coulomb(points: &[(f64, f64)]) -> Option<MohrCoulomb> {
    if points.len() < 2 {
        return None;
    }
    let runs: Vec<Vec<f64>> = points.iter().map(|p| vec![p.0]).collect();
    let y: Vec<f64> = points.iter().map(|p| p.1).collect();
    let f = fit(&runs, &y, &Model::linear(1)).ok()?;
    let (c, slope) = (&f.coefficients[0], &f.coefficients[1]);
    if !slope.estimate.is_finite() {
        return None;
    }
    Some(MohrCoulomb {
        cohesion_pa: c.estimate,
        cohesion_se_pa: c.std_error,
        friction_angle_deg: slope.estimate.atan().to_degrees(),
        tan_friction_se: slope.std_error,
        r2: f.stats.r_squared.unwrap_or(1.0),
    })
}

/// The outcome of a direct shear test.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShearResult {
    /// Box side L (m).
    pub side: f64,
    /// Height of each half h (m).
    pub half_height: f64,
    /// Soil particles in the specimen.
    pub particles: usize,
    /// Bulk density of the specimen (kg/m³): its mass over L² times its surface height.
    pub bulk_density: f64,
    /// Bonds formed in the specimen.
    pub bonds_formed: usize,
    /// The shear at each normal stress, in the order asked.
    pub runs: Vec<ShearRun>,
    /// The line through the peaks; `None` when it cannot be fitted.
    pub mohr_coulomb: Option<MohrCoulomb>,
    /// Time step (s).
    pub time_step: f64,
    /// Wall time of the whole test, specimen included (s).
    pub wall_time_s: f64,
    /// What looked wrong: the specimen's preparation and every run's, named.
    pub warnings: Vec<String>,
}

/// Indices of the simulation's bodies in a split box.
struct SplitBox {
    upper: usize,
    lower_rim: usize,
    upper_rim: usize,
    platen: usize,
}

/// Turns a prepared specimen's side planes into the split box: the planes go far away (behind
/// themselves) and two open boxes and two rims take their place.
fn split_box(
    sim: &mut Simulation,
    side: f64,
    h: f64,
    reach: f64,
    steel: crate::MaterialId,
) -> Result<SplitBox, SimError> {
    let mut platen = None;
    for k in 0..sim.planes().len() {
        let (n, p) = (sim.planes()[k].normal(), sim.planes()[k].point());
        if n.z.abs() < 0.5 {
            if let Some(pl) = sim.plane_mut(k) {
                pl.set_point(p - n * 100.0);
            }
        } else if n.z < -0.5 {
            platen = Some(k);
        }
    }
    let platen = platen.expect("a prepared bed has a lid");
    let top = column_top(sim) + 4.0 * reach;
    sim.add_wall(
        Wall::inside_box(Vec3::ZERO, Vec3::new(side, side, h), steel)?
            .with_open_face(BoxFace::ZMin)
            .with_open_face(BoxFace::ZMax),
    )?;
    let upper = sim.add_wall(
        Wall::inside_box(Vec3::new(0.0, 0.0, h), Vec3::new(side, side, top), steel)?
            .with_open_face(BoxFace::ZMin)
            .with_open_face(BoxFace::ZMax),
    )?;
    // Rims as wide as the largest displacement and a particle more, over the box's width.
    let rim = |x0: f64, x1: f64| -> Result<Wall, SimError> {
        let (y0, y1) = (-reach, side + reach);
        let c = [
            Vec3::new(x0, y0, h),
            Vec3::new(x1, y0, h),
            Vec3::new(x1, y1, h),
            Vec3::new(x0, y1, h),
        ];
        Wall::mesh(Mesh::new(&[[c[0], c[1], c[2]], [c[0], c[2], c[3]]])?, Vec3::ZERO, steel)
    };
    let lower_rim = sim.add_wall(rim(side, side + reach)?)?;
    let upper_rim = sim.add_wall(rim(-reach, 0.0)?)?;
    Ok(SplitBox {
        upper,
        lower_rim,
        upper_rim,
        platen,
    })
}

/// Particle mass above the plane z = h, times g (N).
fn weight_above(sim: &Simulation, h: f64, density: f64, g: f64) -> f64 {
    let p = sim.particles();
    p.positions()
        .iter()
        .zip(p.radii())
        .filter(|(x, _)| x.z > h)
        .map(|(_, r)| density * 4.0 / 3.0 * PI * r.powi(3) * g)
        .sum()
}

/// The platen's load (N, pushed up positive).
fn platen_load(sim: &Simulation, k: usize) -> f64 {
    let p = &sim.planes()[k];
    -p.force().dot(p.normal())
}

/// Most spans of [`ShearTest::consolidation_time`] the consolidation takes to bring the load on.
pub const MAX_CONSOLIDATION_SPANS: usize = 10;

/// Steps over which the servo's integral term makes up a steady relative error.
const SERVO_INTEGRAL_STEPS: f64 = 50.0;

/// The platen's load servo: proportional and integral in the relative error of the load, so a
/// specimen that keeps settling or dilating is followed without a standing error, and a load
/// that flickers (few grains touch the platen) averages to the target: the integral takes every
/// step's error unclipped, the moments without contact included.
struct Servo {
    load: f64,
    v_max: f64,
    approach: f64,
    integral: f64,
    touched: bool,
}

impl Servo {
    /// Sets the platen's velocity: along x at `vx` with the box, along z towards the load (at
    /// most `v_max`; `approach` down until the first contact).
    fn drive(&mut self, sim: &mut Simulation, k: usize, vx: f64) {
        let now = platen_load(sim, k);
        self.touched |= now > 0.0;
        let vz = if !self.touched {
            -self.approach
        } else {
            let err = (self.load - now) / self.load;
            self.integral = (self.integral + err / SERVO_INTEGRAL_STEPS).clamp(-1.0, 1.0);
            -self.v_max * (err + self.integral).clamp(-1.0, 1.0)
        };
        if let Some(p) = sim.plane_mut(k) {
            p.velocity = Vec3::new(vx, 0.0, vz);
        }
    }
}

/// Centred moving average over `w` samples (odd; shortened at the ends).
fn smoothed(y: &[f64], w: usize) -> Vec<f64> {
    let half = w / 2;
    (0..y.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(half), (i + half + 1).min(y.len()));
            y[a..b].iter().sum::<f64>() / (b - a) as f64
        })
        .collect()
}

/// Hertz overlap of a particle of radius `r` pressed by `force` on a plane of the pair's
/// effective modulus `e_eff` (m): the servo's scale.
fn hertz_overlap(e_eff: f64, r: f64, force: f64) -> f64 {
    (3.0 * force / (4.0 * e_eff * r.sqrt())).powf(2.0 / 3.0)
}

/// Runs the direct shear test of `bin`'s soil, calling `progress(done, total)` with the shears
/// done (0 while the specimen is prepared).
pub fn run_shear(
    bin: &SoilBin,
    test: &ShearTest,
    mut progress: impl FnMut(usize, usize),
) -> Result<ShearResult, SoilBinError> {
    test.validate(bin)?;
    let started = Instant::now();
    let specimen_bin = test.specimen_bin(bin);
    let (side, h) = (test.side_for(bin), test.half_height_for(bin));
    let total = test.normal_stresses.len();
    progress(0, total);
    let bed = prepare_bed_with(&specimen_bin, |_| {})?;
    let mut warnings: Vec<String> = bed.meta.warnings.iter().map(|w| format!("specimen: {w}")).collect();
    // Grains the compaction's release threw up and that are still in the air belong to no half.
    let dmax = 2.0 * bin.particle_radius * (1.0 + bin.radius_spread);
    let mut sim0 = bed.sim.clone();
    let above = bed.meta.surface_z + 2.0 * dmax;
    let thrown = sim0.retain_particles(|_, x| x.z <= above);
    if thrown > 0 {
        warnings.push(format!(
            "specimen: {thrown} particles thrown above it by the release of the compaction were removed"
        ));
    }
    let particles = sim0.particles().len();
    let mass: f64 = sim0
        .particles()
        .radii()
        .iter()
        .map(|r| bin.soil.density * 4.0 / 3.0 * PI * r.powi(3))
        .sum();
    let bulk_density = mass / (side * side * bed.meta.surface_z);
    let bonds_formed = bed.meta.bonds_formed;
    let rmax = bin.particle_radius * (1.0 + bin.radius_spread);
    let d = 2.0 * bin.particle_radius;
    let reach = test.max_displacement * side + 2.0 * rmax;
    let dt = sim0.time_step()?;
    // The soil–steel pair's effective modulus, as the engine has it.
    let e_eff = sim0
        .particles()
        .materials()
        .first()
        .and_then(|&soil| sim0.materials().pair(soil, bed.meta.steel))
        .map(|p| p.e_eff)
        .ok_or(SimError::InvalidParameter {
            field: "shear.side".into(),
            value: side,
            expected: "a box that holds particles",
        })?;
    let mut runs = Vec::with_capacity(total);
    for (k, &sigma) in test.normal_stresses.iter().enumerate() {
        let mut sim = sim0.clone();
        let b = split_box(&mut sim, side, h, reach, bed.meta.steel)?;
        let g = -sim.options().gravity.z;
        let load = sigma * side * side;
        // The servo moves the platen by a tenth of a contact's Hertz overlap per step at most.
        let contact_force = sigma * d * d;
        let v_max = (0.1 * hertz_overlap(e_eff, bin.particle_radius, contact_force) / dt).max(2.0 * test.shear_speed);
        // Out of contact it closes in faster, as fast as the bin's compaction at most.
        let approach = (10.0 * v_max).min(bin.compaction_speed).max(v_max);
        let mut servo = Servo {
            load,
            v_max,
            approach,
            integral: 0.0,
            touched: false,
        };
        let start = column_top(&sim) + 0.02 * bin.particle_radius;
        if let Some(p) = sim.plane_mut(b.platen) {
            p.set_point(Vec3::new(0.0, 0.0, start));
        }
        // Consolidation under the load, in spans of consolidation_time until the platen carries
        // the load over the last tenth of one (a loose specimen settles a while).
        let n = (test.consolidation_time / dt).ceil() as u64;
        let mut reached = 0.0;
        let mut spans = 0;
        while spans < MAX_CONSOLIDATION_SPANS && (spans == 0 || (reached - 1.0_f64).abs() > 0.1) {
            let mut settled = (0.0, 0u64);
            for i in 0..n {
                servo.drive(&mut sim, b.platen, 0.0);
                sim.step()?;
                if 10 * i >= 9 * n {
                    settled = (settled.0 + platen_load(&sim, b.platen), settled.1 + 1);
                }
            }
            reached = settled.0 / settled.1.max(1) as f64 / load;
            spans += 1;
        }
        let mut run_warnings = Vec::new();
        if (reached - 1.0).abs() > 0.1 {
            run_warnings.push(format!(
                "consolidation: the platen carried {:.0} % of the normal load after {spans} × shear.consolidation_time",
                100.0 * reached
            ));
        }
        let z0 = sim.planes()[b.platen].point().z;
        let broken0 = sim.bonds_broken();
        // The shear.
        let v = test.shear_speed;
        if let Some(w) = sim.wall_mut(b.upper) {
            w.velocity = Vec3::new(v, 0.0, 0.0);
        }
        if let Some(w) = sim.wall_mut(b.upper_rim) {
            w.velocity = Vec3::new(v, 0.0, 0.0);
        }
        let per_sample = ((test.record_interval / dt).round() as u64).max(1);
        let steps = (test.max_displacement * side / (v * dt)).ceil() as u64;
        let mut curve = Vec::with_capacity((steps / per_sample) as usize + 1);
        let (mut acc, mut m) = (Vec3::ZERO, 0u64);
        let mut load_sum = 0.0;
        for step in 1..=steps {
            servo.drive(&mut sim, b.platen, v);
            sim.step()?;
            let on_upper =
                sim.walls()[b.upper].force() + sim.walls()[b.lower_rim].force() + sim.planes()[b.platen].force();
            acc += on_upper;
            let l = platen_load(&sim, b.platen);
            load_sum += l;
            m += 1;
            if m == per_sample || step == steps {
                let f = acc / m as f64;
                let delta = v * step as f64 * dt;
                let area = side * (side - delta);
                let w = weight_above(&sim, h, bin.soil.density, g);
                curve.push(ShearSample {
                    displacement: delta,
                    shear_stress: -f.x / area,
                    normal_stress: (f.z + w) / area,
                    dilation: sim.planes()[b.platen].point().z - z0,
                    bonds_intact: sim.bonds_intact(),
                });
                acc = Vec3::ZERO;
                m = 0;
            }
        }
        let w = test.smoothing | 1;
        let tau = smoothed(&curve.iter().map(|s| s.shear_stress).collect::<Vec<_>>(), w);
        let sig = smoothed(&curve.iter().map(|s| s.normal_stress).collect::<Vec<_>>(), w);
        let (ip, &peak) = tau
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("the shear records 2 × smoothing samples at least");
        let peak_at_end = ip + w / 2 >= tau.len() - 1;
        if peak_at_end {
            run_warnings.push(format!(
                "no peak before δ = {:.1} mm: the stress there is taken as the failure (ASTM D3080)",
                1e3 * curve[curve.len() - 1].displacement
            ));
        }
        let tail = &curve[curve.len() - (curve.len() / 5).max(1)..];
        let end_shear_stress = tail.iter().map(|s| s.shear_stress).sum::<f64>() / tail.len() as f64;
        let sigma_peak = sig[ip];
        let inertial_number =
            v / (SHEAR_BAND_DIAMETERS * d) * d * (bin.soil.density / sigma_peak.max(f64::MIN_POSITIVE)).sqrt();
        if inertial_number.is_nan() || inertial_number > MAX_INERTIAL_NUMBER {
            run_warnings.push(format!(
                "not quasi-static: inertial number {inertial_number:.2e} > {MAX_INERTIAL_NUMBER:e} at the peak (lower shear.shear_speed)"
            ));
        }
        let load_error = load_sum / steps as f64 / load - 1.0;
        if load_error.abs() > 0.05 {
            run_warnings.push(format!(
                "the platen's mean load was {:+.1} % off the normal load (the servo lags the dilation)",
                100.0 * load_error
            ));
        }
        let escaped = sim
            .particles()
            .positions()
            .iter()
            .filter(|x| {
                let lower = x.z < h && (x.x < 0.0 || x.x > side);
                let out = x.x < -reach || x.x > side + reach || x.y < -rmax || x.y > side + rmax || x.z < -rmax;
                lower || out
            })
            .count();
        if escaped > 0 {
            run_warnings.push(format!("{escaped} particles left the box"));
        }
        warnings.extend(run_warnings.iter().map(|w| format!("σn = {sigma} Pa: {w}")));
        runs.push(ShearRun {
            target_normal_stress: sigma,
            peak_shear_stress: peak,
            normal_stress_at_peak: sigma_peak,
            displacement_at_peak: curve[ip].displacement,
            peak_at_end,
            end_shear_stress,
            dilation_at_peak: curve[ip].dilation,
            bonds_broken: sim.bonds_broken() - broken0,
            inertial_number,
            load_error,
            escaped,
            curve,
            warnings: run_warnings,
        });
        progress(k + 1, total);
    }
    let points: Vec<(f64, f64)> = runs
        .iter()
        .map(|r| (r.normal_stress_at_peak, r.peak_shear_stress))
        .collect();
    let mohr_coulomb = mohr_coulomb(&points);
    if mohr_coulomb.is_none() {
        warnings.push("no Mohr–Coulomb line: the peaks' normal stresses do not differ".into());
    }
    Ok(ShearResult {
        side,
        half_height: h,
        particles,
        bulk_density,
        bonds_formed,
        runs,
        mohr_coulomb,
        time_step: dt,
        wall_time_s: started.elapsed().as_secs_f64(),
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mohr_coulomb_recovers_an_exact_line_and_its_scatter() {
        let (c, phi) = (2500.0_f64, 32.0_f64);
        let t = phi.to_radians().tan();
        let exact: Vec<(f64, f64)> = [1e3, 2e3, 4e3, 8e3].iter().map(|&s| (s, c + s * t)).collect();
        let m = mohr_coulomb(&exact).unwrap();
        assert!((m.cohesion_pa - c).abs() < 1e-6);
        assert!((m.friction_angle_deg - phi).abs() < 1e-9);
        assert!((m.r2 - 1.0).abs() < 1e-12);
        assert!(m.cohesion_se_pa.unwrap() < 1e-6);
        // Scatter about the line: the estimates move, and their standard errors say by how much.
        let noisy: Vec<(f64, f64)> = exact
            .iter()
            .zip([40.0, -60.0, 50.0, -20.0])
            .map(|(&(s, y), e)| (s, y + e))
            .collect();
        let m = mohr_coulomb(&noisy).unwrap();
        assert!((m.cohesion_pa - c).abs() < 3.0 * m.cohesion_se_pa.unwrap());
        assert!(m.r2 < 1.0 && m.r2 > 0.99);
        assert!(mohr_coulomb(&exact[..1]).is_none());
        assert!(mohr_coulomb(&[(1e3, 1.0), (1e3, 2.0)]).is_none());
    }

    #[test]
    fn smoothing_is_a_centred_mean_shortened_at_the_ends() {
        let y = [0.0, 3.0, 6.0, 3.0, 0.0];
        assert_eq!(smoothed(&y, 3), vec![1.5, 3.0, 4.0, 3.0, 1.5]);
        assert_eq!(smoothed(&y, 1), y.to_vec());
    }

    #[test]
    fn the_servo_scale_is_the_hertz_overlap() {
        let bin = SoilBin::coarse();
        let (r, f) = (bin.particle_radius, 0.1);
        // Hertz back: F = 4/3 E* √R δ^{3/2}.
        let e = |g: f64, nu: f64| (1.0 - nu * nu) / (2.0 * g * (1.0 + nu));
        let e_star = 1.0
            / (e(bin.soil.shear_modulus, bin.soil.poisson_ratio) + e(bin.steel.shear_modulus, bin.steel.poisson_ratio));
        let d = hertz_overlap(e_star, r, f);
        assert!((4.0 / 3.0 * e_star * r.sqrt() * d.powf(1.5) - f).abs() < 1e-12);
    }

    #[test]
    fn bad_settings_name_their_field() {
        let bin = SoilBin::coarse();
        let bad = |t: ShearTest| t.validate(&bin).unwrap_err().to_string();
        let e = bad(ShearTest {
            normal_stresses: vec![1e3],
            ..ShearTest::default()
        });
        assert!(e.contains("shear.normal_stresses"), "{e}");
        let e = bad(ShearTest {
            normal_stresses: vec![1e3, -1.0],
            ..ShearTest::default()
        });
        assert!(e.contains("shear.normal_stresses[1]"), "{e}");
        let e = bad(ShearTest {
            side: Some(0.01),
            ..ShearTest::default()
        });
        assert!(e.contains("shear.side"), "{e}");
        let e = bad(ShearTest {
            max_displacement: 0.6,
            ..ShearTest::default()
        });
        assert!(e.contains("shear.max_displacement"), "{e}");
        let e = bad(ShearTest {
            shear_speed: f64::NAN,
            ..ShearTest::default()
        });
        assert!(e.contains("shear.shear_speed"), "{e}");
    }
}
