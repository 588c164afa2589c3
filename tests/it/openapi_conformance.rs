//! The served OpenAPI document tells the truth about the server: every status a bad request gets is
//! one the document lists for that operation (with `Retry-After` on 429 and `WWW-Authenticate` on
//! 401), and every WebSocket frame, sent or received, has the properties of the variant its `type`
//! names through the frame union's discriminator.

use crate::common;

use std::collections::BTreeSet;

use reqwest::{Method, RequestBuilder};
use salm::config::Secret;
use serde_json::{Value, json};

const ADMIN: &str = "admin-secret";
const FLEET: &str = "fleet-key";
/// Small enough that a few kilobytes are over it.
const BODY_LIMIT: usize = 4096;

/// The served document, and the operations a test has sent requests to.
struct Doc {
    doc: Value,
    exercised: BTreeSet<(String, String)>,
}

impl Doc {
    async fn served(t: &common::TestServer) -> Doc {
        let doc = t.http.get(t.url("/openapi.json")).send().await.unwrap().json().await.unwrap();
        Doc { doc, exercised: BTreeSet::new() }
    }

    fn responses(&self, method: &Method, template: &str) -> &Value {
        let operation = &self.doc["paths"][template][method.as_str().to_lowercase()];
        assert!(operation.is_object(), "{method} {template} is an operation of the document");
        &operation["responses"]
    }

    /// Sends `req` (a `method` request to an instance of `template`), checks it gets `status`, that
    /// the document lists that status for the operation, and that an error comes in the documented
    /// error shape with the documented headers.
    async fn expect(&mut self, method: Method, template: &str, req: RequestBuilder, status: u16) -> Value {
        let resp = req.send().await.unwrap();
        let got = resp.status().as_u16();
        let headers = resp.headers().clone();
        let text = resp.text().await.unwrap();
        assert_eq!(got, status, "{method} {template}: {text}");
        self.exercised.insert((method.to_string(), template.to_string()));
        let documented = &self.responses(&method, template)[got.to_string()];
        assert!(
            documented.is_object(),
            "{method} {template} answered {got}, which its document does not list"
        );
        let body: Value = serde_json::from_str(&text).unwrap_or(Value::Null);
        if got >= 400 {
            assert_eq!(
                documented["content"]["application/json"]["schema"]["$ref"], "#/components/schemas/ErrorBody",
                "{method} {template} {got} is documented as an ErrorBody"
            );
            assert!(body["error"]["code"].is_string() && body["error"]["message"].is_string(), "{text}");
        }
        for (status, header) in [(429, "Retry-After"), (401, "WWW-Authenticate")] {
            if got == status {
                assert!(headers.contains_key(header), "{method} {template} {got} sends {header}");
                assert!(
                    documented["headers"][header].is_object(),
                    "{method} {template} {got} documents {header}"
                );
            }
        }
        body
    }

    /// The variant of frame union `union` that `frame`'s `type` names, checked against `frame`.
    fn conforms(&self, union: &str, frame: &Value) {
        let schemas = &self.doc["components"]["schemas"];
        let tag = frame["type"].as_str().unwrap_or_else(|| panic!("{frame} has a `type`"));
        let reference = schemas[union]["discriminator"]["mapping"][tag]
            .as_str()
            .unwrap_or_else(|| panic!("{union}'s discriminator maps `{tag}`"));
        assert!(
            schemas[union]["oneOf"].as_array().unwrap().contains(&json!({ "$ref": reference })),
            "{union} is a oneOf that holds {reference}"
        );
        let variant = &schemas[reference.trim_start_matches("#/components/schemas/")];
        assert_eq!(variant["properties"]["type"]["enum"], json!([tag]), "{reference} pins `type`");
        for key in frame.as_object().unwrap().keys() {
            assert!(variant["properties"].get(key).is_some(), "{reference} has no property `{key}`: {frame}");
        }
        for key in variant["required"].as_array().unwrap() {
            assert!(
                frame.get(key.as_str().unwrap()).is_some(),
                "{frame} lacks `{key}`, which {reference} requires"
            );
        }
    }
}

fn create_body() -> Value {
    json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca"})
}

