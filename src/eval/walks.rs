//! Walks of several floors in a row, with and without a (simulated)
//! barometer: the floor from the air (`eval --protocol sequence-all
//! --pressure-sim`).
//!
//! The benchmark has no pressure, so it is simulated from the truth
//! ([`crate::pressure::sim`]: floor heights 3.6 m a storey, BMP280 noise,
//! quantisation and relative accuracy, weather drift, temperature steps,
//! lift and stair rides). Each walk is three clips replayed through one
//! decision filter, with a ride between floors:
//!
//! 1. an enrolled route on some floor (vision can confirm that floor; one of
//!    the routes with at least seven frames, 30 s or more),
//! 2. a second visit on another floor,
//! 3. the next second visit (often a third floor).
//!
//! Every second-visit clip starts one walk, so each is walked once in the
//! middle and once at the end. A ride of more than two storeys takes the
//! lift, a shorter one the stairs. The site's floor heights are what an
//! enrolment with the same kind of sensor recorded: the true heights with a
//! per-floor error of [`ENROLLED_HEIGHT_SIGMA_M`].
//!
//! Each walk is replayed three ways, reported side by side: vision only, with
//! the barometer, and with the barometer dying after the first clip (from
//! then on the filter's beliefs are vision only's; the floor it said with
//! the barometer is withdrawn). Rows are per kind of clip, never pooled: the
//! route parts and the second-visit parts.

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::protocol::WalkKind;
use super::select::{self, Candidate, Rule, Spread};
use super::sequence::{ClipScores, Rows, SequenceCounts};
use crate::pressure::sim::{
    Ride, STOREY_M, SensorModel, Walk, floor_height_m, floor_level, simulate,
};
use crate::pressure::{PressureSample, height_between};
use crate::recognizer::filter::{DecisionFilter, DecisionOptions, Evidence, Hierarchy, Target};
use crate::recognizer::landmarks::Level;

/// Error of an enrolled floor height (m): one enrolment session's relative
/// accuracy, as the simulated sensor's ±0.12 hPa (±1 m) difference bound
/// implies for two readings a few minutes apart.
pub const ENROLLED_HEIGHT_SIGMA_M: f64 = 0.3;
/// Seconds the wearer takes between a clip's end and the ride, and after it.
const WALK_TO_RIDE_SECONDS: f64 = 10.0;
/// Frames a route clip needs to start a walk.
const MIN_ROUTE_FRAMES: usize = 7;
/// Storeys from which the lift is taken rather than the stairs.
const LIFT_FROM_STOREYS: i32 = 3;

/// How a walk is replayed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Barometer {
    /// Vision only.
    Absent,
    /// The simulated sensor throughout.
    Present,
    /// The sensor reports during the first clip, then fails for good.
    FailsAfterFirstClip,
}

impl Barometer {
    pub const ALL: [Barometer; 3] = [
        Barometer::Absent,
        Barometer::Present,
        Barometer::FailsAfterFirstClip,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Barometer::Absent => "vision only",
            Barometer::Present => "with barometer",
            Barometer::FailsAfterFirstClip => "barometer dies",
        }
    }
}

/// Per way of replaying, the rows (route parts, second-visit parts).
pub type WalkRows = BTreeMap<Barometer, Rows>;

/// Build the walks from the clips of routes and second visits (which share
/// one site): per second visit, (route, that visit, the next visit).
pub fn walks(clips: &[ClipScores]) -> Vec<[usize; 3]> {
    let of_kind =
        |k: WalkKind| -> Vec<usize> { (0..clips.len()).filter(|&i| clips[i].kind == k).collect() };
    let visits = of_kind(WalkKind::SecondVisit);
    // Routes long enough for vision to confirm their floor: the source
    // split's queries are every fifth frame, so most route clips hold only
    // two to five of them.
    let routes: Vec<usize> = of_kind(WalkKind::Route)
        .into_iter()
        .filter(|&i| clips[i].frames.len() >= MIN_ROUTE_FRAMES)
        .collect();
    let floor = |i: usize| Level::Floor.of(&clips[i].label).to_owned();
    let mut out = Vec::new();
    for (k, &visit) in visits.iter().enumerate() {
        // A route on another floor, spread over the routes deterministically.
        let start = (k * 37) % routes.len().max(1);
        let Some(&route) = (0..routes.len())
            .map(|j| &routes[(start + j) % routes.len()])
            .find(|&&r| floor(r) != floor(visit) && floor_level(&floor(r)).is_some())
        else {
            continue;
        };
        let next = visits[(k + 1) % visits.len()];
        out.push([route, visit, next]);
    }
    out
}

