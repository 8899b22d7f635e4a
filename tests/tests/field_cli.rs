//! The analysis commands end to end through the `shovel` binary: a generated campaign (unit →
//! virtual bus → log → ingest), its new tables read back by h5py, `predict`, `compare`, `diagnose`,
//! the study's case in `shovel demo`, and bad input.

use shovel_tests::{fails, ok, python, shovel};
use std::path::Path;

fn json(out: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
}

fn generate(dir: &Path, effect: &str, extra: &[&str]) -> std::path::PathBuf {
    ok(shovel()
        .args(["campaign", "generate", "--out"])
        .arg(dir)
        .args([
            "--seed",
            "11",
            "--effect",
            effect,
            "--runs",
            "4",
            "--duration",
            "20",
            "--json",
        ])
        .args(extra));
    dir.join("campaign.h5")
}

#[test]
fn a_generated_campaign_is_predicted_compared_and_diagnosed() {
    let dir = tempfile::tempdir().unwrap();
    let c = generate(dir.path(), "speed", &["--magnitude", "3000"]);
    // h5py sees the tractor's speed and the depth readings as tables, speeds near the set-points.
    ok(python().args(["-c", "import h5py,sys,numpy as np\nf=h5py.File(sys.argv[1])\nfor k in f['runs']:\n g=f['runs'][k]; gs=g['ground_speed'][:]; d=g['depth'][:]\n assert len(gs)>150 and np.all(np.diff(gs['time'])>0) and np.all(np.diff(gs['distance_m'])>=0), k\n assert abs(gs['speed_m_per_s'].mean()-g.attrs['speed_m_per_s'])<0.05*g.attrs['speed_m_per_s']+0.01, k\n assert len(d)>=2 and abs(d['depth_m'].mean()-g.attrs['depth_setpoint_m'])<0.02, k"]).arg(&c));

    let pred = dir.path().join("pred");
    let out = ok(shovel().arg("predict").arg(&c).arg("--out").arg(&pred).arg("--json"));
    let p = json(&out);
    assert_eq!(p.as_array().unwrap().len(), 4);
    let csv = std::fs::read_to_string(pred.join("run-01.csv")).unwrap();
    assert!(csv.starts_with(
        "time,speed_m_per_s,depth_m,moisture_pct_wet,predicted_draft_n,predicted_low_n,predicted_high_n,measured_draft_n\n"
    ));
    // The bundled surrogate stores its source's runs: every sample has its prediction interval.
    for line in csv.lines().skip(1).step_by(97) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        assert!(v[5] < v[4] && v[4] < v[6], "{line}");
    }
    for r in p.as_array().unwrap() {
        let band = &r["mean_predicted_interval_n"];
        let mean = r["mean_predicted_n"].as_f64().unwrap();
        assert!(
            band[0].as_f64().unwrap() < mean && mean < band[1].as_f64().unwrap(),
            "{r}"
        );
    }
    // 20 s at 200 Hz, one line per sample plus the header.
    assert!(
        (csv.lines().count() as i64 - 4001).abs() <= 5,
        "{}",
        csv.lines().count()
    );

    let rep = dir.path().join("cmp");
    let out = ok(shovel().arg("compare").arg(&c).arg("--out").arg(&rep).arg("--json"));
    let cmp = json(&out);
    // The hidden v² term the simulation lacks makes every run's simulated mean low.
    for r in cmp.as_array().unwrap() {
        assert!(r["relative_error_pct"].as_f64().unwrap() < -3.0, "{r}");
        // The simulation's own interval is centred on its mean over the window.
        let band = &r["simulation_interval_n"];
        let (lo, hi) = (band[0].as_f64().unwrap(), band[1].as_f64().unwrap());
        let sim = r["predicted"]["mean"]["mean"].as_f64().unwrap();
        assert!(
            lo < sim && sim < hi && (0.5 * (lo + hi) - sim).abs() < 0.02 * (hi - lo),
            "{r}"
        );
    }
    let html = std::fs::read_to_string(rep.join("report.html")).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>") && html.matches("<svg").count() >= 8);

    let diag = dir.path().join("diag");
    let out = ok(shovel().arg("diagnose").arg(&c).arg("--out").arg(&diag).arg("--json"));
    let d = json(&out);
    assert_eq!(d["verdict"]["effect"], "speed", "{d}");
    let m = d["verdict"]["magnitude"].as_f64().unwrap();
    assert!((m - 3000.0).abs() < 450.0, "{m}");
    assert!(d["gain"]["rmse_after_n"].as_f64() < d["gain"]["rmse_before_n"].as_f64());
    assert!(diag.join("report.html").exists() && diag.join("diagnosis.json").exists());
}

