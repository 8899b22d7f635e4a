//! Periodic boundaries: a collision, a bond and a JKR pair across the seam behave as the same ones
//! in the middle of the box; particles stay in the period; a fill does not overlap its images; an
//! elastic periodic gas keeps its energy.

mod common;
use common::*;
use shovel_sim::generate::{fill, Fill, RadiusDistribution, Region};
use shovel_sim::*;

const R: f64 = 1e-3;
const L: f64 = 0.02;

fn soil() -> Material {
    Material::new("soil", 1e7, 0.3, 2500.0)
}

fn table(it: Interaction, bond: Option<BondParams>) -> (MaterialTable, MaterialId) {
    let mut t = MaterialTable::new();
    let s = t.add(soil()).unwrap();
    t.set_interaction(s, s, it).unwrap();
    if let Some(b) = bond {
        t.set_bond(s, s, b).unwrap();
    }
    (t, s)
}

fn options(periodic: Periodic) -> SimOptions {
    SimOptions {
        time_step: TimeStep::Fixed(1e-6),
        periodic,
        ..no_gravity()
    }
}

/// Two spheres approaching along y (and sliding past along x) around `y0`, in a box periodic over
/// [0, L) when `periodic`; returns the y-separation and relative velocity of the pair after `n`
/// steps, and the simulation.
fn head_on(
    y0: f64,
    periodic: bool,
    it: Interaction,
    bond: Option<BondParams>,
    speed: f64,
    n: u64,
) -> (f64, Vec3, Simulation) {
    let (t, s) = table(it, bond);
    let per = if periodic {
        Periodic::y(0.0, L).unwrap()
    } else {
        Periodic::NONE
    };
    let mut sim = Simulation::new(t, options(per)).unwrap();
    let gap = 0.02 * R;
    let a = ParticleSpec::new(Vec3::new(0.0, y0 - R - gap, 0.0), R, s).with_velocity(Vec3::new(0.01, speed, 0.0));
    let b = ParticleSpec::new(Vec3::new(0.0, y0 + R + gap, 0.0), R, s).with_velocity(Vec3::new(-0.01, -speed, 0.0));
    // Wrapped into the period by the simulation itself.
    sim.add_particle(a).unwrap();
    sim.add_particle(b).unwrap();
    sim.run(n).unwrap();
    let p = sim.particles();
    let mut dy = p.positions()[1].y - p.positions()[0].y;
    if periodic {
        dy -= L * (dy / L).round();
    }
    let dv = p.velocities()[1] - p.velocities()[0];
    (dy, dv, sim)
}

#[test]
fn a_collision_across_the_seam_is_the_collision_in_the_middle() {
    let it = Interaction::new(0.5, 0.5, 0.1);
    for n in [100, 700, 1500, 3000] {
        let (dy_mid, dv_mid, _) = head_on(0.5 * L, false, it, None, 0.3, n);
        let (dy_seam, dv_seam, sim) = head_on(0.0, true, it, None, 0.3, n);
        println!("step {n}: dy {dy_mid:e} vs {dy_seam:e}, dv {dv_mid:?} vs {dv_seam:?}");
        assert!((dy_mid - dy_seam).abs() < 1e-12, "{dy_mid} {dy_seam}");
        assert!((dv_mid - dv_seam).norm() < 1e-9 * dv_mid.norm().max(1.0));
        for x in sim.particles().positions() {
            assert!(x.y >= 0.0 && x.y < L, "centre {x:?} left the period");
        }
    }
    // The collision happened (the pair rebounds).
    let (_, dv, _) = head_on(0.0, true, it, None, 0.3, 3000);
    assert!(dv.y > 0.0, "{dv:?}");
}

