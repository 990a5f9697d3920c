//! Correlation matching: Pearson's coefficient (Eq. 7) of a query descriptor
//! with every stored descriptor, ranked, and the k-nearest-neighbour vote.
//!
//! Each stored descriptor is standardised once (mean removed, unit L2 norm),
//! so Eq. 7 for a query is one dot product per landmark. The standardised
//! rows are held as int16 with a scale each ([`crate::features::quantised`]):
//! half the memory of f32, and the query's pass over every landmark is
//! exact integer sums. A correlation moves by about 2e-5 (the query's
//! quantisation; the rows' is 1e-6). Int8 rows (4e-4) changed one of the
//! ten announcements on the benchmark's second visits; int16 rows change
//! none (README, "Cost").
//!
//! Architecture invariant: no I/O, no threads, nothing fails after the
//! gallery is built. Correlations are in [-1, 1]; a descriptor with zero
//! variance correlates 0 with everything (it carries no evidence).

use std::cmp::Ordering;
use std::ops::Range;

/// Pearson correlation of two equally long vectors (Eq. 7), in [-1, 1].
pub fn pearson(a: &[f32], b: &[f32]) -> f32 {
    let mut sa = Vec::new();
    let mut sb = Vec::new();
    if !standardize(a, &mut sa) || !standardize(b, &mut sb) {
        return 0.0;
    }
    dot(&sa, &sb).clamp(-1.0, 1.0)
}

/// Centre `v` and scale it to unit L2 norm, into `out`; false (and zeros)
/// when `v` has no variance. The dot product of two standardised vectors is
/// their Pearson correlation.
pub fn standardize(v: &[f32], out: &mut Vec<f32>) -> bool {
    out.clear();
    if v.is_empty() {
        return false;
    }
    let mean = (v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64) as f32;
    out.extend(v.iter().map(|&x| x - mean));
    let norm = out
        .iter()
        .map(|&x| f64::from(x) * f64::from(x))
        .sum::<f64>()
        .sqrt();
    if !(norm > 1e-12 && norm.is_finite()) {
        out.iter_mut().for_each(|x| *x = 0.0);
        return false;
    }
    let inv = (1.0 / norm) as f32;
    out.iter_mut().for_each(|x| *x *= inv);
    true
}

use crate::features::kernels::dot;
use crate::features::quantised::{QuantisedQuery, QuantisedRows};

/// A stored descriptor's rank for one query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Index of the stored descriptor.
    pub index: usize,
    /// Its class (place) index.
    pub class: u32,
    /// Pearson correlation with the query.
    pub score: f32,
}

/// Standardised stored descriptors (int16) with their class indices.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Gallery {
    dim: usize,
    rows: QuantisedRows<i16>,
    classes: Vec<u32>,
}

/// A query's scratch for [`Gallery::correlations`], reused across frames.
#[derive(Debug, Clone, Default)]
pub struct QueryScratch {
    standardised: Vec<f32>,
    quantised: QuantisedQuery,
}

impl Gallery {
    pub fn new(dim: usize) -> Gallery {
        Gallery {
            dim,
            rows: QuantisedRows::new(dim),
            classes: Vec::new(),
        }
    }

    /// An empty gallery with room for `rows` descriptors, allocated once.
    pub fn with_capacity(dim: usize, rows: usize) -> Gallery {
        Gallery {
            dim,
            rows: QuantisedRows::with_capacity(dim, rows),
            classes: Vec::with_capacity(rows),
        }
    }

    /// Add a descriptor of `class` (`descriptor.len()` must be the gallery's dim).
    pub fn push(&mut self, descriptor: &[f32], class: u32) {
        debug_assert_eq!(descriptor.len(), self.dim);
        let mut s = Vec::with_capacity(self.dim);
        standardize(descriptor, &mut s);
        s.resize(self.dim, 0.0);
        self.rows.push(&s);
        self.classes.push(class);
    }

