//! Periodic boundaries: axes along which the domain repeats, so a slice of a wide bed stands for
//! the whole of it (the soil bin's lateral direction).
//!
//! A particle leaving the period on one side re-enters on the other (its centre is wrapped every
//! step, so it stays in [lo, hi)); pairs across the seam interact through the minimum image. Walls
//! and planes are not repeated: a geometry meant to span the period (a blade slice) should reach
//! one largest radius beyond both ends, so a particle at the seam finds its face, not its edge.

use crate::error::{check, Result};
use crate::vec3::Vec3;

/// Which axes repeat, and over which interval.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Periodic {
    /// Lower ends (m) of the periodic axes (0 on the others).
    lo: Vec3,
    /// Period lengths (m); 0 on axes that do not repeat.
    len: Vec3,
}

impl Periodic {
    /// No periodic axis.
    pub const NONE: Periodic = Periodic {
        lo: Vec3::ZERO,
        len: Vec3::ZERO,
    };

    /// The domain repeats along each axis given as `Some((lo, hi))` (m, hi > lo).
    pub fn new(axes: [Option<(f64, f64)>; 3]) -> Result<Self> {
        let mut p = Periodic::NONE;
        for (k, a) in axes.iter().enumerate() {
            if let Some((lo, hi)) = *a {
                let name = ["x", "y", "z"][k];
                check(|| format!("periodic.{name}.lo"), lo, true, "finite")?;
                check(|| format!("periodic.{name}.hi"), hi, hi > lo, "finite and > lo")?;
                p.lo[k] = lo;
                p.len[k] = hi - lo;
            }
        }
        Ok(p)
    }

    /// Periodic along y only, over [`lo`, `hi`) (m).
    pub fn y(lo: f64, hi: f64) -> Result<Self> {
        Periodic::new([None, Some((lo, hi)), None])
    }

    /// Whether any axis repeats.
    #[inline(always)]
    pub fn any(&self) -> bool {
        self.len != Vec3::ZERO
    }

    /// The interval [lo, hi) of axis `k` (0 = x), if it repeats.
    pub fn axis(&self, k: usize) -> Option<(f64, f64)> {
        (self.len[k] > 0.0).then(|| (self.lo[k], self.lo[k] + self.len[k]))
    }

    /// The shortest image of the separation `d` (m). Both ends lie within one period of the box
    /// (centres are wrapped every step), so one shift per axis is enough.
    #[inline(always)]
    pub fn min_image(&self, mut d: Vec3) -> Vec3 {
        if self.any() {
            for k in 0..3 {
                let l = self.len[k];
                if l > 0.0 {
                    if d[k] > 0.5 * l {
                        d[k] -= l;
                    } else if d[k] < -0.5 * l {
                        d[k] += l;
                    }
                }
            }
        }
        d
    }

    /// `x` brought into [lo, hi) along the periodic axes (non-finite values are left alone, for
    /// the NaN check to report).
    #[inline(always)]
    pub fn wrap(&self, mut x: Vec3) -> Vec3 {
        if self.any() {
            for k in 0..3 {
                let l = self.len[k];
                if l > 0.0 && x[k].is_finite() {
                    let lo = self.lo[k];
                    if x[k] < lo || x[k] >= lo + l {
                        x[k] = lo + (x[k] - lo).rem_euclid(l);
                        // rem_euclid can round up to l itself.
                        if x[k] >= lo + l {
                            x[k] = lo;
                        }
                    }
                }
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_the_period_and_takes_the_shortest_image() {
        let p = Periodic::y(-0.05, 0.05).unwrap();
        assert!(p.any());
        assert_eq!(p.axis(1), Some((-0.05, 0.05)));
        assert_eq!(p.axis(0), None);
        let x = p.wrap(Vec3::new(3.0, 0.06, -1.0));
        assert_eq!(x.x, 3.0);
        assert_eq!(x.z, -1.0);
        assert!((x.y - -0.04).abs() < 1e-15);
        assert!((p.wrap(Vec3::new(0.0, -0.051, 0.0)).y - 0.049).abs() < 1e-15);
        // Exactly hi wraps to lo; far outside wraps by whole periods.
        assert_eq!(p.wrap(Vec3::new(0.0, 0.05, 0.0)).y, -0.05);
        assert!((p.wrap(Vec3::new(0.0, 0.37, 0.0)).y - -0.03).abs() < 1e-12);
        let d = p.min_image(Vec3::new(0.2, 0.09, 0.0));
        assert_eq!(d.x, 0.2);
        assert!((d.y - -0.01).abs() < 1e-15);
        assert!((p.min_image(Vec3::new(0.0, -0.09, 0.0)).y - 0.01).abs() < 1e-15);
        assert_eq!(
            Periodic::NONE.min_image(Vec3::new(1.0, 2.0, 3.0)),
            Vec3::new(1.0, 2.0, 3.0)
        );
        assert!(Periodic::new([Some((1.0, 1.0)), None, None]).is_err());
        assert!(Periodic::new([None, None, Some((0.0, f64::NAN))]).is_err());
    }
}
