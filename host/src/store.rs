//! The HDF5 campaign file (`docs/hdf5-schema.md`): a group per run under `/runs`, one 1-D dataset per
//! channel on a shared time axis, metadata as attributes and compound tables, raw frames kept.
//!
//! Writes are atomic and idempotent: a run is written into a copy of the campaign file beside it,
//! which then replaces the original with one `rename`; a run already present with the same source
//! digest leaves the file untouched byte for byte.

use anyhow::{bail, Context, Result};
use hdf5::types::VarLenUnicode;
use hdf5::H5Type;
use std::path::{Path, PathBuf};

/// Root attribute `format` of every campaign file.
pub const FORMAT: &str = "shovel-campaign";
/// Layout version written in the root attribute `format_version`.
pub const FORMAT_VERSION: i64 = 1;
/// Elements per chunk of the channel datasets (128 KiB of f64).
pub const CHUNK: usize = 16_384;
/// Deflate level (with the shuffle filter): 1, because level 4 costs half the ingest speed for
/// 6 % smaller files (measured with `shovel bench ingest`).
pub const DEFLATE: u8 = 1;

/// An attribute value.
#[derive(Clone, Debug, PartialEq)]
pub enum Attr {
    /// Floating point.
    F64(f64),
    /// Signed integer.
    I64(i64),
    /// Text.
    Str(String),
}

/// A channel: a 1-D dataset on the run's time axis.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    /// Dataset name.
    pub name: String,
    /// UDUNITS unit string.
    pub units: String,
    /// Human description.
    pub long_name: String,
    /// Values, one per sample.
    pub values: ChannelData,
}

/// Channel values.
#[derive(Clone, Debug, PartialEq)]
pub enum ChannelData {
    /// Floating point.
    F64(Vec<f64>),
    /// Unsigned 64-bit (sample indices).
    U64(Vec<u64>),
    /// Bytes (flags).
    U8(Vec<u8>),
}

impl ChannelData {
    fn len(&self) -> usize {
        match self {
            ChannelData::F64(v) => v.len(),
            ChannelData::U64(v) => v.len(),
            ChannelData::U8(v) => v.len(),
        }
    }
}

/// One raw frame row of the `frames` table.
#[derive(H5Type, Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
pub struct FrameRow {
    /// Receive time, ns since the Unix epoch.
    pub t_ns: i64,
    /// Identifier (without flag bits).
    pub id: u32,
    /// Frame flags (see `frame.rs`: 1 EXT, 2 RTR, 4 ERR, 8 FD, 16 BRS, 32 ESI).
    pub flags: u8,
    /// Data length.
    pub len: u8,
    /// First 8 data bytes (our bus is classic CAN).
    pub data: [u8; 8],
}

/// One row of the `gaps` table.
#[derive(H5Type, Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
pub struct GapRow {
    /// First missing sample index.
    pub start_index: u64,
    /// Missing samples.
    pub missing: u64,
}

/// One row of the `moisture` table.
#[derive(H5Type, Clone, Debug, PartialEq)]
#[repr(C)]
pub struct MoistureRow {
    /// Position along the track, m.
    pub position_m: f64,
    /// Moisture content, percent.
    pub value_pct: f64,
    /// `wet` or `dry` basis.
    pub basis: VarLenUnicode,
    /// Method (e.g. `oven-105C-8h`).
    pub method: VarLenUnicode,
    /// Sampling depth, m.
    pub depth_m: f64,
}

/// One row of the `bulk_density` table.
#[derive(H5Type, Clone, Debug, PartialEq)]
#[repr(C)]
pub struct DensityRow {
    /// Position along the track, m.
    pub position_m: f64,
    /// Depth, m.
    pub depth_m: f64,
    /// Bulk density, kg m-3.
    pub value_kg_per_m3: f64,
    /// Method (e.g. `core-100cm3`).
    pub method: VarLenUnicode,
}

