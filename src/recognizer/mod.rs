//! From descriptors to a place: the landmark store, correlation matching and
//! the temporal decision.

pub mod binfile;
pub mod filter;
pub mod floors;
pub mod landmarks;
pub mod matcher;
pub mod recognize;
pub mod svm;
