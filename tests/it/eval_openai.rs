//! `salm eval --method sa-lnm` with the openai backend pointed at a scripted OpenAI-compatible
//! server on 127.0.0.1: the guidance parser and the LNM both go over real HTTP, and the episode is
//! scored like any other.

use crate::support::scripted_llm as scripted;

use scripted::{Reply, ScriptedLlm};
use serde_json::{Value, json};

const SCENARIO: &str = r#"
[robot]
start = [0.0, -3.0]
goal = [0.0, 2.0]
[[humans]]
start = [20.0, 20.0]
goal = [20.0, 20.0]
"#;

/// A "model" that would understand the one request (the grammar reads it first) and always walks
/// north.
fn script(body: &Value, _: usize) -> Reply {
    let schema = body["response_format"]["json_schema"]["name"].as_str().unwrap_or_default();
    let content = match schema {
        "guidance_patch" => json!({
            "understood": "go to (0, 2)", "task": null, "goal": {"x": 0.0, "y": 2.0}, "landmark": null,
            "social_distance_m": null, "max_speed": null, "norm": null, "follow_distance_m": null,
        }),
        "lnm_velocity" => json!({"vx": 0.0, "vy": 0.8}),
        other => panic!("unexpected schema {other}"),
    };
    Reply::content(&content.to_string())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sa_lnm_runs_on_an_openai_compatible_backend() {
    let llm = ScriptedLlm::start_fn(script).await;
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("lone.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let json = dir.path().join("out.json");
    let out = tokio::process::Command::new(env!("CARGO_BIN_EXE_salm"))
        .args(["eval", "--method", "sa-lnm", "--episodes", "1", "--llm", "openai", "--llm-model", "scripted"])
        .args(["--llm-preset", "vllm", "--llm-base-url", &llm.base_url])
        .arg("--scenario")
        .arg(&scenario)
        .arg("--json")
        .arg(&json)
        .output()
        .await
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["parser"], "openai");
    assert_eq!(report["sr"], 1.0, "{report}");
    let received = llm.received();
    let schemas: Vec<String> = received
        .iter()
        .map(|r| r.body["response_format"]["json_schema"]["name"].as_str().unwrap_or_default().to_string())
        .collect();
    // The grammar reads every sentence the simulator says, so the model is asked none of them.
    assert!(!schemas.iter().any(|s| s == "guidance_patch"), "{schemas:?}");
    assert!(schemas.iter().filter(|s| *s == "lnm_velocity").count() >= 5, "{schemas:?}");
    assert!(received.iter().all(|r| r.body["model"] == "scripted"));
}
