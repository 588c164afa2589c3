//! Task geometry shared by policies, the simulator's rules and the metrics: where the robot should be
//! heading now (the goal in P2P, the follow point behind the user in HF) and what "behind the user,
//! inside the follow band and field of view" means.

use crate::geometry::{Vec2, angle_between};
use crate::guidance::{Guidance, Task};
use crate::observation::{HumanState, Observation};

/// Half-width (metres) of the band around the follow distance that counts as following.
pub const FOLLOW_BAND_HALF_WIDTH: f64 = 0.5;
/// Field of view behind the user, full angle (radians): the robot is "behind" when the angle between
/// (robot - user) and the user's backward direction is under half of it.
pub const FOLLOW_FOV: f64 = 120.0 * std::f64::consts::PI / 180.0;
/// The user counts as moving above this speed (m/s); below it the backward direction is undefined.
const MOVING_SPEED: f64 = 0.1;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::RobotState;

    fn obs_with_user(ux: f64, uy: f64, uvx: f64, uvy: f64) -> Observation {
        Observation {
            t: 0.0,
            robot: RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3 },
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
