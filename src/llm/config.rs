//! Which language backend the blocks use, and how to reach it.
//!
//! `LlmArgs` is the command-line and environment surface (`--llm offline|openai`, `--llm-base-url`,
//! `--llm-model`, `SALM_LLM*`); `LlmArgs::to_backend` turns it into an `LlmBackend`, either the
//! deterministic offline reasoners or an `LlmConfig` for one OpenAI-compatible endpoint. The API key
//! lives only in `LlmConfig::api_key`, whose `Debug` prints `<redacted>`, so no log line can leak it.

use std::fmt;
use std::time::Duration;

use super::record::CallRole;

/// How a backend can be told to answer in JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum StructuredOutput {
    /// `response_format: {type: json_schema, json_schema: {strict: true, schema}}`: decoding is
    /// constrained to the schema.
    JsonSchema,
    /// `response_format: {type: json_object}`: any JSON object; the schema goes into the prompt and
    /// the answer is checked afterwards.
    JsonObject,
    /// llama.cpp's `grammar` (GBNF) built from the schema (`llm::gbnf`): the same JSON with no
    /// whitespace and at most two decimals per number, so a small model writes fewer tokens. A
    /// schema outside the grammar's subset is sent as `json_schema`.
    Grammar,
}

/// Known OpenAI-compatible servers, for their default URL and structured-output capability.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendPreset {
    /// api.openai.com (and gateways that mirror it): strict json_schema.
    Openai,
    /// Ollama's `/v1` (0.5 and later honour json_schema through its grammar sampler).
    Ollama,
    /// vLLM's OpenAI server (guided decoding accepts json_schema).
    Vllm,
    /// llama.cpp `llama-server`: compact-JSON grammars (`StructuredOutput::Grammar`).
    Llamacpp,
    /// LM Studio's server, which refuses `json_object` and accepts only `json_schema`.
    Lmstudio,
    /// Anything else: `json_object`, the mode most compatible servers accept.
    Generic,
}

impl BackendPreset {
    pub fn default_base_url(self) -> &'static str {
        match self {
            BackendPreset::Openai => "https://api.openai.com/v1",
            BackendPreset::Ollama => "http://127.0.0.1:11434/v1",
            BackendPreset::Vllm => "http://127.0.0.1:8000/v1",
            BackendPreset::Llamacpp => "http://127.0.0.1:8080/v1",
            BackendPreset::Lmstudio => "http://127.0.0.1:1234/v1",
            BackendPreset::Generic => "http://127.0.0.1:8000/v1",
        }
    }

    pub fn capability(self) -> StructuredOutput {
        match self {
            BackendPreset::Generic => StructuredOutput::JsonObject,
            BackendPreset::Llamacpp => StructuredOutput::Grammar,
            _ => StructuredOutput::JsonSchema,
        }
    }

    /// The preset a base URL most likely belongs to, from its host and the servers' default ports.
    /// A guess only; `--llm-preset` overrides it.
    pub fn detect(base_url: &str) -> BackendPreset {
        let lower = base_url.to_ascii_lowercase();
        let authority = lower.split("://").nth(1).unwrap_or(&lower).split('/').next().unwrap_or("");
        if authority.ends_with("openai.com") {
            return BackendPreset::Openai;
        }
        match authority.rsplit_once(':').map(|(_, port)| port) {
            Some("11434") => BackendPreset::Ollama,
            Some("1234") => BackendPreset::Lmstudio,
            Some("8080") => BackendPreset::Llamacpp,
            Some("8000") => BackendPreset::Vllm,
            _ => BackendPreset::Generic,
        }
    }

    /// Whether the preset is a server that usually runs a model on the same machine (llama.cpp,
    /// Ollama, LM Studio), often a small one on a CPU: such a model reads a prompt at about a
    /// hundred tokens a second and writes a few dozen, so its calls get tight token budgets.
    pub fn is_local(self) -> bool {
        matches!(self, BackendPreset::Llamacpp | BackendPreset::Ollama | BackendPreset::Lmstudio)
    }

    /// The completion token budget of a call by `role` on this preset, below `--llm-max-tokens`:
    /// what each block's answer needs (a velocity is about 15 tokens, a score with its one-line
    /// rationale about 40, a guidance patch about 90). `None`: `--llm-max-tokens` alone.
    pub fn token_budget(self, role: CallRole) -> Option<u32> {
        if !self.is_local() {
            return None;
        }
        Some(match role {
            CallRole::Guidance => 160,
            CallRole::Lnm => 40,
            CallRole::LfmScore | CallRole::LfmRefine => 64,
        })
    }

    pub fn as_str(self) -> &'static str {
        match self {
            BackendPreset::Openai => "openai",
            BackendPreset::Ollama => "ollama",
            BackendPreset::Vllm => "vllm",
            BackendPreset::Llamacpp => "llamacpp",
            BackendPreset::Lmstudio => "lmstudio",
            BackendPreset::Generic => "generic",
        }
    }
}

