//! WebSocket wire types: every frame is a JSON text message tagged by `type`. Clients send
//! `observation` and `feedback`; the server sends `command`, `guidance` and `error`. Viewers of the
//! watch stream get `hello`, `step`, `guidance`, `feedback`, `skipped` and `error`. The payloads
//! are the episode's own types, so the schema in the OpenAPI components is exactly what is sent.
//!
//! The two unions' schemas are written here rather than derived: each variant is a named
//! component (`ClientFrameObservation`, ..., `ServerFrameError`), an object holding the `type` tag
//! beside the payload's own properties, and the union is a `oneOf` of references with a
//! discriminator on `type`. Client generators build one model per variant from that; the derived
//! shape (inline `allOf`s of a reference and a tag object) is one they reject.

use std::borrow::Cow;

use crowdsim::Observation;
use serde::{Deserialize, Serialize};
use utoipa::openapi::schema::{Discriminator, Object, ObjectBuilder, OneOfBuilder, Schema, Type};
use utoipa::openapi::{Ref, RefOr};
use utoipa::{PartialSchema, ToSchema};

use crate::episode::{
    Command, EpisodeView, ErrorCode, GuidanceUpdate, Outbound, Watched, WatchedFeedback, WatchedStep,
};

/// A frame from the robot.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ClientFrame {
    /// What the robot sees now (REP-103: metres, seconds, m/s, world frame).
    Observation(Observation),
    /// Something the user said.
    Feedback(FeedbackFrame),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FeedbackFrame {
    pub text: String,
}

/// A frame to the robot.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerFrame {
    /// The velocity for one observation.
    Command(Command),
    /// The guidance in force: on connect, after every change, and in answer to `feedback`.
    Guidance(GuidanceUpdate),
    /// A frame that was refused, or an asynchronous failure; the connection stays open.
    Error(ErrorFrame),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ErrorFrame {
    /// One of `ErrorCode::websocket_codes()`; a string in the schema, its list in the description.
    #[schema(schema_with = websocket_code)]
    pub code: ErrorCode,
    pub message: String,
}

/// An `error` frame's `code` in the OpenAPI document: a string, the codes listed from the table.
fn websocket_code() -> Object {
    ObjectBuilder::new()
        .schema_type(Type::String)
        .description(Some(format!(
            "One of {}. (`frame_too_large` only counts: a frame over the size limit closes the \
             connection with 1009 instead.)",
            ErrorCode::listed(ErrorCode::websocket_codes())
        )))
        .build()
}

