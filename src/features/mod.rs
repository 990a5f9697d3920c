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
pub mod kernels;
pub mod local;
pub mod training;
pub mod whiten;

pub use descriptor::DescriptorSpec;

/// Frames are resized to this width before dense SIFT: 640x360 becomes
/// 320x180, about 800 descriptors on the default grid, which keeps a frame's
/// recognition within a wearable board's budget.
pub const DEFAULT_PROCESSING_WIDTH: u32 = 320;

/// What the daemon uses (`--descriptor default`): the paper's CMD.
pub fn daemon_default() -> DescriptorSpec {
    DescriptorSpec::paper(descriptor::DescriptorKind::Cmd)
}
