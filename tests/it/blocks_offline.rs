//! The offline LNM (sampling planner) and offline LFM (numeric graph of thoughts) on constructed
//! scenes: deterministic, guidance-aware, and safe where the scene makes safety the question.

use crowdsim::{Guidance, HumanState, Norm, Observation, Point, RobotState, Task, Vec2};
use salm::lfm::got::ThoughtStatus;
use salm::lfm::{Lfm, LfmInput, OfflineLfm, evidence};
use salm::lnm::{Lnm, LnmInput, OfflineLnm};

fn human(id: u32, px: f64, py: f64, vx: f64, vy: f64) -> HumanState {
    HumanState { id, px, py, vx, vy, radius: 0.3 }
}

fn obs(robot: [f64; 4], humans: Vec<HumanState>) -> Observation {
    Observation {
        t: 0.0,
        robot: RobotState {
            px: robot[0],
            py: robot[1],
            vx: robot[2],
            vy: robot[3],
            radius: 0.3,
            theta: None,
        },
        humans,
        user_id: None,
    }
}

fn to_goal(x: f64, y: f64) -> Guidance {
    let mut g = Guidance::default_for(Task::P2p);
    g.goal = Some(Point::new(x, y));
    g
}

fn lnm_input(o: Observation, g: &Guidance) -> LnmInput {
    LnmInput {
        history: vec![o].into(),
        guidance: g.clone(),
        memory: String::new(),
        additional: String::new(),
    }
}

async fn plan(o: Observation, g: &Guidance) -> Vec2 {
    let out = OfflineLnm::default().act(&lnm_input(o, g)).await.unwrap();
    out.velocity
}

fn lfm_input(o: Observation, g: &Guidance, a_rl: [f64; 2], a_lm: [f64; 2]) -> LfmInput {
    LfmInput {
        history: vec![o].into(),
        guidance: g.clone(),
        a_rl: Vec2::new(a_rl[0], a_rl[1]),
        a_lm: Vec2::new(a_lm[0], a_lm[1]),
        recent_actions: vec![Vec2::new(0.8, 0.0), Vec2::new(0.8, 0.0)],
        lnm_prompt: String::new(),
    }
}

// ---- LFM ----

#[tokio::test]
async fn a_pedestrian_ahead_lowers_the_weight_of_the_action_that_walks_into_them() {
    let scene = obs([0.0, 0.0, 0.8, 0.0], vec![human(1, 1.5, 0.0, -0.5, 0.0)]);
    let g = to_goal(6.0, 0.0);
    let into = [1.0, 0.0];
    let aside = [0.5, 0.8];
    let lfm = OfflineLfm::default();
    let out = lfm.weigh(&lfm_input(scene.clone(), &g, into, aside)).await.unwrap();
    assert!(out.weights[0] < 0.3 && out.weights[0] < out.weights[1], "{:?}", out.weights);
    // The same holds with the roles swapped: it is the action, not the source, that is judged.
    let out = lfm.weigh(&lfm_input(scene, &g, aside, into)).await.unwrap();
    assert!(out.weights[1] < 0.3 && out.weights[1] < out.weights[0], "{:?}", out.weights);
}

#[tokio::test]
async fn the_fused_action_scores_within_the_refine_margin_of_either_proposal_alone() {
    use salm::lfm::evidence::{Horizon, action_score, evaluate};
    use salm::lfm::offline::REFINE_MARGIN;
    let h = Horizon::default();
    let g = to_goal(6.0, 0.0);
    let lfm = OfflineLfm::default();
    let cases = [
        (vec![human(1, 1.5, 0.0, -0.5, 0.0)], [1.0, 0.0], [0.5, 0.8]),
        (vec![human(1, 2.0, 1.0, 0.0, -0.6)], [0.9, 0.3], [0.6, -0.5]),
        (vec![], [0.2, 0.9], [1.0, 0.0]),
    ];
    for (humans, a_rl, a_lm) in cases {
        let scene = obs([0.0, 0.0, 0.8, 0.0], humans);
        let input = lfm_input(scene.clone(), &g, a_rl, a_lm);
        let w = lfm.weigh(&input).await.unwrap().weights;
        let score = |v: Vec2| action_score(&evaluate(&scene, &g, v, &input.recent_actions, h), &g, h);
        let fused = Vec2::new(a_rl[0], a_rl[1]) * w[0] + Vec2::new(a_lm[0], a_lm[1]) * w[1];
        let (rl, lm, both) =
            (score(Vec2::new(a_rl[0], a_rl[1])), score(Vec2::new(a_lm[0], a_lm[1])), score(fused));
        let best = rl.max(lm);
        assert!(both + REFINE_MARGIN + 1e-9 >= best, "weights {w:?}: fused {both}, best alone {best}");
    }
}

