//! The simulation surrogate: a response surface of mean draft over speed, depth and moisture,
//! fitted with the DOE library to runs of a draft source, stored with its provenance, so that the
//! prediction along a measured run (every sample, conditions varying) is instant.
//!
//! Sources: `analytic` — the Godwin–O'Dogherty narrow-tine estimate (`shovel_sim::earthmoving`)
//! with a soil-strength-versus-moisture table from the plan. The DEM soil bin is the intended
//! source; until its runs exist, a surrogate says plainly which source it came from.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use shovel_sim::calibrate::store::RunStore;
use shovel_sim::doe::design::{central_composite, CcdFace, CcdOptions, Factor};
use shovel_sim::doe::fit::{fit, Fit, Model, Term};
use std::path::{Path, PathBuf};

/// File format name.
pub const FORMAT: &str = "shovel-surrogate";

/// The surrogate's factors, in this order.
pub const FACTORS: [&str; 3] = ["speed_m_per_s", "depth_m", "moisture_pct_wet"];

/// A factor's range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Range {
    /// Factor name (one of [`FACTORS`]).
    pub name: String,
    /// Low end (coded −1).
    pub low: f64,
    /// High end (coded +1).
    pub high: f64,
}

/// Where a surrogate came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Draft source, e.g. `analytic:godwin-odogherty`.
    pub source: String,
    /// The command that made it.
    pub command: String,
    /// shovel version.
    pub version: String,
    /// The plan file's text digest (SHA-256) and name.
    pub plan: String,
    /// What the source assumes.
    pub notes: String,
}

/// Goodness of fit on the source's runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitSummary {
    /// Runs fitted.
    pub runs: usize,
    /// R².
    pub r2: f64,
    /// Adjusted R².
    pub adj_r2: f64,
    /// Predicted R² (PRESS).
    pub pred_r2: f64,
    /// Largest |residual| at the runs, N.
    pub max_abs_residual_n: f64,
}

/// One run of the source the surrogate was fitted to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SourceRun {
    /// Speed, m/s.
    pub speed_m_per_s: f64,
    /// Working depth, m.
    pub depth_m: f64,
    /// Moisture, % wet basis.
    pub moisture_pct_wet: f64,
    /// The source's mean draft there, N.
    pub draft_n: f64,
}

/// Confidence level of the surrogate's prediction intervals.
pub const INTERVAL_LEVEL: f64 = 0.95;

/// A fitted surrogate (a `surrogate.toml` file).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Surrogate {
    /// Always [`FORMAT`].
    pub format: String,
    /// Format version: 2 stores the source's runs (1, without them, still loads: no intervals).
    pub format_version: u32,
    /// Response, `draft_force`, N (mean steady-state horizontal force).
    pub response: String,
    /// The moisture of the single calibrated parameter set a plain simulation of the soil uses,
    /// % wet basis (the study simulated its field run with its 8 % set).
    pub calibrated_moisture_pct_wet: f64,
    /// Factor ranges (speed, depth, moisture).
    pub factors: Vec<Range>,
    /// Model terms in coded units (`Intercept`, `A`, `AB`, `A^2`, …).
    pub terms: Vec<String>,
    /// Their coefficients, N.
    pub coefficients: Vec<f64>,
    /// Fit on the source's runs.
    pub fit: FitSummary,
    /// Provenance.
    pub provenance: Provenance,
    /// The source's runs the coefficients were fitted to (format 2): what lets a reader check
    /// the fit and the surrogate give prediction intervals.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub runs: Vec<SourceRun>,
    #[serde(skip)]
    parsed: Vec<Term>,
    /// The fit refitted from `runs` at load (none without runs).
    #[serde(skip)]
    refit: Option<Fit>,
}

/// Largest relative difference allowed between stored coefficients and those refitted from
/// the stored runs (the file's decimal text round-trips exactly; this only absorbs the solver).
const REFIT_TOL: f64 = 1e-6;

