//! Checkpoint and restart, bit for bit.
//!
//! A checkpoint holds the complete mutable state of a [`Simulation`]: the particle arrays in their
//! storage order (the order of force summation, so restoring it reproduces every rounding),
//! forces and torques of the last evaluation (the first half kick after a restart uses them),
//! particle–particle, particle–plane and particle–wall contact history (tangential spring, EPSD
//! rolling torque), wall poses (origin, body axes), velocities, loads and facet forces,
//! the bonds with their incremental forces and moments, bond bookkeeping and counts, plane poses
//! and loads, time, step counter, time step and its check report. The engine has no random number
//! generator, so there is no RNG state (particle generation lives outside [`Simulation`]).
//!
//! Materials and options are **not** stored: the restart builds a fresh [`Simulation`] from the
//! same scene and restores into it. A 64-bit fingerprint of their exact values (`{:?}` of f64 is
//! round-trip exact) is stored and checked, so restoring into a differently configured simulation
//! is [`CheckpointError::ConfigMismatch`] rather than a silently different run.
//!
//! File layout (all little-endian):
//!
//! | offset | size | content |
//! |---|---|---|
//! | 0 | 8 | magic `SHVLCKPT` |
//! | 8 | 4 | format version (u32, currently [`VERSION`]) |
//! | 12 | 8 | payload length L (u64) |
//! | 20 | L | payload |
//! | 20 + L | 4 | CRC-32 (IEEE 802.3, as zlib's `crc32`) of bytes 0 .. 20 + L |
//!
//! f64 values are stored as their IEEE-754 bit patterns, so NaN payloads and signed zeros survive.

use std::path::Path;

use thiserror::Error;

use super::{io_err, write_atomic, OutputError};
use crate::bond::{Bond, BondCounts, BreakMode, BrokenBond};
use crate::contact::ContactHistory;
use crate::geometry::{Plane, WallState};
use crate::particles::Particles;
use crate::sim::{Simulation, TimeStepReport};
use crate::vec3::Vec3;

/// File magic.
pub const MAGIC: [u8; 8] = *b"SHVLCKPT";
/// Current format version.
pub const VERSION: u32 = 2;
const HEADER: usize = 20;

/// Why a checkpoint cannot be restored.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CheckpointError {
    /// The data does not start with the checkpoint magic.
    #[error("not a shovel-sim checkpoint (bad magic)")]
    NotACheckpoint,
    /// The data is shorter than its header says.
    #[error("checkpoint truncated: {found} bytes, expected {expected}")]
    Truncated {
        /// Bytes expected.
        expected: u64,
        /// Bytes present.
        found: u64,
    },
    /// The CRC-32 does not match: the file is corrupt.
    #[error("checkpoint corrupt: CRC-32 {computed:#010x} does not match the stored {stored:#010x}")]
    CrcMismatch {
        /// CRC stored in the file.
        stored: u32,
        /// CRC of the data read.
        computed: u32,
    },
    /// A format version this build cannot read.
    #[error("checkpoint format version {found} is not supported (this build reads version {supported})")]
    UnsupportedVersion {
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
    /// The simulation to restore into has different materials or options than the one saved.
    #[error("checkpoint was written by a simulation with different materials or options")]
    ConfigMismatch,
    /// The payload is inconsistent (an internal count or reference is out of range).
    #[error("checkpoint payload malformed: {0}")]
    Malformed(String),
}

/// Complete mutable state of a simulation (crate internal; built and consumed in `sim.rs`).
#[derive(Debug, Clone)]
pub(crate) struct SimState {
    pub particles: Particles,
    pub planes: Vec<Plane>,
    pub walls: Vec<WallState>,
    pub wall_contacts: Vec<((u32, u32, u32), ContactHistory)>,
    pub pp_contacts: Vec<(u64, ContactHistory)>,
    pub pw_contacts: Vec<(u64, ContactHistory)>,
    pub next_id: u32,
    pub dt: f64,
    pub time: f64,
    pub steps: u64,
    pub prepared: bool,
    pub max_gap: f64,
    pub report: Option<TimeStepReport>,
    pub bonds: Vec<Bond>,
    pub bonds_formed: Vec<bool>,
    pub bonds_active: bool,
    pub broken_total: u64,
    pub formed_step: usize,
    pub events: Vec<BrokenBond>,
    pub counts: BondCounts,
    pub history: Vec<BondCounts>,
}

