//! The env's task rules, collision checks, language events and determinism, pinned on small
//! scenarios where the right answer is known.

use crowdsim::baselines;
use crowdsim::env::{Env, USER_PACE_SHARE};
use crowdsim::metrics::Outcome;
use crowdsim::scenario::Scenario;
use crowdsim::{Guidance, Observation, Policy, Task, Vec2};

fn explicit(text: &str) -> Scenario {
    Scenario::from_toml(text, "test.toml").unwrap()
}

/// Runs `policy` with the ground-truth guidance (these tests are about the env, not about parsing).
fn run(env: &mut Env, policy: &mut dyn Policy) -> Outcome {
    loop {
        let obs = env.observation();
        env.take_utterances();
        let g = env.truth().clone();
        let v = policy.act(&obs, &g);
        if let Some(done) = env.step(v).done {
            return done;
        }
    }
}

struct Still;
impl Policy for Still {
    fn name(&self) -> &str {
        "still"
    }
    fn act(&mut self, _: &Observation, _: &Guidance) -> Vec2 {
        Vec2::zeros()
    }
}

struct Fixed(Vec2);
impl Policy for Fixed {
    fn name(&self) -> &str {
        "fixed"
    }
    fn act(&mut self, _: &Observation, _: &Guidance) -> Vec2 {
        self.0
    }
}

const LONE_HUMAN_FAR_AWAY: &str = r#"
[robot]
start = [0.0, -4.0]
goal = [0.0, 4.0]
[[humans]]
start = [20.0, 20.0]
goal = [20.0, 20.0]
"#;

#[test]
fn linear_reaches_a_fixed_goal_in_an_empty_space() {
    let mut env = Env::new(&explicit(LONE_HUMAN_FAR_AWAY), Task::P2p, 0).unwrap();
    let mut linear = baselines::by_name("linear", 0.25).unwrap();
    assert_eq!(run(&mut env, linear.as_mut()), Outcome::Success);
    let m = env.metrics();
    // 8 m at 1 m/s, stopping within the robot radius of the goal.
    assert!((m.time_s - 7.75).abs() < 0.3, "{}", m.time_s);
    assert!(m.success && m.ss > 80.0, "{m:?}");
}

#[test]
fn standing_still_times_out_at_the_time_limit() {
    let mut env = Env::new(&explicit(LONE_HUMAN_FAR_AWAY), Task::P2p, 0).unwrap();
    assert_eq!(run(&mut env, &mut Still), Outcome::Timeout);
    assert!((env.time() - 50.0).abs() < 1e-9);
    assert_eq!(env.metrics().ss, 0.0);
}

#[test]
fn driving_into_a_standing_human_is_a_collision() {
    let text = r#"
[robot]
start = [0.0, 0.0]
goal = [0.0, 5.0]
[[humans]]
start = [0.0, 2.0]
goal = [0.0, 2.0]
"#;
    let mut env = Env::new(&explicit(text), Task::P2p, 0).unwrap();
    assert_eq!(run(&mut env, &mut Fixed(Vec2::new(0.0, 1.0))), Outcome::Collision);
}

#[test]
fn a_human_crossing_between_two_samples_is_caught_by_the_swept_check() {
    // One-second steps; the human jumps 3 m per step from one side of the robot to the other, so
    // neither end of the step overlaps, but the path does.
    let text = r#"
time_step = 1.0
[robot]
start = [0.0, 0.0]
goal = [0.0, 30.0]
[[humans]]
start = [-1.5, 0.0]
goal = [30.0, 0.0]
v_pref = 3.0
"#;
    let mut env = Env::new(&explicit(text), Task::P2p, 0).unwrap();
    let r = env.step(Vec2::zeros());
    assert_eq!(r.done, Some(Outcome::Collision));
    let frame = env.frames().last().unwrap();
    assert!((frame.humans[0].position - frame.robot.position).norm() > 0.6, "ends apart");
}

