//! Numeric helpers for comparing a measured draft-force trace with a simulated one: means with
//! confidence intervals (plain and corrected for autocorrelation), the steady-state window of a run,
//! outlier flags (Hampel filter), histograms with a normal fit, Welch power spectral densities,
//! straight-line fits with p-values, and RMSE/MAE.
//!
//! Every function takes `f64` slices and is NaN-aware: non-finite samples (NaN, ±∞) count as missing,
//! are skipped and counted where a result has room for a count, and never propagate into a mean, a
//! median or a fit. Functions that cannot produce a number (no data, zero variance where one is needed)
//! return NaN in that field rather than panicking; `serde_json` writes NaN as `null`.

use serde::Serialize;
use shovel_sim::doe::dist::{t_quantile, t_two_sided_p};

/// The finite values of `x`, in order.
fn finite(x: &[f64]) -> Vec<f64> {
    x.iter().copied().filter(|v| v.is_finite()).collect()
}

/// Mean and sample standard deviation (n − 1) of already-finite values; NaN where undefined.
fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, f64::NAN);
    }
    // Centred sum: no cancellation for large offsets such as 2400 N ± 50 N.
    let ss: f64 = v.iter().map(|x| (x - mean) * (x - mean)).sum();
    (mean, (ss / (n - 1) as f64).sqrt())
}

/// A sample mean with a two-sided confidence interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeanCi {
    /// Finite samples used.
    pub n: usize,
    /// Non-finite samples skipped.
    pub skipped: usize,
    /// Effective number of independent samples behind the interval (`n` for [`mean_ci`]).
    pub n_eff: f64,
    /// Lag-1 autocorrelation used for `n_eff` (0 for [`mean_ci`]).
    pub lag1: f64,
    /// Confidence level, e.g. 0.95.
    pub level: f64,
    /// Sample mean.
    pub mean: f64,
    /// Sample standard deviation (divisor n − 1).
    pub std: f64,
    /// Lower end of the interval.
    pub lo: f64,
    /// Upper end of the interval.
    pub hi: f64,
}

impl MeanCi {
    /// Half the width of the interval.
    pub fn half_width(&self) -> f64 {
        0.5 * (self.hi - self.lo)
    }

    /// Whether the two intervals share any point; `None` when either interval is undefined.
    pub fn overlaps(&self, other: &MeanCi) -> Option<bool> {
        let ends = [self.lo, self.hi, other.lo, other.hi];
        if ends.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some(self.lo <= other.hi && other.lo <= self.hi)
    }
}

/// The interval `mean ± t_{(1+level)/2, n_eff−1} · std / √n_eff`.
fn mean_ci_from(x: &[f64], level: f64, lag1: f64, n_eff_of: impl Fn(usize) -> f64) -> MeanCi {
    let v = finite(x);
    let n = v.len();
    let (mean, std) = mean_std(&v);
    let n_eff = n_eff_of(n);
    let (lo, hi) = if n >= 2 && level > 0.0 && level < 1.0 && std.is_finite() {
        let q = t_quantile(0.5 + 0.5 * level, n_eff - 1.0);
        let half = q * std / n_eff.sqrt();
        (mean - half, mean + half)
    } else {
        (f64::NAN, f64::NAN)
    };
    MeanCi {
        n,
        skipped: x.len() - n,
        n_eff,
        lag1,
        level,
        mean,
        std,
        lo,
        hi,
    }
}

/// Mean with a t confidence interval at `level` (e.g. 0.95), treating the finite samples as
/// independent. Interval ends are NaN with fewer than two finite samples or a level outside (0, 1).
pub fn mean_ci(x: &[f64], level: f64) -> MeanCi {
    mean_ci_from(x, level, 0.0, |n| n as f64)
}

/// Lag-1 autocorrelation `ρ₁ = [Σ (xᵢ − x̄)(xᵢ₊₁ − x̄) / m] / [Σ (xᵢ − x̄)² / n]` over the `m` pairs of
/// neighbouring samples that are both finite (pairs across a gap are skipped). NaN with fewer than three
/// finite samples, no pair, or zero variance.
pub fn lag1_autocorr(x: &[f64]) -> f64 {
    let v = finite(x);
    if v.len() < 3 {
        return f64::NAN;
    }
    let (mean, _) = mean_std(&v);
    let den = v.iter().map(|a| (a - mean) * (a - mean)).sum::<f64>() / v.len() as f64;
    let (mut num, mut m) = (0.0, 0usize);
    for w in x.windows(2) {
        if w[0].is_finite() && w[1].is_finite() {
            num += (w[0] - mean) * (w[1] - mean);
            m += 1;
        }
    }
    if m == 0 || den <= 0.0 {
        return f64::NAN;
    }
    num / m as f64 / den
}

/// The series centred on its finite mean, with non-finite samples set to 0 so that they drop out of
/// every lagged product; and the number of finite samples.
fn centred(x: &[f64]) -> (Vec<f64>, usize) {
    let v = finite(x);
    let (mean, _) = mean_std(&v);
    let c = x.iter().map(|a| if a.is_finite() { a - mean } else { 0.0 }).collect();
    (c, v.len())
}

/// Sample autocorrelation at lag `k` of a [`centred`] series (the biased `1/n` estimator, whose
/// sequence is positive definite; pairs across a gap drop out).
fn autocorr_at(c: &[f64], k: usize, var_sum: f64) -> f64 {
    if k >= c.len() || var_sum <= 0.0 {
        return 0.0;
    }
    c.iter().zip(&c[k..]).map(|(a, b)| a * b).sum::<f64>() / var_sum
}

/// Integrated autocorrelation time `τ = 1 + 2 Σ_{k≥1} ρ_k` of a correlation sequence `rho(k)`
/// (`rho(0)` = 1), truncated by Geyer's initial monotone sequence (Statistical Science 7:473, 1992):
/// the sums of neighbouring pairs `ρ_2m + ρ_2m+1` are added while positive and never allowed to
/// grow, up to lag `max_lag`. At least 1. For AR(1) with coefficient ρ it is `(1 + ρ)/(1 − ρ)`.
fn integrated_time(mut rho: impl FnMut(usize) -> f64, max_lag: usize) -> f64 {
    let (mut tau, mut prev) = (-1.0, f64::INFINITY);
    let mut k = 0;
    while k < max_lag {
        let pair = if k == 0 { 1.0 + rho(1) } else { rho(k) + rho(k + 1) };
        // NaN pairs stop the sum too.
        if pair.is_nan() || pair <= 0.0 {
            break;
        }
        prev = pair.min(prev);
        tau += 2.0 * prev;
        k += 2;
    }
    tau.max(1.0)
}

/// Largest lag the autocorrelation sums look at: a third of the series (beyond, too few pairs).
fn max_lag(n: usize) -> usize {
    n / 3
}

/// Effective sample size of `n` samples with integrated autocorrelation time `tau`: `n / τ`, the
/// number of independent samples whose mean has the same variance, kept within `[min(n, 2), n]`
/// so a t interval with at least one degree of freedom always exists and `n` is never exceeded.
pub fn effective_n(n: usize, tau: f64) -> f64 {
    let n = n as f64;
    let tau = if tau.is_finite() { tau.max(1.0) } else { 1.0 };
    (n / tau).clamp(n.min(2.0), n)
}

/// Integrated autocorrelation time of the finite samples of `x` ([`effective_n`] of `n` is `n / τ`),
/// by Geyer's initial monotone sequence; 1 with fewer than three finite samples or zero variance.
pub fn autocorr_time(x: &[f64]) -> f64 {
    let (c, n) = centred(x);
    let var_sum: f64 = c.iter().map(|a| a * a).sum();
    if n < 3 || var_sum <= 0.0 {
        return 1.0;
    }
    integrated_time(|k| autocorr_at(&c, k, var_sum), max_lag(x.len()))
}

