//! `LanguageBlocks`: the guidance parser, LNM and LFM for one `LlmBackend`, built once at start
//! (or per episode when an episode overrides the backend) and shared. On `openai` the three blocks
//! share one `LlmClient`, so the backend's concurrency limit holds across them. The offline planner
//! and both LFMs predict over the configured control tick.

use std::sync::Arc;

use crate::guidance::GuidanceParser;
use crate::guidance::grammar_first::GrammarFirst;
use crate::guidance::offline::OfflineParser;
use crate::guidance::openai::OpenAiParser;
use crate::lfm::evidence::Horizon;
use crate::lfm::{Lfm, OfflineLfm, OpenAiLfm};
use crate::llm::LlmClient;
use crate::llm::config::{LlmBackend, LlmConfigError};
use crate::llm::prompts::Prompts;
use crate::llm::record::CallSink;
use crate::lnm::{Lnm, OfflineLnm, OpenAiLnm};
use crate::s2t::S2tConfig;

#[derive(Clone)]
pub struct LanguageBlocks {
    pub backend: LlmBackend,
    /// The shared client on `openai`; `None` offline.
    pub client: Option<Arc<LlmClient>>,
    pub prompts: Arc<Prompts>,
    pub parser: Arc<dyn GuidanceParser>,
    pub lnm: Arc<dyn Lnm>,
    pub lfm: Arc<dyn Lfm>,
    /// How the LNM's prompt describes the scene; the LFM is shown the same prompt.
    pub s2t: S2tConfig,
    /// What the offline planner and the LFMs predict over: the control tick's sub-steps.
    pub horizon: Horizon,
}

impl std::fmt::Debug for LanguageBlocks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LanguageBlocks").field("backend", &self.backend.name()).finish_non_exhaustive()
    }
}

impl LanguageBlocks {
    /// The offline blocks (grammar parser, planner, numeric LFM), which need no configuration and
    /// cannot fail to build; `time_step` is the control period, seconds.
    pub fn offline(time_step: f64) -> Self {
        let horizon = Horizon::for_tick(time_step);
        Self {
            backend: LlmBackend::Offline,
            client: None,
            prompts: Arc::new(Prompts::embedded()),
            parser: Arc::new(OfflineParser::new()),
            lnm: Arc::new(OfflineLnm { horizon, ..OfflineLnm::default() }),
            lfm: Arc::new(OfflineLfm { horizon, ..OfflineLfm::default() }),
            s2t: S2tConfig::default(),
            horizon,
        }
    }

    /// The LFM graph makes two LLM rounds in sequence (the two Scores together, then Refine), so
    /// its deadline is twice the per-call deadline. `time_step` is the control period, seconds.
    pub fn new(
        backend: &LlmBackend,
        prompts: Arc<Prompts>,
        sink: Arc<dyn CallSink>,
        time_step: f64,
    ) -> Result<Self, LlmConfigError> {
        let horizon = Horizon::for_tick(time_step);
        let s2t = match backend {
            LlmBackend::OpenAi(cfg) if cfg.preset.is_local() => S2tConfig::compact(),
            _ => S2tConfig::default(),
        };
        Ok(match backend {
            LlmBackend::Offline => Self { prompts, ..Self::offline(time_step) },
            LlmBackend::OpenAi(cfg) => {
                let client = Arc::new(LlmClient::new(cfg.clone(), sink)?);
                let graph_deadline = cfg.deadline * 2;
                Self {
                    backend: backend.clone(),
                    parser: Arc::new(GrammarFirst::new(
                        Arc::new(OpenAiParser::new(client.clone(), prompts.clone())),
                        cfg.deadline,
                    )),
                    lnm: Arc::new(OpenAiLnm::new(client.clone(), prompts.clone()).with_s2t(s2t)),
                    lfm: Arc::new(
                        OpenAiLfm::new(client.clone(), prompts.clone(), graph_deadline)
                            .with_horizon(horizon)
                            .compact(cfg.preset.is_local()),
                    ),
                    client: Some(client),
                    prompts,
                    s2t,
                    horizon,
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::llm::{BackendPreset, LlmConfig, NoopSink};

    #[test]
    fn each_backend_names_its_blocks() {
        let prompts = Arc::new(Prompts::embedded());
        let off =
            LanguageBlocks::new(&LlmBackend::Offline, prompts.clone(), Arc::new(NoopSink), 0.25).unwrap();
        assert_eq!(
            (off.parser.name(), off.lnm.name(), off.lfm.name()),
            ("offline", "offline planner".into(), "offline".into())
        );
        let cfg = LlmConfig::for_preset(BackendPreset::Ollama, "llama3.1");
        let on = LanguageBlocks::new(&LlmBackend::OpenAi(cfg), prompts, Arc::new(NoopSink), 0.25).unwrap();
        assert_eq!(on.parser.name(), "openai");
        assert_eq!(on.lnm.name(), "openai:llama3.1");
        assert!(on.client.is_some());
    }

    #[test]
    fn the_offline_blocks_predict_over_the_configured_tick() {
        let blocks =
            LanguageBlocks::new(&LlmBackend::Offline, Arc::new(Prompts::embedded()), Arc::new(NoopSink), 0.1)
                .unwrap();
        assert_eq!(blocks.horizon, Horizon { dt: 0.1, steps: 30, hf_steps: 20 });
    }
}
