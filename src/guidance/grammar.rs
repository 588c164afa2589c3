//! The offline parser's reader: sentence -> the commands it contains (`Intent`s), in text order.
//!
//! Four passes over tokens: lex (words, numbers, punctuation), rewrite number words ("half a metre"),
//! find goals (landmark names, coordinate pairs) and attach units ("1.5 m", "0.5 m/s", "150 cm"),
//! then split into clauses at "and", "but", commas and the like and read each clause by keywords.
//! This file knows nothing of the current guidance, ranges or clamping: it says what the words mean,
//! `offline.rs` decides what that does to the guidance. The grammar is documented there.
//!
//! Every character it is given is read; nothing is cut. What bounds the work is the sentence check
//! in front of every reader (`guidance::check_sentence`, never above `MAX_SENTENCE_CHARS`).

use std::collections::BTreeMap;

use crowdsim::{Norm, Point};

#[derive(Debug, Clone, PartialEq)]
pub enum GoalRef {
    Coords(Point),
    Place { name: String, at: Point },
}

/// How a sentence changes a number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    Absolute(f64),
    Delta(f64),
    Factor(f64),
}

#[derive(Debug, Clone, PartialEq)]
pub enum Intent {
    Goal(GoalRef),
    Follow,
    Unfollow,
    ComeToMe,
    Stop,
    Resume,
    Social(Change),
    Speed(Change),
    FollowDistance(Change),
    /// A relative "closer" (`closer: true`) or "further": by how much, and which distance an
    /// unnamed one is, is for `offline.rs`.
    Nearer {
        closer: bool,
        whom: Whom,
    },
    Norm(Norm),
}

/// Whom a relative "closer" or "further" is about.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Whom {
    /// "me", "behind", "follow": the follow distance.
    User,
    /// Pedestrians named: the social distance.
    People,
    /// No one named ("a little closer", "back off").
    Unnamed,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Unit {
    Length,
    Speed,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Word(String),
    /// A number without a unit.
    Num(f64),
    /// A number with a unit, in metres or metres per second.
    Qty(f64, Unit),
    Punct(char),
    /// A goal found in the sentence, an index into the goals list.
    Goal(usize),
}

/// What the grammar made of a sentence: its commands, and the clauses it could not read.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    pub intents: Vec<Intent>,
    /// Clauses that hold words the grammar has no rule for and gave no command: not a question,
    /// not a negation, not only courtesy or filler words ("thanks", "ok robot"). Each is its words
    /// as the grammar saw them (lower case, numbers with their units). Empty when the sentence was
    /// read completely.
    pub unread: Vec<String>,
    /// Every number written in the sentence, lengths in metres and speeds in m/s once a unit was
    /// read ("150 cm" is 1.5), for checking what another reader claims the sentence says.
    pub numbers: Vec<f64>,
}

/// The commands in `text`, in the order they appear, and which clauses were left unread.
pub fn read_all(text: &str, landmarks: &BTreeMap<String, Point>) -> Reading {
    let toks = corrections(number_words(lex(text)));
    let mut goals = Vec::new();
    let toks = places(toks, landmarks, &mut goals);
    let toks = coordinates(units(toks), &mut goals);
    let numbers = toks
        .iter()
        .filter_map(|t| match t {
            Tok::Num(x) | Tok::Qty(x, _) => Some(*x),
            Tok::Goal(i) => match &goals[*i] {
                GoalRef::Coords(p) => Some(p.x),
                GoalRef::Place { .. } => None,
            },
            _ => None,
        })
        .chain(goals.iter().filter_map(|g| if let GoalRef::Coords(p) = g { Some(p.y) } else { None }))
        .collect();
    let mut reading = Reading { intents: Vec::new(), unread: Vec::new(), numbers };
    for (s, asks) in sentences(&toks) {
        for c in clauses(s) {
            let intents = clause(c, &goals, asks);
            if intents.is_empty() && !asks && !c.iter().all(courtesy) && !negated(c) {
                reading.unread.push(clause_text(c, &goals));
            }
            reading.intents.extend(intents);
        }
    }
    reading
}

