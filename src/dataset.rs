//! Labelled frame lists: the `labels.csv` files that evaluation, batch
//! enrolment and CSV replay read.
//!
//! A labels CSV has a `path` column (relative to the CSV's own folder, or
//! absolute) and any number of label columns (`floor`, `area`, `place`, ...).
//! The optional `split` (gallery / query), `clip` and `frame` columns drive
//! the evaluation protocols and replay order.
//!
//! Invariants: every [`LabelledFrame`] has a non-empty path and one value per
//! header column; loading never touches the images themselves.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Column that names the image file.
pub const PATH_COLUMN: &str = "path";
/// Column that assigns a row to the gallery or the query set.
pub const SPLIT_COLUMN: &str = "split";
/// Column that names the continuous recording a frame belongs to.
pub const CLIP_COLUMN: &str = "clip";
/// Column that orders frames within a clip.
pub const FRAME_COLUMN: &str = "frame";

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("cannot read labels file {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: csv::Error,
    },
    #[error("labels file {path} has no `{column}` column (columns: {available})")]
    MissingColumn {
        path: PathBuf,
        column: String,
        available: String,
    },
    #[error("labels file {path}, line {line}: empty `{column}`")]
    EmptyValue {
        path: PathBuf,
        line: u64,
        column: String,
    },
    #[error("labels file {path}, line {line}: `frame` is not a whole number: {value:?}")]
    BadFrameIndex {
        path: PathBuf,
        line: u64,
        value: String,
    },
    #[error("labels file {path} has no rows")]
    Empty { path: PathBuf },
}

/// One row of a labels CSV.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelledFrame {
    /// The image, resolved against the CSV's folder.
    pub path: PathBuf,
    /// Every column of the row but `path`, by column name.
    pub columns: BTreeMap<String, String>,
    /// 1-based line in the CSV (header is line 1), for error messages.
    pub line: u64,
    /// Which labels file the row came from.
    pub source: PathBuf,
}

impl LabelledFrame {
    /// The value of `column`, if the CSV has it.
    pub fn get(&self, column: &str) -> Option<&str> {
        self.columns.get(column).map(String::as_str)
    }

    /// The clip this frame belongs to (the CSV's `clip` column, or the file's
    /// parent folder when there is none: a folder of frames is one walk).
    pub fn clip(&self) -> String {
        match self.get(CLIP_COLUMN) {
            Some(c) if !c.is_empty() => c.to_owned(),
            _ => self
                .path
                .parent()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
        }
    }

    /// The frame's index within its clip (0 when the CSV has no `frame` column).
    pub fn frame_index(&self) -> u64 {
        self.get(FRAME_COLUMN)
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(0)
    }
}

/// All rows of one or more labels CSVs, in file order.
#[derive(Debug, Clone, Default)]
pub struct Dataset {
    pub frames: Vec<LabelledFrame>,
    /// Label columns present in every loaded file.
    pub columns: Vec<String>,
}

impl Dataset {
    /// Load and concatenate several labels files. Columns are those every file has.
    pub fn load_all<P: AsRef<Path>>(paths: &[P]) -> Result<Dataset, DatasetError> {
        let mut all = Dataset::default();
        for (i, p) in paths.iter().enumerate() {
            let d = Dataset::load(p.as_ref())?;
            if i == 0 {
                all.columns = d.columns;
            } else {
                all.columns.retain(|c| d.columns.contains(c));
            }
            all.frames.extend(d.frames);
        }
        Ok(all)
    }

    /// Load one labels CSV.
    pub fn load(path: &Path) -> Result<Dataset, DatasetError> {
        let file = std::fs::File::open(path).map_err(|e| DatasetError::Read {
            path: path.to_owned(),
            source: e.into(),
        })?;
        Dataset::parse(path, file)
    }

