//! One SALM decision, the default pipeline's control tick, on the server's CPU: the default circle
//! crossing (10 pedestrians and the user, ORCA crowd), P2P, seed 0, its ground-truth guidance, the
//! committed models/rlnm.onnx and the offline blocks. The episode is driven once in lockstep to record
//! every tick's inputs; each figure then replays those ticks in order.
//!
//! * `salm_tick/lockstep` and `salm_tick/realtime`: `LanguageNavigator::decide`, the whole tick (in
//!   realtime the language cycle runs as a task on the same single-threaded runtime, driven while the
//!   tick waits for the inference thread or by a later tick's, so its cost is in the figure too, as
//!   it is on the server's cores);
//! * the blocks of a tick: `features_rlnm` (the feature history and encoding, one batch-1 run on the
//!   inference thread, the decoding), `offline_lnm` (the planner's `act`), `lfm` (T_HRI rendered for
//!   the LFM, then the graph of thoughts with its evidence), `decoder_safety` (ageing, fusion, the
//!   acceleration limit and `safety::filter`), `memory_write` (the step record with its observation
//!   JSON, submitted to the batching writer and committed to SQLite; 64 steps a transaction, figure
//!   per step);
//! * `frame_decode`: a tick's observation as its WebSocket frame (`robot_client::observation_frame`),
//!   decoded and checked (`api::ws::decode`), as the server does before the episode sees it.
//!
//! Run: `ORT_DYLIB_PATH=$(scripts/ort-lib) cargo bench --bench salm_tick`
//!
//! `SALM_TICK_TRACE=<file>` writes instead the commands of the bench scene's episodes (P2P and HF,
//! seeds 0..19, lockstep, to the end) as exact f64 bits, one line a tick, and exits: the same file
//! before and after a change to the pipeline shows that no command changed. `SALM_TICK_PROFILE=<n>`
//! runs `n` lockstep ticks of the recorded episode and exits, for a profiler (`valgrind
//! --tool=callgrind`; the difference between two counts of ticks is the ticks' own cost).

use std::fmt::Write as _;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use crowdsim::env::Env;
use crowdsim::scenario::Scenario;
use crowdsim::{Guidance, Observation, Task, Vec2};
use salm::control::{Decision, Method, Mode, Navigator};
use salm::fusion::{decoder, safety};
use salm::lfm::{Lfm, LfmError, LfmInput, LfmOutput};
use salm::lnm::{Lnm, LnmError, LnmInput, LnmOutput};
use salm::memory::{NewEpisode, StepRecord, StepWriter, Store, WriterSettings};
use salm::navigator::{self, LanguageBlocks, NavigatorConfig};
use salm::rlnm::{RlnmConfig, RlnmEngine, RlnmPolicy};

/// Ticks recorded from the bench episode (it ends sooner if the robot arrives).
const TICKS: usize = 120;
/// Steps per memory-write iteration: one writer transaction.
const WRITE_BATCH: usize = 64;

/// The blocks' inputs as the navigator built them, seen through `Tap`.
#[derive(Default)]
struct Seen {
    lnm: Vec<LnmInput>,
    lfm: Vec<LfmInput>,
}

/// Passes every call to the offline block and keeps its input.
struct Tap<B: ?Sized> {
    inner: Arc<B>,
    seen: Arc<Mutex<Seen>>,
}

#[async_trait::async_trait]
impl Lnm for Tap<dyn Lnm> {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn reads_prompt(&self) -> bool {
        self.inner.reads_prompt()
    }
    async fn act(&self, input: &LnmInput) -> Result<LnmOutput, LnmError> {
        self.seen.lock().expect("tap").lnm.push(input.clone());
        self.inner.act(input).await
    }
}

