//! Designs against the published tables and conventions (daq-conventions.md §7.1): Plackett–Burman
//! generator rows, Box–Behnken run counts and balance, CCD α values and run counts (pyDOE3, NIST),
//! fractional factorial defining relations (Montgomery's textbook examples), coded ↔ actual units.

use shovel_sim::doe::design::*;
use shovel_sim::doe::DoeError;

fn signs(s: &str) -> Vec<f64> {
    s.chars()
        .filter(|c| !c.is_whitespace())
        .map(|c| if c == '+' { 1.0 } else { -1.0 })
        .collect()
}

/// Asserts [1 | X]ᵀ[1 | X] = N·I.
fn assert_orthogonal(runs: &[Vec<f64>]) {
    let n = runs.len();
    let k = runs[0].len();
    let col = |j: usize, i: usize| if j == 0 { 1.0 } else { runs[i][j - 1] };
    for a in 0..=k {
        for b in 0..=k {
            let dot: f64 = (0..n).map(|i| col(a, i) * col(b, i)).sum();
            let expect = if a == b { n as f64 } else { 0.0 };
            assert_eq!(dot, expect, "column {a} · column {b}");
        }
    }
}

#[test]
fn plackett_burman_12_and_20_start_with_the_published_generators_and_are_orthogonal() {
    // Published generator rows (Plackett & Burman 1946; Minitab's table).
    let pb12 = plackett_burman(12, 11).unwrap();
    assert_eq!(pb12.runs[0], signs("+ + − + + + − − − + −".replace('−', "-").as_str()));
    // Row 2 of the published table: the generator shifted one place to the right.
    assert_eq!(pb12.runs[1], signs("- + + - + + + - - - +"));
    assert_eq!(pb12.runs[11], vec![-1.0; 11]);
    assert_eq!(pb12.len(), 12);
    assert_orthogonal(&pb12.runs);

    let pb20 = plackett_burman(20, 19).unwrap();
    assert_eq!(pb20.runs[0], signs("+ + - - + + + + - + - + - - - - + + -"));
    assert_eq!(pb20.runs[19], vec![-1.0; 19]);
    assert_orthogonal(&pb20.runs);
    // Every row is the previous one shifted right (cyclically).
    for i in 1..19 {
        let mut prev = pb20.runs[i - 1].clone();
        prev.rotate_right(1);
        assert_eq!(pb20.runs[i], prev, "row {}", i + 1);
    }

    // Fewer factors take the first columns.
    let pb7 = plackett_burman(12, 7).unwrap();
    assert_eq!(pb7.runs[0], signs("++-+++-"));
    assert_orthogonal(&pb7.runs);
    assert!(matches!(plackett_burman(16, 5), Err(DoeError::Invalid { .. })));
    assert!(matches!(plackett_burman(12, 12), Err(DoeError::Invalid { .. })));
}

#[test]
fn box_behnken_run_counts_and_balance_for_3_to_7_factors() {
    // Edge runs from §7.1: 12/24/40 (all pairs) and the classical 48/56 of Box & Behnken (1960).
    for (k, edges, per_run) in [(3, 12, 2), (4, 24, 2), (5, 40, 2), (6, 48, 3), (7, 56, 3)] {
        let d = box_behnken(k, 6).unwrap();
        assert_eq!(d.count(PointType::Edge), edges, "k={k}");
        assert_eq!(d.count(PointType::Centre), 6);
        assert_eq!(d.len(), edges + 6);
        let edge_runs = &d.runs[..edges];
        for r in edge_runs {
            // No corner points: exactly 2 (pairs) or 3 (blocks of 3) factors off centre.
            assert_eq!(r.iter().filter(|v| **v != 0.0).count(), per_run, "k={k}: {r:?}");
            assert!(r.iter().all(|v| [-1.0, 0.0, 1.0].contains(v)));
        }
        for j in 0..k {
            let plus = edge_runs.iter().filter(|r| r[j] == 1.0).count();
            let minus = edge_runs.iter().filter(|r| r[j] == -1.0).count();
            assert_eq!(plus, minus, "k={k} factor {j}");
            // Every factor is off centre equally often (each is in the same number of blocks).
            assert_eq!(plus + minus, edges * per_run / k, "k={k}");
            // Main-effect columns are mutually orthogonal.
            for i in 0..j {
                let dot: f64 = d.runs.iter().map(|r| r[i] * r[j]).sum();
                assert_eq!(dot, 0.0, "k={k} columns {i}, {j}");
            }
        }
    }
    // k = 7 is the balanced incomplete block design of the Fano plane: every pair of factors is varied
    // together in exactly one block of 8 runs.
    let d7 = box_behnken(7, 0).unwrap();
    for i in 0..7 {
        for j in 0..i {
            let together = d7.runs.iter().filter(|r| r[i] != 0.0 && r[j] != 0.0).count();
            assert_eq!(together, 8, "factors {i}, {j}");
        }
    }
    // Totals quoted in §7.1: NIST's 15-run k=3, pyDOE3 bbdesign 15/27/46 (3, 3, 6 centre points).
    assert_eq!(box_behnken(3, 3).unwrap().len(), 15);
    assert_eq!(box_behnken(4, 3).unwrap().len(), 27);
    assert_eq!(box_behnken(5, 6).unwrap().len(), 46);
    assert_eq!(box_behnken(3, 5).unwrap().len(), 17);
    assert!(box_behnken(2, 3).is_err() && box_behnken(8, 3).is_err());
    // Standard order of the k=3 design (Design-Expert, pyDOE3): pairs AB, AC, BC, each (−−, +−, −+, ++).
    let d3 = box_behnken(3, 0).unwrap();
    assert_eq!(d3.runs[0], vec![-1.0, -1.0, 0.0]);
    assert_eq!(d3.runs[1], vec![1.0, -1.0, 0.0]);
    assert_eq!(d3.runs[4], vec![-1.0, 0.0, -1.0]);
    assert_eq!(d3.runs[11], vec![0.0, 1.0, 1.0]);
}

