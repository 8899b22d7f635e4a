//! The shovel DEM engine (grows with the DEM issue).
