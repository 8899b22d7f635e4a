//! The library of candidate effects: what a measured draft can have that the simulation lacks, each
//! a physical or instrumental extension with one parameter and its unit. The diagnosis fits them to
//! the residual; the campaign generator hides one of them in synthetic data. Both use the
//! definitions here, so "the effect" means one thing.

use serde::Serialize;
use std::fmt;
use std::str::FromStr;

/// A candidate effect.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Effect {
    /// Inertial force growing with v² that the simulation under-predicts: ΔF = c·v².
    Speed,
    /// The tool works deeper than logged (sinkage, gauge-wheel offset): F = S(v, d + Δd, m).
    Depth,
    /// Moisture along the track differs from the single calibrated set: F = S(v, d, m(x)) instead of
    /// S(v, d, m_set); the parameter is the mean moisture departure.
    Moisture,
    /// Bulk density rising with depth from the homogeneous bin's ρ₀: ΔF = S · G·d / (2ρ₀)
    /// (the weight of the failing wedge scales with the mean density over the worked depth).
    DensityGradient,
    /// Gauge zero drifting with bridge temperature beyond the calibrated compensation:
    /// ΔF = c·(T − T_tare).
    ThermalDrift,
    /// Span error of the force calibration: measured = (1 + g)·F.
    GainError,
    /// Shank resonance: clod impacts ring the shank at f₀; the parameter is the RMS amplitude.
    Vibration,
    /// Force lagging the logged covariates by τ: measured(t) = F(t − τ).
    TimeOffset,
}

impl Effect {
    /// Every effect, in report order.
    pub const ALL: [Effect; 8] = [
        Effect::Speed,
        Effect::Depth,
        Effect::Moisture,
        Effect::DensityGradient,
        Effect::ThermalDrift,
        Effect::GainError,
        Effect::Vibration,
        Effect::TimeOffset,
    ];

    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Effect::Speed => "speed",
            Effect::Depth => "depth",
            Effect::Moisture => "moisture",
            Effect::DensityGradient => "density-gradient",
            Effect::ThermalDrift => "thermal-drift",
            Effect::GainError => "gain-error",
            Effect::Vibration => "vibration",
            Effect::TimeOffset => "time-offset",
        }
    }

    /// Unit of the magnitude.
    pub fn unit(self) -> &'static str {
        match self {
            Effect::Speed => "N s2 m-2",
            Effect::Depth => "m",
            Effect::Moisture => "% (wet basis)",
            Effect::DensityGradient => "kg m-4",
            Effect::ThermalDrift => "N/K",
            Effect::GainError => "%",
            Effect::Vibration => "N",
            Effect::TimeOffset => "s",
        }
    }

    /// Physical (the model is extended) or instrumental (the measurement is corrected).
    pub fn is_physical(self) -> bool {
        matches!(
            self,
            Effect::Speed | Effect::Depth | Effect::Moisture | Effect::DensityGradient
        )
    }

    /// What extending by this effect means, for reports.
    pub fn extension(self) -> &'static str {
        match self {
            Effect::Speed => "add the inertial term c·v² to the simulated draft",
            Effect::Depth => "simulate at the logged depth plus the fitted offset",
            Effect::Moisture => {
                "simulate at the moisture logged along the track through the continuous moisture model, \
                 instead of the single calibrated set"
            }
            Effect::DensityGradient => "simulate a bed whose bulk density rises with depth by the fitted gradient",
            Effect::ThermalDrift => "correct the measured draft for the fitted zero drift against bridge temperature",
            Effect::GainError => "correct the measured draft for the fitted span error",
            Effect::Vibration => "notch the shank's resonance out of the measured draft before comparing",
            Effect::TimeOffset => "shift the measured draft by the fitted lag before comparing",
        }
    }
}

impl fmt::Display for Effect {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Effect {
    type Err = String;
    fn from_str(s: &str) -> Result<Effect, String> {
        Effect::ALL.into_iter().find(|e| e.name() == s).ok_or_else(|| {
            format!(
                "unknown effect `{s}` (one of: {})",
                Effect::ALL.map(Effect::name).join(", ")
            )
        })
    }
}

/// The density of the homogeneous bin when a run has no cores, kg/m³ (the study's field cores:
/// 1450–1490 kg/m³ at 150–200 mm).
pub const NOMINAL_DENSITY: f64 = 1450.0;

/// Draft multiplier of a density gradient `g` (kg/m⁴) over depth `d` from surface density `rho0`.
pub fn density_factor(g: f64, d: f64, rho0: f64) -> f64 {
    1.0 + g * d / (2.0 * rho0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_is_listed() {
        for e in Effect::ALL {
            assert_eq!(e.name().parse::<Effect>().unwrap(), e);
        }
        let err = "humidity".parse::<Effect>().unwrap_err();
        assert!(err.contains("thermal-drift"), "{err}");
    }

    #[test]
    fn density_factor_is_the_mean_density_ratio() {
        // ρ(z) = ρ0 + g z; its mean over 0..d is ρ0 + g d / 2.
        let (g, d, rho0) = (1000.0, 0.2, 1450.0);
        assert!((density_factor(g, d, rho0) - (rho0 + g * d / 2.0) / rho0).abs() < 1e-15);
    }
}
