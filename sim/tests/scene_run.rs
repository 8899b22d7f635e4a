//! Running scenes with walls and outputs: a moving box wall and an STL mesh load the HDF5 series,
//! the VTK files are well-formed XML with the right point counts, and a run restarted from a
//! checkpoint ends bit for bit where the uninterrupted run ends.

mod output_common;

use std::path::{Path, PathBuf};

use output_common::{open_h5, run_python, temp_dir};
use shovel_sim::output::checkpoint_bytes;
use shovel_sim::scene::{RunOptions, Scene};
use shovel_sim::stl::write_binary_stl;
use shovel_sim::*;

/// About 150 spheres (R = 0.5 mm) thrown down onto the floor of a steel box that slides along x, with a
/// two-triangle plate (STL in mm) sweeping through them against the motion of the box.
const SCENE: &str = r#"
[time]
dt = 2.0e-5
end_time = 0.006
output_interval = 0.001

[[material]]
name = "sand"
shear_modulus = 1.0e6
poisson = 0.3
density = 2600.0

[[material]]
name = "steel"
shear_modulus = 7.9e10
poisson = 0.3
density = 7800.0

[[interaction]]
a = "sand"
b = "sand"
restitution = 0.4
static_friction = 0.5
rolling_friction = 0.05
cohesion_energy_density = 5000.0

[[interaction]]
a = "sand"
b = "steel"
restitution = 0.4
static_friction = 0.4

[[interaction]]
a = "steel"
b = "steel"
restitution = 0.5
static_friction = 0.3

[[particles]]
material = "sand"
[particles.generate]
region = { box = { min = [0.0005, 0.0, 0.0], max = [0.01, 0.008, 0.004] } }
radius = { constant = 5.0e-4 }
solid_fraction = 0.25
seed = 5
velocity = [0.0, 0.0, -0.3]

[[wall]]
material = "steel"
box = { min = [-0.001, -0.0005, -0.0002], max = [0.0105, 0.0085, 0.02], open = ["z_max"] }
velocity = [0.02, 0.0, 0.0]
record_facets = true

[[wall]]
material = "steel"
mesh = { stl = "plate.stl", scale = 1.0e-3, translate = [0.0, 0.0, 0.0], pivot = [0.009, 0.004, 0.001] }
velocity = [-0.3, 0.0, 0.0]
angular_velocity = [0.0, 0.0, 0.5]
record_facets = true

[contact]
rolling = "epsd"
rolling_viscous_damping = 0.2

[numerics]
neighbour_skin = 1.0e-4
threads = 1

[output]
vtk = "vtk"
hdf5 = "series.h5"
checkpoint = "state.ckpt"
checkpoint_interval = 0.002
"#;

/// Writes the scene (with `from` replaced by `to`) and its plate STL into `dir`.
fn write_scene(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    assert!(from.is_empty() || SCENE.matches(from).count() == 1, "{from}");
    // A vertical plate at x = 9 mm across the box, from 0.2 to 2.2 mm above the floor (mm).
    let (a, b, c, d) = (
        Vec3::new(9.0, 1.0, 0.2),
        Vec3::new(9.0, 7.0, 0.2),
        Vec3::new(9.0, 7.0, 2.2),
        Vec3::new(9.0, 1.0, 2.2),
    );
    std::fs::write(dir.join("plate.stl"), write_binary_stl(&[[a, b, c], [a, c, d]])).unwrap();
    let path = dir.join(name);
    let text = if from.is_empty() {
        SCENE.to_string()
    } else {
        SCENE.replace(from, to)
    };
    std::fs::write(&path, text).unwrap();
    path
}

fn bits(v: &[Vec3]) -> Vec<[u64; 3]> {
    v.iter()
        .map(|v| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()])
        .collect()
}

