//! `shovel campaign generate`: synthetic measured campaigns for testing the diagnosis. The draft
//! is the surrogate's prediction along a run whose conditions vary (speed wandering about its
//! set-point, depth and moisture varying along the track, the shank warming up), plus one hidden
//! effect of the library with a random realistic magnitude, plus field noise: soil heterogeneity,
//! clod impacts, sensor noise and impact spikes. Each run then goes through the real chain — the
//! firmware node on the rig (instrumental effects enter there, as a miscalibrated shank), the
//! tractor's GBSD messages, the virtual CAN bus, the logger, the run sheet and ingest — into HDF5.

use crate::bus::{vbus, BusSpec};
use crate::effects::{density_factor, Effect, NOMINAL_DENSITY};
use crate::logger::{self, LogOptions};
use crate::simulate::{self, SimOptions};
use crate::surrogate::Surrogate;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use shovel_hil::rig::ShankModel;
use shovel_sim::generate::Rng;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What to generate.
#[derive(Clone, Debug)]
pub struct Options {
    /// Seed: the same seed gives the same campaign.
    pub seed: u64,
    /// The hidden effect: `None` for none.
    pub effect: Option<Effect>,
    /// Its magnitude in the effect's unit (`None`: drawn at random from a realistic range).
    pub magnitude: Option<f64>,
    /// Runs in the campaign.
    pub runs: usize,
    /// Duration of each run, s.
    pub duration_s: f64,
    /// Replay speed of the simulated unit (device seconds per wall second).
    pub speed: f64,
    /// Moisture of the field where no moisture effect is hidden, % wet basis (default: the
    /// surrogate's calibrated set, so the plain simulation is right).
    pub field_moisture_pct_wet: Option<f64>,
    /// Amplitude, N, of an effect outside the library: draft rising and falling along the track
    /// with a 6 m period (wheel-traffic compaction). 0 for none; for testing what the diagnosis
    /// says about a residual it cannot explain.
    pub unmodelled_n: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            seed: 1,
            effect: None,
            magnitude: None,
            runs: 6,
            duration_s: 30.0,
            speed: 2000.0,
            field_moisture_pct_wet: None,
            unmodelled_n: 0.0,
        }
    }
}

/// What was hidden (the answer key).
#[derive(Clone, Debug, Serialize)]
pub struct Hidden {
    /// Effect name or `none`.
    pub effect: String,
    /// Magnitude in `unit` (0 for none). For `moisture`, the mean departure of the true moisture from
    /// the calibrated set over the runs.
    pub magnitude: f64,
    /// Unit.
    pub unit: String,
    /// Resonance frequency of a vibration, Hz.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frequency_hz: Option<f64>,
    /// Seed.
    pub seed: u64,
}

/// A generated campaign.
#[derive(Clone, Debug, Serialize)]
pub struct Generated {
    /// The campaign file.
    pub campaign: String,
    /// The answer key (also written as `hidden.json` beside the campaign).
    pub hidden: Hidden,
    /// Run ids.
    pub runs: Vec<String>,
}

const TRACE_RATE_HZ: f64 = 500.0;
/// Most runs in one generated campaign.
const MAX_RUNS: usize = 100;
/// Longest generated run, s (an hour of field logging).
const MAX_RUN_S: f64 = 3600.0;

/// A realistic magnitude range for each effect (the sign is drawn separately where both occur).
fn magnitude_range(e: Effect) -> (f64, f64, bool) {
    match e {
        Effect::Speed => (1500.0, 4000.0, false),
        Effect::Depth => (0.012, 0.03, true),
        Effect::Moisture => (1.0, 3.0, true),
        Effect::DensityGradient => (600.0, 2000.0, false),
        Effect::ThermalDrift => (8.0, 25.0, true),
        Effect::GainError => (3.0, 8.0, true),
        Effect::Vibration => (40.0, 150.0, false),
        Effect::TimeOffset => (0.25, 1.0, true),
    }
}

/// How a campaign is sized to its surrogate. The set-points, variations and magnitudes above are
/// those of the bundled analytic surrogate (0.1–0.7 m/s, 0.08–0.25 m, about 1 kN at the middle);
/// for another surrogate they follow its ranges, and whatever is in newtons follows its draft at
/// the middle of the set-points — so the bundled surrogate gets exactly the factors 1.
#[derive(Clone, Copy, Debug)]
struct Scale {
    /// First speed set-point and the span to the last (m/s).
    speed: (f64, f64),
    /// First depth set-point and the span to the last (m).
    depth: (f64, f64),
    /// Middle speed set-point over the bundled surrogate's.
    k_speed: f64,
    /// Depth span over the bundled surrogate's (depth undulations, depth offsets).
    k_depth: f64,
    /// Draft at the middle of the set-points over the bundled surrogate's (forces in N).
    k_force: f64,
}