#[test]
fn a_non_finite_command_ends_the_episode_with_an_error() {
    let mut env = Env::new(&explicit(LONE_HUMAN_FAR_AWAY), Task::P2p, 0).unwrap();
    let outcome = run(&mut env, &mut Fixed(Vec2::new(f64::NAN, 0.0)));
    assert_eq!(outcome, Outcome::Error);
    let m = env.metrics();
    assert!(!m.success && m.error.unwrap().contains("non-finite"));
}

const FOLLOW_ALONE: &str = r#"
[robot]
start = [0.0, -5.0]
[[humans]]
start = [0.0, -3.0]
goal = [0.0, 9.0]
[user]
human = 0
v_pref = 0.7
"#;

#[test]
fn following_the_user_to_their_destination_succeeds() {
    let mut env = Env::new(&explicit(FOLLOW_ALONE), Task::Hf, 1).unwrap();
    let mut linear = baselines::by_name("linear", 0.25).unwrap();
    assert_eq!(run(&mut env, linear.as_mut()), Outcome::Success);
    assert!(env.metrics().compliance > 0.8, "{:?}", env.metrics());
}

#[test]
fn the_user_waits_until_the_robot_arrives() {
    let mut env = Env::new(&explicit(FOLLOW_ALONE), Task::Hf, 1).unwrap();
    for _ in 0..20 {
        env.step(Vec2::zeros());
    }
    let user = env.observation().humans[0];
    assert!((user.py + 3.0).abs() < 1e-9 && user.vy.abs() < 1e-9, "{user:?}");
}

#[test]
fn a_user_who_asked_for_a_slow_robot_walks_slowly_enough_to_be_followed() {
    let scenario = Scenario::default_circle();
    let mut slow_episodes = 0;
    for seed in 0..200 {
        let mut env = Env::new(&scenario, Task::Hf, seed).unwrap();
        if env.truth().max_speed >= 0.7 {
            continue;
        }
        slow_episodes += 1;
        let mut linear = baselines::by_name("linear", 0.25).unwrap();
        let user_id = env.user_id();
        loop {
            let obs = env.observation();
            let user = obs.user(user_id).unwrap();
            let pace = (user.vx * user.vx + user.vy * user.vy).sqrt();
            let limit = env.truth().max_speed;
            assert!(
                pace <= USER_PACE_SHARE * limit + 1e-9,
                "seed {seed}: user at {pace} m/s under a {limit} m/s limit"
            );
            env.take_utterances();
            let g = env.truth().clone();
            if env.step(linear.act(&obs, &g)).done.is_some() {
                break;
            }
        }
    }
    assert!(slow_episodes >= 3, "only {slow_episodes} requests asked for a slow robot");
}

#[test]
fn stopping_after_meeting_the_user_loses_them() {
    struct FollowThenStop(Box<dyn Policy>, usize);
    impl Policy for FollowThenStop {
        fn name(&self) -> &str {
            "follow-then-stop"
        }
        fn act(&mut self, obs: &Observation, g: &Guidance) -> Vec2 {
            self.1 += 1;
            if self.1 < 12 { self.0.act(obs, g) } else { Vec2::zeros() }
        }
    }
    let mut env = Env::new(&explicit(FOLLOW_ALONE), Task::Hf, 1).unwrap();
    let mut p = FollowThenStop(baselines::by_name("linear", 0.25).unwrap(), 0);
    assert_eq!(run(&mut env, &mut p), Outcome::LostUser);
    // Lost: more than 5 s beyond 3 m, well before the time limit.
    assert!(env.time() < 20.0, "{}", env.time());
}

#[test]
fn the_same_seed_gives_the_same_episode() {
    let scenario = Scenario::default_circle();
    let a = {
        let mut env = Env::new(&scenario, Task::P2p, 7).unwrap();
        run(&mut env, baselines::by_name("orca", 0.25).unwrap().as_mut());
        (env.metrics(), env.frames().to_vec())
    };
    let b = {
        let mut env = Env::new(&scenario, Task::P2p, 7).unwrap();
        run(&mut env, baselines::by_name("orca", 0.25).unwrap().as_mut());
        (env.metrics(), env.frames().to_vec())
    };
    assert_eq!(a, b);
}

