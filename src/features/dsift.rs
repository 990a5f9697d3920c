//! Dense SIFT, numerically the same as VLFeat's `vl_dsift` in its fast
//! (flat window) mode.
//!
//! The paper extracts its local features with Lazebnik et al.'s dense SIFT
//! grid (CVPR 2006: 16x16-pixel patches every 8 pixels); VLFeat's
//! `vl_dsift_new_basic(width, height, step, binSize)` followed by
//! `vl_dsift_set_flat_window(f, true)` is the standard fast implementation of
//! that grid, and this module reproduces its C API output: the same keypoints
//! in the same order, and the same 128 values per keypoint in the same order
//! (`tests/vlfeat_dsift.rs` checks this against Debian's `libvl`).
//!
//! # The steps, as VLFeat does them
//!
//! | VLFeat (0.9.21)                                   | here |
//! | ---                                               | ---  |
//! | `_vl_dsift_update_buffers`: frame grid            | [`DsiftSpec::grid`], [`DsiftSpec::frame_size`] |
//! | `vl_dsift_process`, gradient loop                 | `orientations` with `bin_gradient` |
//! | `vl_fast_sqrt_f`, `vl_fast_atan2_f`, `vl_mod_2pi_f` | `fast_sqrt`, `fast_atan2`, `mod_two_pi` |
//! | `_vl_dsift_with_flat_window`: `vl_imconvcoltri_f` down the columns, then along the rows | `integrate_backward` then `filter_forward`, in `column_passes` and `row_pass` |
//! | `_vl_dsift_get_bin_window_mean` x `binSize`       | `window_mean`, folded into [`DsiftSpec`]'s bin weights |
//! | sampling `descrs[bint + binx*T + biny*X*T]`       | `assemble` |
//! | keypoint `x`, `y`, `norm` (the "mass")            | `assemble` |
//! | `_vl_dsift_normalize_histogram`, clamp 0.2, again | `normalise` |
//!
//! 1. **Frames.** A frame is `frame_size = 3 * bin + 1` pixels wide; its top
//!    left bin centre runs over `0, step, 2 step, ...` while the whole frame
//!    fits in the image, so every bin centre is an integer pixel inside the
//!    image. Keypoint `(x, y)` is the frame centre, `start + 1.5 * bin`
//!    (0-based pixel coordinates; VLFeat's MATLAB wrapper adds 1 and
//!    transposes, the C API used here does neither). Keypoints are ordered
//!    row by row (y outer, x inner).
//! 2. **Gradient.** Central differences `(I[x+1] - I[x-1]) / 2` inside, the
//!    one-sided difference (not halved) on the first and last row/column.
//!    The magnitude uses VLFeat's fast square root (`x * rsqrt(x)` with the
//!    0x5f3759df seed and two Newton steps; exactly 0 when `x < 1e-8`) and
//!    the angle VLFeat's cubic `atan2` approximation (error up to 0.0061 rad).
//!    Both are reproduced bit for bit: with the exact `atan2` descriptors
//!    of a real frame differ from VLFeat's by up to 1.3e-2 (gradients change
//!    orientation bin), with the exact square root by 2e-5.
//! 3. **Orientation binning.** The angle in `[0, 2 pi)` is scaled to 8 bins
//!    and the magnitude split linearly between the two nearest bins: an 8-plane
//!    image holding at most two non-zero planes per pixel.
//! 4. **Spatial binning.** Each plane is convolved with the triangular kernel
//!    `(bin - |t|) / bin^2`, first down the columns, then along the rows,
//!    padding by continuity (the edge pixel repeats). VLFeat computes it with
//!    running sums (integral signals) in `f32`; we replay the same operations
//!    in the same order, vectorised across columns: the rounding of those
//!    running sums depends on the whole column, and in nearly flat patches it
//!    is the result (a direct convolution differs from VLFeat by up to 6.8e-3
//!    on a real 640x360 frame). Unlike VLFeat we only *emit* the rows and
//!    columns that are bin centres (every fourth for step 8, bin 4).
//! 5. **Flat window.** Every bin is weighted by `bin^2` (the kernel has unit
//!    integral, SIFT wants unit height) times the mean of a Gaussian of sigma
//!    `2 * bin` (VLFeat's default `windowSize = 2`) over the bin's support.
//! 6. **Keypoint norm.** VLFeat stores in `VlDsiftKeypoint::norm` the *mass*:
//!    the sum of the 128 unnormalised values divided by `frame_size^2`, not an
//!    L2 norm. It is what `vl_phow` thresholds (`ContrastThreshold`, 0.005 for
//!    images in `[0, 1]`) to drop texture-less patches.
//! 7. **Normalisation.** Divide by `fast_sqrt(sum v^2) + FLT_EPSILON`, clamp
//!    at 0.2 (Lowe), divide again. A patch without gradient stays all zero
//!    (and its norm is 0). A patch whose squared sum is below 1e-8 but not
//!    zero (a few faint gradients at the rim of its support) is divided by
//!    `FLT_EPSILON` alone, its values saturate at the clamp, and it comes out
//!    a unit vector as strong as a textured patch's: VLFeat's behaviour,
//!    kept; only the norm tells such patches apart.
//!
//! # Invariants
//!
//! Pure math: no I/O, no threads, no error after [`DsiftOptions::validate`].
//! [`compute`] allocates only when the image size or the spec changes
//! (buffers live in [`DsiftWorkspace`] and [`DenseDescriptors`]). The output is
//! a deterministic function of the input bits. Values are in `[0, 1]`; each
//! descriptor has unit L2 norm (to about 1e-5, VLFeat's square root is an
//! approximation) or is all zero. Inputs may have any scale, but VLFeat's
//! absolute thresholds (1e-8 above, the contrast threshold) assume `[0, 1]`.

use super::kernels::{SIDE_BY_SIDE, side_by_side_sums};
use crate::options::InvalidValue;

/// Spatial bins along each axis (VLFeat's `numBinX = numBinY = 4`, Lowe's grid).
pub const NUM_SPATIAL_BINS: usize = 4;
/// Orientation bins (VLFeat's `numBinT = 8`).
pub const NUM_ORIENTATIONS: usize = 8;
/// Values per descriptor: 4 x 4 spatial bins x 8 orientations.
pub const DESCRIPTOR_LEN: usize = NUM_SPATIAL_BINS * NUM_SPATIAL_BINS * NUM_ORIENTATIONS;

/// Largest accepted sampling step: beyond it a 320-pixel frame has a single
/// column of keypoints.
pub const MAX_STEP: u32 = 256;
/// Largest accepted bin size: a 193-pixel frame, already taller than the
/// 180-pixel processing frame.
pub const MAX_BIN_SIZE: u32 = 64;

/// Gaussian window sigma in bins, VLFeat's default `windowSize` (`vl_dsift_new`).
const WINDOW_SIZE: f32 = 2.0;
/// Lowe's clamp on normalised values (VLFeat's `0.2F`).
const CLAMP: f32 = 0.2;
/// `VL_EPSILON_F`, added to every norm before dividing.
const EPSILON: f32 = f32::EPSILON;
/// `(float)(2 * VL_PI)`, as `vl_mod_2pi_f` uses it.
const TWO_PI: f32 = (2.0 * std::f64::consts::PI) as f32;
/// `(float)(VL_PI / 4)` and `(float)(3 * VL_PI / 4)`, `vl_fast_atan2_f`'s offsets.
const QUARTER_PI: f32 = std::f64::consts::FRAC_PI_4 as f32;
const THREE_QUARTER_PI: f32 = (3.0 * std::f64::consts::PI / 4.0) as f32;
/// `vl_fast_atan2_f`'s cubic coefficients (minimax fit of atan((1-r)/(1+r))).
const ATAN_C1: f32 = 0.9675;
const ATAN_C3: f32 = 0.1821;
/// `numBinT / (2 * VL_PI)`: VLFeat computes the bin position in double.
const BINS_PER_RADIAN: f64 = NUM_ORIENTATIONS as f64 / (2.0 * std::f64::consts::PI);
/// `vl_fast_sqrt_f` returns exactly 0 for `x < 1e-8`, compared in double.
/// The f32 nearest 1e-8 lies just below it, so for every f32 `x` that test
/// is `x <= SQRT_FLOOR` in f32 (which vectorises; unit-tested).
const SQRT_FLOOR: f32 = 1e-8;
/// `vl_fast_resqrt_f`'s initial-guess constant.
const RSQRT_MAGIC: i32 = 0x5f37_59df;

