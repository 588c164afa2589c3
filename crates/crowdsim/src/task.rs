//! Task geometry shared by policies, the simulator's rules and the metrics: where the robot should be
//! heading now (the goal in P2P, the follow point behind the user in HF) and what "behind the user,
//! inside the follow band and field of view" means.

use crate::geometry::{Vec2, angle_between};
use crate::guidance::{Guidance, Norm, Task};
use crate::metrics::Compliance;
use crate::observation::{HumanState, Observation};

/// Half-width (metres) of the band around the follow distance that counts as following.
pub const FOLLOW_BAND_HALF_WIDTH: f64 = 0.5;
/// Field of view behind the user, full angle (radians): the robot is "behind" when the angle between
/// (robot - user) and the user's backward direction is under half of it.
pub const FOLLOW_FOV: f64 = 120.0 * std::f64::consts::PI / 180.0;
/// Pedestrian-first: a pedestrian this far beyond the social distance (surface gap, metres) ...
pub const YIELD_MARGIN: f64 = 0.5;
/// ... inside this half-angle of the robot's heading (radians) ...
pub const YIELD_CONE: f64 = std::f64::consts::FRAC_PI_4;
/// ... must not be approached faster than this (m/s): the robot waits or steers away instead.
pub const YIELD_APPROACH_SPEED: f64 = 0.25;
/// The pedestrian-first rule as the judge applies it (`violates_pedestrian_first`).
pub const YIELD_ZONE: YieldZone =
    YieldZone { margin: YIELD_MARGIN, cone: YIELD_CONE, approach_speed: YIELD_APPROACH_SPEED };
/// Speeds within this of the limit count as respecting it (floating-point slack).
const SPEED_SLACK: f64 = 1e-6;
/// The user counts as moving above this speed (m/s); below it the backward direction is undefined.
pub const MOVING_SPEED: f64 = 0.1;

/// Where the robot should go at this tick, or `None` when it has nowhere to go (no goal yet, user not
/// in view). In HF this is the point `follow_distance_m` behind the user along the user's heading, or
/// on the robot's side of the user while the user stands still.
pub fn navigation_target(obs: &Observation, guidance: &Guidance) -> Option<Vec2> {
    match guidance.task {
        Task::P2p => guidance.goal_vec(),
        Task::Hf => {
            let user = obs.user(guidance.user_id)?;
            Some(follow_point(user, obs.robot.position(), guidance.follow_distance_m))
        }
    }
}

/// The point `distance` behind `user`.
pub fn follow_point(user: &HumanState, robot: Vec2, distance: f64) -> Vec2 {
    let u = user.position();
    let v = user.velocity();
    let back = if v.norm() > MOVING_SPEED {
        -v.normalize()
    } else {
        let away = robot - u;
        if away.norm() > 1e-9 { away.normalize() } else { Vec2::new(-1.0, 0.0) }
    };
    u + back * distance
}

/// True when the robot is inside the follow band around `follow_distance` and, if the user moves,
/// inside the field of view behind them.
pub fn is_following(robot: Vec2, user_pos: Vec2, user_vel: Vec2, follow_distance: f64) -> bool {
    let d = (robot - user_pos).norm();
    if (d - follow_distance).abs() > FOLLOW_BAND_HALF_WIDTH {
        return false;
    }
    if user_vel.norm() <= MOVING_SPEED {
        return true;
    }
    angle_between(robot - user_pos, -user_vel) <= FOLLOW_FOV / 2.0
}

/// Surface gap from the robot to the closest pedestrian (the user excluded).
pub fn min_pedestrian_gap(obs: &Observation, guidance: &Guidance) -> f64 {
    let p = obs.robot.position();
    obs.pedestrians(guidance.user_id)
        .map(|h| (h.position() - p).norm() - h.radius - obs.robot.radius)
        .fold(f64::INFINITY, f64::min)
}

/// Where pedestrian-first asks the robot to yield: to a pedestrian whose surface gap is under the
/// social distance plus `margin` (metres) and who is inside `cone` (half-angle, radians) of the
/// robot's motion, the robot may not close in faster than `approach_speed` (m/s). `YIELD_ZONE` is
/// the rule; a planner that yields in a wider zone (`widened`) yields wherever the judge asks it to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YieldZone {
    pub margin: f64,
    pub cone: f64,
    pub approach_speed: f64,
}

impl YieldZone {
    /// This zone grown by `slack`: its margin and cone wider, its approach speed lower.
    pub const fn widened(self, slack: YieldZone) -> YieldZone {
        YieldZone {
            margin: self.margin + slack.margin,
            cone: self.cone + slack.cone,
            approach_speed: self.approach_speed - slack.approach_speed,
        }
    }

    /// True when moving at `velocity` closes in on a pedestrian inside this zone: `to` is the
    /// pedestrian's centre seen from the robot's, the radii are the two discs'.
    pub fn advances_on(
        &self,
        to: Vec2,
        pedestrian_radius: f64,
        robot_radius: f64,
        velocity: Vec2,
        social_distance_m: f64,
    ) -> bool {
        let dist = to.norm();
        let gap = dist - pedestrian_radius - robot_radius;
        gap < social_distance_m + self.margin
            && dist > 1e-9
            && angle_between(velocity, to) < self.cone
            && velocity.dot(&(to / dist)) > self.approach_speed
    }
}

