//! ORCA, optimal reciprocal collision avoidance (van den Berg, Guy, Lin, Manocha, "Reciprocal
//! n-Body Collision Avoidance", 2011), with the semantics of the RVO2 2.0 library that CrowdNav's
//! humans use: the same neighbour choice, half-planes, line order, epsilon and linear programs, in
//! `f64`.
//!
//! [`compute_velocity`] is the per-agent solver the crowd environment calls for each human;
//! [`OrcaWorld`] is a plain RVO2-style simulation (everyone steps together from one snapshot) for
//! running humans alone. Deliberately not here: goals, preferred-velocity policies, collision
//! bookkeeping and randomness; those belong to the environment. Neighbour search is brute force
//! (a crowd scene has about ten agents), and a call allocates nothing once its [`OrcaScratch`] has
//! grown to the scene's size.

mod lp;
mod obstacles;

pub use lp::{EPSILON, Line};
pub use obstacles::{ObstacleError, ObstacleVertex, Obstacles};

use crate::geometry::{Vec2, clamp_norm, det, is_finite};
use lp::{lp2, lp3, unit_or};

/// Simulation-wide ORCA settings; `Default` gives CrowdNav's values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrcaParams {
    /// Other agents farther than this (centre to centre, metres) are ignored.
    pub neighbor_dist: f64,
    /// At most this many nearest agents are avoided.
    pub max_neighbors: usize,
    /// Seconds ahead that agent-agent collisions are avoided (larger is more cautious).
    pub time_horizon: f64,
    /// Seconds ahead that obstacle collisions are avoided.
    pub time_horizon_obst: f64,
}

impl Default for OrcaParams {
    fn default() -> Self {
        Self { neighbor_dist: 10.0, max_neighbors: 10, time_horizon: 5.0, time_horizon_obst: 5.0 }
    }
}

/// One disc-shaped agent as ORCA sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrcaAgent {
    pub position: Vec2,
    /// The velocity it moved with in the last step (ORCA's reciprocity relies on it).
    pub velocity: Vec2,
    /// Where it would like to go, in m/s.
    pub pref_velocity: Vec2,
    pub radius: f64,
    pub max_speed: f64,
}

impl OrcaAgent {
    /// An agent standing still at `position` with no preferred velocity yet.
    pub fn at_rest(position: Vec2, radius: f64, max_speed: f64) -> Self {
        Self { position, velocity: Vec2::zeros(), pref_velocity: Vec2::zeros(), radius, max_speed }
    }
}

/// Reusable buffers for [`compute_velocity`]; keep one per thread and pass it to every call.
#[derive(Clone, Debug, Default)]
pub struct OrcaScratch {
    lines: Vec<Line>,
    num_obstacle_lines: usize,
    projected: Vec<Line>,
    neighbors: Vec<(f64, usize)>,
    near_edges: Vec<(f64, usize)>,
}

impl OrcaScratch {
    pub fn new() -> Self {
        Self::default()
    }

    /// The ORCA lines of the last call: obstacle lines first, then one per selected neighbour.
    pub fn lines(&self) -> &[Line] {
        &self.lines
    }

    /// How many of [`Self::lines`] came from obstacles.
    pub fn num_obstacle_lines(&self) -> usize {
        self.num_obstacle_lines
    }

    /// Indices (into the slice given) of the neighbours the last call avoided, nearest first.
    pub fn neighbor_indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.neighbors.iter().map(|n| n.1)
    }
}

/// Direction of the left tangent from the origin to a disc of `radius` centred at `rel`, where
/// `leg` is the tangent's length and `dist_sq` is `|rel|^2`.
#[inline]
pub(crate) fn tangent_left(rel: Vec2, leg: f64, radius: f64, dist_sq: f64) -> Vec2 {
    Vec2::new(rel.x * leg - rel.y * radius, rel.x * radius + rel.y * leg) / dist_sq
}

/// Direction of the right tangent; see [`tangent_left`].
#[inline]
pub(crate) fn tangent_right(rel: Vec2, leg: f64, radius: f64, dist_sq: f64) -> Vec2 {
    Vec2::new(rel.x * leg + rel.y * radius, -rel.x * radius + rel.y * leg) / dist_sq
}

