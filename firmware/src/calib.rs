//! Calibration: mV/V → newtons for the three force channels, plus the temperature channel.
//!
//! Per force channel (0 draft, 1 vertical, 2 lateral):
//! `F = (r − (z + k·(T − T_tare))) · s`, with `r` the bridge reading in mV/V, `z` the zero (tare)
//! in mV/V, `k` the zero's temperature coefficient in mV/V per °C, `T_tare` the temperature at
//! tare and `s` the span in N per mV/V (from [`two_point`]). The temperature channel is linear:
//! `T = offset + slope · reading`.
//!
//! The [`Calibration`] record is what the unit keeps in flash and what the run metadata names by
//! its [`Calibration::hash`]: the tare is part of it (it is the zero in force), and is also sent
//! on its own (value, time) in the run metadata so it is never silently baked into data.
//!
//! Record layout ([`RECORD_LEN`] bytes, little-endian):
//!
//! | offset | field |
//! |---|---|
//! | 0 | magic `b"SCAL"` |
//! | 4 | version u16 ([`RECORD_VERSION`]), 6: reserved u16 = 0 |
//! | 8 | unit serial u32, 12: span-calibration time u32 (unix s) |
//! | 16 + 16·ch | zero f32 mV/V, span f32 N/(mV/V), zero tempco f32 mV/V/°C, shunt target f32 mV/V |
//! | 64 | temperature offset f32 °C, 68: temperature slope f32 °C/unit |
//! | 72 | tare temperature f32 °C, 76: tare time u32 (unix s) |
//! | 80 | shunt tolerance f32 %, 84: reserved 8 bytes = 0 |
//! | 92 | CRC-32 (zlib) of bytes 0..92 |

use crate::crc::crc32;
use embedded_storage::nor_flash::{NorFlash, ReadNorFlash};

/// Number of force channels.
pub const FORCE_CHANNELS: usize = 3;
/// Channel number of draft (horizontal force, positive opposing travel).
pub const DRAFT: usize = 0;
/// Channel number of the vertical force.
pub const VERTICAL: usize = 1;
/// Channel number of the lateral force.
pub const LATERAL: usize = 2;
/// Tare samples when a command asks for the default (0).
pub const DEFAULT_TARE_SAMPLES: u32 = 256;

/// Bytes of a serialised record.
pub const RECORD_LEN: usize = 96;
/// Record format version.
pub const RECORD_VERSION: u16 = 1;
/// Record magic.
pub const RECORD_MAGIC: [u8; 4] = *b"SCAL";
/// Offset of the CRC trailer.
const CRC_AT: usize = RECORD_LEN - 4;
/// Largest write/read granule `store`/`load` support (the record is padded to it).
const MAX_GRANULE_BUF: usize = 256;

/// Calibration errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CalError {
    /// The two calibration points have the same bridge reading.
    Degenerate,
    /// An input was NaN or infinite.
    NotFinite,
    /// Channel number past the force channels.
    BadChannel,
}

/// Why a record could not be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordError {
    /// Not [`RECORD_LEN`] bytes.
    Length,
    /// All 0xFF: nothing was ever stored there.
    Blank,
    /// The CRC trailer does not match.
    Crc {
        /// CRC in the trailer.
        stored: u32,
        /// CRC of the contents.
        computed: u32,
    },
    /// Intact, but not a calibration record.
    Magic,
    /// Intact, but of another format version.
    Version(u16),
    /// A stored number is NaN or infinite.
    BadValue,
}

/// Why a record could not be stored or loaded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StoreError<E> {
    /// The flash driver failed.
    Flash(E),
    /// The stored bytes are not a valid record.
    Record(RecordError),
    /// The offset is not sector aligned, or the flash's write/read granule is not supported.
    Alignment,
    /// What was read back after writing differs from what was written.
    Verify,
}

/// Calibration of one force channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelCal {
    /// Bridge output at zero load, mV/V, at the tare temperature.
    pub zero_mv_per_v: f32,
    /// Span, N per mV/V.
    pub span_n_per_mv_per_v: f32,
    /// Drift of the zero with temperature, mV/V per °C.
    pub zero_tempco_mv_per_v_per_c: f32,
    /// Bridge output shift expected when the shunt resistor is switched in, mV/V.
    pub shunt_target_mv_per_v: f32,
}

