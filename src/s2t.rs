//! The S2T encoder (the paper's E_S2T): an observation history and the active guidance as compact,
//! consistently formatted text for the LNM and LFM prompts.
//!
//! Every number has a fixed number of decimals and `-0.00` is written `0.00`, so the same scene
//! always gives the same text (prompt hashes repeat, caches hit, tests can pin output). Pedestrians
//! are listed relative to the robot, nearest first, capped in count, because a language model reads
//! the first few lines best and the far ones matter least. The user is listed on a line of their own.
//! This module formats; it does not judge (no "danger" labels): judging is the blocks' work.

use std::fmt::Write;

use crowdsim::{Guidance, HumanState, Observation, Task, Vec2, task};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct S2tConfig {
    /// Pedestrians listed, nearest first.
    pub max_pedestrians: usize,
    /// Past robot states listed before the current one.
    pub history_steps: usize,
    /// Decimals of every number.
    pub decimals: usize,
    /// Executed actions shown in T_H (the LNM's memory), newest last.
    pub actions_shown: usize,
    /// Only what the question needs: the robot's velocity (no time, position, speed or radius,
    /// which the prompt states elsewhere or the relative positions make unneeded), the target's
    /// relative position and distance, each pedestrian's relative position, velocity and gap. The
    /// user has a line of their own only in human following (the target depends on them); in
    /// point to point they are one of the pedestrians, listed by distance like the others.
    pub terse: bool,
}

impl Default for S2tConfig {
    fn default() -> Self {
        Self { max_pedestrians: 6, history_steps: 3, decimals: 2, actions_shown: 5, terse: false }
    }
}

impl S2tConfig {
    /// For a small model on a local server (`BackendPreset::is_local`), which reads about a hundred
    /// prompt tokens a second on one core (a digit is a token): the nearest two pedestrians, no past
    /// robot states and no executed actions (the last executed action is the robot's velocity, on
    /// the robot's line; T_H says so in a fixed sentence), one decimal, terse lines. Every tick's
    /// state is read anew (it follows the cached fixed text), so each token left out here is saved
    /// on every call.
    pub fn compact() -> Self {
        Self { max_pedestrians: 2, history_steps: 0, decimals: 1, actions_shown: 0, terse: true }
    }
}

/// The state text for `history` (oldest first, the last entry is now). Empty history gives an
/// empty string.
pub fn encode(history: &[Observation], guidance: &Guidance, cfg: &S2tConfig) -> String {
    let Some(now) = history.last() else { return String::new() };
    let f = Fmt(cfg.decimals);
    let mut out = String::new();
    let robot = &now.robot;
    let p = robot.position();
    if cfg.terse {
        let _ = writeln!(out, "robot v={}", f.v(robot.velocity()));
    } else {
        let _ = writeln!(
            out,
            "t={}s robot p={} v={} speed={} r={}",
            f.n(now.t),
            f.v(p),
            f.v(robot.velocity()),
            f.n(robot.velocity().norm()),
            f.n(robot.radius)
        );
    }
    match task::navigation_target(now, guidance) {
        Some(target) => {
            let kind = match guidance.task {
                Task::P2p => "goal",
                Task::Hf => "follow point",
            };
            let rel = target - p;
            if cfg.terse {
                let _ = writeln!(out, "target ({kind}) rel={} dist={}", f.v(rel), f.n(rel.norm()));
            } else {
                let _ = writeln!(
                    out,
                    "target ({kind}) p={} rel={} dist={}",
                    f.v(target),
                    f.v(rel),
                    f.n(rel.norm())
                );
            }
        }
        None => {
            let why = match guidance.task {
                Task::P2p => "no goal set",
                Task::Hf => "user not in view",
            };
            let _ = writeln!(out, "target none ({why})");
        }
    }
    let user_apart = !cfg.terse || guidance.task == Task::Hf;
    if user_apart && let Some(user) = now.user(guidance.user_id) {
        let _ = writeln!(out, "user {}", human_line(&f, user, p, robot.radius, cfg.terse));
    }
    let mut peds: Vec<&HumanState> = if user_apart {
        now.pedestrians(guidance.user_id).collect()
    } else {
        now.humans.iter().collect()
    };
    peds.sort_by(|a, b| {
        let da = (a.position() - p).norm_squared();
        let db = (b.position() - p).norm_squared();
        da.total_cmp(&db).then(a.id.cmp(&b.id))
    });
    let shown = peds.len().min(cfg.max_pedestrians);
    if cfg.terse {
        let _ = writeln!(out, "pedestrians {shown} of {}:", peds.len());
    } else {
        let _ = writeln!(out, "pedestrians {shown} of {} (nearest first):", peds.len());
    }
    for h in peds.iter().take(shown) {
        let _ = writeln!(out, "  {}", human_line(&f, h, p, robot.radius, cfg.terse));
    }
    let past = &history[..history.len() - 1];
    let start = past.len().saturating_sub(cfg.history_steps);
    if start < past.len() {
        let _ = writeln!(out, "recent robot states (oldest first):");
        for o in &past[start..] {
            let _ = writeln!(
                out,
                "  t={}s p={} v={}",
                f.n(o.t),
                f.v(o.robot.position()),
                f.v(o.robot.velocity())
            );
        }
    }
    out
}

