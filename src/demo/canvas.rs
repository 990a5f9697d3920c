//! Drawing: a float luma canvas, pixel rectangles, the primitives rooms are
//! made of (fills, gradients, outlines, discs, rings, lines), textures
//! ([`Pattern`]) and glyph-like text.

use image::GrayImage;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::camera::to_luma;
use super::random::{chance, uniform};

/// Luma canvas in float, 0-255 (clamped when converted).
pub(super) struct Canvas {
    pub(super) w: i32,
    pub(super) h: i32,
    pub(super) px: Vec<f32>,
}

/// Half-open pixel rectangle.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rect {
    pub(super) x0: i32,
    pub(super) y0: i32,
    pub(super) x1: i32,
    pub(super) y1: i32,
}

impl Rect {
    pub(super) fn new(x0: i32, y0: i32, x1: i32, y1: i32) -> Self {
        Rect { x0, y0, x1, y1 }
    }
    pub(super) fn w(self) -> i32 {
        self.x1 - self.x0
    }
    pub(super) fn h(self) -> i32 {
        self.y1 - self.y0
    }
    pub(super) fn inset(self, d: i32) -> Rect {
        Rect::new(self.x0 + d, self.y0 + d, self.x1 - d, self.y1 - d)
    }
}

impl Canvas {
    pub(super) fn new(w: u32, h: u32, v: f32) -> Self {
        Canvas {
            w: w as i32,
            h: h as i32,
            px: vec![v; (w * h) as usize],
        }
    }

    /// Set every pixel of `r` (clipped) to `f(x, y, old)`.
    pub(super) fn paint(&mut self, r: Rect, mut f: impl FnMut(i32, i32, f32) -> f32) {
        let (x0, x1) = (r.x0.max(0), r.x1.min(self.w));
        let (y0, y1) = (r.y0.max(0), r.y1.min(self.h));
        for y in y0..y1 {
            let row = (y * self.w) as usize;
            for x in x0..x1 {
                let p = &mut self.px[row + x as usize];
                *p = f(x, y, *p);
            }
        }
    }

    pub(super) fn fill(&mut self, r: Rect, v: f32) {
        self.paint(r, |_, _, _| v);
    }

    /// Vertical gradient from `top` to `bottom`.
    pub(super) fn gradient(&mut self, r: Rect, top: f32, bottom: f32) {
        let h = r.h().max(1) as f32;
        self.paint(r, |_, y, _| top + (bottom - top) * (y - r.y0) as f32 / h);
    }

    pub(super) fn outline(&mut self, r: Rect, t: i32, v: f32) {
        self.fill(Rect::new(r.x0, r.y0, r.x1, r.y0 + t), v);
        self.fill(Rect::new(r.x0, r.y1 - t, r.x1, r.y1), v);
        self.fill(Rect::new(r.x0, r.y0, r.x0 + t, r.y1), v);
        self.fill(Rect::new(r.x1 - t, r.y0, r.x1, r.y1), v);
    }

    /// A framed panel: border of tone `edge`, face `face`.
    pub(super) fn panel(&mut self, r: Rect, t: i32, face: f32, edge: f32) {
        self.fill(r, face);
        self.outline(r, t, edge);
    }

    pub(super) fn disc(&mut self, cx: f32, cy: f32, radius: f32, v: f32) {
        let r = Rect::new(
            (cx - radius).floor() as i32,
            (cy - radius).floor() as i32,
            (cx + radius).ceil() as i32 + 1,
            (cy + radius).ceil() as i32 + 1,
        );
        let r2 = radius * radius;
        self.paint(r, |x, y, old| {
            let (dx, dy) = (x as f32 - cx, y as f32 - cy);
            if dx * dx + dy * dy <= r2 { v } else { old }
        });
    }

    pub(super) fn ring(&mut self, cx: f32, cy: f32, radius: f32, t: f32, v: f32) {
        let r = Rect::new(
            (cx - radius).floor() as i32,
            (cy - radius).floor() as i32,
            (cx + radius).ceil() as i32 + 1,
            (cy + radius).ceil() as i32 + 1,
        );
        self.paint(r, |x, y, old| {
            let d = ((x as f32 - cx).powi(2) + (y as f32 - cy).powi(2)).sqrt();
            if d <= radius && d >= radius - t {
                v
            } else {
                old
            }
        });
    }

    /// A line `t` pixels thick, stamped square by square.
    pub(super) fn line(&mut self, (x0, y0): (f32, f32), (x1, y1): (f32, f32), t: i32, v: f32) {
        let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as i32;
        for s in 0..=steps {
            let k = s as f32 / steps as f32;
            let x = (x0 + k * (x1 - x0)).round() as i32 - t / 2;
            let y = (y0 + k * (y1 - y0)).round() as i32 - t / 2;
            self.fill(Rect::new(x, y, x + t, y + t), v);
        }
    }

