//! The batching writer: one task that takes steps and LLM-call records off the control path and
//! writes them to the database in transactions of up to `batch` rows (and 1 MiB of observations),
//! at most one every `commit_interval`: a transaction's fixed cost (the commit, its WAL pages) is
//! shared by every step that arrived meanwhile instead of paid per step.
//! Submitting never waits: the queue is bounded, and a full queue drops the record and counts it
//! (`salm_steps_dropped_total`) rather than slow a command. Transactions are fair: they take the
//! waiting episodes' oldest steps in turn, so an episode that floods the writer waits behind its own
//! backlog, not others. `flush` waits until everything submitted before it is on disk; `close`
//! flushes and ends the task (graceful shutdown).
//!
//! The loss window. An episode submits its steps through a `StepTrail`, which knows how far the
//! writer has settled them (committed, or given up on and counted). With a flush bound set
//! (`step_flush_ms`), `StepTrail::hold_to_bound` makes the next command wait while one of the
//! episode's steps older than the bound is unsettled, so a crash can only lose the steps of the last
//! bound's worth of commands a robot received. Without one, commands never wait.

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;

use super::{MemoryError, StepRecord, Store};
use crate::llm::record::{CallSink, LlmCallRecord};
use crate::metric_names;

enum Msg {
    Step(StepRecord, Option<Settle>),
    LlmCall(LlmCallRecord),
    Flush(oneshot::Sender<()>),
    Close(oneshot::Sender<()>),
}

/// Where the writer reports one episode's progress: the number of its steps, in submission order,
/// that are settled (committed, or lost and counted).
struct Settle {
    settled: Arc<watch::Sender<u64>>,
    index: u64,
}

/// How the writer batches and how far it may fall behind.
#[derive(Clone, Copy, Debug)]
pub struct WriterSettings {
    /// Records held at once; a step beyond it is dropped and counted.
    pub queue: usize,
    /// Most steps in one transaction.
    pub batch: usize,
    /// Least time from one transaction's start to the next's (zero: the next starts at once); a
    /// flush or a close waits for it at most once.
    pub commit_interval: Duration,
    /// The loss window the trails hold their episodes' commands to (`None`: commands never wait
    /// for the database).
    pub flush_bound: Option<Duration>,
}

/// A handle to the writer task; cheap to clone, one per episode actor and one per LLM sink.
#[derive(Clone)]
pub struct StepWriter {
    tx: mpsc::Sender<Msg>,
    flush_bound: Option<Duration>,
}

impl StepWriter {
    /// Starts the writer task on the current runtime.
    pub fn spawn(store: Store, settings: WriterSettings) -> (StepWriter, JoinHandle<()>) {
        let WriterSettings { queue, batch, commit_interval, flush_bound } = settings;
        let (tx, rx) = mpsc::channel(queue);
        let task = tokio::spawn(run(store, rx, batch.max(1), queue, commit_interval));
        (StepWriter { tx, flush_bound }, task)
    }

    /// Queues a step; false (and counted) when the queue is full or the writer has closed.
    pub fn submit(&self, step: StepRecord) -> bool {
        self.send_step(step, None)
    }

    fn send_step(&self, step: StepRecord, settle: Option<Settle>) -> bool {
        let ok = self.tx.try_send(Msg::Step(step, settle)).is_ok();
        if !ok {
            metrics::counter!(metric_names::STEPS_DROPPED).increment(1);
        }
        ok
    }

    /// A trail for one episode's steps.
    pub fn trail(&self) -> StepTrail {
        let (settled, seen) = watch::channel(0);
        StepTrail {
            writer: self.clone(),
            settled: Arc::new(settled),
            seen,
            submitted: 0,
            unsettled: VecDeque::new(),
        }
    }

    /// Returns once everything submitted before this call has been written (or failed to be).
    pub async fn flush(&self) -> Result<(), MemoryError> {
        let (done, wait) = oneshot::channel();
        self.tx.send(Msg::Flush(done)).await.map_err(|_| MemoryError::WriterClosed)?;
        wait.await.map_err(|_| MemoryError::WriterClosed)
    }

