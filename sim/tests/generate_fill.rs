//! Particle generation by random sequential insertion: solid fraction, radius distribution,
//! determinism, no overlap, containment, layered filling with settling, and escaped particles.

use shovel_sim::generate::*;
use shovel_sim::*;
use std::f64::consts::PI;

fn vol(r: f64) -> f64 {
    4.0 / 3.0 * PI * r.powi(3)
}

fn cube(l: f64) -> Region {
    Region::Box {
        min: Vec3::ZERO,
        max: Vec3::new(l, l, l),
    }
}

/// Solid fraction recomputed from the particles themselves (not the report).
fn fraction(specs: &[ParticleSpec], region: &Region) -> f64 {
    specs.iter().map(|s| vol(s.radius)).sum::<f64>() / region.volume()
}

fn assert_no_overlap_and_inside(specs: &[ParticleSpec], region: &Region) {
    for (i, a) in specs.iter().enumerate() {
        for b in &specs[i + 1..] {
            let d = (a.position - b.position).norm();
            assert!(
                d >= a.radius + b.radius,
                "overlap: d = {d}, radii {} {}",
                a.radius,
                b.radius
            );
        }
        let p = a.position;
        let r = a.radius;
        match *region {
            Region::Box { min, max } => {
                for k in 0..3 {
                    assert!(p[k] - r >= min[k] && p[k] + r <= max[k], "outside box: {p:?}");
                }
            }
            Region::Cylinder {
                center_x,
                center_y,
                radius,
                z_min,
                z_max,
            } => {
                assert!((p.x - center_x).hypot(p.y - center_y) + r <= radius * (1.0 + 1e-12));
                assert!(p.z - r >= z_min && p.z + r <= z_max);
            }
        }
    }
}

#[test]
fn box_reaches_loose_targets_within_one_percent() {
    let region = cube(0.02);
    for target in [0.30, 0.35] {
        let fill = Fill::new(
            region,
            RadiusDistribution::Uniform {
                min: 0.9e-3,
                max: 1.1e-3,
            },
            0,
            target,
            3,
        );
        let (specs, rep) = generate(&fill, &[]);
        let phi = fraction(&specs, &region);
        assert_eq!(rep.not_placed, 0, "target {target}");
        assert!((phi - target).abs() < 0.01, "target {target}: phi {phi}");
        assert!((rep.solid_fraction - phi).abs() < 1e-12);
        assert_no_overlap_and_inside(&specs, &region);
    }
}

#[test]
fn cylinder_reaches_target_and_stays_inside() {
    let region = Region::Cylinder {
        center_x: 0.01,
        center_y: -0.02,
        radius: 0.012,
        z_min: 0.005,
        z_max: 0.025,
    };
    let fill = Fill::new(region, RadiusDistribution::Constant(0.8e-3), 0, 0.3, 11);
    let (specs, rep) = generate(&fill, &[]);
    assert_eq!(rep.not_placed, 0);
    let phi = fraction(&specs, &region);
    assert!((phi - 0.3).abs() < 0.01, "phi {phi}");
    assert_no_overlap_and_inside(&specs, &region);
    // Uniform over the disk: the share of centres within half the available radius is ≈ 1/4.
    let inner = specs
        .iter()
        .filter(|s| (s.position.x - 0.01).hypot(s.position.y + 0.02) < 0.5 * (0.012 - 0.8e-3))
        .count() as f64
        / specs.len() as f64;
    assert!((inner - 0.25).abs() < 0.05, "inner share {inner}");
}

