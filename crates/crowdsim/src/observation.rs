//! What the robot sees at one control tick: its own state, the humans around it, and which of them
//! is the user. This is exactly the payload of the service's WebSocket `observation` frame, so a
//! simulated robot and a real one speak the same structure.

use serde::{Deserialize, Serialize};

use crate::geometry::Vec2;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RobotState {
    pub px: f64,
    pub py: f64,
    pub vx: f64,
    pub vy: f64,
    pub radius: f64,
    /// Heading (yaw), radians, counter-clockwise from the world x axis (REP-103). A unicycle robot
    /// must send it; a holonomic one may, and then gets its twist in its body frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub theta: Option<f64>,
}

impl RobotState {
    #[inline]
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.px, self.py)
    }
    #[inline]
    pub fn velocity(&self) -> Vec2 {
        Vec2::new(self.vx, self.vy)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct HumanState {
    /// Tracking id, stable over an episode.
    #[cfg_attr(feature = "openapi", schema(value_type = u64, maximum = 4294967295_u64))]
    pub id: u32,
    pub px: f64,
    pub py: f64,
    pub vx: f64,
    pub vy: f64,
    pub radius: f64,
}

impl HumanState {
    #[inline]
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.px, self.py)
    }
    #[inline]
    pub fn velocity(&self) -> Vec2 {
        Vec2::new(self.vx, self.vy)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Observation {
    /// Time of the observation, seconds since the episode began.
    pub t: f64,
    pub robot: RobotState,
    pub humans: Vec<HumanState>,
    /// Tracking id of the user among `humans`, when the robot's perception knows it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<u64>, maximum = 4294967295_u64))]
    pub user_id: Option<u32>,
}

impl Observation {
    /// The user, looked up by `user_id` (the observation's own, else the one given).
    pub fn user(&self, fallback_id: Option<u32>) -> Option<&HumanState> {
        let id = self.user_id.or(fallback_id)?;
        self.humans.iter().find(|h| h.id == id)
    }

    /// Humans other than the user: the pedestrians social distance and norms are about.
    pub fn pedestrians(&self, user_id: Option<u32>) -> impl Iterator<Item = &HumanState> {
        let user = self.user_id.or(user_id);
        self.humans.iter().filter(move |h| Some(h.id) != user)
    }

    /// Surface-to-surface gap between the robot and the closest of `humans` (infinite when none).
    pub fn min_gap(&self) -> f64 {
        let p = self.robot.position();
        self.humans
            .iter()
            .map(|h| (h.position() - p).norm() - h.radius - self.robot.radius)
            .fold(f64::INFINITY, f64::min)
    }
}
