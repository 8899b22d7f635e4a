//! Rolling friction (EDEM type A and EPSD) against the rigid-body closed forms of reference §5.2.

mod common;
use common::*;
use shovel_sim::*;

const R: f64 = 1e-3;
const G: f64 = 9.81;

/// Both rolling models: type A (constant torque) and EPSD (spring-dashpot, mobilised torque μr Fn R*).
const MODELS: [RollingModel; 2] = [
    RollingModel::ConstantTorque,
    RollingModel::Epsd { viscous_damping: 0.3 },
];

fn soil() -> Material {
    Material::new("soil", 1e7, 0.3, 2500.0)
}
fn steel() -> Material {
    Material::new("steel", 7.9e10, 0.3, 7800.0)
}

/// A sphere resting on the plane z = 0 at its static Hertz overlap, under gravity `g`.
fn resting_sphere(model: RollingModel, it: Interaction, g: Vec3, v: Vec3, w: Vec3) -> Simulation {
    let (m, s) = (soil(), steel());
    let es = e_eff(&m, &s);
    let mass = m.density * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    let fz = mass * g.z.abs();
    let delta = (fz / (4.0 / 3.0 * es * R.sqrt())).powf(2.0 / 3.0);
    let (t, p, wm) = table(m, s, it);
    let mut opts = SimOptions {
        gravity: g,
        ..SimOptions::default()
    };
    opts.contact.rolling = model;
    let mut sim = Simulation::new(t, opts).unwrap();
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

/// No sliding friction: ω = ω0 − (5 μr g / (2R)) t, then the spin stops.
#[test]
fn spin_down_without_sliding_friction() {
    for model in MODELS {
        let (mu_r, w0) = (0.1, 10.0);
        let mut sim = resting_sphere(
            model,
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
            "{model:?} spin-down: ω = {got:.5} (analytic {want:.5}, err {:.2e})",
            rel(got, want)
        );
        assert!(rel(got, want) < 0.01);
        let mut w_min = 0.0f64;
        while sim.time() < 6.0 * t_check {
            sim.step().unwrap();
            w_min = w_min.min(sim.particles().angular_velocities()[0].y);
        }
        let w_end = sim.particles().angular_velocities()[0].norm();
        eprintln!("{model:?} after stop: most negative ω {w_min:.3e}, final |ω| {w_end:.3e}");
        match model {
            // The guard: the spin never reverses and stops exactly.
            RollingModel::ConstantTorque => assert!(w_min >= 0.0 && w_end < 1e-9 * w0),
            // The loaded spring recoils, never faster than its stored energy allows
            // (Mm²/(2kr) = I ω²/2 with Mm = μr m g R, kr = 2.25 kn μr² R², kn = (4/3)E*√(Rδ)),
            // and the dashpot brings it to rest.
            RollingModel::Epsd { .. } => {
                let mass = 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
                let es = e_eff(&soil(), &steel());
                let delta = (mass * G / (4.0 / 3.0 * es * R.sqrt())).powf(2.0 / 3.0);
                let kr = 2.25 * (4.0 / 3.0 * es * (R * delta).sqrt()) * mu_r * mu_r * R * R;
                let bound = mu_r * mass * G * R / (kr * 0.4 * mass * R * R).sqrt();
                eprintln!("EPSD recoil bound {bound:.3} rad/s");
                assert!(w_min < 0.0 && w_min > -bound && w_end < 1e-3 * w0);
            }
        }
    }
}

/// Rolling without slip: v̇ = −(5/7) μr g.
#[test]
fn rolling_deceleration() {
    for model in MODELS {
        let (mu_r, v0) = (0.05, 0.2);
        let mut sim = resting_sphere(
            model,
            Interaction::new(0.5, 0.5, mu_r),
            Vec3::new(0.0, 0.0, -G),
            Vec3::new(v0, 0.0, 0.0),
            Vec3::new(0.0, v0 / R, 0.0),
        );
        // Slope between two times, after any start-up transient of the tangential spring.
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
            "{model:?} rolling deceleration {decel:.5} m/s² (analytic {want:.5}, err {:.2e})",
            rel(decel, want)
        );
        assert!(rel(decel, want) < 0.01);
    }
}

/// Incline (tilted gravity): at rest when μr ≥ tanθ; otherwise v = (5/7) g (sinθ − μr cosθ) t.
#[test]
fn incline() {
    let mu_r = 0.1;
    for model in MODELS {
        for (tan_theta, rolls) in [(0.05, false), (0.2, true)] {
            let th: f64 = f64::atan(tan_theta);
            let g = Vec3::new(G * th.sin(), 0.0, -G * th.cos());
            let mut sim = resting_sphere(model, Interaction::new(0.5, 0.5, mu_r), g, Vec3::ZERO, Vec3::ZERO);
            let t_end = 0.1;
            while sim.time() < t_end {
                sim.step().unwrap();
            }
            let v = sim.particles().velocities()[0].x;
            let want = 5.0 / 7.0 * G * (th.sin() - mu_r * th.cos()) * sim.time();
            eprintln!("{model:?} incline tanθ = {tan_theta}: v = {v:.3e} m/s (rolling oracle {want:.3e})");
            if rolls {
                assert!(rel(v, want) < 0.01, "{v} vs {want}");
            } else {
                // At rest, no creep.
                let x0 = sim.particles().positions()[0].x;
                sim.run(5000).unwrap();
                let creep = sim.particles().positions()[0].x - x0;
                eprintln!("{model:?} creep over 5000 steps: {creep:.3e} m, v {v:.3e}");
                assert!(v.abs() < 1e-6 && creep.abs() < 1e-9 * R, "v {v}, creep {creep}");
            }
        }
    }
}

#[test]
fn epsd_rolling_period_is_checked_against_the_time_step() {
    // Self-collision Hertz time as the engine estimates it (m* = m, R* = R/2), at 1 m/s; the EPSD
    // rolling period for μr = 1 is 2 t_c / (√(2.25/5.6) μr).
    let m = soil();
    let mass = m.density * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    let tc = hertz_contact_time(mass, R / 2.0, e_eff(&m, &m), 1.0);
    let t_roll = 2.0 * tc / (2.25f64 / 5.6).sqrt();
    let warned = |model: RollingModel, dt: f64| {
        let (t, p, _) = table(soil(), steel(), Interaction::new(0.5, 0.5, 1.0));
        let mut opts = SimOptions {
            time_step: TimeStep::Fixed(dt),
            expected_impact_speed: Some(1.0),
            allow_large_time_step: true,
            ..SimOptions::default()
        };
        opts.contact.rolling = model;
        let mut sim = Simulation::new(t, opts).unwrap();
        sim.add_particle(ParticleSpec::new(Vec3::ZERO, R, p)).unwrap();
        let r = sim.time_step_report().unwrap();
        r.warnings.iter().any(|w| w.contains("EPSD rolling period"))
    };
    let epsd = RollingModel::Epsd { viscous_damping: 0.3 };
    assert!(warned(epsd, t_roll / 15.0));
    assert!(!warned(epsd, t_roll / 25.0));
    // Type A has no rolling stiffness.
    assert!(!warned(RollingModel::ConstantTorque, t_roll / 15.0));
}
