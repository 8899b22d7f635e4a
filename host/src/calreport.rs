//! The calibration report: one self-contained HTML page with SVG figures — the calibrated sets,
//! each stage's ANOVA table and fit statistics, the screening Pareto chart, response-surface maps
//! of the Box–Behnken model and the continuous moisture model.

use std::fmt::Write;

use shovel_sim::calibrate::workflow::Stage;
use shovel_sim::doe::fit::AnovaRow;
use shovel_sim::doe::optimise::Surface;

use crate::calibrate::Calibration;
use crate::svg::{bars, esc, heatmap, num, plot, strips, Series, Strip};

fn opt(x: Option<f64>) -> String {
    x.map_or("—".into(), num)
}

fn p_fmt(p: Option<f64>) -> String {
    match p {
        Some(p) if p < 1e-4 => "< 0.0001".into(),
        Some(p) => format!("{p:.4}"),
        None => "—".into(),
    }
}

fn anova_row(s: &mut String, r: &AnovaRow) {
    let _ = write!(
        s,
        "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
        esc(&r.source),
        num(r.sum_sq),
        r.df,
        opt(r.mean_sq),
        opt(r.f_value),
        p_fmt(r.p_value)
    );
}

fn stage(s: &mut String, st: &Stage, title: &str) {
    let f = &st.fit;
    let _ = write!(
        s,
        "<h2>{}</h2><p>{} runs ({} recalled from the run store). Factors: ",
        esc(title),
        st.response.len(),
        st.resumed
    );
    let names: Vec<String> = st
        .factors
        .iter()
        .enumerate()
        .map(|(k, x)| {
            format!(
                "{} = {} [{} … {}]",
                shovel_sim::doe::factor_letter(k),
                esc(&x.name),
                num(x.low),
                num(x.high)
            )
        })
        .collect();
    s.push_str(&names.join("; "));
    s.push_str("</p><table><tr><th>Source</th><th>Sum of squares</th><th>df</th><th>Mean square</th><th>F</th><th>p (Prob &gt; F)</th></tr>");
    anova_row(s, &f.anova.model);
    for r in &f.anova.terms {
        anova_row(s, r);
    }
    anova_row(s, &f.anova.residual);
    if let Some(r) = &f.anova.lack_of_fit {
        anova_row(s, r);
    }
    if let Some(r) = &f.anova.pure_error {
        anova_row(s, r);
    }
    anova_row(s, &f.anova.cor_total);
    let st_ = &f.stats;
    let _ = write!(
        s,
        "</table><p>Std. dev. {} · mean {} · C.V. {} % · R² {} · adjusted R² {} · predicted R² {} · adequate precision {}</p>\
         <p class=\"eq\">coded: {}</p>",
        opt(st_.std_dev),
        num(st_.mean),
        opt(st_.cv_percent),
        opt(st_.r_squared),
        opt(st_.adj_r_squared),
        opt(st_.pred_r_squared),
        opt(st_.adeq_precision),
        esc(&f.coded_equation().to_string())
    );
    if let Ok(eq) = f.actual_equation(&st.factors) {
        let _ = write!(s, "<p class=\"eq\">actual: {}</p>", esc(&eq.to_string()));
    }
}