#[test]
fn radii_follow_the_distribution() {
    let region = cube(0.03);
    let mean = |s: &[ParticleSpec]| s.iter().map(|p| p.radius).sum::<f64>() / s.len() as f64;
    // Uniform [0.5, 1.5] mm: mean 1 mm.
    let (s, _) = generate(
        &Fill::new(
            region,
            RadiusDistribution::Uniform {
                min: 0.5e-3,
                max: 1.5e-3,
            },
            0,
            0.3,
            1,
        ),
        &[],
    );
    assert!(s.len() > 1500, "{}", s.len());
    assert!((mean(&s) / 1e-3 - 1.0).abs() < 0.02, "uniform mean {}", mean(&s));
    assert!(s.iter().all(|p| p.radius >= 0.5e-3 && p.radius <= 1.5e-3));
    // Normal (1 mm, 0.2 mm) truncated symmetrically to [0.6, 1.4] mm: mean 1 mm, std below 0.2 mm.
    let d = RadiusDistribution::Normal {
        mean: 1e-3,
        std: 0.2e-3,
        min: 0.6e-3,
        max: 1.4e-3,
    };
    assert!((d.mean() - 1e-3).abs() < 1e-9);
    let (s, _) = generate(&Fill::new(region, d, 0, 0.3, 2), &[]);
    let m = mean(&s);
    assert!((m / 1e-3 - 1.0).abs() < 0.02, "normal mean {m}");
    let sd = (s.iter().map(|p| (p.radius - m).powi(2)).sum::<f64>() / s.len() as f64).sqrt();
    // Std of N(0,1) truncated to ±2σ is 0.880σ.
    assert!((sd / 0.2e-3 - 0.880).abs() < 0.05, "normal std {sd}");
    // Asymmetric truncation: mean from the truncated-normal formula, mean + σ φ(a)/(1−Φ(a)) for a = 0.
    let d = RadiusDistribution::Normal {
        mean: 1e-3,
        std: 0.2e-3,
        min: 1e-3,
        max: 1.0,
    };
    let expect = 1e-3 + 0.2e-3 * (2.0 / PI).sqrt();
    assert!((d.mean() - expect).abs() < 1e-3 * expect);
    // Discrete 0.5 mm and 1 mm with number weights 3 : 1: mean 0.625 mm, 75 % small.
    let d = RadiusDistribution::Discrete {
        radii: vec![0.5e-3, 1e-3],
        weights: vec![3.0, 1.0],
    };
    let (s, _) = generate(&Fill::new(region, d, 0, 0.3, 4), &[]);
    assert!((mean(&s) / 0.625e-3 - 1.0).abs() < 0.02, "discrete mean {}", mean(&s));
    let small = s.iter().filter(|p| p.radius == 0.5e-3).count() as f64 / s.len() as f64;
    assert!((small - 0.75).abs() < 0.02, "small share {small}");
}

#[test]
fn deterministic_with_a_seed() {
    let region = cube(0.01);
    let f = |seed| {
        Fill::new(
            region,
            RadiusDistribution::Uniform {
                min: 0.4e-3,
                max: 0.6e-3,
            },
            0,
            0.3,
            seed,
        )
    };
    let (a, _) = generate(&f(5), &[]);
    let (b, _) = generate(&f(5), &[]);
    let (c, _) = generate(&f(6), &[]);
    assert_eq!(a, b);
    assert_ne!(a, c);
    let mut r1 = Rng::new(42);
    let mut r2 = Rng::new(42);
    assert_eq!(r1.next_u64(), r2.next_u64());
}

#[test]
fn avoids_existing_particles_and_reports_shortfall() {
    let region = cube(0.01);
    // A big sphere in the middle: nothing may be generated inside it.
    let big = (Vec3::new(0.005, 0.005, 0.005), 0.003);
    let fill = Fill::new(region, RadiusDistribution::Constant(0.5e-3), 0, 0.2, 9);
    let (s, _) = generate(&fill, &[big]);
    for p in &s {
        assert!((p.position - big.0).norm() >= big.1 + p.radius);
    }
    // An impossible target (0.6 by RSA) is reported, not looped on.
    let mut fill = Fill::new(region, RadiusDistribution::Constant(1e-3), 0, 0.6, 9);
    fill.max_attempts = 200;
    let (_, rep) = generate(&fill, &[]);
    assert!(rep.not_placed > 0 && rep.solid_fraction < 0.5, "{rep:?}");
    // Invalid input does not hang the generator.
    let (s, rep) = generate(&Fill::new(region, RadiusDistribution::Constant(0.0), 0, 0.3, 1), &[]);
    assert!(s.is_empty() && rep.inserted == 0);
    // Validation names the field.
    let bad = Fill::new(region, RadiusDistribution::Uniform { min: 2e-3, max: 1e-3 }, 0, 0.3, 1);
    let e = bad.validate("generate").unwrap_err();
    assert!(e.to_string().contains("generate.radius.max"), "{e}");
}