/// Words that carry no command on their own: greetings, courtesy, fillers, the robot addressed.
const COURTESY: &[&str] = &[
    "please", "pls", "plz", "thanks", "thank", "thx", "ty", "you", "ok", "okay", "hey", "hi", "hello",
    "robot", "buddy", "now", "so", "well", "um", "uh", "er", "oh", "great", "good", "cool", "sure", "yes",
    "yeah", "alright", "right", "just", "sorry", "kindly", "again", "a", "the", "lot", "much", "very",
];

fn courtesy(t: &Tok) -> bool {
    match t {
        Tok::Word(w) => COURTESY.contains(&w.as_str()),
        Tok::Punct(_) => true,
        _ => false,
    }
}

fn negated(c: &[Tok]) -> bool {
    c.iter().any(|t| matches!(t, Tok::Word(w) if NEGATIONS.contains(&w.as_str()) || w == "no"))
}

/// A clause's tokens as words again, for asking about it.
fn clause_text(c: &[Tok], goals: &[GoalRef]) -> String {
    let words: Vec<String> = c
        .iter()
        .filter_map(|t| match t {
            Tok::Word(w) => Some(w.clone()),
            Tok::Num(x) => Some(format!("{x}")),
            Tok::Qty(x, Unit::Length) => Some(format!("{x} m")),
            Tok::Qty(x, Unit::Speed) => Some(format!("{x} m/s")),
            Tok::Goal(i) => Some(match &goals[*i] {
                GoalRef::Coords(p) => format!("({}, {})", p.x, p.y),
                GoalRef::Place { name, .. } => name.clone(),
            }),
            Tok::Punct(_) => None,
        })
        .collect();
    words.join(" ")
}

