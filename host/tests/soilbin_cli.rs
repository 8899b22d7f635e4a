//! `shovel sim soilbin`: a reduced bed at the field's moisture, its soil from the committed
//! calibration's moisture model, writes a trace and a summary that agree with each other and with
//! the model; a direct shear test of its soil (`--shear`, `sim shear`) gives the cross-check its
//! own c and φ; bad files and moistures fail naming what is wrong.

use shovel_sim::calibrate::store::RunStore;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A few hundred 8 mm spheres in a periodic slice (the sim crate's reduced test bed).
const TINY: &str = r#"
preset = "coarse"
moisture_pct_wet = 9.56
calibration = "CAL"
[bin]
particle_radius = 0.008
length = 0.30
width = 0.06
depth = 0.12
layers = 1
layer_settle_time = 0.15
bond_time = 0.8
working_depth = 0.05
travel_time = 0.7
steady_after = 0.03
threads = 1
[bin.bond]
normal_stiffness = 1e9
shear_stiffness = 1e9
critical_normal_stress = 2e4
critical_shear_stress = 2e4
disk_radius = 4e-3
[bin.tool]
length = 0.06
"#;

fn write_tiny(dir: &Path, replace: (&str, &str)) -> PathBuf {
    let cal = repo().join("data/calibration/repose/parameters.toml");
    let text = TINY
        .replace("CAL", &cal.display().to_string())
        .replace(replace.0, replace.1);
    let p = dir.join("bin.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// The committed moisture model evaluated here, independently of the tool.
fn model_at(m: f64) -> Vec<(String, f64)> {
    let text = std::fs::read_to_string(repo().join("data/calibration/repose/parameters.toml")).unwrap();
    let v: toml::Value = toml::from_str(&text).unwrap();
    v["moisture_model"]["curves"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let coef: Vec<f64> = c["coefficients"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_float().unwrap())
                .collect();
            let y = coef.iter().enumerate().map(|(i, a)| a * m.powi(i as i32)).sum();
            (c["name"].as_str().unwrap().to_string(), y)
        })
        .collect()
}

#[test]
fn a_reduced_bin_at_the_field_moisture_writes_a_consistent_trace_and_summary() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_tiny(dir.path(), ("", ""));
    let out_dir = dir.path().join("out");
    let j = run_json(&["sim", "soilbin"], &file, &out_dir);
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(j, saved, "--json prints what summary.json holds");
    // The soil–soil contact is the moisture model at 9.56 %.
    assert_eq!(j["moisture_pct_wet"], 9.56);
    let applied = j["applied_parameters"].as_array().unwrap();
    for (name, want) in model_at(9.56) {
        let got = applied
            .iter()
            .find(|a| a[0] == name.as_str())
            .unwrap_or_else(|| panic!("{name} not applied"))[1]
            .as_f64()
            .unwrap();
        assert!(
            (got - want).abs() <= 1e-12 * want.abs().max(1e-12),
            "{name}: {got} vs {want}"
        );
        let in_bin = j["bin"]["soil_soil"][&name].as_f64().unwrap();
        assert_eq!(in_bin, got, "{name} in the bin that ran");
    }
    // The trace: one row per 10 ms of the cut, and the steady mean recomputed from it.
    let csv = std::fs::read_to_string(out_dir.join("trace.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "time_s,edge_x_m,depth_m,speed_m_per_s,draft_n,vertical_n,lateral_n,bonds_intact"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert!((rows.len() as i64 - 70).abs() <= 1, "{} rows", rows.len());
    let steady: Vec<f64> = rows.iter().filter(|r| r[1] >= 0.03).map(|r| r[4]).collect();
    let mean = steady.iter().sum::<f64>() / steady.len() as f64;
    let r = &j["result"];
    assert_eq!(r["steady_samples"].as_u64().unwrap() as usize, steady.len());
    let m = r["mean_draft"].as_f64().unwrap();
    // The CSV rounds each force to 0.1 mN.
    assert!((mean - m).abs() < 1e-3, "{mean} vs {m}");
    assert!(m > 0.0);
    // Speed and depth as set, scaled to the coarse preset's 0.30 m report width.
    assert!(rows.iter().all(|r| r[3] == 0.2 && r[2] == 0.05));
    let per_m = r["draft_per_width"].as_f64().unwrap();
    assert!((per_m * 0.30 - r["draft_scaled"].as_f64().unwrap()).abs() < 1e-9 * per_m.abs());
    // The mean's 95 % interval: its effective sample count n / τ, τ = 1 + 2 Σ ρ_k summed in pairs
    // (ρ_2m + ρ_2m+1) while they stay positive and do not grow, up to lag n/3 (Geyer's initial
    // monotone sequence), and a half-width of at least 1.96 sd/√n_eff.
    let ci = &j["draft_ci95"];
    let (n, dev) = (steady.len() as f64, steady.iter().map(|x| x - mean).collect::<Vec<_>>());
    let var: f64 = dev.iter().map(|d| d * d).sum();
    let rho = |k: usize| dev.iter().zip(&dev[k..]).map(|(a, b)| a * b).sum::<f64>() / var;
    let (mut tau, mut prev, mut k) = (-1.0, f64::INFINITY, 0);
    while k < steady.len() / 3 {
        let pair = rho(k) + rho(k + 1);
        if pair <= 0.0 {
            break;
        }
        prev = pair.min(prev);
        tau += 2.0 * prev;
        k += 2;
    }
    let n_eff = ci["n_eff"].as_f64().unwrap();
    let want = (n / tau.max(1.0)).clamp(2.0, n);
    // The CSV's rounding moves the autocorrelations in their sixth digit.
    assert!(
        (n_eff - want).abs() < 1e-4 * n_eff,
        "n_eff {n_eff}, want {want}, τ = {tau} over {n}"
    );
    let (lo, hi) = (ci["lo"].as_f64().unwrap(), ci["hi"].as_f64().unwrap());
    let sd = r["draft_std"].as_f64().unwrap();
    assert!(
        lo < m && m < hi && 0.5 * (hi - lo) >= 1.96 * sd / n_eff.sqrt() * 0.999,
        "[{lo}, {hi}]"
    );
    let scaled = &j["draft_scaled_ci95"];
    let k = r["draft_scaled"].as_f64().unwrap() / m;
    assert!((scaled[0].as_f64().unwrap() - k * lo).abs() < 1e-9 * k * hi.abs());
    assert!((scaled[1].as_f64().unwrap() - k * hi).abs() < 1e-9 * k * hi.abs());
    // The analytic cross-check at the same moisture, geometry and width.
    let c = &j["cross_check"];
    assert_eq!(c["moisture_pct_wet"], 9.56);
    let wide = c["wide_blade_n"].as_f64().unwrap();
    assert!(wide > 0.0);
    let ratio = c["dem_over_analytic"].as_f64().unwrap();
    assert!((ratio - r["draft_scaled"].as_f64().unwrap() / wide).abs() < 1e-9 * ratio.abs());
    // TINY's bonds are its own, not a UCF calibration's: no strength of its own to compare.
    assert!(c["own_strength"].is_null(), "{c}");
}

/// A direct shear test of TINY's soil in a box 8 diameters wide, sheared fast (seconds).
const SHEAR: &str = r#"
[shear]
side = 0.13
half_height = 0.035
normal_stresses = [1e3, 3e3]
shear_speed = 0.05
consolidation_time = 0.02
record_interval = 0.002
smoothing = 5
"#;

/// TINY with SHEAR's table.
fn write_tiny_with_shear(dir: &Path) -> PathBuf {
    let file = write_tiny(dir, ("", ""));
    let mut text = std::fs::read_to_string(&file).unwrap();
    text.push_str(SHEAR);
    std::fs::write(&file, text).unwrap();
    file
}

/// Runs `shovel ARGS FILE --out OUT --json`, which must succeed, and returns what it printed.
fn run_json(args: &[&str], file: &Path, out_dir: &Path) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_shovel"))
        .args(args)
        .arg(file)
        .arg("--out")
        .arg(out_dir)
        .arg("--json")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_shear_test_gives_the_cross_check_the_soils_own_c_and_phi() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_tiny_with_shear(dir.path());
    let out_dir = dir.path().join("out");
    let j = run_json(&["sim", "soilbin"], &file, &out_dir);
    let shear = &j["shear"];
    let runs = shear["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    assert!(
        runs.iter().all(|r| r["curve"].as_array().unwrap().is_empty()),
        "curves are the CSV"
    );
    // shear.csv: every run's curve, and each peak (of the smoothed curve) inside its raw range.
    let csv = std::fs::read_to_string(out_dir.join("shear.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "target_normal_stress_pa,displacement_m,shear_stress_pa,normal_stress_pa,dilation_m,bonds_intact"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    for r in runs {
        let s = r["target_normal_stress"].as_f64().unwrap();
        let tau: Vec<f64> = rows.iter().filter(|x| x[0] == s).map(|x| x[2]).collect();
        // 0.1 × 0.13 m at 0.05 m/s, a sample every 2 ms (rounded to whole steps).
        assert!((tau.len() as f64 / 130.0 - 1.0).abs() < 0.05, "{} samples", tau.len());
        let last = rows.iter().rfind(|x| x[0] == s).unwrap()[1];
        assert!((last - 0.013).abs() < 1e-5, "sheared to {last} m");
        let peak = r["peak_shear_stress"].as_f64().unwrap();
        let (lo, hi) = tau
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &t| (a.min(t), b.max(t)));
        assert!(peak > lo && peak <= hi + 1e-3, "{peak} in [{lo}, {hi}]");
    }
    // The cross-check with the test's c and φ: the periodic slice matches the wide blade.
    let c = &j["cross_check"]["sheared"];
    let m = &shear["mohr_coulomb"];
    assert_eq!(c["cohesion_pa"], m["cohesion_pa"]);
    assert_eq!(c["friction_angle_deg"], m["friction_angle_deg"]);
    assert_eq!(
        c["cohesion_used_pa"].as_f64().unwrap(),
        m["cohesion_pa"].as_f64().unwrap().max(0.0)
    );
    let ratio = c["dem_over_analytic"].as_f64().unwrap();
    let draft = j["result"]["draft_scaled"].as_f64().unwrap();
    let wide = c["wide_blade_n"].as_f64().unwrap();
    assert!(
        (ratio * wide - draft).abs() < 1e-9 * draft.abs(),
        "{ratio} × {wide} vs {draft}"
    );
    // A bad field of the table is named with its line.
    let bad = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(&file)
        .unwrap()
        .replace("shear_speed = 0.05", "shear_sped = 0.05");
    std::fs::write(&bad, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_shovel"))
        .args(["sim", "soilbin"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("shear.shear_sped"), "{e}");
}

#[test]
fn sim_shear_alone_writes_what_it_prints() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_tiny_with_shear(dir.path());
    let out_dir = dir.path().join("out");
    let j = run_json(&["sim", "shear"], &file, &out_dir);
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("shear.json")).unwrap()).unwrap();
    assert_eq!(j, saved, "--json prints what shear.json holds");
    assert_eq!(j["runs"].as_array().unwrap().len(), 2);
    assert!(j["mohr_coulomb"]["friction_angle_deg"].as_f64().unwrap() > 0.0);
    let csv = std::fs::read_to_string(out_dir.join("shear.csv")).unwrap();
    assert!(csv.lines().count() > 2 * 100, "{} lines", csv.lines().count());
}

#[test]
fn a_cut_too_short_for_a_steady_window_says_so_instead_of_printing_nan() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_tiny(dir.path(), ("travel_time = 0.7", "travel_time = 0.1"));
    let out = Command::new(env!("CARGO_BIN_EXE_shovel"))
        .args(["sim", "soilbin"])
        .arg(&file)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("no steady samples") && !stdout.contains("NaN N mean"),
        "{stdout}"
    );
    assert!(stderr.contains("lengthen travel_time"), "{stderr}");
}

