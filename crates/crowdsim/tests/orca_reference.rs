//! ORCA against the behaviour it must reproduce: RVO2 2.0's own numbers on known cases, and the
//! properties a crowd simulator relies on (no overlap, goals reached, speed limits, obstacles kept
//! out). Every velocity any test produces is checked to be finite and within the agent's max speed.
//!
//! Reference numbers were produced once, outside this repository, from RVO2 2.0's C++ source: the
//! trajectories by the library as CrowdNav uses it (single precision, through its Python binding),
//! the one-step velocities by the same source compiled in double precision. Neither is needed to
//! run these tests.

use crowdsim::geometry::{Vec2, clamp_norm, closest_approach, dist_sq_point_segment};
use crowdsim::orca::{
    Obstacles, OrcaAgent, OrcaParams, OrcaScratch, OrcaWorld, compute_velocity, compute_velocity_among,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

const DT: f64 = 0.25;
const RADIUS: f64 = 0.3;
const V_PREF: f64 = 1.0;

fn assert_valid_velocity(v: Vec2, max_speed: f64) {
    assert!(v.x.is_finite() && v.y.is_finite(), "non-finite velocity {v:?}");
    assert!(v.norm() <= max_speed + 1e-9, "speed {} above max {max_speed}", v.norm());
}

/// Agents walking to goals in an `OrcaWorld`, preferred velocity toward the goal capped at v_pref
/// (CrowdNav's rule).
struct Crowd {
    world: OrcaWorld,
    goals: Vec<Vec2>,
    /// Smallest gap between any two discs at the end of a step so far (negative: overlap).
    min_gap: f64,
    /// Smallest gap over the whole of each step, CrowdNav's continuous measure (never larger).
    min_swept_gap: f64,
}

impl Crowd {
    fn new(starts: &[Vec2], goals: &[Vec2], obstacles: Obstacles) -> Self {
        let mut world = OrcaWorld::new(OrcaParams::default(), obstacles);
        for &s in starts {
            world.add_agent(OrcaAgent::at_rest(s, RADIUS, V_PREF));
        }
        Self { world, goals: goals.to_vec(), min_gap: f64::INFINITY, min_swept_gap: f64::INFINITY }
    }

    fn step(&mut self) {
        for i in 0..self.world.len() {
            let pref = clamp_norm(self.goals[i] - self.world.agent(i).position, V_PREF);
            self.world.set_pref_velocity(i, pref);
        }
        let before: Vec<OrcaAgent> = self.world.agents().to_vec();
        self.world.step(DT);
        for a in self.world.agents() {
            assert_valid_velocity(a.velocity, a.max_speed);
        }
        // Continuous check over the step, as CrowdNav's collision test does.
        for i in 0..before.len() {
            for j in i + 1..before.len() {
                let gap = closest_approach(
                    before[i].position,
                    self.world.agent(i).velocity,
                    before[j].position,
                    self.world.agent(j).velocity,
                    DT,
                ) - before[i].radius
                    - before[j].radius;
                self.min_swept_gap = self.min_swept_gap.min(gap);
                let (a, b) = (self.world.agent(i), self.world.agent(j));
                self.min_gap = self.min_gap.min((a.position - b.position).norm() - a.radius - b.radius);
            }
        }
    }

    fn position(&self, i: usize) -> Vec2 {
        self.world.agent(i).position
    }

    fn all_at_goal(&self, tolerance: f64) -> bool {
        (0..self.world.len()).all(|i| (self.position(i) - self.goals[i]).norm() < tolerance)
    }
}

fn on_circle(n: usize, radius: f64) -> Vec<Vec2> {
    (0..n)
        .map(|i| {
            Vec2::new((2.0 * PI * i as f64 / n as f64).cos(), (2.0 * PI * i as f64 / n as f64).sin()) * radius
        })
        .collect()
}

/// CrowdNav's circle crossing: random angles, up to 0.25 m of noise per coordinate, no two
/// starts (or a start and a goal) closer than 0.8 m; each goal is the start's antipode.
fn crowdnav_circle(seed: u64, n: usize, radius: f64) -> Vec<Vec2> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut starts: Vec<Vec2> = Vec::with_capacity(n);
    while starts.len() < n {
        let angle = rng.random::<f64>() * 2.0 * PI;
        let noise = Vec2::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5);
        let p = Vec2::new(angle.cos(), angle.sin()) * radius + noise;
        if starts.iter().all(|q| (p - q).norm() >= 0.8 && (p + q).norm() >= 0.8) {
            starts.push(p);
        }
    }
    starts
}

/// The square's corners, each moved by up to `noise` per coordinate.
fn noisy_square(seed: u64, half: f64, noise: f64) -> Vec<Vec2> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    square_corners(half)
        .into_iter()
        .map(|c| c + Vec2::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5) * (2.0 * noise))
        .collect()
}

fn antipodes(points: &[Vec2]) -> Vec<Vec2> {
    points.iter().map(|p| -p).collect()
}

fn square_corners(half: f64) -> Vec<Vec2> {
    vec![Vec2::new(-half, -half), Vec2::new(half, -half), Vec2::new(half, half), Vec2::new(-half, half)]
}

