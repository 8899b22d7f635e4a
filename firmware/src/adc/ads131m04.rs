//! TI ADS131M04: four simultaneously sampled 24-bit delta-sigma channels on SPI (mode 1).
//!
//! Frame format (datasheet SBAS890, "SPI communication frames"), default 24-bit words: every
//! frame is [`FRAME_WORDS`] words. MOSI carries the command word (16 bits, MSB first, followed by
//! a zero pad byte), then any register data words of a WREG, then zeros. MISO carries the response
//! to the *previous* frame's command, the four channel words and a CRC word (16 bits + pad). The
//! response to NULL is the STATUS register, so this driver always leaves the device after a NULL
//! frame and [`Ads131m04::poll`] sees STATUS in [`Conversion::status`].
//!
//! The output CRC is CRC-16-CCITT (poly 0x1021, seed 0xFFFF, MSB first, no final xor) over all
//! bytes of the response and channel words, padding included; every frame's CRC is checked.
//!
//! **Ratiometry.** The M04 converts against its internal 1.2 V reference, not against the bridge
//! excitation, so it is ratiometric only through the excitation value the driver divides by:
//! `mV/V = counts / 2^23 · (1.2 V / gain) / V_exc · 1000`. Configure [`Config::excitation_v`]
//! with the regulated excitation, or better, measure the excitation (e.g. through a divider on a
//! spare channel) and feed it in with [`Ads131m04::set_excitation_volts`]; any error in it is a
//! gain error of every force channel.
//!
//! Only the default 24-bit word length and the default CCITT CRC are supported; input CRC is off.

use super::{sign_extend_24, BridgeAdc, Conversion, FULL_SCALE_COUNTS};
use embedded_hal::digital::InputPin;
use embedded_hal::spi::SpiDevice;

/// Bytes per SPI word (24-bit word length, the power-on default).
pub const WORD_BYTES: usize = 3;
/// Words per frame: response/command, four channels, CRC.
pub const FRAME_WORDS: usize = 6;
/// Bytes per frame.
pub const FRAME_BYTES: usize = WORD_BYTES * FRAME_WORDS;
/// Number of channels of the M04.
pub const CHANNELS: usize = 4;
/// Internal reference voltage, V (datasheet: 1.2 V nominal, full scale ±1.2 V / gain).
pub const VREF_V: f32 = 1.2;
/// Nominal CLKIN of the high-resolution power mode, Hz.
pub const FCLKIN_HZ: f32 = 8_192_000.0;

/// SPI commands (16-bit opcodes).
pub mod cmd {
    /// No operation; the response is the STATUS register.
    pub const NULL: u16 = 0x0000;
    /// Software reset (needs a full frame).
    pub const RESET: u16 = 0x0011;
    /// Enter standby.
    pub const STANDBY: u16 = 0x0022;
    /// Leave standby.
    pub const WAKEUP: u16 = 0x0033;
    /// Lock the register map against writes.
    pub const LOCK: u16 = 0x0555;
    /// Unlock the register map.
    pub const UNLOCK: u16 = 0x0655;

    /// WREG: write `n` (1–128) registers from `addr` (6 bits); data words follow the command.
    pub const fn wreg(addr: u8, n: u8) -> u16 {
        0x6000 | ((addr as u16 & 0x3F) << 7) | ((n.wrapping_sub(1)) as u16 & 0x7F)
    }

    /// RREG: read `n` (1–128) registers from `addr`; the values come in the next frame.
    pub const fn rreg(addr: u8, n: u8) -> u16 {
        0xA000 | ((addr as u16 & 0x3F) << 7) | ((n.wrapping_sub(1)) as u16 & 0x7F)
    }

    /// Acknowledge the device sends in the frame after a WREG of `n` registers at `addr`.
    pub const fn wreg_ack(addr: u8, n: u8) -> u16 {
        0x4000 | ((addr as u16 & 0x3F) << 7) | ((n.wrapping_sub(1)) as u16 & 0x7F)
    }

