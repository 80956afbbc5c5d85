//! Furnishing rules of bedrooms, bathrooms, closets, offices, laundry rooms and hallways.

use super::decor::{self, chance, uni};
use super::furnish::{Furnisher, IGNORE_WINDOWS, Placed};
use super::models;
use crate::labels::Category;
use rand::Rng;

/// Sides in a random order.
pub(crate) fn shuffled_sides(f: &mut Furnisher) -> Vec<usize> {
    let mut v = vec![0, 1, 2, 3];
    for i in (1..4).rev() {
        let j = f.rng.random_range(0..=i);
        v.swap(i, j);
    }
    v
}

/// Bedroom: bed with nightstands and pillows, wardrobe, chest of drawers, seating, decor.
pub(crate) fn bedroom(f: &mut Furnisher) {
    let big = f.inner.width().min(f.inner.depth()) >= 2.9;
    let sides = f.sides_by_length();
    let mut bed = None;
    for attempt in 0..3 {
        let w = if big && attempt < 2 {
            uni(f, 1.4, 1.8)
        } else {
            uni(f, 0.9, 1.2)
        };
        let l = uni(f, 1.95, 2.1);
        let p = models::bed(w, l);
        bed = f.scan_wall(
            &p,
            &sides,
            0.1,
            0,
            if attempt < 2 { 0.6 } else { 0.45 },
            if attempt == 0 { 0.7 } else { 0.3 },
        );
        if bed.is_some() {
            break;
        }
    }
    if let Some(b) = bed {
        let cat = if chance(f, 0.6) {
            Category::ChestOfDrawers
        } else {
            Category::Cabinet
        };
        let nw = uni(f, 0.4, 0.55);
        let nd = uni(f, 0.35, 0.45);
        let nh = uni(f, 0.45, 0.62);
        let stand = models::cabinet(cat, nw, nd, nh, 2);
        for sx in [-1.0f32, 1.0] {
            if !chance(f, 0.85) {
                continue;
            }
            let (x, z) = b.at(sx * (0.5 * b.w + 0.04 + 0.5 * nw), 0.5 * b.d - 0.5 * nd);
            if let Some(ns) = f.place(&stand, x, z, b.yaw, 0, 0.0) {
                if chance(f, 0.7) {
                    let lamp = models::table_lamp(uni(f, 0.35, 0.5));
                    decor::stack(f, &ns, &lamp, 0.0, 0.05, 0.0);
                }
                let r0 = f.rng.random_range(0..3);
                decor::objects_on(f, &ns, r0, 0.25);
            }
        }
        // Pillows at the head, cushions in front of them.
        let pillows = if b.w > 1.3 { 2 } else { 1 };
        let pw = (b.w - 0.1) / pillows as f32 - 0.05;
        for k in 0..pillows {
            let lx = -0.5 * b.w + 0.05 + (k as f32 + 0.5) * (pw + 0.05);
            let pillow = models::cushion(pw.min(0.7), false);
            let (_, pd) = pillow.size();
            let (x, z) = b.at(lx, 0.5 * b.d - 0.1 - 0.5 * pd);
            f.place(&pillow.lifted(0.55), x, z, b.yaw, IGNORE_WINDOWS, 0.0);
        }
        if chance(f, 0.4) {
            let c = models::cushion(0.4, true);
            let (x, z) = b.at(uni(f, -0.2, 0.2) * b.w, 0.5 * b.d - 0.75);
            let r0 = uni(f, -0.2, 0.2);
            f.place(&c.lifted(0.55), x, z, b.yaw + r0, IGNORE_WINDOWS, 0.0);
        }
        if chance(f, 0.2) {
            let c = models::clothes(uni(f, 0.3, 0.5), uni(f, 0.25, 0.4), 0.0, 0.08);
            let (x, z) = b.at(uni(f, -0.2, 0.2) * b.w, -0.25 * b.d);
            let r0 = uni(f, -0.6, 0.6);
            f.place(&c.lifted(0.55), x, z, b.yaw + r0, IGNORE_WINDOWS, 0.0);
        }
    }
    if chance(f, 0.8) {
        let h = uni(f, 1.9, 2.2).min(f.ceiling - 0.15);
        let w = uni(f, 0.9, 2.0);
        let p = models::cabinet(Category::Cabinet, w, 0.6, h, 1);
        f.scan_wall(&p, &[0, 1, 2, 3], 0.15, 0, 0.5, 0.0);
    }
    if chance(f, 0.6) {
        let p = models::cabinet(
            Category::ChestOfDrawers,
            uni(f, 0.7, 1.2),
            uni(f, 0.42, 0.5),
            uni(f, 0.75, 1.0),
            3,
        );
        if let Some(c) = f.against_wall(&p, &[0, 1, 2, 3], 0.2, 0, 0.4, 10) {
            let n = f.rng.random_range(1..4);
            decor::objects_on(f, &c, n, 0.3);
            if chance(f, 0.4) {
                let m = models::wall_panel(
                    Category::Mirror,
                    (c.w * 0.8).min(0.9),
                    uni(f, 0.5, 0.8),
                    c.top + 0.55,
                    0.02,
                );
                if let Some(s) = c.side {
                    let t = c_side_t(f, &c, s);
                    f.place_wall(&m, s, t, 0, 0.0);
                }
            }
        }
    }
    if chance(f, 0.08) {
        let p = models::upholstered(Category::Sofa, uni(f, 1.3, 1.7), uni(f, 0.8, 0.9), 0.15);
        f.against_wall(&p, &[0, 1, 2, 3], 0.3, 0, 0.5, 10);
    }
    if chance(f, 0.3) {
        let p = models::upholstered(Category::Chair, uni(f, 0.7, 0.85), uni(f, 0.75, 0.85), 0.12);
        f.anywhere(&p, 10, 0, &mut |r, _, _| r.random_range(-3.1..3.1));
    }
    if chance(f, 0.25) {
        let p = models::bench(uni(f, 0.8, 1.2), uni(f, 0.35, 0.45), uni(f, 0.4, 0.48));
        f.against_wall(&p, &[0, 1, 2, 3], 0.2, 0, 0.0, 6);
    }
    if chance(f, 0.25) {
        let c = models::clothes(uni(f, 0.35, 0.5), uni(f, 0.3, 0.4), 0.0, uni(f, 0.2, 0.4));
        f.against_wall(&c, &[0, 1, 2, 3], 0.7, 0, 0.0, 6);
    }
    let n = f.rng.random_range(0..3);
    decor::floor_clutter(f, n);
    decor::ceiling_lamps(f);
    if chance(f, 0.3) {
        decor::floor_lamp(f);
    }
    let n = f.rng.random_range(1..5);
    decor::pictures(f, n);
    let n = f.rng.random_range(0..3);
    decor::plants(f, n);
    decor::window_dressing(f, 0.65, 0.25);
    if chance(f, 0.3) {
        let c = models::clothes(uni(f, 0.4, 0.55), uni(f, 0.3, 0.4), 0.0, uni(f, 0.35, 0.5));
        f.against_wall(&c, &[0, 1, 2, 3], 0.8, 0, 0.0, 6);
    }
    if chance(f, 0.45) {
        decor::shelving_unit(f, 1.8);
    }
}

