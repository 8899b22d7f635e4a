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
//!   sets move continuously with moisture instead of jumping along the target contour;
//! - verification: `verify_replicates` independent runs (fresh packings) at each optimum, their
//!   mean against the target. A virtual test scatters from packing to packing (the Box–Behnken
//!   pure error), so one run cannot tell a 2 % miss from noise. When the mean misses by more than
//!   `tolerance_pct`, the surface is biased there: the next round solves it for a corrected aim,
//!   nearest the current point, and verifies afresh, up to `refine_rounds` times. The first
//!   correction shifts the aim by the miss (`aim + target − mean`, a constant bias); later ones
//!   fit a straight line through every round's replicates against the surface's prediction at
//!   their point (the surface's slope can be wrong too; with two rounds the secant) and solve it
//!   for the target, the slope kept within [1/4, 4] of the surface's so noise cannot send it off. A miss
//!   inside the replicates' 95 % confidence interval is not re-aimed (it is scatter, not bias);
//!   the note says how many replicates would bring the interval's half-width within the
//!   tolerance (Student t; that is a 50 % chance of detecting a miss of exactly the tolerance).
//!   With `verify_batch` > 0 the replicates run in batches, and a target the replicates already
//!   settle after a batch (its interval at a strict interim level, two-sided 0.001 —
//!   Haybittle–Peto, so the overall level stays about 5 % — inside the tolerance band, or
//!   excluding the target with the mean outside the band) gets no more. A round stopped early on
//!   a miss overstates it a little (it stopped because its mean had wandered far): it is re-aimed
//!   on its own evidence but left out of the pooled bias below.
//!   Misses that are each inside their scatter can still lean one way together: when round 0's
//!   signed relative misses over the reachable targets (at least three) have a mean that a
//!   two-sided 95 % Student t over the targets tells from zero, the surface is biased along the
//!   targets' path, and the targets whose misses were beyond the tolerance but inside their own
//!   interval are re-aimed at `target / (1 + mean miss)` (when a refinement round is left). With
//!   `pooled_look` the same question is asked at round 0's interim looks, of every replicate's
//!   relative miss pooled (see [`ChainOptions::pooled_look`]), so a common bias stops the round
//!   early. An
//!   aim the surface cannot reach inside the design region (its closest point predicts something
//!   else) is not re-aimed further out — the same point would come back; at round 0 (aim =
//!   target) the note says the target is outside the narrowed ranges; it names the factors at a
//!   bound. When that edge point overshot the target instead, the correction points back inside
//!   and is followed (the real chain's 20 % target: the surface overstated the slope at low
//!   rolling friction, the secant's aim fell beyond the edge, and the edge's heaps came out
//!   below the target). The
//!   closest round (smallest relative error; the later on a tie) is the result — the last one
//!   when it met the tolerance, an earlier one when a re-aim went further off; every round is
//!   reported.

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
    use crate::fingerprint::{fnv1a, FNV_OFFSET};
    fnv1a(fnv1a(FNV_OFFSET, stage.as_bytes()), &(run as u64).to_le_bytes())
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
    /// Generators of a fractional factorial core for the CCD, e.g. `["E = ABCD"]` (empty: full
    /// factorial). With many factors the full core is unaffordable (2⁹ = 512 runs for the study's
    /// nine); a resolution-V fraction keeps every quadratic-model term estimable.
    pub ccd_generators: Vec<String>,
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
    /// Times the Box–Behnken design is run, each time with fresh packings (≥ 1; 0 counts as 1):
    /// with a scattered response the surface the targets are solved on is only as good as its
    /// runs, and a run here informs every target at once.
    pub bbd_replicates: usize,
    /// Experiments run at once.
    pub parallel_runs: usize,
    /// Independent verification runs per target (≥ 1); their mean is the verified response.
    pub verify_replicates: usize,
    /// Verification runs per target between looks (0: all `verify_replicates` at once). At each
    /// look but the last, a target whose replicates already settle it — its interval at the
    /// interim level (two-sided 0.001) inside the tolerance band, or excluding the target with
    /// the mean outside the band — gets no more runs this round.
    pub verify_batch: usize,
    /// Size each target's verification to its tolerance band: after a round's first batch
    /// (`verify_batch`), the SD pooled over the round's replicates gives each target the count
    /// whose 95 % interval is no wider than its band (within the batch … `verify_replicates`),
    /// so a large target is not verified more finely than a small one (the angle of repose's
    /// 39.7° needs about 69 packings for ±2 %, its 28.7° about 133).
    pub verify_to_band: bool,
    /// At each look of round 0 before its last (`verify_batch` > 0), test the reachable targets'
    /// replicates together: when their relative misses, pooled, differ from zero at the interim
    /// level (two-sided 0.001) and their mean exceeds the tolerance, the surface is biased along
    /// the targets' path, and every point off by more than the tolerance stops, to be re-aimed
    /// at the round's end, instead of verifying points already known to be off (points inside
    /// the band go on). Off by default, so stores made without it resume to the same decisions.
    pub pooled_look: bool,
    /// Bias-corrected re-aims after the first verification for targets still missing the
    /// tolerance (0: verify once).
    pub refine_rounds: usize,
    /// Relative error (%) below which a target's verification stops, > 0.
    pub tolerance_pct: f64,
    /// Prior SD of the re-aim line's slope about the surface's own (1), ≥ 0: the fitted slope is
    /// shrunk towards 1 by how little the rounds determine it (default 0.25; 0
    /// takes the fitted slope as it is, the rule of stores made before 2026-12-25).
    pub slope_prior_sd: f64,
}

