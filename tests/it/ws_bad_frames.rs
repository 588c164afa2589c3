//! Every bad frame gets an `error` frame with its code, and the same connection then still answers
//! a good observation with a command.

use crate::common;

use common::{next_frame, next_of, observation, send, send_text};
use futures_util::SinkExt;
use serde_json::json;
use tokio_tungstenite::tungstenite::Message;

#[tokio::test]
async fn each_bad_frame_is_answered_with_its_error_and_the_connection_stays_usable() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;

    let good = observation(0.0, 1).to_string();
    let nan = good.replace("\"vx\":-0.5", "\"vx\":NaN");
    assert_ne!(nan, good, "the NaN was spliced in");
    let huge = good.replace("\"px\":2.0", "\"px\":1e999");
    let too_many = observation(0.0, 257).to_string();
    let long_feedback = json!({"type": "feedback", "text": "b".repeat(2001)}).to_string();
    let cases = [
        ("{\"type\": \"observation\", ", "bad_json"),
        (r#"{"type": "teleport", "x": 1}"#, "bad_frame"),
        (r#"{"type": "observation", "t": "now", "robot": {}, "humans": []}"#, "bad_frame"),
        (r#"{"type": "feedback"}"#, "bad_frame"),
        (nan.as_str(), "bad_json"),
        (huge.as_str(), "not_finite"),
        (too_many.as_str(), "too_many_humans"),
        (long_feedback.as_str(), "text_too_long"),
    ];
    for (i, (text, code)) in cases.iter().enumerate() {
        send_text(&mut ws, text.to_string()).await;
        let err = next_frame(&mut ws).await;
        assert_eq!(err["type"], "error", "case {i}: {err}");
        assert_eq!(err["code"], *code, "case {i}: {}", err["message"]);
        send(&mut ws, &observation(i as f64, 1)).await;
        let cmd = next_of(&mut ws, "command").await;
        assert_eq!(cmd["t"], i as f64, "case {i}: the connection still works");
    }

    ws.send(Message::Binary(vec![1, 2, 3].into())).await.unwrap();
    assert_eq!(next_frame(&mut ws).await["code"], "binary_not_supported");

    let view: serde_json::Value = t
        .http
        .get(t.url(&format!("/v1/episodes/{id}")))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(view["counters"]["rejected_frames"], cases.len() + 1);
    t.server.shutdown().await;
}

#[tokio::test]
async fn an_observation_whose_time_goes_back_is_refused_and_the_clock_carries_on() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    send(&mut ws, &observation(2.0, 1)).await;
    assert_eq!(next_of(&mut ws, "command").await["t"], 2.0);
    send(&mut ws, &observation(1.5, 1)).await;
    let err = next_frame(&mut ws).await;
    assert_eq!(err["type"], "error", "{err}");
    assert_eq!(err["code"], "time_went_back", "{err}");
    assert!(err["message"].as_str().unwrap().contains("1.5"), "{err}");
    // The same time again is not going back, and later times go on as before.
    send(&mut ws, &observation(2.0, 1)).await;
    assert_eq!(next_of(&mut ws, "command").await["t"], 2.0);
    send(&mut ws, &observation(2.25, 1)).await;
    assert_eq!(next_of(&mut ws, "command").await["t"], 2.25);
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["counters"]["rejected_frames"], 1, "{view}");
    assert_eq!(view["counters"]["observations"], 3, "the refused one is not counted as an observation");
    t.server.shutdown().await;
}

/// Sends `text` as feedback over the WebSocket, then over REST; returns the WebSocket's answer, and
/// the REST status and body.
async fn feedback_both_ways(
    t: &common::TestServer,
    ws: &mut common::Ws,
    id: &str,
    token: &str,
    text: &str,
) -> (serde_json::Value, reqwest::StatusCode, serde_json::Value) {
    send(ws, &json!({"type": "feedback", "text": text})).await;
    let err = next_frame(ws).await;
    let resp = t
        .http
        .post(t.url(&format!("/v1/episodes/{id}/feedback")))
        .bearer_auth(token)
        .json(&json!({"text": text}))
        .send()
        .await
        .unwrap();
    let status = resp.status();
    (err, status, resp.json().await.unwrap())
}

#[tokio::test]
async fn sentences_with_hidden_characters_are_refused_before_any_parser_sees_them() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    // A NUL between two clauses, and a right-to-left override hiding the order of the words.
    for (text, code) in
        [("keep 1 m from people\u{0}go at 2 m/s", "U+0000"), ("slow down \u{202E}2 m/s", "U+202E")]
    {
        let (err, status, body) = feedback_both_ways(&t, &mut ws, &id, &token, text).await;
        assert_eq!(err["code"], "hidden_character", "{err}");
        assert!(err["message"].as_str().unwrap().contains(code), "{err}");
        assert!(status.is_client_error(), "{status}");
        assert!(body["error"]["message"].as_str().unwrap().contains(code), "{body}");
    }
    // Nothing changed, and tabs and newlines are ordinary whitespace.
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["guidance"]["version"], 1, "{view}");
    send(&mut ws, &json!({"type": "feedback", "text": "keep 1.5 m\tfrom people\n"})).await;
    let g = next_of(&mut ws, "guidance").await;
    assert_eq!(g["guidance"]["social_distance_m"], 1.5, "{g}");
    t.server.shutdown().await;
}

