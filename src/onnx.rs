//! ONNX Runtime in this process, for every model the server runs (the RLNM, the NaviSTAR model,
//! CADRL, SRNN): the runtime, loaded once; `open`, the one way a model file becomes a session (its
//! builder, threads, error mapping and metadata); and `ModelThread`, the one way async code calls a
//! model: each loaded model is owned by a thread of its own that answers calls from a queue, taking
//! what has arrived together as one batch, so ONNX Runtime never runs on the async workers or the
//! blocking pool. `ort` is built with `load-dynamic`: the library is found at run time, from a
//! setting, `ORT_DYLIB_PATH`, or where `scripts/ort-lib` installs it, and a missing or wrong library
//! is an error that names the fix, never a panic. Relative model paths (the defaults are
//! `models/...`) are found from the working directory, else from the checkout `salm` was built in or
//! the folders above the binary, so `salm` works when run from anywhere.

use std::collections::BTreeMap;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, mpsc};
use std::time::{Duration, Instant};

use ort::session::Session;
use tokio::sync::oneshot;

/// The environment variable naming the ONNX Runtime shared library.
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";

/// Where `scripts/ort-lib` installs the ONNX Runtime wheel, relative to the repository.
const ORT_VENV: &str = "target/ort-venv";

const FIX_LIBRARY: &str = "run scripts/ort-lib in the repository (it installs the onnxruntime==1.31.1 wheel \
     into target/ort-venv, where salm finds it) or point ORT_DYLIB_PATH (or --ort-library, the \
     `ort_library` setting) at a libonnxruntime.so.1.31.1";

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RuntimeError {
    #[error("no ONNX Runtime library configured: {FIX_LIBRARY}")]
    NoLibrary,
    #[error("cannot load the ONNX Runtime library {path}: {reason}; {FIX_LIBRARY}")]
    Library { path: PathBuf, reason: String },
}

/// The loaded runtime: one environment per process (ort's rule). Only a success is kept, so a wrong
/// path can be corrected by the next call.
static RUNTIME: Mutex<Option<&'static ort::environment::Environment>> = Mutex::new(None);

/// Where to find the ONNX Runtime library: the setting, else `ORT_DYLIB_PATH`, else the wheel
/// `scripts/ort-lib` installed under the working directory or one of the `search_roots`.
pub fn library_path(setting: Option<&Path>) -> Result<PathBuf, RuntimeError> {
    if let Some(p) = setting {
        return Ok(p.to_path_buf());
    }
    match std::env::var_os(ORT_DYLIB_ENV) {
        Some(p) if !p.is_empty() => Ok(PathBuf::from(p)),
        // The working directory first (salm run from a checkout), then the search roots.
        _ => std::iter::once(PathBuf::from("."))
            .chain(search_roots())
            .find_map(|root| venv_library(&root))
            .ok_or(RuntimeError::NoLibrary),
    }
}

/// The library of the wheel in `root`'s `target/ort-venv`
/// (`lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.*`), if one is installed.
pub fn venv_library(root: &Path) -> Option<PathBuf> {
    let entries = |dir: PathBuf| -> Vec<PathBuf> {
        let mut paths: Vec<PathBuf> =
            std::fs::read_dir(dir).into_iter().flatten().flatten().map(|e| e.path()).collect();
        paths.sort();
        paths
    };
    let named =
        |p: &Path, prefix: &str| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with(prefix));
    entries(root.join(ORT_VENV).join("lib")).into_iter().filter(|p| named(p, "python3")).find_map(|python| {
        let capi = python.join("site-packages/onnxruntime/capi");
        entries(capi).into_iter().find(|p| named(p, "libonnxruntime.so.") && p.is_file())
    })
}

/// Where relative paths are looked up after the working directory: the checkout this binary was
/// built in, then every folder above the binary (`target/release/salm` sits two below its checkout).
pub fn search_roots() -> Vec<PathBuf> {
    let mut roots = vec![PathBuf::from(env!("CARGO_MANIFEST_DIR"))];
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).map(Path::to_path_buf));
    }
    roots
}

/// `path` as found: itself when it is absolute or exists from the working directory, else the first
/// of `roots` that holds it, else itself (so the error names the path as given).
pub fn locate_in(path: &Path, roots: &[PathBuf]) -> PathBuf {
    if path.is_absolute() || path.exists() {
        return path.to_path_buf();
    }
    roots.iter().map(|root| root.join(path)).find(|p| p.exists()).unwrap_or_else(|| path.to_path_buf())
}

/// `locate_in` the `search_roots`: how a model path such as the default `models/rlnm.onnx` is found.
pub fn locate(path: &Path) -> PathBuf {
    locate_in(path, &search_roots())
}

