//! `salm demos record`: fill the memory's demonstrations table from successful episodes of a
//! method on the simulator (default seeds start at 10,000, away from the evaluation seeds), so the
//! LNM's T_H can start from the demonstrations nearest its situation. `salm demos count` says how
//! many a database holds.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args as ClapArgs, Subcommand};
use crowdsim::Task;
use crowdsim::env::Env;
use indicatif::ProgressBar;

use crate::control::Method;
use crate::eval::run_episode_observed;
use crate::guidance::offline::OfflineParser;
use crate::memory::demos::Demonstration;
use crate::memory::{DbLocation, Store};
use crate::navigator::{self, NavigatorConfig};

#[derive(Debug, ClapArgs)]
pub struct Args {
    #[command(subcommand)]
    pub command: DemosCommand,
}

#[derive(Debug, Subcommand)]
pub enum DemosCommand {
    /// Run a method and store the situations and actions of its successful episodes.
    Record(RecordArgs),
    /// Print how many demonstrations the database holds.
    Count {
        /// Database to count in: an SQLite file or a postgres:// URL (the server's `--db`).
        #[arg(long, env = "SALM_DB", default_value = "salm.db")]
        db: DbLocation,
    },
}

#[derive(Debug, ClapArgs)]
pub struct RecordArgs {
    /// Method whose successful episodes become demonstrations.
    #[arg(long, default_value = "orca", value_parser = super::method_parser())]
    pub method: Method,
    /// Episodes per task.
    #[arg(long, default_value_t = 20)]
    pub episodes: usize,
    /// p2p, hf, or both when absent.
    #[arg(long)]
    pub task: Option<Task>,
    /// Seed of the first episode (away from the evaluation seeds, which start at 0).
    #[arg(long, default_value_t = 10_000)]
    pub seed: u64,
    /// Keep every k-th step of an episode.
    #[arg(long, default_value_t = 2)]
    pub every: u64,
    /// Database to add the demonstrations to: an SQLite file or a postgres:// URL (the server's
    /// `--db`).
    #[arg(long, env = "SALM_DB", default_value = "salm.db")]
    pub db: DbLocation,
    /// Scenario TOML file (default: the committed circle crossing).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    #[command(flatten)]
    pub models: super::ModelArgs,
}

pub async fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        DemosCommand::Count { db } => {
            let store = Store::connect(&db).await.with_context(|| format!("--db {db}"))?;
            println!("{}", store.demonstrations(u32::MAX).await?.len());
            store.close().await;
            Ok(())
        }
        DemosCommand::Record(args) => record(args).await,
    }
}

async fn record(args: RecordArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.every >= 1, "--every must be at least 1");
    let scenario =
        super::load_scenario(args.scenario.as_deref(), None, crowdsim::scenario::Scenario::default_circle())?;
    let store = Store::connect(&args.db).await.with_context(|| format!("--db {}", args.db))?;
    let mut cfg = NavigatorConfig { time_step: scenario.time_step, ..NavigatorConfig::default() };
    args.models.load_into(&[args.method], &mut cfg)?;
    let mut nav = navigator::build(args.method, &cfg)?;
    let parser = OfflineParser::new();
    let tasks = match args.task {
        Some(t) => vec![t],
        None => vec![Task::P2p, Task::Hf],
    };
    let bar = ProgressBar::new((tasks.len() * args.episodes) as u64);
    let (mut kept, mut successes) = (0usize, 0usize);
    for task in tasks {
        for i in 0..args.episodes {
            let seed = args.seed + i as u64;
            let mut env = Env::new(&scenario, task, seed)?;
            let mut demos = Vec::new();
            let mut step = 0u64;
            let metrics = run_episode_observed(&mut env, nav.as_mut(), &parser, None, &mut |tick| {
                if step.is_multiple_of(args.every) {
                    let v = tick.decision.velocity;
                    demos.push(Demonstration::new(
                        args.method,
                        seed,
                        step,
                        tick.observation,
                        tick.guidance,
                        v,
                    ));
                }
                step += 1;
            })
            .await;
            if metrics.success {
                successes += 1;
                kept += demos.len();
                store.insert_demonstrations(&demos).await?;
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    store.close().await;
    println!(
        "recorded {kept} demonstrations from {successes} successful episodes of {} into {}",
        args.method, args.db
    );
    Ok(())
}
