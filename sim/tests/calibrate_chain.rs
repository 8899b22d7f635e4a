//! The calibration chain on an experiment with a known answer: a closed-form "angle of repose" in
//! which restitution has no effect. The chain must screen restitution out, carry the three real
//! factors to the Box–Behnken stage, hit every target within 0.5 % on verification, and resume
//! an interrupted calibration from its HDF5 store without repeating a run. A second experiment
//! has curvature no quadratic surface fits plus packing noise: the replicated verification must
//! see the miss and the bias-corrected rounds must bring every target within the tolerance.

use std::sync::atomic::{AtomicUsize, Ordering};

use shovel_sim::calibrate::store::RunStore;
use shovel_sim::calibrate::workflow::{run_chain, ChainOptions, ChainResult, Experiment, Target};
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
        r.ccd.response.len() + r.screening.response.len() + r.bbd.response.len() + 6 * opts.verify_replicates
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

/// The error of a chain that must fail, as text.
fn chain_error(targets: &[Target], exp: &dyn Experiment, opts: &ChainOptions) -> String {
    let mut store = RunStore::in_memory();
    run_chain(&factors(), targets, exp, &mut store, opts, &|_, _, _| {})
        .unwrap_err()
        .to_string()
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
    let e = chain_error(&targets(), &exp, &ChainOptions::default());
    assert!(e.starts_with("ccd run ") && e.contains("heap did not form"), "{e}");
}

