//! `shovel diagnose`: what the simulation gets wrong on a measured campaign, which effect of the
//! library ([`crate::effects`]) explains it, the extended model, and the gain on held-out data.
//!
//! The method, in order:
//! 1. Each run's baseline prediction P₀ is the surrogate at the logged speed and depth and at the
//!    moisture of the single calibrated set (what a plain simulation of the soil does).
//! 2. The steady window and outliers come from [`crate::stats`] (rolling-median band, Hampel filter);
//!    the window is cut into segments of `segment_s` (1 s) and every comparison is made on segment
//!    means, which are close to independent (clods and sensor noise decorrelate within a segment).
//! 3. Each effect but vibration is a one-parameter term added to P₀ (time-offset: a shift of P₀);
//!    its parameter is fitted by least squares on training folds and scored on the held-out fold:
//!    leave-one-run-out with three runs or more, else five contiguous blocks.
//! 4. An effect is *significant* when its AIC beats the baseline's by at least `aic_threshold` on all
//!    segments and its held-out squared-error reduction has a paired t of at least `t_threshold`.
//!    The verdict is the significant effect with the best ΔAIC; vibration, which leaves
//!    segment means alone, is judged on the residual's spectrum (a narrow peak standing
//!    `vibration_ratio` times above its local background) when no other effect is significant.
//! 5. The gain is measured on held-out samples: RMSE and mean relative error of the means before
//!    and after the extension, with 95 % confidence intervals over the folds.
//! 6. After the verdict, the held-out segment residual's mean square is compared with half the mean
//!    square of its differences between neighbouring segments (von Neumann's ratio: about 1 for
//!    noise); above `unexplained_ratio`, structure is left that the library does not explain.

use crate::conditions::{self, RunConditions};
use crate::effects::{Effect, NOMINAL_DENSITY};
use crate::stats;
use crate::surrogate::Surrogate;
use anyhow::{bail, Result};
use serde::Serialize;
use std::path::Path;

/// Settings of a diagnosis.
#[derive(Clone, Debug)]
pub struct Options {
    /// Moisture of the simulation's parameter set, % wet basis (default: the surrogate's).
    pub sim_moisture_pct_wet: Option<f64>,
    /// Segment length, s.
    pub segment_s: f64,
    /// ΔAIC an effect must reach.
    pub aic_threshold: f64,
    /// Held-out paired t an effect must reach.
    pub t_threshold: f64,
    /// Spectral peak-to-background ratio that names a vibration.
    pub vibration_ratio: f64,
    /// Structure ratio of the held-out residual (see `structure_ratio`) beyond which it is unexplained.
    pub unexplained_ratio: f64,
    /// Only these runs (empty: all).
    pub runs: Vec<String>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            sim_moisture_pct_wet: None,
            segment_s: 1.0,
            aic_threshold: 10.0,
            t_threshold: 3.0,
            vibration_ratio: 3.0,
            unexplained_ratio: 3.0,
            runs: Vec::new(),
        }
    }
}

/// The effects fitted as a linear term on P₀, in this order.
const LINEAR: [Effect; 6] = [
    Effect::Speed,
    Effect::Depth,
    Effect::Moisture,
    Effect::DensityGradient,
    Effect::ThermalDrift,
    Effect::GainError,
];

/// Index of the moisture effect in [`LINEAR`].
const MOISTURE: usize = 2;

/// ΔAIC within which two explanations are indistinguishable on this campaign.
const TIE_AIC: f64 = 10.0;

/// Largest neighbouring-segment correlation credited when widening the tie band (at most 9×).
const MAX_SEGMENT_RHO: f64 = 0.8;

/// Lags tried for the time offset, s (± this, in steps of `LAG_STEP_S`).
const MAX_LAG_S: f64 = 1.5;
const LAG_STEP_S: f64 = 0.01;

/// A run made ready for the diagnosis.
struct Prepared {
    run_id: String,
    time: Vec<f64>,
    measured: Vec<f64>,
    p0: Vec<f64>,
    /// Regressor of each [`LINEAR`] effect, per sample.
    z: [Vec<f64>; 6],
    /// Samples used: in the steady window, finite, not outliers.
    ok: Vec<bool>,
    /// Segments as index ranges.
    segments: Vec<Segment>,
    rate_hz: f64,
    /// Mean moisture departure from the set, per sample (NaN without readings).
    moisture_dep: Vec<f64>,
    rho0: f64,
    covariates: Vec<(&'static str, &'static str, Vec<f64>)>,
}

/// A segment of a run: its sample range and the samples used in it.
struct Segment {
    a: usize,
    b: usize,
    idx: Vec<usize>,
}

/// One segment's means.
#[derive(Clone, Copy, Debug)]
struct Seg {
    run: usize,
    /// Mean residual measured − P₀.
    r: f64,
    /// Means of the linear regressors.
    z: [f64; 6],
}

/// One candidate's result.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// Effect name.
    pub effect: String,
    /// Fitted magnitude (on all data) in `unit`.
    pub magnitude: f64,
    /// Unit of the magnitude.
    pub unit: String,
    /// Held-out squared-error reduction against the baseline, fraction (1 = all explained).
    pub score: f64,
    /// AIC of the baseline minus AIC of the extended model, on all segments.
    pub delta_aic: f64,
    /// Paired t of the held-out squared-error reduction.
    pub heldout_t: f64,
    /// Whether it clears both thresholds.
    pub significant: bool,
    /// What supports or contradicts it, in words.
    pub evidence: String,
}

/// The verdict.
#[derive(Clone, Debug, Serialize)]
pub struct Verdict {
    /// An effect name or `none`.
    pub effect: String,
    /// Its magnitude (absent for `none`).
    pub magnitude: Option<f64>,
    /// Unit of the magnitude.
    pub unit: String,
    /// A second parameter where the effect has one (vibration: frequency in Hz).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frequency_hz: Option<f64>,
    /// What the extension does.
    pub extension: String,
    /// Other significant effects within 10 AIC units of the verdict: this campaign cannot tell them
    /// apart from it (a spread of depths, speeds and moistures can).
    pub alternatives: Vec<String>,
    /// The residual after the verdict is larger than noise explains.
    pub unexplained: bool,
    /// Structure ratio of the held-out segment residual after the verdict (≈ 1 for noise).
    pub unexplained_ratio: f64,
    /// One sentence.
    pub summary: String,
}

/// A value with its 95 % confidence interval over folds.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Interval {
    /// Mean over folds.
    pub value: f64,
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

