//! The static angle-of-repose test: the profile extraction and flank fit on synthetic heaps of
//! known angle, the physics of the quick scene against what must hold (frictionless spheres
//! cannot keep a slope; friction, rolling resistance and cohesion each steepen a heap), and input
//! validation.

use std::sync::OnceLock;

use shovel_sim::calibrate::repose::*;
use shovel_sim::generate::Rng;
use shovel_sim::{SimError, Vec3};

const R: f64 = 0.001;
const D: f64 = 2.0 * R;

/// Spheres of radius `R` stacked in vertical columns on a square grid of pitch D, each column at a
/// random height offset in [0, D), up to the surface `height(ρ)` (ρ the distance from the axis),
/// every top at or below the surface: the top of each column lies within one diameter of it.
fn heap(height: impl Fn(f64) -> f64, extent: f64, seed: u64) -> (Vec<Vec3>, Vec<f64>) {
    heap_xy(|x, y| height(x.hypot(y)), extent, seed)
}

/// [`heap`] under any surface `height(x, y)`.
fn heap_xy(height: impl Fn(f64, f64) -> f64, extent: f64, seed: u64) -> (Vec<Vec3>, Vec<f64>) {
    let mut rng = Rng::new(seed);
    let n = (extent / D).ceil() as i64;
    let mut pos = Vec::new();
    for i in -n..=n {
        for j in -n..=n {
            let (x, y) = (i as f64 * D, j as f64 * D);
            let top = height(x, y);
            let mut z = R + rng.uniform() * D;
            while z + R <= top {
                pos.push(Vec3::new(x, y, z));
                z += D;
            }
        }
    }
    let radii = vec![R; pos.len()];
    (pos, radii)
}

/// A cone of angle `deg` and base radius `base` on the plate z = 0.
fn cone(deg: f64, base: f64, seed: u64) -> (Vec<Vec3>, Vec<f64>) {
    let t = deg.to_radians().tan();
    heap(move |rho| (base - rho) * t, base, seed)
}

#[test]
fn profile_keeps_the_highest_top_per_bin_within_the_slab() {
    let pos = [
        // Bins are one diameter (2 mm) wide, the slab ±4 mm.
        Vec3::new(0.0005, 0.0, 0.004),    // bin 0, top 5 mm
        Vec3::new(0.0015, 0.001, 0.002),  // bin 0, top 3 mm: not the highest
        Vec3::new(-0.0010, 0.0, 0.003),   // bin -1, top 4 mm
        Vec3::new(0.0050, 0.0, 0.010),    // bin 2, top 11 mm, but ...
        Vec3::new(0.0050, 0.0041, 0.020), // ... this one is outside the ±4 mm slab
        Vec3::new(f64::NAN, 0.0, 0.0),    // skipped
    ];
    let radii = [R; 6];
    let p = surface_profile(&pos, &radii, (0.0, 0.0), 0.0, ProfilePlane::XZ, D, 2.0 * D);
    let got: Vec<(i64, f64, f64)> = p.points.iter().map(|q| (q.bin, q.s, q.top)).collect();
    let want = [(-1, -0.001, 0.004), (0, 0.001, 0.005), (2, 0.005, 0.011)];
    assert_eq!(got.len(), want.len(), "{got:?}");
    for (g, w) in got.iter().zip(want) {
        assert_eq!(g.0, w.0);
        assert!((g.1 - w.1).abs() < 1e-12 && (g.2 - w.2).abs() < 1e-12, "{g:?} vs {w:?}");
    }
    // In the y–z plane the slab is |x| ≤ 4 mm: the last two spheres (x = 5 mm) are out, the first
    // three (y = 0, 1, 0 mm) all fall in bin 0, whose highest top is 5 mm.
    let q = surface_profile(&pos, &radii, (0.0, 0.0), 0.0, ProfilePlane::YZ, D, 2.0 * D);
    let tops: Vec<(i64, f64)> = q.points.iter().map(|p| (p.bin, p.top)).collect();
    assert_eq!(tops.len(), 1, "{tops:?}");
    assert_eq!(tops[0].0, 0);
    assert!((tops[0].1 - 0.005).abs() < 1e-12);
}

