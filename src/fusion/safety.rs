//! The safety filter: the one place velocities are bounded. Whatever a policy, planner or LLM
//! proposed, what comes out is finite and no faster than the active speed limit, and the command says
//! which rule acted.
//!
//! `limit` is the minimum every navigator applies (finite, speed limit). `filter`, the SALM decoder's
//! full filter, adds the scene rules: a pedestrian-first full stop when a pedestrian close ahead would
//! be approached (the same test the simulator judges compliance with), and a one-step collision check
//! against constant-velocity pedestrians that falls back to the safer of the other proposals and a
//! stop. Not colliding outranks yielding: the crowd does not see the robot, so when every proposal
//! that yields (the stop included) would be hit within the step, the safest proposal goes out. When
//! every proposal and the stop would be hit, the filter searches headings and speeds within the limit
//! for a velocity that is not (`escape`).
//!
//! `filter_executed` is the same filter for a robot that cannot move at every velocity (a
//! unicycle): each candidate is judged by the velocity the robot will actually move at
//! (`executed`), not by the holonomic wish.

use crowdsim::geometry::{self, closest_approach};
use crowdsim::{Guidance, Norm, Observation, Vec2, task};
use serde::Serialize;

/// Extra clearance (metres) the one-step collision check asks for beyond touching.
pub const COLLISION_MARGIN: f64 = 0.05;

/// Which rule of the safety filter shaped the command, if any.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SafetyRule {
    /// The proposed velocity went out unchanged.
    None,
    /// The proposal was faster than the speed limit and was scaled down to it.
    SpeedLimit,
    /// The proposal was NaN or infinite; the robot stops.
    NonFinite,
    /// Pedestrian-first: a pedestrian close ahead would have been approached; the robot stops.
    PedestrianFirst,
    /// The proposal would have hit someone within one step; the safest alternative went out.
    CollisionFallback,
}

impl SafetyRule {
    pub const ALL: [SafetyRule; 5] = [
        SafetyRule::None,
        SafetyRule::SpeedLimit,
        SafetyRule::NonFinite,
        SafetyRule::PedestrianFirst,
        SafetyRule::CollisionFallback,
    ];

    /// The rule's name on the wire and in storage.
    pub fn as_str(self) -> &'static str {
        match self {
            SafetyRule::None => "none",
            SafetyRule::SpeedLimit => "speed_limit",
            SafetyRule::NonFinite => "non_finite",
            SafetyRule::PedestrianFirst => "pedestrian_first",
            SafetyRule::CollisionFallback => "collision_fallback",
        }
    }
}

impl std::fmt::Display for SafetyRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

impl std::str::FromStr for SafetyRule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|r| r.as_str() == s).ok_or_else(|| format!("unknown safety rule `{s}`"))
    }
}

/// `proposal` made safe under `guidance`: finite, `|v| <= guidance.max_speed`.
pub fn limit(proposal: Vec2, guidance: &Guidance) -> (Vec2, SafetyRule) {
    if !geometry::is_finite(proposal) {
        return (Vec2::zeros(), SafetyRule::NonFinite);
    }
    let max = guidance.max_speed.max(0.0);
    if proposal.norm() > max {
        (geometry::clamp_norm(proposal, max), SafetyRule::SpeedLimit)
    } else {
        (proposal, SafetyRule::None)
    }
}

/// Smallest predicted surface gap to any human over one step at `velocity` (humans keep theirs).
pub fn predicted_gap(obs: &Observation, velocity: Vec2, dt: f64) -> f64 {
    let p = obs.robot.position();
    obs.humans
        .iter()
        .map(|h| closest_approach(p, velocity, h.position(), h.velocity(), dt) - h.radius - obs.robot.radius)
        .fold(f64::INFINITY, f64::min)
}

/// The full filter: `limit`, then pedestrian-first, then the one-step collision check. `alternatives`
/// are the other proposals (a_RL, a_LM) the collision fallback may choose from; a stop is always one.
pub fn filter(
    proposal: Vec2,
    alternatives: &[Vec2],
    obs: &Observation,
    guidance: &Guidance,
    dt: f64,
) -> (Vec2, SafetyRule) {
    filter_executed(proposal, alternatives, obs, guidance, dt, &|v| v)
}

