//! Tests of the navigation grid, distance fields and motion on the hand-made sample house.

use super::grid::is_obstacle;
use super::testing::{SampleIds, sample_house};
use super::*;
use crate::geom::{Pose, forward, right};
use crate::labels::Category;
use crate::scene::House;
use nalgebra::Vector2;
use proptest::prelude::*;

fn setup() -> (House, SampleIds, NavGrid) {
    let (house, ids) = sample_house(7);
    let grid = NavGrid::build(&house, AGENT_RADIUS);
    (house, ids, grid)
}

fn center_of(house: &House, id: u32) -> Vector2<f32> {
    InstanceGoal::from_object(house.object(id).unwrap())
        .unwrap()
        .center
}

#[test]
fn grid_matches_brute_force_definition() {
    let (house, _, grid) = setup();
    let mut navigable = 0;
    for i in 0..grid.len() {
        let c = grid.center_of(i);
        let on_floor = house.rooms.iter().any(|r| r.rect.contains(c.x, c.y));
        let clear = house
            .objects
            .iter()
            .flat_map(|o| &o.parts)
            .filter(|p| is_obstacle(p))
            .all(|p| p.footprint_distance(c.x, c.y) > AGENT_RADIUS);
        assert_eq!(
            grid.is_navigable_index(i),
            on_floor && clear,
            "cell {i} at {c:?}"
        );
        navigable += usize::from(on_floor && clear);
    }
    assert_eq!(grid.navigable_count(), navigable);
    assert!(navigable > 1000);
}

#[test]
fn obstacles_block_but_rugs_and_lamps_do_not() {
    let (house, ids, grid) = setup();
    // On top of the sofa, the bed and inside walls: not navigable.
    for id in [ids.sofa, ids.bed, ids.table_living] {
        let c = center_of(&house, id);
        assert!(!grid.is_navigable_xz(c.x, c.y), "instance {id}");
    }
    assert!(!grid.is_navigable_xz(5.0, 0.8));
    assert!(!grid.is_navigable_xz(3.0, 0.05 + AGENT_RADIUS - 0.03));
    assert!(grid.is_navigable_xz(3.0, 0.05 + AGENT_RADIUS + 0.06));
    // Rug (2 cm high) and hanging lamp (1.8–2.0 m) do not block.
    for id in [ids.rug, ids.lamp] {
        let c = center_of(&house, id);
        assert!(grid.is_navigable_xz(c.x, c.y), "instance {id}");
    }
    // The door is passable, outside the house is not.
    assert!(grid.is_navigable_xz(5.0, 2.0));
    assert!(!grid.is_navigable_xz(-0.1, 2.0));
    assert!(!grid.is_navigable_xz(100.0, 2.0));
    // A rotated box: a point past the axis-aligned half-size but inside the rotated box.
    let sofa = house.object(ids.sofa).unwrap().parts[0];
    let f = sofa.footprint();
    let corner = f[2];
    let inside = Vector2::new(sofa.center[0], sofa.center[2])
        + (corner - Vector2::new(sofa.center[0], sofa.center[2])) * 0.95;
    assert!(!grid.is_navigable_xz(inside.x, inside.y));
}

#[test]
fn components_separate_the_walled_off_bathroom() {
    let (_, _, grid) = setup();
    let living = grid.component_at(1.0, 5.0).unwrap();
    let bedroom = grid.component_at(7.0, 3.5).unwrap();
    let bath = grid.component_at(7.0, 5.0).unwrap();
    assert_eq!(living, bedroom);
    assert_ne!(living, bath);
    assert_eq!(grid.largest_component(), Some(living));
    assert!(grid.component_size(living) > grid.component_size(bath));
    assert_eq!(grid.component_at(5.0, 0.8), None);
}

