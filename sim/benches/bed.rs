//! Particle-steps per second on the LIGGGHTS comparison bed (see `sim/benches/liggghts/compare.py`,
//! which runs this and LIGGGHTS on the same bed and prints the ratios).
//!
//! ```text
//! cargo bench -p shovel-sim --bench bed -- --counts 25,20,40 (--dump settled.dump | --settle 30000 [--frictionless])
//!     [--cohesion sjkr|jkr|none] [--warm 500] [--steps 5000] [--threads 1,2] [--rounds 1] [--label A] [--skin 0.0008]
//!     [--bonds SCALE] [--ceiling]
//! ```
//! `--bonds SCALE` bonds the bed at its first step (Sn = St = 1e8 N/m³, unbreakable, contact radius
//! SCALE·R: 1.4 bonds a lattice's face neighbours) with the spheres added in a seeded random order,
//! so their ids, like a fill's, have no relation to where they are: the bond step's workload.
//! With `--rounds K` every thread count's simulation is built first and the timed steps run in K
//! rounds, each giving every thread count steps/K of them in turn: a busy neighbour on a shared host
//! then slows all thread counts alike instead of whichever ran during it, so their speed-up is
//! measured paired (the steps, and so the final state, are the same as in one go).
//!
//! `--stepwise` adds, for every thread count, a copy stepped by single `step()` calls instead of
//! `run(n)` in the same rounds (`run` ends each step in one pass with the next one's start; the
//! copy's line says `stepwise=1`, and its state must be the same).
//!
//! `--ceiling` adds, to every round, two one-thread copies of the bed stepped at once on two threads
//! of their own, sharing nothing: the host's own two-core ceiling for this workload (the rate two
//! of our one-thread runs get side by side, where no code of ours can lose anything to the other
//! thread), measured in the same rounds as the speed-up it bounds. It prints
//! `ceiling label=… cohesion=… particles=… particle_steps_per_s=… best_round_particle_steps_per_s=…`
//! (both copies' particle-steps; the copies end in the one-thread run's state, so `state=` agrees).
//!
//! One line per thread count: `ours label=… cohesion=… threads=… particles=… steps=… wall_s=…
//! particle_steps_per_s=… best_round_particle_steps_per_s=… contacts_per_particle=…
//! list_per_particle=… bytes_per_particle=…` (the best round's rate is the fastest of the K
//! rounds: on a host that takes time from its guests' cores, it is the rate when it took none);
//! `round_rates=…` lists every round's rate, so that rates of the same round can be divided.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use shovel_sim::bond::{BondContactRadius, BondParams};
use shovel_sim::generate::Rng;
use shovel_sim::lattice_bed::{read_dump_positions, BedCohesion, LatticeBed};
use shovel_sim::{Simulation, Vec3};

struct Args {
    counts: [usize; 3],
    dump: Option<PathBuf>,
    settle: u64,
    frictionless: bool,
    cohesion: String,
    warm: u64,
    steps: u64,
    threads: Vec<usize>,
    /// Rounds the timed steps are shared out in, across the thread counts.
    rounds: u64,
    label: String,
    /// Verlet skin (m); `None` keeps the anchor's 0.8 mm.
    skin: Option<f64>,
    /// Bond contact-radius scale, if the bed is bonded.
    bonds: Option<f64>,
    /// Also time two independent one-thread copies side by side (the host's ceiling).
    ceiling: bool,
    /// Also time a copy of each thread count stepped one `step()` at a time.
    stepwise: bool,
}

