//! The store's behaviour, the same on both backends: every case below runs once on an SQLite file
//! (`<case>::sqlite`) and once on a fresh PostgreSQL database (`<case>::postgres`, see
//! common/postgres.rs for when that one runs). Steps and LLM calls go through the step writer, as
//! they do in the server. The last test opens an SQLite file made by an earlier release's
//! migrations (tests/fixtures/salm-0003.db), which must keep opening as the migrations move.

use crate::common;

use std::collections::BTreeMap;
use std::sync::Arc;

use crowdsim::{Guidance, Norm, Point, Task};
use salm::control::{Method, Mode, Sources};
use salm::fusion::safety::SafetyRule;
use salm::llm::{CallOutcome, CallRole, CallSink, LlmCallRecord};
use salm::memory::demos::{Demonstration, Situation};
use salm::memory::{
    Channel, DbLocation, EpisodeStatus, FeedbackRecord, NewEpisode, StepRecord, StepWriter, Store,
    WriterSettings,
};

/// Runs each case on both backends: `$case(&Store, &DbLocation)`, the location for cases that open
/// a second store on the same database.
macro_rules! on_both_backends {
    ($($case:ident),* $(,)?) => {$(
        mod $case {
            #[tokio::test]
            async fn sqlite() {
                let dir = tempfile::tempdir().unwrap();
                let db = salm::memory::DbLocation::Sqlite(dir.path().join("salm.db"));
                let store = salm::memory::Store::connect(&db).await.unwrap();
                assert_eq!(store.backend(), "sqlite");
                super::$case(&store, &db).await;
                store.close().await;
            }

            #[tokio::test]
            async fn postgres() {
                let Some(test_db) = super::common::postgres::fresh(concat!(stringify!($case), "::postgres")).await
                else {
                    return;
                };
                let store = salm::memory::Store::connect(&test_db.db).await.unwrap();
                assert_eq!(store.backend(), "postgres");
                super::$case(&store, &test_db.db).await;
                store.close().await;
                test_db.drop().await;
            }
        }
    )*};
}

on_both_backends!(
    an_episode_and_its_feedback_read_back_as_written,
    guidance_versions_and_feedback_page_after_their_cursors,
    steps_from_the_writer_page_by_sequence_number_and_a_resent_step_is_kept_once,
    a_transaction_of_many_episodes_steps_is_written_whole,
    steps_that_arrive_within_the_commit_interval_wait_for_it_and_a_flush_ends_the_wait,
    a_seq_reservation_only_grows_until_it_is_released,
    retention_deletes_only_episodes_that_ended_before_the_cutoff,
    demonstrations_read_back_as_written,
    episodes_list_newest_first,
    two_stores_on_one_database_see_each_others_commits,
    a_lease_passes_only_from_a_replica_that_expired_or_gave_it_up,
    of_two_replicas_racing_for_a_free_lease_exactly_one_wins,
);

fn episode<'a>(id: &'a str, landmarks: &'a BTreeMap<String, Point>, created_at_ms: i64) -> NewEpisode<'a> {
    NewEpisode {
        id,
        token_sha256: "00",
        task: Task::P2p,
        method: Method::Orca,
        mode: Mode::Realtime,
        llm: "offline",
        landmarks,
        kinematics: Default::default(),
        created_at_ms,
        lease_owner: "replica-a",
        client_addr: None,
        watch_token_sha256: "w",
    }
}

fn feedback(episode_id: &str, text: &str, guidance_version: u32) -> FeedbackRecord {
    FeedbackRecord {
        episode_id: episode_id.into(),
        channel: Channel::Rest,
        text: text.into(),
        parser: "offline".into(),
        understood: "nothing".into(),
        changed: vec![],
        clamped: vec![],
        guidance_version,
        error: None,
        received_at_ms: 2,
    }
}

fn step(episode_id: &str, seq: u64) -> StepRecord {
    StepRecord {
        episode_id: Arc::from(episode_id),
        seq,
        t: seq as f64 * 0.25,
        observation_json: r#"{"t":0.0,"robot":{"px":0,"py":0,"vx":0,"vy":0,"radius":0.3},"humans":[]}"#
            .to_string(),
        guidance_version: 1,
        sources: Sources { rl: Some([0.1, 0.2]), weights: Some([1.0, 0.0]), ..Default::default() },
        vx: 0.1,
        vy: 0.2,
        twist: crowdsim::Twist { linear_x: 0.1, linear_y: 0.2, angular_z: 0.0 },
        safety: SafetyRule::None,
        latency_us: 5,
        created_at_ms: 1,
    }
}