/// Steps `crowd` and asserts that after step `k` every agent is within `tol` of `expected[k]`.
fn assert_follows(crowd: &mut Crowd, reference: &[(usize, &[[f64; 2]])], tol: f64) {
    let mut done = 0;
    for &(step, expected) in reference {
        while done < step {
            crowd.step();
            done += 1;
        }
        for (i, e) in expected.iter().enumerate() {
            let d = (crowd.position(i) - Vec2::new(e[0], e[1])).norm();
            assert!(d < tol, "step {step} agent {i}: {:?} vs RVO2 {e:?} ({d:e} m apart)", crowd.position(i));
        }
    }
}

const HEAD_ON_RVO2: &[(usize, &[[f64; 2]])] = &[
    (10, &[[-2.510146, -0.141748], [2.510146, 0.141748]]),
    (20, &[[-0.027176, -0.298880], [0.027176, 0.298880]]),
    (30, &[[2.465595, -0.166794], [-2.465595, 0.166794]]),
    (40, &[[4.667486, -0.021883], [-4.667486, 0.021883]]),
    (60, &[[4.998945, -0.000069], [-4.998945, 0.000069]]),
];

#[test]
fn two_agents_head_on_swap_places_without_touching_and_reach_their_goals() {
    let starts = [Vec2::new(-5.0, 0.0), Vec2::new(5.0, 0.0)];
    let mut crowd = Crowd::new(&starts, &antipodes(&starts), Obstacles::none());
    for _ in 0..80 {
        crowd.step();
    }
    assert!(crowd.min_swept_gap >= -1e-9, "discs overlapped by {} m", -crowd.min_swept_gap);
    assert!(crowd.all_at_goal(0.01));
}

#[test]
fn head_on_paths_mirror_each_other_and_follow_rvo2() {
    let starts = [Vec2::new(-5.0, 0.0), Vec2::new(5.0, 0.0)];
    let mut crowd = Crowd::new(&starts, &antipodes(&starts), Obstacles::none());
    // Both pass on their right, exactly point-symmetric.
    for _ in 0..60 {
        crowd.step();
        assert!((crowd.position(0) + crowd.position(1)).norm() < 1e-12);
    }
    let mut crowd = Crowd::new(&starts, &antipodes(&starts), Obstacles::none());
    assert_follows(&mut crowd, HEAD_ON_RVO2, 1e-4);
}

/// Steps `crowd` until every agent is within its radius of its goal; the step count, or a panic
/// naming `what` after 50 simulated seconds.
fn run_to_goals(crowd: &mut Crowd, what: &str) -> usize {
    let mut steps = 0;
    while !crowd.all_at_goal(RADIUS) {
        crowd.step();
        steps += 1;
        assert!(steps <= 200, "{what}: not every agent reached its goal in 50 s");
    }
    steps
}

#[test]
fn four_agents_on_a_square_swap_corners_without_overlap() {
    // Corners moved by up to 25 cm, as CrowdNav's placement noise does: the exact square is
    // a deadlock (next test).
    for seed in 0..5 {
        let starts = noisy_square(seed, 3.0, 0.25);
        let mut crowd = Crowd::new(&starts, &antipodes(&starts), Obstacles::none());
        run_to_goals(&mut crowd, &format!("seed {seed}"));
        assert!(crowd.min_swept_gap >= -1e-9, "seed {seed}: discs overlapped by {} m", -crowd.min_swept_gap);
    }
}

#[test]
fn perfectly_symmetric_swaps_deadlock_exactly_as_rvo2_does() {
    // Without a perturbation RVO2 itself jams the 4-agent swap and the 10-agent circle near the
    // centre; reproducing that is part of matching its semantics (and why the other tests add noise).
    let starts = square_corners(3.0);
    let mut crowd = Crowd::new(&starts, &antipodes(&starts), Obstacles::none());
    let swap_rvo2: &[(usize, &[[f64; 2]])] = &[
        (10, &[[-1.916590, -1.916590], [1.916590, -1.916590], [1.916590, 1.916590], [-1.916590, 1.916590]]),
        (30, &[[-0.879525, -0.879525], [0.879525, -0.879525], [0.879525, 0.879525], [-0.879525, 0.879525]]),
        (60, &[[-0.424388, -0.424388], [0.424388, -0.424388], [0.424388, 0.424388], [-0.424388, 0.424388]]),
    ];
    assert_follows(&mut crowd, swap_rvo2, 1e-4);

    let starts = on_circle(10, 4.0);
    let mut crowd = Crowd::new(&starts, &antipodes(&starts), Obstacles::none());
    #[rustfmt::skip]
    let circle_rvo2: &[(usize, &[[f64; 2]])] = &[
        (10, &[[2.784502, 0.0], [2.252710, 1.636689], [0.860458, 2.648219], [-0.860458, 2.648219], [-2.252710, 1.636689],
               [-2.784502, 0.0], [-2.252710, -1.636689], [-0.860458, -2.648219], [0.860458, -2.648219], [2.252710, -1.636689]]),
        (30, &[[1.621000, 0.0], [1.311416, 0.952800], [0.500916, 1.541662], [-0.500917, 1.541662], [-1.311416, 0.952800],
               [-1.621000, 0.0], [-1.311416, -0.952800], [-0.500916, -1.541662], [0.500916, -1.541662], [1.311416, -0.952800]]),
        (60, &[[1.110374, 0.0], [0.898311, 0.652662], [0.343124, 1.056029], [-0.343125, 1.056029], [-0.898311, 0.652661],
               [-1.110374, 0.0], [-0.898311, -0.652662], [-0.343124, -1.056029], [0.343125, -1.056029], [0.898311, -0.652661]]),
    ];
    assert_follows(&mut crowd, circle_rvo2, 1e-4);
    assert!(crowd.min_swept_gap >= -1e-9);
}

