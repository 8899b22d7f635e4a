//! `shovel compare`: a measured draft-force trace against the simulated prediction of the same run,
//! as the reference study validated its model (steady state, outliers removed, mean with 95 %
//! confidence interval, relative error of the means, overlapping confidence bands) and beyond: the
//! residual's RMSE and MAE, a paired interval for the mean residual, histograms with normal fits,
//! Welch spectra with their dominant peaks, and the residual regressed on each covariate (speed, depth,
//! moisture, bridge temperature, position …) within a run and, run by run, across runs.
//!
//! Conventions: residual = measured − predicted (N); relative error = (predicted − measured) / measured
//! (%, negative when the model under-predicts). Forces are in newtons.
//!
//! Procedure for one run ([`compare`]):
//! 1. the steady window is [`steady_window`] of the *measured* trace with [`SteadyRule::default`]
//!    (the prediction's when the measurement has none, else the whole run, with a warning);
//! 2. outliers are flagged by a [`hampel`] filter over the whole run (window 1 s, k = 8: impact spikes
//!    only, since a tighter rule clips the clods' upper tail and biases the measured mean low), each
//!    trace on its own, and removed inside the window; a residual sample needs both traces kept;
//! 3. means and their intervals are [`mean_ci_autocorr`]: 200 Hz samples are strongly correlated, so the
//!    interval uses `n_eff = n / τ` instead of `n`, τ the integrated autocorrelation time;
//! 4. spectra are [`welch_psd`] of the window with flagged and missing samples replaced by the rolling
//!    median (the Hampel replacement), so a spike does not whiten the spectrum;
//! 5. residual-versus-covariate slopes are [`linear_fit_autocorr`] (standard error corrected for
//!    autocorrelation).

use std::fmt::Write;

use serde::Serialize;

use crate::stats::{
    hampel, histogram, histogram_on, linear_fit, linear_fit_autocorr, mae, mean_ci, mean_ci_autocorr, rmse,
    sample_interval, steady_window, welch_psd, HampelRule, Histogram, LineFit, MeanCi, Peak, Psd, SteadyRule,
};
use crate::svg::{esc, num, plot, Series};

/// Confidence level of every interval in a comparison.
pub const LEVEL: f64 = 0.95;
/// Welch segment length, samples (1.28 s at 200 Hz, 0.78 Hz resolution; scipy's default).
pub const PSD_SEGMENT: usize = 256;
/// Most points drawn per series in a report figure.
pub const MAX_PLOT_POINTS: usize = 2000;
/// Dominant spectral peaks reported per trace.
const PEAKS: usize = 3;
/// Most outlier markers drawn per trace.
const MAX_OUTLIER_MARKS: usize = 300;

const BLUE: &str = "#1f5fa8";
const ORANGE: &str = "#d9731a";
const LIGHT_BLUE: &str = "#86acd9";
const LIGHT_ORANGE: &str = "#f0b27a";
const GREY: &str = "#888888";
const RED: &str = "#c0392b";
const PURPLE: &str = "#8e44ad";

/// A quantity recorded alongside the force, sample by sample.
#[derive(Debug, Clone, Copy)]
pub struct Covariate<'a> {
    /// Name, e.g. "depth".
    pub name: &'a str,
    /// Unit, e.g. "m".
    pub unit: &'a str,
    /// One value per sample (missing samples NaN; a shorter slice is padded with NaN).
    pub values: &'a [f64],
}

/// One run to compare: a measured trace and the prediction for the same samples.
#[derive(Debug, Clone)]
pub struct CompareInput<'a> {
    /// Run identifier, shown in reports.
    pub run_id: &'a str,
    /// Sample times, s (uniform sampling; 200 Hz in the field).
    pub time: &'a [f64],
    /// Measured draft force, N.
    pub measured: &'a [f64],
    /// Predicted draft force at the same samples, N.
    pub predicted: &'a [f64],
    /// Covariates to regress the residual on.
    pub covariates: Vec<Covariate<'a>>,
}

/// The samples the statistics use.
#[derive(Debug, Clone, Serialize)]
pub struct Window {
    /// First sample.
    pub start: usize,
    /// One past the last sample.
    pub end: usize,
    /// Time of the first sample, s.
    pub start_s: f64,
    /// Time of the last sample, s.
    pub end_s: f64,
    /// Which trace the window was found on: "measured", "predicted" or "whole run".
    pub basis: String,
}

/// Statistics of one trace inside the window.
#[derive(Debug, Clone, Serialize)]
pub struct TraceStats {
    /// Mean with its autocorrelation-corrected confidence interval, outliers removed.
    pub mean: MeanCi,
    /// Samples flagged as outliers inside the window.
    pub outliers: usize,
    /// Non-finite samples inside the window.
    pub missing: usize,
    /// Histogram (edges shared by both traces) with the normal fit.
    pub histogram: Histogram,
    /// One-sided power spectral density, N²/Hz.
    pub psd: Psd,
    /// Dominant spectral peaks, highest first.
    pub peaks: Vec<Peak>,
}

/// The residual, measured − predicted, over samples where both are kept.
#[derive(Debug, Clone, Serialize)]
pub struct ResidualStats {
    /// Paired samples.
    pub n: usize,
    /// Mean residual with its autocorrelation-corrected interval, N.
    pub mean: MeanCi,
    /// Root mean square residual, N.
    pub rmse: f64,
    /// Mean absolute residual, N.
    pub mae: f64,
}

/// The residual regressed on one covariate inside the window.
#[derive(Debug, Clone, Serialize)]
pub struct CovariateFit {
    /// Covariate name.
    pub name: String,
    /// Covariate unit.
    pub unit: String,
    /// Mean of the covariate over the window (NaN when it has no finite value there).
    pub mean: f64,
    /// Standard deviation of the covariate over the window (0 for a run-level setting such as moisture).
    pub std: f64,
    /// Residual = intercept + slope · covariate; slope in N per covariate unit. NaN when the covariate
    /// is constant in the window.
    pub fit: LineFit,
    /// Lower end of the slope's confidence interval at [`LEVEL`].
    pub slope_lo: f64,
    /// Upper end of the slope's confidence interval at [`LEVEL`].
    pub slope_hi: f64,
}

