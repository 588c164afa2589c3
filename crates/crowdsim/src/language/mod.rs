//! Language events of an episode: the user's opening request and the optional mid-task feedback, as
//! English sentences paired with the ground truth they mean.
//!
//! Methods only ever see `Utterance::text`; the metrics judge them on `patch` / `truth`. Sentences come
//! from named templates (`Utterance::template`), each a list of phrasings with slots (`{goal}`, `{d}`,
//! ...) and a fixed list of parts that say what the sentence changes, so the text and the truth are
//! built from the same values and cannot drift apart. Relative phrasings ("give people more room",
//! "slow down") use the pub constants below, which the offline guidance parser shares, so "more room"
//! means the same +0.5 m on both sides. This module never hand-builds a guidance: truth is always
//! `Guidance::apply` of a patch whose values were clamped into range first.

use std::collections::BTreeMap;

use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

use crate::guidance::{
    FOLLOW_DISTANCE_RANGE, GOAL_COORD_RANGE, Guidance, GuidancePatch, MAX_SPEED_RANGE, Norm, Point, Range,
    SOCIAL_DISTANCE_RANGE, Task,
};

mod templates;
use templates::*;

/// "Give people more room": social distance grows by this much (metres).
pub const MORE_ROOM_M: f64 = 0.5;
/// "You can come closer": social distance shrinks by this much (metres).
pub const CLOSER_M: f64 = 0.2;
/// "Slow down": the speed limit is multiplied by this.
pub const SLOWER_FACTOR: f64 = 0.7;
/// "Speed up", "faster": the speed limit is multiplied by this.
pub const FASTER_FACTOR: f64 = 1.3;
/// "Stay closer to me" / "stay further back": follow distance changes by this much (metres).
pub const FOLLOW_STEP_M: f64 = 0.5;
/// Goals lie on a grid of this pitch (metres), so coordinates read naturally with one decimal.
pub const GOAL_GRID_M: f64 = 0.5;
/// Sampled goals are at least this far (metres) from the robot, so a goal change is a real task.
pub const MIN_GOAL_DISTANCE_M: f64 = 3.0;