    /// Acknowledge word of a multi-register RREG (a single-register read returns the value).
    pub const fn rreg_ack(addr: u8, n: u8) -> u16 {
        0xE000 | ((addr as u16 & 0x3F) << 7) | ((n.wrapping_sub(1)) as u16 & 0x7F)
    }

    /// Response to RESET on the M04 (0xFF20 | channel count).
    pub const RESET_ACK: u16 = 0xFF24;
}

/// Register addresses.
pub mod reg {
    /// Device id (read only): 0x24xx on the M04.
    pub const ID: u8 = 0x00;
    /// Status (read only).
    pub const STATUS: u8 = 0x01;
    /// Mode: word length, CRC, DRDY behaviour.
    pub const MODE: u8 = 0x02;
    /// Clock: channel enables, OSR, power mode.
    pub const CLOCK: u8 = 0x03;
    /// PGA gains of channels 0–3.
    pub const GAIN1: u8 = 0x04;
    /// Global chop and current detect.
    pub const CFG: u8 = 0x06;
    /// Current-detect threshold MSB.
    pub const THRSHLD_MSB: u8 = 0x07;
    /// Current-detect threshold LSB and DC block.
    pub const THRSHLD_LSB: u8 = 0x08;
    /// Channel 0 configuration (phase, input mux); channel n is at `CH0_CFG + 5n`.
    pub const CH0_CFG: u8 = 0x09;
    /// Register map CRC.
    pub const REGMAP_CRC: u8 = 0x3E;
}

/// ID register value of the M04, upper byte (reserved nibble 0b0010, CHANCNT = 4).
pub const ID_M04: u16 = 0x2400;
/// Mask of the ID bits that identify the part (the low byte is the revision).
pub const ID_MASK: u16 = 0xFF00;

/// STATUS register bits.
pub mod status {
    /// Register map locked.
    pub const LOCK: u16 = 1 << 15;
    /// ADC resynchronisation fault.
    pub const F_RESYNC: u16 = 1 << 14;
    /// Register map CRC changed.
    pub const REG_MAP: u16 = 1 << 13;
    /// Input CRC error on the previous frame.
    pub const CRC_ERR: u16 = 1 << 12;
    /// CRC type (0 = CCITT).
    pub const CRC_TYPE: u16 = 1 << 11;
    /// A reset occurred.
    pub const RESET: u16 = 1 << 10;
    /// Word length field (bits 9:8, 1 = 24 bit).
    pub const WLENGTH_MASK: u16 = 0x0300;
    /// New-data flags of channels 0–3 (bits 3:0).
    pub const DRDY_MASK: u16 = 0x000F;
}

/// CRC-16-CCITT (poly 0x1021, MSB first, no reflection, no final xor) continued from `crc`.
pub fn crc16_ccitt_update(mut crc: u16, bytes: &[u8]) -> u16 {
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// CRC-16-CCITT with the device's seed 0xFFFF.
pub fn crc16_ccitt(bytes: &[u8]) -> u16 {
    crc16_ccitt_update(0xFFFF, bytes)
}

/// PGA gain of one channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Gain {
    /// ×1 (±1.2 V).
    X1 = 0,
    /// ×2.
    X2 = 1,
    /// ×4.
    X4 = 2,
    /// ×8.
    X8 = 3,
    /// ×16.
    X16 = 4,
    /// ×32.
    X32 = 5,
    /// ×64.
    X64 = 6,
    /// ×128 (±9.375 mV).
    X128 = 7,
}

impl Gain {
    /// The 3-bit PGAGAIN code.
    pub const fn code(self) -> u16 {
        self as u16
    }

    /// The gain as a number.
    pub const fn factor(self) -> f32 {
        (1u32 << self as u32) as f32
    }

    /// Full-scale input of this gain, V (±).
    pub fn full_scale_v(self) -> f32 {
        VREF_V / self.factor()
    }
}

