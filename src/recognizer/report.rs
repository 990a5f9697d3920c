//! The site report (`roomsense landmarks check`): which places the daemon
//! will confuse, from the enrolment alone. Each walk (clip) of each place is
//! held out in turn and its frames matched against everything else, as a
//! second visit would be (the cross-clip protocol, on the site itself): per
//! place, how often a held-out frame names it (1-NN over the site's Pearson
//! gallery), how often its floor, what it is taken for instead, and what to
//! do about it.
//!
//! Pure: the caller says which clip each landmark came from.

use std::collections::{BTreeMap, BTreeSet};

use super::landmarks::{Level, Site};
use super::matcher::{QueryScratch, class_scores};

/// Below this share of held-out frames named right, a place is weak.
pub const WEAK: f64 = 0.5;
/// Fewer landmarks than this is too few views of a place.
pub const FEW_VIEWS: usize = 5;

/// One place's line of the report.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaceReport {
    pub label: String,
    pub landmarks: usize,
    pub clips: usize,
    /// Held-out frames (0 when the place has one clip: nothing to hold out).
    pub tested: usize,
    /// Share of them named as this place / on its floor.
    pub place_right: f64,
    pub floor_right: f64,
    /// The places its held-out frames were taken for, most often first.
    pub confused_with: Vec<(String, usize)>,
    pub advice: Vec<String>,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq)]
pub struct SiteReport {
    pub places: Vec<PlaceReport>,
    /// Pairs of floors whose alike places (the same kind of area) are taken
    /// for each other, with how many held-out frames crossed, most first.
    pub alike_floors: Vec<((String, String), usize)>,
    pub tested: usize,
    pub place_right: f64,
    pub floor_right: f64,
}

