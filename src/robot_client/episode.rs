//! One simulated robot through one crowdsim episode over the service, as `salm robot` runs it: the
//! env's opening request creates the episode, every observation goes over the WebSocket and waits
//! for its command, the command moves the simulated robot, the env's feedback sentences go as
//! `feedback` frames and scripted ones (`--feedback-at`) by REST, and the episode is deleted at the
//! end. Simulated time waits for the server, so a run is reproducible from its seed.
//!
//! A dropped socket does not end the run: the robot reconnects with backoff (`RobotPlan::reconnect`)
//! and resumes the same episode, wherever the server (or a restarted one on the same database)
//! holds it. The guidance the server states on the new connection is the one in force; the
//! observation whose command was lost is sent again, and a feedback frame whose answer was lost is
//! said again unless the stated guidance shows it took effect.
//!
//! A command has a lifetime (`valid_for_s`). With `RobotPlan::stop_when_stale`, as `salm robot`
//! runs by default, the robot's base stops when no fresh command has arrived within the lifetime
//! of the last one (wall clock): the simulated robot stands still for a step while the crowd moves
//! on, the next observation goes out, and a command that arrives for an observation already left
//! behind is dropped, counted. Without it, simulated time waits for the server.
//!
//! A unicycle robot (the scenario's `[robot] kinematics`) sends its heading and drives each
//! command's twist; a holonomic one moves at its world-frame velocity.
//!
//! The server only ever sees what a real robot would send; the env judges the run against its own
//! ground truth (`crowdsim::metrics`), exactly as `salm eval` does in process.

use std::time::{Duration, Instant};

use crowdsim::env::Env;
use crowdsim::metrics::{EpisodeMetrics, Outcome};
use crowdsim::scenario::Scenario;
use crowdsim::{Guidance, Observation, Task, Twist, Vec2};
use serde::Serialize;

use super::{
    Api, Backoff, ClientError, CommandFrame, GuidanceFrame, NewEpisode, ServerFrame, Stream, check_command,
    check_drivable,
};

/// What to run.
#[derive(Debug, Clone)]
pub struct RobotPlan {
    pub task: Task,
    pub seed: u64,
    /// Method to ask for; `None` takes the server's default.
    pub method: Option<String>,
    /// `(step, text)`: say `text` by REST just before observation `step` is sent.
    pub feedback_at: Vec<(usize, String)>,
    /// Longest wait for any one answer from the server.
    pub frame_timeout: Duration,
    /// How to reconnect when the WebSocket drops.
    pub reconnect: Backoff,
    /// Stop the base when no fresh command arrived within the last one's `valid_for_s`, as a real
    /// base does; `false`: simulated time waits for every command (reproducible runs).
    pub stop_when_stale: bool,
}

impl RobotPlan {
    pub fn new(task: Task, seed: u64) -> RobotPlan {
        RobotPlan {
            task,
            seed,
            method: None,
            feedback_at: Vec::new(),
            frame_timeout: Duration::from_secs(10),
            reconnect: Backoff::default(),
            stop_when_stale: false,
        }
    }
}

/// How a sentence reached the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Channel {
    /// A `feedback` frame on the WebSocket (the env's own mid-task feedback).
    Ws,
    /// `POST /v1/episodes/{id}/feedback` (`--feedback-at`).
    Rest,
}

/// One sentence said during the run and what the server made of it.
#[derive(Debug, Clone, Serialize)]
pub struct FeedbackLog {
    pub step: usize,
    pub channel: Channel,
    pub text: String,
    pub understood: String,
    pub changed: Vec<String>,
    /// Guidance version in force afterwards.
    pub version: u32,
}

