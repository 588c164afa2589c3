//! The batching writer: one task that takes steps and LLM-call records off the control path and
//! writes them to SQLite in transactions of up to `batch` rows. Submitting never waits: the queue is
//! bounded, and a full queue drops the record and counts it (`salm_steps_dropped_total`) rather than
//! slow a command. `flush` waits until everything submitted before it is on disk; `close` flushes
//! and ends the task (graceful shutdown).

use std::time::Duration;

use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;

use super::{MemoryError, StepRecord, Store};
use crate::llm::record::{CallSink, LlmCallRecord};

enum Msg {
    Step(StepRecord),
    LlmCall(LlmCallRecord),
    Flush(oneshot::Sender<()>),
    Close(oneshot::Sender<()>),
}

/// A handle to the writer task; cheap to clone, one per episode actor and one per LLM sink.
#[derive(Clone)]
pub struct StepWriter {
    tx: mpsc::Sender<Msg>,
}

impl StepWriter {
    /// Starts the writer task on the current runtime.
    pub fn spawn(store: Store, queue: usize, batch: usize) -> (StepWriter, JoinHandle<()>) {
        let (tx, rx) = mpsc::channel(queue);
        let task = tokio::spawn(run(store, rx, batch.max(1)));
        (StepWriter { tx }, task)
    }

    /// Queues a step; false (and counted) when the queue is full or the writer has closed.
    pub fn submit(&self, step: StepRecord) -> bool {
        let ok = self.tx.try_send(Msg::Step(step)).is_ok();
        if !ok {
            metrics::counter!("salm_steps_dropped_total").increment(1);
        }
        ok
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

#[derive(Default)]
struct Pending {
    steps: Vec<StepRecord>,
    calls: Vec<LlmCallRecord>,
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
                Msg::Step(s) => pending.steps.push(s),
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
                    Msg::Step(s) => pending.steps.push(s),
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
    }
    if !pending.calls.is_empty() {
        if let Err(e) = store.insert_llm_calls(&pending.calls).await {
            tracing::error!(error = %e, calls = pending.calls.len(), "LLM call records lost");
            metrics::counter!("salm_llm_records_dropped_total").increment(pending.calls.len() as u64);
        }
        pending.calls.clear();
    }
}