fn share(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

/// Held-out outcomes per place.
#[derive(Debug, Clone, Default)]
struct Tally {
    tested: usize,
    right: usize,
    floor_right: usize,
    confused: BTreeMap<usize, usize>,
}

/// The report of `site`, whose landmark `i` came from clip `clips[i]`.
pub fn report(site: &Site, clips: &[String]) -> SiteReport {
    let gallery = site.gallery();
    let n = site.places.len();
    let mut clip_sets: Vec<BTreeSet<&str>> = vec![BTreeSet::new(); n];
    for (l, clip) in site.landmarks.iter().zip(clips) {
        clip_sets[l.place as usize].insert(clip);
    }
    let mut tally = vec![Tally::default(); n];
    let mut crossings: BTreeMap<(String, String), usize> = BTreeMap::new();
    let (mut scratch, mut scores, mut per_class) =
        (QueryScratch::default(), Vec::new(), Vec::new());
    for (i, l) in site.landmarks.iter().enumerate() {
        let p = l.place as usize;
        if clip_sets[p].len() < 2 {
            continue;
        }
        gallery.correlations(&l.descriptor, &mut scratch, &mut scores);
        // Held out: every landmark of the same walk.
        for (s, clip) in scores.iter_mut().zip(clips) {
            if *clip == clips[i] {
                *s = -2.0;
            }
        }
        class_scores(&scores, gallery.classes(), n, &mut per_class);
        // The best class; ties to the lower index.
        let best = (0..n).fold(0, |b, c| if per_class[c] > per_class[b] { c } else { b });
        let t = &mut tally[p];
        t.tested += 1;
        let (truth, named) = (&site.places[p].label, &site.places[best].label);
        if best == p {
            t.right += 1;
        } else {
            *t.confused.entry(best).or_default() += 1;
        }
        if Level::Floor.of(truth) == Level::Floor.of(named) {
            t.floor_right += 1;
        } else if Level::Area.of(truth) == Level::Area.of(named) {
            let (a, b) = (
                Level::Floor.of(truth).to_owned(),
                Level::Floor.of(named).to_owned(),
            );
            *crossings
                .entry(if a < b { (a, b) } else { (b, a) })
                .or_default() += 1;
        }
    }
    let counts = site.counts();
    let places = (0..n)
        .map(|p| place_report(site, p, counts[p], clip_sets[p].len(), &tally[p]))
        .collect();
    let mut alike_floors: Vec<((String, String), usize)> = crossings.into_iter().collect();
    alike_floors.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let tested = tally.iter().map(|t| t.tested).sum();
    SiteReport {
        places,
        alike_floors,
        tested,
        place_right: share(tally.iter().map(|t| t.right).sum(), tested),
        floor_right: share(tally.iter().map(|t| t.floor_right).sum(), tested),
    }
}

fn place_report(site: &Site, p: usize, landmarks: usize, clips: usize, t: &Tally) -> PlaceReport {
    let label = site.places[p].label.clone();
    let mut confused_with: Vec<(String, usize)> = t
        .confused
        .iter()
        .map(|(&c, &k)| (site.places[c].label.clone(), k))
        .collect();
    confused_with.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut advice = Vec::new();
    if clips < 2 {
        advice.push(format!(
            "only one walk of {label} is enrolled, so nothing tells how a second visit goes: walk it again, the other way"
        ));
    }
    if landmarks < FEW_VIEWS {
        advice.push(format!(
            "{label} has {landmarks} views: enrol more of it (a slower walk, or --every 1)"
        ));
    }
    let place_right = share(t.right, t.tested);
    if t.tested > 0
        && place_right < WEAK
        && let Some((other, _)) = confused_with.first()
    {
        if Level::Area.of(other) == Level::Area.of(&label)
            && Level::Floor.of(other) != Level::Floor.of(&label)
        {
            advice.push(format!(
                "{label} is taken for {other} (alike floors): enrol what tells them apart (signs, notices, the lift lobby)"
            ));
        } else {
            advice.push(format!(
                "{label} is taken for {other}: enrol its distinctive views, and walk it in the other direction"
            ));
        }
    }
    PlaceReport {
        label,
        landmarks,
        clips,
        tested: t.tested,
        place_right,
        floor_right: share(t.floor_right, t.tested),
        confused_with,
        advice,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recognizer::landmarks::tests::tiny_model;

    #[test]
    fn alike_floors_and_one_walk_places_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        let mut clips = Vec::new();
        // Two hallways that look alike, each walked twice (the second walk
        // of each nearer the other floor's first); a kitchen walked once; a
        // distinct lobby walked twice.
        for (label, walk, d) in [
            ("floor10__hallway", "a", [1.0, 0.0, 2.0, 0.5]),
            ("floor10__hallway", "b", [1.0, 0.0, 2.0, 0.8]),
            ("floor12__hallway", "c", [1.0, 0.0, 2.0, 0.55]),
            ("floor12__hallway", "d", [1.0, 0.0, 2.0, 0.85]),
            ("floor1__kitchen", "e", [0.0, 3.0, 0.0, 1.0]),
            ("floor1__lobby", "f", [3.0, 1.0, 0.0, 0.0]),
            ("floor1__lobby", "g", [3.0, 1.1, 0.0, 0.0]),
        ] {
            site.add(label, None, format!("{walk}#0"), d.to_vec())
                .unwrap();
            clips.push(walk.to_owned());
        }
        let r = report(&site, &clips);
        let by = |l: &str| r.places.iter().find(|p| p.label == l).unwrap();
        assert_eq!(by("floor1__lobby").place_right, 1.0);
        assert_eq!(by("floor1__kitchen").tested, 0);
        assert!(by("floor1__kitchen").advice[0].contains("only one walk"));
        assert_eq!(r.tested, 6);
        let hall = by("floor10__hallway");
        assert_eq!(hall.place_right, 0.0, "{hall:?}");
        assert_eq!(hall.confused_with[0].0, "floor12__hallway");
        assert!(
            hall.advice.iter().any(|a| a.contains("alike floors")),
            "{hall:?}"
        );
        assert_eq!(
            r.alike_floors[0].0,
            ("floor10".to_owned(), "floor12".to_owned())
        );
    }
}
