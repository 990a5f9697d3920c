//! Rooms: the fittings the rooms of one kind share (wall finish, ceiling,
//! floor, lamps, doors), the shell every panorama is drawn on, the hallway
//! layout (doors, signs, the floor's stripe) and the light field.

use image::GrayImage;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::canvas::{Canvas, Pattern, Rect};
use super::furniture::{HALLWAY_FURNITURE, Piece, draw_piece, fill_bays, furniture_of, pick};
use super::random::{chance, stream, uniform};
use super::spec::{RoomKind, RoomSpec};
use super::{PANORAMA_HEIGHT, PANORAMA_WIDTH};

/// Vertical layout of every panorama (pixels from the top).
const CEILING_Y: i32 = 62;
pub(super) const SKIRTING_Y: i32 = 342;
const FLOOR_Y: i32 = 352;

/// What rooms of one kind share in a building: tones, wall finish, ceiling,
/// floor, lamps and, for hallways, the doors.
#[derive(Debug, Clone)]
struct Fittings {
    wall: f32,
    finish: WallFinish,
    ceiling: Ceiling,
    skirting: f32,
    floor: Floor,
    /// Lamp positions along the wall (x) and their strength.
    lamps: Vec<f32>,
    lamp_gain: f32,
    /// Left-to-right light fall-off across the panorama (windows at one end).
    tilt: f32,
    /// Hallways: doors (left edge, width) and their tones.
    doors: Vec<(i32, i32)>,
    door_face: f32,
    door_frame: f32,
}

/// How the bare wall looks behind the furniture. Each kind has its own, so
/// that the wall, which fills most of a view, already says which kind of
/// room it is.
#[derive(Debug, Clone, Copy)]
enum WallFinish {
    /// Wood panelling below `top`: boards `period` wide with dark seams.
    Panelling { top: i32, period: i32 },
    /// Faint wallpaper pattern, `depth` luma levels of ink.
    Wallpaper { pattern: Pattern, depth: f32 },
    /// Painted concrete blocks with mortar joints.
    Blocks { w: i32, h: i32 },
    /// A darker wainscot below a dado rail at `rail`.
    Wainscot { rail: i32, shade: f32 },
    /// Speckled fabric acoustic panels, `w` wide, from `top` to `bottom`.
    Acoustic { top: i32, bottom: i32, w: i32 },
}

#[derive(Debug, Clone, Copy)]
enum Ceiling {
    /// Suspended tiles with strip lamps.
    Grid { tone: f32, cell: i32 },
    /// Plain plaster with round downlights.
    Plain { tone: f32 },
    /// Wooden slats with downlights.
    Slats { tone: f32, period: i32 },
}

#[derive(Debug, Clone, Copy)]
enum Floor {
    /// Square tiles with grout, rows deepening towards the camera.
    Tiles { tone: f32, grout: f32, cell: f32 },
    /// Small two-tone tiles laid on the diagonal.
    Diagonal { light: f32, dark: f32, cell: f32 },
    /// Planks of random length.
    Planks { tone: f32 },
    /// Speckled carpet with a faint pattern.
    Carpet { tone: f32, pattern: Pattern },
}

