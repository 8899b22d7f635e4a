//! Avia HX711: one 24-bit bridge channel per conversion, read by bit-banging PD_SCK / DOUT.
//!
//! Datasheet protocol: DOUT low means a conversion is ready. Each of 24 PD_SCK pulses shifts out
//! one bit, MSB first, two's complement (saturating at 0x800000 / 0x7FFFFF). One to three extra
//! pulses then select the input and gain of the *next* conversion: 25 pulses channel A ×128,
//! 26 channel B ×32, 27 channel A ×64. PD_SCK high for more than 60 µs powers the chip down;
//! power-up returns to channel A ×128.
//!
//! Timing used: 1 µs high and 1 µs low per pulse (datasheet: high 0.2–50 µs, low ≥ 0.2 µs, DOUT
//! valid 0.1 µs after the rising edge). On a real MCU, the 25–27 pulses should not be interrupted
//! for more than ~45 µs, or the chip powers down mid-read.
//!
//! The HX711 runs its bridge from its own AVDD and uses AVDD as reference, so it is ratiometric by
//! design: full scale is ±0.5·AVDD/gain, hence `mV/V = counts / 2^23 · 500 / gain`.

use super::{sign_extend_24, BridgeAdc, Conversion, FULL_SCALE_COUNTS};
use embedded_hal::delay::DelayNs;
use embedded_hal::digital::{InputPin, OutputPin};

/// Half period of PD_SCK, ns.
pub const HALF_PERIOD_NS: u32 = 1_000;
/// PD_SCK high time that powers the chip down (datasheet: > 60 µs), ns.
pub const POWER_DOWN_NS: u32 = 100_000;

/// Input and gain selected for a conversion.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gain {
    /// Channel A, gain 128 (±20 mV at 5 V AVDD): 25 pulses.
    A128,
    /// Channel B, gain 32 (±80 mV): 26 pulses.
    B32,
    /// Channel A, gain 64 (±40 mV): 27 pulses.
    A64,
}

impl Gain {
    /// Total PD_SCK pulses of a read that selects this gain for the next conversion.
    pub const fn pulses(self) -> u8 {
        match self {
            Gain::A128 => 25,
            Gain::B32 => 26,
            Gain::A64 => 27,
        }
    }

    /// The gain as a number.
    pub const fn factor(self) -> f32 {
        match self {
            Gain::A128 => 128.0,
            Gain::B32 => 32.0,
            Gain::A64 => 64.0,
        }
    }
}

/// Driver errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error<CE, DE> {
    /// PD_SCK pin error.
    Clock(CE),
    /// DOUT pin error.
    Data(DE),
}

/// The error type of a driver over these pins.
pub type DriverError<SCK, DOUT> =
    Error<<SCK as embedded_hal::digital::ErrorType>::Error, <DOUT as embedded_hal::digital::ErrorType>::Error>;

/// The HX711 driver.
pub struct Hx711<SCK, DOUT, D> {
    sck: SCK,
    dout: DOUT,
    delay: D,
    gain: Gain,
    /// Gain of the conversion now running in the chip (selected by the previous read).
    in_flight: Gain,
}

impl<SCK: OutputPin, DOUT: InputPin, D: DelayNs> Hx711<SCK, DOUT, D> {
    /// Wraps the pins; the chip is assumed freshly powered (converting channel A ×128).
    ///
    /// PD_SCK must already be low (a high PD_SCK keeps the chip powered down).
    pub fn new(sck: SCK, dout: DOUT, delay: D, gain: Gain) -> Self {
        Hx711 {
            sck,
            dout,
            delay,
            gain,
            in_flight: Gain::A128,
        }
    }

    /// Gives the pins and delay back.
    pub fn release(self) -> (SCK, DOUT, D) {
        (self.sck, self.dout, self.delay)
    }

    /// The gain that [`poll`](BridgeAdc::poll) delivers conversions at.
    pub fn gain(&self) -> Gain {
        self.gain
    }

