//! Errors reported by the engine. Every variant names what was wrong so the user can fix the input.

use thiserror::Error;

/// Everything that can go wrong building or stepping a simulation.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// A physical parameter is outside its admissible range (or not finite).
    #[error("invalid {field} = {value}: expected {expected}")]
    InvalidParameter {
        /// Which field, e.g. `material "soil".poisson_ratio` or `particle 12.radius`.
        field: String,
        /// The rejected value.
        value: f64,
        /// The admissible range in words, e.g. `in (-1, 0.5)`.
        expected: &'static str,
    },
    /// A material index that does not exist in the material table.
    #[error("{field} refers to material #{id}, but only {count} materials are defined")]
    UnknownMaterial {
        /// Which field held the bad index.
        field: String,
        /// The bad index.
        id: usize,
        /// Number of defined materials.
        count: usize,
    },
    /// Two materials that can touch have no interaction (restitution, friction, ...) defined.
    #[error("no interaction defined between materials \"{a}\" and \"{b}\"")]
    MissingInteraction {
        /// First material name.
        a: String,
        /// Second material name.
        b: String,
    },
    /// The time step exceeds the stability limit and `allow_large_time_step` was not set.
    #[error(
        "time step {dt:e} s exceeds the stability limit {limit:e} s ({fraction:.0} % of the Rayleigh time {rayleigh:e} s); \
         lower it or force it"
    )]
    TimeStepTooLarge {
        /// The requested step (s).
        dt: f64,
        /// The largest accepted step (s).
        limit: f64,
        /// The Rayleigh time of the smallest particle (s).
        rayleigh: f64,
        /// `dt / rayleigh` in percent.
        fraction: f64,
    },
    /// The time step exceeds the Verlet stability limit of the stiffest bond and
    /// `allow_large_time_step` was not set.
    #[error(
        "time step {dt:e} s exceeds the stability limit {limit:e} s of the bonds (bond period {period:e} s, \
         reference step period/20 = {recommended:e} s); lower it or force it"
    )]
    BondTimeStepTooLarge {
        /// The requested step (s).
        dt: f64,
        /// The largest stable step 2/ω of the fastest bond mode (s).
        limit: f64,
        /// The shortest bond period of reference §3.5 (s).
        period: f64,
        /// period / 20 (s).
        recommended: f64,
    },
    /// A position, velocity or angular velocity became NaN or infinite; the run stops here.
    #[error("non-finite {quantity} of particle id {particle_id} (index {index}) at step {step}")]
    NonFinite {
        /// Step counter at which it was detected (the step that produced it).
        step: u64,
        /// The particle's stable id.
        particle_id: u32,
        /// The particle's current storage index.
        index: usize,
        /// `position`, `velocity` or `angular velocity`.
        quantity: &'static str,
    },
    /// More than [`crate::MAX_PARTICLE_IDS`] particles added in one simulation.
    #[error(
        "too many particles added in one simulation (at most {} ids: bonds look particles up by id)",
        crate::MAX_PARTICLE_IDS
    )]
    TooManyParticles,
}

/// Shorthand for results of this crate.
pub type Result<T> = core::result::Result<T, SimError>;

/// Checks `value` is finite and satisfies `ok`, else an [`SimError::InvalidParameter`] naming `field`.
pub(crate) fn check(field: impl FnOnce() -> String, value: f64, ok: bool, expected: &'static str) -> Result<()> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(SimError::InvalidParameter {
            field: field(),
            value,
            expected,
        })
    }
}