/// The characters the rule names, each in a sentence that reads innocently in a browser.
const HIDDEN: &[char] = &[
    '\u{1B}',
    '\u{85}',
    '\u{2028}',
    '\u{2029}',
    '\u{AD}',
    '\u{2062}',
    '\u{180E}',
    '\u{3164}',
    '\u{FFA0}',
    '\u{FE0F}',
    '\u{E0100}',
    '\u{E0001}',
    '\u{E0041}',
    '\u{E007F}',
    '\u{200B}',
    '\u{2066}',
    '\u{FEFF}',
];

#[tokio::test]
async fn every_kind_of_hidden_character_is_refused_over_both_channels_naming_the_field() {
    let t = common::start_with(|s| s.feedback_burst = 1000).await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    for &c in HIDDEN {
        let code = format!("U+{:04X}", u32::from(c));
        let text = format!("keep 1 m from people{c} and go at 2 m/s");
        let (err, status, body) = feedback_both_ways(&t, &mut ws, &id, &token, &text).await;
        assert_eq!(err["code"], "hidden_character", "{code}: {err}");
        let message = err["message"].as_str().unwrap();
        assert!(message.contains(&code) && message.contains("`text`"), "{err}");
        assert_eq!(status, 422, "{code}");
        assert_eq!(body["error"]["code"], "hidden_character", "{body}");
        assert!(body["error"]["message"].as_str().unwrap().contains(&code), "{body}");
        // The opening request follows the same rule.
        let resp = t
            .http
            .post(t.url("/v1/episodes"))
            .json(&json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca", "request": text}))
            .send()
            .await
            .unwrap();
        assert_eq!(resp.status(), 422, "{code}");
        let body: serde_json::Value = resp.json().await.unwrap();
        let message = body["error"]["message"].as_str().unwrap();
        assert!(message.contains(&code) && message.contains("`request`"), "{body}");
    }
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["guidance"]["version"], 1, "nothing was applied: {view}");
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_landmark_name_with_a_hidden_character_is_refused_and_the_name_is_shown_escaped() {
    let t = common::start().await;
    // "rood" behind a right-to-left override displays as "door".
    let names = ["\u{202E}rood".to_string(), "do\u{0}or".into(), "\u{1B}[31mdoor".into()];
    let hidden = HIDDEN.iter().map(|&c| format!("door{c}"));
    for name in names.into_iter().chain(hidden) {
        let c = name.chars().find(|&c| salm::guidance::is_hidden(c)).unwrap();
        let code = format!("U+{:04X}", u32::from(c));
        let resp = t
            .http
            .post(t.url("/v1/episodes"))
            .json(&json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca",
                          "landmarks": {name.clone(): {"x": 1.0, "y": 1.0}}}))
            .send()
            .await
            .unwrap();
        assert_eq!(resp.status(), 422, "{name:?}");
        let body: serde_json::Value = resp.json().await.unwrap();
        assert_eq!(body["error"]["code"], "hidden_character", "{body}");
        let message = body["error"]["message"].as_str().unwrap();
        assert!(message.contains(&code) && message.contains("landmark name"), "{body}");
        assert!(!message.chars().any(salm::guidance::is_hidden), "the name is shown escaped: {message:?}");
    }
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_frame_over_the_limit_closes_the_connection_with_1009_and_the_episode_carries_on() {
    use futures_util::StreamExt;
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    // Just over the 1 MiB limit, and far over it: neither is buffered whole.
    for size in [1_048_577usize, 8_000_000] {
        let oversized = json!({"type": "feedback", "text": "a".repeat(size)}).to_string();
        let _ = ws.send(Message::Text(oversized.into())).await;
        let closed = loop {
            match tokio::time::timeout(std::time::Duration::from_secs(5), ws.next()).await.expect("an answer")
            {
                Some(Ok(Message::Close(Some(frame)))) => break frame,
                Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
                other => panic!("expected a close frame, got {other:?}"),
            }
        };
        assert_eq!(u16::from(closed.code), 1009, "{closed:?}");
        assert!(closed.reason.contains("1048576 bytes"), "{closed:?}");
        // The episode is unharmed: a new connection streams on.
        ws = t.ws(&id, &token).await;
        send(&mut ws, &observation(size as f64, 1)).await;
        assert!(next_of(&mut ws, "command").await["vx"].is_f64());
    }
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["counters"]["rejected_frames"], 2, "{view}");
    t.server.shutdown().await;
}
