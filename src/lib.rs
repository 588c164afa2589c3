//! SALM: human-in-loop socially-aware navigation. The service (REST, WebSocket), the paper's blocks
//! (guidance parser, LNM, RLNM, LFM, decoder, memory) and the evaluation harness over `crowdsim`.

pub mod cli;
pub mod eval;
pub mod fusion;
pub mod guidance;
pub mod llm;
pub mod navigator;
pub mod rlnm;
pub mod config;
pub mod memory;
pub mod lfm;
pub mod lnm;
pub mod s2t;
pub mod episode;
pub mod api;
pub mod app;
pub mod robot_client;
