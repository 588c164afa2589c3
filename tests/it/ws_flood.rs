//! One client flooding heavy frames does not stall another episode's commands: two flooders send
//! 256-human observations as fast as the server takes them while a robot streams at 10 Hz, and every
//! one of the robot's observations is answered promptly, in order and within the speed limit. A
//! connection over its frame allowance is read more slowly, never cut short: every frame still takes
//! effect, in order.

use crate::common;

use std::time::{Duration, Instant};

use common::{next_of, observation, send};
use crowdsim::Task;
use crowdsim::scenario::Scenario;
use salm::robot_client::{Api, flood};

/// Generous on purpose: a timed assertion must hold for a debug build on a loaded 2-core machine,
/// where one 256-human frame takes milliseconds to decode. Without isolation the robot's commands
/// stalled for seconds; `salm loadtest --flood` measures the real figure (docs/server.md).
const PROMPT: Duration = Duration::from_secs(1);
/// The default `ws_frames_per_s` (100) scaled down by a debug build's slowdown.
const DEBUG_FRAMES_PER_S: u32 = 10;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_gets_its_commands_promptly_while_two_clients_flood_heavy_frames() {
    // A debug build decodes a 256-human frame some ten times slower than a release build: the
    // allowance is scaled down to match, so that the flood costs this server about what the
    // default allowance costs a release build.
    let t = common::start_with(|s| s.ws_frames_per_s = DEBUG_FRAMES_PER_S).await;
    let api = Api::new(&t.base).unwrap();
    let scenario = Scenario::default_circle();
    let mut flooders = Vec::new();
    for seed in 0..2 {
        flooders.push(flood::setup(&api, &scenario, Task::P2p, None, seed).await.unwrap());
    }
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;

    let flood_for = Duration::from_secs(3);
    let deadline = tokio::time::Instant::now() + flood_for;
    let floods: Vec<_> =
        flooders.into_iter().map(|f| tokio::spawn(flood::run(f, scenario.time_step, deadline))).collect();
    // Let the flood fill the server's buffers before the robot starts.
    tokio::time::sleep(Duration::from_millis(300)).await;

    let mut worst = Duration::ZERO;
    let mut answered = 0;
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    for i in 0..20 {
        tick.tick().await;
        let t_obs = i as f64 * 0.25;
        let sent = Instant::now();
        send(&mut ws, &observation(t_obs, 5)).await;
        let cmd = next_of(&mut ws, "command").await;
        worst = worst.max(sent.elapsed());
        assert_eq!(cmd["t"], t_obs, "the command answers the observation just sent");
        let (vx, vy) = (cmd["vx"].as_f64().unwrap(), cmd["vy"].as_f64().unwrap());
        assert!(vx.is_finite() && vy.is_finite() && vx.hypot(vy) <= 1.0 + 1e-9, "{cmd}");
        answered += 1;
    }
    assert_eq!(answered, 20);
    assert!(worst < PROMPT, "a command took {worst:?} while two clients flooded");

    let mut flood_frames = 0;
    for f in floods {
        let (created, _) = f.await.unwrap();
        let counters = api.counters(&created.id, &created.token).await.unwrap();
        flood_frames += counters.observations;
    }
    assert!(flood_frames > answered, "the flooders sent more than the robot: {flood_frames} frames taken");
    t.server.shutdown().await;
}

#[tokio::test]
async fn frames_over_the_allowance_are_read_later_and_every_one_takes_effect_in_order() {
    let per_s = 20;
    let t = common::start_with(|s| s.ws_frames_per_s = per_s).await;
    let (id, token) = t.create_p2p().await;
    let mut ws = t.ws(&id, &token).await;

    let frames: u32 = 60;
    let start = Instant::now();
    for i in 0..frames {
        send(&mut ws, &observation(i as f64 * 0.25, 2)).await;
    }
    let last_t = (frames - 1) as f64 * 0.25;
    while next_of(&mut ws, "command").await["t"] != last_t {}
    // The first second's allowance is read at once, the rest at `per_s` a second.
    let at_least = Duration::from_secs_f64((frames - per_s - 1) as f64 / per_s as f64);
    assert!(start.elapsed() >= at_least.mul_f64(0.9), "read too fast: {:?}", start.elapsed());

    let api = Api::new(&t.base).unwrap();
    let counters = api.counters(&id, &token).await.unwrap();
    assert_eq!(counters.observations, frames as u64, "none was dropped by the allowance");
    assert_eq!(counters.rejected_frames, 0, "none was refused (time never went back)");
    t.server.shutdown().await;
}