/// Dense SIFT parameters as read from the configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DsiftOptions {
    /// Pixels between neighbouring keypoints, in x and in y.
    pub step: u32,
    /// Side of one of the 4x4 spatial bins, in pixels.
    pub bin_size: u32,
}

impl Default for DsiftOptions {
    /// Lazebnik, Schmid and Ponce (CVPR 2006), the paper's source for its SIFT
    /// grid: 16x16-pixel patches (4 bins of 4 pixels) every 8 pixels.
    fn default() -> Self {
        DsiftOptions {
            step: 8,
            bin_size: 4,
        }
    }
}

impl DsiftOptions {
    /// Check the ranges once; the spec cannot fail afterwards.
    pub fn validate(&self) -> Result<DsiftSpec, InvalidValue> {
        if !(1..=MAX_STEP).contains(&self.step) {
            return Err(InvalidValue::new(
                "step",
                format!("must be between 1 and {MAX_STEP} pixels, got {}", self.step),
            ));
        }
        if !(1..=MAX_BIN_SIZE).contains(&self.bin_size) {
            return Err(InvalidValue::new(
                "bin_size",
                format!(
                    "must be between 1 and {MAX_BIN_SIZE} pixels, got {}",
                    self.bin_size
                ),
            ));
        }
        Ok(DsiftSpec::new(self.step, self.bin_size))
    }
}

/// Validated dense SIFT geometry, with the flat-window bin weights computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DsiftSpec {
    step: u32,
    bin_size: u32,
    /// Weight of spatial bin `(bx, by)` at `by * 4 + bx`.
    bin_weights: [f32; NUM_SPATIAL_BINS * NUM_SPATIAL_BINS],
}

impl DsiftSpec {
    fn new(step: u32, bin_size: u32) -> Self {
        // `_vl_dsift_with_flat_window`: wy = mean_y * binSizeY, wx = mean_x *
        // binSizeX, w = wx * wy, all in f32 and in this order.
        let bin = bin_size as f32;
        let means: [f32; NUM_SPATIAL_BINS] =
            std::array::from_fn(|i| window_mean(bin_size, i) * bin);
        let bin_weights = std::array::from_fn(|k| {
            let (by, bx) = (k / NUM_SPATIAL_BINS, k % NUM_SPATIAL_BINS);
            means[bx] * means[by]
        });
        DsiftSpec {
            step,
            bin_size,
            bin_weights,
        }
    }

    /// Pixels between neighbouring keypoints.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// Side of a spatial bin in pixels.
    pub fn bin_size(&self) -> u32 {
        self.bin_size
    }

    /// Distance in pixels from the first to the last bin centre of a frame,
    /// plus one: `bin * (4 - 1) + 1`, VLFeat's `frameSizeX`.
    pub fn frame_size(&self) -> u32 {
        self.bin_size * (NUM_SPATIAL_BINS as u32 - 1) + 1
    }

    /// Keypoints per row and per column for an image of this size (VLFeat's
    /// `numFramesX`, `numFramesY`); `(0, 0)`-like when the image is smaller
    /// than one frame.
    pub fn grid(&self, width: u32, height: u32) -> (u32, u32) {
        let along = |len: u32| {
            // `rangeX = boundMaxX - boundMinX - (numBinX - 1) * binSizeX`
            let range = i64::from(len) - 1 - i64::from(self.frame_size() - 1);
            if range >= 0 {
                (range / i64::from(self.step)) as u32 + 1
            } else {
                0
            }
        };
        (along(width), along(height))
    }

    /// Number of keypoints (and descriptors) for an image of this size.
    pub fn keypoint_count(&self, width: u32, height: u32) -> usize {
        let (nx, ny) = self.grid(width, height);
        nx as usize * ny as usize
    }
}

/// `_vl_dsift_get_bin_window_mean`: the mean over the bin's support
/// `[-bin+1, bin-1]` of a Gaussian of sigma `bin * windowSize` centred on the
/// frame centre, for spatial bin `index` (0..4), in VLFeat's f32 order.
fn window_mean(bin_size: u32, index: usize) -> f32 {
    let bin = bin_size as i32;
    let delta = bin as f32 * (index as f32 - 0.5 * (NUM_SPATIAL_BINS as f32 - 1.0));
    let sigma = bin as f32 * WINDOW_SIZE;
    let mut acc = 0.0f32;
    for x in -bin + 1..bin {
        let z = (x as f32 - delta) / sigma;
        acc += (-0.5 * z * z).exp();
    }
    acc / (2 * bin - 1) as f32
}

/// Keypoints and descriptors of one image, in VLFeat's order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DenseDescriptors {
    /// Frame centres `[x, y]` in 0-based pixel coordinates, row by row.
    pub keypoints: Vec<[f32; 2]>,
    /// `len() * 128` values, one descriptor after the other. Inside one, the
    /// value of orientation `t` in spatial bin `(bx, by)` is at
    /// `by * 32 + bx * 8 + t`; orientation `t` is the angle `t * pi / 4` of
    /// `atan2(dy, dx)` with y pointing down the image.
    pub values: Vec<f32>,
    /// VLFeat's `VlDsiftKeypoint::norm`: the mass of the descriptor before
    /// normalisation (sum of its 128 values over `frame_size^2`), not an L2
    /// norm. Near 0 for flat, texture-less patches.
    pub norms: Vec<f32>,
    /// Keypoints per row and per column (`keypoints[j * grid.0 + i]`).
    pub grid: (u32, u32),
}

impl DenseDescriptors {
    /// An empty set, to be filled by [`compute`].
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// True when the image was smaller than one frame.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// The 128 values of descriptor `i`. Panics if `i >= len()`, like slice
    /// indexing.
    pub fn descriptor(&self, i: usize) -> &[f32] {
        &self.values[i * DESCRIPTOR_LEN..(i + 1) * DESCRIPTOR_LEN]
    }

    /// All descriptors in keypoint order.
    pub fn descriptors(&self) -> std::slice::ChunksExact<'_, f32> {
        self.values.chunks_exact(DESCRIPTOR_LEN)
    }

    fn clear(&mut self) {
        self.keypoints.clear();
        self.values.clear();
        self.norms.clear();
        self.grid = (0, 0);
    }
}

/// Per-frame scratch, reused across calls: the orientation planes and the
/// running-sum buffers. Sized for the last image; reallocated only when the
/// image size or the specs change.
#[derive(Debug, Default)]
pub struct DsiftWorkspace {
    /// Per spec of the last call, in order.
    scales: Vec<Scale>,
    /// Per pixel: the lower orientation bin and the magnitude it gets, and
    /// the magnitude of the next bin (the two non-zero planes of VLFeat's
    /// `grads[bint]`).
    lower_bin: Vec<u32>,
    lower_mag: Vec<f32>,
    upper_mag: Vec<f32>,
    /// x and y derivative of one image row.
    dx: Vec<f32>,
    dy: Vec<f32>,
    /// Backward running sums of the column pass over one strip, `(height +
    /// largest bin) * STRIP`: they do not depend on the bin size, so every
    /// spec's column pass starts from the same ones.
    column_sums: Vec<f32>,
    /// Backward running sums of the row pass, `(width + bin) * rows`.
    row_sums: Vec<f32>,
    /// Forward running sums of either pass, for one bin size at a time.
    forward: Vec<f32>,
    /// Two rows of the widest pass.
    scratch: Vec<f32>,
    /// Filtered planes at the bin centres: `rows * cols * 8`, orientation last.
    centres: Vec<f32>,
    /// `compute_gray`'s image in `[0, 1]`.
    gray: Vec<f32>,
}

