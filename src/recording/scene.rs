//! One step as Foxglove draws it: the `foxglove.SceneUpdate` of the robot, the pedestrians, the
//! user, the goal, the landmarks and the social-distance ring, and the robot's
//! `foxglove.PoseInFrame`. Every message has every field Foxglove's schema requires (an empty list
//! where a primitive is unused). Only drawing lives here: which steps are drawn, and when, is the
//! recording's.

use std::collections::BTreeMap;

use crowdsim::{Guidance, Observation, Point};
use serde_json::{Map, Value, json};

use super::WORLD_FRAME;

/// Height of the cylinders that stand for the robot and the pedestrians, metres (the scene is
/// flat; the height only makes them visible from the side).
const BODY_HEIGHT_M: f64 = 1.0;
/// Segments of the social-distance ring: smooth at the radii guidance allows (up to a few metres).
const RING_SEGMENTS: usize = 48;
/// Speeds below this draw no velocity arrow, m/s.
const STILL_MPS: f64 = 1e-6;

const ROBOT: [f64; 4] = [0.12, 0.42, 0.85, 1.0];
const PEDESTRIAN: [f64; 4] = [0.55, 0.55, 0.55, 1.0];
const USER: [f64; 4] = [0.1, 0.7, 0.3, 1.0];
const GOAL: [f64; 4] = [0.9, 0.2, 0.2, 0.9];
const RING: [f64; 4] = [1.0, 0.6, 0.0, 0.9];
const COMMAND: [f64; 4] = [0.95, 0.85, 0.1, 1.0];
const LANDMARK: [f64; 4] = [0.6, 0.3, 0.8, 0.9];
const LABEL: [f64; 4] = [1.0, 1.0, 1.0, 1.0];

/// `{sec, nsec}` of a time in nanoseconds, as Foxglove's `time` type has it.
pub fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// The heading the robot is drawn with: its velocity's direction while it moves, else `last`.
pub fn heading(obs: &Observation, last: f64) -> f64 {
    let (vx, vy) = (obs.robot.vx, obs.robot.vy);
    if vx.hypot(vy) > STILL_MPS { vy.atan2(vx) } else { last }
}

/// The robot's pose in the world frame.
pub fn robot_pose(obs: &Observation, yaw: f64, stamp_ns: u64) -> Value {
    json!({
        "timestamp": time(stamp_ns),
        "frame_id": WORLD_FRAME,
        "pose": pose(obs.robot.px, obs.robot.py, 0.0, yaw),
    })
}

/// What one step draws.
pub struct Step<'a> {
    pub observation: &'a Observation,
    /// The guidance the command was decided under (goal, social distance, user).
    pub guidance: Option<&'a Guidance>,
    /// The commanded world-frame velocity.
    pub command: [f64; 2],
    pub yaw: f64,
    pub landmarks: &'a BTreeMap<String, Point>,
}

/// The scene at one step. It replaces the previous step's scene: every entity drawn before is
/// deleted first, so a pedestrian who left the robot's view leaves the scene too.
pub fn scene_update(step: &Step<'_>, stamp_ns: u64) -> Value {
    let obs = step.observation;
    let user = obs.user_id.or(step.guidance.and_then(|g| g.user_id));
    let mut entities = Vec::with_capacity(obs.humans.len() + 3);

    let mut robot = entity("robot", stamp_ns);
    let (px, py, r) = (obs.robot.px, obs.robot.py, obs.robot.radius);
    push(&mut robot, "cylinders", body(px, py, r, step.yaw, ROBOT));
    let [vx, vy] = step.command;
    let speed = vx.hypot(vy);
    if speed > STILL_MPS {
        // The arrow is as long as one second at the commanded velocity.
        push(
            &mut robot,
            "arrows",
            json!({
                "pose": pose(px, py, BODY_HEIGHT_M, vy.atan2(vx)),
                "shaft_length": speed * 0.8,
                "shaft_diameter": 0.05,
                "head_length": speed * 0.2,
                "head_diameter": 0.12,
                "color": color(COMMAND),
            }),
        );
    }
    if let Some(g) = step.guidance {
        push(&mut robot, "lines", ring(px, py, r + g.social_distance_m));
    }
    entities.push(robot);

    for h in &obs.humans {
        let is_user = Some(h.id) == user;
        let mut e = entity(&format!("human/{}", h.id), stamp_ns);
        push(
            &mut e,
            "cylinders",
            body(h.px, h.py, h.radius, h.vy.atan2(h.vx), if is_user { USER } else { PEDESTRIAN }),
        );
        let label = if is_user { format!("user {}", h.id) } else { h.id.to_string() };
        push(&mut e, "texts", text(h.px, h.py, BODY_HEIGHT_M + 0.3, &label));
        entities.push(e);
    }

    if let Some(goal) = step.guidance.and_then(|g| g.goal) {
        let mut e = entity("goal", stamp_ns);
        push(
            &mut e,
            "spheres",
            json!({"pose": pose(goal.x, goal.y, 0.15, 0.0), "size": vector(0.3, 0.3, 0.3), "color": color(GOAL)}),
        );
        push(&mut e, "texts", text(goal.x, goal.y, 0.6, "goal"));
        entities.push(e);
    }

    if !step.landmarks.is_empty() {
        let mut e = entity("landmarks", stamp_ns);
        for (name, p) in step.landmarks {
            push(
                &mut e,
                "cubes",
                json!({"pose": pose(p.x, p.y, 0.1, 0.0), "size": vector(0.2, 0.2, 0.2), "color": color(LANDMARK)}),
            );
            push(&mut e, "texts", text(p.x, p.y, 0.5, name));
        }
        entities.push(e);
    }

    json!({
        // Type 1: every entity on the topic older than this update.
        "deletions": [{"timestamp": time(stamp_ns), "type": 1, "id": ""}],
        "entities": entities,
    })
}

