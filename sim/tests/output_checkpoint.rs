//! Checkpoint and restart: a restored run continues bit for bit; damaged files are errors.

mod output_common;

use output_common::{scene, scene_with_walls, temp_dir};
use shovel_sim::output::{
    checkpoint, checkpoint_bytes, read_checkpoint, restore_bytes, write_checkpoint, CheckpointError,
};
use shovel_sim::*;

fn bits(v: &[Vec3]) -> Vec<[u64; 3]> {
    v.iter()
        .map(|v| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()])
        .collect()
}

/// Everything observable that must match bit for bit.
fn assert_identical(a: &Simulation, b: &Simulation) {
    let (p, q) = (a.particles(), b.particles());
    assert_eq!(p.ids(), q.ids());
    assert_eq!(bits(p.positions()), bits(q.positions()), "positions");
    assert_eq!(bits(p.velocities()), bits(q.velocities()), "velocities");
    assert_eq!(
        bits(p.angular_velocities()),
        bits(q.angular_velocities()),
        "angular velocities"
    );
    assert_eq!(bits(p.forces()), bits(q.forces()), "forces");
    assert_eq!(bits(p.torques()), bits(q.torques()), "torques");
    assert_eq!(a.time().to_bits(), b.time().to_bits());
    assert_eq!(a.step_count(), b.step_count());
    assert_eq!(a.bonds(), b.bonds());
    assert_eq!(a.bonds_broken(), b.bonds_broken());
    assert_eq!(a.bond_count_history(), b.bond_count_history());
    assert_eq!(a.planes(), b.planes());
    let mut ca: Vec<_> = a.particle_contacts().collect();
    let mut cb: Vec<_> = b.particle_contacts().collect();
    ca.sort_by_key(|x| (x.0, x.1));
    cb.sort_by_key(|x| (x.0, x.1));
    assert_eq!(ca, cb, "contact history");
    assert_eq!(a.plane_contact_count(), b.plane_contact_count());
    assert_eq!(a.walls(), b.walls(), "walls (pose, loads, facet forces)");
    assert_eq!(a.wall_contact_count(), b.wall_contact_count());
}

