//! Tokens: an episode is read and steered only with its own token (or the admin token), by header
//! or, for WebSockets, `?token=`; its watch token only reads it. A token that opens nothing is told
//! the episode does not exist, exactly as for an unknown id.

use crate::common;

use salm::config::Secret;
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

#[tokio::test]
async fn missing_wrong_and_foreign_tokens_are_refused() {
    let t = common::start_with(|s| s.admin_token = Some(Secret("admin-secret".into()))).await;
    let (id, token) = t.create_p2p().await;
    let (_, other_token) = t.create_p2p().await;
    let get = |tok: Option<&str>| {
        let mut req = t.http.get(t.url(&format!("/v1/episodes/{id}")));
        if let Some(tok) = tok {
            req = req.bearer_auth(tok);
        }
        req.send()
    };
    let missing = get(None).await.unwrap();
    assert_eq!(missing.status(), 401);
    assert_eq!(missing.headers()["www-authenticate"], "Bearer");
    let body: Value = missing.json().await.unwrap();
    assert_eq!(body["error"]["code"], "unauthorized");
    // A wrong token learns nothing: the same 404 as an id that does not exist.
    let unknown = t.get_json(&format!("/v1/episodes/{}", "0".repeat(36)), &token).await;
    assert_eq!(unknown["error"]["code"], "not_found");
    for wrong in ["not-the-token", other_token.as_str()] {
        let resp = get(Some(wrong)).await.unwrap();
        assert_eq!(resp.status(), 404);
        let body: Value = resp.json().await.unwrap();
        assert_eq!(body["error"]["code"], "not_found");
        assert_eq!(body["error"]["message"], format!("no episode `{id}`"));
    }
    assert_eq!(get(Some(&token)).await.unwrap().status(), 200);
    assert_eq!(get(Some("admin-secret")).await.unwrap().status(), 200);
    let basic = t
        .http
        .get(t.url(&format!("/v1/episodes/{id}")))
        .header("authorization", "Basic abc")
        .send()
        .await
        .unwrap();
    assert_eq!(basic.status(), 401);

    let feedback = t
        .http
        .post(t.url(&format!("/v1/episodes/{id}/feedback")))
        .bearer_auth(&other_token)
        .json(&json!({"text": "stop"}))
        .send()
        .await
        .unwrap();
    assert_eq!(feedback.status(), 404, "another episode's token cannot steer this one");

    let list = t.http.get(t.url("/v1/episodes")).bearer_auth(&token).send().await.unwrap();
    assert_eq!(list.status(), 403, "listing needs the admin token");
    let list: Value = t.get_json("/v1/episodes", "admin-secret").await;
    assert_eq!(list["episodes"].as_array().unwrap().len(), 2);
    assert!(list["episodes"][0].get("token_sha256").is_none(), "token digests are never served");
    t.server.shutdown().await;
}

#[tokio::test]
async fn the_websocket_takes_the_token_as_a_query_parameter_and_refuses_without_one() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let url = format!("ws://{}/v1/episodes/{id}/ws", t.server.addr);
    let refused = tokio_tungstenite::connect_async(url.clone().into_client_request().unwrap()).await;
    match refused {
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => assert_eq!(resp.status(), 401),
        other => panic!("expected 401, got {other:?}"),
    }
    let wrong = tokio_tungstenite::connect_async(format!("{url}?token=nope")).await;
    assert!(matches!(wrong, Err(tokio_tungstenite::tungstenite::Error::Http(r)) if r.status() == 404));
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("{url}?token={token}")).await.unwrap();
    assert_eq!(common::next_frame(&mut ws).await["type"], "guidance");
    t.server.shutdown().await;
}

#[tokio::test]
async fn with_a_create_token_only_its_holder_and_the_admin_start_episodes() {
    let t = common::start_with(|s| {
        s.admin_token = Some(Secret("admin-secret".into()));
        s.create_token = Some(Secret("fleet-key".into()));
    })
    .await;
    let body = json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca"});
    let create = |tok: Option<&str>| {
        let mut req = t.http.post(t.url("/v1/episodes")).json(&body);
        if let Some(tok) = tok {
            req = req.bearer_auth(tok);
        }
        req.send()
    };
    assert_eq!(create(None).await.unwrap().status(), 401);
    assert_eq!(create(Some("guess")).await.unwrap().status(), 403);
    let created = create(Some("fleet-key")).await.unwrap();
    assert_eq!(created.status(), 201);
    // The episode is then steered with its own token, as always.
    let created: Value = created.json().await.unwrap();
    let id = created["id"].as_str().unwrap();
    let view = t.get_json(&format!("/v1/episodes/{id}"), created["token"].as_str().unwrap()).await;
    assert_eq!(view["status"], "active");
    assert_eq!(create(Some("admin-secret")).await.unwrap().status(), 201);
}

