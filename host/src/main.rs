//! `shovel`: the command line. Thin: parses arguments and calls the library.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use shovel::bus::BusSpec;
use shovel::simcli::seconds;
use shovel::soil::{self, MoistureBasis};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "shovel",
    version,
    about = "Draft-force DAQ, logging, ingest and replay for soil-engaging tools"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Runs the whole chain on bundled data: simulated unit → virtual bus → log → upload → HDF5.
    Demo {
        /// Directory for the demo's files.
        #[arg(long, default_value = "demo-out")]
        out: PathBuf,
        /// Replay speed of the bundled trace (1 = real time).
        #[arg(long, default_value_t = 4.0, value_parser = speed)]
        speed: f64,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The virtual CAN bus.
    Bus {
        #[command(subcommand)]
        cmd: BusCmd,
    },
    /// The DAQ unit.
    Daq {
        #[command(subcommand)]
        cmd: DaqCmd,
    },
    /// Logs a bus live to a candump log (and a run sheet beside it).
    Log {
        /// Bus: vbus:CHANNEL, vbus://HOST:PORT/CHANNEL, slcan:/dev/ttyUSB0?bitrate=250000, socketcan:can0.
        #[arg(long)]
        bus: BusSpec,
        /// Output candump log.
        #[arg(long, short)]
        out: PathBuf,
        /// Interface name written in the log.
        #[arg(long, default_value = "can0")]
        iface: String,
        /// Run sheet template to copy beside the log (run_id filled in).
        #[arg(long)]
        sheet: Option<PathBuf>,
        /// Run id for the sheet (default s<session>-r<run> from the unit).
        #[arg(long)]
        run_id: Option<String>,
        /// Stop after this many seconds.
        #[arg(long, value_parser = seconds)]
        duration: Option<f64>,
        /// Stop after this many frames.
        #[arg(long)]
        frames: Option<u64>,
        /// Stop when the unit ends its run.
        #[arg(long)]
        until_run_end: bool,
        /// Overwrite an existing log and its run sheet.
        #[arg(long)]
        force: bool,
        /// No live status line.
        #[arg(long, short)]
        quiet: bool,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Fetches stored runs from a unit's journal (resumable, CRC-checked blocks).
    Upload {
        /// Bus.
        #[arg(long)]
        bus: BusSpec,
        /// Run number to fetch (see --list).
        #[arg(long)]
        run: Option<u16>,
        /// List the unit's stored runs.
        #[arg(long)]
        list: bool,
        /// Output file (`.shr`); a `.part` beside it holds an interrupted transfer.
        #[arg(long, short)]
        out: Option<PathBuf>,
        /// Seconds without progress before a resume request.
        #[arg(long, default_value_t = 0.5, value_parser = seconds)]
        timeout: f64,
        /// Stop after this many blocks, as a link drop would (the next upload resumes).
        #[arg(long)]
        stop_after_blocks: Option<u64>,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Ingests a trace (.log candump, .shr upload, .csv) with its run sheet into an HDF5 campaign.
    Ingest {
        /// The trace.
        trace: PathBuf,
        /// Run sheet (TOML); default: the trace's name with .toml.
        #[arg(long)]
        sheet: Option<PathBuf>,
        /// Campaign file.
        #[arg(long, short)]
        campaign: PathBuf,
        /// Replace a run of the same id that has different data.
        #[arg(long)]
        replace: bool,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Replays a candump log or an HDF5 run onto a bus (canplayer semantics).
    Replay {
        /// candump log, or campaign .h5 with --run.
        file: PathBuf,
        /// Bus.
        #[arg(long)]
        bus: BusSpec,
        /// Run id inside an HDF5 campaign.
        #[arg(long)]
        run: Option<String>,
        /// Speed factor (2 = twice as fast).
        #[arg(long, default_value_t = 1.0, value_parser = speed)]
        speed: f64,
        /// Ignore timestamps (canplayer -t).
        #[arg(long, short = 't')]
        no_timing: bool,
        /// Gap between frames in ms with --no-timing (canplayer -g).
        #[arg(long, short = 'g', default_value_t = 0.0, value_parser = seconds)]
        gap_ms: f64,
        /// Skip gaps longer than this many seconds (canplayer -s).
        #[arg(long, short = 's', value_parser = seconds)]
        skip: Option<f64>,
        /// Loops: a number or `i` for forever (canplayer -l).
        #[arg(long, short = 'l', default_value = "1")]
        loops: String,
        /// Stop after this many frames (canplayer -n).
        #[arg(long, short = 'n')]
        count: Option<u64>,
        /// Interface mappings OUT=IN (only frames logged on IN are sent).
        map: Vec<String>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The reference study's soil calculations.
    Soil {
        #[command(subcommand)]
        cmd: SoilCmd,
    },
    /// Benchmarks (figures in the README).
    Bench {
        #[command(subcommand)]
        cmd: BenchCmd,
    },
    /// DEM simulation scenes.
    Sim {
        #[command(subcommand)]
        cmd: shovel::simcli::SimCmd,
    },
    #[command(flatten)]
    Field(shovel::fieldcli::FieldCmd),
    /// Calibrates DEM parameters against targets (CCD → Plackett–Burman → Box–Behnken →
    /// optimisation → verification), resumable; writes report.html/.json and parameters.toml.
    Calibrate {
        /// The plan file (TOML, see docs/calibration.md).
        plan: PathBuf,
        /// Output directory (default: `<plan stem>-calibration` beside the plan).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the result as JSON (and no progress bar).
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum BusCmd {
    /// Serves the virtual bus (socketcand protocol, raw mode) on a loopback address.
    Serve {
        /// Address to bind (port 0 picks a free one; the address is printed).
        #[arg(long, default_value = shovel::bus::DEFAULT_VBUS_ADDR)]
        addr: String,
    },
}

#[derive(Subcommand)]
enum DaqCmd {
    /// Runs the firmware node on this host, its bridges driven by a force trace.
    Simulate {
        /// Bus.
        #[arg(long)]
        bus: BusSpec,
        /// Force trace CSV (time, draft_force, vertical_force, lateral_force, bridge_temp).
        #[arg(long)]
        trace: PathBuf,
        /// Replay speed of the trace (1 = real time).
        #[arg(long, default_value_t = 1.0, value_parser = speed)]
        speed: f64,
        /// Start a run at once instead of waiting for a Start command.
        #[arg(long)]
        autostart: bool,
        /// Keep serving uploads for this many seconds after the run (0 = exit at once).
        #[arg(long, default_value_t = 0.0, value_parser = seconds)]
        linger: f64,
        /// Journal image file (kept across invocations, like the unit's flash).
        #[arg(long)]
        flash: Option<PathBuf>,
        /// Drop every Nth transmitted frame (link-loss injection, 0 = none).
        #[arg(long, default_value_t = 0)]
        drop_every: u64,
    },
}

#[derive(Subcommand)]
enum SoilCmd {
    /// Moisture content from wet and dry mass (wet basis, the study's Eq. 2; dry basis too).
    Moisture {
        /// Wet mass, g.
        #[arg(long)]
        wet_g: f64,
        /// Dry mass, g.
        #[arg(long)]
        dry_g: f64,
    },
    /// Water to add to bring a sample from one moisture to a higher one (mass balance).
    Water(Conditioning),
    /// Target mass when air-drying to a lower moisture (mass balance).
    DryTarget(Conditioning),
    /// Bulk density and solid fraction from a core.
    Density {
        /// Core wet mass, g.
        #[arg(long)]
        mass_g: f64,
        /// Core volume, cm³.
        #[arg(long)]
        volume_cm3: f64,
        /// Moisture, % wet basis (0 for an oven-dry core).
        #[arg(long, default_value_t = 0.0)]
        moisture_pct_wet: f64,
        /// Particle density, kg/m³.
        #[arg(long, default_value_t = 2500.0)]
        particle_density: f64,
    },
}

/// A sample brought from one moisture to another.
#[derive(clap::Args)]
struct Conditioning {
    /// Sample mass, g.
    #[arg(long)]
    mass_g: f64,
    /// Current moisture, %.
    #[arg(long)]
    from_pct: f64,
    /// Target moisture, %.
    #[arg(long)]
    to_pct: f64,
    /// Moisture basis: wet or dry.
    #[arg(long, default_value = "wet")]
    basis: String,
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Ingest throughput: candump log → HDF5, frames/s on one core.
    Ingest {
        /// Frames in the generated log.
        #[arg(long, default_value_t = 2_000_000)]
        frames: u64,
    },
    /// Live logging through vbus of a saturated 1 Mbit/s bus equivalent.
    Vbus {
        /// Frames per second offered.
        #[arg(long, default_value_t = 9000, value_parser = clap::value_parser!(u64).range(1..))]
        rate: u64,
        /// Seconds.
        #[arg(long, default_value_t = 60.0, value_parser = positive)]
        seconds: f64,
    },
    /// Replay pacing error at a given frame rate.
    Replay {
        /// Frames per second.
        #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
        rate: u64,
        /// Seconds.
        #[arg(long, default_value_t = 10.0, value_parser = positive)]
        seconds: f64,
    },
}

fn print<T: serde::Serialize + std::fmt::Debug>(json: bool, v: &T, human: impl FnOnce(&T)) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(v)?);
    } else {
        human(v);
    }
    Ok(())
}

/// A finite number above zero (benchmark lengths).
fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("`{s}`: expected a finite number above 0")),
    }
}

