//! Furniture: the pieces each kind of room is furnished with, their widths
//! and weights, and how each one is drawn.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::canvas::{Canvas, Pattern, Rect};
use super::random::{chance, uniform};
use super::room::SKIRTING_Y;
use super::spec::RoomKind;

/// A piece of furniture and the widths it comes in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Piece {
    Window,
    BlindWindow,
    Poster,
    NoticeBoard,
    Shelf,
    Counter,
    Fridge,
    Stove,
    Clock,
    Desk,
    Whiteboard,
    Plant,
    FilingCabinet,
    Copier,
    PaperShelf,
    Bins,
    Reception,
    Sofa,
    Directory,
    Radiator,
    Extinguisher,
    Table,
}

impl Piece {
    pub(super) fn widths(self) -> (i32, i32) {
        match self {
            Piece::Window => (170, 280),
            Piece::BlindWindow => (160, 250),
            Piece::Poster => (100, 170),
            Piece::NoticeBoard => (150, 230),
            Piece::Shelf => (150, 250),
            Piece::Counter => (260, 420),
            Piece::Fridge => (110, 140),
            Piece::Stove => (150, 190),
            Piece::Clock => (70, 90),
            Piece::Desk => (220, 300),
            Piece::Whiteboard => (200, 320),
            Piece::Plant => (70, 110),
            Piece::FilingCabinet => (90, 130),
            Piece::Copier => (170, 230),
            Piece::PaperShelf => (140, 220),
            Piece::Bins => (110, 160),
            Piece::Reception => (320, 460),
            Piece::Sofa => (220, 300),
            Piece::Directory => (150, 220),
            Piece::Radiator => (120, 180),
            Piece::Extinguisher => (50, 70),
            Piece::Table => (220, 320),
        }
    }
}

/// The furniture of a kind with relative weights.
pub(super) fn furniture_of(kind: RoomKind) -> &'static [(Piece, u32)] {
    match kind {
        RoomKind::Lobby => &[
            (Piece::Window, 4),
            (Piece::Reception, 2),
            (Piece::Sofa, 3),
            (Piece::Plant, 3),
            (Piece::Directory, 2),
            (Piece::Poster, 2),
            (Piece::Clock, 1),
        ],
        RoomKind::Kitchen => &[
            (Piece::Counter, 5),
            (Piece::Fridge, 2),
            (Piece::Stove, 2),
            (Piece::Window, 2),
            (Piece::Shelf, 2),
            (Piece::Clock, 1),
            (Piece::Table, 1),
        ],
        RoomKind::Office => &[
            (Piece::Desk, 4),
            (Piece::Shelf, 3),
            (Piece::BlindWindow, 3),
            (Piece::Whiteboard, 2),
            (Piece::Poster, 1),
            (Piece::Plant, 1),
            (Piece::FilingCabinet, 2),
        ],
        RoomKind::PrinterRoom => &[
            (Piece::Copier, 4),
            (Piece::PaperShelf, 3),
            (Piece::FilingCabinet, 3),
            (Piece::Bins, 2),
            (Piece::NoticeBoard, 2),
            (Piece::Poster, 1),
        ],
        RoomKind::MeetingRoom => &[
            (Piece::Whiteboard, 3),
            (Piece::Table, 3),
            (Piece::BlindWindow, 3),
            (Piece::Poster, 2),
            (Piece::Plant, 1),
            (Piece::Clock, 1),
        ],
        // Hallways have their own layout (doors) and furniture
        // (`HALLWAY_FURNITURE`).
        RoomKind::Hallway => HALLWAY_FURNITURE[0],
    }
}

/// What hangs between a hallway's doors, one mix per hallway of the building
/// in turn: the first has notice boards, the second posters, the third
/// both; radiators, extinguishers and plants everywhere. Two hallways share
/// doors, floor and ceiling but not their furniture.
pub(super) const HALLWAY_FURNITURE: [&[(Piece, u32)]; 3] = [
    &[
        (Piece::NoticeBoard, 5),
        (Piece::Extinguisher, 1),
        (Piece::Radiator, 1),
    ],
    &[(Piece::Poster, 5), (Piece::Radiator, 1), (Piece::Plant, 1)],
    &[
        (Piece::Poster, 3),
        (Piece::NoticeBoard, 2),
        (Piece::Plant, 1),
        (Piece::Extinguisher, 1),
    ],
];