#[test]
fn the_crowd_is_the_same_for_every_method() {
    // The robot is invisible to humans by default, so their motion cannot depend on the method.
    let scenario = Scenario::default_circle();
    let humans = |name: &str, seed: u64| {
        let mut env = Env::new(&scenario, Task::P2p, seed).unwrap();
        let mut policy = baselines::by_name(name, 0.25).unwrap();
        for _ in 0..40 {
            let obs = env.observation();
            let v = policy.act(&obs, &env.truth().clone());
            if env.step(v).done.is_some() {
                break;
            }
        }
        env.frames().iter().map(|f| f.humans.clone()).collect::<Vec<_>>()
    };
    let mut compared = 0;
    for seed in 0..20 {
        let (a, b) = (humans("linear", seed), humans("social-force", seed));
        let common = a.len().min(b.len());
        assert_eq!(a[..common], b[..common], "seed {seed}");
        compared += common;
    }
    assert!(compared > 200, "compared {compared} frames");
}

#[test]
fn feedback_fires_in_about_half_the_episodes_and_changes_the_truth() {
    // Nobody near the robot, so standing still always reaches half the time limit, where a planned
    // feedback fires.
    let scenario = explicit(LONE_HUMAN_FAR_AWAY);
    let mut fired = 0;
    for seed in 0..200 {
        let mut env = Env::new(&scenario, Task::P2p, seed).unwrap();
        let before = env.truth().clone();
        run(&mut env, &mut Still);
        if let Some(fb) = env.feedback() {
            fired += 1;
            assert!(!fb.text.is_empty());
            if !fb.changed.is_empty() {
                assert_ne!(env.truth(), &before, "seed {seed}");
            }
        }
    }
    assert!((70..=130).contains(&fired), "{fired} of 200");
}

#[test]
fn every_episode_opens_with_a_request_whose_truth_is_valid() {
    let scenario = Scenario::default_circle();
    for task in [Task::P2p, Task::Hf] {
        for seed in 0..50 {
            let mut env = Env::new(&scenario, task, seed).unwrap();
            let utterances = env.take_utterances();
            assert_eq!(utterances.len(), 1);
            assert!(!utterances[0].text.is_empty());
            env.truth().validate().unwrap();
            assert_eq!(env.truth().task, task);
            if task == Task::P2p {
                assert!(env.truth().goal.is_some(), "seed {seed}: {}", utterances[0].text);
            }
        }
    }
}

#[test]
fn a_scenario_without_a_user_cannot_run_human_following() {
    assert!(Env::new(&explicit(LONE_HUMAN_FAR_AWAY), Task::Hf, 0).is_err());
}

#[test]
fn obstacles_count_as_collisions() {
    let text = r#"
[robot]
start = [0.0, 0.0]
goal = [0.0, 5.0]
[[humans]]
start = [20.0, 20.0]
goal = [20.0, 20.0]
[[obstacles]]
vertices = [[-1.0, 1.0], [1.0, 1.0], [1.0, 1.5], [-1.0, 1.5]]
"#;
    let mut env = Env::new(&explicit(text), Task::P2p, 0).unwrap();
    assert_eq!(run(&mut env, &mut Fixed(Vec2::new(0.0, 1.0))), Outcome::Collision);
}

#[test]
fn ten_crossing_humans_never_overlap_by_more_than_a_centimetre_over_1000_steps() {
    // The robot waits far outside the circle so nothing ends the episode early.
    let mut scenario = Scenario::default_circle();
    scenario.time_limit = 1000.0 * scenario.time_step;
    scenario.robot.start = Some([40.0, 40.0]);
    for seed in 0..3 {
        let mut env = Env::new(&scenario, Task::P2p, seed).unwrap();
        let mut worst: f64 = 0.0;
        for _ in 0..1000 {
            assert!(env.step(Vec2::zeros()).done.is_none() || env.time() >= 250.0 - 1e-9);
            let obs = env.observation();
            for (i, a) in obs.humans.iter().enumerate() {
                for b in &obs.humans[i + 1..] {
                    let overlap = a.radius + b.radius - (a.position() - b.position()).norm();
                    worst = worst.max(overlap);
                }
            }
        }
        assert!(worst <= 0.01, "seed {seed}: worst overlap {worst:.4} m");
    }
}

