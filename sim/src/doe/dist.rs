//! The F and Student t distributions (CDF, upper tail, quantiles) through the regularized
//! incomplete beta function, for the p-values of the ANOVA and the coefficient table.
//!
//! `ln Γ` is Lanczos' approximation (g = 7, 9 coefficients, relative error about 1e-15) and
//! `I_x(a, b)` is the continued fraction of Numerical Recipes evaluated by the modified Lentz method,
//! switched to `1 − I_{1−x}(b, a)` past the mean so it converges fast. Upper tails are computed from the
//! complementary beta directly, never as `1 − cdf`, so tiny p-values keep their relative precision.
//! Degrees of freedom are `f64` so large or non-integer values are accepted.

use std::f64::consts::PI;

/// Lanczos coefficients for g = 7, n = 9 (the widely used set of P. Godfrey).
const LANCZOS: [f64; 9] = [
    0.999_999_999_999_809_9,
    676.520_368_121_885_1,
    -1_259.139_216_722_402_8,
    771.323_428_777_653_1,
    -176.615_029_162_140_6,
    12.507_343_278_686_905,
    -0.138_571_095_265_720_12,
    9.984_369_578_019_572e-6,
    1.505_632_735_149_311_6e-7,
];

/// Natural logarithm of the gamma function for `x > 0` (NaN otherwise).
pub fn ln_gamma(x: f64) -> f64 {
    if x.is_nan() || x <= 0.0 {
        return f64::NAN;
    }
    if x < 0.5 {
        // Reflection keeps the series in its accurate range: Γ(x)Γ(1−x) = π / sin(πx).
        return (PI / (PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = LANCZOS[0];
    let t = x + 7.5;
    for (i, c) in LANCZOS.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Stirling-series remainder lnΓ(x) − [(x − ½) ln x − x + ½ ln 2π] for x ≥ 10 (error < 1e-17).
fn ln_gamma_correction(x: f64) -> f64 {
    // B₂ₙ / (2n (2n − 1)) for n = 1 … 8.
    const C: [f64; 8] = [
        1.0 / 12.0,
        -1.0 / 360.0,
        1.0 / 1260.0,
        -1.0 / 1680.0,
        1.0 / 1188.0,
        -691.0 / 360_360.0,
        1.0 / 156.0,
        -3617.0 / 122_400.0,
    ];
    let x2 = 1.0 / (x * x);
    C.iter().rev().fold(0.0, |acc, c| acc * x2 + c) / x
}

/// `ln B(a, b)`, arranged as R's `lbeta` so large arguments do not cancel: for a, b ≥ 10 the
/// Stirling terms are combined analytically and only the small remainders are subtracted.
fn ln_beta(a: f64, b: f64) -> f64 {
    let (p, q) = if a < b { (a, b) } else { (b, a) };
    let half_ln_2pi = 0.5 * (2.0 * PI).ln();
    if p >= 10.0 {
        let corr = ln_gamma_correction(p) + ln_gamma_correction(q) - ln_gamma_correction(p + q);
        half_ln_2pi - 0.5 * q.ln() + corr + (p - 0.5) * (p / (p + q)).ln() + q * (-p / (p + q)).ln_1p()
    } else if q >= 10.0 {
        let corr = ln_gamma_correction(q) - ln_gamma_correction(p + q);
        ln_gamma(p) + corr + p - p * (p + q).ln() + (q - 0.5) * (-p / (p + q)).ln_1p()
    } else {
        ln_gamma(p) + ln_gamma(q) - ln_gamma(p + q)
    }
}

/// Continued fraction for `I_x(a, b)` (Numerical Recipes `betacf`), modified Lentz.
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    const EPS: f64 = 1e-16;
    // Converges in O(sqrt(max(a, b))) terms; the cap only guards against non-finite input.
    const MAX_ITER: usize = 1_000_000;
    let qab = a + b;
    let qap = a + 1.0;
    let qam = a - 1.0;
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..MAX_ITER {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() <= EPS {
            break;
        }
    }
    h
}

/// `(I_x(a, b), 1 − I_x(a, b))`, both computed without cancellation.
fn inc_beta_pair(a: f64, b: f64, x: f64) -> (f64, f64) {
    inc_beta_pair_xy(a, b, x, 1.0 - x)
}

/// As [`inc_beta_pair`] with `y = 1 − x` given separately: the caller often knows the smaller of the
/// two to full relative precision (e.g. d1·F/(d2 + d1·F)), and `a ln x` with large `a` needs it.
fn inc_beta_pair_xy(a: f64, b: f64, x: f64, y: f64) -> (f64, f64) {
    if !(a > 0.0 && b > 0.0) || x.is_nan() || y.is_nan() {
        return (f64::NAN, f64::NAN);
    }
    if x <= 0.0 {
        return (0.0, 1.0);
    }
    if y <= 0.0 {
        return (1.0, 0.0);
    }
    let (ln_x, ln_y) = if x < y {
        (x.ln(), (-x).ln_1p())
    } else {
        ((-y).ln_1p(), y.ln())
    };
    let front = (a * ln_x + b * ln_y - ln_beta(a, b)).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        let lower = front * beta_cf(a, b, x) / a;
        (lower, 1.0 - lower)
    } else {
        let upper = front * beta_cf(b, a, y) / b;
        (1.0 - upper, upper)
    }
}

/// The regularized incomplete beta function `I_x(a, b)` for `a, b > 0` (NaN for invalid input).
pub fn reg_inc_beta(a: f64, b: f64, x: f64) -> f64 {
    inc_beta_pair(a, b, x).0
}

/// The inverse of `I_x(a, b)` in `x`: the `x` with `I_x(a, b) = p` (NaN for invalid input).
///
/// Bisection on `[0, 1]` (`I` is monotone), run to the resolution of `f64`; robust for any shape.
pub fn inv_reg_inc_beta(a: f64, b: f64, p: f64) -> f64 {
    if !(a > 0.0 && b > 0.0 && (0.0..=1.0).contains(&p)) {
        return f64::NAN;
    }
    if p == 0.0 {
        return 0.0;
    }
    if p == 1.0 {
        return 1.0;
    }
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    for _ in 0..1100 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if reg_inc_beta(a, b, mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

fn valid_df(df: f64) -> bool {
    df > 0.0 && !df.is_nan()
}

/// u = d2/(d2 + d1 x) and 1 − u = d1 x/(d2 + d1 x), each to full relative precision.
fn f_beta_args(x: f64, d1: f64, d2: f64) -> (f64, f64) {
    let s = d2 + d1 * x;
    (d2 / s, d1 * x / s)
}

/// (P(F > x), P(F ≤ x)) of the F distribution: I_{d1 x / (d1 x + d2)}(d1/2, d2/2) and its
/// complement, each taken in its own argument so neither loses digits.
fn f_tails(x: f64, d1: f64, d2: f64) -> (f64, f64) {
    if !valid_df(d1) || !valid_df(d2) || x.is_nan() {
        return (f64::NAN, f64::NAN);
    }
    if x <= 0.0 {
        return (1.0, 0.0);
    }
    if x.is_infinite() {
        return (0.0, 1.0);
    }
    let (u, v) = f_beta_args(x, d1, d2);
    inc_beta_pair_xy(d2 / 2.0, d1 / 2.0, u, v)
}

/// CDF of the F distribution with `(d1, d2)` degrees of freedom at `x`.
pub fn f_cdf(x: f64, d1: f64, d2: f64) -> f64 {
    f_tails(x, d1, d2).1
}

/// Upper tail `P(F > x)` of the F distribution: the p-value of an F statistic.
pub fn f_sf(x: f64, d1: f64, d2: f64) -> f64 {
    f_tails(x, d1, d2).0
}

/// Quantile of the F distribution: the `x` with `f_cdf(x, d1, d2) = p`.
pub fn f_quantile(p: f64, d1: f64, d2: f64) -> f64 {
    if !valid_df(d1) || !valid_df(d2) || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    // Invert in the variable u = d2/(d2 + d1 x) whose upper tail is the F CDF.
    let u = inv_reg_inc_beta(d2 / 2.0, d1 / 2.0, 1.0 - p);
    if u <= 0.0 {
        return f64::INFINITY;
    }
    d2 * (1.0 - u) / (d1 * u)
}

/// CDF of Student's t distribution with `df` degrees of freedom at `t`.
pub fn t_cdf(t: f64, df: f64) -> f64 {
    if !valid_df(df) || t.is_nan() {
        return f64::NAN;
    }
    let tail = 0.5 * t_two_sided_p(t, df);
    if t > 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

/// Upper tail `P(T > t)` of Student's t distribution.
pub fn t_sf(t: f64, df: f64) -> f64 {
    t_cdf(-t, df)
}

/// Two-sided p-value `P(|T| > |t|)` of a t statistic.
pub fn t_two_sided_p(t: f64, df: f64) -> f64 {
    if !valid_df(df) || t.is_nan() {
        return f64::NAN;
    }
    if t.is_infinite() {
        return 0.0;
    }
    let s = df + t * t;
    inc_beta_pair_xy(df / 2.0, 0.5, df / s, t * t / s).0
}

/// Quantile of Student's t distribution: the `t` with `t_cdf(t, df) = p`.
pub fn t_quantile(p: f64, df: f64) -> f64 {
    if !valid_df(df) || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    if p == 0.5 {
        return 0.0;
    }
    let tail = if p > 0.5 { 1.0 - p } else { p };
    if tail == 0.0 {
        return if p > 0.5 { f64::INFINITY } else { f64::NEG_INFINITY };
    }
    // 2·tail = I_z(df/2, 1/2) with z = df/(df + t²).
    let z = inv_reg_inc_beta(df / 2.0, 0.5, 2.0 * tail);
    let t = (df * (1.0 - z) / z).sqrt();
    if p > 0.5 {
        t
    } else {
        -t
    }
}
