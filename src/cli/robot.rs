//! `salm robot`: one simulated robot (crowdsim) driven by a running SALM server over REST and the
//! WebSocket, as a real client would be; prints the outcome and the same per-episode metrics as
//! `salm eval`. The episode logic lives in `robot_client::episode`; this file parses flags and prints.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args as ClapArgs;
use crowdsim::Task;

use crate::eval::EvalReport;
use crate::robot_client::Backoff;
use crate::robot_client::episode::{self, RobotPlan, RobotRun};

#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Base URL of the SALM server.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// Task: p2p (point to point) or hf (human following).
    #[arg(long, default_value = "p2p")]
    pub task: Task,
    /// Scene seed: the same seed gives the same crowd and sentences.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Method to ask the server for (default: the server's default method).
    #[arg(long, value_parser = super::method_parser())]
    pub method: Option<crate::control::Method>,
    /// Scenario TOML file (default: the committed circle crossing).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Say TEXT by REST (`POST /v1/episodes/{id}/feedback`) just before observation STEP; repeatable.
    #[arg(long, num_args = 2, value_names = ["STEP", "TEXT"], action = clap::ArgAction::Append)]
    pub feedback_at: Vec<String>,
    /// Longest wait for any one answer from the server, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub timeout_s: f64,
    /// When the WebSocket drops, keep trying to reconnect (with backoff) for this long, seconds;
    /// `0` ends the run at the first drop.
    #[arg(long, default_value_t = 30.0)]
    pub reconnect_for_s: f64,
    /// The robot's kinematics: holonomic, or unicycle (a differential drive that sends its heading
    /// and drives each command's twist). Default: the scenario's `[robot] kinematics`.
    #[arg(long, value_parser = super::kinematics_parser())]
    pub kinematics: Option<crowdsim::Drive>,
    /// Wait for every command however late, simulated time standing still meanwhile (reproducible
    /// runs), instead of stopping the base when the command in force expires (`valid_for_s`).
    #[arg(long)]
    pub wait_for_commands: bool,
    /// Write the whole run (metrics, feedback, every step) as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub async fn run(args: Args) -> anyhow::Result<()> {
    let mut scenario =
        super::load_scenario(args.scenario.as_deref(), None, crowdsim::scenario::Scenario::default_circle())?;
    if let Some(kind) = args.kinematics {
        scenario = scenario.with_kinematics(kind);
    }
    let scenario_name = scenario.name.clone().unwrap_or_else(|| "unnamed".into());
    if !(args.timeout_s.is_finite() && args.timeout_s > 0.0) {
        anyhow::bail!("--timeout-s must be a positive number of seconds");
    }
    if !(args.reconnect_for_s.is_finite() && args.reconnect_for_s >= 0.0) {
        anyhow::bail!("--reconnect-for-s must be a number of seconds, 0 or more");
    }
    let plan = RobotPlan {
        task: args.task,
        seed: args.seed,
        method: args.method.map(|m| m.name().to_string()),
        feedback_at: feedback_at(&args.feedback_at)?,
        frame_timeout: Duration::from_secs_f64(args.timeout_s),
        reconnect: Backoff {
            give_up_after: Duration::from_secs_f64(args.reconnect_for_s),
            ..Backoff::default()
        },
        stop_when_stale: !args.wait_for_commands,
    };
    let started = Instant::now();
    let run = episode::run(&args.url, &scenario, &plan)
        .await
        .with_context(|| format!("running a {} episode against {}", args.task, args.url))?;
    print!("{}", summary(&run, &scenario_name, started.elapsed().as_secs_f64())?);
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&run)? + "\n")
            .with_context(|| format!("writing --json {}", path.display()))?;
    }
    Ok(())
}

/// `--feedback-at STEP TEXT ...` as (step, text) pairs (clap hands them over flattened).
fn feedback_at(flat: &[String]) -> anyhow::Result<Vec<(usize, String)>> {
    flat.chunks(2)
        .map(|pair| match pair {
            [step, text] => {
                let step = step
                    .parse()
                    .with_context(|| format!("--feedback-at: STEP `{step}` is not a step number"))?;
                Ok((step, text.clone()))
            }
            _ => anyhow::bail!("--feedback-at takes STEP and TEXT"),
        })
        .collect()
}

fn summary(run: &RobotRun, scenario: &str, wall_s: f64) -> anyhow::Result<String> {
    let mut out = format!(
        "episode {} ({} {}, seed {}): {:?} after {} steps; {} observations, {} commands; guidance version {}\n",
        run.episode_id,
        run.method,
        run.task,
        run.seed,
        run.outcome,
        run.metrics.steps,
        run.observations,
        run.commands,
        run.guidance.version
    );
    if run.stale_stops > 0 || run.late_commands > 0 {
        out.push_str(&format!(
            "  the base stopped {} time(s) for want of a fresh command; {} late command(s) dropped\n",
            run.stale_stops, run.late_commands
        ));
    }
    for r in &run.reconnects {
        out.push_str(&format!(
            "  step {:>3} reconnected after {} attempt(s), guidance version {}: {}\n",
            r.step, r.attempts, r.guidance_version, r.cause
        ));
    }
    for f in &run.feedback {
        out.push_str(&format!(
            "  step {:>3} {:<4} \"{}\" -> {} (changed: [{}], version {})\n",
            f.step,
            format!("{:?}", f.channel).to_lowercase(),
            f.text,
            f.understood,
            f.changed.join(", "),
            f.version
        ));
    }
    let report = EvalReport {
        method: run.method.parse().with_context(|| {
            format!("the server ran method `{}`, which this build does not know", run.method)
        })?,
        scenario: scenario.to_string(),
        task: run.task,
        episodes: 1,
        seed: run.seed,
        parser: "server".into(),
        aggregate: crowdsim::metrics::aggregate(std::slice::from_ref(&run.metrics)),
        steps_per_s: if wall_s > 0.0 { run.metrics.steps as f64 / wall_s } else { 0.0 },
        wall_s,
        // A robot on a live server meets every tick in wall-clock time.
        paced: true,
        llm_calls: Vec::new(),
        per_episode: vec![run.metrics.clone()],
    };
    out.push_str(&super::eval::table(&[&report]));
    Ok(out)
}
