//! Plane geometry shared by the simulator, the ORCA solver and the policies.
//!
//! World frame per REP-103: metres, x/y in the ground plane. Everything here is pure arithmetic on
//! `f64`; nothing allocates or keeps state.

pub use nalgebra::Vector2;

/// A point or a velocity in the world frame (metres or metres per second).
pub type Vec2 = Vector2<f64>;

/// The 2-D cross product (z component of `a x b`).
#[inline]
pub fn det(a: Vec2, b: Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Length of `v`, or `v` scaled down to `max_len` when it is longer.
#[inline]
pub fn clamp_norm(v: Vec2, max_len: f64) -> Vec2 {
    let n = v.norm();
    if n > max_len && n > 0.0 { v * (max_len / n) } else { v }
}

/// Squared distance from point `p` to the segment `a`-`b`.
pub fn dist_sq_point_segment(a: Vec2, b: Vec2, p: Vec2) -> f64 {
    let ab = b - a;
    let len_sq = ab.norm_squared();
    if len_sq <= f64::EPSILON {
        return (p - a).norm_squared();
    }
    let r = ((p - a).dot(&ab) / len_sq).clamp(0.0, 1.0);
    (p - (a + ab * r)).norm_squared()
}

/// Closest centre distance between two points moving at constant velocity over `[0, dt]`.
///
/// This is the swept check CrowdNav uses for collisions: the relative motion is a segment, and the
/// closest approach is the distance from the origin to that segment.
pub fn closest_approach(p1: Vec2, v1: Vec2, p2: Vec2, v2: Vec2, dt: f64) -> f64 {
    let rel_start = p2 - p1;
    let rel_end = rel_start + (v2 - v1) * dt;
    dist_sq_point_segment(rel_start, rel_end, Vec2::zeros()).sqrt()
}

/// Angle of `v` in radians, in `(-pi, pi]`.
#[inline]
pub fn heading(v: Vec2) -> f64 {
    v.y.atan2(v.x)
}

/// Smallest absolute difference between two angles, in `[0, pi]`.
pub fn angle_between(a: Vec2, b: Vec2) -> f64 {
    let na = a.norm();
    let nb = b.norm();
    if na <= f64::EPSILON || nb <= f64::EPSILON {
        return 0.0;
    }
    (a.dot(&b) / (na * nb)).clamp(-1.0, 1.0).acos()
}

/// True when every component is finite.
#[inline]
pub fn is_finite(v: Vec2) -> bool {
    v.x.is_finite() && v.y.is_finite()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_agents_passing_through_each_other_have_zero_closest_approach() {
        let d = closest_approach(
            Vec2::new(-0.5, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(0.5, 0.0),
            Vec2::new(-2.0, 0.0),
            0.25,
        );
        assert!(d < 1e-12, "{d}");
    }

    #[test]
    fn closest_approach_is_the_start_distance_when_moving_apart() {
        let d = closest_approach(
            Vec2::zeros(),
            Vec2::new(-1.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 0.0),
            0.25,
        );
        assert!((d - 1.0).abs() < 1e-12);
    }

    #[test]
    fn clamp_norm_keeps_direction_and_caps_length() {
        let v = clamp_norm(Vec2::new(3.0, 4.0), 1.0);
        assert!((v.norm() - 1.0).abs() < 1e-12);
        assert!((v.x - 0.6).abs() < 1e-12);
        assert_eq!(clamp_norm(Vec2::new(0.1, 0.0), 1.0), Vec2::new(0.1, 0.0));
    }
}
