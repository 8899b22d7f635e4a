//! Least-squares response surfaces with a Design-Expert style analysis.
//!
//! A [`Model`] is the intercept plus a list of [`Term`]s, each a product of factor powers (A, AB, A²,
//! A²B, …). [`fit`] solves ordinary least squares by Householder QR (nalgebra) in coded units and
//! reports:
//! * the ANOVA table ([`Anova`]): Model, each term, Residual, Lack of Fit, Pure Error, Cor Total with
//!   SS, df, MS, F and p. The term rows of [`Anova::terms`] hold the **partial (Type III) sums of
//!   squares**, as Design-Expert's table does (each term adjusted for all others; for single-degree
//!   terms SS = β²/[(XᵀX)⁻¹]ⱼⱼ, F = t²). The sequential (Type I) sums of squares in model order are in
//!   [`Anova::terms_sequential`]; they add up to the model SS.
//! * the fit statistics ([`FitStats`]) and the coefficient table ([`Coefficient`]);
//! * coded and actual-unit equations ([`Fit::coded_equation`], [`Fit::actual_equation`]).
//!
//! Lack of fit groups the runs by identical design point (coordinates equal to 1e-9): pure error is
//! the scatter within groups, lack of fit the rest of the residual; both rows appear only when both
//! have degrees of freedom.

use super::design::Factor;
use super::dist::{f_sf, t_quantile, t_two_sided_p};
use super::{check_runs, factor_letter, invalid, letter_index, DoeError, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Serialize, Serializer};
use std::collections::BTreeMap;
use std::fmt;

/// A model term: the product of factor powers, `powers[i]` the exponent of factor i. All zero is the
/// intercept.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Term {
    powers: Vec<u32>,
}

impl Serialize for Term {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.name())
    }
}

impl Term {
    /// The term with these exponents (one per factor).
    pub fn new(powers: Vec<u32>) -> Term {
        Term { powers }
    }

    /// The intercept of a `k`-factor model.
    pub fn intercept(k: usize) -> Term {
        Term { powers: vec![0; k] }
    }

    /// The product of factors `factors` (0-based, repeats raise the power): `product(3, &[0, 0, 1])`
    /// is A²B. Indices past `k` are an error.
    pub fn product(k: usize, factors: &[usize]) -> Result<Term> {
        let mut powers = vec![0; k];
        for &f in factors {
            *powers
                .get_mut(f)
                .ok_or_else(|| invalid("term factor", format!("factor {f} of a {k}-factor model")))? += 1;
        }
        Ok(Term { powers })
    }

    /// Parses a term name such as `A`, `AB`, `A^2`, `A²`, `A2B`, `A*B*C` for a `k`-factor model.
    pub fn parse(name: &str, k: usize) -> Result<Term> {
        let bad = |m: &str| invalid("term", format!("{name:?}: {m}"));
        let mut powers = vec![0u32; k];
        let mut chars = name.chars().filter(|c| !c.is_whitespace() && *c != '*').peekable();
        let mut any = false;
        while let Some(c) = chars.next() {
            let f = letter_index(c).ok_or_else(|| bad(&format!("{c:?} is not a factor letter")))?;
            if f >= k {
                return Err(bad(&format!("{c} is not one of the {k} factors")));
            }
            let mut exp = None::<u32>;
            match chars.peek() {
                Some('²') => {
                    chars.next();
                    exp = Some(2);
                }
                Some('³') => {
                    chars.next();
                    exp = Some(3);
                }
                Some('^') | Some('0'..='9') => {
                    if chars.peek() == Some(&'^') {
                        chars.next();
                    }
                    let mut digits = String::new();
                    while let Some(d) = chars.peek().filter(|d| d.is_ascii_digit()) {
                        digits.push(*d);
                        chars.next();
                    }
                    exp = Some(digits.parse().map_err(|_| bad("expected an exponent"))?);
                }
                _ => {}
            }
            let e = exp.unwrap_or(1);
            if e == 0 {
                return Err(bad("zero exponent"));
            }
            powers[f] = powers[f].saturating_add(e);
            any = true;
        }
        if !any {
            return Err(bad("names no factor (the intercept is always in the model)"));
        }
        Ok(Term { powers })
    }

    /// The exponents, one per factor.
    pub fn powers(&self) -> &[u32] {
        &self.powers
    }

    /// Total degree (0 for the intercept).
    pub fn degree(&self) -> u32 {
        self.powers.iter().sum()
    }

    /// Whether this is the intercept.
    pub fn is_intercept(&self) -> bool {
        self.degree() == 0
    }

