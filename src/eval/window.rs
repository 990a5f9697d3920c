//! An experiment of the trust issue, in the evaluation only: each frame's
//! descriptor averaged with those of the frames of the same walk seen in
//! the seconds before it (`eval --window-seconds S`), on the queries and,
//! unless `--window-queries-only`, on the gallery's enrolled clips too.
//!
//! Averaging a walk's descriptors keeps what its frames share and
//! weakens what one view alone shows. It raises per-frame top-1 on second
//! visits, but the windows of neighbouring frames overlap, so a wrong match
//! persists for the whole window and the decision filter, which already
//! sums evidence over time, turns it into a confident wrong announcement:
//! measured in the README's trust section, and not used by the daemon.
//!
//! Causal (only frames before the one described), as the daemon would
//! have to be; windows never cross clips; a frame the quality gate
//! refused neither gets nor gives a window.

use crate::dataset::LabelledFrame;

use super::sequence::{FRAME_INTERVAL, clips_in_order};

/// Which descriptors are averaged, over how many seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemporalWindow {
    /// A frame's window: the frames of its clip less than this many
    /// seconds before it, and itself.
    pub seconds: f64,
    /// Average the gallery's enrolled clips too (else the queries alone).
    pub gallery: bool,
}

impl TemporalWindow {
    /// `descriptors` (rows of `dim`, one per frame of the dataset) with the
    /// rows of `gallery` and `queries` averaged over their windows, each set
    /// within itself: a query's window holds queries only.
    pub fn apply(
        &self,
        frames: &[LabelledFrame],
        descriptors: &[f32],
        dim: usize,
        (gallery, queries): (&[usize], &[usize]),
        usable: Option<&[bool]>,
    ) -> Vec<f32> {
        let mut out = descriptors.to_vec();
        let sets: &[&[usize]] = if self.gallery {
            &[gallery, queries]
        } else {
            &[queries]
        };
        for set in sets {
            self.average(frames, descriptors, dim, set, usable, &mut out);
        }
        out
    }

    fn average(
        &self,
        frames: &[LabelledFrame],
        descriptors: &[f32],
        dim: usize,
        set: &[usize],
        usable: Option<&[bool]>,
        out: &mut [f32],
    ) {
        let usable = |i: usize| usable.is_none_or(|u| u[i]);
        let time = |i: usize| frames[i].frame_index() as f64 * FRAME_INTERVAL;
        let set = set.iter().copied().filter(|&i| usable(i));
        for order in clips_in_order(frames, set).values() {
            for (k, &i) in order.iter().enumerate() {
                let row = &mut out[i * dim..(i + 1) * dim];
                row.fill(0.0);
                // Pearson correlation ignores scale: the sum is the mean.
                for &j in order[..=k]
                    .iter()
                    .rev()
                    .take_while(|&&j| j == i || time(i) - time(j) < self.seconds)
                {
                    for (a, b) in row.iter_mut().zip(&descriptors[j * dim..(j + 1) * dim]) {
                        *a += b;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(clip: &str, index: u64) -> LabelledFrame {
        LabelledFrame {
            path: format!("{clip}/{index}.jpg").into(),
            columns: [
                ("clip".to_owned(), clip.to_owned()),
                ("frame".to_owned(), index.to_string()),
            ]
            .into(),
            line: 2,
            source: "labels.csv".into(),
        }
    }

    #[test]
    fn a_window_sums_the_frames_of_its_clip_in_the_seconds_before() {
        // Clip a: frames 1, 2, 3, 5 (one second apart); clip b: frame 1.
        // Listed out of order: windows follow the frame index.
        let frames = [
            frame("a", 3),
            frame("a", 1),
            frame("b", 1),
            frame("a", 2),
            frame("a", 5),
        ];
        let descriptors = [1.0, 10.0, 100.0, 1000.0, 10000.0];
        let all = [0, 1, 2, 3, 4];
        let window = TemporalWindow {
            seconds: 2.0,
            gallery: true,
        };
        let out = window.apply(&frames, &descriptors, 1, (&[], &all), None);
        // a3 = a3 + a2 (a1 is 2 s before: outside); a1 alone; b1 alone (no
        // crossing clips); a2 = a2 + a1; a5 alone (a3 is 2 s before).
        assert_eq!(out, [1001.0, 10.0, 100.0, 1010.0, 10000.0]);
    }

    #[test]
    fn gallery_and_queries_are_averaged_apart_and_refused_frames_are_left_out() {
        let frames = [frame("a", 1), frame("a", 2), frame("a", 3), frame("a", 4)];
        let descriptors = [1.0, 2.0, 4.0, 8.0];
        let (gallery, queries) = ([0, 2], [1, 3]);
        let both = TemporalWindow {
            seconds: 10.0,
            gallery: true,
        };
        assert_eq!(
            both.apply(&frames, &descriptors, 1, (&gallery, &queries), None),
            [1.0, 2.0, 5.0, 10.0]
        );
        let queries_only = TemporalWindow {
            gallery: false,
            ..both
        };
        assert_eq!(
            queries_only.apply(&frames, &descriptors, 1, (&gallery, &queries), None),
            [1.0, 2.0, 4.0, 10.0]
        );
        // Frame 2 (index 1) refused by the quality gate: it is left as it
        // was and counts in no window.
        let usable = [true, false, true, true];
        assert_eq!(
            both.apply(
                &frames,
                &descriptors,
                1,
                (&[], &[0, 1, 2, 3]),
                Some(&usable)
            ),
            [1.0, 2.0, 5.0, 13.0]
        );
    }

    #[test]
    fn a_window_shorter_than_a_frame_interval_is_the_frame_alone() {
        let frames = [frame("a", 1), frame("a", 2)];
        let descriptors = [1.0, 2.0, 3.0, 4.0];
        let window = TemporalWindow {
            seconds: 0.5,
            gallery: true,
        };
        assert_eq!(
            window.apply(&frames, &descriptors, 2, (&[0], &[1]), None),
            descriptors
        );
    }
}
