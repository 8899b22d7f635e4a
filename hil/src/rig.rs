//! The rig: the firmware node with a simulated strain-gauge shank, bridge temperature sensor,
//! shunt switch and ADS131M04, all on the host. Loads in newtons go in; CAN frames come out, made
//! by the same firmware code that runs on the board (driver, filter, calibration, protocol, journal).

use crate::flash::VecFlash;
use crate::sim_ads131::{SimAds131, SimAds131Drdy, SimAds131Spi};
use embedded_hal::digital::{ErrorType, OutputPin};
use shovel_firmware::adc::ads131m04::{Ads131m04, Config, Osr};
use shovel_firmware::calib::{self, Calibration, ChannelCal, TempChannel, FORCE_CHANNELS};
use shovel_firmware::node::{Node, NodeConfig};
use shovel_firmware::protocol::Frame;
use std::cell::Cell;
use std::convert::Infallible;
use std::rc::Rc;

/// Load on the shovel at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Load {
    /// Draft, N.
    pub draft: f32,
    /// Vertical force, N.
    pub vertical: f32,
    /// Lateral force, N.
    pub lateral: f32,
    /// Bridge temperature, °C.
    pub temp_c: f32,
}

/// The physical shank: how loads become bridge outputs (the "truth" the calibration must recover).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShankModel {
    /// Sensitivity per force channel, mV/V per N.
    pub mv_per_v_per_n: [f32; FORCE_CHANNELS],
    /// Bridge output at no load and 20 °C, mV/V.
    pub zero_mv_per_v: [f32; FORCE_CHANNELS],
    /// Zero drift, mV/V per °C.
    pub tempco_mv_per_v_per_c: [f32; FORCE_CHANNELS],
    /// Bridge resistance, Ω, and shunt resistor, Ω.
    pub bridge_ohm: f32,
    /// Shunt resistor, Ω.
    pub shunt_ohm: f32,
    /// Excitation, V.
    pub excitation_v: f32,
}

impl Default for ShankModel {
    /// 0.2 mV/V per kN on every channel (5 kN per mV/V), small zero offsets and drift, 350 Ω bridges
    /// with a 174.65 kΩ shunt (1000 µε at GF 2), 3.3 V excitation.
    fn default() -> Self {
        ShankModel {
            mv_per_v_per_n: [2.0e-4; FORCE_CHANNELS],
            zero_mv_per_v: [0.042, -0.031, 0.018],
            tempco_mv_per_v_per_c: [4.0e-4, -3.0e-4, 2.0e-4],
            bridge_ohm: 350.0,
            shunt_ohm: 174_650.0,
            excitation_v: 3.3,
        }
    }
}

/// The bridge temperature sensor: 0.5 V at 0 °C, 10 mV per °C (a TMP36-like part) on channel 3.
pub const TEMP_V_AT_0C: f32 = 0.5;
/// Sensor slope, V per °C.
pub const TEMP_V_PER_C: f32 = 0.01;

impl ShankModel {
    /// Bridge outputs in mV/V for a load, with the shunt switched in or not.
    pub fn bridge_mv_per_v(&self, load: &Load, shunt: bool) -> [f32; FORCE_CHANNELS] {
        let f = [load.draft, load.vertical, load.lateral];
        let s = if shunt {
            calib::shunt_mv_per_v(self.bridge_ohm, self.shunt_ohm)
        } else {
            0.0
        };
        core::array::from_fn(|c| {
            self.zero_mv_per_v[c]
                + self.tempco_mv_per_v_per_c[c] * (load.temp_c - 20.0)
                + self.mv_per_v_per_n[c] * f[c]
                + s
        })
    }

    /// ADC input voltages (channels 0–2 bridges, 3 temperature sensor).
    pub fn adc_volts(&self, load: &Load, shunt: bool) -> [f32; 4] {
        let b = self.bridge_mv_per_v(load, shunt);
        [
            b[0] * 1e-3 * self.excitation_v,
            b[1] * 1e-3 * self.excitation_v,
            b[2] * 1e-3 * self.excitation_v,
            TEMP_V_AT_0C + TEMP_V_PER_C * load.temp_c,
        ]
    }