/// Relative changes are rounded to centimetres (cm/s for speeds) so the value reads cleanly and the
/// simulator and the parser land on bit-identical numbers.
fn round_cm(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

/// `value + delta`, rounded and clamped into `range`: the meaning of a relative distance phrase.
pub fn shifted(value: f64, delta: f64, range: Range) -> f64 {
    range.clamp(round_cm(value + delta)).map_or(value, |(v, _)| v)
}

/// `value * factor`, rounded and clamped into `range`: the meaning of a relative speed phrase.
pub fn scaled(value: f64, factor: f64, range: Range) -> f64 {
    range.clamp(round_cm(value * factor)).map_or(value, |(v, _)| v)
}

/// `patch` without the fields that would leave `current` as it is. Both the simulator's truth and the
/// offline parser report patches in this form, so "the same meaning" is plain equality.
pub fn effective_patch(current: &Guidance, patch: &GuidancePatch) -> GuidancePatch {
    GuidancePatch {
        task: patch.task.filter(|t| *t != current.task),
        goal: patch.goal.filter(|g| current.goal != Some(*g)),
        user_id: patch.user_id.filter(|u| current.user_id != Some(*u)),
        social_distance_m: patch.social_distance_m.filter(|v| *v != current.social_distance_m),
        max_speed: patch.max_speed.filter(|v| *v != current.max_speed),
        norm: patch.norm.filter(|n| *n != current.norm),
        follow_distance_m: patch.follow_distance_m.filter(|v| *v != current.follow_distance_m),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UtteranceKind {
    /// The opening sentence of an episode.
    Request,
    /// A sentence said mid-task that changes the guidance.
    Feedback,
}

/// One sentence and what it means.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Utterance {
    pub kind: UtteranceKind,
    pub text: String,
    /// For a request: relative to `Guidance::default_for(task)`; for feedback: relative to the
    /// guidance current when it fires. Only fields that really change are set (`effective_patch`).
    pub patch: GuidancePatch,
    /// The guidance the sentence means. A request's truth is version 1.
    pub truth: Guidance,
    /// The stable name of the template the sentence came from.
    pub template: &'static str,
}

/// What the sentence generator may refer to.
#[derive(Debug, Clone, Copy)]
pub struct LanguageContext<'a> {
    pub task: Task,
    /// The user's tracking id (HF requests follow this user).
    pub user_id: u32,
    /// Named places the user may mention ("door" -> (x, y)).
    pub landmarks: &'a BTreeMap<String, Point>,
    /// Goals are sampled inside [-w, w] on both axes.
    pub arena_half_width: f64,
    pub robot_position: Point,
    /// A goal the scene fixes (a P2P request names this one instead of drawing one).
    pub goal: Option<Point>,
}

/// The opening request of an episode: a P2P request always names a goal; an HF request sets the user
/// to follow. Either may carry preferences (distance, speed, norm, follow distance).
pub fn request<R: Rng>(rng: &mut R, ctx: &LanguageContext) -> Utterance {
    let base = Guidance::default_for(ctx.task);
    let scene = Scene { ctx, current: &base, must_change: false };
    let pool = match ctx.task {
        Task::P2p => REQUESTS_P2P,
        Task::Hf => REQUESTS_HF,
    };
    let (template, text, mut patch) = speak(rng, &scene, pool);
    if ctx.task == Task::Hf {
        patch.user_id = Some(ctx.user_id);
    }
    let patch = effective_patch(&base, &patch);
    let (mut truth, _) = base.apply(&patch).expect("language: request values are clamped into range");
    truth.version = 1;
    Utterance { kind: UtteranceKind::Request, text, patch, truth, template }
}

/// A mid-task feedback sentence that changes `current`. It never moves the goal in HF (the robot
/// follows the user there) and never repeats a value already in force.
pub fn feedback<R: Rng>(rng: &mut R, ctx: &LanguageContext, current: &Guidance) -> Utterance {
    let scene = Scene { ctx, current, must_change: true };
    let (template, text, patch) = speak(rng, &scene, FEEDBACK);
    let patch = effective_patch(current, &patch);
    let (truth, _) = current.apply(&patch).expect("language: feedback values are clamped into range");
    Utterance { kind: UtteranceKind::Feedback, text, patch, truth, template }
}

struct Scene<'a> {
    ctx: &'a LanguageContext<'a>,
    current: &'a Guidance,
    /// Feedback must change something: absolute values differ from the current ones and relative
    /// parts are only chosen when they can move the value.
    must_change: bool,
}

impl Scene<'_> {
    fn fits(&self, template: &Template) -> bool {
        if template.task.is_some_and(|t| t != self.ctx.task) {
            return false;
        }
        let g = self.current;
        template.parts.iter().all(|part| match part {
            Place => !self.places().is_empty() && (self.must_change || self.ctx.goal.is_none()),
            MoreRoom => !self.must_change || g.social_distance_m < SOCIAL_DISTANCE_RANGE.max,
            Closer => !self.must_change || g.social_distance_m > SOCIAL_DISTANCE_RANGE.min,
            Slower => !self.must_change || g.max_speed > MAX_SPEED_RANGE.min,
            Faster => !self.must_change || (g.max_speed > 0.0 && g.max_speed < MAX_SPEED_RANGE.max),
            FollowCloser => !self.must_change || g.follow_distance_m > FOLLOW_DISTANCE_RANGE.min,
            FollowFarther => !self.must_change || g.follow_distance_m < FOLLOW_DISTANCE_RANGE.max,
            PedestriansFirst => !self.must_change || g.norm != Norm::PedestrianFirst,
            RobotFirst => !self.must_change || g.norm != Norm::RobotFirst,
            _ => true,
        })
    }

    /// Landmarks usable as a goal: valid coordinates, far enough from the robot, not the current goal.
    fn places(&self) -> Vec<(String, Point)> {
        let robot = self.ctx.robot_position.vec();
        self.ctx
            .landmarks
            .iter()
            .filter(|(_, p)| GOAL_COORD_RANGE.contains(p.x) && GOAL_COORD_RANGE.contains(p.y))
            .filter(|(_, p)| (p.vec() - robot).norm() >= MIN_GOAL_DISTANCE_M)
            .filter(|(_, p)| self.current.goal != Some(**p))
            .map(|(name, p)| (display_name(name), *p))
            .collect()
    }

    fn value(&self, rng: &mut dyn RngCore, values: &[f64], current: f64) -> f64 {
        let options: Vec<f64> =
            values.iter().copied().filter(|v| !self.must_change || *v != current).collect();
        options[rng.random_range(0..options.len())]
    }
}

