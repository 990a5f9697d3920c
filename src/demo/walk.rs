//! The walk script, where the camera points: enrolment offsets evenly
//! spaced along each wall, and the wearer's walk panning through the route,
//! kept away from the enrolment offsets, with the covered frames in the
//! middle visit.

use super::random::{stream, uniform};
use super::spec::BuildingSpec;
use super::{MIN_WALK_GAP, PANORAMA_WIDTH, VIEW_MARGIN, VIEW_WIDTH};

/// Lowest and highest left edge of a view.
fn offset_range() -> (f32, f32) {
    (
        VIEW_MARGIN,
        (PANORAMA_WIDTH - VIEW_WIDTH) as f32 - VIEW_MARGIN,
    )
}

/// `n` offsets evenly spaced from one end of the wall to the other (one in
/// the middle if `n` is 1).
pub(super) fn enrolment_offsets(n: usize) -> Vec<f32> {
    let (lo, hi) = offset_range();
    if n <= 1 {
        return vec![(lo + hi) / 2.0];
    }
    (0..n)
        .map(|i| lo + (hi - lo) * i as f32 / (n - 1) as f32)
        .collect()
}

/// One planned walk frame: where, and at which offset (`None`: covered).
pub(super) struct WalkStep {
    pub(super) place: String,
    /// Index of the place in the spec's rooms.
    pub(super) room: usize,
    pub(super) offset: Option<f32>,
}

/// The walk: each visit pans along the room's wall (alternating direction,
/// as the walker turns), offsets pushed away from the enrolment offsets; the
/// covered frames come in the middle of the middle visit.
pub(super) fn walk_plan(spec: &BuildingSpec, enrol: &[f32]) -> Vec<WalkStep> {
    let (lo, hi) = offset_range();
    let n = spec.walk_frames_per_room;
    let gap = walk_gap(enrol);
    let mut rng = stream(spec.seed, &["walk-plan"]);
    let covered_visit = spec.route.len() / 2;
    let mut plan = Vec::new();
    for (visit, place) in spec.route.iter().enumerate() {
        // The spec is validated: every route label is a room.
        let room = spec
            .rooms
            .iter()
            .position(|r| &r.label == place)
            .unwrap_or(0);
        for j in 0..n {
            if visit == covered_visit && j == n / 2 {
                plan.extend((0..spec.covered_frames).map(|_| WalkStep {
                    place: place.clone(),
                    room,
                    offset: None,
                }));
            }
            let along = if visit % 2 == 0 { j } else { n - 1 - j };
            let step = (hi - lo) / n as f32;
            let base = lo + (along as f32 + 0.5) * step + uniform(&mut rng, (-0.2, 0.2)) * step;
            plan.push(WalkStep {
                place: place.clone(),
                room,
                offset: Some(away_from(base.clamp(lo, hi), enrol, gap, (lo, hi))),
            });
        }
    }
    plan
}

/// The gap walk offsets keep from enrolment offsets: [`MIN_WALK_GAP`], or
/// just under half the enrolment spacing when views are denser than that.
fn walk_gap(enrol: &[f32]) -> f32 {
    let spacing = enrol
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f32::INFINITY, f32::min);
    MIN_WALK_GAP.min(spacing / 2.0 - 1.0).max(0.0)
}

/// Move `x` to at least `gap` from every offset in `enrol` (sorted, spaced
/// more than `2 gap` apart), staying within `range`.
fn away_from(x: f32, enrol: &[f32], gap: f32, (lo, hi): (f32, f32)) -> f32 {
    let Some(&e) = enrol
        .iter()
        .min_by(|a, b| (*a - x).abs().total_cmp(&(*b - x).abs()))
    else {
        return x;
    };
    if (x - e).abs() >= gap {
        return x;
    }
    let side = if x >= e { 1.0 } else { -1.0 };
    let moved = e + side * gap;
    if (lo..=hi).contains(&moved) {
        moved
    } else {
        e - side * gap
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enrolment_offsets_span_the_wall() {
        let (lo, hi) = offset_range();
        assert_eq!(enrolment_offsets(1), vec![(lo + hi) / 2.0]);
        let o = enrolment_offsets(8);
        assert_eq!(o.len(), 8);
        assert_eq!(o[0], lo);
        assert!((o[7] - hi).abs() < 1e-3);
    }

    #[test]
    fn walk_offsets_keep_away_from_enrolment_offsets() {
        for (views, frames) in [(1, 5), (3, 7), (8, 10), (8, 31), (40, 12)] {
            let spec = BuildingSpec {
                enroll_views_per_room: views,
                walk_frames_per_room: frames,
                ..BuildingSpec::default()
            };
            let enrol = enrolment_offsets(views);
            let gap = walk_gap(&enrol);
            assert!(gap > 0.0);
            let (lo, hi) = offset_range();
            for step in walk_plan(&spec, &enrol) {
                let Some(o) = step.offset else { continue };
                assert!((lo..=hi).contains(&o), "{o}");
                let nearest = enrol.iter().map(|e| (e - o).abs()).fold(f32::MAX, f32::min);
                assert!(
                    nearest >= gap - 1e-3,
                    "{views} {frames}: {o} {nearest} < {gap}"
                );
            }
        }
    }

    #[test]
    fn covered_frames_sit_in_the_middle_visit() {
        let spec = BuildingSpec::default();
        let plan = walk_plan(&spec, &enrolment_offsets(spec.enroll_views_per_room));
        let covered: Vec<usize> = (0..plan.len())
            .filter(|&i| plan[i].offset.is_none())
            .collect();
        assert_eq!(covered.len(), spec.covered_frames);
        let middle = &spec.route[spec.route.len() / 2];
        assert!(covered.iter().all(|&i| &plan[i].place == middle));
        // Visible frames of the same visit come before and after them.
        assert_eq!(&plan[covered[0] - 1].place, middle);
        assert_eq!(&plan[covered[covered.len() - 1] + 1].place, middle);
    }
}