/// `filter` with every candidate judged by `executed(candidate)`, the world-frame velocity the
/// robot will move at when commanded it. Returns the chosen candidate (the wish, within the speed
/// limit) and the rule that acted.
pub fn filter_executed(
    proposal: Vec2,
    alternatives: &[Vec2],
    obs: &Observation,
    guidance: &Guidance,
    dt: f64,
    executed: &dyn Fn(Vec2) -> Vec2,
) -> (Vec2, SafetyRule) {
    let (mut v, mut rule) = limit(proposal, guidance);
    let yields = |c: Vec2| task::violates_pedestrian_first(obs, executed(c), guidance);
    if guidance.norm == Norm::PedestrianFirst && yields(v) {
        v = Vec2::zeros();
        rule = SafetyRule::PedestrianFirst;
    }
    let gap = predicted_gap(obs, executed(v), dt);
    if gap >= COLLISION_MARGIN {
        return (v, rule);
    }
    // The safest alternative that keeps the norm; when even that would be hit (a pedestrian walking
    // into a robot that stopped for them), not colliding outranks yielding, and every proposal
    // competes, the one pedestrian-first stopped included.
    let keeps_norm = |alt: &Vec2| guidance.norm != Norm::PedestrianFirst || !yields(*alt);
    // (predicted gap, velocity, keeps the norm) of each candidate, scored once.
    let candidates: Vec<(f64, Vec2, bool)> = std::iter::once(proposal)
        .chain(alternatives.iter().copied())
        .chain(std::iter::once(Vec2::zeros()))
        .map(|alt| {
            let alt = limit(alt, guidance).0;
            (predicted_gap(obs, executed(alt), dt), alt, keeps_norm(&alt))
        })
        .collect();
    let safest = |norm_only: bool| {
        candidates
            .iter()
            .filter(|c| c.2 || !norm_only)
            .fold((gap, v), |best, c| if c.0 > best.0 { (c.0, c.1) } else { best })
    };
    let mut best = safest(true);
    if best.0 < COLLISION_MARGIN {
        best = safest(false);
    }
    if best.0 < COLLISION_MARGIN {
        // candidates[0] is the proposal within the speed limit, before pedestrian-first stopped it.
        let out = escape(candidates[0].1, obs, guidance, dt, &keeps_norm, executed);
        if out.0 > best.0 {
            best = out;
        }
    }
    if best.1 == v { (v, rule) } else { (best.1, SafetyRule::CollisionFallback) }
}

/// Headings (evenly spaced) and shares of the speed limit an escape is sought among.
const ESCAPE_HEADINGS: usize = 24;
const ESCAPE_SPEED_SHARES: [f64; 2] = [1.0, 0.5];

