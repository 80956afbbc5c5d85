//! Furniture models: pieces built from boxes in a local frame (origin on the floor at the
//! centre of the footprint, front towards `-z`, back towards `+z`).

use crate::geom::OrientedBox;
use crate::labels::Category;

/// One object before placement: a category and boxes in the local frame.
#[derive(Debug, Clone)]
pub(crate) struct Piece {
    pub cat: Category,
    pub parts: Vec<OrientedBox>,
}

/// Axis-aligned local box from corners.
fn b(min: [f32; 3], max: [f32; 3]) -> OrientedBox {
    OrientedBox::from_min_max(min, max)
}

/// Box centred on `(x, z)` with size `sx × sz` from `y0` to `y1`.
fn bc(x: f32, z: f32, sx: f32, sz: f32, y0: f32, y1: f32) -> OrientedBox {
    OrientedBox::on_floor(x, z, sx, sz, y0, y1, 0.0)
}

impl Piece {
    /// A piece whose footprint is recentred on the origin.
    pub fn new(cat: Category, mut parts: Vec<OrientedBox>) -> Piece {
        let (lo, hi) = bounds(&parts);
        let (ox, oz) = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[2] + hi[2]));
        for p in &mut parts {
            p.center[0] -= ox;
            p.center[2] -= oz;
        }
        Piece { cat, parts }
    }

    /// Local bounds `(min, max)` of all parts (parts are axis-aligned locally).
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        bounds(&self.parts)
    }

    /// Width (`x`) and depth (`z`) of the footprint.
    pub fn size(&self) -> (f32, f32) {
        let (lo, hi) = self.bounds();
        (hi[0] - lo[0], hi[2] - lo[2])
    }

    /// Lift every part by `dy`.
    pub fn lifted(mut self, dy: f32) -> Piece {
        for p in &mut self.parts {
            p.center[1] += dy;
        }
        self
    }
}

fn bounds(parts: &[OrientedBox]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in parts {
        for k in 0..3 {
            lo[k] = lo[k].min(p.center[k] - p.half[k]);
            hi[k] = hi[k].max(p.center[k] + p.half[k]);
        }
    }
    (lo, hi)
}

/// Four legs under a rectangle `w × d` from the floor to `h`.
fn legs(w: f32, d: f32, h: f32, t: f32, inset: f32) -> Vec<OrientedBox> {
    let (x, z) = (0.5 * w - inset - 0.5 * t, 0.5 * d - inset - 0.5 * t);
    [(-x, -z), (x, -z), (-x, z), (x, z)]
        .iter()
        .map(|&(px, pz)| bc(px, pz, t, t, 0.0, h))
        .collect()
}

/// Table: a top and four legs.
pub(crate) fn table(w: f32, d: f32, h: f32) -> Piece {
    let mut p = legs(w, d, h - 0.035, 0.05, 0.04);
    p.push(bc(0.0, 0.0, w, d, h - 0.035, h));
    Piece::new(Category::Table, p)
}

/// Chair-like seat with four legs and a back at `+z` (`cat` chair or stool).
pub(crate) fn chair(cat: Category, s: f32, seat_h: f32, back_h: f32) -> Piece {
    let mut p = legs(s, s, seat_h - 0.04, 0.035, 0.02);
    p.push(bc(0.0, 0.0, s, s, seat_h - 0.04, seat_h));
    if back_h > seat_h {
        p.push(bc(0.0, 0.5 * s - 0.025, s, 0.05, seat_h, back_h));
    }
    Piece::new(cat, p)
}

/// Upholstered seat (sofa or armchair): base, back at `+z`, two arms.
pub(crate) fn upholstered(cat: Category, w: f32, d: f32, arm: f32) -> Piece {
    let back = 0.2;
    Piece::new(
        cat,
        vec![
            bc(0.0, -0.5 * back, w - 2.0 * arm, d - back, 0.0, 0.44),
            bc(0.0, 0.5 * d - 0.5 * back, w, back, 0.0, 0.85),
            bc(-0.5 * w + 0.5 * arm, -0.5 * back, arm, d - back, 0.0, 0.62),
            bc(0.5 * w - 0.5 * arm, -0.5 * back, arm, d - back, 0.0, 0.62),
        ],
    )
}

