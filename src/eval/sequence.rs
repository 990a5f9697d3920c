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

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use crate::dataset::LabelledFrame;
use crate::recognizer::buildings::{BuildingSearch, Buildings, Search};
use crate::recognizer::filter::{DecisionFilter, DecisionOptions, Evidence, Hierarchy, Target};
use crate::recognizer::landmarks::Level;
use crate::recognizer::matcher::{Gallery, QueryScratch, class_scores};

use super::protocol::{Plan, WalkKind};
use super::select::{self, Candidate, Rule, Spread};
use super::window::TemporalWindow;

/// Seconds between two frames of a clip.
pub const FRAME_INTERVAL: f64 = 1.0;
/// The precision calibration must reach before coverage counts.
pub const TARGET_PRECISION: f64 = 0.95;

/// What a clip really is, in its site's hierarchy: None where the site has
/// no such place, floor or kind of area (an unenrolled floor).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Truth {
    pub place: Option<u32>,
    pub floor: Option<u32>,
    pub area: Option<u32>,
}

/// One held-out clip, ready to replay: per-frame per-place scores against
/// the site of its fold.
#[derive(Debug, Clone)]
pub struct ClipScores {
    pub name: String,
    pub kind: WalkKind,
    /// The true place's label.
    pub label: String,
    pub truth: Truth,
    /// The places, floors and kinds of area its site enrolled (the order
    /// of the scores).
    pub hierarchy: Arc<Hierarchy>,
    /// Per frame, in order: its time (seconds from the clip's first frame)
    /// and per-place best correlation, or None (unusable frame).
    pub frames: Vec<(f64, Option<Vec<f32>>)>,
}

/// `label`'s place, floor and kind of area in `h` (by name).
pub(super) fn truth_in(h: &Hierarchy, places: &[String], label: &str) -> Truth {
    let (floor, area) = (Level::Floor.of(label), Level::Area.of(label));
    let find = |list: &[String], name: &str| list.iter().position(|x| x == name).map(|i| i as u32);
    Truth {
        place: find(places, label),
        floor: find(&h.floors, floor),
        area: find(&h.areas, area),
    }
}

/// The frames `indices` (into `frames`) grouped by clip, each clip's in
/// frame order.
pub(super) fn clips_in_order(
    frames: &[LabelledFrame],
    indices: impl IntoIterator<Item = usize>,
) -> BTreeMap<String, Vec<usize>> {
    let mut by_clip: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for i in indices {
        by_clip.entry(frames[i].clip()).or_default().push(i);
    }
    for order in by_clip.values_mut() {
        order.sort_by_key(|&i| frames[i].frame_index());
    }
    by_clip
}

/// Build the clips of every fold: each fold's queries grouped by clip, in
/// frame order, scored against the fold's gallery, over the places that
/// gallery holds. Frames are [`FRAME_INTERVAL`] times their index apart
/// (every fifth frame of the source split is 5 s after the previous
/// query). `usable[i]` says whether frame i passed the quality gate;
/// `window`, the experiment of [`super::window`].
#[allow(clippy::too_many_arguments)]
pub fn clip_scores(
    plan: &Plan,
    frames: &[LabelledFrame],
    places: &[String],
    place_of: &[u32],
    descriptors: &[f32],
    dim: usize,
    usable: &[bool],
    window: Option<&TemporalWindow>,
    enrolled: Option<&super::confusers::Enrolled>,
) -> Vec<ClipScores> {
    let mut out = Vec::new();
    for fold in &plan.folds {
        let rows: Cow<'_, [f32]> = match window {
            Some(w) => Cow::Owned(w.apply(
                frames,
                descriptors,
                dim,
                (&fold.gallery, &fold.queries),
                Some(usable),
            )),
            None => Cow::Borrowed(descriptors),
        };
        let row = |i: usize| &rows[i * dim..(i + 1) * dim];
        let enrolled_row = |i: usize| enrolled.map_or(Some(row(i)), |e| e.row(i, row(i)));
        // The fold's site: the places its gallery holds, in global order.
        let mut enrolled: Vec<u32> = fold.gallery.iter().map(|&i| place_of[i]).collect();
        enrolled.sort_unstable();
        enrolled.dedup();
        let mut local = vec![u32::MAX; places.len()];
        for (k, &p) in enrolled.iter().enumerate() {
            local[p as usize] = k as u32;
        }
        let labels: Vec<String> = enrolled
            .iter()
            .map(|&p| places[p as usize].clone())
            .collect();
        let hierarchy = Arc::new(Hierarchy::from_labels(&labels));
        let mut gallery = Gallery::new(dim);
        for &i in &fold.gallery {
            if let Some(r) = enrolled_row(i) {
                gallery.push(r, local[place_of[i] as usize]);
            }
        }
        let (mut scratch, mut scores, mut per_place) =
            (QueryScratch::default(), Vec::new(), Vec::new());
        for (clip, order) in clips_in_order(frames, fold.queries.iter().copied()) {
            let first = order.first().map_or(0, |&i| frames[i].frame_index());
            let scored = order
                .iter()
                .map(|&i| {
                    let t = (frames[i].frame_index() - first) as f64 * FRAME_INTERVAL;
                    if !usable[i] {
                        return (t, None);
                    }
                    gallery.correlations(row(i), &mut scratch, &mut scores);
                    class_scores(&scores, gallery.classes(), enrolled.len(), &mut per_place);
                    (t, Some(per_place.clone()))
                })
                .collect();
            let label = order
                .first()
                .map_or_else(String::new, |&i| places[place_of[i] as usize].clone());
            out.push(ClipScores {
                name: clip,
                kind: fold.kind,
                truth: truth_in(&hierarchy, &labels, &label),
                label,
                hierarchy: Arc::clone(&hierarchy),
                frames: scored,
            });
        }
    }
    out
}