#[test]
fn bad_soil_bin_files_and_moistures_fail_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let run = |file: &Path, extra: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_shovel"))
            .args(["sim", "soilbin"])
            .arg(file)
            .args(extra)
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let f = write_tiny(dir.path(), ("layers = 1", "layerz = 1"));
    let e = run(&f, &[]);
    assert!(e.contains("bin.toml:10: bin.layerz"), "{e}");
    let f = write_tiny(dir.path(), ("working_depth = 0.05", "working_depth = 0.5"));
    assert!(run(&f, &[]).contains("soilbin.working_depth"));
    let f = write_tiny(dir.path(), ("", ""));
    let e = run(&f, &["--moisture", "25"]);
    assert!(e.contains("outside the calibrated range"), "{e}");
    let f = write_tiny(dir.path(), ("preset = \"coarse\"", "preset = \"fine\""));
    assert!(run(&f, &[]).contains("preset \"fine\""));
    // A moisture with no calibration to take the soil from (none in the working directory).
    let plain = dir.path().join("plain.toml");
    std::fs::write(&plain, "preset = \"coarse\"\n").unwrap();
    let e = run(&plain, &["--moisture", "9.56"]);
    assert!(e.contains("needs a calibration"), "{e}");
}

/// The committed bond calibration's moisture model at `m`, read here independently of the tool.
fn bond_model_at(m: f64) -> (f64, Vec<(String, f64)>) {
    let text = std::fs::read_to_string(repo().join("data/calibration/ucs/parameters.toml")).unwrap();
    let v: toml::Value = toml::from_str(&text).unwrap();
    let radius = v["particle_radius"].as_float().unwrap();
    let curves = v["moisture_model"]["curves"].as_array().unwrap();
    let at = curves
        .iter()
        .map(|c| {
            let coef = c["coefficients"].as_array().unwrap();
            let y = coef
                .iter()
                .enumerate()
                .map(|(i, a)| a.as_float().unwrap() * m.powi(i as i32))
                .sum();
            (c["name"].as_str().unwrap().to_string(), y)
        })
        .collect();
    (radius, at)
}

