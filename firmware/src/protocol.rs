//! The wire protocol: every frame the DAQ unit and the host exchange.
//!
//! Ids are 29-bit and J1939-shaped: priority 6, PDU2 (Proprietary B, PGN 0xFF00–0xFFFF), the sender's
//! source address in the low byte. All signals are little-endian bit fields of the 8 data bytes (bit 0
//! is the LSB of byte 0), exactly as `shovel-daq.dbc` describes them with `@1`. This module is the only
//! place a frame's meaning is defined; the host decodes with this same code.

/// Source address of the DAQ unit.
pub const UNIT_SA: u8 = 0x81;
/// Source address the host tool uses (J1939: off-board diagnostic-service tool #1).
pub const HOST_SA: u8 = 0xF9;
/// Priority of every frame of ours (J1939 default for proprietary messages).
pub const PRIORITY: u8 = 6;

/// Resolution of every force signal, N per bit.
pub const FORCE_SCALE_N: f64 = 0.05;
/// Resolution of the bridge temperature, °C per bit.
pub const TEMP_SCALE_C: f64 = 0.01;
/// Raw force range of the 20-bit signed force signals.
pub const FORCE_RAW_MAX: i32 = (1 << 19) - 1;
/// Smallest raw force value.
pub const FORCE_RAW_MIN: i32 = -(1 << 19);
/// Bytes per upload block: 64 data packets of 7 bytes.
pub const UPLOAD_BLOCK_SIZE: usize = 7 * UPLOAD_PACKETS_PER_BLOCK;
/// Data packets per upload block.
pub const UPLOAD_PACKETS_PER_BLOCK: usize = 64;

/// Proprietary B PGNs of the messages.
pub mod pgn {
    /// Host → unit commands.
    pub const COMMAND: u16 = 0xFF00;
    /// Unit status / heartbeat.
    pub const STATUS: u16 = 0xFF01;
    /// Run metadata, multiplexed pages.
    pub const RUN_META: u16 = 0xFF02;
    /// Sample frame A: draft and vertical force.
    pub const SAMPLE_A: u16 = 0xFF10;
    /// Sample frame B: lateral force, bridge temperature, flags.
    pub const SAMPLE_B: u16 = 0xFF11;
    /// Host → unit upload control.
    pub const UPLOAD_CTL: u16 = 0xFF20;
    /// Unit → host upload data packet.
    pub const UPLOAD_DATA: u16 = 0xFF21;
    /// Unit → host upload block end / run info.
    pub const UPLOAD_BLOCK: u16 = 0xFF22;
}

/// A classic CAN frame as our protocol sends it (always 29-bit, 8 data bytes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Frame {
    /// 29-bit identifier.
    pub id: u32,
    /// Data length code (0–8).
    pub len: u8,
    /// Payload; bytes past `len` are zero.
    pub data: [u8; 8],
}

impl Frame {
    /// The payload actually carried.
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len.min(8))]
    }
}

/// Builds a 29-bit id from a PGN and source address at our priority.
pub const fn make_id(pgn: u16, sa: u8) -> u32 {
    ((PRIORITY as u32) << 26) | ((pgn as u32) << 8) | sa as u32
}

/// Splits a 29-bit id into (priority, PGN, source address). The PGN includes the data page bits.
pub const fn split_id(id: u32) -> (u8, u32, u8) {
    (((id >> 26) & 7) as u8, (id >> 8) & 0x3FFFF, (id & 0xFF) as u8)
}