/// Write the clips' scores as JSON (`<dir>/<descriptor>.run<N>.json`), for
/// offline analysis and for `eval --scores`, which replays them without
/// recomputing any descriptor: `{"clips": [{"name", "kind", "label",
/// "places": [...], "t": [...], "frames": [[score per place] | null]}]}`.
pub fn dump(
    dir: &Path,
    descriptor: &str,
    run: usize,
    clips: &[ClipScores],
) -> Result<(), super::EvalError> {
    let path = dir.join(format!(
        "{}.run{run}.json",
        descriptor.replace(['+', '/'], "_")
    ));
    let json = serde_json::json!({
        "descriptor": descriptor,
        "clips": clips.iter().map(|c| serde_json::json!({
            "name": c.name,
            "kind": c.kind,
            "label": c.label,
            "places": c.hierarchy.labels,
            "t": c.frames.iter().map(|f| f.0).collect::<Vec<_>>(),
            "frames": c.frames.iter().map(|f| f.1.clone()).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    std::fs::create_dir_all(dir)
        .and_then(|()| std::fs::write(&path, json.to_string()))
        .map_err(|source| super::EvalError::Dump { path, source })
}

#[derive(serde::Deserialize)]
struct DumpedClip {
    name: String,
    kind: WalkKind,
    label: String,
    places: Vec<String>,
    t: Vec<f64>,
    frames: Vec<Option<Vec<f32>>>,
}

#[derive(serde::Deserialize)]
struct Dump {
    descriptor: String,
    clips: Vec<DumpedClip>,
}

/// Read clips written by [`dump`]: (descriptor name, clips).
pub fn load_dump(path: &Path) -> Result<(String, Vec<ClipScores>), super::EvalError> {
    let bad = |problem: String| super::EvalError::BadScores {
        path: path.to_owned(),
        problem,
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let dump: Dump = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let mut hierarchies: Vec<(Vec<String>, Arc<Hierarchy>)> = Vec::new();
    let mut clips = Vec::new();
    for c in dump.clips {
        if c.t.len() != c.frames.len() {
            return Err(bad(format!(
                "clip {}: {} times for {} frames",
                c.name,
                c.t.len(),
                c.frames.len()
            )));
        }
        if let Some(f) = c
            .frames
            .iter()
            .flatten()
            .find(|f| f.len() != c.places.len())
        {
            return Err(bad(format!(
                "clip {}: a frame has {} scores for {} places",
                c.name,
                f.len(),
                c.places.len()
            )));
        }
        let hierarchy = match hierarchies.iter().find(|(p, _)| *p == c.places) {
            Some((_, h)) => Arc::clone(h),
            None => {
                let h = Arc::new(Hierarchy::from_labels(&c.places));
                hierarchies.push((c.places.clone(), Arc::clone(&h)));
                h
            }
        };
        clips.push(ClipScores {
            truth: truth_in(&hierarchy, &c.places, &c.label),
            name: c.name,
            kind: c.kind,
            label: c.label,
            hierarchy,
            frames: c.t.into_iter().zip(c.frames).collect(),
        });
    }
    Ok((dump.descriptor, clips))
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
    /// Of the group announcements, those naming a floor, and the right ones.
    pub floor_announcements: usize,
    pub right_floors: usize,
    /// Frames during which the last announcement named the true place.
    pub covered_place: usize,
    /// ... or named it at any level.
    pub covered_any: usize,
    /// ... or named its floor or the exact place.
    pub covered_floor: usize,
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
        self.floor_announcements += o.floor_announcements;
        self.right_floors += o.right_floors;
        self.covered_place += o.covered_place;
        self.covered_any += o.covered_any;
        self.covered_floor += o.covered_floor;
        self.delays.extend_from_slice(&o.delays);
        self.place_delays.extend_from_slice(&o.place_delays);
    }

    /// Count announcement `a` for a walk whose truth is `truth`; whether it
    /// was right.
    pub(crate) fn tally(&mut self, a: &Target, truth: &Truth) -> bool {
        let verdict = right(a, truth);
        match (a, verdict) {
            (Target::Place(_), Some(ok)) => {
                self.place_announcements += 1;
                self.right_places += usize::from(ok);
            }
            (_, Some(ok)) => {
                self.group_announcements += 1;
                self.right_groups += usize::from(ok);
                if matches!(a, Target::Floor(_)) {
                    self.floor_announcements += 1;
                    self.right_floors += usize::from(ok);
                }
            }
            (_, None) => self.unsure_announcements += 1,
        }
        verdict == Some(true)
    }

    /// Count one frame during which `last` was the last announcement.
    pub(crate) fn cover(&mut self, last: &Target, truth: &Truth) {
        if right(last, truth) != Some(true) {
            return;
        }
        self.covered_any += 1;
        if matches!(last, Target::Place(_)) {
            self.covered_place += 1;
        }
        if matches!(last, Target::Place(_) | Target::Floor(_)) {
            self.covered_floor += 1;
        }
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

    /// Right place and floor announcements over those naming a place or a
    /// floor (1 if none): the kind of area left out.
    pub fn floor_precision(&self) -> f64 {
        ratio(
            self.right_places + self.right_floors,
            self.place_announcements + self.floor_announcements,
        )
    }

    /// Frames whose last announcement named the right floor or place.
    pub fn floor_coverage(&self) -> f64 {
        frac(self.covered_floor, self.frames)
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

/// Counts per kind of walk: the rows that are reported, and calibrated
/// for, each on its own and never pooled.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rows(pub [SequenceCounts; 3]);

impl Rows {
    fn slot(kind: WalkKind) -> usize {
        match kind {
            WalkKind::Route => 0,
            WalkKind::SecondVisit => 1,
            WalkKind::OpenSet => 2,
        }
    }

    pub fn get(&self, kind: WalkKind) -> &SequenceCounts {
        &self.0[Rows::slot(kind)]
    }

    pub fn add(&mut self, kind: WalkKind, counts: &SequenceCounts) {
        self.0[Rows::slot(kind)].merge(counts);
    }

    pub fn merge(&mut self, o: &Rows) {
        for (a, b) in self.0.iter_mut().zip(&o.0) {
            a.merge(b);
        }
    }

    /// The rows that hold at least one clip, in [`WalkKind::ALL`] order.
    pub fn present(&self) -> impl Iterator<Item = (WalkKind, &SequenceCounts)> {
        WalkKind::ALL
            .into_iter()
            .map(|k| (k, self.get(k)))
            .filter(|(_, c)| c.clips > 0)
    }

    /// The lowest precision of any row (1 if none), over all its
    /// announcements and, apart, over those naming a place or a floor.
    /// Apart, since a row's many right kinds of area would otherwise buy
    /// room for a wrong place: walks started every 5 s into each clip
    /// (a camera back, a daemon started mid-place) once chose a setting that
    /// named 4 places on unenrolled floors at 95.7 % precision overall.
    pub fn worst_precision(&self) -> f64 {
        self.present()
            .map(|(_, c)| c.precision().min(c.floor_precision()))
            .fold(1.0, f64::min)
    }

    /// The mean over rows of the coverage (each kind of walk weighs the
    /// same, however many clips it has).
    pub fn mean_coverage(&self) -> f64 {
        mean(self.present().map(|(_, c)| c.coverage()))
    }

    pub fn mean_place_coverage(&self) -> f64 {
        mean(self.present().map(|(_, c)| c.place_coverage()))
    }
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { s / n as f64 }
}

/// Walks that begin in the middle of a place, as the daemon's do when it
/// starts, or when the camera comes back, with the wearer already there:
/// each clip replayed from `every`, 2·`every`, ... seconds into it (times
/// from the new start), while more than its last frame is left. Each is its own walk of the
/// clip's kind and name (`name@S`); the clip from its start is not among
/// them.
pub fn started_into(clips: &[ClipScores], every: f64) -> Vec<ClipScores> {
    let mut out = Vec::new();
    for clip in clips {
        let end = clip.frames.last().map_or(0.0, |f| f.0);
        for start in (1..).map(|k| k as f64 * every).take_while(|&s| s < end) {
            out.push(ClipScores {
                name: format!("{}@{start}", clip.name),
                frames: clip
                    .frames
                    .iter()
                    .filter(|f| f.0 >= start)
                    .map(|(t, s)| (t - start, s.clone()))
                    .collect(),
                ..clip.clone()
            });
        }
    }
    out
}

/// The walks as a site of `buildings` would match them
/// ([`crate::recognizer::buildings`]): each from its start with a fresh
/// search, which keeps to a building once it leads the others by the lead
/// in three frames, and each frame's scores those of the search it made
/// (the other buildings' places at -1). Exact: a place's score is the best
/// of its own landmarks, whatever else was searched. The lead is that of
/// `options`, the calibration's base (its grid's full margins are no larger
/// than the defaults').
pub fn searched_by_building(
    clips: &[ClipScores],
    buildings: &Buildings,
    options: &DecisionOptions,
) -> (Vec<ClipScores>, BuildingShare) {
    let lead = crate::recognizer::recognize::building_lead(options);
    let mut share = BuildingShare::default();
    let walks = clips
        .iter()
        .map(|clip| {
            let of_place = buildings.of_places(&clip.hierarchy.labels);
            let Some(mut search) = BuildingSearch::new(of_place, lead) else {
                return clip.clone();
            };
            let frames = clip
                .frames
                .iter()
                .map(|(t, scores)| {
                    let scores = scores.as_ref().map(|full| {
                        let searched = search.next_search();
                        share.usable += 1;
                        share.one_building += usize::from(searched != Search::All);
                        let mut s = full.clone();
                        search.restrict(searched, &mut s);
                        search.observe(searched, &s);
                        s
                    });
                    (*t, scores)
                })
                .collect();
            ClipScores {
                frames,
                ..clip.clone()
            }
        })
        .collect();
    (walks, share)
}

/// How many usable frames [`searched_by_building`] matched against one
/// building alone.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BuildingShare {
    pub usable: usize,
    pub one_building: usize,
}

/// Is `target` right for `truth`? (None: names nothing.) On an unenrolled
/// floor every place and floor named is wrong; the kind of area may be right.
fn right(target: &Target, truth: &Truth) -> Option<bool> {
    match target {
        Target::Place(p) => Some(truth.place == Some(*p)),
        Target::Floor(f) => Some(truth.floor == Some(*f)),
        Target::Area(a) => Some(truth.area == Some(*a)),
        Target::Unsure => None,
    }
}

/// Replay one clip through a fresh filter.
pub fn replay_clip(clip: &ClipScores, options: &DecisionOptions) -> SequenceCounts {
    let mut counts = SequenceCounts {
        clips: 1,
        frames: clip.frames.len(),
        ..SequenceCounts::default()
    };
    let Ok(spec) = options.validate() else {
        return counts;
    };
    let mut filter = DecisionFilter::new(&spec, (*clip.hierarchy).clone());
    let mut last: Option<Target> = None;
    let (mut got_any, mut got_place) = (false, false);
    for (t, f) in &clip.frames {
        let t = *t;
        let ev = f.as_deref().map_or(Evidence::Unusable, Evidence::Scores);
        let d = filter.update(t, ev);
        if let Some(a) = d.announce {
            if counts.tally(&a, &clip.truth) {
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
            counts.cover(l, &clip.truth);
        }
    }
    counts
}

/// Replay every clip with the same options, per kind of walk.
pub fn replay_all(clips: &[ClipScores], options: &DecisionOptions) -> Rows {
    let mut rows = Rows::default();
    for c in clips {
        rows.add(c.kind, &replay_clip(c, options));
    }
    rows
}

/// The calibration grid around `base`: likelihood sharpness, the posterior
/// bars of places and floors and of kinds of area, stability, dwell, when
/// "not sure" is said, and the evidence margin gates of the place and floor
/// levels and of the kind-of-area level. `lone_kind_margin` stays the
/// base's: the open set needs it at 0 (a grid with 2.0 beside it never
/// chose 2.0 and named floor 10's classroom on floor 4).
pub fn grid(base: &DecisionOptions) -> Vec<DecisionOptions> {
    let mut out = Vec::new();
    for sharpness in [20.0, 40.0, 80.0] {
        for announce_probability in [0.99, 0.999] {
            for area_announce_probability in [0.95, 0.99, 0.999] {
                for stable_seconds in [1.0, 2.0] {
                    for dwell_seconds in [30.0, 90.0] {
                        for unsure_after_seconds in [10.0, 40.0] {
                            for (min_margin, full_margin) in PLACE_GATES {
                                for (area_min_margin, area_full_margin) in AREA_GATES {
                                    out.push(DecisionOptions {
                                        sharpness,
                                        announce_probability,
                                        area_announce_probability,
                                        stable_seconds,
                                        dwell_seconds,
                                        unsure_after_seconds,
                                        min_margin,
                                        full_margin,
                                        area_min_margin,
                                        area_full_margin,
                                        ..base.clone()
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    out
}

/// The place and floor levels' margin gates the calibration tries: up to
/// the margins that only near-duplicate views of an enrolled route reach.
const PLACE_GATES: [(f64, f64); 4] = [(0.05, 0.2), (0.15, 0.3), (0.2, 0.4), (0.25, 0.4)];
/// The kind-of-area level's.
const AREA_GATES: [(f64, f64); 4] = [(0.05, 0.2), (0.1, 0.2), (0.1, 0.3), (0.15, 0.3)];

/// Per grid point, the counts of every clip (one replay per clip and point).
fn per_clip(clips: &[ClipScores], grid: &[DecisionOptions]) -> Vec<Vec<SequenceCounts>> {
    use rayon::prelude::*;
    grid.par_iter()
        .map(|o| clips.iter().map(|c| replay_clip(c, o)).collect())
        .collect()
}

/// Per grid point, the rows summed over clips.
fn grid_totals(clips: &[ClipScores], per: &[Vec<SequenceCounts>]) -> Vec<Rows> {
    per.iter()
        .map(|cs| {
            let mut rows = Rows::default();
            for (c, counts) in clips.iter().zip(cs) {
                rows.add(c.kind, counts);
            }
            rows
        })
        .collect()
}

/// Per grid point, each row's coverage spread over the clips, a clip held
/// out together ([`held_out_together`]) counting as one: the same clip of
/// four codebooks is one clip's worth of evidence, not four.
fn grid_spreads(
    clips: &[ClipScores],
    per: &[Vec<SequenceCounts>],
    groups: &[Vec<usize>],
) -> Vec<[Spread; 3]> {
    per.iter()
        .map(|cs| {
            let mut rows = [Spread::default(); 3];
            for group in groups {
                rows[Rows::slot(clips[group[0]].kind)].add(&group_spread(group, cs));
            }
            rows
        })
        .collect()
}

/// One group of clips' coverage, as one clip.
fn group_spread(group: &[usize], counts: &[SequenceCounts]) -> Spread {
    let (covered, frames) = group.iter().fold((0, 0), |(c, f), &i| {
        (c + counts[i].covered_any, f + counts[i].frames)
    });
    Spread::of(covered, frames)
}

/// A grid point with rows `rows` and their spreads, as [`select::choose`]
/// reads it: the worst row's precision, the mean coverage over rows (then
/// the exact places') and its standard error, how much it said.
fn candidate(rows: &Rows, spreads: &[Spread; 3]) -> Candidate {
    let present: Vec<usize> = rows.present().map(|(k, _)| Rows::slot(k)).collect();
    let m = present.len().max(1) as f64;
    let variance: f64 = present
        .iter()
        .map(|&r| spreads[r].standard_error().powi(2))
        .sum();
    Candidate {
        worst_precision: rows.worst_precision(),
        coverage: rows.mean_coverage(),
        tie_coverage: rows.mean_place_coverage(),
        standard_error: variance.sqrt() / m,
        said: select::said(rows),
    }
}

/// `total` without one clip's `part`, in its row. Delays are left out:
/// choosing a setting does not read them.
fn without(total: &Rows, kind: WalkKind, part: &SequenceCounts) -> Rows {
    let mut rows = Rows::default();
    for k in WalkKind::ALL {
        let t = total.get(k);
        rows.0[Rows::slot(k)] = if k == kind {
            SequenceCounts {
                clips: t.clips - part.clips,
                frames: t.frames - part.frames,
                place_announcements: t.place_announcements - part.place_announcements,
                group_announcements: t.group_announcements - part.group_announcements,
                unsure_announcements: t.unsure_announcements - part.unsure_announcements,
                right_places: t.right_places - part.right_places,
                right_groups: t.right_groups - part.right_groups,
                floor_announcements: t.floor_announcements - part.floor_announcements,
                right_floors: t.right_floors - part.right_floors,
                covered_place: t.covered_place - part.covered_place,
                covered_any: t.covered_any - part.covered_any,
                covered_floor: t.covered_floor - part.covered_floor,
                delays: Vec::new(),
                place_delays: Vec::new(),
            }
        } else {
            SequenceCounts {
                delays: Vec::new(),
                place_delays: Vec::new(),
                ..t.clone()
            }
        };
    }
    rows
}

/// What [`calibrate`] found.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// Nested leave-one-clip-out rows: each clip replayed with the setting
    /// calibrated on all the others (the held-out figures).
    pub nested: Rows,
    /// How often each setting was chosen in the nested loop.
    pub chosen: BTreeMap<String, usize>,
    /// The setting calibrated on all clips at once, with its rows (not held
    /// out; where the daemon's defaults come from).
    pub on_all: Option<(DecisionOptions, Rows)>,
}

/// Calibrate the grid around `base` so that the worst row reaches `target`
/// precision, nested leave-one-clip-out and on all clips. Counts add up
/// over clips, so every grid point is replayed once per clip; the others'
/// totals are differences and the all-clip choice reads the same totals.
pub fn calibrate(
    clips: &[ClipScores],
    base: &DecisionOptions,
    target: f64,
    rule: Rule,
) -> Calibration {
    let g = grid(base);
    let per = per_clip(clips, &g);
    let totals = grid_totals(clips, &per);
    let groups = held_out_together(clips);
    let spreads = grid_spreads(clips, &per, &groups);
    let mut nested = Rows::default();
    let mut chosen: BTreeMap<String, usize> = BTreeMap::new();
    for group in groups {
        let kind = clips[group[0]].kind;
        let others: Vec<Candidate> = totals
            .iter()
            .zip(&spreads)
            .zip(&per)
            .map(|((t, s), cs)| {
                let mut part = SequenceCounts::default();
                group.iter().for_each(|&i| part.merge(&cs[i]));
                let mut s = *s;
                s[Rows::slot(kind)] = s[Rows::slot(kind)].without(&group_spread(&group, cs));
                candidate(&without(t, kind, &part), &s)
            })
            .collect();
        let k = select::choose(&others, target, rule);
        let options = k.map_or_else(|| base.clone(), |k| g[k].clone());
        *chosen.entry(describe(&options)).or_default() += group.len();
        for &i in &group {
            nested.add(
                kind,
                &match k {
                    Some(k) => per[k][i].clone(),
                    None => replay_clip(&clips[i], &options),
                },
            );
        }
    }
    let all: Vec<Candidate> = totals
        .iter()
        .zip(&spreads)
        .map(|(t, s)| candidate(t, s))
        .collect();
    let on_all = select::choose(&all, target, rule).map(|k| (g[k].clone(), totals[k].clone()));
    Calibration {
        nested,
        chosen,
        on_all,
    }
}

/// The clips a nested calibration holds out at once: the walks of one clip
/// of one kind, together, so that no walk is calibrated on the same frames
/// walked from elsewhere: those [`started_into`] it (`name@S`), and the same
/// clip of every dump of a pooled calibration (`eval --pool-scores`; one
/// dump holds each clip once a kind).
fn held_out_together(clips: &[ClipScores]) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut of_clip: BTreeMap<(WalkKind, &str), usize> = BTreeMap::new();
    for (i, c) in clips.iter().enumerate() {
        let source = c.name.rsplit_once('@').map_or(c.name.as_str(), |(s, _)| s);
        let g = *of_clip.entry((c.kind, source)).or_insert_with(|| {
            groups.push(Vec::new());
            groups.len() - 1
        });
        groups[g].push(i);
    }
    groups
}

/// The calibrated parameters, as config keys.
pub fn describe(o: &DecisionOptions) -> String {
    format!(
        "sharpness={} announce_probability={} area_announce_probability={} stable_seconds={} dwell_seconds={} unsure_after_seconds={} min_margin={} full_margin={} area_min_margin={} area_full_margin={}",
        o.sharpness,
        o.announce_probability,
        o.area_announce_probability,
        o.stable_seconds,
        o.dwell_seconds,
        o.unsure_after_seconds,
        o.min_margin,
        o.full_margin,
        o.area_min_margin,
        o.area_full_margin
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const LABELS: [&str; 3] = ["f1__hall", "f1__lift", "f2__hall"];

    fn clip_of(kind: WalkKind, truth: u32, frames: Vec<Option<Vec<f32>>>) -> ClipScores {
        let labels: Vec<String> = LABELS.iter().map(|s| s.to_string()).collect();
        let hierarchy = Arc::new(Hierarchy::from_labels(&labels));
        let label = labels[truth as usize].clone();
        ClipScores {
            name: "c".into(),
            kind,
            truth: truth_in(&hierarchy, &labels, &label),
            label,
            hierarchy,
            frames: frames
                .into_iter()
                .enumerate()
                .map(|(i, f)| (i as f64, f))
                .collect(),
        }
    }

    fn clip(truth: u32, frames: Vec<Option<Vec<f32>>>) -> ClipScores {
        clip_of(WalkKind::SecondVisit, truth, frames)
    }

    #[test]
    fn a_clear_clip_is_announced_right_and_covered() {
        // f1's hall (one of two halls, so its lead tells the floor too).
        let c = clip(0, vec![Some(vec![0.9, 0.2, 0.2]); 10]);
        let n = replay_clip(&c, &DecisionOptions::default());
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
        // Truth f2's hall; f1's hall leads every frame.
        let c = clip(2, vec![Some(vec![0.9, 0.2, 0.2]); 10]);
        let n = replay_clip(&c, &DecisionOptions::default());
        assert_eq!((n.place_announcements, n.right_places), (1, 0));
        assert_eq!(n.covered_any, 0);
        assert!(n.delays.is_empty());
    }

    #[test]
    fn a_right_area_counts_at_the_any_level_only() {
        // Truth f2__hall; the two halls tie: the area "hall" is certain.
        let c = clip(2, vec![Some(vec![0.9, 0.2, 0.9]); 10]);
        let n = replay_clip(&c, &DecisionOptions::default());
        assert_eq!((n.group_announcements, n.right_groups), (1, 1));
        assert_eq!(n.covered_place, 0);
        assert!(n.covered_any > 0);
        assert_eq!(n.precision(), 1.0);
    }

    #[test]
    fn on_an_unenrolled_floor_a_place_is_wrong_and_the_kind_of_area_may_be_right() {
        // The site has f1's hall and lift; the walk is f2's hall.
        let site: Vec<String> = ["f1__hall", "f1__lift"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let hierarchy = Arc::new(Hierarchy::from_labels(&site));
        let truth = truth_in(&hierarchy, &site, "f2__hall");
        assert_eq!(
            truth,
            Truth {
                place: None,
                floor: None,
                area: Some(0)
            }
        );
        let walk = |frames: Vec<Option<Vec<f32>>>| ClipScores {
            name: "f2".into(),
            kind: WalkKind::OpenSet,
            label: "f2__hall".into(),
            truth,
            hierarchy: Arc::clone(&hierarchy),
            frames: frames
                .into_iter()
                .enumerate()
                .map(|(i, f)| (i as f64, f))
                .collect(),
        };
        let lax = DecisionOptions {
            lone_kind_margin: 2.0,
            ..DecisionOptions::default()
        };
        let n = replay_clip(&walk(vec![Some(vec![0.9, 0.2]); 10]), &lax);
        assert_eq!((n.place_announcements, n.right_places), (1, 0));
        assert_eq!(n.precision(), 0.0);
        // The shipped rule: f1's hall is the only hall, so only "a hall".
        let n = replay_clip(
            &walk(vec![Some(vec![0.9, 0.2]); 10]),
            &DecisionOptions::default(),
        );
        assert_eq!(
            (n.place_announcements, n.group_announcements, n.right_groups),
            (0, 1, 1)
        );
        let rows = replay_all(&[walk(vec![Some(vec![0.9, 0.2]); 10])], &lax);
        assert_eq!(rows.get(WalkKind::OpenSet).clips, 1);
        assert_eq!(rows.get(WalkKind::Route).clips, 0);
        assert_eq!(rows.worst_precision(), 0.0);
    }

    #[test]
    fn dumped_scores_replay_the_same() {
        let clips = vec![
            clip(
                1,
                vec![Some(vec![0.2, 0.9, 0.2]), None, Some(vec![0.3, 0.8, 0.1])],
            ),
            clip_of(WalkKind::Route, 2, vec![Some(vec![0.1, 0.2, 0.9]); 4]),
        ];
        let dir = tempfile::tempdir().unwrap();
        dump(dir.path(), "vlad+k8", 0, &clips).unwrap();
        let (name, back) = load_dump(&dir.path().join("vlad_k8.run0.json")).unwrap();
        assert_eq!(name, "vlad+k8");
        let o = DecisionOptions::default();
        assert_eq!(replay_all(&back, &o), replay_all(&clips, &o));
        assert_eq!(back[0].truth, clips[0].truth);
        std::fs::write(dir.path().join("bad.json"), "{\"clips\": 3}").unwrap();
        let err = load_dump(&dir.path().join("bad.json"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("bad.json") && err.contains("not a score file"),
            "{err}"
        );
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
        let c = calibrate(&clips, &DecisionOptions::default(), 0.95, Rule::Best);
        assert_eq!(c.nested.get(WalkKind::SecondVisit).clips, 6);
        assert!(c.nested.worst_precision() >= 0.95, "{:?}", c.nested);
        assert!(!c.chosen.is_empty());
    }

    #[test]
    fn a_wrong_place_is_not_bought_with_right_kinds_of_area() {
        let counts =
            |areas: usize, places: usize, right_places: usize, covered: usize| SequenceCounts {
                clips: 1,
                frames: 100,
                place_announcements: places,
                right_places,
                group_announcements: areas,
                right_groups: areas,
                covered_any: covered,
                ..SequenceCounts::default()
            };
        let rows = |open_set: SequenceCounts| {
            let mut r = Rows::default();
            r.add(WalkKind::SecondVisit, &counts(10, 0, 0, 30));
            r.add(WalkKind::OpenSet, &open_set);
            r
        };
        // 30 right kinds of area and one place named on a floor nobody
        // enrolled: 96.8 % of its announcements right, more coverage ...
        let eager = rows(counts(30, 1, 0, 60));
        assert!(eager.get(WalkKind::OpenSet).precision() > 0.95);
        // ... and a setting that names no place there.
        let careful = rows(counts(20, 0, 0, 40));
        assert_eq!(eager.worst_precision(), 0.0);
        let no_spread = [Spread::default(); 3];
        let c = [
            candidate(&eager, &no_spread),
            candidate(&careful, &no_spread),
        ];
        for rule in [Rule::Best, Rule::OneStandardError] {
            assert_eq!(select::choose(&c, 0.95, rule), Some(1));
        }
    }

    #[test]
    fn walks_started_into_a_clip_keep_its_frames_from_there() {
        let frames = vec![Some(vec![0.9, 0.1]), None, Some(vec![0.2, 0.8]), None, None];
        let c = clip(1, frames.clone());
        let started = started_into(std::slice::from_ref(&c), 2.0);
        // Frames at 0..4 s: a walk from 2 s (from 4 s, one frame: none).
        assert_eq!(started.len(), 1);
        assert_eq!(started[0].name, format!("{}@2", c.name));
        assert_eq!(
            started[0].frames,
            [(0.0, frames[2].clone()), (1.0, None), (2.0, None)]
        );
        assert_eq!((started[0].kind, started[0].truth), (c.kind, c.truth));
        assert!(started_into(std::slice::from_ref(&c), 4.0).is_empty());
        // The nested calibration holds out the walks into one clip together,
        // and with them the clip itself (as a pooled dump holds it), but not
        // the same clip of another kind.
        let d = ClipScores {
            name: "d".into(),
            ..c.clone()
        };
        let mut walks = started_into(&[c.clone(), d], 1.0);
        walks.push(c.clone());
        walks.push(ClipScores {
            kind: WalkKind::Route,
            ..c
        });
        assert_eq!(walks.len(), 8);
        assert_eq!(
            held_out_together(&walks),
            [vec![0, 1, 2, 6], vec![3, 4, 5], vec![7]]
        );
    }

    #[test]
    fn walks_matched_by_building_keep_to_one_that_leads_and_mask_the_others() {
        // f1 is one building, f2 another; frames clearly in f1 (a lead of
        // 0.7 over f2), then a frame where f2's place leads.
        let buildings = Buildings(
            [
                ("a".to_owned(), vec!["f1".to_owned()]),
                ("b".to_owned(), vec!["f2".to_owned()]),
            ]
            .into(),
        );
        let mut frames = vec![Some(vec![0.9, 0.3, 0.2]); 12];
        frames.insert(3, None);
        let c = clip(0, frames);
        let (walks, share) = searched_by_building(
            std::slice::from_ref(&c),
            &buildings,
            &DecisionOptions::default(),
        );
        // Three frames of the whole site, then f1 alone (the whole again
        // would be the 10th after).
        assert_eq!(
            share,
            BuildingShare {
                usable: 12,
                one_building: 9
            }
        );
        let f = &walks[0].frames;
        assert_eq!((f[3].0, &f[3].1), (3.0, &None));
        assert_eq!(f[2].1, Some(vec![0.9, 0.3, 0.2]));
        assert_eq!(f[4].1, Some(vec![0.9, 0.3, -1.0]));
        // A lead below the decision's full margin (0.4) is searched whole.
        let close = clip(0, vec![Some(vec![0.9, 0.3, 0.6]); 12]);
        let (walks, share) = searched_by_building(
            std::slice::from_ref(&close),
            &buildings,
            &DecisionOptions::default(),
        );
        assert_eq!(share.one_building, 0);
        assert_eq!(walks[0].frames, close.frames);
    }

    /// The slow reference: calibrate `grid` on `clips` from scratch.
    fn choose(
        clips: &[ClipScores],
        grid: &[DecisionOptions],
        target: f64,
        rule: Rule,
    ) -> Option<DecisionOptions> {
        let per = per_clip(clips, grid);
        let totals = grid_totals(clips, &per);
        let candidates: Vec<Candidate> = totals
            .iter()
            .zip(&grid_spreads(clips, &per, &held_out_together(clips)))
            .map(|(t, s)| candidate(t, s))
            .collect();
        select::choose(&candidates, target, rule).map(|i| grid[i].clone())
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
            // Both kinds of walk, so the worst row decides.
            let kind = if k % 2 == 0 {
                WalkKind::SecondVisit
            } else {
                WalkKind::Route
            };
            clips.push(ClipScores {
                name: format!("c{k}"),
                ..clip_of(kind, truth, frames)
            });
        }
        let base = DecisionOptions::default();
        let g = grid(&base);
        for rule in [Rule::Best, Rule::OneStandardError] {
            let calibration = calibrate(&clips, &base, 0.9, rule);
            let mut slow = Rows::default();
            for i in 0..clips.len() {
                let others: Vec<ClipScores> = (0..clips.len())
                    .filter(|&j| j != i)
                    .map(|j| clips[j].clone())
                    .collect();
                let o = choose(&others, &g, 0.9, rule).unwrap();
                slow.add(clips[i].kind, &replay_clip(&clips[i], &o));
            }
            let sorted = |mut rows: Rows| {
                for c in &mut rows.0 {
                    c.delays.sort_by(f64::total_cmp);
                    c.place_delays.sort_by(f64::total_cmp);
                }
                rows
            };
            let named: usize = slow
                .0
                .iter()
                .map(|c| c.place_announcements + c.group_announcements)
                .sum();
            assert!(named > 0, "{slow:?}");
            assert_eq!(sorted(calibration.nested), sorted(slow));
            // And the all-clip choice is what calibrating on every clip gives.
            let o = choose(&clips, &g, 0.9, rule).unwrap();
            let all = replay_all(&clips, &o);
            let (on_all, counts) = calibration.on_all.unwrap();
            assert_eq!(on_all, o);
            assert_eq!(counts, all);
        }
    }
}
