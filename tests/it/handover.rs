//! Handover on one server and between replicas: a release, a feedback and a read of the same
//! episode sent together are ordered (no acknowledged change is lost, none answered as if the
//! episode had ended, none fails), an episode's protections survive its release and revival, and
//! only a replica of the same database (or the admin) can make a server release an episode.

use std::collections::BTreeMap;
use std::time::Duration;

use crate::common;

use common::{next_of, observation, send};
use salm::config::Secret;
use salm::memory::{Store, now_ms};
use serde_json::{Value, json};

const ADMIN: &str = "admin-secret";

async fn release(t: &common::TestServer, id: &str, token: &str, replica: Option<&str>) -> (u16, Value) {
    let mut req = t.http.post(t.url(&format!("/v1/episodes/{id}/release"))).bearer_auth(token);
    if let Some(r) = replica {
        req = req.header("salm-replica", r);
    }
    let resp = req.send().await.unwrap();
    (resp.status().as_u16(), resp.json().await.unwrap())
}

async fn feedback(t: &common::TestServer, id: &str, token: &str, text: &str) -> (u16, Value) {
    let resp = t
        .http
        .post(t.url(&format!("/v1/episodes/{id}/feedback")))
        .bearer_auth(token)
        .json(&json!({ "text": text }))
        .send()
        .await
        .unwrap();
    (resp.status().as_u16(), resp.json().await.unwrap())
}

