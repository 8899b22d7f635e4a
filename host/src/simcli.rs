//! `shovel sim`: runs DEM scenes (TOML, see [`shovel_sim::scene`] and `docs/scenes.md`) to their
//! end time with a progress bar, writes their VTK/HDF5/checkpoint outputs, restarts from a
//! checkpoint, and prints a summary.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;
use shovel_sim::scene::{RunError, RunOptions, Scene};

/// `shovel sim` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum SimCmd {
    /// Builds a scene and runs it to its end time, writing its `[output]` files.
    Run {
        /// The scene file (TOML, docs/scenes.md).
        scene: PathBuf,
        /// Print the summary as JSON (and no progress bar).
        #[arg(long)]
        json: bool,
        /// Accept a time step above the stability limit.
        #[arg(long)]
        force: bool,
        /// Directory that the scene's relative output paths resolve against (default: the scene
        /// file's directory).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Continue from this checkpoint of the same scene instead of building its particles.
        #[arg(long, value_name = "CHECKPOINT")]
        restart: Option<PathBuf>,
    },
    /// Runs the soil bin (a preset, or a file that changes one) and writes its draft trace
    /// (trace.csv) and summary (summary.json) with the analytic cross-check (docs/soilbin.md).
    Soilbin {
        /// The bin and its soil.
        #[command(flatten)]
        source: BinSource,
        /// Travel speed (m/s), replacing the file's.
        #[arg(long, value_name = "M_PER_S")]
        speed: Option<f64>,
        /// Working depth (m), replacing the file's.
        #[arg(long, value_name = "M")]
        depth: Option<f64>,
        /// Engine threads (0 = all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Directory for trace.csv and summary.json.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Also write ParaView frames of the cut every SECONDS of simulated time (rounded to whole
        /// record intervals) into OUT/vtk/ (soilbin.pvd: the particles with their intact bond
        /// counts, and the tool).
        #[arg(long, value_name = "SECONDS")]
        vtk: Option<f64>,
        /// With --out: checkpoint the run into OUT/soilbin.ckpt after each layer of the bed, at
        /// the cut's start and every SECONDS of wall time during the cut (default 600); a rerun
        /// with the same bin and --out resumes from it.
        #[arg(long, value_name = "SECONDS", value_parser = seconds)]
        checkpoint_every: Option<f64>,
        /// With --out: checkpoint and stop at the first checkpoint after SECONDS of wall time
        /// (a layer boundary while the bed is built), to go on later with the same command.
        #[arg(long, value_name = "SECONDS", value_parser = seconds)]
        stop_after: Option<f64>,
        /// After the cut, run a direct shear test of the bin's soil (the file's `[shear]` table,
        /// or its defaults) and give the analytic cross-check its c and φ; its curves go into
        /// OUT/shear.csv (docs/soilbin.md).
        #[arg(long)]
        shear: bool,
        /// Print the summary as JSON (and no progress bar).
        #[arg(long)]
        json: bool,
    },
    /// A direct shear test of a soil bin's soil (the file's `[shear]` table or its defaults):
    /// the peak shear stress at each normal stress and the Mohr–Coulomb c and φ through them
    /// (docs/soilbin.md).
    Shear {
        /// The bin whose soil is tested.
        #[command(flatten)]
        source: BinSource,
        /// Engine threads (0 = all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Directory for shear.json (the result) and shear.csv (the curves).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Print the result as JSON (without the curves).
        #[arg(long)]
        json: bool,
    },
    /// One angle-of-repose run by cylinder lift (the study's geometry, or a file of ReposeTest
    /// fields that changes it, as a plan's [experiment.repose]; docs/calibration.md).
    Repose {
        /// TOML file of ReposeTest fields; without it, the study's test.
        file: Option<PathBuf>,
        /// Engine threads (0 = all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Directory for result.json and profile.csv.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// One unconfined compression of a bonded column (the study's geometry, or a file of UcsTest
    /// fields, as a plan's [experiment.ucs]).
    Ucs {
        /// TOML file of UcsTest fields; without it, the study's test.
        file: Option<PathBuf>,
        /// Engine threads (0 = all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Directory for result.json and curve.csv (force against displacement).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Print the result as JSON (without the curve).
        #[arg(long)]
        json: bool,
    },
}

/// Where a soil-bin command's bin and soil come from.
#[derive(Debug, clap::Args)]
pub struct BinSource {
    /// The soil-bin file (TOML); without it, the preset alone.
    file: Option<PathBuf>,
    /// `coarse` (a periodic slice, minutes) or `study` (the study's full bin).
    #[arg(long)]
    preset: Option<String>,
    /// Soil moisture (% wet basis): the soil–soil parameters from the calibration's moisture model.
    #[arg(long, value_name = "PCT")]
    moisture: Option<f64>,
    /// The calibration's parameters.toml (default for --moisture: the bundled
    /// data/calibration/repose/parameters.toml when run from the repository).
    #[arg(long, value_name = "PARAMETERS")]
    calibration: Option<PathBuf>,
    /// A bond (UCF) calibration's parameters.toml: the bonds at --moisture, scaled to the bin's
    /// particles (default for --moisture: the bundled data/calibration/ucs/parameters.toml, the
    /// study column's, when run from the repository).
    #[arg(long, value_name = "PARAMETERS")]
    bond_calibration: Option<PathBuf>,
}

