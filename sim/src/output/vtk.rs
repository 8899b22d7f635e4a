//! VTK XML PolyData (`.vtp`) writers and the `.pvd` collection for ParaView.
//!
//! Files use the *appended raw* encoding: the XML header declares every array with
//! `format="appended"` and a byte `offset` into the `<AppendedData encoding="raw">` block, which
//! starts after a single `_` and holds, per array, a block header (the array's byte count, as
//! `UInt64` or `UInt32` per the file's `header_type`) followed by the little-endian values. No
//! compression. Versions: `version="1.0"` (the `header_type` attribute), with PolyData
//! `offsets` giving the *end* of each cell in `connectivity`, as VTK's readers expect.
//!
//! Particles are written as points with one vertex cell each; point data: `id` (UInt32, stable
//! id), `material` (UInt32), `radius` (m), `velocity` (m/s), `angular_velocity` (rad/s),
//! `force` (N), `torque` (N·m), `bond_count` (Int32, intact bonds of the particle); field data
//! `TimeValue` (s), which ParaView shows as the dataset's time. Meshes are triangles
//! ([`write_mesh_vtp`], or [`write_wall_vtp`] for a mesh wall at its current pose) with optional
//! per-facet vectors as cell data.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::{write_atomic, OutputError};
use crate::geometry::{Shape, Wall};
use crate::sim::Simulation;
use crate::vec3::Vec3;

/// Integer type of the block headers in the appended data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VtpHeader {
    /// 32-bit headers (VTK's legacy default; arrays up to 4 GiB).
    UInt32,
    /// 64-bit headers (default).
    #[default]
    UInt64,
}

/// One data array: VTK type name, components, raw little-endian bytes.
struct Array {
    name: String,
    vtk_type: &'static str,
    components: usize,
    bytes: Vec<u8>,
}

impl Array {
    fn f64s(name: &str, values: impl Iterator<Item = f64>) -> Self {
        let bytes: Vec<u8> = values.flat_map(f64::to_le_bytes).collect();
        Array {
            name: name.into(),
            vtk_type: "Float64",
            components: 1,
            bytes,
        }
    }
    fn vec3s(name: &str, values: &[Vec3]) -> Self {
        let bytes: Vec<u8> = values
            .iter()
            .flat_map(|v| [v.x, v.y, v.z])
            .flat_map(f64::to_le_bytes)
            .collect();
        Array {
            name: name.into(),
            vtk_type: "Float64",
            components: 3,
            bytes,
        }
    }
    fn u32s(name: &str, values: impl Iterator<Item = u32>) -> Self {
        let bytes: Vec<u8> = values.flat_map(u32::to_le_bytes).collect();
        Array {
            name: name.into(),
            vtk_type: "UInt32",
            components: 1,
            bytes,
        }
    }
    fn i32s(name: &str, values: impl Iterator<Item = i32>) -> Self {
        let bytes: Vec<u8> = values.flat_map(i32::to_le_bytes).collect();
        Array {
            name: name.into(),
            vtk_type: "Int32",
            components: 1,
            bytes,
        }
    }
    fn i64s(name: &str, values: impl Iterator<Item = i64>) -> Self {
        let bytes: Vec<u8> = values.flat_map(i64::to_le_bytes).collect();
        Array {
            name: name.into(),
            vtk_type: "Int64",
            components: 1,
            bytes,
        }
    }
}

/// Which PolyData cell section the cells go in.
#[derive(Clone, Copy)]
enum Cells {
    Verts,
    Polys,
}

/// Assembles one PolyData piece into the bytes of a `.vtp` file.
struct PolyData {
    time: Option<f64>,
    points: Array,
    n_points: usize,
    point_data: Vec<Array>,
    cell_data: Vec<Array>,
    cells: Cells,
    connectivity: Array,
    offsets: Array,
    n_cells: usize,
}

