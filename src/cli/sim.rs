//! `salm sim`: run a scenario and write every agent's state per step to CSV
//! (`step,t,agent,kind,px,py,vx,vy`; step 0 is the initial state; `agent` is the human's index in
//! the scenario's order, -1 for the robot). Without `--method` the humans run alone with plain RVO2
//! semantics (`crowdsim::crowd::CrowdAlone`: all step together, preferred velocity toward the goal
//! capped at v_pref, goals kept), so the output can be compared with RVO2 itself. With a method, the full env runs with the robot, and
//! `--judged` writes how each step was judged (the records the metrics are computed from).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args as ClapArgs;
use crowdsim::crowd::CrowdAlone;
use crowdsim::env::{AgentKind, Env};
use crowdsim::metrics::{Outcome, StepRecord};
use crowdsim::{Task, Vec2};

use crate::control::Method;
use crate::control::Mode;
use crate::eval::run_episode;
use crate::guidance::offline::OfflineParser;
use crate::navigator::{self, NavigatorConfig};

#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Scenario TOML file (default: the committed circle crossing).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Steps to simulate (without a method; with one the episode runs until it ends or this many steps).
    #[arg(long, default_value_t = 200)]
    pub steps: usize,
    /// Drive a robot with this method; without it only the humans move.
    #[arg(long, value_parser = super::method_parser())]
    pub method: Option<Method>,
    /// With `--method`: p2p (point to point) or hf (human following).
    #[arg(long, default_value = "p2p")]
    pub task: Task,
    /// Seed for generated crowds.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// CSV file for every agent's state per step (`step,t,agent,kind,px,py,vx,vy`).
    #[arg(long)]
    pub out: PathBuf,
    /// With `--method`: also write one row per step taken with the ground truth it was judged
    /// against and what it respected (`step,t,social_distance_m,max_speed,follow_distance_m,
    /// after_feedback,follow_required,min_gap_pedestrians,intrusion,distance,speed,norm,follow`;
    /// step 1 is the first step taken)
    #[arg(long, requires = "method")]
    pub judged: Option<PathBuf>,
    /// lockstep (each step waits for the language blocks, as `salm eval` does) or realtime.
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
    #[command(flatten)]
    pub models: super::ModelArgs,
}

const HEADER: &str = "step,t,agent,kind,px,py,vx,vy\n";

fn row(csv: &mut String, step: usize, t: f64, agent: i64, kind: &str, p: Vec2, v: Vec2) {
    let _ = writeln!(csv, "{step},{t:.4},{agent},{kind},{:.6},{:.6},{:.6},{:.6}", p.x, p.y, v.x, v.y);
}

pub async fn run(args: Args) -> anyhow::Result<()> {
    let scenario =
        super::load_scenario(args.scenario.as_deref(), None, crowdsim::scenario::Scenario::default_circle())?;
    let (csv, judged, (what, outcome)) = match &args.method {
        None => {
            let humans = humans_alone(&scenario, args.seed, args.steps)?;
            (humans, None, (format!("{} steps of the humans alone", args.steps), String::new()))
        }
        Some(method) => {
            let mut cfg = NavigatorConfig {
                time_step: scenario.time_step,
                mode: args.mode,
                ..NavigatorConfig::default()
            };
            args.models.load_into(&[*method], &mut cfg)?;
            let env = with_robot(&scenario, *method, args.task, args.seed, args.steps, &cfg).await?;
            let summary = outcome_summary(&env, *method, args.task);
            (agents_csv(&env), args.judged.as_ref().map(|_| judged_csv(env.records())), summary)
        }
    };
    std::fs::write(&args.out, csv).with_context(|| format!("writing --out {}", args.out.display()))?;
    if let (Some(path), Some(judged)) = (&args.judged, judged) {
        std::fs::write(path, judged).with_context(|| format!("writing --judged {}", path.display()))?;
    }
    let judged = args.judged.as_ref().map(|p| format!(" and the judged steps to {}", p.display()));
    println!("sim: wrote {what} to {}{}{outcome}", args.out.display(), judged.unwrap_or_default());
    Ok(())
}

/// `("<n> steps of <method> on <task>", " (<outcome> at t=<s> s)")`, for the line `run` prints.
fn outcome_summary(env: &Env, method: Method, task: Task) -> (String, String) {
    let steps = env.frames().len().saturating_sub(1);
    let outcome = match env.outcome() {
        Some(Outcome::Success) => "reached the goal",
        Some(Outcome::Collision) => "collided",
        Some(Outcome::Timeout) => "timed out",
        Some(Outcome::LostUser) => "lost the user",
        Some(Outcome::Error) => "the method failed",
        None => "still running at --steps",
    };
    (format!("{steps} steps of {method} on {task}"), format!(" ({outcome} at t={:.2} s)", env.time()))
}

fn humans_alone(scenario: &crowdsim::scenario::Scenario, seed: u64, steps: usize) -> anyhow::Result<String> {
    let mut crowd = CrowdAlone::new(scenario, seed)?;
    let user = crowd.user_index();
    let kind = |i: usize| if Some(i) == user { "user" } else { "human" };
    let mut csv = String::from(HEADER);
    let dt = crowd.time_step();
    for step in 0..=steps {
        for (i, a) in crowd.agents().iter().enumerate() {
            row(&mut csv, step, step as f64 * dt, i as i64, kind(i), a.position, a.velocity);
        }
        if step == steps {
            break;
        }
        crowd.step();
    }
    Ok(csv)
}

async fn with_robot(
    scenario: &crowdsim::scenario::Scenario,
    method: Method,
    task: Task,
    seed: u64,
    steps: usize,
    cfg: &NavigatorConfig,
) -> anyhow::Result<Env> {
    let mut limited = scenario.clone();
    limited.time_limit = limited.time_limit.min(steps as f64 * scenario.time_step);
    let mut env = Env::new(&limited, task, seed)?;
    let mut nav = navigator::build(method, cfg)?;
    run_episode(&mut env, nav.as_mut(), &OfflineParser::new()).await;
    Ok(env)
}

fn agents_csv(env: &Env) -> String {
    let mut csv = String::from(HEADER);
    for (step, frame) in env.frames().iter().enumerate() {
        row(&mut csv, step, frame.t, -1, "robot", frame.robot.position, frame.robot.velocity);
        for (i, h) in frame.humans.iter().enumerate() {
            let kind = if env.agent_kind(i) == AgentKind::User { "user" } else { "human" };
            row(&mut csv, step, frame.t, i as i64, kind, h.position, h.velocity);
        }
    }
    csv
}

fn judged_csv(records: &[StepRecord]) -> String {
    let mut csv = String::from(
        "step,t,social_distance_m,max_speed,follow_distance_m,after_feedback,follow_required,\
         min_gap_pedestrians,intrusion,distance,speed,norm,follow\n",
    );
    let b = |v: bool| v as u8;
    for (i, r) in records.iter().enumerate() {
        let c = r.compliance;
        let _ = writeln!(
            csv,
            "{},{:.4},{},{},{},{},{},{:.4},{},{},{},{},{}",
            i + 1,
            r.t,
            r.social_distance_m,
            r.max_speed,
            r.follow_distance_m,
            b(r.after_feedback),
            b(r.follow_required),
            r.min_gap_pedestrians,
            b(r.intrusion),
            b(c.distance),
            b(c.speed),
            b(c.norm),
            b(c.follow)
        );
    }
    csv
}