/// Decimated series for the report's figures (not serialised).
#[derive(Debug, Clone, Default)]
struct PlotData {
    measured: Vec<(f64, f64)>,
    predicted: Vec<(f64, f64)>,
    outliers_measured: Vec<(f64, f64)>,
    outliers_predicted: Vec<(f64, f64)>,
    /// (covariate, residual) per covariate, in the order of `Comparison::covariates`.
    scatter: Vec<Vec<(f64, f64)>>,
}

/// The comparison of one run.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Run identifier.
    pub run_id: String,
    /// Samples compared (the shortest of time, measured and predicted).
    pub n_samples: usize,
    /// Sampling rate from the median time step, Hz (NaN without a usable time axis).
    pub sample_rate_hz: f64,
    /// The samples the statistics use.
    pub window: Window,
    /// The steady-window rule in words.
    pub window_rule: String,
    /// The outlier rule in words.
    pub outlier_rule: String,
    /// Confidence level of the intervals.
    pub level: f64,
    /// Measured trace.
    pub measured: TraceStats,
    /// Predicted trace.
    pub predicted: TraceStats,
    /// (predicted mean − measured mean) / measured mean, %.
    pub relative_error_pct: f64,
    /// Whether the two means' confidence intervals overlap (`None` when either is undefined).
    pub ci_overlap: Option<bool>,
    /// The simulation's own 95 % prediction interval of its mean over the window, N: where a
    /// fresh run of the surrogate's source (the DEM soil bin, say) along the window's conditions
    /// would fall. The predicted trace's CI holds only the conditions' variation, not this
    /// model uncertainty. `None` when the surrogate stores no runs (format 1).
    pub simulation_interval_n: Option<(f64, f64)>,
    /// Residual statistics.
    pub residual: ResidualStats,
    /// Residual regressed on each covariate.
    pub covariates: Vec<CovariateFit>,
    /// What was odd about the input (length mismatches, no steady window, no time axis …).
    pub warnings: Vec<String>,
    #[serde(skip)]
    plot: PlotData,
}

/// `x[i]` or NaN past the end.
fn at(x: &[f64], i: usize) -> f64 {
    x.get(i).copied().unwrap_or(f64::NAN)
}

/// Min–max decimation: at most `max_points` points that keep every bucket's extremes in time order, so
/// spikes stay visible. Non-finite samples are dropped.
fn decimate_minmax(t: &[f64], x: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let pts: Vec<(f64, f64)> = t
        .iter()
        .zip(x)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (*a, *b))
        .collect();
    if pts.len() <= max_points {
        return pts;
    }
    let buckets = (max_points / 2).max(1);
    let size = pts.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets);
    for chunk in pts.chunks(size) {
        let lo = (0..chunk.len())
            .min_by(|&a, &b| chunk[a].1.total_cmp(&chunk[b].1))
            .unwrap_or(0);
        let hi = (0..chunk.len())
            .max_by(|&a, &b| chunk[a].1.total_cmp(&chunk[b].1))
            .unwrap_or(0);
        let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push(chunk[first]);
        if second != first {
            out.push(chunk[second]);
        }
    }
    out
}

/// Every `k`-th point so that at most `max_points` remain.
fn thin<T: Copy>(v: &[T], max_points: usize) -> Vec<T> {
    let step = v.len().div_ceil(max_points.max(1)).max(1);
    v.iter().step_by(step).copied().collect()
}

/// One trace's statistics inside `a..b`.
fn trace_stats(
    x: &[f64],
    flags: &[bool],
    median: &[f64],
    (a, b): (usize, usize),
    fs: f64,
    edges: &[f64],
) -> TraceStats {
    let kept = kept(x, flags, (a, b));
    let cleaned: Vec<f64> = (a..b)
        .map(|i| if x[i].is_finite() && !flags[i] { x[i] } else { median[i] })
        .collect();
    let psd = welch_psd(&cleaned, fs, PSD_SEGMENT);
    TraceStats {
        mean: mean_ci_autocorr(&kept, LEVEL),
        outliers: flags[a..b].iter().filter(|f| **f).count(),
        missing: x[a..b].iter().filter(|v| !v.is_finite()).count(),
        histogram: histogram_on(&kept, edges),
        peaks: psd.peaks(PEAKS),
        psd,
    }
}

/// The window's samples with flagged and non-finite ones set to NaN.
fn kept(x: &[f64], flags: &[bool], (a, b): (usize, usize)) -> Vec<f64> {
    (a..b)
        .map(|i| if x[i].is_finite() && !flags[i] { x[i] } else { f64::NAN })
        .collect()
}