/// A standard normal deviate from a seed (Box–Muller on two splitmix64 draws).
fn normal(seed: u64) -> f64 {
    let mix = |mut z: u64| {
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let (u, v) = (mix(seed).max(1e-300), mix(seed ^ 0x9e37_79b9_7f4a_7c15));
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// A ripple in the frictions that no quadratic follows over the narrowed ranges: the Box–Behnken
/// surface misses it by a few per cent. Noise SD 0.3° per run, from the run's seed.
fn curved(x: &[f64], seed: u64) -> Result<f64, String> {
    let (mu, mur, g) = (x[1], x[2], x[3]);
    let ripple = 1.5 * (25.0 * mu + 12.0 * mur).sin();
    Ok(12.0 + 30.0 * mu + 30.0 * mur + 0.8 * g + ripple + 0.3 * normal(seed))
}

#[test]
fn replicated_verification_sees_a_surface_bias_and_re_aims_until_within_tolerance() {
    let opts = ChainOptions::default();
    let mut store = RunStore::in_memory();
    let r = run_chain(&factors(), &targets(), &curved, &mut store, &opts, &|_, _, _| {}).unwrap();
    let mut refined = 0;
    for t in &r.targets {
        let first = &t.rounds[0];
        assert_eq!(first.aim, t.target.value, "round 0 aims at the target");
        assert_eq!(first.responses.len(), opts.verify_replicates);
        // Fresh packings: the replicates differ.
        assert!(
            first.responses.windows(2).all(|w| w[0] != w[1]),
            "{:?}",
            first.responses
        );
        let sd = first.sd.unwrap();
        assert!(sd > 0.05 && sd < 1.0, "replicate SD {sd}");
        if let [r0, r1, ..] = &t.rounds[..] {
            // The first re-aim moves the aim by the first round's miss.
            let want = r0.aim + (t.target.value - r0.mean);
            assert!((r1.aim - want).abs() < 1e-9, "aim {} want {want}", r1.aim);
        }
        for w in t.rounds.windows(2) {
            assert!(
                w[0].relative_error_pct > opts.tolerance_pct,
                "refined a target already within tolerance"
            );
        }
        if t.rounds.len() > 1 {
            refined += 1;
        }
        assert_eq!(t.verified, t.rounds.last().unwrap().mean);
        assert!(
            t.relative_error_pct <= opts.tolerance_pct,
            "{}: {:?}",
            t.target.name,
            t.rounds
        );
    }
    assert!(
        refined >= 1,
        "no target needed a second round: the test does not test refinement"
    );

    // One replicate and no refinement: the same chain verifies once, as runs 0..6 of `verify`,
    // which a replicated verification then recalls as its first replicates.
    let single = ChainOptions {
        verify_replicates: 1,
        refine_rounds: 0,
        ..ChainOptions::default()
    };
    let mut store = RunStore::in_memory();
    let one = run_chain(&factors(), &targets(), &curved, &mut store, &single, &|_, _, _| {}).unwrap();
    assert!(one
        .targets
        .iter()
        .all(|t| t.rounds.len() == 1 && t.verified_ci95.is_none()));
    let again = run_chain(&factors(), &targets(), &curved, &mut store, &opts, &|_, _, _| {}).unwrap();
    for (a, b) in one.targets.iter().zip(&again.targets) {
        assert_eq!(a.rounds[0].responses[0], b.rounds[0].responses[0]);
    }
}

#[test]
fn verification_in_batches_stops_each_target_once_its_replicates_settle_it() {
    let full = ChainOptions {
        verify_replicates: 24,
        ..ChainOptions::default()
    };
    let batched = ChainOptions {
        verify_batch: 6,
        ..full.clone()
    };
    let mut store = RunStore::in_memory();
    let all = run_chain(&factors(), &targets(), &curved, &mut store, &full, &|_, _, _| {}).unwrap();
    let mut store = RunStore::in_memory();
    let b = run_chain(&factors(), &targets(), &curved, &mut store, &batched, &|_, _, _| {}).unwrap();
    let runs = |r: &ChainResult| -> usize {
        r.targets
            .iter()
            .flat_map(|t| &t.rounds)
            .map(|x| x.responses.len())
            .sum()
    };
    let mut early = 0;
    for (t, ta) in b.targets.iter().zip(&all.targets) {
        // The same run numbers and seeds: round 0's replicates are the full count's first ones.
        let (r0, a0) = (&t.rounds[0].responses, &ta.rounds[0].responses);
        assert_eq!(r0[..], a0[..r0.len()], "{}", t.target.name);
        for (k, round) in t.rounds.iter().enumerate() {
            let n = round.responses.len();
            assert!(n % 6 == 0 && n <= 24, "{}: {n} replicates", t.target.name);
            if n < 24 {
                early += 1;
                // Stopped early: its plain 95 % interval (narrower than the adjusted one) is inside
                // the band, or the mean misses the band and the interval excludes the target.
                let (miss, h) = ((round.mean - t.target.value).abs(), round.ci95.unwrap());
                let band = 0.01 * batched.tolerance_pct * t.target.value;
                assert!(
                    miss + h <= band || (miss > band && miss > h),
                    "{}: {round:?}",
                    t.target.name
                );
                if miss > band {
                    assert!(k + 1 < t.rounds.len(), "{}: a settled miss is re-aimed", t.target.name);
                }
            }
        }
        assert!(
            t.relative_error_pct <= batched.tolerance_pct,
            "{}: {:?}",
            t.target.name,
            t.rounds
        );
    }
    assert!(early >= 1, "no round stopped early: the test does not test the looks");
    println!(
        "verification runs: {} in batches of 6, {} all at once",
        runs(&b),
        runs(&all)
    );
    assert!(runs(&b) < runs(&all));
}

#[test]
fn verification_settings_are_checked() {
    let exp = |x: &[f64], _seed: u64| -> Result<f64, String> { Ok(angle(x)) };
    let mut zero = targets();
    zero[2].value = 0.0;
    let e = chain_error(&zero, &exp, &ChainOptions::default());
    assert!(e.starts_with("target 8 %"), "{e}");
    for (opts, field) in [
        (
            ChainOptions {
                verify_replicates: 0,
                ..ChainOptions::default()
            },
            "chain.verify_replicates",
        ),
        (
            ChainOptions {
                tolerance_pct: f64::NAN,
                ..ChainOptions::default()
            },
            "chain.tolerance_pct",
        ),
        (
            ChainOptions {
                tolerance_pct: f64::INFINITY,
                ..ChainOptions::default()
            },
            "chain.tolerance_pct",
        ),
        (
            ChainOptions {
                slope_prior_sd: -0.1,
                ..ChainOptions::default()
            },
            "chain.slope_prior_sd",
        ),
    ] {
        let e = chain_error(&targets(), &exp, &opts);
        assert!(e.starts_with(field), "{e}");
    }
}

#[test]
fn a_miss_inside_the_replicates_scatter_is_not_chased() {
    // The closed-form angle with 4° of packing noise per run: three replicates cannot resolve 2 %.
    let noisy = |x: &[f64], seed: u64| -> Result<f64, String> { Ok(angle(x) + 4.0 * normal(seed)) };
    let opts = ChainOptions::default();
    let mut store = RunStore::in_memory();
    let r = run_chain(&factors(), &targets(), &noisy, &mut store, &opts, &|_, _, _| {}).unwrap();
    let mut unresolved = 0;
    for t in &r.targets {
        let last = t.rounds.last().unwrap();
        let (h, sd) = (last.ci95.unwrap(), last.sd.unwrap());
        let miss = (last.mean - t.target.value).abs();
        if last.relative_error_pct > opts.tolerance_pct && miss <= h {
            unresolved += 1;
            let note = t.note.as_deref().unwrap_or_default();
            assert!(
                note.contains("confidence interval") && note.contains("replicates"),
                "{note}"
            );
            // The replicates named give a 95 % half-width within 2 % of the target, one fewer do not
            // (Student t at 0.975 from its large-df expansion, independent of the crate's quantile).
            let need: f64 = note
                .split("needs ")
                .nth(1)
                .and_then(|r| r.split(' ').next())
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("no count in {note}"));
            let t975 = |df: f64| {
                let z = 1.959_963_984_540_054_f64;
                z + (z.powi(3) + z) / (4.0 * df)
                    + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * df * df)
                    + (3.0 * z.powi(7) + 19.0 * z.powi(5) + 17.0 * z.powi(3) - 15.0 * z) / (384.0 * df.powi(3))
            };
            let half = |n: f64| t975(n - 1.0) * sd / n.sqrt();
            let tol = 0.02 * t.target.value;
            assert!(
                half(need) <= tol * 1.001 && half(need - 1.0) > tol * 0.999,
                "{note}: n = {need}"
            );
        }
        for w in t.rounds.windows(2) {
            // Only a miss outside the interval is re-aimed.
            assert!((w[0].mean - t.target.value).abs() > w[0].ci95.unwrap());
        }
    }
    assert!(
        unresolved >= 1,
        "no target was left unresolved: the noise does not test the rule"
    );
}