/// CRC-32 (IEEE 802.3, zlib's), the firmware's implementation: one CRC for the whole project.
pub use shovel_firmware::crc::crc32;

/// FNV-1a 64 of the exact configuration (materials and options).
fn config_fingerprint(sim: &Simulation) -> u64 {
    // Thread count and `--force` do not change results: a run may restart with others.
    let mut opts = *sim.options();
    opts.threads = 0;
    opts.allow_large_time_step = false;
    let mut text = format!("{:?}|{:?}|{}", sim.materials(), opts, sim.walls().len());
    for w in sim.walls() {
        text.push('|');
        text.push_str(&w.static_description());
    }
    crate::fingerprint::fnv1a(crate::fingerprint::FNV_OFFSET, text.as_bytes())
}

/// The checkpoint of `sim` as bytes (layout in the [module docs](self)).
pub fn checkpoint_bytes(sim: &Simulation) -> Vec<u8> {
    let mut w = Enc(Vec::with_capacity(checkpoint_size_hint(sim)));
    encode_checkpoint(&mut w, sim);
    w.0
}

/// Roughly the bytes of `sim`'s checkpoint (a capacity to reserve).
pub(crate) fn checkpoint_size_hint(sim: &Simulation) -> usize {
    // Per particle 198 bytes, per contact 56 (60 on a wall), per bond 104: reserved once, the
    // buffer of a study-sized state (hundreds of MB) is never regrown and copied.
    let contacts = sim.particle_contact_count() + sim.plane_contact_count() + sim.wall_contact_count();
    HEADER + 4 + 4096 + sim.particles().len() * 200 + contacts * 60 + sim.bonds().len() * 104
}