    /// Keep, in order, the rows for which `keep(index, &mut class)` is true
    /// (it may change the class): a site's edit applied to its gallery.
    pub fn retain(&mut self, mut keep: impl FnMut(usize, &mut u32) -> bool) {
        let mut kept = Vec::with_capacity(self.classes.len());
        let mut index = 0;
        self.classes.retain_mut(|class| {
            let k = keep(index, class);
            index += 1;
            kept.push(k);
            k
        });
        self.rows.retain(|r| kept[r]);
    }

    /// Bytes the stored rows take.
    pub fn bytes(&self) -> usize {
        self.rows.bytes() + self.classes.len() * 4
    }

    pub fn len(&self) -> usize {
        self.classes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.classes.is_empty()
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn classes(&self) -> &[u32] {
        &self.classes
    }

    /// Correlation of `query` with every stored descriptor, in gallery order.
    pub fn correlations(&self, query: &[f32], scratch: &mut QueryScratch, out: &mut Vec<f32>) {
        out.clear();
        self.correlations_of_rows(std::slice::from_ref(&(0..self.len())), query, scratch, out);
    }

    /// The correlations of `query` with the rows in `rows` alone, range
    /// after range, appended to `out` (each the same as in
    /// [`Gallery::correlations`], bit for bit).
    pub fn correlations_of_rows(
        &self,
        rows: &[Range<usize>],
        query: &[f32],
        scratch: &mut QueryScratch,
        out: &mut Vec<f32>,
    ) {
        let from = out.len();
        if query.len() != self.dim || !standardize(query, &mut scratch.standardised) {
            let n: usize = rows.iter().map(|r| r.len()).sum();
            out.resize(from + n, 0.0);
            return;
        }
        self.rows
            .dot_query_rows(rows, &scratch.standardised, &mut scratch.quantised, out);
        out[from..].iter_mut().for_each(|c| *c = c.clamp(-1.0, 1.0));
    }

    /// Reorder the rows so that each group's lie together, groups in order
    /// and rows in their order within one (`group_of(class)` below
    /// `groups`); returns each group's rows. In place: the campus's 100 MB
    /// of rows are not copied.
    pub fn group_rows(
        &mut self,
        groups: usize,
        group_of: impl Fn(u32) -> usize,
    ) -> Vec<Range<usize>> {
        let group: Vec<usize> = self.classes.iter().map(|&c| group_of(c)).collect();
        let mut order: Vec<usize> = (0..self.len()).collect();
        order.sort_by_key(|&r| group[r]);
        self.rows.permute(&order);
        self.classes = order.iter().map(|&r| self.classes[r]).collect();
        let mut counts = vec![0; groups];
        group.iter().for_each(|&g| counts[g] += 1);
        let mut start = 0;
        counts
            .into_iter()
            .map(|n| {
                start += n;
                start - n..start
            })
            .collect()
    }

    /// All stored descriptors ranked by correlation with `query`, best first
    /// (ties: lower index first, so the order is deterministic).
    pub fn rank(&self, query: &[f32]) -> Vec<Match> {
        let mut scratch = QueryScratch::default();
        let mut scores = Vec::new();
        self.correlations(query, &mut scratch, &mut scores);
        rank_scores(&scores, &self.classes)
    }
}

/// Sort scores (one per stored descriptor) into matches, best first.
pub fn rank_scores(scores: &[f32], classes: &[u32]) -> Vec<Match> {
    let mut ranked: Vec<Match> = scores
        .iter()
        .zip(classes)
        .enumerate()
        .map(|(index, (&score, &class))| Match {
            index,
            class,
            score,
        })
        .collect();
    ranked.sort_by(by_score_then_index);
    ranked
}

fn by_score_then_index(a: &Match, b: &Match) -> Ordering {
    b.score.total_cmp(&a.score).then(a.index.cmp(&b.index))
}

/// The outcome of a k-NN vote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vote {
    pub class: u32,
    /// Neighbours (of k) that voted for `class`.
    pub votes: usize,
    /// Best correlation of a neighbour of `class`.
    pub score: f32,
}

