//! The direct shear test of a soil bin's soil on a reduced box (about 300 8 mm spheres, seconds
//! in a debug build): an unbonded frictional soil has no cohesion (within its standard error)
//! and a friction angle of a granular soil, its shear stress rises with the normal stress; the
//! same soil bonded gains cohesion; the servo holds the normal load, the box loses no grain, and
//! a shear too fast for quasi-statics is warned about.

use shovel_sim::calibrate::ucs::MAX_INERTIAL_NUMBER;
use shovel_sim::soilbin::shear::{run_shear, ShearResult, ShearTest};
use shovel_sim::soilbin::SoilBin;

mod common;

/// A box 8 diameters wide with halves of 2.2 diameters, sheared fast (the test's speed, not the
/// laboratory's: it is warned about).
fn quick_test() -> ShearTest {
    ShearTest {
        side: Some(0.13),
        half_height: Some(0.035),
        normal_stresses: vec![1e3, 2.5e3, 4e3],
        shear_speed: 0.05,
        max_displacement: 0.12,
        consolidation_time: 0.05,
        record_interval: 0.002,
        smoothing: 5,
        ..ShearTest::default()
    }
}

fn unbonded() -> SoilBin {
    let mut b = common::tiny_bin();
    b.bond = None;
    b.soil_soil.surface_energy = 0.0;
    b
}

fn report(what: &str, r: &ShearResult) {
    println!(
        "{what}: {} particles, {:.0} kg/m^3, {} bonds, dt {:.2e} s, {:.1} s wall",
        r.particles, r.bulk_density, r.bonds_formed, r.time_step, r.wall_time_s
    );
    for x in &r.runs {
        println!(
            "  σn {:.0} Pa: peak τ {:.1} Pa at σ {:.1} Pa, δ {:.2} mm (end {}), end τ {:.1} Pa, dilation {:.3} mm, \
             load error {:+.3}, I {:.2e}, {} bonds broken",
            x.target_normal_stress,
            x.peak_shear_stress,
            x.normal_stress_at_peak,
            1e3 * x.displacement_at_peak,
            x.peak_at_end,
            x.end_shear_stress,
            1e3 * x.dilation_at_peak,
            x.load_error,
            x.inertial_number,
            x.bonds_broken
        );
    }
    println!("  Mohr–Coulomb {:?}", r.mohr_coulomb);
    println!("  warnings {:?}", r.warnings);
}

#[test]
fn unbonded_frictional_soil_shears_without_cohesion_and_bonds_give_it_some() {
    let t = quick_test();
    let mut ticks = Vec::new();
    let loose = run_shear(&unbonded(), &t, |done, total| ticks.push((done, total))).unwrap();
    report("unbonded", &loose);
    assert_eq!(ticks, vec![(0, 3), (1, 3), (2, 3), (3, 3)]);
    assert_eq!(loose.runs.len(), 3);
    assert_eq!(loose.bonds_formed, 0);
    // The specimen is the bin's soil at the bin's density (the box walls loosen it a little).
    let target = unbonded().bulk_density;
    assert!(
        (loose.bulk_density / target - 1.0).abs() < 0.15,
        "{}",
        loose.bulk_density
    );
    for x in &loose.runs {
        // The servo held the load, no grain left the box, and the shear resisted.
        assert!(x.load_error.abs() < 0.05, "{}", x.load_error);
        assert_eq!(x.escaped, 0);
        assert!(x.peak_shear_stress > 0.0);
        // The plane carries at least the platen's load over the whole box.
        assert!(
            x.normal_stress_at_peak > x.target_normal_stress,
            "{}",
            x.normal_stress_at_peak
        );
        // 0.05 m/s is not quasi-static for these grains, and the test says so.
        assert!(x.inertial_number > MAX_INERTIAL_NUMBER);
        assert!(
            x.warnings.iter().any(|w| w.contains("not quasi-static")),
            "{:?}",
            x.warnings
        );
    }
    assert!(loose
        .runs
        .windows(2)
        .all(|w| w[1].peak_shear_stress > w[0].peak_shear_stress));
    let m = loose.mohr_coulomb.unwrap();
    // No bonds, no JKR: the line passes near the origin — its intercept is small beside the
    // weakest peak (what there is comes from the envelope's curvature at low stress and the
    // walls) — at the friction angle of a granular soil (μ = 0.5 between grains).
    assert!(m.cohesion_pa.abs() < 0.25 * loose.runs[0].peak_shear_stress, "{m:?}");
    assert!(m.friction_angle_deg > 20.0 && m.friction_angle_deg < 55.0, "{m:?}");

    let bonded = run_shear(&common::tiny_bin(), &t, |_, _| {}).unwrap();
    report("bonded", &bonded);
    assert!(bonded.bonds_formed > bonded.particles);
    assert!(bonded.runs.iter().all(|x| x.bonds_broken > 0));
    let b = bonded.mohr_coulomb.unwrap();
    let se = (b.cohesion_se_pa.unwrap().powi(2) + m.cohesion_se_pa.unwrap().powi(2)).sqrt();
    assert!(b.cohesion_pa > m.cohesion_pa + 2.0 * se, "{b:?} vs {m:?}");
}

#[test]
fn a_shear_test_is_refused_by_name_before_anything_runs() {
    let bin = common::tiny_bin();
    let e = run_shear(
        &bin,
        &ShearTest {
            half_height: Some(0.01),
            ..quick_test()
        },
        |_, _| panic!("nothing runs"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("shear.half_height"), "{e}");
}