impl PolyData {
    fn to_bytes(&self, header: VtpHeader) -> Vec<u8> {
        let (header_name, header_len) = match header {
            VtpHeader::UInt32 => ("UInt32", 4),
            VtpHeader::UInt64 => ("UInt64", 8),
        };
        let mut xml = String::new();
        let mut blobs: Vec<&Array> = Vec::new();
        let mut offset = 0usize;
        // Declares `a` at the current offset and queues its bytes.
        let mut decl = |xml: &mut String, a: &'_ Array, indent: &str, extra: &str| {
            let _ = writeln!(
                xml,
                "{indent}<DataArray type=\"{}\" Name=\"{}\" NumberOfComponents=\"{}\"{extra} format=\"appended\" offset=\"{offset}\"/>",
                a.vtk_type,
                escape(&a.name),
                a.components
            );
            offset += header_len + a.bytes.len();
        };
        let _ = writeln!(xml, "<?xml version=\"1.0\"?>");
        let _ = writeln!(
            xml,
            "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"{header_name}\">"
        );
        let _ = writeln!(xml, "  <PolyData>");
        let time_array = self.time.map(|t| Array::f64s("TimeValue", [t].into_iter()));
        if let Some(t) = &time_array {
            let _ = writeln!(xml, "    <FieldData>");
            decl(&mut xml, t, "      ", " NumberOfTuples=\"1\"");
            blobs.push(t);
            let _ = writeln!(xml, "    </FieldData>");
        }
        let (nv, np) = match self.cells {
            Cells::Verts => (self.n_cells, 0),
            Cells::Polys => (0, self.n_cells),
        };
        let _ = writeln!(
            xml,
            "    <Piece NumberOfPoints=\"{}\" NumberOfVerts=\"{nv}\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"{np}\">",
            self.n_points
        );
        for (tag, arrays) in [("PointData", &self.point_data), ("CellData", &self.cell_data)] {
            if arrays.is_empty() {
                continue;
            }
            let _ = writeln!(xml, "      <{tag}>");
            for a in arrays {
                decl(&mut xml, a, "        ", "");
                blobs.push(a);
            }
            let _ = writeln!(xml, "      </{tag}>");
        }
        let _ = writeln!(xml, "      <Points>");
        decl(&mut xml, &self.points, "        ", "");
        blobs.push(&self.points);
        let _ = writeln!(xml, "      </Points>");
        let tag = match self.cells {
            Cells::Verts => "Verts",
            Cells::Polys => "Polys",
        };
        let _ = writeln!(xml, "      <{tag}>");
        decl(&mut xml, &self.connectivity, "        ", "");
        blobs.push(&self.connectivity);
        decl(&mut xml, &self.offsets, "        ", "");
        blobs.push(&self.offsets);
        let _ = writeln!(xml, "      </{tag}>");
        let _ = writeln!(xml, "    </Piece>");
        let _ = writeln!(xml, "  </PolyData>");
        let _ = write!(xml, "  <AppendedData encoding=\"raw\">\n   _");
        let mut out = xml.into_bytes();
        for a in blobs {
            match header {
                VtpHeader::UInt32 => out.extend_from_slice(&(a.bytes.len() as u32).to_le_bytes()),
                VtpHeader::UInt64 => out.extend_from_slice(&(a.bytes.len() as u64).to_le_bytes()),
            }
            out.extend_from_slice(&a.bytes);
        }
        out.extend_from_slice(b"\n  </AppendedData>\n</VTKFile>\n");
        out
    }
}

/// Escapes text for an XML attribute value.
fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}

/// The particles of `sim` as the bytes of a `.vtp` file (arrays listed in the [module docs](self)),
/// in storage order.
pub fn particles_vtp_bytes(sim: &Simulation, header: VtpHeader) -> Vec<u8> {
    let p = sim.particles();
    let n = p.len();
    // Bond count per storage index, through the id → index map.
    let slot = p.id_slots();
    let mut bonds = vec![0i32; n];
    for b in sim.bonds() {
        let (i, j) = b.ids();
        for id in [i, j] {
            if let Some(&k) = slot.get(id as usize).filter(|&&k| k != u32::MAX) {
                bonds[k as usize] += 1;
            }
        }
    }
    let pd = PolyData {
        time: Some(sim.time()),
        points: Array::vec3s("Points", p.positions()),
        n_points: n,
        point_data: vec![
            Array::u32s("id", p.ids().iter().copied()),
            Array::u32s("material", p.materials().iter().map(|&m| m as u32)),
            Array::f64s("radius", p.radii().iter().copied()),
            Array::vec3s("velocity", p.velocities()),
            Array::vec3s("angular_velocity", p.angular_velocities()),
            Array::vec3s("force", p.forces()),
            Array::vec3s("torque", p.torques()),
            Array::i32s("bond_count", bonds.into_iter()),
        ],
        cell_data: Vec::new(),
        cells: Cells::Verts,
        connectivity: Array::i64s("connectivity", 0..n as i64),
        offsets: Array::i64s("offsets", 1..=n as i64),
        n_cells: n,
    };
    pd.to_bytes(header)
}

/// Writes the particles of `sim` to `path` as `.vtp` (64-bit block headers), atomically.
pub fn write_particles_vtp(sim: &Simulation, path: impl AsRef<Path>) -> Result<(), OutputError> {
    write_atomic(path.as_ref(), &particles_vtp_bytes(sim, VtpHeader::UInt64))
}

