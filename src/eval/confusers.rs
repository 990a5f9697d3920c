//! An experiment of the trust issue, in the evaluation only: the gallery's
//! visual words that look alike on other floors do not count
//! (`eval --suppress-confusing COSINE`), after Knopp, Sivic and Pajdla,
//! "Avoiding confusing features in place recognition" (ECCV 2010).
//!
//! Knopp et al. drop a database image's local features that match images
//! far away from it. The default descriptor keeps no local features, only
//! VLAD's sum of their residuals per word, so the unit suppressed here is a
//! frame's word: its block of VLAD (unit length after intra
//! normalisation) is *confusing* when its cosine with the same word's block
//! of some training frame on another floor exceeds the threshold. Such a
//! block is replaced by the whitening's mean for it, so that after
//! centring it adds nothing to the whitened descriptor, neither for the
//! floor it came from nor for the one it resembles. Queries are left as
//! they are (their floor is what is asked).
//!
//! The second reading (`eval --drop-confusing CORRELATION`) works on whole
//! frames, as enrolment could: a gallery frame whose descriptor correlates
//! above the threshold with a training frame on another floor is left out
//! of the gallery (each clip keeps its least confusing frame, so no place
//! goes missing). It costs the daemon nothing per frame.
//!
//! Held out as the protocols are: the blocks are compared with the plan's
//! training frames only (those in every fold's gallery), so no query ever
//! decides what the gallery keeps.
//!
//! Measured in the README's trust section ("Confusing features left out of
//! the gallery"): neither raises second-visit top-1, and what looked like a
//! gain through the decision on one codebook did not hold on three others.
//! Not used by the daemon.

use rayon::prelude::*;

use crate::dataset::LabelledFrame;
use crate::features::descriptor::{DescriptorKind, EncodeWorkspace, Encoder, LocalFeatures};
use crate::features::gemm::{Matrix, product};
use crate::features::quantised::QuantisedQuery;
use crate::recognizer::landmarks::Level;
use crate::recognizer::matcher::standardize;

/// How alike two floors' blocks of one word may be before the gallery's
/// block stops counting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfusingWords {
    /// Cosine above which a gallery word is suppressed, in (-1, 1].
    pub threshold: f32,
    /// Knopp et al.'s comparison: suppressed only where it also resembles
    /// another floor more than any other clip of its own floor.
    pub relative: bool,
}

/// Whole gallery frames that look like another floor's left out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfusingLandmarks {
    /// Pearson correlation above which a gallery frame is left out.
    pub threshold: f32,
}

/// Which experiment of this module an evaluation runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Confusers {
    Words(ConfusingWords),
    Landmarks(ConfusingLandmarks),
}

/// The gallery as an experiment holds it.
#[derive(Debug, Clone, Default)]
pub struct Enrolled {
    /// Row-major descriptors replacing the queries' (`None`: the same).
    pub rows: Option<Vec<f32>>,
    /// Frames the gallery leaves out.
    pub dropped: Vec<bool>,
    pub dim: usize,
}

impl Enrolled {
    /// Frame `i`'s gallery row (`own` is the row queries see), or `None`
    /// when the gallery leaves it out.
    pub fn row<'a>(&'a self, i: usize, own: &'a [f32]) -> Option<&'a [f32]> {
        if self.dropped.get(i).copied().unwrap_or(false) {
            return None;
        }
        Some(
            self.rows
                .as_ref()
                .map_or(own, |r| &r[i * self.dim..(i + 1) * self.dim]),
        )
    }
}