/// Along-wall parameter of a placed piece on side `s`.
fn c_side_t(f: &Furnisher, p: &Placed, s: usize) -> f32 {
    if s.is_multiple_of(2) {
        p.cx - f.inner.min[0]
    } else {
        p.cz - f.inner.min[1]
    }
}

/// Bathroom: shower or bathtub, toilet, vanity with sink (and a counter top on large ones),
/// mirror, towels, small items.
pub(crate) fn bathroom(f: &mut Furnisher) {
    let sides = shuffled_sides(f);
    let long = f.inner.width().max(f.inner.depth());
    let want_tub = long >= 1.75 && (f.inner.area() >= 6.0 || chance(f, 0.3)) && chance(f, 0.32);
    let mut wet = false;
    if want_tub {
        let p = models::bathtub(uni(f, 1.5, 1.7).min(long - 0.05), uni(f, 0.7, 0.8));
        wet = f.scan_wall(&p, &sides, 0.1, 0, 0.55, 0.0).is_some();
    }
    if !wet || (f.inner.area() > 7.0 && chance(f, 0.3)) {
        let w = uni(f, 0.8, 1.0);
        let d = uni(f, 0.8, 1.0);
        let h = (f.ceiling - 0.25).min(2.05);
        'outer: for &s in &sides {
            let len = f.side_len(s);
            // Local +x runs along +t on sides 2 and 3, along -t on sides 0 and 1; the glass
            // side pane goes on the side away from the corner wall.
            let plus_t = s >= 2;
            for high in [true, false] {
                let t = if high {
                    len - 0.5 * w - 0.002
                } else {
                    0.5 * w + 0.002
                };
                let p = models::shower(w, d, h, if high { plus_t } else { !plus_t });
                if f.place_wall(&p, s, t, 0, 0.6).is_some() {
                    break 'outer;
                }
            }
        }
    }
    if chance(f, 0.95) {
        let p = models::toilet();
        let toilet = f.scan_wall(&p, &sides, 0.1, 0, 0.6, 0.0);
        if let Some(t) = toilet.filter(|_| f.rng.random_bool(0.4)) {
            let (x, z) = t.at(0.0, 0.26);
            let o = models::small(0.12, 0.1, 0.15).lifted(0.8);
            f.place(&o, x, z, t.yaw + 0.3, IGNORE_WINDOWS, 0.0);
        }
        if toilet.is_some() && chance(f, 0.5) {
            let roll = models::small(0.12, 0.12, 0.12).lifted(uni(f, 0.55, 0.7));
            f.against_wall(&roll, &sides, 0.0, 0, 0.0, 6);
        }
    }
    let vanity_w = uni(f, 0.6, 1.3);
    let sink_kind = f.rng.random_range(0.0..1.0f32);
    let vd = uni(f, 0.45, 0.55);
    let vanity = models::cabinet(Category::Cabinet, vanity_w, vd, 0.82, 1);
    let mut sink_at = None;
    if sink_kind < 0.9 {
        let vv = f.scan_wall(&vanity, &sides, 0.1, 0, 0.6, 0.0);
        if let Some(v) = vv {
            let support = if vanity_w >= 0.9 && chance(f, 0.6) {
                let top = models::counter_top(vanity_w, vd);
                decor::stack(f, &v, &top, 0.0, 0.0, 0.0)
            } else {
                Some(v)
            };
            if let Some(s) = support {
                let b = models::basin(uni(f, 0.4, 0.55).min(s.w - 0.1), s.d - 0.06);
                let bx = if s.w > 0.9 {
                    uni(f, -0.15, 0.15) * s.w
                } else {
                    0.0
                };
                if decor::stack(f, &s, &b, bx, 0.0, 0.0).is_some() {
                    sink_at = Some(s);
                }
                let n = f.rng.random_range(2..5);
                decor::objects_on(f, &s, n, 0.25);
            }
        }
    }
    if sink_at.is_none() && sink_kind < 0.97 {
        // A pedestal sink where there is no vanity (or no room for one).
        let p = models::pedestal_sink(uni(f, 0.45, 0.6));
        sink_at = f
            .scan_wall(&p, &sides, 0.1, 0, 0.6, 0.0)
            .or_else(|| f.scan_wall(&p, &sides, 0.05, 0, 0.45, 0.0));
    }
    if let Some(s) = sink_at
        && chance(f, 0.9)
        && let Some(side) = s.side.or(f.nearest_side(&s))
    {
        let t = c_side_t(f, &s, side);
        let m = models::wall_panel(
            Category::Mirror,
            (s.w * 0.9).clamp(0.4, 1.0),
            uni(f, 0.6, 0.9),
            1.5,
            0.02,
        );
        f.place_wall(&m, side, t, 0, 0.0);
    }
    let n = f.rng.random_range(1..5);
    for _ in 0..n {
        let y1 = uni(f, 1.3, 1.6);
        let t = models::towel(uni(f, 0.3, 0.6), 0.04, y1 - uni(f, 0.45, 0.7), y1);
        f.against_wall(&t, &sides, 0.2, 0, 0.0, 8);
    }
    if chance(f, 0.3) {
        let p = models::cabinet(
            Category::Cabinet,
            uni(f, 0.35, 0.6),
            uni(f, 0.3, 0.4),
            uni(f, 0.8, 1.8),
            2,
        );
        f.against_wall(&p, &sides, 0.6, 0, 0.0, 8);
    }
    if chance(f, 0.4) {
        let p = models::wall_cabinet(uni(f, 0.4, 0.7), 0.18, 1.6, 2.1f32.min(f.ceiling - 0.1));
        f.against_wall(&p, &sides, 0.0, 0, 0.0, 8);
    }
    if chance(f, 0.5) {
        let bin = models::small(0.22, 0.22, 0.3);
        f.against_wall(&bin, &sides, 0.5, 0, 0.0, 8);
    }
    if chance(f, 0.5) {
        let p = models::towel(uni(f, 0.4, 0.6), uni(f, 0.3, 0.45), 0.0, 0.015);
        f.against_wall(&p, &sides, 0.5, 0, 0.0, 4);
    }
    if chance(f, 0.35) {
        decor::shelving_unit(f, 1.6);
    }
    if chance(f, 0.4) {
        decor::wall_shelf(f);
    }
    if chance(f, 0.15) {
        let st = models::chair(Category::Stool, 0.32, 0.45, 0.0);
        f.against_wall(&st, &sides, 0.3, 0, 0.0, 6);
    }
    let n = f.rng.random_range(0..3);
    decor::floor_clutter(f, n);
    decor::ceiling_lamps(f);
    if chance(f, 0.3) {
        decor::pictures(f, 1);
    }
    if chance(f, 0.2) {
        decor::plants(f, 1);
    }
    decor::window_dressing(f, 0.2, 0.4);
}

