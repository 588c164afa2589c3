//! The documented examples are a run that this test replays. In README.md and docs/server.md, a
//! `<!-- tour N -->` line before a shell block makes it step N of that file's tour: a `curl` call,
//! or a `websocat` session fed by `printf` lines. The tour runs in step order against a fresh
//! server, and each answer is compared with the JSON block that follows the step in the document:
//! the same fields (an object or array holding `...` may leave some out), the same types, and the
//! same values where they are deterministic (not tokens, latencies or clock readings; the ids the
//! document shows stand for the ids this run gets). A change of behaviour then fails here instead
//! of silently aging the docs.

use std::collections::BTreeMap;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use salm::config::Secret;
use serde_json::Value;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

use crate::common;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Values no two runs share: compared by type only.
const VOLATILE: &[&str] =
    &["token", "watch_token", "created_at_ms", "ended_at_ms", "received_at_ms", "latency_us"];

/// One step of a tour: the shell block after its marker and the JSON block after that.
#[derive(Debug)]
struct Step {
    n: u32,
    line: usize,
    shell: String,
    expect: String,
}

/// The code blocks of a markdown text: (language, text, line of the opening fence).
fn blocks(md: &str) -> Vec<(String, String, usize)> {
    let mut out = Vec::new();
    let mut open: Option<(String, Vec<&str>, usize)> = None;
    for (i, line) in md.lines().enumerate() {
        match &mut open {
            None if line.starts_with("```") => open = Some((line[3..].trim().to_string(), Vec::new(), i + 1)),
            None => {}
            Some(_) if line.starts_with("```") => {
                let (lang, lines, at) = open.take().expect("open");
                out.push((lang, lines.join("\n"), at));
            }
            Some((_, lines, _)) => lines.push(line),
        }
    }
    out
}

/// The tour of a document, in step order.
fn tour(md: &str) -> Vec<Step> {
    let lines: Vec<&str> = md.lines().collect();
    let code = blocks(md);
    let mut steps = Vec::new();
    for (k, (lang, shell, at)) in code.iter().enumerate() {
        // The marker is the last non-blank line before the fence.
        let marker = lines[..at - 1].iter().rev().find(|l| !l.trim().is_empty());
        let Some(n) = marker.and_then(|l| l.trim().strip_prefix("<!-- tour ")?.strip_suffix(" -->")) else {
            continue;
        };
        assert_eq!(lang, "sh", "line {at}: a tour step is a shell block");
        let (next_lang, expect, _) =
            code.get(k + 1).unwrap_or_else(|| panic!("line {at}: no answer after the step"));
        assert_eq!(next_lang, "json", "line {at}: the step's answer is the next block, in JSON");
        steps.push(Step { n: n.parse().unwrap(), line: *at, shell: shell.clone(), expect: expect.clone() });
    }
    steps.sort_by_key(|s| s.n);
    steps
}

/// Shell words, as far as the examples use them: quotes, `\` line continuations, `#` comments.
fn words(shell: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut word: Option<String> = None;
    let mut chars = shell.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\\' if chars.peek() == Some(&'\n') => {
                chars.next();
            }
            '\'' | '"' => {
                let w = word.get_or_insert_with(String::new);
                for d in chars.by_ref() {
                    if d == c {
                        break;
                    }
                    w.push(d);
                }
            }
            '#' if word.is_none() => {
                for d in chars.by_ref() {
                    if d == '\n' {
                        break;
                    }
                }
            }
            c if c.is_whitespace() => out.extend(word.take()),
            c => word.get_or_insert_with(String::new).push(c),
        }
    }
    out.extend(word);
    out
}

/// The document's JSON with its `...` elisions as markers: `"...": "..."` in an object, `"..."` in
/// an array.
fn expected(text: &str) -> Value {
    let mut out = String::with_capacity(text.len());
    let mut stack = Vec::new();
    let mut in_string = false;
    let chars: Vec<char> = text.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if in_string {
            out.push(c);
            if c == '\\' {
                out.push(chars[i + 1]);
                i += 1;
            } else if c == '"' {
                in_string = false;
            }
        } else if c == '.' && chars.get(i + 1) == Some(&'.') && chars.get(i + 2) == Some(&'.') {
            out.push_str(if stack.last() == Some(&'{') { r#""...": "...""# } else { r#""...""# });
            i += 2;
        } else {
            match c {
                '"' => in_string = true,
                '{' | '[' => stack.push(c),
                '}' | ']' => drop(stack.pop()),
                _ => {}
            }
            out.push(c);
        }
        i += 1;
    }
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("not JSON with elisions ({e}): {out}"))
}

