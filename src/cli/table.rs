//! `salm table`: the paper's Table 1 — every method it can run, on P2P and HF with the same seeds —
//! printed as Markdown and optionally written as JSON, Markdown and an SVG bar chart.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use clap::Args as ClapArgs;
use crowdsim::Task;
use indicatif::{ProgressBar, ProgressStyle};

use crate::config::Mode;
use crate::eval::table::{PAPER, Row, Table};
use crate::eval::{EvalPlan, evaluate};
use crate::llm::blocks::LanguageBlocks;
use crate::llm::config::LlmArgs;
use crate::llm::prompts::Prompts;
use crate::llm::record::NoopSink;
use crate::navigator::{self, NavigatorConfig};

#[derive(Debug, ClapArgs)]
pub struct Args {
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Methods to run, comma-separated (default: every paper row this build has, in the paper's order).
    #[arg(long, value_delimiter = ',')]
    pub methods: Option<Vec<String>>,
    #[arg(long)]
    pub humans: Option<usize>,
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "lockstep")]
    pub mode: Mode,
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// SVG bar chart of the average SR and SS, ours beside the paper's.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Demonstrations for the LNM's T_H, from a database filled by `salm demos record`.
    #[arg(long)]
    pub demos: Option<PathBuf>,
    #[command(flatten)]
    pub llm: LlmArgs,
    #[command(flatten)]
    pub models: super::ModelArgs,
}

pub async fn run(args: Args) -> anyhow::Result<()> {
    let scenario = super::load_scenario(args.scenario.as_deref(), args.humans)?;
    let methods: Vec<String> = match &args.methods {
        Some(m) => m.clone(),
        None => PAPER
            .iter()
            .map(|r| r.method)
            .filter(|m| navigator::METHODS.contains(m))
            .map(String::from)
            .collect(),
    };
    for m in &methods {
        anyhow::ensure!(navigator::METHODS.contains(&m.as_str()), "--methods: unknown method `{m}`");
    }
    let backend = args.llm.to_backend().context("language backend")?;
    let blocks = LanguageBlocks::new(&backend, Arc::new(Prompts::embedded()), Arc::new(NoopSink))?;
    let parser = blocks.parser.clone();
    let mut cfg = NavigatorConfig {
        time_step: scenario.time_step,
        mode: args.mode,
        language: Some(blocks),
        demos: super::load_demos(args.demos.as_deref()).await?,
        ..NavigatorConfig::default()
    };
    args.models.load_into(&methods.iter().map(String::as_str).collect::<Vec<_>>(), &mut cfg)?;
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
            let mut nav = navigator::build(method, &cfg)?;
            let plan = EvalPlan { scenario: &scenario, task, episodes: args.episodes, seed: args.seed };
            reports.push(evaluate(&plan, nav.as_mut(), parser.as_ref(), |_| bar.inc(1), |_| {}).await?);
        }
        rows.push(Row::new(&reports[0], &reports[1]));
    }
    bar.finish_and_clear();
    let not_run = PAPER
        .iter()
        .filter(|r| !methods.iter().any(|m| m == r.method))
        .map(|r| r.method.to_string())
        .collect();
    let table = Table {
        episodes: args.episodes,
        seed: args.seed,
        llm: backend.name().into(),
        mode: args.mode.as_str().into(),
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
