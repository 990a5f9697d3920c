//! The site's recent past, for `roomsense landmarks undo`: before an edit
//! replaces the site's files, the files as they were are kept in
//! `<site>/history/<n>/`, with what the edit was (`edit.txt`).
//!
//! Keeping costs no copy: the entry is a hard link to each file
//! (`landmarks.bin`, `landmarks.journal`, `names.toml`, `floors.json`), and
//! the edit's atomic write replaces the site's directory entry with a new
//! file, so the old one lives on under the history entry alone. The journal
//! is the exception: edits append to it in place, so the entry also records
//! its length then (`journal-length`), and undo cuts it back to that (what
//! was appended after is the edits being undone). At most [`KEPT`] entries are
//! kept, the oldest pruned. Undo renames an entry's files back (each
//! atomically) and removes what the edit created. The model file is not
//! part of it: an entry whose landmarks name a model that is gone (the site
//! was retrained since) cannot be restored, and undo says so.
//!
//! Invariants: only a writer holding the site's lock keeps or restores; an
//! entry is complete or absent (made in a temporary folder, renamed into
//! place); an edit that fails removes the entry it made.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// The site's files an edit may replace (or, the journal, append to).
pub const EDITED_FILES: [&str; 5] = [
    "landmarks.bin",
    super::journal::JOURNAL_FILE,
    "names.toml",
    "floors.json",
    // Kept with the base it indexes, so an undo restores both.
    super::landmark_index::INDEX_FILE,
];
/// Where an entry records the journal's length before the edit.
const JOURNAL_LENGTH_FILE: &str = "journal-length";
/// The folder of the history, inside the site.
pub const HISTORY_DIR: &str = "history";
/// Edits that can be undone, newest first.
pub const KEPT: usize = 10;
const EDIT_FILE: &str = "edit.txt";

#[derive(Debug, thiserror::Error)]
pub enum HistoryError {
    #[error("cannot keep the site's previous state in {path}: {source}")]
    Keep {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot restore {path}: {source}")]
    Restore {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "nothing to undo in {0}: no edit was kept (edits are kept from this version on, the last {KEPT})"
    )]
    Empty(PathBuf),
}

/// One kept state: the files before an edit, and the edit.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    pub dir: PathBuf,
    /// What the edit was ("landmarks remove --place x"), and when (seconds
    /// since the epoch).
    pub what: String,
    pub at: u64,
}

impl Entry {
    /// The landmarks file of this state, if the site had one.
    pub fn landmarks(&self) -> Option<PathBuf> {
        let p = self.dir.join(EDITED_FILES[0]);
        p.exists().then_some(p)
    }
}

/// Keep the site's current files before the edit `what`; returns the entry
/// (to drop with [`discard`] if the edit fails).
pub fn keep(site: &Path, what: &str) -> Result<Entry, HistoryError> {
    let root = site.join(HISTORY_DIR);
    let err = |path: &Path| {
        let path = path.to_owned();
        move |source| HistoryError::Keep { path, source }
    };
    std::fs::create_dir_all(&root).map_err(err(&root))?;
    let at = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    // Numbered after the newest, so the order never depends on the clock.
    let n = entries(site).first().map_or(0, |e| number(&e.dir) + 1);
    let tmp = root.join(format!(".{n}.tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir(&tmp).map_err(err(&tmp))?;
    for name in EDITED_FILES {
        let from = site.join(name);
        match std::fs::hard_link(&from, tmp.join(name)) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(err(&from)(e)),
        }
    }
    if let Ok(journal) = std::fs::metadata(tmp.join(super::journal::JOURNAL_FILE)) {
        std::fs::write(
            tmp.join(JOURNAL_LENGTH_FILE),
            format!("{}\n", journal.len()),
        )
        .map_err(err(&tmp))?;
    }
    std::fs::write(tmp.join(EDIT_FILE), format!("{at}\n{what}\n")).map_err(err(&tmp))?;
    let dir = root.join(format!("{n:06}"));
    std::fs::rename(&tmp, &dir).map_err(err(&dir))?;
    prune(site);
    Ok(Entry {
        dir,
        what: what.to_owned(),
        at,
    })
}

/// Drop an entry whose edit did not happen.
pub fn discard(entry: &Entry) {
    let _ = std::fs::remove_dir_all(&entry.dir);
}

/// The kept states, newest first.
pub fn entries(site: &Path) -> Vec<Entry> {
    let Ok(read) = std::fs::read_dir(site.join(HISTORY_DIR)) else {
        return Vec::new();
    };
    let mut out: Vec<Entry> = read
        .filter_map(Result::ok)
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            !name.is_empty() && name.bytes().all(|b| b.is_ascii_digit())
        })
        .map(|e| {
            let dir = e.path();
            let text = std::fs::read_to_string(dir.join(EDIT_FILE)).unwrap_or_default();
            let mut lines = text.lines();
            let at = lines.next().and_then(|l| l.parse().ok()).unwrap_or(0);
            let what = lines.next().unwrap_or("(unknown edit)").to_owned();
            Entry { dir, what, at }
        })
        .collect();
    out.sort_by_key(|e| std::cmp::Reverse(number(&e.dir)));
    out
}

