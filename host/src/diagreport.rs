//! Reports of `shovel compare` and `shovel diagnose`: HTML pages with SVG figures, and JSON.

use crate::compare::{self, CompareInput, Comparison, Covariate};
use crate::conditions::RunConditions;
use crate::diagnose::Diagnosis;
use crate::surrogate::Surrogate;
use crate::svg::{self, esc, Series};
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What `compare` wrote.
pub struct CompareOutput {
    /// One comparison per run.
    pub comparisons: Vec<Comparison>,
    /// The HTML report.
    pub report: PathBuf,
}

/// One line per run for the terminal.
pub fn headline(c: &Comparison) -> String {
    format!(
        "{}: measured {:.1} N [{:.1}, {:.1}], simulated {:.1} N [{:.1}, {:.1}]{}, error {:+.2} %, CIs {}",
        c.run_id,
        c.measured.mean.mean,
        c.measured.mean.lo,
        c.measured.mean.hi,
        c.predicted.mean.mean,
        c.predicted.mean.lo,
        c.predicted.mean.hi,
        c.simulation_interval_n
            .map(|(lo, hi)| format!(" (its 95 % prediction interval {lo:.1} … {hi:.1})"))
            .unwrap_or_default(),
        c.relative_error_pct,
        match c.ci_overlap {
            Some(true) => "overlap",
            Some(false) => "do not overlap",
            None => "undefined",
        }
    )
}

/// Compares each run's measured draft with the plain simulation (the surrogate at the logged speed
/// and depth and at the simulation's moisture set `m_set`); writes `report.html` and
/// `comparison.json` into `out`.
pub fn compare_runs(runs: &[RunConditions], s: &Surrogate, m_set: f64, out: &Path) -> Result<CompareOutput> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let mut comparisons = Vec::new();
    for c in runs {
        let pred: Vec<f64> = (0..c.time.len())
            .map(|i| s.predict(c.speed[i], c.depth[i], m_set))
            .collect();
        let input = CompareInput {
            run_id: &c.run_id,
            time: &c.time,
            measured: &c.draft,
            predicted: &pred,
            covariates: vec![
                Covariate {
                    name: "speed",
                    unit: "m/s",
                    values: &c.speed,
                },
                Covariate {
                    name: "depth",
                    unit: "m",
                    values: &c.depth,
                },
                Covariate {
                    name: "moisture",
                    unit: "% wb",
                    values: &c.moisture_pct_wet,
                },
                Covariate {
                    name: "bridge temperature",
                    unit: "degC",
                    values: &c.bridge_temp,
                },
                Covariate {
                    name: "position",
                    unit: "m",
                    values: &c.position,
                },
            ],
        };
        let mut cmp = compare::compare(&input);
        let window: Vec<[f64; 3]> = (cmp.window.start..cmp.window.end.min(c.time.len()))
            .map(|i| [c.speed[i], c.depth[i], m_set])
            .collect();
        cmp.simulation_interval_n = s.interval(&window);
        comparisons.push(cmp);
    }
    let title = format!(
        "Measured against simulated draft ({}; simulation at the {m_set} % set)",
        s.provenance.source
    );
    let html = compare::report_html(&comparisons, &title);
    let report = out.join("report.html");
    crate::fsutil::write_atomic(&report, html.as_bytes())?;
    crate::fsutil::write_atomic(
        &out.join("comparison.json"),
        serde_json::to_string_pretty(&comparisons)?.as_bytes(),
    )?;
    Ok(CompareOutput { comparisons, report })
}

const BLUE: &str = "#1f77b4";
const ORANGE: &str = "#ff7f0e";
const GREEN: &str = "#2ca02c";

