//! From frames to a place: the frame quality gate (`quality`), the one path
//! from a frame to its descriptor (`describe`), the landmark store, correlation matching and the temporal
//! decision.

pub mod binfile;
pub mod buildings;
pub mod describe;
pub mod filter;
pub mod floors;
pub mod history;
pub mod journal;
pub mod landmark_index;
pub mod landmarks;
pub mod matcher;
pub mod names;
pub mod place_edits;
pub mod quality;
pub mod recognize;
pub mod report;
pub mod svm;
pub mod trained;