    /// The factory calibration: a two-point span calibration per channel (0 N and 5 kN), the zero
    /// tempco from readings at 20 and 40 °C, the shunt target from the bridge and shunt resistors.
    pub fn factory_calibration(&self) -> Calibration {
        let mut cal = Calibration {
            serial: 0x5348_0001,
            cal_time_s: 1_760_000_000,
            ..Default::default()
        };
        let at = |f: f32, t: f32| Load {
            draft: f,
            vertical: f,
            lateral: f,
            temp_c: t,
        };
        for c in 0..FORCE_CHANNELS {
            let z = self.bridge_mv_per_v(&at(0.0, 20.0), false)[c];
            let p = self.bridge_mv_per_v(&at(5000.0, 20.0), false)[c];
            let hot = self.bridge_mv_per_v(&at(0.0, 40.0), false)[c];
            let tp = calib::two_point((z, 0.0), (p, 5000.0)).expect("distinct calibration points");
            cal.channels[c] = ChannelCal {
                zero_mv_per_v: tp.zero_mv_per_v,
                span_n_per_mv_per_v: tp.span_n_per_mv_per_v,
                zero_tempco_mv_per_v_per_c: (hot - z) / 20.0,
                shunt_target_mv_per_v: calib::shunt_mv_per_v(self.bridge_ohm, self.shunt_ohm),
            };
        }
        // Reading in mV/V of the 3.3 V supply → °C.
        let slope = self.excitation_v / 1000.0 / TEMP_V_PER_C;
        cal.temperature = TempChannel {
            offset_c: -TEMP_V_AT_0C / TEMP_V_PER_C,
            slope_c_per_unit: slope,
        };
        cal.tare_temp_c = 20.0;
        cal
    }
}

/// The shunt-switch GPIO of the rig.
#[derive(Clone, Debug, Default)]
pub struct ShuntPin(pub Rc<Cell<bool>>);

impl ErrorType for ShuntPin {
    type Error = Infallible;
}

impl OutputPin for ShuntPin {
    fn set_low(&mut self) -> Result<(), Infallible> {
        self.0.set(false);
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Infallible> {
        self.0.set(true);
        Ok(())
    }
}

/// The node type the rig runs.
pub type RigNode = Node<Ads131m04<SimAds131Spi, SimAds131Drdy>, VecFlash, ShuntPin>;

/// Journal size of the rig's flash.
pub const FLASH_SIZE: usize = 8 << 20;

/// The firmware node with simulated peripherals.
pub struct Rig {
    /// The node.
    pub node: RigNode,
    sim: SimAds131,
    shank: ShankModel,
    shunt: Rc<Cell<bool>>,
    conversions: u64,
}

impl Rig {
    /// Powers up a unit with the given flash image (its journal survives across rigs).
    pub fn new(flash: VecFlash, shank: ShankModel, cfg: NodeConfig) -> Result<Rig, String> {
        Rig::with_calibration(flash, shank, shank.factory_calibration(), cfg)
    }

    /// Powers up a unit whose shank is `shank` but whose calibration record is `calibration` — a
    /// unit that drifted since its factory calibration (span or zero-tempco error).
    pub fn with_calibration(
        flash: VecFlash,
        shank: ShankModel,
        calibration: Calibration,
        cfg: NodeConfig,
    ) -> Result<Rig, String> {
        let sim = SimAds131::new();
        let config = Config {
            osr: osr_for(cfg.adc_rate_hz)?,
            excitation_v: shank.excitation_v,
            ..Config::default()
        };
        let mut adc = Ads131m04::new(sim.spi(), sim.drdy(), config);
        adc.init().map_err(|e| format!("ADC init: {e:?}"))?;
        let shunt = Rc::new(Cell::new(false));
        let size = flash.bytes().len() as u32;
        let node = Node::new(adc, flash, size, ShuntPin(shunt.clone()), calibration, cfg)
            .map_err(|e| format!("node start: {e:?}"))?;
        Ok(Rig {
            node,
            sim,
            shank,
            shunt,
            conversions: 0,
        })
    }