/// The floors' heights as an enrolment recorded them.
pub fn enrolled_heights(h: &Hierarchy, seed: u64) -> BTreeMap<String, f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, ENROLLED_HEIGHT_SIGMA_M).ok();
    h.floors
        .iter()
        .filter_map(|f| {
            let level = floor_level(f)?;
            let e = noise.map_or(0.0, |n| n.sample(&mut rng));
            Some((f.clone(), floor_height_m(level) + e))
        })
        .collect()
}

/// Where each clip of a walk starts on the walk's clock, and the pressure
/// track along it.
fn timeline(parts: &[&ClipScores; 3], seed: u64) -> ([f64; 3], Vec<PressureSample>) {
    let height =
        |c: &ClipScores| floor_height_m(floor_level(Level::Floor.of(&c.label)).unwrap_or(0));
    let duration = |c: &ClipScores| c.frames.last().map_or(0.0, |f| f.0) + 1.0;
    let mut walk = Walk::new(height(parts[0])).stay(duration(parts[0]) + WALK_TO_RIDE_SECONDS);
    let mut here = height(parts[0]);
    for part in &parts[1..] {
        let there = height(part);
        let storeys = ((there - here) / STOREY_M).round().abs() as i32;
        let ride = if storeys >= LIFT_FROM_STOREYS {
            Ride::lift()
        } else {
            Ride::stairs()
        };
        // One visit a clip: no ride when it is on the same floor.
        let seconds = WALK_TO_RIDE_SECONDS + duration(part) + WALK_TO_RIDE_SECONDS;
        walk = walk.visit(there, seconds, ride);
        here = there;
    }
    // The i-th stay holds the i-th clip; a later clip starts
    // WALK_TO_RIDE_SECONDS into its stay.
    let stays = walk.stays();
    let start = |i: usize| stays.get(i).map_or(0.0, |s| s.start + WALK_TO_RIDE_SECONDS);
    let starts = [0.0, start(1), start(2)];
    let samples = simulate(&walk, &SensorModel::default(), seed).samples;
    (starts, samples)
}

/// Replay one walk; the counts of each part, scored against its own truth.
pub fn replay_walk(
    parts: &[&ClipScores; 3],
    options: &DecisionOptions,
    heights: &BTreeMap<String, f64>,
    barometer: Barometer,
    seed: u64,
) -> [SequenceCounts; 3] {
    let mut counts: [SequenceCounts; 3] = Default::default();
    let Ok(spec) = options.validate() else {
        return counts;
    };
    let hierarchy = (*parts[0].hierarchy).clone().with_floor_heights(heights);
    let mut filter = DecisionFilter::new(&spec, hierarchy);
    let (starts, samples) = timeline(parts, seed);
    let reference = samples.first().map_or(0.0, |s| s.hpa);
    let mut next_sample = 0;
    let mut last: Option<Target> = None;
    for (k, part) in parts.iter().enumerate() {
        let c = &mut counts[k];
        c.clips = 1;
        c.frames = part.frames.len();
        if barometer == Barometer::FailsAfterFirstClip && k == 1 {
            filter.lose_height();
        }
        let mut got_any = false;
        for (t, scores) in &part.frames {
            let t = starts[k] + t;
            let sensor_on = match barometer {
                Barometer::Absent => false,
                Barometer::Present => true,
                Barometer::FailsAfterFirstClip => k == 0,
            };
            while next_sample < samples.len() && samples[next_sample].t <= t {
                if sensor_on {
                    let s = samples[next_sample];
                    filter.observe_height(s.t, height_between(reference, s.hpa));
                }
                next_sample += 1;
            }
            let ev = scores
                .as_deref()
                .map_or(Evidence::Unusable, Evidence::Scores);
            if let Some(a) = filter.update(t, ev).announce {
                if c.tally(&a, &part.truth) && !got_any {
                    c.delays.push(t - starts[k]);
                    got_any = true;
                }
                last = Some(a);
            }
            // What the wearer last heard, judged against where they are now.
            if let Some(l) = &last {
                c.cover(l, &part.truth);
            }
        }
    }
    counts
}

