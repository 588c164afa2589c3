//! The `salm` command line: one subcommand per job (serve, eval, sim, robot, ...). Each subcommand
//! lives in `salm::cli::<name>` with its own `Args` and `run`; this file only dispatches.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "salm", version, about = "SALM: human-in-loop socially-aware navigation (LLM + DRL)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a method on the crowd simulator and score it (the paper's metrics and social score).
    Eval(salm::cli::eval::Args),
    /// Run a scenario and write every agent's state per step to CSV.
    Sim(salm::cli::sim::Args),
    /// Record demonstrations (the memory mechanism's initial T_H) from a method's successful episodes.
    Demos(salm::cli::demos::Args),
    /// Reproduce the paper's Table 1: every method on P2P and HF, SR and SS beside the paper's.
    Table(salm::cli::table::Args),
    /// Serve the SALM API (REST, WebSocket, OpenAPI at /openapi.json, docs at /docs).
    Serve(Box<salm::cli::serve::Args>),
    /// Drive a simulated robot through one episode against a running server.
    Robot(salm::cli::robot::Args),
    /// Stream many simulated robots to a running server on this machine and measure latency.
    Loadtest(salm::cli::loadtest::Args),
    /// Serve the API and a simulated robot, to watch and talk to in the browser console (/console).
    Demo(Box<salm::cli::demo::Args>),
    /// Summarise the stored LLM calls per role: outcomes, latency p50 / p95, tokens.
    Calls(salm::cli::calls::Args),
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    salm::cli::init_tracing();
    match Cli::parse().command {
        Command::Eval(args) => salm::cli::eval::run(args).await,
        Command::Sim(args) => salm::cli::sim::run(args).await,
        Command::Demos(args) => salm::cli::demos::run(args).await,
        Command::Table(args) => salm::cli::table::run(args).await,
        Command::Serve(args) => salm::cli::serve::run(*args).await,
        Command::Robot(args) => salm::cli::robot::run(args).await,
        Command::Loadtest(args) => salm::cli::loadtest::run(args).await,
        Command::Demo(args) => salm::cli::demo::run(*args).await,
        Command::Calls(args) => salm::cli::calls::run(args).await,
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    #[test]
    fn every_subcommand_has_unique_well_formed_arguments() {
        super::Cli::command().debug_assert();
    }

    /// Every flag of every subcommand (nested ones included), as `salm <cmd> <sub> --flag`, that has no
    /// help text.
    fn undocumented(cmd: &clap::Command, path: &str, out: &mut Vec<String>) {
        for arg in cmd.get_arguments() {
            let builtin = matches!(arg.get_id().as_str(), "help" | "version");
            if !builtin && !arg.is_positional() && arg.get_help().is_none() && arg.get_long_help().is_none() {
                out.push(format!("{path} --{}", arg.get_long().unwrap_or(arg.get_id().as_str())));
            }
        }
        for sub in cmd.get_subcommands() {
            undocumented(sub, &format!("{path} {}", sub.get_name()), out);
        }
    }

    #[test]
    fn every_flag_of_every_subcommand_has_help_text() {
        let mut missing = Vec::new();
        undocumented(&super::Cli::command(), "salm", &mut missing);
        assert!(missing.is_empty(), "flags without a doc comment:\n{}", missing.join("\n"));
    }
}