/// One row of the `depth` table: working depth read along the track.
#[derive(H5Type, Clone, Debug, PartialEq)]
#[repr(C)]
pub struct DepthRow {
    /// Position along the track, m.
    pub position_m: f64,
    /// Working depth, m.
    pub depth_m: f64,
    /// Method (e.g. `profile-meter`).
    pub method: VarLenUnicode,
}

/// One row of the `ground_speed` table: the tractor's ISO 11783-7 Ground-based Speed and Distance
/// message (PGN 65097) as logged on the bus, on the run's time axis.
#[derive(H5Type, Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct SpeedRow {
    /// Time on the run's axis, s (placed between the sample frames received around it).
    pub time: f64,
    /// Ground-based machine speed, m/s.
    pub speed_m_per_s: f64,
    /// Ground-based distance since the run's first message, m.
    pub distance_m: f64,
}

/// Everything written for one run.
#[derive(Clone, Debug, Default)]
pub struct RunRecord {
    /// Group name under `/runs`.
    pub run_id: String,
    /// Digest of the inputs; a second ingest with the same digest changes nothing.
    pub digest: String,
    /// Group attributes.
    pub attrs: Vec<(String, Attr)>,
    /// Channels; the first must be `time`.
    pub channels: Vec<Channel>,
    /// Raw frames.
    pub frames: Vec<FrameRow>,
    /// Gap table.
    pub gaps: Vec<GapRow>,
    /// Moisture samples.
    pub moisture: Vec<MoistureRow>,
    /// Bulk density samples.
    pub density: Vec<DensityRow>,
    /// Working-depth readings.
    pub depth: Vec<DepthRow>,
    /// Tractor ground speed.
    pub ground_speed: Vec<SpeedRow>,
}

/// What an ingest did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The run was added.
    Added,
    /// The run was replaced (`--replace`).
    Replaced,
    /// The same run with the same inputs was already there; the file is unchanged.
    Unchanged,
}

// The dimension-scale API of HDF5's high-level library (linked by build.rs).
extern "C" {
    fn H5DSset_scale(dsid: i64, dimname: *const std::os::raw::c_char) -> i32;
    fn H5DSattach_scale(did: i64, dsid: i64, idx: u32) -> i32;
}

/// Makes `time` the dimension scale of every other channel, so xarray, netCDF readers and HDFView
/// see the shared axis.
fn attach_time_scale(time: &hdf5::Dataset, channels: &[hdf5::Dataset]) -> Result<()> {
    hdf5::sync::sync(|| {
        let name = std::ffi::CString::new("time").expect("no NUL");
        // SAFETY: both ids are open datasets owned by the caller for the duration of the call.
        if unsafe { H5DSset_scale(time.id(), name.as_ptr()) } < 0 {
            bail!("cannot make `time` a dimension scale");
        }
        for ds in channels {
            // SAFETY: as above.
            if unsafe { H5DSattach_scale(ds.id(), time.id(), 0) } < 0 {
                bail!("cannot attach `time` to `{}`", ds.name());
            }
        }
        Ok(())
    })
}

/// Converts a text to the HDF5 variable-length string type.
pub fn vlu(s: &str) -> Result<VarLenUnicode> {
    s.parse::<VarLenUnicode>()
        .map_err(|e| anyhow::anyhow!("text `{s}` cannot be stored: {e}"))
}

fn write_attr(loc: &hdf5::Location, name: &str, v: &Attr) -> Result<()> {
    match v {
        Attr::F64(x) => loc.new_attr::<f64>().create(name)?.write_scalar(x)?,
        Attr::I64(x) => loc.new_attr::<i64>().create(name)?.write_scalar(x)?,
        Attr::Str(s) => loc.new_attr::<VarLenUnicode>().create(name)?.write_scalar(&vlu(s)?)?,
    }
    Ok(())
}

