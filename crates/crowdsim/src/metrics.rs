//! Episode metrics and the social score, defined here and nowhere else.
//!
//! The env records one `StepRecord` per step, judged against the ground-truth guidance active at that
//! step; `summarize` turns an episode's records into `EpisodeMetrics`, and `aggregate` averages a run.
//! Pedestrians here are the humans other than the user: the user is kept at the follow distance,
//! not the social distance. Minimum separation covers every human, the user included.
//!
//! Social score (0-100) per episode: 0 on failure; on success
//! `100 * (0.35 * time_eff + 0.35 * (1 - intrusion_ratio) + 0.15 * (1 - jerk_norm) + 0.15 * compliance)`
//! with `time_eff = min(1, straight_line_time / time_taken)`, `jerk_norm = min(1, mean |jerk| / 10)`.
//! The env computes `straight_line_time` at the speed the guidance allows (`Env::straight_line_time`).

use serde::{Deserialize, Serialize};

use crate::guidance::{Field, Task};

/// Mean |jerk| (m/s^3) at which the jerk term of the social score bottoms out.
pub const JERK_SCALE: f64 = 10.0;

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Success,
    Collision,
    Timeout,
    /// HF: the user was farther than 3 m for more than 5 s.
    LostUser,
    /// The method failed (e.g. returned a non-finite velocity); never counted as success.
    Error,
}

/// What one step looked like, judged against the ground truth active at that step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    pub t: f64,
    /// Robot velocity over the step, m/s.
    pub vx: f64,
    pub vy: f64,
    /// Smallest surface gap to a pedestrian over the step (infinite when none).
    pub min_gap_pedestrians: f64,
    /// Smallest surface gap to any human, the user included.
    pub min_gap_all: f64,
    /// A pedestrian was closer than the active social distance.
    pub intrusion: bool,
    /// Which parts of the active guidance were respected.
    pub compliance: Compliance,
    /// The mid-task feedback had fired before this step.
    pub after_feedback: bool,
    /// The ground truth the step was judged against: social distance (m), speed limit (m/s) and
    /// follow distance (m).
    pub social_distance_m: f64,
    pub max_speed: f64,
    pub follow_distance_m: f64,
    /// HF: the robot had reached the user, so the follow band was judged.
    pub follow_required: bool,
}

/// The parts of the guidance a step is judged on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Compliance {
    pub distance: bool,
    pub speed: bool,
    pub norm: bool,
    pub follow: bool,
}

impl Compliance {
    pub fn all(&self) -> bool {
        self.distance && self.speed && self.norm && self.follow
    }

    pub const RESPECTED: Compliance = Compliance { distance: true, speed: true, norm: true, follow: true };
}

/// The feedback event of an episode, as it fired.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeedbackRecord {
    pub step: usize,
    pub t: f64,
    pub text: String,
    pub template: String,
    pub changed: Vec<Field>,
}

/// Everything `summarize` needs besides the steps.
#[derive(Debug, Clone)]
pub struct EpisodeSummaryInput<'a> {
    pub seed: u64,
    pub task: Task,
    pub outcome: Outcome,
    pub error: Option<String>,
    pub steps: &'a [StepRecord],
    pub time_step: f64,
    /// Time the episode ended, seconds.
    pub time_taken: f64,
    pub path_length: f64,
    /// Time an ideal robot would have needed (straight lines at v_pref), seconds.
    pub straight_line_time: f64,
    pub request: String,
    pub feedback: Option<FeedbackRecord>,
}

/// Share of the judged steps that broke each part of the guidance (a step can break several): what
/// a compliance below 1 is made of.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Violations {
    pub distance: f64,
    pub speed: f64,
    pub norm: f64,
    pub follow: f64,
}

