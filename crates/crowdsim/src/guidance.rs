//! Global guidance: what the user asked for, as the numbers every navigation block obeys.
//!
//! The paper's high-level module turns language into this structure; the simulator uses the same type
//! for the ground truth its language events carry, and the SALM service stores and streams it. Every
//! field has a documented valid range; `Guidance::new` and `Guidance::apply` refuse values outside it,
//! so code holding a `Guidance` never re-checks. Clamping text-derived values into range is the
//! parser's job (`Range::clamp` reports whether it had to), never silent here.

use serde::{Deserialize, Serialize};
use std::fmt;

use crate::geometry::Vec2;

/// A closed interval a guidance field must lie in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub min: f64,
    pub max: f64,
}

impl Range {
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    pub fn contains(&self, v: f64) -> bool {
        v.is_finite() && v >= self.min && v <= self.max
    }

    /// `v` clamped into the range, and whether clamping changed it. Non-finite input has no safe
    /// clamp and returns `None`.
    pub fn clamp(&self, v: f64) -> Option<(f64, bool)> {
        if !v.is_finite() {
            return None;
        }
        let c = v.clamp(self.min, self.max);
        Some((c, c != v))
    }
}

/// Surface-to-surface gap (metres) the robot keeps from pedestrians. 0 allows contact-range hand-overs.
pub const SOCIAL_DISTANCE_RANGE: Range = Range::new(0.0, 2.0);
/// Speed limit (m/s). 0 means "stop and wait"; 2 m/s is a brisk walk, above any service robot's cruise.
pub const MAX_SPEED_RANGE: Range = Range::new(0.0, 2.0);
/// Centre distance (metres) the robot keeps behind the user in human following. The upper end leaves
/// the ±0.5 m follow band inside the 3 m "lost" radius.
pub const FOLLOW_DISTANCE_RANGE: Range = Range::new(0.5, 2.5);
/// Goal coordinates (metres) in the world frame.
pub const GOAL_COORD_RANGE: Range = Range::new(-10_000.0, 10_000.0);

/// Defaults: the paper's DRL training setting (social distance 0.4 m, speed 1.0 m/s), one metre follow.
pub const DEFAULT_SOCIAL_DISTANCE: f64 = 0.4;
pub const DEFAULT_MAX_SPEED: f64 = 1.0;
pub const DEFAULT_FOLLOW_DISTANCE: f64 = 1.0;

/// The two interactive tasks of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Point to point: reach the goal.
    P2p,
    /// Human following: reach the user, then stay behind them until they arrive.
    Hf,
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Task::P2p => "p2p",
            Task::Hf => "hf",
        })
    }
}

impl std::str::FromStr for Task {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "p2p" => Ok(Task::P2p),
            "hf" => Ok(Task::Hf),
            other => Err(format!("unknown task `{other}` (expected p2p or hf)")),
        }
    }
}

/// Who goes first when the robot's path and a pedestrian's cross.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Norm {
    /// The robot yields: it does not advance toward a pedestrian close ahead of it.
    PedestrianFirst,
    /// The robot keeps its way and only avoids collisions and the social distance.
    RobotFirst,
}

impl fmt::Display for Norm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Norm::PedestrianFirst => "pedestrian_first",
            Norm::RobotFirst => "robot_first",
        })
    }
}

/// A point in the world frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Point {
    pub x: f64,
    pub y: f64,
}

impl Point {
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    pub fn vec(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }
}

impl From<Vec2> for Point {
    fn from(v: Vec2) -> Self {
        Self { x: v.x, y: v.y }
    }
}

/// The fields of a guidance, named as they appear in JSON (`changed` lists, errors).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Field {
    Task,
    Goal,
    UserId,
    SocialDistanceM,
    MaxSpeed,
    Norm,
    FollowDistanceM,
}

