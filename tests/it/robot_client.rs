//! `salm robot` and `salm loadtest` against the real server on 127.0.0.1:0 with a real SQLite file:
//! a simulated robot completes a P2P and an HF episode over REST and the WebSocket, every step it
//! took is in memory, scripted REST feedback changes the guidance the commands are made under, and
//! the load tool streams a few robots and accounts for every observation.

use crate::common;

use std::time::Duration;

use crowdsim::Task;
use crowdsim::scenario::Scenario;
use salm::robot_client::ClientError;
use salm::robot_client::episode::{self, Channel, RobotPlan, RobotRun};
use salm::robot_client::load::{self, LoadPlan};
use serde_json::Value;

fn plan(task: Task, seed: u64) -> RobotPlan {
    RobotPlan { method: Some("orca".into()), ..RobotPlan::new(task, seed) }
}

fn assert_completed(run: &RobotRun) {
    assert!(run.commands > 0);
    assert_eq!(run.observations, run.commands, "a command for every observation");
    assert_eq!(run.metrics.steps, run.commands, "every command moved the simulated robot");
    for s in &run.steps {
        assert!(s.vx.is_finite() && s.vy.is_finite(), "step {}: ({}, {})", s.step, s.vx, s.vy);
        assert!(s.vx.hypot(s.vy) <= s.max_speed + 1e-9, "step {} exceeds {} m/s", s.step, s.max_speed);
    }
}

/// Every stored step of `id`, paging through `GET /v1/episodes/{id}/memory` 25 at a time.
async fn stored_steps(t: &common::TestServer, run: &RobotRun) -> Vec<Value> {
    let mut steps = Vec::new();
    let mut after: Option<u64> = None;
    loop {
        let q = after.map(|a| format!("&after={a}")).unwrap_or_default();
        let page = get_as_admin(t, &format!("/v1/episodes/{}/memory?limit=25{q}", run.episode_id)).await;
        steps.extend(page["steps"].as_array().unwrap().iter().cloned());
        match page["next_after"].as_u64() {
            Some(a) => after = Some(a),
            None => break,
        }
    }
    steps
}

async fn get_as_admin(t: &common::TestServer, path: &str) -> Value {
    let resp = t.http.get(t.url(path)).bearer_auth(admin_token()).send().await.unwrap();
    assert_eq!(resp.status(), 200, "GET {path}");
    resp.json().await.unwrap()
}

/// The robot never shows its episode token, so the tests read memory with the admin token.
fn admin_token() -> &'static str {
    "robot-client-test-admin"
}

async fn server() -> common::TestServer {
    common::start_with(|s| s.admin_token = Some(salm::config::Secret(admin_token().into()))).await
}

async fn assert_stored(t: &common::TestServer, run: &RobotRun) {
    let stored = stored_steps(t, run).await;
    assert_eq!(stored.len(), run.commands, "every step is in memory");
    for (i, (row, step)) in stored.iter().zip(&run.steps).enumerate() {
        assert_eq!(row["seq"], i as u64);
        assert_eq!(row["t"].as_f64().unwrap(), step.t);
        assert_eq!(row["vx"].as_f64().unwrap(), step.vx);
        assert_eq!(row["vy"].as_f64().unwrap(), step.vy);
        assert_eq!(row["guidance_version"], step.guidance_version);
    }
}