/// One control tick as the robot saw it.
#[derive(Debug, Clone, Serialize)]
pub struct StepLog {
    pub step: usize,
    pub t: f64,
    pub vx: f64,
    pub vy: f64,
    pub guidance_version: u32,
    /// The active limits when the command was made.
    pub max_speed: f64,
    pub social_distance_m: f64,
    /// Surface gap from the robot to the closest pedestrian (the user excluded), metres.
    pub min_pedestrian_gap_m: f64,
    pub safety: String,
    /// The robot's heading when it sent the observation (a unicycle's), radians.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta: Option<f64>,
    /// The twist the base drove (REP-103 body frame).
    pub linear_x: f64,
    pub linear_y: f64,
    pub angular_z: f64,
    /// No fresh command came within the last one's lifetime: the base stopped for this step.
    pub stale: bool,
    /// Server-side latency the command reports.
    pub latency_us: u64,
    /// Observation sent to command received (or to the stop), at the robot.
    pub round_trip_us: u64,
}

/// A WebSocket that dropped during the run and the connection that replaced it.
#[derive(Debug, Clone, Serialize)]
pub struct ReconnectLog {
    /// The step in progress when the connection was lost.
    pub step: usize,
    /// What failed.
    pub cause: String,
    /// Connection attempts it took (1: the first one succeeded).
    pub attempts: u32,
    /// The guidance version the server stated on the new connection.
    pub guidance_version: u32,
}

/// A finished run.
#[derive(Debug, Clone, Serialize)]
pub struct RobotRun {
    pub episode_id: String,
    pub method: String,
    pub task: Task,
    pub seed: u64,
    pub outcome: Outcome,
    pub observations: usize,
    pub commands: usize,
    /// Steps the base stood still because the command in force had expired.
    pub stale_stops: usize,
    /// Commands that arrived for an observation the robot had already moved past, dropped.
    pub late_commands: usize,
    pub guidance: Guidance,
    pub feedback: Vec<FeedbackLog>,
    pub reconnects: Vec<ReconnectLog>,
    pub metrics: EpisodeMetrics,
    pub steps: Vec<StepLog>,
}

impl RobotRun {
    /// Share of steps from `from_step` on with a pedestrian closer than `distance_m` (surface gap).
    pub fn share_closer_than(&self, distance_m: f64, from_step: usize) -> f64 {
        let after: Vec<_> = self.steps.iter().filter(|s| s.step >= from_step).collect();
        if after.is_empty() {
            return 0.0;
        }
        after.iter().filter(|s| s.min_pedestrian_gap_m < distance_m).count() as f64 / after.len() as f64
    }
}

/// Runs one episode of `plan` in `scenario` against the server at `base_url`. The episode is
/// deleted at the end, also when the run fails part way.
pub async fn run(base_url: &str, scenario: &Scenario, plan: &RobotPlan) -> Result<RobotRun, ClientError> {
    let api = Api::new(base_url)?;
    let mut env = Env::new(scenario, plan.task, plan.seed)?;
    let (body, said) = NewEpisode::for_env(&mut env, plan.method.clone());
    let created = api.create(&body).await?;
    let driven = drive(&api, &created, &mut env, said, plan).await;
    let deleted = api.delete(&created.id, &created.token).await;
    let run = driven?;
    deleted?;
    Ok(run)
}