pub(super) fn pick(palette: &[(Piece, u32)], rng: &mut ChaCha8Rng) -> Piece {
    let total: u32 = palette.iter().map(|p| p.1).sum();
    let mut r = rng.random_range(0..total.max(1));
    for &(piece, w) in palette {
        if r < w {
            return piece;
        }
        r -= w;
    }
    palette.first().map_or(Piece::Poster, |p| p.0)
}

/// Furnish the wall from left to right with pieces from `palette`, never
/// the same piece twice in a row.
pub(super) fn fill_bays(c: &mut Canvas, palette: &[(Piece, u32)], rng: &mut ChaCha8Rng) {
    let mut x = rng.random_range(10..40);
    let mut last: Option<Piece> = None;
    while x < c.w - 60 {
        let mut piece = pick(palette, rng);
        for _ in 0..4 {
            if Some(piece) != last {
                break;
            }
            piece = pick(palette, rng);
        }
        last = Some(piece);
        let (lo, hi) = piece.widths();
        let w = rng.random_range(lo..=hi).min(c.w - 10 - x);
        if w < lo / 2 {
            break;
        }
        draw_piece(c, piece, x, w, rng);
        x += w + rng.random_range(20..70);
    }
}

/// Draw a piece with its left edge at `x`, `w` wide.
pub(super) fn draw_piece(c: &mut Canvas, piece: Piece, x: i32, w: i32, rng: &mut ChaCha8Rng) {
    let x1 = x + w;
    match piece {
        Piece::Window => draw_window(c, x, x1, rng),
        Piece::BlindWindow => draw_blind_window(c, x, x1, rng),
        Piece::Poster => draw_poster(c, x, x1, rng),
        Piece::NoticeBoard => draw_notice_board(c, x, x1, rng),
        Piece::Shelf => draw_shelf(c, x, x1, rng),
        Piece::Counter => draw_counter(c, x, x1, rng),
        Piece::Fridge => draw_fridge(c, x, x1, rng),
        Piece::Stove => draw_stove(c, x, x1, rng),
        Piece::Clock => draw_clock(c, x, x1, rng),
        Piece::Desk => draw_desk(c, x, x1, rng),
        Piece::Whiteboard => draw_whiteboard(c, x, x1, rng),
        Piece::Plant => draw_plant(c, x, x1, rng),
        Piece::FilingCabinet => draw_filing_cabinet(c, x, x1, rng),
        Piece::Copier => draw_copier(c, x, x1, rng),
        Piece::PaperShelf => draw_paper_shelf(c, x, x1, rng),
        Piece::Bins => draw_bins(c, x, x1, rng),
        Piece::Reception => draw_reception(c, x, x1, rng),
        Piece::Sofa => draw_sofa(c, x, x1, rng),
        Piece::Directory => draw_directory(c, x, x1, rng),
        Piece::Radiator => draw_radiator(c, x, x1, rng),
        Piece::Extinguisher => draw_extinguisher(c, x, x1, rng),
        Piece::Table => draw_table(c, x, x1, rng),
    }
}

/// A window with mullions and a row of distant buildings outside.
fn draw_window(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, uniform(rng, (95.0, 115.0)) as i32, x1, 270);
    c.panel(r, 8, 0.0, 235.0);
    let glass = r.inset(8);
    let top = uniform(rng, (220.0, 250.0));
    c.gradient(glass, top, top - 60.0);
    // Something outside: a row of distant buildings.
    let mut bx = glass.x0;
    while bx < glass.x1 {
        let bw = rng.random_range(20..50);
        let bh = rng.random_range(20..70);
        let tone = uniform(rng, (120.0, 170.0));
        c.fill(
            Rect::new(bx, glass.y1 - bh, (bx + bw).min(glass.x1), glass.y1),
            tone,
        );
        bx += bw + rng.random_range(0..10);
    }
    let panes = rng.random_range(2..=4);
    for i in 1..panes {
        let mx = glass.x0 + glass.w() * i / panes;
        c.fill(Rect::new(mx - 3, glass.y0, mx + 3, glass.y1), 235.0);
    }
    let my = glass.y0 + glass.h() / 3;
    c.fill(Rect::new(glass.x0, my - 3, glass.x1, my + 3), 235.0);
    c.fill(Rect::new(x - 6, 270, x1 + 6, 280), 210.0);
}