/// Compares one run; see the module documentation for the procedure. Never panics: mismatched lengths
/// are cut to the shortest, a missing time axis or steady window degrades to the whole run, and every
/// such step is recorded in `warnings`.
pub fn compare(input: &CompareInput) -> Comparison {
    let mut warnings = Vec::new();
    let lens = [input.time.len(), input.measured.len(), input.predicted.len()];
    let n = lens.iter().copied().min().unwrap_or(0);
    if lens.iter().any(|l| *l != n) {
        warnings.push(format!(
            "lengths differ (time {}, measured {}, predicted {}); compared the first {n} samples",
            lens[0], lens[1], lens[2]
        ));
    }
    let (t, xm, xp) = (&input.time[..n], &input.measured[..n], &input.predicted[..n]);
    let dt = sample_interval(t);
    let fs = dt.map_or(f64::NAN, |d| 1.0 / d);
    if dt.is_none() {
        warnings.push("no increasing time step: no steady window and no spectrum".into());
    }

    let rule = SteadyRule::default();
    let (a, b, basis) = if let Some((a, b)) = steady_window(t, xm, &rule) {
        (a, b, "measured")
    } else if let Some((a, b)) = steady_window(t, xp, &rule) {
        warnings.push("no steady window in the measured trace; used the predicted trace's".into());
        (a, b, "predicted")
    } else {
        if n > 0 {
            warnings.push("no steady window found; statistics over the whole run".into());
        }
        (0, n, "whole run")
    };
    let window = Window {
        start: a,
        end: b,
        start_s: if b > a { t[a] } else { f64::NAN },
        end_s: if b > a { t[b - 1] } else { f64::NAN },
        basis: basis.into(),
    };

    // Half a second each side, like the steady rule's 1 s median.
    let hampel_rule = HampelRule {
        half_width: if fs.is_finite() {
            ((0.5 * rule.window_s * fs).round() as usize).max(1)
        } else {
            HampelRule::default().half_width
        },
        ..HampelRule::default()
    };
    let hm = hampel(xm, &hampel_rule);
    let hp = hampel(xp, &hampel_rule);

    let (km, kp) = (kept(xm, &hm.flags, (a, b)), kept(xp, &hp.flags, (a, b)));
    let pooled: Vec<f64> = km.iter().chain(&kp).copied().collect();
    let edges = histogram(&pooled, None).edges;
    let measured = trace_stats(xm, &hm.flags, &hm.median, (a, b), fs, &edges);
    let predicted = trace_stats(xp, &hp.flags, &hp.median, (a, b), fs, &edges);

    let resid: Vec<f64> = km.iter().zip(&kp).map(|(m, p)| m - p).collect();
    let residual = ResidualStats {
        n: resid.iter().filter(|r| r.is_finite()).count(),
        mean: mean_ci_autocorr(&resid, LEVEL),
        rmse: rmse(&resid),
        mae: mae(&resid),
    };
    let relative_error_pct = {
        let (m, p) = (measured.mean.mean, predicted.mean.mean);
        if m != 0.0 {
            100.0 * (p - m) / m
        } else {
            f64::NAN
        }
    };

    let mut scatter = Vec::with_capacity(input.covariates.len());
    let covariates = input
        .covariates
        .iter()
        .map(|c| {
            if c.values.len() != lens[0] {
                warnings.push(format!(
                    "covariate {} has {} values for {} samples; missing ones count as NaN",
                    c.name,
                    c.values.len(),
                    lens[0]
                ));
            }
            let v: Vec<f64> = (a..b).map(|i| at(c.values, i)).collect();
            let fit = linear_fit_autocorr(&v, &resid);
            let (slope_lo, slope_hi) = fit.slope_ci(LEVEL);
            let pts: Vec<(f64, f64)> = v
                .iter()
                .zip(&resid)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|(x, y)| (*x, *y))
                .collect();
            scatter.push(thin(&pts, MAX_PLOT_POINTS));
            let spread = mean_ci(&v, LEVEL);
            CovariateFit {
                name: c.name.into(),
                unit: c.unit.into(),
                mean: spread.mean,
                std: spread.std,
                fit,
                slope_lo,
                slope_hi,
            }
        })
        .collect();

    let marks = |x: &[f64], flags: &[bool]| -> Vec<(f64, f64)> {
        let pts: Vec<(f64, f64)> = (0..n).filter(|&i| flags[i]).map(|i| (t[i], x[i])).collect();
        thin(&pts, MAX_OUTLIER_MARKS)
    };
    let plot = PlotData {
        measured: decimate_minmax(t, xm, MAX_PLOT_POINTS),
        predicted: decimate_minmax(t, xp, MAX_PLOT_POINTS),
        outliers_measured: marks(xm, &hm.flags),
        outliers_predicted: marks(xp, &hp.flags),
        scatter,
    };

    Comparison {
        run_id: input.run_id.into(),
        n_samples: n,
        sample_rate_hz: fs,
        window,
        window_rule: rule.describe(),
        outlier_rule: hampel_rule.describe(),
        level: LEVEL,
        ci_overlap: measured.mean.overlaps(&predicted.mean),
        simulation_interval_n: None,
        measured,
        predicted,
        relative_error_pct,
        residual,
        covariates,
        warnings,
        plot,
    }
}

/// The mean residual of runs regressed on a covariate's run means: does the model's error follow
/// the moisture (the reference study's named cause), the speed, the depth … from run to run?
#[derive(Debug, Clone, Serialize)]
pub struct AcrossRuns {
    /// Covariate name.
    pub name: String,
    /// Covariate unit.
    pub unit: String,
    /// (covariate run mean, mean residual N) of each run that has both.
    pub points: Vec<(f64, f64)>,
    /// Mean residual = intercept + slope · covariate, runs as independent samples; NaN with fewer than
    /// three runs or a covariate that does not vary between runs.
    pub fit: LineFit,
    /// Lower end of the slope's interval at [`LEVEL`].
    pub slope_lo: f64,
    /// Upper end of the slope's interval at [`LEVEL`].
    pub slope_hi: f64,
}

/// One [`AcrossRuns`] per run-level covariate, in order of first appearance.
///
/// A covariate is run-level when its run means spread more between runs (their standard deviation)
/// than it varies inside a run (the largest within-window standard deviation): moisture or a speed
/// setting. Covariates that vary mostly inside runs (depth, a drifting temperature, the position along
/// the track) are left out: their run means differ only by where each window happens to fall, and
/// their effect is the within-run slope.
pub fn across_runs(comparisons: &[Comparison]) -> Vec<AcrossRuns> {
    let mut names: Vec<(&str, &str)> = Vec::new();
    for c in comparisons.iter().flat_map(|c| &c.covariates) {
        if !names.iter().any(|(n, _)| *n == c.name) {
            names.push((&c.name, &c.unit));
        }
    }
    names
        .into_iter()
        .filter_map(|(name, unit)| {
            let points: Vec<(f64, f64)> = comparisons
                .iter()
                .filter_map(|c| {
                    let cov = c.covariates.iter().find(|v| v.name == name)?;
                    let y = c.residual.mean.mean;
                    (cov.mean.is_finite() && y.is_finite()).then_some((cov.mean, y))
                })
                .collect();
            let (xs, ys): (Vec<f64>, Vec<f64>) = points.iter().copied().unzip();
            let within = comparisons
                .iter()
                .flat_map(|c| c.covariates.iter().filter(|v| v.name == name).map(|v| v.std))
                .filter(|s| s.is_finite())
                .fold(0.0, f64::max);
            let between = mean_ci(&xs, LEVEL).std;
            if between.is_nan() || between <= within {
                return None;
            }
            let fit = linear_fit(&xs, &ys);
            let (slope_lo, slope_hi) = fit.slope_ci(LEVEL);
            Some(AcrossRuns {
                name: name.into(),
                unit: unit.into(),
                points,
                fit,
                slope_lo,
                slope_hi,
            })
        })
        .collect()
}

