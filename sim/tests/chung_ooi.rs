//! Chung & Ooi (2011) Tests 1–4 against the Hertz closed forms and the rigid-body oracle
//! (reference §5.1).

mod common;
use common::*;
use shovel_sim::*;

/// Hertz answers: δmax = (15 m* v²/(16 E* √R*))^{2/5}, Fmax = (4/3)E*√R* δmax^{3/2},
/// tc = 2.868 (m*²/(R* E*² v))^{1/5}.
fn hertz(e: f64, r: f64, m: f64, v: f64) -> (f64, f64, f64) {
    let d = (15.0 * m * v * v / (16.0 * e * r.sqrt())).powf(0.4);
    (
        d,
        4.0 / 3.0 * e * r.sqrt() * d.powf(1.5),
        2.868 * (m * m / (r * e * e * v)).powf(0.2),
    )
}

fn mass(rho: f64, r: f64) -> f64 {
    rho * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3)
}

#[test]
fn test1_sphere_sphere_elastic_impact() {
    // (material, table δmax µm, Fmax kN, tc µs)
    for (m, d_tab, f_tab, t_tab) in [
        (Material::from_young("glass", 4.8e10, 0.20, 2800.0), 274.1, 10.70, 40.3),
        (
            Material::from_young("limestone", 2.0e10, 0.25, 2500.0),
            368.3,
            7.11,
            54.2,
        ),
    ] {
        let r = 0.010;
        let es = e_eff(&m, &m);
        let (d, f, tc) = hertz(es, r / 2.0, mass(m.density, r) / 2.0, 20.0);
        let (t, p, _) = table(m.clone(), m.clone(), Interaction::new(1.0, 0.0, 0.0));
        let out = sphere_sphere_impact(t, p, r, 20.0, tc / 2000.0);
        eprintln!(
            "T1 {}: δmax {:.4e} (Hertz {:.4e}, err {:.2e}), Fmax {:.4e} ({:.4e}, {:.2e}), tc {:.4e} ({:.4e}, {:.2e})",
            m.name,
            out.max_overlap,
            d,
            rel(out.max_overlap, d),
            out.max_force,
            f,
            rel(out.max_force, f),
            out.contact_time,
            tc,
            rel(out.contact_time, tc)
        );
        assert!(rel(out.max_overlap, d) < 0.01);
        assert!(rel(out.max_force, f) < 0.01);
        assert!(rel(out.contact_time, tc) < 0.01);
        // The published table (independent evaluation) agrees too.
        assert!(rel(out.max_overlap, d_tab * 1e-6) < 0.01);
        assert!(rel(out.max_force, f_tab * 1e3) < 0.01);
        assert!(rel(out.contact_time, t_tab * 1e-6) < 0.01);
        // Elastic: rebound speed equals impact speed.
        assert!(rel(out.velocity.x.abs(), 10.0) < 1e-3);
    }
}

#[test]
fn test2_sphere_plane_elastic_impact() {
    for (m, d_tab, f_tab, t_tab) in [
        (
            Material::from_young("Al alloy", 7.0e10, 0.30, 2699.0),
            49.72,
            11.37,
            731.6,
        ),
        (
            Material::from_young("Mg alloy", 4.0e10, 0.35, 1800.0),
            52.12,
            7.23,
            767.0,
        ),
    ] {
        let r = 0.10;
        // Wall 1000× stiffer, as Yade's script.
        let wall = Material::new("wall", 1000.0 * m.shear_modulus, m.poisson_ratio, m.density);
        let es = e_eff(&m, &wall);
        let (d, f, tc) = hertz(es, r, mass(m.density, r), 0.2);
        let (t, p, w) = table(m.clone(), wall, Interaction::new(1.0, 0.0, 0.0));
        let out = sphere_plane_impact(t, p, w, r, Vec3::new(0.0, 0.0, -0.2), tc / 2000.0, no_gravity());
        eprintln!(
            "T2 {}: δmax err {:.2e}, Fmax err {:.2e}, tc err {:.2e}",
            m.name,
            rel(out.max_overlap, d),
            rel(out.max_force, f),
            rel(out.contact_time, tc)
        );
        assert!(rel(out.max_overlap, d) < 0.01);
        assert!(rel(out.max_force, f) < 0.01);
        assert!(rel(out.contact_time, tc) < 0.01);
        assert!(rel(out.max_overlap, d_tab * 1e-6) < 0.01);
        assert!(rel(out.max_force, f_tab * 1e3) < 0.01);
        assert!(rel(out.contact_time, t_tab * 1e-6) < 0.01);
    }
}

fn test3_case(e: f64, clip: bool) -> f64 {
    let m = Material::from_young("Al oxide", 3.8e11, 0.23, 4000.0);
    let wall = Material::new("wall", 1000.0 * m.shear_modulus, m.poisson_ratio, m.density);
    let r = 0.0025;
    let es = e_eff(&m, &wall);
    let (_, _, tc) = hertz(es, r, mass(m.density, r), 3.9);
    let (t, p, w) = table(m, wall, Interaction::new(e, 0.0, 0.0));
    let mut opts = no_gravity();
    opts.contact.clip_attractive_normal = clip;
    let out = sphere_plane_impact(t, p, w, r, Vec3::new(0.0, 0.0, -3.9), tc / 1000.0, opts);
    out.velocity.z / 3.9
}

