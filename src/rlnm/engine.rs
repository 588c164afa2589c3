//! The inference thread: one `RlnmModel` per loaded model, owned by a dedicated OS thread so ONNX
//! Runtime never runs on the async runtime's workers. Requests from every episode queue on one
//! channel; the thread takes whatever has arrived (up to `max_batch`) and runs it as one batch, so
//! decisions of episodes that tick together are micro-batched without waiting for stragglers.
//! Dropping the last `RlnmEngine` closes the channel and the thread ends after its current batch.

use std::sync::mpsc;
use std::thread;

use crowdsim::features::Features;
use tokio::sync::oneshot;

use super::RlnmError;
use super::model::{ModelInfo, PolicyOutput, RlnmModel};

struct Request {
    features: Features,
    reply: oneshot::Sender<Result<PolicyOutput, RlnmError>>,
}

impl Request {
    fn answer(self, result: Result<PolicyOutput, RlnmError>) {
        // A caller that gave up (dropped its receiver) needs no answer.
        drop(self.reply.send(result));
    }
}

/// A handle to a model's inference thread; cheap to clone, shared by every episode using it.
#[derive(Clone)]
pub struct RlnmEngine {
    tx: mpsc::Sender<Request>,
    info: ModelInfo,
}

impl RlnmEngine {
    /// Takes ownership of a loaded model and starts its thread.
    pub fn start(model: RlnmModel, max_batch: usize) -> Result<Self, RlnmError> {
        let info = model.info().clone();
        let (tx, rx) = mpsc::channel::<Request>();
        let name = format!("rlnm-{}", info.path.file_stem().and_then(|s| s.to_str()).unwrap_or("model"));
        thread::Builder::new()
            .name(name)
            .spawn(move || serve(model, rx, max_batch.max(1)))
            .map_err(|e| RlnmError::Inference(format!("cannot start the inference thread: {e}")))?;
        Ok(Self { tx, info })
    }

    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The policy's output for `features`, computed on the inference thread.
    pub async fn infer(&self, features: Features) -> Result<PolicyOutput, RlnmError> {
        let (reply, rx) = oneshot::channel();
        self.tx.send(Request { features, reply }).map_err(|_| RlnmError::Closed)?;
        rx.await.map_err(|_| RlnmError::Closed)?
    }
}

fn serve(mut model: RlnmModel, rx: mpsc::Receiver<Request>, max_batch: usize) {
    let mut pending: Vec<Request> = Vec::with_capacity(max_batch);
    while let Ok(first) = rx.recv() {
        pending.push(first);
        while pending.len() < max_batch {
            match rx.try_recv() {
                Ok(next) => pending.push(next),
                Err(_) => break,
            }
        }
        let refs: Vec<&Features> = pending.iter().map(|r| &r.features).collect();
        match model.run(&refs) {
            Ok(outputs) => {
                for (req, out) in pending.drain(..).zip(outputs) {
                    req.answer(Ok(out));
                }
            }
            Err(_) if pending.len() > 1 => {
                // One bad input must not fail its batch-mates: retry each alone.
                for req in pending.drain(..) {
                    let result = model.run(&[&req.features]).map(|mut o| o.remove(0));
                    req.answer(result);
                }
            }
            Err(e) => {
                for req in pending.drain(..) {
                    req.answer(Err(e.clone()));
                }
            }
        }
    }
}
