//! A unicycle robot behind any navigator that proposes world-frame velocities: the inner
//! navigator's velocity is a wish, the twist tracking (`crowdsim::kinematics::track`) turns it into
//! the twist a differential drive executes within the speed, turn-rate and acceleration limits
//! (rotate-then-drive where the heading error is large), and the safety filter judges the velocity
//! the robot will actually move at, not the wish. The decision carries that twist and that velocity.
//!
//! It does not make a holonomic policy into a unicycle one: which methods it wraps is
//! `Method::drives`' call.

use crowdsim::kinematics::{self, Drive, Kinematics, Twist};
use crowdsim::{Guidance, Observation, Vec2};

use crate::control::{Decision, Method, Navigator, NavigatorTrace};
use crate::fusion::safety;

pub struct UnicycleNavigator {
    inner: Box<dyn Navigator>,
    limits: Kinematics,
    time_step: f64,
    /// The twist sent last: where the acceleration limits start from.
    last: Twist,
}

impl UnicycleNavigator {
    pub fn new(inner: Box<dyn Navigator>, limits: Kinematics, time_step: f64) -> Self {
        Self { inner, limits, time_step, last: Twist::STOP }
    }
}

#[async_trait::async_trait]
impl Navigator for UnicycleNavigator {
    fn method(&self) -> Method {
        self.inner.method()
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.last = Twist::STOP;
    }

    fn trace(&self) -> Option<NavigatorTrace> {
        self.inner.trace()
    }

    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision {
        let wish = self.inner.decide(obs, guidance).await;
        // The observation was checked to carry the heading; without one the robot is stopped.
        let Some(heading) = obs.robot.theta.filter(|t| t.is_finite()) else {
            self.last = Twist::STOP;
            return Decision { velocity: Vec2::zeros(), twist: Some(Twist::STOP), ..wish };
        };
        let (dt, limits, last) = (self.time_step, self.limits, self.last);
        let twist_for = |v: Vec2| kinematics::track(v, heading, last, guidance.max_speed, &limits, dt);
        let executed = |v: Vec2| kinematics::executed(twist_for(v), heading, Drive::Unicycle, dt);
        let (chosen, safety) = if self.inner.method().uses_language() {
            // The language methods' full filter, again, on what the robot will do; the other
            // proposals are the fallbacks it may choose from.
            let alternatives: Vec<Vec2> = [wish.sources.rl, wish.sources.lm]
                .into_iter()
                .flatten()
                .map(|[x, y]| Vec2::new(x, y))
                .collect();
            let (v, rule) =
                safety::filter_executed(wish.velocity, &alternatives, obs, guidance, dt, &executed);
            (v, if rule == safety::SafetyRule::None { wish.safety } else { rule })
        } else {
            // The single-policy methods' filter is the speed limit, which the tracking keeps.
            (wish.velocity, wish.safety)
        };
        let twist = twist_for(chosen);
        let velocity = kinematics::executed(twist, heading, Drive::Unicycle, dt);
        // Finite and within the limits by construction; checked again as the invariant says.
        let (velocity, twist) = if safety::limit(velocity, guidance).1 == safety::SafetyRule::None
            && twist.is_finite()
            && twist.angular_z.abs() <= limits.max_angular_speed
        {
            (velocity, twist)
        } else {
            (Vec2::zeros(), Twist::STOP)
        };
        self.last = twist;
        Decision { velocity, twist: Some(twist), safety, sources: wish.sources }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Decision;
    use crate::fusion::safety::SafetyRule;
    use crowdsim::{HumanState, RobotState, Task};

    /// Always proposes the same world-frame velocity, as a planner would.
    struct Wants(Vec2, Method);

    #[async_trait::async_trait]
    impl Navigator for Wants {
        fn method(&self) -> Method {
            self.1
        }
        fn reset(&mut self) {}
        async fn decide(&mut self, _: &Observation, guidance: &Guidance) -> Decision {
            let (velocity, safety) = safety::limit(self.0, guidance);
            Decision { velocity, sources: crate::control::Sources::rl(Some(self.0)), safety, twist: None }
        }
    }

    fn obs(theta: Option<f64>, humans: Vec<HumanState>) -> Observation {
        Observation {
            t: 0.0,
            robot: RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta },
            humans,
            user_id: None,
        }
    }

    fn unicycle(wish: Vec2, method: Method) -> UnicycleNavigator {
        UnicycleNavigator::new(Box::new(Wants(wish, method)), Kinematics::of(Drive::Unicycle), 0.25)
    }

    #[tokio::test]
    async fn the_twist_drives_the_velocity_the_command_reports() {
        let g = Guidance::default_for(Task::P2p);
        let mut nav = unicycle(Vec2::new(0.0, 1.0), Method::Linear);
        let mut theta = 0.0;
        for _ in 0..8 {
            let d = nav.decide(&obs(Some(theta), vec![]), &g).await;
            let twist = d.twist.expect("a unicycle's decision carries its twist");
            assert_eq!(twist.linear_y, 0.0);
            let turned = theta + twist.angular_z * 0.25;
            let along = Vec2::new(turned.cos(), turned.sin()) * twist.linear_x;
            assert!((along - d.velocity).norm() < 1e-12, "{d:?}");
            assert!(d.velocity.norm() <= g.max_speed + 1e-12);
            assert!(twist.angular_z.abs() <= crowdsim::kinematics::DEFAULT_MAX_ANGULAR_SPEED);
            theta = turned;
        }
        assert!((theta - std::f64::consts::FRAC_PI_2).abs() < 0.05, "it turned to face its wish: {theta}");
    }

    #[tokio::test]
    async fn the_filter_judges_the_turned_robot_not_the_wish() {
        // Driving at 1 m/s toward a pedestrian 0.85 m ahead, the wish veers 0.6 rad left. A
        // holonomic robot would clear them; the unicycle turns only 0.2 rad in the step (its angular
        // acceleration) and its forward motion would come too close: the filter, judging what the
        // robot does, falls back.
        let g = Guidance::default_for(Task::P2p);
        let ahead = HumanState { id: 1, px: 0.85, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3 };
        let wish = Vec2::new(0.6f64.cos(), 0.6f64.sin());
        let o = obs(Some(0.0), vec![ahead]);
        let driving = Twist { linear_x: 1.0, ..Twist::STOP };
        let limits = Kinematics::of(Drive::Unicycle);
        let tracked = kinematics::executed(
            kinematics::track(wish, 0.0, driving, 1.0, &limits, 0.25),
            0.0,
            Drive::Unicycle,
            0.25,
        );
        assert!(safety::predicted_gap(&o, wish, 0.25) >= safety::COLLISION_MARGIN);
        assert!(safety::predicted_gap(&o, tracked, 0.25) < safety::COLLISION_MARGIN);
        let mut nav = unicycle(wish, Method::SaLnm);
        nav.last = driving;
        let d = nav.decide(&o, &g).await;
        assert!(safety::predicted_gap(&o, d.velocity, 0.25) >= safety::COLLISION_MARGIN, "{d:?}");
        assert_eq!(d.safety, SafetyRule::CollisionFallback);
    }

    #[tokio::test]
    async fn without_a_heading_the_robot_stops() {
        let g = Guidance::default_for(Task::P2p);
        let d = unicycle(Vec2::new(1.0, 0.0), Method::Orca).decide(&obs(None, vec![]), &g).await;
        assert_eq!((d.velocity, d.twist), (Vec2::zeros(), Some(Twist::STOP)));
    }
}