#[test]
fn bonds_from_a_ucf_calibration_are_its_model_at_the_moisture_scaled_to_the_bins_particles() {
    let dir = tempfile::tempdir().unwrap();
    let bonds = repo().join("data/calibration/ucs/parameters.toml");
    let line = format!(
        "moisture_pct_wet = 9.56\nbond_calibration = {:?}",
        bonds.display().to_string()
    );
    let file = write_tiny(dir.path(), ("moisture_pct_wet = 9.56", &line));
    let r = shovel::soilbincli::resolve(Some(&file), None, None, None, None).unwrap();
    let bond = r.bin.bond.unwrap();
    let (radius, model) = bond_model_at(9.56);
    // TINY's spheres are 8 mm, the calibration's 2 mm: disks 4× wider, stiffness per area ¼,
    // critical stresses as calibrated.
    let ratio = 0.008 / radius;
    assert_eq!(ratio, 4.0);
    for (name, v) in model {
        let (got, want) = match name.as_str() {
            "normal_stiffness" => (bond.normal_stiffness, v / ratio),
            "shear_stiffness" => (bond.shear_stiffness, v / ratio),
            "critical_normal_stress" => (bond.critical_normal_stress, v),
            "critical_shear_stress" => (bond.critical_shear_stress, v),
            "disk_radius" => (bond.disk_radius, v * ratio),
            other => panic!("unexpected bond curve {other}"),
        };
        assert!((got - want).abs() <= 1e-12 * want.abs(), "{name}: {got} vs {want}");
        let reported = r.applied_bond.iter().find(|(n, _)| *n == name).unwrap().1;
        assert_eq!(reported, got, "{name} as reported");
    }
    // Not TINY's own [bin.bond] block: the calibration replaced it.
    assert_ne!(bond.critical_normal_stress, 2e4);
    assert_eq!(
        bond.contact_radius_scale, 1.05,
        "the reach is the bin's, not a calibrated factor"
    );

    // A calibration that did not record its particles cannot be scaled: refused, naming the file.
    let old = dir.path().join("old.toml");
    let text = std::fs::read_to_string(&bonds)
        .unwrap()
        .replacen("particle_radius = 0.002\n", "", 1);
    std::fs::write(&old, text).unwrap();
    let line = format!(
        "moisture_pct_wet = 9.56\nbond_calibration = {:?}",
        old.display().to_string()
    );
    let file = write_tiny(dir.path(), ("moisture_pct_wet = 9.56", &line));
    let e = shovel::soilbincli::resolve(Some(&file), None, None, None, None).unwrap_err();
    let e = format!("{e:#}");
    assert!(e.contains("old.toml") && e.contains("no particle_radius"), "{e}");
    // And a bond calibration without a moisture to read it at.
    let file = write_tiny(dir.path(), ("moisture_pct_wet = 9.56", ""));
    let e = shovel::soilbincli::resolve(Some(&file), None, None, None, Some(&bonds)).unwrap_err();
    assert!(format!("{e:#}").contains("give the moisture"), "{e:#}");
}

