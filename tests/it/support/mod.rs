//! Test doubles shared by the integration tests: the parser tests' episode context, a scripted
//! OpenAI-compatible server, and a scripted LNM.

pub mod parse_context;
pub mod scripted_llm;
pub mod scripted_lnm;
