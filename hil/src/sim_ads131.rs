//! A simulated TI ADS131M04 for the rig: an [`SpiDevice`] and a DRDY [`InputPin`] that share one
//! device state, answering the frames the firmware driver sends.
//!
//! It models the device side of the SPI frame protocol (24-bit words, 6-word frames, responses
//! one frame late): RESET (only in a full frame, else the 0x0011 echo as on the chip), UNLOCK,
//! LOCK, STANDBY, WAKEUP, WREG (ignored while locked; ID and STATUS are read only), RREG of one
//! register (the value) or several (acknowledge word then the values), and NULL (STATUS, the four
//! channel words and a valid CRC-16-CCITT). The rig sets the differential inputs in volts with
//! [`SimAds131::set_inputs`] and decides when a conversion completes with
//! [`SimAds131::conversion_ready`]; codes are `round(V · gain / 1.2 V · 2^23)`, clipped to the
//! 24-bit range, with the gains the firmware wrote to GAIN1.
//!
//! Not modelled: word lengths other than 24 bits, input CRC, the register-map CRC, global chop,
//! offset/gain calibration registers (stored but not applied), conversion noise.

use std::cell::RefCell;
use std::convert::Infallible;
use std::rc::Rc;

use embedded_hal::digital::{ErrorType as PinErrorType, InputPin};
use embedded_hal::spi::{ErrorType as SpiErrorType, Operation, SpiDevice};
use shovel_firmware::adc::ads131m04::{cmd, crc16_ccitt, reg, FRAME_BYTES, VREF_V, WORD_BYTES};

/// Register count of the device map.
const REGS: usize = 64;
/// ID register of the simulated part (ADS131M04, revision 0).
pub const SIM_ID: u16 = 0x2400;

/// Power-on / reset register values (datasheet register map).
fn reset_registers() -> [u16; REGS] {
    let mut r = [0u16; REGS];
    r[reg::ID as usize] = SIM_ID;
    r[reg::STATUS as usize] = 0x0500;
    r[reg::MODE as usize] = 0x0510;
    r[reg::CLOCK as usize] = 0x0F0E;
    r[reg::CFG as usize] = 0x0600;
    // CHn_GCAL_MSB (0x0C + 5n) = 0x8000 (gain 1.0).
    for ch in 0..4 {
        r[0x0C + 5 * ch] = 0x8000;
    }
    r
}

/// What the next frame starts with.
#[derive(Clone, Debug)]
enum Pending {
    /// The STATUS register, evaluated when the frame starts.
    Status,
    /// One response word, then the channel data.
    Word(u16),
    /// Multi-register read: acknowledge, then `n` registers from `start`, then the CRC.
    Registers { ack: u16, start: u8, n: u8 },
}

#[derive(Debug)]
struct State {
    regs: [u16; REGS],
    locked: bool,
    standby: bool,
    inputs_v: [f32; 4],
    codes: [i32; 4],
    new_data: bool,
    pending: Pending,
    corrupt_next_crc: bool,
    frames: u64,
    conversions: u64,
    missed: u64,
}

impl State {
    fn new() -> Self {
        State {
            regs: reset_registers(),
            locked: false,
            standby: false,
            inputs_v: [0.0; 4],
            codes: [0; 4],
            new_data: false,
            // Power-on: the first frame answers like a reset.
            pending: Pending::Word(cmd::RESET_ACK),
            corrupt_next_crc: false,
            frames: 0,
            conversions: 0,
            missed: 0,
        }
    }

    fn status(&self) -> u16 {
        let mode = self.regs[reg::MODE as usize];
        let enabled = (self.regs[reg::CLOCK as usize] >> 8) & 0x0F;
        let drdy = if self.new_data { enabled } else { 0 };
        (if self.locked { 0x8000 } else { 0 }) | (mode & 0x0F00) | drdy
    }

    fn gain(&self, ch: usize) -> f32 {
        let code = (self.regs[reg::GAIN1 as usize] >> (4 * ch)) & 0x7;
        f32::from(1u8 << code)
    }

    fn code(&self, ch: usize, volts: f32) -> i32 {
        let x = f64::from(volts) * f64::from(self.gain(ch)) / f64::from(VREF_V) * 8_388_608.0;
        x.round().clamp(-8_388_608.0, 8_388_607.0) as i32
    }

