//! Command-line front ends. Each subcommand has its own module with `Args` (clap) and `run`; the
//! work itself lives in the library modules they call.

pub mod calls;
pub mod demo;
pub mod demos;
pub mod eval;
pub mod loadtest;
pub mod robot;
pub mod serve;
pub mod sim;
pub mod table;

use std::path::Path;

use anyhow::Context;
use crowdsim::scenario::Scenario;

use crate::control::Method;
use crate::memory::Store;
use crate::memory::demos::DemoBank;

/// `--method`: one of `Method::NAMES`, which `--help` lists.
pub(crate) fn method_parser() -> impl clap::builder::TypedValueParser<Value = Method> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(Method::NAMES)
        .map(|s| s.parse::<Method>().expect("a listed method"))
}

/// `--kinematics`: `holonomic` or `unicycle`.
pub(crate) fn kinematics_parser() -> impl clap::builder::TypedValueParser<Value = crowdsim::Drive> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(["holonomic", "unicycle"])
        .map(|s| s.parse::<crowdsim::Drive>().expect("a listed kinematics"))
}

/// Where the models and the ONNX Runtime library are (`salm eval`, `table`, `sim`, `demos`): the
/// server's model settings, declared once in `config`.
pub use crate::config::ModelArgs;

impl ModelArgs {
    /// Loads what `methods` need into `cfg`; a model that is needed and cannot load is an error that
    /// says which methods cannot run, why, and what to run.
    pub fn load_into(
        &self,
        methods: &[Method],
        cfg: &mut crate::navigator::NavigatorConfig,
    ) -> anyhow::Result<()> {
        if let Some((ruled_out, reason)) = self.runnable(methods).1.first() {
            let names: Vec<&str> = ruled_out.iter().map(|m| m.name()).collect();
            anyhow::bail!("cannot run {}: {reason}", names.join(", "));
        }
        if let Some(problem) = crate::navigator::load_models(methods, self.paths(), cfg).first() {
            anyhow::bail!("{problem}");
        }
        Ok(())
    }

    /// Which of `methods` can run with these models: the runnable ones, and for each reason a model
    /// could not load, the methods it rules out. Each model is tried once.
    pub fn runnable(&self, methods: &[Method]) -> (Vec<Method>, Vec<(Vec<Method>, String)>) {
        let mut tried: Vec<(Option<crate::control::Model>, Option<String>)> = Vec::new();
        let mut runnable = Vec::new();
        let mut ruled_out: Vec<(Vec<Method>, String)> = Vec::new();
        for &method in methods {
            let model = method.model();
            let problem = match tried.iter().find(|(m, _)| *m == model) {
                Some((_, problem)) => problem.clone(),
                None => {
                    let mut probe = crate::navigator::NavigatorConfig::default();
                    let problem = crate::navigator::load_models(&[method], self.paths(), &mut probe).pop();
                    tried.push((model, problem.clone()));
                    problem
                }
            };
            match problem {
                None => runnable.push(method),
                Some(reason) => match ruled_out.iter_mut().find(|(_, r)| *r == reason) {
                    Some((methods, _)) => methods.push(method),
                    None => ruled_out.push((vec![method], reason)),
                },
            }
        }
        (runnable, ruled_out)
    }

    pub fn paths(&self) -> crate::navigator::ModelPaths<'_> {
        crate::navigator::ModelPaths {
            rlnm: &self.rlnm_model,
            navistar: &self.navistar_model,
            cadrl: &self.cadrl_model,
            srnn: &self.srnn_model,
            library: self.ort_library.as_deref(),
            // The harness runs its episodes in process, each call answered as it comes.
            batch_wait: std::time::Duration::ZERO,
        }
    }
}

/// What the harness commands (`eval`, `table`) share: the scenario, the mode, the language backend,
/// the demonstrations and the models.
#[derive(Debug, Clone, clap::Args)]
pub struct HarnessArgs {
    /// Pedestrians in a generated crowd (the user comes on top).
    #[arg(long)]
    pub humans: Option<usize>,
    /// Scenario TOML file (default: the committed circle crossing).
    #[arg(long)]
    pub scenario: Option<std::path::PathBuf>,
    /// lockstep (the paper's setting: simulated time waits for the language blocks) or realtime.
    #[arg(long, value_enum, default_value = "lockstep")]
    pub mode: crate::control::Mode,
    /// Demonstrations for the LNM's T_H, from a database filled by `salm demos record`.
    #[arg(long)]
    pub demos: Option<std::path::PathBuf>,
    /// The robot's kinematics: holonomic or unicycle (a differential drive, driven through the
    /// twist tracking; the methods trained for a holonomic robot are refused). Default: the
    /// scenario's `[robot] kinematics`.
    #[arg(long, value_parser = kinematics_parser())]
    pub kinematics: Option<crowdsim::Drive>,
    #[command(flatten)]
    pub llm: crate::llm::config::LlmArgs,
    #[command(flatten)]
    pub models: ModelArgs,
}

