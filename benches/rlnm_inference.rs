//! RLNM inference cost per decision through ONNX Runtime: batch 1 (one episode ticking alone) and
//! batch 32 (32 episodes micro-batched into one run), on the committed model and real policy inputs
//! (the parity fixture's env states). Features are encoded beforehand; this is the model's cost.
//!
//! Also CADRL's whole decision (`cadrl_decision`): the 81 x N joint states of the lookahead built by
//! `crowdsim::cadrl`, one batched run of the value network, and the choice, for the fixture's
//! five-human decisions in CrowdNav's test scene. And SRNN's step (`srnn_step`): one run of the
//! recurrent graph at batch 1 with the episode's states carried, over the parity fixture's DS-RNN
//! scene (5 humans) and the paper's (11 people).
//!
//! Run: `ORT_DYLIB_PATH=.../libonnxruntime.so.1.31.1 cargo bench --bench rlnm_inference`
//! (criterion's throughput line is decisions per second; time per iteration / batch = per decision).

use std::path::Path;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use crowdsim::Vec2;
use crowdsim::cadrl::{self, Human, Robot};
use crowdsim::features::{Features, TargetFrame};
use salm::cadrl::CadrlModel;
use salm::rlnm::RlnmModel;
use salm::srnn::{SrnnModel, SrnnState};

fn inputs() -> Vec<Features> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("tests/fixtures/rlnm_parity.json")).expect("parity fixture");
    let json: serde_json::Value = serde_json::from_str(&text).expect("fixture JSON");
    let b = json["batch"].as_u64().expect("batch") as usize;
    let split = |key: &str| -> Vec<Vec<f32>> {
        let all: Vec<f32> = json["inputs"][key]
            .as_array()
            .expect(key)
            .iter()
            .map(|x| x.as_f64().unwrap_or(0.0) as f32)
            .collect();
        let per = all.len() / b;
        all.chunks(per).map(<[f32]>::to_vec).collect()
    };
    let (h, m, r, g) = (split("human"), split("mask"), split("robot"), split("guidance"));
    let frame = TargetFrame { axis: Vec2::new(1.0, 0.0), speed_scale: 1.0 };
    (0..b)
        .map(|i| Features {
            human: h[i].clone(),
            mask: m[i].clone(),
            robot: r[i].clone(),
            guidance: g[i].clone(),
            frame,
        })
        .collect()
}

fn inference(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let library = salm::onnx::library_path(None)
        .expect("set ORT_DYLIB_PATH to libonnxruntime.so (pip onnxruntime==1.31.1)");
    let mut rlnm = RlnmModel::load(&root.join("models/rlnm.onnx"), &library, 1).expect("model loads");
    let pool = inputs();
    let mut group = c.benchmark_group("rlnm_inference");
    for batch in [1usize, 2, 4, 8, 16, 32] {
        let refs: Vec<&Features> = (0..batch).map(|i| &pool[i % pool.len()]).collect();
        group.throughput(Throughput::Elements(batch as u64));
        group.bench_function(format!("batch_{batch}"), |b| b.iter(|| rlnm.run(&refs).expect("inference")));
    }
    group.finish();
}

/// The fixture's decisions as (robot, humans).
fn cadrl_situations() -> Vec<(Robot, Vec<Human>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("tests/fixtures/cadrl_parity.json")).expect("CADRL fixture");
    let json: serde_json::Value = serde_json::from_str(&text).expect("fixture JSON");
    let num = |v: &serde_json::Value| v.as_f64().expect("a number");
    json["decisions"]
        .as_array()
        .expect("decisions")
        .iter()
        .map(|d| {
            let r: Vec<f64> = d["robot"].as_array().expect("robot").iter().map(num).collect();
            let robot = Robot {
                position: Vec2::new(r[0], r[1]),
                velocity: Vec2::new(r[2], r[3]),
                radius: r[4],
                goal: Vec2::new(r[5], r[6]),
                v_pref: r[7],
            };
            let humans = d["humans"]
                .as_array()
                .expect("humans")
                .iter()
                .map(|h| {
                    let h: Vec<f64> = h.as_array().expect("human").iter().map(num).collect();
                    Human { position: Vec2::new(h[0], h[1]), velocity: Vec2::new(h[2], h[3]), radius: h[4] }
                })
                .collect();
            (robot, humans)
        })
        .collect()
}

fn cadrl_decision(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let library = salm::onnx::library_path(None)
        .expect("set ORT_DYLIB_PATH to libonnxruntime.so (pip onnxruntime==1.31.1)");
    let mut model = CadrlModel::load(&root.join("models/cadrl.onnx"), &library).expect("model loads");
    let info = model.info().clone();
    let situations = cadrl_situations();
    let mut group = c.benchmark_group("cadrl_decision");
    group.throughput(Throughput::Elements(1));
    let mut k = 0;
    group.bench_function("humans_5", |b| {
        b.iter(|| {
            let (robot, humans) = &situations[k % situations.len()];
            k += 1;
            let mut rows = Vec::new();
            cadrl::lookahead_rows(robot, humans, &info.actions, 0.25, &mut rows);
            let values = model.values(rows).expect("inference");
            cadrl::choose(robot, humans, &info.actions, &values, info.gamma, 0.25, &info.reward)
        })
    });
    group.finish();
}

/// The SRNN fixture's steps, by number of people in view.
fn srnn_steps(humans: usize) -> Vec<crowdsim::srnn::Input> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("tests/fixtures/srnn_parity.json")).expect("SRNN fixture");
    let json: serde_json::Value = serde_json::from_str(&text).expect("fixture JSON");
    let f32s = |v: &serde_json::Value| -> Vec<f32> {
        v.as_array().expect("numbers").iter().map(|x| x.as_f64().unwrap_or(0.0) as f32).collect()
    };
    let mut out = Vec::new();
    for seq in json["sequences"].as_array().expect("sequences") {
        for step in seq["steps"].as_array().expect("steps") {
            let spatial = f32s(&step["spatial_edges"]);
            if spatial.len() != humans * 2 {
                continue;
            }
            out.push(crowdsim::srnn::Input {
                robot_node: f32s(&step["robot_node"]).try_into().expect("7 numbers"),
                temporal_edge: f32s(&step["temporal_edges"]).try_into().expect("2 numbers"),
                spatial_edges: spatial.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
                ids: (0..humans as u32).map(Some).collect(),
            });
        }
    }
    assert!(!out.is_empty(), "the fixture has steps with {humans} people");
    out
}

fn srnn_step(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let library = salm::onnx::library_path(None)
        .expect("set ORT_DYLIB_PATH to libonnxruntime.so (pip onnxruntime==1.31.1)");
    let mut model = SrnnModel::load(&root.join("models/srnn.onnx"), &library).expect("model loads");
    let mut group = c.benchmark_group("srnn_step");
    group.throughput(Throughput::Elements(1));
    for humans in [5usize, 11] {
        let steps = srnn_steps(humans);
        let mut state = SrnnState::zeros(model.info());
        let mut k = 0;
        group.bench_function(format!("humans_{humans}"), |b| {
            b.iter(|| {
                let v = model.advance(&steps[k % steps.len()], &mut state).expect("inference");
                k += 1;
                v
            })
        });
    }
    group.finish();
}

criterion_group!(benches, inference, cadrl_decision, srnn_step);
criterion_main!(benches);