/// Majority vote of the `k` best matches; a tie between classes goes to the
/// class whose best neighbour correlates most (the earliest in the ranking).
/// `None` only for an empty ranking or `k == 0`.
pub fn knn_vote(ranked: &[Match], k: usize) -> Option<Vote> {
    let neighbours = &ranked[..k.min(ranked.len())];
    let mut tally: Vec<Vote> = Vec::new();
    for m in neighbours {
        match tally.iter_mut().find(|v| v.class == m.class) {
            Some(v) => v.votes += 1,
            // Ranked best first, so the first neighbour seen of a class is its best.
            None => tally.push(Vote {
                class: m.class,
                votes: 1,
                score: m.score,
            }),
        }
    }
    // `tally` is in order of first appearance: max_by_key would take the
    // last maximum, so scan for the first.
    let mut best: Option<Vote> = None;
    for v in tally {
        if best.is_none_or(|b| v.votes > b.votes) {
            best = Some(v);
        }
    }
    best
}

/// Best correlation per class (`n_classes` long; -1 for a class without
/// stored descriptors).
pub fn class_scores(scores: &[f32], classes: &[u32], n_classes: usize, out: &mut Vec<f32>) {
    out.clear();
    out.resize(n_classes, -1.0);
    add_class_scores(scores, classes, out);
}