impl Default for ChannelCal {
    /// Uncalibrated: zero 0, span 1 N per mV/V, no temperature drift, no shunt target.
    fn default() -> Self {
        ChannelCal {
            zero_mv_per_v: 0.0,
            span_n_per_mv_per_v: 1.0,
            zero_tempco_mv_per_v_per_c: 0.0,
            shunt_target_mv_per_v: 0.0,
        }
    }
}

/// The linear temperature channel: `T = offset_c + slope_c_per_unit · reading`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TempChannel {
    /// Temperature at a reading of zero, °C.
    pub offset_c: f32,
    /// °C per unit of the reading (e.g. per volt of the sensor output).
    pub slope_c_per_unit: f32,
}

impl TempChannel {
    /// Converts a reading to °C.
    pub fn to_celsius(&self, reading: f32) -> f32 {
        self.offset_c + self.slope_c_per_unit * reading
    }
}

impl Default for TempChannel {
    /// A TMP235-style sensor read in volts: 10 mV/°C, 500 mV at 0 °C.
    fn default() -> Self {
        TempChannel {
            offset_c: -50.0,
            slope_c_per_unit: 100.0,
        }
    }
}

/// Result of a two-point calibration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoPoint {
    /// Span, N per mV/V.
    pub span_n_per_mv_per_v: f32,
    /// Bridge reading at zero force, mV/V.
    pub zero_mv_per_v: f32,
}

/// Span and zero from two (reading mV/V, force N) points.
pub fn two_point(p0: (f32, f32), p1: (f32, f32)) -> Result<TwoPoint, CalError> {
    let (r0, f0) = (f64::from(p0.0), f64::from(p0.1));
    let (r1, f1) = (f64::from(p1.0), f64::from(p1.1));
    if !(r0.is_finite() && f0.is_finite() && r1.is_finite() && f1.is_finite()) {
        return Err(CalError::NotFinite);
    }
    let dr = r1 - r0;
    let span = (f1 - f0) / dr;
    if dr == 0.0 || !span.is_finite() || span == 0.0 {
        return Err(CalError::Degenerate);
    }
    Ok(TwoPoint {
        span_n_per_mv_per_v: span as f32,
        zero_mv_per_v: (r0 - f0 / span) as f32,
    })
}

/// Exact output change of a full bridge of four equal arms of `bridge_ohm` when one arm is
/// shunted by `shunt_ohm`, mV/V: `−R / (2 (2 R_s + R)) · 1000`.
///
/// Negative for an arm on the positive side of the output; the sign flips with the arm shunted.
/// Equivalent strain (Vishay TN-514): ε = R / (GF (R + R_s)).
pub fn shunt_mv_per_v(bridge_ohm: f32, shunt_ohm: f32) -> f32 {
    let r = f64::from(bridge_ohm);
    let rs = f64::from(shunt_ohm);
    (-r / (2.0 * (2.0 * rs + r)) * 1000.0) as f32
}

/// Outcome of a shunt-calibration check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShuntResult {
    /// Measured shift (shunt on − shunt off), mV/V.
    pub measured_mv_per_v: f32,
    /// Expected shift, mV/V.
    pub expected_mv_per_v: f32,
    /// (measured − expected) / expected, %.
    pub deviation_pct: f32,
    /// |deviation| within the tolerance.
    pub passed: bool,
}

impl ShuntResult {
    /// Deviation in 0.01 % units, saturating, as the run metadata carries it.
    pub fn deviation_centi_pct(&self) -> i16 {
        let v = libm::roundf(self.deviation_pct * 100.0);
        if v.is_nan() {
            i16::MAX
        } else {
            v.clamp(i16::MIN as f32, i16::MAX as f32) as i16
        }
    }

    /// Metadata flags: bit 0 checked, bit 1 passed.
    pub fn flags(&self) -> u8 {
        1 | if self.passed { 2 } else { 0 }
    }
}

/// Compares a shunt shift (`on_mv_per_v − off_mv_per_v`) with `expected_mv_per_v`.
///
/// A zero or non-finite expectation or reading fails with a NaN deviation.
pub fn shunt_check(expected_mv_per_v: f32, off_mv_per_v: f32, on_mv_per_v: f32, tolerance_pct: f32) -> ShuntResult {
    let measured = on_mv_per_v - off_mv_per_v;
    let deviation_pct = if expected_mv_per_v == 0.0 {
        f32::NAN
    } else {
        (measured - expected_mv_per_v) / expected_mv_per_v * 100.0
    };
    ShuntResult {
        measured_mv_per_v: measured,
        expected_mv_per_v,
        deviation_pct,
        // NaN compares false: fails.
        passed: libm::fabsf(deviation_pct) <= tolerance_pct,
    }
}