#[test]
fn a_robot_at_the_requested_speed_limit_is_on_time() {
    // An empty arena: the straight line at the allowed speed is the best a robot can do, so a
    // straight drive at the limit is fully time-efficient whatever limit the request set.
    let mut scenario = Scenario::default_circle();
    scenario.crowd.as_mut().unwrap().humans = 0;
    let mut slow = 0;
    for seed in 0..300 {
        let mut env = Env::new(&scenario, Task::P2p, seed).unwrap();
        let limit = env.truth().max_speed;
        if limit >= 0.9 || env.truth().goal.is_none() {
            continue;
        }
        let mut linear = baselines::by_name("linear", 0.25).unwrap();
        if run(&mut env, linear.as_mut()) != Outcome::Success || env.feedback().is_some() {
            continue;
        }
        slow += 1;
        let m = env.metrics();
        assert!(
            m.time_efficiency > 0.9,
            "seed {seed}, limit {limit} m/s: time efficiency {}",
            m.time_efficiency
        );
    }
    assert!(slow >= 3, "only {slow} slow-limit episodes ran without feedback");
}

/// A human crossing the robot's path so fast that the two discs overlap only between the start and
/// the end of the one-second step: the swept check sees it, the end-of-step check does not.
fn pass_through(check: &str) -> Scenario {
    explicit(&format!(
        r#"
time_step = 1.0
collision_check = "{check}"
[robot]
start = [-0.1, 0.0]
goal = [5.0, 0.0]
[[humans]]
start = [1.2, 0.0]
goal = [-20.0, 0.0]
v_pref = 1.5
"#
    ))
}

#[test]
fn the_collision_check_is_the_scenarios() {
    let outcome = |check: &str| {
        let mut env = Env::new(&pass_through(check), Task::P2p, 0).unwrap();
        env.take_utterances();
        env.step(Vec2::new(1.0, 0.0)).done
    };
    assert_eq!(outcome("swept"), Some(Outcome::Collision));
    // CrowdNav moves the human with its previous velocity (zero at the start): it stands at 1.2 while
    // the robot sweeps to 0.9, closer than the two radii.
    assert_eq!(outcome("crowdnav"), Some(Outcome::Collision));
    // NaviSTAR looks only at the end of the step: 1.2 m apart.
    assert_eq!(outcome("discrete"), None);
}

#[test]
fn crowdnav_has_no_user_no_feedback_and_a_goal_only_request() {
    let scenario = Scenario::crowdnav();
    for seed in 1000..1020 {
        let mut env = Env::new(&scenario, Task::P2p, seed).unwrap();
        assert_eq!(env.user_id(), None);
        let utterances = env.take_utterances();
        assert_eq!(utterances.len(), 1);
        assert_eq!(utterances[0].text, "Please go to (0.0, 4.0).");
        let mut defaults = Guidance::default_for(Task::P2p);
        defaults.goal = env.truth().goal;
        assert_eq!(env.truth(), &defaults, "only the goal is set");
        let obs = env.observation();
        assert_eq!(obs.humans.len(), 5);
        assert!(obs.humans.iter().all(|h| h.position().norm() > 3.0), "humans start on the 4 m circle");
        let mut orca = baselines::by_name("orca", 0.25).unwrap();
        run(&mut env, orca.as_mut());
        assert!(env.feedback().is_none(), "no feedback fires");
        assert!(env.time() <= 24.0 + 1e-9, "CrowdNav's timeout is at time_limit - 1");
    }
    let err = Env::new(&scenario, Task::Hf, 0).err().expect("HF needs a user").to_string();
    assert!(err.contains("user.present") || err.contains("present = false"), "{err}");
}

