//! Policy features: the one place where an observation history and a guidance become the RLNM's input
//! tensors, and where the policy's output becomes a world velocity again. Training (through the
//! `crowdsim-py` binding) and the SALM server both call this module, so a model sees the same numbers
//! in both. It computes nothing else: no reward, no safety limit (the server's safety filter bounds
//! every velocity that leaves).
//!
//! # Layout (`FEATURE_SPEC` = "salm-rlnm-features/1")
//!
//! All tensors are flat, row-major `f32`, batch axis added by the caller.
//!
//! The frame: origin at the robot's position at the latest step, x axis toward the current navigation
//! target (`task::navigation_target`: the goal in P2P, the follow point behind the user in HF), or
//! the world x axis when there is no target. Every position and velocity below is rotated into it.
//!
//! * `human: [H, N_MAX, F_H]`. Step axis: 0 is the oldest of the last `H` observations, `H - 1` the
//!   latest. Human axis: the humans of the latest observation sorted by centre distance to the robot
//!   (ties by id), nearest first, at most `N_MAX`; the same human (by tracking id) keeps its column
//!   at every step. Per entry, for that human at that step, relative to the robot at that same step:
//!   `0 px, 1 py` (m), `2 vx, 3 vy` (the human's velocity, m/s), `4` centre distance, `5` surface gap
//!   (distance minus both radii), `6` radius, `7` 1 if this is the user, `8` gap minus the social
//!   distance fed in `guidance[0]` (negative = intrusion).
//! * `mask: [H, N_MAX]`: 1 where the entry above holds a human, 0 where it is padding (fewer humans,
//!   a human not seen at that step, or fewer than `H` observations so far). Padded entries are 0.
//! * `robot: [F_R]`: `0` distance to the target (m, 0 without one), `1 vx, 2 vy` the robot's velocity,
//!   `3` radius, `4` v_pref, `5` 1 when there is a target.
//! * `guidance: [F_G]`: `0` social distance (m), `1` speed limit (m/s), `2` 1 for pedestrian-first,
//!   `3` 1 for P2P, `4` 1 for HF, `5` follow distance (m).
//!
//! The action: `[ax, ay]` in `[-1, 1]`, in the same frame, scaled by `min(speed limit, v_pref)` and
//! clipped to that norm (`TargetFrame::decode`).
//!
//! Under `Conditioning::Fixed` (the NaviSTAR variant) the guidance is replaced by the paper's training
//! defaults before anything is computed (social distance 0.4, speed 1.0, robot first, follow 1.0):
//! such a policy keeps the task and the goal but cannot see preference feedback.

use std::collections::VecDeque;

use crate::geometry::Vec2;
use crate::guidance::{
    DEFAULT_FOLLOW_DISTANCE, DEFAULT_MAX_SPEED, DEFAULT_SOCIAL_DISTANCE, Guidance, GuidanceError, Norm, Task,
};
use crate::observation::Observation;
use crate::task;

/// Version of the layout above. Change it with any change to what a number means; models carry it.
pub const FEATURE_SPEC: &str = "salm-rlnm-features/1";
/// Observations per input (the current one and the `H - 1` before it).
pub const H: usize = 5;
/// Humans per step; farther ones are left out.
pub const N_MAX: usize = 12;
/// Numbers per human per step.
pub const F_H: usize = 9;
/// Numbers describing the robot.
pub const F_R: usize = 6;
/// Numbers describing the guidance.
pub const F_G: usize = 6;
/// Numbers in an action.
pub const ACTION_DIM: usize = 2;