#[test]
fn a_fractional_ccd_core_halves_the_first_stage_and_still_hits_the_targets() {
    // A fifth factor without effect; a resolution-V half fraction (E = ABCD) keeps the quadratic
    // model estimable.
    let mut five = factors();
    five.push(Factor::new("moisture_film", 0.0, 1.0).unwrap());
    let exp = |x: &[f64], _seed: u64| -> Result<f64, String> { Ok(angle(x)) };
    let opts = ChainOptions {
        ccd_generators: vec!["E = ABCD".into()],
        ..ChainOptions::default()
    };
    let mut store = RunStore::in_memory();
    let r = run_chain(&five, &targets(), &exp, &mut store, &opts, &|_, _, _| {}).unwrap();
    // 2^(5-1) factorial + 2·5 axial + 1 + 1 centre points.
    assert_eq!(r.ccd.response.len(), 16 + 10 + 2);
    assert!(r.targets.iter().all(|t| t.relative_error_pct < 0.5));
    assert!(!r.significant.contains(&"moisture_film".to_string()));
    // Resolution IV (four factors, D = ABC) aliases two-factor interactions: the quadratic CCD
    // model cannot be fitted, and the chain says which terms.
    let res4 = ChainOptions {
        ccd_generators: vec!["D = ABC".into()],
        ..ChainOptions::default()
    };
    let mut store = RunStore::in_memory();
    let e = run_chain(&factors(), &targets(), &exp, &mut store, &res4, &|_, _, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("alias"), "{e}");
}

