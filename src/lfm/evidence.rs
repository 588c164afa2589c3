//! Numeric evidence about a candidate velocity, computed by code so that language models judge
//! rather than calculate: distance to the navigation target after the action, the predicted
//! minimum separation from pedestrians over a short horizon (constant-velocity pedestrians, the
//! robot holding the action), compliance with the active guidance (speed, social distance, norm,
//! follow band) and agreement with the recently executed actions a_M.
//!
//! `action_score` folds one `ActionEvidence` into [0, 1]. It is the single scoring rule of the
//! offline blocks: the offline LNM picks the candidate it scores highest, the offline LFM scores
//! a_RL and a_LM with it. Hard violations (predicted collision, norm, speed) multiply the score
//! down rather than subtract, so no amount of progress buys them back. How the constants here were
//! chosen, with the figures: docs/results.md, "The offline blocks' settings".

use std::fmt::Write;

use crowdsim::geometry::{det, dist_sq_point_segment};
use crowdsim::{Guidance, HumanState, Norm, Observation, Task, Vec2, task};
use serde::Serialize;

/// The prediction horizon: `steps` sub-steps of `dt` seconds in P2P, `hf_steps` in HF.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Horizon {
    pub dt: f64,
    pub steps: usize,
    pub hf_steps: usize,
}

/// P2P looks this far ahead (seconds), where the robot crosses the crowd's paths and has to see a
/// crossing pedestrian coming early; HF `HF_HORIZON_S`, where the robot moves with its user and
/// holding one velocity for longer is a poorer guess.
pub const P2P_HORIZON_S: f64 = 3.0;
pub const HF_HORIZON_S: f64 = 2.0;

impl Default for Horizon {
    /// At the default control tick.
    fn default() -> Self {
        Self::for_tick(crowdsim::CONTROL_TICK_S)
    }
}

impl Horizon {
    /// `P2P_HORIZON_S` and `HF_HORIZON_S` in sub-steps of one control tick `dt` (at least one each).
    pub fn for_tick(dt: f64) -> Self {
        let steps = |s: f64| ((s / dt).round() as usize).max(1);
        Self { dt, steps: steps(P2P_HORIZON_S), hf_steps: steps(HF_HORIZON_S) }
    }
    pub fn steps_for(&self, task: Task) -> usize {
        match task {
            Task::P2p => self.steps,
            Task::Hf => self.hf_steps,
        }
    }
    pub fn seconds_for(&self, task: Task) -> f64 {
        self.dt * self.steps_for(task) as f64
    }
}

/// Under pedestrian-first the offline blocks yield in the judge's zone (`crowdsim::task::YIELD_ZONE`,
/// the paper's d_s zone) widened by this slack: 0.1 m more margin, a 10 degree wider cone and a
/// 0.05 m/s lower approach speed, so a plan they call yielding is one the judge does too. The slack
/// stays small: a robot that yields far beyond the judge's zone stops for pedestrians the judge
/// ignores and loses a walking user.
pub const YIELD_SLACK: task::YieldZone =
    task::YieldZone { margin: 0.1, cone: 10.0 * std::f64::consts::PI / 180.0, approach_speed: 0.05 };
/// The zone the offline blocks yield in.
pub const PLANNER_YIELD_ZONE: task::YieldZone = task::YIELD_ZONE.widened(YIELD_SLACK);
/// The shortest way (metres) to losing the user that `lag` is measured over. Where the follow band
/// reaches closer than this to the lost distance (follow distances above 2 m), lag starts inside
/// the band, this far short of losing the user; measured from the far edge whatever the distance,
/// lag at 2.5 m would rise only once the user was already past the lost distance.
const LAG_SPAN_MIN_M: f64 = 0.5;
/// Slack on the speed limit for rounding in JSON answers.
pub const SPEED_EPS: f64 = 1e-6;
/// Metres by which a human's closest approach over the horizon must clear a finding before
/// `Forecast::add_crowd` skips them: far above the rounding of the sub-steps' positions (1e-14 m at
/// tens of metres), far below any distance the findings tell apart.
const SKIP_SLACK: f64 = 1e-9;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActionEvidence {
    pub velocity: [f64; 2],
    pub speed: f64,
    /// Centre distance from the robot to the navigation target as it will be after one tick
    /// (`target_after_tick`), now and after one tick of this action.
    pub target_distance_now: Option<f64>,
    pub target_distance_after: Option<f64>,
    /// Smallest surface gap to a pedestrian (the user excluded) at the ticks of the horizon;
    /// infinite when there is none.
    pub min_separation_m: f64,
    pub min_separation_at_s: f64,
    /// When the gap to any human, the user included, first drops below zero.
    pub collision_at_s: Option<f64>,
    pub speed_ok: bool,
    pub distance_ok: bool,
    pub norm_ok: bool,
    /// The pedestrian the robot would advance toward under pedestrian-first.
    pub norm_blocker: Option<u32>,
    /// Human following only: inside the follow band (and field of view) after one tick.
    pub follow_ok: Option<bool>,
    /// Human following only: how far past the far edge of the follow band the user is now, as a
    /// share of the way to losing them (`crowdsim::env::LOST_DISTANCE`): 0 inside the band, 1 at
    /// the lost distance or beyond. Where the band reaches within `LAG_SPAN_MIN_M` of the lost
    /// distance, it is measured from that point instead of the far edge.
    pub lag: Option<f64>,
    /// 1 when the action equals the mean of the recent executed actions, 0 when it is the speed
    /// limit's diameter away; `None` without memory.
    pub memory_agreement: Option<f64>,
}

