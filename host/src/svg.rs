//! Small SVG charts for the HTML reports: horizontal bars with limit lines, x–y plots (points and
//! curves) and heat maps. Self-contained strings, no scripts, readable in any browser.

use std::fmt::Write;

/// Escapes text for XML.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Formats a number compactly for axis labels and tables ("—" for NaN or infinite: no value).
pub fn num(x: f64) -> String {
    if !x.is_finite() {
        "—".into()
    } else if x == 0.0 {
        "0".into()
    } else if x.abs() >= 1e4 || x.abs() < 1e-3 {
        format!("{x:.2e}")
    } else {
        let s = format!("{x:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// `x` with `decimals` decimals, or "—" when it is NaN or infinite (tables).
pub fn fixed(x: f64, decimals: usize) -> String {
    if x.is_finite() {
        format!("{x:.decimals$}")
    } else {
        "—".into()
    }
}

/// A unit for reading: exponents raised ("s2" → "s²", "m-4" → "m⁻⁴") and the factors of a
/// product joined by "·" ("N s2 m-2" → "N·s²·m⁻²"); anything that is not a plain product of
/// symbols ("% (wet basis)", "N/K") is left as it is.
pub fn unit(u: &str) -> String {
    let factor = |t: &str| {
        let k = t.find(|c: char| c == '-' || c.is_ascii_digit()).unwrap_or(t.len());
        let (sym, exp) = t.split_at(k);
        let exp_ok = exp.is_empty() || exp.trim_start_matches('-').chars().all(|c| c.is_ascii_digit()) && exp != "-";
        (!sym.is_empty() && sym.chars().all(char::is_alphabetic) && exp_ok).then(|| {
            let sup: String = exp
                .chars()
                .map(|c| match c {
                    '-' => '⁻',
                    d => ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'][d as usize - '0' as usize],
                })
                .collect();
            format!("{sym}{sup}")
        })
    };
    let parts: Option<Vec<String>> = u.split(' ').map(factor).collect();
    match parts {
        Some(p) if !p.is_empty() => p.join("·"),
        _ => u.to_string(),
    }
}

/// Axis ticks over [lo, hi]: multiples of a step of 1, 2 or 5 × 10ᵏ, about `target` of them
/// (at least two when the range is finite and not empty), with their labels all given the
/// step's decimals.
pub fn ticks(lo: f64, hi: f64, target: usize) -> Vec<(f64, String)> {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return if lo.is_finite() {
            vec![(lo, num(lo))]
        } else {
            Vec::new()
        };
    }
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    // The step whose number of intervals is nearest the target (the larger step on a tie).
    let step = [10.0, 5.0, 2.0, 1.0]
        .iter()
        .map(|m| m * mag)
        .min_by(|a, b| {
            (span / a - target as f64)
                .abs()
                .total_cmp(&(span / b - target as f64).abs())
        })
        .unwrap_or(mag);
    let sci = step.abs() >= 1e5 || step.abs() < 1e-4;
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let label = |x: f64| {
        if sci {
            format!("{x:.1e}")
        } else {
            // A tick on zero prints "0", not "-0.0".
            format!("{:.decimals$}", if x.abs() < 0.5 * step { 0.0 } else { x })
        }
    };
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last.max(first))
        .map(|k| k as f64 * step)
        .filter(|&x| x <= hi + 1e-9 * span)
        .map(|x| (x, label(x)))
        .collect()
}

/// Vertical grid lines at the round ticks of [x0, x1] (`sx` to the page), from the frame's top to
/// `bottom`, each labelled below it.
fn x_grid(s: &mut String, x0: f64, x1: f64, sx: impl Fn(f64) -> f64, bottom: f64) {
    for (x, label) in ticks(x0, x1, 6) {
        let _ = write!(
            s,
            "<line x1=\"{0:.1}\" y1=\"{T}\" x2=\"{0:.1}\" y2=\"{1:.1}\" stroke=\"#e4e4e4\"/>\
             <text x=\"{0:.1}\" y=\"{2:.1}\" text-anchor=\"middle\">{3}</text>",
            sx(x),
            bottom,
            bottom + 14.0,
            esc(&label)
        );
    }
}

const W: f64 = 560.0;
const H: f64 = 320.0;
const L: f64 = 70.0;
const R: f64 = 20.0;
const T: f64 = 30.0;
const B: f64 = 45.0;

fn frame(title: &str, height: f64) -> String {
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{height}\" viewBox=\"0 0 {W} {height}\" \
         font-family=\"sans-serif\" font-size=\"11\"><text x=\"{}\" y=\"16\" text-anchor=\"middle\" font-size=\"13\">{}</text>",
        W / 2.0,
        esc(title)
    )
}

