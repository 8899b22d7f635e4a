//! The force loop and the per-particle updates give results identical bit for bit on 1, 2 and 3
//! threads (no races, no order-dependent sums), for each cohesion and rolling model.

use shovel_sim::lattice_bed::{BedCohesion, LatticeBed};
use shovel_sim::{RollingModel, Simulation};

fn state(sim: &Simulation) -> Vec<u64> {
    let p = sim.particles();
    let mut v = Vec::new();
    for i in 0..p.len() {
        for x in [
            p.positions()[i],
            p.velocities()[i],
            p.angular_velocities()[i],
            p.forces()[i],
            p.torques()[i],
        ] {
            v.extend([x.x.to_bits(), x.y.to_bits(), x.z.to_bits()]);
        }
    }
    v.push(sim.particle_contact_count() as u64);
    v
}

fn run(cohesion: BedCohesion, rolling: RollingModel, threads: usize) -> Vec<u64> {
    let mut bed = LatticeBed::anchor([8, 8, 24]);
    // Nearly touching spheres (0.1 mm gaps) so contacts form everywhere at once.
    bed.spacing = 0.0041;
    bed.jitter = 0.00004;
    bed.cohesion = cohesion;
    bed.threads = threads;
    let mut sim = bed.build().unwrap();
    let mut opts = *sim.options();
    opts.contact.rolling = rolling;
    let mut sim2 = Simulation::new(sim.materials().clone(), opts).unwrap();
    for pl in sim.planes() {
        sim2.add_plane(pl.clone()).unwrap();
    }
    let p = sim.particles();
    for i in 0..p.len() {
        sim2.add_particle(shovel_sim::ParticleSpec::new(p.positions()[i], p.radii()[i], 0))
            .unwrap();
    }
    sim = sim2;
    // Random velocities (±0.3 m/s) so contacts form, break and cross the thread ranges.
    let mut rng = shovel_sim::generate::Rng::new(7);
    for v in sim.particles_mut().velocities_mut() {
        *v = shovel_sim::Vec3::new(rng.uniform() - 0.5, rng.uniform() - 0.5, rng.uniform() - 0.5) * 0.6;
    }
    sim.sort_spatially();
    sim.run(800).unwrap();
    assert!(
        sim.particle_contact_count() > sim.particles().len() / 4,
        "the bed must be in contact"
    );
    state(&sim)
}

#[test]
fn identical_on_one_two_and_three_threads() {
    for (cohesion, rolling) in [
        (BedCohesion::Sjkr(1e5), RollingModel::ConstantTorque),
        (BedCohesion::Jkr(1.0), RollingModel::Epsd { viscous_damping: 0.3 }),
    ] {
        let one = run(cohesion, rolling, 1);
        for t in [2, 3] {
            assert!(
                one == run(cohesion, rolling, t),
                "{cohesion:?} {rolling:?}: {t} threads differ from 1"
            );
        }
    }
}