async fn an_episode_and_its_feedback_read_back_as_written(store: &Store, _: &DbLocation) {
    let landmarks = BTreeMap::from([("door".to_string(), Point::new(3.0, 4.0))]);
    let g1 = Guidance::default_for(Task::P2p);
    store.create_episode(&episode("ep1", &landmarks, 1), &g1).await.unwrap();
    let mut g2 = g1.clone();
    g2.version = 2;
    g2.social_distance_m = 1.5;
    let fb = FeedbackRecord {
        understood: "social distance 1.5 m".into(),
        changed: vec![crowdsim::Field::SocialDistanceM],
        error: Some("a note".into()),
        ..feedback("ep1", "keep 1.5 m", 2)
    };
    let id = store.commit_feedback(&fb, Some(&g2)).await.unwrap();
    let ep = store.episode("ep1").await.unwrap().unwrap();
    assert_eq!(
        (ep.landmarks, ep.status, ep.task, ep.mode),
        (landmarks, EpisodeStatus::Active, Task::P2p, Mode::Realtime)
    );
    assert_eq!(ep.ended_at_ms, None);
    let versions = store.guidance_versions("ep1").await.unwrap();
    assert_eq!(versions.len(), 2);
    assert_eq!((versions[0].guidance.clone(), versions[0].feedback_id), (g1, None));
    assert_eq!((versions[1].guidance.clone(), versions[1].feedback_id), (g2, Some(id)));
    let stored = &store.feedback("ep1").await.unwrap()[0];
    assert_eq!(stored.id, id);
    assert_eq!(stored.changed, vec![crowdsim::Field::SocialDistanceM]);
    assert_eq!((stored.guidance_version, stored.error.as_deref()), (2, Some("a note")));
    assert!(store.end_episode("ep1", 3).await.unwrap());
    assert!(!store.end_episode("ep1", 4).await.unwrap(), "ending twice reports it");
    assert_eq!(store.episode("ep1").await.unwrap().unwrap().ended_at_ms, Some(3));
    assert!(store.episode("no-such-episode").await.unwrap().is_none());
    store.ping().await.unwrap();
}

async fn guidance_versions_and_feedback_page_after_their_cursors(store: &Store, _: &DbLocation) {
    let landmarks = BTreeMap::new();
    let mut g = Guidance::default_for(Task::P2p);
    store.create_episode(&episode("ep1", &landmarks, 1), &g).await.unwrap();
    let mut ids = Vec::new();
    for v in 2..=5 {
        g.version = v;
        ids.push(
            store.commit_feedback(&feedback("ep1", &format!("sentence {v}"), v), Some(&g)).await.unwrap(),
        );
    }
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "feedback ids grow: {ids:?}");
    let page = store.guidance_versions_after("ep1", Some(2), 2).await.unwrap();
    assert_eq!(page.iter().map(|v| v.version).collect::<Vec<_>>(), [3, 4]);
    let page = store.feedback_after("ep1", Some(ids[0]), 2).await.unwrap();
    assert_eq!(page.iter().map(|f| f.text.as_str()).collect::<Vec<_>>(), ["sentence 3", "sentence 4"]);
    assert!(store.feedback_after("ep1", Some(ids[3]), 10).await.unwrap().is_empty(), "past the end");
    assert_eq!(store.guidance_versions_after("ep1", None, u32::MAX).await.unwrap().len(), 5);
}

/// A writer with `queue` and `batch`, committing as soon as it can and holding no command.
fn writer_settings(queue: usize, batch: usize) -> WriterSettings {
    WriterSettings { queue, batch, commit_interval: std::time::Duration::ZERO, flush_bound: None }
}