/// Oversampling ratio, i.e. data rate = f_MOD / OSR with f_MOD = CLKIN / 2.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Osr {
    /// OSR 128: 32 kSPS at 8.192 MHz CLKIN.
    Osr128 = 0,
    /// OSR 256: 16 kSPS.
    Osr256 = 1,
    /// OSR 512: 8 kSPS.
    Osr512 = 2,
    /// OSR 1024: 4 kSPS (power-on default).
    Osr1024 = 3,
    /// OSR 2048: 2 kSPS.
    Osr2048 = 4,
    /// OSR 4096: 1 kSPS.
    Osr4096 = 5,
    /// OSR 8192: 500 SPS.
    Osr8192 = 6,
    /// OSR 16384: 250 SPS.
    Osr16384 = 7,
}

impl Osr {
    /// The 3-bit OSR code of the CLOCK register.
    pub const fn code(self) -> u16 {
        self as u16
    }

    /// The oversampling ratio.
    pub const fn ratio(self) -> u32 {
        128 << self as u32
    }

    /// Output data rate, Hz, for a CLKIN of `fclkin_hz` (f_MOD = CLKIN / 2).
    pub fn data_rate_hz(self, fclkin_hz: f32) -> f32 {
        fclkin_hz / 2.0 / self.ratio() as f32
    }
}

/// Driver configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// PGA gain per channel.
    pub gain: [Gain; CHANNELS],
    /// Oversampling ratio (sets the data rate).
    pub osr: Osr,
    /// Bridge excitation, V, the divisor of the mV/V reading.
    pub excitation_v: f32,
}

impl Default for Config {
    /// Three 350 Ω-class bridges at gain 128 (±9.375 mV, ±2.84 mV/V at 3.3 V) and a temperature
    /// input at gain 1 on channel 3, 1 kSPS, 3.3 V excitation.
    fn default() -> Self {
        Config {
            gain: [Gain::X128, Gain::X128, Gain::X128, Gain::X1],
            osr: Osr::Osr4096,
            excitation_v: 3.3,
        }
    }
}

impl Config {
    /// The CLOCK register value: all four channels on, TBM off, the OSR, high-resolution power.
    pub const fn clock_register(&self) -> u16 {
        0x0F00 | (self.osr.code() << 2) | 0b10
    }

    /// The GAIN1 register value.
    pub const fn gain_register(&self) -> u16 {
        (self.gain[3].code() << 12) | (self.gain[2].code() << 8) | (self.gain[1].code() << 4) | self.gain[0].code()
    }
}

/// Driver errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error<SE, PE> {
    /// SPI bus error.
    Spi(SE),
    /// DRDY pin error.
    Pin(PE),
    /// The frame's CRC word does not match its contents.
    Crc {
        /// CRC word received.
        received: u16,
        /// CRC computed over the frame.
        computed: u16,
    },
    /// The ID register does not identify an ADS131M04.
    BadId(u16),
    /// A command was not acknowledged as the datasheet says.
    UnexpectedResponse {
        /// Acknowledge expected.
        expected: u16,
        /// Word received.
        got: u16,
    },
    /// A register read back differently from what was written.
    Verify {
        /// Register address.
        register: u8,
        /// Value written.
        wrote: u16,
        /// Value read back.
        read: u16,
    },
}

/// One received frame, CRC checked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Response to the previous frame's command.
    pub response: u16,
    /// Sign-extended channel codes.
    pub counts: [i32; CHANNELS],
}

/// Builds the MOSI bytes of a frame: `command`, then `data` words, zero padded.
///
/// Words past the frame are dropped (a WREG of more than 4 registers does not fit one frame and
/// is not used by this driver).
pub fn encode_command_frame(command: u16, data: &[u16]) -> [u8; FRAME_BYTES] {
    let mut out = [0u8; FRAME_BYTES];
    let words = core::iter::once(&command).chain(data.iter());
    for (i, w) in words.take(FRAME_WORDS - 1).enumerate() {
        out[i * WORD_BYTES..i * WORD_BYTES + 2].copy_from_slice(&w.to_be_bytes());
    }
    out
}

