//! An episode's protections against its own clients, which belong to the episode rather than to
//! the actor running it now: the latest observation time accepted (a robot's clock only goes
//! forward), the feedback allowance, and the counters. A stopping actor stores them with its lease
//! (`Store::release_seqs`); the next actor, on this replica or another, after a release or a
//! restart, starts from them, so a release never hands a client a fresh allowance or a clock it
//! may turn back. After a crash nothing was stored: the time guard then starts from the last
//! stored step, and the allowance and counters from scratch.

use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use super::actor::Bucket;
use super::{Counters, CountersView, Rate};
use crate::memory::now_ms;

/// The guards a handle applies to every observation and feedback sentence.
pub(super) struct Guards {
    /// The latest observation time accepted (`-inf` before the first).
    pub last_t: Mutex<f64>,
    pub feedback: Mutex<Bucket>,
}

/// The guards and counters as stored between two actors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct Protections {
    /// `None` before the first observation.
    pub last_t: Option<f64>,
    /// Feedback sentences the allowance held at `saved_at_ms`.
    pub feedback_tokens: f64,
    pub saved_at_ms: i64,
    pub counters: CountersView,
}

impl Guards {
    pub fn new(feedback_rate: Rate) -> Guards {
        Guards { last_t: Mutex::new(f64::NEG_INFINITY), feedback: Mutex::new(Bucket::new(feedback_rate)) }
    }

    /// The guards and counters a revived episode starts from: what its last actor stored, or (none
    /// stored, or unreadable) fresh ones with the time guard at `last_step_t`.
    pub fn resume(feedback_rate: Rate, stored: Option<&str>, last_step_t: Option<f64>) -> (Guards, Counters) {
        let stored: Option<Protections> = stored.and_then(|json| match serde_json::from_str(json) {
            Ok(p) => Some(p),
            Err(e) => {
                tracing::warn!(error = %e, "an episode's stored protections are unreadable; starting afresh");
                None
            }
        });
        let guards = Guards::new(feedback_rate);
        let last_t = [stored.as_ref().and_then(|p| p.last_t), last_step_t]
            .into_iter()
            .flatten()
            .fold(f64::NEG_INFINITY, f64::max);
        *guards.last_t.lock().unwrap_or_else(|e| e.into_inner()) = last_t;
        let Some(p) = stored else { return (guards, Counters::default()) };
        let elapsed_s = (now_ms() - p.saved_at_ms).max(0) as f64 / 1000.0;
        *guards.feedback.lock().unwrap_or_else(|e| e.into_inner()) =
            Bucket::resume(feedback_rate, p.feedback_tokens, elapsed_s);
        (guards, Counters::from_view(&p.counters))
    }

    /// The guards and `counters` as they stand, to store.
    pub fn save(&self, counters: &Counters) -> Protections {
        let last_t = *self.last_t.lock().unwrap_or_else(|e| e.into_inner());
        Protections {
            last_t: last_t.is_finite().then_some(last_t),
            feedback_tokens: self.feedback.lock().unwrap_or_else(|e| e.into_inner()).level(),
            saved_at_ms: now_ms(),
            counters: counters.view(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RATE: Rate = Rate { per_minute: 6, burst: 3 };

    #[test]
    fn what_an_actor_saves_the_next_one_starts_from() {
        let guards = Guards::new(RATE);
        *guards.last_t.lock().unwrap() = 12.5;
        for _ in 0..3 {
            guards.feedback.lock().unwrap().take().unwrap();
        }
        let counters = Counters::default();
        Counters::bump(&counters.observations);
        Counters::bump(&counters.feedback);
        let saved = serde_json::to_string(&guards.save(&counters)).unwrap();

        let (next, counted) = Guards::resume(RATE, Some(&saved), Some(3.0));
        assert_eq!(*next.last_t.lock().unwrap(), 12.5, "the later of the saved time and the last step");
        assert!(next.feedback.lock().unwrap().take().is_err(), "the spent allowance stays spent");
        assert_eq!(counted.view(), counters.view());
    }

    #[test]
    fn without_saved_protections_the_time_guard_starts_at_the_last_step() {
        for stored in [None, Some("not json")] {
            let (next, counted) = Guards::resume(RATE, stored, Some(4.0));
            assert_eq!(*next.last_t.lock().unwrap(), 4.0);
            assert_eq!(counted.view(), CountersView::default());
            assert!(next.feedback.lock().unwrap().take().is_ok());
        }
        let (fresh, _) = Guards::resume(RATE, None, None);
        assert_eq!(*fresh.last_t.lock().unwrap(), f64::NEG_INFINITY);
    }
}