#[test]
fn ten_agents_on_circles_of_radius_4_to_6_reach_their_antipodes() {
    let mut worst_gap = f64::INFINITY;
    for radius in [4.0, 5.0, 6.0] {
        for seed in 0..3 {
            let starts = crowdnav_circle(seed, 10, radius);
            let mut crowd = Crowd::new(&starts, &antipodes(&starts), Obstacles::none());
            run_to_goals(&mut crowd, &format!("radius {radius}, seed {seed}"));
            worst_gap = worst_gap.min(crowd.min_gap);
        }
    }
    // ORCA in discrete time is not overlap-free when the 3-D fallback runs: on radius 6, seed 1,
    // RVO2 2.0 itself ends a step with two discs 1.89 cm into each other, and so do we.
    assert!(worst_gap > -0.02, "overlap of {} m", -worst_gap);
    assert!(worst_gap < -0.01, "the RVO2 overlap on radius 6, seed 1 is gone: {worst_gap}");
}

#[test]
fn crowdnavs_extra_centimetre_of_planning_radius_keeps_circle_crossers_apart() {
    // CrowdNav hands RVO2 each human's radius plus 0.01 m; with it the true discs stay apart.
    for radius in [4.0, 5.0, 6.0] {
        for seed in 0..3 {
            let starts = crowdnav_circle(seed, 10, radius);
            let mut crowd = Crowd::new(&starts, &antipodes(&starts), Obstacles::none());
            let mut world = OrcaWorld::new(OrcaParams::default(), Obstacles::none());
            for &p in &starts {
                world.add_agent(OrcaAgent::at_rest(p, RADIUS + 0.01, V_PREF));
            }
            crowd.world = world;
            run_to_goals(&mut crowd, &format!("radius {radius}, seed {seed}"));
            // Gaps were measured with the planning radius; the true discs have 2 cm more room.
            assert!(crowd.min_gap + 0.02 >= 0.0, "radius {radius}, seed {seed}: {}", crowd.min_gap + 0.02);
        }
    }
}

#[test]
fn ten_humans_circling_for_1000_steps_never_overlap_by_more_than_a_centimetre() {
    let starts = crowdnav_circle(1000, 10, 5.0);
    let mut crowd = Crowd::new(&starts, &antipodes(&starts), Obstacles::none());
    let mut arrivals = 0;
    for _ in 0..1000 {
        crowd.step();
        for i in 0..crowd.world.len() {
            // A human who arrives turns round and heads for the antipode of its goal.
            if (crowd.position(i) - crowd.goals[i]).norm() < RADIUS {
                crowd.goals[i] = -crowd.goals[i];
                arrivals += 1;
            }
        }
        let agents = crowd.world.agents();
        for i in 0..agents.len() {
            for j in i + 1..agents.len() {
                let d = (agents[i].position - agents[j].position).norm();
                assert!(d >= agents[i].radius + agents[j].radius - 0.01, "humans {i} and {j} {d} m apart");
            }
        }
    }
    assert!(arrivals >= 30, "the crowd jammed: only {arrivals} arrivals");
}

#[test]
fn a_lone_agent_moves_at_its_preferred_velocity_clamped_to_max_speed() {
    let mut scratch = OrcaScratch::new();
    let params = OrcaParams::default();
    let mut me = OrcaAgent::at_rest(Vec2::new(1.0, 2.0), RADIUS, 1.2);
    me.pref_velocity = Vec2::new(0.3, -0.4);
    assert_eq!(compute_velocity(&me, &[], &Obstacles::none(), &params, DT, &mut scratch), me.pref_velocity);
    me.pref_velocity = Vec2::new(3.0, 4.0);
    let v = compute_velocity(&me, &[], &Obstacles::none(), &params, DT, &mut scratch);
    assert!((v - Vec2::new(0.72, 0.96)).norm() < 1e-12, "{v:?}");
    // A neighbour beyond neighbor_dist changes nothing.
    let far =
        OrcaAgent { velocity: Vec2::new(-1.0, 0.0), ..OrcaAgent::at_rest(Vec2::new(12.0, 2.0), RADIUS, 1.0) };
    assert_eq!(compute_velocity(&me, &[far], &Obstacles::none(), &params, DT, &mut scratch), v);
}

fn unit_square_obstacle() -> (Vec<Vec2>, Obstacles) {
    let square = square_corners(1.0);
    let obstacles = Obstacles::new(std::slice::from_ref(&square)).unwrap();
    (square, obstacles)
}

/// Distance from `p` to the square's boundary, negative inside.
fn signed_distance_to_square(square: &[Vec2], p: Vec2) -> f64 {
    let d = (0..4)
        .map(|k| dist_sq_point_segment(square[k], square[(k + 1) % 4], p))
        .fold(f64::INFINITY, f64::min)
        .sqrt();
    if p.x.abs() < 1.0 && p.y.abs() < 1.0 { -d } else { d }
}