/// A window with its blind half down.
fn draw_blind_window(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 100, x1, 265);
    c.panel(r, 7, 0.0, 220.0);
    let glass = r.inset(7);
    c.gradient(glass, 245.0, 185.0);
    let slat = rng.random_range(7..11);
    let tone = uniform(rng, (150.0, 190.0));
    let open = rng.random_range(glass.h() / 3..glass.h() * 2 / 3);
    c.paint(
        Rect::new(glass.x0, glass.y0, glass.x1, glass.y0 + open),
        |_, y, v| {
            if (y - glass.y0) % slat < 2 {
                tone - 60.0
            } else {
                v * 0.5 + tone * 0.5
            }
        },
    );
    c.line(
        ((glass.x1 - 12) as f32, glass.y0 as f32),
        ((glass.x1 - 12) as f32, (glass.y0 + open + 40) as f32),
        2,
        60.0,
    );
}

/// A framed poster: a pattern and a caption.
fn draw_poster(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let y0 = rng.random_range(110..150);
    let h = rng.random_range(120..170);
    let r = Rect::new(x, y0, x1, y0 + h);
    let paper = uniform(rng, (200.0, 245.0));
    let ink = uniform(rng, (20.0, 90.0));
    c.panel(r, 5, paper, 30.0);
    let art = Rect::new(r.x0 + 12, r.y0 + 12, r.x1 - 12, r.y1 - 34);
    c.pattern(art, Pattern::random(rng), paper, ink);
    c.glyph_rows(
        Rect::new(r.x0 + 12, r.y1 - 28, r.x1 - 12, r.y1 - 6),
        rng,
        14,
        ink,
    );
}

/// A cork board with pinned sheets of text.
fn draw_notice_board(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 120, x1, 260);
    let cork = uniform(rng, (110.0, 140.0));
    c.panel(r, 6, cork, 60.0);
    let inner = r.inset(6);
    c.paint(inner, |_, _, v| v + uniform(rng, (-14.0, 14.0)));
    for _ in 0..rng.random_range(3..7) {
        let pw = rng.random_range(36..64).min(inner.w() - 4);
        let ph = rng.random_range(40..70).min(inner.h() - 4);
        let px = rng.random_range(inner.x0..=(inner.x1 - pw).max(inner.x0));
        let py = rng.random_range(inner.y0..=(inner.y1 - ph).max(inner.y0));
        let sheet = Rect::new(px, py, px + pw, py + ph);
        c.panel(sheet, 1, uniform(rng, (210.0, 245.0)), 150.0);
        c.glyph_rows(sheet.inset(5), rng, 8, 40.0);
        c.disc((px + pw / 2) as f32, (py + 3) as f32, 3.0, 20.0);
    }
}

/// A bookcase full of books.
fn draw_shelf(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let top = rng.random_range(90..130);
    let r = Rect::new(x, top, x1, SKIRTING_Y);
    let wood = uniform(rng, (70.0, 110.0));
    c.panel(r, 6, wood - 25.0, wood);
    let board_h = rng.random_range(52..64);
    let mut y = r.y0 + 6;
    while y + board_h < r.y1 {
        // Books: vertical spines of random width, height and tone.
        let mut bx = r.x0 + 6;
        while bx < r.x1 - 14 {
            let bw = rng.random_range(6..16).min(r.x1 - 6 - bx);
            let bh = rng.random_range(board_h * 5 / 10..board_h - 6);
            if chance(rng, 0.85) {
                let tone = uniform(rng, (40.0, 230.0));
                let book = Rect::new(bx, y + board_h - bh, bx + bw, y + board_h);
                c.fill(book, tone);
                c.fill(
                    Rect::new(bx, y + board_h - bh + 6, bx + bw, y + board_h - bh + 8),
                    255.0 - tone,
                );
            }
            bx += bw + rng.random_range(0..3);
        }
        c.fill(Rect::new(r.x0, y + board_h, r.x1, y + board_h + 6), wood);
        y += board_h + 6;
    }
}

