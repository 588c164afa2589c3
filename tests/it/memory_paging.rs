//! Guidance versions and feedback are paged like steps: a `memory` page holds at most `limit` of
//! each list, and following the `next_*` cursors returns every row once, in order.

use crate::common;

use serde_json::json;

#[tokio::test]
async fn versions_and_feedback_come_in_pages_of_limit() {
    let t = common::start().await;
    let (id, token, _) = t.create(json!({"task": "p2p", "method": "orca"})).await;
    for speed in ["0.5", "0.6", "0.7", "0.4", "0.3"] {
        let resp = t
            .http
            .post(t.url(&format!("/v1/episodes/{id}/feedback")))
            .bearer_auth(&token)
            .json(&json!({"text": format!("max speed {speed}")}))
            .send()
            .await
            .unwrap();
        assert_eq!(resp.status(), 200);
    }
    // Each list pages on its own cursor.
    let page = |query: String| {
        let (t, id, token) = (&t, &id, &token);
        async move { t.get_json(&format!("/v1/episodes/{id}/memory?limit=2{query}"), token).await }
    };
    let (mut versions, mut after, mut pages) = (Vec::new(), String::new(), 0);
    loop {
        let p = page(after.clone()).await;
        let rows = p["guidance_versions"].as_array().unwrap();
        assert!(
            rows.len() <= 2 && p["feedback"].as_array().unwrap().len() <= 2,
            "at most `limit` of each: {p}"
        );
        versions.extend(rows.iter().map(|v| v["version"].as_u64().unwrap()));
        pages += 1;
        match p["next_versions_after"].as_u64() {
            Some(v) => after = format!("&versions_after={v}"),
            None => break,
        }
        assert!(pages < 10, "the cursor ends");
    }
    let (mut feedback, mut after) = (Vec::new(), String::new());
    loop {
        let p = page(after.clone()).await;
        feedback.extend(
            p["feedback"].as_array().unwrap().iter().map(|f| f["text"].as_str().unwrap().to_string()),
        );
        match p["next_feedback_after"].as_i64() {
            Some(f) => after = format!("&feedback_after={f}"),
            None => break,
        }
        assert!(feedback.len() < 20, "the cursor ends");
    }
    assert_eq!(versions, [1, 2, 3, 4, 5, 6], "every version once, in order");
    assert_eq!(
        feedback,
        ["max speed 0.5", "max speed 0.6", "max speed 0.7", "max speed 0.4", "max speed 0.3"]
    );
    t.server.shutdown().await;
}

#[tokio::test]
async fn a_steps_cursor_past_every_step_returns_none_and_never_wraps_to_the_start() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    for i in 0..3 {
        common::send(&mut ws, &common::observation(f64::from(i) * 0.25, 1)).await;
        common::next_of(&mut ws, "command").await;
    }
    let steps = |after: &str| {
        let (t, id, token) = (&t, &id, &token);
        let path = format!("/v1/episodes/{id}/memory?after={after}");
        async move { t.get_json(&path, token).await["steps"].as_array().unwrap().len() }
    };
    assert_eq!(steps("0").await, 2);
    for past in ["2", "9223372036854775807", "9223372036854775808", "18446744073709551615"] {
        assert_eq!(steps(past).await, 0, "after={past}");
    }
    t.server.shutdown().await;
}

#[tokio::test]
async fn the_console_asks_for_the_steps_after_the_last_command_not_for_a_wrapping_cursor() {
    let t = common::start().await;
    let js = t.http.get(t.url("/console/console.js")).send().await.unwrap().text().await.unwrap();
    assert!(!js.contains("18446744073709551615"), "no cursor past 2^63 to mean `no steps`");
    assert!(js.contains("&after=${episode.last_command.seq}"), "the timeline pages after the last command");
    t.server.shutdown().await;
}
