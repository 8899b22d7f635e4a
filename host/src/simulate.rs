//! `shovel daq simulate`: the firmware node (from `shovel-hil`) on a bus, its bridges driven by a
//! force trace. The node runs on its own thread in device time, paced against the wall clock; the
//! bus side runs on the async runtime.

use crate::bus::{AnyBus, BusSpec, CanBus};
use crate::frame::CanFrame;
use anyhow::{Context, Result};
use shovel_firmware::node::NodeConfig;
use shovel_firmware::protocol::{CommandCode, NodeState};
use shovel_hil::flash::VecFlash;
use shovel_hil::rig::{Load, Rig, ShankModel, FLASH_SIZE};
use std::path::PathBuf;
use std::sync::mpsc as stdmpsc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// Options of a simulated unit.
#[derive(Clone, Debug)]
pub struct SimOptions {
    /// The bus.
    pub bus: BusSpec,
    /// Force trace CSV.
    pub trace: PathBuf,
    /// Trace speed (1 = real time).
    pub speed: f64,
    /// Start a run at once.
    pub autostart: bool,
    /// Keep serving (uploads, commands) this long after the run.
    pub linger: Duration,
    /// Flash image to load and save.
    pub flash: Option<PathBuf>,
    /// Drop every Nth frame on the way to the bus (0 = none).
    pub drop_every: u64,
    /// The shank as it really is when it differs from its calibration record (which stays the
    /// factory calibration of [`ShankModel::default`]): a unit with a span or zero-tempco error.
    pub shank_truth: Option<ShankModel>,
}

/// What the simulated unit did.
#[derive(Clone, Debug)]
pub struct SimReport {
    /// Run number recorded.
    pub run: u16,
    /// Samples in the run.
    pub samples: u32,
    /// Frames put on the bus.
    pub frames_sent: u64,
}

/// The trace as loads at its own sample times.
pub struct Trace {
    /// Times, s from the start.
    pub time: Vec<f64>,
    /// Loads.
    pub loads: Vec<Load>,
    /// The tractor's ground speed, m/s, when the trace has a `ground_speed` column: the rig's
    /// tractor then broadcasts it as ISO 11783-7 GBSD every 100 ms.
    pub ground_speed: Option<Vec<f64>>,
}

impl Trace {
    /// Reads a CSV with `time`, `draft_force`, `vertical_force`, `lateral_force`, `bridge_temp`
    /// (missing force columns are zero, missing temperature 20 °C).
    pub fn load(path: &std::path::Path) -> Result<Trace> {
        let t = crate::ingest::read_csv(path)?;
        let time = t
            .extra
            .iter()
            .find(|(n, _)| n == "__time")
            .map(|(_, v)| v.clone())
            .context("trace without time")?;
        let ground_speed = t
            .extra
            .iter()
            .find(|(n, _)| n == "ground_speed")
            .map(|(_, v)| v.clone());
        let z = |x: f64, d: f64| if x.is_finite() { x as f32 } else { d as f32 };
        let loads = t
            .run
            .samples
            .iter()
            .map(|s| Load {
                draft: z(s.draft, 0.0),
                vertical: z(s.vertical, 0.0),
                lateral: z(s.lateral, 0.0),
                temp_c: z(s.temp, 20.0),
            })
            .collect();
        Ok(Trace {
            time,
            loads,
            ground_speed,
        })
    }

    /// Load at time `t` (linear interpolation, held at the ends).
    pub fn at(&self, t: f64) -> Load {
        let i = self.time.partition_point(|&x| x <= t);
        if i == 0 {
            return self.loads[0];
        }
        if i >= self.time.len() {
            return self.loads[self.loads.len() - 1];
        }
        let (t0, t1) = (self.time[i - 1], self.time[i]);
        let w = ((t - t0) / (t1 - t0)) as f32;
        let (a, b) = (self.loads[i - 1], self.loads[i]);
        let l = |x: f32, y: f32| x + (y - x) * w;
        Load {
            draft: l(a.draft, b.draft),
            vertical: l(a.vertical, b.vertical),
            lateral: l(a.lateral, b.lateral),
            temp_c: l(a.temp_c, b.temp_c),
        }
    }

    /// Ground speed at `t` (linear interpolation, held at the ends), if the trace has it.
    pub fn speed_at(&self, t: f64) -> Option<f64> {
        let v = self.ground_speed.as_ref()?;
        Some(crate::conditions::interp(&self.time, v, t))
    }

    /// Duration, s.
    pub fn duration(&self) -> f64 {
        self.time.last().copied().unwrap_or(0.0)
    }
}

/// Runs a simulated unit until its run is over and the linger time has passed.
pub async fn run(opts: &SimOptions) -> Result<SimReport> {
    crate::replay::check_speed(opts.speed)?;
    let trace = Trace::load(&opts.trace)?;
    let mut bus = AnyBus::open(&opts.bus).await?;
    let (out_tx, mut out_rx) = mpsc::unbounded_channel::<Vec<CanFrame>>();
    let (in_tx, in_rx) = stdmpsc::channel::<CanFrame>();
    let o = opts.clone();
    let node_thread = std::thread::spawn(move || node_loop(o, trace, out_tx, in_rx));
    let mut sent = 0u64;
    let mut n = 0u64;
    loop {
        tokio::select! {
            batch = out_rx.recv() => {
                let Some(batch) = batch else { break };
                for f in batch {
                    n += 1;
                    if opts.drop_every > 0 && n.is_multiple_of(opts.drop_every) {
                        continue;
                    }
                    bus.send(&f).await?;
                    sent += 1;
                }
            }
            r = bus.recv() => {
                let r = r?;
                let _ = in_tx.send(r.frame);
            }
        }
    }
    let (run, samples) = node_thread
        .join()
        .map_err(|_| anyhow::anyhow!("the node thread panicked"))??;
    Ok(SimReport {
        run,
        samples,
        frames_sent: sent,
    })
}

