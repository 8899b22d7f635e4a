//! HDF5 time series: read back with h5py, shapes, units and values against the simulation.

mod output_common;

use output_common::{run_python, scene, scene_with_walls, temp_dir};
use shovel_sim::output::{OutputError, OutputWriter};
use shovel_sim::*;

#[test]
fn series_reads_back_with_h5py() {
    let (mut sim, _) = scene(RollingModel::ConstantTorque);
    let dir = temp_dir("series");
    let path = dir.join("run.h5");
    let mut out = OutputWriter::create(&path, &sim).unwrap();
    // Expected rows, computed from the simulation's own accessors at each output step.
    let mut rows = Vec::new();
    // 300 output steps > one 256-row chunk, so the datasets grow across chunks.
    for _ in 0..300 {
        sim.run(5).unwrap();
        out.record(&sim).unwrap();
        let pl: Vec<[Vec3; 3]> = sim
            .planes()
            .iter()
            .map(|p| [p.force(), p.torque(), p.point()])
            .collect();
        rows.push((
            sim.time(),
            sim.step_count(),
            sim.kinetic_energy(),
            sim.bonds_intact() as u64,
            sim.bonds_broken(),
            pl,
        ));
    }
    assert_eq!(out.rows(), 300);
    assert_eq!(out.finish().unwrap(), path);
    // Something happened: the floor carried load and bonds broke during the run.
    assert!(rows.iter().any(|r| r.5[0][0].z < 0.0));
    assert!(rows.last().unwrap().4 > 0);

    let py = r#"
import sys, h5py, numpy as np
with h5py.File(sys.argv[1], 'r') as f:
    assert f.attrs['format'] == 'shovel-sim series', f.attrs['format']
    assert int(f.attrs['format_version']) == 1
    names = []
    f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
    for n in sorted(names):
        d = f[n]
        assert d.maxshape[0] is None, n   # extendible along time
        assert d.chunks is not None, n
        print(n, d.dtype.str, 'x'.join(map(str, d.shape)), d.attrs['units'])
    for g in sorted(f['geometry']):
        print('group', g, f['geometry'][g].attrs['kind'], int(f['geometry'][g].attrs['material']))
    np.save(sys.argv[2], np.column_stack([f['time'][:], f['step'][:].astype(np.float64), f['kinetic_energy'][:],
        f['bonds/intact'][:].astype(np.float64), f['bonds/broken_total'][:].astype(np.float64),
        f['geometry/plane_0/force'][:], f['geometry/plane_1/torque'][:], f['geometry/plane_1/point'][:]]))
    print('particle_count', int(f['particle_count'][0]), int(f['particle_count'][-1]))
"#;
    let npy = dir.join("cols.npy");
    let text = run_python(py, &[&path, &npy]);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines,
        [
            "bonds/broken_total <u8 300 1",
            "bonds/intact <u8 300 1",
            "geometry/plane_0/force <f8 300x3 N",
            "geometry/plane_0/point <f8 300x3 m",
            "geometry/plane_0/torque <f8 300x3 N m",
            "geometry/plane_1/force <f8 300x3 N",
            "geometry/plane_1/point <f8 300x3 m",
            "geometry/plane_1/torque <f8 300x3 N m",
            "kinetic_energy <f8 300 J",
            "particle_count <u8 300 1",
            "step <u8 300 1",
            "time <f8 300 s",
            "group plane_0 plane 2",
            "group plane_1 plane 2",
            "particle_count 67 67",
        ]
    );
    // The .npy (version 1, little-endian f8, C order) holds 300 × 14 values: check them bit for bit.
    let raw = std::fs::read(&npy).unwrap();
    assert_eq!(&raw[..6], b"\x93NUMPY");
    let hlen = u16::from_le_bytes([raw[8], raw[9]]) as usize;
    let header = std::str::from_utf8(&raw[10..10 + hlen]).unwrap();
    assert!(
        header.contains("'<f8'") && header.contains("(300, 14)") && header.contains("False"),
        "{header}"
    );
    let vals: Vec<f64> = raw[10 + hlen..]
        .chunks(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(vals.len(), 300 * 14);
    for (k, r) in rows.iter().enumerate() {
        let row = &vals[14 * k..14 * (k + 1)];
        let want = [
            r.0,
            r.1 as f64,
            r.2,
            r.3 as f64,
            r.4 as f64,
            r.5[0][0].x,
            r.5[0][0].y,
            r.5[0][0].z,
            r.5[1][1].x,
            r.5[1][1].y,
            r.5[1][1].z,
            r.5[1][2].x,
            r.5[1][2].y,
            r.5[1][2].z,
        ];
        for (c, (a, b)) in row.iter().zip(want).enumerate() {
            assert_eq!(a.to_bits(), b.to_bits(), "row {k} column {c}: {a} vs {b}");
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn geometry_count_change_is_an_error() {
    let (mut sim, ids) = scene(RollingModel::ConstantTorque);
    let dir = temp_dir("series-geom");
    let path = dir.join("run.h5");
    let mut out = OutputWriter::create(&path, &sim).unwrap();
    out.record(&sim).unwrap();
    sim.add_plane(Plane::new(Vec3::new(0.0, 0.0, 0.1), Vec3::new(0.0, 0.0, -1.0), ids.steel).unwrap())
        .unwrap();
    let e = out.record(&sim).unwrap_err();
    assert!(
        matches!(
            e,
            OutputError::GeometryCountChanged {
                expected: 2,
                found: 3,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(out.rows(), 1);
    drop(out);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn an_unfinished_series_leaves_the_previous_file_whole() {
    let (mut sim, _) = scene(RollingModel::ConstantTorque);
    let dir = temp_dir("series-part");
    let path = dir.join("run.h5");
    let mut first = OutputWriter::create(&path, &sim).unwrap();
    for _ in 0..3 {
        sim.run(5).unwrap();
        first.record(&sim).unwrap();
    }
    first.finish().unwrap();
    let good = std::fs::read(&path).unwrap();
    let part = dir.join("run.h5.part");
    assert!(!part.exists(), "finish renames the .part file");

    // A second run that stops (an error, a crash) before finish: the first run's file is whole.
    let mut second = OutputWriter::create(&path, &sim).unwrap();
    second.record(&sim).unwrap();
    second.flush().unwrap();
    drop(second);
    assert_eq!(std::fs::read(&path).unwrap(), good, "the earlier series was touched");
    let text = run_python(
        "import sys, h5py\nfor p in sys.argv[1:]:\n    print(h5py.File(p, 'r')['time'].shape[0])\n",
        &[&path, &part],
    );
    assert_eq!(text.split_whitespace().collect::<Vec<_>>(), ["3", "1"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn unwritable_path_names_the_file() {
    let (sim, _) = scene(RollingModel::ConstantTorque);
    let e = OutputWriter::create("/nonexistent-dir/x/run.h5", &sim).unwrap_err();
    assert!(e.to_string().contains("/nonexistent-dir/x/run.h5"), "{e}");
}

#[test]
fn wall_series_with_facet_forces() {
    let mut sim = scene_with_walls(RollingModel::ConstantTorque);
    let dir = temp_dir("series-walls");
    let path = dir.join("walls.h5");
    let mut out = OutputWriter::create(&path, &sim).unwrap();
    let mut want = Vec::new();
    for _ in 0..40 {
        sim.run(25).unwrap();
        out.record(&sim).unwrap();
        let w = &sim.walls()[1];
        let o = w.origin();
        let f = w.facet_forces().unwrap();
        let t = sim.walls()[0].force();
        want.push([
            o.x, o.y, o.z, f[0].x, f[0].y, f[0].z, f[1].x, f[1].y, f[1].z, t.x, t.y, t.z,
        ]);
    }
    out.finish().unwrap();
    assert!(
        want.iter().any(|r| r[3..9].iter().any(|&x| x != 0.0)),
        "the blade never carried load"
    );
    let py = r#"
import sys, h5py, numpy as np
with h5py.File(sys.argv[1], 'r') as f:
    g0, g1 = f['geometry/wall_0'], f['geometry/wall_1']
    print(g0.attrs['kind'], g1.attrs['kind'], 'facet_force' in g0, g1['facet_force'].shape, g1['facet_force'].attrs['units'], g1['origin'].attrs['units'], g1['facet_force'].maxshape)
    ff = g1['facet_force'][:]
    for k in range(ff.shape[0]):
        print(' '.join(repr(float(x)) for x in np.concatenate([g1['origin'][k], ff[k].ravel(), g0['force'][k]])))
"#;
    let text = run_python(py, &[&path]);
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "inside_box mesh False (40, 2, 3) N m (None, 2, 3)"
    );
    for (k, l) in lines.enumerate() {
        let got: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!(got.len(), 12);
        for (c, (a, b)) in got.iter().zip(want[k]).enumerate() {
            assert_eq!(a.to_bits(), b.to_bits(), "row {k} column {c}");
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}