/// Mean with a t confidence interval at `level` for an autocorrelated series, such as 200 Hz force
/// samples, whose neighbours are far from independent.
///
/// The standard error is `std / √n_eff` and the t quantile has `n_eff − 1` degrees of freedom, with
/// `n_eff = n / τ` ([`effective_n`], [`autocorr_time`]). The whole autocorrelation sequence counts,
/// not only lag 1: a draft trace is white noise plus slow variation (soil over a second or more),
/// for which `n(1 − ρ₁)/(1 + ρ₁)` comes out several times too large. The lag-1 correlation is
/// reported beside it.
pub fn mean_ci_autocorr(x: &[f64], level: f64) -> MeanCi {
    let rho = lag1_autocorr(x);
    let tau = autocorr_time(x);
    mean_ci_from(x, level, if rho.is_finite() { rho } else { 0.0 }, |n| {
        effective_n(n, tau)
    })
}

/// Median of finite values, reordering `buf` (NaN when empty).
fn median_in_place(buf: &mut [f64]) -> f64 {
    let n = buf.len();
    if n == 0 {
        return f64::NAN;
    }
    let (lower, upper, _) = buf.select_nth_unstable_by(n / 2, f64::total_cmp);
    let upper = *upper;
    if n % 2 == 1 {
        upper
    } else {
        // The lower middle is the largest of the lower part.
        let low = lower.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (low + upper)
    }
}

/// Median of the finite values of `x` (NaN when there are none).
pub fn median(x: &[f64]) -> f64 {
    median_in_place(&mut finite(x))
}

/// Quantile `p ∈ [0, 1]` of the finite values of `x` with linear interpolation between order statistics
/// (type 7 of Hyndman & Fan, the default of R and NumPy). NaN when there are no finite values or `p` is
/// outside `[0, 1]`.
pub fn quantile(x: &[f64], p: f64) -> f64 {
    let mut v = finite(x);
    v.sort_by(f64::total_cmp);
    quantile_sorted(&v, p)
}

fn quantile_sorted(v: &[f64], p: f64) -> f64 {
    if v.is_empty() || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    let h = (v.len() - 1) as f64 * p;
    let k = h.floor() as usize;
    match v.get(k + 1) {
        Some(next) => v[k] + (h - k as f64) * (next - v[k]),
        None => v[k],
    }
}

/// Centred rolling median over samples `i − half_width ..= i + half_width`, truncated at the ends of
/// the slice, of the finite values in each window (NaN where a window holds none).
///
/// Cost is `O(n · half_width)`; fine for runs of minutes at 200 Hz.
pub fn rolling_median(x: &[f64], half_width: usize) -> Vec<f64> {
    let n = x.len();
    // A window wider than the slice is the slice (a huge width must not size the buffer).
    let half_width = half_width.min(n);
    let mut buf = Vec::with_capacity(2 * half_width + 1);
    (0..n)
        .map(|i| {
            buf.clear();
            let (a, b) = (i.saturating_sub(half_width), (i + half_width + 1).min(n));
            buf.extend(x[a..b].iter().copied().filter(|v| v.is_finite()));
            median_in_place(&mut buf)
        })
        .collect()
}

/// The sampling interval of a time axis: the median of the positive finite steps between neighbours
/// (robust to a dropped frame or a repeated stamp). `None` when there is no such step.
pub fn sample_interval(t: &[f64]) -> Option<f64> {
    let steps: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    let dt = median(&steps);
    dt.is_finite().then_some(dt)
}

/// How [`steady_window`] finds the steady part of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SteadyRule {
    /// Length of the centred rolling median, s.
    pub window_s: f64,
    /// Half-width of the steady band as a fraction of the reference level (0.25 = ±25 %).
    pub band: f64,
    /// Trimmed inside each band crossing, s.
    pub margin_s: f64,
    /// Shortest window accepted, s.
    pub min_len_s: f64,
}

impl Default for SteadyRule {
    /// 1 s rolling median, ±25 % band, 0.5 s margins, at least 1 s of steady state.
    fn default() -> Self {
        SteadyRule {
            window_s: 1.0,
            band: 0.25,
            margin_s: 0.5,
            min_len_s: 1.0,
        }
    }
}

impl SteadyRule {
    /// One sentence describing the rule with its numbers, for reports.
    pub fn describe(&self) -> String {
        format!(
            "centred {} s rolling median; steady from its first to its last sample within ±{} % of the \
             median level of the run's central half, trimmed by {} s inside each crossing; at least {} s",
            self.window_s,
            self.band * 100.0,
            self.margin_s,
            self.min_len_s
        )
    }
}

/// The steady-state window of a run as a half-open index range `start..end`.
///
/// A digging run enters the soil (force ramps up), holds, and leaves (force ramps down). The rule:
/// 1. the sampling interval `dt` is [`sample_interval`] of `t` (uniform sampling assumed);
/// 2. `m(t)` = centred rolling median of `x` over `rule.window_s` (clods and spikes shorter than half a
///    window barely move it; on a monotone ramp it equals the ramp itself, so crossings are not delayed);
/// 3. the reference level `L` = median of `m` over the central half of the run (indices n/4 … 3n/4),
///    which is inside the hold for any run that is at least half steady;
/// 4. steady from the first to the last sample with `|m − L| ≤ band · |L|` — excursions in the middle
///    (a big clod) stay inside the window, they are part of steady digging;
/// 5. each end that is a real crossing (not the first/last sample of the run) is moved inwards by
///    `rule.margin_s`, to drop the tail of the ramp. A run that is in band from its first to its last
///    sample is therefore returned whole: `(0, n)`.
///
/// `None` when `t` and `x` differ in length, the time axis has no positive step, there are fewer
/// finite samples than one rolling window, no sample is in band, or the window is shorter than
/// `rule.min_len_s`.
pub fn steady_window(t: &[f64], x: &[f64], rule: &SteadyRule) -> Option<(usize, usize)> {
    let n = x.len();
    if t.len() != n || n == 0 {
        return None;
    }
    let dt = sample_interval(t)?;
    let samples = |s: f64| -> usize {
        let k = (s / dt).round();
        if k.is_finite() && k > 0.0 {
            k.min(n as f64) as usize
        } else {
            0
        }
    };
    let half = samples(0.5 * rule.window_s).max(1);
    if x.iter().filter(|v| v.is_finite()).count() < 2 * half + 1 {
        return None;
    }
    let m = rolling_median(x, half);
    let level = median(&m[n / 4..(3 * n / 4).max(n / 4 + 1)]);
    if !level.is_finite() {
        return None;
    }
    let tol = rule.band.abs() * level.abs();
    let in_band = |v: &f64| v.is_finite() && (v - level).abs() <= tol;
    let first = m.iter().position(in_band)?;
    let last = m.iter().rposition(in_band)?;
    let margin = samples(rule.margin_s);
    let start = if first > 0 { first + margin } else { 0 };
    let end = if last + 1 < n {
        (last + 1).saturating_sub(margin)
    } else {
        n
    };
    if end <= start || ((end - start) as f64) * dt < rule.min_len_s {
        return None;
    }
    Some((start, end))
}

/// The Hampel filter's settings (see [`hampel`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HampelRule {
    /// Samples each side of the centre (window = 2 · half_width + 1).
    pub half_width: usize,
    /// Threshold in robust standard deviations.
    pub k: f64,
}

impl Default for HampelRule {
    /// ±100 samples (1 s at 200 Hz), k = 8: impact spikes only. A draft trace is skewed by its
    /// clods, and the textbook k = 3 clips their upper tail, biasing the mean low in proportion to
    /// the draft (about 0.4 % of it with the campaign generator's clods).
    fn default() -> Self {
        HampelRule {
            half_width: 100,
            k: 8.0,
        }
    }
}

