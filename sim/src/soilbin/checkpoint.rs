//! Checkpoint and restart of a soil-bin run, so a study-sized bin (hours) can be run in parts
//! and survive a crash.
//!
//! A run checkpoints after each layer of the bed, when the cut is about to begin, and during the
//! cut every [`Checkpointing::every`] of wall time (at a recorded sample). The file holds the
//! bin it was written for, where the run stands (layers built, or the cut's steps, samples and
//! the force being averaged) and the engine's own checkpoint of the simulation
//! ([`crate::output::checkpoint_bytes`]), framed the same way (magic `SHVLSBIN`, version,
//! length, payload, CRC-32) and written atomically. A resumed run continues bit for bit: its
//! trace equals the uninterrupted run's (tested). A run stopped inside a layer resumes from the
//! layer's start, so a stop waits for the next layer boundary while the bed is built.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::{
    bond_bed, build_layers, cut_steps, empty_bed, run_end, start_cut, BedMeta, CutState, Flow, Layers, Point, SoilBin,
    SoilBinError, SoilBinResult, Stage, ToolSample,
};
use crate::output::checkpoint::{seal, unseal, Dec, Enc};
use crate::output::{checkpoint_bytes, restore_bytes, CheckpointError, OutputError};
use crate::sim::Simulation;

/// File magic of a soil-bin checkpoint.
pub const MAGIC: [u8; 8] = *b"SHVLSBIN";
/// Its format version.
pub const VERSION: u32 = 1;

/// Where a soil-bin run keeps its checkpoint, how often during the cut, and when to stop.
#[derive(Debug, Clone)]
pub struct Checkpointing {
    /// The checkpoint file (replaced at every checkpoint; removed when the run finishes).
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
    /// The cut finished (the checkpoint file is removed).
    Finished(SoilBinResult),
    /// Stopped at [`Checkpointing::stop_at`], with a checkpoint to resume from.
    Stopped(RunPoint),
}

/// A soil-bin run that checkpoints as it goes and resumes from its checkpoint file when one is
/// there (written for the same bin).
pub struct ResumableRun {
    bin: SoilBin,
    ckpt: Checkpointing,
    resumed: Option<(RunPoint, Loaded)>,
}

enum Loaded {
    Layers(Layers, Simulation),
    Cut(Box<BedMeta>, CutState, Simulation),
}

impl ResumableRun {
    /// A run of `bin` checkpointed as `ckpt` says; an existing checkpoint file is read and
    /// checked here (written for a different bin, or damaged: an error naming the file).
    pub fn open(bin: &SoilBin, ckpt: Checkpointing) -> Result<Self, SoilBinError> {
        bin.validate()?;
        let resumed = match std::fs::read(&ckpt.path) {
            Ok(bytes) => Some(load(bin, &bytes).map_err(|reason| SoilBinError::Checkpoint {
                path: ckpt.path.clone(),
                reason,
            })?),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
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
        })
    }

    /// Where the run resumes, if it resumes.
    pub fn resumed_at(&self) -> Option<RunPoint> {
        self.resumed.as_ref().map(|(p, _)| *p)
    }

    /// Runs (or goes on with) the bin, with `progress` and `sample` as
    /// [`super::run_soil_bin_with`]; `saved` hears of every checkpoint written.
    pub fn run(
        self,
        mut progress: impl FnMut(Stage, f64, f64),
        mut sample: impl FnMut(&Simulation) -> Result<(), OutputError>,
        mut saved: impl FnMut(&RunPoint),
    ) -> Result<RunEnd, SoilBinError> {
        let ResumableRun { bin, ckpt, resumed } = self;
        let bin = &bin;
        let end = run_end(bin);
        let mut last = Instant::now();
        let mut stopped = None;
        let mut save = |sim: &Simulation, at: Point<'_>| -> Result<Flow, SoilBinError> {
            let stop = ckpt.stop_at.is_some_and(|t| Instant::now() >= t);
            let boundary = match at {
                Point::Layer(_) => true,
                Point::Cut(_, st) => st.step == 0,
            };
            if !(stop || boundary || last.elapsed() >= ckpt.every) {
                return Ok(Flow::Go);
            }
            let bytes = encode(bin, sim, &at)?;
            crate::output::write_atomic(&ckpt.path, &bytes).map_err(SoilBinError::Output)?;
            last = Instant::now();
            let p = point(bin, sim, &at);
            saved(&p);
            if stop {
                stopped = Some(p);
                Ok(Flow::Stop)
            } else {
                Ok(Flow::Go)
            }
        };
        let (meta, mut st, mut sim) = match resumed {
            Some((_, Loaded::Cut(meta, st, sim))) => (*meta, st, sim),
            other => {
                let (mut sim, frame, mut layers) = match other {
                    Some((_, Loaded::Layers(layers, sim))) => {
                        let (_, frame) = empty_bed(bin)?;
                        (sim, frame, layers)
                    }
                    _ => {
                        let (sim, frame) = empty_bed(bin)?;
                        let layers = Layers {
                            done: 0,
                            top: 0.0,
                            warnings: Vec::new(),
                            wall_time_s: 0.0,
                        };
                        (sim, frame, layers)
                    }
                };
                let tick = &mut |s: &Simulation| progress(Stage::Bed, s.time(), end);
                if !build_layers(&mut sim, bin, &frame, &mut layers, tick, &mut save)? {
                    return Ok(RunEnd::Stopped(stopped.expect("stopped at a checkpoint")));
                }
                let meta = bond_bed(&mut sim, bin, &frame, layers, tick)?;
                let st = start_cut(&meta, &mut sim, bin)?;
                if let Flow::Stop = save(&sim, Point::Cut(&meta, &st))? {
                    return Ok(RunEnd::Stopped(stopped.expect("stopped at a checkpoint")));
                }
                (meta, st, sim)
            }
        };
        let done = cut_steps(
            &meta,
            &mut sim,
            bin,
            &mut st,
            &mut |t, e| progress(Stage::Cut, t, e),
            &mut sample,
            &mut save,
        )?;
        let Some(mut r) = done else {
            return Ok(RunEnd::Stopped(stopped.expect("stopped at a checkpoint")));
        };
        match std::fs::remove_file(&ckpt.path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => r.warnings.push(format!(
                "{}: the finished run's checkpoint could not be removed: {e}",
                ckpt.path.display()
            )),
            _ => {}
        }
        Ok(RunEnd::Finished(r))
    }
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
fn bin_key(bin: &SoilBin) -> Result<String, SoilBinError> {
    toml::to_string(&SoilBin {
        threads: 0,
        ..bin.clone()
    })
    .map_err(|e| SoilBinError::Checkpoint {
        path: PathBuf::new(),
        reason: format!("the bin cannot be recorded: {e}"),
    })
}

