//! From frames to a run: pairs sample frames A and B by sample index, unwraps the 16-bit index,
//! and counts lost, duplicated and reordered frames exactly. Missing data stays missing: a sample
//! whose frame B was lost keeps NaN in B's channels, a sample with no frame at all is a gap in the
//! gap table, never an interpolated value.

use crate::frame::CanFrame;
use serde::Serialize;
use shovel_firmware::protocol::{self, Message, RunMeta, FORCE_SCALE_N, TEMP_SCALE_C};

/// One output sample; channels whose frame was lost are NaN.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Draft, N.
    pub draft: f64,
    /// Vertical force, N.
    pub vertical: f64,
    /// Lateral force, N.
    pub lateral: f64,
    /// Bridge temperature, °C.
    pub temp: f64,
    /// Sample flags (frame B), 0 when B was lost.
    pub flags: u8,
    /// Host receive time of the first frame of this sample, ns since the epoch (0 if none).
    pub rx_ns: i64,
    /// Which frames arrived: bit 0 A, bit 1 B.
    pub have: u8,
}

const EMPTY: Sample = Sample {
    draft: f64::NAN,
    vertical: f64::NAN,
    lateral: f64::NAN,
    temp: f64::NAN,
    flags: 0,
    rx_ns: 0,
    have: 0,
};

/// A run of missing samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Gap {
    /// First missing sample index.
    pub start_index: u64,
    /// Number of missing samples.
    pub missing: u64,
}

/// Link statistics of a decoded run.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LinkStats {
    /// Frames seen.
    pub frames_total: u64,
    /// Frames of our protocol from the unit.
    pub frames_unit: u64,
    /// Frames from other nodes or protocols (kept raw, not decoded).
    pub frames_foreign: u64,
    /// Sample frames A lost (inside the run's index range).
    pub lost_a: u64,
    /// Sample frames B lost.
    pub lost_b: u64,
    /// Sample frames received more than once.
    pub duplicated: u64,
    /// Sample frames that arrived after a later sample's frame.
    pub reordered: u64,
    /// Samples with no frame at all.
    pub samples_missing: u64,
    /// Drops the unit itself reported (status frame, highest value seen).
    pub unit_dropped: u64,
    /// Frames the logging host's socket dropped (`DROPCOUNT` lines).
    pub host_dropped: u64,
    /// Rolling-counter discontinuities seen (a second loss indicator, independent of the index).
    pub seq_breaks: u64,
}

/// Unit metadata collected from the run-metadata pages.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct UnitMeta {
    /// Session counter.
    pub session: Option<u16>,
    /// Run counter.
    pub run: Option<u16>,
    /// Output rate, Hz.
    pub output_rate_hz: Option<u16>,
    /// Filter kind code.
    pub filter_kind: Option<u8>,
    /// Calibration record hash.
    pub calib_hash: Option<u32>,
    /// Firmware version.
    pub fw_version: Option<u32>,
    /// Cut-off, 0.01 Hz.
    pub cutoff_centi_hz: Option<u32>,
    /// ADC rate, Hz.
    pub adc_rate_hz: Option<u32>,
    /// Decimation factor.
    pub decimation: Option<u8>,
    /// Unit clock at run start, s.
    pub start_time_s: Option<u32>,
    /// Tare age at run start, s.
    pub tare_age_s: Option<u16>,
    /// Per-channel tare (nV/V), shunt deviation (0.01 %), shunt flags.
    pub channels: [Option<(i32, i16, u8)>; 3],
}

impl UnitMeta {
    /// Takes one metadata page.
    pub fn apply(&mut self, m: RunMeta) {
        match m {
            RunMeta::Ident {
                session,
                run,
                output_rate_hz,
                filter_kind,
            } => {
                self.session = Some(session);
                self.run = Some(run);
                self.output_rate_hz = Some(output_rate_hz);
                self.filter_kind = Some(filter_kind);
            }
            RunMeta::Versions { calib_hash, fw_version } => {
                self.calib_hash = Some(calib_hash);
                self.fw_version = Some(fw_version);
            }
            RunMeta::Filter {
                cutoff_centi_hz,
                adc_rate_hz,
                decimation,
            } => {
                self.cutoff_centi_hz = Some(cutoff_centi_hz);
                self.adc_rate_hz = Some(adc_rate_hz);
                self.decimation = Some(decimation);
            }
            RunMeta::Times {
                start_time_s,
                tare_age_s,
                ..
            } => {
                self.start_time_s = Some(start_time_s);
                self.tare_age_s = Some(tare_age_s);
            }
            RunMeta::Channel {
                channel,
                tare_nv_per_v,
                shunt_dev_centi_pct,
                shunt_flags,
            } => {
                if let Some(slot) = self.channels.get_mut(usize::from(channel)) {
                    *slot = Some((tare_nv_per_v, shunt_dev_centi_pct, shunt_flags));
                }
            }
        }
    }
}

