//! One frame through the whole recognition: quality gate, dense SIFT and
//! descriptor (the [`Describer`] that enrolment and the evaluation use too),
//! correlation with every landmark, best score per place, and the temporal
//! decision. The daemon's recognizer thread (`run`, `replay`, `demo`) goes
//! through this code; the sequence evaluation replays the same decision
//! filter on per-frame scores of the same descriptors.
//!
//! Invariant: no I/O and no threads; [`Recognizer::process`] cannot fail.

use std::ops::Range;
use std::time::Instant;

use super::buildings::{BuildingSearch, Search};
use super::describe::Describer;
use super::filter::{Decision, DecisionFilter, DecisionOptions, DecisionSpec, Evidence, Hierarchy};
use super::landmarks::Site;
use super::matcher::{Gallery, QueryScratch, add_class_scores};
use crate::features::dsift::DsiftSpec;
use crate::frame::Frame;
use crate::pressure::{PressureSample, height_between};
use crate::recognizer::quality::{FrameQuality, QualitySpec};

/// Seconds one frame spent in each stage.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameTimings {
    pub quality: f64,
    /// Dense SIFT and encoding.
    pub describe: f64,
    /// Correlation with every landmark, per-place scores, decision.
    pub matching: f64,
}

impl FrameTimings {
    pub fn total(&self) -> f64 {
        self.quality + self.describe + self.matching
    }
}

/// What one frame produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Recognition {
    pub seq: u64,
    /// Seconds since the source started.
    pub t: f64,
    pub quality: FrameQuality,
    /// The best-correlated place of this frame alone and its correlation
    /// (None for an unusable frame or an empty site).
    pub best: Option<Scored>,
    /// The runner-up place and its correlation (of the places searched:
    /// with `one_building`, that building's and those of no building).
    pub runner_up: Option<Scored>,
    /// The temporal filter's state and what to say.
    pub decision: Decision,
    pub timings: FrameTimings,
    /// Matched against the building the wearer is in alone, not the whole
    /// site (a site of several buildings, see [`super::buildings`]).
    pub one_building: bool,
}

/// A site's landmarks, ready to match, and the temporal decision.
#[derive(Debug)]
pub struct Recognizer {
    site: Site,
    scales: Vec<DsiftSpec>,
    gallery: Gallery,
    filter: DecisionFilter,
    describer: Describer,
    descriptor: Vec<f32>,
    scratch: QueryScratch,
    scores: Vec<f32>,
    per_place: Vec<f32>,
    /// A site of several buildings: which one to match against, and the
    /// gallery's rows grouped by building.
    partition: Option<Partition>,
    /// The last frame's picture and what it matched, to know a repeat.
    previous: Option<Previous>,
    /// The barometer's zero: the first reading since the sensor (re)started.
    pressure_zero: Option<f64>,
    /// The last height relative to that zero (m).
    height_m: Option<f64>,
}

impl Recognizer {
    pub fn new(mut site: Site, decision: &DecisionSpec, quality: QualitySpec) -> Recognizer {
        let scales = site.model.scales();
        // Matching needs the gallery alone: the landmarks' f32 descriptors
        // (2x its size) are not kept beside it.
        let mut gallery = site.take_gallery();
        let labels: Vec<&str> = site.places.iter().map(|p| p.label.as_str()).collect();
        let lead = building_lead(decision.options());
        let partition =
            BuildingSearch::new(site.buildings.of_places(&labels), lead).map(|search| {
                // Each building's rows together, then those of no building.
                let others = site.buildings.0.len();
                let rows = gallery.group_rows(others + 1, |c| {
                    search.of_place()[c as usize].map_or(others, |b| b as usize)
                });
                Partition { search, rows }
            });
        // Floors the site knows the height of let a barometer move the floor belief.
        let hierarchy = Hierarchy::from_labels(&labels).with_floor_heights(&site.floor_heights);
        let filter = DecisionFilter::new(decision, hierarchy);
        Recognizer {
            site,
            scales,
            gallery,
            filter,
            describer: Describer::new(quality),
            descriptor: Vec::new(),
            scratch: QueryScratch::default(),
            scores: Vec::new(),
            per_place: Vec::new(),
            partition,
            previous: None,
            pressure_zero: None,
            height_m: None,
        }
    }