    fn read_reg(&self, addr: u8) -> u16 {
        match addr {
            reg::STATUS => self.status(),
            a if (a as usize) < REGS => self.regs[a as usize],
            _ => 0,
        }
    }

    /// MISO bytes of the frame that is starting.
    fn miso_frame(&mut self) -> Vec<u8> {
        let mut words: Vec<u32> = Vec::with_capacity(10);
        match self.pending.clone() {
            Pending::Status => words.push(u32::from(self.status())),
            Pending::Word(w) => words.push(u32::from(w)),
            Pending::Registers { ack, start, n } => {
                words.push(u32::from(ack));
                for k in 0..n {
                    words.push(u32::from(self.read_reg(start.wrapping_add(k))));
                }
            }
        }
        let mut out = Vec::with_capacity(words.len() * WORD_BYTES + 2 * FRAME_BYTES);
        // Response and register words are 16 bits, MSB aligned in the 24-bit word.
        for w in &words {
            out.extend_from_slice(&[(w >> 8) as u8, *w as u8, 0]);
        }
        if !matches!(self.pending, Pending::Registers { .. }) {
            let enabled = (self.regs[reg::CLOCK as usize] >> 8) & 0x0F;
            for ch in 0..4 {
                let c = if enabled & (1 << ch) != 0 { self.codes[ch] } else { 0 };
                let b = (c as u32).to_be_bytes();
                out.extend_from_slice(&b[1..4]);
            }
        }
        let mut crc = crc16_ccitt(&out);
        if self.corrupt_next_crc {
            crc ^= 0x0001;
            self.corrupt_next_crc = false;
        }
        out.extend_from_slice(&[(crc >> 8) as u8, crc as u8, 0]);
        out
    }

    /// Interprets the MOSI bytes of a finished frame.
    fn execute(&mut self, mosi: &[u8]) {
        if mosi.len() < 2 {
            self.pending = Pending::Status;
            return;
        }
        let word = |i: usize| -> Option<u16> {
            let at = i * WORD_BYTES;
            mosi.get(at..at + 2).map(|b| u16::from_be_bytes([b[0], b[1]]))
        };
        let command = word(0).unwrap_or(0);
        self.pending = match command {
            cmd::NULL => Pending::Status,
            cmd::RESET => {
                if mosi.len() >= FRAME_BYTES {
                    let (inputs, codes) = (self.inputs_v, self.codes);
                    *self = State {
                        inputs_v: inputs,
                        codes,
                        frames: self.frames,
                        conversions: self.conversions,
                        missed: self.missed,
                        ..State::new()
                    };
                    Pending::Word(cmd::RESET_ACK)
                } else {
                    // Short frame: not executed, the command is echoed.
                    Pending::Word(cmd::RESET)
                }
            }
            cmd::STANDBY => {
                self.standby = true;
                Pending::Word(cmd::STANDBY)
            }
            cmd::WAKEUP => {
                self.standby = false;
                Pending::Word(cmd::WAKEUP)
            }
            cmd::LOCK => {
                self.locked = true;
                Pending::Word(cmd::LOCK)
            }
            cmd::UNLOCK => {
                self.locked = false;
                Pending::Word(cmd::UNLOCK)
            }
            c if c & 0xE000 == 0x6000 => {
                let addr = ((c >> 7) & 0x3F) as u8;
                let n = (c & 0x7F) as u8 + 1;
                if self.locked {
                    Pending::Status
                } else {
                    let mut written = 0u8;
                    for k in 0..n {
                        let a = addr.wrapping_add(k) as usize;
                        let Some(v) = word(1 + k as usize) else { break };
                        if a < REGS && a != reg::ID as usize && a != reg::STATUS as usize {
                            self.regs[a] = v;
                        }
                        written += 1;
                    }
                    if written == 0 {
                        Pending::Status
                    } else {
                        Pending::Word(cmd::wreg_ack(addr, written))
                    }
                }
            }
            c if c & 0xE000 == 0xA000 => {
                let addr = ((c >> 7) & 0x3F) as u8;
                let n = (c & 0x7F) as u8 + 1;
                if n == 1 {
                    Pending::Word(self.read_reg(addr))
                } else {
                    Pending::Registers {
                        ack: cmd::rreg_ack(addr, n),
                        start: addr,
                        n,
                    }
                }
            }
            _ => Pending::Status,
        };
    }
}

