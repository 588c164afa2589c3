//! Crowd generation: where each seed puts the humans, the user and the robot, and where humans go
//! next. CrowdNav's circle- and square-crossing rules (start on the circle with jitter and head for
//! the antipode; start on one side of the square and cross), with starts kept apart by the agents'
//! radii plus the crowd's placement margin (CrowdNav's `discomfort_dist`), and NaviSTAR's goal
//! changes (`new_goal`). Deterministic for a given RNG. `CrowdAlone` runs a placed crowd on its own
//! with plain RVO2 semantics, for comparison with RVO2 itself.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use nalgebra::Rotation2;

use crate::geometry::{Vec2, clamp_norm};
use crate::orca::{ObstacleError, Obstacles, OrcaAgent, OrcaParams, OrcaWorld};
use crate::scenario::{CrowdKind, CrowdSpec, RobotPlacement, Scenario};

const MAX_PLACEMENT_TRIES: usize = 10_000;

/// One human's initial state.
#[derive(Debug, Clone, Copy)]
pub struct HumanInit {
    pub start: Vec2,
    pub goal: Vec2,
    pub radius: f64,
    pub v_pref: f64,
}

/// The placed scene for one seed.
#[derive(Debug, Clone)]
pub struct Placement {
    pub robot_start: Vec2,
    /// The robot's P2P goal when the scene fixes it (`robot.goal`, or the antipode of a start drawn
    /// on the circle).
    pub robot_goal: Option<Vec2>,
    /// Pedestrians first; the user is appended last by `place`.
    pub humans: Vec<HumanInit>,
    pub user_index: Option<usize>,
}

#[derive(Debug, thiserror::Error)]
#[error(
    "could not place {what} without overlap after {MAX_PLACEMENT_TRIES} tries; use fewer humans or a larger radius"
)]
pub struct PlacementError {
    pub what: String,
}

/// Places robot, user and pedestrians. `hf` puts the user a few metres ahead of the robot (toward the
/// scene's centre) with a destination across the arena; otherwise the user stands beside the robot's
/// start (the person who sent it off) and their `goal` is their own position. A scene without a user
/// (`user.present = false`) places none.
pub fn place<R: Rng>(scenario: &Scenario, hf: bool, rng: &mut R) -> Result<Placement, PlacementError> {
    let Some(crowd) = &scenario.crowd else { return Ok(explicit(scenario)) };
    let r = crowd.radius;
    let fixed_goal = scenario.robot.goal.map(|p| Vec2::new(p[0], p[1]));
    let (robot_start, robot_goal, frame) = match scenario.robot.placement {
        RobotPlacement::Fixed => {
            let start = scenario.robot.start.map(|p| Vec2::new(p[0], p[1])).unwrap_or(Vec2::new(0.0, -r));
            (start, fixed_goal, Rotation2::identity())
        }
        RobotPlacement::Circle => {
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let start = Vec2::new(a.cos(), a.sin()) * r;
            // The goal is the antipode to the decimetre, so that a sentence can name it exactly.
            let goal = (-start * 10.0).map(f64::round) / 10.0;
            // The user's placement below is written for a robot at (0, -r) facing +y; turn it so that
            // "ahead" points from this start toward the centre.
            (start, Some(goal), Rotation2::new(a + std::f64::consts::FRAC_PI_2))
        }
        RobotPlacement::Square => {
            let (start, goal) = loop {
                let mut corner = || Vec2::new(rng.random_range(-r..r), rng.random_range(-r..r));
                let (start, goal) = (corner(), corner());
                // The goal to the decimetre, as on the circle.
                let goal = (goal * 10.0).map(f64::round) / 10.0;
                if (goal - start).norm() >= r {
                    break (start, goal);
                }
            };
            // "Ahead" (+y in the user's placement) points from the start toward the goal.
            let d = goal - start;
            (start, Some(goal), Rotation2::new(d.y.atan2(d.x) - std::f64::consts::FRAC_PI_2))
        }
    };
    let user_radius = scenario.user.radius;
    let user = scenario.user.present.then(|| {
        if hf {
            let a = rng.random_range(35f64..145.0).to_radians();
            let d = rng.random_range(2.5..3.5);
            let start = robot_start + frame * Vec2::new(a.cos(), a.sin()) * d;
            let b = rng.random_range(40f64..140.0).to_radians();
            (start, frame * Vec2::new(b.cos(), b.sin()) * (r - 1.0))
        } else {
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let p = robot_start + frame * Vec2::new(1.2 * side, 0.2);
            (p, p)
        }
    });
    let mut taken: Vec<(Vec2, f64)> = vec![(robot_start, scenario.robot.radius)];
    if let Some(g) = robot_goal {
        taken.push((g, scenario.robot.radius));
    }
    if let Some((start, goal)) = user {
        taken.push((start, user_radius));
        if hf {
            taken.push((goal, user_radius));
        }
    }
    let mut humans = Vec::with_capacity(crowd.humans + 1);
    for i in 0..crowd.humans {
        let (radius, v_pref) = attributes(crowd, rng);
        let mut placed = None;
        for _ in 0..MAX_PLACEMENT_TRIES {
            let (start, goal) = draw(crowd, rng);
            let clear =
                |p: Vec2| taken.iter().all(|(q, qr)| (p - q).norm() >= radius + qr + crowd.placement_margin);
            if clear(start) && clear(goal) {
                placed = Some((start, goal));
                break;
            }
        }
        let (start, goal) = placed.ok_or_else(|| PlacementError { what: format!("human {i}") })?;
        taken.push((start, radius));
        taken.push((goal, radius));
        humans.push(HumanInit { start, goal, radius, v_pref });
    }
    let user_index = user.map(|(start, goal)| {
        humans.push(HumanInit { start, goal, radius: user_radius, v_pref: scenario.user.v_pref });
        humans.len() - 1
    });
    Ok(Placement { robot_start, robot_goal, humans, user_index })
}

