//! The rules a scenario file must keep, checked once it is parsed (`Scenario::validate`): finite and
//! positive values, one crowd form, placements that can be drawn, a user that exists, obstacles
//! with vertices, and explicit starts that do not overlap. Each broken rule names its key.

use super::{CrowdKind, RobotPlacement, Scenario, ScenarioError};
use crate::geometry::Vec2;

impl Scenario {
    /// Every rule a scenario file must keep, in a fixed order: the first one broken is reported.
    pub(super) fn validate(&self, file: &str) -> Result<(), ScenarioError> {
        let c = Checks { file };
        self.check_clock_and_agents(&c)?;
        self.check_crowd_form(&c)?;
        self.check_explicit_humans(&c)?;
        c.probability("language.feedback_probability", self.language.feedback_probability)?;
        self.check_robot_placement(&c)?;
        self.check_crowd_motion(&c)?;
        self.check_user_index(&c)?;
        self.check_obstacles_and_landmarks(&c)?;
        self.check_orca(&c)?;
        self.check_start_overlaps(&c)
    }

    /// The time step and limit, the robot's and the user's discs and speeds, the robot's points.
    fn check_clock_and_agents(&self, c: &Checks) -> Result<(), ScenarioError> {
        c.positive("time_step", self.time_step)?;
        c.positive("time_limit", self.time_limit)?;
        if self.time_step > 1.0 {
            return Err(c.bad("time_step", "must be at most 1 s"));
        }
        c.positive("robot.radius", self.robot.radius)?;
        c.positive("robot.v_pref", self.robot.v_pref)?;
        c.positive("user.radius", self.user.radius)?;
        c.positive("user.v_pref", self.user.v_pref)?;
        if let Some(p) = self.robot.start {
            c.finite_point("robot.start", p)?;
        }
        if let Some(p) = self.robot.goal {
            c.finite_point("robot.goal", p)?;
        }
        if let Err((key, message)) = self.robot.kinematics().validate() {
            return Err(c.bad(&format!("robot.{key}"), &message));
        }
        Ok(())
    }

    /// One form, generated or explicit, and a generated crowd's size, noise and circle.
    fn check_crowd_form(&self, c: &Checks) -> Result<(), ScenarioError> {
        match (&self.crowd, self.humans.is_empty()) {
            (Some(_), false) => return Err(c.bad("humans", "cannot be combined with [crowd]; use one form")),
            (None, true) => return Err(c.bad("humans", "is empty and there is no [crowd] table")),
            _ => {}
        }
        if let Some(crowd) = &self.crowd {
            c.positive("crowd.radius", crowd.radius)?;
            if crowd.humans > 256 {
                return Err(c.bad("crowd.humans", "must be at most 256"));
            }
            if !crowd.noise.is_finite() || crowd.noise < 0.0 {
                return Err(c.bad("crowd.noise", "must be a finite number >= 0"));
            }
            if crowd.radius < 2.0 {
                return Err(c.bad("crowd.radius", "must be at least 2 m to place the robot and the user"));
            }
        }
        Ok(())
    }

    /// Each explicit human's points, disc and speed; a user named only when there is one.
    fn check_explicit_humans(&self, c: &Checks) -> Result<(), ScenarioError> {
        for (i, h) in self.humans.iter().enumerate() {
            c.finite_point(&format!("humans[{i}].start"), h.start)?;
            c.finite_point(&format!("humans[{i}].goal"), h.goal)?;
            c.positive(&format!("humans[{i}].radius"), h.radius)?;
            c.positive(&format!("humans[{i}].v_pref"), h.v_pref)?;
        }
        if !self.user.present && self.user.human.is_some() {
            return Err(c.bad("user.human", "names a user but `user.present` is false"));
        }
        Ok(())
    }

    /// A drawn robot placement needs a circle-crossing crowd and draws its own start and goal.
    fn check_robot_placement(&self, c: &Checks) -> Result<(), ScenarioError> {
        if self.robot.placement == RobotPlacement::Fixed {
            return Ok(());
        }
        let name = if self.robot.placement == RobotPlacement::Circle { "circle" } else { "square" };
        if !self.crowd.as_ref().is_some_and(|crowd| crowd.kind == CrowdKind::CircleCrossing) {
            return Err(
                c.bad("robot.placement", &format!("`{name}` needs a [crowd] table of kind circle_crossing"))
            );
        }
        if self.robot.start.is_some() || self.robot.goal.is_some() {
            return Err(c.bad(
                "robot.placement",
                &format!("`{name}` draws the start and goal; drop robot.start and robot.goal"),
            ));
        }
        Ok(())
    }