/// A number with `d` decimals, or "–" when it is not finite.
fn fmt(x: f64, d: usize) -> String {
    if x.is_finite() {
        format!("{x:.d$}")
    } else {
        "–".into()
    }
}

/// A p-value: three decimals, scientific below 0.001.
fn fmt_p(p: f64) -> String {
    if !p.is_finite() {
        "–".into()
    } else if p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

/// "mean [lo, hi]" in newtons.
fn fmt_ci(m: &MeanCi) -> String {
    format!("{} [{}, {}]", fmt(m.mean, 1), fmt(m.lo, 1), fmt(m.hi, 1))
}

fn yes_no(v: Option<bool>) -> &'static str {
    match v {
        Some(true) => "yes",
        Some(false) => "no",
        None => "–",
    }
}

/// Force against time, both traces, the steady window as a grey bracket, outliers as markers.
fn fig_time(c: &Comparison) -> String {
    let p = &c.plot;
    let ys = p.measured.iter().chain(&p.predicted).map(|q| q.1);
    let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
    let bracket = if lo.is_finite() && c.window.start_s.is_finite() {
        vec![
            (c.window.start_s, lo),
            (c.window.start_s, hi),
            (c.window.end_s, hi),
            (c.window.end_s, lo),
        ]
    } else {
        Vec::new()
    };
    let mut series = vec![
        Series {
            label: "measured",
            points: &p.measured,
            line: true,
            colour: BLUE,
        },
        Series {
            label: "predicted",
            points: &p.predicted,
            line: true,
            colour: ORANGE,
        },
        Series {
            label: "steady window",
            points: &bracket,
            line: true,
            colour: GREY,
        },
    ];
    for (label, pts, colour) in [
        ("outliers, measured", &p.outliers_measured, RED),
        ("outliers, predicted", &p.outliers_predicted, PURPLE),
    ] {
        if !pts.is_empty() {
            series.push(Series {
                label,
                points: pts,
                line: false,
                colour,
            });
        }
    }
    plot(
        &format!("{}: draft force", c.run_id),
        "time (s)",
        "draft force (N)",
        &series,
    )
}

/// Outline of a histogram as a step line from the baseline up and back down.
fn steps(h: &Histogram) -> Vec<(f64, f64)> {
    let mut pts = Vec::with_capacity(2 * h.counts.len() + 2);
    if let (Some(&first), Some(&last)) = (h.edges.first(), h.edges.last()) {
        pts.push((first, 0.0));
        for (k, &c) in h.counts.iter().enumerate() {
            pts.push((h.edges[k], c as f64));
            pts.push((h.edges[k + 1], c as f64));
        }
        pts.push((last, 0.0));
    }
    pts
}

/// The fitted normal as expected counts per bin width, sampled finely across the edges.
fn normal_curve(h: &Histogram) -> Vec<(f64, f64)> {
    let (Some(&lo), Some(&hi)) = (h.edges.first(), h.edges.last()) else {
        return Vec::new();
    };
    let width = (hi - lo) / h.counts.len().max(1) as f64;
    // Also rejects NaN.
    if h.normal_std.is_nan() || h.normal_std <= 0.0 {
        return Vec::new();
    }
    let k = 120;
    (0..=k)
        .map(|i| {
            let x = lo + (hi - lo) * i as f64 / k as f64;
            let z = (x - h.normal_mean) / h.normal_std;
            let pdf = (-0.5 * z * z).exp() / (h.normal_std * (2.0 * std::f64::consts::PI).sqrt());
            (x, h.n as f64 * width * pdf)
        })
        .collect()
}

/// Both histograms on shared edges with their normal fits.
fn fig_hist(c: &Comparison) -> String {
    let (hm, hp) = (&c.measured.histogram, &c.predicted.histogram);
    let (sm, sp, nm, np) = (steps(hm), steps(hp), normal_curve(hm), normal_curve(hp));
    plot(
        &format!("{}: distribution in the steady window", c.run_id),
        "draft force (N)",
        "samples per bin",
        &[
            Series {
                label: "measured",
                points: &sm,
                line: true,
                colour: BLUE,
            },
            Series {
                label: "normal fit, measured",
                points: &nm,
                line: true,
                colour: LIGHT_BLUE,
            },
            Series {
                label: "predicted",
                points: &sp,
                line: true,
                colour: ORANGE,
            },
            Series {
                label: "normal fit, predicted",
                points: &np,
                line: true,
                colour: LIGHT_ORANGE,
            },
        ],
    )
}

/// (f, log10 P) for the bins above DC with positive power.
fn log_psd(p: &Psd) -> Vec<(f64, f64)> {
    p.freq_hz
        .iter()
        .zip(&p.power)
        .skip(1)
        .filter(|(_, w)| **w > 0.0)
        .map(|(f, w)| (*f, w.log10()))
        .collect()
}

fn log_peaks(p: &[Peak]) -> Vec<(f64, f64)> {
    p.iter()
        .filter(|q| q.power > 0.0)
        .map(|q| (q.freq_hz, q.power.log10()))
        .collect()
}

/// Both spectra on a log scale, dominant peaks marked.
fn fig_psd(c: &Comparison) -> String {
    let (lm, lp) = (log_psd(&c.measured.psd), log_psd(&c.predicted.psd));
    let (pm, pp) = (log_peaks(&c.measured.peaks), log_peaks(&c.predicted.peaks));
    plot(
        &format!(
            "{}: power spectral density (Welch, Hann, {} samples)",
            c.run_id, c.measured.psd.segment_len
        ),
        "frequency (Hz)",
        "log10 PSD (N²/Hz)",
        &[
            Series {
                label: "measured",
                points: &lm,
                line: true,
                colour: BLUE,
            },
            Series {
                label: "predicted",
                points: &lp,
                line: true,
                colour: ORANGE,
            },
            Series {
                label: "peaks, measured",
                points: &pm,
                line: false,
                colour: RED,
            },
            Series {
                label: "peaks, predicted",
                points: &pp,
                line: false,
                colour: PURPLE,
            },
        ],
    )
}

