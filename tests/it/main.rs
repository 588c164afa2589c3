//! The integration tests, one binary: each module starts what it needs (a real server on
//! 127.0.0.1:0 with a real SQLite file, a scripted language model, the `salm` binary, PostgreSQL,
//! HAProxy) and talks to it the way a user does. One binary links the crate once instead of once
//! per file. Only `tests/real_llm.rs` is a binary of its own: it measures a real model's answers in
//! time and must not share the two cores with other tests.

mod common;
mod support;

mod api_episodes;
mod auth;
mod blocks_offline;
mod blocks_openai;
mod cadrl_parity;
mod connection_limits;
mod docs_examples;
mod e2e_binaries;
mod empty_scene;
mod episode_llm_backend;
mod episode_trace;
mod error_codes;
mod eval_cli;
mod eval_openai;
mod failover;
mod guidance_phrasings;
mod guidance_sentence_set;
mod handover;
mod layering;
mod llm_openai;
mod memory_mechanism;
mod memory_paging;
mod metric_names;
mod openapi_conformance;
mod openapi_drift;
mod realtime_navigator;
mod recording;
mod restart;
mod retention;
mod rlnm_parity;
mod robot_client;
mod robot_reconnect;
mod srnn_parity;
mod storage_failures;
mod store;
mod unicycle;
mod ws_bad_frames;
mod ws_flood;
mod ws_observation_proptest;
mod ws_stream;
mod ws_watch;