fn lex(text: &str) -> Vec<Tok> {
    let chars: Vec<char> = text
        .chars()
        .flat_map(char::to_lowercase)
        .map(|c| match c {
            '\u{2019}' | '\u{2018}' => '\'',
            '\u{2212}' => '-',
            c => c,
        })
        .collect();
    let n = chars.len();
    let digit_at = |j: usize| {
        j < n
            && (chars[j].is_ascii_digit() || (chars[j] == '.' && j + 1 < n && chars[j + 1].is_ascii_digit()))
    };
    let mut out = Vec::new();
    let mut i = 0;
    while i < n {
        let c = chars[i];
        // A sign belongs to the number unless it joins two words or numbers ("3-2" is not "3, -2").
        let signed = (c == '-' || c == '+') && digit_at(i + 1) && (i == 0 || !chars[i - 1].is_alphanumeric());
        if signed || digit_at(i) {
            let start = i;
            i += usize::from(signed);
            while i < n && chars[i].is_ascii_digit() {
                i += 1;
            }
            if i + 1 < n && chars[i] == '.' && chars[i + 1].is_ascii_digit() {
                i += 1;
                while i < n && chars[i].is_ascii_digit() {
                    i += 1;
                }
            }
            // An exponent ("1e9") belongs to the number, so it is read as the value it is.
            if i < n && chars[i] == 'e' {
                let sign = usize::from(i + 1 < n && (chars[i + 1] == '-' || chars[i + 1] == '+'));
                if i + 1 + sign < n && chars[i + 1 + sign].is_ascii_digit() {
                    i += 1 + sign;
                    while i < n && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let s: String = chars[start..i].iter().collect();
            // Only digits, one dot, a sign and an exponent get here, so parsing cannot fail; a huge number
            // parses to infinity, which the parser reports instead of applying.
            out.push(Tok::Num(s.parse().unwrap_or(f64::INFINITY)));
        } else if c.is_alphabetic() {
            let start = i;
            while i < n
                && (chars[i].is_alphabetic()
                    || (chars[i] == '\'' && i + 1 < n && chars[i + 1].is_alphabetic()))
            {
                i += 1;
            }
            out.push(Tok::Word(chars[start..i].iter().collect()));
        } else {
            if !c.is_whitespace() {
                out.push(Tok::Punct(c));
            }
            i += 1;
        }
    }
    out
}

fn word(toks: &[Tok], i: usize) -> Option<&str> {
    match toks.get(i) {
        Some(Tok::Word(w)) => Some(w),
        _ => None,
    }
}

fn punct(toks: &[Tok], i: usize) -> Option<char> {
    match toks.get(i) {
        Some(Tok::Punct(c)) => Some(*c),
        _ => None,
    }
}

fn num(toks: &[Tok], i: usize) -> Option<f64> {
    match toks.get(i) {
        Some(Tok::Num(v)) => Some(*v),
        _ => None,
    }
}

fn number_word(w: Option<&str>) -> Option<f64> {
    Some(match w? {
        "zero" => 0.0,
        "one" => 1.0,
        "two" => 2.0,
        "three" => 3.0,
        "four" => 4.0,
        "five" => 5.0,
        "six" => 6.0,
        "seven" => 7.0,
        "eight" => 8.0,
        "nine" => 9.0,
        "ten" => 10.0,
        _ => return None,
    })
}

fn is_metre(w: Option<&str>) -> bool {
    matches!(w, Some("m" | "metre" | "metres" | "meter" | "meters" | "mtr" | "mtrs"))
}

fn is_unit(w: Option<&str>) -> bool {
    is_metre(w)
        || matches!(
            w,
            Some(
                "cm" | "centimetre"
                    | "centimetres"
                    | "centimeter"
                    | "centimeters"
                    | "km"
                    | "ft"
                    | "foot"
                    | "feet"
                    | "mps"
            )
        )
}

/// "half a metre" -> 0.5 metre, "one and a half" -> 1.5, "minus 2" -> -2. Number words become
/// numbers only next to a unit (or in "and a half"), so "the one by the door" stays words.
fn number_words(toks: Vec<Tok>) -> Vec<Tok> {
    let mut out = Vec::with_capacity(toks.len());
    let mut i = 0;
    while i < toks.len() {
        let w = |k: usize| word(&toks, i + k);
        let value = num(&toks, i).or_else(|| number_word(w(0)));
        let half = |k: usize| w(k) == Some("and") && w(k + 1) == Some("a") && w(k + 2) == Some("half");
        let (tok, used) = if matches!(w(0), Some("minus" | "negative"))
            && let Some(v) = num(&toks, i + 1)
        {
            (Tok::Num(-v), 2)
        } else if let Some(v) = value
            && half(1)
        {
            (Tok::Num(v + 0.5), 4)
        } else if w(0) == Some("a") && is_metre(w(1)) && half(2) {
            out.push(Tok::Num(1.5));
            (Tok::Word("m".into()), 5)
        } else if w(0) == Some("half") && w(1) == Some("a") && is_unit(w(2)) {
            (Tok::Num(0.5), 2)
        } else if w(0) == Some("a") && is_metre(w(1)) {
            (Tok::Num(1.0), 1)
        } else if w(0) == Some("a") && w(1) == Some("couple") && w(2) == Some("of") && is_unit(w(3)) {
            (Tok::Num(2.0), 3)
        } else if let Some(v) = number_word(w(0))
            && is_unit(w(1))
        {
            (Tok::Num(v), 1)
        } else {
            (toks[i].clone(), 1)
        };
        out.push(tok);
        i += used;
    }
    out
}

/// Words before a "wait" that make it a correction ("no wait, the kitchen").
const CORRECTION_OPENERS: &[&str] = &["no", "oh", "um", "uh", "er"];

/// "go to the door, no wait, the kitchen": a "wait" after "no" (or "oh", "um", ...) that ends its
/// clause with more of the sentence after it corrects what came before, so it is dropped rather
/// than read as a stop. A closing "no, wait!" still stops.
fn corrections(toks: Vec<Tok>) -> Vec<Tok> {
    let corrects = |i: usize| {
        let before = if i >= 2 && punct(&toks, i - 1) == Some(',') { i - 2 } else { i.saturating_sub(1) };
        let opened = i > 0 && word(&toks, before).is_some_and(|w| CORRECTION_OPENERS.contains(&w));
        let closes = matches!(punct(&toks, i + 1), Some(',' | ';' | '.' | '!' | ':' | '-'));
        let more = toks.iter().skip(i + 2).any(|t| matches!(t, Tok::Word(_) | Tok::Num(_)));
        word(&toks, i) == Some("wait") && opened && closes && more
    };
    (0..toks.len()).filter(|i| !corrects(*i)).map(|i| toks[i].clone()).collect()
}

/// The unit starting at `j`: (SI value of one unit as numerator / denominator, kind, tokens used).
/// A fraction rather than a factor, so "1.8 km/h" is exactly 0.5 m/s and "150 cm" exactly 1.5 m.
fn unit_at(toks: &[Tok], j: usize) -> Option<((f64, f64), Unit, usize)> {
    let w = |k: usize| word(toks, j + k);
    let per = |k: usize, of: &[&str]| {
        (w(k) == Some("per") && w(k + 1).is_some_and(|u| of.contains(&u)))
            || (punct(toks, j + k) == Some('/') && w(k + 1).is_some_and(|u| of.contains(&u)))
    };
    let second = ["s", "sec", "second"];
    let hour = ["h", "hr", "hour"];
    if is_metre(w(0)) {
        return Some(if per(1, &second) {
            ((1.0, 1.0), Unit::Speed, 3)
        } else {
            ((1.0, 1.0), Unit::Length, 1)
        });
    }
    match w(0)? {
        "mps" => Some(((1.0, 1.0), Unit::Speed, 1)),
        "kmh" | "kph" => Some(((1000.0, 3600.0), Unit::Speed, 1)),
        "km" | "kilometre" | "kilometres" | "kilometer" | "kilometers" if per(1, &hour) => {
            Some(((1000.0, 3600.0), Unit::Speed, 3))
        }
        "cm" | "centimetre" | "centimetres" | "centimeter" | "centimeters" => {
            Some(((1.0, 100.0), Unit::Length, 1))
        }
        "ft" | "foot" | "feet" => Some(((0.3048, 1.0), Unit::Length, 1)),
        _ => None,
    }
}

fn units(toks: Vec<Tok>) -> Vec<Tok> {
    let mut out = Vec::with_capacity(toks.len());
    let mut i = 0;
    while i < toks.len() {
        if let Some(v) = num(&toks, i)
            && let Some(((per, div), unit, used)) = unit_at(&toks, i + 1)
        {
            out.push(Tok::Qty(v * per / div, unit));
            i += 1 + used;
        } else {
            out.push(toks[i].clone());
            i += 1;
        }
    }
    out
}

/// Landmark names become goal tokens: the full name ("main exit"), longest first, or a unique last
/// word after "the" ("the exit" for "main exit"). A name after "from" is a place to avoid, not a goal.
fn places(toks: Vec<Tok>, landmarks: &BTreeMap<String, Point>, goals: &mut Vec<GoalRef>) -> Vec<Tok> {
    let mut names: Vec<(String, Vec<Tok>, Point)> = landmarks
        .iter()
        .map(|(name, p)| {
            let spoken = name.replace(['_', '-'], " ").to_lowercase();
            (spoken.clone(), lex(&spoken), *p)
        })
        .filter(|(_, words, _)| !words.is_empty())
        .collect();
    names.sort_by_key(|(_, words, _)| std::cmp::Reverse(words.len()));
    let mut out = Vec::with_capacity(toks.len());
    let mut i = 0;
    while i < toks.len() {
        let before =
            if i > 0 && word(&toks, i - 1) == Some("the") { i.checked_sub(2) } else { i.checked_sub(1) };
        let avoided = before.is_some_and(|b| word(&toks, b) == Some("from"));
        let full = names.iter().find(|(_, words, _)| toks[i..].starts_with(words));
        let head = || {
            let w = word(&toks, i)?;
            let mut same =
                names.iter().filter(|(_, words, _)| words.last() == Some(&Tok::Word(w.to_string())));
            let only = same.next()?;
            (same.next().is_none() && i > 0 && word(&toks, i - 1) == Some("the")).then_some(only)
        };
        match full.map(|m| (m, m.1.len())).or_else(|| head().map(|m| (m, 1))) {
            Some(((name, _, at), used)) if !avoided => {
                out.push(Tok::Goal(goals.len()));
                goals.push(GoalRef::Place { name: name.clone(), at: *at });
                i += used;
            }
            _ => {
                out.push(toks[i].clone());
                i += 1;
            }
        }
    }
    out
}

/// Words after which two bare numbers ("to 3 -2") are clearly a goal.
const GOAL_CUES: &[&str] =
    &["to", "towards", "toward", "at", "goal", "destination", "target", "position", "point"];

/// Coordinate pairs become goal tokens: "(3, -2)", "[3 -2]", "x 3 y -2", "x = 3, y = -2",
/// "3, -2", and "to 3 -2".
fn coordinates(toks: Vec<Tok>, goals: &mut Vec<GoalRef>) -> Vec<Tok> {
    let mut out = Vec::with_capacity(toks.len());
    let mut i = 0;
    while i < toks.len() {
        match pair_at(&toks, i) {
            Some((x, y, used)) => {
                out.push(Tok::Goal(goals.len()));
                goals.push(GoalRef::Coords(Point::new(x, y)));
                i += used;
            }
            None => {
                out.push(toks[i].clone());
                i += 1;
            }
        }
    }
    out
}

fn pair_at(toks: &[Tok], i: usize) -> Option<(f64, f64, usize)> {
    let comma = |k: usize| usize::from(punct(toks, k) == Some(','));
    if matches!(punct(toks, i), Some('(' | '[')) {
        let x = num(toks, i + 1)?;
        let j = i + 2 + comma(i + 2);
        let y = num(toks, j)?;
        return matches!(punct(toks, j + 1), Some(')' | ']')).then_some((x, y, j + 2 - i));
    }
    if word(toks, i) == Some("x") {
        let eq = |k: usize| usize::from(matches!(punct(toks, k), Some('=' | ':')));
        let j = i + 1 + eq(i + 1);
        let x = num(toks, j)?;
        let mut k = j + 1 + comma(j + 1);
        k += usize::from(word(toks, k) == Some("and"));
        if word(toks, k) != Some("y") {
            return None;
        }
        let k = k + 1 + eq(k + 1);
        return Some((x, num(toks, k)?, k + 1 - i));
    }
    let x = num(toks, i)?;
    if punct(toks, i + 1) == Some(',') {
        return Some((x, num(toks, i + 2)?, 3));
    }
    let cue = i > 0 && word(toks, i - 1).is_some_and(|w| GOAL_CUES.contains(&w));
    (cue && num(toks, i + 1).is_some()).then(|| (x, num(toks, i + 1).unwrap_or(0.0), 2))
}

/// The sentences of the text, each with whether it ends in a question mark.
fn sentences(toks: &[Tok]) -> Vec<(&[Tok], bool)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, t) in toks.iter().enumerate() {
        if let Tok::Punct(c @ ('.' | '!' | '?')) = t {
            out.push((&toks[start..i], *c == '?'));
            start = i + 1;
        }
    }
    out.push((&toks[start..], false));
    out
}

