//! The temporal decision: from per-frame correlation scores to what the
//! daemon says, and when.
//!
//! A blind user acts on what they hear, so a wrong room said with confidence
//! is the worst failure. The filter therefore
//!
//! 1. fuses evidence over frames with hidden Markov models (forward
//!    filtering) over places, over floors and over kinds of area (the first
//!    and last parts of a `floor10__hallway` label): between frames `dt`
//!    apart the user stays put with probability `exp(-dt / dwell)` and
//!    otherwise moves anywhere; a frame's likelihood of class `c` is
//!    `exp(w · sharpness · s_c)`, with `s_c` the best Pearson correlation of
//!    the frame with `c`'s landmarks;
//! 2. weighs each frame's evidence `w` by time (frames closer than
//!    `evidence_seconds` share one frame's worth) and, per level, by the
//!    margin between the best and second-best class: weak margins bring
//!    nothing, so many frames weakly agreeing on a wrong alike room never add
//!    up to a confident wrong announcement. A frame that is dark, covered or
//!    blurred brings no evidence; time still passes, so the belief fades back
//!    towards "anywhere";
//! 3. names a place only when its posterior has stayed at or above
//!    `announce_probability` for `stable_seconds`, and otherwise falls back
//!    to what is certain: the floor, else the kind of area. A repeat of the
//!    picture before ([`DecisionFilter::hold`]) is no observation at all,
//!    and holds nothing longer;
//! 4. speaks on change only, never twice within `min_interval_seconds`, and
//!    says it is unsure (if configured) when nothing has been certain for
//!    `unsure_after_seconds`, at most every `unsure_repeat_seconds`.
//!
//! Invariants: no I/O, no clock: the caller passes each frame's timestamp, so
//! tests control time exactly. Every posterior always sums to 1.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::options::InvalidValue;
use crate::recognizer::landmarks::Level;

// The defaults below are the calibration of `roomsense eval --protocol
// sequence-all --descriptor default` on ie-tower: the setting with the best
// mean coverage under which the *worst* kind of walk (enrolled routes,
// second visits, unenrolled floors; each a row, never pooled) keeps 95 %
// announcement precision, over all its announcements and over those naming
// a place or a floor. Held out (nested leave-one-clip-out), they give:
// routes 100 % precision, 42.6 % coverage; second visits 90.9 % (10 of 11
// right), 26.3 %; unenrolled floors 98.4 %, no place and no floor named. The
// previous defaults, calibrated on routes and second visits pooled, named
// 26 places on unenrolled floors (all wrong) and 2 wrong ones on second visits.

/// Expected time in one place before moving on: a room or a stretch of
/// hallway takes tens of seconds to a minute or two to walk through.
pub const DEFAULT_DWELL_SECONDS: f64 = 30.0;
/// Likelihood sharpness: a frame whose best place leads by a correlation of
/// 0.3 (and so passes the gate with a third of its weight) multiplies its odds by
/// exp(80 * 0.3 * 0.33) ~ 3000.
pub const DEFAULT_SHARPNESS: f64 = 80.0;
/// Frames closer than this are not independent evidence (a 15 fps camera
/// sees nearly the same picture 15 times a second): each frame's evidence is
/// weighted by `min(1, dt / evidence_seconds)`, so the belief gains the same
/// evidence per second at any frame rate. One second is the spacing of the
/// clips the decision was calibrated on.
pub const DEFAULT_EVIDENCE_SECONDS: f64 = 1.0;
/// A frame whose best place beats the runner-up by less than this brings no
/// place or floor evidence, and one beating it by `full_margin` or more
/// brings all of it (linear in between). Measured per frame (default
/// descriptor, ie-tower): on an enrolled route the place is right in 77 % of
/// frames with a margin of 0.05 or more, 98 % from 0.2; on a second visit it
/// is right in 9-16 % of frames *at every margin*, and on an unenrolled floor
/// 3.4 % of frames still lead by 0.2 or more. Only the margins that
/// near-duplicate views of an enrolled route reach may name a place.
pub const DEFAULT_MIN_MARGIN: f64 = 0.25;
pub const DEFAULT_FULL_MARGIN: f64 = 0.4;
/// The kind-of-area level's own gate: on a second visit the kind of area is
/// right in 77 % of frames, 90 % from a margin of 0.1, while the place and
/// the floor are not: the levels need their own gates.
pub const DEFAULT_AREA_MIN_MARGIN: f64 = 0.15;
pub const DEFAULT_AREA_FULL_MARGIN: f64 = 0.3;
/// The most one frame may move a belief: no class loses more than this many
/// nats against the frame's best. Vision alone needs no cap (the
/// calibration chose none: the dwell forgets quickly anyway); the floor
/// level of a filter that follows a barometer has its own,
/// [`DecisionOptions::height_max_frame_evidence`].
pub const DEFAULT_MAX_FRAME_EVIDENCE: f64 = 1000.0;
/// The floor level's gate and per-frame cap while a barometer is followed
/// (see [`DecisionOptions::height_min_margin`]). Looser than vision alone's
/// (0.25 / 0.4): a route's frames lead by 0.1-0.3 and are right in 89 % of
/// frames from 0.1, so its floor can be confirmed, and the level budget
/// below keeps a second visit's alike-floor frames from adding up.
pub const DEFAULT_HEIGHT_MIN_MARGIN: f64 = 0.05;
pub const DEFAULT_HEIGHT_FULL_MARGIN: f64 = 0.2;
/// 2 nats, not 8: chosen on the walks of four codebooks at once (`eval
/// --scores ... --pool-scores --pressure-sim`, the value the held-out
/// calibration chose most). With 8, chosen on codebook seed 0's walks alone,
/// other codebooks named a wrong floor on about one enrolled route in nine.
pub const DEFAULT_HEIGHT_MAX_FRAME_EVIDENCE: f64 = 2.0;
/// While a barometer is followed, the frames seen on one level (between two
/// rides) may move the floor belief by at most as much as takes a uniform
/// belief to this posterior: `ln(p / (1 - p)) + ln(floors - 1)` nats (6.7
/// for 25 floors). Frames of one stay see one place over and over, so their
/// errors are not independent: a second visit that looks like another floor
/// in every frame is one mistaken observation, not forty. With a budget per
/// level, one level can at most undo what another confirmed (the floor then
/// goes unsaid), and levels that agree add up. Without a budget, gates loose
/// enough for routes to confirm their floor let second visits name wrong
/// floors (16 of 18 right). 0.94, with the agreement ramp below: the
/// setting the held-out calibration of `eval --pressure-sim` over four
/// codebooks chose most (204 of 352 walk choices over four sensor seeds; the
/// one-standard-error rule, `eval::select`, among settings keeping 95 % on
/// every row of every codebook alone), which as shipped keeps 95 % on every
/// codebook alone too (README, "Every codebook on its own").
pub const DEFAULT_HEIGHT_LEVEL_PROBABILITY: f64 = 0.94;
/// Posterior a floor needs while a barometer is followed. A floor carried
/// over a ride keeps 0.97-0.99 of its belief (the level prior leaks, and the
/// enrolled heights have their error), so 0.999 never said a floor after a
/// ride; with the level budget at 0.94, one level alone can reach 0.9.
/// Measured with the gates above on the 22 walks (not held out): 0.9 names
/// 21/21 floors right on second visits, 0.95 only 9 (one level cannot get
/// there, and later levels add little).
pub const DEFAULT_HEIGHT_ANNOUNCE_PROBABILITY: f64 = 0.9;
/// While a barometer is followed, a level's vision counts only when at least
/// this share of its frames (weighted by their gates) vote for its best
/// floor (see [`DecisionOptions::height_agreement_min`]). A route replayed
/// past enrolled views votes for one floor (median 0.7 of its frames over
/// the 25 long routes of `../shared`); a second visit among alike floors
/// scatters its votes (median 0.3 over the 22 second visits, 6 of them
/// with the right floor on top), and its summed evidence comes from a few
/// strong frames for whichever floor. Counted anyway, such levels left 7 of
/// the 22 second visits after a ride with no floor said (second-visit floor
/// coverage 45.8 % without the rule, 71.8 % with a step at 0.7, seed 0).
/// The ramp from 0.4 to 0.7 is chosen with the level budget above, by its
/// rule (grid: off, ramps 0.3-0.6, 0.4-0.7, 0.5-0.8, step 0.7).
pub const DEFAULT_HEIGHT_AGREEMENT_MIN: f64 = 0.4;
pub const DEFAULT_HEIGHT_AGREEMENT_FULL: f64 = 0.7;
/// Posterior a place or a floor must reach before it is said.
pub const DEFAULT_ANNOUNCE_PROBABILITY: f64 = 0.999;
/// Posterior a kind of area must reach.
pub const DEFAULT_AREA_ANNOUNCE_PROBABILITY: f64 = 0.99;
/// A frame whose best place is the only place of its kind of area in the
/// site (the one classroom enrolled) has no alike place to be told apart
/// from, so its lead over places of other kinds says which kind of area it
/// sees, not which floor: an unenrolled floor's classroom leads just as
/// clearly. Its place and floor evidence is gated as if its margin were at
/// most this. Measured on walks through unenrolled floors: floor 4's
/// classroom matched floor 10's, the only one enrolled, by 0.25-0.44 in 9 of
/// 12 frames.
pub const DEFAULT_LONE_KIND_MARGIN: f64 = 0.0;
/// How long a posterior must hold before it is said.
pub const DEFAULT_STABLE_SECONDS: f64 = 2.0;
pub const DEFAULT_MIN_INTERVAL_SECONDS: f64 = 4.0;
/// Seconds without anything certain before "not sure" is said: a kind of
/// area said 30 s ago is usually still true in a tower's long hallways.
pub const DEFAULT_UNSURE_AFTER_SECONDS: f64 = 40.0;
pub const DEFAULT_UNSURE_REPEAT_SECONDS: f64 = 30.0;

