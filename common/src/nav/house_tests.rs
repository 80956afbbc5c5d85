//! Navigation on generated houses: every house is connected.

use super::*;
use crate::scene::generate;
use proptest::prelude::*;
use std::collections::BTreeSet;

/// Components with navigable cells inside a room's rectangle.
fn components_in(grid: &NavGrid, rect: &crate::geom::Rect) -> BTreeSet<u32> {
    grid.navigable_cells()
        .into_iter()
        .filter(|&i| {
            let c = grid.center_of(i);
            rect.contains(c.x, c.y)
        })
        .filter_map(|i| grid.component_of(i))
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    /// Every room of a valid start type has navigable floor, and one connected component
    /// reaches all of them.
    #[test]
    fn every_generated_house_is_connected(seed in 0u64..30_000) {
        let house = generate(seed);
        let grid = NavGrid::build(&house, AGENT_RADIUS);
        let mut common: Option<BTreeSet<u32>> = None;
        for room in house.rooms.iter().filter(|r| r.kind.is_valid_start()) {
            let comps = components_in(&grid, &room.rect);
            prop_assert!(!comps.is_empty(), "house {seed}: room {} ({}) has no navigable floor", room.id, room.kind.name());
            common = Some(match common {
                None => comps,
                Some(c) => c.intersection(&comps).copied().collect(),
            });
            prop_assert!(
                common.as_ref().is_some_and(|c| !c.is_empty()),
                "house {seed}: room {} ({}) is not connected to the rooms before it", room.id, room.kind.name()
            );
        }
    }
}
