//! CADRL's inputs and decision rule (Chen et al., ICRA 2017, as CrowdNav implements it): the
//! 13-number agent-centric joint state of the robot and one human, CrowdNav's 81 holonomic actions,
//! and the one-step lookahead that scores each action by its one-step reward plus the discounted
//! value of the worst human after the step. The value network itself is an ONNX model the server
//! runs (`src/cadrl.rs`); this module builds its input rows and turns its values into a velocity.
//! The layout is `JOINT_STATE_SPEC`, the one `training/cadrl.py` trains on (its docstring is the
//! reference; `tests/fixtures/cadrl_parity.json` pins both sides to the same numbers).

use crate::geometry::{Vec2, closest_approach};

/// The joint-state layout a CADRL model must name in its metadata.
pub const JOINT_STATE_SPEC: &str = "salm-cadrl-joint-state/1";
/// Numbers per joint state.
pub const JOINT_STATE_DIM: usize = 13;

/// The robot as CADRL sees it (world frame, SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot {
    pub position: Vec2,
    /// Its velocity now (the last command as executed).
    pub velocity: Vec2,
    pub radius: f64,
    pub goal: Vec2,
    /// Preferred (= top) speed.
    pub v_pref: f64,
}

/// One human as CADRL sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Human {
    pub position: Vec2,
    pub velocity: Vec2,
    pub radius: f64,
}

/// The one-step reward of the lookahead (CrowdNav's env reward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reward {
    pub success: f64,
    pub collision: f64,
    pub discomfort_dist: f64,
    pub discomfort_penalty_factor: f64,
}

impl Default for Reward {
    /// CrowdNav's values: success 1, collision -0.25, discomfort below 0.2 m at 0.5 per metre-second.
    fn default() -> Self {
        Self { success: 1.0, collision: -0.25, discomfort_dist: 0.2, discomfort_penalty_factor: 0.5 }
    }
}

/// The joint state of `robot` and `human`: the robot rotated into the frame whose x axis points at
/// its goal, then the human in that frame (CrowdNav's `rotate` for a holonomic robot). Field order:
/// dg, v_pref, theta (0), radius, vx, vy, px1, py1, vx1, vy1, radius1, da, radius_sum.
pub fn joint_state(robot: &Robot, human: &Human) -> [f32; JOINT_STATE_DIM] {
    let to_goal = robot.goal - robot.position;
    let rot = to_goal.y.atan2(to_goal.x);
    let (s, c) = rot.sin_cos();
    let turn = |v: Vec2| Vec2::new(v.x * c + v.y * s, v.y * c - v.x * s);
    let v = turn(robot.velocity);
    let p1 = turn(human.position - robot.position);
    let v1 = turn(human.velocity);
    [
        to_goal.norm(),
        robot.v_pref,
        0.0,
        robot.radius,
        v.x,
        v.y,
        p1.x,
        p1.y,
        v1.x,
        v1.y,
        human.radius,
        (robot.position - human.position).norm(),
        robot.radius + human.radius,
    ]
    .map(|x| x as f32)
}

/// CrowdNav's holonomic action set for `v_pref`: the stop, then for each of `rotations` headings
/// (2 pi k / rotations) the `speeds` speeds `(exp((j + 1) / speeds) - 1) / (e - 1) * v_pref`; index
/// `1 + speeds * k + j`.
pub fn action_set(v_pref: f64, speeds: usize, rotations: usize) -> Vec<Vec2> {
    let mut actions = vec![Vec2::zeros()];
    for k in 0..rotations {
        let heading = std::f64::consts::TAU * k as f64 / rotations as f64;
        for j in 0..speeds {
            let speed = (((j + 1) as f64 / speeds as f64).exp() - 1.0) / (std::f64::consts::E - 1.0) * v_pref;
            actions.push(Vec2::new(heading.cos(), heading.sin()) * speed);
        }
    }
    actions
}

/// The lookahead's input: for every action `a` and human `i`, the joint state after one step of
/// `dt` (the robot moved by `a`, the humans at constant velocity), row `a * humans.len() + i`,
/// appended to `out`.
pub fn lookahead_rows(robot: &Robot, humans: &[Human], actions: &[Vec2], dt: f64, out: &mut Vec<f32>) {
    out.reserve(actions.len() * humans.len() * JOINT_STATE_DIM);
    let moved: Vec<Human> =
        humans.iter().map(|h| Human { position: h.position + h.velocity * dt, ..*h }).collect();
    for a in actions {
        let next = Robot { position: robot.position + a * dt, velocity: *a, ..*robot };
        for h in &moved {
            out.extend_from_slice(&joint_state(&next, h));
        }
    }
}

/// The one-step reward of `action`: collision when the closest approach over the step (humans at
/// their current velocity) is below the two radii, success when the step ends within the robot's
/// radius of the goal, discomfort below `discomfort_dist`.
pub fn reward(robot: &Robot, humans: &[Human], action: Vec2, dt: f64, r: &Reward) -> f64 {
    let dmin = humans
        .iter()
        .map(|h| {
            closest_approach(robot.position, action, h.position, h.velocity, dt) - robot.radius - h.radius
        })
        .fold(f64::INFINITY, f64::min);
    if dmin < 0.0 {
        r.collision
    } else if (robot.goal - (robot.position + action * dt)).norm() < robot.radius {
        r.success
    } else if dmin < r.discomfort_dist {
        (dmin - r.discomfort_dist) * r.discomfort_penalty_factor * dt
    } else {
        0.0
    }
}

