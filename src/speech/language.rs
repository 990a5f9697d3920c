//! The language tables: every sentence the daemon says, and how a place
//! label is worded, for each shipped language ([`Language`]: en, es, de, fr),
//! chosen by `[speech] language`.
//!
//! The data are Rust consts rather than embedded files: a table is checked
//! by the compiler (every language has every sentence, a kind of area has a
//! form in every language), it costs no parsing or error path at start, and
//! the tests below and `tests/languages.rs` render and speak all of it.
//!
//! A label names levels separated by `__` (`floor10__hallway`,
//! `basement3__food_corner`); the first part is the floor, the last the kind
//! of area. Three forms are derived from it:
//! - [`Language::spoken_name`], the place's name for `{place}`: the floor's
//!   and the kind's bare words ("planta 10, pasillo");
//! - [`Language::floor_phrase`], for `{floor}`;
//! - [`Language::area_phrase`], for `{area}`: the kind with the article
//!   (and case) the language's area template needs ("un pasillo").
//!
//! # Where grammar decides the preposition
//! - `{floor}`: in German and French the preposition depends on the noun
//!   (de "auf Etage 10" but "im Untergeschoss 3"; fr "à l'étage 10" but
//!   "au sous-sol 3"), so their floor phrase carries it and their floor
//!   sentence has none ("Sie sind {floor}", "Vous êtes {floor}"). English
//!   and Spanish keep it in the sentence ("You are on {floor}", "Estás en
//!   {floor}" with the article in the phrase: "la planta 10").
//! - `{area}`: every language keeps the preposition in the sentence and the
//!   phrase carries the article in the case that preposition governs (de
//!   "in" + dative: "Sie sind in einem Flur", "in der Essensausgabe").
//! - `{place}` is a name, possibly one a helper typed ("the kitchen"), so
//!   the German and French sentences introduce it rather than inflect it
//!   ("Sie sind hier: {place}", "Vous êtes ici : {place}").
//!
//! A `*_template` override replaces the sentence only: an override of the
//! German or French floor sentence gets the phrase with its preposition.
//!
//! Invariants: pure data and pure functions (no I/O); every kind of area
//! in [`KINDS`] has a bare name and a phrase in every language; an unknown
//! floor or kind word is spoken verbatim inside the language's fallback
//! phrase, never dropped.

use super::wording::part_words;

/// A shipped language.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Language {
    /// English, the default.
    En,
    /// Spanish (Spain); informal "tú".
    Es,
    /// German; formal "Sie".
    De,
    /// French; formal "vous".
    Fr,
}

/// Every sentence of a language, as a template (see
/// [`super::wording::Template`] for the placeholders each takes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sentences {
    /// A recognised place; contains `{place}`.
    pub place: &'static str,
    /// Only the floor is known; contains `{floor}`.
    pub floor: &'static str,
    /// Only the kind of area is known; contains `{area}`.
    pub area: &'static str,
    pub unsure: &'static str,
    pub camera_lost: &'static str,
    pub camera_back: &'static str,
    pub no_site: &'static str,
    pub site_busy: &'static str,
    pub started: &'static str,
    pub louder: &'static str,
    pub quieter: &'static str,
    pub faster: &'static str,
    pub slower: &'static str,
    pub loudest: &'static str,
    pub quietest: &'static str,
    pub fastest: &'static str,
    pub slowest: &'static str,
    pub paused: &'static str,
    pub resumed: &'static str,
    pub no_camera: &'static str,
    pub site_broken: &'static str,
    pub camera_working: &'static str,
    /// The number of enrolled places; contains `{count}`.
    pub places_count: &'static str,
    /// Said instead of `places_count` when exactly one place is enrolled.
    pub one_place: &'static str,
}

const EN: Sentences = Sentences {
    place: "You are in {place}",
    floor: "You are on {floor}",
    area: "You are in {area}",
    unsure: "I am not sure where you are",
    camera_lost: "Camera lost",
    camera_back: "Camera back",
    no_site: "No places are enrolled",
    site_busy: "Places are being updated",
    started: "Ready",
    louder: "Louder",
    quieter: "Quieter",
    faster: "Faster",
    slower: "Slower",
    loudest: "Loudest",
    quietest: "Quietest",
    fastest: "Fastest",
    slowest: "Slowest",
    paused: "Announcements paused",
    resumed: "Announcements on",
    no_camera: "No camera",
    site_broken: "The places could not be loaded",
    camera_working: "Camera working",
    places_count: "{count} places enrolled",
    one_place: "1 place enrolled",
};