impl Violations {
    /// Per rule, the share of `steps` that broke it.
    fn of<'a>(steps: impl Iterator<Item = &'a StepRecord>) -> Option<Violations> {
        let broke = |ok: bool| if ok { 0.0 } else { 1.0 };
        Self::mean(steps.map(|s| Violations {
            distance: broke(s.compliance.distance),
            speed: broke(s.compliance.speed),
            norm: broke(s.compliance.norm),
            follow: broke(s.compliance.follow),
        }))
    }

    /// The rule-by-rule mean; `None` for no items.
    fn mean(items: impl Iterator<Item = Violations>) -> Option<Violations> {
        let (mut sum, mut n) = (Violations::default(), 0usize);
        for v in items {
            sum.distance += v.distance;
            sum.speed += v.speed;
            sum.norm += v.norm;
            sum.follow += v.follow;
            n += 1;
        }
        (n > 0).then(|| {
            let n = n as f64;
            Violations {
                distance: sum.distance / n,
                speed: sum.speed / n,
                norm: sum.norm / n,
                follow: sum.follow / n,
            }
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    pub seed: u64,
    pub task: Task,
    pub outcome: Outcome,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    pub success: bool,
    pub steps: usize,
    pub time_s: f64,
    pub path_length_m: f64,
    pub time_efficiency: f64,
    pub intrusion_ratio: f64,
    /// Intrusion ratio over the steps after the feedback fired, when it did.
    pub intrusion_after_feedback: Option<f64>,
    pub min_separation_m: f64,
    pub compliance: f64,
    /// The steps `compliance` judges, by the rule they broke.
    #[serde(default)]
    pub violations: Violations,
    pub jerk: f64,
    pub ss: f64,
    pub request: String,
    pub feedback: Option<FeedbackRecord>,
}

pub fn social_score(success: bool, time_eff: f64, intrusion_ratio: f64, jerk: f64, compliance: f64) -> f64 {
    if !success {
        return 0.0;
    }
    let jerk_norm = (jerk / JERK_SCALE).min(1.0);
    100.0
        * (0.35 * time_eff.min(1.0)
            + 0.35 * (1.0 - intrusion_ratio)
            + 0.15 * (1.0 - jerk_norm)
            + 0.15 * compliance)
}

/// Mean |jerk| of a velocity sequence sampled every `dt` (0 with fewer than 3 samples). The robot
/// starts at rest, so the first velocity counts as a change from zero.
pub fn mean_jerk(steps: &[StepRecord], dt: f64) -> f64 {
    let mut v_prev = (0.0, 0.0);
    let mut a_prev: Option<(f64, f64)> = None;
    let mut total = 0.0;
    let mut n = 0usize;
    for s in steps {
        let a = ((s.vx - v_prev.0) / dt, (s.vy - v_prev.1) / dt);
        if let Some(ap) = a_prev {
            let j = ((a.0 - ap.0) / dt, (a.1 - ap.1) / dt);
            total += (j.0 * j.0 + j.1 * j.1).sqrt();
            n += 1;
        }
        a_prev = Some(a);
        v_prev = (s.vx, s.vy);
    }
    if n == 0 { 0.0 } else { total / n as f64 }
}

fn ratio(steps: impl Iterator<Item = bool>) -> Option<f64> {
    let (mut yes, mut n) = (0usize, 0usize);
    for s in steps {
        n += 1;
        yes += s as usize;
    }
    (n > 0).then(|| yes as f64 / n as f64)
}

pub fn summarize(input: &EpisodeSummaryInput) -> EpisodeMetrics {
    let steps = input.steps;
    let success = input.outcome == Outcome::Success;
    let intrusion_ratio = ratio(steps.iter().map(|s| s.intrusion)).unwrap_or(0.0);
    let fired = input.feedback.is_some();
    let intrusion_after_feedback =
        if fired { ratio(steps.iter().filter(|s| s.after_feedback).map(|s| s.intrusion)) } else { None };
    let judged = || steps.iter().filter(move |s| !fired || s.after_feedback);
    let compliance = ratio(judged().map(|s| s.compliance.all())).unwrap_or(1.0);
    let violations = Violations::of(judged()).unwrap_or_default();
    let min_separation = steps.iter().map(|s| s.min_gap_all).fold(f64::INFINITY, f64::min);
    let jerk = mean_jerk(steps, input.time_step);
    let time_efficiency =
        if input.time_taken > 0.0 { (input.straight_line_time / input.time_taken).min(1.0) } else { 0.0 };
    EpisodeMetrics {
        seed: input.seed,
        task: input.task,
        outcome: input.outcome.clone(),
        error: input.error.clone(),
        success,
        steps: steps.len(),
        time_s: input.time_taken,
        path_length_m: input.path_length,
        time_efficiency,
        intrusion_ratio,
        intrusion_after_feedback,
        min_separation_m: if min_separation.is_finite() { min_separation } else { f64::MAX },
        compliance,
        violations,
        jerk,
        ss: social_score(success, time_efficiency, intrusion_ratio, jerk, compliance),
        request: input.request.clone(),
        feedback: input.feedback.clone(),
    }
}

/// A run's averages. Time and path length average over successful episodes (null when none
/// succeeded); everything else over all episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Aggregate {
    pub episodes: usize,
    pub sr: f64,
    pub collision_rate: f64,
    pub timeout_rate: f64,
    pub lost_rate: f64,
    pub error_rate: f64,
    pub mean_time_s: Option<f64>,
    pub path_length_m: Option<f64>,
    pub intrusion_ratio: f64,
    pub min_separation_m: f64,
    pub compliance: f64,
    /// Compliance over the episodes whose feedback fired (null when none did).
    pub compliance_after_feedback: Option<f64>,
    /// What `compliance_after_feedback` is made of: per rule, the share of steps after the feedback
    /// that broke it (null when no feedback fired).
    #[serde(default)]
    pub violations_after_feedback: Option<Violations>,
    /// Intrusion ratio after a feedback that changed the social distance (null when none did).
    pub intrusion_after_distance_feedback: Option<f64>,
    pub jerk: f64,
    pub ss: f64,
    /// 95 % Wilson score interval of `sr`.
    #[serde(default)]
    pub sr_ci: [f64; 2],
    /// 95 % percentile-bootstrap interval of `ss` (`BOOTSTRAP_RESAMPLES` resamples, fixed seed).
    #[serde(default)]
    pub ss_ci: [f64; 2],
}

/// z for a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;
/// Resamples behind every bootstrap interval.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// The 95 % Wilson score interval of `successes` out of `n` (Wilson, 1927): unlike the normal
/// approximation it stays inside [0, 1] and is not degenerate at 0 or n.
pub fn wilson_interval(successes: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let n = n as f64;
    let p = successes as f64 / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// The 95 % percentile-bootstrap interval of the mean of `groups` averaged with equal weight (one
/// group: the plain mean; two: the P2P/HF average of a table row). Each resample draws every group
/// with replacement at its own size. Deterministic: the RNG is seeded with a constant, so the same
/// values give the same interval.
pub fn bootstrap_mean_interval(groups: &[&[f64]]) -> [f64; 2] {
    use rand::{Rng, SeedableRng};
    let groups: Vec<&[f64]> = groups.iter().copied().filter(|g| !g.is_empty()).collect();
    if groups.is_empty() {
        return [0.0, 0.0];
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5a1_b007);
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            let total: f64 = groups
                .iter()
                .map(|g| (0..g.len()).map(|_| g[rng.random_range(0..g.len())]).sum::<f64>() / g.len() as f64)
                .sum();
            total / groups.len() as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (means.len() - 1) as f64).round() as usize).min(means.len() - 1)];
    [at(0.025), at(0.975)]
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (mut total, mut n) = (0.0, 0usize);
    for v in values {
        total += v;
        n += 1;
    }
    (n > 0).then(|| total / n as f64)
}