    /// Writes everything queued and stops the task; later submissions are dropped.
    pub async fn close(&self) -> Result<(), MemoryError> {
        let (done, wait) = oneshot::channel();
        self.tx.send(Msg::Close(done)).await.map_err(|_| MemoryError::WriterClosed)?;
        wait.await.map_err(|_| MemoryError::WriterClosed)
    }
}

impl CallSink for StepWriter {
    fn record(&self, record: LlmCallRecord) {
        if self.tx.try_send(Msg::LlmCall(record)).is_err() {
            metrics::counter!(metric_names::LLM_RECORDS_DROPPED).increment(1);
        }
    }
}

/// One episode's steps on their way to the database, in order: submits them and holds the episode's
/// next command while the writer is further behind than the flush bound.
pub struct StepTrail {
    writer: StepWriter,
    settled: Arc<watch::Sender<u64>>,
    seen: watch::Receiver<u64>,
    /// Steps submitted so far; the next one's index.
    submitted: u64,
    /// Index and submission time of each step the writer may still hold, oldest first.
    unsettled: VecDeque<(u64, Instant)>,
}

impl StepTrail {
    /// Queues a step (never waits); false (and counted) when it was dropped.
    pub fn submit(&mut self, step: StepRecord) -> bool {
        let index = self.submitted;
        let settle = Settle { settled: self.settled.clone(), index };
        let queued = self.writer.send_step(step, Some(settle));
        if queued {
            self.submitted += 1;
            self.unsettled.push_back((index, Instant::now()));
        }
        queued
    }

    /// Returns once every step submitted more than the flush bound ago is settled, at once when
    /// there is no bound or nothing is that old. A wait is counted and timed
    /// (`salm_step_flush_waits_total`, `salm_step_flush_wait_seconds`); it ends early if the writer
    /// has shut down.
    pub async fn hold_to_bound(&mut self) {
        let Some(bound) = self.writer.flush_bound else { return };
        let settled = *self.seen.borrow();
        while self.unsettled.front().is_some_and(|(i, _)| *i < settled) {
            self.unsettled.pop_front();
        }
        let now = Instant::now();
        let Some(oldest_due) = self
            .unsettled
            .iter()
            .take_while(|(_, at)| now.duration_since(*at) > bound)
            .last()
            .map(|(i, _)| *i)
        else {
            return;
        };
        metrics::counter!(metric_names::STEP_FLUSH_WAITS).increment(1);
        tokio::select! {
            _ = self.seen.wait_for(|settled| *settled > oldest_due) => {}
            _ = self.writer.tx.closed() => {}
        }
        metrics::histogram!(metric_names::STEP_FLUSH_WAIT).record(now.elapsed().as_secs_f64());
        let settled = *self.seen.borrow();
        while self.unsettled.front().is_some_and(|(i, _)| *i < settled) {
            self.unsettled.pop_front();
        }
    }
}

/// Observation bytes one transaction takes at most, so that a few 256-human episodes cannot make
/// one transaction, and the steps of every other episode behind it, long.
const BATCH_BYTES: usize = 1 << 20;

/// One transaction's worth of records.
#[derive(Default)]
struct Pending {
    steps: Vec<StepRecord>,
    settles: Vec<Settle>,
    calls: Vec<LlmCallRecord>,
}

/// A flush or a close: the end of an intake, answered once everything before it is written.
enum Barrier {
    Flush(oneshot::Sender<()>),
    Close(oneshot::Sender<()>),
}

/// What the writer has taken off the queue and not written yet, per episode, so that one
/// episode's backlog never holds up another's next step: each transaction takes the episodes'
/// oldest steps in turn.
#[derive(Default)]
struct Backlog {
    episodes: HashMap<Arc<str>, VecDeque<(StepRecord, Option<Settle>)>>,
    /// The episodes with steps waiting, in the order they get their next turn.
    turns: VecDeque<Arc<str>>,
    steps: usize,
    calls: Vec<LlmCallRecord>,
}

impl Backlog {
    fn is_empty(&self) -> bool {
        self.steps == 0 && self.calls.is_empty()
    }

