//! How a place is worded, all in one place: the names spoken for labels
//! ([`spoken_name`]: "floor10__hallway" -> "floor 10, hallway"), the kind of
//! area with its article ([`area_words`]: "an elevator", "a central area"),
//! and the sentences around them ([`Templates`], from the `[speech]`
//! templates: "You are in {place}").
//!
//! Invariants: pure functions of their text (no I/O, no state); a template
//! accepts only its own placeholders, so a config typo is an error at load
//! time and never a sentence that says "{plac}"; a value is inserted
//! verbatim (braces in a place name are not placeholders).

use super::{Utterance, UtteranceKind};
use crate::options::InvalidValue;

/// "floor10__hallway" -> "floor 10, hallway"; "basement3__food_corner" ->
/// "basement 3, food corner": the double underscore separates levels of the
/// name, single underscores are spaces, and a number glued to a word is split off.
pub fn spoken_name(label: &str) -> String {
    label
        .split("__")
        .filter(|p| !p.is_empty())
        .map(|part| {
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
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// How a floor is spoken: its label's [`spoken_name`] ("floor10" -> "floor
/// 10").
pub fn floor_words(label: &str) -> String {
    spoken_name(label)
}

/// How the kind of area is spoken: its label's [`spoken_name`] with an
/// article, and "area" after a qualifier ("elevator" -> "an elevator",
/// "central" -> "a central area").
pub fn area_words(label: &str) -> String {
    with_article(&spoken_name(label))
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

/// A placeholder a template may contain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placeholder {
    /// `{place}`: the spoken name of the recognised place.
    Place,
    /// `{floor}`: the spoken name of the floor.
    Floor,
    /// `{area}`: the kind of area, with its article ("a hallway").
    Area,
}

impl Placeholder {
    const ALL: [Placeholder; 3] = [Placeholder::Place, Placeholder::Floor, Placeholder::Area];

    fn name(self) -> &'static str {
        match self {
            Placeholder::Place => "place",
            Placeholder::Floor => "floor",
            Placeholder::Area => "area",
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

/// Every message the daemon says, parsed and checked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Templates {
    pub place: Template,
    pub floor: Template,
    pub area: Template,
    pub unsure: Template,
    pub camera_lost: Template,
    pub camera_back: Template,
    pub no_site: Template,
    pub site_busy: Template,
}

impl Templates {
    /// Literal templates that need no parsing, for
    /// [`SpeechSpec::default`](super::SpeechSpec::default)'s unreachable fallback.
    pub(super) fn fallback() -> Self {
        let fixed = |s: &str, slot: Option<Placeholder>| {
            let mut pieces = vec![Piece::Text(s.to_owned())];
            pieces.extend(slot.map(Piece::Slot));
            Template {
                source: s.to_owned(),
                pieces,
            }
        };
        Templates {
            place: fixed("You are in ", Some(Placeholder::Place)),
            floor: fixed("You are on ", Some(Placeholder::Floor)),
            area: fixed("You are in ", Some(Placeholder::Area)),
            unsure: fixed("I am not sure where you are", None),
            camera_lost: fixed("Camera lost", None),
            camera_back: fixed("Camera back", None),
            no_site: fixed("No places are enrolled", None),
            site_busy: fixed("Places are being updated", None),
        }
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

    /// "You are on {floor}": the coarse answer.
    pub fn floor(&self, floor: &str, frame: Option<u64>) -> Utterance {
        Utterance::new(UtteranceKind::Floor, self.floor.render(floor))
            .with_place(floor)
            .with_frame(frame)
    }

    /// "You are in a hallway": the kind of area; `area` already carries
    /// its article.
    pub fn area(&self, area: &str, frame: Option<u64>) -> Utterance {
        Utterance::new(UtteranceKind::Area, self.area.render(area))
            .with_place(area)
            .with_frame(frame)
    }

    /// "I am not sure where you are".
    pub fn unsure(&self, frame: Option<u64>) -> Utterance {
        Utterance::new(UtteranceKind::Unsure, self.unsure.render("")).with_frame(frame)
    }

    /// The camera stopped delivering frames.
    pub fn camera_lost(&self) -> Utterance {
        Utterance::new(UtteranceKind::CameraLost, self.camera_lost.render(""))
    }

    /// The camera is back.
    pub fn camera_back(&self) -> Utterance {
        Utterance::new(UtteranceKind::CameraBack, self.camera_back.render(""))
    }

    /// There is no usable site yet.
    pub fn no_site(&self) -> Utterance {
        Utterance::new(UtteranceKind::NoSite, self.no_site.render(""))
    }

    /// The site is there but being changed; the daemon waits for it.
    pub fn site_busy(&self) -> Utterance {
        Utterance::new(UtteranceKind::SiteBusy, self.site_busy.render(""))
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
    fn articles() {
        assert_eq!(with_article("hallway"), "a hallway");
        assert_eq!(with_article("open area"), "an open area");
        assert_eq!(with_article("elevator"), "an elevator");
        assert_eq!(with_article("central"), "a central area");
        assert_eq!(with_article("back"), "a back area");
        assert_eq!(with_article("printer room"), "a printer room");
    }

    #[test]
    fn floors_and_areas_are_worded_from_their_labels() {
        assert_eq!(floor_words("floor10"), "floor 10");
        assert_eq!(floor_words("basement3"), "basement 3");
        assert_eq!(area_words("elevator"), "an elevator");
        assert_eq!(area_words("food_corner"), "a food corner area");
        assert_eq!(area_words("printer_room"), "a printer room");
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
