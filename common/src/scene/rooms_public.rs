//! Furnishing rules of living rooms, family rooms, dining rooms and kitchens.

use super::decor::{self, chance, uni};
use super::furnish::{Furnisher, IGNORE_WINDOWS, Placed};
use super::models;
use crate::geom::heading_towards;
use crate::labels::Category;
use nalgebra::Vector2;
use rand::Rng;
use std::f32::consts::{FRAC_PI_2, PI};

/// A piece whose front faces `(tx, tz)` when standing at `(x, z)`.
fn facing(x: f32, z: f32, tx: f32, tz: f32) -> f32 {
    heading_towards(Vector2::new(x, z), Vector2::new(tx, tz))
}

/// A table near the room centre with chairs around it; `None` if the table does not fit.
pub(crate) fn table_with_chairs(
    f: &mut Furnisher,
    len: f32,
    wid: f32,
    ends: bool,
) -> Option<Placed> {
    let h = uni(f, 0.72, 0.77);
    let table = models::table(len, wid, h);
    let along_x = f.inner.width() >= f.inner.depth();
    let base_yaw = if along_x { 0.0 } else { FRAC_PI_2 };
    let tilt = if chance(f, 0.15) {
        uni(f, -0.35, 0.35)
    } else {
        0.0
    };
    let yaw = base_yaw + tilt;
    // Leave room for the chairs: the table with a margin must be free.
    let t = f
        .scan_floor(&table, yaw, 0.1, 0.85)
        .or_else(|| f.scan_floor(&table, yaw, 0.1, 0.5))
        .or_else(|| f.scan_floor(&table, yaw, 0.1, 0.0));
    let t = t?;
    let s = uni(f, 0.42, 0.5);
    let chair = models::chair(Category::Chair, s, uni(f, 0.44, 0.48), uni(f, 0.85, 1.0));
    let per_side = ((len / 0.62).floor() as usize).clamp(1, 4);
    let mut spots: Vec<(f32, f32)> = Vec::new();
    for k in 0..per_side {
        let lx = -0.5 * len + len * (k as f32 + 0.5) / per_side as f32;
        for sz in [-1.0f32, 1.0] {
            spots.push((lx, sz * (0.5 * wid + 0.5 * s - 0.1)));
        }
    }
    if ends && len >= 1.3 {
        for sx in [-1.0f32, 1.0] {
            spots.push((sx * (0.5 * len + 0.5 * s - 0.1), 0.0));
        }
    }
    for (lx, lz) in spots {
        if !chance(f, 0.9) {
            continue;
        }
        let push = uni(f, 0.0, 0.15);
        let (lx2, lz2) = if lz.abs() > 1e-3 {
            (lx, lz + lz.signum() * push)
        } else {
            (lx + lx.signum() * push, lz)
        };
        let (x, z) = t.at(lx2, lz2);
        let (tx, tz) = if lz.abs() > 1e-3 {
            t.at(lx, 0.0)
        } else {
            t.at(0.0, 0.0)
        };
        let yaw = facing(x, z, tx, tz) + uni(f, -0.15, 0.15);
        f.place(&chair, x, z, yaw, 0, 0.0);
    }
    let n = f.rng.random_range(1..5);
    decor::objects_on(f, &t, n, 0.35);
    Some(t)
}

