//! A polydisperse frictional bed settled under gravity in a box of planes comes to rest with a
//! mean (interior) coordination number in the 4–6 range expected for frictional sphere packings.

mod common;
use common::*;
use shovel_sim::*;

#[test]
fn settled_bed_coordination_number() {
    let soil = Material::new("soil", 1e7, 0.3, 2500.0);
    let steel = Material::new("steel", 7.9e10, 0.3, 7800.0);
    let (t, p, w) = table(soil, steel, Interaction::new(0.1, 0.3, 0.0));
    let opts = SimOptions {
        time_step: TimeStep::RayleighFraction(0.3),
        ..SimOptions::default()
    };
    let mut sim = Simulation::new(t, opts).unwrap();
    let l = 0.0096;
    let walls = [
        (Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0)),
        (Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0)),
        (Vec3::new(l, 0.0, 0.0), Vec3::new(-1.0, 0.0, 0.0)),
        (Vec3::ZERO, Vec3::new(0.0, 1.0, 0.0)),
        (Vec3::new(0.0, l, 0.0), Vec3::new(0.0, -1.0, 0.0)),
    ];
    for (pt, n) in walls {
        sim.add_plane(Plane::new(pt, n, w).unwrap()).unwrap();
    }
    // Loose lattice (spacing 2.4 mm) with ±10 % radii and small random velocities.
    let mut s = 99u64;
    let mut rnd = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let n_side = 4;
    for k in 0..10 {
        for j in 0..n_side {
            for i in 0..n_side {
                let c = Vec3::new(
                    1.2e-3 + 2.4e-3 * i as f64,
                    1.2e-3 + 2.4e-3 * j as f64,
                    1.2e-3 + 2.4e-3 * k as f64,
                );
                let r = 1e-3 * (1.0 + 0.2 * rnd());
                sim.add_particle(ParticleSpec::new(c, r, p).with_velocity(Vec3::new(rnd(), rnd(), rnd()) * 0.05))
                    .unwrap();
            }
        }
    }
    let n = sim.particles().len();
    // Settle until the kinetic energy per particle is negligible against m g R.
    let m = 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * 1e-9;
    let mut settled = false;
    let wall = std::time::Instant::now();
    for block in 0..400 {
        sim.run(250).unwrap();
        if block % 8 == 0 {
            sim.sort_spatially();
        }
        if sim.kinetic_energy() / (n as f64) < 1e-5 * m * 9.81 * 1e-3 {
            settled = true;
            break;
        }
    }
    let time = sim.time();
    let rate = n as f64 * sim.step_count() as f64 / wall.elapsed().as_secs_f64();
    eprintln!("settling throughput (test profile, one thread): {rate:.3e} particle-steps/s");
    assert!(settled, "bed did not settle in {time} s, KE {}", sim.kinetic_energy());
    // Coordination from geometry: interior particles (not touching a wall, below the top 3 mm).
    let q = sim.particles();
    let (x, r) = (q.positions(), q.radii());
    let top = x.iter().map(|p| p.z).fold(0.0, f64::max);
    let mut z = vec![0usize; n];
    for i in 0..n {
        for j in i + 1..n {
            if (x[j] - x[i]).norm() < r[i] + r[j] {
                z[i] += 1;
                z[j] += 1;
            }
        }
    }
    let interior: Vec<usize> = (0..n)
        .filter(|&i| {
            let p = x[i];
            let m = r[i] * 1.05;
            p.x > m && p.y > m && p.z > m && l - p.x > m && l - p.y > m && p.z < top - 3e-3
        })
        .collect();
    let zmean = interior.iter().map(|&i| z[i] as f64).sum::<f64>() / interior.len() as f64;
    eprintln!(
        "settled bed: {n} particles, settled at t = {time:.3} s, interior {} with mean Z = {zmean:.2}",
        interior.len()
    );
    assert!(interior.len() > 15);
    assert!((4.0..=6.0).contains(&zmean), "{zmean}");
}
