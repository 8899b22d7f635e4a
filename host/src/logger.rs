//! `shovel log`: live capture from any bus to a candump log and a run sheet.
//!
//! Lines are buffered and written whole, at most every 100 ms (and before exit), so a `kill -9`
//! loses at most the last 100 ms and never leaves a torn line behind earlier ones.

use crate::bus::{AnyBus, BusSpec, CanBus};
use crate::candump;
use crate::decode::{RunDecoder, RunError};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use shovel_firmware::protocol::NodeState;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How often buffered lines are written to the file.
pub const FLUSH_EVERY: Duration = Duration::from_millis(100);

/// Options of a capture.
#[derive(Clone, Debug)]
pub struct LogOptions {
    /// The bus.
    pub bus: BusSpec,
    /// Output log file.
    pub out: PathBuf,
    /// Interface name written in the log.
    pub iface: String,
    /// Run sheet template to copy beside the log (run_id filled in); without one an empty sheet is
    /// written for the operator to complete.
    pub sheet_template: Option<PathBuf>,
    /// Run id to put in the sheet (default: from the unit's session and run numbers).
    pub run_id: Option<String>,
    /// Stop after this long.
    pub duration: Option<Duration>,
    /// Stop after this many frames.
    pub max_frames: Option<u64>,
    /// Stop when the unit reports it left the logging state.
    pub until_run_end: bool,
    /// Print a live status line on stderr.
    pub live: bool,
    /// Overwrite an existing log and run sheet (otherwise an existing log is an error, and an
    /// existing sheet, perhaps completed by the operator, is kept).
    pub force: bool,
}

/// What a capture recorded.
#[derive(Clone, Debug, Serialize)]
pub struct LogSummary {
    /// Log file.
    pub log: String,
    /// Run sheet written beside it.
    pub sheet: Option<String>,
    /// Frames written.
    pub frames: u64,
    /// Samples decoded.
    pub samples: usize,
    /// Link statistics so far.
    pub link: crate::decode::LinkStats,
    /// Wall time of the capture, s.
    pub seconds: f64,
}

struct Writer {
    file: std::fs::File,
    buf: String,
    last_flush: Instant,
}

impl Writer {
    fn flush(&mut self) -> Result<()> {
        if !self.buf.is_empty() {
            self.file.write_all(self.buf.as_bytes())?;
            self.buf.clear();
        }
        self.last_flush = Instant::now();
        Ok(())
    }
}

/// Runs a capture until a stop condition or Ctrl-C.
pub async fn run(opts: &LogOptions) -> Result<LogSummary> {
    if !opts.force && opts.out.exists() {
        bail!("{}: exists; pass --force to overwrite it", opts.out.display());
    }
    let mut bus = AnyBus::open(&opts.bus).await?;
    let mut open = std::fs::OpenOptions::new();
    open.write(true);
    if opts.force {
        open.create(true).truncate(true);
    } else {
        // Also refuses a file that appeared while the bus was opening.
        open.create_new(true);
    }
    let file = open
        .open(&opts.out)
        .with_context(|| format!("{}: cannot create", opts.out.display()))?;
    let mut w = Writer {
        file,
        buf: String::with_capacity(1 << 20),
        last_flush: Instant::now(),
    };
    let mut dec = RunDecoder::new();
    let start = Instant::now();
    let mut frames = 0u64;
    let mut seen_logging = false;
    let mut last_live = Instant::now();
    let mut frames_at_live = 0u64;
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut tick = tokio::time::interval(FLUSH_EVERY);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            biased;
            _ = &mut ctrl_c => break,
            _ = tick.tick() => {
                w.flush()?;
                if opts.duration.is_some_and(|d| start.elapsed() >= d) { break; }
            }
            r = bus.recv() => {
                let r = r?;
                candump::write_line(&mut w.buf, r.t_ns, &opts.iface, &r.frame, None);
                frames += 1;
                // A frame of ours that breaks the protocol is kept in the log; ingest reports it.
                if let Err(e @ RunError::NewRun { .. }) = dec.push(r.t_ns, &r.frame) {
                    // The live line follows the new run; ingest will refuse the log as it stands.
                    eprintln!("\nwarning: {}: frame {frames}: {e}", opts.out.display());
                    dec = RunDecoder::new();
                    seen_logging = false;
                    let _ = dec.push(r.t_ns, &r.frame);
                }
                if let Some(s) = dec.last_status {
                    if s.state == NodeState::Logging { seen_logging = true; }
                    if opts.until_run_end && seen_logging && s.state != NodeState::Logging { break; }
                }
                if w.last_flush.elapsed() >= FLUSH_EVERY { w.flush()?; }
                if opts.max_frames.is_some_and(|m| frames >= m) { break; }
            }
        }
        if opts.live && last_live.elapsed() >= Duration::from_millis(500) {
            let dt = last_live.elapsed().as_secs_f64();
            let (samples, _) = dec.samples();
            let draft = samples
                .iter()
                .rev()
                .find(|s| s.draft.is_finite())
                .map(|s| s.draft)
                .unwrap_or(f64::NAN);
            let st = &dec.stats;
            eprint!(
                "\r{:>8.0} frames/s  draft {:>9.1} N  samples {:>8}  lost {}  dup {}  reord {}   ",
                (frames - frames_at_live) as f64 / dt,
                draft,
                samples.len(),
                count_lost(samples),
                st.duplicated,
                st.reordered
            );
            last_live = Instant::now();
            frames_at_live = frames;
        }
    }
    w.flush()?;
    w.file.sync_all()?;
    if opts.live {
        eprintln!();
    }
    let run = dec.finish();
    let sheet = write_sheet(opts, &run.meta)?;
    Ok(LogSummary {
        log: opts.out.display().to_string(),
        sheet: sheet.map(|p| p.display().to_string()),
        frames,
        samples: run.samples.len(),
        link: run.stats,
        seconds: start.elapsed().as_secs_f64(),
    })
}

