//! STL reading (ASCII and binary) and writing.
//!
//! The format is detected as binary when the file is exactly 84 + 50·n bytes for the triangle
//! count n in its header (many binary files also start with `solid`), else as ASCII when it starts
//! with `solid`. Stored facet normals are ignored (the vertex order defines the triangle). Errors
//! name the line (ASCII) or byte offset (binary); no input panics.

use std::path::Path;

use thiserror::Error;

use crate::mesh::Mesh;
use crate::vec3::Vec3;

/// A triangle as three vertices.
pub type Triangle = [Vec3; 3];

/// Why an STL file could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StlError {
    /// Malformed ASCII STL.
    #[error("ASCII STL, line {line}: {message}")]
    Ascii {
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// Malformed binary STL.
    #[error("binary STL, byte {offset}: {message}")]
    Binary {
        /// Byte offset of the problem.
        offset: usize,
        /// What was wrong.
        message: String,
    },
    /// The file holds no triangles.
    #[error("STL file holds no triangles")]
    Empty,
    /// The triangles do not make a mesh.
    #[error("STL triangles do not make a mesh: {0}")]
    Mesh(String),
    /// The file could not be read.
    #[error("cannot read STL file {path}: {message}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        message: String,
    },
}

/// Parses an STL file (ASCII or binary, detected as in the module docs).
pub fn parse_stl(bytes: &[u8]) -> Result<Vec<Triangle>, StlError> {
    let declared = bytes
        .get(80..84)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as u64);
    if let Some(n) = declared {
        if 84 + 50 * n == bytes.len() as u64 {
            return parse_binary_stl(bytes);
        }
    }
    let start = bytes
        .iter()
        .position(|b| !b.is_ascii_whitespace())
        .unwrap_or(bytes.len());
    let head = &bytes[start..bytes.len().min(start + 5)];
    if head.eq_ignore_ascii_case(b"solid") {
        parse_ascii_stl(bytes)
    } else {
        parse_binary_stl(bytes)
    }
}

/// Reads and parses an STL file.
pub fn read_stl(path: &Path) -> Result<Vec<Triangle>, StlError> {
    let bytes = std::fs::read(path).map_err(|e| StlError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    parse_stl(&bytes)
}

/// Parses an STL file (either format) into a [`Mesh`].
pub fn mesh_from_stl(bytes: &[u8]) -> Result<Mesh, StlError> {
    Mesh::new(&parse_stl(bytes)?).map_err(|e| StlError::Mesh(e.to_string()))
}

/// Reads an STL file (either format) into a [`Mesh`].
pub fn load_stl_mesh(path: &Path) -> Result<Mesh, StlError> {
    Mesh::new(&read_stl(path)?).map_err(|e| StlError::Mesh(e.to_string()))
}

/// Parses a binary STL: 80-byte header, u32 count, then per triangle 12 little-endian f32 (normal,
/// three vertices) and a u16 attribute.
pub fn parse_binary_stl(bytes: &[u8]) -> Result<Vec<Triangle>, StlError> {
    if bytes.len() < 84 {
        return Err(StlError::Binary {
            offset: bytes.len(),
            message: format!("file is {} bytes, shorter than the 84-byte header", bytes.len()),
        });
    }
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
    let want = 84 + 50 * n;
    if want != bytes.len() as u64 {
        return Err(StlError::Binary {
            offset: 80,
            message: format!(
                "header declares {n} triangles ({want} bytes) but the file has {} bytes",
                bytes.len()
            ),
        });
    }
    if n == 0 {
        return Err(StlError::Empty);
    }
    let mut out = Vec::with_capacity(n as usize);
    for (t, rec) in bytes[84..].chunks_exact(50).enumerate() {
        let f = |k: usize| f32::from_le_bytes([rec[4 * k], rec[4 * k + 1], rec[4 * k + 2], rec[4 * k + 3]]) as f64;
        let mut tri = [Vec3::ZERO; 3];
        for (v, slot) in tri.iter_mut().enumerate() {
            let base = 3 + 3 * v;
            *slot = Vec3::new(f(base), f(base + 1), f(base + 2));
            if !slot.is_finite() {
                return Err(StlError::Binary {
                    offset: 84 + 50 * t + 4 * base,
                    message: format!("triangle {t} vertex {v} is not finite"),
                });
            }
        }
        out.push(tri);
    }
    Ok(out)
}

/// Whitespace tokens with their 1-based line numbers.
struct Tokens<'a> {
    text: &'a [u8],
    pos: usize,
    line: usize,
}

