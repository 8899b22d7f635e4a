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
//! * rolling friction: EDEM type A (per-body constant torque −μr Fn R ω̂) with the no-reversal guard
//!   (default), or the elastic-plastic spring-dashpot EPSD of LIGGGHTS ([`RollingModel`]);
//! * infinite planes with prescribed translation and rotation, force and torque recorded;
//! * gravity, velocity-Verlet integration, time step from the Rayleigh time (configurable fraction)
//!   with a warning above 40 % and an error above the limit, NaN detection naming particle and step;
//! * cell-grid neighbour search reaching the JKR cut-off; contact history keyed by particle ids, so it
//!   survives [`Simulation::sort_spatially`].
//!
//! Conventions: SI units throughout; velocity-Verlet (kick–drift–kick) integration, not EDEM's
//! first-order symplectic Euler; the Coulomb sliding branch follows LIGGGHTS (spring capped at μ|Fn|,
//! no tangential dashpot while sliding), see [`SlidingConvention`].
//!
//! ```
//! use shovel_sim::*;
//!
//! let mut mats = MaterialTable::new();
//! let soil = mats.add(Material::new("soil", 1e7, 0.3, 2500.0))?;
//! let steel = mats.add(Material::new("steel", 7.9e10, 0.3, 7800.0))?;
//! mats.set_interaction(soil, soil, Interaction::new(0.5, 0.6, 0.15).with_surface_energy(1.0))?;
//! mats.set_interaction(soil, steel, Interaction::new(0.5, 0.5, 0.05))?;
//! let mut sim = Simulation::new(mats, SimOptions::default())?;
//! sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), steel)?)?;
//! sim.add_particle(ParticleSpec::new(Vec3::new(0.0, 0.0, 2e-3), 1e-3, soil))?;
//! sim.run(100)?; // dt = 20 % of the Rayleigh time by default
//! assert!(sim.particles().positions()[0].z < 2e-3);
//! # Ok::<(), SimError>(())
//! ```
//!
//! Not yet implemented: bonds, finite boxes, cylinders, STL meshes,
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

pub use contact::{ContactHistory, ContactOptions, HistoryUpdate, RollingModel, SlidingConvention};
pub use error::{Result, SimError};
pub use geometry::Plane;
pub use material::{Interaction, Material, MaterialId, MaterialTable, PairParams};
pub use particles::{ParticleSpec, Particles};
pub use sim::{hertz_contact_time, rayleigh_time, SimOptions, Simulation, TimeStep, TimeStepReport};
pub use vec3::Vec3;
