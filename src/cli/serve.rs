//! `salm serve`: the SALM server on embedded defaults, a TOML file, `SALM_*` variables and flags
//! (see `config::Settings` for every setting). Runs until SIGINT or SIGTERM, then shuts down
//! gracefully: WebSockets closed, episode actors stopped, steps flushed, SQLite checkpointed.

use std::path::PathBuf;

use anyhow::Context;

use crate::app::{Server, default_parsers};
use crate::config::{Settings, SettingsLayer};
use crate::llm::config::LlmArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// TOML settings file (keys as the flags below, with underscores).
    #[arg(long, env = "SALM_CONFIG")]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub settings: SettingsLayer,
    #[command(flatten)]
    pub llm: LlmArgs,
}

pub async fn run(args: Args) -> anyhow::Result<()> {
    args.start().await?.run_until_signal().await;
    Ok(())
}

impl Args {
    /// Loads the settings, starts the server and prints where it listens (`salm demo` too).
    pub async fn start(self) -> anyhow::Result<Server> {
        let settings = Settings::load(self.config.as_deref(), self.settings).context("loading settings")?;
        let backend = self.llm.to_backend().context("language backend")?;
        let server = Server::start_with_llm(&settings, default_parsers(), &backend)
            .await
            .context("starting the server")?;
        println!("salm listening on http://{} (docs at /docs)", server.addr);
        Ok(server)
    }
}
