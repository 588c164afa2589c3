//! The served SRNN equals the trained one, and its recurrent states live in the episode. The fixture
//! (training/export_srnn.py) holds stretches of real episodes with each step's inputs and the
//! PyTorch action, stepped from zero states; replaying them through `SrnnModel::advance`, which
//! carries the states and keeps each human's by tracking id, gives the same actions to 1e-4, in the
//! DS-RNN scene and in the paper's (11 people). Over the real server: a robot that reconnects to its
//! `srnn` episode gets the commands it would have got on one socket, and a new episode starts afresh.
//!
//! Needs the ONNX Runtime library: `ORT_DYLIB_PATH` (.ci/run installs it).

use crate::common;

use std::path::{Path, PathBuf};

use common::{next_of, send};
use crowdsim::env::Env;
use crowdsim::scenario::Scenario;
use crowdsim::srnn::Input;
use crowdsim::{Guidance, Task};
use salm::control::Navigator;
use salm::srnn::{SrnnEngine, SrnnError, SrnnModel, SrnnNavigator, SrnnState};
use serde_json::{Value, json};

const MODEL: &str = "models/srnn.onnx";
const FIXTURE: &str = "tests/fixtures/srnn_parity.json";
const TOLERANCE: f64 = 1e-4;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn library() -> PathBuf {
    salm::onnx::library_path(None).expect("set ORT_DYLIB_PATH to libonnxruntime.so.1.31.1 (see .ci/run)")
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
}

fn input(step: &Value) -> Input {
    let spatial = f32s(&step["spatial_edges"]);
    let ids: Vec<Option<u32>> = step["human_ids"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| u32::try_from(i.as_u64().unwrap()).ok().filter(|i| *i != u32::MAX))
        .collect();
    Input {
        robot_node: f32s(&step["robot_node"]).try_into().unwrap(),
        temporal_edge: f32s(&step["temporal_edges"]).try_into().unwrap(),
        spatial_edges: spatial.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
        ids,
    }
}

#[test]
fn replayed_episodes_give_the_trainers_actions() {
    let mut model = SrnnModel::load(&root().join(MODEL), &library()).unwrap();
    let fixture: Value =
        serde_json::from_str(&std::fs::read_to_string(root().join(FIXTURE)).unwrap()).unwrap();
    let mut counts = Vec::new();
    for seq in fixture["sequences"].as_array().unwrap() {
        let mut state = SrnnState::zeros(model.info());
        let steps = seq["steps"].as_array().unwrap();
        assert!(steps.len() >= 10, "a stretch of an episode");
        for (k, step) in steps.iter().enumerate() {
            let x = input(step);
            counts.push(x.spatial_edges.len());
            let got = model.advance(&x, &mut state).unwrap();
            let want = f32s(&step["action"]);
            let err = (got.x - f64::from(want[0])).abs().max((got.y - f64::from(want[1])).abs());
            assert!(
                err < TOLERANCE,
                "{} seed {} step {k}: {got:?} vs {want:?}",
                seq["scenario"],
                seq["seed"]
            );
        }
        assert_eq!(state.spatial.len(), steps.last().map(|s| input(s).ids.len()).unwrap());
    }
    assert!(counts.contains(&5) && counts.contains(&11), "both scenes: {counts:?}");
}

#[tokio::test]
async fn the_navigator_carries_its_states_and_reset_clears_them() {
    let engine = SrnnEngine::load(&root().join(MODEL), None).unwrap();
    let mut nav = SrnnNavigator::new(engine.clone(), 1.0);
    let zeros = SrnnState::zeros(engine.info());
    let mut env = Env::new(&Scenario::dsrnn(), Task::P2p, 1000).unwrap();
    let mut guidance = Guidance::default_for(Task::P2p);
    guidance.goal = env.truth().goal;
    guidance.max_speed = 0.6;
    for _ in 0..20 {
        let obs = env.observation();
        let d = nav.decide(&obs, &guidance).await;
        assert_eq!(nav.method(), salm::control::Method::Srnn);
        assert!(d.velocity.norm() <= 0.6 + 1e-9 && d.velocity.x.is_finite(), "{:?}", d.velocity);
        assert!(d.sources.rl.is_some(), "the network's proposal is reported");
        if env.step(d.velocity).done.is_some() {
            break;
        }
    }
    let state = nav.state().unwrap();
    assert_ne!(state.node, zeros.node, "the node state moved");
    assert_eq!(state.spatial.len(), 5, "one spatial state per pedestrian");
    nav.reset();
    assert_eq!(nav.state(), Some(&zeros));
}

#[test]
fn a_missing_model_says_how_to_make_one() {
    let err = SrnnModel::load(Path::new("/nonexistent/srnn.onnx"), &library()).err().unwrap();
    assert!(matches!(err, SrnnError::MissingModel { .. }));
    assert!(err.to_string().contains("training/srnn.py"), "{err}");
}

/// Observation `k` of a short scripted scene: the robot walking toward (5, 0), two people crossing.
fn scene(k: usize) -> Value {
    let t = k as f64 * 0.25;
    json!({"type": "observation", "t": t,
           "robot": {"px": 0.2 * k as f64, "py": 0.0, "vx": 0.8, "vy": 0.0, "radius": 0.3},
           "humans": [
               {"id": 3, "px": 3.0, "py": -2.0 + 0.25 * k as f64, "vx": 0.0, "vy": 1.0, "radius": 0.3},
               {"id": 8, "px": 4.5 - 0.1 * k as f64, "py": 1.5, "vx": -0.4, "vy": 0.0, "radius": 0.4}]})
}

/// The network's proposals (`sources.rl`) for observations `from..to`, one at a time.
async fn proposals(ws: &mut common::Ws, from: usize, to: usize) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    for k in from..to {
        send(ws, &scene(k)).await;
        let cmd = next_of(ws, "command").await;
        assert_eq!(cmd["method"], "srnn");
        let rl = &cmd["sources"]["rl"];
        out.push([rl[0].as_f64().unwrap(), rl[1].as_f64().unwrap()]);
    }
    out
}

#[tokio::test]
async fn a_reconnecting_robot_resumes_its_recurrent_state() {
    let t = common::start().await;
    let body = json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "srnn"});

    // One robot, one socket throughout.
    let (id, token, _) = t.create(body.clone()).await;
    let mut ws = t.ws(&id, &token).await;
    proposals(&mut ws, 0, 8).await;
    let straight = proposals(&mut ws, 8, 14).await;

    // Another robot drops its socket halfway and reconnects to the same episode.
    let (id, token, _) = t.create(body.clone()).await;
    let mut ws = t.ws(&id, &token).await;
    proposals(&mut ws, 0, 8).await;
    ws.close(None).await.unwrap();
    drop(ws);
    let mut ws = t.ws(&id, &token).await;
    let resumed = proposals(&mut ws, 8, 14).await;
    assert_eq!(resumed, straight, "the reconnect kept the hidden states");

    // A new episode starts from zeros: the same observations give other proposals.
    let (id, token, _) = t.create(body).await;
    let mut ws = t.ws(&id, &token).await;
    let fresh = proposals(&mut ws, 8, 14).await;
    assert_ne!(fresh, straight, "a new episode does not inherit another's states");
}
