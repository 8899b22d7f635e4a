//! STL reading: ASCII and binary of the same cube give the same mesh, errors name the line or byte,
//! and no input panics.

use shovel_sim::stl::{parse_ascii_stl, parse_binary_stl, parse_stl, read_stl, write_ascii_stl, write_binary_stl};
use shovel_sim::*;

/// A unit-ish cube with f32-exact coordinates, 12 triangles.
fn cube() -> Vec<[Vec3; 3]> {
    shovel_sim::mesh::box_triangles(Vec3::new(-0.25, -0.25, -0.25), Vec3::new(0.75, 0.75, 0.75))
}

#[test]
fn ascii_and_binary_cube_give_the_same_mesh() {
    let tris = cube();
    let ascii = write_ascii_stl("cube", &tris);
    let mut binary = write_binary_stl(&tris);
    // Many exporters start binary headers with "solid": detection must go by size.
    binary[..5].copy_from_slice(b"solid");
    let a = parse_stl(ascii.as_bytes()).unwrap();
    let b = parse_stl(&binary).unwrap();
    assert_eq!(a, tris);
    assert_eq!(b, tris);
    let (ma, mb) = (Mesh::new(&a).unwrap(), Mesh::new(&b).unwrap());
    assert_eq!(ma, mb);
    assert_eq!(ma.len(), 12);
    assert_eq!(ma.vertices().len(), 8);
    // Outward normals of the cube as written.
    for (t, n) in ma.normals().iter().enumerate() {
        let [p, q, r] = ma.triangle(t);
        let centroid = (p + q + r) / 3.0 - Vec3::new(0.25, 0.25, 0.25);
        assert!(n.dot(centroid) > 0.0);
    }
    // Hand-written ASCII with odd case, extra whitespace, names with spaces, two solids.
    let text = "  solid my part\nfacet normal 0 0 1\n outer loop\n  VERTEX 0 0 0\n vertex 1 0 0\n vertex 0 1 0\n endloop\nendfacet\nendsolid my part\nsolid b\n facet normal 0 0 0 outer loop vertex 0 0 1 vertex 1 0 1 vertex 0 1 1e0 endloop endfacet endsolid\n";
    let t = parse_ascii_stl(text.as_bytes()).unwrap();
    assert_eq!(t.len(), 2);
    assert_eq!(t[1][2], Vec3::new(0.0, 1.0, 1.0));
    // From a file.
    let path = std::env::temp_dir().join(format!("shovel-geometry-stl-{}.stl", std::process::id()));
    std::fs::write(&path, &binary).unwrap();
    assert_eq!(read_stl(&path).unwrap(), tris);
    assert_eq!(shovel_sim::stl::load_stl_mesh(&path).unwrap(), ma);
    assert_eq!(shovel_sim::stl::mesh_from_stl(ascii.as_bytes()).unwrap(), ma);
    let _ = std::fs::remove_file(&path);
    let missing = read_stl(std::path::Path::new("/nonexistent/x.stl")).unwrap_err();
    assert!(matches!(missing, StlError::Io { .. }) && missing.to_string().contains("/nonexistent/x.stl"));
}

