//! roomsense: tells a blind person which room they are in.
//!
//! The pipeline, in the order a frame travels: [`capture`] yields
//! [`frame::Frame`]s, [`features`] turns one into a descriptor,
//! [`recognizer`] matches it against the enrolled landmarks and decides over
//! time, [`speech`] says the result, and [`daemon`] wires the stages together.
//! [`eval`] measures the recognition on labelled data.

pub mod capture;
pub mod config;
pub mod daemon;
pub mod dataset;
pub mod demo;
pub mod enroll;
pub mod eval;
pub mod features;
pub mod frame;
#[cfg(test)]
pub(crate) mod fuzz;
pub mod options;
pub mod pressure;
pub mod recognizer;
pub mod speech;
