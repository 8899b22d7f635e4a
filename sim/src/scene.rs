//! Scene files: a simulation described in TOML, SI units throughout.
//!
//! ```toml
//! gravity = [0.0, 0.0, -9.81]            # optional, m/s²
//! domain = { min = [-1, -1, -1], max = [1, 1, 1] }  # optional: particles leaving it are removed
//!
//! [time]
//! rayleigh_fraction = 0.2                # or dt = 1e-6 (s); default 0.2 of the Rayleigh time
//! end_time = 0.05                        # s
//! output_interval = 0.01                 # s, optional
//! expected_impact_speed = 1.0            # m/s, optional (Hertz contact-time check)
//! allow_large_time_step = false          # optional, as the CLI's --force
//!
//! [[material]]
//! name = "glass"
//! shear_modulus = 1e8                    # Pa
//! poisson = 0.25
//! density = 2500.0                       # kg/m³
//!
//! [[interaction]]
//! a = "glass"
//! b = "glass"
//! restitution = 0.5
//! static_friction = 0.5
//! rolling_friction = 0.05                # optional, default 0
//! surface_energy = 0.0                   # optional, J/m², default 0
//! [interaction.bond]                     # optional, EDEM bonding
//! normal_stiffness = 1e12                # N/m³
//! shear_stiffness = 5e11
//! critical_normal_stress = 1e6           # Pa
//! critical_shear_stress = 1e6
//! disk_radius_scale = 1.0                # or disk_radius = 1e-3 (m)
//! contact_radius_scale = 1.0             # or contact_radius = 1e-3 (m)
//! formation_time = 0.0                   # s
//!
//! [[particles]]
//! material = "glass"
//! list = [ { position = [0, 0, 0.01], radius = 1e-3, velocity = [0, 0, -1] } ]
//!
//! [[particles]]
//! material = "glass"
//! [particles.generate]
//! region = { box = { min = [0, 0, 0], max = [0.01, 0.01, 0.01] } }
//! # or region = { cylinder = { center = [0, 0], radius = 0.01, z_min = 0, z_max = 0.02 } }
//! radius = { uniform = { min = 4e-4, max = 6e-4 } }
//! # or { constant = 5e-4 }, { normal = { mean, std, min, max } }, { discrete = { radii, weights } }
//! solid_fraction = 0.3                   # or bulk_density = 750.0 (kg/m³)
//! seed = 1
//! layers = 1                             # optional: insert in slabs from the bottom ...
//! settle_time = 0.0                      # ... settling this long (s) after each
//!
//! [[plane]]
//! point = [0, 0, 0]
//! normal = [0, 0, 1]
//! material = "glass"
//! velocity = [0, 0, 0]                   # optional, m/s
//!
//! [[wall]]                               # exactly one of box, cylinder, mesh
//! material = "glass"
//! box = { min = [0, 0, 0], max = [0.01, 0.01, 0.02], open = ["z_max"] }   # particles inside
//! # cylinder = { base = [0, 0, 0], axis = [0, 0, 1], radius = 0.01, height = 0.02, side = "inside" }
//! # mesh = { stl = "blade.stl", scale = 1e-3, translate = [0, 0, 0], pivot = [0, 0, 0] }
//! velocity = [0, 0, 0]                   # optional, m/s
//! angular_velocity = [0, 0, 0]           # optional, rad/s, about the body origin
//! record_facets = false                  # optional: per-facet forces in the outputs
//!
//! [contact]                              # optional
//! rolling = "constant_torque"            # or "epsd" (with rolling_viscous_damping = 0.3)
//! sliding = "liggghts"                   # or "dem_engine"
//! history = "rotate"                     # or "project"
//! clip_attractive_normal = false
//!
//! [numerics]                             # optional
//! neighbour_skin = 1e-4                  # m; default 0.1 x the largest diameter
//! threads = 0                            # 0 = all cores
//! sort_every = 0                         # steps between spatial re-sorts; 0 = never
//!
//! [output]                               # optional; relative paths: scene file's directory
//! vtk = "vtk"                            # directory of .vtp files and a .pvd series
//! hdf5 = "series.h5"                     # time series (crate::output::series)
//! checkpoint = "state.ckpt"              # written at the end ...
//! checkpoint_interval = 0.01             # ... and every this many seconds (optional)
//! ```
//!
//! `[[interaction]]` also takes `cohesion_energy_density` (J/m³, LIGGGHTS `sjkr`, default 0).
//! The full reference with units and defaults is `docs/scenes.md`; [`Scene::run`] and
//! [`Scene::runner`] run a scene with its outputs and restart from a checkpoint.
//!
//! Unknown keys are errors. Every error names the file, the line and the field, e.g.
//! `scene.toml:12: material[0].poisson: invalid ... = 0.7: expected in (-1, 0.5)`. Build order:
//! materials, interactions, planes, walls, then particle blocks in file order (a generated block
//! avoids the particles before it and may settle under the planes and walls).

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::bond::{BondContactRadius, BondDiskRadius, BondParams};
use crate::contact::{ContactOptions, HistoryUpdate, RollingModel, SlidingConvention};
use crate::error::SimError;
use crate::generate::{self, Fill, FillReport, RadiusDistribution, Region, MAX_FILL_LAYERS};
use crate::geometry::{BoxFace, CylinderSide, Plane, Wall};
use crate::material::{Interaction, Material, MaterialId, MaterialTable};
use crate::mesh::Mesh;
use crate::output::{OutputError, VtkFrames};
use crate::particles::ParticleSpec;
use crate::sim::{SimOptions, Simulation, TimeStep, MAX_STEPS};
use crate::vec3::Vec3;

/// A scene error: file, line (1-based, when known), the field in scene terms and the message.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneError {
    /// The scene file (or the name given to [`Scene::parse`]).
    pub file: String,
    /// 1-based line of the offending key or table, when known.
    pub line: Option<usize>,
    /// The field, e.g. `material[0].poisson` or `time.end_time`.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}: {}: {}", self.file, l, self.field, self.message),
            None => write!(f, "{}: {}: {}", self.file, self.field, self.message),
        }
    }
}

