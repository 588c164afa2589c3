//! The crowd environment: one episode of a task in a scenario, stepped by a robot velocity.
//!
//! Per step: the robot's command (clamped to its v_pref) and every human's ORCA velocity are computed
//! from the same snapshot; collisions are checked continuously over the step (swept distance, as
//! CrowdNav does); everyone moves; then the task rules (success, timeout, lost user) and the language
//! events run. A unicycle robot (`[robot] kinematics = "unicycle"`) has a heading: it takes a twist
//! (`drive`), or a world-frame velocity that it tracks as its base would (`step`), and by
//! CrowdNav's rule turns first, then moves along its new heading. The env keeps the ground-truth guidance and judges every step against it; methods only
//! ever see observations and utterance text. Same scenario + task + seed gives the same episode.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::crowd::{self, PlacementError};
use crate::geometry::{self, Vec2, clamp_norm, closest_approach};
use crate::guidance::{Field, Guidance, Point, Task};
use crate::kinematics::{self, Drive, Kinematics, Twist};
use crate::language::{self, LanguageContext, Utterance};
use crate::metrics::{self, EpisodeMetrics, EpisodeSummaryInput, FeedbackRecord, Outcome, StepRecord};
use crate::observation::{HumanState, Observation, RobotState};
use crate::orca::{ObstacleError, Obstacles, OrcaAgent, OrcaParams, OrcaScratch, compute_velocity};
use crate::scenario::{CollisionCheck, RequestKind, Scenario};
use crate::task::{self, FOLLOW_BAND_HALF_WIDTH};

/// HF: the user walks at most this share of the robot's active speed limit (their own v_pref
/// otherwise), so a robot told to slow down can still keep up.
pub const USER_PACE_SHARE: f64 = 0.9;
/// HF: the user is lost when farther than this (centre distance, metres) ...
pub const LOST_DISTANCE: f64 = 3.0;
/// ... for longer than this (seconds).
pub const LOST_TIME: f64 = 5.0;
/// Humans plan with their radius plus this margin (metres), as CrowdNav does with RVO2, so ORCA's
/// discrete-time overlap never makes two true discs touch.
pub const ORCA_PLANNING_MARGIN: f64 = 0.01;

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    Placement(#[from] PlacementError),
    #[error("scenario obstacles: {0}")]
    Obstacles(#[from] ObstacleError),
    #[error(
        "the {0} task needs a user and this scenario has none (`[user] present = false`, or an explicit scene without `[user] human`)"
    )]
    NoUser(Task),
}

/// One agent's state at one instant, for trajectories.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentFrame {
    pub position: Vec2,
    pub velocity: Vec2,
}

/// Everyone's state after a step (index 0 of `Env::frames` is the initial state).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub t: f64,
    pub robot: AgentFrame,
    pub humans: Vec<AgentFrame>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentKind {
    Robot,
    Human,
    User,
}

#[derive(Debug, Clone)]
struct Human {
    position: Vec2,
    velocity: Vec2,
    goal: Vec2,
    radius: f64,
    v_pref: f64,
}

/// What a step reports.
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// Set once the episode is over.
    pub done: Option<Outcome>,
    /// The mid-task feedback fired on this step; its utterance waits in `take_utterances`.
    pub feedback_fired: bool,
}

pub struct Env {
    scenario: Scenario,
    task: Task,
    seed: u64,
    dt: f64,
    rng: ChaCha8Rng,
    t: f64,
    robot_position: Vec2,
    robot_velocity: Vec2,
    /// The robot's kinematics; a unicycle's heading (radians) and the twist it last drove.
    kinematics: Kinematics,
    robot_heading: f64,
    robot_twist: Twist,
    robot_start: Vec2,
    /// The robot's goal when the scene fixes it (new pedestrian goals keep clear of it).
    robot_goal: Option<Vec2>,
    humans: Vec<Human>,
    user: Option<usize>,
    user_start: Vec2,
    landmarks: BTreeMap<String, Point>,
    obstacle_polygons: Vec<Vec<Vec2>>,
    obstacles: Obstacles,
    params: OrcaParams,
    /// Added to every radius in the humans' ORCA planning (`orca.safety_space`).
    safety_space: f64,
    scratch: OrcaScratch,
    neighbors: Vec<OrcaAgent>,
    next_velocities: Vec<Vec2>,
    truth: Guidance,
    request: Utterance,
    planned_feedback: Option<Utterance>,
    feedback: Option<FeedbackRecord>,
    pending: Vec<Utterance>,
    initial_goal_distance: f64,
    /// When a feedback changed the goal or the speed limit: (time, robot position, user position).
    /// The straight-line time restarts from there.
    replanned: Option<(f64, Vec2, Option<Vec2>)>,
    user_met: bool,
    far_since: Option<f64>,
    outcome: Option<Outcome>,
    error: Option<String>,
    records: Vec<StepRecord>,
    path_length: f64,
    recording: bool,
    frames: Vec<Frame>,
}

