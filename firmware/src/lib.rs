//! The shovel DAQ unit's firmware core: no_std, no alloc, generic over embedded-hal 1.0 and
//! embedded-storage so that the same node runs on the board and, with simulated peripherals, on a
//! host (see the `shovel-hil` crate).
//!
//! Data flows bridge → [`adc`] → [`calib`] → [`filter`] → [`protocol`] frames and [`journal`]
//! records; [`upload`] streams stored runs; [`node`] is the state machine that ties them together.
#![no_std]
#![deny(missing_docs)]

pub mod adc;
pub mod calib;
pub mod crc;
pub mod filter;
pub mod journal;
pub mod node;
pub mod protocol;
pub mod upload;

/// Firmware version, major<<16 | minor<<8 | patch, as sent in the run metadata.
pub const FW_VERSION: u32 = 0x00_01_00;
