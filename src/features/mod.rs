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
pub mod gemm;
pub mod kernels;
pub mod local;
pub mod training;
pub mod verify;
pub mod whiten;

pub use descriptor::DescriptorSpec;

/// Frames are resized to this width before dense SIFT: 640x360 becomes
/// 320x180, about 800 descriptors on the default grid, which keeps a frame's
/// recognition within a wearable board's budget.
pub const DEFAULT_PROCESSING_WIDTH: u32 = 320;

/// What the daemon uses (`--descriptor default`): VLAD of multi-scale
/// RootSIFT (flat patches dropped) on 128 words, PCA-whitened to 512.
/// Chosen by measurement on the benchmark tower (README, "Beyond the
/// paper"): 66 % floor top-1 on the source split against 20-34 % for the
/// paper's HBOF/MDT/CMD, within the per-frame budget of a wearable board.
pub fn daemon_default() -> DescriptorSpec {
    DescriptorSpec {
        multiscale: true,
        local: descriptor::LocalSpec {
            root_sift: true,
            min_mass: descriptor::CONTRAST_THRESHOLD,
        },
        k: DEFAULT_VLAD_K,
        whiten: Some(DEFAULT_WHITENED_DIMS),
        ..DescriptorSpec::paper(descriptor::DescriptorKind::Vlad)
    }
}

/// The default descriptor for a site trained on `frames` frames. PCA keeps
/// at most half as many dimensions as there are frames (a power of two, at
/// most [`DEFAULT_WHITENED_DIMS`]), so its variances are estimated from at
/// least two frames per dimension; below 32 frames there is no whitening
/// and frames are compared by their raw VLAD (16384 values). The benchmark's
/// 2043 frames and more keep the full default.
pub fn daemon_default_for(frames: usize) -> DescriptorSpec {
    let half = frames / 2;
    let dims = if half < 16 {
        None
    } else {
        Some((1usize << half.ilog2()).min(DEFAULT_WHITENED_DIMS))
    };
    DescriptorSpec {
        whiten: dims,
        ..daemon_default()
    }
}

/// VLAD words of the default descriptor: 256 gains 1 point of floor accuracy
/// for twice the distance table; 64 loses 5 points.
pub const DEFAULT_VLAD_K: usize = 128;
/// Whitened dimensions of the default descriptor: 384 loses 2 points.
pub const DEFAULT_WHITENED_DIMS: usize = 512;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_fits_its_whitening_to_the_frames() {
        let dims = |n| daemon_default_for(n).whiten;
        assert_eq!(dims(20_000), Some(DEFAULT_WHITENED_DIMS));
        assert_eq!(dims(2043), Some(512));
        assert_eq!(dims(1000), Some(256));
        assert_eq!(dims(100), Some(32));
        assert_eq!(dims(32), Some(16));
        assert_eq!(dims(31), None);
        assert_eq!(dims(0), None);
        for n in [32, 33, 100, 1023, 1024, 5000] {
            assert!(dims(n).unwrap() * 2 <= n, "{n}");
        }
        assert_eq!(daemon_default_for(5000), daemon_default());
    }
}