fn fittings(seed: u64, kind: RoomKind) -> Fittings {
    let mut rng = stream(seed, &["fittings", kind.name()]);
    let rng = &mut rng;
    let (wall, finish) = match kind {
        RoomKind::Kitchen => (
            uniform(rng, (185.0, 205.0)),
            WallFinish::Wallpaper {
                pattern: Pattern::Checker {
                    cell: uniform(rng, (12.0, 16.0)),
                    angle: std::f32::consts::FRAC_PI_4,
                },
                depth: uniform(rng, (14.0, 20.0)),
            },
        ),
        RoomKind::Hallway => (
            uniform(rng, (165.0, 185.0)),
            WallFinish::Wainscot {
                rail: rng.random_range(225..245),
                shade: uniform(rng, (30.0, 45.0)),
            },
        ),
        RoomKind::Office => (
            uniform(rng, (150.0, 175.0)),
            WallFinish::Acoustic {
                top: rng.random_range(80..100),
                bottom: rng.random_range(280..300),
                w: rng.random_range(60..90),
            },
        ),
        RoomKind::PrinterRoom => (
            uniform(rng, (135.0, 155.0)),
            WallFinish::Blocks {
                w: rng.random_range(70..90),
                h: rng.random_range(34..42),
            },
        ),
        RoomKind::Lobby => (
            uniform(rng, (175.0, 195.0)),
            WallFinish::Panelling {
                top: rng.random_range(200..230),
                period: rng.random_range(36..56),
            },
        ),
        RoomKind::MeetingRoom => (
            uniform(rng, (140.0, 165.0)),
            WallFinish::Wallpaper {
                pattern: Pattern::Stripes {
                    period: uniform(rng, (10.0, 16.0)),
                    angle: std::f32::consts::FRAC_PI_2,
                },
                depth: uniform(rng, (12.0, 18.0)),
            },
        ),
    };
    let ceiling = match kind {
        RoomKind::Kitchen => Ceiling::Plain {
            tone: uniform(rng, (215.0, 230.0)),
        },
        RoomKind::Lobby => Ceiling::Slats {
            tone: uniform(rng, (120.0, 150.0)),
            period: rng.random_range(14..20),
        },
        RoomKind::Hallway => Ceiling::Grid {
            tone: uniform(rng, (200.0, 225.0)),
            cell: 120,
        },
        RoomKind::Office => Ceiling::Grid {
            tone: uniform(rng, (195.0, 220.0)),
            cell: 60,
        },
        RoomKind::PrinterRoom | RoomKind::MeetingRoom => Ceiling::Grid {
            tone: uniform(rng, (185.0, 210.0)),
            cell: 80,
        },
    };
    let floor = match kind {
        RoomKind::Kitchen => Floor::Diagonal {
            light: uniform(rng, (170.0, 200.0)),
            dark: uniform(rng, (50.0, 80.0)),
            cell: uniform(rng, (14.0, 20.0)),
        },
        RoomKind::Lobby => Floor::Tiles {
            tone: uniform(rng, (140.0, 175.0)),
            grout: uniform(rng, (70.0, 90.0)),
            cell: uniform(rng, (90.0, 120.0)),
        },
        RoomKind::Hallway => Floor::Tiles {
            tone: uniform(rng, (90.0, 130.0)),
            grout: uniform(rng, (40.0, 60.0)),
            cell: uniform(rng, (50.0, 70.0)),
        },
        RoomKind::Office | RoomKind::MeetingRoom => Floor::Carpet {
            tone: uniform(rng, (70.0, 100.0)),
            pattern: Pattern::random(rng),
        },
        RoomKind::PrinterRoom => Floor::Planks {
            tone: uniform(rng, (90.0, 120.0)),
        },
    };
    let spacing = uniform(rng, (330.0, 450.0));
    let start = uniform(rng, (60.0, 200.0));
    let lamps = (0..)
        .map(|i| start + i as f32 * spacing)
        .take_while(|&x| x < PANORAMA_WIDTH as f32)
        .collect();
    let doors = if kind == RoomKind::Hallway {
        let width = rng.random_range(110..=130);
        let spacing = rng.random_range(420..=500);
        let first = rng.random_range(40..=140);
        (0..)
            .map(|i| first + i * spacing)
            .take_while(|&x| x + width < PANORAMA_WIDTH as i32 - 20)
            .map(|x| (x, width))
            .collect()
    } else {
        Vec::new()
    };
    Fittings {
        wall,
        finish,
        ceiling,
        skirting: uniform(rng, (40.0, 80.0)),
        floor,
        lamps,
        lamp_gain: uniform(rng, (0.12, 0.25)),
        tilt: uniform(rng, (-0.15, 0.15)),
        doors,
        door_face: uniform(rng, (90.0, 140.0)),
        door_frame: uniform(rng, (40.0, 70.0)),
    }
}

