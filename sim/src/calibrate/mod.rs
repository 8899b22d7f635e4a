//! Calibration (issue 4): the virtual tests built on the DEM engine (each a library function plus a
//! scene preset returning the measured response with its diagnostics), the study's calibration
//! chain, its run store and the continuous moisture model.

pub mod moisture;
pub mod repose;
pub mod store;
pub mod ucs;
pub mod workflow;
