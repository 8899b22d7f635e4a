//! The engine's bits: a 64-bit digest of a small fixed run, so stored results can say which
//! build of the engine made them.
//!
//! A heap or a bed is chaotic: any change in the last bit of a force (a reordered sum, another
//! compiler, a fixed bug) grows into another packing. Two builds that give the same digest give
//! the same bits on the fingerprint scene, and in practice on every run through the same code
//! paths; two builds that differ are other draws of the same scatter, statistically equivalent
//! but not reproducible from one another. A calibration's run store tags each run with this
//! digest, so a store that mixes builds says so instead of silently failing to reproduce.
//!
//! The scene exercises what the virtual tests and the soil bin use: insertion by generation
//! with a polydisperse radius, Hertz–Mindlin with tangential history, constant-torque rolling
//! friction, JKR cohesion, bonds formed mid-run (and loaded), a plane, a finite box and a moving
//! cylinder, one thread (results are identical for a fixed thread count, not across counts).
//! Triangle meshes and periodic sides are not in it.

use std::sync::OnceLock;

use crate::scene::{RunError, RunOptions, Scene};

/// The fingerprint scene (about 60 particles, 3 000 steps; well under a second in release).
const SCENE: &str = r#"
gravity = [0.0, 0.0, -9.81]
domain = { min = [-0.02, -0.02, -0.01], max = [0.02, 0.02, 0.05] }

[time]
rayleigh_fraction = 0.2
end_time = 0.03

[numerics]
threads = 1

[[material]]
name = "soil"
shear_modulus = 1.0e6
poisson = 0.3
density = 2600.0

[[material]]
name = "steel"
shear_modulus = 7.9e10
poisson = 0.3
density = 7800.0

[[interaction]]
a = "soil"
b = "soil"
restitution = 0.4
static_friction = 0.5
rolling_friction = 0.1
surface_energy = 0.05
[interaction.bond]
normal_stiffness = 1.0e9
shear_stiffness = 5.0e8
critical_normal_stress = 2.0e4
critical_shear_stress = 2.0e4
disk_radius_scale = 0.8
contact_radius_scale = 1.1
formation_time = 0.015

[[interaction]]
a = "soil"
b = "steel"
restitution = 0.3
static_friction = 0.4
rolling_friction = 0.05
surface_energy = 0.02

[[particles]]
material = "soil"
[particles.generate]
region = { cylinder = { center = [0.0, 0.0], radius = 0.0045, z_min = 0.0, z_max = 0.012 } }
radius = { uniform = { min = 8.0e-4, max = 1.1e-3 } }
solid_fraction = 0.3
seed = 11

[[plane]]
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
material = "steel"

[[wall]]
material = "steel"
cylinder = { base = [0.0, 0.0, 0.0], axis = [0.0, 0.0, 1.0], radius = 0.005, height = 0.015, side = "inside" }
velocity = [0.0, 0.0, 0.05]

[[wall]]
material = "steel"
box = { min = [-0.012, -0.012, -0.001], max = [0.012, 0.012, 0.03], open = ["z_max"] }
"#;

/// FNV-1a's 64-bit offset basis: the state to start [`fnv1a`] from.
pub(crate) const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a, 64 bit, continued from `h` over `bytes`: tiny, stable across platforms and Rust
/// versions (std's hasher is neither). Run seeds and checkpoint fingerprints use it too.
pub(crate) fn fnv1a(h: u64, bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(h, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}

/// Runs the fingerprint scene and digests its final state: every particle's id, position,
/// velocity and angular velocity bits in id order, and the bond counts.
fn compute() -> Result<u64, RunError> {
    let scene = Scene::parse(SCENE, "<engine fingerprint>")?;
    let (sim, _) = scene.run(&RunOptions::default())?;
    let p = sim.particles();
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by_key(|&i| p.ids()[i]);
    let mut h = FNV_OFFSET;
    for i in order {
        h = fnv1a(h, &p.ids()[i].to_le_bytes());
        for v in [p.positions()[i], p.velocities()[i], p.angular_velocities()[i]] {
            for c in [v.x, v.y, v.z] {
                h = fnv1a(h, &c.to_bits().to_le_bytes());
            }
        }
    }
    let b = sim.bond_counts();
    h = fnv1a(h, &(b.intact as u64).to_le_bytes());
    h = fnv1a(h, &b.broken_total.to_le_bytes());
    Ok(h)
}

/// The engine's fingerprint (computed once per process). Never 0, which stores use for "not
/// recorded".
pub fn engine_fingerprint() -> Result<u64, String> {
    static FP: OnceLock<Result<u64, String>> = OnceLock::new();
    FP.get_or_init(|| {
        compute()
            .map(|h| h.max(1))
            .map_err(|e| format!("engine fingerprint: {e}"))
    })
    .clone()
}

/// A fingerprint as it is shown and stored in text: 16 hex digits.
pub fn fingerprint_hex(fp: u64) -> String {
    format!("{fp:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprint_scene_runs_through_bonds_and_cohesion_and_repeats() {
        let scene = Scene::parse(SCENE, "<engine fingerprint>").unwrap();
        let (sim, _) = scene.run(&RunOptions::default()).unwrap();
        // The scene must reach the paths it is meant to digest: particles, contacts, bonds.
        assert!(sim.particles().len() >= 30, "{} particles", sim.particles().len());
        assert!(sim.bond_counts().intact + sim.bond_counts().broken_total as usize > 10);
        assert!(sim.particle_contact_count() > 0);
        let a = compute().unwrap();
        assert_eq!(a, compute().unwrap(), "the same build gives the same digest");
        assert_eq!(engine_fingerprint().unwrap(), a.max(1));
        assert_eq!(fingerprint_hex(0xab), "00000000000000ab");
    }

    #[test]
    fn digest_sees_a_last_bit_change() {
        let a = fnv1a(FNV_OFFSET, &1.0f64.to_bits().to_le_bytes());
        let b = fnv1a(FNV_OFFSET, &(1.0f64.to_bits() + 1).to_le_bytes());
        assert_ne!(a, b);
    }
}