impl Scale {
    fn of(s: &Surrogate, reference: &Surrogate) -> Result<Scale> {
        let span = |s: &Surrogate, k: usize| s.factors[k].high - s.factors[k].low;
        // Speed set-points over the middle two thirds of the range, depth over 3/17–13/17 of it
        // (0.2–0.6 m/s and 0.11–0.21 m on the bundled surrogate).
        let set_points = |s: &Surrogate| {
            let (v, d) = (span(s, 0), span(s, 1));
            (
                (s.factors[0].low + v / 6.0, v * (2.0 / 3.0)),
                (s.factors[1].low + d * (3.0 / 17.0), d * (10.0 / 17.0)),
            )
        };
        let mid_speed = |s: &Surrogate| {
            let (v, _) = set_points(s);
            v.0 + 0.5 * v.1
        };
        let middle = |s: &Surrogate| {
            let (_, d) = set_points(s);
            s.predict(mid_speed(s), d.0 + 0.5 * d.1, s.calibrated_moisture_pct_wet)
        };
        let (speed, depth) = set_points(s);
        let k_force = middle(s) / middle(reference);
        if !(k_force.is_finite() && k_force > 0.0) {
            bail!(
                "the surrogate predicts {} N at the middle of its set-points: no campaign to size to it",
                middle(s)
            );
        }
        Ok(Scale {
            speed,
            depth,
            k_speed: mid_speed(s) / mid_speed(reference),
            k_depth: span(s, 1) / span(reference, 1),
            k_force,
        })
    }

    /// The factor on an effect's magnitude range, in its unit.
    fn magnitude(&self, e: Effect) -> f64 {
        match e {
            // c·v² in N at speeds k_speed times the reference's.
            Effect::Speed => self.k_force / (self.k_speed * self.k_speed),
            Effect::Depth => self.k_depth,
            // The same relative density change over depths k_depth times the reference's.
            Effect::DensityGradient => 1.0 / self.k_depth,
            Effect::ThermalDrift | Effect::Vibration => self.k_force,
            Effect::Moisture | Effect::GainError | Effect::TimeOffset => 1.0,
        }
    }
}

