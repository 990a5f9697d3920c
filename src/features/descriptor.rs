//! Frame descriptors from a frame's local features and the codebook: the
//! paper's HBOF, MDT and CMD, and VLAD, with the options that make them
//! stronger (RootSIFT, a spatial pyramid, PCA whitening).
//!
//! All start from the distance table of the paper's Eq. 2, here the `m x K`
//! matrix of Euclidean distances between the frame's `m` dense SIFT
//! descriptors and the `K` centroids:
//!
//! - **HBOF** (the baseline "histogram of bag of features"): the fraction of
//!   the frame's features whose nearest centroid is `j`, for each `j` (L1 = 1).
//! - **MDT** (Eq. 4): `d_j = min_i ||f_i - c_j||`, the smallest distance any
//!   feature of the frame has to centroid `j`. Length `K`.
//! - **CMD** (Eq. 5-6, with the sub-parts of Fig. 1): MDT transformed part by
//!   part; see [`super::cmd`] for how the loose equations are read.
//! - **VLAD** (Jégou et al., CVPR 2010): per centroid, the sum of the residuals
//!   `f_i - c_j` of the features nearest to it; signed square root ("power
//!   normalisation", Perronnin et al. 2010) and per-centroid L2 ("intra
//!   normalisation", Arandjelović & Zisserman, CVPR 2013). Length `128 K`.
//!
//! Eq. 3 (`COD`, a diagonal of `Dt x Dt`) is not used by CMD in the paper
//! and is not computed here.
//!
//! Options ([`DescriptorSpec`], written `vlad+root+sp2+pca256`):
//! - `root`: RootSIFT (Arandjelović & Zisserman 2012): L1-normalise each SIFT
//!   descriptor and take square roots, so Euclidean distance compares
//!   histograms by the Hellinger kernel. The codebook is trained on RootSIFT.
//! - `ms`: multi-scale dense SIFT, bins of b, 1.5 b and 2 b pixels on the same
//!   grid (as `vl_phow`'s sizes 4, 6, 8 for b = 4), one codebook for all.
//! - `contrast`: drop texture-less patches, as `vl_phow` does (mass below
//!   0.005, VLFeat's default for images in [0, 1]).
//! - `sp<L>`: spatial pyramid (Lazebnik et al. 2006, the paper's source): the
//!   descriptor of the whole frame and of each cell of a 2x2, ... LxL grid,
//!   concatenated. This is the paper's point, the spatial relation of words.
//! - `pca<D>`: PCA whitening to `D` dimensions learned on the enrolled
//!   frames (Jégou & Chum, ECCV 2012), then L2.
//! - `k<N>`: codebook size (default the paper's 260).
//! - `gv<N>`: re-rank the N best landmarks by geometric verification of
//!   local feature matches ([`super::verify`]).
//!
//! Invariants: an [`Encoder`] never fails once built; every descriptor it
//! writes has length [`Encoder::len`] and only finite values. A frame without
//! features gives an all-zero vector, which the matcher treats as "matches
//! nothing" (zero variance).

use std::fmt;
use std::str::FromStr;

use super::cmd::{CmdModel, CmdSpec};
use super::codebook::Codebook;
use super::gemm::{Matrix, Packed, nearest_rows, sgemm_packed};
use super::kernels::{SIDE_BY_SIDE, row_sums, side_by_side_sums};
use super::quantised::QuantisedQuery;
use super::whiten::Whitening;

/// The descriptor families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DescriptorKind {
    Hbof,
    Mdt,
    Cmd,
    Vlad,
}

impl DescriptorKind {
    pub const ALL: [DescriptorKind; 4] = [
        DescriptorKind::Hbof,
        DescriptorKind::Mdt,
        DescriptorKind::Cmd,
        DescriptorKind::Vlad,
    ];

    pub fn name(self) -> &'static str {
        match self {
            DescriptorKind::Hbof => "hbof",
            DescriptorKind::Mdt => "mdt",
            DescriptorKind::Cmd => "cmd",
            DescriptorKind::Vlad => "vlad",
        }
    }

    /// Stable code for file headers.
    pub fn code(self) -> u16 {
        match self {
            DescriptorKind::Hbof => 1,
            DescriptorKind::Mdt => 2,
            DescriptorKind::Cmd => 3,
            DescriptorKind::Vlad => 4,
        }
    }

    pub fn from_code(code: u16) -> Option<DescriptorKind> {
        DescriptorKind::ALL.into_iter().find(|k| k.code() == code)
    }

    /// Values per pyramid cell for a codebook of `k` words of `dim`.
    fn cell_len(self, k: usize, dim: usize) -> usize {
        match self {
            DescriptorKind::Vlad => k * dim,
            _ => k,
        }
    }
}

impl fmt::Display for DescriptorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for DescriptorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        DescriptorKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = DescriptorKind::ALL.iter().map(|k| k.name()).collect();
                format!("unknown descriptor {s:?} (known: {})", names.join(", "))
            })
    }
}

/// `vl_phow`'s contrast threshold for images in [0, 1].
pub const CONTRAST_THRESHOLD: f32 = 0.005;
/// Largest pyramid level accepted (8x8 cells).
pub const MAX_PYRAMID: u32 = 8;

/// How the local features are prepared before encoding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalSpec {
    pub root_sift: bool,
    /// Features with a VLFeat mass below this are dropped (0 keeps all).
    pub min_mass: f32,
}