impl HampelRule {
    /// One sentence describing the rule with its numbers, for reports.
    pub fn describe(&self) -> String {
        format!(
            "Hampel filter: flagged when |x − median| > {} · 1.4826 · MAD over a centred window of {} samples",
            self.k,
            2 * self.half_width + 1
        )
    }
}

/// The result of [`hampel`].
#[derive(Debug, Clone, PartialEq)]
pub struct Hampel {
    /// One flag per sample: true for an outlier (never for a non-finite sample, which is missing).
    pub flags: Vec<bool>,
    /// The rolling median of each sample's window: the usual replacement for a flagged sample.
    pub median: Vec<f64>,
}

/// Hampel filter: sample `i` is an outlier when `|xᵢ − mᵢ| > k · 1.4826 · MADᵢ`, with `mᵢ` and `MADᵢ` the
/// median and median absolute deviation of the finite samples in the centred window around `i`.
///
/// Why Hampel rather than fences on the whole run: the level changes along a run (ramps, clods), so
/// the reference must be local; the median and MAD have a 50 % breakdown point, so a burst of spikes
/// does not hide itself the way it inflates a mean and a standard deviation; and 1.4826 · MAD is a
/// consistent estimate of σ for Gaussian noise, so k = 3 flags about 0.3 % of clean samples.
///
/// Where a window's MAD is zero (flat or coarsely quantised stretches) the scale falls back to the
/// 1.4826 · median |xᵢ − mᵢ| of the whole series; if that is zero too, any deviation from the median
/// is flagged (the series is piecewise constant, so a deviation is the anomaly).
pub fn hampel(x: &[f64], rule: &HampelRule) -> Hampel {
    const MAD_TO_SIGMA: f64 = 1.4826;
    let n = x.len();
    let h = rule.half_width;
    let med = rolling_median(x, h);
    let dev: Vec<f64> = x.iter().zip(&med).map(|(v, m)| (v - m).abs()).collect();
    let global = MAD_TO_SIGMA * median(&dev);
    let mut buf = Vec::with_capacity(2 * h + 1);
    let flags = (0..n)
        .map(|i| {
            if !x[i].is_finite() || !med[i].is_finite() {
                return false;
            }
            buf.clear();
            let (a, b) = (i.saturating_sub(h), (i + h + 1).min(n));
            buf.extend(x[a..b].iter().filter(|v| v.is_finite()).map(|v| (v - med[i]).abs()));
            let mut scale = MAD_TO_SIGMA * median_in_place(&mut buf);
            if scale <= 0.0 && global.is_finite() {
                scale = global;
            }
            dev[i] > rule.k * scale
        })
        .collect();
    Hampel { flags, median: med }
}

/// Outlier flags with the default [`HampelRule`] (±100 samples, k = 3); see [`hampel`].
pub fn outliers(x: &[f64]) -> Vec<bool> {
    hampel(x, &HampelRule::default()).flags
}

/// Standard normal CDF Φ(z).
///
/// Through the complementary error function of Numerical Recipes (`erfcc`, Chebyshev fit, fractional
/// error below 1.2e-7 everywhere), accurate in the tails where `1 − erf` would cancel.
pub fn normal_cdf(z: f64) -> f64 {
    if z.is_nan() {
        return f64::NAN;
    }
    let x = -z / std::f64::consts::SQRT_2;
    // erfc(x) for x = −z/√2, so Φ(z) = erfc(x)/2.
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.5 * a);
    let poly = -a * a - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98 + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc_a = t * poly.exp();
    0.5 * if x >= 0.0 { erfc_a } else { 2.0 - erfc_a }
}

/// The most bins a histogram gets: a few wild samples would otherwise make Freedman–Diaconis ask for
/// thousands.
pub const MAX_BINS: usize = 200;

/// A histogram with equal-width bins and the normal distribution fitted to the same samples.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Histogram {
    /// Bin edges, `counts.len() + 1` of them, increasing; bins are `[eₖ, eₖ₊₁)`, the last one closed.
    pub edges: Vec<f64>,
    /// Samples per bin.
    pub counts: Vec<usize>,
    /// Finite samples (inside or outside the edges).
    pub n: usize,
    /// Non-finite samples skipped.
    pub skipped: usize,
    /// Finite samples outside the edges (only with caller-given edges).
    pub outside: usize,
    /// Mean of the fitted normal: the sample mean.
    pub normal_mean: f64,
    /// Standard deviation of the fitted normal: the sample standard deviation.
    pub normal_std: f64,
    /// Expected count per bin under the fitted normal: `n · (Φ(b) − Φ(a))`.
    pub expected: Vec<f64>,
}

/// Freedman–Diaconis bin count for the finite values of `x`: width `2 · IQR · n^(−1/3)`, bins
/// `⌈range / width⌉`, clamped to `1 ..= MAX_BINS`. Falls back to Sturges (`⌈log₂ n⌉ + 1`) when the
/// IQR is zero, and to 1 for fewer than two values or a zero range.
pub fn fd_bins(x: &[f64]) -> usize {
    let mut v = finite(x);
    v.sort_by(f64::total_cmp);
    fd_bins_sorted(&v)
}

fn fd_bins_sorted(v: &[f64]) -> usize {
    let n = v.len();
    if n < 2 {
        return 1;
    }
    let range = v[n - 1] - v[0];
    if range <= 0.0 {
        return 1;
    }
    let iqr = quantile_sorted(v, 0.75) - quantile_sorted(v, 0.25);
    let bins = if iqr > 0.0 {
        (range / (2.0 * iqr * (n as f64).powf(-1.0 / 3.0))).ceil()
    } else {
        (n as f64).log2().ceil() + 1.0
    };
    (bins as usize).clamp(1, MAX_BINS)
}

/// Histogram of the finite values of `x` over their range, with `bins` bins or, for `None`, the
/// Freedman–Diaconis count ([`fd_bins`]); with the normal fit. All values equal: one bin of width 1
/// centred on the value. No finite values: no bins.
pub fn histogram(x: &[f64], bins: Option<usize>) -> Histogram {
    let mut v = finite(x);
    v.sort_by(f64::total_cmp);
    let edges = match (v.first(), v.last()) {
        (Some(&lo), Some(&hi)) if hi > lo => {
            let k = bins.unwrap_or_else(|| fd_bins_sorted(&v)).clamp(1, MAX_BINS);
            let w = (hi - lo) / k as f64;
            // The last edge is the maximum itself, not lo + k·w, so rounding cannot leave it outside.
            (0..=k).map(|i| if i == k { hi } else { lo + w * i as f64 }).collect()
        }
        (Some(&lo), _) => vec![lo - 0.5, lo + 0.5],
        _ => Vec::new(),
    };
    histogram_on(x, &edges)
}

/// Histogram of the finite values of `x` on caller-given edges (at least two, finite, strictly
/// increasing; otherwise no bins and every value counts as outside) — e.g. the same edges for a measured
/// and a predicted trace so their histograms can be overlaid.
pub fn histogram_on(x: &[f64], edges: &[f64]) -> Histogram {
    let v = finite(x);
    let (normal_mean, normal_std) = mean_std(&v);
    let valid = edges.len() >= 2 && edges.iter().all(|e| e.is_finite()) && edges.windows(2).all(|w| w[1] > w[0]);
    let edges: Vec<f64> = if valid { edges.to_vec() } else { Vec::new() };
    let bins = edges.len().saturating_sub(1);
    let mut counts = vec![0usize; bins];
    let mut outside = 0;
    for &a in &v {
        let k = edges.partition_point(|e| *e <= a);
        if k >= 1 && k <= bins {
            counts[k - 1] += 1;
        } else if bins > 0 && a == edges[bins] {
            counts[bins - 1] += 1;
        } else {
            outside += 1;
        }
    }
    let expected = edges
        .windows(2)
        .map(|w| {
            let n = v.len() as f64;
            if normal_std > 0.0 {
                n * (normal_cdf((w[1] - normal_mean) / normal_std) - normal_cdf((w[0] - normal_mean) / normal_std))
            } else if normal_mean >= w[0] && normal_mean < w[1] {
                // A degenerate normal puts everything at its mean.
                n
            } else {
                0.0
            }
        })
        .collect();
    Histogram {
        edges,
        counts,
        n: v.len(),
        skipped: x.len() - v.len(),
        outside,
        normal_mean,
        normal_std,
        expected,
    }
}