/// Why a frame could not be decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// The id is not one of ours (wrong PGN or not extended).
    UnknownId(u32),
    /// The DLC is not what the message needs.
    WrongDlc {
        /// The PGN of the message.
        pgn: u16,
        /// DLC required.
        expected: u8,
        /// DLC received.
        got: u8,
    },
    /// A field holds a value the protocol does not define.
    BadField {
        /// The PGN of the message.
        pgn: u16,
        /// The field's name as in the DBC.
        field: &'static str,
        /// The raw value.
        value: u32,
    },
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DecodeError::UnknownId(id) => write!(f, "unknown frame id {id:08X}"),
            DecodeError::WrongDlc { pgn, expected, got } => {
                write!(f, "PGN {pgn:04X}: DLC {got}, expected {expected}")
            }
            DecodeError::BadField { pgn, field, value } => {
                write!(f, "PGN {pgn:04X}: field {field} has undefined value {value}")
            }
        }
    }
}

/// Reads `len` bits starting at bit `start` (little-endian numbering) as unsigned.
pub fn get_bits(data: &[u8; 8], start: u32, len: u32) -> u64 {
    let word = u64::from_le_bytes(*data);
    let mask = if len == 64 { u64::MAX } else { (1u64 << len) - 1 };
    (word >> start) & mask
}

/// Reads `len` bits as a two's-complement signed value.
pub fn get_bits_signed(data: &[u8; 8], start: u32, len: u32) -> i64 {
    let raw = get_bits(data, start, len);
    let shift = 64 - len;
    ((raw << shift) as i64) >> shift
}

/// Writes the low `len` bits of `value` at bit `start`.
pub fn put_bits(data: &mut [u8; 8], start: u32, len: u32, value: u64) {
    let mut word = u64::from_le_bytes(*data);
    let mask = if len == 64 { u64::MAX } else { (1u64 << len) - 1 };
    word &= !(mask << start);
    word |= (value & mask) << start;
    *data = word.to_le_bytes();
}

/// Converts newtons to a raw force value, saturating; returns (raw, overrange).
pub fn force_to_raw(newton: f32) -> (i32, bool) {
    let scaled = libm::roundf(newton / FORCE_SCALE_N as f32);
    if scaled.is_nan() {
        return (0, true);
    }
    if scaled > FORCE_RAW_MAX as f32 {
        (FORCE_RAW_MAX, true)
    } else if scaled < FORCE_RAW_MIN as f32 {
        (FORCE_RAW_MIN, true)
    } else {
        (scaled as i32, false)
    }
}

/// Converts °C to raw temperature, saturating at the i16 range.
pub fn temp_to_raw(celsius: f32) -> i16 {
    let scaled = libm::roundf(celsius / TEMP_SCALE_C as f32);
    if scaled.is_nan() {
        i16::MIN
    } else {
        scaled.clamp(i16::MIN as f32, i16::MAX as f32) as i16
    }
}

/// The unit's state as reported in the status frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum NodeState {
    /// Powered, not measuring.
    Idle = 0,
    /// Tared and ready; waiting for start.
    Armed = 1,
    /// Acquiring and journaling a run.
    Logging = 2,
    /// Streaming a stored run to the host.
    Uploading = 3,
    /// Stopped on an error.
    Fault = 4,
}

impl NodeState {
    fn from_raw(v: u64) -> Option<Self> {
        Some(match v {
            0 => NodeState::Idle,
            1 => NodeState::Armed,
            2 => NodeState::Logging,
            3 => NodeState::Uploading,
            4 => NodeState::Fault,
            _ => return None,
        })
    }
}

/// Error flags of the status frame (12 bits).
pub mod error_flags {
    /// The ADC stopped delivering samples in time.
    pub const ADC_TIMEOUT: u16 = 1 << 0;
    /// A force channel saturated.
    pub const OVERRANGE: u16 = 1 << 1;
    /// The journal is full; samples are no longer stored.
    pub const JOURNAL_FULL: u16 = 1 << 2;
    /// A journal write failed.
    pub const JOURNAL_IO: u16 = 1 << 3;
    /// The CAN transmit queue overflowed; frames were dropped.
    pub const TX_OVERFLOW: u16 = 1 << 4;
    /// The calibration record was missing or failed its CRC.
    pub const CALIBRATION: u16 = 1 << 5;
    /// The last shunt check was outside tolerance.
    pub const SHUNT_FAIL: u16 = 1 << 6;
}

