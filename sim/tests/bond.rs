//! Bonded particle model (reference §3) against the closed forms of §3.6: stiffness of a bonded pair
//! in the four modes, breakage at σc and τc, bond bookkeeping, a bonded cantilever against beam
//! theory, the bond time-step check and bonds acting together with Hertz.

mod common;
use common::*;
use core::f64::consts::PI;
use shovel_sim::*;

const R: f64 = 1e-3;
const SN: f64 = 1e9;
const ST: f64 = 1e9;
const DT: f64 = 1e-6;

fn soil() -> Material {
    Material::new("soil", 1e7, 0.3, 2500.0)
}

fn bond_table(bp: BondParams) -> (MaterialTable, MaterialId) {
    let mut t = MaterialTable::new();
    let s = t.add(soil()).unwrap();
    t.set_interaction(s, s, Interaction::new(0.5, 0.5, 0.0)).unwrap();
    t.set_bond(s, s, bp).unwrap();
    (t, s)
}

fn opts(dt: f64) -> SimOptions {
    SimOptions {
        time_step: TimeStep::Fixed(dt),
        ..no_gravity()
    }
}

/// Two kinematic touching spheres along x (i at the origin, j at 2R) with prescribed velocities and
/// spins; bonded at t = 0.
fn pair(bp: BondParams, vj: Vec3, wi: Vec3, wj: Vec3) -> Simulation {
    let (t, s) = bond_table(bp);
    let mut sim = Simulation::new(t, opts(DT)).unwrap();
    sim.add_particle(ParticleSpec::new(Vec3::ZERO, R, s).with_angular_velocity(wi).fixed())
        .unwrap();
    sim.add_particle(
        ParticleSpec::new(Vec3::new(2.0 * R, 0.0, 0.0), R, s)
            .with_velocity(vj)
            .with_angular_velocity(wj)
            .fixed(),
    )
    .unwrap();
    sim
}

fn unbreakable() -> BondParams {
    BondParams::new(SN, ST, 1e12, 1e12)
}

fn area() -> f64 {
    PI * R * R
}

fn inertia() -> f64 {
    PI * R.powi(4) / 4.0
}

fn polar() -> f64 {
    PI * R.powi(4) / 2.0
}

#[test]
fn axial_stiffness_is_sn_a() {
    let mut sim = pair(unbreakable(), Vec3::new(1e-3, 0.0, 0.0), Vec3::ZERO, Vec3::ZERO);
    sim.run(100).unwrap();
    assert_eq!(sim.bonds_intact(), 1);
    let x = sim.particles().positions();
    let delta = x[1].x - x[0].x - 2.0 * R;
    let want = SN * area() * delta;
    let b = sim.bonds()[0];
    let e = rel(-b.normal_force(), want);
    println!("axial: F = {:e} N, Sn A δ = {want:e} N, error {e:e}", -b.normal_force());
    assert!(e < 0.01, "{e}");
    // i is pulled towards j, j back towards i; no shear, no moment.
    let f = sim.particles().forces();
    assert!(rel(f[0].x, want) < 0.01 && rel(-f[1].x, want) < 0.01);
    assert!(b.shear_force().norm() < 1e-12 * want && b.bending_moment().norm() == 0.0);
    assert!(rel(b.normal_stress(), want / area()) < 1e-9);
}

#[test]
fn shear_stiffness_is_st_a() {
    let mut sim = pair(unbreakable(), Vec3::new(0.0, 1e-3, 0.0), Vec3::ZERO, Vec3::ZERO);
    sim.run(100).unwrap();
    let x = sim.particles().positions();
    let delta = x[1].y - x[0].y;
    let want = ST * area() * delta;
    let b = sim.bonds()[0];
    let e = rel(b.shear_force().y, want);
    println!("shear: F = {:e} N, St A δ = {want:e} N, error {e:e}", b.shear_force().y);
    assert!(e < 0.01, "{e}");
    assert!(rel(sim.particles().forces()[0].y, want) < 0.01);
    // Shear force at the contact point R from each centre: torque R·n × Ft on both (z here).
    assert!(rel(sim.particles().torques()[0].z, R * want) < 0.01);
    assert!(rel(b.shear_stress(), want / area()) < 0.01);
}

