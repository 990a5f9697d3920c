//! How a place is worded: the sentences around the names ([`Templates`],
//! from the language table with the `[speech]` overrides: "You are in
//! {place}"), and the language-neutral name a site stores for a label
//! ([`spoken_name`]: "floor10__hallway" -> "floor 10, hallway"). The words
//! of each language, and how a label becomes its floor and area phrases,
//! are [`super::language`]'s.
//!
//! Invariants: pure functions of their text (no I/O, no state); a template
//! accepts only its own placeholders, so a config typo is an error at load
//! time and never a sentence that says "{plac}"; a value is inserted
//! verbatim (braces in a place name are not placeholders).

use super::language::Language;
use super::{Utterance, UtteranceKind};
use crate::options::InvalidValue;

/// "floor10__hallway" -> "floor 10, hallway"; "basement3__food_corner" ->
/// "basement 3, food corner": the double underscore separates levels of the
/// name, single underscores are spaces, and a number glued to a word is
/// split off. The language-neutral name a site stores for a place enrolled
/// without `--name`; what is said is [`Language::spoken_name`], which
/// translates the floor and kind words.
pub fn spoken_name(label: &str) -> String {
    label
        .split("__")
        .filter(|p| !p.is_empty())
        .map(part_words)
        .collect::<Vec<_>>()
        .join(", ")
}

/// One level of a label as words: "floor10" -> "floor 10", "food_corner"
/// -> "food corner".
pub fn part_words(part: &str) -> String {
    let words = part.replace(['_', '-'], " ");
    let mut out = String::new();
    let mut prev: Option<char> = None;
    for c in words.chars() {
        if let Some(p) = prev
            && p.is_alphabetic()
            && c.is_ascii_digit()
        {
            out.push(' ');
        }
        out.push(c);
        prev = Some(c);
    }
    out.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// A placeholder a template may contain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placeholder {
    /// `{place}`: the spoken name of the recognised place.
    Place,
    /// `{floor}`: the spoken name of the floor.
    Floor,
    /// `{area}`: the kind of area, with its article ("a hallway").
    Area,
    /// `{count}`: a number, e.g. of enrolled places.
    Count,
}

impl Placeholder {
    const ALL: [Placeholder; 4] = [
        Placeholder::Place,
        Placeholder::Floor,
        Placeholder::Area,
        Placeholder::Count,
    ];

    fn name(self) -> &'static str {
        match self {
            Placeholder::Place => "place",
            Placeholder::Floor => "floor",
            Placeholder::Area => "area",
            Placeholder::Count => "count",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Piece {
    Text(String),
    Slot(Placeholder),
}

/// A parsed message template.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Template {
    source: String,
    pieces: Vec<Piece>,
}

impl Template {
    /// Parse `source` for the config key `key`. Every placeholder in
    /// `allowed` must appear at least once and no other may appear.
    pub fn parse(key: &str, source: &str, allowed: &[Placeholder]) -> Result<Self, InvalidValue> {
        let invalid = |problem: String| InvalidValue::new(key, format!("is {source:?}: {problem}"));
        let allowed_list = || -> String {
            if allowed.is_empty() {
                "this message takes no placeholders".into()
            } else {
                let names: Vec<_> = allowed
                    .iter()
                    .map(|p| format!("{{{}}}", p.name()))
                    .collect();
                format!("allowed: {}", names.join(", "))
            }
        };
        if source.trim().is_empty() {
            return Err(invalid("it is empty, so nothing would be said".into()));
        }
        let mut pieces = Vec::new();
        let mut text = String::new();
        let mut chars = source.char_indices().peekable();
        while let Some((at, c)) = chars.next() {
            match c {
                '{' if chars.peek().map(|&(_, n)| n) == Some('{') => {
                    chars.next();
                    text.push('{');
                }
                '}' if chars.peek().map(|&(_, n)| n) == Some('}') => {
                    chars.next();
                    text.push('}');
                }
                '{' => {
                    let rest = &source[at + 1..];
                    let Some(end) = rest.find('}') else {
                        return Err(invalid(format!(
                            "`{{` at byte {at} is never closed (write `{{{{` for a literal brace)"
                        )));
                    };
                    let name = &rest[..end];
                    let Some(ph) = Placeholder::ALL.into_iter().find(|p| p.name() == name) else {
                        return Err(invalid(format!(
                            "unknown placeholder {{{name}}}; {}",
                            allowed_list()
                        )));
                    };
                    if !allowed.contains(&ph) {
                        return Err(invalid(format!(
                            "placeholder {{{name}}} is not available here; {}",
                            allowed_list()
                        )));
                    }
                    if !text.is_empty() {
                        pieces.push(Piece::Text(std::mem::take(&mut text)));
                    }
                    pieces.push(Piece::Slot(ph));
                    // Skip the name and the closing brace.
                    for _ in 0..name.chars().count() + 1 {
                        chars.next();
                    }
                }
                '}' => {
                    return Err(invalid(format!(
                        "unmatched `}}` at byte {at} (write `}}}}` for a literal brace)"
                    )));
                }
                c => text.push(c),
            }
        }
        if !text.is_empty() {
            pieces.push(Piece::Text(text));
        }
        for required in allowed {
            if !pieces.contains(&Piece::Slot(*required)) {
                return Err(invalid(format!("it must contain {{{}}}", required.name())));
            }
        }
        Ok(Template {
            source: source.to_owned(),
            pieces,
        })
    }

