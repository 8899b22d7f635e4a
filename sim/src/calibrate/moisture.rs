//! The continuous moisture model: each calibrated parameter as a smooth function of moisture,
//! fitted across the calibrated sets, so a simulation can be set up at any moisture inside the
//! calibrated range (the extension the reference study names as missing).
//!
//! Per parameter: least-squares polynomials of degree 1 and 2 in moisture; the quadratic is kept
//! when it predicts the sets it leaves out better than the line (lower PRESS, the leave-one-out
//! error behind the DOE library's predicted R²) and — for a parameter declared monotone — stays
//! monotone in the declared direction over the calibrated range; otherwise the line. Not AICc:
//! with the study's six sets it asks a quadratic to cut the line's residual 148-fold, so a bond
//! strength calibrated to a peaked UCF curve came out as a line that misses the peak. Outside the
//! calibrated range the model refuses to extrapolate.

use serde::{Deserialize, Serialize};

/// Which way a parameter may move with moisture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Monotone {
    /// No constraint.
    #[default]
    None,
    /// Non-decreasing in moisture.
    Increasing,
    /// Non-increasing in moisture.
    Decreasing,
}

/// One parameter's curve: value = Σ c_i m^i (m = moisture, % wet basis).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MoistureCurve {
    /// Parameter name.
    pub name: String,
    /// Polynomial coefficients, constant first.
    pub coefficients: Vec<f64>,
    /// Root-mean-square residual at the calibrated points.
    pub rmse: f64,
    /// The constraint it was fitted under.
    pub monotone: Monotone,
}

impl MoistureCurve {
    /// The value at moisture `m` (% wet basis).
    pub fn eval(&self, m: f64) -> f64 {
        horner(&self.coefficients, m)
    }
}

/// Every parameter's curve over a calibrated moisture range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MoistureModel {
    /// Lowest and highest calibrated moisture (% wet basis).
    pub range_pct_wet: (f64, f64),
    /// One curve per parameter.
    pub curves: Vec<MoistureCurve>,
}

impl MoistureModel {
    /// Parameter values at moisture `m`; an error outside the calibrated range.
    pub fn at(&self, m: f64) -> Result<Vec<(String, f64)>, String> {
        let (lo, hi) = self.range_pct_wet;
        if !(m >= lo && m <= hi) {
            return Err(format!(
                "moisture {m} % is outside the calibrated range {lo}–{hi} %: the model does not extrapolate"
            ));
        }
        Ok(self.curves.iter().map(|c| (c.name.clone(), c.eval(m))).collect())
    }
}

/// Least squares of degree `d` (1 or 2) through (m, y); returns coefficients and residual sum of squares.
fn polyfit(m: &[f64], y: &[f64], d: usize) -> Option<(Vec<f64>, f64)> {
    let n = m.len();
    let cols = d + 1;
    let x = nalgebra::DMatrix::from_fn(n, cols, |r, c| m[r].powi(c as i32));
    let yv = nalgebra::DVector::from_column_slice(y);
    let svd = x.clone().svd(true, true);
    let beta = svd.solve(&yv, 1e-12).ok()?;
    let rss = (x * &beta - yv).norm_squared();
    Some((beta.iter().copied().collect(), rss))
}

/// Σ c_i m^i, constant first.
fn horner(c: &[f64], m: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, c| acc * m + c)
}

/// Leave-one-out prediction error sum of squares of the degree-`d` fit (PRESS).
fn press(m: &[f64], y: &[f64], d: usize) -> Option<f64> {
    let mut sum = 0.0;
    for i in 0..m.len() {
        let (mi, yi): (Vec<f64>, Vec<f64>) = m
            .iter()
            .zip(y)
            .enumerate()
            .filter(|(k, _)| *k != i)
            .map(|(_, (a, b))| (*a, *b))
            .unzip();
        let (c, _) = polyfit(&mi, &yi, d)?;
        sum += (horner(&c, m[i]) - y[i]).powi(2);
    }
    Some(sum)
}

/// Whether `c` (degree ≤ 2) is monotone in direction `dir` on [lo, hi].
fn is_monotone(c: &[f64], dir: Monotone, lo: f64, hi: f64) -> bool {
    let slope = |m: f64| c.get(1).copied().unwrap_or(0.0) + 2.0 * c.get(2).copied().unwrap_or(0.0) * m;
    match dir {
        Monotone::None => true,
        Monotone::Increasing => slope(lo) >= 0.0 && slope(hi) >= 0.0,
        Monotone::Decreasing => slope(lo) <= 0.0 && slope(hi) <= 0.0,
    }
}

