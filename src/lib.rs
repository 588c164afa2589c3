//! SALM: human-in-loop socially-aware navigation. The service (REST, WebSocket), the paper's blocks
//! (guidance parser, LNM, RLNM, LFM, decoder, memory) and the evaluation harness over `crowdsim`.
pub mod config;
pub mod memory;
pub mod lfm;
pub mod llm;
pub mod lnm;
pub mod s2t;