    /// A template that is `text` as written, with no placeholders.
    fn literal(text: &str) -> Self {
        Template {
            source: text.to_owned(),
            pieces: vec![Piece::Text(text.to_owned())],
        }
    }

    /// The template as written in the config.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Fill the placeholders; `value` is used for every one of them (each
    /// template accepts at most one kind).
    pub fn render(&self, value: &str) -> String {
        let mut out = String::new();
        for piece in &self.pieces {
            match piece {
                Piece::Text(t) => out.push_str(t),
                Piece::Slot(_) => out.push_str(value),
            }
        }
        out
    }
}

/// Every message the daemon says, parsed and checked, and the language
/// whose words fill them ([`Language::spoken_name`], [`Language::floor_phrase`],
/// [`Language::area_phrase`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Templates {
    /// The language of the sentences and of the names put into them.
    pub language: Language,
    pub place: Template,
    pub floor: Template,
    pub area: Template,
    pub unsure: Template,
    pub camera_lost: Template,
    pub camera_back: Template,
    pub no_site: Template,
    pub site_busy: Template,
    pub started: Template,
    pub louder: Template,
    pub quieter: Template,
    pub faster: Template,
    pub slower: Template,
    pub loudest: Template,
    pub quietest: Template,
    pub fastest: Template,
    pub slowest: Template,
    pub paused: Template,
    pub resumed: Template,
    pub no_camera: Template,
    pub site_broken: Template,
    pub camera_working: Template,
    pub places_count: Template,
    pub one_place: Template,
}

/// Every sentence: its config key (the [`SpeechOptions`](super::SpeechOptions)
/// field), its field in
/// [`Sentences`](super::language::Sentences) and
/// [`Templates`], and the placeholders it must contain.
macro_rules! for_each_sentence {
    ($m:ident) => {
        $m! {
            place: template, [Placeholder::Place];
            floor: floor_template, [Placeholder::Floor];
            area: area_template, [Placeholder::Area];
            unsure: unsure_template, [];
            camera_lost: camera_lost_template, [];
            camera_back: camera_back_template, [];
            no_site: no_site_template, [];
            site_busy: site_busy_template, [];
            started: started_template, [];
            louder: louder_template, [];
            quieter: quieter_template, [];
            faster: faster_template, [];
            slower: slower_template, [];
            loudest: loudest_template, [];
            quietest: quietest_template, [];
            fastest: fastest_template, [];
            slowest: slowest_template, [];
            paused: paused_template, [];
            resumed: resumed_template, [];
            no_camera: no_camera_template, [];
            site_broken: site_broken_template, [];
            camera_working: camera_working_template, [];
            places_count: places_count_template, [Placeholder::Count];
            one_place: one_place_template, [];
        }
    };
}
pub(super) use for_each_sentence;

