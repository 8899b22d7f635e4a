//! Particle generation: fill a region (axis-aligned box or vertical cylinder) with a polydisperse
//! radius distribution to a target solid fraction by random sequential insertion (RSA) without
//! overlap, optionally in layers with gravity settling in between, and removal or report of
//! particles that escaped a domain box.
//!
//! The radii are drawn first (seeded, deterministic) until their total volume reaches the target
//! volume φ·V, then inserted largest first: the placed set is an unbiased sample of the
//! distribution (no radius is redrawn because it did not fit), and large particles find room
//! before the region crowds. Each particle is tried at up to [`Fill::max_attempts`] uniformly
//! random positions where it lies wholly inside the region and overlaps nothing placed so far
//! (existing particles included); overlap checks use a hashed cell grid. RSA jams near φ ≈ 0.38
//! for equal spheres, so targets above ~0.35 may not be reached: the [`FillReport`] says how many
//! particles did not fit. Denser beds come from settling ([`fill_in_layers`]).

use std::collections::HashMap;

use crate::error::{check, Result, SimError};
use crate::material::MaterialId;
use crate::particles::ParticleSpec;
use crate::periodic::Periodic;
use crate::sim::Simulation;
use crate::vec3::Vec3;
use core::f64::consts::PI;

/// A small deterministic random number generator (SplitMix64), so generated beds are the same on
/// every platform and version for a given seed.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Rng { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        // 1 − u lies in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }
}

/// A region to fill.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Region {
    /// Axis-aligned box from `min` to `max` (m).
    Box {
        /// Lower corner (m).
        min: Vec3,
        /// Upper corner (m).
        max: Vec3,
    },
    /// Vertical (z-axis) cylinder with axis through (`center_x`, `center_y`) (m).
    Cylinder {
        /// Axis x (m).
        center_x: f64,
        /// Axis y (m).
        center_y: f64,
        /// Radius (m), > 0.
        radius: f64,
        /// Bottom (m).
        z_min: f64,
        /// Top (m), > `z_min`.
        z_max: f64,
    },
}

impl Region {
    /// Volume (m³).
    pub fn volume(&self) -> f64 {
        match *self {
            Region::Box { min, max } => (max.x - min.x) * (max.y - min.y) * (max.z - min.z),
            Region::Cylinder {
                radius, z_min, z_max, ..
            } => PI * radius * radius * (z_max - z_min),
        }
    }

