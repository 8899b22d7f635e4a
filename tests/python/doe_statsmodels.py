"""Checks shovel's DOE fits against statsmodels (OLS, anova_lm typ=1 and typ=3, influence, VIF).

Usage: doe_statsmodels.py CASES.json

The JSON (written by tests/tests/doe_statsmodels.rs) holds cases, each with the coded runs `x`, the
response `y`, the model `terms` as exponent lists (intercept excluded) and `ours`, shovel's results.
Each case is refitted here with statsmodels.formula.api; lack of fit is statsmodels' comparison of the
model with the saturated cell-means model `y ~ C(point)`. Every quantity must agree to 1e-8 (relative,
with an absolute floor of 1e-11 of the quantity's scale for values near zero). Exits 1 listing every mismatch.
"""

import json
import sys

import numpy as np
import pandas as pd
import statsmodels.formula.api as smf
from statsmodels.stats.anova import anova_lm
from statsmodels.stats.outliers_influence import variance_inflation_factor

TOL = 1e-8
# Absolute floor, as a fraction of the quantity's scale (its largest value, or the total SS for sums of
# squares), for values near zero; both implementations are good to ~1e-14 of the scale.
FLOOR = 1e-11
LETTERS = "ABCDEFGHJKLMNOPQRSTUVWXYZ"  # I is skipped, as in shovel and Design-Expert


def col(i):
    """The data-frame column of factor i: `xA`, `xB`, … (a bare `C` would shadow patsy's C())."""
    return "x" + LETTERS[i]


def term_expr(powers):
    """A patsy expression for one term; products and powers are wrapped in I() so patsy keeps them as
    single first-order terms in the order written (it would otherwise move A:B after all main effects)."""
    parts = []
    for i, p in enumerate(powers):
        if p == 1:
            parts.append(col(i))
        elif p > 1:
            parts.append(f"{col(i)}**{p}")
    if len(parts) == 1 and "**" not in parts[0]:
        return parts[0]
    return "I(" + "*".join(parts) + ")"


class Checker:
    def __init__(self, case):
        self.case = case
        self.errors = []
        self.count = 0
        self.worst = 0.0  # largest |a − b| / (|a| + |b| + floor)

    def close(self, what, ours, ref, scale=None):
        ours = np.atleast_1d(np.asarray(ours, dtype=float))
        ref = np.atleast_1d(np.asarray(ref, dtype=float))
        if ours.shape != ref.shape:
            self.errors.append(f"{self.case}: {what}: shape {ours.shape} vs statsmodels {ref.shape}")
            return
        floor = FLOOR * (np.max(np.abs(ref)) if scale is None else scale)
        for i, (a, b) in enumerate(zip(ours, ref)):
            self.count += 1
            self.worst = max(self.worst, abs(a - b) / (max(abs(a), abs(b)) + floor + 1e-300))
            if not abs(a - b) <= TOL * max(abs(a), abs(b)) + floor:
                self.errors.append(f"{self.case}: {what}[{i}] = {a!r}, statsmodels {b!r}")


