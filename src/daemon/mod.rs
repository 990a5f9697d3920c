//! The tokio orchestration of capture, recognition and speech.
pub mod notify;
