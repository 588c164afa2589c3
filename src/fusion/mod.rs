//! Fusion: the paper's execution decoder. `safety` is the last gate every velocity passes before it
//! leaves the server or drives the simulated robot; the weighted decoder `a = s1*a_RL + s2*a_LM`
//! lands here with the full SALM pipeline.

pub mod safety;
