//! The animated replay of a finished episode: one standalone SVG that plays it in real time, one
//! recorded frame per time step, and loops with a pause on the last frame. SMIL only (`animate`,
//! `animateTransform`, `set`), so a browser shows it as a file or an `<img>` with no script and no
//! player.
//!
//! Drawn: the obstacles, every agent's trail (static and faint), the robot, the user (blue) and the
//! pedestrians moving, the goal, the ring of the social distance in force around the robot (its
//! radius changes when the guidance does), the feedback sentence and the guidance change from the
//! time the feedback fires, and a time counter. Everything comes from the env's frames and ground
//! truth; what the method believed is not drawn.
//!
//! Size: coordinates are metres rounded to 0.01 m, one `values` list per agent, so a 50 s episode
//! with a dozen agents is some tens of kilobytes.

use std::fmt::Write as _;

use super::{
    Canvas, FEEDBACK_COLOR, ROBOT_COLOR, SCALE, USER_COLOR, header, human_color, star, user_destination,
    xml_escape,
};
use crate::env::{AgentKind, Env, Frame};
use crate::guidance::{Field, Guidance, Point};
use crate::metrics::FeedbackRecord;

/// How long the last frame stays before the replay starts again (seconds): long enough to read the
/// outcome.
pub const END_PAUSE_S: f64 = 2.0;

/// The id of the loop's clock: every animation begins on `clock.begin`, and the clock restarts
/// itself when it ends, so the whole replay loops as one.
const CLOCK: &str = "clock";

/// The episode as a standalone animated SVG document.
pub fn animated_svg(env: &Env) -> String {
    let canvas = Canvas::new(env);
    let frames = env.frames();
    let timeline = Timeline::new(frames, env.time_step());
    let mut s = String::new();
    canvas.open(&mut s);
    let _ = writeln!(
        s,
        r#"<rect width="0" height="0"><animate id="{CLOCK}" attributeName="x" values="0;0" dur="{}s" begin="0s;{CLOCK}.end"/></rect>"#,
        secs(timeline.loop_s)
    );
    world(&mut s, env, &canvas, &timeline);
    goals(&mut s, env, &canvas, &timeline);
    header(&mut s, env);
    let _ = writeln!(
        s,
        r##"<text x="8" y="48" fill="#555555">red: the robot and its social-distance ring · blue: the user · green: pedestrians</text>"##
    );
    time_counter(&mut s, env, &canvas, &timeline);
    if let Some(fb) = env.feedback() {
        feedback_caption(&mut s, env, fb, &canvas, &timeline);
    }
    s.push_str("</svg>\n");
    s
}

/// When things happen in the document: the episode runs from 0 to `run_s`, then holds for the pause.
struct Timeline {
    run_s: f64,
    loop_s: f64,
}

impl Timeline {
    fn new(frames: &[Frame], time_step: f64) -> Self {
        // A one-frame episode still needs a positive duration.
        let run_s = frames.last().map(|f| f.t).unwrap_or(0.0).max(time_step);
        Self { run_s, loop_s: run_s + END_PAUSE_S }
    }