    /// Whether `other` is a proper divisor of this term (A of AB, A of A², AB of A²B): the hierarchy
    /// relation. The intercept is contained in every other term.
    pub fn contains(&self, other: &Term) -> bool {
        self.powers.len() == other.powers.len()
            && self != other
            && self.powers.iter().zip(&other.powers).all(|(a, b)| a >= b)
    }

    /// The term's name with factor letters: `A`, `AB`, `A²`, `A²B`, `A^4`; `Intercept` for the intercept.
    pub fn name(&self) -> String {
        self.name_with(factor_letter, "")
    }

    /// The name with the given factor names joined by `sep` (for actual-unit equations).
    fn name_with(&self, names: impl Fn(usize) -> String, sep: &str) -> String {
        if self.is_intercept() {
            return "Intercept".into();
        }
        let parts: Vec<String> = self
            .powers
            .iter()
            .enumerate()
            .filter(|(_, &p)| p > 0)
            .map(|(i, &p)| {
                let n = names(i);
                match p {
                    1 => n,
                    2 => format!("{n}²"),
                    3 => format!("{n}³"),
                    _ => format!("{n}^{p}"),
                }
            })
            .collect();
        parts.join(sep)
    }

    /// The term's value at a point (missing coordinates count as 0).
    pub fn eval(&self, x: &[f64]) -> f64 {
        self.powers
            .iter()
            .enumerate()
            .filter(|(_, &p)| p > 0)
            .map(|(i, &p)| x.get(i).copied().unwrap_or(0.0).powi(p as i32))
            .product()
    }

    /// The key of Design-Expert's term order: by degree, then terms of more distinct factors first
    /// (AB before A²), then by factor letters (A before B, AB before AC).
    fn order_key(&self) -> (u32, std::cmp::Reverse<usize>, std::cmp::Reverse<Vec<u32>>) {
        let distinct = self.powers.iter().filter(|&&p| p > 0).count();
        (
            self.degree(),
            std::cmp::Reverse(distinct),
            std::cmp::Reverse(self.powers.clone()),
        )
    }
}

/// A polynomial model: the intercept plus `terms`, in the order given (the order of the sequential
/// sums of squares).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Model {
    /// Number of factors k.
    pub factors: usize,
    /// The terms besides the intercept.
    pub terms: Vec<Term>,
}

impl Model {
    /// A model of the given terms; each must have `k` exponents, not be the intercept, and appear once.
    pub fn new(k: usize, terms: Vec<Term>) -> Result<Model> {
        for (i, t) in terms.iter().enumerate() {
            if t.powers.len() != k {
                return Err(invalid(
                    format!("terms[{i}]"),
                    format!("has {} exponents for a {k}-factor model", t.powers.len()),
                ));
            }
            if t.is_intercept() {
                return Err(invalid(format!("terms[{i}]"), "the intercept is always in the model"));
            }
            if terms[..i].contains(t) {
                return Err(invalid(format!("terms[{i}]"), format!("{} appears twice", t.name())));
            }
        }
        Ok(Model { factors: k, terms })
    }

    /// A model from term names (see [`Term::parse`]).
    pub fn parse(k: usize, names: &[&str]) -> Result<Model> {
        let terms = names.iter().map(|n| Term::parse(n, k)).collect::<Result<Vec<_>>>()?;
        Model::new(k, terms)
    }

    /// Main effects A, B, … (first order).
    pub fn linear(k: usize) -> Model {
        Model {
            factors: k,
            terms: (0..k).map(|i| unit_term(k, &[i])).collect(),
        }
    }

    /// Main effects and two-factor interactions (2FI): A, B, …, AB, AC, …, BC, …
    pub fn two_fi(k: usize) -> Model {
        let mut m = Model::linear(k);
        for i in 0..k {
            for j in i + 1..k {
                m.terms.push(unit_term(k, &[i, j]));
            }
        }
        m
    }

    /// The full quadratic: 2FI plus A², B², …
    pub fn quadratic(k: usize) -> Model {
        let mut m = Model::two_fi(k);
        for i in 0..k {
            m.terms.push(unit_term(k, &[i, i]));
        }
        m
    }

    /// Whether every divisor of every term is in the model too (a hierarchical model).
    pub fn is_hierarchical(&self) -> bool {
        self.terms
            .iter()
            .all(|t| divisors(t).iter().all(|d| d.is_intercept() || self.terms.contains(d)))
    }

    /// The term names, intercept first.
    pub fn names(&self) -> Vec<String> {
        std::iter::once("Intercept".to_string())
            .chain(self.terms.iter().map(Term::name))
            .collect()
    }

