//! One OpenAI-compatible chat-completions client: a system and a user message in, one JSON object
//! out, checked by the caller's parser. It owns transport concerns only: the request body
//! (`response_format` per the backend's capability, seed, model, bearer key), retries with backoff
//! (`retry`), the per-call deadline, the per-backend concurrency limit, and the `LlmCallRecord`
//! every call leaves in the `CallSink`. What the JSON means is the calling block's business.

use std::sync::Arc;
use std::time::{Duration, SystemTime};

use serde_json::{Value, json};
use tokio::sync::Semaphore;
use tokio::time::Instant;

use super::LlmError;
use super::config::{LlmConfig, LlmConfigError, StructuredOutput};
use super::record::{CallOutcome, CallRole, CallSink, LlmCallRecord, prompt_hash};
use super::{gbnf, retry};

/// A JSON schema the answer must satisfy. For strict mode every object must list all its
/// properties as required and set `additionalProperties: false`.
#[derive(Debug, Clone, PartialEq)]
pub struct JsonSchema {
    /// `[a-zA-Z0-9_-]`, up to 64 characters (OpenAI's rule for `json_schema.name`).
    pub name: &'static str,
    pub schema: Value,
}

#[derive(Debug, Clone, Copy)]
pub struct ChatRequest<'a> {
    pub role: CallRole,
    pub system: &'a str,
    pub user: &'a str,
    pub schema: &'a JsonSchema,
    /// A deadline tighter than the config's, e.g. what is left of an LFM graph's deadline.
    pub deadline: Option<Instant>,
}

/// On a local preset a free-text field of an answer (a rationale, `understood`) holds at most this
/// many characters, so the answer fits its token budget (`BackendPreset::token_budget`); the
/// server's grammar enforces it (`maxLength`).
pub const LOCAL_TEXT_CHARS: u64 = 40;

/// `schema` with `maxLength: LOCAL_TEXT_CHARS` on every string property that has no `enum` and no
/// `maxLength` of its own.
fn bounded_text(schema: &Value) -> Value {
    let mut out = schema.clone();
    if let Some(props) = out.get_mut("properties").and_then(Value::as_object_mut) {
        for prop in props.values_mut() {
            let free_text = prop.get("type") == Some(&json!("string")) && prop.get("enum").is_none();
            if free_text && prop.get("maxLength").is_none() {
                prop["maxLength"] = json!(LOCAL_TEXT_CHARS);
            }
        }
    }
    out
}

/// A parsed answer and the facts about the call that produced it.
#[derive(Debug, Clone, PartialEq)]
pub struct LlmReply<T> {
    pub value: T,
    /// The message content as the model wrote it.
    pub raw: String,
    pub latency_ms: u64,
    pub attempts: u32,
    pub prompt_tokens: Option<u32>,
    pub completion_tokens: Option<u32>,
}

/// Shared by every block and episode on one backend (clone the `Arc`): the concurrency limit is
/// the client's.
pub struct LlmClient {
    config: LlmConfig,
    http: reqwest::Client,
    slots: Semaphore,
    sink: Arc<dyn CallSink>,
}

struct Completion {
    content: String,
    prompt_tokens: Option<u32>,
    completion_tokens: Option<u32>,
}

impl LlmClient {
    pub fn new(config: LlmConfig, sink: Arc<dyn CallSink>) -> Result<Self, LlmConfigError> {
        let http = reqwest::Client::builder()
            .user_agent(concat!("salm/", env!("CARGO_PKG_VERSION")))
            .connect_timeout(Duration::from_secs(5))
            .build()
            .map_err(|e| LlmConfigError::Client(e.to_string()))?;
        let slots = Semaphore::new(config.max_concurrency.max(1));
        Ok(Self { config, http, slots, sink })
    }

    pub fn config(&self) -> &LlmConfig {
        &self.config
    }

    /// `openai:<model>`, as shown in traces.
    pub fn label(&self) -> String {
        format!("openai:{}", self.config.model)
    }

