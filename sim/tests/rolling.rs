//! EDEM type A rolling friction against the rigid-body closed forms of reference §5.2.

mod common;
use common::*;
use shovel_sim::*;

const R: f64 = 1e-3;
const G: f64 = 9.81;

fn soil() -> Material {
    Material::new("soil", 1e7, 0.3, 2500.0)
}
fn steel() -> Material {
    Material::new("steel", 7.9e10, 0.3, 7800.0)
}

/// A sphere resting on the plane z = 0 at its static Hertz overlap, under gravity `g`.
fn resting_sphere(it: Interaction, g: Vec3, v: Vec3, w: Vec3) -> Simulation {
    let (m, s) = (soil(), steel());
    let es = e_eff(&m, &s);
    let mass = m.density * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    let fz = mass * g.z.abs();
    let delta = (fz / (4.0 / 3.0 * es * R.sqrt())).powf(2.0 / 3.0);
    let (t, p, wm) = table(m, s, it);
    let mut sim = Simulation::new(
        t,
        SimOptions {
            gravity: g,
            ..SimOptions::default()
        },
    )
    .unwrap();
    sim.add_particle(
        ParticleSpec::new(Vec3::new(0.0, 0.0, R - delta), R, p)
            .with_velocity(v)
            .with_angular_velocity(w),
    )
    .unwrap();
    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), wm).unwrap())
        .unwrap();
    sim
}

/// No sliding friction: ω = ω0 − (5 μr g / (2R)) t, then the spin stops without reversing.
#[test]
fn spin_down_without_sliding_friction() {
    let (mu_r, w0) = (0.1, 10.0);
    let mut sim = resting_sphere(
        Interaction::new(0.5, 0.0, mu_r),
        Vec3::new(0.0, 0.0, -G),
        Vec3::ZERO,
        Vec3::new(0.0, w0, 0.0),
    );
    let rate = 2.5 * mu_r * G / R;
    let t_check = 0.5 * w0 / rate;
    while sim.time() < t_check {
        sim.step().unwrap();
    }
    let want = w0 - rate * sim.time();
    let got = sim.particles().angular_velocities()[0].y;
    eprintln!(
        "spin-down: ω = {got:.5} (analytic {want:.5}, err {:.2e})",
        rel(got, want)
    );
    assert!(rel(got, want) < 0.01);
    while sim.time() < 3.0 * t_check {
        sim.step().unwrap();
        // The guard: the spin never reverses.
        assert!(sim.particles().angular_velocities()[0].y >= 0.0);
    }
    assert!(sim.particles().angular_velocities()[0].norm() < 1e-9 * w0);
}

/// Rolling without slip: v̇ = −(5/7) μr g.
#[test]
fn rolling_deceleration() {
    let (mu_r, v0) = (0.05, 0.2);
    let mut sim = resting_sphere(
        Interaction::new(0.5, 0.5, mu_r),
        Vec3::new(0.0, 0.0, -G),
        Vec3::new(v0, 0.0, 0.0),
        Vec3::new(0.0, v0 / R, 0.0),
    );
    // Measure the slope between two times, after any start-up transient of the tangential spring.
    let (t1, t2) = (0.02, 0.2);
    let mut v1 = None;
    while sim.time() < t2 {
        sim.step().unwrap();
        if v1.is_none() && sim.time() >= t1 {
            v1 = Some((sim.time(), sim.particles().velocities()[0].x));
        }
    }
    let (ta, va) = v1.unwrap();
    let decel = (va - sim.particles().velocities()[0].x) / (sim.time() - ta);
    let want = 5.0 / 7.0 * mu_r * G;
    eprintln!(
        "rolling deceleration {decel:.5} m/s² (analytic {want:.5}, err {:.2e})",
        rel(decel, want)
    );
    assert!(rel(decel, want) < 0.01);
}

/// Incline (tilted gravity): at rest when μr ≥ tanθ; otherwise v = (5/7) g (sinθ − μr cosθ) t.
#[test]
fn incline() {
    let mu_r = 0.1;
    for (tan_theta, rolls) in [(0.05, false), (0.2, true)] {
        let th: f64 = f64::atan(tan_theta);
        let g = Vec3::new(G * th.sin(), 0.0, -G * th.cos());
        let mut sim = resting_sphere(Interaction::new(0.5, 0.5, mu_r), g, Vec3::ZERO, Vec3::ZERO);
        let t_end = 0.1;
        while sim.time() < t_end {
            sim.step().unwrap();
        }
        let v = sim.particles().velocities()[0].x;
        let want = 5.0 / 7.0 * G * (th.sin() - mu_r * th.cos()) * sim.time();
        eprintln!("incline tanθ = {tan_theta}: v = {v:.3e} m/s (rolling oracle {want:.3e})");
        if rolls {
            assert!(rel(v, want) < 0.01, "{v} vs {want}");
        } else {
            // At rest (no creep: the guard lets the rolling torque balance the driving torque).
            let x0 = sim.particles().positions()[0].x;
            sim.run(5000).unwrap();
            let creep = sim.particles().positions()[0].x - x0;
            assert!(v.abs() < 1e-9 && creep.abs() < 1e-12, "v {v}, creep {creep}");
        }
    }
}
