//! The analysis commands: `surrogate fit`, `predict`, `compare`, `diagnose`, `campaign generate`.

use crate::conditions::{self, RunConditions};
use crate::effects::Effect;
use crate::surrogate::Surrogate;
use anyhow::{bail, Context, Result};
use clap::Subcommand;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The bundled surrogate (fitted from `examples/surrogate/analytic.toml`), used when no
/// `--surrogate` is given.
pub const BUNDLED_SURROGATE: &str = include_str!("../../data/surrogate/analytic.toml");

/// The bundled surrogate, parsed.
pub fn bundled_surrogate() -> Result<Surrogate> {
    Surrogate::parse(BUNDLED_SURROGATE, "bundled data/surrogate/analytic.toml")
}

/// The DEM surrogate (fitted from `examples/surrogate/soilbin.toml`: 15 coarse soil-bin runs),
/// which the demo's study case simulates with. Its depth range (0.04–0.10 m) does not reach a
/// field run's 0.175 m, so the commands keep the analytic one by default.
pub const DEM_SURROGATE: &str = include_str!("../../data/surrogate/soilbin.toml");

/// The DEM surrogate, parsed.
pub fn dem_surrogate() -> Result<Surrogate> {
    Surrogate::parse(DEM_SURROGATE, "bundled data/surrogate/soilbin.toml")
}

fn surrogate_from(path: &Option<PathBuf>) -> Result<Surrogate> {
    match path {
        Some(p) => Surrogate::load(p),
        None => bundled_surrogate(),
    }
}