#[tokio::test]
async fn every_status_a_bad_request_gets_is_documented_for_its_operation() {
    let t = common::start_with(|s| {
        s.admin_token = Some(Secret(ADMIN.into()));
        s.create_token = Some(Secret(FLEET.into()));
        s.body_limit_bytes = BODY_LIMIT;
        s.max_episodes_per_client = 2;
        s.feedback_burst = 2;
        s.feedback_per_minute = 1;
    })
    .await;
    let mut doc = Doc::served(&t).await;
    let http = &t.http;
    let oversized = json!({"text": "a".repeat(2 * BODY_LIMIT)}).to_string();

    let create = "/v1/episodes";
    let post = || http.post(t.url(create));
    doc.expect(Method::POST, create, post().json(&create_body()), 401).await;
    doc.expect(Method::POST, create, post().bearer_auth("not-it").json(&create_body()), 403).await;
    let raw = |body: &str, content_type: &str| {
        post().bearer_auth(FLEET).header("content-type", content_type).body(body.to_string())
    };
    doc.expect(Method::POST, create, raw("{", "application/json"), 400).await;
    doc.expect(Method::POST, create, raw(&create_body().to_string(), "text/plain"), 415).await;
    doc.expect(Method::POST, create, raw(&oversized, "application/json"), 413).await;
    let fly = json!({"task": "fly", "goal": {"x": 5.0, "y": 0.0}});
    doc.expect(Method::POST, create, post().bearer_auth(FLEET).json(&fly), 422).await;
    let teleport = json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "teleport"});
    doc.expect(Method::POST, create, post().bearer_auth(FLEET).json(&teleport), 422).await;
    let first = doc.expect(Method::POST, create, post().bearer_auth(FLEET).json(&create_body()), 201).await;
    let second = doc.expect(Method::POST, create, post().bearer_auth(FLEET).json(&create_body()), 201).await;
    doc.expect(Method::POST, create, post().bearer_auth(FLEET).json(&create_body()), 429).await;
    let (id, token) = (first["id"].as_str().unwrap(), first["token"].as_str().unwrap());
    let other = second["token"].as_str().unwrap();
    let unknown = "00000000-0000-0000-0000-000000000000";

    doc.expect(Method::GET, create, http.get(t.url(create)), 401).await;
    doc.expect(Method::GET, create, http.get(t.url(create)).header("authorization", "Basic abc"), 401).await;
    doc.expect(Method::GET, create, http.get(t.url(create)).bearer_auth(token), 403).await;

    // The routes of one episode: no token, a foreign token, an unknown id.
    let episode = "/v1/episodes/{id}";
    let feedback = "/v1/episodes/{id}/feedback";
    let memory = "/v1/episodes/{id}/memory";
    let recording = "/v1/episodes/{id}/recording.mcap";
    let stream = "/v1/episodes/{id}/ws";
    let watch = "/v1/episodes/{id}/watch";
    let release = "/v1/episodes/{id}/release";
    let at = |template: &str, id: &str| t.url(&template.replace("{id}", id));
    let say = json!({"text": "keep at least 1.5 m from people"});
    // A foreign token is told the episode does not exist; the watch token may read, not steer; only
    // a replica or the admin releases.
    let watch_token = first["watch_token"].as_str().unwrap();
    for (method, template, steers) in [
        (Method::GET, episode, false),
        (Method::DELETE, episode, true),
        (Method::POST, feedback, true),
        (Method::GET, memory, false),
        (Method::GET, recording, false),
        (Method::GET, stream, true),
        (Method::GET, watch, false),
    ] {
        let req = |id: &str| http.request(method.clone(), at(template, id)).json(&say);
        doc.expect(method.clone(), template, req(id), 401).await;
        doc.expect(method.clone(), template, req(id).bearer_auth(other), 404).await;
        doc.expect(method.clone(), template, req(unknown).bearer_auth(token), 404).await;
        if steers {
            doc.expect(method.clone(), template, req(id).bearer_auth(watch_token), 403).await;
        }
    }
    let hand_over = |id: &str, bearer: &str| http.post(at(release, id)).bearer_auth(bearer.to_string());
    doc.expect(Method::POST, release, http.post(at(release, id)), 401).await;
    doc.expect(Method::POST, release, hand_over(id, token), 403).await;
    doc.expect(Method::POST, release, hand_over(unknown, ADMIN), 404).await;

    let steer = || http.post(at(feedback, id)).bearer_auth(token);
    let raw =
        |body: &str, content_type: &str| steer().header("content-type", content_type).body(body.to_string());
    doc.expect(Method::POST, feedback, raw("{", "application/json"), 400).await;
    doc.expect(Method::POST, feedback, raw(&say.to_string(), "text/plain"), 415).await;
    doc.expect(Method::POST, feedback, raw(&oversized, "application/json"), 413).await;
    doc.expect(Method::POST, feedback, steer().json(&json!({"text": "  "})), 422).await;
    doc.expect(Method::POST, feedback, steer().json(&json!({"text": "stop", "volume": 11})), 422).await;
    doc.expect(Method::POST, feedback, steer().json(&json!({"text": "a".repeat(2001)})), 422).await;
    doc.expect(Method::POST, feedback, steer().json(&say), 200).await;
    doc.expect(Method::POST, feedback, steer().json(&say), 200).await;
    doc.expect(Method::POST, feedback, steer().json(&say), 429).await;

    let page = |query: &str| http.get(format!("{}{query}", at(memory, id))).bearer_auth(token);
    doc.expect(Method::GET, memory, page("?after=soon"), 400).await;
    doc.expect(Method::GET, memory, page("?limit=0"), 422).await;
    doc.expect(Method::GET, memory, page("?limit=1001"), 422).await;

    // A plain GET, not an upgrade.
    doc.expect(Method::GET, stream, http.get(at(stream, id)).bearer_auth(token), 400).await;
    doc.expect(Method::GET, watch, http.get(at(watch, id)).bearer_auth(token), 400).await;

    // Stopped here (one replica: the next call revives it), and then not running here.
    assert_eq!(doc.expect(Method::POST, release, hand_over(id, ADMIN), 200).await["released"], true);
    assert_eq!(doc.expect(Method::POST, release, hand_over(id, ADMIN), 200).await["released"], false);

    doc.expect(Method::DELETE, episode, http.delete(at(episode, id)).bearer_auth(token), 202).await;
    doc.expect(Method::DELETE, episode, http.delete(at(episode, id)).bearer_auth(token), 409).await;
    doc.expect(Method::POST, feedback, steer().json(&say), 409).await;
    doc.expect(Method::GET, stream, http.get(at(stream, id)).bearer_auth(token), 409).await;
    doc.expect(Method::GET, watch, http.get(at(watch, id)).bearer_auth(token), 409).await;

    let untested: Vec<_> = operations(&doc.doc)
        .into_iter()
        .filter(|op| !doc.exercised.contains(op))
        .filter(|(_, path)| !["/healthz", "/readyz", "/metrics"].contains(&path.as_str()))
        .collect();
    assert!(untested.is_empty(), "operations no bad request was sent to: {untested:?}");
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_server_at_its_episode_limit_answers_a_documented_503() {
    let t = common::start_with(|s| s.max_active_episodes = 1).await;
    let mut doc = Doc::served(&t).await;
    let create = || t.http.post(t.url("/v1/episodes")).json(&create_body());
    doc.expect(Method::POST, "/v1/episodes", create(), 201).await;
    doc.expect(Method::POST, "/v1/episodes", create(), 503).await;
    doc.expect(Method::GET, "/readyz", t.http.get(t.url("/readyz")), 200).await;
    t.server.shutdown().await;
}