impl BinSource {
    /// The bin these arguments name; without a file, --moisture takes the repository's
    /// calibrations when they are here.
    fn resolve(self) -> Result<crate::soilbincli::Resolved> {
        let bundled = |given: Option<PathBuf>, path: &str| {
            given.or_else(|| {
                let p = PathBuf::from(path);
                (self.file.is_none() && self.moisture.is_some() && p.exists()).then_some(p)
            })
        };
        let calibration = bundled(self.calibration, "data/calibration/repose/parameters.toml");
        let bond_calibration = bundled(self.bond_calibration, "data/calibration/ucs/parameters.toml");
        crate::soilbincli::resolve(
            self.file.as_deref(),
            self.preset.as_deref(),
            self.moisture,
            calibration.as_deref(),
            bond_calibration.as_deref(),
        )
    }
}

/// Summary of a run (SI units).
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// The scene file.
    pub scene: String,
    /// The checkpoint the run continued from, if any.
    pub restarted_from: Option<String>,
    /// Particles at the end.
    pub particles: usize,
    /// Particles removed for leaving the scene's domain (generation and run).
    pub removed: usize,
    /// Time steps taken since the start of the simulation (before the restart included).
    pub steps: u64,
    /// Time steps taken by this invocation.
    pub steps_run: u64,
    /// Time step (s).
    pub dt: f64,
    /// Simulated time at the end (s).
    pub simulated_time: f64,
    /// Wall time of the stepping loop, outputs included (s).
    pub wall_time: f64,
    /// Wall time of building the scene, generation and settling included, or of the restore (s).
    pub build_time: f64,
    /// Particle-steps per second of wall time in the stepping loop.
    pub particle_steps_per_second: f64,
    /// Kinetic energy of the free particles at the end (J).
    pub kinetic_energy: f64,
    /// Particle–particle contacts at the end.
    pub particle_contacts: usize,
    /// Particle–plane contacts at the end.
    pub plane_contacts: usize,
    /// Particle–wall contacts at the end.
    pub wall_contacts: usize,
    /// Intact bonds at the end.
    pub bonds_intact: usize,
    /// Bonds broken during the run.
    pub bonds_broken: u64,
    /// Every output file written (VTK `.vtp`/`.pvd`, HDF5 series, checkpoint), once each.
    pub output_files: Vec<String>,
    /// Output steps written as VTK.
    pub vtk_frames: usize,
    /// Rows appended to the HDF5 series.
    pub hdf5_rows: usize,
    /// Checkpoints written.
    pub checkpoints: usize,
    /// Time-step warnings.
    pub warnings: Vec<String>,
}

impl RunSummary {
    /// Prints the human-readable summary.
    pub fn print(&self) {
        println!("scene               {}", self.scene);
        if let Some(r) = &self.restarted_from {
            println!("restarted from      {r}");
        }
        println!("particles           {} ({} removed)", self.particles, self.removed);
        println!(
            "steps               {} of {:.3e} s ({} this run)",
            self.steps, self.dt, self.steps_run
        );
        println!("simulated time      {:.6} s", self.simulated_time);
        println!(
            "wall time           {:.2} s (+ {:.2} s build)",
            self.wall_time, self.build_time
        );
        println!("particle-steps/s    {:.3e}", self.particle_steps_per_second);
        println!("kinetic energy      {:.6e} J", self.kinetic_energy);
        println!(
            "contacts            {} particle-particle, {} particle-plane, {} particle-wall",
            self.particle_contacts, self.plane_contacts, self.wall_contacts
        );
        println!(
            "bonds               {} intact, {} broken",
            self.bonds_intact, self.bonds_broken
        );
        if !self.output_files.is_empty() {
            println!(
                "outputs             {} files: {} VTK frames, {} HDF5 rows, {} checkpoints",
                self.output_files.len(),
                self.vtk_frames,
                self.hdf5_rows,
                self.checkpoints
            );
        }
    }
}

