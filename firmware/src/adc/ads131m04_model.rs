//! A device model of the TI ADS131M04, no_std: the device side of the SPI frame protocol and the DRDY
//! pin, for running the real driver without the chip (the host rig in `shovel-hil` and the QEMU
//! board image both use it).
//!
//! It models the device side of the SPI frame protocol (24-bit words, 6-word frames, responses
//! one frame late): RESET (only in a full frame, else the 0x0011 echo as on the chip), UNLOCK,
//! LOCK, STANDBY, WAKEUP, WREG (ignored while locked; ID and STATUS are read only), RREG of one
//! register (the value) or several (acknowledge word then the values), and NULL (STATUS, the four
//! channel words and a valid CRC-16-CCITT). The rig sets the differential inputs in volts with
//! [`DeviceModel::set_inputs`] and decides when a conversion completes with
//! [`DeviceModel::conversion_ready`]; codes are `round(V · gain / 1.2 V · 2^23)`, clipped to the
//! 24-bit range, with the gains the firmware wrote to GAIN1.
//!
//! Not modelled: word lengths other than 24 bits, input CRC, the register-map CRC, global chop,
//! offset/gain calibration registers (stored but not applied), conversion noise.

use core::cell::RefCell;
use core::convert::Infallible;

use embedded_hal::digital::{ErrorType as PinErrorType, InputPin};
use embedded_hal::spi::{ErrorType as SpiErrorType, Operation};

use super::ads131m04::{cmd, crc16_ccitt, reg, FRAME_BYTES, VREF_V, WORD_BYTES};

/// Longest frame the model answers: a response word, 128 registers, 4 channels and the CRC.
pub const MAX_FRAME: usize = (1 + 128 + 4 + 1) * WORD_BYTES;

/// MOSI bytes of one frame (bounded; bytes past the bound are clocked but not interpreted).
struct Mosi {
    buf: [u8; MAX_FRAME],
    len: usize,
}

impl Default for Mosi {
    fn default() -> Self {
        Mosi {
            buf: [0; MAX_FRAME],
            len: 0,
        }
    }
}

impl Mosi {
    fn extend(&mut self, b: &[u8]) {
        for &x in b {
            if self.len < MAX_FRAME {
                self.buf[self.len] = x;
            }
            self.len += 1;
        }
    }
    fn resize(&mut self, n: usize, _fill: u8) {
        // MOSI idles low: zeros are what the buffer holds past the written bytes.
        while self.len < n {
            self.extend(&[0]);
        }
    }
    fn len(&self) -> usize {
        self.len
    }
    fn is_empty(&self) -> bool {
        self.len == 0
    }
    fn bytes(&self) -> &[u8] {
        &self.buf[..self.len.min(MAX_FRAME)]
    }
}

impl Default for DeviceModel {
    fn default() -> Self {
        Self::new()
    }
}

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

