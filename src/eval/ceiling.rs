//! The ceiling of a row: the most a decision could say from these scores.
//!
//! The decision filter is causal and earns each announcement frame by
//! frame. To tell whether a row falls short because of the decision or
//! because of the scores beneath it, this asks a clairvoyant instead. For
//! each walk and level (place, floor, kind of area) it takes the class that
//! the walk's usable frames most often rank first (the walk's *majority*),
//! and says it from the walk's first frame. It speaks on the walks that a
//! whole-walk statistic ranks highest, taking as many as keep the target
//! precision. There are two statistics: the share of usable frames that
//! rank the majority first (*agreement*), and the mean margin of a frame's
//! best class over its runner-up at that level. Ties, of the majority or
//! of the ranking, go to the right walks: the ceiling is optimistic.
//!
//! A causal decision sees only the frames so far and speaks later. So a
//! decision that says one class per walk, trusting the walks that agree or
//! lead the most, covers no more than this. A row whose ceiling is under a
//! coverage target therefore cannot reach it by tuning such a decision: it
//! needs scores that rank better. This bounds decisions of that kind, not
//! every conceivable one.

use super::protocol::WalkKind;
use super::sequence::ClipScores;
use crate::recognizer::filter::{best_index, margin};

/// A level of the place hierarchy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Level {
    Place,
    Floor,
    Area,
}

impl Level {
    pub const ALL: [Level; 3] = [Level::Place, Level::Floor, Level::Area];

    pub fn name(self) -> &'static str {
        match self {
            Level::Place => "place",
            Level::Floor => "floor",
            Level::Area => "kind of area",
        }
    }
}

/// One row's ceiling at one level.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LevelCeiling {
    pub kind: WalkKind,
    pub level: Level,
    pub walks: usize,
    /// Walks whose majority is right.
    pub right_walks: usize,
    /// The share of the row's frames in those walks: what a clairvoyant
    /// that says every right majority and no wrong one would cover.
    pub every_right: f64,
    /// The most coverage at the target precision, walks ranked by
    /// agreement, and by mean margin.
    pub by_agreement: f64,
    pub by_margin: f64,
}

/// What one walk offers at one level.
struct WalkSummary {
    right: bool,
    frames: usize,
    agreement: f64,
    mean_margin: f64,
}

/// Every row's ceiling at every level, for the target `precision`.
pub fn ceilings(clips: &[ClipScores], precision: f64) -> Vec<LevelCeiling> {
    let mut out = Vec::new();
    for kind in WalkKind::ALL {
        let walks: Vec<&ClipScores> = clips.iter().filter(|c| c.kind == kind).collect();
        if walks.is_empty() {
            continue;
        }
        for level in Level::ALL {
            let mut summaries: Vec<WalkSummary> =
                walks.iter().filter_map(|c| summarise(c, level)).collect();
            let frames: usize = walks.iter().map(|c| c.frames.len()).sum();
            let share = |n: usize| n as f64 / frames.max(1) as f64;
            let every_right = share(summaries.iter().filter(|s| s.right).map(|s| s.frames).sum());
            // Ties go to the right walks first: a ceiling is optimistic.
            summaries
                .sort_by(|a, b| (b.agreement.total_cmp(&a.agreement)).then(b.right.cmp(&a.right)));
            let by_agreement = share(best_prefix(&summaries, precision));
            summaries.sort_by(|a, b| {
                (b.mean_margin.total_cmp(&a.mean_margin)).then(b.right.cmp(&a.right))
            });
            let by_margin = share(best_prefix(&summaries, precision));
            out.push(LevelCeiling {
                kind,
                level,
                walks: walks.len(),
                right_walks: summaries.iter().filter(|s| s.right).count(),
                every_right,
                by_agreement,
                by_margin,
            });
        }
    }
    out
}

/// The most frames covered by a prefix of `ranked` whose walks are right
/// in at least `precision` of the prefix.
fn best_prefix(ranked: &[WalkSummary], precision: f64) -> usize {
    let (mut said, mut right, mut covered, mut best) = (0usize, 0usize, 0usize, 0usize);
    for s in ranked {
        said += 1;
        if s.right {
            right += 1;
            covered += s.frames;
        }
        if right as f64 >= precision * said as f64 {
            best = best.max(covered);
        }
    }
    best
}