/// Columns filtered together in the column pass. A strip's running sums and
/// orientation data (about 740 KB for a 360-pixel-high frame) stay in L2
/// across the 8 planes; measured on 640x360 this is 10% faster than whole
/// rows, and 64 or 256 are no better.
const STRIP: usize = 128;

/// One spec's share of the workspace.
#[derive(Debug, Default)]
struct Scale {
    layout: Layout,
    /// Whether its grid has keypoints (the image holds one of its frames).
    live: bool,
    bin: usize,
    /// Column pass output at the bin-centre rows, transposed per plane:
    /// `[orientation][x][row]`, `8 * width * rows`.
    columns_done: Vec<f32>,
}

/// Which rows and columns are bin centres, for one image size and spec.
#[derive(Debug, Default, PartialEq)]
struct Layout {
    key: (usize, usize, u32, u32),
    /// Bin-centre rows (ascending), and for each keypoint row `j` and spatial
    /// bin `by`, the index into `rows` of row `j * step + by * bin`.
    rows: Vec<u32>,
    frame_rows: Vec<u32>,
    cols: Vec<u32>,
    frame_cols: Vec<u32>,
}

impl DsiftWorkspace {
    /// Empty scratch; the first [`compute`] sizes it.
    pub fn new() -> Self {
        Self::default()
    }

    /// Lay out `specs` for a `w` x `h` image, and size the buffers for the
    /// largest of them. Layouts are kept while the image size and the specs
    /// stay the same (a frame's bin sizes each keep their own).
    fn prepare(&mut self, specs: &[DsiftSpec], w: usize, h: usize) {
        self.scales.truncate(specs.len());
        for (i, spec) in specs.iter().enumerate() {
            let key = (w, h, spec.step, spec.bin_size);
            // (The default key has step 0, which no spec has.)
            if self.scales.get(i).is_some_and(|s| s.layout.key == key) {
                continue;
            }
            let (nx, ny) = spec.grid(w as u32, h as u32);
            let (step, bin) = (spec.step as usize, spec.bin_size as usize);
            let (rows, frame_rows) = bin_centres(h, ny as usize, step, bin);
            let (cols, frame_cols) = bin_centres(w, nx as usize, step, bin);
            let scale = Scale {
                live: nx > 0 && ny > 0,
                bin,
                columns_done: vec![0.0; NUM_ORIENTATIONS * w * rows.len()],
                layout: Layout {
                    key,
                    rows,
                    frame_rows,
                    cols,
                    frame_cols,
                },
            };
            match self.scales.get_mut(i) {
                Some(s) => *s = scale,
                None => self.scales.push(scale),
            }
        }
        let live = || self.scales.iter().filter(|s| s.live);
        let bin = live().map(|s| s.bin).max().unwrap_or(0);
        let rows = live().map(|s| s.layout.rows.len()).max().unwrap_or(0);
        let centres = live()
            .map(|s| s.layout.rows.len() * s.layout.cols.len())
            .max()
            .unwrap_or(0);
        let strip = w.min(STRIP);
        at_least(&mut self.lower_bin, w * h);
        at_least(&mut self.lower_mag, w * h);
        at_least(&mut self.upper_mag, w * h);
        at_least(&mut self.dx, w);
        at_least(&mut self.dy, w);
        at_least(&mut self.column_sums, (h + bin) * strip);
        at_least(&mut self.row_sums, (w + bin) * rows);
        at_least(&mut self.forward, ((h + bin) * strip).max((w + bin) * rows));
        at_least(&mut self.scratch, 2 * strip.max(rows));
        at_least(&mut self.centres, centres * NUM_ORIENTATIONS);
    }
}

/// Grow `v` to at least `n` values, never shrink it: images of other sizes
/// come and go (a still, then the camera), and shrinking then growing again
/// zeroed the regrown part at every turn (megabytes). Nothing relies on
/// the zeros: every buffer is written before it is read, and each use
/// slices what it needs by the layout, not by the buffer's length.
fn at_least<T: Copy + Default>(v: &mut Vec<T>, n: usize) {
    if v.len() < n {
        v.resize(n, T::default());
    }
}

/// The bin-centre positions along one axis of `len` pixels with `frames`
/// keypoints, and for each (keypoint, spatial bin) the index of its centre
/// among them.
fn bin_centres(len: usize, frames: usize, step: usize, bin: usize) -> (Vec<u32>, Vec<u32>) {
    let centre = |k: usize| (k / NUM_SPATIAL_BINS) * step + (k % NUM_SPATIAL_BINS) * bin;
    let mut is_centre = vec![false; len];
    for k in 0..frames * NUM_SPATIAL_BINS {
        is_centre[centre(k)] = true;
    }
    let mut index = vec![u32::MAX; len];
    let mut centres = Vec::new();
    for (p, _) in is_centre.iter().enumerate().filter(|(_, c)| **c) {
        index[p] = centres.len() as u32;
        centres.push(p as u32);
    }
    let lookup = (0..frames * NUM_SPATIAL_BINS)
        .map(|k| index[centre(k)])
        .collect();
    (centres, lookup)
}

/// Dense SIFT of a row-major grey image (VLFeat is fed values in `[0, 1]`),
/// into `out` (previous contents replaced).
///
/// # Panics
///
/// If `image.len() != width * height`: a caller bug, not a data condition.
pub fn compute(
    spec: &DsiftSpec,
    image: &[f32],
    width: u32,
    height: u32,
    ws: &mut DsiftWorkspace,
    out: &mut DenseDescriptors,
) {
    let (w, h) = (width as usize, height as usize);
    assert_eq!(
        image.len(),
        w * h,
        "dense sift: image of {} pixels given as {width}x{height}",
        image.len()
    );
    compute_scales(
        std::slice::from_ref(spec),
        image,
        w,
        h,
        ws,
        out,
        None::<fn(&DenseDescriptors)>,
    );
}

/// Dense SIFT of `image` at each of `specs` in turn, `each` called with
/// each one's descriptors (in `out`, replaced every time): the same values
/// as [`compute_gray`] per spec, but what does not depend on the bin size is
/// computed once for all: the gradients and their orientation binning, and
/// the column pass's backward running sums.
pub fn compute_gray_scales(
    specs: &[DsiftSpec],
    image: &image::GrayImage,
    ws: &mut DsiftWorkspace,
    out: &mut DenseDescriptors,
    each: impl FnMut(&DenseDescriptors),
) {
    compute_gray_with(specs, image, ws, out, Some(each));
}

/// [`compute_gray_scales`] with every spec's descriptors one after the
/// other in `out`, in the order of `specs`: written where they stay, not
/// copied there scale by scale (2.25 MB a frame for the default's three).
/// `out.grid` is the spec's when there is one, else (0, 0).
pub fn compute_gray_scales_appended(
    specs: &[DsiftSpec],
    image: &image::GrayImage,
    ws: &mut DsiftWorkspace,
    out: &mut DenseDescriptors,
) {
    compute_gray_with(specs, image, ws, out, None::<fn(&DenseDescriptors)>);
}

/// [`compute_scales`] of an 8-bit grey image, scaled to `[0, 1]`.
fn compute_gray_with(
    specs: &[DsiftSpec],
    image: &image::GrayImage,
    ws: &mut DsiftWorkspace,
    out: &mut DenseDescriptors,
    each: Option<impl FnMut(&DenseDescriptors)>,
) {
    let mut gray = std::mem::take(&mut ws.gray);
    gray.clear();
    gray.extend(image.as_raw().iter().map(|&p| f32::from(p) / 255.0));
    let (w, h) = (image.width() as usize, image.height() as usize);
    compute_scales(specs, &gray, w, h, ws, out, each);
    ws.gray = gray;
}