/// A one-sided power spectral density.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Psd {
    /// Bin frequencies, Hz: `k · fs / segment_len` for `k = 0 ..= segment_len / 2`.
    pub freq_hz: Vec<f64>,
    /// Power density per bin, (units of x)² / Hz, one-sided (the integral over 0 … fs/2 is the variance).
    pub power: Vec<f64>,
    /// Samples per segment actually used.
    pub segment_len: usize,
    /// Segments averaged.
    pub segments: usize,
    /// Segments skipped because they held a non-finite sample.
    pub segments_skipped: usize,
}

/// A local maximum of a PSD.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Peak {
    /// Frequency of the bin, Hz.
    pub freq_hz: f64,
    /// Power density at the bin, units²/Hz.
    pub power: f64,
}

impl Psd {
    /// Bin spacing, Hz (NaN for an empty PSD).
    pub fn df(&self) -> f64 {
        match self.freq_hz.get(1) {
            Some(f) => f - self.freq_hz[0],
            None => f64::NAN,
        }
    }

    /// `Σ Pₖ · Δf`: the power in the band, ≈ the variance of the signal (Parseval).
    pub fn integral(&self) -> f64 {
        self.power.iter().sum::<f64>() * self.df()
    }

    /// The `k` highest dominant peaks, highest first: local maxima (above both neighbours; the last bin
    /// against its one neighbour) that are at least [`PEAK_OVER_MEDIAN`] times the median of the spectrum
    /// (so ripples of a noise floor are not reported) and at least [`PEAK_OF_HIGHEST`] of the highest
    /// peak (so the side lobes of a strong line are not either). The DC bin is left out: the mean was
    /// removed, and what is left there is the leakage of slow drift, not a vibration.
    pub fn peaks(&self, k: usize) -> Vec<Peak> {
        let p = &self.power;
        if p.len() < 2 {
            return Vec::new();
        }
        let floor = PEAK_OVER_MEDIAN * median(&p[1..]);
        let mut out: Vec<Peak> = (1..p.len())
            .filter(|&i| p[i] > p[i - 1] && p.get(i + 1).is_none_or(|next| p[i] >= *next) && p[i] >= floor)
            .map(|i| Peak {
                freq_hz: self.freq_hz[i],
                power: p[i],
            })
            .collect();
        out.sort_by(|a, b| b.power.total_cmp(&a.power));
        let highest = out.first().map_or(0.0, |q| q.power);
        out.retain(|q| q.power >= PEAK_OF_HIGHEST * highest);
        out.truncate(k);
        out
    }
}

/// A spectral peak must reach this multiple of the spectrum's median (6 dB above the typical level).
pub const PEAK_OVER_MEDIAN: f64 = 4.0;
/// A spectral peak must reach this fraction of the highest one (−20 dB; Hann side lobes are −31 dB).
pub const PEAK_OF_HIGHEST: f64 = 0.01;

/// `|Xₖ|²` for `k = 0 ..= N/2` of a real segment: radix-2 FFT for a power-of-two length, a direct
/// DFT with a twiddle table otherwise.
fn power_spectrum(seg: &[f64]) -> Vec<f64> {
    let n = seg.len();
    let half = n / 2;
    if n.is_power_of_two() {
        let (mut re, mut im) = (seg.to_vec(), vec![0.0; n]);
        fft_in_place(&mut re, &mut im);
        return (0..=half).map(|k| re[k] * re[k] + im[k] * im[k]).collect();
    }
    let tw: Vec<(f64, f64)> = (0..n)
        .map(|j| {
            let a = -2.0 * std::f64::consts::PI * j as f64 / n as f64;
            (a.cos(), a.sin())
        })
        .collect();
    (0..=half)
        .map(|k| {
            let (mut re, mut im) = (0.0, 0.0);
            for (j, v) in seg.iter().enumerate() {
                let (c, s) = tw[(j * k) % n];
                re += v * c;
                im += v * s;
            }
            re * re + im * im
        })
        .collect()
}

/// Iterative radix-2 decimation-in-time FFT (forward, e^{−2πi jk/N}); `re.len()` a power of two.
fn fft_in_place(re: &mut [f64], im: &mut [f64]) {
    let n = re.len();
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let a = -2.0 * std::f64::consts::PI / len as f64;
        for start in (0..n).step_by(len) {
            for k in 0..len / 2 {
                let (s, c) = (a * k as f64).sin_cos();
                let (p, q) = (start + k, start + k + len / 2);
                let (tr, ti) = (re[q] * c - im[q] * s, re[q] * s + im[q] * c);
                re[q] = re[p] - tr;
                im[q] = im[p] - ti;
                re[p] += tr;
                im[p] += ti;
            }
        }
        len <<= 1;
    }
}

/// Welch's averaged periodogram, matching `scipy.signal.welch(x, fs, nperseg=segment_len)` with its
/// defaults: periodic Hann window, 50 % overlap (step `segment_len − segment_len/2`), the mean removed
/// per segment (`detrend='constant'`), `scaling='density'` (`|X|² / (fs · Σw²)`), one-sided (doubled
/// except at DC and, for even lengths, Nyquist), segments averaged by their mean; trailing samples that
/// do not fill a segment are dropped.
///
/// A `segment_len` longer than the signal is cut to the signal's length (as scipy does). Segments that
/// hold a non-finite sample are skipped and counted. An empty PSD is returned for `fs` not positive and
/// finite, fewer than two samples, or `segment_len < 2`.
pub fn welch_psd(x: &[f64], fs: f64, segment_len: usize) -> Psd {
    let empty = |segment_len| Psd {
        freq_hz: Vec::new(),
        power: Vec::new(),
        segment_len,
        segments: 0,
        segments_skipped: 0,
    };
    if !(fs.is_finite() && fs > 0.0) || x.len() < 2 || segment_len < 2 {
        return empty(segment_len);
    }
    let n = segment_len.min(x.len());
    let step = n - n / 2;
    let w: Vec<f64> = (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos())
        .collect();
    let scale = 1.0 / (fs * w.iter().map(|v| v * v).sum::<f64>());
    let half = n / 2;
    let mut acc = vec![0.0; half + 1];
    let (mut used, mut skipped) = (0, 0);
    let mut start = 0;
    let mut seg = vec![0.0; n];
    while start + n <= x.len() {
        let raw = &x[start..start + n];
        start += step;
        if raw.iter().any(|v| !v.is_finite()) {
            skipped += 1;
            continue;
        }
        let mean = raw.iter().sum::<f64>() / n as f64;
        for ((s, v), wi) in seg.iter_mut().zip(raw).zip(&w) {
            *s = (v - mean) * wi;
        }
        for (a, p) in acc.iter_mut().zip(power_spectrum(&seg)) {
            *a += p;
        }
        used += 1;
    }
    if used == 0 {
        return Psd {
            segments_skipped: skipped,
            ..empty(n)
        };
    }
    let power = acc
        .iter()
        .enumerate()
        .map(|(k, a)| {
            let one_sided = if k == 0 || (n.is_multiple_of(2) && k == half) {
                1.0
            } else {
                2.0
            };
            a * scale * one_sided / used as f64
        })
        .collect();
    Psd {
        freq_hz: (0..=half).map(|k| k as f64 * fs / n as f64).collect(),
        power,
        segment_len: n,
        segments: used,
        segments_skipped: skipped,
    }
}

