//! Compact-JSON grammars for llama.cpp's `grammar` parameter (GBNF), built from the blocks' JSON
//! schemas. llama.cpp's own schema converter admits any whitespace and any number of digits, and
//! a small model on a CPU spends its few dozen tokens a second writing them ("0.29273017683845604",
//! indentation); these grammars admit one layout only (no whitespace, properties in the schema's
//! `required` order) and numbers with at most three integer digits and two decimals, which every
//! value the blocks take fits (metres, m/s, weights in [0, 1]). A velocity answer is then about 13
//! tokens instead of 20-30.
//!
//! The subset covered is what the blocks' schemas use: an object whose properties are numbers,
//! strings (with `maxLength`), string enums, objects of the same kind, each optionally `null`
//! (`"type": [.., "null"]` or `anyOf` with `{"type": "null"}`). Anything else is `None`, and the
//! client sends the JSON schema instead.

use std::fmt::Write;

use serde_json::Value;

/// The longest free text allowed where a schema gives no `maxLength`.
const TEXT_CHARS: u64 = 240;

/// The GBNF grammar for `schema`, or `None` when it uses something outside the subset above.
pub fn for_schema(schema: &Value) -> Option<String> {
    let mut rules = Vec::new();
    let root = object(schema, &mut rules)?;
    let mut out = format!("root ::= {root}\n");
    for (name, body) in rules {
        let _ = writeln!(out, "{name} ::= {body}");
    }
    out.push_str("num ::= \"-\"? [0-9] [0-9]? [0-9]? (\".\" [0-9] [0-9]?)?\n");
    out.push_str("char ::= [^\"\\\\\\x7F\\x00-\\x1F]\n");
    Some(out)
}

/// `"..."` as a GBNF literal.
fn literal(s: &str) -> String {
    let escaped = s.replace('\\', "\\\\").replace('"', "\\\"");
    format!("\"{escaped}\"")
}

fn object(schema: &Value, rules: &mut Vec<(String, String)>) -> Option<String> {
    let props = schema.get("properties")?.as_object()?;
    let required: Vec<&str> = schema.get("required")?.as_array()?.iter().filter_map(Value::as_str).collect();
    if required.len() != props.len() || required.is_empty() {
        return None;
    }
    let mut parts = Vec::new();
    for (i, name) in required.iter().enumerate() {
        let key = format!("{}\"{name}\":", if i == 0 { "{" } else { "," });
        parts.push(literal(&key));
        parts.push(value(props.get(*name)?, rules)?);
    }
    parts.push(literal("}"));
    Some(format!("({})", parts.join(" ")))
}

fn value(schema: &Value, rules: &mut Vec<(String, String)>) -> Option<String> {
    if let Some(any) = schema.get("anyOf").and_then(Value::as_array) {
        let alts: Option<Vec<String>> = any.iter().map(|s| value(s, rules)).collect();
        return Some(format!("({})", alts?.join(" | ")));
    }
    let (kind, nullable) = match schema.get("type")? {
        Value::String(t) => (t.as_str(), false),
        Value::Array(ts) => {
            let ts: Vec<&str> = ts.iter().filter_map(Value::as_str).collect();
            match ts.as_slice() {
                [t, "null"] | ["null", t] => (*t, true),
                [t] => (*t, false),
                _ => return None,
            }
        }
        _ => return None,
    };
    let body = match kind {
        "null" => return Some(literal("null")),
        "number" => "num".to_string(),
        "string" => match schema.get("enum").and_then(Value::as_array) {
            Some(options) => {
                let alts: Vec<String> =
                    options.iter().filter_map(Value::as_str).map(|o| literal(&format!("\"{o}\""))).collect();
                if alts.is_empty() {
                    return None;
                }
                format!("({})", alts.join(" | "))
            }
            None => {
                let max = schema.get("maxLength").and_then(Value::as_u64).unwrap_or(TEXT_CHARS);
                format!("\"\\\"\" char{{0,{max}}} \"\\\"\"")
            }
        },
        "object" => {
            let name = format!("obj{}", rules.len());
            let body = object(schema, rules)?;
            rules.push((name.clone(), body));
            name
        }
        _ => return None,
    };
    Some(if nullable { format!("({body} | \"null\")") } else { body })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_velocity_schema_becomes_one_compact_layout() {
        let g = for_schema(&json!({
            "type": "object",
            "properties": {"vx": {"type": "number"}, "vy": {"type": "number"}},
            "required": ["vx", "vy"],
            "additionalProperties": false,
        }))
        .unwrap();
        assert!(g.starts_with("root ::= (\"{\\\"vx\\\":\" num \",\\\"vy\\\":\" num \"}\")\n"), "{g}");
        assert!(g.contains("num ::="));
    }

    #[test]
    fn nullable_enums_nested_objects_and_bounded_text_are_covered() {
        let g = for_schema(&json!({
            "type": "object",
            "properties": {
                "understood": {"type": "string", "maxLength": 60},
                "norm": {"type": ["string", "null"], "enum": ["a", "b", null]},
                "goal": {"anyOf": [
                    {"type": "object", "properties": {"x": {"type": "number"}}, "required": ["x"]},
                    {"type": "null"},
                ]},
                "d": {"type": ["number", "null"]},
            },
            "required": ["understood", "norm", "goal", "d"],
        }))
        .unwrap();
        assert!(g.contains("char{0,60}"), "{g}");
        assert!(g.contains("(\"\\\"a\\\"\" | \"\\\"b\\\"\") | \"null\""), "{g}");
        assert!(g.contains("obj0 ::= (\"{\\\"x\\\":\" num \"}\")"), "{g}");
        assert!(g.contains("(num | \"null\")"), "{g}");
    }

    #[test]
    fn anything_outside_the_subset_is_left_to_the_json_schema() {
        assert!(for_schema(&json!({"type": "array"})).is_none());
        let optional = json!({"type": "object", "properties": {"a": {"type": "number"}}, "required": []});
        assert!(for_schema(&optional).is_none());
        let boolean = json!({"type": "object", "properties": {"a": {"type": "boolean"}}, "required": ["a"]});
        assert!(for_schema(&boolean).is_none());
    }
}
