//! The rig: the shovel firmware node on the host, fed by a simulated shank (strain-gauge bridges,
//! temperature sensor, shunt switch) through a simulated ADS131M04, with a heap-backed NOR flash.
//! The host tool's `shovel daq simulate` runs it on a bus; tests drive it directly.

pub mod flash;
pub mod rig;
pub mod sim_ads131;