impl Env {
    pub fn new(scenario: &Scenario, task: Task, seed: u64) -> Result<Self, EnvError> {
        let mut crowd_rng = ChaCha8Rng::seed_from_u64(seed);
        crowd_rng.set_stream(1);
        let mut language_rng = ChaCha8Rng::seed_from_u64(seed);
        language_rng.set_stream(2);
        let placement = crowd::place(scenario, task == Task::Hf, &mut crowd_rng)?;
        if task == Task::Hf && placement.user_index.is_none() {
            return Err(EnvError::NoUser(task));
        }
        let humans = humans_at_start(&placement);
        let user = placement.user_index;
        let user_start = user.map(|u| humans[u].position).unwrap_or_default();
        let landmarks = scenario.landmark_points();
        let obstacle_polygons = scenario.obstacle_polygons();
        let obstacles = Obstacles::new(&obstacle_polygons)?;
        let (params, safety_space) = orca_settings(scenario);
        let robot_start = placement.robot_start;
        let ctx = LanguageContext {
            task,
            user_id: user.unwrap_or(0) as u32,
            landmarks: &landmarks,
            arena_half_width: scenario.arena_half_width(),
            robot_position: Point::from(robot_start),
            goal: placement.robot_goal.map(Point::from),
        };
        let request = opening_request(&mut language_rng, &ctx, scenario.request_kind(), user);
        let truth = request.truth.clone();
        let planned_feedback = language_rng
            .random_bool(scenario.language.feedback_probability)
            .then(|| language::feedback(&mut language_rng, &ctx, &truth));
        let initial_goal_distance = truth.goal_vec().map(|g| (g - robot_start).norm()).unwrap_or(0.0);
        // A unicycle starts facing its target: the goal, else the user (CrowdNav's robot faces its
        // goal across the circle).
        let facing = truth.goal_vec().or(user.map(|_| user_start)).map(|p| p - robot_start);
        let robot_heading = facing
            .filter(|d| d.norm() > 1e-9)
            .map(kinematics::heading_of)
            .unwrap_or(std::f64::consts::FRAC_PI_2);
        let mut env = Self {
            scenario: scenario.clone(),
            task,
            seed,
            dt: scenario.time_step,
            rng: crowd_rng,
            t: 0.0,
            robot_position: robot_start,
            robot_velocity: Vec2::zeros(),
            kinematics: scenario.robot.kinematics(),
            robot_heading,
            robot_twist: Twist::STOP,
            robot_start,
            robot_goal: placement.robot_goal,
            humans,
            user,
            user_start,
            landmarks,
            obstacle_polygons,
            obstacles,
            params,
            safety_space,
            scratch: OrcaScratch::default(),
            neighbors: Vec::new(),
            next_velocities: Vec::new(),
            truth,
            pending: vec![request.clone()],
            request,
            planned_feedback,
            feedback: None,
            initial_goal_distance,
            replanned: None,
            user_met: false,
            far_since: None,
            outcome: None,
            error: None,
            records: Vec::new(),
            path_length: 0.0,
            recording: true,
            frames: Vec::new(),
        };
        env.frames.push(env.frame());
        Ok(env)
    }

    /// Keep per-step frames for rendering and CSV (on by default; off for benchmarks and training).
    pub fn set_recording(&mut self, on: bool) {
        self.recording = on;
        if !on {
            self.frames.clear();
        }
    }