/// A `foxglove.SceneEntity` with every list empty.
fn entity(id: &str, stamp_ns: u64) -> Value {
    let mut e = Map::new();
    e.insert("timestamp".into(), time(stamp_ns));
    e.insert("frame_id".into(), WORLD_FRAME.into());
    e.insert("id".into(), id.into());
    e.insert("lifetime".into(), json!({"sec": 0, "nsec": 0}));
    e.insert("frame_locked".into(), false.into());
    for list in
        ["metadata", "arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"]
    {
        e.insert(list.into(), Value::Array(Vec::new()));
    }
    Value::Object(e)
}

fn push(entity: &mut Value, list: &str, primitive: Value) {
    if let Some(items) = entity[list].as_array_mut() {
        items.push(primitive);
    }
}

/// A standing cylinder of radius `r` at `(x, y)`.
fn body(x: f64, y: f64, r: f64, yaw: f64, rgba: [f64; 4]) -> Value {
    json!({
        "pose": pose(x, y, BODY_HEIGHT_M / 2.0, yaw),
        "size": vector(2.0 * r, 2.0 * r, BODY_HEIGHT_M),
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": color(rgba),
    })
}

/// A closed circle of radius `r` around `(x, y)`, on the ground.
fn ring(x: f64, y: f64, r: f64) -> Value {
    let points: Vec<Value> = (0..RING_SEGMENTS)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / RING_SEGMENTS as f64;
            vector(x + r * a.cos(), y + r * a.sin(), 0.02)
        })
        .collect();
    json!({
        // Type 1: LINE_LOOP.
        "type": 1,
        "pose": pose(0.0, 0.0, 0.0, 0.0),
        "thickness": 0.03,
        "scale_invariant": false,
        "points": points,
        "color": color(RING),
        "colors": [],
        "indices": [],
    })
}

fn text(x: f64, y: f64, z: f64, text: &str) -> Value {
    json!({
        "pose": pose(x, y, z, 0.0),
        "billboard": true,
        "font_size": 14.0,
        "scale_invariant": true,
        "color": color(LABEL),
        "text": text,
    })
}

/// A pose at `(x, y, z)` turned by `yaw` about the z axis (REP-103: counter-clockwise from +x).
fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Value {
    let half = yaw / 2.0;
    json!({
        "position": vector(x, y, z),
        "orientation": {"x": 0.0, "y": 0.0, "z": half.sin(), "w": half.cos()},
    })
}

fn vector(x: f64, y: f64, z: f64) -> Value {
    json!({"x": x, "y": y, "z": z})
}

fn color([r, g, b, a]: [f64; 4]) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Read from JSON, as the memory holds it.
    fn observation() -> Observation {
        serde_json::from_value(json!({
            "t": 1.5,
            "robot": {"px": 1.0, "py": 2.0, "vx": 0.0, "vy": 0.5, "radius": 0.3},
            "humans": [{"id": 4, "px": 3.0, "py": 2.0, "vx": -0.5, "vy": 0.0, "radius": 0.3},
                       {"id": 7, "px": 0.0, "py": 4.0, "vx": 0.0, "vy": 0.0, "radius": 0.3}],
            "user_id": 7,
        }))
        .unwrap()
    }

    #[test]
    fn the_scene_draws_each_person_the_goal_and_a_ring_at_the_social_distance_from_the_robots_edge() {
        let obs = observation();
        let mut g = Guidance::default_for(crowdsim::Task::P2p);
        g.goal = Some(Point { x: 5.0, y: -1.0 });
        g.social_distance_m = 1.2;
        let landmarks = BTreeMap::new();
        let step = Step {
            observation: &obs,
            guidance: Some(&g),
            command: [0.3, 0.4],
            yaw: 0.0,
            landmarks: &landmarks,
        };
        let scene = scene_update(&step, 1_500_000_000);
        let ids: Vec<&str> =
            scene["entities"].as_array().unwrap().iter().map(|e| e["id"].as_str().unwrap()).collect();
        assert_eq!(ids, ["robot", "human/4", "human/7", "goal"]);
        let robot = &scene["entities"][0];
        assert_eq!(robot["timestamp"], json!({"sec": 1, "nsec": 500_000_000}));
        let ring = &robot["lines"][0]["points"];
        let (x, y) = (ring[0]["x"].as_f64().unwrap(), ring[0]["y"].as_f64().unwrap());
        assert!(((x - 1.0).hypot(y - 2.0) - 1.5).abs() < 1e-9, "radius 0.3 + 1.2");
        assert!(
            (robot["arrows"][0]["shaft_length"].as_f64().unwrap()
                + robot["arrows"][0]["head_length"].as_f64().unwrap()
                - 0.5)
                .abs()
                < 1e-9
        );
        assert_eq!(scene["entities"][2]["texts"][0]["text"], "user 7");
        assert_eq!(scene["entities"][3]["spheres"][0]["pose"]["position"]["x"], 5.0);
    }

    #[test]
    fn the_pose_faces_where_the_robot_moves_and_keeps_its_heading_when_it_stops() {
        let mut obs = observation();
        let yaw = heading(&obs, 0.0);
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let pose = robot_pose(&obs, yaw, 0);
        let q = &pose["pose"]["orientation"];
        assert!((q["z"].as_f64().unwrap() - (std::f64::consts::FRAC_PI_4).sin()).abs() < 1e-12);
        assert_eq!(pose["frame_id"], WORLD_FRAME);
        obs.robot.vy = 0.0;
        assert_eq!(heading(&obs, yaw), yaw);
    }
}
