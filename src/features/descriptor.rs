//! Frame descriptors from a frame's local features and the codebook: the
//! paper's HBOF, MDT and CMD.
//!
//! All three start from the distance table of the paper's Eq. 2, here the
//! `m x K` matrix of Euclidean distances between the frame's `m` dense SIFT
//! descriptors and the `K` centroids:
//!
//! - **HBOF** (the baseline "histogram of bag of features"): the fraction of
//!   the frame's features whose nearest centroid is `j`, for each `j` (L1 = 1).
//! - **MDT** (Eq. 4): `d_j = min_i ||f_i - c_j||`, the smallest distance any
//!   feature of the frame has to centroid `j`. Length `K`.
//! - **CMD** (Eq. 5-6, with the sub-parts of Fig. 1): MDT transformed part by
//!   part; see [`super::cmd`] for how the loose equations are read.
//!
//! Eq. 3 (`COD`, a diagonal of `Dt x Dt`) is not used by CMD in the paper
//! and is not computed here.
//!
//! Invariants: an [`Encoder`] never fails once built; every descriptor it
//! writes has length [`Encoder::len`] and only finite values. A frame without
//! features gives an all-zero vector, which the matcher treats as "matches
//! nothing" (zero variance).

use std::fmt;
use std::str::FromStr;

use super::cmd::{CmdModel, CmdSpec};
use super::codebook::Codebook;

/// The descriptors the evaluation compares and the daemon can use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DescriptorKind {
    Hbof,
    Mdt,
    Cmd,
}

impl DescriptorKind {
    pub const ALL: [DescriptorKind; 3] = [
        DescriptorKind::Hbof,
        DescriptorKind::Mdt,
        DescriptorKind::Cmd,
    ];

    pub fn name(self) -> &'static str {
        match self {
            DescriptorKind::Hbof => "hbof",
            DescriptorKind::Mdt => "mdt",
            DescriptorKind::Cmd => "cmd",
        }
    }

    /// Stable code for file headers.
    pub fn code(self) -> u16 {
        match self {
            DescriptorKind::Hbof => 1,
            DescriptorKind::Mdt => 2,
            DescriptorKind::Cmd => 3,
        }
    }

    pub fn from_code(code: u16) -> Option<DescriptorKind> {
        DescriptorKind::ALL.into_iter().find(|k| k.code() == code)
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

/// The local features of one frame, as the encoder reads them.
#[derive(Debug, Clone, Copy)]
pub struct LocalFeatures<'a> {
    /// Row-major, `dim` values per feature.
    pub values: &'a [f32],
    pub dim: usize,
}

impl LocalFeatures<'_> {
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
    /// The `m x K` squared-distance table (Eq. 2, squared).
    distances: Vec<f32>,
    feature_norms: Vec<f32>,
    mdt: Vec<f32>,
}

/// Turns local features into one of the frame descriptors.
#[derive(Debug, Clone)]
pub struct Encoder {
    kind: DescriptorKind,
    codebook: Codebook,
    centroid_norms: Vec<f32>,
    cmd: CmdModel,
}

impl Encoder {
    /// An encoder for `kind`. CMD uses `cmd` (a per-frame reading needs no
    /// training; a learned one was fitted by [`CmdModel::fit`]).
    pub fn new(kind: DescriptorKind, codebook: Codebook, cmd: CmdModel) -> Encoder {
        let centroid_norms = codebook
            .centroids()
            .chunks_exact(codebook.dim())
            .map(|c| c.iter().map(|v| v * v).sum())
            .collect();
        Encoder {
            kind,
            codebook,
            centroid_norms,
            cmd,
        }
    }

    /// HBOF or MDT, or CMD with the default per-frame reading.
    pub fn untrained(kind: DescriptorKind, codebook: Codebook) -> Encoder {
        let cmd = CmdModel::per_frame(CmdSpec::default(), codebook.k());
        Encoder::new(kind, codebook, cmd)
    }

    pub fn kind(&self) -> DescriptorKind {
        self.kind
    }

    pub fn codebook(&self) -> &Codebook {
        &self.codebook
    }

    pub fn cmd(&self) -> &CmdModel {
        &self.cmd
    }

    /// Length of every descriptor this encoder writes.
    pub fn len(&self) -> usize {
        self.codebook.k()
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
        let k = self.codebook.k();
        out.clear();
        out.resize(k, 0.0);
        if features.is_empty() || features.dim != self.codebook.dim() {
            return;
        }
        self.distance_table(features, ws);
        match self.kind {
            DescriptorKind::Hbof => hbof_from_table(&ws.distances, k, out),
            DescriptorKind::Mdt => mdt_from_table(&ws.distances, k, out),
            DescriptorKind::Cmd => {
                mdt_from_table(&ws.distances, k, &mut ws.mdt);
                self.cmd.apply(&ws.mdt, out);
            }
        }
    }

