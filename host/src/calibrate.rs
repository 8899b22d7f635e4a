//! `shovel calibrate plan.toml`: the reference study's calibration chain (CCD → Plackett–Burman →
//! Box–Behnken → optimisation → verification, [`shovel_sim::calibrate::workflow`]) for one virtual
//! test and a set of targets (one per moisture), then the continuous moisture model. Every run is
//! kept in `runs.h5` in the output directory, so a rerun resumes; the report is written as
//! `report.html` (SVG figures) and `report.json`, the calibrated sets as `parameters.toml`.
//!
//! Plan file (SI units; see `docs/calibration.md`):
//!
//! ```toml
//! [experiment]
//! kind = "analytic"            # or "repose" / "ucs" with an [experiment.repose] / [experiment.ucs]
//!                              # table (ReposeTest / UcsTest fields)
//! intercept = 20.0             # analytic only: y = intercept + Σ linear·x + Σ quadratic·x² + Σ a·b·c
//! linear = { static_friction = 20.0 }
//! quadratic = { surface_energy = -0.04 }
//! interaction = [{ a = "static_friction", b = "rolling_friction", coefficient = 8.0 }]
//!
//! [[factor]]
//! name = "static_friction"
//! path = "soil_soil.static_friction"   # where it goes in the test's config (not for analytic)
//! low = 0.2
//! high = 0.8
//! monotone = "decreasing"              # for the moisture model: none | increasing | decreasing
//!
//! [[target]]
//! name = "1 %"
//! moisture_pct_wet = 1.0
//! value = 39.71
//!
//! [chain]                              # optional, ChainOptions
//! parallel_runs = 2
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{anyhow, bail, Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};
use shovel_sim::calibrate::moisture::{fit_moisture_model, MoistureModel, Monotone};
use shovel_sim::calibrate::store::RunStore;
use shovel_sim::calibrate::workflow::{run_chain, ChainOptions, ChainResult, Experiment, Target};
use shovel_sim::doe::design::Factor;

/// One factor of the plan.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlanFactor {
    /// Name (report, parameters file).
    pub name: String,
    /// Dotted path of the value in the test's configuration (`repose`), unused by `analytic`.
    #[serde(default)]
    pub path: Option<String>,
    /// Wide range, low end (actual units).
    pub low: f64,
    /// Wide range, high end.
    pub high: f64,
    /// Direction the moisture model may take.
    #[serde(default)]
    pub monotone: Monotone,
}

/// One interaction term of the analytic experiment.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct AnalyticInteraction {
    /// First factor.
    pub a: String,
    /// Second factor.
    pub b: String,
    /// Coefficient of a·b.
    pub coefficient: f64,
}

/// The experiment section.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlanExperiment {
    /// `analytic` (a closed-form response, for checking the chain), `repose` (angle of repose, °)
    /// or `ucs` (unconfined compression force, N).
    pub kind: String,
    /// Analytic: constant term.
    #[serde(default)]
    pub intercept: f64,
    /// Analytic: linear coefficients by factor name.
    #[serde(default)]
    pub linear: BTreeMap<String, f64>,
    /// Analytic: quadratic coefficients by factor name.
    #[serde(default)]
    pub quadratic: BTreeMap<String, f64>,
    /// Analytic: interaction terms.
    #[serde(default)]
    pub interaction: Vec<AnalyticInteraction>,
    /// Repose: the base [`shovel_sim::calibrate::repose::ReposeTest`] (fields not given keep their defaults).
    #[serde(default)]
    pub repose: Option<toml::Value>,
    /// Ucs: the base [`shovel_sim::calibrate::ucs::UcsTest`] (fields not given keep their defaults).
    #[serde(default)]
    pub ucs: Option<toml::Value>,
}

/// A calibration plan.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// The virtual test.
    pub experiment: PlanExperiment,
    /// Factors with their wide ranges (3 to 11).
    pub factor: Vec<PlanFactor>,
    /// Targets, one per moisture.
    pub target: Vec<Target>,
    /// Chain settings.
    #[serde(default)]
    pub chain: ChainOptions,
}

impl Plan {
    /// Reads a plan; errors name the file and line.
    pub fn load(path: &Path) -> Result<Plan> {
        Ok(crate::overlay::read_toml(path)?.0)
    }
}

