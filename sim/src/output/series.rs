//! HDF5 time series of a run, one row per output step, driven by the caller:
//!
//! ```no_run
//! # use shovel_sim::*;
//! # fn f(mut sim: Simulation) -> std::result::Result<(), Box<dyn std::error::Error>> {
//! let mut out = output::OutputWriter::create("run.h5", &sim)?;
//! for _ in 0..100 {
//!     sim.run(1000)?;
//!     out.record(&sim)?;
//! }
//! out.finish()?; // run.h5.part becomes run.h5
//! # Ok(()) }
//! ```
//!
//! Layout (every dataset extendible along its first axis, chunked, with a `units` attribute in SI;
//! row k of every dataset belongs to the same output step):
//!
//! | path | shape | type | units |
//! |---|---|---|---|
//! | `/time` | (N,) | f64 | `s` |
//! | `/step` | (N,) | u64 | `1` |
//! | `/kinetic_energy` | (N,) | f64 | `J` (translational + rotational, free particles) |
//! | `/particle_count` | (N,) | u64 | `1` |
//! | `/bonds/intact` | (N,) | u64 | `1` |
//! | `/bonds/broken_total` | (N,) | u64 | `1` (broken since the start) |
//! | `/geometry/plane_<k>/force` | (N, 3) | f64 | `N` (exerted by the particles on plane k) |
//! | `/geometry/plane_<k>/torque` | (N, 3) | f64 | `N m` (about `point`) |
//! | `/geometry/plane_<k>/point` | (N, 3) | f64 | `m` (the plane's current reference point) |
//!
//! | `/geometry/wall_<k>/force` | (N, 3) | f64 | `N` (on wall k: box, cylinder or mesh) |
//! | `/geometry/wall_<k>/torque` | (N, 3) | f64 | `N m` (about `origin`) |
//! | `/geometry/wall_<k>/origin` | (N, 3) | f64 | `m` (the wall's current body origin) |
//! | `/geometry/wall_<k>/facet_force` | (N, F, 3) | f64 | `N` (only for walls recording facet forces) |
//!
//! Root attributes: `format` = `shovel-sim series`, `format_version` = 1. Each geometry group has
//! `kind` (`plane`, `inside_box`, `cylinder`, `mesh`) and `material` (its material id). The number
//! of planes and walls is fixed when the file is created.
//!
//! The rows go to `<path>.part` while the run goes on; [`OutputWriter::finish`] closes it and
//! renames it over `path`, so a run that stops early (an error, a crash, a writer dropped without
//! `finish`) leaves any earlier file at `path` whole and its own rows in the `.part` file.

use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;
use hdf5::{Dataset, File, H5Type};

use super::OutputError;
use crate::geometry::Shape;
use crate::sim::Simulation;

/// Rows per chunk (one output step per row; 256 rows of a 3-vector are 6 KiB).
const CHUNK: usize = 256;

/// Writes the HDF5 time series of one run (layout in the [module docs](self)).
pub struct OutputWriter {
    path: PathBuf,
    part: PathBuf,
    file: File,
    rows: usize,
    time: Dataset,
    step: Dataset,
    kinetic_energy: Dataset,
    particle_count: Dataset,
    bonds_intact: Dataset,
    bonds_broken: Dataset,
    /// Per plane: force, torque, point.
    planes: Vec<[Dataset; 3]>,
    /// Per wall: force, torque, origin, and facet forces if recorded.
    walls: Vec<([Dataset; 3], Option<Dataset>)>,
}

impl std::fmt::Debug for OutputWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OutputWriter")
            .field("path", &self.path)
            .field("rows", &self.rows)
            .field("planes", &self.planes.len())
            .finish()
    }
}