/// [`compute_gray_scales`] (with `each`) or [`compute_gray_scales_appended`]
/// (without) on a `w` x `h` image in `[0, 1]`, its loops eight lanes wide
/// where the CPU has AVX2 ([`super::avx2`]: every function of the pass is
/// inlined into it for that).
fn compute_scales(
    specs: &[DsiftSpec],
    image: &[f32],
    w: usize,
    h: usize,
    ws: &mut DsiftWorkspace,
    out: &mut DenseDescriptors,
    each: Option<impl FnMut(&DenseDescriptors)>,
) {
    super::avx2::run(
        #[inline(always)]
        || compute_scales_inlined(specs, image, w, h, ws, out, each),
    );
}

#[inline(always)]
fn compute_scales_inlined(
    specs: &[DsiftSpec],
    image: &[f32],
    w: usize,
    h: usize,
    ws: &mut DsiftWorkspace,
    out: &mut DenseDescriptors,
    mut each: Option<impl FnMut(&DenseDescriptors)>,
) {
    ws.prepare(specs, w, h);
    out.clear();
    // A live spec's frame fits, so the image is >= 4 pixels each way.
    if ws.scales.iter().any(|s| s.live) {
        orientations(
            image,
            w,
            h,
            &mut ws.dx,
            &mut ws.dy,
            &mut ws.lower_bin,
            &mut ws.lower_mag,
            &mut ws.upper_mag,
        );
        column_passes(w, h, ws);
    }
    for (i, spec) in specs.iter().enumerate() {
        if each.is_some() {
            out.clear();
        }
        let (nx, ny) = spec.grid(w as u32, h as u32);
        if ws.scales[i].live {
            row_pass(i, w, ws);
            assemble(spec, &ws.scales[i].layout, &ws.centres, nx, ny, out);
        }
        if let Some(each) = &mut each {
            out.grid = (nx, ny);
            each(out);
        }
    }
    if each.is_none() {
        // Appended: one spec's grid, or none for several.
        out.grid = match specs {
            [single] => single.grid(w as u32, h as u32),
            _ => (0, 0),
        };
    }
}

/// The first `vl_imconvcoltri_f` of every live spec: down the columns,
/// sampled at each spec's bin-centre rows, into its `columns_done`. The
/// columns are independent, so they go in strips of STRIP columns (the
/// lanes) that keep a strip's orientation data and running sums in cache
/// across the 8 planes. A strip's backward running sums are the same for
/// every bin size (only how far they run past the top differs, and the
/// recurrence there is the same), so they are computed once, as far as the
/// largest bin needs, and each bin size's forward pass reads them.
#[inline(always)]
fn column_passes(w: usize, h: usize, ws: &mut DsiftWorkspace) {
    let pad = ws.scales.iter().filter(|s| s.live).map(|s| s.bin).max();
    let Some(pad) = pad else { return };
    for x0 in (0..w).step_by(STRIP) {
        let strip = STRIP.min(w - x0);
        for t in 0..NUM_ORIENTATIONS {
            // Plane t holds the lower share where t is the lower bin and the
            // upper share where t is the next one (VLFeat's `grads[t]`).
            let below = ((t + NUM_ORIENTATIONS - 1) % NUM_ORIENTATIONS) as u32;
            let (lower_bin, lower_mag, upper_mag) = (&ws.lower_bin, &ws.lower_mag, &ws.upper_mag);
            integrate_backward(
                h,
                strip,
                pad,
                &mut ws.column_sums,
                &mut ws.scratch,
                #[inline(always)]
                |y: usize, dst: &mut [f32]| {
                    let span = y * w + x0..y * w + x0 + strip;
                    plane_row(
                        dst,
                        &lower_bin[span.clone()],
                        &lower_mag[span.clone()],
                        &upper_mag[span],
                        t as u32,
                        below,
                    );
                },
            );
            for scale in ws.scales.iter_mut().filter(|s| s.live) {
                let n_rows = scale.layout.rows.len();
                // Output transposed, `[t][x][row]`, for the row pass's lanes.
                let plane = &mut scale.columns_done[t * w * n_rows..(t + 1) * w * n_rows];
                filter_forward(
                    (h, strip, scale.bin, pad),
                    &ws.column_sums,
                    &mut ws.forward,
                    &mut ws.scratch,
                    &scale.layout.rows,
                    // Row by row, not `plane[(x0 + x) * n_rows + k]`: the
                    // release build checks each such index's arithmetic for
                    // overflow, a sixth of this function's instructions.
                    #[inline(always)]
                    |k, values| {
                        let rows = plane[x0 * n_rows..].chunks_exact_mut(n_rows);
                        for (row, &v) in rows.zip(values) {
                            row[k] = v;
                        }
                    },
                );
            }
        }
    }
}

/// The second `vl_imconvcoltri_f` of spec `i`: along the rows, only those
/// that are bin centres (the lanes), sampled at its bin-centre columns into
/// `ws.centres`.
#[inline(always)]
fn row_pass(i: usize, w: usize, ws: &mut DsiftWorkspace) {
    let scale = &ws.scales[i];
    let (n_rows, n_cols) = (scale.layout.rows.len(), scale.layout.cols.len());
    for t in 0..NUM_ORIENTATIONS {
        let plane = &scale.columns_done[t * w * n_rows..(t + 1) * w * n_rows];
        integrate_backward(
            w,
            n_rows,
            scale.bin,
            &mut ws.row_sums,
            &mut ws.scratch,
            #[inline(always)]
            |x, dst| {
                dst.copy_from_slice(&plane[x * n_rows..(x + 1) * n_rows]);
            },
        );
        let centres = &mut ws.centres;
        filter_forward(
            (w, n_rows, scale.bin, scale.bin),
            &ws.row_sums,
            &mut ws.forward,
            &mut ws.scratch,
            &scale.layout.cols,
            #[inline(always)]
            |k, values| {
                let rows = centres.chunks_exact_mut(n_cols * NUM_ORIENTATIONS);
                for (row, &v) in rows.zip(values) {
                    row[k * NUM_ORIENTATIONS + t] = v;
                }
            },
        );
    }
}

/// [`compute`] for an 8-bit grey image, scaled to `[0, 1]` (`v / 255`) as
/// VLFeat's MATLAB front end (`im2single`) feeds it.
pub fn compute_gray(
    spec: &DsiftSpec,
    image: &image::GrayImage,
    ws: &mut DsiftWorkspace,
    out: &mut DenseDescriptors,
) {
    compute_gray_scales(std::slice::from_ref(spec), image, ws, out, |_| {});
}

/// Gradient, magnitude and orientation binning of every pixel (the first loop
/// of `vl_dsift_process`). Needs `w, h >= 2`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn orientations(
    image: &[f32],
    w: usize,
    h: usize,
    dx: &mut [f32],
    dy: &mut [f32],
    lower_bin: &mut [u32],
    lower_mag: &mut [f32],
    upper_mag: &mut [f32],
) {
    let row = |y: usize| &image[y * w..(y + 1) * w];
    for y in 0..h {
        // One-sided (unhalved) differences on the first and last row.
        let (next, prev, half) = if y == 0 {
            (row(1), row(0), 1.0)
        } else if y == h - 1 {
            (row(h - 1), row(h - 2), 1.0)
        } else {
            (row(y + 1), row(y - 1), 0.5)
        };
        for ((d, &n), &p) in dy.iter_mut().zip(next).zip(prev) {
            *d = half * (n - p);
        }
        let cur = row(y);
        dx[0] = cur[1] - cur[0];
        for (d, pair) in dx[1..w - 1].iter_mut().zip(cur.windows(3)) {
            *d = 0.5 * (pair[2] - pair[0]);
        }
        dx[w - 1] = cur[w - 1] - cur[w - 2];

        let span = y * w..(y + 1) * w;
        bin_row(
            dx,
            dy,
            &mut lower_bin[span.clone()],
            &mut lower_mag[span.clone()],
            &mut upper_mag[span],
        );
    }
}

