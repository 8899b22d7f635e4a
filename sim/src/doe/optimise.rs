//! Factor settings within bounds that hit a target response, or that maximise the Derringer–Suich
//! desirability of several responses, as Design-Expert's numerical optimisation.
//!
//! The search is Nelder–Mead (Lagarias et al. coefficients 1, 2, ½, ½) in the variables u with
//! x = centre + half-width · sin u, which maps the whole real line onto the box, so every point the
//! simplex visits is feasible and the bounds themselves are reachable. It runs from several
//! deterministic starts (typically the design points and the centre, [`default_starts`]), restarts
//! each converged simplex once to escape stagnation, and returns all distinct solutions, best first.
//!
//! Desirability has flat zero regions where the simplex would have nothing to follow; there the
//! objective is 1 + Σ (normalised distance of each response to its acceptable range)², continuous with
//! 1 − D where D > 0, so searches starting outside the acceptable region walk into it.

use super::fit::Fit;
use super::{check_runs, invalid, Result};
use serde::Serialize;

/// A response surface to optimise over coded factors.
pub trait Surface {
    /// Number of factors.
    fn factors(&self) -> usize;
    /// The predicted response at a coded point with `factors()` coordinates.
    fn value(&self, coded: &[f64]) -> f64;
}

impl Surface for Fit {
    fn factors(&self) -> usize {
        self.model.factors
    }
    fn value(&self, coded: &[f64]) -> f64 {
        self.value_at(coded)
    }
}

/// A closure as a [`Surface`].
pub struct FnSurface<F: Fn(&[f64]) -> f64> {
    k: usize,
    f: F,
}

impl<F: Fn(&[f64]) -> f64> FnSurface<F> {
    /// The surface `f` of `k` factors.
    pub fn new(k: usize, f: F) -> Self {
        FnSurface { k, f }
    }
}

impl<F: Fn(&[f64]) -> f64> Surface for FnSurface<F> {
    fn factors(&self) -> usize {
        self.k
    }
    fn value(&self, coded: &[f64]) -> f64 {
        (self.f)(coded)
    }
}

/// Bounds of the search in coded units.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Bounds {
    /// Lower bound per factor.
    pub lower: Vec<f64>,
    /// Upper bound per factor (≥ lower; equal fixes the factor).
    pub upper: Vec<f64>,
}

impl Bounds {
    /// Bounds with `lower[i] ≤ upper[i]`, all finite.
    pub fn new(lower: Vec<f64>, upper: Vec<f64>) -> Result<Bounds> {
        if lower.len() != upper.len() || lower.is_empty() {
            return Err(invalid(
                "bounds",
                format!(
                    "{} lower and {} upper bounds: expected one pair per factor",
                    lower.len(),
                    upper.len()
                ),
            ));
        }
        for (i, (l, u)) in lower.iter().zip(&upper).enumerate() {
            if !(l.is_finite() && u.is_finite() && l <= u) {
                return Err(invalid(
                    format!("bounds[{i}]"),
                    format!("[{l}, {u}]: expected finite lower ≤ upper"),
                ));
            }
        }
        Ok(Bounds { lower, upper })
    }

    /// The coded cube [−1, 1]^k (the factorial region).
    pub fn cube(k: usize) -> Bounds {
        Bounds {
            lower: vec![-1.0; k],
            upper: vec![1.0; k],
        }
    }

    /// Number of factors.
    pub fn len(&self) -> usize {
        self.lower.len()
    }

    /// Whether there are no factors.
    pub fn is_empty(&self) -> bool {
        self.lower.is_empty()
    }

    /// The centre of the box.
    pub fn centre(&self) -> Vec<f64> {
        self.lower.iter().zip(&self.upper).map(|(l, u)| 0.5 * (l + u)).collect()
    }

    fn clamp(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(v, (l, u))| v.clamp(*l, *u))
            .collect()
    }

    fn u_to_box(&self, u: &[f64]) -> Vec<f64> {
        u.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(v, (l, h))| 0.5 * (l + h) + 0.5 * (h - l) * v.sin())
            .collect()
    }

    fn box_to_u(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(v, (l, h))| {
                let w = 0.5 * (h - l);
                if w > 0.0 {
                    ((v - 0.5 * (l + h)) / w).clamp(-1.0, 1.0).asin()
                } else {
                    0.0
                }
            })
            .collect()
    }
}

