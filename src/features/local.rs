//! Local features of one frame: dense SIFT at one or several bin sizes
//! (multi-scale, as VLFeat's `vl_phow` does), concatenated.
//!
//! Invariant: pure math on a grey image already at the processing size;
//! keypoints of every scale are in that image's pixel coordinates.

use image::GrayImage;

use super::descriptor::LocalFeatures;
use super::dsift::{DESCRIPTOR_LEN, DenseDescriptors, DsiftSpec, DsiftWorkspace, compute_gray};

/// One frame's dense SIFT, all scales.
#[derive(Debug, Clone, Default)]
pub struct FrameFeatures {
    pub dense: DenseDescriptors,
    pub width: u32,
    pub height: u32,
}

impl FrameFeatures {
    /// The encoder's view.
    pub fn view(&self) -> LocalFeatures<'_> {
        LocalFeatures {
            values: &self.dense.values,
            dim: DESCRIPTOR_LEN,
            positions: &self.dense.keypoints,
            masses: &self.dense.norms,
            width: self.width,
            height: self.height,
        }
    }

    /// Append another scale's descriptors.
    pub fn extend(&mut self, more: &DenseDescriptors) {
        self.dense.keypoints.extend_from_slice(&more.keypoints);
        self.dense.values.extend_from_slice(&more.values);
        self.dense.norms.extend_from_slice(&more.norms);
        self.dense.grid = (0, 0);
    }
}

/// Scratch for [`describe`].
#[derive(Debug, Default)]
pub struct LocalWorkspace {
    dsift: DsiftWorkspace,
    one: DenseDescriptors,
}

/// Dense SIFT of `gray` at every spec in `scales`, into `out`.
pub fn describe(
    gray: &GrayImage,
    scales: &[DsiftSpec],
    ws: &mut LocalWorkspace,
    out: &mut FrameFeatures,
) {
    out.dense.keypoints.clear();
    out.dense.values.clear();
    out.dense.norms.clear();
    out.dense.grid = (0, 0);
    out.width = gray.width();
    out.height = gray.height();
    for spec in scales {
        compute_gray(spec, gray, &mut ws.dsift, &mut ws.one);
        out.extend(&ws.one);
    }
    if let [single] = scales {
        out.dense.grid = single.grid(out.width, out.height);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::dsift::DsiftOptions;

    #[test]
    fn scales_are_concatenated_in_order() {
        let gray = GrayImage::from_fn(64, 48, |x, y| image::Luma([((x * 7 + y * 13) % 251) as u8]));
        let s4 = DsiftOptions {
            step: 8,
            bin_size: 4,
        }
        .validate()
        .unwrap();
        let s6 = DsiftOptions {
            step: 8,
            bin_size: 6,
        }
        .validate()
        .unwrap();
        let mut ws = LocalWorkspace::default();
        let mut one = FrameFeatures::default();
        let mut both = FrameFeatures::default();
        describe(&gray, &[s4], &mut ws, &mut one);
        describe(&gray, &[s4, s6], &mut ws, &mut both);
        assert_eq!(one.dense.len(), s4.keypoint_count(64, 48));
        assert_eq!(
            both.dense.len(),
            s4.keypoint_count(64, 48) + s6.keypoint_count(64, 48)
        );
        assert_eq!(
            &both.dense.values[..one.dense.values.len()],
            &one.dense.values[..]
        );
    }
}
