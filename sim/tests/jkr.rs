//! EDEM JKR (V1) cohesion against the closed-form facts of reference §2.2.

mod common;
use common::*;
use shovel_sim::contact::{jkr_cutoff_overlap, jkr_normal_force};
use shovel_sim::*;
use std::f64::consts::PI;

const R: f64 = 1e-3;
const GAMMA: f64 = 5.0;

fn soil() -> Material {
    Material::new("soil", 1e7, 0.3, 2500.0)
}

#[test]
fn force_law_matches_closed_forms() {
    let es = e_eff(&soil(), &soil());
    let r = R / 2.0;
    let f0 = PI * GAMMA * r;
    let du = (PI * GAMMA / es).powf(2.0 / 3.0) * r.cbrt();
    // Zero overlap: −(8/3)πγR*.
    let fz = jkr_normal_force(0.0, r, es, GAMMA);
    assert!(rel(fz, -8.0 / 3.0 * f0) < 1e-3, "{fz}");
    // Maximum tension over the curve: −3πγR* (sampled finely from the cut-off to zero overlap).
    let dc = jkr_cutoff_overlap(r, es, GAMMA);
    let fmin = (0..=100_000)
        .map(|k| jkr_normal_force(dc * (1.0 - k as f64 / 100_000.0), r, es, GAMMA))
        .fold(0.0, f64::min);
    eprintln!(
        "JKR law: F(0)/πγR* = {:.5}, min F/πγR* = {:.5}, δc/δu = {:.5}",
        fz / f0,
        fmin / f0,
        dc / du
    );
    assert!(rel(fmin, -3.0 * f0) < 1e-3);
    // EDEM's cut-off: δc = −1.1865 δu. Its a_c (a_c³ = 0.1930 a_u³, where F = −1.5πγR*) lies on the
    // unstable (small-a) branch; the engine follows the stable branch, whose force at δc is found
    // here independently by bisection of δ/δu = k² − 2√k for k = a/a_u above the turning point
    // k_m = 2^(−2/3), F/πγR* = −4k^(3/2) + (4/3)k³.
    assert!(rel(dc, -1.1865 * du) < 1e-3);
    let kc = 0.1930f64.cbrt();
    assert!(rel(kc * kc - 2.0 * kc.sqrt(), dc / du) < 1e-3);
    assert!(rel(-4.0 * kc.powf(1.5) + 4.0 / 3.0 * kc.powi(3), -1.5) < 1e-3);
    let (mut lo, mut hi) = (2f64.powf(-2.0 / 3.0), 2.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid * mid - 2.0 * mid.sqrt() < dc / du {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let f_stable = (-4.0 * lo.powf(1.5) + 4.0 / 3.0 * lo.powi(3)) * f0;
    let f_dc = jkr_normal_force(dc, r, es, GAMMA);
    eprintln!("JKR force at the cut-off: {:.5} πγR* (stable branch)", f_dc / f0);
    assert!(rel(f_dc, f_stable) < 1e-6);
    assert_eq!(jkr_normal_force(dc * 1.0001, r, es, GAMMA), 0.0);
    // Equilibrium (F = 0) at δ0 = 1.442 δu.
    let f_eq = jkr_normal_force(1.442 * du, r, es, GAMMA);
    assert!(f_eq.abs() < 2e-3 * f0, "{f_eq}");
}

/// Quasi-static pull-off of two kinematic spheres: the engine's contact force passes through
/// −(8/3)πγR* at zero overlap, peaks at −3πγR*, and vanishes exactly beyond the cut-off gap.
#[test]
fn pull_off_in_simulation() {
    let m = soil();
    let es = e_eff(&m, &m);
    let r = R / 2.0;
    let f0 = PI * GAMMA * r;
    let du = (PI * GAMMA / es).powf(2.0 / 3.0) * r.cbrt();
    let (t, p, _) = table(m.clone(), m, Interaction::new(0.5, 0.5, 0.0).with_surface_energy(GAMMA));
    let (v, dt) = (1e-3, 1e-6);
    let mut sim = Simulation::new(
        t,
        SimOptions {
            time_step: TimeStep::Fixed(dt),
            ..no_gravity()
        },
    )
    .unwrap();
    let start = 1.442 * du; // equilibrium overlap
    sim.add_particle(ParticleSpec::new(Vec3::ZERO, R, p).fixed()).unwrap();
    sim.add_particle(
        ParticleSpec::new(Vec3::new(2.0 * R - start, 0.0, 0.0), R, p)
            .with_velocity(Vec3::new(v, 0.0, 0.0))
            .fixed(),
    )
    .unwrap();
    let mut fmin = 0.0f64;
    let mut f_at_zero = None;
    let mut last_contact_overlap = f64::NAN;
    let mut prev = (start, 0.0);
    loop {
        sim.step().unwrap();
        let x = sim.particles().positions();
        let overlap = 2.0 * R - (x[1] - x[0]).norm();
        // Force on particle 0 along +x: attraction pulls it towards particle 1 (+x) → repulsive scalar = −Fx.
        let f = -sim.particles().forces()[0].x;
        fmin = fmin.min(f);
        if prev.0 > 0.0 && overlap <= 0.0 {
            f_at_zero = Some(prev.1 + (f - prev.1) * prev.0 / (prev.0 - overlap));
        }
        if sim.particle_contact_count() > 0 {
            last_contact_overlap = overlap;
        } else if overlap < 0.0 {
            break;
        }
        prev = (overlap, f);
        assert!(sim.step_count() < 100_000);
    }
    let fz = f_at_zero.unwrap();
    let dc = jkr_cutoff_overlap(r, es, GAMMA);
    eprintln!(
        "JKR pull-off: F(0) err {:.2e}, max tension err {:.2e}, last contact at δ = {:.4e} (δc = {:.4e})",
        rel(fz, -8.0 / 3.0 * f0),
        rel(fmin, -3.0 * f0),
        last_contact_overlap,
        dc
    );
    assert!(rel(fz, -8.0 / 3.0 * f0) < 0.01);
    assert!(rel(fmin, -3.0 * f0) < 0.01);
    assert!(last_contact_overlap >= dc && last_contact_overlap - dc <= 1.01 * v * dt);
}

/// Two free spheres at rest with a gap smaller than |δc| attract each other (the neighbour search
/// reaches the cut-off gap); with a gap larger than |δc| nothing happens.
#[test]
fn attraction_across_a_gap() {
    let m = soil();
    let es = e_eff(&m, &m);
    let dc = jkr_cutoff_overlap(R / 2.0, es, GAMMA);
    for (gap, attract) in [(0.5 * dc.abs(), true), (1.01 * dc.abs(), false)] {
        let (t, p, _) = table(
            m.clone(),
            m.clone(),
            Interaction::new(0.5, 0.5, 0.0).with_surface_energy(GAMMA),
        );
        let mut sim = Simulation::new(t, no_gravity()).unwrap();
        sim.add_particle(ParticleSpec::new(Vec3::ZERO, R, p)).unwrap();
        sim.add_particle(ParticleSpec::new(Vec3::new(2.0 * R + gap, 0.0, 0.0), R, p))
            .unwrap();
        sim.step().unwrap();
        let vx = sim.particles().velocities()[0].x;
        assert_eq!(vx > 0.0, attract, "gap {gap}: vx {vx}");
    }
}

/// Sphere against a plane: R* = R, F(0) = −(8/3)πγR.
#[test]
fn plane_zero_overlap_force() {
    let m = soil();
    let steel = Material::new("steel", 7.9e10, 0.3, 7800.0);
    let es = e_eff(&m, &steel);
    let (t, p, w) = table(m, steel, Interaction::new(0.5, 0.5, 0.0).with_surface_energy(GAMMA));
    let mut sim = Simulation::new(
        t,
        SimOptions {
            time_step: TimeStep::Fixed(1e-6),
            ..no_gravity()
        },
    )
    .unwrap();
    sim.add_particle(ParticleSpec::new(Vec3::new(0.0, 0.0, R), R, p).fixed())
        .unwrap();
    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), w).unwrap())
        .unwrap();
    sim.prepare().unwrap();
    let fz = sim.planes()[0].force().z; // plane pulled up towards the sphere
    let want = 8.0 / 3.0 * PI * GAMMA * R;
    assert!(rel(fz, want) < 1e-6, "{fz} vs {want}");
    let _ = es;
}

