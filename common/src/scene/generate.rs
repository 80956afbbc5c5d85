//! House generation: plan, shell, furniture, then a reachability check; a failed draw is
//! retried with a seed derived deterministically from the house seed.

use super::furnish::Furnisher;
use super::layout::{self, Plan};
use super::validate::{reachability, validate};
use super::{House, HOUSE_FORMAT_VERSION, Object, Room, RoomKind, rooms_private as pv, rooms_public as pb, scene_id, shell};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64 finaliser: decorrelates derived seeds.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed of sub-stream `k` of `seed`.
pub(crate) fn derive(seed: u64, k: u64) -> u64 {
    mix(seed ^ mix(k.wrapping_add(0x5151_5151)))
}

/// Number of furnishing draws tried per floor plan before drawing another plan.
const FURNISH_TRIES: u64 = 4;

/// Generate the house of a seed: 40–200 m², 4–12 rooms, every room and every target
/// reachable. Deterministic: the same seed gives the same house.
pub fn generate(seed: u64) -> House {
    let mut attempt = 0u64;
    loop {
        let plan_seed = derive(seed, attempt);
        attempt += 1;
        let mut rng = ChaCha8Rng::seed_from_u64(plan_seed);
        let Some(plan) = layout::plan(&mut rng) else {
            tracing::debug!(seed, attempt, "floor plan draw failed; retrying");
            continue;
        };
        for k in 0..FURNISH_TRIES {
            let house = assemble(seed, &plan, derive(plan_seed, 1000 + k));
            let reach = reachability(&house);
            if reach.ok() {
                match validate(&house) {
                    Ok(()) => return house,
                    Err(e) => tracing::debug!(seed, attempt, "generated house invalid: {e}"),
                }
            } else {
                tracing::debug!(seed, attempt, k, ?reach.unreachable_rooms, ?reach.unreachable_targets, "unreachable; refurnishing");
            }
        }
    }
}

/// Build the shell and furnish every room of a plan.
fn assemble(seed: u64, plan: &Plan, furnish_seed: u64) -> House {
    let mut protos = shell::build(plan);
    let has_dining = plan.rooms.iter().any(|r| r.1 == RoomKind::DiningRoom);
    for room in 0..plan.rooms.len() {
        let mut rng = ChaCha8Rng::seed_from_u64(derive(furnish_seed, room as u64));
        let mut f = Furnisher::new(&mut rng, plan, room);
        match plan.rooms[room].1 {
            RoomKind::Bedroom => pv::bedroom(&mut f),
            RoomKind::Bathroom => pv::bathroom(&mut f),
            RoomKind::Closet => pv::closet(&mut f),
            RoomKind::Office => pv::office(&mut f),
            RoomKind::LaundryRoom => pv::laundry(&mut f),
            RoomKind::Hallway => pv::hallway(&mut f),
            RoomKind::LivingRoom => pb::living(&mut f, false),
            RoomKind::FamilyRoom => pb::living(&mut f, true),
            RoomKind::DiningRoom => pb::dining(&mut f),
            RoomKind::Kitchen => pb::kitchen(&mut f, has_dining),
        }
        protos.append(&mut f.out);
    }
    let objects = protos
        .into_iter()
        .enumerate()
        .map(|(i, (category, room, parts))| Object { instance_id: i as u32 + 1, category, room, parts })
        .collect();
    House {
        version: HOUSE_FORMAT_VERSION,
        scene_id: scene_id(seed),
        seed,
        footprint: plan.footprint,
        wall_height: plan.wall_height,
        rooms: plan
            .rooms
            .iter()
            .enumerate()
            .map(|(i, (rect, kind))| Room { id: i as u32, kind: *kind, rect: *rect })
            .collect(),
        objects,
    }
}
