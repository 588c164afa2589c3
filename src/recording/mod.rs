//! Recordings: one episode's memory as an MCAP file, for Foxglove and the other tools robot
//! engineers read MCAP with. The scene (robot, pedestrians, user, goal, landmarks and the
//! social-distance ring) is a `foxglove.SceneUpdate` and the robot's pose a `foxglove.PoseInFrame`,
//! both under Foxglove's published JSON Schemas (`foxglove/`); the observations, commands, guidance
//! versions and feedback are JSON channels whose schemas are generated from the memory's own row
//! types, and whose messages are those rows serialised as the memory holds them, so a field added to
//! a row appears in the recording with no change here. Every message is stamped with the episode
//! clock (`log_time` and `publish_time` alike, nanoseconds): a step with its observation's `t`, a
//! guidance version or a feedback sentence with the `t` of the first step stored after it under the
//! guidance it left in force (the first command decided under it; the last step's when none came
//! after, 0 in an episode without steps). Messages are written in stamp order, and at one stamp in
//! the order they were stored.
//!
//! It reads rows and writes bytes: it never changes the memory, and knows nothing of HTTP or of the
//! harness. The server (`GET /v1/episodes/{id}/recording.mcap`) reads an episode with
//! `EpisodeMemory::read`; `salm eval --record` builds one from a simulated episode; both write it
//! with `write`.

mod scene;

use std::collections::{BTreeMap, BTreeSet};
use std::io::Cursor;

use crowdsim::{Guidance, Point, Task};
use serde_json::{Map, Value};

use crate::memory::{FeedbackRow, GuidanceVersionRow, MemoryError, StepRow, Store};

/// The frame every position in a recording is in: the episode's world frame (REP-103: x, y in
/// metres, yaw counter-clockwise from +x).
pub const WORLD_FRAME: &str = "world";

/// The recording's topics.
pub mod topic {
    /// `foxglove.SceneUpdate`, one per step.
    pub const SCENE: &str = "/scene";
    /// `foxglove.PoseInFrame`, one per step.
    pub const ROBOT_POSE: &str = "/robot/pose";
    /// `salm.Observation`: the step's observation as stored.
    pub const OBSERVATIONS: &str = "/observations";
    /// `salm.Command`: the step as stored, less its observation.
    pub const COMMANDS: &str = "/commands";
    /// `salm.GuidanceVersion`, one per version.
    pub const GUIDANCE: &str = "/guidance";
    /// `salm.Feedback`, one per sentence.
    pub const FEEDBACK: &str = "/feedback";
}

/// The name of the metadata record that describes the episode (`id`, `task`, `method`).
pub const EPISODE_METADATA: &str = "salm.episode";

/// Steps read from storage per query.
const STEP_PAGE: u32 = 1000;

const SCENE_SCHEMA: &str = include_str!("foxglove/SceneUpdate.json");
const POSE_SCHEMA: &str = include_str!("foxglove/PoseInFrame.json");

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error(transparent)]
    Memory(#[from] MemoryError),
    #[error("writing MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
}

/// What a recording is made of: what the memory holds of one episode, each list in its order.
#[derive(Debug, Clone)]
pub struct EpisodeMemory {
    pub id: String,
    pub task: Task,
    pub method: String,
    pub landmarks: BTreeMap<String, Point>,
    pub guidance_versions: Vec<GuidanceVersionRow>,
    pub feedback: Vec<FeedbackRow>,
    pub steps: Vec<StepRow>,
}

impl EpisodeMemory {
    /// Everything `store` holds of episode `id`; `None` when there is no such episode. Steps the
    /// step writer still holds are not in it: flush the writer first.
    pub async fn read(store: &Store, id: &str) -> Result<Option<EpisodeMemory>, MemoryError> {
        let Some(episode) = store.episode(id).await? else { return Ok(None) };
        let mut steps: Vec<StepRow> = Vec::new();
        loop {
            let page = store.steps(id, steps.last().map(|s| s.seq), STEP_PAGE).await?;
            let full = page.len() == STEP_PAGE as usize;
            steps.extend(page);
            if !full {
                break;
            }
        }
        Ok(Some(EpisodeMemory {
            method: episode.method.name().to_string(),
            id: episode.id,
            task: episode.task,
            landmarks: episode.landmarks,
            guidance_versions: store.guidance_versions(id).await?,
            feedback: store.feedback(id).await?,
            steps,
        }))
    }
}

