//! `salm calls`: the stored LLM call records summarised per role (guidance, lnm, lfm_score,
//! lfm_refine): how many, how they ended, latency p50 / p95 / max and tokens, from the same
//! database `salm serve` writes. It reads only; run it beside a live server or after one stopped.

use anyhow::Context;

use crate::llm::record::{CallFacts, summarise};
use crate::memory::{DbLocation, Store};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The server's database: an SQLite file or a postgres:// URL.
    #[arg(long, default_value = "salm.db")]
    pub db: String,
    /// Only calls started in the last this many seconds (0: every stored call).
    #[arg(long, default_value_t = 0)]
    pub last_s: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub async fn run(args: Args) -> anyhow::Result<()> {
    let location: DbLocation = args.db.parse().map_err(|e| anyhow::anyhow!("--db {}: {e}", args.db))?;
    if let DbLocation::Sqlite(path) = &location {
        anyhow::ensure!(path.exists(), "--db {}: no such file", path.display());
    }
    let store = Store::connect(&location).await.context("opening the database")?;
    let since = if args.last_s == 0 { 0 } else { crate::memory::now_ms() - (args.last_s as i64) * 1000 };
    let rows = store.llm_calls_since(since).await.context("reading llm_calls")?;
    let summary = summarise(rows.iter().map(|r| CallFacts {
        role: &r.role,
        latency_ms: r.latency_ms.max(0) as u64,
        outcome: &r.outcome,
        prompt_tokens: r.prompt_tokens.map(|t| t.max(0) as u64),
        completion_tokens: r.completion_tokens.map(|t| t.max(0) as u64),
    }));
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    println!(
        "{:<11} {:>6} {:>8} {:>8} {:>8} {:>9} {:>9}  outcomes",
        "role", "calls", "p50 ms", "p95 ms", "max ms", "prompt t", "compl t"
    );
    for r in &summary {
        let mean = |m: Option<f64>| m.map_or("-".to_string(), |x| format!("{x:.0}"));
        let outcomes: Vec<String> = r.outcomes.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!(
            "{:<11} {:>6} {:>8} {:>8} {:>8} {:>9} {:>9}  {}",
            r.role,
            r.calls,
            r.p50_ms,
            r.p95_ms,
            r.max_ms,
            mean(r.mean_prompt_tokens),
            mean(r.mean_completion_tokens),
            outcomes.join(", ")
        );
    }
    if summary.is_empty() {
        println!("(no LLM calls stored{})", if args.last_s > 0 { " in that window" } else { "" });
    }
    Ok(())
}
