//! Every metric is named once, in `salm::metric_names`, and described: no `metrics::counter!`,
//! `gauge!` or `histogram!` in `src/` names one by a literal, docs/server.md's Metrics table lists
//! exactly the table's metrics with their kinds, and on a real server's `/metrics` every series is
//! one of them and carries its `# HELP` line.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use salm::metric_names::{self, ALL, Kind};
use serde_json::json;

use crate::common;
use crate::layering::rust_files;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

#[test]
fn no_metric_is_named_by_a_literal_outside_the_table() {
    let mut files = Vec::new();
    rust_files(&Path::new(ROOT).join("src"), &mut files);
    let mut literal = Vec::new();
    for file in files.iter().filter(|f| !f.ends_with("src/metric_names.rs")) {
        let text = std::fs::read_to_string(file).unwrap();
        for macro_ in ["counter!(", "gauge!(", "histogram!("] {
            for (at, _) in text.match_indices(macro_) {
                if text[at + macro_.len()..].trim_start().starts_with('"') {
                    let line = text[..at].lines().count();
                    literal.push(format!("{}:{line}", file.strip_prefix(ROOT).unwrap().display()));
                }
            }
        }
    }
    assert!(literal.is_empty(), "metrics named by a literal, not a `metric_names` constant: {literal:?}");
}

#[test]
fn docs_server_md_lists_exactly_the_metrics_with_their_kinds() {
    let doc = std::fs::read_to_string(Path::new(ROOT).join("docs/server.md")).unwrap();
    let section = doc.split("\n## Metrics\n").nth(1).expect("docs/server.md has a Metrics section");
    let listed: BTreeSet<(String, String)> = section
        .lines()
        .skip_while(|l| !l.starts_with("| metric |"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (cells[1].trim_matches('`').to_string(), cells[2].to_string())
        })
        .collect();
    let table: BTreeSet<(String, String)> =
        ALL.iter().map(|m| (m.name.to_string(), m.kind.as_str().to_string())).collect();
    assert_eq!(listed, table);
}

/// `# HELP` and `# TYPE` lines of a Prometheus text exposition, by metric name, and the names of
/// the series shown (a histogram's `_bucket`, `_sum` and `_count` under its own name).
fn exposition(text: &str) -> (BTreeMap<&str, &str>, BTreeMap<&str, &str>, BTreeSet<&str>) {
    let (mut help, mut kind, mut series) = (BTreeMap::new(), BTreeMap::new(), BTreeSet::new());
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# HELP ") {
            let (name, text) = rest.split_once(' ').unwrap_or((rest, ""));
            help.insert(name, text);
        } else if let Some(rest) = line.strip_prefix("# TYPE ") {
            let (name, k) = rest.split_once(' ').unwrap();
            kind.insert(name, k);
        } else if !line.is_empty() && !line.starts_with('#') {
            let name = line.split(['{', ' ']).next().unwrap();
            let family = ["_bucket", "_sum", "_count"]
                .iter()
                .find_map(|s| name.strip_suffix(s).filter(|f| kind.get(f) == Some(&"histogram")))
                .unwrap_or(name);
            series.insert(family);
        }
    }
    (help, kind, series)
}

#[tokio::test]
async fn every_series_on_metrics_is_a_named_metric_with_its_help_and_kind() {
    let t = common::start().await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;
    common::send(&mut ws, &common::observation(0.0, 2)).await;
    assert_eq!(common::next_of(&mut ws, "command").await["type"], "command");
    common::send_text(&mut ws, "{\"type\": \"teleport\"}".into()).await;
    assert_eq!(common::next_of(&mut ws, "error").await["code"], "bad_frame");
    let (_viewer, _) = t.watch(&id, &token).await;
    let feedback = t.url(&format!("/v1/episodes/{id}/feedback"));
    let fb = t.http.post(feedback).bearer_auth(&token).json(&json!({"text": "keep 1 m from people"}));
    assert_eq!(fb.send().await.unwrap().status(), 200);
    assert_eq!(t.http.get(t.url(&format!("/v1/episodes/{id}"))).send().await.unwrap().status(), 401);

    let text = t.http.get(t.url("/metrics")).send().await.unwrap().text().await.unwrap();
    let (help, kind, series) = exposition(&text);
    for name in series.iter().filter(|n| n.starts_with("salm_")) {
        let m = ALL.iter().find(|m| m.name == *name).unwrap_or_else(|| panic!("{name} is not in the table"));
        assert_eq!(help.get(name), Some(&m.help), "{name}'s # HELP");
        assert_eq!(kind.get(name), Some(&m.kind.as_str()), "{name}'s # TYPE");
    }
    for shown in [
        metric_names::EPISODES_ACTIVE,
        metric_names::WS_CONNECTIONS,
        metric_names::WATCH_CONNECTIONS,
        metric_names::OBSERVATIONS,
        metric_names::COMMAND_LATENCY,
        metric_names::FRAMES_REJECTED,
        metric_names::FEEDBACK,
        metric_names::HTTP_ERRORS,
    ] {
        assert!(series.contains(shown), "{shown} is on /metrics:\n{text}");
    }
    assert!(ALL.iter().any(|m| m.kind == Kind::Histogram));
    t.server.shutdown().await;
}
