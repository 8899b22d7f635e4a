//! The shovel host tool as a library: CAN buses (SocketCAN, SLCAN, virtual), live logging, upload
//! from a unit's journal, ingest into HDF5 campaign files, replay, the study's soil calculations,
//! and the demo that runs the whole chain.
#![deny(missing_docs)]

pub mod bench;
pub mod bus;
pub mod calibrate;
pub mod calreport;
pub mod campaign;
pub mod candump;
pub mod compare;
pub mod conditions;
pub mod decode;
pub mod demo;
pub mod diagnose;
pub mod diagreport;
pub mod effects;
pub mod fieldcli;
pub mod frame;
pub mod fsutil;
pub mod ingest;
pub mod isobus;
pub mod logger;
pub mod overlay;
pub mod replay;
pub mod runsheet;
pub mod simcli;
pub mod simulate;
pub mod soil;
pub mod soilbincli;
pub mod stats;
pub mod store;
pub mod surrogate;
pub mod svg;
pub mod upload;
pub mod vtestcli;
