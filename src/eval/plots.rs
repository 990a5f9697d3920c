//! PNG figures of an evaluation: confusion matrices (the paper's Fig. 5) and
//! query / top-5 retrieval sheets (Fig. 3).
//!
//! Drawn straight into an RGB image; text uses a system TrueType font
//! (DejaVu Sans, Debian's `fonts-dejavu-core`, or `$ROOMSENSE_FONT`). Without
//! a font the figures are still drawn, unlabelled, and a warning says why.

use std::path::{Path, PathBuf};

use ab_glyph::{Font, FontVec, PxScale, ScaleFont, point};
use image::{Rgb, RgbImage, imageops};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::{Classifier, EvalOutput};

/// Where a font is looked for, in order, after `$ROOMSENSE_FONT`.
const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];
/// Queries per retrieval sheet.
const SHEET_QUERIES: usize = 6;
/// Neighbours shown per query (Fig. 3 shows 5).
const SHEET_NEIGHBOURS: usize = 5;
const THUMB_W: u32 = 192;
const THUMB_H: u32 = 108;

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
const GREEN: Rgb<u8> = Rgb([30, 170, 60]);
const RED: Rgb<u8> = Rgb([210, 40, 40]);

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot create plot folder {path}: {source}")]
    Folder {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write plot {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
}

/// Text drawing, or nothing when no font could be loaded.
struct Pen {
    font: Option<FontVec>,
}

impl Pen {
    fn load() -> Pen {
        let candidates = std::env::var_os("ROOMSENSE_FONT")
            .map(PathBuf::from)
            .into_iter()
            .chain(FONT_PATHS.iter().map(PathBuf::from));
        for path in candidates {
            if let Ok(bytes) = std::fs::read(&path)
                && let Ok(font) = FontVec::try_from_vec(bytes)
            {
                return Pen { font: Some(font) };
            }
        }
        tracing::warn!(
            looked_in = ?FONT_PATHS,
            "no TrueType font found (apt-get install fonts-dejavu-core, or set ROOMSENSE_FONT): plots will have no labels"
        );
        Pen { font: None }
    }

    /// Draw `text` with its top-left corner at (x, y), `size` pixels high.
    fn text(&self, img: &mut RgbImage, x: i32, y: i32, size: f32, color: Rgb<u8>, text: &str) {
        let Some(font) = &self.font else { return };
        let scaled = font.as_scaled(PxScale::from(size));
        let mut caret = x as f32;
        let baseline = y as f32 + scaled.ascent();
        for ch in text.chars() {
            let id = scaled.glyph_id(ch);
            let glyph = id.with_scale_and_position(size, point(caret, baseline));
            caret += scaled.h_advance(id);
            if let Some(outline) = font.outline_glyph(glyph) {
                let b = outline.px_bounds();
                outline.draw(|gx, gy, cov| {
                    let px = b.min.x as i32 + gx as i32;
                    let py = b.min.y as i32 + gy as i32;
                    if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height()
                    {
                        let p = img.get_pixel_mut(px as u32, py as u32);
                        for c in 0..3 {
                            p.0[c] = (f32::from(p.0[c]) * (1.0 - cov) + f32::from(color.0[c]) * cov)
                                as u8;
                        }
                    }
                });
            }
        }
    }

    fn width(&self, size: f32, text: &str) -> f32 {
        let Some(font) = &self.font else { return 0.0 };
        let scaled = font.as_scaled(PxScale::from(size));
        text.chars()
            .map(|c| scaled.h_advance(scaled.glyph_id(c)))
            .sum()
    }
}

fn fill(img: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, color: Rgb<u8>) {
    for yy in y..(y + h).min(img.height()) {
        for xx in x..(x + w).min(img.width()) {
            img.put_pixel(xx, yy, color);
        }
    }
}

/// A perceptually ordered white -> blue -> dark map for fractions in [0, 1].
fn heat(v: f64) -> Rgb<u8> {
    let stops = [
        (0.0, [255.0, 255.0, 255.0]),
        (0.3, [158.0, 202.0, 225.0]),
        (0.7, [33.0, 113.0, 181.0]),
        (1.0, [8.0, 29.0, 88.0]),
    ];
    let v = v.clamp(0.0, 1.0);
    for w in stops.windows(2) {
        let ((a, ca), (b, cb)) = (w[0], w[1]);
        if v <= b {
            let t = (v - a) / (b - a);
            return Rgb([0, 1, 2].map(|i| (ca[i] + (cb[i] - ca[i]) * t) as u8));
        }
    }
    Rgb([8, 29, 88])
}

/// Write every figure of `out` into `dir`; returns the files written.
pub fn write_all(out: &EvalOutput, dir: &Path, seed: u64) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Folder {
        path: dir.to_owned(),
        source,
    })?;
    let pen = Pen::load();
    let mut written = Vec::new();
    for cell in &out.cells {
        let name = format!(
            "confusion_{}_{}.png",
            cell.descriptor,
            cell.classifier.name()
        );
        let path = dir.join(name);
        let title = format!(
            "{} / {}: {} accuracy {:.1}% ({})",
            cell.descriptor,
            cell.classifier.name(),
            out.label,
            cell.accuracy_mean_std().0 * 100.0,
            out.protocol
        );
        let img = confusion_image(&pen, &title, &out.classes, |t, p| {
            let support = cell.confusion.support(t);
            if support == 0 {
                0.0
            } else {
                f64::from(cell.confusion.get(t, p)) / f64::from(support)
            }
        });
        img.save(&path).map_err(|source| PlotError::Write {
            path: path.clone(),
            source,
        })?;
        written.push(path);

        if cell.classifier == Classifier::Knn {
            let path = dir.join(format!("retrieval_{}.png", cell.descriptor));
            let img = retrieval_sheet(&pen, out, cell, seed);
            img.save(&path).map_err(|source| PlotError::Write {
                path: path.clone(),
                source,
            })?;
            written.push(path);
        }
    }
    Ok(written)
}