/// Closet: shelving, hanging clothes, maybe a chest of drawers.
pub(crate) fn closet(f: &mut Furnisher) {
    let sides = f.sides_by_length();
    let n = f.rng.random_range(1..3);
    for _ in 0..n {
        let c = models::clothes(
            uni(f, 0.6, 1.4),
            uni(f, 0.4, 0.5),
            uni(f, 0.75, 0.95),
            uni(f, 1.6, 1.8),
        );
        f.against_wall(&c, &sides, 0.5, 0, 0.0, 10);
    }
    let n = f.rng.random_range(1..3);
    for _ in 0..n {
        decor::shelving_unit(f, 2.0);
    }
    if chance(f, 0.4) {
        let p = models::cabinet(
            Category::ChestOfDrawers,
            uni(f, 0.6, 0.9),
            0.45,
            uni(f, 0.7, 0.9),
            3,
        );
        if let Some(c) = f.against_wall(&p, &sides, 0.4, 0, 0.0, 8) {
            decor::objects_on(f, &c, 2, 0.3);
        }
    }
    for _ in 0..f.rng.random_range(0..3) {
        let p = models::small(uni(f, 0.25, 0.4), uni(f, 0.2, 0.35), uni(f, 0.1, 0.3));
        f.against_wall(&p, &sides, 0.5, 0, 0.0, 6);
    }
    decor::ceiling_lamps(f);
}

