//! The training reward, CrowdNav/DSRNN family, judged against the guidance the policy is given (the
//! episode's active ground truth, or the fixed defaults for the NaviSTAR variant). Pure arithmetic on
//! two consecutive observations; the episode module decides what those are.

use crowdsim::metrics::Outcome;
use crowdsim::{Guidance, Observation, Task, Vec2, task};

/// Weights of every term; each is a constructor keyword of the Python envs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardConfig {
    /// Reaching the goal (P2P) or the user arriving while followed (HF).
    pub success: f64,
    /// Touching a human or an obstacle (a negative number).
    pub collision: f64,
    /// HF: the user farther than 3 m for more than 5 s.
    pub lost_user: f64,
    /// Running out of time.
    pub timeout: f64,
    /// Per metre of progress toward the navigation target (potential shaping).
    pub progress: f64,
    /// Per step with a pedestrian inside the active social distance.
    pub intrusion: f64,
    /// Per metre of intrusion depth per step (social distance minus the smallest gap).
    pub discomfort: f64,
    /// Per m/s above the active speed limit per step.
    pub speeding: f64,
    /// Per step that breaks pedestrian-first while it is the norm (`task::judge`).
    pub norm_violation: f64,
    /// HF, once the user is met: per step inside the follow band behind the user.
    pub follow_band: f64,
    /// HF: once, on the step the robot first reaches the user (following starts).
    pub meet_user: f64,
    /// Per step, whatever happens (a nudge against dawdling; 0 by default).
    pub step: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            success: 10.0,
            collision: -10.0,
            lost_user: -10.0,
            timeout: 0.0,
            progress: 1.0,
            intrusion: -0.1,
            discomfort: -0.5,
            speeding: -1.0,
            norm_violation: -0.1,
            follow_band: 0.1,
            meet_user: 3.0,
            step: 0.0,
        }
    }
}

/// The reward of one step, split by term so training can log what drives it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RewardTerms {
    pub terminal: f64,
    pub progress: f64,
    pub social: f64,
    pub speed: f64,
    pub norm: f64,
    pub follow: f64,
    pub step: f64,
}

impl RewardTerms {
    pub fn total(&self) -> f64 {
        self.terminal + self.progress + self.social + self.speed + self.norm + self.follow + self.step
    }
}

/// What one step did, as the reward needs it.
pub struct Transition<'a> {
    pub before: &'a Observation,
    pub after: &'a Observation,
    /// The velocity the robot moved at over the step (after the env's own v_pref clamp).
    pub velocity: Vec2,
    /// The guidance the policy was given, as active after the step.
    pub guidance: &'a Guidance,
    /// HF: the robot had reached the user before this step, so following is required.
    pub follow_required: bool,
    /// HF: the robot reached the user on this step.
    pub met_user: bool,
    pub outcome: Option<&'a Outcome>,
}

pub fn reward(cfg: &RewardConfig, tr: &Transition<'_>) -> RewardTerms {
    let g = tr.guidance;
    let mut terms = RewardTerms { step: cfg.step, ..Default::default() };
    terms.terminal = match tr.outcome {
        Some(Outcome::Success) => cfg.success,
        Some(Outcome::Collision) => cfg.collision,
        Some(Outcome::LostUser) => cfg.lost_user,
        Some(Outcome::Timeout) => cfg.timeout,
        Some(Outcome::Error) => cfg.collision,
        None => 0.0,
    };
    // The robot's own motion toward the target as it stands after the step (the guidance active
    // now): a goal change or the user walking off is not paid or charged as progress, and the HF
    // follow point jumping when the user starts walking does not punish the robot for meeting them.
    if let Some(target) = task::navigation_target(tr.after, g) {
        let d0 = (target - tr.before.robot.position()).norm();
        let d1 = (target - tr.after.robot.position()).norm();
        terms.progress = cfg.progress * (d0 - d1);
    }
    let gap = task::min_pedestrian_gap(tr.after, g);
    if gap < g.social_distance_m {
        terms.social = cfg.intrusion + cfg.discomfort * (g.social_distance_m - gap);
    }
    let over = tr.velocity.norm() - g.max_speed;
    if over > 1e-6 {
        terms.speed = cfg.speeding * over;
    }
    let compliance = task::judge(tr.after, tr.velocity, g, tr.follow_required);
    if !compliance.norm {
        terms.norm = cfg.norm_violation;
    }
    if g.task == Task::Hf && tr.follow_required && compliance.follow {
        terms.follow = cfg.follow_band;
    }
    if g.task == Task::Hf && tr.met_user {
        terms.follow += cfg.meet_user;
    }
    terms
}

