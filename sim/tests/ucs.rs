//! The unconfined-compression virtual test (issue 4) against physics on the small column
//! ([`UcsTest::quick`]): an unbonded, cohesionless column has no unconfined strength; the elastic
//! branch of a bonded column stiffens with the bond stiffness (bond springs in parallel with the
//! Hertz contacts: the force at a given platen travel); the UCF rises with the bond strengths and
//! bonds break at the collapse; the two platens carry the same force when the test is quasi-static; bad input names its field.
//!
//! Every run uses the same seed and time step, so the columns are identical up to the bond
//! formation and the runs differ only in the quantity varied.

use std::sync::OnceLock;

use shovel_sim::calibrate::ucs::*;

/// The small column at a time step every variant below accepts (the doubled bond stiffness
/// shortens the bond period; the same step keeps the pre-bond history identical).
fn quick() -> UcsTest {
    UcsTest {
        rayleigh_fraction: 0.18,
        ..UcsTest::quick()
    }
}

fn bond(t: &UcsTest) -> UcsBond {
    t.bond.expect("the quick preset is bonded")
}

/// The bonded reference run, shared by the tests.
fn base() -> &'static UcsResult {
    static BASE: OnceLock<UcsResult> = OnceLock::new();
    BASE.get_or_init(|| {
        let r = run_ucs(&quick()).unwrap();
        println!(
            "base: ucf {:.2} N at strain {:.4}, stiffness {:?} N/m, bonds formed {}, broken at peak {}, end {}, \
             particles {}, steps {}, wall {:.1} s, {:?}, warnings {:?}",
            r.ucf,
            r.strain_at_peak,
            r.stiffness,
            r.bonds_formed,
            r.bonds_broken_at_peak,
            r.bonds_broken_end,
            r.particles,
            r.steps,
            r.wall_time_s,
            r.quasi_static,
            r.warnings
        );
        r
    })
}

#[test]
fn unbonded_cohesionless_column_has_almost_no_strength() {
    let t = UcsTest { bond: None, ..quick() };
    assert_eq!(t.soil_soil.surface_energy, 0.0);
    let r = run_ucs(&t).unwrap();
    let b = base();
    println!(
        "unbonded: peak {:.3} N ({:?}), bonded {:.2} N",
        r.ucf, r.stop_reason, b.ucf
    );
    // A cohesionless column cannot stand without lateral support: once the mould is removed it
    // slumps (free fall of its height takes ~60 ms, faster than the platen), so the platen meets
    // nothing that resists.
    assert_eq!(r.bonds_formed, 0);
    assert!(r.ucf < 0.1 * b.ucf, "unbonded {} N vs bonded {} N", r.ucf, b.ucf);
}