/// A descriptor with all its options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DescriptorSpec {
    pub kind: DescriptorKind,
    pub local: LocalSpec,
    /// Codebook size.
    pub k: usize,
    /// Pyramid levels 1..=pyramid (1 = the whole frame only).
    pub pyramid: u32,
    /// PCA-whitened output dimensions (None = raw).
    pub whiten: Option<usize>,
    /// Dense SIFT at bin sizes b, 1.5 b and 2 b instead of b alone.
    pub multiscale: bool,
    /// Re-rank this many best landmarks by geometric verification.
    pub verify: Option<usize>,
    pub cmd: CmdSpec,
}

impl DescriptorSpec {
    /// The paper's descriptor of `kind`, K = 260, no options.
    pub fn paper(kind: DescriptorKind) -> DescriptorSpec {
        DescriptorSpec {
            kind,
            local: LocalSpec {
                root_sift: false,
                min_mass: 0.0,
            },
            k: super::codebook::DEFAULT_K,
            pyramid: 1,
            whiten: None,
            multiscale: false,
            verify: None,
            cmd: CmdSpec::default(),
        }
    }

    /// Dense SIFT bin sizes for a base bin size.
    pub fn bins(&self, base: u32) -> Vec<u32> {
        if self.multiscale {
            vec![base, base * 3 / 2, base * 2]
        } else {
            vec![base]
        }
    }

    /// Pyramid cells: 1 + 4 + ... + L^2.
    pub fn cells(&self) -> usize {
        (1..=self.pyramid as usize).map(|l| l * l).sum()
    }

    /// Length before whitening.
    pub fn raw_len(&self, dim: usize) -> usize {
        self.kind.cell_len(self.k, dim) * self.cells()
    }

    /// What the codebook depends on: specs with equal keys share one.
    pub fn codebook_key(&self) -> (bool, bool, u32, usize) {
        (
            self.multiscale,
            self.local.root_sift,
            self.local.min_mass.to_bits(),
            self.k,
        )
    }
}

impl fmt::Display for DescriptorSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.kind.name())?;
        if self.multiscale {
            f.write_str("+ms")?;
        }
        if self.local.root_sift {
            f.write_str("+root")?;
        }
        if self.local.min_mass > 0.0 {
            f.write_str("+contrast")?;
        }
        if self.k != super::codebook::DEFAULT_K {
            write!(f, "+k{}", self.k)?;
        }
        if self.pyramid > 1 {
            write!(f, "+sp{}", self.pyramid)?;
        }
        if let Some(d) = self.whiten {
            write!(f, "+pca{d}")?;
        }
        if let Some(n) = self.verify {
            write!(f, "+gv{n}")?;
        }
        Ok(())
    }
}

impl FromStr for DescriptorSpec {
    type Err = String;
    /// `kind[+option...]`, options `ms`, `root`, `contrast`, `k<N>`, `sp<L>`, `pca<D>`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut parts = s.split('+');
        let kind: DescriptorKind = parts.next().unwrap_or("").parse()?;
        let mut spec = DescriptorSpec::paper(kind);
        for opt in parts {
            let number = |prefix: &str| -> Result<usize, String> {
                opt[prefix.len()..].parse::<usize>().map_err(|_| {
                    format!("descriptor option {opt:?}: {prefix} needs a whole number")
                })
            };
            match opt {
                "root" => spec.local.root_sift = true,
                "ms" => spec.multiscale = true,
                "contrast" => spec.local.min_mass = CONTRAST_THRESHOLD,
                o if o.starts_with("pca") => spec.whiten = Some(number("pca")?),
                o if o.starts_with("gv") => spec.verify = Some(number("gv")?),
                o if o.starts_with("sp") => spec.pyramid = number("sp")? as u32,
                o if o.starts_with('k') => spec.k = number("k")?,
                _ => {
                    return Err(format!(
                        "unknown descriptor option {opt:?} in {s:?} (known: ms, root, contrast, k<N>, sp<L>, pca<D>, gv<N>)"
                    ));
                }
            }
        }
        if !(2..=65_536).contains(&spec.k) {
            return Err(format!("{s:?}: codebook size must be in 2..=65536"));
        }
        if !(1..=MAX_PYRAMID).contains(&spec.pyramid) {
            return Err(format!(
                "{s:?}: pyramid levels must be in 1..={MAX_PYRAMID}"
            ));
        }
        if spec.whiten == Some(0) {
            return Err(format!("{s:?}: pca needs at least 1 dimension"));
        }
        Ok(spec)
    }
}

/// The local features of one frame, as the encoder reads them.
#[derive(Debug, Clone, Copy)]
pub struct LocalFeatures<'a> {
    /// Row-major, `dim` values per feature.
    pub values: &'a [f32],
    pub dim: usize,
    /// Keypoint `[x, y]` per feature (empty: all in the first cell).
    pub positions: &'a [[f32; 2]],
    /// VLFeat's mass per feature (empty: all kept).
    pub masses: &'a [f32],
    /// Size of the image the positions are in.
    pub width: u32,
    pub height: u32,
}

