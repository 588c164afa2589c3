//! A restart keeps everything: episodes, guidance versions, feedback and every step, and an active
//! episode carries on where it stopped (guidance in force, step numbers continuing).

mod common;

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