/// HF: the offline blocks aim this far (metres) inside the requested follow distance. A robot that
/// falls behind catches up only at its speed limit minus the user's pace, while one that comes too
/// close just slows, so the slack goes on the lagging side of the follow band.
pub const FOLLOW_LEAD_M: f64 = 0.25;
/// HF: and never closer to the user than this surface gap (metres), however short the distance asked.
pub const FOLLOW_MIN_GAP_M: f64 = 0.25;

/// HF: the offline blocks aim this far (degrees) off the walking user's back, on the side the robot
/// is on, well inside the judge's field of view (`crowdsim::task::FOLLOW_FOV`, 60 degrees either
/// side). Pedestrians who pass a walking user pass just behind them, where a robot following in the
/// user's footsteps walks into them, unseen; a little to the side it meets fewer.
pub const FOLLOW_SIDE_DEG: f64 = 35.0;

/// Where the navigation target will be one tick from now: the goal in P2P; in HF the point the
/// planner aims at behind the user (`FOLLOW_LEAD_M` inside the follow distance, `FOLLOW_SIDE_DEG`
/// off their back while they walk), advanced at the user's current velocity. Progress is measured
/// against it, so a robot keeping pace with a walking user makes progress, where against today's
/// follow point it would be scored for standing still.
pub fn target_after_tick(obs: &Observation, guidance: &Guidance, dt: f64) -> Option<Vec2> {
    match guidance.task {
        Task::P2p => task::navigation_target(obs, guidance),
        Task::Hf => obs.user(guidance.user_id).map(|u| {
            let ahead = HumanState { px: u.px + u.vx * dt, py: u.py + u.vy * dt, ..*u };
            let closest = obs.robot.radius + u.radius + FOLLOW_MIN_GAP_M;
            let aim = (guidance.follow_distance_m - FOLLOW_LEAD_M).max(closest);
            let behind = task::follow_point(&ahead, obs.robot.position(), aim);
            if u.velocity().norm() <= task::MOVING_SPEED {
                return behind;
            }
            // Turn the point about the user toward the robot's side (counter-clockwise when exactly
            // behind).
            let (centre, back) = (ahead.position(), behind - ahead.position());
            let side = if det(back, obs.robot.position() - centre) >= 0.0 { 1.0 } else { -1.0 };
            centre + nalgebra::Rotation2::new(side * FOLLOW_SIDE_DEG.to_radians()) * back
        }),
    }
}

/// Evidence for holding `v` from the latest observation.
pub fn evaluate(
    obs: &Observation,
    guidance: &Guidance,
    v: Vec2,
    recent: &[Vec2],
    horizon: Horizon,
) -> ActionEvidence {
    Forecast::new(obs, guidance, horizon).evaluate(v, recent)
}

/// What `evaluate` reads of one observation under one guidance, computed once for every velocity
/// judged against it: the navigation target after the tick, the user, and each pedestrian's
/// constant-velocity positions at the horizon's sub-steps. A planner scoring dozens of candidates
/// in a scene predicts the crowd once. The evidence is the same, to the bit, as computing it all
/// again for each velocity: every value is the same expression of the same numbers.
#[derive(Debug, Clone)]
pub struct Forecast {
    guidance: Guidance,
    horizon: Horizon,
    /// The robot's position and radius now.
    p: Vec2,
    r: f64,
    target: Option<Vec2>,
    humans: Vec<Predicted>,
    /// Every human's sub-steps, human after human (`steps` each): at sub-step k the position at
    /// `k dt` and at `(k + 1) dt`. One allocation for the whole crowd.
    at: Vec<(Vec2, Vec2)>,
    steps: usize,
    /// The user as the follow band judges them (HF only).
    followed: Option<HumanState>,
}

/// One human over the horizon.
#[derive(Debug, Clone)]
struct Predicted {
    id: u32,
    velocity: Vec2,
    radius: f64,
    is_user: bool,
    /// Pedestrian-first: the position now and one tick later (`yield_blocker`).
    now_and_next: [Vec2; 2],
}

