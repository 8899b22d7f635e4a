//! `shovel replay`: a candump log or an HDF5 run back onto a bus, with canplayer's semantics:
//! real-time pacing anchored at the first frame, a speed factor, no-timing mode, loops, a cap on
//! long gaps, and interface mapping `OUT=IN`.

use crate::bus::{AnyBus, BusSpec, CanBus};
use crate::candump::{self, Line};
use crate::frame::CanFrame;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};

/// A frame to replay: log time and the interface it was logged on.
#[derive(Clone, Debug)]
pub struct Item {
    /// Log time, ns.
    pub t_ns: i64,
    /// Interface in the log.
    pub iface: String,
    /// The frame.
    pub frame: CanFrame,
}

/// Replay options.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// Play this many times faster than recorded (1 = real time).
    pub speed: f64,
    /// Ignore timestamps; send back to back with `gap` between frames.
    pub no_timing: bool,
    /// Gap between frames in no-timing mode.
    pub gap: Duration,
    /// Inter-frame gaps longer than this are cut to zero (canplayer `-s`).
    pub skip: Option<Duration>,
    /// Number of passes (`None` = forever).
    pub loops: Option<u64>,
    /// `(out, in)` interface mappings; frames of unmapped interfaces are not sent when any mapping is
    /// given. Without mappings every frame goes to the one bus.
    pub map: Vec<(String, String)>,
    /// Stop after this many frames.
    pub max_frames: Option<u64>,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            speed: 1.0,
            no_timing: false,
            gap: Duration::ZERO,
            skip: None,
            loops: Some(1),
            map: Vec::new(),
            max_frames: None,
        }
    }
}

/// What a replay did, with its pacing error.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayReport {
    /// Frames sent.
    pub frames: u64,
    /// Wall time, s.
    pub seconds: f64,
    /// Pacing error (actual − due send time) percentiles, µs: p50, p99, max.
    pub pacing_us: [f64; 3],
    /// Error frames in the log, not sent: they report the bus's condition when it was logged, no
    /// node sent them (python-can's player skips them too).
    pub skipped_error_frames: u64,
    /// Frames in the log the bus cannot carry (CAN FD or remote frames on the virtual bus, say),
    /// not sent; the rest of the log is.
    pub skipped_unsendable_frames: u64,
    /// Why the first of them could not be sent.
    pub unsendable_reason: Option<String>,
}

/// Reads the frames of a candump log (lines not starting with `(` are skipped, as canplayer does).
pub fn load_candump(path: &Path) -> Result<Vec<Item>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if !line.starts_with('(') {
            continue;
        }
        match candump::parse_line(line) {
            Ok(Line::Frame { t_ns, iface, frame, .. }) => out.push(Item {
                t_ns,
                iface: iface.to_string(),
                frame,
            }),
            Ok(_) => {}
            Err(e) => bail!("{}:{}: {e}", path.display(), i + 1),
        }
    }
    Ok(out)
}

