//! The latest-observation slot between a WebSocket and its episode: holds one observation, and a
//! newer one replaces it. A robot that sends faster than the episode decides therefore always gets
//! a command for its freshest state, never for a backlog; each replaced observation is counted.

use std::sync::Mutex;
use std::time::Instant;

use crowdsim::Observation;
use tokio::sync::Notify;

#[derive(Default)]
pub struct ObservationSlot {
    // A per-episode lock held for a move in or out, never across an await.
    latest: Mutex<Option<(Observation, Instant)>>,
    ready: Notify,
}

impl ObservationSlot {
    /// Puts `obs` in the slot; true when it replaced one that was never taken.
    pub fn put(&self, obs: Observation, received: Instant) -> bool {
        let replaced =
            self.latest.lock().unwrap_or_else(|e| e.into_inner()).replace((obs, received)).is_some();
        self.ready.notify_one();
        replaced
    }

    /// Waits for an observation and takes it.
    pub async fn take(&self) -> (Observation, Instant) {
        loop {
            if let Some(item) = self.latest.lock().unwrap_or_else(|e| e.into_inner()).take() {
                return item;
            }
            self.ready.notified().await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crowdsim::RobotState;

    fn obs(t: f64) -> Observation {
        let robot = RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None };
        Observation { t, robot, humans: vec![], user_id: None }
    }

    #[tokio::test]
    async fn the_newest_observation_wins_and_the_replaced_one_is_reported() {
        let slot = ObservationSlot::default();
        assert!(!slot.put(obs(0.0), Instant::now()));
        assert!(slot.put(obs(0.25), Instant::now()));
        assert_eq!(slot.take().await.0.t, 0.25);
        assert!(!slot.put(obs(0.5), Instant::now()), "the slot was empty again");
    }
}