#[test]
fn bending_stiffness_is_sn_i() {
    // Opposite spins about y: relative rotation 2ωt, no relative velocity at the contact point.
    let w = 0.5;
    let mut sim = pair(
        unbreakable(),
        Vec3::ZERO,
        Vec3::new(0.0, w, 0.0),
        Vec3::new(0.0, -w, 0.0),
    );
    sim.run(100).unwrap();
    let theta = 2.0 * w * sim.time();
    let want = SN * inertia() * theta;
    let b = sim.bonds()[0];
    let e = rel(-b.bending_moment().y, want);
    println!(
        "bending: M = {:e} N m, Sn I θ = {want:e} N m, error {e:e}",
        -b.bending_moment().y
    );
    assert!(e < 0.01, "{e}");
    assert!(b.shear_force().norm() < 1e-12 * want / R);
    assert!(rel(-sim.particles().torques()[0].y, want) < 0.01);
    assert!(rel(sim.particles().torques()[1].y, want) < 0.01);
    assert!(rel(b.normal_stress(), want * R / inertia()) < 1e-9);
}

#[test]
fn twisting_stiffness_is_st_j() {
    let w = 0.5;
    let mut sim = pair(
        unbreakable(),
        Vec3::ZERO,
        Vec3::new(w, 0.0, 0.0),
        Vec3::new(-w, 0.0, 0.0),
    );
    sim.run(100).unwrap();
    let theta = 2.0 * w * sim.time();
    let want = ST * polar() * theta;
    let b = sim.bonds()[0];
    let e = rel(-b.twisting_moment(), want);
    println!(
        "twisting: M = {:e} N m, St J θ = {want:e} N m, error {e:e}",
        -b.twisting_moment()
    );
    assert!(e < 0.01, "{e}");
    assert!(rel(-sim.particles().torques()[0].x, want) < 0.01);
    assert!(rel(b.shear_stress(), want * R / polar()) < 1e-9);
}

/// Runs until the single bond breaks; returns (step count, the break event, the last intact bond).
fn run_to_break(sim: &mut Simulation, max_steps: u64) -> (u64, BrokenBond, Bond) {
    let mut last = None;
    for _ in 0..max_steps {
        sim.step().unwrap();
        if let Some(ev) = sim.bonds_broken_last_step().first() {
            assert_eq!(sim.bonds_intact(), 0);
            return (sim.step_count(), *ev, last.unwrap());
        }
        last = Some(sim.bonds()[0]);
    }
    panic!("bond did not break in {max_steps} steps");
}

const SIGMA_C: f64 = 1e5;
const TAU_C: f64 = 2e5;

fn breakable() -> BondParams {
    BondParams::new(SN, ST, SIGMA_C, TAU_C)
}

#[test]
fn tension_breaks_at_sigma_c() {
    // 0.1 m/s, dt = 1 µs: σ grows by Sn v dt = 100 Pa = 0.1 % of σc per step.
    let mut sim = pair(breakable(), Vec3::new(0.1, 0.0, 0.0), Vec3::ZERO, Vec3::ZERO);
    let (_, ev, last) = run_to_break(&mut sim, 5000);
    assert_eq!(ev.mode, BreakMode::Normal);
    // The step it breaks in applies none of its loads.
    assert_eq!(sim.particles().forces()[0], Vec3::ZERO);
    assert_eq!(sim.particles().torques()[0], Vec3::ZERO);
    let f_break = -last.normal_force();
    let e = rel(f_break, SIGMA_C * area());
    println!(
        "tension break: F = {f_break:e} N vs σc A = {:e} N, error {e:e}",
        SIGMA_C * area()
    );
    assert!(
        e < 0.01 && rel(ev.normal_stress, SIGMA_C) < 0.01,
        "{e} {}",
        ev.normal_stress
    );
    assert!(ev.normal_stress > SIGMA_C && last.normal_stress() <= SIGMA_C);
    // Afterwards the pair interacts only through the (here absent) base contact.
    sim.run(10).unwrap();
    assert_eq!(sim.particles().forces()[0], Vec3::ZERO);
    assert_eq!((sim.bonds_intact(), sim.bonds_broken()), (0, 1));
}

