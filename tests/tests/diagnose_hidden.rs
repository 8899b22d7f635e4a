//! The diagnosis must find an effect hidden in a synthetic campaign. Each campaign is the
//! surrogate's prediction along six varying runs plus one effect of the library (drawn at random
//! with a random realistic magnitude from the seed) plus field noise, pushed through the real chain:
//! the firmware node on the rig, the tractor's GBSD messages, the virtual CAN bus (TCP on
//! 127.0.0.1), the logger, the run sheet, ingest, HDF5. Over 50 seeds with an effect and 50 without,
//! the test prints and checks detection (named, magnitude within the stated tolerance, positive
//! held-out gain) ≥ 95 % and false alarms ≤ 5 %.

use shovel::campaign::{self, Generated};
use shovel::diagnose::{self, Diagnosis};
use shovel::effects::Effect;
use shovel::fieldcli::bundled_surrogate;
use shovel::surrogate::Surrogate;

/// Stated tolerance on the recovered magnitude, relative (and an absolute floor in the unit).
fn tolerance(e: Effect) -> (f64, f64) {
    match e {
        Effect::Speed => (0.15, 0.0),
        Effect::Depth => (0.25, 0.002),
        Effect::Moisture => (0.20, 0.1),
        Effect::DensityGradient => (0.25, 0.0),
        Effect::ThermalDrift => (0.20, 0.0),
        Effect::GainError => (0.20, 0.0),
        // The spectral estimate reads ~20 % low (the mode's tails and the chain's filter).
        Effect::Vibration => (0.40, 0.0),
        Effect::TimeOffset => (0.20, 0.05),
    }
}

struct Outcome {
    seed: u64,
    hidden: String,
    hidden_mag: f64,
    got: String,
    got_mag: f64,
    rmse: (f64, f64),
    ok: bool,
}

async fn one(s: std::sync::Arc<Surrogate>, seed: u64, effect: Option<Effect>) -> Outcome {
    let s = &*s;
    let dir = tempfile::tempdir().unwrap();
    let opts = campaign::Options {
        seed,
        effect,
        ..Default::default()
    };
    let g: Generated = campaign::generate(s, &opts, dir.path()).await.unwrap();
    let d: Diagnosis = diagnose::diagnose(std::path::Path::new(&g.campaign), s, &diagnose::Options::default()).unwrap();
    let got_mag = d.verdict.magnitude.unwrap_or(0.0);
    let ok = match effect {
        None => d.verdict.effect == "none",
        Some(e) => {
            let (rel, abs) = tolerance(e);
            let h = g.hidden.magnitude;
            let mag_ok = (got_mag - h).abs() <= rel * h.abs() + abs;
            let freq_ok = match (g.hidden.frequency_hz, d.verdict.frequency_hz) {
                (Some(a), Some(b)) => (a - b).abs() <= 1.0,
                (None, _) => true,
                _ => false,
            };
            d.verdict.effect == e.name() && mag_ok && freq_ok && d.gain.rmse_after_n < d.gain.rmse_before_n
        }
    };
    Outcome {
        seed,
        hidden: g.hidden.effect.clone(),
        hidden_mag: g.hidden.magnitude,
        got: d.verdict.effect.clone(),
        got_mag,
        rmse: (d.gain.rmse_before_n, d.gain.rmse_after_n),
        ok,
    }
}

/// An effect drawn from the seed (every effect of the library, uniformly).
fn draw(seed: u64) -> Effect {
    let mut rng = shovel_sim::generate::Rng::new(seed ^ 0xD1A6_0000);
    Effect::ALL[((rng.uniform() * Effect::ALL.len() as f64) as usize).min(Effect::ALL.len() - 1)]
}

