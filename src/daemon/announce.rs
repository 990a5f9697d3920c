//! From the decision's [`Target`] to the words said: the site's spoken place
//! names, the floor and area names derived from the labels, and the speech
//! templates.

use crate::recognizer::filter::{Hierarchy, Target};
use crate::recognizer::landmarks::{Site, spoken_name};
use crate::speech::{Templates, Utterance};

/// The names a site's announcements use.
#[derive(Debug, Clone)]
pub struct Announcer {
    templates: Templates,
    labels: Vec<String>,
    spoken: Vec<String>,
    hierarchy: Hierarchy,
}

impl Announcer {
    pub fn new(site: &Site, templates: Templates) -> Announcer {
        let labels: Vec<String> = site.places.iter().map(|p| p.label.clone()).collect();
        let hierarchy = Hierarchy::from_labels(&labels);
        Announcer {
            templates,
            spoken: site.places.iter().map(|p| p.spoken.clone()).collect(),
            labels,
            hierarchy,
        }
    }

    /// Before any site is loaded: no place to name.
    pub fn without_places(templates: Templates) -> Announcer {
        Announcer {
            templates,
            labels: Vec::new(),
            spoken: Vec::new(),
            hierarchy: Hierarchy::from_labels::<&str>(&[]),
        }
    }

    /// How many places the site has.
    pub fn place_count(&self) -> usize {
        self.labels.len()
    }

    /// Label of place `i` (empty if out of range).
    pub fn label(&self, i: u32) -> &str {
        self.labels.get(i as usize).map_or("", String::as_str)
    }

    /// How a target is named in events: the place label, `floor:<label>`,
    /// `area:<label>`, or None for "not sure".
    pub fn target_label(&self, target: &Target) -> Option<String> {
        match target {
            Target::Place(p) => Some(self.label(*p).to_owned()),
            Target::Floor(f) => self
                .hierarchy
                .floors
                .get(*f as usize)
                .map(|f| format!("floor:{f}")),
            Target::Area(a) => self
                .hierarchy
                .areas
                .get(*a as usize)
                .map(|a| format!("area:{a}")),
            Target::Unsure => None,
        }
    }

    /// The utterance announcing `target`, triggered by `frame`.
    pub fn utterance(&self, target: &Target, frame: Option<u64>) -> Utterance {
        let t = &self.templates;
        let label = self.target_label(target);
        let u = match target {
            Target::Place(p) => t.place(
                self.spoken.get(*p as usize).map_or("", String::as_str),
                frame,
            ),
            Target::Floor(f) => t.floor(
                &spoken_name(
                    self.hierarchy
                        .floors
                        .get(*f as usize)
                        .map_or("", String::as_str),
                ),
                frame,
            ),
            Target::Area(a) => t.area(
                &with_article(&spoken_name(
                    self.hierarchy
                        .areas
                        .get(*a as usize)
                        .map_or("", String::as_str),
                )),
                frame,
            ),
            Target::Unsure => t.unsure(frame),
        };
        match label {
            Some(l) => u.with_place(l),
            None => u,
        }
    }

    /// The answer to "where am I?": the last announcement again, or "not
    /// sure" if nothing was announced yet.
    pub fn repeat(&self, last: Option<&Target>, frame: Option<u64>) -> Utterance {
        match last {
            Some(Target::Place(p)) => self
                .templates
                .repeat(
                    self.spoken.get(*p as usize).map_or("", String::as_str),
                    frame,
                )
                .with_place(self.label(*p)),
            Some(other) => self.utterance(other, frame),
            None => self.templates.unsure(frame),
        }
    }
}

/// Words that name a kind of place on their own ("a hallway"); any other
/// last word is a qualifier and gets "area" ("central" -> "a central area").
const PLACE_NOUNS: &[&str] = &[
    "area",
    "room",
    "hall",
    "hallway",
    "corridor",
    "lobby",
    "office",
    "kitchen",
    "stairs",
    "staircase",
    "lounge",
    "classroom",
    "cafeteria",
    "auditorium",
    "entrance",
    "elevator",
    "lift",
    "toilet",
    "bathroom",
    "library",
    "shop",
    "store",
    "garage",
    "garden",
    "terrace",
    "space",
];

/// The spoken kind of area: "hallway" -> "a hallway", "elevator" -> "an
/// elevator", "central" -> "a central area".
pub fn with_article(name: &str) -> String {
    let last = name.rsplit(' ').next().unwrap_or("").to_lowercase();
    let noun = if PLACE_NOUNS.contains(&last.as_str()) {
        name.to_owned()
    } else {
        format!("{name} area")
    };
    let vowel = noun
        .chars()
        .next()
        .is_some_and(|c| "aeiouAEIOU".contains(c));
    format!("{} {noun}", if vowel { "an" } else { "a" })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recognizer::landmarks::tests::tiny_model;
    use crate::speech::SpeechSpec;

    fn announcer() -> Announcer {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        for l in ["floor10__hallway", "floor10__elevator", "floor2__hallway"] {
            site.add(l, None, "x".into(), vec![0.0, 1.0, 2.0, 3.0])
                .unwrap();
        }
        Announcer::new(&site, SpeechSpec::default().templates)
    }

    #[test]
    fn targets_become_sentences() {
        let a = announcer();
        assert_eq!(
            a.utterance(&Target::Place(0), Some(1)).text,
            "You are in floor 10, hallway"
        );
        let floor = a
            .hierarchy
            .floors
            .iter()
            .position(|f| f == "floor10")
            .unwrap() as u32;
        assert_eq!(
            a.utterance(&Target::Floor(floor), None).text,
            "You are on floor 10"
        );
        let elevator = a
            .hierarchy
            .areas
            .iter()
            .position(|f| f == "elevator")
            .unwrap() as u32;
        let u = a.utterance(&Target::Area(elevator), None);
        assert_eq!(u.text, "You are in an elevator");
        assert_eq!(u.place.as_deref(), Some("area:elevator"));
        assert_eq!(
            a.utterance(&Target::Unsure, None).text,
            "I am not sure where you are"
        );
    }

    #[test]
    fn repeat_says_the_last_place_or_not_sure() {
        let a = announcer();
        assert_eq!(
            a.repeat(Some(&Target::Place(2)), None).text,
            "You are in floor 2, hallway"
        );
        assert_eq!(a.repeat(None, None).text, "I am not sure where you are");
    }

    #[test]
    fn articles() {
        assert_eq!(with_article("hallway"), "a hallway");
        assert_eq!(with_article("open area"), "an open area");
        assert_eq!(with_article("elevator"), "an elevator");
        assert_eq!(with_article("central"), "a central area");
        assert_eq!(with_article("back"), "a back area");
        assert_eq!(with_article("printer room"), "a printer room");
    }
}
