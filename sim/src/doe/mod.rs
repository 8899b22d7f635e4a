//! Designed experiments and response surfaces (issue 4): the designs of Design-Expert, pyDOE3 and
//! R `rsm`, least-squares fits with a Design-Expert style ANOVA, and target-hitting optimisation.
//!
//! * [`design`]: full factorial (two-level and general), fractional factorial from generators with the
//!   defining relation and resolution, central composite (CCC/CCI/CCF, rotatable/orthogonal/given α,
//!   centre points as pyDOE3), Plackett–Burman 12 and 20 from the published generator rows, classical
//!   Box–Behnken for 3–7 factors, coded ↔ actual units.
//! * [`fit`]: models as term lists (linear, 2FI, quadratic, any products of factor powers), OLS by
//!   Householder QR (nalgebra), the ANOVA table with partial (Type III) and sequential (Type I) sums of
//!   squares, lack of fit against pure error, fit statistics, coded and actual equations, backward
//!   elimination that respects hierarchy, a Pareto of standardized effects, prediction with standard
//!   errors.
//! * [`dist`]: F and t distributions through the regularized incomplete beta function.
//! * [`optimise`]: factor settings within bounds that hit a target (one response) or maximise the
//!   Derringer–Suich desirability of several, by Nelder–Mead from several deterministic starts.
//!
//! Factors are named by letters as in Design-Expert and Minitab: A, B, …, H, J, … (`I` is skipped
//! because it denotes the identity in a defining relation). Everything works in coded units
//! (−1 … +1 for the low … high level of a factor); [`design::Factor`] converts to actual units.
//!
//! ```
//! use shovel_sim::doe::{design, fit};
//!
//! let d = design::central_composite(2, &design::CcdOptions::default())?;
//! let y: Vec<f64> = d.runs.iter().map(|x| 1.0 + 2.0 * x[0] - x[1] + 0.5 * x[0] * x[0]).collect();
//! let f = fit::fit(&d.runs, &y, &fit::Model::quadratic(2))?;
//! assert!((f.coefficients[1].estimate - 2.0).abs() < 1e-9); // the coefficient of A
//! # Ok::<(), shovel_sim::doe::DoeError>(())
//! ```

pub mod design;
pub mod dist;
pub mod fit;
pub mod optimise;

use thiserror::Error;

/// Everything that can go wrong building a design, fitting a model or optimising.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DoeError {
    /// An argument is outside what the function accepts; `field` names it.
    #[error("invalid {field}: {message}")]
    Invalid {
        /// The argument or field, e.g. `generators[1]` or `runs[3][0]`.
        field: String,
        /// What is wrong and what is expected.
        message: String,
    },
    /// A model term cannot be estimated from the design: its column is a linear combination of
    /// earlier columns (`aliases` names them; `1` is the intercept).
    #[error("term {term} is aliased with {} in this design: drop it or augment the design", aliases.join(" + "))]
    Aliased {
        /// The term that cannot be estimated.
        term: String,
        /// The earlier terms whose combination equals it.
        aliases: Vec<String>,
    },
}

/// Result type of the DOE module.
pub type Result<T> = std::result::Result<T, DoeError>;

pub(crate) fn invalid(field: impl Into<String>, message: impl Into<String>) -> DoeError {
    DoeError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

/// The letters naming factors: A–H, J–Z (`I` is skipped as in Design-Expert and Minitab).
const LETTERS: &[u8] = b"ABCDEFGHJKLMNOPQRSTUVWXYZ";

/// The largest number of factors that have a letter name.
pub const MAX_FACTORS: usize = 25;

/// The letter of factor `i` (0-based): `A`, `B`, …, `H`, `J`, … Factors past the 25th are `X26`, …
pub fn factor_letter(i: usize) -> String {
    match LETTERS.get(i) {
        Some(&c) => (c as char).to_string(),
        None => format!("X{}", i + 1),
    }
}

/// The factor index of a letter (case-insensitive), if it names one.
pub fn letter_index(c: char) -> Option<usize> {
    let c = c.to_ascii_uppercase();
    LETTERS.iter().position(|&l| l as char == c)
}

/// Checks that every run has `k` finite coordinates.
pub(crate) fn check_runs(runs: &[Vec<f64>], k: usize, what: &str) -> Result<()> {
    for (i, r) in runs.iter().enumerate() {
        if r.len() != k {
            return Err(invalid(
                format!("{what}[{i}]"),
                format!("has {} coordinates, expected {k}", r.len()),
            ));
        }
        if let Some(j) = r.iter().position(|v| !v.is_finite()) {
            return Err(invalid(format!("{what}[{i}][{j}]"), format!("{} is not finite", r[j])));
        }
    }
    Ok(())
}
