//! Distributions against closed forms and tables, least squares and ANOVA against closed forms
//! (orthogonal designs, simple regression, leave-one-out refits), backward elimination's hierarchy, the
//! actual-unit equation against the coded one, and the optimiser on surfaces with known optima.

use shovel_sim::doe::design::*;
use shovel_sim::doe::dist::*;
use shovel_sim::doe::fit::*;
use shovel_sim::doe::optimise::*;
use shovel_sim::doe::DoeError;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

/// Deterministic scatter in [−0.5, 0.5).
fn noise(i: usize) -> f64 {
    ((i * 7919 + 13) % 101) as f64 / 101.0 - 0.5
}

#[test]
fn t_and_f_distributions_match_closed_forms_and_tables() {
    for &t in &[-30.0, -2.5, -0.3, 0.0, 0.7, 4.0, 100.0] {
        // df = 1 is Cauchy, df = 2 has CDF 1/2 + t / (2 sqrt(2 + t²)).
        let cauchy = 0.5 + f64::atan(t) / std::f64::consts::PI;
        assert!(close(t_cdf(t, 1.0), cauchy, 1e-14), "t={t}");
        let two = 0.5 + t / (2.0 * (2.0 + t * t).sqrt());
        assert!(close(t_cdf(t, 2.0), two, 1e-14), "t={t}");
        // F(1, n) is t²: P(F ≤ t²) = 2 P(T ≤ |t|) − 1.
        for n in [3.0, 10.0, 47.0] {
            let lhs = f_cdf(t * t, 1.0, n);
            assert!(close(lhs, 2.0 * t_cdf(t.abs(), n) - 1.0, 1e-13), "t={t} n={n}");
            assert!(close(f_sf(t * t, 1.0, n), t_two_sided_p(t, n), 1e-13));
        }
    }
    for &x in &[1e-6, 0.05, 1.0, 3.3, 20.0, 400.0] {
        // F(2, d2): CDF = 1 − (1 + 2x/d2)^(−d2/2); F(2, 2) = x/(1 + x).
        for d2 in [2.0f64, 5.0, 30.0, 1e6] {
            let exact = (-d2 / 2.0 * (2.0 * x / d2).ln_1p()).exp();
            assert!(
                close(f_sf(x, 2.0, d2), exact, 1e-11),
                "x={x} d2={d2}: {} vs {exact}",
                f_sf(x, 2.0, d2)
            );
        }
        assert!(close(f_cdf(x, 2.0, 2.0), x / (1.0 + x), 1e-14));
        // d2 → ∞: 2F → χ²₂, so P(F > x) → exp(−x).
        assert!((f_sf(x, 2.0, 1e8) - (-x).exp()).abs() < 1e-6);
    }
    // Tiny p-values keep their relative precision (computed from the upper tail directly).
    let p = f_sf(1e4, 2.0, 2.0);
    assert!(close(p, 1.0 / 10001.0, 1e-13));
    // Tables: F_0.05(3, 10) = 3.708, t_0.975(10) = 2.228, t_0.975(∞) = 1.960, F_0.01(2, 20) = 5.849.
    assert!((f_quantile(0.95, 3.0, 10.0) - 3.708).abs() < 5e-4);
    assert!((t_quantile(0.975, 10.0) - 2.228).abs() < 5e-4);
    assert!((t_quantile(0.975, 1e9) - 1.960).abs() < 5e-4);
    assert!((f_quantile(0.99, 2.0, 20.0) - 5.849).abs() < 5e-4);
    assert!(close(t_quantile(0.025, 10.0), -t_quantile(0.975, 10.0), 1e-14));
    // Quantiles invert the CDFs.
    for p in [0.001, 0.3, 0.9, 0.999] {
        assert!(close(f_cdf(f_quantile(p, 4.0, 7.0), 4.0, 7.0), p, 1e-12));
        assert!(close(t_cdf(t_quantile(p, 5.0), 5.0), p, 1e-12));
    }
    // ln Γ at integers and ½; I_x(a, 1) = x^a, I_x(1, b) = 1 − (1 − x)^b.
    assert!(close(ln_gamma(10.0), (362_880.0f64).ln(), 1e-14));
    assert!(close(ln_gamma(0.5), std::f64::consts::PI.sqrt().ln(), 1e-14));
    assert!(close(reg_inc_beta(3.5, 1.0, 0.4), 0.4f64.powf(3.5), 1e-14));
    assert!(close(reg_inc_beta(1.0, 2.5, 0.7), 1.0 - 0.3f64.powf(2.5), 1e-14));
    // Invalid input is NaN, never a panic.
    assert!(f_cdf(1.0, 0.0, 3.0).is_nan() && t_cdf(f64::NAN, 3.0).is_nan() && t_quantile(2.0, 3.0).is_nan());
}