#[test]
fn the_result_is_the_closest_round_not_the_last() {
    // One noisy run per round and a tolerance no round meets: every round re-aims (one run has no
    // confidence interval to hold it back), chasing noise, so a later round can be further off
    // than an earlier one. The result must be the closest round, whichever it was.
    let opts = ChainOptions {
        verify_replicates: 1,
        tolerance_pct: 1e-6,
        refine_rounds: 3,
        ..ChainOptions::default()
    };
    let mut store = RunStore::in_memory();
    let r = run_chain(&factors(), &targets(), &curved, &mut store, &opts, &|_, _, _| {}).unwrap();
    let mut earlier = 0;
    for t in &r.targets {
        assert!(
            t.rounds.len() > 1,
            "{}: a miss of {} % was not re-aimed",
            t.target.name,
            t.relative_error_pct
        );
        let (k, best) = t
            .rounds
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.relative_error_pct.total_cmp(&b.1.relative_error_pct))
            .unwrap();
        assert_eq!(t.relative_error_pct, best.relative_error_pct);
        assert_eq!(t.verified, best.mean);
        assert_eq!(t.parameters, best.parameters);
        if k + 1 < t.rounds.len() {
            earlier += 1;
            let note = t.note.as_deref().unwrap_or("");
            assert!(note.contains(&format!("round {k} was the closest")), "{note}");
        }
    }
    println!(
        "targets whose closest round came before the last: {earlier} of {}",
        r.targets.len()
    );
    assert!(
        earlier >= 1,
        "every last round was the closest: the test does not test the choice"
    );
}

#[test]
fn a_target_outside_the_ranges_is_named_unreachable_and_not_re_aimed() {
    // The closed-form angle cannot go below 25.58° inside the plan's ranges (μs = 0.2, μr = 0.05,
    // γ = 0): a 22° target is verified once at the surface's nearest point and reported as out of
    // reach, with the factors standing at their bounds, instead of re-aimed at the same point.
    let mut ts = targets();
    ts.push(Target {
        name: "24 %".into(),
        moisture_pct_wet: 24.0,
        value: 22.0,
    });
    let noisy = |x: &[f64], seed: u64| -> Result<f64, String> { Ok(angle(x) + 0.1 * normal(seed)) };
    let opts = ChainOptions::default();
    let mut store = RunStore::in_memory();
    let r = run_chain(&factors(), &ts, &noisy, &mut store, &opts, &|_, _, _| {}).unwrap();
    let out = r.targets.iter().find(|t| t.target.name == "24 %").unwrap();
    assert_eq!(out.rounds.len(), 1, "re-aimed an unreachable target: {:?}", out.rounds);
    let first = &out.rounds[0];
    assert!(first.predicted > 25.0 && first.mean > 25.0, "{first:?}");
    let note = out.note.as_deref().unwrap_or_default();
    assert!(
        note.contains("cannot reach") && note.contains("outside the narrowed ranges"),
        "{note}"
    );
    assert!(note.contains("static_friction at its narrowed low bound"), "{note}");
    // The reachable targets are not called unreachable.
    for t in r.targets.iter().filter(|t| t.target.name != "24 %") {
        let n = t.note.as_deref().unwrap_or_default();
        assert!(!n.contains("cannot reach"), "{}: {n}", t.target.name);
    }
}