#[tokio::test]
async fn every_frame_on_the_wire_matches_its_variant_in_the_frame_unions() {
    let t = common::start().await;
    let doc = Doc::served(&t).await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    let observation = common::observation(0.0, 2);
    let feedback = json!({"type": "feedback", "text": "go slower"});
    for frame in [&observation, &feedback] {
        doc.conforms("ClientFrame", frame);
        common::send(&mut ws, frame).await;
    }
    common::send(&mut ws, &json!({"type": "teleport"})).await;
    let mut seen = BTreeSet::new();
    while seen.len() < 3 {
        let frame = common::next_frame(&mut ws).await;
        doc.conforms("ServerFrame", &frame);
        seen.insert(frame["type"].as_str().unwrap().to_string());
    }
    assert_eq!(seen, BTreeSet::from(["command", "guidance", "error"].map(String::from)));
    t.server.shutdown().await;
}

#[tokio::test]
async fn every_frame_of_the_watch_stream_matches_its_variant_in_the_watch_union() {
    let t = common::start().await;
    let doc = Doc::served(&t).await;
    let (id, token) = t.create_p2p().await;
    let (mut viewer, hello) = t.watch(&id, &token).await;
    doc.conforms("WatchFrame", &hello);
    let mut robot = t.ws(&id, &token).await;
    common::send(&mut robot, &common::observation(0.0, 2)).await;
    common::send(&mut robot, &json!({"type": "feedback", "text": "go slower"})).await;
    common::send(&mut viewer, &json!({"type": "feedback", "text": "go faster"})).await;
    let mut seen = BTreeSet::from(["hello".to_string()]);
    while seen.len() < 5 {
        let frame = common::next_frame(&mut viewer).await;
        doc.conforms("WatchFrame", &frame);
        seen.insert(frame["type"].as_str().unwrap().to_string());
    }
    assert_eq!(seen, BTreeSet::from(["hello", "step", "feedback", "guidance", "error"].map(String::from)));
    t.server.shutdown().await;
}

/// Every (method, path) the document lists.
fn operations(doc: &Value) -> Vec<(String, String)> {
    let mut ops = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for method in item.as_object().unwrap().keys() {
            ops.push((method.to_uppercase(), path.clone()));
        }
    }
    ops
}