fn parse() -> Result<Args, String> {
    let mut a = Args {
        counts: [25, 20, 40],
        dump: None,
        settle: 0,
        frictionless: false,
        cohesion: "sjkr".into(),
        warm: 500,
        steps: 5000,
        threads: vec![1, 2],
        rounds: 1,
        label: "bed".into(),
        skin: None,
        bonds: None,
        ceiling: false,
        stepwise: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut val = || it.next().ok_or(format!("{k} needs a value"));
        let num = |s: String| {
            s.parse::<u64>()
                .map_err(|_| format!("{k}: {s:?} is not a whole number"))
        };
        match k.as_str() {
            "--bench" => {}
            "--counts" => {
                let v: Vec<usize> = val()?
                    .split(',')
                    .map(|x| x.parse().map_err(|_| format!("--counts: {x:?}")))
                    .collect::<Result<_, _>>()?;
                a.counts = v.try_into().map_err(|_| "--counts needs nx,ny,nz".to_string())?;
            }
            "--dump" => a.dump = Some(val()?.into()),
            "--settle" => a.settle = num(val()?)?,
            "--frictionless" => a.frictionless = true,
            "--ceiling" => a.ceiling = true,
            "--stepwise" => a.stepwise = true,
            "--cohesion" => a.cohesion = val()?,
            "--warm" => a.warm = num(val()?)?,
            "--steps" => a.steps = num(val()?)?,
            "--label" => a.label = val()?,
            "--rounds" => a.rounds = num(val()?)?.max(1),
            "--skin" => {
                let v = val()?;
                let skin: f64 = v.parse().map_err(|_| format!("--skin: {v:?} is not a number"))?;
                a.skin = Some(skin);
            }
            "--bonds" => {
                let v = val()?;
                a.bonds = Some(v.parse().map_err(|_| format!("--bonds: {v:?} is not a number"))?);
            }
            "--threads" => {
                a.threads = val()?
                    .split(',')
                    .map(|x| x.parse().map_err(|_| format!("--threads: {x:?}")))
                    .collect::<Result<_, _>>()?
            }
            _ => return Err(format!("unknown argument {k}")),
        }
    }
    Ok(a)
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bed bench: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    let a = parse()?;
    let mut bed = LatticeBed::anchor(a.counts);
    if let Some(s) = a.skin {
        bed.skin = s;
    }
    bed.cohesion = match a.cohesion.as_str() {
        "sjkr" => BedCohesion::Sjkr(1e5),
        // A soil-like surface energy; the cut-off gap widens the neighbour reach as JKR needs.
        "jkr" => BedCohesion::Jkr(1.0),
        "none" => BedCohesion::None,
        c => return Err(format!("--cohesion: {c:?} (sjkr, jkr or none)")),
    };
    let mut start: Vec<Vec3> = match &a.dump {
        Some(p) => read_dump_positions(p)?,
        None => {
            // Settle the lattice ourselves (frictionless for the dense bed), as the anchor did.
            let mut s = bed.clone();
            if a.frictionless {
                s.friction = 0.0;
                s.rolling_friction = 0.0;
            }
            let mut sim = s.build().map_err(|e| e.to_string())?;
            let t = Instant::now();
            sim.run(a.settle).map_err(|e| e.to_string())?;
            eprintln!(
                "settled {} particles for {} steps in {:.1} s, KE {:.3e} J",
                sim.particles().len(),
                a.settle,
                t.elapsed().as_secs_f64(),
                sim.kinetic_energy()
            );
            sim.particles().positions().to_vec()
        }
    };
    if a.bonds.is_some() {
        // Ids in a seeded random order (Fisher–Yates), as a fill hands them out.
        let mut rng = Rng::new(7);
        for k in (1..start.len()).rev() {
            let j = ((rng.uniform() * (k + 1) as f64) as usize).min(k);
            start.swap(k, j);
        }
    }
    let build = |threads: usize| -> Result<Simulation, String> {
        let mut b = bed.clone();
        b.threads = threads;
        let mut sim = b
            .build_from_with(&start, |t, _| match a.bonds {
                Some(scale) => t.set_bond(
                    0,
                    0,
                    BondParams::new(1e8, 1e8, 1e12, 1e12).with_contact_radius(BondContactRadius::Scale(scale)),
                ),
                None => Ok(()),
            })
            .map_err(|e| e.to_string())?;
        sim.run(a.warm).map_err(|e| e.to_string())?;
        Ok(sim)
    };
    // (threads, stepwise, simulation, wall time, each round's rate)
    let mut sims = Vec::new();
    for &threads in &a.threads {
        sims.push((threads, false, build(threads)?, 0.0, Vec::new()));
        if a.stepwise {
            sims.push((threads, true, build(threads)?, 0.0, Vec::new()));
        }
    }
    let mut copies = if a.ceiling { Some([build(1)?, build(1)?]) } else { None };
    let (mut ceiling_wall, mut ceiling_rounds) = (0.0, Vec::new());
    for round in 0..a.rounds {
        // Round r runs steps (r+1)·S/K − r·S/K, so the rounds add up to S.
        let n = (round + 1) * a.steps / a.rounds - round * a.steps / a.rounds;
        for (_, stepwise, sim, wall, rates) in &mut sims {
            let t = Instant::now();
            if *stepwise {
                for _ in 0..n {
                    sim.step().map_err(|e| e.to_string())?;
                }
            } else {
                sim.run(n).map_err(|e| e.to_string())?;
            }
            let dt = t.elapsed().as_secs_f64();
            *wall += dt;
            rates.push((sim.particles().len() as u64 * n) as f64 / dt);
        }
        if let Some(pair) = &mut copies {
            let t = Instant::now();
            let results: Vec<Result<(), String>> = std::thread::scope(|s| {
                let handles: Vec<_> = pair
                    .iter_mut()
                    .map(|sim| s.spawn(move || sim.run(n).map_err(|e| e.to_string())))
                    .collect();
                handles
                    .into_iter()
                    .map(|h| h.join().unwrap_or_else(|_| Err("a ceiling copy panicked".into())))
                    .collect()
            });
            results.into_iter().collect::<Result<Vec<()>, String>>()?;
            let dt = t.elapsed().as_secs_f64();
            ceiling_wall += dt;
            ceiling_rounds.push((2 * pair[0].particles().len() as u64 * n) as f64 / dt);
        }
    }
    if let Some(pair) = &copies {
        let n = pair[0].particles().len();
        println!(
            "ceiling label={} cohesion={} particles={n} steps={} rounds={} wall_s={ceiling_wall:.3} \
             particle_steps_per_s={:.4e} best_round_particle_steps_per_s={:.4e} round_rates={} state={:016x}",
            a.label,
            a.cohesion,
            a.steps,
            a.rounds,
            2.0 * n as f64 * a.steps as f64 / ceiling_wall,
            fastest(&ceiling_rounds),
            joined(&ceiling_rounds),
            state_hash(&pair[1]),
        );
    }
    for (threads, stepwise, sim, wall, rates) in &sims {
        let n = sim.particles().len();
        let state = state_hash(sim);
        let stepwise = if *stepwise { " stepwise=1" } else { "" };
        println!(
            "ours label={} cohesion={} threads={threads}{stepwise} particles={n} steps={} rounds={} wall_s={wall:.3} \
             particle_steps_per_s={:.4e} best_round_particle_steps_per_s={:.4e} bonds_per_particle={:.3} contacts_per_particle={:.3} list_per_particle={:.3} bytes_per_particle={:.0} round_rates={} state={state:016x}",
            a.label,
            a.cohesion,
            a.steps,
            a.rounds,
            n as f64 * a.steps as f64 / wall,
            fastest(rates),
            sim.bonds_intact() as f64 / n as f64,
            2.0 * sim.particle_contact_count() as f64 / n as f64,
            sim.neighbour_list_len() as f64 / n as f64,
            sim.memory_bytes() as f64 / n as f64,
            joined(rates),
        );
    }
    Ok(())
}

/// The fastest round's rate: the rate when the host took nothing from the run's cores.
fn fastest(rates: &[f64]) -> f64 {
    rates.iter().copied().fold(0.0, f64::max)
}

/// Each round's rate, comma-separated (the rounds pair a thread count's rate with the others' taken
/// seconds apart, which `compare.py` divides round by round).
fn joined(rates: &[f64]) -> String {
    rates.iter().map(|r| format!("{r:.4e}")).collect::<Vec<_>>().join(",")
}

/// FNV-1a over the state's bits: two runs that must agree bit for bit print the same.
fn state_hash(sim: &Simulation) -> u64 {
    let p = sim.particles();
    let mut state = 0xcbf2_9ce4_8422_2325_u64;
    for v in [p.positions(), p.velocities(), p.angular_velocities()] {
        for x in v.iter().flat_map(|v| [v.x, v.y, v.z]) {
            state = (state ^ x.to_bits()).wrapping_mul(0x100_0000_01b3);
        }
    }
    state
}