#[test]
fn misses_that_each_hide_in_their_scatter_but_lean_one_way_are_re_aimed_together() {
    // The design's runs see the closed-form angle; fresh packings (the verification runs) come out
    // 6 % higher, with 3 % scatter. Three replicates give each target a ±7 % interval, so every
    // miss alone is "scatter"; six of them at +6 % together are a bias the chain must correct.
    let mut store = RunStore::in_memory();
    let plain = |x: &[f64], _seed: u64| -> Result<f64, String> { Ok(angle(x)) };
    let opts = ChainOptions::default();
    let r = run_chain(&factors(), &targets(), &plain, &mut store, &opts, &|_, _, _| {}).unwrap();
    let design_runs = r.ccd.response.len() + r.screening.response.len() + r.bbd.response.len();
    let calls = AtomicUsize::new(0);
    let biased = |x: &[f64], seed: u64| -> Result<f64, String> {
        let fresh = calls.fetch_add(1, Ordering::SeqCst) >= design_runs;
        let k = if fresh { 1.06 * (1.0 + 0.03 * normal(seed)) } else { 1.0 };
        Ok(angle(x) * k)
    };
    let mut store = RunStore::in_memory();
    let r = run_chain(&factors(), &targets(), &biased, &mut store, &opts, &|_, _, _| {}).unwrap();
    let mut before = Vec::new();
    let mut hidden = 0;
    for t in &r.targets {
        let first = &t.rounds[0];
        before.push((first.mean - t.target.value) / t.target.value);
        if (first.mean - t.target.value).abs() <= first.ci95.unwrap() {
            hidden += 1;
        }
        assert!(t.rounds.len() > 1, "{}: not re-aimed: {:?}", t.target.name, t.note);
        // The second round aims at target / (1 + the common bias), below the target.
        assert!(t.rounds[1].aim < t.target.value, "{:?}", t.rounds[1]);
    }
    let mean_before = 100.0 * before.iter().sum::<f64>() / before.len() as f64;
    let mean_after = r.targets.iter().map(|t| t.relative_error_pct).sum::<f64>() / r.targets.len() as f64;
    println!("mean miss {mean_before:+.2} % before, mean |error| {mean_after:.2} % after");
    assert!(mean_before > 4.0, "{mean_before}");
    // The premise: most misses alone hide in their scatter (the per-target rule would keep them).
    assert!(hidden >= 4, "only {hidden} of 6 first misses inside their interval");
    assert!(mean_after < 2.0, "{mean_after}");
    for t in &r.targets {
        let note = t.note.as_deref().unwrap_or_default();
        assert!(
            note.contains("common bias") || t.rounds.len() > 2 || t.relative_error_pct <= 2.0,
            "{}: {note}",
            t.target.name
        );
    }
    // Without a refinement round left, nothing is re-aimed and no note claims it was.
    let calls = AtomicUsize::new(0);
    let biased = |x: &[f64], seed: u64| -> Result<f64, String> {
        let fresh = calls.fetch_add(1, Ordering::SeqCst) >= design_runs;
        let k = if fresh { 1.06 * (1.0 + 0.03 * normal(seed)) } else { 1.0 };
        Ok(angle(x) * k)
    };
    let once = ChainOptions {
        refine_rounds: 0,
        ..ChainOptions::default()
    };
    let mut store = RunStore::in_memory();
    let r = run_chain(&factors(), &targets(), &biased, &mut store, &once, &|_, _, _| {}).unwrap();
    for t in &r.targets {
        assert_eq!(t.rounds.len(), 1);
        assert!(
            !t.note.as_deref().unwrap_or_default().contains("re-aimed"),
            "{:?}",
            t.note
        );
    }
}

/// Verification runs of a chain, over every target and round.
fn verification_runs(r: &ChainResult) -> usize {
    r.targets
        .iter()
        .flat_map(|t| &t.rounds)
        .map(|x| x.responses.len())
        .sum()
}