#[tokio::test]
async fn an_empty_admin_token_is_refused_at_start_naming_the_setting() {
    for (empty, name) in [("", "admin_token"), ("   ", "admin_token")] {
        let dir = tempfile::tempdir().unwrap();
        let mut s = common::settings(&dir.path().join("salm.db"));
        s.admin_token = Some(Secret(empty.into()));
        let err = match salm::app::Server::start(&s, salm::app::default_parsers()).await {
            Ok(server) => {
                server.shutdown().await;
                panic!("a server started with admin_token = {empty:?}");
            }
            Err(e) => e.to_string(),
        };
        assert!(err.contains(&format!("`{name}`")), "{err}");
    }
    let dir = tempfile::tempdir().unwrap();
    let mut s = common::settings(&dir.path().join("salm.db"));
    s.create_token = Some(Secret(String::new()));
    let refused = salm::app::Server::start(&s, salm::app::default_parsers()).await;
    assert!(refused.is_err_and(|e| e.to_string().contains("`create_token`")));
}

#[tokio::test]
async fn an_empty_query_token_never_authenticates() {
    let t = common::start_with(|s| s.admin_token = Some(Secret("admin-secret".into()))).await;
    let (id, _token) = t.create_p2p().await;
    for route in ["ws", "watch"] {
        for q in ["?token=", "?token=%20"] {
            let url = format!("ws://{}/v1/episodes/{id}/{route}{q}", t.server.addr);
            match tokio_tungstenite::connect_async(url).await {
                Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
                    assert_eq!(resp.status(), 401, "{route}{q}")
                }
                other => panic!("{route}{q}: expected 401, got {other:?}"),
            }
        }
    }
    t.server.shutdown().await;
}

#[tokio::test]
async fn the_watch_token_reads_an_episode_and_steers_nothing() {
    let t = common::start().await;
    let (id, token, created) =
        t.create(json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "orca"})).await;
    let watch = created["watch_token"].as_str().expect("a watch token at creation").to_string();
    assert_ne!(watch, token);
    let mut robot = t.ws(&id, &token).await;
    common::send(&mut robot, &common::observation(0.0, 1)).await;
    common::next_of(&mut robot, "command").await;

    // It reads: the state, the memory and the watch stream.
    assert_eq!(t.get_json(&format!("/v1/episodes/{id}"), &watch).await["status"], "active");
    let memory = t.get_json(&format!("/v1/episodes/{id}/memory"), &watch).await;
    assert_eq!(memory["steps"].as_array().unwrap().len(), 1);
    let (_viewer, hello) = t.watch(&id, &watch).await;
    assert_eq!(hello["episode"]["id"], id.as_str());

    // It steers nothing: feedback, end, release and the robot's socket are refused (403, saying
    // why), and the robot keeps its socket.
    let url = |path: &str| t.url(&format!("/v1/episodes/{id}{path}"));
    let refused = [
        t.http
            .post(url("/feedback"))
            .bearer_auth(&watch)
            .json(&json!({"text": "stop"}))
            .send()
            .await
            .unwrap(),
        t.http.delete(url("")).bearer_auth(&watch).send().await.unwrap(),
        t.http.post(url("/release")).bearer_auth(&watch).send().await.unwrap(),
    ];
    for resp in refused {
        assert_eq!(resp.status(), 403);
        let body: Value = resp.json().await.unwrap();
        assert_eq!(body["error"]["code"], "forbidden", "{body}");
    }
    let ws_url = format!("ws://{}/v1/episodes/{id}/ws?token={watch}", t.server.addr);
    let taken = tokio_tungstenite::connect_async(ws_url).await;
    assert!(matches!(taken, Err(tokio_tungstenite::tungstenite::Error::Http(r)) if r.status() == 403));
    common::send(&mut robot, &common::observation(0.25, 1)).await;
    assert_eq!(common::next_of(&mut robot, "command").await["seq"], 1, "the robot still drives");
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["guidance"]["version"], 1, "nothing the watch token sent changed the guidance");
    t.server.shutdown().await;
}