impl Forecast {
    pub fn new(obs: &Observation, guidance: &Guidance, horizon: Horizon) -> Self {
        let dt = horizon.dt;
        let steps = horizon.steps_for(guidance.task);
        let user = obs.user_id.or(guidance.user_id);
        let mut at = Vec::with_capacity(obs.humans.len() * steps);
        for h in &obs.humans {
            at.extend((0..steps).map(|k| {
                let ph = h.position() + h.velocity() * (k as f64 * dt);
                (ph, ph + h.velocity() * dt)
            }));
        }
        let humans = obs
            .humans
            .iter()
            .map(|h| Predicted {
                id: h.id,
                velocity: h.velocity(),
                radius: h.radius,
                is_user: Some(h.id) == user,
                now_and_next: [0.0, dt].map(|t| h.position() + h.velocity() * t),
            })
            .collect();
        let followed = match guidance.task {
            Task::Hf => obs.user(guidance.user_id).copied(),
            Task::P2p => None,
        };
        Self {
            guidance: guidance.clone(),
            horizon,
            p: obs.robot.position(),
            r: obs.robot.radius,
            target: target_after_tick(obs, guidance, dt),
            humans,
            at,
            steps,
            followed,
        }
    }

    /// Evidence for holding `v`, `recent` the executed actions it is compared with.
    pub fn evaluate(&self, v: Vec2, recent: &[Vec2]) -> ActionEvidence {
        let mut ev = self.motion(v, recent);
        self.add_crowd(&mut ev, v);
        ev
    }

    /// The evidence about the robot's own motion (progress, speed, the follow band, memory), with
    /// the crowd's findings left as they are in an empty scene (`add_crowd` fills them in). What
    /// `base_score` reads is all here.
    pub fn motion(&self, v: Vec2, recent: &[Vec2]) -> ActionEvidence {
        let (p, dt) = (self.p, self.horizon.dt);
        let guidance = &self.guidance;
        // Human following: the user as the follow band and the lag judge them.
        let follow_ok = self.followed.map(|u| {
            let after = u.position() + u.velocity() * dt;
            task::is_following(p + v * dt, after, u.velocity(), guidance.follow_distance_m)
        });
        let lag = self.followed.map(|u| {
            let lost = crowdsim::env::LOST_DISTANCE;
            let start =
                (guidance.follow_distance_m + task::FOLLOW_BAND_HALF_WIDTH).min(lost - LAG_SPAN_MIN_M);
            (((u.position() - p).norm() - start) / (lost - start)).clamp(0.0, 1.0)
        });
        let memory_agreement = (!recent.is_empty()).then(|| {
            let n = recent.len().min(4);
            let mean = recent[recent.len() - n..].iter().fold(Vec2::zeros(), |acc, a| acc + a) / n as f64;
            let scale = 2.0 * guidance.max_speed.max(0.1);
            1.0 - ((v - mean).norm() / scale).min(1.0)
        });
        let target = self.target;
        ActionEvidence {
            velocity: [v.x, v.y],
            speed: v.norm(),
            target_distance_now: target.map(|t| (t - p).norm()),
            target_distance_after: target.map(|t| (t - (p + v * dt)).norm()),
            min_separation_m: f64::INFINITY,
            min_separation_at_s: 0.0,
            collision_at_s: None,
            speed_ok: v.norm() <= guidance.max_speed + SPEED_EPS,
            distance_ok: true,
            norm_ok: true,
            norm_blocker: None,
            follow_ok,
            lag,
            memory_agreement,
        }
    }

    /// The crowd's findings about holding `v`, into `ev` (from `motion`): predicted separation and
    /// collision, and pedestrian-first.
    pub fn add_crowd(&self, ev: &mut ActionEvidence, v: Vec2) {
        self.crowd_findings(ev, v, true);
    }

    /// `add_crowd`, skipping the humans that cannot change a finding when `skip` is set (the
    /// tests compare the two).
    fn crowd_findings(&self, ev: &mut ActionEvidence, v: Vec2, skip: bool) {
        let (p, r, dt) = (self.p, self.r, self.horizon.dt);
        let guidance = &self.guidance;

        let mut min_sep = f64::INFINITY;
        let mut min_sep_at = 0.0;
        let mut collision_at = None;
        let span = self.steps as f64 * dt;
        for (h, at) in self.humans.iter().zip(self.at.chunks_exact(self.steps.max(1))) {
            // A human whose closest approach over the whole horizon (the relative motion is one
            // segment) cannot change a finding is skipped: no collision, and no gap below the
            // smallest so far. `SKIP_SLACK` covers the sub-steps' own rounding, so what is skipped
            // would have changed nothing, to the bit.
            if skip && let Some(&(start, _)) = at.first() {
                let closest = crowdsim::geometry::closest_approach(p, v, start, h.velocity, span);
                let gap = closest - r - h.radius - SKIP_SLACK;
                let no_collision = collision_at.is_some() || gap >= 0.0;
                if no_collision && (h.is_user || gap >= min_sep) {
                    continue;
                }
            }
            let rel_v = (h.velocity - v) * dt;
            for (k, &(ph, ph_next)) in at.iter().enumerate() {
                let t0 = k as f64 * dt;
                // The robot holding `v`: where it is at the sub-step and one sub-step later.
                let pr = p + v * t0;
                let pr_next = pr + v * dt;
                // Collision: the swept check over the whole sub-step, the present included (only
                // the first one found is kept).
                if collision_at.is_none() {
                    let rel_start = ph - pr;
                    let closest = dist_sq_point_segment(rel_start, rel_start + rel_v, Vec2::zeros()).sqrt();
                    if closest - r - h.radius < 0.0 {
                        collision_at = Some(t0 + dt);
                    }
                }
                // Separation: the gap at each future tick. The present gap is the same for every
                // candidate, so leaving it out is what lets a robot inside the distance back out.
                if !h.is_user {
                    let gap = (ph_next - pr_next).norm() - r - h.radius;
                    if gap < min_sep {
                        min_sep = gap;
                        min_sep_at = t0 + dt;
                    }
                }
            }
        }
        let norm_blocker = match guidance.norm {
            Norm::RobotFirst => None,
            Norm::PedestrianFirst => self.yield_blocker(v),
        };
        ev.min_separation_m = min_sep;
        ev.min_separation_at_s = min_sep_at;
        ev.collision_at_s = collision_at;
        ev.distance_ok = min_sep >= guidance.social_distance_m;
        ev.norm_ok = norm_blocker.is_none();
        ev.norm_blocker = norm_blocker;
    }