#[test]
fn a_quadratic_fitted_to_exact_quadratic_data_recovers_the_coefficients() {
    let d = central_composite(3, &CcdOptions::default()).unwrap();
    let truth = |x: &[f64]| {
        10.0 + 1.5 * x[0] - 2.0 * x[1] + 0.5 * x[2] + 0.8 * x[0] * x[1] - 0.3 * x[0] * x[2] + 1.1 * x[1] * x[2]
            - 1.2 * x[0] * x[0]
            + 0.4 * x[1] * x[1]
            + 2.5 * x[2] * x[2]
    };
    let y: Vec<f64> = d.runs.iter().map(|x| truth(x)).collect();
    let f = fit(&d.runs, &y, &Model::quadratic(3)).unwrap();
    let expect = [10.0, 1.5, -2.0, 0.5, 0.8, -0.3, 1.1, -1.2, 0.4, 2.5];
    let names = ["Intercept", "A", "B", "C", "AB", "AC", "BC", "A²", "B²", "C²"];
    for ((c, e), n) in f.coefficients.iter().zip(expect).zip(names) {
        assert_eq!(c.term, n);
        assert!((c.estimate - e).abs() < 1e-12, "{n}: {}", c.estimate);
    }
    assert!((f.stats.r_squared.unwrap() - 1.0).abs() < 1e-12);
    assert!(f.anova.residual.sum_sq < 1e-20);
    // The model SS is the corrected total, and the sequential SS add up to it.
    let seq: f64 = f.anova.terms_sequential.iter().map(|r| r.sum_sq).sum();
    assert!(close(seq, f.anova.cor_total.sum_sq, 1e-12));
    assert!(close(f.anova.model.sum_sq, f.anova.cor_total.sum_sq, 1e-12));
}

#[test]
fn an_orthogonal_factorial_matches_the_contrast_formulas() {
    // In a 2^3 factorial every column is ±1 and orthogonal: β_j = Σ x_ij y_i / N, SS_j = N β_j²
    // (Type I = Type III), se(β_j) = σ̂ / sqrt(N), and se of the mean at a run = σ̂ sqrt((1 + k)/N).
    let d = full_factorial(3).unwrap();
    let y: Vec<f64> = d
        .runs
        .iter()
        .enumerate()
        .map(|(i, x)| 4.0 + 2.0 * x[0] - x[1] + 0.5 * x[2] + noise(i))
        .collect();
    let f = fit(&d.runs, &y, &Model::linear(3)).unwrap();
    let n = 8.0;
    let ss_total: f64 = {
        let m = y.iter().sum::<f64>() / n;
        y.iter().map(|v| (v - m).powi(2)).sum()
    };
    let mut ss_terms = 0.0;
    for j in 0..3 {
        let contrast: f64 = d.runs.iter().zip(&y).map(|(x, v)| x[j] * v).sum::<f64>() / n;
        assert!(close(f.coefficients[j + 1].estimate, contrast, 1e-13));
        let ss = n * contrast * contrast;
        ss_terms += ss;
        assert!(close(f.anova.terms[j].sum_sq, ss, 1e-12));
        assert!(close(f.anova.terms_sequential[j].sum_sq, ss, 1e-12));
        assert!(close(f.coefficients[j + 1].vif.unwrap(), 1.0, 1e-12));
    }
    let ss_res = ss_total - ss_terms;
    assert!(close(f.anova.residual.sum_sq, ss_res, 1e-12));
    let sigma = (ss_res / 4.0).sqrt();
    assert!(close(f.stats.std_dev.unwrap(), sigma, 1e-12));
    assert!(close(f.coefficients[1].std_error.unwrap(), sigma / n.sqrt(), 1e-12));
    // F of the model = (SS_model / 3) / (SS_res / 4), its p from the F(3, 4) upper tail.
    let fm = (ss_terms / 3.0) / (ss_res / 4.0);
    assert!(close(f.anova.model.f_value.unwrap(), fm, 1e-12));
    assert!(close(f.anova.model.p_value.unwrap(), f_sf(fm, 3.0, 4.0), 1e-12));
    // t² = F for every single-degree term.
    for (c, r) in f.coefficients[1..].iter().zip(&f.anova.terms) {
        assert!(close(c.t_value.unwrap().powi(2), r.f_value.unwrap(), 1e-12));
        assert!(close(c.p_value.unwrap(), r.p_value.unwrap(), 1e-10));
    }
    let pr = f.predict(&d.runs[3]).unwrap();
    assert!(close(pr.se_mean.unwrap(), sigma * (4.0f64 / n).sqrt(), 1e-12));
    assert!(close(pr.se_prediction.unwrap(), sigma * (1.0 + 4.0 / n).sqrt(), 1e-12));
    let (lo, hi) = pr.confidence_interval(0.95).unwrap();
    assert!(close(
        hi - lo,
        2.0 * t_quantile(0.975, 4.0) * pr.se_mean.unwrap(),
        1e-12
    ));
    // No replicates: no lack-of-fit rows.
    assert!(f.anova.lack_of_fit.is_none() && f.anova.pure_error.is_none());
}