    /// Selects the gain for the following conversions. The conversion already running was
    /// started at the old gain, so `poll` discards it (reads it and returns `None`).
    pub fn set_gain(&mut self, gain: Gain) {
        self.gain = gain;
    }

    /// Powers the chip down (PD_SCK held high for more than 60 µs).
    pub fn power_down(&mut self) -> Result<(), DriverError<SCK, DOUT>> {
        self.sck.set_low().map_err(Error::Clock)?;
        self.sck.set_high().map_err(Error::Clock)?;
        self.delay.delay_ns(POWER_DOWN_NS);
        Ok(())
    }

    /// Powers the chip up; it restarts on channel A ×128 and needs its settling time (400 ms
    /// at 10 SPS, 50 ms at 80 SPS) before the data are valid.
    pub fn power_up(&mut self) -> Result<(), DriverError<SCK, DOUT>> {
        self.sck.set_low().map_err(Error::Clock)?;
        self.in_flight = Gain::A128;
        Ok(())
    }

    /// One PD_SCK pulse; returns DOUT sampled while PD_SCK is high.
    fn pulse(&mut self) -> Result<bool, DriverError<SCK, DOUT>> {
        self.sck.set_high().map_err(Error::Clock)?;
        self.delay.delay_ns(HALF_PERIOD_NS);
        let bit = self.dout.is_high().map_err(Error::Data)?;
        self.sck.set_low().map_err(Error::Clock)?;
        self.delay.delay_ns(HALF_PERIOD_NS);
        Ok(bit)
    }

    /// Extra pulse without sampling DOUT.
    fn gain_pulse(&mut self) -> Result<(), DriverError<SCK, DOUT>> {
        self.sck.set_high().map_err(Error::Clock)?;
        self.delay.delay_ns(HALF_PERIOD_NS);
        self.sck.set_low().map_err(Error::Clock)?;
        self.delay.delay_ns(HALF_PERIOD_NS);
        Ok(())
    }
}

impl<SCK: OutputPin, DOUT: InputPin, D: DelayNs> BridgeAdc for Hx711<SCK, DOUT, D> {
    type Error = DriverError<SCK, DOUT>;

    fn channels(&self) -> usize {
        1
    }

    /// Reads 24 bits and selects the configured gain with 1–3 extra pulses. `status` is the pulse
    /// count (25/26/27) of the gain this conversion was taken at.
    fn poll(&mut self) -> Result<Option<Conversion>, Self::Error> {
        if !self.dout.is_low().map_err(Error::Data)? {
            return Ok(None);
        }
        let mut raw: u32 = 0;
        for _ in 0..24 {
            raw = (raw << 1) | u32::from(self.pulse()?);
        }
        for _ in 24..self.gain.pulses() {
            self.gain_pulse()?;
        }
        let taken_at = self.in_flight;
        self.in_flight = self.gain;
        if taken_at != self.gain {
            return Ok(None);
        }
        Ok(Some(Conversion {
            counts: [sign_extend_24(raw), 0, 0, 0],
            channels: 1,
            status: u16::from(taken_at.pulses()),
        }))
    }