/// The goal of one response in a desirability search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Goal {
    /// Hit `target`; desirability 0 outside [low, high].
    Target {
        /// Lowest acceptable value.
        low: f64,
        /// The target.
        target: f64,
        /// Highest acceptable value.
        high: f64,
    },
    /// As large as possible: 0 at or below `low`, 1 at or above `high`.
    Maximise {
        /// Value of desirability 0.
        low: f64,
        /// Value of desirability 1.
        high: f64,
    },
    /// As small as possible: 1 at or below `low`, 0 at or above `high`.
    Minimise {
        /// Value of desirability 1.
        low: f64,
        /// Value of desirability 0.
        high: f64,
    },
}

/// A Derringer–Suich desirability function of one response.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Desirability {
    /// The goal.
    pub goal: Goal,
    /// Shape exponent below the target (or of a maximise/minimise ramp); 1 is linear.
    pub weight_low: f64,
    /// Shape exponent above the target.
    pub weight_high: f64,
    /// Importance rᵢ in the overall D = (Π dᵢ^rᵢ)^(1/Σ rᵢ) (Design-Expert: 1 to 5, default 3; any
    /// positive value here).
    pub importance: f64,
}

impl Desirability {
    /// A desirability with linear shapes and unit importance; checks the goal's ordering.
    pub fn new(goal: Goal) -> Result<Desirability> {
        let ok = match goal {
            Goal::Target { low, target, high } => low < target && target < high,
            Goal::Maximise { low, high } | Goal::Minimise { low, high } => low < high,
        };
        let finite = match goal {
            Goal::Target { low, target, high } => [low, target, high].iter().all(|v| v.is_finite()),
            Goal::Maximise { low, high } | Goal::Minimise { low, high } => low.is_finite() && high.is_finite(),
        };
        if !(ok && finite) {
            return Err(invalid(
                "goal",
                format!("{goal:?}: expected finite low < (target <) high"),
            ));
        }
        Ok(Desirability {
            goal,
            weight_low: 1.0,
            weight_high: 1.0,
            importance: 1.0,
        })
    }

    /// With shape exponents (both > 0).
    pub fn with_weights(mut self, low: f64, high: f64) -> Result<Desirability> {
        if !(low > 0.0 && high > 0.0 && low.is_finite() && high.is_finite()) {
            return Err(invalid(
                "weights",
                format!("({low}, {high}): expected positive finite exponents"),
            ));
        }
        self.weight_low = low;
        self.weight_high = high;
        Ok(self)
    }

    /// With an importance (> 0).
    pub fn with_importance(mut self, importance: f64) -> Result<Desirability> {
        if !(importance > 0.0 && importance.is_finite()) {
            return Err(invalid(
                "importance",
                format!("{importance}: expected a positive finite value"),
            ));
        }
        self.importance = importance;
        Ok(self)
    }

    /// The desirability dᵢ(y) in [0, 1].
    pub fn value(&self, y: f64) -> f64 {
        if !y.is_finite() {
            return 0.0;
        }
        match self.goal {
            Goal::Target { low, target, high } => {
                if y < low || y > high {
                    0.0
                } else if y <= target {
                    ((y - low) / (target - low)).powf(self.weight_low)
                } else {
                    ((high - y) / (high - target)).powf(self.weight_high)
                }
            }
            Goal::Maximise { low, high } => ((y - low) / (high - low)).clamp(0.0, 1.0).powf(self.weight_low),
            Goal::Minimise { low, high } => ((high - y) / (high - low)).clamp(0.0, 1.0).powf(self.weight_low),
        }
    }

    /// How far y lies outside the range of positive desirability, in units of the goal's ramp.
    fn shortfall(&self, y: f64) -> f64 {
        if !y.is_finite() {
            return 1e6;
        }
        match self.goal {
            Goal::Target { low, target, high } => {
                if y < low {
                    (low - y) / (target - low)
                } else if y > high {
                    (y - high) / (high - target)
                } else {
                    0.0
                }
            }
            Goal::Maximise { low, high } => ((low - y) / (high - low)).max(0.0),
            Goal::Minimise { low, high } => ((y - high) / (high - low)).max(0.0),
        }
    }
}

/// Options of the searches.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimiseOptions {
    /// Coded start points (clamped into the bounds). Empty: the centre of the bounds and the points
    /// half-way to each face (2k + 1 starts).
    pub starts: Vec<Vec<f64>>,
    /// Most objective evaluations per simplex run.
    pub max_evaluations: usize,
    /// Two solutions closer than this fraction of the bounds' width in every factor are one.
    pub distinct_tolerance: f64,
}