#[test]
fn test3_restitution_recovered() {
    for k in 1..=9 {
        let e = k as f64 / 10.0;
        let got = test3_case(e, false);
        eprintln!("T3 e = {e}: recovered {got:.5} (err {:.2e})", rel(got, e));
        assert!(rel(got, e) < 0.01, "e = {e}: {got}");
    }
}

#[test]
fn test3_clipped_normal_force_raises_restitution() {
    // Reference §1.2 table (Fn ≥ 0 clipped): 0.1 → 0.2527, 0.5 → 0.5503.
    for (e, want) in [(0.1, 0.2527), (0.5, 0.5503)] {
        let got = test3_case(e, true);
        eprintln!("T3 clipped e = {e}: {got:.4} (want {want}, err {:.2e})", rel(got, want));
        assert!(rel(got, want) < 0.01);
    }
}

/// Oblique impact at `theta` (degrees from the normal), |v| = 3.9 m/s; returns the contact-patch
/// rebound angle atan((vx − Rωy)/vz) in degrees and the final state.
fn test4_case(theta: f64, sliding: SlidingConvention) -> (f64, Impact) {
    let m = Material::from_young("Al oxide", 3.8e11, 0.23, 4000.0);
    let wall = Material::from_young("Al alloy", 7.0e10, 0.33, 2700.0);
    let r = 0.0025;
    let (t, p, w) = table(m.clone(), wall.clone(), Interaction::new(0.98, 0.092, 0.0));
    let (_, _, tc) = hertz(e_eff(&m, &wall), r, mass(m.density, r), 3.9);
    let th = theta.to_radians();
    let mut opts = no_gravity();
    opts.contact.sliding = sliding;
    let out = sphere_plane_impact(
        t,
        p,
        w,
        r,
        Vec3::new(3.9 * th.sin(), 0.0, -3.9 * th.cos()),
        tc / 1000.0,
        opts,
    );
    let angle = ((out.velocity.x - r * out.angular_velocity.y) / out.velocity.z)
        .atan()
        .to_degrees();
    // No energy injection by the tangential history (reference §5.2): KE after ≤ KE before.
    let mass = mass(m.density, r);
    let ke = 0.5 * mass * out.velocity.norm2() + 0.5 * 0.4 * mass * r * r * out.angular_velocity.norm2();
    assert!(ke < 0.5 * mass * 3.9 * 3.9, "θ = {theta}: energy grew");
    (angle, out)
}

#[test]
fn test4_oblique_impact_above_stick_slip_matches_rigid_body() {
    let (mu, e, r): (f64, f64, f64) = (0.092, 0.98, 0.0025);
    let theta_c = (3.5 * mu * (1.0 + e)).atan().to_degrees();
    assert!((theta_c - 32.5).abs() < 0.1);
    for theta in [40.0, 50.0, 60.0, 70.0, 80.0, 85.0] {
        let th = f64::to_radians(theta);
        let (vn, vt) = (3.9 * th.cos(), 3.9 * th.sin());
        let vt2 = vt - mu * (1.0 + e) * vn;
        let w2 = 2.5 * mu * (1.0 + e) * vn / r;
        let oracle = ((vt2 - r * w2) / (e * vn)).atan().to_degrees();
        let (got, out) = test4_case(theta, SlidingConvention::Liggghts);
        eprintln!(
            "T4 θ = {theta}: rebound {got:.2}° (oracle {oracle:.2}°), ω' {:.1} ({w2:.1}), e_t {:.4} ({:.4})",
            out.angular_velocity.y,
            out.velocity.x / vt,
            vt2 / vt
        );
        assert!((got - oracle).abs() < 1.0, "θ = {theta}: {got} vs {oracle}");
        assert!(rel(out.angular_velocity.y, w2) < 0.01);
        assert!(rel(out.velocity.x, vt2) < 0.01);
    }
}

#[test]
fn test4_below_stick_slip_rebound_is_negative() {
    // Reference data (Kratos digitisation of the paper's curve, reference §5.1):
    // −1.6° (10°), −5.5° (14.9°), −7.5° (20–25°), for both sliding conventions.
    for sliding in [SlidingConvention::Liggghts, SlidingConvention::DemEngine] {
        for (theta, reference) in [(10.0, -1.6), (15.0, -5.5), (20.0, -7.5), (25.0, -7.5)] {
            let (got, _) = test4_case(theta, sliding);
            eprintln!("T4 {sliding:?} θ = {theta}: rebound {got:.2}° (reference {reference}°)");
            assert!(got < 0.0, "θ = {theta}: {got}");
            assert!((got - reference).abs() < 1.0, "θ = {theta}: {got} vs {reference}");
        }
    }
}