/// Office: desk with chair and monitor, shelving, cabinet, sometimes a sofa.
pub(crate) fn office(f: &mut Furnisher) {
    let sides = shuffled_sides(f);
    let desk = models::table(uni(f, 1.0, 1.6), uni(f, 0.6, 0.75), uni(f, 0.72, 0.76));
    if let Some(d) = f.scan_wall(&desk, &sides, 0.1, 0, 0.7, 0.3) {
        if chance(f, 0.75) {
            let tv = models::tv(uni(f, 0.45, 0.7), true);
            let r0 = uni(f, -0.15, 0.15);
            decor::stack(f, &d, &tv, r0 * d.w, 0.5 * d.d - 0.15, 0.0);
        }
        let r0 = f.rng.random_range(1..4);
        decor::objects_on(f, &d, r0, 0.3);
        if chance(f, 0.5) {
            let lamp = models::table_lamp(uni(f, 0.35, 0.5));
            decor::stack(f, &d, &lamp, 0.5 * d.w - 0.18, 0.5 * d.d - 0.18, 0.0);
        }
        let chair = models::chair(
            Category::Chair,
            uni(f, 0.45, 0.52),
            0.47,
            uni(f, 0.85, 1.05),
        );
        for k in 0..4 {
            let (x, z) = d.at(uni(f, -0.2, 0.2) * d.w, -0.5 * d.d - 0.15 - 0.1 * k as f32);
            let yaw = d.yaw + std::f32::consts::PI + uni(f, -0.6, 0.6);
            if f.place(&chair, x, z, yaw, 0, 0.0).is_some() {
                break;
            }
        }
    }
    let n = f.rng.random_range(1..3);
    for _ in 0..n {
        decor::shelving_unit(f, 2.0);
    }
    if chance(f, 0.5) {
        let p = models::cabinet(
            Category::Cabinet,
            uni(f, 0.5, 1.0),
            uni(f, 0.4, 0.5),
            uni(f, 0.7, 1.3),
            3,
        );
        if let Some(c) = f.against_wall(&p, &sides, 0.4, 0, 0.0, 8) {
            decor::objects_on(f, &c, 2, 0.3);
        }
    }
    if chance(f, 0.2) {
        let p = models::upholstered(Category::Sofa, uni(f, 1.4, 1.9), uni(f, 0.8, 0.95), 0.15);
        f.against_wall(&p, &sides, 0.3, 0, 0.5, 10);
    }
    if chance(f, 0.3) {
        let p = models::upholstered(Category::Chair, uni(f, 0.7, 0.85), uni(f, 0.75, 0.85), 0.12);
        f.anywhere(&p, 10, 0, &mut |r, _, _| r.random_range(-3.1..3.1));
    }
    if chance(f, 0.2) {
        let p = models::wall_panel(
            Category::BoardPanel,
            uni(f, 0.8, 1.5),
            uni(f, 0.6, 1.0),
            1.5,
            0.03,
        );
        f.against_wall(&p, &sides, 0.0, 0, 0.0, 6);
    }
    decor::ceiling_lamps(f);
    if chance(f, 0.4) {
        decor::floor_lamp(f);
    }
    let n = f.rng.random_range(0..3);
    decor::pictures(f, n);
    let n = f.rng.random_range(0..3);
    decor::plants(f, n);
    decor::window_dressing(f, 0.4, 0.4);
}