#[test]
fn a_residual_outside_the_library_is_called_unexplained() {
    let dir = tempfile::tempdir().unwrap();
    let c = generate(dir.path(), "none", &["--unmodelled-n", "150"]);
    let out = ok(shovel()
        .arg("diagnose")
        .arg(&c)
        .arg("--out")
        .arg(dir.path().join("d"))
        .arg("--json"));
    let d = json(&out);
    assert_eq!(d["verdict"]["unexplained"], true, "{}", d["verdict"]);
}

#[test]
fn a_campaign_on_the_dem_surrogate_is_sized_to_its_ranges_and_diagnosed() {
    // The DEM surrogate spans 0.15–0.4 m/s and 0.04–0.10 m (the analytic one 0.1–0.7 and
    // 0.08–0.25): the set-points and the hidden depth offset follow its ranges.
    let dir = tempfile::tempdir().unwrap();
    let dem = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/surrogate/soilbin.toml");
    let text = std::fs::read_to_string(&dem).unwrap();
    let sur: toml::Value = toml::from_str(&text).unwrap();
    let range = |k: usize| {
        let f = &sur["factors"][k];
        (f["low"].as_float().unwrap(), f["high"].as_float().unwrap())
    };
    let (v, d) = (range(0), range(1));
    let c = generate(dir.path(), "depth", &["--surrogate", dem.to_str().unwrap()]);
    for k in 1..=4 {
        let sheet: toml::Value =
            toml::from_str(&std::fs::read_to_string(dir.path().join(format!("run-0{k}-sheet.toml"))).unwrap()).unwrap();
        let (speed, depth) = (
            sheet["speed_m_per_s"].as_float().unwrap(),
            sheet["depth_setpoint_m"].as_float().unwrap(),
        );
        assert!(speed > v.0 && speed < v.1, "run {k}: {speed} m/s outside {v:?}");
        assert!(depth > d.0 && depth < d.1, "run {k}: {depth} m outside {d:?}");
    }
    let hidden: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("hidden.json")).unwrap()).unwrap();
    let m = hidden["magnitude"].as_f64().unwrap().abs();
    // 12–30 mm on the analytic surrogate's 0.17 m of depth range, scaled to this one's.
    let k = (d.1 - d.0) / (0.25 - 0.08);
    assert!(m >= 0.012 * k * 0.999 && m <= 0.030 * k * 1.001, "{m} m");
    let out = ok(shovel()
        .arg("diagnose")
        .arg(&c)
        .arg("--surrogate")
        .arg(&dem)
        .arg("--out")
        .arg(dir.path().join("d"))
        .arg("--json"));
    let j = json(&out);
    let got = j["verdict"]["magnitude"].as_f64().unwrap().abs();
    println!(
        "hidden depth offset {m} m, diagnosed {} {got} m",
        j["verdict"]["effect"]
    );
    assert_eq!(j["verdict"]["effect"], "depth");
    assert!((got / m - 1.0).abs() < 0.25, "{got} vs {m}");
    assert!(j["gain"]["rmse_after_n"].as_f64().unwrap() < j["gain"]["rmse_before_n"].as_f64().unwrap());
}

#[test]
fn the_demo_tells_the_studys_case() {
    let dir = tempfile::tempdir().unwrap();
    let out = ok(shovel()
        .arg("demo")
        .arg("--out")
        .arg(dir.path())
        .args(["--speed", "20", "--json"]));
    let d = json(&out);
    let st = &d["study"];
    assert_eq!(st["verdict"]["effect"], "moisture", "{}", st["verdict"]);
    // The field was 1.56 % wetter than the set on average (±0.5 % between runs by construction).
    let m = st["verdict"]["magnitude"].as_f64().unwrap();
    assert!((m - 1.56).abs() < 0.35, "{m}");
    assert!(st["gain"]["rmse_after_n"].as_f64() < st["gain"]["rmse_before_n"].as_f64());
    assert!(st["gain"]["mean_rel_error_after_pct"].as_f64() < st["gain"]["mean_rel_error_before_pct"].as_f64());
    assert!(Path::new(st["diagnosis_report"].as_str().unwrap()).exists());
}