    /// Parse a labels CSV read from `path` (paths in it are relative to
    /// its folder).
    pub fn parse(path: &Path, input: impl std::io::Read) -> Result<Dataset, DatasetError> {
        let read_err = |source| DatasetError::Read {
            path: path.to_owned(),
            source,
        };
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(input);
        let headers = reader.headers().map_err(read_err)?.clone();
        let path_idx = headers
            .iter()
            .position(|h| h == PATH_COLUMN)
            .ok_or_else(|| DatasetError::MissingColumn {
                path: path.to_owned(),
                column: PATH_COLUMN.into(),
                available: headers.iter().collect::<Vec<_>>().join(", "),
            })?;
        let base = path.parent().unwrap_or(Path::new("."));
        let mut frames = Vec::new();
        for record in reader.records() {
            let record = record.map_err(read_err)?;
            let line = record.position().map(|p| p.line()).unwrap_or(0);
            let rel = record.get(path_idx).unwrap_or("");
            if rel.is_empty() {
                return Err(DatasetError::EmptyValue {
                    path: path.to_owned(),
                    line,
                    column: PATH_COLUMN.into(),
                });
            }
            let columns: BTreeMap<String, String> = headers
                .iter()
                .zip(record.iter())
                .filter(|(h, _)| *h != PATH_COLUMN)
                .map(|(h, v)| (h.to_owned(), v.to_owned()))
                .collect();
            if let Some(v) = columns.get(FRAME_COLUMN)
                && v.parse::<u64>().is_err()
            {
                return Err(DatasetError::BadFrameIndex {
                    path: path.to_owned(),
                    line,
                    value: v.clone(),
                });
            }
            frames.push(LabelledFrame {
                path: base.join(rel),
                columns,
                line,
                source: path.to_owned(),
            });
        }
        if frames.is_empty() {
            return Err(DatasetError::Empty {
                path: path.to_owned(),
            });
        }
        let columns = headers
            .iter()
            .filter(|h| *h != PATH_COLUMN)
            .map(str::to_owned)
            .collect();
        Ok(Dataset { frames, columns })
    }

    /// Fail unless every row has a non-empty value in `column`.
    pub fn require_column(&self, column: &str) -> Result<(), DatasetError> {
        let source = self
            .frames
            .first()
            .map(|f| f.source.clone())
            .unwrap_or_default();
        if !self.columns.iter().any(|c| c == column) {
            return Err(DatasetError::MissingColumn {
                path: source,
                column: column.into(),
                available: self.columns.join(", "),
            });
        }
        match self
            .frames
            .iter()
            .find(|f| f.get(column).is_none_or(str::is_empty))
        {
            Some(f) => Err(DatasetError::EmptyValue {
                path: f.source.clone(),
                line: f.line,
                column: column.into(),
            }),
            None => Ok(()),
        }
    }

    /// The rows sorted as a walk: by clip (first appearance), then frame index.
    pub fn in_walk_order(&self) -> Vec<&LabelledFrame> {
        let mut first_seen: BTreeMap<String, usize> = BTreeMap::new();
        for (i, f) in self.frames.iter().enumerate() {
            first_seen.entry(f.clip()).or_insert(i);
        }
        let mut order: Vec<&LabelledFrame> = self.frames.iter().collect();
        order.sort_by_key(|f| (first_seen[&f.clip()], f.frame_index()));
        order
    }
}