/// Robot preferred speed when the caller does not know better (CrowdNav's 1 m/s).
pub const DEFAULT_V_PREF: f64 = 1.0;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeatureError {
    #[error("observation at t = {t}: {what} is not finite")]
    NonFiniteObservation { t: f64, what: &'static str },
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    #[error("no observation yet: push one before encoding")]
    Empty,
    #[error("invalid guidance: {0}")]
    Guidance(#[from] GuidanceError),
    #[error("output buffer `{name}` holds {got} numbers, the layout needs {want}")]
    BufferSize { name: &'static str, got: usize, want: usize },
}

/// Whether the policy sees the guidance (SA-RLNM) or fixed training defaults (NaviSTAR).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Conditioning {
    #[default]
    Guided,
    Fixed,
}

impl Conditioning {
    /// The guidance the policy is given (and, in training, rewarded against).
    pub fn apply(self, guidance: &Guidance) -> Guidance {
        match self {
            Conditioning::Guided => guidance.clone(),
            Conditioning::Fixed => Guidance {
                social_distance_m: DEFAULT_SOCIAL_DISTANCE,
                max_speed: DEFAULT_MAX_SPEED,
                norm: Norm::RobotFirst,
                follow_distance_m: DEFAULT_FOLLOW_DISTANCE,
                ..guidance.clone()
            },
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureConfig {
    /// The robot's preferred (maximum) speed, m/s; observations do not carry it.
    pub v_pref: f64,
    pub conditioning: Conditioning,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        Self { v_pref: DEFAULT_V_PREF, conditioning: Conditioning::Guided }
    }
}

/// The frame an input was computed in, kept to turn the policy's action back into a world velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetFrame {
    /// Unit x axis of the frame in world coordinates.
    pub axis: Vec2,
    /// Speed an action of norm 1 stands for, m/s.
    pub speed_scale: f64,
}

impl TargetFrame {
    fn to_local(self, v: Vec2) -> Vec2 {
        Vec2::new(v.dot(&self.axis), self.axis.x * v.y - self.axis.y * v.x)
    }

    fn to_world(self, v: Vec2) -> Vec2 {
        Vec2::new(self.axis.x * v.x - self.axis.y * v.y, self.axis.y * v.x + self.axis.x * v.y)
    }

    /// The world velocity (m/s) for a policy action. Components are clipped to `[-1, 1]` and the
    /// result to the speed scale, so no action asks for more than the active limit.
    pub fn decode(&self, action: [f32; ACTION_DIM]) -> Result<Vec2, FeatureError> {
        if !action.iter().all(|a| a.is_finite()) {
            return Err(FeatureError::NonFinite("policy action"));
        }
        let local = Vec2::new(action[0].clamp(-1.0, 1.0) as f64, action[1].clamp(-1.0, 1.0) as f64);
        let v = crate::geometry::clamp_norm(local * self.speed_scale, self.speed_scale);
        Ok(self.to_world(v))
    }

    /// The action that `decode` maps to `velocity` (up to clipping): for tests and demonstrations.
    pub fn encode(&self, velocity: Vec2) -> [f32; ACTION_DIM] {
        let local = self.to_local(velocity) / self.speed_scale.max(1e-9);
        [local.x as f32, local.y as f32]
    }
}

/// One policy input, owned.
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    pub human: Vec<f32>,
    pub mask: Vec<f32>,
    pub robot: Vec<f32>,
    pub guidance: Vec<f32>,
    pub frame: TargetFrame,
}

/// Where `FeatureHistory::encode_into` writes one input (slices of a batch, numpy arrays).
pub struct FeatureSlices<'a> {
    pub human: &'a mut [f32],
    pub mask: &'a mut [f32],
    pub robot: &'a mut [f32],
    pub guidance: &'a mut [f32],
}

/// The last `H` observations of an episode. The env binding and the server push every observation
/// here and encode from it, so both build histories the same way.
#[derive(Debug, Clone)]
pub struct FeatureHistory {
    config: FeatureConfig,
    steps: VecDeque<Observation>,
}

fn check_observation(obs: &Observation) -> Result<(), FeatureError> {
    let bad = |what| Err(FeatureError::NonFiniteObservation { t: obs.t, what });
    if !obs.t.is_finite() {
        return bad("t");
    }
    let r = &obs.robot;
    if ![r.px, r.py, r.vx, r.vy, r.radius].iter().all(|v| v.is_finite()) {
        return bad("the robot state");
    }
    if !obs.humans.iter().all(|h| [h.px, h.py, h.vx, h.vy, h.radius].iter().all(|v| v.is_finite())) {
        return bad("a human state");
    }
    Ok(())
}

fn check_len(name: &'static str, got: usize, want: usize) -> Result<(), FeatureError> {
    if got == want { Ok(()) } else { Err(FeatureError::BufferSize { name, got, want }) }
}

impl FeatureHistory {
    pub fn new(config: FeatureConfig) -> Self {
        Self { config, steps: VecDeque::with_capacity(H) }
    }

    pub fn config(&self) -> FeatureConfig {
        self.config
    }

    /// Forget the episode (a new one starts).
    pub fn clear(&mut self) {
        self.steps.clear();
    }

    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// Adds the newest observation, dropping the oldest beyond `H`. A non-finite one is refused and
    /// the history stays as it was.
    pub fn push(&mut self, obs: &Observation) -> Result<(), FeatureError> {
        check_observation(obs)?;
        if self.steps.len() == H {
            self.steps.pop_front();
        }
        self.steps.push_back(obs.clone());
        Ok(())
    }

    /// The policy input for the history under `guidance`, freshly allocated.
    pub fn encode(&self, guidance: &Guidance) -> Result<Features, FeatureError> {
        let mut human = vec![0.0; H * N_MAX * F_H];
        let mut mask = vec![0.0; H * N_MAX];
        let mut robot = vec![0.0; F_R];
        let mut g = vec![0.0; F_G];
        let frame = self.encode_into(
            guidance,
            FeatureSlices { human: &mut human, mask: &mut mask, robot: &mut robot, guidance: &mut g },
        )?;
        Ok(Features { human, mask, robot, guidance: g, frame })
    }

    /// Writes the policy input into `out` (every element, padding included) and returns its frame.
    /// On error `out` may be partly written and must not be used.
    pub fn encode_into(
        &self,
        guidance: &Guidance,
        out: FeatureSlices<'_>,
    ) -> Result<TargetFrame, FeatureError> {
        check_len("human", out.human.len(), H * N_MAX * F_H)?;
        check_len("mask", out.mask.len(), H * N_MAX)?;
        check_len("robot", out.robot.len(), F_R)?;
        check_len("guidance", out.guidance.len(), F_G)?;
        guidance.validate()?;
        if !(self.config.v_pref.is_finite() && self.config.v_pref >= 0.0) {
            return Err(FeatureError::NonFinite("v_pref"));
        }
        let latest = self.steps.back().ok_or(FeatureError::Empty)?;
        let g = self.config.conditioning.apply(guidance);
        let robot_pos = latest.robot.position();
        let target = task::navigation_target(latest, &g);
        let to_target = target.map(|t| t - robot_pos);
        let axis = match to_target {
            Some(d) if d.norm() > 1e-6 => d / d.norm(),
            _ => Vec2::new(1.0, 0.0),
        };
        let frame = TargetFrame { axis, speed_scale: g.max_speed.min(self.config.v_pref) };
        let user = latest.user_id.or(g.user_id);

        // Columns: the latest step's humans, nearest first.
        let mut order: Vec<(f64, u32)> =
            latest.humans.iter().map(|h| ((h.position() - robot_pos).norm(), h.id)).collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        order.truncate(N_MAX);

        out.human.fill(0.0);
        out.mask.fill(0.0);
        let first_slot = H - self.steps.len();
        for (k, obs) in self.steps.iter().enumerate() {
            let slot = first_slot + k;
            let rp = obs.robot.position();
            for (col, &(_, id)) in order.iter().enumerate() {
                let Some(h) = obs.humans.iter().find(|h| h.id == id) else { continue };
                let rel = frame.to_local(h.position() - rp);
                let vel = frame.to_local(h.velocity());
                let dist = rel.norm();
                let gap = dist - h.radius - obs.robot.radius;
                let is_user = if Some(id) == user { 1.0 } else { 0.0 };
                let row =
                    [rel.x, rel.y, vel.x, vel.y, dist, gap, h.radius, is_user, gap - g.social_distance_m];
                let at = (slot * N_MAX + col) * F_H;
                for (dst, v) in out.human[at..at + F_H].iter_mut().zip(row) {
                    *dst = v as f32;
                }
                out.mask[slot * N_MAX + col] = 1.0;
            }
        }

        let rv = frame.to_local(latest.robot.velocity());
        let robot = [
            to_target.map_or(0.0, |d| d.norm()),
            rv.x,
            rv.y,
            latest.robot.radius,
            self.config.v_pref,
            if target.is_some() { 1.0 } else { 0.0 },
        ];
        let guid = [
            g.social_distance_m,
            g.max_speed,
            if g.norm == Norm::PedestrianFirst { 1.0 } else { 0.0 },
            if g.task == Task::P2p { 1.0 } else { 0.0 },
            if g.task == Task::Hf { 1.0 } else { 0.0 },
            g.follow_distance_m,
        ];
        for (dst, v) in out.robot.iter_mut().zip(robot) {
            *dst = v as f32;
        }
        for (dst, v) in out.guidance.iter_mut().zip(guid) {
            *dst = v as f32;
        }
        // f64 -> f32 can overflow for absurd (yet finite) coordinates: refuse rather than pass inf on.
        let all_finite = |s: &[f32]| s.iter().all(|v| v.is_finite());
        if !(all_finite(out.human) && all_finite(out.robot) && all_finite(out.guidance)) {
            return Err(FeatureError::NonFinite("an encoded feature"));
        }
        Ok(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::guidance::Point;
    use crate::observation::{HumanState, RobotState};

    fn human(id: u32, px: f64, py: f64, vx: f64, vy: f64) -> HumanState {
        HumanState { id, px, py, vx, vy, radius: 0.3 }
    }

    fn obs(t: f64, robot: (f64, f64), humans: Vec<HumanState>) -> Observation {
        Observation {
            t,
            robot: RobotState { px: robot.0, py: robot.1, vx: 0.0, vy: 0.5, radius: 0.3, theta: None },
            humans,
            user_id: None,
        }
    }

    fn p2p_goal(x: f64, y: f64) -> Guidance {
        let mut g = Guidance::default_for(Task::P2p);
        g.goal = Some(Point::new(x, y));
        g
    }

    fn at(f: &Features, slot: usize, col: usize, k: usize) -> f32 {
        f.human[(slot * N_MAX + col) * F_H + k]
    }

    #[test]
    fn the_frame_points_at_the_goal() {
        // Goal straight up from the robot: world +y becomes local +x, world +x becomes local -y.
        let mut hist = FeatureHistory::new(FeatureConfig::default());
        hist.push(&obs(0.0, (1.0, 1.0), vec![human(0, 3.0, 1.0, 0.0, 1.0)])).unwrap();
        let f = hist.encode(&p2p_goal(1.0, 5.0)).unwrap();
        assert!((at(&f, H - 1, 0, 0) - 0.0).abs() < 1e-6);
        assert!((at(&f, H - 1, 0, 1) + 2.0).abs() < 1e-6);
        assert!((at(&f, H - 1, 0, 2) - 1.0).abs() < 1e-6, "walking toward +y is walking toward the goal");
        assert!((f.robot[0] - 4.0).abs() < 1e-6);
        assert!((f.robot[1] - 0.5).abs() < 1e-6 && f.robot[2].abs() < 1e-6);
        assert!((at(&f, H - 1, 0, 5) - 1.4).abs() < 1e-6);
        assert!((at(&f, H - 1, 0, 8) - 1.0).abs() < 1e-6, "gap 1.4 minus social distance 0.4");
    }

    #[test]
    fn humans_are_sorted_by_distance_padded_and_masked() {
        let mut hist = FeatureHistory::new(FeatureConfig::default());
        let humans = vec![human(3, 5.0, 0.0, 0.0, 0.0), human(9, 2.0, 0.0, 0.0, 0.0)];
        hist.push(&obs(0.0, (0.0, 0.0), humans)).unwrap();
        let f = hist.encode(&p2p_goal(10.0, 0.0)).unwrap();
        assert_eq!(at(&f, H - 1, 0, 0), 2.0);
        assert_eq!(at(&f, H - 1, 1, 0), 5.0);
        assert_eq!(f.mask[(H - 1) * N_MAX], 1.0);
        assert_eq!(f.mask[(H - 1) * N_MAX + 1], 1.0);
        assert_eq!(f.mask[(H - 1) * N_MAX + 2], 0.0);
        // Earlier slots have no observation yet.
        assert!(f.mask[..(H - 1) * N_MAX].iter().all(|m| *m == 0.0));
        assert!(f.human[..(H - 1) * N_MAX * F_H].iter().all(|v| *v == 0.0));
    }

    #[test]
    fn an_empty_scene_is_all_padding_and_people_who_left_view_leave_no_trace() {
        // Nobody in view: every mask entry 0, every human entry 0, the robot's features as usual.
        let mut hist = FeatureHistory::new(FeatureConfig::default());
        hist.push(&obs(0.0, (0.0, 0.0), vec![])).unwrap();
        let mut f = hist.encode(&p2p_goal(4.0, 0.0)).unwrap();
        assert!(f.mask.iter().all(|m| *m == 0.0) && f.human.iter().all(|v| *v == 0.0));
        assert!((f.robot[0] - 4.0).abs() < 1e-6 && f.robot.iter().chain(&f.guidance).all(|v| v.is_finite()));
        assert_eq!(f.frame.axis, Vec2::new(1.0, 0.0));
        // Written into a buffer that held someone before: overwritten to padding as well.
        let mut crowded = FeatureHistory::new(FeatureConfig::default());
        crowded.push(&obs(0.0, (0.0, 0.0), vec![human(1, 2.0, 0.0, 0.0, 0.0)])).unwrap();
        let before = crowded.encode(&p2p_goal(4.0, 0.0)).unwrap();
        assert_eq!(before.mask[(H - 1) * N_MAX], 1.0);
        let (mut human_buf, mut mask_buf) = (before.human.clone(), before.mask.clone());
        hist.encode_into(
            &p2p_goal(4.0, 0.0),
            FeatureSlices {
                human: &mut human_buf,
                mask: &mut mask_buf,
                robot: &mut f.robot,
                guidance: &mut f.guidance,
            },
        )
        .unwrap();
        assert_eq!((human_buf, mask_buf), (f.human.clone(), f.mask.clone()));
        // Someone seen earlier who is out of view now is not in the columns at all.
        crowded.push(&obs(0.25, (0.25, 0.0), vec![])).unwrap();
        let after = crowded.encode(&p2p_goal(4.0, 0.0)).unwrap();
        assert!(after.mask.iter().all(|m| *m == 0.0) && after.human.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn only_the_nearest_n_max_humans_are_kept() {
        let mut hist = FeatureHistory::new(FeatureConfig::default());
        let humans: Vec<_> = (0..20).map(|i| human(i, 1.0 + i as f64, 0.0, 0.0, 0.0)).collect();
        hist.push(&obs(0.0, (0.0, 0.0), humans)).unwrap();
        let f = hist.encode(&p2p_goal(0.0, -10.0)).unwrap();
        let last = (H - 1) * N_MAX;
        assert!(f.mask[last..last + N_MAX].iter().all(|m| *m == 1.0));
        let farthest = at(&f, H - 1, N_MAX - 1, 4);
        assert!((farthest - N_MAX as f32).abs() < 1e-5);
    }

    #[test]
    fn a_human_keeps_its_column_over_the_history_and_the_ring_keeps_h_steps() {
        let mut hist = FeatureHistory::new(FeatureConfig::default());
        for k in 0..(H + 2) {
            let x = 4.0 - k as f64 * 0.5;
            let humans = if k == H {
                vec![human(1, x, 0.0, -2.0, 0.0)]
            } else {
                vec![human(1, x, 0.0, -2.0, 0.0), human(2, 1.5, 0.0, 0.0, 0.0)]
            };
            hist.push(&obs(k as f64 * 0.25, (0.0, 0.0), humans)).unwrap();
        }
        assert_eq!(hist.len(), H);
        let f = hist.encode(&p2p_goal(10.0, 0.0)).unwrap();
        // At the latest step human 1 (x = 1.0) is nearer than human 2 (x = 1.5).
        assert_eq!(at(&f, H - 1, 0, 0), 1.0);
        assert_eq!(at(&f, H - 1, 1, 0), 1.5);
        // Human 1's column walks toward the robot over the steps kept (k = 2..=6).
        for slot in 0..H {
            let x = 4.0 - (slot + 2) as f32 * 0.5;
            assert_eq!(at(&f, slot, 0, 0), x);
        }
        // Human 2 was missing at k = H (slot H - 2): masked there only.
        assert_eq!(f.mask[(H - 2) * N_MAX + 1], 0.0);
        assert_eq!(f.mask[(H - 3) * N_MAX + 1], 1.0);
    }

    #[test]
    fn the_user_is_flagged_and_hf_points_at_the_follow_point() {
        let mut hist = FeatureHistory::new(FeatureConfig::default());
        let mut o = obs(0.0, (0.0, 0.0), vec![human(4, 0.0, 3.0, 0.0, 1.0), human(5, 1.0, 0.0, 0.0, 0.0)]);
        o.user_id = Some(4);
        hist.push(&o).unwrap();
        let mut g = Guidance::default_for(Task::Hf);
        g.user_id = Some(4);
        let f = hist.encode(&g).unwrap();
        // Follow point is 1 m behind the user: (0, 2), straight up.
        assert!((f.robot[0] - 2.0).abs() < 1e-6);
        assert_eq!(at(&f, H - 1, 0, 7), 0.0);
        assert_eq!(at(&f, H - 1, 1, 7), 1.0);
        assert_eq!(&f.guidance[3..5], &[0.0, 1.0]);
    }

    #[test]
    fn fixed_conditioning_hides_preferences() {
        let mut g = p2p_goal(5.0, 0.0);
        g.social_distance_m = 1.5;
        g.max_speed = 0.5;
        g.norm = Norm::PedestrianFirst;
        let mut guided = FeatureHistory::new(FeatureConfig::default());
        let mut fixed =
            FeatureHistory::new(FeatureConfig { conditioning: Conditioning::Fixed, ..Default::default() });
        let o = obs(0.0, (0.0, 0.0), vec![human(0, 2.0, 0.0, 0.0, 0.0)]);
        guided.push(&o).unwrap();
        fixed.push(&o).unwrap();
        let a = guided.encode(&g).unwrap();
        let b = fixed.encode(&g).unwrap();
        assert_eq!(&a.guidance[..3], &[1.5, 0.5, 1.0]);
        assert_eq!(&b.guidance[..3], &[0.4, 1.0, 0.0]);
        assert_eq!(a.frame.speed_scale, 0.5);
        assert_eq!(b.frame.speed_scale, 1.0);
    }

    #[test]
    fn non_finite_observations_are_refused_and_not_kept() {
        let mut hist = FeatureHistory::new(FeatureConfig::default());
        hist.push(&obs(0.0, (0.0, 0.0), vec![])).unwrap();
        let bad = obs(0.25, (0.0, 0.0), vec![human(0, f64::NAN, 0.0, 0.0, 0.0)]);
        assert!(matches!(hist.push(&bad), Err(FeatureError::NonFiniteObservation { .. })));
        let bad_robot = obs(0.25, (f64::INFINITY, 0.0), vec![]);
        assert!(hist.push(&bad_robot).is_err());
        assert_eq!(hist.len(), 1);
    }

    #[test]
    fn encoding_refuses_an_empty_history_overflowing_values_and_wrong_buffers() {
        let hist = FeatureHistory::new(FeatureConfig::default());
        assert_eq!(hist.encode(&p2p_goal(1.0, 0.0)).unwrap_err(), FeatureError::Empty);
        let mut hist = FeatureHistory::new(FeatureConfig::default());
        hist.push(&obs(0.0, (0.0, 0.0), vec![human(0, 1e300, 0.0, 0.0, 0.0)])).unwrap();
        assert_eq!(
            hist.encode(&p2p_goal(1.0, 0.0)).unwrap_err(),
            FeatureError::NonFinite("an encoded feature")
        );
        let mut small = [0.0f32; 3];
        let (mut m, mut r, mut g) = ([0.0; H * N_MAX], [0.0; F_R], [0.0; F_G]);
        let out = FeatureSlices { human: &mut small, mask: &mut m, robot: &mut r, guidance: &mut g };
        assert!(matches!(hist.encode_into(&p2p_goal(1.0, 0.0), out), Err(FeatureError::BufferSize { .. })));
    }

    #[test]
    fn actions_decode_in_the_target_frame_within_the_speed_limit() {
        let mut hist = FeatureHistory::new(FeatureConfig::default());
        hist.push(&obs(0.0, (0.0, 0.0), vec![])).unwrap();
        let mut g = p2p_goal(0.0, 3.0);
        g.max_speed = 0.6;
        let f = hist.encode(&g).unwrap();
        let v = f.frame.decode([1.0, 0.0]).unwrap();
        assert!((v - Vec2::new(0.0, 0.6)).norm() < 1e-6, "forward is toward the goal, at the limit");
        let v = f.frame.decode([5.0, 5.0]).unwrap();
        assert!(v.norm() <= 0.6 + 1e-9);
        assert!(f.frame.decode([f32::NAN, 0.0]).is_err());
        let back = f.frame.encode(Vec2::new(0.3, 0.0));
        assert!((f.frame.decode(back).unwrap() - Vec2::new(0.3, 0.0)).norm() < 1e-6);
    }
}