/// Living or family room: sofa with cushions facing a tv, a coffee table between, armchairs,
/// shelving, lamps, plants and pictures.
pub(crate) fn living(f: &mut Furnisher, family: bool) {
    let sides = f.sides_by_length();
    let mut sofa = None;
    if chance(f, if family { 0.85 } else { 0.9 }) {
        for attempt in 0..3 {
            let w = uni(f, 1.6, 2.4) - 0.3 * attempt as f32;
            let p = models::upholstered(Category::Sofa, w, uni(f, 0.85, 1.0), 0.2);
            for &s in &sides {
                let len = f.side_len(s);
                if len < w {
                    continue;
                }
                let t = 0.5 * len + uni(f, -0.2, 0.2) * (len - w);
                sofa = f.place_wall(&p, s, t, 0, 0.0);
                if sofa.is_some() {
                    break;
                }
            }
            if sofa.is_none() {
                sofa = f.scan_wall(&p, &sides, 0.1, 0, 0.0, 0.5);
            }
            if sofa.is_some() {
                break;
            }
        }
    }
    let mut focus = f.inner.center();
    if let Some(s) = sofa {
        // Cushions against the back, on the seat.
        let n = f.rng.random_range(2..5);
        let seat_w = s.w - 0.4;
        let cw = uni(f, 0.35, 0.45);
        let slots = ((seat_w / (cw + 0.05)).floor() as usize).max(1);
        for k in 0..n.min(slots) {
            let lx = -0.5 * seat_w + (k as f32 + 0.5) * seat_w / slots as f32;
            let (x, z) = s.at(lx, 0.5 * s.d - 0.2 - 0.061);
            let c = models::cushion(cw, true).lifted(0.44);
            let r0 = uni(f, -0.1, 0.1);
            f.place(&c, x, z, s.yaw + r0 * 0.0, IGNORE_WINDOWS, 0.0);
        }
        // Coffee table in front.
        let gap = uni(f, 0.4, 0.5);
        let (tw, td) = ((s.w * uni(f, 0.5, 0.65)).min(1.3), uni(f, 0.5, 0.7));
        let (cx, cz) = s.at(0.0, -0.5 * s.d - gap - 0.5 * td);
        focus = [cx, cz];
        if chance(f, 0.8) {
            let t = models::table(tw, td, uni(f, 0.38, 0.48));
            if let Some(ct) = f.place(&t, cx, cz, s.yaw, 0, 0.0) {
                let r0 = f.rng.random_range(1..4);
                decor::objects_on(f, &ct, r0, 0.3);
            }
        }
        // TV on the opposite wall, facing the sofa.
        let side = s.side.unwrap_or(0);
        let opp = Furnisher::opposite(side);
        let sw = uni(f, 1.1, 1.8);
        let stand = models::cabinet(
            if chance(f, 0.5) {
                Category::Cabinet
            } else {
                Category::Furniture
            },
            sw,
            uni(f, 0.38, 0.48),
            uni(f, 0.42, 0.6),
            2,
        );
        let t_opp = f.t_on(&s, opp);
        let mut st = f.place_wall(
            &stand,
            opp,
            t_opp.clamp(0.5 * sw, f.side_len(opp) - 0.5 * sw),
            0,
            0.0,
        );
        if st.is_none() {
            st = f.against_wall(&stand, &[opp], 0.0, 0, 0.0, 8);
        }
        if let Some(st) = st {
            let tv = models::tv(uni(f, 0.8, 1.4).min(sw - 0.1), true);
            decor::stack(f, &st, &tv, 0.0, 0.05, 0.0);
            decor::objects_on(f, &st, 2, 0.25);
        } else {
            let tv = models::tv(uni(f, 0.9, 1.3), false).lifted(1.0);
            let t = t_opp.clamp(0.7, (f.side_len(opp) - 0.7).max(0.7));
            f.place_wall(&tv, opp, t, 0, 0.0);
        }
        // Floor lamp and side table beside the sofa.
        let side_x = if chance(f, 0.5) { 1.0 } else { -1.0 };
        if chance(f, 0.5) {
            let (x, z) = s.at(side_x * (0.5 * s.w + 0.25), 0.5 * s.d - 0.25);
            let r0 = uni(f, 1.4, 1.75);
            f.place(&models::floor_lamp(r0), x, z, 0.0, 0, 0.0);
        }
        if chance(f, 0.35) {
            let st = models::table(uni(f, 0.4, 0.55), uni(f, 0.4, 0.55), uni(f, 0.5, 0.6));
            let (x, z) = s.at(-side_x * (0.5 * s.w + 0.3), 0.5 * s.d - 0.3);
            if let Some(t) = f.place(&st, x, z, s.yaw, 0, 0.0) {
                decor::stack(f, &t, &models::table_lamp(0.45), 0.0, 0.0, 0.0);
            }
        }
    } else {
        let stand = models::cabinet(Category::Furniture, uni(f, 1.0, 1.6), 0.42, 0.5, 2);
        if let Some(st) = f.against_wall(&stand, &sides, 0.2, 0, 0.0, 8) {
            decor::stack(
                f,
                &st,
                &models::tv(0.9f32.min(st.w - 0.1), true),
                0.0,
                0.05,
                0.0,
            );
        }
    }
    // Armchairs turned towards the coffee table (the room centre without a sofa).
    let n = f.rng.random_range(0..3);
    let arm = models::upholstered(Category::Chair, uni(f, 0.7, 0.9), uni(f, 0.75, 0.9), 0.12);
    for _ in 0..n {
        let (fx, fz) = (focus[0], focus[1]);
        f.anywhere(&arm, 12, 0, &mut |r, x, z| {
            facing(x, z, fx, fz) + r.random_range(-0.3..0.3)
        });
    }
    if chance(f, 0.25) {
        let p = models::bench(uni(f, 0.5, 0.8), uni(f, 0.5, 0.8), 0.42);
        f.anywhere(&p, 8, 0, &mut |r, _, _| r.random_range(-0.5..0.5));
    }
    if chance(f, 0.15) {
        let ext: Vec<usize> = (0..4).filter(|&s| f.exterior[s]).collect();
        let p = models::fireplace(uni(f, 1.0, 1.5));
        f.against_wall(&p, &ext, 0.0, 0, 0.6, 8);
    }
    let n = if chance(f, 0.6) {
        f.rng.random_range(1..3)
    } else {
        0
    };
    for _ in 0..n {
        decor::shelving_unit(f, 2.1);
    }
    if family {
        if chance(f, 0.3) {
            let p = models::gym(uni(f, 0.7, 0.85), uni(f, 1.6, 1.9));
            f.against_wall(&p, &sides, 0.3, 0, 0.0, 10);
        }
        if chance(f, 0.3) {
            let (l, w) = (uni(f, 0.9, 1.3), uni(f, 0.8, 0.9));
            table_with_chairs(f, l, w, false);
        }
    }
    decor::ceiling_lamps(f);
    if chance(f, 0.3) {
        decor::floor_lamp(f);
    }
    let n = f.rng.random_range(1..3);
    decor::plants(f, n);
    let n = f.rng.random_range(1..4);
    decor::pictures(f, n);
    decor::window_dressing(f, 0.7, 0.2);
}

