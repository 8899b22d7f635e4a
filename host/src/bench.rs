//! `shovel bench …`: the benchmarks whose figures the README quotes. Each prints what it measured
//! and how; ratios measured in one run are what to compare on a shared machine.

use crate::bus::{vbus, CanBus};
use crate::candump;
use crate::frame::CanFrame;
use crate::replay::{self, Item, ReplayOptions};
use anyhow::{bail, Context, Result};
use shovel_firmware::protocol::{Message, SampleA, SampleB, UNIT_SA};
use std::time::{Duration, Instant};

/// The frames of a synthetic run: sample frames A and B at 200 Hz plus run metadata.
pub fn synthetic_frames(n: u64) -> Vec<(i64, CanFrame)> {
    let mut out = Vec::with_capacity(n as usize);
    let meta = shovel_firmware::protocol::RunMeta::Ident {
        session: 1,
        run: 1,
        output_rate_hz: 200,
        filter_kind: 1,
    };
    out.push((1_765_000_000_000_000_000, Message::RunMeta(meta).encode(UNIT_SA).into()));
    let mut i = 0u64;
    while (out.len() as u64) < n {
        let t = 1_765_000_000_000_000_000 + (i as i64) * 5_000_000;
        let draft = 48_000 + ((i * 7919) % 4000) as i32 - 2000;
        let a = SampleA {
            seq: i as u8,
            index: i as u16,
            draft_raw: draft,
            vertical_raw: -draft / 3,
        };
        let b = SampleB {
            seq: i as u8,
            index: i as u16,
            lateral_raw: (i % 300) as i32,
            temp_raw: 2400,
            flags: 0,
        };
        out.push((t, Message::SampleA(a).encode(UNIT_SA).into()));
        if (out.len() as u64) < n {
            out.push((t + 100_000, Message::SampleB(b).encode(UNIT_SA).into()));
        }
        i += 1;
    }
    out
}

/// Ingest throughput: candump text → decoded run → HDF5, on one core.
pub fn ingest(frames: u64) -> Result<()> {
    let dir = tempfile_dir()?;
    let log = dir.join("bench.log");
    let mut text = String::with_capacity(frames as usize * 40);
    for (t, f) in synthetic_frames(frames) {
        candump::write_line(&mut text, t, "can0", &f, None);
    }
    std::fs::write(&log, &text)?;
    let sheet = dir.join("bench.toml");
    std::fs::write(&sheet, crate::runsheet::RunSheet::template("bench", "2026-12-13"))?;
    let campaign = dir.join("bench.h5");

    let t0 = Instant::now();
    let trace = crate::ingest::parse_candump(&text, "bench.log")?;
    let parse_s = t0.elapsed().as_secs_f64();
    let sheet_v = crate::runsheet::RunSheet::load(&sheet)?;
    let t1 = Instant::now();
    crate::ingest::write_trace(trace, &sheet_v, "bench".into(), &campaign, true)?;
    let write_s = t1.elapsed().as_secs_f64();
    let total = parse_s + write_s;
    let h5 = std::fs::metadata(&campaign)?.len();
    println!(
        "ingest benchmark: {frames} frames ({:.1} MB of candump text), one thread",
        text.len() as f64 / 1e6
    );
    println!(
        "  parse + decode      {:>7.3} s  {:>6.2} M frames/s",
        parse_s,
        frames as f64 / parse_s / 1e6
    );
    println!(
        "  HDF5 write (gzip 1) {:>7.3} s  {:>6.2} M frames/s",
        write_s,
        frames as f64 / write_s / 1e6
    );
    println!(
        "  whole ingest        {:>7.3} s  {:>6.2} M frames/s   (HDF5 file {:.1} MB)",
        total,
        frames as f64 / total / 1e6,
        h5 as f64 / 1e6
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

fn tempfile_dir() -> Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!("shovel-bench-{}", std::process::id()));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}

