//! Triangle-mesh walls against the analytic plane and Hertz: impacts, rolling over shared edges and
//! vertices, convex edges and concave corners.

mod common;
use common::*;
use shovel_sim::*;

fn soil() -> (MaterialTable, MaterialId, MaterialId, f64) {
    let (soil, steel) = (
        Material::new("soil", 1e7, 0.3, 2500.0),
        Material::new("steel", 7.9e10, 0.3, 7800.0),
    );
    let e = e_eff(&soil, &steel);
    let (t, p, w) = table(soil, steel, Interaction::new(0.5, 0.4, 0.0));
    (t, p, w, e)
}

/// A square [0, n]² · s in z = 0 made of n² squares, each split along its diagonal.
fn grid_plane(n: usize, s: f64) -> Vec<[Vec3; 3]> {
    let p = |a: usize, b: usize| Vec3::new(a as f64 * s, b as f64 * s, 0.0);
    let mut t = Vec::new();
    for i in 0..n {
        for j in 0..n {
            t.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)]);
            t.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)]);
        }
    }
    t
}

struct Impact {
    max_force: f64,
    contact_time: f64,
    v: Vec3,
    w: Vec3,
}

/// An oblique, spinning impact on z = 0 at (x0, y0); `mesh` selects a 2-triangle mesh instead of
/// the analytic plane.
fn impact(mesh: bool, x0: f64, y0: f64) -> Impact {
    let (t, p, w, _) = soil();
    let dt = 1e-6;
    let mut sim = Simulation::new(
        t,
        SimOptions {
            time_step: TimeStep::Fixed(dt),
            ..SimOptions::default()
        },
    )
    .unwrap();
    let r: f64 = 2e-3;
    let v = Vec3::new(0.4, -0.2, -1.0);
    sim.add_particle(
        ParticleSpec::new(Vec3::new(x0, y0, r + 0.5 * dt), r, p)
            .with_velocity(v)
            .with_angular_velocity(Vec3::new(30.0, 10.0, -20.0)),
    )
    .unwrap();
    if mesh {
        let tris = grid_plane(1, 0.1);
        sim.add_wall(Wall::mesh(Mesh::new(&tris).unwrap(), Vec3::ZERO, w).unwrap())
            .unwrap();
    } else {
        sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), w).unwrap())
            .unwrap();
    }
    let force = |s: &Simulation| {
        if mesh {
            s.walls()[0].force().norm()
        } else {
            s.planes()[0].force().norm()
        }
    };
    let overlap = |s: &Simulation| r - s.particles().positions()[0].z;
    let (mut max_force, mut t0, mut t1, mut prev) = (0.0f64, None, None, overlap(&sim));
    for _ in 0..1_000_000 {
        sim.step().unwrap();
        let d = overlap(&sim);
        max_force = max_force.max(force(&sim));
        let t = sim.time();
        if prev <= 0.0 && d > 0.0 && t0.is_none() {
            t0 = Some(t - dt * d / (d - prev));
        }
        if prev > 0.0 && d <= 0.0 && t0.is_some() {
            t1 = Some(t - dt * d / (d - prev));
            break;
        }
        prev = d;
    }
    Impact {
        max_force,
        contact_time: t1.unwrap() - t0.unwrap(),
        v: sim.particles().velocities()[0],
        w: sim.particles().angular_velocities()[0],
    }
}

#[test]
fn impact_on_two_triangle_mesh_equals_impact_on_plane() {
    let plane = impact(false, 0.03, 0.06);
    // Inside one triangle, then right on the shared diagonal (x = y).
    for (x0, y0) in [(0.03, 0.06), (0.05, 0.05)] {
        let m = impact(true, x0, y0);
        let ef = rel(m.max_force, plane.max_force);
        let et = rel(m.contact_time, plane.contact_time);
        let ev = (m.v - plane.v).norm() / plane.v.norm();
        let ew = (m.w - plane.w).norm() / plane.w.norm();
        eprintln!("impact at ({x0}, {y0}): max force {ef:e}, contact time {et:e}, rebound v {ev:e}, ω {ew:e}");
        assert!(ef < 1e-6 && et < 1e-6 && ev < 1e-6 && ew < 1e-6);
    }
    // Sanity: it did rebind (e = 0.5 on the normal component).
    assert!(rel(plane.v.z, 0.5) < 0.02, "{:?}", plane.v);
}

