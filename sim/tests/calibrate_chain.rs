//! The calibration chain on an experiment with a known answer: a closed-form "angle of repose" in
//! which restitution has no effect. The chain must screen restitution out, carry the three real
//! factors to the Box–Behnken stage, hit every target within 0.5 % on verification, and resume
//! an interrupted calibration from its HDF5 store without repeating a run.

use std::sync::atomic::{AtomicUsize, Ordering};

use shovel_sim::calibrate::store::RunStore;
use shovel_sim::calibrate::workflow::{run_chain, ChainOptions, Target};
use shovel_sim::doe::design::Factor;

/// Quadratic in (μs, μr, γ) with an interaction, plus ±0.05° of deterministic "noise".
fn angle(x: &[f64]) -> f64 {
    let (e, mu, mur, g) = (x[0], x[1], x[2], x[3]);
    let noise = 0.05 * ((e * 91.0 + mu * 37.0 + mur * 53.0 + g * 7.0).sin());
    20.0 + 20.0 * mu + 30.0 * mur + 1.2 * g - 0.04 * g * g + 8.0 * mu * mur + noise
}

fn factors() -> Vec<Factor> {
    vec![
        Factor::new("restitution", 0.1, 0.7).unwrap(),
        Factor::new("static_friction", 0.2, 0.8).unwrap(),
        Factor::new("rolling_friction", 0.05, 0.35).unwrap(),
        Factor::new("surface_energy", 0.0, 10.0).unwrap(),
    ]
}

fn targets() -> Vec<Target> {
    [
        (1.0, 39.71),
        (4.0, 37.129),
        (8.0, 35.995),
        (12.0, 35.786),
        (16.0, 31.853),
        (20.0, 28.684),
    ]
    .iter()
    .map(|&(m, v)| Target {
        name: format!("{m} %"),
        moisture_pct_wet: m,
        value: v,
    })
    .collect()
}

#[test]
fn chain_screens_hits_targets_and_resumes() {
    let dir = std::env::temp_dir().join(format!("shovel-chain-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("runs.h5");
    let calls = AtomicUsize::new(0);
    let exp = |x: &[f64], _seed: u64| -> Result<f64, String> {
        calls.fetch_add(1, Ordering::Relaxed);
        Ok(angle(x))
    };
    let opts = ChainOptions::default();
    let mut store = RunStore::open(&path).unwrap();
    let r = run_chain(&factors(), &targets(), &exp, &mut store, &opts, &|_, _, _| {}).unwrap();
    assert_eq!(r.significant, ["static_friction", "rolling_friction", "surface_energy"]);
    for t in &r.targets {
        assert!(
            t.relative_error_pct < 0.5,
            "{}: {} %",
            t.target.name,
            t.relative_error_pct
        );
        // Restitution stays at its narrowed centre, inside the wide range.
        let e = t.parameters[0].1;
        assert!((0.1..=0.7).contains(&e));
    }
    let n = calls.load(Ordering::Relaxed);
    assert_eq!(
        n,
        r.ccd.response.len() + r.screening.response.len() + r.bbd.response.len() + 6
    );

    // Resume from the file: nothing is run again, the answer is the same.
    let mut again = RunStore::open(&path).unwrap();
    assert_eq!(again.runs().len(), n);
    let r2 = run_chain(&factors(), &targets(), &exp, &mut again, &opts, &|_, _, _| {}).unwrap();
    assert_eq!(calls.load(Ordering::Relaxed), n);
    assert_eq!(r2.ccd.resumed, r2.ccd.response.len());
    assert_eq!(r2.targets[3].parameters, r.targets[3].parameters);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_failed_run_names_stage_run_and_inputs() {
    let exp = |x: &[f64], _seed: u64| -> Result<f64, String> {
        if x[1] > 0.75 {
            Err("heap did not form".into())
        } else {
            Ok(angle(x))
        }
    };
    let mut store = RunStore::in_memory();
    let e = run_chain(
        &factors(),
        &targets(),
        &exp,
        &mut store,
        &ChainOptions::default(),
        &|_, _, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.starts_with("ccd run ") && e.contains("heap did not form"), "{e}");
}
