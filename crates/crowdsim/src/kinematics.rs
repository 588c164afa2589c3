//! Robot kinematics: how a command becomes motion, and the body-frame twist a base executes.
//!
//! `Holonomic` (CrowdNav's default) moves at any world-frame velocity. `Unicycle` (a differential
//! drive) turns and drives along its heading, by CrowdNav's unicycle rule: within a step it first
//! turns by the step's angle (`angular_z * dt`), then moves along the new heading at `linear_x`.
//! `Twist` is the body-frame command a base takes on `cmd_vel` (REP-103: `linear_x` forward,
//! `linear_y` to the left, `angular_z` counter-clockwise, m/s and rad/s). `track` turns a
//! world-frame wish into the twist a unicycle drives, within the speed, turn-rate and
//! acceleration limits; `executed` is the world-frame velocity a twist becomes over one step.
//! Nothing here judges safety: the service's filter judges what `executed` says the robot will do.

use serde::{Deserialize, Serialize};

use crate::geometry::Vec2;

/// How the robot's base moves.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Drive {
    /// Any world-frame velocity at once (CrowdNav's holonomic robot).
    #[default]
    Holonomic,
    /// A differential drive: forward speed and turn rate only, `linear_y` always 0.
    Unicycle,
}

impl Drive {
    pub fn as_str(self) -> &'static str {
        match self {
            Drive::Holonomic => "holonomic",
            Drive::Unicycle => "unicycle",
        }
    }
}

impl std::fmt::Display for Drive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

impl std::str::FromStr for Drive {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "holonomic" => Ok(Drive::Holonomic),
            "unicycle" => Ok(Drive::Unicycle),
            other => Err(format!("unknown kinematics `{other}` (expected holonomic or unicycle)")),
        }
    }
}

/// CrowdNav's unicycle robot turns at most pi/4 per 0.25 s step (its action space's rotations):
/// pi rad/s.
pub const DEFAULT_MAX_ANGULAR_SPEED: f64 = std::f64::consts::PI;
/// Nav2's velocity smoother defaults (`max_accel: [2.5, 0.0, 3.2]`): m/s^2 and rad/s^2.
pub const DEFAULT_MAX_LINEAR_ACCEL: f64 = 2.5;
pub const DEFAULT_MAX_ANGULAR_ACCEL: f64 = 3.2;
/// Beyond this heading error (after the step's turn) a unicycle turns before it drives: CrowdNav's
/// largest rotation per step.
pub const ROTATE_IN_PLACE_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// Turn rates above this (rad/s) are a unit mistake, not a robot.
pub const MAX_ANGULAR_SPEED_LIMIT: f64 = 20.0;
/// Accelerations above this (m/s^2, rad/s^2) are a unit mistake.
pub const MAX_ACCEL_LIMIT: f64 = 50.0;

/// A robot's kinematics and the limits its base keeps: what, beside the guidance's speed limit,
/// bounds every command. Accelerations bound speeding up and turning faster; slowing down and a
/// stop are never delayed (the safety filter may stop the robot at once). An acceleration of 0
/// means no limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Kinematics {
    #[serde(default)]
    pub kind: Drive,
    /// Largest turn rate, rad/s (unicycle).
    #[serde(default = "default_max_angular_speed")]
    pub max_angular_speed: f64,
    /// Largest forward acceleration, m/s^2 (unicycle; 0: none).
    #[serde(default = "default_max_linear_accel")]
    pub max_linear_accel: f64,
    /// Largest angular acceleration, rad/s^2 (unicycle; 0: none).
    #[serde(default = "default_max_angular_accel")]
    pub max_angular_accel: f64,
}

// The defaults as serde takes them, here and in a scenario's `[robot]` table.
pub(crate) fn default_max_angular_speed() -> f64 {
    DEFAULT_MAX_ANGULAR_SPEED
}
pub(crate) fn default_max_linear_accel() -> f64 {
    DEFAULT_MAX_LINEAR_ACCEL
}
pub(crate) fn default_max_angular_accel() -> f64 {
    DEFAULT_MAX_ANGULAR_ACCEL
}