/// A kitchen run: wall cabinets, tiled splash-back, worktop, base cabinets.
fn draw_counter(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    // Upper cabinets, tiled splash-back, worktop, lower cabinets.
    let face = uniform(rng, (170.0, 230.0));
    let edge = face - 70.0;
    let doors = (w / rng.random_range(55..80)).max(2);
    for (y0, y1) in [(96, 190), (258, SKIRTING_Y)] {
        for i in 0..doors {
            let dx0 = x + w * i / doors;
            let dx1 = x + w * (i + 1) / doors;
            let d = Rect::new(dx0, y0, dx1, y1);
            c.panel(d, 3, face, edge);
            let hx = if i % 2 == 0 { dx1 - 14 } else { dx0 + 10 };
            let hy = if y0 < 200 { y1 - 30 } else { y0 + 12 };
            c.fill(Rect::new(hx, hy, hx + 4, hy + 22), 40.0);
        }
    }
    let splash = Rect::new(x, 190, x1, 246);
    let cell = uniform(rng, (9.0, 15.0));
    let tile = uniform(rng, (180.0, 240.0));
    c.paint(splash, |px, py, _| {
        let u = ((px - x) as f32 / cell).fract();
        let v = ((py - 190) as f32 / cell).fract();
        if u < 0.15 || v < 0.15 {
            tile - 80.0
        } else {
            tile
        }
    });
    c.fill(
        Rect::new(x - 4, 246, x1 + 4, 258),
        uniform(rng, (30.0, 80.0)),
    );
    // A few things on the worktop.
    for _ in 0..rng.random_range(1..4) {
        let jx = rng.random_range(x + 10..(x1 - 40).max(x + 11));
        let jh = rng.random_range(20..45);
        let jw = rng.random_range(14..30);
        c.panel(
            Rect::new(jx, 246 - jh, jx + jw, 246),
            2,
            uniform(rng, (30.0, 220.0)),
            20.0,
        );
    }
}

/// A tall fridge with a note and magnets.
fn draw_fridge(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 90, x1, SKIRTING_Y);
    let face = uniform(rng, (200.0, 240.0));
    c.panel(r, 4, face, face - 80.0);
    let split = 90 + rng.random_range(80..110);
    c.fill(Rect::new(x, split, x1, split + 4), face - 80.0);
    c.fill(Rect::new(x1 - 18, split - 60, x1 - 12, split - 10), 60.0);
    c.fill(Rect::new(x1 - 18, split + 14, x1 - 12, split + 90), 60.0);
    // Magnets and a note.
    let note = Rect::new(x + 20, split + 30, x + 70, split + 90);
    c.panel(note, 1, 245.0, 160.0);
    c.glyph_rows(note.inset(5), rng, 8, 50.0);
    for _ in 0..4 {
        let mx = uniform(rng, ((x + 10) as f32, (x1 - 25) as f32));
        let my = uniform(rng, (100.0, (split - 10) as f32));
        c.disc(mx, my, 5.0, uniform(rng, (20.0, 120.0)));
    }
}

/// A cooker with an oven door and hobs under an extractor hood.
fn draw_stove(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let r = Rect::new(x, 246, x1, SKIRTING_Y);
    c.panel(r, 4, 60.0, 30.0);
    let oven = Rect::new(x + 14, 280, x1 - 14, SKIRTING_Y - 10);
    c.panel(oven, 4, 25.0, 150.0);
    c.fill(Rect::new(oven.x0 + 10, 288, oven.x1 - 10, 292), 200.0);
    let knobs = rng.random_range(3..=5);
    for i in 0..knobs {
        let kx = x + 20 + i * (w - 40) / (knobs - 1);
        c.disc(kx as f32, 262.0, 6.0, 200.0);
        c.disc(kx as f32, 262.0, 2.0, 30.0);
    }
    // Extractor hood with a grille.
    let hood = Rect::new(x + 10, 110, x1 - 10, 170);
    c.panel(hood, 3, 180.0, 90.0);
    c.pattern(
        hood.inset(12),
        Pattern::Stripes {
            period: 8.0,
            angle: 0.0,
        },
        180.0,
        90.0,
    );
    c.fill(Rect::new(x, 240, x1, 248), 40.0);
    for i in 0..2 {
        for j in 0..2 {
            let bx = x + w / 4 + i * w / 2;
            c.ring(bx as f32, 232.0 - j as f32 * 6.0, 16.0, 3.0, 50.0);
        }
    }
}