#[test]
fn an_agent_walks_around_a_square_obstacle_without_entering_it() {
    let (square, obstacles) = unit_square_obstacle();
    // The straight line to the goal crosses the square.
    let mut crowd = Crowd::new(&[Vec2::new(-0.5, -4.0)], &[Vec2::new(1.5, 4.0)], obstacles);
    let mut closest = f64::INFINITY;
    for _ in 0..80 {
        crowd.step();
        closest = closest.min(signed_distance_to_square(&square, crowd.position(0)));
    }
    assert!(closest >= RADIUS - 1e-9, "came within {closest} m of the square");
    assert!(crowd.all_at_goal(0.01), "ended at {:?}", crowd.position(0));
}

#[test]
fn the_obstacle_detour_follows_rvo2() {
    let (_, obstacles) = unit_square_obstacle();
    let mut crowd = Crowd::new(&[Vec2::new(-0.5, -4.0)], &[Vec2::new(1.5, 4.0)], obstacles);
    let rvo2: &[(usize, &[[f64; 2]])] = &[
        (8, &[[-0.032115, -3.090904]]),
        (16, &[[0.973714, -1.588875]]),
        (24, &[[1.374230, 0.210199]]),
        (32, &[[1.440567, 2.209099]]),
        (48, &[[1.499168, 3.974930]]),
    ];
    assert_follows(&mut crowd, rvo2, 1e-4);
}

#[test]
fn a_wall_segment_stops_an_agent_walking_straight_at_it() {
    let wall = Obstacles::new(&[vec![Vec2::new(-2.0, 0.0), Vec2::new(2.0, 0.0)]]).unwrap();
    let mut crowd = Crowd::new(&[Vec2::new(0.0, -3.0)], &[Vec2::new(0.0, 3.0)], wall);
    for _ in 0..200 {
        crowd.step();
        assert!(crowd.position(0).y <= -RADIUS + 1e-9, "crossed into the wall: {:?}", crowd.position(0));
    }
}

#[test]
fn an_agent_boxed_in_by_overlapping_neighbours_gets_a_finite_velocity_within_max_speed() {
    let mut scratch = OrcaScratch::new();
    let params = OrcaParams::default();
    let mut me = OrcaAgent::at_rest(Vec2::zeros(), RADIUS, 1.0);
    me.pref_velocity = Vec2::new(1.0, 0.0);
    me.velocity = Vec2::new(0.8, 0.1);
    // Eight neighbours on a 0.4 m ring, all overlapping `me` and rushing inward: no velocity
    // satisfies every half-plane, so the 3-D program has to take over.
    let ring: Vec<OrcaAgent> = on_circle(8, 0.4)
        .into_iter()
        .map(|p| OrcaAgent { velocity: -p * 2.0, ..OrcaAgent::at_rest(p, RADIUS, 1.0) })
        .collect();
    let (_, obstacles) = unit_square_obstacle();
    for obstacles in [Obstacles::none(), obstacles] {
        let v = compute_velocity(&me, &ring, &obstacles, &params, DT, &mut scratch);
        assert_valid_velocity(v, me.max_speed);
    }
    // The same agents stepping together untangle without a non-finite or over-fast velocity.
    let mut world = OrcaWorld::new(params, Obstacles::none());
    world.add_agent(me);
    for a in &ring {
        world.add_agent(*a);
    }
    for _ in 0..40 {
        world.step(DT);
        for a in world.agents() {
            assert_valid_velocity(a.velocity, a.max_speed);
        }
    }
}

#[test]
fn compute_velocity_among_equals_compute_velocity_on_the_others() {
    let agents: Vec<OrcaAgent> = (0..6)
        .map(|k| OrcaAgent {
            velocity: Vec2::new(0.5, -0.2 * k as f64),
            pref_velocity: Vec2::new(-1.0, 0.3),
            ..OrcaAgent::at_rest(Vec2::new(k as f64 * 0.9, (k % 2) as f64), RADIUS, 1.0)
        })
        .collect();
    let params = OrcaParams::default();
    let mut scratch = OrcaScratch::new();
    for i in 0..agents.len() {
        let others: Vec<OrcaAgent> =
            agents.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, a)| *a).collect();
        let a = compute_velocity_among(&agents, i, &Obstacles::none(), &params, DT, &mut scratch);
        let b = compute_velocity(&agents[i], &others, &Obstacles::none(), &params, DT, &mut scratch);
        assert_eq!(a, b);
    }
}