    /// The model matrix (intercept column first).
    fn matrix(&self, runs: &[Vec<f64>]) -> DMatrix<f64> {
        let p = self.terms.len() + 1;
        DMatrix::from_fn(runs.len(), p, |i, j| {
            if j == 0 {
                1.0
            } else {
                self.terms[j - 1].eval(&runs[i])
            }
        })
    }
}

/// A term from factor indices known to be in range.
fn unit_term(k: usize, factors: &[usize]) -> Term {
    let mut powers = vec![0; k];
    for &f in factors {
        powers[f] += 1;
    }
    Term { powers }
}

/// All proper divisors of a term that are one power lower (enough for the hierarchy check).
fn divisors(t: &Term) -> Vec<Term> {
    (0..t.powers.len())
        .filter(|&i| t.powers[i] > 0)
        .map(|i| {
            let mut p = t.powers.clone();
            p[i] -= 1;
            Term { powers: p }
        })
        .collect()
}

/// One row of the ANOVA table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnovaRow {
    /// `Model`, a term name, `Residual`, `Lack of Fit`, `Pure Error` or `Cor Total`.
    pub source: String,
    /// Sum of squares.
    pub sum_sq: f64,
    /// Degrees of freedom.
    pub df: usize,
    /// Mean square SS/df (none for df = 0).
    pub mean_sq: Option<f64>,
    /// F value against the residual (or, for lack of fit, the pure-error) mean square.
    pub f_value: Option<f64>,
    /// p-value (Prob > F) from the F distribution.
    pub p_value: Option<f64>,
}

impl AnovaRow {
    fn new(source: impl Into<String>, sum_sq: f64, df: usize, denominator: Option<(f64, usize)>) -> AnovaRow {
        let mean_sq = (df > 0).then(|| sum_sq / df as f64);
        let f_value = match (mean_sq, denominator) {
            (Some(ms), Some((den, _))) if den > 0.0 => Some(ms / den),
            _ => None,
        };
        let p_value = match (f_value, denominator) {
            (Some(f), Some((_, den_df))) => Some(f_sf(f, df as f64, den_df as f64)),
            _ => None,
        };
        AnovaRow {
            source: source.into(),
            sum_sq,
            df,
            mean_sq,
            f_value,
            p_value,
        }
    }
}

/// The ANOVA table of a fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Anova {
    /// The model (all terms against the mean).
    pub model: AnovaRow,
    /// Each term with its partial (Type III) SS — the rows of Design-Expert's table.
    pub terms: Vec<AnovaRow>,
    /// Each term with its sequential (Type I) SS in model order (they sum to the model SS).
    pub terms_sequential: Vec<AnovaRow>,
    /// The residual.
    pub residual: AnovaRow,
    /// Lack of fit, F against pure error (when both have degrees of freedom).
    pub lack_of_fit: Option<AnovaRow>,
    /// Pure error from replicated design points.
    pub pure_error: Option<AnovaRow>,
    /// The total corrected for the mean.
    pub cor_total: AnovaRow,
}

/// Fit statistics as in Design-Expert's "Fit Statistics" panel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitStats {
    /// Number of runs.
    pub runs: usize,
    /// Number of parameters p (intercept included).
    pub parameters: usize,
    /// Residual degrees of freedom n − p.
    pub df_residual: usize,
    /// Std. Dev.: the root of the residual mean square.
    pub std_dev: Option<f64>,
    /// Mean of the response.
    pub mean: f64,
    /// C.V. % = 100 · Std. Dev. / |Mean|.
    pub cv_percent: Option<f64>,
    /// R² = 1 − SS_res / SS_total.
    pub r_squared: Option<f64>,
    /// Adjusted R² = 1 − (SS_res/df_res) / (SS_total/(n − 1)).
    pub adj_r_squared: Option<f64>,
    /// Predicted R² = 1 − PRESS / SS_total.
    pub pred_r_squared: Option<f64>,
    /// PRESS = Σ (eᵢ / (1 − hᵢᵢ))² (none if a run has leverage 1).
    pub press: Option<f64>,
    /// Adeq Precision = (max ŷ − min ŷ) / sqrt(p σ̂² / n) over the design points; > 4 is desirable.
    pub adeq_precision: Option<f64>,
}

/// One row of the coefficient table (coded units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Coefficient {
    /// Term name (`Intercept` first).
    pub term: String,
    /// The estimate.
    pub estimate: f64,
    /// Standard error.
    pub std_error: Option<f64>,
    /// t value = estimate / standard error.
    pub t_value: Option<f64>,
    /// Two-sided p-value of t.
    pub p_value: Option<f64>,
    /// Lower end of the 95 % confidence interval.
    pub ci95_low: Option<f64>,
    /// Upper end of the 95 % confidence interval.
    pub ci95_high: Option<f64>,
    /// Variance inflation factor (none for the intercept).
    pub vif: Option<f64>,
}