/// Laundry room: washer and dryer, a utility sink (on a counter or a cabinet), storage.
pub(crate) fn laundry(f: &mut Furnisher) {
    let sides = f.sides_by_length();
    let aw = uni(f, 0.58, 0.62);
    let washer = models::appliance(aw, 0.6, 0.86);
    if let Some(wa) = f.scan_wall(&washer, &sides, 0.1, 0, 0.6, 0.0) {
        if chance(f, 0.75) {
            let (x, z) = wa.at(aw + 0.02, 0.0);
            if f.place(&washer, x, z, wa.yaw, 0, 0.6).is_none() {
                let (x, z) = wa.at(-aw - 0.02, 0.0);
                f.place(&washer, x, z, wa.yaw, 0, 0.6);
            }
        }
        if chance(f, 0.3) {
            let t = models::towel(0.35, 0.3, 0.0, 0.1);
            let r0 = uni(f, -0.4, 0.4);
            decor::stack(f, &wa, &t, 0.0, 0.0, r0);
        }
    }
    if chance(f, 0.6) {
        let r0 = uni(f, 0.9, 1.6);
        if let Some(c) = f.scan_wall(&models::counter(r0, 0.6, 0.9), &sides, 0.1, 0, 0.6, 0.0) {
            if chance(f, 0.85) {
                let s = models::kitchen_sink(uni(f, 0.45, 0.6).min(c.w - 0.1), 0.55);
                let r0 = uni(f, -0.1, 0.1);
                decor::stack(f, &c, &s, r0 * c.w, 0.0, 0.0);
            }
            decor::objects_on(f, &c, 2, 0.3);
        }
    } else if chance(f, 0.8) {
        let cab = models::cabinet(Category::Cabinet, uni(f, 0.55, 0.8), 0.5, 0.82, 1);
        if let Some(c) = f.scan_wall(&cab, &sides, 0.1, 0, 0.6, 0.0) {
            let s = models::basin(0.45f32.min(c.w - 0.06), c.d - 0.04);
            decor::stack(f, &c, &s, 0.0, 0.0, 0.0);
        }
    }
    if chance(f, 0.6) {
        decor::shelving_unit(f, 2.0);
    }
    if chance(f, 0.5) {
        let p = models::wall_cabinet(uni(f, 0.6, 1.2), 0.35, 1.5, 2.1f32.min(f.ceiling - 0.1));
        f.against_wall(&p, &sides, 0.2, 0, 0.0, 8);
    }
    if chance(f, 0.6) {
        let c = models::clothes(uni(f, 0.35, 0.5), uni(f, 0.3, 0.4), 0.0, uni(f, 0.3, 0.45));
        f.against_wall(&c, &sides, 0.6, 0, 0.0, 8);
    }
    if chance(f, 0.4) {
        let y1 = uni(f, 1.3, 1.6);
        let t = models::towel(uni(f, 0.3, 0.5), 0.04, y1 - 0.5, y1);
        f.against_wall(&t, &sides, 0.2, 0, 0.0, 6);
    }
    decor::ceiling_lamps(f);
    decor::window_dressing(f, 0.2, 0.3);
}