fn explicit(scenario: &Scenario) -> Placement {
    let robot_start = scenario.robot.start.map(|p| Vec2::new(p[0], p[1])).unwrap_or(Vec2::zeros());
    let humans = scenario
        .humans
        .iter()
        .map(|h| HumanInit {
            start: Vec2::new(h.start[0], h.start[1]),
            goal: Vec2::new(h.goal[0], h.goal[1]),
            radius: h.radius,
            v_pref: h.v_pref,
        })
        .collect();
    let robot_goal = scenario.robot.goal.map(|p| Vec2::new(p[0], p[1]));
    Placement { robot_start, robot_goal, humans, user_index: scenario.user.human }
}

fn attributes<R: Rng>(crowd: &CrowdSpec, rng: &mut R) -> (f64, f64) {
    if crowd.randomize_attributes {
        (rng.random_range(0.3..0.5), rng.random_range(0.5..1.5))
    } else {
        (0.3, 1.0)
    }
}

fn jitter<R: Rng>(noise: f64, rng: &mut R) -> f64 {
    if noise > 0.0 { rng.random_range(-noise..noise) } else { 0.0 }
}

fn draw<R: Rng>(crowd: &CrowdSpec, rng: &mut R) -> (Vec2, Vec2) {
    let r = crowd.radius;
    match crowd.kind {
        CrowdKind::CircleCrossing => {
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let start =
                Vec2::new(r * a.cos() + jitter(crowd.noise, rng), r * a.sin() + jitter(crowd.noise, rng));
            (start, -start)
        }
        CrowdKind::SquareCrossing => {
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let start = Vec2::new(rng.random_range(0.3..1.0) * r * sign, rng.random_range(-r..r));
            let goal = Vec2::new(rng.random_range(0.3..1.0) * r * -sign, rng.random_range(-r..r));
            (start, goal)
        }
    }
}

/// A new goal for a human who reached theirs (generated scenarios only).
pub fn next_goal<R: Rng>(crowd: &CrowdSpec, position: Vec2, rng: &mut R) -> Vec2 {
    match crowd.kind {
        CrowdKind::CircleCrossing => {
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            Vec2::new(a.cos(), a.sin()) * crowd.radius
        }
        CrowdKind::SquareCrossing => {
            let sign = if position.x > 0.0 { -1.0 } else { 1.0 };
            Vec2::new(
                rng.random_range(0.3..1.0) * crowd.radius * sign,
                rng.random_range(-crowd.radius..crowd.radius),
            )
        }
    }
}

/// Someone a new goal must keep clear of: a position or goal and that agent's radius.
#[derive(Debug, Clone, Copy)]
pub struct Occupied {
    pub point: Vec2,
    pub radius: f64,
}

