//! crowdsim: a fast, deterministic crowd simulator for socially-aware navigation.
//!
//! Pure and synchronous: no async, no I/O beyond parsing scenario text handed to it, no network.
//! Humans move by ORCA (RVO2 semantics); the robot is driven by a `Policy`; the paper's two tasks
//! (point-to-point and human following) come with the language events that change guidance mid-task,
//! and the metrics that judge an episode against the ground-truth guidance.

pub mod baselines;
pub mod cadrl;
pub mod crowd;
pub mod env;
pub mod features;
pub mod geometry;
pub mod guidance;
pub mod kinematics;
pub mod language;
pub mod metrics;
pub mod observation;
pub mod orca;
pub mod policy;
pub mod render;
pub mod scenario;
pub mod srnn;
pub mod task;

pub use geometry::Vec2;
pub use guidance::{Field, Guidance, GuidancePatch, Norm, Point, Task};
pub use kinematics::{Drive, Kinematics, Twist};
pub use observation::{HumanState, Observation, RobotState};
pub use policy::Policy;

/// The control period, seconds: the paper's and CrowdNav's 0.25 s. Scenarios default to it, and so do
/// the server's navigators; everything that plans ahead takes the configured period, not this.
pub const CONTROL_TICK_S: f64 = 0.25;
