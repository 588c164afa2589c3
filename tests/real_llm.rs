//! SALM with a real language model: SmolLM2-135M-Instruct under llama.cpp's server on 127.0.0.1
//! (`scripts/llm-server`), named by `SALM_TEST_LLM` (its `/v1` base URL). An episode is created in
//! words on the `openai` backend, streams 120 observations at 4 Hz of wall-clock time, and gets
//! feedback by REST and by WebSocket; the test checks what a robot and its user rely on.
//!
//! Unset, the test says it did not run and passes, unless `SALM_REQUIRE_LLM=1` (as `.ci/run` sets
//! it once it has started the model server): then it fails.

#[path = "it/common/mod.rs"]
mod common;

use std::collections::BTreeSet;
use std::io::Write;
use std::time::{Duration, Instant};

use salm::llm::{BackendPreset, LlmConfig};
use serde_json::{Value, json};

/// 30 s at 4 Hz: a language cycle (LNM, then the LFM's three calls) takes several seconds on a
/// small CPU model, and a guidance change discards the one in flight.
const OBSERVATIONS: usize = 120;
/// What the robot waits for a command, at most, in these tests: one control tick.
const CONTROL_BUDGET: Duration = Duration::from_millis(250);

/// One test at a time talks to the model: a small model on a shared CPU answers one prompt at a
/// time, and two episodes at once would each wait on the other.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn model_url(test: &str) -> Option<String> {
    match std::env::var("SALM_TEST_LLM") {
        Ok(url) if !url.is_empty() => Some(url),
        _ if std::env::var("SALM_REQUIRE_LLM").as_deref() == Ok("1") => {
            panic!("{test}: SALM_REQUIRE_LLM=1 but SALM_TEST_LLM names no model server")
        }
        _ => {
            let _ = writeln!(
                std::io::stderr(),
                "{test}: not run with a real model (start scripts/llm-server and set SALM_TEST_LLM to its /v1 URL)"
            );
            None
        }
    }
}

async fn server_on(url: &str, max_tokens: u32) -> common::TestServer {
    let mut cfg = LlmConfig::for_preset(BackendPreset::Llamacpp, "smollm2");
    cfg.base_url = url.to_string();
    cfg.max_tokens = max_tokens;
    common::start_on_llm(cfg, |_| {}).await
}

/// The robot at `x` along the corridor, two pedestrians crossing ahead.
fn observation(t: f64, x: f64) -> Value {
    json!({"type": "observation", "t": t,
    "robot": {"px": x, "py": 0.0, "vx": 0.3, "vy": 0.0, "radius": 0.3},
    "humans": [
        {"id": 1, "px": x + 2.5, "py": 1.5 - 0.1 * t, "vx": 0.0, "vy": -0.4, "radius": 0.3},
        {"id": 2, "px": x + 4.0, "py": -2.0, "vx": -0.3, "vy": 0.2, "radius": 0.3},
    ]})
}