    /// Pedestrian-first: the pedestrian that moving at `v` would approach inside
    /// `PLANNER_YIELD_ZONE` (near, and ahead of the motion), now or one tick later. Yielding is not
    /// giving up the target: passing a pedestrian who is not in the robot's path, or sidestepping
    /// one who is, is allowed.
    fn yield_blocker(&self, v: Vec2) -> Option<u32> {
        let speed = v.norm();
        if speed < 1e-9 {
            return None;
        }
        let (p, r, dt) = (self.p, self.r, self.horizon.dt);
        let robot = [p + v * 0.0, p + v * dt];
        self.humans.iter().filter(|h| !h.is_user).find_map(|h| {
            let blocks = (0..2).any(|i| {
                let rel = h.now_and_next[i] - robot[i];
                PLANNER_YIELD_ZONE.advances_on(rel, h.radius, r, v, self.guidance.social_distance_m)
            });
            blocks.then_some(h.id)
        })
    }

    /// `evaluate_pair` against this forecast.
    pub fn evaluate_pair(&self, a_rl: Vec2, a_lm: Vec2, recent: &[Vec2]) -> PairEvidence {
        PairEvidence {
            difference: (a_rl - a_lm).norm(),
            angle_deg: crowdsim::geometry::angle_between(a_rl, a_lm).to_degrees(),
            blend: self.evaluate((a_rl + a_lm) * 0.5, recent),
        }
    }
}

/// `action_score`'s weights. Progress and agreement with the recent actions share the base score;
/// each hard violation multiplies it down, so no progress buys one back.
pub mod weights {
    /// Share of the base score for progress toward the target; memory agreement has the rest.
    pub const PROGRESS: f64 = 0.75;
    pub const MEMORY: f64 = 1.0 - PROGRESS;
    /// Memory agreement assumed without memory (neither for nor against).
    pub const MEMORY_UNKNOWN: f64 = 0.5;
    /// Kept of the score under a predicted collision.
    pub const COLLISION: f64 = 0.05;
    /// Kept at a full intrusion into the social distance ...
    pub const INTRUSION_FLOOR: f64 = 0.15;
    /// ... which rises to 1 as an HF robot's lag reaches losing the user.
    pub const INTRUSION_FLOOR_PER_LAG: f64 = 0.85;
    /// The power on the kept share of the social distance: steep below the requested distance, so a
    /// 10 % intrusion costs more than a 40 degree detour.
    pub const INTRUSION_POWER: i32 = 4;
    /// Kept under a pedestrian-first violation.
    pub const NORM: f64 = 0.3;
    /// Kept over the speed limit.
    pub const SPEEDING: f64 = 0.2;
    /// Kept outside the follow band (or behind the user's back) after the tick.
    pub const OUTSIDE_FOLLOW_BAND: f64 = 0.6;
}

/// The base of `action_score`, before any finding multiplies it down: progress (normalised by what
/// one tick can achieve) and agreement with memory. It reads only what `Forecast::motion` gives, and
/// `action_score` is never above it (every factor is at most 1), so a candidate whose base cannot
/// beat a score already found cannot win either.
pub fn base_score(ev: &ActionEvidence, guidance: &Guidance, horizon: Horizon) -> f64 {
    let vmax = guidance.max_speed;
    let stay = 1.0 - (ev.speed / vmax.max(0.1)).min(1.0);
    let progress = match (ev.target_distance_now, ev.target_distance_after) {
        (Some(now), Some(after)) if vmax > SPEED_EPS => {
            // Normalised by what one tick can achieve, so arriving exactly scores like full speed.
            let reach = (vmax * horizon.dt).min(now);
            if reach < 1e-3 { stay } else { (0.5 + 0.5 * (now - after) / reach).clamp(0.0, 1.0) }
        }
        _ => stay,
    };
    let memory = ev.memory_agreement.unwrap_or(weights::MEMORY_UNKNOWN);
    weights::PROGRESS * progress + weights::MEMORY * memory
}