/// The rig's handle on the simulated device; clones share the device.
#[derive(Clone, Debug)]
pub struct SimAds131 {
    state: Rc<RefCell<State>>,
}

impl Default for SimAds131 {
    fn default() -> Self {
        Self::new()
    }
}

impl SimAds131 {
    /// A device just after power-on: default registers, no conversion yet.
    pub fn new() -> Self {
        SimAds131 {
            state: Rc::new(RefCell::new(State::new())),
        }
    }

    /// The SPI side for the driver.
    pub fn spi(&self) -> SimAds131Spi {
        SimAds131Spi {
            state: Rc::clone(&self.state),
        }
    }

    /// The DRDY pin for the driver (low while an unread conversion is waiting).
    pub fn drdy(&self) -> SimAds131Drdy {
        SimAds131Drdy {
            state: Rc::clone(&self.state),
        }
    }

    /// Sets the differential input of each channel, V; takes effect at the next conversion.
    pub fn set_inputs(&self, volts: [f32; 4]) {
        self.state.borrow_mut().inputs_v = volts;
    }

    /// Completes a conversion: latches the codes of the current inputs and pulls DRDY low.
    /// Ignored in standby. A conversion while the previous one is unread counts as missed.
    pub fn conversion_ready(&self) {
        let mut s = self.state.borrow_mut();
        if s.standby {
            return;
        }
        if s.new_data {
            s.missed += 1;
        }
        s.codes = core::array::from_fn(|ch| s.code(ch, s.inputs_v[ch]));
        s.new_data = true;
        s.conversions += 1;
    }

    /// The code channel `ch` would convert `volts` to at the current gain.
    pub fn code_for(&self, ch: usize, volts: f32) -> i32 {
        self.state.borrow().code(ch.min(3), volts)
    }

    /// PGA gain of channel `ch` as written by the firmware.
    pub fn gain(&self, ch: usize) -> f32 {
        self.state.borrow().gain(ch.min(3))
    }

    /// A register as the device holds it.
    pub fn register(&self, addr: u8) -> u16 {
        self.state.borrow().read_reg(addr)
    }

    /// Data rate set by the CLOCK register's OSR at an 8.192 MHz CLKIN, Hz.
    pub fn data_rate_hz(&self) -> f32 {
        let osr = (self.register(reg::CLOCK) >> 2) & 0x7;
        8_192_000.0 / 2.0 / (128u32 << osr) as f32
    }

    /// True while the register map is locked.
    pub fn is_locked(&self) -> bool {
        self.state.borrow().locked
    }

    /// Flips a bit of the next frame's CRC (fault injection).
    pub fn corrupt_next_crc(&self) {
        self.state.borrow_mut().corrupt_next_crc = true;
    }

    /// SPI frames exchanged so far.
    pub fn frames(&self) -> u64 {
        self.state.borrow().frames
    }

    /// Conversions completed so far.
    pub fn conversions(&self) -> u64 {
        self.state.borrow().conversions
    }

    /// Conversions overwritten before the firmware read them.
    pub fn missed(&self) -> u64 {
        self.state.borrow().missed
    }
}

/// SPI side of the simulated device: one [`SpiDevice`] transaction is one frame (CS low to high).
#[derive(Debug)]
pub struct SimAds131Spi {
    state: Rc<RefCell<State>>,
}

impl SpiErrorType for SimAds131Spi {
    type Error = Infallible;
}