/// A scatter of y against x with its fitted line across the x range (no line for an undefined fit).
fn fig_scatter(title: &str, xlabel: &str, ylabel: &str, pts: &[(f64, f64)], fit: &LineFit) -> String {
    let (x0, x1) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let line: Vec<(f64, f64)> = if fit.slope.is_finite() && x0.is_finite() {
        [x0, x1].iter().map(|&x| (x, fit.intercept + fit.slope * x)).collect()
    } else {
        Vec::new()
    };
    plot(
        title,
        xlabel,
        ylabel,
        &[
            Series {
                label: "samples",
                points: pts,
                line: false,
                colour: LIGHT_BLUE,
            },
            Series {
                label: "least-squares line",
                points: &line,
                line: true,
                colour: RED,
            },
        ],
    )
}

/// [`num`], or "–" for a non-finite value.
fn numd(x: f64) -> String {
    if x.is_finite() {
        num(x)
    } else {
        "–".into()
    }
}

/// "N/unit", or "N" for a unitless covariate.
fn per(unit: &str) -> String {
    if unit.is_empty() {
        "N".into()
    } else {
        format!("N/{unit}")
    }
}

fn slope_title(fit: &LineFit, lo: f64, hi: f64, unit: &str) -> String {
    if fit.slope.is_finite() {
        format!(
            "slope {} {} [{}, {}], p = {}",
            num(fit.slope),
            per(unit),
            num(lo),
            num(hi),
            fmt_p(fit.p_slope)
        )
    } else {
        "no slope: constant or too few samples".into()
    }
}

fn covariate_label(name: &str, unit: &str) -> String {
    if unit.is_empty() {
        name.to_string()
    } else {
        format!("{name} ({unit})")
    }
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1180px;margin:2em auto;color:#222;line-height:1.4}\
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}\
th{background:#eee}td:first-child,th:first-child{text-align:left}svg{margin:0.5em 1em 0.5em 0}\
.warn{color:#a33}.note{color:#555;font-size:90%}";

fn summary_table(s: &mut String, comparisons: &[Comparison]) {
    s.push_str(
        "<table><tr><th>run</th><th>steady window (s)</th><th>samples</th><th>outliers meas./pred.</th>\
         <th>measured mean [95 % CI] (N)</th><th>predicted mean [95 % CI] (N)</th>\
         <th>simulation's 95 % prediction interval (N)</th><th>relative error (%)</th>\
         <th>CIs overlap</th><th>mean residual [95 % CI] (N)</th><th>RMSE (N)</th><th>MAE (N)</th></tr>",
    );
    for c in comparisons {
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{} – {}</td><td>{}</td><td>{} / {}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&c.run_id),
            fmt(c.window.start_s, 2),
            fmt(c.window.end_s, 2),
            c.window.end - c.window.start,
            c.measured.outliers,
            c.predicted.outliers,
            fmt_ci(&c.measured.mean),
            fmt_ci(&c.predicted.mean),
            c.simulation_interval_n
                .map(|(lo, hi)| format!("{} – {}", fmt(lo, 1), fmt(hi, 1)))
                .unwrap_or_else(|| "—".into()),
            fmt(c.relative_error_pct, 2),
            yes_no(c.ci_overlap),
            fmt_ci(&c.residual.mean),
            fmt(c.residual.rmse, 1),
            fmt(c.residual.mae, 1)
        );
    }
    s.push_str("</table>");
}

fn run_section(s: &mut String, c: &Comparison) {
    let _ = write!(s, "<h2>Run {}</h2>", esc(&c.run_id));
    for w in &c.warnings {
        let _ = write!(s, "<p class=\"warn\">⚠ {}</p>", esc(w));
    }
    let _ = write!(
        s,
        "<p>{} samples at {} Hz; statistics over samples {}–{} ({} s – {} s, found on the {} trace).</p>",
        c.n_samples,
        fmt(c.sample_rate_hz, 1),
        c.window.start,
        c.window.end,
        fmt(c.window.start_s, 2),
        fmt(c.window.end_s, 2),
        esc(&c.window.basis)
    );
    s.push_str(
        "<table><tr><th></th><th>n kept</th><th>missing</th><th>outliers</th><th>mean (N)</th><th>95 % CI (N)</th>\
         <th>std (N)</th><th>lag-1 ρ</th><th>n_eff</th><th>spectral peaks (Hz)</th></tr>",
    );
    // The mean, its interval, spread and autocorrelation: the same five cells in every row.
    let mean_cells = |m: &MeanCi| {
        format!(
            "<td>{}</td><td>[{}, {}]</td><td>{}</td><td>{}</td><td>{}</td>",
            fmt(m.mean, 1),
            fmt(m.lo, 1),
            fmt(m.hi, 1),
            fmt(m.std, 1),
            fmt(m.lag1, 3),
            fmt(m.n_eff, 1)
        )
    };
    for (label, t) in [("measured", &c.measured), ("predicted", &c.predicted)] {
        let peaks: Vec<String> = t.peaks.iter().map(|p| fmt(p.freq_hz, 2)).collect();
        let _ = write!(
            s,
            "<tr><td>{label}</td><td>{}</td><td>{}</td><td>{}</td>{}<td>{}</td></tr>",
            t.mean.n,
            t.missing,
            t.outliers,
            mean_cells(&t.mean),
            peaks.join(", ")
        );
    }
    let r = &c.residual;
    let _ = write!(
        s,
        "<tr><td>residual</td><td>{}</td><td></td><td></td>{}<td></td></tr></table>",
        r.n,
        mean_cells(&r.mean)
    );
    let _ = write!(
        s,
        "<p>Relative error of the means <b>{} %</b>; confidence intervals overlap: <b>{}</b>; RMSE {} N, MAE {} N.</p>",
        fmt(c.relative_error_pct, 2),
        yes_no(c.ci_overlap),
        fmt(r.rmse, 1),
        fmt(r.mae, 1)
    );
    if !c.covariates.is_empty() {
        s.push_str(
            "<table><tr><th>covariate</th><th>mean</th><th>residual slope</th><th>95 % CI</th><th>p</th><th>R²</th>\
             <th>n_eff</th></tr>",
        );
        for v in &c.covariates {
            let _ = write!(
                s,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(&covariate_label(&v.name, &v.unit)),
                numd(v.mean),
                if v.fit.slope.is_finite() {
                    format!("{} {}", num(v.fit.slope), esc(&per(&v.unit)))
                } else {
                    "– (constant)".into()
                },
                fmt(v.slope_lo, 3),
                fmt(v.slope_hi, 3),
                fmt_p(v.fit.p_slope),
                fmt(v.fit.r2, 3),
                fmt(v.fit.n_eff, 1)
            );
        }
        s.push_str("</table>");
    }
    s.push_str("<div>");
    s.push_str(&fig_time(c));
    s.push_str(&fig_hist(c));
    s.push_str(&fig_psd(c));
    for (k, v) in c.covariates.iter().enumerate() {
        let pts = c.plot.scatter.get(k).map(Vec::as_slice).unwrap_or(&[]);
        s.push_str(&fig_scatter(
            &format!(
                "{}: residual vs {} — {}",
                c.run_id,
                v.name,
                slope_title(&v.fit, v.slope_lo, v.slope_hi, &v.unit)
            ),
            &covariate_label(&v.name, &v.unit),
            "residual, measured − predicted (N)",
            pts,
            &v.fit,
        ));
    }
    s.push_str("</div>");
}

