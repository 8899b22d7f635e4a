//! Bridge ADC drivers behind one trait.
//!
//! Both drivers deliver raw two's-complement codes ([`Conversion::counts`]) and convert them to a
//! ratiometric bridge output in mV/V ([`BridgeAdc::mv_per_v`]); calibration to newtons happens in
//! [`crate::calib`], never in the driver, so raw data stays raw.
//!
//! - [`ads131m04::Ads131m04`]: TI ADS131M04, 4 simultaneously sampled 24-bit channels over SPI.
//! - [`hx711::Hx711`]: Avia HX711, one 24-bit channel at a time, bit-banged.

pub mod ads131m04;
pub mod ads131m04_model;
pub mod hx711;

/// Largest positive 24-bit code (0x7FFFFF).
pub const CODE_MAX: i32 = (1 << 23) - 1;
/// Most negative 24-bit code (0x800000).
pub const CODE_MIN: i32 = -(1 << 23);
/// Codes per unit of normalised full scale (2^23).
pub const FULL_SCALE_COUNTS: f32 = 8_388_608.0;

/// One set of simultaneous conversions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Conversion {
    /// Signed codes of channels `0..channels`; entries past `channels` are zero.
    pub counts: [i32; 4],
    /// How many entries of `counts` are valid.
    pub channels: u8,
    /// Device status word that came with the data (driver specific; see each driver).
    pub status: u16,
}

/// A bridge ADC: non-blocking conversions and a ratiometric scale.
pub trait BridgeAdc {
    /// Error of the bus or pins underneath.
    type Error: core::fmt::Debug;

    /// Number of channels delivered per conversion.
    fn channels(&self) -> usize;

    /// Non-blocking: Ok(None) when no new conversion is ready (DRDY not asserted).
    fn poll(&mut self) -> Result<Option<Conversion>, Self::Error>;

    /// Ratiometric reading of channel `ch` in mV/V of bridge excitation.
    fn mv_per_v(&self, ch: usize, counts: i32) -> f32;
}

/// Sign-extends the low 24 bits of `raw` to an `i32`.
pub const fn sign_extend_24(raw: u32) -> i32 {
    ((raw << 8) as i32) >> 8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_extension_of_24_bit_codes() {
        assert_eq!(sign_extend_24(0x7F_FFFF), CODE_MAX);
        assert_eq!(sign_extend_24(0x80_0000), CODE_MIN);
        assert_eq!(sign_extend_24(0xFF_FFFF), -1);
        assert_eq!(sign_extend_24(0x00_0001), 1);
        // Bits above 24 are ignored.
        assert_eq!(sign_extend_24(0xAB80_0000), CODE_MIN);
    }
}
