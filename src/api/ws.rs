//! Decoding and validating WebSocket frames, and nothing else: text in, a `ClientFrame` whose every
//! number is finite and in range out, or a `FrameError` with a stable code. What a frame means is
//! the episode's business (`episode/`); moving frames over the socket is `api::socket`'s.

use std::collections::HashSet;

use crowdsim::Observation;
use serde::Deserialize;
use serde::de::value::{BorrowedStrDeserializer, MapAccessDeserializer};
use serde::de::{DeserializeSeed, Deserializer, Error as _, MapAccess, Visitor};

use super::frames::{ClientFrame, ErrorFrame};
use crate::episode::ErrorCode;

/// Limits a frame must respect.
#[derive(Debug, Clone, Copy)]
pub struct FrameLimits {
    pub max_bytes: usize,
    pub max_humans: usize,
    pub max_text_chars: usize,
    /// Frames a connection is read a second (and at once): `api::socket` waits beyond it.
    pub frames_per_s: u32,
    /// Longest a frame to a watch-stream viewer may wait to be taken (`api::viewer`).
    pub watch_send_timeout: std::time::Duration,
}

/// Coordinates (m) beyond this are a unit or frame mistake, not a place.
const MAX_COORD_M: f64 = 10_000.0;
/// Speeds (m/s) beyond this are a tracking glitch, not a pedestrian or a service robot.
const MAX_SPEED_MPS: f64 = 50.0;
/// Agent radii (m) outside (0, MAX_RADIUS_M].
const MAX_RADIUS_M: f64 = 10.0;
/// Episode time (s): 0 up to about 30 years, enough for any clock that starts at the episode.
const MAX_T_S: f64 = 1e9;
/// Headings (rad) beyond this are a unit mistake; an unwrapped yaw of many turns still passes.
const MAX_HEADING_RAD: f64 = 1e6;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    #[error("frame is {size} bytes; at most {max} are accepted")]
    TooLarge { size: usize, max: usize },
    #[error("binary frames are not supported; send JSON text")]
    Binary,
    #[error("not valid JSON: {0}")]
    BadJson(String),
    #[error("not a valid frame: {0}")]
    BadFrame(String),
    #[error("{0} must be a finite number")]
    NotFinite(String),
    #[error("{field} = {} is outside {}", short(*value), range(*min, *max))]
    OutOfRange { field: String, value: f64, min: f64, max: f64 },
    #[error("{n} humans; at most {max} are accepted")]
    TooManyHumans { n: usize, max: usize },
    #[error("human id {0} appears twice")]
    DuplicateHuman(u32),
    #[error(transparent)]
    Sentence(#[from] crate::episode::SentenceError),
}

impl FrameError {
    pub fn code(&self) -> ErrorCode {
        match self {
            FrameError::TooLarge { .. } => ErrorCode::FrameTooLarge,
            FrameError::Binary => ErrorCode::BinaryNotSupported,
            FrameError::BadJson(_) => ErrorCode::BadJson,
            FrameError::BadFrame(_) | FrameError::DuplicateHuman(_) => ErrorCode::BadFrame,
            FrameError::NotFinite(_) => ErrorCode::NotFinite,
            FrameError::OutOfRange { .. } => ErrorCode::OutOfRange,
            FrameError::TooManyHumans { .. } => ErrorCode::TooManyHumans,
            FrameError::Sentence(e) => e.into(),
        }
    }

    pub fn to_frame(&self) -> ErrorFrame {
        ErrorFrame { code: self.code(), message: self.to_string() }
    }
}

/// Decodes one text frame and checks it against `limits`.
pub fn decode(text: &str, limits: &FrameLimits) -> Result<ClientFrame, FrameError> {
    if text.len() > limits.max_bytes {
        return Err(FrameError::TooLarge { size: text.len(), max: limits.max_bytes });
    }
    let frame = match observation_tag_first(text) {
        Some(obs) => ClientFrame::Observation(obs),
        None => serde_json::from_str(text).map_err(classify)?,
    };
    match &frame {
        ClientFrame::Observation(obs) => validate_observation(obs, limits)?,
        ClientFrame::Feedback(f) => crate::episode::check_sentence("`text`", &f.text, limits.max_text_chars)?,
    }
    Ok(frame)
}