#[test]
fn shear_breaks_at_tau_c() {
    let mut sim = pair(breakable(), Vec3::new(0.0, 0.1, 0.0), Vec3::ZERO, Vec3::ZERO);
    let (_, ev, last) = run_to_break(&mut sim, 5000);
    assert_eq!(ev.mode, BreakMode::Shear);
    let f_break = last.shear_force().norm();
    let e = rel(f_break, TAU_C * area());
    println!(
        "shear break: Ft = {f_break:e} N vs τc A = {:e} N, error {e:e}",
        TAU_C * area()
    );
    assert!(e < 0.01 && rel(ev.shear_stress, TAU_C) < 0.01, "{e}");
}

#[test]
fn bending_and_twisting_break_limits() {
    // Pure bending breaks at M = σc I / RB = σc π RB³/4 (normal mode).
    let w = 50.0; // relative rotation 1e-4 rad per step; break at θ = σc/(Sn RB) = 0.1 rad
    let mut sim = pair(breakable(), Vec3::ZERO, Vec3::new(0.0, w, 0.0), Vec3::new(0.0, -w, 0.0));
    let (_, ev, last) = run_to_break(&mut sim, 5000);
    let want = SIGMA_C * PI * R.powi(3) / 4.0;
    let e = rel(last.bending_moment().norm(), want);
    println!(
        "bending break: M = {:e} vs σc π RB³/4 = {want:e}, error {e:e}",
        last.bending_moment().norm()
    );
    assert!(ev.mode == BreakMode::Normal && e < 0.01, "{e}");
    // Pure twist breaks at Mn = τc J / RB = τc π RB³/2 (shear mode).
    let mut sim = pair(breakable(), Vec3::ZERO, Vec3::new(w, 0.0, 0.0), Vec3::new(-w, 0.0, 0.0));
    let (_, ev, last) = run_to_break(&mut sim, 10000);
    let want = TAU_C * PI * R.powi(3) / 2.0;
    let e = rel(last.twisting_moment().abs(), want);
    println!(
        "twisting break: M = {:e} vs τc π RB³/2 = {want:e}, error {e:e}",
        last.twisting_moment().abs()
    );
    assert!(ev.mode == BreakMode::Shear && e < 0.01, "{e}");
}

#[test]
fn tension_and_bending_add_in_sigma() {
    // Pre-tension to σc/2, then bend: breaks when |M| RB / I reaches the remaining σc/2.
    let mut sim = pair(breakable(), Vec3::new(0.1, 0.0, 0.0), Vec3::ZERO, Vec3::ZERO);
    sim.run(500).unwrap(); // σ = 500 × 100 Pa = σc/2
    let s0 = sim.bonds()[0].normal_stress();
    assert!(rel(s0, 0.5 * SIGMA_C) < 1e-6, "{s0}");
    {
        let p = sim.particles_mut();
        p.velocities_mut()[1] = Vec3::ZERO;
        p.angular_velocities_mut()[0] = Vec3::new(0.0, 50.0, 0.0);
        p.angular_velocities_mut()[1] = Vec3::new(0.0, -50.0, 0.0);
    }
    let (_, ev, last) = run_to_break(&mut sim, 5000);
    let want = (SIGMA_C - s0) * inertia() / R;
    let e = rel(last.bending_moment().norm(), want);
    println!(
        "tension + bending break: M = {:e} vs (σc − σ0) I/RB = {want:e}, error {e:e}",
        last.bending_moment().norm()
    );
    assert!(ev.mode == BreakMode::Normal && e < 0.01, "{e}");
}

