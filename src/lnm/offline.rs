//! `OfflineLnm`, the "offline planner": a deterministic guidance-aware sampling planner standing in
//! for the LNM when no language model is configured. It is not a language model and never claims
//! to be one.
//!
//! Each tick it samples velocity candidates (fractions of the speed limit times headings around the
//! direction of the navigation target as it will be after the tick, the exact-arrival velocity, and
//! a stop), predicts each over a short horizon against constant-velocity pedestrians
//! (`lfm::evidence`), and keeps the one with the highest `evidence::action_score`: goal progress and
//! smoothness against the current velocity, multiplied down for predicted collision, intrusion into
//! the active social distance, advancing toward a close pedestrian under pedestrian-first, speeding
//! and (HF) leaving the follow band. Candidates are tried in a fixed order and ties keep the first,
//! so the same input always gives the same velocity. The crowd is predicted once per tick
//! (`evidence::Forecast`), and a candidate whose progress and smoothness alone cannot beat the best
//! found so far is not judged against it.

use crowdsim::Vec2;
use serde_json::json;

use super::{Lnm, LnmError, LnmInput, LnmOutput};
use crate::lfm::evidence::{self, ActionEvidence, Forecast, Horizon};
use crate::llm::trace::{TraceClock, Written};

pub const NAME: &str = "offline planner";

/// How far below the best score found a candidate's base score must be for the planner to skip it:
/// far more than the few units in the last place that rounding can add to a score above its base,
/// far less than any difference between two scores that matters.
const BASE_SCORE_SLACK: f64 = 1e-9;

#[derive(Debug, Clone, PartialEq)]
pub struct OfflineLnm {
    pub horizon: Horizon,
    /// Candidate speeds as fractions of the speed limit.
    pub speed_fractions: Vec<f64>,
    /// Candidate headings relative to the target direction, degrees.
    pub heading_offsets_deg: Vec<f64>,
}

impl Default for OfflineLnm {
    fn default() -> Self {
        Self {
            horizon: Horizon::default(),
            speed_fractions: vec![1.0, 0.75, 0.5, 0.25],
            heading_offsets_deg: vec![
                0.0, 20.0, -20.0, 40.0, -40.0, 60.0, -60.0, 90.0, -90.0, 120.0, -120.0, 180.0,
            ],
        }
    }
}

/// The chosen velocity and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub velocity: Vec2,
    pub score: f64,
    pub candidates: usize,
    pub evidence: ActionEvidence,
}

impl OfflineLnm {
    /// The candidates in their fixed order: exact arrival first, then speeds from fast to slow
    /// times headings from straight on outward, then the stop.
    fn candidates(&self, input: &LnmInput) -> Result<Vec<Vec2>, LnmError> {
        let now = input.now()?;
        let vmax = input.guidance.max_speed;
        let mut out = Vec::new();
        // Toward where the target will be after the tick: in HF the follow point moves with the
        // user, so "exact arrival" there is keeping pace with them.
        if let Some(target) = evidence::target_after_tick(now, &input.guidance, input.time_step()) {
            let to_target = target - now.robot.position();
            let dist = to_target.norm();
            if dist > 1e-6 && vmax > 0.0 {
                let base = to_target.y.atan2(to_target.x);
                out.push(crowdsim::geometry::clamp_norm(to_target / input.time_step(), vmax));
                for &f in &self.speed_fractions {
                    for &dh in &self.heading_offsets_deg {
                        let h = base + dh.to_radians();
                        out.push(Vec2::new(h.cos(), h.sin()) * (vmax * f.clamp(0.0, 1.0)));
                    }
                }
            }
        }
        out.push(Vec2::zeros());
        Ok(out)
    }

