//! The safety filter: the one place velocities are bounded. Whatever a policy, planner or LLM
//! proposed, what comes out is finite and no faster than the active speed limit, and the command says
//! which rule acted. Rules that need the scene (pedestrian-first stop, one-step collision check)
//! extend `SafetyRule` here so every caller gets them.

use crowdsim::{Guidance, Vec2, geometry};
use serde::Serialize;

/// Which rule of the safety filter shaped the command, if any.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SafetyRule {
    /// The proposed velocity went out unchanged.
    None,
    /// The proposal was faster than the speed limit and was scaled down to it.
    SpeedLimit,
    /// The proposal was NaN or infinite; the robot stops.
    NonFinite,
}

/// `proposal` made safe under `guidance`: finite, `|v| <= guidance.max_speed`.
pub fn limit(proposal: Vec2, guidance: &Guidance) -> (Vec2, SafetyRule) {
    if !geometry::is_finite(proposal) {
        return (Vec2::zeros(), SafetyRule::NonFinite);
    }
    let max = guidance.max_speed.max(0.0);
    if proposal.norm() > max {
        (geometry::clamp_norm(proposal, max), SafetyRule::SpeedLimit)
    } else {
        (proposal, SafetyRule::None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crowdsim::Task;

    #[test]
    fn a_nan_proposal_becomes_a_stop() {
        let g = Guidance::default_for(Task::P2p);
        assert_eq!(limit(Vec2::new(f64::NAN, 0.0), &g), (Vec2::zeros(), SafetyRule::NonFinite));
    }

    #[test]
    fn a_fast_proposal_is_scaled_to_the_limit() {
        let mut g = Guidance::default_for(Task::P2p);
        g.max_speed = 0.5;
        let (v, rule) = limit(Vec2::new(3.0, 4.0), &g);
        assert_eq!(rule, SafetyRule::SpeedLimit);
        assert!(v.norm() <= 0.5 + 1e-12);
    }

    #[test]
    fn a_zero_speed_limit_stops_the_robot() {
        let mut g = Guidance::default_for(Task::P2p);
        g.max_speed = 0.0;
        assert_eq!(limit(Vec2::new(0.2, 0.0), &g).0, Vec2::zeros());
    }
}