#[test]
fn the_elastic_branch_stiffens_with_bond_normal_stiffness() {
    let t = quick();
    let b = bond(&t);
    let soft = UcsTest {
        bond: Some(UcsBond {
            normal_stiffness: 0.25 * b.normal_stiffness,
            ..b
        }),
        ..t.clone()
    };
    let r2 = run_ucs(&soft).unwrap();
    let r1 = base();
    assert_eq!(r1.time_step, r2.time_step, "the variants must share the time step");
    assert_eq!(
        r1.bonds_formed, r2.bonds_formed,
        "the same column must form the same bonds"
    );
    // The loading branch is convex (the platen seats on the rough top grain by grain, Hertz-like),
    // so a slope fitted in a force window depends on where the window falls: over seeds it moved
    // the ratio for doubled Sn anywhere in 0.78–1.16. The force at the same platen travel does not:
    // compare the mean force over 0.1–0.3 mm of travel, before any bond of either run breaks.
    let first_break = |r: &UcsResult| {
        r.curve
            .iter()
            .find(|s| s.bonds_broken > 0)
            .map_or(f64::INFINITY, |s| s.displacement)
    };
    let until = first_break(r1).min(first_break(&r2)).min(3e-4);
    let mean_force = |r: &UcsResult| {
        let f: Vec<f64> = r
            .curve
            .iter()
            .filter(|s| s.displacement >= 1e-4 && s.displacement <= until)
            .map(|s| s.force_top)
            .collect();
        assert!(f.len() >= 20, "{} samples before the first break", f.len());
        f.iter().sum::<f64>() / f.len() as f64
    };
    let (f1, f2) = (mean_force(r1), mean_force(&r2));
    let ratio = f1 / f2;
    println!(
        "force over 0.1–{:.2} mm: Sn {f1:.3} N, Sn/4 {f2:.3} N, ratio {ratio:.3}",
        until * 1e3
    );
    // Bond springs (∝ Sn) act in parallel with the Hertz contacts between bonded grains and in
    // series with the unbonded Hertz contacts under the platens, neither of which depends on Sn: so
    // quartering Sn lowers the force at a given travel by a factor between 1 (no bond compliance)
    // and 4 (all of it in the bonds). Measured 1.40–1.50 over seeds 1–5 (and 2.0–2.3 with the
    // shear stiffness quartered too); required: a clear part of the compliance in the bonds.
    assert!(ratio > 1.2 && ratio < 4.0, "ratio {ratio}");
}

#[test]
fn ucf_rises_with_bond_strength_and_bonds_break() {
    let t = quick();
    let b = bond(&t);
    let strong = UcsTest {
        bond: Some(UcsBond {
            critical_normal_stress: 2.0 * b.critical_normal_stress,
            critical_shear_stress: 2.0 * b.critical_shear_stress,
            ..b
        }),
        // The stronger column peaks at 7–11 % strain over seeds 1–5, about the default end of
        // the test (10 %): room to see its collapse.
        stop: StopCriterion {
            max_strain: 0.2,
            ..t.stop
        },
        ..t.clone()
    };
    let r2 = run_ucs(&strong).unwrap();
    let r1 = base();
    println!(
        "ucf sigma_c {:.0e} Pa: {:.2} N (broken at peak {}, end {}); 2x: {:.2} N (broken at peak {}, end {})",
        b.critical_normal_stress,
        r1.ucf,
        r1.bonds_broken_at_peak,
        r1.bonds_broken_end,
        r2.ucf,
        r2.bonds_broken_at_peak,
        r2.bonds_broken_end
    );
    // Strength of a bonded packing grows with the bond strength (proportionally where bonds govern,
    // less where friction adds a part that does not change): require a clear rise.
    assert!(r2.ucf > 1.3 * r1.ucf, "{} vs {}", r2.ucf, r1.ucf);
    for r in [r1, &r2] {
        assert_eq!(r.stop_reason, StopReason::PostPeak, "no collapse");
        assert!(r.bonds_broken_end > 0, "no bond broke at the collapse");
        // The collapse is bond breakage: many more bonds break after the peak than before it.
        assert!(r.bonds_broken_end > r.bonds_broken_at_peak);
        // Bookkeeping: every formed bond is intact or broken.
        assert!(r.bonds_intact_start + r.bonds_broken_before as usize == r.bonds_formed);
    }
}