/// Draw one room's panorama.
/// `sibling` counts the earlier rooms of the same kind.
pub(super) fn draw_room(seed: u64, room: &RoomSpec, sibling: usize) -> GrayImage {
    let fit = fittings(seed, room.kind);
    let mut rng = stream(seed, &["room", &room.label]);
    let rng = &mut rng;
    // Each floor paints its walls a shade apart.
    let wall = fit.wall + uniform(rng, (-6.0, 6.0));
    let mut c = Canvas::new(PANORAMA_WIDTH, PANORAMA_HEIGHT, wall);
    draw_shell(&mut c, &fit, wall, rng);
    match room.kind {
        RoomKind::Hallway => draw_hallway(&mut c, &fit, sibling, rng),
        kind => {
            let palette = furniture_of(kind);
            fill_bays(&mut c, palette, rng);
        }
    }
    light(&mut c, &fit);
    c.into_gray()
}

/// Ceiling, lamps, wall and its finish, skirting, floor.
fn draw_shell(c: &mut Canvas, fit: &Fittings, wall: f32, rng: &mut ChaCha8Rng) {
    let w = c.w;
    // Plaster: faint per-pixel grain and slow column variation, so bare wall
    // still has some texture.
    let cols: Vec<f32> = {
        let mut v = 0.0f32;
        (0..w)
            .map(|_| {
                v = 0.97 * v + uniform(rng, (-1.0, 1.0));
                v
            })
            .collect()
    };
    let wall_area = Rect::new(0, CEILING_Y, w, SKIRTING_Y);
    c.paint(wall_area, |x, _, _| {
        wall + cols[x as usize] + uniform(rng, (-3.0, 3.0))
    });
    draw_finish(c, fit.finish, wall, rng);
    draw_ceiling(c, fit);
    c.fill(Rect::new(0, SKIRTING_Y, w, FLOOR_Y), fit.skirting);
    c.fill(
        Rect::new(0, SKIRTING_Y, w, SKIRTING_Y + 2),
        fit.skirting + 40.0,
    );
    draw_floor(c, fit.floor, rng);
}

fn draw_finish(c: &mut Canvas, finish: WallFinish, wall: f32, rng: &mut ChaCha8Rng) {
    let w = c.w;
    match finish {
        WallFinish::Panelling { top, period } => {
            let r = Rect::new(0, top, w, SKIRTING_Y);
            let boards: Vec<f32> = (0..w / period + 1)
                .map(|_| uniform(rng, (-12.0, 12.0)))
                .collect();
            let wood = wall - 60.0;
            c.paint(r, |x, _, v| {
                let i = (x / period) as usize;
                if x % period < 3 {
                    wood - 45.0
                } else {
                    wood + boards[i.min(boards.len() - 1)] + 0.3 * (v - wall)
                }
            });
            c.fill(Rect::new(0, top - 8, w, top), wood + 30.0);
            c.fill(Rect::new(0, top - 2, w, top), wood - 30.0);
        }
        WallFinish::Wallpaper { pattern, depth } => {
            c.paint(Rect::new(0, CEILING_Y, w, SKIRTING_Y), |x, y, v| {
                if pattern.ink(x as f32, y as f32, (0.0, 0.0)) {
                    v - depth
                } else {
                    v
                }
            });
        }
        WallFinish::Blocks { w: bw, h: bh } => {
            let rows = (SKIRTING_Y - CEILING_Y) / bh + 1;
            let cols = w / bw + 2;
            let shade: Vec<f32> = (0..rows * cols)
                .map(|_| uniform(rng, (-9.0, 9.0)))
                .collect();
            c.paint(Rect::new(0, CEILING_Y, w, SKIRTING_Y), |x, y, v| {
                let row = (SKIRTING_Y - 1 - y) / bh;
                let shift = if row % 2 == 0 { 0 } else { bw / 2 };
                let col = (x + shift) / bw;
                let (u, t) = ((x + shift) % bw, (SKIRTING_Y - 1 - y) % bh);
                if u < 3 || t < 3 {
                    v - 35.0
                } else {
                    v + shade[((row * cols + col) as usize).min(shade.len() - 1)]
                }
            });
        }
        WallFinish::Acoustic { top, bottom, w: pw } => {
            let shade: Vec<f32> = (0..w / pw + 1)
                .map(|_| uniform(rng, (-30.0, 0.0)))
                .collect();
            c.paint(Rect::new(0, top, w, bottom), |x, _, v| {
                if x % pw < 4 {
                    v - 45.0
                } else {
                    v + shade[((x / pw) as usize).min(shade.len() - 1)]
                        + uniform(rng, (-10.0, 10.0))
                }
            });
            c.fill(Rect::new(0, top - 4, w, top), wall - 50.0);
            c.fill(Rect::new(0, bottom, w, bottom + 4), wall - 50.0);
        }
        WallFinish::Wainscot { rail, shade } => {
            c.paint(Rect::new(0, rail, w, SKIRTING_Y), |_, _, v| v - shade);
            c.fill(Rect::new(0, rail - 6, w, rail), wall + 25.0);
            c.fill(Rect::new(0, rail, w, rail + 2), wall - shade - 30.0);
        }
    }
}

