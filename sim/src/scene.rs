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
//! ```
//!
//! Unknown keys are errors. Every error names the file, the line and the field, e.g.
//! `scene.toml:12: material[0].poisson: invalid ... = 0.7: expected in (-1, 0.5)`. Build order:
//! materials, interactions, planes, then particle blocks in file order (a generated block avoids
//! the particles before it and may settle under the planes).

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::bond::{BondContactRadius, BondDiskRadius, BondParams};
use crate::error::SimError;
use crate::generate::{self, Fill, FillReport, RadiusDistribution, Region};
use crate::geometry::Plane;
use crate::material::{Interaction, Material, MaterialId, MaterialTable};
use crate::particles::ParticleSpec;
use crate::sim::{SimOptions, Simulation, TimeStep};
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

    /// Builds the simulation: materials, interactions, planes, then the particle blocks (generated
    /// ones settle if asked). The time step is resolved and checked here.
    pub fn build(&self) -> Result<Simulation, SceneError> {
        self.build_with_report().map(|(s, _)| s)
    }

    /// As [`Scene::build`], also returning the generation reports.
    pub fn build_with_report(&self) -> Result<(Simulation, BuildReport), SceneError> {
        let d = &self.def;
        let t = &d.time;
        let time_field = |key: &str| self.err_at(Section::Time, key, None);
        let e = |key: &str, v: f64, ok: bool, expected: &str| -> Result<(), SceneError> {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(time_field(key)(format!("invalid value {v}: expected {expected}")))
            }
        };
        e("end_time", t.end_time, t.end_time >= 0.0, ">= 0 s")?;
        if let Some(o) = t.output_interval {
            e("output_interval", o, o > 0.0, "> 0 s")?;
        }
        if let Some(v) = t.expected_impact_speed {
            e("expected_impact_speed", v, v > 0.0, "> 0 m/s")?;
        }
        let time_step = match (t.dt, t.rayleigh_fraction) {
            (Some(_), Some(_)) => {
                return Err(time_field("rayleigh_fraction")(
                    "give either dt or rayleigh_fraction, not both".into(),
                ))
            }
            (Some(dt), None) => TimeStep::Fixed(dt),
            (None, Some(f)) => TimeStep::RayleighFraction(f),
            (None, None) => TimeStep::RayleighFraction(0.2),
        };
        let gravity = match d.gravity {
            Some(g) => g.into(),
            None => SimOptions::default().gravity,
        };
        let opts = SimOptions {
            gravity,
            time_step,
            allow_large_time_step: self.allow_large_time_step,
            expected_impact_speed: t.expected_impact_speed,
            ..SimOptions::default()
        };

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
        let id = |name: &str, sec: Section, k: usize, key: &str| -> Result<MaterialId, SceneError> {
            mats.id_of(name)
                .ok_or_else(|| self.err_at(sec, key, Some(k))(format!("unknown material \"{name}\"")))
        };

        // Interactions and bonds.
        let mut pairs = Vec::new();
        for (k, it) in d.interaction.iter().enumerate() {
            let a = id(&it.a, Section::Interaction, k, "a")?;
            let b = id(&it.b, Section::Interaction, k, "b")?;
            pairs.push((k, a, b, it.clone()));
        }
        for (k, a, b, it) in pairs {
            let inter = Interaction::new(it.restitution, it.static_friction, it.rolling_friction)
                .with_surface_energy(it.surface_energy);
            mats.set_interaction(a, b, inter)
                .map_err(|e| self.sim_err(Section::Interaction, Some(k), e))?;
            if let Some(bd) = &it.bond {
                let bp = self.bond_params(bd, k)?;
                mats.set_bond(a, b, bp)
                    .map_err(|e| self.sim_err(Section::Interaction, Some(k), e))?;
            }
        }
        let mat_id = |name: &str, sec: Section, k: usize| -> Result<MaterialId, SceneError> {
            mats.id_of(name)
                .ok_or_else(|| self.err_at(sec, "material", Some(k))(format!("unknown material \"{name}\"")))
        };
        let plane_mats: Vec<MaterialId> = d
            .plane
            .iter()
            .enumerate()
            .map(|(k, p)| mat_id(&p.material, Section::Plane, k))
            .collect::<Result<_, _>>()?;
        let part_mats: Vec<MaterialId> = d
            .particles
            .iter()
            .enumerate()
            .map(|(k, p)| mat_id(&p.material, Section::Particles, k))
            .collect::<Result<_, _>>()?;

        let mut sim = Simulation::new(mats, opts).map_err(|e| self.sim_err(Section::Top, None, e))?;

        // Planes.
        for (k, p) in d.plane.iter().enumerate() {
            let mut plane = Plane::new(p.point.into(), p.normal.into(), plane_mats[k])
                .map_err(|e| self.sim_err(Section::Plane, Some(k), e))?;
            let v: Vec3 = p.velocity.unwrap_or_default().into();
            let w: Vec3 = p.angular_velocity.unwrap_or_default().into();
            for (key, x) in [("velocity", v), ("angular_velocity", w)] {
                if !x.is_finite() {
                    return Err(self.err_at(Section::Plane, key, Some(k))("must be finite".into()));
                }
            }
            plane = plane.with_velocity(v).with_angular_velocity(w);
            sim.add_plane(plane)
                .map_err(|e| self.sim_err(Section::Plane, Some(k), e))?;
        }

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
        if layers == 0 {
            return Err(err("layers", "invalid value 0: expected >= 1"));
        }
        let settle = g.settle_time.unwrap_or(0.0);
        if !(settle.is_finite() && settle >= 0.0) {
            return Err(err("settle_time", &format!("invalid value {settle}: expected >= 0 s")));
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
            _ => (key, sec),
        };
        let k = if sec == Section::Time || sec == Section::Top {
            None
        } else {
            k
        };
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
        }
    }

    fn is_array(self) -> bool {
        !matches!(self, Section::Top | Section::Time)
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

/// Path of a scene relative to this crate's `scenes/` folder (for tests and examples).
pub fn example_scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(name)
}