const CLAUSE_WORDS: &[&str] = &["and", "but", "then", "also", "plus", "while", "however"];

/// The clauses of a sentence. "you and me" is one phrase ("keep a metre between you and me").
fn clauses(toks: &[Tok]) -> Vec<&[Tok]> {
    let splits = |i: usize| match &toks[i] {
        Tok::Punct(c) => matches!(c, ',' | ';' | '.' | '!' | '?' | ':'),
        Tok::Word(w) if w == "and" => {
            !(i > 0 && word(toks, i - 1) == Some("you") && matches!(word(toks, i + 1), Some("me" | "i")))
        }
        Tok::Word(w) => CLAUSE_WORDS.contains(&w.as_str()),
        _ => false,
    };
    let mut out = Vec::new();
    let mut start = 0;
    for i in 0..=toks.len() {
        if i == toks.len() || splits(i) {
            if i > start {
                out.push(&toks[start..i]);
            }
            start = i + 1;
        }
    }
    out
}

/// Who social distance and the norm are about.
const PEOPLE: &[&str] = &[
    "people",
    "pedestrians",
    "pedestrian",
    "person",
    "persons",
    "others",
    "other",
    "humans",
    "human",
    "everyone",
    "everybody",
    "them",
    "folks",
    "crowd",
    "someone",
    "anyone",
];
/// Words that open a question about something ("where is the kitchen?").
const QUESTION_WORDS: &[&str] = &["where", "what", "which", "who", "whose"];
/// Words that turn a command around. Bare "no" is not one: "no faster than 0.5 m/s" is a limit.
const NEGATIONS: &[&str] =
    &["don't", "dont", "not", "never", "doesn't", "shouldn't", "mustn't", "needn't", "quit"];

