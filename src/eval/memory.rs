//! The memory of a simulated episode: the rows the server would have stored had a robot driven the
//! same episode over it (a step per tick, a feedback row per sentence, a guidance version per
//! change), so `salm eval --record` writes its recordings with the server's writer
//! (`crate::recording`). The harness has no wall clock worth keeping, so storage times are the
//! episode clock in milliseconds: a sentence is stored at the tick whose step first decided under
//! it, and is stamped with that step's `t` in the recording, as the server's would be.

use crowdsim::env::Env;

use super::Tick;
use crate::control::Method;
use crate::memory::{Channel, FeedbackRow, GuidanceVersionRow, StepRow};
use crate::recording::EpisodeMemory;

/// Collects one episode's rows tick by tick.
pub struct Recorder {
    parser: String,
    guidance_versions: Vec<GuidanceVersionRow>,
    feedback: Vec<FeedbackRow>,
    steps: Vec<StepRow>,
}

impl Recorder {
    /// Before the episode's first tick: version 1 is the guidance the method starts with.
    /// `parser` names the guidance parser, as the server stores it with each sentence.
    pub fn new(env: &Env, parser: &str) -> Recorder {
        let first = super::initial_guidance(env);
        Recorder {
            parser: parser.to_string(),
            guidance_versions: vec![GuidanceVersionRow {
                version: first.version,
                guidance: first,
                feedback_id: None,
                created_at_ms: 0,
            }],
            feedback: Vec::new(),
            steps: Vec::new(),
        }
    }

    pub fn tick(&mut self, tick: &Tick<'_>) {
        let at_ms = (tick.observation.t * 1000.0).round() as i64;
        for heard in tick.heard {
            let a = &heard.applied;
            // Ids as the database gives them: from 1, in order.
            let id = self.feedback.len() as i64 + 1;
            self.feedback.push(FeedbackRow {
                id,
                // A deployed robot relays what its user says over its socket.
                channel: Channel::Ws,
                text: heard.text.clone(),
                parser: a.stored_parser(&self.parser),
                understood: a.understood.clone(),
                changed: a.changed.clone(),
                clamped: a.clamped.clone(),
                guidance_version: a.next.version,
                error: a.error.clone(),
                received_at_ms: at_ms,
            });
            if !a.changed.is_empty() {
                self.guidance_versions.push(GuidanceVersionRow {
                    version: a.next.version,
                    guidance: a.next.clone(),
                    feedback_id: Some(id),
                    created_at_ms: at_ms,
                });
            }
        }
        let d = tick.decision;
        let twist = d.twist(tick.observation.robot.theta);
        self.steps.push(StepRow {
            seq: self.steps.len() as u64,
            t: tick.observation.t,
            observation: tick.observation.clone(),
            guidance_version: tick.guidance.version,
            sources: d.sources.clone(),
            vx: d.velocity.x,
            vy: d.velocity.y,
            linear_x: Some(twist.linear_x),
            linear_y: Some(twist.linear_y),
            angular_z: Some(twist.angular_z),
            safety: d.safety,
            latency_us: tick.decided_in.as_micros() as u64,
            created_at_ms: at_ms,
        });
    }

    /// The episode's memory, named `<method>_<task>_seed<seed>` like its other files.
    pub fn finish(self, env: &Env, method: Method) -> EpisodeMemory {
        EpisodeMemory {
            id: format!("{}_{}_seed{}", method, env.task(), env.seed()),
            task: env.task(),
            method: method.name().to_string(),
            landmarks: env.landmarks().clone(),
            guidance_versions: self.guidance_versions,
            feedback: self.feedback,
            steps: self.steps,
        }
    }
}
