//! The server's metrics, in one table: each one's name (a constant every `metrics::counter!`,
//! `gauge!` and `histogram!` call uses), its kind and what it counts. `describe` hands the table to
//! the installed recorder, so every metric on `/metrics` carries its `# HELP` line; a metric cannot
//! be named here without its description. docs/server.md's Metrics table lists the same
//! (`tests/it/metric_names.rs`).

use metrics::Unit;

/// What kind of metric a name is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Counter,
    Gauge,
    Histogram,
}

impl Kind {
    /// As Prometheus's `# TYPE` line (and docs/server.md) name it.
    pub const fn as_str(self) -> &'static str {
        match self {
            Kind::Counter => "counter",
            Kind::Gauge => "gauge",
            Kind::Histogram => "histogram",
        }
    }
}

/// One metric: its name, kind, unit (if the recorder is told one) and description.
#[derive(Debug, Clone, Copy)]
pub struct Metric {
    pub name: &'static str,
    pub kind: Kind,
    pub unit: Option<Unit>,
    pub help: &'static str,
}

/// Writes a constant per metric and `ALL`, the table, from one list.
macro_rules! metric_table {
    ($($constant:ident: $kind:ident $(($unit:expr))? = $name:literal, $help:literal;)+) => {
        $(
            #[doc = $help]
            pub const $constant: &str = $name;
        )+

        /// Every metric, described.
        pub const ALL: &[Metric] = &[
            $(Metric { name: $constant, kind: Kind::$kind, unit: metric_table!(@unit $($unit)?), help: $help },)+
        ];
    };
    (@unit) => { None };
    (@unit $unit:expr) => { Some($unit) };
}

metric_table! {
    EPISODES_ACTIVE: Gauge = "salm_episodes_active", "Episodes with a running actor";
    WS_CONNECTIONS: Gauge = "salm_ws_connections", "Open episode WebSockets";
    WATCH_CONNECTIONS: Gauge = "salm_watch_connections", "Open watch-stream viewers";
    WATCH_SKIPPED: Counter = "salm_watch_skipped_total",
        "Watch-stream events skipped by viewers that fell behind";
    WATCH_STALLED: Counter = "salm_watch_stalled_total",
        "Watch-stream viewers closed (1008) because a frame waited watch_send_timeout_ms to be taken";
    CONNECTIONS_REFUSED: Counter = "salm_connections_refused_total",
        "TCP connections closed at once: max_connections were open";
    EPISODES_DELETED: Counter = "salm_episodes_deleted_total", "Ended episodes deleted by retention";
    EPISODES_EXPIRED: Counter = "salm_episodes_expired_total",
        "Active episodes ended after episode_idle_s with no WebSocket open and no call";
    EPISODES_HANDED_OVER: Counter = "salm_episodes_handed_over_total",
        "Episodes another replica ran that it handed over to this one on request";
    EPISODES_MOVED: Counter = "salm_episodes_moved_total",
        "Episodes stopped here because another replica took them over, having seen this one's lease expired";
    LEASE_RENEWALS_FAILED: Counter = "salm_lease_renewals_failed_total",
        "Failed renewals of this replica's lease";
    OBSERVATIONS: Counter = "salm_observations_total", "Observations received";
    OBSERVATIONS_DROPPED: Counter = "salm_observations_dropped_total",
        "Observations replaced by a newer one before use";
    COMMANDS_DROPPED: Counter = "salm_commands_dropped_total",
        "Commands not sent because the client was not reading";
    COMMAND_LATENCY: Histogram(Unit::Seconds) = "salm_command_latency_seconds",
        "Observation received to command ready";
    FRAMES_REJECTED: Counter = "salm_frames_rejected_total", "WebSocket frames refused, by error code";
    WS_READS_PAUSED: Counter = "salm_ws_reads_paused_total",
        "Times a WebSocket was not read because it had used its ws_frames_per_s allowance";
    FEEDBACK: Counter = "salm_feedback_total", "Feedback sentences interpreted, by channel";
    ERRORS: Counter = "salm_errors_total", "Block failures, by role";
    LLM_FALLBACKS: Counter = "salm_llm_fallbacks_total",
        "Language calls that failed and fell back, by block and failure kind";
    LLM_RECORDS_DROPPED: Counter = "salm_llm_records_dropped_total", "LLM call records lost";
    HTTP_ERRORS: Counter = "salm_http_errors_total", "REST error responses, by code";
    STEPS_WRITTEN: Counter = "salm_steps_written_total", "Steps committed to memory";
    STEPS_DROPPED: Counter = "salm_steps_dropped_total", "Steps lost (writer queue full or write failed)";
    STEP_FLUSH_WAITS: Counter = "salm_step_flush_waits_total",
        "Commands held because a step older than step_flush_ms was not yet committed";
    STEP_FLUSH_WAIT: Histogram = "salm_step_flush_wait_seconds", "How long a command was held for the step writer";
}

