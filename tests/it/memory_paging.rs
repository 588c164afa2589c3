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