impl Default for Kinematics {
    fn default() -> Self {
        Kinematics::of(Drive::Holonomic)
    }
}

impl Kinematics {
    /// `kind` with the default limits.
    pub fn of(kind: Drive) -> Self {
        Kinematics {
            kind,
            max_angular_speed: DEFAULT_MAX_ANGULAR_SPEED,
            max_linear_accel: DEFAULT_MAX_LINEAR_ACCEL,
            max_angular_accel: DEFAULT_MAX_ANGULAR_ACCEL,
        }
    }

    pub fn is_unicycle(&self) -> bool {
        self.kind == Drive::Unicycle
    }

    /// The limits checked: a turn rate in (0, 20] rad/s, accelerations in [0, 50]. Returns the
    /// offending field's name and why.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let in_range = |v: f64, lo_open: bool, hi: f64| {
            v.is_finite() && v <= hi && if lo_open { v > 0.0 } else { v >= 0.0 }
        };
        if !in_range(self.max_angular_speed, true, MAX_ANGULAR_SPEED_LIMIT) {
            return Err((
                "max_angular_speed",
                format!("= {} must be in (0, {MAX_ANGULAR_SPEED_LIMIT}] rad/s", self.max_angular_speed),
            ));
        }
        for (name, v) in
            [("max_linear_accel", self.max_linear_accel), ("max_angular_accel", self.max_angular_accel)]
        {
            if !in_range(v, false, MAX_ACCEL_LIMIT) {
                return Err((name, format!("= {v} must be in [0, {MAX_ACCEL_LIMIT}] (0: no limit)")));
            }
        }
        Ok(())
    }
}

/// A body-frame velocity command (REP-103): m/s forward and to the left, rad/s counter-clockwise.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear_x: f64,
    pub linear_y: f64,
    pub angular_z: f64,
}

impl Twist {
    pub const STOP: Twist = Twist { linear_x: 0.0, linear_y: 0.0, angular_z: 0.0 };

    /// A holonomic robot's twist for world-frame `velocity` at `heading`: the velocity seen from the
    /// robot's body, no turn. A robot that sends no heading gets its twist along the world axes
    /// (heading 0).
    pub fn holonomic(velocity: Vec2, heading: f64) -> Twist {
        let (s, c) = heading.sin_cos();
        Twist {
            linear_x: c * velocity.x + s * velocity.y,
            linear_y: -s * velocity.x + c * velocity.y,
            angular_z: 0.0,
        }
    }

    pub fn is_finite(&self) -> bool {
        self.linear_x.is_finite() && self.linear_y.is_finite() && self.angular_z.is_finite()
    }
}

/// `angle` wrapped into (-pi, pi].
pub fn wrap_angle(angle: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let a = angle.rem_euclid(tau);
    if a > std::f64::consts::PI { a - tau } else { a }
}

/// The heading of world-frame direction `v`, radians.
pub fn heading_of(v: Vec2) -> f64 {
    v.y.atan2(v.x)
}

/// The world-frame velocity `twist` becomes over a step of `dt` from `heading`: a holonomic robot
/// moves at the body velocity turned into the world frame; a unicycle turns first, then moves
/// along its new heading (CrowdNav's rule).
pub fn executed(twist: Twist, heading: f64, kind: Drive, dt: f64) -> Vec2 {
    match kind {
        Drive::Holonomic => {
            let (s, c) = heading.sin_cos();
            Vec2::new(c * twist.linear_x - s * twist.linear_y, s * twist.linear_x + c * twist.linear_y)
        }
        Drive::Unicycle => {
            let (s, c) = (heading + twist.angular_z * dt).sin_cos();
            Vec2::new(c, s) * twist.linear_x
        }
    }
}

