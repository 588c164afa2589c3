//! Kinematics over the real server: a unicycle robot driven through a crowd by `salm robot`
//! reaches its goal on twists it can drive; every command's twist agrees with its world-frame
//! velocity and the robot's heading; a unicycle episode refuses an observation without a heading
//! and a method trained for a holonomic robot; and a command that expires stops the base.

use crate::common;
use crate::support::scripted_llm::{Reply, ScriptedLlm};

use std::f64::consts::FRAC_PI_2;
use std::time::Duration;

use crowdsim::scenario::Scenario;
use crowdsim::{Drive, Task};
use salm::llm::{BackendPreset, LlmConfig};
use salm::robot_client::episode::{self, RobotPlan};
use serde_json::json;

#[tokio::test]
async fn a_unicycle_robot_driven_through_a_crowd_by_salm_robot_reaches_its_goal() {
    let t = common::start().await;
    let scenario = Scenario::default_circle().with_kinematics(Drive::Unicycle);
    let plan = RobotPlan { method: Some("orca-social".into()), ..RobotPlan::new(Task::P2p, 3) };
    let run = episode::run(&t.base, &scenario, &plan).await.unwrap();
    println!(
        "unicycle p2p seed 3: {:?} in {} steps, SS {:.1}",
        run.outcome, run.metrics.steps, run.metrics.ss
    );
    assert_eq!(run.outcome, crowdsim::metrics::Outcome::Success);
    let limit = crowdsim::kinematics::DEFAULT_MAX_ANGULAR_SPEED;
    let mut turned = false;
    for s in &run.steps {
        let theta = s.theta.expect("a unicycle sends its heading");
        assert_eq!(s.linear_y, 0.0, "step {}: a unicycle does not move sideways", s.step);
        assert!(s.angular_z.abs() <= limit + 1e-12, "step {}: turns at {}", s.step, s.angular_z);
        assert!((0.0..=s.max_speed + 1e-12).contains(&s.linear_x), "step {}: {}", s.step, s.linear_x);
        // The world-frame velocity is the twist driven by CrowdNav's rule: turn, then move.
        let heading = theta + s.angular_z * 0.25;
        let (vx, vy) = (s.linear_x * heading.cos(), s.linear_x * heading.sin());
        assert!((vx - s.vx).abs() < 1e-9 && (vy - s.vy).abs() < 1e-9, "step {}: {s:?}", s.step);
        turned |= s.angular_z.abs() > 0.1;
    }
    assert!(turned, "crossing a crowd, the robot turned");
}

#[tokio::test]
async fn every_command_carries_a_twist_that_agrees_with_its_velocity_and_the_heading() {
    let t = common::start().await;
    let (id, token, created) =
        t.create(json!({"task": "p2p", "goal": {"x": 5.0, "y": 2.0}, "method": "linear"})).await;
    assert_eq!(created["kinematics"]["kind"], "holonomic");
    let mut ws = t.ws(&id, &token).await;
    // A holonomic robot facing +y: its twist is the velocity seen from its body.
    let mut obs = common::observation(0.0, 0);
    obs["robot"]["theta"] = json!(FRAC_PI_2);
    common::send(&mut ws, &obs).await;
    let c = common::next_of(&mut ws, "command").await;
    let (vx, vy) = (c["vx"].as_f64().unwrap(), c["vy"].as_f64().unwrap());
    assert!(vx > 0.5, "{c}");
    assert!((c["linear_x"].as_f64().unwrap() - vy).abs() < 1e-12, "{c}");
    assert!((c["linear_y"].as_f64().unwrap() + vx).abs() < 1e-12, "{c}");
    assert_eq!(c["angular_z"], 0.0);
    assert_eq!(c["valid_for_s"], 0.5, "two control ticks by default");
    // Without a heading, the twist is along the world axes.
    common::send(&mut ws, &common::observation(0.25, 0)).await;
    let c = common::next_of(&mut ws, "command").await;
    assert_eq!((c["linear_x"].clone(), c["linear_y"].clone()), (c["vx"].clone(), c["vy"].clone()));

    // A unicycle facing +y asked to go toward +x turns first.
    let (id, token, created) = t
        .create(json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "linear",
                       "kinematics": {"kind": "unicycle", "max_angular_speed": 1.0}}))
        .await;
    assert_eq!(created["kinematics"]["kind"], "unicycle");
    assert_eq!(created["kinematics"]["max_angular_speed"], 1.0);
    let mut ws = t.ws(&id, &token).await;
    common::send(&mut ws, &obs).await;
    let c = common::next_of(&mut ws, "command").await;
    assert_eq!(c["linear_y"], 0.0);
    let w = c["angular_z"].as_f64().unwrap();
    assert!((-1.0..0.0).contains(&w), "turns clockwise within its limit: {c}");
    assert_eq!(c["linear_x"], 0.0, "the heading error is too large to drive: {c}");
    assert_eq!((c["vx"].clone(), c["vy"].clone()), (json!(0.0), json!(0.0)));
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["kinematics"]["kind"], "unicycle");
}

