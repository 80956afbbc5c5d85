//! Hand-made houses for tests and benchmarks of the renderers (independent of the procedural
//! generator): one furnished room, a large synthetic house of many random boxes, and helpers to
//! pick free camera poses in any house.

use crate::geom::{OrientedBox, Pose, Rect};
use crate::labels::Category;
use crate::scene::{HOUSE_FORMAT_VERSION, House, Object, Room, RoomKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Wall thickness of the hand-made houses (walls lie outside the room rectangles).
pub const WALL_THICKNESS: f32 = 0.1;

fn push(house: &mut House, category: Category, room: Option<u32>, parts: Vec<OrientedBox>) -> u32 {
    let id = house.objects.len() as u32 + 1;
    house.objects.push(Object {
        instance_id: id,
        category,
        room,
        parts,
    });
    id
}

fn empty_house(footprint: Rect, wall_height: f32, seed: u64) -> House {
    House {
        version: HOUSE_FORMAT_VERSION,
        scene_id: format!("test_{seed}"),
        seed,
        footprint,
        wall_height,
        rooms: Vec::new(),
        objects: Vec::new(),
    }
}

/// Floor under, ceiling over and four walls around `rect` (walls outside the rectangle, not
/// overlapping each other), as one floor, one ceiling and one wall object.
fn shell(house: &mut House, rect: Rect, room: Option<u32>) {
    let t = WALL_THICKNESS;
    let hgt = house.wall_height;
    let [x0, z0] = rect.min;
    let [x1, z1] = rect.max;
    push(
        house,
        Category::Floor,
        room,
        vec![OrientedBox::from_min_max(
            [x0 - t, -0.1, z0 - t],
            [x1 + t, 0.0, z1 + t],
        )],
    );
    push(
        house,
        Category::Ceiling,
        room,
        vec![OrientedBox::from_min_max(
            [x0 - t, hgt, z0 - t],
            [x1 + t, hgt + 0.1, z1 + t],
        )],
    );
    push(
        house,
        Category::Wall,
        None,
        vec![
            OrientedBox::from_min_max([x0 - t, 0.0, z0 - t], [x1 + t, hgt, z0]),
            OrientedBox::from_min_max([x0 - t, 0.0, z1], [x1 + t, hgt, z1 + t]),
            OrientedBox::from_min_max([x0 - t, 0.0, z0], [x0, hgt, z1]),
            OrientedBox::from_min_max([x1, 0.0, z0], [x1 + t, hgt, z1]),
        ],
    );
}

/// One furnished bedroom-office, 6 m (x ∈ [0, 6]) by 5 m (z ∈ [0, 5]), 2.6 m high: floor,
/// ceiling, four walls, a bed with a headboard, a table rotated by 30° on four legs, two chairs
/// (one rotated), a wardrobe rotated by 45°, a sofa with arms, a toilet-sized block and a
/// picture on a wall. No two visible faces of different boxes are coplanar and overlapping, so
/// exact renderers agree everywhere but on edges.
pub fn room() -> House {
    let rect = Rect::new([0.0, 0.0], [6.0, 5.0]);
    let mut h = empty_house(rect, 2.6, 0);
    h.rooms.push(Room {
        id: 0,
        kind: RoomKind::Bedroom,
        rect,
    });
    shell(&mut h, rect, Some(0));
    let r = Some(0);
    let ob = OrientedBox::on_floor;
    push(
        &mut h,
        Category::Bed,
        r,
        vec![
            ob(1.1, 3.9, 1.6, 2.0, 0.0, 0.52, 0.0),
            ob(1.1, 4.93, 1.7, 0.12, 0.0, 1.05, 0.0),
        ],
    );
    let yaw = 30f32.to_radians();
    let (c, s) = (yaw.cos(), yaw.sin());
    let (tx, tz) = (4.0f32, 2.0f32);
    let mut table = vec![ob(tx, tz, 1.2, 0.8, 0.71, 0.75, yaw)];
    for (lx, lz) in [(-0.52, -0.32), (0.52, -0.32), (0.52, 0.32), (-0.52, 0.32)] {
        // Local (lx, lz) → world: x axis (c, -s), z axis (s, c).
        let wx = tx + lx * c + lz * s;
        let wz = tz - lx * s + lz * c;
        table.push(ob(wx, wz, 0.05, 0.05, 0.0, 0.709, yaw));
    }
    push(&mut h, Category::Table, r, table);
    for (cx, cz, yaw) in [(3.1f32, 1.6f32, 0.3f32), (4.75, 2.9, -0.9)] {
        let back_x = cx - 0.21 * yaw.sin();
        let back_z = cz - 0.21 * yaw.cos();
        push(
            &mut h,
            Category::Chair,
            r,
            vec![
                ob(cx, cz, 0.42, 0.42, 0.0, 0.46, yaw),
                ob(back_x, back_z, 0.44, 0.05, 0.0, 0.93, yaw),
            ],
        );
    }
    push(
        &mut h,
        Category::Cabinet,
        r,
        vec![ob(0.6, 0.7, 1.0, 0.55, 0.0, 1.9, 45f32.to_radians())],
    );
    push(
        &mut h,
        Category::Sofa,
        r,
        vec![
            ob(5.35, 3.7, 0.8, 1.8, 0.0, 0.42, 0.0),
            ob(5.82, 3.7, 0.14, 1.8, 0.0, 0.85, 0.0),
            ob(5.3, 2.72, 0.9, 0.16, 0.0, 0.6, 0.0),
            ob(5.3, 4.68, 0.9, 0.16, 0.0, 0.6, 0.0),
        ],
    );
    push(
        &mut h,
        Category::Toilet,
        r,
        vec![
            ob(2.9, 0.3, 0.38, 0.5, 0.0, 0.41, 0.0),
            ob(2.9, 0.12, 0.4, 0.17, 0.0, 0.8, 0.0),
        ],
    );
    push(
        &mut h,
        Category::Picture,
        r,
        vec![OrientedBox::from_min_max(
            [2.2, 1.3, 4.97],
            [3.4, 2.0, 4.99],
        )],
    );
    h
}

/// Furniture-like categories used for the random boxes of [`stress`].
const STRESS_CATEGORIES: [Category; 14] = [
    Category::Chair,
    Category::Table,
    Category::Cabinet,
    Category::Sofa,
    Category::Bed,
    Category::Cushion,
    Category::Shelving,
    Category::Sink,
    Category::Toilet,
    Category::Counter,
    Category::Appliances,
    Category::Plant,
    Category::TvMonitor,
    Category::Objects,
];

/// A synthetic 15 m × 15 m house of 12 rooms (3 × 4 grid, interior walls with 0.9 m door
/// gaps, a floor per room, one ceiling) filled with random boxes up to `n_boxes` boxes in
/// total, grouped 4–16 boxes per object (clusters of about 0.8 m), about half of the objects
/// rotated. Deterministic per `seed`.
/// This is the renderer benchmark's stand-in for a generated house.
pub fn stress(seed: u64, n_boxes: usize) -> House {
    const SIZE: f32 = 15.0;
    let (cols, rows) = (3usize, 4usize);
    let (cw, rh) = (SIZE / cols as f32, SIZE / rows as f32);
    let footprint = Rect::new([0.0, 0.0], [SIZE, SIZE]);
    let mut h = empty_house(footprint, 2.6, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t = WALL_THICKNESS;
    let hgt = h.wall_height;
    for j in 0..rows {
        for i in 0..cols {
            let id = h.rooms.len() as u32;
            let rect = Rect::new(
                [i as f32 * cw + 0.5 * t, j as f32 * rh + 0.5 * t],
                [(i + 1) as f32 * cw - 0.5 * t, (j + 1) as f32 * rh - 0.5 * t],
            );
            h.rooms.push(Room {
                id,
                kind: RoomKind::ALL[(id as usize) % RoomKind::ALL.len()],
                rect,
            });
            push(
                &mut h,
                Category::Floor,
                Some(id),
                vec![OrientedBox::from_min_max(
                    [rect.min[0], -0.1, rect.min[1]],
                    [rect.max[0], 0.0, rect.max[1]],
                )],
            );
        }
    }
    push(
        &mut h,
        Category::Ceiling,
        None,
        vec![OrientedBox::from_min_max(
            [-t, hgt, -t],
            [SIZE + t, hgt + 0.1, SIZE + t],
        )],
    );
    // Outer walls, then interior walls along grid lines with a door gap per room edge.
    let mut walls = vec![
        OrientedBox::from_min_max([-t, 0.0, -t], [SIZE + t, hgt, 0.0]),
        OrientedBox::from_min_max([-t, 0.0, SIZE], [SIZE + t, hgt, SIZE + t]),
        OrientedBox::from_min_max([-t, 0.0, 0.0], [0.0, hgt, SIZE]),
        OrientedBox::from_min_max([SIZE, 0.0, 0.0], [SIZE + t, hgt, SIZE]),
    ];
    let door = 0.9;
    for i in 1..cols {
        let x = i as f32 * cw;
        for j in 0..rows {
            let (z0, z1) = (j as f32 * rh, (j + 1) as f32 * rh);
            let g = z0 + 0.4 + rng.random::<f32>() * (rh - door - 0.8);
            walls.push(OrientedBox::from_min_max(
                [x - 0.5 * t, 0.0, z0],
                [x + 0.5 * t, hgt, g],
            ));
            walls.push(OrientedBox::from_min_max(
                [x - 0.5 * t, 0.0, g + door],
                [x + 0.5 * t, hgt, z1],
            ));
        }
    }
    for j in 1..rows {
        let z = j as f32 * rh;
        for i in 0..cols {
            let (x0, x1) = (i as f32 * cw + 0.5 * t, (i + 1) as f32 * cw - 0.5 * t);
            let g = x0 + 0.4 + rng.random::<f32>() * (x1 - x0 - door - 0.8);
            walls.push(OrientedBox::from_min_max(
                [x0, 0.0, z - 0.5 * t],
                [g, hgt, z + 0.5 * t],
            ));
            walls.push(OrientedBox::from_min_max(
                [g + door, 0.0, z - 0.5 * t],
                [x1, hgt, z + 0.5 * t],
            ));
        }
    }
    push(&mut h, Category::Wall, None, walls);
    while h.box_count() < n_boxes {
        let room = rng.random_range(0..h.rooms.len());
        let rect = h.rooms[room].rect;
        let cat = STRESS_CATEGORIES[rng.random_range(0..STRESS_CATEGORIES.len())];
        let parts_n = rng.random_range(4..=16usize).min(n_boxes - h.box_count());
        let cx = rng.random_range(rect.min[0] + 0.4..rect.max[0] - 0.4);
        let cz = rng.random_range(rect.min[1] + 0.4..rect.max[1] - 0.4);
        let yaw = if rng.random_bool(0.5) {
            rng.random_range(-3.1..3.1f32)
        } else {
            0.0
        };
        let (c, s) = (yaw.cos(), yaw.sin());
        let parts = (0..parts_n)
            .map(|_| {
                let sx = rng.random_range(0.03..0.7f32);
                let sz = rng.random_range(0.03..0.7f32);
                let y0 = if rng.random_bool(0.5) {
                    0.0
                } else {
                    rng.random_range(0.0..1.6f32)
                };
                let y1 = y0 + rng.random_range(0.02..1.0f32);
                // Offsets in the object's frame, so parts stay within about 0.8 m × 0.8 m.
                let ox = rng.random_range(-0.25..0.25f32);
                let oz = rng.random_range(-0.25..0.25f32);
                let (wx, wz) = (cx + ox * c + oz * s, cz - ox * s + oz * c);
                OrientedBox::on_floor(wx, wz, sx, sz, y0, y1.min(hgt - 0.01), yaw)
            })
            .collect();
        push(&mut h, cat, Some(room as u32), parts);
    }
    h
}

/// Whether a camera standing at `(x, z)` is clear of every object except floors and ceilings
/// by at least `radius` metres on the floor plane (counting only boxes reaching below 2 m).
pub fn is_clear(house: &House, x: f32, z: f32, radius: f32) -> bool {
    house
        .objects
        .iter()
        .filter(|o| !matches!(o.category, Category::Floor | Category::Ceiling))
        .flat_map(|o| o.parts.iter())
        .filter(|b| b.y_range().0 < 2.0)
        .all(|b| b.footprint_distance(x, z) >= radius)
}

/// `n` deterministic poses inside the rooms of a house, each clear of objects by `radius`
/// (see [`is_clear`]), with uniformly random headings. Gives up on a pose after 200 tries and
/// returns fewer poses if the house has no free floor.
pub fn random_poses(house: &House, n: usize, radius: f32, seed: u64) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    if house.rooms.is_empty() {
        return out;
    }
    'poses: for _ in 0..n {
        for _ in 0..200 {
            let r = house.rooms[rng.random_range(0..house.rooms.len())].rect;
            if r.width() <= 2.0 * radius || r.depth() <= 2.0 * radius {
                continue;
            }
            let x = rng.random_range(r.min[0] + radius..r.max[0] - radius);
            let z = rng.random_range(r.min[1] + radius..r.max[1] - radius);
            if is_clear(house, x, z, radius) {
                out.push(Pose::new(
                    x,
                    z,
                    rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
                ));
                continue 'poses;
            }
        }
        break;
    }
    out
}

/// A house of loose boxes, one object per box (ids from 1 in order), no rooms, with a square
/// footprint of `±half_extent` metres around the origin.
pub fn loose_boxes(boxes: &[(Category, OrientedBox)], half_extent: f32) -> House {
    House {
        version: HOUSE_FORMAT_VERSION,
        scene_id: "boxes".into(),
        seed: 0,
        footprint: Rect::new([-half_extent; 2], [half_extent; 2]),
        wall_height: 2.6,
        rooms: Vec::new(),
        objects: boxes
            .iter()
            .enumerate()
            .map(|(i, (c, b))| Object {
                instance_id: i as u32 + 1,
                category: *c,
                room: None,
                parts: vec![*b],
            })
            .collect(),
    }
}
