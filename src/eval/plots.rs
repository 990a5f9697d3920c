//! PNG figures of an evaluation: confusion matrices (the paper's Fig. 5) and
//! query / top-5 retrieval sheets (Fig. 3). The confusion plot is drawn for
//! the site report too (`landmarks check --plot`), so it reads at a hundred
//! places and more: grouped by floor in the building's order, each floor
//! named on both axes, with a colour scale.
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
use crate::pressure::sim::floor_level;
use crate::recognizer::landmarks::Level;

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
/// Caption text under a thumbnail (px): its place label in at most
/// LABEL_LINES lines, then a line for its score.
const CAPTION_PX: f32 = 12.0;
const LABEL_LINES: usize = 2;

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
        self.draw(img, size, color, text, |lx, ly| (x + lx, y + ly));
    }

    /// Draw `text` turned a quarter left, reading upwards: it starts at
    /// `y_bottom` and its line's top is at `x` (column labels, which would
    /// not fit across a narrow column).
    fn text_up(
        &self,
        img: &mut RgbImage,
        x: i32,
        y_bottom: i32,
        size: f32,
        color: Rgb<u8>,
        text: &str,
    ) {
        self.draw(img, size, color, text, |lx, ly| (x + ly, y_bottom - lx));
    }

    /// Rasterise `text` in line coordinates (origin at the line's top-left,
    /// y down) and blend each covered pixel at `place(x, y)` of `img`.
    fn draw(
        &self,
        img: &mut RgbImage,
        size: f32,
        color: Rgb<u8>,
        text: &str,
        place: impl Fn(i32, i32) -> (i32, i32),
    ) {
        let Some(font) = &self.font else { return };
        let scaled = font.as_scaled(PxScale::from(size));
        let mut caret = 0.0;
        let baseline = scaled.ascent();
        for ch in text.chars() {
            let id = scaled.glyph_id(ch);
            let glyph = id.with_scale_and_position(size, point(caret, baseline));
            caret += scaled.h_advance(id);
            if let Some(outline) = font.outline_glyph(glyph) {
                let b = outline.px_bounds();
                outline.draw(|gx, gy, cov| {
                    let (px, py) = place(b.min.x as i32 + gx as i32, b.min.y as i32 + gy as i32);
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

    /// Pixels from a line's top to the next line's (ascent to descent); the
    /// size itself without a font, so layouts stay the same shape.
    fn line_height(&self, size: f32) -> f32 {
        match &self.font {
            Some(font) => {
                let scaled = font.as_scaled(PxScale::from(size));
                scaled.ascent() - scaled.descent()
            }
            None => size,
        }
    }
}

/// `text` in at most `lines` lines no wider than `max_w` as `width`
/// measures them: each line broken after the last space or run of `_` that
/// fits (place labels are `floor10__hallway`), or mid-word when none does;
/// what does not fit on the last line is cut with an ellipsis.
fn wrap(text: &str, max_w: f32, lines: usize, width: impl Fn(&str) -> f32) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = text;
    while !rest.is_empty() && out.len() < lines {
        if width(rest) <= max_w {
            out.push(rest.to_owned());
            return out;
        }
        if out.len() + 1 == lines {
            out.push(ellipsised(rest, max_w, &width));
            return out;
        }
        // Byte ends of the prefixes that fit, longest last; at least one
        // character, so every line takes something.
        let fitting: Vec<usize> = rest
            .char_indices()
            .map(|(i, c)| i + c.len_utf8())
            .take_while(|&end| width(&rest[..end]) <= max_w)
            .collect();
        let hard = fitting
            .last()
            .copied()
            .unwrap_or_else(|| rest.chars().next().map_or(rest.len(), char::len_utf8));
        let soft = fitting
            .iter()
            .rev()
            .find(|&&end| rest[..end].ends_with(['_', ' ']) && !rest[end..].starts_with('_'))
            .copied();
        let end = soft.unwrap_or(hard);
        out.push(rest[..end].trim_end().to_owned());
        rest = rest[end..].trim_start();
    }
    out
}

/// `text` cut to fit `max_w`, ending in "…".
fn ellipsised(text: &str, max_w: f32, width: impl Fn(&str) -> f32) -> String {
    let mut cut = text.to_owned();
    while !cut.is_empty() && width(&format!("{cut}…")) > max_w {
        cut.pop();
    }
    format!("{cut}…")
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
            (support > 0).then(|| f64::from(cell.confusion.get(t, p)) / f64::from(support))
        });
        save(&img, &path)?;
        written.push(path);

        // A sheet needs neighbours among the evaluation's frames: a site's
        // landmarks (`eval --site`) are not, and their sheet would be empty.
        if cell.classifier == Classifier::Knn && cell.first_run.iter().any(|o| !o.top.is_empty()) {
            let path = dir.join(format!("retrieval_{}.png", cell.descriptor));
            save(&retrieval_sheet(&pen, out, cell, seed), &path)?;
            written.push(path);
        }
    }
    Ok(written)
}

