//! The grammar's first passes, from text to tokens: lex (words, numbers, punctuation), number
//! words ("half a metre" -> 0.5 m), corrections ("no wait, ..."), places (landmark names), units
//! ("150 cm" -> 1.5 m) and coordinate pairs. Goals found are collected in a list that the goal
//! tokens index.

use std::collections::BTreeMap;

use crowdsim::Point;

use super::GoalRef;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Unit {
    Length,
    Speed,
}

#[derive(Debug, Clone, PartialEq)]
pub(super) enum Tok {
    Word(String),
    /// A number without a unit.
    Num(f64),
    /// A number with a unit, in metres or metres per second.
    Qty(f64, Unit),
    Punct(char),
    /// A goal found in the sentence, an index into the goals list.
    Goal(usize),
}

/// `text` as tokens after every pass, and the goals the goal tokens index.
pub(super) fn tokens(text: &str, landmarks: &BTreeMap<String, Point>) -> (Vec<Tok>, Vec<GoalRef>) {
    let toks = corrections(number_words(lex(text)));
    let mut goals = Vec::new();
    let toks = places(toks, landmarks, &mut goals);
    let toks = coordinates(units(toks), &mut goals);
    (toks, goals)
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

pub(super) fn word(toks: &[Tok], i: usize) -> Option<&str> {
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