/// Two floors whose heights differ by less than this are one level for the
/// barometer (a mezzanine, or one floor measured twice).
pub const MIN_FLOOR_GAP_M: f64 = 1.5;
/// Standard deviation of a measured height change against the site's floor
/// heights. A BMP280's relative accuracy is ±0.12 hPa (±1 m) over its whole
/// 950-1050 hPa range; a ride's change of a few hPa within a minute is off
/// by much less (temperature offset 1.5 Pa/K, about 0.13 m a kelvin; noise
/// 1-6 cm), and an enrolled height carries its own error of a few tenths.
/// 0.6 m leaves a neighbouring floor (3-4 m away) a weight below 1e-5.
pub const HEIGHT_SIGMA_M: f64 = 0.6;
/// A ride may end on a floor nobody enrolled: that hypothesis weighs as much
/// as an enrolled floor this many [`HEIGHT_SIGMA_M`] from where the ride
/// ended (2.4 m, two thirds of a storey; at 3 sigmas its share, about 1 %
/// of every ride, lowered the walks' second-visit floor coverage from 46 to
/// 41 % and named a wrong floor), and its share of the belief spreads over
/// every floor, so the floor goes unsaid instead of jumping to the nearest
/// enrolled one.
pub const UNENROLLED_FLOOR_SIGMAS: f64 = 4.0;
/// A vertical move is applied to the floor belief once the height has stayed
/// within [`SETTLE_BAND_M`] for this long (the lift has stopped, the stairs
/// reached a landing): during the ride nothing is decided.
pub const SETTLE_SECONDS: f64 = 4.0;
pub const SETTLE_BAND_M: f64 = 0.5;
/// ... and its two halves' means within this of each other: stairs climbed
/// at 0.1-0.25 m/s of height move 0.2-0.5 m between them, a standing
/// wearer's noise a few centimetres.
pub const SETTLE_SLOPE_M: f64 = 0.15;
/// A settled change that would put the wearer on a floor only from floors
/// the belief does not hold (most of it says a landing between two floors)
/// applies once the height has stayed there this long: a landing is crossed
/// in a few seconds, and a belief that was on the wrong floor is not stuck.
pub const ARRIVAL_SECONDS: f64 = 10.0;
/// While the height is settled, the reference follows it with this time
/// constant, so weather drift (at most about 1 hPa, 8 m, an hour) is not a
/// floor change: it lags by at most 8 m/h x 120 s, about 0.3 m.
pub const DRIFT_SECONDS: f64 = 120.0;
/// While heights are followed, a floor changes through the barometer; the
/// floor belief still leaks with this dwell, so that vision can correct a
/// ride the barometer missed.
pub const HEIGHT_FLOOR_DWELL_SECONDS: f64 = 3600.0;

/// What to do when no place is certain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UnsurePolicy {
    /// Say "I am not sure where you are" (at most every `unsure_repeat_seconds`).
    Say,
    /// Stay silent until a place is certain again.
    Silent,
}

/// The `[decision]` section of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DecisionOptions {
    /// Mean seconds spent in one place (HMM stay probability exp(-dt/dwell)).
    pub dwell_seconds: f64,
    /// Likelihood exp(sharpness * correlation) per frame.
    pub sharpness: f64,
    /// Seconds of video that count as one independent frame of evidence.
    pub evidence_seconds: f64,
    /// Correlation margin (best place minus runner-up) below which a frame
    /// brings no evidence.
    pub min_margin: f64,
    /// Margin from which a frame brings its full evidence.
    pub full_margin: f64,
    /// The same two margins for the kind-of-area level (min_margin and
    /// full_margin gate the place and floor levels).
    pub area_min_margin: f64,
    pub area_full_margin: f64,
    /// The most (in nats) one frame may lower any class against its best.
    pub max_frame_evidence: f64,
    /// While a barometer is followed, the floor level's gate and cap: the
    /// floor belief then holds for the whole walk (floors change through the
    /// barometer), so each frame must move it less, and evidence from
    /// different floors adds up on one offset.
    pub height_min_margin: f64,
    pub height_full_margin: f64,
    pub height_max_frame_evidence: f64,
    /// The posterior the frames of one level visit alone may take a floor
    /// to (from uniform) while a barometer is followed: their budget.
    pub height_level_probability: f64,
    /// While a barometer is followed, a level's evidence counts in full only
    /// when its frames agree: the share of them whose best floor is the
    /// level's best. Below `height_agreement_min` it counts for nothing, from
    /// `height_agreement_full` fully, linearly between (a step when equal).
    pub height_agreement_min: f64,
    pub height_agreement_full: f64,
    /// Posterior a floor needs before it is said while a barometer is
    /// followed (the floor then carries over rides instead of being
    /// re-learnt from frames on every floor).
    pub height_announce_probability: f64,
    /// Posterior a place or a floor needs before it is said.
    pub announce_probability: f64,
    /// Posterior a kind of area needs before it is said.
    pub area_announce_probability: f64,
    /// Place and floor evidence of a frame whose best place is the only one
    /// of its kind in the site is gated as if its margin were at most this.
    pub lone_kind_margin: f64,
    /// How long it must hold that posterior.
    pub stable_seconds: f64,
    /// Shortest time between two announcements.
    pub min_interval_seconds: f64,
    /// Fall back to the floor or the kind of area when the place is uncertain.
    pub fallback: bool,
    pub unsure: UnsurePolicy,
    /// Seconds without a certain answer before "not sure" is said.
    pub unsure_after_seconds: f64,
    /// Seconds between two "not sure".
    pub unsure_repeat_seconds: f64,
}

impl Default for DecisionOptions {
    fn default() -> Self {
        DecisionOptions {
            dwell_seconds: DEFAULT_DWELL_SECONDS,
            sharpness: DEFAULT_SHARPNESS,
            evidence_seconds: DEFAULT_EVIDENCE_SECONDS,
            min_margin: DEFAULT_MIN_MARGIN,
            full_margin: DEFAULT_FULL_MARGIN,
            area_min_margin: DEFAULT_AREA_MIN_MARGIN,
            area_full_margin: DEFAULT_AREA_FULL_MARGIN,
            max_frame_evidence: DEFAULT_MAX_FRAME_EVIDENCE,
            height_min_margin: DEFAULT_HEIGHT_MIN_MARGIN,
            height_full_margin: DEFAULT_HEIGHT_FULL_MARGIN,
            height_max_frame_evidence: DEFAULT_HEIGHT_MAX_FRAME_EVIDENCE,
            height_level_probability: DEFAULT_HEIGHT_LEVEL_PROBABILITY,
            height_agreement_min: DEFAULT_HEIGHT_AGREEMENT_MIN,
            height_agreement_full: DEFAULT_HEIGHT_AGREEMENT_FULL,
            height_announce_probability: DEFAULT_HEIGHT_ANNOUNCE_PROBABILITY,
            announce_probability: DEFAULT_ANNOUNCE_PROBABILITY,
            area_announce_probability: DEFAULT_AREA_ANNOUNCE_PROBABILITY,
            lone_kind_margin: DEFAULT_LONE_KIND_MARGIN,
            stable_seconds: DEFAULT_STABLE_SECONDS,
            min_interval_seconds: DEFAULT_MIN_INTERVAL_SECONDS,
            fallback: true,
            unsure: UnsurePolicy::Say,
            unsure_after_seconds: DEFAULT_UNSURE_AFTER_SECONDS,
            unsure_repeat_seconds: DEFAULT_UNSURE_REPEAT_SECONDS,
        }
    }
}

/// Validated [`DecisionOptions`].
#[derive(Debug, Clone, PartialEq)]
pub struct DecisionSpec(DecisionOptions);

impl DecisionOptions {
    pub fn validate(&self) -> Result<DecisionSpec, InvalidValue> {
        let positive = |key: &str, v: f64, max: f64| {
            if v.is_finite() && v > 0.0 && v <= max {
                Ok(())
            } else {
                Err(InvalidValue::new(
                    key,
                    format!("is {v}, must be in (0, {max}]"),
                ))
            }
        };
        let non_negative = |key: &str, v: f64, max: f64| {
            if v.is_finite() && (0.0..=max).contains(&v) {
                Ok(())
            } else {
                Err(InvalidValue::new(
                    key,
                    format!("is {v}, must be in [0, {max}]"),
                ))
            }
        };
        positive("dwell_seconds", self.dwell_seconds, 3600.0)?;
        positive("sharpness", self.sharpness, 1000.0)?;
        positive("evidence_seconds", self.evidence_seconds, 60.0)?;
        positive("max_frame_evidence", self.max_frame_evidence, 1000.0)?;
        positive(
            "height_max_frame_evidence",
            self.height_max_frame_evidence,
            1000.0,
        )?;
        for (min_key, min, full_key, full) in [
            (
                "min_margin",
                self.min_margin,
                "full_margin",
                self.full_margin,
            ),
            (
                "area_min_margin",
                self.area_min_margin,
                "area_full_margin",
                self.area_full_margin,
            ),
            (
                "height_min_margin",
                self.height_min_margin,
                "height_full_margin",
                self.height_full_margin,
            ),
        ] {
            non_negative(min_key, min, 2.0)?;
            non_negative(full_key, full, 2.0)?;
            if full <= min {
                return Err(InvalidValue::new(
                    full_key,
                    format!("is {full}, must be above {min_key} ({min})"),
                ));
            }
        }
        for (key, p) in [
            ("announce_probability", self.announce_probability),
            ("area_announce_probability", self.area_announce_probability),
            (
                "height_announce_probability",
                self.height_announce_probability,
            ),
            ("height_level_probability", self.height_level_probability),
        ] {
            if !(p > 0.5 && p < 1.0) {
                return Err(InvalidValue::new(
                    key,
                    format!("is {p}, must be in (0.5, 1): below 0.5 two places could both qualify"),
                ));
            }
        }
        non_negative("lone_kind_margin", self.lone_kind_margin, 2.0)?;
        non_negative("height_agreement_min", self.height_agreement_min, 1.0)?;
        non_negative("height_agreement_full", self.height_agreement_full, 1.0)?;
        if self.height_agreement_full < self.height_agreement_min {
            return Err(InvalidValue::new(
                "height_agreement_full",
                format!(
                    "is {}, must be at least height_agreement_min ({})",
                    self.height_agreement_full, self.height_agreement_min
                ),
            ));
        }
        non_negative("stable_seconds", self.stable_seconds, 600.0)?;
        non_negative("min_interval_seconds", self.min_interval_seconds, 600.0)?;
        non_negative("unsure_after_seconds", self.unsure_after_seconds, 3600.0)?;
        positive("unsure_repeat_seconds", self.unsure_repeat_seconds, 3600.0)?;
        Ok(DecisionSpec(self.clone()))
    }
}

impl DecisionSpec {
    pub fn options(&self) -> &DecisionOptions {
        &self.0
    }
}

/// What an announcement names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// A place, by index.
    Place(u32),
    /// A floor (first part of the label), by index into [`Hierarchy::floors`].
    Floor(u32),
    /// A kind of area (last part of the label), by index into [`Hierarchy::areas`].
    Area(u32),
    /// Nothing is certain.
    Unsure,
}

/// Place labels grouped by floor and by kind of area.
#[derive(Debug, Clone, PartialEq)]
pub struct Hierarchy {
    /// The place labels, in place-index order.
    pub labels: Vec<String>,
    pub floors: Vec<String>,
    pub areas: Vec<String>,
    /// Per place: (floor index, area index).
    pub of_place: Vec<(u32, u32)>,
    /// Per floor: its height in metres above an arbitrary datum of the site
    /// (from the barometer during enrolment), or None when not known. Only
    /// differences between floors matter.
    pub floor_heights: Vec<Option<f64>>,
}

impl Hierarchy {
    /// From labels like `floor10__hallway` (floor = first `__` part, area =
    /// last). A label without `__` is its own floor and area.
    pub fn from_labels<S: AsRef<str>>(labels: &[S]) -> Hierarchy {
        let mut floors: Vec<String> = Vec::new();
        let mut areas: Vec<String> = Vec::new();
        let mut of_place = Vec::new();
        let index = |list: &mut Vec<String>, name: &str| -> u32 {
            match list.iter().position(|x| x == name) {
                Some(i) => i as u32,
                None => {
                    list.push(name.to_owned());
                    (list.len() - 1) as u32
                }
            }
        };
        for l in labels {
            let l = l.as_ref();
            let (floor, area) = (Level::Floor.of(l), Level::Area.of(l));
            let f = index(&mut floors, floor);
            let a = index(&mut areas, area);
            of_place.push((f, a));
        }
        let floor_heights = vec![None; floors.len()];
        Hierarchy {
            labels: labels.iter().map(|l| l.as_ref().to_owned()).collect(),
            floors,
            areas,
            of_place,
            floor_heights,
        }
    }

