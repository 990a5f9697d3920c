//! The temporal decision: from per-frame correlation scores to what the
//! daemon says, and when.
//!
//! A blind user acts on what they hear, so a wrong room said with confidence
//! is the worst failure. The filter therefore
//!
//! 1. fuses evidence over frames with a hidden Markov model over places
//!    (forward filtering): between frames `dt` apart the user stays put with
//!    probability `exp(-dt / dwell)` and otherwise moves to any place; each
//!    frame's likelihood of place `p` is `exp(sharpness · s_p)`, with `s_p` the
//!    best Pearson correlation of the frame with `p`'s landmarks. A frame that
//!    is dark, covered or blurred brings no evidence; time still passes, so the
//!    belief fades back towards "anywhere";
//! 2. names a place only when its posterior has stayed at or above
//!    `announce_probability` for `stable_seconds`;
//! 3. otherwise falls back to what is certain: the floor or the kind of area
//!    (the first and last parts of a `floor10__hallway` label), when their
//!    summed posterior clears the same bar;
//! 4. speaks on change only, never twice within `min_interval_seconds`, and
//!    says it is unsure (if configured) when nothing has been certain for
//!    `unsure_after_seconds`, at most every `unsure_repeat_seconds`.
//!
//! Invariants: no I/O, no clock: the caller passes each frame's timestamp, so
//! tests control time exactly. The posterior always sums to 1.

use serde::{Deserialize, Serialize};

use crate::config::InvalidValue;

