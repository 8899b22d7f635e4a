//! Geometry: infinite planes with prescribed motion (boxes, cylinders and STL meshes are not yet
//! implemented).

use crate::error::{check, Result};
use crate::material::MaterialId;
use crate::vec3::Vec3;

/// An infinite one-sided plane. Particles interact with it from the side its normal points to.
///
/// Motion is prescribed: the reference `point` translates at `velocity` and the plane rotates at
/// `angular_velocity` about `point`. Force and torque (about `point`) exerted by the particles are
/// accumulated every force evaluation; rolling-friction torque is not included (EDEM's default).
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    point: Vec3,
    normal: Vec3,
    /// Material id of the plane.
    pub material: MaterialId,
    /// Translational velocity of `point` (m/s).
    pub velocity: Vec3,
    /// Angular velocity about `point` (rad/s).
    pub angular_velocity: Vec3,
    pub(crate) force: Vec3,
    pub(crate) torque: Vec3,
}

impl Plane {
    /// A plane through `point` with normal `normal` (normalised here; must be non-zero).
    pub fn new(point: Vec3, normal: Vec3, material: MaterialId) -> Result<Self> {
        let len = normal.norm();
        check(
            || "plane.normal length".to_string(),
            len,
            len > 0.0 && point.is_finite(),
            "> 0 with a finite point",
        )?;
        Ok(Plane {
            point,
            normal: normal / len,
            material,
            velocity: Vec3::ZERO,
            angular_velocity: Vec3::ZERO,
            force: Vec3::ZERO,
            torque: Vec3::ZERO,
        })
    }

    /// The same plane with a prescribed translational velocity (m/s).
    pub fn with_velocity(mut self, v: Vec3) -> Self {
        self.velocity = v;
        self
    }

    /// The same plane with a prescribed angular velocity about its point (rad/s).
    pub fn with_angular_velocity(mut self, w: Vec3) -> Self {
        self.angular_velocity = w;
        self
    }

    /// Current reference point (m).
    pub fn point(&self) -> Vec3 {
        self.point
    }

    /// Current unit normal.
    pub fn normal(&self) -> Vec3 {
        self.normal
    }

    /// Force exerted on the plane by the particles in the last force evaluation (N).
    pub fn force(&self) -> Vec3 {
        self.force
    }

    /// Torque about `point` exerted by the particles in the last force evaluation (N·m).
    pub fn torque(&self) -> Vec3 {
        self.torque
    }

    /// Velocity of the plane's material at `x` (m/s).
    #[inline]
    pub fn surface_velocity(&self, x: Vec3) -> Vec3 {
        self.velocity + self.angular_velocity.cross(x - self.point)
    }

    /// Signed distance of `x` from the plane (m), positive on the normal's side.
    #[inline]
    pub fn distance(&self, x: Vec3) -> f64 {
        (x - self.point).dot(self.normal)
    }

    pub(crate) fn advance(&mut self, dt: f64) {
        self.point += self.velocity * dt;
        if self.angular_velocity != Vec3::ZERO {
            self.normal = self.normal.rotated(self.angular_velocity * dt);
            // Renormalise so round-off cannot accumulate over millions of steps.
            if let Some(n) = self.normal.normalized() {
                self.normal = n;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prescribed_rotation_and_translation() {
        let w = 2.0; // rad/s about y
        let mut p = Plane::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), 0)
            .unwrap()
            .with_velocity(Vec3::new(0.1, 0.0, 0.0))
            .with_angular_velocity(Vec3::new(0.0, w, 0.0));
        let dt = 1e-4;
        for _ in 0..5000 {
            p.advance(dt);
        }
        // After 0.5 s: normal turned by ωt = 1 rad about y, point moved 0.05 m.
        let t: f64 = 0.5;
        let want = Vec3::new((w * t).sin(), 0.0, (w * t).cos());
        assert!((p.normal() - want).norm() < 1e-9);
        assert!((p.point().x - 0.05).abs() < 1e-12);
        // Surface velocity: v + ω × (x − point).
        let v = p.surface_velocity(p.point() + Vec3::new(0.0, 0.0, 1.0));
        assert!((v - Vec3::new(0.1 + w, 0.0, 0.0)).norm() < 1e-12);
    }
}