/// Sample-flag bits of sample frame B.
pub mod sample_flags {
    /// Draft saturated the signal range.
    pub const DRAFT_OVERRANGE: u8 = 1 << 0;
    /// Vertical force saturated.
    pub const VERTICAL_OVERRANGE: u8 = 1 << 1;
    /// Lateral force saturated.
    pub const LATERAL_OVERRANGE: u8 = 1 << 2;
    /// Temperature reading invalid.
    pub const TEMP_INVALID: u8 = 1 << 3;
}

/// Sample frame A: draft and vertical force of one output sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SampleA {
    /// Rolling counter of this message (increments per frame, wraps at 256).
    pub seq: u8,
    /// Low 16 bits of the run's sample index.
    pub index: u16,
    /// Draft (horizontal, positive opposing travel), raw ×0.05 N.
    pub draft_raw: i32,
    /// Vertical force (positive downwards on the tool), raw ×0.05 N.
    pub vertical_raw: i32,
}

/// Sample frame B: lateral force, bridge temperature and flags of the same sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SampleB {
    /// Rolling counter of this message.
    pub seq: u8,
    /// Low 16 bits of the run's sample index.
    pub index: u16,
    /// Lateral force, raw ×0.05 N.
    pub lateral_raw: i32,
    /// Bridge temperature, raw ×0.01 °C.
    pub temp_raw: i16,
    /// `sample_flags` bits.
    pub flags: u8,
}

/// Status / heartbeat.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Status {
    /// Rolling counter of this message.
    pub seq: u8,
    /// Node state.
    pub state: NodeState,
    /// `error_flags` bits.
    pub errors: u16,
    /// Journal fill, 0.5 % per bit (0–200).
    pub buffer_fill_half_pct: u8,
    /// Samples dropped in this run (not journaled or not sent), saturating.
    pub dropped: u16,
    /// Current or last run number.
    pub run: u16,
}

/// Host → unit command codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum CommandCode {
    /// Tare and arm.
    Arm = 1,
    /// Start a run (arms first if needed).
    Start = 2,
    /// Stop the run.
    Stop = 3,
    /// Tare only.
    Tare = 4,
    /// Run the shunt-calibration check.
    ShuntCheck = 5,
    /// Back to idle.
    Disarm = 6,
    /// Re-send the run metadata pages.
    SendMeta = 7,
}

impl CommandCode {
    fn from_raw(v: u64) -> Option<Self> {
        Some(match v {
            1 => CommandCode::Arm,
            2 => CommandCode::Start,
            3 => CommandCode::Stop,
            4 => CommandCode::Tare,
            5 => CommandCode::ShuntCheck,
            6 => CommandCode::Disarm,
            7 => CommandCode::SendMeta,
            _ => return None,
        })
    }
}

/// A command from the host.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Command {
    /// What to do.
    pub code: CommandCode,
    /// Command argument (e.g. tare sample count; 0 = default).
    pub arg: u16,
}

/// One page of the multiplexed run-metadata message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunMeta {
    /// Page 0: identity and output rate.
    Ident {
        /// Power-cycle counter of the unit.
        session: u16,
        /// Run counter.
        run: u16,
        /// Output sample rate in Hz.
        output_rate_hz: u16,
        /// Low-pass filter kind (1 = windowed-sinc FIR).
        filter_kind: u8,
    },
    /// Page 1: calibration hash and firmware version.
    Versions {
        /// CRC-32 of the calibration record in force.
        calib_hash: u32,
        /// Firmware version, major<<16 | minor<<8 | patch.
        fw_version: u32,
    },
    /// Page 2: filter details.
    Filter {
        /// Anti-alias cut-off, 0.01 Hz per bit.
        cutoff_centi_hz: u32,
        /// ADC conversion rate in Hz.
        adc_rate_hz: u32,
        /// Decimation factor.
        decimation: u8,
    },
    /// Page 3: device time at run start and tare time (unix seconds, unit clock).
    Times {
        /// Device clock at run start.
        start_time_s: u32,
        /// Seconds between tare and run start.
        tare_age_s: u16,
        /// Number of force channels described by the channel pages.
        channels: u8,
    },
    /// Pages 4..: per force channel tare and shunt result.
    Channel {
        /// Channel number (0 draft, 1 vertical, 2 lateral).
        channel: u8,
        /// Tare zero in nV/V (1e-6 mV/V).
        tare_nv_per_v: i32,
        /// Shunt check deviation from target, 0.01 % per bit.
        shunt_dev_centi_pct: i16,
        /// bit 0 shunt checked, bit 1 shunt passed.
        shunt_flags: u8,
    },
}

