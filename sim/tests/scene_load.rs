//! Scene files: a scene builds the simulation it describes; every error names file, line and
//! field; the example scenes run.

use shovel_sim::scene::{example_scene, Scene};
use shovel_sim::*;

const SCENE: &str = r#"
gravity = [0.0, 0.0, -9.0]

[time]
dt = 1e-6
end_time = 0.001
output_interval = 1e-4

[[material]]
name = "clay"
shear_modulus = 2e7
poisson = 0.35
density = 1800.0

[[material]]
name = "steel"
shear_modulus = 7.9e10
poisson = 0.3
density = 7800.0

[[interaction]]
a = "clay"
b = "clay"
restitution = 0.4
static_friction = 0.6
rolling_friction = 0.1
surface_energy = 0.5
[interaction.bond]
normal_stiffness = 1e10
shear_stiffness = 5e9
critical_normal_stress = 2e6
critical_shear_stress = 3e6
disk_radius_scale = 0.8
contact_radius = 1.2e-3
formation_time = 0.0

[[interaction]]
a = "steel"
b = "clay"
restitution = 0.5
static_friction = 0.3
cohesion_energy_density = 100.0

[[particles]]
material = "clay"
list = [
  { position = [0.0, 0.0, 0.002], radius = 1e-3 },
  { position = [0.002, 0.0, 0.002], radius = 1e-3, velocity = [0.1, 0.0, 0.0] },
  { position = [0.0, 0.004, 0.002], radius = 5e-4, fixed = true },
]

[[particles]]
material = "clay"
[particles.generate]
region = { box = { min = [0.01, 0.01, 0.0], max = [0.02, 0.02, 0.01] } }
radius = { constant = 5e-4 }
bulk_density = 540.0
seed = 3

[[plane]]
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 2.0]
material = "steel"
velocity = [0.0, 0.0, 0.01]

[[wall]]
material = "steel"
box = { min = [-0.01, -0.01, 0.0], max = [0.03, 0.03, 0.03], open = ["z_max", "x_min"] }
velocity = [0.001, 0.0, 0.0]
record_facets = true

[[wall]]
material = "steel"
cylinder = { base = [0.0, 0.0, -0.01], axis = [0.0, 0.0, 2.0], radius = 0.05, height = 0.04, side = "inside" }
angular_velocity = [0.0, 0.0, 1.0]

[contact]
rolling = "epsd"
rolling_viscous_damping = 0.3
sliding = "dem_engine"
history = "project"
clip_attractive_normal = true

[numerics]
neighbour_skin = 2e-4
threads = 1
sort_every = 500

[output]
vtk = "vtk"
hdf5 = "out.h5"
checkpoint = "state.ckpt"
checkpoint_interval = 5e-4
"#;