fn save(img: &RgbImage, path: &Path) -> Result<(), PlotError> {
    img.save(path).map_err(|source| PlotError::Write {
        path: path.to_owned(),
        source,
    })
}

/// Write the confusion plot of `classes` to `path` (PNG), the one `eval
/// --plots` draws: `frac(t, p)` is the share of true class `t`'s frames
/// taken for class `p`, None when `t` has no frames to count.
pub fn write_confusion(
    path: &Path,
    title: &str,
    classes: &[String],
    frac: impl Fn(usize, usize) -> Option<f64>,
) -> Result<(), PlotError> {
    save(&confusion_image(&Pen::load(), title, classes, frac), path)
}

/// The order classes are drawn in: grouped by floor (a label's part before
/// its first `__`), the floors as the building stacks them, lowest first
/// (`basement4` .. `basement0`, `floor3` .. `floor23`: the level
/// [`floor_level`] reads), floors without a number after those by name;
/// by label within a floor. Returns class indices.
pub fn floor_order(classes: &[String]) -> Vec<usize> {
    let key = |c: usize| {
        let floor = Level::Floor.of(&classes[c]);
        let level = floor_level(floor);
        (level.is_none(), level, floor, classes[c].as_str())
    };
    let mut order: Vec<usize> = (0..classes.len()).collect();
    order.sort_by(|&a, &b| key(a).cmp(&key(b)));
    order
}

/// What a row or column is labelled with beside its floor's label: the
/// label after the floor (`hallway` of `floor10__hallway`), or all of a
/// label of one part.
fn place_part(label: &str) -> &str {
    label.split_once("__").map_or(label, |(_, rest)| rest)
}

/// Place labels on the axes (px): 12 px DejaVu Sans reads on a screen at
/// 100 % zoom, where a plot is looked at.
const LABEL_PX: f32 = 12.0;
const FLOOR_PX: f32 = 13.0;
const TITLE_PX: f32 = 18.0;
/// The side of a class's cell: the smallest holds a line of LABEL_PX (DejaVu
/// Sans' line is 1.17 times its size).
const MIN_CELL: u32 = 16;
const MAX_CELL: u32 = 32;
/// The grid is sized towards this side, within the cell bounds.
const GRID_PX: u32 = 1600;
/// Past this many classes a labelled grid (MIN_CELL each) would be a
/// picture of many megapixels: cells shrink to fit GRID_PX instead and only
/// the floors are labelled.
const MAX_LABELLED: usize = 300;
/// Outer margin, and the space between a label and what it labels.
const MARGIN: u32 = 8;
const GAP: u32 = 6;
/// The line between two floors' cells.
const RULE_PX: u32 = 1;
const BAR_W: u32 = 18;
const BAR_MAX_H: u32 = 400;
const TICK_W: u32 = 5;
/// The scale bar's ticks: shares of the true class's frames.
const TICKS: [(f64, &str); 3] = [(0.0, "0 %"), (0.5, "50 %"), (1.0, "100 %")];
const BAR_CAPTION: &str = "share of the true place's frames";
const NO_DATA_CAPTION: &str = "not tested";
const FOOTNOTE: &str =
    "rows: the true place; columns: the place it was taken for; grouped by floor, lowest first";