/// Picks a template that fits the scene, one of its phrasings, and fills the slots; returns the
/// template's name, the sentence and the patch it means (relative to `scene.current`).
fn speak<R: Rng>(
    rng: &mut R,
    scene: &Scene,
    pool: &'static [Template],
) -> (&'static str, String, GuidancePatch) {
    let rng: &mut dyn RngCore = rng;
    let fitting: Vec<&Template> = pool.iter().filter(|t| scene.fits(t)).collect();
    // Every pool holds templates without preconditions (plain goal, absolute distance), so it is
    // never empty; the fallback keeps this total even so.
    let template = if fitting.is_empty() { &pool[0] } else { fitting[rng.random_range(0..fitting.len())] };
    let mut text = template.phrasings[rng.random_range(0..template.phrasings.len())].to_string();
    let mut patch = GuidancePatch::default();
    for part in template.parts {
        if let (Some(slot), Some(value)) = (part.slot(), scene.fill(rng, *part, &mut text, &mut patch)) {
            text = text.replace(slot, &value);
        }
    }
    (template.name, text, patch)
}

impl Scene<'_> {
    /// What `part` means: its value set in `patch`, and the words for its slot, if it has one (a
    /// goal is written into `text` here, in whichever form the phrasing's slot asks).
    fn fill(
        &self,
        rng: &mut dyn RngCore,
        part: Part,
        text: &mut String,
        patch: &mut GuidancePatch,
    ) -> Option<String> {
        let g = self.current;
        match part {
            Goal | GoalXy | GoalPair => {
                let p = match self.ctx.goal {
                    Some(fixed) if !self.must_change => fixed,
                    _ => sample_goal(rng, self.ctx, g.goal),
                };
                patch.goal = Some(p);
                // A phrasing may write the goal in another form than the part's own slot.
                for (slot, form) in [("{goal}", Goal), ("{xy}", GoalXy), ("{pair}", GoalPair)] {
                    if text.contains(slot) {
                        *text = text.replace(slot, &coords(rng, p, form));
                    }
                }
                None
            }
            Place => {
                let places = self.places();
                let (name, p) = places[rng.random_range(0..places.len())].clone();
                patch.goal = Some(p);
                Some(name)
            }
            Dest => {
                let names: Vec<String> = self.ctx.landmarks.keys().map(|n| display_name(n)).collect();
                Some(if names.is_empty() {
                    GENERIC_DESTINATIONS[rng.random_range(0..GENERIC_DESTINATIONS.len())].to_string()
                } else {
                    names[rng.random_range(0..names.len())].clone()
                })
            }
            Social => {
                let v = self.value(rng, SOCIAL_VALUES, g.social_distance_m);
                patch.social_distance_m = Some(v);
                Some(length(rng, v))
            }
            Speed => {
                let v = self.value(rng, SPEED_VALUES, g.max_speed);
                patch.max_speed = Some(v);
                Some(speed(rng, v))
            }
            Follow => {
                let v = self.value(rng, FOLLOW_VALUES, g.follow_distance_m);
                patch.follow_distance_m = Some(v);
                Some(length(rng, v))
            }
            relative => {
                relative_change(relative, g, patch);
                None
            }
        }
    }
}

/// A part that moves a value by a step or a factor, or sets the norm: its change in `patch`.
fn relative_change(part: Part, g: &Guidance, patch: &mut GuidancePatch) {
    match part {
        MoreRoom => {
            patch.social_distance_m = Some(shifted(g.social_distance_m, MORE_ROOM_M, SOCIAL_DISTANCE_RANGE))
        }
        Closer => {
            patch.social_distance_m = Some(shifted(g.social_distance_m, -CLOSER_M, SOCIAL_DISTANCE_RANGE))
        }
        Slower => patch.max_speed = Some(scaled(g.max_speed, SLOWER_FACTOR, MAX_SPEED_RANGE)),
        Faster => patch.max_speed = Some(scaled(g.max_speed, FASTER_FACTOR, MAX_SPEED_RANGE)),
        FollowCloser => {
            patch.follow_distance_m =
                Some(shifted(g.follow_distance_m, -FOLLOW_STEP_M, FOLLOW_DISTANCE_RANGE))
        }
        FollowFarther => {
            patch.follow_distance_m = Some(shifted(g.follow_distance_m, FOLLOW_STEP_M, FOLLOW_DISTANCE_RANGE))
        }
        PedestriansFirst => patch.norm = Some(Norm::PedestrianFirst),
        RobotFirst => patch.norm = Some(Norm::RobotFirst),
        Goal | GoalXy | GoalPair | Place | Dest | Social | Speed | Follow => {}
    }
}

