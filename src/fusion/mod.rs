//! Fusion: the paper's execution decoder. `decoder` mixes the RLNM and LNM proposals with the LFM's
//! weights, `a = s1 * a_RL + s2 * a_LM`; `safety` is the last gate every velocity passes before it
//! leaves the server or drives the simulated robot.

pub mod decoder;
pub mod safety;