impl Field {
    pub fn as_str(&self) -> &'static str {
        match self {
            Field::Task => "task",
            Field::Goal => "goal",
            Field::UserId => "user_id",
            Field::SocialDistanceM => "social_distance_m",
            Field::MaxSpeed => "max_speed",
            Field::Norm => "norm",
            Field::FollowDistanceM => "follow_distance_m",
        }
    }
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A number as an error message shows it: plain when short, else in scientific notation (`1e300`,
/// not three hundred digits).
fn short(v: f64) -> String {
    let plain = v.to_string();
    if plain.len() <= 16 { plain } else { format!("{v:e}") }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GuidanceError {
    #[error("{field} = {} is outside [{min}, {max}]", short(*value))]
    OutOfRange { field: Field, value: f64, min: f64, max: f64 },
    #[error("{field} must be a finite number")]
    NotFinite { field: Field },
}

/// The global guidance every block obeys. `version` starts at 1 and grows by one per change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Guidance {
    pub version: u32,
    pub task: Task,
    /// P2P destination; `null` in HF (the robot follows the user) or while no goal is known.
    pub goal: Option<Point>,
    /// Tracking id of the user among the observed humans.
    pub user_id: Option<u32>,
    pub social_distance_m: f64,
    pub max_speed: f64,
    pub norm: Norm,
    pub follow_distance_m: f64,
}

/// A partial update of a guidance: `None` leaves a field as it is.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct GuidancePatch {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<Task>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<Point>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub user_id: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub social_distance_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_speed: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub norm: Option<Norm>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub follow_distance_m: Option<f64>,
}

impl GuidancePatch {
    pub fn is_empty(&self) -> bool {
        *self == GuidancePatch::default()
    }
}

fn check(field: Field, value: f64, range: Range) -> Result<f64, GuidanceError> {
    if !value.is_finite() {
        return Err(GuidanceError::NotFinite { field });
    }
    if !range.contains(value) {
        return Err(GuidanceError::OutOfRange { field, value, min: range.min, max: range.max });
    }
    Ok(value)
}

fn check_goal(goal: Option<Point>) -> Result<Option<Point>, GuidanceError> {
    if let Some(g) = goal {
        check(Field::Goal, g.x, GOAL_COORD_RANGE)?;
        check(Field::Goal, g.y, GOAL_COORD_RANGE)?;
    }
    Ok(goal)
}

impl Guidance {
    /// A validated guidance at version 1.
    pub fn new(
        task: Task,
        goal: Option<Point>,
        user_id: Option<u32>,
        social_distance_m: f64,
        max_speed: f64,
        norm: Norm,
        follow_distance_m: f64,
    ) -> Result<Self, GuidanceError> {
        Ok(Self {
            version: 1,
            task,
            goal: check_goal(goal)?,
            user_id,
            social_distance_m: check(Field::SocialDistanceM, social_distance_m, SOCIAL_DISTANCE_RANGE)?,
            max_speed: check(Field::MaxSpeed, max_speed, MAX_SPEED_RANGE)?,
            norm,
            follow_distance_m: check(Field::FollowDistanceM, follow_distance_m, FOLLOW_DISTANCE_RANGE)?,
        })
    }

    /// The defaults for a task: no goal yet, the paper's training distance and speed, robot first.
    pub fn default_for(task: Task) -> Self {
        Self {
            version: 1,
            task,
            goal: None,
            user_id: None,
            social_distance_m: DEFAULT_SOCIAL_DISTANCE,
            max_speed: DEFAULT_MAX_SPEED,
            norm: Norm::RobotFirst,
            follow_distance_m: DEFAULT_FOLLOW_DISTANCE,
        }
    }

    /// Re-checks a guidance that arrived from outside (JSON, a database row).
    pub fn validate(&self) -> Result<(), GuidanceError> {
        check_goal(self.goal)?;
        check(Field::SocialDistanceM, self.social_distance_m, SOCIAL_DISTANCE_RANGE)?;
        check(Field::MaxSpeed, self.max_speed, MAX_SPEED_RANGE)?;
        check(Field::FollowDistanceM, self.follow_distance_m, FOLLOW_DISTANCE_RANGE)?;
        Ok(())
    }

