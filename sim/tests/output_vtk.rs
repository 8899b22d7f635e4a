//! VTK XML PolyData and .pvd output: structure checked by a small XML reader here and the values
//! read back independently with Python's xml + numpy from the raw appended bytes.

mod output_common;

use std::collections::HashMap;

use output_common::{run_python, scene, scene_with_walls, temp_dir};
use shovel_sim::output::{
    particles_vtp_bytes, write_mesh_vtp, write_particles_vtp, write_wall_vtp, PvdSeries, VtpHeader,
};
use shovel_sim::*;

/// One `<DataArray>` as found in a file.
#[derive(Debug)]
struct Found {
    section: String,
    vtk_type: String,
    components: usize,
    bytes: Vec<u8>,
}

fn attr(tag: &str, name: &str) -> Option<String> {
    let key = format!(" {name}=\"");
    let start = tag.find(&key)? + key.len();
    let end = tag[start..].find('"')? + start;
    Some(tag[start..end].to_string())
}

/// A minimal reader of our appended-raw `.vtp`: checks tag nesting and returns every array by name,
/// plus the root tag's attributes.
fn read_vtp(bytes: &[u8]) -> (String, HashMap<String, Found>) {
    let marker = b"<AppendedData encoding=\"raw\">";
    let at = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .expect("no AppendedData");
    let head = std::str::from_utf8(&bytes[..at]).expect("XML head not UTF-8");
    let underscore = at + marker.len() + bytes[at + marker.len()..].iter().position(|&b| b == b'_').unwrap();
    let data = &bytes[underscore + 1..];
    let tail_marker = b"</AppendedData>";
    let tail_at = bytes
        .windows(tail_marker.len())
        .rposition(|w| w == tail_marker)
        .unwrap();
    let tail = std::str::from_utf8(&bytes[tail_at..]).unwrap();
    assert_eq!(
        tail.split_whitespace().collect::<Vec<_>>(),
        ["</AppendedData>", "</VTKFile>"]
    );
    assert!(head.starts_with("<?xml version=\"1.0\"?>"));

    let root = head[head.find("<VTKFile").unwrap()..]
        .split('>')
        .next()
        .unwrap()
        .to_string();
    let header_len = match attr(&root, "header_type").as_deref() {
        Some("UInt64") => 8,
        Some("UInt32") => 4,
        h => panic!("header_type {h:?}"),
    };
    assert_eq!(attr(&root, "byte_order").as_deref(), Some("LittleEndian"));

    let mut stack: Vec<String> = Vec::new();
    let mut arrays = HashMap::new();
    for raw in head.split('<').skip(1) {
        let tag = raw.split('>').next().unwrap();
        if tag.starts_with('?') {
            continue;
        }
        let name = tag
            .trim_start_matches('/')
            .split(|c: char| c.is_whitespace() || c == '/')
            .next()
            .unwrap()
            .to_string();
        if tag.starts_with('/') {
            assert_eq!(stack.pop().as_deref(), Some(name.as_str()), "unbalanced </{name}>");
        } else if tag.ends_with('/') {
            if name == "DataArray" {
                let offset: usize = attr(tag, "offset").unwrap().parse().unwrap();
                assert_eq!(attr(tag, "format").as_deref(), Some("appended"));
                let len = if header_len == 8 {
                    u64::from_le_bytes(data[offset..offset + 8].try_into().unwrap()) as usize
                } else {
                    u32::from_le_bytes(data[offset..offset + 4].try_into().unwrap()) as usize
                };
                let b = data[offset + header_len..offset + header_len + len].to_vec();
                let f = Found {
                    section: stack.last().cloned().unwrap_or_default(),
                    vtk_type: attr(tag, "type").unwrap(),
                    components: attr(tag, "NumberOfComponents").unwrap().parse().unwrap(),
                    bytes: b,
                };
                let key = format!("{}/{}", f.section, attr(tag, "Name").unwrap());
                assert!(arrays.insert(key, f).is_none());
            }
        } else {
            stack.push(name);
        }
    }
    // The head ends inside <VTKFile> (AppendedData is its last child).
    assert_eq!(stack, ["VTKFile"]);
    (root, arrays)
}

