//! Walls (inside boxes, cylinders, meshes): static loads, Hertz forces for a given overlap,
//! prescribed motion, and action = reaction between the particles and a moving wall.

mod common;
use common::*;
use shovel_sim::*;

fn soil() -> (MaterialTable, MaterialId, MaterialId, f64) {
    let (soil, steel) = (
        Material::new("soil", 1e7, 0.3, 2500.0),
        Material::new("steel", 7.9e10, 0.3, 7800.0),
    );
    let e = e_eff(&soil, &steel);
    let (t, p, w) = table(soil, steel, Interaction::new(0.5, 0.5, 0.0));
    (t, p, w, e)
}

fn mass(r: f64) -> f64 {
    2500.0 * 4.0 / 3.0 * core::f64::consts::PI * r * r * r
}

/// Settles one sphere on `wall` under gravity and returns the wall force.
fn settled_load(wall: Wall, start: Vec3, r: f64) -> (Simulation, Vec3) {
    let (t, p, _, _) = soil();
    let mut sim = Simulation::new(t, SimOptions::default()).unwrap();
    sim.add_particle(ParticleSpec::new(start, r, p)).unwrap();
    sim.add_wall(wall).unwrap();
    let dt = sim.time_step().unwrap();
    sim.run((0.5 / dt) as u64).unwrap();
    let f = sim.walls()[0].force();
    (sim, f)
}

#[test]
fn sphere_on_box_floor_carries_its_weight() {
    let r = 5e-3;
    let (_, _, w, _) = soil();
    let wall = Wall::inside_box(Vec3::new(-0.05, -0.04, 0.0), Vec3::new(0.05, 0.04, 0.1), w)
        .unwrap()
        .with_open_face(BoxFace::ZMax)
        .with_facet_forces();
    let (sim, f) = settled_load(wall, Vec3::new(0.01, 0.0, r + 1e-4), r);
    let mg = mass(r) * 9.81;
    let err = rel(-f.z, mg);
    eprintln!("box floor: relative error of the load {err:e}");
    assert!(err < 1e-6, "{f:?} vs {mg}");
    assert!(f.x.abs() + f.y.abs() < 1e-9 * mg);
    // All of it on the floor facet.
    let ff = sim.walls()[0].facet_forces().unwrap();
    assert_eq!(ff.len(), 6);
    assert!(rel(-ff[BoxFace::ZMin as usize].z, mg) < 1e-6);
    // Torque about the box centre (0, 0, 0.05): r × F with the contact at (0.01, 0, 0).
    let tq = sim.walls()[0].torque();
    let want = Vec3::new(0.01, 0.0, -0.05).cross(f);
    assert!((tq - want).norm() < 1e-6 * want.norm(), "{tq:?} vs {want:?}");
}

#[test]
fn sphere_in_a_corner_of_the_box_loads_three_faces() {
    let r = 5e-3;
    let (t, p, w, e) = soil();
    let mut sim = Simulation::new(t, no_gravity()).unwrap();
    let d = 1e-5;
    // Overlaps d with the x-min, y-min and floor faces at once.
    sim.add_particle(ParticleSpec::new(Vec3::new(r - d, r - d, r - d), r, p))
        .unwrap();
    sim.add_wall(
        Wall::inside_box(Vec3::ZERO, Vec3::new(0.1, 0.1, 0.1), w)
            .unwrap()
            .with_facet_forces(),
    )
    .unwrap();
    sim.time_step().unwrap();
    let fh = 4.0 / 3.0 * e * r.sqrt() * d.powf(1.5);
    let ff = sim.walls()[0].facet_forces().unwrap();
    assert!(
        rel(-ff[0].x, fh) < 1e-9 && rel(-ff[2].y, fh) < 1e-9 && rel(-ff[4].z, fh) < 1e-9,
        "{ff:?}"
    );
    assert_eq!(sim.wall_contact_count(), 3);
}

