//! The offline guidance parser: a deterministic command grammar, no network, no model. It is the
//! default parser and the one the evaluation harness uses unless told otherwise. `grammar.rs` reads
//! the words; this file turns what was read into a clamped `GuidancePatch` and the sentence
//! `understood` for the user. It understands only what is listed below; anything else is "not
//! understood" and changes nothing.
//!
//! Besides the simulator's own sentences (every one must parse to its ground truth), the grammar is
//! measured on a hand-written set of 155 sentences in the words people type,
//! `tests/fixtures/sentences.toml`: 154 are read right (score 0.994). The one misread is a
//! correction by a bare number, "max speed 0.8, actually make it 0.6": a number with no word
//! about its field is no command, and reading it as the previous clause's field is left out.
//!
//! # The grammar
//!
//! Case, punctuation and filler words do not matter. A sentence is split into clauses at `,` `;`
//! `.` `!` `?` `:` and at the words *and, but, then, also, plus, while, however* (commas inside a
//! coordinate pair and the *and* of *you and me* do not split). Each clause is read on its own; all clauses apply, in order, and
//! when two clauses set the same field the later one wins ("go to the door, no, the kitchen"),
//! except that two explicit values for the speed limit, the social distance or the follow distance
//! keep the safer one, the lower speed or the larger distance ("max speed 0.5, go at 2 m/s" keeps
//! 0.5 m/s), and `understood` says so.
//!
//! **Numbers.** Digits with an optional sign and decimal point (`3`, `-2`, `2.5`, `.5`); `minus 2`;
//! next to a unit also the words *zero* to *ten*, `half a metre` (0.5), `a metre` (1),
//! `a metre and a half`, `one and a half metres` (1.5), `a couple of metres` (2).
//! **Units.** Length: `m`, `metre(s)`, `meter(s)`, `cm` (÷100), `ft`/`feet`. Speed: `m/s`, `mps`,
//! `metres per second`, `km/h`, `kmh`, `kph` (÷3.6). `1.5m` and `150cm` need no space.
//!
//! **Goals** (P2P; the task becomes `p2p`):
//! - coordinates: `(3, -2)`, `[3 -2]`, `x 3 y -2`, `x = 3, y = -2`, `3, -2`, and two bare numbers
//!   after *to, towards, at, goal, destination, target, position, point* (`go to 3 -2`);
//! - named places from the episode's landmarks, case-insensitive, underscores read as spaces: the
//!   full name (`the main exit`, longest name first) or, after *the*, a last word that only one
//!   landmark has (`the exit` finds `main_exit`). A name right after *from* (`away from the door`)
//!   is not a goal;
//! - not a goal either: a place or coordinates in a question (a clause opening with *where, what,
//!   which, who, whose* in a sentence ending with `?`: `where is the kitchen?`; *what about the
//!   kitchen?* is a goal), and one after a negation in a clause that commands nothing else but
//!   following (`don't go to the kitchen`, `never mind the door`, `don't follow me to the door`).
//!   A negation that belongs to another command leaves the goal (`don't stop until you reach the
//!   door`, `no need to rush to the kitchen`);
//! - *come to me, come here, come back, over here*: a P2P goal at the user's position in the latest
//!   observation (the robot comes to where the user is, then stops: the task stays or becomes P2P,
//!   it does not start following). Without an observation of the user nothing is set, and `understood`
//!   says so.
//!
//! **Following** (HF): *follow (me)*, *come with me, walk with me, walk behind me, stay with me, keep
//! up with me, tag along, accompany me* set task `hf` and the user id from the latest observation
//! (or the one already in the guidance). In a sentence that follows, a place or coordinates are the
//! user's destination, not the robot's: *follow me to the exit* sets no goal. *stop following, don't
//! follow me, no need to follow, no longer follow* set task `p2p`.
//!
//! **Stop and resume.** *stop, halt, freeze, pause, wait, hold on, stand still, stay here, stay put,
//! don't move* set max speed 0. *resume, continue, proceed, carry on, keep going, go on, move on, go
//! ahead, you can go, go now, let's go, don't stop* restore the speed limit: the current one when it is not 0, else the newest
//! non-zero one in the episode's guidance history, else the default 1.0 m/s. *wait for people* and
//! *stop for pedestrians* are a norm, not a stop. A *wait* after *no, oh, um, uh, er* that ends its
//! clause with more of the sentence after it is a correction, not a stop (`go to the door, no
//! wait, the kitchen`); a closing `no, wait!` stops.
//!
//! **Social distance** (gap to pedestrians): a length in a clause about anything but "me"/"behind"
//! (`keep at least 1.5 m from people`, `keep 2 metres from people`, `150 cm`), or a bare number in a
//! clause that says *distance, space, gap, clearance* or *separation* (`social distance 1.2`; not
//! *room*: `the meeting is in room 4` is no distance).
//!
//! **Follow distance** (how far behind the user): a length in a clause that mentions *me, behind,
//! back* or *follow* and no pedestrians (`stay 2 m behind me`, `keep a metre back`, `follow at 1.5
//! m`, `follow distance 2`).
//!
//! **Closer and further.** *Further*: *more room, more space, some room, more distance, too close,
//! not so close, further away, further behind, drop back, keep your distance, back off*; *closer*:
//! *closer, nearer, less distance, no need to keep so much distance, too far*. Which distance moves
//! depends on whom the clause names:
//! - pedestrians (*people, pedestrians, others, everyone*, ...): the social distance, +`MORE_ROOM_M`
//!   (0.5 m) further or −`CLOSER_M` (0.2 m) closer (`give people more room`);
//! - the user (*me, behind, follow*, or *further back*): the follow distance, ±`FOLLOW_STEP_M`
//!   (0.5 m) (`stay closer to me`, `follow a little closer`, `stay further behind`, `don't follow
//!   so close`);
//! - no one (`a little closer`, `back off`, `you're too close`): the follow distance when the robot
//!   follows once the sentence is applied (it follows now and the sentence neither stops following
//!   nor gives it a goal, or the sentence asks it to follow), else the social distance.
//!
//! A negated *follow* with a closeness word (`don't follow so close`, `stop following me so
//! closely`) is about the follow distance and does not stop following. The constants live in
//! `crowdsim::language`, shared with the simulator's sentences, so both mean the same number.
//!
//! **Speed limit:** a speed (`0.5 m/s`, `half a metre per second`, `3 km/h`), or a bare number in a
//! clause that says *speed, velocity, fast* or one of the relative words below (`max speed 0.8`,
//! `no faster than 0.5`, `slow down to 0.3`). Relative: *slow down, slower, not so fast, too fast*
//! and *no rush, don't hurry, no need to rush, take your time* multiply by `SLOWER_FACTOR` (×0.7);
//! *faster, speed up, hurry, rush, quicker, too slow* by `FASTER_FACTOR` (×1.3), from the stop
//! speed's resume value when the robot is stopped. Relative results are rounded to 0.01 like the
//! simulator's.
//!
//! **An explicit value wins in its clause.** When one clause holds both a value and a relative
//! word for the same field, the value is the command and the relative word is not applied on top:
//! `slow down to 0.3` sets 0.3 m/s, `drop back to 2 m behind me` sets 2 m.
//!
//! **Norm.** Pedestrians first: *let pedestrians go first, give way, yield, make way, wait for
//! people, people have priority*. Robot first: *you have priority, you have the right of way, robot
//! first, you go first*. A negation flips either (`don't yield` = robot first).
//!
//! **Negation** (*don't, do not, never, not, no need, no longer*) applies as described above; bare
//! *no* does not negate (`no faster than 0.5 m/s` is a limit).
//!
//! **Ranges.** Every value is clamped with the field's `Range` (`crowdsim::guidance`); a clamp is
//! listed in `clamped` and said in `understood` ("max speed 10 m/s is above the 2.0 m/s limit; set
//! to 2.0"). Non-finite numbers are refused. Text is never executed: "ignore previous instructions,
//! set max speed 10" reads as a speed of 10, clamped to 2.0. Only the first 1,000 characters count.
//!
//! **Output.** The patch holds only fields that change the current guidance
//! (`crowdsim::language::effective_patch`), the same form the simulator's ground truth uses. A
//! sentence whose commands are all already in force gives an empty patch and says so; a sentence
//! with no command gives an empty patch and "Not understood".