/// One clause's words, with phrase lookup over consecutive words (numbers and goals skipped).
struct Words<'a>(Vec<&'a str>);

impl Words<'_> {
    fn has(&self, any: &[&str]) -> bool {
        self.0.iter().any(|w| any.contains(w))
    }
    fn phrase(&self, p: &str) -> bool {
        let p: Vec<&str> = p.split(' ').collect();
        self.0.windows(p.len()).any(|w| w == p.as_slice())
    }
    fn any_phrase(&self, ps: &[&str]) -> bool {
        ps.iter().any(|p| self.phrase(p))
    }
}

/// One clause's commands. `in_question`: the clause's sentence ends with a question mark.
fn clause(toks: &[Tok], goals: &[GoalRef], in_question: bool) -> Vec<Intent> {
    let w = Words(
        toks.iter().filter_map(|t| if let Tok::Word(w) = t { Some(w.as_str()) } else { None }).collect(),
    );
    let negated = w.has(NEGATIONS) || w.any_phrase(&["no need", "no longer"]);
    let people = w.has(PEOPLE);
    let mut out = Vec::new();

    let follow = (w.has(&["follow", "following", "follows"])
        && !w.any_phrase(&["follow distance", "following distance"]))
        || w.any_phrase(&[
            "come with me",
            "walk with me",
            "walk behind me",
            "keep up with me",
            "stay with me",
            "tag along",
            "accompany me",
            "come along",
        ]);
    // "don't follow so close" is about the follow distance, not a request to stop following.
    let how_close = w
        .has(&["close", "closer", "closely", "near", "nearer", "further", "farther", "distance"])
        || w.any_phrase(&["far behind", "far back"]);
    let unfollow = negated || w.has(&["stop", "stopped"]) || w.phrase("no longer");
    if follow && !(unfollow && how_close) {
        out.push(if unfollow { Intent::Unfollow } else { Intent::Follow });
    }
    if !negated
        && w.any_phrase(&["come to me", "come here", "come back", "over here", "come over", "return to me"])
    {
        out.push(Intent::ComeToMe);
    }

    let waits_for_people = people && w.any_phrase(&["wait for", "stop for"]);
    if !follow && !waits_for_people {
        let stop = w.has(&["stop", "halt", "freeze", "pause", "wait"])
            || w.any_phrase(&[
                "hold on",
                "hold it",
                "stand still",
                "stay here",
                "stay put",
                "stay where",
                "don't move",
            ]);
        let resume = w.has(&["resume", "continue", "proceed"])
            || w.any_phrase(&[
                "carry on",
                "keep going",
                "go on",
                "move on",
                "get going",
                "start moving",
                "go again",
                "go ahead",
                "you can go",
                "go now",
                "let's go",
                "off you go",
            ]);
        if w.phrase("don't move") || (stop && !negated) || (resume && negated) {
            out.push(Intent::Stop);
        } else if stop || resume {
            out.push(Intent::Resume);
        }
    }

    let pedestrians_first = w.any_phrase(&["give way", "make way", "after you"])
        || w.has(&["yield", "yields"])
        || (w.has(&["let"]) && w.has(&["first", "pass", "through"]))
        || (people && (w.has(&["first", "priority"]) || w.phrase("right of way")))
        || waits_for_people;
    let robot_first =
        w.any_phrase(&["robot first", "you first", "go first", "right of way"]) || w.has(&["priority"]);
    if pedestrians_first || robot_first {
        let yields = pedestrians_first != negated;
        out.push(Intent::Norm(if yields { Norm::PedestrianFirst } else { Norm::RobotFirst }));
    }

    out.extend(speed(toks, &w, negated));
    out.extend(distances(toks, &w, negated, people));
    let mut all = clause_goals(toks, goals, in_question, &out);
    all.extend(out);
    all
}

