//! The learned policies through the server where service robots spend most of their time: an empty
//! hallway, and a hallway with one person standing aside. A lockstep episode per method and goal,
//! the robot moved by each command it is sent (one control tick each), must reach its goal on a
//! nearly straight path, its first command pointing within 60 degrees of the goal. The models
//! trained with ten pedestrians in every episode drove about 130 degrees away from the goal with
//! nobody in view.

use crate::common;

use common::{Ws, next_of, send};
use crowdsim::Vec2;
use serde_json::{Value, json};

const TICK_S: f64 = 0.25;
/// Close enough to call the goal reached (the simulator's success rule: the robot's centre within
/// its radius of the goal).
const REACHED_M: f64 = 0.3;
const MAX_TICKS: usize = 60;

struct Trip {
    first_heading_error_deg: f64,
    reached_after: Option<usize>,
    path_m: f64,
}

fn observation(t: f64, robot: Vec2, velocity: Vec2, humans: &[Value]) -> Value {
    json!({"type": "observation", "t": t,
           "robot": {"px": robot.x, "py": robot.y, "vx": velocity.x, "vy": velocity.y, "radius": 0.3},
           "humans": humans})
}

/// Drives one lockstep episode of `method` from the origin to `goal` among `humans` (who stand
/// still), moving the robot by each command.
async fn drive(t: &common::TestServer, method: &str, goal: Vec2, humans: &[Value]) -> Trip {
    let (id, token, _) = t
        .create(
            json!({"task": "p2p", "goal": {"x": goal.x, "y": goal.y}, "method": method, "mode": "lockstep"}),
        )
        .await;
    let mut ws: Ws = t.ws(&id, &token).await;
    let (mut p, mut v) = (Vec2::zeros(), Vec2::zeros());
    let mut trip = Trip { first_heading_error_deg: f64::NAN, reached_after: None, path_m: 0.0 };
    for tick in 0..MAX_TICKS {
        send(&mut ws, &observation(tick as f64 * TICK_S, p, v, humans)).await;
        let cmd = next_of(&mut ws, "command").await;
        assert_eq!(cmd["method"], method);
        v = Vec2::new(cmd["vx"].as_f64().unwrap(), cmd["vy"].as_f64().unwrap());
        assert!(v.x.is_finite() && v.y.is_finite() && v.norm() <= 1.0 + 1e-9, "{cmd}");
        if tick == 0 {
            let to_goal = goal - p;
            trip.first_heading_error_deg = v.angle(&to_goal).to_degrees();
        }
        p += v * TICK_S;
        trip.path_m += v.norm() * TICK_S;
        if (goal - p).norm() < REACHED_M {
            trip.reached_after = Some(tick + 1);
            break;
        }
    }
    trip
}

fn check(method: &str, scene: &str, goal: Vec2, trip: &Trip) {
    let what = format!("{method}, {scene}, goal ({}, {})", goal.x, goal.y);
    eprintln!(
        "{what}: first command {:.0} degrees off, reached after {:?} ticks, path {:.2} m",
        trip.first_heading_error_deg, trip.reached_after, trip.path_m
    );
    assert!(
        trip.first_heading_error_deg < 60.0,
        "{what}: first command {:.0} degrees off",
        trip.first_heading_error_deg
    );
    let ticks = trip.reached_after.unwrap_or_else(|| panic!("{what}: goal not reached in {MAX_TICKS} ticks"));
    // The path to the point where the goal counts as reached is at least |goal| - REACHED_M long.
    // The bound is loose on purpose: it catches a policy that wanders (the old models drove away
    // from the goal); how straight each method goes is measured in docs/results.md.
    let straight = goal.norm() - REACHED_M;
    assert!(trip.path_m <= 1.3 * straight + 0.1, "{what}: path {:.2} m against {straight:.2} m", trip.path_m);
    assert!(ticks <= 40, "{what}: {ticks} ticks");
}

#[tokio::test]
async fn the_learned_policies_reach_a_goal_in_an_empty_hallway() {
    let t = common::start().await;
    for method in ["sa-rlnm", "navistar"] {
        for goal in [Vec2::new(4.0, 0.0), Vec2::new(0.0, 4.0)] {
            let trip = drive(&t, method, goal, &[]).await;
            check(method, "nobody in view", goal, &trip);
        }
    }
}

#[tokio::test]
async fn the_learned_policies_reach_a_goal_past_one_person_standing_aside() {
    let t = common::start().await;
    let person = [json!({"id": 7, "px": -3.0, "py": 3.0, "vx": 0.0, "vy": 0.0, "radius": 0.3})];
    for method in ["sa-rlnm", "navistar"] {
        for goal in [Vec2::new(4.0, 0.0), Vec2::new(0.0, 4.0)] {
            let trip = drive(&t, method, goal, &person).await;
            check(method, "one person standing at (-3, 3)", goal, &trip);
        }
    }
}