/// The study's repose chain in miniature: the smooth `angle` (exactly what a quadratic fits) with a
/// heap's scatter (SD 3.3° per run, so the Box–Behnken surface's single runs leave it off by
/// about a degree) and the plan's verification (107 replicates in batches of 20, four re-aims),
/// over 40 noise seeds, with the Box–Behnken design run once and four times, and four times with
/// each target's verification sized to its band: every target ends within the tolerance or says
/// why not, the replicated design re-aims less, the sized verification takes fewer runs, and the
/// costs are printed (docs/calibration.md: what the 3-hour goal needs).
#[test]
fn the_repose_chain_in_miniature_on_a_replicated_design_and_a_sized_verification() {
    let chains = 40u64;
    let mut per_chain = Vec::new();
    for (k, to_band) in [(1, false), (4, false), (4, true)] {
        let opts = ChainOptions {
            bbd_replicates: k,
            verify_to_band: to_band,
            verify_replicates: 107,
            verify_batch: 20,
            refine_rounds: 4,
            ..ChainOptions::default()
        };
        let (mut bbd, mut runs, mut missed, mut reaims) = (0, 0, 0, 0);
        for rep in 0..chains {
            let exp = move |x: &[f64], seed: u64| -> Result<f64, String> {
                Ok(angle(x) + 3.3 * normal(seed ^ rep.wrapping_mul(0x9e37_79b9_7f4a_7c15)))
            };
            let mut store = RunStore::in_memory();
            let r = run_chain(&factors(), &targets(), &exp, &mut store, &opts, &|_, _, _| {}).unwrap();
            // Three or four factors carried on: 15 or 27 runs a pass.
            assert!(r.bbd.coded.len().is_multiple_of(k) && [15, 27].contains(&(r.bbd.coded.len() / k)));
            bbd += r.bbd.coded.len();
            runs += verification_runs(&r);
            for t in &r.targets {
                reaims += t.rounds.len() - 1;
                if t.relative_error_pct > opts.tolerance_pct {
                    missed += 1;
                    assert!(
                        t.note.is_some(),
                        "{}: missed by {:.2} % without a note",
                        t.target.name,
                        t.relative_error_pct
                    );
                }
            }
        }
        let c = chains as f64;
        eprintln!(
            "Box–Behnken run {k}×, verification sized to the band {to_band}: per chain {:.0} design + {:.0} verification runs, {:.2} re-aims, {:.2} of 6 \
             targets outside the tolerance (noted)",
            bbd as f64 / c,
            runs as f64 / c,
            reaims as f64 / c,
            missed as f64 / c
        );
        per_chain.push((reaims, missed, runs));
    }
    assert!(per_chain[0].0 > 0, "no re-aims: the scatter does not move the surface");
    assert!(
        per_chain[1].0 < per_chain[0].0 && per_chain[1].1 < per_chain[0].1,
        "the replicated design should re-aim and miss less: {per_chain:?}"
    );
    assert!(
        per_chain[2].2 < per_chain[1].2,
        "verification sized to the band should take fewer runs: {per_chain:?}"
    );
}

#[test]
fn an_edge_point_that_overshoots_the_target_is_re_aimed_back_inside() {
    // Fresh packings near the low end respond more weakly than the design's surface: they come
    // out 100° per unit of rolling friction above 0.05 higher (rolling friction 0.07: +2°), so the
    // first correction's aim for 27° falls below what the surface reaches (25.58° at the bounds)
    // and its edge point, where the bias vanishes, lands below the target. The next correction
    // points back inside and must be followed (the real sized chain's 20 % target), not
    // reported as "re-aiming further would return the same point".
    let ts = vec![Target {
        name: "edge".into(),
        moisture_pct_wet: 20.0,
        value: 27.0,
    }];
    let plain = |x: &[f64], _seed: u64| -> Result<f64, String> { Ok(angle(x)) };
    let opts = ChainOptions::default();
    let mut store = RunStore::in_memory();
    let r = run_chain(&factors(), &ts, &plain, &mut store, &opts, &|_, _, _| {}).unwrap();
    let design_runs = r.ccd.response.len() + r.screening.response.len() + r.bbd.response.len();
    let calls = AtomicUsize::new(0);
    let weak = |x: &[f64], seed: u64| -> Result<f64, String> {
        let fresh = calls.fetch_add(1, Ordering::SeqCst) >= design_runs;
        let b = if fresh {
            100.0 * (x[2] - 0.05) + 0.05 * normal(seed)
        } else {
            0.0
        };
        Ok(angle(x) + b)
    };
    let mut store = RunStore::in_memory();
    let r = run_chain(&factors(), &ts, &weak, &mut store, &opts, &|_, _, _| {}).unwrap();
    let t = &r.targets[0];
    for (k, x) in t.rounds.iter().enumerate() {
        println!(
            "round {k}: aim {:.3} predicted {:.3} mean {:.3} ({:.2} %), rolling friction {:.4}",
            x.aim, x.predicted, x.mean, x.relative_error_pct, x.parameters[2].1
        );
    }
    println!("note: {:?}", t.note);
    // The premise: some round stood at the edge (the surface could not reach its aim) and its
    // runs came out below the target.
    let edge = t
        .rounds
        .iter()
        .position(|x| (x.predicted - x.aim).abs() > 1e-3 && x.mean < t.target.value)
        .expect("no round at the edge below the target: the test does not test the case");
    assert!(
        edge + 1 < t.rounds.len(),
        "the edge round {edge} was not re-aimed: {:?}",
        t.note
    );
    assert!(t.rounds[edge + 1].aim > t.rounds[edge].aim, "{:?}", t.rounds[edge + 1]);
    assert!(
        t.relative_error_pct <= opts.tolerance_pct,
        "{} %: {:?}",
        t.relative_error_pct,
        t.note
    );
}

