//! The `Policy` trait: observation + guidance -> velocity. Baselines implement it here; the SALM
//! service's navigators wrap it. A policy may keep state across ticks (history, warm starts), which
//! `reset` clears at the start of an episode.

use crate::geometry::Vec2;
use crate::guidance::Guidance;
use crate::observation::Observation;

pub trait Policy: Send {
    /// The method name as selected on the command line and in the API (`orca`, `linear`, ...).
    fn name(&self) -> &str;

    /// Forget per-episode state.
    fn reset(&mut self) {}

    /// The velocity command (m/s, world frame) for this tick. It may exceed the speed limit or even
    /// be non-finite: the caller's safety check is the one place velocities are bounded.
    fn act(&mut self, obs: &Observation, guidance: &Guidance) -> Vec2;
}