#[test]
fn crowdnav_humans_stop_at_their_goal() {
    // A human alone, far from the robot's path, who reaches their goal: with CrowdNav's rule they stay.
    let text = r#"
collision_check = "crowdnav"
[crowd]
kind = "circle_crossing"
humans = 1
radius = 4.0
noise = 0.0
[crowd.goal_changes]
chance = 0.0
on_arrival_chance = 0.0
[robot]
start = [20.0, 20.0]
goal = [20.0, 24.0]
[user]
present = false
"#;
    let mut env = Env::new(&explicit(text), Task::P2p, 3).unwrap();
    env.take_utterances();
    let start = env.observation().humans[0].position();
    for _ in 0..80 {
        env.step(Vec2::zeros());
    }
    let h = env.observation().humans[0];
    assert!((h.position() + start).norm() < 0.35, "at the antipode of the start: {:?}", h.position());
    assert!(h.velocity().norm() < 0.05, "standing: {:?}", h.velocity());
}

#[test]
fn navistar_places_the_robot_on_the_circle_with_the_goal_across() {
    let scenario = Scenario::navistar();
    let mut angles = Vec::new();
    for seed in 0..40 {
        let mut env = Env::new(&scenario, Task::P2p, seed).unwrap();
        let obs = env.observation();
        let robot = obs.robot.position();
        assert!((robot.norm() - 9.0).abs() < 1e-9, "on the 9 m circle: {robot:?}");
        angles.push(robot.y.atan2(robot.x));
        let goal = env.truth().goal_vec().expect("a P2P goal");
        assert!((goal + robot).norm() < 0.08, "the antipode to the decimetre: {goal:?} vs {robot:?}");
        assert_eq!(obs.humans.len(), 11, "10 pedestrians and the user");
        let request = &env.take_utterances()[0];
        assert!(request.truth.goal == env.truth().goal, "the request names that goal: {}", request.text);

        let env = Env::new(&scenario, Task::Hf, seed).unwrap();
        let obs = env.observation();
        let user = obs.user(env.user_id()).unwrap().position();
        let robot = obs.robot.position();
        assert!((user - robot).norm() > 2.4 && (user - robot).norm() < 3.6);
        assert!(user.norm() < robot.norm(), "the user stands ahead, toward the centre");
        let destination = env.user_destination().unwrap();
        assert!((destination - robot).norm() > 9.0, "the user walks across the circle: {destination:?}");
    }
    let spread =
        angles.iter().cloned().fold(f64::MIN, f64::max) - angles.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 4.0, "start angles vary with the seed: {angles:?}");
}

#[test]
fn dsrnn_places_start_and_goal_in_the_square_at_least_six_metres_apart() {
    let scenario = Scenario::dsrnn();
    let (mut radii, mut starts) = (Vec::new(), Vec::new());
    for seed in 0..40 {
        let mut env = Env::new(&scenario, Task::P2p, seed).unwrap();
        let obs = env.observation();
        let robot = obs.robot.position();
        let goal = env.truth().goal_vec().expect("a P2P goal");
        for p in [robot, goal] {
            assert!(p.x.abs() <= 6.0 + 1e-9 && p.y.abs() <= 6.0 + 1e-9, "inside the square: {p:?}");
        }
        assert!((goal - robot).norm() >= 6.0, "at least 6 m to go: {robot:?} -> {goal:?}");
        assert_eq!(obs.humans.len(), 5, "5 pedestrians, no user");
        radii.extend(obs.humans.iter().map(|h| h.radius));
        starts.push(robot);
        let request = &env.take_utterances()[0];
        assert!(request.truth.goal == env.truth().goal, "the request names that goal: {}", request.text);
    }
    assert!(radii.iter().all(|r| (0.3..=0.5).contains(r)), "radii drawn from [0.3, 0.5]: {radii:?}");
    assert!(radii.iter().any(|r| *r > 0.4), "radii vary: {radii:?}");
    assert!(starts.windows(2).any(|w| (w[0] - w[1]).norm() > 1.0), "starts vary with the seed");
}