/// [`bin_gradient`] over one row (separate slices, so it vectorises).
#[inline(always)]
fn bin_row(dx: &[f32], dy: &[f32], bins: &mut [u32], lower: &mut [f32], upper: &mut [f32]) {
    let n = bins.len();
    let (dx, dy, lower, upper) = (&dx[..n], &dy[..n], &mut lower[..n], &mut upper[..n]);
    for i in 0..n {
        let (b, lo, hi) = bin_gradient(dx[i], dy[i]);
        bins[i] = b;
        lower[i] = lo;
        upper[i] = hi;
    }
}

/// Magnitude and orientation of one gradient, split between the two nearest
/// of the 8 orientation bins: `(lower bin, its share, share of the next bin)`.
#[inline(always)]
fn bin_gradient(gx: f32, gy: f32) -> (u32, f32, f32) {
    let magnitude = fast_sqrt(gx * gx + gy * gy);
    let angle = mod_two_pi(fast_atan2(gy, gx));
    // VLFeat multiplies the f32 angle by a double and rounds back to f32.
    let position = (f64::from(angle) * BINS_PER_RADIAN) as f32;
    // `vl_floor_f`, for `position` in [0, 8] (its whole range): counting the
    // bin boundaries it has passed vectorises, where a saturating float to
    // int conversion does not. NaN passes none, like Rust's `as`. A half-open
    // range: over `1..=8` (an inclusive range, whose iterator carries a flag)
    // LLVM found no trip count and left the whole pixel loop scalar.
    let mut lower = 0i32;
    for k in 0..NUM_ORIENTATIONS {
        lower += i32::from(position >= (k + 1) as f32);
    }
    let frac = position - lower as f32;
    // `position` can round up to 8.0: the modulo puts it back on bin 0.
    let bin = lower as u32 % NUM_ORIENTATIONS as u32;
    (bin, (1.0 - frac) * magnitude, frac * magnitude)
}

/// `vl_fast_sqrt_f`: `x * vl_fast_resqrt_f(x)`, and exactly 0 below 1e-8.
#[inline(always)]
fn fast_sqrt(x: f32) -> f32 {
    if x <= SQRT_FLOOR {
        0.0
    } else {
        x * fast_rsqrt(x)
    }
}

/// `vl_fast_resqrt_f`: the 0x5f3759df initial guess, two Newton steps.
#[inline(always)]
fn fast_rsqrt(x: f32) -> f32 {
    let half = 0.5 * x;
    let mut u = f32::from_bits(RSQRT_MAGIC.wrapping_sub((x.to_bits() as i32) >> 1) as u32);
    u = u * (1.5 - half * u * u);
    u * (1.5 - half * u * u)
}

/// `vl_fast_atan2_f`: `atan2(y, x)` through a cubic in
/// `r = (x - |y|) / (x + |y|)` (or its mirror for `x < 0`), max error 0.0061.
#[inline(always)]
fn fast_atan2(y: f32, x: f32) -> f32 {
    let abs_y = y.abs() + EPSILON;
    let (r, base) = if x >= 0.0 {
        ((x - abs_y) / (x + abs_y), QUARTER_PI)
    } else {
        ((x + abs_y) / (abs_y - x), THREE_QUARTER_PI)
    };
    let angle = base + (ATAN_C3 * r * r - ATAN_C1) * r;
    if y < 0.0 { -angle } else { angle }
}

/// `vl_mod_2pi_f` for the angles [`fast_atan2`] returns: those lie within
/// about `[-pi, pi]`, so VLFeat's two loops run at most one step (adding 2 pi
/// to a negative angle). Written without loops so the pixel loop vectorises.
#[inline(always)]
fn mod_two_pi(angle: f32) -> f32 {
    debug_assert!(angle.is_nan() || angle.abs() < TWO_PI);
    if angle < 0.0 { angle + TWO_PI } else { angle }
}

/// `vl_imconvcoltri_f` with `VL_PAD_BY_CONTINUITY`, replayed operation for
/// operation, over `n` positions of `lanes` independent signals each (the
/// lanes are VLFeat's separate columns; here they sit side by side so the
/// loops vectorise without changing any rounding), in two steps:
/// [`integrate_backward`] then [`filter_forward`].
///
/// The output at `p` is `sum_k s[clamp(k)] * (size - |k - p|) / size^2`.
/// VLFeat gets it from two box filters done with running sums:
/// `B[p] = sum_{k >= p} s[k]` (backward, the first sample repeated for
/// `p < 0`), `D[p] = B[p] - B[p + size]` (the last sample repeated past the
/// end), `C[p] = sum_{k <= p} D[k]` (forward), and
/// `out[p] = (C[p] - C[p - size]) / size^2`.
///
/// The first step: `B[n-1] = s[n-1]`, `B[p] = B[p+1] + s[p]` down to
/// `p = -pad`, position p's lanes at `(p + pad) * lanes` of `sums` (which
/// holds `(n + pad) * lanes`). `B` does not depend on the filter's size, and
/// neither do its values above `-pad` depend on `pad`: one integral serves
/// every size up to `pad`. `load(p, row)` writes position `p`'s lanes;
/// `scratch` holds at least `lanes` values.
#[inline(always)]
fn integrate_backward(
    n: usize,
    lanes: usize,
    pad: usize,
    sums: &mut [f32],
    scratch: &mut [f32],
    mut load: impl FnMut(usize, &mut [f32]),
) {
    let sample = &mut scratch[..lanes];
    let sums = &mut sums[..(n + pad) * lanes];
    load(n - 1, sample);
    sums[(n - 1 + pad) * lanes..(n + pad) * lanes].copy_from_slice(sample);
    for i in (0..n - 1 + pad).rev() {
        if i >= pad {
            load(i - pad, sample);
        } // else: continuity padding, `sample` still holds s[0].
        let (head, tail) = sums.split_at_mut((i + 1) * lanes);
        add(&mut head[i * lanes..], &tail[..lanes], sample);
    }
}

/// The second step of the triangle filter of `size <= pad` over `B` (in
/// `sums`, as [`integrate_backward`] left it, read only): the box forward
/// and the forward integral into `forward` (`(n + size) * lanes`), and
/// `out` at the `wanted` positions (ascending), emitted in order with their
/// index in `wanted`. `scratch` holds at least `lanes` values.
#[inline(always)]
fn filter_forward(
    (n, lanes, size, pad): (usize, usize, usize, usize),
    sums: &[f32],
    forward: &mut [f32],
    scratch: &mut [f32],
    wanted: &[u32],
    mut emit: impl FnMut(usize, &[f32]),
) {
    debug_assert!(size <= pad);
    let out = &mut scratch[..lanes];
    let forward = &mut forward[..(n + size) * lanes];
    // B[i - size] (i from size - pad on) starts at b(i).
    let b = |i: usize| (i + pad - size) * lanes;
    let last = &sums[b(n - 1 + size)..][..lanes];
    let scale = (1.0 / (size as f64 * size as f64)) as f32;
    let mut next_wanted = wanted.iter().copied().enumerate().peekable();
    // Position p = i - size; C[p] at forward[i * lanes..].
    for i in 0..n + size {
        let p = i as isize - size as isize;
        let (head, tail) = forward.split_at_mut(i * lanes);
        let cur = &mut tail[..lanes];
        // C[-size] = D[-size]: VLFeat's forward integration starts one later.
        // Adding +0.0 instead is exact: D is a difference of ordered sums of
        // non-negative values, so it is never -0.0 (NaN stays NaN).
        let prev = if i > 0 {
            &head[(i - 1) * lanes..]
        } else {
            &*zeros_like(out)
        };
        if i < n {
            box_and_integrate(cur, &sums[b(i)..], &sums[b(i + size)..], prev);
        } else {
            // Past the end the last sample repeats; VLFeat writes it as
            // B[p] - B[n-1] * (n - size - p), a non-positive count.
            let f = (n as isize - size as isize - p) as f32;
            box_end_and_integrate(cur, &sums[b(i)..], last, f, prev);
        }
        if let Some(&(k, q)) = next_wanted.peek()
            && p == q as isize
        {
            scaled_difference(out, cur, &head[(i - size) * lanes..], scale);
            emit(k, out);
            next_wanted.next();
        }
    }
}