    /// Rejects empty or non-finite regions, naming the field under `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let f = |s: &str| {
            let s = format!("{prefix}.{s}");
            move || s
        };
        match *self {
            Region::Box { min, max } => {
                check(f("min"), min.norm(), min.is_finite(), "finite")?;
                check(f("max"), max.norm(), max.is_finite(), "finite")?;
                for (k, name) in ["max.x", "max.y", "max.z"].iter().enumerate() {
                    check(f(name), max[k], max[k] > min[k], "> min")?;
                }
                Ok(())
            }
            Region::Cylinder {
                center_x,
                center_y,
                radius,
                z_min,
                z_max,
            } => {
                check(
                    f("center"),
                    center_x.hypot(center_y),
                    center_x.is_finite() && center_y.is_finite(),
                    "finite",
                )?;
                check(f("radius"), radius, radius > 0.0, "> 0 m")?;
                check(f("z_min"), z_min, true, "finite")?;
                check(f("z_max"), z_max, z_max > z_min, "> z_min")
            }
        }
    }

    /// The bottom and top z (m).
    pub fn z_range(&self) -> (f64, f64) {
        match *self {
            Region::Box { min, max } => (min.z, max.z),
            Region::Cylinder { z_min, z_max, .. } => (z_min, z_max),
        }
    }

    /// The same region cut to the slab `z0 ≤ z ≤ z1`.
    pub fn slab(&self, z0: f64, z1: f64) -> Region {
        match *self {
            Region::Box { min, max } => Region::Box {
                min: Vec3::new(min.x, min.y, z0),
                max: Vec3::new(max.x, max.y, z1),
            },
            Region::Cylinder {
                center_x,
                center_y,
                radius,
                ..
            } => Region::Cylinder {
                center_x,
                center_y,
                radius,
                z_min: z0,
                z_max: z1,
            },
        }
    }

    /// A uniformly random centre for a sphere of radius `r` lying wholly inside, or `None` if the
    /// sphere cannot fit. Along the periodic axes of `per` a box is not shrunk by `r` (the sphere
    /// continues across the seam).
    fn sample(&self, r: f64, rng: &mut Rng, per: &Periodic) -> Option<Vec3> {
        match *self {
            Region::Box { min, max } => {
                let m = Vec3::from([0, 1, 2].map(|k| if per.axis(k).is_some() { 0.0 } else { r }));
                let lo = min + m;
                let hi = max - m;
                if hi.x < lo.x || hi.y < lo.y || hi.z < lo.z {
                    return None;
                }
                Some(Vec3::new(
                    lo.x + (hi.x - lo.x) * rng.uniform(),
                    lo.y + (hi.y - lo.y) * rng.uniform(),
                    lo.z + (hi.z - lo.z) * rng.uniform(),
                ))
            }
            Region::Cylinder {
                center_x,
                center_y,
                radius,
                z_min,
                z_max,
            } => {
                let rr = radius - r;
                let (z0, z1) = (z_min + r, z_max - r);
                if rr < 0.0 || z1 < z0 {
                    return None;
                }
                // Uniform over the disk: radius ∝ √u.
                let rho = rr * rng.uniform().sqrt();
                let phi = 2.0 * PI * rng.uniform();
                Some(Vec3::new(
                    center_x + rho * phi.cos(),
                    center_y + rho * phi.sin(),
                    z0 + (z1 - z0) * rng.uniform(),
                ))
            }
        }
    }
}

/// A radius distribution (m).
#[derive(Debug, Clone, PartialEq)]
pub enum RadiusDistribution {
    /// Every particle the same radius.
    Constant(f64),
    /// Uniform in [`min`, `max`].
    Uniform {
        /// Smallest radius (m), > 0.
        min: f64,
        /// Largest radius (m), ≥ `min`.
        max: f64,
    },
    /// Normal with `mean` and standard deviation `std`, truncated to [`min`, `max`] (by rejection).
    Normal {
        /// Mean before truncation (m).
        mean: f64,
        /// Standard deviation (m), ≥ 0.
        std: f64,
        /// Lower truncation (m), > 0.
        min: f64,
        /// Upper truncation (m), ≥ `min`.
        max: f64,
    },
    /// A discrete set of radii drawn with the given relative weights (by number).
    Discrete {
        /// The radii (m), each > 0.
        radii: Vec<f64>,
        /// Relative weights by number, ≥ 0, not all 0; same length as `radii`.
        weights: Vec<f64>,
    },
}

