//! Several replicas on one database. In-process: an episode runs on the replica its calls reach,
//! and the one that ran it hands it over (its robot told to reconnect) with nothing lost; a replica
//! that finds an episode's lease taken behind its back stops it there. As
//! processes, the way a site runs it: two `salm serve` replicas on one PostgreSQL database behind
//! HAProxy with the committed deploy/haproxy.cfg, a robot streaming through HAProxy, and `kill -9`
//! of the replica that runs the episode mid-episode. The robot must get commands again within 3 s
//! under the same guidance version, and everything acknowledged before the kill must be stored.
//! That test needs PostgreSQL (`SALM_TEST_POSTGRES`, see common/postgres.rs) and HAProxy (`haproxy`
//! on the PATH, or `SALM_HAPROXY`); `SALM_REQUIRE_HAPROXY=1` makes a missing HAProxy a failure,
//! as in CI.

use crate::common;

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{TestServer, Ws, next_frame, observation, send};
use futures_util::StreamExt;
use salm::memory::{DbLocation, Store};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

const SENTENCE: &str = "keep at least 1.5 m from people";
/// The server's default loss window: a command leaves only once its episode's steps older than
/// this are stored.
const STEP_FLUSH: Duration = Duration::from_millis(250);

async fn connect(base: &str, id: &str, token: &str) -> Result<Ws, String> {
    let url = format!("{}/v1/episodes/{id}/ws", base.replacen("http", "ws", 1));
    let mut req = url.into_client_request().unwrap();
    req.headers_mut().insert("authorization", format!("Bearer {token}").parse().unwrap());
    match tokio::time::timeout(Duration::from_secs(5), tokio_tungstenite::connect_async(req)).await {
        Ok(Ok((ws, _))) => Ok(ws),
        Ok(Err(e)) => Err(e.to_string()),
        Err(_) => Err("no upgrade within 5 s".into()),
    }
}