/// Analysis subcommands.
#[derive(Subcommand)]
pub enum FieldCmd {
    /// The simulation surrogate: a response surface of mean draft over speed, depth and moisture.
    Surrogate {
        /// What to do.
        #[command(subcommand)]
        cmd: SurrogateCmd,
    },
    /// The simulation's prediction for every sample of a run (campaign .h5 or a CSV of conditions).
    Predict {
        /// Campaign file (.h5) or conditions CSV (time, speed_m_per_s, depth_m, moisture_pct_wet).
        input: PathBuf,
        /// Run id in a campaign (default: every run).
        #[arg(long)]
        run: Vec<String>,
        /// Surrogate file (default: the bundled one).
        #[arg(long)]
        surrogate: Option<PathBuf>,
        /// Predict at this moisture (% wet basis) instead of the logged one; `set` = the surrogate's
        /// calibrated set, as a plain simulation does.
        #[arg(long)]
        moisture: Option<String>,
        /// Output CSV (one per run: `<out>/<run>.csv` when several).
        #[arg(long, short)]
        out: PathBuf,
        /// Print a summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Measured against simulated, as the study compared them and beyond; writes report.html.
    Compare {
        /// Campaign, runs and simulation.
        #[command(flatten)]
        on: Against,
        /// Report directory.
        #[arg(long, short, default_value = "compare-report")]
        out: PathBuf,
        /// Print the comparison as JSON.
        #[arg(long)]
        json: bool,
    },
    /// What the simulation gets wrong, the effect that explains it, the extension and its gain.
    Diagnose {
        /// Campaign, runs and simulation.
        #[command(flatten)]
        on: Against,
        /// Report directory (report.html, diagnosis.json).
        #[arg(long, short, default_value = "diagnosis-report")]
        out: PathBuf,
        /// Print the diagnosis as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Synthetic campaigns with a hidden effect, through the real chain.
    Campaign {
        /// What to do.
        #[command(subcommand)]
        cmd: CampaignCmd,
    },
}

/// What `compare` and `diagnose` work on: a campaign, some of its runs, and the simulation.
#[derive(clap::Args)]
pub struct Against {
    /// Campaign file.
    campaign: PathBuf,
    /// Run ids (default: every run).
    #[arg(long)]
    run: Vec<String>,
    /// Surrogate file (default: the bundled one).
    #[arg(long)]
    surrogate: Option<PathBuf>,
    /// Moisture of the simulation's parameter set, % wet basis (default: the surrogate's set).
    #[arg(long)]
    sim_moisture: Option<f64>,
}

/// `surrogate` subcommands.
#[derive(Subcommand)]
pub enum SurrogateCmd {
    /// Fits a surrogate from a plan (source, factor ranges) and writes it.
    Fit {
        /// The plan (TOML).
        plan: PathBuf,
        /// Output surrogate file.
        #[arg(long, short)]
        out: PathBuf,
        /// Print the surrogate as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// `campaign` subcommands.
#[derive(Subcommand)]
pub enum CampaignCmd {
    /// Generates a campaign: the surrogate's prediction plus one hidden effect plus field noise,
    /// through firmware, virtual bus, logger and ingest. The answer key goes to hidden.json.
    Generate {
        /// Output directory.
        #[arg(long, short)]
        out: PathBuf,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Hidden effect: a library name, `none`, or `random` (drawn from the seed).
        #[arg(long, default_value = "random")]
        effect: String,
        /// Its magnitude in the effect's unit (default: drawn from a realistic range).
        #[arg(long)]
        magnitude: Option<f64>,
        /// Runs.
        #[arg(long, default_value_t = 6)]
        runs: usize,
        /// Seconds per run.
        #[arg(long, default_value_t = 30.0)]
        duration: f64,
        /// Surrogate file (default: the bundled one).
        #[arg(long)]
        surrogate: Option<PathBuf>,
        /// Amplitude, N, of an effect outside the library (draft varying along the track with a
        /// 6 m period); for testing what the diagnosis says about it.
        #[arg(long, default_value_t = 0.0)]
        unmodelled_n: f64,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Parses `--effect`: a name, `none`, or `random` (from the seed, `none` among the choices).
pub fn effect_choice(s: &str, seed: u64) -> Result<Option<Effect>> {
    match s {
        "none" => Ok(None),
        "random" => {
            let mut rng = shovel_sim::generate::Rng::new(seed.wrapping_mul(0x2545_f491_4f6c_dd1d));
            let k = (rng.uniform() * (Effect::ALL.len() + 1) as f64) as usize;
            Ok(Effect::ALL.get(k).copied())
        }
        other => Ok(Some(other.parse().map_err(anyhow::Error::msg)?)),
    }
}

/// Per-sample conditions (speed, depth, moisture) of a run; `moisture`: `None` logged,
/// `Some(m)` fixed.
pub fn run_points(c: &RunConditions, moisture: Option<f64>) -> Result<Vec<[f64; 3]>> {
    (0..c.time.len())
        .map(|i| {
            let m = moisture.unwrap_or(c.moisture_pct_wet[i]);
            if !m.is_finite() {
                bail!(
                    "run `{}` has no moisture readings; give --moisture (a value or `set`)",
                    c.run_id
                );
            }
            Ok([c.speed[i], c.depth[i], m])
        })
        .collect()
}

#[derive(Serialize)]
struct PredictSummary {
    run: String,
    file: String,
    samples: usize,
    mean_predicted_n: f64,
    /// 95 % prediction interval of the source's mean draft over the run (surrogates with runs).
    mean_predicted_interval_n: Option<(f64, f64)>,
    mean_measured_n: Option<f64>,
    outside_ranges: Vec<String>,
}

/// Writes the per-sample prediction CSV; the interval columns are empty for a surrogate without
/// stored runs.
fn write_prediction(c: &RunConditions, s: &Surrogate, points: &[[f64; 3]], pred: &[f64], path: &Path) -> Result<()> {
    let mut text = String::from(
        "time,speed_m_per_s,depth_m,moisture_pct_wet,predicted_draft_n,predicted_low_n,predicted_high_n,measured_draft_n\n",
    );
    let opt = |v: Option<f64>| {
        v.filter(|v| v.is_finite())
            .map(|v| format!("{v:.2}"))
            .unwrap_or_default()
    };
    for (i, p) in pred.iter().enumerate() {
        let band = s.interval(&points[i..=i]);
        let _ = writeln!(
            text,
            "{:.4},{:.4},{:.4},{:.3},{:.2},{},{},{}",
            c.time[i],
            c.speed[i],
            c.depth[i],
            c.moisture_pct_wet[i],
            p,
            opt(band.map(|b| b.0)),
            opt(band.map(|b| b.1)),
            opt(c.draft.get(i).copied())
        );
    }
    crate::fsutil::write_atomic(path, text.as_bytes())
}

fn load_runs(campaign: &Path, wanted: &[String]) -> Result<Vec<RunConditions>> {
    let ids = if wanted.is_empty() {
        conditions::runs(campaign)?
    } else {
        wanted.to_vec()
    };
    ids.iter().map(|id| conditions::read(campaign, id)).collect()
}

/// Runs an analysis command.
pub async fn run(cmd: FieldCmd) -> Result<()> {
    match cmd {
        FieldCmd::Surrogate {
            cmd: SurrogateCmd::Fit { plan, out, json },
        } => {
            let command = format!("shovel surrogate fit {} --out {}", plan.display(), out.display());
            // A DEM source's runs are stored beside the output until the fit is saved. (The store
            // does not know the engine's build: after changing the engine, delete it.)
            let store = out.with_extension("runs.h5");
            let s = crate::surrogate::run_plan(&plan, &command, Some(&store))?;
            s.save(&out)?;
            if s.provenance.source.starts_with("dem:") && store.exists() {
                if let Err(e) = std::fs::remove_file(&store) {
                    eprintln!("warning: {}: cannot remove the run store: {e}", store.display());
                }
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                println!(
                    "surrogate: {} runs of {}, R² {:.4}, predicted R² {:.4}, largest residual {:.1} N → {}",
                    s.fit.runs,
                    s.provenance.source,
                    s.fit.r2,
                    s.fit.pred_r2,
                    s.fit.max_abs_residual_n,
                    out.display()
                );
            }
        }
        FieldCmd::Predict {
            input,
            run,
            surrogate,
            moisture,
            out,
            json,
        } => {
            let s = surrogate_from(&surrogate)?;
            let fixed = match moisture.as_deref() {
                None => None,
                Some("set") => Some(s.calibrated_moisture_pct_wet),
                Some(v) => Some(
                    v.parse::<f64>()
                        .with_context(|| format!("--moisture `{v}`: a number or `set`"))?,
                ),
            };
            let is_csv = input.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
            let runs = if is_csv {
                vec![conditions::read_csv(&input, [None, None, fixed])?]
            } else {
                load_runs(&input, &run)?
            };
            let mut summary = Vec::new();
            for c in &runs {
                let points = run_points(c, fixed)?;
                let pred: Vec<f64> = points.iter().map(|p| s.predict(p[0], p[1], p[2])).collect();
                let path = if runs.len() == 1 {
                    out.clone()
                } else {
                    out.join(format!("{}.csv", c.run_id))
                };
                if runs.len() > 1 {
                    std::fs::create_dir_all(&out)?;
                }
                write_prediction(c, &s, &points, &pred, &path)?;
                let mut outside: Vec<String> = Vec::new();
                for p in &points {
                    for f in s.outside(*p) {
                        if !outside.iter().any(|o| o == f) {
                            outside.push(f.to_string());
                        }
                    }
                }
                let finite: Vec<f64> = c.draft.iter().copied().filter(|v| v.is_finite()).collect();
                summary.push(PredictSummary {
                    run: c.run_id.clone(),
                    file: path.display().to_string(),
                    samples: pred.len(),
                    mean_predicted_n: pred.iter().sum::<f64>() / pred.len().max(1) as f64,
                    mean_predicted_interval_n: s.interval(&points),
                    mean_measured_n: (!finite.is_empty()).then(|| finite.iter().sum::<f64>() / finite.len() as f64),
                    outside_ranges: outside,
                });
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                for p in &summary {
                    println!(
                        "predict: run {}: {} samples, mean predicted {:.1} N{} → {}{}",
                        p.run,
                        p.samples,
                        p.mean_predicted_n,
                        p.mean_predicted_interval_n
                            .map(|(lo, hi)| format!(" (95 % prediction interval {lo:.1} … {hi:.1} N)"))
                            .unwrap_or_default(),
                        p.file,
                        if p.outside_ranges.is_empty() {
                            String::new()
                        } else {
                            format!(" (extrapolated in {})", p.outside_ranges.join(", "))
                        }
                    );
                }
            }
        }
        FieldCmd::Compare { on, out, json } => {
            let s = surrogate_from(&on.surrogate)?;
            let m = on.sim_moisture.unwrap_or(s.calibrated_moisture_pct_wet);
            let runs = load_runs(&on.campaign, &on.run)?;
            let r = crate::diagreport::compare_runs(&runs, &s, m, &out)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r.comparisons)?);
            } else {
                for c in &r.comparisons {
                    println!("compare: {}", crate::diagreport::headline(c));
                }
                println!("report: {}", r.report.display());
            }
        }
        FieldCmd::Diagnose { on, out, json } => {
            let s = surrogate_from(&on.surrogate)?;
            let opts = crate::diagnose::Options {
                sim_moisture_pct_wet: on.sim_moisture,
                runs: on.run,
                ..Default::default()
            };
            let d = crate::diagnose::diagnose(&on.campaign, &s, &opts)?;
            let report = crate::diagreport::write_diagnosis(&d, &out)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&d)?);
            } else {
                println!("diagnose: {}", d.verdict.summary);
                println!("report: {}", report.display());
            }
        }
        FieldCmd::Campaign {
            cmd:
                CampaignCmd::Generate {
                    out,
                    seed,
                    effect,
                    magnitude,
                    runs,
                    duration,
                    surrogate,
                    unmodelled_n,
                    json,
                },
        } => {
            let s = surrogate_from(&surrogate)?;
            let opts = crate::campaign::Options {
                seed,
                effect: effect_choice(&effect, seed)?,
                magnitude,
                runs,
                duration_s: duration,
                unmodelled_n,
                ..Default::default()
            };
            let g = crate::campaign::generate(&s, &opts, &out).await?;
            if json {
                println!("{}", serde_json::to_string_pretty(&g)?);
            } else {
                println!(
                    "campaign: {} runs → {} (answer key in hidden.json)",
                    g.runs.len(),
                    g.campaign
                );
            }
        }
    }
    Ok(())
}