impl OutputWriter {
    /// Creates the series for `path` with one geometry group per plane and wall of `sim`. It is
    /// written to `<path>.part` (truncating one left by an earlier run) until [`finish`](Self::finish).
    pub fn create(path: impl AsRef<Path>, sim: &Simulation) -> Result<Self, OutputError> {
        let path = path.as_ref().to_path_buf();
        let mut part = path.clone().into_os_string();
        part.push(".part");
        let part = PathBuf::from(part);
        let file = File::create(&part).map_err(|e| OutputError::Hdf5 {
            path: part.clone(),
            message: e.to_string(),
        })?;
        // Only a .part this call created is removed on error (not another run's, locked by it).
        let made = Self::layout(path, part.clone(), file, sim);
        if made.is_err() {
            let _ = std::fs::remove_file(&part);
        }
        made
    }

    fn layout(path: PathBuf, part: PathBuf, file: File, sim: &Simulation) -> Result<Self, OutputError> {
        let h = |e: hdf5::Error| OutputError::Hdf5 {
            path: part.clone(),
            message: e.to_string(),
        };
        str_attr(&file, "format", "shovel-sim series").map_err(h)?;
        file.new_attr::<u32>()
            .create("format_version")
            .and_then(|a| a.write_scalar(&1u32))
            .map_err(h)?;
        let time = series::<f64>(&file, "time", "s").map_err(h)?;
        let step = series::<u64>(&file, "step", "1").map_err(h)?;
        let kinetic_energy = series::<f64>(&file, "kinetic_energy", "J").map_err(h)?;
        let particle_count = series::<u64>(&file, "particle_count", "1").map_err(h)?;
        let bonds = file.create_group("bonds").map_err(h)?;
        let bonds_intact = series::<u64>(&bonds, "intact", "1").map_err(h)?;
        let bonds_broken = series::<u64>(&bonds, "broken_total", "1").map_err(h)?;
        let geometry = file.create_group("geometry").map_err(h)?;
        let mut planes = Vec::new();
        for (k, pl) in sim.planes().iter().enumerate() {
            let g = geometry.create_group(&format!("plane_{k}")).map_err(h)?;
            str_attr(&g, "kind", "plane").map_err(h)?;
            g.new_attr::<u16>()
                .create("material")
                .and_then(|a| a.write_scalar(&pl.material))
                .map_err(h)?;
            planes.push([
                vectors(&g, "force", "N").map_err(h)?,
                vectors(&g, "torque", "N m").map_err(h)?,
                vectors(&g, "point", "m").map_err(h)?,
            ]);
        }
        let mut walls = Vec::new();
        for (k, w) in sim.walls().iter().enumerate() {
            let g = geometry.create_group(&format!("wall_{k}")).map_err(h)?;
            let kind = match w.shape() {
                Shape::InsideBox { .. } => "inside_box",
                Shape::Cylinder { .. } => "cylinder",
                Shape::Mesh(_) => "mesh",
            };
            str_attr(&g, "kind", kind).map_err(h)?;
            g.new_attr::<u16>()
                .create("material")
                .and_then(|a| a.write_scalar(&w.material))
                .map_err(h)?;
            // facet_count(), not facet_forces().len(): the latter is empty before the first evaluation.
            let nf = w.facet_count();
            let facets = match w.facet_forces() {
                Some(_) => {
                    let ds = g
                        .new_dataset::<f64>()
                        .chunk((CHUNK.min(64), nf.max(1), 3))
                        .shape((0.., nf, 3))
                        .create("facet_force")
                        .map_err(h)?;
                    str_attr(&ds, "units", "N").map_err(h)?;
                    Some(ds)
                }
                None => None,
            };
            walls.push((
                [
                    vectors(&g, "force", "N").map_err(h)?,
                    vectors(&g, "torque", "N m").map_err(h)?,
                    vectors(&g, "origin", "m").map_err(h)?,
                ],
                facets,
            ));
        }
        Ok(OutputWriter {
            path,
            part,
            file,
            rows: 0,
            time,
            step,
            kinetic_energy,
            particle_count,
            bonds_intact,
            bonds_broken,
            planes,
            walls,
        })
    }