/// A fitted model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fit {
    /// The model.
    pub model: Model,
    /// The coefficients, intercept first, in coded units.
    pub coefficients: Vec<Coefficient>,
    /// The ANOVA table.
    pub anova: Anova,
    /// The fit statistics.
    pub stats: FitStats,
    /// Fitted values at the runs.
    pub fitted: Vec<f64>,
    /// Residuals y − ŷ.
    pub residuals: Vec<f64>,
    /// Leverages hᵢᵢ (diagonal of the hat matrix).
    pub leverage: Vec<f64>,
    #[serde(skip)]
    runs: Vec<Vec<f64>>,
    #[serde(skip)]
    response: Vec<f64>,
    /// (XᵀX)⁻¹.
    #[serde(skip)]
    xtx_inv: DMatrix<f64>,
}

/// Relative size below which a column counts as a combination of earlier ones.
const ALIAS_TOL: f64 = 1e-9;

/// Finds the first column of `x` that is (numerically) a combination of the earlier ones.
fn check_rank(x: &DMatrix<f64>, names: &[String]) -> Result<()> {
    for j in 0..x.ncols() {
        let col = x.column(j).into_owned();
        let norm = col.norm();
        if norm == 0.0 {
            return Err(DoeError::Aliased {
                term: names[j].clone(),
                aliases: vec!["0 (the term is zero at every run)".into()],
            });
        }
        if j == 0 {
            continue;
        }
        let prev = x.columns(0, j).into_owned();
        if j >= x.nrows() {
            // n independent columns already span every column.
            return Err(alias_error(&prev, &col, j, names));
        }
        let q = prev.clone().qr().q();
        let resid = &col - &q * (q.transpose() * &col);
        if resid.norm() <= ALIAS_TOL * norm {
            return Err(alias_error(&prev, &col, j, names));
        }
    }
    Ok(())
}

/// The error for column `j`, naming the earlier terms whose least-squares combination gives it.
fn alias_error(prev: &DMatrix<f64>, col: &DVector<f64>, j: usize, names: &[String]) -> DoeError {
    let svd = prev.clone().svd(true, true);
    let coef = svd.solve(col, 1e-10).ok();
    let aliases = match coef {
        Some(c) => {
            let scale = c.amax().max(f64::MIN_POSITIVE);
            c.iter()
                .enumerate()
                .filter(|(_, v)| v.abs() > 1e-8 * scale)
                .map(|(i, v)| {
                    if (v - 1.0).abs() < 1e-9 {
                        names[i].clone()
                    } else if (v + 1.0).abs() < 1e-9 {
                        format!("-{}", names[i])
                    } else {
                        format!("{v:.6}·{}", names[i])
                    }
                })
                .collect()
        }
        None => vec!["earlier terms".into()],
    };
    DoeError::Aliased {
        term: names[j].clone(),
        aliases,
    }
}

/// The key of a design point for pure-error grouping.
fn point_key(x: &[f64]) -> Vec<i64> {
    x.iter().map(|v| (v * 1e9).round() as i64).collect()
}