    /// The same hierarchy with the floors' heights (metres, by floor name);
    /// floors missing from `heights` stay unknown.
    pub fn with_floor_heights(mut self, heights: &BTreeMap<String, f64>) -> Hierarchy {
        self.floor_heights = self
            .floors
            .iter()
            .map(|f| heights.get(f).copied().filter(|h| h.is_finite()))
            .collect();
        self
    }

    /// Whether `change` metres is, within `tolerance`, the height between
    /// two floors of known height.
    fn is_floor_step(&self, change: f64, tolerance: f64) -> bool {
        let known: Vec<f64> = self.floor_heights.iter().flatten().copied().collect();
        known
            .iter()
            .any(|a| known.iter().any(|b| (b - a - change).abs() <= tolerance))
    }

    /// Whether a change of `change` metres (at least half a storey) from a
    /// floor at `from` metres ends nearer another floor than a landing: the
    /// height halfway between two floors one above the other, where a
    /// dog-leg staircase turns. Decided by the nearer of the two, not by a
    /// tolerance, so that uneven storeys and an enrolled height a few tenths
    /// off leave each floor the half of its own gaps. The floor left is no
    /// candidate: next to floors nobody enrolled (this tower has no floors 1
    /// and 2) the nearest landing is a gap's middle, and a landing half a
    /// storey from the floor left is nearer that floor.
    /// `known`: [`Hierarchy::sorted_heights`].
    fn lands_on_a_floor(known: &[f64], from: f64, change: f64) -> bool {
        let to = from + change;
        let nearest_floor = known
            .iter()
            .filter(|h| (*h - from).abs() > MIN_FLOOR_GAP_M)
            .map(|h| (h - to).abs())
            .fold(f64::INFINITY, f64::min);
        let nearest_landing = known
            .windows(2)
            .filter(|w| w[1] - w[0] > MIN_FLOOR_GAP_M)
            .map(|w| ((w[0] + w[1]) / 2.0 - to).abs())
            .fold(f64::INFINITY, f64::min);
        nearest_floor <= nearest_landing
    }

    /// Whether place `p` is the only place of its kind of area in the site.
    pub fn is_lone_kind(&self, p: usize) -> bool {
        let Some(&(_, area)) = self.of_place.get(p) else {
            return false;
        };
        self.of_place.iter().filter(|&&(_, a)| a == area).count() == 1
    }

    /// The known floor heights, lowest first.
    fn sorted_heights(&self) -> Vec<f64> {
        let mut known: Vec<f64> = self.floor_heights.iter().flatten().copied().collect();
        known.sort_by(f64::total_cmp);
        known
    }

    /// Half the smallest height difference between two floors of known,
    /// distinct height: a vertical move shorter than this is no floor change.
    fn half_floor_step(&self) -> Option<f64> {
        self.sorted_heights()
            .windows(2)
            .map(|w| w[1] - w[0])
            .filter(|d| *d > MIN_FLOOR_GAP_M)
            .min_by(f64::total_cmp)
            .map(|d| d / 2.0)
    }
}

/// One frame's evidence.
#[derive(Debug, Clone, Copy)]
pub enum Evidence<'a> {
    /// Best correlation per place (length = number of places).
    Scores(&'a [f32]),
    /// The frame was unusable (dark, covered, blurred): no evidence.
    Unusable,
}

/// The filter's state after one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// Most probable place and its posterior.
    pub best: u32,
    pub probability: f64,
    pub runner_up_probability: f64,
    /// What is certain right now (before the stability requirement).
    pub certain: Target,
    /// What to say now, if anything.
    pub announce: Option<Target>,
}

/// A forward-filtered belief over the classes of one level.
#[derive(Debug, Clone)]
struct Belief {
    posterior: Vec<f64>,
    /// Scratch: this frame's score per class.
    scores: Vec<f32>,
}

impl Belief {
    fn uniform(n: usize) -> Belief {
        let n = n.max(1);
        Belief {
            posterior: vec![1.0 / n as f64; n],
            scores: vec![0.0; n],
        }
    }

    fn reset(&mut self) {
        let n = self.posterior.len() as f64;
        self.posterior.iter_mut().for_each(|p| *p = 1.0 / n);
    }

    /// Transition: stay with probability `stay`, else move anywhere.
    fn predict(&mut self, stay: f64) {
        let moved = (1.0 - stay) / self.posterior.len() as f64;
        for p in &mut self.posterior {
            *p = stay * *p + moved;
        }
    }

    /// Bayes with the likelihood exp(weight · sharpness · score).
    fn correct(&mut self, weight: f64, sharpness: f64, cap: f64) {
        let Some(ll) = log_likelihoods(&self.scores, weight, sharpness, cap) else {
            return;
        };
        let mut total = 0.0;
        for (p, l) in self.posterior.iter_mut().zip(ll) {
            *p *= l.exp();
            total += *p;
        }
        if total > 0.0 && total.is_finite() {
            self.posterior.iter_mut().for_each(|p| *p /= total);
        } else {
            self.reset();
        }
    }

    /// Scale to sum 1 (uniform if nothing is left).
    fn normalise(&mut self) {
        let total: f64 = self.posterior.iter().sum();
        if total > 0.0 && total.is_finite() {
            self.posterior.iter_mut().for_each(|p| *p /= total);
        } else {
            self.reset();
        }
    }

    /// Best class, its posterior, and the runner-up's posterior.
    fn top_two(&self) -> (u32, f64, f64) {
        let mut best = (0usize, f64::NEG_INFINITY);
        let mut second = f64::NEG_INFINITY;
        for (i, &p) in self.posterior.iter().enumerate() {
            if p > best.1 {
                second = best.1;
                best = (i, p);
            } else if p > second {
                second = p;
            }
        }
        (best.0 as u32, best.1, second.max(0.0))
    }
}

/// A frame's log-likelihood of each class, weight · sharpness · score
/// relative to the best score (so nothing overflows), no class lower than
/// `-cap`; None when the frame brings nothing.
fn log_likelihoods(
    scores: &[f32],
    weight: f64,
    sharpness: f64,
    cap: f64,
) -> Option<impl Iterator<Item = f64> + '_> {
    let max = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    (max.is_finite() && weight > 0.0).then(move || {
        scores
            .iter()
            .map(move |&s| (weight * sharpness * f64::from(s - max)).max(-cap))
    })
}

/// The index of the best score (0 if none).
pub(crate) fn best_index(scores: &[f32]) -> usize {
    scores
        .iter()
        .enumerate()
        .fold(
            (0, f32::NEG_INFINITY),
            |b, (i, &s)| if s > b.1 { (i, s) } else { b },
        )
        .0
}

/// The margin between this frame's best and second-best score.
pub(crate) fn margin(scores: &[f32]) -> f64 {
    let (mut best, mut second) = (f32::NEG_INFINITY, f32::NEG_INFINITY);
    for &s in scores {
        if s > best {
            second = best;
            best = s;
        } else if s > second {
            second = s;
        }
    }
    if second.is_finite() {
        f64::from(best - second)
    } else {
        1.0
    }
}

/// The barometer's height, as the filter follows it.
#[derive(Debug, Clone)]
struct HeightTrack {
    /// The height the floor belief refers to: where the wearer was when the
    /// belief last settled.
    reference: f64,
    /// Recent (time, height) readings, the last [`SETTLE_SECONDS`].
    recent: std::collections::VecDeque<(f64, f64)>,
    last_t: f64,
    /// Since when the height has been settled at a height (the second)
    /// whose change is no floor step from the floors the belief holds.
    unexpected: Option<(f64, f64)>,
}

impl HeightTrack {
    fn new(t: f64, h: f64) -> HeightTrack {
        let mut recent = std::collections::VecDeque::new();
        recent.push_back((t, h));
        HeightTrack {
            reference: h,
            recent,
            last_t: t,
            unexpected: None,
        }
    }

    /// Add a reading; the settled height if the readings of the last
    /// [`SETTLE_SECONDS`] all lie within [`SETTLE_BAND_M`] and the means of
    /// their two halves within [`SETTLE_SLOPE_M`].
    fn push(&mut self, t: f64, h: f64) -> Option<f64> {
        self.recent.push_back((t, h));
        while self
            .recent
            .front()
            .is_some_and(|&(t0, _)| t - t0 > SETTLE_SECONDS)
        {
            self.recent.pop_front();
        }
        self.last_t = t;
        let span = t - self.recent.front().map_or(t, |r| r.0);
        let (lo, hi) = self
            .recent
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
                (lo.min(r.1), hi.max(r.1))
            });
        // Readings a few Hz apart: a window that spans almost all of
        // SETTLE_SECONDS is full.
        let full = span >= SETTLE_SECONDS * 0.75;
        if !(full && hi - lo <= SETTLE_BAND_M) {
            return None;
        }
        // A slow climb stays within the band for a while; flat it is not.
        let middle = t - span / 2.0;
        let mut halves = [(0.0, 0.0); 2];
        for &(ti, hi) in &self.recent {
            let half = &mut halves[usize::from(ti >= middle)];
            *half = (half.0 + hi, half.1 + 1.0);
        }
        let [first, second] = halves.map(|(sum, n): (f64, f64)| sum / n.max(1.0));
        ((second - first).abs() <= SETTLE_SLOPE_M)
            .then(|| self.recent.iter().map(|r| r.1).sum::<f64>() / self.recent.len() as f64)
    }
}

/// The floor belief on one level while a barometer is followed: what it was
/// on arrival and what vision has said since, kept apart so that the frames
/// of one level move it by at most [`DecisionOptions::height_level_evidence`].
#[derive(Debug, Clone)]
struct LevelEvidence {
    /// The floor belief on arrival (after the ride moved it), leaking
    /// towards uniform with [`HEIGHT_FLOOR_DWELL_SECONDS`].
    prior: Vec<f64>,
    /// Vision's summed log-likelihood per floor since arrival, relative to
    /// the best floor (which is at 0).
    evidence: Vec<f64>,
    /// The frames that brought it, each counted by its gate's weight...
    frames: f64,
    /// ... and per floor, those whose best floor it was.
    votes: Vec<f64>,
}

impl LevelEvidence {
    fn arrive(prior: &[f64]) -> LevelEvidence {
        LevelEvidence {
            prior: prior.to_vec(),
            evidence: vec![0.0; prior.len()],
            frames: 0.0,
            votes: vec![0.0; prior.len()],
        }
    }

    fn add(&mut self, weight: f64, best: usize, ll: impl Iterator<Item = f64>) {
        self.frames += weight;
        if let Some(v) = self.votes.get_mut(best) {
            *v += weight;
        }
        for (e, l) in self.evidence.iter_mut().zip(ll) {
            *e += l;
        }
        let best = self
            .evidence
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        if best.is_finite() {
            self.evidence.iter_mut().for_each(|e| *e -= best);
        }
    }