/// Reads the raw frames of a run in a campaign file.
pub fn load_hdf5(path: &Path, run_id: &str) -> Result<Vec<Item>> {
    let f = hdf5::File::open(path).with_context(|| format!("{}: cannot open as HDF5", path.display()))?;
    crate::store::check_ours(&f, path)?;
    let ds = f
        .dataset(&format!("runs/{run_id}/frames"))
        .with_context(|| format!("{}: run `{run_id}` has no raw frames", path.display()))?;
    let rows = ds.read_raw::<crate::store::FrameRow>()?;
    Ok(rows
        .iter()
        .map(|r| {
            let mut frame = CanFrame::data_frame(r.id, false, &[]);
            frame.flags = r.flags;
            frame.len = r.len;
            let n = usize::from(r.len).min(8);
            frame.data[..n].copy_from_slice(&r.data[..n]);
            Item {
                t_ns: r.t_ns,
                iface: "can0".into(),
                frame,
            }
        })
        .collect())
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Waits until `due`: sleeps coarsely, then spins the last stretch, because timer wake-ups are only
/// good to about a millisecond.
async fn wait_until(due: Instant) {
    let now = Instant::now();
    if due > now + Duration::from_micros(1500) {
        tokio::time::sleep(due - now - Duration::from_micros(1200)).await;
    }
    while Instant::now() < due {
        std::hint::spin_loop();
    }
}

/// Replay speeds accepted (times real time): slow enough to watch, fast enough to be a
/// saturated bus; outside it the pacing's durations would overflow or vanish.
pub const SPEED_RANGE: std::ops::RangeInclusive<f64> = 1e-3..=1e6;

/// Refuses a replay speed outside [`SPEED_RANGE`].
pub fn check_speed(speed: f64) -> Result<()> {
    if !SPEED_RANGE.contains(&speed) {
        bail!(
            "replay speed {speed}: expected a factor from {} to {} (1 = real time)",
            SPEED_RANGE.start(),
            SPEED_RANGE.end()
        );
    }
    Ok(())
}

/// Replays `items` onto `bus`.
pub async fn replay(bus: &mut impl CanBus, items: &[Item], opts: &ReplayOptions) -> Result<ReplayReport> {
    check_speed(opts.speed)?;
    let mapped = |it: &&Item| opts.map.is_empty() || opts.map.iter().any(|(_, i)| *i == it.iface);
    let is_error = |it: &&Item| it.frame.flags & crate::frame::ERR != 0;
    let skipped_error_frames = items.iter().filter(mapped).filter(is_error).count() as u64;
    let mut unsendable_reason = None;
    let mut skipped_unsendable_frames = 0;
    let selected: Vec<&Item> = items
        .iter()
        .filter(mapped)
        .filter(|it| !is_error(it))
        .filter(|it| match bus.check(&it.frame) {
            Ok(()) => true,
            Err(e) => {
                skipped_unsendable_frames += 1;
                unsendable_reason.get_or_insert_with(|| format!("{e:#}"));
                false
            }
        })
        .collect();
    if selected.is_empty() && !items.is_empty() {
        bail!(
            "nothing to replay: of {} frames, {} unmapped, {skipped_error_frames} error frames, \
             {skipped_unsendable_frames} the bus cannot carry{}",
            items.len(),
            items.len() as u64 - skipped_error_frames - skipped_unsendable_frames,
            unsendable_reason.map(|r| format!(" ({r})")).unwrap_or_default()
        );
    }
    let start = Instant::now();
    let mut errors = Vec::with_capacity(selected.len().min(1 << 20));
    let mut sent = 0u64;
    let mut pass = 0u64;
    'outer: while opts.loops.is_none_or(|n| pass < n) {
        pass += 1;
        let anchor = Instant::now();
        // Log time elapsed since the first frame, with backwards steps and skipped gaps taken out.
        let mut virt: i64 = 0;
        let mut prev_t = selected.first().map(|i| i.t_ns).unwrap_or(0);
        for it in &selected {
            if opts.no_timing {
                if !opts.gap.is_zero() {
                    tokio::time::sleep(opts.gap).await;
                }
            } else {
                let dt = it.t_ns - prev_t;
                // Backwards (concatenated logs) or a long pause: re-anchor instead of stalling.
                let skipped = dt < 0 || opts.skip.is_some_and(|s| dt as u128 > s.as_nanos());
                virt += if skipped { 0 } else { dt };
                let due = anchor + Duration::from_nanos(virt as u64).div_f64(opts.speed);
                wait_until(due).await;
                errors.push(Instant::now().duration_since(due).as_secs_f64() * 1e6);
            }
            prev_t = it.t_ns;
            bus.send(&it.frame).await?;
            sent += 1;
            if opts.max_frames.is_some_and(|m| sent >= m) {
                break 'outer;
            }
        }
    }
    errors.sort_by(f64::total_cmp);
    Ok(ReplayReport {
        frames: sent,
        seconds: start.elapsed().as_secs_f64(),
        pacing_us: [
            percentile(&errors, 0.5),
            percentile(&errors, 0.99),
            errors.last().copied().unwrap_or(0.0),
        ],
        skipped_error_frames,
        skipped_unsendable_frames,
        unsendable_reason,
    })
}