/// Horizontal bars (label, value ≥ 0), largest first as given, with vertical reference lines
/// (label, value) — a Pareto chart of |t| values with the t and Bonferroni limits.
pub fn bars(title: &str, items: &[(String, f64)], lines: &[(String, f64)]) -> String {
    // Below the bars: the value axis, then one row per line label.
    let axis = T + 22.0 * items.len().max(1) as f64;
    let height = axis + 14.0 + B + 13.0 * lines.len() as f64;
    let mut s = frame(title, height);
    let max = items
        .iter()
        .map(|x| x.1)
        .chain(lines.iter().map(|x| x.1))
        .fold(0.0, f64::max)
        .max(1e-300);
    let sx = |v: f64| L + 80.0 + (W - L - 80.0 - R) * v / max;
    for (k, (label, v)) in items.iter().enumerate() {
        let y = T + 22.0 * k as f64;
        let _ = write!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text><rect x=\"{}\" y=\"{}\" width=\"{:.1}\" height=\"16\" fill=\"#4a7ab7\"/>",
            L + 75.0,
            y + 12.0,
            esc(label),
            L + 80.0,
            y,
            (sx(*v) - L - 80.0).max(0.0)
        );
    }
    for (x, label) in ticks(0.0, max, 5) {
        let _ = write!(
            s,
            "<line x1=\"{0:.1}\" y1=\"{1:.1}\" x2=\"{0:.1}\" y2=\"{2:.1}\" stroke=\"#888\"/>\
             <text x=\"{0:.1}\" y=\"{3:.1}\" text-anchor=\"middle\" fill=\"#555\">{4}</text>",
            sx(x),
            axis,
            axis + 4.0,
            axis + 15.0,
            esc(&label)
        );
    }
    for (n, (label, v)) in lines.iter().enumerate() {
        let x = sx(*v);
        // Labels of neighbouring lines on alternate rows.
        let row = 13.0 * n as f64;
        let _ = write!(
            s,
            "<line x1=\"{x:.1}\" y1=\"{T}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#c33\" stroke-dasharray=\"4 3\"/>\
             <text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\" fill=\"#c33\">{} {}</text>",
            height - B + 5.0,
            height - B + 18.0 + row,
            esc(label),
            num(*v)
        );
    }
    s.push_str("</svg>");
    s
}

/// One series of an x–y plot.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points.
    pub points: &'a [(f64, f64)],
    /// Joined by a line (else markers only).
    pub line: bool,
    /// Stroke/fill colour.
    pub colour: &'a str,
}

