//! The navigation contract, below everything that implements it and above the blocks it reports
//! on: the `Navigator` trait every method implements, what one tick returns (`Decision`, `Sources`),
//! the language cycle's trace, the realtime/lockstep `Mode`, and the one registry of methods
//! (`Method`: names, parsing, and what each needs). Model modules (`rlnm`, `cadrl`, `srnn`) and
//! `navigator::language` implement `Navigator`; `navigator` assembles them; the episode actor and
//! the harness drive them.

use std::fmt;
use std::str::FromStr;

use crowdsim::{Guidance, Observation, Twist, Vec2};
use serde::{Deserialize, Serialize};

use crate::fusion::safety::{self, SafetyRule};

/// Where the command came from, per block (absent when the block did not run). Velocities are
/// `[vx, vy]` here because this is a wire and storage type; inside, velocities are `Vec2`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Sources {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rl: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lm: Option<[f64; 2]>,
    /// Fusion weights `(s1, s2)` applied to `(rl, lm)`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<[f64; 2]>,
    /// Age of the language result used, seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lm_age_s: Option<f64>,
}

impl Sources {
    /// Only an RL proposal (the single-policy methods).
    pub fn rl(proposal: Option<Vec2>) -> Self {
        Self { rl: proposal.map(wire), ..Default::default() }
    }
}

/// A velocity as the wire and storage carry it.
pub fn wire(v: Vec2) -> [f64; 2] {
    [v.x, v.y]
}

/// One tick's output. `velocity` has passed the safety filter: the world-frame velocity the robot
/// will move at.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub velocity: Vec2,
    pub sources: Sources,
    pub safety: SafetyRule,
    /// The body-frame twist the base drives, when it is not `velocity` seen from the body (a
    /// unicycle's, `navigator::unicycle`); `None` for a holonomic robot.
    pub twist: Option<Twist>,
}

impl Decision {
    /// The twist the base executes: the unicycle's own, or `velocity` in the body frame of a robot
    /// at `heading` (0 when the observation had none).
    pub fn twist(&self, heading: Option<f64>) -> Twist {
        self.twist.unwrap_or_else(|| Twist::holonomic(self.velocity, heading.unwrap_or(0.0)))
    }
}

/// Why the robot did what it did: the latest language cycle's traces (prompt, raw answer, parsed
/// result, timings), as `GET /v1/episodes/{id}` shows them.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct NavigatorTrace {
    /// Observation time the cycle was computed for, seconds.
    pub t: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lnm: Option<crate::llm::BlockTrace>,
    /// The LFM's graph of thoughts, every thought with its inputs, text and score.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lfm: Option<crate::lfm::GraphTrace>,
    /// The weights the cycle produced, before ageing.
    pub weights: [f64; 2],
}

#[async_trait::async_trait]
pub trait Navigator: Send {
    fn method(&self) -> Method;
    /// Forget per-episode state.
    fn reset(&mut self);
    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision;
    /// The latest language cycle's traces; `None` for methods without language blocks.
    fn trace(&self) -> Option<NavigatorTrace> {
        None
    }
}

/// The decision of a method with one learned proposal (`sa-rlnm`, `navistar`, `cadrl`, `srnn`): the
/// proposal within the speed limit, reported as `rl`; no proposal (the model failed) is a stop.
pub fn single_proposal(proposal: Option<Vec2>, guidance: &Guidance) -> Decision {
    let (velocity, safety) = safety::limit(proposal.unwrap_or(Vec2::new(f64::NAN, f64::NAN)), guidance);
    Decision { velocity, sources: Sources::rl(proposal), safety, twist: None }
}

/// How an episode's navigator meets the language blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// A command goes back at once; language results are used while fresh.
    Realtime,
    /// Each step waits for the language blocks (the paper's setting).
    Lockstep,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

impl FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "realtime" => Ok(Mode::Realtime),
            "lockstep" => Ok(Mode::Lockstep),
            other => Err(format!("unknown mode `{other}` (expected realtime or lockstep)")),
        }
    }
}

/// An ONNX model a method needs loaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Model {
    /// The guidance-conditioned RLNM.
    Rlnm,
    /// The NaviSTAR variant, trained on fixed default guidance.
    Navistar,
    Cadrl,
    Srnn,
}

impl Model {
    pub fn label(self) -> &'static str {
        match self {
            Model::Rlnm => "RLNM",
            Model::Navistar => "NaviSTAR",
            Model::Cadrl => "CADRL",
            Model::Srnn => "SRNN",
        }
    }
}