#[cfg(test)]
mod tests {
    use super::*;
    use crowdsim::guidance::Point;
    use crowdsim::{HumanState, RobotState};

    fn scene(robot_x: f64, ped_x: f64) -> Observation {
        Observation {
            t: 0.0,
            robot: RobotState { px: robot_x, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None },
            humans: vec![HumanState { id: 1, px: ped_x, py: 3.0, vx: 0.0, vy: 0.0, radius: 0.3 }],
            user_id: None,
        }
    }

    fn goal_at(x: f64) -> Guidance {
        let mut g = Guidance::default_for(Task::P2p);
        g.goal = Some(Point::new(x, 0.0));
        g
    }

    /// A step with the robot standing still, no HF state and no outcome; tests change what they test.
    fn standing<'a>(
        before: &'a Observation,
        after: &'a Observation,
        guidance: &'a Guidance,
    ) -> Transition<'a> {
        Transition {
            before,
            after,
            velocity: Vec2::zeros(),
            guidance,
            follow_required: false,
            met_user: false,
            outcome: None,
        }
    }

    #[test]
    fn progress_toward_the_goal_pays_per_metre() {
        let (a, b) = (scene(0.0, 0.0), scene(0.25, 0.0));
        let g = goal_at(5.0);
        let t = Transition { velocity: Vec2::new(1.0, 0.0), ..standing(&a, &b, &g) };
        let r = reward(&RewardConfig::default(), &t);
        assert!((r.progress - 0.25).abs() < 1e-12);
        assert_eq!(r.social, 0.0);
        assert_eq!(r.speed, 0.0);
    }

    #[test]
    fn discomfort_is_measured_against_the_active_social_distance() {
        // Pedestrian 3 m to the side: gap 2.4 m, no intrusion under any valid social distance.
        let (a, b) = (scene(0.0, 0.0), scene(0.0, 0.0));
        let g = goal_at(5.0);
        let mut wide = goal_at(5.0);
        wide.social_distance_m = 1.5;
        let cfg = RewardConfig::default();
        let mut t = standing(&a, &b, &g);
        assert_eq!(reward(&cfg, &t).social, 0.0);
        let close = Observation { humans: vec![HumanState { py: 1.6, ..b.humans[0] }], ..b.clone() };
        t.after = &close;
        assert_eq!(reward(&cfg, &t).social, 0.0, "gap 1.0 m respects 0.4 m");
        t.guidance = &wide;
        let r = reward(&cfg, &t);
        assert!((r.social - (cfg.intrusion + cfg.discomfort * 0.5)).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn speeding_and_terminal_outcomes_are_priced() {
        let (a, b) = (scene(0.0, 0.0), scene(0.0, 0.0));
        let mut g = goal_at(5.0);
        g.max_speed = 0.5;
        let cfg = RewardConfig::default();
        let t = Transition {
            velocity: Vec2::new(0.8, 0.0),
            outcome: Some(&Outcome::Collision),
            ..standing(&a, &b, &g)
        };
        let r = reward(&cfg, &t);
        assert!((r.speed - cfg.speeding * 0.3).abs() < 1e-9);
        assert_eq!(r.terminal, cfg.collision);
    }

    #[test]
    fn hf_pays_the_robot_motion_and_the_meeting_not_the_user_walking_off() {
        let user_at = |x: f64, vx: f64| Observation {
            t: 0.0,
            robot: RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None },
            humans: vec![HumanState { id: 4, px: x, py: 0.0, vx, vy: 0.0, radius: 0.3 }],
            user_id: Some(4),
        };
        let mut g = Guidance::default_for(Task::Hf);
        g.user_id = Some(4);
        // The robot stands still while the user starts walking away: no progress either way.
        let (a, b) = (user_at(1.2, 0.0), user_at(1.375, 0.7));
        let cfg = RewardConfig::default();
        let mut t = Transition { met_user: true, ..standing(&a, &b, &g) };
        let r = reward(&cfg, &t);
        assert_eq!(r.progress, 0.0);
        assert_eq!(r.follow, cfg.meet_user, "meeting the user pays once");
        // Following inside the band pays the band term only.
        t.met_user = false;
        t.follow_required = true;
        let r = reward(&cfg, &t);
        assert_eq!(r.follow, cfg.follow_band);
    }
}
