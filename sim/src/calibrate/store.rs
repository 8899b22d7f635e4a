//! The run store of a calibration: every finished DEM run's inputs and response, in HDF5, so an
//! interrupted calibration resumes without repeating finished runs.
//!
//! Layout (`runs.h5`): one group per stage (`ccd`, `screening`, `bbd`, `verify`), each with
//! `run` (the run's index in its design), `inputs` (runs × factors, actual units), `response` (runs)
//! `engine` (runs: the [`crate::fingerprint`] of the engine build that made each run, 0 where
//! it was not recorded; absent in stores written before it was kept) and the attribute `factors`
//! (comma-separated names); the root attribute `experiment` describes the configuration the runs
//! were made with, so a resume under a changed configuration is refused instead of mixing runs.
//! A resume under another engine build is allowed (the runs are statistically as good) but
//! counted: [`RunStore::engines`] says which builds made how many runs, so a store that will not
//! reproduce from nothing says so. The file is rewritten whole after every run, to a temporary
//! file then renamed over the old one: a crash leaves the previous complete file, never a torn one.

use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;
use hdf5::File;

/// One stored run.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredRun {
    /// Stage name.
    pub stage: String,
    /// Index of the run in its stage's design (replicates differ only by it).
    pub run: u64,
    /// Factor values (actual units, in the stage's factor order).
    pub inputs: Vec<f64>,
    /// The measured response.
    pub response: f64,
    /// Fingerprint of the engine build that made it (0: not recorded).
    pub engine: u64,
}

/// The store: runs in memory, mirrored to `path`.
#[derive(Debug, Clone)]
pub struct RunStore {
    path: Option<PathBuf>,
    factors: Vec<(String, Vec<String>)>,
    runs: Vec<StoredRun>,
    experiment: Option<String>,
    engine: u64,
}

/// A store error, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct StoreError {
    /// The file.
    pub path: String,
    /// What went wrong.
    pub message: String,
}

