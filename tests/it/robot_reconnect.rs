//! A robot keeps driving when its connection dies: `salm robot`'s client runs an episode through a
//! TCP cable that the test cuts mid-episode, between the server writing a command and the robot
//! reading it. The robot reconnects with backoff and carries on under the same guidance version,
//! whether the server stayed up or restarted on the same database and port in the meantime (an
//! SQLite file, and a PostgreSQL database where `SALM_TEST_POSTGRES` names a server).

use crate::common;

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crowdsim::Task;
use crowdsim::scenario::Scenario;
use salm::config::Settings;
use salm::memory::DbLocation;
use salm::robot_client::Backoff;
use salm::robot_client::episode::{self, RobotPlan, RobotRun};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Notify, watch};

/// What marks a command frame in the server's bytes (server frames are not masked).
const COMMAND: &[u8] = br#"{"type":"command""#;

/// A TCP forwarder between the robot and the server that counts the commands it carries and, at
/// `cut_at`, withholds that command, closes every connection and refuses new ones until `restore`.
struct Cable {
    addr: SocketAddr,
    state: Arc<CableState>,
}

struct CableState {
    backend: SocketAddr,
    commands: Mutex<(usize, Option<usize>)>,
    down: watch::Sender<bool>,
    cut: Notify,
}

impl Cable {
    async fn start(backend: SocketAddr, cut_at: usize) -> Cable {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let state = Arc::new(CableState {
            backend,
            commands: Mutex::new((0, Some(cut_at))),
            down: watch::channel(false).0,
            cut: Notify::new(),
        });
        let shared = state.clone();
        tokio::spawn(async move {
            while let Ok((client, _)) = listener.accept().await {
                if *shared.down.borrow() {
                    continue; // dropped: the robot sees the connection fail
                }
                let Ok(server) = TcpStream::connect(shared.backend).await else { continue };
                tokio::spawn(carry(client, server, shared.clone()));
            }
        });
        Cable { addr, state }
    }

    /// Returns once the cable has been cut.
    async fn cut(&self) {
        if !*self.state.down.borrow() {
            self.state.cut.notified().await;
        }
    }

    fn restore(&self) {
        self.state.down.send_replace(false);
    }
}

