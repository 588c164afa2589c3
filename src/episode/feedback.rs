//! One feedback sentence, start to finish: parse it against the current guidance, apply the patch,
//! and commit the sentence and any new guidance version in one transaction. The caller swaps the
//! guidance in only after this returns, so nothing is acknowledged or acted on before it is stored.
//! A parser failure is stored too (with its error) and changes nothing.

use std::collections::BTreeMap;

use crowdsim::{Field, Guidance, Observation, Point};

use super::EpisodeError;
use crate::guidance::{Applied, Clamp, GuidanceParser, ParseContext, apply_sentence};
use crate::memory::{Channel, FeedbackRecord, Store, now_ms};
use crate::metric_names;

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
    let applied = apply_sentence(parser, s.text, current, ctx).await;
    let stored_parser = applied.stored_parser(parser.name());
    let Applied { next, changed, understood, clamped, error, .. } = applied;
    let record = FeedbackRecord {
        episode_id: s.episode_id.to_string(),
        channel: s.channel,
        text: s.text.to_string(),
        parser: stored_parser,
        understood: understood.clone(),
        changed: changed.clone(),
        clamped: clamped.clone(),
        guidance_version: next.version,
        error,
        received_at_ms,
    };
    let new_version = (!changed.is_empty()).then_some(&next);
    store.commit_feedback(&record, new_version).await?;
    metrics::counter!(metric_names::FEEDBACK, "channel" => s.channel.as_str()).increment(1);
    Ok(Interpreted { guidance: next, understood, changed, clamped, channel: s.channel })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Mode;
    use crate::guidance::{ParseError, ParseOutcome};
    use crate::memory::NewEpisode;

    struct Panicking;

    #[async_trait::async_trait]
    impl GuidanceParser for Panicking {
        fn name(&self) -> &'static str {
            "panicking"
        }
        async fn parse(
            &self,
            _: &str,
            _: &Guidance,
            _: ParseContext<'_>,
        ) -> Result<ParseOutcome, ParseError> {
            panic!("scripted failure")
        }
    }

    #[tokio::test]
    async fn a_parser_that_panics_is_a_stored_failure_that_changes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("m.db")).await.unwrap();
        let g = Guidance::default_for(crowdsim::Task::P2p);
        let landmarks = BTreeMap::new();
        let ep = NewEpisode {
            id: "e1",
            token_sha256: "t",
            task: crowdsim::Task::P2p,
            method: crate::control::Method::Orca,
            mode: Mode::Realtime,
            llm: "offline",
            landmarks: &landmarks,
            kinematics: Default::default(),
            created_at_ms: 0,
            lease_owner: "r1",
            client_addr: None,
            watch_token_sha256: "w",
        };
        store.create_episode(&ep, &g).await.unwrap();
        let history = [g.clone()];
        let sentence = Sentence {
            episode_id: "e1",
            text: "slow down",
            channel: Channel::Rest,
            history: &history,
            landmarks: &landmarks,
            observation: None,
        };
        let done = interpret(&Panicking, &store, sentence).await.unwrap();
        assert!(done.changed.is_empty() && done.guidance == g, "{done:?}");
        let stored = store.feedback("e1").await.unwrap();
        assert_eq!(stored.len(), 1);
        assert!(stored[0].error.as_deref().is_some_and(|e| e.contains("scripted failure")), "{stored:?}");
    }
}
