//! The whole system as a user drives it: `salm serve` as its own process (embedded defaults, a real
//! SQLite file, the bundled model), `salm robot` streaming a simulated robot to it over WebSocket,
//! and the feedback sentence "keep at least 1.5 m from people" posted over REST half way through
//! (what `curl -X POST .../feedback` does; `salm robot --feedback-at` sends exactly that request).
//! After the feedback, the share of steps with a pedestrian closer than 1.5 m must drop against the
//! same seeds without it (pooled over a few seeds, so one lucky crowd decides nothing).

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

use serde_json::Value;

fn salm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_salm"))
}

/// `salm serve` on a free port; killed when dropped.
struct Serve {
    child: Child,
    url: String,
}

impl Drop for Serve {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Lockstep episodes, so a seed gives the same decisions on every machine and both runs of a seed
/// differ only by the feedback (in realtime, which language result lands when depends on timing).
fn serve(db: &Path) -> Serve {
    serve_with(db, &[])
}

fn serve_with(db: &Path, extra: &[&str]) -> Serve {
    let mut child = salm()
        .args(["serve", "--bind", "127.0.0.1:0", "--default-mode", "lockstep", "--db"])
        .arg(db)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("salm serve starts");
    let stdout = child.stdout.take().expect("stdout");
    let mut lines = BufReader::new(stdout).lines();
    let url = loop {
        let line = lines.next().expect("salm serve printed its address").expect("stdout line");
        if let Some(rest) = line.strip_prefix("salm listening on ") {
            break rest.split_whitespace().next().expect("a URL").to_string();
        }
    };
    // Keep draining stdout so the server never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    Serve { child, url }
}

/// Seeds of the comparison, and the step at which the sentence is posted.
/// Seeds where the simulator plans no feedback of its own, so the posted sentence is the only change.
const SEEDS: [u64; 5] = [4, 7, 9, 12, 14];
const FEEDBACK_STEP: u64 = 5;
const SENTENCE: &str = "keep at least 1.5 m from people";

fn robot(url: &str, seed: u64, out: &Path, feedback: Option<(u64, &str)>) -> Value {
    let mut cmd = salm();
    cmd.args(["robot", "--url", url, "--task", "p2p", "--seed", &seed.to_string(), "--json"]).arg(out);
    if let Some((step, text)) = feedback {
        cmd.arg("--feedback-at").arg(step.to_string()).arg(text);
    }
    let output = cmd.output().expect("salm robot runs");
    assert!(output.status.success(), "salm robot failed: {}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_str(&std::fs::read_to_string(out).expect("robot report")).expect("report JSON")
}

/// (steps from `from_step` on with a pedestrian closer than `distance`, steps from `from_step` on).
fn closer_than(run: &Value, distance: f64, from_step: u64) -> (usize, usize) {
    let steps: Vec<&Value> = run["steps"]
        .as_array()
        .expect("steps")
        .iter()
        .filter(|s| s["step"].as_u64() >= Some(from_step))
        .collect();
    let close = steps.iter().filter(|s| s["min_pedestrian_gap_m"].as_f64().expect("gap") < distance).count();
    (close, steps.len())
}

#[test]
fn serve_robot_and_rest_feedback_keep_pedestrians_farther() {
    let dir = tempfile::tempdir().unwrap();
    let server = serve(&dir.path().join("salm.db"));
    let (mut without, mut with) = ((0, 0), (0, 0));
    for seed in SEEDS {
        let plain = robot(&server.url, seed, &dir.path().join(format!("without-{seed}.json")), None);
        let asked = robot(
            &server.url,
            seed,
            &dir.path().join(format!("with-{seed}.json")),
            Some((FEEDBACK_STEP, SENTENCE)),
        );
        assert_eq!(asked["method"], plain["method"], "the same method both times");
        assert_eq!(
            asked["guidance"]["social_distance_m"], 1.5,
            "the sentence was understood: {}",
            asked["guidance"]
        );
        assert_eq!(asked["feedback"].as_array().map(Vec::len), Some(1), "only the posted sentence");
        let feedback = &asked["feedback"][0];
        assert_eq!(feedback["channel"], "rest", "{feedback}");
        assert_eq!(feedback["changed"], serde_json::json!(["social_distance_m"]), "{feedback}");
        let (a, b) = (closer_than(&plain, 1.5, FEEDBACK_STEP), closer_than(&asked, 1.5, FEEDBACK_STEP));
        println!(
            "method {}, seed {seed}: steps from {FEEDBACK_STEP} on with a pedestrian closer than 1.5 m: without \
             feedback {}/{} ({}), with feedback {}/{} ({})",
            asked["method"], a.0, a.1, plain["outcome"], b.0, b.1, asked["outcome"]
        );
        without = (without.0 + a.0, without.1 + a.1);
        with = (with.0 + b.0, with.1 + b.1);
    }
    let share = |(close, all): (usize, usize)| close as f64 / all.max(1) as f64;
    let (before, after) = (share(without), share(with));
    println!("pooled over seeds {SEEDS:?}: share without feedback {before:.3}, with feedback {after:.3}");
    assert!(without.1 > 0 && with.1 > 0, "the episodes ran past step {FEEDBACK_STEP}");
    assert!(
        after < before,
        "the feedback did not move the robot away from people: {after:.3} >= {before:.3}"
    );
}

/// A new `orca` P2P episode on the server at `url`: its id and token.
async fn create_orca_episode(url: &str) -> (String, String) {
    let created: Value = reqwest::Client::new()
        .post(format!("{url}/v1/episodes"))
        .json(&serde_json::json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca"}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    (created["id"].as_str().unwrap().to_string(), created["token"].as_str().unwrap().to_string())
}

type Socket = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The robot's WebSocket of episode `id`.
async fn connect_ws(url: &str, id: &str, token: &str) -> Socket {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let ws_url = format!("{}/v1/episodes/{id}/ws", url.replacen("http", "ws", 1));
    let mut req = ws_url.into_client_request().unwrap();
    req.headers_mut().insert("authorization", format!("Bearer {token}").parse().unwrap());
    tokio_tungstenite::connect_async(req).await.expect("ws connects").0
}

/// Streams `n` observations from time `t0` on one socket, one at a time; returns the commands' seqs.
async fn stream(url: &str, id: &str, token: &str, t0: f64, n: usize) -> Vec<u64> {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let mut ws = connect_ws(url, id, token).await;
    let mut seqs = Vec::new();
    for i in 0..n {
        let obs = serde_json::json!({"type": "observation", "t": t0 + i as f64 * 0.25,
            "robot": {"px": 0.0, "py": 0.0, "vx": 0.0, "vy": 0.0, "radius": 0.3},
            "humans": [{"id": 1, "px": 2.0, "py": 0.5, "vx": -0.5, "vy": 0.0, "radius": 0.3}]});
        ws.send(Message::Text(obs.to_string().into())).await.unwrap();
        loop {
            let Some(Ok(Message::Text(text))) = ws.next().await else { panic!("the socket closed") };
            let frame: Value = serde_json::from_str(text.as_str()).unwrap();
            if frame["type"] == "command" {
                seqs.push(frame["seq"].as_u64().unwrap());
                break;
            }
        }
    }
    seqs
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_kill_9_no_step_number_a_robot_has_seen_is_issued_again() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("salm.db");
    let server = serve(&db);
    let (id, token) = create_orca_episode(&server.url).await;
    let seen = stream(&server.url, &id, &token, 0.0, 40).await;
    assert_eq!(seen, (0..40).collect::<Vec<u64>>());
    drop(server); // SIGKILL: the step writer's last batch may never reach the file

    let server = serve(&db);
    let after = stream(&server.url, &id, &token, 100.0, 3).await;
    let last_seen = *seen.last().unwrap();
    assert!(after.iter().all(|s| *s > last_seen), "seen up to {last_seen}, then {after:?}");
    assert!(after.windows(2).all(|w| w[1] == w[0] + 1), "{after:?}");
}

/// The loss window while the database is stalled: another process holds SQLite's write lock, so
/// the step writer can commit nothing. With `--step-flush-ms 200` the server stops answering once
/// a step is 200 ms overdue and carries on when the lock goes; killed (`kill -9`) during a second
/// stall, the steps it lost belong only to the last 200 ms of commands the robot heard. Without the
/// bound the robot kept hearing commands through the whole stall and lost all of them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_database_holds_commands_so_a_crash_loses_at_most_step_flush_ms_of_them() {
    use std::sync::{Arc, Mutex};
    use std::time::{Duration, Instant};

    use futures_util::{SinkExt, StreamExt};
    use sqlx::{Connection, Row};
    use tokio_tungstenite::tungstenite::Message;

    const BOUND: Duration = Duration::from_millis(200);
    // What loopback, a busy 2-core machine and the 50 ms observation period may add to the bound.
    const SLACK: Duration = Duration::from_millis(250);
    const STALL: Duration = Duration::from_millis(1500);

    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("salm.db");
    let server = serve_with(&db, &["--step-flush-ms", "200"]);
    let (id, token) = create_orca_episode(&server.url).await;
    let (mut tx, mut rx) = connect_ws(&server.url, &id, &token).await.split();

    // Every command heard, with when it was heard.
    let heard: Arc<Mutex<Vec<(u64, Instant)>>> = Arc::default();
    let reader = {
        let heard = heard.clone();
        tokio::spawn(async move {
            while let Some(Ok(msg)) = rx.next().await {
                let Message::Text(text) = msg else { continue };
                let frame: Value = serde_json::from_str(text.as_str()).unwrap();
                if frame["type"] == "command" {
                    heard.lock().unwrap().push((frame["seq"].as_u64().unwrap(), Instant::now()));
                }
            }
        })
    };
    // Observations every 50 ms until the server is killed.
    let sender = tokio::spawn(async move {
        for i in 0.. {
            let obs = serde_json::json!({"type": "observation", "t": i as f64 * 0.05,
                "robot": {"px": 0.0, "py": 0.0, "vx": 0.0, "vy": 0.0, "radius": 0.3},
                "humans": [{"id": 1, "px": 2.0, "py": 0.5, "vx": -0.5, "vy": 0.0, "radius": 0.3}]});
            if tx.send(Message::Text(obs.to_string().into())).await.is_err() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    let heard_since = |at: Instant| heard.lock().unwrap().iter().filter(|(_, t)| *t >= at).count();

    let options =
        sqlx::sqlite::SqliteConnectOptions::new().filename(&db).busy_timeout(Duration::from_secs(5));
    let mut lock = sqlx::SqliteConnection::connect_with(&options).await.unwrap();
    tokio::time::sleep(Duration::from_millis(800)).await;
    assert!(heard_since(Instant::now() - Duration::from_millis(500)) >= 3, "commands flow before the stall");

    // A first stall, released: commands stop within the bound and come back after it.
    sqlx::query("BEGIN IMMEDIATE").execute(&mut lock).await.unwrap();
    let stalled = Instant::now();
    tokio::time::sleep(STALL).await;
    let during = heard_since(stalled + BOUND + SLACK);
    sqlx::query("ROLLBACK").execute(&mut lock).await.unwrap();
    assert_eq!(during, 0, "commands went on while the database was stalled");
    let released = Instant::now();
    tokio::time::sleep(Duration::from_millis(800)).await;
    assert!(heard_since(released) >= 3, "commands came back after the stall");

    // A second stall, and the server killed during it.
    sqlx::query("BEGIN IMMEDIATE").execute(&mut lock).await.unwrap();
    tokio::time::sleep(STALL).await;
    drop(server); // SIGKILL while the writer waits for the lock
    sqlx::query("ROLLBACK").execute(&mut lock).await.unwrap();
    sender.abort();
    reader.abort();

    let stored: std::collections::BTreeSet<u64> = sqlx::query("SELECT seq FROM steps WHERE episode_id = ?")
        .bind(&id)
        .fetch_all(&mut lock)
        .await
        .unwrap()
        .iter()
        .map(|r| r.get::<i64, _>("seq") as u64)
        .collect();
    let heard = heard.lock().unwrap().clone();
    let last = heard.last().expect("commands were heard").1;
    let lost: Vec<(u64, Duration)> =
        heard.iter().filter(|(seq, _)| !stored.contains(seq)).map(|(seq, at)| (*seq, last - *at)).collect();
    assert!(!lost.is_empty(), "the kill during a stall lost nothing: the stall did not hold the writer");
    assert!(
        lost.iter().all(|(_, before_last)| *before_last <= BOUND + SLACK),
        "steps lost from earlier than the bound before the last command heard: {lost:?}"
    );
}

#[test]
fn serve_logs_plain_text_to_a_pipe_and_a_missing_runtime_once() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = salm()
        .args(["serve", "--bind", "127.0.0.1:0", "--ort-library"])
        .arg(dir.path().join("libonnxruntime.so.1.31.1"))
        .arg("--db")
        .arg(dir.path().join("salm.db"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("salm serve starts");
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout")).lines();
    while !stdout.next().expect("salm serve printed its address").unwrap().starts_with("salm listening") {}
    child.kill().unwrap();
    child.wait().unwrap();
    let mut log = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut log).unwrap();
    assert!(log.contains("WARN"), "{log}");
    assert!(!log.contains('\x1b'), "no colour codes in a pipe: {log:?}");
    assert_eq!(log.matches("cannot load the ONNX Runtime library").count(), 1, "{log}");
}