/// Appends the checkpoint of `sim` (framed: magic, version, length, payload, CRC) to `w`.
pub(crate) fn encode_checkpoint(w: &mut Enc, sim: &Simulation) {
    let s = sim.export_state();
    let start = w.begin_frame();
    w.u64(config_fingerprint(sim));
    w.u32(s.next_id);
    w.f64(s.dt);
    w.f64(s.time);
    w.u64(s.steps);
    w.bool(s.prepared);
    w.f64(s.max_gap);
    match &s.report {
        None => w.bool(false),
        Some(r) => {
            w.bool(true);
            w.f64(r.dt);
            w.f64(r.rayleigh);
            w.opt_f64(r.hertz_contact_time);
            w.opt_f64(r.bond_period);
            w.opt_f64(r.bond_stability_limit);
            w.strs(&r.warnings);
        }
    }
    let p = &s.particles;
    w.u64(p.len() as u64);
    for &x in &p.id {
        w.u32(x);
    }
    for v in [
        &p.position,
        &p.velocity,
        &p.angular_velocity,
        &p.force,
        &p.torque,
        &p.ext_force,
        &p.ext_torque,
    ] {
        for &x in v.iter() {
            w.vec3(x);
        }
    }
    for v in [&p.radius, &p.inv_mass, &p.inv_inertia] {
        for &x in v.iter() {
            w.f64(x);
        }
    }
    for &m in &p.material {
        w.u16(m);
    }
    w.u64(s.planes.len() as u64);
    for pl in &s.planes {
        w.vec3(pl.point());
        w.vec3(pl.normal());
        w.u16(pl.material);
        w.vec3(pl.velocity);
        w.vec3(pl.angular_velocity);
        w.vec3(pl.force);
        w.vec3(pl.torque);
    }
    w.u64(s.walls.len() as u64);
    for ws in &s.walls {
        w.vec3(ws.origin);
        for a in ws.axes {
            w.vec3(a);
        }
        w.vec3(ws.velocity);
        w.vec3(ws.angular_velocity);
        w.vec3(ws.force);
        w.vec3(ws.torque);
        w.u32(ws.enabled as u32);
        w.u64(ws.facet_forces.len() as u64);
        for &f in &ws.facet_forces {
            w.vec3(f);
        }
    }
    w.u64(s.wall_contacts.len() as u64);
    for ((a, b, c), h) in &s.wall_contacts {
        w.u32(*a);
        w.u32(*b);
        w.u32(*c);
        w.vec3(h.shear);
        w.vec3(h.rolling);
    }
    for c in [&s.pp_contacts, &s.pw_contacts] {
        w.u64(c.len() as u64);
        for (k, h) in c.iter() {
            w.u64(*k);
            w.vec3(h.shear);
            w.vec3(h.rolling);
        }
    }
    w.u64(s.bonds.len() as u64);
    for b in &s.bonds {
        w.u32(b.i);
        w.u32(b.j);
        w.f64(b.radius);
        w.vec3(b.normal);
        w.f64(b.fn_);
        w.vec3(b.ft);
        w.f64(b.mn);
        w.vec3(b.mb);
    }
    w.u64(s.bonds_formed.len() as u64);
    for &f in &s.bonds_formed {
        w.bool(f);
    }
    w.bool(s.bonds_active);
    w.u64(s.broken_total);
    w.u64(s.formed_step as u64);
    w.u64(s.events.len() as u64);
    for e in &s.events {
        w.u32(e.ids.0);
        w.u32(e.ids.1);
        w.u64(e.step);
        w.f64(e.time);
        w.u8(match e.mode {
            BreakMode::Normal => 0,
            BreakMode::Shear => 1,
        });
        w.f64(e.normal_stress);
        w.f64(e.shear_stress);
    }
    w.counts(&s.counts);
    w.u64(s.history.len() as u64);
    for c in &s.history {
        w.counts(c);
    }

    w.end_frame(start, MAGIC, VERSION);
}

/// `payload` framed as the module docs lay out: magic, version, length, payload, CRC-32 (shared
/// with the soil bin's checkpoint, which wraps one of these; its tests re-frame damaged payloads).
#[cfg(test)]
pub(crate) fn seal(magic: [u8; 8], version: u32, payload: &[u8]) -> Vec<u8> {
    let mut w = Enc(Vec::with_capacity(HEADER + payload.len() + 4));
    let start = w.begin_frame();
    w.0.extend_from_slice(payload);
    w.end_frame(start, magic, version);
    w.0
}

/// The payload of a [`seal`]ed `bytes`, after checking magic, length, CRC and version.
pub(crate) fn unseal(magic: [u8; 8], version: u32, bytes: &[u8]) -> Result<&[u8], CheckpointError> {
    if bytes.len() < 8 || bytes[..8] != magic {
        return Err(CheckpointError::NotACheckpoint);
    }
    if bytes.len() < HEADER + 4 {
        return Err(CheckpointError::Truncated {
            expected: (HEADER + 4) as u64,
            found: bytes.len() as u64,
        });
    }
    let len = u64::from_le_bytes(bytes[12..20].try_into().unwrap_or([0; 8]));
    let expected = len.saturating_add((HEADER + 4) as u64);
    if (bytes.len() as u64) < expected {
        return Err(CheckpointError::Truncated {
            expected,
            found: bytes.len() as u64,
        });
    }
    // The CRC covers the header too, so a flipped version or length byte reads as corruption.
    let end = if (bytes.len() as u64) == expected {
        HEADER + len as usize
    } else {
        // Longer than announced: either the length field or the file is damaged.
        return Err(CheckpointError::Malformed(format!(
            "{} bytes, but the header announces {expected}",
            bytes.len()
        )));
    };
    let stored = u32::from_le_bytes(bytes[end..end + 4].try_into().unwrap_or([0; 4]));
    let computed = crc32(&bytes[..end]);
    if stored != computed {
        return Err(CheckpointError::CrcMismatch { stored, computed });
    }
    let found = u32::from_le_bytes(bytes[8..12].try_into().unwrap_or([0; 4]));
    if found != version {
        return Err(CheckpointError::UnsupportedVersion {
            found,
            supported: version,
        });
    }
    Ok(&bytes[HEADER..end])
}

