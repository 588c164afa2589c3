//! The robot of `salm demo`: one episode that goes on until stopped, for a person to watch in the
//! console and talk to. Crowdsim scenes follow one another (seeds `seed`, `seed + 1`, ...); every
//! observation goes over the episode's WebSocket at the control rate in real time (scaled by
//! `speed`), and every command, checked as `salm robot` checks it, moves the simulated robot. The
//! first scene's opening request creates the episode; each later scene gets its destination by a
//! `feedback` frame ("Go to (x, y)."), so the episode, its token and the console page stay the same
//! from scene to scene. The scenes' own scripted feedback is not said: the person is the one
//! talking, and what they said stays in force across scenes unless they change it.

use std::time::Duration;

use crowdsim::env::Env;
use crowdsim::scenario::Scenario;
use crowdsim::{Task, Vec2};
use tokio::time::MissedTickBehavior;

use super::{Api, ClientError, Created, NewEpisode, ServerFrame, Stream, check_command};

#[derive(Debug, Clone)]
pub struct DemoPlan {
    pub task: Task,
    /// The first scene's seed; scene `k` runs seed `seed + k`.
    pub seed: u64,
    /// Method to ask for; `None` takes the server's default.
    pub method: Option<String>,
    /// Simulated seconds per wall-clock second (1: real time).
    pub speed: f64,
    /// Longest wait for any one answer from the server.
    pub frame_timeout: Duration,
}

/// The demo's episode, created and connected: what the console needs to open it.
pub struct DemoEpisode {
    pub created: Created,
    stream: Stream,
    env: Env,
}

/// What happened, for the caller to print.
#[derive(Debug, Clone)]
pub enum DemoEvent {
    /// A scene ended and the next one began.
    Scene { seed: u64, previous: String, steps: usize },
}

/// Creates the episode from the first scene's opening request and opens its WebSocket.
pub async fn start(api: &Api, scenario: &Scenario, plan: &DemoPlan) -> Result<DemoEpisode, ClientError> {
    let mut env = Env::new(scenario, plan.task, plan.seed)?;
    let (body, _scripted) = NewEpisode::for_env(&mut env, plan.method.clone());
    let created = api.create(&body).await?;
    let (stream, _) = Stream::connect(&created.ws_url, &created.token, plan.frame_timeout).await?;
    Ok(DemoEpisode { created, stream, env })
}

/// Drives the episode scene after scene; returns only on an error (the caller decides whether to
/// start again). `on_event` hears of every scene change.
pub async fn run(
    mut ep: DemoEpisode,
    scenario: &Scenario,
    plan: &DemoPlan,
    mut on_event: impl FnMut(DemoEvent),
) -> Result<(), ClientError> {
    let mut guidance = ep.created.guidance.clone();
    let period = Duration::from_secs_f64(scenario.time_step / plan.speed);
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
    // Added to every scene's clock, so the episode's time keeps going forward across scenes.
    let mut t_offset = 0.0;
    let mut seed = plan.seed;
    let mut steps = 0;
    loop {
        tick.tick().await;
        let mut obs = ep.env.observation();
        obs.t += t_offset;
        ep.stream.send_observation(&obs).await?;
        let cmd = loop {
            match ep.stream.next("waiting for the command").await? {
                ServerFrame::Command(c) if c.t == obs.t => break c,
                ServerFrame::Command(_) => continue,
                ServerFrame::Guidance(g) => guidance = g.guidance,
                ServerFrame::Error(e) => {
                    return Err(ClientError::Refused {
                        what: "streaming".into(),
                        code: e.code,
                        message: e.message,
                    });
                }
            }
        };
        check_command(&cmd, &guidance)?;
        steps += 1;
        // The scene's scripted sentences are not said (see the module's comment).
        let done = ep.env.step(Vec2::new(cmd.vx, cmd.vy)).done;
        drop(ep.env.take_utterances());
        let Some(outcome) = done else { continue };
        t_offset += ep.env.observation().t + scenario.time_step;
        seed += 1;
        ep.env = Env::new(scenario, plan.task, seed)?;
        drop(ep.env.take_utterances());
        on_event(DemoEvent::Scene { seed, previous: format!("{outcome:?}"), steps });
        steps = 0;
        if let Some(goal) = ep.env.truth().goal {
            let text = format!("Go to ({:.2}, {:.2}).", goal.x, goal.y);
            ep.stream.send_feedback(&text).await?;
        }
    }
}