/// A frame the decoder cannot accept into this run.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RunError {
    /// A frame from our unit that breaks the protocol.
    #[error("{0}")]
    Protocol(protocol::DecodeError),
    /// The unit reports a run other than the one being decoded: the capture spans two runs, whose
    /// sample indices both start at 0 and would land on each other.
    #[error(
        "the unit reports run {new} here, after samples of run {old}: a log holds one run \
         (log each run with `--until-run-end`, or cut the log before this line)"
    )]
    NewRun {
        /// The run being decoded.
        old: u16,
        /// The run the unit now reports.
        new: u16,
    },
    /// A sample index too far from the run's others to be real (a corrupt or crafted index); the
    /// limit keeps a bad record from claiming gigabytes of blank samples.
    #[error("sample index {index} lies more than {MAX_SPAN} samples from the run's other samples ({first}..={last})")]
    Span {
        /// The index.
        index: u64,
        /// The run's first index so far.
        first: u64,
        /// The run's last index so far.
        last: u64,
    },
}

/// Incremental run decoder.
#[derive(Default)]
pub struct RunDecoder {
    /// Unwrapped index of the first sample seen.
    first: Option<u64>,
    /// Highest unwrapped index seen.
    last: u64,
    /// Receive time of the frame that brought the highest index, ns.
    last_t: i64,
    /// Receive time of the first sample's first frame, ns.
    first_t: i64,
    samples: Vec<Sample>,
    /// The run the unit reports (run pages, status frames while logging).
    run: Option<u16>,
    seq_a: Option<u8>,
    seq_b: Option<u8>,
    /// Unit metadata.
    pub meta: UnitMeta,
    /// Link statistics (lost counts are final only after `finish`).
    pub stats: LinkStats,
    /// Last status frame from the unit.
    pub last_status: Option<protocol::Status>,
}

/// Largest forward jump of the 16-bit index taken as forward when the receive times cannot say;
/// larger ones are read as late frames.
const HALF: u64 = 1 << 15;

/// Most samples a run may span, first index to last: 2^25, 46 h at 200 Hz (48 B per sample in
/// memory, 1.6 GB).
pub const MAX_SPAN: u64 = 1 << 25;

impl RunDecoder {
    /// A decoder for a new run.
    pub fn new() -> Self {
        Self::default()
    }

    /// Output samples per nanosecond: the unit's announced rate, else the rate seen so far.
    fn samples_per_ns(&self) -> Option<f64> {
        if let Some(hz) = self.meta.output_rate_hz.filter(|&hz| hz > 0) {
            return Some(f64::from(hz) * 1e-9);
        }
        let n = self.last - self.first?;
        let dt = self.last_t.checked_sub(self.first_t)?;
        (n >= 64 && dt > 0).then(|| n as f64 / dt as f64)
    }

    /// The full index of a 16-bit one: the reading nearest the newest index, unless the receive
    /// time says more than half a wrap has gone by unseen (an outage), when it picks the wrap.
    fn unwrap_index(&self, idx16: u16, t_ns: i64) -> u64 {
        let Some(_) = self.first else { return u64::from(idx16) };
        let last16 = (self.last & 0xFFFF) as u16;
        let fwd = u64::from(idx16.wrapping_sub(last16));
        // Steps from the newest index: ahead, or behind for a late (reordered) or duplicated frame.
        let step = if fwd < HALF { fwd as i64 } else { fwd as i64 - 65_536 };
        let nearest = self.last.saturating_add_signed(step);
        let Some(rate) = self.samples_per_ns() else {
            return nearest;
        };
        let elapsed = t_ns.saturating_sub(self.last_t) as f64 * rate;
        if elapsed < (HALF / 2) as f64 {
            return nearest;
        }
        let wraps = ((elapsed - step as f64) / 65_536.0).round();
        if wraps >= 1.0 && wraps <= (MAX_SPAN >> 16) as f64 {
            self.last.saturating_add_signed(step + wraps as i64 * 65_536)
        } else {
            nearest
        }
    }