/// The device: registers, inputs, latched conversion and the frame protocol state.
#[derive(Debug)]
pub struct DeviceModel {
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

impl DeviceModel {
    /// A device just after power-on: default registers, no conversion yet.
    pub fn new() -> Self {
        DeviceModel {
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
        libm::round(x).clamp(-8_388_608.0, 8_388_607.0) as i32
    }

    fn read_reg(&self, addr: u8) -> u16 {
        match addr {
            reg::STATUS => self.status(),
            a if (a as usize) < REGS => self.regs[a as usize],
            _ => 0,
        }
    }

    /// MISO bytes of the frame that is starting (into `out`; returns the length).
    fn miso_frame(&mut self, out: &mut [u8; MAX_FRAME]) -> usize {
        let mut n = 0usize;
        fn put(out: &mut [u8; MAX_FRAME], n: &mut usize, b: &[u8]) {
            for &x in b {
                if *n < MAX_FRAME {
                    out[*n] = x;
                    *n += 1;
                }
            }
        }
        let mut push = |out: &mut [u8; MAX_FRAME], b: &[u8]| put(out, &mut n, b);
        // Response and register words are 16 bits, MSB aligned in the 24-bit word.
        let word = |w: u16| [(w >> 8) as u8, w as u8, 0];
        match self.pending.clone() {
            Pending::Status => push(out, &word(self.status())),
            Pending::Word(w) => push(out, &word(w)),
            Pending::Registers { ack, start, n: count } => {
                push(out, &word(ack));
                for k in 0..count {
                    push(out, &word(self.read_reg(start.wrapping_add(k))));
                }
            }
        }
        if !matches!(self.pending, Pending::Registers { .. }) {
            let enabled = (self.regs[reg::CLOCK as usize] >> 8) & 0x0F;
            for ch in 0..4 {
                let c = if enabled & (1 << ch) != 0 { self.codes[ch] } else { 0 };
                let b = (c as u32).to_be_bytes();
                push(out, &b[1..4]);
            }
        }
        let len = n;
        let mut crc = crc16_ccitt(&out[..len]);
        if self.corrupt_next_crc {
            crc ^= 0x0001;
            self.corrupt_next_crc = false;
        }
        put(out, &mut n, &[(crc >> 8) as u8, crc as u8, 0]);
        n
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
                    *self = DeviceModel {
                        inputs_v: inputs,
                        codes,
                        frames: self.frames,
                        conversions: self.conversions,
                        missed: self.missed,
                        ..DeviceModel::new()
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

impl DeviceModel {
    /// Sets the differential input of each channel, V; takes effect at the next conversion.
    pub fn set_inputs(&mut self, volts: [f32; 4]) {
        self.inputs_v = volts;
    }

    /// Completes a conversion: latches the codes of the current inputs and pulls DRDY low.
    /// Ignored in standby. A conversion while the previous one is unread counts as missed.
    pub fn conversion_ready(&mut self) {
        let s = &mut *self;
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
        self.code(ch.min(3), volts)
    }

    /// PGA gain of channel `ch` as written by the firmware.
    pub fn pga_gain(&self, ch: usize) -> f32 {
        self.gain(ch.min(3))
    }

    /// A register as the device holds it.
    pub fn register(&self, addr: u8) -> u16 {
        self.read_reg(addr)
    }

    /// Data rate set by the CLOCK register's OSR at an 8.192 MHz CLKIN, Hz.
    pub fn data_rate_hz(&self) -> f32 {
        let osr = (self.register(reg::CLOCK) >> 2) & 0x7;
        8_192_000.0 / 2.0 / (128u32 << osr) as f32
    }

    /// True while the register map is locked.
    pub fn is_locked(&self) -> bool {
        self.locked
    }

    /// Flips a bit of the next frame's CRC (fault injection).
    pub fn corrupt_next_crc(&mut self) {
        self.corrupt_next_crc = true;
    }

    /// SPI frames exchanged so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Conversions completed so far.
    pub fn conversions(&self) -> u64 {
        self.conversions
    }

    /// Conversions overwritten before the firmware read them.
    pub fn missed(&self) -> u64 {
        self.missed
    }

    /// True while an unread conversion is waiting (DRDY low).
    pub fn drdy_low(&self) -> bool {
        self.new_data
    }

    /// One SPI transaction (CS low to high) is one frame.
    pub fn transaction(&mut self, operations: &mut [Operation<'_, u8>]) {
        let s = self;
        let mut miso = [0u8; MAX_FRAME];
        let miso_len = s.miso_frame(&mut miso);
        let mut mosi = Mosi::default();
        // Past the frame the device shifts out zeros.
        let out = |i: usize| if i < miso_len { miso[i] } else { 0 };
        for op in operations.iter_mut() {
            match op {
                Operation::Write(w) => mosi.extend(w),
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
                    mosi.extend(w);
                    mosi.resize(at + n, 0);
                }
                Operation::TransferInPlace(buf) => {
                    let at = mosi.len();
                    mosi.extend(buf);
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
        s.execute(mosi.bytes());
    }
}

/// SPI side of a model shared through a `RefCell` (the board keeps it in a static).
pub struct ModelSpi<'a>(pub &'a RefCell<DeviceModel>);

impl SpiErrorType for ModelSpi<'_> {
    type Error = Infallible;
}

impl embedded_hal::spi::SpiDevice for ModelSpi<'_> {
    fn transaction(&mut self, operations: &mut [Operation<'_, u8>]) -> Result<(), Infallible> {
        self.0.borrow_mut().transaction(operations);
        Ok(())
    }
}

/// DRDY pin of a shared model (active low).
pub struct ModelDrdy<'a>(pub &'a RefCell<DeviceModel>);

impl PinErrorType for ModelDrdy<'_> {
    type Error = Infallible;
}

impl InputPin for ModelDrdy<'_> {
    fn is_high(&mut self) -> Result<bool, Infallible> {
        Ok(!self.0.borrow().drdy_low())
    }
    fn is_low(&mut self) -> Result<bool, Infallible> {
        Ok(self.0.borrow().drdy_low())
    }
}