/// First page number of the per-channel metadata pages.
pub const META_CHANNEL_PAGE0: u8 = 4;

/// Upload control codes (host → unit).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum UploadCode {
    /// List stored runs: the unit replies one `RunEntry` per run, then `ListEnd`.
    List = 1,
    /// Start (or resume) streaming `run` from `block`.
    Start = 2,
    /// Block `block` of `run` was received intact.
    Ack = 3,
    /// Stop the transfer.
    Abort = 4,
}

impl UploadCode {
    fn from_raw(v: u64) -> Option<Self> {
        Some(match v {
            1 => UploadCode::List,
            2 => UploadCode::Start,
            3 => UploadCode::Ack,
            4 => UploadCode::Abort,
            _ => return None,
        })
    }
}

/// Upload control from the host.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UploadCtl {
    /// What to do.
    pub code: UploadCode,
    /// Run number.
    pub run: u16,
    /// Block number.
    pub block: u16,
}

/// One 7-byte packet of an upload block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UploadData {
    /// Packet number within the block (0–63).
    pub packet: u8,
    /// Seven payload bytes (the last packet of a block is zero-padded).
    pub bytes: [u8; 7],
}

/// Upload block-level messages (unit → host).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UploadBlock {
    /// Block `block` is complete: `len` bytes with this CRC-32.
    BlockEnd {
        /// Block number.
        block: u16,
        /// Bytes in the block.
        len: u16,
        /// CRC-32 (IEEE) of the block's bytes.
        crc: u32,
    },
    /// Size of a run about to be streamed.
    RunInfo {
        /// Run number.
        run: u16,
        /// Total bytes of the run's journal records.
        total_len: u32,
    },
    /// One stored run (reply to `List`).
    RunEntry {
        /// Run number.
        run: u16,
        /// Session it was recorded in.
        session: u16,
        /// Number of samples stored, saturating at 65535.
        samples: u32,
    },
    /// End of the run list.
    ListEnd {
        /// Number of runs listed.
        count: u16,
    },
    /// The requested run does not exist or cannot be read.
    NotFound {
        /// Run number asked for.
        run: u16,
    },
}

/// Every message of the protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Message {
    /// Host command.
    Command(Command),
    /// Status / heartbeat.
    Status(Status),
    /// Run metadata page.
    RunMeta(RunMeta),
    /// Sample frame A.
    SampleA(SampleA),
    /// Sample frame B.
    SampleB(SampleB),
    /// Upload control.
    UploadCtl(UploadCtl),
    /// Upload data packet.
    UploadData(UploadData),
    /// Upload block message.
    UploadBlock(UploadBlock),
}

impl Message {
    /// The message's PGN.
    pub fn pgn(&self) -> u16 {
        match self {
            Message::Command(_) => pgn::COMMAND,
            Message::Status(_) => pgn::STATUS,
            Message::RunMeta(_) => pgn::RUN_META,
            Message::SampleA(_) => pgn::SAMPLE_A,
            Message::SampleB(_) => pgn::SAMPLE_B,
            Message::UploadCtl(_) => pgn::UPLOAD_CTL,
            Message::UploadData(_) => pgn::UPLOAD_DATA,
            Message::UploadBlock(_) => pgn::UPLOAD_BLOCK,
        }
    }

