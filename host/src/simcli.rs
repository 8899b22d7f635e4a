//! `shovel sim`: runs DEM scenes (TOML, see [`shovel_sim::scene`]) to their end time with a
//! progress bar and prints a summary.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;
use shovel_sim::generate::remove_escaped;
use shovel_sim::scene::Scene;

/// `shovel sim` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum SimCmd {
    /// Builds a scene and runs it to its end time.
    Run {
        /// The scene file (TOML).
        scene: PathBuf,
        /// Print the summary as JSON (and no progress bar).
        #[arg(long)]
        json: bool,
        /// Accept a time step above the stability limit.
        #[arg(long)]
        force: bool,
    },
}

/// Summary of a run (SI units).
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// The scene file.
    pub scene: String,
    /// Particles at the end.
    pub particles: usize,
    /// Particles removed for leaving the scene's domain (generation and run).
    pub removed: usize,
    /// Time steps taken.
    pub steps: u64,
    /// Time step (s).
    pub dt: f64,
    /// Simulated time at the end (s).
    pub simulated_time: f64,
    /// Wall time of the stepping loop (s).
    pub wall_time: f64,
    /// Wall time of building the scene, generation and settling included (s).
    pub build_time: f64,
    /// Particle-steps per second of wall time in the stepping loop.
    pub particle_steps_per_second: f64,
    /// Kinetic energy of the free particles at the end (J).
    pub kinetic_energy: f64,
    /// Particle–particle contacts at the end.
    pub particle_contacts: usize,
    /// Particle–plane contacts at the end.
    pub plane_contacts: usize,
    /// Intact bonds at the end.
    pub bonds_intact: usize,
    /// Bonds broken during the run.
    pub bonds_broken: u64,
    /// Time-step warnings.
    pub warnings: Vec<String>,
}

impl RunSummary {
    /// Prints the human-readable summary.
    pub fn print(&self) {
        println!("scene               {}", self.scene);
        println!("particles           {} ({} removed)", self.particles, self.removed);
        println!("steps               {} of {:.3e} s", self.steps, self.dt);
        println!("simulated time      {:.6} s", self.simulated_time);
        println!(
            "wall time           {:.2} s (+ {:.2} s build)",
            self.wall_time, self.build_time
        );
        println!("particle-steps/s    {:.3e}", self.particle_steps_per_second);
        println!("kinetic energy      {:.6e} J", self.kinetic_energy);
        println!(
            "contacts            {} particle-particle, {} particle-plane",
            self.particle_contacts, self.plane_contacts
        );
        println!(
            "bonds               {} intact, {} broken",
            self.bonds_intact, self.bonds_broken
        );
    }
}

/// Runs a `shovel sim` command.
pub fn run(cmd: SimCmd) -> Result<()> {
    match cmd {
        SimCmd::Run { scene, json, force } => {
            let s = run_scene(&scene, force, !json)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                for w in &s.warnings {
                    eprintln!("warning: {w}");
                }
                s.print();
            }
            Ok(())
        }
    }
}

/// Loads, builds and runs the scene at `path` to its end time; `force` accepts a time step above
/// the stability limit; `progress` draws a progress bar with ETA on stderr.
pub fn run_scene(path: &Path, force: bool, progress: bool) -> Result<RunSummary> {
    let t_build = Instant::now();
    let mut scene = Scene::load(path)?;
    if force {
        scene.allow_large_time_step = true;
    }
    let (mut sim, report) = scene.build_with_report()?;
    let build_time = t_build.elapsed().as_secs_f64();
    let dt = sim.time_step()?;
    let warnings = sim.time_step_report()?.warnings.clone();
    let remaining = (scene.end_time() - sim.time()).max(0.0);
    // The tolerance keeps an end time that is a multiple of dt from costing an extra step.
    let n = (remaining / dt - 1e-9).ceil().max(0.0) as u64;
    let domain = scene.domain();
    // Escaped particles are removed once per output interval (or every 1000 steps).
    let check_every = scene
        .output_interval()
        .map_or(1000, |o| ((o / dt).round() as u64).max(1));
    let mut removed = report.removed.len();

    let bar = if progress {
        ProgressBar::with_draw_target(Some(n), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {elapsed_precise}  ETA {eta_precise}")
            .context("progress bar template")?,
    );
    let tick = (n / 500).max(1);
    let t_run = Instant::now();
    let mut particle_steps = 0u64;
    for k in 1..=n {
        sim.step().with_context(|| format!("{}: step {k}", scene.file()))?;
        particle_steps += sim.particles().len() as u64;
        if let Some((lo, hi)) = domain {
            if k % check_every == 0 {
                removed += remove_escaped(&mut sim, lo, hi).len();
            }
        }
        if k % tick == 0 {
            bar.set_position(k);
        }
    }
    bar.finish_and_clear();
    let wall_time = t_run.elapsed().as_secs_f64();
    Ok(RunSummary {
        scene: path.display().to_string(),
        particles: sim.particles().len(),
        removed,
        steps: sim.step_count(),
        dt,
        simulated_time: sim.time(),
        wall_time,
        build_time,
        particle_steps_per_second: if wall_time > 0.0 {
            particle_steps as f64 / wall_time
        } else {
            0.0
        },
        kinetic_energy: sim.kinetic_energy(),
        particle_contacts: sim.particle_contact_count(),
        plane_contacts: sim.plane_contact_count(),
        bonds_intact: sim.bonds_intact(),
        bonds_broken: sim.bonds_broken(),
        warnings,
    })
}
