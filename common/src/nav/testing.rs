//! Small hand-made houses for tests of navigation, episodes and the environment.
//!
//! [`HouseBuilder`] places rooms, axis-aligned walls (optionally with a door gap), furniture
//! boxes, floors and a ceiling; [`sample_house`] is a ready-made house with three rooms, one
//! of them walled off (unreachable from the others).

use crate::geom::{OrientedBox, Rect};
use crate::labels::Category;
use crate::scene::{HOUSE_FORMAT_VERSION, House, Object, Room, RoomKind, scene_id};

/// Wall thickness of the builder, metres.
pub const WALL_THICKNESS: f32 = 0.1;
/// Wall (and ceiling) height of the builder, metres.
pub const WALL_HEIGHT: f32 = 2.5;

/// Builder of a small house.
#[derive(Debug, Clone)]
pub struct HouseBuilder {
    seed: u64,
    footprint: Rect,
    rooms: Vec<Room>,
    objects: Vec<Object>,
}

impl HouseBuilder {
    /// Empty house with an outer footprint; `seed` names the house (`scene_id(seed)`).
    pub fn new(seed: u64, footprint: Rect) -> Self {
        HouseBuilder {
            seed,
            footprint,
            rooms: Vec::new(),
            objects: Vec::new(),
        }
    }

    fn push(&mut self, category: Category, room: Option<u32>, parts: Vec<OrientedBox>) -> u32 {
        let id = self.objects.len() as u32 + 1;
        self.objects.push(Object {
            instance_id: id,
            category,
            room,
            parts,
        });
        id
    }

    /// Add a room with its floor (a thin slab just below `y = 0`); returns the room id.
    pub fn room(&mut self, kind: RoomKind, rect: Rect) -> u32 {
        let id = self.rooms.len() as u32;
        self.rooms.push(Room { id, kind, rect });
        let floor = OrientedBox::from_min_max(
            [rect.min[0], -0.05, rect.min[1]],
            [rect.max[0], 0.0, rect.max[1]],
        );
        self.push(Category::Floor, Some(id), vec![floor]);
        id
    }

    /// Add a straight axis-aligned wall from `(x0, z0)` to `(x1, z1)` (one coordinate must
    /// agree), full height, [`WALL_THICKNESS`] thick, with an optional door gap given as
    /// `(from, to)` distances along the wall from its start. Returns the instance id.
    pub fn wall(&mut self, a: [f32; 2], b: [f32; 2], door: Option<(f32, f32)>) -> u32 {
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let dir = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let spans: Vec<(f32, f32)> = match door {
            Some((d0, d1)) => vec![(0.0, d0), (d1, len)],
            None => vec![(0.0, len)],
        };
        let h = WALL_THICKNESS * 0.5;
        let parts = spans
            .into_iter()
            .filter(|(s, e)| e > s)
            .map(|(s, e)| {
                let p = [a[0] + dir[0] * s, a[1] + dir[1] * s];
                let q = [a[0] + dir[0] * e, a[1] + dir[1] * e];
                OrientedBox::from_min_max(
                    [p[0].min(q[0]) - h, 0.0, p[1].min(q[1]) - h],
                    [p[0].max(q[0]) + h, WALL_HEIGHT, p[1].max(q[1]) + h],
                )
            })
            .collect();
        self.push(Category::Wall, None, parts)
    }

    /// Add a one-box object: footprint centre `(cx, cz)`, size, vertical range, yaw.
    #[allow(clippy::too_many_arguments)]
    pub fn object(
        &mut self,
        category: Category,
        room: Option<u32>,
        center: [f32; 2],
        size: [f32; 2],
        y: [f32; 2],
        yaw: f32,
    ) -> u32 {
        let b = OrientedBox::on_floor(center[0], center[1], size[0], size[1], y[0], y[1], yaw);
        self.push(category, room, vec![b])
    }

    /// Add an object made of several boxes.
    pub fn object_parts(
        &mut self,
        category: Category,
        room: Option<u32>,
        parts: Vec<OrientedBox>,
    ) -> u32 {
        self.push(category, room, parts)
    }