/// Row-normalised confusion matrix: rows are the true class, columns the
/// predicted one; darker is more of that row's queries.
fn confusion_image(
    pen: &Pen,
    title: &str,
    classes: &[String],
    frac: impl Fn(usize, usize) -> f64,
) -> RgbImage {
    let n = classes.len().max(1);
    let cell = (960 / n as u32).clamp(4, 28);
    let label_size = (cell as f32 * 0.8).clamp(7.0, 14.0);
    let label_w = classes
        .iter()
        .map(|c| pen.width(label_size, c))
        .fold(0.0, f32::max) as u32
        + 8;
    let top = 40 + label_size as u32 + 6;
    let grid = cell * n as u32;
    let mut img = RgbImage::from_pixel(label_w + grid + 20, top + grid + 30, WHITE);
    pen.text(&mut img, 8, 8, 18.0, BLACK, title);
    for (t, class) in classes.iter().enumerate() {
        let y = top + t as u32 * cell;
        if cell >= 7 {
            pen.text(&mut img, 4, y as i32, label_size, BLACK, class);
        }
        for p in 0..n {
            fill(
                &mut img,
                label_w + p as u32 * cell,
                y,
                cell,
                cell,
                heat(frac(t, p)),
            );
        }
    }
    // Column indices every few classes (names would not fit across).
    let every = (n / 20).max(1);
    for p in (0..n).step_by(every) {
        pen.text(
            &mut img,
            (label_w + p as u32 * cell) as i32,
            40,
            label_size,
            BLACK,
            &p.to_string(),
        );
    }
    pen.text(
        &mut img,
        label_w as i32,
        (top + grid + 8) as i32,
        12.0,
        BLACK,
        "rows: true class, columns: predicted (index = row order)",
    );
    img
}

fn thumbnail(path: &Path) -> RgbImage {
    match image::open(path) {
        Ok(img) => imageops::resize(
            &img.to_rgb8(),
            THUMB_W,
            THUMB_H,
            imageops::FilterType::Triangle,
        ),
        Err(_) => RgbImage::from_pixel(THUMB_W, THUMB_H, Rgb([128, 128, 128])),
    }
}

/// A few queries (seeded choice), each with its five best gallery frames;
/// green border = same class as the query, red = another class.
fn retrieval_sheet(pen: &Pen, out: &EvalOutput, cell: &super::CellResult, seed: u64) -> RgbImage {
    let mut picks: Vec<&super::QueryOutcome> = cell.first_run.iter().collect();
    picks.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    picks.truncate(SHEET_QUERIES);
    let pad = 8;
    let row_h = THUMB_H + 2 * pad + 30;
    let cols = 1 + SHEET_NEIGHBOURS as u32;
    let mut img = RgbImage::from_pixel(
        cols * (THUMB_W + 2 * pad) + 20,
        40 + row_h * picks.len() as u32,
        WHITE,
    );
    pen.text(
        &mut img,
        8,
        8,
        18.0,
        BLACK,
        &format!(
            "{}: query (left) and its 5 most correlated gallery frames",
            cell.descriptor
        ),
    );
    for (r, q) in picks.iter().enumerate() {
        let y = 40 + r as u32 * row_h;
        let mut draw = |col: u32, path: &Path, border: Option<Rgb<u8>>, caption: &str| {
            let x = col * (THUMB_W + 2 * pad) + 10;
            if let Some(c) = border {
                fill(&mut img, x - 4, y, THUMB_W + 8, THUMB_H + 8, c);
            }
            imageops::overlay(&mut img, &thumbnail(path), i64::from(x), i64::from(y + 4));
            pen.text(
                &mut img,
                x as i32,
                (y + THUMB_H + 10) as i32,
                12.0,
                BLACK,
                caption,
            );
        };
        let qf = &out.frames[q.frame];
        draw(
            0,
            &qf.path,
            None,
            &format!("query: {}", out.classes[q.truth as usize]),
        );
        for (i, m) in q.top.iter().take(SHEET_NEIGHBOURS).enumerate() {
            let same = m.class == q.truth;
            draw(
                1 + i as u32,
                &out.frames[m.index].path,
                Some(if same { GREEN } else { RED }),
                &format!("{} r={:.3}", out.classes[m.class as usize], m.score),
            );
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heat_map_is_monotone_in_darkness() {
        let lum = |c: Rgb<u8>| u32::from(c.0[0]) + u32::from(c.0[1]) + u32::from(c.0[2]);
        let steps: Vec<u32> = (0..=10).map(|i| lum(heat(f64::from(i) / 10.0))).collect();
        assert!(steps.windows(2).all(|w| w[0] >= w[1]), "{steps:?}");
    }

    #[test]
    fn confusion_image_has_one_cell_per_pair() {
        let pen = Pen { font: None };
        let classes: Vec<String> = (0..10).map(|i| format!("c{i}")).collect();
        let img = confusion_image(&pen, "t", &classes, |t, p| if t == p { 1.0 } else { 0.0 });
        // Diagonal cells are the darkest colour.
        let cell = 28;
        let label_w = 8;
        let top = 40 + 14 + 6;
        let px = img.get_pixel(label_w + 3 * cell + cell / 2, top + 3 * cell + cell / 2);
        assert_eq!(*px, heat(1.0));
        let off = img.get_pixel(label_w + 4 * cell + cell / 2, top + 3 * cell + cell / 2);
        assert_eq!(*off, heat(0.0));
    }
}