const ES: Sentences = Sentences {
    place: "Estás en {place}",
    floor: "Estás en {floor}",
    area: "Estás en {area}",
    unsure: "No sé bien dónde estás",
    camera_lost: "Cámara perdida",
    camera_back: "Cámara recuperada",
    no_site: "No hay lugares registrados",
    site_busy: "Los lugares se están actualizando",
    started: "Listo",
    louder: "Más alto",
    quieter: "Más bajo",
    faster: "Más rápido",
    slower: "Más lento",
    loudest: "Volumen máximo",
    quietest: "Volumen mínimo",
    fastest: "Velocidad máxima",
    slowest: "Velocidad mínima",
    paused: "Avisos en pausa",
    resumed: "Avisos activados",
    no_camera: "Sin cámara",
    site_broken: "No se pudieron cargar los lugares",
    camera_working: "Cámara funcionando",
    places_count: "{count} lugares registrados",
    one_place: "1 lugar registrado",
};

const DE: Sentences = Sentences {
    place: "Sie sind hier: {place}",
    floor: "Sie sind {floor}",
    area: "Sie sind in {area}",
    unsure: "Ich weiß nicht genau, wo Sie sind",
    camera_lost: "Kamera verloren",
    camera_back: "Kamera wieder da",
    no_site: "Keine Orte eingelernt",
    site_busy: "Die Orte werden gerade aktualisiert",
    started: "Bereit",
    louder: "Lauter",
    quieter: "Leiser",
    faster: "Schneller",
    slower: "Langsamer",
    loudest: "Maximale Lautstärke",
    quietest: "Minimale Lautstärke",
    fastest: "Höchste Geschwindigkeit",
    slowest: "Niedrigste Geschwindigkeit",
    paused: "Ansagen pausiert",
    resumed: "Ansagen an",
    no_camera: "Keine Kamera",
    site_broken: "Die Orte konnten nicht geladen werden",
    camera_working: "Kamera funktioniert",
    places_count: "{count} Orte eingelernt",
    one_place: "1 Ort eingelernt",
};

const FR: Sentences = Sentences {
    place: "Vous êtes ici : {place}",
    floor: "Vous êtes {floor}",
    area: "Vous êtes dans {area}",
    unsure: "Je ne sais pas bien où vous êtes",
    camera_lost: "Caméra perdue",
    camera_back: "Caméra revenue",
    no_site: "Aucun lieu enregistré",
    site_busy: "Mise à jour des lieux en cours",
    started: "Prêt",
    louder: "Plus fort",
    quieter: "Moins fort",
    faster: "Plus rapide",
    slower: "Plus lent",
    loudest: "Volume maximal",
    quietest: "Volume minimal",
    fastest: "Vitesse maximale",
    slowest: "Vitesse minimale",
    paused: "Annonces en pause",
    resumed: "Annonces activées",
    no_camera: "Pas de caméra",
    site_broken: "Les lieux n'ont pas pu être chargés",
    camera_working: "Caméra en marche",
    places_count: "{count} lieux enregistrés",
    one_place: "1 lieu enregistré",
};

/// One word form per language, in [`Language::ALL`]'s order: the bare name
/// (for `{place}`) and the phrase (for `{floor}` or `{area}`).
type Forms = [(&'static str, &'static str); 4];

/// Level words a floor label starts with ("floor10" -> "floor", 10), with
/// the bare word and the floor phrase; the number follows both.
pub const LEVELS: &[(&str, Forms)] = &[
    (
        "floor",
        [
            ("floor", "floor"),
            ("planta", "la planta"),
            ("Etage", "auf Etage"),
            ("étage", "à l'étage"),
        ],
    ),
    (
        "level",
        [
            ("level", "level"),
            ("nivel", "el nivel"),
            ("Ebene", "auf Ebene"),
            ("niveau", "au niveau"),
        ],
    ),
    (
        "basement",
        [
            ("basement", "basement"),
            ("sótano", "el sótano"),
            ("Untergeschoss", "im Untergeschoss"),
            ("sous-sol", "au sous-sol"),
        ],
    ),
    (
        "ground",
        [
            ("ground floor", "the ground floor"),
            ("planta baja", "la planta baja"),
            ("Erdgeschoss", "im Erdgeschoss"),
            ("rez-de-chaussée", "au rez-de-chaussée"),
        ],
    ),
];