    /// Swap in a reloaded site; the temporal belief starts afresh because
    /// place indices may have changed.
    pub fn replace_site(&mut self, site: Site, decision: &DecisionSpec) {
        let (zero, height) = (self.pressure_zero, self.height_m);
        *self = Recognizer::new(site, decision, self.describer.quality());
        // The sensor runs on: heights keep their zero.
        self.pressure_zero = zero;
        self.height_m = height;
    }

    /// A barometer reading (its `t` on the frames' clock): converted to a
    /// height against the first reading since the sensor started and given
    /// to the decision filter, which moves the floor belief on a settled
    /// ride when the site knows its floors' heights. Call it, in time
    /// order, for every reading up to a frame's time before processing the
    /// frame. Non-finite readings are ignored.
    pub fn observe_pressure(&mut self, sample: PressureSample) {
        if !(sample.t.is_finite() && sample.hpa.is_finite() && sample.hpa > 0.0) {
            return;
        }
        let zero = *self.pressure_zero.get_or_insert(sample.hpa);
        let height = height_between(zero, sample.hpa);
        self.height_m = Some(height);
        self.filter.observe_height(sample.t, height);
    }

    /// The barometer is gone: floors are vision's alone again, and the next
    /// reading (a restarted sensor) is the new zero.
    pub fn lose_pressure(&mut self) {
        self.pressure_zero = None;
        self.height_m = None;
        self.filter.lose_height();
    }

    /// How many buildings the frames are matched one at a time among (None:
    /// the whole site every frame).
    pub fn buildings(&self) -> Option<usize> {
        self.partition.as_ref().map(|p| p.rows.len() - 1)
    }

    /// The height (m) of the last barometer reading relative to the first,
    /// None without a sensor.
    pub fn height_m(&self) -> Option<f64> {
        self.height_m
    }

    /// Forget the temporal belief (after the camera was lost).
    pub fn reset(&mut self) {
        self.filter.reset();
        // The wearer may have walked into another building meanwhile.
        if let Some(p) = &mut self.partition {
            p.search.reset();
        }
        // After a loss the same picture is news to the fresh belief.
        self.previous = None;
    }

    /// Recognise one frame.
    pub fn process(&mut self, frame: &Frame) -> Recognition {
        let t = frame.captured_at.as_secs_f64();
        let t0 = Instant::now();
        // The same picture seen twice is one observation: counted twice, a
        // view that looks like another floor became certain (arm64 under
        // emulation recognised frames twice while the camera showed one).
        if let Some(previous) = &self.previous
            && previous.is(frame)
        {
            let (best, runner_up) = (previous.best, previous.runner_up);
            let decision = self.filter.hold(t);
            return Recognition {
                seq: frame.seq,
                t,
                quality: FrameQuality::Repeat,
                best,
                runner_up,
                decision,
                timings: FrameTimings {
                    quality: t0.elapsed().as_secs_f64(),
                    ..FrameTimings::default()
                },
                one_building: false,
            };
        }
        let quality = self.describer.assess(&frame.gray);
        let t1 = Instant::now();
        let mut timings = FrameTimings {
            quality: (t1 - t0).as_secs_f64(),
            ..FrameTimings::default()
        };
        if !quality.is_ok() || self.gallery.is_empty() {
            let decision = self.filter.update(t, Evidence::Unusable);
            timings.matching = t1.elapsed().as_secs_f64();
            // A covered lens repeats its black exactly, and the belief must
            // go on fading: only a usable picture's repeat is held.
            self.previous = None;
            return Recognition {
                seq: frame.seq,
                t,
                quality,
                best: None,
                runner_up: None,
                decision,
                timings,
                one_building: false,
            };
        }
        self.describer.describe(
            &self.site.model,
            &self.scales,
            &frame.gray,
            &mut self.descriptor,
        );
        let t2 = Instant::now();
        let searched = self.match_descriptor();
        let (best, runner_up) = top_two(&self.per_place);
        let decision = self.filter.update(t, Evidence::Scores(&self.per_place));
        timings.describe = (t2 - t1).as_secs_f64();
        timings.matching = t2.elapsed().as_secs_f64();
        self.remember(frame, best, runner_up);
        Recognition {
            seq: frame.seq,
            t,
            quality,
            best,
            runner_up,
            decision,
            timings,
            one_building: searched != Search::All,
        }
    }

