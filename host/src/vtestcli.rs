//! `shovel sim repose` and `shovel sim ucs`: one run of a virtual test of the calibration — the
//! angle of repose by cylinder lift or the unconfined compression of a bonded column — at the
//! study's geometry (the preset), or with a TOML file that changes some of its fields (the same
//! table as a plan's `[experiment.repose]` / `[experiment.ucs]`). Prints the response with its
//! diagnostics; `--out DIR` writes `result.json` and the curve as CSV (`profile.csv` of the heap,
//! `curve.csv` of the force against displacement).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{anyhow, Result};
use serde::de::DeserializeOwned;
use shovel_sim::calibrate::repose::{run_repose, ReposeResult, ReposeTest};
use shovel_sim::calibrate::ucs::{run_ucs, UcsResult, UcsTest};

use crate::fsutil::write_atomic;

/// The test configuration: the preset (`T::default()`, the study's) with the fields of `file`, if any,
/// written over it.
fn load<T: Default + serde::Serialize + DeserializeOwned>(file: Option<&Path>) -> Result<T> {
    match file {
        Some(p) => {
            let (over, text) = crate::overlay::read_toml::<toml::Table>(p)?;
            crate::overlay::apply(&T::default(), &over, &p.display().to_string(), "", Some(&text))
        }
        None => Ok(T::default()),
    }
}

/// The file a test came from, or `preset`, for errors.
fn source(file: Option<&Path>) -> String {
    file.map_or_else(|| "preset".to_string(), |p| p.display().to_string())
}

/// Runs the angle-of-repose test of `file` (or the study's) with `threads` engine threads if given.
pub fn repose(file: Option<&Path>, threads: Option<usize>, out: Option<&Path>) -> Result<ReposeResult> {
    let mut t: ReposeTest = load(file)?;
    if let Some(n) = threads {
        t.threads = n;
    }
    let r = run_repose(&t).map_err(|e| anyhow!("{}: {e}", source(file)))?;
    if let Some(dir) = out {
        let mut csv = String::from("azimuth_deg,s_m,top_m\n");
        for p in &r.profiles {
            for q in &p.points {
                let _ = writeln!(csv, "{},{},{}", p.plane.azimuth_deg, q.s, q.top);
            }
        }
        write_outputs(dir, &r, "profile.csv", &csv)?;
    }
    Ok(r)
}

/// Runs the unconfined compression test of `file` (or the study's).
pub fn ucs(file: Option<&Path>, threads: Option<usize>, out: Option<&Path>) -> Result<UcsResult> {
    let mut t: UcsTest = load(file)?;
    if let Some(n) = threads {
        t.threads = n;
    }
    let r = run_ucs(&t).map_err(|e| anyhow!("{}: {e}", source(file)))?;
    if let Some(dir) = out {
        let mut csv = String::from("time_s,displacement_m,force_top_n,force_bottom_n,bonds_intact,bonds_broken\n");
        for s in &r.curve {
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{}",
                s.time, s.displacement, s.force_top, s.force_bottom, s.bonds_intact, s.bonds_broken
            );
        }
        write_outputs(dir, &r, "curve.csv", &csv)?;
    }
    Ok(r)
}

fn write_outputs<R: serde::Serialize>(dir: &Path, r: &R, csv_name: &str, csv: &str) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow!("{}: cannot create: {e}", dir.display()))?;
    write_atomic(&dir.join("result.json"), serde_json::to_string_pretty(r)?.as_bytes())?;
    write_atomic(&dir.join(csv_name), csv.as_bytes())
}

/// The human-readable summary of a repose run.
pub fn print_repose(r: &ReposeResult) {
    println!("angle of repose     {:.2}°", r.angle_deg);
    for f in &r.flanks {
        match f.line {
            Some(l) => println!(
                "  {} {:?} flank  {:.2}°  R² {:.3}  ({} bins)",
                f.plane, f.side, l.angle_deg, l.r2, f.points
            ),
            None => println!("  {} {:?} flank  not fitted", f.plane, f.side),
        }
    }
    println!("heap height         {:.1} mm", 1e3 * r.heap_height);
    println!("base radius         {:.1} mm", 1e3 * r.base_radius);
    println!("particles           {} ({} lost)", r.particles, r.particles_lost);
    println!("steps               {} of {:.3e} s", r.steps, r.time_step);
    println!("wall time           {:.1} s", r.wall_time_s);
    for w in &r.warnings {
        println!("warning: {w}");
    }
}

/// The human-readable summary of a UCF run.
pub fn print_ucs(r: &UcsResult) {
    println!("UCF                 {:.2} N", r.ucf);
    println!("stress at peak      {:.1} kPa", 1e-3 * r.ucs_stress);
    println!(
        "strain at peak      {:.4} ({:.2} mm)",
        r.strain_at_peak,
        1e3 * r.displacement_at_peak
    );
    println!(
        "column              {:.2} mm high, solid fraction {:.3}",
        1e3 * r.column_height,
        r.solid_fraction
    );
    println!(
        "bonds               {} formed, {} broken to the peak, {} to the end",
        r.bonds_formed, r.bonds_broken_at_peak, r.bonds_broken_end
    );
    println!(
        "quasi-static        {} (KE/work {:.2e}, inertial number {:.2e}, imbalance {:.3})",
        if r.quasi_static.ok { "yes" } else { "NO" },
        r.quasi_static.kinetic_to_work,
        r.quasi_static.inertial_number,
        r.quasi_static.force_imbalance
    );
    println!("particles           {}", r.particles);
    println!("steps               {} of {:.3e} s", r.steps, r.time_step);
    println!("wall time           {:.1} s", r.wall_time_s);
    for w in &r.warnings {
        println!("warning: {w}");
    }
}