/// An x–y plot with axes, ticks and a legend.
pub fn plot(title: &str, xlabel: &str, ylabel: &str, series: &[Series<'_>]) -> String {
    let mut s = frame(title, H);
    let pts = series
        .iter()
        .flat_map(|x| x.points.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in pts {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1e-300 {
        x1 = x0 + 1.0;
    }
    if y1 - y0 < 1e-300 {
        y0 -= 0.5;
        y1 += 0.5;
    }
    let pad = 0.05 * (y1 - y0);
    let (y0, y1) = (y0 - pad, y1 + pad);
    let sx = |x: f64| L + (W - L - R) * (x - x0) / (x1 - x0);
    let sy = |y: f64| H - B - (H - T - B) * (y - y0) / (y1 - y0);
    let _ = write!(
        s,
        "<rect x=\"{L}\" y=\"{T}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#888\"/>",
        W - L - R,
        H - T - B
    );
    // Light grid lines at the ticks, labels outside the frame.
    x_grid(&mut s, x0, x1, sx, H - B);
    for (y, label) in ticks(y0, y1, 5) {
        let _ = write!(
            s,
            "<line x1=\"{L}\" y1=\"{0:.1}\" x2=\"{1:.1}\" y2=\"{0:.1}\" stroke=\"#e4e4e4\"/>\
             <text x=\"{2:.1}\" y=\"{3:.1}\" text-anchor=\"end\">{4}</text>",
            sy(y),
            W - R,
            L - 4.0,
            sy(y) + 4.0,
            esc(&label)
        );
    }
    let _ = write!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>\
         <text x=\"14\" y=\"{:.1}\" text-anchor=\"middle\" transform=\"rotate(-90 14 {:.1})\">{}</text>",
        (L + W - R) / 2.0,
        H - 10.0,
        esc(xlabel),
        (T + H - B) / 2.0,
        (T + H - B) / 2.0,
        esc(ylabel)
    );
    // The legend's backdrop, so the curves under it do not cross its text.
    let widest = series.iter().map(|x| x.label.chars().count()).max().unwrap_or(0) as f64;
    let legend_backdrop = format!(
        "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#fff\" opacity=\"0.8\"/>",
        L + 4.0,
        T + 3.0,
        24.0 + 6.5 * widest,
        14.0 * series.len() as f64 + 2.0
    );
    let mut legend = String::new();
    for (k, ser) in series.iter().enumerate() {
        let ok: Vec<&(f64, f64)> = ser
            .points
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        if ser.line {
            let d: Vec<String> = ok.iter().map(|p| format!("{:.1},{:.1}", sx(p.0), sy(p.1))).collect();
            let _ = write!(
                s,
                "<polyline points=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.5\"/>",
                d.join(" "),
                ser.colour
            );
        } else {
            for p in &ok {
                let _ = write!(
                    s,
                    "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{}\"/>",
                    sx(p.0),
                    sy(p.1),
                    ser.colour
                );
            }
        }
        let _ = write!(
            legend,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"10\" height=\"10\" fill=\"{}\"/><text x=\"{:.1}\" y=\"{:.1}\">{}</text>",
            L + 8.0,
            T + 6.0 + 14.0 * k as f64,
            ser.colour,
            L + 22.0,
            T + 15.0 + 14.0 * k as f64,
            esc(ser.label)
        );
    }
    if !series.is_empty() {
        s.push_str(&legend_backdrop);
        s.push_str(&legend);
    }
    s.push_str("</svg>");
    s
}

/// One row of a strip chart: a sample's values, with its mean and the half-width of its
/// interval.
pub struct Strip<'a> {
    /// Row label.
    pub label: String,
    /// The values, one dot each.
    pub values: &'a [f64],
    /// Their mean.
    pub mean: f64,
    /// Half-width of the mean's interval, if there is one.
    pub half_width: Option<f64>,
}

/// A strip chart: one row of dots per sample (spread vertically so equal values stay visible),
/// its mean and interval in black, a `target` line and a shaded `band` about it.
pub fn strips(title: &str, xlabel: &str, rows: &[Strip<'_>], target: f64, band: (f64, f64)) -> String {
    const ROW: f64 = 28.0;
    let label_w = 120.0;
    let height = T + B + ROW * rows.len().max(1) as f64;
    let mut s = frame(title, height);
    let (mut x0, mut x1) = (band.0.min(target), band.1.max(target));
    for v in rows.iter().flat_map(|r| r.values.iter()).filter(|v| v.is_finite()) {
        (x0, x1) = (x0.min(*v), x1.max(*v));
    }
    if !(x0.is_finite() && x1.is_finite()) || x1 - x0 < 1e-300 {
        (x0, x1) = (target - 1.0, target + 1.0);
    }
    let pad = 0.03 * (x1 - x0);
    let (x0, x1) = (x0 - pad, x1 + pad);
    let (left, right, bottom) = (label_w, W - R, height - B);
    let sx = |x: f64| left + (right - left) * (x - x0) / (x1 - x0);
    let _ = write!(
        s,
        "<rect x=\"{:.1}\" y=\"{T}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#e3f2e1\"/>",
        sx(band.0.max(x0)),
        (sx(band.1.min(x1)) - sx(band.0.max(x0))).max(0.0),
        bottom - T
    );
    x_grid(&mut s, x0, x1, sx, bottom);
    for (k, r) in rows.iter().enumerate() {
        let yc = T + ROW * (k as f64 + 0.5);
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            left - 6.0,
            yc + 4.0,
            esc(&r.label)
        );
        for (n, v) in r.values.iter().enumerate().filter(|(_, v)| v.is_finite()) {
            // A fixed spread by index (the golden-ratio sequence), not random: the same report twice.
            let dy = ((n as f64 * 0.618_034).fract() - 0.5) * (ROW - 10.0);
            let _ = write!(
                s,
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"2.2\" fill=\"#4a7ab7\" opacity=\"0.6\"/>",
                sx(*v),
                yc + dy
            );
        }
        if r.mean.is_finite() {
            if let Some(h) = r.half_width.filter(|h| h.is_finite()) {
                let _ = write!(
                    s,
                    "<line x1=\"{:.1}\" y1=\"{yc:.1}\" x2=\"{:.1}\" y2=\"{yc:.1}\" stroke=\"#000\" stroke-width=\"2.5\"/>",
                    sx(r.mean - h),
                    sx(r.mean + h)
                );
            }
            let _ = write!(
                s,
                "<line x1=\"{0:.1}\" y1=\"{1:.1}\" x2=\"{0:.1}\" y2=\"{2:.1}\" stroke=\"#000\" stroke-width=\"2.5\"/>",
                sx(r.mean),
                yc - 9.0,
                yc + 9.0
            );
        }
    }
    let _ = write!(
        s,
        "<line x1=\"{0:.1}\" y1=\"{T}\" x2=\"{0:.1}\" y2=\"{1:.1}\" stroke=\"#c33\" stroke-dasharray=\"4 3\"/>\
         <rect x=\"{left}\" y=\"{T}\" width=\"{2:.1}\" height=\"{3:.1}\" fill=\"none\" stroke=\"#888\"/>\
         <text x=\"{4:.1}\" y=\"{5:.1}\" text-anchor=\"middle\">{6}</text>",
        sx(target),
        bottom,
        right - left,
        bottom - T,
        (left + right) / 2.0,
        height - 12.0,
        esc(xlabel)
    );
    s.push_str("</svg>");
    s
}

/// A heat map of `f` over [x0, x1] × [y0, y1] on an n × n grid, with marked contour cells where
/// `f` crosses any of `levels`.
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    title: &str,
    xlabel: &str,
    ylabel: &str,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    n: usize,
    f: impl Fn(f64, f64) -> f64,
    levels: &[f64],
) -> String {
    let mut s = frame(title, H);
    let n = n.max(2);
    let cx = |i: usize| x0 + (x1 - x0) * (i as f64 + 0.5) / n as f64;
    let cy = |j: usize| y0 + (y1 - y0) * (j as f64 + 0.5) / n as f64;
    let v: Vec<Vec<f64>> = (0..n).map(|j| (0..n).map(|i| f(cx(i), cy(j))).collect()).collect();
    let (lo, hi) = v
        .iter()
        .flatten()
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, &x| (a.0.min(x), a.1.max(x)));
    let span = (hi - lo).max(1e-300);
    let (pw, ph) = ((W - L - R - 60.0) / n as f64, (H - T - B) / n as f64);
    for (j, row) in v.iter().enumerate() {
        for (i, &z) in row.iter().enumerate() {
            let t = ((z - lo) / span).clamp(0.0, 1.0);
            // Blue (low) to yellow (high).
            let (r, g, b) = (
                (40.0 + 215.0 * t) as u8,
                (60.0 + 170.0 * t) as u8,
                (160.0 - 120.0 * t) as u8,
            );
            let _ = write!(
                s,
                "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.2}\" height=\"{:.2}\" fill=\"rgb({r},{g},{b})\"/>",
                L + pw * i as f64,
                H - B - ph * (j + 1) as f64,
                pw + 0.3,
                ph + 0.3
            );
            let right = row.get(i + 1).copied();
            let up = v.get(j + 1).map(|r| r[i]);
            let crosses = levels
                .iter()
                .any(|&l| [right, up].iter().flatten().any(|&w| (z - l) * (w - l) < 0.0));
            if crosses {
                let _ = write!(
                    s,
                    "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.2}\" height=\"{:.2}\" fill=\"#000\" opacity=\"0.55\"/>",
                    L + pw * i as f64 + 0.25 * pw,
                    H - B - ph * (j + 1) as f64 + 0.25 * ph,
                    0.5 * pw,
                    0.5 * ph
                );
            }
        }
    }
    let _ = write!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{} ({} … {})</text>\
         <text x=\"14\" y=\"{:.1}\" text-anchor=\"middle\" transform=\"rotate(-90 14 {:.1})\">{} ({} … {})</text>\
         <text x=\"{:.1}\" y=\"{:.1}\">max {}</text><text x=\"{:.1}\" y=\"{:.1}\">min {}</text>",
        L + (W - L - R - 60.0) / 2.0,
        H - 12.0,
        esc(xlabel),
        num(x0),
        num(x1),
        (T + H - B) / 2.0,
        (T + H - B) / 2.0,
        esc(ylabel),
        num(y0),
        num(y1),
        W - R - 55.0,
        T + 10.0,
        num(hi),
        W - R - 55.0,
        H - B,
        num(lo)
    );
    s.push_str("</svg>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let (lo, hi) = (47.138, 53.061);
        let t = ticks(lo, hi, 5);
        let v: Vec<f64> = t.iter().map(|x| x.0).collect();
        let l: Vec<&str> = t.iter().map(|x| x.1.as_str()).collect();
        assert_eq!(l, ["48", "49", "50", "51", "52", "53"]);
        assert_eq!(v, [48.0, 49.0, 50.0, 51.0, 52.0, 53.0]);
        let l: Vec<String> = ticks(2.042, 27.043, 6).into_iter().map(|x| x.1).collect();
        assert_eq!(l, ["5", "10", "15", "20", "25"]);
        let l: Vec<String> = ticks(-0.013, 0.021, 5).into_iter().map(|x| x.1).collect();
        assert_eq!(l, ["-0.01", "0.00", "0.01", "0.02"]);
        // Over many ranges: a step of 1, 2 or 5 × 10ᵏ, every tick inside, 2…9 of them.
        let mut x = 0.37f64;
        for k in 0..2000 {
            x = (x * 7.31 + 0.113).fract();
            let lo = (x - 0.5) * 10f64.powi(k % 13 - 6);
            let hi = lo + (0.01 + x) * 10f64.powi((k * 7) % 11 - 5);
            let t = ticks(lo, hi, 5);
            assert!((2..=9).contains(&t.len()), "{lo} … {hi}: {t:?}");
            assert!(t
                .iter()
                .all(|p| p.0 >= lo - 1e-12 * (hi - lo).abs() && p.0 <= hi + 1e-9 * (hi - lo)));
            let step = t[1].0 - t[0].0;
            let m = step / 10f64.powf(step.log10().floor());
            // The step read back from two ticks carries their rounding, large when they are
            // far from zero against it.
            let tol = 1e-6 + 1e-14 * lo.abs().max(hi.abs()) / step;
            assert!(
                [1.0, 2.0, 5.0, 10.0].iter().any(|&n| (m - n).abs() < tol),
                "{lo} … {hi}: step {step}"
            );
        }
        assert_eq!(ticks(3.0, 3.0, 5).len(), 1);
        assert!(ticks(f64::NAN, 1.0, 5).is_empty());
    }

    #[test]
    fn units_read_as_written_by_hand() {
        assert_eq!(unit("N s2 m-2"), "N·s²·m⁻²");
        assert_eq!(unit("kg m-4"), "kg·m⁻⁴");
        assert_eq!(unit("m"), "m");
        assert_eq!(unit("% (wet basis)"), "% (wet basis)");
        assert_eq!(unit("N/K"), "N/K");
        assert_eq!(unit(""), "");
        assert_eq!(fixed(f64::NAN, 1), "—");
        assert_eq!(num(f64::INFINITY), "—");
    }
}