/// A goal on the `GOAL_GRID_M` grid inside the arena, at least `MIN_GOAL_DISTANCE_M` from the robot
/// and different from `avoid` (the current goal).
fn sample_goal(rng: &mut dyn RngCore, ctx: &LanguageContext, avoid: Option<Point>) -> Point {
    let half = ctx.arena_half_width.abs().min(GOAL_COORD_RANGE.max);
    let n = ((half / GOAL_GRID_M).floor() as i64).max(1);
    let robot = ctx.robot_position.vec();
    let ok = |p: Point| (p.vec() - robot).norm() >= MIN_GOAL_DISTANCE_M && Some(p) != avoid;
    for _ in 0..256 {
        let p = Point::new(
            rng.random_range(-n..=n) as f64 * GOAL_GRID_M,
            rng.random_range(-n..=n) as f64 * GOAL_GRID_M,
        );
        if ok(p) {
            return p;
        }
    }
    // A tiny arena: the corner farthest from the robot is as good as it gets.
    let edge = n as f64 * GOAL_GRID_M;
    let corner = |c: f64| if c > 0.0 { -edge } else { edge };
    Point::new(corner(robot.x), corner(robot.y))
}

/// "main_exit" -> "main exit": how a landmark is spoken.
fn display_name(name: &str) -> String {
    name.replace(['_', '-'], " ").to_lowercase()
}

/// A number as written in a sentence: integers bare ("2"), otherwise one decimal ("2.5").
fn num(v: f64) -> String {
    if v == 0.0 {
        "0".to_string()
    } else if v.fract() == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.1}")
    }
}

fn one<'s>(rng: &mut dyn RngCore, options: &[&'s str]) -> &'s str {
    options[rng.random_range(0..options.len())]
}

fn coords(rng: &mut dyn RngCore, p: Point, form: Part) -> String {
    let (x, y) = (num(p.x), num(p.y));
    // "-0.0" never appears: num() writes zero bare.
    let (x1, y1) = (
        if p.x == 0.0 { "0.0".into() } else { format!("{:.1}", p.x) },
        if p.y == 0.0 { "0.0".into() } else { format!("{:.1}", p.y) },
    );
    match form {
        GoalXy => one(rng, &["x {x} y {y}", "x {x}, y {y}", "x = {x}, y = {y}"]),
        GoalPair => "{x} {y}",
        _ => one(rng, &["({x1}, {y1})", "({x}, {y})", "{x}, {y}"]),
    }
    .replace("{x1}", &x1)
    .replace("{y1}", &y1)
    .replace("{x}", &x)
    .replace("{y}", &y)
}

/// A length in one of the ways people say it.
fn length(rng: &mut dyn RngCore, v: f64) -> String {
    let n = num(v);
    let s = if v == 1.0 { "" } else { "s" };
    let mut forms = vec![format!("{n} m"), format!("{n} metre{s}"), format!("{n} meter{s}"), format!("{n}m")];
    forms.push(format!("{} cm", (v * 100.0).round()));
    let words: &[&str] = match (v * 10.0).round() as i64 {
        5 => &["half a metre"],
        10 => &["a metre", "one metre"],
        15 => &["one and a half metres", "a metre and a half"],
        20 => &["two metres"],
        25 => &["two and a half metres"],
        _ => &[],
    };
    forms.extend(words.iter().map(|w| w.to_string()));
    forms.swap_remove(rng.random_range(0..forms.len()))
}