/// Fits `model` to the response `y` at the coded `runs` by ordinary least squares.
///
/// Errors: mismatched lengths, non-finite values, or a term that the design cannot estimate
/// ([`DoeError::Aliased`], naming the term and what it is aliased with).
pub fn fit(runs: &[Vec<f64>], y: &[f64], model: &Model) -> Result<Fit> {
    let k = model.factors;
    check_runs(runs, k, "runs")?;
    if y.len() != runs.len() {
        return Err(invalid("y", format!("{} responses for {} runs", y.len(), runs.len())));
    }
    if let Some(i) = y.iter().position(|v| !v.is_finite()) {
        return Err(invalid(format!("y[{i}]"), format!("{} is not finite", y[i])));
    }
    // Re-validate terms so a hand-built Model cannot index out of range.
    let model = Model::new(k, model.terms.clone())?;
    let n = runs.len();
    let p = model.terms.len() + 1;
    if n == 0 {
        return Err(invalid("runs", "no runs"));
    }
    let names = model.names();
    let x = model.matrix(runs);
    check_rank(&x, &names)?;

    let yv = DVector::from_column_slice(y);
    let qr = x.clone().qr();
    let q = qr.q();
    let r = qr.r();
    let qty = q.transpose() * &yv;
    let r_inv = r.solve_upper_triangular(&DMatrix::identity(p, p)).ok_or_else(|| {
        alias_error(
            &x.columns(0, p - 1).into_owned(),
            &x.column(p - 1).into_owned(),
            p - 1,
            &names,
        )
    })?;
    let beta = &r_inv * &qty;
    let xtx_inv = &r_inv * r_inv.transpose();
    let fitted_v = &x * &beta;
    let fitted: Vec<f64> = fitted_v.iter().copied().collect();
    let residuals: Vec<f64> = y.iter().zip(&fitted).map(|(a, b)| a - b).collect();
    let leverage: Vec<f64> = (0..n).map(|i| q.row(i).norm_squared()).collect();

    let mean = y.iter().sum::<f64>() / n as f64;
    let ss_total: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    let ss_res: f64 = residuals.iter().map(|e| e * e).sum();
    let df_res = n - p;
    let ms_res = (df_res > 0).then(|| ss_res / df_res as f64);
    let den = ms_res.map(|m| (m, df_res));

    let seq: Vec<f64> = qty.iter().map(|v| v * v).collect();
    let ss_model: f64 = seq[1..].iter().sum();
    let terms_sequential: Vec<AnovaRow> = model
        .terms
        .iter()
        .enumerate()
        .map(|(j, t)| AnovaRow::new(t.name(), seq[j + 1], 1, den))
        .collect();
    let terms: Vec<AnovaRow> = model
        .terms
        .iter()
        .enumerate()
        .map(|(j, t)| AnovaRow::new(t.name(), beta[j + 1].powi(2) / xtx_inv[(j + 1, j + 1)], 1, den))
        .collect();

    // Pure error from groups of identical design points, in order of first appearance.
    let mut groups: BTreeMap<Vec<i64>, (usize, f64, f64)> = BTreeMap::new();
    for (xi, &yi) in runs.iter().zip(y) {
        let g = groups.entry(point_key(xi)).or_insert((0, 0.0, 0.0));
        g.0 += 1;
        g.1 += yi;
    }
    for (xi, &yi) in runs.iter().zip(y) {
        if let Some(g) = groups.get_mut(&point_key(xi)) {
            g.2 += (yi - g.1 / g.0 as f64).powi(2);
        }
    }
    let ss_pe: f64 = groups.values().map(|g| g.2).sum();
    let df_pe = n - groups.len();
    let (lack_of_fit, pure_error) = if df_pe > 0 && df_res > df_pe {
        let pe_den = (ss_pe > 0.0).then(|| (ss_pe / df_pe as f64, df_pe));
        (
            Some(AnovaRow::new(
                "Lack of Fit",
                (ss_res - ss_pe).max(0.0),
                df_res - df_pe,
                pe_den,
            )),
            Some(AnovaRow::new("Pure Error", ss_pe, df_pe, None)),
        )
    } else {
        (None, None)
    };

    let anova = Anova {
        model: AnovaRow::new("Model", ss_model, p - 1, den),
        terms,
        terms_sequential,
        residual: AnovaRow::new("Residual", ss_res, df_res, None),
        lack_of_fit,
        pure_error,
        cor_total: AnovaRow::new("Cor Total", ss_total, n - 1, None),
    };

    let t_crit = (df_res > 0).then(|| t_quantile(0.975, df_res as f64));
    let coefficients: Vec<Coefficient> = (0..p)
        .map(|j| {
            let se = ms_res.map(|m| (m * xtx_inv[(j, j)]).sqrt());
            let t = se.filter(|&s| s > 0.0).map(|s| beta[j] / s);
            let vif = (j > 0).then(|| {
                let col = x.column(j);
                let cm = col.mean();
                xtx_inv[(j, j)] * col.iter().map(|v| (v - cm).powi(2)).sum::<f64>()
            });
            Coefficient {
                term: names[j].clone(),
                estimate: beta[j],
                std_error: se,
                t_value: t,
                p_value: t.map(|t| t_two_sided_p(t, df_res as f64)),
                ci95_low: se.zip(t_crit).map(|(s, c)| beta[j] - c * s),
                ci95_high: se.zip(t_crit).map(|(s, c)| beta[j] + c * s),
                vif,
            }
        })
        .collect();

    let press = leverage.iter().all(|&h| h < 1.0 - 1e-10).then(|| {
        residuals
            .iter()
            .zip(&leverage)
            .map(|(e, h)| (e / (1.0 - h)).powi(2))
            .sum::<f64>()
    });
    let has_total = ss_total > 0.0;
    let (ymax, ymin) = fitted
        .iter()
        .fold((f64::NEG_INFINITY, f64::INFINITY), |(a, b), &v| (a.max(v), b.min(v)));
    let std_dev = ms_res.map(f64::sqrt);
    let stats = FitStats {
        runs: n,
        parameters: p,
        df_residual: df_res,
        std_dev,
        mean,
        cv_percent: std_dev.filter(|_| mean != 0.0).map(|s| 100.0 * s / mean.abs()),
        r_squared: has_total.then(|| 1.0 - ss_res / ss_total),
        adj_r_squared: (has_total && n > 1)
            .then(|| ms_res.map(|m| 1.0 - m / (ss_total / (n - 1) as f64)))
            .flatten(),
        pred_r_squared: press.filter(|_| has_total).map(|pr| 1.0 - pr / ss_total),
        press,
        adeq_precision: ms_res
            .filter(|&m| m > 0.0)
            .map(|m| (ymax - ymin) / (p as f64 * m / n as f64).sqrt()),
    };

    Ok(Fit {
        model,
        coefficients,
        anova,
        stats,
        fitted,
        residuals,
        leverage,
        runs: runs.to_vec(),
        response: y.to_vec(),
        xtx_inv,
    })
}