fn node_loop(
    opts: SimOptions,
    trace: Trace,
    out: mpsc::UnboundedSender<Vec<CanFrame>>,
    inbox: stdmpsc::Receiver<CanFrame>,
) -> Result<(u16, u32)> {
    let flash = match &opts.flash {
        Some(p) => VecFlash::load_or_new(p, FLASH_SIZE).with_context(|| format!("{}: flash image", p.display()))?,
        None => VecFlash::new(FLASH_SIZE),
    };
    let cfg = NodeConfig::default();
    let mut rig = match opts.shank_truth {
        Some(truth) => Rig::with_calibration(flash, truth, ShankModel::default().factory_calibration(), cfg),
        None => Rig::new(flash, ShankModel::default(), cfg),
    }
    .map_err(anyhow::Error::msg)?;
    // The tractor: GBSD every 100 ms of device time, distance integrated from the speed.
    let gbsd_every = u64::from(cfg.adc_rate_hz) / 10;
    let mut distance = 0.0;
    let per_tick = u64::from(cfg.decimation); // conversions per output sample
    let tick_s = 1.0 / f64::from(cfg.output_rate_hz());
    let wall0 = Instant::now();
    let unix0 = (crate::bus::now_ns() / 1_000_000_000) as u32;
    if opts.autostart {
        rig.node.command(CommandCode::Start, 0);
    }
    let mut conv = 0u64;
    let mut run_t0: Option<u64> = None; // conversion count when logging started
    let mut stopped_at: Option<Instant> = None;
    let mut batch = Vec::new();
    let mut wall_due = Duration::ZERO;
    loop {
        while let Ok(f) = inbox.try_recv() {
            if let Some(pf) = f.to_protocol() {
                rig.node.on_frame(&pf);
            }
        }
        let logging = rig.node.state() == NodeState::Logging;
        if logging && run_t0.is_none() {
            run_t0 = Some(conv);
        }
        for _ in 0..per_tick {
            let t_dev = conv as f64 / f64::from(cfg.adc_rate_hz);
            // The shovel is out of the soil until the run starts (so the tare sees no load), then the
            // trace plays from its beginning.
            let load = match run_t0 {
                Some(c0) if stopped_at.is_none() => trace.at((conv - c0) as f64 / f64::from(cfg.adc_rate_hz)),
                _ => Load {
                    temp_c: trace.loads[0].temp_c,
                    ..Load::default()
                },
            };
            let now_ms = (t_dev * 1000.0) as u64;
            if conv.is_multiple_of(gbsd_every) {
                let t_trace = run_t0.map_or(0.0, |c0| (conv - c0) as f64 / f64::from(cfg.adc_rate_hz));
                if let Some(v) = trace.speed_at(t_trace) {
                    batch.push(CanFrame::data_frame(
                        crate::isobus::gbsd_id(crate::isobus::TECU_ADDRESS),
                        true,
                        &crate::isobus::encode_gbsd(&crate::isobus::Gbsd {
                            speed_m_per_s: v,
                            distance_m: distance,
                            forward: true,
                        }),
                    ));
                    distance += v * 0.1;
                }
            }
            rig.step(&load, now_ms, unix0 + t_dev as u32, &mut |f| {
                batch.push(CanFrame::from(*f));
                true
            });
            conv += 1;
        }
        if !batch.is_empty() && out.send(std::mem::take(&mut batch)).is_err() {
            break;
        }
        if let Some(c0) = run_t0 {
            if stopped_at.is_none() && (conv - c0) as f64 / f64::from(cfg.adc_rate_hz) > trace.duration() {
                rig.node.command(CommandCode::Stop, 0);
                stopped_at = Some(Instant::now());
            }
        }
        if let Some(s) = stopped_at {
            let uploading = rig.node.state() == NodeState::Uploading;
            if s.elapsed() >= opts.linger && !uploading {
                // Send the final status so loggers see the run end.
                rig.idle(u64::MAX / 2, unix0, &mut |f| {
                    batch.push(CanFrame::from(*f));
                    true
                });
                let _ = out.send(std::mem::take(&mut batch));
                break;
            }
        }
        // Device time runs `speed` times faster than the wall clock (uploads always at full speed).
        let speed = if rig.node.state() == NodeState::Uploading {
            50.0
        } else {
            opts.speed
        };
        wall_due += Duration::from_secs_f64(tick_s / speed);
        let due = wall0 + wall_due;
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
    let (run, samples) = (rig.node.run(), rig.node.samples());
    if let Some(p) = &opts.flash {
        rig.node
            .into_flash()
            .save(p)
            .with_context(|| format!("{}: saving flash image", p.display()))?;
    }
    Ok((run, samples))
}