    /// The floor belief: the prior times the level's evidence, no floor
    /// lowered by more than `budget` nats against the best, all of it scaled
    /// by how well the frames agree (`min`, `full`: see
    /// [`DecisionOptions::height_agreement_min`]).
    fn posterior(&self, budget: f64, min: f64, full: f64, out: &mut Belief) {
        let best = self.evidence.iter().position(|&e| e == 0.0);
        let agree = match best {
            Some(b) if self.frames > 0.0 => self.votes[b] / self.frames,
            _ => 1.0,
        };
        let temper = if full > min {
            ((agree - min) / (full - min)).clamp(0.0, 1.0)
        } else {
            f64::from(u8::from(agree >= min))
        };
        for ((p, &prior), &e) in out
            .posterior
            .iter_mut()
            .zip(&self.prior)
            .zip(&self.evidence)
        {
            *p = prior * (temper * e.max(-budget)).exp();
        }
        out.normalise();
    }
}

/// HMM forward filters (places, floors, kinds of area) plus the speaking
/// policy. Each level has its own belief, fed the frame's best correlation
/// per class of that level and gated by that level's margin: a frame that
/// cannot tell two alike hallways apart still says "hallway" clearly, and
/// only that reaches the area belief.
#[derive(Debug, Clone)]
pub struct DecisionFilter {
    spec: DecisionOptions,
    hierarchy: Hierarchy,
    places: Belief,
    floors: Belief,
    areas: Belief,
    last_t: Option<f64>,
    /// What is certain now and since when.
    candidate: Option<(Target, f64)>,
    announced: Option<Target>,
    last_announcement_t: Option<f64>,
    uncertain_since: Option<f64>,
    /// Set while a barometer reports heights and the site knows floor heights.
    height: Option<HeightTrack>,
    /// The floor belief's parts on the current level, while heights are followed.
    level: Option<LevelEvidence>,
    /// While heights are followed, the filter vision alone would be, fed the
    /// same frames: what this one becomes when the sensor is lost, so that
    /// from then on it says what vision only would have said.
    vision_only: Option<Box<DecisionFilter>>,
}

impl DecisionFilter {
    pub fn new(spec: &DecisionSpec, hierarchy: Hierarchy) -> DecisionFilter {
        DecisionFilter {
            spec: spec.0.clone(),
            places: Belief::uniform(hierarchy.of_place.len()),
            floors: Belief::uniform(hierarchy.floors.len()),
            areas: Belief::uniform(hierarchy.areas.len()),
            hierarchy,
            last_t: None,
            candidate: None,
            announced: None,
            last_announcement_t: None,
            uncertain_since: None,
            height: None,
            level: None,
            vision_only: None,
        }
    }

    /// A barometric height reading at time `t` (seconds, the frames' clock):
    /// metres above an arbitrary zero that stays fixed while the sensor runs.
    ///
    /// A settled change of height moves the floor belief by that height
    /// (floor f goes to the floors whose height differs from f's by about
    /// the change), so what vision said about the floor before the ride
    /// carries over to the floor after it: every floor walked through adds
    /// evidence to the same unknown offset between the barometer and the
    /// site. Does nothing when the site knows no floor heights.
    pub fn observe_height(&mut self, t: f64, height_m: f64) {
        let Some(half_step) = self.hierarchy.half_floor_step() else {
            return;
        };
        if !(t.is_finite() && height_m.is_finite()) {
            return;
        }
        let track = match &mut self.height {
            Some(track) if t >= track.last_t => track,
            _ => {
                if self.height.is_none() {
                    // Up to now this filter was vision's alone.
                    self.vision_only = Some(Box::new(self.clone()));
                }
                self.height = Some(HeightTrack::new(t, height_m));
                self.level = Some(LevelEvidence::arrive(&self.floors.posterior));
                return;
            }
        };
        let dt = t - track.last_t;
        let Some(settled) = track.push(t, height_m) else {
            track.unexpected = None;
            return;
        };
        let change = settled - track.reference;
        if change.abs() < half_step {
            // No floor change: follow slow drift (weather, temperature).
            track.reference += change * (dt / DRIFT_SECONDS).min(1.0);
            track.unexpected = None;
            return;
        }
        let since = match track.unexpected {
            Some((since, h)) if (h - settled).abs() <= SETTLE_BAND_M => since,
            _ => t,
        };
        // A landing halfway up the stairs settles too. Where the belief is,
        // a change that ends nearer a landing than another floor is a pause
        // on the way: measured from the floors the belief holds, not from any
        // two floors (with enrolled heights a few tenths off, some two of 25
        // floors are about 2.7 m apart, and a landing 1.8-2.0 m up passed for
        // their step). Such a change still applies once it has held
        // ARRIVAL_SECONDS, if it is a step between any two floors: a wrong
        // belief must not keep the floor it was on.
        let expected = self.share_landing_on_a_floor(change) >= 0.5;
        let held =
            t - since >= ARRIVAL_SECONDS && self.hierarchy.is_floor_step(change, half_step / 2.0);
        let Some(track) = &mut self.height else {
            return;
        };
        if !(expected || held) {
            track.unexpected = Some((since, settled));
            return;
        }
        track.reference = settled;
        track.unexpected = None;
        self.move_floors(t, change);
    }

    /// The share of the belief on floors from which a change of `change`
    /// metres ends on a floor rather than a landing (a floor of unknown
    /// height: anywhere, so on a floor).
    fn share_landing_on_a_floor(&self, change: f64) -> f64 {
        let heights = &self.hierarchy.floor_heights;
        let known = self.hierarchy.sorted_heights();
        self.where_from()
            .iter()
            .zip(heights)
            .filter(|(_, h)| h.is_none_or(|h| Hierarchy::lands_on_a_floor(&known, h, change)))
            .map(|(p, _)| p)
            .sum()
    }

    /// Where the wearer was before a ride: the floor belief, or the place
    /// belief's floor marginal when that is the surer of the two (a place
    /// named from near-duplicate views says its floor).
    fn where_from(&self) -> Vec<f64> {
        let mut marginal = vec![0.0; self.floors.posterior.len()];
        for (p, &(f, _)) in self.places.posterior.iter().zip(&self.hierarchy.of_place) {
            marginal[f as usize] += p;
        }
        let surest = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        if surest(&marginal) > surest(&self.floors.posterior) {
            marginal
        } else {
            self.floors.posterior.clone()
        }
    }

    /// The barometer is gone (or failed): floors are vision's alone again.
    ///
    /// The beliefs and clocks become those of the vision-only filter that ran
    /// beside this one, so from now on they are what vision alone would have
    /// (what the barometer added no longer holds: a ride the sensor does not
    /// see would leave the floor belief on the old floor). A floor or place
    /// the wearer heard with the barometer's help, which vision alone had not
    /// said, is stale: it is withdrawn, and what vision is sure of is said
    /// once it has held [`DecisionOptions::stable_seconds`] from now (what it
    /// was sure of before a ride is not news of where the wearer is), else at
    /// once that it is unsure.
    pub fn lose_height(&mut self) {
        // Heights are followed exactly while the vision-only filter runs
        // beside this one (both start in `observe_height`); it follows none.
        let Some(vision) = self.vision_only.take() else {
            return;
        };
        let heard = self.announced.take();
        let heard_at = self.last_announcement_t;
        *self = *vision;
        // The pace of speech is what the wearer heard.
        self.last_announcement_t = heard_at;
        let stale =
            matches!(heard, Some(Target::Floor(_) | Target::Place(_))) && heard != self.announced;
        if stale {
            self.announced = None;
            self.candidate = None;
            self.uncertain_since = self.last_t.map(|t| t - self.spec.unsure_after_seconds);
        } else {
            self.announced = heard;
        }
    }

    /// Whether heights are being followed (a sensor reports and the site
    /// knows floor heights).
    pub fn follows_height(&self) -> bool {
        self.height.is_some()
    }

    /// Move the floor belief by a settled height change of `change` metres,
    /// settled at time `t`, and make the place belief agree with it.
    fn move_floors(&mut self, t: f64, change: f64) {
        self.floors.posterior = self.where_from();
        let heights = &self.hierarchy.floor_heights;
        let n = heights.len();
        let mut moved = vec![0.0; n];
        let uniform = 1.0 / n as f64;
        for (from, &mass) in self.floors.posterior.iter().enumerate() {
            let Some(h_from) = heights[from] else {
                // A floor of unknown height: the ride could end anywhere.
                moved.iter_mut().for_each(|m| *m += mass * uniform);
                continue;
            };
            let weights: Vec<f64> = heights
                .iter()
                .map(|h| {
                    h.map_or(0.0, |h| {
                        let miss = (h - h_from - change) / HEIGHT_SIGMA_M;
                        (-0.5 * miss * miss).exp()
                    })
                })
                .collect();
            let unenrolled = (-0.5 * UNENROLLED_FLOOR_SIGMAS * UNENROLLED_FLOOR_SIGMAS).exp();
            let total: f64 = weights.iter().sum::<f64>() + unenrolled;
            for (m, w) in moved.iter_mut().zip(&weights) {
                *m += mass * (w / total + unenrolled / total * uniform);
            }
        }
        self.floors.posterior = moved;
        self.floors.normalise();
        // A new level: its frames start a new budget.
        self.level = Some(LevelEvidence::arrive(&self.floors.posterior));
        self.places_follow_floors();
        // A new floor: what was certain before the ride is not now. What is
        // certain after it has been since the ride settled: the barometer's
        // readings are observations too, so the new floor is said from the
        // first frame that still agrees, stable_seconds after the settling,
        // not stable_seconds after that frame (the wearer walks on from the
        // lift with the camera running; a replay has no frames there).
        let (best, probability, _) = self.places.top_two();
        self.candidate = Some((self.certain_target(best, probability), t));
    }

    /// Rescale the place belief so that its mass per floor is the floor
    /// belief's, keeping the proportions among a floor's places; a floor
    /// whose places had no mass gets it spread by the kind-of-area belief.
    fn places_follow_floors(&mut self) {
        let of_place = &self.hierarchy.of_place;
        let mut per_floor = vec![0.0; self.floors.posterior.len()];
        for (p, &(f, _)) in self.places.posterior.iter().zip(of_place) {
            per_floor[f as usize] += p;
        }
        let mut area_mass = vec![0.0; self.floors.posterior.len()];
        for &(f, a) in of_place {
            area_mass[f as usize] += self.areas.posterior[a as usize];
        }
        for (p, &(f, a)) in self.places.posterior.iter_mut().zip(of_place) {
            let (f, a) = (f as usize, a as usize);
            *p = if per_floor[f] > 1e-12 {
                *p / per_floor[f] * self.floors.posterior[f]
            } else if area_mass[f] > 1e-12 {
                self.areas.posterior[a] / area_mass[f] * self.floors.posterior[f]
            } else {
                0.0
            };
        }
        self.places.normalise();
    }

    /// The belief over places.
    pub fn posterior(&self) -> &[f64] {
        &self.places.posterior
    }