#[test]
fn walls_and_mesh_load_the_hdf5_series_and_vtk_is_well_formed() {
    let dir = temp_dir("scene-run-outputs");
    let path = write_scene(&dir, "scene.toml", "", "");
    let scene = Scene::load(&path).unwrap();
    let (sim, report) = scene.run(&RunOptions::default()).unwrap();
    // 0.006 s in outputs every 0.001 s: the initial state and 6 more (the end is on the grid).
    assert_eq!(report.hdf5_rows, 7, "{report:?}");
    assert_eq!(report.vtk_frames, 7);
    // Checkpoints at 2, 4 and 6 ms; the end coincides with the last.
    assert_eq!(report.checkpoints, 3);
    assert!(dir.join("state.ckpt").exists());
    let n = sim.particles().len();
    assert!((100..400).contains(&n), "{n} particles");

    // The series read back with the hdf5 crate: both walls carried load, and it is the load the
    // simulation ended with.
    let f = open_h5(dir.join("series.h5"));
    let time: Vec<f64> = f.dataset("time").unwrap().read_raw().unwrap();
    assert_eq!(time.len(), 7);
    assert_eq!(time[0], 0.0);
    assert!((time[6] - 0.006).abs() < 1e-4, "{time:?}");
    for (k, kind) in [(0, "inside_box"), (1, "mesh")] {
        let g = f.group(&format!("geometry/wall_{k}")).unwrap();
        let kind_attr: hdf5::types::VarLenUnicode = g.attr("kind").unwrap().read_scalar().unwrap();
        assert_eq!(kind_attr.as_str(), kind);
        let force = g.dataset("force").unwrap().read_2d::<f64>().unwrap();
        assert_eq!(force.shape(), [7, 3]);
        let peak = force.rows().into_iter().map(|r| r.dot(&r).sqrt()).fold(0.0, f64::max);
        assert!(peak > 0.0, "wall {k} never loaded");
        let last = sim.walls()[k].force();
        assert_eq!([force[[6, 0]], force[[6, 1]], force[[6, 2]]], [last.x, last.y, last.z]);
        // Per-facet forces add up to the wall's force in every row (6 box faces, 2 triangles).
        let facets = g.dataset("facet_force").unwrap().read_dyn::<f64>().unwrap();
        let nf = if k == 0 { 6 } else { 2 };
        assert_eq!(facets.shape(), [7, nf, 3]);
        for r in 0..7 {
            for c in 0..3 {
                let sum: f64 = (0..nf).map(|j| facets[[r, j, c]]).sum();
                let tol = 1e-12 * force.row(r).iter().map(|x| x.abs()).sum::<f64>() + 1e-300;
                assert!(
                    (sum - force[[r, c]]).abs() <= tol,
                    "row {r}: {sum} vs {}",
                    force[[r, c]]
                );
            }
        }
    }
    // The box moved 0.02 m/s × 6 ms along x.
    let origin = f.dataset("geometry/wall_0/origin").unwrap().read_2d::<f64>().unwrap();
    assert!((origin[[6, 0]] - origin[[0, 0]] - 0.02 * time[6]).abs() < 1e-12);

    // VTK: every frame is XML with one point per particle; the .pvd lists particles and both walls.
    let pvd = dir.join("vtk/scene.pvd");
    let counts: Vec<u64> = f.dataset("particle_count").unwrap().read_raw().unwrap();
    let out = run_python(
        r#"
import sys, os, xml.etree.ElementTree as ET
pvd = sys.argv[1]
root = ET.parse(pvd).getroot()
for ds in root.iter("DataSet"):
    path = os.path.join(os.path.dirname(pvd), ds.get("file"))
    raw = open(path, "rb").read()
    head = raw[: raw.index(b"<AppendedData")]
    # The appended block is binary: parse the XML up to it, closed as the file closes it.
    doc = ET.fromstring(head + b'<AppendedData encoding="raw"/></VTKFile>')
    piece = doc.find("PolyData/Piece")
    print(ds.get("part"), ds.get("timestep"), piece.get("NumberOfPoints"), piece.get("NumberOfPolys") or "0")
"#,
        &[&pvd],
    );
    let rows: Vec<Vec<&str>> = out.lines().map(|l| l.split(' ').collect()).collect();
    assert_eq!(rows.len(), 3 * 7, "{out}");
    for (frame, chunk) in rows.chunks(3).enumerate() {
        assert_eq!(chunk[0][0], "0");
        assert_eq!(chunk[0][2], counts[frame].to_string(), "frame {frame}");
        // The box without its lid: 5 faces × 2 triangles × 3 unshared vertices.
        assert_eq!((chunk[1][0], chunk[1][2], chunk[1][3]), ("1", "30", "10"));
        // The plate: 4 shared vertices, 2 triangles.
        assert_eq!((chunk[2][0], chunk[2][2], chunk[2][3]), ("2", "4", "2"));
        let t: f64 = chunk[0][1].parse().unwrap();
        assert_eq!(t, time[frame]);
    }
    // Every file in the report exists, and the report names the series and the checkpoint.
    for p in &report.files {
        assert!(p.exists(), "{}", p.display());
    }
    assert!(report.files.contains(&dir.join("series.h5")));
    assert!(report.files.contains(&dir.join("state.ckpt")));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn restart_from_a_checkpoint_ends_bit_for_bit_where_the_full_run_ends() {
    let dir = temp_dir("scene-run-restart");
    let scene = Scene::load(write_scene(&dir, "scene.toml", "", "")).unwrap();
    let out_full = dir.join("full");
    let (a, _) = scene
        .run(&RunOptions {
            out_dir: Some(out_full.clone()),
            restart: None,
        })
        .unwrap();
    assert_eq!(a.step_count(), 300);

    // The same scene run part way and abandoned (as a crash would) after its checkpoint at step
    // 100 (2 ms), then continued from that checkpoint into the same directory.
    let out_part = dir.join("part");
    let opts = RunOptions {
        out_dir: Some(out_part.clone()),
        restart: None,
    };
    let mut r = scene.runner(&opts).unwrap();
    for _ in 0..130 {
        r.step().unwrap();
    }
    drop(r);
    let ckpt = out_part.join("state.ckpt");
    let (b, rep_rest) = scene
        .run(&RunOptions {
            out_dir: Some(out_part.clone()),
            restart: Some(ckpt.clone()),
        })
        .unwrap();
    assert_eq!(b.step_count(), 300);
    let (p, q) = (a.particles(), b.particles());
    assert!(!p.is_empty());
    assert_eq!(p.ids(), q.ids());
    assert_eq!(bits(p.positions()), bits(q.positions()));
    assert_eq!(bits(p.velocities()), bits(q.velocities()));
    assert_eq!(bits(p.angular_velocities()), bits(q.angular_velocities()));
    assert_eq!(a.walls(), b.walls());
    // The whole state, contact history included, and the final checkpoints on disk.
    assert_eq!(checkpoint_bytes(&a), checkpoint_bytes(&b));
    assert_eq!(
        std::fs::read(out_full.join("state.ckpt")).unwrap(),
        std::fs::read(&ckpt).unwrap()
    );

    // The continued series is its own file with the rows after the checkpoint (steps 150, 200,
    // 250, 300), equal to the full run's rows 3..7.
    assert_eq!(rep_rest.hdf5_rows, 4);
    let series = out_part.join("series-from-step-100.h5");
    assert!(rep_rest.files.contains(&series), "{:?}", rep_rest.files);
    let rest = open_h5(&series);
    let whole = open_h5(out_full.join("series.h5"));
    let steps_rest: Vec<u64> = rest.dataset("step").unwrap().read_raw().unwrap();
    let steps_whole: Vec<u64> = whole.dataset("step").unwrap().read_raw().unwrap();
    assert_eq!(steps_rest, [150, 200, 250, 300]);
    assert_eq!(steps_rest[..], steps_whole[3..]);
    for name in [
        "geometry/wall_0/force",
        "geometry/wall_1/force",
        "geometry/wall_1/torque",
    ] {
        let fr = rest.dataset(name).unwrap().read_2d::<f64>().unwrap();
        let fw = whole.dataset(name).unwrap().read_2d::<f64>().unwrap();
        assert_eq!(fr.nrows(), 4);
        for r in 0..4 {
            assert_eq!(fr.row(r), fw.row(r + 3), "{name} row {r}");
        }
    }
    // The .pvd kept the abandoned run's entries up to the checkpoint and continued: the same
    // collection as the uninterrupted run's.
    assert_eq!(
        std::fs::read_to_string(out_part.join("vtk/scene.pvd")).unwrap(),
        std::fs::read_to_string(out_full.join("vtk/scene.pvd")).unwrap()
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn restart_refuses_a_checkpoint_of_another_scene() {
    let dir = temp_dir("scene-run-mismatch");
    let a = Scene::load(write_scene(&dir, "a.toml", "end_time = 0.006", "end_time = 0.0002")).unwrap();
    a.run(&RunOptions::default()).unwrap();
    // A different restitution is a different configuration.
    let b = Scene::load(write_scene(&dir, "b.toml", "restitution = 0.5", "restitution = 0.6")).unwrap();
    let opts = RunOptions {
        out_dir: None,
        restart: Some(dir.join("state.ckpt")),
    };
    let Err(e) = b.run(&opts) else {
        panic!("restored into another configuration")
    };
    let msg = e.to_string();
    assert!(msg.contains("state.ckpt") && msg.contains("different"), "{msg}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn example_blade_scene_builds_with_its_walls() {
    let scene = Scene::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/blade.toml")).unwrap();
    // Building settles the bed for 30 ms; only check the geometry here.
    let sim = scene.build_for_restart().unwrap();
    assert_eq!(sim.walls().len(), 2);
    let Shape::Mesh(m) = sim.walls()[1].shape() else {
        panic!("wall 1 is not a mesh")
    };
    assert_eq!(m.len(), 2);
    // blade.stl in mm, scaled by 1e-3 and moved 5 mm back: x from -6 to -3 mm.
    let (lo, hi) = m.bounds();
    assert!(
        (lo.x + 6e-3).abs() < 1e-12 && (hi.x + 3e-3).abs() < 1e-12,
        "{lo:?} {hi:?}"
    );
    assert!((lo.z - 1e-3).abs() < 1e-12 && (hi.z - 6e-3).abs() < 1e-12);
    assert_eq!(sim.walls()[1].velocity, Vec3::new(0.1, 0.0, 0.0));
    assert_eq!(
        sim.options().contact.rolling,
        RollingModel::Epsd { viscous_damping: 0.3 }
    );
    let sand = sim.materials().id_of("sand").unwrap();
    assert_eq!(
        sim.materials().interaction(sand, sand).unwrap().cohesion_energy_density,
        2000.0
    );
}
