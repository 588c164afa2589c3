//! `linear`: drive straight at the target at the speed limit, ignoring everyone. The floor every
//! other method must beat, and a check that the task rules work.

use crate::geometry::Vec2;
use crate::guidance::Guidance;
use crate::observation::Observation;
use crate::policy::Policy;
use crate::task::navigation_target;

pub struct Linear {
    pub time_step: f64,
}

impl Policy for Linear {
    fn name(&self) -> &str {
        "linear"
    }

    fn act(&mut self, obs: &Observation, guidance: &Guidance) -> Vec2 {
        match navigation_target(obs, guidance) {
            Some(target) => super::toward(obs.robot.position(), target, guidance.max_speed, self.time_step),
            None => Vec2::zeros(),
        }
    }
}