    fn slot(&mut self, index: u64) -> Result<&mut Sample, RunError> {
        let first = *self.first.get_or_insert(index);
        let last = self.last.max(first);
        if index.max(last) - index.min(first) >= MAX_SPAN {
            return Err(RunError::Span { index, first, last });
        }
        if index < first {
            // Before the first sample ever seen: a late frame of a sample at the run's very start.
            let shift = (first - index) as usize;
            self.samples.splice(0..0, std::iter::repeat_n(EMPTY, shift));
            self.first = Some(index);
        }
        let first = self.first.unwrap_or(index);
        let pos = (index - first) as usize;
        if pos >= self.samples.len() {
            self.samples.resize(pos + 1, EMPTY);
        }
        self.last = last.max(index);
        Ok(&mut self.samples[pos])
    }

    /// Takes the run number the unit reports; an error once samples of another run are in.
    fn check_run(&mut self, run: u16) -> Result<(), RunError> {
        match self.run {
            Some(old) if old != run && self.first.is_some() => Err(RunError::NewRun { old, new: run }),
            _ => {
                self.run = Some(run);
                Ok(())
            }
        }
    }

    fn check_seq(prev: &mut Option<u8>, seq: u8, breaks: &mut u64) {
        if let Some(p) = *prev {
            if seq != p.wrapping_add(1) {
                *breaks += 1;
            }
        }
        *prev = Some(seq);
    }

    /// Feeds one frame received at `t_ns`.
    pub fn push(&mut self, t_ns: i64, frame: &CanFrame) -> Result<(), RunError> {
        self.stats.frames_total += 1;
        let Some(pf) = frame.to_protocol() else {
            self.stats.frames_foreign += 1;
            return Ok(());
        };
        let (_, pgn, sa) = protocol::split_id(pf.id);
        if sa != protocol::UNIT_SA || !(0xFF00..=0xFFFF).contains(&pgn) {
            self.stats.frames_foreign += 1;
            return Ok(());
        }
        let (msg, _) = Message::decode(&pf).map_err(RunError::Protocol)?;
        self.stats.frames_unit += 1;
        match msg {
            Message::SampleA(a) => {
                Self::check_seq(&mut self.seq_a, a.seq, &mut self.stats.seq_breaks);
                self.put(a.index, t_ns, 1, |s| {
                    s.draft = f64::from(a.draft_raw) * FORCE_SCALE_N;
                    s.vertical = f64::from(a.vertical_raw) * FORCE_SCALE_N;
                })?;
            }
            Message::SampleB(b) => {
                Self::check_seq(&mut self.seq_b, b.seq, &mut self.stats.seq_breaks);
                self.put(b.index, t_ns, 2, |s| {
                    s.lateral = f64::from(b.lateral_raw) * FORCE_SCALE_N;
                    s.temp = f64::from(b.temp_raw) * TEMP_SCALE_C;
                    s.flags = b.flags;
                })?;
            }
            Message::RunMeta(m) => {
                if let RunMeta::Ident { run, .. } = m {
                    self.check_run(run)?;
                }
                self.meta.apply(m);
            }
            Message::Status(s) => {
                // Idle or armed, a unit reports its last run, which may precede this one.
                if s.state == protocol::NodeState::Logging || self.first.is_some() {
                    self.check_run(s.run)?;
                }
                self.stats.unit_dropped = self.stats.unit_dropped.max(u64::from(s.dropped));
                self.last_status = Some(s);
            }
            _ => {}
        }
        Ok(())
    }

    fn put(&mut self, idx16: u16, t_ns: i64, bit: u8, fill: impl FnOnce(&mut Sample)) -> Result<(), RunError> {
        let index = self.unwrap_index(idx16, t_ns);
        let newest = self.first.map(|_| self.last);
        if self.first.is_none() {
            self.first_t = t_ns;
        }
        if newest.is_none_or(|n| index > n) {
            self.last_t = t_ns;
        }
        let s = self.slot(index)?;
        if s.have & bit != 0 {
            self.stats.duplicated += 1;
            return Ok(());
        }
        if s.rx_ns == 0 {
            s.rx_ns = t_ns;
        }
        s.have |= bit;
        fill(s);
        if newest.is_some_and(|n| index < n) {
            self.stats.reordered += 1;
        }
        Ok(())
    }

    /// Feeds a stored sample (from an uploaded journal) with its full index.
    pub fn push_stored(&mut self, index: u64, s: &shovel_firmware::journal::StoredSample) -> Result<(), RunError> {
        let slot = self.slot(index)?;
        if slot.have != 0 {
            self.stats.duplicated += 1;
            return Ok(());
        }
        *slot = Sample {
            draft: f64::from(s.draft_raw) * FORCE_SCALE_N,
            vertical: f64::from(s.vertical_raw) * FORCE_SCALE_N,
            lateral: f64::from(s.lateral_raw) * FORCE_SCALE_N,
            temp: f64::from(s.temp_raw) * TEMP_SCALE_C,
            flags: s.flags,
            rx_ns: 0,
            have: 3,
        };
        Ok(())
    }

