//! `shovel sim run` end to end: the outputs of a scene with a moving box wall and an STL mesh are
//! written where `--out` says and listed in the JSON summary, h5py reads the wall loads back,
//! `--restart` continues a checkpoint bit for bit, and scene errors name file, line and field.

use std::path::Path;

use shovel_tests::*;

/// About 100 spheres (R = 0.5 mm) thrown onto the floor of a steel box sliding along x, with a
/// plate mesh (ASCII STL in mm) sweeping through them.
const SCENE: &str = r#"
[time]
dt = 2.0e-5
end_time = 0.004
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
region = { box = { min = [0.0005, 0.0, 0.0], max = [0.01, 0.008, 0.003] } }
radius = { constant = 5.0e-4 }
solid_fraction = 0.25
seed = 9
velocity = [0.0, 0.0, -0.3]

[[wall]]
material = "steel"
box = { min = [-0.001, -0.0005, -0.0002], max = [0.0105, 0.0085, 0.02], open = ["z_max"] }
velocity = [0.02, 0.0, 0.0]

[[wall]]
material = "steel"
mesh = { stl = "plate.stl", scale = 1.0e-3 }
velocity = [-0.3, 0.0, 0.0]
record_facets = true

[contact]
rolling = "epsd"
rolling_viscous_damping = 0.2

[output]
vtk = "vtk"
hdf5 = "series.h5"
checkpoint = "state.ckpt"
checkpoint_interval = 0.001
"#;

/// A vertical plate at x = 9 mm, 0.2 to 2.2 mm above the floor (mm).
const PLATE: &str = "solid plate
facet normal 1 0 0
 outer loop
  vertex 9 1 0.2
  vertex 9 7 0.2
  vertex 9 7 2.2
 endloop
endfacet
facet normal 1 0 0
 outer loop
  vertex 9 1 0.2
  vertex 9 7 2.2
  vertex 9 1 2.2
 endloop
endfacet
endsolid plate
";

