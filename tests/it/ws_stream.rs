//! The episode WebSocket end to end: 100 observations in, 100 commands out, feedback by WebSocket
//! and by REST both pushed as `guidance` frames, and every step readable page by page afterwards.

use crate::common;

use common::{next_of, observation, send};
use serde_json::{Value, json};

fn assert_safe(cmd: &Value, max_speed: f64) {
    let (vx, vy) = (cmd["vx"].as_f64().unwrap(), cmd["vy"].as_f64().unwrap());
    assert!(vx.is_finite() && vy.is_finite(), "{cmd}");
    assert!(vx.hypot(vy) <= max_speed + 1e-9, "{cmd} exceeds {max_speed}");
}

#[tokio::test]
async fn a_hundred_observations_get_a_hundred_commands_and_are_stored() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    for i in 0..100 {
        let t_obs = i as f64 * 0.25;
        send(&mut ws, &observation(t_obs, 3)).await;
        let cmd = next_of(&mut ws, "command").await;
        assert_eq!(cmd["seq"], i);
        assert_eq!(cmd["t"], t_obs);
        assert_eq!(cmd["method"], "orca");
        assert_eq!(cmd["guidance_version"], 1);
        assert!(cmd["latency_us"].is_u64() && cmd["safety"].is_string());
        assert_safe(&cmd, 1.0);
    }

    let mut seqs = Vec::new();
    let mut after: Option<u64> = None;
    loop {
        let q = after.map(|a| format!("&after={a}")).unwrap_or_default();
        let page: Value = t.get_json(&format!("/v1/episodes/{id}/memory?limit=30{q}"), &token).await;
        seqs.extend(page["steps"].as_array().unwrap().iter().map(|s| s["seq"].as_u64().unwrap()));
        match page["next_after"].as_u64() {
            Some(a) => after = Some(a),
            None => break,
        }
    }
    assert_eq!(seqs, (0..100).collect::<Vec<_>>(), "every step, once, in order");
    t.server.shutdown().await;
}

