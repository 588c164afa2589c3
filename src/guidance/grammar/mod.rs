//! The offline parser's reader: sentence -> the commands it contains (`Intent`s), in text order.
//!
//! Four passes over tokens (`tokens`): lex (words, numbers, punctuation), rewrite number words
//! ("half a metre"), find goals (landmark names, coordinate pairs) and attach units ("1.5 m",
//! "0.5 m/s", "150 cm"); then (`clauses`) split into clauses at "and", "but", commas and the like
//! and read each clause by keywords. This module knows nothing of the current guidance, ranges or
//! clamping: it says what the words mean, `offline.rs` decides what that does to the guidance. The
//! grammar is documented there.
//!
//! Every character it is given is read; nothing is cut. What bounds the work is the sentence check
//! in front of every reader (`guidance::check_sentence`, never above `MAX_SENTENCE_CHARS`).

mod clauses;
mod tokens;

use std::collections::BTreeMap;

use crowdsim::{Norm, Point};

use tokens::Tok;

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
    let (toks, goals) = tokens::tokens(text, landmarks);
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
    for (s, asks) in clauses::sentences(&toks) {
        for c in clauses::clauses(s) {
            let intents = clauses::clause(c, &goals, asks);
            if intents.is_empty() && !asks && !c.iter().all(clauses::courtesy) && !clauses::negated(c) {
                reading.unread.push(clauses::clause_text(c, &goals));
            }
            reading.intents.extend(intents);
        }
    }
    reading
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
    fn a_sentence_of_the_longest_accepted_length_is_read_to_its_end() {
        let (max, end) = (crate::guidance::MAX_SENTENCE_CHARS, " slow down");
        let text = format!("{}{end}", &"blah ".repeat(max / 5)[..max - end.len()]);
        assert_eq!(text.chars().count(), max);
        assert!(matches!(read_plain(&text)[..], [Intent::Speed(_)]), "{:?}", read_plain(&text));
    }
}
