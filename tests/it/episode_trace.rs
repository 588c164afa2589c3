//! "Why did the robot do that?": an episode run by a language-backed method shows its latest
//! language cycle — the LNM's prompt and parsed answer, the LFM's graph of thoughts when it ran — in
//! `GET /v1/episodes/{id}`; a baseline shows none.

use crate::common;

use serde_json::json;

#[tokio::test]
async fn a_language_method_exposes_its_latest_cycle_and_a_baseline_does_not() {
    let srv = common::start().await;
    let (id, token, _) = srv
        .create(json!({"task": "p2p", "goal": {"x": 5.0, "y": 0.0}, "method": "sa-lnm", "mode": "lockstep"}))
        .await;
    let mut ws = srv.ws(&id, &token).await;
    for k in 0..3 {
        common::send(&mut ws, &common::observation(k as f64 * 0.25, 2)).await;
        let cmd = common::next_of(&mut ws, "command").await;
        assert!(cmd["sources"]["lm"].is_array(), "lockstep commands carry a_LM: {cmd}");
    }
    let view = srv.get_json(&format!("/v1/episodes/{id}"), &token).await;
    let trace = &view["trace"];
    assert_eq!(trace["t"], 0.5, "the latest cycle: {view}");
    assert_eq!(trace["lnm"]["block"], "lnm");
    assert_eq!(trace["lnm"]["backend"], "offline planner");
    assert!(trace["lnm"]["parsed"].is_object(), "the planner's scoring is shown");
    assert_eq!(trace["weights"], json!([0.0, 1.0]), "the LNM alone");

    let (id, token) = srv.create_p2p().await;
    let mut ws = srv.ws(&id, &token).await;
    common::send(&mut ws, &common::observation(0.0, 1)).await;
    common::next_of(&mut ws, "command").await;
    let view = srv.get_json(&format!("/v1/episodes/{id}"), &token).await;
    assert!(view.get("trace").is_none(), "orca has no language cycle: {view}");
}