/// The usual observation frame, `{"type":"observation",...}` with its tag first, read straight into
/// its `Observation`; `None` for any other frame, and for any frame this read refuses. serde's
/// internally tagged `ClientFrame` first copies a whole frame into a tree of its own (every number,
/// every human's fields) and then reads the observation out of the tree; this skips the tree. What
/// it reads is what the full read gives: the same derived `Observation` sees the same entries, and a
/// second `type` entry (which the full read refuses) sends the frame to the full read, as does every
/// error, so each refusal keeps its message.
fn observation_tag_first(text: &str) -> Option<Observation> {
    struct TagFirst;
    impl<'de> Visitor<'de> for TagFirst {
        type Value = Option<Observation>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a frame")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
            if map.next_key::<&str>()? != Some("type") || map.next_value::<&str>()? != "observation" {
                return Ok(None);
            }
            Observation::deserialize(MapAccessDeserializer::new(NoSecondTag(map))).map(Some)
        }
    }
    let mut de = serde_json::Deserializer::from_str(text);
    let obs = de.deserialize_map(TagFirst).ok()??;
    de.end().ok()?;
    Some(obs)
}

/// The rest of a frame's entries after its tag, refusing another `type` key.
struct NoSecondTag<A>(A);

impl<'de, A: MapAccess<'de>> MapAccess<'de> for NoSecondTag<A> {
    type Error = A::Error;
    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, A::Error> {
        self.0.next_key_seed(NotTag(seed))
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.0.next_value_seed(seed)
    }
}

struct NotTag<K>(K);

impl<'de, K: DeserializeSeed<'de>> DeserializeSeed<'de> for NotTag<K> {
    type Value = K::Value;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<K::Value, D::Error> {
        let key = <&'de str>::deserialize(d)?;
        if key == "type" {
            return Err(D::Error::custom("duplicate field `type`"));
        }
        self.0.deserialize(BorrowedStrDeserializer::new(key))
    }
}

fn classify(e: serde_json::Error) -> FrameError {
    let msg = e.to_string();
    // JSON has no NaN or infinity; a literal too large for f64 is the only way to send one.
    if msg.contains("number out of range") {
        return FrameError::NotFinite(format!("a number ({msg})"));
    }
    match e.classify() {
        serde_json::error::Category::Data => FrameError::BadFrame(msg),
        _ => FrameError::BadJson(msg),
    }
}

pub fn validate_observation(obs: &Observation, limits: &FrameLimits) -> Result<(), FrameError> {
    if obs.humans.len() > limits.max_humans {
        return Err(FrameError::TooManyHumans { n: obs.humans.len(), max: limits.max_humans });
    }
    check(|| "t".into(), obs.t, 0.0, MAX_T_S)?;
    let r = &obs.robot;
    agent(&|| "robot".into(), [r.px, r.py], [r.vx, r.vy], r.radius)?;
    if let Some(theta) = r.theta {
        check(|| "robot.theta".into(), theta, -MAX_HEADING_RAD, MAX_HEADING_RAD)?;
    }
    let mut seen = HashSet::with_capacity(obs.humans.len());
    for (i, h) in obs.humans.iter().enumerate() {
        agent(&|| format!("humans[{i}]"), [h.px, h.py], [h.vx, h.vy], h.radius)?;
        if !seen.insert(h.id) {
            return Err(FrameError::DuplicateHuman(h.id));
        }
    }
    Ok(())
}

/// `name` names the agent in an error message; it is written only for a value that is refused.
fn agent(name: &dyn Fn() -> String, p: [f64; 2], v: [f64; 2], radius: f64) -> Result<(), FrameError> {
    let field = |f: &'static str| move || format!("{}.{f}", name());
    check(field("px"), p[0], -MAX_COORD_M, MAX_COORD_M)?;
    check(field("py"), p[1], -MAX_COORD_M, MAX_COORD_M)?;
    check(field("vx"), v[0], -MAX_SPEED_MPS, MAX_SPEED_MPS)?;
    check(field("vy"), v[1], -MAX_SPEED_MPS, MAX_SPEED_MPS)?;
    check(field("radius"), radius, f64::MIN_POSITIVE, MAX_RADIUS_M)
}

/// A number as an error message shows it: plain when it is short, else in scientific notation
/// (`1e300`, not three hundred digits).
fn short(v: f64) -> String {
    let plain = v.to_string();
    if plain.len() <= 16 { plain } else { format!("{v:e}") }
}

