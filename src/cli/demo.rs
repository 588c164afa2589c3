//! `salm demo`: the server and a simulated robot in one process, to try the console. Starts `salm
//! serve` on its usual settings, then drives one episode with crowdsim scenes, one after another,
//! over the real REST and WebSocket path (`robot_client::demo`), and prints the console's address
//! with the episode's id and token. Runs until SIGINT or SIGTERM. Should the robot's episode fail
//! (the person ended it, say), a new one starts and its address is printed.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use crowdsim::Task;

use crate::app::wait_for_signal;
use crate::robot_client::Api;
use crate::robot_client::demo::{self, DemoEvent, DemoPlan};

/// How long to wait before starting a new episode after the robot's failed.
const RESTART_AFTER: Duration = Duration::from_secs(1);

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The server's settings and language backend, as `salm serve` takes them.
    #[command(flatten)]
    pub server: super::serve::Args,
    /// Task of the simulated robot: p2p (point to point) or hf (human following).
    #[arg(long, default_value = "p2p")]
    pub task: Task,
    /// Seed of the first scene; scene k runs seed + k.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Method to ask the server for (default: the server's default method).
    #[arg(long, value_parser = super::method_parser())]
    pub method: Option<crate::control::Method>,
    /// Scenario TOML file (default: the committed circle crossing).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Simulated seconds per second of wall-clock time (1: real time).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
}

pub async fn run(args: Args) -> anyhow::Result<()> {
    if !(args.speed.is_finite() && args.speed > 0.0 && args.speed <= 100.0) {
        anyhow::bail!("--speed must be above 0 and at most 100");
    }
    let scenario =
        super::load_scenario(args.scenario.as_deref(), None, crowdsim::scenario::Scenario::default_circle())?;
    let server = args.server.start().await?;
    let base = format!("http://{}", server.addr);
    let plan = DemoPlan {
        task: args.task,
        seed: args.seed,
        method: args.method.map(|m| m.name().to_string()),
        speed: args.speed,
        frame_timeout: Duration::from_secs(10),
    };
    let api = Api::new(&base)?;
    let robot = tokio::spawn(async move { drive(api, base, scenario, plan).await });
    wait_for_signal().await;
    robot.abort();
    server.shutdown().await;
    Ok(())
}

/// The robot, for ever: an episode, driven until it fails, then the next.
async fn drive(api: Api, base: String, scenario: crowdsim::scenario::Scenario, mut plan: DemoPlan) {
    // Where the next episode starts: past every scene already run.
    let next_seed = AtomicU64::new(plan.seed);
    loop {
        plan.seed = next_seed.load(Ordering::Relaxed);
        match demo::start(&api, &scenario, &plan).await {
            Ok(episode) => {
                let c = &episode.created;
                println!("console: {base}/console#id={}&token={}", c.id, c.token);
                if let Some(watch) = &c.watch_token {
                    println!(
                        "watch-only link (to share; it cannot steer): {base}/console#id={}&token={watch}",
                        c.id
                    );
                }
                println!(
                    "episode {} ({}, {}): open the console above and type, e.g., \"keep at least 1.5 m from people\"",
                    c.id, c.method, plan.task
                );
                let result = demo::run(episode, &scenario, &plan, |event| match event {
                    DemoEvent::Scene { seed, previous, steps } => {
                        println!("scene ended ({previous} after {steps} steps); next scene, seed {seed}");
                        next_seed.store(seed, Ordering::Relaxed);
                    }
                })
                .await;
                if let Err(e) = result {
                    eprintln!("the simulated robot stopped: {e}; starting a new episode");
                }
                next_seed.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => eprintln!("could not start the simulated robot: {e}"),
        }
        tokio::time::sleep(RESTART_AFTER).await;
    }
}