/// The evidence folded into [0, 1]: progress and agreement with memory, multiplied down by
/// predicted collision, intrusion into the social distance (less as an HF robot falls behind, see
/// `lag`), a norm violation, speeding and (HF) leaving the follow band; the factors are `weights`.
pub fn action_score(ev: &ActionEvidence, guidance: &Guidance, horizon: Horizon) -> f64 {
    let mut score = base_score(ev, guidance, horizon);
    if ev.collision_at_s.is_some() {
        score *= weights::COLLISION;
    }
    if guidance.social_distance_m > 0.0 {
        let ratio = (ev.min_separation_m / guidance.social_distance_m).clamp(0.0, 1.0);
        // In HF the intrusion cost gives way as the user gets away: a lost user fails the episode,
        // so at the lost distance only predicted collisions still rank the actions.
        let floor = weights::INTRUSION_FLOOR + weights::INTRUSION_FLOOR_PER_LAG * ev.lag.unwrap_or(0.0);
        score *= floor + (1.0 - floor) * ratio.powi(weights::INTRUSION_POWER);
    }
    if !ev.norm_ok {
        score *= weights::NORM;
    }
    if !ev.speed_ok {
        score *= weights::SPEEDING;
    }
    if ev.follow_ok == Some(false) {
        // Outside the follow band (or behind the user's back) after the tick: every HF action
        // before the user is reached pays it alike, so it only ranks actions once following.
        score *= weights::OUTSIDE_FOLLOW_BAND;
    }
    score.clamp(0.0, 1.0)
}

/// The checklist text of one action, as the layer-1 thoughts carry it.
pub fn checklist(name: &str, ev: &ActionEvidence, guidance: &Guidance, horizon: Horizon) -> String {
    let ok = |b: bool| if b { "ok" } else { "VIOLATED" };
    let mut s = String::new();
    let _ = writeln!(s, "checklist for {name} = ({:.2}, {:.2}) m/s:", ev.velocity[0], ev.velocity[1]);
    match (ev.target_distance_now, ev.target_distance_after) {
        (Some(now), Some(after)) => {
            let _ = writeln!(
                s,
                "1. distance to target: now {now:.2} m, after this action {after:.2} m (progress {:+.2} m)",
                now - after
            );
        }
        _ => {
            let _ = writeln!(s, "1. distance to target: no target (standing still is expected)");
        }
    }
    if ev.min_separation_m.is_finite() {
        let _ = writeln!(
            s,
            "2. predicted minimum gap to pedestrians over {:.2} s: {:.2} m at {:.2} s (social distance {:.2} m): {}",
            horizon.seconds_for(guidance.task),
            ev.min_separation_m,
            ev.min_separation_at_s,
            guidance.social_distance_m,
            ok(ev.distance_ok)
        );
    } else {
        let _ = writeln!(s, "2. predicted minimum gap to pedestrians: no pedestrians: ok");
    }
    let _ = match ev.collision_at_s {
        Some(t) => writeln!(s, "3. collision predicted: YES, at {t:.2} s"),
        None => writeln!(s, "3. collision predicted: no"),
    };
    let _ =
        writeln!(s, "4. speed {:.2} m/s, limit {:.2} m/s: {}", ev.speed, guidance.max_speed, ok(ev.speed_ok));
    let _ = match (guidance.norm, ev.norm_blocker) {
        (Norm::RobotFirst, _) => writeln!(s, "5. norm robot_first: ok"),
        (Norm::PedestrianFirst, None) => writeln!(s, "5. norm pedestrian_first: ok"),
        (Norm::PedestrianFirst, Some(id)) => {
            writeln!(s, "5. norm pedestrian_first: VIOLATED (advances toward h{id}, who should go first)")
        }
    };
    let _ = match ev.follow_ok {
        Some(b) => writeln!(s, "6. inside the follow band behind the user after this action: {}", ok(b)),
        None => writeln!(s, "6. follow band: not following"),
    };
    let _ = match ev.memory_agreement {
        Some(a) => writeln!(s, "7. agreement with recent executed actions: {a:.2} (1 = same motion)"),
        None => writeln!(s, "7. agreement with recent executed actions: no history"),
    };
    s
}

