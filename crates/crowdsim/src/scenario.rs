//! Scenarios: the situation an episode starts from, as data. Two forms share one TOML schema:
//!
//! * generated — a `[crowd]` table (`kind = "circle_crossing" | "square_crossing"`, `humans`,
//!   `radius`, ...) from which each seed draws a different crowd, CrowdNav-style; humans who reach
//!   their goal pick a new one;
//! * explicit — `[[humans]]` tables with `start`, `goal`, `radius`, `v_pref`, an optional `[robot]`,
//!   `[[obstacles]]` and `[user]`, so a user can replay an exact situation; humans keep their goal.
//!
//! Parsing refuses unknown keys, non-finite or negative values and impossible placements (agents
//! overlapping at the start), naming the key and the file. Nothing here simulates.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use crate::geometry::Vec2;
use crate::guidance::Point;
use crate::kinematics::{self, Drive, Kinematics};

mod checks;

/// The default scenario: 10 humans + 1 user crossing a 6 m circle, as in the paper's setup.
pub const CIRCLE_CROSSING_TOML: &str = include_str!("../../../scenarios/circle_crossing.toml");
/// 10 humans + 1 user crossing a square.
pub const SQUARE_CROSSING_TOML: &str = include_str!("../../../scenarios/square_crossing.toml");
/// The paper's setting (NaviSTAR's: 10 humans + the user on a 9 m circle), where Table 1 runs.
pub const NAVISTAR_TOML: &str = include_str!("../../../scenarios/navistar.toml");
/// CrowdNav's default test (5 humans, 4 m circle, no user), where baselines meet published figures.
pub const CROWDNAV_TOML: &str = include_str!("../../../scenarios/crowdnav.toml");
/// DS-RNN's setting (5 humans with random attributes, 6 m circle, no user), where SRNN meets its paper.
pub const DSRNN_TOML: &str = include_str!("../../../scenarios/dsrnn.toml");
/// Probability that the mid-task feedback fires unless the scenario says otherwise (the paper's 50 %).
pub const FEEDBACK_PROBABILITY: f64 = 0.5;

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: `{key}` {message}")]
    Invalid { file: String, key: String, message: String },
    #[error("cannot read scenario {file}: {source}")]
    Io { file: String, source: std::io::Error },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CrowdKind {
    CircleCrossing,
    SquareCrossing,
}

/// How a step is judged a collision between the robot and a human.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionCheck {
    /// The closest approach over the step, everyone moving with the velocity they actually move with
    /// (the default: no contact within a step goes unseen).
    #[default]
    Swept,
    /// CrowdNav's rule (`crowd_sim.py` step): the closest approach over the step of the human moving
    /// with its velocity from the previous step, against the robot's new one.
    Crowdnav,
    /// NaviSTAR's rule (`calc_reward`): the centre distance at the end of the step only.
    Discrete,
}

/// Where the robot starts in a generated scene.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotPlacement {
    /// `robot.start`, or (0, -radius).
    #[default]
    Fixed,
    /// On the crowd's circle at a uniform random angle, its P2P goal at the antipode (NaviSTAR's
    /// holonomic placement).
    Circle,
    /// Start and goal uniform in the square `[-radius, radius]^2`, at least `radius` apart
    /// (CrowdNav_DSRNN's holonomic placement: uniform in the arena, at least 6 m apart with a 6 m
    /// circle).
    Square,
}

/// What the episode's opening sentence says.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RequestKind {
    /// A sentence drawn from the request templates: the task's target with preferences (social
    /// distance, speed, norm, follow distance). A scene that fixes the robot's goal keeps that goal.
    #[default]
    Templates,
    /// Only the goal ("Please go to (x, y)."); every preference stays at its default. P2P only.
    Plain,
}

fn default_time_step() -> f64 {
    crate::CONTROL_TICK_S
}
fn default_time_limit() -> f64 {
    50.0
}
fn default_radius() -> f64 {
    0.3
}
fn default_v_pref() -> f64 {
    1.0
}
fn default_user_v_pref() -> f64 {
    0.7
}
fn yes() -> bool {
    true
}
fn default_feedback_probability() -> f64 {
    FEEDBACK_PROBABILITY
}

