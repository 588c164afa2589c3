//! The linear programs behind ORCA: find the velocity closest to the preferred one inside the
//! intersection of half-planes and the max-speed disc (LP2, built on the 1-D LP1), and, when that
//! intersection is empty, the velocity that least violates the agent half-planes (LP3).
//!
//! This file knows nothing of agents or obstacles; it only sees lines. It follows the incremental
//! algorithm of van den Berg et al. (2011) in the deterministic order RVO2 2.0 uses (no random
//! shuffling), so results depend on line order exactly as RVO2's do.

use crate::geometry::{Vec2, det};

/// Tolerance for "parallel" and "already covered" tests, the value RVO2 uses.
pub const EPSILON: f64 = 1e-5;

/// A directed line in velocity space. The permitted half-plane lies to the left of `direction`
/// (`direction` is a unit vector); velocities to its right violate the constraint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line {
    /// Any point on the line.
    pub point: Vec2,
    /// Unit direction; the feasible side is on its left.
    pub direction: Vec2,
}

impl Line {
    /// How far `v` lies on the forbidden (right) side; negative when `v` is permitted.
    #[inline]
    pub fn violation(&self, v: Vec2) -> f64 {
        det(self.direction, self.point - v)
    }
}

/// `v / |v|`, or `fallback` when `v` has no usable length (RVO2 would produce NaN there).
#[inline]
pub(crate) fn unit_or(v: Vec2, fallback: Vec2) -> Vec2 {
    let n = v.norm();
    if n > 0.0 && n.is_finite() { v / n } else { fallback }
}

/// Optimises along line `line_no`, subject to lines `0..line_no` and the disc of `radius`.
///
/// With `direction_opt`, `opt` is a unit direction to go as far as possible along; otherwise `opt`
/// is a point to get as close as possible to. Returns `None` when the line's feasible interval is
/// empty.
fn lp1(lines: &[Line], line_no: usize, radius: f64, opt: Vec2, direction_opt: bool) -> Option<Vec2> {
    let line = lines[line_no];
    let dot = line.point.dot(&line.direction);
    let discriminant = dot * dot + radius * radius - line.point.norm_squared();
    if discriminant < 0.0 {
        // The max-speed disc lies wholly on the forbidden side of this line.
        return None;
    }
    let sqrt_disc = discriminant.sqrt();
    let mut t_left = -dot - sqrt_disc;
    let mut t_right = -dot + sqrt_disc;

    for earlier in &lines[..line_no] {
        let denominator = det(line.direction, earlier.direction);
        let numerator = det(earlier.direction, line.point - earlier.point);
        if denominator.abs() <= EPSILON {
            // Parallel lines: either the earlier one forbids this whole line, or it does not bind.
            if numerator < 0.0 {
                return None;
            }
            continue;
        }
        let t = numerator / denominator;
        if denominator >= 0.0 {
            t_right = t_right.min(t);
        } else {
            t_left = t_left.max(t);
        }
        if t_left > t_right {
            return None;
        }
    }

    let t = if direction_opt {
        if opt.dot(&line.direction) > 0.0 { t_right } else { t_left }
    } else {
        line.direction.dot(&(opt - line.point)).clamp(t_left, t_right)
    };
    Some(line.point + line.direction * t)
}

/// Finds the velocity nearest `opt` (or furthest along the unit direction `opt` when
/// `direction_opt`) that satisfies every line and lies within `radius`.
///
/// Returns `lines.len()` on success. Otherwise returns the index of the first line that could not
/// be satisfied, with `result` left at the optimum of the lines before it.
pub fn lp2(lines: &[Line], radius: f64, opt: Vec2, direction_opt: bool, result: &mut Vec2) -> usize {
    *result = if direction_opt {
        opt * radius
    } else if opt.norm_squared() > radius * radius {
        unit_or(opt, Vec2::zeros()) * radius
    } else {
        opt
    };

    for i in 0..lines.len() {
        if lines[i].violation(*result) > 0.0 {
            match lp1(lines, i, radius, opt, direction_opt) {
                Some(v) => *result = v,
                None => return i,
            }
        }
    }
    lines.len()
}