    /// Encodes the message into a frame sent from `sa`.
    pub fn encode(&self, sa: u8) -> Frame {
        let mut d = [0u8; 8];
        match *self {
            Message::Command(c) => {
                put_bits(&mut d, 0, 8, c.code as u64);
                put_bits(&mut d, 8, 16, c.arg.into());
            }
            Message::Status(s) => {
                put_bits(&mut d, 0, 8, s.seq.into());
                put_bits(&mut d, 8, 4, s.state as u64);
                put_bits(&mut d, 12, 12, s.errors.into());
                put_bits(&mut d, 24, 8, s.buffer_fill_half_pct.into());
                put_bits(&mut d, 32, 16, s.dropped.into());
                put_bits(&mut d, 48, 16, s.run.into());
            }
            Message::RunMeta(m) => encode_meta(&mut d, m),
            Message::SampleA(s) => {
                put_bits(&mut d, 0, 8, s.seq.into());
                put_bits(&mut d, 8, 16, s.index.into());
                put_bits(&mut d, 24, 20, s.draft_raw as u64);
                put_bits(&mut d, 44, 20, s.vertical_raw as u64);
            }
            Message::SampleB(s) => {
                put_bits(&mut d, 0, 8, s.seq.into());
                put_bits(&mut d, 8, 16, s.index.into());
                put_bits(&mut d, 24, 20, s.lateral_raw as u64);
                put_bits(&mut d, 44, 16, s.temp_raw as u16 as u64);
                put_bits(&mut d, 60, 4, s.flags.into());
            }
            Message::UploadCtl(u) => {
                put_bits(&mut d, 0, 8, u.code as u64);
                put_bits(&mut d, 8, 16, u.run.into());
                put_bits(&mut d, 24, 16, u.block.into());
            }
            Message::UploadData(p) => {
                d[0] = p.packet;
                d[1..].copy_from_slice(&p.bytes);
            }
            Message::UploadBlock(b) => encode_block(&mut d, b),
        }
        Frame {
            id: make_id(self.pgn(), sa),
            len: 8,
            data: d,
        }
    }