/// Fill `row` with zeros and return it (the "previous" row of the first step).
#[inline(always)]
fn zeros_like(row: &mut [f32]) -> &mut [f32] {
    row.fill(0.0);
    row
}

// Row kernels of the triangle filter. Each takes its rows as separate slice
// arguments (so the compiler knows they do not overlap and vectorises) and
// rounds after every operation, in VLFeat's order.

/// `dst = a + b`.
#[inline(always)]
fn add(dst: &mut [f32], a: &[f32], b: &[f32]) {
    let n = dst.len();
    let (a, b) = (&a[..n], &b[..n]);
    for i in 0..n {
        dst[i] = a[i] + b[i];
    }
}

/// `dst = (cur - ahead) + prev`: D[p] = B[p] - B[p + size], C[p] = D[p] + C[p-1].
#[inline(always)]
fn box_and_integrate(dst: &mut [f32], cur: &[f32], ahead: &[f32], prev: &[f32]) {
    let n = dst.len();
    let (cur, ahead, prev) = (&cur[..n], &ahead[..n], &prev[..n]);
    for i in 0..n {
        dst[i] = (cur[i] - ahead[i]) + prev[i];
    }
}

/// `dst = (cur - last * f) + prev`, the box near the end of the signal.
#[inline(always)]
fn box_end_and_integrate(dst: &mut [f32], cur: &[f32], last: &[f32], f: f32, prev: &[f32]) {
    let n = dst.len();
    let (cur, last, prev) = (&cur[..n], &last[..n], &prev[..n]);
    for i in 0..n {
        dst[i] = (cur[i] - last[i] * f) + prev[i];
    }
}

/// `out = scale * (a - b)`: the second box, normalised.
#[inline(always)]
fn scaled_difference(out: &mut [f32], a: &[f32], b: &[f32], scale: f32) {
    let n = out.len();
    let (a, b) = (&a[..n], &b[..n]);
    for i in 0..n {
        out[i] = scale * (a[i] - b[i]);
    }
}

/// One row of orientation plane `t`: the lower share where `t` is the lower
/// bin, the upper share where `t` is the bin above `below`, else 0.
#[inline(always)]
fn plane_row(dst: &mut [f32], bins: &[u32], lower: &[f32], upper: &[f32], t: u32, below: u32) {
    let n = dst.len();
    let (bins, lower, upper) = (&bins[..n], &lower[..n], &upper[..n]);
    for i in 0..n {
        // Both loads unconditional: a pure select, which vectorises.
        let (b, lo, hi) = (bins[i], lower[i], upper[i]);
        dst[i] = if b == t {
            lo
        } else if b == below {
            hi
        } else {
            0.0
        };
    }
}

/// Sample the filtered planes at every keypoint's 16 bin centres, weight them
/// by the flat window, and write keypoints, masses and normalised descriptors
/// (the end of `_vl_dsift_with_flat_window` and of `vl_dsift_process`).
#[inline(always)]
fn assemble(
    spec: &DsiftSpec,
    layout: &Layout,
    centres: &[f32],
    nx: u32,
    ny: u32,
    out: &mut DenseDescriptors,
) {
    let (nx, ny) = (nx as usize, ny as usize);
    let n_cols = layout.cols.len();
    let step = spec.step as f32;
    // `deltaCenterX = 0.5F * binSizeX * (numBinX - 1)`, exact in f32.
    let to_centre = 0.5 * spec.bin_size as f32 * (NUM_SPATIAL_BINS - 1) as f32;
    let frame = spec.frame_size();
    let area = (frame * frame) as f32;

    // After what `out` holds already (the scales before, appended). Each
    // descriptor's 16 bins of 8 orientations are appended in their order
    // (spatial row, column, orientation), not written into zeros (zeroing
    // the frame's 2.25 MB first was about 1 M instructions thrown away).
    let start = out.values.len();
    out.values.reserve(nx * ny * DESCRIPTOR_LEN);
    for j in 0..ny {
        for i in 0..nx {
            out.keypoints
                .push([i as f32 * step + to_centre, j as f32 * step + to_centre]);
            for by in 0..NUM_SPATIAL_BINS {
                let r = layout.frame_rows[j * NUM_SPATIAL_BINS + by] as usize;
                for bx in 0..NUM_SPATIAL_BINS {
                    let c = layout.frame_cols[i * NUM_SPATIAL_BINS + bx] as usize;
                    let weight = spec.bin_weights[by * NUM_SPATIAL_BINS + bx];
                    let src = &centres[(r * n_cols + c) * NUM_ORIENTATIONS..][..NUM_ORIENTATIONS];
                    out.values.extend(src.iter().map(|&s| weight * s));
                }
            }
        }
    }
    let values = &mut out.values[start..];

    // Mass, normalise, clamp, normalise. Every sum runs over one descriptor
    // in index order, as VLFeat's loops do: the order is part of the result.
    // GROUP descriptors go side by side so that their sums, each sequential,
    // overlap in the pipeline instead of waiting on one another.
    let mut groups = values.chunks_exact_mut(GROUP * DESCRIPTOR_LEN);
    for g in &mut groups {
        let masses = side_by_side_sums::<GROUP>(g, DESCRIPTOR_LEN, |v| v);
        out.norms.extend(masses.iter().map(|&m| m / area));
        normalise_group(g);
        clamp(g);
        normalise_group(g);
    }
    for d in groups.into_remainder().chunks_exact_mut(DESCRIPTOR_LEN) {
        let mass = d.iter().fold(0.0f32, |acc, &v| acc + v);
        out.norms.push(mass / area);
        normalise(d);
        clamp(d);
        normalise(d);
    }
}

/// Descriptors normalised side by side in [`assemble`].
const GROUP: usize = SIDE_BY_SIDE;

/// [`normalise`] for GROUP descriptors at once (same operations).
#[inline(always)]
fn normalise_group(g: &mut [f32]) {
    let sums = side_by_side_sums::<GROUP>(g, DESCRIPTOR_LEN, |v| v * v);
    for (d, sq) in g.chunks_exact_mut(DESCRIPTOR_LEN).zip(sums) {
        divide(d, fast_sqrt(sq) + EPSILON);
    }
}

/// `_vl_dsift_normalize_histogram`: divide by `fast_sqrt(sum v^2) + eps`.
#[inline(always)]
fn normalise(d: &mut [f32]) {
    let sq = d.iter().fold(0.0f32, |acc, &v| acc + v * v);
    divide(d, fast_sqrt(sq) + EPSILON);
}

/// Divide (not multiply by the reciprocal: VLFeat divides).
#[inline(always)]
fn divide(d: &mut [f32], norm: f32) {
    for v in d.iter_mut() {
        *v /= norm;
    }
}

