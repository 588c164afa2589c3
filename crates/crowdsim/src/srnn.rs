//! SRNN's inputs (DS-RNN, Liu et al., ICRA 2021, as Shuijing725/CrowdNav_DSRNN builds them in
//! `crowd_sim_dict.py`), built here once for the trainer (through the Python binding) and the server
//! (`src/srnn.rs`): a robot node, one temporal edge (the robot's own velocity) and one spatial edge
//! per human (its position relative to the robot). The recurrent network itself is an ONNX model
//! whose hidden states the caller carries from step to step; `SpatialSlots` keeps each human's
//! edge-RNN state attached to that human's tracking id.
//!
//! One deliberate difference from DS-RNN: the robot node's positions are given in a frame centred on
//! the navigation target (`[px - gx, py - gy, radius, 0, 0, v_pref, theta]` instead of
//! `[px, py, radius, gx, gy, v_pref, theta]`), so a policy served in a site's map frame sees the
//! numbers it was trained on. The edges are relative already and unchanged. A holonomic robot's
//! theta never changes in DS-RNN (it stays pi/2), so it is the constant `THETA`.

use std::collections::HashMap;

use crate::geometry::Vec2;
use crate::observation::Observation;

/// The input layout an SRNN model must name in its metadata.
pub const INPUT_SPEC: &str = "salm-srnn-input/1";
/// Numbers in the robot node.
pub const ROBOT_NODE_DIM: usize = 7;
/// Numbers per edge (temporal and spatial).
pub const EDGE_DIM: usize = 2;
/// The holonomic robot's heading in DS-RNN (set once, never turned).
pub const THETA: f64 = std::f64::consts::FRAC_PI_2;
/// Where DS-RNN puts a dummy human when nobody is in view (its `(15, 15)` placeholder), relative to
/// the robot: the attention needs at least one spatial edge.
pub const NOBODY: [f32; EDGE_DIM] = [15.0, 15.0];

/// One step's input to the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Input {
    pub robot_node: [f32; ROBOT_NODE_DIM],
    pub temporal_edge: [f32; EDGE_DIM],
    /// One row per human, in the observation's order; `NOBODY` alone when there are none.
    pub spatial_edges: Vec<[f32; EDGE_DIM]>,
    /// The tracking id of each row (`None` for the `NOBODY` row).
    pub ids: Vec<Option<u32>>,
}

/// The input for `obs` with the robot heading for `target` at preferred speed `v_pref`.
pub fn input(obs: &Observation, target: Vec2, v_pref: f64) -> Input {
    let r = &obs.robot;
    let robot_node = [r.px - target.x, r.py - target.y, r.radius, 0.0, 0.0, v_pref, THETA].map(|x| x as f32);
    let temporal_edge = [r.vx as f32, r.vy as f32];
    let (spatial_edges, ids) = if obs.humans.is_empty() {
        (vec![NOBODY], vec![None])
    } else {
        obs.humans.iter().map(|h| ([(h.px - r.px) as f32, (h.py - r.py) as f32], Some(h.id))).unzip()
    };
    Input { robot_node, temporal_edge, spatial_edges, ids }
}

/// Each human's spatial edge-RNN hidden state, kept by tracking id across steps: a human seen
/// again resumes their state, a new one (or the `NOBODY` row) starts from zeros, and one who left
/// view is forgotten. With fixed ids this is exactly DS-RNN's fixed human slots.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SpatialSlots {
    size: usize,
    by_id: HashMap<u32, Vec<f32>>,
}

impl SpatialSlots {
    /// Slots of `size` numbers per human.
    pub fn new(size: usize) -> Self {
        Self { size, by_id: HashMap::new() }
    }

    /// The hidden states for `ids`, row after row (`ids.len() * size` numbers).
    pub fn gather(&self, ids: &[Option<u32>]) -> Vec<f32> {
        let mut out = Vec::with_capacity(ids.len() * self.size);
        for id in ids {
            match id.and_then(|id| self.by_id.get(&id)) {
                Some(h) => out.extend_from_slice(h),
                None => out.extend(std::iter::repeat_n(0.0, self.size)),
            }
        }
        out
    }

    /// Stores the new hidden states (`ids.len() * size` numbers) and forgets everyone not in `ids`.
    pub fn scatter(&mut self, ids: &[Option<u32>], hidden: &[f32]) {
        debug_assert_eq!(hidden.len(), ids.len() * self.size);
        let mut next = HashMap::with_capacity(ids.len());
        for (id, h) in ids.iter().zip(hidden.chunks_exact(self.size)) {
            if let Some(id) = id {
                next.insert(*id, h.to_vec());
            }
        }
        self.by_id = next;
    }

    /// Forgets everyone (a new episode).
    pub fn clear(&mut self) {
        self.by_id.clear();
    }

    /// Humans with a state.
    pub fn len(&self) -> usize {
        self.by_id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_id.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::{HumanState, RobotState};

    fn obs(humans: &[(u32, f64, f64)]) -> Observation {
        Observation {
            t: 0.0,
            robot: RobotState { px: 1.0, py: -2.0, vx: 0.5, vy: 0.25, radius: 0.3, theta: None },
            humans: humans
                .iter()
                .map(|&(id, px, py)| HumanState { id, px, py, vx: 0.0, vy: 0.0, radius: 0.3 })
                .collect(),
            user_id: None,
        }
    }

    #[test]
    fn the_robot_node_is_centred_on_the_target_and_edges_are_relative() {
        let x = input(&obs(&[(7, 2.0, 0.0)]), Vec2::new(1.0, 4.0), 1.0);
        assert_eq!(x.robot_node, [0.0, -6.0, 0.3, 0.0, 0.0, 1.0, THETA as f32]);
        assert_eq!(x.temporal_edge, [0.5, 0.25]);
        assert_eq!(x.spatial_edges, vec![[1.0, 2.0]]);
        assert_eq!(x.ids, vec![Some(7)]);
    }

    #[test]
    fn nobody_in_view_gives_the_placeholder_edge() {
        let x = input(&obs(&[]), Vec2::new(0.0, 0.0), 1.0);
        assert_eq!(x.spatial_edges, vec![NOBODY]);
        assert_eq!(x.ids, vec![None]);
    }

    #[test]
    fn slots_follow_ids_and_forget_who_left() {
        let mut slots = SpatialSlots::new(2);
        slots.scatter(&[Some(1), Some(2)], &[1.0, 1.5, 2.0, 2.5]);
        // Human 2 first now, human 3 new, human 1 gone.
        assert_eq!(slots.gather(&[Some(2), Some(3), None]), vec![2.0, 2.5, 0.0, 0.0, 0.0, 0.0]);
        slots.scatter(&[Some(2), Some(3)], &[4.0, 4.0, 5.0, 5.0]);
        assert_eq!(slots.gather(&[Some(1)]), vec![0.0, 0.0]);
        assert_eq!(slots.len(), 2);
        slots.clear();
        assert!(slots.is_empty());
    }
}