impl RadiusDistribution {
    /// Rejects impossible distributions, naming the field under `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let f = |s: &str| {
            let s = format!("{prefix}.{s}");
            move || s
        };
        match self {
            RadiusDistribution::Constant(r) => check(f("value"), *r, *r > 0.0, "> 0 m"),
            RadiusDistribution::Uniform { min, max } => {
                check(f("min"), *min, *min > 0.0, "> 0 m")?;
                check(f("max"), *max, *max >= *min, ">= min")
            }
            RadiusDistribution::Normal { mean, std, min, max } => {
                check(f("mean"), *mean, true, "finite")?;
                check(f("std"), *std, *std >= 0.0, ">= 0 m")?;
                check(f("min"), *min, *min > 0.0, "> 0 m")?;
                check(f("max"), *max, *max >= *min, ">= min")?;
                // Rejection must accept a reasonable share of the draws.
                let z = |x: f64| if *std > 0.0 { (x - mean) / std } else { 0.0 };
                let p = normal_cdf(z(*max)) - normal_cdf(z(*min));
                let inside = *std > 0.0 || (*mean >= *min && *mean <= *max);
                check(
                    f("mean"),
                    *mean,
                    inside && (*std == 0.0 || p > 1e-3),
                    "with at least 0.1 % of the normal within [min, max]",
                )
            }
            RadiusDistribution::Discrete { radii, weights } => {
                if radii.is_empty() || radii.len() != weights.len() {
                    return Err(SimError::InvalidParameter {
                        field: format!("{prefix}.weights"),
                        value: weights.len() as f64,
                        expected: "as many weights as radii (at least one)",
                    });
                }
                for (k, r) in radii.iter().enumerate() {
                    check(|| format!("{prefix}.radii[{k}]"), *r, *r > 0.0, "> 0 m")?;
                }
                for (k, w) in weights.iter().enumerate() {
                    check(|| format!("{prefix}.weights[{k}]"), *w, *w >= 0.0, ">= 0")?;
                }
                let total: f64 = weights.iter().sum();
                check(f("weights"), total, total > 0.0, "a positive sum")
            }
        }
    }

    /// Largest radius that can be drawn (m).
    pub fn max_radius(&self) -> f64 {
        match self {
            RadiusDistribution::Constant(r) => *r,
            RadiusDistribution::Uniform { max, .. } | RadiusDistribution::Normal { max, .. } => *max,
            RadiusDistribution::Discrete { radii, .. } => radii.iter().cloned().fold(0.0, f64::max),
        }
    }

    /// Mean radius of the distribution (m); for the truncated normal computed from the truncation.
    pub fn mean(&self) -> f64 {
        match self {
            RadiusDistribution::Constant(r) => *r,
            RadiusDistribution::Uniform { min, max } => 0.5 * (min + max),
            RadiusDistribution::Normal { mean, std, min, max } => {
                if *std == 0.0 {
                    return *mean;
                }
                let (a, b) = ((min - mean) / std, (max - mean) / std);
                let pdf = |x: f64| (-0.5 * x * x).exp() / (2.0 * PI).sqrt();
                mean + std * (pdf(a) - pdf(b)) / (normal_cdf(b) - normal_cdf(a))
            }
            RadiusDistribution::Discrete { radii, weights } => {
                let w: f64 = weights.iter().sum();
                radii.iter().zip(weights).map(|(r, q)| r * q).sum::<f64>() / w
            }
        }
    }

    /// Draws one radius (m). The distribution must be valid ([`RadiusDistribution::validate`]).
    pub fn draw(&self, rng: &mut Rng) -> f64 {
        match self {
            RadiusDistribution::Constant(r) => *r,
            RadiusDistribution::Uniform { min, max } => min + (max - min) * rng.uniform(),
            RadiusDistribution::Normal { mean, std, min, max } => {
                // Validation guarantees ≥ 0.1 % acceptance; the bound only guards invalid input.
                for _ in 0..1_000_000 {
                    let r = mean + std * rng.normal();
                    if r >= *min && r <= *max {
                        return r;
                    }
                }
                mean.clamp(*min, *max)
            }
            RadiusDistribution::Discrete { radii, weights } => {
                let total: f64 = weights.iter().sum();
                let mut u = rng.uniform() * total;
                for (r, w) in radii.iter().zip(weights) {
                    if u < *w {
                        return *r;
                    }
                    u -= w;
                }
                // Rounding at the top end: the last radius with a positive weight.
                radii
                    .iter()
                    .zip(weights)
                    .rev()
                    .find(|(_, w)| **w > 0.0)
                    .map_or(radii[0], |(r, _)| *r)
            }
        }
    }
}