    /// Decodes a frame; returns the message and its sender's source address.
    pub fn decode(frame: &Frame) -> Result<(Message, u8), DecodeError> {
        let (_, pgn_raw, sa) = split_id(frame.id);
        if frame.id > 0x1FFF_FFFF || !(0xFF00..=0xFFFF).contains(&pgn_raw) {
            return Err(DecodeError::UnknownId(frame.id));
        }
        let pgn = pgn_raw as u16;
        let known = matches!(
            pgn,
            pgn::COMMAND
                | pgn::STATUS
                | pgn::RUN_META
                | pgn::SAMPLE_A
                | pgn::SAMPLE_B
                | pgn::UPLOAD_CTL
                | pgn::UPLOAD_DATA
                | pgn::UPLOAD_BLOCK
        );
        if !known {
            return Err(DecodeError::UnknownId(frame.id));
        }
        if frame.len != 8 {
            return Err(DecodeError::WrongDlc {
                pgn,
                expected: 8,
                got: frame.len,
            });
        }
        let d = &frame.data;
        let bad = |field, value: u64| DecodeError::BadField {
            pgn,
            field,
            value: value as u32,
        };
        let msg = match pgn {
            pgn::COMMAND => {
                let raw = get_bits(d, 0, 8);
                Message::Command(Command {
                    code: CommandCode::from_raw(raw).ok_or(bad("Code", raw))?,
                    arg: get_bits(d, 8, 16) as u16,
                })
            }
            pgn::STATUS => {
                let st = get_bits(d, 8, 4);
                Message::Status(Status {
                    seq: get_bits(d, 0, 8) as u8,
                    state: NodeState::from_raw(st).ok_or(bad("State", st))?,
                    errors: get_bits(d, 12, 12) as u16,
                    buffer_fill_half_pct: get_bits(d, 24, 8) as u8,
                    dropped: get_bits(d, 32, 16) as u16,
                    run: get_bits(d, 48, 16) as u16,
                })
            }
            pgn::RUN_META => Message::RunMeta(decode_meta(d).map_err(|v| bad("Page", v))?),
            pgn::SAMPLE_A => Message::SampleA(SampleA {
                seq: get_bits(d, 0, 8) as u8,
                index: get_bits(d, 8, 16) as u16,
                draft_raw: get_bits_signed(d, 24, 20) as i32,
                vertical_raw: get_bits_signed(d, 44, 20) as i32,
            }),
            pgn::SAMPLE_B => Message::SampleB(SampleB {
                seq: get_bits(d, 0, 8) as u8,
                index: get_bits(d, 8, 16) as u16,
                lateral_raw: get_bits_signed(d, 24, 20) as i32,
                temp_raw: get_bits_signed(d, 44, 16) as i16,
                flags: get_bits(d, 60, 4) as u8,
            }),
            pgn::UPLOAD_CTL => {
                let raw = get_bits(d, 0, 8);
                Message::UploadCtl(UploadCtl {
                    code: UploadCode::from_raw(raw).ok_or(bad("Code", raw))?,
                    run: get_bits(d, 8, 16) as u16,
                    block: get_bits(d, 24, 16) as u16,
                })
            }
            pgn::UPLOAD_DATA => {
                if usize::from(d[0]) >= UPLOAD_PACKETS_PER_BLOCK {
                    return Err(bad("Packet", d[0].into()));
                }
                let mut bytes = [0u8; 7];
                bytes.copy_from_slice(&d[1..]);
                Message::UploadData(UploadData { packet: d[0], bytes })
            }
            _ => Message::UploadBlock(decode_block(d).map_err(|v| bad("Kind", v))?),
        };
        Ok((msg, sa))
    }
}

fn encode_meta(d: &mut [u8; 8], m: RunMeta) {
    match m {
        RunMeta::Ident {
            session,
            run,
            output_rate_hz,
            filter_kind,
        } => {
            put_bits(d, 0, 8, 0);
            put_bits(d, 8, 16, session.into());
            put_bits(d, 24, 16, run.into());
            put_bits(d, 40, 16, output_rate_hz.into());
            put_bits(d, 56, 8, filter_kind.into());
        }
        RunMeta::Versions { calib_hash, fw_version } => {
            put_bits(d, 0, 8, 1);
            put_bits(d, 8, 32, calib_hash.into());
            put_bits(d, 40, 24, fw_version.into());
        }
        RunMeta::Filter {
            cutoff_centi_hz,
            adc_rate_hz,
            decimation,
        } => {
            put_bits(d, 0, 8, 2);
            put_bits(d, 8, 24, cutoff_centi_hz.into());
            put_bits(d, 32, 24, adc_rate_hz.into());
            put_bits(d, 56, 8, decimation.into());
        }
        RunMeta::Times {
            start_time_s,
            tare_age_s,
            channels,
        } => {
            put_bits(d, 0, 8, 3);
            put_bits(d, 8, 32, start_time_s.into());
            put_bits(d, 40, 16, tare_age_s.into());
            put_bits(d, 56, 8, channels.into());
        }
        RunMeta::Channel {
            channel,
            tare_nv_per_v,
            shunt_dev_centi_pct,
            shunt_flags,
        } => {
            put_bits(d, 0, 8, u64::from(META_CHANNEL_PAGE0 + channel));
            put_bits(d, 8, 32, tare_nv_per_v as u32 as u64);
            put_bits(d, 40, 16, shunt_dev_centi_pct as u16 as u64);
            put_bits(d, 56, 8, shunt_flags.into());
        }
    }
}