#[test]
fn pure_error_lack_of_fit_press_and_adequate_precision_follow_their_definitions() {
    let d = central_composite(2, &CcdOptions::default()).unwrap(); // 4 + 4 + 4 + 4 runs, 8 centre
    let y: Vec<f64> = d
        .runs
        .iter()
        .enumerate()
        .map(|(i, x)| 3.0 + x[0] + 0.5 * x[1] * x[1] * x[1] + 0.3 * noise(i))
        .collect();
    let f = fit(&d.runs, &y, &Model::quadratic(2)).unwrap();
    // Pure error: the scatter of the 8 centre runs; lack of fit: the rest of the residual.
    let centre: Vec<f64> = d
        .runs
        .iter()
        .zip(&y)
        .filter(|(x, _)| x.iter().all(|v| *v == 0.0))
        .map(|(_, v)| *v)
        .collect();
    assert_eq!(centre.len(), 8);
    let cm = centre.iter().sum::<f64>() / 8.0;
    let ss_pe: f64 = centre.iter().map(|v| (v - cm).powi(2)).sum();
    let pe = f.anova.pure_error.as_ref().unwrap();
    let lof = f.anova.lack_of_fit.as_ref().unwrap();
    assert!(close(pe.sum_sq, ss_pe, 1e-12));
    assert_eq!(pe.df, 7);
    assert_eq!(lof.df, 9 - 6); // 9 distinct points − 6 parameters
    assert!(close(lof.sum_sq + pe.sum_sq, f.anova.residual.sum_sq, 1e-12));
    let f_lof = (lof.sum_sq / 3.0) / (ss_pe / 7.0);
    assert!(close(lof.f_value.unwrap(), f_lof, 1e-12));
    assert!(close(lof.p_value.unwrap(), f_sf(f_lof, 3.0, 7.0), 1e-12));

    // PRESS by refitting without each run in turn (independent of the hat-value shortcut).
    let mut press = 0.0;
    for i in 0..d.len() {
        let runs: Vec<Vec<f64>> = d
            .runs
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, r)| r.clone())
            .collect();
        let ys: Vec<f64> = y.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, v)| *v).collect();
        let g = fit(&runs, &ys, &Model::quadratic(2)).unwrap();
        press += (y[i] - g.predict(&d.runs[i]).unwrap().value).powi(2);
    }
    assert!(close(f.stats.press.unwrap(), press, 1e-10));
    assert!(close(
        f.stats.pred_r_squared.unwrap(),
        1.0 - press / f.anova.cor_total.sum_sq,
        1e-10
    ));
    // Adeq precision: range of ŷ over the mean prediction variance at the design points.
    let mean_var = d
        .runs
        .iter()
        .map(|x| f.predict(x).unwrap().se_mean.unwrap().powi(2))
        .sum::<f64>()
        / d.len() as f64;
    let (mx, mn) = f
        .fitted
        .iter()
        .fold((f64::MIN, f64::MAX), |(a, b), v| (a.max(*v), b.min(*v)));
    assert!(close(
        f.stats.adeq_precision.unwrap(),
        (mx - mn) / mean_var.sqrt(),
        1e-10
    ));
    // Adjusted R² and C.V. by their definitions.
    let n = d.len() as f64;
    let adj = 1.0 - (f.anova.residual.sum_sq / (n - 6.0)) / (f.anova.cor_total.sum_sq / (n - 1.0));
    assert!(close(f.stats.adj_r_squared.unwrap(), adj, 1e-12));
    assert!(close(
        f.stats.cv_percent.unwrap(),
        100.0 * f.stats.std_dev.unwrap() / f.stats.mean,
        1e-12
    ));
}