/// Replaces the whole state of `sim` by the checkpoint in `bytes`.
///
/// `sim` must have been built with the same materials and options as the simulation saved
/// (a fresh [`Simulation::new`] from the same scene); its particles, planes and history are
/// replaced. Nothing is changed when an error is returned.
pub fn restore_bytes(sim: &mut Simulation, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut r = Dec {
        b: unseal(MAGIC, VERSION, bytes)?,
        pos: 0,
    };
    if r.u64()? != config_fingerprint(sim) {
        return Err(CheckpointError::ConfigMismatch);
    }
    let s = decode_state(&mut r, sim)?;
    if r.pos != r.b.len() {
        return Err(CheckpointError::Malformed(format!(
            "{} trailing payload bytes",
            r.b.len() - r.pos
        )));
    }
    sim.import_state(s);
    Ok(())
}

fn decode_state(r: &mut Dec<'_>, sim: &Simulation) -> Result<SimState, CheckpointError> {
    let bad = |m: String| CheckpointError::Malformed(m);
    let n_mat = sim.materials().len();
    let next_id = r.u32()?;
    if next_id > crate::MAX_PARTICLE_IDS {
        // The bond step's id → slot table is as long as the largest id.
        return Err(bad(format!(
            "next particle id {next_id} above the engine's {} ids",
            crate::MAX_PARTICLE_IDS
        )));
    }
    let dt = r.f64()?;
    let time = r.f64()?;
    let steps = r.u64()?;
    let prepared = r.bool()?;
    let max_gap = r.f64()?;
    let report = if r.bool()? {
        let dt = r.f64()?;
        let rayleigh = r.f64()?;
        let hertz_contact_time = r.opt_f64()?;
        let bond_period = r.opt_f64()?;
        let bond_stability_limit = r.opt_f64()?;
        let warnings = r.strings()?;
        Some(TimeStepReport {
            dt,
            rayleigh,
            hertz_contact_time,
            bond_period,
            bond_stability_limit,
            warnings,
        })
    } else {
        None
    };

    // Particles: 4 + 7·24 + 3·8 + 2 bytes each.
    let n = r.count(4 + 7 * 24 + 3 * 8 + 2)?;
    let id: Vec<u32> = (0..n).map(|_| r.u32()).collect::<Result<_, _>>()?;
    let mut vecs: Vec<Vec<Vec3>> = Vec::with_capacity(7);
    for _ in 0..7 {
        vecs.push((0..n).map(|_| r.vec3()).collect::<Result<_, _>>()?);
    }
    let mut scal: Vec<Vec<f64>> = Vec::with_capacity(3);
    for _ in 0..3 {
        scal.push((0..n).map(|_| r.f64()).collect::<Result<_, _>>()?);
    }
    let material: Vec<u16> = (0..n).map(|_| r.u16()).collect::<Result<_, _>>()?;
    let mut vecs = vecs.into_iter();
    let mut next = || vecs.next().unwrap_or_default();
    let mut scal = scal.into_iter();
    // A struct literal, not `..Default::default()`: a field added to `Particles` must be added here.
    let mut p = Particles {
        id,
        position: next(),
        velocity: next(),
        angular_velocity: next(),
        force: next(),
        torque: next(),
        ext_force: next(),
        ext_torque: next(),
        radius: scal.next().unwrap_or_default(),
        inv_mass: scal.next().unwrap_or_default(),
        inv_inertia: scal.next().unwrap_or_default(),
        material,
        max_radius: 0.0,
        layout: crate::particles::new_layout(),
    };
    p.refresh_max_radius();
    if let Some(&m) = p.material.iter().find(|&&m| m as usize >= n_mat) {
        return Err(bad(format!("particle material {m}, but {n_mat} materials are defined")));
    }
    // Ids must be unique and below next_id: the bond update indexes by id.
    let mut seen = p.id.clone();
    seen.sort_unstable();
    if let Some(w) = seen.windows(2).find(|w| w[0] == w[1]) {
        return Err(bad(format!("particle id {} duplicated", w[0])));
    }
    if let Some(&id) = seen.last().filter(|&&id| id >= next_id) {
        return Err(bad(format!("particle id {id} not below the next id {next_id}")));
    }

    let np = r.count(6 * 24 + 2)?;
    let mut planes = Vec::with_capacity(np);
    for _ in 0..np {
        let point = r.vec3()?;
        let normal = r.vec3()?;
        let material = r.u16()?;
        if material as usize >= n_mat {
            return Err(bad(format!(
                "plane material {material}, but {n_mat} materials are defined"
            )));
        }
        let velocity = r.vec3()?;
        let angular_velocity = r.vec3()?;
        let force = r.vec3()?;
        let torque = r.vec3()?;
        planes.push(Plane::from_raw(
            point,
            normal,
            material,
            velocity,
            angular_velocity,
            force,
            torque,
        ));
    }
    let nw = r.count(9 * 24 + 8)?;
    if nw != sim.walls().len() {
        return Err(bad(format!("{nw} walls, the simulation has {}", sim.walls().len())));
    }
    let mut walls = Vec::with_capacity(nw);
    for _ in 0..nw {
        let origin = r.vec3()?;
        let axes = [r.vec3()?, r.vec3()?, r.vec3()?];
        let velocity = r.vec3()?;
        let angular_velocity = r.vec3()?;
        let force = r.vec3()?;
        let torque = r.vec3()?;
        let enabled = match r.u32()? {
            0 => false,
            1 => true,
            x => return Err(bad(format!("wall enabled flag {x}"))),
        };
        let nf = r.count(24)?;
        let facet_forces = (0..nf).map(|_| r.vec3()).collect::<Result<_, _>>()?;
        walls.push(WallState {
            origin,
            axes,
            velocity,
            angular_velocity,
            force,
            torque,
            enabled,
            facet_forces,
        });
    }
    let nwc = r.count(12 + 48)?;
    let mut wall_contacts = Vec::with_capacity(nwc);
    for _ in 0..nwc {
        let key = (r.u32()?, r.u32()?, r.u32()?);
        let shear = r.vec3()?;
        let rolling = r.vec3()?;
        wall_contacts.push((key, ContactHistory { shear, rolling }));
    }
    let mut contacts = || -> Result<Vec<(u64, ContactHistory)>, CheckpointError> {
        let nc = r.count(8 + 48)?;
        (0..nc)
            .map(|_| {
                let k = r.u64()?;
                let shear = r.vec3()?;
                let rolling = r.vec3()?;
                Ok((k, ContactHistory { shear, rolling }))
            })
            .collect()
    };
    let pp_contacts = contacts()?;
    let pw_contacts = contacts()?;

    let nb = r.count(8 + 8 * 3 + 24 * 3)?;
    let mut bonds = Vec::with_capacity(nb);
    for _ in 0..nb {
        let i = r.u32()?;
        let j = r.u32()?;
        for id in [i, j] {
            if seen.binary_search(&id).is_err() {
                return Err(bad(format!("bond refers to missing particle id {id}")));
            }
        }
        let mut b = Bond::new(i, j, Vec3::ZERO, 0.0);
        b.radius = r.f64()?;
        b.normal = r.vec3()?;
        b.fn_ = r.f64()?;
        b.ft = r.vec3()?;
        b.mn = r.f64()?;
        b.mb = r.vec3()?;
        bonds.push(b);
    }
    let nf = r.count(1)?;
    let bonds_formed = (0..nf).map(|_| r.bool()).collect::<Result<_, _>>()?;
    let bonds_active = r.bool()?;
    let broken_total = r.u64()?;
    let formed_step = usize::try_from(r.u64()?).map_err(|_| bad("formed count".into()))?;
    let ne = r.count(8 + 8 + 8 + 1 + 16)?;
    let mut events = Vec::with_capacity(ne);
    for _ in 0..ne {
        let ids = (r.u32()?, r.u32()?);
        let step = r.u64()?;
        let time = r.f64()?;
        let mode = match r.u8()? {
            0 => BreakMode::Normal,
            1 => BreakMode::Shear,
            x => return Err(bad(format!("break mode {x}"))),
        };
        events.push(BrokenBond {
            ids,
            step,
            time,
            mode,
            normal_stress: r.f64()?,
            shear_stress: r.f64()?,
        });
    }
    let counts = r.counts()?;
    let nh = r.count(48)?;
    let history = (0..nh).map(|_| r.counts()).collect::<Result<_, _>>()?;
    Ok(SimState {
        particles: p,
        planes,
        walls,
        wall_contacts,
        pp_contacts,
        pw_contacts,
        next_id,
        dt,
        time,
        steps,
        prepared,
        max_gap,
        report,
        bonds,
        bonds_formed,
        bonds_active,
        broken_total,
        formed_step,
        events,
        counts,
        history,
    })
}