/// RVO2 2.0 one-step velocities (double-precision build) for random scenes among a square, a
/// non-convex L, a wall segment and a triangle: agents may overlap each other, several need the
/// 3-D fallback, and scenes 150, 191 and 244 depend on RVO2's obstacle-tree edge splitting and
/// tie order. Each line: `px py vx vy pref_x pref_y radius max_speed new_vx new_vy`.
const RVO2_SCENES: &str = "
# scene 0
5.3740234375 -1.26171875 -0.8115234375 0.166015625 1.2294921875 -0.85546875 0.21484375 1.3212890625 1.0845828257847276 -0.75464222032360728
-4.96875 -0.982421875 -0.8818359375 0.130859375 1.3427734375 0.3916015625 0.2724609375 1.05078125 -0.23919835713901505 -0.038554070715077805
0.99609375 -5.2578125 -0.5576171875 0.11328125 -1.1005859375 -0.2421875 0.3759765625 0.5498046875 -0.53695770634103746 -0.11815928231816973
0.72265625 2.18359375 -0.6240234375 -0.8046875 0.63671875 0.193359375 0.23046875 1.0712890625 -0.94447316155963379 -0.50559934980741295
1.427734375 -0.04296875 -0.068359375 0.8466796875 -0.4150390625 -0.7548828125 0.359375 1.27734375 -0.028701894557528425 0.44279411960027754
-3.8427734375 3.3583984375 -0.009765625 -0.3134765625 -0.1533203125 0.3271484375 0.224609375 0.7998046875 -0.1533203125 0.3271484375
# scene 1
-4.5830078125 -0.982421875 -0.0224609375 -0.921875 0.5048828125 0.7939453125 0.4267578125 0.65234375 0.14508602235322998 0.34686166892967435
0.8759765625 4.505859375 0.1884765625 0.16015625 -0.1318359375 1.01953125 0.2939453125 1.1953125 -0.1318359375 1.01953125
# scene 2
-0.310546875 1.9697265625 0.2939453125 0.986328125 0.9658203125 -0.646484375 0.2177734375 1.201171875 0.6981824858290353 0.066127960311178471
-1.3701171875 2.0234375 -0.6640625 -0.765625 -1.3232421875 0.8046875 0.20703125 0.9619140625 -0.9582161764680388 -0.084264006492845517
-4.4482421875 -3.0283203125 -0.8388671875 -0.1015625 0.1484375 1.150390625 0.3173828125 1.37109375 -0.79286629800012287 0.7380032679814138
3.8310546875 4.3681640625 -0.2822265625 0.7685546875 1.373046875 -1.046875 0.283203125 0.9150390625 0.8568124543600012 -0.32119916555693268
-3.8857421875 -3.216796875 0.1787109375 -0.474609375 -1.4873046875 -0.2431640625 0.26953125 0.9853515625 -0.45126938264541144 -0.61972511436816435
# scene 3
1.3173828125 -2.1767578125 0.900390625 0.3095703125 0.7197265625 -0.1298828125 0.2373046875 1.359375 0.7197265625 -0.1298828125
4.4521484375 5.4228515625 -0.2041015625 -0.2119140625 -0.0556640625 -0.298828125 0.404296875 1.0595703125 -0.0556640625 -0.298828125
-3.712890625 5.81640625 0.201171875 -0.794921875 0.2001953125 0.109375 0.33203125 0.6103515625 0.12638310514031131 -0.23078665660323389
-5.15625 -3.5048828125 0.9111328125 0.2041015625 -0.0771484375 -1.154296875 0.3125 1.134765625 -0.29429155486583003 -0.058306522008693462
-0.1435546875 5.7333984375 -0.7119140625 0.4990234375 0.720703125 -0.064453125 0.34375 0.8115234375 0.024848125113246217 0.31252389245849599
2.3046875 0.1962890625 -0.2763671875 0.3798828125 1.2421875 0.7744140625 0.26171875 1.4521484375 0.087649263856735216 0.38214334730465571
# scene 4
5.7421875 4.3603515625 -0.2666015625 -0.666015625 0.8154296875 0.09765625 0.4091796875 0.7607421875 0.39957433664148345 0.11725339698399406
3.3486328125 -2.0439453125 0.9697265625 0.705078125 0.91796875 0.955078125 0.2666015625 1.3115234375 0.92347816628221036 0.93127965913138167
2.87890625 -3.279296875 -0.9423828125 -0.9443359375 -0.662109375 -0.72265625 0.35546875 0.85546875 -0.57790689442086873 -0.63075383756849979
2.310546875 5.478515625 0.9765625 0.91015625 -0.40625 -0.8388671875 0.333984375 1.4375 -0.29486968915250233 0.19226546391177637
-3.2783203125 -3.6396484375 0.80078125 0.6806640625 -0.0615234375 0.458984375 0.26171875 1.1240234375 -0.0615234375 0.458984375
# scene 5
1.7177734375 4.015625 0.4228515625 -0.6015625 1.1669921875 -0.1982421875 0.236328125 0.888671875 0.20917968750000002 -0.6422859470854575
1.6298828125 -4.958984375 -0.0732421875 0.486328125 -1.2451171875 -1.0234375 0.4833984375 1.2216796875 -0.10473819808409987 0.10577401885316692
5.9169921875 -5.6689453125 0.3115234375 0.2236328125 0.2880859375 -0.0771484375 0.376953125 0.9658203125 0.2880859375 -0.0771484375
5.25 -4.12890625 0.5986328125 0.453125 -1.19140625 0.748046875 0.3642578125 0.521484375 0.052681305355557609 0.45007448616844992
-4.3291015625 5.8388671875 -0.9443359375 -0.57421875 0.00390625 0.791015625 0.2587890625 1.3740234375 -0.65084863647338742 0.67012586681038
-2.087890625 0.5322265625 0.4794921875 0.794921875 0.4873046875 0.9453125 0.4501953125 0.560546875 0.39211690197789922 0.40057101025351322
0.201171875 3.92578125 -0.6962890625 0.021484375 1.1181640625 0.8291015625 0.4638671875 0.630859375 0.11772591653612441 0.61977750814394672
1.302734375 3.3125 0.23828125 -0.759765625 -1.314453125 0.546875 0.2451171875 0.6416015625 0.17348253880372722 -0.58141556934432526
3.318359375 4.5986328125 -0.916015625 -0.8046875 -0.1435546875 -1.416015625 0.216796875 0.69140625 -0.55617376049255951 -0.41074730757319344
4.728515625 -5.2392578125 0.2119140625 -0.6015625 -0.66796875 0.0244140625 0.2978515625 1.4736328125 -0.42870847928564831 -0.27805677833184927
-3.0283203125 0.2783203125 0.845703125 0.78515625 -0.892578125 -0.1572265625 0.462890625 1.427734375 0.84351702301183717 0.63555399236136534
-2.2080078125 2.0537109375 -0.39453125 -0.7548828125 0.8310546875 1.318359375 0.328125 0.712890625 -0.39162767496521106 -0.24601996460082604
1.7216796875 -1.60546875 -0.064453125 0.4931640625 -1.2177734375 1.1552734375 0.2763671875 0.6376953125 -0.089062500000000017 0.63144531250000002
# scene 6
5.87890625 3.9892578125 0.03125 -0.3212890625 -0.9130859375 -0.5439453125 0.248046875 0.931640625 -0.3195876664267856 -0.42823016432737959
2.666015625 -5.7666015625 -0.9638671875 -0.3369140625 0.3720703125 0.037109375 0.3662109375 0.9404296875 0.3720703125 0.037109375
-5.228515625 5.8212890625 -0.7900390625 -0.46875 -1.380859375 0.8369140625 0.4365234375 1.4716796875 -1.2585653220052662 0.76279383377546905
# scene 7
3.0693359375 3.8369140625 0.8916015625 -0.1884765625 0.109375 0.0439453125 0.455078125 1.17578125 0.109375 0.0439453125
-0.064453125 -2.0751953125 -0.6337890625 0.791015625 -0.693359375 -1.44921875 0.2841796875 1.2998046875 -0.47816891744430179 -0.25566576332221203
-4.9375 -2.873046875 -0.470703125 -0.7568359375 -1.4658203125 1.4833984375 0.3828125 0.72265625 -0.65569392889543654 0.30380508105317894
-0.9873046875 4.9853515625 0.4189453125 0.8759765625 1.4072265625 -0.7138671875 0.38671875 0.54296875 0.5313139178747277 -0.11189541612224208
-3.826171875 5.1865234375 -0.587890625 -0.1083984375 0.5166015625 -0.6884765625 0.388671875 1.03125 -0.1496172790753344 -0.16703184574584701
# scene 8
-5.7822265625 -2.994140625 0.1025390625 -0.62109375 -0.076171875 1.3037109375 0.205078125 1.2333984375 -0.84142693494008569 0.50464727393002318
-4.724609375 3.8271484375 0.6689453125 -0.2138671875 0.0205078125 0.5634765625 0.330078125 0.9951171875 -0.018005736194651401 0.44577581935732685
5.7890625 -1.8876953125 0.271484375 -0.1904296875 -0.45703125 -1.3369140625 0.44921875 1.20703125 0.097516517346815601 -1.0145345993821155
-4.4423828125 -5.1513671875 -0.673828125 -0.8310546875 1.0234375 1.111328125 0.421875 0.755859375 -0.36173819538656499 -0.63623890675162498
2.046875 -2.6171875 -0.0810546875 -0.6845703125 -0.162109375 -0.7099609375 0.2724609375 0.79296875 -0.162109375 -0.7099609375
5.541015625 5.671875 0.931640625 -0.380859375 -0.4306640625 -1.4970703125 0.3642578125 0.744140625 0.70658956772441195 -0.2334019120710436
-1.4208984375 -0.3046875 0.009765625 -0.990234375 -0.70703125 -1.23046875 0.3505859375 0.701171875 -0.1530469879110633 -0.68426502013647206
-1.2060546875 -5.5 -0.5341796875 0.1708984375 0.087890625 0.751953125 0.20703125 0.8046875 -0.3534574733777035 0.19914275739506104
1.890625 2.591796875 -0.34765625 0.9697265625 -1.0517578125 0.6728515625 0.4638671875 0.8896484375 -0.63067557488425685 0.62747323575639746
1.71875 -5.474609375 0.2548828125 0.4677734375 0.9365234375 -1.08203125 0.4501953125 1.3916015625 0.69379957092837874 -1.099323827373901
4.01953125 3.65625 0.7861328125 0.3662109375 0.580078125 -0.810546875 0.4482421875 1.083984375 0.76275249586608895 -0.29835627752074834
-5.6259765625 -4.4033203125 0.671875 0.1171875 0.3837890625 0.37890625 0.30859375 0.6044921875 0.53117118977711164 0.28856190306293522
2.16796875 -0.12890625 0.49609375 0.005859375 0.10546875 0.4775390625 0.201171875 1.2978515625 0.063062365715034915 -0.0055358840968062293
# scene 9
3.7109375 4.1533203125 -0.5380859375 0.2998046875 -0.119140625 1.0361328125 0.2705078125 1.2568359375 -0.119140625 1.0361328125
-5.0791015625 4.92578125 0.265625 -0.603515625 0.298828125 -0.5048828125 0.2861328125 0.546875 0.14136327324484219 -0.52828845397425084
# scene 10
2.9189453125 -2.3466796875 -0.87890625 -0.462890625 0.515625 0.576171875 0.3701171875 0.5126953125 -0.43892243502244038 -0.26495958086743021
2.1083984375 -2.509765625 -0.0673828125 -0.7626953125 1.1806640625 -0.90234375 0.3544921875 0.96484375 -0.19236909368769001 -0.94547215385110062
5.7373046875 5.2353515625 0.6396484375 0.9365234375 -0.1513671875 -0.6943359375 0.205078125 0.958984375 -0.16796523897985971 0.41563490744049197
-3.482421875 5.3466796875 -0.716796875 0.0478515625 1.3583984375 -1.1025390625 0.263671875 1.0810546875 -0.10295441725777615 -0.0040433469753728968
4.642578125 2.4404296875 -0.02734375 -0.9501953125 -1.4892578125 -0.025390625 0.26953125 1.3974609375 0.054859317832555932 -0.12094074200246763
-0.5908203125 -2.376953125 -0.3681640625 0.6806640625 -1.4951171875 0.751953125 0.2421875 0.84375 -0.75378463476020052 0.37910788292968933
4.0693359375 -4.5595703125 0.802734375 -0.419921875 -0.3837890625 -0.3212890625 0.4775390625 1.212890625 0.25502380081589049 -0.38405724188218432
5.9853515625 1.0703125 -0.44921875 -0.9033203125 -1.1953125 1.00390625 0.30859375 0.927734375 -0.43609241702805224 -0.8188494821194382
-2.572265625 5.2275390625 0.021484375 -0.6201171875 -0.3798828125 1.3681640625 0.2744140625 0.765625 0.34757036696268445 0.68218507799161432
4.611328125 3.7431640625 0.8818359375 0.0986328125 0.6591796875 -1.3515625 0.3896484375 1.4130859375 0.9946406945474644 -0.86509687351369213
2.7880859375 -0.58984375 -0.427734375 -0.90234375 1.2802734375 -1.1181640625 0.42578125 1.14453125 -0.17422210004086489 -0.78878345871343214
# scene 11
-2.9306640625 2.865234375 -0.5224609375 -0.033203125 0.5068359375 -1.140625 0.3955078125 0.90625 -0.22312500000000002 -0.16734375000000004
1.71875 -5.09765625 0.1005859375 -0.09375 -0.501953125 0.77734375 0.3505859375 1.3115234375 -0.29331796433925333 0.16937821157302155
-3.0712890625 -3.9033203125 -0.263671875 0.619140625 -0.8935546875 -1.439453125 0.3671875 0.8193359375 -0.4321226120727284 -0.69611883081442794
4.447265625 -1.40625 -0.4599609375 0.50390625 -0.005859375 0.22265625 0.423828125 0.7099609375 -0.10435937895217837 0.065343864901797083
-1.6787109375 2.2412109375 0.697265625 -0.814453125 1.1904296875 -0.3466796875 0.3583984375 1.2900390625 0.13212907002811367 -0.042647222164721194
1.7490234375 -0.818359375 0.9365234375 -0.7451171875 -0.224609375 0.791015625 0.2939453125 1.314453125 0.53018368984404862 -0.50718483207878762
3.6513671875 5.619140625 0.8603515625 0.8564453125 0.083984375 -0.095703125 0.3466796875 0.5732421875 0.21967523309473269 0.10969334800159793
-0.6123046875 3.3974609375 0.943359375 -0.7822265625 0.9765625 0.6025390625 0.267578125 0.65234375 0.55517330260584585 0.34254192770780689
# scene 150
-3.0048828125 4.4443359375 0.7568359375 -0.853515625 0.2880859375 1.38671875 0.474609375 1.4482421875 1.1222951431215282 -0.47845184093998938
5.4638671875 3.01953125 -0.796875 0.2216796875 -0.8828125 1.080078125 0.3369140625 1.4833984375 -0.8196873639067489 0.31408860270173317
-4.9443359375 4.462890625 0.3134765625 -0.1044921875 -1.34375 0.51171875 0.478515625 0.6015625 0.040752997030056262 0.60018050171537407
4.2197265625 -3.2392578125 -0.8193359375 -0.7509765625 0.3037109375 -1.154296875 0.2568359375 1.314453125 0.3037109375 -1.154296875
-3.4287109375 2.5927734375 0.8388671875 0.373046875 -0.3525390625 0.7685546875 0.3779296875 0.576171875 0.4609375 0.34570312500000006
-4.796875 4.275390625 -0.3193359375 0.0126953125 1.080078125 0.765625 0.4931640625 0.8154296875 -0.28161920856424222 -0.76525564135391866
-1.615234375 3.8623046875 0.904296875 0.998046875 0.9208984375 -1.154296875 0.201171875 1.3466796875 0.77398730067877153 0.58221195273809623
0.17578125 5.919921875 0.908203125 -0.7197265625 1.009765625 0.53125 0.38671875 1.4248046875 1.0644972249477984 -0.94705546595772794
5.5205078125 5.7998046875 -0.767578125 -0.3388671875 1.064453125 -1.400390625 0.3798828125 1.0537109375 0.29486903073919035 -0.17042523787894381
-5.39453125 -4.8056640625 0.876953125 -0.6611328125 -0.87109375 0.4736328125 0.2763671875 1.013671875 -0.61237386319730203 -0.61100374858633211
-3.2451171875 -4.9892578125 -0.4326171875 0.515625 -1.0703125 1.2646484375 0.35546875 1.244140625 -0.80374160138317896 0.94967643594089113
1.5546875 -2.4462890625 -0.892578125 -0.2724609375 0.810546875 -1.1455078125 0.40625 0.6337890625 -0.48702681530412034 -0.027984277132895655
# scene 191
0.42578125 4.095703125 0.7998046875 -0.958984375 0.6025390625 0.8798828125 0.4970703125 0.591796875 0.39233225894704044 0.4430563619329686
-1.3828125 4.681640625 -0.4384765625 -0.681640625 -1.271484375 0.1240234375 0.4296875 0.998046875 -0.9933325362838904 0.096891883339519258
# scene 244
2.810546875 3.6337890625 0.36328125 -0.5791015625 -0.697265625 1.3271484375 0.4384765625 0.896484375 0.67324670763360317 -0.17203031492097257
4.212890625 5.34375 -0.275390625 -0.2060546875 1.2822265625 0.7353515625 0.365234375 1.2099609375 -0.054644347582285299 0.11140583483866726
5.2744140625 -4.185546875 0.853515625 0.6376953125 1.1572265625 -0.70703125 0.32421875 1.41796875 1.1572265625 -0.70703125
2.5673828125 -4.734375 -0.1337890625 -0.611328125 -0.271484375 0.51171875 0.337890625 0.51171875 0.060618256784063858 0.18518334272866896
2.111328125 4.5849609375 -0.3330078125 -0.1611328125 -0.73828125 1.0302734375 0.48046875 0.806640625 -0.46984922540808582 0.65567583704435262
1.78125 -2.48046875 -0.8154296875 0.9833984375 -1.06640625 -0.875 0.283203125 1.2607421875 -0.12554868840996164 0.88241698101756016
3.1259765625 4.9365234375 0.01953125 -0.75 0.138671875 -0.8056640625 0.2470703125 1.439453125 -0.099022334654638305 -0.77530566766888753
1.771484375 1.5380859375 0.724609375 0.349609375 0.6884765625 1.1064453125 0.4501953125 1.419921875 0.73972128967064987 0.6355043043118207
5.2880859375 5.537109375 0.228515625 0.0908203125 -0.232421875 -0.0048828125 0.2587890625 0.7119140625 -0.12017915006501917 0.047503224293886731
-3.5029296875 -0.990234375 0.412109375 -0.794921875 -0.87109375 -0.05078125 0.3779296875 1.2529296875 -0.82284168067893726 0.0059287969894105119
3.2705078125 -2.6865234375 -0.3935546875 0.7001953125 -0.9111328125 1.0224609375 0.421875 0.7294921875 -0.36972656250000002 0.62885699535384731
0.6083984375 -5.6923828125 -0.75 -0.25390625 -0.0439453125 -0.0791015625 0.3408203125 1.041015625 -0.32018870248985681 -0.36969913264285703
";