/// NaviSTAR's new goal for a pedestrian of `radius` and `v_pref` (circle crossing): a point on the
/// circle at a uniform angle with jitter of up to half `v_pref` per axis, drawn again while it is
/// closer than the two radii plus the placement margin to anything in `occupied`. `None` when no
/// such point was found (the pedestrian keeps their goal).
pub fn new_goal<R: Rng>(
    crowd: &CrowdSpec,
    radius: f64,
    v_pref: f64,
    occupied: &[Occupied],
    rng: &mut R,
) -> Option<Vec2> {
    let noise = if v_pref > 0.0 { v_pref } else { 1.0 };
    for _ in 0..MAX_PLACEMENT_TRIES {
        let a = rng.random_range(0.0..std::f64::consts::TAU);
        let jitter = Vec2::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5) * noise;
        let goal = match crowd.kind {
            CrowdKind::CircleCrossing => Vec2::new(a.cos(), a.sin()) * crowd.radius + jitter,
            CrowdKind::SquareCrossing => {
                Vec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)) * crowd.radius
            }
        };
        if occupied.iter().all(|o| (goal - o.point).norm() >= radius + o.radius + crowd.placement_margin) {
            return Some(goal);
        }
    }
    None
}

/// Why a crowd cannot run alone.
#[derive(Debug, thiserror::Error)]
pub enum CrowdAloneError {
    #[error(transparent)]
    Placement(#[from] PlacementError),
    #[error(transparent)]
    Obstacles(#[from] ObstacleError),
}

/// A scenario's humans alone with plain RVO2 semantics: every human steps together from one snapshot
/// (`OrcaWorld`) with RVO2's default parameters and no planning margin, heading straight for their
/// goal at up to their v_pref and keeping it. No robot, no user waiting, no goal changes: the
/// simulator's crowd reduced to what RVO2 itself computes.
#[derive(Debug, Clone)]
pub struct CrowdAlone {
    world: OrcaWorld,
    humans: Vec<HumanInit>,
    user_index: Option<usize>,
    dt: f64,
}

impl CrowdAlone {
    /// The crowd `seed` places (an RNG seeded with `seed` itself, not the environment's crowd
    /// stream), at rest at its starts.
    pub fn new(scenario: &Scenario, seed: u64) -> Result<Self, CrowdAloneError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let placement = place(scenario, false, &mut rng)?;
        let mut world = OrcaWorld::new(OrcaParams::default(), Obstacles::new(&scenario.obstacle_polygons())?);
        for h in &placement.humans {
            world.add_agent(OrcaAgent::at_rest(h.start, h.radius, h.v_pref));
        }
        Ok(Self { world, humans: placement.humans, user_index: placement.user_index, dt: scenario.time_step })
    }

    /// One time step of the scenario: each human prefers the way to their goal, capped at their
    /// v_pref, and all move together.
    pub fn step(&mut self) {
        for (i, h) in self.humans.iter().enumerate() {
            let pref = clamp_norm(h.goal - self.world.agent(i).position, h.v_pref);
            self.world.set_pref_velocity(i, pref);
        }
        self.world.step(self.dt);
    }

    /// Every human now, in the placement's order (the user, when there is one, last).
    pub fn agents(&self) -> &[OrcaAgent] {
        self.world.agents()
    }

    pub fn user_index(&self) -> Option<usize> {
        self.user_index
    }

    pub fn time_step(&self) -> f64 {
        self.dt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_crowd_alone_walks_toward_its_goals_and_repeats_itself_for_a_seed() {
        let scenario = Scenario::default_circle();
        let run = || {
            let mut crowd = CrowdAlone::new(&scenario, 4).unwrap();
            for _ in 0..40 {
                crowd.step();
            }
            crowd.agents().iter().map(|a| a.position).collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
        let start = CrowdAlone::new(&scenario, 4).unwrap();
        let goals: Vec<Vec2> = start.humans.iter().map(|h| h.goal).collect();
        let closer = run()
            .iter()
            .zip(start.agents())
            .zip(&goals)
            .filter(|((now, then), goal)| (*goal - *now).norm() < (*goal - then.position).norm())
            .count();
        assert!(closer > goals.len() / 2, "{closer} of {}", goals.len());
    }
}