async fn carry(client: TcpStream, server: TcpStream, state: Arc<CableState>) {
    let (mut client_rx, mut client_tx) = client.into_split();
    let (mut server_rx, mut server_tx) = server.into_split();
    let mut down = state.down.subscribe();
    let upstream = tokio::io::copy(&mut client_rx, &mut server_tx);
    let downstream = async {
        let mut buf = vec![0u8; 16 * 1024];
        let mut tail: Vec<u8> = Vec::new();
        loop {
            let n = server_rx.read(&mut buf).await?;
            if n == 0 {
                return Ok::<(), std::io::Error>(());
            }
            // Markers are searched across the boundary with the previous read.
            let mut seen = std::mem::take(&mut tail);
            let old = seen.len();
            seen.extend_from_slice(&buf[..n]);
            let mut forward_to = seen.len();
            let mut from = 0;
            while let Some(at) = find(&seen[from..], COMMAND).map(|i| from + i) {
                from = at + 1;
                let mut count = state.commands.lock().unwrap();
                count.0 += 1;
                if count.1 == Some(count.0) {
                    count.1 = None;
                    forward_to = at.max(old);
                    break;
                }
            }
            client_tx.write_all(&seen[old..forward_to]).await?;
            if forward_to < seen.len() {
                state.down.send_replace(true);
                state.cut.notify_waiters();
                return Ok(());
            }
            tail = seen[seen.len().saturating_sub(COMMAND.len() - 1)..].to_vec();
        }
    };
    tokio::select! {
        _ = upstream => {}
        _ = downstream => {}
        _ = down.wait_for(|d| *d) => {}
    }
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

/// The step the cut lands on, and the sentence said by REST before it.
const CUT_AT_COMMAND: usize = 12;
const FEEDBACK_STEP: usize = 4;

fn plan() -> RobotPlan {
    RobotPlan {
        method: Some("orca".into()),
        feedback_at: vec![(FEEDBACK_STEP, "keep at least 1.5 m from people".into())],
        reconnect: Backoff {
            first: Duration::from_millis(20),
            max: Duration::from_millis(200),
            give_up_after: Duration::from_secs(20),
        },
        ..RobotPlan::new(Task::P2p, 3)
    }
}

/// The run went on past the cut with one reconnect; the commands after it were made under the
/// guidance version in force before it (the one the REST feedback produced), and all through the
/// run the version changed only at a step where a sentence was said.
fn assert_carried_on(run: &RobotRun) {
    assert_eq!(run.reconnects.len(), 1, "{:?}", run.reconnects);
    let reconnect = &run.reconnects[0];
    let cut = CUT_AT_COMMAND - 1;
    assert_eq!(reconnect.step, cut, "the cut withheld the command of this step");
    assert!(run.steps.len() > cut + 1, "the run went on after the reconnect: {} steps", run.steps.len());
    assert_eq!(run.metrics.steps, run.commands, "every command moved the simulated robot");
    let rest = run.feedback.iter().find(|f| f.step == FEEDBACK_STEP).expect("the REST feedback");
    assert!(rest.changed.contains(&"social_distance_m".to_string()), "{rest:?}");
    assert_eq!(reconnect.guidance_version, rest.version, "the new connection states the same guidance");
    for s in &run.steps[FEEDBACK_STEP..=cut + 1] {
        assert_eq!((s.guidance_version, s.social_distance_m), (rest.version, 1.5), "step {}", s.step);
    }
    for pair in run.steps.windows(2) {
        let spoken = run.feedback.iter().any(|f| f.step == pair[1].step);
        if !spoken {
            assert_eq!(pair[1].guidance_version, pair[0].guidance_version, "step {}", pair[1].step);
        }
    }
}

#[tokio::test]
async fn a_robot_whose_socket_drops_reconnects_and_carries_on_under_the_same_guidance() {
    let t = common::start_with(|s| s.shutdown_drain_ms = 0).await;
    let cable = Cable::start(t.server.addr, CUT_AT_COMMAND).await;
    let base = format!("http://{}", cable.addr);
    let robot = tokio::spawn(async move { episode::run(&base, &Scenario::default_circle(), &plan()).await });
    cable.cut().await;
    // Down long enough for the robot's first attempts to fail and back off.
    tokio::time::sleep(Duration::from_millis(300)).await;
    cable.restore();
    let run = robot.await.unwrap().expect("the run completes");
    assert_carried_on(&run);
    assert!(run.reconnects[0].attempts > 1, "the cable refused the first attempts");
    t.server.shutdown().await;
}

/// The server stops while the robot is cut off and a new one starts on the same database and port;
/// the robot's next connection revives the episode there from memory.
async fn a_robot_carries_on_after_its_server_restarts_on(db: DbLocation) {
    let dir = tempfile::tempdir().unwrap();
    let settings = Settings { shutdown_drain_ms: 0, ..common::settings_on(db) };
    let t = common::start_in(dir, settings.clone()).await;
    let addr = t.server.addr;
    let cable = Cable::start(addr, CUT_AT_COMMAND).await;
    let base = format!("http://{}", cable.addr);
    let robot = tokio::spawn(async move { episode::run(&base, &Scenario::default_circle(), &plan()).await });
    cable.cut().await;
    let dir = t.dir;
    t.server.shutdown().await;
    let t = common::start_in(dir, Settings { bind: addr, ..settings }).await;
    cable.restore();
    let run = robot.await.unwrap().expect("the run completes on the restarted server");
    assert_carried_on(&run);
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_robot_carries_on_after_its_server_restarts_on_the_same_sqlite_file_and_port() {
    let dir = tempfile::tempdir().unwrap();
    a_robot_carries_on_after_its_server_restarts_on(DbLocation::Sqlite(dir.path().join("salm.db"))).await;
}

#[tokio::test]
async fn a_robot_carries_on_after_its_server_restarts_on_the_same_postgres_database_and_port() {
    let Some(db) = common::postgres::fresh("a_robot_carries_on_after_its_server_restarts (postgres)").await
    else {
        return;
    };
    a_robot_carries_on_after_its_server_restarts_on(db.db.clone()).await;
    db.drop().await;
}
