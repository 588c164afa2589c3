//! A scripted OpenAI-compatible chat-completions server on 127.0.0.1:0 for the openai-backend
//! tests: real HTTP, replies chosen by a script (status, headers, body, delay), every request kept
//! with its headers, body and arrival time.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{HeaderMap, Response};
use axum::routing::post;
use serde_json::{Value, json};
use tokio::time::Instant;

#[derive(Debug, Clone)]
pub struct Reply {
    pub status: u16,
    pub headers: Vec<(&'static str, String)>,
    pub body: String,
    pub delay: Duration,
}

impl Reply {
    /// A 200 chat completion whose message content is `content`.
    pub fn content(content: &str) -> Self {
        Self::completion(json!({
            "id": "chatcmpl-test",
            "object": "chat.completion",
            "model": "scripted",
            "choices": [{"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 120, "completion_tokens": 12, "total_tokens": 132},
        }))
    }

    /// A 200 whose body is `body` as given.
    pub fn completion(body: Value) -> Self {
        Self { status: 200, headers: vec![], body: body.to_string(), delay: Duration::ZERO }
    }

    pub fn status(status: u16, body: Value) -> Self {
        Self { status, headers: vec![], body: body.to_string(), delay: Duration::ZERO }
    }

    pub fn header(mut self, name: &'static str, value: &str) -> Self {
        self.headers.push((name, value.to_string()));
        self
    }

    pub fn after(mut self, delay: Duration) -> Self {
        self.delay = delay;
        self
    }
}

#[derive(Debug, Clone)]
pub struct Received {
    pub headers: HeaderMap,
    pub body: Value,
    pub at: Instant,
}

impl Received {
    pub fn system(&self) -> &str {
        self.body["messages"][0]["content"].as_str().unwrap_or("")
    }
    pub fn user(&self) -> &str {
        self.body["messages"][1]["content"].as_str().unwrap_or("")
    }
}

type Script = Box<dyn Fn(&Value, usize) -> Reply + Send + Sync>;

struct Shared {
    script: Script,
    received: Mutex<Vec<Received>>,
}

pub struct ScriptedLlm {
    pub base_url: String,
    shared: Arc<Shared>,
}

impl ScriptedLlm {
    /// Replies in order; past the end, a 500 saying the script ran out.
    pub async fn start(replies: Vec<Reply>) -> Self {
        Self::start_fn(move |_, n| {
            replies
                .get(n)
                .cloned()
                .unwrap_or_else(|| Reply::status(500, json!({"error": {"message": "script exhausted"}})))
        })
        .await
    }

    /// Replies chosen by `script(request body, request index)`.
    pub async fn start_fn(script: impl Fn(&Value, usize) -> Reply + Send + Sync + 'static) -> Self {
        let shared = Arc::new(Shared { script: Box::new(script), received: Mutex::new(vec![]) });
        let app = axum::Router::new().route("/v1/chat/completions", post(handle)).with_state(shared.clone());
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        tokio::spawn(async move {
            let _ = axum::serve(listener, app).await;
        });
        Self { base_url: format!("http://{addr}/v1"), shared }
    }

    pub fn received(&self) -> Vec<Received> {
        self.shared.received.lock().unwrap().clone()
    }
}

async fn handle(State(shared): State<Arc<Shared>>, headers: HeaderMap, body: Bytes) -> Response<Body> {
    let json: Value = serde_json::from_slice(&body).unwrap_or(Value::Null);
    let n = {
        let mut r = shared.received.lock().unwrap();
        r.push(Received { headers, body: json.clone(), at: Instant::now() });
        r.len() - 1
    };
    let reply = (shared.script)(&json, n);
    tokio::time::sleep(reply.delay).await;
    let mut response = Response::builder().status(reply.status).header("content-type", "application/json");
    for (k, v) in &reply.headers {
        response = response.header(*k, v.as_str());
    }
    response.body(Body::from(reply.body)).unwrap()
}

/// A port on 127.0.0.1 with nothing listening (bound, then released).
pub async fn dead_base_url() -> String {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    drop(listener);
    format!("http://{addr}/v1")
}