#[test]
fn sphere_in_horizontal_and_oblique_cylinders_carries_its_weight() {
    let r = 5e-3;
    let (_, _, w, _) = soil();
    // Axis along x, then along (1, 1, 0)/√2: the sphere rests on the lowest line of the tube.
    for axis in [Vec3::new(1.0, 0.0, 0.0), Vec3::new(1.0, 1.0, 0.0)] {
        let a = axis.normalized().unwrap();
        let base = a * -0.05;
        let rc = 0.02;
        let wall = Wall::cylinder(base, axis, rc, 0.1, CylinderSide::Inside, w).unwrap();
        let (sim, f) = settled_load(wall, Vec3::new(0.0, 0.0, -rc + r + 1e-4), r);
        let mg = mass(r) * 9.81;
        let err = rel(-f.z, mg);
        eprintln!("cylinder axis {axis:?}: relative error of the load {err:e}");
        assert!(err < 1e-6, "{f:?} vs {mg}");
        assert!((sim.particles().positions()[0].x).abs() < 1e-9);
    }
}

#[test]
fn cylinder_radial_force_is_hertz_for_the_overlap() {
    let r = 2e-3;
    let rc = 0.03;
    let (t, p, w, e) = soil();
    let axis = Vec3::new(0.3, -0.2, 1.0);
    let base = Vec3::new(0.1, 0.2, -0.05);
    let a = axis.normalized().unwrap();
    // A radial direction perpendicular to the axis.
    let u = a.cross(Vec3::new(1.0, 0.0, 0.0)).normalized().unwrap();
    for (side, d) in [(CylinderSide::Inside, 3e-5), (CylinderSide::Outside, 2e-5)] {
        let mut sim = Simulation::new(t.clone(), no_gravity()).unwrap();
        let rho = match side {
            CylinderSide::Inside => rc - r + d,
            CylinderSide::Outside => rc + r - d,
        };
        sim.add_particle(ParticleSpec::new(base + a * 0.04 + u * rho, r, p))
            .unwrap();
        sim.add_wall(Wall::cylinder(base, axis, rc, 0.1, side, w).unwrap())
            .unwrap();
        sim.time_step().unwrap(); // evaluates the forces at rest
        let fh = 4.0 / 3.0 * e * r.sqrt() * d.powf(1.5);
        let f = sim.walls()[0].force();
        let want = match side {
            CylinderSide::Inside => u * fh,
            CylinderSide::Outside => u * -fh,
        };
        let err = (f - want).norm() / fh;
        eprintln!("{side:?} cylinder: Hertz force error {err:e}");
        assert!(err < 1e-9, "{f:?} vs {want:?}");
        assert!((sim.particles().forces()[0] + f).norm() < 1e-12 * fh);
    }
}

#[test]
fn cylinder_rim_pushes_a_particle_below_it() {
    // A tube lifted past a particle: the bottom rim touches it from above at the closest rim point.
    let r = 2e-3;
    let (t, p, w, e) = soil();
    let mut sim = Simulation::new(t, no_gravity()).unwrap();
    let d = 1e-5;
    // Rim circle of radius 0.03 at z = 0.01; particle centre directly below the rim, r − d under it.
    sim.add_particle(ParticleSpec::new(Vec3::new(0.03, 0.0, 0.01 - r + d), r, p))
        .unwrap();
    sim.add_wall(
        Wall::cylinder(
            Vec3::new(0.0, 0.0, 0.01),
            Vec3::new(0.0, 0.0, 1.0),
            0.03,
            0.1,
            CylinderSide::Inside,
            w,
        )
        .unwrap()
        .with_facet_forces(),
    )
    .unwrap();
    sim.time_step().unwrap();
    let fh = 4.0 / 3.0 * e * r.sqrt() * d.powf(1.5);
    let ff = sim.walls()[0].facet_forces().unwrap();
    assert!(rel(ff[1].z, fh) < 1e-9, "{ff:?}");
    assert!(ff[0].norm() == 0.0 && ff[2].norm() == 0.0);
}

#[test]
fn lifted_cylinder_moves_at_its_prescribed_speed() {
    let (t, _, w, _) = soil();
    let mut sim = Simulation::new(
        t,
        SimOptions {
            time_step: TimeStep::Fixed(1e-4),
            ..SimOptions::default()
        },
    )
    .unwrap();
    sim.add_wall(
        Wall::cylinder(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), 0.05, 0.1, CylinderSide::Inside, w)
            .unwrap()
            .with_velocity(Vec3::new(0.0, 0.0, 0.01)),
    )
    .unwrap();
    sim.run(10_000).unwrap();
    assert!((sim.walls()[0].origin().z - 0.01).abs() < 1e-12);
}