impl Surrogate {
    fn parse_terms(&mut self) -> Result<()> {
        if self.format != FORMAT {
            bail!("format is `{}`, not `{FORMAT}`", self.format);
        }
        if self.factors.len() != 3 || self.factors.iter().zip(FACTORS).any(|(f, n)| f.name != n) {
            bail!("factors must be {FACTORS:?} in this order");
        }
        for f in &self.factors {
            if !(f.low.is_finite() && f.high.is_finite() && f.high > f.low) {
                bail!("factor `{}`: low {} must be below high {}", f.name, f.low, f.high);
            }
        }
        if self.terms.len() != self.coefficients.len() {
            bail!(
                "{} terms but {} coefficients",
                self.terms.len(),
                self.coefficients.len()
            );
        }
        if let Some(i) = self.coefficients.iter().position(|c| !c.is_finite()) {
            bail!(
                "coefficient of `{}` is {}, not a number",
                self.terms[i],
                self.coefficients[i]
            );
        }
        let m = &self.factors[2];
        let cal = self.calibrated_moisture_pct_wet;
        // A fraction (0.08) for a percentage (8) lands outside the range too.
        if !(cal.is_finite() && (m.low..=m.high).contains(&cal)) {
            bail!(
                "calibrated_moisture_pct_wet = {cal} lies outside the moisture range {}–{} % w.b.",
                m.low,
                m.high
            );
        }
        self.parsed = self
            .terms
            .iter()
            .map(|t| {
                if t == "Intercept" {
                    Ok(Term::intercept(3))
                } else {
                    Term::parse(t, 3).map_err(|e| anyhow::anyhow!("term `{t}`: {e}"))
                }
            })
            .collect::<Result<_>>()?;
        self.refit = None;
        if !self.runs.is_empty() {
            let (coded, y) = self.coded_runs();
            let f = fit(&coded, &y, &Model::quadratic(3)).context("runs: cannot be fitted")?;
            if f.coefficients.len() != self.terms.len() {
                bail!(
                    "{} terms, but the runs fit a {}-term quadratic",
                    self.terms.len(),
                    f.coefficients.len()
                );
            }
            let scale = self.coefficients.iter().fold(1.0, |m: f64, c| m.max(c.abs()));
            for (c, (name, stored)) in f.coefficients.iter().zip(self.terms.iter().zip(&self.coefficients)) {
                if c.term != *name || (c.estimate - stored).abs() > REFIT_TOL * scale {
                    bail!(
                        "coefficient of `{name}` is {stored}, but the runs give {} for `{}`: the file's runs and coefficients disagree",
                        c.estimate,
                        c.term
                    );
                }
            }
            self.refit = Some(f);
        }
        Ok(())
    }

    /// The runs in coded units and their drafts.
    fn coded_runs(&self) -> (Vec<Vec<f64>>, Vec<f64>) {
        self.runs
            .iter()
            .map(|r| {
                (
                    self.coded([r.speed_m_per_s, r.depth_m, r.moisture_pct_wet]).to_vec(),
                    r.draft_n,
                )
            })
            .unzip()
    }

    /// Loads a surrogate file. Errors name the file and the field.
    pub fn load(path: &Path) -> Result<Surrogate> {
        let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
        Surrogate::parse(&text, &path.display().to_string())
    }

    /// Parses surrogate text; `name` is used in errors.
    pub fn parse(text: &str, name: &str) -> Result<Surrogate> {
        let mut s: Surrogate = toml::from_str(text).with_context(|| format!("{name}: not a surrogate file"))?;
        s.parse_terms().with_context(|| name.to_string())?;
        Ok(s)
    }

    /// Writes the surrogate atomically (a temporary file renamed over `path`).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = toml::to_string(self)?;
        crate::fsutil::write_atomic(path, text.as_bytes())
    }

    fn coded(&self, x: [f64; 3]) -> [f64; 3] {
        let mut c = [0.0; 3];
        for (i, f) in self.factors.iter().enumerate() {
            c[i] = (x[i] - 0.5 * (f.low + f.high)) / (0.5 * (f.high - f.low));
        }
        c
    }

    /// Predicted mean draft, N, at speed m/s, depth m and moisture % wet basis. Outside the fitted
    /// ranges the polynomial is extrapolated; [`Surrogate::outside`] says when.
    pub fn predict(&self, speed: f64, depth: f64, moisture_pct_wet: f64) -> f64 {
        let c = self.coded([speed, depth, moisture_pct_wet]);
        self.parsed
            .iter()
            .zip(&self.coefficients)
            .map(|(t, b)| b * t.eval(&c))
            .sum()
    }

    /// The 95 % prediction interval (N) of the source's mean draft averaged over `points` (speed,
    /// depth, moisture): where a fresh source run along those conditions is expected to fall,
    /// from the scatter of the fit's residuals and the coefficients' uncertainty. Points with a
    /// non-finite condition are left out. `None` for a surrogate without stored runs or residual
    /// degrees of freedom, or without a finite point.
    pub fn interval(&self, points: &[[f64; 3]]) -> Option<(f64, f64)> {
        let f = self.refit.as_ref()?;
        // Samples with a missing condition (no speed reading, say) have no prediction either.
        let coded: Vec<Vec<f64>> = points
            .iter()
            .filter(|x| x.iter().all(|v| v.is_finite()))
            .map(|&x| self.coded(x).to_vec())
            .collect();
        f.predict_mean_of(&coded).ok()?.prediction_interval(INTERVAL_LEVEL)
    }

    /// Partial derivative of the prediction by depth, N/m (central difference).
    pub fn d_depth(&self, speed: f64, depth: f64, moisture_pct_wet: f64) -> f64 {
        let h = 1e-4;
        (self.predict(speed, depth + h, moisture_pct_wet) - self.predict(speed, depth - h, moisture_pct_wet))
            / (2.0 * h)
    }

    /// The factors (by name) at which a point lies outside the fitted ranges (5 % slack).
    pub fn outside(&self, x: [f64; 3]) -> Vec<&str> {
        self.factors
            .iter()
            .zip(x)
            .filter(|(f, v)| {
                let slack = 0.05 * (f.high - f.low);
                !(f.low - slack..=f.high + slack).contains(v)
            })
            .map(|(f, _)| f.name.as_str())
            .collect()
    }
}