#[test]
fn scene_builds_the_described_simulation() {
    let scene = Scene::parse(SCENE, "t.toml").unwrap();
    assert_eq!(scene.end_time(), 0.001);
    assert_eq!(scene.output_interval(), Some(1e-4));
    let (mut sim, rep) = scene.build_with_report().unwrap();
    assert_eq!(sim.time_step().unwrap(), 1e-6);
    assert_eq!(sim.options().gravity, Vec3::new(0.0, 0.0, -9.0));
    let m = sim.materials();
    assert_eq!(m.len(), 2);
    let clay = m.id_of("clay").unwrap();
    let steel = m.id_of("steel").unwrap();
    let c = m.material(clay).unwrap();
    assert_eq!((c.shear_modulus, c.poisson_ratio, c.density), (2e7, 0.35, 1800.0));
    let it = m.interaction(clay, clay).unwrap();
    assert_eq!(*it, Interaction::new(0.4, 0.6, 0.1).with_surface_energy(0.5));
    let it = m.interaction(clay, steel).unwrap();
    assert_eq!(*it, Interaction::new(0.5, 0.3, 0.0).with_cohesion_energy_density(100.0));
    let b = m.bond(clay, clay).unwrap();
    assert_eq!(b.normal_stiffness, 1e10);
    assert_eq!(b.shear_stiffness, 5e9);
    assert_eq!(b.critical_normal_stress, 2e6);
    assert_eq!(b.critical_shear_stress, 3e6);
    assert_eq!(b.disk_radius, BondDiskRadius::Scale(0.8));
    assert_eq!(b.contact_radius, BondContactRadius::Absolute(1.2e-3));
    assert!(m.bond(clay, steel).is_none());
    // Generated: bulk density 540 of 1800 kg/m³ particles is φ = 0.3 of the 1e-6 m³ box.
    assert_eq!(rep.fills.len(), 1);
    let gen = rep.fills[0].inserted;
    let expect = (0.3 * 1e-6 / (4.0 / 3.0 * std::f64::consts::PI * 5e-4f64.powi(3))).round() as usize;
    assert!(gen.abs_diff(expect) <= 1, "{gen} vs {expect}");
    let p = sim.particles();
    assert_eq!(p.len(), 3 + gen);
    assert_eq!(p.velocities()[1], Vec3::new(0.1, 0.0, 0.0));
    assert_eq!(p.inv_masses()[2], 0.0, "fixed particle");
    assert_eq!(p.radii()[2], 5e-4);
    let w = &sim.planes()[0];
    assert_eq!(w.normal(), Vec3::new(0.0, 0.0, 1.0));
    assert_eq!(w.velocity, Vec3::new(0.0, 0.0, 0.01));
    assert_eq!(w.material, steel);
    // Walls: a box open at the top and at x_min, moving and recording its 6 faces; a tube.
    let walls = sim.walls();
    assert_eq!(walls.len(), 2);
    match walls[0].shape() {
        Shape::InsideBox { half, open } => {
            assert_eq!(*half, Vec3::new(0.02, 0.02, 0.015));
            assert_eq!(*open, [true, false, false, false, false, true]);
        }
        s => panic!("wall 0 is {s:?}"),
    }
    assert_eq!(walls[0].origin(), Vec3::new(0.01, 0.01, 0.015));
    assert_eq!(walls[0].velocity, Vec3::new(0.001, 0.0, 0.0));
    assert_eq!(walls[0].facet_forces().map(<[Vec3]>::len), Some(6));
    match walls[1].shape() {
        Shape::Cylinder { radius, height, side } => {
            assert_eq!((*radius, *height, *side), (0.05, 0.04, CylinderSide::Inside));
        }
        s => panic!("wall 1 is {s:?}"),
    }
    assert_eq!(walls[1].origin(), Vec3::new(0.0, 0.0, -0.01));
    assert_eq!(walls[1].axes()[2], Vec3::new(0.0, 0.0, 1.0));
    assert_eq!(walls[1].angular_velocity, Vec3::new(0.0, 0.0, 1.0));
    assert!(walls[1].facet_forces().is_none());
    assert_eq!((walls[0].material, walls[1].material), (steel, steel));
    // [contact] and [numerics].
    let o = sim.options();
    assert_eq!(
        o.contact,
        ContactOptions {
            clip_attractive_normal: true,
            sliding: SlidingConvention::DemEngine,
            history: HistoryUpdate::Project,
            rolling: RollingModel::Epsd { viscous_damping: 0.3 },
        }
    );
    assert_eq!((o.neighbour_skin, o.threads, o.sort_every), (Some(2e-4), 1, 500));
    // The first two clay particles touch: bonded at formation, disk radius 0.8 × 1 mm.
    sim.step().unwrap();
    let b = sim.bonds().iter().find(|b| b.ids() == (0, 1)).expect("bond 0-1");
    assert!((b.disk_radius() - 0.8e-3).abs() < 1e-15);
    // Particle 2 (R = 0.5 mm, 4 mm from 0) is beyond the 2 × 1.2 mm contact reach.
    assert!(sim.bonds().iter().all(|b| b.ids().0 != 2 && b.ids().1 != 2));
}

/// Replaces `from` by `to` in the test scene (which must contain it once) and returns the error.
fn err_with(from: &str, to: &str) -> (String, usize, String) {
    assert_eq!(SCENE.matches(from).count(), 1, "{from}");
    let text = SCENE.replace(from, to);
    let e = match Scene::parse(&text, "bad.toml") {
        Err(e) => e,
        Ok(s) => s.build().expect_err("scene should fail"),
    };
    let msg = e.to_string();
    assert!(msg.starts_with("bad.toml:"), "{msg}");
    // The reported line holds the changed text.
    let line = e.line.expect("line");
    let at = text.lines().nth(line - 1).unwrap_or("");
    assert!(
        at.contains(to.lines().next().unwrap_or(to).trim()),
        "line {line} is `{at}`, expected `{to}` ({msg})"
    );
    (e.field.clone(), line, msg)
}

