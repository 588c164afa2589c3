//! SALM: human-in-loop socially-aware navigation. The service (REST, WebSocket), the paper's blocks
//! (guidance parser, LNM, RLNM, LFM, decoder, memory) and the evaluation harness over `crowdsim`.

pub mod api;
pub mod app;
pub mod cadrl;
pub mod cli;
pub mod config;
pub mod control;
pub mod episode;
pub mod eval;
pub mod fusion;
pub mod guidance;
pub mod lfm;
pub mod llm;
pub mod lnm;
pub mod memory;
pub mod metric_names;
pub mod navigator;
pub mod onnx;
pub mod recording;
pub mod rlnm;
pub mod robot_client;
pub mod s2t;
pub mod srnn;
