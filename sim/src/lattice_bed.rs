//! The LIGGGHTS comparison bed: monodisperse spheres on a jittered simple-cubic lattice dropped
//! into a box of five walls (floor and four sides), with the model of the LIGGGHTS anchor runs
//! (`../shared/reference/liggghts-anchor/`): Hertz with tangential history, rolling friction and
//! `sjkr` cohesion (or JKR, or none), the walls of the particles' own material.
//!
//! Differences from LIGGGHTS that the comparison keeps: rolling friction is EDEM's type A
//! (per-body ω̂, contact arm, friction-limit normal force) where LIGGGHTS `cdt` uses the relative ω,
//! R* and the elastic normal force — the same cost per contact; integration is velocity Verlet in
//! both (`fix nve/sphere`). The tangential spring is projected into the new tangent plane as
//! LIGGGHTS does ([`HistoryUpdate::Project`]), not rotated (our default).

use std::path::Path;

use crate::contact::{ContactOptions, HistoryUpdate};
use crate::error::Result;
use crate::generate::Rng;
use crate::geometry::Plane;
use crate::material::{Interaction, Material, MaterialTable};
use crate::particles::ParticleSpec;
use crate::sim::{SimOptions, Simulation, TimeStep};
use crate::vec3::Vec3;

/// Cohesion of the bed's contacts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BedCohesion {
    /// None.
    None,
    /// LIGGGHTS `sjkr` with this cohesion energy density (J/m³).
    Sjkr(f64),
    /// EDEM JKR with this surface energy (J/m²).
    Jkr(f64),
}

/// A jittered-lattice bed in a walled box (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct LatticeBed {
    /// Lattice sites along x, y, z.
    pub counts: [usize; 3],
    /// Lattice spacing (m); the box is `counts[0]·spacing × counts[1]·spacing`, open at the top.
    pub spacing: f64,
    /// Sphere radius (m).
    pub radius: f64,
    /// Uniform random displacement per axis, ± this (m).
    pub jitter: f64,
    /// Seed of the jitter.
    pub seed: u64,
    /// Shear modulus (Pa), Poisson ratio and density (kg/m³) of spheres and walls.
    pub shear_modulus: f64,
    /// Poisson ratio.
    pub poisson_ratio: f64,
    /// Density (kg/m³).
    pub density: f64,
    /// Restitution.
    pub restitution: f64,
    /// Sliding friction μs.
    pub friction: f64,
    /// Rolling friction μr.
    pub rolling_friction: f64,
    /// Cohesion.
    pub cohesion: BedCohesion,
    /// Time step (s).
    pub dt: f64,
    /// Verlet skin (m).
    pub skin: f64,
    /// Worker threads (0 = all cores).
    pub threads: usize,
}

impl LatticeBed {
    /// The anchor's bed with `counts` lattice sites: 5 mm spacing, R = 2 mm, ±0.45 mm jitter,
    /// G = 1e7 Pa, ν = 0.3, 2500 kg/m³, e = 0.5, μs = 0.5, μr = 0.1, sjkr 1e5 J/m³, dt = 2e-5 s,
    /// skin 0.8 mm.
    pub fn anchor(counts: [usize; 3]) -> Self {
        LatticeBed {
            counts,
            spacing: 0.005,
            radius: 0.002,
            jitter: 0.00045,
            seed: 15485863,
            shear_modulus: 1e7,
            poisson_ratio: 0.3,
            density: 2500.0,
            restitution: 0.5,
            friction: 0.5,
            rolling_friction: 0.1,
            cohesion: BedCohesion::Sjkr(1e5),
            dt: 2e-5,
            skin: 0.0008,
            threads: 0,
        }
    }

    /// Box extent (x, y) (m).
    pub fn box_size(&self) -> (f64, f64) {
        (
            self.counts[0] as f64 * self.spacing,
            self.counts[1] as f64 * self.spacing,
        )
    }

    /// The simulation with materials and walls but no particles.
    pub fn empty(&self) -> Result<Simulation> {
        self.empty_with(|_, _| Ok(()))
    }