impl Templates {
    /// The sentences of `language`, each replaced by `override_of(key)` when
    /// that returns one (`key` is the config key, e.g. `"floor_template"`).
    /// Errors name the key and the text.
    pub fn new<'a>(
        language: Language,
        override_of: impl Fn(&str) -> Option<&'a str>,
    ) -> Result<Templates, InvalidValue> {
        let sentences = language.sentences();
        macro_rules! build {
            ($($field:ident: $key:ident, [$($ph:expr),*];)*) => {
                Templates {
                    language,
                    $($field: Template::parse(
                        stringify!($key),
                        override_of(stringify!($key)).unwrap_or(sentences.$field),
                        &[$($ph),*],
                    )?,)*
                }
            };
        }
        Ok(for_each_sentence!(build))
    }

    /// The config keys of every sentence, in [`Templates`]' order.
    pub fn keys() -> Vec<&'static str> {
        macro_rules! keys {
            ($($field:ident: $key:ident, [$($ph:expr),*];)*) => {
                vec![$(stringify!($key)),*]
            };
        }
        for_each_sentence!(keys)
    }

    /// Every sentence with its config key, in [`Templates`]' order.
    pub fn all(&self) -> Vec<(&'static str, &Template)> {
        macro_rules! all {
            ($($field:ident: $key:ident, [$($ph:expr),*];)*) => {
                vec![$((stringify!($key), &self.$field)),*]
            };
        }
        for_each_sentence!(all)
    }

    /// English templates built without parsing, for
    /// [`SpeechSpec::default`](super::SpeechSpec::default)'s unreachable
    /// fallback: a sentence that failed to parse would be said as written.
    pub(super) fn fallback() -> Self {
        let sentences = Language::En.sentences();
        macro_rules! literal {
            ($($field:ident: $key:ident, [$($ph:expr),*];)*) => {
                Templates {
                    language: Language::En,
                    $($field: Template::parse(stringify!($key), sentences.$field, &[$($ph),*])
                        .unwrap_or_else(|_| Template::literal(sentences.$field)),)*
                }
            };
        }
        for_each_sentence!(literal)
    }

    /// "You are in {place}", triggered by `frame`.
    pub fn place(&self, place: &str, frame: Option<u64>) -> Utterance {
        Utterance::new(UtteranceKind::Place, self.place.render(place))
            .with_place(place)
            .with_frame(frame)
    }

    /// The place again, on request: same text, kind [`UtteranceKind::Repeat`].
    pub fn repeat(&self, place: &str, frame: Option<u64>) -> Utterance {
        Utterance::new(UtteranceKind::Repeat, self.place.render(place))
            .with_place(place)
            .with_frame(frame)
    }

    /// "You are on {floor}": the coarse answer; `floor` is already a
    /// [`Language::floor_phrase`].
    pub fn floor(&self, floor: &str, frame: Option<u64>) -> Utterance {
        Utterance::new(UtteranceKind::Floor, self.floor.render(floor))
            .with_place(floor)
            .with_frame(frame)
    }

    /// "You are in a hallway": the kind of area; `area` is already a
    /// [`Language::area_phrase`], with its article.
    pub fn area(&self, area: &str, frame: Option<u64>) -> Utterance {
        Utterance::new(UtteranceKind::Area, self.area.render(area))
            .with_place(area)
            .with_frame(frame)
    }

    /// "I am not sure where you are".
    pub fn unsure(&self, frame: Option<u64>) -> Utterance {
        Utterance::new(UtteranceKind::Unsure, self.unsure.render("")).with_frame(frame)
    }

    fn fixed(kind: UtteranceKind, template: &Template) -> Utterance {
        Utterance::new(kind, template.render(""))
    }

    /// The camera stopped delivering frames.
    pub fn camera_lost(&self) -> Utterance {
        Self::fixed(UtteranceKind::CameraLost, &self.camera_lost)
    }

    /// The camera is back.
    pub fn camera_back(&self) -> Utterance {
        Self::fixed(UtteranceKind::CameraBack, &self.camera_back)
    }

    /// There is no usable site yet.
    pub fn no_site(&self) -> Utterance {
        Self::fixed(UtteranceKind::NoSite, &self.no_site)
    }

    /// The site is there but being changed; the daemon waits for it.
    pub fn site_busy(&self) -> Utterance {
        Self::fixed(UtteranceKind::SiteBusy, &self.site_busy)
    }

    /// The start cue, once recognition runs: "Ready".
    pub fn started(&self) -> Utterance {
        Self::fixed(UtteranceKind::Started, &self.started)
    }

    /// A button raised the volume: "Louder".
    pub fn louder(&self) -> Utterance {
        Self::fixed(UtteranceKind::Louder, &self.louder)
    }

    /// A button lowered the volume: "Quieter".
    pub fn quieter(&self) -> Utterance {
        Self::fixed(UtteranceKind::Quieter, &self.quieter)
    }

    /// A button raised the rate: "Faster".
    pub fn faster(&self) -> Utterance {
        Self::fixed(UtteranceKind::Faster, &self.faster)
    }

    /// A button lowered the rate: "Slower".
    pub fn slower(&self) -> Utterance {
        Self::fixed(UtteranceKind::Slower, &self.slower)
    }

    /// The volume is at its maximum: "Loudest".
    pub fn loudest(&self) -> Utterance {
        Self::fixed(UtteranceKind::Loudest, &self.loudest)
    }

    /// The volume is at its minimum: "Quietest".
    pub fn quietest(&self) -> Utterance {
        Self::fixed(UtteranceKind::Quietest, &self.quietest)
    }

    /// The rate is at its maximum: "Fastest".
    pub fn fastest(&self) -> Utterance {
        Self::fixed(UtteranceKind::Fastest, &self.fastest)
    }

    /// The rate is at its minimum: "Slowest".
    pub fn slowest(&self) -> Utterance {
        Self::fixed(UtteranceKind::Slowest, &self.slowest)
    }

    /// Announcements are paused: "Announcements paused".
    pub fn paused(&self) -> Utterance {
        Self::fixed(UtteranceKind::Paused, &self.paused)
    }

    /// Announcements are on again: "Announcements on".
    pub fn resumed(&self) -> Utterance {
        Self::fixed(UtteranceKind::Resumed, &self.resumed)
    }

    /// The camera cannot be opened at start: "No camera".
    pub fn no_camera(&self) -> Utterance {
        Self::fixed(UtteranceKind::NoCamera, &self.no_camera)
    }

    /// A site exists but fails to load: "The places could not be loaded"
    /// (no site at all is [`Templates::no_site`]).
    pub fn site_broken(&self) -> Utterance {
        Self::fixed(UtteranceKind::SiteBroken, &self.site_broken)
    }

    /// Part of the spoken status: "Camera working".
    pub fn camera_working(&self) -> Utterance {
        Self::fixed(UtteranceKind::CameraWorking, &self.camera_working)
    }

    /// Part of the spoken status: "12 places enrolled", or the `one_place`
    /// sentence ("1 place enrolled") when `count` is 1.
    pub fn places_count(&self, count: usize) -> Utterance {
        let text = if count == 1 {
            self.one_place.render("")
        } else {
            self.places_count.render(&count.to_string())
        };
        Utterance::new(UtteranceKind::PlacesCount, text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::speech::SpeechSpec;

    #[test]
    fn spoken_names_from_labels() {
        assert_eq!(spoken_name("floor10__hallway"), "floor 10, hallway");
        assert_eq!(
            spoken_name("basement3__food_corner"),
            "basement 3, food corner"
        );
        assert_eq!(spoken_name("kitchen"), "kitchen");
        assert_eq!(spoken_name("floor2__lift_buttons"), "floor 2, lift buttons");
    }

    #[test]
    fn english_names_match_the_stored_names() {
        // An English site enrolled without names says what it stores.
        for label in ["floor10__hallway", "basement3__food_corner", "kitchen"] {
            assert_eq!(Language::En.spoken_name(label), spoken_name(label));
        }
    }

    #[test]
    fn every_language_parses_and_overrides_replace_one_sentence() {
        for lang in Language::ALL {
            let t = Templates::new(lang, |_| None).unwrap();
            assert_eq!(t.language, lang);
            assert_eq!(t.all().len(), Templates::keys().len());
            assert_eq!(t.place.source(), lang.sentences().place);
        }
        let t = Templates::new(Language::Es, |key| {
            (key == "template").then_some("Aquí: {place}")
        })
        .unwrap();
        assert_eq!(t.place("la cocina", None).text, "Aquí: la cocina");
        assert_eq!(t.unsure(None).text, "No sé bien dónde estás");
        let err = Templates::new(Language::De, |key| {
            (key == "places_count_template").then_some("Orte")
        })
        .unwrap_err();
        assert!(
            err.to_string()
                .contains("`places_count_template` is \"Orte\": it must contain {count}"),
            "{err}"
        );
    }

    #[test]
    fn new_sentences_and_their_kinds() {
        let t = SpeechSpec::default().templates;
        let cases = [
            (t.started(), "Ready", UtteranceKind::Started),
            (t.louder(), "Louder", UtteranceKind::Louder),
            (t.quieter(), "Quieter", UtteranceKind::Quieter),
            (t.faster(), "Faster", UtteranceKind::Faster),
            (t.slower(), "Slower", UtteranceKind::Slower),
            (t.loudest(), "Loudest", UtteranceKind::Loudest),
            (t.quietest(), "Quietest", UtteranceKind::Quietest),
            (t.fastest(), "Fastest", UtteranceKind::Fastest),
            (t.slowest(), "Slowest", UtteranceKind::Slowest),
            (t.paused(), "Announcements paused", UtteranceKind::Paused),
            (t.resumed(), "Announcements on", UtteranceKind::Resumed),
            (t.no_camera(), "No camera", UtteranceKind::NoCamera),
            (
                t.site_broken(),
                "The places could not be loaded",
                UtteranceKind::SiteBroken,
            ),
            (
                t.camera_working(),
                "Camera working",
                UtteranceKind::CameraWorking,
            ),
            (
                t.places_count(12),
                "12 places enrolled",
                UtteranceKind::PlacesCount,
            ),
            (
                t.places_count(1),
                "1 place enrolled",
                UtteranceKind::PlacesCount,
            ),
            (
                t.places_count(0),
                "0 places enrolled",
                UtteranceKind::PlacesCount,
            ),
        ];
        for (u, text, kind) in cases {
            assert_eq!((u.text.as_str(), u.kind), (text, kind));
        }
        let fr = Templates::new(Language::Fr, |_| None).unwrap();
        assert_eq!(fr.places_count(3).text, "3 lieux enregistrés");
        assert_eq!(fr.places_count(1).text, "1 lieu enregistré");
    }

    #[test]
    fn template_rendering() {
        let render = |src: &str, value: &str| {
            Template::parse("t", src, &[Placeholder::Place])
                .unwrap()
                .render(value)
        };
        assert_eq!(
            render("You are in {place}", "the kitchen"),
            "You are in the kitchen"
        );
        assert_eq!(render("{place}", "hall"), "hall");
        assert_eq!(render("{place}, {place}!", "hall"), "hall, hall!");
        assert_eq!(render("{{{place}}} ok", "x"), "{x} ok");
        assert_eq!(
            render("Estás en {place}", "la cocina"),
            "Estás en la cocina"
        );
        // The value is inserted verbatim: braces in a place name are not placeholders.
        assert_eq!(render("In {place}", "{floor}"), "In {floor}");
    }

    #[test]
    fn utterances_from_templates() {
        let spec = SpeechSpec::default();
        let u = spec.templates.place("the kitchen", Some(120));
        assert_eq!(u.text, "You are in the kitchen");
        assert_eq!(u.kind, UtteranceKind::Place);
        assert_eq!(u.place.as_deref(), Some("the kitchen"));
        assert_eq!(u.frame, Some(120));
        assert_eq!(
            spec.templates.floor("the second floor", None).text,
            "You are on the second floor"
        );
        assert_eq!(
            spec.templates.unsure(Some(3)).text,
            "I am not sure where you are"
        );
        assert_eq!(spec.templates.camera_lost().kind, UtteranceKind::CameraLost);
        assert_eq!(spec.templates.camera_back().text, "Camera back");
        assert_eq!(
            spec.templates.repeat("the hall", None).kind,
            UtteranceKind::Repeat
        );
    }

    #[test]
    fn fallback_templates_render_like_the_defaults() {
        let parsed = SpeechSpec::default().templates;
        let fallback = Templates::fallback();
        assert_eq!(
            fallback.place.render("the hall"),
            parsed.place.render("the hall")
        );
        assert_eq!(
            fallback.floor.render("floor 2"),
            parsed.floor.render("floor 2")
        );
        assert_eq!(fallback.unsure.render(""), parsed.unsure.render(""));
        assert_eq!(fallback, parsed);
    }

    proptest::proptest! {
        /// Any text without braces is a valid no-placeholder template that
        /// renders to itself.
        #[test]
        fn brace_free_text_renders_verbatim(s in "[^{}]{1,40}") {
            proptest::prop_assume!(!s.trim().is_empty());
            let t = Template::parse("t", &s, &[]).unwrap();
            proptest::prop_assert_eq!(t.render("ignored"), s);
        }

        /// Parsing never panics, whatever the input.
        #[test]
        fn parse_never_panics(s in ".{0,40}") {
            let _ = Template::parse("t", &s, &[Placeholder::Place]);
        }
    }
}
