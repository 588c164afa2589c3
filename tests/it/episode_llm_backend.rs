//! An episode chooses its language backend at creation: on a server whose default is an
//! OpenAI-compatible model (a scripted one on 127.0.0.1 here), an episode created with
//! `"llm": "offline"` gets the offline parser, planner and scorer, and one created without it talks
//! to the model for its parser and its LNM; every call is stored. The parser there is grammar
//! first, so the sentences here are ones the grammar cannot read whole (with the numbers the
//! scripted model answers written in them, so its answer is grounded in the words).

use crate::common;
use crate::support::scripted_llm as scripted;

use salm::llm::{BackendPreset, LlmConfig};
use scripted::{Reply, ScriptedLlm};
use serde_json::{Value, json};

fn script(body: &Value, _: usize) -> Reply {
    let content = match body["response_format"]["json_schema"]["name"].as_str().unwrap_or_default() {
        "guidance_patch" => json!({
            "understood": "keep 1.2 m", "task": null, "goal": null, "landmark": null,
            "social_distance_m": 1.2, "max_speed": null, "norm": null, "follow_distance_m": null,
        }),
        "lnm_velocity" => json!({"vx": 0.3, "vy": 0.0}),
        other => panic!("unexpected schema {other}"),
    };
    Reply::content(&content.to_string())
}

async fn lnm_backend_after_one_step(srv: &common::TestServer, body: Value) -> (Value, Value) {
    let (id, token, created) = srv.create(body).await;
    let mut ws = srv.ws(&id, &token).await;
    common::send(&mut ws, &common::observation(0.0, 1)).await;
    common::next_of(&mut ws, "command").await;
    let view = srv.get_json(&format!("/v1/episodes/{id}"), &token).await;
    (created, view)
}

/// A server whose default language backend is the scripted model `llm`, with `tune` applied to its
/// settings.
async fn server_on(llm: &ScriptedLlm, tune: impl FnOnce(&mut salm::config::Settings)) -> common::TestServer {
    let mut cfg = LlmConfig::for_preset(BackendPreset::Vllm, "scripted");
    cfg.base_url = llm.base_url.clone();
    common::start_on_llm(cfg, tune).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_episode_gets_the_language_backend_it_asked_for() {
    let llm = ScriptedLlm::start_fn(script).await;
    let srv = server_on(&llm, |_| {}).await;
    let episode = |llm: Option<&str>| {
        let mut body = json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "sa-lnm",
                              "mode": "lockstep", "request": "the kids here are small, 1.2 would be kind"});
        if let Some(l) = llm {
            body["llm"] = json!(l);
        }
        body
    };

    let (created, view) = lnm_backend_after_one_step(&srv, episode(None)).await;
    assert_eq!(view["llm"], "openai");
    assert_eq!(created["guidance"]["social_distance_m"], 1.2, "the model parsed the request");
    assert_eq!(view["trace"]["lnm"]["backend"], "openai:scripted", "{view}");

    let (created, view) = lnm_backend_after_one_step(&srv, episode(Some("offline"))).await;
    assert_eq!(view["llm"], "offline");
    assert_eq!(view["trace"]["lnm"]["backend"], "offline planner", "{view}");
    assert_ne!(created["guidance"]["social_distance_m"], 1.2, "the grammar parsed it, not the model");

    let schemas: Vec<String> = llm
        .received()
        .iter()
        .map(|r| r.body["response_format"]["json_schema"]["name"].as_str().unwrap_or_default().to_string())
        .collect();
    assert_eq!(schemas, vec!["guidance_patch", "lnm_velocity"], "only the first episode called the model");
    let db = srv.dir.path().join("salm.db");
    srv.server.shutdown().await;
    let store = salm::memory::Store::open(&db).await.unwrap();
    assert_eq!(store.llm_call_count().await.unwrap(), 2, "both calls are in the llm_calls table");
    store.close().await;
}

/// A parser that takes 150 ms per sentence, alternating 1.2 m and 0.9 m (sentences naming both).
fn slow_parser(body: &Value, n: usize) -> Reply {
    assert_eq!(body["response_format"]["json_schema"]["name"], "guidance_patch");
    let metres = if n.is_multiple_of(2) { 1.2 } else { 0.9 };
    let content = json!({
        "understood": format!("keep {metres} m"), "task": null, "goal": null, "landmark": null,
        "social_distance_m": metres, "max_speed": null, "norm": null, "follow_distance_m": null,
    });
    Reply::content(&content.to_string()).after(std::time::Duration::from_millis(150))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_observation_after_a_socket_feedback_waits_for_the_slow_parser() {
    let llm = ScriptedLlm::start_fn(slow_parser).await;
    let srv = server_on(&llm, |_| {}).await;
    // The opening request is the model's first sentence (1.2 m).
    let (id, token, created) = srv
        .create(json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca",
                       "request": "the kids want 1.2 or 0.9 between us"}))
        .await;
    assert_eq!(created["guidance"]["social_distance_m"], 1.2);
    let opened = created["guidance"]["version"].as_u64().unwrap();
    let mut ws = srv.ws(&id, &token).await;
    for round in 0..4u64 {
        common::send(&mut ws, &json!({"type": "feedback", "text": "the kids want 1.2 or 0.9 between us"}))
            .await;
        common::send(&mut ws, &common::observation(round as f64 * 0.25, 2)).await;
        let first = common::next_frame(&mut ws).await;
        assert_eq!(first["type"], "guidance", "round {round}: the command waited for the sentence: {first}");
        let version = first["guidance"]["version"].as_u64().unwrap();
        assert_eq!(version, opened + round + 1, "every sentence made a new version");
        let cmd = common::next_of(&mut ws, "command").await;
        assert_eq!(cmd["guidance_version"], version, "round {round}: {cmd}");
    }
    srv.server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn socket_sentences_refused_as_busy_are_counted_as_rejected_frames() {
    let llm = ScriptedLlm::start_fn(slow_parser).await;
    let srv = server_on(&llm, |s| s.feedback_queue = 1).await;
    let (id, token, _) =
        srv.create(json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca"})).await;
    let mut ws = srv.ws(&id, &token).await;
    // One sentence is interpreted (150 ms), one waits, the rest are refused.
    for _ in 0..5 {
        common::send(&mut ws, &json!({"type": "feedback", "text": "the kids want 1.2 or 0.9 between us"}))
            .await;
    }
    let (mut busy, mut answered) = (0, 0);
    while busy + answered < 5 {
        let f = common::next_frame(&mut ws).await;
        match f["type"].as_str().unwrap() {
            "error" => {
                assert_eq!(f["code"], "busy", "{f}");
                busy += 1;
            }
            "guidance" => answered += 1,
            other => panic!("unexpected {other}: {f}"),
        }
    }
    assert!(busy >= 1 && answered >= 1, "busy {busy}, answered {answered}");
    let view = srv.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["counters"]["rejected_frames"], busy, "{view}");
    srv.server.shutdown().await;
}