/// The MCAP file of `memory`: uncompressed, chunked and indexed, with a summary.
pub fn write(memory: &EpisodeMemory) -> Result<Vec<u8>, RecordingError> {
    let mut out = mcap::WriteOptions::new()
        .compression(None)
        .library(concat!("salm ", env!("CARGO_PKG_VERSION")))
        .create(Cursor::new(Vec::new()))?;
    let channels = Channels::add(&mut out)?;
    out.write_metadata(&mcap::records::Metadata {
        name: EPISODE_METADATA.into(),
        metadata: BTreeMap::from([
            ("id".into(), memory.id.clone()),
            ("task".into(), memory.task.to_string()),
            ("method".into(), memory.method.clone()),
        ]),
    })?;
    let mut sequence = BTreeMap::<u16, u32>::new();
    for m in messages(memory, &channels) {
        let next = sequence.entry(m.channel).or_insert(0);
        let header = mcap::records::MessageHeader {
            channel_id: m.channel,
            sequence: *next,
            log_time: m.stamp_ns,
            publish_time: m.stamp_ns,
        };
        *next += 1;
        out.write_to_known_channel(&header, &m.data)?;
    }
    out.finish()?;
    Ok(out.into_inner().into_inner())
}

/// The channel ids of one file.
struct Channels {
    scene: u16,
    pose: u16,
    observations: u16,
    commands: u16,
    guidance: u16,
    feedback: u16,
}

impl Channels {
    fn add(out: &mut mcap::Writer<Cursor<Vec<u8>>>) -> Result<Channels, mcap::McapError> {
        let mut add = |topic: &str, schema_name: &str, schema: &str| {
            let schema_id = out.add_schema(schema_name, "jsonschema", schema.as_bytes())?;
            out.add_channel(schema_id, topic, "json", &BTreeMap::new())
        };
        let text = |v: Value| v.to_string();
        Ok(Channels {
            scene: add(topic::SCENE, "foxglove.SceneUpdate", SCENE_SCHEMA)?,
            pose: add(topic::ROBOT_POSE, "foxglove.PoseInFrame", POSE_SCHEMA)?,
            observations: add(
                topic::OBSERVATIONS,
                "salm.Observation",
                &text(json_schema::<crowdsim::Observation>("salm.Observation")),
            )?,
            commands: add(topic::COMMANDS, "salm.Command", &text(command_schema()))?,
            guidance: add(
                topic::GUIDANCE,
                "salm.GuidanceVersion",
                &text(json_schema::<GuidanceVersionRow>("salm.GuidanceVersion")),
            )?,
            feedback: add(
                topic::FEEDBACK,
                "salm.Feedback",
                &text(json_schema::<FeedbackRow>("salm.Feedback")),
            )?,
        })
    }
}

/// One message before it is written.
struct Message {
    stamp_ns: u64,
    /// Where it falls among messages of the same stamp: storage time, the guidance version it
    /// belongs to, its `Rank`, its position.
    order: (i64, u32, Rank, usize),
    channel: u16,
    data: Vec<u8>,
}

/// The order of rows stored in the same millisecond under the same guidance version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Rank {
    /// A sentence that made this version, before the version.
    SentenceThatMadeIt,
    Version,
    /// A sentence that changed nothing, after the version in force.
    OtherSentence,
    /// A step decided under this version, after everything that made it.
    Step,
}