fn draw_ceiling(c: &mut Canvas, fit: &Fittings) {
    let w = c.w;
    let band = Rect::new(0, 0, w, CEILING_Y);
    match fit.ceiling {
        Ceiling::Grid { tone, cell } => {
            c.gradient(band, tone - 25.0, tone);
            for x in (0..w).step_by(cell as usize) {
                c.fill(Rect::new(x, 0, x + 3, CEILING_Y), tone - 40.0);
            }
            c.fill(Rect::new(0, 30, w, 32), tone - 40.0);
            for &lx in &fit.lamps {
                let r = Rect::new(lx as i32 - 55, 36, lx as i32 + 55, 52);
                c.panel(r, 2, 250.0, 150.0);
            }
        }
        Ceiling::Plain { tone } => {
            c.gradient(band, tone - 30.0, tone);
            for &lx in &fit.lamps {
                c.disc(lx, 42.0, 14.0, 170.0);
                c.disc(lx, 42.0, 10.0, 252.0);
            }
        }
        Ceiling::Slats { tone, period } => {
            c.paint(band, |x, y, _| {
                let depth = y as f32 / CEILING_Y as f32;
                if x % period < 4 {
                    tone - 50.0
                } else {
                    tone - 20.0 + 30.0 * depth
                }
            });
            for &lx in &fit.lamps {
                for dx in [-60.0, 60.0] {
                    c.disc(lx + dx, 40.0, 9.0, 250.0);
                }
            }
        }
    }
    c.fill(Rect::new(0, CEILING_Y - 4, w, CEILING_Y), 120.0);
}