/// A wall clock with ticks and hands.
fn draw_clock(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let cx = (x + w / 2) as f32;
    let cy = uniform(rng, (120.0, 150.0));
    let r = (w / 2 - 4) as f32;
    c.disc(cx, cy, r, 240.0);
    c.ring(cx, cy, r, 4.0, 30.0);
    for i in 0..12 {
        let a = i as f32 * std::f32::consts::TAU / 12.0;
        c.line(
            (cx + 0.75 * r * a.cos(), cy + 0.75 * r * a.sin()),
            (cx + 0.9 * r * a.cos(), cy + 0.9 * r * a.sin()),
            2,
            40.0,
        );
    }
    for (len, a) in [
        (0.5, uniform(rng, (0.0, std::f32::consts::TAU))),
        (0.8, uniform(rng, (0.0, std::f32::consts::TAU))),
    ] {
        c.line(
            (cx, cy),
            (cx + len * r * a.cos(), cy + len * r * a.sin()),
            3,
            20.0,
        );
    }
}

/// A desk with drawers, a monitor showing text, a keyboard and a chair, under a shelf of binders.
fn draw_desk(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let top = rng.random_range(245..262);
    let wood = uniform(rng, (80.0, 150.0));
    // A wall shelf of binders above the desk.
    let sy = rng.random_range(92..104);
    c.fill(Rect::new(x + 10, sy + 40, x1 - 10, sy + 46), wood - 20.0);
    let mut bx = x + 14;
    while bx < x1 - 30 {
        let bw = rng.random_range(12..22);
        let tone = uniform(rng, (40.0, 220.0));
        let binder = Rect::new(bx, sy + rng.random_range(0..6), bx + bw, sy + 40);
        c.panel(binder, 1, tone, tone - 40.0);
        c.ring(
            (bx + bw / 2) as f32,
            (sy + 28) as f32,
            4.0,
            2.0,
            255.0 - tone,
        );
        bx += bw + rng.random_range(0..3);
    }
    c.fill(Rect::new(x, top, x1, top + 10), wood);
    c.fill(
        Rect::new(x + 6, top + 10, x + 16, SKIRTING_Y + 4),
        wood - 30.0,
    );
    c.fill(
        Rect::new(x1 - 16, top + 10, x1 - 6, SKIRTING_Y + 4),
        wood - 30.0,
    );
    // Drawer unit.
    let dr = Rect::new(x1 - 90, top + 10, x1 - 20, SKIRTING_Y);
    c.panel(dr, 3, wood - 10.0, wood - 50.0);
    for k in 1..3 {
        let y = dr.y0 + dr.h() * k / 3;
        c.fill(Rect::new(dr.x0, y - 1, dr.x1, y + 2), wood - 50.0);
    }
    // Monitor with text on it, keyboard.
    let mw = rng.random_range(100..140).min(w - 40);
    let mx = x + rng.random_range(10..(w - mw - 10).max(11));
    let screen = Rect::new(mx, top - 100, mx + mw, top - 22);
    c.panel(screen, 5, 30.0, 15.0);
    let text = uniform(rng, (170.0, 230.0));
    c.glyph_rows(screen.inset(9), rng, 8, text);
    c.fill(
        Rect::new(mx + mw / 2 - 5, top - 22, mx + mw / 2 + 5, top),
        40.0,
    );
    c.fill(
        Rect::new(mx + mw / 2 - 25, top - 4, mx + mw / 2 + 25, top),
        40.0,
    );
    let kb = Rect::new(mx + 5, top - 8, mx + mw - 5, top);
    c.pattern(
        kb,
        Pattern::Checker {
            cell: 4.0,
            angle: 0.0,
        },
        60.0,
        170.0,
    );
    // A chair back.
    let chx = mx + mw / 2 - 35;
    c.panel(Rect::new(chx, top - 40, chx + 70, top + 40), 4, 45.0, 25.0);
}

