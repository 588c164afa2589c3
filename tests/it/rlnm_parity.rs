//! The served RLNM equals the trained one: the fixture inputs (policy inputs from crowdsim episodes,
//! written by training/export.py with the PyTorch outputs for them) run through ONNX Runtime via `ort`
//! and match to 1e-4, alone, as one batch, and micro-batched by the engine. Also: what happens with
//! a missing library, a missing or corrupt model and a model for another feature layout.
//!
//! Needs the ONNX Runtime library: `ORT_DYLIB_PATH` pointing at libonnxruntime.so from the
//! `onnxruntime==1.31.1` wheel (.ci/run installs it).

use std::path::{Path, PathBuf};

use crowdsim::env::Env;
use crowdsim::features::{Features, TargetFrame};
use crowdsim::scenario::Scenario;
use crowdsim::{Task, Vec2};
use salm::control::Navigator;
use salm::navigator::RlnmNavigator;
use salm::rlnm::{self, RlnmConfig, RlnmError, RlnmModel, RlnmPolicy};

const MODEL: &str = "models/rlnm.onnx";
const FIXTURE: &str = "tests/fixtures/rlnm_parity.json";
const TOLERANCE: f32 = 1e-4;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn library() -> PathBuf {
    salm::onnx::library_path(None).expect(
        "set ORT_DYLIB_PATH to libonnxruntime.so.1.31.1 from `pip install onnxruntime==1.31.1` (see .ci/run)",
    )
}

struct Fixture {
    inputs: Vec<Features>,
    action: Vec<f32>,
    value: Vec<f32>,
}

fn fixture() -> Fixture {
    let text = std::fs::read_to_string(root().join(FIXTURE)).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(json["feature_spec"], crowdsim::features::FEATURE_SPEC);
    let b = json["batch"].as_u64().unwrap() as usize;
    let floats = |v: &serde_json::Value| -> Vec<f32> {
        v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
    };
    let split = |key: &str| -> Vec<Vec<f32>> {
        let all = floats(&json["inputs"][key]);
        let per = all.len() / b;
        all.chunks(per).map(<[f32]>::to_vec).collect()
    };
    let (human, mask, robot, guidance) = (split("human"), split("mask"), split("robot"), split("guidance"));
    let frame = TargetFrame { axis: Vec2::new(1.0, 0.0), speed_scale: 1.0 };
    let inputs = (0..b)
        .map(|i| Features {
            human: human[i].clone(),
            mask: mask[i].clone(),
            robot: robot[i].clone(),
            guidance: guidance[i].clone(),
            frame,
        })
        .collect();
    Fixture { inputs, action: floats(&json["action"]), value: floats(&json["value"]) }
}

fn assert_matches(i: usize, got: &rlnm::PolicyOutput, fx: &Fixture) {
    for k in 0..2 {
        let want = fx.action[2 * i + k];
        assert!(
            (got.action[k] - want).abs() < TOLERANCE,
            "input {i} action[{k}]: ort {} torch {want}",
            got.action[k]
        );
    }
    assert!(
        (got.value - fx.value[i]).abs() < TOLERANCE,
        "input {i} value: ort {} torch {}",
        got.value,
        fx.value[i]
    );
}