/// The Coulomb limit uses the repulsive part F + 3πγR*: at the equilibrium overlap (F = 0) a
/// fully mobilised tangential force is μ·3πγR*.
#[test]
fn friction_limit_on_repulsive_part() {
    use shovel_sim::contact::{hertz_mindlin, ContactInput};
    let m = soil();
    let (t, p, _) = table(
        m.clone(),
        m.clone(),
        Interaction::new(0.5, 0.4, 0.0).with_surface_energy(GAMMA),
    );
    let pair = *t.pair(p, p).unwrap();
    let es = e_eff(&m, &m);
    let r = R / 2.0;
    let du = (PI * GAMMA / es).powf(2.0 / 3.0) * r.cbrt();
    // A spring far beyond the limit.
    let mut hist = ContactHistory {
        shear: Vec3::new(0.0, 1e-3, 0.0),
        ..ContactHistory::default()
    };
    let c = ContactInput {
        n: Vec3::new(1.0, 0.0, 0.0),
        overlap: 1.442 * du,
        r_eff: r,
        r_eff_cbrt: r.cbrt(),
        m_eff: 1e-5,
        vrel: Vec3::ZERO,
        cohesion_area: 0.0,
    };
    let out = hertz_mindlin(&pair, &c, 0.0, &mut hist, &ContactOptions::default()).unwrap();
    assert!(out.sliding);
    let want = 0.4 * 3.0 * PI * GAMMA * r;
    assert!(
        rel(out.tangential.norm(), want) < 2e-3,
        "{} vs {want}",
        out.tangential.norm()
    );
}