    /// Finish: adds the ceiling over the footprint.
    pub fn build(mut self) -> House {
        let f = self.footprint;
        let ceiling = OrientedBox::from_min_max(
            [f.min[0], WALL_HEIGHT, f.min[1]],
            [f.max[0], WALL_HEIGHT + 0.05, f.max[1]],
        );
        self.push(Category::Ceiling, None, vec![ceiling]);
        House {
            version: HOUSE_FORMAT_VERSION,
            scene_id: scene_id(self.seed),
            seed: self.seed,
            footprint: f,
            wall_height: WALL_HEIGHT,
            rooms: self.rooms,
            objects: self.objects,
        }
    }
}

/// Instance ids of the interesting objects of [`sample_house`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleIds {
    /// Sofa in the living room (rotated 0.3 rad).
    pub sofa: u32,
    /// Table in the living room.
    pub table_living: u32,
    /// Small table in the bedroom corner.
    pub table_bedroom: u32,
    /// Bed in the bedroom.
    pub bed: u32,
    /// Toilet in the walled-off bathroom (unreachable).
    pub toilet: u32,
    /// Rug (0–2 cm high): does not block.
    pub rug: u32,
    /// Hanging lamp (1.8–2.0 m): does not block.
    pub lamp: u32,
}

/// A 10 m × 6 m house: living room `[0,5]×[0,6]`, bedroom `[5,10]×[0,4]` reached through a
/// 1 m door in the wall `x = 5` (`z` in 1.5..2.5), and a bathroom `[5,10]×[4,6]` walled off
/// from everything (no door), holding the only toilet, 0.25 m behind the bedroom's wall (so
/// bedroom cells within 1 m of it see only the wall).
pub fn sample_house(seed: u64) -> (House, SampleIds) {
    let mut b = HouseBuilder::new(seed, Rect::new([0.0, 0.0], [10.0, 6.0]));
    let living = b.room(RoomKind::LivingRoom, Rect::new([0.0, 0.0], [5.0, 6.0]));
    let bedroom = b.room(RoomKind::Bedroom, Rect::new([5.0, 0.0], [10.0, 4.0]));
    let bath = b.room(RoomKind::Bathroom, Rect::new([5.0, 4.0], [10.0, 6.0]));
    b.wall([0.0, 0.0], [10.0, 0.0], None);
    b.wall([10.0, 0.0], [10.0, 6.0], None);
    b.wall([0.0, 6.0], [10.0, 6.0], None);
    b.wall([0.0, 0.0], [0.0, 6.0], None);
    b.wall([5.0, 0.0], [5.0, 6.0], Some((1.5, 2.5)));
    b.wall([5.0, 4.0], [10.0, 4.0], None);
    let sofa = b.object(
        Category::Sofa,
        Some(living),
        [2.0, 1.0],
        [2.0, 0.9],
        [0.0, 0.8],
        0.3,
    );
    let table_living = b.object(
        Category::Table,
        Some(living),
        [2.5, 4.2],
        [1.2, 0.8],
        [0.0, 0.75],
        0.0,
    );
    let rug = b.object(
        Category::Misc,
        Some(living),
        [1.0, 3.0],
        [1.0, 1.0],
        [0.0, 0.02],
        0.0,
    );
    let lamp = b.object(
        Category::Lighting,
        Some(living),
        [3.5, 2.5],
        [0.4, 0.4],
        [1.8, 2.0],
        0.0,
    );
    let bed = b.object(
        Category::Bed,
        Some(bedroom),
        [8.5, 2.0],
        [2.0, 1.6],
        [0.0, 0.6],
        0.0,
    );
    let table_bedroom = b.object(
        Category::Table,
        Some(bedroom),
        [9.5, 0.5],
        [0.6, 0.6],
        [0.0, 0.7],
        0.0,
    );
    let toilet = b.object(
        Category::Toilet,
        Some(bath),
        [9.4, 4.5],
        [0.7, 0.4],
        [0.0, 0.45],
        0.0,
    );
    let ids = SampleIds {
        sofa,
        table_living,
        table_bedroom,
        bed,
        toilet,
        rug,
        lamp,
    };
    (b.build(), ids)
}