    /// The belief over floors (in [`Hierarchy::floors`] order).
    pub fn floor_posterior(&self) -> &[f64] {
        &self.floors.posterior
    }

    /// The belief over kinds of area (in [`Hierarchy::areas`] order).
    pub fn area_posterior(&self) -> &[f64] {
        &self.areas.posterior
    }

    pub fn hierarchy(&self) -> &Hierarchy {
        &self.hierarchy
    }

    /// What was last announced (for a "where am I?" request).
    pub fn announced(&self) -> Option<&Target> {
        self.announced.as_ref()
    }

    /// Forget everything (e.g. after the camera was lost).
    pub fn reset(&mut self) {
        if let Some(vision) = &mut self.vision_only {
            vision.reset();
        }
        self.places.reset();
        self.floors.reset();
        self.areas.reset();
        self.last_t = None;
        self.candidate = None;
        self.announced = None;
        self.uncertain_since = None;
        if let Some(track) = &mut self.height {
            // The belief starts afresh; the height it refers to is now.
            track.reference = track.recent.back().map_or(track.reference, |r| r.1);
            self.level = Some(LevelEvidence::arrive(&self.floors.posterior));
        }
    }

    /// Fold in one frame at time `t` (seconds, non-decreasing).
    pub fn update(&mut self, t: f64, evidence: Evidence<'_>) -> Decision {
        if let Some(vision) = &mut self.vision_only {
            vision.update(t, evidence);
        }
        let dt = self
            .last_t
            .map_or(f64::INFINITY, |last| (t - last).max(0.0));
        self.last_t = Some(t);
        let stay = (-dt / self.spec.dwell_seconds).exp();
        for b in [&mut self.places, &mut self.areas] {
            b.predict(stay);
        }
        // With the barometer followed, the floor changes only through
        // [`Self::observe_height`]; the level's prior leaks, not its evidence.
        if let Some(level) = &mut self.level {
            let leak = (-dt / HEIGHT_FLOOR_DWELL_SECONDS).exp();
            let moved = (1.0 - leak) / level.prior.len().max(1) as f64;
            level.prior.iter_mut().for_each(|p| *p = leak * *p + moved);
        } else {
            self.floors.predict(stay);
        }
        if let Evidence::Scores(scores) = evidence {
            let time_weight = (dt / self.spec.evidence_seconds).min(1.0);
            self.places.scores.clear();
            self.places.scores.extend_from_slice(scores);
            self.places
                .scores
                .resize(self.hierarchy.of_place.len().max(1), f32::NEG_INFINITY);
            self.floors
                .scores
                .iter_mut()
                .for_each(|v| *v = f32::NEG_INFINITY);
            self.areas
                .scores
                .iter_mut()
                .for_each(|v| *v = f32::NEG_INFINITY);
            for (&s, &(f, a)) in scores.iter().zip(&self.hierarchy.of_place) {
                let fs = &mut self.floors.scores[f as usize];
                *fs = fs.max(s);
                let a_s = &mut self.areas.scores[a as usize];
                *a_s = a_s.max(s);
            }
            let o = &self.spec;
            let lone_cap = if self.hierarchy.is_lone_kind(best_index(scores)) {
                o.lone_kind_margin
            } else {
                f64::INFINITY
            };
            let gate = |b: &Belief, lo: f64, hi: f64, lone: f64| {
                let m = margin(&b.scores).min(lone);
                time_weight * ((m - lo) / (hi - lo)).clamp(0.0, 1.0)
            };
            let w = gate(&self.places, o.min_margin, o.full_margin, lone_cap);
            self.places.correct(w, o.sharpness, o.max_frame_evidence);
            let w = gate(
                &self.areas,
                o.area_min_margin,
                o.area_full_margin,
                f64::INFINITY,
            );
            self.areas.correct(w, o.sharpness, o.max_frame_evidence);
            if let Some(level) = &mut self.level {
                let w = gate(
                    &self.floors,
                    o.height_min_margin,
                    o.height_full_margin,
                    lone_cap,
                );
                if let Some(ll) = log_likelihoods(
                    &self.floors.scores,
                    w,
                    o.sharpness,
                    o.height_max_frame_evidence,
                ) {
                    level.add(w, best_index(&self.floors.scores), ll);
                }
            } else {
                let w = gate(&self.floors, o.min_margin, o.full_margin, lone_cap);
                self.floors.correct(w, o.sharpness, o.max_frame_evidence);
            }
        }
        if let Some(level) = &self.level {
            let p = self.spec.height_level_probability;
            let others = (self.floors.posterior.len().max(2) - 1) as f64;
            let budget = (p / (1.0 - p)).ln() + others.ln();
            let o = &self.spec;
            level.posterior(
                budget,
                o.height_agreement_min,
                o.height_agreement_full,
                &mut self.floors,
            );
        }
        self.decide(t)
    }

    /// Time `t` passes without a new observation: the camera sent the
    /// picture before again, pixel for pixel (a stalled sensor, a looping
    /// source, a recognition that finished before the next frame came).
    /// The same picture twice is one observation, so nothing moves: not the
    /// belief (the next frame's prediction covers the whole time since the
    /// last observation), not how long what is certain has held: it holds
    /// from its first observation to its last. Only what is due by the clock
    /// is: saying "not sure".
    pub fn hold(&mut self, t: f64) -> Decision {
        if let Some(vision) = &mut self.vision_only {
            vision.hold(t);
        }
        self.decide(t)
    }

    fn decide(&mut self, t: f64) -> Decision {
        let (best, probability, runner_up_probability) = self.places.top_two();
        let certain = self.certain_target(best, probability);
        let announce = self.policy(t, &certain);
        Decision {
            best,
            probability,
            runner_up_probability,
            certain,
            announce,
        }
    }

    fn certain_target(&self, best: u32, probability: f64) -> Target {
        let bar = self.spec.announce_probability;
        let area_bar = self.spec.area_announce_probability;
        if probability >= bar {
            return Target::Place(best);
        }
        if self.spec.fallback {
            // A floor says more than a kind of area in a tower of alike floors.
            let (f, pf, _) = self.floors.top_two();
            let floor_bar = if self.height.is_some() {
                self.spec.height_announce_probability
            } else {
                bar
            };
            if pf >= floor_bar && self.hierarchy.floors.len() > 1 {
                return Target::Floor(f);
            }
            let (a, pa, _) = self.areas.top_two();
            if pa >= area_bar && self.hierarchy.areas.len() > 1 {
                return Target::Area(a);
            }
        }
        Target::Unsure
    }

    fn policy(&mut self, t: f64, certain: &Target) -> Option<Target> {
        match &self.candidate {
            Some((c, _)) if c == certain => {}
            _ => self.candidate = Some((certain.clone(), t)),
        }
        let since = self.candidate.as_ref().map_or(t, |c| c.1);
        // Held until the last observation: repeats of it add no time.
        let observed = self.last_t.unwrap_or(t);
        if *certain == Target::Unsure {
            let start = *self.uncertain_since.get_or_insert(t);
            if self.spec.unsure == UnsurePolicy::Silent
                || t - start < self.spec.unsure_after_seconds
            {
                return None;
            }
            let repeat_due = match (&self.announced, self.last_announcement_t) {
                (Some(Target::Unsure), Some(last)) => t - last >= self.spec.unsure_repeat_seconds,
                _ => true,
            };
            if !repeat_due || !self.interval_ok(t) {
                return None;
            }
            return Some(self.say(t, Target::Unsure));
        }
        self.uncertain_since = None;
        if observed - since < self.spec.stable_seconds
            || self.announced.as_ref() == Some(certain)
            || !self.interval_ok(t)
        {
            return None;
        }
        Some(self.say(t, certain.clone()))
    }

    fn interval_ok(&self, t: f64) -> bool {
        self.last_announcement_t
            .is_none_or(|last| t - last >= self.spec.min_interval_seconds)
    }

    fn say(&mut self, t: f64, target: Target) -> Target {
        self.announced = Some(target.clone());
        self.last_announcement_t = Some(t);
        target
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn labels() -> Vec<&'static str> {
        vec![
            "floor1__hallway",
            "floor1__stairs",
            "floor2__hallway",
            "floor2__stairs",
        ]
    }

    fn filter(opts: DecisionOptions) -> DecisionFilter {
        DecisionFilter::new(&opts.validate().unwrap(), Hierarchy::from_labels(&labels()))
    }

    /// Scores where `place` correlates `high` and the others `low`.
    fn scores(place: usize, high: f32, low: f32) -> Vec<f32> {
        (0..4)
            .map(|i| if i == place { high } else { low })
            .collect()
    }

    /// Feed one frame per second from `t0`, return (time, announcement) pairs.
    fn feed(f: &mut DecisionFilter, t0: f64, frames: &[Option<Vec<f32>>]) -> Vec<(f64, Target)> {
        let mut out = Vec::new();
        for (i, s) in frames.iter().enumerate() {
            let t = t0 + i as f64;
            let ev = match s {
                Some(s) => Evidence::Scores(s),
                None => Evidence::Unusable,
            };
            if let Some(a) = f.update(t, ev).announce {
                out.push((t, a));
            }
        }
        out
    }

    #[test]
    fn a_clear_place_is_announced_once_after_it_is_stable() {
        let mut f = filter(DecisionOptions::default());
        let frames = vec![Some(scores(2, 0.9, 0.4)); 10];
        let said = feed(&mut f, 0.0, &frames);
        assert_eq!(said.len(), 1, "{said:?}");
        let (t, target) = &said[0];
        assert_eq!(*target, Target::Place(2));
        // Certain from the first frame, then held for stable_seconds.
        assert!(
            *t >= DEFAULT_STABLE_SECONDS && *t <= DEFAULT_STABLE_SECONDS + 1.0,
            "{t}"
        );
    }

    #[test]
    fn holding_the_picture_before_is_no_observation() {
        let mut f = filter(DecisionOptions::default());
        let first = f.update(0.0, Evidence::Scores(&scores(2, 0.9, 0.4)));
        assert_eq!(first.certain, Target::Place(2));
        // The camera repeats that picture for a minute: the belief stands,
        // and it never becomes stable enough to be said.
        for i in 1..=60 {
            let d = f.hold(f64::from(i));
            assert_eq!(d.announce, None, "at {i} s");
            assert_eq!(d.probability, first.probability);
        }
        // The next real frame predicts over the whole minute.
        let d = f.update(61.0, Evidence::Scores(&scores(1, 0.9, 0.4)));
        assert_eq!(d.certain, Target::Place(1));
        assert_eq!(d.announce, None);
    }

    #[test]
    fn a_held_picture_of_nowhere_still_says_unsure_on_time() {
        let opts = DecisionOptions {
            unsure: UnsurePolicy::Say,
            ..DecisionOptions::default()
        };
        let after = opts.unsure_after_seconds;
        let mut f = filter(opts);
        f.update(0.0, Evidence::Scores(&[0.3; 4]));
        let said: Vec<_> = (1..=(after as i32 + 1))
            .filter_map(|i| f.hold(f64::from(i)).announce)
            .collect();
        assert_eq!(said, vec![Target::Unsure]);
    }

