//! Planar geometry in metric world coordinates.
//!
//! Every scene lives in a right-handed 2D world frame seen from above: `x`, `y` in metres,
//! headings in radians counter-clockwise from `+x`. Vehicle-local coordinates are
//! `(forward, left)`, also right-handed.

use nalgebra::{Matrix2, Point2, Vector2};
use serde::{Deserialize, Serialize};

/// A position and heading in the world frame (an ego pose, a grid's viewpoint, an agent's pose).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Pose2 {
    /// Position `[x, y]` in metres, world frame.
    #[schemars(with = "[f64; 2]")]
    pub position: Point2<f64>,
    /// Heading in radians, counter-clockwise from world `+x`.
    pub heading: f64,
}

impl Pose2 {
    /// A pose from coordinates and heading.
    pub fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { position: Point2::new(x, y), heading }
    }

    /// Unit vector along the heading (the pose's forward axis) in world coordinates.
    pub fn forward(&self) -> Vector2<f64> {
        Vector2::new(self.heading.cos(), self.heading.sin())
    }

    /// Unit vector to the pose's left in world coordinates.
    pub fn left(&self) -> Vector2<f64> {
        Vector2::new(-self.heading.sin(), self.heading.cos())
    }

    /// World point -> local `(forward, left)` coordinates of this pose.
    pub fn to_local(&self, world: Point2<f64>) -> Point2<f64> {
        let d = world - self.position;
        Point2::new(d.dot(&self.forward()), d.dot(&self.left()))
    }

    /// Local `(forward, left)` coordinates -> world point.
    pub fn to_world(&self, local: Point2<f64>) -> Point2<f64> {
        self.position + self.forward() * local.x + self.left() * local.y
    }

    /// A world heading expressed relative to this pose, wrapped to `(-pi, pi]`.
    pub fn heading_to_local(&self, world_heading: f64) -> f64 {
        wrap_angle(world_heading - self.heading)
    }

    /// The affine map world -> local `(forward, left)`.
    pub fn world_to_local(&self) -> Affine2 {
        let (s, c) = self.heading.sin_cos();
        let linear = Matrix2::new(c, s, -s, c);
        Affine2 { linear, translation: -(linear * self.position.coords) }
    }

    /// The affine map local `(forward, left)` -> world.
    pub fn local_to_world(&self) -> Affine2 {
        let (s, c) = self.heading.sin_cos();
        Affine2 { linear: Matrix2::new(c, -s, s, c), translation: self.position.coords }
    }
}

/// Wraps an angle to `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// A general 2D affine map `p -> linear * p + translation` (similarities with or without
/// reflection, georeferences of rasters).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Affine2 {
    /// The linear part, `[m00, m10, m01, m11]` (column-major, as nalgebra stores it).
    #[schemars(with = "[f64; 4]")]
    pub linear: Matrix2<f64>,
    /// The translation part `[x, y]`.
    #[schemars(with = "[f64; 2]")]
    pub translation: Vector2<f64>,
}

impl Affine2 {
    /// The identity map.
    pub fn identity() -> Self {
        Self { linear: Matrix2::identity(), translation: Vector2::zeros() }
    }

    /// A similarity: optional reflection of the `y` axis first, then rotation by `angle`,
    /// scaling by `scale`, and translation.
    pub fn similarity(scale: f64, angle: f64, reflect_y: bool, translation: Vector2<f64>) -> Self {
        let (s, c) = angle.sin_cos();
        let rot = Matrix2::new(c, -s, s, c);
        let flip = if reflect_y { Matrix2::new(1.0, 0.0, 0.0, -1.0) } else { Matrix2::identity() };
        Self { linear: rot * flip * scale, translation }
    }

    /// Applies the map to a point.
    pub fn apply(&self, p: Point2<f64>) -> Point2<f64> {
        Point2::from(self.linear * p.coords + self.translation)
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Affine2) -> Affine2 {
        Affine2 { linear: self.linear * other.linear, translation: self.linear * other.translation + self.translation }
    }

    /// The inverse map, or `None` when the linear part is singular.
    pub fn inverse(&self) -> Option<Affine2> {
        let inv = self.linear.try_inverse()?;
        Some(Affine2 { linear: inv, translation: -(inv * self.translation) })
    }

    /// The mean scale factor (square root of the absolute determinant).
    pub fn scale(&self) -> f64 {
        self.linear.determinant().abs().sqrt()
    }

    /// Whether the map reverses orientation.
    pub fn is_reflection(&self) -> bool {
        self.linear.determinant() < 0.0
    }
}

/// The reflection across the world `x` axis: `(x, y) -> (x, -y)`.
pub fn reflect_x_axis() -> Affine2 {
    Affine2 { linear: Matrix2::new(1.0, 0.0, 0.0, -1.0), translation: Vector2::zeros() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Point2<f64>, b: Point2<f64>) -> bool {
        (a - b).norm() < 1e-9
    }

    #[test]
    fn local_coordinates_are_forward_and_left() {
        let pose = Pose2::new(10.0, 5.0, std::f64::consts::FRAC_PI_2); // facing +y
        // 3 m ahead of a pose facing +y is +y; its left is -x.
        assert!(close(pose.to_local(Point2::new(10.0, 8.0)), Point2::new(3.0, 0.0)));
        assert!(close(pose.to_local(Point2::new(8.0, 5.0)), Point2::new(0.0, 2.0)));
        let p = Point2::new(-4.0, 17.5);
        assert!(close(pose.to_world(pose.to_local(p)), p));
        assert!(close(pose.world_to_local().apply(p), pose.to_local(p)));
        assert!(close(pose.local_to_world().apply(pose.to_local(p)), p));
    }

    #[test]
    fn affine_compose_and_inverse_round_trip() {
        let a = Affine2::similarity(1.03, 0.4, true, Vector2::new(3.0, -2.0));
        let b = Affine2::similarity(0.5, -1.1, false, Vector2::new(-7.0, 1.0));
        let p = Point2::new(2.5, -9.0);
        assert!(close(a.compose(&b).apply(p), a.apply(b.apply(p))));
        assert!(close(a.inverse().unwrap().apply(a.apply(p)), p));
        assert!(a.is_reflection() && !b.is_reflection());
        assert!((a.scale() - 1.03).abs() < 1e-12);
    }

    #[test]
    fn wrap_angle_stays_in_half_open_range() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5 - 4.0 * PI) - 0.5).abs() < 1e-12);
    }
}
