//! Local features of one frame: dense SIFT at one or several bin sizes
//! (multi-scale, as VLFeat's `vl_phow` does), concatenated.
//!
//! Invariant: pure math on a grey image already at the processing size;
//! keypoints of every scale are in that image's pixel coordinates.

use image::GrayImage;

use super::descriptor::LocalFeatures;
use super::dsift::{
    DESCRIPTOR_LEN, DenseDescriptors, DsiftSpec, DsiftWorkspace, compute_gray_scales_appended,
};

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
}

/// Dense SIFT of `gray` at every spec in `scales`, into `out`.
pub fn describe(
    gray: &GrayImage,
    scales: &[DsiftSpec],
    ws: &mut LocalWorkspace,
    out: &mut FrameFeatures,
) {
    out.width = gray.width();
    out.height = gray.height();
    compute_gray_scales_appended(scales, gray, &mut ws.dsift, &mut out.dense);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::dsift::{DsiftOptions, compute_gray_scales};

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
        assert_eq!(one.dense.grid, s4.grid(64, 48));
        assert_eq!(both.dense.grid, (0, 0));
        // The second scale, appended, is what it is alone, keypoints and
        // masses included.
        let mut second = FrameFeatures::default();
        describe(&gray, &[s6], &mut ws, &mut second);
        let n = one.dense.len();
        assert_eq!(
            &both.dense.values[n * DESCRIPTOR_LEN..],
            &second.dense.values[..]
        );
        assert_eq!(&both.dense.keypoints[n..], &second.dense.keypoints[..]);
        assert_eq!(&both.dense.norms[n..], &second.dense.norms[..]);
        assert_eq!(&both.dense.norms[..n], &one.dense.norms[..]);
    }

    #[test]
    fn shared_gradients_give_each_scale_its_own_pass_bit_for_bit() {
        use crate::features::dsift::compute;
        // 40x30: bin 4 and 6 fit, bin 12 does not (its grid is empty).
        let gray = GrayImage::from_fn(40, 30, |x, y| {
            image::Luma([((x * x * 3 + y * 17 + x * y) % 253) as u8])
        });
        let specs: Vec<DsiftSpec> = [4, 6, 12, 4]
            .iter()
            .map(|&bin_size| DsiftOptions { step: 5, bin_size }.validate().unwrap())
            .collect();
        let mut shared = Vec::new();
        let (mut ws, mut one) = (DsiftWorkspace::default(), DenseDescriptors::default());
        compute_gray_scales(&specs, &gray, &mut ws, &mut one, |d| shared.push(d.clone()));
        assert_eq!(shared.len(), specs.len());
        for (spec, got) in specs.iter().zip(&shared) {
            let (mut alone_ws, mut alone) =
                (DsiftWorkspace::default(), DenseDescriptors::default());
            // `compute` on the f32 image: a pass of its own, gradients included.
            let image: Vec<f32> = gray
                .as_raw()
                .iter()
                .map(|&p| f32::from(p) / 255.0)
                .collect();
            compute(spec, &image, 40, 30, &mut alone_ws, &mut alone);
            assert_eq!(got.grid, alone.grid);
            assert_eq!(got.keypoints, alone.keypoints);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got.values), bits(&alone.values));
            assert_eq!(bits(&got.norms), bits(&alone.norms));
        }
        assert!(shared[2].values.is_empty());
    }
}
