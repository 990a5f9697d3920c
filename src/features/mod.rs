//! Pure math from pixels to descriptors: dense SIFT, the visual codebook and
//! the frame descriptors (HBOF, MDT, CMD, ...).
//!
//! Architecture invariant: nothing here does I/O or spawns threads, and no
//! function fails once its spec has been validated. Scratch memory is reused
//! through `&mut` workspaces so the per-frame path does not allocate.

pub mod cmd;
pub mod codebook;
pub mod descriptor;
pub mod dsift;