/// Lowe's clamp at 0.2.
#[inline(always)]
fn clamp(d: &mut [f32]) {
    for v in d.iter_mut() {
        if *v > CLAMP {
            *v = CLAMP;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn spec(step: u32, bin_size: u32) -> DsiftSpec {
        DsiftOptions { step, bin_size }.validate().unwrap()
    }

    fn run(spec: &DsiftSpec, image: &[f32], w: u32, h: u32) -> DenseDescriptors {
        let mut ws = DsiftWorkspace::new();
        let mut out = DenseDescriptors::new();
        compute(spec, image, w, h, &mut ws, &mut out);
        out
    }

    /// A deterministic pseudo-random image in [0, 1] (splitmix64).
    fn noise(w: u32, h: u32, seed: u64) -> Vec<f32> {
        let mut s = seed;
        (0..w * h)
            .map(|_| {
                s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = s;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
            })
            .collect()
    }

    fn l2(d: &[f32]) -> f32 {
        d.iter().map(|v| v * v).sum::<f32>().sqrt()
    }

    /// The dispatched pass (AVX2 on a CPU that has it) against the same
    /// pass inlined here, compiled for the baseline: the same bits.
    #[test]
    fn the_avx2_build_gives_the_baseline_builds_bits() {
        let (w, h) = (83, 61);
        let image = noise(w, h, 7);
        let specs: Vec<DsiftSpec> = [4, 6, 8]
            .iter()
            .map(|&bin_size| DsiftOptions { step: 5, bin_size }.validate().unwrap())
            .collect();
        let (w, h) = (w as usize, h as usize);
        let (mut ws, mut dispatched) = (DsiftWorkspace::new(), DenseDescriptors::new());
        compute_scales(
            &specs,
            &image,
            w,
            h,
            &mut ws,
            &mut dispatched,
            None::<fn(&DenseDescriptors)>,
        );
        let (mut ws, mut baseline) = (DsiftWorkspace::new(), DenseDescriptors::new());
        compute_scales_inlined(
            &specs,
            &image,
            w,
            h,
            &mut ws,
            &mut baseline,
            None::<fn(&DenseDescriptors)>,
        );
        assert!(!baseline.is_empty());
        let bits = |d: &DenseDescriptors| {
            d.values
                .iter()
                .chain(&d.norms)
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&dispatched), bits(&baseline));
        assert_eq!(dispatched.keypoints, baseline.keypoints);
    }

    #[test]
    fn default_is_lazebnik_grid() {
        assert_eq!(
            DsiftOptions::default(),
            DsiftOptions {
                step: 8,
                bin_size: 4
            }
        );
        let s = DsiftOptions::default().validate().unwrap();
        assert_eq!(s.frame_size(), 13);
    }

    #[test]
    fn validate_names_the_bad_key() {
        let err = DsiftOptions {
            step: 0,
            bin_size: 4,
        }
        .validate()
        .unwrap_err();
        assert_eq!(err.key, "step");
        assert!(err.problem.contains("got 0"), "{err}");
        let err = DsiftOptions {
            step: 8,
            bin_size: MAX_BIN_SIZE + 1,
        }
        .validate()
        .unwrap_err();
        assert_eq!(err.key, "bin_size");
        assert!(
            DsiftOptions {
                step: MAX_STEP + 1,
                bin_size: 4
            }
            .validate()
            .is_err()
        );
        assert!(
            DsiftOptions {
                step: MAX_STEP,
                bin_size: MAX_BIN_SIZE
            }
            .validate()
            .is_ok()
        );
    }

    #[test]
    fn options_deserialize_with_defaults_and_reject_unknown_keys() {
        let o: DsiftOptions = toml::from_str("step = 4").unwrap();
        assert_eq!(
            o,
            DsiftOptions {
                step: 4,
                bin_size: 4
            }
        );
        assert!(toml::from_str::<DsiftOptions>("stride = 4").is_err());
    }

    #[test]
    fn grid_matches_vlfeat_formula() {
        let s = spec(8, 4);
        // (320 - 1 - 12) / 8 + 1 = 39, (180 - 1 - 12) / 8 + 1 = 21
        assert_eq!(s.grid(320, 180), (39, 21));
        assert_eq!(s.keypoint_count(320, 180), 819);
        assert_eq!(s.grid(13, 13), (1, 1));
        assert_eq!(s.grid(12, 100), (0, 11));
        assert_eq!(s.keypoint_count(12, 100), 0);
        assert_eq!(s.grid(0, 0), (0, 0));
        // frame 25: (96 - 24) / 3 + 1 = 25, (60 - 24) / 3 + 1 = 13
        assert_eq!(spec(3, 8).grid(97, 61), (25, 13));
    }

    #[test]
    fn keypoints_are_frame_centres_row_by_row() {
        let s = spec(8, 4);
        let out = run(&s, &noise(40, 30, 1), 40, 30);
        assert_eq!(out.grid, (4, 3));
        assert_eq!(out.keypoints[0], [6.0, 6.0]);
        assert_eq!(out.keypoints[1], [14.0, 6.0]);
        assert_eq!(out.keypoints[4], [6.0, 14.0]);
        let odd = run(&spec(2, 3), &noise(20, 20, 1), 20, 20);
        assert_eq!(odd.keypoints[0], [4.5, 4.5]);
    }

    #[test]
    fn images_smaller_than_a_frame_give_nothing() {
        let s = spec(8, 4);
        for (w, h) in [(0, 0), (1, 1), (12, 12), (12, 200), (200, 3), (0, 50)] {
            let img = vec![0.5; (w * h) as usize];
            let out = run(&s, &img, w, h);
            assert!(out.is_empty(), "{w}x{h}");
            assert_eq!(out.len(), 0);
            assert!(out.values.is_empty() && out.norms.is_empty());
        }
    }

    #[test]
    fn flat_image_gives_zero_descriptors_and_zero_norm() {
        let s = spec(8, 4);
        let out = run(&s, &vec![0.5; 64 * 48], 64, 48);
        assert_eq!(out.len(), s.keypoint_count(64, 48));
        assert!(out.values.iter().all(|&v| v == 0.0));
        assert!(out.norms.iter().all(|&v| v == 0.0));
    }

    /// Flat 40x40 image where only pixel (5, 5) has a gradient, of
    /// magnitude 1.1e-4 (just above VLFeat's floor), pointing along -x.
    fn one_faint_gradient() -> Vec<f32> {
        let mut img = vec![0.5f32; 40 * 40];
        img[5 * 40 + 4] += 2.2e-4;
        img
    }

    #[test]
    fn one_faint_gradient_gives_a_full_strength_descriptor_with_a_tiny_norm() {
        // Pixel (5, 5) is on the rim of keypoint (14, 14)'s support (frame
        // start 8, offset -3 in x and y): its squared sum is about 1e-11,
        // below 1e-8, so VLFeat divides by FLT_EPSILON alone, the value
        // saturates at the clamp and the patch comes out a unit vector as
        // strong as a textured one. Only the norm tells it apart.
        let out = run(&spec(8, 4), &one_faint_gradient(), 40, 40);
        assert_eq!(out.keypoints[5], [14.0, 14.0]);
        let d = out.descriptor(5);
        assert!((l2(d) - 1.0).abs() < 1e-4);
        let top = d.iter().copied().fold(0.0, f32::max);
        // (The gradient points along -x, at the boundary of orientations 3
        // and 4: 0.98 and 0.18 here, where a textured patch has many values.)
        assert!(top > 0.9, "largest value {top}");
        assert!(out.norms[5] < 1e-7, "norm {}", out.norms[5]);
        // Keypoint (6, 6) sees the same pixel nearer its bin centre: normal.
        assert!(out.norms[0] > out.norms[5]);
    }

    #[test]
    fn vertical_edge_lands_in_orientation_zero() {
        // Dark left half, bright right half: gradients point along +x.
        let (w, h) = (40u32, 30u32);
        let img: Vec<f32> = (0..w * h)
            .map(|i| if i % w >= 20 { 1.0 } else { 0.0 })
            .collect();
        let out = run(&spec(8, 4), &img, w, h);
        let mut touched = 0;
        for d in out.descriptors() {
            let total: f32 = d.iter().map(|v| v * v).sum();
            if total == 0.0 {
                continue;
            }
            touched += 1;
            let along_x: f32 = d.iter().step_by(8).map(|v| v * v).sum();
            assert!(along_x > 0.99 * total, "{along_x} of {total}");
        }
        assert!(touched > 0);
    }

    #[test]
    fn fast_math_matches_its_documented_accuracy() {
        for i in 0..2000 {
            let a = i as f32 * 0.0031 - 3.1;
            // (At magnitudes near FLT_EPSILON the epsilon VLFeat adds to |y| adds
            // its own bias; frames in [0, 1] have gradients of 1/510 or more.)
            for r in [2e-3f32, 0.5, 1.0, 7.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let err = (fast_atan2(y, x) - y.atan2(x)).abs();
                let err = err.min((err - TWO_PI).abs());
                assert!(err < 0.0062, "atan2({y}, {x}) off by {err}");
            }
        }
        for x in [1e-7f32, 1e-4, 0.3, 1.0, 2.0, 123.4, 1e6] {
            let rel = (fast_sqrt(x) - x.sqrt()).abs() / x.sqrt();
            assert!(rel < 1e-5, "sqrt({x}) rel err {rel}");
        }
        assert_eq!(fast_sqrt(9e-9), 0.0);
        // VLFeat's `x < 1e-8` in double, as an f32 test, around the edge.
        let mut x = f32::from_bits(SQRT_FLOOR.to_bits() - 3);
        for _ in 0..7 {
            assert_eq!(fast_sqrt(x) == 0.0, f64::from(x) < 1e-8, "{x:e}");
            x = f32::from_bits(x.to_bits() + 1);
        }
        assert_eq!(fast_sqrt(0.0), 0.0);
    }

    #[test]
    fn orientation_shares_sum_to_the_magnitude() {
        for (gx, gy) in [
            (1.0f32, 0.0f32),
            (0.0, 1.0),
            (-0.3, 0.2),
            (0.1, -0.7),
            (-1.0, -1e-9),
        ] {
            let (b, lo, hi) = bin_gradient(gx, gy);
            assert!((b as usize) < NUM_ORIENTATIONS);
            assert!(lo >= 0.0 && hi >= 0.0);
            let m = (gx * gx + gy * gy).sqrt();
            assert!((lo + hi - m).abs() < 1e-5 * m.max(1.0));
        }
    }

    /// Direct triangular convolution with edge replication: what
    /// the triangle filter must compute, up to the running sums' rounding.
    fn naive_triangle(s: &[f64], size: usize, p: usize) -> f64 {
        let n = s.len() as isize;
        let size = size as isize;
        let mut acc = 0.0;
        for k in p as isize - size + 1..p as isize + size {
            let v = s[k.clamp(0, n - 1) as usize];
            acc += v * (size - (k - p as isize).abs()) as f64;
        }
        acc / (size * size) as f64
    }

    /// The triangle filter of `size` over `signal` (`n` positions of
    /// `lanes`), its backward integral run `pad` past the start.
    fn triangle(signal: &[f32], n: usize, lanes: usize, size: usize, pad: usize) -> Vec<f32> {
        let mut sums = vec![0.0; (n + pad) * lanes];
        let mut forward = vec![0.0; (n + size) * lanes];
        let mut scratch = vec![0.0; lanes];
        integrate_backward(n, lanes, pad, &mut sums, &mut scratch, |p, row| {
            row.copy_from_slice(&signal[p * lanes..(p + 1) * lanes]);
        });
        let wanted: Vec<u32> = (0..n as u32).collect();
        let mut got = vec![0.0f32; n * lanes];
        filter_forward(
            (n, lanes, size, pad),
            &sums,
            &mut forward,
            &mut scratch,
            &wanted,
            |k, row| got[k * lanes..(k + 1) * lanes].copy_from_slice(row),
        );
        got
    }

    #[test]
    fn triangle_filter_is_a_replicate_padded_triangular_convolution() {
        for (n, size) in [(1usize, 1usize), (5, 3), (7, 7), (3, 8), (40, 4), (61, 6)] {
            let lanes = 3;
            let signal = noise(n as u32, lanes as u32, n as u64);
            let got = triangle(&signal, n, lanes, size, size);
            for lane in 0..lanes {
                let s: Vec<f64> = (0..n)
                    .map(|p| f64::from(signal[p * lanes + lane]))
                    .collect();
                for p in 0..n {
                    let want = naive_triangle(&s, size, p);
                    let have = f64::from(got[p * lanes + lane]);
                    assert!(
                        (want - have).abs() < 1e-5,
                        "n {n} size {size} p {p}: {have} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn one_backward_integral_serves_every_smaller_size_bit_for_bit() {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (n, size) in [(1usize, 1usize), (5, 3), (3, 8), (40, 4), (61, 6)] {
            let lanes = 5;
            let signal = noise(n as u32, lanes as u32, 7 + n as u64);
            let alone = bits(&triangle(&signal, n, lanes, size, size));
            for pad in [size + 1, size + 4, 64] {
                let shared = bits(&triangle(&signal, n, lanes, size, pad));
                assert_eq!(shared, alone, "n {n} size {size} pad {pad}");
            }
        }
    }

    #[test]
    fn window_weights_peak_in_the_middle_and_are_symmetric() {
        let s = spec(8, 4);
        let w = s.bin_weights;
        assert_eq!(w[0], w[3]);
        assert_eq!(w[5], w[6]);
        assert_eq!(w[1], w[4]);
        assert!(w[5] > w[1] && w[1] > w[0]);
        // bin^2 times a mean of Gaussian values in (0, 1].
        assert!(w.iter().all(|&v| v > 0.0 && v <= 16.0));
    }

    #[test]
    fn workspace_reuse_across_sizes_changes_nothing() {
        let s = spec(4, 4);
        let a = noise(50, 40, 3);
        let b = noise(97, 61, 4);
        let mut ws = DsiftWorkspace::new();
        let mut out = DenseDescriptors::new();
        compute(&s, &a, 50, 40, &mut ws, &mut out);
        compute(&s, &b, 97, 61, &mut ws, &mut out);
        assert_eq!(out, run(&s, &b, 97, 61));
        compute(&s, &a, 50, 40, &mut ws, &mut out);
        assert_eq!(out, run(&s, &a, 50, 40));
        compute(&spec(3, 8), &b, 97, 61, &mut ws, &mut out);
        assert_eq!(out, run(&spec(3, 8), &b, 97, 61));
        // Buffers only grow: a smaller image and bin after larger ones.
        compute(&spec(5, 6), &a, 50, 40, &mut ws, &mut out);
        assert_eq!(out, run(&spec(5, 6), &a, 50, 40));
    }

    #[test]
    fn compute_gray_scales_to_unit_range() {
        let s = spec(8, 4);
        let g = image::GrayImage::from_fn(45, 33, |x, y| {
            image::Luma([((x * 37 + y * 91) % 256) as u8])
        });
        let mut ws = DsiftWorkspace::new();
        let mut out = DenseDescriptors::new();
        compute_gray(&s, &g, &mut ws, &mut out);
        let f: Vec<f32> = g.as_raw().iter().map(|&p| f32::from(p) / 255.0).collect();
        assert_eq!(out, run(&s, &f, 45, 33));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn descriptors_are_unit_or_zero(
            w in 4u32..70, h in 4u32..50, step in 1u32..10, bin in 1u32..7,
            seed in any::<u64>(), contrast in prop_oneof![Just(1.0f32), Just(1e-3), Just(0.0)],
        ) {
            let s = spec(step, bin);
            let img: Vec<f32> = noise(w, h, seed).iter().map(|v| 0.5 + contrast * (v - 0.5)).collect();
            let out = run(&s, &img, w, h);
            let n = s.keypoint_count(w, h);
            prop_assert_eq!(out.len(), n);
            prop_assert_eq!(out.values.len(), n * DESCRIPTOR_LEN);
            prop_assert_eq!(out.norms.len(), n);
            prop_assert_eq!(out.grid, s.grid(w, h));
            for (d, &m) in out.descriptors().zip(&out.norms) {
                prop_assert_eq!(d.len(), DESCRIPTOR_LEN);
                prop_assert!(d.iter().all(|&v| (0.0..=1.0 + 1e-5).contains(&v)));
                prop_assert!(m >= 0.0);
                let norm = l2(d);
                if norm == 0.0 {
                    prop_assert_eq!(m, 0.0);
                } else {
                    prop_assert!((norm - 1.0).abs() < 1e-4, "norm {}", norm);
                }
            }
            // Deterministic, including through a reused workspace.
            let mut ws = DsiftWorkspace::new();
            let mut again = DenseDescriptors::new();
            compute(&s, &noise(9, 9, 0), 9, 9, &mut ws, &mut again);
            compute(&s, &img, w, h, &mut ws, &mut again);
            prop_assert_eq!(&out, &again);
        }
    }
}