/// A generated crowd.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrowdSpec {
    pub kind: CrowdKind,
    /// Pedestrians, not counting the user.
    pub humans: usize,
    /// Circle radius, or half the square's width, metres.
    pub radius: f64,
    /// Draw each human's radius from [0.3, 0.5] and v_pref from [0.5, 1.5] (CrowdNav's option).
    #[serde(default)]
    pub randomize_attributes: bool,
    /// Jitter added to start positions, metres.
    #[serde(default = "default_noise")]
    pub noise: f64,
    /// Extra gap kept between generated starts and goals, metres (CrowdNav's `discomfort_dist`, 0.2;
    /// NaviSTAR's 0.25).
    #[serde(default = "default_placement_margin")]
    pub placement_margin: f64,
    /// When and how pedestrians pick new goals; absent: a new point on the circle (or across the
    /// square) as soon as they reach their goal.
    #[serde(default)]
    pub goal_changes: Option<GoalChangeSpec>,
}

fn default_noise() -> f64 {
    0.5
}
fn default_placement_margin() -> f64 {
    0.2
}

/// NaviSTAR's goal changes (`humans.random_goal_changing`, `goal_change_chance`, `end_goal_changing`,
/// `end_goal_change_chance` and `update_human_goals_randomly`): every `every_s` seconds of episode
/// time each pedestrian changes goal with probability `chance`, and one who reaches their goal (within
/// their radius) changes it with probability `on_arrival_chance`. A new goal is drawn like a start (a
/// point on the circle with the crowd's noise), again while it is closer than the two radii plus
/// `placement_margin` to the robot's position or goal or to another pedestrian's position or goal.
/// `on_arrival_chance = 0` with `chance = 0` gives CrowdNav's pedestrians, who stop at their goal.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalChangeSpec {
    /// Seconds between random goal changes (absent: none).
    #[serde(default)]
    pub every_s: Option<f64>,
    #[serde(default)]
    pub chance: f64,
    #[serde(default)]
    pub on_arrival_chance: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanSpec {
    pub start: [f64; 2],
    pub goal: [f64; 2],
    #[serde(default = "default_radius")]
    pub radius: f64,
    #[serde(default = "default_v_pref")]
    pub v_pref: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Start position; generated scenarios default to (0, -radius).
    #[serde(default)]
    pub start: Option<[f64; 2]>,
    /// Generated scenes only: `fixed` (`start`) or `circle` (random angle, goal at the antipode).
    #[serde(default)]
    pub placement: RobotPlacement,
    /// A fixed P2P goal instead of one drawn per seed.
    #[serde(default)]
    pub goal: Option<[f64; 2]>,
    #[serde(default = "default_radius")]
    pub radius: f64,
    #[serde(default = "default_v_pref")]
    pub v_pref: f64,
    /// `holonomic` (CrowdNav's default) or `unicycle` (a differential drive, CrowdNav's unicycle
    /// rule: turn, then move along the new heading).
    #[serde(default)]
    pub kinematics: Drive,
    /// A unicycle's largest turn rate, rad/s.
    #[serde(default = "kinematics::default_max_angular_speed")]
    pub max_angular_speed: f64,
    /// A unicycle's largest forward and angular accelerations, m/s^2 and rad/s^2 (0: none).
    #[serde(default = "kinematics::default_max_linear_accel")]
    pub max_linear_accel: f64,
    #[serde(default = "kinematics::default_max_angular_accel")]
    pub max_angular_accel: f64,
}

impl Default for RobotSpec {
    fn default() -> Self {
        Self {
            start: None,
            placement: RobotPlacement::Fixed,
            goal: None,
            radius: default_radius(),
            v_pref: default_v_pref(),
            kinematics: Drive::Holonomic,
            max_angular_speed: kinematics::DEFAULT_MAX_ANGULAR_SPEED,
            max_linear_accel: kinematics::DEFAULT_MAX_LINEAR_ACCEL,
            max_angular_accel: kinematics::DEFAULT_MAX_ANGULAR_ACCEL,
        }
    }
}

impl RobotSpec {
    /// The robot's kinematics and the limits its base keeps.
    pub fn kinematics(&self) -> Kinematics {
        Kinematics {
            kind: self.kinematics,
            max_angular_speed: self.max_angular_speed,
            max_linear_accel: self.max_linear_accel,
            max_angular_accel: self.max_angular_accel,
        }
    }
}

