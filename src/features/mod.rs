//! Pure math from pixels to descriptors: dense SIFT, the visual codebook and
//! the frame descriptors (HBOF, MDT, CMD, ...).
//!
//! Architecture invariant: nothing here does I/O or spawns threads, and no
//! function fails once its spec has been validated. Scratch memory is reused
//! through `&mut` workspaces so the per-frame path does not allocate.

pub mod avx2;
pub mod cmd;
pub mod codebook;
pub mod descriptor;
pub mod dsift;
pub mod gemm;
pub mod kernels;
pub mod local;
pub mod quantised;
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
/// the largest power of two of dimensions below the frame count, at most
/// [`DEFAULT_WHITENED_DIMS`]: every site the full default could train (more
/// than 512 frames) keeps exactly it, and a smaller one gets the most
/// dimensions its frames can estimate (the regulariser keeps the weakest
/// from amplifying noise). Below 32 frames there is no whitening and frames
/// are compared by their raw VLAD (16384 values).
pub fn daemon_default_for(frames: usize) -> DescriptorSpec {
    let dims = if frames < 32 {
        None
    } else {
        Some((1usize << (frames - 1).ilog2()).min(DEFAULT_WHITENED_DIMS))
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
        // The smallest site the full default could train keeps it.
        assert_eq!(dims(513), Some(512));
        assert_eq!(dims(512), Some(256));
        assert_eq!(dims(124), Some(64));
        assert_eq!(dims(33), Some(32));
        assert_eq!(dims(32), Some(16));
        assert_eq!(dims(31), None);
        assert_eq!(dims(0), None);
        for n in [32, 33, 100, 512, 513, 1024, 5000] {
            // PCA needs more frames than dimensions.
            assert!(dims(n).unwrap() < n, "{n}");
        }
        assert_eq!(daemon_default_for(5000), daemon_default());
    }
}