/// Held-out error before and after the extension.
#[derive(Clone, Debug, Serialize)]
pub struct Gain {
    /// Held-out RMSE of the draft before, N.
    pub rmse_before_n: f64,
    /// After, N.
    pub rmse_after_n: f64,
    /// Mean relative error of the run means before, %.
    pub mean_rel_error_before_pct: f64,
    /// After, %.
    pub mean_rel_error_after_pct: f64,
    /// RMSE before over folds, N.
    pub rmse_before_ci: Interval,
    /// RMSE after over folds, N.
    pub rmse_after_ci: Interval,
    /// Mean relative error before over folds, %.
    pub mean_rel_error_before_ci: Interval,
    /// After, %.
    pub mean_rel_error_after_ci: Interval,
    /// How the folds were made.
    pub folds: String,
}

/// A residual trend against a covariate.
#[derive(Clone, Debug, Serialize)]
pub struct Trend {
    /// Covariate name.
    pub covariate: String,
    /// Its unit.
    pub unit: String,
    /// Slope of the segment residual, N per unit.
    pub slope: f64,
    /// Standard error of the slope.
    pub slope_se: f64,
    /// p of the slope against zero.
    pub p: f64,
}

/// What the simulation gets wrong, before any effect.
#[derive(Clone, Debug, Serialize)]
pub struct Shortfall {
    /// Mean residual (measured − predicted) over segments, N, with its 95 % CI (over the runs'
    /// means with two runs or more: segments of a run are not independent).
    pub bias_n: Interval,
    /// Relative bias, % of the measured mean.
    pub bias_pct: f64,
    /// Residual trends against each covariate.
    pub trends: Vec<Trend>,
    /// Standard deviation of the measured segment means, N.
    pub measured_spread_n: f64,
    /// Standard deviation of the predicted segment means, N.
    pub predicted_spread_n: f64,
    /// Highest spectral peak of the residual over its local background (ratio) and its frequency.
    pub spectral_peak_ratio: f64,
    /// Frequency of that peak, Hz.
    pub spectral_peak_hz: f64,
}

/// The whole diagnosis (`--json`).
#[derive(Clone, Debug, Serialize)]
pub struct Diagnosis {
    /// The campaign file.
    pub campaign: String,
    /// Runs used.
    pub runs: Vec<String>,
    /// Moisture of the simulation's set, % wet basis.
    pub sim_moisture_pct_wet: f64,
    /// The surrogate's source.
    pub surrogate_source: String,
    /// Segments used.
    pub segments: usize,
    /// The verdict.
    pub verdict: Verdict,
    /// Every candidate, best first.
    pub candidates: Vec<Candidate>,
    /// The gain of the extension (all zero change for `none`).
    pub gain: Gain,
    /// What is wrong before the extension.
    pub shortfall: Shortfall,
    /// Per-run series for the report (decimated).
    #[serde(skip)]
    pub series: Vec<RunSeries>,
}

/// Per-run series for figures.
#[derive(Clone, Debug)]
pub struct RunSeries {
    /// Run id.
    pub run_id: String,
    /// Segment mid times, s.
    pub t: Vec<f64>,
    /// Measured segment means, N.
    pub measured: Vec<f64>,
    /// Baseline prediction, N.
    pub before: Vec<f64>,
    /// Extended prediction (or corrected measurement mapped onto it), N.
    pub after: Vec<f64>,
}

impl Gain {
    /// One line: held-out RMSE with its interval and mean relative error, before → after.
    pub fn describe(&self) -> String {
        let ci = |i: &Interval| format!("[{:.1}, {:.1}]", i.lo, i.hi);
        format!(
            "held-out RMSE {:.1} N {} → {:.1} N {}; mean relative error {:.2} % → {:.2} %",
            self.rmse_before_n,
            ci(&self.rmse_before_ci),
            self.rmse_after_n,
            ci(&self.rmse_after_ci),
            self.mean_rel_error_before_pct,
            self.mean_rel_error_after_pct
        )
    }
}