/// The known kinds of area: the label's last part, then its forms. The
/// phrase fits the language's area sentence (en/es/fr: article; de: article
/// in the dative after "in"). Covers the nouns the English rule knew and
/// every kind in the ie-tower benchmark's labels; a kind's English bare
/// name stays close to the label's words, the phrases say what it is.
pub const KINDS: &[(&str, Forms)] = &[
    // The nouns the English article rule knows (PLACE_NOUNS).
    (
        "area",
        [
            ("area", "an area"),
            ("zona", "una zona"),
            ("Bereich", "einem Bereich"),
            ("zone", "une zone"),
        ],
    ),
    (
        "room",
        [
            ("room", "a room"),
            ("sala", "una sala"),
            ("Raum", "einem Raum"),
            ("salle", "une salle"),
        ],
    ),
    (
        "hall",
        [
            ("hall", "a hall"),
            ("salón", "un salón"),
            ("Halle", "einer Halle"),
            ("grande salle", "une grande salle"),
        ],
    ),
    (
        "hallway",
        [
            ("hallway", "a hallway"),
            ("pasillo", "un pasillo"),
            ("Flur", "einem Flur"),
            ("couloir", "un couloir"),
        ],
    ),
    (
        "corridor",
        [
            ("corridor", "a corridor"),
            ("corredor", "un corredor"),
            ("Gang", "einem Gang"),
            ("couloir", "un couloir"),
        ],
    ),
    (
        "lobby",
        [
            ("lobby", "a lobby"),
            ("vestíbulo", "un vestíbulo"),
            ("Eingangshalle", "einer Eingangshalle"),
            ("vestibule", "un vestibule"),
        ],
    ),
    (
        "office",
        [
            ("office", "an office"),
            ("oficina", "una oficina"),
            ("Büro", "einem Büro"),
            ("bureau", "un bureau"),
        ],
    ),
    (
        "kitchen",
        [
            ("kitchen", "a kitchen"),
            ("cocina", "una cocina"),
            ("Küche", "einer Küche"),
            ("cuisine", "une cuisine"),
        ],
    ),
    (
        "stairs",
        [
            ("stairs", "a stairwell"),
            ("escaleras", "las escaleras"),
            ("Treppenhaus", "einem Treppenhaus"),
            ("escaliers", "les escaliers"),
        ],
    ),
    (
        "staircase",
        [
            ("staircase", "a staircase"),
            ("escalera", "una escalera"),
            ("Treppenhaus", "einem Treppenhaus"),
            ("escalier", "un escalier"),
        ],
    ),
    (
        "lounge",
        [
            ("lounge", "a lounge"),
            ("sala de estar", "una sala de estar"),
            ("Aufenthaltsraum", "einem Aufenthaltsraum"),
            ("salon", "un salon"),
        ],
    ),
    (
        "classroom",
        [
            ("classroom", "a classroom"),
            ("aula", "un aula"),
            ("Seminarraum", "einem Seminarraum"),
            ("salle de classe", "une salle de classe"),
        ],
    ),
    (
        "cafeteria",
        [
            ("cafeteria", "a cafeteria"),
            ("cafetería", "una cafetería"),
            ("Mensa", "einer Mensa"),
            ("cafétéria", "une cafétéria"),
        ],
    ),
    (
        "auditorium",
        [
            ("auditorium", "an auditorium"),
            ("auditorio", "un auditorio"),
            ("Hörsaal", "einem Hörsaal"),
            ("amphithéâtre", "un amphithéâtre"),
        ],
    ),
    (
        "entrance",
        [
            ("entrance", "an entrance"),
            ("entrada", "una entrada"),
            ("Eingangsbereich", "einem Eingangsbereich"),
            ("entrée", "une entrée"),
        ],
    ),
    (
        "elevator",
        [
            ("elevator", "an elevator"),
            ("ascensor", "un ascensor"),
            ("Aufzug", "einem Aufzug"),
            ("ascenseur", "un ascenseur"),
        ],
    ),
    (
        "lift",
        [
            ("lift", "a lift"),
            ("ascensor", "un ascensor"),
            ("Aufzug", "einem Aufzug"),
            ("ascenseur", "un ascenseur"),
        ],
    ),
    (
        "toilet",
        [
            ("toilet", "a toilet"),
            ("aseo", "un aseo"),
            ("Toilette", "einer Toilette"),
            ("toilettes", "les toilettes"),
        ],
    ),
    (
        "bathroom",
        [
            ("bathroom", "a bathroom"),
            ("baño", "un baño"),
            ("Waschraum", "einem Waschraum"),
            ("sanitaires", "les sanitaires"),
        ],
    ),
    (
        "library",
        [
            ("library", "a library"),
            ("biblioteca", "una biblioteca"),
            ("Bibliothek", "einer Bibliothek"),
            ("bibliothèque", "une bibliothèque"),
        ],
    ),
    (
        "shop",
        [
            ("shop", "a shop"),
            ("tienda", "una tienda"),
            ("Laden", "einem Laden"),
            ("boutique", "une boutique"),
        ],
    ),
    (
        "store",
        [
            ("store", "a store"),
            ("almacén", "un almacén"),
            ("Geschäft", "einem Geschäft"),
            ("magasin", "un magasin"),
        ],
    ),
    (
        "garage",
        [
            ("garage", "a garage"),
            ("garaje", "un garaje"),
            ("Garage", "einer Garage"),
            ("garage", "un garage"),
        ],
    ),
    (
        "garden",
        [
            ("garden", "a garden"),
            ("jardín", "un jardín"),
            ("Garten", "einem Garten"),
            ("jardin", "un jardin"),
        ],
    ),
    (
        "terrace",
        [
            ("terrace", "a terrace"),
            ("terraza", "una terraza"),
            ("Terrasse", "einer Terrasse"),
            ("terrasse", "une terrasse"),
        ],
    ),
    (
        "space",
        [
            ("space", "a space"),
            ("espacio", "un espacio"),
            ("Bereich", "einem Bereich"),
            ("espace", "un espace"),
        ],
    ),
    // The kinds of the ie-tower benchmark's labels not named above.
    (
        "central",
        [
            ("central", "a central area"),
            ("zona central", "la zona central"),
            ("zentraler Bereich", "einem zentralen Bereich"),
            ("zone centrale", "la zone centrale"),
        ],
    ),
    (
        "back",
        [
            ("back", "a back area"),
            ("zona trasera", "la zona trasera"),
            ("hinterer Bereich", "dem hinteren Bereich"),
            ("zone arrière", "la zone arrière"),
        ],
    ),
    (
        "open_area",
        [
            ("open area", "an open area"),
            ("zona abierta", "una zona abierta"),
            ("offener Bereich", "einem offenen Bereich"),
            ("espace ouvert", "un espace ouvert"),
        ],
    ),
    (
        "hallway_walkpath",
        [
            ("hallway walkway", "a walkway"),
            ("pasarela", "una pasarela"),
            ("Durchgang", "einem Durchgang"),
            ("passage", "un passage"),
        ],
    ),
    (
        "cateferia_belowview",
        [
            ("lower cafeteria", "the lower cafeteria"),
            ("cafetería inferior", "la cafetería inferior"),
            ("untere Mensa", "der unteren Mensa"),
            ("cafétéria du bas", "la cafétéria du bas"),
        ],
    ),
    (
        "open_workspace",
        [
            ("open workspace", "an open workspace"),
            (
                "espacio de trabajo abierto",
                "un espacio de trabajo abierto",
            ),
            ("offener Arbeitsbereich", "einem offenen Arbeitsbereich"),
            ("espace de travail ouvert", "un espace de travail ouvert"),
        ],
    ),
    (
        "studyroom",
        [
            ("study room", "a study room"),
            ("sala de estudio", "una sala de estudio"),
            ("Lernraum", "einem Lernraum"),
            ("salle d'étude", "une salle d'étude"),
        ],
    ),
    (
        "pianolounge_ceiling",
        [
            ("piano lounge", "the piano lounge"),
            ("sala del piano", "la sala del piano"),
            ("Klavierraum", "dem Klavierraum"),
            ("salon du piano", "le salon du piano"),
        ],
    ),
    (
        "floor_information",
        [
            ("information point", "an information point"),
            ("punto de información", "un punto de información"),
            ("Infobereich", "einem Infobereich"),
            ("espace d'accueil", "un espace d'accueil"),
        ],
    ),
    (
        "liftspace_number",
        [
            ("lift area", "a lift area"),
            ("zona de ascensores", "la zona de ascensores"),
            ("Aufzugsbereich", "einem Aufzugsbereich"),
            ("zone des ascenseurs", "la zone des ascenseurs"),
        ],
    ),
    (
        "auditorium_main",
        [
            ("main auditorium", "the main auditorium"),
            ("auditorio principal", "el auditorio principal"),
            ("großer Hörsaal", "dem großen Hörsaal"),
            ("grand amphithéâtre", "le grand amphithéâtre"),
        ],
    ),
    (
        "main_lifthallway",
        [
            ("main lift hallway", "the main lift hallway"),
            (
                "pasillo principal de ascensores",
                "el pasillo principal de ascensores",
            ),
            ("Hauptaufzugsflur", "dem Hauptaufzugsflur"),
            (
                "couloir principal des ascenseurs",
                "le couloir principal des ascenseurs",
            ),
        ],
    ),
    (
        "food_corner",
        [
            ("food corner", "a food corner"),
            ("rincón de comida", "un rincón de comida"),
            ("Imbissecke", "einer Imbissecke"),
            ("coin repas", "un coin repas"),
        ],
    ),
    (
        "basement_lift",
        [
            ("basement lift", "the basement lift"),
            ("ascensor del sótano", "el ascensor del sótano"),
            ("Kelleraufzug", "dem Kelleraufzug"),
            ("ascenseur du sous-sol", "l'ascenseur du sous-sol"),
        ],
    ),
    (
        "iestore_outside",
        [
            ("outside the IE store", "the area outside the IE store"),
            (
                "exterior de la tienda IE",
                "la zona exterior de la tienda IE",
            ),
            ("vor dem IE-Laden", "dem Bereich vor dem IE-Laden"),
            ("devant la boutique IE", "la zone devant la boutique IE"),
        ],
    ),
    (
        "hallway_bathroom",
        [
            ("bathroom hallway", "the bathroom hallway"),
            ("pasillo de los baños", "el pasillo de los baños"),
            ("Flur bei den Waschräumen", "dem Flur bei den Waschräumen"),
            ("couloir des sanitaires", "le couloir des sanitaires"),
        ],
    ),
    (
        "behinddesk_walldisplay",
        [
            ("behind the desk", "the area behind the desk"),
            ("detrás del mostrador", "la zona detrás del mostrador"),
            ("hinter dem Tresen", "dem Bereich hinter dem Tresen"),
            ("derrière le comptoir", "la zone derrière le comptoir"),
        ],
    ),
    (
        "mainentrance_north",
        [
            ("north main entrance", "the north main entrance"),
            ("entrada principal norte", "la entrada principal norte"),
            ("Haupteingang Nord", "dem Haupteingang Nord"),
            ("entrée principale nord", "l'entrée principale nord"),
        ],
    ),
    (
        "lift_buttons",
        [
            ("lift buttons", "the area by the lift buttons"),
            (
                "botones del ascensor",
                "la zona de los botones del ascensor",
            ),
            ("Aufzugsknöpfe", "dem Bereich an den Aufzugsknöpfen"),
            (
                "boutons de l'ascenseur",
                "la zone des boutons de l'ascenseur",
            ),
        ],
    ),
    (
        "food_counter",
        [
            ("food counter", "the food counter"),
            ("mostrador de comida", "el mostrador de comida"),
            ("Essensausgabe", "der Essensausgabe"),
            ("comptoir repas", "le comptoir repas"),
        ],
    ),
    (
        "classroom_south",
        [
            ("south classroom", "the south classroom"),
            ("aula sur", "el aula sur"),
            ("Seminarraum Süd", "dem Seminarraum Süd"),
            ("salle de classe sud", "la salle de classe sud"),
        ],
    ),
    (
        "fablab_outside",
        [
            ("outside the fab lab", "the area outside the fab lab"),
            (
                "exterior del laboratorio de fabricación",
                "la zona exterior del laboratorio de fabricación",
            ),
            ("vor der Werkstatt", "dem Bereich vor der Werkstatt"),
            ("devant le fablab", "la zone devant le fablab"),
        ],
    ),
    (
        "studyspace_tables",
        [
            ("study desks", "an area with study desks"),
            ("mesas de estudio", "la zona de mesas de estudio"),
            ("Lerntische", "dem Bereich mit Lerntischen"),
            ("tables d'étude", "l'espace des tables d'étude"),
        ],
    ),
    (
        "righteatspace_west",
        [
            ("west dining area", "the west dining area"),
            ("comedor oeste", "el comedor oeste"),
            ("Essbereich Westseite", "dem Essbereich auf der Westseite"),
            ("espace repas ouest", "l'espace repas ouest"),
        ],
    ),
    (
        "lefteatspace_north",
        [
            ("north dining area", "the north dining area"),
            ("comedor norte", "el comedor norte"),
            ("Essbereich Nordseite", "dem Essbereich auf der Nordseite"),
            ("espace repas nord", "l'espace repas nord"),
        ],
    ),
    (
        "lefteatspace_east",
        [
            ("east dining area", "the east dining area"),
            ("comedor este", "el comedor este"),
            ("Essbereich Ostseite", "dem Essbereich auf der Ostseite"),
            ("espace repas est", "l'espace repas est"),
        ],
    ),
    (
        "post_office",
        [
            ("post office", "a post office"),
            ("oficina de correos", "una oficina de correos"),
            ("Postfiliale", "einer Postfiliale"),
            ("bureau de poste", "un bureau de poste"),
        ],
    ),
    (
        "exhibition_openspace",
        [
            ("exhibition space", "the exhibition space"),
            ("sala de exposiciones", "la sala de exposiciones"),
            ("Ausstellungsbereich", "dem Ausstellungsbereich"),
            ("espace d'exposition", "l'espace d'exposition"),
        ],
    ),
    (
        "bathroom_entrance",
        [
            ("bathroom entrance", "the bathroom entrance"),
            ("entrada de los baños", "la entrada de los baños"),
            ("Eingang der Waschräume", "dem Eingang der Waschräume"),
            ("entrée des sanitaires", "l'entrée des sanitaires"),
        ],
    ),
    (
        "fireescape_door",
        [
            ("fire escape door", "the fire escape door"),
            ("salida de emergencia", "la salida de emergencia"),
            ("Notausgang", "dem Notausgang"),
            ("issue de secours", "l'issue de secours"),
        ],
    ),
    (
        "floor_stairs",
        [
            ("stairs", "a stairwell"),
            ("escaleras", "las escaleras"),
            ("Treppenhaus", "einem Treppenhaus"),
            ("escaliers", "les escaliers"),
        ],
    ),
    (
        "chill_lounge",
        [
            ("chill-out lounge", "a chill-out lounge"),
            ("zona de descanso", "la zona de descanso"),
            ("Ruhebereich", "einem Ruhebereich"),
            ("espace détente", "un espace détente"),
        ],
    ),
    (
        "exhibition_entrance",
        [
            ("exhibition entrance", "the exhibition entrance"),
            ("entrada de la exposición", "la entrada de la exposición"),
            ("Eingang der Ausstellung", "dem Eingang der Ausstellung"),
            ("entrée de l'exposition", "l'entrée de l'exposition"),
        ],
    ),
];