#[test]
fn bond_frame_follows_spin_about_the_axis() {
    // Pre-shear along y, then spin both spheres together about the bond axis by 90°: the stored shear
    // force must turn with them (rigid motion: no increment, only the frame rotation).
    let mut sim = pair(unbreakable(), Vec3::new(0.0, 1e-3, 0.0), Vec3::ZERO, Vec3::ZERO);
    sim.run(50).unwrap();
    let f0 = sim.bonds()[0].shear_force();
    let n_steps = 1000;
    let w = 0.5 * PI / (n_steps as f64 * DT);
    // Spin about the current bond axis (tilted by the pre-shear), so the motion is rigid.
    let n = sim.bonds()[0].normal();
    {
        let p = sim.particles_mut();
        p.velocities_mut()[1] = Vec3::ZERO;
        p.angular_velocities_mut()[0] = n * w;
        p.angular_velocities_mut()[1] = n * w;
    }
    sim.run(n_steps).unwrap();
    let b = sim.bonds()[0];
    let want = f0.rotated(n * (0.5 * PI));
    let err = (b.shear_force() - want).norm() / f0.norm();
    println!(
        "frame spin: |Ft| {:e} → {:e}, direction error {err:e}",
        f0.norm(),
        b.shear_force().norm()
    );
    assert!(err < 1e-9, "{err}");
    assert!(rel(b.shear_force().norm(), f0.norm()) < 1e-9);
    assert!(b.bending_moment().norm() < 1e-15 && b.twisting_moment().abs() < 1e-15);
}

#[test]
fn bond_frame_follows_rigid_rotation_of_the_pair() {
    // Pre-shear along y, then rotate the pair rigidly by 90° about z through i's centre (positions
    // and chord velocities prescribed each step): the shear force must turn from +y to −x with the
    // normal, and no normal force may appear.
    let mut sim = pair(unbreakable(), Vec3::new(0.0, 1e-3, 0.0), Vec3::ZERO, Vec3::ZERO);
    sim.run(50).unwrap();
    let f0 = sim.bonds()[0].shear_force();
    let fn0 = sim.bonds()[0].normal_force(); // the pre-shear's second-order stretch
    let d0 = sim.particles().positions()[1];
    let n_steps = 2000;
    let w = 0.5 * PI / (n_steps as f64 * DT);
    let omega = Vec3::new(0.0, 0.0, w);
    // The spin matching the chord speed 2 sin(ω dt/2)/dt (else an O((ω dt)²) shear rate of the test's
    // own making accumulates: 0.16 % here).
    let spin = Vec3::new(0.0, 0.0, 2.0 * (0.5 * w * DT).sin() / DT);
    for k in 0..n_steps {
        // Chord velocity, as velocity Verlet's mid-step velocity of a body on the circle.
        let r = d0.rotated(omega * (k as f64 * DT));
        let r_next = d0.rotated(omega * ((k + 1) as f64 * DT));
        let p = sim.particles_mut();
        p.positions_mut()[1] = r;
        p.velocities_mut()[1] = (r_next - r) / DT;
        p.angular_velocities_mut()[0] = spin;
        p.angular_velocities_mut()[1] = spin;
        sim.step().unwrap();
    }
    let b = sim.bonds()[0];
    let want = f0.rotated(Vec3::new(0.0, 0.0, 0.5 * PI));
    let err = (b.shear_force() - want).norm() / f0.norm();
    println!(
        "rigid rotation: Ft {:?} → {:?}, error {err:e}, Fn {:e}",
        f0,
        b.shear_force(),
        b.normal_force()
    );
    assert!(err < 1e-6, "{err}");
    // No normal force appears under the rigid rotation.
    assert!(
        (b.normal_force() - fn0).abs() < 1e-6 * f0.norm(),
        "{} {fn0}",
        b.normal_force()
    );
}