/// Bed: frame, mattress, headboard at `+z`.
pub(crate) fn bed(w: f32, l: f32) -> Piece {
    Piece::new(
        Category::Bed,
        vec![
            bc(0.0, -0.03, w, l - 0.06, 0.0, 0.3),
            bc(0.0, -0.04, w - 0.04, l - 0.12, 0.3, 0.55),
            bc(0.0, 0.5 * l - 0.03, w, 0.06, 0.0, 1.05),
        ],
    )
}

/// Box furniture (cabinet, chest of drawers, wardrobe, tv stand): plinth, body, front panels.
pub(crate) fn cabinet(cat: Category, w: f32, d: f32, h: f32, drawers: usize) -> Piece {
    let mut p = vec![
        bc(0.0, 0.02, w - 0.04, d - 0.04, 0.0, 0.08),
        bc(0.0, 0.01, w, d - 0.02, 0.08, h),
    ];
    let n = drawers.max(1);
    let step = (h - 0.12) / n as f32;
    for i in 0..n {
        let y0 = 0.1 + step * i as f32;
        p.push(bc(
            0.0,
            -0.5 * d + 0.01,
            w - 0.06,
            0.02,
            y0 + 0.01,
            y0 + step - 0.01,
        ));
    }
    Piece::new(cat, p)
}

/// Open shelving: side panels, `n` shelves, back; returns the piece and the shelf top heights.
pub(crate) fn shelving(w: f32, d: f32, h: f32, n: usize) -> (Piece, Vec<f32>) {
    let t = 0.02;
    let mut p = vec![
        b([-0.5 * w, 0.0, -0.5 * d], [-0.5 * w + t, h, 0.5 * d]),
        b([0.5 * w - t, 0.0, -0.5 * d], [0.5 * w, h, 0.5 * d]),
        b(
            [-0.5 * w + t, 0.0, 0.5 * d - 0.01],
            [0.5 * w - t, h, 0.5 * d],
        ),
    ];
    let mut tops = Vec::new();
    for i in 0..n {
        let y = 0.05 + (h - 0.07) * i as f32 / (n - 1).max(1) as f32;
        p.push(b(
            [-0.5 * w + t, y, -0.5 * d],
            [0.5 * w - t, y + t, 0.5 * d - 0.01],
        ));
        tops.push(y + t);
    }
    (Piece::new(Category::Shelving, p), tops)
}

/// Flat-screen tv on a small foot (stands on furniture) or wall-mounted (`foot = false`).
pub(crate) fn tv(w: f32, foot: bool) -> Piece {
    let h = 0.58 * w;
    let mut p = vec![bc(
        0.0,
        0.0,
        w,
        0.05,
        if foot { 0.06 } else { 0.0 },
        h + if foot { 0.06 } else { 0.0 },
    )];
    if foot {
        p.push(bc(0.0, 0.0, 0.3 * w, 0.2, 0.0, 0.02));
        p.push(bc(0.0, 0.0, 0.05, 0.04, 0.02, 0.06));
    }
    Piece::new(Category::TvMonitor, p)
}

/// Toilet: bowl at the front, tank against the wall, seat lid.
pub(crate) fn toilet() -> Piece {
    Piece::new(
        Category::Toilet,
        vec![
            bc(0.0, -0.05, 0.36, 0.5, 0.0, 0.4),
            bc(0.0, -0.07, 0.38, 0.46, 0.4, 0.43),
            bc(0.0, 0.26, 0.42, 0.18, 0.0, 0.8),
        ],
    )
}

/// Wash basin (sits on a vanity top) with a faucet at the back.
pub(crate) fn basin(w: f32, d: f32) -> Piece {
    Piece::new(
        Category::Sink,
        vec![
            bc(0.0, -0.04, w, d - 0.08, 0.0, 0.13),
            bc(0.0, 0.5 * d - 0.04, 0.05, 0.08, 0.0, 0.25),
        ],
    )
}

/// Pedestal sink: a column and a basin with a faucet.
pub(crate) fn pedestal_sink(w: f32) -> Piece {
    Piece::new(
        Category::Sink,
        vec![
            bc(0.0, 0.05, 0.18, 0.18, 0.0, 0.7),
            bc(0.0, 0.0, w, 0.42, 0.7, 0.86),
            bc(0.0, 0.17, 0.05, 0.06, 0.86, 1.0),
        ],
    )
}

