//! `salm eval`: score one method on one task over N seeded episodes, print the metrics table, and
//! optionally write the JSON report, one SVG per episode (a still picture, or with `--animate` a
//! replay that plays the episode in real time) and one MCAP recording per episode (`--record`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args as ClapArgs;
use crowdsim::Task;
use indicatif::{ProgressBar, ProgressStyle};

use crate::control::Method;
use crate::eval::{EvalPlan, EvalReport, evaluate};
use crate::navigator;

#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Method to run.
    #[arg(long, default_value = "orca", value_parser = super::method_parser())]
    pub method: Method,
    /// Task: p2p (point to point) or hf (human following).
    #[arg(long, default_value = "p2p")]
    pub task: Task,
    /// Number of episodes; episode i uses seed `seed + i`.
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Seed of the first episode (scene, crowd and sentences).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write one SVG per episode into this directory.
    #[arg(long)]
    pub render: Option<PathBuf>,
    /// With --render: write animated replays (the episode in real time, looping, with the feedback
    /// and the guidance change shown when they happen) instead of still pictures.
    #[arg(long, requires = "render")]
    pub animate: bool,
    /// Write one MCAP recording per episode into this directory, as the server's
    /// `GET /v1/episodes/{id}/recording.mcap` writes them (Foxglove opens them).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Run the way a robot meets the server: every step takes one control tick of wall-clock time,
    /// sentences are read while the robot goes on, and (with --mode realtime) language results
    /// apply when they arrive. For a real language model; slow by design.
    #[arg(long)]
    pub paced: bool,
    #[command(flatten)]
    pub harness: super::HarnessArgs,
}

pub async fn run(args: Args) -> anyhow::Result<()> {
    let super::Harness { scenario, navigator: mut cfg, parser, calls, .. } = args.harness.setup().await?;
    args.harness.models.load_into(&[args.method], &mut cfg)?;
    let mut nav = navigator::build(args.method, &cfg)?;
    for (flag, dir) in [("--render", &args.render), ("--record", &args.record)] {
        if let Some(dir) = dir {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("creating {flag} directory {}", dir.display()))?;
        }
    }
    let bar = ProgressBar::new(args.episodes as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} episodes ({elapsed})")?
            .progress_chars("=> "),
    );
    bar.set_message(format!("{} {}", args.method, args.task));
    let pace = args.paced.then(|| std::time::Duration::from_secs_f64(scenario.time_step));
    let plan = EvalPlan {
        scenario: &scenario,
        task: args.task,
        episodes: args.episodes,
        seed: args.seed,
        pace,
        record: args.record.is_some(),
    };
    let mut write_error = None;
    let mut report = evaluate(
        &plan,
        nav.as_mut(),
        parser.as_ref(),
        |_| bar.inc(1),
        |env, memory| {
            if let (Some(dir), Some(memory)) = (&args.record, memory) {
                let path = dir.join(format!("{}.mcap", memory.id));
                let written = crate::recording::write(&memory)
                    .map_err(|e| e.to_string())
                    .and_then(|bytes| std::fs::write(&path, bytes).map_err(|e| e.to_string()));
                if let Err(e) = written {
                    write_error.get_or_insert(format!("MCAP {}: {e}", path.display()));
                }
            }
            if let Some(dir) = &args.render {
                let path = dir.join(format!("{}_{}_seed{}.svg", args.method, args.task, env.seed()));
                let svg = if args.animate {
                    crowdsim::render::animated_svg(env)
                } else {
                    crowdsim::render::svg(env)
                };
                if let Err(e) = std::fs::write(&path, svg) {
                    write_error.get_or_insert(format!("SVG {}: {e}", path.display()));
                }
            }
        },
    )
    .await?;
    bar.finish_and_clear();
    let records = calls.records();
    report.llm_calls = crate::llm::record::summarise(records.iter().map(Into::into));
    if let Some(e) = write_error {
        anyhow::bail!("writing {e}");
    }
    print!("{}", table(&[&report]));
    for r in &report.llm_calls {
        let outcomes: Vec<String> = r.outcomes.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!(
            "llm {:<10} {:>5} calls  p50 {:>5} ms  p95 {:>5} ms  {}",
            r.role,
            r.calls,
            r.p50_ms,
            r.p95_ms,
            outcomes.join(", ")
        );
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing --json {}", path.display()))?;
    }
    Ok(())
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_else(|| "-".into())
}

/// The metrics table, one row per report.
pub fn table(reports: &[&EvalReport]) -> String {
    let mut out = String::new();
    out.push_str(&format!(
        "{:<14} {:<4} {:>4} {:>5} {:>5} {:>5} {:>5} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5}\n",
        "method",
        "task",
        "eps",
        "SR",
        "coll",
        "tout",
        "lost",
        "time",
        "path",
        "intr",
        "minsep",
        "compl",
        "jerk",
        "SS"
    ));
    for r in reports {
        let a = &r.aggregate;
        out.push_str(&format!(
            "{:<14} {:<4} {:>4} {:>5.2} {:>5.2} {:>5.2} {:>5.2} {:>6} {:>6} {:>6.3} {:>6.2} {:>6.3} {:>6.2} {:>5.1}\n",
            r.method,
            r.task.to_string(),
            r.episodes,
            a.sr,
            a.collision_rate,
            a.timeout_rate,
            a.lost_rate,
            opt(a.mean_time_s, 1),
            opt(a.path_length_m, 1),
            a.intrusion_ratio,
            a.min_separation_m,
            a.compliance,
            a.jerk,
            a.ss
        ));
    }
    out.push_str(&format!(
        "({} steps/s; SR, collision, timeout and lost are rates; time (s) and path (m) over successes; SS 0-100)\n",
        reports.iter().map(|r| format!("{:.0}", r.steps_per_s)).collect::<Vec<_>>().join(", ")
    ));
    out
}