    pub fn task(&self) -> Task {
        self.task
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    pub fn time(&self) -> f64 {
        self.t
    }
    pub fn time_step(&self) -> f64 {
        self.dt
    }
    pub fn is_done(&self) -> bool {
        self.outcome.is_some()
    }
    pub fn outcome(&self) -> Option<&Outcome> {
        self.outcome.as_ref()
    }
    /// The ground-truth guidance now (for metrics and training; never shown to a method under test).
    pub fn truth(&self) -> &Guidance {
        &self.truth
    }
    pub fn landmarks(&self) -> &BTreeMap<String, Point> {
        &self.landmarks
    }
    pub fn user_id(&self) -> Option<u32> {
        self.user.map(|u| u as u32)
    }
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }
    /// One judged record per step taken (what the metrics are computed from).
    pub fn records(&self) -> &[StepRecord] {
        &self.records
    }
    pub fn obstacle_polygons(&self) -> &[Vec<Vec2>] {
        &self.obstacle_polygons
    }
    pub fn feedback(&self) -> Option<&FeedbackRecord> {
        self.feedback.as_ref()
    }
    pub fn request(&self) -> &Utterance {
        &self.request
    }
    pub fn user_destination(&self) -> Option<Vec2> {
        self.user.map(|u| self.humans[u].goal)
    }
    pub fn agent_kind(&self, human_index: usize) -> AgentKind {
        if Some(human_index) == self.user { AgentKind::User } else { AgentKind::Human }
    }
    pub fn arena_half_width(&self) -> f64 {
        self.scenario.arena_half_width()
    }
    /// The robot's kinematics and limits.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kinematics
    }
    /// A unicycle's heading, radians in (-pi, pi]; `None` for a holonomic robot.
    pub fn robot_heading(&self) -> Option<f64> {
        self.kinematics.is_unicycle().then_some(self.robot_heading)
    }

    /// Utterances not yet handed to the method: the request at the start, the feedback when it fires.
    pub fn take_utterances(&mut self) -> Vec<Utterance> {
        std::mem::take(&mut self.pending)
    }

    /// What the robot observes now.
    pub fn observation(&self) -> Observation {
        Observation {
            t: self.t,
            robot: RobotState {
                px: self.robot_position.x,
                py: self.robot_position.y,
                vx: self.robot_velocity.x,
                vy: self.robot_velocity.y,
                radius: self.scenario.robot.radius,
                theta: self.robot_heading(),
            },
            humans: self
                .humans
                .iter()
                .enumerate()
                .map(|(i, h)| HumanState {
                    id: i as u32,
                    px: h.position.x,
                    py: h.position.y,
                    vx: h.velocity.x,
                    vy: h.velocity.y,
                    radius: h.radius,
                })
                .collect(),
            user_id: self.user_id(),
        }
    }

    /// Ends the episode because the method failed (e.g. a non-finite command). Never a success.
    pub fn abort(&mut self, reason: impl Into<String>) {
        if self.outcome.is_none() {
            self.outcome = Some(Outcome::Error);
            self.error = Some(reason.into());
        }
    }

    /// Advances one time step with the robot commanded to `action` (m/s, world frame). A unicycle
    /// tracks it (`kinematics::track`, within its limits and its v_pref) and drives that twist.
    pub fn step(&mut self, action: Vec2) -> StepResult {
        if let Some(done) = &self.outcome {
            return StepResult { done: Some(done.clone()), feedback_fired: false };
        }
        if !geometry::is_finite(action) {
            self.abort(format!("the policy returned a non-finite velocity ({}, {})", action.x, action.y));
            return StepResult { done: self.outcome.clone(), feedback_fired: false };
        }
        match self.kinematics.kind {
            Drive::Holonomic => self.advance(clamp_norm(action, self.scenario.robot.v_pref)),
            Drive::Unicycle => {
                let (heading, previous, v_pref) =
                    (self.robot_heading, self.robot_twist, self.scenario.robot.v_pref);
                let twist = kinematics::track(action, heading, previous, v_pref, &self.kinematics, self.dt);
                self.drive(twist)
            }
        }
    }

    /// Advances one time step with the robot driving body-frame `twist`. A unicycle ignores
    /// `linear_y`, turns by `angular_z * dt` (at most its turn rate), then moves along its new
    /// heading at `linear_x` (at most its v_pref, either way); a holonomic robot moves at the twist
    /// seen in the world frame (its heading stays 0).
    pub fn drive(&mut self, twist: Twist) -> StepResult {
        if let Some(done) = &self.outcome {
            return StepResult { done: Some(done.clone()), feedback_fired: false };
        }
        if !twist.is_finite() {
            self.abort(format!("the policy returned a non-finite twist {twist:?}"));
            return StepResult { done: self.outcome.clone(), feedback_fired: false };
        }
        let v_pref = self.scenario.robot.v_pref;
        match self.kinematics.kind {
            Drive::Holonomic => {
                let v = kinematics::executed(twist, 0.0, Drive::Holonomic, self.dt);
                self.advance(clamp_norm(v, v_pref))
            }
            Drive::Unicycle => {
                let max_w = self.kinematics.max_angular_speed;
                let twist = Twist {
                    linear_x: twist.linear_x.clamp(-v_pref, v_pref),
                    linear_y: 0.0,
                    angular_z: twist.angular_z.clamp(-max_w, max_w),
                };
                let v = kinematics::executed(twist, self.robot_heading, Drive::Unicycle, self.dt);
                self.robot_heading = kinematics::wrap_angle(self.robot_heading + twist.angular_z * self.dt);
                self.robot_twist = twist;
                self.advance(v)
            }
        }
    }

    /// One step with the robot moving at world-frame `robot_v` (already within its limits).
    fn advance(&mut self, robot_v: Vec2) -> StepResult {
        let dt = self.dt;
        self.compute_human_velocities();

        let robot_radius = self.scenario.robot.radius;
        let robot_end = self.robot_position + robot_v * dt;
        let mut min_gap_all = f64::INFINITY;
        let mut collided = false;
        for (i, h) in self.humans.iter().enumerate() {
            let next = self.next_velocities[i];
            let d = match self.scenario.collision_check {
                CollisionCheck::Swept => closest_approach(self.robot_position, robot_v, h.position, next, dt),
                CollisionCheck::Crowdnav => {
                    closest_approach(self.robot_position, robot_v, h.position, h.velocity, dt)
                }
                CollisionCheck::Discrete => (robot_end - (h.position + next * dt)).norm(),
            };
            let gap = d - robot_radius - h.radius;
            min_gap_all = min_gap_all.min(gap);
            collided |= gap < 0.0;
        }
        collided |= self.obstacle_polygons.iter().any(|poly| {
            geometry::point_in_polygon(robot_end, poly)
                || (0..poly.len()).any(|k| {
                    let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
                    geometry::dist_segment_segment(self.robot_position, robot_end, a, b) < robot_radius
                })
        });

        self.robot_position = robot_end;
        self.robot_velocity = robot_v;
        self.path_length += robot_v.norm() * dt;
        for (h, v) in self.humans.iter_mut().zip(&self.next_velocities) {
            h.velocity = *v;
            h.position += *v * dt;
        }
        self.t += dt;
        self.retarget_humans();

        let after_feedback = self.feedback.is_some();
        let obs = self.observation();
        let follow_required = self.task == Task::Hf && self.user_met;
        let compliance = task::judge(&obs, robot_v, &self.truth, follow_required);
        let gap_ped = task::min_pedestrian_gap(&obs, &self.truth);
        self.records.push(StepRecord {
            t: self.t,
            vx: robot_v.x,
            vy: robot_v.y,
            min_gap_pedestrians: gap_ped,
            min_gap_all,
            intrusion: gap_ped < self.truth.social_distance_m,
            compliance,
            after_feedback,
            social_distance_m: self.truth.social_distance_m,
            max_speed: self.truth.max_speed,
            follow_distance_m: self.truth.follow_distance_m,
            follow_required,
        });

        self.outcome = if collided { Some(Outcome::Collision) } else { self.task_outcome() };
        let feedback_fired = self.outcome.is_none() && self.maybe_fire_feedback();
        if self.recording {
            let frame = self.frame();
            self.frames.push(frame);
        }
        StepResult { done: self.outcome.clone(), feedback_fired }
    }

    fn compute_human_velocities(&mut self) {
        let n = self.humans.len();
        let margin = ORCA_PLANNING_MARGIN + self.safety_space;
        self.next_velocities.clear();
        let hf_waiting = self.task == Task::Hf && !self.user_met;
        for i in 0..n {
            self.neighbors.clear();
            for (j, other) in self.humans.iter().enumerate() {
                if j != i {
                    self.neighbors.push(OrcaAgent {
                        position: other.position,
                        velocity: other.velocity,
                        pref_velocity: other.velocity,
                        radius: other.radius + margin,
                        max_speed: other.v_pref,
                    });
                }
            }
            if self.scenario.robot_visible {
                self.neighbors.push(OrcaAgent {
                    position: self.robot_position,
                    velocity: self.robot_velocity,
                    pref_velocity: self.robot_velocity,
                    radius: self.scenario.robot.radius + margin,
                    max_speed: self.scenario.robot.v_pref,
                });
            }
            let h = &self.humans[i];
            let is_user = Some(i) == self.user;
            let waiting = is_user && hf_waiting;
            // A user being followed walks no faster than the robot may go, as a person leading a
            // robot they told to slow down would.
            let speed = if is_user && self.task == Task::Hf {
                h.v_pref.min(USER_PACE_SHARE * self.truth.max_speed)
            } else {
                h.v_pref
            };
            let pref = if waiting { Vec2::zeros() } else { clamp_norm(h.goal - h.position, speed) };
            let me = OrcaAgent {
                position: h.position,
                velocity: h.velocity,
                pref_velocity: pref,
                radius: h.radius + margin,
                max_speed: speed,
            };
            let v = compute_velocity(
                &me,
                &self.neighbors,
                &self.obstacles,
                &self.params,
                self.dt,
                &mut self.scratch,
            );
            self.next_velocities.push(v);
        }
    }

    /// Generated crowds keep flowing: by default a pedestrian at their goal picks a new one; with
    /// `crowd.goal_changes`, NaviSTAR's random and on-arrival changes. The user and explicit
    /// scenarios' humans keep their goals.
    fn retarget_humans(&mut self) {
        let Some(crowd) = &self.scenario.crowd else { return };
        let Some(changes) = crowd.goal_changes else {
            for (i, h) in self.humans.iter_mut().enumerate() {
                if Some(i) != self.user && (h.position - h.goal).norm() < h.radius {
                    h.goal = crowd::next_goal(crowd, h.position, &mut self.rng);
                }
            }
            return;
        };
        let crowd = crowd.clone();
        let due = changes.every_s.is_some_and(|every| {
            let k = (self.t / every).round();
            k >= 1.0 && (k * every - self.t).abs() < 1e-9
        });
        if due {
            for i in 0..self.humans.len() {
                if Some(i) != self.user && self.rng.random::<f64>() < changes.chance {
                    self.change_goal(&crowd, i);
                }
            }
        }
        for i in 0..self.humans.len() {
            let h = &self.humans[i];
            if Some(i) != self.user
                && (h.position - h.goal).norm() < h.radius
                && self.rng.random::<f64>() < changes.on_arrival_chance
            {
                self.change_goal(&crowd, i);
            }
        }
    }

    /// Human `i` draws a new goal clear of the robot's start and scene goal and of everyone else's
    /// position and goal. (NaviSTAR keeps it clear of the robot's current position; the start is used
    /// here so that the crowd stays independent of the robot, the same for every method.)
    fn change_goal(&mut self, crowd: &crate::scenario::CrowdSpec, i: usize) {
        let robot_radius = self.scenario.robot.radius;
        let mut occupied = vec![crowd::Occupied { point: self.robot_start, radius: robot_radius }];
        occupied.extend(self.robot_goal.map(|g| crowd::Occupied { point: g, radius: robot_radius }));
        for (j, other) in self.humans.iter().enumerate() {
            if j != i {
                occupied.push(crowd::Occupied { point: other.position, radius: other.radius });
                occupied.push(crowd::Occupied { point: other.goal, radius: other.radius });
            }
        }
        let h = &self.humans[i];
        if let Some(goal) = crowd::new_goal(crowd, h.radius, h.v_pref, &occupied, &mut self.rng) {
            self.humans[i].goal = goal;
        }
    }

    fn task_outcome(&mut self) -> Option<Outcome> {
        let timed_out = self.t >= self.scenario.time_limit - 1e-9;
        match self.task {
            Task::P2p => {
                let reached = self
                    .truth
                    .goal_vec()
                    .is_some_and(|g| (g - self.robot_position).norm() < self.scenario.robot.radius);
                if reached {
                    Some(Outcome::Success)
                } else if timed_out {
                    Some(Outcome::Timeout)
                } else {
                    None
                }
            }
            Task::Hf => {
                let u = &self.humans[self.user?];
                let dist = (u.position - self.robot_position).norm();
                if !self.user_met && dist <= self.truth.follow_distance_m + FOLLOW_BAND_HALF_WIDTH {
                    self.user_met = true;
                }
                if self.user_met {
                    if dist > LOST_DISTANCE {
                        let since = *self.far_since.get_or_insert(self.t);
                        if self.t - since > LOST_TIME {
                            return Some(Outcome::LostUser);
                        }
                    } else {
                        self.far_since = None;
                    }
                    if (u.position - u.goal).norm() < u.radius {
                        return Some(Outcome::Success);
                    }
                }
                timed_out.then_some(Outcome::Timeout)
            }
        }
    }

    /// Fires the planned feedback once the task is half done (P2P: half the way to the goal; HF: the
    /// user half way to their destination), or at half the time limit.
    fn maybe_fire_feedback(&mut self) -> bool {
        if self.planned_feedback.is_none() {
            return false;
        }
        let half_time = self.t >= self.scenario.time_limit / 2.0;
        let halfway = match self.task {
            Task::P2p => self
                .truth
                .goal_vec()
                .is_some_and(|g| (g - self.robot_position).norm() <= 0.5 * self.initial_goal_distance),
            Task::Hf => self.user.is_some_and(|u| {
                let h = &self.humans[u];
                self.user_met && (h.goal - h.position).norm() <= 0.5 * (h.goal - self.user_start).norm()
            }),
        };
        if !(halfway || half_time) {
            return false;
        }
        let utterance = self.planned_feedback.take().expect("checked above");
        let (_, changed) = self.truth.apply(&utterance.patch).unwrap_or((self.truth.clone(), Vec::new()));
        if changed.contains(&Field::Goal) || changed.contains(&Field::MaxSpeed) {
            let user = self.user.map(|u| self.humans[u].position);
            self.replanned = Some((self.t, self.robot_position, user));
        }
        self.truth = utterance.truth.clone();
        self.feedback = Some(FeedbackRecord {
            step: self.records.len(),
            t: self.t,
            text: utterance.text.clone(),
            template: utterance.template.to_string(),
            changed,
        });
        self.pending.push(utterance);
        true
    }

    fn frame(&self) -> Frame {
        Frame {
            t: self.t,
            robot: AgentFrame { position: self.robot_position, velocity: self.robot_velocity },
            humans: self
                .humans
                .iter()
                .map(|h| AgentFrame { position: h.position, velocity: h.velocity })
                .collect(),
        }
    }

    /// The fastest compliant time: straight lines at the speed the guidance allows (the robot's
    /// v_pref capped by the active speed limit; in HF the user's route at the user's pace). A feedback
    /// that changes the goal or the speed limit restarts it from where the robot (and user) stood.
    fn straight_line_time(&self) -> f64 {
        let robot_speed = |g: &Guidance| self.scenario.robot.v_pref.min(g.max_speed).max(1e-6);
        let start = &self.request.truth;
        match self.task {
            Task::P2p => {
                let Some(goal) = self.truth.goal_vec() else { return 0.0 };
                match self.replanned {
                    Some((t, p, _)) => t + (goal - p).norm() / robot_speed(&self.truth),
                    None => (goal - self.robot_start).norm() / robot_speed(start),
                }
            }
            Task::Hf => {
                let Some(u) = self.user else { return 0.0 };
                let h = &self.humans[u];
                let pace = |g: &Guidance| h.v_pref.min(USER_PACE_SHARE * g.max_speed).max(1e-6);
                let approach =
                    ((self.user_start - self.robot_start).norm() - start.follow_distance_m).max(0.0);
                match self.replanned {
                    Some((t, _, Some(user_at))) if self.user_met => {
                        t + (h.goal - user_at).norm() / pace(&self.truth)
                    }
                    _ => approach / robot_speed(start) + (h.goal - self.user_start).norm() / pace(start),
                }
            }
        }
    }

    /// The episode's metrics so far (final once `is_done`).
    pub fn metrics(&self) -> EpisodeMetrics {
        metrics::summarize(&EpisodeSummaryInput {
            seed: self.seed,
            task: self.task,
            outcome: self.outcome.clone().unwrap_or(Outcome::Timeout),
            error: self.error.clone(),
            steps: &self.records,
            time_step: self.dt,
            time_taken: self.t,
            path_length: self.path_length,
            straight_line_time: self.straight_line_time(),
            request: self.request.text.clone(),
            feedback: self.feedback.clone(),
        })
    }
}

