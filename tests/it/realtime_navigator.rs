//! Realtime mode with a slow language model: commands never wait for it. The LNM here takes 1 s per
//! answer (a scripted latency); the navigator must answer every tick at once from its RL source,
//! pick the language result up when it lands, age it, and drop it when the guidance changes.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crowdsim::{Guidance, HumanState, Observation, RobotState, Task, baselines, guidance::Point};
use salm::control::Mode;
use salm::lnm::{Lnm, LnmError, LnmInput, LnmOutput};

use crate::support::scripted_lnm;
use salm::control::{Method, Navigator};
use salm::navigator::language::{Fusion, LanguageNavigator, RlSource};
use salm::navigator::{LanguageBlocks, NavigatorConfig};

const LLM_LATENCY: Duration = Duration::from_secs(1);

/// Answers "walk east at 0.5 m/s" after `LLM_LATENCY`.
struct SlowLnm;

#[async_trait::async_trait]
impl Lnm for SlowLnm {
    fn name(&self) -> String {
        "scripted 1 s".into()
    }
    async fn act(&self, _: &LnmInput) -> Result<LnmOutput, LnmError> {
        tokio::time::sleep(LLM_LATENCY).await;
        Ok(scripted_lnm::output(&self.name(), [0.5, 0.0], LLM_LATENCY.as_secs_f64() * 1e3))
    }
}

fn obs(t: f64) -> Observation {
    Observation {
        t,
        robot: RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None },
        humans: vec![HumanState { id: 1, px: 8.0, py: 8.0, vx: 0.0, vy: 0.0, radius: 0.3 }],
        user_id: None,
    }
}

fn navigator(mode: Mode) -> LanguageNavigator {
    let cfg = NavigatorConfig { mode, ..NavigatorConfig::default() };
    LanguageNavigator::new(
        Method::SaLfm,
        Fusion::Fixed,
        baselines::by_name("linear", 0.25).map(|p| Box::new(p) as Box<dyn RlSource>),
        LanguageBlocks { lnm: Arc::new(SlowLnm), ..LanguageBlocks::offline(0.25) },
        cfg,
    )
}

fn guidance() -> Guidance {
    let mut g = Guidance::default_for(Task::P2p);
    g.goal = Some(Point::new(0.0, 5.0));
    g
}

#[tokio::test]
async fn no_command_waits_for_a_slow_language_model() {
    let mut nav = navigator(Mode::Realtime);
    let g = guidance();
    let started = Instant::now();
    let mut slowest = Duration::ZERO;
    let mut with_lm = 0;
    // 3 s of ticks at 4 Hz, paced like a robot.
    for k in 0..12 {
        let tick = Instant::now();
        let d = nav.decide(&obs(k as f64 * 0.25), &g).await;
        slowest = slowest.max(tick.elapsed());
        assert!(d.velocity.norm() <= g.max_speed + 1e-9);
        if d.sources.lm.is_some() {
            with_lm += 1;
            assert!(d.sources.lm_age_s.unwrap() >= 0.0);
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    assert!(slowest < Duration::from_millis(100), "a tick took {slowest:?} with a 1 s LLM");
    assert!(with_lm > 0, "the language result was picked up once it landed");
    assert!(started.elapsed() < Duration::from_secs(5));
}

#[tokio::test]
async fn a_guidance_change_drops_the_result_computed_under_the_old_one() {
    let mut nav = navigator(Mode::Realtime);
    let mut g = guidance();
    for k in 0..8 {
        nav.decide(&obs(k as f64 * 0.25), &g).await;
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    assert!(nav.decide(&obs(2.0), &g).await.sources.lm.is_some());
    g.version += 1;
    g.social_distance_m = 1.0;
    let d = nav.decide(&obs(2.25), &g).await;
    assert_eq!(d.sources.lm, None, "old-guidance result dropped");
    assert_eq!(d.sources.weights, Some([1.0, 0.0]), "RL only until a new result lands");
}

#[tokio::test]
async fn lockstep_waits_for_the_language_model_every_tick() {
    let mut nav = navigator(Mode::Lockstep);
    let tick = Instant::now();
    let d = nav.decide(&obs(0.0), &guidance()).await;
    assert!(tick.elapsed() >= LLM_LATENCY);
    assert_eq!(d.sources.lm, Some([0.5, 0.0]));
    assert_eq!(d.sources.weights, Some([0.5, 0.5]));
}

/// An RL source that takes as long as the language model.
struct SlowRl;

#[async_trait::async_trait]
impl RlSource for SlowRl {
    fn reset(&mut self) {}
    async fn propose(&mut self, _: &Observation, _: &Guidance) -> Option<crowdsim::Vec2> {
        tokio::time::sleep(LLM_LATENCY).await;
        Some(crowdsim::Vec2::new(0.0, 0.5))
    }
}

#[tokio::test]
async fn lockstep_runs_the_rl_source_and_the_language_model_at_the_same_time() {
    let cfg = NavigatorConfig { mode: Mode::Lockstep, ..NavigatorConfig::default() };
    let mut nav = LanguageNavigator::new(
        Method::SaLfm,
        Fusion::Fixed,
        Some(Box::new(SlowRl)),
        LanguageBlocks { lnm: Arc::new(SlowLnm), ..LanguageBlocks::offline(0.25) },
        cfg,
    );
    let tick = Instant::now();
    let d = nav.decide(&obs(0.0), &guidance()).await;
    let took = tick.elapsed();
    assert!(took < LLM_LATENCY * 3 / 2, "1 s RL and 1 s LNM overlapped, took {took:?}");
    assert_eq!((d.sources.rl, d.sources.lm), (Some([0.0, 0.5]), Some([0.5, 0.0])));
}