async fn steps_from_the_writer_page_by_sequence_number_and_a_resent_step_is_kept_once(
    store: &Store,
    _: &DbLocation,
) {
    let landmarks = BTreeMap::new();
    store.create_episode(&episode("ep1", &landmarks, 1), &Guidance::default_for(Task::P2p)).await.unwrap();
    let (writer, task) = StepWriter::spawn(store.clone(), writer_settings(64, 4));
    for seq in 0..10 {
        assert!(writer.submit(step("ep1", seq)));
    }
    writer.flush().await.unwrap();
    // A step the writer already wrote, sent again (as a retried batch would), changes nothing.
    assert!(writer.submit(StepRecord { vx: 9.0, ..step("ep1", 3) }));
    writer.record(LlmCallRecord {
        role: CallRole::Guidance,
        model: "m".into(),
        started_at_ms: 10,
        latency_ms: 20,
        attempts: 1,
        prompt_tokens: Some(3),
        completion_tokens: None,
        outcome: CallOutcome::Ok,
        error: None,
        prompt_hash: "ab".into(),
    });
    writer.close().await.unwrap();
    task.await.unwrap();
    let page = store.steps("ep1", Some(3), 4).await.unwrap();
    assert_eq!(page.iter().map(|s| s.seq).collect::<Vec<_>>(), vec![4, 5, 6, 7]);
    assert_eq!(
        page[0].sources,
        Sources { rl: Some([0.1, 0.2]), weights: Some([1.0, 0.0]), ..Default::default() }
    );
    assert_eq!((page[0].t, page[0].latency_us, page[0].observation.t), (1.0, 5, 0.0));
    assert_eq!((page[0].linear_x, page[0].linear_y, page[0].angular_z), (Some(0.1), Some(0.2), Some(0.0)));
    let all = store.steps("ep1", None, 100).await.unwrap();
    assert_eq!(all.len(), 10);
    assert_eq!(all[3].vx, 0.1, "the first write of step 3 stands");
    assert_eq!(store.last_seq("ep1").await.unwrap(), Some(9));
    assert_eq!(store.last_seq("no-such-episode").await.unwrap(), None);
    assert_eq!(store.llm_call_count().await.unwrap(), 1);
    // `salm calls` reads them back as written, from a start time on.
    let calls = store.llm_calls_since(10).await.unwrap();
    assert_eq!(calls.len(), 1);
    let c = &calls[0];
    assert_eq!((c.role.as_str(), c.outcome.as_str(), c.latency_ms, c.attempts), ("guidance", "ok", 20, 1));
    assert_eq!((c.prompt_tokens, c.completion_tokens, c.error.as_deref()), (Some(3), None, None));
    assert!(store.llm_calls_since(11).await.unwrap().is_empty());
}

/// One transaction of 203 steps from three episodes, written in statements of several sizes
/// (the writer's multi-row INSERT), reads back step for step, every value in its column.
async fn a_transaction_of_many_episodes_steps_is_written_whole(store: &Store, _: &DbLocation) {
    let landmarks = BTreeMap::new();
    let ids = ["ep1", "ep2", "ep3"];
    for id in ids {
        store.create_episode(&episode(id, &landmarks, 1), &Guidance::default_for(Task::P2p)).await.unwrap();
    }
    let (writer, task) = StepWriter::spawn(store.clone(), writer_settings(1024, 512));
    let mut sent = 0;
    for seq in 0..68 {
        for (k, id) in ids.iter().enumerate() {
            if seq == 67 && k > 0 {
                break;
            }
            let vx = seq as f64 + k as f64 / 10.0;
            assert!(writer.submit(StepRecord { vx, latency_us: sent, ..step(id, seq) }));
            sent += 1;
        }
    }
    assert_eq!(sent, 202);
    assert!(writer.submit(StepRecord { vx: -1.0, ..step("ep2", 5) }), "a step sent twice");
    writer.close().await.unwrap();
    task.await.unwrap();
    for (k, id) in ids.iter().enumerate() {
        let all = store.steps(id, None, 1000).await.unwrap();
        let want = if k == 0 { 68 } else { 67 };
        assert_eq!(all.iter().map(|s| s.seq).collect::<Vec<_>>(), (0..want).collect::<Vec<_>>(), "{id}");
        for s in &all {
            assert_eq!(s.vx, s.seq as f64 + k as f64 / 10.0, "{id} step {}: its own row", s.seq);
            assert_eq!(s.latency_us, 3 * s.seq + k as u64, "{id} step {}", s.seq);
            assert_eq!((s.t, s.vy, s.guidance_version), (s.seq as f64 * 0.25, 0.2, 1));
        }
    }
}