/// Natural order of labels: runs of digits compare as numbers, the rest as
/// text (`floor3__hallway` < `floor10__central` < `floor10__hallway`).
pub fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    use std::cmp::Ordering;
    let (mut a, mut b) = (a, b);
    loop {
        let (Some(ca), Some(cb)) = (a.chars().next(), b.chars().next()) else {
            return a.len().cmp(&b.len());
        };
        if ca.is_ascii_digit() && cb.is_ascii_digit() {
            let da = a.len() - a.trim_start_matches(|c: char| c.is_ascii_digit()).len();
            let db = b.len() - b.trim_start_matches(|c: char| c.is_ascii_digit()).len();
            let (na, nb) = (
                a[..da].trim_start_matches('0'),
                b[..db].trim_start_matches('0'),
            );
            // Longer (leading zeros stripped) is larger; then digit by digit;
            // then fewer leading zeros first, so the order stays total.
            let order = na
                .len()
                .cmp(&nb.len())
                .then_with(|| na.cmp(nb))
                .then_with(|| da.cmp(&db));
            if order != Ordering::Equal {
                return order;
            }
            (a, b) = (&a[da..], &b[db..]);
        } else {
            if ca != cb {
                return ca.cmp(&cb);
            }
            (a, b) = (&a[ca.len_utf8()..], &b[cb.len_utf8()..]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn natural_order_compares_numbers_as_numbers() {
        let mut v = vec![
            "floor10__hallway",
            "floor3__stairs",
            "floor10__central",
            "basement2__lift",
            "floor03__x",
            "floor3__hallway",
        ];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            v,
            [
                "basement2__lift",
                "floor3__hallway",
                "floor3__stairs",
                "floor03__x",
                "floor10__central",
                "floor10__hallway",
            ]
        );
        assert_eq!(natural_cmp("a2", "a2"), std::cmp::Ordering::Equal);
        assert_eq!(natural_cmp("a", "a1"), std::cmp::Ordering::Less);
    }

    fn write_csv(dir: &Path, body: &str) -> PathBuf {
        let p = dir.join("labels.csv");
        std::fs::File::create(&p)
            .unwrap()
            .write_all(body.as_bytes())
            .unwrap();
        p
    }

    #[test]
    fn paths_resolve_against_the_csv_folder() {
        let dir = tempfile::tempdir().unwrap();
        let p = write_csv(dir.path(), "path,place\na/1.jpg,kitchen\n/abs/2.jpg,hall\n");
        let d = Dataset::load(&p).unwrap();
        assert_eq!(d.frames[0].path, dir.path().join("a/1.jpg"));
        assert_eq!(d.frames[1].path, PathBuf::from("/abs/2.jpg"));
        assert_eq!(d.frames[0].get("place"), Some("kitchen"));
        assert_eq!(d.columns, vec!["place"]);
    }

    #[test]
    fn missing_path_column_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = write_csv(dir.path(), "file,place\na.jpg,kitchen\n");
        let err = Dataset::load(&p).unwrap_err().to_string();
        assert!(
            err.contains("labels.csv") && err.contains("`path`"),
            "{err}"
        );
    }

    #[test]
    fn missing_label_column_lists_what_is_there() {
        let dir = tempfile::tempdir().unwrap();
        let p = write_csv(dir.path(), "path,place\na.jpg,kitchen\n");
        let d = Dataset::load(&p).unwrap();
        let err = d.require_column("floor").unwrap_err().to_string();
        assert!(err.contains("`floor`") && err.contains("place"), "{err}");
    }

    #[test]
    fn empty_label_names_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = write_csv(dir.path(), "path,place\na.jpg,kitchen\nb.jpg,\n");
        let d = Dataset::load(&p).unwrap();
        let err = d.require_column("place").unwrap_err().to_string();
        assert!(err.contains("line 3"), "{err}");
    }

    #[test]
    fn walk_order_is_clip_then_frame() {
        let dir = tempfile::tempdir().unwrap();
        let p = write_csv(
            dir.path(),
            "path,clip,frame\nb2,b,2\na3,a,3\nb1,b,1\na1,a,1\n",
        );
        let d = Dataset::load(&p).unwrap();
        let names: Vec<_> = d
            .in_walk_order()
            .iter()
            .map(|f| f.path.file_name().unwrap().to_str().unwrap().to_owned())
            .collect();
        assert_eq!(names, ["b1", "b2", "a1", "a3"]);
    }

    #[test]
    fn bad_frame_index_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = write_csv(dir.path(), "path,frame\na.jpg,x\n");
        assert!(matches!(
            Dataset::load(&p),
            Err(DatasetError::BadFrameIndex { line: 2, .. })
        ));
    }

    proptest::proptest! {
        #![proptest_config(crate::fuzz::config())]
        #[test]
        fn fuzz_labels_csv_never_panics(text in crate::fuzz::outside_text(vec![
            "path,place,floor,clip,frame,split\nf/a.jpg,floor1__hall,floor1,c1,0,gallery\nf/b.jpg,floor1__hall,floor1,c1,1,query\n".to_owned(),
            "path,frame\n\"q\"\"uoted\",7\n".to_owned(),
        ])) {
            if let Ok(ds) = Dataset::parse(Path::new("fuzz/labels.csv"), text.as_bytes()) {
                let _ = ds.in_walk_order();
                for f in &ds.frames {
                    let _ = (f.clip(), f.frame_index());
                }
            }
        }
    }
}