/// Sets the number at dotted `path` in `v` (tables created as needed).
fn set_path(v: &mut toml::Value, path: &str, x: toml::Value) -> Result<()> {
    let mut cur = v;
    let parts: Vec<&str> = path.split('.').collect();
    for (k, p) in parts.iter().enumerate() {
        let t = cur
            .as_table_mut()
            .ok_or_else(|| anyhow!("factor path {path}: {} is not a table", parts[..k].join(".")))?;
        if k + 1 == parts.len() {
            t.insert(p.to_string(), x);
            return Ok(());
        }
        cur = t
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()));
    }
    bail!("factor path is empty")
}

/// The closed-form experiment.
struct Analytic {
    intercept: f64,
    linear: Vec<f64>,
    quadratic: Vec<f64>,
    interaction: Vec<(usize, usize, f64)>,
}

impl Experiment for Analytic {
    fn run(&self, x: &[f64], _seed: u64) -> Result<f64, String> {
        let mut y = self.intercept;
        for (k, &v) in x.iter().enumerate() {
            y += self.linear[k] * v + self.quadratic[k] * v * v;
        }
        for &(a, b, c) in &self.interaction {
            y += c * x[a] * x[b];
        }
        Ok(y)
    }
}

/// Which DEM virtual test a plan calibrates.
#[derive(Clone, Copy)]
enum Test {
    /// Static angle of repose (degrees).
    Repose,
    /// Unconfined compression force (N).
    Ucs,
}

/// A DEM virtual test: the base configuration with the factors written at their paths.
struct Dem {
    test: Test,
    base: toml::Value,
    paths: Vec<String>,
}

impl Dem {
    /// The test's configuration for factor values `x` and run seed `seed`.
    fn configure(&self, x: &[f64], seed: u64) -> Result<toml::Value> {
        let mut v = self.base.clone();
        for (p, &val) in self.paths.iter().zip(x) {
            set_path(&mut v, p, toml::Value::Float(val))?;
        }
        // TOML integers are i64: the seed keeps 63 bits.
        set_path(&mut v, "seed", toml::Value::Integer((seed >> 1) as i64))?;
        Ok(v)
    }

    /// The test for factor values `x` and run seed `seed`: the study's preset with the plan's
    /// table and the factors written over it.
    fn test_config<T: Default + Serialize + serde::de::DeserializeOwned>(&self, x: &[f64], seed: u64) -> Result<T> {
        let v = self.configure(x, seed)?;
        let table = v
            .as_table()
            .ok_or_else(|| anyhow!("experiment: the test's table is not a table"))?;
        crate::overlay::apply(&T::default(), table, "experiment", "", None)
    }
}

impl Experiment for Dem {
    fn run(&self, x: &[f64], seed: u64) -> Result<f64, String> {
        use shovel_sim::calibrate::repose::{run_repose, ReposeTest, ReposeWarning};
        use shovel_sim::calibrate::ucs::{run_ucs, UcsTest};
        match self.test {
            Test::Repose => {
                let t: ReposeTest = self.test_config(x, seed).map_err(|e| e.to_string())?;
                let r = run_repose(&t).map_err(|e| e.to_string())?;
                // A heap that did not form has no angle to fit a surface to: the run fails, naming why.
                if let Some(w) = r.warnings.iter().find(|w| {
                    matches!(
                        w,
                        ReposeWarning::ColumnStanding { .. }
                            | ReposeWarning::NotSettled { .. }
                            | ReposeWarning::CylinderNotCleared { .. }
                    )
                }) {
                    return Err(format!("{w}"));
                }
                Ok(r.angle_deg)
            }
            Test::Ucs => {
                let t: UcsTest = self.test_config(x, seed).map_err(|e| e.to_string())?;
                run_ucs(&t).map(|r| r.ucf).map_err(|e| e.to_string())
            }
        }
    }
}

