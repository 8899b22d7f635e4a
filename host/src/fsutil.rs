//! Small file helpers: never leave a half-written file over a good one.

use anyhow::Result;
use std::path::Path;

/// Writes `bytes` to `path` through a synced temporary file in the same directory and a rename
/// (the engine's [`shovel_sim::output::write_atomic`]); the error names the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(shovel_sim::output::write_atomic(path, bytes)?)
}
