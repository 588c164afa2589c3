//! The paper's Table 1, reproduced: every method on P2P and HF with the same seeds, SR and SS per
//! task and their average, the extended metrics beside them, and the paper's own figures for
//! reference. Rendering to JSON, Markdown and an SVG bar chart lives here too; running the episodes
//! is `super::evaluate`'s job.

use std::fmt::Write as _;

use serde::Serialize;

use super::EvalReport;
use crate::control::Method;
use crowdsim::metrics::{self, Aggregate};

/// The paper's rows in its order, with its figures (SR and SS, P2P / HF / average; Table 1 of the
/// SALM paper, 50 cases, 10 humans + 1 user).
pub const PAPER: &[PaperRow] = &[
    PaperRow { method: Method::Orca, label: "ORCA", sr: [42.0, 20.0, 31.0], ss: [35.0, 24.0, 30.0] },
    PaperRow { method: Method::Cadrl, label: "CADRL", sr: [64.0, 52.0, 58.0], ss: [58.0, 55.0, 57.0] },
    PaperRow { method: Method::Srnn, label: "SRNN", sr: [82.0, 68.0, 75.0], ss: [55.0, 53.0, 54.0] },
    PaperRow { method: Method::Navistar, label: "NaviSTAR", sr: [84.0, 64.0, 74.0], ss: [70.0, 65.0, 68.0] },
    PaperRow { method: Method::SaRlnm, label: "SA-RLNM", sr: [84.0, 66.0, 75.0], ss: [83.0, 65.0, 74.0] },
    PaperRow { method: Method::SaLnm, label: "SA-LNM", sr: [54.0, 70.0, 62.0], ss: [48.0, 58.0, 53.0] },
    PaperRow { method: Method::SaLfm, label: "SA-LFM", sr: [64.0, 62.0, 63.0], ss: [60.0, 57.0, 59.0] },
    PaperRow { method: Method::Salm, label: "SALM", sr: [90.0, 82.0, 86.0], ss: [85.0, 78.0, 82.0] },
];

#[derive(Debug, Clone, Copy, Serialize)]
pub struct PaperRow {
    pub method: Method,
    pub label: &'static str,
    /// Success rate in percent: P2P, HF, average.
    pub sr: [f64; 3],
    pub ss: [f64; 3],
}

/// A task's figures in a row: the aggregate as `salm eval` writes it.
#[derive(Debug, Clone, Serialize)]
pub struct TaskCell {
    #[serde(flatten)]
    pub aggregate: Aggregate,
}

/// The P2P/HF average of a row, with 95 % intervals: Wilson's on the pooled episodes for SR (both
/// tasks have the same count), a bootstrap of the two tasks' mean for SS.
#[derive(Debug, Clone, Serialize)]
pub struct Average {
    pub sr: f64,
    pub ss: f64,
    pub sr_ci: [f64; 2],
    pub ss_ci: [f64; 2],
}

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub method: Method,
    pub p2p: TaskCell,
    pub hf: TaskCell,
    pub avg: Average,
    /// The paper's figures for this method, when it reports one.
    pub paper: Option<PaperRow>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Table {
    /// The scenario's name (`navistar`, the paper's setting, unless `--scenario` said otherwise).
    pub scenario: String,
    pub episodes: usize,
    pub seed: u64,
    pub llm: String,
    pub mode: String,
    /// The robot's kinematics (absent: holonomic).
    #[serde(skip_serializing_if = "is_holonomic")]
    pub kinematics: crowdsim::Drive,
    pub rows: Vec<Row>,
    /// Paper rows this build cannot run (by name on the wire).
    pub not_run: Vec<Method>,
}

fn is_holonomic(kind: &crowdsim::Drive) -> bool {
    *kind == crowdsim::Drive::Holonomic
}