/// A whiteboard with writing and a box-and-arrow diagram.
fn draw_whiteboard(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 105, x1, 245);
    c.panel(r, 6, 238.0, 130.0);
    let inner = r.inset(16);
    c.glyph_rows(
        Rect::new(inner.x0, inner.y0, inner.x1, inner.y0 + 60),
        rng,
        14,
        50.0,
    );
    // A diagram: boxes and arrows.
    let by = inner.y0 + 70;
    let n = rng.random_range(2..4);
    let bw = inner.w() / (2 * n);
    for i in 0..n {
        let bx = inner.x0 + i * 2 * bw;
        let b = Rect::new(bx, by, bx + bw, (by + 36).min(inner.y1));
        c.outline(b, 2, 60.0);
        if i + 1 < n {
            let ay = (by + 18) as f32;
            c.line(((bx + bw) as f32, ay), ((bx + 2 * bw) as f32, ay), 2, 60.0);
        }
    }
    c.fill(Rect::new(x + 10, 245, x1 - 10, 252), 110.0);
}

/// A potted plant: strokes fanning out of a pot.
fn draw_plant(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let cx = (x + w / 2) as f32;
    let pot = Rect::new(x + w / 4, 280, x1 - w / 4, SKIRTING_Y + 4);
    c.panel(pot, 3, uniform(rng, (60.0, 120.0)), 40.0);
    for _ in 0..rng.random_range(14..24) {
        let a = uniform(rng, (-2.7, -0.45));
        let len = uniform(rng, (50.0, 130.0));
        let tip = (cx + len * a.cos(), 280.0 + len * a.sin());
        c.line((cx, 280.0), tip, 3, uniform(rng, (20.0, 80.0)));
        c.disc(
            tip.0,
            tip.1,
            uniform(rng, (5.0, 9.0)),
            uniform(rng, (30.0, 90.0)),
        );
    }
}

/// A filing cabinet with labelled drawers.
fn draw_filing_cabinet(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let top = rng.random_range(200..240);
    let r = Rect::new(x, top, x1, SKIRTING_Y);
    let face = uniform(rng, (100.0, 180.0));
    c.panel(r, 3, face, face - 60.0);
    let drawers = rng.random_range(2..=4);
    for k in 0..drawers {
        let y0 = top + (SKIRTING_Y - top) * k / drawers;
        let y1 = top + (SKIRTING_Y - top) * (k + 1) / drawers;
        c.outline(Rect::new(x + 4, y0 + 3, x1 - 4, y1 - 3), 2, face - 60.0);
        c.fill(
            Rect::new(x + w / 2 - 14, y0 + 12, x + w / 2 + 14, y0 + 17),
            40.0,
        );
        let label = Rect::new(x + w / 2 - 16, y0 + 22, x + w / 2 + 16, y0 + 34);
        if label.y1 < y1 - 3 {
            c.panel(label, 1, 235.0, 60.0);
            c.glyph_rows(label.inset(2), rng, 7, 30.0);
        }
    }
}

