//! The shovel host tool as a library: CAN buses, logging, upload, ingest into HDF5, replay.
#![deny(missing_docs)]

pub mod frame;