#[tokio::test]
async fn a_unicycle_episode_refuses_an_observation_without_a_heading_and_stays_connected() {
    let t = common::start().await;
    let (id, token, _) = t
        .create(json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca",
                       "kinematics": {"kind": "unicycle"}}))
        .await;
    let mut ws = t.ws(&id, &token).await;
    common::send(&mut ws, &common::observation(0.0, 1)).await;
    let e = common::next_of(&mut ws, "error").await;
    assert_eq!(e["code"], "heading_required", "{e}");
    assert!(e["message"].as_str().unwrap().contains("robot.theta"), "{e}");
    let mut obs = common::observation(0.25, 1);
    obs["robot"]["theta"] = json!(0.0);
    common::send(&mut ws, &obs).await;
    let c = common::next_of(&mut ws, "command").await;
    assert_eq!(c["t"], 0.25);
    // A heading that is not a number in range is refused like any other value.
    obs["t"] = json!(0.5);
    obs["robot"]["theta"] = json!(1e9);
    common::send(&mut ws, &obs).await;
    assert_eq!(common::next_of(&mut ws, "error").await["code"], "out_of_range");
}

#[tokio::test]
async fn a_unicycle_episode_refuses_a_policy_trained_for_a_holonomic_robot_and_bad_limits() {
    let t = common::start().await;
    let create = |body: serde_json::Value| t.http.post(t.url("/v1/episodes")).json(&body).send();
    for method in ["cadrl", "srnn", "navistar"] {
        let resp = create(json!({"task": "p2p", "goal": {"x": 1.0, "y": 0.0}, "method": method,
                                 "kinematics": {"kind": "unicycle"}}))
        .await
        .unwrap();
        assert_eq!(resp.status(), 422, "{method}");
        let body: serde_json::Value = resp.json().await.unwrap();
        assert_eq!(body["error"]["code"], "unknown_method");
        assert!(body["error"]["message"].as_str().unwrap().contains("holonomic"), "{body}");
    }
    for (limits, field) in [
        (json!({"kind": "unicycle", "max_angular_speed": -1.0}), "max_angular_speed"),
        (json!({"kind": "unicycle", "max_linear_accel": 1000.0}), "max_linear_accel"),
    ] {
        let resp =
            create(json!({"task": "p2p", "goal": {"x": 1.0, "y": 0.0}, "kinematics": limits})).await.unwrap();
        assert_eq!(resp.status(), 422);
        let body: serde_json::Value = resp.json().await.unwrap();
        assert!(body["error"]["message"].as_str().unwrap().contains(field), "{body}");
    }
    let resp = create(json!({"task": "p2p", "kinematics": {"kind": "tank"}})).await.unwrap();
    assert_eq!(resp.status(), 422);
}

/// A short explicit scene: the robot 6 m from its goal, one pedestrian crossing well clear.
const SHORT_TRIP: &str = r#"
time_limit = 10.0
[robot]
start = [0.0, -3.0]
goal = [0.0, 3.0]
[[humans]]
start = [-4.0, 4.0]
goal = [4.0, 4.0]
"#;

