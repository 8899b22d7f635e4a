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
//! * bonded particles ([`bond`]): EDEM "Hertz-Mindlin with Bonding" (legacy, fixed formation time),
//!   per-material-pair [`BondParams`] (Sn, St in N/m³, σc, τc, bond disk radius as a scale of
//!   min(Ri, Rj) or absolute, contact radius, formation time); incremental normal/shear forces and
//!   twisting/bending moments carried with the rotating bond frame; breakage on
//!   σ = −Fn/A + |Mb|RB/I > σc or τ = |Ft|/A + |Mn|RB/J > τc; bond loads added to the Hertz–Mindlin/JKR
//!   contact; intact/broken counts per step ([`Simulation::bond_counts`],
//!   [`Simulation::bond_count_history`]); bond period and stability limit in the time-step check;
//! * constant external forces and torques per particle ([`Particles::external_forces_mut`]);
//! * infinite planes with prescribed translation and rotation, force and torque recorded;
//! * walls ([`Wall`]): inside boxes, finite cylinders (inside/outside, any axis) and triangle meshes
//!   from STL ([`stl`], ASCII and binary) with a grid broad phase and shared-edge/vertex contact
//!   de-duplication ([`mesh`]); prescribed translation and rotation, force, torque and optional
//!   per-facet forces recorded;
//! * gravity, velocity-Verlet integration, time step from the Rayleigh time (configurable fraction)
//!   with a warning above 40 % and an error above the limit (bond period checked too), NaN detection
//!   naming particle and step;
//! * periodic boundaries along any axis ([`Periodic`]): centres wrapped every step, pairs, JKR and
//!   bonds through the shortest image, wrapped neighbour cells, periodic fills;
//! * the soil bin ([`soilbin`]): a layered, compacted, bonded bed and a shovel on a speed/depth
//!   profile, with draft, vertical and lateral traces;
//! * cell-grid neighbour search reaching the JKR cut-off; contact history keyed by particle ids, so it
//!   survives [`Simulation::sort_spatially`];
//! * particle generation by random sequential insertion in boxes and vertical cylinders, layered
//!   with settling, escaped-particle removal ([`generate`]); TOML scenes ([`scene`]);
//! * outputs ([`output`]): VTK XML PolyData (.vtp, appended raw) of particles and mesh walls with a
//!   .pvd series, an HDF5 time series of geometry forces, kinetic energy and bond counts, and
//!   bit-for-bit checkpoint/restart (versioned binary with CRC-32).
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
//! Not yet implemented: EDEM Bonding V2's dynamic ("current time") formation and stiffness range,
//! bond damping.
#![deny(missing_docs)]

pub mod bond;
mod bond_lanes;
mod bond_order;
mod boundary;
pub mod calibrate;
pub mod contact;
pub mod doe;
pub mod earthmoving;
pub mod error;
pub mod fingerprint;
pub mod generate;
pub mod geometry;
mod isa;
mod lanes;
pub mod lattice_bed;
pub mod material;
pub mod mesh;
pub mod neighbour;
pub mod output;
mod pairs;
pub mod particles;
pub mod periodic;
pub mod scene;
pub mod sim;
pub mod soilbin;
pub mod stl;
pub mod team;
pub mod vec3;

pub use bond::{Bond, BondContactRadius, BondCounts, BondDiskRadius, BondParams, BreakMode, BrokenBond};
pub use contact::{ContactHistory, ContactOptions, HistoryUpdate, RollingModel, SlidingConvention};
pub use error::{Result, SimError};
pub use geometry::{BoxFace, CylinderSide, Plane, Shape, Wall};
pub use material::{Interaction, Material, MaterialId, MaterialTable, PairParams};
pub use mesh::Mesh;
pub use particles::{ParticleSpec, Particles};
pub use periodic::Periodic;
pub use sim::{hertz_contact_time, rayleigh_time, SimOptions, Simulation, TimeStep, TimeStepReport, MAX_PARTICLE_IDS};
pub use stl::StlError;
pub use vec3::{Rotation, Vec3};
