//! `GrammarFirst`: the guidance parser of a language-model backend. The offline grammar reads every
//! sentence first; the model is asked only about what the grammar could not read, and only within a
//! deadline, so a sentence is never read worse than the grammar alone reads it and never waits longer
//! than the deadline.
//!
//! The rule (docs/methods.md, "Reading a sentence with a language model"):
//! 1. The grammar's reading is computed first. When it leaves no clause unread
//!    (`grammar::Reading::unread` is empty) it is the answer, at once, and the model is not called.
//! 2. Otherwise the model is asked about the whole sentence. Its answer can only add: a field the
//!    grammar set keeps the grammar's value, and a field the model adds must be grounded in the
//!    sentence (a number it sets is written in the sentence; a goal is a landmark named in it or
//!    coordinates written in it). Whatever fails that check is dropped and said.
//! 3. A model that fails, answers something invalid or answers after the deadline leaves the
//!    grammar's reading in force, and `understood` says so.
//!
//! `understood` ends with which reader answered, in brackets: `[grammar]`, `[language model, 1.3
//! s]`, `[grammar and language model, 1.3 s]` or `[grammar; the language model timed out]`, and
//! `ParseOutcome::answered_by` carries the same for the stored record.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crowdsim::language::effective_patch;
use crowdsim::{Field, Guidance, GuidancePatch, Point};

use super::offline::OfflineParser;
use super::{GuidanceParser, ParseContext, ParseError, ParseOutcome};

/// How close a number the model gives must be to one written in the sentence to count as it.
const SAME_NUMBER: f64 = 1e-6;

pub struct GrammarFirst {
    grammar: OfflineParser,
    model: Arc<dyn GuidanceParser>,
    /// The longest a sentence waits for the model; then the grammar's reading is the answer.
    deadline: Duration,
}

impl GrammarFirst {
    pub fn new(model: Arc<dyn GuidanceParser>, deadline: Duration) -> Self {
        Self { grammar: OfflineParser::new(), model, deadline }
    }
}

#[async_trait::async_trait]
impl GuidanceParser for GrammarFirst {
    fn name(&self) -> &'static str {
        self.model.name()
    }

    async fn parse(
        &self,
        text: &str,
        current: &Guidance,
        ctx: ParseContext<'_>,
    ) -> Result<ParseOutcome, ParseError> {
        let (mut grammar, reading) = self.grammar.parse_reading(text, current, ctx);
        if reading.unread.is_empty() {
            grammar.answered_by = "grammar";
            grammar.understood.push_str(" [grammar]");
            return Ok(grammar);
        }
        let started = Instant::now();
        let asked = tokio::time::timeout(self.deadline, self.model.parse(text, current, ctx)).await;
        let took = started.elapsed().as_secs_f64();
        let model = match asked {
            Ok(Ok(model)) => model,
            Ok(Err(e)) => {
                let ParseError::Backend(why) = e;
                tracing::info!(error = %why, "the language model did not read the sentence; the grammar's reading stands");
                // The client's own deadline (the same length) may fire first.
                let said = if why.contains("deadline") {
                    "the language model timed out"
                } else {
                    "the language model failed"
                };
                return Ok(fallback(grammar, said));
            }
            Err(_) => return Ok(fallback(grammar, "the language model timed out")),
        };
        let model_patch = effective_patch(current, &model.patch);
        // A number the grammar already read as one field grounds no other ("social distance: 1.2
        // m" is no speed of 1.2).
        let mut numbers = reading.numbers.clone();
        for used in patch_numbers(&grammar.patch) {
            if let Some(i) = numbers.iter().position(|n| (n - used).abs() <= SAME_NUMBER) {
                numbers.remove(i);
            }
        }
        let grounded = Grounding { text, numbers: &numbers, ctx };
        let mut merged = grammar.patch.clone();
        let mut added = Vec::new();
        let mut dropped = Vec::new();
        for field in fields(&model_patch) {
            if fields(&grammar.patch).contains(&field) {
                continue;
            }
            if grounded.supports(&model_patch, field) {
                copy(&model_patch, &mut merged, field);
                added.push(describe(&model_patch, field));
            } else {
                dropped.push(field);
            }
        }
        // Following needs to know whom: the id the model parser took from perception comes along.
        if merged.task == Some(crowdsim::Task::Hf) && merged.user_id.is_none() {
            merged.user_id = model.patch.user_id.or(current.user_id);
        }
        let mut clamped = grammar.clamped;
        clamped.extend(model.clamped.into_iter().filter(|c| added_field(&merged, &grammar.patch, c.field)));
        let grammar_read_something = !reading.intents.is_empty();
        let (answered_by, mut understood) = match (grammar_read_something, added.is_empty()) {
            (true, true) => ("grammar", grammar.understood),
            (true, false) => (
                "grammar+model",
                format!("{} The language model added: {}.", grammar.understood, added.join("; ")),
            ),
            (false, false) => ("model", format!("Understood: {}.", added.join("; "))),
            (false, true) => ("grammar", grammar.understood),
        };
        if !dropped.is_empty() {
            let names: Vec<&str> = dropped.iter().map(|f| f.as_str()).collect();
            understood.push_str(&format!(
                " (The language model's reading of {} is not in your words, so it was not used.)",
                names.join(", ")
            ));
        }
        understood.push_str(&match answered_by {
            "grammar" => format!(" [grammar; language model {took:.1} s, nothing added]"),
            "model" => format!(" [language model, {took:.1} s]"),
            _ => format!(" [grammar and language model, {took:.1} s]"),
        });
        Ok(ParseOutcome { patch: merged, understood, clamped, answered_by })
    }
}

