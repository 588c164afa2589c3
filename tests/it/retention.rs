//! `retention_days`: a server started on a database with an episode that ended long ago deletes it
//! (steps, feedback and guidance versions with it) and keeps the others.

use crate::common;

use std::collections::BTreeMap;
use std::time::Duration;

use crowdsim::{Guidance, Task};
use salm::control::{Method, Mode};
use salm::memory::{NewEpisode, Store};

#[tokio::test]
async fn an_episode_ended_past_the_retention_is_deleted_and_a_recent_one_kept() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("salm.db");
    let store = Store::open(&db).await.unwrap();
    let landmarks = BTreeMap::new();
    let now = salm::memory::now_ms();
    for (id, ended_at) in [("ended-long-ago", 1_000), ("ended-just-now", now)] {
        let ep = NewEpisode {
            id,
            token_sha256: "00",
            task: Task::P2p,
            method: Method::Orca,
            mode: Mode::Realtime,
            llm: "offline",
            landmarks: &landmarks,
            kinematics: Default::default(),
            created_at_ms: ended_at,
            lease_owner: "r1",
            client_addr: None,
            watch_token_sha256: "w",
        };
        store.create_episode(&ep, &Guidance::default_for(Task::P2p)).await.unwrap();
        store.end_episode(id, ended_at).await.unwrap();
    }
    store.close().await;

    let mut settings = common::settings(&db);
    settings.retention_days = 30;
    let t = common::start_in(dir, settings).await;
    let reader = Store::open(&db).await.unwrap();
    let mut gone = false;
    for _ in 0..100 {
        if reader.episode("ended-long-ago").await.unwrap().is_none() {
            gone = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(gone, "the old episode is deleted at start");
    assert!(reader.guidance_versions("ended-long-ago").await.unwrap().is_empty());
    assert!(reader.episode("ended-just-now").await.unwrap().is_some(), "a recent one is kept");
    reader.close().await;
    t.server.shutdown().await;
}