    /// Samples so far (live view), first index and counts.
    pub fn samples(&self) -> (&[Sample], u64) {
        (&self.samples, self.first.unwrap_or(0))
    }

    /// Finishes the run: final loss counts and the gap table.
    pub fn finish(mut self) -> DecodedRun {
        let first = self.first.unwrap_or(0);
        let mut gaps = Vec::new();
        let mut out = Vec::with_capacity(self.samples.len());
        let mut index = Vec::with_capacity(self.samples.len());
        for (i, s) in self.samples.iter().enumerate() {
            let idx = first + i as u64;
            if s.have & 1 == 0 {
                self.stats.lost_a += 1;
            }
            if s.have & 2 == 0 {
                self.stats.lost_b += 1;
            }
            if s.have == 0 {
                self.stats.samples_missing += 1;
                match gaps.last_mut() {
                    Some(Gap { start_index, missing }) if *start_index + *missing == idx => *missing += 1,
                    _ => gaps.push(Gap {
                        start_index: idx,
                        missing: 1,
                    }),
                }
                continue;
            }
            out.push(*s);
            index.push(idx);
        }
        DecodedRun {
            samples: out,
            index,
            gaps,
            meta: self.meta,
            stats: self.stats,
        }
    }
}

/// A finished run.
#[derive(Clone, Debug)]
pub struct DecodedRun {
    /// Samples that have at least one frame.
    pub samples: Vec<Sample>,
    /// Their unwrapped sample indices.
    pub index: Vec<u64>,
    /// Runs of missing samples.
    pub gaps: Vec<Gap>,
    /// Unit metadata.
    pub meta: UnitMeta,
    /// Link statistics.
    pub stats: LinkStats,
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{SampleA, SampleB, UNIT_SA};

    fn frames(n: u32) -> Vec<CanFrame> {
        let mut v = Vec::new();
        for i in 0..n {
            let a = SampleA {
                seq: i as u8,
                index: i as u16,
                draft_raw: i as i32,
                vertical_raw: -(i as i32),
            };
            let b = SampleB {
                seq: i as u8,
                index: i as u16,
                lateral_raw: 1,
                temp_raw: 2000,
                flags: 0,
            };
            v.push(Message::SampleA(a).encode(UNIT_SA).into());
            v.push(Message::SampleB(b).encode(UNIT_SA).into());
        }
        v
    }

    fn decode(fs: &[CanFrame]) -> DecodedRun {
        let mut d = RunDecoder::new();
        for (i, f) in fs.iter().enumerate() {
            d.push(i as i64 + 1, f).unwrap();
        }
        d.finish()
    }

    #[test]
    fn clean_stream_across_index_wrap() {
        let r = decode(&frames(70_000));
        assert_eq!(r.samples.len(), 70_000);
        assert_eq!(r.index[69_999], 69_999);
        assert_eq!(
            r.stats.lost_a + r.stats.lost_b + r.stats.duplicated + r.stats.reordered,
            0
        );
        assert_eq!(r.samples[65_537].draft, 65_537.0 * FORCE_SCALE_N);
    }

    #[test]
    fn loss_duplication_and_reordering_are_counted_exactly() {
        // Frame 2i is A of sample i, 2i+1 its B: lose B10, and A20 and B20 (sample 20 missing).
        let mut fs: Vec<CanFrame> = frames(100)
            .into_iter()
            .enumerate()
            .filter(|(i, _)| ![21, 40, 41].contains(i))
            .map(|(_, f)| f)
            .collect();
        let dup = fs[10];
        fs.insert(11, dup); // duplicate
        fs.swap(60, 62); // A32 now arrives before B31 and A31: two late frames
        let r = decode(&fs);
        assert_eq!(r.stats.lost_a, 1);
        assert_eq!(r.stats.lost_b, 2);
        assert_eq!(r.stats.duplicated, 1);
        assert_eq!(r.stats.reordered, 2);
        assert_eq!(
            r.gaps,
            vec![Gap {
                start_index: 20,
                missing: 1
            }]
        );
        assert_eq!(r.samples.len(), 99);
        assert!(r.samples[10].lateral.is_nan() && !r.samples[10].draft.is_nan());
    }