/// Writes a triangle mesh to `path` as `.vtp`: `vertices` (m), `triangles` as vertex indices, and
/// per-facet vectors `cell_vectors` (name, one value per triangle; e.g. facet force in N) as cell
/// data. `time` (s), if given, is stored as `TimeValue`.
///
/// This is the hook for the geometry module's meshes: pass a mesh's current (moved) vertices and
/// its triangles each output step.
pub fn write_mesh_vtp(
    path: impl AsRef<Path>,
    vertices: &[Vec3],
    triangles: &[[u32; 3]],
    cell_vectors: &[(&str, &[Vec3])],
    time: Option<f64>,
) -> Result<(), OutputError> {
    let path = path.as_ref();
    for (t, tri) in triangles.iter().enumerate() {
        if let Some(&v) = tri.iter().find(|&&v| v as usize >= vertices.len()) {
            return Err(OutputError::InvalidMesh {
                path: path.to_path_buf(),
                triangle: t,
                vertex: v,
                count: vertices.len(),
            });
        }
    }
    if let Some((name, v)) = cell_vectors.iter().find(|(_, v)| v.len() != triangles.len()) {
        return Err(OutputError::CellDataLength {
            path: path.to_path_buf(),
            name: (*name).to_string(),
            len: v.len(),
            triangles: triangles.len(),
        });
    }
    let pd = PolyData {
        time,
        points: Array::vec3s("Points", vertices),
        n_points: vertices.len(),
        point_data: Vec::new(),
        cell_data: cell_vectors.iter().map(|(name, v)| Array::vec3s(name, v)).collect(),
        cells: Cells::Polys,
        connectivity: Array::i64s("connectivity", triangles.iter().flatten().map(|&v| v as i64)),
        offsets: Array::i64s("offsets", (1..=triangles.len() as i64).map(|k| 3 * k)),
        n_cells: triangles.len(),
    };
    write_atomic(path, &pd.to_bytes(VtpHeader::UInt64))
}

/// Writes a mesh wall at its current pose (world coordinates) to `path` as `.vtp`, with its facet
/// forces as cell data `force` (N) when the wall records them; `time` (s) as `TimeValue`. Returns
/// `Ok(false)` and writes nothing for walls that are not meshes (boxes, cylinders).
pub fn write_wall_vtp(path: impl AsRef<Path>, wall: &Wall, time: Option<f64>) -> Result<bool, OutputError> {
    let Shape::Mesh(m) = wall.shape() else {
        return Ok(false);
    };
    let vertices: Vec<Vec3> = m.vertices().iter().map(|&v| wall.to_world(v)).collect();
    let cells: Vec<(&str, &[Vec3])> = match wall.facet_forces() {
        Some(f) if f.len() == m.triangles().len() => vec![("force", f)],
        _ => Vec::new(),
    };
    write_mesh_vtp(path, &vertices, m.triangles(), &cells, time)?;
    Ok(true)
}

/// A ParaView time series of a simulation: per frame one particle `.vtp` and one `.vtp` per wall
/// surface (meshes, and boxes as their closed faces; cylinders are not written), every file
/// listed in a `.pvd` collection as part 0 (particles) or 1 + the wall's index.
#[derive(Debug, Clone)]
pub struct VtkFrames {
    dir: PathBuf,
    pvd: PvdSeries,
}

impl VtkFrames {
    /// Frames written into `dir` (created if missing), collected in `dir/<stem>.pvd`.
    pub fn create(dir: impl Into<PathBuf>, stem: &str) -> Result<Self, OutputError> {
        let dir = dir.into();
        std::fs::create_dir_all(&dir).map_err(super::io_err(&dir))?;
        let pvd = PvdSeries::new(dir.join(format!("{stem}.pvd")));
        Ok(VtkFrames { dir, pvd })
    }

    /// For a restart: keeps the entries the collection on disk holds up to simulated time `time`
    /// (s), rewriting it with them (an unreadable collection, or one with none to keep, starts
    /// afresh at the next frame), and removes the temporary files of a run killed mid-write.
    pub fn keep_until(&mut self, time: f64) -> Result<(), OutputError> {
        super::remove_stale_temporaries(&self.dir, None)?;
        for (t, part, f) in read_pvd_entries(&self.pvd.path) {
            if t <= time {
                self.pvd.add(t, part, &f)?;
            }
        }
        Ok(())
    }