/// Replay every walk every way; rows per kind of clip.
pub fn replay_all(clips: &[ClipScores], options: &DecisionOptions, seed: u64) -> WalkRows {
    let mut out = WalkRows::new();
    let walks = walks(clips);
    let Some(first) = walks.first() else {
        return out;
    };
    let heights = enrolled_heights(&clips[first[0]].hierarchy, seed);

    for way in Barometer::ALL {
        let rows = out.entry(way).or_default();
        for (w, parts) in walks.iter().enumerate() {
            let parts = [&clips[parts[0]], &clips[parts[1]], &clips[parts[2]]];
            let counts = replay_walk(&parts, options, &heights, way, seed.wrapping_add(w as u64));
            for (part, c) in parts.iter().zip(&counts) {
                rows.add(part.kind, c);
            }
        }
    }
    out
}

/// The floor level's settings while a barometer is followed that
/// [`calibrate`] tries: gate, per-frame cap, level budget and bar.
pub fn height_grid(base: &DecisionOptions) -> Vec<DecisionOptions> {
    let mut out = Vec::new();
    for (height_min_margin, height_full_margin) in [(0.05, 0.2), (0.1, 0.2), (0.15, 0.3)] {
        for height_max_frame_evidence in [2.0, 4.0, 8.0] {
            // 0.999999: as good as no budget.
            for height_level_probability in [0.94, 0.97, 0.999_999] {
                for height_announce_probability in [0.9, 0.95] {
                    // (0, 0): every level counts, however its frames vote.
                    for (height_agreement_min, height_agreement_full) in
                        [(0.0, 0.0), (0.3, 0.6), (0.4, 0.7), (0.5, 0.8), (0.7, 0.7)]
                    {
                        out.push(DecisionOptions {
                            height_min_margin,
                            height_full_margin,
                            height_max_frame_evidence,
                            height_level_probability,
                            height_announce_probability,
                            height_agreement_min,
                            height_agreement_full,
                            ..base.clone()
                        });
                    }
                }
            }
        }
    }
    out
}

/// The calibrated floor-level parameters, as config keys.
pub fn describe_height(o: &DecisionOptions) -> String {
    format!(
        "height_min_margin={} height_full_margin={} height_max_frame_evidence={} height_level_probability={} height_announce_probability={} height_agreement_min={} height_agreement_full={}",
        o.height_min_margin,
        o.height_full_margin,
        o.height_max_frame_evidence,
        o.height_level_probability,
        o.height_announce_probability,
        o.height_agreement_min,
        o.height_agreement_full
    )
}

/// What [`calibrate`] found.
#[derive(Debug, Clone, Default)]
pub struct WalkCalibration {
    /// Each walk replayed with the barometer, with the setting chosen on the
    /// walks that share no clip with it (held out).
    pub nested: Rows,
    /// `nested` of each dump (codebook) alone, in the order given.
    pub of_dump: Vec<Rows>,
    /// How often each setting was chosen.
    pub chosen: BTreeMap<String, usize>,
}

/// Nested leave-one-walk-out calibration of [`height_grid`] around `base`,
/// walks with the barometer: for each walk, the setting under which the
/// worst row (route parts, second-visit parts) of the walks sharing no
/// clip with it names floors and places right in `target` of their
/// announcements, with the most second-visit frames covered by the right
/// floor as `rule` reads it ([`select`]: the one-standard-error rule takes
/// the setting naming fewest floors within a standard error of the most,
/// the same walk of every dump counting as one walk); then that walk
/// replayed with it.
pub fn calibrate(
    clips: &[ClipScores],
    base: &DecisionOptions,
    target: f64,
    rule: Rule,
    seed: u64,
) -> WalkCalibration {
    calibrate_pooled(&[clips], base, target, rule, seed)
}