fn restart_is_bit_identical(rolling: RollingModel, n: u64, m: u64) {
    let (mut a, _) = scene(rolling);
    a.run(n).unwrap();
    // Storage order differs from insertion order after this: the restart must keep it.
    a.sort_spatially();
    a.run(7).unwrap();
    let dir = temp_dir(&format!("ckpt-{rolling:?}").replace([' ', '{', '}', ':'], ""));
    let path = dir.join("state.ckpt");
    write_checkpoint(&a, &path).unwrap();
    assert!(a.particle_contact_count() > 0 && a.plane_contact_count() > 0);
    assert!(
        a.bonds_intact() > 0,
        "the scene should still hold bonds at the checkpoint"
    );

    let (mut b, _) = scene(rolling);
    // Diverge b first, so the restore must overwrite a used state, not just fill an empty one.
    b.run(3).unwrap();
    read_checkpoint(&mut b, &path).unwrap();
    assert_identical(&a, &b);

    a.run(m).unwrap();
    b.run(m).unwrap();
    assert_identical(&a, &b);
    // The continuation did something worth comparing.
    assert!(a.step_count() == n + 7 + m);
    // A second checkpoint of the continued runs is byte-identical too.
    assert_eq!(checkpoint_bytes(&a), checkpoint_bytes(&b));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn restart_bit_identical_constant_torque_rolling() {
    restart_is_bit_identical(RollingModel::ConstantTorque, 400, 600);
}

#[test]
fn restart_bit_identical_epsd_rolling() {
    restart_is_bit_identical(RollingModel::Epsd { viscous_damping: 0.3 }, 300, 400);
}

#[test]
fn bonds_break_across_the_restart() {
    // The bonded block hits the floor after the checkpoint: breakage after a restart matches too.
    let (mut a, _) = scene(RollingModel::ConstantTorque);
    a.run(50).unwrap();
    let bytes = checkpoint_bytes(&a);
    let broken_before = a.bonds_broken();
    let (mut b, _) = scene(RollingModel::ConstantTorque);
    restore_bytes(&mut b, &bytes).unwrap();
    a.run(1500).unwrap();
    b.run(1500).unwrap();
    assert!(a.bonds_broken() > broken_before, "no bond broke after the checkpoint");
    assert_identical(&a, &b);
}

#[test]
fn checkpoint_before_the_first_step() {
    let (a0, _) = scene(RollingModel::ConstantTorque);
    let bytes = checkpoint_bytes(&a0);
    let (mut a, _) = scene(RollingModel::ConstantTorque);
    let (mut b, _) = scene(RollingModel::ConstantTorque);
    b.run(5).unwrap();
    restore_bytes(&mut b, &bytes).unwrap();
    a.run(200).unwrap();
    b.run(200).unwrap();
    assert_identical(&a, &b);
}

#[test]
fn crc32_matches_the_standard_check_value() {
    // CRC-32/ISO-HDLC check value of "123456789" (the catalogue value zlib's crc32 gives).
    assert_eq!(checkpoint::crc32(b"123456789"), 0xCBF4_3926);
    assert_eq!(checkpoint::crc32(b""), 0);
}

#[test]
fn header_layout() {
    let (mut a, _) = scene(RollingModel::ConstantTorque);
    a.run(10).unwrap();
    let b = checkpoint_bytes(&a);
    assert_eq!(&b[..8], b"SHVLCKPT");
    assert_eq!(u32::from_le_bytes(b[8..12].try_into().unwrap()), checkpoint::VERSION);
    let len = u64::from_le_bytes(b[12..20].try_into().unwrap()) as usize;
    assert_eq!(b.len(), 20 + len + 4);
    let crc = u32::from_le_bytes(b[b.len() - 4..].try_into().unwrap());
    assert_eq!(crc, checkpoint::crc32(&b[..b.len() - 4]));
}

#[test]
fn damaged_checkpoints_are_errors_and_leave_the_simulation_unchanged() {
    let (mut a, _) = scene(RollingModel::ConstantTorque);
    a.run(100).unwrap();
    let good = checkpoint_bytes(&a);
    let (mut b, _) = scene(RollingModel::ConstantTorque);
    b.run(20).unwrap();
    let before = checkpoint_bytes(&b);

    // Single flipped bytes anywhere past the magic: header, payload, CRC.
    let n = good.len();
    let mut positions: Vec<usize> = (8..40).collect();
    positions.extend((40..n).step_by(n / 300 + 1));
    positions.extend(n - 8..n);
    for &k in &positions {
        for mask in [0x01u8, 0x80, 0xFF] {
            let mut bad = good.clone();
            bad[k] ^= mask;
            let e = restore_bytes(&mut b, &bad).expect_err(&format!("byte {k} ^ {mask:#x} accepted"));
            assert!(
                matches!(
                    e,
                    CheckpointError::CrcMismatch { .. }
                        | CheckpointError::Truncated { .. }
                        | CheckpointError::Malformed(_)
                ),
                "byte {k}: {e:?}"
            );
        }
    }
    // Wrong magic.
    let mut bad = good.clone();
    bad[0] = b'X';
    assert_eq!(restore_bytes(&mut b, &bad), Err(CheckpointError::NotACheckpoint));
    assert_eq!(restore_bytes(&mut b, b"hello"), Err(CheckpointError::NotACheckpoint));
    // Truncated.
    for cut in [20, 100, n - 1] {
        assert!(matches!(
            restore_bytes(&mut b, &good[..cut]),
            Err(CheckpointError::Truncated { .. })
        ));
    }
    // A future version with a valid CRC.
    let mut future = good[..n - 4].to_vec();
    future[8..12].copy_from_slice(&(checkpoint::VERSION + 1).to_le_bytes());
    let crc = checkpoint::crc32(&future);
    future.extend_from_slice(&crc.to_le_bytes());
    assert_eq!(
        restore_bytes(&mut b, &future),
        Err(CheckpointError::UnsupportedVersion {
            found: checkpoint::VERSION + 1,
            supported: checkpoint::VERSION
        })
    );
    // A next id beyond the engine's (a crafted file; its bond table would take 16 GiB), CRC valid.
    let mut huge = good[..n - 4].to_vec();
    huge[28..32].copy_from_slice(&u32::MAX.to_le_bytes());
    let crc = checkpoint::crc32(&huge);
    huge.extend_from_slice(&crc.to_le_bytes());
    let e = restore_bytes(&mut b, &huge).unwrap_err();
    assert!(e.to_string().contains("next particle id 4294967295"), "{e}");
    // Nothing of that touched b.
    assert_eq!(checkpoint_bytes(&b), before);
    // The error message names the problem.
    let mut bad = good.clone();
    bad[n / 2] ^= 1;
    let msg = restore_bytes(&mut b, &bad).unwrap_err().to_string();
    assert!(msg.contains("corrupt") && msg.contains("CRC-32"), "{msg}");
    // From a file, the error names the file.
    let dir = temp_dir("ckpt-damaged");
    let path = dir.join("bad.ckpt");
    std::fs::write(&path, &bad).unwrap();
    let msg = read_checkpoint(&mut b, &path).unwrap_err().to_string();
    assert!(msg.contains("bad.ckpt") && msg.contains("corrupt"), "{msg}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn restoring_into_a_different_configuration_is_refused() {
    let (mut a, _) = scene(RollingModel::ConstantTorque);
    a.run(10).unwrap();
    let bytes = checkpoint_bytes(&a);
    let (mut b, _) = scene(RollingModel::Epsd { viscous_damping: 0.3 });
    assert_eq!(restore_bytes(&mut b, &bytes), Err(CheckpointError::ConfigMismatch));
}

#[test]
fn restart_bit_identical_with_moving_mesh_and_box_walls() {
    let mut a = scene_with_walls(RollingModel::ConstantTorque);
    a.run(600).unwrap();
    assert!(a.wall_contact_count() > 0, "no wall contact history at the checkpoint");
    let bytes = checkpoint_bytes(&a);
    let mut b = scene_with_walls(RollingModel::ConstantTorque);
    b.run(2).unwrap();
    restore_bytes(&mut b, &bytes).unwrap();
    assert_identical(&a, &b);
    let (mut box_loaded, mut blade_loaded) = (false, false);
    for _ in 0..50 {
        a.run(10).unwrap();
        b.run(10).unwrap();
        box_loaded |= a.walls()[0].force().norm() > 0.0;
        blade_loaded |= a.walls()[1].facet_forces().unwrap().iter().any(|f| f.norm() > 0.0);
    }
    assert_identical(&a, &b);
    // Both walls carried load during the continuation.
    assert!(box_loaded && blade_loaded);
    assert_eq!(checkpoint_bytes(&a), checkpoint_bytes(&b));
    // Walls are part of the configuration: a simulation without them is refused.
    let (mut c, _) = scene(RollingModel::ConstantTorque);
    assert_eq!(restore_bytes(&mut c, &bytes), Err(CheckpointError::ConfigMismatch));
}