/// The new velocity for `me` among `neighbors` (which must not contain `me`) and `obstacles`.
///
/// `dt` is the simulation step; it only matters when discs already overlap, where ORCA resolves the
/// collision within one step. The result is always finite and no faster than `me.max_speed`
/// (non-finite input yields a standstill).
pub fn compute_velocity(
    me: &OrcaAgent,
    neighbors: &[OrcaAgent],
    obstacles: &Obstacles,
    params: &OrcaParams,
    dt: f64,
    scratch: &mut OrcaScratch,
) -> Vec2 {
    solve(me, neighbors, None, obstacles, params, dt, scratch)
}

/// [`compute_velocity`] for `agents[index]`, avoiding every other agent of the same slice. Saves
/// the caller from building a slice without `index`.
pub fn compute_velocity_among(
    agents: &[OrcaAgent],
    index: usize,
    obstacles: &Obstacles,
    params: &OrcaParams,
    dt: f64,
    scratch: &mut OrcaScratch,
) -> Vec2 {
    solve(&agents[index], agents, Some(index), obstacles, params, dt, scratch)
}

fn solve(
    me: &OrcaAgent,
    others: &[OrcaAgent],
    skip: Option<usize>,
    obstacles: &Obstacles,
    params: &OrcaParams,
    dt: f64,
    scratch: &mut OrcaScratch,
) -> Vec2 {
    let max_speed = me.max_speed.max(0.0);
    scratch.lines.clear();
    obstacles.push_lines(me, params, &mut scratch.near_edges, &mut scratch.lines);
    let num_obst_lines = scratch.lines.len();
    scratch.num_obstacle_lines = num_obst_lines;

    select_neighbors(me, others, skip, params, &mut scratch.neighbors);
    let inv_horizon = 1.0 / params.time_horizon;
    for &(_, j) in &scratch.neighbors {
        scratch.lines.push(agent_line(me, &others[j], inv_horizon, dt));
    }

    let mut v = Vec2::zeros();
    let failed = lp2(&scratch.lines, max_speed, me.pref_velocity, false, &mut v);
    if failed < scratch.lines.len() {
        lp3(&scratch.lines, num_obst_lines, failed, max_speed, &mut v, &mut scratch.projected);
    }
    // The programs stay on the disc up to rounding; the clamp makes the speed limit exact.
    if is_finite(v) { clamp_norm(v, max_speed) } else { Vec2::zeros() }
}

/// Keeps the `max_neighbors` agents nearest `me` strictly within `neighbor_dist`, sorted by
/// distance, in `out` as `(distance^2, index)`. Like RVO2, the search radius shrinks to the
/// farthest kept agent once the list is full; equal distances keep the lower index.
fn select_neighbors(
    me: &OrcaAgent,
    others: &[OrcaAgent],
    skip: Option<usize>,
    params: &OrcaParams,
    out: &mut Vec<(f64, usize)>,
) {
    out.clear();
    let max = params.max_neighbors;
    if max == 0 {
        return;
    }
    let mut range_sq = params.neighbor_dist * params.neighbor_dist;
    for (j, other) in others.iter().enumerate() {
        if skip == Some(j) {
            continue;
        }
        let dist_sq = (other.position - me.position).norm_squared();
        // A NaN distance compares as not less, so it is never kept.
        if dist_sq.partial_cmp(&range_sq) != Some(std::cmp::Ordering::Less) {
            continue;
        }
        if out.len() < max {
            out.push((dist_sq, j));
        }
        let mut k = out.len() - 1;
        while k > 0 && dist_sq < out[k - 1].0 {
            out[k] = out[k - 1];
            k -= 1;
        }
        out[k] = (dist_sq, j);
        if out.len() == max {
            range_sq = out[max - 1].0;
        }
    }
}

