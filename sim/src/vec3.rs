//! A minimal 3-vector of `f64` used throughout the engine (SI units).

use core::ops::{Add, AddAssign, Div, Index, IndexMut, Mul, MulAssign, Neg, Sub, SubAssign};

/// A 3-component vector of `f64` (position in m, velocity in m/s, force in N, ...).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vec3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

impl Vec3 {
    /// The zero vector.
    pub const ZERO: Vec3 = Vec3 { x: 0.0, y: 0.0, z: 0.0 };

    /// Builds a vector from its components.
    #[inline]
    pub const fn new(x: f64, y: f64, z: f64) -> Self {
        Vec3 { x, y, z }
    }

    /// Dot product.
    #[inline]
    pub fn dot(self, o: Vec3) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    /// Cross product `self × o`.
    #[inline]
    pub fn cross(self, o: Vec3) -> Vec3 {
        Vec3::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }

    /// Squared Euclidean norm.
    #[inline]
    pub fn norm2(self) -> f64 {
        self.dot(self)
    }

    /// Euclidean norm.
    #[inline]
    pub fn norm(self) -> f64 {
        self.norm2().sqrt()
    }

    /// Unit vector in the same direction, or `None` for a zero (or non-finite) vector.
    #[inline]
    pub fn normalized(self) -> Option<Vec3> {
        let n = self.norm();
        if n > 0.0 && n.is_finite() {
            Some(self / n)
        } else {
            None
        }
    }

    /// Unit vector in the same direction by one division and three multiplications (rounding
    /// may differ from [`Vec3::normalized`] in the last bit), or `None` as there.
    #[inline]
    pub fn normalized_fast(self) -> Option<Vec3> {
        let n = self.norm();
        (n > 0.0 && n.is_finite()).then(|| self * (1.0 / n))
    }

    /// True when every component is finite.
    #[inline]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }

    /// Rotates `self` by the rotation vector `theta` (axis × angle, rad), Rodrigues' formula.
    pub fn rotated(self, theta: Vec3) -> Vec3 {
        Rotation::new(theta).apply(self)
    }
}

/// Unit axis and angle of the rotation vector `theta`, `None` for no rotation.
fn axis_angle(theta: Vec3) -> Option<(Vec3, f64)> {
    let angle = theta.norm();
    (angle != 0.0).then(|| (theta * (1.0 / angle), angle))
}

/// A rotation by a rotation vector (axis × angle, rad), prepared once to turn several vectors:
/// the square root, division and sine of the angle are paid once, not per vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotation {
    /// Unit axis (zero for the identity).
    axis: Vec3,
    sin: f64,
    one_minus_cos: f64,
}

impl Rotation {
    /// No rotation.
    const IDENTITY: Rotation = Rotation {
        axis: Vec3::ZERO,
        sin: 0.0,
        one_minus_cos: 0.0,
    };

    /// The rotation by `theta` (axis × angle, rad).
    pub fn new(theta: Vec3) -> Rotation {
        match axis_angle(theta) {
            Some((axis, angle)) => Rotation::about(axis, angle),
            None => Rotation::IDENTITY,
        }
    }

    /// The rotation by `theta` and the one by half of it (the axis found once).
    pub fn with_half(theta: Vec3) -> (Rotation, Rotation) {
        match axis_angle(theta) {
            Some((axis, angle)) => (Rotation::about(axis, angle), Rotation::about(axis, 0.5 * angle)),
            None => (Rotation::IDENTITY, Rotation::IDENTITY),
        }
    }

    /// The rotation by `angle` (rad, > 0) about the unit `axis`.
    fn about(axis: Vec3, angle: f64) -> Rotation {
        // Bond frames turn by ~1e-4 rad a step: there the series are exact to rounding (the
        // next terms are below 1e-20 relative) and cost a few multiplications instead of sincos.
        let (sin, one_minus_cos) = if angle < 1e-3 {
            let a2 = angle * angle;
            (
                angle * (1.0 - a2 * (1.0 / 6.0) * (1.0 - a2 * (1.0 / 20.0))),
                0.5 * a2 * (1.0 - a2 * (1.0 / 12.0) * (1.0 - a2 * (1.0 / 30.0))),
            )
        } else {
            let (s, c) = angle.sin_cos();
            (s, 1.0 - c)
        };
        Rotation {
            axis,
            sin,
            one_minus_cos,
        }
    }

    /// `v` rotated (Rodrigues' formula).
    #[inline]
    pub fn apply(&self, v: Vec3) -> Vec3 {
        if self.axis == Vec3::ZERO {
            return v;
        }
        let k = self.axis;
        v * (1.0 - self.one_minus_cos) + k.cross(v) * self.sin + k * (k.dot(v) * self.one_minus_cos)
    }
}

