//! Engine behaviour: time-step rules, NaN detection, input validation, contact history across
//! re-sorting, plane motion.

mod common;
use common::*;
use shovel_sim::*;

fn soil_table() -> (MaterialTable, MaterialId, MaterialId) {
    table(
        Material::new("soil", 1e7, 0.3, 2500.0),
        Material::new("steel", 7.9e10, 0.3, 7800.0),
        Interaction::new(0.5, 0.5, 0.1),
    )
}

#[test]
fn rayleigh_time_matches_reference_table() {
    // Reference §4.1 (ρ = 2500, ν = 0.3): 1.70e-4 s (G = 1e6), 5.37e-5 s (1e7), 1.70e-5 s (1e8) at R = 1 mm.
    for (g, want) in [(1e6, 1.70e-4), (1e7, 5.37e-5), (1e8, 1.70e-5)] {
        let t = rayleigh_time(1e-3, 2500.0, g, 0.3);
        assert!(rel(t, want) < 0.005, "{t} vs {want}");
    }
    let (t, p, _) = soil_table();
    let mut sim = Simulation::new(t, SimOptions::default()).unwrap();
    sim.add_particle(ParticleSpec::new(Vec3::ZERO, 1e-3, p)).unwrap();
    sim.add_particle(ParticleSpec::new(Vec3::new(0.01, 0.0, 0.0), 0.5e-3, p))
        .unwrap();
    // Default 20 % of the smallest particle's Rayleigh time.
    let dt = sim.time_step().unwrap();
    assert!(rel(dt, 0.2 * rayleigh_time(0.5e-3, 2500.0, 1e7, 0.3)) < 1e-12);
    assert!(sim.time_step_report().unwrap().warnings.is_empty());
}

#[test]
fn time_step_limits() {
    let (t, p, _) = soil_table();
    let tr = rayleigh_time(1e-3, 2500.0, 1e7, 0.3);
    let build = |ts: TimeStep, force: bool| {
        let mut sim = Simulation::new(
            t.clone(),
            SimOptions {
                time_step: ts,
                allow_large_time_step: force,
                expected_impact_speed: Some(1.0),
                ..SimOptions::default()
            },
        )
        .unwrap();
        sim.add_particle(ParticleSpec::new(Vec3::ZERO, 1e-3, p)).unwrap();
        sim
    };
    // Above the limit: an error naming the step and the Rayleigh time, unless forced.
    let mut sim = build(TimeStep::Fixed(1.5 * tr), false);
    let err = sim.step().unwrap_err();
    assert!(matches!(err, SimError::TimeStepTooLarge { .. }), "{err}");
    assert!(err.to_string().contains("150 %"), "{err}");
    let mut sim = build(TimeStep::Fixed(1.5 * tr), true);
    assert!(!sim.time_step_report().unwrap().warnings.is_empty());
    sim.step().unwrap();
    // Outside EDEM's normal 10–40 % range: a warning only.
    let mut sim = build(TimeStep::RayleighFraction(0.5), false);
    let rep = sim.time_step_report().unwrap();
    assert!(rep.warnings.iter().any(|w| w.contains("50 %")), "{:?}", rep.warnings);
    // Non-positive steps are invalid input.
    let mut sim = build(TimeStep::Fixed(-1.0), false);
    assert!(matches!(sim.step(), Err(SimError::InvalidParameter { .. })));
}

#[test]
fn nan_stops_with_particle_and_step() {
    let (t, p, _) = soil_table();
    let mut sim = Simulation::new(t, SimOptions::default()).unwrap();
    for k in 0..3 {
        sim.add_particle(ParticleSpec::new(Vec3::new(0.01 * k as f64, 0.0, 0.0), 1e-3, p))
            .unwrap();
    }
    sim.run(5).unwrap();
    sim.particles_mut().velocities_mut()[1] = Vec3::new(f64::NAN, 0.0, 0.0);
    let err = sim.step().unwrap_err();
    assert_eq!(
        err,
        SimError::NonFinite {
            step: 6,
            particle_id: 1,
            index: 1,
            quantity: "position"
        }
    );
    assert!(err.to_string().contains("particle id 1"), "{err}");
}

/// A velocity that overflows mid-run is named as a velocity at the step it overflowed, whether the
/// steps run one call each or in one `run`.
#[test]
fn an_overflow_mid_run_is_named_alike_by_run_and_by_single_steps() {
    let overflow = |stepwise: bool| {
        let (t, p, _) = soil_table();
        let mut sim = Simulation::new(t, SimOptions::default()).unwrap();
        for k in 0..3 {
            sim.add_particle(ParticleSpec::new(Vec3::new(0.01 * k as f64, 0.0, 0.0), 1e-3, p))
                .unwrap();
        }
        sim.particles_mut().external_forces_mut()[2] = Vec3::new(1e305, 0.0, 0.0);
        if stepwise {
            (0..10_000).find_map(|_| sim.step().err())
        } else {
            sim.run(10_000).err()
        }
    };
    let (one, all) = (overflow(true), overflow(false));
    assert!(
        matches!(one, Some(SimError::NonFinite { particle_id: 2, quantity: "velocity", step, .. }) if step > 2),
        "{one:?}"
    );
    assert_eq!(one, all);
}