/// Runs a `shovel sim` command.
pub fn run(cmd: SimCmd) -> Result<()> {
    match cmd {
        SimCmd::Run {
            scene,
            json,
            force,
            out,
            restart,
        } => {
            let opts = RunOptions { out_dir: out, restart };
            let s = run_scene(&scene, force, &opts, !json)?;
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
        SimCmd::Soilbin {
            source,
            speed,
            depth,
            threads,
            out,
            vtk,
            checkpoint_every,
            stop_after,
            shear,
            json,
        } => {
            let mut res = source.resolve()?;
            // A speed or depth given here replaces the file's profile as well.
            if speed.is_some() || depth.is_some() {
                res.bin.profile.clear();
            }
            if let Some(v) = speed {
                res.bin.speed = v;
            }
            if let Some(d) = depth {
                res.bin.working_depth = d;
            }
            if let Some(t) = threads {
                res.bin.threads = t;
            }
            if shear && res.shear.is_none() {
                let t = shovel_sim::soilbin::shear::ShearTest::default();
                t.validate(&res.bin).map_err(|e| anyhow::anyhow!("{e}"))?;
                res.shear = Some(t);
            }
            res.bin.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
            let parts = crate::soilbincli::Parts {
                every: checkpoint_every.map(Duration::from_secs_f64),
                stop_after: stop_after.map(Duration::from_secs_f64),
            };
            let s = match crate::soilbincli::run(&res, out.as_deref(), vtk, parts, !json)? {
                crate::soilbincli::Ran::Finished(s) => *s,
                crate::soilbincli::Ran::Stopped(stop) => {
                    if json {
                        println!("{}", serde_json::to_string_pretty(&stop)?);
                    } else {
                        stop.print();
                    }
                    return Err(StoppedAtCheckpoint.into());
                }
            };
            if json {
                println!("{}", serde_json::to_string_pretty(&s.lean())?);
            } else {
                crate::soilbincli::print(&s);
            }
            Ok(())
        }
        SimCmd::Shear {
            source,
            threads,
            out,
            json,
        } => {
            let mut res = source.resolve()?;
            if let Some(t) = threads {
                res.bin.threads = t;
            }
            let r = crate::soilbincli::shear(&res, out.as_deref(), !json)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                crate::soilbincli::print_shear(&r);
            }
            Ok(())
        }
        SimCmd::Repose {
            file,
            threads,
            out,
            json,
        } => {
            let r = crate::vtestcli::repose(file.as_deref(), threads, out.as_deref())?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                crate::vtestcli::print_repose(&r);
            }
            Ok(())
        }
        SimCmd::Ucs {
            file,
            threads,
            out,
            json,
        } => {
            let mut r = crate::vtestcli::ucs(file.as_deref(), threads, out.as_deref())?;
            if json {
                r.curve.clear();
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                crate::vtestcli::print_ucs(&r);
            }
            Ok(())
        }
    }
}

/// A run error as one message: its text already names the file and includes its causes, which
/// anyhow would otherwise repeat as a chain.
fn flat(e: RunError) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// Loads the scene at `path` and runs it to its end time with its outputs (or continues it from
/// `opts.restart`); `force` accepts a time step above the stability limit; `progress` draws a
/// progress bar with ETA on stderr.
pub fn run_scene(path: &Path, force: bool, opts: &RunOptions, progress: bool) -> Result<RunSummary> {
    let t_build = Instant::now();
    let mut scene = Scene::load(path)?;
    if force {
        scene.allow_large_time_step = true;
    }
    let mut runner = scene.runner(opts).map_err(flat)?;
    let build_time = t_build.elapsed().as_secs_f64();
    let removed_at_build = runner.build_report().removed.len();
    let n = runner.remaining_steps();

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
        runner.step().map_err(flat)?;
        particle_steps += runner.sim().particles().len() as u64;
        if k % tick == 0 {
            bar.set_position(k);
        }
    }
    let (mut sim, report) = runner.finish().map_err(flat)?;
    bar.finish_and_clear();
    let wall_time = t_run.elapsed().as_secs_f64();
    let dt = sim.time_step()?;
    let warnings = sim.time_step_report()?.warnings.clone();
    Ok(RunSummary {
        scene: path.display().to_string(),
        restarted_from: opts.restart.as_ref().map(|p| p.display().to_string()),
        particles: sim.particles().len(),
        removed: removed_at_build + report.removed.len(),
        steps: sim.step_count(),
        steps_run: n,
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
        wall_contacts: sim.wall_contact_count(),
        bonds_intact: sim.bonds_intact(),
        bonds_broken: sim.bonds_broken(),
        output_files: report.files.iter().map(|p| p.display().to_string()).collect(),
        vtk_frames: report.vtk_frames,
        hdf5_rows: report.hdf5_rows,
        checkpoints: report.checkpoints,
        warnings,
    })
}

/// A time span argument (seconds, or whatever unit the flag names): finite, not negative, and
/// within what a `Duration` holds.
pub fn seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x >= 0.0 && Duration::try_from_secs_f64(x).is_ok() => Ok(x),
        _ => Err(format!("`{s}`: expected a finite number of seconds, 0 or more")),
    }
}

/// A soil-bin run stopped at its checkpoint (`--stop-after`): not a failure, but not finished
/// either, so the process exits with [`STOPPED_EXIT_CODE`] and a script can loop on it.
#[derive(Debug)]
pub struct StoppedAtCheckpoint;

impl std::fmt::Display for StoppedAtCheckpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("stopped at a checkpoint (run the same command again to go on)")
    }
}

impl std::error::Error for StoppedAtCheckpoint {}

/// Exit status of a run stopped at its checkpoint: sysexits' EX_TEMPFAIL, "try again later".
pub const STOPPED_EXIT_CODE: u8 = 75;