/// A prediction at one point with its standard errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Prediction {
    /// The predicted mean response ŷ.
    pub value: f64,
    /// Standard error of the mean, sqrt(σ̂² xᵀ(XᵀX)⁻¹x) (none without residual degrees of freedom).
    pub se_mean: Option<f64>,
    /// Standard error of a new observation, sqrt(σ̂² (1 + xᵀ(XᵀX)⁻¹x)).
    pub se_prediction: Option<f64>,
    /// Residual degrees of freedom (for t intervals).
    pub df: usize,
}

impl Prediction {
    /// The two-sided confidence interval of the mean at `level` (e.g. 0.95).
    pub fn confidence_interval(&self, level: f64) -> Option<(f64, f64)> {
        self.interval(self.se_mean?, level)
    }

    /// The two-sided prediction interval of a new observation at `level`.
    pub fn prediction_interval(&self, level: f64) -> Option<(f64, f64)> {
        self.interval(self.se_prediction?, level)
    }

    fn interval(&self, se: f64, level: f64) -> Option<(f64, f64)> {
        if !(level > 0.0 && level < 1.0) || self.df == 0 {
            return None;
        }
        let t = t_quantile(0.5 + level / 2.0, self.df as f64);
        Some((self.value - t * se, self.value + t * se))
    }
}

/// One term of an equation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EquationTerm {
    /// The term (`Intercept`, `A`, `AB`, …).
    pub term: Term,
    /// Its coefficient.
    pub coefficient: f64,
}

/// A response equation y = Σ coefficient · term, in coded or actual units.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Equation {
    /// Whether the variables are actual values (true) or coded (false).
    pub actual_units: bool,
    /// The variable names: factor letters for coded equations, factor names for actual ones.
    pub variables: Vec<String>,
    /// The terms, intercept first, in Design-Expert's order.
    pub terms: Vec<EquationTerm>,
}

impl Equation {
    /// Evaluates the equation at a point given in its own units.
    pub fn eval(&self, x: &[f64]) -> f64 {
        self.terms.iter().map(|t| t.coefficient * t.term.eval(x)).sum()
    }
}

impl fmt::Display for Equation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, t) in self.terms.iter().enumerate() {
            let sign = if t.coefficient < 0.0 {
                "-"
            } else if i == 0 {
                ""
            } else {
                "+"
            };
            let c = t.coefficient.abs();
            if t.term.is_intercept() {
                write!(f, "{sign}{c:.6e}")?;
            } else {
                let sep = if self.actual_units { " * " } else { "" };
                let name = t
                    .term
                    .name_with(|j| self.variables.get(j).cloned().unwrap_or_default(), sep);
                let join = if self.actual_units { " * " } else { " " };
                write!(f, " {sign} {c:.6e}{join}{name}")?;
            }
        }
        Ok(())
    }
}

/// Binomial coefficient as f64 (small arguments).
fn binomial(n: u32, r: u32) -> f64 {
    (0..r).fold(1.0, |acc, i| acc * f64::from(n - i) / f64::from(i + 1))
}

/// Sorts polynomial terms into the Design-Expert order, intercept first.
fn equation_terms(poly: BTreeMap<Vec<u32>, f64>) -> Vec<EquationTerm> {
    let mut terms: Vec<EquationTerm> = poly
        .into_iter()
        .map(|(powers, coefficient)| EquationTerm {
            term: Term { powers },
            coefficient,
        })
        .collect();
    terms.sort_by_key(|t| t.term.order_key());
    terms
}

impl Fit {
    /// The coefficient estimates, intercept first.
    pub fn estimates(&self) -> Vec<f64> {
        self.coefficients.iter().map(|c| c.estimate).collect()
    }

