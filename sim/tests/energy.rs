//! Elastic (e = 1), frictionless gas in a box of planes: total energy (kinetic + Hertz elastic
//! (8/15)E*√R* δ^{5/2}) is conserved to 1e-6 relative over 1e5 steps.

mod common;
use common::*;
use shovel_sim::*;

#[test]
fn elastic_gas_conserves_energy() {
    let m = Material::new("soil", 1e7, 0.3, 2500.0);
    let (t, p, w) = table(m.clone(), m.clone(), Interaction::new(1.0, 0.0, 0.0));
    let es = e_eff(&m, &m);
    let mut sim = Simulation::new(
        t,
        SimOptions {
            time_step: TimeStep::RayleighFraction(0.0025),
            ..no_gravity()
        },
    )
    .unwrap();
    let l = 0.006;
    for k in 0..6 {
        let n = Vec3::new(0.0, 0.0, 0.0);
        let mut nrm = n;
        let mut pt = n;
        match k {
            0 => nrm.x = 1.0,
            1 => (nrm.x, pt.x) = (-1.0, l),
            2 => nrm.y = 1.0,
            3 => (nrm.y, pt.y) = (-1.0, l),
            4 => nrm.z = 1.0,
            _ => (nrm.z, pt.z) = (-1.0, l),
        }
        sim.add_plane(Plane::new(pt, nrm, w).unwrap()).unwrap();
    }
    // Eight particles (polydisperse) on a lattice with deterministic pseudo-random velocities.
    let mut s = 7u64;
    let mut rnd = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for i in 0..8 {
        let c = Vec3::new(
            0.0015 + 0.003 * (i & 1) as f64,
            0.0015 + 0.003 * ((i >> 1) & 1) as f64,
            0.0015 + 0.003 * ((i >> 2) & 1) as f64,
        );
        let r = 0.0009 + 0.0002 * (rnd() + 0.5);
        sim.add_particle(ParticleSpec::new(c, r, p).with_velocity(Vec3::new(rnd(), rnd(), rnd()) * 2.0))
            .unwrap();
    }
    let energy = |sim: &Simulation| {
        let pr = sim.particles();
        let (x, r) = (pr.positions(), pr.radii());
        let mut e = sim.kinetic_energy();
        for i in 0..x.len() {
            for j in i + 1..x.len() {
                let d = r[i] + r[j] - (x[j] - x[i]).norm();
                if d > 0.0 {
                    let re = r[i] * r[j] / (r[i] + r[j]);
                    e += 8.0 / 15.0 * es * re.sqrt() * d.powf(2.5);
                }
            }
            for w in sim.planes() {
                let d = r[i] - w.distance(x[i]);
                if d > 0.0 {
                    e += 8.0 / 15.0 * es * r[i].sqrt() * d.powf(2.5);
                }
            }
        }
        e
    };
    let e0 = energy(&sim);
    // Largest error at any step (includes Verlet's O(dt²) oscillation during contacts) and at
    // contact-free instants (pure kinetic energy: the accumulated drift).
    let (mut max_err, mut free_err) = (0.0f64, 0.0f64);
    let (mut pp, mut pw) = (0usize, 0usize);
    for _ in 0..100_000 {
        sim.step().unwrap();
        let err = rel(energy(&sim), e0);
        max_err = max_err.max(err);
        if sim.particle_contact_count() + sim.plane_contact_count() == 0 {
            free_err = free_err.max(err);
        }
        pp += sim.particle_contact_count();
        pw += sim.plane_contact_count();
    }
    let dt = sim.time_step().unwrap();
    eprintln!(
        "elastic gas: dt = {dt:.3e} s, max |ΔE|/E = {max_err:.2e}, contact-free {free_err:.2e}, final {:.2e}, contact-steps pp {pp} pw {pw}",
        rel(energy(&sim), e0)
    );
    assert!(pp > 1000 && pw > 1000, "the gas must actually collide");
    assert!(max_err < 1e-6);
}