/// A language model that takes 0.2 s to answer: its LNM says go straight up (to the goal).
fn slow_model(body: &serde_json::Value, _: usize) -> Reply {
    let content = match body["response_format"]["json_schema"]["name"].as_str().unwrap_or_default() {
        "lnm_velocity" => json!({"vx": 0.0, "vy": 1.0}),
        _ => {
            json!({"understood": "", "task": null, "goal": null, "landmark": null, "social_distance_m": null,
                    "max_speed": null, "norm": null, "follow_distance_m": null})
        }
    };
    Reply::content(&content.to_string()).after(Duration::from_millis(200))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stale_command_stops_salm_robots_base() {
    // Each command waits 0.2 s for the model (lockstep) and is valid for 0.05 s: after the first,
    // none arrives in time, and the base stops and stays stopped.
    let llm = ScriptedLlm::start_fn(slow_model).await;
    let mut cfg = LlmConfig::for_preset(BackendPreset::Vllm, "scripted");
    cfg.base_url = llm.base_url.clone();
    let t = common::start_on_llm(cfg, |s| {
        s.default_mode = salm::control::Mode::Lockstep;
        s.command_valid_for_s = 0.05;
    })
    .await;
    let scenario = Scenario::from_toml(SHORT_TRIP, "short.toml").unwrap();
    let plan =
        RobotPlan { method: Some("sa-lnm".into()), stop_when_stale: true, ..RobotPlan::new(Task::P2p, 0) };
    let run = episode::run(&t.base, &scenario, &plan).await.unwrap();
    println!("stale: {} commands, {} stale stops, {} late", run.commands, run.stale_stops, run.late_commands);
    assert_eq!(run.commands, 1, "only the first command, which nothing came before, was in time");
    assert_eq!(run.stale_stops, run.metrics.steps - 1);
    assert!(run.late_commands > 0, "the late commands were dropped");
    for s in run.steps.iter().filter(|s| s.stale) {
        assert_eq!((s.vx, s.vy, s.linear_x, s.angular_z), (0.0, 0.0, 0.0, 0.0), "step {}", s.step);
    }
    // It moved on its one command only.
    assert!(run.metrics.path_length_m <= 0.25 + 1e-9, "{}", run.metrics.path_length_m);
    assert_eq!(run.outcome, crowdsim::metrics::Outcome::Timeout);
    // The same trip waiting for every command gets there.
    let waiting = RobotPlan { stop_when_stale: false, ..plan };
    let run = episode::run(&t.base, &scenario, &waiting).await.unwrap();
    assert_eq!((run.outcome, run.stale_stops), (crowdsim::metrics::Outcome::Success, 0));
}

#[tokio::test]
async fn a_restarted_server_revives_a_unicycle_episode_as_a_unicycle() {
    let t = common::start().await;
    let limits = json!({"kind": "unicycle", "max_angular_speed": 0.8, "max_linear_accel": 1.0, "max_angular_accel": 0.0});
    let body = json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "linear", "kinematics": limits});
    let (id, token, _) = t.create(body).await;
    let dir = t.dir;
    t.server.shutdown().await;

    let settings = common::settings(&dir.path().join("salm.db"));
    let t = common::start_in(dir, settings).await;
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["kinematics"], limits);
    let mut ws = t.ws(&id, &token).await;
    common::send(&mut ws, &common::observation(0.0, 0)).await;
    assert_eq!(common::next_of(&mut ws, "error").await["code"], "heading_required");
    let mut obs = common::observation(0.0, 0);
    obs["robot"]["theta"] = json!(FRAC_PI_2);
    common::send(&mut ws, &obs).await;
    let c = common::next_of(&mut ws, "command").await;
    assert_eq!(c["angular_z"], -0.8, "turning toward the goal at the stored limit: {c}");
    t.server.shutdown().await;
}