#[test]
fn invalid_particles_and_missing_interactions() {
    let (t, p, _) = soil_table();
    let mut sim = Simulation::new(t, SimOptions::default()).unwrap();
    let err = sim.add_particle(ParticleSpec::new(Vec3::ZERO, -1e-3, p)).unwrap_err();
    assert!(err.to_string().contains("particle 0.radius"), "{err}");
    let err = sim
        .add_particle(ParticleSpec::new(Vec3::new(f64::NAN, 0.0, 0.0), 1e-3, p))
        .unwrap_err();
    assert!(err.to_string().contains("particle 0.position"), "{err}");
    let err = sim.add_particle(ParticleSpec::new(Vec3::ZERO, 1e-3, 9)).unwrap_err();
    assert!(matches!(err, SimError::UnknownMaterial { .. }));
    assert!(Plane::new(Vec3::ZERO, Vec3::ZERO, 0).is_err());

    // A wall material without an interaction with the particles' material.
    let mut t = MaterialTable::new();
    let s = t.add(Material::new("soil", 1e7, 0.3, 2500.0)).unwrap();
    let st = t.add(Material::new("steel", 7.9e10, 0.3, 7800.0)).unwrap();
    t.set_interaction(s, s, Interaction::new(0.5, 0.5, 0.1)).unwrap();
    let mut sim = Simulation::new(t, SimOptions::default()).unwrap();
    sim.add_particle(ParticleSpec::new(Vec3::ZERO, 1e-3, s)).unwrap();
    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), st).unwrap())
        .unwrap();
    let err = sim.step().unwrap_err();
    assert!(err.to_string().contains("\"soil\" and \"steel\""), "{err}");
}

/// Two spheres in sticking frictional contact with a loaded tangential spring: re-sorting the
/// arrays (which changes every storage index) mid-contact changes nothing, bit for bit.
#[test]
fn contact_history_survives_resorting() {
    let run = |sort: bool| {
        // JKR cohesion keeps the pair together while the spring loads.
        let (t, p, _) = table(
            Material::new("soil", 1e7, 0.3, 2500.0),
            Material::new("steel", 7.9e10, 0.3, 7800.0),
            Interaction::new(0.5, 0.5, 0.1).with_surface_energy(5.0),
        );
        let mut sim = Simulation::new(
            t,
            SimOptions {
                gravity: Vec3::ZERO,
                ..SimOptions::default()
            },
        )
        .unwrap();
        let r = 1e-3;
        // id 0 far away at +x: the cell sort moves it behind the pair (ids 1, 2), so every storage
        // index changes while the contact persists.
        sim.add_particle(ParticleSpec::new(Vec3::new(0.02, 0.0, 0.0), r, p))
            .unwrap();
        sim.add_particle(
            ParticleSpec::new(Vec3::new(r - 5e-6, 0.0, 0.0), r, p).with_velocity(Vec3::new(0.0, 0.01, 0.0)),
        )
        .unwrap();
        sim.add_particle(
            ParticleSpec::new(Vec3::new(-r + 5e-6, 0.0, 0.0), r, p).with_velocity(Vec3::new(0.0, -0.01, 0.0)),
        )
        .unwrap();
        sim.run(20).unwrap();
        if sort {
            sim.sort_spatially();
            assert_eq!(sim.particles().ids(), &[1, 2, 0]);
        }
        sim.run(20).unwrap();
        assert_eq!(sim.particle_contact_count(), 1);
        let q = sim.particles();
        let i0 = q.index_of(1).unwrap();
        (q.velocities()[i0], q.angular_velocities()[i0], q.forces()[i0])
    };
    let a = run(false);
    let b = run(true);
    assert_eq!(a, b);
    assert!(a.2.y.abs() > 0.0, "the tangential spring must be loaded");
}

/// A plane moving at constant speed pushes a resting sphere; its force record is the reaction.
#[test]
fn moving_plane_pushes_and_records_force() {
    let (t, p, w) = soil_table();
    let mut sim = Simulation::new(
        t,
        SimOptions {
            gravity: Vec3::ZERO,
            ..SimOptions::default()
        },
    )
    .unwrap();
    sim.add_particle(ParticleSpec::new(Vec3::new(1.0005e-3, 0.0, 0.0), 1e-3, p))
        .unwrap();
    sim.add_plane(
        Plane::new(Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0), w)
            .unwrap()
            .with_velocity(Vec3::new(0.05, 0.0, 0.0)),
    )
    .unwrap();
    let mut seen = false;
    for _ in 0..20_000 {
        sim.step().unwrap();
        let f = sim.planes()[0].force();
        let fp = sim.particles().forces()[0];
        assert!((f + fp).norm() <= 1e-12 * fp.norm().max(1e-30));
        seen |= f.x < 0.0;
    }
    assert!(seen);
    // After the push the sphere leaves at least at the plane's speed (elastic-ish bounce from a moving wall).
    assert!(sim.particles().velocities()[0].x >= 0.05);
    assert!(rel(sim.planes()[0].point().x, 0.05 * sim.time()) < 1e-9);
}