impl ConfusingLandmarks {
    /// Which frames the gallery leaves out, from every frame's
    /// `descriptors` (rows of `dim`), compared with `training`'s.
    pub fn dropped(
        &self,
        descriptors: &[f32],
        dim: usize,
        origins: &Origins,
        training: &[usize],
    ) -> Vec<bool> {
        let n = descriptors.len() / dim.max(1);
        // Standardised rows: their dot products are Pearson correlations.
        let mut standardised = vec![0.0; n * dim];
        let mut row = Vec::new();
        for (src, dst) in descriptors
            .chunks_exact(dim)
            .zip(standardised.chunks_exact_mut(dim))
        {
            standardize(src, &mut row);
            dst.copy_from_slice(&row);
        }
        let worst: Vec<f32> = nearest_elsewhere(&standardised, dim, origins, training)
            .into_iter()
            .map(|(other_floor, _)| other_floor)
            .collect();
        let mut dropped: Vec<bool> = worst.iter().map(|&c| c > self.threshold).collect();
        // Each clip keeps its least confusing frame.
        let mut least: std::collections::HashMap<u32, usize> = Default::default();
        for i in 0..n {
            let best = least.entry(origins.clip[i]).or_insert(i);
            if worst[i] < worst[*best] {
                *best = i;
            }
        }
        for &i in least.values() {
            dropped[i] = false;
        }
        dropped
    }
}

/// Per row of `rows` (`dim` values each, unit or zero), its largest dot
/// product with a `training` row on another floor, and with one on its own
/// floor from another clip (`-inf` where there is none).
fn nearest_elsewhere(
    rows: &[f32],
    dim: usize,
    origins: &Origins,
    training: &[usize],
) -> Vec<(f32, f32)> {
    let (floors, clips) = (&origins.floor, &origins.clip);
    let n = rows.len() / dim.max(1);
    let train: Vec<f32> = training
        .iter()
        .flat_map(|&t| rows[t * dim..(t + 1) * dim].iter().copied())
        .collect();
    let dots = product(
        Matrix::row_major(rows, n, dim),
        Matrix::row_major(&train, training.len(), dim).t(),
    );
    (0..n)
        .map(|i| {
            let (mut other_floor, mut own_floor) = (f32::NEG_INFINITY, f32::NEG_INFINITY);
            for (&c, &t) in dots[i * training.len()..(i + 1) * training.len()]
                .iter()
                .zip(training)
            {
                if floors[t] != floors[i] {
                    other_floor = other_floor.max(c);
                } else if clips[t] != clips[i] {
                    own_floor = own_floor.max(c);
                }
            }
            (other_floor, own_floor)
        })
        .collect()
}

/// Where each frame was filmed, as indices: its floor and its clip.
#[derive(Debug, Clone, Default)]
pub struct Origins {
    pub floor: Vec<u32>,
    pub clip: Vec<u32>,
}

/// What the suppression did to one plan's gallery.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Suppressed {
    /// Words present in a frame (a non-zero block), over all frames.
    pub present: usize,
    /// Of them, those suppressed.
    pub suppressed: usize,
}