/// Where `got` differs from what the document shows, each difference pushed to `out`.
fn differ(doc: &Value, got: &Value, at: &str, key: &str, out: &mut Vec<String>) {
    let elided = |v: &Value| v.as_str() == Some("...");
    match (doc, got) {
        (Value::Object(d), Value::Object(g)) => {
            for (k, dv) in d.iter().filter(|(k, _)| *k != "...") {
                match g.get(k) {
                    Some(gv) => differ(dv, gv, &format!("{at}.{k}"), k, out),
                    None => out.push(format!("{at}.{k}: documented, not answered")),
                }
            }
            if !d.contains_key("...") {
                for extra in g.keys().filter(|k| !d.contains_key(*k)) {
                    out.push(format!("{at}.{extra}: answered, not documented (or elided with `...`)"));
                }
            }
        }
        (Value::Array(d), Value::Array(g)) => {
            let open = d.last().is_some_and(elided);
            let shown: Vec<&Value> = d.iter().filter(|v| !elided(v)).collect();
            if g.len() < shown.len() || (!open && g.len() != shown.len()) {
                out.push(format!("{at}: {} items documented, {} answered: {got}", shown.len(), g.len()));
            }
            for (i, (dv, gv)) in shown.iter().zip(g).enumerate() {
                differ(dv, gv, &format!("{at}[{i}]"), key, out);
            }
        }
        (Value::Number(d), Value::Number(g)) if !VOLATILE.contains(&key) => {
            let (d, g) = (d.as_f64().unwrap(), g.as_f64().unwrap());
            if (d - g).abs() > 1e-9 * d.abs().max(1.0) {
                out.push(format!("{at}: documented {d}, answered {g}"));
            }
        }
        (Value::String(d), Value::String(g)) if !VOLATILE.contains(&key) && d != g => {
            out.push(format!("{at}: documented {d:?}, answered {g:?}"));
        }
        (d, g) if std::mem::discriminant(d) != std::mem::discriminant(g) => {
            out.push(format!("{at}: documented {d}, answered {g}"));
        }
        _ => {}
    }
}

/// What one tour has learnt: the document's ids and tokens, and this run's.
struct Run<'a> {
    t: &'a common::TestServer,
    /// The document's value of each placeholder, and this run's.
    names: BTreeMap<String, (String, String)>,
}

impl Run<'_> {
    fn expand(&self, word: &str) -> String {
        let mut w = word.replace("$B", &self.t.base);
        for (name, (_, ours)) in &self.names {
            w = w.replace(&format!("${name}"), ours);
        }
        self.ours(&w)
    }

    /// The document's text with its ids and tokens replaced by this run's.
    fn ours(&self, text: &str) -> String {
        let mut text = text.to_string();
        for (doc, ours) in self.names.values() {
            text = text.replace(doc.as_str(), ours);
        }
        text
    }

    async fn curl(&self, words: &[String]) -> Value {
        let (mut method, mut url, mut headers, mut body) = ("GET".to_string(), None, Vec::new(), None);
        let mut it = words.iter().skip(1).map(|w| self.expand(w));
        while let Some(w) = it.next() {
            match w.as_str() {
                "-X" => method = it.next().unwrap(),
                "-H" => headers.push(it.next().unwrap()),
                "-d" => body = it.next(),
                flag if flag.starts_with('-') => {}
                other => url = Some(other.to_string()),
            }
        }
        if body.is_some() && method == "GET" {
            method = "POST".into();
        }
        let url = url.expect("a URL");
        let mut req = self.t.http.request(method.parse().unwrap(), &url);
        for h in headers {
            let (k, v) = h.split_once(':').unwrap();
            req = req.header(k.trim(), v.trim());
        }
        if let Some(b) = body {
            req = req.body(b);
        }
        let resp = req.send().await.unwrap();
        resp.json().await.unwrap_or_else(|e| panic!("{url}: the answer is not JSON: {e}"))
    }

    /// A `printf '%s\n' 'frame' ... | websocat URL -H=...` session: the frames are sent in order and
    /// the answers read until `want` have come (and a moment more, to see that no more come).
    async fn websocat(&self, shell: &str, want: usize) -> Vec<Value> {
        let words = words(shell);
        let frames: Vec<String> = words.iter().filter(|w| w.starts_with('{')).cloned().collect();
        let url = words.iter().find(|w| w.starts_with("ws://")).map(|w| self.expand(w)).expect("a ws:// URL");
        let mut req = url.into_client_request().unwrap();
        if let Some(h) = words.iter().find_map(|w| w.strip_prefix("-H=")) {
            let (k, v) = h.split_once(':').unwrap();
            let name: tokio_tungstenite::tungstenite::http::HeaderName = k.trim().parse().unwrap();
            req.headers_mut().insert(name, self.expand(v.trim()).parse().unwrap());
        }
        let (mut ws, _) = tokio_tungstenite::connect_async(req).await.expect("the example's socket opens");
        for f in frames {
            ws.send(Message::Text(f.into())).await.unwrap();
        }
        let mut got = Vec::new();
        while let Ok(Some(Ok(msg))) = tokio::time::timeout(Duration::from_millis(500), ws.next()).await {
            if let Message::Text(t) = msg {
                got.push(serde_json::from_str(t.as_str()).unwrap());
            }
        }
        assert!(got.len() >= want, "{} frames answered, {want} documented: {got:?}", got.len());
        // Interrupted, as the example's reader is before the next step.
        let _ = ws.close(None).await;
        tokio::time::sleep(Duration::from_millis(100)).await;
        got
    }
}