    /// Appends one row: the state of `sim` now (forces from its last force evaluation).
    pub fn record(&mut self, sim: &Simulation) -> Result<(), OutputError> {
        if sim.planes().len() != self.planes.len() || sim.walls().len() != self.walls.len() {
            return Err(OutputError::GeometryCountChanged {
                path: self.part.clone(),
                expected: self.planes.len() + self.walls.len(),
                found: sim.planes().len() + sim.walls().len(),
            });
        }
        let r = self.rows;
        let res = (|| -> hdf5::Result<()> {
            push(&self.time, r, sim.time())?;
            push(&self.step, r, sim.step_count())?;
            push(&self.kinetic_energy, r, sim.kinetic_energy())?;
            push(&self.particle_count, r, sim.particles().len() as u64)?;
            push(&self.bonds_intact, r, sim.bonds_intact() as u64)?;
            push(&self.bonds_broken, r, sim.bonds_broken())?;
            for (ds, pl) in self.planes.iter().zip(sim.planes()) {
                for (d, v) in ds.iter().zip([pl.force(), pl.torque(), pl.point()]) {
                    d.resize((r + 1, 3))?;
                    d.write_slice(&[v.x, v.y, v.z][..], (r, ..))?;
                }
            }
            for ((ds, facets), w) in self.walls.iter().zip(sim.walls()) {
                for (d, v) in ds.iter().zip([w.force(), w.torque(), w.origin()]) {
                    d.resize((r + 1, 3))?;
                    d.write_slice(&[v.x, v.y, v.z][..], (r, ..))?;
                }
                if let Some(d) = facets {
                    let nf = w.facet_count();
                    // Zeros before the first force evaluation (no facet forces yet).
                    let mut flat = vec![0.0; 3 * nf];
                    for (k, v) in w.facet_forces().unwrap_or(&[]).iter().take(nf).enumerate() {
                        flat[3 * k..3 * k + 3].copy_from_slice(&[v.x, v.y, v.z]);
                    }
                    let view = ndarray::ArrayView2::from_shape((nf, 3), &flat)
                        .map_err(|e| hdf5::Error::from(e.to_string()))?;
                    d.resize((r + 1, nf, 3))?;
                    d.write_slice(view, (r, .., ..))?;
                }
            }
            Ok(())
        })();
        res.map_err(|e| OutputError::Hdf5 {
            path: self.part.clone(),
            message: e.to_string(),
        })?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Flushes the `.part` file so a reader can follow the run (it is also flushed and closed on
    /// drop, and left as `.part`).
    pub fn flush(&self) -> Result<(), OutputError> {
        self.file.flush().map_err(|e| OutputError::Hdf5 {
            path: self.part.clone(),
            message: e.to_string(),
        })?;
        std::fs::File::open(&self.part)
            .and_then(|f| f.sync_all())
            .map_err(super::io_err(&self.part))
    }

    /// Flushes and closes the series and renames it from `<path>.part` over `path`; returns `path`.
    pub fn finish(self) -> Result<PathBuf, OutputError> {
        self.flush()?;
        let (part, path) = (self.part.clone(), self.path.clone());
        drop(self); // closes every handle before the rename
        std::fs::rename(&part, &path).map_err(super::io_err(&path))?;
        Ok(path)
    }
}

fn str_attr(loc: &hdf5::Location, name: &str, value: &str) -> hdf5::Result<()> {
    let v: VarLenUnicode = value
        .parse()
        .map_err(|e| hdf5::Error::from(format!("attribute text `{value}`: {e}")))?;
    loc.new_attr::<VarLenUnicode>().create(name)?.write_scalar(&v)
}

fn series<T: H5Type>(g: &hdf5::Group, name: &str, units: &str) -> hdf5::Result<Dataset> {
    let ds = g.new_dataset::<T>().chunk(CHUNK).shape(0..).create(name)?;
    str_attr(&ds, "units", units)?;
    Ok(ds)
}

fn vectors(g: &hdf5::Group, name: &str, units: &str) -> hdf5::Result<Dataset> {
    let ds = g.new_dataset::<f64>().chunk((CHUNK, 3)).shape((0.., 3)).create(name)?;
    str_attr(&ds, "units", units)?;
    Ok(ds)
}

fn push<T: H5Type + Copy>(ds: &Dataset, row: usize, value: T) -> hdf5::Result<()> {
    ds.resize(row + 1)?;
    ds.write_slice(&[value][..], row..row + 1)
}