fn err(path: &Path, e: impl std::fmt::Display) -> StoreError {
    StoreError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

impl RunStore {
    /// A store kept in memory only (tests, one-off runs).
    pub fn in_memory() -> Self {
        RunStore {
            path: None,
            factors: Vec::new(),
            runs: Vec::new(),
            experiment: None,
            engine: 0,
        }
    }

    /// Opens `path`, reading the runs it holds, or starts an empty store there if it does not exist.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let mut s = RunStore {
            path: Some(path.to_path_buf()),
            factors: Vec::new(),
            runs: Vec::new(),
            experiment: None,
            engine: 0,
        };
        if !path.exists() {
            return Ok(s);
        }
        let f = File::open(path).map_err(|e| err(path, e))?;
        if f.attr_names()
            .map_err(|e| err(path, e))?
            .iter()
            .any(|a| a == "experiment")
        {
            let v: VarLenUnicode = f
                .attr("experiment")
                .and_then(|a| a.read_scalar())
                .map_err(|e| err(path, format!("/@experiment: {e}")))?;
            s.experiment = Some(v.as_str().to_string());
        }
        for name in f.member_names().map_err(|e| err(path, e))? {
            let g = f.group(&name).map_err(|e| err(path, format!("/{name}: {e}")))?;
            let names: VarLenUnicode = g
                .attr("factors")
                .and_then(|a| a.read_scalar())
                .map_err(|e| err(path, format!("/{name}/@factors: {e}")))?;
            let names: Vec<String> = names
                .as_str()
                .split(',')
                .filter(|x| !x.is_empty())
                .map(String::from)
                .collect();
            let inputs: Vec<f64> = g
                .dataset("inputs")
                .and_then(|d| d.read_raw())
                .map_err(|e| err(path, format!("/{name}/inputs: {e}")))?;
            let response: Vec<f64> = g
                .dataset("response")
                .and_then(|d| d.read_raw())
                .map_err(|e| err(path, format!("/{name}/response: {e}")))?;
            let run: Vec<u64> = g
                .dataset("run")
                .and_then(|d| d.read_raw())
                .map_err(|e| err(path, format!("/{name}/run: {e}")))?;
            if run.len() != response.len() {
                return Err(err(
                    path,
                    format!("/{name}: {} run indices for {} responses", run.len(), response.len()),
                ));
            }
            let engine: Vec<u64> = if g.link_exists("engine") {
                g.dataset("engine")
                    .and_then(|d| d.read_raw())
                    .map_err(|e| err(path, format!("/{name}/engine: {e}")))?
            } else {
                vec![0; run.len()]
            };
            if engine.len() != response.len() {
                return Err(err(
                    path,
                    format!("/{name}: {} engine tags for {} responses", engine.len(), response.len()),
                ));
            }
            let k = names.len();
            if k == 0 && !response.is_empty() {
                return Err(err(
                    path,
                    format!("/{name}/@factors: no factor names for {} runs", response.len()),
                ));
            }
            if inputs.len() != response.len() * k {
                return Err(err(
                    path,
                    format!(
                        "/{name}: {} inputs for {} runs of {} factors",
                        inputs.len(),
                        response.len(),
                        names.len()
                    ),
                ));
            }
            for (r, y) in response.iter().enumerate() {
                s.runs.push(StoredRun {
                    stage: name.clone(),
                    run: run[r],
                    inputs: inputs[r * k..(r + 1) * k].to_vec(),
                    response: *y,
                    engine: engine[r],
                });
            }
            s.factors.push((name, names));
        }
        Ok(s)
    }

    /// The response of finished run `run` of `stage` at exactly `inputs`, if stored.
    pub fn get(&self, stage: &str, run: u64, inputs: &[f64]) -> Option<f64> {
        self.runs
            .iter()
            .find(|r| r.stage == stage && r.run == run && r.inputs == inputs)
            .map(|r| r.response)
    }

    /// Binds the store to the configuration `description` its runs are made with: refused when
    /// the store holds runs of another description (the first differing line is named). A store
    /// without one (new, or written before descriptions were kept) takes this one; `Some(n)` says
    /// it already held `n` runs, whose configuration nothing records (the caller should say so).
    pub fn bind_experiment(&mut self, description: &str) -> Result<Option<usize>, StoreError> {
        match &self.experiment {
            Some(d) if d != description => {
                let p = self.path.clone().unwrap_or_default();
                let (old, new) = d
                    .lines()
                    .chain(std::iter::repeat(""))
                    .zip(description.lines().chain(std::iter::repeat("")))
                    .take(d.lines().count().max(description.lines().count()))
                    .find(|(a, b)| a != b)
                    .unwrap_or(("(blank lines differ)", ""));
                Err(err(
                    &p,
                    format!("holds runs of another experiment configuration (stored `{old}`, now `{new}`)"),
                ))
            }
            Some(_) => Ok(None),
            None => {
                self.experiment = Some(description.to_string());
                if self.runs.is_empty() {
                    Ok(None)
                } else {
                    self.save().map(|()| Some(self.runs.len()))
                }
            }
        }
    }

    /// Tags the runs put from now on with the fingerprint of the engine build making them (see
    /// [`crate::fingerprint::engine_fingerprint`]); 0 (the default) records none.
    pub fn set_engine(&mut self, fingerprint: u64) {
        self.engine = fingerprint;
    }

    /// How many stored runs each engine build made, most first (0: not recorded).
    pub fn engines(&self) -> Vec<(u64, usize)> {
        let mut n: Vec<(u64, usize)> = Vec::new();
        for r in &self.runs {
            match n.iter_mut().find(|(e, _)| *e == r.engine) {
                Some((_, k)) => *k += 1,
                None => n.push((r.engine, 1)),
            }
        }
        n.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        n
    }

    /// The stored runs not known to be made by the build the store is tagging with (all of them
    /// when it tags with none): what keeps the store from reproducing from nothing under it.
    pub fn runs_by_other_engines(&self) -> usize {
        self.runs
            .iter()
            .filter(|r| r.engine != self.engine || r.engine == 0)
            .count()
    }

    /// The configuration the runs were made with, if bound.
    pub fn experiment(&self) -> Option<&str> {
        self.experiment.as_deref()
    }

    /// The file the store is mirrored to (`None` in memory).
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// Every stored run.
    pub fn runs(&self) -> &[StoredRun] {
        &self.runs
    }

    /// Records a finished run and rewrites the file.
    pub fn put(
        &mut self,
        stage: &str,
        run: u64,
        factors: &[String],
        inputs: &[f64],
        response: f64,
    ) -> Result<(), StoreError> {
        match self.factors.iter().find(|(s, _)| s == stage) {
            Some((_, f)) if f != factors => {
                let p = self.path.clone().unwrap_or_default();
                return Err(err(
                    &p,
                    format!("stage {stage} holds factors {f:?}, not {factors:?}: use a fresh output directory"),
                ));
            }
            Some(_) => {}
            None => self.factors.push((stage.to_string(), factors.to_vec())),
        }
        self.runs.push(StoredRun {
            stage: stage.to_string(),
            run,
            inputs: inputs.to_vec(),
            response,
            engine: self.engine,
        });
        self.save()
    }

    fn save(&self) -> Result<(), StoreError> {
        let Some(path) = &self.path else {
            return Ok(());
        };
        // One temporary name per process, synced before it replaces the store: a crash leaves the
        // old store whole, and two processes on one directory do not write into each other's copy.
        let tmp = path.with_extension(format!("h5.tmp-{}", std::process::id()));
        let write = || -> hdf5::Result<()> {
            let f = File::create(&tmp)?;
            if let Some(d) = &self.experiment {
                let v: VarLenUnicode = d.parse().map_err(|e| hdf5::Error::from(format!("{e:?}")))?;
                f.new_attr::<VarLenUnicode>().create("experiment")?.write_scalar(&v)?;
            }
            for (stage, names) in &self.factors {
                let g = f.create_group(stage)?;
                let runs: Vec<&StoredRun> = self.runs.iter().filter(|r| &r.stage == stage).collect();
                let flat: Vec<f64> = runs.iter().flat_map(|r| r.inputs.iter().copied()).collect();
                let y: Vec<f64> = runs.iter().map(|r| r.response).collect();
                let idx: Vec<u64> = runs.iter().map(|r| r.run).collect();
                let engine: Vec<u64> = runs.iter().map(|r| r.engine).collect();
                g.new_dataset::<u64>()
                    .shape(runs.len())
                    .create("run")?
                    .write_raw(&idx)?;
                g.new_dataset::<f64>()
                    .shape((runs.len(), names.len()))
                    .create("inputs")?
                    .write_raw(&flat)?;
                g.new_dataset::<f64>()
                    .shape(runs.len())
                    .create("response")?
                    .write_raw(&y)?;
                g.new_dataset::<u64>()
                    .shape(runs.len())
                    .create("engine")?
                    .write_raw(&engine)?;
                let v: VarLenUnicode = names
                    .join(",")
                    .parse()
                    .map_err(|e| hdf5::Error::from(format!("{e:?}")))?;
                g.new_attr::<VarLenUnicode>().create("factors")?.write_scalar(&v)?;
            }
            f.flush()
        };
        let res = write()
            .map_err(|e| err(&tmp, e))
            .and_then(|()| {
                std::fs::File::open(&tmp)
                    .and_then(|f| f.sync_all())
                    .map_err(|e| err(&tmp, e))
            })
            .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| err(path, e)));
        if res.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        res
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binding_takes_a_new_description_says_when_it_adopts_old_runs_and_refuses_another() {
        let names = vec!["mu".to_string()];
        // A store written before descriptions were kept: runs, no description.
        let mut s = RunStore::in_memory();
        s.put("ccd", 0, &names, &[0.5], 30.0).unwrap();
        s.put("ccd", 1, &names, &[0.6], 31.0).unwrap();
        assert_eq!(s.bind_experiment("kind = \"repose\"\n").unwrap(), Some(2));
        assert_eq!(s.experiment(), Some("kind = \"repose\"\n"));
        // Bound: the same description again is silent, another one is refused naming the line.
        assert_eq!(s.bind_experiment("kind = \"repose\"\n").unwrap(), None);
        let e = s.bind_experiment("kind = \"ucs\"\n").unwrap_err().to_string();
        assert!(e.contains("kind = \"ucs\""), "{e}");
        assert_eq!(s.runs().len(), 2);
        // A new store takes its description without a word.
        let mut fresh = RunStore::in_memory();
        assert_eq!(fresh.bind_experiment("kind = \"ucs\"\n").unwrap(), None);
    }

    #[test]
    fn a_stage_with_runs_but_no_factor_names_is_refused_on_open() {
        let dir = std::env::temp_dir().join(format!("shovel-store-no-factors-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("runs.h5");
        let _ = std::fs::remove_file(&p);
        let mut s = RunStore::open(&p).unwrap();
        s.put("ccd", 0, &[], &[], 1.0).unwrap();
        let e = RunStore::open(&p).unwrap_err().to_string();
        let _ = std::fs::remove_dir_all(&dir);
        assert!(e.contains("runs.h5") && e.contains("/ccd/@factors"), "{e}");
    }

    #[test]
    fn runs_are_tagged_with_their_engine_and_old_stores_read_as_unrecorded() {
        let dir = std::env::temp_dir().join(format!("shovel-store-engine-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("runs.h5");
        let _ = std::fs::remove_file(&p);
        let names = vec!["mu".to_string()];
        // A store written before engines were recorded: no `engine` dataset at all.
        {
            let f = File::create(&p).unwrap();
            let g = f.create_group("ccd").unwrap();
            g.new_dataset::<u64>()
                .shape(1)
                .create("run")
                .unwrap()
                .write_raw(&[0u64])
                .unwrap();
            g.new_dataset::<f64>()
                .shape((1, 1))
                .create("inputs")
                .unwrap()
                .write_raw(&[0.5])
                .unwrap();
            g.new_dataset::<f64>()
                .shape(1)
                .create("response")
                .unwrap()
                .write_raw(&[30.0])
                .unwrap();
            let v: VarLenUnicode = "mu".parse().unwrap();
            g.new_attr::<VarLenUnicode>()
                .create("factors")
                .unwrap()
                .write_scalar(&v)
                .unwrap();
        }
        let mut s = RunStore::open(&p).unwrap();
        assert_eq!(s.engines(), vec![(0, 1)]);
        s.set_engine(7);
        assert_eq!(s.runs_by_other_engines(), 1);
        s.put("ccd", 1, &names, &[0.6], 31.0).unwrap();
        s.put("ccd", 2, &names, &[0.7], 32.0).unwrap();
        // Reopened: the tags survive the file; a third build sees every run as another's.
        let mut s = RunStore::open(&p).unwrap();
        assert_eq!(s.engines(), vec![(7, 2), (0, 1)]);
        s.set_engine(7);
        assert_eq!(s.runs_by_other_engines(), 1);
        s.set_engine(9);
        assert_eq!(s.runs_by_other_engines(), 3);
        assert_eq!(s.get("ccd", 2, &[0.7]), Some(32.0));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