/// The process's runtime, loading `library` on the first successful call.
fn runtime(library: &Path) -> Result<&'static ort::environment::Environment, RuntimeError> {
    let fail = |reason: String| RuntimeError::Library { path: library.to_path_buf(), reason };
    if !library.is_file() {
        return Err(fail("no such file".into()));
    }
    let mut slot = RUNTIME.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(env) = *slot {
        return Ok(env);
    }
    let builder = ort::init_from(library).map_err(|e| fail(e.to_string()))?;
    let env = builder.with_name("salm").build().map_err(|e| fail(e.to_string()))?;
    let env: &'static ort::environment::Environment = Box::leak(Box::new(env));
    *slot = Some(env);
    Ok(env)
}

/// How a model's own error says that its file could not be opened; `open` maps into it.
pub trait OpenError: From<RuntimeError> {
    /// There is no file at `path`.
    fn missing(path: &Path) -> Self;
    /// The file at `path` is not a model ONNX Runtime can run, or its metadata cannot be read.
    fn unusable(path: &Path, reason: String) -> Self;
}

/// A model file's metadata (`metadata_props`), as its exporter in `training/` wrote it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Metadata(BTreeMap<String, String>);

impl Metadata {
    pub fn get(&self, key: &str) -> Option<&str> {
        self.0.get(key).map(String::as_str)
    }
}

/// A model file in ONNX Runtime: its session and its metadata.
pub struct Opened {
    pub session: Session,
    pub metadata: Metadata,
}

/// Opens the model at `path` with `threads` intra-op threads (at least one), loading the runtime
/// from `library` on the first call in the process.
pub fn open<E: OpenError>(path: &Path, library: &Path, threads: usize) -> Result<Opened, E> {
    let env = runtime(library)?;
    if !path.is_file() {
        return Err(E::missing(path));
    }
    let unusable = |e: ort::Error| E::unusable(path, e.to_string());
    let session = Session::builder(env)
        .and_then(|b| b.with_intra_threads(threads.max(1)).map_err(Into::into))
        .and_then(|mut b| b.commit_from_file(path))
        .map_err(unusable)?;
    let meta = session.metadata().map_err(unusable)?;
    let keys = meta.custom_keys().map_err(unusable)?;
    let metadata = Metadata(keys.into_iter().filter_map(|k| meta.custom(&k).map(|v| (k, v))).collect());
    drop(meta);
    Ok(Opened { session, metadata })
}

/// A model that answers calls on its `ModelThread`.
pub trait Serve: Send + 'static {
    type Call: Send + 'static;
    type Answer: Send + 'static;
    /// The answers to `calls`, which arrived together (at most the thread's batch size), one per
    /// call and in their order.
    fn serve(&mut self, calls: Vec<Self::Call>) -> Vec<Self::Answer>;
}

/// Why a call to a `ModelThread` has no answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CallError {
    #[error("the model's thread has stopped")]
    Stopped,
    #[error("the model panicked on this call")]
    Panicked,
}

type Reply<M> = oneshot::Sender<Result<<M as Serve>::Answer, CallError>>;

/// A handle to the thread that owns a loaded model; cheap to clone, shared by every episode that
/// runs it. Dropping the last handle closes the queue, and the thread ends after its current batch.
pub struct ModelThread<M: Serve> {
    tx: mpsc::Sender<(M::Call, Reply<M>)>,
}

impl<M: Serve> Clone for ModelThread<M> {
    fn clone(&self) -> Self {
        Self { tx: self.tx.clone() }
    }
}

impl<M: Serve> ModelThread<M> {
    /// Starts the thread `{kind}-{file stem of path}` that owns `model` and answers its calls in
    /// batches as `batching` says.
    pub fn start(kind: &str, path: &Path, model: M, batching: Batching) -> std::io::Result<Self> {
        let name = format!("{kind}-{}", path.file_stem().and_then(|s| s.to_str()).unwrap_or("model"));
        let (tx, rx) = mpsc::channel();
        std::thread::Builder::new().name(name).spawn(move || serve(model, rx, batching))?;
        Ok(Self { tx })
    }

    /// The model's answer to `call`, computed on its thread.
    pub async fn call(&self, call: M::Call) -> Result<M::Answer, CallError> {
        let (reply, rx) = oneshot::channel();
        self.tx.send((call, reply)).map_err(|_| CallError::Stopped)?;
        rx.await.map_err(|_| CallError::Stopped)?
    }
}

