//! REST over real HTTP: create, read, feedback, memory, end, and every bad body the API refuses.

use crate::common;

use serde_json::{Value, json};

#[tokio::test]
async fn create_read_feedback_and_end_an_episode() {
    let t = common::start().await;
    let (id, token, created) = t
        .create(json!({"task": "p2p", "goal": {"x": 4.0, "y": 1.0}, "method": "orca",
                       "preferences": {"social_distance_m": 0.6, "max_speed": 0.8},
                       "landmarks": {"door": {"x": 8.0, "y": -2.0}}}))
        .await;
    assert_eq!(created["guidance"]["version"], 1);
    assert_eq!(created["guidance"]["max_speed"], 0.8);
    assert!(created["ws_url"].as_str().unwrap().ends_with(&format!("/v1/episodes/{id}/ws")));

    let got: Value = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(got["status"], "active");
    assert_eq!(got["method"], "orca");

    let resp = t
        .http
        .post(t.url(&format!("/v1/episodes/{id}/feedback")))
        .bearer_auth(&token)
        .json(&json!({"text": "go to the door instead"}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    let fb: Value = resp.json().await.unwrap();
    assert_eq!(fb["guidance"]["version"], 2);
    assert_eq!(fb["guidance"]["goal"], json!({"x": 8.0, "y": -2.0}));
    assert_eq!(fb["changed"], json!(["goal"]));

    let nonsense: Value = t
        .http
        .post(t.url(&format!("/v1/episodes/{id}/feedback")))
        .bearer_auth(&token)
        .json(&json!({"text": "what a lovely day"}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(nonsense["changed"], json!([]));
    assert_eq!(nonsense["guidance"]["version"], 2, "nothing understood, nothing changed");

    let memory: Value = t.get_json(&format!("/v1/episodes/{id}/memory"), &token).await;
    assert_eq!(memory["guidance_versions"].as_array().unwrap().len(), 2);
    assert_eq!(memory["feedback"].as_array().unwrap().len(), 2, "understood or not, every sentence is kept");

    let del = t.http.delete(t.url(&format!("/v1/episodes/{id}"))).bearer_auth(&token).send().await.unwrap();
    assert_eq!(del.status(), 202);
    let again = t.http.delete(t.url(&format!("/v1/episodes/{id}"))).bearer_auth(&token).send().await.unwrap();
    assert_eq!(again.status(), 409);
    let late = t
        .http
        .post(t.url(&format!("/v1/episodes/{id}/feedback")))
        .bearer_auth(&token)
        .json(&json!({"text": "stop"}))
        .send()
        .await
        .unwrap();
    assert_eq!(late.status(), 409);
    let ended: Value = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(ended["status"], "ended");
    assert_eq!(ended["guidance"]["version"], 2);
    t.server.shutdown().await;
}

#[tokio::test]
async fn the_opening_request_is_parsed_like_feedback() {
    let t = common::start().await;
    let (_, _, created) =
        t.create(json!({"task": "p2p", "method": "orca", "request": "go to (3, -2) and keep at least 1.5 m from people"})).await;
    assert_eq!(created["guidance"]["goal"], json!({"x": 3.0, "y": -2.0}));
    assert_eq!(created["guidance"]["social_distance_m"], 1.5);
    assert!(created["understood"].as_str().unwrap().starts_with("Understood"));
    t.server.shutdown().await;
}

async fn error_of(resp: reqwest::Response) -> (u16, String) {
    let status = resp.status().as_u16();
    let body: Value = resp.json().await.expect("errors are JSON");
    (status, body["error"]["code"].as_str().expect("error.code").to_string())
}

#[tokio::test]
async fn bad_bodies_get_their_status_and_a_json_error() {
    let t = common::start_with(|s| s.body_limit_bytes = 4096).await;
    let post = |body: String| {
        t.http.post(t.url("/v1/episodes")).header("content-type", "application/json").body(body).send()
    };
    assert_eq!(error_of(post("{\"task\": ".into()).await.unwrap()).await, (400, "bad_json".into()));
    assert_eq!(
        error_of(post(r#"{"task": "p2p", "goal": "here"}"#.into()).await.unwrap()).await,
        (422, "invalid".into())
    );
    assert_eq!(error_of(post(r#"{"task": "fly"}"#.into()).await.unwrap()).await, (422, "invalid".into()));
    assert_eq!(error_of(post(r#"{"task": "p2p", "colour": "red"}"#.into()).await.unwrap()).await.0, 422);
    let big = format!(r#"{{"task": "p2p", "request": "{}"}}"#, "a".repeat(10_000));
    assert_eq!(error_of(post(big).await.unwrap()).await, (413, "too_large".into()));
    let out_of_range = r#"{"task": "p2p", "preferences": {"max_speed": 9}}"#;
    assert_eq!(error_of(post(out_of_range.into()).await.unwrap()).await, (422, "invalid".into()));
    let method = r#"{"task": "p2p", "method": "teleport"}"#;
    assert_eq!(error_of(post(method.into()).await.unwrap()).await, (422, "unknown_method".into()));
    let llm = r#"{"task": "p2p", "method": "orca", "llm": "oracle"}"#;
    assert_eq!(error_of(post(llm.into()).await.unwrap()).await, (422, "unknown_llm".into()));
    let no_type = t.http.post(t.url("/v1/episodes")).body(r#"{"task": "p2p"}"#).send().await.unwrap();
    assert_eq!(error_of(no_type).await.0, 415);

    let (id, token) = t.create_p2p().await;
    let feedback = |text: String| {
        t.http
            .post(t.url(&format!("/v1/episodes/{id}/feedback")))
            .bearer_auth(&token)
            .json(&json!({"text": text}))
            .send()
    };
    assert_eq!(error_of(feedback("a".repeat(2001)).await.unwrap()).await, (422, "text_too_long".into()));
    assert_eq!(error_of(feedback("   ".into()).await.unwrap()).await, (422, "empty_text".into()));
    // The episode is still usable after each refusal.
    assert_eq!(feedback("stop".into()).await.unwrap().status(), 200);

    let unknown = t.http.get(t.url("/v1/episodes/no-such-episode")).bearer_auth(&token).send().await.unwrap();
    assert_eq!(error_of(unknown).await, (404, "not_found".into()));
    let no_route = t.http.get(t.url("/v1/nothing-here")).send().await.unwrap();
    assert_eq!(error_of(no_route).await, (404, "not_found".into()));
    let page = t
        .http
        .get(t.url(&format!("/v1/episodes/{id}/memory?limit=0")))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap();
    assert_eq!(error_of(page).await.0, 422);
    let page = t
        .http
        .get(t.url(&format!("/v1/episodes/{id}/memory?after=soon")))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap();
    assert_eq!(error_of(page).await.0, 400);
    t.server.shutdown().await;
}

#[tokio::test]
async fn health_readiness_metrics_and_docs_answer() {
    let t = common::start().await;
    assert_eq!(t.http.get(t.url("/healthz")).send().await.unwrap().status(), 200);
    assert_eq!(t.http.get(t.url("/readyz")).send().await.unwrap().status(), 200);
    t.create_p2p().await;
    let metrics = t.http.get(t.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(metrics.contains("salm_episodes_active"), "{metrics}");
    let docs = t.http.get(t.url("/docs/")).send().await.unwrap();
    assert_eq!(docs.status(), 200);
    assert!(docs.text().await.unwrap().contains("swagger"), "Swagger UI is served from vendored files");
    let resp = t.http.get(t.url("/healthz")).send().await.unwrap();
    assert!(resp.headers().contains_key("x-request-id"));
    t.server.shutdown().await;
}

#[tokio::test]
async fn while_draining_readyz_answers_503_and_everything_else_is_still_served() {
    let t = common::start_with(|s| s.shutdown_drain_ms = 1500).await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    let base = t.base.clone();
    let http = t.http.clone();
    let draining = tokio::spawn(t.server.drain_then_shutdown());
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    let ready = http.get(format!("{base}/readyz")).send().await.unwrap();
    assert_eq!(ready.status(), 503, "a load balancer sees the replica going");
    assert_eq!(http.get(format!("{base}/healthz")).send().await.unwrap().status(), 200);
    common::send(&mut ws, &common::observation(0.0, 1)).await;
    assert!(common::next_of(&mut ws, "command").await["vx"].is_f64(), "robots are still served");
    draining.await.unwrap();
    assert!(http.get(format!("{base}/healthz")).send().await.is_err(), "then the listener closes");
}

#[tokio::test]
async fn an_episode_with_no_socket_and_no_call_for_episode_idle_s_is_ended_and_its_memory_kept() {
    let t = common::start_with(|s| s.episode_idle_s = 1).await;
    let (idle, idle_token) = t.create_p2p().await;
    let (busy, busy_token) = t.create_p2p().await;
    let mut ws = t.ws(&busy, &busy_token).await;
    common::send(&mut ws, &common::observation(0.0, 1)).await;
    common::next_of(&mut ws, "command").await;
    tokio::time::sleep(std::time::Duration::from_millis(1800)).await;
    let view = t.get_json(&format!("/v1/episodes/{idle}"), &idle_token).await;
    assert_eq!(view["status"], "ended", "{view}");
    let view = t.get_json(&format!("/v1/episodes/{busy}"), &busy_token).await;
    assert_eq!(view["status"], "active", "an open socket keeps it: {view}");
    // Once its socket closes, it too ends after the idle time; what it did stays readable.
    ws.close(None).await.unwrap();
    drop(ws);
    tokio::time::sleep(std::time::Duration::from_millis(1800)).await;
    let view = t.get_json(&format!("/v1/episodes/{busy}"), &busy_token).await;
    assert_eq!(view["status"], "ended", "{view}");
    let memory = t.get_json(&format!("/v1/episodes/{busy}/memory"), &busy_token).await;
    assert_eq!(memory["steps"].as_array().unwrap().len(), 1, "{memory}");
    t.server.shutdown().await;
}

#[tokio::test]
async fn one_client_address_cannot_take_every_slot_or_create_without_pause() {
    let t = common::start_with(|s| {
        s.max_episodes_per_client = 3;
        s.creations_per_minute_per_client = 600;
    })
    .await;
    let body = json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca"});
    let create = || t.http.post(t.url("/v1/episodes")).json(&body).send();
    let mut tokens = Vec::new();
    for _ in 0..3 {
        let resp = create().await.unwrap();
        assert_eq!(resp.status(), 201);
        let v: serde_json::Value = resp.json().await.unwrap();
        tokens.push((v["id"].as_str().unwrap().to_string(), v["token"].as_str().unwrap().to_string()));
    }
    let refused = create().await.unwrap();
    assert_eq!(refused.status(), 429, "127.0.0.1 holds 3 already");
    assert!(refused.headers().contains_key("retry-after"));
    // Ending one frees its slot.
    let (id, token) = &tokens[0];
    let ended = t.http.delete(t.url(&format!("/v1/episodes/{id}"))).bearer_auth(token).send().await.unwrap();
    assert!(ended.status().is_success(), "{}", ended.status());
    assert_eq!(create().await.unwrap().status(), 201);
    t.server.shutdown().await;

    // The creation rate: a burst of a minute's worth, then 429 with when to retry.
    let t = common::start_with(|s| s.creations_per_minute_per_client = 2).await;
    let statuses: Vec<u16> = {
        let mut v = Vec::new();
        for _ in 0..3 {
            v.push(t.http.post(t.url("/v1/episodes")).json(&body).send().await.unwrap().status().as_u16());
        }
        v
    };
    assert_eq!(statuses, vec![201, 201, 429], "a burst of 2, then wait");
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_landmark_named_twice_is_refused_rather_than_one_place_silently_kept() {
    let t = common::start().await;
    // JSON allows a key twice; serde would keep the last. The body is sent as text to keep both.
    let body = r#"{"task": "p2p", "method": "orca",
                   "landmarks": {"door": {"x": 4.0, "y": -2.5}, "door": {"x": -4.0, "y": 2.5}}}"#;
    let resp = t
        .http
        .post(t.url("/v1/episodes"))
        .header("content-type", "application/json")
        .body(body)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 422);
    let err: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(err["error"]["code"], "invalid");
    let message = err["error"]["message"].as_str().unwrap();
    assert!(message.contains(r#"landmark "door" is given twice"#), "{message}");
    let distinct = body.replacen("\"door\": {\"x\": -4.0", "\"desk\": {\"x\": -4.0", 1);
    let ok = t.http.post(t.url("/v1/episodes")).header("content-type", "application/json").body(distinct);
    assert_eq!(ok.send().await.unwrap().status(), 201);
    t.server.shutdown().await;
}
