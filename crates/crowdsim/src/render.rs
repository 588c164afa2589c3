//! SVG rendering of a finished episode: `svg`, the still picture (the robot's and every human's
//! trajectory, the user, the goal, obstacles, and where the robot was when the feedback fired), and
//! `animated_svg`, the replay that plays it in real time (`animated`). Pure string building; the
//! caller writes the file.

use std::fmt::Write as _;

use crate::env::{AgentKind, Env};
use crate::geometry::Vec2;

mod animated;

pub use animated::{END_PAUSE_S, animated_svg};

const SCALE: f64 = 40.0; // pixels per metre

/// The square the episode is drawn in: the arena plus a margin, world y up, SVG y down.
struct Canvas {
    half: f64,
    size: f64,
}

impl Canvas {
    fn new(env: &Env) -> Self {
        let half = env.arena_half_width() + 1.5;
        Self { half, size: 2.0 * half * SCALE }
    }

    /// A world point in pixels.
    fn px(&self, p: Vec2) -> (f64, f64) {
        ((p.x + self.half) * SCALE, (self.half - p.y) * SCALE)
    }

    fn open(&self, s: &mut String) {
        let size = self.size;
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{size:.0}" height="{size:.0}" viewBox="0 0 {size:.0} {size:.0}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#ffffff"/>"##);
    }
}

/// The episode as a standalone SVG document.
pub fn svg(env: &Env) -> String {
    let canvas = Canvas::new(env);
    let px = |p: Vec2| canvas.px(p);
    let mut s = String::new();
    canvas.open(&mut s);
    for poly in env.obstacle_polygons() {
        let pts: Vec<String> = poly.iter().map(|&v| px(v)).map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
        let _ = writeln!(s, r##"<polygon points="{}" fill="#999999"/>"##, pts.join(" "));
    }
    let frames = env.frames();
    let polyline = |s: &mut String, points: &[Vec2], color: &str, width: f64| {
        let pts: Vec<String> = points.iter().map(|&p| px(p)).map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
        let _ = writeln!(
            s,
            r#"<polyline points="{}" fill="none" stroke="{color}" stroke-width="{width}" stroke-opacity="0.8"/>"#,
            pts.join(" ")
        );
    };
    let n_humans = frames.first().map(|f| f.humans.len()).unwrap_or(0);
    for i in 0..n_humans {
        let color = human_color(env.agent_kind(i));
        let user = env.agent_kind(i) == AgentKind::User;
        let path: Vec<Vec2> = frames.iter().map(|f| f.humans[i].position).collect();
        polyline(&mut s, &path, color, if user { 2.0 } else { 1.0 });
        if let Some(last) = path.last() {
            let (x, y) = px(*last);
            let r = 0.3 * SCALE;
            let _ = writeln!(
                s,
                r#"<circle cx="{x:.1}" cy="{y:.1}" r="{r:.1}" fill="{color}" fill-opacity="0.5"/>"#
            );
        }
    }
    let robot: Vec<Vec2> = frames.iter().map(|f| f.robot.position).collect();
    polyline(&mut s, &robot, ROBOT_COLOR, 2.5);
    if let Some(last) = robot.last() {
        let (x, y) = px(*last);
        let _ =
            writeln!(s, r#"<circle cx="{x:.1}" cy="{y:.1}" r="{:.1}" fill="{ROBOT_COLOR}"/>"#, 0.3 * SCALE);
    }
    if let Some(goal) = env.truth().goal_vec() {
        star(&mut s, px(goal), ROBOT_COLOR, "goal");
    }
    if let Some(dest) = user_destination(env) {
        star(&mut s, px(dest), USER_COLOR, "user destination");
    }
    if let Some(fb) = env.feedback()
        && let Some(frame) = frames.get(fb.step)
    {
        let (x, y) = px(frame.robot.position);
        let _ = writeln!(
            s,
            r#"<circle cx="{x:.1}" cy="{y:.1}" r="8" fill="none" stroke="{FEEDBACK_COLOR}" stroke-width="3"/>"#
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" fill="{FEEDBACK_COLOR}">feedback: {}</text>"#,
            x + 10.0,
            y + 4.0,
            xml_escape(&fb.text)
        );
    }
    header(&mut s, env);
    s.push_str("</svg>\n");
    s
}

const ROBOT_COLOR: &str = "#d62728";
const USER_COLOR: &str = "#1f5fd6";
const HUMAN_COLOR: &str = "#2ca02c";
const FEEDBACK_COLOR: &str = "#ff7f0e";

fn human_color(kind: AgentKind) -> &'static str {
    if kind == AgentKind::User { USER_COLOR } else { HUMAN_COLOR }
}

/// HF: where the user is heading (the episode ends when they arrive).
fn user_destination(env: &Env) -> Option<Vec2> {
    (env.task() == crate::guidance::Task::Hf).then(|| env.user_destination()).flatten()
}

/// A labelled star at a pixel position (the goal, the user's destination).
fn star(s: &mut String, (x, y): (f64, f64), color: &str, label: &str) {
    let _ = writeln!(
        s,
        r#"<text x="{x:.1}" y="{y:.1}" fill="{color}" font-size="20" text-anchor="middle" dominant-baseline="middle">★</text>"#
    );
    let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}" fill="{color}">{label}</text>"#, x + 10.0, y - 10.0);
}

/// The two lines at the top: seed, task, outcome, time and social score; the request.
fn header(s: &mut String, env: &Env) {
    let m = env.metrics();
    let _ = writeln!(
        s,
        r#"<text x="8" y="16">seed {} · {} · {:?} · t {:.1} s · SS {:.1}</text>"#,
        env.seed(),
        env.task(),
        m.outcome,
        m.time_s,
        m.ss
    );
    let _ = writeln!(s, r#"<text x="8" y="32">request: {}</text>"#, xml_escape(&m.request));
}

fn xml_escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}