async fn drive(
    api: &Api,
    created: &super::Created,
    env: &mut Env,
    mut said: Vec<String>,
    plan: &RobotPlan,
) -> Result<RobotRun, ClientError> {
    let (stream, hello) = Stream::connect(&created.ws_url, &created.token, plan.frame_timeout).await?;
    if hello.guidance != created.guidance {
        return Err(ClientError::BadAnswer {
            what: "the guidance stated on connect".into(),
            reason: format!(
                "{:?} differs from the one create returned, {:?}",
                hello.guidance, created.guidance
            ),
        });
    }
    let mut link = Link { stream, created, plan, reconnects: Vec::new(), late_commands: 0 };
    let mut guidance = hello.guidance;
    let mut feedback = Vec::new();
    let mut steps = Vec::new();
    // When the command in force expires (`stop_when_stale` only), and the lifetime commands have.
    let mut expires: Option<Instant> = None;
    let mut lifetime = Duration::ZERO;
    let mut stale_stops = 0;
    for step in 0.. {
        let obs = env.observation();
        for text in said.drain(..) {
            let log = link.say_over_ws(&mut guidance, step, text).await?;
            feedback.push(log);
        }
        for (_, text) in plan.feedback_at.iter().filter(|(s, _)| *s == step) {
            let log = link.say_over_rest(api, &mut guidance, step, text).await?;
            feedback.push(log);
        }
        let sent = Instant::now();
        let answer = link.exchange(&mut guidance, step, &obs, expires).await?;
        let round_trip_us = sent.elapsed().as_micros() as u64;
        let gap = min_pedestrian_gap(&obs);
        let result = match answer {
            Answer::Command(cmd) => {
                check_command(&cmd, &guidance)?;
                check_drivable(&cmd, env.kinematics())?;
                lifetime = Duration::from_secs_f64(cmd.valid_for_s);
                expires = plan.stop_when_stale.then(|| Instant::now() + lifetime);
                steps.push(StepLog::of(step, &obs, &cmd, &guidance, gap, round_trip_us));
                let twist =
                    Twist { linear_x: cmd.linear_x, linear_y: cmd.linear_y, angular_z: cmd.angular_z };
                if env.kinematics().is_unicycle() {
                    env.drive(twist)
                } else {
                    env.step(Vec2::new(cmd.vx, cmd.vy))
                }
            }
            Answer::Expired => {
                // The base stops and stays stopped for another lifetime unless a command comes.
                stale_stops += 1;
                expires = Some(Instant::now() + lifetime);
                steps.push(StepLog::stale(step, &obs, &guidance, gap, round_trip_us));
                if env.kinematics().is_unicycle() { env.drive(Twist::STOP) } else { env.step(Vec2::zeros()) }
            }
        };
        said.extend(env.take_utterances().into_iter().map(|u| u.text));
        if result.done.is_some() {
            break;
        }
    }
    link.stream.close().await;
    let metrics = env.metrics();
    Ok(RobotRun {
        episode_id: created.id.clone(),
        method: created.method.clone(),
        task: env.task(),
        seed: env.seed(),
        outcome: metrics.outcome.clone(),
        observations: steps.len(),
        commands: steps.len() - stale_stops,
        stale_stops,
        late_commands: link.late_commands,
        guidance,
        feedback,
        reconnects: link.reconnects,
        metrics,
        steps,
    })
}

impl StepLog {
    fn of(
        step: usize,
        obs: &Observation,
        cmd: &CommandFrame,
        g: &Guidance,
        gap: f64,
        round_trip_us: u64,
    ) -> Self {
        StepLog {
            step,
            t: obs.t,
            vx: cmd.vx,
            vy: cmd.vy,
            guidance_version: cmd.guidance_version,
            max_speed: g.max_speed,
            social_distance_m: g.social_distance_m,
            min_pedestrian_gap_m: gap,
            safety: cmd.safety.clone(),
            theta: obs.robot.theta,
            linear_x: cmd.linear_x,
            linear_y: cmd.linear_y,
            angular_z: cmd.angular_z,
            stale: false,
            latency_us: cmd.latency_us,
            round_trip_us,
        }
    }

    /// A step the base stood still for, its command expired.
    fn stale(step: usize, obs: &Observation, g: &Guidance, gap: f64, round_trip_us: u64) -> Self {
        StepLog {
            step,
            t: obs.t,
            vx: 0.0,
            vy: 0.0,
            guidance_version: g.version,
            max_speed: g.max_speed,
            social_distance_m: g.social_distance_m,
            min_pedestrian_gap_m: gap,
            safety: "none".into(),
            theta: obs.robot.theta,
            linear_x: 0.0,
            linear_y: 0.0,
            angular_z: 0.0,
            stale: true,
            latency_us: 0,
            round_trip_us,
        }
    }
}

/// What an observation got: its command, or nothing before the command in force expired.
enum Answer {
    Command(CommandFrame),
    Expired,
}

/// The episode's WebSocket as the run sees it: every exchange over it survives the connection
/// dropping, by reconnecting and doing the exchange again.
struct Link<'a> {
    stream: Stream,
    created: &'a super::Created,
    plan: &'a RobotPlan,
    reconnects: Vec<ReconnectLog>,
    /// Commands for observations already left behind, dropped.
    late_commands: usize,
}

