//! The served CADRL equals the trained one: the fixture (training/export_cadrl.py) holds joint-state
//! batches with the PyTorch values, and whole lookahead decisions from crowdsim states with the
//! joint states, rewards and chosen action the trainer computed. ONNX Runtime through `ort` matches
//! the values to 1e-4; `crowdsim::cadrl` rebuilds the same joint states, rewards and choices. Also:
//! the `cadrl` navigator drives an episode of CrowdNav's test, and a missing model says what to do.
//!
//! Needs the ONNX Runtime library: `ORT_DYLIB_PATH` (.ci/run installs it).

use std::path::{Path, PathBuf};

use crowdsim::cadrl::{self, Human, JOINT_STATE_DIM, Robot};
use crowdsim::env::Env;
use crowdsim::scenario::Scenario;
use crowdsim::{Guidance, Task, Vec2};
use salm::cadrl::{CadrlEngine, CadrlError, CadrlModel, CadrlNavigator};
use salm::control::Navigator;
use serde_json::Value;

const MODEL: &str = "models/cadrl.onnx";
const FIXTURE: &str = "tests/fixtures/cadrl_parity.json";
const TOLERANCE: f32 = 1e-4;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn library() -> PathBuf {
    salm::onnx::library_path(None).expect("set ORT_DYLIB_PATH to libonnxruntime.so.1.31.1 (see .ci/run)")
}

fn fixture() -> Value {
    serde_json::from_str(&std::fs::read_to_string(root().join(FIXTURE)).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(items) => items.iter().flat_map(floats).collect(),
        other => vec![other.as_f64().unwrap()],
    }
}

fn model() -> CadrlModel {
    CadrlModel::load(&root().join(MODEL), &library()).unwrap()
}

#[test]
fn onnx_values_match_the_trainer() {
    let mut model = model();
    let fixture = fixture();
    for batch in fixture["batches"].as_array().unwrap() {
        let rows: Vec<f32> = floats(&batch["joint_states"]).iter().map(|v| *v as f32).collect();
        let want = floats(&batch["values"]);
        let got = model.values(rows).unwrap();
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert!((g - *w as f32).abs() < TOLERANCE, "{g} vs {w}");
        }
    }
}

#[test]
fn the_lookahead_rebuilds_the_trainers_decisions() {
    let mut model = model();
    let info = model.info().clone();
    let fixture = fixture();
    for d in fixture["decisions"].as_array().unwrap() {
        let r = floats(&d["robot"]);
        let robot = Robot {
            position: Vec2::new(r[0], r[1]),
            velocity: Vec2::new(r[2], r[3]),
            radius: r[4],
            goal: Vec2::new(r[5], r[6]),
            v_pref: r[7],
        };
        let humans: Vec<Human> = d["humans"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| {
                let h = floats(h);
                Human { position: Vec2::new(h[0], h[1]), velocity: Vec2::new(h[2], h[3]), radius: h[4] }
            })
            .collect();
        let dt = d["time_step"].as_f64().unwrap();
        let actions: Vec<Vec2> = info.actions.iter().map(|a| a * robot.v_pref).collect();
        let mut rows = Vec::new();
        cadrl::lookahead_rows(&robot, &humans, &actions, dt, &mut rows);
        let want = floats(&d["joint_states"]);
        assert_eq!(rows.len(), want.len());
        assert_eq!(rows.len(), actions.len() * humans.len() * JOINT_STATE_DIM);
        for (g, w) in rows.iter().zip(&want) {
            assert!((f64::from(*g) - w).abs() < 1e-4, "joint state {g} vs {w}");
        }
        for (k, w) in floats(&d["rewards"]).iter().enumerate() {
            let g = cadrl::reward(&robot, &humans, actions[k], dt, &info.reward);
            assert!((g - w).abs() < 1e-9, "reward of action {k}: {g} vs {w}");
        }
        let values = model.values(rows).unwrap();
        let chosen = cadrl::choose(&robot, &humans, &actions, &values, info.gamma, dt, &info.reward);
        assert_eq!(chosen as u64, d["action"].as_u64().unwrap());
    }
}

#[tokio::test]
async fn the_navigator_drives_crowdnavs_test_within_the_speed_limit() {
    let engine = CadrlEngine::load(&root().join(MODEL), None).unwrap();
    let mut nav = CadrlNavigator::new(engine, 1.0, 0.25);
    let mut env = Env::new(&Scenario::crowdnav(), Task::P2p, 1000).unwrap();
    let mut guidance = Guidance::default_for(Task::P2p);
    guidance.goal = env.truth().goal;
    guidance.max_speed = 0.6;
    loop {
        let obs = env.observation();
        let d = nav.decide(&obs, &guidance).await;
        assert_eq!(nav.method(), salm::control::Method::Cadrl);
        assert!(d.velocity.norm() <= 0.6 + 1e-9 && d.velocity.x.is_finite(), "{:?}", d.velocity);
        assert!(d.sources.rl.is_some(), "the lookahead's proposal is reported");
        if env.step(d.velocity).done.is_some() {
            break;
        }
    }
    assert!(env.metrics().steps > 10);
}

#[test]
fn a_missing_model_says_how_to_make_one() {
    let err = CadrlModel::load(Path::new("/nonexistent/cadrl.onnx"), &library()).err().unwrap();
    assert!(matches!(err, CadrlError::MissingModel { .. }));
    assert!(err.to_string().contains("training/cadrl.py"), "{err}");
}