#[async_trait::async_trait]
impl Lfm for Tap<dyn Lfm> {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn reads_lnm_prompt(&self) -> bool {
        self.inner.reads_lnm_prompt()
    }
    async fn weigh(&self, input: &LfmInput) -> Result<LfmOutput, LfmError> {
        self.seen.lock().expect("tap").lfm.push(input.clone());
        self.inner.weigh(input).await
    }
}

fn engine() -> RlnmEngine {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut cfg = RlnmConfig::new(root.join("models/rlnm.onnx"));
    cfg.library = Some(
        salm::onnx::library_path(None)
            .expect("set ORT_DYLIB_PATH to libonnxruntime.so (pip onnxruntime==1.31.1, scripts/ort-lib)"),
    );
    salm::rlnm::load(&cfg).expect("the RLNM loads")
}

fn config(engine: &RlnmEngine, mode: Mode, blocks: LanguageBlocks) -> NavigatorConfig {
    NavigatorConfig { mode, rlnm: Some(engine.clone()), language: Some(blocks), ..NavigatorConfig::default() }
}

/// The bench episode's ticks: observation, guidance, decision.
struct Tick {
    obs: Observation,
    guidance: Guidance,
    decision: Decision,
}

struct Recording {
    ticks: Vec<Tick>,
    seen: Seen,
}

/// Drives `env` to its end (or `max` ticks) with `navigator`, under the env's ground truth.
async fn drive(env: &mut Env, navigator: &mut dyn Navigator, max: usize) -> Vec<Tick> {
    navigator.reset();
    let mut ticks = Vec::new();
    while !env.is_done() && ticks.len() < max {
        let obs = env.observation();
        let guidance = env.truth().clone();
        let decision = navigator.decide(&obs, &guidance).await;
        env.step(decision.velocity);
        ticks.push(Tick { obs, guidance, decision });
    }
    ticks
}

fn record(rt: &tokio::runtime::Runtime, engine: &RlnmEngine) -> Recording {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let mut blocks = LanguageBlocks::offline(crowdsim::CONTROL_TICK_S);
    blocks.lnm = Arc::new(Tap { inner: blocks.lnm.clone(), seen: seen.clone() });
    blocks.lfm = Arc::new(Tap { inner: blocks.lfm.clone(), seen: seen.clone() });
    let mut navigator =
        navigator::build(Method::Salm, &config(engine, Mode::Lockstep, blocks)).expect("salm builds");
    let scenario = Scenario::default_circle();
    let mut env = Env::new(&scenario, Task::P2p, 0).expect("the scene");
    env.set_recording(false);
    let ticks = rt.block_on(drive(&mut env, navigator.as_mut(), TICKS));
    drop(navigator);
    let seen = std::mem::take(&mut *seen.lock().expect("tap"));
    assert_eq!(seen.lnm.len(), ticks.len(), "a lockstep cycle every tick");
    Recording { ticks, seen }
}

fn bits(v: f64) -> String {
    format!("{:016x}", v.to_bits())
}

fn pair(p: Option<[f64; 2]>) -> String {
    p.map_or("-".into(), |[a, b]| format!("{},{}", bits(a), bits(b)))
}

/// `SALM_TICK_TRACE`: every command of the scene's episodes, exact.
fn write_trace(rt: &tokio::runtime::Runtime, engine: &RlnmEngine, path: &str) {
    let blocks = LanguageBlocks::offline(crowdsim::CONTROL_TICK_S);
    let mut navigator =
        navigator::build(Method::Salm, &config(engine, Mode::Lockstep, blocks)).expect("salm builds");
    let scenario = Scenario::default_circle();
    let mut out = String::new();
    for task in [Task::P2p, Task::Hf] {
        for seed in 0..20 {
            let mut env = Env::new(&scenario, task, seed).expect("the scene");
            env.set_recording(false);
            for (k, t) in rt.block_on(drive(&mut env, navigator.as_mut(), usize::MAX)).iter().enumerate() {
                let d = &t.decision;
                let _ = writeln!(
                    out,
                    "{task} {seed} {k} v={},{} rl={} lm={} w={} age={} {}",
                    bits(d.velocity.x),
                    bits(d.velocity.y),
                    pair(d.sources.rl),
                    pair(d.sources.lm),
                    pair(d.sources.weights),
                    d.sources.lm_age_s.map_or("-".into(), bits),
                    d.safety
                );
            }
        }
    }
    std::fs::write(path, out).expect("write the trace");
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime")
}

