//! The memory mechanism's demonstrations (paper: "the initialization textual information from
//! demonstrations is saved in first several time steps ..., and then the demonstration data will be
//! replaced with historical data"). A `Situation` summarises an observation in the target frame; a
//! `Demonstration` pairs one with the action a method executed there; `DemoBank` holds them in
//! memory and finds the nearest ones for T_H. Storage is `Store::insert_demonstrations` /
//! `Store::demonstrations`; recording is `salm demos record`.

use crowdsim::{Guidance, Norm, Observation, Task, Vec2, task};
use serde::{Deserialize, Serialize};

use crate::control::Method;

/// A situation, in the frame whose x axis points from the robot to its navigation target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Situation {
    pub task: Task,
    pub target_distance: f64,
    /// Surface gap to the nearest pedestrian (capped at `FAR`), and its bearing in the target frame.
    pub nearest_gap: f64,
    pub nearest_bearing: f64,
    pub social_distance: f64,
    pub max_speed: f64,
    pub norm: Norm,
}

/// Gaps beyond this (metres) all count as "nobody near".
const FAR: f64 = 5.0;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Demonstration {
    pub method: Method,
    pub seed: u64,
    pub step: u64,
    pub situation: Situation,
    /// The executed velocity in the target frame: toward the target, and to its left (m/s).
    pub forward: f64,
    pub lateral: f64,
}

/// The unit vector toward the target (x axis of the target frame); +x of the world when there is none.
fn target_axis(obs: &Observation, guidance: &Guidance) -> (Vec2, f64) {
    let p = obs.robot.position();
    match task::navigation_target(obs, guidance) {
        Some(t) if (t - p).norm() > 1e-9 => ((t - p).normalize(), (t - p).norm()),
        _ => (Vec2::new(1.0, 0.0), 0.0),
    }
}

fn bearing(axis: Vec2, v: Vec2) -> f64 {
    (axis.x * v.y - axis.y * v.x).atan2(axis.dot(&v))
}

impl Situation {
    pub fn of(obs: &Observation, guidance: &Guidance) -> Self {
        let (axis, target_distance) = target_axis(obs, guidance);
        let p = obs.robot.position();
        let nearest = obs
            .pedestrians(guidance.user_id)
            .map(|h| (h.position() - p, (h.position() - p).norm() - h.radius - obs.robot.radius))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let (nearest_gap, nearest_bearing) = match nearest {
            Some((d, gap)) if gap < FAR => (gap, bearing(axis, d)),
            _ => (FAR, 0.0),
        };
        Situation {
            task: guidance.task,
            target_distance,
            nearest_gap,
            nearest_bearing,
            social_distance: guidance.social_distance_m,
            max_speed: guidance.max_speed,
            norm: guidance.norm,
        }
    }

    /// A distance between situations: metres and radians weighted so a metre of gap and ~30 degrees
    /// of bearing count alike; different tasks or norms are far apart.
    pub fn distance(&self, other: &Situation) -> f64 {
        let mismatch = if self.task != other.task || self.norm != other.norm { 10.0 } else { 0.0 };
        let db = (self.nearest_bearing - other.nearest_bearing).sin().abs() * 2.0;
        mismatch
            + (self.nearest_gap - other.nearest_gap).abs()
            + db
            + 0.2 * (self.target_distance.min(FAR) - other.target_distance.min(FAR)).abs()
            + (self.social_distance - other.social_distance).abs()
            + (self.max_speed - other.max_speed).abs()
    }
}

impl Demonstration {
    /// The demonstration of executing `velocity` at `obs` under `guidance`.
    pub fn new(
        method: Method,
        seed: u64,
        step: u64,
        obs: &Observation,
        guidance: &Guidance,
        velocity: Vec2,
    ) -> Self {
        let (axis, _) = target_axis(obs, guidance);
        let left = Vec2::new(-axis.y, axis.x);
        Demonstration {
            method,
            seed,
            step,
            situation: Situation::of(obs, guidance),
            forward: velocity.dot(&axis),
            lateral: velocity.dot(&left),
        }
    }

    /// One line of T_H.
    pub fn text(&self) -> String {
        let s = &self.situation;
        let who = if s.nearest_gap >= FAR {
            "nobody within 5 m".to_string()
        } else {
            format!(
                "nearest pedestrian gap {:.2} m at {:.0} deg",
                s.nearest_gap,
                s.nearest_bearing.to_degrees()
            )
        };
        format!(
            "demo ({}): target {:.2} m ahead, {who}, social distance {:.2} m, limit {:.2} m/s -> forward {:.2} m/s, left {:.2} m/s",
            self.method, s.target_distance, s.social_distance, s.max_speed, self.forward, self.lateral
        )
    }
}

/// Demonstrations held in memory for nearest-situation lookups.
#[derive(Debug, Clone, Default)]
pub struct DemoBank {
    demos: Vec<Demonstration>,
}

impl DemoBank {
    pub fn new(demos: Vec<Demonstration>) -> Self {
        Self { demos }
    }

    pub fn len(&self) -> usize {
        self.demos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.demos.is_empty()
    }

    /// The `k` demonstrations nearest `situation`, nearest first.
    pub fn nearest(&self, situation: &Situation, k: usize) -> Vec<&Demonstration> {
        let mut scored: Vec<(f64, &Demonstration)> =
            self.demos.iter().map(|d| (situation.distance(&d.situation), d)).collect();
        let k = k.min(scored.len());
        if k == 0 {
            return Vec::new();
        }
        scored.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
        scored.truncate(k);
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        scored.into_iter().map(|(_, d)| d).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crowdsim::{HumanState, Point, RobotState};

    fn scene(ped: (f64, f64)) -> (Observation, Guidance) {
        let obs = Observation {
            t: 0.0,
            robot: RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None },
            humans: vec![HumanState { id: 1, px: ped.0, py: ped.1, vx: 0.0, vy: 0.0, radius: 0.3 }],
            user_id: None,
        };
        let mut g = Guidance::default_for(Task::P2p);
        g.goal = Some(Point::new(0.0, 4.0));
        (obs, g)
    }

    #[test]
    fn the_situation_is_in_the_target_frame() {
        // Goal straight north, a pedestrian 1.6 m north-east: ahead and to the right of nothing, left
        // of the target axis is west, so the pedestrian is at a negative bearing.
        let (obs, g) = scene((1.0, 1.25));
        let s = Situation::of(&obs, &g);
        assert!((s.target_distance - 4.0).abs() < 1e-12);
        assert!((s.nearest_gap - (1.6f64.hypot(0.0) - 0.6)).abs() < 1e-2);
        assert!(s.nearest_bearing < 0.0);
        let d = Demonstration::new(Method::Orca, 0, 0, &obs, &g, Vec2::new(0.0, 1.0));
        assert!((d.forward - 1.0).abs() < 1e-12 && d.lateral.abs() < 1e-12);
    }

    #[test]
    fn the_nearest_demonstrations_come_first() {
        let make = |x: f64| {
            let (obs, g) = scene((x, 1.0));
            Demonstration::new(Method::Orca, 0, 0, &obs, &g, Vec2::new(0.0, 1.0))
        };
        let bank = DemoBank::new(vec![make(4.0), make(0.5), make(2.0)]);
        let (obs, g) = scene((0.6, 1.0));
        let near = bank.nearest(&Situation::of(&obs, &g), 2);
        assert_eq!(near.len(), 2);
        assert!(near[0].situation.nearest_gap < near[1].situation.nearest_gap);
        assert!(near[0].text().contains("nearest pedestrian gap"));
    }
}
