//! One unconfined-compression run at the study's geometry ([`UcsTest::study`]).
//!
//! ```text
//! cargo bench -p shovel-sim --bench ucs [-- --threads N]
//! ```
//! Prints `ucs wall_s=… particles=… steps=… ucf_n=… quasi_static=…` and the details.

use std::process::ExitCode;

use shovel_sim::calibrate::ucs::{run_ucs, UcsTest};

fn main() -> ExitCode {
    let mut t = UcsTest::study();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--bench" => {}
            "--threads" => match args.next().and_then(|v| v.parse().ok()) {
                Some(n) => t.threads = n,
                None => {
                    eprintln!("--threads needs a whole number");
                    return ExitCode::FAILURE;
                }
            },
            other => {
                eprintln!("unknown argument {other}");
                return ExitCode::FAILURE;
            }
        }
    }
    match run_ucs(&t) {
        Ok(r) => {
            println!(
                "ucs wall_s={:.1} particles={} steps={} ucf_n={:.2} quasi_static={}",
                r.wall_time_s, r.particles, r.steps, r.ucf, r.quasi_static.ok
            );
            println!(
                "  dt={:.3e} s compression_steps={} column_height_mm={:.2} compaction_height_mm={:.2} \
                 solid_fraction={:.3} bonds_formed={} broken_at_peak={} broken_end={}",
                r.time_step,
                r.compression_steps,
                r.column_height * 1e3,
                r.compaction_height * 1e3,
                r.solid_fraction,
                r.bonds_formed,
                r.bonds_broken_at_peak,
                r.bonds_broken_end
            );
            println!(
                "  strain_at_peak={:.4} stiffness_n_per_m={:?} ke_over_work={:.2e} inertial_number={:.2e} \
                 v_over_c={:?} transits={:?} imbalance={:.3}",
                r.strain_at_peak,
                r.stiffness,
                r.quasi_static.kinetic_to_work,
                r.quasi_static.inertial_number,
                r.quasi_static.platen_to_wave_speed,
                r.quasi_static.wave_transits_to_peak,
                r.quasi_static.force_imbalance
            );
            for w in &r.warnings {
                println!("  warning: {w}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("ucs: {e}");
            ExitCode::FAILURE
        }
    }
}
