//! `shovel sim run`: runs an example scene and prints a JSON summary; a bad scene fails with the
//! file, line and field.

use std::path::PathBuf;
use std::process::Command;

fn scene(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../sim/scenes")
        .join(name)
}

#[test]
fn runs_the_drop_scene_with_a_json_summary() {
    let out = Command::new(env!("CARGO_BIN_EXE_shovel"))
        .args(["sim", "run"])
        .arg(scene("drop.toml"))
        .arg("--json")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // No progress bar with --json.
    assert!(out.stderr.is_empty(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["particles"], 3);
    assert_eq!(j["removed"], 0);
    let dt = j["dt"].as_f64().unwrap();
    let steps = j["steps"].as_u64().unwrap();
    let t = j["simulated_time"].as_f64().unwrap();
    // drop.toml: end_time = 0.1 s, reached by the first step at or past it.
    assert!(t >= 0.1 - 1e-12 && t < 0.1 + dt, "{t}");
    assert!((steps as f64 * dt - t).abs() < 1e-9);
    // 20 % of the Rayleigh time of a 1 mm glass bead (G = 1e7 Pa, ν = 0.25, ρ = 2500 kg/m³).
    let tr = std::f64::consts::PI * 1e-3 * (2500.0f64 / 1e7).sqrt() / (0.1631 * 0.25 + 0.8766);
    assert!((dt / (0.2 * tr) - 1.0).abs() < 1e-9, "dt {dt}");
    assert!(j["wall_time"].as_f64().unwrap() >= 0.0);
    assert!(j["particle_steps_per_second"].as_f64().unwrap() > 0.0);
    let ke = j["kinetic_energy"].as_f64().unwrap();
    assert!((0.0..1e-6).contains(&ke), "{ke}");
    for k in ["particle_contacts", "plane_contacts", "bonds_intact", "bonds_broken"] {
        assert!(j[k].is_u64(), "{k}: {}", j[k]);
    }
}

#[test]
fn bad_scene_fails_naming_line_and_field() {
    let text = std::fs::read_to_string(scene("drop.toml")).unwrap();
    assert_eq!(text.matches("poisson = 0.25").count(), 1);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, text.replace("poisson = 0.25", "poisson = 0.75")).unwrap();
    let line = text.lines().position(|l| l.contains("poisson = 0.25")).unwrap() + 1;
    let out = Command::new(env!("CARGO_BIN_EXE_shovel"))
        .args(["sim", "run"])
        .arg(&path)
        .arg("--json")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("bad.toml:{line}: material[0].poisson")), "{err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn force_accepts_a_large_time_step() {
    let text = std::fs::read_to_string(scene("drop.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.toml");
    let text = text
        .replace("rayleigh_fraction = 0.2", "rayleigh_fraction = 1.5")
        .replace("end_time = 0.1", "end_time = 0.001");
    std::fs::write(&path, text).unwrap();
    let run = |force: bool| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_shovel"));
        c.args(["sim", "run"]).arg(&path).arg("--json");
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    let out = run(false);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("time.rayleigh_fraction"));
    let out = run(true);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(!j["warnings"].as_array().unwrap().is_empty());
}
