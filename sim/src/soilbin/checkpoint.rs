//! Checkpoint and restart of a soil-bin run, so a study-sized bin (hours) can be run in parts
//! and survive a crash.
//!
//! A run checkpoints after each layer of the bed, when the cut is about to begin, and during the
//! cut every [`Checkpointing::every`] of wall time (at a recorded sample). The file holds the
//! bin it was written for, where the run stands (layers built; or the bed's surface, density
//! profile and counts and the cut's steps and samples) and the engine's own checkpoint of the
//! simulation ([`crate::output::checkpoint_bytes`]), framed the same way (magic `SHVLSBIN`,
//! version, length, payload, CRC-32) and written atomically. A resumed run continues bit for bit:
//! its trace equals the uninterrupted run's (tested). While the bed is built the checkpoints come
//! only at layer ends, so a stop waits for the next one (or for the cut's start, after the
//! bonding rest); a run killed inside a layer resumes from the layer's start. Resume with the
//! same build: the file does not record the engine's version.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::{
    cut_plan, drive, empty_bed, layers_top, run_end, start_cut, BedMeta, Flow, Layers, Point, SoilBin, SoilBinError,
    SoilBinResult, Stage, Start, ToolSample,
};
use crate::output::checkpoint::{checkpoint_size_hint, encode_checkpoint, unseal, Dec, Enc};
use crate::output::{restore_bytes, CheckpointError, OutputError};
use crate::sim::Simulation;

/// File magic of a soil-bin checkpoint.
pub(crate) const MAGIC: [u8; 8] = *b"SHVLSBIN";
/// Its format version.
pub(crate) const VERSION: u32 = 1;

/// Where a soil-bin run keeps its checkpoint, how often during the cut, and when to stop.
#[derive(Debug, Clone)]
pub struct Checkpointing {
    /// The checkpoint file (replaced at every checkpoint; left in place when the run finishes,
    /// for the caller to remove once it has saved the result).
    pub path: PathBuf,
    /// Wall time between checkpoints during the cut (zero: at every recorded sample).
    pub every: Duration,
    /// Checkpoint and stop at the first checkpoint opportunity at or after this instant.
    pub stop_at: Option<Instant>,
}

/// Where a checkpointed run stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunPoint {
    /// Building the bed, or cutting.
    pub stage: Stage,
    /// Simulated time (s).
    pub time: f64,
    /// End time of the whole run (s).
    pub end_time: f64,
    /// Layers of the bed built.
    pub layers_done: usize,
    /// Samples of the cut recorded.
    pub samples: usize,
}

/// How a checkpointed run ended.
#[derive(Debug)]
pub enum RunEnd {
    /// The cut finished.
    Finished(SoilBinResult),
    /// Stopped at [`Checkpointing::stop_at`], with a checkpoint to resume from.
    Stopped(RunPoint),
}

/// A soil-bin run that checkpoints as it goes and resumes from its checkpoint file when one is
/// there (written for the same bin).
#[derive(Debug)]
pub struct ResumableRun {
    bin: SoilBin,
    ckpt: Checkpointing,
    resumed: Option<RunPoint>,
    start: Start,
}

impl ResumableRun {
    /// A run of `bin` checkpointed as `ckpt` says; an existing checkpoint file is read and
    /// checked here (written for a different bin, or damaged: an error naming the file).
    pub fn open(bin: &SoilBin, ckpt: Checkpointing) -> Result<Self, SoilBinError> {
        bin.validate()?;
        prepare_dir(&ckpt.path)?;
        let (resumed, start) = match std::fs::read(&ckpt.path) {
            Ok(bytes) => {
                let (p, start) = load(bin, &bytes, &ckpt.path)?;
                (Some(p), start)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => (None, Start::Fresh),
            Err(e) => {
                return Err(SoilBinError::Output(OutputError::Io {
                    path: ckpt.path.clone(),
                    source: e,
                }))
            }
        };
        Ok(ResumableRun {
            bin: bin.clone(),
            ckpt,
            resumed,
            start,
        })
    }

    /// Where the run resumes, if it resumes.
    pub fn resumed_at(&self) -> Option<RunPoint> {
        self.resumed
    }

    /// Runs (or goes on with) the bin, with `progress` and `sample` as
    /// [`super::run_soil_bin_with`]; `saved` hears of every checkpoint written, with the cut's
    /// samples so far (none while the bed is built).
    pub fn run(
        self,
        mut progress: impl FnMut(Stage, f64, f64),
        mut sample: impl FnMut(&Simulation) -> Result<(), OutputError>,
        mut saved: impl FnMut(&RunPoint, &[ToolSample]),
    ) -> Result<RunEnd, SoilBinError> {
        let ResumableRun { bin, ckpt, start, .. } = self;
        let mut last = Instant::now();
        let mut save = |sim: &Simulation, at: Point<'_>| -> Result<Flow, SoilBinError> {
            let stop = ckpt.stop_at.is_some_and(|t| Instant::now() >= t);
            let boundary = match at {
                Point::Layer(_) => true,
                Point::Cut(_, st) => st.step == 0,
            };
            if !(stop || boundary || last.elapsed() >= ckpt.every) {
                return Ok(Flow::Go);
            }
            let bytes = encode(&bin, sim, &at).map_err(|reason| SoilBinError::Checkpoint {
                path: ckpt.path.clone(),
                reason,
            })?;
            crate::output::write_atomic(&ckpt.path, &bytes).map_err(SoilBinError::Output)?;
            last = Instant::now();
            let p = point(&bin, sim, &at);
            saved(
                &p,
                match at {
                    Point::Cut(_, st) => &st.samples,
                    Point::Layer(_) => &[],
                },
            );
            Ok(if stop { Flow::Stop(p) } else { Flow::Go })
        };
        drive(&bin, start, &mut progress, &mut sample, &mut save)
    }
}