/// An Ornstein–Uhlenbeck path with unit variance and correlation time `tau`, at step `dt`.
fn ou(rng: &mut Rng, n: usize, dt: f64, tau: f64) -> Vec<f64> {
    let a = (-dt / tau).exp();
    let b = (1.0 - a * a).sqrt();
    let mut x = rng.normal();
    (0..n)
        .map(|_| {
            x = a * x + b * rng.normal();
            x
        })
        .collect()
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// One run's synthetic truth: the trace CSV and run sheet text.
struct RunText {
    csv: String,
    sheet: String,
    /// Mean true moisture departure over the run's steady part, %.
    moisture_dep: f64,
}

#[allow(clippy::too_many_arguments)]
fn make_run(
    rng: &mut Rng,
    s: &Surrogate,
    scale: &Scale,
    run_id: &str,
    speed_sp: f64,
    depth_sp: f64,
    effect: Option<Effect>,
    mag: f64,
    freq: f64,
    duration: f64,
    m_field: f64,
    m_offset: f64,
    unmodelled_n: f64,
) -> RunText {
    let dt = 1.0 / TRACE_RATE_HZ;
    let n = (duration * TRACE_RATE_HZ).round() as usize + 1;
    let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
    // Speed wanders ±8 % about the set-point (2 s correlation); position integrates it.
    let wander = ou(rng, n, dt, 2.0);
    let v: Vec<f64> = wander.iter().map(|w| (speed_sp * (1.0 + 0.08 * w)).max(0.05)).collect();
    let mut x = vec![0.0; n];
    for i in 1..n {
        x[i] = x[i - 1] + 0.5 * (v[i] + v[i - 1]) * dt;
    }
    let x_end = x[n - 1];
    // Depth along the track: two undulations (2.5–6 m wavelength, 6–12 mm).
    let waves: Vec<(f64, f64, f64)> = (0..2)
        .map(|_| {
            (
                scale.k_depth * (0.006 + 0.006 * rng.uniform()),
                2.5 + 3.5 * rng.uniform(),
                std::f64::consts::TAU * rng.uniform(),
            )
        })
        .collect();
    let depth_at = |x: f64| {
        depth_sp
            + waves
                .iter()
                .map(|(a, l, p)| a * (std::f64::consts::TAU * x / l + p).sin())
                .sum::<f64>()
    };
    // Moisture along the track: the calibrated set, or for a hidden moisture effect an offset with a
    // gradient of up to ±1 % over the run.
    let grad = if effect == Some(Effect::Moisture) {
        (2.0 * rng.uniform() - 1.0) / x_end.max(1.0)
    } else {
        0.0
    };
    let moist_at = |x: f64| m_field + m_offset + grad * (x - 0.5 * x_end);
    // The shank warms up as it digs.
    let t_amb = 12.0 + 18.0 * rng.uniform();
    let warm = 4.0 + 6.0 * rng.uniform();
    let temp_at = |t: f64| t_amb + warm * (1.0 - (-t / 20.0).exp());
    let tau = if effect == Some(Effect::TimeOffset) { mag } else { 0.0 };
    let d_off = if effect == Some(Effect::Depth) { mag } else { 0.0 };
    let grad_rho = if effect == Some(Effect::DensityGradient) {
        mag
    } else {
        0.0
    };
    let c_v = if effect == Some(Effect::Speed) { mag } else { 0.0 };
    // Soil heterogeneity along the track: 1.5 % RMS, 0.4 m correlation.
    let het = ou(rng, n, dt * speed_sp, 0.4);
    let interp_t = |arr: &[f64], tq: f64| crate::conditions::interp(&t, arr, tq);
    let mut draft = vec![0.0; n];
    let mut level = vec![0.0; n];
    for i in 0..n {
        // The force answers to the conditions τ earlier (a lag between force and covariates).
        let tq = t[i] - tau;
        let (vq, xq) = (interp_t(&v, tq), interp_t(&x, tq));
        let d = depth_at(xq) + d_off;
        let mut f = s.predict(vq, d, moist_at(xq)) * density_factor(grad_rho, d, NOMINAL_DENSITY) + c_v * vq * vq;
        f *= 1.0 + 0.015 * het[i];
        f += unmodelled_n * (std::f64::consts::TAU * xq / 6.0).sin();
        // Entering and leaving the soil over 1.5 s.
        f *= smoothstep(t[i] / 1.5) * smoothstep((duration - t[i]) / 1.5);
        level[i] = f;
        draft[i] = f;
    }
    let mean_level = level.iter().sum::<f64>() / n as f64;
    // The clods below add 3/s × 8 % × 40 ms = 0.96 % of the level on average; the soil's mean draft is
    // the prediction, so that much is taken off the level.
    for (d, l) in draft.iter_mut().zip(&level) {
        *d -= 0.0096 * mean_level * smoothstep(l / mean_level.max(1.0));
    }
    // Clod impacts: Poisson, 3 per second, exponential sizes (mean 8 % of the level), 40 ms decay.
    let mut clod = vec![0.0; n];
    let mut ring = vec![0.0; n];
    let (omega, zeta): (f64, f64) = (std::f64::consts::TAU * freq, 0.03);
    let mut i = 0usize;
    loop {
        let gap = -(1.0 - rng.uniform()).ln() / 3.0;
        i += (gap / dt).round() as usize + 1;
        if i >= n {
            break;
        }
        let a = -(1.0 - rng.uniform()).ln() * 0.08 * mean_level;
        for k in i..n.min(i + (0.4 / dt) as usize) {
            let tt = (k - i) as f64 * dt;
            clod[k] += a * smoothstep(level[k] / mean_level.max(1.0)) * (-tt / 0.04).exp();
            if effect == Some(Effect::Vibration) {
                let wd = omega * (1.0 - zeta * zeta).sqrt();
                ring[k] += a * (-zeta * omega * tt).exp() * (wd * tt).sin();
            }
        }
    }
    if effect == Some(Effect::Vibration) {
        let rms = (ring.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
        let k = if rms > 0.0 { mag / rms } else { 0.0 };
        ring.iter_mut().for_each(|r| *r *= k);
    }
    let mut csv = String::with_capacity(n * 48);
    csv.push_str("time,draft_force,vertical_force,lateral_force,bridge_temp,ground_speed\n");
    for i in 0..n {
        let kf = scale.k_force;
        let mut f = draft[i] + clod[i] + ring[i] + kf * 20.0 * rng.normal();
        // Impact spikes: isolated 2 ms pulses, 0.3 per second.
        if rng.uniform() < 0.3 * dt {
            f += (if rng.uniform() < 0.5 { -1.0 } else { 1.0 }) * kf * (600.0 + 600.0 * rng.uniform());
        }
        let vert = -0.35 * (draft[i] + clod[i]) + kf * 15.0 * rng.normal();
        let lat = 0.05 * draft[i] * (0.7 * t[i]).sin() + kf * 10.0 * rng.normal();
        let _ = writeln!(
            csv,
            "{:.4},{:.2},{:.2},{:.2},{:.3},{:.4}",
            t[i],
            f,
            vert,
            lat,
            temp_at(t[i]),
            v[i]
        );
    }
    // The run sheet: set-points, depth read every 0.5 m (±1 mm), three oven moisture samples
    // (±0.15 %), two cores at 50 and 200 mm at both ends of the track (±10 kg/m³).
    let mut sheet = format!(
        "run_id = \"{run_id}\"\nsite = \"synthetic campaign\"\ndate = \"2026-09-12\"\noperator = \"generator\"\n\
         tool = \"digging shovel\"\ndepth_setpoint_m = {depth_sp:.4}\nspeed_m_per_s = {speed_sp:.4}\n\
         notes = \"generated by shovel campaign generate; not a measurement\"\n"
    );
    let mut p = 0.0;
    while p <= x_end {
        let _ = write!(
            sheet,
            "\n[[depth]]\nposition_m = {p:.2}\ndepth_m = {:.4}\nmethod = \"profile-meter\"\n",
            depth_at(p) + 0.001 * rng.normal()
        );
        p += 0.5;
    }
    for p in [0.0, 0.5 * x_end, x_end] {
        let _ = write!(
            sheet,
            "\n[[moisture]]\nposition_m = {p:.2}\nvalue_pct = {:.3}\nbasis = \"wet\"\nmethod = \"oven-105C-8h\"\ndepth_m = {depth_sp:.3}\n",
            moist_at(p) + 0.15 * rng.normal()
        );
    }
    for p in [0.0, x_end] {
        for z in [0.05, 0.2] {
            let _ = write!(
                sheet,
                "\n[[bulk_density]]\nposition_m = {p:.2}\ndepth_m = {z}\nvalue_kg_per_m3 = {:.1}\nmethod = \"core-100cm3\"\n",
                NOMINAL_DENSITY + grad_rho * z + 10.0 * rng.normal()
            );
        }
    }
    // Moisture departure over the steady part (what the diagnosis sees).
    let steady: Vec<f64> = (0..n)
        .filter(|&i| t[i] > 2.0 && t[i] < duration - 2.0)
        .map(|i| moist_at(x[i]) - m_field)
        .collect();
    RunText {
        csv,
        sheet,
        moisture_dep: steady.iter().sum::<f64>() / steady.len().max(1) as f64,
    }
}

/// The shank a hidden instrumental effect gives the unit (its calibration stays the factory one).
fn shank_for(effect: Option<Effect>, mag: f64) -> Option<ShankModel> {
    let nominal = ShankModel::default();
    let mut s = nominal;
    match effect {
        Some(Effect::GainError) => s.mv_per_v_per_n[0] *= 1.0 + (mag / 100.0) as f32,
        // c N/K of drift is c · sensitivity of extra zero tempco.
        Some(Effect::ThermalDrift) => s.tempco_mv_per_v_per_c[0] += (mag as f32) * nominal.mv_per_v_per_n[0],
        _ => return None,
    }
    Some(s)
}

/// Generates a campaign in `dir` (created; an existing campaign there is replaced), sized to the
/// surrogate's ranges and draft (`Scale`).
pub async fn generate(s: &Surrogate, opts: &Options, dir: &Path) -> Result<Generated> {
    if !(1..=MAX_RUNS).contains(&opts.runs) || !(8.0..=MAX_RUN_S).contains(&opts.duration_s) {
        bail!(
            "{} runs of {} s: a campaign holds 1–{MAX_RUNS} runs of 8–{MAX_RUN_S} s",
            opts.runs,
            opts.duration_s
        );
    }
    crate::replay::check_speed(opts.speed)?;
    if opts.magnitude.is_some_and(|m| !m.is_finite()) {
        bail!("effect magnitude {:?}: expected a finite number", opts.magnitude);
    }
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    // The answer key goes first, so a generation that fails part way leaves none beside a
    // campaign it does not describe.
    let key = dir.join("hidden.json");
    if key.exists() {
        std::fs::remove_file(&key).with_context(|| format!("{}: cannot remove", key.display()))?;
    }
    let mut rng = Rng::new(opts.seed ^ 0x5348_4f56_454c);
    let scale = Scale::of(s, &crate::fieldcli::bundled_surrogate()?)?;
    let (mag, freq) = match opts.effect {
        None => (0.0, 0.0),
        Some(e) => {
            let (lo, hi, signed) = magnitude_range(e);
            let (lo, hi) = (lo * scale.magnitude(e), hi * scale.magnitude(e));
            let m = opts.magnitude.unwrap_or_else(|| {
                let m = lo + (hi - lo) * rng.uniform();
                if signed && rng.uniform() < 0.5 {
                    -m
                } else {
                    m
                }
            });
            (m, 12.0 + 23.0 * rng.uniform())
        }
    };
    let m_field = opts.field_moisture_pct_wet.unwrap_or(s.calibrated_moisture_pct_wet);
    let campaign = dir.join("campaign.h5");
    let _ = std::fs::remove_file(&campaign);
    // Set-points spread over the surrogate's ranges, in shuffled pairings so speed and depth are
    // not confounded.
    let r = opts.runs;
    let mut order: Vec<usize> = (0..r).collect();
    for i in (1..r).rev() {
        let j = (rng.uniform() * (i + 1) as f64) as usize;
        order.swap(i, j.min(i));
    }
    let frac = |k: usize| if r > 1 { k as f64 / (r - 1) as f64 } else { 0.5 };
    let (addr, _stats) = vbus::spawn_hub("127.0.0.1:0").await?;
    let bus = BusSpec::Vbus {
        addr: addr.to_string(),
        channel: "can0".into(),
    };
    let mut ids = Vec::new();
    let mut dep_sum = 0.0;
    for (k, &slot) in order.iter().enumerate() {
        let run_id = format!("run-{:02}", k + 1);
        let speed_sp = scale.speed.0 + scale.speed.1 * frac(k);
        let depth_sp = scale.depth.0 + scale.depth.1 * frac(slot);
        // Moisture offset of this run about the campaign's hidden departure (±0.5 %).
        let m_off = if opts.effect == Some(Effect::Moisture) {
            mag + 0.5 * (2.0 * rng.uniform() - 1.0)
        } else {
            0.0
        };
        let text = make_run(
            &mut rng,
            s,
            &scale,
            &run_id,
            speed_sp,
            depth_sp,
            opts.effect,
            mag,
            freq,
            opts.duration_s,
            m_field,
            m_off,
            opts.unmodelled_n,
        );
        dep_sum += text.moisture_dep;
        let trace = dir.join(format!("{run_id}.csv"));
        let template = dir.join(format!("{run_id}-sheet.toml"));
        crate::fsutil::write_atomic(&trace, text.csv.as_bytes())?;
        crate::fsutil::write_atomic(&template, text.sheet.as_bytes())?;
        let log = dir.join(format!("{run_id}.log"));
        let log_opts = LogOptions {
            bus: bus.clone(),
            out: log.clone(),
            iface: "can0".into(),
            sheet_template: Some(template),
            run_id: Some(run_id.clone()),
            duration: Some(Duration::from_secs(600)),
            max_frames: None,
            until_run_end: true,
            live: false,
            force: true,
        };
        let logger = tokio::spawn(async move { logger::run(&log_opts).await });
        tokio::time::sleep(Duration::from_millis(30)).await;
        let sim_opts = SimOptions {
            bus: bus.clone(),
            trace: trace.clone(),
            speed: opts.speed,
            autostart: true,
            linger: Duration::from_millis(20),
            flash: None,
            drop_every: 0,
            shank_truth: shank_for(opts.effect, mag),
        };
        let unit = tokio::spawn(async move { simulate::run(&sim_opts).await });
        let (logged, unit) = logger::beside_unit(logger, unit)
            .await
            .with_context(|| format!("logging {run_id}"))?;
        if let Some(unit) = unit {
            unit.await.context("unit task")??;
        }
        let sheet: PathBuf = logged.sheet.context("the logger wrote no run sheet")?.into();
        crate::ingest::ingest(&log, &sheet, &campaign, true).with_context(|| format!("ingesting {run_id}"))?;
        ids.push(run_id);
    }
    let hidden = Hidden {
        effect: opts.effect.map_or("none".into(), |e| e.name().into()),
        magnitude: match opts.effect {
            Some(Effect::Moisture) => dep_sum / r as f64,
            _ => mag,
        },
        unit: opts.effect.map_or(String::new(), |e| e.unit().into()),
        frequency_hz: (opts.effect == Some(Effect::Vibration)).then_some(freq),
        seed: opts.seed,
    };
    crate::fsutil::write_atomic(&key, serde_json::to_string_pretty(&hidden)?.as_bytes())?;
    Ok(Generated {
        campaign: campaign.display().to_string(),
        hidden,
        runs: ids,
    })
}