impl Default for ChainOptions {
    fn default() -> Self {
        ChainOptions {
            ccd_centre: (1, 1),
            ccd_generators: Vec::new(),
            narrow_margin: 0.25,
            narrow_min_width: 0.5,
            screening_alpha: 0.05,
            max_bbd_factors: 4,
            bbd_centre: 3,
            bbd_replicates: 1,
            parallel_runs: 2,
            verify_replicates: 3,
            verify_batch: 0,
            verify_to_band: false,
            pooled_look: false,
            refine_rounds: 3,
            tolerance_pct: 2.0,
            slope_prior_sd: SLOPE_PRIOR_SD,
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

/// One verification round of one target.
#[derive(Debug, Clone, Serialize)]
pub struct VerifyRound {
    /// The response the Box–Behnken surface was solved for (the target in round 0, then
    /// bias-corrected).
    pub aim: f64,
    /// Every chain factor's value (actual units).
    pub parameters: Vec<(String, f64)>,
    /// The surface's prediction there.
    pub predicted: f64,
    /// The replicates' responses.
    pub responses: Vec<f64>,
    /// Their mean.
    pub mean: f64,
    /// Their sample standard deviation (`None` for one replicate).
    pub sd: Option<f64>,
    /// Half-width of the mean's 95 % confidence interval, Student t (`None` for one replicate).
    pub ci95: Option<f64>,
    /// |mean − target| / |target| (%).
    pub relative_error_pct: f64,
}

/// The calibration of one target.
#[derive(Debug, Clone, Serialize)]
pub struct TargetResult {
    /// The target.
    pub target: Target,
    /// The calibrated value of every chain factor (actual units): the closest round's.
    pub parameters: Vec<(String, f64)>,
    /// The Box–Behnken surface's prediction there.
    pub predicted: f64,
    /// The closest round's mean verified response.
    pub verified: f64,
    /// Half-width of its 95 % confidence interval (`None` for one replicate).
    pub verified_ci95: Option<f64>,
    /// |verified − target| / |target| (%).
    pub relative_error_pct: f64,
    /// Every verification round, first to last.
    pub rounds: Vec<VerifyRound>,
    /// Why refinement stopped before meeting the tolerance, if it did.
    pub note: Option<String>,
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
    /// Verification runs taken from the store instead of executed.
    pub verify_resumed: usize,
    /// The tolerance the verified means were held to ([`ChainOptions::tolerance_pct`], %).
    pub tolerance_pct: f64,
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
    /// Runs (or recalls) every row of `actual` as runs 0, 1, …; returns the responses and how many
    /// were recalled.
    fn run_all(&self, stage: &str, actual: &[Vec<f64>]) -> Result<(Vec<f64>, usize), ChainError> {
        let runs: Vec<(usize, Vec<f64>)> = actual.iter().cloned().enumerate().collect();
        self.run_numbered(stage, &runs)
    }

    /// Runs (or recalls) `(run number, inputs)` pairs; the run number keys the store and the seed.
    fn run_numbered(&self, stage: &str, runs: &[(usize, Vec<f64>)]) -> Result<(Vec<f64>, usize), ChainError> {
        let n = runs.len();
        let done = std::sync::atomic::AtomicUsize::new(0);
        let resumed = std::sync::atomic::AtomicUsize::new(0);
        (self.progress)(stage, 0, n);
        let out: Vec<Result<f64, ChainError>> = self.pool.install(|| {
            runs.par_iter()
                .map(|(run, x)| {
                    let run = *run;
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

/// The actual values of every chain factor at coded point `c` of the significant factors.
fn to_actual(c: &[f64], chosen: &[usize], narrowed: &[Factor], centre: &[f64]) -> Vec<f64> {
    let mut x = centre.to_vec();
    for (ci, &j) in chosen.iter().enumerate() {
        x[j] = narrowed[j].to_actual(c[ci]);
    }
    x
}

/// The fewest replicates whose 95 % confidence interval (Student t) has a half-width of at most
/// `half_width` when their SD is `sd`; `None` beyond 10 000.
fn replicates_for_half_width(sd: f64, half_width: f64) -> Option<usize> {
    (2..=10_000).find(|&n| {
        let n = n as f64;
        crate::doe::dist::t_quantile(0.975, n - 1.0) * sd / n.sqrt() <= half_width
    })
}

/// Whether the surface's value at a solved point, `predicted`, is the `aim` it was solved for
/// (to the optimiser's tolerance, relative to the target `t`): the aim is inside its reach.
fn reaches(predicted: f64, aim: f64, t: f64) -> bool {
    (predicted - aim).abs() <= 1e-4 * t.abs()
}

/// Whether the surface reached a round's aim inside the design region.
fn reached(r: &VerifyRound, t: f64) -> bool {
    reaches(r.predicted, r.aim, t)
}

/// The aim that should bring a target's runs to `target`: a straight line through every
/// replicate of its rounds against the surface's prediction at their point (least squares; the
/// aim itself where the surface reached it, so a re-aim does not move by the optimiser's
/// tolerance), solved for the target. With one round that is the bias shift (unit slope), with two the secant; with
/// more, every round counts by its replicates, so two close rounds whose means differ by less
/// than their scatter cannot tilt the line (the sized chain's 20 % target: rounds 2 and 3, of 20
/// and 80 packings and 0.9° apart, gave a secant of half the heaps' slope, and round 4's aim went
/// 2.6° too far). The line's slope is shrunk towards the surface's own (1) by how little the
/// rounds determine it ([`SLOPE_PRIOR_SD`]): the least-squares slope and the prior are weighed by
/// their precisions, the slope's being Σ nₖ(xₖ − x̄)² over the replicates' pooled variance
/// (`prior_sd` = 0: the fitted slope). Two
/// rounds whose aims lie close beside their scatter then give about the bias shift instead of a
/// secant of noise (the pooled chain's 16 % target: a round 0 of 20 packings and a round 1 of 121,
/// 1.7° apart in aim, gave a secant of 0.27, and round 2's heaps came out 10 % low); far-apart
/// or precise rounds keep their own slope. A slope that is still not positive says nothing about
/// the surface's, so the step falls back to the mean bias; otherwise it is kept within [1/4, 4].
fn corrected_aim(rounds: &[VerifyRound], target: f64, prior_sd: f64) -> f64 {
    let w = |r: &VerifyRound| r.responses.len().max(1) as f64;
    let x = |r: &VerifyRound| if reached(r, target) { r.aim } else { r.predicted };
    let sw: f64 = rounds.iter().map(w).sum();
    let p = rounds.iter().map(|r| w(r) * x(r)).sum::<f64>() / sw;
    let m = rounds.iter().map(|r| w(r) * r.mean).sum::<f64>() / sw;
    let sxx: f64 = rounds.iter().map(|r| w(r) * (x(r) - p).powi(2)).sum();
    let sxy: f64 = rounds.iter().map(|r| w(r) * (x(r) - p) * (r.mean - m)).sum();
    let fitted = sxy / sxx;
    let responses: Vec<&[f64]> = rounds.iter().map(|r| r.responses.as_slice()).collect();
    // Without scatter (or a second replicate anywhere) the fitted slope is taken as it is.
    let slope = match pooled_sd(&responses) {
        Some(sd) if sd > 0.0 && sxx > 0.0 && prior_sd > 0.0 => {
            let (data, prior) = (sxx / (sd * sd), prior_sd.powi(-2));
            (fitted * data + prior) / (data + prior)
        }
        _ => fitted,
    };
    p + (target - m) / usable_slope(slope)
}

/// A re-aim slope as the step uses it: one that is not positive (noise between close rounds)
/// says nothing about the surface's, so it is 1 (the mean bias); otherwise within [1/4, 4].
fn usable_slope(slope: f64) -> f64 {
    if slope.is_finite() && slope > 0.0 {
        slope.clamp(0.25, 4.0)
    } else {
        1.0
    }
}

/// Prior SD of the heaps' slope against the surface's prediction, whose own slope is 1, for the
/// re-aim's line ([`corrected_aim`]): on the sized DEM chain the heaps followed the aims at
/// 0.9–1.04 of it. Over two-round re-aims with the heap's scatter and true slopes of 0.6–1.3
/// it puts the next round within 2 % more often than the plain fit or the bias shift
/// (`two_rounds_close_in_aim_give_about_the_bias_shift_not_a_secant_of_noise`).
const SLOPE_PRIOR_SD: f64 = 0.25;

/// Two-sided level of the looks before a round's last (Haybittle–Peto): so strict that the
/// overall level stays about the last look's 5 % however many looks there are.
const INTERIM_ALPHA: f64 = 0.001;

/// Whether a look at a target's replicates before the last settles it: the interval at the
/// interim level ([`INTERIM_ALPHA`]) lies inside the tolerance band around the target, or the
/// mean misses the band and that interval excludes the target — what the full count would
/// conclude, at a fraction of the runs.
fn settled(y: &[f64], target: f64, tolerance_pct: f64) -> bool {
    let (mean, Some(sd), _) = replicate_stats(y) else {
        return false;
    };
    let n = y.len() as f64;
    if n < 3.0 {
        return false;
    }
    let h = crate::doe::dist::t_quantile(1.0 - 0.5 * INTERIM_ALPHA, n - 1.0) * sd / n.sqrt();
    // In per cent of the target, as the decision after the looks compares.
    let pct = |x: f64| 100.0 * x / target.abs();
    let (err, h) = (pct((mean - target).abs()), pct(h));
    err + h <= tolerance_pct || (err > tolerance_pct && err > h)
}

/// The SD pooled over samples (each sample's squared deviations over their degrees of freedom),
/// `None` without two replicates in any.
fn pooled_sd<S: AsRef<[f64]>>(samples: &[S]) -> Option<f64> {
    let (mut ss, mut dof) = (0.0, 0usize);
    for y in samples.iter().map(AsRef::as_ref).filter(|y| y.len() >= 2) {
        let mean = y.iter().sum::<f64>() / y.len() as f64;
        ss += y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>();
        dof += y.len() - 1;
    }
    (dof > 0).then(|| (ss / dof as f64).sqrt())
}

/// Mean, sample SD and 95 % CI half-width of replicates.
fn replicate_stats(y: &[f64]) -> (f64, Option<f64>, Option<f64>) {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    if y.len() < 2 {
        return (mean, None, None);
    }
    let sd = (y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let t = crate::doe::dist::t_quantile(0.975, n - 1.0);
    (mean, Some(sd), Some(t * sd / n.sqrt()))
}

/// The mean relative miss of round 0's reachable targets when it differs from zero (two-sided
/// Student t at 95 % over the targets; at least three).
struct PooledBias {
    k: usize,
    mean: f64,
    t: f64,
    limit: f64,
}

fn pooled_bias(misses: &[f64]) -> Option<PooledBias> {
    let k = misses.len();
    if k < 3 {
        return None;
    }
    let n = k as f64;
    let mean = misses.iter().sum::<f64>() / n;
    let sd = (misses.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    // Identical misses (no spread) are the plainest bias of all: t is infinite.
    let t = if sd > 0.0 {
        mean / (sd / n.sqrt())
    } else if mean != 0.0 {
        mean.signum() * f64::INFINITY
    } else {
        0.0
    };
    let limit = crate::doe::dist::t_quantile(0.975, n - 1.0);
    (!t.is_nan() && t.abs() > limit && mean.is_finite() && mean > -1.0).then_some(PooledBias { k, mean, t, limit })
}

/// What a pooled look at round 0 found.
struct PooledLook {
    k: usize,
    mean_pct: f64,
    t: f64,
    limit: f64,
}

/// The pooled look: every replicate's relative miss `(y − target) / target` over the reachable
/// targets (at least three with two replicates), their grand mean against its standard error
/// from the SD pooled within targets, Student t at the interim level ([`INTERIM_ALPHA`]) on the
/// within-target degrees of freedom. Under "no bias at any target" each miss has mean zero, so
/// the test holds whatever the targets' own biases would be. Only a mean miss beyond the
/// tolerance counts: a significant but small common bias is for the round's end to judge.
fn pooled_look(samples: &[(&[f64], f64)], tolerance_pct: f64) -> Option<PooledLook> {
    let rel: Vec<Vec<f64>> = samples
        .iter()
        .filter(|(y, _)| y.len() >= 2)
        .map(|(y, t)| y.iter().map(|v| (v - t) / t.abs()).collect())
        .collect();
    let k = rel.len();
    let n: usize = rel.iter().map(Vec::len).sum();
    if k < 3 || n <= k {
        return None;
    }
    let mean = rel.iter().flatten().sum::<f64>() / n as f64;
    let sd = pooled_sd(&rel)?;
    let t = if sd > 0.0 {
        mean / (sd / (n as f64).sqrt())
    } else {
        return None;
    };
    let limit = crate::doe::dist::t_quantile(1.0 - 0.5 * INTERIM_ALPHA, (n - k) as f64);
    (t.abs() > limit && 100.0 * mean.abs() > tolerance_pct).then_some(PooledLook {
        k,
        mean_pct: 100.0 * mean,
        t,
        limit,
    })
}

/// Step 5: each target's optimum verified by `verify_replicates` runs; targets missing the
/// tolerance re-aimed and verified afresh, up to `refine_rounds` times. Round `r`'s runs are stage
/// `verify` (r = 0) or `verify-r`, run `rep × targets + target`, so one replicate per target keeps
/// the run numbers of a single verification.
#[allow(clippy::too_many_arguments)]
fn verify_and_refine(
    ctx: &Ctx<'_>,
    surface: &Fit,
    targets: &[Target],
    chosen: &[usize],
    narrowed: &[Factor],
    centre: &[f64],
    options: &ChainOptions,
) -> Result<(Vec<TargetResult>, usize), ChainError> {
    let reps = options.verify_replicates.max(1);
    let mut resumed = 0;
    let n = targets.len();
    // (coded point, aim) per target for the next round; `None` once a target is done.
    let mut next: Vec<Option<(Vec<f64>, f64)>> = solve_path(surface, targets)?
        .into_iter()
        .zip(targets)
        .map(|(c, t)| Some((c, t.value)))
        .collect();
    let mut rounds: Vec<Vec<VerifyRound>> = vec![Vec::new(); n];
    let mut notes: Vec<Option<String>> = vec![None; n];
    for round in 0..=options.refine_rounds {
        let stage = if round == 0 {
            "verify".to_string()
        } else {
            format!("verify-{round}")
        };
        let points: Vec<(usize, Vec<f64>, f64)> = (0..n)
            .filter_map(|i| next[i].take().map(|(c, aim)| (i, c, aim)))
            .collect();
        if points.is_empty() {
            break;
        }
        let xs: Vec<Vec<f64>> = points
            .iter()
            .map(|(_, c, _)| to_actual(c, chosen, narrowed, centre))
            .collect();
        let m = xs.len();
        // Replicates in batches of `verify_batch` (all at once without): after each batch but the
        // last, a target the replicates already settle (`settled`) gets no more.
        let batch = match options.verify_batch {
            0 => reps,
            b => b.min(reps),
        };
        let mut replicates: Vec<Vec<f64>> = vec![Vec::new(); m];
        let mut open = vec![true; m];
        // Each point's count: `reps`, or (verify_to_band) sized after the first batch.
        let mut cap = vec![reps; m];
        let mut start = 0;
        // Round 0's reachable points (the surface predicts their target) and, once a pooled look
        // stopped the round, what it found.
        let reachable: Vec<bool> = if round == 0 && options.pooled_look {
            points
                .iter()
                .map(|(i, c, _)| {
                    let t = targets[*i].value;
                    surface.predict(c).is_ok_and(|p| reaches(p.value, t, t))
                })
                .collect()
        } else {
            Vec::new()
        };
        let mut pool_stop: Option<PooledLook> = None;
        let mut stopped_by_pool = vec![false; m];
        while start < reps && open.contains(&true) {
            let end = (start + batch).min(reps);
            let live: Vec<(usize, usize)> = (start..end)
                .flat_map(|r| (0..m).map(move |p| (r, p)))
                .filter(|&(r, p)| open[p] && r < cap[p])
                .collect();
            let runs: Vec<(usize, Vec<f64>)> = live
                .iter()
                .map(|&(r, p)| (r * n + points[p].0, xs[p].clone()))
                .collect();
            let (y, recalled) = ctx.run_numbered(&stage, &runs)?;
            resumed += recalled;
            for (&(_, p), &v) in live.iter().zip(&y) {
                replicates[p].push(v);
            }
            if start == 0 && options.verify_to_band {
                if let Some(sd) = pooled_sd(&replicates) {
                    for (p, c) in cap.iter_mut().enumerate() {
                        let band = 0.01 * options.tolerance_pct * targets[points[p].0].value.abs();
                        *c = replicates_for_half_width(sd, band).unwrap_or(reps).clamp(end, reps);
                    }
                }
            }
            for p in 0..m {
                open[p] = open[p]
                    && replicates[p].len() < cap[p]
                    && !settled(&replicates[p], targets[points[p].0].value, options.tolerance_pct);
            }
            if round == 0 && options.pooled_look && pool_stop.is_none() && end < reps && open.contains(&true) {
                let samples: Vec<(&[f64], f64)> = (0..m)
                    .filter(|&p| reachable[p])
                    .map(|p| (replicates[p].as_slice(), targets[points[p].0].value))
                    .collect();
                if let Some(look) = pooled_look(&samples, options.tolerance_pct) {
                    // The points off by more than the tolerance stop; one inside the band goes on
                    // to settle (20 packings inside the band are not yet a verification).
                    for p in 0..m {
                        let t = targets[points[p].0].value;
                        let (mean, _, _) = replicate_stats(&replicates[p]);
                        if open[p] && 100.0 * (mean - t).abs() > options.tolerance_pct * t.abs() {
                            open[p] = false;
                            stopped_by_pool[p] = true;
                        }
                    }
                    pool_stop = Some(look);
                }
            }
            start = end;
        }
        // Round 0's reachable targets: signed relative misses (pooled below) and the misses left
        // as scatter, with their points.
        let mut pooled: Vec<f64> = Vec::new();
        let mut scatter: Vec<(usize, Vec<f64>)> = Vec::new();
        for (p, ((i, c, aim), x)) in points.into_iter().zip(xs).enumerate() {
            let responses = std::mem::take(&mut replicates[p]);
            let reps = responses.len();
            let (mean, sd, ci95) = replicate_stats(&responses);
            let t = targets[i].value;
            let err = 100.0 * (mean - t).abs() / t.abs();
            rounds[i].push(VerifyRound {
                aim,
                parameters: ctx.names.iter().cloned().zip(x).collect(),
                predicted: surface.predict(&c)?.value,
                responses,
                mean,
                sd,
                ci95,
                relative_error_pct: err,
            });
            // The surface's closest point to the aim inside the design region does not reach it;
            // re-aiming would bring the same point back. At round 0 the aim is the target: it lies
            // outside what the narrowed ranges give.
            let predicted = rounds[i].last().map_or(aim, |r| r.predicted);
            let out_of_reach = rounds[i].last().is_some_and(|r| !reached(r, t));
            let corrected = corrected_aim(&rounds[i], t, options.slope_prior_sd);
            // An aim beyond what the surface reaches stands at the region's edge: any correction
            // out beyond it would return the same point, but one back towards the reachable side
            // (the edge's runs overshot the target) is followed.
            let stuck = out_of_reach && (corrected - predicted).signum() == (aim - predicted).signum();
            // A round stopped early on a miss overstates it: it is re-aimed on its own, not pooled.
            // One stopped by the pooled look stopped with all the others, not for its own mean.
            let early_miss = reps < cap[p] && err > options.tolerance_pct && !stopped_by_pool[p];
            if round == 0 && !out_of_reach && !early_miss {
                pooled.push((mean - t) / t);
            }
            if let Some(look) = pool_stop.as_ref().filter(|_| stopped_by_pool[p]) {
                notes[i] = Some(format!(
                    "round 0 stopped after {reps} replicates: the {} reachable targets' misses pooled, {:+.2} % \
                     (t = {:.2} > {:.2} at the interim level), showed a common bias",
                    look.k, look.mean_pct, look.t, look.limit
                ));
            }
            if err <= options.tolerance_pct {
                continue;
            }
            let reach_note = || {
                let pinned: Vec<String> = c
                    .iter()
                    .zip(chosen)
                    .filter(|(v, _)| v.abs() >= 1.0 - 1e-6)
                    .map(|(v, &j)| {
                        let (side, value) = if *v < 0.0 {
                            ("low", narrowed[j].low)
                        } else {
                            ("high", narrowed[j].high)
                        };
                        format!("{} at its narrowed {side} bound {value:.4}", narrowed[j].name)
                    })
                    .collect();
                let pinned = if pinned.is_empty() {
                    String::new()
                } else {
                    format!(", with {}", pinned.join(", "))
                };
                let what = if round == 0 {
                    "the target is outside the narrowed ranges; widen them (chain.narrow_margin, or the plan's factor ranges)"
                } else {
                    "re-aiming further would return the same point"
                };
                format!(
                    "round {round} missed by {err:.2} %; the surface cannot reach the aim {aim:.4} inside the \
                     design region (its closest point predicts {predicted:.4}{pinned}): {what}"
                )
            };
            if stuck && round == 0 {
                notes[i] = Some(reach_note());
                continue;
            }
            // A miss inside the replicates' confidence interval is not evidence of a biased
            // surface: re-aiming would chase the packing scatter. Say how many runs would resolve it.
            if let (Some(h), Some(sd)) = (ci95, sd) {
                if (mean - t).abs() <= h {
                    let tol = options.tolerance_pct;
                    let need = replicates_for_half_width(sd, 0.01 * tol * t.abs())
                        .map_or_else(|| "more than 10 000".to_string(), |n| n.to_string());
                    notes[i] = Some(format!(
                        "round {round} missed by {err:.2} %, inside the 95 % confidence interval (±{h:.3}) of its \
                         {reps} replicates (SD {sd:.3}): not distinguishable from the test's scatter; a 95 % \
                         interval within {tol} % of the target needs {need} replicates"
                    ));
                    if round == 0 {
                        scatter.push((i, c));
                    }
                    continue;
                }
            }
            if stuck {
                notes[i] = Some(reach_note());
                continue;
            }
            if round == options.refine_rounds {
                notes[i] = Some(format!(
                    "{} refinement rounds used; the last still missed by {err:.2} %",
                    options.refine_rounds
                ));
                continue;
            }
            let aim = corrected;
            match solve(surface, aim, &c) {
                Ok(c2) => next[i] = Some((c2, aim)),
                Err(e) => {
                    notes[i] = Some(format!(
                        "round {round} missed by {err:.2} %; no point of the surface reaches the corrected aim \
                         {aim:.4} inside the design region ({e})"
                    ))
                }
            }
        }
        if let Some(bias) = pooled_bias(&pooled).filter(|_| round < options.refine_rounds) {
            // Each of these misses was beyond the tolerance but inside its own scatter; together
            // with the other targets' they lean one way: the surface is biased along the targets'
            // path (or its runs' packings differ from fresh ones), so these targets are re-aimed by
            // the common relative bias. Targets within the tolerance stay; those re-aimed on their
            // own evidence keep their own correction.
            let why = format!(
                "round 0's {} reachable targets missed by {:+.2} % on average (t = {:.2} > {:.2}): a \
                 common bias, each target inside its own scatter",
                bias.k,
                100.0 * bias.mean,
                bias.t,
                bias.limit
            );
            for (i, c) in scatter {
                let aim = targets[i].value / (1.0 + bias.mean);
                match solve(surface, aim, &c) {
                    Ok(c2) => {
                        next[i] = Some((c2, aim));
                        notes[i] = Some(format!("{why}; re-aimed at {aim:.4}"));
                    }
                    Err(e) => {
                        notes[i] = Some(format!(
                            "{why}; no point of the surface reaches the corrected aim {aim:.4} inside the design \
                             region ({e})"
                        ))
                    }
                }
            }
        }
    }
    let results = targets
        .iter()
        .zip(rounds)
        .zip(notes)
        .map(|((t, rounds), note)| {
            // Round 0 verifies every target, so a closest round exists; `min_by` keeps the first
            // of equals, so the rounds are searched from the last.
            let best = rounds
                .iter()
                .rev()
                .min_by(|a, b| a.relative_error_pct.total_cmp(&b.relative_error_pct))
                .cloned()
                .ok_or_else(|| ChainError::Invalid {
                    field: "targets".into(),
                    message: format!("{} was never verified", t.name),
                })?;
            let last = rounds.len() - 1;
            let note = match rounds
                .iter()
                .rposition(|r| r.relative_error_pct == best.relative_error_pct)
            {
                Some(k) if k != last => Some(format!(
                    "{}; round {k} was the closest ({:.2} %) and is the result",
                    note.unwrap_or_else(|| format!("round {last} missed by {:.2} %", rounds[last].relative_error_pct)),
                    best.relative_error_pct
                )),
                _ => note,
            };
            Ok(TargetResult {
                target: t.clone(),
                parameters: best.parameters,
                predicted: best.predicted,
                verified: best.mean,
                verified_ci95: best.ci95,
                relative_error_pct: best.relative_error_pct,
                rounds,
                note,
            })
        })
        .collect::<Result<Vec<_>, ChainError>>()?;
    Ok((results, resumed))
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
    if let Some(t) = targets.iter().find(|t| !t.value.is_finite() || t.value == 0.0) {
        return Err(ChainError::Invalid {
            field: format!("target {}", t.name),
            message: format!(
                "value {} must be finite and non-zero (errors are relative to it)",
                t.value
            ),
        });
    }
    if options.verify_replicates == 0 {
        return Err(ChainError::Invalid {
            field: "chain.verify_replicates".into(),
            message: "must be at least 1".into(),
        });
    }
    if !options.tolerance_pct.is_finite() || options.tolerance_pct <= 0.0 {
        return Err(ChainError::Invalid {
            field: "chain.tolerance_pct".into(),
            message: format!("{} must be finite and > 0", options.tolerance_pct),
        });
    }
    if !options.slope_prior_sd.is_finite() || options.slope_prior_sd < 0.0 {
        return Err(ChainError::Invalid {
            field: "chain.slope_prior_sd".into(),
            message: format!("{} must be finite and ≥ 0", options.slope_prior_sd),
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
            generators: options.ccd_generators.clone(),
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
    // Replicate-major, so the first pass keeps the run numbers of an unreplicated design.
    let bb_runs: Vec<Vec<f64>> = (0..options.bbd_replicates.max(1))
        .flat_map(|_| bb.runs.iter().cloned())
        .collect();
    let bbd = ctx.stage(
        "bbd",
        bb_runs,
        &chosen,
        &narrowed,
        &narrowed_centre,
        Model::quadratic(chosen.len()),
    )?;

    // 5. Optimise to each target, verify by independent runs, re-aim where the mean misses.
    let (targets, verify_resumed) =
        verify_and_refine(&ctx, &bbd.fit, targets, &chosen, &narrowed, &narrowed_centre, options)?;
    Ok(ChainResult {
        significant: chosen.iter().map(|&j| factors[j].name.clone()).collect(),
        ccd,
        narrowed,
        screening,
        pareto,
        bbd,
        targets,
        verify_resumed,
        tolerance_pct: options.tolerance_pct,
    })
}

#[cfg(test)]
mod tests {
    use super::{corrected_aim, usable_slope, VerifyRound, SLOPE_PRIOR_SD};
    use crate::generate::Rng;

    /// A round at `predicted` whose `n` replicates average `mean`.
    fn round(predicted: f64, mean: f64, n: usize) -> VerifyRound {
        scattered(predicted, mean, n, 0.0)
    }

    /// The same with replicates of sample SD `sd` about their mean (`n` even: half either side).
    fn scattered(predicted: f64, mean: f64, n: usize, sd: f64) -> VerifyRound {
        let d = sd * ((n as f64 - 1.0) / n as f64).sqrt();
        VerifyRound {
            aim: predicted,
            parameters: Vec::new(),
            predicted,
            responses: (0..n).map(|k| if k % 2 == 0 { mean + d } else { mean - d }).collect(),
            mean,
            sd: None,
            ci95: None,
            relative_error_pct: 0.0,
        }
    }

    #[test]
    fn rounds_on_a_line_give_its_root_and_one_round_the_bias_shift() {
        // Fresh packings at 0.9 of the surface's slope: the root of 0.9 p + c = 28.
        let (b, c) = (0.9, 4.0);
        let root = (28.0 - c) / b;
        let ps = [29.0, 26.5, 24.0, 25.2, 27.7];
        for k in 2..=ps.len() {
            let rounds: Vec<VerifyRound> = ps[..k]
                .iter()
                .zip([20, 60, 20, 80, 80])
                .map(|(&p, n)| round(p, b * p + c, n))
                .collect();
            assert!(
                (corrected_aim(&rounds, 28.0, SLOPE_PRIOR_SD) - root).abs() < 1e-9,
                "{k} rounds"
            );
        }
        // One round: shifted by its miss. A falling line says nothing: the mean bias.
        assert!((corrected_aim(&[round(28.0, 29.5, 40)], 28.0, SLOPE_PRIOR_SD) - 26.5).abs() < 1e-12);
        let falling = [round(28.0, 29.0, 40), round(27.0, 29.4, 40)];
        assert!((corrected_aim(&falling, 28.0, SLOPE_PRIOR_SD) - (27.5 + 28.0 - 29.2)).abs() < 1e-12);
    }

    #[test]
    fn the_next_aim_from_every_round_lands_in_the_band_where_the_last_two_alone_often_do_not() {
        // The sized DEM chain's 20 % target: rounds at these predictions with these packings, the
        // heap's scatter (SD 3.3°), fresh packings following at 0.9 of the surface's slope. The
        // next round's expected response must fall within the 2 % band around the target far
        // more often from the line through every round than from the secant of the last two
        // (the rule before it; same clamp and fallback).
        let (t, b, root) = (28.684, 0.9, 25.7);
        let c = t - b * root;
        let layout = [(28.684, 20), (26.149, 60), (23.178, 20), (24.960, 80)];
        let band = 0.02 * t;
        let mut rng = Rng::new(7);
        let draws = 4000;
        let (mut all, mut two) = (0, 0);
        for _ in 0..draws {
            let rounds: Vec<VerifyRound> = layout
                .iter()
                .map(|&(p, n)| scattered(p, c + b * p + 3.3 / (n as f64).sqrt() * rng.normal(), n, 3.3))
                .collect();
            let lands = |aim: f64| (b * aim + c - t).abs() <= band;
            all += usize::from(lands(corrected_aim(&rounds, t, SLOPE_PRIOR_SD)));
            let [.., x, y] = rounds.as_slice() else { unreachable!() };
            let s = usable_slope((y.mean - x.mean) / (y.predicted - x.predicted));
            two += usize::from(lands(y.predicted + (t - y.mean) / s));
        }
        let (all, two) = (all as f64 / draws as f64, two as f64 / draws as f64);
        eprintln!("next aim within the band: every round {all:.3}, the last two {two:.3}");
        assert!(all > 0.9 && two < 0.8, "every round {all}, last two {two}");
    }

    #[test]
    fn two_rounds_close_in_aim_give_about_the_bias_shift_not_a_secant_of_noise() {
        // The pooled chain's 16 % target: round 0 stopped by the pooled look after 20 packings,
        // round 1 of 110 re-aimed by round 0's miss, the heap's scatter (SD 3.8°). For heaps
        // following the surface at 0.6–1.3 of its slope, 1.5° or 3° above it, the next aim from
        // the slope shrunk towards the surface's must land within 2 % of the target more often
        // than from the plain least-squares line (with two rounds their secant), and never much
        // less often than the bias shift alone.
        let (t, sd) = (31.853, 3.8);
        let band = 0.02 * t;
        let mut rng = Rng::new(11);
        let draws = 4000;
        for (b, bias) in [(0.6, 3.0), (0.9, 1.5), (0.9, 3.0), (1.0, 3.0), (1.3, 1.5)] {
            let c = t + bias - b * t;
            let (mut shrunk, mut plain, mut shift) = (0, 0, 0);
            for _ in 0..draws {
                let m0 = c + b * t + sd / 20f64.sqrt() * rng.normal();
                let a1 = t - (m0 - t);
                let m1 = c + b * a1 + sd / 110f64.sqrt() * rng.normal();
                let rounds = [scattered(t, m0, 20, sd), scattered(a1, m1, 110, sd)];
                let lands = |aim: f64| usize::from((b * aim + c - t).abs() <= band);
                shrunk += lands(corrected_aim(&rounds, t, SLOPE_PRIOR_SD));
                // The plain fit, as the option's 0 gives it.
                let fitted = corrected_aim(&rounds, t, 0.0);
                let secant = usable_slope((m1 - m0) / (a1 - t));
                let (p, m) = ((20.0 * t + 110.0 * a1) / 130.0, (20.0 * m0 + 110.0 * m1) / 130.0);
                assert!((fitted - (p + (t - m) / secant)).abs() < 1e-9, "0 is the plain secant");
                plain += lands(fitted);
                shift += lands(p + t - m);
            }
            let f = |k: usize| k as f64 / draws as f64;
            let (shrunk, plain, shift) = (f(shrunk), f(plain), f(shift));
            eprintln!(
                "slope {b}, bias {bias}°: within 2 %: shrunk {shrunk:.3}, plain {plain:.3}, bias shift {shift:.3}"
            );
            assert!(
                shrunk > plain + 0.05,
                "slope {b}, bias {bias}: shrunk {shrunk}, plain {plain}"
            );
            assert!(
                shrunk > shift - 0.05,
                "slope {b}, bias {bias}: shrunk {shrunk}, shift {shift}"
            );
        }
    }
}
