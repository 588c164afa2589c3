//! The OpenAI-compatible client against a scripted server over real HTTP: request bodies, retries
//! and their waits, the deadline, the concurrency limit, typed errors and call records.

use crate::support::scripted_llm as scripted;

use std::sync::Arc;
use std::time::Duration;

use salm::llm::{
    BackendPreset, CallOutcome, CallRole, ChatRequest, JsonSchema, LlmClient, LlmConfig, LlmError,
    MemorySink, StructuredOutput,
};
use scripted::{Reply, ScriptedLlm, dead_base_url};
use serde_json::{Value, json};
use tokio::time::Instant;

fn schema() -> JsonSchema {
    JsonSchema {
        name: "probe",
        schema: json!({
            "type": "object",
            "properties": {"ok": {"type": "boolean"}},
            "required": ["ok"],
            "additionalProperties": false,
        }),
    }
}

fn config(base_url: &str) -> LlmConfig {
    let mut c = LlmConfig::for_preset(BackendPreset::Vllm, "test-model");
    c.base_url = base_url.to_string();
    c.api_key = Some("sk-test-key".into());
    c.seed = Some(42);
    c.temperature = 0.2;
    c.max_tokens = 64;
    c.deadline = Duration::from_secs(3);
    c
}

fn client(cfg: LlmConfig) -> (Arc<LlmClient>, Arc<MemorySink>) {
    let sink = Arc::new(MemorySink::new());
    (Arc::new(LlmClient::new(cfg, sink.clone()).unwrap()), sink)
}

async fn probe(c: &LlmClient) -> Result<bool, LlmError> {
    let schema = schema();
    let req =
        ChatRequest { role: CallRole::Lnm, system: "sys", user: "usr", schema: &schema, deadline: None };
    c.call(req, |v: &Value| v["ok"].as_bool().ok_or_else(|| "missing `ok`".to_string()))
        .await
        .map(|r| r.value)
}