fn number(dir: &Path) -> u64 {
    dir.file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0)
}

/// Keep the newest [`KEPT`] entries.
fn prune(site: &Path) {
    for old in entries(site).iter().skip(KEPT) {
        let _ = std::fs::remove_dir_all(&old.dir);
    }
}

/// Put the site's files back as the newest entry holds them, and drop the
/// entry. The caller holds the site's lock and has checked that the entry's
/// landmarks fit a model the site still has.
pub fn restore(site: &Path, entry: &Entry) -> Result<(), HistoryError> {
    let journal = super::journal::JOURNAL_FILE;
    // The journal first: put back while the site's landmarks.bin is still
    // the edit's, it follows another base and is ignored, so a crash
    // between the two leaves the state after the edit, never a mix.
    put_back(site, entry, journal)?;
    // The kept journal may be the site's own file (the edit appended to
    // it): its end is the edit's records.
    let length = std::fs::read_to_string(entry.dir.join(JOURNAL_LENGTH_FILE))
        .ok()
        .and_then(|t| t.trim().parse::<u64>().ok());
    if let Some(len) = length {
        let path = site.join(journal);
        let cut = std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .and_then(|f| f.set_len(len).and_then(|()| f.sync_all()));
        cut.map_err(|source| HistoryError::Restore { path, source })?;
    }
    for name in EDITED_FILES.into_iter().filter(|&n| n != journal) {
        put_back(site, entry, name)?;
    }
    discard(entry);
    Ok(())
}

/// The kept file `name` back into the site (or the site's removed, if the
/// edit created it).
fn put_back(site: &Path, entry: &Entry, name: &str) -> Result<(), HistoryError> {
    let kept = entry.dir.join(name);
    let current = site.join(name);
    let result = if kept.exists() {
        std::fs::rename(&kept, &current)
    } else {
        match std::fs::remove_file(&current) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            other => other,
        }
    };
    result.map_err(|source| HistoryError::Restore {
        path: current,
        source,
    })
}

/// The newest entry, or an error saying there is none.
pub fn newest(site: &Path) -> Result<Entry, HistoryError> {
    entries(site)
        .into_iter()
        .next()
        .ok_or_else(|| HistoryError::Empty(site.to_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kept_files_survive_the_edit_and_come_back() {
        let dir = tempfile::tempdir().unwrap();
        let site = dir.path();
        std::fs::write(site.join("landmarks.bin"), b"one").unwrap();
        let entry = keep(site, "first edit").unwrap();
        // The edit: an atomic replace, and a file it creates.
        std::fs::write(site.join("new.tmp"), b"two").unwrap();
        std::fs::rename(site.join("new.tmp"), site.join("landmarks.bin")).unwrap();
        std::fs::write(site.join("names.toml"), b"[es]").unwrap();
        assert_eq!(entries(site), vec![entry.clone()]);
        assert_eq!(newest(site).unwrap().what, "first edit");
        restore(site, &entry).unwrap();
        assert_eq!(std::fs::read(site.join("landmarks.bin")).unwrap(), b"one");
        assert!(!site.join("names.toml").exists());
        assert!(entries(site).is_empty());
        assert!(matches!(newest(site), Err(HistoryError::Empty(_))));
    }

    #[test]
    fn at_most_kept_entries_newest_first() {
        let dir = tempfile::tempdir().unwrap();
        let site = dir.path();
        std::fs::write(site.join("landmarks.bin"), b"x").unwrap();
        for i in 0..KEPT + 3 {
            keep(site, &format!("edit {i}")).unwrap();
        }
        let kept = entries(site);
        assert_eq!(kept.len(), KEPT);
        assert_eq!(kept[0].what, format!("edit {}", KEPT + 2));
        assert_eq!(kept[KEPT - 1].what, "edit 3");
        discard(&kept[0]);
        assert_eq!(newest(site).unwrap().what, format!("edit {}", KEPT + 1));
    }
}