fn draw_floor(c: &mut Canvas, floor: Floor, rng: &mut ChaCha8Rng) {
    let (w, h) = (c.w, c.h);
    let area = Rect::new(0, FLOOR_Y, w, h);
    match floor {
        Floor::Tiles { tone, grout, cell } => {
            // Rows get deeper towards the bottom: a cheap perspective.
            let mut y = FLOOR_Y as f32;
            let mut depth = 10.0f32;
            let mut row = 0;
            while (y as i32) < h {
                let y1 = (y + depth) as i32;
                let shift = if row % 2 == 0 { 0.0 } else { cell / 2.0 };
                let shade: Vec<f32> = (0..(w as f32 / cell) as usize + 2)
                    .map(|_| uniform(rng, (-12.0, 12.0)))
                    .collect();
                c.paint(Rect::new(0, y as i32, w, y1), |x, _, _| {
                    let u = (x as f32 + shift) / cell;
                    let i = u.floor() as usize;
                    if u.fract() < 0.06 {
                        grout
                    } else {
                        tone + shade[i.min(shade.len() - 1)]
                    }
                });
                c.fill(Rect::new(0, y as i32, w, y as i32 + 2), grout);
                y += depth;
                depth *= 1.35;
                row += 1;
            }
        }
        Floor::Diagonal { light, dark, cell } => {
            let pattern = Pattern::Checker {
                cell,
                angle: std::f32::consts::FRAC_PI_4,
            };
            c.pattern(area, pattern, light, dark);
        }
        Floor::Planks { tone } => {
            let mut y = FLOOR_Y;
            let mut depth = 8;
            while y < h {
                let mut x = -rng.random_range(0..200);
                while x < w {
                    let len = rng.random_range(120..320);
                    let t = tone + uniform(rng, (-18.0, 18.0));
                    c.fill(Rect::new(x, y, x + len, y + depth), t);
                    c.fill(Rect::new(x, y, x + 2, y + depth), tone - 40.0);
                    x += len;
                }
                c.fill(Rect::new(0, y, w, y + 1), tone - 45.0);
                y += depth;
                depth = depth * 5 / 4 + 1;
            }
        }
        Floor::Carpet { tone, pattern } => {
            c.pattern(area, pattern, tone, tone + 14.0);
            c.paint(area, |_, _, v| v + uniform(rng, (-10.0, 10.0)));
        }
    }
}

/// Lamp pools and the tilt across the room: a multiplicative light field.
fn light(c: &mut Canvas, fit: &Fittings) {
    let w = c.w as f32;
    let cols: Vec<f32> = (0..c.w)
        .map(|x| {
            let x = x as f32;
            let pools: f32 = fit
                .lamps
                .iter()
                .map(|&lx| (-((x - lx) / 180.0).powi(2)).exp())
                .sum();
            (1.0 + fit.tilt * (x / w - 0.5)) * (1.0 + fit.lamp_gain * (pools - 0.5))
        })
        .collect();
    let rows: Vec<f32> = (0..c.h)
        .map(|y| {
            // Pools are strongest just under the ceiling and fade downwards.
            let d = (y - CEILING_Y).max(0) as f32 / (FLOOR_Y - CEILING_Y) as f32;
            1.0 - 0.5 * d
        })
        .collect();
    let ww = c.w as usize;
    for (i, p) in c.px.iter_mut().enumerate() {
        let (x, y) = (i % ww, i / ww);
        let k = 1.0 + (cols[x] - 1.0) * rows[y];
        *p *= k;
    }
}

/// Hallway: the building's doors, with this floor's furniture between them
/// and its own room-number signs.
fn draw_hallway(c: &mut Canvas, fit: &Fittings, sibling: usize, rng: &mut ChaCha8Rng) {
    let palette = HALLWAY_FURNITURE[sibling % HALLWAY_FURNITURE.len()];
    floor_stripe(c, sibling, rng);
    let mut prev_end = 10;
    for &(dx, dw) in &fit.doors {
        hallway_between(c, palette, prev_end, dx - 10, rng);
        // Each floor has its own doors, with the odd one of the other kind.
        let glazed = (sibling % 2 == 0) != chance(rng, ODD_DOOR_SHARE);
        draw_door(c, Rect::new(dx, 118, dx + dw, SKIRTING_Y), fit, glazed);
        // Room-number sign beside the door.
        let sx = dx + dw + 14;
        let sign = Rect::new(sx, 170, sx + 46, 194);
        c.panel(sign, 2, 225.0, 40.0);
        c.glyph_rows(sign.inset(5), rng, 12, 30.0);
        prev_end = sx + 60;
    }
    hallway_between(c, palette, prev_end, c.w - 10, rng);
}