/// Before a run that may take hours: the checkpoint's directory must take a file now, not at the
/// first checkpoint; temporary files a killed run left mid-write (hundreds of MB each at the
/// study's size) are removed.
fn prepare_dir(path: &Path) -> Result<(), SoilBinError> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| SoilBinError::Output(OutputError::Io { path: p, source })
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    crate::output::remove_stale_temporaries(dir, Some(&name)).map_err(SoilBinError::Output)?;
    // The name `write_atomic` will give its temporary file.
    let probe = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(io(&probe))?;
    std::fs::remove_file(&probe).map_err(io(&probe))
}

fn point(bin: &SoilBin, sim: &Simulation, at: &Point<'_>) -> RunPoint {
    let (stage, layers_done, samples) = match at {
        Point::Layer(l) => (Stage::Bed, l.done, 0),
        Point::Cut(_, st) => (Stage::Cut, bin.layers, st.samples.len()),
    };
    RunPoint {
        stage,
        time: sim.time(),
        end_time: run_end(bin),
        layers_done,
        samples,
    }
}

/// The bin as a checkpoint records it: every field but the thread count, which does not change
/// results.
fn bin_key(bin: &SoilBin) -> Result<String, String> {
    toml::to_string(&SoilBin {
        threads: 0,
        ..bin.clone()
    })
    .map_err(|e| format!("the bin cannot be recorded: {e}"))
}

fn encode(bin: &SoilBin, sim: &Simulation, at: &Point<'_>) -> Result<Vec<u8>, String> {
    let mut w = Enc(Vec::with_capacity(4096 + checkpoint_size_hint(sim)));
    let frame = w.begin_frame();
    w.str(&bin_key(bin)?);
    match at {
        Point::Layer(l) => {
            w.u8(0);
            w.u64(l.done as u64);
            w.strs(&l.warnings);
            w.f64(l.wall_time_s);
        }
        Point::Cut(m, st) => {
            w.u8(1);
            w.f64(m.surface_z);
            w.u64(m.profile.len() as u64);
            for &x in &m.profile {
                w.f64(x);
            }
            w.u64(m.bonds_formed as u64);
            w.u64(m.fixed_particles as u64);
            w.strs(&m.warnings);
            w.f64(m.wall_time_s);
            w.u64(st.step);
            w.vec3(st.edge);
            w.u64(st.steps_before);
            w.f64(st.end_time);
            w.f64(st.wall_time_s);
            w.u64(st.samples.len() as u64);
            for s in &st.samples {
                for x in [s.time, s.edge_x, s.depth, s.speed, s.draft, s.vertical, s.lateral] {
                    w.f64(x);
                }
                w.u64(s.bonds_intact as u64);
            }
        }
    }
    // The engine's own framed checkpoint, written in place after its length.
    let len_at = w.0.len();
    w.u64(0);
    encode_checkpoint(&mut w, sim);
    let len = (w.0.len() - len_at - 8) as u64;
    w.0[len_at..len_at + 8].copy_from_slice(&len.to_le_bytes());
    w.end_frame(frame, MAGIC, VERSION);
    Ok(w.0)
}