#[test]
fn errors_name_the_line_or_byte() {
    let good = write_ascii_stl("c", &cube());
    // Corrupt the y coordinate of the second vertex of the first facet (line 5).
    let mut lines: Vec<String> = good.lines().map(String::from).collect();
    lines[4] = "      vertex 1.0 abc 0".into();
    let e = parse_stl(lines.join("\n").as_bytes()).unwrap_err();
    assert_eq!(
        e,
        StlError::Ascii {
            line: 5,
            message: "expected a finite number for vertex y, found `abc`".into()
        }
    );
    assert!(e.to_string().contains("line 5"), "{e}");
    // A missing vertex: `endloop` where `vertex` was expected, on line 6.
    let mut l2: Vec<String> = good.lines().map(String::from).collect();
    l2.remove(5);
    let e = parse_stl(l2.join("\n").as_bytes()).unwrap_err();
    assert!(matches!(e, StlError::Ascii { line: 6, .. }), "{e}");
    // No endsolid.
    let cut = good.replace("endsolid c\n", "");
    let e = parse_stl(cut.as_bytes()).unwrap_err();
    assert!(e.to_string().contains("endsolid"), "{e}");
    assert!(matches!(e, StlError::Ascii { line: 86, .. }), "{e}");
    // Non-finite numbers are rejected.
    let e = parse_stl(good.replacen("vertex -2.5e-1", "vertex inf", 1).as_bytes()).unwrap_err();
    assert!(matches!(e, StlError::Ascii { line: 4, .. }), "{e}");

    let bin = write_binary_stl(&cube());
    let e = parse_binary_stl(&bin[..bin.len() - 1]).unwrap_err();
    assert_eq!(
        e,
        StlError::Binary {
            offset: 80,
            message: "header declares 12 triangles (684 bytes) but the file has 683 bytes".into()
        }
    );
    let e = parse_stl(&bin[..40]).unwrap_err();
    assert!(matches!(e, StlError::Binary { offset: 40, .. }), "{e}");
    // A NaN in triangle 3, vertex 1, x: byte 84 + 50·3 + 4·(3 + 3).
    let mut nan = bin.clone();
    let off = 84 + 50 * 3 + 4 * 6;
    nan[off..off + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    let e = parse_stl(&nan).unwrap_err();
    assert_eq!(
        e,
        StlError::Binary {
            offset: off,
            message: "triangle 3 vertex 1 is not finite".into()
        }
    );
    assert_eq!(parse_stl(&write_binary_stl(&[])).unwrap_err(), StlError::Empty);
    assert_eq!(parse_stl(b"solid x\nendsolid x\n").unwrap_err(), StlError::Empty);
}

/// xorshift64*: deterministic pseudo-random bytes without a dependency.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

#[test]
fn arbitrary_bytes_never_panic() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let ascii = write_ascii_stl("c", &cube()).into_bytes();
    let binary = write_binary_stl(&cube());
    let tokens: [&[u8]; 10] = [
        b"solid",
        b"facet",
        b"normal",
        b"outer",
        b"loop",
        b"vertex",
        b"endloop",
        b"endfacet",
        b"endsolid",
        b"1e308",
    ];
    let mut parsed = 0;
    for case in 0..20_000 {
        let bytes: Vec<u8> = match case % 4 {
            // Pure noise, sometimes behind a `solid` prefix.
            0 => {
                let n = rng.below(300);
                let mut b: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
                if rng.below(2) == 0 {
                    b.splice(0..0, b"solid ".iter().copied());
                }
                b
            }
            // Mutated valid files: flipped bytes, truncation, inserted keywords.
            1 | 2 => {
                let mut b = if case % 4 == 1 { ascii.clone() } else { binary.clone() };
                for _ in 0..1 + rng.below(8) {
                    match rng.below(3) {
                        0 => {
                            let i = rng.below(b.len());
                            if let Some(x) = b.get_mut(i) {
                                *x = rng.next() as u8;
                            }
                        }
                        1 => b.truncate(rng.below(b.len() + 1)),
                        _ => {
                            let i = rng.below(b.len() + 1);
                            let t = tokens[rng.below(tokens.len())];
                            b.splice(i..i, t.iter().copied().chain([b' ']));
                        }
                    }
                }
                b
            }
            // Size-consistent binary with random payload (NaN, infinities, huge values).
            _ => {
                let n = rng.below(6);
                let mut b = vec![0u8; 80];
                b.extend_from_slice(&(n as u32).to_le_bytes());
                b.extend((0..50 * n).map(|_| rng.next() as u8));
                b
            }
        };
        if let Ok(tris) = parse_stl(&bytes) {
            parsed += 1;
            // Whatever parses must also build a mesh whose contact queries are safe.
            if let Ok(m) = Mesh::new(&tris) {
                let mut scratch = shovel_sim::mesh::MeshScratch::default();
                let mut out = Vec::new();
                let (lo, hi) = m.bounds();
                for x in [lo, hi, (lo + hi) * 0.5, m.vertices()[0], Vec3::ZERO] {
                    m.contacts(x, 1.0 + 0.01 * (hi - lo).norm(), &mut scratch, &mut out);
                }
            }
        }
    }
    assert!(parsed > 100, "{parsed}");
}