#[test]
fn the_dem_surrogate_source_runs_its_design_points_on_one_bed_per_moisture() {
    let dir = tempfile::tempdir().unwrap();
    write_tiny(dir.path(), ("", ""));
    let src = shovel::surrogate::SoilbinSource {
        bin: "bin.toml".into(),
        calibration: repo().join("data/calibration/repose/parameters.toml"),
        parallel_runs: 2,
        steady_length_m: 0.05,
        replicates: 1,
    };
    let points = [[0.2, 0.03, 9.56], [0.2, 0.07, 9.56]];
    // The first point only, as if the fit had been interrupted after it.
    let path = dir.path().join("runs.h5");
    let mut store = RunStore::open(&path).unwrap();
    let first = src.drafts(dir.path(), &points[..1], &mut store).unwrap();
    let mut store = RunStore::open(&path).unwrap();
    assert_eq!(
        store.get("soilbin", 0, &points[0]),
        Some(first[0]),
        "the finished run is in the file"
    );
    let d = src.drafts(dir.path(), &points, &mut store).unwrap();
    println!("drafts at 30 and 70 mm: {d:?} N");
    assert!(d[0] > 0.0 && d[1] > d[0], "{d:?}");
    assert_eq!(d[0], first[0]);
    // A stored run is recalled, not repeated: a response planted in the store comes back.
    let mut planted = RunStore::in_memory();
    let names: Vec<String> = shovel::surrogate::FACTORS.map(String::from).to_vec();
    planted.put("soilbin", 1, &names, &points[1], 123.25).unwrap();
    planted.put("soilbin", 0, &names, &points[0], 45.5).unwrap();
    assert_eq!(
        src.drafts(dir.path(), &points, &mut planted).unwrap(),
        vec![45.5, 123.25]
    );
    // Two beds per point: replicate 0 is the first run above (recalled), replicate 1 is cut in a
    // bed of its own, as run 1 of this one-point design.
    let two = shovel::surrogate::SoilbinSource {
        replicates: 2,
        ..src.clone()
    };
    let mut store = RunStore::open(&path).unwrap();
    let r = two.drafts(dir.path(), &points[..1], &mut store).unwrap();
    println!("drafts on two beds at 30 mm: {r:?} N");
    assert_eq!(r.len(), 2);
    assert_eq!(r[0], first[0]);
    assert!(r[1] > 0.0 && r[1] != r[0], "{r:?}");
    assert_eq!(RunStore::open(&path).unwrap().get("soilbin", 1, &points[0]), Some(r[1]));
    // No bed per point: refused, naming the field.
    let none = shovel::surrogate::SoilbinSource {
        replicates: 0,
        ..src.clone()
    };
    let e = none
        .drafts(dir.path(), &points[..1], &mut RunStore::in_memory())
        .unwrap_err();
    assert!(format!("{e:#}").contains("source.replicates"), "{e:#}");
    // Outside the calibrated moisture range: refused, naming it.
    let e = src
        .drafts(dir.path(), &[[0.2, 0.05, 30.0]], &mut RunStore::in_memory())
        .unwrap_err();
    assert!(format!("{e:#}").contains("outside the calibrated range"), "{e:#}");
}