    /// The timing of an animation that plays over the episode and holds its last value.
    fn over_the_run(&self) -> String {
        format!(r#"dur="{}s" begin="{CLOCK}.begin" fill="freeze""#, secs(self.run_s))
    }

    /// A `set` that turns `visibility` to `to` from episode time `t` until the loop restarts.
    fn visibility_from(&self, t: f64, to: &str) -> String {
        format!(
            r#"<set attributeName="visibility" to="{to}" begin="{CLOCK}.begin+{}s" dur="{}s"/>"#,
            secs(t),
            secs(self.loop_s - t)
        )
    }
}

/// The arena in world coordinates (metres, y up): obstacles, trails, and the moving agents.
fn world(s: &mut String, env: &Env, canvas: &Canvas, timeline: &Timeline) {
    let shift = canvas.half * SCALE;
    let _ = writeln!(s, r#"<g transform="translate({shift:.1} {shift:.1}) scale({SCALE} -{SCALE})">"#);
    for poly in env.obstacle_polygons() {
        let pts: Vec<String> = poly.iter().map(|v| point(v.x, v.y)).collect();
        let _ = writeln!(s, r##"<polygon points="{}" fill="#999999"/>"##, pts.join(" "));
    }
    let frames = env.frames();
    let obs = env.observation();
    let n_humans = frames.first().map_or(0, |f| f.humans.len());
    let human_path = |i: usize| frames.iter().map(move |f| f.humans[i].position);
    for i in 0..n_humans {
        trail(s, human_path(i), human_color(env.agent_kind(i)), 0.03);
    }
    trail(s, frames.iter().map(|f| f.robot.position), ROBOT_COLOR, 0.05);
    for i in 0..n_humans {
        let kind = env.agent_kind(i);
        let label = (kind == AgentKind::User).then_some("user");
        let radius = obs.humans.get(i).map_or(0.3, |h| h.radius);
        let body = disc(radius, human_color(kind), label);
        agent(s, human_path(i), &body, timeline);
    }
    let robot_radius = obs.robot.radius;
    let ring = social_distance_ring(env, robot_radius, timeline);
    let body = format!("{ring}{}", disc(robot_radius, ROBOT_COLOR, Some("robot")));
    agent(s, frames.iter().map(|f| f.robot.position), &body, timeline);
    if let Some(fb) = env.feedback()
        && let Some(frame) = frames.get(fb.step)
    {
        let p = frame.robot.position;
        let _ = writeln!(
            s,
            r#"<circle cx="{}" cy="{}" r="0.2" fill="none" stroke="{FEEDBACK_COLOR}" stroke-width="0.07" visibility="hidden">{}</circle>"#,
            metres(p.x),
            metres(p.y),
            timeline.visibility_from(fb.t, "visible")
        );
    }
    s.push_str("</g>\n");
}

fn trail(s: &mut String, path: impl Iterator<Item = crate::geometry::Vec2>, color: &str, width: f64) {
    let pts: Vec<String> = path.map(|p| point(p.x, p.y)).collect();
    let _ = writeln!(
        s,
        r#"<polyline points="{}" fill="none" stroke="{color}" stroke-width="{width}" stroke-opacity="0.3"/>"#,
        pts.join(" ")
    );
}

/// An agent's body: a disc, and a label drawn upright in pixels beside it.
fn disc(radius: f64, color: &str, label: Option<&str>) -> String {
    let mut body = format!(r#"<circle r="{}" fill="{color}" fill-opacity="0.85"/>"#, metres(radius));
    if let Some(label) = label {
        let _ = write!(
            body,
            r#"<text x="{:.0}" y="{:.0}" transform="scale({k} -{k})" fill="{color}">{label}</text>"#,
            radius * SCALE + 3.0,
            -radius * SCALE,
            k = 1.0 / SCALE
        );
    }
    body
}

/// A group that moves `body` along `path`, one value per frame, evenly spaced in time as the frames
/// are.
fn agent(s: &mut String, path: impl Iterator<Item = crate::geometry::Vec2>, body: &str, timeline: &Timeline) {
    let values: Vec<String> = path.map(|p| point(p.x, p.y)).collect();
    let first = values.first().cloned().unwrap_or_else(|| "0,0".into());
    let _ = writeln!(
        s,
        r#"<g transform="translate({first})"><animateTransform attributeName="transform" type="translate" values="{}" {}/>{body}</g>"#,
        values.join(";"),
        timeline.over_the_run()
    );
}

/// The ring at the robot's radius plus the social distance in force, its radius stepping (discrete
/// `keyTimes`) at each frame the distance changes.
fn social_distance_ring(env: &Env, robot_radius: f64, timeline: &Timeline) -> String {
    let mut steps: Vec<(f64, f64)> = Vec::new();
    for (i, frame) in env.frames().iter().enumerate() {
        let r = robot_radius + social_distance_at(env, i);
        if steps.last().is_none_or(|&(_, last)| (last - r).abs() > 1e-9) {
            steps.push((frame.t, r));
        }
    }
    let first = steps.first().map_or(robot_radius, |&(_, r)| r);
    let values: Vec<String> = steps.iter().map(|&(_, r)| metres(r)).collect();
    let key_times: Vec<String> = steps.iter().map(|&(t, _)| trimmed(t / timeline.run_s, 4)).collect();
    format!(
        r#"<circle r="{}" fill="{ROBOT_COLOR}" fill-opacity="0.06" stroke="{ROBOT_COLOR}" stroke-width="0.03" stroke-dasharray="0.12 0.08"><animate attributeName="r" values="{}" keyTimes="{}" calcMode="discrete" {}/></circle>"#,
        metres(first),
        values.join(";"),
        key_times.join(";"),
        timeline.over_the_run()
    )
}

/// The social distance the env held at frame `i`. Record `i` (the step from frame `i` to `i + 1`)
/// is judged under it, so a feedback that fires on a step counts from the frame that step ends on;
/// the last frame has no record and holds the final truth.
fn social_distance_at(env: &Env, i: usize) -> f64 {
    env.records().get(i).map_or(env.truth().social_distance_m, |r| r.social_distance_m)
}

/// P2P: the goal, the old one until a feedback moves it and the new one from then. HF: the user's
/// destination.
fn goals(s: &mut String, env: &Env, canvas: &Canvas, timeline: &Timeline) {
    let before = env.request().truth.goal_vec();
    let after = env.truth().goal_vec();
    match (env.feedback(), before, after) {
        (Some(fb), Some(old), Some(new)) if old != new => {
            let _ = writeln!(s, "<g>{}", timeline.visibility_from(fb.t, "hidden"));
            star(s, canvas.px(old), ROBOT_COLOR, "goal");
            let _ =
                writeln!(s, r#"</g><g visibility="hidden">{}"#, timeline.visibility_from(fb.t, "visible"));
            star(s, canvas.px(new), ROBOT_COLOR, "new goal");
            s.push_str("</g>\n");
        }
        (_, _, Some(goal)) => star(s, canvas.px(goal), ROBOT_COLOR, "goal"),
        _ => {}
    }
    if let Some(dest) = user_destination(env) {
        star(s, canvas.px(dest), USER_COLOR, "user destination");
    }
}

/// "t 12 s" in the top right corner, a whole second at a time, then the final time and outcome
/// through the pause.
fn time_counter(s: &mut String, env: &Env, canvas: &Canvas, timeline: &Timeline) {
    let x = canvas.size - 8.0;
    let text = |s: &mut String, label: &str, begin: f64, dur: f64| {
        let _ = writeln!(
            s,
            r#"<text x="{x:.0}" y="16" text-anchor="end" visibility="hidden">{label}<set attributeName="visibility" to="visible" begin="{CLOCK}.begin+{}s" dur="{}s"/></text>"#,
            secs(begin),
            secs(dur)
        );
    };
    let run = timeline.run_s;
    let mut k = 0.0;
    while k < run {
        text(s, &format!("t {k:.0} s"), k, (run - k).min(1.0));
        k += 1.0;
    }
    let outcome = env.outcome().map(|o| format!(" · {o:?}")).unwrap_or_default();
    text(s, &format!("t {run:.2} s{outcome}"), run, END_PAUSE_S);
}

/// The feedback sentence and what it changed, at the bottom, from the time it fires.
fn feedback_caption(s: &mut String, env: &Env, fb: &FeedbackRecord, canvas: &Canvas, timeline: &Timeline) {
    let change = describe_change(&env.request().truth, env.truth(), &fb.changed);
    let _ = writeln!(
        s,
        r#"<g visibility="hidden" fill="{FEEDBACK_COLOR}">{}<text x="8" y="{:.0}" font-size="15" font-weight="bold">feedback at {} s: “{}”</text><text x="8" y="{:.0}" font-size="14">guidance: {}</text></g>"#,
        timeline.visibility_from(fb.t, "visible"),
        canvas.size - 30.0,
        trimmed(fb.t, 2),
        xml_escape(&fb.text),
        canvas.size - 10.0,
        xml_escape(&change)
    );
}

/// "social distance 0.4 → 1.5 m, speed limit 1 → 0.5 m/s": the fields a feedback changed, old to
/// new.
fn describe_change(before: &Guidance, after: &Guidance, changed: &[Field]) -> String {
    let goal = |g: Option<Point>| g.map_or("none".into(), |p| format!("({:.1}, {:.1})", p.x, p.y));
    let user = |u: Option<u32>| u.map_or("none".into(), |u| u.to_string());
    let parts: Vec<String> = changed
        .iter()
        .map(|field| match field {
            Field::Task => format!("task {} → {}", before.task, after.task),
            Field::Goal => format!("goal {} → {}", goal(before.goal), goal(after.goal)),
            Field::UserId => format!("user {} → {}", user(before.user_id), user(after.user_id)),
            Field::SocialDistanceM => format!(
                "social distance {} → {} m",
                metres(before.social_distance_m),
                metres(after.social_distance_m)
            ),
            Field::MaxSpeed => {
                format!("speed limit {} → {} m/s", metres(before.max_speed), metres(after.max_speed))
            }
            Field::Norm => format!(
                "norm {} → {}",
                before.norm.to_string().replace('_', " "),
                after.norm.to_string().replace('_', " ")
            ),
            Field::FollowDistanceM => format!(
                "follow distance {} → {} m",
                metres(before.follow_distance_m),
                metres(after.follow_distance_m)
            ),
        })
        .collect();
    if parts.is_empty() { "unchanged".into() } else { parts.join(", ") }
}

/// `v` with at most `digits` decimals, trailing zeros dropped ("1.50" -> "1.5", "-0.00" -> "0").
fn trimmed(v: f64, digits: usize) -> String {
    let s = format!("{v:.digits$}");
    let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.') } else { &s };
    if s == "-0" { "0".into() } else { s.to_string() }
}

/// A length in metres, to the centimetre.
fn metres(v: f64) -> String {
    trimmed(v, 2)
}

/// A world point as SVG writes one: "x,y".
fn point(x: f64, y: f64) -> String {
    format!("{},{}", metres(x), metres(y))
}

/// A document time in seconds, to the millisecond.
fn secs(t: f64) -> String {
    trimmed(t, 3)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Task;
    use crate::baselines;
    use crate::scenario::Scenario;

    /// An episode of the default scene driven by ORCA with the ground truth, every feedback planned.
    fn episode(task: Task, seed: u64, feedback: bool) -> Env {
        let mut scenario = Scenario::default_circle();
        scenario.language.feedback_probability = if feedback { 1.0 } else { 0.0 };
        let mut env = Env::new(&scenario, task, seed).unwrap();
        let mut policy = baselines::by_name("orca", env.time_step()).unwrap();
        loop {
            let obs = env.observation();
            env.take_utterances();
            let g: Guidance = env.truth().clone();
            if env.step(policy.act(&obs, &g)).done.is_some() {
                return env;
            }
        }
    }

    /// The first seed whose feedback changes the social distance.
    fn distance_feedback_episode() -> Env {
        (0..200)
            .map(|seed| episode(Task::P2p, seed, true))
            .find(|env| env.feedback().is_some_and(|fb| fb.changed.contains(&Field::SocialDistanceM)))
            .expect("some feedback in 200 seeds changes the social distance")
    }

    fn begin_offset(set: roxmltree::Node) -> f64 {
        let begin = set.attribute("begin").unwrap();
        begin.strip_prefix("clock.begin+").unwrap().strip_suffix('s').unwrap().parse().unwrap()
    }

    #[test]
    fn the_replay_is_well_formed_and_moves_every_agent_once_per_frame() {
        for task in [Task::P2p, Task::Hf] {
            let env = episode(task, 3, true);
            let svg = animated_svg(&env);
            let doc = roxmltree::Document::parse(&svg).unwrap();
            let moves: Vec<_> = doc.descendants().filter(|n| n.has_tag_name("animateTransform")).collect();
            let agents = env.observation().humans.len() + 1;
            assert_eq!(moves.len(), agents, "{task}: one animated element per agent");
            for m in moves {
                assert_eq!(m.attribute("values").unwrap().split(';').count(), env.frames().len());
                assert_eq!(m.attribute("begin"), Some("clock.begin"));
            }
        }
    }

    #[test]
    fn the_feedback_caption_appears_when_the_feedback_fires() {
        let env = distance_feedback_episode();
        let fb = env.feedback().unwrap();
        let svg = animated_svg(&env);
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let sentence = doc
            .descendants()
            .find(|n| n.has_tag_name("text") && n.text().is_some_and(|t| t.contains(&fb.text)))
            .expect("the sentence is in the document");
        let caption = sentence.parent().unwrap();
        assert_eq!(caption.attribute("visibility"), Some("hidden"));
        let set = caption.children().find(|n| n.has_tag_name("set")).unwrap();
        assert_eq!(set.attribute("to"), Some("visible"));
        assert!(
            (begin_offset(set) - fb.t).abs() < 1e-3,
            "shown at {} s, fired at {} s",
            begin_offset(set),
            fb.t
        );
        let change = caption.descendants().filter_map(|n| n.text()).collect::<String>();
        let (before, after) = (env.request().truth.social_distance_m, env.truth().social_distance_m);
        let expected = format!("social distance {} → {} m", metres(before), metres(after));
        assert!(change.contains(&expected), "{change} names {expected}");
    }

    #[test]
    fn the_ring_changes_radius_when_the_social_distance_changes() {
        let env = distance_feedback_episode();
        let fb = env.feedback().unwrap();
        let robot = env.observation().robot.radius;
        let svg = animated_svg(&env);
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let ring = doc
            .descendants()
            .find(|n| n.has_tag_name("animate") && n.attribute("attributeName") == Some("r"))
            .unwrap();
        let values: Vec<f64> =
            ring.attribute("values").unwrap().split(';').map(|v| v.parse().unwrap()).collect();
        let key_times: Vec<f64> =
            ring.attribute("keyTimes").unwrap().split(';').map(|v| v.parse().unwrap()).collect();
        let before = robot + env.request().truth.social_distance_m;
        let after = robot + env.truth().social_distance_m;
        assert_eq!(values.len(), 2);
        assert!((values[0] - before).abs() < 0.006 && (values[1] - after).abs() < 0.006, "{values:?}");
        let run = env.frames().last().unwrap().t;
        assert_eq!(key_times[0], 0.0);
        assert!(
            (key_times[1] * run - fb.t).abs() < 1e-3 * run,
            "changes at {} s, fired at {} s",
            key_times[1] * run,
            fb.t
        );
    }

    #[test]
    fn without_feedback_the_ring_keeps_its_radius_and_no_caption_shows() {
        let env = episode(Task::Hf, 5, false);
        assert!(env.feedback().is_none());
        let svg = animated_svg(&env);
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let ring = doc.descendants().find(|n| n.attribute("attributeName") == Some("r")).unwrap();
        assert_eq!(ring.attribute("values").unwrap().split(';').count(), 1);
        assert!(!svg.contains("feedback at"));
    }

    #[test]
    fn the_loop_restarts_itself_after_the_pause() {
        let env = episode(Task::P2p, 1, false);
        let svg = animated_svg(&env);
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let clock = doc.descendants().find(|n| n.attribute("id") == Some(CLOCK)).unwrap();
        assert_eq!(clock.attribute("begin"), Some("0s;clock.end"));
        let dur: f64 = clock.attribute("dur").unwrap().trim_end_matches('s').parse().unwrap();
        assert!((dur - env.frames().last().unwrap().t - END_PAUSE_S).abs() < 1e-3);
    }

    #[test]
    fn a_change_is_said_old_to_new() {
        let before = Guidance::default_for(Task::P2p);
        let mut after = before.clone();
        after.social_distance_m = 1.5;
        after.max_speed = 0.5;
        let said = describe_change(&before, &after, &[Field::SocialDistanceM, Field::MaxSpeed]);
        assert_eq!(said, "social distance 0.4 → 1.5 m, speed limit 1 → 0.5 m/s");
        assert_eq!(describe_change(&before, &before, &[]), "unchanged");
        assert_eq!(trimmed(-0.001, 2), "0");
        assert_eq!(trimmed(12.0, 3), "12");
    }
}