/// Hallway: lamps, pictures, a slim cabinet or bench, a plant; the passage stays free.
pub(crate) fn hallway(f: &mut Furnisher) {
    let sides = f.sides_by_length();
    let narrow = f.inner.width().min(f.inner.depth());
    let max_d = (narrow - 0.75).min(0.4);
    if max_d >= 0.25 {
        if chance(f, 0.4) {
            let p = models::cabinet(
                Category::Furniture,
                uni(f, 0.6, 1.1),
                uni(f, 0.25, max_d),
                uni(f, 0.75, 0.9),
                2,
            );
            if let Some(c) = f.against_wall(&p, &sides, 0.2, 0, 0.0, 8) {
                decor::objects_on(f, &c, 2, 0.3);
            }
        }
        if chance(f, 0.2) {
            let p = models::bench(uni(f, 0.8, 1.2), uni(f, 0.3, max_d), 0.45);
            f.against_wall(&p, &sides, 0.2, 0, 0.0, 6);
        }
        if chance(f, 0.3) {
            let p = models::plant(uni(f, 0.25, max_d.max(0.26)), uni(f, 0.5, 1.2));
            f.against_wall(&p, &sides, 0.9, 0, 0.0, 6);
        }
    }
    decor::ceiling_lamps(f);
    let n = f.rng.random_range(1..4);
    decor::pictures(f, n);
    decor::window_dressing(f, 0.3, 0.3);
}
