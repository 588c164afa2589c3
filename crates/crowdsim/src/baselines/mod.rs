//! Baseline robot policies, selectable by name: `linear` (straight at the target), `orca` (CrowdNav's
//! ORCA robot, as the paper runs it: only the task target from the guidance), `orca-social` (the
//! same solver honouring the social distance and speed limit) and `social-force` (Helbing's social
//! force model). All read the target from `task::navigation_target`.

mod linear;
mod orca;
mod social_force;

pub use linear::Linear;
pub use orca::OrcaPolicy;
pub use social_force::SocialForce;

use crate::policy::Policy;

/// The names `by_name` accepts.
pub const NAMES: &[&str] = &["linear", "orca", "orca-social", "social-force"];

/// The baseline called `name`, for a control period of `time_step` seconds.
pub fn by_name(name: &str, time_step: f64) -> Option<Box<dyn Policy>> {
    match name {
        "linear" => Some(Box::new(Linear { time_step })),
        "orca" => Some(Box::new(OrcaPolicy::crowdnav(time_step))),
        "orca-social" => Some(Box::new(OrcaPolicy::social(time_step))),
        "social-force" => Some(Box::new(SocialForce::new(time_step))),
        _ => None,
    }
}

/// Velocity toward `target` at up to `max_speed`, slowing so one step does not overshoot.
pub(crate) fn toward(from: crate::Vec2, target: crate::Vec2, max_speed: f64, time_step: f64) -> crate::Vec2 {
    let d = target - from;
    let dist = d.norm();
    if dist < 1e-9 {
        return crate::Vec2::zeros();
    }
    d / dist * max_speed.min(dist / time_step)
}