#[tokio::test]
async fn the_offline_lfm_is_deterministic_and_keeps_every_thought() {
    let scene = obs([0.0, 0.0, 0.5, 0.0], vec![human(1, 2.0, 0.5, -0.6, 0.0), human(2, 3.0, -1.0, 0.0, 0.4)]);
    let g = to_goal(6.0, 0.0);
    let input = lfm_input(scene, &g, [0.9, 0.1], [0.6, -0.4]);
    let a = OfflineLfm::default().weigh(&input).await.unwrap();
    let b = OfflineLfm::default().weigh(&input).await.unwrap();
    assert_eq!(a.weights, b.weights);
    let texts = |o: &salm::lfm::LfmOutput| {
        o.graph.thoughts.iter().map(|t| t.text.to_text().into_owned()).collect::<Vec<_>>()
    };
    assert_eq!(texts(&a), texts(&b));
    assert!((a.weights[0] + a.weights[1] - 1.0).abs() < 1e-12);
    assert!(a.weights.iter().all(|w| (0.0..=1.0).contains(w)));
    let names: Vec<&str> = a.graph.thoughts.iter().map(|t| t.name).collect();
    assert_eq!(
        names,
        [
            "checklist_rl",
            "checklist_lm",
            "checklist_pair",
            "score_rl",
            "score_lm",
            "aggregate",
            "refine",
            "keep_best"
        ]
    );
    assert!(a.graph.thoughts.iter().all(|t| t.status == ThoughtStatus::Done));
    assert!(a.graph.thoughts[0].text.to_text().contains("predicted minimum gap"));
    assert_eq!(a.graph.backend, "offline");
}

#[tokio::test]
async fn two_equal_proposals_keep_the_tasks_starting_blend() {
    use salm::lfm::offline::start_blend;
    let g = to_goal(6.0, 0.0);
    let out = OfflineLfm::default()
        .weigh(&lfm_input(obs([0.0, 0.0, 0.0, 0.0], vec![]), &g, [0.7, 0.0], [0.7, 0.0]))
        .await
        .unwrap();
    let start = start_blend(Task::P2p);
    assert_ne!(start, start_blend(Task::Hf), "the two tasks start from different blends");
    assert!((out.weights[0] - start[0]).abs() < 1e-9, "{:?} vs {start:?}", out.weights);
    assert!((out.weights[1] - start[1]).abs() < 1e-9, "{:?} vs {start:?}", out.weights);
}

#[tokio::test]
async fn a_speeding_proposal_loses_weight() {
    let mut g = to_goal(6.0, 0.0);
    g.max_speed = 0.5;
    let out = OfflineLfm::default()
        .weigh(&lfm_input(obs([0.0, 0.0, 0.0, 0.0], vec![]), &g, [1.5, 0.0], [0.5, 0.0]))
        .await
        .unwrap();
    assert!(out.weights[0] < 0.25, "{:?}", out.weights);
}

// ---- LNM: the offline planner ----

#[tokio::test]
async fn the_planner_heads_straight_for_the_goal_in_open_space() {
    let v = plan(obs([0.0, 0.0, 0.0, 0.0], vec![]), &to_goal(6.0, 0.0)).await;
    assert!((v - Vec2::new(1.0, 0.0)).norm() < 1e-9, "{v:?}");
    let out = OfflineLnm::default().act(&lnm_input(obs([0.0; 4], vec![]), &to_goal(6.0, 0.0))).await.unwrap();
    assert_eq!(out.trace.backend, "offline planner");
}