/// A completed tare.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tare {
    /// Mean bridge reading of each force channel, mV/V.
    pub zero_mv_per_v: [f32; FORCE_CHANNELS],
    /// Mean temperature during the tare, °C.
    pub temp_c: f32,
    /// Device time of the tare, unix s.
    pub time_s: u32,
    /// Samples averaged.
    pub samples: u32,
}

impl Tare {
    /// Zero of channel `ch` in nV/V (1e-6 mV/V), saturating, as the run metadata carries it.
    pub fn zero_nv_per_v(&self, ch: usize) -> i32 {
        let v = self.zero_mv_per_v.get(ch).copied().unwrap_or(f32::NAN);
        let n = libm::round(f64::from(v) * 1e6);
        if n.is_nan() {
            0
        } else {
            n.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
        }
    }
}

/// Averages N samples of the force channels (and temperature) into a [`Tare`].
#[derive(Clone, Copy, Debug)]
pub struct TareAccumulator {
    sum: [f64; FORCE_CHANNELS],
    temp_sum: f64,
    n: u32,
    target: u32,
}

impl TareAccumulator {
    /// A tare of `samples` samples (0 means [`DEFAULT_TARE_SAMPLES`]).
    pub fn new(samples: u32) -> Self {
        TareAccumulator {
            sum: [0.0; FORCE_CHANNELS],
            temp_sum: 0.0,
            n: 0,
            target: if samples == 0 { DEFAULT_TARE_SAMPLES } else { samples },
        }
    }

    /// Adds one sample; returns true once the tare has all its samples (later samples are
    /// ignored). Samples with a NaN or infinite value are not counted.
    pub fn push(&mut self, mv_per_v: [f32; FORCE_CHANNELS], temp_c: f32) -> bool {
        if self.n >= self.target {
            return true;
        }
        if mv_per_v.iter().all(|v| v.is_finite()) && temp_c.is_finite() {
            for (s, v) in self.sum.iter_mut().zip(mv_per_v) {
                *s += f64::from(v);
            }
            self.temp_sum += f64::from(temp_c);
            self.n += 1;
        }
        self.n >= self.target
    }

    /// Samples counted so far.
    pub fn count(&self) -> u32 {
        self.n
    }

    /// Samples the tare needs.
    pub fn target(&self) -> u32 {
        self.target
    }

    /// True once all samples are in.
    pub fn is_complete(&self) -> bool {
        self.n >= self.target
    }

    /// The tare, stamped with `time_s`, once complete.
    pub fn finish(&self, time_s: u32) -> Option<Tare> {
        if !self.is_complete() {
            return None;
        }
        let n = f64::from(self.n);
        Some(Tare {
            zero_mv_per_v: [
                (self.sum[0] / n) as f32,
                (self.sum[1] / n) as f32,
                (self.sum[2] / n) as f32,
            ],
            temp_c: (self.temp_sum / n) as f32,
            time_s,
            samples: self.n,
        })
    }
}

/// The unit's calibration record.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    /// Unit serial number.
    pub serial: u32,
    /// Time of the span calibration, unix s.
    pub cal_time_s: u32,
    /// Force channels 0 draft, 1 vertical, 2 lateral.
    pub channels: [ChannelCal; FORCE_CHANNELS],
    /// The temperature channel.
    pub temperature: TempChannel,
    /// Temperature of the last tare, °C (the reference of the zero tempco).
    pub tare_temp_c: f32,
    /// Time of the last tare, unix s (0 = never tared).
    pub tare_time_s: u32,
    /// Allowed shunt-check deviation, %.
    pub shunt_tolerance_pct: f32,
}

impl Default for Calibration {
    /// Uncalibrated: every channel at [`ChannelCal::default`], tare at 20 °C never taken,
    /// shunt tolerance 1 %.
    fn default() -> Self {
        Calibration {
            serial: 0,
            cal_time_s: 0,
            channels: [ChannelCal::default(); FORCE_CHANNELS],
            temperature: TempChannel::default(),
            tare_temp_c: 20.0,
            tare_time_s: 0,
            shunt_tolerance_pct: 1.0,
        }
    }
}