#[tokio::test]
async fn feedback_by_websocket_and_by_rest_both_arrive_as_guidance_frames() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;

    send(&mut ws, &json!({"type": "feedback", "text": "slow down to 0.5 m/s"})).await;
    let g = next_of(&mut ws, "guidance").await;
    assert_eq!(g["guidance"]["max_speed"], 0.5);
    assert_eq!(g["guidance"]["version"], 2);
    assert_eq!(g["changed"], json!(["max_speed"]));

    send(&mut ws, &observation(0.0, 2)).await;
    let cmd = next_of(&mut ws, "command").await;
    assert_eq!(cmd["guidance_version"], 2);
    assert_safe(&cmd, 0.5);

    let resp = t
        .http
        .post(t.url(&format!("/v1/episodes/{id}/feedback")))
        .bearer_auth(&token)
        .json(&json!({"text": "keep at least 1.5 m from people"}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    let pushed = next_of(&mut ws, "guidance").await;
    assert_eq!(pushed["guidance"]["social_distance_m"], 1.5);
    assert_eq!(pushed["guidance"]["version"], 3);

    send(&mut ws, &json!({"type": "feedback", "text": "lovely weather"})).await;
    let unchanged = next_of(&mut ws, "guidance").await;
    assert_eq!(unchanged["changed"], json!([]), "WebSocket feedback is always answered");
    assert!(unchanged["understood"].as_str().unwrap().starts_with("Not understood"));
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_burst_of_observations_is_answered_for_the_newest_and_the_rest_are_counted() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let ws = t.ws(&id, &token).await;
    use futures_util::{SinkExt, StreamExt};
    use std::time::Duration;
    use tokio_tungstenite::tungstenite::Message;
    let n = 200;
    // The robot reads while it sends, as a robot does: a client that only wrote would fill its
    // receive window with commands, and the server would then drop commands (counted apart) too.
    let (mut sink, mut stream) = ws.split();
    let sender = async {
        for i in 0..n {
            let frame = observation(i as f64 * 0.01, 10).to_string();
            sink.send(Message::Text(frame.into())).await.unwrap();
        }
    };
    // The last observation is always answered; earlier ones may have been replaced.
    let reader = async {
        let mut last_t = -1.0;
        let mut commands = 0u64;
        while last_t < (n - 1) as f64 * 0.01 - 1e-9 {
            let msg = tokio::time::timeout(Duration::from_secs(5), stream.next())
                .await
                .expect("a frame within 5 s")
                .expect("the connection is open")
                .expect("a readable frame");
            let Message::Text(text) = msg else { continue };
            let frame: Value = serde_json::from_str(text.as_str()).unwrap();
            if frame["type"] != "command" {
                continue;
            }
            let t_cmd = frame["t"].as_f64().unwrap();
            assert!(t_cmd > last_t, "commands answer observations in order");
            last_t = t_cmd;
            commands += 1;
        }
        commands
    };
    let ((), commands) = tokio::join!(sender, reader);
    let view: Value = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    let counters = &view["counters"];
    assert_eq!(counters["observations"], n, "counters: {counters}");
    assert_eq!(
        counters["commands"].as_u64().unwrap(),
        commands,
        "a reading client loses no command: {counters}"
    );
    assert_eq!(counters["dropped_observations"].as_u64().unwrap() + commands, n as u64);
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_newer_connection_takes_over_from_a_stale_one() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut old = t.ws(&id, &token).await;
    let mut new = t.ws(&id, &token).await;
    use futures_util::StreamExt;
    let closed = tokio::time::timeout(std::time::Duration::from_secs(5), old.next()).await.unwrap();
    assert!(
        matches!(closed, Some(Ok(tokio_tungstenite::tungstenite::Message::Close(_))) | None),
        "{closed:?}"
    );
    send(&mut new, &observation(0.0, 1)).await;
    assert_eq!(next_of(&mut new, "command").await["seq"], 0);
    t.server.shutdown().await;
}

// Several workers, as the server runs, so that the socket and the episode race as they do there.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_feedback_sent_before_an_observation_is_in_force_for_its_command() {
    let t = common::start_with(|s| s.feedback_burst = 100).await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    for round in 0..60u64 {
        let metres = if round % 2 == 0 { 1.2 } else { 0.9 };
        send(&mut ws, &json!({"type": "feedback", "text": format!("keep at least {metres} m from people")}))
            .await;
        send(&mut ws, &observation(round as f64 * 0.25, 3)).await;
        // The guidance frame answering the feedback comes first, then the command under it.
        let first = common::next_frame(&mut ws).await;
        assert_eq!(first["type"], "guidance", "round {round}: {first}");
        assert_eq!(first["guidance"]["social_distance_m"], metres);
        let version = first["guidance"]["version"].as_u64().unwrap();
        assert_eq!(version, round + 2, "every sentence made a new version");
        let cmd = next_of(&mut ws, "command").await;
        assert_eq!(cmd["guidance_version"], version, "round {round}: {cmd}");
    }
    t.server.shutdown().await;
}

#[tokio::test]
async fn feedback_beyond_the_episodes_rate_is_refused_with_429_or_rate_limited() {
    let t = common::start_with(|s| {
        s.feedback_burst = 3;
        s.feedback_per_minute = 6;
    })
    .await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    let rest = |text: &str| {
        t.http
            .post(t.url(&format!("/v1/episodes/{id}/feedback")))
            .bearer_auth(&token)
            .json(&json!({ "text": text }))
            .send()
    };
    // The burst: two over REST and one over the socket, all accepted.
    assert_eq!(rest("keep 1.2 m from people").await.unwrap().status(), 200);
    assert_eq!(rest("keep 0.9 m from people").await.unwrap().status(), 200);
    send(&mut ws, &json!({"type": "feedback", "text": "keep 1.1 m from people"})).await;
    // (The REST sentences' guidance frames come first.)
    let mut seen = Vec::new();
    while seen.last() != Some(&json!(1.1)) {
        seen.push(next_of(&mut ws, "guidance").await["guidance"]["social_distance_m"].clone());
        assert!(seen.len() <= 3, "{seen:?}");
    }
    // Then both channels are refused, with when to try again.
    let resp = rest("keep 1.5 m from people").await.unwrap();
    assert_eq!(resp.status(), 429);
    let retry: u64 = resp.headers()["retry-after"].to_str().unwrap().parse().unwrap();
    assert!((1..=10).contains(&retry), "{retry}");
    let body: Value = resp.json().await.unwrap();
    assert_eq!(body["error"]["code"], "rate_limited", "{body}");
    send(&mut ws, &json!({"type": "feedback", "text": "keep 1.5 m from people"})).await;
    let err = next_of(&mut ws, "error").await;
    assert_eq!(err["code"], "rate_limited", "{err}");
    let view: Value = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["guidance"]["social_distance_m"], 1.1, "nothing refused was applied");
    assert_eq!(view["counters"]["feedback"], 3);
    t.server.shutdown().await;
}
