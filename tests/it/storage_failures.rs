//! When the database fails under an episode: the client hears the generic internal message (the
//! detail goes to the log), and nothing is issued that storage did not back. Failures are made
//! with SQLite triggers on the server's own file, from a second connection.

use crate::common;

use common::{next_frame, next_of, observation, send};
use serde_json::json;
use sqlx::Connection;

/// A connection to the test server's SQLite file, beside the server's own.
async fn beside(t: &common::TestServer) -> sqlx::SqliteConnection {
    let options = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(t.dir.path().join("salm.db"))
        .busy_timeout(std::time::Duration::from_secs(5));
    sqlx::SqliteConnection::connect_with(&options).await.unwrap()
}

const DETAIL: &str = "secret-storage-detail";

#[tokio::test]
async fn a_websocket_feedback_whose_storage_fails_gets_the_generic_internal_message() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    let mut db = beside(&t).await;
    let trigger = format!(
        "CREATE TRIGGER fail_feedback BEFORE INSERT ON feedback BEGIN SELECT RAISE(ABORT, '{DETAIL}'); END"
    );
    sqlx::query(&trigger).execute(&mut db).await.unwrap();
    send(&mut ws, &json!({"type": "feedback", "text": "keep 1.5 m from people"})).await;
    let err = next_frame(&mut ws).await;
    assert_eq!(err["type"], "error", "{err}");
    assert_eq!(err["code"], "internal", "{err}");
    assert_eq!(err["message"], salm::api::error::INTERNAL_MESSAGE, "{err}");
    // The REST path says the same.
    let resp = t
        .http
        .post(t.url(&format!("/v1/episodes/{id}/feedback")))
        .bearer_auth(&token)
        .json(&json!({"text": "keep 1.5 m from people"}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 500);
    let body = resp.text().await.unwrap();
    assert!(!body.contains(DETAIL), "{body}");
    // Storage back: the connection carries on.
    sqlx::query("DROP TRIGGER fail_feedback").execute(&mut db).await.unwrap();
    send(&mut ws, &json!({"type": "feedback", "text": "keep 1.5 m from people"})).await;
    let g = next_of(&mut ws, "guidance").await;
    assert_eq!(g["guidance"]["social_distance_m"], 1.5, "{g}");
    send(&mut ws, &observation(0.0, 1)).await;
    assert!(next_of(&mut ws, "command").await["vx"].is_f64());
    t.server.shutdown().await;
}

#[tokio::test]
async fn no_step_number_is_issued_past_what_storage_reserved() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    let mut db = beside(&t).await;
    let trigger = format!(
        "CREATE TRIGGER fail_reservations BEFORE UPDATE OF seq_reserved ON episodes \
         BEGIN SELECT RAISE(ABORT, '{DETAIL}'); END"
    );
    sqlx::query(&trigger).execute(&mut db).await.unwrap();
    // The first command needs the first block of numbers: while it cannot be reserved, the
    // observations get no command, and the robot is told why.
    for i in 0..3 {
        send(&mut ws, &observation(f64::from(i) * 0.25, 1)).await;
        let err = next_frame(&mut ws).await;
        assert_eq!(err["type"], "error", "no command without a reserved number: {err}");
        assert_eq!(err["code"], "internal", "{err}");
        assert!(!err["message"].as_str().unwrap().contains(DETAIL), "{err}");
    }
    let view = t.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert_eq!(view["counters"]["commands"], 0, "{view}");
    // Storage back: the next observation reserves and is answered, from number 0.
    sqlx::query("DROP TRIGGER fail_reservations").execute(&mut db).await.unwrap();
    send(&mut ws, &observation(1.0, 1)).await;
    let command = next_of(&mut ws, "command").await;
    assert_eq!(command["seq"], 0, "{command}");
    let reserved: i64 = sqlx::query_scalar("SELECT seq_reserved FROM episodes WHERE id = ?")
        .bind(&id)
        .fetch_one(&mut db)
        .await
        .unwrap();
    assert!(reserved > 0, "the number issued was reserved first ({reserved})");
    t.server.shutdown().await;
}
