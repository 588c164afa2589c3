//! The watch stream end to end: any number of read-only viewers of an episode see every step (the
//! observation and its command), every guidance change and every feedback answer, in order; what
//! a viewer sends is refused and the connection kept; a viewer that stops reading skips events
//! (told and counted) while the robot gets every command, and cannot hold up the shutdown; one that
//! takes no frame for `watch_send_timeout_ms` is closed and gives its place up; the episode's viewer
//! limit holds.

use crate::common;

use common::{next_frame, next_of, observation, send};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

#[tokio::test]
async fn five_viewers_see_every_step_guidance_change_and_feedback_answer_in_order() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut viewers = Vec::new();
    for _ in 0..5 {
        let (ws, hello) = t.watch(&id, &token).await;
        assert_eq!(hello["episode"]["id"], id.as_str());
        assert_eq!(hello["episode"]["guidance"]["version"], 1);
        assert_eq!(hello["follow_band_half_width_m"], 0.5);
        viewers.push(ws);
    }
    let mut robot = t.ws(&id, &token).await;
    for i in 0..3 {
        send(&mut robot, &observation(i as f64 * 0.25, 2)).await;
        next_of(&mut robot, "command").await;
    }
    send(&mut robot, &json!({"type": "feedback", "text": "slow down to 0.5 m/s"})).await;
    next_of(&mut robot, "guidance").await;
    send(&mut robot, &observation(0.75, 2)).await;
    let mut last = next_of(&mut robot, "command").await;
    last.as_object_mut().unwrap().remove("type");
    let rest = t
        .http
        .post(t.url(&format!("/v1/episodes/{id}/feedback")))
        .bearer_auth(&token)
        .json(&json!({"text": "lovely weather"}))
        .send()
        .await
        .unwrap();
    assert_eq!(rest.status(), 200);

    for ws in &mut viewers {
        let frames: Vec<Value> = {
            let mut v = Vec::new();
            for _ in 0..7 {
                v.push(next_frame(ws).await);
            }
            v
        };
        let kinds: Vec<&str> = frames.iter().map(|f| f["type"].as_str().unwrap()).collect();
        assert_eq!(
            kinds,
            ["step", "step", "step", "feedback", "guidance", "step", "feedback"],
            "{frames:#?}"
        );
        for (i, f) in frames.iter().filter(|f| f["type"] == "step").enumerate() {
            assert_eq!(f["command"]["seq"], i as u64);
            assert_eq!(
                f["observation"]["t"], f["command"]["t"],
                "the step's observation is the one answered"
            );
            assert_eq!(f["observation"]["humans"].as_array().unwrap().len(), 2);
            assert!(f["command"]["sources"].is_object() && f["command"]["safety"].is_string(), "{f}");
        }
        assert_eq!(frames[3]["text"], "slow down to 0.5 m/s");
        assert_eq!(frames[3]["channel"], "ws");
        assert_eq!(frames[3]["changed"], json!(["max_speed"]));
        assert_eq!(frames[3]["guidance_version"], 2);
        assert_eq!(frames[4]["guidance"]["max_speed"], 0.5);
        assert_eq!(frames[5]["command"], last, "viewers see the very command the robot got");
        assert_eq!(frames[5]["command"]["guidance_version"], 2);
        assert_eq!(frames[6]["channel"], "rest");
        assert_eq!(frames[6]["changed"], json!([]), "an answer that changed nothing is shown too");
    }
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_viewer_is_refused_what_it_sends_and_stays_connected_and_the_admin_may_watch() {
    let t = common::start_with(|s| s.admin_token = Some(salm::config::Secret("admin".into()))).await;
    let (id, token) = t.create_p2p().await;
    let (mut viewer, _) = t.watch(&id, "admin").await;
    send(&mut viewer, &json!({"type": "feedback", "text": "go faster"})).await;
    let refused = next_frame(&mut viewer).await;
    assert_eq!(refused["type"], "error");
    assert_eq!(refused["code"], "read_only");
    let mut robot = t.ws(&id, &token).await;
    send(&mut robot, &observation(0.0, 1)).await;
    let step = next_of(&mut viewer, "step").await;
    assert_eq!(step["command"]["seq"], 0, "still connected after the refusal");
    let g = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(g["guidance"]["version"], 1, "the viewer's frame changed nothing");
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_viewer_that_stops_reading_skips_events_and_never_holds_up_the_robot() {
    let t = common::start_with(|s| {
        s.ws_frames_per_s = 100_000;
        // Long enough that the viewer, stalled for the whole drive, is not closed meanwhile.
        s.watch_send_timeout_ms = 600_000;
    })
    .await;
    let (id, token) = t.create_p2p().await;
    // A tiny receive buffer, so a viewer that does not read fills up after a few frames.
    let url = format!("ws://{}/v1/episodes/{id}/watch?token={token}", t.server.addr);
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let tcp = socket.connect(t.server.addr).await.unwrap();
    let tcp = tokio_tungstenite::MaybeTlsStream::Plain(tcp);
    let (mut stalled, _) =
        tokio_tungstenite::client_async(url.clone().into_client_request().unwrap(), tcp).await.unwrap();
    // And one that never reads again.
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let tcp = tokio_tungstenite::MaybeTlsStream::Plain(socket.connect(t.server.addr).await.unwrap());
    let (_gone, _) = tokio_tungstenite::client_async(url.into_client_request().unwrap(), tcp).await.unwrap();
    let mut robot = t.ws(&id, &token).await;
    let steps = 1500;
    for i in 0..steps {
        send(&mut robot, &observation(i as f64 * 0.25, 200)).await;
        let cmd = next_of(&mut robot, "command").await;
        assert_eq!(cmd["seq"], i);
    }
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["counters"]["dropped_commands"], 0, "{view}");
    assert_eq!(view["counters"]["commands"], steps);

    // Now it reads: some events were skipped, and it is told so.
    let mut skipped = 0;
    let mut seen = 0;
    while seen < steps {
        let f = next_frame(&mut stalled).await;
        match f["type"].as_str().unwrap() {
            "skipped" => skipped += f["skipped"].as_u64().unwrap(),
            "step" => seen = f["command"]["seq"].as_u64().unwrap() + 1,
            _ => {}
        }
    }
    assert!(skipped > 0, "a viewer that stopped reading skipped events");
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["counters"]["watch_skipped"], skipped, "{view}");
    let _ = stalled.close(None).await;
    // A viewer that never reads cannot hold up the shutdown (its send waits on it, and gives up).
    tokio::time::timeout(std::time::Duration::from_secs(30), t.server.shutdown())
        .await
        .expect("the server shuts down with a viewer that stopped reading");
}