fn f64s(f: &Found) -> Vec<f64> {
    assert_eq!(f.vtk_type, "Float64");
    f.bytes
        .chunks(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}
fn flat(v: &[Vec3]) -> Vec<f64> {
    v.iter().flat_map(|v| [v.x, v.y, v.z]).collect()
}
fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// A scene mid-run, with bonds, contacts and non-trivial forces.
fn running_scene() -> Simulation {
    let (mut sim, _) = scene(RollingModel::ConstantTorque);
    sim.run(150).unwrap();
    sim.sort_spatially();
    sim.run(3).unwrap();
    assert!(sim.bonds_intact() > 0);
    sim
}

fn check_particle_arrays(sim: &Simulation, arrays: &HashMap<String, Found>) {
    let p = sim.particles();
    let n = p.len();
    assert!(same_bits(&f64s(&arrays["Points/Points"]), &flat(p.positions())));
    assert_eq!(arrays["Points/Points"].components, 3);
    for (name, v) in [
        ("velocity", p.velocities()),
        ("angular_velocity", p.angular_velocities()),
        ("force", p.forces()),
        ("torque", p.torques()),
    ] {
        let a = &arrays[&format!("PointData/{name}")];
        assert_eq!(a.components, 3, "{name}");
        assert!(same_bits(&f64s(a), &flat(v)), "{name}");
    }
    assert!(same_bits(&f64s(&arrays["PointData/radius"]), p.radii()));
    let ids: Vec<u32> = arrays["PointData/id"]
        .bytes
        .chunks(4)
        .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(ids, p.ids());
    // Bond count: each intact bond counts once at each end.
    let bc: Vec<i32> = arrays["PointData/bond_count"]
        .bytes
        .chunks(4)
        .map(|c| i32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(bc.len(), n);
    assert_eq!(bc.iter().sum::<i32>() as usize, 2 * sim.bonds_intact());
    let (i, j) = sim.bonds()[0].ids();
    for id in [i, j] {
        assert!(bc[p.index_of(id).unwrap()] >= 1);
    }
    // One vertex per particle.
    let conn: Vec<i64> = arrays["Verts/connectivity"]
        .bytes
        .chunks(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let offs: Vec<i64> = arrays["Verts/offsets"]
        .bytes
        .chunks(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(conn, (0..n as i64).collect::<Vec<_>>());
    assert_eq!(offs, (1..=n as i64).collect::<Vec<_>>());
    assert!(same_bits(&f64s(&arrays["FieldData/TimeValue"]), &[sim.time()]));
}

#[test]
fn particles_vtp_structure_and_values_both_header_types() {
    let sim = running_scene();
    for h in [VtpHeader::UInt64, VtpHeader::UInt32] {
        let bytes = particles_vtp_bytes(&sim, h);
        let (root, arrays) = read_vtp(&bytes);
        assert_eq!(attr(&root, "type").as_deref(), Some("PolyData"));
        check_particle_arrays(&sim, &arrays);
    }
    let text = String::from_utf8_lossy(&particles_vtp_bytes(&sim, VtpHeader::UInt64)).to_string();
    let n = sim.particles().len();
    assert!(text.contains(&format!("NumberOfPoints=\"{n}\" NumberOfVerts=\"{n}\"")));
}

/// Python: parse the XML head with ElementTree, read every array with numpy from the appended
/// block, print `section/name ncomp value...` (repr is round-trip exact).
const PY_READ_VTP: &str = r#"
import sys, numpy as np, xml.etree.ElementTree as ET
raw = open(sys.argv[1], 'rb').read()
mark = b'<AppendedData encoding="raw">'
at = raw.index(mark)
root = ET.fromstring(raw[:at] + b'</VTKFile>')
assert root.get('type') in ('PolyData',), root.get('type')
hdr = {'UInt64': np.dtype('<u8'), 'UInt32': np.dtype('<u4')}[root.get('header_type')]
data = raw[raw.index(b'_', at + len(mark)) + 1:]
types = {'Float64': '<f8', 'Float32': '<f4', 'Int32': '<i4', 'Int64': '<i8', 'UInt32': '<u4', 'UInt8': 'u1'}
piece = root.find('PolyData/Piece')
print('piece', piece.get('NumberOfPoints'), piece.get('NumberOfVerts'), piece.get('NumberOfPolys'))
for parent in root.iter():
    for da in parent.findall('DataArray'):
        off = int(da.get('offset'))
        n = int(np.frombuffer(data, hdr, 1, off)[0])
        a = np.frombuffer(data, np.dtype(types[da.get('type')]), n // np.dtype(types[da.get('type')]).itemsize, off + hdr.itemsize)
        print(parent.tag + '/' + da.get('Name'), da.get('NumberOfComponents'), ' '.join(repr(float(x)) if a.dtype.kind == 'f' else str(int(x)) for x in a))
"#;

/// Arrays as Python printed them: name → (components, values as text).
type PyArrays = HashMap<String, (usize, Vec<String>)>;

fn python_arrays(path: &std::path::Path) -> (Vec<String>, PyArrays) {
    let out = run_python(PY_READ_VTP, &[path]);
    let mut lines = out.lines();
    let piece: Vec<String> = lines
        .next()
        .unwrap()
        .split_whitespace()
        .skip(1)
        .map(String::from)
        .collect();
    let mut m = HashMap::new();
    for l in lines {
        let mut it = l.split(' ');
        let name = it.next().unwrap().to_string();
        let nc: usize = it.next().unwrap().parse().unwrap();
        m.insert(name, (nc, it.filter(|s| !s.is_empty()).map(String::from).collect()));
    }
    (piece, m)
}

fn parse_f64(v: &[String]) -> Vec<f64> {
    v.iter().map(|s| s.parse().unwrap()).collect()
}

#[test]
fn particles_vtp_reads_back_in_python() {
    let sim = running_scene();
    let dir = temp_dir("vtp-py");
    let path = dir.join("particles_000153.vtp");
    write_particles_vtp(&sim, &path).unwrap();
    let (piece, a) = python_arrays(&path);
    let p = sim.particles();
    let n = p.len().to_string();
    assert_eq!(piece, [n.clone(), n, "0".to_string()]);
    assert!(same_bits(&parse_f64(&a["Points/Points"].1), &flat(p.positions())));
    assert!(same_bits(&parse_f64(&a["PointData/velocity"].1), &flat(p.velocities())));
    assert!(same_bits(
        &parse_f64(&a["PointData/angular_velocity"].1),
        &flat(p.angular_velocities())
    ));
    assert!(same_bits(&parse_f64(&a["PointData/force"].1), &flat(p.forces())));
    assert!(same_bits(&parse_f64(&a["PointData/radius"].1), p.radii()));
    assert_eq!(a["PointData/velocity"].0, 3);
    let ids: Vec<u32> = a["PointData/id"].1.iter().map(|s| s.parse().unwrap()).collect();
    assert_eq!(ids, p.ids());
    let mats: Vec<u16> = a["PointData/material"].1.iter().map(|s| s.parse().unwrap()).collect();
    assert_eq!(mats, p.materials());
    let bonds: i64 = a["PointData/bond_count"]
        .1
        .iter()
        .map(|s| s.parse::<i64>().unwrap())
        .sum();
    assert_eq!(bonds as usize, 2 * sim.bonds_intact());
    assert!(same_bits(&parse_f64(&a["FieldData/TimeValue"].1), &[sim.time()]));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn mesh_vtp_and_pvd_series() {
    let dir = temp_dir("vtp-mesh");
    // A unit tetrahedron with a per-facet force.
    let v = [
        Vec3::ZERO,
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
        Vec3::new(0.0, 0.0, 1.0),
    ];
    let tris = [[0u32, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
    let f = [
        Vec3::new(0.0, 0.0, -1.5),
        Vec3::new(0.0, -2.0, 0.0),
        Vec3::new(-0.25, 0.0, 0.0),
        Vec3::new(1.0, 1.0, 1.0),
    ];
    let path = dir.join("tool_000001.vtp");
    write_mesh_vtp(&path, &v, &tris, &[("force", &f)], Some(2.5e-3)).unwrap();
    let (root, arrays) = read_vtp(&std::fs::read(&path).unwrap());
    assert_eq!(attr(&root, "type").as_deref(), Some("PolyData"));
    assert!(same_bits(&f64s(&arrays["Points/Points"]), &flat(&v)));
    assert!(same_bits(&f64s(&arrays["CellData/force"]), &flat(&f)));
    let (piece, a) = python_arrays(&path);
    assert_eq!(piece, ["4", "0", "4"]);
    assert_eq!(a["Polys/connectivity"].1.join(" "), "0 2 1 0 1 3 0 3 2 1 2 3");
    assert_eq!(a["Polys/offsets"].1.join(" "), "3 6 9 12");
    assert!(same_bits(&parse_f64(&a["CellData/force"].1), &flat(&f)));

    // Bad meshes are errors.
    let e = write_mesh_vtp(dir.join("bad.vtp"), &v, &[[0, 1, 4]], &[], None).unwrap_err();
    assert!(e.to_string().contains("vertex 4"), "{e}");
    let e = write_mesh_vtp(dir.join("bad.vtp"), &v, &tris, &[("force", &f[..2])], None).unwrap_err();
    assert!(e.to_string().contains("force"), "{e}");

    // A series: particles (part 0) and the mesh (part 1) at two times.
    let sim = running_scene();
    let mut pvd = PvdSeries::new(dir.join("run.pvd"));
    for (k, t) in [(0usize, 0.0), (1, 1.25e-3)] {
        let name = format!("particles_{k:06}.vtp");
        write_particles_vtp(&sim, dir.join(&name)).unwrap();
        pvd.add(t, 0, &name).unwrap();
        pvd.add(t, 1, "tool_000001.vtp").unwrap();
    }
    let out = run_python(
        r#"
import sys, os, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
assert root.get('type') == 'Collection'
for ds in root.find('Collection').findall('DataSet'):
    assert os.path.exists(os.path.join(os.path.dirname(sys.argv[1]), ds.get('file')))
    print(repr(float(ds.get('timestep'))), ds.get('part'), ds.get('file'))
"#,
        &[&dir.join("run.pvd")],
    );
    assert_eq!(
        out.lines().collect::<Vec<_>>(),
        [
            "0.0 0 particles_000000.vtp",
            "0.0 1 tool_000001.vtp",
            "0.00125 0 particles_000001.vtp",
            "0.00125 1 tool_000001.vtp"
        ]
    );
    assert_eq!(pvd.entries().len(), 4);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn empty_simulation_writes_a_valid_file() {
    let mut t = MaterialTable::new();
    t.add(Material::new("soil", 1e7, 0.3, 2500.0)).unwrap();
    let sim = Simulation::new(t, SimOptions::default()).unwrap();
    let (_, arrays) = read_vtp(&particles_vtp_bytes(&sim, VtpHeader::UInt64));
    assert!(arrays["Points/Points"].bytes.is_empty());
    assert!(arrays["PointData/radius"].bytes.is_empty());
}

#[test]
fn mesh_wall_at_its_current_pose() {
    let mut sim = scene_with_walls(RollingModel::ConstantTorque);
    sim.run(700).unwrap();
    let dir = temp_dir("vtp-wall");
    let path = dir.join("blade.vtp");
    // The box is not a mesh: nothing written.
    assert!(!write_wall_vtp(dir.join("box.vtp"), &sim.walls()[0], None).unwrap());
    assert!(!dir.join("box.vtp").exists());
    let blade = &sim.walls()[1];
    assert!(write_wall_vtp(&path, blade, Some(sim.time())).unwrap());
    let (_, arrays) = read_vtp(&std::fs::read(&path).unwrap());
    // Points are the world-frame corners: each triangle's points equal world_triangles().
    let pts = f64s(&arrays["Points/Points"]);
    let conn: Vec<usize> = arrays["Polys/connectivity"]
        .bytes
        .chunks(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as usize)
        .collect();
    let world = blade.world_triangles().unwrap();
    assert_eq!(conn.len(), 3 * world.len());
    for (t, tri) in world.iter().enumerate() {
        for (c, v) in tri.iter().enumerate() {
            let k = conn[3 * t + c];
            assert!(
                same_bits(&pts[3 * k..3 * k + 3], &[v.x, v.y, v.z]),
                "triangle {t} corner {c}"
            );
        }
    }
    assert!(same_bits(
        &f64s(&arrays["CellData/force"]),
        &flat(blade.facet_forces().unwrap())
    ));
    let _ = std::fs::remove_dir_all(dir);
}