/// A copier with its control panel and paper drawers.
fn draw_copier(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let top = rng.random_range(190..215);
    let body = Rect::new(x, top, x1, SKIRTING_Y);
    let face = uniform(rng, (180.0, 225.0));
    c.panel(body, 4, face, face - 90.0);
    // Lid, output tray, control panel with a screen and buttons.
    c.fill(Rect::new(x - 6, top - 14, x1 - 40, top), face - 30.0);
    c.fill(Rect::new(x1 - 50, top - 24, x1 + 8, top - 14), face - 50.0);
    let screen = Rect::new(x1 - 80, top + 12, x1 - 20, top + 40);
    c.panel(screen, 2, 60.0, 20.0);
    c.glyph_rows(screen.inset(4), rng, 7, 200.0);
    for i in 0..3 {
        for j in 0..2 {
            c.disc(
                (x1 - 75 + i * 20) as f32,
                (top + 52 + j * 14) as f32,
                4.0,
                50.0,
            );
        }
    }
    // Paper drawers.
    let drawers = rng.random_range(2..=3);
    for k in 0..drawers {
        let y = top + 70 + k * (SKIRTING_Y - top - 70) / drawers;
        c.fill(Rect::new(x + 6, y, x1 - 6, y + 3), face - 90.0);
        c.fill(
            Rect::new(x + w / 2 - 20, y + 10, x + w / 2 + 20, y + 15),
            50.0,
        );
    }
    c.pattern(
        Rect::new(x + 10, top + 14, x + 60, top + 50),
        Pattern::Stripes {
            period: 6.0,
            angle: 0.0,
        },
        face,
        face - 60.0,
    );
}

/// Metal shelving stacked with reams and labelled boxes.
fn draw_paper_shelf(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 110, x1, SKIRTING_Y);
    let metal = uniform(rng, (90.0, 130.0));
    c.outline(r, 6, metal);
    let levels = 4;
    for k in 0..levels {
        let y1 = r.y0 + 6 + (r.h() - 12) * (k + 1) / levels;
        c.fill(Rect::new(r.x0, y1 - 5, r.x1, y1), metal);
        // Stacked reams: thin stripes, boxes with labels.
        let mut bx = r.x0 + 8;
        while bx < r.x1 - 30 {
            let bw = rng.random_range(30..60).min(r.x1 - 8 - bx);
            let bh = rng.random_range(25..48);
            let b = Rect::new(bx, y1 - 5 - bh, bx + bw, y1 - 5);
            if chance(rng, 0.5) {
                c.paint(b, |_, y, _| if (y - b.y0) % 5 < 1 { 170.0 } else { 240.0 });
            } else {
                let tone = uniform(rng, (90.0, 170.0));
                c.panel(b, 2, tone, tone - 50.0);
                let l = Rect::new(b.x0 + 5, b.y0 + 6, b.x1 - 5, b.y0 + 16);
                c.panel(l, 1, 230.0, 80.0);
                c.glyph_rows(l.inset(2), rng, 6, 30.0);
            }
            bx += bw + rng.random_range(2..8);
        }
    }
}

/// Recycling bins with their marks.
fn draw_bins(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let n = rng.random_range(2..=3);
    let bw = w / n;
    for i in 0..n {
        let bx = x + i * bw;
        let top = rng.random_range(250..275);
        let tone = uniform(rng, (40.0, 200.0));
        let b = Rect::new(bx + 4, top, bx + bw - 4, SKIRTING_Y + 4);
        c.panel(b, 3, tone, tone - 40.0);
        c.fill(Rect::new(b.x0 - 3, top, b.x1 + 3, top + 8), tone - 40.0);
        // Recycling mark: a ring and a glyph row.
        c.ring(
            ((b.x0 + b.x1) / 2) as f32,
            (top + 35) as f32,
            12.0,
            3.0,
            255.0 - tone,
        );
        c.glyph_rows(
            Rect::new(b.x0 + 6, top + 54, b.x1 - 6, top + 66),
            rng,
            8,
            255.0 - tone,
        );
    }
}

/// A reception desk with a slatted front under a logo sign.
fn draw_reception(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let top = rng.random_range(235..255);
    let r = Rect::new(x, top, x1, SKIRTING_Y);
    let face = uniform(rng, (90.0, 160.0));
    c.fill(Rect::new(x - 10, top - 12, x1 + 10, top), face + 60.0);
    // Slatted front.
    let period = rng.random_range(10..18);
    c.paint(r, |px, _, _| {
        if (px - x) % period < 3 {
            face - 50.0
        } else {
            face
        }
    });
    // A logo sign on the wall above.
    let logo = Rect::new(x + w / 4, 110, x1 - w / 4, 175);
    c.panel(logo, 3, 50.0, 20.0);
    c.glyph_rows(
        Rect::new(logo.x0 + 12, logo.y0 + 14, logo.x1 - 12, logo.y1 - 10),
        rng,
        20,
        230.0,
    );
    c.ring((logo.x0 - 30) as f32, 142.0, 24.0, 6.0, 50.0);
}

