//! The offline guidance parser against a hand-written set of sentences (`fixtures/sentences.toml`),
//! phrased the way people type and written apart from the simulator's templates, so it measures the
//! grammar on words it was not built from. Each sentence's whole patch must match, and sentences
//! that command nothing must be answered "Not understood". The test reports the score, the share of
//! sentences read right, and fails below `MIN_SCORE`.

#[path = "support/parse_context.rs"]
mod parse_context;

use crowdsim::{Guidance, GuidancePatch};
use parse_context::{USER, hf, landmarks, observation, p2p, parse_with, with};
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
    let text = include_str!("fixtures/sentences.toml");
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