/// How the source's runs are laid out: a face-centred central composite over the three factors
/// (15 distinct points) with `centre` centre points — a deterministic source needs only one.
pub fn design_points(ranges: &[Range], centre: usize) -> Result<Vec<[f64; 3]>> {
    let d = central_composite(
        3,
        &CcdOptions {
            face: CcdFace::FaceCentred,
            centre: (centre, 0),
            ..CcdOptions::default()
        },
    )?;
    let factors: Vec<Factor> = ranges
        .iter()
        .map(|r| Factor::new(r.name.clone(), r.low, r.high))
        .collect::<std::result::Result<_, _>>()?;
    Ok(d.runs
        .iter()
        .map(|r| {
            [
                factors[0].to_actual(r[0]),
                factors[1].to_actual(r[1]),
                factors[2].to_actual(r[2]),
            ]
        })
        .collect())
}

/// Fits the full quadratic surrogate to `y` measured at `points`.
pub fn fit_surrogate(
    ranges: Vec<Range>,
    points: &[[f64; 3]],
    y: &[f64],
    calibrated_moisture_pct_wet: f64,
    provenance: Provenance,
) -> Result<Surrogate> {
    let factors: Vec<Factor> = ranges
        .iter()
        .map(|r| Factor::new(r.name.clone(), r.low, r.high))
        .collect::<std::result::Result<_, _>>()?;
    let coded: Vec<Vec<f64>> = points
        .iter()
        .map(|p| (0..3).map(|i| factors[i].to_coded(p[i])).collect())
        .collect();
    let model = Model::quadratic(3);
    let f = fit(&coded, y, &model)?;
    let mut s = Surrogate {
        format: FORMAT.into(),
        format_version: 2,
        response: "draft_force".into(),
        calibrated_moisture_pct_wet,
        factors: ranges,
        terms: f.coefficients.iter().map(|c| c.term.clone()).collect(),
        coefficients: f.coefficients.iter().map(|c| c.estimate).collect(),
        fit: FitSummary {
            runs: y.len(),
            r2: f.stats.r_squared.unwrap_or(f64::NAN),
            adj_r2: f.stats.adj_r_squared.unwrap_or(f64::NAN),
            pred_r2: f.stats.pred_r_squared.unwrap_or(f64::NAN),
            max_abs_residual_n: f.residuals.iter().fold(0.0, |m: f64, r| m.max(r.abs())),
        },
        provenance,
        runs: points
            .iter()
            .zip(y)
            .map(|(p, &draft_n)| SourceRun {
                speed_m_per_s: p[0],
                depth_m: p[1],
                moisture_pct_wet: p[2],
                draft_n,
            })
            .collect(),
        parsed: Vec::new(),
        refit: None,
    };
    s.parse_terms()?;
    Ok(s)
}

/// A surrogate plan (`surrogate fit plan.toml`).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// The draft source.
    pub source: SourcePlan,
    /// Factor ranges (speed, depth, moisture in this order).
    pub factor: Vec<Range>,
    /// Moisture of the single calibrated set a plain simulation uses, % wet basis.
    pub calibrated_moisture_pct_wet: f64,
    /// Centre points of the design (1 for a deterministic source).
    #[serde(default = "one")]
    pub centre_points: usize,
}

fn one() -> usize {
    1
}

/// The draft source of a plan.
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SourcePlan {
    /// The analytic narrow-tine estimate with soil strength tabulated against moisture.
    Analytic(AnalyticSource),
    /// DEM soil-bin runs (`shovel sim soilbin`), one per design point and replicate bed.
    Soilbin(SoilbinSource),
}

/// The soil-bin source: a soil-bin file run at each design point's speed, depth and moisture (the
/// soil–soil parameters from the calibration's moisture model); the response is the run's mean
/// draft scaled to its report width.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SoilbinSource {
    /// The soil-bin file, relative to the plan.
    pub bin: PathBuf,
    /// The calibration's parameters.toml, relative to the plan.
    pub calibration: PathBuf,
    /// Runs at a time (each on one thread); default 2.
    #[serde(default = "two")]
    pub parallel_runs: usize,
    /// Steady travel each run records (m): its travel time is set so the cutting edge goes this
    /// far beyond the start of the steady part at the run's speed; default 0.2.
    #[serde(default = "steady_length")]
    pub steady_length_m: f64,
    /// Beds per design point (default 1): replicate r is cut in a bed packed from the bin's seed
    /// plus [`REPLICATE_SEED_STRIDE`] × r, and every replicate enters the fit, so its residuals
    /// include the bed-to-bed scatter (a bonded soil that fails in blocks scatters much more
    /// than one bed's runs show).
    #[serde(default = "one")]
    pub replicates: usize,
}