/// A sofa under a framed picture.
fn draw_sofa(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let tone = uniform(rng, (50.0, 120.0));
    let back = Rect::new(x + 10, 240, x1 - 10, 295);
    c.panel(back, 4, tone, tone - 30.0);
    let seat = Rect::new(x, 290, x1, 325);
    c.panel(seat, 4, tone + 15.0, tone - 30.0);
    let n = rng.random_range(2..=3);
    for i in 1..n {
        let cx = x + w * i / n;
        c.fill(Rect::new(cx - 2, 245, cx + 2, 325), tone - 35.0);
    }
    c.fill(Rect::new(x + 10, 325, x + 20, SKIRTING_Y + 6), 30.0);
    c.fill(Rect::new(x1 - 20, 325, x1 - 10, SKIRTING_Y + 6), 30.0);
    // A framed picture above.
    let pic = Rect::new(x + w / 4, 115, x1 - w / 4, 200);
    c.panel(pic, 6, 200.0, 50.0);
    c.pattern(pic.inset(10), Pattern::random(rng), 210.0, 80.0);
}

/// A dark directory board with light lettering.
fn draw_directory(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 110, x1, 270);
    c.panel(r, 5, 45.0, 20.0);
    let inner = r.inset(12);
    c.glyph_rows(
        Rect::new(inner.x0, inner.y0, inner.x1, inner.y0 + 22),
        rng,
        18,
        235.0,
    );
    c.glyph_rows(
        Rect::new(inner.x0, inner.y0 + 34, inner.x1, inner.y1),
        rng,
        10,
        200.0,
    );
}

/// A finned radiator.
fn draw_radiator(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let r = Rect::new(x, 265, x1, 330);
    let tone = uniform(rng, (200.0, 235.0));
    c.paint(
        r,
        |px, _, _| if (px - x) % 12 < 4 { tone - 70.0 } else { tone },
    );
    c.outline(r, 3, tone - 80.0);
    c.fill(Rect::new(x + 6, 330, x + 12, SKIRTING_Y), 80.0);
}

/// A fire extinguisher under its sign.
fn draw_extinguisher(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let cx = (x + w / 2) as f32;
    let body = Rect::new(x + w / 2 - 14, 250, x + w / 2 + 14, 320);
    c.fill(body, 70.0);
    c.disc(cx, 250.0, 14.0, 70.0);
    c.fill(Rect::new(x + w / 2 - 5, 226, x + w / 2 + 5, 240), 30.0);
    c.line((cx + 5.0, 230.0), (cx + 22.0, 270.0), 3, 25.0);
    c.fill(Rect::new(body.x0 + 4, 275, body.x1 - 4, 295), 225.0);
    // The sign above it.
    let sign = Rect::new(x + 2, 160, x1 - 2, 205);
    c.panel(sign, 3, 70.0, 230.0);
    c.glyph_rows(sign.inset(8), rng, 10, 235.0);
}

/// A table with chairs and a mug.
fn draw_table(c: &mut Canvas, x: i32, x1: i32, rng: &mut ChaCha8Rng) {
    let w = x1 - x;
    let top = rng.random_range(255..270);
    let tone = uniform(rng, (70.0, 140.0));
    c.fill(Rect::new(x, top, x1, top + 10), tone);
    c.fill(
        Rect::new(x + 12, top + 10, x + 22, SKIRTING_Y + 8),
        tone - 30.0,
    );
    c.fill(
        Rect::new(x1 - 22, top + 10, x1 - 12, SKIRTING_Y + 8),
        tone - 30.0,
    );
    // Chairs: backs above the table top.
    let chairs = rng.random_range(2..=3);
    for i in 0..chairs {
        let chx = x + 20 + i * (w - 60) / chairs;
        c.panel(Rect::new(chx, top - 50, chx + 44, top), 4, 40.0, 20.0);
    }
    // A mug or two.
    let mx = x + rng.random_range(20..(w - 30).max(21));
    c.panel(Rect::new(mx, top - 16, mx + 12, top), 1, 230.0, 80.0);
}