/// A range as an error message shows it: `(0, max]` for "above zero", else `[min, max]`.
fn range(min: f64, max: f64) -> String {
    if min == f64::MIN_POSITIVE {
        format!("(0, {}]", short(max))
    } else {
        format!("[{}, {}]", short(min), short(max))
    }
}

fn check(field: impl FnOnce() -> String, value: f64, min: f64, max: f64) -> Result<(), FrameError> {
    if !value.is_finite() {
        return Err(FrameError::NotFinite(field()));
    }
    if value < min || value > max {
        return Err(FrameError::OutOfRange { field: field(), value, min, max });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: FrameLimits = FrameLimits {
        max_bytes: 1 << 20,
        max_humans: 256,
        max_text_chars: 2000,
        frames_per_s: 100,
        watch_send_timeout: std::time::Duration::from_secs(5),
    };

    fn obs_json(humans: &str) -> String {
        format!(
            r#"{{"type":"observation","t":0.5,"robot":{{"px":0,"py":0,"vx":0,"vy":0,"radius":0.3}},"humans":[{humans}]}}"#
        )
    }

    #[test]
    fn a_well_formed_observation_decodes() {
        let f = decode(&obs_json(r#"{"id":1,"px":1,"py":2,"vx":0,"vy":0,"radius":0.3}"#), &LIMITS).unwrap();
        assert!(matches!(f, ClientFrame::Observation(o) if o.humans.len() == 1 && o.t == 0.5));
    }

    #[test]
    fn an_observation_read_with_its_tag_first_is_what_the_full_read_gives() {
        use crowdsim::env::Env;
        use crowdsim::scenario::Scenario;
        let mut frames = Vec::new();
        for seed in 0..6 {
            let mut env = Env::new(&Scenario::default_circle(), crowdsim::Task::Hf, seed).unwrap();
            while !env.is_done() && frames.len() < 60 * (seed as usize + 1) {
                let obs = env.observation();
                let body = serde_json::to_string(&obs).unwrap();
                frames.push(format!(r#"{{"type":"observation",{}"#, &body[1..]));
                env.step(crowdsim::Vec2::new(0.3, 0.1));
            }
        }
        // Integers for doubles, a null and an absent user, unknown fields, spaces, the tag elsewhere.
        frames.extend([
            r#"{"type":"observation","t":1,"robot":{"px":0,"py":-0,"vx":0,"vy":0,"radius":1},"humans":[],"user_id":null}"#,
            r#"{"type":"observation","t":0.25,"robot":{"px":1.5,"py":2,"vx":0,"vy":0,"radius":0.3},"humans":[{"id":4294967295,"px":1,"py":2,"vx":0.5,"vy":0,"radius":0.3}],"user_id":4294967295,"extra":{"a":[1,2]}}"#,
            r#"{"type":"observation","humans":[],"robot":{"radius":0.3,"px":0,"py":0,"vx":0,"vy":0,"theta":-3.1},"t":2}"#,
            r#"{ "type" : "observation" , "t":1,"robot":{"px":0,"py":0,"vx":0,"vy":0,"radius":1},"humans":[]}"#,
            r#"{"t":1,"type":"observation","robot":{"px":0,"py":0,"vx":0,"vy":0,"radius":1},"humans":[]}"#,
            r#"{"type":"feedback","text":"follow me"}"#,
        ].map(String::from));
        for text in &frames {
            let fast = observation_tag_first(text).map(ClientFrame::Observation);
            let full: ClientFrame = serde_json::from_str(text).unwrap_or_else(|e| panic!("{text}: {e}"));
            if let Some(fast) = fast {
                assert_eq!(format!("{fast:?}"), format!("{full:?}"), "{text}");
            }
            assert_eq!(decode(text, &LIMITS).map_err(|e| e.to_string()), Ok(full), "{text}");
        }
        assert!(observation_tag_first(&frames[0]).is_some(), "the usual frame takes the short way");
    }

    #[test]
    fn a_frame_the_full_read_refuses_is_refused_with_its_message() {
        let robot = r#""robot":{"px":0,"py":0,"vx":0,"vy":0,"radius":1}"#;
        for text in [
            format!(r#"{{"type":"observation","t":1,{robot},"humans":[],"type":"observation"}}"#),
            format!(r#"{{"type":"observation","t":1,{robot},"humans":[],"t":2}}"#),
            format!(r#"{{"type":"observation","t":1,{robot}}}"#),
            format!(r#"{{"type":"observation","t":"1",{robot},"humans":[]}}"#),
            format!(
                r#"{{"type":"observation","t":1,{robot},"humans":[{{"id":-1,"px":0,"py":0,"vx":0,"vy":0,"radius":1}}]}}"#
            ),
            format!(r#"{{"type":"observation","t":1,{robot},"humans":[]}} trailing"#),
            format!(r#"{{"type":"teleport","t":1,{robot},"humans":[]}}"#),
        ] {
            assert_eq!(observation_tag_first(&text), None, "{text}");
            let full = classify(serde_json::from_str::<ClientFrame>(&text).expect_err(&text));
            assert_eq!(decode(&text, &LIMITS).expect_err(&text).to_string(), full.to_string(), "{text}");
        }
    }

    #[test]
    fn a_number_too_large_for_a_double_is_reported_as_not_finite() {
        let text = obs_json(r#"{"id":1,"px":1e999,"py":2,"vx":0,"vy":0,"radius":0.3}"#);
        assert_eq!(decode(&text, &LIMITS).unwrap_err().code(), "not_finite");
    }

    #[test]
    fn an_out_of_range_number_is_shown_short() {
        let text = obs_json(r#"{"id":1,"px":1e300,"py":2,"vx":0,"vy":0,"radius":0.3}"#);
        let err = decode(&text, &LIMITS).unwrap_err();
        assert_eq!(err.code(), "out_of_range");
        let message = err.to_string();
        assert!(message.contains("1e300") && message.len() < 80, "{message}");
        let text = obs_json(r#"{"id":1,"px":20000.5,"py":2,"vx":0,"vy":0,"radius":0.3}"#);
        assert!(decode(&text, &LIMITS).unwrap_err().to_string().contains("= 20000.5 is"));
    }

    #[test]
    fn a_nan_literal_is_bad_json() {
        let text = obs_json(r#"{"id":1,"px":NaN,"py":2,"vx":0,"vy":0,"radius":0.3}"#);
        assert_eq!(decode(&text, &LIMITS).unwrap_err().code(), "bad_json");
    }

    #[test]
    fn an_unknown_frame_type_and_a_wrong_type_are_bad_frames() {
        assert_eq!(decode(r#"{"type":"teleport","x":1}"#, &LIMITS).unwrap_err().code(), "bad_frame");
        let wrong = r#"{"type":"observation","t":"soon","robot":{},"humans":[]}"#;
        assert_eq!(decode(wrong, &LIMITS).unwrap_err().code(), "bad_frame");
    }

    #[test]
    fn too_many_humans_and_duplicate_ids_are_refused() {
        let one = r#"{"id":1,"px":1,"py":2,"vx":0,"vy":0,"radius":0.3}"#;
        let many = vec![one; 257].join(",");
        assert_eq!(decode(&obs_json(&many), &LIMITS).unwrap_err().code(), "too_many_humans");
        let twice = [one, one].join(",");
        assert_eq!(decode(&obs_json(&twice), &LIMITS).unwrap_err(), FrameError::DuplicateHuman(1));
    }

    #[test]
    fn a_heading_is_optional_and_checked() {
        let with = |theta: &str| {
            format!(
                r#"{{"type":"observation","t":0,"robot":{{"px":0,"py":0,"vx":0,"vy":0,"radius":0.3,"theta":{theta}}},"humans":[]}}"#
            )
        };
        let f = decode(&with("1.5"), &LIMITS).unwrap();
        assert!(matches!(f, ClientFrame::Observation(o) if o.robot.theta == Some(1.5)));
        assert!(
            matches!(decode(&obs_json(""), &LIMITS).unwrap(), ClientFrame::Observation(o) if o.robot.theta.is_none())
        );
        assert_eq!(decode(&with("2e6"), &LIMITS).unwrap_err().code(), "out_of_range");
        assert_eq!(decode(&with("\"north\""), &LIMITS).unwrap_err().code(), "bad_frame");
    }

    #[test]
    fn a_negative_radius_is_out_of_range() {
        let text = obs_json(r#"{"id":1,"px":1,"py":2,"vx":0,"vy":0,"radius":-0.3}"#);
        assert_eq!(decode(&text, &LIMITS).unwrap_err().code(), "out_of_range");
    }

    #[test]
    fn feedback_over_the_limit_is_refused() {
        let text = format!(r#"{{"type":"feedback","text":"{}"}}"#, "a".repeat(2001));
        assert_eq!(decode(&text, &LIMITS).unwrap_err().code(), "text_too_long");
    }
}