/// Seed step between a design's replicate beds (beyond the seeds one bed's layers use).
pub const REPLICATE_SEED_STRIDE: u64 = 1000;

fn steady_length() -> f64 {
    0.2
}

/// The run store's stage for soil-bin runs.
const STORE_STAGE: &str = "soilbin";

fn store_name(store: &RunStore) -> String {
    store.path().map_or("memory".into(), |p| p.display().to_string())
}

/// Most beds per design point (each is a soil-bin run of minutes).
const MAX_REPLICATES: usize = 1000;

/// Fewest steady samples a soil-bin run of the surrogate's design must record.
const MIN_STEADY_SAMPLES: usize = 10;

fn two() -> usize {
    2
}

impl SoilbinSource {
    /// Mean draft (N) of every run: replicate r of design point k is run r × points + k, on the
    /// bed of its moisture and replicate (bed seed + [`REPLICATE_SEED_STRIDE`] × r), and the
    /// result is in run order. The runs go `parallel_runs` at a time, with a progress line per
    /// finished run on stderr. Each finished run goes into `store` (stage `soilbin`, keyed by its
    /// run number and point), and a run already there is recalled instead of repeated, so an
    /// interrupted fit resumes (and a replicated fit recalls an unreplicated one's runs as its
    /// replicate 0); the caller binds the store to the source's configuration.
    pub fn drafts(&self, dir: &Path, points: &[[f64; 3]], store: &mut RunStore) -> Result<Vec<f64>> {
        let bin = dir.join(&self.bin);
        let cal = dir.join(&self.calibration);
        if !(1..=MAX_REPLICATES).contains(&self.replicates) {
            bail!(
                "source.replicates: {}; 1 to {MAX_REPLICATES} beds per design point",
                self.replicates
            );
        }
        let reps = self.replicates;
        let mut bins = Vec::with_capacity(points.len() * reps);
        for rep in 0..reps {
            for p in points {
                let mut r = crate::soilbincli::resolve(Some(&bin), None, Some(p[2]), Some(&cal), None)?;
                r.bin.speed = p[0];
                r.bin.working_depth = p[1];
                r.bin.profile.clear();
                r.bin.threads = 1;
                r.bin.seed += REPLICATE_SEED_STRIDE * rep as u64;
                r.bin.travel_time = (r.bin.steady_after() + self.steady_length_m - r.bin.start_x()) / p[0];
                r.bin
                    .validate()
                    .map_err(|e| anyhow::anyhow!("design point v = {} m/s, d = {} m: {e}", p[0], p[1]))?;
                bins.push(r.bin);
            }
        }
        let point = |k: usize| &points[k % points.len()];
        let stored: Vec<Option<f64>> = (0..bins.len())
            .map(|k| store.get(STORE_STAGE, k as u64, point(k)))
            .collect();
        let recalled = stored.iter().flatten().count();
        if recalled > 0 {
            eprintln!(
                "soil bin: {recalled} of {} runs recalled from {}",
                bins.len(),
                store_name(store)
            );
        }
        // One bed per moisture and replicate: the design's runs there differ only in the tool's
        // motion; one whose runs are all stored needs none.
        let bed_of = |k: usize| (k / points.len(), point(k)[2]);
        let mut beds_needed: Vec<(usize, f64)> = (0..bins.len()).filter(|&k| stored[k].is_none()).map(bed_of).collect();
        beds_needed.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        beds_needed.dedup();
        let beds = parallel_map(&beds_needed, self.parallel_runs, |_, &(rep, m)| {
            let first = (0..bins.len()).find(|&k| bed_of(k) == (rep, m)).unwrap_or(0);
            let bed = shovel_sim::soilbin::prepare_bed(&bins[first])
                .map_err(|e| anyhow::anyhow!("soil bin at {m} % (replicate {rep}): {e}"));
            eprintln!("soil bin bed at {m:.2} % moisture (replicate {rep}) prepared");
            bed
        });
        let beds: Vec<_> = beds.into_iter().collect::<Result<_>>()?;
        let bed_index = |k: usize| beds_needed.iter().position(|&b| b == bed_of(k)).unwrap_or(0);
        let done = std::sync::atomic::AtomicUsize::new(recalled);
        let store = std::sync::Mutex::new(store);
        parallel_map(&bins, self.parallel_runs, |k, b| {
            if let Some(y) = stored[k] {
                return Ok(y);
            }
            let mut res = shovel_sim::soilbin::cut(&beds[bed_index(k)], b)
                .map_err(|e| anyhow::anyhow!("soil bin at design point {} (run {k}): {e}", k % points.len()))?;
            let ci = crate::soilbincli::draft_ci(&mut res);
            // A run that could not measure a steady draft must not enter the fit.
            if res.steady_samples < MIN_STEADY_SAMPLES || !res.draft_scaled.is_finite() {
                bail!(
                    "soil bin at design point {} (run {k}, v = {} m/s, d = {} m): {} steady samples, draft {} N ({})",
                    k % points.len(),
                    b.speed,
                    b.working_depth,
                    res.steady_samples,
                    res.draft_scaled,
                    res.warnings.join("; ")
                );
            }
            for w in &res.warnings {
                eprintln!(
                    "warning: soil bin at design point {} (run {k}, replicate {}): {w}",
                    k % points.len(),
                    k / points.len()
                );
            }
            let r = res.draft_scaled;
            let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            let pm = ci.map_or(f64::NAN, |c| res.scaled(c.half_width()));
            eprintln!(
                "soil bin {n}/{}: v = {:.3} m/s, d = {:.3} m, moisture {:.2} %, replicate {}: {r:.1} N ± {pm:.1} (95 %)",
                bins.len(),
                b.speed,
                b.working_depth,
                point(k)[2],
                k / points.len()
            );
            store
                .lock()
                .map_err(|_| anyhow::anyhow!("a soil-bin run panicked while holding the run store"))?
                .put(STORE_STAGE, k as u64, &FACTORS.map(String::from), point(k), r)?;
            Ok(r)
        })
        .into_iter()
        .collect()
    }
}

