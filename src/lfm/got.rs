//! A small graph-of-thoughts engine (after Besta et al.): a static graph of operations (Generate,
//! Score, Aggregate, Refine, KeepBest) whose edges are dependencies. Every operation whose inputs
//! are done starts at once and runs concurrently with the others, all polled by the graph's own
//! task (a `FuturesUnordered`: the thoughts wait on models, not on the CPU, and a thought that
//! computes its answer costs no task of its own); one deadline bounds the whole graph; every thought (its inputs, text, score, timing, and for LLM-backed thoughts the
//! prompt and raw answer) is kept in a `GraphTrace` for inspection, also when the graph fails.
//!
//! The engine knows nothing of navigation. What Generate, Score, Aggregate and Refine do is the
//! caller's `Operations`; KeepBest is the engine's own: it keeps the highest-scored input thought.

use std::future::Future;
use std::panic::AssertUnwindSafe;
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use futures_util::stream::FuturesUnordered;
use futures_util::{FutureExt, StreamExt};
use serde::Serialize;
use serde_json::Value;
use tokio::time::Instant;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Operation {
    Generate,
    Score,
    Aggregate,
    Refine,
    KeepBest,
}

pub type NodeId = usize;

#[derive(Debug, Clone, PartialEq)]
pub struct NodeSpec {
    pub id: NodeId,
    pub name: &'static str,
    pub op: Operation,
    /// The paper's layer (1 to 4), for display.
    pub layer: u8,
    /// Shared with every trace of the graph (`Thought::inputs`).
    pub deps: Arc<[NodeId]>,
}

/// A graph of operations. Nodes can only depend on nodes added before them, so every graph is
/// acyclic by construction.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GraphSpec {
    nodes: Vec<NodeSpec>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    #[error("node `{node}` depends on {dep}, which is not an earlier node")]
    UnknownDependency { node: &'static str, dep: NodeId },
    #[error("KeepBest node `{0}` needs at least one input")]
    EmptyKeepBest(&'static str),
}

impl GraphSpec {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn add(
        &mut self,
        name: &'static str,
        op: Operation,
        layer: u8,
        deps: &[NodeId],
    ) -> Result<NodeId, GraphError> {
        let id = self.nodes.len();
        if let Some(&dep) = deps.iter().find(|&&d| d >= id) {
            return Err(GraphError::UnknownDependency { node: name, dep });
        }
        if op == Operation::KeepBest && deps.is_empty() {
            return Err(GraphError::EmptyKeepBest(name));
        }
        self.nodes.push(NodeSpec { id, name, op, layer, deps: deps.into() });
        Ok(id)
    }

    pub fn nodes(&self) -> &[NodeSpec] {
        &self.nodes
    }

    /// The node nothing depends on, added last: the graph's answer.
    pub fn sink(&self) -> Option<NodeId> {
        self.nodes.len().checked_sub(1)
    }
}

pub use crate::llm::trace::Written;

/// A thought's structured value. The offline thoughts' values (the checklists' evidence, the
/// scores, the weights) are written as JSON only on reading: building each JSON tree every cycle,
/// and freeing it when the next cycle replaced the trace, was a large share of a busy server's
/// worker time.
pub type ThoughtValue = Written<Value>;

/// A thought's text. The offline thoughts' texts are written only on reading: no offline thought
/// reads another's text, and writing every number of every thought out as text each cycle was most
/// of the formatting in a server's decisions.
pub type ThoughtText = Written<String>;

impl ThoughtText {
    /// The text.
    pub fn to_text(&self) -> std::borrow::Cow<'_, str> {
        match self {
            Written::Now(s) => std::borrow::Cow::Borrowed(s),
            Written::OnRead(f) => std::borrow::Cow::Owned(f()),
        }
    }
}

impl From<&str> for ThoughtText {
    fn from(s: &str) -> Self {
        Written::Now(s.to_string())
    }
}