/// Builds the MISO bytes of a frame as the device would send them, with a correct CRC.
pub fn encode_response_frame(response: u16, counts: &[i32; CHANNELS]) -> [u8; FRAME_BYTES] {
    let mut out = [0u8; FRAME_BYTES];
    out[0..2].copy_from_slice(&response.to_be_bytes());
    for (i, c) in counts.iter().enumerate() {
        let b = (*c as u32).to_be_bytes();
        let at = (i + 1) * WORD_BYTES;
        out[at..at + 3].copy_from_slice(&b[1..4]);
    }
    let crc = crc16_ccitt(&out[..FRAME_BYTES - WORD_BYTES]);
    out[FRAME_BYTES - WORD_BYTES..FRAME_BYTES - 1].copy_from_slice(&crc.to_be_bytes());
    out
}

/// Checks the CRC of received MISO bytes and splits them into response and channel codes.
pub fn decode_response_frame(bytes: &[u8; FRAME_BYTES]) -> Result<Frame, (u16, u16)> {
    let body = &bytes[..FRAME_BYTES - WORD_BYTES];
    let computed = crc16_ccitt(body);
    let at = FRAME_BYTES - WORD_BYTES;
    let received = u16::from_be_bytes([bytes[at], bytes[at + 1]]);
    if computed != received {
        return Err((received, computed));
    }
    let mut counts = [0i32; CHANNELS];
    for (i, c) in counts.iter_mut().enumerate() {
        let at = (i + 1) * WORD_BYTES;
        let raw = u32::from_be_bytes([0, bytes[at], bytes[at + 1], bytes[at + 2]]);
        *c = sign_extend_24(raw);
    }
    Ok(Frame {
        response: u16::from_be_bytes([bytes[0], bytes[1]]),
        counts,
    })
}

/// The ADS131M04 driver.
pub struct Ads131m04<SPI, DRDY> {
    spi: SPI,
    drdy: DRDY,
    config: Config,
}

/// The error type of a driver over these peripherals.
pub type DriverError<SPI, DRDY> =
    Error<<SPI as embedded_hal::spi::ErrorType>::Error, <DRDY as embedded_hal::digital::ErrorType>::Error>;

impl<SPI: SpiDevice, DRDY: InputPin> Ads131m04<SPI, DRDY> {
    /// Wraps the peripherals; nothing is sent until [`init`](Self::init).
    pub fn new(spi: SPI, drdy: DRDY, config: Config) -> Self {
        Ads131m04 { spi, drdy, config }
    }

    /// Gives the peripherals back.
    pub fn release(self) -> (SPI, DRDY) {
        (self.spi, self.drdy)
    }

    /// The configuration in force.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Sets the excitation voltage used for mV/V, e.g. from a measurement of the excitation.
    pub fn set_excitation_volts(&mut self, volts: f32) {
        self.config.excitation_v = volts;
    }

    /// The excitation voltage used for mV/V.
    pub fn excitation_volts(&self) -> f32 {
        self.config.excitation_v
    }

    /// Output data rate at the nominal 8.192 MHz CLKIN, Hz.
    pub fn data_rate_hz(&self) -> f32 {
        self.config.osr.data_rate_hz(FCLKIN_HZ)
    }

    /// Differential input voltage of a code on channel `ch`, V (NaN for a channel past 3).
    pub fn input_volts(&self, ch: usize, counts: i32) -> f32 {
        match self.config.gain.get(ch) {
            Some(g) => counts as f32 / FULL_SCALE_COUNTS * g.full_scale_v(),
            None => f32::NAN,
        }
    }