/// [`calibrate`] over the walks of several dumps at once (one codebook
/// each, `eval --pool-scores`): each dump's walks are built and simulated as
/// alone (the same walk of every dump rides the same track), and a walk is
/// held out with every walk that shares a clip with it, by name, in any dump.
/// A setting qualifies when the worst row of each dump alone keeps `target`,
/// as the shipped defaults must; coverage is the pool's.
pub fn calibrate_pooled(
    runs: &[&[ClipScores]],
    base: &DecisionOptions,
    target: f64,
    rule: Rule,
    seed: u64,
) -> WalkCalibration {
    use rayon::prelude::*;
    let mut out = WalkCalibration {
        of_dump: vec![Rows::default(); runs.len()],
        ..WalkCalibration::default()
    };
    // (dump, walk within it, its clips)
    let walks: Vec<(usize, usize, [usize; 3])> = runs
        .iter()
        .enumerate()
        .flat_map(|(r, clips)| {
            walks(clips)
                .into_iter()
                .enumerate()
                .map(move |(w, parts)| (r, w, parts))
        })
        .collect();
    let Some(&(r0, _, first)) = walks.first() else {
        return out;
    };
    let heights = enrolled_heights(&runs[r0][first[0]].hierarchy, seed);
    let grid = height_grid(base);
    let parts_of = |&(r, _, w): &(usize, usize, [usize; 3])| {
        let clips = runs[r];
        [&clips[w[0]], &clips[w[1]], &clips[w[2]]]
    };
    // The same clip in every dump: its kind and name.
    fn clip_id(c: &ClipScores) -> (WalkKind, &str) {
        (c.kind, c.name.as_str())
    }
    let shares_a_clip = |a: &(usize, usize, [usize; 3]), b: &(usize, usize, [usize; 3])| {
        let (a, b) = (parts_of(a), parts_of(b));
        a.iter().any(|x| b.iter().any(|y| clip_id(x) == clip_id(y)))
    };
    let per: Vec<Vec<[SequenceCounts; 3]>> = grid
        .par_iter()
        .map(|o| {
            walks
                .iter()
                .map(|walk| {
                    replay_walk(
                        &parts_of(walk),
                        o,
                        &heights,
                        Barometer::Present,
                        seed.wrapping_add(walk.1 as u64),
                    )
                })
                .collect()
        })
        .collect();
    // Each walk's first twin: the walk of the first dump with the same clips.
    let same_walk: Vec<usize> = (0..walks.len())
        .map(|v| {
            let names = |x| parts_of(x).map(clip_id);
            (0..=v)
                .find(|&u| names(&walks[u]) == names(&walks[v]))
                .unwrap_or(v)
        })
        .collect();
    for (w, walk) in walks.iter().enumerate() {
        let others: Vec<usize> = (0..walks.len())
            .filter(|&v| !shares_a_clip(&walks[v], walk))
            .collect();
        // One pass over the other walks per grid point: each dump's rows
        // (their pool is what is covered), and the second-visit parts' floor
        // coverage per walk (the same walk of every dump as one) for its spread.
        let candidates: Vec<Candidate> = per
            .iter()
            .map(|counts| {
                let mut of_dump = vec![Rows::default(); runs.len()];
                let mut of_walk = vec![(0, 0); walks.len()];
                for &v in &others {
                    for (part, c) in parts_of(&walks[v]).iter().zip(&counts[v]) {
                        of_dump[walks[v].0].add(part.kind, c);
                        if part.kind == WalkKind::SecondVisit {
                            let (covered, frames) = &mut of_walk[same_walk[v]];
                            *covered += c.covered_floor;
                            *frames += c.frames;
                        }
                    }
                }
                let mut spread = Spread::default();
                for &(covered, frames) in of_walk.iter().filter(|w| w.1 > 0) {
                    spread.add(&Spread::of(covered, frames));
                }
                let rows = pooled(&of_dump);
                Candidate {
                    worst_precision: worst_of_any_dump(&of_dump),
                    coverage: rows.get(WalkKind::SecondVisit).floor_coverage(),
                    tie_coverage: 0.0,
                    standard_error: spread.standard_error(),
                    said: select::said(&rows),
                }
            })
            .collect();
        let g = select::choose(&candidates, target, rule).unwrap_or(0);
        *out.chosen.entry(describe_height(&grid[g])).or_default() += 1;
        for (part, c) in parts_of(walk).iter().zip(&per[g][w]) {
            out.of_dump[walk.0].add(part.kind, c);
        }
    }
    out.nested = pooled(&out.of_dump);
    out
}