fn fallback(mut grammar: ParseOutcome, why: &str) -> ParseOutcome {
    grammar.answered_by = "grammar";
    grammar.understood.push_str(&format!(" [grammar; {why}]"));
    grammar
}

/// The numbers a patch holds: its distances, speed and goal coordinates.
fn patch_numbers(p: &GuidancePatch) -> Vec<f64> {
    let goal = p.goal.map(|g| [g.x, g.y]).into_iter().flatten();
    [p.social_distance_m, p.max_speed, p.follow_distance_m].into_iter().flatten().chain(goal).collect()
}

/// The fields a patch sets (the user id travels with the task).
fn fields(p: &GuidancePatch) -> Vec<Field> {
    let mut out = Vec::new();
    if p.task.is_some() {
        out.push(Field::Task);
    }
    if p.goal.is_some() {
        out.push(Field::Goal);
    }
    if p.social_distance_m.is_some() {
        out.push(Field::SocialDistanceM);
    }
    if p.max_speed.is_some() {
        out.push(Field::MaxSpeed);
    }
    if p.norm.is_some() {
        out.push(Field::Norm);
    }
    if p.follow_distance_m.is_some() {
        out.push(Field::FollowDistanceM);
    }
    out
}

fn copy(from: &GuidancePatch, to: &mut GuidancePatch, field: Field) {
    match field {
        Field::Task => {
            to.task = from.task;
            to.user_id = to.user_id.or(from.user_id);
        }
        Field::Goal => to.goal = from.goal,
        Field::SocialDistanceM => to.social_distance_m = from.social_distance_m,
        Field::MaxSpeed => to.max_speed = from.max_speed,
        Field::Norm => to.norm = from.norm,
        Field::FollowDistanceM => to.follow_distance_m = from.follow_distance_m,
        _ => {}
    }
}

/// Whether `field` came from the model: set in the merged patch and not by the grammar.
fn added_field(merged: &GuidancePatch, grammar: &GuidancePatch, field: Field) -> bool {
    fields(merged).contains(&field) && !fields(grammar).contains(&field)
}

fn describe(p: &GuidancePatch, field: Field) -> String {
    match field {
        Field::Task => format!("task {}", p.task.map_or("?".into(), |t| t.to_string())),
        Field::Goal => p.goal.map_or("goal".into(), |g| format!("go to ({:.1}, {:.1})", g.x, g.y)),
        Field::SocialDistanceM => format!("social distance {:.1} m", p.social_distance_m.unwrap_or(0.0)),
        Field::MaxSpeed => format!("max speed {:.2} m/s", p.max_speed.unwrap_or(0.0)),
        Field::Norm => format!("norm {}", p.norm.map_or("?".into(), |n| n.to_string())),
        Field::FollowDistanceM => format!("follow distance {:.1} m", p.follow_distance_m.unwrap_or(0.0)),
        other => other.to_string(),
    }
}

/// Word stems without which a sentence does not speak of following (or of no longer following).
const TASK_WORDS: &[&str] = &["follow", "with me", "behind", "accompan", "along", "lead", "after me"];
/// Word stems without which a sentence does not speak of who goes first.
const NORM_WORDS: &[&str] = &["first", "priority", "way", "yield", "wait", "pass", "precedence"];

/// What the sentence itself supports: its numbers and the landmarks it names.
struct Grounding<'a> {
    text: &'a str,
    numbers: &'a [f64],
    ctx: ParseContext<'a>,
}