#[tokio::test]
async fn feedback_release_and_reads_sent_together_never_lose_an_acknowledged_change() {
    let t = common::start_with(|s| {
        s.admin_token = Some(Secret(ADMIN.into()));
        s.feedback_per_minute = 100_000;
        s.feedback_burst = 10_000;
    })
    .await;
    let (id, token) = t.create_p2p().await;
    let mut statuses: BTreeMap<&str, BTreeMap<u16, usize>> = BTreeMap::new();
    let mut version = 1;
    for round in 0..300 {
        // Each round asks for a distance other than the last, so every acknowledged sentence is a
        // new guidance version.
        let distance = 0.6 + f64::from(round % 10) / 10.0;
        let text = format!("social distance: {distance:.1} m");
        let steer = async {
            // A retryable 503 (the episode is moving) is sent again, as docs/server.md says.
            let mut retries = 0;
            loop {
                let (status, body) = feedback(&t, &id, &token, &text).await;
                if status != 503 {
                    return (status, body, retries);
                }
                retries += 1;
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        };
        let get = async {
            let resp =
                t.http.get(t.url(&format!("/v1/episodes/{id}"))).bearer_auth(&token).send().await.unwrap();
            resp.status().as_u16()
        };
        let ((fb, body, retries), (rel, _), got) = tokio::join!(steer, release(&t, &id, ADMIN, None), get);
        *statuses.entry("feedback").or_default().entry(fb).or_default() += 1;
        *statuses.entry("feedback 503, sent again").or_default().entry(503).or_default() += retries;
        *statuses.entry("release").or_default().entry(rel).or_default() += 1;
        *statuses.entry("get").or_default().entry(got).or_default() += 1;
        assert_eq!(fb, 200, "round {round}: feedback answered {fb} {body}");
        assert_eq!(rel, 200, "round {round}: release");
        assert!(got == 200 || got == 503, "round {round}: GET answered {got}");
        assert_eq!(body["changed"], json!(["social_distance_m"]), "round {round}: {body}");
        version += 1;
        assert_eq!(body["guidance"]["version"], version, "round {round}: versions follow one another");
        // What was acknowledged is what the episode runs now, wherever it was revived.
        let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
        assert_eq!(view["status"], "active");
        assert_eq!(view["guidance"]["version"], version, "round {round}: stale guidance {view}");
        assert_eq!(view["guidance"]["social_distance_m"], (distance * 10.0).round() / 10.0);
    }
    println!("answers over 300 rounds: {statuses:?}");
    let memory = t.get_json(&format!("/v1/episodes/{id}/memory?limit=1000"), &token).await;
    let versions: Vec<u64> = memory["guidance_versions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["version"].as_u64().unwrap())
        .collect();
    assert_eq!(versions, (1..=version).collect::<Vec<u64>>(), "one stored version per acknowledged change");
    t.server.shutdown().await;
}

#[tokio::test]
async fn an_episodes_protections_survive_its_release_and_revival() {
    let t = common::start_with(|s| {
        s.admin_token = Some(Secret(ADMIN.into()));
        s.feedback_burst = 3;
        s.feedback_per_minute = 1;
        s.max_episodes_per_client = 2;
    })
    .await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    send(&mut ws, &observation(5.0, 1)).await;
    next_of(&mut ws, "command").await;
    for _ in 0..3 {
        assert_eq!(feedback(&t, &id, &token, "slow down").await.0, 200);
    }
    assert_eq!(feedback(&t, &id, &token, "slow down").await.0, 429, "the burst is spent");

    assert_eq!(release(&t, &id, ADMIN, None).await, (200, json!({"released": true})));
    let moved = next_of(&mut ws, "error").await;
    assert_eq!(moved["code"], "moved", "the robot is told to reconnect");

    // The next actor starts where the last one stopped: the allowance stays spent, the clock
    // cannot be turned back, and the counters go on.
    let (status, body) = feedback(&t, &id, &token, "slow down").await;
    assert_eq!(status, 429, "a release hands no fresh allowance: {body}");
    let mut ws = t.ws(&id, &token).await;
    send(&mut ws, &observation(0.0, 1)).await;
    let refused = next_of(&mut ws, "error").await;
    assert_eq!(refused["code"], "time_went_back", "{refused}");
    send(&mut ws, &observation(5.25, 1)).await;
    assert_eq!(next_of(&mut ws, "command").await["seq"], 1);
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["counters"]["observations"], 2, "{view}");
    assert_eq!(view["counters"]["feedback"], 3, "{view}");
    assert_eq!(view["counters"]["rejected_frames"], 1, "{view}");
    drop(ws);

    // The revived episode still counts for the address that created it.
    let (second, second_token) = t.create_p2p().await;
    assert_eq!(release(&t, &second, ADMIN, None).await.0, 200);
    assert_eq!(t.get_json(&format!("/v1/episodes/{second}"), &second_token).await["status"], "active");
    let third = t
        .http
        .post(t.url("/v1/episodes"))
        .json(&json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca"}))
        .send()
        .await
        .unwrap();
    assert_eq!(third.status(), 429, "two revived episodes still count for their client");
    t.server.shutdown().await;
}

#[tokio::test]
async fn only_a_live_replica_of_the_same_database_or_the_admin_releases_an_episode() {
    let t = common::start_with(|s| s.admin_token = Some(Secret(ADMIN.into()))).await;
    let (id, token, created) =
        t.create(json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca"})).await;
    let watch_token = created["watch_token"].as_str().unwrap();
    for (who, bearer) in
        [("the episode's token", token.as_str()), ("its watch token", watch_token), ("a guess", "guess")]
    {
        let (status, body) = release(&t, &id, bearer, None).await;
        assert_eq!(status, 403, "{who}: {body}");
        assert_eq!(body["error"]["code"], "forbidden");
    }
    // A replica presents its secret and names itself; its row must hold that secret and be alive.
    let store = Store::open(&t.dir.path().join("salm.db")).await.unwrap();
    let secret = "a-replica-secret";
    let digest = salm::episode::token_digest(secret);
    store.renew_replica("replica-b", None, now_ms() + 60_000, Some(&digest)).await.unwrap();
    store.renew_replica("replica-dead", None, now_ms() - 1, Some(&digest)).await.unwrap();
    assert_eq!(release(&t, &id, secret, None).await.0, 403, "unnamed");
    assert_eq!(release(&t, &id, secret, Some("replica-dead")).await.0, 403, "an expired replica");
    assert_eq!(release(&t, &id, "not-its-secret", Some("replica-b")).await.0, 403, "a wrong secret");
    assert_eq!(
        release(&t, &id, &token, Some("replica-b")).await.0,
        403,
        "the episode token, named as a replica"
    );
    assert_eq!(release(&t, &id, secret, Some("replica-b")).await, (200, json!({"released": true})));
    assert_eq!(release(&t, &id, secret, Some("replica-b")).await, (200, json!({"released": false})));
    // Running here again once read; then released by the admin.
    assert_eq!(t.get_json(&format!("/v1/episodes/{id}"), &token).await["status"], "active");
    assert_eq!(release(&t, &id, ADMIN, None).await, (200, json!({"released": true})));
    let (status, body) = release(&t, &"0".repeat(36), ADMIN, None).await;
    assert_eq!((status, &body["error"]["code"]), (404, &json!("not_found")));
    store.close().await;
    t.server.shutdown().await;
}