#[tokio::test]
async fn the_request_carries_model_seed_schema_and_bearer_key() {
    let server = ScriptedLlm::start(vec![Reply::content(r#"{"ok": true}"#)]).await;
    let (c, sink) = client(config(&server.base_url));
    assert!(probe(&c).await.unwrap());
    let r = &server.received()[0];
    assert_eq!(r.headers["authorization"], "Bearer sk-test-key");
    assert_eq!(r.body["model"], "test-model");
    assert_eq!(r.body["seed"], 42);
    assert_eq!(r.body["temperature"], 0.2);
    assert_eq!(r.body["max_tokens"], 64);
    assert_eq!(r.body["messages"][0], json!({"role": "system", "content": "sys"}));
    assert_eq!(r.body["messages"][1], json!({"role": "user", "content": "usr"}));
    let rf = &r.body["response_format"];
    assert_eq!(rf["type"], "json_schema");
    assert_eq!(rf["json_schema"]["strict"], true);
    assert_eq!(rf["json_schema"]["name"], "probe");
    assert_eq!(rf["json_schema"]["schema"], schema().schema);

    let rec = &sink.records()[0];
    assert_eq!((rec.role, rec.outcome, rec.attempts), (CallRole::Lnm, CallOutcome::Ok, 1));
    assert_eq!((rec.prompt_tokens, rec.completion_tokens), (Some(120), Some(12)));
    assert_eq!(rec.model, "test-model");
    assert_eq!(rec.prompt_hash, salm::llm::record::prompt_hash("sys", "usr"));
}

#[tokio::test]
async fn json_object_mode_sends_the_schema_in_the_system_message() {
    let server = ScriptedLlm::start(vec![Reply::content(r#"{"ok": false}"#)]).await;
    let mut cfg = config(&server.base_url);
    cfg.capability = StructuredOutput::JsonObject;
    cfg.api_key = None;
    let (c, _) = client(cfg);
    assert!(!probe(&c).await.unwrap());
    let r = &server.received()[0];
    assert_eq!(r.body["response_format"], json!({"type": "json_object"}));
    assert!(r.system().starts_with("sys") && r.system().contains("\"additionalProperties\":false"));
    assert!(r.headers.get("authorization").is_none());
}

#[tokio::test]
async fn a_429_is_retried_after_the_retry_after_ms_it_asks_for() {
    let server = ScriptedLlm::start(vec![
        Reply::status(429, json!({"error": {"code": "rate_limit_exceeded", "message": "slow down"}}))
            .header("retry-after-ms", "200"),
        Reply::content(r#"{"ok": true}"#),
    ])
    .await;
    let (c, sink) = client(config(&server.base_url));
    assert!(probe(&c).await.unwrap());
    let got = server.received();
    assert_eq!(got.len(), 2);
    let gap = got[1].at - got[0].at;
    // 200 ms asked; the SDK's own first backoff would be 375-500 ms.
    assert!(gap >= Duration::from_millis(195) && gap < Duration::from_millis(370), "{gap:?}");
    assert_eq!(sink.records()[0].attempts, 2);
    assert_eq!(sink.records()[0].outcome, CallOutcome::Ok);
}

#[tokio::test]
async fn retry_after_in_seconds_is_honoured() {
    let server = ScriptedLlm::start(vec![
        Reply::status(503, json!({"error": {"message": "overloaded"}})).header("retry-after", "1"),
        Reply::content(r#"{"ok": true}"#),
    ])
    .await;
    let (c, _) = client(config(&server.base_url));
    assert!(probe(&c).await.unwrap());
    let got = server.received();
    let gap = got[1].at - got[0].at;
    assert!(gap >= Duration::from_millis(990) && gap < Duration::from_millis(1500), "{gap:?}");
}

#[tokio::test]
async fn insufficient_quota_is_never_retried() {
    let server = ScriptedLlm::start(vec![
        Reply::status(
            429,
            json!({"error": {"code": "insufficient_quota", "message": "You exceeded your quota"}}),
        ),
        Reply::content(r#"{"ok": true}"#),
    ])
    .await;
    let (c, sink) = client(config(&server.base_url));
    let err = probe(&c).await.unwrap_err();
    assert!(matches!(err, LlmError::InsufficientQuota { .. }), "{err:?}");
    assert_eq!(server.received().len(), 1);
    assert_eq!(sink.records()[0].outcome, CallOutcome::QuotaExhausted);
}

#[tokio::test]
async fn server_errors_are_retried_up_to_the_limit_then_reported() {
    let fail = Reply::status(500, json!({"error": {"message": "boom"}})).header("retry-after-ms", "10");
    let server = ScriptedLlm::start(vec![fail.clone(), fail.clone(), fail]).await;
    let (c, sink) = client(config(&server.base_url));
    let err = probe(&c).await.unwrap_err();
    assert_eq!(err, LlmError::Http { status: 500, message: "boom".into(), attempts: 3 });
    assert_eq!(server.received().len(), 3);
    assert_eq!(sink.records()[0].outcome, CallOutcome::HttpError);
}

#[tokio::test]
async fn a_400_is_not_retried() {
    let server =
        ScriptedLlm::start(vec![Reply::status(400, json!({"error": {"message": "bad schema"}}))]).await;
    let (c, _) = client(config(&server.base_url));
    let err = probe(&c).await.unwrap_err();
    assert!(matches!(err, LlmError::Http { status: 400, attempts: 1, .. }), "{err:?}");
    assert_eq!(server.received().len(), 1);
}

#[tokio::test]
async fn a_slow_backend_hits_the_deadline() {
    let server =
        ScriptedLlm::start(vec![Reply::content(r#"{"ok": true}"#).after(Duration::from_secs(3))]).await;
    let mut cfg = config(&server.base_url);
    cfg.deadline = Duration::from_millis(300);
    let (c, sink) = client(cfg);
    let t0 = Instant::now();
    let err = probe(&c).await.unwrap_err();
    assert!(t0.elapsed() < Duration::from_millis(600), "{:?}", t0.elapsed());
    assert_eq!(err, LlmError::Deadline { deadline_ms: 300, attempts: 1 });
    assert_eq!(sink.records()[0].outcome, CallOutcome::Deadline);
}

#[tokio::test]
async fn a_retry_that_would_end_past_the_deadline_is_not_made() {
    let server = ScriptedLlm::start(vec![
        Reply::status(429, json!({"error": {"message": "later"}})).header("retry-after", "2"),
        Reply::content(r#"{"ok": true}"#),
    ])
    .await;
    let mut cfg = config(&server.base_url);
    cfg.deadline = Duration::from_millis(800);
    let (c, _) = client(cfg);
    let t0 = Instant::now();
    let err = probe(&c).await.unwrap_err();
    assert!(t0.elapsed() < Duration::from_millis(400), "{:?}", t0.elapsed());
    assert!(matches!(err, LlmError::Http { status: 429, attempts: 1, .. }), "{err:?}");
    assert_eq!(server.received().len(), 1);
}

#[tokio::test]
async fn an_unreachable_backend_is_a_connection_error() {
    let mut cfg = config(&dead_base_url().await);
    cfg.max_retries = 1;
    let (c, sink) = client(cfg);
    let err = probe(&c).await.unwrap_err();
    assert!(matches!(err, LlmError::Connection { attempts: 2, .. }), "{err:?}");
    assert!(!err.to_string().contains("sk-test-key"));
    assert_eq!(sink.records()[0].outcome, CallOutcome::Connection);
}

#[tokio::test]
async fn each_bad_answer_is_a_typed_error() {
    let refusal = json!({"choices": [{"message": {"content": null, "refusal": "I can't help with that."}, "finish_reason": "stop"}]});
    let truncated = json!({"choices": [{"message": {"content": "{\"ok\": tr"}, "finish_reason": "length"}]});
    let server = ScriptedLlm::start(vec![
        Reply::content("Sure! Here you go: ok=true"),
        Reply::content(r#"{"ok": NaN}"#),
        Reply::content(r#"{"fine": 1}"#),
        Reply::completion(refusal),
        Reply::completion(truncated),
        Reply::completion(json!({"object": "error"})),
    ])
    .await;
    let (c, sink) = client(config(&server.base_url));
    assert!(matches!(probe(&c).await, Err(LlmError::NotJson(_))));
    assert!(matches!(probe(&c).await, Err(LlmError::NotJson(_))));
    assert_eq!(probe(&c).await, Err(LlmError::Invalid("missing `ok`".into())));
    assert!(matches!(probe(&c).await, Err(LlmError::Refused(_))));
    assert_eq!(probe(&c).await, Err(LlmError::Truncated));
    assert!(matches!(probe(&c).await, Err(LlmError::Protocol(_))));
    let outcomes: Vec<CallOutcome> = sink.records().iter().map(|r| r.outcome).collect();
    use CallOutcome::*;
    assert_eq!(outcomes, vec![NotJson, NotJson, Invalid, Refused, Truncated, Protocol]);
    // A bad answer is not retried: one request each.
    assert_eq!(server.received().len(), 6);
}

#[tokio::test]
async fn the_concurrency_limit_queues_calls_to_one_backend() {
    let server =
        ScriptedLlm::start_fn(|_, _| Reply::content(r#"{"ok": true}"#).after(Duration::from_millis(200)))
            .await;
    let mut cfg = config(&server.base_url);
    cfg.max_concurrency = 1;
    let (c, _) = client(cfg);
    let (a, b) = tokio::join!(probe(&c), probe(&c));
    assert!(a.unwrap() && b.unwrap());
    let got = server.received();
    let gap = got[1].at - got[0].at;
    assert!(gap >= Duration::from_millis(190), "second call started {gap:?} after the first");
}