/// How a model's thread forms its batches: every call that has arrived, at most `max_batch` (at
/// least one); and while calls arrive faster than one per `wait`, it waits up to `wait` from the
/// first call of a batch for more to join it. ONNX Runtime's cost per call falls steeply with the
/// batch (the RLNM's: 140 us alone, 65 us each in a batch of 8; docs/server.md), so under load a
/// short wait buys back far more model time than it adds to a command's latency; a robot alone never
/// waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Batching {
    pub max_batch: usize,
    pub wait: Duration,
}

impl Batching {
    /// One call at a time.
    pub const SINGLE: Batching = Batching { max_batch: 1, wait: Duration::ZERO };
}

/// The rate calls arrive at, counted over windows of `RATE_WINDOW`.
const RATE_WINDOW: Duration = Duration::from_millis(100);

/// Whether calls are arriving faster than one per `wait`: the count of the last full window of
/// `RATE_WINDOW` against the window's length.
struct Arrivals {
    window_start: Instant,
    in_window: u32,
    busy: bool,
}

impl Arrivals {
    fn new() -> Self {
        Self { window_start: Instant::now(), in_window: 0, busy: false }
    }

    /// Counts `n` calls that arrived by `now`; true while the last full window saw more than one
    /// call per `wait`.
    fn count(&mut self, n: u32, now: Instant, wait: Duration) -> bool {
        let elapsed = now.saturating_duration_since(self.window_start);
        if elapsed >= RATE_WINDOW {
            // Calls per `wait` in the window just ended; a window stretches over a spell without
            // calls, so after one the rate is low.
            let per_wait = f64::from(self.in_window) * wait.as_secs_f64() / elapsed.as_secs_f64();
            self.busy = per_wait > 1.0;
            self.window_start = now;
            self.in_window = 0;
        }
        self.in_window += n;
        self.busy
    }
}

