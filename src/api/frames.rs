//! WebSocket wire types: every frame is a JSON text message tagged by `type`. Clients send
//! `observation` and `feedback`; the server sends `command`, `guidance` and `error`. The payloads
//! are the episode's own types, so the schema in the OpenAPI components is exactly what is sent.

use crowdsim::Observation;
use serde::{Deserialize, Serialize};

use crate::episode::{Command, GuidanceUpdate, Outbound};

/// A frame from the robot.
#[derive(Debug, Clone, PartialEq, Deserialize, utoipa::ToSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ClientFrame {
    /// What the robot sees now (REP-103: metres, seconds, m/s, world frame).
    Observation(Observation),
    /// Something the user said.
    Feedback(FeedbackFrame),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FeedbackFrame {
    pub text: String,
}

/// A frame to the robot.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerFrame {
    /// The velocity for one observation.
    Command(Command),
    /// The guidance in force: on connect, after every change, and in answer to `feedback`.
    Guidance(GuidanceUpdate),
    /// A frame that was refused, or an asynchronous failure; the connection stays open.
    Error(ErrorFrame),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ErrorFrame {
    /// `bad_json`, `bad_frame`, `not_finite`, `out_of_range`, `too_many_humans`, `time_went_back`,
    /// `binary_not_supported`, `text_too_long`, `hidden_character`, `busy`, `episode_ended`. (A
    /// frame over the size limit closes the connection with 1009 instead.)
    pub code: String,
    pub message: String,
}

impl From<Outbound> for ServerFrame {
    fn from(out: Outbound) -> Self {
        match out {
            Outbound::Command(c) => ServerFrame::Command(c),
            Outbound::Guidance(g) => ServerFrame::Guidance(g),
            Outbound::Error(n) => {
                ServerFrame::Error(ErrorFrame { code: n.code.to_string(), message: n.message })
            }
        }
    }
}
