//! Outputs of a run (issue 3, "Outputs"):
//!
//! * [`vtk`]: VTK XML PolyData (`.vtp`, binary appended raw encoding) of the particles and of
//!   triangle meshes, and the `.pvd` collection that makes a time series of them for ParaView;
//! * [`series`]: an HDF5 time series (extendible chunked datasets, SI `units` attributes) of
//!   geometry forces and torques, kinetic energy and bond counts, driven by the caller once per
//!   output step;
//! * [`checkpoint`]: a versioned, CRC-32-protected little-endian binary checkpoint of the whole
//!   simulation state; a run restored from it continues bit for bit.

pub mod checkpoint;
pub mod series;
pub mod vtk;

use std::path::{Path, PathBuf};

use thiserror::Error;

pub use checkpoint::{checkpoint_bytes, read_checkpoint, restore_bytes, write_checkpoint, CheckpointError};
pub use series::OutputWriter;
pub use vtk::{
    particles_vtp_bytes, write_mesh_vtp, write_particles_vtp, write_wall_vtp, PvdSeries, VtkFrames, VtpHeader,
};

/// Everything that can go wrong writing or reading an output file. Every variant names the file.
#[derive(Debug, Error)]
pub enum OutputError {
    /// The file could not be created, written, renamed or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },
    /// The HDF5 library reported an error.
    #[error("{}: HDF5: {message}", path.display())]
    Hdf5 {
        /// The file.
        path: PathBuf,
        /// The library's message.
        message: String,
    },
    /// The file is not a valid checkpoint for this simulation.
    #[error("{}: {source}", path.display())]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        #[source]
        source: CheckpointError,
    },
    /// The number of geometries (planes + walls) changed since the time series was created (its
    /// datasets are fixed per geometry).
    #[error("{}: the series was created for {expected} planes and walls, the simulation now has {found}", path.display())]
    GeometryCountChanged {
        /// The file.
        path: PathBuf,
        /// Planes and walls when the series was created.
        expected: usize,
        /// Planes and walls now.
        found: usize,
    },
    /// A mesh handed to the VTK writer refers to a vertex that does not exist.
    #[error("{}: triangle {triangle} refers to vertex {vertex}, but the mesh has {count} vertices", path.display())]
    InvalidMesh {
        /// The file.
        path: PathBuf,
        /// Index of the bad triangle.
        triangle: usize,
        /// The bad vertex index.
        vertex: u32,
        /// Number of vertices.
        count: usize,
    },
    /// A per-facet array handed to the VTK writer does not have one value per triangle.
    #[error("{}: cell array `{name}` has {len} values for {triangles} triangles", path.display())]
    CellDataLength {
        /// The file.
        path: PathBuf,
        /// The array's name.
        name: String,
        /// Its length.
        len: usize,
        /// Number of triangles.
        triangles: usize,
    },
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Removes from `dir` the temporary files [`write_atomic`] leaves when its process is killed
/// mid-write (`.NAME.tmp-PID`), of the file `name` only or, with `None`, of any: for a restart,
/// before it writes the same files again (a study-sized checkpoint's are hundreds of MB).
pub(crate) fn remove_stale_temporaries(dir: &Path, name: Option<&str>) -> Result<(), OutputError> {
    let prefix = name.map(|n| format!(".{n}.tmp-"));
    for entry in std::fs::read_dir(dir).map_err(io_err(dir))?.flatten() {
        let f = entry.file_name().to_string_lossy().into_owned();
        let stale = match &prefix {
            Some(p) => f.starts_with(p.as_str()),
            None => f.starts_with('.') && f.contains(".tmp-"),
        };
        if stale {
            let _ = std::fs::remove_file(entry.path());
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` through a temporary file in the same directory, synced to disk, and a
/// rename, so a reader (ParaView polling a series, a restart after a crash) never sees a
/// half-written file and a crash or power loss leaves the previous file whole. On error the
/// temporary file is removed and `path` is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    use std::io::Write;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let res = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(bytes).map_err(io_err(&tmp))?;
        f.sync_all().map_err(io_err(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io_err(path))
    })();
    if res.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    res
}