async fn create(http: &reqwest::Client, base: &str) -> (String, String) {
    let resp = http
        .post(format!("{base}/v1/episodes"))
        .json(&json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca-social"}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 201);
    let v: Value = resp.json().await.unwrap();
    (v["id"].as_str().unwrap().to_string(), v["token"].as_str().unwrap().to_string())
}

async fn feedback(http: &reqwest::Client, base: &str, id: &str, token: &str) -> Value {
    let resp = http
        .post(format!("{base}/v1/episodes/{id}/feedback"))
        .bearer_auth(token)
        .json(&json!({"text": SENTENCE}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 200, "{:?}", resp.text().await);
    resp.json().await.unwrap()
}

/// Sends one observation and returns the command that answers it, skipping other frames.
async fn step(ws: &mut Ws, t: f64) -> Value {
    send(ws, &observation(t, 2)).await;
    loop {
        let frame = next_frame(ws).await;
        if frame["type"] == "command" {
            return frame;
        }
    }
}

/// The next `error` frame, skipping guidance updates.
async fn next_error(ws: &mut Ws) -> Value {
    loop {
        let frame = next_frame(ws).await;
        if frame["type"] != "guidance" {
            assert_eq!(frame["type"], "error", "{frame}");
            return frame;
        }
    }
}

/// Two replicas on one SQLite file, in this process.
async fn two_replicas() -> (TestServer, TestServer, DbLocation) {
    let a = common::start().await;
    let db = DbLocation::Sqlite(a.dir.path().join("salm.db"));
    let b = common::start_in(tempfile::tempdir().unwrap(), common::settings_on(db.clone())).await;
    (a, b, db)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_episode_runs_where_its_calls_arrive_and_the_replica_that_ran_it_hands_it_over() {
    let (a, b, db) = two_replicas().await;
    let (a_url, b_url) = (a.base.clone(), b.base.clone());
    let http = reqwest::Client::new();

    let (id, token) = a.create_p2p().await;
    let mut on_a = a.ws(&id, &token).await;
    let mut seqs = Vec::new();
    for i in 0..5 {
        seqs.push(step(&mut on_a, i as f64 * 0.25).await["seq"].as_u64().unwrap());
    }
    assert_eq!(feedback(&http, &a_url, &id, &token).await["guidance"]["version"], 2);

    let (mut viewer, _) = a.watch(&id, &token).await;

    // The robot's next connection reaches the other replica: it asks the first to hand over.
    let mut on_b = connect(&b_url, &id, &token).await.expect("the other replica takes the episode over");
    let hello = next_frame(&mut on_b).await;
    assert_eq!((hello["type"].as_str(), hello["guidance"]["version"].as_u64()), (Some("guidance"), Some(2)));
    let moved = next_error(&mut on_a).await;
    assert_eq!(moved["code"], "moved", "{moved}");
    match on_a.next().await {
        Some(Ok(Message::Close(Some(frame)))) => assert_eq!(u16::from(frame.code), 1012),
        other => panic!("the first replica's socket should close with 1012, got {other:?}"),
    }
    let closed = loop {
        match viewer.next().await {
            Some(Ok(Message::Close(frame))) => break frame,
            Some(Ok(_)) => continue,
            other => panic!("the viewer should be closed, got {other:?}"),
        }
    };
    assert_eq!(
        closed.map(|f| u16::from(f.code)),
        Some(1012),
        "a viewer is told the episode moved, not ended"
    );
    for i in 5..10 {
        let cmd = step(&mut on_b, i as f64 * 0.25).await;
        assert_eq!(cmd["guidance_version"], 2);
        seqs.push(cmd["seq"].as_u64().unwrap());
    }
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "step numbers only grow across the handover: {seqs:?}");

    // Either replica answers for it; the first asks for it back, and the second lets it go.
    let view: Value = http
        .get(format!("{a_url}/v1/episodes/{id}"))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!((view["status"].as_str(), view["guidance"]["version"].as_u64()), (Some("active"), Some(2)));
    assert_eq!(next_error(&mut on_b).await["code"], "moved");

    // Nothing acknowledged was lost on the way: both replicas stopped cleanly.
    a.server.shutdown().await;
    b.server.shutdown().await;
    let store = Store::connect(&db).await.unwrap();
    let stored: Vec<u64> = store.steps(&id, None, 100).await.unwrap().iter().map(|s| s.seq).collect();
    assert_eq!(stored, seqs);
    let versions: Vec<u32> = store.guidance_versions(&id).await.unwrap().iter().map(|v| v.version).collect();
    assert_eq!(versions, [1, 2]);
    store.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replica_that_finds_its_episode_taken_stops_it_and_the_robot_carries_on_elsewhere() {
    let (a, b, db) = two_replicas().await;
    let (id, token) = a.create_p2p().await;
    let mut on_a = a.ws(&id, &token).await;
    let last = step(&mut on_a, 0.0).await["seq"].as_u64().unwrap();

    // As another replica would that saw this one's row expired (it was cut off from the database,
    // or its clock ran behind): the lease is taken behind its back.
    let store = Store::connect(&db).await.unwrap();
    let holder = store.lease_holder(&id).await.unwrap().unwrap();
    store.renew_replica(&holder.replica, holder.url.as_deref(), 0, None).await.unwrap();
    assert!(store.acquire_lease(&id, "a-replica-that-died-since", salm::memory::now_ms()).await.unwrap());

    // Its next renewal finds out and stops the episode there; the robot reconnects to the other.
    let started = Instant::now();
    let moved =
        tokio::time::timeout(Duration::from_secs(3), next_error(&mut on_a)).await.expect("told within 3 s");
    assert_eq!(moved["code"], "moved");
    println!("stopped on the replica that lost it {:.0} ms after", started.elapsed().as_secs_f64() * 1000.0);
    let mut on_b = b.ws(&id, &token).await;
    assert!(step(&mut on_b, 1.0).await["seq"].as_u64().unwrap() > last);
    store.close().await;
    a.server.shutdown().await;
    b.server.shutdown().await;
}

/// A process killed when dropped.
struct Process(Child);

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `salm serve` on a free port of 127.0.0.1 with memory in `db`; its URL.
fn replica(db: &DbLocation) -> (Process, String) {
    let DbLocation::Postgres(url) = db else { panic!("replicas share a PostgreSQL database") };
    let mut child = Command::new(env!("CARGO_BIN_EXE_salm"))
        .args(["serve", "--bind", "127.0.0.1:0", "--db", url])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("salm serve starts");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let url = loop {
        let line = lines.next().expect("salm serve printed its address").unwrap();
        if let Some(rest) = line.strip_prefix("salm listening on ") {
            break rest.split_whitespace().next().unwrap().to_string();
        }
    };
    std::thread::spawn(move || for _ in lines {});
    (Process(child), url)
}

/// The HAProxy binary, or `None` (after saying so) when there is none and none is required.
fn haproxy_binary() -> Option<String> {
    let bin = std::env::var("SALM_HAPROXY").unwrap_or_else(|_| "haproxy".into());
    if Command::new(&bin).arg("-v").output().is_ok_and(|o| o.status.success()) {
        return Some(bin);
    }
    if std::env::var("SALM_REQUIRE_HAPROXY").as_deref() == Ok("1") {
        panic!("SALM_REQUIRE_HAPROXY=1 but `{bin}` does not run");
    }
    let _ = writeln!(std::io::stderr(), "failover: HAProxy not tested (install haproxy or set SALM_HAPROXY)");
    None
}

/// deploy/haproxy.cfg listening on `port`, with `replicas` as the servers of each backend.
fn haproxy_config(port: u16, replicas: &[&str]) -> String {
    let committed =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/haproxy.cfg")).unwrap();
    let mut out = String::new();
    for line in committed.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with("bind ") {
            out.push_str(&format!("    bind 127.0.0.1:{port}\n"));
        } else if trimmed.starts_with("server salm1 ") {
            for (i, url) in replicas.iter().enumerate() {
                out.push_str(&format!("    server salm{} {}\n", i + 1, url.trim_start_matches("http://")));
            }
        } else if !trimmed.starts_with("server ") {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// One command as the robot heard it.
#[derive(Debug, Clone, Copy)]
struct Heard {
    at: Instant,
    seq: u64,
    guidance_version: u64,
}

/// A robot streaming observations through `base` at about 20 Hz, reconnecting every 100 ms while
/// its socket is down, until `stop`.
async fn robot(
    base: String,
    id: String,
    token: String,
    heard: Arc<Mutex<Vec<Heard>>>,
    stop: Arc<tokio::sync::Notify>,
) {
    let mut t = 0.0;
    let mut ws: Option<Ws> = None;
    loop {
        let socket = match ws.as_mut() {
            Some(ws) => ws,
            None => match connect(&base, &id, &token).await {
                Ok(new) => ws.insert(new),
                Err(_) => {
                    tokio::select! {
                        _ = tokio::time::sleep(Duration::from_millis(100)) => continue,
                        _ = stop.notified() => return,
                    }
                }
            },
        };
        t += 0.05;
        if futures_util::SinkExt::send(socket, Message::Text(observation(t, 2).to_string().into()))
            .await
            .is_err()
        {
            ws = None;
            continue;
        }
        let answered = tokio::time::timeout(Duration::from_secs(1), async {
            while let Some(Ok(msg)) = socket.next().await {
                if let Message::Text(text) = msg {
                    let frame: Value = serde_json::from_str(text.as_str()).unwrap();
                    if frame["type"] == "command" {
                        return Some(frame);
                    }
                }
            }
            None
        })
        .await;
        match answered {
            Ok(Some(cmd)) => heard.lock().unwrap().push(Heard {
                at: Instant::now(),
                seq: cmd["seq"].as_u64().unwrap(),
                guidance_version: cmd["guidance_version"].as_u64().unwrap(),
            }),
            _ => ws = None,
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(50)) => {}
            _ = stop.notified() => return,
        }
    }
}

async fn wait_for(what: &str, within: Duration, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + within;
    while !done() {
        assert!(Instant::now() < deadline, "{what}: not within {within:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn behind_haproxy_a_robot_keeps_driving_when_the_replica_running_its_episode_is_killed() {
    let Some(haproxy) = haproxy_binary() else { return };
    let Some(test_db) = common::postgres::fresh("failover::behind_haproxy").await else { return };
    let mut replicas = vec![replica(&test_db.db), replica(&test_db.db)];
    let urls: Vec<String> = replicas.iter().map(|(_, url)| url.clone()).collect();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("haproxy.cfg");
    std::fs::write(&cfg, haproxy_config(port, &[&urls[0], &urls[1]])).unwrap();
    let lb = Process(
        Command::new(&haproxy)
            .arg("-db")
            .arg("-f")
            .arg(&cfg)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("haproxy starts"),
    );
    let base = format!("http://127.0.0.1:{port}");
    let http = reqwest::Client::new();
    let started = Instant::now();
    while !http.get(format!("{base}/readyz")).send().await.is_ok_and(|r| r.status() == 200) {
        assert!(started.elapsed() < Duration::from_secs(10), "HAProxy did not answer within 10 s");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }

    let (id, token) = create(&http, &base).await;
    let heard = Arc::new(Mutex::new(Vec::<Heard>::new()));
    let stop = Arc::new(tokio::sync::Notify::new());
    let driving = tokio::spawn(robot(base.clone(), id.clone(), token.clone(), heard.clone(), stop.clone()));
    wait_for("10 commands", Duration::from_secs(10), || heard.lock().unwrap().len() >= 10).await;
    assert_eq!(feedback(&http, &base, &id, &token).await["guidance"]["version"], 2);
    let from = heard.lock().unwrap().len();
    wait_for("10 commands under version 2", Duration::from_secs(10), || {
        heard.lock().unwrap()[from..].iter().filter(|h| h.guidance_version == 2).count() >= 10
    })
    .await;

    // Kill the replica that runs the episode, as the database names it.
    let store = Store::connect(&test_db.db).await.unwrap();
    let owner = store.lease_holder(&id).await.unwrap().expect("a replica holds the episode");
    let owner_url = owner.url.expect("replicas on 127.0.0.1 name their address");
    let victim = urls.iter().position(|u| *u == owner_url).expect("the owner is one of the two");
    let (mut process, _) = replicas.remove(victim);
    process.0.kill().unwrap(); // SIGKILL
    let killed_at = Instant::now();
    let before: Vec<Heard> = heard.lock().unwrap().clone();
    let n_before = before.len();
    wait_for("10 commands after the kill", Duration::from_secs(15), || {
        heard.lock().unwrap().len() >= n_before + 10
    })
    .await;
    stop.notify_waiters();
    let _ = driving.await;
    let after: Vec<Heard> = heard.lock().unwrap()[n_before..].to_vec();

    let resumed = after[0].at.duration_since(killed_at);
    println!("the robot heard a command again {:.0} ms after the kill", resumed.as_secs_f64() * 1000.0);
    assert!(resumed <= Duration::from_secs(3), "commands resumed {resumed:?} after the kill");
    assert!(after.iter().all(|h| h.guidance_version == 2), "the guidance version survives: {after:?}");
    let last_before = before.iter().map(|h| h.seq).max().unwrap();
    assert!(after.iter().all(|h| h.seq > last_before), "no step number is issued twice");
    assert_eq!(replicas.len(), 1);
    let takeover = store.lease_holder(&id).await.unwrap().expect("the survivor holds the episode");
    assert_eq!(takeover.url.as_deref(), Some(replicas[0].1.as_str()));

    // What was acknowledged before the kill is stored: the guidance versions, the feedback, and
    // every step older than the loss window at the last command heard.
    let versions: Vec<u32> = store.guidance_versions(&id).await.unwrap().iter().map(|v| v.version).collect();
    assert_eq!(versions, [1, 2]);
    assert!(store.feedback(&id).await.unwrap().iter().any(|f| f.text == SENTENCE));
    let stored: BTreeSet<u64> = store.steps(&id, None, 10_000).await.unwrap().iter().map(|s| s.seq).collect();
    let last_heard = before.last().unwrap().at;
    let acknowledged: Vec<u64> = before
        .iter()
        .filter(|h| h.at + STEP_FLUSH + Duration::from_millis(100) <= last_heard)
        .map(|h| h.seq)
        .collect();
    let lost: Vec<u64> = acknowledged.iter().copied().filter(|s| !stored.contains(s)).collect();
    assert!(lost.is_empty(), "acknowledged steps missing after the kill: {lost:?}");
    assert!(!acknowledged.is_empty());
    store.close().await;
    drop(lb);
    drop(replicas);
    test_db.drop().await;
}
