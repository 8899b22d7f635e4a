//! shovel's DOE fits against statsmodels: the same data (designs with a seeded noisy response) fitted
//! by `shovel_sim::doe::fit` and by statsmodels' OLS, `anova_lm` typ=1 and typ=3, influence (PRESS,
//! leverage), VIF, predictions, and lack of fit as the comparison with a saturated `C(point)` model —
//! agreeing to 1e-8 (tests/python/doe_statsmodels.py does the comparison).

use serde_json::{json, Value};
use shovel_sim::doe::design::*;
use shovel_sim::doe::fit::*;
use shovel_tests::*;

/// Seeded standard normal deviates (xorshift64* and Box–Muller), so the data are the same every run.
struct Normal(u64);

impl Normal {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn next(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

fn case(name: &str, runs: &[Vec<f64>], y: &[f64], model: &Model) -> Value {
    let f = fit(runs, y, model).unwrap_or_else(|e| panic!("{name}: {e}"));
    let a = &f.anova;
    let col = |rows: &[AnovaRow], g: fn(&AnovaRow) -> Option<f64>| rows.iter().map(g).collect::<Vec<_>>();
    let k = model.factors;
    // Off-design points for the prediction check: inside, on and beyond the cube.
    let pts: Vec<Vec<f64>> = (0..5)
        .map(|i| (0..k).map(|j| 0.37 * (i as f64 - 2.0) + 0.21 * j as f64).collect())
        .collect();
    let preds: Vec<Prediction> = pts.iter().map(|p| f.predict(p).unwrap()).collect();
    let mean_of = f.predict_mean_of(&pts).unwrap();
    json!({
        "name": name,
        "x": runs,
        "y": y,
        "terms": model.terms.iter().map(|t| t.powers().to_vec()).collect::<Vec<_>>(),
        "ours": {
            "params": f.estimates(),
            "bse": f.coefficients.iter().map(|c| c.std_error).collect::<Vec<_>>(),
            "tvalues": f.coefficients.iter().map(|c| c.t_value).collect::<Vec<_>>(),
            "pvalues": f.coefficients.iter().map(|c| c.p_value).collect::<Vec<_>>(),
            "vif": f.coefficients[1..].iter().map(|c| c.vif).collect::<Vec<_>>(),
            "typ1": {
                "sum_sq": a.terms_sequential.iter().map(|r| r.sum_sq).collect::<Vec<_>>(),
                "F": col(&a.terms_sequential, |r| r.f_value),
                "p": col(&a.terms_sequential, |r| r.p_value),
            },
            "typ3": {
                "sum_sq": a.terms.iter().map(|r| r.sum_sq).collect::<Vec<_>>(),
                "F": col(&a.terms, |r| r.f_value),
                "p": col(&a.terms, |r| r.p_value),
            },
            "model": {"ss": a.model.sum_sq, "df": a.model.df, "F": a.model.f_value, "p": a.model.p_value},
            "ssr": a.residual.sum_sq,
            "df_resid": a.residual.df,
            "cor_total": a.cor_total.sum_sq,
            "rsquared": f.stats.r_squared,
            "rsquared_adj": f.stats.adj_r_squared,
            "std_dev": f.stats.std_dev,
            "leverage": f.leverage,
            "press": f.stats.press,
            "pred_rsquared": f.stats.pred_r_squared,
            "adeq_precision": f.stats.adeq_precision,
            "lof": a.lack_of_fit.as_ref().map(|r| json!({"ss": r.sum_sq, "df": r.df, "F": r.f_value, "p": r.p_value})),
            "pure_error": a.pure_error.as_ref().map(|r| json!({"ss": r.sum_sq, "df": r.df})),
            "predict": {
                "x": pts,
                "mean": preds.iter().map(|p| p.value).collect::<Vec<_>>(),
                "se_mean": preds.iter().map(|p| p.se_mean).collect::<Vec<_>>(),
                "se_obs": preds.iter().map(|p| p.se_prediction).collect::<Vec<_>>(),
                "mean_of": {"mean": mean_of.value, "se_mean": mean_of.se_mean, "se_obs": mean_of.se_prediction},
            },
        },
        // The whole result as the calibration report will write it (exercises Serialize).
        "fit": serde_json::to_value(&f).unwrap(),
    })
}

#[test]
fn our_least_squares_and_anova_agree_with_statsmodels_to_1e_8() {
    let mut rng = Normal(0x5EED_D0E5);
    let mut cases = Vec::new();

    // The CCD of pyDOE3's ccdesign(3) (22 runs, 8 centre points) with a curved response and noise.
    let ccd = central_composite(3, &CcdOptions::default()).unwrap();
    let y: Vec<f64> = ccd
        .runs
        .iter()
        .map(|x| {
            35.0 + 2.1 * x[0] - 1.3 * x[1] + 0.4 * x[2] + 0.9 * x[0] * x[1] - 1.7 * x[0] * x[0]
                + 0.6 * x[2] * x[2]
                + 0.5 * rng.next()
        })
        .collect();
    for (name, model) in [
        ("ccd3 linear", Model::linear(3)),
        ("ccd3 2FI", Model::two_fi(3)),
        ("ccd3 quadratic", Model::quadratic(3)),
        (
            "ccd3 custom",
            Model::parse(3, &["A", "B", "AB", "A²", "A²B", "C³"]).unwrap(),
        ),
    ] {
        cases.push(case(name, &ccd.runs, &y, &model));
    }

    // A 29-run Box–Behnken in 4 factors (5 centre points), quadratic.
    let bbd = box_behnken(4, 5).unwrap();
    let y: Vec<f64> = bbd
        .runs
        .iter()
        .map(|x| 12.0 - 0.8 * x[1] + 1.2 * x[3] - 0.5 * x[1] * x[3] + 0.9 * x[0] * x[0] + 0.2 * rng.next())
        .collect();
    cases.push(case("bbd4 quadratic", &bbd.runs, &y, &Model::quadratic(4)));

    // A Plackett–Burman screening of 7 factors in 12 runs, linear (no replicates: no lack of fit).
    let pb = plackett_burman(12, 7).unwrap();
    let y: Vec<f64> = pb
        .runs
        .iter()
        .map(|x| 50.0 + 3.0 * x[0] - 2.0 * x[5] + rng.next())
        .collect();
    cases.push(case("pb12 linear", &pb.runs, &y, &Model::linear(7)));

    let dir = tempdir();
    let path = dir.path().join("doe_cases.json");
    std::fs::write(&path, serde_json::to_vec_pretty(&json!({ "cases": cases })).unwrap()).unwrap();
    let script = root().join("tests/python/doe_statsmodels.py");
    let out = ok(python().arg(&script).arg(&path));
    let msg = String::from_utf8_lossy(&out.stdout);
    assert!(msg.contains("agree with statsmodels"), "{msg}");
    println!("{msg}");

    // The comparison is sharp: one Type III sum of squares off by 1e-7 (relative) is caught.
    let ss = &mut cases[2]["ours"]["typ3"]["sum_sq"][4];
    *ss = json!(ss.as_f64().unwrap() * (1.0 + 1e-7));
    std::fs::write(&path, serde_json::to_vec(&json!({ "cases": cases })).unwrap()).unwrap();
    let err = fails(python().arg(&script).arg(&path));
    assert!(err.contains("ccd3 quadratic: Type III SS[4]"), "{err}");
}