    /// One chat completion whose content must be a JSON object accepted by `parse` (which returns
    /// the reason when it is not). Records the call, whatever its outcome.
    pub async fn call<T>(
        &self,
        req: ChatRequest<'_>,
        parse: impl FnOnce(&Value) -> Result<T, String>,
    ) -> Result<LlmReply<T>, LlmError> {
        let started = Instant::now();
        let started_wall = SystemTime::now();
        let own_deadline = started + self.config.deadline;
        let deadline = req.deadline.map_or(own_deadline, |d| d.min(own_deadline));
        let system = self.system_message(&req);
        let body = self.request_body(&system, req.user, req.schema, req.role);

        let mut attempts = 0u32;
        let sent = tokio::time::timeout_at(deadline, self.send_with_retries(&body, deadline, &mut attempts))
            .await
            .unwrap_or_else(|_| {
                Err(LlmError::Deadline {
                    deadline_ms: deadline.saturating_duration_since(started).as_millis() as u64,
                    attempts,
                })
            });
        let (tokens, result) = match sent {
            Ok(c) => {
                let tokens = (c.prompt_tokens, c.completion_tokens);
                let parsed = parse_content(&c.content).and_then(|v| parse(&v).map_err(LlmError::Invalid));
                (tokens, parsed.map(|value| (value, c.content)))
            }
            Err(e) => ((None, None), Err(e)),
        };
        let latency_ms = started.elapsed().as_millis() as u64;
        self.sink.record(LlmCallRecord {
            role: req.role,
            model: self.config.model.clone(),
            started_at_ms: started_wall
                .duration_since(SystemTime::UNIX_EPOCH)
                .map_or(0, |d| d.as_millis() as u64),
            latency_ms,
            attempts,
            prompt_tokens: tokens.0,
            completion_tokens: tokens.1,
            outcome: result.as_ref().map_or_else(LlmError::outcome, |_| CallOutcome::Ok),
            error: result.as_ref().err().map(|e| e.to_string()),
            prompt_hash: prompt_hash(&system, req.user),
        });
        tracing::debug!(
            role = req.role.as_str(),
            model = %self.config.model,
            attempts,
            latency_ms,
            ok = result.is_ok(),
            "llm call"
        );
        let (value, raw) = result?;
        Ok(LlmReply {
            value,
            raw,
            latency_ms,
            attempts,
            prompt_tokens: tokens.0,
            completion_tokens: tokens.1,
        })
    }

    /// In JSON-object mode the backend does not see the schema, so the system message carries it.
    fn system_message(&self, req: &ChatRequest<'_>) -> String {
        match self.config.capability {
            StructuredOutput::JsonSchema | StructuredOutput::Grammar => req.system.to_string(),
            StructuredOutput::JsonObject => format!(
                "{}\n\nAnswer with exactly one JSON object that satisfies this JSON schema, and nothing else:\n{}",
                req.system, req.schema.schema
            ),
        }
    }

    fn request_body(&self, system: &str, user: &str, schema: &JsonSchema, role: CallRole) -> Value {
        let max_tokens = self
            .config
            .preset
            .token_budget(role)
            .map_or(self.config.max_tokens, |budget| budget.min(self.config.max_tokens));
        let local = self.config.preset.is_local();
        let shape = if local { bounded_text(&schema.schema) } else { schema.schema.clone() };
        let grammar = match self.config.capability {
            StructuredOutput::Grammar => gbnf::for_schema(&shape),
            _ => None,
        };
        let response_format = match self.config.capability {
            StructuredOutput::JsonSchema | StructuredOutput::Grammar => json!({
                "type": "json_schema",
                "json_schema": {"name": schema.name, "strict": true, "schema": shape},
            }),
            StructuredOutput::JsonObject => json!({"type": "json_object"}),
        };
        let mut body = json!({
            "model": self.config.model,
            "messages": [
                {"role": "system", "content": system},
                {"role": "user", "content": user},
            ],
            "temperature": self.config.temperature,
            "max_tokens": max_tokens,
            "response_format": response_format,
            "stream": false,
        });
        if let Some(seed) = self.config.seed {
            body["seed"] = json!(seed);
        }
        if let Some(grammar) = grammar {
            // llama.cpp takes the grammar in place of the response format.
            if let Some(obj) = body.as_object_mut() {
                obj.remove("response_format");
            }
            body["grammar"] = json!(grammar);
        }
        body
    }