/// A speed in one of the ways people say it.
fn speed(rng: &mut dyn RngCore, v: f64) -> String {
    let n = num(v);
    let s = if v == 1.0 { "" } else { "s" };
    let mut forms =
        vec![format!("{n} m/s"), format!("{n} metre{s} per second"), format!("{n} meter{s} per second")];
    match (v * 10.0).round() as i64 {
        5 => forms.push("half a metre per second".into()),
        10 => forms.push("one metre per second".into()),
        _ => {}
    }
    forms.swap_remove(rng.random_range(0..forms.len()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::collections::BTreeSet;

    fn landmarks() -> BTreeMap<String, Point> {
        BTreeMap::from([
            ("door".to_string(), Point::new(4.0, 5.0)),
            ("main_exit".to_string(), Point::new(-5.0, 0.0)),
            ("kitchen".to_string(), Point::new(0.0, -6.0)),
        ])
    }

    fn ctx(task: Task, marks: &BTreeMap<String, Point>) -> LanguageContext<'_> {
        LanguageContext {
            task,
            user_id: 7,
            landmarks: marks,
            arena_half_width: 6.0,
            robot_position: Point::new(0.0, -4.0),
            goal: None,
        }
    }

    /// A request, then feedback on its truth, for one seed.
    fn episode(seed: u64, task: Task, marks: &BTreeMap<String, Point>) -> (Utterance, Utterance) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let c = ctx(task, marks);
        let req = request(&mut rng, &c);
        let fb = feedback(&mut rng, &c, &req.truth);
        (req, fb)
    }

    #[test]
    fn the_same_seed_gives_the_same_sentences_and_truth() {
        let marks = landmarks();
        for seed in 0..50 {
            for task in [Task::P2p, Task::Hf] {
                assert_eq!(episode(seed, task, &marks), episode(seed, task, &marks));
            }
        }
        let texts: BTreeSet<String> = (0..50).map(|s| episode(s, Task::P2p, &marks).0.text).collect();
        assert!(texts.len() > 20, "seeds should vary the sentence");
    }

    #[test]
    fn every_template_is_reachable_over_many_seeds() {
        let marks = landmarks();
        let mut seen = BTreeSet::new();
        for seed in 0..3000 {
            for task in [Task::P2p, Task::Hf] {
                let (req, fb) = episode(seed, task, &marks);
                seen.insert(req.template);
                seen.insert(fb.template);
            }
        }
        for template in REQUESTS_P2P.iter().chain(REQUESTS_HF).chain(FEEDBACK) {
            assert!(seen.contains(template.name), "{} never produced", template.name);
        }
    }

    #[test]
    fn there_are_at_least_eight_templates_per_kind_with_unique_names() {
        assert!(REQUESTS_P2P.len() >= 8 && REQUESTS_HF.len() >= 8 && FEEDBACK.len() >= 8);
        let all: Vec<&str> = REQUESTS_P2P.iter().chain(REQUESTS_HF).chain(FEEDBACK).map(|t| t.name).collect();
        let unique: BTreeSet<&str> = all.iter().copied().collect();
        assert_eq!(unique.len(), all.len());
    }

    /// Every part of `template` with a slot has it in `phrasing` (a goal in any of its forms).
    fn assert_phrasing_has_its_slots(template: &Template, phrasing: &str) {
        for part in template.parts {
            let found = match part {
                Goal | GoalXy | GoalPair => ["{goal}", "{xy}", "{pair}"].iter().any(|s| phrasing.contains(s)),
                other => match other.slot() {
                    Some(slot) => phrasing.contains(slot),
                    None => continue,
                },
            };
            assert!(found, "{}: `{phrasing}` lacks the slot of {part:?}", template.name);
        }
    }

    #[test]
    fn every_phrasing_fills_exactly_its_templates_slots() {
        for template in REQUESTS_P2P.iter().chain(REQUESTS_HF).chain(FEEDBACK) {
            for phrasing in template.phrasings {
                assert_phrasing_has_its_slots(template, phrasing);
            }
        }
        let marks = landmarks();
        for seed in 0..500 {
            let (req, fb) = episode(seed, Task::P2p, &marks);
            assert!(!req.text.contains('{') && !fb.text.contains('{'), "{} / {}", req.text, fb.text);
        }
    }

    #[test]
    fn truth_is_always_valid_and_matches_the_patch() {
        let marks = landmarks();
        let empty = BTreeMap::new();
        for seed in 0..2000 {
            for task in [Task::P2p, Task::Hf] {
                for m in [&marks, &empty] {
                    let (req, fb) = episode(seed, task, m);
                    req.truth.validate().unwrap();
                    fb.truth.validate().unwrap();
                    assert_eq!(req.truth.version, 1);
                    assert_eq!(req.truth.task, task);
                    assert_eq!(Guidance::default_for(task).apply(&req.patch).unwrap().0.goal, req.truth.goal);
                    assert_eq!(req.truth.apply(&fb.patch).unwrap().0, fb.truth);
                    assert!(!fb.patch.is_empty(), "feedback `{}` changes nothing", fb.text);
                }
            }
        }
    }

    #[test]
    fn p2p_requests_name_a_goal_on_the_grid_away_from_the_robot() {
        let marks = landmarks();
        for seed in 0..1000 {
            let (req, _) = episode(seed, Task::P2p, &marks);
            let goal = req.truth.goal.expect("P2P request without a goal");
            assert!((goal.vec() - Point::new(0.0, -4.0).vec()).norm() >= MIN_GOAL_DISTANCE_M);
            if !req.template.contains("place") {
                assert_eq!((goal.x / GOAL_GRID_M).fract(), 0.0);
                assert_eq!((goal.y / GOAL_GRID_M).fract(), 0.0);
                assert!(goal.x.abs() <= 6.0 && goal.y.abs() <= 6.0);
            }
        }
    }

    #[test]
    fn hf_requests_set_the_user_and_no_goal() {
        let marks = landmarks();
        for seed in 0..300 {
            let (req, _) = episode(seed, Task::Hf, &marks);
            assert_eq!(req.truth.user_id, Some(7));
            assert_eq!(req.truth.goal, None);
            assert_eq!(req.kind, UtteranceKind::Request);
        }
    }

    #[test]
    fn feedback_in_hf_never_changes_the_goal() {
        let marks = landmarks();
        for seed in 0..2000 {
            let (req, fb) = episode(seed, Task::Hf, &marks);
            assert_eq!(fb.patch.goal, None, "`{}`", fb.text);
            assert_eq!(fb.truth.goal, req.truth.goal);
            assert_eq!(fb.truth.task, Task::Hf);
        }
    }

    #[test]
    fn numbers_in_sentences_have_at_most_one_decimal() {
        let marks = landmarks();
        for seed in 0..1000 {
            for task in [Task::P2p, Task::Hf] {
                let (req, fb) = episode(seed, task, &marks);
                for text in [&req.text, &fb.text] {
                    for word in text.split(|c: char| !(c.is_ascii_digit() || c == '.')) {
                        let decimals = word.trim_end_matches('.').split('.').nth(1).map_or(0, str::len);
                        assert!(decimals <= 1, "`{text}`");
                    }
                }
            }
        }
    }

    #[test]
    fn relative_phrases_use_the_shared_constants() {
        let g = Guidance::default_for(Task::P2p);
        assert_eq!(shifted(g.social_distance_m, MORE_ROOM_M, SOCIAL_DISTANCE_RANGE), 0.9);
        assert_eq!(shifted(g.social_distance_m, -CLOSER_M, SOCIAL_DISTANCE_RANGE), 0.2);
        assert_eq!(scaled(g.max_speed, SLOWER_FACTOR, MAX_SPEED_RANGE), 0.7);
        assert_eq!(shifted(1.8, MORE_ROOM_M, SOCIAL_DISTANCE_RANGE), 2.0);
        assert_eq!(scaled(1.8, FASTER_FACTOR, MAX_SPEED_RANGE), 2.0);
    }

    #[test]
    fn feedback_on_a_stopped_robot_is_still_valid() {
        let marks = landmarks();
        let c = ctx(Task::P2p, &marks);
        let stopped = Guidance::default_for(Task::P2p)
            .apply(&GuidancePatch {
                max_speed: Some(0.0),
                social_distance_m: Some(2.0),
                ..Default::default()
            })
            .unwrap()
            .0;
        for seed in 0..300 {
            let fb = feedback(&mut ChaCha8Rng::seed_from_u64(seed), &c, &stopped);
            fb.truth.validate().unwrap();
            assert!(!fb.patch.is_empty());
        }
    }

    #[test]
    fn utterance_kind_serialises_in_snake_case() {
        assert_eq!(serde_json::to_value(UtteranceKind::Feedback).unwrap(), "feedback");
    }
}
