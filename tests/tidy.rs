//! The architecture invariants the README lists, checked on the source (as
//! rust-analyzer's `tidy.rs` does): what `features` may import, who names
//! tokio, who opens files, sockets or devices, and who writes `unsafe`. A
//! failure names the file and the line; if the new dependency is right,
//! change the README's invariants and the lists here together.
//!
//! Only non-test code counts: everything from a file's `#[cfg(test)]` on
//! (unit tests sit at the bottom) and comment lines are skipped.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

/// The modules that may open files, sockets or devices, as the README says.
const TOUCH_FILES: &[&str] = &[
    "src/capture/",
    "src/commands/",
    "src/config.rs",
    "src/daemon/control.rs",
    "src/daemon/events.rs",
    "src/daemon/notify.rs",
    "src/daemon/wearer.rs",
    "src/dataset.rs",
    "src/demo/files.rs",
    "src/eval/npy.rs",
    "src/eval/plots.rs",
    "src/eval/sequence.rs",
    "src/input/thread.rs",
    "src/pressure/iio.rs",
    "src/pressure/track.rs",
    "src/recognizer/binfile.rs",
    "src/recognizer/buildings.rs",
    "src/recognizer/floors.rs",
    "src/recognizer/history.rs",
    "src/recognizer/journal.rs",
    "src/recognizer/landmark_index.rs",
    "src/recognizer/landmarks.rs",
    "src/recognizer/names.rs",
    "src/recognizer/place_edits.rs",
    "src/recognizer/trained.rs",
    "src/speech/",
];

/// What opening a file, a socket or a device looks like in this code base.
const FILE_ACCESS: &[&str] = &[
    "File::open",
    "File::create",
    "OpenOptions",
    "fs::",
    "read_dir",
    "UnixListener",
    "UnixStream",
    "UnixDatagram",
    "libloading",
    "v4l::",
];

/// The files outside `src/features/` that are pure math too.
const PURE_FILES: &[&str] = &["src/recognizer/matcher.rs", "src/recognizer/quality.rs"];

/// Imports that would give `features` (pure math) I/O, threads or a stage's
/// knowledge.
const FEATURES_FORBIDDEN: &[&str] = &[
    "std::fs",
    "std::net",
    "std::thread",
    "std::process",
    "tokio",
    "crate::capture",
    "crate::config",
    "crate::speech",
    "crate::daemon",
    "crate::dataset",
    "crate::eval",
    "crate::pressure",
    "crate::enroll",
    "crate::demo",
];

/// The modules that may name tokio.
const KNOW_TOKIO: &[&str] = &["src/daemon/"];

/// The files that may write `unsafe`: the SGEMM wrapper and the words' FMA
/// kernels, the AVX2 integer products and the AVX2 build of the per-frame
/// loops, and the three `dlopen`ed C libraries.
const UNSAFE: &[&str] = &[
    "src/capture/libopenh264.rs",
    "src/features/avx2.rs",
    "src/features/gemm.rs",
    "src/features/quantised/avx2.rs",
    "src/speech/alsa.rs",
    "src/speech/espeak.rs",
];

/// Every `.rs` file under `src/`, as a path relative to the package.
fn sources() -> Vec<(String, String)> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    walk(&root.join("src"), &mut files);
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            (rel, text)
        })
        .collect()
}

/// The non-test, non-comment lines of a file, with their line numbers.
fn code_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .take_while(|(_, l)| l.trim() != "#[cfg(test)]")
        .filter(|(_, l)| !l.trim_start().starts_with("//"))
        .map(|(i, l)| (i + 1, l))
}

/// `file:line: text` for every code line of the files `select`ed that
/// contains one of `needles`.
fn offences(select: impl Fn(&str) -> bool, needles: &[&str]) -> Vec<String> {
    let mut found = Vec::new();
    for (file, text) in sources() {
        if !select(&file) {
            continue;
        }
        for (n, line) in code_lines(&text) {
            if needles.iter().any(|w| line.contains(w)) {
                found.push(format!("{file}:{n}: {}", line.trim()));
            }
        }
    }
    found
}

fn under(file: &str, prefixes: &[&str]) -> bool {
    prefixes.iter().any(|p| file.starts_with(p))
}

#[test]
fn features_import_no_io_threads_or_other_stages() {
    let pure = |f: &str| f.starts_with("src/features/") || PURE_FILES.contains(&f);
    let found = offences(pure, FEATURES_FORBIDDEN);
    assert!(
        found.is_empty(),
        "features must stay pure math:\n{}",
        found.join("\n")
    );
}

#[test]
fn only_the_daemon_names_tokio() {
    let found = offences(|f| !under(f, KNOW_TOKIO), &["tokio"]);
    assert!(
        found.is_empty(),
        "only src/daemon/ knows tokio:\n{}",
        found.join("\n")
    );
}

#[test]
fn only_the_listed_modules_open_files_sockets_or_devices() {
    let found = offences(|f| !under(f, TOUCH_FILES), FILE_ACCESS);
    assert!(
        found.is_empty(),
        "file, socket or device access outside the README's list:\n{}",
        found.join("\n")
    );
}

#[test]
fn only_the_listed_files_write_unsafe() {
    let found = offences(|f| !UNSAFE.contains(&f), &["unsafe"]);
    assert!(
        found.is_empty(),
        "`unsafe` outside {UNSAFE:?}:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_readme_lists_the_same_modules() {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let invariants = readme
        .split("Invariants (enforced by `tests/tidy.rs`)")
        .nth(1)
        .expect("the README's architecture section states the invariants");
    let invariants = invariants.split("\n\n").next().unwrap_or_default();
    for module in TOUCH_FILES
        .iter()
        .chain(KNOW_TOKIO)
        .chain(UNSAFE)
        .chain(PURE_FILES)
    {
        let name = module
            .trim_start_matches("src/")
            .trim_end_matches('/')
            .trim_end_matches(".rs")
            .replace('/', "::");
        assert!(
            invariants.contains(&format!("`{name}`")),
            "the README's invariants do not name `{name}`:\n{invariants}"
        );
    }
}

/// The checks see what they are meant to see.
#[test]
fn the_checks_find_what_they_look_for() {
    let sample = "use std::fs;\n// std::fs in a comment\nfn f() {}\n#[cfg(test)]\nmod tests { use std::fs; }\n";
    let lines: Vec<(usize, &str)> = code_lines(sample).collect();
    assert_eq!(lines, [(1, "use std::fs;"), (3, "fn f() {}")]);
    assert!(under("src/daemon/mod.rs", KNOW_TOKIO));
    assert!(!under("src/speech/speaker.rs", KNOW_TOKIO));
}