/// Standard normal CDF (Abramowitz–Stegun 7.1.26 erf, |error| < 1.5e-7).
fn normal_cdf(x: f64) -> f64 {
    let z = x / core::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z.abs());
    let y = 1.0
        - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736) * t + 0.254_829_592)
            * t
            * (-z * z).exp();
    let erf = if z >= 0.0 { y } else { -y };
    0.5 * (1.0 + erf)
}

/// What to insert: region, radii, material, target and seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Fill {
    /// Region to fill.
    pub region: Region,
    /// Radius distribution.
    pub radii: RadiusDistribution,
    /// Material of the new particles.
    pub material: MaterialId,
    /// Target solid fraction φ = (particle volume)/(region volume), in (0, 1).
    pub solid_fraction: f64,
    /// Seed of the generator.
    pub seed: u64,
    /// Initial velocity of the new particles (m/s).
    pub velocity: Vec3,
    /// Random positions tried per particle before giving up on it.
    pub max_attempts: u32,
}

impl Fill {
    /// A fill at rest with 100 000 attempts per particle.
    pub fn new(
        region: Region,
        radii: RadiusDistribution,
        material: MaterialId,
        solid_fraction: f64,
        seed: u64,
    ) -> Self {
        Fill {
            region,
            radii,
            material,
            solid_fraction,
            seed,
            velocity: Vec3::ZERO,
            max_attempts: 100_000,
        }
    }

    /// Solid fraction for a bulk density `bulk` of particles of density `particle` (kg/m³): φ = ρb/ρp.
    pub fn solid_fraction_for_bulk_density(bulk: f64, particle: f64) -> f64 {
        bulk / particle
    }

    /// Rejects impossible fills, naming the field under `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        self.region.validate(&format!("{prefix}.region"))?;
        self.radii.validate(&format!("{prefix}.radius"))?;
        check(
            || format!("{prefix}.solid_fraction"),
            self.solid_fraction,
            self.solid_fraction > 0.0 && self.solid_fraction < 1.0,
            "in (0, 1)",
        )?;
        check(
            || format!("{prefix}.velocity"),
            self.velocity.norm(),
            self.velocity.is_finite(),
            "finite",
        )?;
        if self.max_attempts == 0 {
            return Err(SimError::InvalidParameter {
                field: format!("{prefix}.max_attempts"),
                value: 0.0,
                expected: ">= 1",
            });
        }
        // Guard against a fill that would need an absurd number of particles.
        let n = self.solid_fraction * self.region.volume() / (4.0 / 3.0 * PI * self.radii.max_radius().powi(3));
        check(
            || format!("{prefix}.solid_fraction"),
            self.solid_fraction,
            n < MAX_PARTICLES as f64,
            "needing fewer than 2e7 particles of the largest radius",
        )
    }
}

/// Outcome of a fill.
#[derive(Debug, Clone, PartialEq)]
pub struct FillReport {
    /// Particles inserted.
    pub inserted: usize,
    /// Drawn particles that found no free position within `max_attempts` (0 when the target was met).
    pub not_placed: usize,
    /// Inserted particle volume over the region volume.
    pub solid_fraction: f64,
    /// The target solid fraction.
    pub target: f64,
}

/// Hashed cell grid of spheres for overlap checks.
struct SphereGrid {
    cell: f64,
    cells: HashMap<(i64, i64, i64), Vec<u32>>,
    spheres: Vec<(Vec3, f64)>,
}

impl SphereGrid {
    fn new(cell: f64) -> Self {
        SphereGrid {
            cell,
            cells: HashMap::new(),
            spheres: Vec::new(),
        }
    }

    fn key(&self, p: Vec3) -> (i64, i64, i64) {
        // Saturating casts: far-away (escaped) particles land in extreme cells, harmlessly.
        let c = |x: f64| (x / self.cell).floor() as i64;
        (c(p.x), c(p.y), c(p.z))
    }

