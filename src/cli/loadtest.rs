//! `salm loadtest`: many simulated robots streaming to a running SALM server on this machine at a
//! fixed rate; prints observation->command latency (p50/p99/max), commands, unanswered and dropped
//! frames, and errors; with `--flood N`, N heavy-frame flooders alongside, reported apart; with
//! `--watchers N`, N viewers of every robot's watch stream reading along. Loopback only and bounded
//! (see `robot_client::load`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args as ClapArgs;
use crowdsim::Task;

use crate::robot_client::load::{self, Latency, LoadPlan, LoadReport};

#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Base URL of the SALM server (a loopback address).
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// Concurrent robots, each with its own episode and WebSocket.
    #[arg(long, default_value_t = 10)]
    pub sessions: usize,
    /// Observations per second per robot.
    #[arg(long, default_value_t = 4.0)]
    pub hz: f64,
    /// How long to stream, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Method to ask the server for (default: the server's default method).
    #[arg(long, value_parser = super::method_parser())]
    pub method: Option<crate::control::Method>,
    /// Task of every robot's episodes.
    #[arg(long, default_value = "p2p")]
    pub task: Task,
    /// Robot i starts from scene seed + i.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Scenario TOML file (default: the committed circle crossing).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Extra clients, each on its own episode, that send 256-human observation frames as fast as the
    /// server takes them, never waiting for a command (reported apart from the robots).
    #[arg(long, default_value_t = 0)]
    pub flood: usize,
    /// Viewers of each robot's watch stream (`/v1/episodes/{id}/watch`), reading every frame
    /// alongside (at most 32 per episode).
    #[arg(long, default_value_t = 0)]
    pub watchers: usize,
    /// Write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub async fn run(args: Args) -> anyhow::Result<()> {
    let scenario =
        super::load_scenario(args.scenario.as_deref(), None, crowdsim::scenario::Scenario::default_circle())?;
    let plan = LoadPlan {
        sessions: args.sessions,
        hz: args.hz,
        seconds: args.seconds,
        method: args.method.map(|m| m.name().to_string()),
        task: args.task,
        seed: args.seed,
        flood: args.flood,
        watchers: args.watchers,
    };
    let report = load::run(&args.url, &scenario, &plan)
        .await
        .with_context(|| format!("load test against {}", args.url))?;
    print!("{}", summary(&args, &report));
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing --json {}", path.display()))?;
    }
    if report.connected == 0 {
        anyhow::bail!("no session could be set up");
    }
    Ok(())
}

fn ms(us: u64) -> String {
    format!("{:.2} ms", us as f64 / 1000.0)
}

fn latency(l: &Latency) -> String {
    format!("p50 {}  p99 {}  max {}  ({} samples)", ms(l.p50_us), ms(l.p99_us), ms(l.max_us), l.samples)
}

fn summary(args: &Args, r: &LoadReport) -> String {
    let mut out = format!(
        "loadtest: {} sessions ({} connected) at {} Hz for {} s against {}, method {}\n",
        r.sessions,
        r.connected,
        r.hz,
        r.seconds,
        args.url,
        args.method.map_or("(server default)", |m| m.name())
    );
    out.push_str(&format!("observation -> command, at the client: {}\n", latency(&r.round_trip)));
    out.push_str(&format!("observation -> command, server side:   {}\n", latency(&r.server)));
    out.push_str(&format!(
        "commands {} for {} observations; unanswered by the next tick {}, late {}; \
         server dropped {} observations and {} commands; {} errands completed; errors {}\n",
        r.commands,
        r.observations_sent,
        r.unanswered,
        r.late_commands,
        r.server_dropped_observations,
        r.server_dropped_commands,
        r.errands_completed,
        r.errors
    ));
    for e in &r.error_samples {
        out.push_str(&format!("  error: {e}\n"));
    }
    let w = &r.watch;
    if w.per_episode > 0 {
        out.push_str(&format!(
            "watch: {} viewers per episode ({} connected) read {} steps, skipped {}; errors {}\n",
            w.per_episode, w.connected, w.steps, w.skipped, w.errors
        ));
        for e in &w.error_samples {
            out.push_str(&format!("  watch error: {e}\n"));
        }
    }
    let f = &r.flood;
    if f.clients > 0 {
        out.push_str(&format!(
            "flood: {} clients ({} connected) sent {} frames of {} humans ({:.0}/s); the server took {}, \
             replaced {} before deciding, dropped {} commands, rejected {}; they read {} commands and \
             {} error frames; errors {}\n",
            f.clients,
            f.connected,
            f.frames_sent,
            f.humans_per_frame,
            f.frames_per_s,
            f.server_observations,
            f.server_dropped_observations,
            f.server_dropped_commands,
            f.server_rejected_frames,
            f.commands,
            f.error_frames,
            f.errors
        ));
        for e in &f.error_samples {
            out.push_str(&format!("  flood error: {e}\n"));
        }
    }
    out
}