    /// Frames A and B of samples `indices` (16-bit on the wire), sample i received at `i · dt_ns`.
    fn timed(indices: std::ops::Range<u64>, dt_ns: i64) -> Vec<(i64, CanFrame)> {
        let all = frames(1 << 16);
        indices
            .flat_map(|i| {
                let k = (i % (1 << 16)) as usize;
                let t = i as i64 * dt_ns;
                [(t, all[2 * k]), (t + 1, all[2 * k + 1])]
            })
            .collect()
    }

    fn ident(run: u16) -> CanFrame {
        Message::RunMeta(RunMeta::Ident {
            session: 1,
            run,
            output_rate_hz: 200,
            filter_kind: 0,
        })
        .encode(UNIT_SA)
        .into()
    }

    fn status(state: protocol::NodeState, run: u16) -> CanFrame {
        Message::Status(protocol::Status {
            seq: 0,
            state,
            errors: 0,
            buffer_fill_half_pct: 0,
            dropped: 0,
            run,
        })
        .encode(UNIT_SA)
        .into()
    }

    #[test]
    fn an_outage_longer_than_half_a_wrap_is_placed_by_the_receive_time() {
        // 200 s without a frame at 200 Hz: 40 000 samples, more than half the 16-bit index's wrap.
        let dt = 5_000_000;
        for announced in [true, false] {
            let mut d = RunDecoder::new();
            if announced {
                d.push(0, &ident(4)).unwrap();
            }
            for (t, f) in timed(0..1000, dt).into_iter().chain(timed(41_000..42_000, dt)) {
                d.push(t, &f).unwrap();
            }
            let r = d.finish();
            assert_eq!(r.index.last(), Some(&41_999), "rate announced: {announced}");
            assert_eq!(r.stats.samples_missing, 40_000);
            assert_eq!((r.stats.duplicated, r.stats.reordered), (0, 0));
            assert_eq!(r.samples.len(), 2000);
            assert_eq!(
                r.gaps,
                vec![Gap {
                    start_index: 1000,
                    missing: 40_000
                }]
            );
        }
    }

    #[test]
    fn a_second_run_in_one_capture_is_an_error_naming_both_runs() {
        let mut d = RunDecoder::new();
        // Before the run: the idle unit reports its last run, then the new run's page.
        d.push(0, &status(protocol::NodeState::Idle, 3)).unwrap();
        d.push(1, &ident(4)).unwrap();
        for (t, f) in timed(0..100, 5_000_000) {
            d.push(t + 10, &f).unwrap();
        }
        d.push(600_000_000, &status(protocol::NodeState::Logging, 4)).unwrap();
        d.push(700_000_000, &status(protocol::NodeState::Idle, 4)).unwrap();
        d.push(800_000_000, &ident(4)).unwrap();
        assert_eq!(d.push(900_000_000, &ident(5)), Err(RunError::NewRun { old: 4, new: 5 }));
        assert_eq!(
            d.push(900_000_001, &status(protocol::NodeState::Logging, 5)),
            Err(RunError::NewRun { old: 4, new: 5 })
        );
        let msg = RunError::NewRun { old: 4, new: 5 }.to_string();
        assert!(
            msg.contains("run 5") && msg.contains("run 4") && msg.contains("--until-run-end"),
            "{msg}"
        );
    }

    #[test]
    fn an_index_beyond_the_span_limit_is_an_error_not_gigabytes() {
        let s = shovel_firmware::journal::StoredSample::default();
        let mut d = RunDecoder::new();
        d.push_stored(0xFFFF_FFFE, &s).unwrap();
        assert!(matches!(d.push_stored(0, &s), Err(RunError::Span { index: 0, .. })));
        // Checked before anything is allocated (MAX_SPAN blank samples would be 1.6 GB).
        let mut d = RunDecoder::new();
        d.push_stored(7, &s).unwrap();
        assert!(matches!(
            d.push_stored(7 + MAX_SPAN, &s),
            Err(RunError::Span { first: 7, .. })
        ));
        assert_eq!(d.samples().0.len(), 1);
    }

    #[test]
    fn protocol_violation_from_the_unit_is_an_error() {
        let mut f: CanFrame = frames(1)[0];
        f.len = 5;
        assert!(RunDecoder::new().push(0, &f).is_err());
        let foreign = CanFrame::data_frame(0x0CFE4500, true, &[0; 8]);
        let mut d = RunDecoder::new();
        d.push(0, &foreign).unwrap();
        assert_eq!(d.stats.frames_foreign, 1);
    }
}