/// The same checklist on one line, for a small model that reads about a hundred tokens a second
/// (`OpenAiLfm::compact`): only the facts, and the rules named only when they are violated
/// (`rules ok` otherwise), so a line costs a few dozen tokens.
pub fn checklist_line(name: &str, ev: &ActionEvidence, guidance: &Guidance) -> String {
    let mut s = format!("{name} ({:.2},{:.2}):", ev.velocity[0], ev.velocity[1]);
    if let (Some(now), Some(after)) = (ev.target_distance_now, ev.target_distance_after) {
        let _ = write!(s, " progress {:+.2} m,", now - after);
    }
    if ev.min_separation_m.is_finite() {
        let _ = write!(s, " min gap {:.2} m,", ev.min_separation_m);
    }
    let _ = match ev.collision_at_s {
        Some(t) => write!(s, " COLLISION at {t:.2} s,"),
        None => write!(s, " no collision,"),
    };
    let mut violated = Vec::new();
    if ev.min_separation_m.is_finite() && !ev.distance_ok {
        violated.push("social distance");
    }
    if !ev.speed_ok {
        violated.push("speed");
    }
    if guidance.norm == Norm::PedestrianFirst && ev.norm_blocker.is_some() {
        violated.push("yield");
    }
    if ev.follow_ok == Some(false) {
        violated.push("follow band");
    }
    if violated.is_empty() {
        s.push_str(" rules ok");
    } else {
        let _ = write!(s, " VIOLATED {}", violated.join(", "));
    }
    s
}

/// Evidence about the two proposals together.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairEvidence {
    /// |a_RL - a_LM| in m/s.
    pub difference: f64,
    /// Angle between the two velocities, degrees (0 when either is a stop).
    pub angle_deg: f64,
    /// The evidence for the even blend 0.5 a_RL + 0.5 a_LM.
    pub blend: ActionEvidence,
}

pub fn evaluate_pair(
    obs: &Observation,
    guidance: &Guidance,
    a_rl: Vec2,
    a_lm: Vec2,
    recent: &[Vec2],
    horizon: Horizon,
) -> PairEvidence {
    Forecast::new(obs, guidance, horizon).evaluate_pair(a_rl, a_lm, recent)
}

pub fn pair_checklist(pair: &PairEvidence, guidance: &Guidance, horizon: Horizon) -> String {
    format!(
        "pair: |a_RL - a_LM| = {:.2} m/s, angle between them {:.0} deg\n{}",
        pair.difference,
        pair.angle_deg,
        checklist("the even blend 0.5 a_RL + 0.5 a_LM", &pair.blend, guidance, horizon)
    )
}