#[test]
fn a_run_split_by_stop_after_resumes_to_the_same_trace_and_frames() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_tiny(dir.path(), ("layers = 1", "layers = 2"));
    let text = std::fs::read_to_string(&file)
        .unwrap()
        .replace("travel_time = 0.7", "travel_time = 0.3")
        .replace("layer_settle_time = 0.15", "layer_settle_time = 0.1")
        .replace("steady_after = 0.03", "steady_after = 0.01\nstart_x = -0.01");
    std::fs::write(&file, text).unwrap();
    let run = |out: &Path, extra: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_shovel"))
            .args(["sim", "soilbin"])
            .arg(&file)
            .arg("--out")
            .arg(out)
            .args(["--vtk", "0.05", "--json"])
            .args(extra)
            .output()
            .unwrap();
        // A part that stops exits with EX_TEMPFAIL (75, "try again later"), a finished run with 0.
        let want = if extra.contains(&"--stop-after") { 75 } else { 0 };
        assert_eq!(o.status.code(), Some(want), "{}", String::from_utf8_lossy(&o.stderr));
        (
            serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let whole = dir.path().join("whole");
    run(&whole, &[]);

    // Four parts that stop at their first checkpoint, then the rest.
    let parts = dir.path().join("parts");
    let mut stops = Vec::new();
    for k in 0..4 {
        let (j, stderr) = run(&parts, &["--stop-after", "0"]);
        assert_eq!(stderr.contains("resuming from"), k > 0, "{stderr}");
        assert!(parts.join("soilbin.ckpt").exists());
        stops.push((
            j["stage"].as_str().unwrap().to_string(),
            j["layers_done"].as_u64().unwrap(),
            j["samples"].as_u64().unwrap(),
        ));
    }
    let s = |x: &str| x.to_string();
    assert_eq!(
        stops,
        vec![(s("bed"), 1, 0), (s("bed"), 2, 0), (s("cut"), 2, 0), (s("cut"), 2, 1)]
    );
    // The trace so far, to look at while a long cut runs: one sample now.
    let partial = std::fs::read_to_string(parts.join("trace.partial.csv")).unwrap();
    assert_eq!(partial.lines().count(), 2, "{partial}");
    let (j, stderr) = run(&parts, &[]);
    assert!(
        stderr.contains("resuming from") && stderr.contains("the cut, 1 sample recorded"),
        "{stderr}"
    );
    assert!(j["result"]["mean_draft"].as_f64().unwrap() > 0.0, "{j}");
    assert!(
        !parts.join("soilbin.ckpt").exists(),
        "the finished run removes its checkpoint"
    );
    assert!(!parts.join("trace.partial.csv").exists(), "and its partial trace");
    let trace = std::fs::read_to_string(parts.join("trace.csv")).unwrap();
    assert!(
        trace.starts_with(&partial),
        "the partial trace is the start of the whole"
    );

    // The same trace byte for byte, and the same frames (particles and tool), listed once each
    // in the collection.
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    let frames = |d: &Path| {
        let mut v: Vec<_> = std::fs::read_dir(d.join("vtk"))
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        v.sort();
        v
    };
    let same_as_whole = |d: &Path| {
        assert_eq!(read(&whole, "trace.csv"), read(d, "trace.csv"));
        assert_eq!(frames(&whole), frames(d));
        for f in frames(&whole) {
            assert_eq!(read(&whole, &format!("vtk/{f}")), read(d, &format!("vtk/{f}")), "{f}");
        }
    };
    same_as_whole(&parts);
    let all = frames(&whole);
    assert!(all.iter().any(|f| f.starts_with("wall0_")) && all.len() > 4, "{all:?}");

    // Killed between checkpoints (only the cut's start is saved), after frames past it were
    // written: the resumed run drops them from the collection and writes them again.
    let killed = dir.path().join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_shovel"))
        .args(["sim", "soilbin"])
        .arg(&file)
        .arg("--out")
        .arg(&killed)
        .args(["--vtk", "0.05", "--json", "--checkpoint-every", "3600"])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let particles = |d: &Path| {
        std::fs::read_dir(d.join("vtk"))
            .map(|r| {
                r.flatten()
                    .filter(|e| e.file_name().to_string_lossy().starts_with("particles_"))
                    .count()
            })
            .unwrap_or(0)
    };
    while particles(&killed) < 3 && child.try_wait().unwrap().is_none() {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        killed.join("soilbin.ckpt").exists(),
        "the run finished before it could be killed"
    );
    assert!(!killed.join("trace.csv").exists());
    // What a kill mid-write leaves (the temporary files of an atomic write) goes on resuming.
    let leftovers = [
        killed.join(".soilbin.ckpt.tmp-999999"),
        killed.join("vtk/.soilbin.pvd.tmp-999999"),
    ];
    for f in &leftovers {
        std::fs::write(f, b"half").unwrap();
    }
    let (_, stderr) = run(&killed, &[]);
    assert!(
        stderr.contains("resuming from") && stderr.contains("the cut, 0 samples"),
        "{stderr}"
    );
    same_as_whole(&killed);
    assert!(leftovers.iter().all(|f| !f.exists()));

    // Without --out there is nowhere to keep a checkpoint.
    for flag in ["--stop-after", "--checkpoint-every"] {
        let o = Command::new(env!("CARGO_BIN_EXE_shovel"))
            .args(["sim", "soilbin"])
            .arg(&file)
            .args([flag, "10"])
            .output()
            .unwrap();
        assert!(!o.status.success());
        assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("{flag} needs --out")));
    }
}