#[test]
fn ccd_alpha_values_and_run_counts_match_the_conventions() {
    let rot = |gens: &[&str]| CcdOptions {
        alpha: Alpha::Rotatable,
        centre: (0, 6),
        generators: gens.iter().map(|s| s.to_string()).collect(),
        ..CcdOptions::default()
    };
    // §7.1: k=2 → 1.414, k=3 → 1.682, k=4 → 2.000, k=5 → 2.378, 2^(5−1) → 2.000.
    for (k, gens, alpha, runs) in [
        (2, vec![], 1.414, 4 + 4 + 6),
        (3, vec![], 1.682, 8 + 6 + 6),
        (4, vec![], 2.000, 16 + 8 + 6),
        (5, vec![], 2.378, 32 + 10 + 6),
        (5, vec!["E = ABCD"], 2.000, 16 + 10 + 6),
    ] {
        let d = central_composite(k, &rot(&gens)).unwrap();
        let a = d.alpha.unwrap();
        assert!((a - alpha).abs() < 5e-4, "k={k} {gens:?}: α = {a}");
        assert_eq!(d.len(), runs, "k={k}");
        assert_eq!(d.count(PointType::Axial), 2 * k);
        // Axial points lie at ±α on one axis.
        for r in d
            .runs
            .iter()
            .zip(&d.point_types)
            .filter(|(_, t)| **t == PointType::Axial)
            .map(|(r, _)| r)
        {
            let off: Vec<f64> = r.iter().copied().filter(|v| *v != 0.0).collect();
            assert_eq!(off.len(), 1);
            assert!((off[0].abs() - a).abs() < 1e-15);
        }
    }
    // NIST's k=3 CCC example: 8 + 6 + 6 centre = 20 runs.
    let nist = CcdOptions {
        centre: (6, 0),
        alpha: Alpha::Rotatable,
        ..CcdOptions::default()
    };
    assert_eq!(central_composite(3, &nist).unwrap().len(), 20);

    // pyDOE3 ccdesign(3): orthogonal α, centre (4, 4) → 22 runs; α = sqrt(3(1 + 4/6)/(1 + 4/8)) = sqrt(10/3).
    let py = central_composite(3, &CcdOptions::default()).unwrap();
    assert_eq!(py.len(), 22);
    assert!((py.alpha.unwrap() - (10.0f64 / 3.0).sqrt()).abs() < 1e-14);
    // Layout: 8 factorial, 4 centre, 6 axial (−α, +α per factor), 4 centre.
    assert!(py.point_types[..8].iter().all(|t| *t == PointType::Factorial));
    assert!(py.point_types[8..12].iter().all(|t| *t == PointType::Centre));
    assert!(py.point_types[12..18].iter().all(|t| *t == PointType::Axial));
    assert!(py.point_types[18..].iter().all(|t| *t == PointType::Centre));
    assert!(py.runs[12][0] < 0.0 && py.runs[13][0] > 0.0 && py.runs[14][1] < 0.0);

    // Face-centred: 3 levels; inscribed: axial at ±1, factorial at ±1/α.
    let ccf = central_composite(
        3,
        &CcdOptions {
            face: CcdFace::FaceCentred,
            ..CcdOptions::default()
        },
    )
    .unwrap();
    assert_eq!(ccf.alpha, Some(1.0));
    assert!(ccf.runs.iter().flatten().all(|v| [-1.0, 0.0, 1.0].contains(v)));
    let cci = central_composite(
        2,
        &CcdOptions {
            face: CcdFace::Inscribed,
            alpha: Alpha::Rotatable,
            ..CcdOptions::default()
        },
    )
    .unwrap();
    let max = cci.runs.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!((max - 1.0).abs() < 1e-15);
    assert!((cci.runs[0][0] + 1.0 / 2f64.sqrt()).abs() < 1e-15);
    // A given α, and the errors.
    let given = CcdOptions {
        alpha: Alpha::Value(1.5),
        ..CcdOptions::default()
    };
    assert_eq!(central_composite(2, &given).unwrap().alpha, Some(1.5));
    let bad = CcdOptions {
        alpha: Alpha::Value(-1.0),
        ..CcdOptions::default()
    };
    assert!(central_composite(2, &bad).is_err());
    assert!(central_composite(1, &CcdOptions::default()).is_err());
}