fn put_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

fn put_f32(b: &mut [u8], at: usize, v: f32) {
    put_u32(b, at, v.to_bits());
}

fn get_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn get_f32(b: &[u8], at: usize) -> f32 {
    f32::from_bits(get_u32(b, at))
}

const fn round_up(n: usize, granule: usize) -> usize {
    n.div_ceil(granule) * granule
}

impl Calibration {
    /// Zero of channel `ch` corrected to `temp_c`, mV/V (NaN for a bad channel).
    pub fn zero_at(&self, ch: usize, temp_c: f32) -> f32 {
        match self.channels.get(ch) {
            Some(c) => c.zero_mv_per_v + c.zero_tempco_mv_per_v_per_c * (temp_c - self.tare_temp_c),
            None => f32::NAN,
        }
    }

    /// Force on channel `ch` from its bridge reading and the temperature, N (NaN for a bad
    /// channel).
    pub fn to_newton(&self, ch: usize, mv_per_v: f32, temp_c: f32) -> f32 {
        match self.channels.get(ch) {
            Some(c) => (mv_per_v - self.zero_at(ch, temp_c)) * c.span_n_per_mv_per_v,
            None => f32::NAN,
        }
    }

    /// Temperature from the temperature channel's reading, °C.
    pub fn temperature_c(&self, reading: f32) -> f32 {
        self.temperature.to_celsius(reading)
    }

    /// Makes `tare` the zero in force (all channels, its temperature and time).
    pub fn apply_tare(&mut self, tare: &Tare) {
        for (c, z) in self.channels.iter_mut().zip(tare.zero_mv_per_v) {
            c.zero_mv_per_v = z;
        }
        self.tare_temp_c = tare.temp_c;
        self.tare_time_s = tare.time_s;
    }

    /// Sets the span of channel `ch` from a two-point calibration (the zero stays the tare's:
    /// a two-point zero is valid only at the calibration's temperature and mounting).
    pub fn apply_span(&mut self, ch: usize, tp: &TwoPoint) -> Result<(), CalError> {
        let c = self.channels.get_mut(ch).ok_or(CalError::BadChannel)?;
        c.span_n_per_mv_per_v = tp.span_n_per_mv_per_v;
        Ok(())
    }

    /// Shunt check of channel `ch` against its target and the record's tolerance.
    pub fn shunt_check(&self, ch: usize, off_mv_per_v: f32, on_mv_per_v: f32) -> Result<ShuntResult, CalError> {
        let c = self.channels.get(ch).ok_or(CalError::BadChannel)?;
        Ok(shunt_check(
            c.shunt_target_mv_per_v,
            off_mv_per_v,
            on_mv_per_v,
            self.shunt_tolerance_pct,
        ))
    }

    /// Serialises the record (layout in the module docs).
    pub fn to_bytes(&self) -> [u8; RECORD_LEN] {
        let mut b = [0u8; RECORD_LEN];
        b[0..4].copy_from_slice(&RECORD_MAGIC);
        b[4..6].copy_from_slice(&RECORD_VERSION.to_le_bytes());
        put_u32(&mut b, 8, self.serial);
        put_u32(&mut b, 12, self.cal_time_s);
        for (i, c) in self.channels.iter().enumerate() {
            let at = 16 + 16 * i;
            put_f32(&mut b, at, c.zero_mv_per_v);
            put_f32(&mut b, at + 4, c.span_n_per_mv_per_v);
            put_f32(&mut b, at + 8, c.zero_tempco_mv_per_v_per_c);
            put_f32(&mut b, at + 12, c.shunt_target_mv_per_v);
        }
        put_f32(&mut b, 64, self.temperature.offset_c);
        put_f32(&mut b, 68, self.temperature.slope_c_per_unit);
        put_f32(&mut b, 72, self.tare_temp_c);
        put_u32(&mut b, 76, self.tare_time_s);
        put_f32(&mut b, 80, self.shunt_tolerance_pct);
        let crc = crc32(&b[..CRC_AT]);
        put_u32(&mut b, CRC_AT, crc);
        b
    }

