//! The shovel DEM engine (issue 3), first part.
//!
//! Implemented:
//! * spheres (polydisperse) in struct-of-arrays storage ([`Particles`]), with stable ids, free or
//!   kinematic (prescribed constant velocity);
//! * EDEM-style materials (G, ν, ρ) and per-pair interactions (restitution, μs, μr, JKR γ) with
//!   validation errors naming the field ([`MaterialTable`]);
//! * Hertz–Mindlin (no slip) exactly as EDEM/LIGGGHTS ([`contact`]): √(5/6)·β restitution damping,
//!   no clipping by default, tangential history per contact rotated into the current tangent plane,
//!   Coulomb limit with the LIGGGHTS sliding branch by default (DEM-Engine's as an option);
//! * EDEM JKR (V1) cohesion with the EDEM cut-off gap, contact radius by a globally convergent Newton
//!   solve, friction limit on the repulsive part F + 3πγR*;
//! * EDEM type A rolling friction (per-body constant torque −μr Fn R ω̂) with the no-reversal guard;
//! * infinite planes with prescribed translation and rotation, force and torque recorded;
//! * gravity, velocity-Verlet integration, time step from the Rayleigh time (configurable fraction)
//!   with a warning above 40 % and an error above the limit, NaN detection naming particle and step;
//! * cell-grid neighbour search reaching the JKR cut-off; contact history keyed by particle ids, so it
//!   survives [`Simulation::sort_spatially`].
//!
//! Not yet implemented: EPSD rolling friction, bonds, finite boxes, cylinders, STL meshes,
//! particle generation, scene TOML, VTK/HDF5 output, checkpoints, skin (Verlet) lists, rayon
//! parallelism, the LIGGGHTS benchmark.
#![deny(missing_docs)]

pub mod contact;
pub mod error;
pub mod geometry;
pub mod material;
pub mod neighbour;
pub mod particles;
pub mod sim;
pub mod vec3;

pub use contact::{ContactHistory, ContactOptions, HistoryUpdate, SlidingConvention};
pub use error::{Result, SimError};
pub use geometry::Plane;
pub use material::{Interaction, Material, MaterialId, MaterialTable, PairParams};
pub use particles::{ParticleSpec, Particles};
pub use sim::{hertz_contact_time, rayleigh_time, SimOptions, Simulation, TimeStep, TimeStepReport};
pub use vec3::Vec3;