    fn insert(&mut self, p: Vec3, r: f64) {
        let k = self.key(p);
        self.cells.entry(k).or_default().push(self.spheres.len() as u32);
        self.spheres.push((p, r));
    }

    /// True if a sphere (`p`, `r`) or one of its periodic images overlaps a stored one.
    fn overlaps_periodic(&self, p: Vec3, r: f64, per: &Periodic) -> bool {
        if !per.any() {
            return self.overlaps(p, r);
        }
        // Every combination of −L, 0, +L along the periodic axes.
        let mut shifts = vec![Vec3::ZERO];
        for k in 0..3 {
            if let Some((lo, hi)) = per.axis(k) {
                let mut e = Vec3::ZERO;
                e[k] = hi - lo;
                shifts = shifts.iter().flat_map(|&s| [s - e, s, s + e]).collect();
            }
        }
        if shifts.iter().any(|&s| self.overlaps(p + s, r)) {
            return true;
        }
        false
    }

    /// True if a sphere (`p`, `r`) overlaps a stored one; requires r and every stored radius ≤ cell/2.
    fn overlaps(&self, p: Vec3, r: f64) -> bool {
        let (x, y, z) = self.key(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(list) = self.cells.get(&(x + dx, y + dy, z + dz)) else {
                        continue;
                    };
                    for &k in list {
                        let (q, s) = self.spheres[k as usize];
                        let d = r + s;
                        if (q - p).norm2() < d * d {
                            return true;
                        }
                    }
                }
            }
        }
        false
    }
}

/// Most particles one fill may draw.
pub const MAX_PARTICLES: usize = 20_000_000;

/// Generates the particles of `fill` without overlapping each other or the spheres `existing`
/// (centre, radius). Deterministic for a given seed and input. The fill must be valid.
pub fn generate(fill: &Fill, existing: &[(Vec3, f64)]) -> (Vec<ParticleSpec>, FillReport) {
    generate_periodic(fill, existing, &Periodic::NONE)
}

/// [`generate`] in a domain with periodic boundaries: overlaps are checked against the periodic
/// images too, and along a periodic axis the region (which should span the period) is filled up to
/// its ends.
pub fn generate_periodic(fill: &Fill, existing: &[(Vec3, f64)], per: &Periodic) -> (Vec<ParticleSpec>, FillReport) {
    let mut rng = Rng::new(fill.seed);
    let volume = fill.region.volume();
    let target = fill.solid_fraction * volume;
    // Draw radii until the drawn volume is closest to the target.
    let mut radii = Vec::new();
    let mut drawn = 0.0;
    loop {
        let r = fill.radii.draw(&mut rng);
        let v = 4.0 / 3.0 * PI * r.powi(3);
        // Unvalidated input (zero or NaN radius, absurd count) must not loop forever.
        if v.is_nan() || v <= 0.0 || radii.len() >= MAX_PARTICLES {
            break;
        }
        if drawn + v > target && (drawn + v - target) > (target - drawn) {
            break;
        }
        drawn += v;
        radii.push(r);
        if drawn >= target {
            break;
        }
    }
    // Largest first; stable sort keeps the draw order among equal radii (determinism).
    radii.sort_by(|a, b| b.total_cmp(a));
    let rmax = existing
        .iter()
        .map(|e| e.1)
        .chain(radii.first().copied())
        .fold(0.0, f64::max);
    let mut grid = SphereGrid::new((2.0 * rmax).max(1e-12));
    for &(p, r) in existing {
        grid.insert(p, r);
    }
    let mut out = Vec::with_capacity(radii.len());
    let mut placed = 0.0;
    let mut not_placed = 0;
    for r in radii {
        let mut ok = false;
        for _ in 0..fill.max_attempts {
            let Some(p) = fill.region.sample(r, &mut rng, per) else {
                break;
            };
            let p = per.wrap(p);
            if !grid.overlaps_periodic(p, r, per) {
                grid.insert(p, r);
                out.push(ParticleSpec::new(p, r, fill.material).with_velocity(fill.velocity));
                placed += 4.0 / 3.0 * PI * r.powi(3);
                ok = true;
                break;
            }
        }
        if !ok {
            not_placed += 1;
        }
    }
    let report = FillReport {
        inserted: out.len(),
        not_placed,
        solid_fraction: placed / volume,
        target: fill.solid_fraction,
    };
    (out, report)
}