/// Dining room: table with chairs, a sideboard, a pendant lamp, decor.
pub(crate) fn dining(f: &mut Furnisher) {
    let (long, short) = (
        f.inner.width().max(f.inner.depth()),
        f.inner.width().min(f.inner.depth()),
    );
    let len = uni(f, 1.2, 2.0).min(long - 1.6).max(0.9);
    let wid = uni(f, 0.8, 1.0).min(short - 1.5).max(0.7);
    if let Some(t) = table_with_chairs(f, len, wid, true) {
        let lamp = models::ceiling_lamp(uni(f, 0.35, 0.6), f.ceiling);
        f.place(&lamp, t.cx, t.cz, t.yaw, IGNORE_WINDOWS, 0.0);
    } else {
        decor::ceiling_lamps(f);
    }
    if chance(f, 0.7) {
        let p = models::cabinet(
            if chance(f, 0.6) {
                Category::Cabinet
            } else {
                Category::Furniture
            },
            uni(f, 1.0, 1.8),
            uni(f, 0.4, 0.5),
            uni(f, 0.75, 0.95),
            2,
        );
        if let Some(c) = f.against_wall(&p, &[0, 1, 2, 3], 0.2, 0, 0.0, 10) {
            let r0 = f.rng.random_range(1..4);
            decor::objects_on(f, &c, r0, 0.35);
        }
    }
    if chance(f, 0.3) {
        decor::shelving_unit(f, 2.0);
    }
    let n = f.rng.random_range(0..3);
    decor::plants(f, n);
    let n = f.rng.random_range(1..4);
    decor::pictures(f, n);
    decor::window_dressing(f, 0.6, 0.25);
}