#[test]
fn a_ucf_calibration_gives_the_unconfined_strength_of_its_verified_sets() {
    // Read independently: the committed bond calibration's sets and column.
    let bonds = repo().join("data/calibration/ucs/parameters.toml");
    let v: toml::Value = toml::from_str(&std::fs::read_to_string(&bonds).unwrap()).unwrap();
    let d = v["column_diameter"].as_float().expect("the column is recorded");
    let sets: Vec<(f64, f64)> = v["set"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["moisture_pct_wet"].as_float().unwrap(),
                s["verified"].as_float().unwrap(),
            )
        })
        .collect();
    let at = |m: f64| sets.iter().find(|s| s.0 == m).unwrap().1;
    let area = std::f64::consts::PI * d * d / 4.0;
    let c = shovel::soilbincli::load_calibration(&bonds).unwrap();
    // Between the 8 % and 12 % sets, linear; at and beyond the ends, the end sets.
    let want = at(8.0) + (9.56 - 8.0) / 4.0 * (at(12.0) - at(8.0));
    let (ucf, q_u) = c.unconfined_strength_at(9.56).unwrap();
    assert!((ucf - want).abs() < 1e-9 * want, "{ucf} vs {want}");
    assert!((q_u - want / area).abs() < 1e-9 * q_u);
    assert_eq!(c.unconfined_strength_at(0.0).unwrap().0, at(1.0));
    assert_eq!(c.unconfined_strength_at(25.0).unwrap().0, at(20.0));
    // A repose calibration has no column: nothing to read.
    let repose = shovel::soilbincli::load_calibration(&repo().join("data/calibration/repose/parameters.toml")).unwrap();
    assert!(repose.unconfined_strength_at(9.56).is_none());
}