/// Spheres (centre, radius) of the particles already in `sim`.
fn spheres_of(sim: &Simulation) -> Vec<(Vec3, f64)> {
    let p = sim.particles();
    p.positions().iter().copied().zip(p.radii().iter().copied()).collect()
}

/// Fills `fill.region` into `sim`, avoiding its current particles. Returns the report.
pub fn fill(sim: &mut Simulation, fill: &Fill) -> Result<FillReport> {
    fill.validate("generate")?;
    let (specs, report) = generate_periodic(fill, &spheres_of(sim), &sim.options().periodic);
    for s in specs {
        sim.add_particle(s)?;
    }
    Ok(report)
}

/// Most layers a fill is built in (each is a fill and a settle: far more than any bed); the scene
/// and soil-bin files refuse more.
pub const MAX_FILL_LAYERS: usize = 10_000;

/// Fills `fill.region` in `layers` horizontal slabs from the bottom, each to the target solid
/// fraction of its slab (seed + layer index), running `sim` for `settle_time` (s) under its gravity
/// after each layer so it settles before the next is inserted. Each layer avoids every particle in
/// `sim` at that time. Returns one report per layer.
pub fn fill_in_layers(sim: &mut Simulation, fill: &Fill, layers: usize, settle_time: f64) -> Result<Vec<FillReport>> {
    fill.validate("generate")?;
    check(|| "generate.layers".into(), layers as f64, layers >= 1, ">= 1")?;
    check(
        || "generate.settle_time".into(),
        settle_time,
        settle_time >= 0.0,
        ">= 0 s",
    )?;
    let (z0, z1) = fill.region.z_range();
    let h = (z1 - z0) / layers as f64;
    let mut reports = Vec::with_capacity(layers);
    for k in 0..layers {
        let mut f = fill.clone();
        f.region = fill.region.slab(z0 + k as f64 * h, z0 + (k + 1) as f64 * h);
        f.seed = fill.seed.wrapping_add(k as u64);
        let (specs, report) = generate_periodic(&f, &spheres_of(sim), &sim.options().periodic);
        for s in specs {
            sim.add_particle(s)?;
        }
        reports.push(report);
        if settle_time > 0.0 {
            let dt = sim.time_step()?;
            let n = (settle_time / dt).ceil() as u64;
            sim.run(n)?;
        }
    }
    Ok(reports)
}

/// Ids of the particles of `sim` whose centre lies outside the box [`min`, `max`] (or is not finite).
pub fn escaped(sim: &Simulation, min: Vec3, max: Vec3) -> Vec<u32> {
    let p = sim.particles();
    p.positions()
        .iter()
        .zip(p.ids())
        .filter(|(x, _)| !inside(**x, min, max))
        .map(|(_, &id)| id)
        .collect()
}

fn inside(x: Vec3, min: Vec3, max: Vec3) -> bool {
    x.x >= min.x && x.x <= max.x && x.y >= min.y && x.y <= max.y && x.z >= min.z && x.z <= max.z
}

/// Removes the particles of `sim` whose centre lies outside the box [`min`, `max`] and returns their
/// ids (their bonds and contacts go with them).
pub fn remove_escaped(sim: &mut Simulation, min: Vec3, max: Vec3) -> Vec<u32> {
    let gone = escaped(sim, min, max);
    if !gone.is_empty() {
        sim.retain_particles(|_, x| inside(x, min, max));
    }
    gone
}
