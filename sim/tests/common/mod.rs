//! Helpers shared by the integration tests.
#![allow(dead_code)]

use shovel_sim::*;

/// A table with a particle material and a wall material, one interaction for every pair.
pub fn table(particle: Material, wall: Material, it: Interaction) -> (MaterialTable, MaterialId, MaterialId) {
    let mut t = MaterialTable::new();
    let p = t.add(particle).unwrap();
    let w = t.add(wall).unwrap();
    for (a, b) in [(p, p), (p, w), (w, w)] {
        t.set_interaction(a, b, it).unwrap();
    }
    (t, p, w)
}

/// Effective Young's modulus of two materials.
pub fn e_eff(a: &Material, b: &Material) -> f64 {
    let (na, nb) = (a.poisson_ratio, b.poisson_ratio);
    1.0 / ((1.0 - na * na) / a.young_modulus() + (1.0 - nb * nb) / b.young_modulus())
}

pub fn no_gravity() -> SimOptions {
    SimOptions {
        gravity: Vec3::ZERO,
        ..SimOptions::default()
    }
}

/// What one impact produced.
#[derive(Debug, Clone, Copy)]
pub struct Impact {
    pub max_overlap: f64,
    pub max_force: f64,
    pub contact_time: f64,
    pub velocity: Vec3,
    pub angular_velocity: Vec3,
}

/// Sphere of radius `r` hitting the plane z = 0 with velocity `v`, starting a hair above it.
/// Runs until the contact has ended; contact time from the interpolated zero crossings of the overlap.
pub fn sphere_plane_impact(
    t: MaterialTable,
    p: MaterialId,
    w: MaterialId,
    r: f64,
    v: Vec3,
    dt: f64,
    opts: SimOptions,
) -> Impact {
    let mut sim = Simulation::new(
        t,
        SimOptions {
            time_step: TimeStep::Fixed(dt),
            ..opts
        },
    )
    .unwrap();
    let gap = 0.5 * (-v.z) * dt; // touches during the first step
    sim.add_particle(ParticleSpec::new(Vec3::new(0.0, 0.0, r + gap), r, p).with_velocity(v))
        .unwrap();
    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), w).unwrap())
        .unwrap();
    let overlap = |s: &Simulation| r - s.particles().positions()[0].z;
    run_impact(&mut sim, overlap, |s| s.planes()[0].force().norm())
}

/// Two spheres of radius `r` approaching along x with relative speed `vrel`.
pub fn sphere_sphere_impact(t: MaterialTable, p: MaterialId, r: f64, vrel: f64, dt: f64) -> Impact {
    let mut sim = Simulation::new(
        t,
        SimOptions {
            time_step: TimeStep::Fixed(dt),
            ..no_gravity()
        },
    )
    .unwrap();
    let gap = 0.25 * vrel * dt;
    sim.add_particle(
        ParticleSpec::new(Vec3::new(-r - gap, 0.0, 0.0), r, p).with_velocity(Vec3::new(0.5 * vrel, 0.0, 0.0)),
    )
    .unwrap();
    sim.add_particle(
        ParticleSpec::new(Vec3::new(r + gap, 0.0, 0.0), r, p).with_velocity(Vec3::new(-0.5 * vrel, 0.0, 0.0)),
    )
    .unwrap();
    let overlap = move |s: &Simulation| {
        let x = s.particles().positions();
        2.0 * r - (x[1] - x[0]).norm()
    };
    run_impact(&mut sim, overlap, |s| s.particles().forces()[0].norm())
}

fn run_impact(
    sim: &mut Simulation,
    overlap: impl Fn(&Simulation) -> f64,
    force: impl Fn(&Simulation) -> f64,
) -> Impact {
    let dt = sim.time_step().unwrap();
    let (mut max_overlap, mut max_force) = (0.0f64, 0.0f64);
    let (mut t_start, mut t_end) = (None, None);
    let mut prev = overlap(sim);
    for _ in 0..10_000_000u64 {
        sim.step().unwrap();
        let d = overlap(sim);
        max_overlap = max_overlap.max(d);
        max_force = max_force.max(force(sim));
        let t = sim.time();
        if prev <= 0.0 && d > 0.0 && t_start.is_none() {
            t_start = Some(t - dt * d / (d - prev));
        }
        if prev > 0.0 && d <= 0.0 && t_start.is_some() {
            t_end = Some(t - dt * d / (d - prev));
            break;
        }
        prev = d;
    }
    let p = sim.particles();
    Impact {
        max_overlap,
        max_force,
        contact_time: t_end.expect("contact ended") - t_start.expect("contact started"),
        velocity: p.velocities()[0],
        angular_velocity: p.angular_velocities()[0],
    }
}

/// Relative error.
pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// The reduced soil bin of the soil-bin tests: a few hundred 8 mm spheres in a periodic slice,
/// one layer, seconds in a debug build.
pub fn tiny_bin() -> shovel_sim::soilbin::SoilBin {
    let mut b = shovel_sim::soilbin::SoilBin::coarse();
    b.particle_radius = 0.008;
    b.length = 0.30;
    b.width = 0.06;
    b.depth = 0.12;
    b.layers = 1;
    b.layer_settle_time = 0.15;
    b.bond_time = 0.8;
    b.bond.as_mut().unwrap().disk_radius = 4e-3;
    b.tool.length = 0.06;
    b.working_depth = 0.05;
    b.travel_time = 0.9;
    b.threads = 1;
    b
}
