//! Guidance parser: the paper's high-level "LLM" module. Turns a user's sentence and the current
//! guidance into a guidance patch plus a short account of what was understood.
//!
//! Two implementations sit behind `GuidanceParser`: `offline` (a documented command grammar, the
//! default, deterministic, no network) and `openai` (any OpenAI-compatible endpoint). Whatever a
//! parser returns, the values in the patch are already clamped into the ranges of
//! `crowdsim::guidance`, and every clamp is reported in `ParseOutcome::clamped`.

mod grammar;
pub mod grammar_first;
pub mod offline;
pub mod openai;

pub use grammar::Reading;

use std::collections::BTreeMap;

use crate::metric_names;
use crowdsim::{Guidance, GuidancePatch, Observation, Point, guidance::Field};

/// A character that may not appear in a sentence or a landmark name, because it changes how the
/// text reads (to a person, or to a language model) without being seen: a NUL between two clauses
/// can join them into one, a right-to-left override shows "rood" as "door", and a TAG character
/// carries text no browser shows. `hidden_character` is the one rule:
///
/// - a control character (general category Cc: C0, DEL and C1) other than tab, newline and
///   carriage return, the whitespace a typed or transcribed sentence may hold;
/// - a format character (Cf): soft hyphen U+00AD, U+180E, the bidirectional marks, embeddings,
///   overrides and isolates (U+061C, U+200E/200F, U+202A..202E, U+2066..2069), zero-width
///   U+200B..200D, word joiner and invisible operators U+2060..2064, U+FEFF, and the TAG block;
/// - the line and paragraph separators U+2028 and U+2029 (Zl, Zp);
/// - variation selectors (U+FE00..FE0F, U+E0100..E01EF), the Hangul fillers (U+115F, U+1160,
///   U+3164, U+FFA0) and the combining grapheme joiner U+034F, which draw nothing;
/// - anything in the TAG block U+E0000..E007F, assigned or not.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field} holds the hidden character U+{code:04X} at character {at}; remove it and send it again")]
pub struct HiddenCharacter {
    /// What held it, as the client named it: `text`, `request`, a landmark's name.
    pub field: String,
    pub code: u32,
    /// Its index in the field, in characters from 0.
    pub at: usize,
}

/// What one sentence did to the guidance (`apply_sentence`).
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    /// The guidance afterwards: the current one when nothing changed.
    pub next: Guidance,
    pub changed: Vec<Field>,
    /// What the user is told.
    pub understood: String,
    pub clamped: Vec<Clamp>,
    /// Why nothing changed, when the parser failed or proposed a value the guidance refuses.
    pub error: Option<String>,
    /// Which reader answered (`ParseOutcome::answered_by`); the parser's name when it failed.
    pub answered_by: &'static str,
}

impl Applied {
    /// The parser a stored feedback row names for this sentence, read by the parser named
    /// `parser_name`: the offline backend keeps its name; a model backend's rows say which reader
    /// answered.
    pub fn stored_parser(&self, parser_name: &str) -> String {
        if parser_name == "offline" { parser_name.to_string() } else { self.answered_by.to_string() }
    }
}

/// Parse, apply, and refuse: the one way a sentence changes guidance, in the server and in the
/// harness alike. A parser failure, a panic in the parser, or a patch `Guidance::apply` refuses
/// leaves the guidance as it was, with the reason in `error`.
pub async fn apply_sentence(
    parser: &dyn GuidanceParser,
    text: &str,
    current: &Guidance,
    ctx: ParseContext<'_>,
) -> Applied {
    use futures_util::FutureExt;
    let parsed = std::panic::AssertUnwindSafe(parser.parse(text, current, ctx)).catch_unwind().await;
    let parsed = parsed.unwrap_or_else(|panic| {
        let why = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        tracing::error!(parser = parser.name(), panic = %why, "the guidance parser panicked");
        Err(ParseError::Backend(format!("the parser stopped unexpectedly ({why})")))
    });
    let unchanged = |understood: String, clamped, error: String, answered_by| Applied {
        next: current.clone(),
        changed: vec![],
        understood,
        clamped,
        error: Some(error),
        answered_by,
    };
    match parsed {
        Ok(outcome) => match current.apply(&outcome.patch) {
            Ok((next, changed)) => Applied {
                next,
                changed,
                understood: outcome.understood,
                clamped: outcome.clamped,
                error: None,
                answered_by: outcome.answered_by,
            },
            // The parser promised in-range values; if one slips through it is refused whole.
            Err(e) => unchanged(
                format!("Not understood: the parser proposed an invalid value ({e}); nothing changed."),
                outcome.clamped,
                e.to_string(),
                outcome.answered_by,
            ),
        },
        Err(e) => {
            metrics::counter!(metric_names::ERRORS, "role" => "guidance").increment(1);
            unchanged(
                "Not understood: the guidance parser failed; nothing changed.".into(),
                vec![],
                e.to_string(),
                parser.name(),
            )
        }
    }
}

/// Why a sentence is refused before any parser sees it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SentenceError {
    #[error("text is {len} characters; at most {max} are accepted")]
    TooLong { len: usize, max: usize },
    #[error("text is empty")]
    Empty,
    #[error(transparent)]
    Hidden(#[from] HiddenCharacter),
}

/// The longest sentence, in characters, that any reader is given: the default of the server's
/// `max_feedback_chars` setting and its ceiling (a larger setting is refused at start), so a
/// sentence that passed `check_sentence` is within it, and every reader reads it whole.
pub const MAX_SENTENCE_CHARS: usize = 2000;