/// One OpenAI-compatible endpoint and how to call it.
#[derive(Clone, PartialEq)]
pub struct LlmConfig {
    /// Up to and including the API version, e.g. `http://127.0.0.1:11434/v1`.
    pub base_url: String,
    pub model: String,
    /// Sent as `Authorization: Bearer`; never logged.
    pub api_key: Option<String>,
    pub temperature: f64,
    /// Sent as `seed` so backends that support it answer reproducibly.
    pub seed: Option<u64>,
    /// Per-call deadline covering the queue for a slot, every attempt and every backoff.
    pub deadline: Duration,
    pub max_tokens: u32,
    /// The server kind: its structured-output default and its per-role token budgets.
    pub preset: BackendPreset,
    pub capability: StructuredOutput,
    /// Calls in flight to this backend at once, all blocks and episodes together.
    pub max_concurrency: usize,
    /// Retries after the first attempt (OpenAI's SDKs default to 2).
    pub max_retries: u32,
}

impl fmt::Debug for LlmConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LlmConfig")
            .field("base_url", &self.base_url)
            .field("model", &self.model)
            .field("api_key", &self.api_key.as_ref().map(|_| "<redacted>"))
            .field("temperature", &self.temperature)
            .field("seed", &self.seed)
            .field("deadline", &self.deadline)
            .field("max_tokens", &self.max_tokens)
            .field("preset", &self.preset)
            .field("capability", &self.capability)
            .field("max_concurrency", &self.max_concurrency)
            .field("max_retries", &self.max_retries)
            .finish()
    }
}

impl LlmConfig {
    /// A config for `model` at `preset`'s default URL with the defaults of `LlmArgs`.
    pub fn for_preset(preset: BackendPreset, model: impl Into<String>) -> Self {
        Self {
            base_url: preset.default_base_url().to_string(),
            model: model.into(),
            api_key: None,
            temperature: 0.0,
            seed: Some(0),
            deadline: Duration::from_millis(4000),
            max_tokens: 512,
            preset,
            capability: preset.capability(),
            max_concurrency: 4,
            max_retries: 2,
        }
    }

    /// `{base_url}/chat/completions`, tolerant of a trailing slash.
    pub fn chat_url(&self) -> String {
        format!("{}/chat/completions", self.base_url.trim_end_matches('/'))
    }
}

/// What the language blocks run on.
#[derive(Debug, Clone, PartialEq)]
pub enum LlmBackend {
    /// The deterministic offline reasoners (grammar parser, sampling planner, numeric GoT).
    Offline,
    OpenAi(LlmConfig),
}

