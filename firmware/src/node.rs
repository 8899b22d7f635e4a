//! The DAQ node: idle → armed → logging → idle, with uploads from idle. Generic over the bridge ADC,
//! the flash and the shunt-switch pin, so the same state machine runs on the board and on a host
//! with simulated peripherals.
//!
//! Every ADC conversion goes through the anti-alias decimator; each output sample is calibrated to
//! newtons, sent as sample frames A and B and journaled in batches. The node never blocks: the
//! caller polls it and passes a transmit function that may refuse a frame when its queue is full.

use crate::adc::BridgeAdc;
use crate::calib::{self, Calibration, ShuntResult, Tare, TareAccumulator, FORCE_CHANNELS};
use crate::filter::{Decimator, FilterError, FILTER_KIND};
use crate::journal::{Journal, JournalError, RecordKind, RunSummary, StoredSample, MAX_SAMPLES_PER_RECORD};
use crate::protocol::{
    self, error_flags, sample_flags, CommandCode, Frame, Message, NodeState, RunMeta, SampleA, SampleB, Status, UNIT_SA,
};
use crate::upload::UploadServer;
use embedded_hal::digital::OutputPin;
use embedded_storage::nor_flash::NorFlash;

/// Acquisition and reporting configuration; it travels in the run metadata.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeConfig {
    /// ADC conversion rate, Hz (must match the ADC's configuration).
    pub adc_rate_hz: u32,
    /// Decimation factor; the output rate is `adc_rate_hz / decimation`.
    pub decimation: u8,
    /// Anti-alias cut-off, Hz (below half the output rate).
    pub cutoff_hz: f32,
    /// Output samples averaged by a tare.
    pub tare_samples: u32,
    /// Output samples averaged per shunt-check phase.
    pub shunt_samples: u32,
    /// Status frame period, ms.
    pub status_period_ms: u32,
    /// Run-metadata repeat period while logging, ms (so a logger that joins late has it).
    pub meta_period_ms: u32,
}

impl Default for NodeConfig {
    /// 2 kHz conversions decimated by 10 to 200 Hz, 80 Hz cut-off, 0.5 s tare, 2 Hz status.
    fn default() -> Self {
        NodeConfig {
            adc_rate_hz: 2000,
            decimation: 10,
            cutoff_hz: 80.0,
            tare_samples: 100,
            shunt_samples: 50,
            status_period_ms: 500,
            meta_period_ms: 5000,
        }
    }
}

impl NodeConfig {
    /// Output rate, Hz.
    pub fn output_rate_hz(&self) -> u32 {
        self.adc_rate_hz / u32::from(self.decimation.max(1))
    }
}