    /// Resets the device, unlocks it, checks the ID, writes CLOCK and GAIN1 and reads them back.
    ///
    /// Returns the ID register. The frame after RESET must carry the reset acknowledge 0xFF24;
    /// the datasheet asks for t_REGACQ (5 µs) after the reset frame, which the chip-select gap of
    /// the following frame covers at any practical SPI clock.
    pub fn init(&mut self) -> Result<u16, DriverError<SPI, DRDY>> {
        // The first frame's response is whatever the device had pending; discard it.
        self.frame(cmd::RESET, &[])?;
        self.expect(cmd::UNLOCK, &[], cmd::RESET_ACK)?;
        self.expect(cmd::rreg(reg::ID, 1), &[], cmd::UNLOCK)?;
        // Check the part before writing anything to it.
        let id = self.frame(cmd::NULL, &[])?.response;
        if id & ID_MASK != ID_M04 {
            return Err(Error::BadId(id));
        }
        let clock = self.config.clock_register();
        self.frame(cmd::wreg(reg::CLOCK, 1), &[clock])?;
        let gain = self.config.gain_register();
        self.expect(cmd::wreg(reg::GAIN1, 1), &[gain], cmd::wreg_ack(reg::CLOCK, 1))?;
        self.expect(cmd::rreg(reg::CLOCK, 1), &[], cmd::wreg_ack(reg::GAIN1, 1))?;
        let clock_back = self.frame(cmd::rreg(reg::GAIN1, 1), &[])?.response;
        // The last frame is a NULL so that the next poll's response word is STATUS.
        let gain_back = self.frame(cmd::NULL, &[])?.response;
        if clock_back != clock {
            return Err(Error::Verify {
                register: reg::CLOCK,
                wrote: clock,
                read: clock_back,
            });
        }
        if gain_back != gain {
            return Err(Error::Verify {
                register: reg::GAIN1,
                wrote: gain,
                read: gain_back,
            });
        }
        Ok(id)
    }

    /// Reads one register (two frames: RREG, then NULL carrying the value).
    pub fn read_register(&mut self, addr: u8) -> Result<u16, DriverError<SPI, DRDY>> {
        self.frame(cmd::rreg(addr, 1), &[])?;
        Ok(self.frame(cmd::NULL, &[])?.response)
    }

    /// Writes one register and checks the acknowledge (two frames: WREG, then NULL).
    pub fn write_register(&mut self, addr: u8, value: u16) -> Result<(), DriverError<SPI, DRDY>> {
        self.frame(cmd::wreg(addr, 1), &[value])?;
        let ack = self.frame(cmd::NULL, &[])?.response;
        let expected = cmd::wreg_ack(addr, 1);
        if ack != expected {
            return Err(Error::UnexpectedResponse { expected, got: ack });
        }
        Ok(())
    }

    /// Sends `command` and checks that the response (to the previous command) is `expected`.
    fn expect(&mut self, command: u16, data: &[u16], expected: u16) -> Result<Frame, DriverError<SPI, DRDY>> {
        let f = self.frame(command, data)?;
        if f.response != expected {
            return Err(Error::UnexpectedResponse {
                expected,
                got: f.response,
            });
        }
        Ok(f)
    }

    /// Exchanges one full frame.
    fn frame(&mut self, command: u16, data: &[u16]) -> Result<Frame, DriverError<SPI, DRDY>> {
        let mut buf = encode_command_frame(command, data);
        self.spi.transfer_in_place(&mut buf).map_err(Error::Spi)?;
        decode_response_frame(&buf).map_err(|(received, computed)| Error::Crc { received, computed })
    }
}

impl<SPI: SpiDevice, DRDY: InputPin> BridgeAdc for Ads131m04<SPI, DRDY> {
    type Error = DriverError<SPI, DRDY>;

    fn channels(&self) -> usize {
        CHANNELS
    }

    /// Reads a frame with the NULL command when DRDY is low; `status` is the STATUS register.
    fn poll(&mut self) -> Result<Option<Conversion>, Self::Error> {
        if !self.drdy.is_low().map_err(Error::Pin)? {
            return Ok(None);
        }
        let f = self.frame(cmd::NULL, &[])?;
        Ok(Some(Conversion {
            counts: f.counts,
            channels: CHANNELS as u8,
            status: f.response,
        }))
    }