#[test]
fn errors_name_file_line_and_field() {
    let (f, _, m) = err_with("poisson = 0.35", "poisson = 0.7");
    assert_eq!(f, "material[0].poisson", "{m}");
    assert!(m.contains("(-1, 0.5)"), "{m}");
    let (f, _, m) = err_with("shear_modulus = 2e7", "shear_modulus = -2e7");
    assert_eq!(f, "material[0].shear_modulus", "{m}");
    let (f, _, m) = err_with("restitution = 0.5", "restitution = 1.5");
    assert_eq!(f, "interaction[1].restitution", "{m}");
    let (f, _, m) = err_with("static_friction = 0.6", "static_friction = -0.6");
    assert_eq!(f, "interaction[0].static_friction", "{m}");
    let (f, _, m) = err_with("critical_shear_stress = 3e6", "critical_shear_stress = 0.0");
    assert_eq!(f, "interaction[0].critical_shear_stress", "{m}");
    let (f, _, m) = err_with("disk_radius_scale = 0.8", "disk_radius_scale = -0.8");
    assert_eq!(f, "interaction[0].disk_radius_scale", "{m}");
    let (f, _, m) = err_with("b = \"clay\"\nrestitution = 0.5", "b = \"mud\"\nrestitution = 0.5");
    assert_eq!(f, "interaction[1].b", "{m}");
    assert!(m.contains("unknown material \"mud\""), "{m}");
    let (f, _, m) = err_with("material = \"steel\"\nvelocity", "material = \"iron\"\nvelocity");
    assert_eq!(f, "plane[0].material", "{m}");
    let (f, _, m) = err_with("bulk_density = 540.0", "bulk_density = 5400.0");
    assert_eq!(f, "particles[1].bulk_density", "{m}");
    let (f, _, m) = err_with("radius = { constant = 5e-4 }", "radius = { constant = -5e-4 }");
    assert_eq!(f, "particles[1].radius.value", "{m}");
    let (f, _, m) = err_with("radius = 5e-4, fixed", "radius = 0.0, fixed");
    assert_eq!(f, "particles[0].list[2].radius", "{m}");
    let (f, _, m) = err_with("normal = [0.0, 0.0, 2.0]", "normal = [0.0, 0.0, 0.0]");
    assert_eq!(f, "plane[0].normal", "{m}");
    // The stability check: dt far above the Rayleigh time, unless forced.
    let (f, _, m) = err_with("dt = 1e-6", "dt = 1e-3");
    assert_eq!(f, "time.dt", "{m}");
    assert!(m.contains("stability limit"), "{m}");
    let mut s = Scene::parse(&SCENE.replace("dt = 1e-6", "dt = 1e-3"), "t.toml").unwrap();
    s.allow_large_time_step = true;
    assert!(s.build().is_ok());
    let (f, _, m) = err_with("end_time = 0.001", "end_time = -1.0");
    assert_eq!(f, "time.end_time", "{m}");
    let (f, _, m) = err_with("normal_stiffness = 1e10", "normal_stifness = 1e10");
    assert_eq!(f, "interaction[0].bond.normal_stifness", "{m}");
    let (f, _, m) = err_with("dt = 1e-6", "dt = \"small\"");
    assert_eq!(f, "time.dt", "{m}");
    // Parse errors from serde/toml: unknown key, wrong type.
    let (f, _, m) = err_with("density = 1800.0", "densty = 1800.0");
    assert_eq!(f, "material[0].densty", "{m}");
    assert!(m.contains("unknown field"), "{m}");
    let (f, _, m) = err_with("seed = 3", "seed = \"three\"");
    assert_eq!(f, "particles[1].generate.seed", "{m}");
    let (f, _, m) = err_with("region = { box", "region = { sphere");
    assert_eq!(f, "particles[1].generate.region", "{m}");
    // Cohesion.
    let (f, _, m) = err_with("cohesion_energy_density = 100.0", "cohesion_energy_density = -100.0");
    assert_eq!(f, "interaction[1].cohesion_energy_density", "{m}");
    // Absurd sizes are refused before anything is allocated or looped on.
    let (f, _, m) = err_with("seed = 3", "layers = 1000000000000000000\nseed = 3");
    assert_eq!(f, "particles[1].generate.layers", "{m}");
    // A NaN or inverted domain would remove every particle without a word.
    for bad in ["[nan, 1.0, 1.0]", "[-1.0, 1.0, 1.0]"] {
        let (f, _, m) = err_with(
            "gravity = [0.0, 0.0, -9.0]",
            &format!("domain = {{ min = [0.0, 0.0, 0.0], max = {bad} }}\ngravity = [0.0, 0.0, -9.0]"),
        );
        assert_eq!(f, "domain", "{m}");
    }
}

