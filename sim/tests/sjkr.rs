//! LIGGGHTS `sjkr` cohesion (reference §2.3): −k·A on overlapping spheres, A the intersection
//! disc, and π(R² − r²) against a wall.

mod common;
use common::*;
use shovel_sim::*;
use std::f64::consts::PI;

const R: f64 = 1e-3;
const K: f64 = 1e5;

fn soil() -> Material {
    Material::new("soil", 1e7, 0.3, 2500.0)
}

/// Force on particle 0 of the fixed scene `build` adds to a simulation of `wall` and soil with
/// cohesion `k`, without gravity, as first evaluated (no motion: no damping).
fn force_on_first(wall: &Material, k: f64, build: impl FnOnce(&mut Simulation, MaterialId, MaterialId)) -> Vec3 {
    let (t, p, w) = table(
        soil(),
        wall.clone(),
        Interaction::new(0.5, 0.5, 0.0).with_cohesion_energy_density(k),
    );
    let opts = SimOptions {
        time_step: TimeStep::Fixed(1e-6),
        ..no_gravity()
    };
    let mut sim = Simulation::new(t, opts).unwrap();
    build(&mut sim, p, w);
    sim.prepare().unwrap();
    sim.particles().forces()[0]
}

/// Hertz's elastic force (4/3)E*√R* δ^{3/2}.
fn hertz(es: f64, r_eff: f64, delta: f64) -> f64 {
    4.0 / 3.0 * es * r_eff.sqrt() * delta.powf(1.5)
}

/// Two fixed spheres at rest, overlapping δ: the normal force is Hertz's minus k times the disc
/// the spheres share (radius² = R² − (r/2)² for equal spheres at centre distance r); with
/// k = 0 it is Hertz's alone, so the difference is the cohesion exactly.
#[test]
fn sphere_pair_attraction_is_k_times_the_disc() {
    let m = soil();
    let es = e_eff(&m, &m);
    for delta in [1e-6, 1e-5, 4e-5] {
        let mut normal = [0.0; 2];
        for (slot, k) in [0.0, K].into_iter().enumerate() {
            let f = force_on_first(&m, k, |sim, p, _| {
                sim.add_particle(ParticleSpec::new(Vec3::ZERO, R, p).fixed()).unwrap();
                sim.add_particle(ParticleSpec::new(Vec3::new(2.0 * R - delta, 0.0, 0.0), R, p).fixed())
                    .unwrap();
            });
            // Repulsion pushes particle 0 towards −x.
            normal[slot] = -f.x;
        }
        let r = 2.0 * R - delta;
        let disc = PI * (R * R - r * r / 4.0);
        assert!(
            rel(normal[0], hertz(es, R / 2.0, delta)) < 1e-9,
            "δ {delta}: {normal:?}"
        );
        let cohesion = normal[0] - normal[1];
        assert!(
            rel(cohesion, K * disc) < 1e-6,
            "δ {delta}: cohesion {cohesion} vs {}",
            K * disc
        );
    }
}

/// A sphere resting δ into a plane: the wall's disc π(R² − (R − δ)²).
#[test]
fn sphere_plane_attraction_is_k_times_the_cut_disc() {
    let m = soil();
    let steel = Material::new("steel", 7.9e10, 0.3, 7800.0);
    let es = e_eff(&m, &steel);
    let delta = 1e-5;
    let mut up = [0.0; 2];
    for (slot, k) in [0.0, K].into_iter().enumerate() {
        up[slot] = force_on_first(&steel, k, |sim, p, w| {
            sim.add_particle(ParticleSpec::new(Vec3::new(0.0, 0.0, R - delta), R, p).fixed())
                .unwrap();
            sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), w).unwrap())
                .unwrap();
        })
        .z;
    }
    assert!(rel(up[0], hertz(es, R, delta)) < 1e-9, "{up:?}");
    let disc = PI * (R * R - (R - delta) * (R - delta));
    assert!(rel(up[0] - up[1], K * disc) < 1e-6, "{up:?} vs {}", K * disc);
}