    /// `counts / 2^23 · 500 / gain`; NaN for a channel other than 0.
    fn mv_per_v(&self, ch: usize, counts: i32) -> f32 {
        if ch != 0 {
            return f32::NAN;
        }
        counts as f32 / FULL_SCALE_COUNTS * 500.0 / self.gain.factor()
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use embedded_hal_mock::eh1::delay::NoopDelay;
    use embedded_hal_mock::eh1::digital::{Mock as PinMock, State, Transaction as PinTx};
    use std::vec::Vec;

    /// Expectations for one read of `raw` (24 bits) with `pulses` PD_SCK pulses in total.
    fn read_sequence(raw: u32, pulses: u8) -> (Vec<PinTx>, Vec<PinTx>) {
        let mut sck = Vec::new();
        let mut dout = std::vec![PinTx::get(State::Low)];
        for i in 0..pulses {
            sck.push(PinTx::set(State::High));
            sck.push(PinTx::set(State::Low));
            if i < 24 {
                let bit = (raw >> (23 - i)) & 1 == 1;
                dout.push(PinTx::get(if bit { State::High } else { State::Low }));
            }
        }
        (sck, dout)
    }

    fn read_once(raw: u32, gain: Gain) -> Option<Conversion> {
        let (sck_t, dout_t) = read_sequence(raw, gain.pulses());
        let mut hx = Hx711::new(PinMock::new(&sck_t), PinMock::new(&dout_t), NoopDelay::new(), gain);
        if gain != Gain::A128 {
            // The power-on conversion is A×128; pretend it was already switched.
            hx.in_flight = gain;
        }
        let c = hx.poll().unwrap();
        let (mut sck, mut dout, _) = hx.release();
        sck.done();
        dout.done();
        c
    }

    #[test]
    fn decodes_negative_full_scale() {
        let c = read_once(0x80_0000, Gain::A128).unwrap();
        assert_eq!(c.counts[0], -8_388_608);
        assert_eq!(c.channels, 1);
        assert_eq!(c.status, 25);
    }

    #[test]
    fn decodes_positive_full_scale() {
        let c = read_once(0x7F_FFFF, Gain::A128).unwrap();
        assert_eq!(c.counts[0], 8_388_607);
    }

    #[test]
    fn decodes_a_bit_pattern_msb_first() {
        // 0xA5C3F0 has distinct bits everywhere; negative (MSB set).
        let c = read_once(0xA5_C3F0, Gain::A64).unwrap();
        assert_eq!(c.counts[0], 0xA5_C3F0 - 0x100_0000);
        assert_eq!(c.status, 27);
        let c = read_once(0x00_0001, Gain::B32).unwrap();
        assert_eq!(c.counts[0], 1);
        assert_eq!(c.status, 26);
    }

    #[test]
    fn not_ready_when_dout_high() {
        let mut hx = Hx711::new(
            PinMock::new(&[]),
            PinMock::new(&[PinTx::get(State::High)]),
            NoopDelay::new(),
            Gain::A128,
        );
        assert_eq!(hx.poll(), Ok(None));
        let (mut sck, mut dout, _) = hx.release();
        sck.done();
        dout.done();
    }

    #[test]
    fn gain_change_discards_the_conversion_taken_at_the_old_gain() {
        // Power-on conversion is A×128; configured B×32: first read (26 pulses) is discarded,
        // the second is delivered.
        let (mut sck_t, mut dout_t) = read_sequence(0x12_3456, 26);
        let (s2, d2) = read_sequence(0x00_1000, 26);
        sck_t.extend(s2);
        dout_t.extend(d2);
        let mut hx = Hx711::new(PinMock::new(&sck_t), PinMock::new(&dout_t), NoopDelay::new(), Gain::B32);
        assert_eq!(hx.poll(), Ok(None));
        let c = hx.poll().unwrap().unwrap();
        assert_eq!(c.counts[0], 0x1000);
        assert_eq!(c.status, 26);
        let (mut sck, mut dout, _) = hx.release();
        sck.done();
        dout.done();
    }

    #[test]
    fn ratiometric_scale() {
        let hx = Hx711::new(PinMock::new(&[]), PinMock::new(&[]), NoopDelay::new(), Gain::A128);
        // Full scale ±0.5·AVDD/128 → 3.90625 mV/V.
        assert!((hx.mv_per_v(0, 1 << 23) - 3.90625).abs() < 1e-6);
        assert!((hx.mv_per_v(0, -(1 << 22)) + 1.953125).abs() < 1e-6);
        assert!(hx.mv_per_v(1, 0).is_nan());
        assert_eq!(hx.channels(), 1);
        let (mut sck, mut dout, _) = hx.release();
        sck.done();
        dout.done();
    }
}