#[test]
fn platen_forces_balance_when_quasi_static() {
    let r = base();
    // Quasi-static by the two indicators that do not involve the forces compared below.
    let q = r.quasi_static;
    assert!(q.inertial_number < 1e-3, "{q:?}");
    assert!(q.wave_transits_to_peak.is_some_and(|n| n >= 20.0), "{q:?}");
    // Static equilibrium of the column: bottom force = top force + weight (the weight, ~0.1 N, is
    // below 0.5 % of the forces compared). Checked over the loaded part of the rising branch, on the
    // samples without a bond break in them or the one before (a break sends a stress wave through).
    let peak = r.curve.iter().position(|s| s.force_top == r.ucf).unwrap();
    let calm: Vec<_> = r.curve[..=peak]
        .windows(3)
        .filter(|w| w[2].force_top > 0.3 * r.ucf && w[2].bonds_broken == w[0].bonds_broken)
        .map(|w| w[2])
        .collect();
    assert!(calm.len() > 10, "{} samples", calm.len());
    // Per sample (0.1 ms) grain rattling makes the platen forces fluctuate; the balance is a
    // statement about the mean, so compare 1 ms blocks (10 samples) and the whole branch.
    let imbalance = |ss: &[UcsSample]| {
        let top: f64 = ss.iter().map(|s| s.force_top).sum();
        let bottom: f64 = ss.iter().map(|s| s.force_bottom).sum();
        (bottom - top).abs() / top
    };
    let worst = calm.chunks(10).map(imbalance).fold(0.0, f64::max);
    let overall = imbalance(&calm);
    println!(
        "platen imbalance on the calm loaded branch: overall {overall:.4}, worst 1 ms block {worst:.4} ({} samples)",
        calm.len()
    );
    assert!(overall < 0.01 && worst < 0.05, "overall {overall}, worst block {worst}");
}

fn field_of(t: &UcsTest) -> String {
    match run_ucs(t) {
        Err(UcsError::Sim(shovel_sim::SimError::InvalidParameter { field, .. })) => field,
        other => panic!("expected an invalid-parameter error, got {other:?}"),
    }
}

#[test]
fn bad_input_names_the_field() {
    let q = quick();
    let b = bond(&q);
    let cases: Vec<(UcsTest, &str)> = vec![
        (
            UcsTest {
                diameter: -0.02,
                ..q.clone()
            },
            "ucs.diameter",
        ),
        (
            UcsTest {
                height: 0.0,
                ..q.clone()
            },
            "ucs.height",
        ),
        (
            UcsTest {
                compression_speed: f64::NAN,
                ..q.clone()
            },
            "ucs.compression_speed",
        ),
        (
            UcsTest {
                compaction_load: 0.0,
                ..q.clone()
            },
            "ucs.compaction_load",
        ),
        (
            UcsTest {
                solid_fraction: 0.8,
                ..q.clone()
            },
            "ucs.solid_fraction",
        ),
        (
            UcsTest {
                stop: StopCriterion {
                    post_peak_fraction: 1.5,
                    ..q.stop
                },
                ..q.clone()
            },
            "ucs.stop.post_peak_fraction",
        ),
        (
            UcsTest {
                bond: Some(UcsBond {
                    critical_normal_stress: 0.0,
                    ..b
                }),
                ..q.clone()
            },
            "ucs.bond.critical_normal_stress",
        ),
        (
            UcsTest {
                bond: Some(UcsBond { disk_radius: -1.0, ..b }),
                ..q.clone()
            },
            "ucs.bond.disk_radius",
        ),
        (
            UcsTest {
                soil: UcsMaterial {
                    poisson_ratio: 0.6,
                    ..q.soil
                },
                ..q.clone()
            },
            "ucs.soil.poisson_ratio",
        ),
        (
            UcsTest {
                soil_soil: UcsInteraction {
                    restitution: 0.0,
                    ..q.soil_soil
                },
                ..q.clone()
            },
            "ucs.soil_soil.restitution",
        ),
    ];
    for (t, want) in cases {
        assert_eq!(field_of(&t), want);
    }
    // The two-speed check validates its speeds.
    match quasi_static_check(&q, [0.02, -1.0]) {
        Err(UcsError::Sim(e)) => assert!(e.to_string().contains("speeds[1]"), "{e}"),
        other => panic!("{other:?}"),
    }
    // In TOML, an unknown key is an error naming it.
    let e = toml::from_str::<UcsTest>("compresion_speed = 0.02").unwrap_err();
    assert!(e.to_string().contains("compresion_speed"), "{e}");
}
