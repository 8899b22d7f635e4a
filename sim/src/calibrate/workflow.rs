//! The reference study's calibration chain on any experiment (a virtual test measuring one
//! response): a central composite design over wide ranges, ranges narrowed around the targets,
//! Plackett–Burman screening on the narrowed ranges, Box–Behnken on the significant factors, an
//! optimisation to each target and a verification run at each optimum. Runs go through a
//! [`RunStore`], so an interrupted calibration resumes; runs of a stage execute in parallel.
//!
//! Choices where the study is silent (documented in `docs/calibration.md`):
//! - the CCD is inscribed (axial points at the range ends, factorial points at ±1/α): the wide
//!   ranges are physical bounds (γ ≥ 0, e ≤ 1) that a circumscribed design would step over;
//! - narrowing: the CCD's quadratic surface is solved for every target; each factor's narrowed
//!   range spans the solutions' values ± `narrow_margin` (coded), at least `narrow_min_width`
//!   wide, inside the wide range;
//! - significance: PB-12 linear model, factors with p < `screening_alpha`; at least 3 (a
//!   Box–Behnken needs 3; the largest |t| fill up) and at most `max_bbd_factors`;
//! - factors not carried to the Box–Behnken stay at their narrowed centre;
//! - optimum: the targets are taken in order of moisture; of each target's hitting solutions the
//!   one nearest the previous target's (the first: nearest the design centre), so the parameter
//!   sets move continuously with moisture instead of jumping along the target contour.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::store::{RunStore, StoreError};
use crate::doe::design::{box_behnken, central_composite, plackett_burman, Alpha, CcdFace, CcdOptions, Factor};
use crate::doe::fit::{fit, Fit, Model, Pareto, Term};
use crate::doe::optimise::{hit_target, Bounds, FnSurface, OptimiseOptions, Surface};
use crate::doe::DoeError;

/// An experiment: one response from actual factor values (in the chain's factor order). `seed`
/// differs between runs (replicated design points included), so a DEM test packs its particles
/// afresh for each and replicates measure the packing's scatter (the pure error).
pub trait Experiment: Sync {
    /// Runs the experiment.
    fn run(&self, values: &[f64], seed: u64) -> Result<f64, String>;
}

impl<F: Fn(&[f64], u64) -> Result<f64, String> + Sync> Experiment for F {
    fn run(&self, values: &[f64], seed: u64) -> Result<f64, String> {
        self(values, seed)
    }
}

/// The seed of run `run` of `stage`: stable across resumes.
fn run_seed(stage: &str, run: usize) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in stage.bytes().chain((run as u64).to_le_bytes()) {
        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// A target response, e.g. the measured angle of repose at one moisture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    /// Label (e.g. "4 %").
    pub name: String,
    /// Moisture content, wet basis (%).
    pub moisture_pct_wet: f64,
    /// The response to hit.
    pub value: f64,
}

/// Settings of the chain (defaults in [`ChainOptions::default`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChainOptions {
    /// CCD centre points (factorial block, axial block).
    pub ccd_centre: (usize, usize),
    /// Coded margin added around the targets' CCD solutions when narrowing.
    pub narrow_margin: f64,
    /// Smallest narrowed width (coded, of the wide range).
    pub narrow_min_width: f64,
    /// Significance level of the screening.
    pub screening_alpha: f64,
    /// Most factors carried to the Box–Behnken design.
    pub max_bbd_factors: usize,
    /// Box–Behnken centre points.
    pub bbd_centre: usize,
    /// Experiments run at once.
    pub parallel_runs: usize,
}

impl Default for ChainOptions {
    fn default() -> Self {
        ChainOptions {
            ccd_centre: (1, 1),
            narrow_margin: 0.25,
            narrow_min_width: 0.5,
            screening_alpha: 0.05,
            max_bbd_factors: 4,
            bbd_centre: 3,
            parallel_runs: 2,
        }
    }
}