#[test]
fn onnx_runtime_matches_pytorch_one_by_one_and_as_a_batch() {
    let fx = fixture();
    assert!(fx.inputs.len() >= 8, "the fixture covers several env states");
    let in_view = |f: &Features| f.mask.iter().filter(|&&m| m > 0.5).count();
    assert!(
        fx.inputs.iter().any(|f| in_view(f) == 0),
        "the fixture holds an observation with nobody in view"
    );
    assert!(fx.inputs.iter().any(|f| in_view(f) >= 10), "the fixture holds a crowded observation");
    let mut model = RlnmModel::load(&root().join(MODEL), &library(), 1).unwrap();
    assert!(model.info().guidance_conditioned);
    for (i, f) in fx.inputs.iter().enumerate() {
        let out = model.run(&[f]).unwrap();
        assert_matches(i, &out[0], &fx);
    }
    let refs: Vec<&Features> = fx.inputs.iter().collect();
    let outs = model.run(&refs).unwrap();
    for (i, out) in outs.iter().enumerate() {
        assert_matches(i, out, &fx);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_decisions_are_micro_batched_and_still_match() {
    let fx = fixture();
    let engine = rlnm::load(&RlnmConfig::new(root().join(MODEL))).unwrap();
    let tasks: Vec<_> = fx
        .inputs
        .iter()
        .cloned()
        .map(|f| {
            let e = engine.clone();
            tokio::spawn(async move { e.infer(f).await })
        })
        .collect();
    for (i, t) in tasks.into_iter().enumerate() {
        assert_matches(i, &t.await.unwrap().unwrap(), &fx);
    }
}

#[test]
fn a_non_finite_input_is_refused_before_the_model() {
    let mut fx = fixture();
    let mut model = RlnmModel::load(&root().join(MODEL), &library(), 1).unwrap();
    fx.inputs[0].robot[0] = f32::NAN;
    assert!(matches!(model.run(&[&fx.inputs[0]]), Err(RlnmError::Features(_))));
}

#[tokio::test]
async fn the_navigator_drives_an_episode_within_the_speed_limit() {
    let engine = rlnm::load(&RlnmConfig::new(root().join(MODEL))).unwrap();
    let mut nav = RlnmNavigator::new(salm::control::Method::SaRlnm, RlnmPolicy::new("sa-rlnm", engine, 1.0));
    let mut env = Env::new(&Scenario::default_circle(), Task::P2p, 4).unwrap();
    env.set_recording(false);
    let mut guidance = env.truth().clone();
    guidance.max_speed = 0.6;
    for _ in 0..40 {
        let d = nav.decide(&env.observation(), &guidance).await;
        assert!(d.sources.rl.is_some(), "the RLNM answered");
        assert!(d.velocity.x.is_finite() && d.velocity.y.is_finite());
        assert!(d.velocity.norm() <= 0.6 + 1e-9);
        if env.step(d.velocity).done.is_some() {
            break;
        }
    }
}

#[test]
fn a_missing_library_is_an_error_naming_the_file_and_the_fix() {
    let err = RlnmModel::load(&root().join(MODEL), Path::new("/nonexistent/libonnxruntime.so"), 1)
        .err()
        .expect("refused");
    let text = err.to_string();
    assert!(matches!(err, RlnmError::Runtime(salm::onnx::RuntimeError::Library { .. })), "{text}");
    assert!(text.contains("/nonexistent/libonnxruntime.so") && text.contains("ORT_DYLIB_PATH"), "{text}");
}

#[test]
fn a_missing_or_corrupt_model_is_an_error_naming_the_file() {
    let missing = root().join("models/no-such-model.onnx");
    let err = RlnmModel::load(&missing, &library(), 1).err().expect("refused");
    assert!(matches!(err, RlnmError::MissingModel { .. }));
    assert!(err.to_string().contains("no-such-model.onnx"));

    let dir = tempfile::tempdir().unwrap();
    let corrupt = dir.path().join("corrupt.onnx");
    std::fs::write(&corrupt, b"this is not a protobuf").unwrap();
    let err = RlnmModel::load(&corrupt, &library(), 1).err().expect("refused");
    assert!(matches!(err, RlnmError::Model { .. }), "{err}");
    assert!(err.to_string().contains("corrupt.onnx"));
}

#[test]
fn a_model_for_another_feature_layout_is_refused_at_load() {
    let path = root().join("tests/fixtures/rlnm_wrong_spec.onnx");
    let err = RlnmModel::load(&path, &library(), 1).err().expect("refused");
    match &err {
        RlnmError::Metadata { key, found, .. } => {
            assert_eq!(*key, "feature_spec");
            assert_eq!(found.as_deref(), Some("salm-rlnm-features/0"));
        }
        other => panic!("expected a metadata error, got {other}"),
    }
    let text = err.to_string();
    assert!(text.contains("rlnm_wrong_spec.onnx") && text.contains("retrain"), "{text}");
}
