//! A simulated TI ADS131M04 for the rig: the firmware's no_std device model
//! ([`shovel_firmware::adc::ads131m04_model`]) behind an [`SpiDevice`] and a DRDY [`InputPin`]
//! that share it, so the rig keeps a handle to set inputs and trigger conversions.

use std::cell::RefCell;
use std::convert::Infallible;
use std::rc::Rc;

use embedded_hal::digital::{ErrorType as PinErrorType, InputPin};
use embedded_hal::spi::{ErrorType as SpiErrorType, Operation, SpiDevice};
use shovel_firmware::adc::ads131m04::reg;
use shovel_firmware::adc::ads131m04_model::DeviceModel;

/// ID register of the simulated part (ADS131M04, revision 0).
pub const SIM_ID: u16 = 0x2400;

/// The rig's handle on the simulated device; clones share the device.
#[derive(Clone, Debug, Default)]
pub struct SimAds131 {
    state: Rc<RefCell<DeviceModel>>,
}

impl SimAds131 {
    /// A device just after power-on: default registers, no conversion yet.
    pub fn new() -> Self {
        Self::default()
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
        self.state.borrow_mut().set_inputs(volts);
    }

    /// Completes a conversion: latches the codes of the current inputs and pulls DRDY low.
    pub fn conversion_ready(&self) {
        self.state.borrow_mut().conversion_ready();
    }

    /// The code channel `ch` would convert `volts` to at the current gain.
    pub fn code_for(&self, ch: usize, volts: f32) -> i32 {
        self.state.borrow().code_for(ch, volts)
    }

    /// PGA gain of channel `ch` as written by the firmware.
    pub fn gain(&self, ch: usize) -> f32 {
        self.state.borrow().pga_gain(ch)
    }

    /// A register as the device holds it.
    pub fn register(&self, addr: u8) -> u16 {
        self.state.borrow().register(addr)
    }

    /// Data rate set by the CLOCK register's OSR at an 8.192 MHz CLKIN, Hz.
    pub fn data_rate_hz(&self) -> f32 {
        let osr = (self.register(reg::CLOCK) >> 2) & 0x7;
        8_192_000.0 / 2.0 / (128u32 << osr) as f32
    }

    /// True while the register map is locked.
    pub fn is_locked(&self) -> bool {
        self.state.borrow().is_locked()
    }

    /// Flips a bit of the next frame's CRC (fault injection).
    pub fn corrupt_next_crc(&self) {
        self.state.borrow_mut().corrupt_next_crc();
    }

    /// SPI frames exchanged so far.
    pub fn frames(&self) -> u64 {
        self.state.borrow().frames()
    }

    /// Conversions completed so far.
    pub fn conversions(&self) -> u64 {
        self.state.borrow().conversions()
    }

    /// Conversions overwritten before the firmware read them.
    pub fn missed(&self) -> u64 {
        self.state.borrow().missed()
    }
}

/// SPI side of the simulated device: one [`SpiDevice`] transaction is one frame (CS low to high).
#[derive(Debug)]
pub struct SimAds131Spi {
    state: Rc<RefCell<DeviceModel>>,
}

impl SpiErrorType for SimAds131Spi {
    type Error = Infallible;
}

impl SpiDevice for SimAds131Spi {
    fn transaction(&mut self, operations: &mut [Operation<'_, u8>]) -> Result<(), Infallible> {
        self.state.borrow_mut().transaction(operations);
        Ok(())
    }
}

/// DRDY output of the simulated device (active low).
#[derive(Debug)]
pub struct SimAds131Drdy {
    state: Rc<RefCell<DeviceModel>>,
}

impl PinErrorType for SimAds131Drdy {
    type Error = Infallible;
}

impl InputPin for SimAds131Drdy {
    fn is_high(&mut self) -> Result<bool, Infallible> {
        Ok(!self.state.borrow().drdy_low())
    }

    fn is_low(&mut self) -> Result<bool, Infallible> {
        Ok(self.state.borrow().drdy_low())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shovel_firmware::adc::ads131m04::{
        cmd, crc16_ccitt, encode_command_frame, Ads131m04, Config, Error, Gain, FRAME_BYTES,
    };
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