fn child_cpu_s() -> f64 {
    // SAFETY: getrusage only writes the struct we pass.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut ru) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// Live logging through the hub: a sender offers `rate` frames/s for `seconds`; `shovel log` runs
/// as a separate process; its log must hold every frame, and its CPU time is measured.
pub async fn vbus(rate: u64, seconds: f64) -> Result<()> {
    let (addr, stats) = vbus::spawn_hub("127.0.0.1:0").await?;
    let dir = tempfile_dir()?;
    let log = dir.join("live.log");
    let exe = std::env::current_exe()?;
    let total = (rate as f64 * seconds) as u64;
    let cpu_before = child_cpu_s();
    let child = tokio::process::Command::new(exe)
        .args([
            "log",
            "--quiet",
            "--json",
            "--bus",
            &format!("vbus://{addr}/can0"),
            "--out",
        ])
        .arg(&log)
        .args([
            "--frames",
            &total.to_string(),
            "--duration",
            &(seconds + 30.0).to_string(),
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .context("starting the logger process")?;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut tx = vbus::VbusClient::connect(&addr.to_string(), "can0").await?;
    let frames = synthetic_frames(total);
    let start = Instant::now();
    let per_ms = (rate as f64 / 1000.0).max(1.0);
    let mut sent = 0usize;
    let mut batch = Vec::with_capacity(64);
    while sent < frames.len() {
        let due = ((start.elapsed().as_secs_f64() * 1000.0) * per_ms) as usize + 1;
        let upto = due.min(frames.len());
        batch.clear();
        batch.extend(frames[sent..upto].iter().map(|(_, f)| *f));
        if !batch.is_empty() {
            tx.send_many(&batch).await?;
        }
        sent = upto;
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let offered_s = start.elapsed().as_secs_f64();
    let out = child.wait_with_output().await?;
    if !out.status.success() {
        bail!("the logger failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let cpu = child_cpu_s() - cpu_before;
    let lines = std::fs::read_to_string(&log)?.lines().count();
    let lost = total as i64 - lines as i64;
    println!("vbus live-logging benchmark: {total} frames offered at {rate} frames/s for {offered_s:.1} s, logger in a separate process");
    println!(
        "  frames in log       {lines}  (lost {lost}; hub dropped {})",
        stats.dropped.load(std::sync::atomic::Ordering::Relaxed)
    );
    println!(
        "  logger CPU          {cpu:.2} s = {:.1} % of one core",
        100.0 * cpu / offered_s
    );
    let _ = std::fs::remove_dir_all(&dir);
    if lost != 0 {
        bail!("{lost} frames lost");
    }
    Ok(())
}

/// Replay pacing: frames `1/rate` apart replayed in real time onto the hub; reports the error
/// between each frame's due time and its send time.
pub async fn replay(rate: u64, seconds: f64) -> Result<()> {
    let (addr, _) = vbus::spawn_hub("127.0.0.1:0").await?;
    let mut rx = vbus::VbusClient::connect(&addr.to_string(), "can0").await?;
    let n = (rate as f64 * seconds) as u64;
    if n == 0 || rate == 0 {
        bail!("--rate {rate} for --seconds {seconds} is no frame to replay");
    }
    let sink = tokio::spawn(async move {
        let mut stamps = Vec::with_capacity(n as usize);
        while (stamps.len() as u64) < n {
            match rx.recv().await {
                Ok(r) => stamps.push(r.t_ns),
                Err(_) => break,
            }
        }
        stamps
    });
    let mut bus = vbus::VbusClient::connect(&addr.to_string(), "can0").await?;
    let step = 1_000_000_000 / rate as i64;
    let items: Vec<Item> = synthetic_frames(n)
        .into_iter()
        .enumerate()
        .map(|(i, (_, frame))| Item {
            t_ns: i as i64 * step,
            iface: "can0".into(),
            frame,
        })
        .collect();
    let r = replay::replay(&mut bus, &items, &ReplayOptions::default()).await?;
    let stamps = tokio::time::timeout(Duration::from_secs(10), sink)
        .await
        .context("receiver")??;
    if stamps.len() as u64 != n {
        bail!("the receiver got {} of {n} frames", stamps.len());
    }
    // On the bus: the hub's receive stamps against the ideal schedule anchored at the first frame.
    let mut bus_err: Vec<f64> = stamps
        .iter()
        .enumerate()
        .map(|(i, t)| ((t - stamps[0]) - i as i64 * step).abs() as f64 / 1000.0)
        .collect();
    bus_err.sort_by(f64::total_cmp);
    let pct = |p: f64| bus_err[((bus_err.len() - 1) as f64 * p).round() as usize];
    println!(
        "replay pacing benchmark: {} frames at {rate} frames/s in {:.2} s (real time)",
        r.frames, r.seconds
    );
    println!(
        "  at the replayer     p50 {:.1} µs   p99 {:.1} µs   max {:.1} µs  (send time − due time)",
        r.pacing_us[0], r.pacing_us[1], r.pacing_us[2]
    );
    println!(
        "  on the bus (hub)    p50 {:.1} µs   p99 {:.1} µs   max {:.1} µs  (|hub stamp − ideal schedule|)",
        pct(0.5),
        pct(0.99),
        pct(1.0)
    );
    Ok(())
}
