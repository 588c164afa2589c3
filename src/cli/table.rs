//! `salm table`: the paper's Table 1 — every method it can run, on P2P and HF with the same seeds, in
//! the paper's setting (`scenarios/navistar.toml`) unless `--scenario` names another — printed as
//! Markdown and optionally written as JSON, Markdown and an SVG bar chart.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args as ClapArgs;
use crowdsim::Task;
use indicatif::{ProgressBar, ProgressStyle};

use crate::control::Method;
use crate::eval::table::{PAPER, Row, Table};
use crate::eval::{EvalPlan, evaluate};
use crate::navigator;

#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Episodes per method and task; episode i uses seed `seed + i`.
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Seed of the first episode (scene, crowd and sentences).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Methods to run, comma-separated (default: every paper row this build has, in the paper's order).
    #[arg(long, value_delimiter = ',', value_parser = super::method_parser())]
    pub methods: Option<Vec<Method>>,
    /// Write the table as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the table as Markdown here (what is printed).
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// SVG bar chart of the average SR and SS, ours beside the paper's.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub harness: super::HarnessArgs,
}

pub async fn run(args: Args) -> anyhow::Result<()> {
    let super::Harness { scenario, navigator: mut cfg, parser, llm, .. } =
        args.harness.setup_in(crowdsim::scenario::Scenario::navistar()).await?;
    let kind = cfg.kinematics.kind;
    let methods: Vec<Method> = match &args.methods {
        Some(m) => m.clone(),
        // Every paper row, in the paper's order; rows whose model cannot load, or that cannot drive
        // this robot, are reported, not fatal.
        None => {
            let wanted: Vec<Method> = PAPER
                .iter()
                .map(|r| r.method)
                .filter(|m| match m.drives(kind) {
                    Ok(()) => true,
                    Err(reason) => {
                        eprintln!("table: not running {m}: {reason}");
                        false
                    }
                })
                .collect();
            let (runnable, ruled_out) = args.harness.models.runnable(&wanted);
            for (methods, reason) in ruled_out {
                let names: Vec<&str> = methods.iter().map(|m| m.name()).collect();
                eprintln!("table: not running {}: {reason}", names.join(", "));
            }
            runnable
        }
    };
    args.harness.models.load_into(&methods, &mut cfg)?;
    let bar = ProgressBar::new((methods.len() * 2 * args.episodes) as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:>16} [{bar:30}] {pos}/{len} episodes ({elapsed})")?
            .progress_chars("=> "),
    );
    let mut rows = Vec::new();
    for method in &methods {
        let mut reports = Vec::new();
        for task in [Task::P2p, Task::Hf] {
            bar.set_message(format!("{method} {task}"));
            let mut nav = navigator::build(*method, &cfg)?;
            let plan = EvalPlan {
                scenario: &scenario,
                task,
                episodes: args.episodes,
                seed: args.seed,
                pace: None,
                record: false,
            };
            reports.push(evaluate(&plan, nav.as_mut(), parser.as_ref(), |_| bar.inc(1), |_, _| {}).await?);
        }
        rows.push(Row::new(&reports[0], &reports[1]));
    }
    bar.finish_and_clear();
    let not_run = PAPER.iter().filter(|r| !methods.contains(&r.method)).map(|r| r.method).collect();
    let table = Table {
        scenario: scenario.name.clone().unwrap_or_else(|| "unnamed".into()),
        episodes: args.episodes,
        seed: args.seed,
        llm: llm.into(),
        mode: args.harness.mode.as_str().into(),
        kinematics: kind,
        rows,
        not_run,
    };
    let markdown = table.markdown();
    print!("{markdown}");
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&table)? + "\n")
            .with_context(|| format!("writing --json {}", p.display()))?;
    }
    if let Some(p) = &args.markdown {
        std::fs::write(p, &markdown).with_context(|| format!("writing --markdown {}", p.display()))?;
    }
    if let Some(p) = &args.plot {
        std::fs::write(p, table.svg()).with_context(|| format!("writing --plot {}", p.display()))?;
    }
    Ok(())
}