/// A counter run (fridge, counters, stove, sink, wall cabinets) along side `s`.
fn counter_run(
    f: &mut Furnisher,
    s: usize,
    fridge: bool,
    stove: bool,
    sink: bool,
    real_counter: bool,
) -> bool {
    let len = f.side_len(s);
    let depth = 0.6;
    // Free stretches along the wall for a 0.66 m deep, 0.92 m high strip.
    let step = 0.05;
    let mut best = (0.0f32, 0.0f32);
    let mut start: Option<f32> = None;
    let n = (len / step).floor() as usize;
    for i in 0..=n {
        let t = i as f32 * step;
        let free = i < n && {
            let (cx, cz, yaw) = f.wall_frame(s, t + 0.5 * step, 0.0, 0.66);
            f.probe(cx, cz, yaw, step, 0.66, 0.0, 0.92, 0)
        };
        match (free, start) {
            (true, None) => start = Some(t),
            (false, Some(a)) => {
                if t - a > best.1 - best.0 {
                    best = (a, t);
                }
                start = None;
            }
            _ => {}
        }
    }
    let (a, b) = (best.0 + 0.005, best.1 - 0.005);
    if b - a < 1.2 {
        return false;
    }
    let mut cursor = a;
    let mut end = b;
    let ceiling = f.ceiling;
    if fridge {
        let fw = uni(f, 0.6, 0.8);
        let fh = uni(f, 1.7, 1.95).min(ceiling - 0.2);
        let p = models::appliance(fw, 0.65, fh);
        let at_start = chance(f, 0.5);
        let t = if at_start {
            cursor + 0.5 * fw
        } else {
            end - 0.5 * fw
        };
        if f.place_wall(&p, s, t, 0, 0.7).is_some() {
            if at_start {
                cursor += fw + 0.01;
            } else {
                end -= fw + 0.01;
            }
        }
    }
    let rest = end - cursor;
    let mut segments: Vec<(f32, f32)> = Vec::new();
    if stove && rest >= 1.0 {
        let c1 = uni(f, 0.2, 0.8) * (rest - 0.6);
        let t0 = cursor + c1;
        let p = models::appliance(0.6, 0.6, 0.9);
        if f.place_wall(&p, s, t0 + 0.3, 0, 0.8).is_some() {
            segments.push((cursor, t0 - 0.005));
            segments.push((t0 + 0.605, end));
        } else {
            segments.push((cursor, end));
        }
    } else {
        segments.push((cursor, end));
    }
    let mut tops: Vec<Placed> = Vec::new();
    for (s0, s1) in segments {
        let w = s1 - s0;
        if w < 0.3 {
            continue;
        }
        let p = if real_counter {
            models::counter(w, depth, 0.9)
        } else {
            models::cabinet(Category::Cabinet, w, depth, 0.88, 2)
        };
        if let Some(c) = f.place_wall(&p, s, 0.5 * (s0 + s1), 0, 0.8) {
            tops.push(c);
            if chance(f, 0.7) && w >= 0.4 {
                let y1 = 2.15f32.min(ceiling - 0.1);
                let wc = models::wall_cabinet(w, 0.35, 1.45, y1);
                f.place_wall(&wc, s, 0.5 * (s0 + s1), 0, 0.0);
            }
        }
    }
    tops.sort_by(|x, y| y.w.total_cmp(&x.w));
    if sink && let Some(c) = tops.first().copied() {
        let sw = uni(f, 0.5, 0.8).min(c.w - 0.1);
        if sw >= 0.4 {
            let off = uni(f, -0.3, 0.3) * (c.w - sw);
            decor::stack(f, &c, &models::kitchen_sink(sw, c.d - 0.04), off, 0.0, 0.0);
        }
    }
    for c in &tops {
        if chance(f, 0.5) {
            let mw = uni(f, 0.45, 0.55);
            let m = models::small_appliance(mw, 0.38, uni(f, 0.28, 0.32));
            let lim = 0.5 * (c.w - mw) - 0.02;
            if lim > 0.0 {
                let lx = uni(f, -lim, lim);
                decor::stack(f, c, &m, lx, 0.05, 0.0);
            }
        }
        let r0 = f.rng.random_range(2..6);
        decor::objects_on(f, c, r0, 0.35);
        if chance(f, 0.15) {
            let pl = models::plant(0.25, 0.4);
            decor::stack(f, c, &pl, 0.0, 0.0, 0.0);
        }
    }
    !tops.is_empty()
}