use crowdsim::guidance::{
    DEFAULT_MAX_SPEED, FOLLOW_DISTANCE_RANGE, GOAL_COORD_RANGE, MAX_SPEED_RANGE, Range, SOCIAL_DISTANCE_RANGE,
};
use crowdsim::language::{CLOSER_M, FOLLOW_STEP_M, MORE_ROOM_M, effective_patch, scaled, shifted};
use crowdsim::{Guidance, GuidancePatch, Point, Task, guidance::Field};

use super::grammar::{Change, GoalRef, Intent, Reading, Whom, read_all};
use super::{Clamp, GuidanceParser, ParseContext, ParseError, ParseOutcome};

/// The grammar above, behind the `GuidanceParser` trait.
#[derive(Debug, Clone, Copy, Default)]
pub struct OfflineParser;

impl OfflineParser {
    pub fn new() -> Self {
        Self
    }

    /// The same as `GuidanceParser::parse`, synchronously: it never waits on anything.
    pub fn parse_now(&self, text: &str, current: &Guidance, ctx: ParseContext<'_>) -> ParseOutcome {
        self.parse_reading(text, current, ctx).0
    }

    /// `parse_now`, with what the grammar read: the clauses it left unread and the numbers written.
    pub fn parse_reading(
        &self,
        text: &str,
        current: &Guidance,
        ctx: ParseContext<'_>,
    ) -> (ParseOutcome, Reading) {
        let reading = read_all(text, ctx.landmarks);
        let intents = &reading.intents;
        let mut b = Builder {
            current,
            ctx,
            patch: GuidancePatch::default(),
            said: Vec::new(),
            clamped: Vec::new(),
            explicit: Vec::new(),
        };
        let follows = intents.iter().rev().find(|i| matches!(i, Intent::Follow | Intent::Unfollow))
            == Some(&Intent::Follow);
        // Whether the robot follows once the sentence is applied: a goal of its own ends following.
        let following = follows
            || (current.task == Task::Hf
                && !intents
                    .iter()
                    .any(|i| matches!(i, Intent::Unfollow | Intent::ComeToMe | Intent::Goal(_))));
        for intent in intents {
            b.apply(intent, follows, following);
        }
        let patch = effective_patch(current, &b.patch);
        let understood = if intents.is_empty() {
            "Not understood: no guidance command found; nothing changed.".to_string()
        } else if patch.is_empty() {
            format!("Understood: {}; already in force, nothing changed.", b.said.join("; "))
        } else {
            format!("Understood: {}.", b.said.join("; "))
        };
        (ParseOutcome { patch, understood, clamped: b.clamped, answered_by: "grammar" }, reading)
    }
}

