//! The shovel DAQ node on a Cortex-M4F: the firmware core's node, ADS131M04 driver, filter,
//! calibration, protocol and journal, compiled for `thumbv7em-none-eabihf`.
//!
//! Board support here is for QEMU's `mps2-an386` (ARM MPS2 with a Cortex-M4), which has no bridge
//! ADC and no CAN controller: the ADS131M04 is the firmware's own device model behind the real
//! driver, fed by a built-in test signal (a shank loaded with a known draft), the flash is RAM, and
//! each CAN frame the node transmits is printed in candump format over semihosting. The host test
//! `tests/tests/board_qemu.rs` boots this image and decodes what it prints. A production board
//! replaces `Board` with its MCU's SPI, DRDY pin, flash and CAN peripheral.
#![no_std]
#![no_main]

use core::cell::RefCell;
use core::convert::Infallible;
use core::fmt::Write as _;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hio};
use panic_semihosting as _;
use shovel_firmware::adc::ads131m04::{Ads131m04, Config, Osr};
use shovel_firmware::adc::ads131m04_model::{DeviceModel, ModelDrdy, ModelSpi};
use shovel_firmware::calib::{Calibration, ChannelCal, TempChannel};
use shovel_firmware::journal::RamFlash;
use shovel_firmware::node::{Node, NodeConfig};
use shovel_firmware::protocol::{CommandCode, Frame};

/// Built-in test signal: draft in N at device time `t` s (mean 2400 N with a 1.3 Hz swing).
fn test_draft(t: f32) -> f32 {
    2400.0 + 300.0 * libm::sinf(2.0 * core::f32::consts::PI * 1.3 * t)
}

/// Shank sensitivity of the test signal, mV/V per N, and the excitation, V.
const MVV_PER_N: f32 = 2.0e-4;
const EXCITATION_V: f32 = 3.3;

/// The shunt-switch GPIO (no shunt on this board).
struct NoShunt;
impl embedded_hal::digital::ErrorType for NoShunt {
    type Error = Infallible;
}
impl embedded_hal::digital::OutputPin for NoShunt {
    fn set_low(&mut self) -> Result<(), Infallible> {
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Infallible> {
        Ok(())
    }
}

/// A line buffer printed through semihosting.
struct Line {
    buf: [u8; 64],
    n: usize,
}
impl core::fmt::Write for Line {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        for &b in s.as_bytes() {
            if self.n < self.buf.len() {
                self.buf[self.n] = b;
                self.n += 1;
            }
        }
        Ok(())
    }
}

/// Ends the QEMU session with a failure status.
fn fail() -> ! {
    debug::exit(debug::EXIT_FAILURE);
    #[allow(clippy::empty_loop)]
    loop {}
}

#[entry]
fn main() -> ! {
    let Ok(mut out) = hio::hstdout() else { fail() };
    let model = RefCell::new(DeviceModel::new());
    let cfg = NodeConfig::default();
    let config = Config {
        osr: Osr::Osr2048,
        excitation_v: EXCITATION_V,
        ..Config::default()
    };
    let mut adc = Ads131m04::new(ModelSpi(&model), ModelDrdy(&model), config);
    if adc.init().is_err() {
        let _ = out.write_str("adc init failed\n");
        fail();
    }
    let mut cal = Calibration::default();
    for c in cal.channels.iter_mut() {
        *c = ChannelCal {
            span_n_per_mv_per_v: 1.0 / MVV_PER_N,
            ..ChannelCal::default()
        };
    }
    // A TMP36-like sensor on channel 3: 0.5 V at 0 °C, 10 mV/°C, read in mV/V of 3.3 V.
    cal.temperature = TempChannel {
        offset_c: -50.0,
        slope_c_per_unit: EXCITATION_V / 1000.0 / 0.01,
    };
    let flash: RamFlash<65536> = RamFlash::default();
    let mut node = match Node::new(adc, flash, 65536, NoShunt, cal, cfg) {
        Ok(n) => n,
        Err(_) => {
            let _ = out.write_str("node start failed\n");
            fail();
        }
    };
    node.command(CommandCode::Start, 0);
    let rate = cfg.adc_rate_hz as f32;
    let seconds = 2.0;
    let mut logging_from: Option<u32> = None;
    for i in 0..(seconds * rate) as u32 {
        let t = i as f32 / rate;
        // No load while taring, then the test signal from the start of the run.
        let draft = match logging_from {
            Some(i0) => test_draft((i - i0) as f32 / rate),
            None => 0.0,
        };
        let v = draft * MVV_PER_N * 1e-3 * EXCITATION_V;
        {
            let mut m = model.borrow_mut();
            m.set_inputs([v, 0.0, 0.0, 0.5 + 0.01 * 22.0]);
            m.conversion_ready();
        }
        let now_ms = (t * 1000.0) as u64;
        let _ = node.poll(now_ms, 1_765_000_000, &mut |f: &Frame| {
            print_frame(&mut out, now_ms, f);
            true
        });
        if logging_from.is_none() && node.state() == shovel_firmware::protocol::NodeState::Logging {
            logging_from = Some(i);
        }
    }
    node.command(CommandCode::Stop, 0);
    let _ = writeln!(out, "done run {} samples {}", node.run(), node.samples());
    debug::exit(debug::EXIT_SUCCESS);
    #[allow(clippy::empty_loop)]
    loop {}
}

fn print_frame(out: &mut hio::HostStream, now_ms: u64, f: &Frame) {
    let mut l = Line { buf: [0; 64], n: 0 };
    let _ = write!(
        l,
        "({:010}.{:06}) can0 {:08X}#",
        now_ms / 1000,
        (now_ms % 1000) * 1000,
        f.id
    );
    for b in f.payload() {
        let _ = write!(l, "{b:02X}");
    }
    let _ = l.write_str("\n");
    let _ = out.write_all(&l.buf[..l.n]);
}