    #[test]
    fn a_single_wrong_frame_is_not_announced() {
        let mut f = filter(DecisionOptions::default());
        let mut frames = vec![Some(scores(0, 0.9, 0.4)); 8];
        frames[5] = Some(scores(3, 0.9, 0.4));
        let said = feed(&mut f, 0.0, &frames);
        assert_eq!(
            said.iter().map(|s| s.1.clone()).collect::<Vec<_>>(),
            vec![Target::Place(0)]
        );
    }

    #[test]
    fn moving_to_another_place_is_announced_after_the_min_interval() {
        let opts = DecisionOptions {
            min_interval_seconds: 6.0,
            ..DecisionOptions::default()
        };
        let mut f = filter(opts);
        let mut frames = vec![Some(scores(0, 0.9, 0.4)); 4];
        frames.extend(vec![Some(scores(1, 0.9, 0.4)); 10]);
        let said = feed(&mut f, 0.0, &frames);
        assert_eq!(said.len(), 2, "{said:?}");
        assert_eq!(said[1].1, Target::Place(1));
        assert!(said[1].0 - said[0].0 >= 6.0);
    }

    /// No margin gate: tests of the fallback feed exact ties.
    fn ungated() -> DecisionOptions {
        DecisionOptions {
            min_margin: 0.0,
            full_margin: 1e-6,
            ..DecisionOptions::default()
        }
    }

    #[test]
    fn ambiguous_places_fall_back_to_the_floor() {
        // floor2's hallway and stairs look the same; floor 1 clearly not.
        let mut f = filter(ungated());
        let frames = vec![Some(vec![0.5, 0.5, 0.9, 0.9]); 10];
        let said = feed(&mut f, 0.0, &frames);
        let floor2 = f
            .hierarchy()
            .floors
            .iter()
            .position(|x| x == "floor2")
            .unwrap() as u32;
        assert_eq!(
            said.iter().map(|s| s.1.clone()).collect::<Vec<_>>(),
            vec![Target::Floor(floor2)]
        );
    }

    #[test]
    fn ambiguous_floors_fall_back_to_the_area() {
        let mut f = filter(ungated());
        let frames = vec![Some(vec![0.9, 0.5, 0.9, 0.5]); 10];
        let said = feed(&mut f, 0.0, &frames);
        let hallway = f
            .hierarchy()
            .areas
            .iter()
            .position(|x| x == "hallway")
            .unwrap() as u32;
        assert_eq!(
            said.iter().map(|s| s.1.clone()).collect::<Vec<_>>(),
            vec![Target::Area(hallway)]
        );
    }

    #[test]
    fn no_fallback_means_unsure() {
        let opts = DecisionOptions {
            fallback: false,
            ..ungated()
        };
        let mut f = filter(opts);
        let frames =
            vec![Some(vec![0.9, 0.5, 0.9, 0.5]); DEFAULT_UNSURE_AFTER_SECONDS as usize + 5];
        let said = feed(&mut f, 0.0, &frames);
        assert_eq!(said.len(), 1);
        assert_eq!(said[0], (DEFAULT_UNSURE_AFTER_SECONDS, Target::Unsure));
    }

    #[test]
    fn unsure_repeats_at_its_interval_and_silent_never_speaks() {
        let opts = DecisionOptions {
            fallback: false,
            unsure_after_seconds: 2.0,
            unsure_repeat_seconds: 5.0,
            ..DecisionOptions::default()
        };
        let flat = vec![Some(vec![0.5; 4]); 13];
        let mut f = filter(opts.clone());
        let times: Vec<f64> = feed(&mut f, 0.0, &flat).iter().map(|s| s.0).collect();
        assert_eq!(times, vec![2.0, 7.0, 12.0]);
        let mut quiet = filter(DecisionOptions {
            unsure: UnsurePolicy::Silent,
            ..opts
        });
        assert!(feed(&mut quiet, 0.0, &flat).is_empty());
    }

    #[test]
    fn a_covered_camera_fades_into_unsure_instead_of_repeating_the_last_room() {
        let opts = DecisionOptions {
            dwell_seconds: 5.0,
            unsure_after_seconds: 3.0,
            ..DecisionOptions::default()
        };
        let mut f = filter(opts);
        let mut frames = vec![Some(scores(1, 0.9, 0.4)); 5];
        frames.extend(vec![None; 30]);
        let said = feed(&mut f, 0.0, &frames);
        assert_eq!(said.first().map(|s| s.1.clone()), Some(Target::Place(1)));
        assert_eq!(said.last().map(|s| s.1.clone()), Some(Target::Unsure));
    }

    #[test]
    fn evidence_per_second_does_not_depend_on_the_frame_rate() {
        let mut slow = filter(DecisionOptions::default());
        let mut fast = filter(DecisionOptions::default());
        let s = scores(2, 0.8, 0.5);
        for i in 0..=4 {
            slow.update(f64::from(i), Evidence::Scores(&s));
        }
        for i in 0..=60 {
            fast.update(f64::from(i) / 15.0, Evidence::Scores(&s));
        }
        let (a, b) = (slow.posterior()[2], fast.posterior()[2]);
        assert!((a - b).abs() < 0.02, "1 fps {a} vs 15 fps {b}");
    }

    #[test]
    fn weak_margins_bring_no_evidence_however_many() {
        // 30 frames that all favour place 3, each by only 0.02: a
        // consistent but weak lead, as an alike room on another floor gives.
        // At the default bar the HMM's leak alone keeps such a lead below
        // 0.999; at a laxer bar only the gate does.
        let lax = DecisionOptions {
            announce_probability: 0.99,
            ..DecisionOptions::default()
        };
        let mut f = filter(lax);
        let frames = vec![Some(vec![0.50, 0.50, 0.50, 0.52]); 30];
        let said = feed(&mut f, 0.0, &frames);
        assert!(said.iter().all(|s| s.1 == Target::Unsure), "{said:?}");
        // Without the gate the same frames make a confident (wrong) room.
        let mut g = filter(DecisionOptions {
            announce_probability: 0.99,
            ..ungated()
        });
        let said = feed(&mut g, 0.0, &frames);
        assert!(said.iter().any(|s| s.1 == Target::Place(3)), "{said:?}");
    }

    #[test]
    fn the_only_place_of_its_kind_tells_the_kind_of_area_not_the_floor() {
        // One classroom enrolled: a frame that leads with it by a wide
        // margin (as an unenrolled floor's classroom does) says "a
        // classroom", never "floor 2, classroom".
        let labels = [
            "floor1__hallway",
            "floor1__stairs",
            "floor2__hallway",
            "floor2__classroom",
        ];
        let h = Hierarchy::from_labels(&labels);
        assert!(h.is_lone_kind(3) && !h.is_lone_kind(0));
        let spec = DecisionOptions::default().validate().unwrap();
        let mut f = DecisionFilter::new(&spec, h.clone());
        let frames = vec![Some(vec![0.3, 0.3, 0.3, 0.8]); 10];
        let said = feed(&mut f, 0.0, &frames);
        let classroom = h.areas.iter().position(|a| a == "classroom").unwrap() as u32;
        assert_eq!(
            said.iter().map(|s| s.1.clone()).collect::<Vec<_>>(),
            vec![Target::Area(classroom)]
        );
        // With the rule off, the same frames name the place.
        let spec = DecisionOptions {
            lone_kind_margin: 2.0,
            ..DecisionOptions::default()
        }
        .validate()
        .unwrap();
        let mut g = DecisionFilter::new(&spec, h);
        let said = feed(&mut g, 0.0, &frames);
        assert!(said.iter().any(|s| s.1 == Target::Place(3)), "{said:?}");
    }

    #[test]
    fn thresholds_are_validated_with_their_key() {
        let bad = DecisionOptions {
            announce_probability: 0.4,
            ..DecisionOptions::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "announce_probability");
        let bad = DecisionOptions {
            dwell_seconds: -1.0,
            ..DecisionOptions::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "dwell_seconds");
        let bad = DecisionOptions {
            full_margin: 0.05,
            ..DecisionOptions::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "full_margin");
        let bad = DecisionOptions {
            area_full_margin: 0.1,
            ..DecisionOptions::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "area_full_margin");
        let bad = DecisionOptions {
            area_announce_probability: 1.0,
            ..DecisionOptions::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "area_announce_probability");
    }

    /// Three alike floors 3.5 m apart, each with a hallway and stairs.
    fn tower() -> DecisionFilter {
        let labels = [
            "f1__hallway",
            "f1__stairs",
            "f2__hallway",
            "f2__stairs",
            "f3__hallway",
            "f3__stairs",
        ];
        let heights: BTreeMap<String, f64> = [("f1", 0.0), ("f2", 3.5), ("f3", 7.0)]
            .into_iter()
            .map(|(f, h)| (f.to_owned(), h))
            .collect();
        let h = Hierarchy::from_labels(&labels).with_floor_heights(&heights);
        // Gates loose enough for the weak, hand-made evidence below.
        let opts = DecisionOptions {
            min_margin: 0.05,
            full_margin: 0.2,
            height_min_margin: 0.05,
            height_full_margin: 0.2,
            sharpness: 40.0,
            dwell_seconds: 90.0,
            ..DecisionOptions::default()
        };
        DecisionFilter::new(&opts.validate().unwrap(), h)
    }

    fn floor_of(f: &DecisionFilter, name: &str) -> usize {
        f.hierarchy().floors.iter().position(|x| x == name).unwrap()
    }

    /// Heights at 4 Hz from `t0` for `seconds`, given by `h(t)`.
    fn heights(f: &mut DecisionFilter, t0: f64, seconds: f64, h: impl Fn(f64) -> f64) {
        let mut t = t0;
        while t < t0 + seconds {
            f.observe_height(t, h(t));
            t += 0.25;
        }
    }

    #[test]
    fn a_lift_ride_carries_the_floor_belief_to_the_floor_it_reaches() {
        let mut f = tower();
        // Vision says floor 1 (hallway) for a few seconds...
        let s = [0.9, 0.6, 0.6, 0.6, 0.6, 0.6];
        heights(&mut f, 0.0, 5.0, |_| 100.0);
        for i in 0..5 {
            f.update(f64::from(i), Evidence::Scores(&s));
        }
        assert!(f.follows_height());
        let (f1, f3) = (floor_of(&f, "f1"), floor_of(&f, "f3"));
        // One level's frames alone reach at most height_level_probability.
        assert!(f.floor_posterior()[f1] > 0.9, "{:?}", f.floor_posterior());
        // ... then a lift goes up 7 m in 6 s and stops.
        heights(&mut f, 5.0, 6.0, |t| 100.0 + 7.0 * (t - 5.0) / 6.0);
        heights(&mut f, 11.0, 6.0, |_| 107.0);
        assert!(f.floor_posterior()[f3] > 0.99, "{:?}", f.floor_posterior());
        // The place belief follows: floor 3's places hold the mass.
        let on_f3: f64 = (0..6)
            .filter(|&p| f.hierarchy().of_place[p].0 as usize == f3)
            .map(|p| f.posterior()[p])
            .sum();
        assert!(on_f3 > 0.99, "{:?}", f.posterior());
    }