#[test]
fn sliding_over_shared_edges_and_vertices_keeps_the_normal_force() {
    // A kinematic sphere moving at constant height over a 4 × 4 grid (32 triangles): the normal force
    // must stay the Hertz force of the constant overlap across every edge and vertex it passes.
    let (t, p, w, e) = soil();
    let r: f64 = 2e-3;
    let d: f64 = 2e-5;
    let fh = 4.0 / 3.0 * e * r.sqrt() * d.powf(1.5);
    let s = 0.01;
    let paths = [
        (Vec3::new(0.001, 0.001, 0.0), Vec3::new(1.0, 1.0, 0.0)), // along the diagonals, through vertices
        (Vec3::new(0.001, 0.02, 0.0), Vec3::new(1.0, 0.0, 0.0)),  // along a grid line
        (Vec3::new(0.001, 0.0037, 0.0), Vec3::new(1.0, 0.31, 0.0)), // generic
    ];
    for (start, dir) in paths {
        let mut sim = Simulation::new(
            t.clone(),
            SimOptions {
                time_step: TimeStep::Fixed(1e-5),
                ..no_gravity()
            },
        )
        .unwrap();
        let v = dir.normalized().unwrap() * 0.5;
        sim.add_particle(
            ParticleSpec::new(start + Vec3::new(0.0, 0.0, r - d), r, p)
                .with_velocity(v)
                .fixed(),
        )
        .unwrap();
        sim.add_wall(Wall::mesh(Mesh::new(&grid_plane(4, s)).unwrap(), Vec3::ZERO, w).unwrap())
            .unwrap();
        let mut max_dev: f64 = 0.0;
        let mut facets = std::collections::BTreeSet::new();
        for _ in 0..12_000 {
            sim.step().unwrap();
            let x = sim.particles().positions()[0];
            if x.x > 0.039 || x.y > 0.039 {
                break;
            }
            assert_eq!(sim.wall_contact_count(), 1, "at {x:?}");
            let fz = -sim.walls()[0].force().z;
            max_dev = max_dev.max((fz - fh).abs() / fh);
            facets.insert(((x.x / s) as i32, (x.y / s) as i32));
        }
        eprintln!(
            "path {dir:?}: max normal-force deviation {max_dev:e} over {} squares",
            facets.len()
        );
        assert!(max_dev < 1e-9);
        assert!(facets.len() >= 4);
    }
}

#[test]
fn free_sphere_rolling_over_a_shared_edge_has_no_force_jump() {
    // Rest on the mesh under gravity, then roll across the diagonal: the normal force stays m·g.
    let (t, p, w, _) = soil();
    let r: f64 = 2e-3;
    let mut sim = Simulation::new(t, SimOptions::default()).unwrap();
    sim.add_particle(
        ParticleSpec::new(Vec3::new(0.03, 0.07, r - 1e-6), r, p).with_velocity(Vec3::new(0.05, -0.05, 0.0)),
    )
    .unwrap();
    sim.add_wall(
        Wall::mesh(Mesh::new(&grid_plane(1, 0.1)).unwrap(), Vec3::ZERO, w)
            .unwrap()
            .with_facet_forces(),
    )
    .unwrap();
    let dt = sim.time_step().unwrap();
    let mg = 2500.0 * 4.0 / 3.0 * core::f64::consts::PI * r.powi(3) * 9.81;
    // Let the initial bounce decay (well before the diagonal at x = y, reached after ~0.4 s).
    sim.run((0.2 / dt) as u64).unwrap();
    let mut max_dev: f64 = 0.0;
    let mut seen = [false; 2];
    for _ in 0..((0.4 / dt) as u64) {
        sim.step().unwrap();
        let f = sim.walls()[0].force();
        max_dev = max_dev.max((-f.z - mg).abs() / mg);
        for (k, ff) in sim.walls()[0].facet_forces().unwrap().iter().enumerate() {
            seen[k] |= ff.z < 0.0;
        }
    }
    let x = sim.particles().positions()[0];
    eprintln!("rolling across the diagonal: max |Fn − mg|/mg = {max_dev:e}, end at {x:?}");
    assert!(x.x > x.y, "crossed the diagonal: {x:?}");
    assert!(seen[0] && seen[1]);
    assert!(max_dev < 1e-6);
}

#[test]
fn convex_edge_and_vertex_of_a_cube_give_one_contact() {
    let (t, p, w, e) = soil();
    let r: f64 = 2e-3;
    let d: f64 = 1e-5;
    let fh = 4.0 / 3.0 * e * r.sqrt() * d.powf(1.5);
    let cube = Mesh::new(&cube(Vec3::ZERO, Vec3::new(0.02, 0.02, 0.02))).unwrap();
    let u = |v: Vec3| v.normalized().unwrap();
    // Outside an edge (along y at x = z = 0.02) and outside the corner (0.02, 0.02, 0.02), and outside
    // a face near (not at) an edge.
    let cases = [
        (Vec3::new(0.02, 0.01, 0.02), u(Vec3::new(1.0, 0.0, 1.0))),
        (Vec3::new(0.02, 0.02, 0.02), u(Vec3::new(1.0, 1.0, 1.0))),
        (Vec3::new(0.0199, 0.013, 0.02), Vec3::new(0.0, 0.0, 1.0)),
    ];
    for (q, n) in cases {
        let mut sim = Simulation::new(t.clone(), no_gravity()).unwrap();
        sim.add_particle(ParticleSpec::new(q + n * (r - d), r, p)).unwrap();
        sim.add_wall(Wall::mesh(cube.clone(), Vec3::ZERO, w).unwrap()).unwrap();
        sim.time_step().unwrap();
        let f = sim.walls()[0].force();
        assert_eq!(sim.wall_contact_count(), 1, "{q:?}");
        assert!((f + n * fh).norm() < 1e-9 * fh, "{q:?}: {f:?} vs {:?}", n * -fh);
    }
    // Inside the corner at the origin: three faces, three Hertz contacts.
    let mut sim = Simulation::new(t.clone(), no_gravity()).unwrap();
    sim.add_particle(ParticleSpec::new(Vec3::new(r - d, r - d, r - d), r, p))
        .unwrap();
    sim.add_wall(Wall::mesh(cube, Vec3::ZERO, w).unwrap()).unwrap();
    sim.time_step().unwrap();
    assert_eq!(sim.wall_contact_count(), 3);
    let f = sim.walls()[0].force();
    assert!((f - Vec3::new(-fh, -fh, -fh)).norm() < 1e-9 * fh, "{f:?}");
}