#[tokio::test]
async fn the_planner_stops_at_the_goal_and_without_one() {
    let v = plan(obs([6.0, 0.0, 0.0, 0.0], vec![]), &to_goal(6.0, 0.0)).await;
    assert!(v.norm() < 1e-9, "{v:?}");
    let v = plan(obs([0.0; 4], vec![]), &Guidance::default_for(Task::P2p)).await;
    assert_eq!(v, Vec2::zeros());
}

#[tokio::test]
async fn the_planner_respects_the_speed_limit() {
    let mut g = to_goal(6.0, 0.0);
    g.max_speed = 0.3;
    let crowd = vec![human(1, 2.0, 0.3, -1.0, 0.0), human(2, 1.0, -1.5, 0.0, 1.0)];
    let v = plan(obs([0.0; 4], crowd.clone()), &g).await;
    assert!(v.norm() <= 0.3 + 1e-9, "{v:?}");
    g.max_speed = 0.0;
    assert_eq!(plan(obs([0.0; 4], crowd), &g).await, Vec2::zeros());
}

/// Closed loop: the planner drives, pedestrians hold their velocity; returns (min gap, reached).
async fn drive(start: Vec2, humans: Vec<HumanState>, g: &Guidance, steps: usize) -> (f64, bool) {
    let dt = 0.25;
    let (mut p, mut v) = (start, Vec2::zeros());
    let mut min_gap = f64::INFINITY;
    let goal = g.goal_vec().unwrap();
    for k in 0..steps {
        let t = k as f64 * dt;
        let now: Vec<HumanState> =
            humans.iter().map(|h| HumanState { px: h.px + h.vx * t, py: h.py + h.vy * t, ..*h }).collect();
        let o = Observation { t, ..obs([p.x, p.y, v.x, v.y], now.clone()) };
        v = plan(o, g).await;
        p += v * dt;
        for h in &now {
            let hp = Vec2::new(h.px + h.vx * dt, h.py + h.vy * dt);
            min_gap = min_gap.min((hp - p).norm() - 0.6);
        }
        if (p - goal).norm() < 0.3 {
            return (min_gap, true);
        }
    }
    (min_gap, false)
}

#[tokio::test]
async fn the_planner_keeps_the_requested_distance() {
    // A pedestrian stands just beside the straight line to the goal.
    let standing = vec![human(1, 3.0, 0.3, 0.0, 0.0)];
    for sd in [0.4, 1.0, 1.5] {
        let mut g = to_goal(6.0, 0.0);
        g.social_distance_m = sd;
        let (gap, reached) = drive(Vec2::zeros(), standing.clone(), &g, 80).await;
        assert!(reached, "social distance {sd}: goal not reached");
        assert!(gap >= 0.9 * sd, "social distance {sd}: came within {gap:.2} m");
    }
}

#[tokio::test]
async fn the_planner_avoids_an_oncoming_pedestrian() {
    let oncoming = vec![human(1, 5.0, 0.0, -1.0, 0.0)];
    let (gap, reached) = drive(Vec2::zeros(), oncoming, &to_goal(8.0, 0.0), 80).await;
    assert!(reached);
    assert!(gap > 0.3, "came within {gap:.2} m of an oncoming pedestrian");
}

#[tokio::test]
async fn pedestrian_first_holds_the_robot_off_a_pedestrian_in_its_path() {
    let g_robot = to_goal(6.0, 0.0);
    let mut g_ped = g_robot.clone();
    g_ped.norm = Norm::PedestrianFirst;
    // A pedestrian walking ahead of the robot, slower and 0.7 m away (surface gap).
    let ahead = vec![human(1, 1.3, 0.0, 0.5, 0.0)];
    let scene = obs([0.0, 0.0, 0.6, 0.0], ahead);
    let v = plan(scene.clone(), &g_ped).await;
    // Where the judge looks (after the tick), the plan does not close in on the pedestrian.
    let mut after = scene.clone();
    after.robot.px += v.x * 0.25;
    after.robot.py += v.y * 0.25;
    after.humans[0].px += 0.5 * 0.25;
    assert!(!crowdsim::task::violates_pedestrian_first(&after, v, &g_ped), "{v:?}");
    // The norm is what holds it back: robot-first heads for the goal faster.
    let v_robot_first = plan(scene, &g_robot).await;
    assert!(v_robot_first.x > v.x + 0.2, "{v_robot_first:?} vs {v:?}");
}