#[test]
fn a_pooled_look_stops_round_0_early_on_a_common_bias_and_costs_nothing_without_one() {
    // The sized plan (Box–Behnken ×4, verification sized to the band, cap 160, batches of 20,
    // four re-aims) on the heap's scatter, 30 noise seeds; fresh packings either as the design's
    // (no bias) or 5 % higher (the sized DEM chain's round 0 missed all six targets high by
    // 4–9 %). With the pooled look, the biased chains stop round 0 after a batch instead of
    // verifying six points already known to be off. Printed per chain (docs/calibration.md).
    let chains = 30u64;
    let mut cost = Vec::new();
    for bias in [0.0, 0.05] {
        for look in [false, true] {
            let opts = ChainOptions {
                bbd_replicates: 4,
                verify_to_band: true,
                verify_replicates: 160,
                verify_batch: 20,
                refine_rounds: 4,
                pooled_look: look,
                ..ChainOptions::default()
            };
            let (mut runs, mut round0, mut missed, mut stops) = (0, 0, 0, 0);
            for rep in 0..chains {
                let noise = move |seed: u64| 3.3 * normal(seed ^ rep.wrapping_mul(0x9e37_79b9_7f4a_7c15));
                let plain = |x: &[f64], seed: u64| -> Result<f64, String> { Ok(angle(x) + noise(seed)) };
                let mut store = RunStore::in_memory();
                let r = run_chain(&factors(), &targets(), &plain, &mut store, &opts, &|_, _, _| {}).unwrap();
                let design_runs = r.ccd.response.len() + r.screening.response.len() + r.bbd.response.len();
                let calls = AtomicUsize::new(0);
                let fresh = |x: &[f64], seed: u64| -> Result<f64, String> {
                    let k = if calls.fetch_add(1, Ordering::SeqCst) >= design_runs {
                        1.0 + bias
                    } else {
                        1.0
                    };
                    Ok(angle(x) * k + noise(seed))
                };
                let mut store = RunStore::in_memory();
                let r = run_chain(&factors(), &targets(), &fresh, &mut store, &opts, &|_, _, _| {}).unwrap();
                runs += verification_runs(&r);
                for t in &r.targets {
                    round0 += t.rounds[0].responses.len();
                    missed += usize::from(t.relative_error_pct > opts.tolerance_pct);
                    stops += usize::from(t.note.as_deref().unwrap_or_default().contains("round 0 stopped"));
                }
            }
            let c = chains as f64;
            eprintln!(
                "fresh packings {:+.0} %, pooled look {look}: per chain {:.0} verification runs ({:.0} in round 0), {:.2} of 6 \
                 targets outside the tolerance, {:.2} stopped by the look",
                100.0 * bias,
                runs as f64 / c,
                round0 as f64 / c,
                missed as f64 / c,
                stops as f64 / c
            );
            cost.push((runs, round0, missed));
        }
    }
    // The trade: a stop after 20 packings re-aims on a noisier miss than a full round's, so a
    // few more targets end outside the tolerance; at most a quarter of a target per chain more.
    let more_misses = (chains / 4) as usize;
    // No bias (the Box–Behnken surface's own scatter still leans one way in some chains): no
    // more runs.
    assert!((cost[1].0 as f64) <= 1.02 * cost[0].0 as f64, "{cost:?}");
    assert!(cost[1].2 <= cost[0].2 + more_misses, "{cost:?}");
    // A common bias: round 0 stops after a batch or two and the chain takes fewer runs.
    assert!((cost[3].1 as f64) < 0.7 * cost[2].1 as f64, "{cost:?}");
    assert!((cost[3].0 as f64) < 0.9 * cost[2].0 as f64, "{cost:?}");
    assert!(cost[3].2 <= cost[2].2 + more_misses, "{cost:?}");
}
