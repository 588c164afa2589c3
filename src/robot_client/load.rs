//! The load tool behind `salm loadtest`: N simulated robots, each with its own episode and
//! WebSocket, each sending one observation per tick of its own clock (`hz`), measuring the time from
//! sending an observation to reading its command. The observations are real crowdsim scenes (a
//! robot walking through a circle-crossing crowd, moved by the commands it gets), so the server does
//! the work it does in service. When a robot's errand ends, the user gives it the next one by
//! `feedback` frame and a fresh scene begins.
//!
//! Bounded by construction: at most `MAX_SESSIONS` robots for at most `MAX_SECONDS`, and only
//! against a loopback address. A command that has not come by the next tick counts as unanswered
//! (the robot keeps its last velocity, as a real one would); one that comes later still is late.
//! With `flood`, heavy-frame flooders (`flood`) run on episodes of their own over the same window,
//! and their numbers are reported apart from the robots'. With `watchers`, every robot's episode
//! has that many viewers of its watch stream (`watch`) reading along, so that what they cost the
//! robots shows in the robots' latency.

use std::net::IpAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crowdsim::env::Env;
use crowdsim::scenario::Scenario;
use crowdsim::{Task, Vec2};
use futures_util::StreamExt;
use serde::Serialize;
use tokio::time::MissedTickBehavior;

use super::flood::{self, FloodReport};
use super::watch::{self, WatchReport};
use super::{Api, ClientError, Created, ERROR_SAMPLES, NewEpisode, ServerCounters, ServerFrame, Stream};

pub const MAX_SESSIONS: usize = 2000;
pub const MAX_SECONDS: f64 = 600.0;
pub const MAX_HZ: f64 = 50.0;
/// Episodes created and connected at once while setting up.
const SETUP_CONCURRENCY: usize = 16;

#[derive(Debug, Clone)]
pub struct LoadPlan {
    pub sessions: usize,
    pub hz: f64,
    pub seconds: f64,
    /// Method to ask for; `None` takes the server's default.
    pub method: Option<String>,
    pub task: Task,
    /// Robot `i` starts from scene `seed + i`; its next errands from `seed + i + k * sessions`.
    pub seed: u64,
    /// Flooders streaming heavy frames alongside the robots, each on its own episode (`flood`).
    pub flood: usize,
    /// Viewers of each robot's watch stream, reading along.
    pub watchers: usize,
}

/// Latency percentiles, microseconds (nearest rank).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Latency {
    pub samples: usize,
    pub p50_us: u64,
    pub p99_us: u64,
    pub max_us: u64,
}

impl Latency {
    pub fn of(mut samples: Vec<u64>) -> Latency {
        if samples.is_empty() {
            return Latency::default();
        }
        samples.sort_unstable();
        let rank = |q: f64| samples[((q * samples.len() as f64).ceil() as usize).clamp(1, samples.len()) - 1];
        Latency { samples: samples.len(), p50_us: rank(0.50), p99_us: rank(0.99), max_us: rank(1.0) }
    }
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct LoadReport {
    pub sessions: usize,
    /// Sessions that were created and connected.
    pub connected: usize,
    pub hz: f64,
    pub seconds: f64,
    pub observations_sent: u64,
    pub commands: u64,
    /// Observations whose command had not come by the next tick.
    pub unanswered: u64,
    /// Commands that came after their tick was over.
    pub late_commands: u64,
    /// Observations the server replaced by a newer one before deciding (its counters).
    pub server_dropped_observations: u64,
    /// Commands the server did not send because the client was not reading (its counters).
    pub server_dropped_commands: u64,
    /// Errands finished and begun again during the run.
    pub errands_completed: u64,
    pub errors: u64,
    pub error_samples: Vec<String>,
    /// Observation sent to command read, at the client.
    pub round_trip: Latency,
    /// Observation received to command ready, as the server reports it in each command.
    pub server: Latency,
    /// The flooders' own numbers, apart from the robots' above.
    pub flood: FloodReport,
    /// The watch-stream viewers' numbers.
    pub watch: WatchReport,
}

impl LoadReport {
    fn error(&mut self, e: impl std::fmt::Display) {
        self.errors += 1;
        if self.error_samples.len() < ERROR_SAMPLES {
            self.error_samples.push(e.to_string());
        }
    }

