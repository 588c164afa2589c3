//! Property: whatever observation frame arrives (extreme, non-finite, malformed numbers), the server
//! does not panic, answers every frame, and every velocity it sends is finite and within the
//! active speed limit.

use crate::common;

use common::{next_frame, send_text};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

/// A number as it may appear on the wire: ordinary, extreme, or not a JSON number at all.
fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => (-20.0f64..20.0).prop_map(|v| format!("{v}")),
        1 => any::<f64>().prop_map(|v| format!("{v:e}")),
        1 => Just("1e999".to_string()),
        1 => Just("-1e999".to_string()),
        1 => Just("NaN".to_string()),
        1 => Just("0".to_string()),
    ]
}

fn agent() -> impl Strategy<Value = [String; 5]> {
    let radius = prop_oneof![3 => (0.05f64..1.0).prop_map(|v| v.to_string()).boxed(), 1 => number().boxed()];
    [number().boxed(), number().boxed(), number().boxed(), number().boxed(), radius.boxed()]
}

fn frame() -> impl Strategy<Value = String> {
    (number(), agent(), prop::collection::vec(agent(), 0..12)).prop_map(|(t, r, humans)| {
        let humans: Vec<String> = humans
            .iter()
            .enumerate()
            .map(|(i, h)| {
                format!(r#"{{"id":{i},"px":{},"py":{},"vx":{},"vy":{},"radius":{}}}"#, h[0], h[1], h[2], h[3], h[4])
            })
            .collect();
        format!(
            r#"{{"type":"observation","t":{t},"robot":{{"px":{},"py":{},"vx":{},"vy":{},"radius":{}}},"humans":[{}]}}"#,
            r[0],
            r[1],
            r[2],
            r[3],
            r[4],
            humans.join(",")
        )
    })
}

#[test]
fn every_command_is_finite_and_within_the_speed_limit_whatever_the_observation() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (t, ws) = rt.block_on(async {
        let t = common::start().await;
        let (_, token, created) = t
            .create(serde_json::json!({"task": "p2p", "goal": {"x": 3.0, "y": 1.0}, "method": "orca",
                                        "preferences": {"max_speed": 0.7}}))
            .await;
        let ws = t.ws(created["id"].as_str().unwrap(), &token).await;
        (t, ws)
    });
    let ws = std::cell::RefCell::new(ws);
    let mut runner = TestRunner::new(Config { cases: 128, ..Config::default() });
    runner
        .run(&frame(), |text| {
            let mut ws = ws.borrow_mut();
            let reply = rt.block_on(async {
                send_text(&mut ws, text.clone()).await;
                next_frame(&mut ws).await
            });
            match reply["type"].as_str() {
                Some("command") => {
                    let (vx, vy) = (reply["vx"].as_f64().unwrap(), reply["vy"].as_f64().unwrap());
                    prop_assert!(vx.is_finite() && vy.is_finite(), "{reply}");
                    prop_assert!(vx.hypot(vy) <= 0.7 + 1e-9, "{reply}");
                }
                Some("error") => prop_assert!(reply["code"].is_string()),
                other => prop_assert!(false, "unexpected reply {other:?} to {text}"),
            }
            Ok(())
        })
        .unwrap();
    rt.block_on(t.server.shutdown());
}