const RULE: Rgb<u8> = Rgb([96, 96, 96]);
/// A row whose true class had no frames to count: not white, which would
/// read as "never named right", and light, since in a site report most
/// rows can be places walked once.
const NO_DATA: Rgb<u8> = Rgb([235, 235, 235]);

/// Where each part of a confusion plot goes, in pixels.
#[derive(Debug)]
struct ConfusionLayout {
    /// Class index at each row / column.
    order: Vec<usize>,
    /// Rows (and columns) of each floor, in order.
    floors: Vec<std::ops::Range<usize>>,
    /// Offset of each row's (column's) cell from the grid's edge: cells
    /// side by side, RULE_PX more between two floors.
    offsets: Vec<u32>,
    cell: u32,
    labelled: bool,
    /// The grid's top-left corner and side.
    grid_x: u32,
    grid_y: u32,
    grid: u32,
    /// Right edge of the floor labels left of the grid, bottom edge of those
    /// above it.
    floor_band: u32,
    bar_x: u32,
    bar_h: u32,
    width: u32,
    height: u32,
}

impl ConfusionLayout {
    fn new(pen: &Pen, classes: &[String]) -> ConfusionLayout {
        let n = classes.len();
        let order = floor_order(classes);
        let mut floors: Vec<std::ops::Range<usize>> = Vec::new();
        for (pos, &c) in order.iter().enumerate() {
            let floor = Level::Floor.of(&classes[c]);
            match floors.last_mut() {
                Some(last) if Level::Floor.of(&classes[order[last.start]]) == floor => {
                    last.end = pos + 1;
                }
                _ => floors.push(pos..pos + 1),
            }
        }
        let labelled = n <= MAX_LABELLED;
        let fit = GRID_PX / n.max(1) as u32;
        let cell = if labelled {
            fit.clamp(MIN_CELL, MAX_CELL)
        } else {
            fit.max(1)
        };
        let mut offsets = Vec::with_capacity(n);
        for (g, range) in floors.iter().enumerate() {
            for pos in range.clone() {
                offsets.push(pos as u32 * cell + g as u32 * RULE_PX);
            }
        }
        let grid = offsets.last().map_or(0, |o| o + cell);

        let floor_w = widest(pen, FLOOR_PX, classes.iter().map(|c| Level::Floor.of(c)));
        let place_w = if labelled {
            widest(pen, LABEL_PX, classes.iter().map(|c| place_part(c)))
        } else {
            0
        };
        // The label bands are as deep above the grid as they are wide left
        // of it: the column labels are the row labels turned upright.
        let bands = floor_w + GAP + place_w + GAP;
        let title_h = MARGIN + pen.line_height(TITLE_PX).ceil() as u32 + GAP;
        let grid_x = MARGIN + bands;
        let grid_y = title_h + bands;

        let line = pen.line_height(LABEL_PX).ceil() as u32;
        let bar_x = grid_x + grid + 3 * GAP;
        let bar_h = grid
            .min(BAR_MAX_H)
            .max(pen.width(LABEL_PX, BAR_CAPTION).ceil() as u32);
        let ticks_w = widest(
            pen,
            LABEL_PX,
            TICKS.iter().map(|t| t.1).chain([NO_DATA_CAPTION]),
        );
        let width = (bar_x + BAR_W + TICK_W + GAP + ticks_w + GAP + line + MARGIN)
            .max(MARGIN + pen.width(LABEL_PX, FOOTNOTE).ceil() as u32 + MARGIN);
        // Below the grid or the bar and its no-data swatch, whichever is
        // lower: the footnote.
        let height =
            (grid_y + grid).max(grid_y + bar_h + 2 * GAP + BAR_W) + 2 * GAP + line + MARGIN;
        ConfusionLayout {
            order,
            floors,
            offsets,
            cell,
            labelled,
            grid_x,
            grid_y,
            grid,
            floor_band: MARGIN + floor_w,
            bar_x,
            bar_h,
            width,
            height,
        }
    }