/// When every proposal and the stop would be hit within the step (a pedestrian who cannot see the
/// robot walking into it): the velocity closest to `proposal` that clears the collision margin, one
/// keeping the norm if there is one; when none clears it, the one with the largest predicted gap.
/// Returns (predicted gap, velocity).
fn escape(
    proposal: Vec2,
    obs: &Observation,
    guidance: &Guidance,
    dt: f64,
    keeps_norm: &dyn Fn(&Vec2) -> bool,
    executed: &dyn Fn(Vec2) -> Vec2,
) -> (f64, Vec2) {
    let max = guidance.max_speed.max(0.0);
    let scored: Vec<(f64, Vec2)> = ESCAPE_SPEED_SHARES
        .iter()
        .flat_map(|share| {
            (0..ESCAPE_HEADINGS).map(move |k| {
                let a = std::f64::consts::TAU * k as f64 / ESCAPE_HEADINGS as f64;
                Vec2::new(a.cos(), a.sin()) * (max * share)
            })
        })
        .map(|c| (predicted_gap(obs, executed(c), dt), c))
        .collect();
    let nearest_clear = |allowed: &dyn Fn(&Vec2) -> bool| {
        scored
            .iter()
            .filter(|(gap, c)| *gap >= COLLISION_MARGIN && allowed(c))
            .min_by(|a, b| (a.1 - proposal).norm().total_cmp(&(b.1 - proposal).norm()))
            .copied()
    };
    let widest = || {
        scored.iter().copied().fold((f64::NEG_INFINITY, Vec2::zeros()), |b, c| if c.0 > b.0 { c } else { b })
    };
    nearest_clear(keeps_norm).or_else(|| nearest_clear(&|_| true)).unwrap_or_else(widest)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crowdsim::{HumanState, RobotState, Task};

    #[test]
    fn each_rule_is_stored_and_read_back_by_its_wire_name() {
        for rule in SafetyRule::ALL {
            assert_eq!(serde_json::to_value(rule).unwrap(), rule.as_str(), "the wire name is the stored one");
            assert_eq!(rule.as_str().parse::<SafetyRule>(), Ok(rule));
        }
        assert!("brake".parse::<SafetyRule>().unwrap_err().contains("brake"));
    }

    fn scene(humans: Vec<HumanState>) -> Observation {
        Observation {
            t: 0.0,
            robot: RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None },
            humans,
            user_id: None,
        }
    }

    fn human(px: f64, py: f64, vx: f64, vy: f64) -> HumanState {
        HumanState { id: 1, px, py, vx, vy, radius: 0.3 }
    }

    #[test]
    fn a_nan_proposal_becomes_a_stop() {
        let g = Guidance::default_for(Task::P2p);
        assert_eq!(limit(Vec2::new(f64::NAN, 0.0), &g), (Vec2::zeros(), SafetyRule::NonFinite));
    }

    #[test]
    fn a_fast_proposal_is_scaled_to_the_limit() {
        let mut g = Guidance::default_for(Task::P2p);
        g.max_speed = 0.5;
        let (v, rule) = limit(Vec2::new(3.0, 4.0), &g);
        assert_eq!(rule, SafetyRule::SpeedLimit);
        assert!(v.norm() <= 0.5 + 1e-12);
    }

    #[test]
    fn a_zero_speed_limit_stops_the_robot() {
        let mut g = Guidance::default_for(Task::P2p);
        g.max_speed = 0.0;
        assert_eq!(limit(Vec2::new(0.2, 0.0), &g).0, Vec2::zeros());
    }

    #[test]
    fn walking_into_a_pedestrian_falls_back_to_the_alternative_that_steps_aside() {
        let obs = scene(vec![human(0.8, 0.0, 0.0, 0.0)]);
        let g = Guidance::default_for(Task::P2p);
        let (v, rule) = filter(Vec2::new(1.0, 0.0), &[Vec2::new(0.0, 1.0)], &obs, &g, 0.25);
        assert_eq!(rule, SafetyRule::CollisionFallback);
        assert_eq!(v, Vec2::new(0.0, 1.0));
    }

    #[test]
    fn pedestrian_first_stops_before_a_close_pedestrian_ahead() {
        let obs = scene(vec![human(1.5, 0.0, 0.0, 0.0)]);
        let mut g = Guidance::default_for(Task::P2p);
        let (_, rule) = filter(Vec2::new(0.8, 0.0), &[], &obs, &g, 0.25);
        assert_eq!(rule, SafetyRule::None, "robot-first keeps going");
        g.norm = Norm::PedestrianFirst;
        assert_eq!(
            filter(Vec2::new(0.8, 0.0), &[], &obs, &g, 0.25),
            (Vec2::zeros(), SafetyRule::PedestrianFirst)
        );
    }

    #[test]
    fn pedestrian_first_does_not_stop_the_robot_in_front_of_a_pedestrian_walking_into_it() {
        // One pedestrian comes up from behind-left at 1 m/s (robots are invisible to the crowd), one
        // stands close ahead. Every way forward approaches the one ahead; stopping is being hit.
        let coming = HumanState { id: 2, ..human(0.0, -0.8, 0.0, 1.0) };
        let obs = scene(vec![human(1.2, 0.0, 0.0, 0.0), coming]);
        let mut g = Guidance::default_for(Task::P2p);
        g.norm = Norm::PedestrianFirst;
        let ahead = Vec2::new(1.0, 0.0);
        assert!(task::violates_pedestrian_first(&obs, ahead, &g));
        assert!(predicted_gap(&obs, Vec2::zeros(), 0.25) < 0.0, "a stop is hit");
        let (v, rule) = filter(Vec2::new(0.5, 0.0), &[ahead], &obs, &g, 0.25);
        assert_eq!(rule, SafetyRule::CollisionFallback);
        assert!(v.norm() > 0.0, "not a stop");
        assert!(predicted_gap(&obs, v, 0.25) >= COLLISION_MARGIN, "{v:?} clears both");
        // Of the velocities that clear them, one that does not advance on the pedestrian ahead.
        assert!(!task::violates_pedestrian_first(&obs, v, &g), "{v:?}");
    }

    #[test]
    fn when_every_proposal_and_the_stop_would_be_hit_the_robot_gets_out_of_the_way() {
        // A pedestrian comes up from behind at 1 m/s, 0.1 m from touching; the proposals creep
        // forward or stop, and each of them is hit within the step.
        let obs = scene(vec![human(-0.7, 0.0, 1.0, 0.0)]);
        let mut g = Guidance::default_for(Task::P2p);
        g.max_speed = 1.0;
        let (proposal, other) = (Vec2::new(0.2, 0.0), Vec2::new(0.1, 0.1));
        for p in [proposal, other, Vec2::zeros()] {
            assert!(predicted_gap(&obs, p, 0.25) < 0.0, "{p:?} is hit");
        }
        let (v, rule) = filter(proposal, &[other], &obs, &g, 0.25);
        assert_eq!(rule, SafetyRule::CollisionFallback);
        assert!(predicted_gap(&obs, v, 0.25) >= COLLISION_MARGIN, "{v:?} clears the pedestrian");
        assert!(v.norm() <= g.max_speed + 1e-12);
    }

    #[test]
    fn a_clear_path_goes_out_unchanged() {
        let obs = scene(vec![human(5.0, 5.0, 0.0, 0.0)]);
        let g = Guidance::default_for(Task::P2p);
        assert_eq!(filter(Vec2::new(0.5, 0.0), &[], &obs, &g, 0.25), (Vec2::new(0.5, 0.0), SafetyRule::None));
    }
}