impl SpiDevice for SimAds131Spi {
    fn transaction(&mut self, operations: &mut [Operation<'_, u8>]) -> Result<(), Infallible> {
        let mut s = self.state.borrow_mut();
        let miso = s.miso_frame();
        let mut mosi: Vec<u8> = Vec::with_capacity(FRAME_BYTES);
        // Past the frame the device shifts out zeros.
        let out = |i: usize| miso.get(i).copied().unwrap_or(0);
        for op in operations.iter_mut() {
            match op {
                Operation::Write(w) => mosi.extend_from_slice(w),
                Operation::Read(r) => {
                    let at = mosi.len();
                    for (k, b) in r.iter_mut().enumerate() {
                        *b = out(at + k);
                    }
                    mosi.resize(at + r.len(), 0);
                }
                Operation::Transfer(r, w) => {
                    let at = mosi.len();
                    for (k, b) in r.iter_mut().enumerate() {
                        *b = out(at + k);
                    }
                    // The longer buffer sets the clock count; MOSI idles low past `w`.
                    let n = r.len().max(w.len());
                    mosi.extend_from_slice(w);
                    mosi.resize(at + n, 0);
                }
                Operation::TransferInPlace(buf) => {
                    let at = mosi.len();
                    mosi.extend_from_slice(buf);
                    for (k, b) in buf.iter_mut().enumerate() {
                        *b = out(at + k);
                    }
                }
                Operation::DelayNs(_) => {}
            }
        }
        if !mosi.is_empty() {
            // Clocking a frame reads the conversion out: DRDY returns high.
            s.new_data = false;
            s.frames += 1;
        }
        s.execute(&mosi);
        Ok(())
    }
}

/// DRDY output of the simulated device (active low).
#[derive(Debug)]
pub struct SimAds131Drdy {
    state: Rc<RefCell<State>>,
}

impl PinErrorType for SimAds131Drdy {
    type Error = Infallible;
}

impl InputPin for SimAds131Drdy {
    fn is_high(&mut self) -> Result<bool, Infallible> {
        Ok(!self.state.borrow().new_data)
    }