    /// The top-left corner of the cell of row `r`, column `c` (positions,
    /// not class indices).
    fn cell_at(&self, r: usize, c: usize) -> (u32, u32) {
        (self.grid_x + self.offsets[c], self.grid_y + self.offsets[r])
    }

    /// The scale bar's y for share `v`: 100 % at its top.
    fn bar_y(&self, v: f64) -> u32 {
        self.grid_y
            + ((1.0 - v.clamp(0.0, 1.0)) * f64::from(self.bar_h.saturating_sub(1))).round() as u32
    }
}

/// Row-normalised confusion matrix: rows are the true class, columns the
/// predicted one, darker is more of that row's frames (`frac`, None for a
/// true class without frames, drawn grey); classes grouped by floor in the
/// building's order, a line between two floors, a colour scale beside it.
fn confusion_image(
    pen: &Pen,
    title: &str,
    classes: &[String],
    frac: impl Fn(usize, usize) -> Option<f64>,
) -> RgbImage {
    let lay = ConfusionLayout::new(pen, classes);
    let mut img = RgbImage::from_pixel(lay.width, lay.height, WHITE);
    pen.text(
        &mut img,
        MARGIN as i32,
        MARGIN as i32,
        TITLE_PX,
        BLACK,
        title,
    );
    let cell = lay.cell;
    let mut missing = false;
    for (r, &t) in lay.order.iter().enumerate() {
        for (c, &p) in lay.order.iter().enumerate() {
            let v = frac(t, p);
            missing |= v.is_none();
            let (x, y) = lay.cell_at(r, c);
            fill(&mut img, x, y, cell, cell, v.map_or(NO_DATA, heat));
        }
    }

    // The rules between floors run out through both label bands, so a
    // floor's label and its places read as one block.
    let (gx, gy, grid) = (lay.grid_x, lay.grid_y, lay.grid);
    for range in lay.floors.iter().skip(1) {
        let at = lay.offsets[range.start] - RULE_PX;
        fill(&mut img, MARGIN, gy + at, gx - MARGIN + grid, RULE_PX, RULE);
        let top = gy - (gx - MARGIN);
        fill(&mut img, gx + at, top, RULE_PX, gy - top + grid, RULE);
    }
    outline(&mut img, gx - 1, gy - 1, grid + 2, grid + 2, RULE);

    let line = pen.line_height(LABEL_PX);
    let centred = |extent: u32, h: f32| ((extent as f32 - h) / 2.0).max(0.0) as u32;
    if lay.labelled {
        for (pos, &class) in lay.order.iter().enumerate() {
            let text = place_part(&classes[class]);
            let along = lay.offsets[pos] + centred(cell, line);
            let w = pen.width(LABEL_PX, text).ceil() as u32;
            let right = (gx - GAP) as i32;
            pen.text(
                &mut img,
                right - w as i32,
                (gy + along) as i32,
                LABEL_PX,
                BLACK,
                text,
            );
            pen.text_up(
                &mut img,
                (gx + along) as i32,
                (gy - GAP) as i32,
                LABEL_PX,
                BLACK,
                text,
            );
        }
    }
    let floor_line = pen.line_height(FLOOR_PX);
    let floor_bottom = gy - (gx - lay.floor_band);
    for range in &lay.floors {
        let start = lay.offsets[range.start];
        let extent = lay.offsets[range.end - 1] + cell - start;
        if (extent as f32) < floor_line {
            continue;
        }
        let floor = Level::Floor.of(&classes[lay.order[range.start]]);
        let along = start + centred(extent, floor_line);
        pen.text(
            &mut img,
            MARGIN as i32,
            (gy + along) as i32,
            FLOOR_PX,
            BLACK,
            floor,
        );
        pen.text_up(
            &mut img,
            (gx + along) as i32,
            floor_bottom as i32,
            FLOOR_PX,
            BLACK,
            floor,
        );
    }

    // The colour scale: the map itself, top to bottom, and its ticks.
    for y in lay.bar_y(1.0)..=lay.bar_y(0.0) {
        let v = 1.0 - f64::from(y - gy) / f64::from(lay.bar_h.saturating_sub(1).max(1));
        fill(&mut img, lay.bar_x, y, BAR_W, 1, heat(v));
    }
    outline(
        &mut img,
        lay.bar_x - 1,
        gy - 1,
        BAR_W + 2,
        lay.bar_h + 2,
        RULE,
    );
    let tick_x = lay.bar_x + BAR_W + 1;
    let ticks_x = tick_x + TICK_W + GAP / 2;
    let mut ticks_w = 0;
    for (v, text) in TICKS {
        let y = lay.bar_y(v);
        fill(&mut img, tick_x, y, TICK_W, 1, RULE);
        let top = y as f32 - line / 2.0;
        pen.text(&mut img, ticks_x as i32, top as i32, LABEL_PX, BLACK, text);
        ticks_w = ticks_w.max(pen.width(LABEL_PX, text).ceil() as u32);
    }
    let caption_w = pen.width(LABEL_PX, BAR_CAPTION);
    let caption_bottom = gy as f32 + (lay.bar_h as f32 + caption_w) / 2.0;
    pen.text_up(
        &mut img,
        (ticks_x + ticks_w + GAP) as i32,
        caption_bottom as i32,
        LABEL_PX,
        BLACK,
        BAR_CAPTION,
    );
    if missing {
        let y = gy + lay.bar_h + 2 * GAP;
        fill(&mut img, lay.bar_x, y, BAR_W, BAR_W, NO_DATA);
        outline(&mut img, lay.bar_x - 1, y - 1, BAR_W + 2, BAR_W + 2, RULE);
        let top = y as f32 + (BAR_W as f32 - line) / 2.0;
        pen.text(
            &mut img,
            ticks_x as i32,
            top as i32,
            LABEL_PX,
            BLACK,
            NO_DATA_CAPTION,
        );
    }
    let foot = lay.height - MARGIN - line.ceil() as u32;
    pen.text(
        &mut img,
        MARGIN as i32,
        foot as i32,
        LABEL_PX,
        BLACK,
        FOOTNOTE,
    );
    img
}