pub fn aggregate(episodes: &[EpisodeMetrics]) -> Aggregate {
    let n = episodes.len().max(1) as f64;
    let rate = |o: Outcome| episodes.iter().filter(|e| e.outcome == o).count() as f64 / n;
    let succeeded = || episodes.iter().filter(|e| e.success);
    Aggregate {
        episodes: episodes.len(),
        sr: rate(Outcome::Success),
        collision_rate: rate(Outcome::Collision),
        timeout_rate: rate(Outcome::Timeout),
        lost_rate: rate(Outcome::LostUser),
        error_rate: rate(Outcome::Error),
        mean_time_s: mean(succeeded().map(|e| e.time_s)),
        path_length_m: mean(succeeded().map(|e| e.path_length_m)),
        intrusion_ratio: mean(episodes.iter().map(|e| e.intrusion_ratio)).unwrap_or(0.0),
        min_separation_m: mean(episodes.iter().map(|e| e.min_separation_m.min(100.0))).unwrap_or(0.0),
        compliance: mean(episodes.iter().map(|e| e.compliance)).unwrap_or(0.0),
        compliance_after_feedback: mean(
            episodes.iter().filter(|e| e.feedback.is_some()).map(|e| e.compliance),
        ),
        violations_after_feedback: Violations::mean(
            episodes.iter().filter(|e| e.feedback.is_some()).map(|e| e.violations),
        ),
        intrusion_after_distance_feedback: mean(episodes.iter().filter_map(|e| {
            let f = e.feedback.as_ref()?;
            f.changed.contains(&Field::SocialDistanceM).then_some(e.intrusion_after_feedback?)
        })),
        jerk: mean(episodes.iter().map(|e| e.jerk)).unwrap_or(0.0),
        ss: mean(episodes.iter().map(|e| e.ss)).unwrap_or(0.0),
        sr_ci: wilson_interval(succeeded().count(), episodes.len()),
        ss_ci: bootstrap_mean_interval(&[&episodes.iter().map(|e| e.ss).collect::<Vec<_>>()]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_the_textbook_value_and_stays_in_range() {
        // 43 of 100: 0.3373 .. 0.5278 (Wilson's formula, z = 1.96).
        let [lo, hi] = wilson_interval(43, 100);
        assert!((lo - 0.3373).abs() < 5e-4 && (hi - 0.5278).abs() < 5e-4, "{lo} {hi}");
        let [lo, hi] = wilson_interval(0, 50);
        assert!(lo < 1e-12 && (hi - 0.0713).abs() < 5e-4, "{lo} {hi}");
        let [lo, hi] = wilson_interval(50, 50);
        assert!(hi == 1.0 && lo > 0.9, "{lo} {hi}");
    }

    #[test]
    fn bootstrap_interval_brackets_the_mean_and_narrows_with_more_data() {
        let small: Vec<f64> = (0..50).map(|i| if i % 2 == 0 { 80.0 } else { 0.0 }).collect();
        let large: Vec<f64> = (0..2000).map(|i| if i % 2 == 0 { 80.0 } else { 0.0 }).collect();
        let [a, b] = bootstrap_mean_interval(&[&small]);
        let [c, d] = bootstrap_mean_interval(&[&large]);
        assert!(a < 40.0 && 40.0 < b && c < 40.0 && 40.0 < d, "{a} {b} {c} {d}");
        assert!(d - c < (b - a) / 3.0, "{a} {b} {c} {d}");
        assert_eq!(bootstrap_mean_interval(&[&small]), [a, b], "deterministic");
        // Two groups average with equal weight: a constant 80 beside a constant 0 is exactly 40.
        assert_eq!(bootstrap_mean_interval(&[&[80.0; 10], &[0.0; 30]]), [40.0, 40.0]);
    }

    fn step(t: f64, vx: f64, intrusion: bool, compliant: bool, after: bool) -> StepRecord {
        StepRecord {
            t,
            vx,
            vy: 0.0,
            min_gap_pedestrians: 1.0,
            min_gap_all: 0.8,
            intrusion,
            compliance: Compliance { distance: compliant, ..Compliance::RESPECTED },
            after_feedback: after,
            social_distance_m: 0.4,
            max_speed: 1.0,
            follow_distance_m: 1.0,
            follow_required: false,
        }
    }

    #[test]
    fn a_failed_episode_scores_zero() {
        assert_eq!(social_score(false, 1.0, 0.0, 0.0, 1.0), 0.0);
    }

    #[test]
    fn a_perfect_episode_scores_one_hundred() {
        assert!((social_score(true, 1.0, 0.0, 0.0, 1.0) - 100.0).abs() < 1e-9);
    }

    #[test]
    fn hand_computed_episode() {
        // Four steps at constant 1 m/s after starting from rest: accelerations 4, 0, 0, 0 m/s^2,
        // jerks |0-4|/0.25 = 16, 0, 0 -> mean 16/3. One intrusion in four steps; feedback fired
        // before the last two steps, one of which was compliant.
        let steps = [
            step(0.25, 1.0, false, true, false),
            step(0.5, 1.0, true, true, false),
            step(0.75, 1.0, false, false, true),
            step(1.0, 1.0, false, true, true),
        ];
        let m = summarize(&EpisodeSummaryInput {
            seed: 3,
            task: Task::P2p,
            outcome: Outcome::Success,
            error: None,
            steps: &steps,
            time_step: 0.25,
            time_taken: 1.0,
            path_length: 1.0,
            straight_line_time: 0.8,
            request: "go".into(),
            feedback: Some(FeedbackRecord {
                step: 2,
                t: 0.5,
                text: "slower".into(),
                template: "speed".into(),
                changed: vec![Field::MaxSpeed],
            }),
        });
        assert!((m.jerk - 16.0 / 3.0).abs() < 1e-9);
        assert_eq!(m.intrusion_ratio, 0.25);
        assert_eq!(m.compliance, 0.5);
        assert_eq!(
            m.violations,
            Violations { distance: 0.5, ..Violations::default() },
            "one of two judged steps"
        );
        assert_eq!(m.intrusion_after_feedback, Some(0.0));
        assert!((m.time_efficiency - 0.8).abs() < 1e-12);
        let agg = aggregate(std::slice::from_ref(&m));
        assert_eq!(agg.violations_after_feedback, Some(m.violations));
        let expected = 100.0 * (0.35 * 0.8 + 0.35 * 0.75 + 0.15 * (1.0 - 16.0 / 30.0) + 0.15 * 0.5);
        assert!((m.ss - expected).abs() < 1e-9, "{} vs {expected}", m.ss);
    }

    #[test]
    fn without_feedback_compliance_covers_all_steps() {
        let steps = [step(0.25, 0.5, false, true, false), step(0.5, 0.5, false, false, false)];
        let m = summarize(&EpisodeSummaryInput {
            seed: 0,
            task: Task::Hf,
            outcome: Outcome::Timeout,
            error: None,
            steps: &steps,
            time_step: 0.25,
            time_taken: 50.0,
            path_length: 0.25,
            straight_line_time: 10.0,
            request: "follow me".into(),
            feedback: None,
        });
        assert_eq!(m.compliance, 0.5);
        assert_eq!(m.ss, 0.0);
        assert_eq!(m.intrusion_after_feedback, None);
    }

    #[test]
    fn aggregate_rates_add_up() {
        let base = summarize(&EpisodeSummaryInput {
            seed: 0,
            task: Task::P2p,
            outcome: Outcome::Success,
            error: None,
            steps: &[step(0.25, 1.0, false, true, false)],
            time_step: 0.25,
            time_taken: 10.0,
            path_length: 10.0,
            straight_line_time: 10.0,
            request: String::new(),
            feedback: None,
        });
        let mut collided = base.clone();
        collided.outcome = Outcome::Collision;
        collided.success = false;
        collided.ss = 0.0;
        let agg = aggregate(&[base.clone(), collided]);
        assert_eq!(agg.sr, 0.5);
        assert_eq!(agg.collision_rate, 0.5);
        assert_eq!(agg.mean_time_s, Some(10.0));
        assert!((agg.ss - base.ss / 2.0).abs() < 1e-9);
    }
}