    pub(super) fn into_gray(self) -> GrayImage {
        let (w, h) = (self.w as u32, self.h as u32);
        let px = self.px.into_iter().map(to_luma).collect();
        GrayImage::from_raw(w, h, px).unwrap_or_else(|| GrayImage::new(w, h))
    }
}

/// Textures for posters, rugs, tiles: ink coverage (0 or 1) at a point.
#[derive(Debug, Clone, Copy)]
pub(super) enum Pattern {
    Stripes { period: f32, angle: f32 },
    Checker { cell: f32, angle: f32 },
    Dots { spacing: f32, radius: f32 },
    Rings { period: f32 },
    Zigzag { period: f32, amp: f32 },
}

impl Pattern {
    pub(super) fn random(rng: &mut ChaCha8Rng) -> Pattern {
        match rng.random_range(0..5u32) {
            0 => Pattern::Stripes {
                period: uniform(rng, (8.0, 22.0)),
                angle: uniform(rng, (0.0, std::f32::consts::PI)),
            },
            1 => Pattern::Checker {
                cell: uniform(rng, (7.0, 18.0)),
                angle: if chance(rng, 0.5) {
                    0.0
                } else {
                    std::f32::consts::FRAC_PI_4
                },
            },
            2 => Pattern::Dots {
                spacing: uniform(rng, (10.0, 22.0)),
                radius: uniform(rng, (2.5, 5.0)),
            },
            3 => Pattern::Rings {
                period: uniform(rng, (8.0, 16.0)),
            },
            _ => Pattern::Zigzag {
                period: uniform(rng, (12.0, 24.0)),
                amp: uniform(rng, (4.0, 10.0)),
            },
        }
    }

    pub(super) fn ink(self, x: f32, y: f32, (cx, cy): (f32, f32)) -> bool {
        match self {
            Pattern::Stripes { period, angle } => {
                let d = x * angle.cos() + y * angle.sin();
                (d / period).rem_euclid(1.0) < 0.5
            }
            Pattern::Checker { cell, angle } => {
                let (s, c) = angle.sin_cos();
                let (u, v) = (x * c + y * s, -x * s + y * c);
                ((u / cell).floor() as i64 + (v / cell).floor() as i64).rem_euclid(2) == 0
            }
            Pattern::Dots { spacing, radius } => {
                let u = x.rem_euclid(spacing) - spacing / 2.0;
                let v = y.rem_euclid(spacing) - spacing / 2.0;
                u * u + v * v <= radius * radius
            }
            Pattern::Rings { period } => {
                let d = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
                (d / period).rem_euclid(1.0) < 0.5
            }
            Pattern::Zigzag { period, amp } => {
                let phase = (x / period).rem_euclid(1.0);
                let tri = (2.0 * phase - 1.0).abs() * amp;
                ((y + tri) / (2.0 * amp)).rem_euclid(1.0) < 0.5
            }
        }
    }
}

impl Canvas {
    /// Fill `r` with `pattern`: `ink` where it inks, `paper` elsewhere.
    pub(super) fn pattern(&mut self, r: Rect, pattern: Pattern, paper: f32, ink: f32) {
        let centre = ((r.x0 + r.x1) as f32 / 2.0, (r.y0 + r.y1) as f32 / 2.0);
        self.paint(r, |x, y, _| {
            if pattern.ink(x as f32, y as f32, centre) {
                ink
            } else {
                paper
            }
        });
    }

    /// Rows of glyph-like marks in `r`: words of 2-7 glyphs, each glyph one
    /// to three strokes between points of a 3x4 lattice (no font needed).
    pub(super) fn glyph_rows(&mut self, r: Rect, rng: &mut ChaCha8Rng, size: i32, ink: f32) {
        let gw = size * 2 / 3;
        let line_h = size + size / 2;
        let stroke = if size >= 14 { 2 } else { 1 };
        let mut y = r.y0;
        while y + size <= r.y1 {
            let mut x = r.x0;
            let row_end = r.x1 - rng.random_range(0..=(r.w() / 3).max(1));
            while x + gw <= row_end {
                let word = rng.random_range(2..=7);
                for _ in 0..word {
                    if x + gw > row_end {
                        break;
                    }
                    self.glyph(Rect::new(x, y, x + gw, y + size), stroke, rng, ink);
                    x += gw + (gw / 3).max(1);
                }
                x += gw;
            }
            y += line_h;
        }
    }

    /// One glyph in `cell`: one to three strokes `stroke` thick.
    fn glyph(&mut self, cell: Rect, stroke: i32, rng: &mut ChaCha8Rng, ink: f32) {
        let point = |rng: &mut ChaCha8Rng| {
            let i = rng.random_range(0..3) as f32;
            let j = rng.random_range(0..4) as f32;
            (
                cell.x0 as f32 + i * (cell.w() - 1) as f32 / 2.0,
                cell.y0 as f32 + j * (cell.h() - 1) as f32 / 3.0,
            )
        };
        for _ in 0..rng.random_range(1..=3) {
            let a = point(rng);
            let b = point(rng);
            self.line(a, b, stroke + 1, ink);
        }
    }
}
