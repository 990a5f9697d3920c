//! From descriptors to a place: the landmark store, correlation matching and
//! the temporal decision.

pub mod matcher;
pub mod svm;