    /// The frame's descriptor against the landmarks: its best correlation
    /// per place into `per_place` (-1 for a place not searched).
    fn match_descriptor(&mut self) -> Search {
        let searched = self
            .partition
            .as_mut()
            .map_or(Search::All, |p| p.search.next_search());
        let all = self.gallery.len();
        let rows: [Range<usize>; 2] = match (searched, &self.partition) {
            // The building's rows, then those of places no building holds.
            (Search::Building(b), Some(p)) => {
                [p.rows[b as usize].clone(), p.rows[p.rows.len() - 1].clone()]
            }
            _ => [0..all, all..all],
        };
        self.scores.clear();
        self.gallery.correlations_of_rows(
            &rows,
            &self.descriptor,
            &mut self.scratch,
            &mut self.scores,
        );
        self.per_place.clear();
        self.per_place.resize(self.site.places.len(), -1.0);
        let mut scores = &self.scores[..];
        for r in rows {
            let (these, rest) = scores.split_at(r.len());
            add_class_scores(these, &self.gallery.classes()[r], &mut self.per_place);
            scores = rest;
        }
        if let Some(p) = &mut self.partition {
            p.search.observe(searched, &self.per_place);
        }
        searched
    }

    /// Keeps the frame's picture (in the buffer of the one before) to know
    /// a repeat of it.
    fn remember(&mut self, frame: &Frame, best: Option<Scored>, runner_up: Option<Scored>) {
        let p = self.previous.get_or_insert_with(Previous::default);
        p.dimensions = frame.gray.dimensions();
        p.pixels.clone_from(frame.gray.as_raw());
        (p.best, p.runner_up) = (best, runner_up);
    }
}

/// How far a building's best place must lead the others' for a frame to be
/// matched against it alone: the decision's largest full margin, beyond
/// which no gate of the filter tells the two searches apart
/// ([`super::buildings`]).
pub fn building_lead(o: &DecisionOptions) -> f32 {
    o.full_margin
        .max(o.area_full_margin)
        .max(o.height_full_margin) as f32
}

/// Which building a frame is matched against, and each building's rows of
/// the gallery (the last range: the rows of places no building holds,
/// matched with every building).
#[derive(Debug)]
struct Partition {
    search: BuildingSearch,
    rows: Vec<Range<usize>>,
}

/// The last frame's picture and what it matched.
#[derive(Debug, Default)]
struct Previous {
    dimensions: (u32, u32),
    pixels: Vec<u8>,
    best: Option<Scored>,
    runner_up: Option<Scored>,
}

impl Previous {
    /// Whether `frame` shows this picture again, pixel for pixel.
    fn is(&self, frame: &Frame) -> bool {
        self.dimensions == frame.gray.dimensions() && self.pixels == *frame.gray.as_raw()
    }
}

/// A place index and its score.
pub type Scored = (u32, f32);