#[test]
fn snap_finds_the_nearest_navigable_cell() {
    let (house, ids, grid) = setup();
    let c = center_of(&house, ids.bed);
    let s = grid.snap_to_navigable(c.x, c.y, None).unwrap();
    assert!(grid.is_navigable_xz(s.x, s.y));
    let best = grid
        .navigable_cells()
        .into_iter()
        .map(|i| (grid.center_of(i) - c).norm())
        .fold(f32::INFINITY, f32::min);
    assert!(((s - c).norm() - best).abs() < 1e-5);
    // Restricted to the living room's component from inside the bathroom.
    let living = grid.component_at(1.0, 5.0).unwrap();
    let s = grid.snap_to_navigable(7.0, 5.0, Some(living)).unwrap();
    assert_eq!(grid.component_at(s.x, s.y), Some(living));
}

#[test]
fn geodesic_is_never_below_euclidean_and_unreachable_is_infinite() {
    let (house, ids, grid) = setup();
    let goal = grid.index_of(8.0, 3.5).unwrap();
    let field = DistanceField::from_goals(&grid, &[goal]);
    let g = grid.center_of(goal);
    let living = grid.component_at(1.0, 5.0).unwrap();
    for i in grid.navigable_cells().into_iter().step_by(7) {
        let d = field.at_index(i);
        if grid.component_of(i) == Some(living) {
            assert!(d >= (grid.center_of(i) - g).norm() - 1e-4, "cell {i}");
        } else {
            assert!(d.is_infinite());
        }
    }
    // Through the door: from the living room the path is much longer than the crow flies.
    let d = field.distance_at(4.0, 3.7);
    assert!(d > (Vector2::new(4.0, 3.7) - g).norm() + 0.5, "{d}");
    // The toilet is only reachable from the bathroom.
    let toilet = InstanceGoal::of_category(&house, Category::Toilet);
    let tf = DistanceField::to_success_region(&grid, &toilet);
    assert!(tf.distance_at(1.0, 5.0).is_infinite());
    assert!(tf.distance_at(6.0, 5.0).is_finite());
    // Geodesic distance to an instance centre.
    let bed = InstanceGoal::from_object(house.object(ids.bed).unwrap()).unwrap();
    let cf = DistanceField::to_instance_center(&grid, &bed);
    for i in grid.navigable_cells().into_iter().step_by(11) {
        let d = cf.at_index(i);
        if d.is_finite() {
            assert!(d >= (grid.center_of(i) - bed.center).norm() - 1e-4);
        }
    }
}

#[test]
fn success_region_and_shortest_path() {
    let (house, _, grid) = setup();
    let beds = InstanceGoal::of_category(&house, Category::Bed);
    let field = DistanceField::to_success_region(&grid, &beds);
    for i in beds[0].success_cells(&grid) {
        assert_eq!(field.at_index(i), 0.0);
    }
    let from = Vector2::new(1.0, 5.0);
    let path = field.shortest_path(&grid, from).unwrap();
    let end = *path.last().unwrap();
    assert!(beds[0].footprint_distance(end.x, end.y) <= SUCCESS_DISTANCE);
    let mut len = 0.0;
    for w in path.windows(2).skip(1) {
        let (a, b) = (
            grid.index_of(w[0].x, w[0].y).unwrap(),
            grid.index_of(w[1].x, w[1].y).unwrap(),
        );
        assert!(grid.can_step(a, b));
        len += (w[1] - w[0]).norm();
    }
    let start_cell = grid.index_of(from.x, from.y).unwrap();
    assert!((len - field.at_index(start_cell)).abs() < 1e-3, "{len}");
    // Bilinear query at a cell centre equals the cell value.
    let c = grid.center_of(start_cell);
    assert!((field.distance_at(c.x, c.y) - field.at_index(start_cell)).abs() < 1e-3);
    // Unreachable start.
    assert!(field.shortest_path(&grid, Vector2::new(7.0, 5.0)).is_none());
}

