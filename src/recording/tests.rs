//! The recording read back with the `mcap` crate's reader: its channels and schemas, one message
//! per row, and every stamp on the episode clock. The server's route and `salm eval --record` are
//! tested end to end in `tests/it/recording.rs`.

use std::collections::BTreeMap;

use crowdsim::{Field, Guidance, Observation, Task};
use serde_json::{Value, json};

use super::*;
use crate::control::Sources;
use crate::fusion::safety::SafetyRule;
use crate::memory::Channel;

fn observation(t: f64, x: f64) -> Observation {
    serde_json::from_value(json!({
        "t": t,
        "robot": {"px": x, "py": 0.0, "vx": 0.5, "vy": 0.0, "radius": 0.3},
        "humans": [{"id": 1, "px": 3.0, "py": 0.5, "vx": -0.5, "vy": 0.0, "radius": 0.3}],
    }))
    .unwrap()
}

fn step(seq: u64, t: f64, version: u32, stored_at_ms: i64) -> StepRow {
    StepRow {
        seq,
        t,
        observation: observation(t, 0.5 * t),
        guidance_version: version,
        sources: Sources { rl: Some([0.5, 0.0]), ..Sources::default() },
        vx: 0.5,
        vy: 0.0,
        linear_x: Some(0.0),
        linear_y: Some(0.0),
        angular_z: Some(0.0),
        safety: SafetyRule::None,
        latency_us: 40,
        created_at_ms: stored_at_ms,
    }
}

/// Three steps at 1000, 1250 and 1500 ms of storage time; a sentence at 1100 ms made version 2.
fn memory() -> EpisodeMemory {
    let mut g1 = Guidance::default_for(Task::P2p);
    g1.goal = Some(crowdsim::Point { x: 4.0, y: 0.0 });
    let mut g2 = g1.clone();
    g2.version = 2;
    g2.social_distance_m = 1.5;
    EpisodeMemory {
        id: "e1".into(),
        task: Task::P2p,
        method: "orca".into(),
        landmarks: BTreeMap::from([("door".into(), crowdsim::Point { x: 4.0, y: 0.0 })]),
        guidance_versions: vec![
            GuidanceVersionRow { version: 1, guidance: g1, feedback_id: None, created_at_ms: 900 },
            GuidanceVersionRow { version: 2, guidance: g2, feedback_id: Some(7), created_at_ms: 1100 },
        ],
        feedback: vec![FeedbackRow {
            id: 7,
            channel: Channel::Rest,
            text: "keep at least 1.5 m from people".into(),
            parser: "offline".into(),
            understood: "Understood: social distance 1.5 m.".into(),
            changed: vec![Field::SocialDistanceM],
            clamped: vec![],
            guidance_version: 2,
            error: None,
            received_at_ms: 1100,
        }],
        steps: vec![step(0, 10.0, 1, 1000), step(1, 10.25, 2, 1250), step(2, 10.5, 2, 1500)],
    }
}

/// `(topic, schema name, schema encoding, log time, publish time, JSON)` of every message, in the
/// file's order.
fn read_back(bytes: &[u8]) -> Vec<(String, String, String, u64, u64, Value)> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            assert_eq!(m.channel.message_encoding, "json");
            let schema = m.channel.schema.as_ref().expect("every channel has a schema");
            (
                m.channel.topic.clone(),
                schema.name.clone(),
                schema.encoding.clone(),
                m.log_time,
                m.publish_time,
                serde_json::from_slice(&m.data).unwrap(),
            )
        })
        .collect()
}