/// Why a checkpoint's bin is not `bin`: the top-level fields that differ.
fn bin_difference(recorded: &str, bin: &SoilBin) -> String {
    let now = bin_key(bin).unwrap_or_default();
    let (Ok(a), Ok(b)) = (recorded.parse::<toml::Table>(), now.parse::<toml::Table>()) else {
        return "it was written for a different soil bin".into();
    };
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    let differ: Vec<&str> = keys
        .into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| k.as_str())
        .collect();
    format!(
        "it was written for a different soil bin (differing: {}); run with that bin, or delete the file to start afresh",
        differ.join(", ")
    )
}

/// The run a checkpoint file holds, checked against `bin`: errors of the file name it; errors of
/// the bin itself (a missing STL, say) come as they are.
fn load(bin: &SoilBin, bytes: &[u8], path: &Path) -> Result<(RunPoint, Start), SoilBinError> {
    let bad = |reason: String| SoilBinError::Checkpoint {
        path: path.to_path_buf(),
        reason,
    };
    let ck = |e: CheckpointError| bad(e.to_string());
    let payload = unseal(MAGIC, VERSION, bytes).map_err(|e| match e {
        CheckpointError::NotACheckpoint => bad("not a soil-bin checkpoint (bad magic)".into()),
        e => ck(e),
    })?;
    let mut r = Dec { b: payload, pos: 0 };
    let recorded = r.string().map_err(ck)?;
    if recorded != bin_key(bin).map_err(bad)? {
        return Err(bad(bin_difference(&recorded, bin)));
    }
    let usz = |x: u64| usize::try_from(x).map_err(|_| bad(format!("count {x} out of range")));
    let (mut sim, frame) = empty_bed(bin)?;
    let start = match r.u8().map_err(ck)? {
        0 => {
            let done = usz(r.u64().map_err(ck)?)?;
            if done == 0 || done > bin.layers {
                return Err(bad(format!("{done} layers built, of {}", bin.layers)));
            }
            let layers = Layers {
                done,
                top: layers_top(bin, done),
                warnings: r.strings().map_err(ck)?,
                wall_time_s: r.f64().map_err(ck)?,
            };
            read_engine(&mut r, &mut sim).map_err(ck)?;
            if sim.particles().is_empty() {
                return Err(bad(format!("{done} layers built, but no particle")));
            }
            Start::Layers(layers, sim, frame)
        }
        1 => {
            let surface_z = r.f64().map_err(ck)?;
            let n = r.count(8).map_err(ck)?;
            let profile = (0..n).map(|_| r.f64()).collect::<Result<Vec<_>, _>>().map_err(ck)?;
            let meta = BedMeta {
                bin: bin.clone(),
                gate: frame.gate,
                steel: frame.steel,
                bed_time_step: frame.steps.0,
                surface_z,
                profile,
                bonds_formed: usz(r.u64().map_err(ck)?)?,
                fixed_particles: usz(r.u64().map_err(ck)?)?,
                warnings: r.strings().map_err(ck)?,
                wall_time_s: r.f64().map_err(ck)?,
            };
            if !surface_z.is_finite() {
                return Err(bad(format!("bed surface at {surface_z} m")));
            }
            // The step and the tool as at the cut's start, so the configuration matches the saved one.
            frame.to_bonded_step(&mut sim);
            let mut st = start_cut(&meta, &mut sim, bin)?;
            st.step = r.u64().map_err(ck)?;
            st.edge = r.vec3().map_err(ck)?;
            st.steps_before = r.u64().map_err(ck)?;
            st.end_time = r.f64().map_err(ck)?;
            st.wall_time_s = r.f64().map_err(ck)?;
            let n = r.count(64).map_err(ck)?;
            for _ in 0..n {
                let mut x = [0.0; 7];
                for v in &mut x {
                    *v = r.f64().map_err(ck)?;
                }
                st.samples.push(ToolSample {
                    time: x[0],
                    edge_x: x[1],
                    depth: x[2],
                    speed: x[3],
                    draft: x[4],
                    vertical: x[5],
                    lateral: x[6],
                    bonds_intact: usz(r.u64().map_err(ck)?)?,
                });
            }
            read_engine(&mut r, &mut sim).map_err(ck)?;
            // The cut's counters must agree with the simulation and with each other: checkpoints
            // come at recorded samples, with nothing being averaged.
            let (per_sample, total) = cut_plan(bin, sim.time_step()?)?;
            let consistent = st.step < total
                && st.step % per_sample == 0
                && st.samples.len() as u64 == st.step / per_sample
                && st.steps_before.checked_add(st.step) == Some(sim.step_count())
                // The edge keeps its y, and the tool's origin follows the edge (to rounding).
                && st.edge.y == 0.5 * bin.width
                && (sim.walls()[st.tool].origin() - st.edge).norm() <= 1e-9 * (1.0 + st.edge.norm());
            if !consistent {
                return Err(bad(format!(
                    "cut at step {} of {total} with {} samples does not match the simulation's step {}",
                    st.step,
                    st.samples.len(),
                    sim.step_count()
                )));
            }
            Start::Cut(Box::new(meta), st, sim)
        }
        k => return Err(bad(format!("unknown stage {k}"))),
    };
    if r.pos != r.b.len() {
        return Err(bad(format!("{} trailing bytes", r.b.len() - r.pos)));
    }
    let at = match &start {
        Start::Layers(l, s, _) => point(bin, s, &Point::Layer(l)),
        Start::Cut(m, st, s) => point(bin, s, &Point::Cut(m, st)),
        Start::Fresh => unreachable!("a checkpoint is not a fresh start"),
    };
    Ok((at, start))
}