    /// Writes one frame of `sim` (files named by its step count) and returns the files written,
    /// the collection last.
    pub fn write(&mut self, sim: &Simulation) -> Result<Vec<PathBuf>, OutputError> {
        let (s, t) = (sim.step_count(), sim.time());
        let name = format!("particles_{s:09}.vtp");
        let path = self.dir.join(&name);
        write_particles_vtp(sim, &path)?;
        self.pvd.add(t, 0, &name)?;
        let mut written = vec![path];
        for (k, w) in sim.walls().iter().enumerate() {
            let name = format!("wall{k}_{s:09}.vtp");
            let path = self.dir.join(&name);
            if write_wall_surface(&path, w, t)? {
                self.pvd.add(t, k as u32 + 1, &name)?;
                written.push(path);
            }
        }
        written.push(self.pvd.path.clone());
        Ok(written)
    }
}

/// Writes a wall's surface at its current pose: meshes with their facet forces (`force`), boxes
/// as their closed faces' triangles with the force on the whole face (`face_force`) when
/// recorded. Cylinders are not written (`Ok(false)`).
fn write_wall_surface(path: &Path, w: &Wall, time: f64) -> Result<bool, OutputError> {
    match w.shape() {
        Shape::Mesh(_) => write_wall_vtp(path, w, Some(time)),
        Shape::InsideBox { half, open } => {
            // box_triangles' faces in order z_min, z_max, y_min, y_max, x_min, x_max, two each.
            const FACE_OF_QUAD: [usize; 6] = [4, 5, 2, 3, 0, 1];
            let mut vertices = Vec::new();
            let mut faces = Vec::new();
            for (t, tri) in crate::mesh::box_triangles(-*half, *half).iter().enumerate() {
                let face = FACE_OF_QUAD[t / 2];
                if !open[face] {
                    vertices.extend(tri.iter().map(|&v| w.to_world(v)));
                    faces.push(face);
                }
            }
            let triangles: Vec<[u32; 3]> = (0..faces.len() as u32).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
            let forces: Option<Vec<Vec3>> = w
                .facet_forces()
                .map(|f| faces.iter().map(|&k| f.get(k).copied().unwrap_or_default()).collect());
            let cells: Vec<(&str, &[Vec3])> = match &forces {
                Some(f) => vec![("face_force", &f[..])],
                None => Vec::new(),
            };
            write_mesh_vtp(path, &vertices, &triangles, &cells, Some(time))?;
            Ok(true)
        }
        Shape::Cylinder { .. } => Ok(false),
    }
}

/// The (time, part, file) entries of a `.pvd` written by [`PvdSeries`] (none if it cannot be
/// read): one `<DataSet .../>` per line, attributes as that writer puts them (file names are the
/// runner's own, with nothing to unescape).
fn read_pvd_entries(path: &Path) -> Vec<(f64, u32, String)> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    let attr = |line: &str, name: &str| -> Option<String> {
        let key = format!(" {name}=\"");
        let start = line.find(&key)? + key.len();
        let end = line[start..].find('"')? + start;
        Some(line[start..end].to_string())
    };
    text.lines()
        .filter(|l| l.trim_start().starts_with("<DataSet "))
        .filter_map(|l| {
            let t = attr(l, "timestep")?.parse().ok()?;
            let part = attr(l, "part")?.parse().ok()?;
            Some((t, part, attr(l, "file")?))
        })
        .collect()
}

/// A `.pvd` collection (ParaView's time series of datasets). Every [`PvdSeries::add`] rewrites
/// the file, so an interrupted run still leaves a readable series of the steps written so far.
#[derive(Debug, Clone)]
pub struct PvdSeries {
    path: PathBuf,
    entries: Vec<(f64, u32, String)>,
}

impl PvdSeries {
    /// An empty series that will be written to `path` (nothing is written until the first `add`).
    pub fn new(path: impl Into<PathBuf>) -> Self {
        PvdSeries {
            path: path.into(),
            entries: Vec::new(),
        }
    }

    /// Adds dataset `file` (a path relative to the `.pvd`'s directory, as ParaView resolves it)
    /// at simulated time `time` (s) as part `part` (e.g. 0 = particles, 1.. = meshes), and rewrites
    /// the collection.
    pub fn add(&mut self, time: f64, part: u32, file: &str) -> Result<(), OutputError> {
        self.entries.push((time, part, file.to_string()));
        write_atomic(&self.path, self.to_xml().as_bytes())
    }

    /// The entries so far: (time in s, part, file).
    pub fn entries(&self) -> &[(f64, u32, String)] {
        &self.entries
    }

    /// The collection as XML text.
    pub fn to_xml(&self) -> String {
        let mut x = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
        );
        for (t, part, file) in &self.entries {
            // `{:e}` is round-trip exact and strtod-readable.
            let _ = writeln!(
                x,
                "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"{part}\" file=\"{}\"/>",
                escape(file)
            );
        }
        x.push_str("  </Collection>\n</VTKFile>\n");
        x
    }
}
