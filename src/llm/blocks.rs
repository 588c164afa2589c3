//! `LanguageBlocks`: the guidance parser, LNM and LFM for one `LlmBackend`, built once at start
//! (or per episode when an episode overrides the backend) and shared. On `openai` the three blocks
//! share one `LlmClient`, so the backend's concurrency limit holds across them.

use std::sync::Arc;

use super::LlmClient;
use super::config::{LlmBackend, LlmConfigError};
use super::prompts::Prompts;
use super::record::CallSink;
use crate::guidance::GuidanceParser;
use crate::guidance::offline::OfflineParser;
use crate::guidance::openai::OpenAiParser;
use crate::lfm::{Lfm, OfflineLfm, OpenAiLfm};
use crate::lnm::{Lnm, OfflineLnm, OpenAiLnm};

#[derive(Clone)]
pub struct LanguageBlocks {
    pub backend: LlmBackend,
    /// The shared client on `openai`; `None` offline.
    pub client: Option<Arc<LlmClient>>,
    pub prompts: Arc<Prompts>,
    pub parser: Arc<dyn GuidanceParser>,
    pub lnm: Arc<dyn Lnm>,
    pub lfm: Arc<dyn Lfm>,
}

impl std::fmt::Debug for LanguageBlocks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LanguageBlocks").field("backend", &self.backend.name()).finish_non_exhaustive()
    }
}

impl LanguageBlocks {
    /// The LFM graph makes two LLM rounds in sequence (the two Scores together, then Refine), so
    /// its deadline is twice the per-call deadline.
    pub fn new(
        backend: &LlmBackend,
        prompts: Arc<Prompts>,
        sink: Arc<dyn CallSink>,
    ) -> Result<Self, LlmConfigError> {
        Ok(match backend {
            LlmBackend::Offline => Self {
                backend: backend.clone(),
                client: None,
                prompts,
                parser: Arc::new(OfflineParser::new()),
                lnm: Arc::new(OfflineLnm::default()),
                lfm: Arc::new(OfflineLfm::default()),
            },
            LlmBackend::OpenAi(cfg) => {
                let client = Arc::new(LlmClient::new(cfg.clone(), sink)?);
                let graph_deadline = cfg.deadline * 2;
                Self {
                    backend: backend.clone(),
                    parser: Arc::new(OpenAiParser::new(client.clone(), prompts.clone())),
                    lnm: Arc::new(OpenAiLnm::new(client.clone(), prompts.clone())),
                    lfm: Arc::new(OpenAiLfm::new(client.clone(), prompts.clone(), graph_deadline)),
                    client: Some(client),
                    prompts,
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
        let off = LanguageBlocks::new(&LlmBackend::Offline, prompts.clone(), Arc::new(NoopSink)).unwrap();
        assert_eq!(
            (off.parser.name(), off.lnm.name(), off.lfm.name()),
            ("offline", "offline planner".into(), "offline".into())
        );
        let cfg = LlmConfig::for_preset(BackendPreset::Ollama, "llama3.1");
        let on = LanguageBlocks::new(&LlmBackend::OpenAi(cfg), prompts, Arc::new(NoopSink)).unwrap();
        assert_eq!(on.parser.name(), "openai");
        assert_eq!(on.lnm.name(), "openai:llama3.1");
        assert!(on.client.is_some());
    }
}