#[test]
fn an_end_time_beyond_any_step_count_is_named_not_overflowed() {
    let s = Scene::parse(&SCENE.replace("end_time = 0.001", "end_time = 1e300"), "far.toml").unwrap();
    let e = match s.runner(&shovel_sim::scene::RunOptions::default()) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a run of 1e306 steps should be refused"),
    };
    assert!(
        e.contains("far.toml") && e.contains("time.end_time") && e.contains("steps"),
        "{e}"
    );
}

#[test]
fn wall_errors_name_file_line_and_field() {
    let (f, _, m) = err_with("box = { min = [-0.01, -0.01, 0.0]", "box = { min = [0.04, -0.01, 0.0]");
    assert_eq!(f, "wall[0].box", "{m}");
    assert!(m.contains("> 0 along every axis"), "{m}");
    let (f, _, m) = err_with("open = [\"z_max\", \"x_min\"]", "open = [\"z_max\", \"top\"]");
    assert_eq!(f, "wall[0].box.open", "{m}");
    assert!(m.contains("unknown value \"top\"") && m.contains("\"z_max\""), "{m}");
    let (f, _, m) = err_with(
        "box = { min = [-0.01, -0.01, 0.0], max = [0.03, 0.03, 0.03], open = [\"z_max\", \"x_min\"] }",
        "mesh = { stl = \"no-such-blade.stl\", scale = 1e-3 }",
    );
    assert_eq!(f, "wall[0].mesh.stl", "{m}");
    assert!(m.contains("no-such-blade.stl"), "{m}");
    let text = SCENE.replace(
        "box = { min = [-0.01, -0.01, 0.0], max = [0.03, 0.03, 0.03], open = [\"z_max\", \"x_min\"] }",
        "mesh = { stl = \"x.stl\", scale = 0.0 }",
    );
    let e = Scene::parse(&text, "t.toml").unwrap().build().unwrap_err();
    assert_eq!(e.field, "wall[0].mesh.scale", "{e}");
    let line = text.lines().position(|l| l.starts_with("mesh = ")).unwrap() + 1;
    assert_eq!(e.line, Some(line), "{e}");
    let (f, _, m) = err_with("radius = 0.05", "radius = -0.05");
    assert_eq!(f, "wall[1].cylinder.radius", "{m}");
    let (f, _, m) = err_with("axis = [0.0, 0.0, 2.0]", "axis = [0.0, 0.0, 0.0]");
    assert_eq!(f, "wall[1].cylinder.axis", "{m}");
    let (f, _, m) = err_with("side = \"inside\"", "side = \"within\"");
    assert_eq!(f, "wall[1].cylinder.side", "{m}");
    assert!(m.contains("\"outside\""), "{m}");
    let (f, _, m) = err_with("material = \"steel\"\nbox", "material = \"iron\"\nbox");
    assert_eq!(f, "wall[0].material", "{m}");
    let (f, _, m) = err_with("record_facets = true", "record_facet = true");
    assert_eq!(f, "wall[0].record_facet", "{m}");
    assert!(m.contains("unknown field"), "{m}");
    let (f, _, m) = err_with("angular_velocity = [0.0, 0.0, 1.0]", "angular_velocity = [0.0, 0.0]");
    assert_eq!(f, "wall[1].angular_velocity", "{m}");
    // No shape, or two: the error points at the wall.
    let text = SCENE.replace(
        "record_facets = true",
        "record_facets = true\ncylinder = { base = [0.0, 0.0, 0.0], radius = 1.0, height = 1.0 }",
    );
    let e = Scene::parse(&text, "two.toml").unwrap().build().unwrap_err();
    assert_eq!(e.field, "wall[0].material", "{e}");
    assert!(e.to_string().contains("exactly one of box, cylinder or mesh"), "{e}");
    let line = text.lines().position(|l| l == "[[wall]]").unwrap() + 2;
    assert_eq!(e.line, Some(line), "{e}");
}

