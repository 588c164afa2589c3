//! The rows of the memory tables, as Rust values. `Raw*` mirror the SQL columns one to one;
//! the public rows decode their JSON and enum columns once, here, so the API serves typed values.

use std::collections::BTreeMap;
use std::sync::Arc;

use crowdsim::{Field, Guidance, Norm, Observation, Point, Task};
use serde::Serialize;

use super::MemoryError;
use super::demos::{Demonstration, Situation};
use crate::control::{Method, Mode, Sources};
use crate::fusion::safety::SafetyRule;
use crate::guidance::Clamp;

/// A struct whose fields are read from the columns of the same names, and its `sqlx::FromRow` for
/// every backend (what sqlx's derive writes; its procedural macros would compile a second copy of
/// both database drivers into every build).
macro_rules! row_struct {
    ($(#[$meta:meta])* $vis:vis struct $name:ident { $($(#[$fmeta:meta])* $fvis:vis $field:ident: $ty:ty,)* }) => {
        $(#[$meta])*
        $vis struct $name { $($(#[$fmeta])* $fvis $field: $ty,)* }

        impl<'r, R: sqlx::Row> sqlx::FromRow<'r, R> for $name
        where
            &'r str: sqlx::ColumnIndex<R>,
            $($ty: sqlx::Decode<'r, R::Database> + sqlx::Type<R::Database>,)*
        {
            fn from_row(row: &'r R) -> Result<Self, sqlx::Error> {
                Ok($name { $($field: row.try_get(stringify!($field))?,)* })
            }
        }
    };
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum EpisodeStatus {
    Active,
    Ended,
}

/// Where a feedback sentence came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Channel {
    /// The `request` of `POST /v1/episodes`.
    Request,
    /// `POST /v1/episodes/{id}/feedback`.
    Rest,
    /// A WebSocket `feedback` frame.
    Ws,
}

impl Channel {
    pub fn as_str(self) -> &'static str {
        match self {
            Channel::Request => "request",
            Channel::Rest => "rest",
            Channel::Ws => "ws",
        }
    }

    fn parse(s: &str) -> Result<Self, MemoryError> {
        match s {
            "request" => Ok(Channel::Request),
            "rest" => Ok(Channel::Rest),
            "ws" => Ok(Channel::Ws),
            other => Err(corrupt("feedback", format!("unknown channel `{other}`"))),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct EpisodeRow {
    pub id: String,
    #[serde(skip)]
    pub token_sha256: String,
    pub task: Task,
    #[schema(value_type = String)]
    pub method: Method,
    pub mode: Mode,
    pub llm: String,
    pub landmarks: BTreeMap<String, Point>,
    /// The robot's kinematics and limits.
    pub kinematics: crowdsim::Kinematics,
    pub status: EpisodeStatus,
    pub created_at_ms: i64,
    pub ended_at_ms: Option<i64>,
    /// The address that created it, when known.
    #[serde(skip)]
    pub client_addr: Option<std::net::IpAddr>,
    /// SHA-256 (hex) of its read-only watch token (none for episodes created before there was one).
    #[serde(skip)]
    pub watch_token_sha256: Option<String>,
    /// What its last actor left when it stopped (JSON), for the next one.
    #[serde(skip)]
    pub protections: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct GuidanceVersionRow {
    pub version: u32,
    pub guidance: Guidance,
    /// The feedback that produced this version; absent for version 1.
    pub feedback_id: Option<i64>,
    pub created_at_ms: i64,
}

/// A feedback sentence to store.
#[derive(Debug, Clone, PartialEq)]
pub struct FeedbackRecord {
    pub episode_id: String,
    pub channel: Channel,
    pub text: String,
    pub parser: String,
    pub understood: String,
    pub changed: Vec<Field>,
    pub clamped: Vec<Clamp>,
    /// The guidance version in force after this feedback.
    pub guidance_version: u32,
    pub error: Option<String>,
    pub received_at_ms: i64,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct FeedbackRow {
    pub id: i64,
    pub channel: Channel,
    pub text: String,
    pub parser: String,
    pub understood: String,
    pub changed: Vec<Field>,
    pub clamped: Vec<Clamp>,
    pub guidance_version: u32,
    /// Set when the parser failed and the guidance stayed as it was.
    pub error: Option<String>,
    pub received_at_ms: i64,
}

/// One control step to store: what came in, what each block proposed, what went out.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    pub episode_id: Arc<str>,
    pub seq: u64,
    pub t: f64,
    /// The observation exactly as validated, re-serialised.
    pub observation_json: String,
    pub guidance_version: u32,
    pub sources: Sources,
    pub vx: f64,
    pub vy: f64,
    /// The body-frame twist the command carried.
    pub twist: crowdsim::Twist,
    pub safety: SafetyRule,
    pub latency_us: u64,
    pub created_at_ms: i64,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct StepRow {
    pub seq: u64,
    pub t: f64,
    pub observation: Observation,
    pub guidance_version: u32,
    pub sources: Sources,
    pub vx: f64,
    pub vy: f64,
    /// The body-frame twist the command carried (forward, left, m/s; turn rate, rad/s); absent
    /// for steps stored before commands had one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub linear_x: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub linear_y: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angular_z: Option<f64>,
    #[schema(value_type = String)]
    pub safety: SafetyRule,
    pub latency_us: u64,
    pub created_at_ms: i64,
}

row_struct! {
    pub(super) struct RawEpisode {
        id: String,
        token_sha256: String,
        task: String,
        method: String,
        mode: String,
        llm: String,
        landmarks: String,
        kinematics: Option<String>,
        status: String,
        created_at_ms: i64,
        ended_at_ms: Option<i64>,
        client_addr: Option<String>,
        watch_token_sha256: Option<String>,
        protections: Option<String>,
    }
}

row_struct! {
    pub(super) struct RawGuidanceVersion {
        version: i64,
        guidance: String,
        feedback_id: Option<i64>,
        created_at_ms: i64,
    }
}

row_struct! {
    pub(super) struct RawFeedback {
        id: i64,
        channel: String,
        text: String,
        parser: String,
        understood: String,
        changed: String,
        clamped: String,
        guidance_version: i64,
        error: Option<String>,
        received_at_ms: i64,
    }
}

row_struct! {
    pub(super) struct RawStep {
        seq: i64,
        t: f64,
        observation: String,
        guidance_version: i64,
        rl_vx: Option<f64>,
        rl_vy: Option<f64>,
        lm_vx: Option<f64>,
        lm_vy: Option<f64>,
        w_rl: Option<f64>,
        w_lm: Option<f64>,
        lm_age_s: Option<f64>,
        vx: f64,
        vy: f64,
        linear_x: Option<f64>,
        linear_y: Option<f64>,
        angular_z: Option<f64>,
        safety: String,
        latency_us: i64,
        created_at_ms: i64,
    }
}

row_struct! {
    pub(super) struct RawDemonstration {
        method: String,
        task: String,
        seed: i64,
        step: i64,
        target_distance: f64,
        nearest_gap: f64,
        nearest_bearing: f64,
        social_distance: f64,
        max_speed: f64,
        norm: String,
        forward: f64,
        lateral: f64,
    }
}

fn corrupt(table: &'static str, reason: impl Into<String>) -> MemoryError {
    MemoryError::Corrupt { table, reason: reason.into() }
}

fn parse_json<T: serde::de::DeserializeOwned>(table: &'static str, text: &str) -> Result<T, MemoryError> {
    serde_json::from_str(text).map_err(|e| corrupt(table, e.to_string()))
}

fn pair(a: Option<f64>, b: Option<f64>) -> Option<[f64; 2]> {
    Some([a?, b?])
}

impl TryFrom<RawEpisode> for EpisodeRow {
    type Error = MemoryError;
    fn try_from(r: RawEpisode) -> Result<Self, MemoryError> {
        Ok(EpisodeRow {
            task: r.task.parse().map_err(|e: String| corrupt("episodes", e))?,
            mode: r.mode.parse().map_err(|e: String| corrupt("episodes", e))?,
            status: r.status.parse().map_err(|e: String| corrupt("episodes", e))?,
            landmarks: parse_json("episodes", &r.landmarks)?,
            kinematics: match &r.kinematics {
                Some(text) => parse_json("episodes", text)?,
                None => crowdsim::Kinematics::default(),
            },
            id: r.id,
            token_sha256: r.token_sha256,
            method: r
                .method
                .parse()
                .map_err(|e: crate::control::UnknownMethod| corrupt("episodes", e.to_string()))?,
            llm: r.llm,
            created_at_ms: r.created_at_ms,
            ended_at_ms: r.ended_at_ms,
            client_addr: r
                .client_addr
                .map(|a| a.parse().map_err(|e: std::net::AddrParseError| corrupt("episodes", e.to_string())))
                .transpose()?,
            watch_token_sha256: r.watch_token_sha256,
            protections: r.protections,
        })
    }
}

impl TryFrom<RawGuidanceVersion> for GuidanceVersionRow {
    type Error = MemoryError;
    fn try_from(r: RawGuidanceVersion) -> Result<Self, MemoryError> {
        let guidance: Guidance = parse_json("guidance_versions", &r.guidance)?;
        guidance.validate().map_err(|e| corrupt("guidance_versions", e.to_string()))?;
        Ok(GuidanceVersionRow {
            version: r.version as u32,
            guidance,
            feedback_id: r.feedback_id,
            created_at_ms: r.created_at_ms,
        })
    }
}

impl TryFrom<RawFeedback> for FeedbackRow {
    type Error = MemoryError;
    fn try_from(r: RawFeedback) -> Result<Self, MemoryError> {
        Ok(FeedbackRow {
            id: r.id,
            channel: Channel::parse(&r.channel)?,
            changed: parse_json("feedback", &r.changed)?,
            clamped: parse_json("feedback", &r.clamped)?,
            text: r.text,
            parser: r.parser,
            understood: r.understood,
            guidance_version: r.guidance_version as u32,
            error: r.error,
            received_at_ms: r.received_at_ms,
        })
    }
}

impl TryFrom<RawStep> for StepRow {
    type Error = MemoryError;
    fn try_from(r: RawStep) -> Result<Self, MemoryError> {
        Ok(StepRow {
            seq: r.seq as u64,
            t: r.t,
            observation: parse_json("steps", &r.observation)?,
            guidance_version: r.guidance_version as u32,
            sources: Sources {
                rl: pair(r.rl_vx, r.rl_vy),
                lm: pair(r.lm_vx, r.lm_vy),
                weights: pair(r.w_rl, r.w_lm),
                lm_age_s: r.lm_age_s,
            },
            vx: r.vx,
            vy: r.vy,
            linear_x: r.linear_x,
            linear_y: r.linear_y,
            angular_z: r.angular_z,
            safety: r.safety.parse().map_err(|e: String| corrupt("steps", e))?,
            latency_us: r.latency_us as u64,
            created_at_ms: r.created_at_ms,
        })
    }
}

impl TryFrom<RawDemonstration> for Demonstration {
    type Error = MemoryError;
    fn try_from(r: RawDemonstration) -> Result<Self, MemoryError> {
        let norm = match r.norm.as_str() {
            "pedestrian_first" => Norm::PedestrianFirst,
            "robot_first" => Norm::RobotFirst,
            other => return Err(corrupt("demonstrations", format!("norm `{other}`"))),
        };
        Ok(Demonstration {
            method: r
                .method
                .parse()
                .map_err(|e: crate::control::UnknownMethod| corrupt("demonstrations", e.to_string()))?,
            seed: r.seed as u64,
            step: r.step as u64,
            situation: Situation {
                task: r.task.parse().map_err(|e: String| corrupt("demonstrations", e))?,
                target_distance: r.target_distance,
                nearest_gap: r.nearest_gap,
                nearest_bearing: r.nearest_bearing,
                social_distance: r.social_distance,
                max_speed: r.max_speed,
                norm,
            },
            forward: r.forward,
            lateral: r.lateral,
        })
    }
}

row_struct! {
/// One stored LLM call, as `salm calls` reads it back.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LlmCallRow {
    pub role: String,
    pub model: String,
    pub started_at_ms: i64,
    pub latency_ms: i64,
    pub attempts: i64,
    pub prompt_tokens: Option<i64>,
    pub completion_tokens: Option<i64>,
    pub outcome: String,
    pub error: Option<String>,
}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stored_method_or_safety_rule_is_read_back_typed_and_an_unknown_one_is_corruption() {
        let episode = |method: &str| RawEpisode {
            id: "e1".into(),
            token_sha256: "00".into(),
            task: "p2p".into(),
            method: method.into(),
            mode: "realtime".into(),
            llm: "offline".into(),
            landmarks: "{}".into(),
            kinematics: None,
            status: "active".into(),
            created_at_ms: 0,
            ended_at_ms: None,
            client_addr: Some("10.0.0.7".into()),
            watch_token_sha256: None,
            protections: None,
        };
        assert_eq!(
            EpisodeRow::try_from(episode("orca-social")).unwrap().client_addr,
            "10.0.0.7".parse().ok()
        );
        assert_eq!(EpisodeRow::try_from(episode("orca-social")).unwrap().method, Method::OrcaSocial);
        let err = EpisodeRow::try_from(episode("sarl")).unwrap_err();
        assert!(
            matches!(&err, MemoryError::Corrupt { table: "episodes", reason } if reason.contains("sarl")),
            "{err}"
        );

        let step = |safety: &str| RawStep {
            seq: 0,
            t: 0.0,
            observation: r#"{"t":0,"robot":{"px":0,"py":0,"vx":0,"vy":0,"radius":0.3},"humans":[]}"#.into(),
            guidance_version: 1,
            rl_vx: None,
            rl_vy: None,
            lm_vx: None,
            lm_vy: None,
            w_rl: None,
            w_lm: None,
            lm_age_s: None,
            vx: 0.0,
            vy: 0.0,
            linear_x: None,
            linear_y: None,
            angular_z: None,
            safety: safety.into(),
            latency_us: 1,
            created_at_ms: 0,
        };
        assert_eq!(StepRow::try_from(step("pedestrian_first")).unwrap().safety, SafetyRule::PedestrianFirst);
        assert!(matches!(StepRow::try_from(step("brake")), Err(MemoryError::Corrupt { table: "steps", .. })));
    }
}