impl Add for Vec3 {
    type Output = Vec3;
    #[inline]
    fn add(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}

impl Sub for Vec3 {
    type Output = Vec3;
    #[inline]
    fn sub(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}

impl Neg for Vec3 {
    type Output = Vec3;
    #[inline]
    fn neg(self) -> Vec3 {
        Vec3::new(-self.x, -self.y, -self.z)
    }
}

impl Mul<f64> for Vec3 {
    type Output = Vec3;
    #[inline]
    fn mul(self, s: f64) -> Vec3 {
        Vec3::new(self.x * s, self.y * s, self.z * s)
    }
}

impl Mul<Vec3> for f64 {
    type Output = Vec3;
    #[inline]
    fn mul(self, v: Vec3) -> Vec3 {
        v * self
    }
}

impl Div<f64> for Vec3 {
    type Output = Vec3;
    #[inline]
    fn div(self, s: f64) -> Vec3 {
        Vec3::new(self.x / s, self.y / s, self.z / s)
    }
}

impl AddAssign for Vec3 {
    #[inline]
    fn add_assign(&mut self, o: Vec3) {
        self.x += o.x;
        self.y += o.y;
        self.z += o.z;
    }
}

impl SubAssign for Vec3 {
    #[inline]
    fn sub_assign(&mut self, o: Vec3) {
        self.x -= o.x;
        self.y -= o.y;
        self.z -= o.z;
    }
}

impl MulAssign<f64> for Vec3 {
    #[inline]
    fn mul_assign(&mut self, s: f64) {
        self.x *= s;
        self.y *= s;
        self.z *= s;
    }
}

impl Index<usize> for Vec3 {
    type Output = f64;
    /// Component by index (0 = x, 1 = y, anything else = z).
    #[inline]
    fn index(&self, i: usize) -> &f64 {
        match i {
            0 => &self.x,
            1 => &self.y,
            _ => &self.z,
        }
    }
}

impl IndexMut<usize> for Vec3 {
    /// Component by index (0 = x, 1 = y, anything else = z).
    #[inline]
    fn index_mut(&mut self, i: usize) -> &mut f64 {
        match i {
            0 => &mut self.x,
            1 => &mut self.y,
            _ => &mut self.z,
        }
    }
}

impl From<[f64; 3]> for Vec3 {
    fn from(a: [f64; 3]) -> Self {
        Vec3::new(a[0], a[1], a[2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cross_and_rotation() {
        let x = Vec3::new(1.0, 0.0, 0.0);
        let y = Vec3::new(0.0, 1.0, 0.0);
        assert_eq!(x.cross(y), Vec3::new(0.0, 0.0, 1.0));
        let r = x.rotated(Vec3::new(0.0, 0.0, core::f64::consts::FRAC_PI_2));
        assert!((r - y).norm() < 1e-15);
    }

    #[test]
    fn a_prepared_rotation_keeps_lengths_and_its_axis_and_undoes_itself() {
        let v = Vec3::new(0.3, -1.2, 0.7);
        // Below and above the series' threshold, and the identity.
        for angle in [0.0, 2e-4, 0.9, 2.5] {
            let theta = Vec3::new(1.0, 2.0, -2.0) * (angle / 3.0);
            let turn = Rotation::new(theta);
            let w = turn.apply(v);
            assert!((w.norm() - v.norm()).abs() < 1e-14, "angle {angle}");
            if angle > 0.0 {
                assert!((w.dot(theta) - v.dot(theta)).abs() < 1e-14, "angle {angle}");
            }
            let back = Rotation::new(-theta).apply(w);
            assert!((back - v).norm() < 1e-14, "angle {angle}");
        }
        assert_eq!(Rotation::new(Vec3::ZERO).apply(v), v);
    }

    #[test]
    fn the_half_rotation_applied_twice_is_the_full_one() {
        let v = Vec3::new(0.3, -1.2, 0.7);
        for angle in [0.0, 2e-4, 0.9, 2.5] {
            let theta = Vec3::new(1.0, 2.0, -2.0) * (angle / 3.0);
            let (full, half) = Rotation::with_half(theta);
            assert_eq!(full, Rotation::new(theta), "angle {angle}");
            assert!(
                (half.apply(half.apply(v)) - full.apply(v)).norm() < 1e-14,
                "angle {angle}"
            );
            assert!(
                (half.apply(v) - Rotation::new(theta * 0.5).apply(v)).norm() < 1e-15,
                "angle {angle}"
            );
        }
    }

    #[test]
    fn the_fast_unit_vector_is_a_unit_vector_along_the_same_line() {
        for v in [
            Vec3::new(3.0, -4.0, 12.0),
            Vec3::new(1e-9, 2e-9, -3e-9),
            Vec3::new(-7.0, 0.0, 0.0),
        ] {
            let (u, w) = (v.normalized_fast().unwrap(), v.normalized().unwrap());
            assert!((u.norm() - 1.0).abs() < 1e-15 && (u - w).norm() < 1e-15, "{v:?}");
        }
        assert_eq!(Vec3::ZERO.normalized_fast(), None);
        assert_eq!(Vec3::new(f64::NAN, 0.0, 1.0).normalized_fast(), None);
    }
}