    /// The guidance after `patch`, with the fields whose value actually changed. The version grows
    /// by one only when something changed. Out-of-range values are refused, not clamped.
    pub fn apply(&self, patch: &GuidancePatch) -> Result<(Guidance, Vec<Field>), GuidanceError> {
        let mut next = self.clone();
        let mut changed = Vec::new();
        if let Some(task) = patch.task
            && task != next.task
        {
            next.task = task;
            changed.push(Field::Task);
            // Following the user has no goal of its own; a goal in the same patch still applies.
            if task == Task::Hf && patch.goal.is_none() && next.goal.take().is_some() {
                changed.push(Field::Goal);
            }
        }
        if let Some(goal) = patch.goal {
            check_goal(Some(goal))?;
            if next.goal != Some(goal) {
                next.goal = Some(goal);
                changed.push(Field::Goal);
            }
        }
        if let Some(user) = patch.user_id
            && next.user_id != Some(user)
        {
            next.user_id = Some(user);
            changed.push(Field::UserId);
        }
        let numeric = [
            (Field::SocialDistanceM, patch.social_distance_m, SOCIAL_DISTANCE_RANGE),
            (Field::MaxSpeed, patch.max_speed, MAX_SPEED_RANGE),
            (Field::FollowDistanceM, patch.follow_distance_m, FOLLOW_DISTANCE_RANGE),
        ];
        for (field, value, range) in numeric {
            if let Some(v) = value {
                let v = check(field, v, range)?;
                let slot = match field {
                    Field::SocialDistanceM => &mut next.social_distance_m,
                    Field::MaxSpeed => &mut next.max_speed,
                    _ => &mut next.follow_distance_m,
                };
                if *slot != v {
                    *slot = v;
                    changed.push(field);
                }
            }
        }
        if let Some(norm) = patch.norm
            && norm != next.norm
        {
            next.norm = norm;
            changed.push(Field::Norm);
        }
        if !changed.is_empty() {
            next.version = self.version + 1;
        }
        Ok((next, changed))
    }

    pub fn goal_vec(&self) -> Option<Vec2> {
        self.goal.map(|g| g.vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_refuses_a_social_distance_out_of_range() {
        let err = Guidance::new(Task::P2p, None, None, 5.0, 1.0, Norm::RobotFirst, 1.0).unwrap_err();
        assert!(matches!(err, GuidanceError::OutOfRange { field: Field::SocialDistanceM, .. }));
    }

    #[test]
    fn new_refuses_nan() {
        let err = Guidance::new(Task::P2p, None, None, 0.4, f64::NAN, Norm::RobotFirst, 1.0).unwrap_err();
        assert_eq!(err, GuidanceError::NotFinite { field: Field::MaxSpeed });
    }

    #[test]
    fn apply_bumps_the_version_only_when_something_changed() {
        let g = Guidance::default_for(Task::P2p);
        let (same, changed) = g.apply(&GuidancePatch { max_speed: Some(1.0), ..Default::default() }).unwrap();
        assert!(changed.is_empty());
        assert_eq!(same.version, 1);
        let patch = GuidancePatch {
            social_distance_m: Some(1.5),
            goal: Some(Point::new(2.0, 3.0)),
            ..Default::default()
        };
        let (next, changed) = g.apply(&patch).unwrap();
        assert_eq!(next.version, 2);
        assert_eq!(changed, vec![Field::Goal, Field::SocialDistanceM]);
        assert_eq!(next.social_distance_m, 1.5);
    }

    #[test]
    fn switching_to_following_drops_the_goal() {
        let mut g = Guidance::default_for(Task::P2p);
        g.goal = Some(Point::new(1.0, 2.0));
        let (next, changed) = g.apply(&GuidancePatch { task: Some(Task::Hf), ..Default::default() }).unwrap();
        assert_eq!(next.goal, None);
        assert_eq!(changed, vec![Field::Task, Field::Goal]);
    }

    #[test]
    fn apply_refuses_instead_of_clamping() {
        let g = Guidance::default_for(Task::Hf);
        let patch = GuidancePatch { max_speed: Some(10.0), ..Default::default() };
        assert!(g.apply(&patch).is_err());
    }

    #[test]
    fn range_clamp_reports_clamping() {
        assert_eq!(MAX_SPEED_RANGE.clamp(10.0), Some((2.0, true)));
        assert_eq!(MAX_SPEED_RANGE.clamp(0.5), Some((0.5, false)));
        assert_eq!(MAX_SPEED_RANGE.clamp(f64::INFINITY), None);
    }

    #[test]
    fn guidance_json_uses_the_documented_field_names() {
        let g = Guidance::default_for(Task::P2p);
        let json = serde_json::to_value(&g).unwrap();
        for key in [
            "version",
            "task",
            "goal",
            "user_id",
            "social_distance_m",
            "max_speed",
            "norm",
            "follow_distance_m",
        ] {
            assert!(json.get(key).is_some(), "missing {key}");
        }
        assert_eq!(json["norm"], "robot_first");
        assert_eq!(json["task"], "p2p");
    }
}