/// The user. In explicit scenarios, `human` names which `[[humans]]` entry (0-based) is the user,
/// and that human's goal is the user's destination.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UserSpec {
    /// Whether the scene has a user at all (CrowdNav's scenes have none; HF needs one).
    #[serde(default = "yes")]
    pub present: bool,
    #[serde(default)]
    pub human: Option<usize>,
    #[serde(default = "default_radius")]
    pub radius: f64,
    /// Walking speed while leading the robot (HF), m/s: slower than the robot so it can keep up.
    #[serde(default = "default_user_v_pref")]
    pub v_pref: f64,
}

impl Default for UserSpec {
    fn default() -> Self {
        Self { present: true, human: None, radius: default_radius(), v_pref: default_user_v_pref() }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    pub vertices: Vec<[f64; 2]>,
}

/// ORCA parameter overrides for the humans.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrcaSpec {
    pub neighbor_dist: Option<f64>,
    pub max_neighbors: Option<usize>,
    pub time_horizon: Option<f64>,
    pub time_horizon_obst: Option<f64>,
    /// Added to every radius in a human's ORCA planning, metres (CrowdNav's and NaviSTAR's
    /// `safety_space`; 0 by default), on top of the 0.01 m both add.
    pub safety_space: Option<f64>,
}

/// The episode's language events.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LanguageSpec {
    /// Probability that the mid-task feedback fires (the paper's 0.5).
    #[serde(default = "default_feedback_probability")]
    pub feedback_probability: f64,
    /// `templates` (a request with preferences) or `plain` (the goal only); absent: `plain` when
    /// the scene fixes `robot.goal`, else `templates`.
    #[serde(default)]
    pub request: Option<RequestKind>,
}

impl Default for LanguageSpec {
    fn default() -> Self {
        Self { feedback_probability: default_feedback_probability(), request: None }
    }
}

/// A parsed, validated scenario.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default = "default_time_step")]
    pub time_step: f64,
    #[serde(default = "default_time_limit")]
    pub time_limit: f64,
    /// Humans react to the robot (CrowdNav's default: they do not).
    #[serde(default)]
    pub robot_visible: bool,
    /// How collisions are judged (`swept`, `crowdnav` or `discrete`).
    #[serde(default)]
    pub collision_check: CollisionCheck,
    #[serde(default)]
    pub crowd: Option<CrowdSpec>,
    #[serde(default)]
    pub humans: Vec<HumanSpec>,
    #[serde(default)]
    pub robot: RobotSpec,
    #[serde(default)]
    pub user: UserSpec,
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// Named places the language events and the guidance parser refer to.
    #[serde(default)]
    pub landmarks: BTreeMap<String, [f64; 2]>,
    #[serde(default)]
    pub orca: Option<OrcaSpec>,
    #[serde(default)]
    pub language: LanguageSpec,
}

