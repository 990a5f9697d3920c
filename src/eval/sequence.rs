//! The sequence protocol: each held-out clip (a second visit to a known
//! place) is replayed in frame order through the daemon's own decision code
//! ([`DecisionFilter`]), and what it *says* is scored.
//!
//! - **precision**: announcements that named the truth, over announcements
//!   that named anything ("not sure" names nothing). Reported for exact
//!   places and for all levels (a floor or a kind of area is right when the
//!   true place is on that floor / of that kind).
//! - **coverage**: frames during which the last announcement named the
//!   truth (exact place; and at any level).
//! - **delay**: seconds from the clip's first frame to its first right
//!   announcement (median over the clips that got one).
//!
//! Each clip starts with a fresh belief (the walker has just arrived, with no
//! prior), and its frames are one second apart (the data is cut at 1 fps).
//!
//! Calibration: decision parameters are chosen by nested leave-one-clip-out
//! cross-validation. For each clip, a grid of parameters is scored on the
//! *other* clips, the one with the highest coverage among those reaching the
//! target precision is kept, and it is applied to the held-out clip. The
//! reported numbers are therefore for parameters that never saw the clip.

use std::collections::BTreeMap;

use crate::dataset::LabelledFrame;
use crate::recognizer::filter::{DecisionFilter, DecisionOptions, Evidence, Hierarchy, Target};
use crate::recognizer::matcher::{Gallery, class_scores};

use super::protocol::Plan;

/// Seconds between two frames of a clip.
pub const FRAME_INTERVAL: f64 = 1.0;
/// The precision calibration must reach before coverage counts.
pub const TARGET_PRECISION: f64 = 0.95;

/// One held-out clip, ready to replay: per-frame per-place scores.
#[derive(Debug, Clone)]
pub struct ClipScores {
    pub name: String,
    /// The true place (index into the place list).
    pub truth: u32,
    /// Per frame, in order: its time (seconds from the clip's first frame)
    /// and per-place best correlation, or None (unusable frame).
    pub frames: Vec<(f64, Option<Vec<f32>>)>,
}

/// Build the clips of every fold: each fold's queries grouped by clip, in
/// frame order, scored against the fold's gallery. Frames are
/// [`FRAME_INTERVAL`] times their index apart (every fifth frame of the
/// source split is 5 s after the previous query). `usable[i]` says whether
/// frame i passed the quality gate.
pub fn clip_scores(
    plan: &Plan,
    frames: &[LabelledFrame],
    place_of: &[u32],
    n_places: usize,
    descriptors: &[f32],
    dim: usize,
    usable: &[bool],
) -> Vec<ClipScores> {
    let row = |i: usize| &descriptors[i * dim..(i + 1) * dim];
    let mut out = Vec::new();
    for fold in &plan.folds {
        let mut gallery = Gallery::new(dim);
        for &i in &fold.gallery {
            gallery.push(row(i), place_of[i]);
        }
        let mut by_clip: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for &i in &fold.queries {
            by_clip.entry(frames[i].clip()).or_default().push(i);
        }
        let (mut scratch, mut scores, mut per_place) = (Vec::new(), Vec::new(), Vec::new());
        for (clip, mut order) in by_clip {
            order.sort_by_key(|&i| frames[i].frame_index());
            let first = order.first().map_or(0, |&i| frames[i].frame_index());
            let scored = order
                .iter()
                .map(|&i| {
                    let t = (frames[i].frame_index() - first) as f64 * FRAME_INTERVAL;
                    if !usable[i] {
                        return (t, None);
                    }
                    gallery.correlations(row(i), &mut scratch, &mut scores);
                    class_scores(&scores, gallery.classes(), n_places, &mut per_place);
                    (t, Some(per_place.clone()))
                })
                .collect();
            out.push(ClipScores {
                name: clip,
                truth: order.first().map_or(0, |&i| place_of[i]),
                frames: scored,
            });
        }
    }
    out
}