/// [`class_scores`] of more rows into `out`: each class keeps the best of
/// what it held and its scores here.
pub fn add_class_scores(scores: &[f32], classes: &[u32], out: &mut [f32]) {
    for (&s, &c) in scores.iter().zip(classes) {
        let slot = &mut out[c as usize];
        if s > *slot {
            *slot = s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn m(index: usize, class: u32, score: f32) -> Match {
        Match {
            index,
            class,
            score,
        }
    }

    #[test]
    fn pearson_of_known_vectors() {
        assert!((pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]) - 1.0).abs() < 1e-6);
        assert!((pearson(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-6);
        assert_eq!(pearson(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), 0.0);
    }

    #[test]
    fn vote_majority_wins() {
        let r = [m(0, 1, 0.9), m(1, 2, 0.8), m(2, 2, 0.7)];
        assert_eq!(knn_vote(&r, 3).unwrap().class, 2);
        assert_eq!(knn_vote(&r, 1).unwrap().class, 1);
    }

    #[test]
    fn vote_tie_goes_to_best_correlation() {
        let r = [m(0, 5, 0.9), m(1, 3, 0.8), m(2, 3, 0.7), m(3, 5, 0.6)];
        let v = knn_vote(&r, 4).unwrap();
        assert_eq!((v.class, v.votes, v.score), (5, 2, 0.9));
    }

    #[test]
    fn empty_vote_is_none() {
        assert_eq!(knn_vote(&[], 3), None);
        assert_eq!(knn_vote(&[m(0, 0, 0.1)], 0), None);
    }

    #[test]
    fn gallery_ranks_the_twin_first() {
        let mut g = Gallery::new(4);
        g.push(&[1.0, 0.0, 0.0, 0.0], 0);
        g.push(&[0.0, 1.0, 0.0, 1.0], 1);
        g.push(&[5.0, 1.0, 1.0, 1.0], 2);
        let ranked = g.rank(&[0.0, 2.0, 0.0, 2.0]);
        assert_eq!(ranked[0].class, 1);
        assert!((ranked[0].score - 1.0).abs() < 1e-4);
    }

    proptest! {
        #[test]
        fn gallery_correlations_are_pearson_within_the_int16_steps(
            rows in proptest::collection::vec(proptest::collection::vec(-1.0f32..1.0, 64), 1..6),
            query in proptest::collection::vec(-1.0f32..1.0, 64),
        ) {
            let mut g = Gallery::new(64);
            for r in &rows {
                g.push(r, 0);
            }
            let mut out = Vec::new();
            g.correlations(&query, &mut QueryScratch::default(), &mut out);
            for (r, got) in rows.iter().zip(&out) {
                // Half a step of the row (1/32767 of its largest value) and
                // of the query (1/2047), each over 64 values of unit norm:
                // at most 8 / 65534 + 8 / 4094.
                prop_assert!((got - pearson(r, &query)).abs() <= 8.0 / 65534.0 + 8.0 / 4094.0);
            }
        }
    }

    proptest! {
        #[test]
        fn grouped_rows_score_as_before_and_each_group_alone_as_in_the_whole(
            rows in proptest::collection::vec(
                (proptest::collection::vec(-1.0f32..1.0, 16), 0u32..6), 1..40),
            query in proptest::collection::vec(-1.0f32..1.0, 16),
        ) {
            let mut g = Gallery::new(16);
            for (r, class) in &rows {
                g.push(r, *class);
            }
            let mut scratch = QueryScratch::default();
            let (mut before, mut after) = (Vec::new(), Vec::new());
            g.correlations(&query, &mut scratch, &mut before);
            let per_class_before = {
                let mut out = Vec::new();
                class_scores(&before, g.classes(), 6, &mut out);
                out
            };
            let original = g.clone();
            let ranges = g.group_rows(3, |c| (c % 3) as usize);
            // Every row is still there with its class, in its group's range.
            let mut pairs: Vec<(u32, Vec<f32>)> =
                (0..g.len()).map(|r| (g.classes()[r], g.rows.row(r))).collect();
            let mut pairs_before: Vec<(u32, Vec<f32>)> = (0..original.len())
                .map(|r| (original.classes()[r], original.rows.row(r)))
                .collect();
            let key = |p: &(u32, Vec<f32>)| (p.0, p.1.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
            pairs.sort_by_key(key);
            pairs_before.sort_by_key(key);
            prop_assert_eq!(pairs, pairs_before);
            for (group, range) in ranges.iter().enumerate() {
                prop_assert!(g.classes()[range.clone()].iter().all(|&c| (c % 3) as usize == group));
            }
            // Per class, the whole pass and the groups' passes give what the rows did before.
            g.correlations(&query, &mut scratch, &mut after);
            let mut per_class = Vec::new();
            class_scores(&after, g.classes(), 6, &mut per_class);
            prop_assert_eq!(&per_class, &per_class_before);
            let mut by_groups = vec![-1.0; 6];
            for range in &ranges {
                let mut part = Vec::new();
                g.correlations_of_rows(std::slice::from_ref(range), &query, &mut scratch, &mut part);
                add_class_scores(&part, &g.classes()[range.clone()], &mut by_groups);
            }
            // All groups in one call: the same scores, group after group.
            let mut grouped = Vec::new();
            g.correlations_of_rows(&ranges, &query, &mut scratch, &mut grouped);
            prop_assert_eq!(grouped, after);
            prop_assert_eq!(by_groups, per_class_before);
        }
    }

    #[test]
    fn class_scores_take_the_best_per_class() {
        let mut out = Vec::new();
        class_scores(&[0.1, 0.5, 0.3], &[0, 0, 2], 3, &mut out);
        assert_eq!(out, vec![0.5, -1.0, 0.3]);
    }

    proptest! {
        #[test]
        fn correlation_is_bounded_and_symmetric(
            a in proptest::collection::vec(-100.0f32..100.0, 8),
            b in proptest::collection::vec(-100.0f32..100.0, 8),
        ) {
            let r = pearson(&a, &b);
            prop_assert!((-1.0..=1.0).contains(&r));
            prop_assert!((r - pearson(&b, &a)).abs() < 1e-6);
        }

        #[test]
        fn correlation_ignores_offset_and_positive_scale(
            a in proptest::collection::vec(-1.0f32..1.0, 8),
            b in proptest::collection::vec(-1.0f32..1.0, 8),
            scale in 0.1f32..10.0,
            offset in -5.0f32..5.0,
        ) {
            let a2: Vec<f32> = a.iter().map(|x| x * scale + offset).collect();
            prop_assert!((pearson(&a, &b) - pearson(&a2, &b)).abs() < 1e-3);
        }

        #[test]
        fn ranking_is_sorted(scores in proptest::collection::vec(-1.0f32..1.0, 1..30)) {
            let classes: Vec<u32> = (0..scores.len() as u32).map(|i| i % 3).collect();
            let r = rank_scores(&scores, &classes);
            prop_assert!(r.windows(2).all(|w| w[0].score >= w[1].score));
        }
    }
}