#[test]
fn bond_acts_together_with_hertz() {
    // Pushed together from touching: Hertz (no damping between kinematic bodies) plus bond compression.
    let v = 1e-3;
    let mut sim = pair(unbreakable(), Vec3::new(-v, 0.0, 0.0), Vec3::ZERO, Vec3::ZERO);
    sim.run(100).unwrap();
    let x = sim.particles().positions();
    let delta = 2.0 * R - (x[1].x - x[0].x);
    let m = soil();
    let es = e_eff(&m, &m);
    let hertz = 4.0 / 3.0 * es * (0.5 * R).sqrt() * delta.powf(1.5);
    let bond = SN * area() * delta;
    let f = -sim.particles().forces()[0].x;
    println!("hertz + bond: F = {f:e}, Hertz {hertz:e} + bond {bond:e}");
    assert!(rel(f, hertz + bond) < 1e-6, "{f} vs {}", hertz + bond);
    assert!(rel(sim.bonds()[0].normal_force(), bond) < 1e-6);
    assert_eq!(sim.particle_contact_count(), 1);
}

#[test]
fn bond_bookkeeping() {
    // Soil spheres 0..3 in a row along x, touching; 4 is "rock" touching 3 (no bond parameters for
    // soil–rock); 5 is 2.03 R above 0 (inside the contact radius 1.02 R each), 6 is 2.1 R below 0
    // (outside). Bonds form at t = 10 dt. 2, 3 and 4 move apart from 1 at 0.1 m/s, so only 1–2 breaks.
    let mut t = MaterialTable::new();
    let s = t.add(soil()).unwrap();
    let rock = t.add(Material::new("rock", 1e8, 0.25, 2700.0)).unwrap();
    for (a, b) in [(s, s), (s, rock), (rock, rock)] {
        t.set_interaction(a, b, Interaction::new(0.5, 0.5, 0.0)).unwrap();
    }
    let bp = breakable()
        .with_contact_radius(BondContactRadius::Scale(1.02))
        .with_formation_time(10.0 * DT);
    t.set_bond(s, s, bp).unwrap();
    let mut sim = Simulation::new(t, opts(DT)).unwrap();
    let v = Vec3::new(0.1, 0.0, 0.0);
    for k in 0..4 {
        let mut sp = ParticleSpec::new(Vec3::new(2.0 * R * k as f64, 0.0, 0.0), R, s).fixed();
        if k >= 2 {
            sp = sp.with_velocity(v);
        }
        sim.add_particle(sp).unwrap();
    }
    sim.add_particle(
        ParticleSpec::new(Vec3::new(8.0 * R, 0.0, 0.0), R, rock)
            .with_velocity(v)
            .fixed(),
    )
    .unwrap();
    sim.add_particle(ParticleSpec::new(Vec3::new(0.0, 2.03 * R, 0.0), R, s).fixed())
        .unwrap();
    sim.add_particle(ParticleSpec::new(Vec3::new(0.0, -2.1 * R, 0.0), R, s).fixed())
        .unwrap();
    sim.run(9).unwrap();
    assert_eq!((sim.bonds_intact(), sim.bonds_broken()), (0, 0));
    sim.step().unwrap();
    let c = sim.bond_counts();
    assert_eq!((c.step, c.intact, c.formed, c.broken), (10, 4, 4, 0));
    let ids: Vec<_> = sim.bonds().iter().map(|b| b.ids()).collect();
    assert_eq!(ids, vec![(0, 1), (0, 5), (1, 2), (2, 3)]);
    // 1–2 breaks when its stretch reaches σc/Sn = 1e-4 m, ~1000 steps after formation.
    let mut broke_at = None;
    for _ in 0..3000 {
        sim.step().unwrap();
        assert_eq!(sim.bonds_intact() as u64 + sim.bonds_broken(), 4);
        if let Some(ev) = sim.bonds_broken_last_step().first() {
            assert_eq!(ev.ids, (1, 2));
            broke_at = Some(sim.step_count());
        }
    }
    let broke_at = broke_at.expect("bond 1-2 did not break");
    assert!((1000..=1020).contains(&(broke_at - 10)), "{broke_at}");
    assert_eq!((sim.bonds_intact(), sim.bonds_broken()), (3, 1));
    let h = sim.bond_count_history();
    assert_eq!(h.len(), 2);
    assert_eq!((h[0].step, h[0].intact, h[0].formed), (10, 4, 4));
    assert_eq!(
        (h[1].step, h[1].intact, h[1].broken, h[1].broken_total),
        (broke_at, 3, 1, 1)
    );
    // No re-formation later, even for pairs that come back within the contact radius.
    assert_eq!(sim.bond_counts().formed, 0);
}