/// The width of the widest of `texts`, whole pixels.
fn widest<'a>(pen: &Pen, size: f32, texts: impl Iterator<Item = &'a str>) -> u32 {
    texts
        .map(|t| pen.width(size, t).ceil() as u32)
        .max()
        .unwrap_or(0)
}

/// A one-pixel frame whose outer corner is (x, y).
fn outline(img: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, color: Rgb<u8>) {
    fill(img, x, y, w, 1, color);
    fill(img, x, y + h - 1, w, 1, color);
    fill(img, x, y, 1, h, color);
    fill(img, x + w - 1, y, 1, h, color);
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
    let line = pen.line_height(CAPTION_PX).ceil() as u32;
    let caption_top = THUMB_H + 10;
    let row_h = caption_top + (LABEL_LINES as u32 + 1) * line + pad;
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
        let mut draw = |col: u32, path: &Path, border: Option<Rgb<u8>>, label: &str, note: &str| {
            let x = col * (THUMB_W + 2 * pad) + 10;
            if let Some(c) = border {
                fill(&mut img, x - 4, y, THUMB_W + 8, THUMB_H + 8, c);
            }
            imageops::overlay(&mut img, &thumbnail(path), i64::from(x), i64::from(y + 4));
            // As wide as its thumbnail, so neighbouring captions never
            // meet; the note (the score) on a line of its own, so a long
            // label cannot push it out.
            let mut lines = wrap(label, THUMB_W as f32, LABEL_LINES, |t| {
                pen.width(CAPTION_PX, t)
            });
            lines.push(note.to_owned());
            for (i, text) in lines.iter().enumerate() {
                let top = y + caption_top + i as u32 * line;
                pen.text(&mut img, x as i32, top as i32, CAPTION_PX, BLACK, text);
            }
        };
        let qf = &out.frames[q.frame];
        draw(0, &qf.path, None, &out.classes[q.truth as usize], "query");
        for (i, m) in q.top.iter().take(SHEET_NEIGHBOURS).enumerate() {
            let same = m.class == q.truth;
            draw(
                1 + i as u32,
                &out.frames[m.index].path,
                Some(if same { GREEN } else { RED }),
                &out.classes[m.class as usize],
                &format!("r = {:.3}", m.score),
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

    fn labels(names: &[&str]) -> Vec<String> {
        names.iter().map(|&n| n.to_owned()).collect()
    }

    #[test]
    fn floors_are_ordered_as_the_building_stacks_them() {
        let classes = labels(&[
            "floor10__hallway",
            "lobby",
            "floor3__stairs",
            "basement0__lift",
            "basement4__cafe",
            "floor10__elevator",
            "floor23__stairs",
            "basement2__lift_buttons",
            "floor9__hallway",
        ]);
        let order: Vec<&str> = floor_order(&classes)
            .into_iter()
            .map(|c| classes[c].as_str())
            .collect();
        assert_eq!(
            order,
            [
                "basement4__cafe",
                "basement2__lift_buttons",
                "basement0__lift",
                "floor3__stairs",
                "floor9__hallway",
                "floor10__elevator",
                "floor10__hallway",
                "floor23__stairs",
                "lobby",
            ]
        );
        let lay = ConfusionLayout::new(&Pen { font: None }, &classes);
        let floors: Vec<usize> = lay.floors.iter().map(|r| r.len()).collect();
        assert_eq!(floors, [1, 1, 1, 1, 1, 2, 1, 1]);
    }

    /// Every (true, predicted) pair has its own cell in the colour of its
    /// share, wherever the floor order puts it; rules part the floors.
    #[test]
    fn confusion_image_draws_one_cell_per_pair_and_rules_between_floors() {
        let pen = Pen { font: None };
        let classes = labels(&[
            "floor10__hallway",
            "basement2__lift",
            "floor10__stairs",
            "floor3__kitchen",
            "basement2__food_corner",
        ]);
        let n = classes.len();
        let frac = |t: usize, p: usize| Some((t * n + p) as f64 / (n * n - 1) as f64);
        let img = confusion_image(&pen, "t", &classes, frac);
        let lay = ConfusionLayout::new(&pen, &classes);
        assert_eq!((img.width(), img.height()), (lay.width, lay.height));
        assert_eq!(lay.cell, MAX_CELL);
        // Three floors: two rules inside the grid.
        assert_eq!(lay.grid, n as u32 * lay.cell + 2 * RULE_PX);
        for (r, &t) in lay.order.iter().enumerate() {
            for (c, &p) in lay.order.iter().enumerate() {
                let (x, y) = lay.cell_at(r, c);
                let mid = img.get_pixel(x + lay.cell / 2, y + lay.cell / 2);
                assert_eq!(*mid, heat(frac(t, p).unwrap()), "true {t}, taken for {p}");
            }
        }
        let second_floor = lay.floors[1].start;
        let (x, y) = lay.cell_at(second_floor, second_floor);
        assert_eq!(*img.get_pixel(x - 1, y + 2), RULE);
        assert_eq!(*img.get_pixel(x + 2, y - 1), RULE);
        assert_eq!(*img.get_pixel(lay.grid_x + 2, y - 1), RULE);
    }

    #[test]
    fn confusion_image_has_a_scale_bar_and_marks_rows_without_frames() {
        let pen = Pen { font: None };
        let classes = labels(&["floor1__a", "floor1__b", "floor2__a"]);
        let img = confusion_image(&pen, "t", &classes, |t, p| {
            (t != 2).then_some(if t == p { 1.0 } else { 0.0 })
        });
        let lay = ConfusionLayout::new(&pen, &classes);
        let bar = |v: f64| *img.get_pixel(lay.bar_x + BAR_W / 2, lay.bar_y(v));
        assert_eq!(bar(1.0), heat(1.0));
        assert_eq!(bar(0.0), heat(0.0));
        let lum = |c: Rgb<u8>| c.0.iter().map(|&v| u32::from(v)).sum::<u32>();
        assert!(lum(bar(1.0)) < lum(bar(0.5)) && lum(bar(0.5)) < lum(bar(0.0)));
        // The row of the class without frames is grey, and so is the
        // swatch under the bar that says so.
        let row = lay.order.iter().position(|&c| c == 2).unwrap();
        let (x, y) = lay.cell_at(row, 0);
        assert_eq!(*img.get_pixel(x + 1, y + 1), NO_DATA);
        let swatch_y = lay.grid_y + lay.bar_h + 2 * GAP + BAR_W / 2;
        assert_eq!(*img.get_pixel(lay.bar_x + BAR_W / 2, swatch_y), NO_DATA);
    }

    /// The benchmark's 102 places keep cells a label line high: the image
    /// grows instead.
    #[test]
    fn a_hundred_places_keep_labelled_cells() {
        let classes: Vec<String> = (0..102)
            .map(|i| format!("floor{}__place{i}", i / 4))
            .collect();
        let lay = ConfusionLayout::new(&Pen { font: None }, &classes);
        assert!(lay.labelled);
        assert_eq!(lay.cell, MIN_CELL);
        assert_eq!(lay.floors.len(), 26);
        assert_eq!(lay.grid, 102 * MIN_CELL + 25 * RULE_PX);
        assert!(lay.width > lay.grid && lay.height > lay.grid);
    }

    /// Ten pixels a character: what fits is countable.
    fn ten_px(text: &str) -> f32 {
        text.chars().count() as f32 * 10.0
    }

    #[test]
    fn captions_wrap_after_an_underscore_and_end_in_an_ellipsis() {
        let check = |text: &str, lines: usize, expected: &[&str]| {
            assert_eq!(wrap(text, 120.0, lines, ten_px), expected, "{text}");
        };
        check("short", 2, &["short"]);
        check("floor1__a r=0.5", 2, &["floor1__a", "r=0.5"]);
        check(
            "floor10__hallway r=0.652",
            2,
            &["floor10__", "hallway r=0…"],
        );
        check(
            "basement0__behinddesk_walldisplay",
            2,
            &["basement0__", "behinddesk_…"],
        );
        check(
            "basement0__behinddesk_walldisplay",
            3,
            &["basement0__", "behinddesk_", "walldisplay"],
        );
        check("floor10__hallway", 1, &["floor10__ha…"]);
        check("abcdefghijklmnop", 2, &["abcdefghijkl", "mnop"]);
        check(
            "abcdefghijklmnopqrstuvwxyz",
            2,
            &["abcdefghijkl", "mnopqrstuvw…"],
        );
        for text in [
            "floor10__hallway r=0.652",
            "basement0__behinddesk_walldisplay",
        ] {
            for line in wrap(text, 120.0, 2, ten_px) {
                assert!(ten_px(&line) <= 120.0, "{line:?} of {text:?}");
            }
        }
    }
}