    /// One ADC conversion at `load`; the node then runs and may transmit through `tx`.
    pub fn step(&mut self, load: &Load, now_ms: u64, unix_s: u32, tx: &mut impl FnMut(&Frame) -> bool) {
        self.sim.set_inputs(self.shank.adc_volts(load, self.shunt.get()));
        self.sim.conversion_ready();
        self.conversions += 1;
        // The simulated SPI cannot fail.
        let _ = self.node.poll(now_ms, unix_s, tx);
    }

    /// Runs timers and uploads without a new conversion.
    pub fn idle(&mut self, now_ms: u64, unix_s: u32, tx: &mut impl FnMut(&Frame) -> bool) {
        let _ = self.node.poll(now_ms, unix_s, tx);
    }

    /// Conversions so far.
    pub fn conversions(&self) -> u64 {
        self.conversions
    }
}

fn osr_for(rate: u32) -> Result<Osr, String> {
    Ok(match rate {
        32_000 => Osr::Osr128,
        16_000 => Osr::Osr256,
        8_000 => Osr::Osr512,
        4_000 => Osr::Osr1024,
        2_000 => Osr::Osr2048,
        1_000 => Osr::Osr4096,
        500 => Osr::Osr8192,
        250 => Osr::Osr16384,
        r => {
            return Err(format!(
                "ADC rate {r} Hz is not an ADS131M04 rate at 8.192 MHz (250 Hz … 32 kHz, powers of two)"
            ))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use shovel_firmware::protocol::{CommandCode, Message, NodeState, FORCE_SCALE_N};

    fn run_constant(load: Load, secs: f64) -> (Vec<Frame>, Rig) {
        let mut rig = Rig::new(VecFlash::new(1 << 20), ShankModel::default(), NodeConfig::default()).unwrap();
        let mut out = Vec::new();
        let zero = Load {
            temp_c: load.temp_c,
            ..Load::default()
        };
        let n = (secs * 2000.0) as u64;
        rig.node.command(CommandCode::Start, 0);
        for i in 0..n {
            // Unloaded while taring (first 0.6 s), then the load.
            let l = if i < 1200 { zero } else { load };
            rig.step(&l, i / 2, 1_765_000_000, &mut |f| {
                out.push(*f);
                true
            });
        }
        (out, rig)
    }

    #[test]
    fn constant_load_comes_out_in_newtons() {
        let load = Load {
            draft: 2400.0,
            vertical: -800.0,
            lateral: 55.5,
            temp_c: 31.0,
        };
        let (frames, rig) = run_constant(load, 2.0);
        assert_eq!(rig.node.state(), NodeState::Logging);
        let last_a = frames
            .iter()
            .rev()
            .find_map(|f| match Message::decode(f) {
                Ok((Message::SampleA(a), _)) => Some(a),
                _ => None,
            })
            .unwrap();
        // The 24-bit ADC resolves 0.002 N; the frame carries 0.05 N steps.
        assert!(
            (f64::from(last_a.draft_raw) * FORCE_SCALE_N - 2400.0).abs() <= 0.1,
            "{last_a:?}"
        );
        assert!(
            (f64::from(last_a.vertical_raw) * FORCE_SCALE_N + 800.0).abs() <= 0.1,
            "{last_a:?}"
        );
        // 200 Hz output: about 1.47 s of logging after the filter warm-up and the 0.5 s tare.
        let n_a = frames
            .iter()
            .filter(|f| matches!(Message::decode(f), Ok((Message::SampleA(_), _))))
            .count();
        assert!((285..=300).contains(&n_a), "{n_a}");
    }

    #[test]
    fn shunt_check_passes_with_the_true_shunt() {
        let mut rig = Rig::new(VecFlash::new(1 << 20), ShankModel::default(), NodeConfig::default()).unwrap();
        rig.node.command(CommandCode::ShuntCheck, 0);
        for i in 0..4000u64 {
            rig.step(
                &Load {
                    temp_c: 20.0,
                    ..Load::default()
                },
                i / 2,
                0,
                &mut |_| true,
            );
        }
        let r = rig.node.shunt_results();
        for c in r {
            let c = c.expect("shunt check ran");
            assert!(c.passed && c.deviation_pct.abs() < 0.1, "{c:?}");
        }
    }
}