    fn is_low(&mut self) -> Result<bool, Infallible> {
        Ok(self.state.borrow().new_data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shovel_firmware::adc::ads131m04::{encode_command_frame, Ads131m04, Config, Error, Gain};
    use shovel_firmware::adc::BridgeAdc;

    fn ready_driver(config: Config) -> (SimAds131, Ads131m04<SimAds131Spi, SimAds131Drdy>) {
        let sim = SimAds131::new();
        let mut adc = Ads131m04::new(sim.spi(), sim.drdy(), config);
        assert_eq!(adc.init().unwrap(), SIM_ID);
        (sim, adc)
    }

    #[test]
    fn driver_init_configures_the_simulated_device() {
        let config = Config::default();
        let (sim, _adc) = ready_driver(config);
        assert_eq!(sim.register(reg::CLOCK), config.clock_register());
        assert_eq!(sim.register(reg::GAIN1), 0x0777);
        assert_eq!(sim.gain(0), 128.0);
        assert_eq!(sim.gain(3), 1.0);
        assert_eq!(sim.data_rate_hz(), 1000.0);
        assert!(!sim.is_locked());
    }

    #[test]
    fn driver_reads_back_the_voltages_within_one_lsb() {
        let (sim, mut adc) = ready_driver(Config::default());
        assert_eq!(adc.poll().unwrap(), None, "no conversion yet");
        let inputs = [
            [0.004_321, -0.009_000, 0.000_123_4, 0.873_2],
            [-0.009_375, 0.009_374_99, 0.0, -1.2],
            [1e-7, -1e-7, 0.005, 0.000_1],
        ];
        for v in inputs {
            sim.set_inputs(v);
            sim.conversion_ready();
            let c = adc.poll().unwrap().expect("DRDY was low");
            assert_eq!(c.status & 0x000F, 0x000F, "DRDY bits of all channels");
            for (ch, (&count, &set)) in c.counts.iter().zip(&v).enumerate() {
                let lsb = 1.2 / sim.gain(ch) / 8_388_608.0;
                let got = adc.input_volts(ch, count);
                assert!(
                    (got - set).abs() <= lsb,
                    "ch {ch}: set {set} V, read {got} V (LSB {lsb})"
                );
            }
            assert_eq!(adc.poll().unwrap(), None, "DRDY high again after the read");
        }
        assert_eq!(sim.missed(), 0);
    }

    #[test]
    fn ratiometric_reading_of_a_simulated_bridge() {
        // A 2 mV/V bridge at 3.3 V excitation outputs 6.6 mV.
        let (sim, mut adc) = ready_driver(Config::default());
        sim.set_inputs([0.0066, -0.0033, 0.0, 0.0]);
        sim.conversion_ready();
        let c = adc.poll().unwrap().unwrap();
        assert!((adc.mv_per_v(0, c.counts[0]) - 2.0).abs() < 1e-4);
        assert!((adc.mv_per_v(1, c.counts[1]) + 1.0).abs() < 1e-4);
    }

    #[test]
    fn overrange_inputs_clip_to_full_scale() {
        let (sim, mut adc) = ready_driver(Config {
            gain: [Gain::X1; 4],
            ..Config::default()
        });
        sim.set_inputs([2.0, -2.0, 1.2, -1.2]);
        sim.conversion_ready();
        let c = adc.poll().unwrap().unwrap();
        assert_eq!(c.counts, [8_388_607, -8_388_608, 8_388_607, -8_388_608]);
    }

    #[test]
    fn corrupted_crc_reaches_the_driver_as_an_error() {
        let (sim, mut adc) = ready_driver(Config::default());
        sim.conversion_ready();
        sim.corrupt_next_crc();
        assert!(matches!(adc.poll(), Err(Error::Crc { .. })));
        // The next frame is clean again.
        sim.conversion_ready();
        assert!(adc.poll().unwrap().is_some());
    }

    #[test]
    fn missed_conversions_are_counted() {
        let (sim, mut adc) = ready_driver(Config::default());
        sim.conversion_ready();
        sim.conversion_ready();
        assert!(adc.poll().unwrap().is_some());
        assert_eq!(sim.missed(), 1);
        assert_eq!(sim.conversions(), 2);
    }

    fn frame(spi: &mut SimAds131Spi, cmd: u16, data: &[u16]) -> [u8; FRAME_BYTES] {
        let mut b = encode_command_frame(cmd, data);
        spi.transfer_in_place(&mut b).unwrap();
        b
    }

    #[test]
    fn device_side_protocol_details() {
        let sim = SimAds131::new();
        let mut spi = sim.spi();
        let spi = &mut spi;
        // The first frame after power-on answers like a reset.
        assert_eq!(&frame(spi, cmd::LOCK, &[])[..2], &[0xFF, 0x24]);
        assert!(sim.is_locked());
        // WREG while locked is ignored.
        assert_eq!(&frame(spi, cmd::wreg(reg::GAIN1, 1), &[0x0111])[..2], &[0x05, 0x55]);
        assert_eq!(sim.register(reg::GAIN1), 0);
        frame(spi, cmd::UNLOCK, &[]);
        let r = frame(spi, cmd::wreg(reg::GAIN1, 2), &[0x0111, 0x0222]);
        assert_eq!(&r[..2], &[0x06, 0x55]);
        assert_eq!(sim.register(reg::GAIN1), 0x0111);
        assert_eq!(sim.register(0x05), 0x0222);
        // Multi-register read: acknowledge, then the values, then a CRC over them.
        let r = frame(spi, cmd::rreg(reg::GAIN1, 2), &[]);
        assert_eq!(&r[..2], &[0x42, 0x01], "WREG ack for 2 registers at 0x04");
        let r = frame(spi, cmd::NULL, &[]);
        assert_eq!(&r[..9], &[0xE2, 0x01, 0, 0x01, 0x11, 0, 0x02, 0x22, 0]);
        assert_eq!(
            u16::from_be_bytes([r[9], r[10]]),
            crc16_ccitt(&r[..9]),
            "CRC follows the register words"
        );
        // A RESET in a one-word frame is echoed, not executed.
        let mut short = [0x00, 0x11, 0x00];
        spi.transfer_in_place(&mut short).unwrap();
        assert_eq!(&frame(spi, cmd::NULL, &[])[..2], &[0x00, 0x11]);
        assert_eq!(sim.register(reg::GAIN1), 0x0111);
        // A full RESET frame restores the defaults.
        frame(spi, cmd::RESET, &[]);
        assert_eq!(&frame(spi, cmd::NULL, &[])[..2], &[0xFF, 0x24]);
        assert_eq!(sim.register(reg::GAIN1), 0);
        assert_eq!(sim.register(reg::CLOCK), 0x0F0E);
    }
}