/// True when moving at `velocity` breaks pedestrian-first: it closes in on a pedestrian who is near
/// and ahead (`YIELD_ZONE`).
pub fn violates_pedestrian_first(obs: &Observation, velocity: Vec2, guidance: &Guidance) -> bool {
    let p = obs.robot.position();
    obs.pedestrians(guidance.user_id).any(|h| {
        YIELD_ZONE.advances_on(
            h.position() - p,
            h.radius,
            obs.robot.radius,
            velocity,
            guidance.social_distance_m,
        )
    })
}

/// How a robot at `obs` (positions after the step) moving at `velocity` respects `guidance`.
/// `follow_required` is true in HF once the robot has reached the user.
pub fn judge(obs: &Observation, velocity: Vec2, guidance: &Guidance, follow_required: bool) -> Compliance {
    let distance = min_pedestrian_gap(obs, guidance) >= guidance.social_distance_m;
    let speed = velocity.norm() <= guidance.max_speed + SPEED_SLACK;
    let norm = guidance.norm != Norm::PedestrianFirst || !violates_pedestrian_first(obs, velocity, guidance);
    let follow = !follow_required
        || obs.user(guidance.user_id).is_some_and(|u| {
            is_following(obs.robot.position(), u.position(), u.velocity(), guidance.follow_distance_m)
        });
    Compliance { distance, speed, norm, follow }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::RobotState;

    fn obs_with_user(ux: f64, uy: f64, uvx: f64, uvy: f64) -> Observation {
        Observation {
            t: 0.0,
            robot: RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None },
            humans: vec![HumanState { id: 7, px: ux, py: uy, vx: uvx, vy: uvy, radius: 0.3 }],
            user_id: Some(7),
        }
    }

    #[test]
    fn follow_point_is_behind_a_walking_user() {
        let obs = obs_with_user(5.0, 0.0, 1.0, 0.0);
        let g = Guidance::default_for(Task::Hf);
        let t = navigation_target(&obs, &g).unwrap();
        assert!((t - Vec2::new(4.0, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn follow_point_is_on_the_robots_side_of_a_standing_user() {
        let obs = obs_with_user(0.0, 5.0, 0.0, 0.0);
        let g = Guidance::default_for(Task::Hf);
        let t = navigation_target(&obs, &g).unwrap();
        assert!((t - Vec2::new(0.0, 4.0)).norm() < 1e-9);
    }

    #[test]
    fn walking_beside_the_user_is_not_following() {
        let user = Vec2::new(0.0, 0.0);
        let vel = Vec2::new(1.0, 0.0);
        assert!(is_following(Vec2::new(-1.0, 0.0), user, vel, 1.0));
        assert!(!is_following(Vec2::new(0.0, 1.0), user, vel, 1.0));
        assert!(!is_following(Vec2::new(-2.0, 0.0), user, vel, 1.0));
    }
}

#[cfg(test)]
mod judge_tests {
    use super::*;
    use crate::observation::RobotState;

    fn scene(ped_x: f64) -> Observation {
        Observation {
            t: 0.0,
            robot: RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None },
            humans: vec![HumanState { id: 1, px: ped_x, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3 }],
            user_id: None,
        }
    }

    #[test]
    fn walking_at_a_close_pedestrian_breaks_pedestrian_first_but_not_robot_first() {
        let obs = scene(1.4);
        let mut g = Guidance::default_for(Task::P2p);
        let v = Vec2::new(0.8, 0.0);
        assert!(judge(&obs, v, &g, false).norm);
        g.norm = Norm::PedestrianFirst;
        assert!(!judge(&obs, v, &g, false).norm);
        assert!(judge(&obs, Vec2::new(0.0, 0.8), &g, false).norm, "stepping aside is fine");
    }

    #[test]
    fn a_widened_zone_holds_the_judges_and_more() {
        let slack = YieldZone { margin: 0.1, cone: 0.1, approach_speed: 0.05 };
        let wide = YIELD_ZONE.widened(slack);
        assert_eq!(wide.margin, YIELD_MARGIN + 0.1);
        assert_eq!(wide.approach_speed, YIELD_APPROACH_SPEED - 0.05);
        // Gap 0.85 m at social distance 0.3 m: beyond the judge's margin, inside the wider one.
        let (to, v) = (Vec2::new(1.45, 0.0), Vec2::new(0.8, 0.0));
        assert!(!YIELD_ZONE.advances_on(to, 0.3, 0.3, v, 0.3));
        assert!(wide.advances_on(to, 0.3, 0.3, v, 0.3));
        // Inside both: whatever the judge flags, the wider zone flags too.
        assert!(YIELD_ZONE.advances_on(Vec2::new(1.2, 0.0), 0.3, 0.3, v, 0.3));
        assert!(wide.advances_on(Vec2::new(1.2, 0.0), 0.3, 0.3, v, 0.3));
    }

    #[test]
    fn distance_is_judged_against_the_active_social_distance() {
        let obs = scene(1.6); // gap 1.0 m
        let mut g = Guidance::default_for(Task::P2p);
        assert!(judge(&obs, Vec2::zeros(), &g, false).distance);
        g.social_distance_m = 1.5;
        assert!(!judge(&obs, Vec2::zeros(), &g, false).distance);
    }
}