    /// Parses a record: length, CRC, magic, version, then finite numbers.
    pub fn from_bytes(b: &[u8]) -> Result<Self, RecordError> {
        if b.len() != RECORD_LEN {
            return Err(RecordError::Length);
        }
        if b.iter().all(|&x| x == 0xFF) {
            return Err(RecordError::Blank);
        }
        let stored = get_u32(b, CRC_AT);
        let computed = crc32(&b[..CRC_AT]);
        if stored != computed {
            return Err(RecordError::Crc { stored, computed });
        }
        if b[0..4] != RECORD_MAGIC {
            return Err(RecordError::Magic);
        }
        let version = u16::from_le_bytes([b[4], b[5]]);
        if version != RECORD_VERSION {
            return Err(RecordError::Version(version));
        }
        let mut channels = [ChannelCal::default(); FORCE_CHANNELS];
        for (i, c) in channels.iter_mut().enumerate() {
            let at = 16 + 16 * i;
            *c = ChannelCal {
                zero_mv_per_v: get_f32(b, at),
                span_n_per_mv_per_v: get_f32(b, at + 4),
                zero_tempco_mv_per_v_per_c: get_f32(b, at + 8),
                shunt_target_mv_per_v: get_f32(b, at + 12),
            };
        }
        let cal = Calibration {
            serial: get_u32(b, 8),
            cal_time_s: get_u32(b, 12),
            channels,
            temperature: TempChannel {
                offset_c: get_f32(b, 64),
                slope_c_per_unit: get_f32(b, 68),
            },
            tare_temp_c: get_f32(b, 72),
            tare_time_s: get_u32(b, 76),
            shunt_tolerance_pct: get_f32(b, 80),
        };
        let floats_ok = (0..FORCE_CHANNELS * 4)
            .map(|k| get_f32(b, 16 + 4 * k))
            .chain([64, 68, 72, 80].map(|at| get_f32(b, at)))
            .all(f32::is_finite);
        if !floats_ok {
            return Err(RecordError::BadValue);
        }
        Ok(cal)
    }

    /// CRC-32 of the record (its trailer), as the run metadata names the calibration in force.
    pub fn hash(&self) -> u32 {
        crc32(&self.to_bytes()[..CRC_AT])
    }

    /// Stores the record at `offset` (sector aligned): erases the sectors it needs, writes it
    /// padded with 0xFF to the write granule, and reads it back.
    pub fn store<F: NorFlash>(&self, flash: &mut F, offset: u32) -> Result<(), StoreError<F::Error>> {
        let granule = F::WRITE_SIZE.max(F::READ_SIZE).max(1);
        let len = round_up(RECORD_LEN, granule);
        // checked_rem also rejects an ERASE_SIZE of 0.
        if (offset as usize).checked_rem(F::ERASE_SIZE) != Some(0) || len > MAX_GRANULE_BUF {
            return Err(StoreError::Alignment);
        }
        let erase_len = round_up(len, F::ERASE_SIZE);
        let end = u32::try_from(offset as usize + erase_len).map_err(|_| StoreError::Alignment)?;
        flash.erase(offset, end).map_err(StoreError::Flash)?;
        let mut buf = [0xFFu8; MAX_GRANULE_BUF];
        buf[..RECORD_LEN].copy_from_slice(&self.to_bytes());
        flash.write(offset, &buf[..len]).map_err(StoreError::Flash)?;
        let back = Self::load(flash, offset)?;
        if back.to_bytes() != self.to_bytes() {
            return Err(StoreError::Verify);
        }
        Ok(())
    }