impl Link<'_> {
    /// Sends `obs` and returns the command that answers it, or `Expired` once `expires` (the end
    /// of the command in force) passes first; after a reconnect, sends it again.
    async fn exchange(
        &mut self,
        guidance: &mut Guidance,
        step: usize,
        obs: &Observation,
        expires: Option<Instant>,
    ) -> Result<Answer, ClientError> {
        loop {
            let answer = match self.stream.send_observation(obs).await {
                Ok(()) => {
                    let waiting = await_command(&mut self.stream, guidance, obs, &mut self.late_commands);
                    match expires {
                        None => waiting.await.map(Answer::Command),
                        Some(at) => match tokio::time::timeout_at(at.into(), waiting).await {
                            Ok(answer) => answer.map(Answer::Command),
                            Err(_) => Ok(Answer::Expired),
                        },
                    }
                }
                Err(e) => Err(e),
            };
            match answer {
                Err(e) if e.is_connection_lost() => *guidance = self.reconnect(step, e).await?.guidance,
                answer => return answer,
            }
        }
    }

    /// Says `text` in a `feedback` frame. If the connection drops before the answer, the sentence
    /// is said again on the new one, unless the guidance stated there shows that it took effect.
    async fn say_over_ws(
        &mut self,
        guidance: &mut Guidance,
        step: usize,
        text: String,
    ) -> Result<FeedbackLog, ClientError> {
        let before = guidance.version;
        loop {
            let late = self.plan.stop_when_stale.then_some(&mut self.late_commands);
            match say_over_ws(&mut self.stream, guidance, step, text.clone(), late).await {
                Err(e) if e.is_connection_lost() => {
                    *guidance = self.reconnect(step, e).await?.guidance;
                    if guidance.version != before {
                        return Ok(FeedbackLog {
                            step,
                            channel: Channel::Ws,
                            text,
                            understood: "(answered while the connection was lost)".into(),
                            changed: Vec::new(),
                            version: guidance.version,
                        });
                    }
                }
                answer => return answer,
            }
        }
    }

    /// Says `text` by REST; if the socket drops while waiting for the guidance frame that follows,
    /// the guidance stated on the new connection already includes the change.
    async fn say_over_rest(
        &mut self,
        api: &Api,
        guidance: &mut Guidance,
        step: usize,
        text: &str,
    ) -> Result<FeedbackLog, ClientError> {
        let answer = api.feedback(&self.created.id, &self.created.token, text).await?;
        if !answer.changed.is_empty()
            && let Err(e) = await_guidance(
                &mut self.stream,
                answer.guidance.version,
                self.plan.stop_when_stale.then_some(&mut self.late_commands),
            )
            .await
        {
            if !e.is_connection_lost() {
                return Err(e);
            }
            self.reconnect(step, e).await?;
        }
        *guidance = answer.guidance.clone();
        Ok(FeedbackLog {
            step,
            channel: Channel::Rest,
            text: text.to_string(),
            understood: answer.understood,
            changed: answer.changed,
            version: answer.guidance.version,
        })
    }

    /// Connects again, with backoff, until a connection states the guidance or the plan's
    /// `give_up_after` has passed since `cause`; a refusal (the episode ended, the token is wrong)
    /// ends the attempts at once.
    async fn reconnect(&mut self, step: usize, cause: ClientError) -> Result<GuidanceFrame, ClientError> {
        let backoff = self.plan.reconnect;
        let lost_at = Instant::now();
        let mut attempt = 0;
        loop {
            let wait = backoff.delay(attempt);
            if lost_at.elapsed() + wait > backoff.give_up_after {
                return Err(ClientError::Lost {
                    after: lost_at.elapsed(),
                    attempts: attempt,
                    cause: Box::new(cause),
                });
            }
            tokio::time::sleep(wait).await;
            attempt += 1;
            match Stream::connect(&self.created.ws_url, &self.created.token, self.plan.frame_timeout).await {
                Ok((stream, hello)) => {
                    self.stream = stream;
                    self.reconnects.push(ReconnectLog {
                        step,
                        cause: cause.to_string(),
                        attempts: attempt,
                        guidance_version: hello.guidance.version,
                    });
                    return Ok(hello);
                }
                Err(e) if e.is_connection_lost() => continue,
                Err(e) => return Err(e),
            }
        }
    }
}