impl Scenario {
    /// Parses and validates TOML text; `file` names the source in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(text)
            .map_err(|e| ScenarioError::Parse { file: file.into(), message: e.to_string() })?;
        scenario.validate(file)?;
        Ok(scenario)
    }

    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|source| ScenarioError::Io { file: file.clone(), source })?;
        Self::from_toml(&text, &file)
    }

    /// The committed default (circle crossing).
    pub fn default_circle() -> Self {
        Self::from_toml(CIRCLE_CROSSING_TOML, "scenarios/circle_crossing.toml")
            .expect("the committed default scenario is valid")
    }

    /// The paper's setting, `scenarios/navistar.toml`.
    pub fn navistar() -> Self {
        Self::from_toml(NAVISTAR_TOML, "scenarios/navistar.toml")
            .expect("the committed navistar scenario is valid")
    }

    /// CrowdNav's default test, `scenarios/crowdnav.toml`.
    pub fn crowdnav() -> Self {
        Self::from_toml(CROWDNAV_TOML, "scenarios/crowdnav.toml")
            .expect("the committed crowdnav scenario is valid")
    }

    /// DS-RNN's setting, `scenarios/dsrnn.toml`.
    pub fn dsrnn() -> Self {
        Self::from_toml(DSRNN_TOML, "scenarios/dsrnn.toml").expect("the committed dsrnn scenario is valid")
    }

    pub fn default_square() -> Self {
        Self::from_toml(SQUARE_CROSSING_TOML, "scenarios/square_crossing.toml")
            .expect("the committed square scenario is valid")
    }

    /// A generated scenario with `humans` pedestrians instead of the file's count.
    pub fn with_humans(mut self, humans: usize) -> Self {
        if let Some(c) = self.crowd.as_mut() {
            c.humans = humans;
        }
        self
    }

    /// A generated scenario whose crowd spans `radius` (circle radius or half the square's width)
    /// instead of the file's. Named places and a fixed robot start or goal are scaled with it, so
    /// that a sentence naming a landmark still points inside the arena; the explicit form is
    /// returned unchanged.
    pub fn with_radius(mut self, radius: f64) -> Self {
        let Some(c) = self.crowd.as_mut() else { return self };
        let scale = radius / c.radius;
        c.radius = radius;
        let scaled = |p: [f64; 2]| [p[0] * scale, p[1] * scale];
        self.robot.start = self.robot.start.map(scaled);
        self.robot.goal = self.robot.goal.map(scaled);
        for p in self.landmarks.values_mut() {
            *p = scaled(*p);
        }
        self
    }

    /// The scenario with its robot driven as `kind` (its limits as the file sets them).
    pub fn with_kinematics(mut self, kind: Drive) -> Self {
        self.robot.kinematics = kind;
        self
    }

    /// The scenario with or without its user (`user.present`); explicit scenes keep theirs.
    pub fn with_user(mut self, present: bool) -> Self {
        if self.crowd.is_some() {
            self.user.present = present;
        }
        self
    }

    pub fn is_generated(&self) -> bool {
        self.crowd.is_some()
    }

    /// Half-width of the square that holds the scene, for goal sampling and rendering.
    pub fn arena_half_width(&self) -> f64 {
        match &self.crowd {
            Some(c) => c.radius,
            None => {
                let mut m: f64 = 1.0;
                for h in &self.humans {
                    for v in [h.start, h.goal] {
                        m = m.max(v[0].abs()).max(v[1].abs());
                    }
                }
                m
            }
        }
    }

    /// What the opening sentence says (see `LanguageSpec::request`).
    pub fn request_kind(&self) -> RequestKind {
        self.language.request.unwrap_or(if self.robot.goal.is_some() {
            RequestKind::Plain
        } else {
            RequestKind::Templates
        })
    }

    pub fn landmark_points(&self) -> BTreeMap<String, Point> {
        self.landmarks.iter().map(|(k, v)| (k.clone(), Point::new(v[0], v[1]))).collect()
    }

    /// The obstacles' polygons, in the scenario's order.
    pub fn obstacle_polygons(&self) -> Vec<Vec<Vec2>> {
        self.obstacles.iter().map(|o| o.vertices.iter().map(|v| Vec2::new(v[0], v[1])).collect()).collect()
    }
}

/// A family of generated scenes around one scenario, for training across crowds and trips: each
/// episode draws its number of pedestrians, the radius of its circle (with `robot.placement =
/// "circle"` the robot's trip is the diameter, so radii of 2 to 9 m give trips of 4 to 18 m) and,
/// where the task does not need one, whether the user is in the scene. Every draw comes from the
/// generator it is given, so a seed gives the same scene. The count is drawn first; with
/// `humans_per_metre` the radius is then drawn from those that hold it at that density or less
/// (20 people on a 2 m circle is a crush no policy can cross, and teaches it to hang back). A count
/// that still cannot be placed on the drawn circle is the caller's to redraw (`Env::new` reports it
/// as a placement error).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenarioMix {
    /// Pedestrians, not counting the user, uniform over `min..=max`.
    pub humans: (usize, usize),
    /// Crowd radius, metres, uniform over `[min, max]`.
    pub radius: (f64, f64),
    /// Chance that an episode whose task does not need a user (P2P) has one.
    pub user_probability: f64,
    /// At most this many pedestrians per metre of radius: the radius is drawn from
    /// `[max(radius.0, humans / humans_per_metre), radius.1]`; absent: from the whole range. The
    /// paper's setting has 10 / 9 m = 1.1.
    pub humans_per_metre: Option<f64>,
}

impl ScenarioMix {
    /// Refuses empty or reversed ranges, radii under the 2 m a generated scene needs, more than 256
    /// pedestrians and a probability outside [0, 1].
    pub fn validate(&self) -> Result<(), String> {
        let (h0, h1) = self.humans;
        let (r0, r1) = self.radius;
        if h0 > h1 || h1 > 256 {
            return Err(format!("humans range {h0}..={h1} must be ordered and at most 256"));
        }
        if !(r0.is_finite() && r1.is_finite() && (2.0..=r1).contains(&r0)) {
            return Err(format!("radius range [{r0}, {r1}] must be finite, ordered and at least 2 m"));
        }
        if !(0.0..=1.0).contains(&self.user_probability) {
            return Err(format!("user probability {} is not in [0, 1]", self.user_probability));
        }
        if let Some(c) = self.humans_per_metre
            && !(c.is_finite() && c > 0.0)
        {
            return Err(format!("humans per metre {c} must be a positive finite number"));
        }
        Ok(())
    }