/// Every navigation method: the paper's pipeline, its ablations and the baselines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Straight to the target at the speed limit.
    Linear,
    /// CrowdNav's ORCA robot (goal only, as the paper ran it).
    Orca,
    /// ORCA with the guidance's social distance and speed limit.
    OrcaSocial,
    SocialForce,
    /// CADRL's value network with a one-step lookahead.
    Cadrl,
    /// DS-RNN's structural-RNN policy.
    Srnn,
    /// The LNM alone.
    SaLnm,
    /// The RLNM alone.
    SaRlnm,
    /// The RLNM trained on default guidance.
    Navistar,
    /// RLNM and LNM fused with fixed weights.
    SaLfm,
    /// The paper's pipeline: RLNM and LNM fused by the LFM's weights.
    Salm,
}

impl Method {
    pub const ALL: [Method; 11] = [
        Method::Linear,
        Method::Orca,
        Method::OrcaSocial,
        Method::SocialForce,
        Method::Cadrl,
        Method::Srnn,
        Method::SaLnm,
        Method::SaRlnm,
        Method::Navistar,
        Method::SaLfm,
        Method::Salm,
    ];

    /// Every method's name, in `ALL`'s order.
    pub const NAMES: [&'static str; 11] = [
        "linear",
        "orca",
        "orca-social",
        "social-force",
        "cadrl",
        "srnn",
        "sa-lnm",
        "sa-rlnm",
        "navistar",
        "sa-lfm",
        "salm",
    ];

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// The ONNX model it runs, if any.
    pub fn model(self) -> Option<Model> {
        match self {
            Method::SaRlnm | Method::SaLfm | Method::Salm => Some(Model::Rlnm),
            Method::Navistar => Some(Model::Navistar),
            Method::Cadrl => Some(Model::Cadrl),
            Method::Srnn => Some(Model::Srnn),
            Method::Linear | Method::Orca | Method::OrcaSocial | Method::SocialForce | Method::SaLnm => None,
        }
    }

    /// Whether it runs the language blocks (LNM, LFM) every cycle.
    pub fn uses_language(self) -> bool {
        matches!(self, Method::SaLnm | Method::SaLfm | Method::Salm)
    }

    /// The `crowdsim::baselines` policy it is, if it is one.
    pub fn baseline(self) -> Option<&'static str> {
        match self {
            Method::Linear | Method::Orca | Method::OrcaSocial | Method::SocialForce => Some(self.name()),
            _ => None,
        }
    }

    /// Whether it can drive a robot of `kind`, and why not. Every method drives a holonomic robot;
    /// a unicycle is driven through the twist tracking (`navigator::unicycle`) by the baselines and
    /// SALM's blocks, whose proposals are wishes the tracking follows, but not by the learned
    /// baselines: CADRL, SRNN and NaviSTAR are policies trained for a holonomic robot, and a
    /// unicycle would not be the robot they were trained for.
    pub fn drives(self, kind: crowdsim::Drive) -> Result<(), String> {
        match (kind, self) {
            (crowdsim::Drive::Unicycle, Method::Cadrl | Method::Srnn | Method::Navistar) => Err(format!(
                "`{}` is a policy trained for a holonomic robot and has no unicycle model; it does not drive a unicycle",
                self.name()
            )),
            _ => Ok(()),
        }
    }
}

impl fmt::Display for Method {
    /// The name, padded like a string (`{:<14}`).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.name())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown method `{0}` (known: {known})", known = Method::NAMES.join(", "))]
pub struct UnknownMethod(pub String);

impl FromStr for Method {
    type Err = UnknownMethod;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::NAMES
            .iter()
            .position(|n| *n == s)
            .map(|i| Self::ALL[i])
            .ok_or_else(|| UnknownMethod(s.to_string()))
    }
}

impl Serialize for Method {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Method {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_methods_round_trip_in_order() {
        for (i, m) in Method::ALL.iter().enumerate() {
            assert_eq!(*m as usize, i, "ALL is in declaration order");
            assert_eq!(m.name().parse::<Method>(), Ok(*m));
        }
        let err = "sarl".parse::<Method>().unwrap_err().to_string();
        assert!(err.contains("sarl") && err.contains("salm") && err.contains("srnn"), "{err}");
    }

    #[test]
    fn the_baselines_are_crowdsims() {
        let ours: Vec<&str> = Method::ALL.iter().filter_map(|m| m.baseline()).collect();
        assert_eq!(ours, crowdsim::baselines::NAMES);
        assert!(Method::ALL.iter().all(|m| m.baseline().is_none() || m.model().is_none()));
    }
}