    /// [`LatticeBed::empty`] with `edit` applied to its materials (the bed's is material 0) and
    /// options first: bonds, gravity, rolling model and the like.
    pub fn empty_with(
        &self,
        edit: impl FnOnce(&mut MaterialTable, &mut SimOptions) -> Result<()>,
    ) -> Result<Simulation> {
        let mut t = MaterialTable::new();
        let m = t.add(Material::new(
            "bed",
            self.shear_modulus,
            self.poisson_ratio,
            self.density,
        ))?;
        let mut it = Interaction::new(self.restitution, self.friction, self.rolling_friction);
        match self.cohesion {
            BedCohesion::None => {}
            BedCohesion::Sjkr(k) => it = it.with_cohesion_energy_density(k),
            BedCohesion::Jkr(g) => it = it.with_surface_energy(g),
        }
        t.set_interaction(m, m, it)?;
        let mut opts = SimOptions {
            // LIGGGHTS' tangential history: the spring is projected into the new tangent plane,
            // not also rescaled to its old length (our default), so the models are the same.
            contact: ContactOptions {
                history: HistoryUpdate::Project,
                ..ContactOptions::default()
            },
            time_step: TimeStep::Fixed(self.dt),
            neighbour_skin: Some(self.skin),
            threads: self.threads,
            ..SimOptions::default()
        };
        edit(&mut t, &mut opts)?;
        let mut sim = Simulation::new(t, opts)?;
        let (lx, ly) = self.box_size();
        for (p, n) in [
            (Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0)),
            (Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0)),
            (Vec3::new(lx, 0.0, 0.0), Vec3::new(-1.0, 0.0, 0.0)),
            (Vec3::ZERO, Vec3::new(0.0, 1.0, 0.0)),
            (Vec3::new(0.0, ly, 0.0), Vec3::new(0.0, -1.0, 0.0)),
        ] {
            sim.add_plane(Plane::new(p, n, m)?)?;
        }
        Ok(sim)
    }

    /// Lattice sites at (i + ½)·spacing, each displaced by a uniform ±`jitter` per axis.
    pub fn lattice(&self) -> Vec<Vec3> {
        let mut rng = Rng::new(self.seed);
        let mut j = || (2.0 * rng.uniform() - 1.0) * self.jitter;
        let [nx, ny, nz] = self.counts;
        let mut out = Vec::with_capacity(nx * ny * nz);
        for k in 0..nz {
            for jy in 0..ny {
                for i in 0..nx {
                    let c = Vec3::new(i as f64 + 0.5, jy as f64 + 0.5, k as f64 + 0.5) * self.spacing;
                    out.push(c + Vec3::new(j(), j(), j()));
                }
            }
        }
        out
    }

    /// The bed with spheres at `positions`, at rest, sorted for locality.
    pub fn build_from(&self, positions: &[Vec3]) -> Result<Simulation> {
        self.build_from_with(positions, |_, _| Ok(()))
    }

    /// [`LatticeBed::build_from`] with the edit of [`LatticeBed::empty_with`].
    pub fn build_from_with(
        &self,
        positions: &[Vec3],
        edit: impl FnOnce(&mut MaterialTable, &mut SimOptions) -> Result<()>,
    ) -> Result<Simulation> {
        let mut sim = self.empty_with(edit)?;
        for &p in positions {
            sim.add_particle(ParticleSpec::new(p, self.radius, 0))?;
        }
        sim.sort_spatially();
        Ok(sim)
    }

    /// The unsettled lattice bed.
    pub fn build(&self) -> Result<Simulation> {
        self.build_from(&self.lattice())
    }

    /// [`LatticeBed::build`] with the edit of [`LatticeBed::empty_with`].
    pub fn build_with(
        &self,
        edit: impl FnOnce(&mut MaterialTable, &mut SimOptions) -> Result<()>,
    ) -> Result<Simulation> {
        self.build_from_with(&self.lattice(), edit)
    }
}

/// Reads sphere centres from a LAMMPS/LIGGGHTS text dump (`write_dump all custom FILE id x y z`,
/// any column order, other columns ignored; the last snapshot if there are several).
pub fn read_dump_positions(path: &Path) -> std::result::Result<Vec<Vec3>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    parse_dump_positions(&text).map_err(|e| format!("{}:{e}", path.display()))
}