    /// One episode's scenario: `base` (a generated scenario) with a drawn pedestrian count and
    /// radius, and the user kept where `needs_user` (HF) or drawn with `user_probability` (a scene
    /// without a user in the base stays without one). The explicit form is returned unchanged.
    pub fn draw<R: rand::Rng>(&self, base: &Scenario, needs_user: bool, rng: &mut R) -> Scenario {
        if base.crowd.is_none() {
            return base.clone();
        }
        let humans = rng.random_range(self.humans.0..=self.humans.1);
        let least = match self.humans_per_metre {
            Some(c) => (humans as f64 / c).clamp(self.radius.0, self.radius.1),
            None => self.radius.0,
        };
        let radius = if self.radius.1 > least { rng.random_range(least..=self.radius.1) } else { least };
        let user = base.user.present && (needs_user || rng.random_bool(self.user_probability));
        base.clone().with_humans(humans).with_radius(radius).with_user(user)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn mix() -> ScenarioMix {
        ScenarioMix { humans: (0, 20), radius: (2.0, 9.0), user_probability: 0.5, humans_per_metre: None }
    }

    #[test]
    fn a_density_cap_keeps_big_crowds_on_big_circles() {
        let base = Scenario::navistar();
        let capped = ScenarioMix { humans_per_metre: Some(20.0 / 9.0), ..mix() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let mut most = 0;
        for _ in 0..2000 {
            let s = capped.draw(&base, false, &mut rng);
            let c = s.crowd.as_ref().unwrap();
            assert!(c.humans as f64 <= 20.0 / 9.0 * c.radius + 1e-9, "{} on {}", c.humans, c.radius);
            if c.humans == 20 {
                assert_eq!(c.radius, 9.0);
            }
            most = most.max(c.humans);
        }
        assert_eq!(most, 20, "the count stays uniform: twenty people come, on the 9 m circle");
        // A density the range cannot meet takes its largest radius.
        let sparse = ScenarioMix { humans: (5, 20), humans_per_metre: Some(0.1), ..mix() };
        assert!((0..50).all(|_| sparse.draw(&base, false, &mut rng).crowd.unwrap().radius == 9.0));
        assert!(ScenarioMix { humans_per_metre: Some(0.0), ..mix() }.validate().is_err());
    }

    #[test]
    fn a_mix_draws_counts_radii_and_users_across_its_ranges() {
        let base = Scenario::navistar();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let (mut counts, mut radii, mut users) = (Vec::new(), Vec::new(), 0);
        for _ in 0..2000 {
            let s = mix().draw(&base, false, &mut rng);
            let c = s.crowd.as_ref().unwrap();
            counts.push(c.humans);
            radii.push(c.radius);
            users += usize::from(s.user.present);
            // Landmarks scale with the radius: the door sits at 8/9 of it.
            assert!((s.landmarks["door"][1] - c.radius * 8.0 / 9.0).abs() < 1e-9);
            assert_eq!(s.robot.placement, RobotPlacement::Circle);
        }
        assert_eq!(counts.iter().min(), Some(&0));
        assert_eq!(counts.iter().max(), Some(&20));
        assert!((0..=20).all(|n| counts.contains(&n)));
        let (lo, hi) = radii.iter().fold((f64::MAX, f64::MIN), |(a, b), &r| (a.min(r), b.max(r)));
        assert!((2.0..2.1).contains(&lo) && (8.9..=9.0).contains(&hi), "{lo} {hi}");
        assert!((800..1200).contains(&users), "{users}");
        // HF keeps the user; a base without one never gains one.
        assert!((0..50).all(|_| mix().draw(&base, true, &mut rng).user.present));
        let crowdnav = Scenario::crowdnav();
        assert!((0..50).all(|_| !mix().draw(&crowdnav, false, &mut rng).user.present));
    }

    #[test]
    fn a_mix_is_reproducible_and_checked() {
        let base = Scenario::default_circle();
        let draw = |seed| {
            let s = mix().draw(&base, false, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
            let c = s.crowd.as_ref().unwrap();
            (c.humans, c.radius.to_bits(), s.user.present)
        };
        assert_eq!(draw(7), draw(7));
        assert!(mix().validate().is_ok());
        for bad in [
            ScenarioMix { humans: (5, 2), ..mix() },
            ScenarioMix { radius: (1.0, 9.0), ..mix() },
            ScenarioMix { radius: (9.0, 2.0), ..mix() },
            ScenarioMix { radius: (2.0, f64::NAN), ..mix() },
            ScenarioMix { user_probability: 1.5, ..mix() },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        let fixed =
            ScenarioMix { humans: (3, 3), radius: (4.0, 4.0), user_probability: 1.0, humans_per_metre: None };
        let s = fixed.draw(&base, false, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
        assert_eq!((s.crowd.as_ref().unwrap().humans, s.crowd.as_ref().unwrap().radius), (3, 4.0));
    }

    #[test]
    fn committed_scenarios_parse() {
        assert_eq!(Scenario::default_circle().crowd.unwrap().humans, 10);
        assert_eq!(Scenario::default_square().crowd.unwrap().kind, CrowdKind::SquareCrossing);
        let navistar = Scenario::navistar();
        assert_eq!(navistar.name.as_deref(), Some("navistar"));
        assert_eq!(navistar.crowd.as_ref().unwrap().radius, 9.0);
        assert_eq!(navistar.robot.placement, RobotPlacement::Circle);
        let crowdnav = Scenario::crowdnav();
        assert!(!crowdnav.user.present);
        assert_eq!(crowdnav.language.feedback_probability, 0.0);
        assert_eq!(crowdnav.request_kind(), RequestKind::Plain);
        let dsrnn = Scenario::dsrnn();
        assert_eq!(dsrnn.robot.placement, RobotPlacement::Square);
        assert!(dsrnn.crowd.as_ref().unwrap().randomize_attributes);
    }

    #[test]
    fn new_keys_are_checked_and_named() {
        let base = "[crowd]\nkind='circle_crossing'\nhumans=3\nradius=4\n";
        for (extra, key) in [
            ("[language]\nfeedback_probability = 1.5\n", "language.feedback_probability"),
            ("[orca]\nsafety_space = -0.1\n", "orca.safety_space"),
            ("[user]\npresent = false\nhuman = 0\n", "user.human"),
            ("[robot]\nplacement = 'circle'\nstart = [0, -4]\n", "robot.placement"),
            ("[robot]\nplacement = 'square'\ngoal = [0, 4]\n", "robot.placement"),
            ("[crowd.goal_changes]\nchance = 2.0\n", "crowd.goal_changes.chance"),
            ("[robot]\nkinematics = 'unicycle'\nmax_angular_speed = 0\n", "robot.max_angular_speed"),
            ("[robot]\nmax_linear_accel = -1\n", "robot.max_linear_accel"),
        ] {
            let err = Scenario::from_toml(&format!("{base}{extra}"), "k.toml").unwrap_err().to_string();
            assert!(err.contains(key), "{extra}: {err}");
        }
        let err = Scenario::from_toml(&format!("collision_check = 'sometimes'\n{base}"), "k.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("collision_check") || err.contains("sometimes"), "{err}");
    }

    #[test]
    fn an_unknown_key_is_named() {
        let err = Scenario::from_toml(
            "time_stepp = 0.25\n[crowd]\nkind='circle_crossing'\nhumans=3\nradius=4\n",
            "x.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("x.toml") && err.contains("time_stepp"), "{err}");
    }

    #[test]
    fn a_negative_radius_is_named() {
        let text = "[[humans]]\nstart=[0,0]\ngoal=[1,1]\nradius=-0.3\n";
        let err = Scenario::from_toml(text, "s.toml").unwrap_err().to_string();
        assert!(err.contains("humans[0].radius"), "{err}");
    }

    #[test]
    fn overlapping_starts_are_refused() {
        let text = "[[humans]]\nstart=[0,0]\ngoal=[1,1]\n[[humans]]\nstart=[0.2,0]\ngoal=[2,2]\n";
        let err = Scenario::from_toml(text, "s.toml").unwrap_err().to_string();
        assert!(err.contains("humans[1].start") && err.contains("overlaps"), "{err}");
    }

    #[test]
    fn a_nan_time_step_is_refused() {
        let text = "time_step = nan\n[[humans]]\nstart=[0,0]\ngoal=[1,1]\n";
        let err = Scenario::from_toml(text, "s.toml").unwrap_err().to_string();
        assert!(err.contains("time_step"), "{err}");
    }
}