fn experiment(plan: &Plan) -> Result<Box<dyn Experiment>> {
    let names: Vec<&str> = plan.factor.iter().map(|f| f.name.as_str()).collect();
    let index = |n: &str, field: &str| {
        names
            .iter()
            .position(|x| *x == n)
            .ok_or_else(|| anyhow!("experiment.{field}: {n:?} is not a factor of the plan"))
    };
    match plan.experiment.kind.as_str() {
        "analytic" => {
            let mut linear = vec![0.0; names.len()];
            let mut quadratic = vec![0.0; names.len()];
            for (n, c) in &plan.experiment.linear {
                linear[index(n, "linear")?] = *c;
            }
            for (n, c) in &plan.experiment.quadratic {
                quadratic[index(n, "quadratic")?] = *c;
            }
            let interaction = plan
                .experiment
                .interaction
                .iter()
                .map(|t| {
                    Ok((
                        index(&t.a, "interaction.a")?,
                        index(&t.b, "interaction.b")?,
                        t.coefficient,
                    ))
                })
                .collect::<Result<_>>()?;
            Ok(Box::new(Analytic {
                intercept: plan.experiment.intercept,
                linear,
                quadratic,
                interaction,
            }))
        }
        kind @ ("repose" | "ucs") => {
            let (test, base) = if kind == "repose" {
                (Test::Repose, plan.experiment.repose.clone())
            } else {
                (Test::Ucs, plan.experiment.ucs.clone())
            };
            let paths = plan
                .factor
                .iter()
                .map(|f| {
                    f.path
                        .clone()
                        .ok_or_else(|| anyhow!("factor {}: a {kind} factor needs a path", f.name))
                })
                .collect::<Result<_>>()?;
            let dem = Dem {
                test,
                base: base.unwrap_or_else(|| toml::Value::Table(Default::default())),
                paths,
            };
            // A typo in the test's table shows now, not at the first run hours into a design.
            let centre: Vec<f64> = plan.factor.iter().map(|f| 0.5 * (f.low + f.high)).collect();
            let checked = match test {
                Test::Repose => dem
                    .test_config::<shovel_sim::calibrate::repose::ReposeTest>(&centre, 0)
                    .map(drop),
                Test::Ucs => dem
                    .test_config::<shovel_sim::calibrate::ucs::UcsTest>(&centre, 0)
                    .map(drop),
            };
            checked.map_err(|e| anyhow!("[experiment.{kind}]: {e}"))?;
            Ok(Box::new(dem))
        }
        k => bail!("experiment.kind: unknown {k:?} (analytic, repose or ucs)"),
    }
}

/// What the runs of a plan depend on besides their factor values: the experiment table and where
/// each factor goes. A store made under another description is not resumed.
fn experiment_description(plan: &Plan) -> Result<String> {
    let mut d = toml::to_string(&plan.experiment).context("the plan's [experiment] as TOML")?;
    for f in &plan.factor {
        d.push_str(&format!("factor {} -> {}\n", f.name, f.path.as_deref().unwrap_or("-")));
    }
    Ok(d)
}

/// How many of a store's runs one engine build made.
#[derive(Debug, Clone, Serialize)]
pub struct EngineRuns {
    /// Its fingerprint (16 hex digits, [`shovel_sim::fingerprint`]), or `unrecorded`.
    pub fingerprint: String,
    /// Runs it made.
    pub runs: usize,
    /// Whether it is the build running now.
    pub this_build: bool,
}

/// Tags `store`'s new runs with this engine build's fingerprint and warns when it holds runs of
/// other builds (reused: other draws of the same scatter, but the store will not reproduce from
/// nothing). `what` names the store in the warning. Returns the fingerprint.
pub(crate) fn tag_engine(store: &mut RunStore, what: &str) -> Result<u64> {
    let fp = shovel_sim::fingerprint::engine_fingerprint().map_err(|e| anyhow!(e))?;
    store.set_engine(fp);
    let other = store.runs_by_other_engines();
    if other > 0 {
        eprintln!(
            "warning: {what}: {other} of its {} runs were made by another engine build or an unrecorded \
             one (this build: {}); they are reused, so this store will not reproduce bit for bit from nothing",
            store.runs().len(),
            shovel_sim::fingerprint::fingerprint_hex(fp)
        );
    }
    Ok(fp)
}

/// The engines of `store`'s runs, for a report.
pub(crate) fn engine_runs(store: &RunStore, this: u64) -> Vec<EngineRuns> {
    store
        .engines()
        .into_iter()
        .map(|(e, runs)| EngineRuns {
            fingerprint: if e == 0 {
                "unrecorded".into()
            } else {
                shovel_sim::fingerprint::fingerprint_hex(e)
            },
            runs,
            this_build: e != 0 && e == this,
        })
        .collect()
}

