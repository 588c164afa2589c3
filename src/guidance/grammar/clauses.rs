//! The grammar's reading of tokens: the sentences and clauses of a text, and each clause's commands
//! by its keywords; what is left unread (a clause with words no rule reads), and why a clause gives
//! no command on purpose (a question, a negation, courtesy alone).

use crowdsim::Norm;

use super::tokens::{Tok, Unit, word};
use super::{Change, GoalRef, Intent, Whom};

/// Words that carry no command on their own: greetings, courtesy, fillers, the robot addressed.
const COURTESY: &[&str] = &[
    "please", "pls", "plz", "thanks", "thank", "thx", "ty", "you", "ok", "okay", "hey", "hi", "hello",
    "robot", "buddy", "now", "so", "well", "um", "uh", "er", "oh", "great", "good", "cool", "sure", "yes",
    "yeah", "alright", "right", "just", "sorry", "kindly", "again", "a", "the", "lot", "much", "very",
];

pub(super) fn courtesy(t: &Tok) -> bool {
    match t {
        Tok::Word(w) => COURTESY.contains(&w.as_str()),
        Tok::Punct(_) => true,
        _ => false,
    }
}

pub(super) fn negated(c: &[Tok]) -> bool {
    c.iter().any(|t| matches!(t, Tok::Word(w) if NEGATIONS.contains(&w.as_str()) || w == "no"))
}

/// A clause's tokens as words again, for asking about it.
pub(super) fn clause_text(c: &[Tok], goals: &[GoalRef]) -> String {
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

/// The sentences of the text, each with whether it ends in a question mark.
pub(super) fn sentences(toks: &[Tok]) -> Vec<(&[Tok], bool)> {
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
pub(super) fn clauses(toks: &[Tok]) -> Vec<&[Tok]> {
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
pub(super) fn clause(toks: &[Tok], goals: &[GoalRef], in_question: bool) -> Vec<Intent> {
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