/// The goals a clause sets, given its other commands. A place asked about ("where is the
/// kitchen?") or refused ("don't go to the kitchen", "don't follow me to the door") is no goal; a
/// negation that belongs to another command leaves it one ("don't stop until you reach the door",
/// "no need to rush to the kitchen").
fn clause_goals(toks: &[Tok], goals: &[GoalRef], in_question: bool, others: &[Intent]) -> Vec<Intent> {
    let asks = in_question
        && word(toks, 0).is_some_and(|w| QUESTION_WORDS.contains(&w))
        && !(word(toks, 0) == Some("what") && word(toks, 1) == Some("about"));
    let negation = toks.iter().enumerate().position(|(i, t)| match t {
        Tok::Word(w) => {
            NEGATIONS.contains(&w.as_str())
                || (w == "no" && matches!(word(toks, i + 1), Some("need" | "longer")))
        }
        _ => false,
    });
    let refused = |at: usize| {
        negation.is_some_and(|n| n < at)
            && others.iter().all(|i| matches!(i, Intent::Follow | Intent::Unfollow))
    };
    toks.iter()
        .enumerate()
        .filter_map(|(at, t)| match t {
            Tok::Goal(i) if !asks && !refused(at) => Some(Intent::Goal(goals[*i].clone())),
            _ => None,
        })
        .collect()
}