fn sand_sim() -> (Simulation, MaterialId) {
    let mut t = MaterialTable::new();
    let s = t.add(Material::new("sand", 1e6, 0.3, 2600.0)).unwrap();
    let w = t.add(Material::new("wall", 7.9e10, 0.3, 7800.0)).unwrap();
    t.set_interaction(s, s, Interaction::new(0.3, 0.5, 0.05)).unwrap();
    t.set_interaction(s, w, Interaction::new(0.3, 0.4, 0.05)).unwrap();
    let mut sim = Simulation::new(t, SimOptions::default()).unwrap();
    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), w).unwrap())
        .unwrap();
    (sim, s)
}

#[test]
fn layers_settle_between_batches() {
    let (mut sim, s) = sand_sim();
    let region = Region::Cylinder {
        center_x: 0.0,
        center_y: 0.0,
        radius: 0.004,
        z_min: 0.0,
        z_max: 0.012,
    };
    let fill = Fill::new(
        region,
        RadiusDistribution::Uniform {
            min: 0.5e-3,
            max: 0.7e-3,
        },
        s,
        0.3,
        1,
    );
    let reps = fill_in_layers(&mut sim, &fill, 2, 0.01).unwrap();
    assert_eq!(reps.len(), 2);
    let n: usize = reps.iter().map(|r| r.inserted).sum();
    assert_eq!(sim.particles().len(), n);
    for r in &reps {
        assert!((r.solid_fraction - 0.3).abs() < 0.01, "{r:?}");
    }
    // Settling ran (simulated time ≥ 2 × 10 ms) and the bed sank: the mean height fell below the
    // mean height of the two inserted slabs (6 mm).
    assert!(sim.time() >= 0.02 - 1e-12);
    let p = sim.particles();
    let zmean = p.positions().iter().map(|x| x.z).sum::<f64>() / p.len() as f64;
    assert!(zmean < 0.006, "mean height {zmean}");
    assert!(p.positions().iter().all(|x| x.z > 0.0));
}

#[test]
fn escaped_particles_are_reported_and_removed() {
    let mut t = MaterialTable::new();
    let s = t.add(Material::new("sand", 1e6, 0.3, 2600.0)).unwrap();
    t.set_interaction(s, s, Interaction::new(0.5, 0.5, 0.0)).unwrap();
    t.set_bond(s, s, BondParams::new(1e9, 1e9, 1e9, 1e9)).unwrap();
    let opts = SimOptions {
        gravity: Vec3::ZERO,
        ..SimOptions::default()
    };
    let mut sim = Simulation::new(t, opts).unwrap();
    let r = 1e-3;
    // A bonded chain of three along x; the last one moves out of the domain.
    for k in 0..3 {
        sim.add_particle(ParticleSpec::new(Vec3::new(2.0 * r * k as f64, 0.0, 0.0), r, s))
            .unwrap();
    }
    sim.add_particle(ParticleSpec::new(Vec3::new(0.0, 0.05, 0.0), r, s))
        .unwrap();
    sim.run(2).unwrap();
    assert_eq!(sim.bonds_intact(), 2);
    let (lo, hi) = (Vec3::new(-0.01, -0.01, -0.01), Vec3::new(0.003, 0.01, 0.01));
    assert_eq!(escaped(&sim, lo, hi), vec![2, 3]);
    assert_eq!(sim.particles().len(), 4, "escaped() only reports");
    assert_eq!(remove_escaped(&mut sim, lo, hi), vec![2, 3]);
    assert_eq!(sim.particles().ids(), &[0, 1]);
    // The bond to the removed particle went with it; the run goes on.
    assert_eq!(sim.bonds_intact(), 1);
    sim.run(5).unwrap();
    assert_eq!(sim.bonds_intact(), 1);
    assert!(escaped(&sim, lo, hi).is_empty());
}
