//! `social-force`: Helbing and Molnar's social force model for the robot. A driving force relaxes the
//! velocity toward the target at the speed limit; each human pushes back with an exponential
//! repulsion over the surface gap, offset by the active social distance so a larger requested
//! distance pushes harder. Constants follow CrowdNav's SocialForce policy (A = 2, B = 1, relaxation
//! 1/KI with KI = 1).

use crate::geometry::{Vec2, clamp_norm};
use crate::guidance::Guidance;
use crate::observation::Observation;
use crate::policy::Policy;
use crate::task::navigation_target;

const A: f64 = 2.0;
const B: f64 = 1.0;
const KI: f64 = 1.0;

pub struct SocialForce {
    time_step: f64,
}

impl SocialForce {
    pub fn new(time_step: f64) -> Self {
        Self { time_step }
    }
}

impl Policy for SocialForce {
    fn name(&self) -> &str {
        "social-force"
    }

    fn act(&mut self, obs: &Observation, guidance: &Guidance) -> Vec2 {
        let Some(target) = navigation_target(obs, guidance) else { return Vec2::zeros() };
        let p = obs.robot.position();
        let v = obs.robot.velocity();
        let desired = super::toward(p, target, guidance.max_speed, self.time_step);
        let mut force = (desired - v) * KI;
        let user = obs.user_id.or(guidance.user_id);
        for h in &obs.humans {
            let diff = p - h.position();
            let dist = diff.norm().max(1e-6);
            let keep = if Some(h.id) == user { 0.0 } else { guidance.social_distance_m };
            let gap = dist - h.radius - obs.robot.radius - keep;
            force += diff / dist * (A * (-gap / B).exp());
        }
        clamp_norm(v + force * self.time_step, guidance.max_speed)
    }
}