/// Writes the checkpoint of `sim` to `path` (atomically: temporary file and rename).
pub fn write_checkpoint(sim: &Simulation, path: impl AsRef<Path>) -> Result<(), OutputError> {
    write_atomic(path.as_ref(), &checkpoint_bytes(sim))
}

/// Restores `sim` from the checkpoint file at `path` (see [`restore_bytes`]).
pub fn read_checkpoint(sim: &mut Simulation, path: impl AsRef<Path>) -> Result<(), OutputError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    restore_bytes(sim, &bytes).map_err(|source| OutputError::Checkpoint {
        path: path.to_path_buf(),
        source,
    })
}

/// Little-endian encoder of a checkpoint payload.
pub(crate) struct Enc(pub(crate) Vec<u8>);

impl Enc {
    /// Starts a frame ([`seal`]'s layout) here: room for its header, returning where it starts.
    /// The payload is then written in place, so a study-sized state (hundreds of MB) is not copied.
    pub(crate) fn begin_frame(&mut self) -> usize {
        let start = self.0.len();
        self.0.resize(start + HEADER, 0);
        start
    }
    /// Ends the frame begun at `start`: its header filled in, its CRC-32 appended.
    pub(crate) fn end_frame(&mut self, start: usize, magic: [u8; 8], version: u32) {
        let len = (self.0.len() - start - HEADER) as u64;
        let head = &mut self.0[start..start + HEADER];
        head[..8].copy_from_slice(&magic);
        head[8..12].copy_from_slice(&version.to_le_bytes());
        head[12..].copy_from_slice(&len.to_le_bytes());
        let crc = crc32(&self.0[start..]);
        self.0.extend_from_slice(&crc.to_le_bytes());
    }
    pub(crate) fn u8(&mut self, x: u8) {
        self.0.push(x);
    }
    pub(crate) fn bool(&mut self, x: bool) {
        self.0.push(x as u8);
    }
    fn u16(&mut self, x: u16) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn u32(&mut self, x: u32) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    pub(crate) fn u64(&mut self, x: u64) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    pub(crate) fn f64(&mut self, x: f64) {
        self.u64(x.to_bits());
    }
    fn opt_f64(&mut self, x: Option<f64>) {
        self.bool(x.is_some());
        self.f64(x.unwrap_or(0.0));
    }
    pub(crate) fn str(&mut self, s: &str) {
        self.u64(s.len() as u64);
        self.0.extend_from_slice(s.as_bytes());
    }
    pub(crate) fn strs(&mut self, v: &[String]) {
        self.u64(v.len() as u64);
        for s in v {
            self.str(s);
        }
    }
    pub(crate) fn vec3(&mut self, v: Vec3) {
        self.f64(v.x);
        self.f64(v.y);
        self.f64(v.z);
    }
    fn counts(&mut self, c: &BondCounts) {
        self.u64(c.step);
        self.f64(c.time);
        self.u64(c.intact as u64);
        self.u64(c.broken_total);
        self.u64(c.formed as u64);
        self.u64(c.broken as u64);
    }
}