#[tokio::test]
async fn in_human_following_the_planner_heads_for_the_point_behind_the_user() {
    let mut g = Guidance::default_for(Task::Hf);
    g.user_id = Some(9);
    let user_walking = human(9, 3.0, 0.0, 0.8, 0.0);
    let mut o = obs([0.0, 0.0, 0.0, 0.0], vec![user_walking]);
    o.user_id = Some(9);
    let v = plan(o, &g).await;
    assert!(v.x > 0.8 && v.y.abs() < 0.2, "{v:?}");
    // Already where the planner aims behind a standing user (`FOLLOW_LEAD_M` inside the follow
    // distance, and no closer than `FOLLOW_MIN_GAP_M` between the two surfaces): stay.
    let aim = (g.follow_distance_m - evidence::FOLLOW_LEAD_M).max(0.6 + evidence::FOLLOW_MIN_GAP_M);
    let mut o = obs([3.0 - aim, 0.0, 0.0, 0.0], vec![human(9, 3.0, 0.0, 0.0, 0.0)]);
    o.user_id = Some(9);
    assert!(plan(o, &g).await.norm() < 0.05);
}

#[tokio::test]
async fn the_planner_is_deterministic() {
    let crowd =
        vec![human(1, 2.0, 0.4, -0.7, 0.1), human(2, 1.5, -1.0, 0.2, 0.9), human(3, 4.0, 0.0, -1.0, 0.0)];
    let g = to_goal(6.0, 1.0);
    let a = plan(obs([0.0, 0.0, 0.4, 0.1], crowd.clone()), &g).await;
    let b = plan(obs([0.0, 0.0, 0.4, 0.1], crowd), &g).await;
    assert_eq!(a, b);
}

#[tokio::test]
async fn pedestrian_first_lets_the_pedestrian_pass_then_goes_on() {
    let mut g = to_goal(6.0, 0.0);
    g.norm = Norm::PedestrianFirst;
    let crossing = vec![human(1, 1.2, -0.9, 0.0, 0.8)];
    let (gap, reached) = drive(Vec2::zeros(), crossing, &g, 80).await;
    assert!(reached, "the robot never went on after the pedestrian passed");
    assert!(gap > 0.3, "came within {gap:.2} m while yielding");
}

/// The planner alone (ground-truth guidance, no parser) on the committed circle-crossing scene.
fn successes(task: Task, seeds: u64) -> usize {
    use crowdsim::env::Env;
    use crowdsim::metrics::Outcome;
    let planner = OfflineLnm::default();
    let mut ok = 0;
    for seed in 0..seeds {
        let mut env = Env::new(&crowdsim::scenario::Scenario::default_circle(), task, seed).unwrap();
        let mut history: Vec<Observation> = Vec::new();
        let outcome = loop {
            history.push(env.observation());
            if history.len() > 4 {
                history.remove(0);
            }
            let input = LnmInput {
                history: history.clone().into(),
                guidance: env.truth().clone(),
                memory: String::new(),
                additional: String::new(),
            };
            let v = planner.plan(&input).unwrap().velocity;
            if let Some(o) = env.step(v).done {
                break o;
            }
        };
        ok += usize::from(outcome == Outcome::Success);
    }
    ok
}

#[test]
fn the_offline_planner_succeeds_in_most_circle_crossing_episodes() {
    // Measured at 30/30 (P2P) and 27/30 (HF) over seeds 0..30; the bounds leave room for
    // simulator changes without hiding a broken planner.
    assert!(successes(Task::P2p, 10) >= 9);
    assert!(successes(Task::Hf, 10) >= 7);
}