#[test]
fn spatial_action_moves_at_most_one_step() {
    let (_, _, grid) = setup();
    let pose = Pose::new(1.0, 5.0, 0.0);
    let out = move_toward(&grid, &pose, Vector2::new(3.0, 5.0));
    assert!((out.moved - STEP_SIZE).abs() < 1e-4 && !out.collided);
    assert!(
        (out.pose.position[0] - 1.25).abs() < 1e-4 && (out.pose.position[2] - 5.0).abs() < 1e-4
    );
    // The agent now faces +x.
    let f = forward(out.pose.heading);
    assert!((f.x - 1.0).abs() < 1e-5);
    let out = move_toward(&grid, &pose, Vector2::new(1.1, 5.0));
    assert!((out.moved - 0.1).abs() < 1e-4);
    assert!((out.pose.position[0] - 1.1).abs() < 1e-4);
}

#[test]
fn walking_into_a_wall_stops_and_diagonal_slides() {
    let (_, _, grid) = setup();
    // Straight at the south wall of the bedroom from 0.3 m: blocked quickly.
    let pose = Pose::new(7.0, 0.3, 0.0); // heading 0 faces -z, toward the wall at z = 0
    assert!(grid.is_navigable_xz(7.0, 0.3));
    let out = move_forward(&grid, &pose, STEP_SIZE);
    assert!(out.collided && out.moved < 0.125, "{out:?}");
    assert!(grid.is_navigable_xz(out.pose.position[0], out.pose.position[2]));
    // Diagonally at it: slides along +x.
    let out = move_toward(&grid, &pose, Vector2::new(7.5, -0.2));
    assert!(out.collided);
    assert!(out.pose.position[0] > 7.1, "{out:?}");
    assert!(out.pose.position[2] < 0.3);
    assert!(grid.is_navigable_xz(out.pose.position[0], out.pose.position[2]));
}

#[test]
fn sparse_actions_turn_right_and_look_around_turns_in_place() {
    let (_, _, grid) = setup();
    let pose = Pose::new(2.0, 5.0, 0.4);
    let out = move_sparse(&grid, &pose, 2);
    let f = forward(out.pose.heading);
    let r = right(pose.heading);
    assert!((f - r).norm() < 1e-5);
    assert!((out.moved - STEP_SIZE).abs() < 1e-4);
    let straight = move_sparse(&grid, &pose, 0);
    assert!((straight.pose.heading - pose.heading).abs() < 1e-6);
    let views = look_around(&pose);
    for (i, v) in views.iter().enumerate() {
        assert_eq!(v.position, pose.position);
        let d = crate::geom::wrap_angle(
            v.heading - pose.heading - i as f32 * std::f32::consts::FRAC_PI_2,
        );
        assert!(d.abs() < 1e-5);
    }
}

#[derive(Debug, Clone)]
enum TestAction {
    Toward(f32, f32),
    Sparse(u8),
}

fn action() -> impl Strategy<Value = TestAction> {
    prop_oneof![
        (-1.0f32..1.0, -1.0f32..1.0).prop_map(|(x, z)| TestAction::Toward(x, z)),
        (0u8..8).prop_map(TestAction::Sparse),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]
    #[test]
    fn motion_never_leaves_navigable_space(start in 0usize..100_000, actions in prop::collection::vec(action(), 1..60)) {
        let (_, _, grid) = setup();
        let cells = grid.navigable_cells();
        let c = grid.center_of(cells[start % cells.len()]);
        let comp = grid.component_at(c.x, c.y);
        let mut pose = Pose::new(c.x, c.y, 0.0);
        for a in actions {
            let out = match a {
                TestAction::Toward(dx, dz) => move_toward(&grid, &pose, pose.xz() + Vector2::new(dx, dz)),
                TestAction::Sparse(k) => move_sparse(&grid, &pose, k),
            };
            prop_assert!(out.moved <= STEP_SIZE + 1e-4);
            prop_assert!(grid.is_navigable_xz(out.pose.position[0], out.pose.position[2]));
            prop_assert_eq!(grid.component_at(out.pose.position[0], out.pose.position[2]), comp);
            pose = out.pose;
        }
    }
}