/// Writes `text` as `dir/name` with the plate STL beside it.
fn write_scene(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    std::fs::write(dir.join("plate.stl"), PLATE).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn outputs_go_to_out_and_are_listed_in_the_summary() {
    let dir = tempdir();
    let scene = write_scene(dir.path(), "scene.toml", SCENE);
    let out = dir.path().join("results");
    let o = ok(shovel().args(["sim", "run", "--json", "--out"]).arg(&out).arg(&scene));
    let j = json(&o);
    // 200 steps, outputs at 0, 50, .., 200.
    assert_eq!(j["steps"], 200);
    assert_eq!(j["hdf5_rows"], 5);
    assert_eq!(j["vtk_frames"], 5);
    assert_eq!(j["checkpoints"], 4);
    let files: Vec<String> = j["output_files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap().to_string())
        .collect();
    for f in &files {
        assert!(Path::new(f).starts_with(&out), "{f} outside --out");
        assert!(Path::new(f).exists(), "{f} listed but missing");
    }
    for name in [
        "series.h5",
        "state.ckpt",
        "vtk/scene.pvd",
        "vtk/particles_000000200.vtp",
        "vtk/wall0_000000200.vtp",
        "vtk/wall1_000000200.vtp",
    ] {
        let p = out.join(name).display().to_string();
        assert!(files.contains(&p), "{p} not in {files:?}");
    }
    // Nothing was written beside the scene.
    assert!(!dir.path().join("series.h5").exists());

    // h5py reads the series: both walls carried load, facet forces of the plate add up to its force.
    let script = r#"
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
n = len(f["time"])
box = np.linalg.norm(f["geometry/wall_0/force"][:], axis=1).max()
plate = f["geometry/wall_1/force"][:]
facets = f["geometry/wall_1/facet_force"][:]
err = np.abs(facets.sum(axis=1) - plate).max()
print(n, f["geometry/wall_0"].attrs["kind"], f["geometry/wall_1"].attrs["kind"], box > 0, np.linalg.norm(plate, axis=1).max() > 0, err <= 1e-12 * max(np.abs(plate).max(), 1e-300), f["time"].attrs["units"])
"#;
    let o = ok(python()
        .env("HDF5_USE_FILE_LOCKING", "FALSE")
        .args(["-c", script])
        .arg(out.join("series.h5")));
    let line = String::from_utf8(o.stdout).unwrap();
    assert_eq!(
        line.split_whitespace().collect::<Vec<_>>(),
        ["5", "inside_box", "mesh", "True", "True", "True", "s"],
        "{line}"
    );
}

#[test]
fn restart_continues_a_checkpoint_bit_for_bit() {
    let dir = tempdir();
    let full = write_scene(dir.path(), "scene.toml", SCENE);
    // The uninterrupted run.
    let out_full = dir.path().join("full");
    let a = json(&ok(shovel()
        .args(["sim", "run", "--json", "--out"])
        .arg(&out_full)
        .arg(&full)));
    // The same scene stopped after 0.0023 s (115 steps), then continued from its final checkpoint.
    let half_dir = dir.path().join("half");
    std::fs::create_dir_all(&half_dir).unwrap();
    let half = write_scene(
        &half_dir,
        "scene.toml",
        &SCENE.replace("end_time = 0.004", "end_time = 0.0023"),
    );
    let out_part = dir.path().join("part");
    let h = json(&ok(shovel()
        .args(["sim", "run", "--json", "--out"])
        .arg(&out_part)
        .arg(&half)));
    assert_eq!(h["steps"], 115);
    let ckpt = out_part.join("state.ckpt");
    let b = json(&ok(shovel()
        .args(["sim", "run", "--json", "--out"])
        .arg(&out_part)
        .arg("--restart")
        .arg(&ckpt)
        .arg(&full)));
    assert_eq!(b["restarted_from"], ckpt.display().to_string());
    assert_eq!(b["steps"], 200);
    assert_eq!(b["steps_run"], 85);
    // Identical final state: the final checkpoints are the same bytes, and so are the summaries'
    // end values.
    assert_eq!(
        std::fs::read(out_full.join("state.ckpt")).unwrap(),
        std::fs::read(&ckpt).unwrap()
    );
    for key in [
        "particles",
        "kinetic_energy",
        "particle_contacts",
        "wall_contacts",
        "simulated_time",
    ] {
        assert_eq!(a[key], b[key], "{key}");
    }
    // The continued series went to its own file (steps 150 and 200).
    assert_eq!(b["hdf5_rows"], 2);
    assert!(out_part.join("series-from-step-115.h5").exists());
    // A checkpoint of another configuration is refused, naming the file.
    let other = write_scene(
        dir.path(),
        "other.toml",
        &SCENE.replace("restitution = 0.5", "restitution = 0.6"),
    );
    let err = fails(
        shovel()
            .args(["sim", "run", "--json", "--restart"])
            .arg(&ckpt)
            .arg(&other),
    );
    assert!(
        err.contains("state.ckpt") && err.contains("different materials or options"),
        "{err}"
    );
}

#[test]
fn scene_errors_name_file_line_and_field() {
    let dir = tempdir();
    let cases = [
        ("rolling = \"epsd\"", "rolling = \"spring\"", "contact.rolling"),
        ("stl = \"plate.stl\"", "stl = \"missing.stl\"", "wall[1].mesh.stl"),
        ("open = [\"z_max\"]", "open = [\"lid\"]", "wall[0].box.open"),
        (
            "checkpoint_interval = 0.001",
            "checkpoint_interval = -1.0",
            "output.checkpoint_interval",
        ),
    ];
    for (from, to, field) in cases {
        let text = SCENE.replace(from, to);
        let line = text.lines().position(|l| l.contains(to)).unwrap() + 1;
        let scene = write_scene(dir.path(), "bad.toml", &text);
        let err = fails(shovel().args(["sim", "run", "--json"]).arg(&scene));
        let want = format!("{}:{line}: {field}:", scene.display());
        assert!(err.contains(&want), "expected `{want}` in:\n{err}");
    }
}

/// A few hundred 8 mm spheres, bonded, in a periodic slice cut for 0.5 s (placeholder soil: the
/// frames, not the physics, are under test).
const TINY_BIN: &str = r#"
preset = "coarse"
[bin]
particle_radius = 0.008
length = 0.30
depth = 0.12
layers = 1
layer_settle_time = 0.15
bond_time = 0.8
working_depth = 0.05
travel_time = 0.5
steady_after = 0.03
threads = 1
[bin.tool]
length = 0.06
"#;

#[test]
fn soilbin_vtk_frames_hold_every_particle_the_tool_and_the_bonds_the_trace_counts() {
    let dir = tempdir();
    let file = dir.path().join("bin.toml");
    std::fs::write(&file, TINY_BIN).unwrap();
    let out = dir.path().join("out");
    let j = json(&ok(shovel()
        .args(["sim", "soilbin", "--json", "--vtk", "0.2", "--out"])
        .arg(&out)
        .arg(&file)));
    // numpy reads every particle frame's bond counts; ElementTree the tool's triangles.
    let script = r#"
import sys, os, numpy as np, xml.etree.ElementTree as ET
pvd = sys.argv[1]
for ds in ET.parse(pvd).getroot().iter("DataSet"):
    raw = open(os.path.join(os.path.dirname(pvd), ds.get("file")), "rb").read()
    mark = b'<AppendedData encoding="raw">'
    at = raw.index(mark)
    root = ET.fromstring(raw[:at] + b'</VTKFile>')
    piece = root.find("PolyData/Piece")
    data = raw[raw.index(b"_", at + len(mark)) + 1:]
    hdr = {"UInt64": np.dtype("<u8"), "UInt32": np.dtype("<u4")}[root.get("header_type")]
    bonds = -1
    for da in root.iter("DataArray"):
        if da.get("Name") == "bond_count":
            off = int(da.get("offset"))
            n = int(np.frombuffer(data, hdr, 1, off)[0]) // 4
            bonds = int(np.frombuffer(data, "<i4", n, off + hdr.itemsize).sum())
    print(ds.get("part"), ds.get("timestep"), piece.get("NumberOfPoints"), piece.get("NumberOfPolys") or "0", bonds)
"#;
    let o = ok(python().args(["-c", script]).arg(out.join("vtk/soilbin.pvd")));
    let rows: Vec<Vec<String>> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| l.split(' ').map(String::from).collect())
        .collect();
    let csv = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let trace: Vec<(f64, i64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[0].parse().unwrap(), c[7].parse().unwrap())
        })
        .collect();
    // 0.5 s of cut (50 samples), a frame every 20 samples from the first: 3 frames of particles
    // and tool.
    assert_eq!(rows.len(), 6, "{rows:?}");
    let particles = j["result"]["particles"].as_u64().unwrap().to_string();
    let t0: f64 = rows[0][1].parse().unwrap();
    for (k, pair) in rows.chunks(2).enumerate() {
        let (p, tool) = (&pair[0], &pair[1]);
        assert_eq!((p[0].as_str(), tool[0].as_str()), ("0", "1"));
        assert_eq!(p[2], particles, "frame {k}: every particle");
        assert!(tool[3].parse::<u32>().unwrap() > 0, "frame {k}: the tool's triangles");
        // Frame k is written at recorded sample 20 k (0.2 s of 10 ms samples), and each bond
        // counts at both its particles: half the sum is that sample's intact count.
        let (t, want) = trace[20 * k];
        let dt: f64 = p[1].parse::<f64>().unwrap() - t0;
        assert!(
            (dt - (t - trace[0].0)).abs() < 2e-6,
            "frame {k} at +{dt} s, sample at {t} s"
        );
        assert!(want > 0, "frame {k}: the bed is bonded");
        assert_eq!(p[4].parse::<i64>().unwrap(), 2 * want, "frame {k}");
    }
    // Without --out there is nowhere to put the frames.
    let e = fails(shovel().args(["sim", "soilbin", "--vtk", "0.2"]).arg(&file));
    assert!(e.contains("--vtk needs --out"), "{e}");
    let e = fails(
        shovel()
            .args(["sim", "soilbin", "--vtk", "0", "--out"])
            .arg(&out)
            .arg(&file),
    );
    assert!(e.contains("--vtk 0"), "{e}");
}