    /// The coded runs the model was fitted to.
    pub fn runs(&self) -> &[Vec<f64>] {
        &self.runs
    }

    /// The response values the model was fitted to.
    pub fn response(&self) -> &[f64] {
        &self.response
    }

    /// (XᵀX)⁻¹ as rows (parameters in model order, intercept first).
    pub fn xtx_inverse(&self) -> Vec<Vec<f64>> {
        self.xtx_inv.row_iter().map(|r| r.iter().copied().collect()).collect()
    }

    /// The predicted value at a coded point, without checks (missing coordinates count as 0).
    pub(crate) fn value_at(&self, coded: &[f64]) -> f64 {
        self.coefficients[0].estimate
            + self
                .model
                .terms
                .iter()
                .zip(&self.coefficients[1..])
                .map(|(t, c)| c.estimate * t.eval(coded))
                .sum::<f64>()
    }

    /// The prediction at a coded point with its standard errors.
    pub fn predict(&self, coded: &[f64]) -> Result<Prediction> {
        self.predict_mean_of(std::slice::from_ref(&coded.to_vec()))
    }

    /// The prediction of the response averaged over the coded `points` (e.g. the samples of a
    /// run) with its standard errors: the model row is the points' mean row x̄, so the standard
    /// error of the mean is sqrt(σ̂² x̄ᵀ(XᵀX)⁻¹x̄) — not that of one point divided by √n, as the
    /// points share the coefficients' errors. A "new observation" is one more run averaged over
    /// the same points.
    pub fn predict_mean_of(&self, points: &[Vec<f64>]) -> Result<Prediction> {
        if points.is_empty() {
            return Err(invalid("points", "no points to average over"));
        }
        check_runs(points, self.model.factors, "point")?;
        let mut xrow = DVector::zeros(self.coefficients.len());
        for x in points {
            xrow[0] += 1.0;
            for (k, t) in self.model.terms.iter().enumerate() {
                xrow[k + 1] += t.eval(x);
            }
        }
        xrow /= points.len() as f64;
        let quad = (xrow.transpose() * &self.xtx_inv * &xrow)[(0, 0)];
        let ms = self.anova.residual.mean_sq;
        let value = xrow.iter().zip(&self.coefficients).map(|(x, c)| x * c.estimate).sum();
        Ok(Prediction {
            value,
            se_mean: ms.map(|m| (m * quad).sqrt()),
            se_prediction: ms.map(|m| (m * (1.0 + quad)).sqrt()),
            df: self.stats.df_residual,
        })
    }

    /// The equation in coded units (the fitted coefficients; for comparing effect sizes).
    pub fn coded_equation(&self) -> Equation {
        let k = self.model.factors;
        Equation {
            actual_units: false,
            variables: (0..k).map(factor_letter).collect(),
            terms: std::iter::once(Term::intercept(k))
                .chain(self.model.terms.iter().cloned())
                .zip(&self.coefficients)
                .map(|(term, c)| EquationTerm {
                    term,
                    coefficient: c.estimate,
                })
                .collect(),
        }
    }

    /// The equation in actual units: each coded variable c = (x − mid)/half-range substituted and the
    /// products expanded exactly, so it predicts the same values as the coded one (for prediction;
    /// signs can differ from the coded equation through the interaction corrections). A term absent from
    /// a non-hierarchical model can appear here through the expansion.
    pub fn actual_equation(&self, factors: &[Factor]) -> Result<Equation> {
        let k = self.model.factors;
        if factors.len() != k {
            return Err(invalid(
                "factors",
                format!("{} factors for a {k}-factor model", factors.len()),
            ));
        }
        let mut poly: BTreeMap<Vec<u32>, f64> = BTreeMap::new();
        for eq_term in self.coded_equation().terms {
            // Expand Π (a x + b)^p term by term; `acc` maps actual-unit exponents to coefficients.
            let mut acc: BTreeMap<Vec<u32>, f64> = BTreeMap::from([(vec![0; k], eq_term.coefficient)]);
            for (i, &pw) in eq_term.term.powers.iter().enumerate() {
                if pw == 0 {
                    continue;
                }
                let a = 1.0 / factors[i].half_range();
                let b = -factors[i].mid() / factors[i].half_range();
                let mut next = BTreeMap::new();
                for (powers, c) in &acc {
                    for r in 0..=pw {
                        let mut pp = powers.clone();
                        pp[i] += r;
                        *next.entry(pp).or_insert(0.0) +=
                            c * binomial(pw, r) * a.powi(r as i32) * b.powi((pw - r) as i32);
                    }
                }
                acc = next;
            }
            for (powers, c) in acc {
                *poly.entry(powers).or_insert(0.0) += c;
            }
        }
        Ok(Equation {
            actual_units: true,
            variables: factors.iter().map(|f| f.name.clone()).collect(),
            terms: equation_terms(poly),
        })
    }