/// Kitchen sink set on a counter: rim and faucet.
pub(crate) fn kitchen_sink(w: f32, d: f32) -> Piece {
    Piece::new(
        Category::Sink,
        vec![
            bc(0.0, -0.03, w, d - 0.1, 0.0, 0.04),
            bc(0.0, 0.5 * d - 0.04, 0.05, 0.08, 0.0, 0.32),
        ],
    )
}

/// Shower: tray, glass side pane (left or right), a glass front pane leaving an entrance, head.
pub(crate) fn shower(w: f32, d: f32, h: f32, glass_left: bool) -> Piece {
    let g = 0.01;
    let sx = if glass_left {
        -0.5 * w + 0.5 * g
    } else {
        0.5 * w - 0.5 * g
    };
    let fx = if glass_left { -0.25 * w } else { 0.25 * w };
    Piece::new(
        Category::Shower,
        vec![
            bc(0.0, 0.0, w, d, 0.0, 0.06),
            bc(sx, 0.0, g, d, 0.06, h),
            bc(fx, -0.5 * d + 0.5 * g, 0.5 * w - g, g, 0.06, h),
            bc(0.0, 0.5 * d - 0.1, 0.15, 0.2, h - 0.1, h - 0.05),
        ],
    )
}

/// Bathtub: bottom and four rims (length along `x`).
pub(crate) fn bathtub(l: f32, w: f32) -> Piece {
    let t = 0.08;
    let h = 0.55;
    Piece::new(
        Category::Bathtub,
        vec![
            bc(0.0, 0.0, l, w, 0.0, 0.12),
            bc(0.0, -0.5 * w + 0.5 * t, l, t, 0.12, h),
            bc(0.0, 0.5 * w - 0.5 * t, l, t, 0.12, h),
            bc(-0.5 * l + 0.5 * t, 0.0, t, w - 2.0 * t, 0.12, h),
            bc(0.5 * l - 0.5 * t, 0.0, t, w - 2.0 * t, 0.12, h),
        ],
    )
}

/// Kitchen counter segment: base body and worktop.
pub(crate) fn counter(w: f32, d: f32, h: f32) -> Piece {
    Piece::new(
        Category::Counter,
        vec![
            bc(0.0, 0.03, w, d - 0.06, 0.0, h - 0.04),
            bc(0.0, 0.0, w, d, h - 0.04, h),
        ],
    )
}

/// A counter top alone (on a vanity cabinet).
pub(crate) fn counter_top(w: f32, d: f32) -> Piece {
    Piece::new(Category::Counter, vec![bc(0.0, 0.0, w, d, 0.0, 0.04)])
}

/// Appliance body (fridge, stove, washer, dryer) with a control strip or hob on top.
pub(crate) fn appliance(w: f32, d: f32, h: f32) -> Piece {
    Piece::new(
        Category::Appliances,
        vec![
            bc(0.0, 0.0, w, d, 0.0, h - 0.02),
            bc(0.0, 0.1, w - 0.1, d - 0.3, h - 0.02, h),
        ],
    )
}

/// Small appliance on a counter (microwave, kettle, coffee machine).
pub(crate) fn small_appliance(w: f32, d: f32, h: f32) -> Piece {
    Piece::new(Category::Appliances, vec![bc(0.0, 0.0, w, d, 0.0, h)])
}

/// Wall cabinet hung between `y0` and `y1`.
pub(crate) fn wall_cabinet(w: f32, d: f32, y0: f32, y1: f32) -> Piece {
    Piece::new(Category::Cabinet, vec![bc(0.0, 0.0, w, d, y0, y1)])
}

/// Potted plant: pot and foliage.
pub(crate) fn plant(s: f32, h: f32) -> Piece {
    Piece::new(
        Category::Plant,
        vec![
            bc(0.0, 0.0, 0.6 * s, 0.6 * s, 0.0, 0.3 * h),
            bc(0.0, 0.0, s, s, 0.3 * h, h),
        ],
    )
}

/// Floor lamp: base, pole and shade.
pub(crate) fn floor_lamp(h: f32) -> Piece {
    Piece::new(
        Category::Lighting,
        vec![
            bc(0.0, 0.0, 0.3, 0.3, 0.0, 0.03),
            bc(0.0, 0.0, 0.03, 0.03, 0.03, h - 0.3),
            bc(0.0, 0.0, 0.38, 0.38, h - 0.3, h),
        ],
    )
}

