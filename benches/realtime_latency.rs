//! Realtime mode's promise, measured end to end: with a language model that takes 1 s per answer,
//! the command latency of `salm` episodes stays what RLNM alone gives. Starts a scripted
//! OpenAI-compatible server on 127.0.0.1 (every answer after 1 s), a real SALM server on it (SQLite
//! in a temporary directory, the committed models/rlnm.onnx), and the `salm loadtest` robots; runs
//! the same load once with method `sa-rlnm` (no language model on the control path) and once with
//! `salm` (realtime: LNM + LFM cycles in the background), and prints both latency figures and how
//! many model calls were answered meanwhile.
//!
//! Run: `ORT_DYLIB_PATH=$(scripts/ort-lib) cargo bench --bench realtime_latency`
//! (`SALM_BENCH_SESSIONS`, `SALM_BENCH_SECONDS` change the load: default 20 robots at 4 Hz for 20 s).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::State;
use axum::routing::post;
use crowdsim::Task;
use crowdsim::scenario::Scenario;
use salm::app::{Server, default_parsers};
use salm::config::Settings;
use salm::llm::{BackendPreset, LlmBackend, LlmConfig};
use salm::robot_client::load::{self, LoadPlan, LoadReport};
use serde_json::{Value, json};

const LLM_LATENCY: Duration = Duration::from_secs(1);

/// Answers so far, by the JSON schema's name (the block that asked).
type Calls = Arc<Mutex<BTreeMap<String, usize>>>;

/// A chat completion for whichever block asked, after `LLM_LATENCY`.
async fn answer(State(calls): State<Calls>, body: axum::Json<Value>) -> axum::Json<Value> {
    tokio::time::sleep(LLM_LATENCY).await;
    let schema = body["response_format"]["json_schema"]["name"].as_str().unwrap_or("none").to_string();
    let content = match schema.as_str() {
        "lnm_velocity" => json!({"vx": 0.3, "vy": 0.0}),
        "lfm_score" => json!({"score": 0.6, "rationale": "scripted"}),
        "lfm_refine" => json!({"s1": 0.6, "s2": 0.4, "rationale": "scripted"}),
        _ => json!({"understood": "scripted", "task": null, "goal": null, "landmark": null,
                    "social_distance_m": null, "max_speed": null, "norm": null, "follow_distance_m": null}),
    };
    *calls.lock().expect("counter").entry(schema).or_default() += 1;
    axum::Json(json!({
        "id": "chatcmpl-bench", "object": "chat.completion", "model": "scripted-1s",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": content.to_string()},
                     "finish_reason": "stop"}],
    }))
}

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn line(method: &str, r: &LoadReport, answers: &BTreeMap<String, usize>) -> String {
    let ms = |us: u64| us as f64 / 1000.0;
    format!(
        "{method:<8} round trip p50 {:.2} ms  p99 {:.2} ms  max {:.2} ms | server p99 {:.2} ms | {} commands, \
         {} unanswered, {} errors | model answers (1 s each) during the run: {answers:?}",
        ms(r.round_trip.p50_us),
        ms(r.round_trip.p99_us),
        ms(r.round_trip.max_us),
        ms(r.server.p99_us),
        r.commands,
        r.unanswered,
        r.errors,
    )
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let calls = Calls::default();
    let app = axum::Router::new().route("/v1/chat/completions", post(answer)).with_state(calls.clone());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind the scripted model");
    let llm_addr = listener.local_addr().expect("address");
    tokio::spawn(async move { axum::serve(listener, app).await });

    let dir = tempfile::tempdir().expect("temporary directory");
    let settings = Settings {
        bind: "127.0.0.1:0".parse().expect("address"),
        db: salm::memory::DbLocation::Sqlite(dir.path().join("salm.db")),
        ..Settings::default()
    };
    let mut llm = LlmConfig::for_preset(BackendPreset::Vllm, "scripted-1s");
    llm.base_url = format!("http://{llm_addr}/v1");
    // Room for every episode's cycle at once: the model's latency, not a queue, is what is measured.
    llm.max_concurrency = 256;
    let server = Server::start_with_llm(&settings, default_parsers(), &LlmBackend::OpenAi(llm))
        .await
        .expect("the server starts (set ORT_DYLIB_PATH to libonnxruntime.so: scripts/ort-lib prints it)");
    let url = format!("http://{}", server.addr);
    let scenario = Scenario::default_circle();
    let sessions = env_usize("SALM_BENCH_SESSIONS", 20);
    let seconds = env_usize("SALM_BENCH_SECONDS", 20) as f64;
    println!(
        "realtime_latency: {sessions} robots at 4 Hz for {seconds} s per method, model answers after 1 s"
    );
    for method in ["sa-rlnm", "salm"] {
        let plan = LoadPlan {
            sessions,
            hz: 4.0,
            seconds,
            method: Some(method.into()),
            task: Task::P2p,
            seed: 0,
            flood: 0,
            watchers: 0,
        };
        calls.lock().expect("counter").clear();
        let report = load::run(&url, &scenario, &plan).await.expect("load run");
        let answers = calls.lock().expect("counter").clone();
        println!("{}", line(method, &report, &answers));
    }
    server.shutdown().await;
}