/// The whole report.
pub fn html(cal: &Calibration) -> String {
    let c = &cal.chain;
    let mut s = String::new();
    let _ = write!(
        s,
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>shovel calibration</title><style>\
         body{{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}}\
         table{{border-collapse:collapse;margin:0.5em 0}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}\
         th{{background:#eee}}.eq{{font-family:monospace;font-size:90%}}svg{{margin:0.5em 1em 0.5em 0}}\
         </style></head><body><h1>Calibration report</h1><p>Plan <code>{}</code>, shovel {}, {:.1} s wall time, {} runs recalled from the store.</p>",
        esc(&cal.plan),
        esc(&cal.version),
        cal.wall_time,
        cal.resumed_runs
    );
    if !cal.engines.is_empty() {
        let e: Vec<String> = cal
            .engines
            .iter()
            .map(|e| {
                format!(
                    "<code>{}</code> {} runs{}",
                    esc(&e.fingerprint),
                    e.runs,
                    if e.this_build { " (this build)" } else { "" }
                )
            })
            .collect();
        let _ = write!(
            s,
            "<p>Engine builds of the stored runs: {}{}</p>",
            e.join(", "),
            if cal.engines.len() > 1 || !cal.engines[0].this_build {
                ". More than this build made them: the store does not reproduce bit for bit from nothing."
            } else {
                "."
            }
        );
    }

    // Calibrated sets.
    s.push_str("<h2>Calibrated parameter sets</h2><table><tr><th>set</th><th>moisture (% w.b.)</th><th>target</th><th>predicted</th><th>verified (mean ± 95 % CI)</th><th>error %</th><th>rounds</th>");
    if let Some(t) = c.targets.first() {
        for (n, _) in &t.parameters {
            let _ = write!(s, "<th>{}</th>", esc(n));
        }
    }
    s.push_str("</tr>");
    for t in &c.targets {
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}{}</td><td>{:.2}</td><td>{}</td>",
            esc(&t.target.name),
            num(t.target.moisture_pct_wet),
            num(t.target.value),
            num(t.predicted),
            num(t.verified),
            t.verified_ci95.map(|h| format!(" ± {}", num(h))).unwrap_or_default(),
            t.relative_error_pct,
            t.rounds.len()
        );
        for (_, v) in &t.parameters {
            let _ = write!(s, "<td>{}</td>", num(*v));
        }
        s.push_str("</tr>");
    }
    s.push_str("</table>");
    verification_rounds(&mut s, c);

    stage(
        &mut s,
        &c.ccd,
        "1. Central composite design, wide ranges (quadratic model)",
    );
    stage(
        &mut s,
        &c.screening,
        "2. Plackett–Burman screening, narrowed ranges (linear model)",
    );
    // Bars named "A (restitution)": the letters are the design's, the names the plan's.
    let named = |term: &str| {
        let name = (0..c.screening.factors.len())
            .find(|&k| shovel_sim::doe::factor_letter(k) == term)
            .map(|k| c.screening.factors[k].name.clone());
        name.map_or(term.to_string(), |n| format!("{term} ({n})"))
    };
    let items: Vec<(String, f64)> = c
        .pareto
        .bars
        .iter()
        .map(|b| (named(&b.term), b.t_value.abs()))
        .collect();
    s.push_str(&bars(
        "Pareto of standardized effects |t|",
        &items,
        &[
            ("t limit".into(), c.pareto.t_limit),
            ("Bonferroni".into(), c.pareto.bonferroni_limit),
        ],
    ));
    let _ = write!(
        s,
        "<p>Carried to the Box–Behnken stage: {}.</p>",
        esc(&c.significant.join(", "))
    );
    stage(
        &mut s,
        &c.bbd,
        "3. Box–Behnken design on the significant factors (quadratic model)",
    );

    // Response surfaces: each pair of Box–Behnken factors, the others at their centre.
    let k = c.bbd.factors.len();
    let levels: Vec<f64> = c.targets.iter().map(|t| t.target.value).collect();
    s.push_str("<h3>Response surfaces (other factors at the centre; dark cells: target contours)</h3><div>");
    for a in 0..k {
        for b in a + 1..k {
            let (fa, fb) = (&c.bbd.factors[a], &c.bbd.factors[b]);
            let fit = &c.bbd.fit;
            s.push_str(&heatmap(
                &format!("{} vs {}", fa.name, fb.name),
                &fa.name,
                &fb.name,
                (fa.low, fa.high),
                (fb.low, fb.high),
                30,
                |x, y| {
                    let mut p = vec![0.0; k];
                    p[a] = fa.to_coded(x);
                    p[b] = fb.to_coded(y);
                    fit.value(&p)
                },
                &levels,
            ));
        }
    }
    s.push_str("</div>");

    // Moisture model.
    let m = &cal.moisture_model;
    let _ = write!(
        s,
        "<h2>Continuous moisture model</h2><p>Calibrated range {}–{} % (wet basis); no extrapolation.</p><div>",
        num(m.range_pct_wet.0),
        num(m.range_pct_wet.1)
    );
    for (j, curve) in m.curves.iter().enumerate() {
        let pts: Vec<(f64, f64)> = c
            .targets
            .iter()
            .map(|t| (t.target.moisture_pct_wet, t.parameters.get(j).map_or(f64::NAN, |p| p.1)))
            .collect();
        let line: Vec<(f64, f64)> = (0..=50)
            .map(|i| {
                let x = m.range_pct_wet.0 + (m.range_pct_wet.1 - m.range_pct_wet.0) * i as f64 / 50.0;
                (x, curve.eval(x))
            })
            .collect();
        s.push_str(&plot(
            &format!("{} (rmse {})", curve.name, num(curve.rmse)),
            "moisture (% wet basis)",
            &curve.name,
            &[
                Series {
                    label: "calibrated sets",
                    points: &pts,
                    line: false,
                    colour: "#c33",
                },
                Series {
                    label: "model",
                    points: &line,
                    line: true,
                    colour: "#4a7ab7",
                },
            ],
        ));
    }
    s.push_str("</div></body></html>\n");
    s
}

/// Every verification round of every target: a strip chart of each target's rounds (every
/// replicate, the mean and its 95 % interval, the target and its tolerance band), then a table of
/// the aim the surface was solved for, its prediction and the replicates' mean, so a refinement
/// can be followed; each round's values are one click away.
fn verification_rounds(s: &mut String, c: &shovel_sim::calibrate::workflow::ChainResult) {
    s.push_str("<h3>Verification rounds</h3><div>");
    for t in &c.targets {
        let rows: Vec<Strip<'_>> = t
            .rounds
            .iter()
            .enumerate()
            .map(|(k, r)| Strip {
                label: format!("round {k}, aim {}", num(r.aim)),
                values: &r.responses,
                mean: r.mean,
                half_width: r.ci95,
            })
            .collect();
        let v = t.target.value;
        let tol = c.tolerance_pct / 100.0 * v.abs();
        s.push_str(&strips(
            &format!(
                "{}: target {} ± {} % (band), every replicate, mean and 95 % interval",
                t.target.name,
                num(v),
                num(c.tolerance_pct)
            ),
            "response",
            &rows,
            v,
            (v - tol, v + tol),
        ));
    }
    s.push_str(
        "</div><table><tr><th>set</th><th>round</th><th>aim</th><th>predicted</th>\
         <th>replicates</th><th>mean</th><th>SD</th><th>error %</th></tr>",
    );
    for t in &c.targets {
        for (k, r) in t.rounds.iter().enumerate() {
            let reps: Vec<String> = r.responses.iter().map(|v| num(*v)).collect();
            let _ = write!(
                s,
                "<tr><td>{}</td><td>{k}</td><td>{}</td><td>{}</td><td style=\"text-align:left\"><details><summary>{}</summary>{}</details></td><td>{}</td><td>{}</td><td>{:.2}</td></tr>",
                esc(&t.target.name),
                num(r.aim),
                num(r.predicted),
                reps.len(),
                reps.join(", "),
                num(r.mean),
                opt(r.sd),
                r.relative_error_pct
            );
        }
        if let Some(n) = &t.note {
            let _ = write!(s, "<tr><td colspan=\"8\">{}: {}</td></tr>", esc(&t.target.name), esc(n));
        }
    }
    s.push_str("</table>");
}