/// Every placed human at their start, at rest.
fn humans_at_start(placement: &crowd::Placement) -> Vec<Human> {
    placement
        .humans
        .iter()
        .map(|h| Human {
            position: h.start,
            velocity: Vec2::zeros(),
            goal: h.goal,
            radius: h.radius,
            v_pref: h.v_pref,
        })
        .collect()
}

/// The humans' ORCA parameters (RVO2's defaults, with what the scenario's `[orca]` table sets) and
/// the safety space added to every radius in their planning.
fn orca_settings(scenario: &Scenario) -> (OrcaParams, f64) {
    let mut params = OrcaParams::default();
    if let Some(o) = &scenario.orca {
        params.neighbor_dist = o.neighbor_dist.unwrap_or(params.neighbor_dist);
        params.max_neighbors = o.max_neighbors.unwrap_or(params.max_neighbors);
        params.time_horizon = o.time_horizon.unwrap_or(params.time_horizon);
        params.time_horizon_obst = o.time_horizon_obst.unwrap_or(params.time_horizon_obst);
    }
    let safety_space = scenario.orca.as_ref().and_then(|o| o.safety_space).unwrap_or(0.0);
    (params, safety_space)
}

/// The episode's opening request: drawn from the templates, or the plain one the scenario asks for
/// (a P2P goal the scene does not fix is still drawn as the templates draw it).
fn opening_request(
    rng: &mut ChaCha8Rng,
    ctx: &LanguageContext,
    kind: RequestKind,
    user: Option<usize>,
) -> Utterance {
    match (ctx.task, kind) {
        (_, RequestKind::Templates) => language::request(rng, ctx),
        (Task::P2p, RequestKind::Plain) => {
            let goal = match ctx.goal {
                Some(goal) => goal,
                None => language::request(rng, ctx).truth.goal.expect("a P2P request names a goal"),
            };
            plain_goal_request(goal, user)
        }
        (Task::Hf, RequestKind::Plain) => plain_follow_request(ctx.user_id),
    }
}

/// The plain request of a P2P episode: the goal and nothing else, which every parser handles.
fn plain_goal_request(goal: Point, user: Option<usize>) -> Utterance {
    let mut truth = Guidance::default_for(Task::P2p);
    truth.goal = Some(goal);
    truth.user_id = user.map(|u| u as u32);
    Utterance {
        kind: language::UtteranceKind::Request,
        text: format!("Please go to ({:.1}, {:.1}).", goal.x, goal.y),
        patch: crate::guidance::GuidancePatch { goal: truth.goal, ..Default::default() },
        truth,
        template: "plain_goal",
    }
}

/// The plain request of an HF episode: follow the user, every preference at its default.
fn plain_follow_request(user_id: u32) -> Utterance {
    let mut truth = Guidance::default_for(Task::Hf);
    truth.user_id = Some(user_id);
    Utterance {
        kind: language::UtteranceKind::Request,
        text: "Please follow me.".to_string(),
        patch: crate::guidance::GuidancePatch { user_id: Some(user_id), ..Default::default() },
        truth,
        template: "plain_follow",
    }
}