impl Default for OptimiseOptions {
    fn default() -> Self {
        OptimiseOptions {
            starts: Vec::new(),
            max_evaluations: 4000,
            distinct_tolerance: 1e-3,
        }
    }
}

/// One solution of a search.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Solution {
    /// The coded factor values.
    pub coded: Vec<f64>,
    /// The predicted response(s) there.
    pub responses: Vec<f64>,
    /// The minimised objective: (ŷ − target)² for [`hit_target`], 1 − D (or 1 + shortfall² where
    /// D = 0) for [`maximise_desirability`].
    pub objective: f64,
    /// The overall desirability D (desirability searches only).
    pub desirability: Option<f64>,
}

/// The design points (distinct, clamped into `bounds`) and the centre of the bounds: Design-Expert's
/// kind of deterministic starts.
pub fn default_starts(runs: &[Vec<f64>], bounds: &Bounds) -> Result<Vec<Vec<f64>>> {
    check_runs(runs, bounds.len(), "runs")?;
    let mut out: Vec<Vec<f64>> = vec![bounds.centre()];
    for r in runs {
        let c = bounds.clamp(r);
        if !out.contains(&c) {
            out.push(c);
        }
    }
    Ok(out)
}

/// Finds factor values within `bounds` whose predicted response is `target`: minimises (ŷ − target)²
/// from every start; returns the distinct solutions, best first (on a response surface the solutions
/// usually form a contour, of which each start finds a point).
pub fn hit_target(
    surface: &dyn Surface,
    target: f64,
    bounds: &Bounds,
    options: &OptimiseOptions,
) -> Result<Vec<Solution>> {
    if !target.is_finite() {
        return Err(invalid("target", format!("{target} is not finite")));
    }
    check_dims(surface.factors(), bounds)?;
    let objective = |x: &[f64]| {
        let y = surface.value(x);
        let e = (y - target).powi(2);
        (if e.is_finite() { e } else { f64::MAX }, vec![y], None)
    };
    search(&objective, bounds, options)
}

/// Maximises the overall Derringer–Suich desirability D = (Π dᵢ^rᵢ)^(1/Σ rᵢ) of one or more responses
/// within `bounds`; returns the distinct solutions, best first.
pub fn maximise_desirability(
    responses: &[(&dyn Surface, Desirability)],
    bounds: &Bounds,
    options: &OptimiseOptions,
) -> Result<Vec<Solution>> {
    if responses.is_empty() {
        return Err(invalid("responses", "no response to optimise"));
    }
    for (s, _) in responses {
        check_dims(s.factors(), bounds)?;
    }
    let total_importance: f64 = responses.iter().map(|(_, d)| d.importance).sum();
    let objective = |x: &[f64]| {
        let ys: Vec<f64> = responses.iter().map(|(s, _)| s.value(x)).collect();
        let mut log_d = 0.0;
        let mut shortfall = 0.0;
        let mut zero = false;
        for ((_, d), &y) in responses.iter().zip(&ys) {
            let di = d.value(y);
            if di > 0.0 {
                log_d += d.importance * di.ln();
            } else {
                zero = true;
                shortfall += d.shortfall(y).powi(2);
            }
        }
        let big_d = if zero { 0.0 } else { (log_d / total_importance).exp() };
        let obj = if zero { 1.0 + shortfall } else { 1.0 - big_d };
        (if obj.is_finite() { obj } else { f64::MAX }, ys, Some(big_d))
    };
    search(&objective, bounds, options)
}

fn check_dims(k: usize, bounds: &Bounds) -> Result<()> {
    if k != bounds.len() || k == 0 {
        return Err(invalid(
            "bounds",
            format!("{} factors bounded for a surface of {k} factors", bounds.len()),
        ));
    }
    Ok(())
}

type Objective<'a> = dyn Fn(&[f64]) -> (f64, Vec<f64>, Option<f64>) + 'a;