/// Every message of `memory`, in stamp order.
fn messages(memory: &EpisodeMemory, ch: &Channels) -> Vec<Message> {
    let clock = Clock { steps: &memory.steps };
    let versions: BTreeMap<u32, &Guidance> =
        memory.guidance_versions.iter().map(|v| (v.version, &v.guidance)).collect();
    let made_versions: BTreeSet<i64> =
        memory.guidance_versions.iter().filter_map(|v| v.feedback_id).collect();
    let mut out =
        Vec::with_capacity(4 * memory.steps.len() + memory.feedback.len() + memory.guidance_versions.len());
    for (i, f) in memory.feedback.iter().enumerate() {
        let rank = if made_versions.contains(&f.id) { Rank::SentenceThatMadeIt } else { Rank::OtherSentence };
        out.push(Message {
            stamp_ns: clock.at(f.received_at_ms, f.guidance_version),
            order: (f.received_at_ms, f.guidance_version, rank, i),
            channel: ch.feedback,
            data: json_bytes(f),
        });
    }
    for (i, v) in memory.guidance_versions.iter().enumerate() {
        out.push(Message {
            stamp_ns: clock.at(v.created_at_ms, v.version),
            order: (v.created_at_ms, v.version, Rank::Version, i),
            channel: ch.guidance,
            data: json_bytes(v),
        });
    }
    let mut yaw = 0.0;
    for (i, s) in memory.steps.iter().enumerate() {
        let stamp_ns = nanos(s.t);
        yaw = scene::heading(&s.observation, yaw);
        let step = scene::Step {
            observation: &s.observation,
            guidance: versions.get(&s.guidance_version).copied(),
            command: [s.vx, s.vy],
            yaw,
            landmarks: &memory.landmarks,
        };
        let mut command = serde_json::to_value(s).unwrap_or(Value::Null);
        if let Value::Object(fields) = &mut command {
            fields.remove("observation");
        }
        for (k, (channel, data)) in [
            (ch.observations, json_bytes(&s.observation)),
            (ch.scene, scene::scene_update(&step, stamp_ns).to_string().into_bytes()),
            (ch.pose, scene::robot_pose(&s.observation, yaw, stamp_ns).to_string().into_bytes()),
            (ch.commands, command.to_string().into_bytes()),
        ]
        .into_iter()
        .enumerate()
        {
            out.push(Message {
                stamp_ns,
                order: (s.created_at_ms, s.guidance_version, Rank::Step, 4 * i + k),
                channel,
                data,
            });
        }
    }
    out.sort_by_key(|m| (m.stamp_ns, m.order));
    out
}

/// The episode clock of a row stored at `stored_at_ms` with guidance `version` in force after it:
/// the `t` of the first step stored at or after it and decided under that version or a later one.
/// For a sentence that changed the guidance the version alone decides (no step is decided under a
/// version before it is stored), whatever the storage clock's resolution.
struct Clock<'a> {
    steps: &'a [StepRow],
}

impl Clock<'_> {
    fn at(&self, stored_at_ms: i64, version: u32) -> u64 {
        let first_after =
            self.steps.iter().find(|s| s.created_at_ms >= stored_at_ms && s.guidance_version >= version);
        first_after.or(self.steps.last()).map_or(0, |s| nanos(s.t))
    }
}

/// Seconds on the episode clock (`t` is validated to [0, 1e9] s) as nanoseconds.
fn nanos(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

fn json_bytes<T: serde::Serialize>(v: &T) -> Vec<u8> {
    // The memory's rows are plain data: serialising them cannot fail.
    serde_json::to_vec(v).unwrap_or_default()
}

/// The `/commands` schema: a stored step's, less its observation (which `/observations` carries).
fn command_schema() -> Value {
    let mut schema = json_schema::<StepRow>("salm.Command");
    if let Some(properties) = schema["properties"].as_object_mut() {
        properties.remove("observation");
    }
    if let Some(required) = schema["required"].as_array_mut() {
        required.retain(|r| r != "observation");
    }
    if let Some(defs) = schema["$defs"].as_object_mut() {
        // Only the observation used these.
        for name in ["Observation", "RobotState", "HumanState"] {
            defs.remove(name);
        }
    }
    schema
}

/// The JSON Schema (2020-12) of `T`, as the OpenAPI document describes the type, titled `title`,
/// with every schema it refers to under `$defs`.
fn json_schema<T: utoipa::ToSchema>(title: &str) -> Value {
    let mut referred = Vec::new();
    T::schemas(&mut referred);
    let defs: Map<String, Value> = referred
        .into_iter()
        .map(|(name, s)| (name, serde_json::to_value(s).unwrap_or(Value::Null)))
        .collect();
    let mut schema = serde_json::to_value(T::schema()).unwrap_or(Value::Null);
    if let Value::Object(root) = &mut schema {
        root.insert("$schema".into(), "https://json-schema.org/draft/2020-12/schema".into());
        root.insert("title".into(), title.into());
        if !defs.is_empty() {
            root.insert("$defs".into(), Value::Object(defs));
        }
    }
    retarget(&mut schema);
    schema
}

/// Points the OpenAPI document's references (`#/components/schemas/X`) at `$defs`.
fn retarget(v: &mut Value) {
    match v {
        Value::Object(map) => {
            if let Some(Value::String(r)) = map.get_mut("$ref")
                && let Some(name) = r.strip_prefix("#/components/schemas/").map(str::to_string)
            {
                *r = format!("#/$defs/{name}");
            }
            map.values_mut().for_each(retarget);
        }
        Value::Array(items) => items.iter_mut().for_each(retarget),
        _ => {}
    }
}

#[cfg(test)]
mod tests;