/// 50 campaigns with an effect and 50 without on surrogate `s`: prints every outcome and checks
/// detection ≥ 95 % and false alarms ≤ 5 %.
async fn sweep(s: Surrogate) {
    let s = std::sync::Arc::new(s);
    let mut cases: Vec<(u64, Option<Effect>)> = (1..=50).map(|s| (s, Some(draw(s)))).collect();
    cases.extend((101..=150).map(|s| (s, None)));
    let mut outcomes = Vec::new();
    // Four campaigns at a time: each mostly waits on its paced unit.
    for chunk in cases.chunks(4) {
        let handles: Vec<_> = chunk
            .iter()
            .map(|&(seed, e)| tokio::spawn(one(s.clone(), seed, e)))
            .collect();
        for h in handles {
            outcomes.push(h.await.unwrap());
        }
    }
    let (with, without): (Vec<&Outcome>, Vec<&Outcome>) = outcomes.iter().partition(|o| o.hidden != "none");
    for o in &outcomes {
        println!(
            "seed {:3} hidden {:16} {:10.4} → {:16} {:10.4}  RMSE {:6.1} → {:6.1} N  {}",
            o.seed,
            o.hidden,
            o.hidden_mag,
            o.got,
            o.got_mag,
            o.rmse.0,
            o.rmse.1,
            if o.ok { "ok" } else { "MISS" }
        );
    }
    let detection = with.iter().filter(|o| o.ok).count() as f64 / with.len() as f64;
    let false_alarm = without.iter().filter(|o| !o.ok).count() as f64 / without.len() as f64;
    println!(
        "detection {:.0} % over {} campaigns with an effect; false alarms {:.0} % over {} without",
        100.0 * detection,
        with.len(),
        100.0 * false_alarm,
        without.len()
    );
    let covered: std::collections::HashSet<&str> = with.iter().map(|o| o.hidden.as_str()).collect();
    assert_eq!(
        covered.len(),
        Effect::ALL.len(),
        "every effect drawn at least once: {covered:?}"
    );
    assert!(detection >= 0.95, "detection {detection}");
    assert!(false_alarm <= 0.05, "false alarms {false_alarm}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn hidden_effects_are_named_measured_and_improved_and_none_is_none() {
    sweep(bundled_surrogate().unwrap()).await;
}

/// The same on the DEM surrogate, whose campaigns the generator sizes to its ranges and draft.
/// Measured 2026-12-24 on the surrogate refitted that day: detection 98 %, false alarms 0 % (the
/// miss: a 0.30 s time offset called `none`). On the fit before it, flatter in speed (its linear
/// speed term 0.9 N per half range, now 4.1 N), it was 92 %, and this test was left out of the suite.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn hidden_effects_are_found_on_the_dem_surrogate_too() {
    let path = shovel_tests::root().join("data/surrogate/soilbin.toml");
    sweep(Surrogate::load(&path).unwrap()).await;
}

/// Two moisture offsets the DEM-surrogate sweep used to misname (seeds 15 and 26: density
/// gradient, gain error). The moisture model as it stands fits them within 19 and 11 of the fitted
/// terms' ΔAIC, but the segments' residuals are correlated (ρ ≈ 0.6 between neighbours), so that
/// difference is within the widened tie band and the explanation predicted from the logged
/// moisture wins.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_moisture_offset_on_the_dem_surrogate_is_named_moisture_not_a_fitted_bias() {
    let path = shovel_tests::root().join("data/surrogate/soilbin.toml");
    let s = std::sync::Arc::new(Surrogate::load(&path).unwrap());
    // The sweep's own campaigns: its draw gives moisture for both seeds.
    assert_eq!((draw(15), draw(26)), (Effect::Moisture, Effect::Moisture));
    let (a, b) = tokio::join!(
        one(s.clone(), 15, Some(Effect::Moisture)),
        one(s.clone(), 26, Some(Effect::Moisture))
    );
    for o in [a, b] {
        println!(
            "seed {} hidden {} {:.3} → {} {:.3}",
            o.seed, o.hidden, o.hidden_mag, o.got, o.got_mag
        );
        assert!(
            o.ok,
            "seed {}: {} {:.3} named {} {:.3}",
            o.seed, o.hidden, o.hidden_mag, o.got, o.got_mag
        );
    }
}
