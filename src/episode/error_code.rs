//! The client error codes, in one table: each code's wire string, the HTTP status a REST answer
//! with it carries (none for codes only a WebSocket `error` frame carries), and whether a WebSocket
//! `error` frame may carry it. REST (`api::error`) and WebSocket (`api::frames`, `api::ws`,
//! `api::socket`, `api::viewer`, the episode's actor) read their codes and statuses from here, and
//! the OpenAPI document's lists of codes are written from it; docs/server.md's two error tables
//! name exactly these codes (`tests/it/error_codes.rs`).

use serde::{Deserialize, Serialize};

use crate::guidance::SentenceError;

/// Writes the enum, its wire strings (`as_str` and serde alike) and its statuses from one list.
macro_rules! error_codes {
    ($($(#[$doc:meta])* $variant:ident = $code:literal, http: $status:expr, ws: $ws:expr;)+) => {
        /// A stable, machine-readable error code: REST's `error.code` and an `error` frame's `code`.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        pub enum ErrorCode {
            $($(#[$doc])* #[serde(rename = $code)] $variant,)+
        }

        impl ErrorCode {
            /// Every code, in the table's order.
            pub const ALL: &[ErrorCode] = &[$(ErrorCode::$variant),+];

            /// The code as it goes on the wire.
            pub const fn as_str(self) -> &'static str {
                match self {
                    $(ErrorCode::$variant => $code,)+
                }
            }

            /// The HTTP status of a REST answer with this code; `None` for a code only a WebSocket
            /// `error` frame carries. (`elsewhere` is 307, or 503 when the other replica's address
            /// is unknown: `api::error` says which.)
            pub const fn http_status(self) -> Option<u16> {
                match self {
                    $(ErrorCode::$variant => $status,)+
                }
            }

            /// Whether a WebSocket `error` frame (the robot's or a viewer's) may carry this code.
            pub const fn websocket(self) -> bool {
                match self {
                    $(ErrorCode::$variant => $ws,)+
                }
            }
        }
    };
}

error_codes! {
    /// Another live replica runs the episode.
    Elsewhere = "elsewhere", http: Some(307), ws: false;
    /// Not JSON.
    BadJson = "bad_json", http: Some(400), ws: true;
    /// A bad query string, or a WebSocket route called without an upgrade.
    BadRequest = "bad_request", http: Some(400), ws: false;
    /// No token, or a malformed `Authorization` header.
    Unauthorized = "unauthorized", http: Some(401), ws: false;
    /// A token that does not open this resource.
    Forbidden = "forbidden", http: Some(403), ws: false;
    /// An unknown episode or route.
    NotFound = "not_found", http: Some(404), ws: false;
    /// A route called with a method it does not have.
    MethodNotAllowed = "method_not_allowed", http: Some(405), ws: false;
    /// The request took longer than the server allows.
    Timeout = "timeout", http: Some(408), ws: false;
    /// The episode has ended.
    EpisodeEnded = "episode_ended", http: Some(409), ws: true;
    /// A body over the limit.
    TooLarge = "too_large", http: Some(413), ws: false;
    /// A JSON body without `Content-Type: application/json`.
    UnsupportedMediaType = "unsupported_media_type", http: Some(415), ws: false;
    /// Wrong types or out-of-range values.
    Invalid = "invalid", http: Some(422), ws: false;
    /// A method this server does not have, or whose model is not loaded.
    UnknownMethod = "unknown_method", http: Some(422), ws: false;
    /// A language backend this server was not started with.
    UnknownLlm = "unknown_llm", http: Some(422), ws: false;
    /// A sentence over the length limit.
    TextTooLong = "text_too_long", http: Some(422), ws: true;
    /// A sentence that is empty or only spaces.
    EmptyText = "empty_text", http: Some(422), ws: true;
    /// A sentence holding a hidden character.
    HiddenCharacter = "hidden_character", http: Some(422), ws: true;
    /// An observation whose time is before the last accepted one's.
    TimeWentBack = "time_went_back", http: Some(422), ws: true;
    /// An observation without the robot's heading (`robot.theta`) in a unicycle robot's episode.
    HeadingRequired = "heading_required", http: Some(422), ws: true;
    /// Over a rate limit; try again later.
    RateLimited = "rate_limited", http: Some(429), ws: true;
    /// Too much waiting or too many active; try again shortly.
    Busy = "busy", http: Some(503), ws: true;
    /// Shutting down, or storage does not answer.
    Unavailable = "unavailable", http: Some(503), ws: false;
    /// Something failed inside the server; its log has the details.
    Internal = "internal", http: Some(500), ws: true;
    /// An unknown frame `type`, wrong field types, duplicate human ids.
    BadFrame = "bad_frame", http: None, ws: true;
    /// A number too large for a double.
    NotFinite = "not_finite", http: None, ws: true;
    /// A number outside its range.
    OutOfRange = "out_of_range", http: None, ws: true;
    /// More humans than a frame may hold.
    TooManyHumans = "too_many_humans", http: None, ws: true;
    /// A binary frame.
    BinaryNotSupported = "binary_not_supported", http: None, ws: true;
    /// A frame over the size limit (the connection closes with 1009).
    FrameTooLarge = "frame_too_large", http: None, ws: true;
    /// The episode moved to another replica (the connection closes with 1012).
    Moved = "moved", http: None, ws: true;
    /// A frame sent on the read-only watch stream.
    ReadOnly = "read_only", http: None, ws: true;
}

/// What a client is told about an internal error (`internal`), over REST and WebSocket alike; the
/// detail goes to the log only.
pub const INTERNAL_MESSAGE: &str = "internal error; the server's log has the details";

impl ErrorCode {
    /// The codes a REST answer may carry, in the table's order.
    pub fn rest() -> impl Iterator<Item = ErrorCode> {
        ErrorCode::ALL.iter().copied().filter(|c| c.http_status().is_some())
    }

    /// The codes a WebSocket `error` frame may carry, in the table's order.
    pub fn websocket_codes() -> impl Iterator<Item = ErrorCode> {
        ErrorCode::ALL.iter().copied().filter(|c| c.websocket())
    }

    /// `codes` as the OpenAPI document lists them: `` `a`, `b`, ... ``.
    pub fn listed(codes: impl Iterator<Item = ErrorCode>) -> String {
        codes.map(|c| format!("`{}`", c.as_str())).collect::<Vec<_>>().join(", ")
    }
}

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl PartialEq<&str> for ErrorCode {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

impl From<&SentenceError> for ErrorCode {
    fn from(e: &SentenceError) -> Self {
        match e {
            SentenceError::TooLong { .. } => ErrorCode::TextTooLong,
            SentenceError::Empty => ErrorCode::EmptyText,
            SentenceError::Hidden(_) => ErrorCode::HiddenCharacter,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::EpisodeError;

    #[test]
    fn serde_writes_and_reads_each_code_as_as_str() {
        for &code in ErrorCode::ALL {
            let json = serde_json::to_string(&code).unwrap();
            assert_eq!(json, format!("\"{}\"", code.as_str()));
            assert_eq!(serde_json::from_str::<ErrorCode>(&json).unwrap(), code);
        }
    }

    #[test]
    fn each_code_is_spelled_once_and_goes_somewhere() {
        let mut seen = std::collections::HashSet::new();
        for &code in ErrorCode::ALL {
            assert!(seen.insert(code.as_str()), "{code} twice");
            assert!(code.http_status().is_some() || code.websocket(), "{code} is sent nowhere");
            assert!(code.as_str().bytes().all(|b| b.is_ascii_lowercase() || b == b'_'), "{code}");
        }
    }

    #[test]
    fn every_episode_error_maps_to_a_code_a_rest_answer_may_carry() {
        let errors = [
            EpisodeError::NotFound("e".into()),
            EpisodeError::Ended("e".into()),
            EpisodeError::Invalid("x".into()),
            EpisodeError::UnknownMethod("m".into()),
            EpisodeError::UnknownLlm { name: "l".into(), available: "offline".into() },
            EpisodeError::Sentence(SentenceError::Empty),
            EpisodeError::Busy("b".into()),
            EpisodeError::RateLimited { retry_after_s: 1.0 },
            EpisodeError::ClientLimit("c".into()),
            EpisodeError::Forbidden,
            EpisodeError::Moving("m".into()),
            EpisodeError::TimeWentBack { t: 0.0, last: 1.0 },
            EpisodeError::Elsewhere { id: "e".into(), url: None },
            EpisodeError::Recording("r".into()),
        ];
        for e in &errors {
            assert!(e.code().http_status().is_some(), "{e}");
        }
    }
}