/// A chain failure.
#[derive(Debug, thiserror::Error)]
pub enum ChainError {
    /// Bad plan input, naming the field.
    #[error("{field}: {message}")]
    Invalid {
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The design or fit failed.
    #[error(transparent)]
    Doe(#[from] DoeError),
    /// An experiment failed.
    #[error("{stage} run {run} at {inputs:?}: {message}")]
    Run {
        /// Stage.
        stage: String,
        /// Run index in the stage.
        run: usize,
        /// Factor values.
        inputs: Vec<f64>,
        /// The experiment's error.
        message: String,
    },
    /// The run store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// One designed stage: its factors, runs (coded and actual), responses and fitted model.
#[derive(Debug, Clone, Serialize)]
pub struct Stage {
    /// Stage name (`ccd`, `screening`, `bbd`).
    pub name: String,
    /// The factors of the design (actual ranges).
    pub factors: Vec<Factor>,
    /// Coded runs.
    pub coded: Vec<Vec<f64>>,
    /// Actual values of every chain factor per run (fixed factors included).
    pub actual: Vec<Vec<f64>>,
    /// Responses.
    pub response: Vec<f64>,
    /// Runs taken from the store instead of executed.
    pub resumed: usize,
    /// The fitted model.
    pub fit: Fit,
}

/// The calibration of one target.
#[derive(Debug, Clone, Serialize)]
pub struct TargetResult {
    /// The target.
    pub target: Target,
    /// The calibrated value of every chain factor (actual units).
    pub parameters: Vec<(String, f64)>,
    /// The Box–Behnken surface's prediction there.
    pub predicted: f64,
    /// The verification run's response.
    pub verified: f64,
    /// |verified − target| / |target| (%).
    pub relative_error_pct: f64,
}

/// Everything the chain found.
#[derive(Debug, Clone, Serialize)]
pub struct ChainResult {
    /// The wide-range CCD (quadratic model).
    pub ccd: Stage,
    /// The narrowed ranges.
    pub narrowed: Vec<Factor>,
    /// The Plackett–Burman screening (linear model).
    pub screening: Stage,
    /// Its Pareto of standardized effects.
    pub pareto: Pareto,
    /// Factors carried to the Box–Behnken stage, by name.
    pub significant: Vec<String>,
    /// The Box–Behnken stage (quadratic model on the significant factors).
    pub bbd: Stage,
    /// Per target.
    pub targets: Vec<TargetResult>,
}

/// Progress reports: (stage, finished runs, runs in the stage).
pub type Progress<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

struct Ctx<'a> {
    factors: &'a [Factor],
    names: Vec<String>,
    experiment: &'a dyn Experiment,
    store: std::sync::Mutex<&'a mut RunStore>,
    progress: Progress<'a>,
    pool: rayon::ThreadPool,
}

impl Ctx<'_> {
    /// Runs (or recalls) every row of `actual`; returns the responses and how many were recalled.
    fn run_all(&self, stage: &str, actual: &[Vec<f64>]) -> Result<(Vec<f64>, usize), ChainError> {
        let n = actual.len();
        let done = std::sync::atomic::AtomicUsize::new(0);
        let resumed = std::sync::atomic::AtomicUsize::new(0);
        (self.progress)(stage, 0, n);
        let out: Vec<Result<f64, ChainError>> = self.pool.install(|| {
            actual
                .par_iter()
                .enumerate()
                .map(|(run, x)| {
                    let stored = self.store.lock().map_err(|_| poisoned())?.get(stage, run as u64, x);
                    let y = match stored {
                        Some(y) => {
                            resumed.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            y
                        }
                        None => {
                            let y =
                                self.experiment
                                    .run(x, run_seed(stage, run))
                                    .map_err(|message| ChainError::Run {
                                        stage: stage.into(),
                                        run,
                                        inputs: x.clone(),
                                        message,
                                    })?;
                            if !y.is_finite() {
                                return Err(ChainError::Run {
                                    stage: stage.into(),
                                    run,
                                    inputs: x.clone(),
                                    message: format!("response {y} is not finite"),
                                });
                            }
                            self.store
                                .lock()
                                .map_err(|_| poisoned())?
                                .put(stage, run as u64, &self.names, x, y)?;
                            y
                        }
                    };
                    let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                    (self.progress)(stage, d, n);
                    Ok(y)
                })
                .collect()
        });
        let y = out.into_iter().collect::<Result<Vec<f64>, _>>()?;
        Ok((y, resumed.into_inner()))
    }

    /// Runs a design over `sub` (indices into the chain factors, ranges `ranges`), the other
    /// factors at `fixed`, and fits `model`.
    #[allow(clippy::too_many_arguments)]
    fn stage(
        &self,
        name: &str,
        coded: Vec<Vec<f64>>,
        sub: &[usize],
        ranges: &[Factor],
        fixed: &[f64],
        model: Model,
    ) -> Result<Stage, ChainError> {
        let actual: Vec<Vec<f64>> = coded
            .iter()
            .map(|row| {
                let mut x = fixed.to_vec();
                for (c, &k) in sub.iter().enumerate() {
                    x[k] = ranges[k].to_actual(row[c]);
                }
                x
            })
            .collect();
        let (response, resumed) = self.run_all(name, &actual)?;
        let fit = fit(&coded, &response, &model)?;
        Ok(Stage {
            name: name.into(),
            factors: sub.iter().map(|&k| ranges[k].clone()).collect(),
            coded,
            actual,
            response,
            resumed,
            fit,
        })
    }
}

fn poisoned() -> ChainError {
    ChainError::Invalid {
        field: "store".into(),
        message: "a run panicked while holding the store".into(),
    }
}

/// The target-hitting point of `fit` nearest `anchor` (coded), if any solution is within the
/// optimiser's tolerance of the target.
fn solve(fit: &Fit, target: f64, anchor: &[f64]) -> Result<Vec<f64>, ChainError> {
    let k = fit.model.factors;
    let bounds = Bounds::cube(k);
    let mut opts = OptimiseOptions::default();
    opts.starts.push(anchor.to_vec());
    // The point of the target contour nearest the anchor: minimise (ŷ − target)² + λ|x − anchor|²
    // with λ small enough that the pull costs ~1e-6 of the target (λ d / |∇ŷ| off the contour).
    let lambda = 1e-6 * target * target;
    let penalised = FnSurface::new(k, |x: &[f64]| {
        let d2: f64 = x.iter().zip(anchor).map(|(a, b)| (a - b) * (a - b)).sum();
        ((fit.value(x) - target).powi(2) + lambda * d2).sqrt()
    });
    let sols = hit_target(&penalised, 0.0, &bounds, &opts)?;
    let best = sols.first().ok_or_else(|| ChainError::Invalid {
        field: "targets".into(),
        message: format!("no solution for target {target}"),
    })?;
    Ok(best.coded.clone())
}

/// Solutions for every target, taken in order of moisture, each nearest the previous one.
fn solve_path(fit: &Fit, targets: &[Target]) -> Result<Vec<Vec<f64>>, ChainError> {
    let mut order: Vec<usize> = (0..targets.len()).collect();
    order.sort_by(|&a, &b| targets[a].moisture_pct_wet.total_cmp(&targets[b].moisture_pct_wet));
    let mut out = vec![Vec::new(); targets.len()];
    let mut anchor = vec![0.0; fit.model.factors];
    for i in order {
        let c = solve(fit, targets[i].value, &anchor)?;
        anchor = c.clone();
        out[i] = c;
    }
    Ok(out)
}

/// Runs the chain for `factors` (wide ranges) and `targets`.
pub fn run_chain(
    factors: &[Factor],
    targets: &[Target],
    experiment: &dyn Experiment,
    store: &mut RunStore,
    options: &ChainOptions,
    progress: Progress<'_>,
) -> Result<ChainResult, ChainError> {
    let k = factors.len();
    if !(3..=11).contains(&k) {
        return Err(ChainError::Invalid {
            field: "factor".into(),
            message: format!("{k} factors: the chain needs 3 to 11 (PB-12 screening, Box–Behnken ≥ 3)"),
        });
    }
    if targets.is_empty() {
        return Err(ChainError::Invalid {
            field: "target".into(),
            message: "no targets".into(),
        });
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.parallel_runs.max(1))
        .build()
        .map_err(|e| ChainError::Invalid {
            field: "parallel_runs".into(),
            message: e.to_string(),
        })?;
    let ctx = Ctx {
        factors,
        names: factors.iter().map(|f| f.name.clone()).collect(),
        experiment,
        store: std::sync::Mutex::new(store),
        progress,
        pool,
    };
    let all: Vec<usize> = (0..k).collect();
    let centre: Vec<f64> = factors.iter().map(|f| f.mid()).collect();

    // 1. CCD over the wide ranges, quadratic surface.
    let ccd_design = central_composite(
        k,
        &CcdOptions {
            face: CcdFace::Inscribed,
            alpha: Alpha::Rotatable,
            centre: options.ccd_centre,
            generators: Vec::new(),
        },
    )?;
    let ccd = ctx.stage("ccd", ccd_design.runs, &all, ctx.factors, &centre, Model::quadratic(k))?;

    // 2. Narrow every range around the targets' solutions on the CCD surface.
    let sols = solve_path(&ccd.fit, targets)?;
    let mut narrowed = Vec::with_capacity(k);
    for (j, f) in factors.iter().enumerate() {
        let lo = sols.iter().map(|s| s[j]).fold(f64::INFINITY, f64::min) - options.narrow_margin;
        let hi = sols.iter().map(|s| s[j]).fold(f64::NEG_INFINITY, f64::max) + options.narrow_margin;
        let mid = 0.5 * (lo + hi);
        let half = (0.5 * (hi - lo)).max(0.5 * options.narrow_min_width).min(1.0);
        let mid = mid.clamp(-1.0 + half, 1.0 - half);
        narrowed.push(Factor::new(
            f.name.clone(),
            f.to_actual(mid - half),
            f.to_actual(mid + half),
        )?);
    }
    let narrowed_centre: Vec<f64> = narrowed.iter().map(|f| f.mid()).collect();

    // 3. Plackett–Burman screening on the narrowed ranges.
    let pb = plackett_burman(12, k)?;
    let screening = ctx.stage(
        "screening",
        pb.runs,
        &all,
        &narrowed,
        &narrowed_centre,
        Model::linear(k),
    )?;
    let pareto = screening.fit.pareto(options.screening_alpha)?;
    // Factor index of each main-effect coefficient, by |t|, largest first.
    let mut effects: Vec<(usize, f64, f64)> = Vec::with_capacity(k);
    for j in 0..k {
        let name = Term::product(k, &[j])?.name();
        let c = screening.fit.coefficients.iter().find(|c| c.term == name);
        effects.push((
            j,
            c.and_then(|c| c.t_value).map_or(0.0, f64::abs),
            c.and_then(|c| c.p_value).unwrap_or(1.0),
        ));
    }
    effects.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut chosen: Vec<usize> = effects
        .iter()
        .filter(|e| e.2 < options.screening_alpha)
        .map(|e| e.0)
        .take(options.max_bbd_factors.max(3))
        .collect();
    for e in &effects {
        if chosen.len() >= 3 {
            break;
        }
        if !chosen.contains(&e.0) {
            chosen.push(e.0);
        }
    }
    chosen.sort_unstable();

    // 4. Box–Behnken on the significant factors, the rest at their narrowed centre.
    let bb = box_behnken(chosen.len(), options.bbd_centre)?;
    let bbd = ctx.stage(
        "bbd",
        bb.runs,
        &chosen,
        &narrowed,
        &narrowed_centre,
        Model::quadratic(chosen.len()),
    )?;

    // 5. Optimise to each target, verify by an independent run.
    let mut plan = Vec::new();
    for (t, c) in targets.iter().zip(solve_path(&bbd.fit, targets)?) {
        let mut x = narrowed_centre.clone();
        for (ci, &j) in chosen.iter().enumerate() {
            x[j] = narrowed[j].to_actual(c[ci]);
        }
        let predicted = bbd.fit.predict(&c)?.value;
        plan.push((t.clone(), x, predicted));
    }
    let actual: Vec<Vec<f64>> = plan.iter().map(|p| p.1.clone()).collect();
    let (verified, _) = ctx.run_all("verify", &actual)?;
    let targets = plan
        .into_iter()
        .zip(verified)
        .map(|((t, x, predicted), v)| TargetResult {
            relative_error_pct: 100.0 * (v - t.value).abs() / t.value.abs(),
            parameters: ctx.names.iter().cloned().zip(x).collect(),
            target: t,
            predicted,
            verified: v,
        })
        .collect();
    Ok(ChainResult {
        significant: chosen.iter().map(|&j| factors[j].name.clone()).collect(),
        ccd,
        narrowed,
        screening,
        pareto,
        bbd,
        targets,
    })
}