#[test]
fn bad_input_is_named_and_fails() {
    let dir = tempfile::tempdir().unwrap();
    let not_h5 = dir.path().join("x.h5");
    std::fs::write(&not_h5, "not hdf5").unwrap();
    assert!(fails(shovel().arg("diagnose").arg(&not_h5).arg("--json")).contains("x.h5"));

    // One row of thirty outside the fitted speeds is reported (all rows are checked).
    let fast = dir.path().join("fast.csv");
    let rows: String = (0..30)
        .map(|i| format!("{i},{},0.15\n", if i == 17 { 0.9 } else { 0.3 }))
        .collect();
    std::fs::write(&fast, format!("time,speed_m_per_s,depth_m\n{rows}")).unwrap();
    let out = ok(shovel()
        .arg("predict")
        .arg(&fast)
        .args(["--moisture", "9", "--json", "--out"])
        .arg(dir.path().join("fast-pred.csv")));
    let j = json(&out);
    assert!(j.to_string().contains("\"outside_ranges\":[\"speed_m_per_s\"]"), "{j}");

    // A channel shorter than `time` (a hand-edited file) is named, not a panic.
    let short = generate(&dir.path().join("short"), "none", &[]);
    ok(python()
        .args(["-c", "import h5py,sys\nf=h5py.File(sys.argv[1],'r+')\ng=f['runs/run-01']\nt=g['bridge_temp'][:]\ndel g['bridge_temp']\ng['bridge_temp']=t[:-5]"])
        .arg(&short));
    let e = fails(shovel().arg("diagnose").arg(&short).arg("--json"));
    assert!(
        e.contains("run-01") && e.contains("bridge_temp") && e.contains("values, but `time` has"),
        "{e}"
    );

    let csv = dir.path().join("cond.csv");
    std::fs::write(&csv, "time,speed_m_per_s,depth_m\n0,0.2,0.15\n0.1,0.2,oops\n").unwrap();
    let e = fails(
        shovel()
            .arg("predict")
            .arg(&csv)
            .args(["--moisture", "9", "--out"])
            .arg(dir.path().join("p.csv")),
    );
    assert!(e.contains("cond.csv:3") && e.contains("depth_m"), "{e}");
    assert!(!dir.path().join("p.csv").exists());

    let bad = dir.path().join("s.toml");
    std::fs::write(&bad, "format = \"shovel-surrogate\"\n").unwrap();
    let e = fails(
        shovel()
            .arg("predict")
            .arg(&csv)
            .args(["--moisture", "9", "--surrogate"])
            .arg(&bad)
            .arg("--out")
            .arg(dir.path().join("p.csv")),
    );
    assert!(e.contains("s.toml"));

    // A surrogate predicting no draft at the middle of its set-points: nothing to size a campaign to.
    let analytic =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/surrogate/analytic.toml")).unwrap();
    let negative = dir.path().join("negative.toml");
    std::fs::write(
        &negative,
        analytic[..analytic.find("[[runs]]").unwrap()].replacen("coefficients = [", "coefficients = [-", 1),
    )
    .unwrap();
    let e = fails(
        shovel()
            .args(["campaign", "generate", "--surrogate"])
            .arg(&negative)
            .arg("--out")
            .arg(dir.path().join("neg")),
    );
    assert!(e.contains("no campaign to size"), "{e}");

    let e = fails(
        shovel()
            .args(["campaign", "generate", "--effect", "humidity", "--out"])
            .arg(dir.path().join("g")),
    );
    assert!(e.contains("thermal-drift"));

    // Run counts and lengths outside a campaign's limits are refused before anything is written,
    // and a regeneration clears the old answer key first.
    let g = dir.path().join("g");
    std::fs::create_dir_all(&g).unwrap();
    std::fs::write(g.join("hidden.json"), b"{}").unwrap();
    for (flag, value) in [
        ("--duration", "inf"),
        ("--duration", "1e9"),
        ("--runs", "0"),
        ("--runs", "100000"),
    ] {
        let e = fails(shovel().args(["campaign", "generate", flag, value, "--out"]).arg(&g));
        assert!(
            e.contains("a campaign holds 1–100 runs of 8–3600 s"),
            "{flag} {value}: {e}"
        );
        assert!(g.join("hidden.json").exists(), "refused before anything is touched");
    }
}

#[test]
fn the_analytic_surrogate_refits_to_the_committed_file_and_leaves_a_dem_run_store_alone() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = dir.path().join("s.toml");
    // A DEM fit's interrupted store beside the output is not this analytic fit's to remove.
    let store = dir.path().join("s.runs.h5");
    std::fs::write(&store, b"runs of an interrupted DEM fit").unwrap();
    let o = ok(shovel()
        .args(["surrogate", "fit"])
        .arg(root.join("examples/surrogate/analytic.toml"))
        .arg("--out")
        .arg(&out)
        .arg("--json"));
    let fitted = json(&o);
    let committed: toml::Value =
        toml::from_str(&std::fs::read_to_string(root.join("data/surrogate/analytic.toml")).unwrap()).unwrap();
    let (a, b) = (
        fitted["coefficients"].as_array().unwrap(),
        committed["coefficients"].as_array().unwrap(),
    );
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        let (x, y) = (x.as_f64().unwrap(), y.as_float().unwrap());
        assert!((x - y).abs() <= 1e-9 * y.abs().max(1.0), "{x} vs {y}");
    }
    assert!(out.exists() && store.exists());
}
