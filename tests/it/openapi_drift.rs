//! The committed `openapi/openapi.json` is exactly what the server serves at `/openapi.json`.
//! After an intended API change, regenerate it with
//! `SALM_UPDATE_OPENAPI=1 cargo test --test it openapi_drift` and commit the file.

use crate::common;

use serde_json::Value;

const COMMITTED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json");

#[tokio::test]
async fn the_committed_openapi_document_matches_the_served_one() {
    let t = common::start().await;
    let served: Value = t.http.get(t.url("/openapi.json")).send().await.unwrap().json().await.unwrap();
    assert!(served["openapi"].as_str().unwrap().starts_with("3.1"), "OpenAPI 3.1");
    for frame in [
        "ClientFrame",
        "ClientFrameObservation",
        "ClientFrameFeedback",
        "ServerFrame",
        "ServerFrameCommand",
        "ServerFrameGuidance",
        "ServerFrameError",
        "WatchFrame",
        "WatchFrameHello",
        "WatchFrameStep",
        "WatchFrameGuidance",
        "WatchFrameFeedback",
        "WatchFrameSkipped",
        "WatchFrameError",
    ] {
        assert!(served["components"]["schemas"].get(frame).is_some(), "{frame} schema is a component");
    }
    if std::env::var_os("SALM_UPDATE_OPENAPI").is_some() {
        std::fs::create_dir_all(std::path::Path::new(COMMITTED).parent().unwrap()).unwrap();
        std::fs::write(COMMITTED, serde_json::to_string_pretty(&served).unwrap() + "\n").unwrap();
    }
    let committed: Value = serde_json::from_str(
        &std::fs::read_to_string(COMMITTED).expect("openapi/openapi.json exists (see this file's header)"),
    )
    .unwrap();
    assert!(
        committed == served,
        "openapi/openapi.json is stale: run `SALM_UPDATE_OPENAPI=1 cargo test --test it openapi_drift`"
    );
    assert_eq!(served, serde_json::to_value(salm::api::openapi()).unwrap(), "served = generated");
    t.server.shutdown().await;
}
