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

/// A character that may not appear in a sentence: a control character other than tab, newline and
/// carriage return, a bidirectional override, embedding or isolate, or an invisible zero-width
/// character. Such characters change how a sentence reads without being seen (a NUL between two
/// clauses can join them into one), so a sentence holding one is refused before any parser sees
/// it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "the text holds the hidden character U+{code:04X} at character {at}; remove it and send the sentence again"
)]
pub struct HiddenCharacter {
    pub code: u32,
    /// Its index in the text, in characters from 0.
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
/// hidden character.
pub fn check_sentence(text: &str, max_chars: usize) -> Result<(), SentenceError> {
    check_length(text, max_chars)?;
    if text.trim().is_empty() {
        return Err(SentenceError::Empty);
    }
    Ok(hidden_character(text)?)
}

/// The length rule of `check_sentence` alone: at most `max_chars` characters.
pub fn check_length(text: &str, max_chars: usize) -> Result<(), SentenceError> {
    let len = text.chars().count();
    if len > max_chars {
        return Err(SentenceError::TooLong { len, max: max_chars });
    }
    Ok(())
}

/// The first hidden character in `text` (see `HiddenCharacter`), if any.
pub fn hidden_character(text: &str) -> Result<(), HiddenCharacter> {
    let hidden = |c: char| {
        (c.is_control() && !matches!(c, '\t' | '\n' | '\r'))
            || matches!(c, '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}' | '\u{200E}' | '\u{200F}' | '\u{061C}')
            || matches!(c, '\u{200B}'..='\u{200D}' | '\u{2060}' | '\u{FEFF}')
    };
    match text.chars().enumerate().find(|(_, c)| hidden(*c)) {
        Some((at, c)) => Err(HiddenCharacter { code: u32::from(c), at }),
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