/// The ORCA half-plane `me` takes toward `other`: half of the smallest change of relative velocity
/// that leaves the truncated velocity obstacle (the other agent is assumed to take the other half).
fn agent_line(me: &OrcaAgent, other: &OrcaAgent, inv_horizon: f64, dt: f64) -> Line {
    let rel_pos = other.position - me.position;
    let rel_vel = me.velocity - other.velocity;
    let dist_sq = rel_pos.norm_squared();
    let combined = me.radius + other.radius;
    let combined_sq = combined * combined;

    let (direction, u) = if dist_sq > combined_sq {
        // w: from the cut-off circle's centre to the relative velocity.
        let w = rel_vel - rel_pos * inv_horizon;
        let w_len_sq = w.norm_squared();
        let dot1 = w.dot(&rel_pos);
        if dot1 < 0.0 && dot1 * dot1 > combined_sq * w_len_sq {
            // Nearest boundary is the cut-off circle (w is non-zero here since dot1 < 0).
            let w_len = w_len_sq.sqrt();
            let unit_w = w / w_len;
            (Vec2::new(unit_w.y, -unit_w.x), unit_w * (combined * inv_horizon - w_len))
        } else {
            // Nearest boundary is one of the legs.
            let leg = (dist_sq - combined_sq).sqrt();
            let direction = if det(rel_pos, w) > 0.0 {
                tangent_left(rel_pos, leg, combined, dist_sq)
            } else {
                -tangent_right(rel_pos, leg, combined, dist_sq)
            };
            (direction, direction * rel_vel.dot(&direction) - rel_vel)
        }
    } else {
        // Already overlapping: leave the cut-off circle of one time step, i.e. separate now.
        let inv_dt = 1.0 / dt;
        let w = rel_vel - rel_pos * inv_dt;
        let w_len = w.norm();
        // w = 0 is a tie RVO2 leaves undefined (NaN); moving straight apart is the natural choice.
        let unit_w = unit_or(w, -unit_or(rel_pos, Vec2::new(1.0, 0.0)));
        (Vec2::new(unit_w.y, -unit_w.x), unit_w * (combined * inv_dt - w_len))
    };
    Line { point: me.velocity + u * 0.5, direction }
}

/// A plain RVO2-style simulation: agents and static obstacles, all agents stepping together.
#[derive(Clone, Debug)]
pub struct OrcaWorld {
    params: OrcaParams,
    obstacles: Obstacles,
    agents: Vec<OrcaAgent>,
    new_velocities: Vec<Vec2>,
    scratch: OrcaScratch,
    global_time: f64,
}

impl OrcaWorld {
    pub fn new(params: OrcaParams, obstacles: Obstacles) -> Self {
        Self {
            params,
            obstacles,
            agents: Vec::new(),
            new_velocities: Vec::new(),
            scratch: OrcaScratch::new(),
            global_time: 0.0,
        }
    }

    /// Adds an agent and returns its index (indices are dense, in insertion order).
    pub fn add_agent(&mut self, agent: OrcaAgent) -> usize {
        self.agents.push(agent);
        self.new_velocities.push(Vec2::zeros());
        self.agents.len() - 1
    }

    /// Sets agent `i`'s preferred velocity for the coming steps. Panics if `i` is out of range.
    pub fn set_pref_velocity(&mut self, i: usize, pref_velocity: Vec2) {
        self.agents[i].pref_velocity = pref_velocity;
    }

    /// One step of `dt` seconds, as RVO2's `doStep`: every new velocity is computed from the same
    /// snapshot of the world, then every agent moves by its new velocity times `dt`.
    ///
    /// Panics if `dt` is not positive and finite.
    pub fn step(&mut self, dt: f64) {
        assert!(dt > 0.0 && dt.is_finite(), "time step must be positive and finite, got {dt}");
        for i in 0..self.agents.len() {
            self.new_velocities[i] =
                compute_velocity_among(&self.agents, i, &self.obstacles, &self.params, dt, &mut self.scratch);
        }
        for (agent, &v) in self.agents.iter_mut().zip(&self.new_velocities) {
            agent.velocity = v;
            agent.position += v * dt;
        }
        self.global_time += dt;
    }

    pub fn agents(&self) -> &[OrcaAgent] {
        &self.agents
    }

    /// Agent `i`. Panics if `i` is out of range.
    pub fn agent(&self, i: usize) -> &OrcaAgent {
        &self.agents[i]
    }

    pub fn len(&self) -> usize {
        self.agents.len()
    }

    pub fn is_empty(&self) -> bool {
        self.agents.is_empty()
    }

    /// Simulated seconds since creation.
    pub fn global_time(&self) -> f64 {
        self.global_time
    }

    pub fn params(&self) -> &OrcaParams {
        &self.params
    }