impl<'a> Tokens<'a> {
    fn next(&mut self) -> Option<(&'a [u8], usize)> {
        while self.pos < self.text.len() && self.text[self.pos].is_ascii_whitespace() {
            if self.text[self.pos] == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
        if self.pos == self.text.len() {
            return None;
        }
        let s = self.pos;
        while self.pos < self.text.len() && !self.text[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        Some((&self.text[s..self.pos], self.line))
    }

    /// Skips the rest of the current line (solid names may contain spaces).
    fn skip_line(&mut self) {
        while self.pos < self.text.len() && self.text[self.pos] != b'\n' {
            self.pos += 1;
        }
    }

    fn err(&self, line: usize, message: String) -> StlError {
        StlError::Ascii { line, message }
    }

    fn keyword(&mut self, want: &str) -> Result<usize, StlError> {
        match self.next() {
            Some((t, line)) if t.eq_ignore_ascii_case(want.as_bytes()) => Ok(line),
            Some((t, line)) => Err(self.err(
                line,
                format!("expected `{want}`, found `{}`", String::from_utf8_lossy(t)),
            )),
            None => Err(self.err(self.line, format!("expected `{want}`, found end of file"))),
        }
    }

    fn number(&mut self, what: &str) -> Result<f64, StlError> {
        let Some((t, line)) = self.next() else {
            return Err(self.err(self.line, format!("expected {what}, found end of file")));
        };
        let v = std::str::from_utf8(t).ok().and_then(|s| s.parse::<f64>().ok());
        match v {
            Some(v) if v.is_finite() => Ok(v),
            _ => Err(self.err(
                line,
                format!(
                    "expected a finite number for {what}, found `{}`",
                    String::from_utf8_lossy(t)
                ),
            )),
        }
    }
}

/// Parses an ASCII STL (`solid … facet normal … outer loop vertex ×3 endloop endfacet … endsolid`,
/// keywords case-insensitive; several solids in one file are concatenated).
pub fn parse_ascii_stl(bytes: &[u8]) -> Result<Vec<Triangle>, StlError> {
    let mut tk = Tokens {
        text: bytes,
        pos: 0,
        line: 1,
    };
    let mut out = Vec::new();
    tk.keyword("solid")?;
    tk.skip_line();
    loop {
        let Some((t, line)) = tk.next() else {
            return Err(tk.err(tk.line, "missing `endsolid` at end of file".into()));
        };
        if t.eq_ignore_ascii_case(b"endsolid") {
            tk.skip_line();
            match tk.next() {
                None => break,
                Some((t, _)) if t.eq_ignore_ascii_case(b"solid") => {
                    tk.skip_line();
                    continue;
                }
                Some((t, line)) => {
                    return Err(tk.err(
                        line,
                        format!(
                            "expected `solid` or end of file, found `{}`",
                            String::from_utf8_lossy(t)
                        ),
                    ))
                }
            }
        }
        if !t.eq_ignore_ascii_case(b"facet") {
            return Err(tk.err(
                line,
                format!("expected `facet` or `endsolid`, found `{}`", String::from_utf8_lossy(t)),
            ));
        }
        tk.keyword("normal")?;
        for c in ["normal x", "normal y", "normal z"] {
            tk.number(c)?;
        }
        tk.keyword("outer")?;
        tk.keyword("loop")?;
        let mut tri = [Vec3::ZERO; 3];
        for slot in &mut tri {
            tk.keyword("vertex")?;
            *slot = Vec3::new(tk.number("vertex x")?, tk.number("vertex y")?, tk.number("vertex z")?);
        }
        tk.keyword("endloop")?;
        tk.keyword("endfacet")?;
        out.push(tri);
    }
    if out.is_empty() {
        return Err(StlError::Empty);
    }
    Ok(out)
}

fn facet_normal(t: &Triangle) -> Vec3 {
    (t[1] - t[0]).cross(t[2] - t[0]).normalized().unwrap_or(Vec3::ZERO)
}

/// Writes triangles as ASCII STL (full `f64` round-trip precision).
pub fn write_ascii_stl(name: &str, tris: &[Triangle]) -> String {
    use std::fmt::Write;
    let mut s = format!("solid {name}\n");
    for t in tris {
        let n = facet_normal(t);
        // Writing to a String cannot fail.
        let _ = writeln!(s, "  facet normal {:e} {:e} {:e}\n    outer loop", n.x, n.y, n.z);
        for v in t {
            let _ = writeln!(s, "      vertex {:e} {:e} {:e}", v.x, v.y, v.z);
        }
        s.push_str("    endloop\n  endfacet\n");
    }
    let _ = writeln!(s, "endsolid {name}");
    s
}

/// Writes triangles as binary STL (coordinates rounded to `f32`).
pub fn write_binary_stl(tris: &[Triangle]) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b[..12].copy_from_slice(b"shovel-sim  ");
    b.extend_from_slice(&(tris.len() as u32).to_le_bytes());
    for t in tris {
        let n = facet_normal(t);
        for v in [n, t[0], t[1], t[2]] {
            for k in 0..3 {
                b.extend_from_slice(&(v[k] as f32).to_le_bytes());
            }
        }
        b.extend_from_slice(&[0, 0]);
    }
    b
}