/// Table lamp: base and shade.
pub(crate) fn table_lamp(h: f32) -> Piece {
    Piece::new(
        Category::Lighting,
        vec![
            bc(0.0, 0.0, 0.12, 0.12, 0.0, 0.55 * h),
            bc(0.0, 0.0, 0.25, 0.25, 0.55 * h, h),
        ],
    )
}

/// Ceiling lamp hanging just below the ceiling at `ceiling`.
pub(crate) fn ceiling_lamp(s: f32, ceiling: f32) -> Piece {
    Piece::new(
        Category::Lighting,
        vec![
            bc(0.0, 0.0, 0.06, 0.06, ceiling - 0.1, ceiling),
            bc(0.0, 0.0, s, s, ceiling - 0.2, ceiling - 0.1),
        ],
    )
}

/// A flat thing on a wall (picture, mirror, board): `w × h`, centred at height `y`.
pub(crate) fn wall_panel(cat: Category, w: f32, h: f32, y: f32, thick: f32) -> Piece {
    Piece::new(cat, vec![bc(0.0, 0.0, w, thick, y - 0.5 * h, y + 0.5 * h)])
}

/// A curtain panel hanging from `top` to just above the floor.
pub(crate) fn curtain(w: f32, top: f32) -> Piece {
    Piece::new(Category::Curtain, vec![bc(0.0, 0.0, w, 0.05, 0.03, top)])
}

/// Cushion standing against a back (upright) or lying flat (pillow).
pub(crate) fn cushion(w: f32, upright: bool) -> Piece {
    let p = if upright {
        bc(0.0, 0.0, w, 0.12, 0.0, 0.9 * w)
    } else {
        bc(0.0, 0.0, w, 0.7 * w, 0.0, 0.13)
    };
    Piece::new(Category::Cushion, vec![p])
}

/// Hanging clothes between `y0` and `y1` (in closets) or a folded pile (`y0 = 0`).
pub(crate) fn clothes(w: f32, d: f32, y0: f32, y1: f32) -> Piece {
    Piece::new(Category::Clothes, vec![bc(0.0, 0.0, w, d, y0, y1)])
}

/// A small object (book, vase, bowl, bottle, bin): one box.
pub(crate) fn small(w: f32, d: f32, h: f32) -> Piece {
    Piece::new(Category::Objects, vec![bc(0.0, 0.0, w, d, 0.0, h)])
}

/// Towel hanging on a wall or folded (`y0 = 0`).
pub(crate) fn towel(w: f32, d: f32, y0: f32, y1: f32) -> Piece {
    Piece::new(Category::Towel, vec![bc(0.0, 0.0, w, d, y0, y1)])
}

/// Bench or ottoman (seating): a padded box on a low plinth.
pub(crate) fn bench(w: f32, d: f32, h: f32) -> Piece {
    Piece::new(
        Category::Seating,
        vec![
            bc(0.0, 0.0, w - 0.06, d - 0.06, 0.0, 0.1),
            bc(0.0, 0.0, w, d, 0.1, h),
        ],
    )
}

/// Fireplace: hearth, firebox surround and mantel.
pub(crate) fn fireplace(w: f32) -> Piece {
    Piece::new(
        Category::Fireplace,
        vec![
            bc(0.0, -0.05, w + 0.1, 0.5, 0.0, 0.05),
            bc(0.0, 0.05, w, 0.3, 0.05, 1.0),
            bc(0.0, 0.02, w + 0.15, 0.36, 1.0, 1.08),
        ],
    )
}

/// Treadmill-like gym equipment (length along `z`): deck, posts, console.
pub(crate) fn gym(w: f32, l: f32) -> Piece {
    Piece::new(
        Category::GymEquipment,
        vec![
            bc(0.0, 0.0, w, l, 0.0, 0.2),
            bc(-0.5 * w + 0.04, -0.5 * l + 0.1, 0.06, 0.06, 0.2, 1.2),
            bc(0.5 * w - 0.04, -0.5 * l + 0.1, 0.06, 0.06, 0.2, 1.2),
            bc(0.0, -0.5 * l + 0.12, w, 0.2, 1.2, 1.35),
        ],
    )
}