    /// Three floors of one hallway each, 3.5 m apart, with the shipped
    /// gates: vision alone's place gate (0.25) keeps the margins of the
    /// tests below from the places; the floor takes them through the
    /// barometer's looser gate.
    fn three_hallways(level_probability: f64) -> DecisionFilter {
        hallways_with(
            3,
            DecisionOptions {
                height_level_probability: level_probability,
                ..DecisionOptions::default()
            },
        )
    }

    /// One hallway on each of `floors` floors, f1 at 0 m, a storey apart.
    fn hallways_with(floors: usize, opts: DecisionOptions) -> DecisionFilter {
        let labels: Vec<String> = (1..=floors).map(|f| format!("f{f}__hallway")).collect();
        let floor_heights: BTreeMap<String, f64> = (1..=floors)
            .map(|f| (format!("f{f}"), 3.5 * (f - 1) as f64))
            .collect();
        let h = Hierarchy::from_labels(&labels).with_floor_heights(&floor_heights);
        let opts = DecisionOptions {
            sharpness: 40.0,
            ..opts
        };
        DecisionFilter::new(&opts.validate().unwrap(), h)
    }

    /// Confirm floor 1 from vision at height 0, then ride one storey up to
    /// floor 2, where every frame looks like floor 3 (an alike floor): what
    /// is announced, and floor 3's posterior at the end.
    fn alike_floor_after_a_ride(level_probability: f64) -> (Vec<Target>, f64) {
        let mut f = three_hallways(level_probability);
        let mut said = Vec::new();
        let mut frame = |f: &mut DecisionFilter, t: f64, s: &[f32; 3]| {
            f.observe_height(t, if t < 20.0 { 0.0 } else { 3.5 });
            said.extend(f.update(t, Evidence::Scores(s)).announce);
        };
        for i in 0..15 {
            frame(&mut f, f64::from(i), &[0.7, 0.55, 0.55]);
        }
        heights(&mut f, 15.0, 10.0, |t| if t < 20.0 { 0.0 } else { 3.5 });
        for i in 0..40 {
            frame(&mut f, 25.0 + f64::from(i), &[0.55, 0.55, 0.7]);
        }
        let f3 = floor_of(&f, "f3");
        (said, f.floor_posterior()[f3])
    }

    #[test]
    fn one_level_that_looks_like_another_floor_cannot_name_it() {
        let f3 = Target::Floor(2);
        let (said, p3) = alike_floor_after_a_ride(DEFAULT_HEIGHT_LEVEL_PROBABILITY);
        assert!(
            said.contains(&Target::Floor(0)),
            "floor 1 confirmed: {said:?}"
        );
        assert!(!said.contains(&f3), "{said:?}");
        assert!(p3 < DEFAULT_HEIGHT_ANNOUNCE_PROBABILITY, "{p3}");
        // Without the budget, forty alike frames outvote the barometer.
        let (said, _) = alike_floor_after_a_ride(0.999_999);
        assert!(said.contains(&f3), "{said:?}");
    }

    /// Fifteen frames at height 0 that tell floor 1's place (the first)
    /// clearly: what is said.
    fn confirm_floor_one(f: &mut DecisionFilter) -> Vec<Target> {
        let mut scores = vec![0.55; f.hierarchy().labels.len()];
        scores[0] = 0.7;
        let mut said = Vec::new();
        for i in 0..15 {
            let t = f64::from(i);
            f.observe_height(t, 0.0);
            said.extend(f.update(t, Evidence::Scores(&scores)).announce);
        }
        said
    }

    /// Confirm floor 1, ride one storey up at t = 18 (settled from about 22),
    /// walk on without frames (a replay's gap between a ride and the next
    /// clip), then frames from `first` that tell no floor: when floor 2 is said.
    fn floor_two_said_at(first: f64) -> Option<f64> {
        let mut f = three_hallways(DEFAULT_HEIGHT_LEVEL_PROBABILITY);
        assert_eq!(confirm_floor_one(&mut f), vec![Target::Floor(0)]);
        heights(
            &mut f,
            15.0,
            first - 15.0,
            |t| if t < 18.0 { 0.0 } else { 3.5 },
        );
        (0..20).map(|i| first + 0.5 * f64::from(i)).find(|&t| {
            f.observe_height(t, 3.5);
            let d = f.update(t, Evidence::Scores(&[0.6, 0.6, 0.6]));
            d.announce == Some(Target::Floor(1))
        })
    }

    #[test]
    fn the_floor_a_ride_reaches_is_certain_from_the_settling_not_from_the_next_frame() {
        // Frames resume long after the settling: the first one says floor 2.
        assert_eq!(floor_two_said_at(32.0), Some(32.0));
        // Frames resume right at it: still stable_seconds from the settling.
        let said = floor_two_said_at(22.5).expect("floor 2 said");
        let settled = 18.0 + SETTLE_SECONDS * 0.75;
        assert!(said >= settled + DEFAULT_STABLE_SECONDS, "{said}");
        assert!(
            said <= 18.0 + SETTLE_SECONDS + DEFAULT_STABLE_SECONDS + 0.5,
            "{said}"
        );
    }

    /// In four floors, confirm floor 1, ride to floor 2, where the frames
    /// look like floors 3, 4 and 1 by turns (never floor 2; a third of them
    /// each, under the agreement a level needs): what is said, and floor 2's
    /// posterior at the end.
    fn scattered_level_after_a_ride(opts: DecisionOptions) -> (Vec<Target>, f64) {
        let mut f = hallways_with(4, opts);
        let mut said = confirm_floor_one(&mut f);
        heights(&mut f, 15.0, 10.0, |t| if t < 20.0 { 0.0 } else { 3.5 });
        for i in 0..42u32 {
            let t = 25.0 + f64::from(i);
            f.observe_height(t, 3.5);
            let mut s = [0.55, 0.5, 0.55, 0.55];
            s[[2, 3, 0][i as usize % 3]] = 0.7;
            said.extend(f.update(t, Evidence::Scores(&s)).announce);
        }
        let f2 = floor_of(&f, "f2");
        (said, f.floor_posterior()[f2])
    }

    #[test]
    fn a_level_whose_frames_scatter_over_alike_floors_keeps_the_floor_of_the_ride() {
        // A third of the frames each is under the agreement a level needs.
        const { assert!(1.0 / 3.0 < DEFAULT_HEIGHT_AGREEMENT_MIN) };
        let (said, p2) = scattered_level_after_a_ride(DecisionOptions::default());
        assert_eq!(said, vec![Target::Floor(0), Target::Floor(1)]);
        assert!(p2 >= DEFAULT_HEIGHT_ANNOUNCE_PROBABILITY, "{p2}");
        // Counted however its frames vote, the level unsays floor 2.
        let (_, p2) = scattered_level_after_a_ride(DecisionOptions {
            height_agreement_min: 0.0,
            height_agreement_full: 0.0,
            ..DecisionOptions::default()
        });
        assert!(p2 < DEFAULT_HEIGHT_ANNOUNCE_PROBABILITY, "{p2}");
    }

    #[test]
    fn agreement_bounds_are_checked() {
        let o = DecisionOptions {
            height_agreement_min: 0.8,
            height_agreement_full: 0.5,
            ..DecisionOptions::default()
        };
        let e = o.validate().unwrap_err().to_string();
        assert!(e.contains("height_agreement_full"), "{e}");
    }

    #[test]
    fn a_ride_to_a_floor_nobody_enrolled_leaves_the_floor_unsaid() {
        let mut f = tower();
        let s = [0.6, 0.6, 0.6, 0.6, 0.9, 0.6];
        heights(&mut f, 0.0, 5.0, |_| 7.0);
        for i in 0..5 {
            f.update(f64::from(i), Evidence::Scores(&s));
        }
        let f3 = floor_of(&f, "f3");
        assert!(f.floor_posterior()[f3] > 0.9, "{:?}", f.floor_posterior());
        // One storey above the top enrolled floor: from f3 no floor is
        // nearer than f2's landing, so the change applies once it has held.
        heights(&mut f, 5.0, 6.0, |t| 7.0 + 3.5 * (t - 5.0) / 6.0);
        heights(&mut f, 11.0, 6.0 + ARRIVAL_SECONDS, |_| 10.5);
        let surest = f.floor_posterior().iter().copied().fold(0.0, f64::max);
        assert!(surest < 0.5, "{:?}", f.floor_posterior());
        let d = f.update(17.0 + ARRIVAL_SECONDS, Evidence::Unusable);
        assert!(
            !matches!(d.certain, Target::Floor(_) | Target::Place(_)),
            "{d:?}"
        );
    }

    #[test]
    fn a_floor_said_with_the_barometer_is_withdrawn_when_the_sensor_dies() {
        let mut f = three_hallways(DEFAULT_HEIGHT_LEVEL_PROBABILITY);
        let said = confirm_floor_one(&mut f);
        assert_eq!(said, vec![Target::Floor(0)]);
        // The sensor dies; a ride it did not see may follow. Frames that
        // vision alone cannot place (margins under its gate) must not keep
        // the floor: the wearer hears at once that it is unsure.
        f.lose_height();
        let d = f.update(20.0, Evidence::Scores(&[0.6, 0.5, 0.5]));
        assert_eq!(d.announce, Some(Target::Unsure), "{d:?}");
        assert!(f.floor_posterior().iter().all(|&p| p < 0.5));
    }

    #[test]
    fn a_slow_stair_climb_with_landings_arrives_on_the_right_floor() {
        for (speed, landing) in [(0.2, 2.0), (0.2, 3.0), (0.1, 3.0), (0.25, 0.0)] {
            let mut f = tower();
            let s = [0.9, 0.6, 0.6, 0.6, 0.6, 0.6];
            heights(&mut f, 0.0, 5.0, |_| 0.0);
            for i in 0..5 {
                f.update(f64::from(i), Evidence::Scores(&s));
            }
            // Two storeys up in four half-storey flights, a landing after each.
            let flight = 1.75 / speed;
            let climb = |t: f64| {
                let t = t - 5.0;
                let period = flight + landing;
                let done = (t / period).floor().clamp(0.0, 4.0);
                let within = (t - done * period).clamp(0.0, flight);
                (done * 1.75 + if done < 4.0 { within * speed } else { 0.0 }).min(7.0)
            };
            let end = 5.0 + 4.0 * (flight + landing);
            heights(&mut f, 5.0, end - 5.0, climb);
            heights(&mut f, end, 10.0, |_| 7.0);
            let f3 = floor_of(&f, "f3");
            assert!(
                f.floor_posterior()[f3] > 0.99,
                "{speed} m/s, {landing} s landings: {:?}",
                f.floor_posterior()
            );
        }
    }