/// With a commit interval, a step that arrives just after a transaction waits for the interval to
/// pass; a flush waits for it too, and then everything is written.
async fn steps_that_arrive_within_the_commit_interval_wait_for_it_and_a_flush_ends_the_wait(
    store: &Store,
    _: &DbLocation,
) {
    let landmarks = BTreeMap::new();
    store.create_episode(&episode("ep1", &landmarks, 1), &Guidance::default_for(Task::P2p)).await.unwrap();
    let settings =
        WriterSettings { commit_interval: std::time::Duration::from_secs(3), ..writer_settings(64, 16) };
    let (writer, task) = StepWriter::spawn(store.clone(), settings);
    assert!(writer.submit(step("ep1", 0)));
    let first = std::time::Instant::now();
    while store.steps("ep1", None, 10).await.unwrap().is_empty() {
        assert!(first.elapsed() < std::time::Duration::from_secs(2), "the first step waits for nothing");
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    }
    assert!(writer.submit(step("ep1", 1)));
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    if first.elapsed() < std::time::Duration::from_secs(3) {
        assert_eq!(store.steps("ep1", None, 10).await.unwrap().len(), 1, "the second waits for the interval");
    }
    writer.flush().await.unwrap();
    assert_eq!(
        store.steps("ep1", None, 10).await.unwrap().len(),
        2,
        "a flush writes it once the interval is up"
    );
    writer.close().await.unwrap();
    task.await.unwrap();
}

async fn a_seq_reservation_only_grows_until_it_is_released(store: &Store, _: &DbLocation) {
    let landmarks = BTreeMap::new();
    store.create_episode(&episode("ep1", &landmarks, 1), &Guidance::default_for(Task::P2p)).await.unwrap();
    assert_eq!(store.seq_reserved("ep1").await.unwrap(), 0);
    store.reserve_seqs("ep1", 64).await.unwrap();
    store.reserve_seqs("ep1", 32).await.unwrap();
    assert_eq!(store.seq_reserved("ep1").await.unwrap(), 64, "a reservation never shrinks");
    store.reserve_seqs("ep1", 128).await.unwrap();
    assert_eq!(store.seq_reserved("ep1").await.unwrap(), 128);
    assert!(!store.release_seqs("ep1", 10, "replica-b", None).await.unwrap(), "not replica-b's to release");
    assert_eq!(store.seq_reserved("ep1").await.unwrap(), 128);
    assert!(store.release_seqs("ep1", 70, "replica-a", None).await.unwrap());
    assert_eq!(store.seq_reserved("ep1").await.unwrap(), 70, "a clean stop sets the next unissued");
    assert_eq!(store.seq_reserved("no-such-episode").await.unwrap(), 0);
}

async fn a_lease_passes_only_from_a_replica_that_expired_or_gave_it_up(store: &Store, _: &DbLocation) {
    let now = salm::memory::now_ms();
    store.renew_replica("replica-a", Some("http://10.0.0.1:8080"), now + 60_000, None).await.unwrap();
    store.renew_replica("replica-b", None, now + 60_000, None).await.unwrap();
    store
        .create_episode(&episode("ep1", &BTreeMap::new(), 1), &Guidance::default_for(Task::P2p))
        .await
        .unwrap();
    let holder = store.lease_holder("ep1").await.unwrap().unwrap();
    assert_eq!((holder.replica.as_str(), holder.url.as_deref()), ("replica-a", Some("http://10.0.0.1:8080")));
    assert!(!store.acquire_lease("ep1", "replica-b", now).await.unwrap(), "replica-a is alive");
    assert!(store.acquire_lease("ep1", "replica-a", now).await.unwrap(), "its own lease, again");
    assert_eq!(store.leased_by("replica-a").await.unwrap(), vec!["ep1".to_string()]);

    // replica-a's row runs out: it is taken as dead.
    store.renew_replica("replica-a", Some("http://10.0.0.1:8080"), now - 1, None).await.unwrap();
    assert!(store.acquire_lease("ep1", "replica-b", now).await.unwrap());
    assert_eq!(store.lease_holder("ep1").await.unwrap().unwrap().replica, "replica-b");
    assert!(store.leased_by("replica-a").await.unwrap().is_empty());
    assert!(!store.acquire_lease("ep1", "replica-a", now).await.unwrap(), "replica-b is alive");

    // A clean stop gives it up: anyone may take it at once, whoever is alive.
    assert!(store.release_seqs("ep1", 5, "replica-b", None).await.unwrap());
    assert_eq!(store.lease_holder("ep1").await.unwrap(), None);
    assert!(store.acquire_lease("ep1", "replica-a", now).await.unwrap());

    // A retired replica's row is gone, which counts as expired.
    store.renew_replica("replica-a", None, now + 60_000, None).await.unwrap();
    store.retire_replica("replica-a", now - 86_400_000).await.unwrap();
    assert_eq!(store.lease_holder("ep1").await.unwrap(), None, "no row, no holder");
    assert!(store.acquire_lease("ep1", "replica-b", now).await.unwrap());

    // An ended episode is nobody's to take.
    store.end_episode("ep1", 9).await.unwrap();
    assert!(!store.acquire_lease("ep1", "replica-a", now).await.unwrap());
    assert!(store.leased_by("replica-b").await.unwrap().is_empty());
}