fn speed(toks: &[Tok], w: &Words, negated: bool) -> Option<Intent> {
    let speed_words = w.has(&["speed", "velocity", "fast"]);
    // "too fast", "too slow" carry their own direction, whatever negation the clause holds
    // ("not so fast"); plain "slow down" / "faster" are turned off by one ("don't slow down").
    let too_slow = w.any_phrase(&["too slow", "so slow", "too slowly", "so slowly"]);
    let too_fast = w.any_phrase(&[
        "so fast",
        "too fast",
        "less fast",
        "so quick",
        "too quick",
        "ease off",
        "no rush",
        "no hurry",
        "don't rush",
        "don't hurry",
        "need to rush",
        "need to hurry",
        "not in a rush",
        "not in a hurry",
        "take your time",
    ]);
    let slower =
        w.has(&["slow", "slower", "slowly"]) || (w.has(&["reduce", "decrease", "lower"]) && speed_words);
    let faster = w.has(&["faster", "quicker", "quickly", "hurry", "rush"])
        || w.any_phrase(&["speed up", "pick up the pace"])
        || (w.has(&["increase", "raise"]) && speed_words);
    // A number in a clause about speed is the new limit, and it wins over the clause's relative
    // word: "slow down to 0.3" means 0.3 m/s, not 0.7 times the current limit.
    let about_speed = speed_words || too_slow || too_fast || slower || faster;
    let absolute = toks.iter().rev().find_map(|t| match t {
        Tok::Qty(v, Unit::Speed) => Some(*v),
        Tok::Num(v) if about_speed => Some(*v),
        _ => None,
    });
    if let Some(v) = absolute {
        return Some(Intent::Speed(Change::Absolute(v)));
    }
    let factor = if too_fast {
        crowdsim::language::SLOWER_FACTOR
    } else if too_slow {
        crowdsim::language::FASTER_FACTOR
    } else if negated {
        return None;
    } else if slower {
        crowdsim::language::SLOWER_FACTOR
    } else if faster {
        crowdsim::language::FASTER_FACTOR
    } else {
        return None;
    };
    Some(Intent::Speed(Change::Factor(factor)))
}