/// Words that name a kind of place on their own in English ("a printer
/// room"); for an unknown English kind whose last word is not one of
/// them, the word is a qualifier and gets "area" ("a storage area").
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

impl Language {
    /// The shipped languages, in the order of [`KINDS`]' forms.
    pub const ALL: [Language; 4] = [Language::En, Language::Es, Language::De, Language::Fr];

    /// The language called `code` ("en", "es", "de", "fr"), if shipped.
    pub fn from_code(code: &str) -> Option<Language> {
        Language::ALL.into_iter().find(|l| l.code() == code)
    }

    /// The code `[speech] language` uses.
    pub fn code(self) -> &'static str {
        match self {
            Language::En => "en",
            Language::Es => "es",
            Language::De => "de",
            Language::Fr => "fr",
        }
    }

    /// The espeak-ng voice used when `[speech] voice` is not set, or is not
    /// installed (`espeak-ng --voices`: "fr" selects roa/fr, as "fr-fr" does).
    pub fn default_voice(self) -> &'static str {
        self.code()
    }

    /// Every sentence, as templates.
    pub fn sentences(self) -> &'static Sentences {
        match self {
            Language::En => &EN,
            Language::Es => &ES,
            Language::De => &DE,
            Language::Fr => &FR,
        }
    }

    fn index(self) -> usize {
        self as usize
    }

    /// The place name derived from `label`: the floor's and the kind's bare
    /// words, other levels verbatim, joined by ", " ("floor10__hallway" ->
    /// es "planta 10, pasillo"). A one-level label is a kind ("kitchen").
    pub fn spoken_name(self, label: &str) -> String {
        let parts: Vec<&str> = label.split("__").filter(|p| !p.is_empty()).collect();
        let last = parts.len().saturating_sub(1);
        parts
            .iter()
            .enumerate()
            .map(|(i, part)| {
                if i == last {
                    match self.kind(part) {
                        Some((bare, _)) => bare.to_owned(),
                        None => part_words(part),
                    }
                } else if i == 0 {
                    self.floor(part)
                        .map_or_else(|| part_words(part), |(b, _)| b)
                } else {
                    part_words(part)
                }
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The floor `label` as `{floor}` takes it: en "floor 10", es "la
    /// planta 10", de "auf Etage 10", fr "au sous-sol 3".
    pub fn floor_phrase(self, label: &str) -> String {
        if let Some((_, phrase)) = self.floor(label) {
            return phrase;
        }
        let words = part_words(label);
        match self {
            Language::En => words,
            Language::Es => format!("la planta {words}"),
            Language::De => format!("auf Etage {words}"),
            Language::Fr => format!("à l'étage {words}"),
        }
    }

    /// The kind of area `label` as `{area}` takes it: en "a hallway", es
    /// "un pasillo", de (dative) "einem Flur", fr "un couloir". An unknown
    /// kind keeps its words: en "a printer room" / "a storage area", es "la
    /// zona storage", de "einem Bereich namens storage", fr "la zone storage".
    pub fn area_phrase(self, label: &str) -> String {
        if let Some((_, phrase)) = self.kind(label) {
            return phrase.to_owned();
        }
        let words = part_words(label);
        match self {
            Language::En => english_article(&words),
            Language::Es => format!("la zona {words}"),
            Language::De => format!("einem Bereich namens {words}"),
            Language::Fr => format!("la zone {words}"),
        }
    }

    /// The forms of the known kind `label` ("food_corner", any case).
    fn kind(self, label: &str) -> Option<(&'static str, &'static str)> {
        let key = label.to_lowercase().replace('-', "_");
        KINDS
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, forms)| forms[self.index()])
    }

    /// The bare name and phrase of the floor `label` if it starts with a
    /// known level word ("floor10", "basement_3", "ground").
    fn floor(self, label: &str) -> Option<(String, String)> {
        let words = part_words(label);
        let (first, rest) = words.split_once(' ').unwrap_or((&words, ""));
        let first = first.to_lowercase();
        let (_, forms) = LEVELS.iter().find(|(w, _)| *w == first)?;
        let (bare, phrase) = forms[self.index()];
        Some(if rest.is_empty() {
            (bare.to_owned(), phrase.to_owned())
        } else {
            (format!("{bare} {rest}"), format!("{phrase} {rest}"))
        })
    }
}