#[test]
fn the_actual_equation_predicts_what_the_coded_one_does() {
    // One factor: y = 2 + 3c with c = (x − 50)/30 is y = −3 + 0.1 x.
    let t = Factor::new("T", 20.0, 80.0).unwrap();
    let runs = vec![vec![-1.0], vec![0.0], vec![1.0]];
    let y: Vec<f64> = runs.iter().map(|x| 2.0 + 3.0 * x[0]).collect();
    let f = fit(&runs, &y, &Model::linear(1)).unwrap();
    let eq = f.actual_equation(std::slice::from_ref(&t)).unwrap();
    assert!(close(eq.terms[0].coefficient, -3.0, 1e-12) && close(eq.terms[1].coefficient, 0.1, 1e-12));

    let factors = [
        Factor::new("a", 0.1, 0.9).unwrap(),
        Factor::new("b", -40.0, 10.0).unwrap(),
        Factor::new("c", 1e3, 5e3).unwrap(),
    ];
    let d = box_behnken(3, 5).unwrap();
    let y: Vec<f64> = d
        .runs
        .iter()
        .enumerate()
        .map(|(i, x)| 1.0 + x[0] - 2.0 * x[1] * x[2] + 0.7 * x[2] * x[2] + noise(i))
        .collect();
    let f = fit(&d.runs, &y, &Model::quadratic(3)).unwrap();
    let coded = f.coded_equation();
    let actual = f.actual_equation(&factors).unwrap();
    assert_eq!(actual.terms.len(), 10);
    assert_eq!(actual.terms[0].term.name(), "Intercept");
    for i in 0..20 {
        let x: Vec<f64> = (0..3).map(|j| 1.4 * noise(7 * i + j) * 2.0).collect();
        let xa: Vec<f64> = x.iter().zip(&factors).map(|(v, fac)| fac.to_actual(*v)).collect();
        let yc = f.predict(&x).unwrap().value;
        assert!(close(coded.eval(&x), yc, 1e-12));
        assert!(close(actual.eval(&xa), yc, 1e-9), "{} vs {yc}", actual.eval(&xa));
    }
    assert!(actual.to_string().contains("a * c") || actual.to_string().contains("b * c"));
    assert!(f.actual_equation(&factors[..2]).is_err());
}

#[test]
fn an_aliased_term_is_an_error_naming_it_and_its_alias() {
    // 2^(4−1) with D = ABC: BC = AD, so the 2FI model cannot be estimated.
    let d = fractional_factorial(4, &["D = ABC"]).unwrap();
    let y: Vec<f64> = (0..8).map(noise).collect();
    match fit(&d.runs, &y, &Model::two_fi(4)) {
        Err(DoeError::Aliased { term, aliases }) => {
            assert_eq!(term, "BC");
            assert_eq!(aliases, vec!["AD"]);
        }
        other => panic!("{other:?}"),
    }
    // A square on a two-level design is aliased with the intercept.
    match fit(&d.runs, &y, &Model::parse(4, &["A", "A^2"]).unwrap()) {
        Err(DoeError::Aliased { term, aliases }) => {
            assert_eq!((term.as_str(), aliases), ("A²", vec!["Intercept".into()]))
        }
        other => panic!("{other:?}"),
    }
    // Bad input is an error naming the field.
    let mut bad = y.clone();
    bad[3] = f64::NAN;
    assert!(matches!(fit(&d.runs, &bad, &Model::linear(4)), Err(DoeError::Invalid { field, .. }) if field == "y[3]"));
    assert!(fit(&d.runs, &y[..7], &Model::linear(4)).is_err());
    assert!(fit(&d.runs, &y, &Model::linear(3)).is_err());
    assert!(Model::parse(2, &["AB", "BA"]).is_err());
    assert!(Model::parse(2, &["C"]).is_err());
    for spelling in ["A²B", "A^2*B", "A2B", "A A B"] {
        assert_eq!(Term::parse(spelling, 3).unwrap().powers(), &[2, 1, 0], "{spelling}");
    }
    assert_eq!(Term::parse("A^2B", 2).unwrap().powers(), &[2, 1]);
}