/// An ordinary least-squares straight line `y = intercept + slope · x`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LineFit {
    /// Pairs used (both values finite).
    pub n: usize,
    /// Pairs skipped (either value non-finite).
    pub skipped: usize,
    /// Effective number of independent pairs behind `slope_se` and `p_slope` (`n` for [`linear_fit`]).
    pub n_eff: f64,
    /// Slope, units of y per unit of x.
    pub slope: f64,
    /// Intercept, units of y.
    pub intercept: f64,
    /// Standard error of the slope.
    pub slope_se: f64,
    /// Degrees of freedom of the t statistic: `n_eff − 2`.
    pub df: f64,
    /// Coefficient of determination.
    pub r2: f64,
    /// Two-sided p-value of the slope against zero (t distribution, `df` degrees of freedom).
    pub p_slope: f64,
}

impl LineFit {
    /// Two-sided confidence interval of the slope at `level`: `slope ± t_{(1+level)/2, df} · slope_se`.
    pub fn slope_ci(&self, level: f64) -> (f64, f64) {
        if !(level > 0.0 && level < 1.0) {
            return (f64::NAN, f64::NAN);
        }
        let half = t_quantile(0.5 + 0.5 * level, self.df) * self.slope_se;
        (self.slope - half, self.slope + half)
    }
}

/// The finite pairs of `x` and `y` (the shorter length rules) and, aligned with the originals, `x` with
/// NaN wherever the pair is incomplete.
fn pairs(x: &[f64], y: &[f64]) -> (Vec<(f64, f64)>, Vec<f64>, usize) {
    let len = x.len().min(y.len());
    let masked: Vec<f64> = (0..len)
        .map(|i| {
            if x[i].is_finite() && y[i].is_finite() {
                x[i]
            } else {
                f64::NAN
            }
        })
        .collect();
    let p: Vec<(f64, f64)> = (0..len)
        .filter(|&i| masked[i].is_finite())
        .map(|i| (x[i], y[i]))
        .collect();
    let skipped = x.len().max(y.len()) - p.len();
    (p, masked, skipped)
}

/// Two-sided p-value of a slope against zero; a zero standard error (a perfect fit) gives 0 for a
/// non-zero slope and 1 for a zero one.
fn slope_p(slope: f64, se: f64, df: f64) -> f64 {
    if se > 0.0 {
        t_two_sided_p(slope / se, df)
    } else if slope == 0.0 {
        1.0
    } else {
        0.0
    }
}

/// OLS over finite pairs, treating them as independent.
fn fit_pairs(p: &[(f64, f64)], skipped: usize) -> LineFit {
    let n = p.len();
    let mut fit = LineFit {
        n,
        skipped,
        n_eff: n as f64,
        slope: f64::NAN,
        intercept: f64::NAN,
        slope_se: f64::NAN,
        df: n as f64 - 2.0,
        r2: f64::NAN,
        p_slope: f64::NAN,
    };
    if n < 3 {
        return fit;
    }
    let mx = p.iter().map(|a| a.0).sum::<f64>() / n as f64;
    let my = p.iter().map(|a| a.1).sum::<f64>() / n as f64;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in p {
        sxx += (a - mx) * (a - mx);
        sxy += (a - mx) * (b - my);
        syy += (b - my) * (b - my);
    }
    // A constant x is tested exactly: its Sxx is rounding noise (~n·ε²·x²), not zero.
    let x0 = p[0].0;
    if sxx <= 0.0 || p.iter().all(|a| a.0 == x0) {
        return fit;
    }
    fit.slope = sxy / sxx;
    fit.intercept = my - fit.slope * mx;
    let sse = p
        .iter()
        .map(|(a, b)| {
            let e = b - fit.intercept - fit.slope * a;
            e * e
        })
        .sum::<f64>();
    fit.r2 = if syy > 0.0 { 1.0 - sse / syy } else { f64::NAN };
    fit.slope_se = (sse / (n as f64 - 2.0) / sxx).sqrt();
    fit.p_slope = slope_p(fit.slope, fit.slope_se, fit.df);
    fit
}

/// Ordinary least squares of `y` on `x` over the pairs where both are finite, with the slope's
/// standard error and two-sided p-value treating the pairs as independent. Slope and the rest are NaN
/// with fewer than three pairs or a constant `x`.
pub fn linear_fit(x: &[f64], y: &[f64]) -> LineFit {
    let (p, _, skipped) = pairs(x, y);
    fit_pairs(&p, skipped)
}

/// As [`linear_fit`], with the slope's standard error and p-value corrected for autocorrelated
/// samples (a residual trace against a smooth covariate at 200 Hz).
///
/// The correction (Bretherton et al. 1999, J. Climate 12:1990) uses the autocorrelations of `x` and of
/// the fit's residuals at every lag: `n_eff = n / (1 + 2 Σ_k ρₓ(k) ρₑ(k))`, the sum truncated as in
/// [`autocorr_time`], clamped to `[3, n]`; `Var(slope)` is multiplied by `n / n_eff`, with `n_eff − 2`
/// degrees of freedom. Slope and intercept are the OLS ones.
pub fn linear_fit_autocorr(x: &[f64], y: &[f64]) -> LineFit {
    let (p, masked_x, skipped) = pairs(x, y);
    let mut fit = fit_pairs(&p, skipped);
    if !fit.slope.is_finite() {
        return fit;
    }
    // Residuals aligned with the original samples, NaN where a pair is incomplete, so lag-1 pairs are
    // true neighbours in time.
    let resid: Vec<f64> = masked_x
        .iter()
        .zip(y)
        .map(|(a, b)| b - fit.intercept - fit.slope * a)
        .collect();
    let (cx, _) = centred(&masked_x);
    let (ce, _) = centred(&resid);
    let (vx, ve): (f64, f64) = (cx.iter().map(|a| a * a).sum(), ce.iter().map(|a| a * a).sum());
    let tau = integrated_time(
        |k| autocorr_at(&cx, k, vx) * autocorr_at(&ce, k, ve),
        max_lag(masked_x.len()),
    );
    let n = fit.n as f64;
    let n_eff = effective_n(fit.n, tau).max(3.0);
    fit.n_eff = n_eff;
    fit.df = n_eff - 2.0;
    fit.slope_se *= (n / n_eff).sqrt();
    fit.p_slope = slope_p(fit.slope, fit.slope_se, fit.df);
    fit
}

/// Root mean square of the finite values of a residual (NaN when there are none).
pub fn rmse(residual: &[f64]) -> f64 {
    let v = finite(residual);
    if v.is_empty() {
        return f64::NAN;
    }
    (v.iter().map(|r| r * r).sum::<f64>() / v.len() as f64).sqrt()
}