/// Parses a LAMMPS text dump (see [`read_dump_positions`]); errors start with the line number.
pub fn parse_dump_positions(text: &str) -> std::result::Result<Vec<Vec3>, String> {
    let mut lines = text.lines().enumerate();
    let mut out: Option<Vec<Vec3>> = None;
    let mut natoms: Option<usize> = None;
    while let Some((ln, line)) = lines.next() {
        let line = line.trim();
        if line.starts_with("ITEM: NUMBER OF ATOMS") {
            let (ln2, v) = lines.next().ok_or(format!("{}: missing atom count", ln + 1))?;
            natoms = Some(
                v.trim()
                    .parse()
                    .map_err(|_| format!("{}: atom count {:?} is not a number", ln2 + 1, v.trim()))?,
            );
        } else if let Some(cols) = line.strip_prefix("ITEM: ATOMS") {
            let cols: Vec<&str> = cols.split_whitespace().collect();
            let col = |name: &str| {
                cols.iter()
                    .position(|c| *c == name)
                    .ok_or(format!("{}: no column {name:?} in {:?}", ln + 1, cols))
            };
            let (cx, cy, cz) = (col("x")?, col("y")?, col("z")?);
            let n = natoms.ok_or(format!("{}: ATOMS before NUMBER OF ATOMS", ln + 1))?;
            let mut v = Vec::with_capacity(n.min(1 << 24));
            for _ in 0..n {
                let (l, row) = lines.next().ok_or(format!("{}: fewer than {n} atom rows", ln + 1))?;
                let f: Vec<&str> = row.split_whitespace().collect();
                let get = |c: usize| -> std::result::Result<f64, String> {
                    let s = f.get(c).ok_or(format!("{}: missing column {}", l + 1, c + 1))?;
                    let x: f64 = s.parse().map_err(|_| format!("{}: {s:?} is not a number", l + 1))?;
                    if x.is_finite() {
                        Ok(x)
                    } else {
                        Err(format!("{}: {s:?} is not finite", l + 1))
                    }
                };
                v.push(Vec3::new(get(cx)?, get(cy)?, get(cz)?));
            }
            out = Some(v);
        }
    }
    out.ok_or_else(|| "1: no ITEM: ATOMS section".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dump_round_trip_and_errors() {
        let text = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\n\
                    ITEM: ATOMS id z x y\n1 0.3 0.1 0.2\n2 0.6 0.4 0.5\n";
        let p = parse_dump_positions(text).unwrap();
        assert_eq!(p, vec![Vec3::new(0.1, 0.2, 0.3), Vec3::new(0.4, 0.5, 0.6)]);
        let bad = text.replace("0.6 0.4", "0.6 nan");
        assert!(parse_dump_positions(&bad).unwrap_err().starts_with("11:"));
        assert!(parse_dump_positions(&text[..text.len() - 14]).is_err());
        assert!(parse_dump_positions("").is_err());
    }

    #[test]
    fn dump_parser_never_panics() {
        // Every prefix and a few corruptions of a valid dump: errors, never a panic.
        let text = "ITEM: NUMBER OF ATOMS\n3\nITEM: ATOMS x y z\n1 2 3\n4 5 6\n7 8 9\n";
        for k in 0..=text.len() {
            let _ = parse_dump_positions(&text[..k]);
            let mut s = text.as_bytes().to_vec();
            if k < s.len() {
                s[k] = b'#';
                let _ = parse_dump_positions(&String::from_utf8_lossy(&s));
            }
        }
    }

    #[test]
    fn lattice_has_no_overlaps_and_fills_the_box() {
        let bed = LatticeBed::anchor([4, 3, 5]);
        let p = bed.lattice();
        assert_eq!(p.len(), 60);
        let (lx, ly) = bed.box_size();
        for (i, a) in p.iter().enumerate() {
            assert!(a.x > bed.radius && a.x < lx - bed.radius && a.y > bed.radius && a.y < ly - bed.radius);
            for b in &p[i + 1..] {
                // 5 mm − 2·0.45 mm per axis > 4 mm: no initial overlap.
                assert!((*a - *b).norm() > 2.0 * bed.radius);
            }
        }
    }
}