fn across_section(s: &mut String, across: &[AcrossRuns]) {
    s.push_str(
        "<h2>Across runs</h2><p>Each run's mean residual against the run's mean of each run-level covariate \
         (one that differs more between runs than inside them), runs taken as independent samples.</p><table><tr><th>covariate</th><th>runs</th><th>slope (N per unit)</th><th>95 % CI</th>\
         <th>p</th><th>R²</th></tr>",
    );
    for a in across {
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td>{}</td><td>{}</td></tr>",
            esc(&covariate_label(&a.name, &a.unit)),
            a.points.len(),
            fmt(a.fit.slope, 3),
            fmt(a.slope_lo, 3),
            fmt(a.slope_hi, 3),
            fmt_p(a.fit.p_slope),
            fmt(a.fit.r2, 3)
        );
    }
    s.push_str("</table><div>");
    for a in across.iter().filter(|a| a.fit.slope.is_finite()) {
        s.push_str(&fig_scatter(
            &format!(
                "mean residual vs {} — {}",
                a.name,
                slope_title(&a.fit, a.slope_lo, a.slope_hi, &a.unit)
            ),
            &covariate_label(&a.name, &a.unit),
            "run mean residual (N)",
            &a.points,
            &a.fit,
        ));
    }
    s.push_str("</div>");
}