/// Sends a `feedback` frame and waits for the `guidance` frame that answers it.
async fn say_over_ws(
    stream: &mut Stream,
    guidance: &mut Guidance,
    step: usize,
    text: String,
    mut late: Option<&mut usize>,
) -> Result<FeedbackLog, ClientError> {
    stream.send_feedback(&text).await?;
    let what = "waiting for the answer to a feedback frame";
    loop {
        match stream.next(what).await? {
            ServerFrame::Guidance(g) => {
                *guidance = g.guidance;
                if let Some(understood) = g.understood {
                    let version = guidance.version;
                    return Ok(FeedbackLog {
                        step,
                        channel: Channel::Ws,
                        text,
                        understood,
                        changed: g.changed,
                        version,
                    });
                }
            }
            ServerFrame::Error(e) => return Err(refused(what, e)),
            ServerFrame::Command(c) => count_late(&mut late, what, &c)?,
        }
    }
}

/// Waits for the `guidance` frame of `version`, the one the server pushes after REST feedback, so
/// that later frames on the stream are in the order they were caused.
async fn await_guidance(
    stream: &mut Stream,
    version: u32,
    mut late: Option<&mut usize>,
) -> Result<(), ClientError> {
    let what = "waiting for the guidance frame pushed after REST feedback";
    loop {
        match stream.next(what).await? {
            ServerFrame::Guidance(g) if g.guidance.version == version => return Ok(()),
            ServerFrame::Guidance(_) => continue,
            ServerFrame::Error(e) => return Err(refused(what, e)),
            ServerFrame::Command(c) => count_late(&mut late, what, &c)?,
        }
    }
}

/// The command answering `obs`; guidance frames on the way are taken into account, and commands
/// for earlier observations (the robot moved on without them) are dropped and counted in `late`.
async fn await_command(
    stream: &mut Stream,
    guidance: &mut Guidance,
    obs: &Observation,
    late: &mut usize,
) -> Result<CommandFrame, ClientError> {
    let what = "waiting for the command";
    loop {
        match stream.next(what).await? {
            ServerFrame::Command(c) if c.t == obs.t => return Ok(c),
            ServerFrame::Command(c) if c.t < obs.t => *late += 1,
            ServerFrame::Command(c) => return Err(unexpected(what, &c)),
            ServerFrame::Guidance(g) => *guidance = g.guidance,
            ServerFrame::Error(e) => return Err(refused(what, e)),
        }
    }
}

fn refused(what: &str, e: super::ErrorFrame) -> ClientError {
    ClientError::Refused { what: what.into(), code: e.code, message: e.message }
}

/// A command while no observation waits for one: late, for an observation the robot moved on from
/// (counted in `late`), when the robot stops on stale commands; a protocol error otherwise.
fn count_late(late: &mut Option<&mut usize>, what: &str, c: &CommandFrame) -> Result<(), ClientError> {
    match late {
        Some(n) => {
            **n += 1;
            Ok(())
        }
        None => Err(unexpected(what, c)),
    }
}

fn unexpected(what: &str, c: &CommandFrame) -> ClientError {
    ClientError::BadAnswer {
        what: what.into(),
        reason: format!("a command (seq {}, t {}) that answers no observation in flight", c.seq, c.t),
    }
}

/// Surface gap to the closest pedestrian, the user excluded (infinite when there is none).
pub fn min_pedestrian_gap(obs: &Observation) -> f64 {
    let p = obs.robot.position();
    obs.pedestrians(obs.user_id)
        .map(|h| (h.position() - p).norm() - h.radius - obs.robot.radius)
        .fold(f64::INFINITY, f64::min)
}