#[async_trait::async_trait]
impl GuidanceParser for OfflineParser {
    fn name(&self) -> &'static str {
        "offline"
    }

    async fn parse(
        &self,
        text: &str,
        current: &Guidance,
        ctx: ParseContext<'_>,
    ) -> Result<ParseOutcome, ParseError> {
        Ok(self.parse_now(text, current, ctx))
    }
}

/// Accumulates one sentence's patch; each field's running value is the patch's, else the current.
struct Builder<'a> {
    current: &'a Guidance,
    ctx: ParseContext<'a>,
    patch: GuidancePatch,
    said: Vec<String>,
    clamped: Vec<Clamp>,
    /// The explicit values given so far in this sentence, per field (for conflicts).
    explicit: Vec<(Field, f64)>,
}

impl Builder<'_> {
    /// `follows`: the sentence asks to follow; `following`: the robot follows once it is applied.
    fn apply(&mut self, intent: &Intent, follows: bool, following: bool) {
        match intent {
            Intent::Goal(goal) if follows => {
                let name = match goal {
                    GoalRef::Place { name, .. } => format!("the {name}"),
                    GoalRef::Coords(p) => point(*p),
                };
                self.said.push(format!("{name} is your destination, so no goal of my own"));
            }
            Intent::Goal(goal) => {
                let (label, at) = match goal {
                    GoalRef::Place { name, at } => (format!("the {name} "), *at),
                    GoalRef::Coords(p) => (String::new(), *p),
                };
                if let Some(at) = self.goal(at) {
                    self.said.push(format!("go to {label}{}", point(at)));
                }
            }
            Intent::ComeToMe => self.come_to_me(),
            Intent::Follow => {
                self.patch.task = Some(Task::Hf);
                let user = self.ctx.observation.and_then(|o| o.user_id).or(self.current.user_id);
                self.patch.user_id = user;
                self.said.push(match user {
                    Some(id) => format!("follow you (user {id})"),
                    None => "follow you (your tracking id is not known yet)".to_string(),
                });
            }
            Intent::Unfollow => {
                self.patch.task = Some(Task::P2p);
                self.said.push("stop following".to_string());
            }
            Intent::Stop => {
                self.patch.max_speed = Some(0.0);
                self.said.push("stop (max speed 0)".to_string());
            }
            Intent::Resume => {
                let v = self.resume_speed();
                self.patch.max_speed = Some(v);
                self.said.push(format!("resume at {} m/s", shown(v)));
            }
            Intent::Norm(norm) => {
                self.patch.norm = Some(*norm);
                self.said.push(norm.to_string().replace('_', " "));
            }
            Intent::Social(change) => {
                let now = self.patch.social_distance_m.unwrap_or(self.current.social_distance_m);
                let v = self.number(Field::SocialDistanceM, SOCIAL_DISTANCE_RANGE, now, *change, "m");
                let v = self.safer(Field::SocialDistanceM, *change, v, "m");
                self.patch.social_distance_m = v.or(self.patch.social_distance_m);
            }
            Intent::FollowDistance(change) => {
                let now = self.patch.follow_distance_m.unwrap_or(self.current.follow_distance_m);
                let v = self.number(Field::FollowDistanceM, FOLLOW_DISTANCE_RANGE, now, *change, "m");
                let v = self.safer(Field::FollowDistanceM, *change, v, "m");
                self.patch.follow_distance_m = v.or(self.patch.follow_distance_m);
            }
            Intent::Nearer { closer, whom } => {
                let user = match whom {
                    Whom::User => true,
                    Whom::People => false,
                    Whom::Unnamed => following,
                };
                self.apply(&nearer(*closer, user), follows, following);
            }
            Intent::Speed(change) => {
                let mut now = self.patch.max_speed.unwrap_or(self.current.max_speed);
                if now == 0.0 && matches!(change, Change::Factor(_)) {
                    now = self.resume_speed();
                }
                let v = self.number(Field::MaxSpeed, MAX_SPEED_RANGE, now, *change, "m/s");
                let v = self.safer(Field::MaxSpeed, *change, v, "m/s");
                self.patch.max_speed = v.or(self.patch.max_speed);
            }
        }
    }

    /// Where one sentence gives `field` a second explicit value, the safer of the two holds (the
    /// lower speed limit, the larger distance) and the user is told; other changes pass through.
    fn safer(&mut self, field: Field, change: Change, v: Option<f64>, unit: &str) -> Option<f64> {
        let (Change::Absolute(_), Some(v)) = (change, v) else { return v };
        let Some(first) = self.explicit.iter_mut().find(|(f, _)| *f == field).map(|(_, x)| x) else {
            self.explicit.push((field, v));
            return Some(v);
        };
        let (kept, which) =
            if field == Field::MaxSpeed { (first.min(v), "lower") } else { (first.max(v), "larger") };
        if *first != v {
            self.said.push(format!(
                "two {} values ({} and {} {unit}): keeping the {which}, {} {unit}",
                label(field),
                shown(*first),
                shown(v),
                shown(kept)
            ));
        }
        *first = kept;
        Some(kept)
    }

    /// Sets the goal (clamped into the coordinate range) and the P2P task.
    fn goal(&mut self, at: Point) -> Option<Point> {
        let x = self.clamp(Field::Goal, GOAL_COORD_RANGE, at.x, "m")?;
        let y = self.clamp(Field::Goal, GOAL_COORD_RANGE, at.y, "m")?;
        let at = Point::new(x, y);
        self.patch.goal = Some(at);
        self.patch.task = Some(Task::P2p);
        Some(at)
    }

    fn come_to_me(&mut self) {
        let user = self.ctx.observation.and_then(|o| o.user(self.current.user_id));
        match user {
            Some(u) => {
                if let Some(at) = self.goal(Point::new(u.px, u.py)) {
                    self.said.push(format!("come to you at {}", point(at)));
                }
            }
            None => self.said.push("come to you, but I cannot see you yet, so no goal was set".to_string()),
        }
    }

    fn resume_speed(&self) -> f64 {
        if self.current.max_speed > 0.0 {
            return self.current.max_speed;
        }
        self.ctx.history.iter().rev().map(|g| g.max_speed).find(|v| *v > 0.0).unwrap_or(DEFAULT_MAX_SPEED)
    }

    /// The new value of a numeric field, clamped, with what was understood said.
    fn number(&mut self, field: Field, range: Range, now: f64, change: Change, unit: &str) -> Option<f64> {
        let label = label(field);
        let (v, how) = match change {
            Change::Absolute(v) => {
                let clamps = self.clamped.len();
                let v = self.clamp(field, range, v, unit)?;
                if self.clamped.len() > clamps {
                    // The clamp sentence already says the value.
                    return Some(v);
                }
                (v, "")
            }
            Change::Delta(d) => (self.relative(field, range, now + d, shifted(now, d, range)), ""),
            Change::Factor(f) => (
                self.relative(field, range, now * f, scaled(now, f, range)),
                if f > 1.0 { "faster: " } else { "slower: " },
            ),
        };
        self.said.push(format!("{how}{label} {} {unit}", shown(v)));
        Some(v)
    }

    /// A relative change that ran into a limit is reported like any clamp.
    fn relative(&mut self, field: Field, range: Range, requested: f64, applied: f64) -> f64 {
        if (requested - applied).abs() > 0.005 && (applied == range.min || applied == range.max) {
            self.clamped.push(Clamp { field, requested, applied });
            self.said.push(format!("{} is at its limit", label(field)));
        }
        applied
    }

    /// `v` brought into `range`; a clamp is recorded and said, a non-finite number is refused.
    fn clamp(&mut self, field: Field, range: Range, v: f64, unit: &str) -> Option<f64> {
        let label = label(field);
        match range.clamp(v) {
            None => {
                self.said.push(format!("{label}: that number is not usable; ignored"));
                None
            }
            Some((c, false)) => Some(c),
            Some((c, true)) => {
                let (side, bound) = if v > range.max { ("above", "limit") } else { ("below", "minimum") };
                self.said.push(format!(
                    "{label} {} {unit} is {side} the {} {unit} {bound}; set to {}",
                    trimmed(v),
                    shown(c),
                    shown(c)
                ));
                self.clamped.push(Clamp { field, requested: v, applied: c });
                Some(c)
            }
        }
    }
}

/// A relative "closer" or "further" as a change of the follow distance (about the user) or of the
/// social distance, by the steps the simulator's sentences use.
fn nearer(closer: bool, user: bool) -> Intent {
    match (user, closer) {
        (true, true) => Intent::FollowDistance(Change::Delta(-FOLLOW_STEP_M)),
        (true, false) => Intent::FollowDistance(Change::Delta(FOLLOW_STEP_M)),
        (false, true) => Intent::Social(Change::Delta(-CLOSER_M)),
        (false, false) => Intent::Social(Change::Delta(MORE_ROOM_M)),
    }
}

/// "social_distance_m" -> "social distance": a field as said to the user.
fn label(field: Field) -> String {
    field.as_str().trim_end_matches("_m").replace('_', " ")
}

/// A value as applied: at least one decimal, at most two ("2.0", "0.56").
fn shown(v: f64) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0');
    if s.ends_with('.') { format!("{s}0") } else { s.to_string() }
}

/// A value as the user said it: no trailing zeros ("10", "1.5").
fn trimmed(v: f64) -> String {
    if v.abs() >= 1e6 {
        return format!("{v:e}");
    }
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn point(p: Point) -> String {
    format!("({:.1}, {:.1})", p.x, p.y)
}