#[test]
fn rotating_wall_frame_stays_orthonormal_and_follows_the_rotation() {
    let (_, _, w, _) = soil();
    let w0 = 3.0;
    let mut sim_wall = Wall::inside_box(Vec3::ZERO, Vec3::new(1.0, 1.0, 1.0), w)
        .unwrap()
        .with_angular_velocity(Vec3::new(0.0, 0.0, w0));
    let (t, _, _, _) = soil();
    let mut sim = Simulation::new(
        t,
        SimOptions {
            time_step: TimeStep::Fixed(1e-4),
            ..SimOptions::default()
        },
    )
    .unwrap();
    sim_wall = sim_wall.with_velocity(Vec3::new(0.1, 0.0, 0.0));
    sim.add_wall(sim_wall).unwrap();
    sim.run(10_000).unwrap(); // 1 s: 3 rad about z, origin moved 0.1 m
    let wl = &sim.walls()[0];
    let ax = wl.axes();
    assert!((ax[0] - Vec3::new(w0.cos(), w0.sin(), 0.0)).norm() < 1e-9);
    assert!((ax[0].cross(ax[1]) - ax[2]).norm() < 1e-12 && (ax[1].norm() - 1.0).abs() < 1e-12);
    assert!((wl.origin() - Vec3::new(0.6, 0.5, 0.5)).norm() < 1e-12);
}

/// A closed cube as 12 triangles (outward normals; contacts are two-sided anyway).
pub fn cube(lo: Vec3, hi: Vec3) -> Vec<[Vec3; 3]> {
    shovel_sim::mesh::box_triangles(lo, hi)
}

#[test]
fn force_and_torque_on_moving_walls_balance_the_particles() {
    let (t, p, w, _) = soil();
    let walls = [
        Wall::inside_box(Vec3::new(-0.03, -0.03, -0.03), Vec3::new(0.03, 0.03, 0.03), w).unwrap(),
        Wall::cylinder(
            Vec3::new(0.0, 0.0, -0.03),
            Vec3::new(0.1, 0.0, 1.0),
            0.03,
            0.06,
            CylinderSide::Inside,
            w,
        )
        .unwrap(),
        Wall::mesh(
            Mesh::new(&cube(Vec3::new(-0.03, -0.03, -0.03), Vec3::new(0.03, 0.03, 0.03))).unwrap(),
            Vec3::new(0.001, 0.0, 0.0),
            w,
        )
        .unwrap(),
    ];
    for (wall, name) in walls.into_iter().zip(["box", "cylinder", "mesh cube"]) {
        let mut sim = Simulation::new(
            t.clone(),
            SimOptions {
                time_step: TimeStep::Fixed(2e-5),
                ..no_gravity()
            },
        )
        .unwrap();
        // A loose gas of spheres with pseudo-random velocities, some pairwise contacts.
        let mut k = 0u32;
        for i in 0..4 {
            for j in 0..4 {
                for l in 0..4 {
                    let h =
                        |s: u32| ((k.wrapping_mul(2654435761).wrapping_add(s * 40503)) % 1000) as f64 / 1000.0 - 0.5;
                    let x = Vec3::new(i as f64 - 1.5, j as f64 - 1.5, l as f64 - 1.5) * 0.012;
                    sim.add_particle(
                        ParticleSpec::new(x, 3e-3, p)
                            .with_velocity(Vec3::new(h(1), h(2), h(3)) * 0.6)
                            .with_angular_velocity(Vec3::new(h(4), h(5), h(6)) * 50.0),
                    )
                    .unwrap();
                    k += 1;
                }
            }
        }
        let wi = sim
            .add_wall(
                wall.with_velocity(Vec3::new(0.02, -0.01, 0.03))
                    .with_angular_velocity(Vec3::new(1.0, 2.0, -3.0)),
            )
            .unwrap();
        let mut max_err: f64 = 0.0;
        let mut touched = 0;
        for _ in 0..3000 {
            sim.step().unwrap();
            let wl = &sim.walls()[wi];
            let ps = sim.particles();
            let (mut f, mut tq) = (Vec3::ZERO, Vec3::ZERO);
            for i in 0..ps.len() {
                f += ps.forces()[i];
                tq += ps.torques()[i] + (ps.positions()[i] - wl.origin()).cross(ps.forces()[i]);
            }
            let scale = wl.force().norm().max(1e-30);
            if wl.force().norm() > 0.0 {
                touched += 1;
                max_err = max_err
                    .max((wl.force() + f).norm() / scale)
                    .max((wl.torque() + tq).norm() / (scale * 0.03));
            }
        }
        eprintln!("{name}: {touched} steps with wall contact, max relative imbalance {max_err:e}");
        assert!(touched > 100, "{name}: {touched}");
        assert!(max_err < 1e-9, "{name}: {max_err}");
    }
}