#[test]
fn navistar_humans_change_goals_every_five_seconds() {
    // With the robot standing still, count goal changes that are not arrivals: a human whose goal
    // moves while they are still far from it.
    let scenario = Scenario::navistar();
    let mut env = Env::new(&scenario, Task::P2p, 7).unwrap();
    env.take_utterances();
    let heading = |env: &Env| -> Vec<Vec2> {
        env.observation().humans.iter().map(|h| h.velocity()).collect::<Vec<_>>()
    };
    let mut turned_at = Vec::new();
    let mut before = heading(&env);
    for step in 1..=40 {
        env.step(Vec2::zeros());
        let after = heading(&env);
        let sharp = before
            .iter()
            .zip(&after)
            .filter(|(a, b)| a.norm() > 0.5 && b.norm() > 0.5 && a.normalize().dot(&b.normalize()) < 0.0)
            .count();
        if sharp > 0 {
            turned_at.push(step);
        }
        before = after;
    }
    // Goals change after the steps that end at 5 s and 10 s (steps 20 and 40); a turn of more than
    // 90 degrees shows on the step after a change.
    assert!(turned_at.iter().any(|s| *s == 21 || *s == 22), "{turned_at:?}");
}

#[test]
fn a_unicycle_starts_facing_its_goal_and_reaches_it_turning_not_sidestepping() {
    let scenario = explicit(LONE_HUMAN_FAR_AWAY).with_kinematics(crowdsim::Drive::Unicycle);
    let mut env = Env::new(&scenario, Task::P2p, 0).unwrap();
    let theta = env.observation().robot.theta.expect("a unicycle's observation carries its heading");
    assert!((theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "facing the goal straight ahead: {theta}");
    // Asked to go sideways, it turns in place first: it does not move on the first step.
    env.step(Vec2::new(1.0, 0.0));
    let obs = env.observation();
    assert_eq!((obs.robot.px, obs.robot.py), (0.0, -4.0));
    assert!(obs.robot.theta.unwrap() < theta, "it turned clockwise, toward +x");
    let mut linear = baselines::by_name("linear", 0.25).unwrap();
    assert_eq!(run(&mut env, linear.as_mut()), Outcome::Success);
    // Every step moved along the heading it had turned to.
    assert!(env.records().iter().all(|r| (r.vx * r.vx + r.vy * r.vy).sqrt() <= 1.0 + 1e-12));
}

#[test]
fn a_twist_drives_a_unicycle_by_crowdnavs_rule_turn_then_move() {
    let scenario = explicit(LONE_HUMAN_FAR_AWAY).with_kinematics(crowdsim::Drive::Unicycle);
    let mut env = Env::new(&scenario, Task::P2p, 0).unwrap();
    // A quarter turn clockwise within the 0.25 s step (2 pi rad/s) ...
    env.drive(crowdsim::Twist { linear_x: 0.8, linear_y: 0.5, angular_z: -std::f64::consts::TAU });
    let obs = env.observation();
    // ... is cut to the turn rate (pi rad/s: pi/4 in the step), then the robot moves 0.2 m along
    // its new heading, pi/4; `linear_y` is no motion a unicycle has.
    let heading = std::f64::consts::FRAC_PI_4;
    assert!((obs.robot.theta.unwrap() - heading).abs() < 1e-12);
    assert!((obs.robot.px - 0.2 * heading.cos()).abs() < 1e-12);
    assert!((obs.robot.py - (-4.0 + 0.2 * heading.sin())).abs() < 1e-12);
    assert!((obs.robot.vx - 0.8 * heading.cos()).abs() < 1e-12);
    // A holonomic scene's observations carry no heading, as before.
    assert_eq!(
        Env::new(&explicit(LONE_HUMAN_FAR_AWAY), Task::P2p, 0).unwrap().observation().robot.theta,
        None
    );
}
