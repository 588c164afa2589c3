//! Shared helpers for the server's integration tests: a real `salm` server on 127.0.0.1:0 with a
//! real SQLite file in a temporary directory, an HTTP client, and a WebSocket client.
#![allow(dead_code)]

pub mod postgres;

use std::path::Path;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use salm::app::{Server, default_parsers};
use salm::config::Settings;
use salm::memory::DbLocation;
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

pub type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

pub struct TestServer {
    pub server: Server,
    pub base: String,
    pub http: reqwest::Client,
    pub dir: tempfile::TempDir,
}

pub fn settings(db: &Path) -> Settings {
    settings_on(DbLocation::Sqlite(db.to_path_buf()))
}

/// Settings for a server on 127.0.0.1:0 with its memory in `db`.
pub fn settings_on(db: DbLocation) -> Settings {
    Settings { bind: "127.0.0.1:0".parse().unwrap(), db, ..Settings::default() }
}

pub async fn start() -> TestServer {
    start_with(|_| {}).await
}

pub async fn start_with(tune: impl FnOnce(&mut Settings)) -> TestServer {
    let dir = tempfile::tempdir().unwrap();
    let mut s = settings(&dir.path().join("salm.db"));
    tune(&mut s);
    start_in(dir, s).await
}

/// A server whose default language backend is the OpenAI-compatible endpoint `llm`, with `tune`
/// applied to its settings.
pub async fn start_on_llm(llm: salm::llm::LlmConfig, tune: impl FnOnce(&mut Settings)) -> TestServer {
    let dir = tempfile::tempdir().unwrap();
    let mut s = settings(&dir.path().join("salm.db"));
    tune(&mut s);
    let server = Server::start_with_llm(&s, default_parsers(), &salm::llm::LlmBackend::OpenAi(llm))
        .await
        .expect("the server starts on the model backend");
    let base = format!("http://{}", server.addr);
    TestServer { server, base, http: reqwest::Client::new(), dir }
}

pub async fn start_in(dir: tempfile::TempDir, settings: Settings) -> TestServer {
    let server = Server::start(&settings, default_parsers()).await.expect("server starts");
    let base = format!("http://{}", server.addr);
    TestServer { server, base, http: reqwest::Client::new(), dir }
}

impl TestServer {
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// Creates an episode; returns (id, token, whole response).
    pub async fn create(&self, body: Value) -> (String, String, Value) {
        let resp = self.http.post(self.url("/v1/episodes")).json(&body).send().await.unwrap();
        assert_eq!(resp.status(), 201, "create failed: {:?}", resp.text().await);
        let v: Value = resp.json().await.unwrap();
        (v["id"].as_str().unwrap().to_string(), v["token"].as_str().unwrap().to_string(), v)
    }

    /// GET `path` with the bearer `token`, as JSON (any status).
    pub async fn get_json(&self, path: &str, token: &str) -> Value {
        self.http.get(self.url(path)).bearer_auth(token).send().await.unwrap().json().await.unwrap()
    }

    /// POST `text` as the user's feedback to episode `id` with `token`; the reply as it came.
    pub async fn say(&self, id: &str, token: &str, text: &str) -> reqwest::Response {
        let url = self.url(&format!("/v1/episodes/{id}/feedback"));
        self.http.post(url).bearer_auth(token).json(&json!({"text": text})).send().await.unwrap()
    }

    pub async fn create_p2p(&self) -> (String, String) {
        let (id, token, _) =
            self.create(json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca"})).await;
        (id, token)
    }

    pub async fn ws(&self, id: &str, token: &str) -> Ws {
        let url = format!("ws://{}/v1/episodes/{id}/ws", self.server.addr);
        let mut req = url.into_client_request().unwrap();
        req.headers_mut().insert("authorization", format!("Bearer {token}").parse().unwrap());
        let (mut ws, _) = tokio_tungstenite::connect_async(req).await.expect("ws connects");
        let hello = next_frame(&mut ws).await;
        assert_eq!(hello["type"], "guidance", "the first frame states the guidance");
        ws
    }
}

impl TestServer {
    /// A viewer of the episode's watch stream; returns it and its `hello` frame.
    pub async fn watch(&self, id: &str, token: &str) -> (Ws, Value) {
        let url = format!("ws://{}/v1/episodes/{id}/watch?token={token}", self.server.addr);
        let (mut ws, _) = tokio_tungstenite::connect_async(url).await.expect("watch connects");
        let hello = next_frame(&mut ws).await;
        assert_eq!(hello["type"], "hello", "the first frame of the watch stream is `hello`");
        (ws, hello)
    }
}

/// An observation frame: robot at the origin, `humans` in a row ahead.
pub fn observation(t: f64, humans: usize) -> Value {
    let humans: Vec<Value> = (0..humans)
        .map(|i| json!({"id": i, "px": 2.0 + i as f64, "py": 0.5, "vx": -0.5, "vy": 0.0, "radius": 0.3}))
        .collect();
    json!({"type": "observation", "t": t,
           "robot": {"px": 0.0, "py": 0.0, "vx": 0.0, "vy": 0.0, "radius": 0.3}, "humans": humans})
}

pub async fn send(ws: &mut Ws, frame: &Value) {
    ws.send(Message::Text(frame.to_string().into())).await.unwrap();
}

pub async fn send_text(ws: &mut Ws, text: String) {
    ws.send(Message::Text(text.into())).await.unwrap();
}

/// The next JSON frame, within 5 s.
pub async fn next_frame(ws: &mut Ws) -> Value {
    loop {
        let msg = tokio::time::timeout(Duration::from_secs(5), ws.next())
            .await
            .expect("a frame within 5 s")
            .expect("the connection is open")
            .expect("a readable frame");
        match msg {
            Message::Text(t) => return serde_json::from_str(t.as_str()).unwrap(),
            Message::Ping(_) | Message::Pong(_) => continue,
            other => panic!("unexpected frame {other:?}"),
        }
    }
}

/// Next frame of the given type, skipping others.
pub async fn next_of(ws: &mut Ws, kind: &str) -> Value {
    loop {
        let f = next_frame(ws).await;
        if f["type"] == kind {
            return f;
        }
    }
}