/// The floor's colour-coded stripe along the hallway wall: the fitting that
/// tells one hallway from another. Its style goes round [`STRIPES`] with
/// `sibling`, so up to four hallways of a building all differ in it.
fn floor_stripe(c: &mut Canvas, sibling: usize, rng: &mut ChaCha8Rng) {
    let y0 = rng.random_range(140..160);
    let h = rng.random_range(24..32);
    let tone = uniform(rng, (50.0, 90.0));
    let r = Rect::new(0, y0, c.w, y0 + h);
    match STRIPES[sibling % STRIPES.len()] {
        Stripe::Solid => c.fill(r, tone),
        Stripe::Double => {
            c.fill(Rect::new(0, y0, c.w, y0 + 7), tone);
            c.fill(Rect::new(0, y0 + h - 7, c.w, y0 + h), tone);
        }
        Stripe::Dashes => {
            let period = rng.random_range(40..60);
            c.paint(r, |x, _, v| if x % period < period / 2 { tone } else { v });
        }
        Stripe::Zigzag => {
            let paper = c.px[(y0 * c.w) as usize];
            let zigzag = Pattern::Zigzag {
                period: uniform(rng, (18.0, 28.0)),
                amp: h as f32 / 4.0,
            };
            c.pattern(r, zigzag, paper, tone);
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Stripe {
    Solid,
    Double,
    Dashes,
    Zigzag,
}

const STRIPES: [Stripe; 4] = [
    Stripe::Double,
    Stripe::Dashes,
    Stripe::Solid,
    Stripe::Zigzag,
];

/// Hallway pieces from `palette`, left to right, on the wall between `x0`
/// and `x1` (the gap between two doors).
fn hallway_between(
    c: &mut Canvas,
    palette: &[(Piece, u32)],
    x0: i32,
    x1: i32,
    rng: &mut ChaCha8Rng,
) {
    let mut x = x0 + rng.random_range(10..40);
    while x < x1 - 60 {
        let piece = pick(palette, rng);
        let (lo, hi) = piece.widths();
        let w = rng.random_range(lo..=hi).min(x1 - x);
        if w < lo {
            break;
        }
        draw_piece(c, piece, x, w, rng);
        x += w + rng.random_range(20..60);
    }
}

/// Share of a hallway's doors that are not of the floor's kind.
const ODD_DOOR_SHARE: f32 = 0.25;

/// A door in its frame: glazed (a window above one panel) or two panels.
fn draw_door(c: &mut Canvas, r: Rect, fit: &Fittings, glazed: bool) {
    c.panel(
        Rect::new(r.x0 - 8, r.y0 - 8, r.x1 + 8, r.y1),
        8,
        fit.door_face,
        fit.door_frame,
    );
    let inner = Rect::new(r.x0 + 14, r.y0 + 14, r.x1 - 14, r.y1 - 14);
    if glazed {
        let glass = Rect::new(inner.x0 + 10, inner.y0, inner.x1 - 10, inner.y0 + 80);
        c.gradient(glass, 215.0, 170.0);
        c.outline(glass, 3, fit.door_frame);
        c.outline(
            Rect::new(inner.x0, inner.y0 + 100, inner.x1, inner.y1),
            3,
            fit.door_face - 25.0,
        );
    } else {
        let mid = (inner.y0 + inner.y1) / 2;
        c.outline(
            Rect::new(inner.x0, inner.y0, inner.x1, mid - 6),
            4,
            fit.door_face - 30.0,
        );
        c.outline(
            Rect::new(inner.x0, mid + 6, inner.x1, inner.y1),
            4,
            fit.door_face - 30.0,
        );
    }
    let hy = (r.y0 + r.y1) / 2 + 10;
    c.fill(Rect::new(r.x1 - 30, hy, r.x1 - 10, hy + 6), 230.0);
    c.disc((r.x1 - 28) as f32, (hy + 3) as f32, 5.0, 200.0);
}