#[tokio::test]
async fn an_episode_takes_up_to_its_viewer_limit_and_a_viewer_learns_when_it_ends() {
    let t = common::start_with(|s| s.max_watchers_per_episode = 2).await;
    let (id, token) = t.create_p2p().await;
    let (mut first, _) = t.watch(&id, &token).await;
    let (_second, _) = t.watch(&id, &token).await;
    let url = format!("ws://{}/v1/episodes/{id}/watch?token={token}", t.server.addr);
    let refused = tokio_tungstenite::connect_async(url).await.unwrap_err();
    match refused {
        tokio_tungstenite::tungstenite::Error::Http(resp) => assert_eq!(resp.status(), 503),
        other => panic!("expected a 503, got {other:?}"),
    }
    let ended = t.http.delete(t.url(&format!("/v1/episodes/{id}"))).bearer_auth(&token).send().await.unwrap();
    assert_eq!(ended.status(), 202);
    let closed = tokio::time::timeout(std::time::Duration::from_secs(5), async {
        loop {
            match futures_util::StreamExt::next(&mut first).await {
                Some(Ok(Message::Close(Some(frame)))) => return u16::from(frame.code),
                Some(Ok(_)) => continue,
                other => panic!("expected a close frame, got {other:?}"),
            }
        }
    })
    .await
    .expect("closed within 5 s");
    assert_eq!(closed, 4000, "the episode ended");
    t.server.shutdown().await;
}

/// A watch-stream viewer on a socket with a tiny receive buffer, which never reads.
async fn stalled_viewer(t: &common::TestServer, id: &str, token: &str) -> common::Ws {
    let url = format!("ws://{}/v1/episodes/{id}/watch?token={token}", t.server.addr);
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let tcp = tokio_tungstenite::MaybeTlsStream::Plain(socket.connect(t.server.addr).await.unwrap());
    tokio_tungstenite::client_async(url.into_client_request().unwrap(), tcp).await.unwrap().0
}

#[tokio::test]
async fn viewers_that_stop_taking_frames_are_closed_and_give_their_places_up() {
    let t = common::start_with(|s| {
        s.ws_frames_per_s = 100_000;
        s.max_watchers_per_episode = 2;
        s.watch_send_timeout_ms = 300;
    })
    .await;
    let (id, token) = t.create_p2p().await;
    let _stalled = [stalled_viewer(&t, &id, &token).await, stalled_viewer(&t, &id, &token).await];
    let url = format!("ws://{}/v1/episodes/{id}/watch?token={token}", t.server.addr);
    let mut robot = t.ws(&id, &token).await;
    let started = std::time::Instant::now();
    let mut admitted = None;
    let mut i = 0u64;
    while admitted.is_none() && started.elapsed() < std::time::Duration::from_secs(30) {
        // Big frames fill the stalled viewers' buffers; then their sends wait, and time out.
        for _ in 0..25 {
            send(&mut robot, &observation(i as f64 * 0.25, 200)).await;
            assert_eq!(next_of(&mut robot, "command").await["seq"], i);
            i += 1;
        }
        if let Ok((mut ws, _)) = tokio_tungstenite::connect_async(url.as_str()).await {
            assert_eq!(next_frame(&mut ws).await["type"], "hello");
            admitted = Some(ws);
        }
    }
    assert!(admitted.is_some(), "the owner's viewer got a place within 30 s ({i} steps)");
    println!("a place was free after {i} steps, {:.1} s", started.elapsed().as_secs_f64());
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["counters"]["dropped_commands"], 0, "the robot got every command: {view}");
    t.server.shutdown().await;
}