fn serve<M: Serve>(mut model: M, rx: mpsc::Receiver<(M::Call, Reply<M>)>, batching: Batching) {
    let max_batch = batching.max_batch.max(1);
    let mut calls = Vec::with_capacity(max_batch);
    let mut replies: Vec<Reply<M>> = Vec::with_capacity(max_batch);
    let mut arrivals = Arrivals::new();
    while let Ok((call, reply)) = rx.recv() {
        let first = Instant::now();
        calls.push(call);
        replies.push(reply);
        while calls.len() < max_batch {
            match rx.try_recv() {
                Ok((call, reply)) => {
                    calls.push(call);
                    replies.push(reply);
                }
                Err(_) => break,
            }
        }
        if arrivals.count(calls.len() as u32, first, batching.wait) && !batching.wait.is_zero() {
            let until = first + batching.wait;
            while calls.len() < max_batch {
                let left = until.saturating_duration_since(Instant::now());
                match rx.recv_timeout(left) {
                    Ok((call, reply)) => {
                        calls.push(call);
                        replies.push(reply);
                        arrivals.in_window += 1;
                    }
                    Err(_) => break,
                }
            }
        }
        let batch = std::mem::take(&mut calls);
        // A caller that gave up (dropped its receiver) needs no answer.
        match std::panic::catch_unwind(AssertUnwindSafe(|| model.serve(batch))) {
            Ok(answers) => {
                // A reply left without an answer is dropped with the drain: its caller hears `Stopped`.
                for (reply, answer) in replies.drain(..).zip(answers) {
                    drop(reply.send(Ok(answer)));
                }
            }
            // A panicking call fails its batch, never the model's later calls.
            Err(_) => {
                for reply in replies.drain(..) {
                    drop(reply.send(Err(CallError::Panicked)));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Doubles numbers; reports each batch's size and waits for a go before answering it; panics on 0.
    struct Doubler {
        started: mpsc::Sender<usize>,
        go: mpsc::Receiver<()>,
    }

    impl Serve for Doubler {
        type Call = u32;
        type Answer = u32;
        fn serve(&mut self, calls: Vec<u32>) -> Vec<u32> {
            self.started.send(calls.len()).unwrap();
            self.go.recv().unwrap();
            assert!(!calls.contains(&0), "zero");
            calls.iter().map(|c| 2 * c).collect()
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn calls_that_arrive_together_are_one_batch_and_a_panic_fails_only_its_own() {
        let (started, batches) = mpsc::channel();
        let (go, wait) = mpsc::channel();
        let model = Doubler { started, go: wait };
        let batching = Batching { max_batch: 8, wait: Duration::ZERO };
        let thread = ModelThread::start("test", Path::new("x/doubler.onnx"), model, batching).unwrap();
        let first = tokio::spawn({
            let t = thread.clone();
            async move { t.call(1).await }
        });
        assert_eq!(batches.recv().unwrap(), 1, "the first call runs alone, without waiting");
        let rest: Vec<_> = (2..5)
            .map(|k| {
                let t = thread.clone();
                tokio::spawn(async move { t.call(k).await })
            })
            .collect();
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        thread.tx.send((0, oneshot::channel().0)).unwrap();
        go.send(()).unwrap();
        assert_eq!(first.await.unwrap(), Ok(2));
        assert_eq!(batches.recv().unwrap(), 4, "the three calls and the zero queued meanwhile");
        go.send(()).unwrap();
        for t in rest {
            assert_eq!(t.await.unwrap(), Err(CallError::Panicked), "the zero's batch-mates fail with it");
        }
        let next = tokio::spawn({
            let t = thread.clone();
            async move { t.call(21).await }
        });
        assert_eq!(batches.recv().unwrap(), 1);
        go.send(()).unwrap();
        assert_eq!(next.await.unwrap(), Ok(42), "the model answers after a panic");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn while_calls_arrive_faster_than_one_per_wait_a_batch_waits_for_more() {
        let (started, batches) = mpsc::channel();
        let (go, wait) = mpsc::channel();
        let model = Doubler { started, go: wait };
        let batching = Batching { max_batch: 16, wait: Duration::from_millis(400) };
        let thread = ModelThread::start("test", Path::new("x/doubler.onnx"), model, batching).unwrap();
        let call = |k: u32| {
            let t = thread.clone();
            tokio::spawn(async move { t.call(k).await })
        };
        let first = call(1);
        assert_eq!(batches.recv().unwrap(), 1, "before any rate is known, a call runs at once");
        // Ten calls queue while the first runs; a window of the rate passes meanwhile.
        let queued: Vec<_> = (2..12).map(call).collect();
        tokio::time::sleep(RATE_WINDOW + Duration::from_millis(20)).await;
        go.send(()).unwrap();
        assert_eq!(first.await.unwrap(), Ok(2));
        // Calls now arrive faster than one per 400 ms: the next batch waits, and a call made
        // during the wait joins it.
        tokio::time::sleep(Duration::from_millis(50)).await;
        let late = call(12);
        assert_eq!(batches.recv().unwrap(), 11, "the ten queued calls and the one made meanwhile");
        go.send(()).unwrap();
        for (k, t) in (2..12).zip(queued) {
            assert_eq!(t.await.unwrap(), Ok(2 * k));
        }
        assert_eq!(late.await.unwrap(), Ok(24));
    }

    #[test]
    fn calls_are_busy_only_while_the_last_window_saw_more_than_one_per_wait() {
        let wait = Duration::from_millis(1);
        let t0 = Instant::now();
        let mut a = Arrivals { window_start: t0, in_window: 0, busy: false };
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        assert!(!a.count(1, at(0), wait), "no window has ended yet");
        assert!(!a.count(150, at(99), wait));
        // 151 calls in 100 ms: 1.5 per millisecond.
        assert!(a.count(1, at(100), wait));
        assert!(a.count(1, at(150), wait), "busy until the next window ends");
        // Two calls in the 900 ms since: idle again.
        assert!(!a.count(1, at(1000), wait));
    }

    #[test]
    fn the_wheel_scripts_ort_lib_installs_is_found_under_a_root() {
        let root = tempfile::tempdir().unwrap();
        assert_eq!(venv_library(root.path()), None);
        let capi = root.path().join("target/ort-venv/lib/python3.12/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&capi).unwrap();
        std::fs::write(capi.join("onnxruntime_pybind11_state.so"), "").unwrap();
        assert_eq!(venv_library(root.path()), None, "only libonnxruntime.so.* is the runtime");
        std::fs::write(capi.join("libonnxruntime.so.1.31.1"), "").unwrap();
        assert_eq!(venv_library(root.path()), Some(capi.join("libonnxruntime.so.1.31.1")));
    }

    #[test]
    fn a_relative_path_missing_here_is_found_in_the_first_root_that_holds_it() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        std::fs::create_dir_all(b.path().join("models")).unwrap();
        std::fs::write(b.path().join("models/x-only-in-b.onnx"), "").unwrap();
        let roots = [a.path().to_path_buf(), b.path().to_path_buf()];
        let rel = Path::new("models/x-only-in-b.onnx");
        assert_eq!(locate_in(rel, &roots), b.path().join(rel));
        let missing = Path::new("models/nowhere.onnx");
        assert_eq!(locate_in(missing, &roots), missing, "a path found nowhere stays as given");
        let absolute = a.path().join("models/x-only-in-b.onnx");
        assert_eq!(locate_in(&absolute, &roots), absolute, "an absolute path is never moved");
    }

    #[test]
    fn the_committed_models_are_found_from_the_checkout() {
        let found = locate(Path::new("models/rlnm.onnx"));
        assert!(found.is_file(), "{}", found.display());
    }
}