/// The two best (index, score) pairs.
fn top_two(scores: &[f32]) -> (Option<Scored>, Option<Scored>) {
    let mut best: Option<Scored> = None;
    let mut second: Option<Scored> = None;
    for (i, &s) in scores.iter().enumerate() {
        let cand = (i as u32, s);
        if best.is_none_or(|b| s > b.1) {
            second = best;
            best = Some(cand);
        } else if second.is_none_or(|b| s > b.1) {
            second = Some(cand);
        }
    }
    (best, second)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::pressure::pressure_at_hpa;
    use crate::recognizer::landmarks::tests::tiny_model;

    fn two_floor_recognizer(dir: &std::path::Path) -> Recognizer {
        let mut site = Site::create(dir, tiny_model(), false).unwrap();
        site.add(
            "floor1__hallway",
            None,
            "a".into(),
            vec![0.5, 0.1, 0.2, 0.3],
        )
        .unwrap();
        site.add(
            "floor2__hallway",
            None,
            "b".into(),
            vec![0.1, 0.5, 0.2, 0.3],
        )
        .unwrap();
        site.floor_heights = [("floor1".to_owned(), 0.0), ("floor2".to_owned(), 3.6)].into();
        let decision = DecisionOptions::default().validate().unwrap();
        Recognizer::new(site, &decision, QualitySpec::default())
    }

    fn feed(r: &mut Recognizer, t0: f64, seconds: f64, height_m: f64) {
        let mut t = t0;
        while t < t0 + seconds {
            r.observe_pressure(PressureSample {
                t,
                hpa: pressure_at_hpa(100.0 + height_m),
            });
            t += 0.25;
        }
    }

    #[test]
    fn pressure_becomes_height_against_the_first_reading_and_a_lost_sensor_is_vision_only() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = two_floor_recognizer(dir.path());
        assert_eq!(r.height_m(), None);
        assert!(!r.filter.follows_height());
        feed(&mut r, 0.0, 5.0, 0.0);
        assert!(r.filter.follows_height());
        assert!(r.height_m().unwrap().abs() < 1e-9);
        feed(&mut r, 5.0, 5.0, 3.6);
        assert!((r.height_m().unwrap() - 3.6).abs() < 1e-6);
        // Non-finite readings are ignored.
        r.observe_pressure(PressureSample {
            t: 10.0,
            hpa: f64::NAN,
        });
        assert!((r.height_m().unwrap() - 3.6).abs() < 1e-6);
        // A reloaded site keeps the sensor's zero.
        let site = r.site.clone();
        r.replace_site(site, &DecisionOptions::default().validate().unwrap());
        feed(&mut r, 10.0, 1.0, 3.6);
        assert!((r.height_m().unwrap() - 3.6).abs() < 1e-6);
        // Lost: vision only, and the sensor's next reading is the new zero.
        r.lose_pressure();
        assert!(!r.filter.follows_height());
        assert_eq!(r.height_m(), None);
        feed(&mut r, 20.0, 1.0, 3.6);
        assert!(r.height_m().unwrap().abs() < 1e-9);
    }

    #[test]
    fn without_floor_heights_the_filter_does_not_follow_the_barometer() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = two_floor_recognizer(dir.path());
        let mut site = r.site.clone();
        site.floor_heights.clear();
        r.replace_site(site, &DecisionOptions::default().validate().unwrap());
        feed(&mut r, 0.0, 5.0, 0.0);
        assert!(!r.filter.follows_height());
        // The height is still known (for the events file).
        assert!(r.height_m().is_some());
    }

    fn textured_frame(seq: u64, t: f64, salt: u32) -> Frame {
        let mut x = 0x9e37_79b9_u32 ^ salt;
        let gray = image::GrayImage::from_fn(320, 180, |_, _| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            image::Luma([(x >> 24) as u8])
        });
        Frame {
            seq,
            captured_at: std::time::Duration::from_secs_f64(t),
            gray,
        }
    }

    #[test]
    fn the_picture_before_again_is_a_repeat_and_no_observation() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = two_floor_recognizer(dir.path());
        let first = r.process(&textured_frame(0, 0.0, 1));
        assert_eq!(first.quality, FrameQuality::Ok);
        let again = r.process(&textured_frame(1, 1.0, 1));
        assert_eq!(again.quality, FrameQuality::Repeat);
        // The same picture matches the same, and the belief did not move.
        assert_eq!((again.best, again.runner_up), (first.best, first.runner_up));
        assert_eq!(again.decision.probability, first.decision.probability);
        let other = r.process(&textured_frame(2, 2.0, 2));
        assert_eq!(other.quality, FrameQuality::Ok);
        // A black frame again and again is unusable each time: the belief fades.
        let black = |seq, t| Frame {
            seq,
            captured_at: std::time::Duration::from_secs_f64(t),
            gray: image::GrayImage::new(320, 180),
        };
        let dark = r.process(&black(10, 10.0));
        let darker = r.process(&black(11, 20.0));
        assert!(matches!(darker.quality, FrameQuality::Dark { .. }));
        assert!(darker.decision.probability <= dark.decision.probability);
        // After a loss the belief starts afresh, and the picture is news to it.
        r.reset();
        let back = r.process(&textured_frame(3, 3.0, 2));
        assert_eq!(back.quality, FrameQuality::Ok);
    }

    #[test]
    fn a_site_of_buildings_matches_the_one_the_wearer_is_in_and_follows_the_wearer_out() {
        use crate::recognizer::buildings::{Buildings, CHECK_EVERY, LOCK_FRAMES};
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        let mut describer = Describer::new(QualitySpec::default());
        let scales = site.model.scales();
        // Two frames of each place (alternated, so none repeats the one before).
        let places = ["n1__hall", "n2__hall", "s1__hall", "lobby"];
        for (i, place) in places.iter().enumerate() {
            for salt in [10 * i as u32 + 1, 10 * i as u32 + 2] {
                let mut d = Vec::new();
                let frame = textured_frame(0, 0.0, salt);
                describer.describe(&site.model, &scales, &frame.gray, &mut d);
                site.add(place, None, format!("#{salt}"), d).unwrap();
            }
        }
        let whole_site = site.clone();
        site.buildings = Buildings(
            [
                ("north".to_owned(), vec!["n1".to_owned(), "n2".to_owned()]),
                ("south".to_owned(), vec!["s1".to_owned()]),
            ]
            .into(),
        );
        // The tiny model's descriptors all correlate highly: a lead of
        // 1e-4 (the decision's largest full margin) tells its places apart.
        let decision = DecisionOptions {
            min_margin: 0.0,
            full_margin: 1e-4,
            area_min_margin: 0.0,
            area_full_margin: 1e-4,
            height_min_margin: 0.0,
            height_full_margin: 1e-4,
            ..DecisionOptions::default()
        }
        .validate()
        .unwrap();
        let mut parted = Recognizer::new(site, &decision, QualitySpec::default());
        let mut whole = Recognizer::new(whole_site, &decision, QualitySpec::default());
        assert!(whole.partition.is_none());
        let mut seq = 0;
        let mut walk = |parted: &mut Recognizer, whole: &mut Recognizer, salts: &[u32]| {
            salts
                .iter()
                .map(|&salt| {
                    seq += 1;
                    let frame = textured_frame(seq, seq as f64, salt);
                    let (a, b) = (parted.process(&frame), whole.process(&frame));
                    (a.one_building, a.best.map(|x| x.0), b.best.map(|x| x.0))
                })
                .collect::<Vec<_>>()
        };
        // In the north: the whole site until three frames agree, then the
        // north alone (and the lobby), the whole site every tenth frame.
        let north: Vec<u32> = (0..30).map(|i| [1, 12][i % 2]).collect();
        let seen = walk(&mut parted, &mut whole, &north);
        let one: Vec<bool> = seen.iter().map(|x| x.0).collect();
        assert!(one[..LOCK_FRAMES as usize].iter().all(|&x| !x));
        let checks = one
            .iter()
            .skip(LOCK_FRAMES as usize)
            .filter(|&&x| !x)
            .count();
        assert_eq!(checks, (30 - LOCK_FRAMES as usize) / CHECK_EVERY as usize);
        // Its places score as the whole site's search gives them.
        assert!(seen.iter().all(|x| x.1 == x.2), "{seen:?}");
        assert_eq!(parted.partition.as_ref().unwrap().search.kept(), Some(0));
        // Walked into the south: the next check lets go, and three frames
        // later the south is the one searched.
        let south: Vec<u32> = (0..(CHECK_EVERY + LOCK_FRAMES) as usize)
            .map(|i| [21, 22][i % 2])
            .collect();
        let seen = walk(&mut parted, &mut whole, &south);
        assert_eq!(parted.partition.as_ref().unwrap().search.kept(), Some(1));
        assert_eq!(seen.last().unwrap().1, Some(2));
        // The lobby, of no building, is matched with every building.
        // (and, saying nothing of the building, is no reason to let go).
        let lobby: Vec<u32> = (0..CHECK_EVERY as usize).map(|i| [31, 32][i % 2]).collect();
        let seen = walk(&mut parted, &mut whole, &lobby);
        assert!(seen.iter().all(|x| x.1 == Some(3)), "{seen:?}");
        assert!(
            seen.iter().any(|x| x.0) && seen.iter().any(|x| !x.0),
            "{seen:?}"
        );
        assert_eq!(parted.partition.as_ref().unwrap().search.kept(), Some(1));
        // A lost camera: the whole site again.
        parted.reset();
        let seen = walk(&mut parted, &mut whole, &[21]);
        assert!(!seen[0].0);
    }

    #[test]
    fn top_two_orders_scores() {
        assert_eq!(top_two(&[0.1, 0.7, 0.3]), (Some((1, 0.7)), Some((2, 0.3))));
        assert_eq!(top_two(&[0.5]), (Some((0, 0.5)), None));
        assert_eq!(top_two(&[]), (None, None));
    }
}