/// `f(index, item)` over `items`, `n` at a time on scoped threads, results in input order.
fn parallel_map<T: Sync, R: Send>(items: &[T], n: usize, f: impl Fn(usize, &T) -> R + Sync) -> Vec<R> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let out: std::sync::Mutex<Vec<(usize, R)>> = std::sync::Mutex::new(Vec::with_capacity(items.len()));
    std::thread::scope(|sc| {
        for _ in 0..n.max(1).min(items.len().max(1)) {
            sc.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(x) = items.get(k) else { break };
                let r = f(k, x);
                out.lock().unwrap_or_else(|e| e.into_inner()).push((k, r));
            });
        }
    });
    let mut v = out.into_inner().unwrap_or_else(|e| e.into_inner());
    v.sort_by_key(|x| x.0);
    v.into_iter().map(|x| x.1).collect()
}

/// The analytic source: tool geometry and soil strength against moisture (piecewise linear in
/// moisture, % wet basis; held beyond the table's ends).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnalyticSource {
    /// Tool width, m.
    pub width_m: f64,
    /// Rake angle (face to horizontal), degrees.
    pub rake_angle_deg: f64,
    /// Moisture points of the tables, % wet basis, increasing.
    pub moisture_pct_wet: Vec<f64>,
    /// Cohesion at those moistures, Pa.
    pub cohesion_pa: Vec<f64>,
    /// Soil–steel adhesion, Pa.
    pub adhesion_pa: Vec<f64>,
    /// Internal friction angle, degrees.
    pub internal_friction_deg: Vec<f64>,
    /// Soil–steel friction angle, degrees.
    pub soil_metal_friction_deg: Vec<f64>,
    /// Dry bulk density, kg/m³ (the wet density follows from the moisture).
    pub dry_bulk_density_kg_per_m3: f64,
    /// Where the tables come from (stored in the provenance).
    pub notes: String,
}

impl AnalyticSource {
    /// Mean horizontal draft, N, of the narrow-tine estimate at speed, depth and moisture.
    pub fn draft(&self, speed: f64, depth: f64, moisture_pct_wet: f64) -> Result<f64> {
        let n = self.moisture_pct_wet.len();
        for (name, t) in [
            ("cohesion_pa", &self.cohesion_pa),
            ("adhesion_pa", &self.adhesion_pa),
            ("internal_friction_deg", &self.internal_friction_deg),
            ("soil_metal_friction_deg", &self.soil_metal_friction_deg),
        ] {
            if t.len() != n {
                bail!("source.{name}: {} values for {n} moisture points", t.len());
            }
        }
        if n == 0 || self.moisture_pct_wet.windows(2).any(|w| w[1] <= w[0]) {
            bail!("source.moisture_pct_wet: must be a non-empty increasing list");
        }
        let at = |t: &[f64]| crate::conditions::interp(&self.moisture_pct_wet, t, moisture_pct_wet);
        let w = moisture_pct_wet / 100.0;
        let tool = shovel_sim::earthmoving::Tool {
            width_m: self.width_m,
            rake_angle_rad: self.rake_angle_deg.to_radians(),
        };
        let soil = shovel_sim::earthmoving::Soil {
            // Wet bulk density: dry density times (1 + dry-basis moisture).
            bulk_density_kg_per_m3: self.dry_bulk_density_kg_per_m3 / (1.0 - w),
            internal_friction_rad: at(&self.internal_friction_deg).to_radians(),
            cohesion_pa: at(&self.cohesion_pa),
            adhesion_pa: at(&self.adhesion_pa),
            soil_metal_friction_rad: at(&self.soil_metal_friction_deg).to_radians(),
            surcharge_pa: 0.0,
        };
        let e = shovel_sim::earthmoving::narrow_tine(&tool, &soil, depth, speed).map_err(|e| {
            anyhow::anyhow!("analytic source at v = {speed} m/s, d = {depth} m, moisture {moisture_pct_wet} %: {e}")
        })?;
        Ok(e.horizontal_n)
    }
}