impl ConfusingWords {
    /// Every frame's descriptor as the gallery holds it: `encoder`'s, with
    /// each confusing word replaced by the whitening's mean. `origins` say
    /// each frame's floor and clip; `training` are the frames compared with.
    /// `None` when `encoder` is not a whitened VLAD of one pyramid level
    /// (the only layout whose blocks are words).
    pub fn gallery_rows(
        &self,
        encoder: &Encoder,
        views: &[LocalFeatures<'_>],
        origins: &Origins,
        training: &[usize],
    ) -> Option<(Vec<f32>, Suppressed)> {
        let spec = encoder.spec();
        let whitening = encoder.whitening()?;
        if spec.kind != DescriptorKind::Vlad || spec.pyramid != 1 {
            return None;
        }
        let (k, dim) = (encoder.codebook().k(), encoder.codebook().dim());
        let raw: Vec<Vec<f32>> = views
            .par_iter()
            .map_init(EncodeWorkspace::default, |ws, v| {
                let mut out = Vec::new();
                encoder.encode_raw(*v, ws, &mut out);
                out
            })
            .collect();
        let per_word: Vec<(Vec<bool>, usize)> = (0..k)
            .into_par_iter()
            .map(|w| self.confusing_blocks(&raw, w, dim, origins, training))
            .collect();
        let stats = Suppressed {
            present: per_word.iter().map(|(_, present)| present).sum(),
            suppressed: per_word
                .iter()
                .map(|(flags, _)| flags.iter().filter(|&&f| f).count())
                .sum(),
        };
        let confusing: Vec<Vec<bool>> = per_word.into_iter().map(|(flags, _)| flags).collect();
        let rows: Vec<Vec<f32>> = raw
            .into_par_iter()
            .enumerate()
            .map_init(QuantisedQuery::default, |query, (i, mut x)| {
                for (w, flags) in confusing.iter().enumerate() {
                    if flags[i] {
                        let span = w * dim..(w + 1) * dim;
                        x[span.clone()].copy_from_slice(&whitening.mean()[span]);
                    }
                }
                let mut out = Vec::new();
                whitening.apply(&x, query, &mut out);
                out
            })
            .collect();
        Some((rows.concat(), stats))
    }

    /// Which frames' blocks of word `w` resemble a training frame's on
    /// another floor by more than the threshold, and how many frames have
    /// the word at all.
    fn confusing_blocks(
        &self,
        raw: &[Vec<f32>],
        w: usize,
        dim: usize,
        origins: &Origins,
        training: &[usize],
    ) -> (Vec<bool>, usize) {
        // Unit blocks (intra normalisation made them so up to the frame's
        // overall scale), zero where the word is absent.
        let blocks: Vec<f32> = raw
            .iter()
            .flat_map(|x| unit(&x[w * dim..(w + 1) * dim]))
            .collect();
        let present = blocks
            .chunks_exact(dim)
            .filter(|b| b.iter().any(|&v| v != 0.0))
            .count();
        let flags = nearest_elsewhere(&blocks, dim, origins, training)
            .into_iter()
            .map(|(other_floor, own_floor)| {
                other_floor > self.threshold && (!self.relative || other_floor > own_floor)
            })
            .collect();
        (flags, present)
    }
}

fn unit(block: &[f32]) -> Vec<f32> {
    let norm = block.iter().map(|v| v * v).sum::<f32>().sqrt();
    if norm > 0.0 {
        block.iter().map(|v| v / norm).collect()
    } else {
        block.to_vec()
    }
}

impl Origins {
    /// Each frame's floor (the first `__` part of `column`) and clip.
    pub fn of(frames: &[LabelledFrame], column: &str) -> Origins {
        let floor = index(
            frames
                .iter()
                .map(|f| Level::Floor.of(f.get(column).unwrap_or("")).to_owned()),
        );
        let clip = index(frames.iter().map(LabelledFrame::clip));
        Origins { floor, clip }
    }
}

/// Each value as the index of its first occurrence among distinct values.
fn index(values: impl Iterator<Item = String>) -> Vec<u32> {
    let mut seen: std::collections::HashMap<String, u32> = Default::default();
    values
        .map(|v| {
            let next = seen.len() as u32;
            *seen.entry(v).or_insert(next)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn origins(floor: &[u32], clip: &[u32]) -> Origins {
        Origins {
            floor: floor.to_vec(),
            clip: clip.to_vec(),
        }
    }

    #[test]
    fn a_frame_like_another_floors_leaves_the_gallery_but_each_clip_keeps_one() {
        // Frames 0-2: floor 0, clip 0; frame 3: floor 1, clip 1, a copy of
        // frame 1 (confusing); frame 2 is unlike anything on floor 1.
        let rows = [
            [1.0, 0.0, 0.0, -1.0], // 0: like frame 3 a little (0.5)
            [0.0, 1.0, 0.0, -1.0], // 1: = frame 3
            [0.0, -1.0, 0.0, 1.0], // 2: frame 3 negated (-1)
            [0.0, 1.0, 0.0, -1.0], // 3
        ];
        let descriptors: Vec<f32> = rows.concat();
        let o = origins(&[0, 0, 0, 1], &[0, 0, 0, 1]);
        let all = [0, 1, 2, 3];
        let drop = ConfusingLandmarks { threshold: 0.9 }.dropped(&descriptors, 4, &o, &all);
        // Frame 3 equals frame 1 of another floor, but is its clip's only
        // frame: kept; frame 1 goes.
        assert_eq!(drop, [false, true, false, false]);
        let loose = ConfusingLandmarks { threshold: -0.9 }.dropped(&descriptors, 4, &o, &all);
        // All but frame 2 confusing: clip 0 keeps frame 2 anyway.
        assert_eq!(loose, [true, true, false, false]);
        // Everything confusing: clip 0 keeps its least confusing, frame 2.
        let all_of = ConfusingLandmarks { threshold: -1.0 }.dropped(&descriptors, 4, &o, &all);
        assert_eq!(all_of, [true, true, false, false]);
        // Compared with training frames only: without frame 3 in training
        // nothing on floor 0 has another floor to resemble.
        let none = ConfusingLandmarks { threshold: 0.9 }.dropped(&descriptors, 4, &o, &[0, 1, 2]);
        assert_eq!(none, [false; 4]);
    }

    #[test]
    fn a_word_is_confusing_only_against_another_floor_and_absent_words_never() {
        // Two words of 2 dimensions; frames 0 (floor 0) and 1 (floor 1)
        // share word 0 exactly; word 1 differs; frame 2 (floor 0, clip 1)
        // has no word 1 and equals frame 0's word 0.
        let raw = vec![
            vec![1.0, 0.0, 0.0, 1.0],
            vec![1.0, 0.0, 1.0, 0.0],
            vec![1.0, 0.0, 0.0, 0.0],
        ];
        let o = origins(&[0, 1, 0], &[0, 1, 2]);
        let words = ConfusingWords {
            threshold: 0.9,
            relative: false,
        };
        let training = [0, 1, 2];
        let (word0, present0) = words.confusing_blocks(&raw, 0, 2, &o, &training);
        assert_eq!((word0, present0), (vec![true, true, true], 3));
        let (word1, present1) = words.confusing_blocks(&raw, 1, 2, &o, &training);
        assert_eq!((word1, present1), (vec![false, false, false], 2));
        // Relative: frame 0's word 0 resembles its own floor's other clip
        // (frame 2) as much as floor 1's, so it is kept; frame 1 has no
        // other clip on its floor.
        let relative = ConfusingWords {
            relative: true,
            ..words
        };
        let (word0, _) = relative.confusing_blocks(&raw, 0, 2, &o, &training);
        assert_eq!(word0, vec![false, true, false]);
    }

    #[test]
    fn the_gallery_row_is_the_experiments_or_the_queries_or_none() {
        let own = [9.0, 9.0];
        let same = Enrolled {
            rows: None,
            dropped: vec![false, true],
            dim: 2,
        };
        assert_eq!(same.row(0, &own), Some(&own[..]));
        assert_eq!(same.row(1, &own), None);
        let replaced = Enrolled {
            rows: Some(vec![1.0, 2.0, 3.0, 4.0]),
            dropped: Vec::new(),
            dim: 2,
        };
        assert_eq!(replaced.row(1, &own), Some(&[3.0, 4.0][..]));
    }

    #[test]
    fn origins_index_floors_and_clips_by_first_appearance() {
        let frame = |place: &str, clip: &str| LabelledFrame {
            path: format!("{clip}/1.jpg").into(),
            columns: [
                ("place".to_owned(), place.to_owned()),
                ("clip".to_owned(), clip.to_owned()),
            ]
            .into(),
            line: 2,
            source: "labels.csv".into(),
        };
        let frames = [
            frame("floor2__hall", "a"),
            frame("floor1__hall", "b"),
            frame("floor2__lift", "c"),
            frame("floor2__hall", "a"),
        ];
        let o = Origins::of(&frames, "place");
        assert_eq!(o.floor, [0, 1, 0, 0]);
        assert_eq!(o.clip, [0, 1, 2, 0]);
    }
}