def check_case(case):
    name = case["name"]
    x = np.asarray(case["x"], dtype=float)
    y = np.asarray(case["y"], dtype=float)
    terms = case["terms"]
    ours = case["ours"]
    k = x.shape[1]
    df = pd.DataFrame({col(i): x[:, i] for i in range(k)})
    df["y"] = y
    formula = "y ~ " + " + ".join(term_expr(t) for t in terms)
    model = smf.ols(formula, data=df).fit()
    c = Checker(name)

    # The design matrix patsy built must be ours, column for column (order included).
    cols = np.column_stack([np.ones(len(y))] + [np.prod(x ** np.asarray(t), axis=1) for t in terms])
    exog = np.asarray(model.model.exog)
    if exog.shape != cols.shape or not np.allclose(exog, cols, rtol=1e-14, atol=1e-14):
        c.errors.append(f"{name}: statsmodels' model matrix for {formula!r} differs from ours")
        return c

    c.close("coefficients", ours["params"], model.params.values)
    c.close("std errors", ours["bse"], model.bse.values)
    c.close("t values", ours["tvalues"], model.tvalues.values)
    c.close("p values", ours["pvalues"], model.pvalues.values, scale=0.0)

    t1 = anova_lm(model, typ=1)
    nt = len(terms)
    ss_scale = model.centered_tss
    c.close("Type I SS", ours["typ1"]["sum_sq"], t1["sum_sq"].values[:nt], scale=ss_scale)
    c.close("Type I F", ours["typ1"]["F"], t1["F"].values[:nt])
    c.close("Type I p", ours["typ1"]["p"], t1["PR(>F)"].values[:nt], scale=0.0)
    c.close("residual SS (typ1 row)", ours["ssr"], t1["sum_sq"].values[nt], scale=ss_scale)

    t3 = anova_lm(model, typ=3)  # rows: Intercept, terms..., Residual
    c.close("Type III SS", ours["typ3"]["sum_sq"], t3["sum_sq"].values[1 : nt + 1], scale=ss_scale)
    c.close("Type III F", ours["typ3"]["F"], t3["F"].values[1 : nt + 1])
    c.close("Type III p", ours["typ3"]["p"], t3["PR(>F)"].values[1 : nt + 1], scale=0.0)

    c.close("model SS", ours["model"]["ss"], model.ess, scale=ss_scale)
    c.close("model df", ours["model"]["df"], model.df_model)
    c.close("model F", ours["model"]["F"], model.fvalue)
    c.close("model p", ours["model"]["p"], model.f_pvalue, scale=0.0)
    c.close("residual SS", ours["ssr"], model.ssr, scale=ss_scale)
    c.close("residual df", ours["df_resid"], model.df_resid)
    c.close("cor total SS", ours["cor_total"], model.centered_tss)
    c.close("R²", ours["rsquared"], model.rsquared)
    c.close("adjusted R²", ours["rsquared_adj"], model.rsquared_adj)
    c.close("std dev", ours["std_dev"], np.sqrt(model.scale))

    infl = model.get_influence()
    c.close("leverage", ours["leverage"], infl.hat_matrix_diag)
    c.close("PRESS", ours["press"], infl.ess_press, scale=ss_scale)
    c.close("predicted R²", ours["pred_rsquared"], 1.0 - infl.ess_press / model.centered_tss)
    n, p = exog.shape
    fitted = model.fittedvalues.values
    adeq = (fitted.max() - fitted.min()) / np.sqrt(p * model.scale / n)
    c.close("adequate precision", ours["adeq_precision"], adeq)
    vif = [variance_inflation_factor(exog, j) for j in range(1, p)]
    c.close("VIF", ours["vif"], vif)

    # Lack of fit: the model against the saturated cell-means model of the distinct design points.
    keys = [tuple(np.round(r, 9)) for r in x]
    ids = {}
    df["point"] = [ids.setdefault(key, len(ids)) for key in keys]
    lof = ours.get("lof")
    if len(ids) < n and len(ids) > p:
        saturated = smf.ols("y ~ C(point)", data=df).fit()
        cmp = anova_lm(model, saturated)
        if lof is None:
            c.errors.append(f"{name}: statsmodels finds lack of fit (df {cmp['df_diff'][1]}), we report none")
        else:
            c.close("lack-of-fit SS", lof["ss"], cmp["ss_diff"].values[1], scale=ss_scale)
            c.close("lack-of-fit df", lof["df"], cmp["df_diff"].values[1])
            c.close("lack-of-fit F", lof["F"], cmp["F"].values[1])
            c.close("lack-of-fit p", lof["p"], cmp["Pr(>F)"].values[1], scale=0.0)
            c.close("pure-error SS", ours["pure_error"]["ss"], saturated.ssr, scale=ss_scale)
            c.close("pure-error df", ours["pure_error"]["df"], saturated.df_resid)
    elif lof is not None:
        c.errors.append(f"{name}: we report lack of fit but the design has no replicates beyond the model")

    # Predictions with standard errors at off-design points.
    pts = np.asarray(ours["predict"]["x"], dtype=float)
    new = pd.DataFrame({col(i): pts[:, i] for i in range(k)})
    pred = model.get_prediction(new)
    c.close("prediction", ours["predict"]["mean"], pred.predicted_mean)
    c.close("prediction se (mean)", ours["predict"]["se_mean"], pred.se_mean)
    c.close("prediction se (observation)", ours["predict"]["se_obs"], pred.se_obs)
    # The response averaged over the points: the prediction at the mean model row.
    # (The model rows built as above, which statsmodels' own matrix was just checked against.)
    rows = np.column_stack([np.ones(len(pts))] + [np.prod(pts ** np.asarray(t), axis=1) for t in terms])
    avg = model.get_prediction(exog=rows.mean(axis=0, keepdims=True), transform=False)
    mean_of = ours["predict"]["mean_of"]
    c.close("mean prediction", mean_of["mean"], avg.predicted_mean)
    c.close("mean prediction se (mean)", mean_of["se_mean"], avg.se_mean)
    c.close("mean prediction se (observation)", mean_of["se_obs"], avg.se_obs)
    return c


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: doe_statsmodels.py CASES.json")
    with open(sys.argv[1]) as f:
        cases = json.load(f)["cases"]
    errors = []
    total = 0
    worst = 0.0
    for case in cases:
        c = check_case(case)
        errors += c.errors
        total += c.count
        worst = max(worst, c.worst)
    if errors:
        print("\n".join(errors), file=sys.stderr)
        sys.exit(f"{len(errors)} of {total} values disagree with statsmodels beyond {TOL}")
    print(f"{total} values in {len(cases)} cases agree with statsmodels to {TOL} (largest relative difference {worst:.1e})")


if __name__ == "__main__":
    main()