impl Row {
    pub fn new(p2p: &EvalReport, hf: &EvalReport) -> Self {
        let a = &p2p.aggregate;
        let b = &hf.aggregate;
        let successes = |r: &EvalReport| r.per_episode.iter().filter(|e| e.success).count();
        let scores = |r: &EvalReport| r.per_episode.iter().map(|e| e.ss).collect::<Vec<_>>();
        let sr_ci = metrics::wilson_interval(successes(p2p) + successes(hf), a.episodes + b.episodes);
        let ss_ci = metrics::bootstrap_mean_interval(&[&scores(p2p), &scores(hf)]);
        Row {
            method: p2p.method,
            avg: Average { sr: (a.sr + b.sr) / 2.0, ss: (a.ss + b.ss) / 2.0, sr_ci, ss_ci },
            p2p: TaskCell { aggregate: a.clone() },
            hf: TaskCell { aggregate: b.clone() },
            paper: PAPER.iter().find(|r| r.method == p2p.method).copied(),
        }
    }
}

fn label(method: Method) -> String {
    PAPER
        .iter()
        .find(|r| r.method == method)
        .map(|r| r.label.to_string())
        .unwrap_or_else(|| method.to_string())
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into())
}

impl Table {
    /// The Table 1 grid (ours, in percent like the paper, with the paper's figures in brackets) and
    /// the extended metrics.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Scenario: {}{}. Episodes per task: {}, seeds {}..{}, language backend: {}, mode: {}. Paper figures in brackets.\n",
            self.scenario,
            if is_holonomic(&self.kinematics) {
                String::new()
            } else {
                format!(", {} robot", self.kinematics)
            },
            self.episodes,
            self.seed,
            self.seed + self.episodes as u64 - 1,
            self.llm,
            self.mode
        );
        s.push_str(
            "| method | SR P2P | SR HF | SR avg | SS P2P | SS HF | SS avg |\n|---|---|---|---|---|---|---|\n",
        );
        let cell = |ours: f64, paper: Option<f64>| match paper {
            Some(p) => format!("{ours:.0} [{p:.0}]"),
            None => format!("{ours:.0}"),
        };
        for r in &self.rows {
            let p = r.paper;
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} |",
                label(r.method),
                cell(r.p2p.aggregate.sr * 100.0, p.map(|p| p.sr[0])),
                cell(r.hf.aggregate.sr * 100.0, p.map(|p| p.sr[1])),
                cell(r.avg.sr * 100.0, p.map(|p| p.sr[2])),
                cell(r.p2p.aggregate.ss, p.map(|p| p.ss[0])),
                cell(r.hf.aggregate.ss, p.map(|p| p.ss[1])),
                cell(r.avg.ss, p.map(|p| p.ss[2])),
            );
        }
        for method in &self.not_run {
            if let Some(p) = PAPER.iter().find(|r| r.method == *method) {
                let _ = writeln!(
                    s,
                    "| {} (not run) | [{:.0}] | [{:.0}] | [{:.0}] | [{:.0}] | [{:.0}] | [{:.0}] |",
                    p.label, p.sr[0], p.sr[1], p.sr[2], p.ss[0], p.ss[1], p.ss[2]
                );
            }
        }
        s.push_str("\n95 % intervals (SR: Wilson; SS: bootstrap), P2P / HF / average:\n\n");
        s.push_str(
            "| method | SR P2P | SR HF | SR avg | SS P2P | SS HF | SS avg |\n|---|---|---|---|---|---|---|\n",
        );
        let pct = |ci: [f64; 2]| format!("{:.1}–{:.1}", ci[0] * 100.0, ci[1] * 100.0);
        let raw = |ci: [f64; 2]| format!("{:.1}–{:.1}", ci[0], ci[1]);
        for r in &self.rows {
            let (a, b) = (&r.p2p.aggregate, &r.hf.aggregate);
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} |",
                label(r.method),
                pct(a.sr_ci),
                pct(b.sr_ci),
                pct(r.avg.sr_ci),
                raw(a.ss_ci),
                raw(b.ss_ci),
                raw(r.avg.ss_ci),
            );
        }
        s.push_str("\nExtended metrics (P2P / HF):\n\n");
        s.push_str("| method | collision | timeout | lost | time s | path m | intrusion | min sep m | compliance | after feedback | jerk |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
        for r in &self.rows {
            let (a, b) = (&r.p2p.aggregate, &r.hf.aggregate);
            let _ = writeln!(
                s,
                "| {} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} / {:.2} | {} / {} | {} / {} | {:.3} / {:.3} | {:.2} / {:.2} | {:.3} / {:.3} | {} / {} | {:.2} / {:.2} |",
                label(r.method),
                a.collision_rate,
                b.collision_rate,
                a.timeout_rate,
                b.timeout_rate,
                a.lost_rate,
                b.lost_rate,
                opt(a.mean_time_s),
                opt(b.mean_time_s),
                opt(a.path_length_m),
                opt(b.path_length_m),
                a.intrusion_ratio,
                b.intrusion_ratio,
                a.min_separation_m,
                b.min_separation_m,
                a.compliance,
                b.compliance,
                opt(a.compliance_after_feedback),
                opt(b.compliance_after_feedback),
                a.jerk,
                b.jerk,
            );
        }
        s
    }

    /// Grouped bars: average SR and SS per method, ours solid, the paper's hatched-light.
    pub fn svg(&self) -> String {
        let bar_w = 14.0;
        let group_w = 4.0 * bar_w + 24.0;
        let (left, top, plot_h) = (50.0, 30.0, 220.0);
        let width = (left + group_w * self.rows.len() as f64 + 20.0).max(560.0);
        let height = top + plot_h + 60.0;
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" font-family="sans-serif" font-size="11">"#
        );
        let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#ffffff"/>"##);
        let _ = writeln!(
            s,
            r##"<text x="{left}" y="16">Average over P2P and HF: SR (%) and SS, ours (solid) and the paper's (light)</text>"##
        );
        for tick in [0.0, 25.0, 50.0, 75.0, 100.0] {
            let y = top + plot_h * (1.0 - tick / 100.0);
            let _ = writeln!(
                s,
                r##"<line x1="{left}" x2="{:.0}" y1="{y:.1}" y2="{y:.1}" stroke="#dddddd"/><text x="{:.0}" y="{:.1}" text-anchor="end">{tick:.0}</text>"##,
                width - 10.0,
                left - 6.0,
                y + 4.0
            );
        }
        for (i, r) in self.rows.iter().enumerate() {
            let x0 = left + 12.0 + group_w * i as f64;
            let bars = [
                (r.avg.sr * 100.0, "#1f77b4"),
                (r.paper.map_or(f64::NAN, |p| p.sr[2]), "#aec7e8"),
                (r.avg.ss, "#d62728"),
                (r.paper.map_or(f64::NAN, |p| p.ss[2]), "#ff9896"),
            ];
            for (k, (v, color)) in bars.iter().enumerate() {
                if !v.is_finite() {
                    continue;
                }
                let h = plot_h * v.clamp(0.0, 100.0) / 100.0;
                let _ = writeln!(
                    s,
                    r#"<rect x="{:.1}" y="{:.1}" width="{bar_w}" height="{h:.1}" fill="{color}"/>"#,
                    x0 + bar_w * k as f64,
                    top + plot_h - h
                );
            }
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
                x0 + 2.0 * bar_w,
                top + plot_h + 16.0,
                label(r.method)
            );
        }
        let _ = writeln!(
            s,
            r##"<text x="{left}" y="{:.0}"><tspan fill="#1f77b4">■ SR</tspan>  <tspan fill="#aec7e8">■ SR (paper)</tspan>  <tspan fill="#d62728">■ SS</tspan>  <tspan fill="#ff9896">■ SS (paper)</tspan></text>"##,
            top + plot_h + 40.0
        );
        s.push_str("</svg>\n");
        s
    }
}