fn cube(lo: Vec3, hi: Vec3) -> Vec<[Vec3; 3]> {
    shovel_sim::mesh::box_triangles(lo, hi)
}

#[test]
fn large_mesh_stays_fast() {
    // 20,000 triangles (a 100 × 100 bumpy grid), 400 particles falling onto it.
    let (t, p, w, _) = soil();
    let n = 100;
    let s = 1e-3;
    let h = |a: usize, b: usize| 2e-4 * ((a as f64 * 0.7).sin() + (b as f64 * 1.3).cos());
    let pt = |a: usize, b: usize| Vec3::new(a as f64 * s, b as f64 * s, h(a, b));
    let mut tris = Vec::new();
    for i in 0..n {
        for j in 0..n {
            tris.push([pt(i, j), pt(i + 1, j), pt(i + 1, j + 1)]);
            tris.push([pt(i, j), pt(i + 1, j + 1), pt(i, j + 1)]);
        }
    }
    let mut sim = Simulation::new(
        t,
        SimOptions {
            time_step: TimeStep::Fixed(2e-6),
            ..SimOptions::default()
        },
    )
    .unwrap();
    for i in 0..20 {
        for j in 0..20 {
            sim.add_particle(
                ParticleSpec::new(
                    Vec3::new(0.0025 + i as f64 * 0.0048, 0.0025 + j as f64 * 0.0048, 1.2e-3),
                    1e-3,
                    p,
                )
                .with_velocity(Vec3::new(0.0, 0.0, -0.5)),
            )
            .unwrap();
        }
    }
    sim.add_wall(Wall::mesh(Mesh::new(&tris).unwrap(), Vec3::ZERO, w).unwrap())
        .unwrap();
    let t0 = std::time::Instant::now();
    let mut most = 0;
    for _ in 0..1500 {
        sim.step().unwrap();
        most = most.max(sim.wall_contact_count());
    }
    let el = t0.elapsed().as_secs_f64();
    eprintln!(
        "20k-triangle mesh, 400 particles: {:.2} µs per particle-step, {} wall contacts at most",
        el / (1500.0 * 400.0) * 1e6,
        most
    );
    assert!(most >= 50, "{most}");
    // Brute force over 20k triangles would be ~100 µs per particle-step even optimised.
    assert!(el / (1500.0 * 400.0) < 2e-5, "{el} s");
}

#[test]
fn sliding_friction_carries_over_shared_edges() {
    // A kinematic sphere sliding at constant height across the diagonal of a 2-triangle square: the
    // tangential force is μ·Fn throughout (as on the analytic plane), with no reset of the spring at
    // the facet change.
    let (t, p, w, e) = soil();
    let r: f64 = 2e-3;
    let d: f64 = 2e-5;
    let fh = 4.0 / 3.0 * e * r.sqrt() * d.powf(1.5);
    let mu = 0.4;
    let mut sim = Simulation::new(
        t,
        SimOptions {
            time_step: TimeStep::Fixed(1e-5),
            ..no_gravity()
        },
    )
    .unwrap();
    let v = Vec3::new(0.3, -0.3, 0.0);
    sim.add_particle(
        ParticleSpec::new(Vec3::new(0.04, 0.06, r - d), r, p)
            .with_velocity(v)
            .fixed(),
    )
    .unwrap();
    sim.add_wall(
        Wall::mesh(Mesh::new(&grid_plane(1, 0.1)).unwrap(), Vec3::ZERO, w)
            .unwrap()
            .with_facet_forces(),
    )
    .unwrap();
    let mut max_dev: f64 = 0.0;
    let mut crossed = false;
    for k in 0..10_000 {
        sim.step().unwrap();
        let f = sim.walls()[0].force();
        let ft = Vec3::new(f.x, f.y, 0.0).norm();
        // Fully sliding once the spring has stretched (a few hundred steps).
        if k > 2000 {
            max_dev = max_dev.max((ft - mu * fh).abs() / (mu * fh));
        }
        let x = sim.particles().positions()[0];
        crossed |= k > 2000 && x.x > x.y + 0.005;
    }
    eprintln!("sliding across the diagonal: max |Ft − μFn|/(μFn) = {max_dev:e}");
    assert!(crossed);
    assert!(max_dev < 1e-9);
}