/// Runs a plan: evaluates the source on the design and fits the surrogate (the plan file's
/// digest goes into the provenance). A DEM source keeps its finished runs in the run store at
/// `store` (if given), so an interrupted fit resumes; the store is refused if it holds runs of
/// another bin (its file, or the bin it resolves to), calibration, bond calibration, STL tool,
/// steady length or shovel version.
pub fn run_plan(plan_path: &Path, command: &str, store: Option<&Path>) -> Result<Surrogate> {
    use sha2::{Digest, Sha256};
    let text = std::fs::read_to_string(plan_path).with_context(|| format!("{}: cannot read", plan_path.display()))?;
    let plan: Plan = toml::from_str(&text).with_context(|| format!("{}: not a surrogate plan", plan_path.display()))?;
    if plan.factor.len() != 3 || plan.factor.iter().zip(FACTORS).any(|(f, n)| f.name != n) {
        bail!("{}: factor: must be {FACTORS:?} in this order", plan_path.display());
    }
    let points = design_points(&plan.factor, plan.centre_points.max(1))?;
    let (y, source, notes) = match &plan.source {
        SourcePlan::Analytic(src) => (
            points
                .iter()
                .map(|p| src.draft(p[0], p[1], p[2]))
                .collect::<Result<Vec<f64>>>(),
            "analytic:godwin-odogherty",
            src.notes.clone(),
        ),
        SourcePlan::Soilbin(src) => {
            if plan.centre_points > 1 {
                bail!(
                    "{}: centre_points = {}: the DEM runs are deterministic, so repeated points would be identical \
                     (source.replicates cuts each point in fresh beds)",
                    plan_path.display(),
                    plan.centre_points
                );
            }
            let dir = plan_path.parent().unwrap_or(Path::new(""));
            let digest_of = |p: &Path| -> Result<String> {
                let b =
                    std::fs::read(dir.join(p)).with_context(|| format!("{}: cannot read", dir.join(p).display()))?;
                Ok(hex(&Sha256::digest(&b)))
            };
            let mut notes = format!(
                "DEM soil bin {} sha256:{}, soil from {} sha256:{}",
                src.bin.display(),
                digest_of(&src.bin)?,
                src.calibration.display(),
                digest_of(&src.calibration)?
            );
            // The bin file's own bond calibration, relative to the bin file.
            let bin_file: crate::soilbincli::SoilBinFile = crate::overlay::read_toml(&dir.join(&src.bin))?.0;
            if let Some(b) = bin_file.bond_calibration {
                let b = src.bin.parent().unwrap_or(Path::new("")).join(b);
                notes.push_str(&format!(", bonds from {} sha256:{}", b.display(), digest_of(&b)?));
            }
            // A tool from STL: its mesh is an input too. The whole bin as resolved at the first
            // point is recorded (and binds the store), so a preset default changed between
            // shovel builds (the bin file unchanged) shows, and cannot mix runs of two beds.
            if let Some(p) = points.first() {
                let r = crate::soilbincli::resolve(
                    Some(&dir.join(&src.bin)),
                    None,
                    Some(p[2]),
                    Some(&dir.join(&src.calibration)),
                    None,
                )?;
                // The mesh's path depends on how the plan was named; its bytes are digested below.
                let bin = shovel_sim::soilbin::SoilBin {
                    tool: shovel_sim::soilbin::Tool {
                        stl: None,
                        ..r.bin.tool.clone()
                    },
                    ..r.bin.clone()
                };
                let resolved = hex(&Sha256::digest(serde_json::to_string(&bin)?.as_bytes()));
                if let Some(stl) = &r.bin.tool.stl {
                    // Already joined to the plan's directory; recorded relative to it, as the rest.
                    let b = std::fs::read(stl).with_context(|| format!("{}: cannot read", stl.display()))?;
                    let shown = stl.strip_prefix(dir).unwrap_or(stl);
                    notes.push_str(&format!(
                        ", tool {} sha256:{}",
                        shown.display(),
                        hex(&Sha256::digest(&b))
                    ));
                }
                notes.push_str(&format!(", bin as resolved sha256:{resolved}"));
            }
            let mut runs = match store {
                Some(p) => RunStore::open(p)?,
                None => RunStore::in_memory(),
            };
            let description = format!(
                "{notes}\nsteady_length_m = {}\nshovel {}",
                src.steady_length_m,
                env!("CARGO_PKG_VERSION")
            );
            let name = store_name(&runs);
            let bound = runs
                .bind_experiment(&description)
                .with_context(|| format!("delete {name} to fit afresh (it holds the runs of another bin, calibration, tool or steady length)"))?;
            if let Some(n) = bound {
                eprintln!(
                    "warning: {}: {n} runs of an unrecorded configuration",
                    store_name(&runs)
                );
            }
            let fp = crate::calibrate::tag_engine(&mut runs, &name)?;
            if src.replicates > 1 {
                notes.push_str(&format!(", {} beds per design point", src.replicates));
            }
            let y = src.drafts(dir, &points, &mut runs);
            // Which engine builds made the drafts: more than one and the fit does not reproduce
            // bit for bit from an empty store.
            let engines: Vec<String> = crate::calibrate::engine_runs(&runs, fp)
                .iter()
                .map(|e| format!("{} ({} runs)", e.fingerprint, e.runs))
                .collect();
            notes.push_str(&format!(", engine {}", engines.join(", ")));
            (y, "dem:soilbin", notes)
        }
    };
    let y = y.with_context(|| format!("{}", plan_path.display()))?;
    let digest = Sha256::digest(text.as_bytes());
    let provenance = Provenance {
        source: source.into(),
        command: command.into(),
        version: env!("CARGO_PKG_VERSION").into(),
        plan: format!("{} sha256:{}", plan_path.display(), hex(&digest)),
        notes,
    };
    // Replicates repeat the design (run r × points + k is point k).
    let at: Vec<[f64; 3]> = (0..y.len()).map(|k| points[k % points.len()]).collect();
    fit_surrogate(plan.factor, &at, &y, plan.calibrated_moisture_pct_wet, provenance)
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ranges() -> Vec<Range> {
        [(0.1, 0.7), (0.08, 0.25), (1.0, 20.0)]
            .iter()
            .zip(FACTORS)
            .map(|(&(low, high), n)| Range {
                name: n.into(),
                low,
                high,
            })
            .collect()
    }

    fn prov() -> Provenance {
        Provenance {
            source: "test".into(),
            command: String::new(),
            version: String::new(),
            plan: String::new(),
            notes: String::new(),
        }
    }

    /// A quadratic truth in actual units.
    fn truth(v: f64, d: f64, m: f64) -> f64 {
        300.0 + 900.0 * v * v + 4.0e4 * d * d + 25.0 * m * d * 100.0 - 2.0 * m * m
    }

    #[test]
    fn prediction_intervals_cover_fresh_noisy_runs_as_often_as_they_say() {
        // A noisy source: the 95 % interval at a point (and averaged along a path) must hold a
        // fresh source run there in 95 % of the fits — checked over 2 000 independent data sets.
        let pts = design_points(&ranges(), 1).unwrap();
        let path: Vec<[f64; 3]> = (0..20)
            .map(|i| [0.2 + 0.01 * i as f64, 0.17, 9.0 + 0.1 * i as f64])
            .collect();
        let path_truth = path.iter().map(|p| truth(p[0], p[1], p[2])).sum::<f64>() / path.len() as f64;
        let sd = 15.0;
        let mut rng = shovel_sim::generate::Rng::new(11);
        let (mut hit_point, mut hit_path, trials) = (0, 0, 2000);
        for _ in 0..trials {
            let y: Vec<f64> = pts
                .iter()
                .map(|p| truth(p[0], p[1], p[2]) + sd * rng.normal())
                .collect();
            let s = fit_surrogate(ranges(), &pts, &y, 8.0, prov()).unwrap();
            let (lo, hi) = s.interval(&[[0.33, 0.17, 9.56]]).unwrap();
            let fresh = truth(0.33, 0.17, 9.56) + sd * rng.normal();
            hit_point += usize::from((lo..=hi).contains(&fresh));
            // A fresh run along the path: its mean carries one run's scatter.
            let (lo, hi) = s.interval(&path).unwrap();
            let fresh = path_truth + sd * rng.normal();
            hit_path += usize::from((lo..=hi).contains(&fresh));
        }
        for (what, hits) in [("point", hit_point), ("path", hit_path)] {
            let rate = hits as f64 / trials as f64;
            // Binomial sd at 0.95 over 2 000 trials is 0.005: ±4 sd.
            assert!((rate - 0.95).abs() < 0.02, "{what}: coverage {rate}");
        }
    }

    #[test]
    fn runs_are_stored_and_checked_and_old_files_load_without_intervals() {
        let pts = design_points(&ranges(), 1).unwrap();
        let mut rng = shovel_sim::generate::Rng::new(3);
        let y: Vec<f64> = pts
            .iter()
            .map(|p| truth(p[0], p[1], p[2]) + 10.0 * rng.normal())
            .collect();
        let s = fit_surrogate(ranges(), &pts, &y, 8.0, prov()).unwrap();
        assert_eq!(s.format_version, 2);
        let text = toml::to_string(&s).unwrap();
        let back = Surrogate::parse(&text, "s.toml").unwrap();
        assert_eq!(back.runs, s.runs);
        assert_eq!(back.interval(&[[0.3, 0.1, 5.0]]), s.interval(&[[0.3, 0.1, 5.0]]));
        // A coefficient edited by hand no longer follows from the runs: refused, naming the term.
        let mut edited = s.clone();
        edited.coefficients[2] += 1.0;
        let err = format!(
            "{:#}",
            Surrogate::parse(&toml::to_string(&edited).unwrap(), "s.toml").unwrap_err()
        );
        assert!(
            err.contains("s.toml") && err.contains(&format!("`{}`", s.terms[2])),
            "{err}"
        );
        // Format 1 (no runs): predictions as before, no interval.
        let mut old = s.clone();
        old.runs.clear();
        old.format_version = 1;
        let old = Surrogate::parse(&toml::to_string(&old).unwrap(), "old.toml").unwrap();
        assert_eq!(old.predict(0.3, 0.1, 5.0), s.predict(0.3, 0.1, 5.0));
        assert_eq!(old.interval(&[[0.3, 0.1, 5.0]]), None);
        let (lo, hi) = s.interval(&[[0.3, 0.1, 5.0]]).unwrap();
        assert!(lo < s.predict(0.3, 0.1, 5.0) && s.predict(0.3, 0.1, 5.0) < hi);
    }

    #[test]
    fn a_quadratic_source_is_reproduced_exactly_and_round_trips() {
        // A response that is itself quadratic in actual units: the fit must return it everywhere.
        let g = |v: f64, d: f64, m: f64| 300.0 + 900.0 * v * v + 4.0e4 * d * d + 25.0 * m * d * 100.0 - 2.0 * m * m;
        let pts = design_points(&ranges(), 1).unwrap();
        assert_eq!(pts.len(), 15);
        let y: Vec<f64> = pts.iter().map(|p| g(p[0], p[1], p[2])).collect();
        let s = fit_surrogate(ranges(), &pts, &y, 8.0, prov()).unwrap();
        for &(v, d, m) in &[(0.33, 0.17, 9.56), (0.1, 0.25, 1.0), (0.6, 0.1, 15.0)] {
            assert!((s.predict(v, d, m) - g(v, d, m)).abs() < 1e-6 * g(v, d, m).abs());
        }
        let dd = 2.0 * 4.0e4 * 0.17 + 25.0 * 9.56 * 100.0;
        assert!((s.d_depth(0.33, 0.17, 9.56) - dd).abs() < 1e-3 * dd);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.toml");
        s.save(&p).unwrap();
        let back = Surrogate::load(&p).unwrap();
        assert_eq!(back.predict(0.33, 0.17, 9.56), s.predict(0.33, 0.17, 9.56));
        assert_eq!(s.outside([0.33, 0.3, 9.56]), vec!["depth_m"]);
    }

    #[test]
    fn bad_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, "format = \"x\"").unwrap();
        let e = format!("{:#}", Surrogate::load(&p).unwrap_err());
        assert!(e.contains("bad.toml"), "{e}");
        // A NaN coefficient, and a moisture given as a fraction, are refused (with stored runs
        // and without).
        let good = crate::fieldcli::BUNDLED_SURROGATE;
        let mut s = Surrogate::parse(good, "bundled").unwrap();
        for with_runs in [true, false] {
            if !with_runs {
                s.runs.clear();
            }
            let mut nan = s.clone();
            nan.coefficients[2] = f64::NAN;
            let text = toml::to_string(&nan).unwrap();
            let e = format!("{:#}", Surrogate::parse(&text, "nan.toml").unwrap_err());
            assert!(e.contains("nan.toml") && e.contains("not a number"), "{e}");
            let mut frac = s.clone();
            frac.calibrated_moisture_pct_wet = 0.08;
            let text = toml::to_string(&frac).unwrap();
            let e = format!("{:#}", Surrogate::parse(&text, "frac.toml").unwrap_err());
            assert!(e.contains("calibrated_moisture_pct_wet"), "{e}");
        }
    }
}