impl Grounding<'_> {
    fn says(&self, stems: &[&str]) -> bool {
        let text = self.text.to_lowercase();
        stems.iter().any(|s| text.contains(s))
    }

    fn written(&self, x: f64) -> bool {
        self.numbers.iter().any(|n| (n - x).abs() <= SAME_NUMBER)
    }

    /// A landmark at `at` whose name, or the last word of it, the sentence contains.
    fn named_place(&self, at: Point) -> bool {
        let text = self.text.to_lowercase();
        self.ctx.landmarks.iter().filter(|(_, p)| **p == at).any(|(name, _)| {
            let name = name.to_lowercase().replace('_', " ");
            text.contains(&name) || name.split(' ').next_back().is_some_and(|last| text.contains(last))
        })
    }

    fn supports(&self, p: &GuidancePatch, field: Field) -> bool {
        match field {
            Field::Goal => {
                p.goal.is_some_and(|g| self.named_place(g) || (self.written(g.x) && self.written(g.y)))
            }
            Field::SocialDistanceM => p.social_distance_m.is_some_and(|x| self.written(x)),
            Field::MaxSpeed => p.max_speed.is_some_and(|x| self.written(x)),
            Field::FollowDistanceM => p.follow_distance_m.is_some_and(|x| self.written(x)),
            // A task or a norm has no number to check: the sentence must at least speak of it.
            Field::Task => self.says(TASK_WORDS) || p.goal.is_some(),
            Field::Norm => self.says(NORM_WORDS),
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;
    use std::sync::atomic::{AtomicUsize, Ordering};

    use crowdsim::{Norm, Task};

    use super::*;

    /// A model parser that answers a fixed patch after `delay`, counting its calls.
    struct Model {
        patch: GuidancePatch,
        delay: Duration,
        calls: AtomicUsize,
    }

    #[async_trait::async_trait]
    impl GuidanceParser for Model {
        fn name(&self) -> &'static str {
            "openai"
        }
        async fn parse(
            &self,
            _: &str,
            _: &Guidance,
            _: ParseContext<'_>,
        ) -> Result<ParseOutcome, ParseError> {
            self.calls.fetch_add(1, Ordering::SeqCst);
            tokio::time::sleep(self.delay).await;
            Ok(ParseOutcome {
                patch: self.patch.clone(),
                understood: "model".into(),
                clamped: vec![],
                answered_by: "model",
            })
        }
    }

    fn parser(patch: GuidancePatch, delay_ms: u64) -> (GrammarFirst, Arc<Model>) {
        let model =
            Arc::new(Model { patch, delay: Duration::from_millis(delay_ms), calls: AtomicUsize::new(0) });
        (GrammarFirst::new(model.clone(), Duration::from_millis(200)), model)
    }

    async fn parse(p: &GrammarFirst, text: &str) -> ParseOutcome {
        let mut landmarks = BTreeMap::new();
        landmarks.insert("kitchen".to_string(), Point::new(0.0, -6.0));
        let ctx = ParseContext { landmarks: &landmarks, history: &[], observation: None };
        p.parse(text, &Guidance::default_for(Task::P2p), ctx).await.unwrap()
    }

    #[tokio::test]
    async fn a_sentence_the_grammar_reads_completely_never_reaches_the_model() {
        let (p, model) = parser(GuidancePatch { max_speed: Some(2.0), ..Default::default() }, 0);
        let out = parse(&p, "Please slow down to 0.4 m/s, thanks!").await;
        assert_eq!(out.patch.max_speed, Some(0.4));
        assert_eq!(out.answered_by, "grammar");
        assert!(out.understood.ends_with("[grammar]"), "{}", out.understood);
        assert_eq!(model.calls.load(Ordering::SeqCst), 0);
    }

    #[tokio::test]
    async fn the_model_adds_only_grounded_fields_the_grammar_left_unset() {
        let patch = GuidancePatch {
            max_speed: Some(0.9),
            social_distance_m: Some(1.5),
            follow_distance_m: Some(3.0),
            norm: Some(Norm::PedestrianFirst),
            ..Default::default()
        };
        let (p, model) = parser(patch, 0);
        let out = parse(&p, "max speed 0.6, and mind the kids: 1.5 from them").await;
        assert_eq!(model.calls.load(Ordering::SeqCst), 1);
        assert_eq!(out.patch.max_speed, Some(0.6), "the grammar's value wins");
        assert_eq!(out.patch.social_distance_m, Some(1.5));
        assert_eq!(out.patch.follow_distance_m, None, "3 is not written in the sentence");
        assert_eq!(out.patch.norm, None, "the sentence says nothing of who goes first");
        assert_eq!(out.answered_by, "grammar+model");
        assert!(out.understood.contains("not in your words"), "{}", out.understood);
    }

    #[tokio::test]
    async fn a_number_the_grammar_read_grounds_no_other_field() {
        let patch =
            GuidancePatch { max_speed: Some(1.2), follow_distance_m: Some(1.2), ..Default::default() };
        let (p, model) = parser(patch, 0);
        let out = parse(&p, "social distance: 1.2 m").await;
        assert_eq!(model.calls.load(Ordering::SeqCst), 1, "the clause `social distance` alone is unread");
        assert_eq!(out.patch.social_distance_m, Some(1.2));
        assert_eq!((out.patch.max_speed, out.patch.follow_distance_m), (None, None), "{}", out.understood);
    }

    #[tokio::test]
    async fn a_late_model_leaves_the_grammars_reading_and_says_so() {
        let (p, _) = parser(GuidancePatch { social_distance_m: Some(2.0), ..Default::default() }, 2_000);
        let started = Instant::now();
        let out = parse(&p, "go to the kitchen and mind the toddlers near the stairs").await;
        assert!(started.elapsed() < Duration::from_secs(1));
        assert_eq!(out.patch.goal, Some(Point::new(0.0, -6.0)));
        assert_eq!(out.answered_by, "grammar");
        assert!(out.understood.ends_with("[grammar; the language model timed out]"), "{}", out.understood);
    }
}
