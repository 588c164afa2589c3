//! A restart keeps everything: episodes, guidance versions, feedback and every step, and an active
//! episode carries on where it stopped (guidance in force, step numbers continuing).

use crate::common;

use common::{next_of, observation, send};
use serde_json::{Value, json};

#[tokio::test]
async fn a_restarted_server_reads_back_everything_and_the_episode_carries_on() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    for i in 0..10 {
        send(&mut ws, &observation(i as f64 * 0.25, 2)).await;
        next_of(&mut ws, "command").await;
    }
    let fb = t
        .http
        .post(t.url(&format!("/v1/episodes/{id}/feedback")))
        .bearer_auth(&token)
        .json(&json!({"text": "slow down to 0.4 m/s"}))
        .send()
        .await
        .unwrap();
    assert_eq!(fb.status(), 200);
    let dir = t.dir;
    t.server.shutdown().await;

    let settings = common::settings(&dir.path().join("salm.db"));
    let t = common::start_in(dir, settings).await;
    let memory: Value = t.get_json(&format!("/v1/episodes/{id}/memory"), &token).await;
    assert_eq!(memory["steps"].as_array().unwrap().len(), 10, "steps were flushed at shutdown");
    assert_eq!(memory["guidance_versions"].as_array().unwrap().len(), 2);
    assert_eq!(memory["feedback"][0]["text"], "slow down to 0.4 m/s");
    assert_eq!(memory["steps"][3]["observation"]["t"], 0.75);

    let view: Value = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["status"], "active");
    assert_eq!(view["guidance"]["max_speed"], 0.4);

    let mut ws = t.ws(&id, &token).await;
    send(&mut ws, &observation(2.5, 2)).await;
    let cmd = next_of(&mut ws, "command").await;
    assert_eq!(cmd["seq"], 10, "numbering continues after the restart");
    assert_eq!(cmd["guidance_version"], 2);
    t.server.shutdown().await;
}

#[tokio::test]
async fn after_a_restart_only_an_authorised_caller_revives_an_episode_and_revivals_count_against_the_cap() {
    let t = common::start().await;
    let (first, first_token) = t.create_p2p().await;
    let (second, second_token) = t.create_p2p().await;
    let dir = t.dir;
    t.server.shutdown().await;

    // Room for one active episode: whichever is revived first takes it.
    let mut settings = common::settings(&dir.path().join("salm.db"));
    settings.max_active_episodes = 1;
    let t = common::start_in(dir, settings).await;
    let get = |id: String, token: Option<String>| {
        let mut req = t.http.get(t.url(&format!("/v1/episodes/{id}")));
        if let Some(token) = token {
            req = req.bearer_auth(token);
        }
        async move { req.send().await.unwrap().status().as_u16() }
    };
    // No token: 401 for an existing id and an unknown one alike; another episode's token: 404, as
    // for an unknown id.
    assert_eq!(get(second.clone(), None).await, 401);
    assert_eq!(get("no-such-episode".into(), None).await, 401);
    assert_eq!(get(second.clone(), Some(first_token.clone())).await, 404);
    assert_eq!(get("no-such-episode".into(), Some(first_token.clone())).await, 404);
    // None of those revived `second`: the one slot is still free for `first`.
    assert_eq!(get(first.clone(), Some(first_token.clone())).await, 200);
    // And a revival counts against the cap like a creation.
    assert_eq!(get(second.clone(), Some(second_token.clone())).await, 503);
    // Its memory is still readable, without reviving it.
    let memory = t.get_json(&format!("/v1/episodes/{second}/memory"), &second_token).await;
    assert_eq!(memory["episode_id"], second.as_str(), "{memory}");
    t.server.shutdown().await;
}

/// At a graceful shutdown every robot is told 1001 (going away: reconnect), never 4000 (the episode
/// ended: give up), although the episodes' actors stop while their sockets are still open.
#[tokio::test]
async fn at_shutdown_every_connected_robot_is_told_to_reconnect() {
    use futures_util::StreamExt;
    use tokio_tungstenite::tungstenite::Message;

    let t = common::start().await;
    let mut sockets = Vec::new();
    for _ in 0..24 {
        let (id, token) = t.create_p2p().await;
        let mut ws = t.ws(&id, &token).await;
        send(&mut ws, &observation(0.0, 1)).await;
        next_of(&mut ws, "command").await;
        sockets.push(ws);
    }
    t.server.shutdown().await;
    for (i, mut ws) in sockets.into_iter().enumerate() {
        let code = loop {
            match tokio::time::timeout(std::time::Duration::from_secs(5), ws.next()).await.unwrap() {
                Some(Ok(Message::Close(frame))) => break frame.map(|f| u16::from(f.code)),
                Some(Ok(_)) => continue,
                Some(Err(_)) | None => break None,
            }
        };
        assert_eq!(code, Some(1001), "robot {i}: close code at shutdown");
    }
}