impl LocalFeatures<'_> {
    /// Features without positions (tests, codebook samples).
    pub fn values_only(values: &[f32], dim: usize) -> LocalFeatures<'_> {
        LocalFeatures {
            values,
            dim,
            positions: &[],
            masses: &[],
            width: 1,
            height: 1,
        }
    }

    pub fn len(&self) -> usize {
        self.values.len().checked_div(self.dim).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Per-frame scratch, reused across frames.
#[derive(Debug, Default)]
pub struct EncodeWorkspace {
    /// Prepared (filtered, RootSIFT) features.
    prepared: Vec<f32>,
    /// Pyramid cell of each prepared feature at each level.
    cells: Vec<u32>,
    /// The `m x K` squared-distance table (Eq. 2, squared).
    distances: Vec<f32>,
    feature_norms: Vec<f32>,
    nearest: Vec<u32>,
    mdt: Vec<f32>,
    raw: Vec<f32>,
    /// The raw descriptor quantised for the int8 whitening.
    query: QuantisedQuery,
}

/// Apply `spec` to raw SIFT: drop flat patches, RootSIFT. Appends rows of
/// `features` to `out` and their cell index per pyramid level to `cells`
/// (`levels` entries per kept feature).
#[inline(always)]
pub fn prepare(
    spec: &LocalSpec,
    features: LocalFeatures<'_>,
    levels: u32,
    out: &mut Vec<f32>,
    cells: &mut Vec<u32>,
) {
    out.clear();
    cells.clear();
    let dim = features.dim.max(1);
    if !spec.root_sift {
        for (i, row) in features.values.chunks_exact(dim).enumerate() {
            push_feature(spec, &features, levels, (i, row, None), (out, cells));
        }
        return;
    }
    // RootSIFT's L1 sums SIDE_BY_SIDE rows at a time, each in index order;
    // each kept row is copied and made RootSIFT while it is in cache (a
    // copy of the frame's 2.25 MB, then a pass over it, read it twice).
    let mut groups = features.values.chunks_exact(SIDE_BY_SIDE * dim);
    let mut i = 0;
    for g in groups.by_ref() {
        let l1s = side_by_side_sums::<SIDE_BY_SIDE>(g, dim, f32::abs);
        for (row, l1) in g.chunks_exact(dim).zip(l1s) {
            push_feature(spec, &features, levels, (i, row, Some(l1)), (out, cells));
            i += 1;
        }
    }
    for row in groups.remainder().chunks_exact(dim) {
        let [l1] = side_by_side_sums::<1>(row, dim, f32::abs);
        push_feature(spec, &features, levels, (i, row, Some(l1)), (out, cells));
        i += 1;
    }
}

/// [`prepare`] of feature `i` (`row`, its RootSIFT when its L1 norm is
/// given), unless its mass drops it: appended, and its cells. A function,
/// not a closure: a closure is not always inlined, and then it is compiled
/// for the baseline, outside [`super::avx2::run`] (2 % of the ratio bench's
/// samples).
#[inline(always)]
fn push_feature(
    spec: &LocalSpec,
    features: &LocalFeatures<'_>,
    levels: u32,
    (i, row, l1): (usize, &[f32], Option<f32>),
    (out, cells): (&mut Vec<f32>, &mut Vec<u32>),
) {
    if spec.min_mass > 0.0 && features.masses.get(i).is_some_and(|&m| m < spec.min_mass) {
        return;
    }
    let start = out.len();
    out.extend_from_slice(row);
    if let Some(l1) = l1 {
        root_sift(&mut out[start..], l1);
    }
    let [x, y] = features.positions.get(i).copied().unwrap_or([0.0, 0.0]);
    for level in 1..=levels {
        let cx = ((x / features.width.max(1) as f32) * level as f32).clamp(0.0, level as f32 - 1.0)
            as u32;
        let cy = ((y / features.height.max(1) as f32) * level as f32).clamp(0.0, level as f32 - 1.0)
            as u32;
        cells.push(cy * level + cx);
    }
}

/// RootSIFT (Arandjelović & Zisserman 2012) of a row whose L1 norm is `l1`,
/// in place: `sqrt(|v| / l1)`; a row of zero mass stays as it is.
#[inline(always)]
fn root_sift(row: &mut [f32], l1: f32) {
    if l1 > 0.0 {
        for v in row {
            *v = (v.abs() / l1).sqrt();
        }
    }
}

/// Turns local features into a frame descriptor.
#[derive(Debug, Clone)]
pub struct Encoder {
    spec: DescriptorSpec,
    codebook: Codebook,
    /// The codebook's words packed for the features' distances to them.
    words: Packed,
    centroid_norms: Vec<f32>,
    cmd: CmdModel,
    whitening: Option<Whitening>,
}

impl Encoder {
    /// An encoder for `spec` on `codebook` (whose size is the spec's `k`),
    /// with CMD's model and the whitening when the spec asks for them.
    pub fn new(
        spec: DescriptorSpec,
        codebook: Codebook,
        cmd: CmdModel,
        whitening: Option<Whitening>,
    ) -> Encoder {
        let centroid_norms = codebook
            .centroids()
            .chunks_exact(codebook.dim())
            .map(|c| c.iter().map(|v| v * v).sum())
            .collect();
        let spec = DescriptorSpec {
            k: codebook.k(),
            whiten: whitening.as_ref().map(Whitening::dims),
            ..spec
        };
        Encoder {
            spec,
            words: Packed::new(codebook.centroids(), codebook.k(), codebook.dim()),
            codebook,
            centroid_norms,
            cmd,
            whitening,
        }
    }

    /// The paper's descriptor of `kind` without training beyond the
    /// codebook (CMD in its literal, per-frame reading).
    pub fn untrained(kind: DescriptorKind, codebook: Codebook) -> Encoder {
        let cmd_spec = CmdSpec {
            reading: super::cmd::CmdReading::PerFrame,
            ..CmdSpec::default()
        };
        let cmd = CmdModel::per_frame(cmd_spec, codebook.k());
        let mut spec = DescriptorSpec::paper(kind);
        spec.cmd = cmd_spec;
        Encoder::new(spec, codebook, cmd, None)
    }

    pub fn spec(&self) -> &DescriptorSpec {
        &self.spec
    }

    pub fn kind(&self) -> DescriptorKind {
        self.spec.kind
    }

    pub fn codebook(&self) -> &Codebook {
        &self.codebook
    }

    pub fn cmd(&self) -> &CmdModel {
        &self.cmd
    }

    pub fn whitening(&self) -> Option<&Whitening> {
        self.whitening.as_ref()
    }

    /// Length before whitening.
    pub fn raw_len(&self) -> usize {
        self.spec.raw_len(self.codebook.dim())
    }

    /// Length of every descriptor this encoder writes.
    pub fn len(&self) -> usize {
        self.whitening
            .as_ref()
            .map_or_else(|| self.raw_len(), Whitening::dims)
    }

    pub fn is_empty(&self) -> bool {
        false
    }

    /// Encode one frame into `out` (resized to [`Encoder::len`]).
    pub fn encode(
        &self,
        features: LocalFeatures<'_>,
        ws: &mut EncodeWorkspace,
        out: &mut Vec<f32>,
    ) {
        let mut raw = std::mem::take(&mut ws.raw);
        self.encode_raw(features, ws, &mut raw);
        match &self.whitening {
            Some(w) => w.apply(&raw, &mut ws.query, out),
            None => {
                out.clear();
                out.extend_from_slice(&raw);
            }
        }
        ws.raw = raw;
    }

    /// The descriptor before whitening (what whitening is trained on), its
    /// loops eight lanes wide where the CPU has AVX2 ([`super::avx2`]).
    pub fn encode_raw(
        &self,
        features: LocalFeatures<'_>,
        ws: &mut EncodeWorkspace,
        out: &mut Vec<f32>,
    ) {
        super::avx2::run(
            #[inline(always)]
            || self.encode_raw_inlined(features, ws, out),
        );
    }

    #[inline(always)]
    fn encode_raw_inlined(
        &self,
        features: LocalFeatures<'_>,
        ws: &mut EncodeWorkspace,
        out: &mut Vec<f32>,
    ) {
        let (k, dim) = (self.codebook.k(), self.codebook.dim());
        let cell_len = self.spec.kind.cell_len(k, dim);
        out.clear();
        out.resize(self.raw_len(), 0.0);
        if features.dim != dim {
            return;
        }
        let levels = self.spec.pyramid;
        prepare(
            &self.spec.local,
            features,
            levels,
            &mut ws.prepared,
            &mut ws.cells,
        );
        let m = ws.prepared.len() / dim;
        if m == 0 {
            return;
        }
        // VLAD reads each feature's nearest word alone: no table, where
        // the FMA kernel is there, else blocks of it. The other kinds read
        // the whole table (left in `ws.distances`) below.
        let is_vlad = self.spec.kind == DescriptorKind::Vlad;
        let fused = is_vlad
            && nearest_words_fused(
                &ws.prepared,
                dim,
                self,
                (&mut ws.feature_norms, &mut ws.nearest),
            );
        if !fused {
            nearest_words_in_blocks(
                &ws.prepared,
                dim,
                &self.words,
                &self.centroid_norms,
                if is_vlad { NEAREST_BLOCK } else { m },
                (&mut ws.feature_norms, &mut ws.distances),
                &mut ws.nearest,
            );
        }
        let mut offset = 0;
        for level in 1..=levels {
            for cell in 0..level * level {
                let in_cell = |i: usize| ws.cells[i * levels as usize + level as usize - 1] == cell;
                let dst = &mut out[offset..offset + cell_len];
                match self.spec.kind {
                    DescriptorKind::Hbof => hbof(&ws.nearest, in_cell, dst),
                    DescriptorKind::Mdt => mdt(&ws.distances, k, in_cell, dst),
                    DescriptorKind::Cmd => {
                        ws.mdt.resize(k, 0.0);
                        mdt(&ws.distances, k, in_cell, &mut ws.mdt);
                        self.cmd.apply(&ws.mdt, dst);
                    }
                    DescriptorKind::Vlad => {
                        vlad(&ws.prepared, dim, &self.codebook, &ws.nearest, in_cell, dst)
                    }
                }
                offset += cell_len;
            }
        }
    }

    /// MDT of the whole frame, whatever this encoder's kind (CMD's training input).
    pub fn mdt(&self, features: LocalFeatures<'_>, ws: &mut EncodeWorkspace, out: &mut Vec<f32>) {
        let (k, dim) = (self.codebook.k(), self.codebook.dim());
        out.clear();
        out.resize(k, 0.0);
        if features.dim != dim {
            return;
        }
        prepare(
            &self.spec.local,
            features,
            1,
            &mut ws.prepared,
            &mut ws.cells,
        );
        if ws.prepared.is_empty() {
            return;
        }
        distance_table(
            &ws.prepared,
            dim,
            &self.words,
            &self.centroid_norms,
            &mut ws.feature_norms,
            &mut ws.distances,
        );
        mdt(&ws.distances, k, |_| true, out);
    }
}

/// Squared distances `||f_i||^2 + ||c_j||^2 - 2 f_i . c_j` through one
/// SGEMM: the dominant cost per frame (m x K x 128 multiply-adds).
#[inline(always)]
fn distance_table(
    features: &[f32],
    dim: usize,
    words: &Packed,
    centroid_norms: &[f32],
    feature_norms: &mut Vec<f32>,
    distances: &mut Vec<f32>,
) {
    let (m, k) = (features.len() / dim, words.rows());
    // Not cleared first: SGEMM writes every distance without reading it, so
    // zeroing 128 KB a block (18 blocks a frame) was work thrown away.
    distances.resize(m * k, 0.0);
    feature_norms.clear();
    row_sums(features, dim, |v| v * v, feature_norms);
    // The words are k x dim: the product is by their transpose.
    sgemm_packed(-2.0, Matrix::row_major(features, m, dim), words, distances);
    for (row, &fnorm) in distances.chunks_exact_mut(k).zip(feature_norms.iter()) {
        for (d, &cnorm) in row.iter_mut().zip(centroid_norms) {
            // Rounding can take a true zero slightly negative.
            *d = (*d + fnorm + cnorm).max(0.0);
        }
    }
}

/// Features whose distances to the words are taken at a time when only
/// their nearest words are wanted: 128 KB of distances for 128 words,
/// which stay in cache, instead of a table of every feature of the frame
/// (2.2 MB for the default's 4400, written and read once a frame). Each
/// distance is the same SGEMM sum whatever the block (bit for bit: a test).
const NEAREST_BLOCK: usize = 256;

/// Every feature's nearest word, into `nearest`, `block` features at a
/// time (the pair: room for the block's norms and distances; the last
/// block's distances stay there).
#[inline(always)]
fn nearest_words_in_blocks(
    features: &[f32],
    dim: usize,
    words: &Packed,
    centroid_norms: &[f32],
    block: usize,
    (feature_norms, distances): (&mut Vec<f32>, &mut Vec<f32>),
    nearest: &mut Vec<u32>,
) {
    nearest.clear();
    for block in features.chunks(block.max(1) * dim) {
        distance_table(block, dim, words, centroid_norms, feature_norms, distances);
        nearest_words(distances, words.rows(), nearest);
    }
}

/// Every feature's nearest word, into `nearest`, as
/// [`nearest_words_in_blocks`] finds it (the same words, ties to the lower
/// index: a proptest) but without the table of distances
/// ([`nearest_rows`]); false where the CPU has not the kernel.
#[inline(always)]
fn nearest_words_fused(
    features: &[f32],
    dim: usize,
    encoder: &Encoder,
    (feature_norms, nearest): (&mut Vec<f32>, &mut Vec<u32>),
) -> bool {
    feature_norms.clear();
    row_sums(features, dim, |v| v * v, feature_norms);
    nearest.clear();
    nearest_rows(
        Matrix::row_major(features, features.len() / dim.max(1), dim),
        &encoder.words,
        (feature_norms, &encoder.centroid_norms),
        nearest,
    )
}

/// Nearest centroid of every feature (ties to the lower index), appended.
/// A loop, not `extend` of a `map`: `extend`'s fold is a function of its
/// own, not inlined, so it was compiled for the baseline, outside
/// [`super::avx2::run`], in four lanes (1.4 % of the ratio bench's samples).
#[inline(always)]
fn nearest_words(distances: &[f32], k: usize, out: &mut Vec<u32>) {
    out.reserve(distances.len() / k.max(1));
    for row in distances.chunks_exact(k) {
        out.push(first_smallest(row) as u32);
    }
}

/// Index of the first smallest value of `row` (0 if empty), in eight
/// lanes: each lane keeps its smallest value and where it first saw it (a
/// compare-and-select, which vectorises), then the lanes' smallest, the
/// lowest index among equals, then the rest of the row, which lies past
/// every lane. The same index as one scan that keeps the first of equal
/// values, for rows without NaN (distances have none: `distance_table`
/// takes each through `max(0.0)`). Finding the smallest first and its
/// position with a second scan cost a frame about 2 % (the scan is not
/// vectorised).
#[inline(always)]
fn first_smallest(row: &[f32]) -> usize {
    const LANES: usize = 8;
    let mut lanes = [f32::INFINITY; LANES];
    let mut at = [0u32; LANES];
    let mut chunks = row.chunks_exact(LANES);
    // u32 indices, counted wrapping (no overflow check, which would keep
    // the loop scalar): a row holds the codebook's k <= 65536 words.
    let mut base = 0u32;
    for chunk in chunks.by_ref() {
        for l in 0..LANES {
            if chunk[l] < lanes[l] {
                lanes[l] = chunk[l];
                at[l] = base.wrapping_add(l as u32);
            }
        }
        base = base.wrapping_add(LANES as u32);
    }
    let (mut best, mut best_at) = (f32::INFINITY, 0usize);
    for l in 0..LANES {
        let i = at[l] as usize;
        if lanes[l] < best || (lanes[l] == best && i < best_at) {
            (best, best_at) = (lanes[l], i);
        }
    }
    let rest = row.len() - chunks.remainder().len();
    for (i, &d) in chunks.remainder().iter().enumerate() {
        if d < best {
            (best, best_at) = (d, rest + i);
        }
    }
    best_at
}

/// HBOF: normalised counts of nearest centroids among the features in the cell.
#[inline(always)]
fn hbof(nearest: &[u32], in_cell: impl Fn(usize) -> bool, out: &mut [f32]) {
    out.iter_mut().for_each(|v| *v = 0.0);
    let mut m = 0usize;
    for (i, &j) in nearest.iter().enumerate() {
        if in_cell(i) {
            out[j as usize] += 1.0;
            m += 1;
        }
    }
    if m > 0 {
        let inv = 1.0 / m as f32;
        out.iter_mut().for_each(|v| *v *= inv);
    }
}

/// MDT (Eq. 4): per centroid, the smallest distance over the cell's features
/// (all zeros for an empty cell).
#[inline(always)]
fn mdt(distances: &[f32], k: usize, in_cell: impl Fn(usize) -> bool, out: &mut [f32]) {
    out.iter_mut().for_each(|v| *v = f32::INFINITY);
    for (i, row) in distances.chunks_exact(k).enumerate() {
        if in_cell(i) {
            for (o, &d) in out.iter_mut().zip(row) {
                *o = o.min(d);
            }
        }
    }
    out.iter_mut()
        .for_each(|v| *v = if v.is_finite() { v.sqrt() } else { 0.0 });
}

/// VLAD of the cell's features: residual sums, signed square root, per-word
/// L2 (intra-normalisation), then L2 of the whole cell.
#[inline(always)]
fn vlad(
    features: &[f32],
    dim: usize,
    codebook: &Codebook,
    nearest: &[u32],
    in_cell: impl Fn(usize) -> bool,
    out: &mut [f32],
) {
    out.iter_mut().for_each(|v| *v = 0.0);
    for (i, (f, &j)) in features.chunks_exact(dim).zip(nearest).enumerate() {
        if !in_cell(i) {
            continue;
        }
        let c = codebook.centroid(j as usize);
        let acc = &mut out[j as usize * dim..(j as usize + 1) * dim];
        for ((a, &x), &cv) in acc.iter_mut().zip(f).zip(c) {
            *a += x - cv;
        }
    }
    for word in out.chunks_exact_mut(dim) {
        let mut norm = 0.0;
        for v in word.iter_mut() {
            *v = v.signum() * v.abs().sqrt();
            norm += *v * *v;
        }
        if norm > 0.0 {
            let inv = 1.0 / norm.sqrt();
            word.iter_mut().for_each(|v| *v *= inv);
        }
    }
    let norm: f32 = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    if norm > 0.0 {
        out.iter_mut().for_each(|v| *v /= norm);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::codebook::squared_distance;
    use proptest::prelude::*;

    proptest! {
        /// RootSIFT with its sums side by side: the bits of one row at a
        /// time (any number of rows, rows of zero mass and rows dropped
        /// for their mass among them), and each kept row's cells.
        #[test]
        fn prepared_rows_are_the_row_by_row_root_sift(
            rows in proptest::collection::vec(
                proptest::collection::vec(prop_oneof![Just(0.0f32), -1.0f32..1.0], 5),
                0..30,
            ),
            masses in proptest::collection::vec(0.0f32..1.0, 30),
            zero_row in 0usize..30,
        ) {
            let mut rows = rows;
            if let Some(r) = rows.get_mut(zero_row) {
                r.iter_mut().for_each(|v| *v = 0.0);
            }
            let values: Vec<f32> = rows.concat();
            let positions: Vec<[f32; 2]> = (0..rows.len()).map(|i| [i as f32, 0.0]).collect();
            let spec = LocalSpec { root_sift: true, min_mass: 0.3 };
            let kept: Vec<usize> = (0..rows.len()).filter(|&i| masses[i] >= 0.3).collect();
            let expected: Vec<u32> = kept
                .iter()
                .flat_map(|&i| {
                    let r = &rows[i];
                    let l1: f32 = r.iter().map(|v| v.abs()).sum();
                    r.iter()
                        .map(move |&v| if l1 > 0.0 { (v.abs() / l1).sqrt() } else { v })
                        .collect::<Vec<_>>()
                })
                .map(f32::to_bits)
                .collect();
            let features = LocalFeatures {
                values: &values,
                dim: 5,
                positions: &positions,
                masses: &masses[..rows.len()],
                width: 30,
                height: 1,
            };
            let (mut out, mut cells) = (Vec::new(), Vec::new());
            prepare(&spec, features, 2, &mut out, &mut cells);
            prop_assert_eq!(out.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), expected);
            let expected_cells: Vec<u32> = kept.iter().flat_map(|&i| [0, u32::from(i >= 15)]).collect();
            prop_assert_eq!(cells, expected_cells);
        }

        #[test]
        fn first_smallest_is_the_scan_keeping_the_first_minimum(
            // Few distinct values, so ties are common.
            row in proptest::collection::vec(0u8..6, 0..300)
        ) {
            let row: Vec<f32> = row.iter().map(|&v| f32::from(v) * 0.25).collect();
            let mut best = 0;
            for (j, &d) in row.iter().enumerate() {
                if d < row[best] {
                    best = j;
                }
            }
            prop_assert_eq!(first_smallest(&row), best);
        }
    }

    fn codebook() -> Codebook {
        Codebook::from_centroids(2, vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0]).unwrap()
    }

    /// The dispatched encoder (AVX2 on a CPU that has it) against the same
    /// loops inlined here, compiled for the baseline: the same bits.
    #[test]
    fn the_avx2_build_gives_the_baseline_builds_bits() {
        let (k, dim) = (16, 128);
        let mut state = 1u32;
        let mut next = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / (1u32 << 24) as f32
        };
        let centroids: Vec<f32> = (0..k * dim).map(|_| next()).collect();
        let feats: Vec<f32> = (0..300 * dim).map(|_| next()).collect();
        let positions: Vec<[f32; 2]> = (0..300)
            .map(|i| [(i % 20) as f32, (i / 20) as f32])
            .collect();
        let spec = DescriptorSpec {
            pyramid: 2,
            ..crate::features::daemon_default()
        };
        let enc = Encoder::untrained(spec.kind, Codebook::from_centroids(dim, centroids).unwrap());
        let enc = Encoder::new(spec, enc.codebook().clone(), enc.cmd().clone(), None);
        let f = LocalFeatures {
            values: &feats,
            dim,
            positions: &positions,
            masses: &[],
            width: 20,
            height: 15,
        };
        let (mut ws, mut dispatched) = (EncodeWorkspace::default(), Vec::new());
        enc.encode_raw(f, &mut ws, &mut dispatched);
        let (mut ws, mut baseline) = (EncodeWorkspace::default(), Vec::new());
        enc.encode_raw_inlined(f, &mut ws, &mut baseline);
        assert!(baseline.iter().any(|&v| v != 0.0));
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&dispatched), bits(&baseline));
    }

    fn encode_with(spec: DescriptorSpec, feats: &[f32], positions: &[[f32; 2]]) -> Vec<f32> {
        let cmd = CmdModel::per_frame(spec.cmd, 3);
        let enc = Encoder::new(spec, codebook(), cmd, None);
        let mut ws = EncodeWorkspace::default();
        let mut out = Vec::new();
        let f = LocalFeatures {
            values: feats,
            dim: 2,
            positions,
            masses: &[],
            width: 10,
            height: 10,
        };
        enc.encode(f, &mut ws, &mut out);
        out
    }

    fn encode(kind: DescriptorKind, feats: &[f32]) -> Vec<f32> {
        encode_with(DescriptorSpec::paper(kind), feats, &[])
    }

    #[test]
    fn hbof_counts_nearest_words() {
        let h = encode(
            DescriptorKind::Hbof,
            &[0.1, 0.0, 0.9, 0.1, 1.0, 0.2, 0.0, 0.8],
        );
        assert_eq!(h, vec![0.25, 0.5, 0.25]);
    }

    #[test]
    fn mdt_is_min_distance_per_centroid() {
        let d = encode(DescriptorKind::Mdt, &[0.0, 0.0, 3.0, 4.0]);
        // centroid (0,0): 0; (1,0): min(1, sqrt(4+16)); (0,1): min(1, sqrt(9+9))
        assert!(
            (d[0] - 0.0).abs() < 1e-6 && (d[1] - 1.0).abs() < 1e-6 && (d[2] - 1.0).abs() < 1e-6,
            "{d:?}"
        );
    }

    #[test]
    fn vlad_sums_residuals_with_power_and_intra_normalisation() {
        // Two features near centroid (1,0): residuals (0.2,0) and (0.2,0.4).
        let v = encode(DescriptorKind::Vlad, &[1.2, 0.0, 1.2, 0.4]);
        assert_eq!(v.len(), 6);
        // Sum (0.4, 0.4) -> sqrt -> (0.632, 0.632) -> intra L2 -> (0.707, 0.707).
        let s = std::f32::consts::FRAC_1_SQRT_2;
        assert!(
            v[0] == 0.0 && v[1] == 0.0 && v[4] == 0.0 && v[5] == 0.0,
            "{v:?}"
        );
        assert!((v[2] - s).abs() < 1e-5 && (v[3] - s).abs() < 1e-5, "{v:?}");
    }

    #[test]
    fn pyramid_cells_see_only_their_features() {
        let spec: DescriptorSpec = "hbof+sp2".parse().unwrap();
        // Feature at top-left (near word 0) and bottom-right (near word 1).
        let h = encode_with(spec, &[0.0, 0.0, 1.0, 0.0], &[[1.0, 1.0], [9.0, 9.0]]);
        assert_eq!(h.len(), 3 * 5);
        assert_eq!(&h[0..3], &[0.5, 0.5, 0.0]); // whole frame
        assert_eq!(&h[3..6], &[1.0, 0.0, 0.0]); // top-left cell
        assert_eq!(&h[6..9], &[0.0, 0.0, 0.0]); // top-right: empty
        assert_eq!(&h[12..15], &[0.0, 1.0, 0.0]); // bottom-right
    }

    #[test]
    fn root_sift_is_sqrt_of_l1_normalised() {
        let mut out = Vec::new();
        let mut cells = Vec::new();
        let spec = LocalSpec {
            root_sift: true,
            min_mass: 0.0,
        };
        prepare(
            &spec,
            LocalFeatures::values_only(&[0.3, 0.1], 2),
            1,
            &mut out,
            &mut cells,
        );
        assert!((out[0] - 0.75f32.sqrt()).abs() < 1e-6 && (out[1] - 0.25f32.sqrt()).abs() < 1e-6);
        let l2: f32 = out.iter().map(|v| v * v).sum();
        assert!((l2 - 1.0).abs() < 1e-6);
        // A subnormal norm: zeros stay zeros, no NaN.
        let tiny = f32::from_bits(1); // the smallest subnormal
        prepare(
            &spec,
            LocalFeatures::values_only(&[tiny, 0.0], 2),
            1,
            &mut out,
            &mut cells,
        );
        assert_eq!(out, [1.0, 0.0]);
    }

    #[test]
    fn contrast_threshold_drops_flat_patches() {
        let mut out = Vec::new();
        let mut cells = Vec::new();
        let spec = LocalSpec {
            root_sift: false,
            min_mass: CONTRAST_THRESHOLD,
        };
        let f = LocalFeatures {
            values: &[1.0, 0.0, 0.0, 1.0],
            dim: 2,
            positions: &[],
            masses: &[0.001, 0.01],
            width: 1,
            height: 1,
        };
        prepare(&spec, f, 1, &mut out, &mut cells);
        assert_eq!(out, vec![0.0, 1.0]);
    }

    #[test]
    fn no_features_gives_zeros_of_full_length() {
        for kind in DescriptorKind::ALL {
            let want = if kind == DescriptorKind::Vlad { 6 } else { 3 };
            assert_eq!(encode(kind, &[]), vec![0.0; want]);
        }
    }

    #[test]
    fn spec_names_round_trip() {
        for kind in DescriptorKind::ALL {
            assert_eq!(kind.name().parse::<DescriptorKind>().unwrap(), kind);
            assert_eq!(DescriptorKind::from_code(kind.code()), Some(kind));
        }
        for s in [
            "vlad+root+sp2+pca256",
            "hbof+k1024",
            "cmd",
            "mdt+root+contrast",
        ] {
            assert_eq!(s.parse::<DescriptorSpec>().unwrap().to_string(), s);
        }
        assert!(
            "sift"
                .parse::<DescriptorSpec>()
                .unwrap_err()
                .contains("hbof")
        );
        assert!(
            "vlad+fast"
                .parse::<DescriptorSpec>()
                .unwrap_err()
                .contains("fast")
        );
        assert!("vlad+sp9".parse::<DescriptorSpec>().is_err());
    }

    proptest! {
        #[test]
        fn nearest_words_in_blocks_are_those_of_the_whole_table(
            values in proptest::collection::vec(-1.0f32..1.0, 16 * 8 + 700 * 8),
        ) {
            // 16 words of 8 values; 700 features: blocks of 256, 256, 188.
            let (centroids, features) = values.split_at(16 * 8);
            let cb = Packed::new(centroids, 16, 8);
            let norms: Vec<f32> = centroids.chunks_exact(8).map(|c| c.iter().map(|v| v * v).sum()).collect();
            let (mut fnorms, mut table, mut whole) = (Vec::new(), Vec::new(), Vec::new());
            distance_table(features, 8, &cb, &norms, &mut fnorms, &mut table);
            nearest_words(&table, 16, &mut whole);
            let mut blocks = vec![99];
            nearest_words_in_blocks(features, 8, &cb, &norms, NEAREST_BLOCK, (&mut fnorms, &mut table), &mut blocks);
            prop_assert_eq!(blocks, whole);
            // The distances themselves, bit for bit, block by block.
            let mut last = Vec::new();
            distance_table(&features[512 * 8..], 8, &cb, &norms, &mut fnorms, &mut last);
            let mut full = Vec::new();
            distance_table(features, 8, &cb, &norms, &mut fnorms, &mut full);
            prop_assert!(full[512 * 16..].iter().zip(&last).all(|(a, b)| a.to_bits() == b.to_bits()));
        }

        /// The kernel's nearest words are the table's: 20 words of 8 values
        /// (a tile of 16 and a part), with ties to the lower index in a
        /// lane (words 16-19 repeat words 0-3) and across lanes (word 15
        /// repeats word 7), and any number of features.
        #[test]
        fn nearest_words_without_the_table_are_the_tables(
            values in proptest::collection::vec(prop_oneof![Just(0.0f32), -1.0f32..1.0], 15 * 8 + 300 * 8),
            features in 0usize..300,
        ) {
            let (words, values) = values.split_at(15 * 8);
            let words = [words, &words[7 * 8..8 * 8], &words[..4 * 8]].concat();
            let features = &values[..features * 8];
            let cb = Packed::new(&words, 20, 8);
            let norms: Vec<f32> = words.chunks_exact(8).map(|c| c.iter().map(|v| v * v).sum()).collect();
            let (mut fnorms, mut table, mut from_table) = (Vec::new(), Vec::new(), Vec::new());
            nearest_words_in_blocks(features, 8, &cb, &norms, NEAREST_BLOCK, (&mut fnorms, &mut table), &mut from_table);
            let mut fnorms = Vec::new();
            row_sums(features, 8, |v| v * v, &mut fnorms);
            let mut fused = vec![99];
            if nearest_rows(Matrix::row_major(features, features.len() / 8, 8), &cb, (&fnorms, &norms), &mut fused) {
                prop_assert_eq!(&fused[1..], &from_table[..]);
            } else {
                prop_assert_eq!(fused, vec![99]);
            }
        }

        #[test]
        fn sgemm_table_matches_direct_distances(
            feats in proptest::collection::vec(-1.0f32..1.0, 2..40),
        ) {
            let usable = feats.len() / 2 * 2;
            let feats = &feats[..usable];
            let d = encode(DescriptorKind::Mdt, feats);
            let cb = codebook();
            for (j, &got) in d.iter().enumerate() {
                let want = feats
                    .chunks_exact(2)
                    .map(|f| squared_distance(f, cb.centroid(j)))
                    .fold(f32::INFINITY, f32::min)
                    .sqrt();
                prop_assert!((got - want).abs() < 1e-3, "{} vs {}", got, want);
            }
        }

        #[test]
        fn descriptors_have_full_length_and_finite_values(
            feats in proptest::collection::vec(-5.0f32..5.0, 0..60),
        ) {
            let usable = feats.len() / 2 * 2;
            for kind in DescriptorKind::ALL {
                let v = encode(kind, &feats[..usable]);
                prop_assert_eq!(v.len(), if kind == DescriptorKind::Vlad { 6 } else { 3 });
                prop_assert!(v.iter().all(|x| x.is_finite()));
            }
            let h = encode(DescriptorKind::Hbof, &feats[..usable]);
            let s: f32 = h.iter().sum();
            prop_assert!(usable == 0 || (s - 1.0).abs() < 1e-5);
            let v = encode(DescriptorKind::Vlad, &feats[..usable]);
            let n: f32 = v.iter().map(|x| x * x).sum();
            prop_assert!(usable == 0 || (n - 1.0).abs() < 1e-4);
        }
    }
}