fn speed(cmd: &Value) -> f64 {
    cmd["vx"].as_f64().unwrap().hypot(cmd["vy"].as_f64().unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_episode_in_words_runs_on_a_real_model_within_the_control_budget() {
    let Some(url) = model_url("an_episode_in_words_runs_on_a_real_model_within_the_control_budget") else {
        return;
    };
    let _turn = ONE_AT_A_TIME.lock().await;
    let srv = server_on(&url, 512).await;
    let (id, token, created) = srv
        .create(json!({"task": "p2p", "method": "salm", "mode": "realtime",
                       "request": "go to the kitchen and keep at least 1 m from people",
                       "landmarks": {"kitchen": {"x": 6.0, "y": 0.0}}}))
        .await;
    assert_eq!(created["guidance"]["goal"], json!({"x": 6.0, "y": 0.0}), "{created}");
    assert_eq!(created["guidance"]["social_distance_m"], 1.0, "{created}");
    assert!(created["understood"].as_str().unwrap().ends_with("[grammar]"), "{created}");

    let mut ws = srv.ws(&id, &token).await;
    let mut latencies = Vec::new();
    let mut with_lm = 0;
    let mut limit = 1.0;
    let started = Instant::now();
    for i in 0..OBSERVATIONS {
        let t = i as f64 * 0.25;
        if i == 16 {
            // REST, while the robot streams; answered within the model's deadline at worst.
            let sent = Instant::now();
            let resp = srv
                .http
                .post(srv.url(&format!("/v1/episodes/{id}/feedback")))
                .bearer_auth(&token)
                .json(&json!({"text": "slow down to 0.4 m/s please"}))
                .send()
                .await
                .unwrap();
            assert_eq!(resp.status(), 200);
            let reply: Value = resp.json().await.unwrap();
            assert_eq!(reply["guidance"]["max_speed"], 0.4, "{reply}");
            assert!(sent.elapsed() < Duration::from_secs(5), "{:?}", sent.elapsed());
            limit = 0.4;
        }
        if i == 104 {
            // By WebSocket, in words the grammar cannot read whole: the model is asked, and whatever
            // it says, the guidance stays within its ranges and the answer comes.
            common::send(
                &mut ws,
                &json!({"type": "feedback", "text": "the kids here are small, keep 1.5 m from people"}),
            )
            .await;
            let g = common::next_of(&mut ws, "guidance").await;
            assert_eq!(g["guidance"]["social_distance_m"], 1.5, "{g}");
            assert_eq!(g["guidance"]["max_speed"], 0.4, "{g}");
        }
        let x = (i as f64 * 0.25 * 0.3).min(5.0);
        let sent = Instant::now();
        common::send(&mut ws, &observation(t, x)).await;
        let cmd = common::next_of(&mut ws, "command").await;
        latencies.push(sent.elapsed());
        let v = speed(&cmd);
        assert!(v.is_finite() && v <= limit + 1e-9, "command {cmd} over the {limit} m/s in force");
        if cmd["sources"]["lm"].is_array() {
            with_lm += 1;
        }
        // 4 Hz of wall-clock time, as a robot streams.
        let next = started + Duration::from_millis(250 * (i as u64 + 1));
        tokio::time::sleep_until(next.into()).await;
    }
    latencies.sort();
    let p99 = latencies[(latencies.len() * 99).div_ceil(100) - 1];
    assert!(p99 <= CONTROL_BUDGET, "control p99 {p99:?}");

    let db = srv.dir.path().join("salm.db");
    srv.server.shutdown().await;
    let store = salm::memory::Store::open(&db).await.unwrap();
    let calls = store.llm_calls_since(0).await.unwrap();
    let outcomes: Vec<(&str, &str, i64, Option<&str>)> = calls
        .iter()
        .map(|c| (c.role.as_str(), c.outcome.as_str(), c.latency_ms, c.error.as_deref()))
        .collect();
    assert!(
        with_lm >= 1,
        "no command carried the model's proposal in {OBSERVATIONS} ticks; calls: {outcomes:?}"
    );
    let roles: BTreeSet<&str> = calls.iter().map(|c| c.role.as_str()).collect();
    assert!(roles.contains("lnm") && roles.contains("guidance"), "{roles:?}");
    let known =
        ["ok", "deadline", "invalid", "truncated", "not_json", "http_error", "connection", "protocol"];
    for c in &calls {
        assert!(known.contains(&c.outcome.as_str()), "{c:?}");
        assert!(c.latency_ms >= 0 && (c.outcome == "ok") == c.error.is_none(), "{c:?}");
    }
    let feedback = store.feedback(&id).await.unwrap();
    let by: Vec<&str> = feedback.iter().map(|f| f.parser.as_str()).collect();
    assert_eq!(&by[..2], ["grammar", "grammar"], "{feedback:?}");
    assert!(["grammar", "grammar+model", "model"].contains(&by[2]), "{feedback:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_answer_cut_short_is_a_counted_fallback_and_never_executed() {
    let Some(url) = model_url("an_answer_cut_short_is_a_counted_fallback_and_never_executed") else { return };
    let _turn = ONE_AT_A_TIME.lock().await;
    // Six completion tokens cannot hold a velocity object: every answer is cut mid-JSON, refused
    // (never repaired, never executed), counted, and the robot goes on without it.
    let srv = server_on(&url, 6).await;
    let (id, token, _) = srv
        .create(json!({"task": "p2p", "method": "sa-lnm", "mode": "lockstep", "goal": {"x": 4.0, "y": 0.0}}))
        .await;
    let mut ws = srv.ws(&id, &token).await;
    for i in 0..4 {
        common::send(&mut ws, &observation(i as f64 * 0.25, 0.0)).await;
        let cmd = common::next_of(&mut ws, "command").await;
        assert!(speed(&cmd) <= 1.0 + 1e-9, "{cmd}");
        assert!(cmd["sources"]["lm"].is_null(), "a refused answer is never executed: {cmd}");
    }
    let metrics = srv.http.get(srv.url("/metrics")).send().await.unwrap().text().await.unwrap();
    let count = |kind: &str| -> f64 {
        metrics
            .lines()
            .filter(|l| l.starts_with("salm_llm_fallbacks_total") && l.contains("role=\"lnm\""))
            .filter(|l| kind.is_empty() || l.contains(&format!("kind=\"{kind}\"")))
            .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
            .sum()
    };
    // The first call may instead run out of time while the model reads the whole prompt cold.
    assert!(count("") >= 4.0 && count("truncated") >= 1.0, "every refused answer is counted:\n{metrics}");
    let db = srv.dir.path().join("salm.db");
    srv.server.shutdown().await;
    let store = salm::memory::Store::open(&db).await.unwrap();
    let calls = store.llm_calls_since(0).await.unwrap();
    assert!(calls.iter().any(|c| c.role == "lnm" && c.outcome == "truncated"), "{calls:?}");
    assert!(calls.iter().filter(|c| c.role == "lnm").all(|c| c.outcome != "ok"), "{calls:?}");
}