    fn merge(&mut self, s: SessionStats) {
        self.observations_sent += s.sent;
        self.commands += s.commands;
        self.unanswered += s.unanswered;
        self.late_commands += s.late;
        self.errands_completed += s.errands;
        for e in s.errors {
            self.error(e);
        }
    }
}

/// Refuses anything but a loopback server and a bounded plan.
pub fn check(api: &Api, plan: &LoadPlan) -> Result<(), ClientError> {
    let host = api.host().unwrap_or_default();
    let ip = host.trim_start_matches('[').trim_end_matches(']').parse::<IpAddr>().ok();
    if !(host == "localhost" || ip.is_some_and(|ip| ip.is_loopback())) {
        return Err(ClientError::Url {
            url: host,
            reason: "the load tool only sends traffic to a loopback address (127.0.0.1, ::1, localhost)"
                .into(),
        });
    }
    let bad = |reason: String| Err(ClientError::Url { url: "(plan)".into(), reason });
    if plan.sessions == 0 || plan.sessions > MAX_SESSIONS {
        return bad(format!("--sessions must be 1 to {MAX_SESSIONS}"));
    }
    if !(plan.hz > 0.0 && plan.hz <= MAX_HZ) {
        return bad(format!("--hz must be above 0 and at most {MAX_HZ}"));
    }
    if !(plan.seconds > 0.0 && plan.seconds <= MAX_SECONDS) {
        return bad(format!("--seconds must be above 0 and at most {MAX_SECONDS}"));
    }
    if plan.flood > flood::MAX_FLOOD {
        return bad(format!("--flood must be at most {}", flood::MAX_FLOOD));
    }
    if plan.watchers > watch::MAX_WATCHERS {
        return bad(format!("--watchers must be at most {}", watch::MAX_WATCHERS));
    }
    Ok(())
}

/// Runs `plan` against the server at `base_url` and reports what it measured. Failures of single
/// sessions are counted in the report; only a server that cannot be reached at all is an error.
pub async fn run(base_url: &str, scenario: &Scenario, plan: &LoadPlan) -> Result<LoadReport, ClientError> {
    let api = Api::new(base_url)?;
    check(&api, plan)?;
    api.healthz().await?;
    let scenario = Arc::new(scenario.clone());
    let mut report = LoadReport {
        sessions: plan.sessions,
        hz: plan.hz,
        seconds: plan.seconds,
        flood: FloodReport::new(plan.flood),
        watch: WatchReport { per_episode: plan.watchers, ..Default::default() },
        ..Default::default()
    };
    let clients = connect(&api, &scenario, plan, &mut report).await;
    // Robots are not synchronised: spread their ticks evenly over one period.
    let period = Duration::from_secs_f64(1.0 / plan.hz);
    let start = tokio::time::Instant::now() + Duration::from_millis(200);
    let deadline = start + Duration::from_secs_f64(plan.seconds);
    let running = launch(clients, &scenario, plan, Clock { start, period, deadline }, &mut report);
    let (finished, flooded) = collect(running, plan, &mut report).await;
    wind_down(&api, finished, flooded, &mut report).await;
    Ok(report)
}

/// Everything a run drives, connected before its clock starts.
struct Clients {
    sessions: Vec<Session>,
    flooders: Vec<Result<flood::Flooder, ClientError>>,
    viewers: Vec<Result<super::WsStream, ClientError>>,
}

/// The robots' episodes and sockets (a failure is counted and the robot left out), then the
/// flooders', then every robot's watch-stream viewers.
async fn connect(api: &Api, scenario: &Arc<Scenario>, plan: &LoadPlan, report: &mut LoadReport) -> Clients {
    let setups: Vec<_> = futures_util::stream::iter(0..plan.sessions)
        .map(|i| setup(api, scenario, plan, plan.seed + i as u64))
        .buffer_unordered(SETUP_CONCURRENCY)
        .collect()
        .await;
    let mut sessions = Vec::with_capacity(setups.len());
    for s in setups {
        match s {
            Ok(s) => sessions.push(s),
            Err(e) => report.error(explain_refusal(e)),
        }
    }
    report.connected = sessions.len();
    // Flooders take scenes after every robot's first one.
    let flood_seed = plan.seed + plan.sessions as u64;
    let flooders: Vec<_> = futures_util::stream::iter(0..plan.flood)
        .map(|i| flood::setup(api, scenario, plan.task, plan.method.clone(), flood_seed + i as u64))
        .buffer_unordered(SETUP_CONCURRENCY)
        .collect()
        .await;
    let viewers: Vec<_> = futures_util::stream::iter(
        sessions.iter().flat_map(|s| std::iter::repeat_n(&s.created, plan.watchers)),
    )
    .map(|c| watch::connect(&c.ws_url, &c.token, Duration::from_secs(30)))
    .buffer_unordered(SETUP_CONCURRENCY)
    .collect()
    .await;
    Clients { sessions, flooders, viewers }
}

/// A creation refused with `429` says which settings to raise: every session of a load test comes
/// from one address, which the server's per-client limits count together.
fn explain_refusal(e: ClientError) -> String {
    match &e {
        ClientError::Status { status: 429, .. } => format!(
            "{e} (every session comes from this one address, and the server limits what one client address \
             holds and creates: start it with `--max-episodes-per-client 0 --creations-per-minute-per-client 0`, \
             or values above --sessions, for a load test)"
        ),
        _ => e.to_string(),
    }
}

/// The tasks of a run in flight: the robots, the flooders and the viewers.
struct Running {
    robots: tokio::task::JoinSet<(Session, SessionStats)>,
    floods: tokio::task::JoinSet<(Created, flood::FlooderStats)>,
    watching: tokio::task::JoinSet<watch::ViewerStats>,
}

/// Starts every viewer, robot and flooder on `clock`, counting the viewers and flooders that
/// connected and the failures of those that did not.
fn launch(
    clients: Clients,
    scenario: &Arc<Scenario>,
    plan: &LoadPlan,
    clock: Clock,
    report: &mut LoadReport,
) -> Running {
    let mut watching = tokio::task::JoinSet::new();
    for v in clients.viewers {
        match v {
            Ok(ws) => {
                report.watch.connected += 1;
                // A second past the robots' end, for the last steps to come through.
                watching.spawn(watch::read_until(ws, clock.deadline + Duration::from_secs(1)));
            }
            Err(e) => report.watch.error(e),
        }
    }
    let n = clients.sessions.len().max(1) as u32;
    let mut robots = tokio::task::JoinSet::new();
    for (i, session) in clients.sessions.into_iter().enumerate() {
        let clock = Clock { start: clock.start + clock.period * i as u32 / n, ..clock };
        let scenario = scenario.clone();
        let next_seed_step = plan.sessions as u64;
        robots.spawn(stream(session, scenario, clock, next_seed_step));
    }
    let mut floods = tokio::task::JoinSet::new();
    for f in clients.flooders {
        match f {
            Ok(f) => {
                report.flood.connected += 1;
                let time_step = scenario.time_step;
                let (start, deadline) = (clock.start, clock.deadline);
                floods.spawn(async move {
                    tokio::time::sleep_until(start).await;
                    flood::run(f, time_step, deadline).await
                });
            }
            Err(e) => report.flood.error(e),
        }
    }
    Running { robots, floods, watching }
}

/// Waits for the robots, then the flooders, then the viewers, merging what each measured; returns
/// the robots' sessions and the flooders' episodes, still open.
async fn collect(
    mut running: Running,
    plan: &LoadPlan,
    report: &mut LoadReport,
) -> (Vec<Session>, Vec<Created>) {
    let mut finished = Vec::new();
    let mut rtt = Vec::new();
    let mut server = Vec::new();
    while let Some(done) = running.robots.join_next().await {
        match done {
            Ok((session, mut stats)) => {
                rtt.append(&mut stats.rtt_us);
                server.append(&mut stats.server_us);
                report.merge(stats);
                finished.push(session);
            }
            Err(e) => report.error(format!("a session task failed: {e}")),
        }
    }
    report.round_trip = Latency::of(rtt);
    report.server = Latency::of(server);
    let mut flooded = Vec::new();
    while let Some(done) = running.floods.join_next().await {
        match done {
            Ok((created, stats)) => {
                report.flood.merge(stats);
                flooded.push(created);
            }
            Err(e) => report.flood.error(format!("a flooder task failed: {e}")),
        }
    }
    report.flood.frames_per_s = report.flood.frames_sent as f64 / plan.seconds;
    while let Some(done) = running.watching.join_next().await {
        match done {
            Ok(stats) => report.watch.merge(stats),
            Err(e) => report.watch.error(format!("a viewer task failed: {e}")),
        }
    }
    (finished, flooded)
}

/// Ends the flooders' episodes and then the robots', adding the server's counters of each.
async fn wind_down(api: &Api, finished: Vec<Session>, flooded: Vec<Created>, report: &mut LoadReport) {
    let ended: Vec<_> = futures_util::stream::iter(flooded)
        .map(|c| async move { end_episode(api, &c).await })
        .buffer_unordered(SETUP_CONCURRENCY)
        .collect()
        .await;
    for c in ended {
        match c {
            Ok(c) => report.flood.add_counters(&c),
            Err(e) => report.flood.error(e),
        }
    }
    let teardowns: Vec<_> = futures_util::stream::iter(finished)
        .map(|s| teardown(api, s))
        .buffer_unordered(SETUP_CONCURRENCY)
        .collect()
        .await;
    for t in teardowns {
        match t {
            Ok(c) => {
                report.server_dropped_observations += c.dropped_observations;
                report.server_dropped_commands += c.dropped_commands;
            }
            Err(e) => report.error(e),
        }
    }
}

struct Session {
    created: Created,
    stream: Stream,
    env: Env,
    /// Added to every scene's clock, so that the episode's time keeps going forward across errands.
    t_offset: f64,
}

#[derive(Clone, Copy)]
struct Clock {
    start: tokio::time::Instant,
    period: Duration,
    deadline: tokio::time::Instant,
}

#[derive(Default)]
struct SessionStats {
    sent: u64,
    commands: u64,
    unanswered: u64,
    late: u64,
    errands: u64,
    errors: Vec<String>,
    rtt_us: Vec<u64>,
    server_us: Vec<u64>,
}

async fn setup(api: &Api, scenario: &Scenario, plan: &LoadPlan, seed: u64) -> Result<Session, ClientError> {
    let mut env = Env::new(scenario, plan.task, seed)?;
    // Sentences beyond the opening request come later, mid-errand; the load tool does not say them.
    let (body, _) = NewEpisode::for_env(&mut env, plan.method.clone());
    let created = api.create(&body).await?;
    // Generous: 200 connections at once on a small machine take a while to be accepted.
    let (stream, _) = Stream::connect(&created.ws_url, &created.token, Duration::from_secs(30)).await?;
    Ok(Session { created, stream, env, t_offset: 0.0 })
}

/// One robot's stream until the deadline: an observation per tick, its command applied on arrival.
async fn stream(
    mut s: Session,
    scenario: Arc<Scenario>,
    clock: Clock,
    next_seed_step: u64,
) -> (Session, SessionStats) {
    let mut stats = SessionStats::default();
    let mut tick = tokio::time::interval_at(clock.start, clock.period);
    tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut awaiting: Option<(f64, Instant)> = None;
    let mut last_v = Vec2::zeros();
    let end = tokio::time::sleep_until(clock.deadline);
    tokio::pin!(end);
    loop {
        tokio::select! {
            _ = &mut end => break,
            _ = tick.tick() => {
                if awaiting.take().is_some() {
                    stats.unanswered += 1;
                    if let Err(e) = advance(&mut s, &scenario, last_v, next_seed_step, &mut stats).await {
                        stats.errors.push(e.to_string());
                        break;
                    }
                }
                let mut obs = s.env.observation();
                obs.t += s.t_offset;
                // The clock starts before the frame is encoded: encoding is part of what a robot waits.
                let sent = Instant::now();
                if let Err(e) = s.stream.send_observation(&obs).await {
                    stats.errors.push(e.to_string());
                    break;
                }
                stats.sent += 1;
                awaiting = Some((obs.t, sent));
            }
            frame = s.stream.next_untimed("reading frames") => match frame {
                Ok(ServerFrame::Command(c)) => {
                    stats.commands += 1;
                    stats.server_us.push(c.latency_us);
                    match awaiting {
                        Some((t, sent)) if t == c.t => {
                            stats.rtt_us.push(sent.elapsed().as_micros() as u64);
                            awaiting = None;
                            last_v = Vec2::new(c.vx, c.vy);
                            if !last_v.iter().all(|v| v.is_finite()) {
                                stats.errors.push(format!("command {} has a non-finite velocity", c.seq));
                                last_v = Vec2::zeros();
                            }
                            if let Err(e) = advance(&mut s, &scenario, last_v, next_seed_step, &mut stats).await {
                                stats.errors.push(e.to_string());
                                break;
                            }
                        }
                        _ => stats.late += 1,
                    }
                }
                Ok(ServerFrame::Guidance(_)) => {}
                Ok(ServerFrame::Error(e)) => stats.errors.push(format!("error frame `{}`: {}", e.code, e.message)),
                Err(e) => {
                    stats.errors.push(e.to_string());
                    break;
                }
            },
        }
    }
    // The last observation gets up to a second to be answered before it counts as unanswered.
    if let Some((t, sent)) = awaiting {
        let last = tokio::time::timeout(Duration::from_secs(1), async {
            loop {
                match s.stream.next_untimed("reading the last command").await {
                    Ok(ServerFrame::Command(c)) if c.t == t => return Some(c),
                    Ok(_) => continue,
                    Err(_) => return None,
                }
            }
        })
        .await;
        match last {
            Ok(Some(c)) => {
                stats.commands += 1;
                stats.server_us.push(c.latency_us);
                stats.rtt_us.push(sent.elapsed().as_micros() as u64);
            }
            _ => stats.unanswered += 1,
        }
    }
    (s, stats)
}

/// Moves the simulated robot one step; when its errand is over, a new scene begins and the user
/// says the new request over the WebSocket.
async fn advance(
    s: &mut Session,
    scenario: &Scenario,
    v: Vec2,
    next_seed_step: u64,
    stats: &mut SessionStats,
) -> Result<(), ClientError> {
    if s.env.step(v).done.is_none() {
        return Ok(());
    }
    stats.errands += 1;
    // The next scene starts one step after this one ended, on the same clock.
    s.t_offset += s.env.observation().t + scenario.time_step;
    let seed = s.env.seed() + next_seed_step;
    s.env = Env::new(scenario, s.env.task(), seed)?;
    if let (NewEpisode { request: Some(text), .. }, _) = NewEpisode::for_env(&mut s.env, None) {
        s.stream.send_feedback(&text).await?;
    }
    Ok(())
}

async fn teardown(api: &Api, s: Session) -> Result<ServerCounters, ClientError> {
    let ended = end_episode(api, &s.created).await;
    s.stream.close().await;
    ended
}

/// Reads an episode's counters, then deletes it.
async fn end_episode(api: &Api, created: &Created) -> Result<ServerCounters, ClientError> {
    let counters = api.counters(&created.id, &created.token).await;
    let deleted = api.delete(&created.id, &created.token).await;
    let counters = counters?;
    deleted?;
    Ok(counters)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_creation_refused_by_the_per_client_limits_names_the_settings_to_raise() {
        let refused = ClientError::Status {
            what: "POST /v1/episodes".into(),
            status: 429,
            code: "rate_limited".into(),
            message: "127.0.0.1 holds 1000 active episodes".into(),
        };
        let text = explain_refusal(refused);
        assert!(text.contains("--max-episodes-per-client 0 --creations-per-minute-per-client 0"), "{text}");
        let other =
            ClientError::Status { what: "x".into(), status: 503, code: "busy".into(), message: "m".into() };
        assert!(!explain_refusal(other).contains("--max-episodes-per-client"));
    }
}