/// Expected time in one place before moving on: a room or a stretch of
/// hallway takes tens of seconds to walk through.
pub const DEFAULT_DWELL_SECONDS: f64 = 20.0;
/// Likelihood sharpness: correlation differences of ~0.05 between places are
/// typical of a clear match, and exp(40 * 0.05) ~ 7x evidence per frame.
pub const DEFAULT_SHARPNESS: f64 = 40.0;
/// Frames closer than this are not independent evidence (a 15 fps camera
/// sees nearly the same picture 15 times a second): each frame's evidence is
/// weighted by `min(1, dt / evidence_seconds)`, so the belief gains the same
/// evidence per second at any frame rate. One second is the spacing of the
/// clips the decision was calibrated on.
pub const DEFAULT_EVIDENCE_SECONDS: f64 = 1.0;
pub const DEFAULT_ANNOUNCE_PROBABILITY: f64 = 0.9;
pub const DEFAULT_STABLE_SECONDS: f64 = 2.0;
pub const DEFAULT_MIN_INTERVAL_SECONDS: f64 = 4.0;
pub const DEFAULT_UNSURE_AFTER_SECONDS: f64 = 10.0;
pub const DEFAULT_UNSURE_REPEAT_SECONDS: f64 = 30.0;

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
    /// Posterior a place (or floor / area) needs before it is said.
    pub announce_probability: f64,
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
            announce_probability: DEFAULT_ANNOUNCE_PROBABILITY,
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
        if !(self.announce_probability > 0.5 && self.announce_probability < 1.0) {
            return Err(InvalidValue::new(
                "announce_probability",
                format!(
                    "is {}, must be in (0.5, 1): below 0.5 two places could both qualify",
                    self.announce_probability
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
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Hierarchy {
    pub floors: Vec<String>,
    pub areas: Vec<String>,
    /// Per place: (floor index, area index).
    pub of_place: Vec<(u32, u32)>,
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
            let floor = l.split("__").next().unwrap_or(l);
            let area = l.rsplit("__").next().unwrap_or(l);
            let f = index(&mut floors, floor);
            let a = index(&mut areas, area);
            of_place.push((f, a));
        }
        Hierarchy {
            floors,
            areas,
            of_place,
        }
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

/// HMM forward filter plus the speaking policy.
#[derive(Debug, Clone)]
pub struct DecisionFilter {
    spec: DecisionOptions,
    hierarchy: Hierarchy,
    posterior: Vec<f64>,
    last_t: Option<f64>,
    candidate: Option<(Target, f64)>,
    announced: Option<Target>,
    last_announcement_t: Option<f64>,
    uncertain_since: Option<f64>,
}

impl DecisionFilter {
    pub fn new(spec: &DecisionSpec, hierarchy: Hierarchy) -> DecisionFilter {
        let n = hierarchy.of_place.len().max(1);
        DecisionFilter {
            spec: spec.0.clone(),
            hierarchy,
            posterior: vec![1.0 / n as f64; n],
            last_t: None,
            candidate: None,
            announced: None,
            last_announcement_t: None,
            uncertain_since: None,
        }
    }

    pub fn posterior(&self) -> &[f64] {
        &self.posterior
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
        let n = self.posterior.len();
        self.posterior.iter_mut().for_each(|p| *p = 1.0 / n as f64);
        self.last_t = None;
        self.candidate = None;
        self.announced = None;
        self.uncertain_since = None;
    }

    /// Fold in one frame at time `t` (seconds, non-decreasing).
    pub fn update(&mut self, t: f64, evidence: Evidence<'_>) -> Decision {
        let dt = self
            .last_t
            .map_or(f64::INFINITY, |last| (t - last).max(0.0));
        self.last_t = Some(t);
        self.predict(dt);
        if let Evidence::Scores(scores) = evidence {
            let weight = (dt / self.spec.evidence_seconds).min(1.0);
            self.correct(scores, weight);
        }
        let (best, probability, runner_up_probability) = self.top_two();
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

    /// Transition: stay with probability exp(-dt/dwell), else uniform.
    fn predict(&mut self, dt: f64) {
        let n = self.posterior.len() as f64;
        let stay = (-dt / self.spec.dwell_seconds).exp();
        let moved = (1.0 - stay) / n;
        for p in &mut self.posterior {
            *p = stay * *p + moved;
        }
    }

    /// Bayes: multiply by exp(weight · sharpness · score), normalise (in log
    /// space relative to the best score, so no overflow).
    fn correct(&mut self, scores: &[f32], weight: f64) {
        let max = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        if !max.is_finite() {
            return;
        }
        let mut total = 0.0;
        for (p, &s) in self.posterior.iter_mut().zip(scores) {
            *p *= (weight * self.spec.sharpness * f64::from(s - max)).exp();
            total += *p;
        }
        if total > 0.0 && total.is_finite() {
            self.posterior.iter_mut().for_each(|p| *p /= total);
        } else {
            let n = self.posterior.len() as f64;
            self.posterior.iter_mut().for_each(|p| *p = 1.0 / n);
        }
    }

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

    fn certain_target(&self, best: u32, probability: f64) -> Target {
        let bar = self.spec.announce_probability;
        if probability >= bar {
            return Target::Place(best);
        }
        if self.spec.fallback {
            let h = &self.hierarchy;
            let mut floors = vec![0.0; h.floors.len()];
            let mut areas = vec![0.0; h.areas.len()];
            for (p, &(f, a)) in self.posterior.iter().zip(&h.of_place) {
                floors[f as usize] += p;
                areas[a as usize] += p;
            }
            let argmax = |v: &[f64]| {
                v.iter()
                    .enumerate()
                    .fold((0usize, f64::NEG_INFINITY), |b, (i, &x)| {
                        if x > b.1 { (i, x) } else { b }
                    })
            };
            let (f, pf) = argmax(&floors);
            let (a, pa) = argmax(&areas);
            // A floor says more than a kind of area in a tower of alike floors.
            if pf >= bar && h.floors.len() > 1 {
                return Target::Floor(f as u32);
            }
            if pa >= bar && h.areas.len() > 1 {
                return Target::Area(a as u32);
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
        if t - since < self.spec.stable_seconds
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
        let frames = vec![Some(scores(2, 0.9, 0.7)); 10];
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
    fn a_single_wrong_frame_is_not_announced() {
        let mut f = filter(DecisionOptions::default());
        let mut frames = vec![Some(scores(0, 0.9, 0.7)); 8];
        frames[5] = Some(scores(3, 0.9, 0.7));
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
        let mut frames = vec![Some(scores(0, 0.9, 0.7)); 4];
        frames.extend(vec![Some(scores(1, 0.9, 0.7)); 10]);
        let said = feed(&mut f, 0.0, &frames);
        assert_eq!(said.len(), 2, "{said:?}");
        assert_eq!(said[1].1, Target::Place(1));
        assert!(said[1].0 - said[0].0 >= 6.0);
    }

    #[test]
    fn ambiguous_places_fall_back_to_the_floor() {
        // floor2's hallway and stairs look the same; floor 1 clearly not.
        let mut f = filter(DecisionOptions::default());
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
        let mut f = filter(DecisionOptions::default());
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
            ..DecisionOptions::default()
        };
        let mut f = filter(opts);
        let frames = vec![Some(vec![0.9, 0.5, 0.9, 0.5]); 15];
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
        let mut frames = vec![Some(scores(1, 0.9, 0.6)); 5];
        frames.extend(vec![None; 30]);
        let said = feed(&mut f, 0.0, &frames);
        assert_eq!(said.first().map(|s| s.1.clone()), Some(Target::Place(1)));
        assert_eq!(said.last().map(|s| s.1.clone()), Some(Target::Unsure));
    }

    #[test]
    fn evidence_per_second_does_not_depend_on_the_frame_rate() {
        let mut slow = filter(DecisionOptions::default());
        let mut fast = filter(DecisionOptions::default());
        let s = scores(2, 0.8, 0.75);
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
                let sum: f64 = f.posterior().iter().sum();
                prop_assert!((sum - 1.0).abs() < 1e-9);
                prop_assert!(d.probability >= d.runner_up_probability);
            }
        }
    }
}