async fn of_two_replicas_racing_for_a_free_lease_exactly_one_wins(store: &Store, db: &DbLocation) {
    let other = Store::connect(db).await.unwrap();
    let now = salm::memory::now_ms();
    for id in ["replica-b", "replica-c"] {
        store.renew_replica(id, None, now + 60_000, None).await.unwrap();
    }
    let g = Guidance::default_for(Task::P2p);
    for i in 0..20 {
        let id = format!("ep{i}");
        store.create_episode(&episode(&id, &BTreeMap::new(), 1), &g).await.unwrap();
        // replica-a (the creator) never registered: its episodes are free.
        let (b, c) = tokio::join!(
            store.acquire_lease(&id, "replica-b", now),
            other.acquire_lease(&id, "replica-c", now)
        );
        let (b, c) = (b.unwrap(), c.unwrap());
        assert!(b ^ c, "{id}: replica-b won {b}, replica-c won {c}");
        let winner = if b { "replica-b" } else { "replica-c" };
        assert_eq!(store.lease_holder(&id).await.unwrap().unwrap().replica, winner);
    }
    other.close().await;
}

async fn retention_deletes_only_episodes_that_ended_before_the_cutoff(store: &Store, _: &DbLocation) {
    let landmarks = BTreeMap::new();
    let mut g = Guidance::default_for(Task::P2p);
    let (writer, task) = StepWriter::spawn(store.clone(), writer_settings(64, 16));
    for (id, ended) in [("old", Some(100)), ("recent", Some(5_000)), ("live", None)] {
        g.version = 1;
        store.create_episode(&episode(id, &landmarks, 1), &g).await.unwrap();
        g.version = 2;
        store.commit_feedback(&feedback(id, "slow down", 2), Some(&g)).await.unwrap();
        writer.submit(step(id, 0));
        if let Some(at) = ended {
            store.end_episode(id, at).await.unwrap();
        }
    }
    for started_at_ms in [10, 2_000] {
        writer.record(LlmCallRecord {
            role: CallRole::Lnm,
            model: "m".into(),
            started_at_ms,
            latency_ms: 1,
            attempts: 2,
            prompt_tokens: None,
            completion_tokens: None,
            outcome: CallOutcome::Deadline,
            error: Some("late".into()),
            prompt_hash: "cd".into(),
        });
    }
    writer.close().await.unwrap();
    task.await.unwrap();
    assert_eq!(store.delete_ended_before(1_000).await.unwrap(), 1);
    assert!(store.episode("old").await.unwrap().is_none());
    assert!(store.feedback("old").await.unwrap().is_empty());
    assert!(store.guidance_versions("old").await.unwrap().is_empty());
    assert!(store.steps("old", None, 10).await.unwrap().is_empty());
    for kept in ["recent", "live"] {
        assert!(store.episode(kept).await.unwrap().is_some(), "{kept} is kept");
        assert_eq!(store.feedback(kept).await.unwrap().len(), 1);
        assert_eq!(store.guidance_versions(kept).await.unwrap().len(), 2);
        assert_eq!(store.steps(kept, None, 10).await.unwrap().len(), 1);
    }
    assert_eq!(store.llm_call_count().await.unwrap(), 1, "the call before the cutoff went");
    assert_eq!(store.delete_ended_before(1_000).await.unwrap(), 0, "nothing twice");
}