/// Opens the bus and replays a file (`.log` candump, `.h5` with `run`).
pub async fn replay_file(path: &Path, run: Option<&str>, bus: &BusSpec, opts: &ReplayOptions) -> Result<ReplayReport> {
    let items = match (path.extension().and_then(|e| e.to_str()), run) {
        (Some("h5" | "hdf5"), Some(r)) => load_hdf5(path, r)?,
        (Some("h5" | "hdf5"), None) => bail!("{}: replaying an HDF5 campaign needs --run", path.display()),
        _ => load_candump(path)?,
    };
    let mut b = AnyBus::open(bus).await?;
    replay(&mut b, &items, opts).await
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::vbus::{spawn_hub, VbusClient};

    fn item(t_ms: i64, iface: &str, id: u32) -> Item {
        Item {
            t_ns: t_ms * 1_000_000,
            iface: iface.into(),
            frame: CanFrame::data_frame(id, false, &[id as u8]),
        }
    }

    async fn collect(rx: &mut VbusClient, n: usize) -> Vec<(i64, u32)> {
        let mut v = Vec::new();
        while v.len() < n {
            let r = tokio::time::timeout(Duration::from_secs(5), rx.recv())
                .await
                .unwrap()
                .unwrap();
            v.push((r.t_ns, r.frame.id));
        }
        v
    }

    #[tokio::test]
    async fn mapping_loops_speed_and_skip_follow_canplayer() {
        let (addr, _) = spawn_hub("127.0.0.1:0").await.unwrap();
        let addr = addr.to_string();
        let mut rx = VbusClient::connect(&addr, "out").await.unwrap();
        let mut tx = VbusClient::connect(&addr, "out").await.unwrap();
        // Two interfaces in the log; only can1's frames are mapped; two passes at double speed; the
        // 5 s pause is skipped (-s 1).
        let items = [
            item(0, "can0", 1),
            item(100, "can1", 2),
            item(200, "can0", 3),
            item(300, "can1", 4),
            item(5300, "can1", 5),
        ];
        let opts = ReplayOptions {
            speed: 2.0,
            loops: Some(2),
            skip: Some(Duration::from_secs(1)),
            map: vec![("out".into(), "can1".into())],
            ..Default::default()
        };
        let t0 = Instant::now();
        let rep = replay(&mut tx, &items, &opts).await.unwrap();
        let got = collect(&mut rx, 6).await;
        assert_eq!(rep.frames, 6);
        assert_eq!(got.iter().map(|g| g.1).collect::<Vec<_>>(), [2, 4, 5, 2, 4, 5]);
        // Within a pass: 200 ms of log time between can1's frames 2 and 4 is 100 ms at double speed;
        // the skipped pause takes no time.
        let dt = |a: usize, b: usize| (got[b].0 - got[a].0) as f64 / 1e6;
        // Loose bounds: the machine is shared; 200 ms would mean the speed factor was ignored and
        // 2.5 s that the skip was.
        assert!((90.0..170.0).contains(&dt(0, 1)), "{}", dt(0, 1));
        assert!(dt(1, 2) < 80.0, "{}", dt(1, 2));
        assert!(t0.elapsed() < Duration::from_secs(2));
    }

    #[tokio::test]
    async fn no_timing_sends_back_to_back_and_count_stops() {
        let (addr, _) = spawn_hub("127.0.0.1:0").await.unwrap();
        let addr = addr.to_string();
        let mut rx = VbusClient::connect(&addr, "c").await.unwrap();
        let mut tx = VbusClient::connect(&addr, "c").await.unwrap();
        let items: Vec<Item> = (0..10).map(|i| item(i * 10_000, "can0", i as u32 + 1)).collect();
        let opts = ReplayOptions {
            no_timing: true,
            max_frames: Some(7),
            ..Default::default()
        };
        let t0 = Instant::now();
        // An error frame in the log (as candump writes bus errors) is skipped, not an abort; so
        // are an FD and a remote frame, which the virtual bus cannot carry.
        let mut items = items;
        let mut err = item(15_000, "can0", 0x20000080);
        err.frame.flags = crate::frame::ERR;
        items.insert(2, err);
        let mut fd = item(25_000, "can0", 0x123);
        fd.frame.flags |= crate::frame::FD;
        items.insert(4, fd);
        let mut rtr = item(35_000, "can0", 0x124);
        rtr.frame.flags |= crate::frame::RTR;
        items.insert(6, rtr);
        let rep = replay(&mut tx, &items, &opts).await.unwrap();
        assert_eq!(rep.frames, 7);
        assert_eq!(rep.skipped_error_frames, 1);
        assert_eq!(rep.skipped_unsendable_frames, 2);
        assert!(rep.unsendable_reason.as_deref().unwrap().contains("not a CAN FD frame"));
        assert_eq!(
            collect(&mut rx, 7).await.iter().map(|g| g.1).collect::<Vec<_>>(),
            [1, 2, 3, 4, 5, 6, 7]
        );
        // A log with nothing the bus can carry is an error, not an endless loop over no frames.
        let only_fd = vec![items[4].clone()];
        let looping = ReplayOptions {
            loops: None,
            ..opts.clone()
        };
        let e = replay(&mut tx, &only_fd, &looping).await.unwrap_err().to_string();
        assert!(
            e.contains("nothing to replay") && e.contains("1 the bus cannot carry"),
            "{e}"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(1),
            "90 s of log time must not be waited for"
        );
    }
}