/// A harness ready to run: the scenario, the navigator settings and the guidance parser.
pub struct Harness {
    pub scenario: Scenario,
    pub navigator: crate::navigator::NavigatorConfig,
    pub parser: std::sync::Arc<dyn crate::guidance::GuidanceParser>,
    pub llm: &'static str,
    /// Every LLM call the run's blocks make (none offline).
    pub calls: std::sync::Arc<crate::llm::MemorySink>,
}

impl HarnessArgs {
    /// Everything but the models, which `ModelArgs::load_into` adds for the methods to run; without
    /// `--scenario`, the committed circle crossing.
    pub async fn setup(&self) -> anyhow::Result<Harness> {
        self.setup_in(Scenario::default_circle()).await
    }

    /// `setup` with `default` as the scenario when `--scenario` names none.
    pub async fn setup_in(&self, default: Scenario) -> anyhow::Result<Harness> {
        use crate::llm::{MemorySink, Prompts};
        use crate::navigator::LanguageBlocks;
        let mut scenario = load_scenario(self.scenario.as_deref(), self.humans, default)?;
        if let Some(kind) = self.kinematics {
            scenario = scenario.with_kinematics(kind);
        }
        let backend = self.llm.to_backend().context("language backend")?;
        let calls = std::sync::Arc::new(MemorySink::new());
        let blocks = LanguageBlocks::new(
            &backend,
            std::sync::Arc::new(Prompts::embedded()),
            calls.clone(),
            scenario.time_step,
        )?;
        let parser = blocks.parser.clone();
        let navigator = crate::navigator::NavigatorConfig {
            time_step: scenario.time_step,
            mode: self.mode,
            language: Some(blocks),
            demos: load_demos(self.demos.as_deref()).await?,
            kinematics: scenario.robot.kinematics(),
            ..crate::navigator::NavigatorConfig::default()
        };
        Ok(Harness { scenario, navigator, parser, llm: backend.name(), calls })
    }
}

/// The demonstrations in the database at `path`, for `--demos`.
pub async fn load_demos(path: Option<&Path>) -> anyhow::Result<Option<std::sync::Arc<DemoBank>>> {
    let Some(path) = path else { return Ok(None) };
    anyhow::ensure!(
        path.exists(),
        "--demos {}: no such database (fill one with `salm demos record`)",
        path.display()
    );
    let store = Store::open(path).await.with_context(|| format!("--demos {}", path.display()))?;
    let demos = store.demonstrations(u32::MAX).await?;
    store.close().await;
    Ok(Some(std::sync::Arc::new(DemoBank::new(demos))))
}

/// Logs to stderr, filtered by `RUST_LOG` (default `info`), in colour only when stderr is a terminal
/// (a log file or a pipe gets plain text).
pub fn init_tracing() {
    use std::io::IsTerminal;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

/// The scenario at `path`, or `default`; `humans` overrides the count of a generated crowd.
pub fn load_scenario(
    path: Option<&Path>,
    humans: Option<usize>,
    default: Scenario,
) -> anyhow::Result<Scenario> {
    let mut scenario = match path {
        Some(p) => Scenario::load(p).with_context(|| format!("loading scenario {}", p.display()))?,
        None => default,
    };
    if scenario.name.is_none() {
        // Reports name their scenario: a file without a `name` is known by its file name.
        scenario.name = path.and_then(|p| p.file_stem()).map(|s| s.to_string_lossy().into_owned());
    }
    match humans {
        Some(n) if !scenario.is_generated() => {
            anyhow::bail!("--humans {n}: the scenario lists its humans explicitly; edit the file instead")
        }
        Some(n) if n > 256 => anyhow::bail!("--humans {n}: at most 256 humans"),
        Some(n) => Ok(scenario.with_humans(n)),
        None => Ok(scenario),
    }
}