#[test]
fn bond_time_step_check() {
    // Reference §3.5: R = 1 mm, ρ = 2500, RB = R, m* = m/2: T = 2π√(m*/(Sn A)); T/20 = 1.3e-5 s at 1e9.
    let (t, s) = bond_table(unbreakable());
    let build = |dt: f64, force: bool| {
        let mut sim = Simulation::new(
            t.clone(),
            SimOptions {
                allow_large_time_step: force,
                ..opts(dt)
            },
        )
        .unwrap();
        sim.add_particle(ParticleSpec::new(Vec3::ZERO, R, s)).unwrap();
        sim.add_particle(ParticleSpec::new(Vec3::new(2.0 * R, 0.0, 0.0), R, s))
            .unwrap();
        sim
    };
    let m = 2500.0 * 4.0 / 3.0 * PI * R.powi(3);
    let period = 2.0 * PI * (0.5 * m / (SN * area())).sqrt();
    let mut sim = build(1e-5, false);
    let rep = sim.time_step_report().unwrap().clone();
    assert!(rel(rep.bond_period.unwrap(), period) < 1e-12);
    assert!(rel(rep.bond_period.unwrap() / 20.0, 1.3e-5) < 0.02);
    assert!(rep.warnings.is_empty(), "{:?}", rep.warnings);
    let mut sim2 = build(2e-5, false);
    let rep = sim2.time_step_report().unwrap();
    assert!(
        rep.warnings.iter().any(|w| w.contains("bond period")),
        "{:?}",
        rep.warnings
    );
    // Above the Verlet limit of the fastest (rotational) mode: an error unless forced.
    let limit = rep.bond_stability_limit.unwrap();
    assert!(limit < period / PI && limit > 0.4 * period / PI, "{limit}");
    let err = build(1.01 * limit, false).time_step().unwrap_err();
    assert!(matches!(err, SimError::BondTimeStepTooLarge { .. }), "{err}");
    assert!(build(1.01 * limit, true).time_step().is_ok());
    sim.run(10).unwrap();
}

#[test]
fn a_step_inside_the_pair_limit_but_above_the_networks_bound_is_warned_and_unstable() {
    // A 3 × 3 × 3 cubic lattice, bonded at t = 0 (no Hertz contact at 2.02 R): the centre holds six
    // bonds. A step at 0.9 of one pair's Verlet limit passes the time-step check, but the lattice's
    // highest mode (neighbours moving against each other, up to six bonds pulling) is faster.
    let bp = unbreakable().with_contact_radius(BondContactRadius::Scale(1.02));
    let (t, s) = bond_table(bp);
    let l = 2.02 * R;
    let build = |dt: f64| {
        let mut sim = Simulation::new(t.clone(), opts(dt)).unwrap();
        for i in 0..27 {
            let at = Vec3::new((i % 3) as f64, ((i / 3) % 3) as f64, (i / 9) as f64) * l;
            let mut sp = ParticleSpec::new(at, R, s);
            if i == 13 {
                sp = sp
                    .with_velocity(Vec3::new(1e-4, 2e-4, -1e-4))
                    .with_angular_velocity(Vec3::new(0.1, -0.2, 0.3));
            }
            sim.add_particle(sp).unwrap();
        }
        sim
    };
    let limit = build(1e-7).time_step_report().unwrap().bond_stability_limit.unwrap();
    let network = |sim: &mut Simulation| {
        let w = sim.time_step_report().unwrap().warnings.clone();
        w.into_iter().find(|w| w.contains("stability bound"))
    };
    let mut fast = build(0.9 * limit);
    let mut slow = build(0.2 * limit);
    let w = network(&mut fast).expect("the network bound must be warned at 0.9 of the pair limit");
    assert!(w.contains("holds 6"), "{w}");
    assert_eq!(network(&mut slow), None);
    assert_eq!(fast.bonds_intact(), 54);
    // The warning is right: the same kick grows without bound at the larger step (the engine stops
    // at the first non-finite value) and stays within its energy at the smaller one.
    let e0 = slow.kinetic_energy();
    let grew = (0..200).any(|_| fast.step().is_err() || fast.kinetic_energy() > 1e6 * e0);
    assert!(grew, "kinetic energy {} against {e0}", fast.kinetic_energy());
    slow.run(900).unwrap();
    assert!(
        slow.kinetic_energy() < 1.01 * e0,
        "{} against {e0}",
        slow.kinetic_energy()
    );
}