    /// One hallway per floor at `at` metres (floors f1, f2, ...), with the
    /// gates of [`tower`], vision sure of f1 for five seconds at `start` m.
    fn on_f1_of_floors_at(at: &[f64], start: f64) -> DecisionFilter {
        let names: Vec<String> = (1..=at.len()).map(|i| format!("f{i}")).collect();
        let labels: Vec<String> = names.iter().map(|f| format!("{f}__hallway")).collect();
        let known: BTreeMap<String, f64> = names.iter().cloned().zip(at.iter().copied()).collect();
        let h = Hierarchy::from_labels(&labels).with_floor_heights(&known);
        let mut f = DecisionFilter::new(&tower().spec.validate().unwrap(), h);
        let mut s = vec![0.6; at.len()];
        s[0] = 0.9;
        heights(&mut f, 0.0, 5.0, |_| start);
        for i in 0..5 {
            f.update(f64::from(i), Evidence::Scores(&s));
        }
        assert!(f.floor_posterior()[0] > 0.9, "{:?}", f.floor_posterior());
        f
    }

    #[test]
    fn a_landing_is_no_floor_where_two_other_floors_are_as_far_apart() {
        // f3 and f4 were enrolled 2.6 m apart (a few tenths off each), so a
        // landing 2.0 m up from f1 is within a quarter storey of their step.
        let mut f = on_f1_of_floors_at(&[0.0, 3.6, 7.2, 9.8, 13.4], 0.0);
        // Up the stairs to a landing, six seconds there, on to f2.
        heights(&mut f, 5.0, 10.0, |t| 0.2 * (t - 5.0));
        heights(&mut f, 15.0, 6.0, |_| 2.0);
        assert!(f.floor_posterior()[0] > 0.9, "{:?}", f.floor_posterior());
        heights(&mut f, 21.0, 8.0, |t| 2.0 + 0.2 * (t - 21.0));
        heights(&mut f, 29.0, 10.0, |_| 3.6);
        assert!(f.floor_posterior()[1] > 0.99, "{:?}", f.floor_posterior());
    }

    #[test]
    fn a_landing_next_to_floors_nobody_enrolled_is_no_floor() {
        // f1 at 10.8 m, f2 at 0 m: the floors between were never enrolled,
        // so the nearest enrolled landing is the gap's middle, 5.4 m, and a
        // landing half a storey below f1 is nearer f1 than that.
        let mut f = on_f1_of_floors_at(&[10.8, 0.0, 14.4, 18.0], 10.8);
        let before = f.floor_posterior()[0];
        // Down the stairs to the first landing, 1.9 m below f1, six seconds there.
        heights(&mut f, 5.0, 9.5, |t| 10.8 - 0.2 * (t - 5.0));
        heights(&mut f, 14.5, 6.0, |_| 8.9);
        let after = f.floor_posterior()[0];
        assert!((after - before).abs() < 1e-12, "{before} -> {after}");
        // On down to f2, three seconds at each landing.
        let (mut t, mut from) = (20.5, 8.9);
        for to in [7.1, 5.3, 3.5, 1.7, 0.0] {
            let flight = (from - to) / 0.2;
            heights(&mut f, t, flight, |u| from - 0.2 * (u - t));
            heights(&mut f, t + flight, 3.0, |_| to);
            (t, from) = (t + flight + 3.0, to);
        }
        heights(&mut f, t, 10.0, |_| 0.0);
        assert!(f.floor_posterior()[1] > 0.9, "{:?}", f.floor_posterior());
    }

    #[test]
    fn a_ride_that_fits_no_floor_the_belief_holds_moves_it_once_it_has_held() {
        // Vision is sure of f1, but the wearer is on f2: the lobby below
        // is 6 m tall, so from f1 the ride's 3.6 m ends at f1 and f2's
        // landing. It is a step between f2 and f3: once it has held
        // ARRIVAL_SECONDS the belief leaves f1.
        let mut f = on_f1_of_floors_at(&[0.0, 6.0, 9.6, 13.2], 6.0);
        heights(&mut f, 5.0, 6.0, |t| 6.0 + 3.6 * (t - 5.0) / 6.0);
        heights(&mut f, 11.0, 6.0, |_| 9.6);
        assert!(f.floor_posterior()[0] > 0.9, "{:?}", f.floor_posterior());
        heights(&mut f, 17.0, ARRIVAL_SECONDS, |_| 9.6);
        assert!(f.floor_posterior()[0] < 0.5, "{:?}", f.floor_posterior());
    }

    #[test]
    fn a_slow_climb_within_the_band_is_not_settled() {
        // 0.1 m/s: four seconds span 0.4 m, inside SETTLE_BAND_M.
        let mut track = HeightTrack::new(0.0, 0.0);
        let mut t = 0.25;
        while t < 20.0 {
            assert_eq!(track.push(t, 0.1 * t), None, "at {t} s");
            t += 0.25;
        }
        let settled = (0..20)
            .filter_map(|i| track.push(20.0 + f64::from(i) * 0.25, 2.0))
            .last();
        assert!(
            settled.is_some_and(|h| (h - 2.0).abs() < 0.05),
            "{settled:?}"
        );
    }

    #[test]
    fn weather_drift_is_no_floor_change() {
        let mut f = tower();
        let s = [0.6, 0.6, 0.9, 0.6, 0.6, 0.6];
        for i in 0..5 {
            f.update(f64::from(i), Evidence::Scores(&s));
        }
        // 1 hPa an hour (8.3 m an hour) for 40 minutes, as fast as weather goes.
        heights(&mut f, 5.0, 2400.0, |t| 50.0 + 8.3 * t / 3600.0);
        let f2 = floor_of(&f, "f2");
        assert!(f.floor_posterior()[f2] > 0.9, "{:?}", f.floor_posterior());
    }

    #[test]
    fn evidence_on_every_floor_walked_adds_up_to_one_offset() {
        // On each floor vision prefers the true floor only weakly (a margin
        // just over the gate) and every fourth frame an alike floor wins.
        // Alone, no floor gets near certain; with the heights, the evidence
        // of all three floors lands on one offset.
        let (mut with, mut without) = (tower(), tower());
        for k in 0..3usize {
            let t0 = 30.0 * k as f64;
            let h = 3.5 * k as f64;
            heights(&mut with, t0, 5.0, |_| h);
            for i in 0..20 {
                let mut s = [0.5f32; 6];
                let (right, wrong) = (2 * k, 2 * ((k + 1) % 3));
                s[if i % 4 == 0 { wrong } else { right }] = 0.56;
                let t = t0 + 5.0 + f64::from(i);
                with.observe_height(t, h);
                with.update(t, Evidence::Scores(&s));
                without.update(t, Evidence::Scores(&s));
            }
        }
        let f3 = floor_of(&with, "f3");
        let (p_with, p_without) = (with.floor_posterior()[f3], without.floor_posterior()[f3]);
        assert!(p_without < 0.9, "vision alone {p_without}");
        assert!(
            p_with > 0.98,
            "with heights {p_with}, vision alone {p_without}"
        );
        assert!(
            p_with - p_without > 0.2,
            "with heights {p_with}, vision alone {p_without}"
        );
    }

    #[test]
    fn without_floor_heights_it_is_vision_only() {
        let mut vision = filter(DecisionOptions::default());
        let mut unknown_heights = filter(DecisionOptions::default());
        heights(&mut unknown_heights, 0.0, 10.0, |t| t);
        assert!(!unknown_heights.follows_height());
        let s = scores(2, 0.8, 0.7);
        let mut a = Vec::new();
        let mut b = Vec::new();
        for i in 0..10 {
            a.push(vision.update(f64::from(i), Evidence::Scores(&s)));
            b.push(unknown_heights.update(f64::from(i), Evidence::Scores(&s)));
        }
        assert_eq!(a, b);
    }

    #[test]
    fn after_the_sensor_is_lost_it_decides_as_vision_alone_would_have() {
        // Both see the same frames; one also follows the barometer through a
        // ride, then loses it. From then on its beliefs and what it is sure
        // of are vision alone's, as if the sensor had never been there.
        let (mut vision, mut lost) = (tower(), tower());
        let f1 = [0.9f32, 0.6, 0.6, 0.6, 0.6, 0.6];
        let alike = [0.62f32, 0.5, 0.6, 0.5, 0.62, 0.5];
        let f3_stairs = [0.6f32, 0.6, 0.6, 0.6, 0.6, 0.9];
        let mut t = 0.0;
        let frame = |v: &mut DecisionFilter, l: &mut DecisionFilter, t: f64, s: &[f32]| {
            (
                v.update(t, Evidence::Scores(s)),
                l.update(t, Evidence::Scores(s)),
            )
        };
        for _ in 0..10 {
            lost.observe_height(t, 0.0);
            frame(&mut vision, &mut lost, t, &f1);
            t += 1.0;
        }
        heights(&mut lost, t, 6.0, |x| 7.0 * ((x - t) / 6.0).min(1.0));
        heights(&mut lost, t + 6.0, 6.0, |_| 7.0);
        t += 12.0;
        for _ in 0..5 {
            lost.observe_height(t, 7.0);
            frame(&mut vision, &mut lost, t, &alike);
            t += 1.0;
        }
        assert!(lost.follows_height());
        assert_ne!(lost.floor_posterior(), vision.floor_posterior());
        let heard = lost.announced().cloned();
        assert!(matches!(heard, Some(Target::Floor(_))), "{heard:?}");
        lost.lose_height();
        assert!(!lost.follows_height());
        let mut said = (Vec::new(), Vec::new());
        for i in 0..30 {
            let s = if i < 15 { &alike } else { &f3_stairs };
            let (v, l) = frame(&mut vision, &mut lost, t, s);
            said.0.extend(v.announce.map(|a| (t, a)));
            said.1.extend(l.announce.map(|a| (t, a)));
            assert_eq!(v.certain, l.certain, "{t} s");
            assert_eq!(v.best, l.best);
            assert_eq!(vision.posterior(), lost.posterior());
            assert_eq!(vision.floor_posterior(), lost.floor_posterior());
            assert_eq!(vision.area_posterior(), lost.area_posterior());
            t += 1.0;
        }
        // The floor vision alone never said is withdrawn first; then the
        // new place is said when vision alone says it.
        assert_eq!(
            said.1.first().map(|s| &s.1),
            Some(&Target::Unsure),
            "{said:?}"
        );
        let places = |v: &[(f64, Target)]| -> Vec<(f64, Target)> {
            v.iter()
                .filter(|s| matches!(s.1, Target::Place(_) | Target::Floor(_)))
                .cloned()
                .collect()
        };
        assert_eq!(places(&said.0), places(&said.1));
        assert_eq!(places(&said.0).len(), 1, "{said:?}");
    }

    proptest! {
        #[test]
        fn posterior_is_a_distribution(
            frames in proptest::collection::vec(proptest::option::of(proptest::collection::vec(-1.0f32..1.0, 4)), 1..30),
            gaps in proptest::collection::vec(0.0f64..5.0, 30),
        ) {
            let mut f = filter(DecisionOptions::default());
            let mut t = 0.0;
            for (s, g) in frames.iter().zip(&gaps) {
                t += g;
                let ev = s.as_deref().map_or(Evidence::Unusable, Evidence::Scores);
                let d = f.update(t, ev);
                for post in [f.posterior(), f.floor_posterior(), f.area_posterior()] {
                    let sum: f64 = post.iter().sum();
                    prop_assert!((sum - 1.0).abs() < 1e-9);
                }
                prop_assert!(d.probability >= d.runner_up_probability);
            }
        }
    }
}