/// `target`, reached from `previous` by at most `step` when it is faster (or turns the other
/// way); slowing down toward it is immediate. `step <= 0` is no limit.
fn ramp(previous: f64, target: f64, step: f64) -> f64 {
    if step <= 0.0 || !previous.is_finite() {
        return target;
    }
    let from = if previous * target < 0.0 { 0.0 } else { previous };
    if target.abs() <= from.abs() { target } else { from + (target - from).clamp(-step, step) }
}

/// The twist a unicycle at `heading`, last commanded `previous`, drives to follow world-frame
/// `wish` over one step of `dt`: it turns toward the wish as fast as `limits` allow, drives
/// forward at the wish's speed along its heading (projected: no faster than the wish's component
/// along it, and not at all while the heading error after the turn exceeds
/// `ROTATE_IN_PLACE_RAD`), never faster than `max_speed`. A wish of (near) zero is a stop.
/// `linear_y` is always 0; the result is finite for finite input.
pub fn track(
    wish: Vec2,
    heading: f64,
    previous: Twist,
    max_speed: f64,
    limits: &Kinematics,
    dt: f64,
) -> Twist {
    let speed = wish.norm();
    if !(speed > 1e-9 && speed.is_finite() && heading.is_finite() && dt > 0.0) {
        return Twist::STOP;
    }
    let max_w = limits.max_angular_speed.max(0.0);
    let error = wrap_angle(heading_of(wish) - heading);
    let turn = (error / dt).clamp(-max_w, max_w);
    let angular_z = ramp(previous.angular_z, turn, limits.max_angular_accel * dt).clamp(-max_w, max_w);
    let left = wrap_angle(error - angular_z * dt);
    let forward = if left.abs() > ROTATE_IN_PLACE_RAD { 0.0 } else { speed * left.cos() };
    let forward = forward.clamp(0.0, max_speed.max(0.0));
    let linear_x =
        ramp(previous.linear_x, forward, limits.max_linear_accel * dt).clamp(0.0, max_speed.max(0.0));
    Twist { linear_x, linear_y: 0.0, angular_z }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    const DT: f64 = 0.25;

    fn unicycle() -> Kinematics {
        Kinematics::of(Drive::Unicycle)
    }

    #[test]
    fn a_holonomic_twist_is_the_velocity_seen_from_the_body() {
        let v = Vec2::new(0.3, 0.4);
        let t = Twist::holonomic(v, FRAC_PI_2);
        assert!((t.linear_x - 0.4).abs() < 1e-12 && (t.linear_y + 0.3).abs() < 1e-12, "{t:?}");
        assert_eq!(t.angular_z, 0.0);
        assert!((executed(t, FRAC_PI_2, Drive::Holonomic, DT) - v).norm() < 1e-12);
        assert_eq!(Twist::holonomic(v, 0.0), Twist { linear_x: 0.3, linear_y: 0.4, angular_z: 0.0 });
    }

    #[test]
    fn a_unicycle_facing_its_wish_drives_straight_at_it() {
        let t = track(
            Vec2::new(0.0, 0.8),
            FRAC_PI_2,
            Twist { linear_x: 0.8, ..Twist::STOP },
            1.0,
            &unicycle(),
            DT,
        );
        assert!((t.linear_x - 0.8).abs() < 1e-12 && t.angular_z.abs() < 1e-12 && t.linear_y == 0.0, "{t:?}");
        assert!((executed(t, FRAC_PI_2, Drive::Unicycle, DT) - Vec2::new(0.0, 0.8)).norm() < 1e-12);
    }

    #[test]
    fn a_unicycle_turns_in_place_before_it_drives_away_from_its_heading() {
        // The wish is behind the robot: it turns at its limit and does not drive.
        let fast = Kinematics { max_angular_accel: 0.0, ..unicycle() };
        let t = track(Vec2::new(-1.0, 0.0), 0.0, Twist::STOP, 1.0, &fast, DT);
        assert_eq!(t.linear_x, 0.0);
        assert!((t.angular_z.abs() - PI).abs() < 1e-12, "{t:?}");
        assert_eq!(executed(t, 0.0, Drive::Unicycle, DT), Vec2::zeros());
        // A small error is turned away within the step, and the robot drives along the wish.
        let t = track(Vec2::new(1.0, 0.2), 0.0, Twist { linear_x: 1.0, ..Twist::STOP }, 1.0, &fast, DT);
        let v = executed(t, 0.0, Drive::Unicycle, DT);
        assert!((heading_of(v) - 0.2f64.atan()).abs() < 1e-9 && (v.norm() - 1.0).abs() < 1e-12, "{v:?}");
    }

    #[test]
    fn speed_turn_rate_and_acceleration_stay_within_the_limits() {
        let k = unicycle();
        let mut twist = Twist::STOP;
        let mut heading: f64 = 0.0;
        for step in 0..200 {
            let wish = Vec2::new((step as f64 * 0.37).cos(), (step as f64 * 0.53).sin()) * 2.0;
            let next = track(wish, heading, twist, 0.7, &k, DT);
            assert!(next.is_finite() && next.linear_y == 0.0);
            assert!((0.0..=0.7).contains(&next.linear_x), "{next:?}");
            assert!(next.angular_z.abs() <= k.max_angular_speed + 1e-12, "{next:?}");
            if next.linear_x > twist.linear_x {
                assert!(next.linear_x - twist.linear_x <= k.max_linear_accel * DT + 1e-12);
            }
            // Turning faster gains at most the step's worth (a reversal brakes to 0 at once first).
            let from = if next.angular_z * twist.angular_z < 0.0 { 0.0 } else { twist.angular_z.abs() };
            assert!(next.angular_z.abs() - from <= k.max_angular_accel * DT + 1e-12, "{twist:?} -> {next:?}");
            heading = wrap_angle(heading + next.angular_z * DT);
            twist = next;
        }
        // A stop is never delayed.
        let moving = Twist { linear_x: 0.7, linear_y: 0.0, angular_z: 1.0 };
        assert_eq!(track(Vec2::zeros(), 0.0, moving, 0.7, &k, DT), Twist::STOP);
    }

    #[test]
    fn a_unicycle_reaches_a_point_behind_it() {
        let k = unicycle();
        let (mut p, mut heading, mut twist) = (Vec2::zeros(), FRAC_PI_4, Twist::STOP);
        let goal = Vec2::new(-3.0, -2.0);
        for _ in 0..200 {
            if (goal - p).norm() < 0.1 {
                break;
            }
            twist = track(crate::geometry::clamp_norm(goal - p, 1.0), heading, twist, 1.0, &k, DT);
            p += executed(twist, heading, Drive::Unicycle, DT) * DT;
            heading = wrap_angle(heading + twist.angular_z * DT);
        }
        assert!((goal - p).norm() < 0.1, "{p:?}");
    }

    #[test]
    fn limits_are_checked_and_kinds_parse() {
        assert!(unicycle().validate().is_ok());
        assert_eq!(
            Kinematics { max_angular_speed: 0.0, ..unicycle() }.validate().unwrap_err().0,
            "max_angular_speed"
        );
        assert_eq!(
            Kinematics { max_linear_accel: f64::NAN, ..unicycle() }.validate().unwrap_err().0,
            "max_linear_accel"
        );
        assert_eq!(
            Kinematics { max_angular_accel: -1.0, ..unicycle() }.validate().unwrap_err().0,
            "max_angular_accel"
        );
        assert_eq!("unicycle".parse::<Drive>(), Ok(Drive::Unicycle));
        assert!("tank".parse::<Drive>().unwrap_err().contains("tank"));
        assert!(
            (wrap_angle(3.0 * PI) - PI).abs() < 1e-12 && (wrap_angle(-FRAC_PI_2) + FRAC_PI_2).abs() < 1e-12
        );
        let k: Kinematics = serde_json::from_str(r#"{"kind":"unicycle"}"#).unwrap();
        assert_eq!(k, unicycle());
    }
}