/// Writes `report.html` and `diagnosis.json` for a diagnosis; returns the report's path.
pub fn write_diagnosis(d: &Diagnosis, out: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let mut h = String::new();
    let v = &d.verdict;
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>shovel diagnose</title>\
         <style>body{{font-family:sans-serif;max-width:1000px;margin:auto}}table{{border-collapse:collapse}}\
         td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}th{{background:#eee}}\
         .verdict{{font-size:1.3em;padding:10px;background:#f4f8ff;border-left:5px solid {BLUE}}}</style></head><body>\
         <h1>What the simulation gets wrong</h1><p>{} — runs {} — simulation at the {} % moisture set — \
         surrogate source <code>{}</code>; {} segments of 1 s.</p>",
        esc(&d.campaign),
        esc(&d.runs.join(", ")),
        d.sim_moisture_pct_wet,
        esc(&d.surrogate_source),
        d.segments
    );
    let _ = write!(h, "<div class=\"verdict\"><b>Verdict: {}</b>", esc(&v.effect));
    if let Some(m) = v.magnitude {
        let _ = write!(h, " — {} {}", svg::num(m), esc(&svg::unit(&v.unit)));
    }
    if let Some(f) = v.frequency_hz {
        let _ = write!(h, " at {f:.1} Hz");
    }
    // With an effect named, its gain and caveats (the summary repeats the name and magnitude).
    let said = if v.magnitude.is_none() {
        v.summary.clone()
    } else {
        let gain = d.gain.describe();
        let mut c = gain.chars();
        let mut t: String = c.next().into_iter().flat_map(char::to_uppercase).chain(c).collect();
        t.push('.');
        if !v.alternatives.is_empty() {
            let _ = write!(
                t,
                " This campaign cannot tell it from {} (a wider spread of speeds, depths and moistures can).",
                v.alternatives.join(", ")
            );
        }
        if v.unexplained {
            t.push_str(" A residual beyond noise remains unexplained.");
        }
        t
    };
    let _ = write!(h, "<br>{}<br><i>Extension:</i> {}</div>", esc(&said), esc(&v.extension));
    let g = &d.gain;
    let _ = write!(
        h,
        "<h2>Gain on held-out data</h2><p>{}</p><table><tr><th></th><th>before</th><th>95 % CI</th><th>after</th>\
         <th>95 % CI</th></tr><tr><td>RMSE, N</td><td>{:.1}</td><td>[{:.1}, {:.1}]</td><td>{:.1}</td><td>[{:.1}, {:.1}]</td></tr>\
         <tr><td>mean relative error, %</td><td>{:.2}</td><td>[{:.2}, {:.2}]</td><td>{:.2}</td><td>[{:.2}, {:.2}]</td></tr></table>",
        esc(&g.folds),
        g.rmse_before_n,
        g.rmse_before_ci.lo,
        g.rmse_before_ci.hi,
        g.rmse_after_n,
        g.rmse_after_ci.lo,
        g.rmse_after_ci.hi,
        g.mean_rel_error_before_pct,
        g.mean_rel_error_before_ci.lo,
        g.mean_rel_error_before_ci.hi,
        g.mean_rel_error_after_pct,
        g.mean_rel_error_after_ci.lo,
        g.mean_rel_error_after_ci.hi
    );
    h.push_str("<h2>Measured, simulated, extended</h2>");
    for r in &d.series {
        let m: Vec<(f64, f64)> = r.t.iter().copied().zip(r.measured.iter().copied()).collect();
        let b: Vec<(f64, f64)> = r.t.iter().copied().zip(r.before.iter().copied()).collect();
        let a: Vec<(f64, f64)> = r.t.iter().copied().zip(r.after.iter().copied()).collect();
        h.push_str(&svg::plot(
            &format!("run {} — 1 s means", r.run_id),
            "time, s",
            "draft, N",
            &[
                Series {
                    label: "measured",
                    points: &m,
                    line: true,
                    colour: BLUE,
                },
                Series {
                    label: "simulated",
                    points: &b,
                    line: true,
                    colour: ORANGE,
                },
                Series {
                    label: "extended",
                    points: &a,
                    line: true,
                    colour: GREEN,
                },
            ],
        ));
    }
    h.push_str("<h2>Candidate effects</h2>");
    let items: Vec<(String, f64)> = d
        .candidates
        .iter()
        .filter(|c| c.effect != "vibration")
        .map(|c| (c.effect.clone(), c.delta_aic.max(0.0)))
        .collect();
    h.push_str(&svg::bars(
        "ΔAIC against the plain simulation (segment means; vibration is judged on the spectrum)",
        &items,
        &[("threshold".to_string(), 10.0)],
    ));
    h.push_str(
        "<table><tr><th>effect</th><th>magnitude</th><th>unit</th><th>held-out score</th><th>ΔAIC</th>\
         <th>held-out t</th><th>significant</th><th style=\"text-align:left\">evidence</th></tr>",
    );
    for c in &d.candidates {
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td style=\"text-align:left\">{}</td></tr>",
            esc(&c.effect),
            svg::num(c.magnitude),
            esc(&svg::unit(&c.unit)),
            svg::fixed(c.score, 3),
            svg::fixed(c.delta_aic, 1),
            svg::fixed(c.heldout_t, 1),
            if c.significant { "yes" } else { "no" },
            esc(&c.evidence)
        );
    }
    h.push_str("</table>");
    let s = &d.shortfall;
    let _ = write!(
        h,
        "<h2>Before any effect</h2><p>Bias {:.1} N [{:.1}, {:.1}] ({:+.2} % of the measured mean); spread of the \
         1 s means: measured {:.1} N, simulated {:.1} N; residual spectrum peak {:.1}× its background at {:.1} Hz.</p>\
         <table><tr><th>covariate</th><th>residual slope</th><th>± s.e.</th><th>p</th></tr>",
        s.bias_n.value,
        s.bias_n.lo,
        s.bias_n.hi,
        s.bias_pct,
        s.measured_spread_n,
        s.predicted_spread_n,
        s.spectral_peak_ratio,
        s.spectral_peak_hz
    );
    for t in &s.trends {
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{} N/({})</td><td>{}</td><td>{}</td></tr>",
            esc(&t.covariate),
            svg::num(t.slope),
            esc(&svg::unit(&t.unit)),
            svg::num(t.slope_se),
            svg::num(t.p)
        );
    }
    h.push_str("</table></body></html>\n");
    let report = out.join("report.html");
    crate::fsutil::write_atomic(&report, h.as_bytes())?;
    crate::fsutil::write_atomic(&out.join("diagnosis.json"), serde_json::to_string_pretty(d)?.as_bytes())?;
    Ok(report)
}