/// What `shovel calibrate` produced.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    /// The plan file.
    pub plan: String,
    /// shovel version.
    pub version: String,
    /// The chain's stages and per-target results.
    pub chain: ChainResult,
    /// The continuous moisture model fitted across the targets' parameter sets.
    pub moisture_model: MoistureModel,
    /// Runs recalled from the store instead of executed.
    pub resumed_runs: usize,
    /// The engine builds that made the store's runs, most runs first (DEM experiments; empty
    /// for the analytic one): more than one, or an unrecorded one, and the store does not
    /// reproduce from nothing.
    pub engines: Vec<EngineRuns>,
    /// Wall time (s).
    pub wall_time: f64,
    /// Files written.
    pub files: Vec<String>,
}

/// Runs the plan at `plan_path`, writing into `out` (default: `<plan stem>-calibration` beside it).
pub fn calibrate(plan_path: &Path, out: Option<PathBuf>, progress: bool) -> Result<Calibration> {
    let plan = Plan::load(plan_path)?;
    let out = out.unwrap_or_else(|| {
        let stem = plan_path
            .file_stem()
            .map_or("plan".into(), |s| s.to_string_lossy().into_owned());
        plan_path
            .parent()
            .unwrap_or(Path::new("."))
            .join(format!("{stem}-calibration"))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
    let exp = experiment(&plan)?;
    let factors = plan
        .factor
        .iter()
        .enumerate()
        .map(|(k, f)| Factor::new(f.name.clone(), f.low, f.high).map_err(|e| anyhow!("factor[{k}]: {e}")))
        .collect::<Result<Vec<_>>>()?;
    let mut store = RunStore::open(&out.join("runs.h5"))?;
    if let Some(n) = store
        .bind_experiment(&experiment_description(&plan)?)
        .context("use a fresh output directory, or restore the plan's [experiment] and factor paths")?
    {
        eprintln!(
            "warning: {}: its {n} runs were stored before run stores recorded their plan; this plan's \
             [experiment] and factors are recorded now, and those runs are reused as if made with them",
            out.join("runs.h5").display()
        );
    }
    // The analytic experiment does not run the engine: its runs are not tagged.
    let engine = match plan.experiment.kind.as_str() {
        "analytic" => None,
        _ => Some(tag_engine(&mut store, &out.join("runs.h5").display().to_string())?),
    };
    let bar = Mutex::new(ProgressBar::with_draw_target(
        None,
        if progress {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        },
    ));
    if let Ok(b) = bar.lock() {
        b.set_style(
            ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} runs, {elapsed} (ETA {eta})")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
    }
    let report = |stage: &str, done: usize, n: usize| {
        if let Ok(b) = bar.lock() {
            if done == 0 {
                b.reset();
                b.set_length(n as u64);
                b.set_message(stage.to_string());
            }
            b.set_position(done as u64);
        }
    };
    let t0 = std::time::Instant::now();
    let chain = run_chain(&factors, &plan.target, exp.as_ref(), &mut store, &plan.chain, &report)?;
    if let Ok(b) = bar.lock() {
        b.finish_and_clear();
    }
    let moisture: Vec<f64> = chain.targets.iter().map(|t| t.target.moisture_pct_wet).collect();
    let names: Vec<String> = factors.iter().map(|f| f.name.clone()).collect();
    let values: Vec<Vec<f64>> = chain
        .targets
        .iter()
        .map(|t| t.parameters.iter().map(|p| p.1).collect())
        .collect();
    let mono: Vec<Monotone> = plan.factor.iter().map(|f| f.monotone).collect();
    let moisture_model = fit_moisture_model(&moisture, &names, &values, &mono).map_err(|e| anyhow!(e))?;
    let resumed_runs = chain.ccd.resumed + chain.screening.resumed + chain.bbd.resumed + chain.verify_resumed;
    let mut cal = Calibration {
        plan: plan_path.display().to_string(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        chain,
        moisture_model,
        resumed_runs,
        engines: engine.map_or_else(Vec::new, |fp| engine_runs(&store, fp)),
        wall_time: t0.elapsed().as_secs_f64(),
        files: Vec::new(),
    };
    let files = [
        ("runs.h5", None),
        ("report.json", Some(serde_json::to_string_pretty(&cal)?)),
        ("report.html", Some(crate::calreport::html(&cal))),
        ("parameters.toml", Some(parameters_toml(&cal, &plan)?)),
    ];
    for (name, text) in files {
        let p = out.join(name);
        if let Some(t) = text {
            crate::fsutil::write_atomic(&p, t.as_bytes())?;
        }
        cal.files.push(p.display().to_string());
    }
    Ok(cal)
}

/// A value of a DEM plan's virtual test, the plan's overrides applied: `repose` or `ucs` of the
/// test; `None` for the analytic experiment or a test without such a value.
fn test_value(
    plan: &Plan,
    repose: impl Fn(&shovel_sim::calibrate::repose::ReposeTest) -> Option<f64>,
    ucs: impl Fn(&shovel_sim::calibrate::ucs::UcsTest) -> Option<f64>,
) -> Result<Option<f64>> {
    fn of<T: Default + Serialize + serde::de::DeserializeOwned>(table: &Option<toml::Value>) -> Result<T> {
        Ok(match table.as_ref().and_then(toml::Value::as_table) {
            Some(t) => crate::overlay::apply(&T::default(), t, "experiment", "", None)?,
            None => T::default(),
        })
    }
    let e = &plan.experiment;
    Ok(match e.kind.as_str() {
        "repose" => repose(&of(&e.repose)?),
        "ucs" => ucs(&of(&e.ucs)?),
        _ => None,
    })
}

/// The calibrated sets and the moisture model with their provenance, as the soil bin loads them.
fn parameters_toml(cal: &Calibration, plan: &Plan) -> Result<String> {
    #[derive(Serialize)]
    struct Set {
        name: String,
        moisture_pct_wet: f64,
        target: f64,
        verified: f64,
        #[serde(skip_serializing_if = "Option::is_none")]
        verified_ci95: Option<f64>,
        verification_runs: usize,
        relative_error_pct: f64,
        parameters: BTreeMap<String, f64>,
    }
    #[derive(Serialize)]
    struct File<'a> {
        provenance: BTreeMap<&'a str, String>,
        /// The virtual test's mean particle radius (m): a soil bin of other particles scales by it.
        #[serde(skip_serializing_if = "Option::is_none")]
        particle_radius: Option<f64>,
        /// The UCF column's diameter (m): a UCF over its area is the unconfined compressive
        /// strength, which the soil bin's analytic cross-check takes as the soil's.
        #[serde(skip_serializing_if = "Option::is_none")]
        column_diameter: Option<f64>,
        set: Vec<Set>,
        moisture_model: &'a MoistureModel,
    }
    let mut provenance = BTreeMap::new();
    provenance.insert("command", format!("shovel calibrate {}", cal.plan));
    provenance.insert("shovel_version", cal.version.clone());
    provenance.insert("experiment", plan.experiment.kind.clone());
    if !cal.engines.is_empty() {
        // One build: its fingerprint; several: all, most runs first.
        let e: Vec<String> = cal
            .engines
            .iter()
            .map(|e| format!("{} ({} runs)", e.fingerprint, e.runs))
            .collect();
        provenance.insert("engine", e.join(", "));
    }
    let f = File {
        provenance,
        particle_radius: test_value(plan, |t| Some(t.particle_radius), |t| Some(t.particle_radius))?,
        column_diameter: test_value(plan, |_| None, |t| Some(t.diameter))?,
        set: cal
            .chain
            .targets
            .iter()
            .map(|t| Set {
                name: t.target.name.clone(),
                moisture_pct_wet: t.target.moisture_pct_wet,
                target: t.target.value,
                verified: t.verified,
                verified_ci95: t.verified_ci95,
                verification_runs: t.rounds.iter().map(|r| r.responses.len()).sum(),
                relative_error_pct: t.relative_error_pct,
                parameters: t.parameters.iter().cloned().collect(),
            })
            .collect(),
        moisture_model: &cal.moisture_model,
    };
    Ok(toml::to_string(&f)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shovel_sim::calibrate::repose::ReposeTest;
    use shovel_sim::calibrate::ucs::UcsTest;

    fn example(name: &str) -> Plan {
        Plan::load(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../examples/calibrate")
                .join(name),
        )
        .unwrap()
    }

    fn dem(plan: &Plan, test: Test, base: Option<toml::Value>) -> Dem {
        Dem {
            test,
            base: base.unwrap_or_else(|| toml::Value::Table(Default::default())),
            paths: plan.factor.iter().map(|f| f.path.clone().unwrap()).collect(),
        }
    }

    #[test]
    fn example_plans_load_and_write_their_factors_into_the_tests() {
        for name in [
            "analytic.toml",
            "repose.toml",
            "repose-sized.toml",
            "repose-pooled.toml",
            "ucs.toml",
            "ucs-demo.toml",
        ] {
            let plan = example(name);
            assert!(experiment(&plan).is_ok(), "{name}");
            assert_eq!(plan.target.len(), 6, "{name}");
        }
        let plan = example("repose.toml");
        let d = dem(&plan, Test::Repose, plan.experiment.repose.clone());
        let t: ReposeTest = d.test_config(&[0.31, 0.52, 0.13, 0.07], 99).unwrap();
        assert_eq!(
            (
                t.soil_soil.restitution,
                t.soil_soil.static_friction,
                t.soil_soil.rolling_friction,
                t.soil_soil.surface_energy
            ),
            (0.31, 0.52, 0.13, 0.07)
        );
        assert_eq!(t.seed, 49);
        assert_eq!(t.threads, 1);
        let plan = example("ucs.toml");
        let d = dem(&plan, Test::Ucs, plan.experiment.ucs.clone());
        let t: UcsTest = d.test_config(&[2e10, 3e10, 1e6, 2e6, 8e-4], 7).unwrap();
        let b = t.bond.unwrap();
        assert_eq!(
            (
                b.normal_stiffness,
                b.shear_stiffness,
                b.critical_normal_stress,
                b.critical_shear_stress,
                b.disk_radius
            ),
            (2e10, 3e10, 1e6, 2e6, 8e-4)
        );
    }

    #[test]
    fn a_factor_inside_a_nested_table_keeps_the_preset_siblings() {
        let d = Dem {
            test: Test::Repose,
            base: toml::from_str("threads = 1\n[particle]\nshear_modulus = 2e6\n").unwrap(),
            paths: vec!["soil_soil.static_friction".into()],
        };
        let t: ReposeTest = d.test_config(&[0.45], 3).unwrap();
        let s = ReposeTest::study();
        assert_eq!(t.soil_soil.static_friction, 0.45);
        assert_eq!(t.soil_soil.rolling_friction, s.soil_soil.rolling_friction);
        assert_eq!(t.particle.shear_modulus, 2e6);
        assert_eq!(t.particle.density, s.particle.density);
        let d = Dem {
            paths: vec!["soil_soil.static_fiction".into()],
            ..d
        };
        let e = d.test_config::<ReposeTest>(&[0.45], 3).unwrap_err().to_string();
        assert!(e.contains("static_fiction"), "{e}");
    }

    #[test]
    fn a_path_through_a_number_is_an_error() {
        let mut v: toml::Value = toml::from_str("a = 1.0").unwrap();
        let e = set_path(&mut v, "a.b", toml::Value::Float(2.0))
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.b") && e.contains("not a table"), "{e}");
    }

    #[test]
    fn a_store_of_two_engine_builds_lists_both_and_marks_this_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.h5");
        let names = vec!["mu".to_string()];
        let mut store = RunStore::open(&path).unwrap();
        // Runs of an unrecorded build (as every store before engines were kept), then this one's.
        store.put("ccd", 0, &names, &[0.5], 30.0).unwrap();
        store.put("ccd", 1, &names, &[0.6], 31.0).unwrap();
        tag_engine(&mut store, "runs.h5").unwrap();
        store.put("ccd", 2, &names, &[0.7], 32.0).unwrap();
        let this = shovel_sim::fingerprint::engine_fingerprint().unwrap();
        let store = RunStore::open(&path).unwrap();
        let e = engine_runs(&store, this);
        assert_eq!(e.len(), 2, "{e:?}");
        assert_eq!(
            (e[0].fingerprint.as_str(), e[0].runs, e[0].this_build),
            ("unrecorded", 2, false)
        );
        assert_eq!(e[1].fingerprint, shovel_sim::fingerprint::fingerprint_hex(this));
        assert_eq!((e[1].runs, e[1].this_build), (1, true));
    }
}