#[test]
fn backward_elimination_drops_insignificant_terms_but_keeps_hierarchy() {
    // y depends on B, AB and C² only: A and C have no effect of their own but must stay with AB and C².
    let d = central_composite(3, &CcdOptions::default()).unwrap();
    let y: Vec<f64> = d
        .runs
        .iter()
        .enumerate()
        .map(|(i, x)| 5.0 + 2.0 * x[1] + 3.0 * x[0] * x[1] + 1.5 * x[2] * x[2] + 0.05 * noise(i))
        .collect();
    let full = fit(&d.runs, &y, &Model::quadratic(3)).unwrap();
    let a_p = full.anova.terms[0].p_value.unwrap();
    assert!(a_p > 0.1, "A alone is not significant (p = {a_p})");
    let e = backward_elimination(&d.runs, &y, &Model::quadratic(3), 0.1).unwrap();
    let names: Vec<String> = e.fit.model.terms.iter().map(Term::name).collect();
    for keep in ["A", "B", "C", "AB", "C²"] {
        assert!(names.contains(&keep.to_string()), "{keep} kept: {names:?}");
    }
    assert!(e.fit.model.is_hierarchical());
    assert!(!e.removed.is_empty() && e.removed.iter().all(|r| r.p_value > 0.1));
    // Whatever could still be removed is significant.
    let terms = &e.fit.model.terms;
    for (j, t) in terms.iter().enumerate() {
        if !terms.iter().any(|o| o.contains(t)) {
            assert!(e.fit.anova.terms[j].p_value.unwrap() <= 0.1, "{}", t.name());
        }
    }
    assert!(backward_elimination(&d.runs, &y, &Model::quadratic(3), 1.5).is_err());
}

#[test]
fn the_pareto_ranks_screening_effects_with_t_and_bonferroni_limits() {
    let d = plackett_burman(12, 6).unwrap();
    let y: Vec<f64> = d
        .runs
        .iter()
        .enumerate()
        .map(|(i, x)| 20.0 + 4.0 * x[2] - 1.5 * x[4] + 0.2 * x[0] + 0.5 * noise(i))
        .collect();
    let f = fit(&d.runs, &y, &Model::linear(6)).unwrap();
    let p = f.pareto(0.05).unwrap();
    assert_eq!(p.bars[0].term, "C");
    assert_eq!(p.bars[1].term, "E");
    assert!(!p.bars[1].positive);
    assert!(p.bars.windows(2).all(|w| w[0].t_value >= w[1].t_value));
    assert!(close(p.bars[0].effect, 2.0 * f.coefficients[3].estimate, 1e-14));
    assert_eq!(p.df, 5);
    assert!(close(p.t_limit, t_quantile(0.975, 5.0), 1e-14));
    assert!(close(p.bonferroni_limit, t_quantile(1.0 - 0.05 / 12.0, 5.0), 1e-14));
    assert!(p.bonferroni_limit > p.t_limit && p.bars[0].t_value > p.bonferroni_limit);
    // A saturated screening fit has no t values to chart.
    let sat = plackett_burman(12, 11).unwrap();
    let ys: Vec<f64> = (0..12).map(noise).collect();
    let fs = fit(&sat.runs, &ys, &Model::linear(11)).unwrap();
    assert!(fs.anova.model.f_value.is_none() && fs.stats.std_dev.is_none());
    assert!(fs.pareto(0.05).is_err());
}