/// The one check every feedback sentence and opening request passes, whichever way it came: at
/// most `max_chars` characters (the setting, never above `MAX_SENTENCE_CHARS`), not blank, and no
/// hidden character (`hidden_character`). `field` names the text in an error (`text`, `request`).
pub fn check_sentence(field: &str, text: &str, max_chars: usize) -> Result<(), SentenceError> {
    check_length(text, max_chars)?;
    if text.trim().is_empty() {
        return Err(SentenceError::Empty);
    }
    Ok(hidden_character(field, text)?)
}

/// The length rule of `check_sentence` alone: at most `max_chars` characters.
pub fn check_length(text: &str, max_chars: usize) -> Result<(), SentenceError> {
    let len = text.chars().count();
    if len > max_chars {
        return Err(SentenceError::TooLong { len, max: max_chars });
    }
    Ok(())
}

/// Whether `c` is a hidden character (see `HiddenCharacter` for the rule).
pub fn is_hidden(c: char) -> bool {
    use unicode_properties::{GeneralCategory, UnicodeGeneralCategory};
    match c.general_category() {
        GeneralCategory::Control => !matches!(c, '\t' | '\n' | '\r'),
        GeneralCategory::Format | GeneralCategory::LineSeparator | GeneralCategory::ParagraphSeparator => {
            true
        }
        _ => matches!(
            c,
            '\u{FE00}'..='\u{FE0F}'
                | '\u{E0100}'..='\u{E01EF}'
                | '\u{E0000}'..='\u{E007F}'
                | '\u{115F}'
                | '\u{1160}'
                | '\u{3164}'
                | '\u{FFA0}'
                | '\u{034F}'
        ),
    }
}

/// `text` with each hidden character written as `\u{XXXX}`, for echoing it in an error.
pub fn escape_hidden(text: &str) -> String {
    text.chars()
        .map(|c| if is_hidden(c) { format!("\\u{{{:04X}}}", u32::from(c)) } else { c.to_string() })
        .collect()
}

/// The first hidden character in `text`, if any; `field` names the text in the error.
pub fn hidden_character(field: &str, text: &str) -> Result<(), HiddenCharacter> {
    match text.chars().enumerate().find(|(_, c)| is_hidden(*c)) {
        Some((at, c)) => Err(HiddenCharacter { field: field.to_string(), code: u32::from(c), at }),
        None => Ok(()),
    }
}

/// What a parser may look at besides the sentence.
#[derive(Debug, Clone, Copy)]
pub struct ParseContext<'a> {
    /// Named places of the episode ("door" -> (x, y)), matched case-insensitively.
    pub landmarks: &'a BTreeMap<String, Point>,
    /// Earlier guidance versions, oldest first (for "resume", "as before").
    pub history: &'a [Guidance],
    /// The latest observation, when one has arrived (for "come to me").
    pub observation: Option<&'a Observation>,
}

/// A value the parser had to bring into range; reported to the user, never silently applied, and
/// stored with the feedback it came from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
#[schema(as = ClampRecord)]
pub struct Clamp {
    pub field: Field,
    pub requested: f64,
    pub applied: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ParseOutcome {
    /// The update to apply; empty when nothing was understood.
    pub patch: GuidancePatch,
    /// A short sentence for the user: what was understood, or that nothing was.
    pub understood: String,
    pub clamped: Vec<Clamp>,
    /// Which reader's answer this is, as stored with the feedback: `grammar`, `model` or
    /// `grammar+model` (`grammar_first`).
    pub answered_by: &'static str,
}

#[derive(Debug, thiserror::Error)]
pub enum ParseError {
    /// The backend failed (network, timeout, malformed answer); the guidance stays as it was.
    #[error("guidance parser backend failed: {0}")]
    Backend(String),
}

#[async_trait::async_trait]
pub trait GuidanceParser: Send + Sync {
    /// `offline` or `openai`, as shown to users.
    fn name(&self) -> &'static str;

    async fn parse(
        &self,
        text: &str,
        current: &Guidance,
        ctx: ParseContext<'_>,
    ) -> Result<ParseOutcome, ParseError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_invisible_or_format_character_is_hidden_and_ordinary_text_is_not() {
        let hidden = [
            0x00, 0x07, 0x1B, 0x7F, 0x85, 0x9F, 0x00AD, 0x034F, 0x061C, 0x115F, 0x1160, 0x180E, 0x200B,
            0x200C, 0x200D, 0x200E, 0x200F, 0x2028, 0x2029, 0x202A, 0x202E, 0x2060, 0x2061, 0x2062, 0x2063,
            0x2064, 0x2066, 0x2069, 0x3164, 0xFE00, 0xFE0F, 0xFEFF, 0xFFA0, 0xE0000, 0xE0001, 0xE0041,
            0xE007F, 0xE0100, 0xE01EF,
        ];
        for code in hidden {
            let c = char::from_u32(code).unwrap();
            assert!(is_hidden(c), "U+{code:04X} is hidden");
            let err = hidden_character("text", &format!("go{c}")).unwrap_err();
            assert_eq!((err.code, err.at), (code, 2));
            assert!(err.to_string().contains(&format!("U+{code:04X}")), "{err}");
        }
        assert_eq!(escape_hidden("\u{202E}ro\u{3164}od"), "\\u{202E}ro\\u{3164}od");
        for text in ["keep 1.5 m\tfrom people\r\n", "geh zur Tür, schnell", "慢一点", "café ☕ 👍", "a-b — c"]
        {
            assert_eq!(hidden_character("text", text), Ok(()), "{text:?}");
        }
    }
}