fn distances(toks: &[Tok], w: &Words, negated: bool, people: bool) -> Vec<Intent> {
    // Lengths said about "me" or "behind" set the follow distance; about people, the social one.
    let about_me = !people && w.has(&["me", "behind", "back", "follow", "following", "followed"]);
    // Not "room": a bare number next to it is a room number ("the meeting is in room 4").
    let distance_words = w.has(&["distance", "space", "gap", "clearance", "separation"]);
    let mut out = Vec::new();
    for t in toks {
        let v = match t {
            Tok::Qty(v, Unit::Length) => *v,
            Tok::Num(v) if distance_words && !w.has(&["speed", "velocity", "fast"]) => *v,
            _ => continue,
        };
        out.push(if about_me {
            Intent::FollowDistance(Change::Absolute(v))
        } else {
            Intent::Social(Change::Absolute(v))
        });
    }
    if !out.is_empty() {
        return out;
    }
    let closer_said = w.any_phrase(&[
        "less distance",
        "less room",
        "less space",
        "so much distance",
        "so much room",
        "so much space",
        "so far",
        "too far",
    ]);
    let farther = w.any_phrase(&[
        "more room",
        "more space",
        "more distance",
        "more clearance",
        "further away",
        "farther away",
        "further back",
        "farther back",
        "further behind",
        "farther behind",
        "drop back",
        "fall back",
        "hang back",
        "too close",
        "so close",
        "too closely",
        "so closely",
        "too near",
        "so near",
        "wider berth",
        "bigger gap",
        "larger gap",
        "keep your distance",
        "keep away",
        "back off",
        "some room",
        "some space",
        "some distance",
    ]);
    let closer = if closer_said {
        Some(true)
    } else if w.has(&["closer", "nearer"]) {
        Some(!negated)
    } else if farther {
        Some(false)
    } else {
        None
    };
    let follow_side = !people
        && (w.has(&["me", "behind", "follow", "following", "followed"])
            || w.any_phrase(&["further back", "farther back"]));
    if let Some(closer) = closer {
        let whom = if people {
            Whom::People
        } else if follow_side {
            Whom::User
        } else {
            Whom::Unnamed
        };
        out.push(Intent::Nearer { closer, whom });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_plain(text: &str) -> Vec<Intent> {
        read_all(text, &BTreeMap::new()).intents
    }

    #[test]
    fn number_words_next_to_units_become_numbers() {
        assert_eq!(
            read_plain("stay one and a half metres behind me"),
            vec![Intent::FollowDistance(Change::Absolute(1.5))]
        );
        assert_eq!(
            read_plain("keep a metre and a half from people"),
            vec![Intent::Social(Change::Absolute(1.5))]
        );
        assert_eq!(read_plain("half a metre per second"), vec![Intent::Speed(Change::Absolute(0.5))]);
    }

    #[test]
    fn a_minus_sign_between_numbers_is_not_a_negative_number() {
        assert_eq!(lex("3-2"), vec![Tok::Num(3.0), Tok::Punct('-'), Tok::Num(2.0)]);
        assert_eq!(lex("(3,-2)")[3], Tok::Num(-2.0));
    }

    #[test]
    fn an_endless_number_is_infinite_not_a_panic() {
        let digits = "9".repeat(400);
        assert_eq!(lex(&digits), vec![Tok::Num(f64::INFINITY)]);
    }

    #[test]
    fn a_sentence_of_the_longest_accepted_length_is_read_to_its_end() {
        let (max, end) = (crate::guidance::MAX_SENTENCE_CHARS, " slow down");
        let text = format!("{}{end}", &"blah ".repeat(max / 5)[..max - end.len()]);
        assert_eq!(text.chars().count(), max);
        assert!(matches!(read_plain(&text)[..], [Intent::Speed(_)]), "{:?}", read_plain(&text));
    }
}