fn salm_tick(c: &mut Criterion) {
    let rt = runtime();
    let engine = engine();
    if let Ok(path) = std::env::var("SALM_TICK_TRACE") {
        write_trace(&rt, &engine, &path);
        eprintln!("salm_tick: commands written to {path}");
        std::process::exit(0);
    }
    let rec = record(&rt, &engine);
    let n = rec.ticks.len();
    if let Some(ticks) = std::env::var("SALM_TICK_PROFILE").ok().and_then(|v| v.parse::<usize>().ok()) {
        let blocks = LanguageBlocks::offline(crowdsim::CONTROL_TICK_S);
        let mut nav =
            navigator::build(Method::Salm, &config(&engine, Mode::Lockstep, blocks)).expect("salm builds");
        for k in 0..ticks {
            if k % n == 0 {
                nav.reset();
            }
            let t = &rec.ticks[k % n];
            rt.block_on(nav.decide(&t.obs, &t.guidance));
        }
        std::process::exit(0);
    }
    let mut group = c.benchmark_group("salm_tick");
    group.throughput(Throughput::Elements(1));

    for (name, mode) in [("lockstep", Mode::Lockstep), ("realtime", Mode::Realtime)] {
        let blocks = LanguageBlocks::offline(crowdsim::CONTROL_TICK_S);
        let mut nav = navigator::build(Method::Salm, &config(&engine, mode, blocks)).expect("salm builds");
        let mut k = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                if k % n == 0 {
                    nav.reset();
                }
                let t = &rec.ticks[k % n];
                k += 1;
                rt.block_on(nav.decide(&t.obs, &t.guidance))
            })
        });
    }

    // The WebSocket frame of each recorded observation, as the robot client writes it, decoded and
    // checked as the server does before the observation reaches its episode.
    let frames: Vec<String> =
        rec.ticks.iter().map(|t| salm::robot_client::observation_frame(&t.obs)).collect();
    let limits = salm::api::ws::FrameLimits {
        max_bytes: 1 << 20,
        max_humans: 256,
        max_text_chars: 2000,
        frames_per_s: 100,
        watch_send_timeout: std::time::Duration::from_secs(5),
    };
    let mut k = 0;
    group.bench_function("frame_decode", |b| {
        b.iter(|| {
            let text = &frames[k % n];
            k += 1;
            salm::api::ws::decode(text, &limits).expect("a recorded frame decodes")
        })
    });

    let mut policy =
        RlnmPolicy::new(Method::Salm.name(), engine.clone(), NavigatorConfig::default().robot_v_pref);
    let mut k = 0;
    group.bench_function("features_rlnm", |b| {
        b.iter(|| {
            if k % n == 0 {
                policy.reset();
            }
            let t = &rec.ticks[k % n];
            k += 1;
            rt.block_on(policy.propose(&t.obs, &t.guidance)).expect("a_RL")
        })
    });

    let blocks = LanguageBlocks::offline(crowdsim::CONTROL_TICK_S);
    let mut k = 0;
    group.bench_function("offline_lnm", |b| {
        b.iter(|| {
            let input = &rec.seen.lnm[k % n];
            k += 1;
            rt.block_on(blocks.lnm.act(input)).expect("a_LM")
        })
    });

    let mut k = 0;
    group.bench_function("lfm", |b| {
        b.iter(|| {
            let lnm_input = &rec.seen.lnm[k % rec.seen.lnm.len()];
            let input = &rec.seen.lfm[k % rec.seen.lfm.len()];
            k += 1;
            let (lfm, prompts, s2t) = (&blocks.lfm, &blocks.prompts, &blocks.s2t);
            let prompt = salm::lnm::hri_prompt(prompts, lnm_input, s2t).expect("T_HRI");
            let input = LfmInput { lnm_prompt: prompt, ..input.clone() };
            rt.block_on(lfm.weigh(&input)).expect("weights")
        })
    });

    let cfg = NavigatorConfig::default();
    let mut k = 0;
    group.bench_function("decoder_safety", |b| {
        b.iter(|| {
            let t = &rec.ticks[k % n];
            k += 1;
            let s = &t.decision.sources;
            let (rl, lm) = (s.rl.map(|[x, y]| Vec2::new(x, y)), s.lm.map(|[x, y]| Vec2::new(x, y)));
            let (a_rl, a_lm) = (rl.unwrap_or_else(Vec2::zeros), lm.unwrap_or_else(Vec2::zeros));
            let w =
                decoder::aged(s.weights.unwrap_or([1.0, 0.0]), s.lm_age_s.unwrap_or(0.0), cfg.lm_half_life_s);
            let proposal = decoder::fuse(a_rl, a_lm, w);
            let current = Vec2::new(t.obs.robot.vx, t.obs.robot.vy);
            let proposal = decoder::limit_acceleration(proposal, current, cfg.max_accel, cfg.time_step);
            let alternatives: Vec<Vec2> = rl.into_iter().chain(lm).collect();
            safety::filter(proposal, &alternatives, &t.obs, &t.guidance, cfg.time_step)
        })
    });

    let dir = tempfile::tempdir().expect("temporary directory");
    let (writer, store) = rt.block_on(async {
        let store = Store::open(&dir.path().join("salm.db")).await.expect("SQLite");
        let landmarks = Default::default();
        let episode = NewEpisode {
            id: "bench",
            token_sha256: "00",
            task: Task::P2p,
            method: Method::Salm,
            mode: Mode::Realtime,
            llm: "offline",
            landmarks: &landmarks,
            kinematics: Default::default(),
            created_at_ms: salm::memory::now_ms(),
            lease_owner: "bench",
            client_addr: None,
            watch_token_sha256: "00",
        };
        store.create_episode(&episode, &rec.ticks[0].guidance).await.expect("episode row");
        let settings = salm::config::Settings::default();
        let (writer, _task) = StepWriter::spawn(
            store.clone(),
            WriterSettings {
                queue: settings.step_queue,
                batch: settings.step_batch,
                commit_interval: Duration::ZERO,
                flush_bound: None,
            },
        );
        (writer, store)
    });
    let episode_id: Arc<str> = "bench".into();
    let mut seq = 0u64;
    group.throughput(Throughput::Elements(WRITE_BATCH as u64));
    group.bench_function("memory_write", |b| {
        b.iter(|| {
            for _ in 0..WRITE_BATCH {
                let t = &rec.ticks[seq as usize % n];
                let d = &t.decision;
                writer.submit(StepRecord {
                    episode_id: episode_id.clone(),
                    seq,
                    t: t.obs.t,
                    observation_json: serde_json::to_string(&t.obs).unwrap_or_default(),
                    guidance_version: t.guidance.version,
                    sources: d.sources.clone(),
                    vx: d.velocity.x,
                    vy: d.velocity.y,
                    twist: d.twist(t.obs.robot.theta),
                    safety: d.safety,
                    latency_us: 0,
                    created_at_ms: salm::memory::now_ms(),
                });
                seq += 1;
            }
            rt.block_on(writer.flush()).expect("flushed")
        })
    });
    group.finish();
    rt.block_on(async {
        let _ = writer.close().await;
        store.close().await;
    });
}

criterion_group!(benches, salm_tick);
criterion_main!(benches);