    /// A generated crowd's placement margin and goal changes.
    fn check_crowd_motion(&self, c: &Checks) -> Result<(), ScenarioError> {
        let Some(crowd) = &self.crowd else { return Ok(()) };
        if !crowd.placement_margin.is_finite() || crowd.placement_margin < 0.0 {
            return Err(c.bad("crowd.placement_margin", "must be a finite number >= 0"));
        }
        if let Some(g) = &crowd.goal_changes {
            if let Some(every) = g.every_s {
                c.positive("crowd.goal_changes.every_s", every)?;
            }
            c.probability("crowd.goal_changes.chance", g.chance)?;
            c.probability("crowd.goal_changes.on_arrival_chance", g.on_arrival_chance)?;
        }
        Ok(())
    }

    /// The user, when named, is one of the explicit humans.
    fn check_user_index(&self, c: &Checks) -> Result<(), ScenarioError> {
        match self.user.human {
            Some(u) if u >= self.humans.len() => {
                Err(c.bad("user.human", &format!("is {u} but there are only {} humans", self.humans.len())))
            }
            _ => Ok(()),
        }
    }

    /// Obstacles with at least two finite vertices, landmarks at finite points.
    fn check_obstacles_and_landmarks(&self, c: &Checks) -> Result<(), ScenarioError> {
        for (i, o) in self.obstacles.iter().enumerate() {
            if o.vertices.len() < 2 {
                return Err(c.bad(&format!("obstacles[{i}].vertices"), "needs at least 2 vertices"));
            }
            for v in &o.vertices {
                c.finite_point(&format!("obstacles[{i}].vertices"), *v)?;
            }
        }
        for (name, p) in &self.landmarks {
            c.finite_point(&format!("landmarks.{name}"), *p)?;
        }
        Ok(())
    }

    /// The `[orca]` table's distances and horizons positive, its safety space not negative.
    fn check_orca(&self, c: &Checks) -> Result<(), ScenarioError> {
        let Some(o) = &self.orca else { return Ok(()) };
        for (key, v) in [
            ("orca.neighbor_dist", o.neighbor_dist),
            ("orca.time_horizon", o.time_horizon),
            ("orca.time_horizon_obst", o.time_horizon_obst),
        ] {
            if let Some(v) = v {
                c.positive(key, v)?;
            }
        }
        if let Some(v) = o.safety_space
            && (!v.is_finite() || v < 0.0)
        {
            return Err(c.bad("orca.safety_space", &format!("must be a finite number >= 0, got {v}")));
        }
        Ok(())
    }

    /// Explicit placements must not start overlapping.
    fn check_start_overlaps(&self, c: &Checks) -> Result<(), ScenarioError> {
        let mut discs: Vec<(String, Vec2, f64)> = self
            .humans
            .iter()
            .enumerate()
            .map(|(i, h)| (format!("humans[{i}].start"), Vec2::new(h.start[0], h.start[1]), h.radius))
            .collect();
        if let Some(p) = self.robot.start {
            discs.push(("robot.start".into(), Vec2::new(p[0], p[1]), self.robot.radius));
        }
        for i in 0..discs.len() {
            for j in i + 1..discs.len() {
                let (ka, pa, ra) = &discs[i];
                let (kb, pb, rb) = &discs[j];
                if (pa - pb).norm() < ra + rb {
                    return Err(c.bad(kb, &format!("overlaps {ka} at the start")));
                }
            }
        }
        Ok(())
    }
}

/// What a check needs to name a broken rule: the file, and how each kind of value is checked.
struct Checks<'a> {
    file: &'a str,
}

impl Checks<'_> {
    fn bad(&self, key: &str, message: &str) -> ScenarioError {
        ScenarioError::Invalid { file: self.file.into(), key: key.into(), message: message.into() }
    }

    fn positive(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        if !v.is_finite() || v <= 0.0 {
            Err(self.bad(key, &format!("must be a positive finite number, got {v}")))
        } else {
            Ok(())
        }
    }

    fn finite_point(&self, key: &str, p: [f64; 2]) -> Result<(), ScenarioError> {
        if p.iter().all(|c| c.is_finite()) {
            Ok(())
        } else {
            Err(self.bad(key, "must hold finite coordinates"))
        }
    }

    fn probability(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        if (0.0..=1.0).contains(&v) {
            Ok(())
        } else {
            Err(self.bad(key, &format!("must be a probability in [0, 1], got {v}")))
        }
    }
}