    /// Loads and checks the record at `offset`.
    pub fn load<F: ReadNorFlash>(flash: &mut F, offset: u32) -> Result<Self, StoreError<F::Error>> {
        let len = round_up(RECORD_LEN, F::READ_SIZE.max(1));
        if len > MAX_GRANULE_BUF {
            return Err(StoreError::Alignment);
        }
        let mut buf = [0u8; MAX_GRANULE_BUF];
        flash.read(offset, &mut buf[..len]).map_err(StoreError::Flash)?;
        Self::from_bytes(&buf[..RECORD_LEN]).map_err(StoreError::Record)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_storage::nor_flash::{ErrorType, NorFlashError, NorFlashErrorKind};

    fn close(a: f32, b: f32, rel: f32) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-12)
    }

    #[test]
    fn two_point_recovers_span_and_zero() {
        // Synthetic bridge: zero 0.0123 mV/V, 5000 N per mV/V.
        let (z, s) = (0.0123f32, 5000.0f32);
        let r = |f: f32| z + f / s;
        let tp = two_point((r(0.0), 0.0), (r(10_000.0), 10_000.0)).unwrap();
        assert!(close(tp.span_n_per_mv_per_v, s, 1e-5), "{tp:?}");
        assert!(close(tp.zero_mv_per_v, z, 1e-4), "{tp:?}");
        // With a preload as the first point and the points swapped.
        let tp = two_point((r(8000.0), 8000.0), (r(-2000.0), -2000.0)).unwrap();
        assert!(close(tp.span_n_per_mv_per_v, s, 1e-5));
        assert!(close(tp.zero_mv_per_v, z, 1e-4));
        // The calibration then reads the load points back.
        let mut cal = Calibration::default();
        cal.channels[DRAFT].zero_mv_per_v = tp.zero_mv_per_v;
        cal.apply_span(DRAFT, &tp).unwrap();
        assert!(close(cal.to_newton(DRAFT, r(4321.0), 20.0), 4321.0, 1e-4));
        assert_eq!(two_point((1.0, 0.0), (1.0, 5.0)), Err(CalError::Degenerate));
        assert_eq!(two_point((1.0, 0.0), (2.0, 0.0)), Err(CalError::Degenerate));
        assert_eq!(two_point((f32::NAN, 0.0), (2.0, 5.0)), Err(CalError::NotFinite));
        assert_eq!(cal.apply_span(3, &tp), Err(CalError::BadChannel));
    }

    #[test]
    fn tare_is_the_mean_of_n_samples() {
        let mut acc = TareAccumulator::new(4);
        let samples = [
            ([0.10, -0.20, 0.0], 20.0),
            ([0.12, -0.22, 0.01], 21.0),
            ([f32::NAN, 0.0, 0.0], 20.0), // not counted
            ([0.08, -0.18, -0.01], 19.0),
            ([0.10, -0.20, 0.0], 20.0),
        ];
        let mut done = false;
        for (mvv, t) in samples {
            done = acc.push(mvv, t);
        }
        assert!(done);
        assert_eq!(acc.count(), 4);
        assert!(acc.push([9.0; 3], 99.0), "extra samples are ignored");
        let tare = acc.finish(1_700_000_000).unwrap();
        assert!(close(tare.zero_mv_per_v[0], 0.10, 1e-6));
        assert!(close(tare.zero_mv_per_v[1], -0.20, 1e-6));
        assert!(tare.zero_mv_per_v[2].abs() < 1e-9);
        assert!(close(tare.temp_c, 20.0, 1e-6));
        assert_eq!(tare.time_s, 1_700_000_000);
        assert_eq!(tare.samples, 4);
        assert_eq!(tare.zero_nv_per_v(0), 100_000);
        assert_eq!(tare.zero_nv_per_v(1), -200_000);
        assert!(TareAccumulator::new(2).finish(0).is_none());
        assert_eq!(TareAccumulator::new(0).target(), DEFAULT_TARE_SAMPLES);

        let mut cal = Calibration::default();
        cal.apply_tare(&tare);
        assert_eq!(cal.tare_time_s, 1_700_000_000);
        // At the tare's reading and temperature the force is zero.
        assert!(cal.to_newton(VERTICAL, -0.20, 20.0).abs() < 1e-4);
    }

    #[test]
    fn temperature_compensation_of_zero() {
        let mut cal = Calibration {
            tare_temp_c: 20.0,
            ..Calibration::default()
        };
        cal.channels[LATERAL] = ChannelCal {
            zero_mv_per_v: 0.05,
            span_n_per_mv_per_v: 2000.0,
            zero_tempco_mv_per_v_per_c: 0.002,
            shunt_target_mv_per_v: 0.0,
        };
        // Unloaded bridge at 35 °C reads 0.05 + 15 · 0.002 = 0.08 mV/V: compensated to 0 N.
        assert!(cal.to_newton(LATERAL, 0.08, 35.0).abs() < 1e-3);
        // Read as if at the tare temperature, the same bridge gives 0.03 mV/V · 2000 N/(mV/V) = 60 N.
        assert!(close(cal.to_newton(LATERAL, 0.08, 20.0), 60.0, 1e-4));
        // A 500 N load at 5 °C.
        let r = 0.05 + 0.002 * (5.0 - 20.0) + 500.0 / 2000.0;
        assert!(close(cal.to_newton(LATERAL, r, 5.0), 500.0, 1e-4));
        assert!(cal.to_newton(3, 0.0, 20.0).is_nan());
        // Linear temperature channel: 0.75 V on a 10 mV/°C, 500 mV @ 0 °C sensor = 25 °C.
        assert!(close(cal.temperature_c(0.75), 25.0, 1e-6));
    }

    #[test]
    fn shunt_target_and_check() {
        // Vishay TN-514: 350 Ω gauge, GF 2, R_s = 174 650 Ω simulates 1000 µε; a quarter of
        // GF·ε is 0.5 mV/V, the exact bridge output 350 / (2 (349 300 + 350)) = 0.50050 mV/V.
        let target = shunt_mv_per_v(350.0, 174_650.0);
        assert!(close(target, -0.500_500_5, 1e-5), "{target}");
        let eps = 350.0 / (2.0 * (350.0 + 174_650.0));
        assert!(close(eps, 1e-3, 1e-9));

        let mut cal = Calibration::default();
        cal.channels[DRAFT].shunt_target_mv_per_v = target;
        cal.shunt_tolerance_pct = 1.0;
        // 0.5 % low: passes.
        let r = cal.shunt_check(DRAFT, 0.1, 0.1 + target * 0.995).unwrap();
        assert!(r.passed);
        assert!(close(r.deviation_pct, -0.5, 1e-3), "{r:?}");
        assert_eq!(r.deviation_centi_pct(), -50);
        assert_eq!(r.flags(), 3);
        // 2 % high: fails.
        let r = cal.shunt_check(DRAFT, 0.1, 0.1 + target * 1.02).unwrap();
        assert!(!r.passed);
        assert!(close(r.deviation_pct, 2.0, 1e-3));
        assert_eq!(r.flags(), 1);
        // No target: fails rather than passing silently.
        let r = cal.shunt_check(VERTICAL, 0.0, -0.5).unwrap();
        assert!(!r.passed && r.deviation_pct.is_nan());
        assert_eq!(cal.shunt_check(5, 0.0, 0.0), Err(CalError::BadChannel));
    }

    fn sample_cal() -> Calibration {
        Calibration {
            serial: 0x0BAD_CAFE,
            cal_time_s: 1_712_345_678,
            channels: [
                ChannelCal {
                    zero_mv_per_v: 0.0123,
                    span_n_per_mv_per_v: 5012.5,
                    zero_tempco_mv_per_v_per_c: 0.0011,
                    shunt_target_mv_per_v: -0.5005,
                },
                ChannelCal {
                    zero_mv_per_v: -0.2,
                    span_n_per_mv_per_v: 7000.0,
                    zero_tempco_mv_per_v_per_c: -0.0004,
                    shunt_target_mv_per_v: -0.5005,
                },
                ChannelCal {
                    zero_mv_per_v: 0.04,
                    span_n_per_mv_per_v: 3000.0,
                    zero_tempco_mv_per_v_per_c: 0.0,
                    shunt_target_mv_per_v: 0.25,
                },
            ],
            temperature: TempChannel {
                offset_c: -50.0,
                slope_c_per_unit: 100.0,
            },
            tare_temp_c: 23.5,
            tare_time_s: 1_712_400_000,
            shunt_tolerance_pct: 1.5,
        }
    }

    #[test]
    fn record_round_trip_and_hash() {
        let cal = sample_cal();
        let b = cal.to_bytes();
        assert_eq!(&b[0..4], b"SCAL");
        assert_eq!(u16::from_le_bytes([b[4], b[5]]), RECORD_VERSION);
        assert_eq!(Calibration::from_bytes(&b), Ok(cal));
        assert_eq!(cal.hash(), crc32(&b[..92]));
        assert_eq!(cal.hash(), u32::from_le_bytes([b[92], b[93], b[94], b[95]]));
        let mut other = cal;
        other.channels[1].span_n_per_mv_per_v += 1.0;
        assert_ne!(other.hash(), cal.hash());
    }

    #[test]
    fn corrupted_records_are_rejected() {
        let b = sample_cal().to_bytes();
        for i in 0..RECORD_LEN {
            let mut c = b;
            c[i] ^= 0x10;
            assert!(
                matches!(Calibration::from_bytes(&c), Err(RecordError::Crc { .. })),
                "byte {i}"
            );
        }
        // Another version with a valid CRC.
        let mut c = b;
        c[4] = 2;
        let crc = crc32(&c[..92]);
        c[92..].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(Calibration::from_bytes(&c), Err(RecordError::Version(2)));
        assert_eq!(Calibration::from_bytes(&b[..95]), Err(RecordError::Length));
        assert_eq!(Calibration::from_bytes(&[0xFF; 96]), Err(RecordError::Blank));
        let mut nan = sample_cal();
        nan.channels[0].span_n_per_mv_per_v = f32::NAN;
        assert_eq!(Calibration::from_bytes(&nan.to_bytes()), Err(RecordError::BadValue));
    }

    /// A RAM NOR flash: 4 sectors of 4 KiB, 8-byte writes that can only clear bits.
    struct RamFlash {
        mem: [u8; 16384],
    }

    #[derive(Debug, PartialEq)]
    struct RamError(NorFlashErrorKind);

    impl NorFlashError for RamError {
        fn kind(&self) -> NorFlashErrorKind {
            self.0
        }
    }

    impl ErrorType for RamFlash {
        type Error = RamError;
    }

    impl ReadNorFlash for RamFlash {
        const READ_SIZE: usize = 1;
        fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), RamError> {
            let o = offset as usize;
            let src = self
                .mem
                .get(o..o + bytes.len())
                .ok_or(RamError(NorFlashErrorKind::OutOfBounds))?;
            bytes.copy_from_slice(src);
            Ok(())
        }
        fn capacity(&self) -> usize {
            self.mem.len()
        }
    }

    impl NorFlash for RamFlash {
        const WRITE_SIZE: usize = 8;
        const ERASE_SIZE: usize = 4096;
        fn erase(&mut self, from: u32, to: u32) -> Result<(), RamError> {
            if from & 4095 != 0 || to & 4095 != 0 {
                return Err(RamError(NorFlashErrorKind::NotAligned));
            }
            if to as usize > self.mem.len() || from > to {
                return Err(RamError(NorFlashErrorKind::OutOfBounds));
            }
            self.mem[from as usize..to as usize].fill(0xFF);
            Ok(())
        }
        fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), RamError> {
            if offset & 7 != 0 || bytes.len() & 7 != 0 {
                return Err(RamError(NorFlashErrorKind::NotAligned));
            }
            for (m, b) in self.mem[offset as usize..].iter_mut().zip(bytes) {
                *m &= *b; // NOR: programming only clears bits
            }
            Ok(())
        }
    }

    #[test]
    fn store_and_load_on_nor_flash() {
        let mut flash = RamFlash { mem: [0u8; 16384] }; // dirty: store must erase first
        assert_eq!(
            Calibration::load(&mut flash, 4096),
            Err(StoreError::Record(RecordError::Crc {
                stored: 0,
                computed: crc32(&[0u8; 92])
            }))
        );
        let cal = sample_cal();
        cal.store(&mut flash, 4096).unwrap();
        assert_eq!(Calibration::load(&mut flash, 4096), Ok(cal));
        // Rest of the sector stays erased; the other sectors are untouched.
        assert!(flash.mem[4096 + RECORD_LEN..8192].iter().all(|&b| b == 0xFF));
        assert!(flash.mem[..4096].iter().all(|&b| b == 0));
        // Overwrite with a new tare.
        let mut cal2 = cal;
        cal2.tare_time_s += 60;
        cal2.store(&mut flash, 4096).unwrap();
        assert_eq!(Calibration::load(&mut flash, 4096), Ok(cal2));
        // A bit flipped in flash is caught.
        flash.mem[4096 + 20] ^= 0x01;
        assert!(matches!(
            Calibration::load(&mut flash, 4096),
            Err(StoreError::Record(RecordError::Crc { .. }))
        ));
        // Erased sector: blank.
        flash.erase(8192, 12288).unwrap();
        assert_eq!(
            Calibration::load(&mut flash, 8192),
            Err(StoreError::Record(RecordError::Blank))
        );
        assert_eq!(cal.store(&mut flash, 100), Err(StoreError::Alignment));
        assert!(matches!(cal.store(&mut flash, 16384), Err(StoreError::Flash(_))));
    }
}