#[test]
fn bonded_cantilever_matches_beam_theory() {
    // N + 1 spheres along x at spacing L = 2.02 R (no Hertz contact), 0 kinematic (clamped: no
    // translation, no rotation), tip load P along y on sphere N. Bond as a beam of length L:
    // E_b = Sn L, G_b = St L (reference §3.5): δ = P ℓ³/(3 E_b I) + P ℓ/(G_b A), ℓ = N L.
    let n_b = 10usize;
    let l = 2.02 * R;
    let bp = unbreakable().with_contact_radius(BondContactRadius::Scale(1.02));
    let (t, s) = bond_table(bp);
    let dt = 5e-6;
    let mut sim = Simulation::new(t, opts(dt)).unwrap();
    for k in 0..=n_b {
        let mut sp = ParticleSpec::new(Vec3::new(l * k as f64, 0.0, 0.0), R, s);
        if k == 0 {
            sp = sp.fixed();
        }
        sim.add_particle(sp).unwrap();
    }
    let ell = n_b as f64 * l;
    let ei = SN * l * inertia();
    let ga = ST * l * area();
    let p_load = 3.0 * ei * 1e-4 * ell / ell.powi(3); // δ ≈ 1e-4 ℓ: linear regime
    let want = p_load * ell.powi(3) / (3.0 * ei) + p_load * ell / ga;
    sim.particles_mut().external_forces_mut()[n_b] = Vec3::new(0.0, p_load, 0.0);
    assert_eq!(sim.time_step_report().unwrap().warnings.len(), 0);
    assert_eq!(sim.bonds_intact(), n_b);
    // Mass-proportional damping (every mode decays as e^{-ct/2}), ζ ≈ 0.7 on the first bending mode
    // ω1 = 1.875² √(EI/(μ ℓ⁴)), μ = m/L.
    let m = 2500.0 * 4.0 / 3.0 * PI * R.powi(3);
    let w1 = 1.875f64.powi(2) * (ei / (m / l * ell.powi(4))).sqrt();
    let c = 1.4 * w1;
    let steps = (18.0 / c / dt) as u64;
    let keep = 1.0 - c * dt;
    for _ in 0..steps {
        sim.step().unwrap();
        let p = sim.particles_mut();
        for v in p.velocities_mut() {
            *v *= keep;
        }
        for w in p.angular_velocities_mut() {
            *w *= keep;
        }
    }
    let tip = sim.particles().positions()[n_b].y;
    let e = rel(tip, want);
    // The discrete chain's exact answer: Euler–Bernoulli × (1 − 1/(4N²)) + the shear term.
    let discrete = p_load * ell.powi(3) / (3.0 * ei) * (1.0 - 0.25 / (n_b * n_b) as f64) + p_load * ell / ga;
    println!(
        "cantilever: tip {tip:e} m, beam theory {want:e} m (error {e:e}), discrete chain {discrete:e} m (error {:e}), {steps} steps",
        rel(tip, discrete)
    );
    assert!(e < 0.05, "{e}");
    assert!(rel(tip, discrete) < 0.01);
    // Static: the clamp carries the load.
    assert!(rel(sim.particles().forces()[0].y, p_load) < 0.01);
    assert_eq!(sim.bonds_intact(), n_b);
}