#[test]
fn jkr_and_bonds_act_across_the_seam() {
    let it = Interaction::new(0.5, 0.5, 0.1).with_surface_energy(0.5);
    let bond = BondParams::new(1e9, 1e9, 1e12, 1e12).with_formation_time(1e-3);
    for n in [400, 1500, 4000] {
        let (dy_mid, dv_mid, mid) = head_on(0.5 * L, false, it, Some(bond), 0.02, n);
        let (dy_seam, dv_seam, seam) = head_on(0.0, true, it, Some(bond), 0.02, n);
        assert!((dy_mid - dy_seam).abs() < 1e-12, "step {n}: {dy_mid} {dy_seam}");
        assert!((dv_mid - dv_seam).norm() < 1e-9 * dv_mid.norm().max(1.0));
        assert_eq!(mid.bonds_intact(), seam.bonds_intact());
    }
    let (_, _, seam) = head_on(0.0, true, it, Some(bond), 0.02, 4000);
    assert_eq!(seam.bonds_intact(), 1, "the pair bonded across the seam");
}

#[test]
fn a_period_too_short_for_the_neighbour_cells_is_refused() {
    let (t, s) = table(Interaction::new(0.5, 0.5, 0.1), None);
    let mut sim = Simulation::new(t, options(Periodic::y(0.0, 4.0 * R).unwrap())).unwrap();
    sim.add_particle(ParticleSpec::new(Vec3::ZERO, R, s)).unwrap();
    let e = sim.step().unwrap_err().to_string();
    assert!(e.contains("periodic.y"), "{e}");
}

#[test]
fn a_periodic_fill_does_not_overlap_its_images_and_an_elastic_gas_keeps_its_energy() {
    let (t, s) = table(Interaction::new(1.0, 0.0, 0.0), None);
    // Periodic in all three axes: a gas with no walls at all.
    let per = Periodic::new([Some((0.0, L)), Some((0.0, L)), Some((0.0, L))]).unwrap();
    let mut o = options(per);
    o.time_step = TimeStep::RayleighFraction(0.01);
    let mut sim = Simulation::new(t, o).unwrap();
    let region = Region::Box {
        min: Vec3::ZERO,
        max: Vec3::new(L, L, L),
    };
    let rep = fill(&mut sim, &Fill::new(region, RadiusDistribution::Constant(R), s, 0.2, 7)).unwrap();
    assert_eq!(rep.not_placed, 0);
    let x = sim.particles().positions().to_vec();
    let mut seam_pairs = 0;
    for i in 0..x.len() {
        for j in i + 1..x.len() {
            let d = x[j] - x[i];
            let img = per.min_image(d);
            assert!(
                img.norm() >= 2.0 * R * (1.0 - 1e-12),
                "{i} {j} overlap through the seam"
            );
            if img != d && img.norm() < 3.0 * R {
                seam_pairs += 1;
            }
        }
    }
    assert!(seam_pairs > 0, "neighbours across the seam");
    let mut rng = generate::Rng::new(3);
    for v in sim.particles_mut().velocities_mut() {
        *v = Vec3::new(rng.normal(), rng.normal(), rng.normal()) * 0.5;
    }
    let es = e_eff(&soil(), &soil());
    // Kinetic plus Hertz elastic energy (8/15)E*√R* δ^{5/2}, pairs by their shortest image.
    let energy = |sim: &Simulation| {
        let x = sim.particles().positions();
        let mut e = sim.kinetic_energy();
        for i in 0..x.len() {
            for j in i + 1..x.len() {
                let d = 2.0 * R - per.min_image(x[j] - x[i]).norm();
                if d > 0.0 {
                    e += 8.0 / 15.0 * es * (0.5 * R).sqrt() * d.powf(2.5);
                }
            }
        }
        e
    };
    let e0 = energy(&sim);
    let mut crossings = 0;
    let mut last: Vec<Vec3> = x.clone();
    for _ in 0..40 {
        sim.run(500).unwrap();
        let now = sim.particles().positions().to_vec();
        crossings += now
            .iter()
            .zip(&last)
            .filter(|(a, b)| (**a - **b).norm() > 0.5 * L)
            .count();
        last = now;
    }
    let e1 = energy(&sim);
    println!(
        "periodic gas: {} particles, {crossings} seam crossings, energy {e0:e} -> {e1:e}",
        x.len()
    );
    assert!(crossings > 10, "particles crossed the seams");
    assert!(rel(e1, e0) < 1e-5, "{e0} {e1}");
    for x in sim.particles().positions() {
        for k in 0..3 {
            assert!(x[k] >= 0.0 && x[k] < L, "{x:?}");
        }
    }
}