#[test]
fn flank_fits_recover_synthetic_cones() {
    let opts = MeasureOptions::for_diameter(D);
    for (k, deg) in [25.0, 35.0, 45.0].into_iter().enumerate() {
        let base = 30.0 * D;
        let (pos, radii) = cone(deg, base, 7 + k as u64);
        let m = measure_heap(&pos, &radii, (0.0, 0.0), 0.0, &opts).unwrap();
        assert_eq!(m.flanks.len(), 4);
        assert!((m.angle_deg - deg).abs() < 1.0, "{deg}°: measured {:.2}°", m.angle_deg);
        for f in &m.flanks {
            let l = f.line.expect("fitted");
            assert!((l.angle_deg - deg).abs() < 1.5, "{deg}°: flank {f:?}");
            assert!(l.r2 > 0.98, "{deg}°: R² {}", l.r2);
            assert!(f.points >= 20, "{f:?}");
        }
        assert!(m.warnings.is_empty(), "{deg}°: {:?}", m.warnings);
        // The tallest column reaches within a diameter of the apex; the fitted cones' base (the
        // tops lie up to a diameter below the surface) within 1.5 diameters of the true one.
        let h = base * deg.to_radians().tan();
        assert!(m.heap_height <= h && m.heap_height > h - D, "{} vs {h}", m.heap_height);
        assert!((m.base_radius - base).abs() < 1.5 * D, "{} vs {base}", m.base_radius);
    }
}