#[test]
fn one_step_velocities_match_rvo2_on_random_scenes_with_obstacles() {
    let obstacles = Obstacles::new(&[
        square_corners(1.0),
        [(3.0, 0.0), (5.0, 0.0), (5.0, 1.0), (4.0, 1.0), (4.0, 2.0), (3.0, 2.0)]
            .map(|(x, y)| Vec2::new(x, y))
            .to_vec(),
        vec![Vec2::new(-4.0, 2.0), Vec2::new(-2.0, 3.5)],
        vec![Vec2::new(0.0, -4.0), Vec2::new(-1.0, -3.0), Vec2::new(-2.0, -4.5)],
    ])
    .unwrap();
    let params = OrcaParams::default();
    let mut scratch = OrcaScratch::new();
    let mut checked = 0;
    for scene in RVO2_SCENES.split('#').filter(|s| !s.trim().is_empty()) {
        let mut lines = scene.lines();
        let name = lines.next().unwrap().trim();
        let rows: Vec<Vec<f64>> = lines
            .filter(|l| !l.trim().is_empty())
            .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
            .collect();
        let agents: Vec<OrcaAgent> = rows
            .iter()
            .map(|r| OrcaAgent {
                position: Vec2::new(r[0], r[1]),
                velocity: Vec2::new(r[2], r[3]),
                pref_velocity: Vec2::new(r[4], r[5]),
                radius: r[6],
                max_speed: r[7],
            })
            .collect();
        for (i, r) in rows.iter().enumerate() {
            let v = compute_velocity_among(&agents, i, &obstacles, &params, DT, &mut scratch);
            assert_valid_velocity(v, agents[i].max_speed);
            let expected = Vec2::new(r[8], r[9]);
            assert!((v - expected).norm() < 1e-9, "{name}, agent {i}: {v:?} vs RVO2 {expected:?}");
            checked += 1;
        }
    }
    assert_eq!(checked, 105);
}