#[test]
fn full_and_general_factorials_are_in_standard_order() {
    // Montgomery's standard order (1), a, b, ab, c, ac, bc, abc.
    let d = full_factorial(3).unwrap();
    let expect = ["---", "+--", "-+-", "++-", "--+", "+-+", "-++", "+++"];
    for (r, e) in d.runs.iter().zip(expect) {
        assert_eq!(r, &signs(e));
    }
    let g = general_factorial(&[3, 2]).unwrap();
    assert_eq!(
        g.runs,
        vec![
            vec![-1.0, -1.0],
            vec![0.0, -1.0],
            vec![1.0, -1.0],
            vec![-1.0, 1.0],
            vec![0.0, 1.0],
            vec![1.0, 1.0]
        ]
    );
    assert!(general_factorial(&[3, 1]).is_err());
    assert!(full_factorial(0).is_err());
}

#[test]
fn fractional_factorials_report_the_textbook_defining_relations() {
    // 2^(4−1)_IV with D = ABC: I = ABCD; A aliased with BCD, AB with CD.
    let d = fractional_factorial(4, &["D=ABC"]).unwrap();
    assert_eq!(d.len(), 8);
    for r in &d.runs {
        assert_eq!(r[3], r[0] * r[1] * r[2]);
    }
    let f = d.fraction.as_ref().unwrap();
    assert_eq!(f.defining_relation, vec!["ABCD"]);
    assert_eq!(f.resolution, 4);
    assert_eq!(f.aliases_of("A", 3).unwrap(), vec!["BCD"]);
    assert_eq!(f.aliases_of("AB", 2).unwrap(), vec!["CD"]);
    assert_orthogonal(&d.runs);

    // Montgomery's 2^(5−2)_III with D = AB, E = AC: I = ABD = ACE = BCDE.
    let d = fractional_factorial(5, &["D = AB", "E = AC"]).unwrap();
    let f = d.fraction.as_ref().unwrap();
    assert_eq!(f.defining_relation, vec!["ABD", "ACE", "BCDE"]);
    assert_eq!(f.resolution, 3);
    assert_eq!(f.aliases_of("A", 1).unwrap(), Vec::<String>::new());
    assert_eq!(f.aliases_of("A", 2).unwrap(), vec!["BD", "CE"]);

    // Negative generators carry their sign; 2^(5−1)_V with E = ABCD; 2^(7−4)_III saturated.
    let neg = fractional_factorial(4, &["D = -ABC"]).unwrap();
    assert_eq!(neg.fraction.as_ref().unwrap().defining_relation, vec!["-ABCD"]);
    assert!(neg.runs.iter().all(|r| r[3] == -r[0] * r[1] * r[2]));
    assert_eq!(
        fractional_factorial(5, &["E=ABCD"])
            .unwrap()
            .fraction
            .unwrap()
            .resolution,
        5
    );
    let sat = fractional_factorial(7, &["D=AB", "E=AC", "F=BC", "G=ABC"]).unwrap();
    assert_eq!(sat.len(), 8);
    assert_eq!(sat.fraction.as_ref().unwrap().defining_relation.len(), 15);
    assert_eq!(sat.fraction.unwrap().resolution, 3);

    // Errors name the generator.
    for (k, gens) in [
        (4, vec!["D=ABD"]),
        (4, vec!["C=AB"]),
        (4, vec!["D ABC"]),
        (5, vec!["D=AB", "D=AC"]),
    ] {
        match fractional_factorial(k, &gens) {
            Err(DoeError::Invalid { field, .. }) => assert!(field.starts_with("generators["), "{field}"),
            other => panic!("{gens:?}: {other:?}"),
        }
    }
}

#[test]
fn coded_and_actual_units_round_trip() {
    let t = Factor::new("temperature (°C)", 20.0, 80.0).unwrap();
    assert_eq!(t.to_coded(50.0), 0.0);
    assert_eq!(t.to_coded(80.0), 1.0);
    assert_eq!(t.to_coded(20.0), -1.0);
    // A CCC axial point maps outside the range, as in Design-Expert.
    assert!((t.to_actual(-1.682) - (50.0 - 1.682 * 30.0)).abs() < 1e-12);
    let g = Factor::new("surface energy (J/m²)", 0.0, 15.0).unwrap();
    let d = central_composite(2, &CcdOptions::default()).unwrap();
    let actual = d.to_actual(&[t.clone(), g.clone()]).unwrap();
    let back = to_coded(&actual, &[t, g]).unwrap();
    for (a, b) in d.runs.iter().flatten().zip(back.iter().flatten()) {
        assert!((a - b).abs() < 1e-14);
    }
    assert!(Factor::new("x", 1.0, 1.0).is_err());
    assert!(Factor::new("x", f64::NAN, 1.0).is_err());
    assert!(d.to_actual(&[Factor::new("x", 0.0, 1.0).unwrap()]).is_err());
}
