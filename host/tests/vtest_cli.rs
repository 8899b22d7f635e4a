//! `shovel sim repose` and `shovel sim ucs`: one virtual test from a file of test fields (reduced
//! scenes here, seconds each). The printed response agrees with the curve files written beside it,
//! recomputed here from them; bad files fail naming the file and line.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn shovel(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_shovel")).args(args).output().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("shovel-vtest-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// `ReposeTest::quick()` written as a file: a 20 mm tube of 1 mm spheres.
const REPOSE: &str = "
cylinder_inner_diameter = 0.020
cylinder_height = 0.050
fill_height = 0.020
particle_radius = 0.001
lift_speed = 0.05
max_lift_height = 0.050
plate_half_width = 0.06
fill_layer_thickness = 0.025
fill_settle_max_time = 0.3
settle_max_time = 1.0
rayleigh_fraction = 0.35
threads = 1
[particle]
shear_modulus = 1e6
";

/// `UcsTest::quick()` written as a file: a 20 mm column of 1.5 mm spheres.
const UCS: &str = "
diameter = 0.02
height = 0.02
particle_radius = 1.5e-3
solid_fraction = 0.53
radius_spread = 0.1
compaction_load = 105.6
fill_layers = 2
layer_settle_time = 0.03
settle_time = 0.06
compaction_speed = 0.1
bond_formation_delay = 0.01
mould_removal_settle = 0.005
threads = 1
[soil_soil]
surface_energy = 0.0
[bond]
disk_radius = 0.75e-3
";

#[test]
fn a_repose_run_reports_the_mean_of_its_flanks_and_writes_its_profiles() {
    let dir = tmp("repose");
    let file = write(&dir, "repose.toml", REPOSE);
    let out = dir.join("out");
    let o = shovel(&[
        "sim",
        "repose",
        file.to_str().unwrap(),
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let flanks: Vec<f64> = r["flanks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["line"]["angle_deg"].as_f64().unwrap())
        .collect();
    assert_eq!(flanks.len(), 4);
    let mean = flanks.iter().sum::<f64>() / 4.0;
    let angle = r["angle_deg"].as_f64().unwrap();
    assert!((angle - mean).abs() < 1e-9, "{angle} vs mean of flanks {mean}");
    assert!(angle > 5.0 && angle < 60.0, "{angle}");
    // The profile file holds every profile point of the result, with the same heights.
    let csv = std::fs::read_to_string(out.join("profile.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    let points: usize = r["profiles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["points"].as_array().unwrap().len())
        .sum();
    assert_eq!(rows.len(), points);
    let top_max = rows
        .iter()
        .map(|l| l.split(',').nth(2).unwrap().parse::<f64>().unwrap())
        .fold(0.0, f64::max);
    let height = r["heap_height"].as_f64().unwrap();
    assert!(
        top_max >= height - 1e-12,
        "profile top {top_max} below heap height {height}"
    );
    let back: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    assert_eq!(back["angle_deg"], r["angle_deg"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_ucs_run_reports_the_peak_of_its_curve() {
    let dir = tmp("ucs");
    let file = write(&dir, "ucs.toml", UCS);
    let out = dir.join("out");
    let o = shovel(&[
        "sim",
        "ucs",
        file.to_str().unwrap(),
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ucf = r["ucf"].as_f64().unwrap();
    let csv = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("time_s,displacement_m,force_top_n,force_bottom_n,bonds_intact,bonds_broken")
    );
    let peak = lines
        .map(|l| l.split(',').nth(2).unwrap().parse::<f64>().unwrap())
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        ucf > 0.0 && (ucf - peak).abs() <= 1e-9 * ucf,
        "UCF {ucf}, curve peak {peak}"
    );
    assert!(r["bonds_formed"].as_u64().unwrap() > 0);
    // The printed JSON leaves the curve out; result.json keeps it.
    assert_eq!(r["curve"].as_array().unwrap().len(), 0);
    let back: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    assert!(!back["curve"].as_array().unwrap().is_empty());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_virtual_test_files_are_named() {
    let dir = tmp("bad");
    let typo = write(&dir, "typo.toml", "diameter = 0.02\nhieght = 0.02\n");
    let o = shovel(&["sim", "ucs", typo.to_str().unwrap()]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(e.contains("typo.toml:2:") && e.contains("hieght"), "{e}");
    let neg = write(&dir, "neg.toml", "particle_radius = -0.001\n");
    let o = shovel(&["sim", "repose", neg.to_str().unwrap()]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(e.contains("neg.toml") && e.contains("particle_radius"), "{e}");
    let o = shovel(&["sim", "repose", dir.join("missing.toml").to_str().unwrap()]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("missing.toml"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}