    pub fn obstacles(&self) -> &Obstacles {
        &self.obstacles
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn agent(x: f64, y: f64) -> OrcaAgent {
        OrcaAgent::at_rest(Vec2::new(x, y), 0.3, 1.0)
    }

    #[test]
    fn the_nearest_neighbours_are_kept_nearest_first_with_ties_to_the_lower_index() {
        let me = agent(0.0, 0.0);
        let others = [agent(3.0, 0.0), agent(0.0, 1.0), agent(-1.0, 0.0), agent(0.0, -2.0), agent(11.0, 0.0)];
        let params = OrcaParams { max_neighbors: 3, ..OrcaParams::default() };
        let mut out = Vec::new();
        select_neighbors(&me, &others, None, &params, &mut out);
        assert_eq!(out.iter().map(|n| n.1).collect::<Vec<_>>(), vec![1, 2, 3]);
        select_neighbors(&me, &others, Some(1), &params, &mut out);
        assert_eq!(out.iter().map(|n| n.1).collect::<Vec<_>>(), vec![2, 3, 0]);
    }

    #[test]
    fn agents_beyond_neighbor_dist_are_ignored() {
        let me = agent(0.0, 0.0);
        let others = [agent(10.0, 0.0), agent(12.0, 0.0)];
        let mut out = Vec::new();
        select_neighbors(&me, &others, None, &OrcaParams::default(), &mut out);
        assert!(out.is_empty(), "neighbor_dist is exclusive, as in RVO2");
    }

    #[test]
    fn two_agents_approaching_take_opposite_halves_of_the_avoidance() {
        let mut a = agent(-2.0, 0.0);
        let mut b = agent(2.0, 0.0);
        a.velocity = Vec2::new(1.0, 0.0);
        b.velocity = Vec2::new(-1.0, 0.0);
        let la = agent_line(&a, &b, 1.0 / 5.0, 0.25);
        let lb = agent_line(&b, &a, 1.0 / 5.0, 0.25);
        // Point symmetry of the situation carries over to the lines.
        assert!((la.point + lb.point).norm() < 1e-12);
        assert!((la.direction + lb.direction).norm() < 1e-12);
        // The current head-on velocity is forbidden for both.
        assert!(la.violation(a.velocity) > 0.0 && lb.violation(b.velocity) > 0.0);
    }

    #[test]
    fn coincident_agents_still_get_a_finite_velocity() {
        let a = agent(1.0, 1.0);
        let b = agent(1.0, 1.0);
        let mut scratch = OrcaScratch::new();
        let v = compute_velocity(&a, &[b], &Obstacles::none(), &OrcaParams::default(), 0.25, &mut scratch);
        assert!(is_finite(v) && v.norm() <= 1.0 + 1e-9, "{v}");
    }

    #[test]
    fn a_warm_scratch_does_not_grow_on_repeated_calls() {
        let obstacles = Obstacles::new(&[vec![Vec2::new(3.0, -1.0), Vec2::new(3.0, 1.0)]]).unwrap();
        let mut agents: Vec<OrcaAgent> =
            (0..11).map(|k| agent(k as f64 * 0.7 - 3.5, (k % 3) as f64)).collect();
        for a in &mut agents {
            a.pref_velocity = Vec2::new(1.0, 0.0);
        }
        let params = OrcaParams::default();
        let mut scratch = OrcaScratch::new();
        for i in 0..agents.len() {
            compute_velocity_among(&agents, i, &obstacles, &params, 0.25, &mut scratch);
        }
        let caps = |s: &OrcaScratch| {
            (s.lines.capacity(), s.projected.capacity(), s.neighbors.capacity(), s.near_edges.capacity())
        };
        let before = caps(&scratch);
        for _ in 0..3 {
            for i in 0..agents.len() {
                compute_velocity_among(&agents, i, &obstacles, &params, 0.25, &mut scratch);
            }
        }
        assert_eq!(caps(&scratch), before);
    }

    #[test]
    fn non_finite_input_yields_a_standstill() {
        let mut a = agent(0.0, 0.0);
        a.pref_velocity = Vec2::new(f64::NAN, 0.0);
        let mut scratch = OrcaScratch::new();
        let v = compute_velocity(&a, &[], &Obstacles::none(), &OrcaParams::default(), 0.25, &mut scratch);
        assert_eq!(v, Vec2::zeros());
    }
}