#[test]
fn success_regions_do_not_reach_through_walls() {
    let (house, ids, grid) = setup();
    let toilet = InstanceGoal::from_object(house.object(ids.toilet).unwrap()).unwrap();
    let near = toilet.cells_within(&grid, SUCCESS_DISTANCE);
    let success = toilet.success_cells(&grid);
    let bath = grid.component_at(7.0, 5.0).unwrap();
    // Some bedroom cells are within 1 m (through the wall) but none of them is a goal.
    let comps: std::collections::BTreeSet<_> = near.iter().map(|&i| grid.component_of(i)).collect();
    assert!(
        near.iter().any(|&i| grid.component_of(i) != Some(bath)),
        "{comps:?} {bath} {:?} {:?}",
        toilet.parts,
        grid.component_at(9.4, 3.7)
    );
    assert!(!success.is_empty());
    assert!(success.iter().all(|&i| grid.component_of(i) == Some(bath)));
    assert!(grid.line_of_sight(Vector2::new(6.0, 5.0), Vector2::new(6.0, 4.6), 0.0));
    assert!(!grid.line_of_sight(Vector2::new(6.0, 3.5), Vector2::new(6.0, 4.6), 0.0));
    // The rug and the sofa do not block the view, walls do; through the door they do not.
    assert!(grid.line_of_sight(Vector2::new(0.5, 0.5), Vector2::new(4.0, 2.0), 0.0));
    assert!(grid.line_of_sight(Vector2::new(4.0, 2.0), Vector2::new(6.0, 2.0), 0.0));
    assert!(!grid.line_of_sight(Vector2::new(4.0, 0.8), Vector2::new(6.0, 0.8), 0.0));
}

#[test]
fn closest_footprint_point_of_rotated_boxes() {
    let (house, ids, _) = setup();
    let sofa = house.object(ids.sofa).unwrap().parts[0];
    for (x, z) in [(0.0, 0.0), (3.5, 2.5), (2.0, 1.0), (1.0, 3.0), (4.0, -1.0)] {
        let p = Vector2::new(x, z);
        let q = geodesic::closest_footprint_point(&sofa, p);
        assert!(sofa.footprint_distance(q.x, q.y) < 1e-4);
        assert!(((q - p).norm() - sofa.footprint_distance(x, z)).abs() < 1e-4);
    }
}

#[test]
fn smoothed_paths_are_shorter_walkable_and_end_in_the_goal() {
    let (house, _, grid) = setup();
    let beds = InstanceGoal::of_category(&house, Category::Bed);
    let field = DistanceField::to_success_region(&grid, &beds);
    for from in [
        Vector2::new(1.0, 5.0),
        Vector2::new(0.5, 0.5),
        Vector2::new(4.4, 2.0),
    ] {
        let raw = field.shortest_path(&grid, from).unwrap();
        let smooth = field.smoothed_path(&grid, from).unwrap();
        assert_eq!(smooth[0], raw[0]);
        assert_eq!(smooth.last(), raw.last());
        let (ls, lr) = (geodesic::path_length(&smooth), geodesic::path_length(&raw));
        assert!(ls <= lr + 1e-4 && ls >= (*raw.last().unwrap() - from).norm() - 1e-4);
        for w in smooth.windows(2) {
            assert!(geodesic::straight_line_walkable(&grid, w[0], w[1]));
        }
        // Fewer corners than cells.
        assert!(smooth.len() < raw.len() || raw.len() <= 2);
    }
    // Through the wall is not walkable, through the door is.
    assert!(!geodesic::straight_line_walkable(
        &grid,
        Vector2::new(4.0, 0.8),
        Vector2::new(6.0, 0.8)
    ));
    assert!(geodesic::straight_line_walkable(
        &grid,
        Vector2::new(4.0, 2.0),
        Vector2::new(6.0, 2.0)
    ));
}