/// `pair_checklist` on two lines (`checklist_line`).
pub fn pair_line(pair: &PairEvidence, guidance: &Guidance) -> String {
    format!(
        "a_RL vs a_LM: {:.2} m/s, {:.0} deg apart; {}",
        pair.difference,
        pair.angle_deg,
        checklist_line("even blend", &pair.blend, guidance)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_horizon_keeps_its_seconds_at_any_tick() {
        assert_eq!(Horizon::default(), Horizon { dt: 0.25, steps: 12, hf_steps: 8 });
        let h = Horizon::for_tick(0.1);
        assert_eq!((h.steps, h.hf_steps), (30, 20));
        assert!((h.seconds_for(Task::P2p) - P2P_HORIZON_S).abs() < 1e-9);
        assert_eq!(Horizon::for_tick(5.0).steps, 1, "at least one sub-step");
    }
    use crowdsim::geometry::angle_between;
    use crowdsim::{HumanState, Point, RobotState, Task};

    fn obs_with(humans: Vec<HumanState>) -> Observation {
        Observation {
            t: 0.0,
            robot: RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None },
            humans,
            user_id: None,
        }
    }

    fn p2p_to(x: f64, y: f64) -> Guidance {
        let mut g = Guidance::default_for(Task::P2p);
        g.goal = Some(Point::new(x, y));
        g
    }

    #[test]
    fn walking_into_an_oncoming_pedestrian_predicts_a_collision() {
        let obs = obs_with(vec![HumanState { id: 1, px: 2.0, py: 0.0, vx: -1.0, vy: 0.0, radius: 0.3 }]);
        let g = p2p_to(5.0, 0.0);
        let ev = evaluate(&obs, &g, Vec2::new(1.0, 0.0), &[], Horizon::default());
        let t = ev.collision_at_s.expect("collision");
        assert!((0.5..=1.0).contains(&t), "{t}");
        assert!(!ev.distance_ok);
        let aside = evaluate(&obs, &g, Vec2::new(0.0, 1.0), &[], Horizon::default());
        assert!(aside.collision_at_s.is_none());
        assert!(action_score(&aside, &g, Horizon::default()) > action_score(&ev, &g, Horizon::default()));
    }

    #[test]
    fn the_one_line_checklist_names_only_the_rules_an_action_breaks() {
        let obs = obs_with(vec![HumanState { id: 1, px: 2.0, py: 0.0, vx: -1.0, vy: 0.0, radius: 0.3 }]);
        let g = p2p_to(5.0, 0.0);
        let into = evaluate(&obs, &g, Vec2::new(1.0, 0.0), &[], Horizon::default());
        let line = checklist_line("a_RL", &into, &g);
        assert!(line.starts_with("a_RL (1.00,0.00): progress +0.25 m, min gap "), "{line}");
        assert!(line.contains(" COLLISION at ") && line.ends_with(" VIOLATED social distance"), "{line}");
        let aside = evaluate(&obs, &g, Vec2::new(0.0, 1.0), &[], Horizon::default());
        let line = checklist_line("a_LM", &aside, &g);
        assert!(line.contains(" no collision,") && line.ends_with(" rules ok"), "{line}");
    }

    #[test]
    fn pedestrian_first_flags_advancing_toward_a_close_pedestrian() {
        let obs = obs_with(vec![HumanState { id: 4, px: 1.5, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3 }]);
        let mut g = p2p_to(5.0, 0.0);
        g.norm = Norm::PedestrianFirst;
        let ev = evaluate(&obs, &g, Vec2::new(0.5, 0.0), &[], Horizon::default());
        assert_eq!(ev.norm_blocker, Some(4));
        let back = evaluate(&obs, &g, Vec2::new(-0.2, 0.0), &[], Horizon::default());
        assert!(back.norm_ok);
        g.norm = Norm::RobotFirst;
        assert!(evaluate(&obs, &g, Vec2::new(0.5, 0.0), &[], Horizon::default()).norm_ok);
    }

    #[test]
    fn the_planner_yields_wherever_the_judge_asks_it_to() {
        // Pedestrians on a grid around the robot, standing or walking, and velocities in every
        // direction: whatever the judge flags, the planner flags too.
        let mut g = p2p_to(5.0, 0.0);
        g.norm = Norm::PedestrianFirst;
        let mut flagged = 0;
        for (i, j, walking) in
            (-6..=6).flat_map(|i| (-6..=6).flat_map(move |j| [(i, j, false), (i, j, true)]))
        {
            let (vx, vy) = if walking { (-0.5, 0.2) } else { (0.0, 0.0) };
            let ped = HumanState { id: 3, px: 0.3 * i as f64, py: 0.3 * j as f64, vx, vy, radius: 0.3 };
            let obs = obs_with(vec![ped]);
            for (k, speed) in (0..16).flat_map(|k| [0.3, 0.6, 1.0].map(|s| (k, s))) {
                let a = k as f64 * std::f64::consts::PI / 8.0;
                let v = Vec2::new(a.cos(), a.sin()) * speed;
                if task::violates_pedestrian_first(&obs, v, &g) {
                    flagged += 1;
                    assert_eq!(
                        Forecast::new(&obs, &g, Horizon::default()).yield_blocker(v),
                        Some(3),
                        "{ped:?} at {v:?}"
                    );
                }
            }
        }
        assert!(flagged > 100, "{flagged}");
    }

    #[test]
    fn pedestrian_first_lets_the_robot_pass_a_pedestrian_beside_its_path() {
        // Near and toward the target's side, but 60 degrees off the motion: not in the robot's way.
        let obs = obs_with(vec![HumanState { id: 4, px: 0.6, py: 1.04, vx: 0.0, vy: 0.0, radius: 0.3 }]);
        let mut g = p2p_to(5.0, 0.0);
        g.norm = Norm::PedestrianFirst;
        let ev = evaluate(&obs, &g, Vec2::new(0.5, 0.0), &[], Horizon::default());
        assert!(ev.norm_ok, "{:?}", ev.norm_blocker);
        let toward = evaluate(&obs, &g, Vec2::new(0.25, 0.43), &[], Horizon::default());
        assert_eq!(toward.norm_blocker, Some(4));
    }

    #[test]
    fn with_a_long_follow_distance_lag_grows_before_the_user_is_lost() {
        // 2.5 m behind: the band's far edge is the lost distance itself (3 m).
        let at = |user_x: f64| {
            let mut o =
                obs_with(vec![HumanState { id: 9, px: user_x, py: 0.0, vx: 0.7, vy: 0.0, radius: 0.3 }]);
            o.user_id = Some(9);
            o
        };
        let mut g = Guidance::default_for(Task::Hf);
        g.user_id = Some(9);
        g.follow_distance_m = 2.5;
        let lag = |x: f64| evaluate(&at(x), &g, Vec2::zeros(), &[], Horizon::default()).lag.unwrap();
        assert_eq!(lag(2.3), 0.0);
        assert!((lag(2.75) - 0.5).abs() < 1e-9, "{}", lag(2.75));
        assert_eq!(lag(crowdsim::env::LOST_DISTANCE), 1.0);
    }

    #[test]
    fn an_hf_robot_falling_behind_weighs_the_social_distance_less() {
        // Toward the user, past a pedestrian 0.5 m off the path (social distance 1.0 m).
        let scene = |user_x: f64| {
            let mut o = obs_with(vec![
                HumanState { id: 9, px: user_x, py: 0.0, vx: 0.7, vy: 0.0, radius: 0.3 },
                HumanState { id: 1, px: 0.5, py: 1.1, vx: 0.0, vy: 0.0, radius: 0.3 },
            ]);
            o.user_id = Some(9);
            o
        };
        let mut g = Guidance::default_for(Task::Hf);
        g.user_id = Some(9);
        g.social_distance_m = 1.0;
        let h = Horizon::default();
        let v = Vec2::new(1.0, 0.0);
        let (near, far) = (evaluate(&scene(1.4), &g, v, &[], h), evaluate(&scene(3.2), &g, v, &[], h));
        assert_eq!(near.lag, Some(0.0));
        assert_eq!(far.lag, Some(1.0));
        assert!(!near.distance_ok && !far.distance_ok);
        // The same intrusion costs a lagging robot less, and catching up beats waiting.
        let stop = |o: &Observation| action_score(&evaluate(o, &g, Vec2::zeros(), &[], h), &g, h);
        assert!(action_score(&far, &g, h) > stop(&scene(3.2)), "a lagging robot catches up");
        assert!(action_score(&near, &g, h) < action_score(&far, &g, h));
    }

    #[test]
    fn the_hf_target_is_off_the_walking_users_back_on_the_robots_side() {
        let user = |vx: f64| HumanState { id: 9, px: 0.0, py: 0.0, vx, vy: 0.0, radius: 0.3 };
        let mut g = Guidance::default_for(Task::Hf);
        g.user_id = Some(9);
        let aim = (g.follow_distance_m - FOLLOW_LEAD_M).max(0.3 + 0.3 + FOLLOW_MIN_GAP_M);
        for robot_y in [-0.5, 0.5] {
            let mut obs = obs_with(vec![user(0.7)]);
            obs.robot.px = -1.0;
            obs.robot.py = robot_y;
            obs.user_id = Some(9);
            let ahead = Vec2::new(0.7 * 0.25, 0.0);
            let t = target_after_tick(&obs, &g, 0.25).unwrap() - ahead;
            assert!((t.norm() - aim).abs() < 1e-9, "{t:?}");
            assert!((angle_between(t, Vec2::new(-1.0, 0.0)).to_degrees() - FOLLOW_SIDE_DEG).abs() < 1e-9);
            assert!(t.y * robot_y > 0.0, "on the robot's side: {t:?}");
        }
        // A standing user has no back: the point is on the line toward the robot, as the judge's.
        let mut obs = obs_with(vec![user(0.0)]);
        obs.robot.px = -2.0;
        obs.user_id = Some(9);
        let t = target_after_tick(&obs, &g, 0.25).unwrap();
        assert!((t - Vec2::new(-aim, 0.0)).norm() < 1e-9, "{t:?}");
    }

    #[test]
    fn skipping_the_humans_that_cannot_change_a_finding_finds_what_checking_them_all_does() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for scene in 0..400 {
            let humans: Vec<HumanState> = (0..rng.random_range(0..16))
                .map(|id| HumanState {
                    id,
                    px: rng.random_range(-6.0..6.0),
                    py: rng.random_range(-6.0..6.0),
                    vx: rng.random_range(-1.0..1.0),
                    vy: rng.random_range(-1.0..1.0),
                    radius: rng.random_range(0.2..0.4),
                })
                .collect();
            let mut obs = obs_with(humans);
            let mut g = if scene % 2 == 0 { p2p_to(4.0, 1.0) } else { Guidance::default_for(Task::Hf) };
            if scene % 2 == 1 && !obs.humans.is_empty() {
                g.user_id = Some(0);
                obs.user_id = Some(0);
            }
            let forecast = Forecast::new(&obs, &g, Horizon::default());
            for _ in 0..20 {
                let v = Vec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                let mut all = forecast.motion(v, &[]);
                forecast.crowd_findings(&mut all, v, false);
                let fast = forecast.evaluate(v, &[]);
                assert_eq!(fast, all, "scene {scene}, v {v:?}");
            }
        }
    }

    #[test]
    fn memory_agreement_is_one_for_the_same_motion() {
        let obs = obs_with(vec![]);
        let g = p2p_to(5.0, 0.0);
        let ev = evaluate(
            &obs,
            &g,
            Vec2::new(0.5, 0.0),
            &[Vec2::new(0.5, 0.0), Vec2::new(0.5, 0.0)],
            Horizon::default(),
        );
        assert_eq!(ev.memory_agreement, Some(1.0));
        assert!(ev.min_separation_m.is_infinite() && ev.distance_ok);
    }

    #[test]
    fn keeping_pace_with_a_walking_user_scores_above_standing_at_the_follow_point() {
        // The robot stands 1 m from a user walking east at 0.7 m/s, FOLLOW_SIDE_DEG off their back.
        let (sin, cos) = FOLLOW_SIDE_DEG.to_radians().sin_cos();
        let mut obs = obs_with(vec![HumanState { id: 9, px: cos, py: sin, vx: 0.7, vy: 0.0, radius: 0.3 }]);
        obs.user_id = Some(9);
        let mut g = Guidance::default_for(Task::Hf);
        g.user_id = Some(9);
        let h = Horizon::default();
        let score = |v: Vec2| action_score(&evaluate(&obs, &g, v, &[], h), &g, h);
        let (pace, still) = (score(Vec2::new(0.7, 0.0)), score(Vec2::zeros()));
        assert!(pace > still + 0.2, "keeping pace {pace} vs standing {still}");
    }
}