#[test]
fn the_optimiser_hits_targets_and_maximises_desirability_on_known_surfaces() {
    let bowl = FnSurface::new(2, |x: &[f64]| x[0] * x[0] + x[1] * x[1]);
    let cube = Bounds::cube(2);
    let starts = default_starts(&full_factorial(2).unwrap().runs, &cube).unwrap();
    let opts = OptimiseOptions {
        starts,
        ..OptimiseOptions::default()
    };
    // Target 0.5 is a circle of radius sqrt(0.5): every solution lies on it, inside the cube.
    let sols = hit_target(&bowl, 0.5, &cube, &opts).unwrap();
    assert!(sols.len() >= 2, "distinct points of the contour: {}", sols.len());
    for s in &sols {
        assert!((s.responses[0] - 0.5).abs() < 1e-9, "{s:?}");
        assert!(s.coded.iter().all(|v| v.abs() <= 1.0));
    }
    // An unreachable target: the best is the corner where the bowl is highest (y = 2).
    let sols = hit_target(&bowl, 10.0, &cube, &opts).unwrap();
    assert!((sols[0].responses[0] - 2.0).abs() < 1e-9 && close(sols[0].objective, 64.0, 1e-9));
    assert!(sols.windows(2).all(|w| w[0].objective <= w[1].objective));

    // Two responses: y1 = A with target 0.3, y2 = B maximised → A = 0.3, B = 1, D = 1.
    let y1 = FnSurface::new(2, |x: &[f64]| x[0]);
    let y2 = FnSurface::new(2, |x: &[f64]| x[1]);
    let d1 = Desirability::new(Goal::Target {
        low: -1.0,
        target: 0.3,
        high: 1.0,
    })
    .unwrap();
    let d2 = Desirability::new(Goal::Maximise { low: -1.0, high: 1.0 }).unwrap();
    let best = &maximise_desirability(&[(&y1, d1), (&y2, d2)], &cube, &opts).unwrap()[0];
    assert!(
        (best.coded[0] - 0.3).abs() < 1e-6 && (best.coded[1] - 1.0).abs() < 1e-6,
        "{best:?}"
    );
    assert!((best.desirability.unwrap() - 1.0).abs() < 1e-6);

    // Conflicting goals on one factor: maximise A and minimise A with importances 2 and 1:
    // D³ = ((1 + A)/2)² (1 − A)/2, maximal at A = 1/3.
    let a = FnSurface::new(1, |x: &[f64]| x[0]);
    let up = Desirability::new(Goal::Maximise { low: -1.0, high: 1.0 })
        .unwrap()
        .with_importance(2.0)
        .unwrap();
    let down = Desirability::new(Goal::Minimise { low: -1.0, high: 1.0 }).unwrap();
    let line = Bounds::cube(1);
    let best = &maximise_desirability(&[(&a, up), (&a, down)], &line, &OptimiseOptions::default()).unwrap()[0];
    assert!((best.coded[0] - 1.0 / 3.0).abs() < 1e-6, "{best:?}");
    let d_exact = ((2.0f64 / 3.0).powi(2) * (1.0 / 3.0)).cbrt();
    assert!((best.desirability.unwrap() - d_exact).abs() < 1e-10);

    // Starting where the desirability is zero still reaches the acceptable region.
    let narrow = Desirability::new(Goal::Target {
        low: 0.7,
        target: 0.8,
        high: 0.9,
    })
    .unwrap();
    let from_outside = OptimiseOptions {
        starts: vec![vec![-1.0]],
        ..OptimiseOptions::default()
    };
    let best = &maximise_desirability(&[(&a, narrow)], &line, &from_outside).unwrap()[0];
    assert!((best.coded[0] - 0.8).abs() < 1e-6, "{best:?}");

    // On a fitted surface: the optimum predicts the target.
    let d = central_composite(2, &CcdOptions::default()).unwrap();
    let y: Vec<f64> = d
        .runs
        .iter()
        .enumerate()
        .map(|(i, x)| 30.0 + 4.0 * x[0] - 2.0 * x[1] * x[1] + 0.1 * noise(i))
        .collect();
    let f = fit(&d.runs, &y, &Model::quadratic(2)).unwrap();
    let opts = OptimiseOptions {
        starts: default_starts(&d.runs, &cube).unwrap(),
        ..OptimiseOptions::default()
    };
    let sols = hit_target(&f, 31.0, &cube, &opts).unwrap();
    assert!((f.predict(&sols[0].coded).unwrap().value - 31.0).abs() < 1e-9);
    // Bounds and surfaces must agree.
    assert!(hit_target(&f, 31.0, &Bounds::cube(3), &opts).is_err());
    assert!(Bounds::new(vec![1.0], vec![0.0]).is_err());
    assert!(Desirability::new(Goal::Target {
        low: 1.0,
        target: 0.0,
        high: 2.0
    })
    .is_err());
}