fn mean_of(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Bulk density at the surface from the run's cores `(position, depth, value)`: the straight line
/// through them extrapolated to zero depth when they span two depths or more (a gradient's cores
/// all lie below the surface), the shallowest core's value otherwise, nominal without cores.
fn surface_density(cores: &[(f64, f64, f64)]) -> f64 {
    let ok: Vec<(f64, f64)> = cores
        .iter()
        .filter(|c| c.1.is_finite() && c.2.is_finite())
        .map(|c| (c.1, c.2))
        .collect();
    let n = ok.len() as f64;
    let (zm, vm) = (
        ok.iter().map(|c| c.0).sum::<f64>() / n,
        ok.iter().map(|c| c.1).sum::<f64>() / n,
    );
    let sxx: f64 = ok.iter().map(|c| (c.0 - zm).powi(2)).sum();
    let sxy: f64 = ok.iter().map(|c| (c.0 - zm) * (c.1 - vm)).sum();
    // Depths a millimetre apart or less are one depth.
    if sxx > 1e-6 * n {
        return vm - sxy / sxx * zm;
    }
    ok.iter()
        .min_by(|x, y| x.0.total_cmp(&y.0))
        .map_or(NOMINAL_DENSITY, |c| c.1)
}

/// Prepares one run: baseline, regressors, window, outliers, segments.
fn prepare(c: &RunConditions, s: &Surrogate, m_set: f64, segment_s: f64) -> Result<Option<Prepared>> {
    let n = c.time.len();
    if c.draft.len() != n || n == 0 {
        bail!("run `{}`: no measured draft", c.run_id);
    }
    let p0: Vec<f64> = (0..n).map(|i| s.predict(c.speed[i], c.depth[i], m_set)).collect();
    let Some((a, b)) = stats::steady_window(&c.time, &c.draft, &stats::SteadyRule::default()) else {
        return Ok(None);
    };
    // Only impact spikes are outliers (the default k = 8): a tighter rule clips the clods' upper
    // tail and biases segment means low in proportion to the draft, which reads as a gain error.
    let out = stats::hampel(&c.draft[a..b], &stats::HampelRule::default()).flags;
    // Tare at the run's start: the temperature the firmware zeroed at (the first reading if the
    // first half second has none; a run without any gives the thermal term nothing to fit).
    let t0 = c.time[0];
    let tare_t = stats::median(
        &c.time
            .iter()
            .zip(&c.bridge_temp)
            .filter(|(t, _)| **t - t0 < 0.5)
            .map(|(_, v)| *v)
            .collect::<Vec<f64>>(),
    );
    let tare_t = if tare_t.is_finite() {
        tare_t
    } else {
        c.bridge_temp
            .iter()
            .copied()
            .find(|v| v.is_finite())
            .unwrap_or(f64::NAN)
    };
    let thermal: Vec<f64> = if tare_t.is_finite() {
        c.bridge_temp.iter().map(|t| t - tare_t).collect()
    } else {
        vec![0.0; n]
    };
    let rho0 = surface_density(&c.bulk_density);
    let has_m = c.moisture_pct_wet.iter().any(|m| m.is_finite());
    let z_m: Vec<f64> = (0..n)
        .map(|i| {
            if has_m {
                s.predict(c.speed[i], c.depth[i], c.moisture_pct_wet[i]) - p0[i]
            } else {
                0.0
            }
        })
        .collect();
    let z = [
        c.speed.iter().map(|v| v * v).collect(),
        (0..n).map(|i| s.d_depth(c.speed[i], c.depth[i], m_set)).collect(),
        z_m,
        (0..n).map(|i| p0[i] * c.depth[i] / (2.0 * rho0)).collect(),
        thermal,
        p0.clone(),
    ];
    // A sample is usable with its draft, baseline and every regressor: a lost frame B (NaN
    // temperature) costs its sample, not its segment.
    let mut ok = vec![false; n];
    for i in a..b {
        ok[i] = c.draft[i].is_finite() && !out[i - a] && p0[i].is_finite() && z.iter().all(|zj| zj[i].is_finite());
    }
    let rate = if c.rate_hz.is_finite() && c.rate_hz > 0.0 {
        c.rate_hz
    } else {
        1.0 / stats::sample_interval(&c.time).unwrap_or(1.0)
    };
    // Segments with at least half their samples usable; every later pass (fits, lags, folds,
    // trends, figures) walks this one list.
    let mut segments = Vec::new();
    let len = (segment_s * rate).round().max(2.0) as usize;
    let mut i = a;
    while b.saturating_sub(i) >= len {
        let idx: Vec<usize> = (i..i + len).filter(|&k| ok[k]).collect();
        if idx.len() * 2 >= len {
            segments.push(Segment { a: i, b: i + len, idx });
        }
        i += len;
    }
    let moisture_dep = c.moisture_pct_wet.iter().map(|m| m - m_set).collect();
    let covariates = vec![
        ("speed", "m/s", c.speed.clone()),
        ("depth", "m", c.depth.clone()),
        ("moisture", "% wb", c.moisture_pct_wet.clone()),
        ("bridge_temp", "degC", c.bridge_temp.clone()),
        ("position", "m", c.position.clone()),
        ("time", "s", c.time.clone()),
    ];
    Ok(Some(Prepared {
        run_id: c.run_id.clone(),
        time: c.time.clone(),
        measured: c.draft.clone(),
        p0,
        z,
        ok,
        segments,
        rate_hz: rate,
        moisture_dep,
        rho0,
        covariates,
    }))
}

fn segments_of(runs: &[Prepared]) -> Vec<Seg> {
    let mut out = Vec::new();
    for (k, p) in runs.iter().enumerate() {
        for sg in &p.segments {
            let idx = &sg.idx;
            let res: Vec<f64> = idx.iter().map(|&i| p.measured[i] - p.p0[i]).collect();
            let mut z = [0.0; 6];
            for (j, zj) in z.iter_mut().enumerate() {
                *zj = mean_of(idx.iter().map(|&i| p.z[j][i]));
            }
            out.push(Seg {
                run: k,
                r: mean_of(res.iter().copied()),
                z,
            });
        }
    }
    out
}

/// Fold of each segment: its run (≥ 3 runs) or one of five contiguous blocks.
fn folds(segs: &[Seg], runs: usize) -> (Vec<usize>, usize, String) {
    if runs >= 3 {
        (
            segs.iter().map(|s| s.run).collect(),
            runs,
            format!("leave-one-run-out over {runs} runs"),
        )
    } else {
        let k = 5.min(segs.len().max(1));
        (
            (0..segs.len()).map(|i| i * k / segs.len().max(1)).collect(),
            k,
            format!("{k} contiguous blocks of segments (fewer than three runs)"),
        )
    }
}

/// Least squares through the origin: θ = Σ z r / Σ z².
fn slope(pairs: impl Iterator<Item = (f64, f64)>) -> f64 {
    let (mut zr, mut zz) = (0.0, 0.0);
    for (z, r) in pairs {
        zr += z * r;
        zz += z * z;
    }
    if zz > 0.0 {
        zr / zz
    } else {
        0.0
    }
}

/// Shifted baseline per segment for each lag: `zlag[l][s]` = mean over the segment of P₀(t − τ_l) − P₀(t).
fn lag_regressors(runs: &[Prepared], lags: &[f64]) -> Vec<Vec<f64>> {
    let mut out = vec![Vec::new(); lags.len()];
    for p in runs {
        for sg in &p.segments {
            for (l, &tau) in lags.iter().enumerate() {
                let z = mean_of(
                    sg.idx
                        .iter()
                        .map(|&i| conditions::interp(&p.time, &p.p0, p.time[i] - tau) - p.p0[i]),
                );
                out[l].push(z);
            }
        }
    }
    out
}

/// Held-out residuals of a candidate: for each fold, the parameter fitted on the others.
struct HeldOut {
    pred: Vec<f64>,
    params: Vec<f64>,
}

fn held_out_linear(segs: &[Seg], fold: &[usize], nf: usize, j: usize) -> HeldOut {
    let mut pred = vec![0.0; segs.len()];
    let mut params = vec![0.0; nf];
    for (f, param) in params.iter_mut().enumerate() {
        let th = slope(
            segs.iter()
                .zip(fold)
                .filter(|(_, &g)| g != f)
                .map(|(s, _)| (s.z[j], s.r)),
        );
        *param = th;
        for (i, s) in segs.iter().enumerate() {
            if fold[i] == f {
                pred[i] = th * s.z[j];
            }
        }
    }
    HeldOut { pred, params }
}

fn best_lag(segs: &[Seg], zlag: &[Vec<f64>], keep: impl Fn(usize) -> bool) -> usize {
    let mut best = (f64::INFINITY, zlag.len() / 2);
    for (l, z) in zlag.iter().enumerate() {
        let sse: f64 = segs
            .iter()
            .enumerate()
            .filter(|(i, _)| keep(*i))
            .map(|(i, s)| (s.r - z[i]).powi(2))
            .sum();
        if sse < best.0 {
            best = (sse, l);
        }
    }
    best.1
}

fn held_out_lag(segs: &[Seg], fold: &[usize], nf: usize, zlag: &[Vec<f64>]) -> HeldOut {
    let mut pred = vec![0.0; segs.len()];
    let mut params = vec![0.0; nf];
    for (f, param) in params.iter_mut().enumerate() {
        let l = best_lag(segs, zlag, |i| fold[i] != f);
        *param = l as f64;
        for i in 0..segs.len() {
            if fold[i] == f {
                pred[i] = zlag[l][i];
            }
        }
    }
    HeldOut { pred, params }
}

/// ΔAIC (Gaussian, segment level) and held-out paired t of a candidate.
fn score(segs: &[Seg], fitted_all: &[f64], held: &[f64], k: f64) -> (f64, f64, f64) {
    let n = segs.len() as f64;
    let sse0: f64 = segs.iter().map(|s| s.r * s.r).sum();
    let sse1: f64 = segs.iter().zip(fitted_all).map(|(s, f)| (s.r - f).powi(2)).sum();
    let aic = |sse: f64, k: f64| n * (sse.max(1e-300) / n).ln() + 2.0 * k;
    let delta_aic = aic(sse0, 0.0) - aic(sse1, k);
    let d: Vec<f64> = segs
        .iter()
        .zip(held)
        .map(|(s, h)| s.r * s.r - (s.r - h).powi(2))
        .collect();
    let md = mean_of(d.iter().copied());
    let sd = (d.iter().map(|x| (x - md).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    let t = if sd > 0.0 { md / (sd / n.sqrt()) } else { 0.0 };
    let sse_held: f64 = segs.iter().zip(held).map(|(s, h)| (s.r - h).powi(2)).sum();
    let frac = if sse0 > 0.0 { 1.0 - sse_held / sse0 } else { 0.0 };
    (delta_aic, t, frac)
}

/// The residual spectrum: average Welch PSD over runs, its peak over a running-median background.
struct Spectrum {
    ratio: f64,
    freq_hz: f64,
    amplitude_n: f64,
    bandwidth_hz: f64,
}

fn residual_spectrum(runs: &[Prepared]) -> Spectrum {
    let none = Spectrum {
        ratio: 0.0,
        freq_hz: f64::NAN,
        amplitude_n: 0.0,
        bandwidth_hz: f64::NAN,
    };
    let Some(fs) = runs.first().map(|p| p.rate_hz) else {
        return none;
    };
    let seg = 512usize;
    let mut acc: Option<(Vec<f64>, Vec<f64>)> = None;
    let mut count = 0.0;
    for p in runs {
        let Some(a) = p.segments.first().map(|s| s.a) else {
            continue;
        };
        let b = p.segments.last().map_or(a, |s| s.b);
        // Outliers and lost samples become the baseline (zero residual) so segments stay usable.
        let res: Vec<f64> = (a..b)
            .map(|i| if p.ok[i] { p.measured[i] - p.p0[i] } else { f64::NAN })
            .collect();
        let med = stats::median(&res);
        let res: Vec<f64> = res.iter().map(|v| if v.is_finite() { *v } else { med }).collect();
        if res.len() < seg {
            continue;
        }
        let psd = stats::welch_psd(&res, fs, seg);
        match &mut acc {
            None => acc = Some((psd.freq_hz.clone(), psd.power.clone())),
            Some((_, pw)) if pw.len() == psd.power.len() => {
                for (a, b) in pw.iter_mut().zip(&psd.power) {
                    *a += b;
                }
            }
            _ => continue,
        }
        count += 1.0;
    }
    let Some((freq, mut power)) = acc else { return none };
    for v in &mut power {
        *v /= count;
    }
    let df = freq.get(1).map_or(1.0, |f| f - freq[0]);
    // A peak must stand above the spectrum on both sides: its mean power over ±1 Hz against the
    // larger of the mean powers 3–6 Hz below and 3–6 Hz above (a sloping clod spectrum has no such
    // peak). Its power is the excess over the line between the two sides, within ±3 Hz.
    let bins = |hz: f64| ((hz / df).round() as usize).max(1);
    let (w, near, far) = (bins(1.0), bins(3.0), bins(6.0));
    let side = |a: usize, b: usize| mean_of(power[a..b].iter().copied());
    let lo = far.max(bins(2.0));
    let hi = (((0.45 * fs) / df).floor() as usize).min(power.len().saturating_sub(far + 1));
    let mut best = (0.0, 0usize, 0.0, 0.0);
    for i in lo..hi {
        let (l, r) = (side(i - far, i - near), side(i + near + 1, i + far + 1));
        let ratio = mean_of(power[i - w..=i + w].iter().copied()) / l.max(r);
        if ratio.is_finite() && ratio > best.0 {
            best = (ratio, i, l, r);
        }
    }
    if best.0 <= 0.0 {
        return none;
    }
    let (k, l, r) = (best.1, best.2, best.3);
    let (a, b) = (k - near, k + near);
    let line = |i: usize| l + (r - l) * (i - a) as f64 / (b - a) as f64;
    let excess: f64 = (a..=b).map(|i| (power[i] - line(i)).max(0.0)).sum::<f64>() * df;
    let above = (a..=b).filter(|&i| power[i] > 2.0 * line(i)).count().max(1);
    Spectrum {
        ratio: best.0,
        freq_hz: freq[k],
        amplitude_n: excess.sqrt(),
        bandwidth_hz: above as f64 * df,
    }
}

/// A zero-phase notch (RBJ biquad, run forward and backward) at `f0` with bandwidth `bw`.
fn notch(x: &[f64], fs: f64, f0: f64, bw: f64) -> Vec<f64> {
    let w0 = 2.0 * std::f64::consts::PI * f0 / fs;
    let q = (f0 / bw.max(0.5)).max(0.5);
    let alpha = w0.sin() / (2.0 * q);
    let a0 = 1.0 + alpha;
    let (b0, b1, b2) = (1.0 / a0, -2.0 * w0.cos() / a0, 1.0 / a0);
    let (a1, a2) = (-2.0 * w0.cos() / a0, (1.0 - alpha) / a0);
    let run = |input: &[f64]| -> Vec<f64> {
        let (mut x1, mut x2, mut y1, mut y2) = (input[0], input[0], input[0], input[0]);
        input
            .iter()
            .map(|&x0| {
                let y0 = b0 * x0 + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2;
                (x2, x1, y2, y1) = (x1, x0, y1, y0);
                y0
            })
            .collect()
    };
    if x.is_empty() {
        return Vec::new();
    }
    let mut y = run(x);
    y.reverse();
    let mut y = run(&y);
    y.reverse();
    y
}

fn interval(v: &[f64]) -> Interval {
    let ci = stats::mean_ci(v, 0.95);
    Interval {
        value: ci.mean,
        lo: ci.lo,
        hi: ci.hi,
    }
}

/// Corrected measurement and prediction of one run under the verdict, per sample.
fn extended(p: &Prepared, effect: Option<Effect>, theta: f64, spec: &Spectrum) -> (Vec<f64>, Vec<f64>) {
    let mut meas = p.measured.clone();
    let mut pred = p.p0.clone();
    match effect {
        None => {}
        Some(Effect::GainError) => meas.iter_mut().for_each(|m| *m /= 1.0 + theta),
        Some(Effect::ThermalDrift) => {
            for (m, z) in meas.iter_mut().zip(&p.z[4]) {
                *m -= theta * z;
            }
        }
        Some(Effect::TimeOffset) => {
            pred = p
                .time
                .iter()
                .map(|&t| conditions::interp(&p.time, &p.p0, t - theta))
                .collect();
        }
        Some(Effect::Vibration) => {
            let filled: Vec<f64> = meas
                .iter()
                .zip(&p.p0)
                .map(|(m, q)| if m.is_finite() { *m } else { *q })
                .collect();
            let f = notch(&filled, p.rate_hz, spec.freq_hz, spec.bandwidth_hz);
            for (m, v) in meas.iter_mut().zip(f) {
                if m.is_finite() {
                    *m = v;
                }
            }
        }
        Some(e) => {
            let j = LINEAR.iter().position(|x| *x == e).unwrap_or(0);
            for (q, z) in pred.iter_mut().zip(&p.z[j]) {
                *q += theta * z;
            }
        }
    }
    (meas, pred)
}

/// RMSE and relative error of the means over the `used` samples of one run.
fn errors(used: &[bool], meas: &[f64], pred: &[f64]) -> (f64, f64) {
    let idx: Vec<usize> = (0..meas.len()).filter(|&i| used[i] && meas[i].is_finite()).collect();
    let res: Vec<f64> = idx.iter().map(|&i| meas[i] - pred[i]).collect();
    let mm = mean_of(idx.iter().map(|&i| meas[i]));
    let mp = mean_of(idx.iter().map(|&i| pred[i]));
    (stats::rmse(&res), 100.0 * (mp - mm).abs() / mm.abs())
}

/// Diagnoses a campaign file against a surrogate.
pub fn diagnose(campaign: &Path, surrogate: &Surrogate, opts: &Options) -> Result<Diagnosis> {
    let mut ids = conditions::runs(campaign)?;
    if !opts.runs.is_empty() {
        for r in &opts.runs {
            if !ids.contains(r) {
                bail!("{}: no run `{r}` (runs: {})", campaign.display(), ids.join(", "));
            }
        }
        ids = opts.runs.clone();
    }
    let m_set = opts
        .sim_moisture_pct_wet
        .unwrap_or(surrogate.calibrated_moisture_pct_wet);
    let mut runs = Vec::new();
    for id in &ids {
        let c = conditions::read(campaign, id)?;
        if let Some(p) = prepare(&c, surrogate, m_set, opts.segment_s)? {
            runs.push(p);
        }
    }
    if runs.is_empty() {
        bail!("{}: no run with a steady window to diagnose", campaign.display());
    }
    let segs = segments_of(&runs);
    if segs.len() < 5 {
        bail!(
            "{}: only {} usable segments; runs too short",
            campaign.display(),
            segs.len()
        );
    }
    let (fold, nf, fold_text) = folds(&segs, runs.len());

    let mut cands = Vec::new();
    let mut thetas = Vec::new();
    // Moisture is also tried as the moisture model stands (factor 1, nothing fitted): when that
    // predicts as well, it is the better explanation — a span error fitted to a bias is not.
    let mut moisture_fixed = false;
    for (j, e) in LINEAR.iter().enumerate() {
        let mut th = slope(segs.iter().map(|s| (s.z[j], s.r)));
        let fitted: Vec<f64> = segs.iter().map(|s| th * s.z[j]).collect();
        let ho = held_out_linear(&segs, &fold, nf, j);
        let (mut da, mut t, mut frac) = score(&segs, &fitted, &ho.pred, 1.0);
        if *e == Effect::Moisture {
            let z: Vec<f64> = segs.iter().map(|s| s.z[j]).collect();
            let (da1, t1, frac1) = score(&segs, &z, &z, 0.0);
            if da1 >= da {
                (da, t, frac, th, moisture_fixed) = (da1, t1, frac1, 1.0, true);
            }
        }
        let spread = ho.params.iter().map(|p| (p - th).abs()).fold(0.0, f64::max);
        let (magnitude, evidence) = match e {
            Effect::Moisture => {
                let dep = mean_of(runs.iter().flat_map(|p| {
                    (0..p.time.len())
                        .filter(|&i| p.ok[i])
                        .map(|i| p.moisture_dep[i])
                        .collect::<Vec<_>>()
                }));
                if dep.is_finite() {
                    (
                        th * dep,
                        format!(
                            "logged moisture departs {dep:.2} % from the {m_set} % set; {}",
                            if moisture_fixed {
                                "the moisture model's draft change, as it stands, explains the residual".to_string()
                            } else {
                                format!("the moisture model's draft change fits with factor {th:.2} (1 = as it stands)")
                            }
                        ),
                    )
                } else {
                    (f64::NAN, "no moisture readings in the runs".to_string())
                }
            }
            Effect::DensityGradient => {
                let rho0 = runs[0].rho0;
                (
                    th,
                    format!("surface density {rho0} kg/m³; fold estimates within ±{spread:.0} kg/m⁴"),
                )
            }
            Effect::GainError => (100.0 * th, format!("fold estimates within ±{:.2} %", 100.0 * spread)),
            _ => (
                th,
                format!("fold estimates within ±{spread:.4} {}", crate::svg::unit(e.unit())),
            ),
        };
        thetas.push(th);
        cands.push(Candidate {
            effect: e.name().into(),
            magnitude,
            unit: e.unit().into(),
            score: frac,
            delta_aic: da,
            heldout_t: t,
            significant: da >= opts.aic_threshold && t >= opts.t_threshold && frac > 0.0,
            evidence,
        });
    }
    // Time offset: a shift of the baseline, searched over a grid of lags.
    let nl = (2.0 * MAX_LAG_S / LAG_STEP_S).round() as usize + 1;
    let lags: Vec<f64> = (0..nl).map(|l| -MAX_LAG_S + l as f64 * LAG_STEP_S).collect();
    let zlag = lag_regressors(&runs, &lags);
    let (tau, tau_index) = if zlag.iter().all(|z| z.len() == segs.len()) {
        let l = best_lag(&segs, &zlag, |_| true);
        let ho = held_out_lag(&segs, &fold, nf, &zlag);
        let (da, t, frac) = score(&segs, &zlag[l], &ho.pred, 2.0);
        let spread = ho
            .params
            .iter()
            .map(|&q| (lags[q as usize] - lags[l]).abs())
            .fold(0.0, f64::max);
        cands.push(Candidate {
            effect: Effect::TimeOffset.name().into(),
            magnitude: lags[l],
            unit: Effect::TimeOffset.unit().into(),
            score: frac,
            delta_aic: da,
            heldout_t: t,
            significant: da >= opts.aic_threshold && t >= opts.t_threshold && frac > 0.0,
            evidence: format!("lag searched over ±{MAX_LAG_S} s; fold estimates within ±{spread:.2} s"),
        });
        (lags[l], l)
    } else {
        (0.0, 0)
    };
    thetas.push(tau);
    let spec = residual_spectrum(&runs);
    cands.push(Candidate {
        effect: Effect::Vibration.name().into(),
        magnitude: spec.amplitude_n,
        unit: Effect::Vibration.unit().into(),
        score: spec.ratio,
        delta_aic: f64::NAN,
        heldout_t: f64::NAN,
        significant: spec.ratio >= opts.vibration_ratio,
        evidence: format!(
            "residual spectrum peaks {:.1}× above its background at {:.1} Hz ({:.1} Hz wide); judged on the \
             spectrum, not on segment means",
            spec.ratio, spec.freq_hz, spec.bandwidth_hz
        ),
    });

    // The verdict: the significant mean effect with the best ΔAIC, else vibration. The moisture model
    // as it stands, when significant and within the tie band of the best, wins over fitted terms: it
    // predicted the residual from the logged moisture, the others were fitted to it.
    let mut best_mean = cands
        .iter()
        .enumerate()
        .filter(|(_, c)| c.significant && c.effect != Effect::Vibration.name())
        .max_by(|a, b| a.1.delta_aic.total_cmp(&b.1.delta_aic))
        .map(|(i, _)| i);
    // Segment residuals are correlated (soil heterogeneity spans several segments), so ΔAIC summed
    // over segments overstates how well two close explanations are told apart: the tie band is
    // TIE_AIC widened by n / n_eff = (1 + ρ)/(1 − ρ), ρ the within-run lag-1 correlation of the best
    // explanation's segment residual.
    let tie = best_mean
        .and_then(|b| {
            let fitted: Vec<f64> = if b < LINEAR.len() {
                segs.iter().map(|s| thetas[b] * s.z[b]).collect()
            } else {
                zlag.get(tau_index)?.clone()
            };
            (fitted.len() == segs.len()).then(|| {
                let resid: Vec<f64> = segs.iter().zip(&fitted).map(|(s, f)| s.r - f).collect();
                let rho = within_run_lag1(&segs, &resid).clamp(0.0, MAX_SEGMENT_RHO);
                TIE_AIC * (1.0 + rho) / (1.0 - rho)
            })
        })
        .unwrap_or(TIE_AIC);
    if let Some(b) = best_mean {
        let m = &cands[MOISTURE];
        if moisture_fixed && m.significant && cands[b].delta_aic - m.delta_aic <= tie {
            best_mean = Some(MOISTURE);
        }
    }
    let alternatives: Vec<String> = best_mean
        .map(|b| {
            cands
                .iter()
                .enumerate()
                .filter(|(i, c)| *i != b && c.significant && (cands[b].delta_aic - c.delta_aic).abs() <= tie)
                .map(|(_, c)| c.effect.clone())
                .collect()
        })
        .unwrap_or_default();
    let chosen: Option<(Effect, f64)> = match best_mean {
        Some(i) => {
            let e: Effect = cands[i].effect.parse().map_err(anyhow::Error::msg)?;
            Some((e, thetas[i]))
        }
        None if cands.last().is_some_and(|c| c.significant) => Some((Effect::Vibration, spec.amplitude_n)),
        None => None,
    };

    // Gain on held-out folds (parameters from the other folds).
    let mut before = (Vec::new(), Vec::new());
    let mut after = (Vec::new(), Vec::new());
    let mut series = Vec::new();
    for f in 0..nf {
        let train: Vec<Seg> = segs
            .iter()
            .zip(&fold)
            .filter(|(_, &g)| g != f)
            .map(|(s, _)| *s)
            .collect();
        let theta = match chosen {
            Some((Effect::TimeOffset, _)) => {
                let keep: Vec<usize> = (0..segs.len()).filter(|&i| fold[i] != f).collect();
                let sub: Vec<Vec<f64>> = zlag.iter().map(|z| keep.iter().map(|&i| z[i]).collect()).collect();
                lags[best_lag(&train, &sub, |_| true)]
            }
            Some((Effect::Vibration, a)) => a,
            Some((Effect::Moisture, _)) if moisture_fixed => 1.0,
            Some((e, _)) => {
                let j = LINEAR.iter().position(|x| *x == e).unwrap_or(0);
                slope(train.iter().map(|s| (s.z[j], s.r)))
            }
            None => 0.0,
        };
        // The held-out samples of this fold: a whole run, or the segments of a block.
        let mut fold_b = Vec::new();
        let mut fold_a = Vec::new();
        for (k, p) in runs.iter().enumerate() {
            let mask: Vec<bool> = if runs.len() >= 3 {
                vec![k == f; p.time.len()]
            } else {
                let mut m = vec![false; p.time.len()];
                let si = segs.iter().enumerate().filter(|(_, s)| s.run == k).map(|(i, _)| i);
                for (sg, i) in p.segments.iter().zip(si) {
                    if fold[i] == f {
                        m[sg.a..sg.b].iter_mut().for_each(|v| *v = true);
                    }
                }
                m
            };
            if !mask.iter().any(|v| *v) {
                continue;
            }
            let used: Vec<bool> = p.ok.iter().zip(&mask).map(|(a, b)| *a && *b).collect();
            fold_b.push(errors(&used, &p.measured, &p.p0));
            let (m, q) = extended(p, chosen.map(|c| c.0), theta, &spec);
            fold_a.push(errors(&used, &m, &q));
        }
        let avg = |v: &[(f64, f64)], k: usize| mean_of(v.iter().map(|x| if k == 0 { x.0 } else { x.1 }));
        before.0.push(avg(&fold_b, 0));
        before.1.push(avg(&fold_b, 1));
        after.0.push(avg(&fold_a, 0));
        after.1.push(avg(&fold_a, 1));
    }
    // Per-run series (all-data parameters) for the report.
    let theta_all = chosen.map_or(0.0, |c| c.1);
    for p in &runs {
        let (m, q) = extended(p, chosen.map(|c| c.0), theta_all, &spec);
        let (mut t, mut me, mut b, mut a) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for sg in &p.segments {
            let idx = &sg.idx;
            t.push(0.5 * (p.time[sg.a] + p.time[sg.b - 1]));
            me.push(mean_of(idx.iter().map(|&i| p.measured[i])));
            b.push(mean_of(idx.iter().map(|&i| p.p0[i])));
            // For a corrected measurement, show the prediction moved by the correction instead.
            a.push(mean_of(idx.iter().map(|&i| q[i] + p.measured[i] - m[i])));
        }
        series.push(RunSeries {
            run_id: p.run_id.clone(),
            t,
            measured: me,
            before: b,
            after: a,
        });
    }

    // The residual left after the verdict, against noise.
    let resid_after: Vec<f64> = match chosen {
        Some((Effect::Vibration, _)) | None => segs.iter().map(|s| s.r).collect(),
        Some((Effect::TimeOffset, _)) => {
            let ho = held_out_lag(&segs, &fold, nf, &zlag);
            segs.iter().zip(&ho.pred).map(|(s, h)| s.r - h).collect()
        }
        Some((Effect::Moisture, _)) if moisture_fixed => segs.iter().map(|s| s.r - s.z[MOISTURE]).collect(),
        Some((e, _)) => {
            let j = LINEAR.iter().position(|x| *x == e).unwrap_or(0);
            let ho = held_out_linear(&segs, &fold, nf, j);
            segs.iter().zip(&ho.pred).map(|(s, h)| s.r - h).collect()
        }
    };
    let ratio = structure_ratio(&segs, &resid_after);
    let unexplained = ratio > opts.unexplained_ratio;

    let (verdict_effect, magnitude, unit, freq) = match chosen {
        None => ("none".to_string(), None, String::new(), None),
        Some((Effect::Vibration, _)) => (
            Effect::Vibration.name().to_string(),
            Some(spec.amplitude_n),
            Effect::Vibration.unit().to_string(),
            Some(spec.freq_hz),
        ),
        Some((e, _)) => {
            let c = cands
                .iter()
                .find(|c| c.effect == e.name())
                .map_or(f64::NAN, |c| c.magnitude);
            (e.name().to_string(), Some(c), e.unit().to_string(), None)
        }
    };
    let gain = Gain {
        rmse_before_n: mean_of(before.0.iter().copied()),
        rmse_after_n: mean_of(after.0.iter().copied()),
        mean_rel_error_before_pct: mean_of(before.1.iter().copied()),
        mean_rel_error_after_pct: mean_of(after.1.iter().copied()),
        rmse_before_ci: interval(&before.0),
        rmse_after_ci: interval(&after.0),
        mean_rel_error_before_ci: interval(&before.1),
        mean_rel_error_after_ci: interval(&after.1),
        folds: fold_text,
    };
    let summary = match chosen {
        None if unexplained => format!(
            "no effect of the library explains the residual, which keeps structure (von Neumann ratio {ratio:.1}, \
             about 1 for noise): unexplained"
        ),
        None => "the simulation agrees with the measurement within noise: none".to_string(),
        Some((e, _)) => format!(
            "{} ({:.4} {}): {}{}{}",
            e.name(),
            magnitude.unwrap_or(f64::NAN),
            unit,
            gain.describe(),
            if alternatives.is_empty() {
                String::new()
            } else {
                format!("; this campaign cannot tell it from {}", alternatives.join(", "))
            },
            if unexplained {
                "; a residual beyond noise remains unexplained"
            } else {
                ""
            }
        ),
    };
    cands.sort_by(|a, b| b.significant.cmp(&a.significant).then(b.score.total_cmp(&a.score)));
    let shortfall = shortfall(&runs, &segs, spec.ratio, spec.freq_hz);
    Ok(Diagnosis {
        campaign: campaign.display().to_string(),
        runs: runs.iter().map(|p| p.run_id.clone()).collect(),
        sim_moisture_pct_wet: m_set,
        surrogate_source: surrogate.provenance.source.clone(),
        segments: segs.len(),
        verdict: Verdict {
            effect: verdict_effect,
            magnitude,
            unit,
            frequency_hz: freq,
            extension: chosen.map_or_else(|| "none".to_string(), |c| c.0.extension().to_string()),
            alternatives,
            unexplained,
            unexplained_ratio: ratio,
            summary,
        },
        candidates: cands,
        gain,
        shortfall,
        series,
    })
}

/// The index range of each run's segments (segments come in run order).
fn run_spans(segs: &[Seg]) -> impl Iterator<Item = (usize, usize)> + '_ {
    let mut a = 0;
    std::iter::from_fn(move || {
        if a >= segs.len() {
            return None;
        }
        let b = (a..segs.len())
            .find(|&i| segs[i].run != segs[a].run)
            .unwrap_or(segs.len());
        let span = (a, b);
        a = b;
        Some(span)
    })
}

/// Lag-1 correlation of `resid` between neighbouring segments of the same run, each run's residual
/// centred on its own mean (so offsets between runs do not count as correlation); 0 when undefined.
fn within_run_lag1(segs: &[Seg], resid: &[f64]) -> f64 {
    let mut centred = resid.to_vec();
    for (a, b) in run_spans(segs) {
        let m = mean_of(resid[a..b].iter().copied());
        centred[a..b].iter_mut().for_each(|r| *r -= m);
    }
    let num: f64 = (1..segs.len())
        .filter(|&i| segs[i].run == segs[i - 1].run)
        .map(|i| centred[i] * centred[i - 1])
        .sum();
    let den: f64 = centred.iter().map(|r| r * r).sum();
    let rho = num / den;
    if rho.is_finite() {
        rho
    } else {
        0.0
    }
}

/// Mean square of the residual over half the mean square of its differences between neighbouring
/// segments of the same run (von Neumann): about 1 for noise, short-range heterogeneity included;
/// well above it when structure that changes slowly or between runs is left.
fn structure_ratio(segs: &[Seg], resid: &[f64]) -> f64 {
    let ms = mean_of(resid.iter().map(|r| r * r));
    let diffs = (1..segs.len())
        .filter(|&i| segs[i].run == segs[i - 1].run)
        .map(|i| 0.5 * (resid[i] - resid[i - 1]).powi(2));
    ms / mean_of(diffs)
}

/// The mean residual with its 95 % interval. Segments of one run correlate and runs differ by
/// offsets (moisture, say), so with two runs or more the interval is over the runs' mean residuals
/// (t with runs − 1 degrees of freedom); with one, over its segments corrected for autocorrelation.
fn bias_interval(segs: &[Seg]) -> Interval {
    let r: Vec<f64> = segs.iter().map(|s| s.r).collect();
    let run_means: Vec<f64> = run_spans(segs).map(|(a, b)| mean_of(r[a..b].iter().copied())).collect();
    let ci = if run_means.len() >= 2 {
        stats::mean_ci(&run_means, 0.95)
    } else {
        stats::mean_ci_autocorr(&r, 0.95)
    };
    Interval {
        // The mean over every segment, as the bias in % is.
        value: mean_of(r.iter().copied()),
        lo: ci.lo,
        hi: ci.hi,
    }
}

fn shortfall(runs: &[Prepared], segs: &[Seg], peak: f64, peak_hz: f64) -> Shortfall {
    let r: Vec<f64> = segs.iter().map(|s| s.r).collect();
    let bias = bias_interval(segs);
    let mut meas = Vec::new();
    let mut pred = Vec::new();
    let mut cov: Vec<Vec<f64>> = vec![Vec::new(); runs.first().map_or(0, |p| p.covariates.len())];
    for p in runs {
        for sg in &p.segments {
            let idx = &sg.idx;
            meas.push(mean_of(idx.iter().map(|&i| p.measured[i])));
            pred.push(mean_of(idx.iter().map(|&i| p.p0[i])));
            for (k, c) in p.covariates.iter().enumerate() {
                cov[k].push(mean_of(idx.iter().map(|&i| c.2[i])));
            }
        }
    }
    let trends = runs
        .first()
        .map(|p| {
            p.covariates
                .iter()
                .enumerate()
                .map(|(k, c)| {
                    // Segments in run order: neighbours and runs correlate, so the slope's
                    // standard error counts the autocorrelation of both sequences.
                    let f = stats::linear_fit_autocorr(&cov[k], &r);
                    Trend {
                        covariate: c.0.into(),
                        unit: c.1.into(),
                        slope: f.slope,
                        slope_se: f.slope_se,
                        p: f.p_slope,
                    }
                })
                .collect()
        })
        .unwrap_or_default();
    let spread = |v: &[f64]| stats::mean_ci(v, 0.95).std;
    let mm = mean_of(meas.iter().copied());
    Shortfall {
        bias_pct: 100.0 * bias.value / mm,
        bias_n: bias,
        trends,
        measured_spread_n: spread(&meas),
        predicted_spread_n: spread(&pred),
        spectral_peak_ratio: peak,
        spectral_peak_hz: peak_hz,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lost_temperature_readings_cost_their_samples_not_their_segments() {
        let s = crate::fieldcli::bundled_surrogate().unwrap();
        let n = 6000;
        let (speed, depth) = (vec![0.3; n], vec![0.07; n]);
        let draft: Vec<f64> = (0..n).map(|i| s.predict(0.3, 0.07, 9.56) + (i % 7) as f64).collect();
        let run = |bridge_temp: Vec<f64>| RunConditions {
            run_id: "r".into(),
            time: (0..n).map(|i| i as f64 / 200.0).collect(),
            draft: draft.clone(),
            bridge_temp,
            speed: speed.clone(),
            position: (0..n).map(|i| 0.3 * i as f64 / 200.0).collect(),
            depth: depth.clone(),
            moisture_pct_wet: vec![9.56; n],
            sources: [crate::conditions::Source::Setpoint; 3],
            rate_hz: 200.0,
            bulk_density: Vec::new(),
        };
        let whole = prepare(&run(vec![20.0; n]), &s, 9.56, 1.0).unwrap().unwrap();
        // 1 % of frames B lost.
        let lossy: Vec<f64> = (0..n).map(|i| if i % 100 == 0 { f64::NAN } else { 20.0 }).collect();
        let p = prepare(&run(lossy), &s, 9.56, 1.0).unwrap().unwrap();
        assert!(whole.segments.len() >= 20, "{}", whole.segments.len());
        assert_eq!(p.segments.len(), whole.segments.len());
        // None in the first half second: the tare is the first reading after it (the first
        // segment, more than half without temperature, goes).
        let late: Vec<f64> = (0..n).map(|i| if i < 100 { f64::NAN } else { 20.0 }).collect();
        let p = prepare(&run(late), &s, 9.56, 1.0).unwrap().unwrap();
        assert!(p.segments.len() + 1 >= whole.segments.len(), "{}", p.segments.len());
        assert!(p.z[4].iter().all(|v| v.is_nan() || *v == 0.0));
        // No temperature at all: the thermal term is empty, the rest goes on.
        let p = prepare(&run(vec![f64::NAN; n]), &s, 9.56, 1.0).unwrap().unwrap();
        assert_eq!(p.segments.len(), whole.segments.len());
        assert!(p.z[4].iter().all(|v| *v == 0.0));
    }

    #[test]
    fn the_surface_density_is_the_cores_line_at_zero_depth() {
        // Cores of a gradient of 2000 kg/m⁴ below a 1450 kg/m³ surface, at 0.05 and 0.2 m.
        let cores = [
            (1.0, 0.05, 1550.0),
            (1.0, 0.2, 1850.0),
            (2.0, 0.05, 1550.0),
            (2.0, 0.2, 1850.0),
        ];
        assert!((surface_density(&cores) - 1450.0).abs() < 1e-9);
        assert!((surface_density(&cores[..2]) - 1450.0).abs() < 1e-9);
        assert_eq!(surface_density(&[(0.0, 0.1, 1500.0), (3.0, 0.1, 1520.0)]), 1500.0);
        assert_eq!(surface_density(&[]), NOMINAL_DENSITY);
        assert_eq!(surface_density(&[(0.0, f64::NAN, 1500.0)]), NOMINAL_DENSITY);
    }

    #[test]
    fn the_bias_interval_holds_with_correlated_segments_and_run_offsets() {
        // 6 runs × 25 segments, AR(1) ρ = 0.55 between neighbours, run offsets as large as the
        // segments' spread: the segments are worth about as many samples as there are runs.
        let mut rng = shovel_sim::generate::Rng::new(5);
        let (reps, mut covered, mut naive) = (300, 0, 0);
        for _ in 0..reps {
            let mut segs = Vec::new();
            for run in 0..6 {
                let offset = rng.normal();
                let mut e = rng.normal();
                for _ in 0..25 {
                    e = 0.55 * e + (1.0 - 0.55f64 * 0.55).sqrt() * rng.normal();
                    segs.push(Seg {
                        run,
                        r: offset + e,
                        z: [0.0; 6],
                    });
                }
            }
            let b = bias_interval(&segs);
            covered += usize::from(b.lo <= 0.0 && 0.0 <= b.hi);
            let r: Vec<f64> = segs.iter().map(|s| s.r).collect();
            let n = stats::mean_ci(&r, 0.95);
            naive += usize::from(n.lo <= 0.0 && 0.0 <= n.hi);
        }
        let (covered, naive) = (covered as f64 / reps as f64, naive as f64 / reps as f64);
        eprintln!("bias interval coverage {covered} (segments as independent: {naive})");
        assert!(covered >= 0.9, "coverage {covered}");
        assert!(naive < 0.6, "naive coverage {naive}");
        // One run: its segments, corrected for their autocorrelation.
        let one: Vec<Seg> = (0..40)
            .map(|i| Seg {
                run: 0,
                r: f64::from(i % 2),
                z: [0.0; 6],
            })
            .collect();
        let b = bias_interval(&one);
        assert!((b.value - 0.5).abs() < 1e-12 && b.lo < 0.5 && b.hi > 0.5, "{b:?}");
    }

    #[test]
    fn notch_removes_its_frequency_and_keeps_others() {
        let fs = 200.0;
        let x: Vec<f64> = (0..4000)
            .map(|i| {
                let t = i as f64 / fs;
                (2.0 * std::f64::consts::PI * 20.0 * t).sin() + (2.0 * std::f64::consts::PI * 2.0 * t).sin()
            })
            .collect();
        let y = notch(&x, fs, 20.0, 2.0);
        // Away from the ends, what is left is the 2 Hz sine (amplitude 1, RMS 1/√2).
        let mid = &y[1000..3000];
        let want: Vec<f64> = (1000..3000)
            .map(|i| (2.0 * std::f64::consts::PI * 2.0 * i as f64 / fs).sin())
            .collect();
        let err = stats::rmse(&mid.iter().zip(&want).map(|(a, b)| a - b).collect::<Vec<_>>());
        assert!(err < 0.03, "{err}");
    }

    #[test]
    fn slope_through_origin_recovers_a_known_factor() {
        let pairs = (1..20).map(|i| (i as f64, 2.5 * i as f64));
        assert!((slope(pairs) - 2.5).abs() < 1e-12);
        assert_eq!(slope(std::iter::empty()), 0.0);
    }
}