/// Kitchen: counter runs with sink, stove and fridge, wall cabinets, maybe an island with
/// stools or a small table with chairs.
pub(crate) fn kitchen(f: &mut Furnisher, has_dining: bool) {
    let sides = f.sides_by_length();
    let real_counter = chance(f, 0.9);
    let main = sides[0];
    let sink = chance(f, 0.93);
    let mut ok = counter_run(f, main, true, true, sink, real_counter);
    if !ok {
        for &s in &sides[1..] {
            if counter_run(f, s, true, true, sink, real_counter) {
                ok = true;
                break;
            }
        }
    }
    if chance(f, 0.5) {
        let adj = if chance(f, 0.5) {
            (main + 1) % 4
        } else {
            (main + 3) % 4
        };
        counter_run(f, adj, !ok, !ok, !ok, real_counter);
    }
    let short = f.inner.width().min(f.inner.depth());
    if real_counter && short >= 3.4 && chance(f, 0.3) {
        let along_x = f.inner.width() >= f.inner.depth();
        let (l, d) = (uni(f, 1.2, 1.8), uni(f, 0.7, 0.9));
        let p = models::counter(l, d, 0.9);
        let c = f.inner.center();
        let yaw = if along_x { 0.0 } else { FRAC_PI_2 };
        if let Some(isl) = f.place(&p, c[0], c[1], yaw, 0, 0.0) {
            decor::objects_on(f, &isl, 2, 0.3);
            let stool = models::chair(Category::Stool, 0.36, 0.65, 0.0);
            let n = ((l / 0.55).floor() as usize).clamp(1, 3);
            for k in 0..n {
                let lx = -0.5 * l + l * (k as f32 + 0.5) / n as f32;
                let (x, z) = isl.at(lx, 0.5 * d + 0.25);
                let r0 = uni(f, -0.4, 0.4);
                f.place(&stool, x, z, isl.yaw + PI + r0, 0, 0.0);
            }
        }
    } else if (!has_dining || chance(f, 0.3)) && short >= 2.6 {
        let (l, w) = (uni(f, 0.8, 1.3), uni(f, 0.7, 0.85));
        table_with_chairs(f, l, w, false);
    }
    if chance(f, 0.3) {
        let p = models::cabinet(
            Category::Cabinet,
            uni(f, 0.5, 0.9),
            0.6,
            uni(f, 1.9, 2.1).min(f.ceiling - 0.15),
            1,
        );
        f.against_wall(&p, &sides, 0.5, 0, 0.5, 8);
    }
    if chance(f, 0.6) {
        let bin = models::small(0.3, 0.3, 0.45);
        f.against_wall(&bin, &sides, 0.4, 0, 0.0, 8);
    }
    if chance(f, 0.25) {
        decor::shelving_unit(f, 1.8);
    }
    if chance(f, 0.3) {
        let st = models::chair(Category::Stool, 0.34, 0.62, 0.0);
        f.anywhere(&st, 6, 0, &mut |r, _, _| r.random_range(-3.1..3.1));
    }
    if chance(f, 0.5) {
        decor::wall_shelf(f);
    }
    let n = f.rng.random_range(0..3);
    decor::floor_clutter(f, n);
    if chance(f, 0.5) {
        let y1 = uni(f, 1.0, 1.4);
        let t = models::towel(uni(f, 0.25, 0.4), 0.03, y1 - 0.45, y1);
        f.against_wall(&t, &[0, 1, 2, 3], 0.0, 0, 0.0, 6);
    }
    if chance(f, 0.2) {
        let p = models::wall_panel(
            Category::BoardPanel,
            uni(f, 0.4, 0.8),
            uni(f, 0.3, 0.6),
            1.5,
            0.02,
        );
        f.against_wall(&p, &[0, 1, 2, 3], 0.0, 0, 0.0, 6);
    }
    decor::ceiling_lamps(f);
    if chance(f, 0.3) {
        decor::plants(f, 1);
    }
    if chance(f, 0.4) {
        decor::pictures(f, 1);
    }
    decor::window_dressing(f, 0.3, 0.4);
}
