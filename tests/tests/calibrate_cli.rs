//! `shovel calibrate` end to end on the analytic plan (a closed-form response with a known answer):
//! every target is hit on verification, the screening drops the factor without effect, the run
//! store is real HDF5 (read back by h5py) and a second invocation resumes every run from it; a bad
//! plan is an error naming file and line.

use shovel_tests::*;

#[test]
fn calibrate_hits_targets_writes_reports_and_resumes() {
    let dir = tempdir();
    let out = dir.path().join("cal");
    let plan = root().join("examples/calibrate/analytic.toml");
    let first = json(&ok(shovel()
        .arg("calibrate")
        .arg(&plan)
        .arg("--out")
        .arg(&out)
        .arg("--json")));
    let targets = first["chain"]["targets"].as_array().unwrap();
    assert_eq!(targets.len(), 6);
    for t in targets {
        assert!(t["relative_error_pct"].as_f64().unwrap() < 0.5, "{t}");
    }
    let sig: Vec<&str> = first["chain"]["significant"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(sig, ["static_friction", "rolling_friction", "surface_energy"]);
    assert_eq!(first["resumed_runs"].as_u64(), Some(0));
    let n_runs = ["ccd", "screening", "bbd"]
        .iter()
        .map(|s| first["chain"][s]["response"].as_array().unwrap().len())
        .sum::<usize>();

    // The store, as another tool sees it.
    let check = r#"
import sys, h5py
f = h5py.File(sys.argv[1], "r")
n = 0
for stage in ("ccd", "screening", "bbd", "verify"):
    g = f[stage]
    names = g.attrs["factors"].split(",")
    assert names == ["restitution", "static_friction", "rolling_friction", "surface_energy"], names
    assert g["inputs"].shape == (len(g["response"]), 4), (stage, g["inputs"].shape)
    assert len(g["run"]) == len(g["response"])
    n += len(g["response"])
assert 'kind = "analytic"' in f.attrs["experiment"], f.attrs["experiment"]
print(n)
"#;
    let o = ok(python().arg("-c").arg(check).arg(out.join("runs.h5")));
    let stored: usize = String::from_utf8_lossy(&o.stdout).trim().parse().unwrap();
    // Three verification replicates per target (the chain's default).
    assert_eq!(stored, n_runs + 6 * 3);

    // The report and the parameter sets.
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("Lack of Fit") && html.contains("Pareto"));
    // Every target's verification rounds as a strip chart, with its tolerance band.
    assert_eq!(html.matches("every replicate, mean and 95 % interval").count(), 6);
    assert_eq!(html.matches("<svg").count(), html.matches("</svg>").count());
    let params: toml::Value = toml::from_str(&std::fs::read_to_string(out.join("parameters.toml")).unwrap()).unwrap();
    assert_eq!(params["set"].as_array().unwrap().len(), 6);
    assert!(params["moisture_model"]["curves"].as_array().unwrap().len() == 4);

    // Resume: every designed run comes from the store.
    let again = json(&ok(shovel()
        .arg("calibrate")
        .arg(&plan)
        .arg("--out")
        .arg(&out)
        .arg("--json")));
    assert_eq!(again["resumed_runs"].as_u64(), Some(n_runs as u64 + 6 * 3));
    assert_eq!(again["chain"]["targets"], first["chain"]["targets"]);

    // A changed experiment does not resume from runs made under the old one.
    let changed = dir.path().join("changed.toml");
    let text = std::fs::read_to_string(&plan).unwrap();
    assert!(text.contains("intercept = 20.0"));
    std::fs::write(&changed, text.replace("intercept = 20.0", "intercept = 21.0")).unwrap();
    let before = std::fs::read(out.join("runs.h5")).unwrap();
    let e = fails(shovel().arg("calibrate").arg(&changed).arg("--out").arg(&out));
    assert!(
        e.contains("runs.h5") && e.contains("another experiment") && e.contains("intercept = 21.0"),
        "{e}"
    );
    assert_eq!(
        std::fs::read(out.join("runs.h5")).unwrap(),
        before,
        "the store was touched"
    );
}

#[test]
fn a_bad_plan_names_file_and_line() {
    let dir = tempdir();
    let plan = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(root().join("examples/calibrate/analytic.toml"))
        .unwrap()
        .replace("high = 10.0", "high = 10.0\nhihg = 3");
    std::fs::write(&plan, text).unwrap();
    let e = fails(shovel().arg("calibrate").arg(&plan));
    assert!(e.contains("bad.toml:") && e.contains("hihg"), "{e}");
}