impl std::fmt::Display for Language {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.code())
    }
}

/// English for an unknown kind: "a"/"an" by the first letter, and "area"
/// after a qualifier ("printer room" -> "a printer room", "storage" -> "a
/// storage area", "atrium" -> "an atrium area").
fn english_article(name: &str) -> String {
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
    use crate::recognizer::landmarks::Level;
    use Language::{De, En, Es, Fr};

    /// `(language, label, spoken name, floor phrase of the first part, area
    /// phrase of the last part)`.
    fn check(lang: Language, label: &str, spoken: &str, floor: &str, area: &str) {
        assert_eq!(lang.spoken_name(label), spoken, "{lang} {label}");
        let (first, last) = (Level::Floor.of(label), Level::Area.of(label));
        assert_eq!(lang.floor_phrase(first), floor, "{lang} {label}");
        assert_eq!(lang.area_phrase(last), area, "{lang} {label}");
    }

    #[test]
    fn codes_round_trip() {
        for l in Language::ALL {
            assert_eq!(Language::from_code(l.code()), Some(l));
            assert_eq!(Language::ALL[l.index()], l);
        }
        assert_eq!(Language::from_code("EN"), None);
        assert_eq!(Language::from_code("it"), None);
        assert_eq!(Fr.default_voice(), "fr");
    }

    #[test]
    fn english() {
        check(
            En,
            "floor10__hallway",
            "floor 10, hallway",
            "floor 10",
            "a hallway",
        );
        check(
            En,
            "floor3__elevator",
            "floor 3, elevator",
            "floor 3",
            "an elevator",
        );
        check(
            En,
            "basement3__food_corner",
            "basement 3, food corner",
            "basement 3",
            "a food corner",
        );
        check(
            En,
            "floor16__central",
            "floor 16, central",
            "floor 16",
            "a central area",
        );
        check(
            En,
            "floor13__open_area",
            "floor 13, open area",
            "floor 13",
            "an open area",
        );
        check(
            En,
            "floor13__back",
            "floor 13, back",
            "floor 13",
            "a back area",
        );
        // Unknown words keep the old English rule.
        check(
            En,
            "mezzanine__printer_room",
            "mezzanine, printer room",
            "mezzanine",
            "a printer room",
        );
        check(
            En,
            "ground__atrium",
            "ground floor, atrium",
            "the ground floor",
            "an atrium area",
        );
    }

    #[test]
    fn spanish() {
        check(
            Es,
            "floor10__hallway",
            "planta 10, pasillo",
            "la planta 10",
            "un pasillo",
        );
        check(
            Es,
            "floor3__elevator",
            "planta 3, ascensor",
            "la planta 3",
            "un ascensor",
        );
        check(
            Es,
            "basement3__food_corner",
            "sótano 3, rincón de comida",
            "el sótano 3",
            "un rincón de comida",
        );
        check(
            Es,
            "floor16__central",
            "planta 16, zona central",
            "la planta 16",
            "la zona central",
        );
        check(
            Es,
            "floor5__stairs",
            "planta 5, escaleras",
            "la planta 5",
            "las escaleras",
        );
        check(
            Es,
            "mezzanine__storage",
            "mezzanine, storage",
            "la planta mezzanine",
            "la zona storage",
        );
    }

    #[test]
    fn german() {
        check(
            De,
            "floor10__hallway",
            "Etage 10, Flur",
            "auf Etage 10",
            "einem Flur",
        );
        check(
            De,
            "floor3__elevator",
            "Etage 3, Aufzug",
            "auf Etage 3",
            "einem Aufzug",
        );
        check(
            De,
            "basement3__food_counter",
            "Untergeschoss 3, Essensausgabe",
            "im Untergeschoss 3",
            "der Essensausgabe",
        );
        check(
            De,
            "floor16__central",
            "Etage 16, zentraler Bereich",
            "auf Etage 16",
            "einem zentralen Bereich",
        );
        check(
            De,
            "ground__storage",
            "Erdgeschoss, storage",
            "im Erdgeschoss",
            "einem Bereich namens storage",
        );
    }

    #[test]
    fn french() {
        check(
            Fr,
            "floor10__hallway",
            "étage 10, couloir",
            "à l'étage 10",
            "un couloir",
        );
        check(
            Fr,
            "floor3__elevator",
            "étage 3, ascenseur",
            "à l'étage 3",
            "un ascenseur",
        );
        check(
            Fr,
            "basement3__food_corner",
            "sous-sol 3, coin repas",
            "au sous-sol 3",
            "un coin repas",
        );
        check(
            Fr,
            "floor16__central",
            "étage 16, zone centrale",
            "à l'étage 16",
            "la zone centrale",
        );
        check(
            Fr,
            "mezzanine__storage",
            "mezzanine, storage",
            "à l'étage mezzanine",
            "la zone storage",
        );
    }

    #[test]
    fn middle_levels_and_odd_labels() {
        assert_eq!(
            Es.spoken_name("floor2__wing_b__kitchen"),
            "planta 2, wing b, cocina"
        );
        assert_eq!(Es.spoken_name("kitchen"), "cocina");
        assert_eq!(De.spoken_name("Floor10__HALLWAY"), "Etage 10, Flur");
        assert_eq!(En.spoken_name(""), "");
    }

    #[test]
    fn every_kind_has_every_form() {
        for (kind, forms) in KINDS {
            assert_eq!(*kind, kind.to_lowercase(), "{kind}");
            for (bare, phrase) in forms {
                assert!(
                    !bare.trim().is_empty() && !phrase.trim().is_empty(),
                    "{kind}"
                );
            }
        }
        let mut keys: Vec<_> = KINDS.iter().map(|(k, _)| *k).collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), KINDS.len(), "a kind is listed twice");
        for noun in PLACE_NOUNS {
            assert!(KINDS.iter().any(|(k, _)| k == noun), "{noun}");
        }
    }
}