#[test]
fn more_planes_average_the_slope_over_azimuth_and_keep_the_study_planes_bit_for_bit() {
    // An elliptical cone: the slope along azimuth θ is tanα·√(cos²θ + sin²θ/k²), 35° along x.
    let (base, k, t) = (30.0 * D, 1.5, 35f64.to_radians().tan());
    let (pos, radii) = heap_xy(|x, y| (base - x.hypot(y / k)) * t, base, 9);
    let two = MeasureOptions::for_diameter(D);
    let twelve = MeasureOptions { planes: 12, ..two };
    let m2 = measure_heap(&pos, &radii, (0.0, 0.0), 0.0, &two).unwrap();
    let m12 = measure_heap(&pos, &radii, (0.0, 0.0), 0.0, &twelve).unwrap();
    assert_eq!(m12.flanks.len(), 24);
    // Planes 0 (0°) and 6 (90°) of twelve are the study's two, bin for bin.
    assert_eq!(m12.profiles[0], m2.profiles[0]);
    assert_eq!(m12.profiles[6], m2.profiles[1]);
    assert_eq!(m12.profiles[1].plane.azimuth_deg, 15.0);
    // Each flank follows its azimuth's slope; the mean is the azimuth average, which the study's
    // two planes (one steepest, one flattest) only bracket.
    let slope = |th: f64| {
        (t * (th.cos().powi(2) + (th.sin() / k).powi(2)).sqrt())
            .atan()
            .to_degrees()
    };
    for f in &m12.flanks {
        let want = slope(f.plane.azimuth_deg.to_radians());
        let got = f.line.expect("fitted").angle_deg;
        assert!((got - want).abs() < 1.5, "{}: {got:.2}° vs {want:.2}°", f.plane);
    }
    let average = (0..3600)
        .map(|i| slope(i as f64 * core::f64::consts::PI / 3600.0))
        .sum::<f64>()
        / 3600.0;
    assert!((m12.angle_deg - average).abs() < 0.5, "{} vs {average}", m12.angle_deg);
    assert!((m2.angle_deg - 0.5 * (slope(0.0) + slope(core::f64::consts::FRAC_PI_2))).abs() < 1.0);
    let mut bad = two;
    bad.planes = 0;
    match measure_heap(&pos, &radii, (0.0, 0.0), 0.0, &bad) {
        Err(ReposeError::Sim(SimError::InvalidParameter { field, .. })) => assert_eq!(field, "measure.planes"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn particles_absurdly_far_out_neither_panic_nor_move_the_angle() {
    let opts = MeasureOptions::for_diameter(D);
    let t = 35f64.to_radians().tan();
    let (mut pos, mut radii) = heap(|rho| (20.0 * D - rho) * t, 20.0 * D, 3);
    // Measured about an axis beside the heap too, so all its bins lie on one side and a stray's
    // extreme bin is the next one along (bin differences must not overflow).
    let axes = [(0.0, 0.0), (-25.0 * D, 0.0)];
    let before: Vec<_> = axes
        .map(|a| measure_heap(&pos, &radii, a, 0.0, &opts).map(|m| m.angle_deg))
        .into();
    // Stray spheres at the ends of f64's range on both sides of the axis, in both planes' slabs.
    for x in [f64::MAX, -f64::MAX, 1e300, -1e300] {
        pos.push(Vec3::new(x, 0.0, 0.5 * D));
        pos.push(Vec3::new(0.0, x, 0.5 * D));
        radii.extend([0.5 * D, 0.5 * D]);
    }
    let after: Vec<_> = axes
        .map(|a| measure_heap(&pos, &radii, a, 0.0, &opts).map(|m| m.angle_deg))
        .into();
    assert!(before[0].is_ok(), "{before:?}");
    assert_eq!(format!("{before:?}"), format!("{after:?}"));
}

fn non_conical(m: &HeapMeasurement) -> usize {
    m.warnings
        .iter()
        .filter(|w| matches!(w, ReposeWarning::NonConical { .. }))
        .count()
}

#[test]
fn flat_topped_and_cylindrical_heaps_are_flagged_non_conical() {
    let opts = MeasureOptions::for_diameter(D);
    // A cone of 35° cut at half its height: a flat top of half the base radius.
    let (base, top) = (30.0 * D, 15.0 * D);
    let t = 35f64.to_radians().tan();
    let (pos, radii) = heap(|rho| (base - rho.max(top)) * t, base, 3);
    let m = measure_heap(&pos, &radii, (0.0, 0.0), 0.0, &opts).unwrap();
    assert!(non_conical(&m) >= 2, "{:?}", m.warnings);
    // A standing column (10 diameters across, 15 high): no slope at all.
    let (pos, radii) = heap(|rho| if rho <= 5.0 * D { 15.0 * D } else { 0.0 }, 5.0 * D, 4);
    let m = measure_heap(&pos, &radii, (0.0, 0.0), 0.0, &opts).unwrap();
    assert!(non_conical(&m) >= 2, "{:?}", m.warnings);
    assert!(m.angle_deg < 20.0, "{}", m.angle_deg);
}

#[test]
fn an_empty_heap_is_unmeasurable_and_bad_measure_options_are_named() {
    let opts = MeasureOptions::for_diameter(D);
    assert!(matches!(
        measure_heap(&[], &[], (0.0, 0.0), 0.0, &opts),
        Err(ReposeError::Unmeasurable { .. })
    ));
    let mut bad = opts;
    bad.fit.toe_exclusion = 0.6;
    match measure_heap(&[Vec3::new(0.0, 0.0, R)], &[R], (0.0, 0.0), 0.0, &bad) {
        Err(ReposeError::Sim(SimError::InvalidParameter { field, .. })) => {
            assert_eq!(field, "measure.fit.toe_exclusion")
        }
        other => panic!("{other:?}"),
    }
}

fn field_of(t: &ReposeTest) -> String {
    match run_repose(t) {
        Err(ReposeError::Sim(SimError::InvalidParameter { field, .. })) => field,
        other => panic!("expected an invalid-parameter error, got {other:?}"),
    }
}

/// A change to a test that makes it invalid.
type Edit = fn(&mut ReposeTest);

#[test]
fn bad_input_is_an_error_naming_the_field() {
    let q = ReposeTest::quick();
    let cases: [(Edit, &str); 13] = [
        (|t| t.particle_radius = -0.001, "repose.particle_radius"),
        (|t| t.profile_planes = 0, "repose.profile_planes"),
        (|t| t.fill_height = t.cylinder_height + 0.01, "repose.fill_height"),
        (
            |t| t.cylinder_inner_diameter = 3.0 * t.particle_radius,
            "repose.cylinder_inner_diameter",
        ),
        (|t| t.radius_spread = 1.0, "repose.radius_spread"),
        (|t| t.lift_speed = 0.0, "repose.lift_speed"),
        (
            |t| t.soil_soil.static_friction = -0.1,
            "repose.soil_soil.static_friction",
        ),
        (|t| t.soil_steel.restitution = 1.5, "repose.soil_steel.restitution"),
        (
            |t| t.soil_soil.surface_energy = f64::NAN,
            "repose.soil_soil.surface_energy",
        ),
        (|t| t.particle.poisson_ratio = 0.5, "repose.particle.poisson_ratio"),
        (
            |t| t.plate_half_width = t.cylinder_inner_diameter / 2.0,
            "repose.plate_half_width",
        ),
        (|t| t.rayleigh_fraction = 0.0, "repose.rayleigh_fraction"),
        (|t| t.fit.min_r2 = 2.0, "repose.fit.min_r2"),
    ];
    for (f, want) in cases {
        let mut t = q.clone();
        f(&mut t);
        assert_eq!(field_of(&t), want);
    }
}

#[test]
fn a_test_file_names_only_what_it_changes() {
    let t: ReposeTest = toml::from_str(
        "fill_height = 0.05\n[soil_soil]\nrestitution = 0.4\nstatic_friction = 0.7\nrolling_friction = 0.2\n",
    )
    .unwrap();
    let s = ReposeTest::study();
    assert_eq!(t.fill_height, 0.05);
    assert_eq!(t.soil_soil.static_friction, 0.7);
    assert_eq!(t.soil_soil.surface_energy, 0.0);
    assert_eq!(t.cylinder_inner_diameter, s.cylinder_inner_diameter);
    assert_eq!(t.lift_speed, 0.01);
    let back: ReposeTest = toml::from_str(&toml::to_string(&t).unwrap()).unwrap();
    assert_eq!(back, t);
    assert!(toml::from_str::<ReposeTest>("fill_heigth = 0.05").is_err());
}

/// The quick scene with soil–soil friction `mu_s`, rolling friction `mu_r`, surface energy `gamma`.
fn quick(mu_s: f64, mu_r: f64, gamma: f64) -> ReposeResult {
    let mut t = ReposeTest::quick();
    t.soil_soil.static_friction = mu_s;
    t.soil_soil.rolling_friction = mu_r;
    t.soil_soil.surface_energy = gamma;
    let r = run_repose(&t).unwrap();
    assert_eq!(r.flanks.len(), 4);
    assert!(r.angle_deg.is_finite());
    r
}

/// The reference point of the trends (μs 0.3, μr 0.1, no cohesion), run once for all tests.
fn base() -> &'static ReposeResult {
    static BASE: OnceLock<ReposeResult> = OnceLock::new();
    BASE.get_or_init(|| quick(0.3, 0.1, 0.0))
}

#[test]
fn frictionless_spheres_collapse_to_a_flat_layer() {
    let mut t = ReposeTest::quick();
    t.soil_soil.static_friction = 0.0;
    t.soil_soil.rolling_friction = 0.0;
    // Nothing brakes the spreading layer; half a second shows it.
    t.settle_max_time = 0.5;
    let r = run_repose(&t).unwrap();
    assert!(r.angle_deg < 8.0, "{:.2}°", r.angle_deg);
    // A flat layer: no more than two particle layers anywhere on the profiles.
    assert!(r.heap_height < 2.0 * t.mean_diameter(), "{}", r.heap_height);
    assert!(r.steps > 0 && r.simulated_time > 0.0);
}

/// Low < middle < high in angle.
fn rises_over_three(lo: &ReposeResult, mid: &ReposeResult, hi: &ReposeResult) {
    assert!(
        lo.angle_deg < mid.angle_deg && mid.angle_deg < hi.angle_deg,
        "{} {} {}",
        lo.angle_deg,
        mid.angle_deg,
        hi.angle_deg
    );
}

// The small heap's angle scatters by about 2° from seed to seed and saturates with static
// friction: over seeds 1–4, μs = 0.05 gave 3.6–6.6°, 0.15 10.3–13.0°, 0.3 11.4–17.2° and 0.9
// 17.4–19.2° (seed 4: 17.2° at 0.3, 17.4° at 0.9). The comparisons below are between values that
// those seeds separate by 4° or more, so they test the trend, not one packing.
#[test]
fn the_angle_rises_with_static_friction() {
    let lo = quick(0.05, 0.1, 0.0);
    assert!(
        lo.angle_deg < base().angle_deg,
        "{} vs {}",
        lo.angle_deg,
        base().angle_deg
    );
}

#[test]
#[ignore = "two more quick runs (~20 s in a debug build); cargo test -- --ignored"]
fn the_angle_rises_with_static_friction_over_three_values() {
    rises_over_three(&quick(0.05, 0.1, 0.0), &quick(0.15, 0.1, 0.0), &quick(0.9, 0.1, 0.0));
}

// Rolling friction separates more: over seeds 1–4, μr = 0 gave 2.6–9.1°, 0.1 11.4–17.2° and 0.3
// 25.6–30.8°.
#[test]
fn the_angle_rises_with_rolling_friction() {
    let hi = quick(0.3, 0.3, 0.0);
    assert!(
        hi.angle_deg > base().angle_deg,
        "{} vs {}",
        hi.angle_deg,
        base().angle_deg
    );
}

#[test]
#[ignore = "a third quick run (~10 s in a debug build); cargo test -- --ignored"]
fn the_angle_rises_with_rolling_friction_over_three_values() {
    rises_over_three(&quick(0.3, 0.0, 0.0), base(), &quick(0.3, 0.3, 0.0));
}

#[test]
fn jkr_surface_energy_raises_the_angle() {
    // Pull-off force 1.5πγR* = 7e-5 N against a particle weight of 1.0e-4 N: moderately cohesive.
    // Over seeds 1–4: 27.0–28.9° against 11.4–17.2° without cohesion.
    let wet = quick(0.3, 0.1, 0.03);
    assert!(
        wet.angle_deg > base().angle_deg,
        "{} vs {}",
        wet.angle_deg,
        base().angle_deg
    );
    assert!(!wet
        .warnings
        .iter()
        .any(|w| matches!(w, ReposeWarning::ColumnStanding { .. })));
}

#[test]
fn a_strongly_cohesive_column_stands_and_is_flagged() {
    // Pull-off 2.4e-4 N, more than twice a particle's weight: the column holds itself up.
    let mut t = ReposeTest::quick();
    t.soil_soil.surface_energy = 0.1;
    let r = run_repose(&t).unwrap();
    assert!(
        r.warnings
            .iter()
            .any(|w| matches!(w, ReposeWarning::ColumnStanding { .. })),
        "{:?}",
        r.warnings
    );
    assert!(r.heap_height > 0.8 * t.fill_height, "{}", r.heap_height);
}
