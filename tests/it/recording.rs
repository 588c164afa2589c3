//! Recordings: `GET /v1/episodes/{id}/recording.mcap` of a driven episode, read back with the
//! `mcap` crate, holds exactly what the episode's memory page holds, on the documented channels
//! and schemas, stamped with the episode clock and in time order; it is opened with the same
//! tokens as the memory and refused with the same errors. `salm eval --record` writes the same
//! kind of file for every simulated episode.

use crate::common;

use std::collections::BTreeMap;
use std::process::Command;

use serde_json::{Value, json};

/// The topics and their schemas, as docs/server.md lists them.
const CHANNELS: [(&str, &str); 6] = [
    ("/scene", "foxglove.SceneUpdate"),
    ("/robot/pose", "foxglove.PoseInFrame"),
    ("/observations", "salm.Observation"),
    ("/commands", "salm.Command"),
    ("/guidance", "salm.GuidanceVersion"),
    ("/feedback", "salm.Feedback"),
];

struct Recorded {
    topic: String,
    log_time: u64,
    data: Value,
}

/// Every message of an MCAP file in the file's order, checking each channel's encodings and schema
/// on the way.
fn read(bytes: &[u8]) -> Vec<Recorded> {
    let schemas: BTreeMap<&str, &str> = CHANNELS.into_iter().collect();
    mcap::MessageStream::new(bytes)
        .expect("an MCAP file")
        .map(|m| {
            let m = m.expect("a readable message");
            let schema = m.channel.schema.as_ref().expect("a schema");
            assert_eq!(
                Some(&schema.name.as_str()),
                schemas.get(m.channel.topic.as_str()),
                "{}",
                m.channel.topic
            );
            assert_eq!(
                (schema.encoding.as_str(), m.channel.message_encoding.as_str()),
                ("jsonschema", "json")
            );
            let schema_text: Value = serde_json::from_slice(&schema.data).expect("the schema is JSON");
            assert_eq!(schema_text["title"], schema.name, "the schema names its type");
            assert_eq!(m.log_time, m.publish_time);
            Recorded {
                topic: m.channel.topic.clone(),
                log_time: m.log_time,
                data: serde_json::from_slice(&m.data).expect("the message is JSON"),
            }
        })
        .collect()
}

/// GET the recording of episode `id` with `token`.
async fn fetch(t: &common::TestServer, id: &str, token: &str) -> reqwest::Response {
    t.http.get(t.url(&format!("/v1/episodes/{id}/recording.mcap"))).bearer_auth(token).send().await.unwrap()
}

fn on<'r>(messages: &'r [Recorded], topic: &str) -> Vec<&'r Recorded> {
    messages.iter().filter(|m| m.topic == topic).collect()
}

fn nanos(t: &Value) -> u64 {
    (t.as_f64().unwrap() * 1e9).round() as u64
}