    pub fn plan(&self, input: &LnmInput) -> Result<Plan, LnmError> {
        let now = input.now()?;
        // Smoothness: agreement with the velocity the robot has now.
        let current = [Vec2::new(now.robot.vx, now.robot.vy)];
        let candidates = self.candidates(input)?;
        let forecast = Forecast::new(now, &input.guidance, self.horizon);
        let mut best: Option<Plan> = None;
        for v in &candidates {
            let mut ev = forecast.motion(*v, &current);
            // Its score is at most its base, so one whose base cannot beat the best found is not
            // judged against the crowd: it would not be chosen.
            let base = evidence::base_score(&ev, &input.guidance, self.horizon);
            if best.as_ref().is_some_and(|b| base + BASE_SCORE_SLACK <= b.score) {
                continue;
            }
            forecast.add_crowd(&mut ev, *v);
            let score = evidence::action_score(&ev, &input.guidance, self.horizon);
            if best.as_ref().is_none_or(|b| score > b.score) {
                best = Some(Plan { velocity: *v, score, candidates: candidates.len(), evidence: ev });
            }
        }
        // The stop is always a candidate, so `best` is set.
        best.ok_or(LnmError::NoObservation)
    }
}

#[async_trait::async_trait]
impl Lnm for OfflineLnm {
    fn name(&self) -> String {
        NAME.to_string()
    }

    /// It plans from the latest observation, and the tick from the last two.
    fn reads_prompt(&self) -> bool {
        false
    }

    async fn act(&self, input: &LnmInput) -> Result<LnmOutput, LnmError> {
        let clock = TraceClock::start();
        let Plan { velocity, score, candidates, evidence } = self.plan(input)?;
        // The scoring is written out only when the trace is read.
        let parsed = Written::on_read(move || {
            json!({
                "vx": velocity.x,
                "vy": velocity.y,
                "score": score,
                "candidates": candidates,
                "evidence": evidence,
            })
        });
        Ok(LnmOutput { velocity, trace: clock.trace("lnm", NAME, None, None, parsed) })
    }
}

#[cfg(test)]
mod tests {
    use crowdsim::env::Env;
    use crowdsim::scenario::Scenario;
    use crowdsim::{Norm, Task};

    use super::*;

    /// The plan judging every candidate against the crowd: the highest score, ties keeping the first.
    fn exhaustive(planner: &OfflineLnm, input: &LnmInput) -> (Vec2, f64) {
        let now = input.now().unwrap();
        let current = [Vec2::new(now.robot.vx, now.robot.vy)];
        let mut best: Option<(Vec2, f64)> = None;
        for v in planner.candidates(input).unwrap() {
            let ev = evidence::evaluate(now, &input.guidance, v, &current, planner.horizon);
            let score = evidence::action_score(&ev, &input.guidance, planner.horizon);
            if best.is_none_or(|(_, s)| score > s) {
                best = Some((v, score));
            }
        }
        best.unwrap()
    }

    #[test]
    fn skipping_the_candidates_that_cannot_win_plans_what_judging_them_all_does() {
        let planner = OfflineLnm::default();
        let mut ticks = 0;
        for (task, norm, seed) in [Task::P2p, Task::Hf]
            .into_iter()
            .flat_map(|t| [Norm::RobotFirst, Norm::PedestrianFirst].map(|n| (t, n)))
            .flat_map(|(t, n)| (0..4).map(move |s| (t, n, s)))
        {
            let mut env = Env::new(&Scenario::default_circle(), task, seed).unwrap();
            while !env.is_done() {
                let mut guidance = env.truth().clone();
                guidance.norm = norm;
                let input = LnmInput {
                    history: vec![env.observation()].into(),
                    guidance,
                    memory: String::new(),
                    additional: String::new(),
                };
                let plan = planner.plan(&input).unwrap();
                let (v, score) = exhaustive(&planner, &input);
                assert_eq!((plan.velocity, plan.score.to_bits()), (v, score.to_bits()), "{task} seed {seed}");
                env.step(plan.velocity);
                ticks += 1;
            }
        }
        assert!(ticks > 500, "{ticks}");
    }
}