/// The walk's majority at `level`, whether it is right, and the two
/// statistics; None without a usable frame.
fn summarise(clip: &ClipScores, level: Level) -> Option<WalkSummary> {
    let h = &clip.hierarchy;
    let (classes, truth) = match level {
        Level::Place => (h.of_place.len(), clip.truth.place),
        Level::Floor => (h.floors.len(), clip.truth.floor),
        Level::Area => (h.areas.len(), clip.truth.area),
    };
    // Each place's class at this level, once per walk, not per frame.
    let class_of: Vec<usize> = h
        .of_place
        .iter()
        .enumerate()
        .map(|(place, &(floor, area))| match level {
            Level::Place => place,
            Level::Floor => floor as usize,
            Level::Area => area as usize,
        })
        .collect();
    let mut votes = vec![0usize; classes.max(1)];
    let mut scores = vec![f32::NEG_INFINITY; classes.max(1)];
    let (mut usable, mut margins) = (0usize, 0.0f64);
    for scored in clip.frames.iter().filter_map(|(_, f)| f.as_deref()) {
        scores.iter_mut().for_each(|s| *s = f32::NEG_INFINITY);
        for (&class, &s) in class_of.iter().zip(scored) {
            scores[class] = scores[class].max(s);
        }
        votes[best_index(&scores)] += 1;
        margins += margin(&scores);
        usable += 1;
    }
    if usable == 0 {
        return None;
    }
    let count = votes.iter().copied().max().unwrap_or(0);
    // A tie for the majority goes to the truth, as ties of the ranking do.
    let truth_votes = truth.and_then(|t| votes.get(t as usize)).copied();
    Some(WalkSummary {
        right: truth_votes == Some(count),
        frames: clip.frames.len(),
        agreement: count as f64 / usable as f64,
        mean_margin: margins / usable as f64,
    })
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::eval::sequence::truth_in;
    use crate::recognizer::filter::Hierarchy;

    /// A walk of `label` in a site of two floors' hallways and a floor 1
    /// lobby, one frame per score row (place order as below).
    fn walk(kind: WalkKind, label: &str, rows: &[[f32; 3]]) -> ClipScores {
        let places: Vec<String> = ["f1__hallway", "f2__hallway", "f1__lobby"]
            .map(str::to_owned)
            .to_vec();
        let hierarchy = Hierarchy::from_labels(&places);
        ClipScores {
            name: label.to_owned(),
            kind,
            label: label.to_owned(),
            truth: truth_in(&hierarchy, &places, label),
            hierarchy: Arc::new(hierarchy),
            frames: rows
                .iter()
                .enumerate()
                .map(|(i, r)| (i as f64, Some(r.to_vec())))
                .collect(),
        }
    }

    fn row(c: &[LevelCeiling], kind: WalkKind, level: Level) -> &LevelCeiling {
        c.iter()
            .find(|r| r.kind == kind && r.level == level)
            .expect("row")
    }

    #[test]
    fn a_confident_wrong_walk_caps_what_the_right_ones_can_cover() {
        let second = WalkKind::SecondVisit;
        let clips = vec![
            // Right at every level, agreeing in every frame, by wide margins.
            walk(second, "f1__hallway", &[[0.9, 0.2, 0.1]; 4]),
            // Its floor wrong in three frames of four, as confidently.
            walk(
                second,
                "f1__hallway",
                &[
                    [0.25, 0.9, 0.1],
                    [0.25, 0.9, 0.1],
                    [0.25, 0.9, 0.1],
                    [0.9, 0.25, 0.1],
                ],
            ),
            // Its floor right, but weakly: two frames of three, narrow margins.
            walk(
                second,
                "f2__hallway",
                &[[0.5, 0.55, 0.1], [0.5, 0.55, 0.1], [0.52, 0.5, 0.1]],
            ),
        ];
        let c = ceilings(&clips, 0.95);
        let floor = row(&c, second, Level::Floor);
        assert_eq!((floor.walks, floor.right_walks), (3, 2));
        assert!((floor.every_right - 7.0 / 11.0).abs() < 1e-9);
        // Only the first walk can be said at 95 %: the wrong one ranks
        // above the weak right one, by either statistic.
        assert!((floor.by_agreement - 4.0 / 11.0).abs() < 1e-9);
        assert!((floor.by_margin - 4.0 / 11.0).abs() < 1e-9);
        // Both hallways are hallways: every walk's kind of area is right.
        let area = row(&c, second, Level::Area);
        assert_eq!(area.right_walks, 3);
        assert!((area.by_agreement - 1.0).abs() < 1e-9);
    }

    #[test]
    fn on_an_unenrolled_floor_no_place_or_floor_can_be_right() {
        let open = WalkKind::OpenSet;
        let clips = vec![walk(open, "f3__hallway", &[[0.9, 0.2, 0.1]; 3])];
        let c = ceilings(&clips, 0.95);
        for level in [Level::Place, Level::Floor] {
            let r = row(&c, open, level);
            assert_eq!((r.right_walks, r.by_agreement, r.by_margin), (0, 0.0, 0.0));
        }
        assert_eq!(row(&c, open, Level::Area).right_walks, 1);
        assert!(c.iter().all(|r| r.kind == open), "no rows for absent kinds");
    }

    #[test]
    fn ties_go_to_the_right_walks() {
        let second = WalkKind::SecondVisit;
        // The wrong walk comes first and ranks level with the right one.
        let clips = vec![
            walk(second, "f1__hallway", &[[0.2, 0.9, 0.1]; 2]),
            walk(second, "f2__hallway", &[[0.2, 0.9, 0.1]; 2]),
        ];
        let floor = ceilings(&clips, 0.95)
            .into_iter()
            .find(|r| r.level == Level::Floor)
            .expect("floor row");
        assert_eq!((floor.by_agreement, floor.by_margin), (0.5, 0.5));
        // A majority tied between the truth and another floor counts as right.
        let split = [[0.9, 0.2, 0.1], [0.2, 0.9, 0.1]];
        let clips = vec![walk(second, "f2__hallway", &split)];
        let floor = &ceilings(&clips, 0.95)[1];
        assert_eq!((floor.level, floor.right_walks), (Level::Floor, 1));
    }
}