/// A frame to a viewer of the watch stream (`GET /v1/episodes/{id}/watch`).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum WatchFrame {
    /// The episode as it stands when the viewer joins; every later event follows it.
    Hello(Box<WatchHello>),
    /// One control step: the observation and the command sent for it.
    Step(WatchedStep),
    /// A new guidance version.
    Guidance(GuidanceUpdate),
    /// A sentence the user said (by REST or WebSocket) and what it was understood as.
    Feedback(WatchedFeedback),
    /// The viewer fell behind and this many events were skipped.
    Skipped(SkippedFrame),
    /// A frame the viewer sent was refused (the stream is read-only); the connection stays open.
    Error(ErrorFrame),
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct WatchHello {
    pub episode: EpisodeView,
    /// Half-width of the band around `follow_distance_m` that counts as following (HF), metres.
    pub follow_band_half_width_m: f64,
    /// Events a viewer may be behind before it skips the oldest.
    pub buffer: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct SkippedFrame {
    /// Events skipped just now.
    pub skipped: u64,
}

impl From<&Watched> for WatchFrame {
    fn from(event: &Watched) -> Self {
        match event {
            Watched::Step(s) => WatchFrame::Step(s.clone()),
            Watched::Guidance(g) => WatchFrame::Guidance(g.clone()),
            Watched::Feedback(f) => WatchFrame::Feedback(f.clone()),
        }
    }
}

impl From<Outbound> for ServerFrame {
    fn from(out: Outbound) -> Self {
        match out {
            Outbound::Command(c) => ServerFrame::Command(c),
            Outbound::Guidance(g) => ServerFrame::Guidance(g),
            Outbound::Error(n) => ServerFrame::Error(ErrorFrame { code: n.code, message: n.message }),
            Outbound::Moved => ServerFrame::Error(ErrorFrame {
                code: ErrorCode::Moved,
                message: "the episode moved to another replica; reconnect to resume it".to_string(),
            }),
        }
    }
}

/// One variant of a frame union: its `type` tag, its component's name, what it is for, and the
/// payload's schema and the components that schema refers to.
struct Variant {
    tag: &'static str,
    component: &'static str,
    description: &'static str,
    payload: fn() -> RefOr<Schema>,
    references: fn(&mut Vec<(String, RefOr<Schema>)>),
}

impl Variant {
    fn of<T: ToSchema>(tag: &'static str, component: &'static str, description: &'static str) -> Self {
        Variant { tag, component, description, payload: T::schema, references: T::schemas }
    }

    /// The frame as sent: the payload's object with the `type` tag added to it (serde's internal
    /// tagging puts the tag beside the payload's fields).
    fn schema(&self) -> RefOr<Schema> {
        let RefOr::T(Schema::Object(mut object)) = (self.payload)() else {
            unreachable!("the payload of frame `{}` is a struct, so its schema is an object", self.tag)
        };
        let tag = ObjectBuilder::new()
            .schema_type(Type::String)
            .enum_values(Some([self.tag]))
            .description(Some("Which frame this is."));
        object.properties.insert("type".to_string(), tag.into());
        object.required.insert(0, "type".to_string());
        object.title = Some(self.component.to_string());
        object.description = Some(self.description.to_string());
        RefOr::T(Schema::Object(object))
    }
}

/// The union of `variants`: a `oneOf` of their components, told apart by `type`.
fn union(description: &str, variants: &[Variant]) -> RefOr<Schema> {
    let reference = |v: &Variant| format!("#/components/schemas/{}", v.component);
    let mut one_of = OneOfBuilder::new().description(Some(description)).discriminator(Some(
        Discriminator::with_mapping("type", variants.iter().map(|v| (v.tag, reference(v)))),
    ));
    for v in variants {
        one_of = one_of.item(Ref::new(reference(v)));
    }
    one_of.into()
}

/// The variants' components and everything their payloads refer to.
fn components(variants: &[Variant], schemas: &mut Vec<(String, RefOr<Schema>)>) {
    for v in variants {
        schemas.push((v.component.to_string(), v.schema()));
        (v.references)(schemas);
    }
}

fn client_variants() -> [Variant; 2] {
    [
        Variant::of::<Observation>(
            "observation",
            "ClientFrameObservation",
            "What the robot sees now (REP-103: metres, seconds, m/s, world frame).",
        ),
        Variant::of::<FeedbackFrame>("feedback", "ClientFrameFeedback", "Something the user said."),
    ]
}

fn server_variants() -> [Variant; 3] {
    [
        Variant::of::<Command>("command", "ServerFrameCommand", "The velocity for one observation."),
        Variant::of::<GuidanceUpdate>(
            "guidance",
            "ServerFrameGuidance",
            "The guidance in force: on connect, after every change, and in answer to `feedback`.",
        ),
        Variant::of::<ErrorFrame>(
            "error",
            "ServerFrameError",
            "A frame that was refused, or an asynchronous failure; the connection stays open.",
        ),
    ]
}

fn watch_variants() -> [Variant; 6] {
    [
        Variant::of::<WatchHello>(
            "hello",
            "WatchFrameHello",
            "The episode as it stands when the viewer joins; every later event follows it.",
        ),
        Variant::of::<WatchedStep>(
            "step",
            "WatchFrameStep",
            "One control step: the observation and the command sent for it.",
        ),
        Variant::of::<GuidanceUpdate>("guidance", "WatchFrameGuidance", "A new guidance version."),
        Variant::of::<WatchedFeedback>(
            "feedback",
            "WatchFrameFeedback",
            "A sentence the user said (by REST or WebSocket) and what it was understood as.",
        ),
        Variant::of::<SkippedFrame>(
            "skipped",
            "WatchFrameSkipped",
            "The viewer fell behind and this many events were skipped.",
        ),
        Variant::of::<ErrorFrame>(
            "error",
            "WatchFrameError",
            "A frame the viewer sent was refused (the stream is read-only); the connection stays open.",
        ),
    ]
}

impl PartialSchema for WatchFrame {
    fn schema() -> RefOr<Schema> {
        union("A frame to a viewer of the watch stream.", &watch_variants())
    }
}

impl ToSchema for WatchFrame {
    fn name() -> Cow<'static, str> {
        Cow::Borrowed("WatchFrame")
    }

    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        components(&watch_variants(), schemas);
    }
}

impl PartialSchema for ClientFrame {
    fn schema() -> RefOr<Schema> {
        union("A frame from the robot.", &client_variants())
    }
}

impl ToSchema for ClientFrame {
    fn name() -> Cow<'static, str> {
        Cow::Borrowed("ClientFrame")
    }

    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        components(&client_variants(), schemas);
    }
}

impl PartialSchema for ServerFrame {
    fn schema() -> RefOr<Schema> {
        union("A frame to the robot.", &server_variants())
    }
}

impl ToSchema for ServerFrame {
    fn name() -> Cow<'static, str> {
        Cow::Borrowed("ServerFrame")
    }

    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        components(&server_variants(), schemas);
    }
}