/// Number of force channels that have a metadata page.
pub const META_CHANNELS: u8 = 3;

fn decode_meta(d: &[u8; 8]) -> Result<RunMeta, u64> {
    let page = get_bits(d, 0, 8);
    Ok(match page {
        0 => RunMeta::Ident {
            session: get_bits(d, 8, 16) as u16,
            run: get_bits(d, 24, 16) as u16,
            output_rate_hz: get_bits(d, 40, 16) as u16,
            filter_kind: get_bits(d, 56, 8) as u8,
        },
        1 => RunMeta::Versions {
            calib_hash: get_bits(d, 8, 32) as u32,
            fw_version: get_bits(d, 40, 24) as u32,
        },
        2 => RunMeta::Filter {
            cutoff_centi_hz: get_bits(d, 8, 24) as u32,
            adc_rate_hz: get_bits(d, 32, 24) as u32,
            decimation: get_bits(d, 56, 8) as u8,
        },
        3 => RunMeta::Times {
            start_time_s: get_bits(d, 8, 32) as u32,
            tare_age_s: get_bits(d, 40, 16) as u16,
            channels: get_bits(d, 56, 8) as u8,
        },
        p if p >= u64::from(META_CHANNEL_PAGE0) && p < u64::from(META_CHANNEL_PAGE0 + META_CHANNELS) => {
            RunMeta::Channel {
                channel: (p - u64::from(META_CHANNEL_PAGE0)) as u8,
                tare_nv_per_v: get_bits_signed(d, 8, 32) as i32,
                shunt_dev_centi_pct: get_bits_signed(d, 40, 16) as i16,
                shunt_flags: get_bits(d, 56, 8) as u8,
            }
        }
        other => return Err(other),
    })
}

fn encode_block(d: &mut [u8; 8], b: UploadBlock) {
    match b {
        UploadBlock::BlockEnd { block, len, crc } => {
            put_bits(d, 0, 4, 0);
            put_bits(d, 4, 12, len.into());
            put_bits(d, 16, 16, block.into());
            put_bits(d, 32, 32, crc.into());
        }
        UploadBlock::RunInfo { run, total_len } => {
            put_bits(d, 0, 4, 1);
            put_bits(d, 16, 16, run.into());
            put_bits(d, 32, 32, total_len.into());
        }
        UploadBlock::RunEntry { run, session, samples } => {
            put_bits(d, 0, 4, 2);
            put_bits(d, 16, 16, run.into());
            put_bits(d, 32, 16, session.into());
            put_bits(d, 48, 16, u64::from(samples.min(0xFFFF)));
        }
        UploadBlock::ListEnd { count } => {
            put_bits(d, 0, 4, 3);
            put_bits(d, 16, 16, count.into());
        }
        UploadBlock::NotFound { run } => {
            put_bits(d, 0, 4, 4);
            put_bits(d, 16, 16, run.into());
        }
    }
}

fn decode_block(d: &[u8; 8]) -> Result<UploadBlock, u64> {
    let kind = get_bits(d, 0, 4);
    Ok(match kind {
        0 => UploadBlock::BlockEnd {
            len: get_bits(d, 4, 12) as u16,
            block: get_bits(d, 16, 16) as u16,
            crc: get_bits(d, 32, 32) as u32,
        },
        1 => UploadBlock::RunInfo {
            run: get_bits(d, 16, 16) as u16,
            total_len: get_bits(d, 32, 32) as u32,
        },
        2 => UploadBlock::RunEntry {
            run: get_bits(d, 16, 16) as u16,
            session: get_bits(d, 32, 16) as u16,
            samples: get_bits(d, 48, 16) as u32,
        },
        3 => UploadBlock::ListEnd {
            count: get_bits(d, 16, 16) as u16,
        },
        4 => UploadBlock::NotFound {
            run: get_bits(d, 16, 16) as u16,
        },
        other => return Err(other),
    })
}

