//! SVG rendering of a finished episode: the robot's and every human's trajectory, the user, the goal,
//! obstacles, and where the robot was when the feedback fired. Pure string building; the caller
//! writes the file.

use std::fmt::Write as _;

use crate::env::{AgentKind, Env};
use crate::geometry::Vec2;

const SCALE: f64 = 40.0; // pixels per metre

/// The episode as a standalone SVG document.
pub fn svg(env: &Env) -> String {
    let half = env.arena_half_width() + 1.5;
    let size = 2.0 * half * SCALE;
    // World y points up; SVG y points down.
    let px = |p: Vec2| ((p.x + half) * SCALE, (half - p.y) * SCALE);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{size:.0}" height="{size:.0}" viewBox="0 0 {size:.0} {size:.0}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#ffffff"/>"##);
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
        let user = env.agent_kind(i) == AgentKind::User;
        let color = if user { "#1f5fd6" } else { "#2ca02c" };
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
    polyline(&mut s, &robot, "#d62728", 2.5);
    if let Some(last) = robot.last() {
        let (x, y) = px(*last);
        let _ = writeln!(s, r##"<circle cx="{x:.1}" cy="{y:.1}" r="{:.1}" fill="#d62728"/>"##, 0.3 * SCALE);
    }
    let star = |s: &mut String, p: Vec2, color: &str, label: &str| {
        let (x, y) = px(p);
        let _ = writeln!(
            s,
            r#"<text x="{x:.1}" y="{y:.1}" fill="{color}" font-size="20" text-anchor="middle" dominant-baseline="middle">★</text>"#
        );
        let _ = writeln!(s, r#"<text x="{:.1}" y="{:.1}" fill="{color}">{label}</text>"#, x + 10.0, y - 10.0);
    };
    if let Some(goal) = env.truth().goal_vec() {
        star(&mut s, goal, "#d62728", "goal");
    }
    if env.task() == crate::guidance::Task::Hf
        && let Some(dest) = env.user_destination()
    {
        star(&mut s, dest, "#1f5fd6", "user destination");
    }
    if let Some(fb) = env.feedback()
        && let Some(frame) = frames.get(fb.step)
    {
        let (x, y) = px(frame.robot.position);
        let _ = writeln!(
            s,
            r##"<circle cx="{x:.1}" cy="{y:.1}" r="8" fill="none" stroke="#ff7f0e" stroke-width="3"/>"##
        );
        let _ = writeln!(
            s,
            r##"<text x="{:.1}" y="{:.1}" fill="#ff7f0e">feedback: {}</text>"##,
            x + 10.0,
            y + 4.0,
            xml_escape(&fb.text)
        );
    }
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
    s.push_str("</svg>\n");
    s
}

fn xml_escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}