    async fn send_with_retries(
        &self,
        body: &Value,
        deadline: Instant,
        attempts: &mut u32,
    ) -> Result<Completion, LlmError> {
        // A closed semaphore cannot happen (it is never closed); treat it as a protocol fault.
        let _slot = self
            .slots
            .acquire()
            .await
            .map_err(|_| LlmError::Protocol("concurrency limiter closed".into()))?;
        let url = self.config.chat_url();
        let mut retries = 0u32;
        loop {
            *attempts += 1;
            let mut request = self.http.post(&url).json(body);
            if let Some(key) = &self.config.api_key {
                request = request.bearer_auth(key);
            }
            let (error, headers) = match request.send().await {
                Err(e) => (LlmError::Connection { message: without_url(&e), attempts: *attempts }, None),
                Ok(response) => {
                    let status = response.status().as_u16();
                    let headers = response.headers().clone();
                    let text = match response.text().await {
                        Ok(t) => t,
                        Err(e) => {
                            let err = LlmError::Connection { message: without_url(&e), attempts: *attempts };
                            if !self.wait_for_retry(&mut retries, None, deadline).await {
                                return Err(err);
                            }
                            continue;
                        }
                    };
                    if (200..300).contains(&status) {
                        return completion_from_body(&text);
                    }
                    let json: Value = serde_json::from_str(&text).unwrap_or(Value::Null);
                    let message = json["error"]["message"]
                        .as_str()
                        .map(str::to_string)
                        .unwrap_or_else(|| text.chars().take(300).collect());
                    if status == 429 && retry::is_insufficient_quota(&json) {
                        return Err(LlmError::InsufficientQuota { message });
                    }
                    let err = LlmError::Http { status, message, attempts: *attempts };
                    if !retry::should_retry(status, &headers) {
                        return Err(err);
                    }
                    (err, Some(headers))
                }
            };
            if !self.wait_for_retry(&mut retries, headers.as_ref(), deadline).await {
                return Err(error);
            }
        }
    }

    /// Sleeps before the next attempt and returns true, or returns false when no retry is left or
    /// the wait would end past the deadline (then the last error is the answer, not a timeout).
    async fn wait_for_retry(
        &self,
        retries: &mut u32,
        headers: Option<&reqwest::header::HeaderMap>,
        deadline: Instant,
    ) -> bool {
        if *retries >= self.config.max_retries {
            return false;
        }
        let delay = retry::retry_delay(*retries, headers, rand::random::<f64>());
        if Instant::now() + delay >= deadline {
            return false;
        }
        tokio::time::sleep(delay).await;
        *retries += 1;
        true
    }
}

/// reqwest's messages embed the URL; the URL is harmless but noisy, and a user could put a key in
/// it, so only the error's kind and source go into records.
fn without_url(e: &reqwest::Error) -> String {
    let kind = if e.is_connect() {
        "connect"
    } else if e.is_timeout() {
        "timeout"
    } else if e.is_body() || e.is_decode() {
        "body"
    } else {
        "request"
    };
    let mut source = std::error::Error::source(e);
    let mut detail = String::new();
    while let Some(s) = source {
        detail = s.to_string();
        source = s.source();
    }
    if detail.is_empty() { kind.to_string() } else { format!("{kind}: {detail}") }
}

fn completion_from_body(text: &str) -> Result<Completion, LlmError> {
    let v: Value =
        serde_json::from_str(text).map_err(|e| LlmError::Protocol(format!("body is not JSON ({e})")))?;
    let choice =
        v["choices"].get(0).ok_or_else(|| LlmError::Protocol("no choices in the completion".into()))?;
    let message = &choice["message"];
    if let Some(refusal) = message["refusal"].as_str().filter(|r| !r.trim().is_empty()) {
        return Err(LlmError::Refused(refusal.chars().take(300).collect()));
    }
    match choice["finish_reason"].as_str() {
        Some("length") => return Err(LlmError::Truncated),
        Some("content_filter") => return Err(LlmError::Refused("content filter".into())),
        _ => {}
    }
    let content = message["content"]
        .as_str()
        .ok_or_else(|| LlmError::Protocol("the message has no text content".into()))?
        .to_string();
    let tokens = |k: &str| v["usage"][k].as_u64().map(|n| n.min(u32::MAX as u64) as u32);
    Ok(Completion {
        content,
        prompt_tokens: tokens("prompt_tokens"),
        completion_tokens: tokens("completion_tokens"),
    })
}

