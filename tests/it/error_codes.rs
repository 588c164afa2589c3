//! The documented error codes are exactly `ErrorCode`'s: docs/server.md's REST table (each row's
//! status the table's), its WebSocket table (exactly the codes an `error` frame may carry), and the
//! lists in the OpenAPI document's `error.code` and `error` frames' `code`.

use std::collections::BTreeSet;

use salm::episode::ErrorCode;
use serde_json::Value;

const SERVER_MD: &str = include_str!("../../docs/server.md");
const OPENAPI: &str = include_str!("../../openapi/openapi.json");

/// The words in backticks in `text`.
fn quoted(text: &str) -> Vec<&str> {
    text.split('`').skip(1).step_by(2).collect()
}

/// The rows of the table whose header line is `header` in the Errors section, as their cells.
fn table(header: &str) -> Vec<Vec<&'static str>> {
    let errors = SERVER_MD.split("\n## Errors\n").nth(1).expect("docs/server.md has an Errors section");
    let at =
        errors.find(&format!("\n{header}\n")).unwrap_or_else(|| panic!("no table `{header}` under Errors"));
    errors[at + 1..]
        .lines()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| l.trim_matches('|').split(" | ").map(str::trim).collect())
        .collect()
}

fn code(s: &str) -> ErrorCode {
    *ErrorCode::ALL
        .iter()
        .find(|c| c.as_str() == s)
        .unwrap_or_else(|| panic!("`{s}` is documented but no code"))
}

fn set(codes: impl Iterator<Item = ErrorCode>) -> BTreeSet<&'static str> {
    codes.map(ErrorCode::as_str).collect()
}

#[test]
fn docs_server_md_names_exactly_the_codes_with_their_statuses() {
    let mut documented = BTreeSet::new();
    for row in table("| status | `code` | when |") {
        let status: u16 = row[0].parse().unwrap_or_else(|_| panic!("a status in {row:?}"));
        for name in quoted(row[1]) {
            let c = code(name);
            // `elsewhere` is 503 where the other replica's address is unknown (`api::error`).
            let alt = c == ErrorCode::Elsewhere && status == 503;
            assert!(
                c.http_status() == Some(status) || alt,
                "`{c}` is documented as {status}, is {:?}",
                c.http_status()
            );
            documented.insert(c.as_str());
        }
    }
    let rest_only = set(ErrorCode::rest().filter(|c| !c.websocket()));
    assert!(
        rest_only.is_subset(&documented),
        "REST codes missing from the REST table: {:?}",
        &rest_only - &documented
    );
    let websocket: BTreeSet<_> =
        table("| `code` | when |").iter().map(|row| code(quoted(row[0])[0]).as_str()).collect();
    assert_eq!(websocket, set(ErrorCode::websocket_codes()), "the WebSocket table");
    documented.extend(&websocket);
    assert_eq!(documented, set(ErrorCode::ALL.iter().copied()), "the two tables together");
}

#[test]
fn the_openapi_document_lists_exactly_the_codes_of_each_channel() {
    let doc: Value = serde_json::from_str(OPENAPI).unwrap();
    let schemas = &doc["components"]["schemas"];
    let listed = |schema: &str| -> BTreeSet<&str> {
        let field = &schemas[schema]["properties"]["code"];
        assert_eq!(field["type"], "string", "{schema}.code stays a string for generated clients");
        quoted(field["description"].as_str().unwrap_or_else(|| panic!("{schema}.code has a description")))
            .into_iter()
            .map(|name| code(name).as_str())
            .collect()
    };
    assert_eq!(listed("ErrorDetail"), set(ErrorCode::rest()), "ErrorDetail.code");
    for frame in ["ServerFrameError", "WatchFrameError"] {
        assert_eq!(listed(frame), set(ErrorCode::websocket_codes()), "{frame}.code");
    }
}