    /// Keeps a record; a flush or a close is handed back.
    fn take(&mut self, msg: Msg) -> Option<Barrier> {
        match msg {
            Msg::Step(step, settle) => {
                let queue = self.episodes.entry(step.episode_id.clone()).or_default();
                if queue.is_empty() {
                    self.turns.push_back(step.episode_id.clone());
                }
                queue.push_back((step, settle));
                self.steps += 1;
                None
            }
            Msg::LlmCall(call) => {
                self.calls.push(call);
                None
            }
            Msg::Flush(ack) => Some(Barrier::Flush(ack)),
            Msg::Close(ack) => Some(Barrier::Close(ack)),
        }
    }

    /// The next transaction: one step of each waiting episode per round, until `rows` steps or
    /// `BATCH_BYTES` of observations; every waiting LLM call record.
    fn next_batch(&mut self, rows: usize) -> Pending {
        let mut batch = Pending::default();
        let mut bytes = 0;
        while batch.steps.len() < rows && bytes < BATCH_BYTES {
            let Some(id) = self.turns.pop_front() else { break };
            let queue = self.episodes.get_mut(&id).expect("an episode with a turn has steps");
            let (step, settle) = queue.pop_front().expect("an episode with a turn has steps");
            bytes += step.observation_json.len();
            batch.steps.push(step);
            batch.settles.extend(settle);
            self.steps -= 1;
            if queue.is_empty() {
                self.episodes.remove(&id);
            } else {
                self.turns.push_back(id);
            }
        }
        batch.calls = std::mem::take(&mut self.calls);
        batch
    }

    /// Writes everything waiting, in fair transactions.
    async fn write_all(&mut self, store: &Store, rows: usize) {
        while !self.is_empty() {
            write(store, &mut self.next_batch(rows)).await;
        }
    }
}

/// The writer task. Once `interval` has passed since the last transaction began, takes what is
/// queued (up to `capacity` steps held at once), writes one fair transaction, and again; a flush or
/// a close first writes everything taken before it.
async fn run(store: Store, mut rx: mpsc::Receiver<Msg>, rows: usize, capacity: usize, interval: Duration) {
    let mut backlog = Backlog::default();
    let mut last_write: Option<Instant> = None;
    loop {
        let mut barrier = None;
        if backlog.is_empty() {
            match rx.recv().await {
                Some(msg) => barrier = backlog.take(msg),
                None => break,
            }
        }
        // Asleep until the interval is up, not woken by each step that arrives meanwhile; a flush
        // that arrives then waits the rest of the interval at most.
        if let Some(due) = last_write.map(|at| at + interval).filter(|due| *due > Instant::now())
            && barrier.is_none()
            && backlog.steps < rows
        {
            tokio::time::sleep_until(due.into()).await;
        }
        while barrier.is_none() && backlog.steps < capacity {
            match rx.try_recv() {
                Ok(msg) => barrier = backlog.take(msg),
                Err(_) => break,
            }
        }
        last_write = Some(Instant::now());
        match barrier {
            None => write(&store, &mut backlog.next_batch(rows)).await,
            Some(Barrier::Flush(ack)) => {
                backlog.write_all(&store, rows).await;
                let _ = ack.send(());
            }
            Some(Barrier::Close(ack)) => {
                rx.close();
                // Anything that raced in before the close took effect is still written.
                let mut acks = vec![ack];
                while let Ok(msg) = rx.try_recv() {
                    if let Some(Barrier::Flush(a) | Barrier::Close(a)) = backlog.take(msg) {
                        acks.push(a);
                    }
                }
                backlog.write_all(&store, rows).await;
                for ack in acks {
                    let _ = ack.send(());
                }
                return;
            }
        }
    }
    backlog.write_all(&store, rows).await;
}

