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

/// Formats a number compactly for axis labels.
pub fn num(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x.abs() >= 1e4 || x.abs() < 1e-3 {
        format!("{x:.2e}")
    } else {
        let s = format!("{x:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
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
    let height = T + B + 13.0 * lines.len() as f64 + 22.0 * items.len().max(1) as f64;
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
    for k in 0..=4 {
        let fx = x0 + (x1 - x0) * k as f64 / 4.0;
        let fy = y0 + (y1 - y0) * k as f64 / 4.0;
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text><text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            sx(fx),
            H - B + 14.0,
            num(fx),
            L - 4.0,
            sy(fy) + 4.0,
            num(fy)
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
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"10\" height=\"10\" fill=\"{}\"/><text x=\"{:.1}\" y=\"{:.1}\">{}</text>",
            L + 8.0,
            T + 6.0 + 14.0 * k as f64,
            ser.colour,
            L + 22.0,
            T + 15.0 + 14.0 * k as f64,
            esc(ser.label)
        );
    }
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