/// A replay speed within [`shovel::replay::SPEED_RANGE`].
fn speed(s: &str) -> Result<f64, String> {
    let x = s.parse::<f64>().map_err(|_| format!("`{s}`: expected a number"))?;
    shovel::replay::check_speed(x).map_err(|e| e.to_string())?;
    Ok(x)
}

fn parse_loops(s: &str) -> Result<Option<u64>> {
    if s == "i" {
        Ok(None)
    } else {
        Ok(Some(
            s.parse().with_context(|| format!("--loops `{s}`: a number or `i`"))?,
        ))
    }
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    match run(Cli::parse()).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) if e.is::<shovel::simcli::StoppedAtCheckpoint>() => {
            std::process::ExitCode::from(shovel::simcli::STOPPED_EXIT_CODE)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

async fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Field(c) => shovel::fieldcli::run(c).await?,
        Cmd::Demo { out, speed, json } => {
            let s = shovel::demo::run(&out, speed, !json).await?;
            print(json, &s, |s| s.print())?;
        }
        Cmd::Bus {
            cmd: BusCmd::Serve { addr },
        } => {
            let hub = shovel::bus::vbus::Hub::bind(&addr).await?;
            println!("vbus listening on {}", hub.local_addr()?);
            use std::io::Write;
            std::io::stdout().flush()?;
            tokio::select! {
                r = hub.run() => r?,
                _ = tokio::signal::ctrl_c() => {}
            }
        }
        Cmd::Daq {
            cmd:
                DaqCmd::Simulate {
                    bus,
                    trace,
                    speed,
                    autostart,
                    linger,
                    flash,
                    drop_every,
                },
        } => {
            let opts = shovel::simulate::SimOptions {
                bus,
                trace,
                speed,
                autostart,
                linger: Duration::from_secs_f64(linger),
                flash,
                drop_every,
                shank_truth: None,
            };
            let r = shovel::simulate::run(&opts).await?;
            eprintln!(
                "daq: run {} done: {} samples, {} frames sent",
                r.run, r.samples, r.frames_sent
            );
        }
        Cmd::Log {
            bus,
            out,
            iface,
            sheet,
            run_id,
            duration,
            frames,
            until_run_end,
            force,
            quiet,
            json,
        } => {
            let opts = shovel::logger::LogOptions {
                bus,
                out,
                iface,
                sheet_template: sheet,
                run_id,
                duration: duration.map(Duration::from_secs_f64),
                max_frames: frames,
                until_run_end,
                live: !quiet && !json,
                force,
            };
            let s = shovel::logger::run(&opts).await?;
            print(json, &s, |s| {
                println!(
                    "logged {} frames ({} samples) to {} in {:.1} s; lost A/B {}/{}, duplicated {}, reordered {}",
                    s.frames,
                    s.samples,
                    s.log,
                    s.seconds,
                    s.link.lost_a,
                    s.link.lost_b,
                    s.link.duplicated,
                    s.link.reordered
                )
            })?;
        }
        Cmd::Upload {
            bus,
            run,
            list,
            out,
            timeout,
            stop_after_blocks,
            json,
        } => {
            let t = Duration::from_secs_f64(timeout);
            if list {
                let runs = shovel::upload::list(&bus, t).await?;
                print(json, &runs, |runs| {
                    for r in runs {
                        println!("run {:>5}  session {:>5}  samples {}", r.run, r.session, r.samples);
                    }
                })?;
            } else {
                let run = run.context("--run N (or --list)")?;
                let out = out.unwrap_or_else(|| PathBuf::from(format!("run-{run}.shr")));
                let r = shovel::upload::fetch(&bus, run, &out, t, stop_after_blocks).await?;
                print(json, &r, |r| {
                    println!(
                        "uploaded run {} to {}: {} bytes in {} blocks ({} retries)",
                        r.run, r.file, r.bytes, r.blocks, r.retries
                    )
                })?;
            }
        }
        Cmd::Ingest {
            trace,
            sheet,
            campaign,
            replace,
            json,
        } => {
            let sheet = sheet.unwrap_or_else(|| trace.with_extension("toml"));
            let s = shovel::ingest::ingest(&trace, &sheet, &campaign, replace)?;
            print(json, &s, |s| {
                println!(
                    "{} run `{}` in {}: {} samples at {} Hz, mean draft {:.1} N, lost A/B {}/{}",
                    s.outcome, s.run_id, s.file, s.samples, s.rate_hz, s.mean_draft_n, s.link.lost_a, s.link.lost_b
                )
            })?;
        }
        Cmd::Replay {
            file,
            bus,
            run,
            speed,
            no_timing,
            gap_ms,
            skip,
            loops,
            count,
            map,
            json,
        } => {
            let map = map
                .iter()
                .map(|m| {
                    m.split_once('=')
                        .map(|(o, i)| (o.to_string(), i.to_string()))
                        .with_context(|| format!("mapping `{m}`: expected OUT=IN"))
                })
                .collect::<Result<Vec<_>>>()?;
            let opts = shovel::replay::ReplayOptions {
                speed,
                no_timing,
                gap: Duration::from_secs_f64(gap_ms / 1000.0),
                skip: skip.map(Duration::from_secs_f64),
                loops: parse_loops(&loops)?,
                map,
                max_frames: count,
            };
            let r = shovel::replay::replay_file(&file, run.as_deref(), &bus, &opts).await?;
            print(json, &r, |r| {
                println!(
                    "replayed {} frames in {:.2} s; pacing error p50 {:.0} µs, p99 {:.0} µs{}{}",
                    r.frames,
                    r.seconds,
                    r.pacing_us[0],
                    r.pacing_us[1],
                    match r.skipped_error_frames {
                        0 => String::new(),
                        n => format!("; {n} error frames in the log not sent"),
                    },
                    match (r.skipped_unsendable_frames, &r.unsendable_reason) {
                        (0, _) | (_, None) => String::new(),
                        (n, Some(why)) => format!("; {n} frames this bus cannot carry not sent (first: {why})"),
                    }
                )
            })?;
        }
        Cmd::Soil { cmd } => soil(cmd)?,
        Cmd::Sim { cmd } => shovel::simcli::run(cmd)?,
        Cmd::Calibrate { plan, out, json } => {
            let c = shovel::calibrate::calibrate(&plan, out, !json)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&c)?);
            } else {
                for t in &c.chain.targets {
                    println!(
                        "{:>8}  target {:>10.4}  verified {:>10.4}  error {:>6.2} %",
                        t.target.name, t.target.value, t.verified, t.relative_error_pct
                    );
                }
                // A Box–Behnken needs three factors: the largest |t| fill up when fewer are significant.
                println!(
                    "carried to the Box–Behnken (the significant factors, filled up to three by the largest |t|): {}",
                    c.chain.significant.join(", ")
                );
                for f in &c.files {
                    println!("wrote {f}");
                }
            }
        }
        Cmd::Bench { cmd } => match cmd {
            BenchCmd::Ingest { frames } => shovel::bench::ingest(frames)?,
            BenchCmd::Vbus { rate, seconds } => shovel::bench::vbus(rate, seconds).await?,
            BenchCmd::Replay { rate, seconds } => shovel::bench::replay(rate, seconds).await?,
        },
    }
    Ok(())
}