#[test]
fn walls_use_the_plane_contact_law_including_jkr() {
    // Same particle at the same gap/overlap against the analytic plane, a box floor, a 2-triangle
    // mesh and a wide cylinder's inside: identical force (JKR attraction across a gap included).
    let (soil, steel) = (
        Material::new("soil", 1e7, 0.3, 2500.0),
        Material::new("steel", 7.9e10, 0.3, 7800.0),
    );
    let (t, p, w) = table(soil, steel, Interaction::new(0.5, 0.5, 0.0).with_surface_energy(2.0));
    let r: f64 = 1e-3;
    let cutoff = t.pair(p, w).unwrap().jkr_cutoff(r);
    assert!(cutoff < 0.0);
    let square = [
        [
            Vec3::new(-0.1, -0.1, 0.0),
            Vec3::new(0.1, -0.1, 0.0),
            Vec3::new(0.1, 0.1, 0.0),
        ],
        [
            Vec3::new(-0.1, -0.1, 0.0),
            Vec3::new(0.1, 0.1, 0.0),
            Vec3::new(-0.1, 0.1, 0.0),
        ],
    ];
    for d in [0.5 * cutoff, 0.0, 1e-7, 3e-6] {
        let force = |wall: Option<Wall>| {
            let mut sim = Simulation::new(t.clone(), no_gravity()).unwrap();
            sim.add_particle(ParticleSpec::new(Vec3::new(0.01, 0.02, r - d), r, p))
                .unwrap();
            match wall {
                Some(wl) => {
                    sim.add_wall(wl).unwrap();
                }
                None => {
                    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), w).unwrap())
                        .unwrap();
                }
            }
            sim.time_step().unwrap();
            sim.particles().forces()[0]
        };
        let plane = force(None);
        assert!(plane.norm() > 0.0, "{d}");
        let rc = 10.0;
        let others = [
            Wall::inside_box(Vec3::new(-0.1, -0.1, 0.0), Vec3::new(0.1, 0.1, 0.1), w).unwrap(),
            Wall::mesh(Mesh::new(&square).unwrap(), Vec3::ZERO, w).unwrap(),
            // Axis along y through (0.01, ·, rc): the lowest line of the tube is z = 0 under the particle.
            Wall::cylinder(
                Vec3::new(0.01, -0.1, rc),
                Vec3::new(0.0, 1.0, 0.0),
                rc,
                0.2,
                CylinderSide::Inside,
                w,
            )
            .unwrap(),
        ];
        for wl in others {
            let f = force(Some(wl));
            assert!((f - plane).norm() <= 1e-9 * plane.norm(), "δ = {d}: {f:?} vs {plane:?}");
        }
    }
    // Facet forces have their length before the first evaluation.
    let m = Wall::mesh(Mesh::new(&square).unwrap(), Vec3::ZERO, w)
        .unwrap()
        .with_facet_forces();
    assert_eq!(m.facet_forces().map(|f| f.len()), Some(2));
}

#[test]
fn sphere_on_the_seventieth_plane_carries_its_weight() {
    // Beyond 64 planes the plane pass visits every plane instead of the near ones it flagged.
    let r = 5e-3;
    let (t, p, w, _) = soil();
    for count in [5usize, 70] {
        let mut sim = Simulation::new(t.clone(), SimOptions::default()).unwrap();
        sim.add_particle(ParticleSpec::new(Vec3::new(0.0, 0.0, r + 1e-4), r, p))
            .unwrap();
        // Far planes below the floor, the floor last.
        for k in 1..count {
            let z = -(k as f64);
            sim.add_plane(Plane::new(Vec3::new(0.0, 0.0, z), Vec3::new(0.0, 0.0, 1.0), w).unwrap())
                .unwrap();
        }
        sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), w).unwrap())
            .unwrap();
        let dt = sim.time_step().unwrap();
        sim.run((0.5 / dt) as u64).unwrap();
        let mg = mass(r) * 9.81;
        let f = sim.planes()[count - 1].force();
        assert!(rel(-f.z, mg) < 1e-6, "{count} planes: {f:?} vs {mg}");
        assert!(sim.planes()[..count - 1].iter().all(|q| q.force() == Vec3::ZERO));
    }
}