/// Mean absolute value of the finite values of a residual (NaN when there are none).
pub fn mae(residual: &[f64]) -> f64 {
    let v = finite(residual);
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().map(|r| r.abs()).sum::<f64>() / v.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use shovel_sim::generate::Rng;

    /// A stationary AR(1) series `xᵢ = μ + φ (xᵢ₋₁ − μ) + εᵢ`, ε ~ N(0, 1).
    fn ar1(rng: &mut Rng, n: usize, mu: f64, phi: f64) -> Vec<f64> {
        let mut e = rng.normal() / (1.0 - phi * phi).sqrt();
        (0..n)
            .map(|_| {
                let v = mu + e;
                e = phi * e + rng.normal();
                v
            })
            .collect()
    }

    #[test]
    fn mean_ci_matches_the_t_table_and_skips_nan() {
        // t(0.975, 4) = 2.776445 (any t table); s = √2.5, so the half-width is 2.776445 · √(2.5/5).
        let x = [1.0, f64::NAN, 2.0, 3.0, f64::INFINITY, 4.0, 5.0];
        let ci = mean_ci(&x, 0.95);
        assert_eq!((ci.n, ci.skipped), (5, 2));
        assert!((ci.mean - 3.0).abs() < 1e-12);
        assert!((ci.std - 2.5f64.sqrt()).abs() < 1e-12);
        let half = 2.776_445 * (2.5f64 / 5.0).sqrt();
        assert!(
            (ci.lo - (3.0 - half)).abs() < 1e-5 && (ci.hi - (3.0 + half)).abs() < 1e-5,
            "{ci:?}"
        );
        let one = mean_ci(&[7.0, f64::NAN], 0.95);
        assert_eq!(one.mean, 7.0);
        assert!(one.lo.is_nan() && one.hi.is_nan());
        assert!(mean_ci(&[], 0.95).mean.is_nan());
        assert_eq!(one.overlaps(&ci), None);
    }

    #[test]
    fn effective_n_divides_by_the_autocorrelation_time_and_never_exceeds_n() {
        assert!((effective_n(1000, 3.0) - 1000.0 / 3.0).abs() < 1e-9);
        assert_eq!(effective_n(1000, 0.4), 1000.0);
        assert_eq!(effective_n(1000, f64::NAN), 1000.0);
        assert_eq!(effective_n(1000, 1e9), 2.0);
        // AR(1) with φ = 0.9: τ = (1 + φ)/(1 − φ) = 19.
        let mut rng = Rng::new(7);
        let x = ar1(&mut rng, 20_000, 0.0, 0.9);
        assert!((lag1_autocorr(&x) - 0.9).abs() < 0.02, "{}", lag1_autocorr(&x));
        let tau = autocorr_time(&x);
        assert!((tau / 19.0 - 1.0).abs() < 0.2, "τ {tau}");
        // White noise: τ near 1; constants and tiny series: 1.
        let w: Vec<f64> = (0..20_000).map(|_| rng.normal()).collect();
        assert!((autocorr_time(&w) - 1.0).abs() < 0.1, "{}", autocorr_time(&w));
        assert_eq!(autocorr_time(&[2.0; 50]), 1.0);
        assert_eq!(autocorr_time(&[1.0, f64::NAN]), 1.0);
    }

    /// White noise (sd `white`) plus an Ornstein–Uhlenbeck part (sd `slow`, correlation time `tc`
    /// samples): a draft trace's sensor noise and clods on top of the soil's slow variation.
    fn white_plus_slow(rng: &mut Rng, n: usize, white: f64, slow: f64, tc: f64) -> Vec<f64> {
        let phi = (-1.0 / tc).exp();
        let mut e = slow * rng.normal();
        (0..n)
            .map(|_| {
                e = phi * e + slow * (1.0 - phi * phi).sqrt() * rng.normal();
                e + white * rng.normal()
            })
            .collect()
    }

    #[test]
    fn the_interval_holds_for_white_noise_on_slow_variation_where_lag_one_fails() {
        // 20 N of noise over 15 N of variation correlated over 50 samples: ρ₁ ≈ 0.35, so the lag-1
        // formula takes 2000 samples for ~960 independent ones; the truth is near 55. Measured: 0.89
        // coverage (the estimate of τ runs a little low on 2000 samples), 0.355 with the lag-1 formula.
        let mut rng = Rng::new(23);
        let reps = 200;
        let (mut covered, mut lag1_covered) = (0, 0);
        for _ in 0..reps {
            let x = white_plus_slow(&mut rng, 2000, 20.0, 15.0, 50.0);
            let ci = mean_ci_autocorr(&x, 0.95);
            covered += usize::from(ci.lo <= 0.0 && 0.0 <= ci.hi);
            let rho = ci.lag1.clamp(0.0, 0.999);
            let half_lag1 = 1.96 * ci.std / (2000.0 * (1.0 - rho) / (1.0 + rho)).sqrt();
            lag1_covered += usize::from(ci.mean.abs() <= half_lag1);
        }
        let (covered, lag1_covered) = (covered as f64 / reps as f64, lag1_covered as f64 / reps as f64);
        eprintln!("white on slow: coverage {covered} (lag-1 formula {lag1_covered})");
        assert!(covered >= 0.85, "coverage {covered}");
        assert!(lag1_covered < 0.6, "lag-1 coverage {lag1_covered}");
    }

    #[test]
    fn autocorrelation_corrected_interval_covers_the_true_mean() {
        // AR(1) with φ = 0.9: the variance of the mean is (1 + φ)/(1 − φ) = 19 times the naive one, so
        // the naive 95 % interval covers the true mean only about 35 % of the time.
        let mut rng = Rng::new(11);
        let (reps, mu) = (300, 5.0);
        let (mut naive, mut corrected) = (0, 0);
        for _ in 0..reps {
            let x = ar1(&mut rng, 1000, mu, 0.9);
            let a = mean_ci(&x, 0.95);
            let b = mean_ci_autocorr(&x, 0.95);
            naive += usize::from(a.lo <= mu && mu <= a.hi);
            corrected += usize::from(b.lo <= mu && mu <= b.hi);
        }
        let (naive, corrected) = (naive as f64 / reps as f64, corrected as f64 / reps as f64);
        assert!((0.88..=0.99).contains(&corrected), "corrected coverage {corrected}");
        assert!(naive < 0.6, "naive coverage {naive}");
    }

    #[test]
    fn quantiles_and_medians_match_numpy_conventions() {
        // numpy.quantile([1, 2, 3, 4], 0.25) = 1.75 (linear interpolation, type 7).
        assert_eq!(quantile(&[4.0, 1.0, 3.0, 2.0], 0.25), 1.75);
        assert_eq!(quantile(&[4.0, 1.0, 3.0, 2.0], 1.0), 4.0);
        assert!(quantile(&[1.0], 1.5).is_nan());
        assert_eq!(median(&[3.0, f64::NAN, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&[f64::NAN]).is_nan());
    }

    #[test]
    fn rolling_median_follows_a_ramp_and_ignores_a_spike() {
        let x: Vec<f64> = (0..100).map(|i| 2.0 * i as f64).collect();
        let m = rolling_median(&x, 5);
        for i in 5..95 {
            assert_eq!(m[i], x[i]);
        }
        let mut y = vec![10.0; 50];
        y[20] = 1e6;
        y[30] = f64::NAN;
        assert!(rolling_median(&y, 3).iter().all(|v| *v == 10.0));
        assert!(rolling_median(&[f64::NAN; 4], 1).iter().all(|v| v.is_nan()));
    }

    /// A 6 s run at 200 Hz: 0 → 2000 N over 1 s, hold to 5 s, back to 0 at 6 s; noise, spikes, gaps.
    fn trapezoid(rng: &mut Rng) -> (Vec<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..1200).map(|i| i as f64 / 200.0).collect();
        let x = t
            .iter()
            .enumerate()
            .map(|(i, &s)| {
                let level = 2000.0 * s.min(1.0).min(6.0 - s);
                match i {
                    _ if i % 97 == 0 => f64::NAN,
                    _ if i % 211 == 0 => level + 1500.0,
                    _ => level + 50.0 * rng.normal(),
                }
            })
            .collect();
        (t, x)
    }

    #[test]
    fn steady_window_of_a_trapezoid_is_where_the_rule_says() {
        // The centred median of a monotone ramp is the ramp, so it crosses 1500 N (75 % of 2000 N) at
        // 0.75 s and 5.25 s; 0.5 s margins put the window at [1.25 s, 4.75 s).
        let (t, x) = trapezoid(&mut Rng::new(3));
        let (a, b) = steady_window(&t, &x, &SteadyRule::default()).expect("window");
        assert!((a as f64 - 250.0).abs() <= 4.0, "start {a}");
        assert!((b as f64 - 950.0).abs() <= 4.0, "end {b}");
    }

    #[test]
    fn steady_window_edge_cases() {
        let rule = SteadyRule::default();
        let t: Vec<f64> = (0..1000).map(|i| i as f64 / 200.0).collect();
        let mut rng = Rng::new(5);
        let flat: Vec<f64> = t.iter().map(|_| 1000.0 + 20.0 * rng.normal()).collect();
        assert_eq!(
            steady_window(&t, &flat, &rule),
            Some((0, 1000)),
            "all steady: the whole run"
        );
        assert_eq!(steady_window(&t, &[f64::NAN; 1000], &rule), None, "all NaN");
        assert_eq!(
            steady_window(&t[..150], &flat[..150], &rule),
            None,
            "shorter than one window"
        );
        assert_eq!(steady_window(&t[..10], &flat, &rule), None, "lengths differ");
        assert_eq!(steady_window(&[], &[], &rule), None);
        assert_eq!(steady_window(&[0.0; 1000], &flat, &rule), None, "no time step");
        // 0.8 s of hold between two 0.5 s ramps: the trimmed window is shorter than 1 s.
        let t2: Vec<f64> = (0..360).map(|i| i as f64 / 200.0).collect();
        let short: Vec<f64> = t2
            .iter()
            .map(|&s| 1000.0 * (s / 0.5).min(1.0).min((1.8 - s) / 0.5))
            .collect();
        assert_eq!(steady_window(&t2, &short, &rule), None, "too short a hold");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn steady_window_never_panics(x in proptest::collection::vec(
            prop_oneof![Just(f64::NAN), -1e4f64..1e4], 0..700)) {
            let t: Vec<f64> = (0..x.len()).map(|i| i as f64 * 0.005).collect();
            if let Some((a, b)) = steady_window(&t, &x, &SteadyRule::default()) {
                prop_assert!(a < b && b <= x.len());
            }
        }

        #[test]
        fn hampel_spares_gaussian_noise_and_catches_spikes(seed in any::<u64>(), spikes in 1usize..10,
                                                           amp in 10.0f64..30.0) {
            let mut rng = Rng::new(seed);
            let n = 1000;
            let mut x: Vec<f64> = (0..n).map(|_| 500.0 + 20.0 * rng.normal()).collect();
            let rule = HampelRule { half_width: 25, k: 3.0 };
            let clean = hampel(&x, &rule).flags.iter().filter(|f| **f).count();
            // P(|z| > 3) = 0.27 % for known σ; a 51-sample MAD is a noisy scale and neighbouring windows
            // share it, so flags come in clumps: over 20 000 seeds the count had mean 7 and maximum 23.
            // 5 % keeps this a check of the rule, not of the seed.
            let allowed = n / 20;
            prop_assert!(clean <= allowed, "{clean} of {n} clean samples flagged");
            let at: Vec<usize> = (0..spikes).map(|k| 40 + k * 97 + (rng.next_u64() % 20) as usize).collect();
            for (k, &i) in at.iter().enumerate() {
                x[i] += if k % 2 == 0 { amp * 20.0 } else { -amp * 20.0 };
            }
            let flags = hampel(&x, &rule).flags;
            for &i in &at {
                prop_assert!(flags[i], "spike at {i} missed");
            }
            prop_assert!(flags.iter().filter(|f| **f).count() <= spikes + allowed);
        }
    }

    #[test]
    fn hampel_on_flat_data_and_gaps() {
        let mut x = vec![100.0; 300];
        x[150] = 101.0;
        x[10] = f64::NAN;
        let flags = outliers(&x);
        assert_eq!(flags.iter().filter(|f| **f).count(), 1);
        assert!(flags[150] && !flags[10]);
        assert!(outliers(&[]).is_empty());
        assert!(outliers(&[f64::NAN; 5]).iter().all(|f| !f));
    }

    #[test]
    fn normal_cdf_matches_the_table() {
        // Φ values from any standard normal table (Abramowitz & Stegun 26.1).
        for (z, p) in [
            (0.0, 0.5),
            (1.0, 0.841_344_746),
            (1.96, 0.975_002_105),
            (-3.0, 0.001_349_898),
            (-6.0, 9.865_876e-10),
        ] {
            assert!(((normal_cdf(z) - p) / p).abs() < 2e-6, "Φ({z}) = {}", normal_cdf(z));
        }
        assert!((normal_cdf(2.5) + normal_cdf(-2.5) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn freedman_diaconis_by_hand() {
        // 0 … 99: IQR = 74.25 − 24.75 = 49.5, width = 2 · 49.5 / 100^(1/3) = 21.33, 99 / 21.33 → 5 bins.
        let x: Vec<f64> = (0..100).map(f64::from).collect();
        assert_eq!(fd_bins(&x), 5);
        let h = histogram(&x, None);
        assert_eq!(h.counts.len(), 5);
        assert_eq!(h.edges.len(), 6);
        assert_eq!((h.edges[0], h.edges[5]), (0.0, 99.0));
        // Width 19.8: [0, 19.8) holds 0 … 19, and the last bin includes 99.
        assert_eq!(h.counts, vec![20, 20, 20, 20, 20]);
        // Zero IQR → Sturges: 8 values → ⌈3⌉ + 1 = 4.
        assert_eq!(fd_bins(&[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 9.0]), 4);
    }

    #[test]
    fn histogram_of_gaussian_samples_agrees_with_its_normal_fit() {
        let mut rng = Rng::new(21);
        let mut x: Vec<f64> = (0..5000).map(|_| 2400.0 + 150.0 * rng.normal()).collect();
        x.push(f64::NAN);
        let h = histogram(&x, None);
        assert_eq!((h.n, h.skipped, h.outside), (5000, 1, 0));
        assert_eq!(h.counts.iter().sum::<usize>(), 5000);
        assert!((h.normal_mean - 2400.0).abs() < 10.0 && (h.normal_std - 150.0).abs() < 6.0);
        // Poisson scatter of each bin around its expectation.
        for (c, e) in h.counts.iter().zip(&h.expected) {
            assert!((*c as f64 - e).abs() <= 5.0 * e.sqrt() + 3.0, "count {c} expected {e}");
        }
        let constant = histogram(&[3.0, 3.0, f64::NAN], None);
        assert_eq!(
            (constant.counts.clone(), constant.expected.clone()),
            (vec![2], vec![2.0])
        );
        let bad = histogram_on(&[1.0, 2.0], &[1.0, 1.0]);
        assert!(bad.counts.is_empty() && bad.outside == 2);
        assert!(histogram(&[], None).counts.is_empty());
    }

    /// The direct definition of the DFT, for checking the fast paths.
    fn naive_power(x: &[f64]) -> Vec<f64> {
        let n = x.len() as f64;
        (0..=x.len() / 2)
            .map(|k| {
                let (mut re, mut im) = (0.0, 0.0);
                for (j, v) in x.iter().enumerate() {
                    let a = 2.0 * std::f64::consts::PI * (k * j) as f64 / n;
                    re += v * a.cos();
                    im -= v * a.sin();
                }
                re * re + im * im
            })
            .collect()
    }

    #[test]
    fn fft_and_table_dft_agree_with_the_definition() {
        let mut rng = Rng::new(1);
        for n in [2usize, 8, 64, 60, 45] {
            let x: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
            for (a, b) in power_spectrum(&x).iter().zip(naive_power(&x)) {
                assert!((a - b).abs() <= 1e-9 * (1.0 + b), "n = {n}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn welch_of_white_noise_integrates_to_its_variance() {
        let mut rng = Rng::new(9);
        let x: Vec<f64> = (0..16_384).map(|_| 100.0 + 30.0 * rng.normal()).collect();
        let psd = welch_psd(&x, 200.0, 256);
        assert_eq!((psd.segment_len, psd.segments, psd.power.len()), (256, 127, 129));
        assert_eq!(psd.freq_hz[128], 100.0);
        let var = mean_ci(&x, 0.95).std.powi(2);
        assert!((psd.integral() / var - 1.0).abs() < 0.05, "{} vs {var}", psd.integral());
        // White noise is flat at 2σ²/fs one-sided.
        let mid = psd.power[10..120].iter().sum::<f64>() / 110.0;
        assert!((mid / (2.0 * 900.0 / 200.0) - 1.0).abs() < 0.05, "{mid}");
        // A flat spectrum has no dominant peak.
        assert!(psd.peaks(3).is_empty(), "{:?}", psd.peaks(3));
    }

    #[test]
    fn welch_finds_a_sine_with_its_power() {
        // 12 Hz on a bin (N = 400, Δf = 0.5 Hz): the Hann peak is A²/2 / (ENBW · Δf) with ENBW = 1.5 bins,
        // i.e. A² N / (3 fs); the band around the peak holds A²/2.
        let fs = 200.0;
        let mut rng = Rng::new(4);
        let a = 100.0;
        let sine = |f: f64, rng: &mut Rng| -> Vec<f64> {
            (0..8000)
                .map(|i| 2000.0 + a * (2.0 * std::f64::consts::PI * f * i as f64 / fs).sin() + 5.0 * rng.normal())
                .collect()
        };
        let psd = welch_psd(&sine(12.0, &mut rng), fs, 400);
        let top = psd.peaks(3);
        assert_eq!(top[0].freq_hz, 12.0);
        let expected = a * a * 400.0 / (3.0 * fs);
        assert!(
            (top[0].power / expected - 1.0).abs() < 0.03,
            "{} vs {expected}",
            top[0].power
        );
        let band: f64 = psd.power[20..=28].iter().sum::<f64>() * psd.df();
        assert!((band / (a * a / 2.0) - 1.0).abs() < 0.03, "{band}");
        // Off a bin the peak lands on the nearest bin and the band still holds A²/2.
        let off = welch_psd(&sine(12.3, &mut rng), fs, 400);
        // One line, one peak: neither its side lobes nor the noise floor count.
        let peaks = off.peaks(3);
        assert_eq!(peaks.len(), 1, "{peaks:?}");
        assert!((peaks[0].freq_hz - 12.3).abs() <= 0.25);
        let band: f64 = off.power[19..=30].iter().sum::<f64>() * off.df();
        assert!((band / (a * a / 2.0) - 1.0).abs() < 0.03, "{band}");
    }

    #[test]
    fn welch_edge_cases() {
        let mut x: Vec<f64> = (0..1000).map(|i| (i as f64 * 0.3).sin()).collect();
        x[10] = f64::NAN;
        // Segments of 100 with step 50: the NaN at 10 sits in the first segment only.
        let psd = welch_psd(&x, 200.0, 100);
        assert_eq!((psd.segments, psd.segments_skipped), (18, 1));
        let short = welch_psd(&x[100..150], 200.0, 256);
        assert_eq!((short.segment_len, short.segments, short.power.len()), (50, 1, 26));
        assert!(welch_psd(&x, 0.0, 64).power.is_empty());
        assert!(welch_psd(&x, 200.0, 1).power.is_empty());
        assert!(welch_psd(&[f64::NAN; 100], 200.0, 50).power.is_empty());
    }

    /// Closed-form CDF of Student's t with 3 degrees of freedom.
    fn t3_cdf(t: f64) -> f64 {
        let r = t / 3f64.sqrt();
        0.5 + (r / (1.0 + r * r) + r.atan()) / std::f64::consts::PI
    }

    #[test]
    fn linear_fit_by_hand() {
        // x = 1…5, y = 2 4 5 4 5: Sxx = 10, Sxy = 6 → slope 0.6, intercept 2.2, SSE 2.4, SST 6.
        let f = linear_fit(&[1.0, 2.0, 3.0, 4.0, 5.0, f64::NAN], &[2.0, 4.0, 5.0, 4.0, 5.0, 1.0]);
        assert_eq!((f.n, f.skipped), (5, 1));
        assert!((f.slope - 0.6).abs() < 1e-12 && (f.intercept - 2.2).abs() < 1e-12);
        assert!((f.slope_se - 0.08f64.sqrt()).abs() < 1e-12);
        assert!((f.r2 - 0.6).abs() < 1e-12);
        let t = 0.6 / 0.08f64.sqrt();
        assert!((f.p_slope - 2.0 * (1.0 - t3_cdf(t))).abs() < 1e-9, "{}", f.p_slope);
        // t(0.975, 3) = 3.182446.
        let (lo, hi) = f.slope_ci(0.95);
        assert!((hi - lo - 2.0 * 3.182_446 * 0.08f64.sqrt()).abs() < 1e-5);
        let exact = linear_fit(&[0.0, 1.0, 2.0], &[3.0, 5.0, 7.0]);
        assert_eq!((exact.slope, exact.intercept, exact.p_slope), (2.0, 3.0, 0.0));
        assert!(linear_fit(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).slope.is_nan());
        // 9.56 is not a binary fraction: the mean of many copies is off by an ulp, and Sxx is not 0.
        assert!(linear_fit(&[9.56; 700], &(0..700).map(f64::from).collect::<Vec<_>>())
            .slope
            .is_nan());
        assert!(linear_fit(&[1.0, 2.0], &[1.0, 2.0]).slope.is_nan());
    }

    #[test]
    fn autocorrelation_corrected_slope_test_holds_its_level() {
        // No true slope; AR(1) errors against a smooth covariate (a ramp in time). The naive test rejects
        // far more often than 5 %; the corrected one close to 5 %.
        let mut rng = Rng::new(17);
        let reps = 300;
        let cov: Vec<f64> = (0..1000).map(|i| 0.2 * i as f64 / 200.0).collect();
        let (mut naive, mut corrected) = (0, 0);
        for _ in 0..reps {
            let e = ar1(&mut rng, 1000, 0.0, 0.9);
            naive += usize::from(linear_fit(&cov, &e).p_slope < 0.05);
            corrected += usize::from(linear_fit_autocorr(&cov, &e).p_slope < 0.05);
        }
        let (naive, corrected) = (naive as f64 / reps as f64, corrected as f64 / reps as f64);
        assert!(corrected <= 0.12, "corrected false-positive rate {corrected}");
        assert!(naive >= 0.3, "naive false-positive rate {naive}");
        // The same with white noise on slow variation, against a slow sine (ρₓ · ρₑ ≈ 0.35 at lag 1).
        let cov: Vec<f64> = (0..2000).map(|i| (i as f64 / 300.0).sin()).collect();
        let mut corrected = 0;
        for _ in 0..reps {
            let e = white_plus_slow(&mut rng, 2000, 20.0, 15.0, 50.0);
            corrected += usize::from(linear_fit_autocorr(&cov, &e).p_slope < 0.05);
        }
        let corrected = corrected as f64 / reps as f64;
        eprintln!("white on slow: slope false-positive rate {corrected}");
        assert!(
            corrected <= 0.12,
            "corrected false-positive rate, white on slow {corrected}"
        );
    }

    #[test]
    fn rmse_and_mae_skip_gaps() {
        assert!((rmse(&[3.0, -4.0, f64::NAN]) - 12.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(mae(&[3.0, -4.0, f64::NAN]), 3.5);
        assert!(rmse(&[]).is_nan() && mae(&[f64::NAN]).is_nan());
    }
}