    /// `counts / 2^23 · (1.2 V / gain) / V_exc · 1000`; NaN for a channel past 3.
    fn mv_per_v(&self, ch: usize, counts: i32) -> f32 {
        self.input_volts(ch, counts) / self.config.excitation_v * 1000.0
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use embedded_hal_mock::eh1::digital::{Mock as PinMock, State as PinState, Transaction as PinTx};
    use embedded_hal_mock::eh1::spi::{Mock as SpiMock, Transaction as SpiTx};
    use std::vec::Vec;

    fn frame_tx(command: u16, data: &[u16], response: u16, counts: [i32; 4]) -> [SpiTx<u8>; 3] {
        [
            SpiTx::transaction_start(),
            SpiTx::transfer_in_place(
                encode_command_frame(command, data).to_vec(),
                encode_response_frame(response, &counts).to_vec(),
            ),
            SpiTx::transaction_end(),
        ]
    }

    #[test]
    fn crc_matches_the_ccitt_false_check_value() {
        // Catalogue check value of CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) for "123456789".
        assert_eq!(crc16_ccitt(b"123456789"), 0x29B1);
    }

    #[test]
    fn opcodes_follow_the_datasheet_bit_layout() {
        // WREG = 011a aaaa annn nnnn, RREG = 101a aaaa annn nnnn.
        assert_eq!(cmd::wreg(reg::CLOCK, 1), 0b0110_0001_1000_0000);
        assert_eq!(cmd::rreg(reg::ID, 1), 0xA000);
        assert_eq!(cmd::rreg(reg::GAIN1, 2), 0b1010_0010_0000_0001);
        assert_eq!(cmd::wreg_ack(reg::GAIN1, 1), 0x4200);
        // Power-on default of CLOCK is 0x0F0E: all channels, OSR 1024, high resolution.
        let c = Config {
            osr: Osr::Osr1024,
            ..Config::default()
        };
        assert_eq!(c.clock_register(), 0x0F0E);
        assert_eq!(Osr::Osr1024.data_rate_hz(FCLKIN_HZ), 4000.0);
        assert_eq!(Osr::Osr16384.data_rate_hz(FCLKIN_HZ), 250.0);
        assert_eq!(Osr::Osr128.data_rate_hz(FCLKIN_HZ), 32000.0);
        // Gains 128, 128, 128, 1 → codes 7, 7, 7, 0.
        assert_eq!(Config::default().gain_register(), 0x0777);
    }

    #[test]
    fn command_frame_layout() {
        let f = encode_command_frame(cmd::wreg(reg::GAIN1, 1), &[0x1234]);
        assert_eq!(&f[..6], &[0x62, 0x00, 0x00, 0x12, 0x34, 0x00]);
        assert!(f[6..].iter().all(|&b| b == 0));
        assert_eq!(encode_command_frame(cmd::NULL, &[]), [0u8; FRAME_BYTES]);
    }

    fn init_expectations(id: u16, config: &Config) -> Vec<SpiTx<u8>> {
        let z = [0; 4];
        let clock = config.clock_register();
        let gain = config.gain_register();
        let mut t = Vec::new();
        t.extend(frame_tx(cmd::RESET, &[], cmd::RESET_ACK, z));
        t.extend(frame_tx(cmd::UNLOCK, &[], cmd::RESET_ACK, z));
        t.extend(frame_tx(cmd::rreg(reg::ID, 1), &[], cmd::UNLOCK, z));
        t.extend(frame_tx(cmd::NULL, &[], id, z));
        t.extend(frame_tx(cmd::wreg(reg::CLOCK, 1), &[clock], 0x0500, z));
        t.extend(frame_tx(
            cmd::wreg(reg::GAIN1, 1),
            &[gain],
            cmd::wreg_ack(reg::CLOCK, 1),
            z,
        ));
        t.extend(frame_tx(cmd::rreg(reg::CLOCK, 1), &[], cmd::wreg_ack(reg::GAIN1, 1), z));
        t.extend(frame_tx(cmd::rreg(reg::GAIN1, 1), &[], clock, z));
        t.extend(frame_tx(cmd::NULL, &[], gain, z));
        t
    }

    #[test]
    fn init_resets_configures_and_verifies() {
        let config = Config::default();
        let spi = SpiMock::new(&init_expectations(0x2402, &config));
        let pin = PinMock::new(&[]);
        let mut adc = Ads131m04::new(spi, pin, config);
        assert_eq!(adc.init(), Ok(0x2402));
        let (mut spi, mut pin) = adc.release();
        spi.done();
        pin.done();
    }

    #[test]
    fn init_rejects_another_part() {
        // An ADS131M08 answers 0x28xx.
        let config = Config::default();
        let mut t = init_expectations(0x2800, &config);
        t.truncate(4 * 3);
        let mut adc = Ads131m04::new(SpiMock::new(&t), PinMock::new(&[]), config);
        assert_eq!(adc.init(), Err(Error::BadId(0x2800)));
        let (mut spi, mut pin) = adc.release();
        spi.done();
        pin.done();
    }

    #[test]
    fn poll_decodes_channels_and_status() {
        // 0.5 FS, -0.25 FS, negative full scale, positive full scale.
        let counts = [0x40_0000, -0x20_0000, -0x80_0000, 0x7F_FFFF];
        let status = 0x050F; // RESET, 24-bit words, DRDY3..0
        let mut t = Vec::new();
        t.extend(frame_tx(cmd::NULL, &[], status, counts));
        let spi = SpiMock::new(&t);
        let pin = PinMock::new(&[PinTx::get(PinState::High), PinTx::get(PinState::Low)]);
        let mut adc = Ads131m04::new(spi, pin, Config::default());
        assert_eq!(adc.poll(), Ok(None));
        let c = adc.poll().unwrap().unwrap();
        assert_eq!(c.counts, counts);
        assert_eq!(c.channels, 4);
        assert_eq!(c.status, status);
        let (mut spi, mut pin) = adc.release();
        spi.done();
        pin.done();
    }

    #[test]
    fn negative_full_scale_wire_bytes_decode() {
        // Hand-built MISO bytes: channel 0 = 0x800000 (−FS), channel 1 = 0xFFFFFF (−1 LSB).
        let mut bytes = [0u8; FRAME_BYTES];
        bytes[3..6].copy_from_slice(&[0x80, 0x00, 0x00]);
        bytes[6..9].copy_from_slice(&[0xFF, 0xFF, 0xFF]);
        let crc = crc16_ccitt(&bytes[..15]);
        bytes[15..17].copy_from_slice(&crc.to_be_bytes());
        let f = decode_response_frame(&bytes).unwrap();
        assert_eq!(f.counts, [-8_388_608, -1, 0, 0]);
    }

    #[test]
    fn bad_crc_is_an_error() {
        let mut miso = encode_response_frame(0x0500, &[1, 2, 3, 4]);
        miso[4] ^= 0x01; // one bit flipped in channel 0
        let t = [
            SpiTx::transaction_start(),
            SpiTx::transfer_in_place(encode_command_frame(cmd::NULL, &[]).to_vec(), miso.to_vec()),
            SpiTx::transaction_end(),
        ];
        let pin = PinMock::new(&[PinTx::get(PinState::Low)]);
        let mut adc = Ads131m04::new(SpiMock::new(&t), pin, Config::default());
        match adc.poll() {
            Err(Error::Crc { received, computed }) => assert_ne!(received, computed),
            other => panic!("expected a CRC error, got {other:?}"),
        }
        let (mut spi, mut pin) = adc.release();
        spi.done();
        pin.done();
    }

    #[test]
    fn mv_per_v_from_the_internal_reference() {
        let adc = Ads131m04::new(SpiMock::new(&[]), PinMock::new(&[]), Config::default());
        // Gain 128: FS = 1.2/128 V = 9.375 mV; at 3.3 V excitation, FS = 2.8409 mV/V.
        let fs = adc.mv_per_v(0, 1 << 23);
        assert!((fs - 9.375 / 3.3).abs() < 1e-5, "{fs}");
        assert!((adc.mv_per_v(1, -(1 << 22)) + 9.375 / 3.3 / 2.0).abs() < 1e-5);
        // Channel 3 at gain 1: half scale is 0.6 V.
        assert!((adc.input_volts(3, 1 << 22) - 0.6).abs() < 1e-6);
        assert!(adc.mv_per_v(4, 1).is_nan());
        let (mut spi, mut pin) = adc.release();
        spi.done();
        pin.done();
    }
}