fn search(objective: &Objective<'_>, bounds: &Bounds, options: &OptimiseOptions) -> Result<Vec<Solution>> {
    let k = bounds.len();
    if options.max_evaluations < k + 2 {
        return Err(invalid(
            "max_evaluations",
            format!("{}: too few for a simplex", options.max_evaluations),
        ));
    }
    if options.distinct_tolerance.is_nan() || options.distinct_tolerance < 0.0 {
        return Err(invalid("distinct_tolerance", format!("{}", options.distinct_tolerance)));
    }
    let starts: Vec<Vec<f64>> = if options.starts.is_empty() {
        let c = bounds.centre();
        let mut s = vec![c.clone()];
        for i in 0..k {
            for side in [&bounds.lower, &bounds.upper] {
                let mut p = c.clone();
                p[i] = 0.5 * (c[i] + side[i]);
                s.push(p);
            }
        }
        s
    } else {
        check_runs(&options.starts, k, "starts")?;
        options.starts.iter().map(|s| bounds.clamp(s)).collect()
    };
    let f_u = |u: &[f64]| objective(&bounds.u_to_box(u)).0;
    let mut found: Vec<(f64, Vec<f64>)> = Vec::new();
    for s in &starts {
        let mut u = bounds.box_to_u(s);
        let mut best = f64::INFINITY;
        // Restart from the converged point until it stops improving (at most 3 runs).
        for _ in 0..3 {
            let (u_new, f_new) = nelder_mead(&f_u, &u, options.max_evaluations);
            let improved = f_new < best - 1e-15 * best.abs().max(1e-300);
            u = u_new;
            best = best.min(f_new);
            if !improved {
                break;
            }
        }
        found.push((best, bounds.u_to_box(&u)));
    }
    found.sort_by(|a, b| a.0.total_cmp(&b.0));
    let widths: Vec<f64> = bounds.lower.iter().zip(&bounds.upper).map(|(l, u)| u - l).collect();
    let mut out: Vec<Solution> = Vec::new();
    for (_, x) in found {
        let duplicate = out.iter().any(|s| {
            s.coded
                .iter()
                .zip(&x)
                .zip(&widths)
                .all(|((a, b), w)| (a - b).abs() <= options.distinct_tolerance * w.max(f64::MIN_POSITIVE))
        });
        if !duplicate {
            let (objective, responses, desirability) = objective(&x);
            out.push(Solution {
                coded: x,
                responses,
                objective,
                desirability,
            });
        }
    }
    Ok(out)
}

/// Nelder–Mead from `x0`; returns the best vertex and its value.
fn nelder_mead(f: &dyn Fn(&[f64]) -> f64, x0: &[f64], max_eval: usize) -> (Vec<f64>, f64) {
    let n = x0.len();
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(n + 1);
    simplex.push((x0.to_vec(), f(x0)));
    for i in 0..n {
        let mut x = x0.to_vec();
        x[i] += 0.3;
        let fx = f(&x);
        simplex.push((x, fx));
    }
    let mut evals = n + 1;
    let point = |c: &[f64], w: &[f64], t: f64| -> Vec<f64> { c.iter().zip(w).map(|(a, b)| a + t * (b - a)).collect() };
    while evals < max_eval {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (f_best, f_worst) = (simplex[0].1, simplex[n].1);
        let spread = simplex[1..]
            .iter()
            .flat_map(|(x, _)| x.iter().zip(&simplex[0].0).map(|(a, b)| (a - b).abs()))
            .fold(0.0, f64::max);
        if (f_worst - f_best).abs() <= 1e-15 * f_best.abs() + 1e-300 && spread <= 1e-9 || spread <= 1e-13 {
            break;
        }
        let mut centroid = vec![0.0; n];
        for (x, _) in &simplex[..n] {
            for (c, v) in centroid.iter_mut().zip(x) {
                *c += v / n as f64;
            }
        }
        let worst = simplex[n].0.clone();
        let xr = point(&centroid, &worst, -1.0);
        let fr = f(&xr);
        evals += 1;
        if fr < simplex[0].1 {
            let xe = point(&centroid, &worst, -2.0);
            let fe = f(&xe);
            evals += 1;
            simplex[n] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[n - 1].1 {
            simplex[n] = (xr, fr);
        } else {
            // Outside contraction if the reflection beat the worst, inside otherwise.
            let (xc, fc) = if fr < simplex[n].1 {
                let xc = point(&centroid, &worst, -0.5);
                let fc = f(&xc);
                (xc, fc)
            } else {
                let xc = point(&centroid, &worst, 0.5);
                let fc = f(&xc);
                (xc, fc)
            };
            evals += 1;
            if fc < fr.min(simplex[n].1) {
                simplex[n] = (xc, fc);
            } else {
                let best = simplex[0].0.clone();
                for v in simplex.iter_mut().skip(1) {
                    v.0 = point(&best, &v.0, 0.5);
                    v.1 = f(&v.0);
                }
                evals += n;
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    let (x, fx) = simplex.swap_remove(0);
    (x, fx)
}