/// Decoder of a checkpoint payload; every read checks the length left.
pub(crate) struct Dec<'a> {
    pub(crate) b: &'a [u8],
    pub(crate) pos: usize,
}

impl<'a> Dec<'a> {
    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], CheckpointError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.b.len()).ok_or_else(|| {
            CheckpointError::Malformed(format!("payload ends before byte {}", self.pos.saturating_add(n)))
        })?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self) -> Result<[u8; N], CheckpointError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    pub(crate) fn u8(&mut self) -> Result<u8, CheckpointError> {
        Ok(self.arr::<1>()?[0])
    }
    pub(crate) fn bool(&mut self) -> Result<bool, CheckpointError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            x => Err(CheckpointError::Malformed(format!("boolean byte {x}"))),
        }
    }
    fn u16(&mut self) -> Result<u16, CheckpointError> {
        Ok(u16::from_le_bytes(self.arr()?))
    }
    fn u32(&mut self) -> Result<u32, CheckpointError> {
        Ok(u32::from_le_bytes(self.arr()?))
    }
    pub(crate) fn u64(&mut self) -> Result<u64, CheckpointError> {
        Ok(u64::from_le_bytes(self.arr()?))
    }
    pub(crate) fn f64(&mut self) -> Result<f64, CheckpointError> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn opt_f64(&mut self) -> Result<Option<f64>, CheckpointError> {
        let some = self.bool()?;
        let x = self.f64()?;
        Ok(some.then_some(x))
    }
    pub(crate) fn string(&mut self) -> Result<String, CheckpointError> {
        let n = self.count(1)?;
        String::from_utf8(self.take(n)?.to_vec()).map_err(|_| CheckpointError::Malformed("text is not UTF-8".into()))
    }
    pub(crate) fn strings(&mut self) -> Result<Vec<String>, CheckpointError> {
        let n = self.count(8)?;
        (0..n).map(|_| self.string()).collect()
    }
    pub(crate) fn vec3(&mut self) -> Result<Vec3, CheckpointError> {
        Ok(Vec3::new(self.f64()?, self.f64()?, self.f64()?))
    }
    fn counts(&mut self) -> Result<BondCounts, CheckpointError> {
        let usz = |x: u64| usize::try_from(x).map_err(|_| CheckpointError::Malformed("count".into()));
        Ok(BondCounts {
            step: self.u64()?,
            time: self.f64()?,
            intact: usz(self.u64()?)?,
            broken_total: self.u64()?,
            formed: usz(self.u64()?)?,
            broken: usz(self.u64()?)?,
        })
    }
    /// A count of items of at least `min_size` bytes each, rejected when the rest of the payload
    /// cannot hold them (so a damaged count cannot trigger a huge allocation).
    pub(crate) fn count(&mut self, min_size: usize) -> Result<usize, CheckpointError> {
        let n = self.u64()?;
        let rest = (self.b.len() - self.pos) as u64;
        if n.saturating_mul(min_size.max(1) as u64) > rest {
            return Err(CheckpointError::Malformed(format!(
                "count {n} exceeds the {rest} remaining bytes"
            )));
        }
        Ok(n as usize)
    }
}
