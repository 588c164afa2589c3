//! crowdsim-py: the training side of the RLNM. `episode` and `reward` are plain Rust (one training
//! episode over `crowdsim::Env`, its features from `crowdsim::features`, the CrowdNav-style reward);
//! `py` is the PyO3 module maturin builds (feature `python`), which only moves numpy arrays, and
//! `cadrl` adds CADRL's joint states (`crowdsim::cadrl`) to it for `training/cadrl.py`.

pub mod episode;
pub mod reward;

#[cfg(feature = "python")]
mod cadrl;
#[cfg(feature = "python")]
mod py;