/// A self-contained HTML page (inline SVG, no scripts): a summary table of all runs; across runs (when
/// three or more runs share a run-level covariate, see [`across_runs`]) a table and one figure per such
/// covariate; and per run a table and the figures: force against time with the steady window and the
/// outliers, the two histograms with their normal fits, the two spectra (log10 power), and the residual
/// against each covariate with its fitted line.
pub fn report_html(comparisons: &[Comparison], title: &str) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title><style>{STYLE}</style>\
         </head><body><h1>{t}</h1>",
        t = esc(title)
    );
    s.push_str(
        "<p>Measured draft force against the simulated prediction of the same run. Residual = measured − \
         predicted; relative error = (predicted − measured) / measured. Statistics use each run's steady window \
         with outliers removed; intervals are 95 % Student t intervals whose sample size is corrected for \
         the samples' autocorrelation, n_eff = n / τ with τ = 1 + 2 Σ ρ<sub>k</sub> summed over every lag \
         (Geyer's initial monotone sequence).</p>",
    );
    if let Some(c) = comparisons.first() {
        let _ = write!(
            s,
            "<p class=\"note\">Steady window: {}. Outliers: {}. Spectra: Welch, Hann window, 50 % overlap, mean \
             removed per segment, one-sided density; outliers replaced by the rolling median.</p>",
            esc(&c.window_rule),
            esc(&c.outlier_rule)
        );
    }
    s.push_str("<h2>Summary</h2>");
    summary_table(&mut s, comparisons);
    let across = across_runs(comparisons);
    if across.iter().any(|a| a.fit.slope.is_finite()) {
        across_section(&mut s, &across);
    }
    for c in comparisons {
        run_section(&mut s, c);
    }
    s.push_str("</body></html>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::normal_cdf;
    use shovel_sim::generate::Rng;
    use std::f64::consts::PI;

    const FS: f64 = 200.0;
    const NOISE: f64 = 80.0;

    /// A synthetic 6 s run at 200 Hz and its owned channels.
    struct Run {
        t: Vec<f64>,
        measured: Vec<f64>,
        predicted: Vec<f64>,
        depth: Vec<f64>,
        temperature: Vec<f64>,
        moisture: Vec<f64>,
    }

    /// Entry ramp (1 s), hold at 2400 N (to 5 s), exit ramp (1 s). The prediction carries a 12 Hz,
    /// 100 N oscillation; the measurement is the prediction + `offset` + `per_m` · (depth − 0.1 m) +
    /// Gaussian noise (σ = 80 N), all scaled by the ramp, plus four +2000 N spikes in the hold.
    fn run(seed: u64, offset: f64, per_m: f64, moisture: f64) -> Run {
        let mut rng = Rng::new(seed);
        let t: Vec<f64> = (0..1200).map(|i| i as f64 / FS).collect();
        let ramp = |s: f64| s.min(1.0).min(6.0 - s).max(0.0);
        let depth: Vec<f64> = t.iter().map(|&s| 0.1 + 0.03 * (2.0 * PI * 0.4 * s).sin()).collect();
        let predicted: Vec<f64> = t
            .iter()
            .map(|&s| ramp(s) * (2400.0 + 100.0 * (2.0 * PI * 12.0 * s).sin()))
            .collect();
        let measured = (0..t.len())
            .map(|i| {
                let spike = if [400, 520, 640, 760].contains(&i) { 2000.0 } else { 0.0 };
                predicted[i] + ramp(t[i]) * (offset + per_m * (depth[i] - 0.1)) + NOISE * rng.normal() + spike
            })
            .collect();
        Run {
            temperature: t.iter().map(|s| 20.0 + 0.5 * s).collect(),
            moisture: vec![moisture; t.len()],
            t,
            measured,
            predicted,
            depth,
        }
    }

    fn input<'a>(id: &'a str, r: &'a Run) -> CompareInput<'a> {
        CompareInput {
            run_id: id,
            time: &r.t,
            measured: &r.measured,
            predicted: &r.predicted,
            covariates: vec![
                Covariate {
                    name: "depth",
                    unit: "m",
                    values: &r.depth,
                },
                Covariate {
                    name: "bridge temperature",
                    unit: "°C",
                    values: &r.temperature,
                },
                Covariate {
                    name: "moisture",
                    unit: "% w.b.",
                    values: &r.moisture,
                },
            ],
        }
    }

    #[test]
    fn constant_offset_is_recovered() {
        let r = run(1, 50.0, 0.0, 9.56);
        let c = compare(&input("r1", &r));
        assert!(c.warnings.is_empty(), "{:?}", c.warnings);
        assert!((c.sample_rate_hz - FS).abs() < 1e-9, "{}", c.sample_rate_hz);
        // The 75 % crossings of the ramps are at 0.75 s and 5.25 s, trimmed by 0.5 s.
        assert!(
            (c.window.start_s - 1.25).abs() < 0.05 && (c.window.end_s - 4.75).abs() < 0.05,
            "{:?}",
            c.window
        );
        assert_eq!(c.window.basis, "measured");
        // Means over the hold: 2450 N measured, 2400 N predicted.
        let rel = 100.0 * (2400.0 - 2450.0) / 2450.0;
        assert!(
            (c.relative_error_pct - rel).abs() < 0.25,
            "{} vs {rel}",
            c.relative_error_pct
        );
        let (m, p) = (&c.measured.mean, &c.predicted.mean);
        assert!(m.lo <= 2450.0 && 2450.0 <= m.hi, "{m:?}");
        assert!(p.lo <= 2400.0 && 2400.0 <= p.hi, "{p:?}");
        let d = &c.residual.mean;
        assert!(d.lo <= 50.0 && 50.0 <= d.hi && (d.mean - 50.0).abs() < 10.0, "{d:?}");
        // Residual = 50 + N(0, 80²): RMS √(50² + 80²); E|μ + σZ| = σ√(2/π) e^(−μ²/2σ²) + μ (1 − 2Φ(−μ/σ)).
        let (mu, s) = (50.0, NOISE);
        let rms = (mu * mu + s * s).sqrt();
        let mean_abs =
            s * (2.0 / PI).sqrt() * (-mu * mu / (2.0 * s * s)).exp() + mu * (1.0 - 2.0 * normal_cdf(-mu / s));
        assert!(
            (c.residual.rmse / rms - 1.0).abs() < 0.04,
            "{} vs {rms}",
            c.residual.rmse
        );
        assert!(
            (c.residual.mae / mean_abs - 1.0).abs() < 0.04,
            "{} vs {mean_abs}",
            c.residual.mae
        );
        // The four spikes are flagged; Gaussian noise barely.
        let kept = c.window.end - c.window.start;
        assert!(
            c.measured.outliers >= 4 && c.measured.outliers <= 4 + kept / 50,
            "{}",
            c.measured.outliers
        );
        assert_eq!(c.measured.mean.n, kept - c.measured.outliers);
        // The 12 Hz oscillation is the dominant peak of both spectra.
        for t in [&c.measured, &c.predicted] {
            let df = t.psd.df();
            assert!((t.peaks[0].freq_hz - 12.0).abs() <= df, "{:?}", t.peaks);
        }
        // Temperature drifts but has no effect: its slope's interval holds zero.
        let temp = &c.covariates[1];
        assert!(temp.slope_lo <= 0.0 && 0.0 <= temp.slope_hi, "{temp:?}");
        let json = serde_json::to_string(&c).expect("serialises");
        assert!(json.contains("\"relative_error_pct\"") && !json.contains("scatter"));
    }

    #[test]
    fn clods_do_not_bias_the_measured_mean() {
        // A correct model at 1000 N; the measurement adds clods (3 per second, exponential sizes of
        // mean 80 N, decaying over 40 ms) and 20 N of sensor noise. The clods' mean is added to the
        // prediction, so the relative error should scatter about zero. Measured over these 50 runs:
        // +0.44 % with the textbook k = 3 (it clips the clods' tail), +0.10 % with k = 8, +0.03 %
        // with k = 12.
        let (fs, n, seeds) = (200.0, 6000, 50);
        let mut rng = Rng::new(31);
        let mut errors = Vec::new();
        for _ in 0..seeds {
            let t: Vec<f64> = (0..n).map(|i| i as f64 / fs).collect();
            let mut clod = 0.0;
            let decay = (-1.0 / (fs * 0.04)).exp();
            let measured: Vec<f64> = (0..n)
                .map(|_| {
                    clod *= decay;
                    if rng.uniform() < 3.0 / fs {
                        clod += -80.0 * (1.0 - rng.uniform()).ln();
                    }
                    1000.0 + clod + 20.0 * rng.normal()
                })
                .collect();
            // The clods' mean contribution: rate × size × decay time (a geometric sum).
            let level = 1000.0 + 3.0 / fs * 80.0 / (1.0 - decay);
            let predicted = vec![level; n];
            let c = compare(&CompareInput {
                run_id: "clods",
                time: &t,
                measured: &measured,
                predicted: &predicted,
                covariates: Vec::new(),
            });
            errors.push(c.relative_error_pct);
        }
        let mean = errors.iter().sum::<f64>() / seeds as f64;
        let sd = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (seeds - 1) as f64).sqrt();
        eprintln!("clods: mean relative error {mean:.3} % (sd {sd:.3} % over {seeds} runs)");
        assert!(mean.abs() < 0.15, "mean relative error {mean} %");
    }

    #[test]
    fn interval_overlap_follows_the_offset() {
        let same = compare(&input("same", &run(2, 0.0, 0.0, 9.56)));
        assert_eq!(same.ci_overlap, Some(true));
        let far = compare(&input("far", &run(3, 500.0, 0.0, 9.56)));
        assert_eq!(far.ci_overlap, Some(false));
        assert!((far.relative_error_pct - 100.0 * (-500.0 / 2900.0)).abs() < 0.25);
    }

    #[test]
    fn residual_slope_on_a_covariate_is_recovered() {
        let c = compare(&input("depth", &run(4, 50.0, 5000.0, 9.56)));
        let depth = &c.covariates[0];
        assert_eq!((depth.name.as_str(), depth.unit.as_str()), ("depth", "m"));
        assert!(depth.slope_lo <= 5000.0 && 5000.0 <= depth.slope_hi, "{depth:?}");
        assert!((depth.fit.slope - 5000.0).abs() < 700.0, "{depth:?}");
        assert!(depth.fit.p_slope < 1e-6);
        // Moisture is constant within the run: no slope, and no panic.
        let moisture = &c.covariates[2];
        assert!(moisture.fit.slope.is_nan() && moisture.slope_lo.is_nan());
        assert!((moisture.mean - 9.56).abs() < 1e-12);
    }

    fn count(s: &str, pat: &str) -> usize {
        s.matches(pat).count()
    }

    #[test]
    fn report_has_one_svg_per_figure_and_is_well_formed() {
        let (a, b) = (run(5, 50.0, 0.0, 9.56), run(6, -30.0, 2000.0, 9.56));
        let cs = [compare(&input("run <a>", &a)), compare(&input("run b", &b))];
        let html = report_html(&cs, "Field & bin <validation>");
        assert!(html.starts_with("<!DOCTYPE html>"));
        assert!(html.trim_end().ends_with("</html>"));
        // Per run: time series, histograms, spectra and three covariate scatters; no across-run figure
        // with two runs.
        assert_eq!(count(&html, "<svg"), 2 * 6);
        assert_eq!(count(&html, "<svg"), count(&html, "</svg>"));
        assert!(html.contains("<title>Field &amp; bin &lt;validation&gt;</title>"));
        assert!(html.contains("run &lt;a&gt;") && !html.contains("run <a>"));
        assert!(!html.contains("NaN") && !html.contains("inf"));
        assert_eq!(count(&html, "<table"), count(&html, "</table>"));
        assert!(html.contains("log10 PSD"));
    }

    #[test]
    fn across_runs_recovers_a_moisture_trend() {
        // Mean residual 50 + 20 N per % of moisture above 10 %: slope 20 N/%.
        let runs: Vec<Run> = [9.0, 10.0, 12.0]
            .iter()
            .enumerate()
            .map(|(k, &m)| run(10 + k as u64, 50.0 + 20.0 * (m - 10.0), 0.0, m))
            .collect();
        let ids = ["a", "b", "c"];
        let cs: Vec<Comparison> = runs.iter().zip(ids).map(|(r, id)| compare(&input(id, r))).collect();
        let across = across_runs(&cs);
        let moisture = across.iter().find(|a| a.name == "moisture").expect("moisture");
        assert_eq!(moisture.points.len(), 3);
        assert!((moisture.fit.slope - 20.0).abs() < 3.0, "{moisture:?}");
        assert!(moisture.slope_lo <= 20.0 && 20.0 <= moisture.slope_hi);
        // Depth and temperature vary inside runs far more than their run means differ: not run-level.
        assert_eq!(across.len(), 1, "{across:?}");
        let html = report_html(&cs, "three runs");
        // Per run three figures and three covariate scatters; one across-run figure.
        assert_eq!(count(&html, "<svg"), 3 * 6 + 1);
        assert_eq!(count(&html, "<svg"), count(&html, "</svg>"));
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let r = run(7, 0.0, 0.0, 9.56);
        let nan = vec![f64::NAN; r.t.len()];
        let cases = [
            CompareInput {
                run_id: "empty",
                time: &[],
                measured: &[],
                predicted: &[],
                covariates: vec![],
            },
            CompareInput {
                run_id: "all NaN",
                time: &r.t,
                measured: &nan,
                predicted: &nan,
                covariates: vec![Covariate {
                    name: "depth",
                    unit: "m",
                    values: &r.depth[..10],
                }],
            },
            CompareInput {
                run_id: "short prediction",
                time: &r.t,
                measured: &r.measured,
                predicted: &r.predicted[..700],
                covariates: vec![],
            },
            CompareInput {
                run_id: "no clock",
                time: &nan,
                measured: &r.measured,
                predicted: &r.predicted,
                covariates: vec![],
            },
        ];
        let cs: Vec<Comparison> = cases.iter().map(compare).collect();
        assert_eq!(cs[0].n_samples, 0);
        assert!(cs[1].relative_error_pct.is_nan() && cs[1].ci_overlap.is_none());
        assert_eq!(cs[1].window.basis, "whole run");
        assert!(cs[1].warnings.iter().any(|w| w.contains("covariate depth")));
        assert_eq!(cs[2].n_samples, 700);
        assert!(cs[2].warnings[0].contains("lengths differ"));
        assert!(cs[3].measured.psd.power.is_empty() && cs[3].sample_rate_hz.is_nan());
        for c in &cs {
            serde_json::to_string(c).expect("serialises");
        }
        let html = report_html(&cs, "odd runs");
        assert_eq!(count(&html, "<svg"), 4 * 3 + 1);
        assert_eq!(count(&html, "<svg"), count(&html, "</svg>"));
        assert!(report_html(&[], "nothing").starts_with("<!DOCTYPE html>"));
    }

    #[test]
    fn decimation_keeps_extremes_and_order() {
        let n = 100_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 / FS).collect();
        let mut x: Vec<f64> = t.iter().map(|s| (2.0 * PI * 3.0 * s).sin()).collect();
        x[54_321] = 50.0;
        x[77_777] = -40.0;
        x[100] = f64::NAN;
        let d = decimate_minmax(&t, &x, MAX_PLOT_POINTS);
        assert!(d.len() <= MAX_PLOT_POINTS);
        assert!(d.contains(&(t[54_321], 50.0)) && d.contains(&(t[77_777], -40.0)));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(decimate_minmax(&t[..10], &x[..10], MAX_PLOT_POINTS).len(), 10);
        assert!(thin(&x, 2000).len() <= 2000);
    }
}
