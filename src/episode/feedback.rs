//! One feedback sentence, start to finish: parse it against the current guidance, apply the patch,
//! and commit the sentence and any new guidance version in one transaction. The caller swaps the
//! guidance in only after this returns, so nothing is acknowledged or acted on before it is stored.
//! A parser failure is stored too (with its error) and changes nothing.

use std::collections::BTreeMap;

use crowdsim::{Field, Guidance, Observation, Point};

use super::EpisodeError;
use crate::guidance::Clamp;
use crate::guidance::{GuidanceParser, ParseContext};
use crate::memory::{Channel, FeedbackRecord, Store, now_ms};

/// The stored result of one sentence.
#[derive(Debug, Clone)]
pub(super) struct Interpreted {
    /// The guidance in force afterwards (the old one when nothing changed).
    pub guidance: Guidance,
    pub understood: String,
    pub changed: Vec<Field>,
    pub clamped: Vec<Clamp>,
    pub channel: Channel,
}

pub(super) struct Sentence<'a> {
    pub episode_id: &'a str,
    pub text: &'a str,
    pub channel: Channel,
    /// Every guidance version so far, oldest first; the last is in force.
    pub history: &'a [Guidance],
    pub landmarks: &'a BTreeMap<String, Point>,
    pub observation: Option<&'a Observation>,
}

pub(super) async fn interpret(
    parser: &dyn GuidanceParser,
    store: &Store,
    s: Sentence<'_>,
) -> Result<Interpreted, EpisodeError> {
    let received_at_ms = now_ms();
    let (current, earlier) = s.history.split_last().expect("an episode always has a guidance version");
    let ctx = ParseContext { landmarks: s.landmarks, history: earlier, observation: s.observation };
    let (next, changed, understood, clamped, error) = match parser.parse(s.text, current, ctx).await {
        Ok(outcome) => {
            let clamped = outcome.clamped.clone();
            match current.apply(&outcome.patch) {
                Ok((next, changed)) => (next, changed, outcome.understood, clamped, None),
                // The parser promised in-range values; if one slips through it is refused whole.
                Err(e) => (
                    current.clone(),
                    vec![],
                    format!("Not understood: the parser proposed an invalid value ({e}); nothing changed."),
                    clamped,
                    Some(e.to_string()),
                ),
            }
        }
        Err(e) => {
            metrics::counter!("salm_errors_total", "role" => "guidance").increment(1);
            (
                current.clone(),
                vec![],
                "Not understood: the guidance parser failed; nothing changed.".to_string(),
                vec![],
                Some(e.to_string()),
            )
        }
    };
    let record = FeedbackRecord {
        episode_id: s.episode_id.to_string(),
        channel: s.channel,
        text: s.text.to_string(),
        parser: parser.name().to_string(),
        understood: understood.clone(),
        changed: changed.clone(),
        clamped: clamped.clone(),
        guidance_version: next.version,
        error,
        received_at_ms,
    };
    let new_version = (!changed.is_empty()).then_some(&next);
    store.commit_feedback(&record, new_version).await?;
    metrics::counter!("salm_feedback_total", "channel" => s.channel.as_str()).increment(1);
    Ok(Interpreted { guidance: next, understood, changed, clamped, channel: s.channel })
}