fn basis(s: &str) -> Result<MoistureBasis> {
    s.parse().map_err(|e| anyhow::anyhow!("--basis `{s}`: {e}"))
}

fn soil(cmd: SoilCmd) -> Result<()> {
    match cmd {
        SoilCmd::Moisture { wet_g, dry_g } => {
            let w = soil::moisture_from_masses(wet_g, dry_g, MoistureBasis::Wet)?;
            let d = w.to_basis(MoistureBasis::Dry);
            println!(
                "moisture {:.3} % wet basis (Eq. 2) = {:.3} % dry basis",
                w.value_pct, d.value_pct
            );
        }
        SoilCmd::Water(Conditioning {
            mass_g,
            from_pct,
            to_pct,
            basis: b,
        })
        | SoilCmd::DryTarget(Conditioning {
            mass_g,
            from_pct,
            to_pct,
            basis: b,
        }) => {
            let b = basis(&b)?;
            let c = soil::condition(
                mass_g,
                soil::Moisture::new(from_pct, b)?,
                soil::Moisture::new(to_pct, b)?,
            )?;
            println!(
                "dry mass {:.3} g; target mass {:.3} g; water to add {:.3} g (negative: to remove by drying); {b} basis, mass balance",
                c.dry_mass, c.target_mass, c.water_to_add
            );
        }
        SoilCmd::Density {
            mass_g,
            volume_cm3,
            moisture_pct_wet,
            particle_density,
        } => {
            let c = soil::core_density(
                mass_g / 1000.0,
                volume_cm3 * 1e-6,
                soil::Moisture::wet(moisture_pct_wet)?,
            )?;
            let phi = soil::solid_fraction(c.dry_kg_per_m3, particle_density)?;
            println!(
                "bulk density {:.1} kg/m³ wet, {:.1} kg/m³ dry; solid fraction {:.4} (particle density {particle_density} kg/m³)",
                c.wet_kg_per_m3, c.dry_kg_per_m3, phi
            );
        }
    }
    Ok(())
}