/// Runs the tour of `file` against a fresh server, returning every difference found.
async fn replay(file: &str) -> Vec<String> {
    let md = std::fs::read_to_string(format!("{ROOT}/{file}")).unwrap();
    let steps = tour(&md);
    assert!(!steps.is_empty(), "{file} has a tour");
    let t = common::start_with(|s| s.admin_token = Some(Secret("change-me".into()))).await;
    let mut run = Run { t: &t, names: BTreeMap::new() };
    // The documents' examples ran on the default address.
    run.names.insert("ADDR".into(), ("127.0.0.1:8080".into(), t.server.addr.to_string()));
    let mut diffs = Vec::new();
    for step in &steps {
        let at = format!("{file}:{} (step {})", step.line, step.n);
        let words = words(&step.shell);
        if words.iter().any(|w| w == "websocat") {
            let doc: Vec<Value> =
                step.expect.lines().filter(|l| !l.trim().is_empty()).map(expected).collect();
            let mut got = run.websocat(&step.shell, doc.len()).await;
            // An `error` frame answers a refused frame as soon as it is read, so where it falls among
            // the episode's own frames depends on timing: compared apart, in order.
            let errors = |v: &mut Vec<Value>| {
                let (e, rest): (Vec<Value>, Vec<Value>) = v.drain(..).partition(|f| f["type"] == "error");
                *v = rest;
                e
            };
            let mut doc: Vec<Value> = doc.iter().map(|d| expected(&run.ours(&d.to_string()))).collect();
            let (doc_errors, got_errors) = (errors(&mut doc), errors(&mut got));
            for (d, g) in
                [(Value::Array(doc), Value::Array(got)), (Value::Array(doc_errors), Value::Array(got_errors))]
            {
                differ(&d, &g, &at, "", &mut diffs);
            }
            continue;
        }
        assert_eq!(
            words.first().map(String::as_str),
            Some("curl"),
            "{at}: a step is a curl or websocat call"
        );
        let got = run.curl(&words).await;
        let doc = expected(&step.expect);
        if run.names.len() == 1 {
            // The first step creates the episode the rest use: its id and token name this run's.
            for (name, key) in [("ID", "id"), ("TOKEN", "token"), ("WATCH", "watch_token")] {
                if let (Some(d), Some(g)) = (doc[key].as_str(), got[key].as_str()) {
                    run.names.insert(name.into(), (d.to_string(), g.to_string()));
                }
            }
        }
        let doc = expected(&run.ours(&step.expect));
        differ(&doc, &got, &at, "", &mut diffs);
    }
    t.server.shutdown().await;
    diffs
}

#[tokio::test]
async fn the_readme_and_server_docs_examples_are_what_a_fresh_server_answers() {
    let mut diffs = Vec::new();
    for file in ["docs/server.md", "README.md"] {
        diffs.extend(replay(file).await);
    }
    assert!(
        diffs.is_empty(),
        "the documented examples differ from what the server answers:\n{}",
        diffs.join("\n")
    );
}

#[test]
fn documented_json_may_elide_fields_and_items_but_not_change_them() {
    let diffs = |doc: &str, got: &Value, key: &str| {
        let mut out = Vec::new();
        differ(&expected(doc), got, "", key, &mut out);
        out
    };
    let got: Value = serde_json::json!({"a": 1, "b": {"c": "x", "d": 4}, "l": [1, 2, 3]});
    assert_eq!(diffs(r#"{"a": 1, "b": {"c": "x", ...}, "l": [1, 2, ...]}"#, &got, ""), Vec::<String>::new());
    assert!(
        diffs(r#"{"a": 1, "b": {"c": "x"}, "l": [1, 2, 3]}"#, &got, "")[0]
            .contains("answered, not documented")
    );
    assert!(diffs(r#"{"a": 2, ...}"#, &got, "")[0].contains("documented 2, answered 1"));
    assert!(diffs(r#"{"l": [1, 2], ...}"#, &got, "")[0].contains("2 items documented, 3 answered"));
    let stamp = serde_json::json!({"created_at_ms": 7});
    assert_eq!(diffs(r#"{"created_at_ms": 5}"#, &stamp, ""), Vec::<String>::new());
    assert_eq!(
        words("curl -s -X POST $B/x \\\n  -H 'A: b' -d '{\"t\": 1}'   # 202"),
        ["curl", "-s", "-X", "POST", "$B/x", "-H", "A: b", "-d", "{\"t\": 1}"]
    );
}