/// Write the clips' scores as JSON (`<dir>/<descriptor>.run<N>.json`):
/// `{"places": [...], "clips": [{"name", "truth", "frames": [[score per place] | null]}]}`.
pub fn dump(
    dir: &std::path::Path,
    descriptor: &str,
    run: usize,
    places: &[String],
    clips: &[ClipScores],
) -> Result<(), super::EvalError> {
    let path = dir.join(format!(
        "{}.run{run}.json",
        descriptor.replace(['+', '/'], "_")
    ));
    let json = serde_json::json!({
        "places": places,
        "clips": clips.iter().map(|c| serde_json::json!({
            "name": c.name,
            "truth": c.truth,
            "t": c.frames.iter().map(|f| f.0).collect::<Vec<_>>(),
            "frames": c.frames.iter().map(|f| f.1.clone()).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    std::fs::create_dir_all(dir)
        .and_then(|()| std::fs::write(&path, json.to_string()))
        .map_err(|source| super::EvalError::Dump { path, source })
}

/// Counts over one or more replayed clips.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SequenceCounts {
    pub clips: usize,
    pub frames: usize,
    /// Announcements naming a place / a floor or area / "not sure".
    pub place_announcements: usize,
    pub group_announcements: usize,
    pub unsure_announcements: usize,
    pub right_places: usize,
    pub right_groups: usize,
    /// Frames during which the last announcement named the true place.
    pub covered_place: usize,
    /// ... or named it at any level.
    pub covered_any: usize,
    /// Seconds to the first right announcement (any level), per clip that got one.
    pub delays: Vec<f64>,
    /// Seconds to the first right exact-place announcement.
    pub place_delays: Vec<f64>,
}

impl SequenceCounts {
    pub fn merge(&mut self, o: &SequenceCounts) {
        self.clips += o.clips;
        self.frames += o.frames;
        self.place_announcements += o.place_announcements;
        self.group_announcements += o.group_announcements;
        self.unsure_announcements += o.unsure_announcements;
        self.right_places += o.right_places;
        self.right_groups += o.right_groups;
        self.covered_place += o.covered_place;
        self.covered_any += o.covered_any;
        self.delays.extend_from_slice(&o.delays);
        self.place_delays.extend_from_slice(&o.place_delays);
    }

    /// Right exact-place announcements over exact-place announcements (1 if none).
    pub fn place_precision(&self) -> f64 {
        ratio(self.right_places, self.place_announcements)
    }

    /// Right announcements over all that named something (1 if none).
    pub fn precision(&self) -> f64 {
        ratio(
            self.right_places + self.right_groups,
            self.place_announcements + self.group_announcements,
        )
    }

    pub fn place_coverage(&self) -> f64 {
        frac(self.covered_place, self.frames)
    }

    pub fn coverage(&self) -> f64 {
        frac(self.covered_any, self.frames)
    }

    pub fn median_delay(&self) -> Option<f64> {
        median(&self.delays)
    }

    pub fn median_place_delay(&self) -> Option<f64> {
        median(&self.place_delays)
    }
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 1.0 } else { a as f64 / b as f64 }
}

fn frac(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    Some(if s.len() % 2 == 1 {
        s[s.len() / 2]
    } else {
        (s[s.len() / 2 - 1] + s[s.len() / 2]) / 2.0
    })
}

/// Is `target` right for the true place `truth`? (None: names nothing.)
fn right(target: &Target, truth: u32, h: &Hierarchy) -> Option<bool> {
    let (floor, area) = h.of_place[truth as usize];
    match target {
        Target::Place(p) => Some(*p == truth),
        Target::Floor(f) => Some(*f == floor),
        Target::Area(a) => Some(*a == area),
        Target::Unsure => None,
    }
}

/// Replay one clip through a fresh filter.
pub fn replay_clip(
    clip: &ClipScores,
    options: &DecisionOptions,
    hierarchy: &Hierarchy,
) -> SequenceCounts {
    let mut counts = SequenceCounts {
        clips: 1,
        frames: clip.frames.len(),
        ..SequenceCounts::default()
    };
    let Ok(spec) = options.validate() else {
        return counts;
    };
    let mut filter = DecisionFilter::new(&spec, hierarchy.clone());
    let mut last: Option<Target> = None;
    let (mut got_any, mut got_place) = (false, false);
    for (t, f) in &clip.frames {
        let t = *t;
        let ev = f.as_deref().map_or(Evidence::Unusable, Evidence::Scores);
        let d = filter.update(t, ev);
        if let Some(a) = d.announce {
            match (&a, right(&a, clip.truth, hierarchy)) {
                (Target::Place(_), Some(ok)) => {
                    counts.place_announcements += 1;
                    counts.right_places += usize::from(ok);
                }
                (_, Some(ok)) => {
                    counts.group_announcements += 1;
                    counts.right_groups += usize::from(ok);
                }
                (_, None) => counts.unsure_announcements += 1,
            }
            if right(&a, clip.truth, hierarchy) == Some(true) {
                if !got_any {
                    counts.delays.push(t);
                    got_any = true;
                }
                if matches!(a, Target::Place(_)) && !got_place {
                    counts.place_delays.push(t);
                    got_place = true;
                }
            }
            last = Some(a);
        }
        if let Some(l) = &last {
            if *l == Target::Place(clip.truth) {
                counts.covered_place += 1;
            }
            if right(l, clip.truth, hierarchy) == Some(true) {
                counts.covered_any += 1;
            }
        }
    }
    counts
}

/// Replay every clip with the same options.
pub fn replay_all(
    clips: &[ClipScores],
    options: &DecisionOptions,
    hierarchy: &Hierarchy,
) -> SequenceCounts {
    let mut total = SequenceCounts::default();
    for c in clips {
        total.merge(&replay_clip(c, options, hierarchy));
    }
    total
}

/// The calibration grid around `base`: likelihood sharpness, the posterior
/// bar, stability, dwell, and the evidence margin gate.
pub fn grid(base: &DecisionOptions) -> Vec<DecisionOptions> {
    let mut out = Vec::new();
    for sharpness in [10.0, 20.0, 40.0, 80.0] {
        for announce_probability in [0.9, 0.95, 0.99, 0.999] {
            for stable_seconds in [0.0, 1.0, 2.0] {
                for dwell_seconds in [10.0, 30.0, 90.0] {
                    for (min_margin, full_margin) in [
                        (0.0, 0.15),
                        (0.05, 0.2),
                        (0.05, 0.3),
                        (0.08, 0.2),
                        (0.08, 0.3),
                        (0.12, 0.3),
                    ] {
                        out.push(DecisionOptions {
                            sharpness,
                            announce_probability,
                            stable_seconds,
                            dwell_seconds,
                            min_margin,
                            full_margin,
                            ..base.clone()
                        });
                    }
                }
            }
        }
    }
    out
}

/// Per grid point, the counts of every clip (one replay per clip and point).
fn per_clip(
    clips: &[ClipScores],
    grid: &[DecisionOptions],
    hierarchy: &Hierarchy,
) -> Vec<Vec<SequenceCounts>> {
    use rayon::prelude::*;
    grid.par_iter()
        .map(|o| clips.iter().map(|c| replay_clip(c, o, hierarchy)).collect())
        .collect()
}

/// Per grid point, the counts summed over clips.
fn grid_totals(per: &[Vec<SequenceCounts>]) -> Vec<SequenceCounts> {
    per.iter()
        .map(|cs| {
            let mut t = SequenceCounts::default();
            cs.iter().for_each(|c| t.merge(c));
            t
        })
        .collect()
}

/// Among grid points with totals `totals`, the best coverage (any level, then
/// exact) among those reaching `target` precision; the most precise if none.
fn best_index(totals: &[SequenceCounts], target: f64) -> Option<usize> {
    let cmp_cov = |a: &SequenceCounts, b: &SequenceCounts| {
        a.coverage()
            .total_cmp(&b.coverage())
            .then(a.place_coverage().total_cmp(&b.place_coverage()))
    };
    let ok = (0..totals.len())
        .filter(|&i| totals[i].precision() >= target)
        .max_by(|&a, &b| cmp_cov(&totals[a], &totals[b]).then(b.cmp(&a)));
    ok.or_else(|| {
        (0..totals.len()).max_by(|&a, &b| {
            totals[a]
                .precision()
                .total_cmp(&totals[b].precision())
                .then(cmp_cov(&totals[a], &totals[b]))
                .then(b.cmp(&a))
        })
    })
}

fn subtract(total: &SequenceCounts, part: &SequenceCounts) -> SequenceCounts {
    // Multiset difference: each of the part's delays taken out once.
    let without = |all: &[f64], some: &[f64]| {
        let mut left = all.to_vec();
        for d in some {
            if let Some(i) = left.iter().position(|x| x == d) {
                left.remove(i);
            }
        }
        left
    };
    let delays = without(&total.delays, &part.delays);
    let place_delays = without(&total.place_delays, &part.place_delays);
    SequenceCounts {
        clips: total.clips - part.clips,
        frames: total.frames - part.frames,
        place_announcements: total.place_announcements - part.place_announcements,
        group_announcements: total.group_announcements - part.group_announcements,
        unsure_announcements: total.unsure_announcements - part.unsure_announcements,
        right_places: total.right_places - part.right_places,
        right_groups: total.right_groups - part.right_groups,
        covered_place: total.covered_place - part.covered_place,
        covered_any: total.covered_any - part.covered_any,
        delays,
        place_delays,
    }
}

/// What [`calibrate`] found.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// Nested leave-one-clip-out totals: each clip replayed with the setting
    /// calibrated on the others (the held-out figure).
    pub nested: SequenceCounts,
    /// How often each setting was chosen in the nested loop.
    pub chosen: BTreeMap<String, usize>,
    /// The setting calibrated on all clips at once, with its totals (not
    /// held out; where the daemon's defaults come from).
    pub on_all: Option<(DecisionOptions, SequenceCounts)>,
}

/// Calibrate the grid around `base` for `target` precision, nested
/// leave-one-clip-out and on all clips. Counts add up over clips, so every
/// grid point is replayed once per clip; the others' totals are differences
/// and the all-clip choice reads the same totals.
pub fn calibrate(
    clips: &[ClipScores],
    base: &DecisionOptions,
    hierarchy: &Hierarchy,
    target: f64,
) -> Calibration {
    let g = grid(base);
    let per = per_clip(clips, &g, hierarchy);
    let totals = grid_totals(&per);
    let mut nested = SequenceCounts::default();
    let mut chosen: BTreeMap<String, usize> = BTreeMap::new();
    for i in 0..clips.len() {
        let others: Vec<SequenceCounts> = totals
            .iter()
            .zip(&per)
            .map(|(t, cs)| subtract(t, &cs[i]))
            .collect();
        let k = best_index(&others, target);
        let options = k.map_or_else(|| base.clone(), |k| g[k].clone());
        *chosen.entry(describe(&options)).or_default() += 1;
        nested.merge(&match k {
            Some(k) => per[k][i].clone(),
            None => replay_clip(&clips[i], &options, hierarchy),
        });
    }
    let on_all = best_index(&totals, target).map(|k| (g[k].clone(), totals[k].clone()));
    Calibration {
        nested,
        chosen,
        on_all,
    }
}

/// The calibrated parameters, as config keys.
pub fn describe(o: &DecisionOptions) -> String {
    format!(
        "sharpness={} announce_probability={} stable_seconds={} dwell_seconds={} min_margin={} full_margin={}",
        o.sharpness,
        o.announce_probability,
        o.stable_seconds,
        o.dwell_seconds,
        o.min_margin,
        o.full_margin
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hierarchy() -> Hierarchy {
        Hierarchy::from_labels(&["f1__hall", "f1__lift", "f2__hall"])
    }

    fn clip(truth: u32, frames: Vec<Option<Vec<f32>>>) -> ClipScores {
        ClipScores {
            name: "c".into(),
            truth,
            frames: frames
                .into_iter()
                .enumerate()
                .map(|(i, f)| (i as f64, f))
                .collect(),
        }
    }

    #[test]
    fn a_clear_clip_is_announced_right_and_covered() {
        let c = clip(1, vec![Some(vec![0.2, 0.9, 0.2]); 10]);
        let n = replay_clip(&c, &DecisionOptions::default(), &hierarchy());
        assert_eq!((n.place_announcements, n.right_places), (1, 1));
        assert_eq!(n.place_precision(), 1.0);
        // Certain from frame 0, announced once it has held for
        // stable_seconds; from then on every frame is covered.
        let stable = crate::recognizer::filter::DEFAULT_STABLE_SECONDS;
        assert_eq!(n.covered_place, 10 - stable as usize);
        assert_eq!(n.place_delays, vec![stable]);
    }

    #[test]
    fn a_wrong_clip_counts_against_precision() {
        let c = clip(0, vec![Some(vec![0.2, 0.9, 0.2]); 10]);
        let n = replay_clip(&c, &DecisionOptions::default(), &hierarchy());
        assert_eq!((n.place_announcements, n.right_places), (1, 0));
        assert_eq!(n.covered_any, 0);
        assert!(n.delays.is_empty());
    }

    #[test]
    fn a_right_area_counts_at_the_any_level_only() {
        // Truth f2__hall; the two halls tie: the area "hall" is certain.
        let c = clip(2, vec![Some(vec![0.9, 0.2, 0.9]); 10]);
        let n = replay_clip(&c, &DecisionOptions::default(), &hierarchy());
        assert_eq!((n.group_announcements, n.right_groups), (1, 1));
        assert_eq!(n.covered_place, 0);
        assert!(n.covered_any > 0);
        assert_eq!(n.precision(), 1.0);
    }

    #[test]
    fn calibration_prefers_precise_settings() {
        // Noisy clips: a permissive filter announces wrong places.
        let mut clips = Vec::new();
        for k in 0..6u32 {
            let truth = k % 3;
            let frames = (0..12)
                .map(|i| {
                    let mut s = vec![0.5f32; 3];
                    // Mostly right, with a wrong burst at the start.
                    let p = if i < 2 { (truth + 1) % 3 } else { truth };
                    s[p as usize] = 0.6;
                    Some(s)
                })
                .collect();
            clips.push(clip(truth, frames));
        }
        let c = calibrate(&clips, &DecisionOptions::default(), &hierarchy(), 0.95);
        assert_eq!(c.nested.clips, 6);
        assert!(c.nested.precision() >= 0.95, "{:?}", c.nested);
        assert!(!c.chosen.is_empty());
    }

    /// The slow reference: calibrate `grid` on `clips` from scratch.
    fn choose(
        clips: &[ClipScores],
        grid: &[DecisionOptions],
        hierarchy: &Hierarchy,
        target: f64,
    ) -> Option<DecisionOptions> {
        let totals = grid_totals(&per_clip(clips, grid, hierarchy));
        best_index(&totals, target).map(|i| grid[i].clone())
    }

    #[test]
    fn fast_nested_calibration_equals_recalibrating_per_clip() {
        // The fast path subtracts one clip's counts from the grid totals;
        // it must choose and score exactly as calibrating on the others.
        let mut clips = Vec::new();
        for k in 0..5u32 {
            let truth = k % 3;
            let frames = (0..10)
                .map(|i| {
                    let mut s = vec![0.4f32; 3];
                    let p = if (i + k) % 4 == 0 {
                        (truth + 2) % 3
                    } else {
                        truth
                    };
                    s[p as usize] = 0.4 + 0.05 * (1 + (i + k) % 5) as f32;
                    (i != 3).then_some(s)
                })
                .collect();
            clips.push(clip(truth, frames));
        }
        let base = DecisionOptions::default();
        let calibration = calibrate(&clips, &base, &hierarchy(), 0.9);
        let g = grid(&base);
        let mut slow = SequenceCounts::default();
        for i in 0..clips.len() {
            let others: Vec<ClipScores> = (0..clips.len())
                .filter(|&j| j != i)
                .map(|j| clips[j].clone())
                .collect();
            let o = choose(&others, &g, &hierarchy(), 0.9).unwrap();
            slow.merge(&replay_clip(&clips[i], &o, &hierarchy()));
        }
        let sorted = |mut c: SequenceCounts| {
            c.delays.sort_by(f64::total_cmp);
            c.place_delays.sort_by(f64::total_cmp);
            c
        };
        assert!(
            slow.place_announcements + slow.group_announcements > 0,
            "{slow:?}"
        );
        assert_eq!(sorted(calibration.nested), sorted(slow));
        // And the all-clip choice is what calibrating on every clip gives.
        let o = choose(&clips, &g, &hierarchy(), 0.9).unwrap();
        let all = replay_all(&clips, &o, &hierarchy());
        let (on_all, counts) = calibration.on_all.unwrap();
        assert_eq!(on_all, o);
        assert_eq!(counts, all);
    }
}
