//! The output of a scripted LNM in tests: a fixed velocity with a trace that names the script.

use salm::llm::BlockTrace;
use salm::lnm::LnmOutput;

pub fn output(backend: &str, [vx, vy]: [f64; 2], latency_ms: f64) -> LnmOutput {
    let trace = BlockTrace {
        block: "lnm".into(),
        backend: backend.into(),
        prompt: None,
        raw_answer: None,
        parsed: serde_json::Value::Null.into(),
        started_at_ms: 0,
        latency_ms,
    };
    LnmOutput { velocity: crowdsim::Vec2::new(vx, vy), trace }
}