/// The guidance as the prompts' T_G text. Its version is left out: it tells a model nothing, and a
/// prompt that stays the same across a change that did not touch these fields stays cached.
pub fn encode_guidance(guidance: &Guidance, decimals: usize) -> String {
    let f = Fmt(decimals);
    let task = match guidance.task {
        Task::P2p => "point to point: reach the goal",
        Task::Hf => "human following: reach the user, then stay behind them",
    };
    let goal = guidance.goal.map_or("none".to_string(), |g| f.v(g.vec()));
    let user = guidance.user_id.map_or("none".to_string(), |u| format!("h{u}"));
    let norm = match guidance.norm {
        crowdsim::Norm::PedestrianFirst => {
            "pedestrian_first (yield: do not advance toward a pedestrian close ahead; wait)"
        }
        crowdsim::Norm::RobotFirst => "robot_first (keep going, only avoid collisions and keep the distance)",
    };
    format!(
        "task: {task}\ngoal: {goal}\nuser: {user}\nsocial distance (gap): {} m\nspeed limit: {} m/s\nnorm: {norm}\nfollow distance: {} m (band ±{} m)\n",
        f.n(guidance.social_distance_m),
        f.n(guidance.max_speed),
        f.n(guidance.follow_distance_m),
        f.n(task::FOLLOW_BAND_HALF_WIDTH),
    )
}

fn human_line(f: &Fmt, h: &HumanState, robot: Vec2, robot_radius: f64, terse: bool) -> String {
    let rel = h.position() - robot;
    let dist = rel.norm();
    if terse {
        return format!(
            "h{} rel={} v={} gap={}",
            h.id,
            f.v(rel),
            f.v(h.velocity()),
            f.n(dist - h.radius - robot_radius)
        );
    }
    format!(
        "h{} rel={} v={} dist={} gap={}",
        h.id,
        f.v(rel),
        f.v(h.velocity()),
        f.n(dist),
        f.n(dist - h.radius - robot_radius)
    )
}

/// Fixed-decimal formatting with negative zero folded into zero.
struct Fmt(usize);

impl Fmt {
    fn n(&self, x: f64) -> String {
        let s = format!("{:.*}", self.0, x);
        if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
            s[1..].to_string()
        } else {
            s
        }
    }

    fn v(&self, v: Vec2) -> String {
        format!("({},{})", self.n(v.x), self.n(v.y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crowdsim::{Point, RobotState};

    fn human(id: u32, px: f64, py: f64) -> HumanState {
        HumanState { id, px, py, vx: 0.0, vy: -0.5, radius: 0.3 }
    }

    fn scene() -> Observation {
        Observation {
            t: 1.0,
            robot: RobotState { px: 0.0, py: 0.0, vx: -0.0001, vy: 0.5, radius: 0.3, theta: None },
            humans: (0..9).map(|i| human(i, 1.0 + i as f64, 0.0)).rev().collect(),
            user_id: Some(8),
        }
    }

    #[test]
    fn pedestrians_are_sorted_nearest_first_and_capped() {
        let mut g = Guidance::default_for(Task::P2p);
        g.goal = Some(Point::new(4.0, 3.0));
        let text = encode(&[scene()], &g, &S2tConfig::default());
        assert!(text.contains("pedestrians 6 of 8 (nearest first):"), "{text}");
        let order: Vec<usize> = (0..6).map(|i| text.find(&format!("  h{i} ")).unwrap()).collect();
        assert!(order.windows(2).all(|w| w[0] < w[1]), "{text}");
        assert!(!text.contains("  h6 "), "{text}");
        assert!(text.contains("user h8 rel=(9.00,0.00)"), "{text}");
        assert!(text.contains("target (goal) p=(4.00,3.00) rel=(4.00,3.00) dist=5.00"), "{text}");
    }

    #[test]
    fn numbers_have_fixed_decimals_and_no_negative_zero() {
        let g = Guidance::default_for(Task::P2p);
        let text = encode(&[scene()], &g, &S2tConfig::default());
        assert!(text.starts_with("t=1.00s robot p=(0.00,0.00) v=(0.00,0.50) speed=0.50 r=0.30\n"), "{text}");
        assert!(text.contains("target none (no goal set)"));
    }

    #[test]
    fn the_compact_form_keeps_what_the_question_needs_and_nothing_else() {
        let mut g = Guidance::default_for(Task::P2p);
        g.goal = Some(Point::new(4.0, 3.0));
        let text = encode(&[scene()], &g, &S2tConfig::compact());
        // Point to point: the user is one of the pedestrians (here the farthest, so not listed).
        assert_eq!(
            text,
            "robot v=(0.0,0.5)\ntarget (goal) rel=(4.0,3.0) dist=5.0\n\
             pedestrians 2 of 9:\n  h0 rel=(1.0,0.0) v=(0.0,-0.5) gap=0.4\n  h1 rel=(2.0,0.0) v=(0.0,-0.5) gap=1.4\n"
        );
        // Human following: the target depends on the user, who has a line of their own.
        let text = encode(&[scene()], &Guidance::default_for(Task::Hf), &S2tConfig::compact());
        assert!(text.contains("\nuser h8 rel=(9.0,0.0) v=(0.0,-0.5) gap=8.4\npedestrians 2 of 8:\n"), "{text}");
    }

    #[test]
    fn the_same_scene_gives_the_same_text_and_history_is_listed() {
        let g = Guidance::default_for(Task::Hf);
        let mut earlier = scene();
        earlier.t = 0.75;
        let history = [earlier, scene()];
        let a = encode(&history, &g, &S2tConfig::default());
        assert_eq!(a, encode(&history, &g, &S2tConfig::default()));
        assert!(a.contains("recent robot states (oldest first):\n  t=0.75s"), "{a}");
        assert!(a.contains("target (follow point)"), "{a}");
    }
}