/// Restores the engine's checkpoint that ends the payload into `sim`.
fn read_engine(r: &mut Dec<'_>, sim: &mut Simulation) -> Result<(), CheckpointError> {
    let n = r.count(1)?;
    let engine = r.take(n)?;
    restore_bytes(sim, engine)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::checkpoint::seal;
    use proptest::prelude::*;
    use std::sync::OnceLock;

    /// A reduced bin (about 200 8 mm spheres) and its checkpoints: after each of two layers, at
    /// the cut's start and at its first sample.
    fn saved() -> &'static (SoilBin, Vec<Vec<u8>>) {
        static SAVED: OnceLock<(SoilBin, Vec<Vec<u8>>)> = OnceLock::new();
        SAVED.get_or_init(|| {
            let mut b = SoilBin::coarse();
            b.particle_radius = 0.008;
            b.length = 0.2;
            b.depth = 0.08;
            b.working_depth = 0.04;
            b.tool.length = 0.04;
            b.layers = 2;
            b.layer_settle_time = 0.02;
            b.bond_time = 0.8;
            b.bond.as_mut().expect("bonds").disk_radius = 4e-3;
            b.threads = 1;
            let path = std::env::temp_dir().join(format!("shovel-sbin-prop-{}.ckpt", std::process::id()));
            let _ = std::fs::remove_file(&path);
            let mut files = Vec::new();
            for _ in 0..4 {
                let plan = Checkpointing {
                    path: path.clone(),
                    every: Duration::ZERO,
                    stop_at: Some(Instant::now()),
                };
                let end = ResumableRun::open(&b, plan)
                    .and_then(|r| r.run(|_, _, _| {}, |_| Ok(()), |_, _| {}))
                    .expect("a part");
                assert!(matches!(end, RunEnd::Stopped(_)));
                files.push(std::fs::read(&path).expect("checkpoint"));
            }
            let _ = std::fs::remove_file(&path);
            (b, files)
        })
    }

    #[test]
    fn the_saved_checkpoints_load() {
        let (bin, files) = saved();
        let at: Vec<_> = files
            .iter()
            .map(|f| {
                let (p, _) = load(bin, f, Path::new("x.ckpt")).expect("loads");
                (p.stage, p.layers_done, p.samples)
            })
            .collect();
        assert_eq!(
            at,
            [
                (Stage::Bed, 1, 0),
                (Stage::Bed, 2, 0),
                (Stage::Cut, 2, 0),
                (Stage::Cut, 2, 1)
            ]
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// A payload damaged behind a valid frame (as a bug, not a disk, would damage it) is an
        /// error or a checkpoint, never a panic; cut short, always an error.
        #[test]
        fn damaged_payloads_are_refused_or_loaded_never_a_panic(
            which in 0usize..4,
            pos in 0usize..1 << 20,
            mask in 1u8..=255,
            cut in 0usize..1 << 20,
        ) {
            let (bin, files) = saved();
            let payload = unseal(MAGIC, VERSION, &files[which]).expect("good frame");
            // Most of a payload is the bin's text (a flip there is another bin) and the engine's
            // own checkpoint (guarded by its CRC): aim half of the flips at the run's state
            // between them.
            let key_end = 8 + u64::from_le_bytes(payload[..8].try_into().expect("8 bytes")) as usize;
            let k = if pos % 2 == 0 {
                (key_end + pos % 512).min(payload.len() - 1)
            } else {
                pos % payload.len()
            };
            let mut bad = payload.to_vec();
            bad[k] ^= mask;
            let path = Path::new("x.ckpt");
            let _ = load(bin, &seal(MAGIC, VERSION, &bad), path);
            let short = &payload[..cut % payload.len()];
            prop_assert!(load(bin, &seal(MAGIC, VERSION, short), path).is_err());
        }
    }
}