/// The rows of every dump together.
fn pooled(of_dump: &[Rows]) -> Rows {
    let mut rows = Rows::default();
    of_dump.iter().for_each(|r| rows.merge(r));
    rows
}

/// The lowest precision of floors and places named, over every row of every
/// dump alone: the shipped defaults must keep the target on each codebook,
/// and a pool of four hides one that names wrong floors (README, "Every
/// codebook on its own").
fn worst_of_any_dump(of_dump: &[Rows]) -> f64 {
    of_dump
        .iter()
        .flat_map(|r| r.present().map(|(_, c)| c.floor_precision()))
        .fold(1.0, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::sequence::Truth;
    use std::sync::Arc;

    const LABELS: [&str; 6] = [
        "floor1__hall",
        "floor1__lift",
        "floor4__hall",
        "floor4__lift",
        "floor8__hall",
        "floor8__lift",
    ];

    /// A clip on `label` whose frames score `scores` each.
    fn clip(kind: WalkKind, label: &str, frames: usize, scores: [f32; 6]) -> ClipScores {
        let labels: Vec<String> = LABELS.iter().map(|s| s.to_string()).collect();
        let hierarchy = Arc::new(Hierarchy::from_labels(&labels));
        let place = LABELS.iter().position(|l| *l == label).map(|p| p as u32);
        let (floor, area) = label.split_once("__").unwrap();
        ClipScores {
            name: label.into(),
            kind,
            label: label.into(),
            truth: Truth {
                place,
                floor: hierarchy
                    .floors
                    .iter()
                    .position(|f| f == floor)
                    .map(|f| f as u32),
                area: hierarchy
                    .areas
                    .iter()
                    .position(|a| a == area)
                    .map(|a| a as u32),
            },
            hierarchy,
            frames: (0..frames)
                .map(|i| (i as f64, Some(scores.to_vec())))
                .collect(),
        }
    }

    #[test]
    fn the_barometer_carries_the_route_s_floor_to_second_visits_and_a_dead_one_does_not() {
        // The route tells floor 1's hall clearly; the second visits (floor 4,
        // then floor 8) only tell "a hall": every floor's hall alike.
        let route = clip(
            WalkKind::Route,
            "floor1__hall",
            12,
            [0.9, 0.3, 0.3, 0.3, 0.3, 0.3],
        );
        let alike = [0.7, 0.3, 0.7, 0.3, 0.7, 0.3];
        let visits = [
            clip(WalkKind::SecondVisit, "floor4__hall", 30, alike),
            clip(WalkKind::SecondVisit, "floor8__hall", 30, alike),
        ];
        let parts = [&route, &visits[0], &visits[1]];
        let heights = enrolled_heights(&route.hierarchy, 1);
        let o = DecisionOptions::default();
        let with = replay_walk(&parts, &o, &heights, Barometer::Present, 3);
        let without = replay_walk(&parts, &o, &heights, Barometer::Absent, 3);
        let dies = replay_walk(&parts, &o, &heights, Barometer::FailsAfterFirstClip, 3);
        for k in 1..3 {
            assert!(with[k].right_floors >= 1, "part {k}: {:?}", with[k]);
            assert_eq!(with[k].floor_announcements, with[k].right_floors);
            assert!(with[k].floor_coverage() > 0.5, "part {k}: {:?}", with[k]);
            assert_eq!(
                without[k].floor_announcements, 0,
                "part {k}: {:?}",
                without[k]
            );
            // A sensor dead from the second clip on is vision only there.
            assert_eq!(dies[k].floor_announcements, 0, "part {k}: {:?}", dies[k]);
        }
    }

    #[test]
    fn a_dump_pooled_with_itself_calibrates_each_walk_as_it_did_alone() {
        // Each walk of the pool is held out with its twin of the other dump
        // (they share every clip by name), and the walks left count twice,
        // so every choice, and so every held-out row, is the single dump's.
        let clear = |hall: usize| {
            let mut s = [0.3; 6];
            s[hall] = 0.9;
            s
        };
        let alike = [0.7, 0.3, 0.7, 0.3, 0.7, 0.3];
        let clips = vec![
            clip(WalkKind::Route, "floor1__hall", 12, clear(0)),
            clip(WalkKind::Route, "floor4__hall", 12, clear(2)),
            clip(WalkKind::SecondVisit, "floor4__hall", 20, alike),
            clip(WalkKind::SecondVisit, "floor8__hall", 20, clear(4)),
            clip(WalkKind::SecondVisit, "floor1__lift", 20, alike),
            clip(WalkKind::SecondVisit, "floor8__lift", 20, clear(4)),
        ];
        let o = DecisionOptions::default();
        for rule in [Rule::Best, Rule::OneStandardError] {
            let alone = calibrate(&clips, &o, 0.95, rule, 5);
            let pooled = calibrate_pooled(&[&clips, &clips], &o, 0.95, rule, 5);
            let mut twice = alone.nested.clone();
            twice.merge(&alone.nested);
            assert_eq!(pooled.nested, twice);
            let doubled: BTreeMap<String, usize> = alone
                .chosen
                .iter()
                .map(|(k, v)| (k.clone(), 2 * v))
                .collect();
            assert_eq!(pooled.chosen, doubled);
            assert_eq!(alone.chosen.values().sum::<usize>(), walks(&clips).len());
            // Not an empty case: the barometer named floors.
            let named: usize = alone.nested.0.iter().map(|c| c.floor_announcements).sum();
            assert!(named > 0, "{:?}", alone.nested);
        }
    }

    #[test]
    fn a_codebook_naming_wrong_floors_is_not_hidden_by_the_pool() {
        let visits = |named, right| {
            let mut r = Rows::default();
            let c = SequenceCounts {
                clips: 1,
                floor_announcements: named,
                right_floors: right,
                ..SequenceCounts::default()
            };
            r.add(WalkKind::SecondVisit, &c);
            r
        };
        // 19 of 20 pooled would pass 95 %; the second codebook alone is 90 %.
        let worst = worst_of_any_dump(&[visits(10, 10), visits(10, 9)]);
        assert!((worst - 0.9).abs() < 1e-12, "{worst}");
        assert_eq!(worst_of_any_dump(&[visits(10, 10)]), 1.0);
        assert_eq!(worst_of_any_dump(&[]), 1.0);
    }

    #[test]
    fn every_second_visit_starts_one_walk_after_a_long_route_on_another_floor() {
        let mut clips = vec![
            clip(WalkKind::Route, "floor1__hall", 3, [0.0; 6]),
            clip(WalkKind::Route, "floor1__lift", MIN_ROUTE_FRAMES, [0.0; 6]),
            clip(WalkKind::Route, "floor4__lift", MIN_ROUTE_FRAMES, [0.0; 6]),
        ];
        clips.push(clip(WalkKind::SecondVisit, "floor4__hall", 5, [0.0; 6]));
        clips.push(clip(WalkKind::SecondVisit, "floor8__hall", 5, [0.0; 6]));
        let w = walks(&clips);
        assert_eq!(w.len(), 2);
        for [route, visit, next] in &w {
            assert!(clips[*route].frames.len() >= MIN_ROUTE_FRAMES);
            assert_ne!(
                Level::Floor.of(&clips[*route].label),
                Level::Floor.of(&clips[*visit].label)
            );
            assert_ne!(visit, next);
        }
    }
}