/// Whether CADRL needs no network this tick: at the goal it stops, and with nobody around it heads
/// for the goal. `Some(index into actions)` then.
pub fn without_network(robot: &Robot, humans: &[Human], actions: &[Vec2], dt: f64) -> Option<usize> {
    if (robot.goal - robot.position).norm() < robot.radius {
        return Some(0);
    }
    if humans.is_empty() {
        let distance = |a: &Vec2| (robot.goal - (robot.position + a * dt)).norm();
        return actions
            .iter()
            .enumerate()
            .min_by(|(_, a), (_, b)| distance(a).total_cmp(&distance(b)))
            .map(|(i, _)| i);
    }
    None
}

/// The best action given the network's `values` for `lookahead_rows`' rows: the highest reward +
/// gamma^(dt * v_pref) * (min over humans of the value); the first one on ties.
pub fn choose(
    robot: &Robot,
    humans: &[Human],
    actions: &[Vec2],
    values: &[f32],
    gamma: f64,
    dt: f64,
    r: &Reward,
) -> usize {
    let n = humans.len();
    let discount = gamma.powf(dt * robot.v_pref);
    let mut best = (0, f64::NEG_INFINITY);
    for (k, a) in actions.iter().enumerate() {
        let worst = values[k * n..(k + 1) * n].iter().map(|v| f64::from(*v)).fold(f64::INFINITY, f64::min);
        let score = reward(robot, humans, *a, dt, r) + discount * worst;
        if score > best.1 {
            best = (k, score);
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> Robot {
        Robot {
            position: Vec2::new(0.0, -4.0),
            velocity: Vec2::new(0.1, 0.2),
            radius: 0.3,
            goal: Vec2::new(0.0, 4.0),
            v_pref: 1.0,
        }
    }

    #[test]
    fn the_action_set_is_crowdnavs() {
        let a = action_set(1.0, 5, 16);
        assert_eq!(a.len(), 81);
        assert_eq!(a[0], Vec2::zeros());
        assert!((a[5].norm() - 1.0).abs() < 1e-12, "the fastest speed is v_pref");
        assert!((a[1].norm() - 0.128_9).abs() < 1e-4, "{}", a[1].norm());
        assert!((a[6].y.atan2(a[6].x) - std::f64::consts::TAU / 16.0).abs() < 1e-12, "second heading");
    }

    #[test]
    fn the_joint_state_is_in_the_goal_frame() {
        // Goal straight up: the goal frame's x axis is world +y, its y axis world -x.
        let h = Human { position: Vec2::new(1.0, -2.0), velocity: Vec2::new(0.0, -1.0), radius: 0.3 };
        let s = joint_state(&robot(), &h);
        let want = [8.0, 1.0, 0.0, 0.3, 0.2, -0.1, 2.0, -1.0, -1.0, 0.0, 0.3, 5f64.sqrt(), 0.6];
        for (got, want) in s.iter().zip(want) {
            assert!((f64::from(*got) - want).abs() < 1e-6, "{s:?}");
        }
    }

    #[test]
    fn the_lookahead_avoids_a_collision_and_otherwise_follows_the_values() {
        let actions = action_set(1.0, 5, 16);
        let r = Reward::default();
        // A human right ahead: going straight up at full speed collides.
        let h = [Human { position: Vec2::new(0.0, -3.2), velocity: Vec2::zeros(), radius: 0.3 }];
        let up = 1 + 5 * 4 + 4;
        assert!((actions[up] - Vec2::new(0.0, 1.0)).norm() < 1e-12);
        assert_eq!(reward(&robot(), &h, actions[up], 0.25, &r), -0.25);
        let mut rows = Vec::new();
        lookahead_rows(&robot(), &h, &actions, 0.25, &mut rows);
        assert_eq!(rows.len(), 81 * JOINT_STATE_DIM);
        // Values that prefer "up" above all, by less than the collision costs: it is not chosen.
        let mut values = vec![0.0f32; 81];
        values[up] = 0.2;
        let chosen = choose(&robot(), &h, &actions, &values, 0.9, 0.25, &r);
        assert_ne!(chosen, up);
        // With the human far away the values decide.
        let far = [Human { position: Vec2::new(9.0, 9.0), ..h[0] }];
        assert_eq!(choose(&robot(), &far, &actions, &values, 0.9, 0.25, &r), up);
    }

    #[test]
    fn at_the_goal_or_alone_no_network_is_needed() {
        let actions = action_set(1.0, 5, 16);
        let at_goal = Robot { position: Vec2::new(0.0, 3.9), ..robot() };
        assert_eq!(without_network(&at_goal, &[], &actions, 0.25), Some(0));
        let alone = without_network(&robot(), &[], &actions, 0.25).unwrap();
        assert!((actions[alone] - Vec2::new(0.0, 1.0)).norm() < 1e-12, "straight at the goal");
        let h = [Human { position: Vec2::new(5.0, 5.0), velocity: Vec2::zeros(), radius: 0.3 }];
        assert_eq!(without_network(&robot(), &h, &actions, 0.25), None);
    }
}
