//! The batching writer: one task that takes steps and LLM-call records off the control path and
//! writes them to SQLite in transactions of up to `batch` rows. Submitting never waits: the queue is
//! bounded, and a full queue drops the record and counts it (`salm_steps_dropped_total`) rather than
//! slow a command. `flush` waits until everything submitted before it is on disk; `close` flushes
//! and ends the task (graceful shutdown).
//!
//! The loss window. An episode submits its steps through a `StepTrail`, which knows how far the
//! writer has settled them (committed, or given up on and counted). With a flush bound set
//! (`step_flush_ms`), `StepTrail::hold_to_bound` makes the next command wait while one of the
//! episode's steps older than the bound is unsettled, so a crash can only lose the steps of the last
//! bound's worth of commands a robot received. Without one, commands never wait.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;

use super::{MemoryError, StepRecord, Store};
use crate::llm::record::{CallSink, LlmCallRecord};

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

/// A handle to the writer task; cheap to clone, one per episode actor and one per LLM sink.
#[derive(Clone)]
pub struct StepWriter {
    tx: mpsc::Sender<Msg>,
    flush_bound: Option<Duration>,
}

impl StepWriter {
    /// Starts the writer task on the current runtime. `flush_bound` is the loss window the trails
    /// hold their episodes' commands to (`None`: commands never wait for the database).
    pub fn spawn(
        store: Store,
        queue: usize,
        batch: usize,
        flush_bound: Option<Duration>,
    ) -> (StepWriter, JoinHandle<()>) {
        let (tx, rx) = mpsc::channel(queue);
        let task = tokio::spawn(run(store, rx, batch.max(1)));
        (StepWriter { tx, flush_bound }, task)
    }

    /// Queues a step; false (and counted) when the queue is full or the writer has closed.
    pub fn submit(&self, step: StepRecord) -> bool {
        self.send_step(step, None)
    }

    fn send_step(&self, step: StepRecord, settle: Option<Settle>) -> bool {
        let ok = self.tx.try_send(Msg::Step(step, settle)).is_ok();
        if !ok {
            metrics::counter!("salm_steps_dropped_total").increment(1);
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
            metrics::counter!("salm_llm_records_dropped_total").increment(1);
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
        metrics::counter!("salm_step_flush_waits_total").increment(1);
        tokio::select! {
            _ = self.seen.wait_for(|settled| *settled > oldest_due) => {}
            _ = self.writer.tx.closed() => {}
        }
        metrics::histogram!("salm_step_flush_wait_seconds").record(now.elapsed().as_secs_f64());
        let settled = *self.seen.borrow();
        while self.unsettled.front().is_some_and(|(i, _)| *i < settled) {
            self.unsettled.pop_front();
        }
    }
}

#[derive(Default)]
struct Pending {
    steps: Vec<StepRecord>,
    settles: Vec<Settle>,
    calls: Vec<LlmCallRecord>,
}

impl Pending {
    fn push_step(&mut self, step: StepRecord, settle: Option<Settle>) {
        self.steps.push(step);
        self.settles.extend(settle);
    }
}

async fn run(store: Store, mut rx: mpsc::Receiver<Msg>, batch: usize) {
    let mut pending = Pending::default();
    while let Some(first) = rx.recv().await {
        let mut acks = Vec::new();
        let mut closing = None;
        let mut next = Some(first);
        // Take whatever is already queued, up to a batch: under load the queue fills while the
        // previous transaction runs, so batches grow exactly when they need to.
        while let Some(msg) = next.take() {
            match msg {
                Msg::Step(s, settle) => pending.push_step(s, settle),
                Msg::LlmCall(c) => pending.calls.push(c),
                Msg::Flush(ack) => acks.push(ack),
                Msg::Close(ack) => {
                    closing = Some(ack);
                    break;
                }
            }
            if pending.steps.len() + pending.calls.len() >= batch {
                break;
            }
            next = rx.try_recv().ok();
        }
        write(&store, &mut pending).await;
        for ack in acks {
            let _ = ack.send(());
        }
        if let Some(ack) = closing {
            rx.close();
            // Anything that raced in before the close took effect is still written.
            while let Ok(msg) = rx.try_recv() {
                match msg {
                    Msg::Step(s, settle) => pending.push_step(s, settle),
                    Msg::LlmCall(c) => pending.calls.push(c),
                    Msg::Flush(a) | Msg::Close(a) => {
                        let _ = a.send(());
                    }
                }
            }
            write(&store, &mut pending).await;
            let _ = ack.send(());
            return;
        }
    }
    write(&store, &mut pending).await;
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
            Ok(()) => metrics::counter!("salm_steps_written_total").increment(n),
            Err(e) => {
                tracing::error!(error = %e, steps = n, "step batch lost");
                metrics::counter!("salm_steps_dropped_total").increment(n);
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
            metrics::counter!("salm_llm_records_dropped_total").increment(pending.calls.len() as u64);
        }
        pending.calls.clear();
    }
}