fn write_table<T: H5Type>(g: &hdf5::Group, name: &str, rows: &[T], chunk: usize) -> Result<hdf5::Dataset> {
    let ds = g
        .new_dataset::<T>()
        .chunk(chunk.max(1))
        .shuffle()
        .deflate(DEFLATE)
        .shape(rows.len()..)
        .create(name)
        .with_context(|| format!("creating dataset `{name}`"))?;
    ds.write_raw(rows)
        .with_context(|| format!("writing dataset `{name}`"))?;
    Ok(ds)
}

/// Checks that an open file is a campaign file of ours.
pub fn check_ours(file: &hdf5::File, path: &Path) -> Result<()> {
    let fmt = file
        .attr("format")
        .and_then(|a| a.read_scalar::<VarLenUnicode>())
        .map(|s| s.as_str().to_string())
        .unwrap_or_default();
    if fmt != FORMAT {
        bail!(
            "{}: not a shovel campaign file (root attribute `format` is not `{FORMAT}`)",
            path.display()
        );
    }
    Ok(())
}

/// Reads a string attribute of a run group, if present.
pub fn run_attr_str(file: &hdf5::File, run_id: &str, name: &str) -> Option<String> {
    let g = file.group(&format!("runs/{run_id}")).ok()?;
    let a = g.attr(name).ok()?;
    a.read_scalar::<VarLenUnicode>().ok().map(|s| s.as_str().to_string())
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes `run` into the campaign file at `path`, atomically.
pub fn write_run(path: &Path, run: &RunRecord, replace: bool) -> Result<Outcome> {
    let n = run.channels.first().map(|c| c.values.len()).unwrap_or(0);
    for c in &run.channels {
        if c.values.len() != n {
            bail!("channel `{}` has {} values, time has {n}", c.name, c.values.len());
        }
    }
    let exists = path.exists();
    let mut outcome = Outcome::Added;
    if exists {
        let f = hdf5::File::open(path).with_context(|| format!("{}: cannot open as HDF5", path.display()))?;
        check_ours(&f, path)?;
        if f.link_exists(&format!("runs/{}", run.run_id)) {
            let old = run_attr_str(&f, &run.run_id, "source_digest").unwrap_or_default();
            if old == run.digest {
                return Ok(Outcome::Unchanged);
            }
            if !replace {
                bail!(
                    "{}: run `{}` is already in the campaign with different data (use --replace to overwrite it)",
                    path.display(),
                    run.run_id
                );
            }
            outcome = Outcome::Replaced;
        }
    }
    let tmp = temp_path(path);
    let result = (|| -> Result<()> {
        let file = if exists {
            std::fs::copy(path, &tmp).with_context(|| format!("copying {} for an atomic update", path.display()))?;
            hdf5::File::open_rw(&tmp)?
        } else {
            let f = hdf5::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
            write_attr(&f, "format", &Attr::Str(FORMAT.into()))?;
            write_attr(&f, "format_version", &Attr::I64(FORMAT_VERSION))?;
            write_attr(
                &f,
                "created_by",
                &Attr::Str(format!("shovel {}", env!("CARGO_PKG_VERSION"))),
            )?;
            f.create_group("runs")?;
            f
        };
        let runs = file.group("runs")?;
        if outcome == Outcome::Replaced {
            runs.unlink(&run.run_id)?;
        }
        let g = runs.create_group(&run.run_id)?;
        write_attr(&g, "source_digest", &Attr::Str(run.digest.clone()))?;
        for (k, v) in &run.attrs {
            write_attr(&g, k, v).with_context(|| format!("attribute `{k}`"))?;
        }
        let mut written = Vec::with_capacity(run.channels.len());
        for c in &run.channels {
            let ds = match &c.values {
                ChannelData::F64(v) => write_table(&g, &c.name, v, CHUNK)?,
                ChannelData::U64(v) => write_table(&g, &c.name, v, CHUNK)?,
                ChannelData::U8(v) => write_table(&g, &c.name, v, CHUNK)?,
            };
            write_attr(&ds, "units", &Attr::Str(c.units.clone()))?;
            write_attr(&ds, "long_name", &Attr::Str(c.long_name.clone()))?;
            written.push(ds);
        }
        if let Some((time, rest)) = written.split_first() {
            attach_time_scale(time, rest)?;
        }
        let ds = write_table(&g, "frames", &run.frames, 8192)?;
        write_attr(&ds, "long_name", &Attr::Str("raw CAN frames as received".into()))?;
        write_attr(&ds, "t_ns_units", &Attr::Str("ns since 1970-01-01T00:00:00Z".into()))?;
        let ds = write_table(&g, "gaps", &run.gaps, 1024)?;
        write_attr(
            &ds,
            "long_name",
            &Attr::Str("runs of missing samples (not interpolated)".into()),
        )?;
        write_table(&g, "moisture", &run.moisture, 256)?;
        write_table(&g, "bulk_density", &run.density, 256)?;
        write_table(&g, "depth", &run.depth, 256)?;
        let ds = write_table(&g, "ground_speed", &run.ground_speed, 1024)?;
        write_attr(
            &ds,
            "long_name",
            &Attr::Str("tractor ground-based speed and distance (ISO 11783-7 PGN 65097)".into()),
        )?;
        file.flush()?;
        file.close()?;
        std::fs::File::open(&tmp)?.sync_all()?;
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).with_context(|| format!("replacing {}", path.display()))?;
    Ok(outcome)
}

/// A run read back from a campaign file (the channels used by summaries and tests).
#[derive(Clone, Debug, PartialEq)]
pub struct RunView {
    /// Time axis, s since run start.
    pub time: Vec<f64>,
    /// Sample indices.
    pub sample_index: Vec<u64>,
    /// Draft, N.
    pub draft_force: Vec<f64>,
    /// Vertical force, N.
    pub vertical_force: Vec<f64>,
    /// Lateral force, N.
    pub lateral_force: Vec<f64>,
    /// Bridge temperature, °C.
    pub bridge_temp: Vec<f64>,
}

/// Lists the runs of a campaign file.
pub fn list_runs(path: &Path) -> Result<Vec<String>> {
    let f = hdf5::File::open(path).with_context(|| format!("{}: cannot open as HDF5", path.display()))?;
    check_ours(&f, path)?;
    Ok(f.group("runs")?.member_names()?)
}

/// Reads a run's channels.
pub fn read_run(path: &Path, run_id: &str) -> Result<RunView> {
    let f = hdf5::File::open(path).with_context(|| format!("{}: cannot open as HDF5", path.display()))?;
    check_ours(&f, path)?;
    let g = f
        .group(&format!("runs/{run_id}"))
        .with_context(|| format!("{}: no run `{run_id}`", path.display()))?;
    let at = |n: &str| format!("{}: run `{run_id}`: dataset `{n}`", path.display());
    let rd = |n: &str| -> Result<Vec<f64>> { g.dataset(n).and_then(|d| d.read_raw::<f64>()).with_context(|| at(n)) };
    let v = RunView {
        time: rd("time")?,
        sample_index: g
            .dataset("sample_index")
            .and_then(|d| d.read_raw::<u64>())
            .with_context(|| at("sample_index"))?,
        draft_force: rd("draft_force")?,
        vertical_force: rd("vertical_force")?,
        lateral_force: rd("lateral_force")?,
        bridge_temp: rd("bridge_temp")?,
    };
    // Every channel has one value per sample; a file edited by hand may not.
    let n = v.time.len();
    for (name, len) in [
        ("sample_index", v.sample_index.len()),
        ("draft_force", v.draft_force.len()),
        ("vertical_force", v.vertical_force.len()),
        ("lateral_force", v.lateral_force.len()),
        ("bridge_temp", v.bridge_temp.len()),
    ] {
        if len != n {
            bail!("{}: {len} values, but `time` has {n}", at(name));
        }
    }
    Ok(v)
}
