//! The Verlet (skin) neighbour list: a list rebuilt only after half-skin moves must give exactly
//! the trajectories of one rebuilt every step (same interacting pairs, same summation order), with
//! JKR gaps, re-sorting and checkpoint-free restarts of the list in between.

mod common;
use common::*;
use shovel_sim::*;

/// A loose random cloud of sticky particles falling onto a plane, with random initial velocities.
fn cloud(skin: Option<f64>) -> Simulation {
    let (t, p, w) = table(
        Material::new("soil", 1e6, 0.3, 2500.0),
        Material::new("steel", 7.9e10, 0.3, 7800.0),
        Interaction::new(0.4, 0.5, 0.05).with_surface_energy(0.5),
    );
    let opts = SimOptions {
        neighbour_skin: skin,
        ..SimOptions::default()
    };
    let mut sim = Simulation::new(t, opts).unwrap();
    let mut s = 99u64;
    let mut rnd = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for ix in 0..8 {
        for iy in 0..8 {
            for iz in 0..6 {
                let c = Vec3::new(ix as f64, iy as f64, iz as f64) * 2.2e-3 + Vec3::new(0.0, 0.0, 1.2e-3);
                let jitter = Vec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5) * 2e-4;
                let v = Vec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5) * 0.4;
                let r = 0.8e-3 + 0.2e-3 * rnd();
                sim.add_particle(ParticleSpec::new(c + jitter, r, p).with_velocity(v))
                    .unwrap();
            }
        }
    }
    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), w).unwrap())
        .unwrap();
    sim
}

/// Positions, velocities and sorted contacts.
type State = (Vec<Vec3>, Vec<Vec3>, Vec<(u32, u32, ContactHistory)>);

fn state(sim: &Simulation) -> State {
    let mut c: Vec<_> = sim.particle_contacts().collect();
    c.sort_by_key(|x| (x.0, x.1));
    let p = sim.particles();
    (p.positions().to_vec(), p.velocities().to_vec(), c)
}

#[test]
fn skin_list_matches_rebuild_every_step_bit_for_bit() {
    let mut every = cloud(Some(0.0));
    let mut lazy = cloud(None);
    let mut wide = cloud(Some(1e-3));
    let mut contacts_seen = 0;
    for k in 0..40 {
        for sim in [&mut every, &mut lazy, &mut wide] {
            sim.run(50).unwrap();
            if k % 7 == 3 {
                sim.sort_spatially();
            }
        }
        let want = state(&every);
        contacts_seen = contacts_seen.max(want.2.len());
        assert_eq!(state(&lazy), want, "default skin, block {k}");
        assert_eq!(state(&wide), want, "1 mm skin, block {k}");
    }
    // The comparison means something: the cloud has landed and packed.
    assert!(contacts_seen > 100, "{contacts_seen}");
}

#[test]
fn negative_or_non_finite_skin_is_rejected() {
    for bad in [-1e-3, f64::NAN, f64::INFINITY] {
        let (t, _, _) = table(
            Material::new("soil", 1e6, 0.3, 2500.0),
            Material::new("steel", 7.9e10, 0.3, 7800.0),
            Interaction::new(0.4, 0.5, 0.05),
        );
        let opts = SimOptions {
            neighbour_skin: Some(bad),
            ..SimOptions::default()
        };
        assert!(Simulation::new(t, opts).is_err(), "{bad}");
    }
}