/// What one operation produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ThoughtOut {
    pub text: ThoughtText,
    pub score: Option<f64>,
    pub value: ThoughtValue,
    pub prompt: Option<String>,
    pub raw_answer: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ThoughtStatus {
    /// Its inputs never completed.
    Pending,
    Running,
    Done,
    Failed,
    /// Stopped by the deadline or by another thought's failure.
    Cancelled,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Thought {
    pub id: NodeId,
    #[schema(value_type = String)]
    pub name: &'static str,
    pub op: Operation,
    pub layer: u8,
    #[schema(value_type = Vec<NodeId>)]
    pub inputs: Arc<[NodeId]>,
    pub status: ThoughtStatus,
    #[schema(value_type = String)]
    pub text: ThoughtText,
    pub score: Option<f64>,
    #[schema(value_type = Object)]
    pub value: ThoughtValue,
    pub prompt: Option<String>,
    pub raw_answer: Option<String>,
    pub error: Option<String>,
    /// Since the graph started.
    pub started_ms: Option<f64>,
    pub latency_ms: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct GraphTrace {
    pub backend: String,
    /// Wall-clock start, milliseconds since the Unix epoch.
    pub started_at_ms: u64,
    pub deadline_ms: u64,
    pub latency_ms: f64,
    pub thoughts: Vec<Thought>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GotError {
    #[error("the graph missed its {} ms deadline", trace.deadline_ms)]
    Deadline { trace: Box<GraphTrace> },
    #[error("thought `{node}` failed: {reason}")]
    Failed { node: String, reason: String, trace: Box<GraphTrace> },
}

impl GotError {
    pub fn trace(&self) -> &GraphTrace {
        match self {
            GotError::Deadline { trace } | GotError::Failed { trace, .. } => trace,
        }
    }
}

/// The caller's Generate, Score, Aggregate and Refine. `inputs` are the dependency thoughts in
/// the order the node lists them (shared: a thought is read by every node that depends on it).
#[async_trait::async_trait]
pub trait Operations: Send + Sync + 'static {
    async fn run(&self, node: &NodeSpec, inputs: &[Arc<Thought>]) -> Result<ThoughtOut, String>;
}

/// Runs `spec` to completion or to the first failure, within `deadline`.
pub async fn execute(
    spec: &GraphSpec,
    ops: Arc<dyn Operations>,
    deadline: Duration,
    backend: &str,
) -> Result<GraphTrace, GotError> {
    let start = Instant::now();
    let deadline_at = start + deadline;
    let mut trace = GraphTrace {
        backend: backend.to_string(),
        started_at_ms: SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64),
        deadline_ms: deadline.as_millis() as u64,
        latency_ms: 0.0,
        thoughts: spec.nodes.iter().map(pending_thought).collect(),
    };
    let ms_since = |t: Instant| t.saturating_duration_since(start).as_secs_f64() * 1000.0;
    let mut running = Running::new();
    // Each finished thought, shared with the thoughts that read it until the trace takes it back.
    let mut done: Vec<Option<Arc<Thought>>> = vec![None; spec.nodes.len()];

    loop {
        launch_ready(spec, &mut trace, &mut done, &ops, &mut running, start);
        if running.is_empty() {
            break;
        }
        let joined = match tokio::time::timeout_at(deadline_at, running.next()).await {
            Err(_) => {
                drop(running);
                settle(&mut trace, done);
                cancel_unfinished(&mut trace, "deadline");
                trace.latency_ms = ms_since(Instant::now());
                return Err(GotError::Deadline { trace: Box::new(trace) });
            }
            Ok(None) => break,
            Ok(Some(joined)) => joined,
        };
        let (id, result, began, ended) = joined;
        let Ok(result) = result else {
            // Blamed, like a failure, on every thought still running: the panicking one among them.
            drop(running);
            settle(&mut trace, done);
            let names = running_names(&trace);
            let reason = format!("thought `{}` panicked", trace.thoughts[id].name);
            cancel_unfinished(&mut trace, "an operation panicked");
            trace.latency_ms = ms_since(Instant::now());
            return Err(GotError::Failed { node: names, reason, trace: Box::new(trace) });
        };
        let t = &mut trace.thoughts[id];
        t.started_ms = Some(ms_since(began));
        t.latency_ms = Some(ended.saturating_duration_since(began).as_secs_f64() * 1000.0);
        match result {
            Ok(out) => done[id] = Some(Arc::new(fill(t, out))),
            Err(reason) => {
                t.status = ThoughtStatus::Failed;
                t.error = Some(reason.clone());
                let node = t.name.to_string();
                drop(running);
                settle(&mut trace, done);
                cancel_unfinished(&mut trace, "another thought failed");
                trace.latency_ms = ms_since(Instant::now());
                return Err(GotError::Failed { node, reason, trace: Box::new(trace) });
            }
        }
    }
    drop(running);
    settle(&mut trace, done);
    trace.latency_ms = ms_since(Instant::now());
    Ok(trace)
}

/// The finished thoughts back into the trace (no longer shared once every operation is over).
fn settle(trace: &mut GraphTrace, done: Vec<Option<Arc<Thought>>>) {
    for (slot, thought) in trace.thoughts.iter_mut().zip(done) {
        if let Some(t) = thought {
            *slot = Arc::try_unwrap(t).unwrap_or_else(|shared| (*shared).clone());
        }
    }
}

/// A finished operation: its node, its result (`Err`: it panicked), when it began and ended.
type Finished = (NodeId, std::thread::Result<Result<ThoughtOut, String>>, Instant, Instant);
/// The operations in flight; dropping the set cancels them.
type Running = FuturesUnordered<Pin<Box<dyn Future<Output = Finished> + Send>>>;

fn launch_ready(
    spec: &GraphSpec,
    trace: &mut GraphTrace,
    done: &mut [Option<Arc<Thought>>],
    ops: &Arc<dyn Operations>,
    running: &mut Running,
    start: Instant,
) {
    // KeepBest completes inline and can make further nodes ready, hence the fixed point.
    let mut progressed = true;
    while progressed {
        progressed = false;
        for node in &spec.nodes {
            let ready = trace.thoughts[node.id].status == ThoughtStatus::Pending
                && node.deps.iter().all(|&d| trace.thoughts[d].status == ThoughtStatus::Done);
            if !ready {
                continue;
            }
            let inputs: Vec<Arc<Thought>> =
                node.deps.iter().map(|&d| done[d].clone().expect("a done thought is kept")).collect();
            if node.op == Operation::KeepBest {
                let out = keep_best(&inputs);
                let t = &mut trace.thoughts[node.id];
                t.started_ms = Some(Instant::now().saturating_duration_since(start).as_secs_f64() * 1000.0);
                t.latency_ms = Some(0.0);
                done[node.id] = Some(Arc::new(fill(t, out)));
                progressed = true;
                continue;
            }
            trace.thoughts[node.id].status = ThoughtStatus::Running;
            let ops = Arc::clone(ops);
            let node = node.clone();
            running.push(Box::pin(async move {
                let began = Instant::now();
                let result = AssertUnwindSafe(ops.run(&node, &inputs)).catch_unwind().await;
                (node.id, result, began, Instant::now())
            }));
        }
    }
}

/// The input with the highest score; the earliest listed wins ties, unscored inputs lose.
fn keep_best(inputs: &[Arc<Thought>]) -> ThoughtOut {
    let mut best = &inputs[0];
    for t in &inputs[1..] {
        if t.score.unwrap_or(f64::NEG_INFINITY) > best.score.unwrap_or(f64::NEG_INFINITY) {
            best = t;
        }
    }
    let (name, score) = (best.name, best.score);
    ThoughtOut {
        text: ThoughtText::on_read(move || {
            format!("kept `{name}` (score {})", score.map_or("none".into(), |s| format!("{s:.3}")))
        }),
        score: best.score,
        value: best.value.clone(),
        prompt: None,
        raw_answer: None,
    }
}

fn pending_thought(node: &NodeSpec) -> Thought {
    Thought {
        id: node.id,
        name: node.name,
        op: node.op,
        layer: node.layer,
        inputs: node.deps.clone(),
        status: ThoughtStatus::Pending,
        text: ThoughtText::default(),
        score: None,
        value: ThoughtValue::default(),
        prompt: None,
        raw_answer: None,
        error: None,
        started_ms: None,
        latency_ms: None,
    }
}

/// Marks `t` done and returns it with `out` filled in; the trace takes the whole thought back
/// (`settle`) once no operation reads it.
fn fill(t: &mut Thought, out: ThoughtOut) -> Thought {
    t.status = ThoughtStatus::Done;
    Thought {
        text: out.text,
        score: out.score,
        value: out.value,
        prompt: out.prompt,
        raw_answer: out.raw_answer,
        ..t.clone()
    }
}

fn running_names(trace: &GraphTrace) -> String {
    let names: Vec<&str> =
        trace.thoughts.iter().filter(|t| t.status == ThoughtStatus::Running).map(|t| t.name).collect();
    names.join(", ")
}

fn cancel_unfinished(trace: &mut GraphTrace, why: &str) {
    for t in &mut trace.thoughts {
        if matches!(t.status, ThoughtStatus::Running | ThoughtStatus::Pending) {
            t.status = ThoughtStatus::Cancelled;
            t.error = Some(why.to_string());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    /// Each node sleeps for its configured time and records when it ran.
    struct Sleepy {
        sleep_ms: Vec<u64>,
        fail: Option<NodeId>,
        log: Mutex<Vec<(NodeId, &'static str)>>,
    }

    #[async_trait::async_trait]
    impl Operations for Sleepy {
        async fn run(&self, node: &NodeSpec, inputs: &[Arc<Thought>]) -> Result<ThoughtOut, String> {
            self.log.lock().unwrap().push((node.id, "start"));
            tokio::time::sleep(Duration::from_millis(self.sleep_ms[node.id])).await;
            self.log.lock().unwrap().push((node.id, "end"));
            if self.fail == Some(node.id) {
                return Err("scripted failure".into());
            }
            let sum: f64 = inputs.iter().filter_map(|t| t.score).sum();
            Ok(ThoughtOut { text: node.name.into(), score: Some(sum + node.id as f64), ..Default::default() })
        }
    }

    fn diamond() -> GraphSpec {
        let mut g = GraphSpec::new();
        let a = g.add("a", Operation::Generate, 1, &[]).unwrap();
        let b = g.add("b", Operation::Generate, 1, &[]).unwrap();
        let s = g.add("s", Operation::Score, 2, &[a, b]).unwrap();
        g.add("best", Operation::KeepBest, 3, &[a, b, s]).unwrap();
        g
    }

    #[tokio::test]
    async fn independent_thoughts_run_concurrently_and_keep_best_keeps_the_highest() {
        let ops = Arc::new(Sleepy { sleep_ms: vec![100, 100, 1, 0], fail: None, log: Mutex::new(vec![]) });
        let t0 = std::time::Instant::now();
        let trace = execute(&diamond(), ops.clone(), Duration::from_secs(2), "test").await.unwrap();
        // a and b overlap: both start before either ends.
        let log = ops.log.lock().unwrap().clone();
        assert_eq!(&log[..2], &[(0, "start"), (1, "start")], "{log:?}");
        assert!(t0.elapsed() < Duration::from_millis(190), "{:?}", t0.elapsed());
        assert!(trace.thoughts.iter().all(|t| t.status == ThoughtStatus::Done));
        let best = &trace.thoughts[3];
        assert_eq!(best.score, Some(3.0)); // s: scores of a (0) + b (1) + its id (2)
        assert!(best.text.to_text().contains("`s`"));
    }

    #[tokio::test]
    async fn the_deadline_bounds_the_whole_graph_and_keeps_the_partial_trace() {
        let ops = Arc::new(Sleepy { sleep_ms: vec![10, 500, 0, 0], fail: None, log: Mutex::new(vec![]) });
        let t0 = std::time::Instant::now();
        let err = execute(&diamond(), ops, Duration::from_millis(100), "test").await.unwrap_err();
        assert!(t0.elapsed() < Duration::from_millis(300));
        let GotError::Deadline { trace } = err else { panic!("{err:?}") };
        assert_eq!(trace.thoughts[0].status, ThoughtStatus::Done);
        assert_eq!(trace.thoughts[1].status, ThoughtStatus::Cancelled);
        assert_eq!(trace.thoughts[2].status, ThoughtStatus::Cancelled);
    }

    #[tokio::test]
    async fn a_failed_thought_fails_the_graph_by_name() {
        let ops = Arc::new(Sleepy { sleep_ms: vec![0, 0, 0, 0], fail: Some(2), log: Mutex::new(vec![]) });
        let err = execute(&diamond(), ops, Duration::from_secs(1), "test").await.unwrap_err();
        let GotError::Failed { node, trace, .. } = err else { panic!() };
        assert_eq!(node, "s");
        assert_eq!(trace.thoughts[2].status, ThoughtStatus::Failed);
        assert_eq!(trace.thoughts[3].status, ThoughtStatus::Cancelled);
    }

    #[test]
    fn a_node_cannot_depend_on_a_later_one() {
        let mut g = GraphSpec::new();
        assert!(matches!(g.add("x", Operation::Score, 1, &[0]), Err(GraphError::UnknownDependency { .. })));
        assert!(matches!(g.add("k", Operation::KeepBest, 1, &[]), Err(GraphError::EmptyKeepBest(_))));
    }
}