/// Writes and clears `pending`. A failed transaction is retried once after a short pause (SQLite
/// busy under a checkpoint); a second failure drops the batch with an error log and a count, so
/// one bad moment cannot wedge the writer.
async fn write(store: &Store, pending: &mut Pending) {
    if !pending.steps.is_empty() {
        let n = pending.steps.len() as u64;
        let mut result = store.insert_steps(&pending.steps).await;
        if result.is_err() {
            tokio::time::sleep(Duration::from_millis(50)).await;
            result = store.insert_steps(&pending.steps).await;
        }
        match result {
            Ok(()) => metrics::counter!(metric_names::STEPS_WRITTEN).increment(n),
            Err(e) => {
                tracing::error!(error = %e, steps = n, "step batch lost");
                metrics::counter!(metric_names::STEPS_DROPPED).increment(n);
            }
        }
        pending.steps.clear();
        // Committed or counted as lost: either way the writer is done with these steps.
        for Settle { settled, index } in pending.settles.drain(..) {
            settled.send_if_modified(|n| {
                let advanced = index + 1 > *n;
                if advanced {
                    *n = index + 1;
                }
                advanced
            });
        }
    }
    if !pending.calls.is_empty() {
        if let Err(e) = store.insert_llm_calls(&pending.calls).await {
            tracing::error!(error = %e, calls = pending.calls.len(), "LLM call records lost");
            metrics::counter!(metric_names::LLM_RECORDS_DROPPED).increment(pending.calls.len() as u64);
        }
        pending.calls.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(episode: &Arc<str>, seq: u64, observation_bytes: usize) -> StepRecord {
        StepRecord {
            episode_id: episode.clone(),
            seq,
            t: seq as f64 * 0.25,
            observation_json: "x".repeat(observation_bytes),
            guidance_version: 1,
            sources: Default::default(),
            vx: 0.0,
            vy: 0.0,
            twist: crowdsim::Twist::STOP,
            safety: crate::fusion::safety::SafetyRule::None,
            latency_us: 0,
            created_at_ms: 0,
        }
    }

    fn seqs_of(batch: &Pending, episode: &Arc<str>) -> Vec<u64> {
        batch.steps.iter().filter(|s| &s.episode_id == episode).map(|s| s.seq).collect()
    }

    #[test]
    fn one_episodes_backlog_does_not_hold_up_another_episodes_next_step() {
        let (flooder, robot): (Arc<str>, Arc<str>) = ("flooder".into(), "robot".into());
        let mut backlog = Backlog::default();
        for seq in 0..1000 {
            assert!(backlog.take(Msg::Step(step(&flooder, seq, 30_000), None)).is_none());
        }
        backlog.take(Msg::Step(step(&robot, 0, 1_400), None));
        backlog.take(Msg::Step(step(&robot, 1, 1_400), None));

        // The first transaction has the robot's steps although 1,000 came before them, and stops
        // at the byte budget.
        let first = backlog.next_batch(512);
        assert_eq!(seqs_of(&first, &robot), vec![0, 1]);
        let flooded = seqs_of(&first, &flooder);
        assert_eq!(flooded, (0..flooded.len() as u64).collect::<Vec<_>>(), "each episode in order");
        assert_eq!(flooded.len(), BATCH_BYTES.div_ceil(30_000), "the byte budget ends the batch");
        let second = backlog.next_batch(512);
        assert_eq!(seqs_of(&second, &flooder)[0], flooded.len() as u64);
        let mut rest = 0;
        while backlog.steps > 0 {
            let batch = backlog.next_batch(512);
            assert!(seqs_of(&batch, &robot).is_empty());
            rest += batch.steps.len();
        }
        assert_eq!(first.steps.len() + second.steps.len() + rest, 1002);
        assert!(backlog.episodes.is_empty() && backlog.turns.is_empty() && backlog.is_empty());
    }

    #[test]
    fn a_flush_or_a_close_ends_the_intake() {
        let mut backlog = Backlog::default();
        let (ack, _wait) = oneshot::channel();
        assert!(matches!(backlog.take(Msg::Flush(ack)), Some(Barrier::Flush(_))));
        let (ack, _wait) = oneshot::channel();
        assert!(matches!(backlog.take(Msg::Close(ack)), Some(Barrier::Close(_))));
        assert!(backlog.is_empty());
    }
}