#[test]
fn contact_numerics_and_output_errors_name_file_line_and_field() {
    let (f, _, m) = err_with("rolling = \"epsd\"", "rolling = \"type_c\"");
    assert_eq!(f, "contact.rolling", "{m}");
    assert!(m.contains("\"constant_torque\", \"epsd\""), "{m}");
    let (f, _, m) = err_with("rolling_viscous_damping = 0.3", "rolling_viscous_damping = -0.3");
    assert_eq!(f, "contact.rolling_viscous_damping", "{m}");
    // The damping ratio of the EPSD model means nothing to the constant-torque one.
    let text = SCENE.replace("rolling = \"epsd\"", "rolling = \"constant_torque\"");
    let e = Scene::parse(&text, "t.toml").unwrap().build().unwrap_err();
    assert_eq!(e.field, "contact.rolling_viscous_damping", "{e}");
    let line = text
        .lines()
        .position(|l| l.starts_with("rolling_viscous_damping"))
        .unwrap()
        + 1;
    assert_eq!(e.line, Some(line), "{e}");
    let (f, _, m) = err_with("sliding = \"dem_engine\"", "sliding = \"chrono\"");
    assert_eq!(f, "contact.sliding", "{m}");
    let (f, _, m) = err_with("history = \"project\"", "history = \"keep\"");
    assert_eq!(f, "contact.history", "{m}");
    let (f, _, m) = err_with("clip_attractive_normal = true", "clip_attractive_normal = 1");
    assert_eq!(f, "contact.clip_attractive_normal", "{m}");
    let (f, _, m) = err_with("neighbour_skin = 2e-4", "neighbour_skin = -2e-4");
    assert_eq!(f, "numerics.neighbour_skin", "{m}");
    let (f, _, m) = err_with("threads = 1", "threads = -1");
    assert_eq!(f, "numerics.threads", "{m}");
    let (f, _, m) = err_with("checkpoint_interval = 5e-4", "checkpoint_interval = 0.0");
    assert_eq!(f, "output.checkpoint_interval", "{m}");
    let (f, _, m) = err_with("vtk = \"vtk\"", "vtk_dir = \"vtk\"");
    assert_eq!(f, "output.vtk_dir", "{m}");
    let (f, _, m) = err_with("checkpoint = \"state.ckpt\"\n", "checkpoints = \"state.ckpt\"\n");
    assert_eq!(f, "output.checkpoints", "{m}");
}

#[test]
fn missing_and_conflicting_fields() {
    let e = Scene::parse(&SCENE.replace("end_time = 0.001\n", ""), "x.toml").unwrap_err();
    assert!(e.to_string().contains("end_time"), "{e}");
    let e = Scene::parse(
        &SCENE.replace("dt = 1e-6", "dt = 1e-6\nrayleigh_fraction = 0.2"),
        "x.toml",
    )
    .unwrap()
    .build()
    .unwrap_err();
    assert_eq!(e.field, "time.rayleigh_fraction", "{e}");
    let e = Scene::parse(
        &SCENE.replace("bulk_density = 540.0", "bulk_density = 540.0\nsolid_fraction = 0.3"),
        "x.toml",
    )
    .unwrap()
    .build()
    .unwrap_err();
    assert_eq!(e.field, "particles[1].solid_fraction", "{e}");
    // No steel–clay interaction: the plane cannot touch the particles.
    let text = SCENE.replace("a = \"steel\"\nb = \"clay\"", "a = \"steel\"\nb = \"steel\"");
    let e = Scene::parse(&text, "x.toml").unwrap().build().unwrap_err();
    assert!(
        e.to_string().contains("no interaction defined between materials"),
        "{e}"
    );
    let e = Scene::load("/nonexistent/scene.toml").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/scene.toml"), "{e}");
}

fn run_to_end(name: &str) -> Simulation {
    let scene = Scene::load(example_scene(name)).unwrap();
    let mut sim = scene.build().unwrap();
    let dt = sim.time_step().unwrap();
    let n = ((scene.end_time() - sim.time()) / dt).ceil() as u64;
    sim.run(n).unwrap();
    assert!(sim.time() >= scene.end_time() - 1e-12);
    sim
}

#[test]
fn example_drop_scene_runs() {
    let sim = run_to_end("drop.toml");
    let p = sim.particles();
    assert_eq!(p.len(), 3);
    // Dropped from 10 mm with e ≤ 0.6: every bead is below its release height and above the floor.
    for (x, r) in p.positions().iter().zip(p.radii()) {
        assert!(x.z >= 0.9 * r && x.z < 0.011, "{x:?}");
    }
    // Far less energy than the potential energy released (m g h ≈ 1e-6 J per bead).
    assert!(sim.kinetic_energy() < 1e-6, "{}", sim.kinetic_energy());
}

#[test]
fn example_bed_scene_runs_and_settles() {
    let sim = run_to_end("bed.toml");
    let p = sim.particles();
    assert!(p.len() > 400, "{}", p.len());
    for x in p.positions() {
        assert!(x.z > 0.0 && x.x > 0.0 && x.x < 0.01 && x.y > 0.0 && x.y < 0.01, "{x:?}");
    }
    // Settled: mean speed well under the 0.1 m/s of a 0.5 mm fall.
    let v = p.velocities().iter().map(|v| v.norm()).sum::<f64>() / p.len() as f64;
    assert!(v < 0.02, "mean speed {v}");
}