#[tokio::test]
async fn a_simulated_robot_completes_a_p2p_episode_and_every_step_is_in_memory() {
    let t = server().await;
    let run = episode::run(&t.base, &Scenario::default_circle(), &plan(Task::P2p, 3)).await.unwrap();
    println!("p2p seed 3: {:?} in {} steps, SS {:.1}", run.outcome, run.metrics.steps, run.metrics.ss);
    assert_completed(&run);
    assert_eq!(run.method, "orca");
    // Seed 3's user says "Stay 0.5 meters away from pedestrians." mid-task: a `feedback` frame.
    let said =
        run.feedback.iter().find(|f| f.channel == Channel::Ws).expect("the simulator's feedback was sent");
    assert_eq!(said.changed, vec!["social_distance_m".to_string()]);
    assert!(
        run.steps[said.step..]
            .iter()
            .all(|s| s.guidance_version == said.version && s.social_distance_m == 0.5)
    );
    assert_stored(&t, &run).await;
    let view = get_as_admin(&t, &format!("/v1/episodes/{}", run.episode_id)).await;
    assert_eq!(view["status"], "ended", "the robot deletes its episode at the end");
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_simulated_robot_completes_an_hf_episode_following_its_user() {
    let t = server().await;
    let run = episode::run(&t.base, &Scenario::default_circle(), &plan(Task::Hf, 1)).await.unwrap();
    println!("hf seed 1: {:?} in {} steps, SS {:.1}", run.outcome, run.metrics.steps, run.metrics.ss);
    assert_completed(&run);
    assert_eq!(run.task, Task::Hf);
    assert!(run.guidance.user_id.is_some(), "the episode knows whom to follow");
    assert_stored(&t, &run).await;
    t.server.shutdown().await;
}

#[tokio::test]
async fn rest_feedback_mid_episode_raises_the_social_distance_and_the_robot_keeps_it() {
    let t = server().await;
    let scenario = Scenario::default_circle();
    // Seed 4 has no feedback of the simulator's own, so the scripted sentence is the only change.
    let seed = 4;
    let at = 15;
    // `orca-social` honours the social distance (the paper's `orca` takes only the goal).
    let social = || RobotPlan { method: Some("orca-social".into()), ..RobotPlan::new(Task::P2p, seed) };
    let baseline = episode::run(&t.base, &scenario, &social()).await.unwrap();
    let mut asked = social();
    asked.feedback_at = vec![(at, "keep at least 1.5 m from people".into())];
    let with = episode::run(&t.base, &scenario, &asked).await.unwrap();
    assert_completed(&with);
    assert_eq!(with.feedback.len(), 1, "{:?}", with.feedback);

    let said = with.feedback.iter().find(|f| f.channel == Channel::Rest).expect("the REST feedback was sent");
    assert_eq!(said.step, at);
    assert_eq!(said.changed, vec!["social_distance_m".to_string()]);
    let before = with.steps[at - 1].guidance_version;
    assert_eq!(said.version, before + 1, "one new guidance version");
    assert_eq!(with.steps[at].guidance_version, said.version, "the next command is made under it");
    assert_eq!(with.steps[at].social_distance_m, 1.5);
    assert!(with.steps[..at].iter().all(|s| s.social_distance_m < 1.5));
    assert_eq!(with.guidance.social_distance_m, 1.5);

    let share_without = baseline.share_closer_than(1.5, at);
    let share_with = with.share_closer_than(1.5, at);
    println!(
        "guidance version {} -> {} at step {at}; seed {seed}, from step {at}: share of steps with a pedestrian closer than 1.5 m: \
         without feedback {share_without:.3} ({} steps, {:?}), with feedback {share_with:.3} ({} steps, {:?})",
        before,
        said.version,
        baseline.steps.len(),
        baseline.outcome,
        with.steps.len(),
        with.outcome
    );
    // Without the feedback the robot does pass closer than 1.5 m (so the comparison means something),
    // and the feedback at least halves how often.
    assert!(share_without > 0.5, "seed {seed} no longer tests the feedback: {share_without}");
    assert!(share_with < share_without / 2.0, "{share_with} vs {share_without}");
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_bad_server_answer_is_an_error_naming_what_was_wrong() {
    let t = server().await;
    let mut unknown = plan(Task::P2p, 0);
    unknown.method = Some("teleport".into());
    let err = episode::run(&t.base, &Scenario::default_circle(), &unknown).await.unwrap_err();
    assert!(
        matches!(&err, ClientError::Status { status: 422, code, .. } if code == "unknown_method"),
        "{err}"
    );
    assert!(err.to_string().contains("POST /v1/episodes"), "{err}");

    let wrong_root = format!("{}/not-salm", t.base);
    let err = episode::run(&wrong_root, &Scenario::default_circle(), &plan(Task::P2p, 0)).await.unwrap_err();
    assert!(matches!(&err, ClientError::Status { status: 404, .. }), "{err}");
    t.server.shutdown().await;
}

#[tokio::test]
async fn the_load_tool_streams_a_few_robots_and_accounts_for_every_observation() {
    let t = server().await;
    let plan = LoadPlan {
        sessions: 4,
        hz: 8.0,
        seconds: 2.0,
        method: Some("orca".into()),
        task: Task::P2p,
        seed: 0,
        flood: 0,
        watchers: 2,
    };
    let report = load::run(&t.base, &Scenario::default_circle(), &plan).await.unwrap();
    println!("{report:#?}");
    assert_eq!(report.connected, 4);
    assert_eq!(report.errors, 0, "{:?}", report.error_samples);
    assert!(report.observations_sent >= 4 * 8, "about 16 ticks per robot: {}", report.observations_sent);
    assert_eq!(report.commands + report.unanswered, report.observations_sent);
    assert_eq!(report.round_trip.samples as u64, report.commands);
    assert!(report.round_trip.p50_us <= report.round_trip.p99_us);
    assert!(report.round_trip.p99_us <= report.round_trip.max_us);
    assert!(report.round_trip.max_us < Duration::from_secs(1).as_micros() as u64);
    let w = &report.watch;
    assert_eq!((w.connected, w.errors, w.skipped), (8, 0, 0), "{w:?}");
    assert_eq!(w.steps, 2 * report.commands, "every viewer saw every command of its episode: {w:?}");
    t.server.shutdown().await;
}

#[tokio::test]
async fn the_load_tool_refuses_a_server_that_is_not_on_this_machine() {
    let plan = LoadPlan {
        sessions: 1,
        hz: 4.0,
        seconds: 1.0,
        method: None,
        task: Task::P2p,
        seed: 0,
        flood: 0,
        watchers: 0,
    };
    let err = load::run("http://192.0.2.1:8080", &Scenario::default_circle(), &plan).await.unwrap_err();
    assert!(err.to_string().contains("loopback"), "{err}");
    let too_many = LoadPlan { sessions: load::MAX_SESSIONS + 1, ..plan };
    let err = load::run("http://127.0.0.1:9", &Scenario::default_circle(), &too_many).await.unwrap_err();
    assert!(err.to_string().contains("--sessions"), "{err}");
}