#[tokio::test]
async fn the_recording_of_a_driven_episode_holds_its_memory_on_the_episode_clock() {
    let t = common::start().await;
    let (id, token, _) = t
        .create(json!({"task": "p2p", "method": "orca", "request": "go to the door",
                       "landmarks": {"door": {"x": 4.0, "y": -2.5}}}))
        .await;
    let mut ws = t.ws(&id, &token).await;
    for i in 0..6 {
        if i == 3 {
            assert_eq!(t.say(&id, &token, "keep at least 1.5 m from people").await.status(), 200);
        }
        common::send(&mut ws, &common::observation(1.0 + f64::from(i) * 0.25, 2)).await;
        common::next_of(&mut ws, "command").await;
    }

    let resp = fetch(&t, &id, &token).await;
    assert_eq!(resp.status(), 200);
    assert_eq!(resp.headers()["content-type"], "application/octet-stream");
    assert_eq!(resp.headers()["content-disposition"], format!("attachment; filename=\"{id}.mcap\"").as_str());
    let bytes = resp.bytes().await.unwrap();
    let messages = read(&bytes);
    let memory = t.get_json(&format!("/v1/episodes/{id}/memory?limit=1000"), &token).await;
    let steps = memory["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 6);

    // One message per step on each step channel, at the step's `t`, in `seq` order.
    for topic in ["/scene", "/robot/pose", "/observations", "/commands"] {
        let got: Vec<u64> = on(&messages, topic).iter().map(|m| m.log_time).collect();
        let want: Vec<u64> = steps.iter().map(|s| nanos(&s["t"])).collect();
        assert_eq!(got, want, "{topic}");
    }
    // The rows as the memory serves them: a command is the stored step less its observation.
    for (m, step) in on(&messages, "/commands").iter().zip(steps) {
        let mut want = step.clone();
        want.as_object_mut().unwrap().remove("observation");
        assert_eq!(m.data, want);
    }
    for (m, step) in on(&messages, "/observations").iter().zip(steps) {
        assert_eq!(m.data, step["observation"]);
    }
    let versions = on(&messages, "/guidance");
    assert_eq!(
        versions.iter().map(|m| &m.data).collect::<Vec<_>>(),
        memory["guidance_versions"].as_array().unwrap().iter().collect::<Vec<_>>()
    );
    assert_eq!(versions.len(), 3, "defaults, the opening request, the sentence");
    let feedback = on(&messages, "/feedback");
    assert_eq!(
        feedback.iter().map(|m| &m.data).collect::<Vec<_>>(),
        memory["feedback"].as_array().unwrap().iter().collect::<Vec<_>>()
    );

    // The sentence said before the fourth observation is stamped with that step, before it.
    let said = feedback.iter().find(|m| m.data["channel"] == "rest").unwrap();
    assert_eq!(said.log_time, nanos(&steps[3]["t"]));
    assert_eq!(versions[2].log_time, nanos(&steps[3]["t"]));
    assert_eq!(steps[3]["guidance_version"], 3, "the fourth step was decided under it");
    let position =
        |topic: &str, at: u64| messages.iter().position(|m| m.topic == topic && m.log_time == at).unwrap();
    assert!(position("/feedback", said.log_time) < position("/commands", said.log_time));
    assert!(messages.windows(2).all(|w| w[0].log_time <= w[1].log_time), "in time order");

    // The scene draws the robot, both pedestrians and the landmark, and the ring of the guidance
    // each step was decided under.
    let scenes = on(&messages, "/scene");
    let ids: Vec<&str> =
        scenes[5].data["entities"].as_array().unwrap().iter().map(|e| e["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["robot", "human/0", "human/1", "goal", "landmarks"]);
    let ring_radius = |scene: &Value| {
        let p = &scene["entities"][0]["lines"][0]["points"][0];
        p["x"].as_f64().unwrap().hypot(p["y"].as_f64().unwrap())
    };
    assert!((ring_radius(&scenes[5].data) - (0.3 + 1.5)).abs() < 1e-9);
    assert!(ring_radius(&scenes[0].data) < 0.3 + 1.5 - 1e-9, "the default distance before the sentence");
    let pose = &on(&messages, "/robot/pose")[0].data;
    assert_eq!(pose["frame_id"], "world");
    assert_eq!(pose["pose"]["position"], json!({"x": 0.0, "y": 0.0, "z": 0.0}));

    // The file's summary counts every message; the episode is named in its metadata.
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert_eq!(summary.stats.unwrap().message_count, messages.len() as u64);
    let metadata = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
    assert_eq!((metadata.name.as_str(), metadata.metadata["id"].as_str()), ("salm.episode", id.as_str()));

    // After the episode ends it is still recorded, whole.
    let ended = t.http.delete(t.url(&format!("/v1/episodes/{id}"))).bearer_auth(&token).send().await.unwrap();
    assert_eq!(ended.status(), 202);
    let again = fetch(&t, &id, &token).await;
    assert_eq!(again.status(), 200);
    assert_eq!(on(&read(&again.bytes().await.unwrap()), "/commands").len(), 6);
    t.server.shutdown().await;
}

#[tokio::test]
async fn the_recording_is_refused_exactly_as_the_memory_is() {
    let t = common::start_with(|s| s.admin_token = Some(salm::config::Secret("admin-secret".into()))).await;
    let (id, token) = t.create_p2p().await;
    let (_, other) = t.create_p2p().await;
    let unknown = "00000000-0000-0000-0000-000000000000";
    let answer = |path: String, auth: Option<&'static str>, tok: Option<String>| {
        let mut req = t.http.get(t.url(&path));
        if let Some(a) = auth {
            req = req.header("authorization", a);
        }
        if let Some(tok) = tok {
            req = req.bearer_auth(tok);
        }
        async move {
            let resp = req.send().await.unwrap();
            let status = resp.status().as_u16();
            let body: Value = resp.json().await.unwrap_or(Value::Null);
            (status, body["error"]["code"].clone(), body["error"]["message"].clone())
        }
    };
    let cases: [(&str, Option<&'static str>, Option<String>, u16); 5] = [
        (id.as_str(), None, None, 401),
        (id.as_str(), Some("Basic abc"), None, 401),
        (id.as_str(), None, Some("not-the-token".into()), 404),
        (id.as_str(), None, Some(other.clone()), 404),
        (unknown, None, Some(token.clone()), 404),
    ];
    for (at, auth, tok, status) in cases {
        let memory = answer(format!("/v1/episodes/{at}/memory"), auth, tok.clone()).await;
        let recording = answer(format!("/v1/episodes/{at}/recording.mcap"), auth, tok).await;
        assert_eq!(recording.0, status, "{recording:?}");
        assert_eq!(recording, memory, "the recording route answers as the memory route");
    }
    for tok in [token.as_str(), "admin-secret"] {
        let resp = fetch(&t, &id, tok).await;
        assert_eq!(resp.status(), 200);
        let messages = read(&resp.bytes().await.unwrap());
        assert_eq!(
            messages.iter().map(|m| m.topic.as_str()).collect::<Vec<_>>(),
            ["/guidance"],
            "version 1 only"
        );
        assert_eq!(messages[0].log_time, 0, "no step yet: time zero");
    }
    t.server.shutdown().await;
}

#[test]
fn salm_eval_record_writes_one_recording_per_episode_matching_its_report() {
    let dir = tempfile::tempdir().unwrap();
    let (report, record) = (dir.path().join("report.json"), dir.path().join("mcap"));
    let out = Command::new(env!("CARGO_BIN_EXE_salm"))
        .args(["eval", "--method", "orca", "--task", "hf", "--episodes", "2", "--seed", "7", "--json"])
        .arg(&report)
        .arg("--record")
        .arg(&record)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: Value = serde_json::from_str(&std::fs::read_to_string(report).unwrap()).unwrap();
    for (i, episode) in report["per_episode"].as_array().unwrap().iter().enumerate() {
        let path = record.join(format!("orca_hf_seed{}.mcap", 7 + i));
        let messages = read(&std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())));
        let commands = on(&messages, "/commands");
        assert_eq!(commands.len() as u64, episode["steps"].as_u64().unwrap(), "a command per step");
        assert_eq!(on(&messages, "/scene").len(), commands.len());
        let seqs: Vec<u64> = commands.iter().map(|m| m.data["seq"].as_u64().unwrap()).collect();
        assert_eq!(seqs, (0..commands.len() as u64).collect::<Vec<_>>());
        // Simulated time: one control tick apart, from zero.
        assert_eq!(commands[0].log_time, 0);
        assert_eq!(commands[1].log_time, 250_000_000);
        assert!(messages.windows(2).all(|w| w[0].log_time <= w[1].log_time), "in time order");
        let versions = on(&messages, "/guidance");
        assert_eq!(versions[0].data["version"], 1);
        assert_eq!(
            versions.len(),
            1 + on(&messages, "/feedback")
                .iter()
                .filter(|f| !f.data["changed"].as_array().unwrap().is_empty())
                .count()
        );
        // HF: the user is drawn as the user.
        let scene = &on(&messages, "/scene")[0].data;
        let texts: Vec<&str> = scene["entities"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|e| e["texts"].as_array().unwrap())
            .filter_map(|t| t["text"].as_str())
            .collect();
        assert!(texts.iter().any(|t| t.starts_with("user ")), "{texts:?}");
    }
}