/// Why the node could not start.
#[derive(Debug)]
pub enum NodeError<E> {
    /// The filter configuration is impossible.
    Filter(FilterError),
    /// The journal could not be mounted or written.
    Journal(JournalError),
    /// The ADC failed.
    Adc(E),
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Shunt {
    Off,
    Before {
        acc: [f64; FORCE_CHANNELS],
        n: u32,
    },
    Settle {
        left: u32,
        before: [f32; FORCE_CHANNELS],
    },
    On {
        before: [f32; FORCE_CHANNELS],
        acc: [f64; FORCE_CHANNELS],
        n: u32,
    },
}

/// The node.
pub struct Node<A, F, S> {
    adc: A,
    journal: Journal<F>,
    shunt_pin: S,
    cal: Calibration,
    cfg: NodeConfig,
    filter: Decimator<64>,
    state: NodeState,
    run: u16,
    index: u32,
    seq_a: u8,
    seq_b: u8,
    seq_status: u8,
    batch: [StoredSample; MAX_SAMPLES_PER_RECORD],
    batch_len: usize,
    batch_first: u32,
    dropped: u32,
    errors: u16,
    tare: Option<TareAccumulator>,
    last_tare: Option<Tare>,
    start_after_tare: bool,
    shunt: Shunt,
    shunt_result: [Option<ShuntResult>; FORCE_CHANNELS],
    last_status_ms: u64,
    last_meta_ms: u64,
    run_start_s: u32,
    now_s: u32,
    upload: UploadServer,
    warm_outputs: u32,
    meta_due: bool,
}

impl<A, F, S> Node<A, F, S>
where
    A: BridgeAdc,
    F: NorFlash,
    S: OutputPin,
{
    /// Mounts the journal (starting a new session) and builds the filter.
    pub fn new(
        adc: A,
        flash: F,
        journal_size: u32,
        shunt_pin: S,
        cal: Calibration,
        cfg: NodeConfig,
    ) -> Result<Self, NodeError<A::Error>> {
        let filter = Decimator::<64>::new(cfg.adc_rate_hz as f32, cfg.cutoff_hz, usize::from(cfg.decimation))
            .map_err(NodeError::Filter)?;
        let mut journal = Journal::mount(flash, 0, journal_size).map_err(NodeError::Journal)?;
        journal.start_session().map_err(NodeError::Journal)?;
        let run = journal.next_run().saturating_sub(1);
        Ok(Node {
            adc,
            journal,
            shunt_pin,
            cal,
            cfg,
            filter,
            state: NodeState::Idle,
            run,
            index: 0,
            seq_a: 0,
            seq_b: 0,
            seq_status: 0,
            batch: [StoredSample::default(); MAX_SAMPLES_PER_RECORD],
            batch_len: 0,
            batch_first: 0,
            dropped: 0,
            errors: 0,
            tare: None,
            last_tare: None,
            start_after_tare: false,
            shunt: Shunt::Off,
            shunt_result: [None; FORCE_CHANNELS],
            last_status_ms: 0,
            last_meta_ms: 0,
            run_start_s: 0,
            now_s: 0,
            upload: UploadServer::new(),
            warm_outputs: 0,
            meta_due: false,
        })
    }

    /// Current state.
    pub fn state(&self) -> NodeState {
        self.state
    }

    /// Current (or last) run number.
    pub fn run(&self) -> u16 {
        self.run
    }

    /// Samples produced in the current (or last) run.
    pub fn samples(&self) -> u32 {
        self.index
    }

    /// Error flags.
    pub fn errors(&self) -> u16 {
        self.errors
    }

    /// The calibration in force.
    pub fn calibration(&self) -> &Calibration {
        &self.cal
    }

    /// The journal (for inspection by the rig).
    pub fn journal(&mut self) -> &mut Journal<F> {
        &mut self.journal
    }

    /// The last shunt-check results.
    pub fn shunt_results(&self) -> [Option<ShuntResult>; FORCE_CHANNELS] {
        self.shunt_result
    }

    /// Gives the flash back (power off).
    pub fn into_flash(self) -> F {
        self.journal.into_flash()
    }

    /// Takes a frame from the bus.
    pub fn on_frame(&mut self, frame: &Frame) {
        let Ok((msg, sa)) = Message::decode(frame) else { return };
        if sa == UNIT_SA {
            return;
        }
        match msg {
            Message::Command(c) => self.command(c.code, c.arg),
            Message::UploadCtl(u) => {
                if matches!(self.state, NodeState::Idle | NodeState::Uploading) {
                    self.upload.on_ctl(u);
                    self.state = if self.upload.is_active() {
                        NodeState::Uploading
                    } else {
                        NodeState::Idle
                    };
                }
            }
            _ => {}
        }
    }

    /// Executes a command (also the entry point of a local button).
    pub fn command(&mut self, code: CommandCode, arg: u16) {
        match code {
            CommandCode::Arm | CommandCode::Tare => {
                if self.state != NodeState::Logging {
                    self.tare = Some(TareAccumulator::new(if arg == 0 {
                        self.cfg.tare_samples
                    } else {
                        u32::from(arg)
                    }));
                    self.state = NodeState::Armed;
                }
            }
            CommandCode::Start => match self.state {
                NodeState::Armed if self.tare.is_none() => self.begin_run(),
                NodeState::Idle | NodeState::Armed => {
                    if self.tare.is_none() {
                        self.tare = Some(TareAccumulator::new(self.cfg.tare_samples));
                    }
                    self.state = NodeState::Armed;
                    self.start_after_tare = true;
                }
                _ => {}
            },
            CommandCode::Stop => {
                if self.state == NodeState::Logging {
                    self.end_run();
                }
            }
            CommandCode::Disarm => {
                if self.state == NodeState::Armed {
                    self.state = NodeState::Idle;
                    self.tare = None;
                    self.start_after_tare = false;
                }
            }
            CommandCode::ShuntCheck => {
                if matches!(self.state, NodeState::Idle | NodeState::Armed) && self.shunt == Shunt::Off {
                    self.shunt = Shunt::Before {
                        acc: [0.0; FORCE_CHANNELS],
                        n: 0,
                    };
                }
            }
            CommandCode::SendMeta => self.meta_due = true,
        }
    }

    /// Reads a pending conversion, runs timers and uploads, and transmits through `tx`
    /// (which returns false when it cannot take a frame). `now_ms` is a monotonic clock, `unix_s` the
    /// unit's wall clock.
    pub fn poll(&mut self, now_ms: u64, unix_s: u32, tx: &mut impl FnMut(&Frame) -> bool) -> Result<(), A::Error> {
        self.now_s = unix_s;
        if let Some(conv) = self.adc.poll()? {
            let mut mvv = [0f32; 4];
            for (ch, v) in mvv.iter_mut().enumerate().take(usize::from(conv.channels).min(4)) {
                *v = self.adc.mv_per_v(ch, conv.counts[ch]);
            }
            if let Some(out) = self.filter.push(mvv) {
                self.on_output(out, tx);
            }
        }
        if now_ms >= self.last_status_ms + u64::from(self.cfg.status_period_ms) {
            self.last_status_ms = now_ms;
            self.send_status(tx);
        }
        if self.state == NodeState::Logging
            && (self.meta_due || now_ms >= self.last_meta_ms + u64::from(self.cfg.meta_period_ms))
        {
            self.meta_due = false;
            self.last_meta_ms = now_ms;
            for m in self.meta_pages() {
                self.send(Message::RunMeta(m), tx);
            }
        }
        if self.state == NodeState::Uploading {
            let journal = &mut self.journal;
            self.upload.poll(journal, &mut |m| tx(&m.encode(UNIT_SA)));
            if !self.upload.is_active() {
                self.state = NodeState::Idle;
            }
        }
        Ok(())
    }

    fn send(&mut self, m: Message, tx: &mut impl FnMut(&Frame) -> bool) -> bool {
        let ok = tx(&m.encode(UNIT_SA));
        if !ok {
            self.errors |= error_flags::TX_OVERFLOW;
        }
        ok
    }

    fn send_status(&mut self, tx: &mut impl FnMut(&Frame) -> bool) {
        let fill = libm::roundf(self.journal.fill() * 200.0).clamp(0.0, 200.0) as u8;
        let s = Status {
            seq: self.seq_status,
            state: self.state,
            errors: self.errors & 0x0FFF,
            buffer_fill_half_pct: fill,
            dropped: self.dropped.min(u32::from(u16::MAX)) as u16,
            run: self.run,
        };
        self.seq_status = self.seq_status.wrapping_add(1);
        self.send(Message::Status(s), tx);
    }

    /// The metadata pages of the current run.
    pub fn meta_pages(&self) -> [RunMeta; 4 + FORCE_CHANNELS] {
        let tare_age = self
            .run_start_s
            .saturating_sub(self.cal.tare_time_s)
            .min(u32::from(u16::MAX)) as u16;
        let ch = |c: usize| RunMeta::Channel {
            channel: c as u8,
            tare_nv_per_v: self.last_tare.map(|t| t.zero_nv_per_v(c)).unwrap_or(0),
            shunt_dev_centi_pct: self.shunt_result[c].map(|r| r.deviation_centi_pct()).unwrap_or(0),
            shunt_flags: self.shunt_result[c].map(|r| r.flags()).unwrap_or(0),
        };
        [
            RunMeta::Ident {
                session: self.journal.session(),
                run: self.run,
                output_rate_hz: self.cfg.output_rate_hz() as u16,
                filter_kind: FILTER_KIND,
            },
            RunMeta::Versions {
                calib_hash: self.cal.hash(),
                fw_version: crate::FW_VERSION,
            },
            RunMeta::Filter {
                cutoff_centi_hz: libm::roundf(self.cfg.cutoff_hz * 100.0) as u32,
                adc_rate_hz: self.cfg.adc_rate_hz,
                decimation: self.cfg.decimation,
            },
            RunMeta::Times {
                start_time_s: self.run_start_s,
                tare_age_s: tare_age,
                channels: FORCE_CHANNELS as u8,
            },
            ch(0),
            ch(1),
            ch(2),
        ]
    }

    fn on_output(&mut self, out: [f32; 4], tx: &mut impl FnMut(&Frame) -> bool) {
        // The first outputs after power-up still hold the filter's start-up transient: a tare or
        // shunt check must not average them.
        let warm_up = 64 / u32::from(self.cfg.decimation.max(1)) + 1;
        if self.warm_outputs < warm_up {
            self.warm_outputs += 1;
            return;
        }
        let temp_c = self.cal.temperature_c(out[3]);
        let bridges = [out[0], out[1], out[2]];
        self.shunt_step(bridges);
        match self.state {
            NodeState::Armed => {
                if let Some(acc) = self.tare.as_mut() {
                    if acc.push(bridges, temp_c) {
                        if let Some(t) = acc.finish(self.now_s) {
                            self.cal.apply_tare(&t);
                            self.last_tare = Some(t);
                        }
                        self.tare = None;
                        if self.start_after_tare {
                            self.start_after_tare = false;
                            self.begin_run();
                        }
                    }
                }
            }
            NodeState::Logging => self.log_sample(bridges, temp_c, tx),
            _ => {}
        }
    }

    fn shunt_step(&mut self, b: [f32; FORCE_CHANNELS]) {
        let n_target = self.cfg.shunt_samples.max(1);
        // Settle for two filter lengths of output samples after switching.
        let settle = (64 / u32::from(self.cfg.decimation.max(1))) * 2 + 2;
        let mean = |acc: &[f64; FORCE_CHANNELS], n: u32| acc.map(|s| (s / f64::from(n)) as f32);
        self.shunt = match self.shunt {
            Shunt::Off => Shunt::Off,
            Shunt::Before { mut acc, n } => {
                for (a, v) in acc.iter_mut().zip(b) {
                    *a += f64::from(v);
                }
                if n + 1 >= n_target {
                    let _ = self.shunt_pin.set_high();
                    Shunt::Settle {
                        left: settle,
                        before: mean(&acc, n + 1),
                    }
                } else {
                    Shunt::Before { acc, n: n + 1 }
                }
            }
            Shunt::Settle { left, before } => {
                if left == 0 {
                    Shunt::On {
                        before,
                        acc: [0.0; FORCE_CHANNELS],
                        n: 0,
                    }
                } else {
                    Shunt::Settle { left: left - 1, before }
                }
            }
            Shunt::On { before, mut acc, n } => {
                for (a, v) in acc.iter_mut().zip(b) {
                    *a += f64::from(v);
                }
                if n + 1 >= n_target {
                    let _ = self.shunt_pin.set_low();
                    let on = mean(&acc, n + 1);
                    let mut fail = false;
                    for c in 0..FORCE_CHANNELS {
                        self.shunt_result[c] = self.cal.shunt_check(c, before[c], on[c]).ok();
                        fail |= self.shunt_result[c].is_some_and(|r| !r.passed);
                    }
                    if fail {
                        self.errors |= error_flags::SHUNT_FAIL;
                    } else {
                        self.errors &= !error_flags::SHUNT_FAIL;
                    }
                    Shunt::Off
                } else {
                    Shunt::On { before, acc, n: n + 1 }
                }
            }
        };
    }

    fn begin_run(&mut self) {
        self.run = self.journal.next_run();
        self.index = 0;
        self.dropped = 0;
        self.batch_len = 0;
        self.batch_first = 0;
        self.errors &= !(error_flags::OVERRANGE | error_flags::TX_OVERFLOW);
        self.run_start_s = self.now_s;
        let mut payload = [0u8; 8 * (4 + FORCE_CHANNELS)];
        for (chunk, m) in payload.chunks_exact_mut(8).zip(self.meta_pages()) {
            chunk.copy_from_slice(&Message::RunMeta(m).encode(UNIT_SA).data);
        }
        self.journal_result(|j, run| j.append(RecordKind::RunStart, run, &payload));
        self.meta_due = true;
        self.state = NodeState::Logging;
    }

    fn end_run(&mut self) {
        self.flush_batch();
        let summary = RunSummary {
            samples: self.index,
            dropped: self.dropped,
        };
        self.journal_result(|j, run| j.append_run_end(run, summary));
        self.state = NodeState::Idle;
    }

    fn journal_result(&mut self, f: impl FnOnce(&mut Journal<F>, u16) -> Result<(), JournalError>) -> bool {
        match f(&mut self.journal, self.run) {
            Ok(()) => true,
            Err(JournalError::Full) => {
                self.errors |= error_flags::JOURNAL_FULL;
                false
            }
            Err(_) => {
                self.errors |= error_flags::JOURNAL_IO;
                false
            }
        }
    }

    fn flush_batch(&mut self) {
        if self.batch_len == 0 {
            return;
        }
        let (first, n) = (self.batch_first, self.batch_len);
        let batch = self.batch;
        if !self.journal_result(|j, run| j.append_samples(run, first, &batch[..n])) {
            self.dropped = self.dropped.saturating_add(n as u32);
        }
        self.batch_len = 0;
    }

    fn log_sample(&mut self, b: [f32; FORCE_CHANNELS], temp_c: f32, tx: &mut impl FnMut(&Frame) -> bool) {
        let mut raw = [0i32; FORCE_CHANNELS];
        let mut flags = 0u8;
        for c in 0..FORCE_CHANNELS {
            let (r, over) = protocol::force_to_raw(self.cal.to_newton(c, b[c], temp_c));
            raw[c] = r;
            if over {
                flags |= 1 << c;
                self.errors |= error_flags::OVERRANGE;
            }
        }
        if !temp_c.is_finite() {
            flags |= sample_flags::TEMP_INVALID;
        }
        let temp_raw = protocol::temp_to_raw(temp_c);
        let idx16 = (self.index & 0xFFFF) as u16;
        let a = SampleA {
            seq: self.seq_a,
            index: idx16,
            draft_raw: raw[calib::DRAFT],
            vertical_raw: raw[calib::VERTICAL],
        };
        let bb = SampleB {
            seq: self.seq_b,
            index: idx16,
            lateral_raw: raw[calib::LATERAL],
            temp_raw,
            flags,
        };
        self.seq_a = self.seq_a.wrapping_add(1);
        self.seq_b = self.seq_b.wrapping_add(1);
        let sent_a = self.send(Message::SampleA(a), tx);
        let sent_b = self.send(Message::SampleB(bb), tx);
        if !(sent_a && sent_b) {
            self.dropped = self.dropped.saturating_add(1);
        }
        if self.batch_len == 0 {
            self.batch_first = self.index;
        }
        self.batch[self.batch_len] = StoredSample {
            draft_raw: raw[calib::DRAFT],
            vertical_raw: raw[calib::VERTICAL],
            lateral_raw: raw[calib::LATERAL],
            temp_raw,
            flags,
        };
        self.batch_len += 1;
        if self.batch_len == MAX_SAMPLES_PER_RECORD {
            self.flush_batch();
        }
        self.index = self.index.wrapping_add(1);
    }
}