    /// MDT of a frame, whatever this encoder's kind (CMD's training input).
    pub fn mdt(&self, features: LocalFeatures<'_>, ws: &mut EncodeWorkspace, out: &mut Vec<f32>) {
        let k = self.codebook.k();
        out.clear();
        out.resize(k, 0.0);
        if features.is_empty() || features.dim != self.codebook.dim() {
            return;
        }
        self.distance_table(features, ws);
        mdt_from_table(&ws.distances, k, out);
    }

    /// Squared distances `||f_i||^2 + ||c_j||^2 - 2 f_i . c_j` through one
    /// SGEMM: the dominant cost per frame (m x K x 128 multiply-adds).
    fn distance_table(&self, features: LocalFeatures<'_>, ws: &mut EncodeWorkspace) {
        let (m, k, dim) = (features.len(), self.codebook.k(), features.dim);
        ws.distances.clear();
        ws.distances.resize(m * k, 0.0);
        ws.feature_norms.clear();
        ws.feature_norms.extend(
            features
                .values
                .chunks_exact(dim)
                .map(|f| f.iter().map(|v| v * v).sum::<f32>()),
        );
        // SAFETY: a is m x dim (row stride dim), b is the centroid matrix read
        // transposed as dim x k (row stride 1, column stride dim), c is m x k
        // (row stride k); all three slices hold exactly those many values.
        unsafe {
            matrixmultiply::sgemm(
                m,
                dim,
                k,
                -2.0,
                features.values.as_ptr(),
                dim as isize,
                1,
                self.codebook.centroids().as_ptr(),
                1,
                dim as isize,
                0.0,
                ws.distances.as_mut_ptr(),
                k as isize,
                1,
            );
        }
        for (row, &fnorm) in ws.distances.chunks_exact_mut(k).zip(&ws.feature_norms) {
            for (d, &cnorm) in row.iter_mut().zip(&self.centroid_norms) {
                // Rounding can take a true zero slightly negative.
                *d = (*d + fnorm + cnorm).max(0.0);
            }
        }
    }
}

/// HBOF: normalised counts of nearest centroids (ties to the lower index).
fn hbof_from_table(distances: &[f32], k: usize, out: &mut [f32]) {
    out.iter_mut().for_each(|v| *v = 0.0);
    let mut m = 0usize;
    for row in distances.chunks_exact(k) {
        let mut best = 0;
        for (j, &d) in row.iter().enumerate() {
            if d < row[best] {
                best = j;
            }
        }
        out[best] += 1.0;
        m += 1;
    }
    if m > 0 {
        let inv = 1.0 / m as f32;
        out.iter_mut().for_each(|v| *v *= inv);
    }
}

/// MDT (Eq. 4): per centroid, the smallest distance over the frame's features.
fn mdt_from_table(distances: &[f32], k: usize, out: &mut Vec<f32>) {
    out.clear();
    out.resize(k, f32::INFINITY);
    for row in distances.chunks_exact(k) {
        for (o, &d) in out.iter_mut().zip(row) {
            *o = o.min(d);
        }
    }
    out.iter_mut()
        .for_each(|v| *v = if v.is_finite() { v.sqrt() } else { 0.0 });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::codebook::squared_distance;
    use proptest::prelude::*;

    fn codebook() -> Codebook {
        Codebook::from_centroids(2, vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0]).unwrap()
    }

    fn encode(kind: DescriptorKind, feats: &[f32]) -> Vec<f32> {
        let enc = Encoder::untrained(kind, codebook());
        let mut ws = EncodeWorkspace::default();
        let mut out = Vec::new();
        enc.encode(
            LocalFeatures {
                values: feats,
                dim: 2,
            },
            &mut ws,
            &mut out,
        );
        out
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
    fn no_features_gives_zeros_of_full_length() {
        for kind in DescriptorKind::ALL {
            assert_eq!(encode(kind, &[]), vec![0.0; 3]);
        }
    }

    #[test]
    fn kind_names_round_trip() {
        for kind in DescriptorKind::ALL {
            assert_eq!(kind.name().parse::<DescriptorKind>().unwrap(), kind);
            assert_eq!(DescriptorKind::from_code(kind.code()), Some(kind));
        }
        assert!(
            "sift"
                .parse::<DescriptorKind>()
                .unwrap_err()
                .contains("hbof")
        );
    }

    proptest! {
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
                prop_assert_eq!(v.len(), 3);
                prop_assert!(v.iter().all(|x| x.is_finite()));
            }
            let h = encode(DescriptorKind::Hbof, &feats[..usable]);
            let s: f32 = h.iter().sum();
            prop_assert!(usable == 0 || (s - 1.0).abs() < 1e-5);
        }
    }
}