#[test]
fn a_recording_holds_one_message_per_row_on_its_channel_stamped_with_the_episode_clock() {
    let memory = memory();
    let bytes = write(&memory).unwrap();
    let messages = read_back(&bytes);
    let on = |topic: &str| messages.iter().filter(|m| m.0 == topic).collect::<Vec<_>>();
    for (topic, schema) in [
        (topic::SCENE, "foxglove.SceneUpdate"),
        (topic::ROBOT_POSE, "foxglove.PoseInFrame"),
        (topic::OBSERVATIONS, "salm.Observation"),
        (topic::COMMANDS, "salm.Command"),
    ] {
        let got = on(topic);
        assert_eq!(got.len(), 3, "{topic}: one per step");
        assert!(got.iter().all(|m| m.1 == schema && m.2 == "jsonschema"), "{topic}");
        let stamps: Vec<u64> = got.iter().map(|m| m.3).collect();
        assert_eq!(stamps, [10_000_000_000, 10_250_000_000, 10_500_000_000], "{topic}: the steps' t");
    }
    let commands = on(topic::COMMANDS);
    assert_eq!(commands[1].5["seq"], 1);
    assert_eq!(commands[1].5["sources"]["rl"], json!([0.5, 0.0]));
    assert!(commands[1].5.get("observation").is_none(), "the observation has its own channel");
    assert_eq!(on(topic::OBSERVATIONS)[2].5["robot"]["px"], 5.25);

    // Version 1 (before any step) is stamped with the first step, the sentence and version 2 with
    // the first step stored after them, and both come before that step's messages.
    let guidance = on(topic::GUIDANCE);
    assert_eq!(
        guidance.iter().map(|m| (m.5["version"].as_u64().unwrap(), m.3)).collect::<Vec<_>>(),
        [(1, 10_000_000_000), (2, 10_250_000_000)]
    );
    let feedback = on(topic::FEEDBACK);
    assert_eq!(feedback.len(), 1);
    assert_eq!(
        (feedback[0].3, feedback[0].5["text"].as_str().unwrap()),
        (10_250_000_000, "keep at least 1.5 m from people")
    );
    let first_at =
        |topic: &str, stamp: u64| messages.iter().position(|m| m.0 == topic && m.3 == stamp).unwrap();
    assert!(first_at(topic::FEEDBACK, 10_250_000_000) < first_at(topic::COMMANDS, 10_250_000_000));
    assert!(first_at(topic::GUIDANCE, 10_250_000_000) < first_at(topic::SCENE, 10_250_000_000));

    assert!(messages.windows(2).all(|w| w[0].3 <= w[1].3), "written in stamp order");
    assert!(messages.iter().all(|m| m.3 == m.4), "publish time is the log time");

    // The second step was decided under version 2: its ring is 1.5 m from the robot's edge.
    let scene = &on(topic::SCENE)[1].5;
    let robot = &scene["entities"][0];
    let (x, y) = (
        robot["lines"][0]["points"][0]["x"].as_f64().unwrap(),
        robot["lines"][0]["points"][0]["y"].as_f64().unwrap(),
    );
    assert!(((x - 5.125).hypot(y) - 1.8).abs() < 1e-9, "({x}, {y})");
    let ids: Vec<&str> =
        scene["entities"].as_array().unwrap().iter().map(|e| e["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["robot", "human/1", "goal", "landmarks"]);

    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
    assert_eq!(summary.stats.unwrap().message_count, messages.len() as u64);
    let index = &summary.metadata_indexes[0];
    let metadata = mcap::read::metadata(&bytes, index).unwrap();
    assert_eq!(metadata.name, EPISODE_METADATA);
    assert_eq!(metadata.metadata["id"], "e1");
    assert_eq!(metadata.metadata["method"], "orca");
}

#[test]
fn an_episode_without_steps_is_a_valid_recording_of_its_guidance_at_time_zero() {
    let mut memory = memory();
    memory.steps.clear();
    // Stored in the same millisecond as the sentence, as an episode created with an opening
    // request is.
    memory.guidance_versions[0].created_at_ms = 1100;
    let messages = read_back(&write(&memory).unwrap());
    let topics: Vec<(&str, u64)> = messages.iter().map(|m| (m.0.as_str(), m.3)).collect();
    // In storage order: version 1, then the sentence, then the version it made.
    assert_eq!(topics, [(topic::GUIDANCE, 0), (topic::FEEDBACK, 0), (topic::GUIDANCE, 0)]);
    assert_eq!(messages[0].5["version"], 1);
}

#[test]
fn every_reference_in_the_generated_schemas_resolves_within_the_schema() {
    fn refs<'v>(v: &'v Value, out: &mut Vec<&'v str>) {
        match v {
            Value::Object(map) => {
                if let Some(Value::String(r)) = map.get("$ref") {
                    out.push(r);
                }
                map.values().for_each(|v| refs(v, out));
            }
            Value::Array(items) => items.iter().for_each(|v| refs(v, out)),
            _ => {}
        }
    }
    for schema in [
        json_schema::<crowdsim::Observation>("salm.Observation"),
        command_schema(),
        json_schema::<GuidanceVersionRow>("salm.GuidanceVersion"),
        json_schema::<FeedbackRow>("salm.Feedback"),
    ] {
        let mut found = Vec::new();
        refs(&schema, &mut found);
        for r in found {
            let name = r.strip_prefix("#/$defs/").unwrap_or_else(|| panic!("{r} points into $defs"));
            assert!(schema["$defs"].get(name).is_some(), "{}: {r} is defined", schema["title"]);
        }
        assert_eq!(schema["type"], "object", "{}", schema["title"]);
    }
    let command = command_schema();
    assert!(command["properties"].get("observation").is_none());
    assert!(command["properties"].get("vx").is_some() && command["properties"].get("sources").is_some());
}