fn count_lost(samples: &[crate::decode::Sample]) -> usize {
    // The newest sample may still be waiting for its second frame.
    let settled = samples.len().saturating_sub(1);
    samples[..settled]
        .iter()
        .map(|s| usize::from(s.have & 1 == 0) + usize::from(s.have & 2 == 0))
        .sum()
}

/// The run sheet path beside a log: `field.log` → `field.toml`.
pub fn sheet_path(log: &Path) -> PathBuf {
    log.with_extension("toml")
}

fn write_sheet(opts: &LogOptions, meta: &crate::decode::UnitMeta) -> Result<Option<PathBuf>> {
    let id = opts.run_id.clone().or_else(|| match (meta.session, meta.run) {
        (Some(s), Some(r)) => Some(format!("s{s}-r{r}")),
        _ => None,
    });
    let path = sheet_path(&opts.out);
    if !opts.force && path.exists() {
        eprintln!("{}: exists, kept (pass --force to replace it)", path.display());
        return Ok(Some(path));
    }
    let text = match &opts.sheet_template {
        Some(tpl) => {
            let text = std::fs::read_to_string(tpl).with_context(|| format!("{}: cannot read", tpl.display()))?;
            let mut v: toml::Table = text.parse().with_context(|| format!("{}: not TOML", tpl.display()))?;
            if let Some(id) = id {
                v.insert("run_id".into(), toml::Value::String(id));
            }
            toml::to_string(&v)?
        }
        None => {
            // No template: a sheet for the operator to complete (site, moisture samples, …).
            let stem = opts
                .out
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "run".into());
            let date = crate::ingest::iso8601(crate::bus::now_ns());
            crate::runsheet::RunSheet::template(&id.unwrap_or(stem), &date[..10])
        }
    };
    crate::fsutil::write_atomic(&path, text.as_bytes())?;
    Ok(Some(path))
}

/// Awaits a logger spawned beside a unit on the same bus, failing at once with the unit's error
/// when the unit fails first (the logger would otherwise wait for a run end that never comes,
/// up to its duration). Returns the logger's result and, when the logger finished first, the
/// still-running unit (it may linger to serve uploads).
pub async fn beside_unit<U>(
    mut logger: tokio::task::JoinHandle<Result<LogSummary>>,
    mut unit: tokio::task::JoinHandle<Result<U>>,
) -> Result<(LogSummary, Option<tokio::task::JoinHandle<Result<U>>>)> {
    tokio::select! {
        l = &mut logger => Ok((l.context("logger task")??, Some(unit))),
        u = &mut unit => match u.context("unit task")? {
            Err(e) => {
                logger.abort();
                Err(e.context("the simulated unit failed"))
            }
            Ok(_) => Ok((logger.await.context("logger task")??, None)),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A real logger on a real hub (TCP on 127.0.0.1) waiting for a run end, beside a unit that
    /// fails at once: the unit's error comes back without waiting out the logger's minute.
    #[tokio::test]
    async fn a_failing_unit_ends_the_wait_for_its_run_with_its_error() {
        let dir = tempfile::tempdir().unwrap();
        let (addr, _) = crate::bus::vbus::spawn_hub("127.0.0.1:0").await.unwrap();
        let opts = LogOptions {
            bus: BusSpec::Vbus {
                addr: addr.to_string(),
                channel: "can0".into(),
            },
            out: dir.path().join("x.log"),
            iface: "can0".into(),
            sheet_template: None,
            run_id: Some("r".into()),
            duration: Some(Duration::from_secs(60)),
            max_frames: None,
            until_run_end: true,
            live: false,
            force: true,
        };
        let logger = tokio::spawn(async move { run(&opts).await });
        let unit = tokio::spawn(async { Err::<(), _>(anyhow::anyhow!("trace.csv:1: no `time` column")) });
        let started = Instant::now();
        let e = beside_unit(logger, unit).await.unwrap_err();
        assert!(format!("{e:#}").contains("no `time` column"), "{e:#}");
        assert!(started.elapsed() < Duration::from_secs(30));
    }
}
