//! The force loop and the per-particle updates give results identical bit for bit on 1, 2 and 3
//! threads (no races, no order-dependent sums), for each cohesion and rolling model, with bonds
//! and periodic re-sorting; a re-sort changes a run only by round-off.

use shovel_sim::generate::{fill, Fill, RadiusDistribution, Region};
use shovel_sim::lattice_bed::{BedCohesion, LatticeBed};
use shovel_sim::{
    BondContactRadius, BondParams, CylinderSide, Interaction, Material, MaterialTable, Plane, RollingModel, SimOptions,
    Simulation, Vec3, Wall,
};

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
    // The reactions on the planes too (summed over their contacts in particle order).
    for pl in sim.planes() {
        for x in [pl.force(), pl.torque()] {
            v.extend([x.x.to_bits(), x.y.to_bits(), x.z.to_bits()]);
        }
    }
    v
}

/// The test bed: a lattice of nearly touching spheres in its box, moving at random.
fn bed_sim(cohesion: BedCohesion, rolling: RollingModel, bonds: bool, threads: usize) -> Simulation {
    let mut bed = LatticeBed::anchor([8, 8, 24]);
    // Nearly touching spheres (0.1 mm gaps) so contacts form everywhere at once.
    bed.spacing = 0.0041;
    bed.jitter = 0.00004;
    bed.cohesion = cohesion;
    bed.threads = threads;
    let mut sim = bed
        .build_with(|materials, opts| {
            opts.contact.rolling = rolling;
            // Re-sorted three times in the run: the ranges change while contacts and bonds hold.
            opts.sort_every = 250;
            if bonds {
                // Bonds between the touching neighbours at the start (more than the 1 024 above
                // which they are advanced in parallel), weak enough that some break.
                let b = BondParams::new(1e9, 1e9, 3e4, 3e4).with_contact_radius(BondContactRadius::Scale(1.1));
                materials.set_bond(0, 0, b)?;
            }
            Ok(())
        })
        .unwrap();
    // Random velocities (±0.3 m/s) so contacts form, break and cross the thread ranges.
    let mut rng = shovel_sim::generate::Rng::new(7);
    for v in sim.particles_mut().velocities_mut() {
        *v = shovel_sim::Vec3::new(rng.uniform() - 0.5, rng.uniform() - 0.5, rng.uniform() - 0.5) * 0.6;
    }
    sim.sort_spatially();
    sim
}

fn run(cohesion: BedCohesion, rolling: RollingModel, bonds: bool, threads: usize) -> Vec<u64> {
    let mut sim = bed_sim(cohesion, rolling, bonds, threads);
    sim.run(800).unwrap();
    // Bonds hold the grains at their gaps; without them the grains collide.
    assert!(
        bonds || sim.particle_contact_count() > sim.particles().len() / 4,
        "the bed must be in contact"
    );
    if bonds {
        println!(
            "{threads} threads: {} bonds intact, {} broken",
            sim.bonds_intact(),
            sim.bonds_broken()
        );
        assert!(sim.bonds_intact() > 1024, "{} bonds", sim.bonds_intact());
        assert!(sim.bonds_broken() > 0, "no bond broke");
    }
    state(&sim)
}

#[test]
fn identical_on_one_two_and_three_threads() {
    for (cohesion, rolling, bonds) in [
        (BedCohesion::Sjkr(1e5), RollingModel::ConstantTorque, false),
        (
            BedCohesion::Jkr(1.0),
            RollingModel::Epsd { viscous_damping: 0.3 },
            false,
        ),
        (BedCohesion::Jkr(1.0), RollingModel::ConstantTorque, true),
    ] {
        let one = run(cohesion, rolling, bonds, 1);
        for t in [2, 3] {
            assert!(
                one == run(cohesion, rolling, bonds, t),
                "{cohesion:?} {rolling:?} bonds {bonds}: {t} threads differ from 1"
            );
        }
    }
}

