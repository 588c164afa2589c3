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
#[inline]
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
#[inline]
pub fn closest_approach(p1: Vec2, v1: Vec2, p2: Vec2, v2: Vec2, dt: f64) -> f64 {
    let rel_start = p2 - p1;
    let rel_end = rel_start + (v2 - v1) * dt;
    dist_sq_point_segment(rel_start, rel_end, Vec2::zeros()).sqrt()
}

/// Smallest distance between segments `a0`-`a1` and `b0`-`b1` (0 when they cross).
pub fn dist_segment_segment(a0: Vec2, a1: Vec2, b0: Vec2, b1: Vec2) -> f64 {
    let crosses = {
        let d1 = det(a1 - a0, b0 - a0);
        let d2 = det(a1 - a0, b1 - a0);
        let d3 = det(b1 - b0, a0 - b0);
        let d4 = det(b1 - b0, a1 - b0);
        d1 * d2 < 0.0 && d3 * d4 < 0.0
    };
    if crosses {
        return 0.0;
    }
    [
        dist_sq_point_segment(b0, b1, a0),
        dist_sq_point_segment(b0, b1, a1),
        dist_sq_point_segment(a0, a1, b0),
        dist_sq_point_segment(a0, a1, b1),
    ]
    .into_iter()
    .fold(f64::INFINITY, f64::min)
    .sqrt()
}

/// True when `p` lies inside the polygon (even-odd rule; vertex order does not matter).
pub fn point_in_polygon(p: Vec2, polygon: &[Vec2]) -> bool {
    let mut inside = false;
    let n = polygon.len();
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
    }
    inside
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
    fn crossing_segments_have_zero_distance_and_parallel_ones_their_gap() {
        let d = dist_segment_segment(
            Vec2::new(-1.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(0.0, -1.0),
            Vec2::new(0.0, 1.0),
        );
        assert_eq!(d, 0.0);
        let d = dist_segment_segment(
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(0.0, 0.5),
            Vec2::new(1.0, 0.5),
        );
        assert!((d - 0.5).abs() < 1e-12);
    }

    #[test]
    fn point_in_square() {
        let sq = [Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0)];
        assert!(point_in_polygon(Vec2::new(0.5, 0.5), &sq));
        assert!(!point_in_polygon(Vec2::new(1.5, 0.5), &sq));
    }

    #[test]
    fn clamp_norm_keeps_direction_and_caps_length() {
        let v = clamp_norm(Vec2::new(3.0, 4.0), 1.0);
        assert!((v.norm() - 1.0).abs() < 1e-12);
        assert!((v.x - 0.6).abs() < 1e-12);
        assert_eq!(clamp_norm(Vec2::new(0.1, 0.0), 1.0), Vec2::new(0.1, 0.0));
    }
}