impl LlmBackend {
    pub fn name(&self) -> &'static str {
        match self {
            LlmBackend::Offline => "offline",
            LlmBackend::OpenAi(_) => "openai",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LlmChoice {
    Offline,
    Openai,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LlmConfigError {
    #[error("--llm openai needs a model: pass --llm-model or set SALM_LLM_MODEL")]
    MissingModel,
    #[error("{0} needs an API key: set SALM_LLM_API_KEY")]
    MissingApiKey(String),
    #[error("--llm-base-url `{0}` is not an http(s) URL")]
    BadBaseUrl(String),
    #[error("cannot build the HTTP client: {0}")]
    Client(String),
    #[error("{name} = {value} is out of range ({expected})")]
    OutOfRange { name: &'static str, value: String, expected: &'static str },
}

/// The language-backend flags shared by `salm serve` and `salm eval` (`#[command(flatten)]`).
#[derive(Debug, Clone, clap::Args)]
pub struct LlmArgs {
    /// Language backend for the guidance parser, LNM and LFM.
    #[arg(long = "llm", env = "SALM_LLM", value_enum, default_value = "offline")]
    pub llm: LlmChoice,
    /// OpenAI-compatible base URL up to the version, e.g. http://127.0.0.1:11434/v1 (Ollama).
    #[arg(long = "llm-base-url", env = "SALM_LLM_BASE_URL")]
    pub base_url: Option<String>,
    /// Model name as the backend knows it.
    #[arg(long = "llm-model", env = "SALM_LLM_MODEL")]
    pub model: Option<String>,
    /// API key, sent as `Authorization: Bearer`. Prefer the environment: a flag shows in `ps`.
    #[arg(long = "llm-api-key", env = "SALM_LLM_API_KEY", hide_env_values = true)]
    pub api_key: Option<String>,
    /// Which server the URL points at (structured-output capability); guessed from the URL if unset.
    #[arg(long = "llm-preset", env = "SALM_LLM_PRESET", value_enum)]
    pub preset: Option<BackendPreset>,
    /// Override the preset's structured-output mode.
    #[arg(long = "llm-structured", env = "SALM_LLM_STRUCTURED", value_enum)]
    pub structured: Option<StructuredOutput>,
    /// Sampling temperature.
    #[arg(long = "llm-temperature", default_value_t = 0.0)]
    pub temperature: f64,
    /// Sampling seed sent with every call, for backends that honour it.
    #[arg(id = "llm_seed", long = "llm-seed", default_value_t = 0)]
    pub seed: u64,
    /// Per-call deadline in milliseconds (queueing, retries and backoff included).
    #[arg(long = "llm-deadline-ms", default_value_t = 4000)]
    pub deadline_ms: u64,
    /// Completion token limit per call.
    #[arg(long = "llm-max-tokens", default_value_t = 512)]
    pub max_tokens: u32,
    /// Calls in flight to the backend at once.
    #[arg(long = "llm-max-concurrency", default_value_t = 4)]
    pub max_concurrency: usize,
    /// Retries after the first attempt on 408/409/429/5xx and connection errors.
    #[arg(long = "llm-max-retries", default_value_t = 2)]
    pub max_retries: u32,
}

impl LlmArgs {
    pub fn to_backend(&self) -> Result<LlmBackend, LlmConfigError> {
        if self.llm == LlmChoice::Offline {
            return Ok(LlmBackend::Offline);
        }
        let preset = self
            .preset
            .or_else(|| self.base_url.as_deref().map(BackendPreset::detect))
            .unwrap_or(BackendPreset::Openai);
        let base_url = self.base_url.clone().unwrap_or_else(|| preset.default_base_url().to_string());
        if !(base_url.starts_with("http://") || base_url.starts_with("https://")) {
            return Err(LlmConfigError::BadBaseUrl(base_url));
        }
        let model =
            self.model.clone().filter(|m| !m.trim().is_empty()).ok_or(LlmConfigError::MissingModel)?;
        let api_key = self.api_key.clone().filter(|k| !k.is_empty());
        if preset == BackendPreset::Openai && api_key.is_none() {
            return Err(LlmConfigError::MissingApiKey(base_url));
        }
        if !(self.temperature.is_finite() && (0.0..=2.0).contains(&self.temperature)) {
            return Err(LlmConfigError::OutOfRange {
                name: "--llm-temperature",
                value: self.temperature.to_string(),
                expected: "0 to 2",
            });
        }
        if self.deadline_ms == 0 {
            return Err(LlmConfigError::OutOfRange {
                name: "--llm-deadline-ms",
                value: "0".into(),
                expected: "at least 1",
            });
        }
        if self.max_concurrency == 0 || self.max_tokens == 0 {
            return Err(LlmConfigError::OutOfRange {
                name: "--llm-max-concurrency / --llm-max-tokens",
                value: "0".into(),
                expected: "at least 1",
            });
        }
        Ok(LlmBackend::OpenAi(LlmConfig {
            base_url,
            model,
            api_key,
            temperature: self.temperature,
            seed: Some(self.seed),
            deadline: Duration::from_millis(self.deadline_ms),
            max_tokens: self.max_tokens,
            preset,
            capability: self.structured.unwrap_or(preset.capability()),
            max_concurrency: self.max_concurrency,
            max_retries: self.max_retries,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        llm: LlmArgs,
    }

    fn parse(args: &[&str]) -> LlmArgs {
        let mut all = vec!["salm"];
        all.extend_from_slice(args);
        Cli::try_parse_from(all).unwrap().llm
    }

    #[test]
    fn offline_is_the_default() {
        // Holds unless SALM_LLM is set in the test environment.
        if std::env::var_os("SALM_LLM").is_none() {
            assert_eq!(parse(&[]).to_backend().unwrap(), LlmBackend::Offline);
        }
        assert_eq!(parse(&["--llm", "offline"]).to_backend().unwrap(), LlmBackend::Offline);
    }

    #[test]
    fn an_ollama_url_gets_json_schema_and_needs_no_key() {
        let args = parse(&[
            "--llm",
            "openai",
            "--llm-base-url",
            "http://127.0.0.1:11434/v1",
            "--llm-model",
            "qwen2.5:7b",
        ]);
        let LlmBackend::OpenAi(cfg) = args.to_backend().unwrap() else { panic!("not openai") };
        assert_eq!(cfg.capability, StructuredOutput::JsonSchema);
        assert_eq!(cfg.chat_url(), "http://127.0.0.1:11434/v1/chat/completions");
        assert_eq!(cfg.seed, Some(0));
    }

    #[test]
    fn an_unknown_server_gets_json_object_unless_told_otherwise() {
        let base = ["--llm", "openai", "--llm-base-url", "http://10.0.0.2:9999/v1/", "--llm-model", "m"];
        let LlmBackend::OpenAi(cfg) = parse(&base).to_backend().unwrap() else { panic!() };
        assert_eq!(cfg.capability, StructuredOutput::JsonObject);
        assert_eq!(cfg.chat_url(), "http://10.0.0.2:9999/v1/chat/completions");
        let mut forced = base.to_vec();
        forced.extend_from_slice(&["--llm-structured", "json-schema"]);
        let LlmBackend::OpenAi(cfg) = parse(&forced).to_backend().unwrap() else { panic!() };
        assert_eq!(cfg.capability, StructuredOutput::JsonSchema);
    }

    #[test]
    fn openai_without_a_key_or_model_is_refused() {
        let mut args = parse(&["--llm", "openai", "--llm-model", "gpt-4o-mini"]);
        args.api_key = None;
        assert!(matches!(args.to_backend(), Err(LlmConfigError::MissingApiKey(_))));
        let mut args = parse(&["--llm", "openai", "--llm-base-url", "http://127.0.0.1:8000/v1"]);
        args.model = None;
        assert_eq!(args.to_backend(), Err(LlmConfigError::MissingModel));
    }

    #[test]
    fn debug_never_shows_the_key() {
        let mut cfg = LlmConfig::for_preset(BackendPreset::Openai, "gpt-4o-mini");
        cfg.api_key = Some("sk-secret-value".into());
        let shown = format!("{cfg:?}");
        assert!(!shown.contains("sk-secret-value"), "{shown}");
        assert!(shown.contains("<redacted>"));
    }

    #[test]
    fn presets_are_detected_from_default_ports() {
        assert_eq!(BackendPreset::detect("https://api.openai.com/v1"), BackendPreset::Openai);
        assert_eq!(BackendPreset::detect("http://localhost:1234/v1"), BackendPreset::Lmstudio);
        assert_eq!(BackendPreset::detect("http://gpu-box:8080/v1"), BackendPreset::Llamacpp);
        assert_eq!(BackendPreset::detect("http://gpu-box:8000/v1"), BackendPreset::Vllm);
    }
}