async fn demonstrations_read_back_as_written(store: &Store, _: &DbLocation) {
    let demos: Vec<Demonstration> = (0..3)
        .map(|i| Demonstration {
            method: Method::Orca,
            seed: 10_000 + i,
            step: 2 * i,
            situation: Situation {
                task: if i == 1 { Task::Hf } else { Task::P2p },
                target_distance: 4.5,
                nearest_gap: 0.75,
                nearest_bearing: -0.5,
                social_distance: 1.0,
                max_speed: 0.8,
                norm: if i == 2 { Norm::RobotFirst } else { Norm::PedestrianFirst },
            },
            forward: 0.6,
            lateral: -0.125,
        })
        .collect();
    store.insert_demonstrations(&demos).await.unwrap();
    assert_eq!(store.demonstrations(u32::MAX).await.unwrap(), demos);
    assert_eq!(store.demonstrations(2).await.unwrap(), demos[..2]);
}

async fn episodes_list_newest_first(store: &Store, _: &DbLocation) {
    let landmarks = BTreeMap::new();
    let g = Guidance::default_for(Task::P2p);
    for (id, at) in [("a", 1), ("b", 3), ("c", 2)] {
        store.create_episode(&episode(id, &landmarks, at), &g).await.unwrap();
    }
    let ids: Vec<String> = store.episodes(2).await.unwrap().into_iter().map(|e| e.id).collect();
    assert_eq!(ids, ["b", "c"]);
    let taken = store.create_episode(&episode("a", &landmarks, 9), &g).await;
    assert!(taken.is_err(), "an id is stored once");
}

/// Several servers may share one database: a second store opens it (its migrations already run)
/// and each sees what the other committed.
async fn two_stores_on_one_database_see_each_others_commits(store: &Store, db: &DbLocation) {
    let other = Store::connect(db).await.unwrap();
    let landmarks = BTreeMap::new();
    let mut g = Guidance::default_for(Task::P2p);
    store.create_episode(&episode("ep1", &landmarks, 1), &g).await.unwrap();
    assert!(other.episode("ep1").await.unwrap().is_some());
    g.version = 2;
    let mine = store.commit_feedback(&feedback("ep1", "mine", 2), Some(&g)).await.unwrap();
    let theirs = other.commit_feedback(&feedback("ep1", "theirs", 2), None).await.unwrap();
    assert_ne!(mine, theirs, "feedback ids are the database's, not a process's");
    assert_eq!(store.feedback("ep1").await.unwrap().len(), 2);
    other.reserve_seqs("ep1", 64).await.unwrap();
    assert_eq!(store.seq_reserved("ep1").await.unwrap(), 64);
    other.close().await;
}

/// An SQLite file made by the server before its migrations moved to `migrations/sqlite/` opens,
/// keeps its rows and takes new ones: the moved files kept their checksums.
#[tokio::test]
async fn an_sqlite_database_from_before_the_postgres_backend_still_opens() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("salm.db");
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/salm-0003.db");
    std::fs::copy(fixture, &path).unwrap();
    let store = Store::open(&path).await.expect("the migrations recognise the database as theirs");
    let episodes = store.episodes(10).await.unwrap();
    assert_eq!(episodes.len(), 1, "{episodes:?}");
    let id = episodes[0].id.clone();
    assert_eq!(store.guidance_versions(&id).await.unwrap().len(), 2);
    assert_eq!(store.feedback(&id).await.unwrap()[0].text, "keep 1.5 m");
    let landmarks = BTreeMap::new();
    store.create_episode(&episode("new", &landmarks, 1), &Guidance::default_for(Task::P2p)).await.unwrap();
    store.close().await;
}

/// A database the server cannot reach stops it at start, with an error that names the setting and
/// what went wrong, and never the password.
#[tokio::test]
async fn a_server_whose_database_cannot_be_reached_fails_at_start_naming_the_setting() {
    let db: DbLocation = "postgres://salm:hunter2@127.0.0.1:1/salm".parse().unwrap();
    let start = salm::app::Server::start(&common::settings_on(db), salm::app::default_parsers()).await;
    let err = start.err().expect("no server without its database").to_string();
    assert!(err.starts_with("setting `db` (postgres://salm:***@127.0.0.1:1/salm): "), "{err}");
    assert!(err.contains("refused"), "{err}");
    assert!(!err.contains("hunter2"), "{err}");
}
