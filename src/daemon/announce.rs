//! From the decision's [`Target`] to the words said: which place, floor or
//! area of the site a target is, worded in the templates' language
//! ([`crate::speech::language`]: the floor and area phrases derived from the
//! labels) and put into its sentences.
//!
//! A place's name is the site's name for it in the templates' language
//! (`names.toml`, [`crate::recognizer::names`]) if it gives one, else the
//! one the site stores, except that a name the site derived from the label
//! at enrolment (the language-neutral
//! [`spoken_name`], "floor 10, hallway") is derived again in the
//! templates' language ("planta 10, pasillo"): a name a helper gave
//! (`--name "la cocina"`) is said as given.

use crate::recognizer::filter::{Hierarchy, Target};
use crate::recognizer::landmarks::Site;
use crate::speech::wording::spoken_name;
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
        let language = templates.language;
        let spoken = site
            .places
            .iter()
            .map(|p| {
                if let Some(name) = site.names.get(language.code(), &p.label) {
                    name.to_owned()
                } else if p.spoken == spoken_name(&p.label) {
                    language.spoken_name(&p.label)
                } else {
                    p.spoken.clone()
                }
            })
            .collect();
        Announcer {
            templates,
            spoken,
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
                &t.language.floor_phrase(
                    self.hierarchy
                        .floors
                        .get(*f as usize)
                        .map_or("", String::as_str),
                ),
                frame,
            ),
            Target::Area(a) => t.area(
                &t.language.area_phrase(
                    self.hierarchy
                        .areas
                        .get(*a as usize)
                        .map_or("", String::as_str),
                ),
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
    fn derived_names_follow_the_language_given_names_do_not() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        site.add(
            "floor10__hallway",
            None,
            "x".into(),
            vec![0.0, 1.0, 2.0, 3.0],
        )
        .unwrap();
        site.add(
            "floor10__kitchen",
            Some("la cocina grande"),
            "x".into(),
            vec![0.0, 1.0, 2.0, 3.0],
        )
        .unwrap();
        let options = crate::speech::SpeechOptions {
            language: "es".into(),
            ..Default::default()
        };
        let a = Announcer::new(&site, options.validate().unwrap().templates);
        assert_eq!(
            a.utterance(&Target::Place(0), None).text,
            "Estás en planta 10, pasillo"
        );
        assert_eq!(
            a.utterance(&Target::Place(1), None).text,
            "Estás en la cocina grande"
        );
        assert_eq!(
            a.utterance(&Target::Floor(0), None).text,
            "Estás en la planta 10"
        );
        assert_eq!(
            a.utterance(&Target::Area(0), None).text,
            "Estás en un pasillo"
        );
        assert_eq!(
            a.utterance(&Target::Area(1), None).text,
            "Estás en una cocina"
        );
    }

    #[test]
    fn a_name_the_site_gives_in_the_language_wins() {
        let dir = tempfile::tempdir().unwrap();
        let mut site = Site::create(dir.path(), tiny_model(), false).unwrap();
        site.add(
            "floor1__kitchen",
            Some("the kitchen"),
            "x".into(),
            vec![0.0, 1.0, 2.0, 3.0],
        )
        .unwrap();
        site.names.set("de", "floor1__kitchen", "der Küche");
        let templates = |language: &str| {
            crate::speech::SpeechOptions {
                language: language.into(),
                ..Default::default()
            }
            .validate()
            .unwrap()
            .templates
        };
        let de = Announcer::new(&site, templates("de"));
        assert_eq!(
            de.utterance(&Target::Place(0), None).text,
            "Sie sind hier: der Küche"
        );
        // No German name in another language: the place's own.
        let fr = Announcer::new(&site, templates("fr"));
        assert!(
            fr.utterance(&Target::Place(0), None)
                .text
                .ends_with("the kitchen")
        );
    }
}