/// Fits the model to calibrated sets: `moisture[i]` with `values[i][j]` for parameter `names[j]`.
pub fn fit_moisture_model(
    moisture: &[f64],
    names: &[String],
    values: &[Vec<f64>],
    monotone: &[Monotone],
) -> Result<MoistureModel, String> {
    let n = moisture.len();
    if n < 2 || values.len() != n {
        return Err(format!("{n} calibrated sets: at least 2 needed, one value row per set"));
    }
    let lo = moisture.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = moisture.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let mut curves = Vec::with_capacity(names.len());
    for (j, name) in names.iter().enumerate() {
        let y: Vec<f64> = values
            .iter()
            .map(|r| r.get(j).copied().ok_or(format!("set without {name}")))
            .collect::<Result<_, _>>()?;
        let dir = monotone.get(j).copied().unwrap_or_default();
        let (lin, rss1) = polyfit(moisture, &y, 1).ok_or(format!("{name}: line fit failed"))?;
        let mut best = (lin, rss1);
        // A line that fits to rounding (a factor held constant across the sets) stays a line.
        let exact = rss1 <= 1e-24 * y.iter().map(|v| v * v).sum::<f64>();
        if n >= 4 && !exact {
            if let (Some((q, rss2)), Some(p1), Some(p2)) =
                (polyfit(moisture, &y, 2), press(moisture, &y, 1), press(moisture, &y, 2))
            {
                if p2 < p1 && is_monotone(&q, dir, lo, hi) {
                    best = (q, rss2);
                }
            }
        }
        if !is_monotone(&best.0, dir, lo, hi) {
            // The data run against the declared direction: a constant is the monotone fit.
            let mean = y.iter().sum::<f64>() / n as f64;
            let rss = y.iter().map(|v| (v - mean).powi(2)).sum();
            best = (vec![mean], rss);
        }
        curves.push(MoistureCurve {
            name: name.clone(),
            rmse: (best.1 / n as f64).sqrt(),
            coefficients: best.0,
            monotone: dir,
        });
    }
    Ok(MoistureModel {
        range_pct_wet: (lo, hi),
        curves,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_line_and_a_quadratic_and_refuses_to_extrapolate() {
        let m = [1.0, 4.0, 8.0, 12.0, 16.0, 20.0];
        let lin: Vec<f64> = m.iter().map(|x| 0.5 - 0.01 * x).collect();
        let quad: Vec<f64> = m.iter().map(|x| 2.0 + 0.3 * x - 0.01 * x * x).collect();
        let vals: Vec<Vec<f64>> = (0..6).map(|i| vec![lin[i], quad[i]]).collect();
        let names = vec!["mu".to_string(), "gamma".to_string()];
        let model = fit_moisture_model(&m, &names, &vals, &[Monotone::Decreasing, Monotone::None]).unwrap();
        let at = model.at(9.56).unwrap();
        assert!((at[0].1 - (0.5 - 0.0956)).abs() < 1e-9);
        assert!((at[1].1 - (2.0 + 0.3 * 9.56 - 0.01 * 9.56 * 9.56)).abs() < 1e-9);
        assert!(model.at(25.0).is_err());
        // Declared increasing but the data fall: no rising curve is invented.
        let inc = fit_moisture_model(&m, &names[..1], &vals, &[Monotone::Increasing]).unwrap();
        assert!(is_monotone(
            &inc.curves[0].coefficients,
            Monotone::Increasing,
            1.0,
            20.0
        ));
    }

    #[test]
    fn a_peaked_calibration_keeps_its_peak_and_a_noisy_line_stays_a_line() {
        let m = [1.0, 4.0, 8.0, 12.0, 16.0, 20.0];
        // Critical shear stresses (MPa) calibrated against a UCF curve peaking at 12 %: AICc
        // chose the line (RSS 0.21 against 0.005), which misses the peak by 0.26 MPa.
        let peaked = [1.0007, 1.2721, 1.5007, 1.6891, 1.5918, 1.3281];
        // A line with ±0.004 of alternating scatter.
        let noisy: Vec<f64> = m
            .iter()
            .enumerate()
            .map(|(i, x)| 0.5 - 0.01 * x + if i % 2 == 0 { 0.004 } else { -0.004 })
            .collect();
        // Held constant across the sets (not carried to the Box–Behnken), with rounding noise.
        let flat = [1.9, 1.9 + 4e-16, 1.9, 1.9 - 4e-16, 1.9, 1.9];
        let vals: Vec<Vec<f64>> = (0..6).map(|i| vec![peaked[i], noisy[i], flat[i]]).collect();
        let names = vec!["tau_c".to_string(), "mu".to_string(), "sigma_c".to_string()];
        let model = fit_moisture_model(&m, &names, &vals, &[Monotone::None; 3]).unwrap();
        let degree = |k: usize| model.curves[k].coefficients.len() - 1;
        assert_eq!((degree(0), degree(1), degree(2)), (2, 1, 1));
        let at12 = model.at(12.0).unwrap()[0].1;
        assert!((at12 - 1.6891).abs() < 0.06, "{at12}");
    }
}
