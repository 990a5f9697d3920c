//! The places' spoken names per language: `<site>/names.toml`, beside the
//! landmarks, written by `roomsense landmarks rename --language es`:
//!
//! ```toml
//! [es]
//! "floor1__kitchen" = "la cocina"
//! [de]
//! "floor1__kitchen" = "die Küche"
//! ```
//!
//! The daemon says a place by its name in the configured language when
//! the file gives one, else by the name stored with the landmarks (the one
//! given at enrolment, or the label's words in that language).
//!
//! Invariants: an absent file is no names; a file that does not parse is
//! an error naming it (the site does not load, so a typo is not silently
//! English); writes are atomic.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::binfile;

pub const NAMES_FILE: &str = "names.toml";

#[derive(Debug, thiserror::Error)]
pub enum NamesError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not a names file: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error(transparent)]
    Write(#[from] binfile::FileError),
}

/// Language code -> place label -> spoken name.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SpokenNames(pub BTreeMap<String, BTreeMap<String, String>>);

impl SpokenNames {
    /// Read `<site>/names.toml`; an absent file is no names.
    pub fn load(dir: &Path) -> Result<SpokenNames, NamesError> {
        let path = dir.join(NAMES_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Self::default()),
            Err(source) => return Err(NamesError::Read { path, source }),
        };
        let names: BTreeMap<String, BTreeMap<String, String>> =
            toml::from_str(&text).map_err(|e| NamesError::Invalid {
                path: path.clone(),
                reason: e.message().to_owned(),
            })?;
        Ok(SpokenNames(names))
    }

    /// Write `<site>/names.toml` atomically.
    pub fn save(&self, dir: &Path) -> Result<(), NamesError> {
        let path = dir.join(NAMES_FILE);
        let mut text = String::from(
            "# The places' spoken names per language (`roomsense landmarks rename --language`).\n",
        );
        for (language, names) in &self.0 {
            text.push_str(&format!("\n[{}]\n", toml_key(language)));
            for (label, name) in names {
                text.push_str(&format!("{} = {}\n", toml_key(label), toml_string(name)));
            }
        }
        binfile::write_atomic(&path, text.as_bytes())?;
        Ok(())
    }

    /// The name of `label` in `language`, if the site gives one.
    pub fn get(&self, language: &str, label: &str) -> Option<&str> {
        self.0.get(language)?.get(label).map(String::as_str)
    }

    pub fn set(&mut self, language: &str, label: &str, name: &str) {
        self.0
            .entry(language.to_owned())
            .or_default()
            .insert(label.to_owned(), name.to_owned());
    }

    /// Forget a place in every language (it was removed).
    pub fn remove_place(&mut self, label: &str) {
        for names in self.0.values_mut() {
            names.remove(label);
        }
        self.0.retain(|_, names| !names.is_empty());
    }
}

fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_owned()).to_string()
}

/// A bare key where TOML allows one (`[es]`), else quoted.
fn toml_key(s: &str) -> String {
    let bare = !s.is_empty()
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if bare { s.to_owned() } else { toml_string(s) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_survive_a_save_and_a_load_whatever_they_hold() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(
            SpokenNames::load(dir.path()).unwrap(),
            SpokenNames::default()
        );
        let mut names = SpokenNames::default();
        names.set("es", "floor1__kitchen", "la cocina");
        names.set("de", "floor1__kitchen", "die Küche \"neu\" = [x]");
        names.set("de", "floor2__hall", "der Saal");
        names.save(dir.path()).unwrap();
        let loaded = SpokenNames::load(dir.path()).unwrap();
        assert_eq!(loaded, names);
        assert_eq!(
            loaded.get("de", "floor1__kitchen"),
            Some("die Küche \"neu\" = [x]")
        );
        assert_eq!(loaded.get("fr", "floor1__kitchen"), None);
        let mut fewer = loaded;
        fewer.remove_place("floor1__kitchen");
        assert_eq!(fewer.0.len(), 1);
        assert_eq!(fewer.get("es", "floor1__kitchen"), None);
    }

    #[test]
    fn a_broken_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(NAMES_FILE), "[es]\nkitchen = 3\n").unwrap();
        let err = SpokenNames::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("names.toml is not a names file"), "{err}");
    }
}