/// Bus load of a stream of extended 8-byte data frames, worst case with bit stuffing.
///
/// An extended data frame with 8 bytes has 128 bits plus 3 bits of interframe space; stuffing can add
/// one bit per 4 of the 54+64 stuffable bits, at most 29 bits. The typical load (no stuffing) is
/// `frames_per_s * 131 / bitrate`.
pub fn bus_load(frames_per_s: f64, bitrate: f64, worst_case: bool) -> f64 {
    let bits = if worst_case { 131.0 + 29.0 } else { 131.0 };
    frames_per_s * bits / bitrate
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn id_layout_is_j1939_proprietary_b() {
        let id = make_id(pgn::SAMPLE_A, UNIT_SA);
        assert_eq!(id, 0x18FF_1081);
        assert_eq!(split_id(id), (6, 0xFF10, 0x81));
    }

    #[test]
    fn sample_frames_round_trip_with_signs() {
        let a = SampleA {
            seq: 255,
            index: 0xBEEF,
            draft_raw: FORCE_RAW_MIN,
            vertical_raw: FORCE_RAW_MAX,
        };
        let f = Message::SampleA(a).encode(UNIT_SA);
        assert_eq!(Message::decode(&f).unwrap(), (Message::SampleA(a), UNIT_SA));
        let b = SampleB {
            seq: 1,
            index: 2,
            lateral_raw: -3,
            temp_raw: -2500,
            flags: 0b1010,
        };
        let f = Message::SampleB(b).encode(UNIT_SA);
        assert_eq!(Message::decode(&f).unwrap().0, Message::SampleB(b));
    }

    #[test]
    fn force_conversion_saturates_and_flags() {
        assert_eq!(force_to_raw(2397.62), (47952, false));
        assert_eq!(force_to_raw(1e9), (FORCE_RAW_MAX, true));
        assert_eq!(force_to_raw(-1e9), (FORCE_RAW_MIN, true));
        assert_eq!(force_to_raw(f32::NAN), (0, true));
    }

    #[test]
    fn wrong_dlc_and_unknown_ids_are_errors() {
        let mut f = Message::Command(Command {
            code: CommandCode::Start,
            arg: 0,
        })
        .encode(HOST_SA);
        f.len = 7;
        assert!(matches!(Message::decode(&f), Err(DecodeError::WrongDlc { got: 7, .. })));
        let f = Frame {
            id: make_id(0xFF55, 0x81),
            len: 8,
            data: [0; 8],
        };
        assert!(matches!(Message::decode(&f), Err(DecodeError::UnknownId(_))));
    }

    proptest::proptest! {
        #[test]
        fn decode_never_panics_and_reencodes_what_it_accepts(id in 0u32..0x2000_0000, len in 0u8..=15, data in proptest::array::uniform8(0u8..)) {
            let f = Frame { id, len, data };
            if let Ok((m, sa)) = Message::decode(&f) {
                // Whatever decodes re-encodes to a frame that decodes to the same message.
                let g = m.encode(sa);
                proptest::prop_assert_eq!(Message::decode(&g).unwrap(), (m, sa));
            }
        }

        #[test]
        fn sample_frames_round_trip(seq: u8, index: u16, d in FORCE_RAW_MIN..=FORCE_RAW_MAX, v in FORCE_RAW_MIN..=FORCE_RAW_MAX) {
            let a = SampleA { seq, index, draft_raw: d, vertical_raw: v };
            proptest::prop_assert_eq!(Message::decode(&Message::SampleA(a).encode(UNIT_SA)).unwrap().0, Message::SampleA(a));
        }
    }

    #[test]
    fn default_bus_load_is_under_half_at_250k() {
        // 200 Hz output, two sample frames per sample, 2 Hz status.
        let fps = 200.0 * 2.0 + 2.0;
        assert!(bus_load(fps, 250_000.0, true) < 0.5);
    }
}
