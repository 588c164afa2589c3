//! The offline guidance parser against a hand-written set of sentences (`fixtures/sentences.toml`),
//! phrased the way people type and written apart from the simulator's templates, so it measures the
//! grammar on words it was not built from. Each sentence's whole patch must match, and sentences
//! that command nothing must be answered "Not understood". The test reports the score, the share of
//! sentences read right, and fails below `MIN_SCORE`.

use crate::support::parse_context;

use std::sync::Arc;
use std::time::Duration;

use crowdsim::{Guidance, GuidancePatch};
use parse_context::{USER, hf, landmarks, observation, p2p, parse_with, with};
use salm::guidance::grammar_first::GrammarFirst;
use salm::guidance::openai::OpenAiParser;
use salm::guidance::{GuidanceParser, ParseContext, ParseOutcome};
use salm::llm::{BackendPreset, LlmClient, LlmConfig, NoopSink, Prompts};
use serde::Deserialize;

/// The share of the set that must be read right: the measured score, 154 of 155. The one sentence
/// misread ("max speed 0.8, actually make it 0.6") says why in its note.
const MIN_SCORE: f64 = 0.993;
/// Numbers compare to this many metres (or m/s): unit conversions are not exact in binary.
const TOLERANCE: f64 = 1e-6;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SentenceSet {
    sentence: Vec<Sentence>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Sentence {
    text: String,
    #[serde(default)]
    start: Start,
    #[serde(default)]
    given: GuidancePatch,
    #[serde(default = "yes")]
    sees_user: bool,
    expect: GuidancePatch,
    /// `Some(false)`: the reply must be "Not understood"; `Some(true)`: it must not be.
    understood: Option<bool>,
    #[serde(default)]
    note: Option<String>,
}

#[derive(Deserialize, Default, Clone, Copy)]
#[serde(rename_all = "lowercase")]
enum Start {
    #[default]
    P2p,
    Hf,
}

fn yes() -> bool {
    true
}

fn sentences() -> Vec<Sentence> {
    let text = include_str!("../fixtures/sentences.toml");
    toml::from_str::<SentenceSet>(text).expect("fixtures/sentences.toml does not parse").sentence
}

impl Sentence {
    fn current(&self) -> Guidance {
        let start = match self.start {
            Start::P2p => p2p(),
            Start::Hf => hf(),
        };
        with(start, self.given.clone())
    }

    /// What went wrong with this sentence, or `None` when it was read right.
    fn misread(&self) -> Option<String> {
        let obs = observation(USER);
        let out = parse_with(&self.text, &self.current(), &landmarks(), &[], self.sees_user.then_some(&obs));
        self.judge(&out)
    }

    /// `misread` for what any parser answered.
    fn judge(&self, out: &ParseOutcome) -> Option<String> {
        let not_understood = out.understood.starts_with("Not understood");
        if same(&out.patch, &self.expect) && self.understood.is_none_or(|u| u != not_understood) {
            return None;
        }
        let note = self.note.as_deref().map(|n| format!("\n   note     {n}")).unwrap_or_default();
        Some(format!(
            "`{}`\n   expected {:?}\n   got      {:?} ({}){note}",
            self.text, self.expect, out.patch, out.understood
        ))
    }

    /// What `parser` makes of the sentence, in the same episode.
    async fn read_by(&self, parser: &dyn GuidanceParser) -> ParseOutcome {
        let obs = observation(USER);
        let marks = landmarks();
        let ctx =
            ParseContext { landmarks: &marks, history: &[], observation: self.sees_user.then_some(&obs) };
        match parser.parse(&self.text, &self.current(), ctx).await {
            Ok(out) => out,
            Err(e) => ParseOutcome {
                patch: GuidancePatch::default(),
                understood: format!("Not understood: {e}"),
                clamped: vec![],
                answered_by: "none",
            },
        }
    }
}

fn same(a: &GuidancePatch, b: &GuidancePatch) -> bool {
    let near = |x: Option<f64>, y: Option<f64>| match (x, y) {
        (Some(x), Some(y)) => (x - y).abs() < TOLERANCE,
        (x, y) => x == y,
    };
    let goal = match (a.goal, b.goal) {
        (Some(p), Some(q)) => near(Some(p.x), Some(q.x)) && near(Some(p.y), Some(q.y)),
        (p, q) => p == q,
    };
    a.task == b.task
        && goal
        && a.user_id == b.user_id
        && near(a.social_distance_m, b.social_distance_m)
        && near(a.max_speed, b.max_speed)
        && a.norm == b.norm
        && near(a.follow_distance_m, b.follow_distance_m)
}

#[test]
fn the_hand_written_sentences_are_read_as_people_mean_them() {
    let set = sentences();
    assert!(set.len() >= 100, "the set holds only {} sentences", set.len());
    let misread: Vec<String> = set.iter().filter_map(Sentence::misread).collect();
    let right = set.len() - misread.len();
    let score = right as f64 / set.len() as f64;
    println!("sentence set: {right} of {} read right, score {score:.3}", set.len());
    assert!(
        score >= MIN_SCORE,
        "score {score:.3} ({right} of {}) is below {MIN_SCORE}; misread:\n{}",
        set.len(),
        misread.join("\n")
    );
}

#[test]
fn every_expected_patch_is_a_valid_change_of_its_start() {
    for s in sentences() {
        let (next, _) = s.current().apply(&s.expect).unwrap_or_else(|e| panic!("`{}`: {e}", s.text));
        next.validate().unwrap_or_else(|e| panic!("`{}`: {e}", s.text));
    }
}

/// The same set read by SmolLM2-135M under llama.cpp (`SALM_TEST_LLM`, see tests/real_llm.rs):
/// grammar first, then the model for what the grammar leaves unread, must score at least what the
/// grammar alone scores. With `SALM_SENTENCES_MODEL_ALONE=1` the model alone reads every sentence
/// too (about ten minutes on two cores), for docs/results.md. Without `SALM_TEST_LLM` it says so and
/// passes, unless `SALM_REQUIRE_LLM=1`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_real_model_the_set_is_read_at_least_as_well_as_by_the_grammar() {
    let url = match std::env::var("SALM_TEST_LLM") {
        Ok(url) if !url.is_empty() => url,
        _ if std::env::var("SALM_REQUIRE_LLM").as_deref() == Ok("1") => {
            panic!("SALM_REQUIRE_LLM=1 but SALM_TEST_LLM names no model server")
        }
        _ => {
            eprintln!("sentence set with a real model: not run (set SALM_TEST_LLM to a llama.cpp /v1 URL)");
            return;
        }
    };
    let mut cfg = LlmConfig::for_preset(BackendPreset::Llamacpp, "smollm2");
    cfg.base_url = url;
    let client = Arc::new(LlmClient::new(cfg.clone(), Arc::new(NoopSink)).unwrap());
    let model: Arc<dyn GuidanceParser> = Arc::new(OpenAiParser::new(client, Arc::new(Prompts::embedded())));
    let both = GrammarFirst::new(model.clone(), cfg.deadline);
    let set = sentences();
    let grammar_right = set.iter().filter(|s| s.misread().is_none()).count();
    let mut both_wrong = Vec::new();
    let mut asked = 0;
    for s in &set {
        let out = s.read_by(&both).await;
        if !out.understood.ends_with("[grammar]") {
            asked += 1;
        }
        both_wrong.extend(s.judge(&out));
    }
    let both_right = set.len() - both_wrong.len();
    println!(
        "sentence set: grammar {grammar_right}/{n}, grammar then model {both_right}/{n} (the model asked about {asked})",
        n = set.len()
    );
    if std::env::var("SALM_SENTENCES_MODEL_ALONE").as_deref() == Ok("1") {
        let mut right = 0;
        for s in &set {
            let out = tokio::time::timeout(Duration::from_secs(30), s.read_by(model.as_ref())).await;
            right += usize::from(out.is_ok_and(|out| s.judge(&out).is_none()));
        }
        println!("sentence set: model alone {right}/{}", set.len());
    }
    assert!(
        both_right >= grammar_right,
        "grammar then model read {both_right}, the grammar alone {grammar_right}; misread:\n{}",
        both_wrong.join("\n")
    );
}