/// The fallback when LP2 fails at `begin_line`: minimises the largest violation of the agent lines
/// (`num_obst_lines..`) while keeping the obstacle lines (`..num_obst_lines`) hard, as RVO2 does.
///
/// `result` comes in as LP2's partial answer and leaves as the 3-D LP's answer. `proj` is scratch
/// space for the projected lines; it is cleared and refilled, never shrunk.
pub fn lp3(
    lines: &[Line],
    num_obst_lines: usize,
    begin_line: usize,
    radius: f64,
    result: &mut Vec2,
    proj: &mut Vec<Line>,
) {
    let mut distance = 0.0;
    for i in begin_line..lines.len() {
        let line_i = lines[i];
        if line_i.violation(*result) <= distance {
            continue;
        }
        // The optimum of the 3-D program lies where line i's violation equals some other line's:
        // project every earlier agent line onto line i as the bisector of the two.
        proj.clear();
        proj.extend_from_slice(&lines[..num_obst_lines]);
        for line_j in &lines[num_obst_lines..i] {
            let determinant = det(line_i.direction, line_j.direction);
            let point = if determinant.abs() <= EPSILON {
                if line_i.direction.dot(&line_j.direction) > 0.0 {
                    // Same direction: line j never binds more than line i.
                    continue;
                }
                (line_i.point + line_j.point) * 0.5
            } else {
                line_i.point
                    + line_i.direction * (det(line_j.direction, line_i.point - line_j.point) / determinant)
            };
            let direction = unit_or(line_j.direction - line_i.direction, line_j.direction);
            proj.push(Line { point, direction });
        }

        let before = *result;
        let away = Vec2::new(-line_i.direction.y, line_i.direction.x);
        if lp2(proj, radius, away, true, result) < proj.len() {
            // In exact arithmetic this cannot fail (the current result is feasible for the
            // projected program); a failure is rounding, so keep the previous answer.
            *result = before;
        }
        distance = line_i.violation(*result);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(px: f64, py: f64, dx: f64, dy: f64) -> Line {
        Line { point: Vec2::new(px, py), direction: Vec2::new(dx, dy).normalize() }
    }

    #[test]
    fn with_no_lines_lp2_returns_the_preferred_velocity_capped_at_the_radius() {
        let mut v = Vec2::zeros();
        assert_eq!(lp2(&[], 1.0, Vec2::new(0.3, 0.4), false, &mut v), 0);
        assert_eq!(v, Vec2::new(0.3, 0.4));
        assert_eq!(lp2(&[], 1.0, Vec2::new(3.0, 4.0), false, &mut v), 0);
        assert!((v - Vec2::new(0.6, 0.8)).norm() < 1e-12);
    }

    #[test]
    fn a_violated_line_projects_the_preferred_velocity_onto_it() {
        // Feasible side is x <= 0.5 (left of the upward direction through x = 0.5).
        let lines = [line(0.5, 0.0, 0.0, 1.0)];
        let mut v = Vec2::zeros();
        assert_eq!(lp2(&lines, 2.0, Vec2::new(1.0, 0.2), false, &mut v), 1);
        assert!((v - Vec2::new(0.5, 0.2)).norm() < 1e-12, "{v}");
    }

    #[test]
    fn a_line_outside_the_speed_disc_makes_lp2_fail_at_that_line() {
        // Feasible side is x <= -2, unreachable with speed 1.
        let lines = [line(0.0, 0.0, 0.0, 1.0), line(-2.0, 0.0, 0.0, 1.0)];
        let mut v = Vec2::zeros();
        assert_eq!(lp2(&lines, 1.0, Vec2::new(1.0, 0.0), false, &mut v), 1);
        // The answer stays at the optimum of the lines before the failure.
        assert!((v - Vec2::zeros()).norm() < 1e-12, "{v}");
    }

    #[test]
    fn two_opposed_disjoint_half_planes_meet_halfway_in_lp3() {
        // x <= -0.2 and x >= 0.2 cannot both hold; the least-violating answer is x = 0.
        let lines = [line(-0.2, 0.0, 0.0, 1.0), line(0.2, 0.0, 0.0, -1.0)];
        let mut v = Vec2::zeros();
        let fail = lp2(&lines, 1.0, Vec2::new(0.5, 0.0), false, &mut v);
        assert_eq!(fail, 1);
        let mut proj = Vec::new();
        lp3(&lines, 0, fail, 1.0, &mut v, &mut proj);
        assert!(v.x.abs() < 1e-9, "{v}");
        assert!(v.norm() <= 1.0 + 1e-12);
        let worst = lines.iter().map(|l| l.violation(v)).fold(f64::MIN, f64::max);
        assert!((worst - 0.2).abs() < 1e-9, "{worst}");
    }

    #[test]
    fn lp3_keeps_obstacle_lines_hard_and_spreads_the_violation_over_agent_lines() {
        // Obstacle line: y >= 0 (feasible left of +x). Agent lines: y <= -0.1 and x <= -2.
        let lines = [line(0.0, 0.0, 1.0, 0.0), line(0.0, -0.1, -1.0, 0.0), line(-2.0, 0.0, 0.0, 1.0)];
        let mut v = Vec2::zeros();
        let fail = lp2(&lines, 1.0, Vec2::new(0.5, 0.5), false, &mut v);
        assert!(fail < lines.len());
        let mut proj = Vec::new();
        lp3(&lines, 1, fail, 1.0, &mut v, &mut proj);
        assert!(lines[0].violation(v) <= 1e-9, "obstacle line broken: {v}");
        assert!(v.norm() <= 1.0 + 1e-9);
    }
}