fn strs(w: &mut Enc, v: &[String]) {
    w.u64(v.len() as u64);
    for s in v {
        w.str(s);
    }
}

fn encode(bin: &SoilBin, sim: &Simulation, at: &Point<'_>) -> Result<Vec<u8>, SoilBinError> {
    let mut w = Enc(Vec::new());
    w.str(&bin_key(bin)?);
    match at {
        Point::Layer(l) => {
            w.u8(0);
            w.u64(l.done as u64);
            w.f64(l.top);
            strs(&mut w, &l.warnings);
            w.f64(l.wall_time_s);
        }
        Point::Cut(m, st) => {
            w.u8(1);
            w.u64(m.gate as u64);
            w.u64(m.steel as u64);
            w.f64(m.surface_z);
            w.u64(m.profile.len() as u64);
            for &x in &m.profile {
                w.f64(x);
            }
            w.u64(m.bonds_formed as u64);
            w.u64(m.fixed_particles as u64);
            strs(&mut w, &m.warnings);
            w.f64(m.wall_time_s);
            w.u64(st.tool as u64);
            w.u64(st.step);
            w.vec3(st.edge);
            w.u64(st.steps_before);
            w.vec3(st.acc);
            w.u64(st.n_acc);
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
    let engine = checkpoint_bytes(sim);
    w.u64(engine.len() as u64);
    w.0.extend_from_slice(&engine);
    Ok(seal(MAGIC, VERSION, &w.0))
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

fn load(bin: &SoilBin, bytes: &[u8]) -> Result<(RunPoint, Loaded), String> {
    let payload = unseal(MAGIC, VERSION, bytes).map_err(|e| e.to_string())?;
    let mut r = Dec { b: payload, pos: 0 };
    let ck = |e: CheckpointError| e.to_string();
    let recorded = r.string().map_err(ck)?;
    if recorded != bin_key(bin).map_err(|e| e.to_string())? {
        return Err(bin_difference(&recorded, bin));
    }
    let usz = |x: u64| usize::try_from(x).map_err(|_| format!("count {x} out of range"));
    let read_strs = |r: &mut Dec<'_>| -> Result<Vec<String>, String> {
        let n = r.count(8).map_err(ck)?;
        (0..n).map(|_| r.string().map_err(ck)).collect()
    };
    let (mut sim, frame) = empty_bed(bin).map_err(|e| e.to_string())?;
    let kind = r.u8().map_err(ck)?;
    let loaded = match kind {
        0 => {
            let done = usz(r.u64().map_err(ck)?)?;
            if done == 0 || done > bin.layers {
                return Err(format!("{done} layers built, of {}", bin.layers));
            }
            Loaded::Layers(
                Layers {
                    done,
                    top: r.f64().map_err(ck)?,
                    warnings: read_strs(&mut r)?,
                    wall_time_s: r.f64().map_err(ck)?,
                },
                sim,
            )
        }
        1 => {
            let gate = usz(r.u64().map_err(ck)?)?;
            let steel = r.u64().map_err(ck)?;
            if gate != frame.gate || steel != frame.steel as u64 {
                return Err("gate plane or steel material differs from the bin's".into());
            }
            let surface_z = r.f64().map_err(ck)?;
            let n = r.count(8).map_err(ck)?;
            let profile = (0..n).map(|_| r.f64().map_err(ck)).collect::<Result<Vec<_>, _>>()?;
            let meta = BedMeta {
                bin: bin.clone(),
                gate,
                steel: frame.steel,
                surface_z,
                profile,
                bonds_formed: usz(r.u64().map_err(ck)?)?,
                fixed_particles: usz(r.u64().map_err(ck)?)?,
                warnings: read_strs(&mut r)?,
                wall_time_s: r.f64().map_err(ck)?,
            };
            let tool = usz(r.u64().map_err(ck)?)?;
            let mut st = start_cut(&meta, &mut sim, bin).map_err(|e| e.to_string())?;
            if tool != st.tool {
                return Err(format!("tool wall {tool}, the bin's is {}", st.tool));
            }
            st.step = r.u64().map_err(ck)?;
            st.edge = r.vec3().map_err(ck)?;
            st.steps_before = r.u64().map_err(ck)?;
            st.acc = r.vec3().map_err(ck)?;
            st.n_acc = r.u64().map_err(ck)?;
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
            Loaded::Cut(Box::new(meta), st, sim)
        }
        k => return Err(format!("unknown stage {k}")),
    };
    let n = r.count(1).map_err(ck)?;
    let engine = r.take(n).map_err(ck)?;
    if r.pos != r.b.len() {
        return Err(format!("{} trailing bytes", r.b.len() - r.pos));
    }
    let mut loaded = loaded;
    let sim = match &mut loaded {
        Loaded::Layers(_, s) | Loaded::Cut(_, _, s) => s,
    };
    restore_bytes(sim, engine).map_err(|e| format!("the simulation: {e}"))?;
    let at = match &loaded {
        Loaded::Layers(l, s) => point(bin, s, &Point::Layer(l)),
        Loaded::Cut(m, st, s) => point(bin, s, &Point::Cut(m, st)),
    };
    Ok((at, loaded))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::sync::OnceLock;

    /// A reduced bin (about 200 8 mm spheres) and its checkpoint after the first of two layers.
    fn saved() -> &'static (SoilBin, Vec<u8>) {
        static SAVED: OnceLock<(SoilBin, Vec<u8>)> = OnceLock::new();
        SAVED.get_or_init(|| {
            let mut b = SoilBin::coarse();
            b.particle_radius = 0.008;
            b.length = 0.2;
            b.depth = 0.08;
            b.working_depth = 0.04;
            b.tool.length = 0.04;
            b.layers = 2;
            b.layer_settle_time = 0.02;
            b.bond.as_mut().expect("bonds").disk_radius = 4e-3;
            b.threads = 1;
            let path = std::env::temp_dir().join(format!("shovel-sbin-prop-{}.ckpt", std::process::id()));
            let _ = std::fs::remove_file(&path);
            let plan = Checkpointing {
                path: path.clone(),
                every: Duration::ZERO,
                stop_at: Some(Instant::now()),
            };
            let end = ResumableRun::open(&b, plan)
                .and_then(|r| r.run(|_, _, _| {}, |_| Ok(()), |_| {}))
                .expect("first part");
            assert!(matches!(end, RunEnd::Stopped(_)));
            let bytes = std::fs::read(&path).expect("checkpoint");
            let _ = std::fs::remove_file(&path);
            (b, bytes)
        })
    }

    #[test]
    fn the_saved_checkpoint_loads() {
        let (bin, bytes) = saved();
        let (at, _) = load(bin, bytes).expect("loads");
        assert_eq!((at.stage, at.layers_done), (Stage::Bed, 1));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// A payload damaged behind a valid frame (as a bug, not a disk, would damage it) is an
        /// error or a checkpoint, never a panic; cut short, always an error.
        #[test]
        fn damaged_payloads_never_panic(pos in 0usize..1 << 20, mask in 1u8..=255, cut in 0usize..1 << 20) {
            let (bin, bytes) = saved();
            let payload = unseal(MAGIC, VERSION, bytes).expect("good frame");
            let mut bad = payload.to_vec();
            let k = pos % bad.len();
            bad[k] ^= mask;
            let _ = load(bin, &seal(MAGIC, VERSION, &bad));
            let short = &payload[..cut % payload.len()];
            prop_assert!(load(bin, &seal(MAGIC, VERSION, short)).is_err());
        }
    }
}