/// The content as one JSON object. A single Markdown code fence around it is tolerated (models
/// in JSON-object mode on some servers add one); anything else that is not an object is refused.
fn parse_content(content: &str) -> Result<Value, LlmError> {
    let trimmed = content.trim();
    let unfenced = trimmed
        .strip_prefix("```json")
        .or_else(|| trimmed.strip_prefix("```"))
        .and_then(|s| s.strip_suffix("```"))
        .unwrap_or(trimmed)
        .trim();
    let snippet = || unfenced.chars().take(120).collect::<String>();
    let value: Value =
        serde_json::from_str(unfenced).map_err(|e| LlmError::NotJson(format!("{e}: `{}`", snippet())))?;
    if !value.is_object() {
        return Err(LlmError::NotJson(format!("not a JSON object: `{}`", snippet())));
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn content_must_be_one_json_object() {
        assert!(parse_content("{\"vx\": 1}").is_ok());
        assert!(parse_content("```json\n{\"vx\": 1}\n```").is_ok());
        assert!(matches!(parse_content("[1, 2]"), Err(LlmError::NotJson(_))));
        assert!(matches!(parse_content("{\"vx\": NaN}"), Err(LlmError::NotJson(_))));
        assert!(matches!(parse_content("Sure! {\"vx\": 1}"), Err(LlmError::NotJson(_))));
    }

    #[test]
    fn refusals_and_truncation_are_typed() {
        let refused =
            r#"{"choices":[{"message":{"content":null,"refusal":"I can't"},"finish_reason":"stop"}]}"#;
        assert!(matches!(completion_from_body(refused), Err(LlmError::Refused(_))));
        let cut = r#"{"choices":[{"message":{"content":"{\"vx\":"},"finish_reason":"length"}]}"#;
        assert_eq!(completion_from_body(cut).err(), Some(LlmError::Truncated));
        assert!(matches!(completion_from_body("{}"), Err(LlmError::Protocol(_))));
    }

    #[test]
    fn a_local_preset_bounds_free_text_and_takes_the_role_budget() {
        use crate::llm::config::BackendPreset;
        let schema = JsonSchema {
            name: "s",
            schema: json!({"type": "object", "properties": {
                "score": {"type": "number"},
                "rationale": {"type": "string"},
                "norm": {"type": "string", "enum": ["a", "b"]},
            }, "required": ["score", "rationale", "norm"]}),
        };
        let body = |preset| {
            let client =
                LlmClient::new(LlmConfig::for_preset(preset, "m"), Arc::new(super::super::NoopSink)).unwrap();
            client.request_body("sys", "user", &schema, CallRole::Lnm)
        };
        let local = body(BackendPreset::Llamacpp);
        assert!(local.get("response_format").is_none(), "llama.cpp gets a grammar instead");
        assert_eq!(local["max_tokens"], 40);
        assert!(local["grammar"].as_str().is_some_and(|g| g.contains("char{0,40}")), "{local}");
        let ollama = body(BackendPreset::Ollama);
        let props = &ollama["response_format"]["json_schema"]["schema"]["properties"];
        assert_eq!(props["rationale"]["maxLength"], LOCAL_TEXT_CHARS);
        assert!(ollama.get("grammar").is_none());
        let hosted = body(BackendPreset::Vllm);
        assert!(
            hosted["response_format"]["json_schema"]["schema"]["properties"]["rationale"]
                .get("maxLength")
                .is_none()
        );
        assert_eq!(hosted["max_tokens"], 512);
    }
}
