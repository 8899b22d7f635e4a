//! One static angle-of-repose run at the study's geometry ([`ReposeTest::study`]), timed.
//!
//! ```text
//! cargo bench -p shovel-sim --bench repose -- [--threads N] [--friction μs] [--rolling μr]
//!     [--surface-energy γ] [--shear-modulus G] [--rayleigh-fraction f] [--lift-speed v]
//!     [--seed S] [--toml]
//! ```
//! Prints `repose wall_s=… particles=… steps=… simulated_s=… dt=… angle_deg=… r2_min=…` and the
//! warnings; `--toml` prints the whole result (profiles included) as TOML instead. The soil–soil factors are set by the flags;
//! everything else is the study preset.

use std::process::ExitCode;

use shovel_sim::calibrate::repose::{run_repose, ReposeTest};

fn parse() -> Result<(ReposeTest, bool), String> {
    let mut t = ReposeTest::study();
    let mut as_toml = false;
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut num = || -> Result<f64, String> {
            let v = it.next().ok_or(format!("{k} needs a value"))?;
            v.parse().map_err(|_| format!("{k}: {v:?} is not a number"))
        };
        match k.as_str() {
            "--bench" => {}
            "--toml" => as_toml = true,
            "--threads" => {
                let n = num()?;
                if n < 0.0 || n.fract() != 0.0 {
                    return Err(format!("--threads: {n} is not a whole number"));
                }
                t.threads = n as usize;
            }
            "--seed" => t.seed = num()? as u64,
            "--friction" => t.soil_soil.static_friction = num()?,
            "--rolling" => t.soil_soil.rolling_friction = num()?,
            "--surface-energy" => t.soil_soil.surface_energy = num()?,
            "--shear-modulus" => t.particle.shear_modulus = num()?,
            "--rayleigh-fraction" => t.rayleigh_fraction = num()?,
            "--lift-speed" => t.lift_speed = num()?,
            _ => return Err(format!("unknown argument {k}")),
        }
    }
    Ok((t, as_toml))
}

fn main() -> ExitCode {
    let (t, as_toml) = match parse() {
        Ok(x) => x,
        Err(e) => {
            eprintln!("repose bench: {e}");
            return ExitCode::FAILURE;
        }
    };
    match run_repose(&t) {
        Ok(r) => {
            if as_toml {
                match toml::to_string(&r) {
                    Ok(s) => println!("{s}"),
                    Err(e) => {
                        eprintln!("repose bench: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            } else {
                println!(
                    "repose wall_s={:.2} particles={} steps={} simulated_s={:.3} dt={:.3e} lift_m={:.4} angle_deg={:.2} \
                     r2_min={} heap_height_m={:.4} base_radius_m={:.4} fill_solid_fraction={:.3} threads={}",
                    r.wall_time_s,
                    r.particles,
                    r.steps,
                    r.simulated_time,
                    r.time_step,
                    r.lift_height,
                    r.angle_deg,
                    r.min_r2().map_or("none".into(), |v| format!("{v:.3}")),
                    r.heap_height,
                    r.base_radius,
                    r.fill_solid_fraction,
                    t.threads,
                );
                for f in &r.flanks {
                    let line = f.line.map_or("not fitted".into(), |l| {
                        format!("angle_deg={:.2} r2={:.3}", l.angle_deg, l.r2)
                    });
                    println!("  flank {}/{:?}: {line} points={}", f.plane, f.side, f.points);
                }
                for w in &r.warnings {
                    println!("  warning: {w}");
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("repose bench: {e}");
            ExitCode::FAILURE
        }
    }
}