#[test]
fn one_run_call_gives_the_bits_of_as_many_steps() {
    // `run` ends each step in one pass with the next one's start and gathers the geometry's
    // reactions in the next loop: neither may change a bit, on one thread or a team, across
    // the re-sorts (every 250 steps) and the end of a call.
    for threads in [1, 2] {
        let cohesion = BedCohesion::Sjkr(1e5);
        let rolling = RollingModel::ConstantTorque;
        let mut whole = bed_sim(cohesion, rolling, false, threads);
        whole.run(800).unwrap();
        let mut stepped = bed_sim(cohesion, rolling, false, threads);
        for _ in 0..800 {
            stepped.step().unwrap();
        }
        let mut split = bed_sim(cohesion, rolling, false, threads);
        for n in [1, 249, 300, 250] {
            split.run(n).unwrap();
        }
        assert!(
            whole.particle_contact_count() > whole.particles().len() / 4,
            "the bed must be in contact"
        );
        assert!(
            state(&whole) == state(&stepped),
            "{threads} threads: run(800) differs from 800 steps"
        );
        assert!(
            state(&whole) == state(&split),
            "{threads} threads: run(800) differs from 1 + 249 + 300 + 250"
        );
    }
}

/// Each particle's (id, position, force, torque), by id.
fn by_id(sim: &Simulation) -> Vec<(u32, Vec3, Vec3, Vec3)> {
    let p = sim.particles();
    let mut v: Vec<_> = (0..p.len())
        .map(|k| (p.ids()[k], p.positions()[k], p.forces()[k], p.torques()[k]))
        .collect();
    v.sort_by_key(|x| x.0);
    v
}

#[test]
fn a_re_sort_changes_a_run_only_by_round_off() {
    // Bonded JKR grains in a cylinder on a plane: every kind of history a sort must carry over.
    let mut t = MaterialTable::new();
    let s = t.add(Material::new("soil", 1e7, 0.3, 2500.0)).unwrap();
    let st = t.add(Material::new("steel", 7.9e10, 0.3, 7800.0)).unwrap();
    t.set_interaction(s, s, Interaction::new(0.5, 0.5, 0.1).with_surface_energy(0.5))
        .unwrap();
    t.set_interaction(s, st, Interaction::new(0.5, 0.5, 0.1)).unwrap();
    t.set_bond(s, s, BondParams::new(1e9, 1e9, 1e12, 1e12).with_formation_time(0.02))
        .unwrap();
    let opts = SimOptions {
        threads: 1,
        ..SimOptions::default()
    };
    let mut sim = Simulation::new(t, opts).unwrap();
    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), st).unwrap())
        .unwrap();
    let mould = Wall::cylinder(
        Vec3::ZERO,
        Vec3::new(0.0, 0.0, 1.0),
        0.01,
        0.03,
        CylinderSide::Inside,
        st,
    )
    .unwrap();
    sim.add_wall(mould).unwrap();
    let region = Region::Cylinder {
        center_x: 0.0,
        center_y: 0.0,
        radius: 0.01,
        z_min: 0.0,
        z_max: 0.02,
    };
    fill(
        &mut sim,
        &Fill::new(region, RadiusDistribution::Constant(1e-3), s, 0.3, 7),
    )
    .unwrap();
    while sim.time() < 0.03 {
        sim.step().unwrap();
    }
    assert!(sim.bonds_intact() > 100, "{} bonds", sim.bonds_intact());
    let mut a = sim.clone();
    let mut b = sim;
    b.sort_spatially();
    assert_ne!(a.particles().ids(), b.particles().ids(), "the sort reordered nothing");
    a.run(100).unwrap();
    b.run(100).unwrap();
    let fmax = by_id(&a).iter().map(|x| x.2.norm()).fold(0.0, f64::max);
    for (x, y) in by_id(&a).iter().zip(&by_id(&b)) {
        assert_eq!(x.0, y.0);
        assert!(
            (x.1 - y.1).norm() < 1e-15,
            "particle {}: moved {:e} m apart",
            x.0,
            (x.1 - y.1).norm()
        );
        assert!(
            (x.2 - y.2).norm() < 1e-9 * fmax,
            "particle {}: force {:?} vs {:?}",
            x.0,
            x.2,
            y.2
        );
        assert!((x.3 - y.3).norm() < 1e-9 * fmax * 1e-3, "particle {}: torque", x.0);
    }
    assert_eq!(a.bonds_intact(), b.bonds_intact());
}