impl std::error::Error for SceneError {}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneDef {
    gravity: Option<[f64; 3]>,
    domain: Option<BoxDef>,
    time: TimeDef,
    #[serde(default)]
    material: Vec<MaterialDef>,
    #[serde(default)]
    interaction: Vec<InteractionDef>,
    #[serde(default)]
    particles: Vec<ParticlesDef>,
    #[serde(default)]
    plane: Vec<PlaneDef>,
    #[serde(default)]
    wall: Vec<WallDef>,
    contact: Option<ContactDef>,
    numerics: Option<NumericsDef>,
    output: Option<OutputDef>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct BoxDef {
    min: [f64; 3],
    max: [f64; 3],
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct TimeDef {
    dt: Option<f64>,
    rayleigh_fraction: Option<f64>,
    end_time: f64,
    output_interval: Option<f64>,
    expected_impact_speed: Option<f64>,
    #[serde(default)]
    allow_large_time_step: bool,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialDef {
    name: String,
    shear_modulus: f64,
    poisson: f64,
    density: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct InteractionDef {
    a: String,
    b: String,
    restitution: f64,
    static_friction: f64,
    #[serde(default)]
    rolling_friction: f64,
    #[serde(default)]
    surface_energy: f64,
    #[serde(default)]
    cohesion_energy_density: f64,
    bond: Option<BondDef>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct BondDef {
    normal_stiffness: f64,
    shear_stiffness: f64,
    critical_normal_stress: f64,
    critical_shear_stress: f64,
    disk_radius_scale: Option<f64>,
    disk_radius: Option<f64>,
    contact_radius_scale: Option<f64>,
    contact_radius: Option<f64>,
    #[serde(default)]
    formation_time: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ParticlesDef {
    material: String,
    list: Option<Vec<ParticleDef>>,
    generate: Option<GenerateDef>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ParticleDef {
    position: [f64; 3],
    radius: f64,
    velocity: Option<[f64; 3]>,
    angular_velocity: Option<[f64; 3]>,
    #[serde(default)]
    fixed: bool,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct GenerateDef {
    region: RegionDef,
    radius: RadiusDef,
    solid_fraction: Option<f64>,
    bulk_density: Option<f64>,
    #[serde(default)]
    seed: u64,
    velocity: Option<[f64; 3]>,
    max_attempts: Option<u32>,
    layers: Option<usize>,
    settle_time: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
enum RegionDef {
    Box {
        min: [f64; 3],
        max: [f64; 3],
    },
    Cylinder {
        center: [f64; 2],
        radius: f64,
        z_min: f64,
        z_max: f64,
    },
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
enum RadiusDef {
    Constant(f64),
    Uniform { min: f64, max: f64 },
    Normal { mean: f64, std: f64, min: f64, max: f64 },
    Discrete { radii: Vec<f64>, weights: Vec<f64> },
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlaneDef {
    point: [f64; 3],
    normal: [f64; 3],
    material: String,
    velocity: Option<[f64; 3]>,
    angular_velocity: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct WallDef {
    material: String,
    #[serde(rename = "box")]
    inside_box: Option<WallBoxDef>,
    cylinder: Option<WallCylinderDef>,
    mesh: Option<WallMeshDef>,
    velocity: Option<[f64; 3]>,
    angular_velocity: Option<[f64; 3]>,
    #[serde(default)]
    record_facets: bool,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct WallBoxDef {
    min: [f64; 3],
    max: [f64; 3],
    #[serde(default)]
    open: Vec<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct WallCylinderDef {
    base: [f64; 3],
    axis: Option<[f64; 3]>,
    radius: f64,
    height: f64,
    side: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct WallMeshDef {
    stl: String,
    scale: Option<f64>,
    translate: Option<[f64; 3]>,
    pivot: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ContactDef {
    rolling: Option<String>,
    rolling_viscous_damping: Option<f64>,
    sliding: Option<String>,
    history: Option<String>,
    #[serde(default)]
    clip_attractive_normal: bool,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct NumericsDef {
    neighbour_skin: Option<f64>,
    threads: Option<usize>,
    sort_every: Option<u64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct OutputDef {
    vtk: Option<String>,
    hdf5: Option<String>,
    checkpoint: Option<String>,
    checkpoint_interval: Option<f64>,
}

/// Box face names of `[[wall]] box.open`, in [`BoxFace`] order.
const BOX_FACES: [(&str, BoxFace); 6] = [
    ("x_min", BoxFace::XMin),
    ("x_max", BoxFace::XMax),
    ("y_min", BoxFace::YMin),
    ("y_max", BoxFace::YMax),
    ("z_min", BoxFace::ZMin),
    ("z_max", BoxFace::ZMax),
];

/// A parsed scene. [`Scene::build`] turns it into a [`Simulation`].
#[derive(Debug, Clone)]
pub struct Scene {
    file: String,
    source: String,
    def: SceneDef,
    /// Accept a time step above the stability limit (the CLI's `--force`; also `[time]
    /// allow_large_time_step`).
    pub allow_large_time_step: bool,
}

/// What [`Scene::build_with_report`] found besides the simulation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BuildReport {
    /// One report per generated layer, in file order.
    pub fills: Vec<FillReport>,
    /// Ids of particles removed for leaving the `domain` during generation and settling.
    pub removed: Vec<u32>,
}

impl Scene {
    /// Reads and parses the scene file at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Scene, SceneError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| SceneError {
            file: name.clone(),
            line: None,
            field: "file".into(),
            message: format!("cannot read: {e}"),
        })?;
        Scene::parse(&text, &name)
    }

    /// Parses scene text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Scene, SceneError> {
        let def: SceneDef = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| line_of(text, s.start));
            let field = line
                .and_then(|l| text.lines().nth(l - 1))
                .and_then(|l| l.split_once('=').map(|(k, _)| k.trim().to_string()))
                .filter(|k| !k.is_empty() && !k.starts_with('['))
                .map(|k| match line.map(|l| table_path(text, l)) {
                    Some(t) if !t.is_empty() => format!("{t}.{k}"),
                    _ => k,
                })
                .unwrap_or_else(|| "toml".into());
            SceneError {
                file: file.to_string(),
                line,
                field,
                message: e.message().trim().to_string(),
            }
        })?;
        let allow = def.time.allow_large_time_step;
        Ok(Scene {
            file: file.to_string(),
            source: text.to_string(),
            def,
            allow_large_time_step: allow,
        })
    }

    /// End of the run (s).
    pub fn end_time(&self) -> f64 {
        self.def.time.end_time
    }

    /// Output interval (s), if given.
    pub fn output_interval(&self) -> Option<f64> {
        self.def.time.output_interval
    }

    /// The domain box (min, max) outside which particles are removed, if given.
    pub fn domain(&self) -> Option<(Vec3, Vec3)> {
        self.def.domain.map(|d| (d.min.into(), d.max.into()))
    }

    /// The file name used in errors.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// Builds the simulation: materials, interactions, planes, walls, then the particle blocks
    /// (generated ones settle if asked). The time step is resolved and checked here.
    pub fn build(&self) -> Result<Simulation, SceneError> {
        self.build_with_report().map(|(s, _)| s)
    }

    /// The simulation without its particles (materials, interactions, options, planes and walls),
    /// not prepared: what a checkpoint of this scene is restored into
    /// ([`crate::output::read_checkpoint`] replaces particles, poses and history).
    pub fn build_for_restart(&self) -> Result<Simulation, SceneError> {
        self.check_time_and_output()?;
        self.build_geometry()
    }

    /// As [`Scene::build`], also returning the generation reports.
    pub fn build_with_report(&self) -> Result<(Simulation, BuildReport), SceneError> {
        self.check_time_and_output()?;
        let mut sim = self.build_geometry()?;
        let d = &self.def;
        let part_mats: Vec<MaterialId> = d
            .particles
            .iter()
            .enumerate()
            .map(|(k, p)| self.material_id(sim.materials(), &p.material, Section::Particles, k, "material"))
            .collect::<Result<_, _>>()?;

        // Particles.
        let mut report = BuildReport::default();
        for (k, block) in d.particles.iter().enumerate() {
            let m = part_mats[k];
            match (&block.list, &block.generate) {
                (Some(list), None) => {
                    for (j, p) in list.iter().enumerate() {
                        let mut s = ParticleSpec::new(p.position.into(), p.radius, m)
                            .with_velocity(p.velocity.unwrap_or_default().into())
                            .with_angular_velocity(p.angular_velocity.unwrap_or_default().into());
                        if p.fixed {
                            s = s.fixed();
                        }
                        sim.add_particle(s).map_err(|e| self.list_err(k, j, e))?;
                    }
                }
                (None, Some(g)) => {
                    let density = sim.materials().material(m).map_or(1.0, |x| x.density);
                    let (fill, layers, settle) = self.fill_of(g, m, density, k)?;
                    let reports = generate::fill_in_layers(&mut sim, &fill, layers, settle)
                        .map_err(|e| self.sim_err(Section::Particles, Some(k), e))?;
                    report.fills.extend(reports);
                }
                _ => {
                    return Err(self.err_at(Section::Particles, "list", Some(k))(
                        "give exactly one of list or [particles.generate]".into(),
                    ))
                }
            }
        }
        if let Some((lo, hi)) = self.domain() {
            report.removed = generate::remove_escaped(&mut sim, lo, hi);
        }
        sim.prepare().map_err(|e| self.sim_err(Section::Top, None, e))?;
        Ok((sim, report))
    }

    /// Checks the `[time]` and `[output]` values, and the domain, that the engine does not check
    /// itself.
    fn check_time_and_output(&self) -> Result<(), SceneError> {
        if let Some(d) = &self.def.domain {
            // A NaN or inverted bound would silently remove every particle.
            if d.min.iter().chain(&d.max).any(|v| !v.is_finite()) || (0..3).any(|k| d.max[k] <= d.min[k]) {
                return Err(self.err_at(Section::Top, "domain", None)(format!(
                    "invalid box min {:?}, max {:?}: expected finite bounds with max above min on every axis",
                    d.min, d.max
                )));
            }
        }
        let t = &self.def.time;
        let positive = |sec: Section, key: &str, v: f64, expected: &str| -> Result<(), SceneError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(self.err_at(sec, key, None)(format!(
                    "invalid value {v}: expected {expected}"
                )))
            }
        };
        if !(t.end_time.is_finite() && t.end_time >= 0.0) {
            return Err(self.err_at(Section::Time, "end_time", None)(format!(
                "invalid value {}: expected >= 0 s",
                t.end_time
            )));
        }
        if let Some(o) = t.output_interval {
            positive(Section::Time, "output_interval", o, "> 0 s")?;
        }
        if let Some(v) = t.expected_impact_speed {
            positive(Section::Time, "expected_impact_speed", v, "> 0 m/s")?;
        }
        if let Some(o) = &self.def.output {
            if let Some(c) = o.checkpoint_interval {
                positive(Section::Output, "checkpoint_interval", c, "> 0 s")?;
                if o.checkpoint.is_none() {
                    return Err(self.err_at(Section::Output, "checkpoint_interval", None)(
                        "checkpoint_interval needs checkpoint = \"file\"".into(),
                    ));
                }
            }
            for (key, v) in [("vtk", &o.vtk), ("hdf5", &o.hdf5), ("checkpoint", &o.checkpoint)] {
                if v.as_deref().is_some_and(|p| p.trim().is_empty()) {
                    return Err(self.err_at(Section::Output, key, None)("empty path".into()));
                }
            }
        }
        Ok(())
    }

    /// The engine options from `gravity`, `[time]`, `[contact]` and `[numerics]`.
    fn options(&self) -> Result<SimOptions, SceneError> {
        let d = &self.def;
        let t = &d.time;
        let time_step = match (t.dt, t.rayleigh_fraction) {
            (Some(_), Some(_)) => {
                return Err(self.err_at(Section::Time, "rayleigh_fraction", None)(
                    "give either dt or rayleigh_fraction, not both".into(),
                ))
            }
            (Some(dt), None) => TimeStep::Fixed(dt),
            (None, Some(f)) => TimeStep::RayleighFraction(f),
            (None, None) => TimeStep::RayleighFraction(0.2),
        };
        let defaults = SimOptions::default();
        let mut opts = SimOptions {
            gravity: d.gravity.map_or(defaults.gravity, Vec3::from),
            time_step,
            allow_large_time_step: self.allow_large_time_step,
            expected_impact_speed: t.expected_impact_speed,
            ..defaults
        };
        if let Some(c) = &d.contact {
            opts.contact = self.contact_options(c)?;
        }
        if let Some(n) = &d.numerics {
            opts.neighbour_skin = n.neighbour_skin;
            if let Some(th) = n.threads {
                opts.threads = th;
            }
            if let Some(k) = n.sort_every {
                opts.sort_every = k;
            }
        }
        Ok(opts)
    }

    fn contact_options(&self, c: &ContactDef) -> Result<ContactOptions, SceneError> {
        let mut o = ContactOptions {
            clip_attractive_normal: c.clip_attractive_normal,
            ..ContactOptions::default()
        };
        let rolling = match &c.rolling {
            Some(r) => self.choice(
                Section::Contact,
                "rolling",
                None,
                r,
                &[("constant_torque", false), ("epsd", true)],
            )?,
            None => false,
        };
        o.rolling = match (rolling, c.rolling_viscous_damping) {
            // Checked (>= 0) by the engine, whose error is mapped back to this key.
            (true, eta) => RollingModel::Epsd {
                viscous_damping: eta.unwrap_or(0.0),
            },
            (false, None) => RollingModel::ConstantTorque,
            (false, Some(_)) => {
                return Err(self.err_at(Section::Contact, "rolling_viscous_damping", None)(
                    "only used with rolling = \"epsd\"".into(),
                ))
            }
        };
        if let Some(v) = &c.sliding {
            o.sliding = self.choice(
                Section::Contact,
                "sliding",
                None,
                v,
                &[
                    ("liggghts", SlidingConvention::Liggghts),
                    ("dem_engine", SlidingConvention::DemEngine),
                ],
            )?;
        }
        if let Some(v) = &c.history {
            o.history = self.choice(
                Section::Contact,
                "history",
                None,
                v,
                &[("rotate", HistoryUpdate::Rotate), ("project", HistoryUpdate::Project)],
            )?;
        }
        Ok(o)
    }

    /// `value` looked up among the named `options` of `key`, or an error listing them.
    fn choice<T: Copy>(
        &self,
        sec: Section,
        key: &str,
        k: Option<usize>,
        value: &str,
        options: &[(&str, T)],
    ) -> Result<T, SceneError> {
        options
            .iter()
            .find(|(n, _)| *n == value)
            .map(|(_, v)| *v)
            .ok_or_else(|| {
                let names: Vec<String> = options.iter().map(|(n, _)| format!("\"{n}\"")).collect();
                self.err_at(sec, key, k)(format!(
                    "unknown value \"{value}\": expected one of {}",
                    names.join(", ")
                ))
            })
    }

    fn material_id(
        &self,
        mats: &MaterialTable,
        name: &str,
        sec: Section,
        k: usize,
        key: &str,
    ) -> Result<MaterialId, SceneError> {
        mats.id_of(name)
            .ok_or_else(|| self.err_at(sec, key, Some(k))(format!("unknown material \"{name}\"")))
    }

    /// Materials, interactions, options, planes and walls.
    fn build_geometry(&self) -> Result<Simulation, SceneError> {
        let d = &self.def;
        let opts = self.options()?;

        // Materials.
        let mut mats = MaterialTable::new();
        for (k, m) in d.material.iter().enumerate() {
            if mats.id_of(&m.name).is_some() {
                return Err(self.err_at(Section::Material, "name", Some(k))(format!(
                    "material \"{}\" is defined twice",
                    m.name
                )));
            }
            mats.add(Material::new(&m.name, m.shear_modulus, m.poisson, m.density))
                .map_err(|e| self.sim_err(Section::Material, Some(k), e))?;
        }

        // Interactions and bonds.
        for (k, it) in d.interaction.iter().enumerate() {
            let a = self.material_id(&mats, &it.a, Section::Interaction, k, "a")?;
            let b = self.material_id(&mats, &it.b, Section::Interaction, k, "b")?;
            let inter = Interaction::new(it.restitution, it.static_friction, it.rolling_friction)
                .with_surface_energy(it.surface_energy)
                .with_cohesion_energy_density(it.cohesion_energy_density);
            mats.set_interaction(a, b, inter)
                .map_err(|e| self.sim_err(Section::Interaction, Some(k), e))?;
            if let Some(bd) = &it.bond {
                let bp = self.bond_params(bd, k)?;
                mats.set_bond(a, b, bp)
                    .map_err(|e| self.sim_err(Section::Interaction, Some(k), e))?;
            }
        }
        let plane_mats: Vec<MaterialId> = d
            .plane
            .iter()
            .enumerate()
            .map(|(k, p)| self.material_id(&mats, &p.material, Section::Plane, k, "material"))
            .collect::<Result<_, _>>()?;
        let walls: Vec<Wall> = d
            .wall
            .iter()
            .enumerate()
            .map(|(k, w)| {
                let m = self.material_id(&mats, &w.material, Section::Wall, k, "material")?;
                self.wall(w, m, k)
            })
            .collect::<Result<_, _>>()?;

        let mut sim = Simulation::new(mats, opts).map_err(|e| self.sim_err(Section::Top, None, e))?;

        // Planes.
        for (k, p) in d.plane.iter().enumerate() {
            let plane = Plane::new(p.point.into(), p.normal.into(), plane_mats[k])
                .map_err(|e| self.sim_err(Section::Plane, Some(k), e))?;
            let (v, w) = self.motion(Section::Plane, k, p.velocity, p.angular_velocity)?;
            sim.add_plane(plane.with_velocity(v).with_angular_velocity(w))
                .map_err(|e| self.sim_err(Section::Plane, Some(k), e))?;
        }
        // Walls.
        for (k, w) in walls.into_iter().enumerate() {
            sim.add_wall(w).map_err(|e| self.sim_err(Section::Wall, Some(k), e))?;
        }
        Ok(sim)
    }

    /// Prescribed velocity and angular velocity of the `k`-th plane or wall, checked finite.
    fn motion(
        &self,
        sec: Section,
        k: usize,
        velocity: Option<[f64; 3]>,
        angular_velocity: Option<[f64; 3]>,
    ) -> Result<(Vec3, Vec3), SceneError> {
        let v: Vec3 = velocity.unwrap_or_default().into();
        let w: Vec3 = angular_velocity.unwrap_or_default().into();
        for (key, x) in [("velocity", v), ("angular_velocity", w)] {
            if !x.is_finite() {
                return Err(self.err_at(sec, key, Some(k))("must be finite".into()));
            }
        }
        Ok((v, w))
    }

    /// The `k`-th `[[wall]]` with material `m`.
    fn wall(&self, w: &WallDef, m: MaterialId, k: usize) -> Result<Wall, SceneError> {
        let err = |key: &str, msg: String| self.err_at(Section::Wall, key, Some(k))(msg);
        // An engine error about `field` of shape table `shape`, under that table's name.
        let engine = |shape: &str, e: SimError| {
            let key = match &e {
                SimError::InvalidParameter { field, .. } => engine_key(field),
                _ => String::new(),
            };
            let key = if key.is_empty() || key == shape {
                shape.to_string()
            } else {
                format!("{shape}.{key}")
            };
            err(&key, e.to_string())
        };
        let wall = match (&w.inside_box, &w.cylinder, &w.mesh) {
            (Some(b), None, None) => {
                let mut wall = Wall::inside_box(b.min.into(), b.max.into(), m).map_err(|e| engine("box", e))?;
                for face in &b.open {
                    let f = self.choice(Section::Wall, "box.open", Some(k), face, &BOX_FACES)?;
                    wall = wall.with_open_face(f);
                }
                wall
            }
            (None, Some(c), None) => {
                let side = match &c.side {
                    Some(s) => self.choice(
                        Section::Wall,
                        "cylinder.side",
                        Some(k),
                        s,
                        &[("inside", CylinderSide::Inside), ("outside", CylinderSide::Outside)],
                    )?,
                    None => CylinderSide::Inside,
                };
                let axis = c.axis.unwrap_or([0.0, 0.0, 1.0]);
                Wall::cylinder(c.base.into(), axis.into(), c.radius, c.height, side, m)
                    .map_err(|e| engine("cylinder", e))?
            }
            (None, None, Some(mesh)) => self.mesh_wall(mesh, m, k)?,
            _ => return Err(err("material", "give exactly one of box, cylinder or mesh".into())),
        };
        let (v, om) = self.motion(Section::Wall, k, w.velocity, w.angular_velocity)?;
        let wall = wall.with_velocity(v).with_angular_velocity(om);
        Ok(if w.record_facets {
            wall.with_facet_forces()
        } else {
            wall
        })
    }

    /// A mesh wall from an STL file (relative to the scene file's directory), scaled then
    /// translated.
    fn mesh_wall(&self, mesh: &WallMeshDef, m: MaterialId, k: usize) -> Result<Wall, SceneError> {
        let err = |key: &str, msg: String| self.err_at(Section::Wall, key, Some(k))(msg);
        let scale = mesh.scale.unwrap_or(1.0);
        if !(scale.is_finite() && scale > 0.0) {
            return Err(err("mesh.scale", format!("invalid value {scale}: expected > 0")));
        }
        let translate: Vec3 = mesh.translate.unwrap_or_default().into();
        let pivot: Vec3 = mesh.pivot.unwrap_or_default().into();
        for (key, x) in [("mesh.translate", translate), ("mesh.pivot", pivot)] {
            if !x.is_finite() {
                return Err(err(key, "must be finite".into()));
            }
        }
        let path = self.base_dir().join(&mesh.stl);
        let tris = crate::stl::read_stl(&path).map_err(|e| err("mesh.stl", e.to_string()))?;
        let tris: Vec<[Vec3; 3]> = tris.iter().map(|t| t.map(|v| v * scale + translate)).collect();
        let built = Mesh::new(&tris).map_err(|e| err("mesh.stl", format!("{}: {e}", path.display())))?;
        Wall::mesh(built, pivot, m).map_err(|e| err("mesh.pivot", e.to_string()))
    }

    /// The directory of the scene file: relative STL and output paths resolve against it.
    pub fn base_dir(&self) -> PathBuf {
        Path::new(&self.file)
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default()
    }

    fn bond_params(&self, b: &BondDef, k: usize) -> Result<BondParams, SceneError> {
        let both =
            |x: &str| self.err_at(Section::Interaction, x, Some(k))(format!("give either {x} or {x}_scale, not both"));
        let disk = match (b.disk_radius, b.disk_radius_scale) {
            (Some(_), Some(_)) => return Err(both("disk_radius")),
            (Some(r), None) => BondDiskRadius::Absolute(r),
            (None, Some(s)) => BondDiskRadius::Scale(s),
            (None, None) => BondDiskRadius::Scale(1.0),
        };
        let contact = match (b.contact_radius, b.contact_radius_scale) {
            (Some(_), Some(_)) => return Err(both("contact_radius")),
            (Some(r), None) => BondContactRadius::Absolute(r),
            (None, Some(s)) => BondContactRadius::Scale(s),
            (None, None) => BondContactRadius::Scale(1.0),
        };
        let mut p = BondParams::new(
            b.normal_stiffness,
            b.shear_stiffness,
            b.critical_normal_stress,
            b.critical_shear_stress,
        )
        .with_disk_radius(disk)
        .with_contact_radius(contact);
        p.formation_time = b.formation_time;
        Ok(p)
    }

    fn fill_of(
        &self,
        g: &GenerateDef,
        m: MaterialId,
        density: f64,
        k: usize,
    ) -> Result<(Fill, usize, f64), SceneError> {
        let err = |key: &str, msg: &str| self.err_at(Section::Particles, key, Some(k))(msg.to_string());
        let region = match g.region {
            RegionDef::Box { min, max } => Region::Box {
                min: min.into(),
                max: max.into(),
            },
            RegionDef::Cylinder {
                center,
                radius,
                z_min,
                z_max,
            } => Region::Cylinder {
                center_x: center[0],
                center_y: center[1],
                radius,
                z_min,
                z_max,
            },
        };
        let radii = match &g.radius {
            RadiusDef::Constant(r) => RadiusDistribution::Constant(*r),
            RadiusDef::Uniform { min, max } => RadiusDistribution::Uniform { min: *min, max: *max },
            RadiusDef::Normal { mean, std, min, max } => RadiusDistribution::Normal {
                mean: *mean,
                std: *std,
                min: *min,
                max: *max,
            },
            RadiusDef::Discrete { radii, weights } => RadiusDistribution::Discrete {
                radii: radii.clone(),
                weights: weights.clone(),
            },
        };
        let phi = match (g.solid_fraction, g.bulk_density) {
            (Some(f), None) => f,
            (None, Some(b)) => {
                if !(b.is_finite() && b > 0.0 && b < density) {
                    return Err(err(
                        "bulk_density",
                        &format!("invalid value {b}: expected in (0, {density}) kg/m^3 (the particle density)"),
                    ));
                }
                Fill::solid_fraction_for_bulk_density(b, density)
            }
            _ => {
                return Err(err(
                    "solid_fraction",
                    "give exactly one of solid_fraction or bulk_density",
                ))
            }
        };
        let mut fill = Fill::new(region, radii, m, phi, g.seed);
        if let Some(v) = g.velocity {
            fill.velocity = v.into();
        }
        if let Some(a) = g.max_attempts {
            fill.max_attempts = a;
        }
        fill.validate("generate")
            .map_err(|e| self.sim_err(Section::Particles, Some(k), e))?;
        let layers = g.layers.unwrap_or(1);
        if !(1..=MAX_FILL_LAYERS).contains(&layers) {
            return Err(err(
                "generate.layers",
                &format!("invalid value {layers}: expected 1 to {MAX_FILL_LAYERS}"),
            ));
        }
        let settle = g.settle_time.unwrap_or(0.0);
        if !(settle.is_finite() && settle >= 0.0) {
            return Err(err(
                "generate.settle_time",
                &format!("invalid value {settle}: expected >= 0 s"),
            ));
        }
        Ok((fill, layers, settle))
    }

    /// An error-maker for `key` in the `k`-th table of `sec`: finds the key's line in the file.
    fn err_at(&self, sec: Section, key: &str, k: Option<usize>) -> impl Fn(String) -> SceneError + '_ {
        let (field, line) = self.locate(sec, key, k);
        move |message| SceneError {
            file: self.file.clone(),
            line,
            field: field.clone(),
            message,
        }
    }

    /// Translates an engine error into the scene's field names and a line.
    fn sim_err(&self, sec: Section, k: Option<usize>, e: SimError) -> SceneError {
        let (key, sec) = match &e {
            SimError::InvalidParameter { field, .. } | SimError::UnknownMaterial { field, .. } => {
                (engine_key(field), sec)
            }
            SimError::TimeStepTooLarge { .. } | SimError::BondTimeStepTooLarge { .. } => {
                let key = if self.def.time.dt.is_some() {
                    "dt"
                } else {
                    "rayleigh_fraction"
                };
                (key.to_string(), Section::Time)
            }
            SimError::MissingInteraction { .. } => ("interaction".to_string(), Section::Top),
            _ => ("".to_string(), sec),
        };
        let (key, sec) = match (key.as_str(), sec) {
            ("dt" | "rayleigh_fraction", _) => (key, Section::Time),
            ("gravity", _) => (key, Section::Top),
            ("neighbour_skin", _) => (key, Section::Numerics),
            ("viscous_damping", _) => ("rolling_viscous_damping".to_string(), Section::Contact),
            _ => (key, sec),
        };
        let k = if sec.is_array() { k } else { None };
        self.err_at(sec, &key, k)(e.to_string())
    }

    /// An engine error for particle `j` of the explicit list of particle block `k`: the line is the
    /// `j`-th line of the block holding a `position` key (one particle per line assumed).
    fn list_err(&self, k: usize, j: usize, e: SimError) -> SceneError {
        let key = match &e {
            SimError::InvalidParameter { field, .. } => engine_key(field),
            _ => String::new(),
        };
        let (_, block_line) = self.locate(Section::Particles, "", Some(k));
        let line = block_line.and_then(|start| {
            self.source
                .lines()
                .enumerate()
                .skip(start)
                .take_while(|(_, l)| !l.trim_start().starts_with("[["))
                .filter(|(_, l)| has_key(l, "position"))
                .nth(j)
                .map(|(i, _)| i + 1)
        });
        SceneError {
            file: self.file.clone(),
            line: line.or(block_line),
            field: format!("particles[{k}].list[{j}].{key}"),
            message: e.to_string(),
        }
    }

    /// Field name and 1-based line of `key` in the `k`-th table of `sec`.
    fn locate(&self, sec: Section, key: &str, k: Option<usize>) -> (String, Option<usize>) {
        let name = sec.name();
        let field = match (name, k) {
            ("", _) => key.to_string(),
            (n, Some(k)) => format!("{n}[{k}].{key}"),
            (n, None) if key.is_empty() => n.to_string(),
            (n, None) => format!("{n}.{key}"),
        };
        let lines: Vec<&str> = self.source.lines().collect();
        // The table's line range: from its header to the next header of another table.
        let (start, end) = match sec {
            Section::Top => (
                0,
                lines
                    .iter()
                    .position(|l| l.trim_start().starts_with('['))
                    .unwrap_or(lines.len()),
            ),
            _ => {
                let header = if sec.is_array() {
                    format!("[[{name}]]")
                } else {
                    format!("[{name}]")
                };
                let mut found = lines
                    .iter()
                    .enumerate()
                    .filter(|(_, l)| strip_comment(l).trim() == header)
                    .map(|(i, _)| i);
                let Some(start) = found.nth(k.unwrap_or(0)) else {
                    return (field, None);
                };
                let sub = format!("[{name}.");
                let end = lines[start + 1..]
                    .iter()
                    .position(|l| {
                        let t = l.trim_start();
                        t.starts_with('[') && !t.starts_with(&sub)
                    })
                    .map_or(lines.len(), |p| start + 1 + p);
                (start, end)
            }
        };
        // The innermost key that appears, e.g. `radius.min` → `min`, else `radius`, else the header.
        let parts: Vec<&str> = key.split('.').filter(|s| !s.is_empty()).collect();
        for part in parts.iter().rev() {
            let part = part.split('[').next().unwrap_or(part);
            for (i, l) in lines.iter().enumerate().take(end).skip(start) {
                if has_key(l, part) {
                    return (field, Some(i + 1));
                }
            }
        }
        let line = if sec == Section::Top { None } else { Some(start + 1) };
        (field, line)
    }
}

/// Which part of the scene an error belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Section {
    Top,
    Time,
    Material,
    Interaction,
    Particles,
    Plane,
    Wall,
    Contact,
    Numerics,
    Output,
}

impl Section {
    fn name(self) -> &'static str {
        match self {
            Section::Top => "",
            Section::Time => "time",
            Section::Material => "material",
            Section::Interaction => "interaction",
            Section::Particles => "particles",
            Section::Plane => "plane",
            Section::Wall => "wall",
            Section::Contact => "contact",
            Section::Numerics => "numerics",
            Section::Output => "output",
        }
    }

    fn is_array(self) -> bool {
        !matches!(
            self,
            Section::Top | Section::Time | Section::Contact | Section::Numerics | Section::Output
        )
    }
}

/// The scene key for an engine field such as `material "soil".poisson_ratio`,
/// `bond "a"-"b".disk_radius.scale`, `particle 3.radius` or `generate.radius.min`.
fn engine_key(field: &str) -> String {
    // Drop the quoted names and the leading object.
    let tail = field.rsplit('"').next().unwrap_or(field);
    let tail = tail.trim_start_matches(|c: char| c != '.');
    let tail = tail.trim_start_matches('.');
    let tail = if tail.is_empty() { field } else { tail };
    let tail = tail.strip_prefix("generate.").unwrap_or(tail);
    match tail {
        "poisson_ratio" => "poisson".into(),
        "disk_radius.scale" => "disk_radius_scale".into(),
        "contact_radius.scale" => "contact_radius_scale".into(),
        "time_step" => "dt".into(),
        "time_step.rayleigh_fraction" => "rayleigh_fraction".into(),
        "normal length" => "normal".into(),
        t => t.split(' ').next().unwrap_or(t).to_string(),
    }
}

/// The table holding 1-based line `line`, e.g. `material[1]` or `particles[0].generate`; empty at
/// the top level.
fn table_path(text: &str, line: usize) -> String {
    let mut counts: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
    let mut path = String::new();
    for l in text.lines().take(line) {
        let t = strip_comment(l).trim();
        if let Some(name) = t.strip_prefix("[[").and_then(|x| x.strip_suffix("]]")) {
            let name = name.trim().to_string();
            let n = counts.entry(name.clone()).or_insert(0);
            path = format!("{name}[{n}]");
            *n += 1;
        } else if let Some(name) = t.strip_prefix('[').and_then(|x| x.strip_suffix(']')) {
            let name = name.trim();
            // A sub-table of the current array entry, e.g. [interaction.bond].
            let parent = path.split('[').next().unwrap_or("").to_string();
            path = match name.strip_prefix(&format!("{parent}.")) {
                Some(sub) if !parent.is_empty() && path.contains('[') => {
                    let base = path.split('.').next().unwrap_or(&path).to_string();
                    format!("{base}.{sub}")
                }
                _ => name.to_string(),
            };
        }
    }
    path
}

fn strip_comment(l: &str) -> &str {
    l.split('#').next().unwrap_or(l)
}

/// True if `line` assigns `key` (at its start or inside an inline table).
fn has_key(line: &str, key: &str) -> bool {
    let l = strip_comment(line);
    let mut rest = l;
    while let Some(p) = rest.find(key) {
        let before = rest[..p].chars().next_back();
        let after = rest[p + key.len()..].trim_start();
        let boundary = before.is_none_or(|c| c == '{' || c == ',' || c.is_whitespace() || c == '.');
        if boundary && after.starts_with('=') {
            return true;
        }
        rest = &rest[p + key.len()..];
    }
    false
}

fn line_of(text: &str, byte: usize) -> usize {
    let b = byte.min(text.len());
    text.as_bytes()[..b].iter().filter(|&&c| c == b'\n').count() + 1
}

/// Where a run's outputs go and what it starts from (the CLI's `--out` and `--restart`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOptions {
    /// Directory that relative `[output]` paths resolve against; default the scene file's
    /// directory. Absolute paths are used as given.
    pub out_dir: Option<PathBuf>,
    /// A checkpoint of this scene to continue from instead of building its particles.
    pub restart: Option<PathBuf>,
}

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scene is invalid (file, line and field named).
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The engine stopped (a NaN, a too-large time step found while stepping).
    #[error("{file}: step {step}: {source}")]
    Sim {
        /// The scene file.
        file: String,
        /// The step at which it stopped.
        step: u64,
        /// The engine's error.
        #[source]
        source: SimError,
    },
    /// An output or the restart checkpoint could not be written or read (file named).
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// What a finished run wrote.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunReport {
    /// Every file written, once each, in the order first written.
    pub files: Vec<PathBuf>,
    /// Output steps written as VTK (a particle `.vtp` each, plus one per box or mesh wall).
    pub vtk_frames: usize,
    /// Rows appended to the HDF5 series.
    pub hdf5_rows: usize,
    /// Checkpoints written.
    pub checkpoints: usize,
    /// Ids of particles removed during the run for leaving the `domain`.
    pub removed: Vec<u32>,
}

/// A scene being run step by step with its outputs (see [`Scene::runner`]): the caller drives
/// [`SceneRunner::step`] (e.g. under a progress bar) and ends with [`SceneRunner::finish`].
///
/// Schedule, on the absolute step count so that a restarted run does exactly what the
/// uninterrupted one does: outputs (VTK, HDF5) every `[time] output_interval` (rounded to whole
/// steps), at the start of a fresh run and at the end; escaped particles removed every output
/// interval (every 1000 steps without one); checkpoints every `[output] checkpoint_interval` and
/// at the end.
#[derive(Debug)]
pub struct SceneRunner {
    sim: Simulation,
    file: String,
    build: BuildReport,
    target_steps: u64,
    output_every: Option<u64>,
    checkpoint_every: Option<u64>,
    check_every: u64,
    domain: Option<(Vec3, Vec3)>,
    vtk: Option<VtkFrames>,
    hdf5: Option<crate::output::OutputWriter>,
    hdf5_path: Option<PathBuf>,
    checkpoint: Option<PathBuf>,
    last_output: Option<u64>,
    last_checkpoint: Option<u64>,
    report: RunReport,
    seen: std::collections::HashSet<PathBuf>,
}

impl Scene {
    /// Where `[output]` key `path` goes: absolute as given, relative against `out_dir` or else the
    /// scene file's directory.
    fn output_path(&self, path: &str, out_dir: Option<&Path>) -> PathBuf {
        let p = Path::new(path);
        if p.is_absolute() {
            return p.to_path_buf();
        }
        match out_dir {
            Some(d) => d.join(p),
            None => self.base_dir().join(p),
        }
    }

    /// Builds the scene (or restores `opts.restart` into it) and opens its outputs; a fresh run
    /// writes its first output step (the initial state) here.
    ///
    /// On restart the HDF5 series goes to `<stem>-from-step-<N>.h5` beside the configured file
    /// (N = the checkpoint's step), so the series of the first part is kept (in `.h5.part` if that
    /// run stopped before finishing); the `.pvd` keeps its
    /// entries up to the checkpoint's time and continues.
    pub fn runner(&self, opts: &RunOptions) -> Result<SceneRunner, RunError> {
        let (mut sim, build) = match &opts.restart {
            Some(ckpt) => {
                let mut sim = self.build_for_restart()?;
                crate::output::read_checkpoint(&mut sim, ckpt)?;
                (sim, BuildReport::default())
            }
            None => self.build_with_report()?,
        };
        let file = self.file.clone();
        let dt = sim.time_step().map_err(|source| RunError::Sim {
            file: file.clone(),
            step: 0,
            source,
        })?;
        // The tolerance keeps an end time that is a multiple of dt from costing an extra step.
        let steps = ((self.end_time() - sim.time()) / dt - 1e-9).ceil().max(0.0);
        // 2^53 steps is beyond any run (and where step counts stop being exact in f64).
        if steps.is_nan() || steps > MAX_STEPS as f64 || sim.step_count().checked_add(steps as u64).is_none() {
            return Err(self.err_at(Section::Time, "end_time", None)(format!(
                "invalid value {}: {steps:e} steps of {dt:e} s, more than the {MAX_STEPS} a run may take",
                self.end_time()
            ))
            .into());
        }
        let remaining = steps as u64;
        let steps_of = |interval: f64| ((interval / dt).round() as u64).max(1);
        let output_every = self.output_interval().map(steps_of);
        let out = self.def.output.as_ref();
        let out_dir = opts.out_dir.as_deref();
        let step = sim.step_count();
        let vtk = match out.and_then(|o| o.vtk.as_deref()) {
            Some(v) => {
                let dir = self.output_path(v, out_dir);
                std::fs::create_dir_all(&dir).map_err(crate::output::io_err(&dir))?;
                let stem = Path::new(&self.file)
                    .file_stem()
                    .map_or_else(|| "scene".to_string(), |s| s.to_string_lossy().into_owned());
                let mut frames = VtkFrames::create(dir, &stem)?;
                if opts.restart.is_some() {
                    frames.keep_until(sim.time())?;
                }
                Some(frames)
            }
            None => None,
        };
        let hdf5 = match out.and_then(|o| o.hdf5.as_deref()) {
            Some(h) => {
                let mut path = self.output_path(h, out_dir);
                if opts.restart.is_some() {
                    let stem = path
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    let ext = path.extension().map(|s| s.to_string_lossy().into_owned());
                    let name = match ext {
                        Some(e) => format!("{stem}-from-step-{step}.{e}"),
                        None => format!("{stem}-from-step-{step}"),
                    };
                    path.set_file_name(name);
                }
                create_parent(&path)?;
                Some((crate::output::OutputWriter::create(&path, &sim)?, path))
            }
            None => None,
        };
        let (hdf5, hdf5_path) = hdf5.map_or((None, None), |(w, p)| (Some(w), Some(p)));
        let checkpoint = match out.and_then(|o| o.checkpoint.as_deref()) {
            Some(c) => {
                let path = self.output_path(c, out_dir);
                create_parent(&path)?;
                Some(path)
            }
            None => None,
        };
        let mut runner = SceneRunner {
            file,
            build,
            target_steps: step + remaining,
            output_every,
            checkpoint_every: out.and_then(|o| o.checkpoint_interval).map(steps_of),
            check_every: output_every.unwrap_or(1000),
            domain: self.domain(),
            vtk,
            hdf5,
            hdf5_path,
            checkpoint,
            last_output: None,
            last_checkpoint: None,
            report: RunReport::default(),
            seen: Default::default(),
            sim,
        };
        if opts.restart.is_none() {
            runner.write_outputs()?;
        } else {
            // The run that wrote the checkpoint wrote this step's outputs already.
            runner.last_output = Some(step);
            runner.last_checkpoint = Some(step);
        }
        Ok(runner)
    }

    /// Runs the scene to its end time with its outputs (no progress display; see
    /// [`Scene::runner`] to drive the steps yourself).
    pub fn run(&self, opts: &RunOptions) -> Result<(Simulation, RunReport), RunError> {
        let mut r = self.runner(opts)?;
        while r.remaining_steps() > 0 {
            r.step()?;
        }
        r.finish()
    }
}

impl SceneRunner {
    /// The simulation as it stands.
    pub fn sim(&self) -> &Simulation {
        &self.sim
    }

    /// What building the scene generated (empty on restart).
    pub fn build_report(&self) -> &BuildReport {
        &self.build
    }

    /// Steps left until the scene's end time.
    pub fn remaining_steps(&self) -> u64 {
        self.target_steps.saturating_sub(self.sim.step_count())
    }

    /// Advances one step, then removes escaped particles and writes the outputs and checkpoint
    /// due at the new step.
    pub fn step(&mut self) -> Result<(), RunError> {
        self.sim.step().map_err(|source| RunError::Sim {
            file: self.file.clone(),
            step: self.sim.step_count() + 1,
            source,
        })?;
        let s = self.sim.step_count();
        if let Some((lo, hi)) = self.domain {
            if s.is_multiple_of(self.check_every) {
                let gone = crate::generate::remove_escaped(&mut self.sim, lo, hi);
                self.report.removed.extend(gone);
            }
        }
        if self.output_every.is_some_and(|e| s.is_multiple_of(e)) {
            self.write_outputs()?;
        }
        if self.checkpoint_every.is_some_and(|e| s.is_multiple_of(e)) {
            self.write_checkpoint()?;
        }
        Ok(())
    }

    /// Writes the final outputs and checkpoint (unless the last step already did), closes the
    /// files and returns the simulation and what was written.
    pub fn finish(mut self) -> Result<(Simulation, RunReport), RunError> {
        let s = self.sim.step_count();
        if self.last_output != Some(s) {
            self.write_outputs()?;
        }
        if self.last_checkpoint != Some(s) {
            self.write_checkpoint()?;
        }
        if let Some(h) = self.hdf5.take() {
            h.finish()?;
        }
        Ok((self.sim, self.report))
    }

    fn note(&mut self, p: &Path) {
        if self.seen.insert(p.to_path_buf()) {
            self.report.files.push(p.to_path_buf());
        }
    }

    /// One output step: particle and wall `.vtp` files and their `.pvd` entries, one HDF5 row.
    fn write_outputs(&mut self) -> Result<(), RunError> {
        let s = self.sim.step_count();
        self.last_output = Some(s);
        if let Some(h) = &mut self.hdf5 {
            h.record(&self.sim)?;
            self.report.hdf5_rows += 1;
        }
        if let Some(p) = self.hdf5_path.clone() {
            self.note(&p);
        }
        let mut written = Vec::new();
        if let Some(v) = &mut self.vtk {
            written = v.write(&self.sim)?;
            self.report.vtk_frames += 1;
        }
        for p in written {
            self.note(&p);
        }
        Ok(())
    }

    fn write_checkpoint(&mut self) -> Result<(), RunError> {
        self.last_checkpoint = Some(self.sim.step_count());
        if let Some(path) = self.checkpoint.clone() {
            crate::output::write_checkpoint(&self.sim, &path)?;
            self.report.checkpoints += 1;
            self.note(&path);
        }
        Ok(())
    }
}

fn create_parent(path: &Path) -> Result<(), OutputError> {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => std::fs::create_dir_all(d).map_err(crate::output::io_err(d)),
        _ => Ok(()),
    }
}

/// Path of a scene relative to this crate's `scenes/` folder (for tests and examples).
pub fn example_scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(name)
}
