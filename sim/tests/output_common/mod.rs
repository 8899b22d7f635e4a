//! A scene that exercises every piece of state the outputs handle: friction and rolling history,
//! JKR, bonds that form and break, a moving and rotating plane.
#![allow(dead_code)]

use std::path::PathBuf;

use shovel_sim::*;

/// Material ids of [`scene`].
pub struct Ids {
    pub soil: MaterialId,
    pub clod: MaterialId,
    pub steel: MaterialId,
}

/// Deterministic pseudo-random numbers in [0, 1) (a 64-bit LCG; the test needs no quality).
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Builds the scene: a loose cloud of soil spheres (polydisperse, random velocities and spins)
/// above a steel floor, a bonded 3×3×2 block of clods falling onto it (bonds break on impact),
/// and a side wall that translates and rotates.
pub fn scene(rolling: RollingModel) -> (Simulation, Ids) {
    let mut t = MaterialTable::new();
    let soil = t.add(Material::new("soil", 1e7, 0.3, 2500.0)).unwrap();
    let clod = t.add(Material::new("clod", 1e7, 0.3, 2000.0)).unwrap();
    let steel = t.add(Material::new("steel", 7.9e10, 0.3, 7800.0)).unwrap();
    let soil_soil = Interaction::new(0.5, 0.6, 0.1).with_surface_energy(0.05);
    t.set_interaction(soil, soil, soil_soil).unwrap();
    t.set_interaction(soil, clod, Interaction::new(0.4, 0.5, 0.1)).unwrap();
    t.set_interaction(clod, clod, Interaction::new(0.4, 0.5, 0.1)).unwrap();
    t.set_interaction(soil, steel, Interaction::new(0.6, 0.4, 0.05))
        .unwrap();
    t.set_interaction(clod, steel, Interaction::new(0.6, 0.4, 0.05))
        .unwrap();
    t.set_interaction(steel, steel, Interaction::new(0.6, 0.4, 0.05))
        .unwrap();
    t.set_bond(
        clod,
        clod,
        BondParams::new(1e9, 5e8, 1.2e4, 1.2e4).with_contact_radius(BondContactRadius::Scale(1.05)),
    )
    .unwrap();
    let mut options = SimOptions::default();
    options.contact.rolling = rolling;
    let mut sim = Simulation::new(t, options).unwrap();
    sim.add_plane(Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), steel).unwrap())
        .unwrap();
    sim.add_plane(
        Plane::new(Vec3::new(-6e-3, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.1), steel)
            .unwrap()
            .with_velocity(Vec3::new(0.2, 0.0, 0.0))
            .with_angular_velocity(Vec3::new(0.0, 3.0, 0.0)),
    )
    .unwrap();
    let mut rng = Lcg(42);
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..3 {
                let r = 1e-3 * (0.8 + 0.2 * rng.next());
                let pos = Vec3::new(
                    -4e-3 + 2.2e-3 * i as f64 + 2e-4 * rng.next(),
                    -4e-3 + 2.2e-3 * j as f64 + 2e-4 * rng.next(),
                    1.1e-3 + 2.05e-3 * k as f64,
                );
                let v = Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * 0.3;
                let w = Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * 200.0;
                sim.add_particle(
                    ParticleSpec::new(pos, r, soil)
                        .with_velocity(v)
                        .with_angular_velocity(w),
                )
                .unwrap();
            }
        }
    }
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..2 {
                let pos = Vec3::new(-2e-3 + 2e-3 * i as f64, -2e-3 + 2e-3 * j as f64, 9e-3 + 2e-3 * k as f64);
                sim.add_particle(ParticleSpec::new(pos, 1e-3, clod).with_velocity(Vec3::new(0.0, 0.0, -1.5)))
                    .unwrap();
            }
        }
    }
    // One kinematic particle, to cover infinite-mass storage.
    sim.add_particle(ParticleSpec::new(Vec3::new(0.0, 7.5e-3, 4e-3), 1e-3, steel).fixed())
        .unwrap();
    (sim, Ids { soil, clod, steel })
}

/// A fresh empty directory under the system temp dir for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("shovel-sim-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Opens an HDF5 file for reading without taking its lock: a Python started by another test
/// thread may have inherited (HDF5 opens without close-on-exec) the descriptor of this file
/// while it was being written, and its lock outlives our writer's close.
pub fn open_h5(path: impl AsRef<std::path::Path>) -> hdf5::File {
    let path = path.as_ref();
    hdf5::File::with_options()
        .with_fapl(|p| p.file_locking(false))
        .open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The project's Python (h5py, numpy), or a panic saying how to get it.
pub fn python() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(
        p.exists(),
        "{} is missing: create the venv (python3 -m venv .venv && .venv/bin/pip install h5py numpy) to run this test",
        p.display()
    );
    p
}

/// Runs `script` with the project's Python and returns its stdout (panics with stderr on failure).
pub fn run_python(script: &str, args: &[&std::path::Path]) -> String {
    let out = std::process::Command::new(python())
        // HDF5 opens files without close-on-exec, so a Python started by one test can inherit (and
        // hold the lock of) a file another test thread is still writing; the reads here only
        // happen after the writer closed its file.
        .env("HDF5_USE_FILE_LOCKING", "FALSE")
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("cannot start python");
    assert!(
        out.status.success(),
        "python failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// [`scene`] plus walls: a closed bin around everything (inside box), and a two-triangle blade
/// mesh that translates and rotates through the cloud, recording facet forces.
pub fn scene_with_walls(rolling: RollingModel) -> Simulation {
    let (mut sim, ids) = scene(rolling);
    sim.add_wall(Wall::inside_box(Vec3::new(-8e-3, -8e-3, 0.0), Vec3::new(9e-3, 9e-3, 20e-3), ids.steel).unwrap())
        .unwrap();
    let (a, b, c, d) = (
        Vec3::new(8e-3, -6e-3, 0.5e-3),
        Vec3::new(8e-3, 6e-3, 0.5e-3),
        Vec3::new(7e-3, 6e-3, 6e-3),
        Vec3::new(7e-3, -6e-3, 6e-3),
    );
    let mesh = Mesh::new(&[[a, b, c], [a, c, d]]).unwrap();
    sim.add_wall(
        Wall::mesh(mesh, Vec3::new(8e-3, 0.0, 0.5e-3), ids.steel)
            .unwrap()
            .with_velocity(Vec3::new(-0.5, 0.0, 0.0))
            .with_angular_velocity(Vec3::new(0.0, 0.0, 2.0))
            .with_facet_forces(),
    )
    .unwrap();
    sim
}