    /// The Pareto of standardized effects |t| (largest first) with the t and Bonferroni limits at
    /// significance `alpha` (Design-Expert uses 0.05), for screening designs.
    pub fn pareto(&self, alpha: f64) -> Result<Pareto> {
        if !(alpha > 0.0 && alpha < 1.0) {
            return Err(invalid("alpha", format!("{alpha}: expected 0 < alpha < 1")));
        }
        let df = self.stats.df_residual;
        if df == 0 {
            return Err(invalid(
                "model",
                "no residual degrees of freedom for t values: drop terms or add runs (centre points)",
            ));
        }
        let m = self.model.terms.len().max(1) as f64;
        let mut bars: Vec<ParetoBar> = self
            .coefficients
            .iter()
            .skip(1)
            .map(|c| ParetoBar {
                term: c.term.clone(),
                t_value: c.t_value.map_or(f64::INFINITY, f64::abs),
                effect: 2.0 * c.estimate,
                positive: c.estimate >= 0.0,
            })
            .collect();
        bars.sort_by(|a, b| b.t_value.total_cmp(&a.t_value));
        Ok(Pareto {
            bars,
            alpha,
            df,
            t_limit: t_quantile(1.0 - alpha / 2.0, df as f64),
            bonferroni_limit: t_quantile(1.0 - alpha / (2.0 * m), df as f64),
        })
    }
}

/// One bar of a Pareto chart of standardized effects.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParetoBar {
    /// Term name.
    pub term: String,
    /// |t| of the coefficient (infinite for an exact fit).
    pub t_value: f64,
    /// The effect: the change of the response from coded −1 to +1 (2 × coefficient).
    pub effect: f64,
    /// Whether the effect is positive (Design-Expert colours the bars by sign).
    pub positive: bool,
}

/// A Pareto chart of standardized effects.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pareto {
    /// Bars, largest |t| first.
    pub bars: Vec<ParetoBar>,
    /// Significance level of the limits.
    pub alpha: f64,
    /// Residual degrees of freedom of the t values.
    pub df: usize,
    /// t_{1−α/2, df}: effects above are significant individually.
    pub t_limit: f64,
    /// t_{1−α/(2m), df}, m = number of effects: the Bonferroni-corrected limit.
    pub bonferroni_limit: f64,
}

/// A term dropped by backward elimination.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RemovedTerm {
    /// The term.
    pub term: String,
    /// Its partial p-value when it was dropped.
    pub p_value: f64,
}

/// The result of backward elimination.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Elimination {
    /// The final fit.
    pub fit: Fit,
    /// The dropped terms in the order they were dropped.
    pub removed: Vec<RemovedTerm>,
    /// The alpha-out used.
    pub alpha_out: f64,
}

/// Backward elimination by partial p-value: repeatedly drops the least significant term with
/// p > `alpha_out` (Design-Expert's default is 0.1) among those that no remaining term contains, so a
/// main effect stays while an interaction or power of it stays (hierarchy).
pub fn backward_elimination(runs: &[Vec<f64>], y: &[f64], model: &Model, alpha_out: f64) -> Result<Elimination> {
    if !(alpha_out > 0.0 && alpha_out < 1.0) {
        return Err(invalid("alpha_out", format!("{alpha_out}: expected 0 < alpha_out < 1")));
    }
    let mut current = fit(runs, y, model)?;
    if current.stats.df_residual == 0 && !model.terms.is_empty() {
        return Err(invalid(
            "model",
            "saturated (no residual degrees of freedom): p-values need fewer terms or more runs",
        ));
    }
    let mut removed = Vec::new();
    loop {
        let terms = &current.model.terms;
        let candidate = terms
            .iter()
            .enumerate()
            .filter(|(_, t)| !terms.iter().any(|o| o.contains(t)))
            .filter_map(|(j, _)| current.anova.terms[j].p_value.map(|p| (j, p)))
            .filter(|&(_, p)| p > alpha_out)
            // Largest p; on a tie the later (higher-order) term goes first.
            .max_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        let Some((j, p)) = candidate else { break };
        let mut next = current.model.clone();
        let t = next.terms.remove(j);
        removed.push(RemovedTerm {
            term: t.name(),
            p_value: p,
        });
        current = fit(runs, y, &next)?;
    }
    Ok(Elimination {
        fit: current,
        removed,
        alpha_out,
    })
}