/// Tells the installed recorder every metric's kind, unit and description.
pub fn describe() {
    for m in ALL {
        match (m.kind, m.unit) {
            (Kind::Counter, Some(unit)) => metrics::describe_counter!(m.name, unit, m.help),
            (Kind::Counter, None) => metrics::describe_counter!(m.name, m.help),
            (Kind::Gauge, Some(unit)) => metrics::describe_gauge!(m.name, unit, m.help),
            (Kind::Gauge, None) => metrics::describe_gauge!(m.name, m.help),
            (Kind::Histogram, Some(unit)) => metrics::describe_histogram!(m.name, unit, m.help),
            (Kind::Histogram, None) => metrics::describe_histogram!(m.name, m.help),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;
    use std::sync::Mutex;

    use metrics::{Counter, Gauge, Histogram, Key, KeyName, Metadata, Recorder, SharedString};

    use super::*;

    /// A description as the recorder is given it: kind, unit, text.
    type Described = (Kind, Option<Unit>, String);

    /// Keeps what it is told to describe, and nothing else.
    #[derive(Default)]
    struct Descriptions(Mutex<BTreeMap<String, Described>>);

    impl Descriptions {
        fn put(&self, kind: Kind, key: KeyName, unit: Option<Unit>, help: SharedString) {
            let old = self.0.lock().unwrap().insert(key.as_str().to_string(), (kind, unit, help.to_string()));
            assert!(old.is_none(), "{} described twice", key.as_str());
        }
    }

    impl Recorder for Descriptions {
        fn describe_counter(&self, key: KeyName, unit: Option<Unit>, help: SharedString) {
            self.put(Kind::Counter, key, unit, help);
        }
        fn describe_gauge(&self, key: KeyName, unit: Option<Unit>, help: SharedString) {
            self.put(Kind::Gauge, key, unit, help);
        }
        fn describe_histogram(&self, key: KeyName, unit: Option<Unit>, help: SharedString) {
            self.put(Kind::Histogram, key, unit, help);
        }
        fn register_counter(&self, _: &Key, _: &Metadata<'_>) -> Counter {
            Counter::noop()
        }
        fn register_gauge(&self, _: &Key, _: &Metadata<'_>) -> Gauge {
            Gauge::noop()
        }
        fn register_histogram(&self, _: &Key, _: &Metadata<'_>) -> Histogram {
            Histogram::noop()
        }
    }

    #[test]
    fn describe_tells_the_recorder_every_metric_once_with_its_kind_and_help() {
        let seen = Descriptions::default();
        metrics::with_local_recorder(&seen, describe);
        let seen = seen.0.into_inner().unwrap();
        assert_eq!(seen.len(), ALL.len(), "each name once");
        for m in ALL {
            let (kind, unit, help) = &seen[m.name];
            assert_eq!((*kind, *unit, help.as_str()), (m.kind, m.unit, m.help), "{}", m.name);
            assert!(!help.trim().is_empty(), "{} has a description", m.name);
        }
    }

    #[test]
    fn names_follow_prometheus_conventions() {
        for m in ALL {
            assert!(m.name.starts_with("salm_"), "{}", m.name);
            assert!(m.name.bytes().all(|b| b.is_ascii_lowercase() || b == b'_'), "{}", m.name);
            // Histograms get the latency buckets by the `_seconds` suffix (`app::metrics_handle`).
            match m.kind {
                Kind::Counter => assert!(m.name.ends_with("_total"), "{}", m.name),
                Kind::Histogram => assert!(m.name.ends_with("_seconds"), "{}", m.name),
                Kind::Gauge => assert!(!m.name.ends_with("_total"), "{}", m.name),
            }
        }
    }
}
