//! Success and SPL (Sec. III-B "Task completion"; Anderson et al. 2018), and the visibility
//! pixel test shared with the stop checker.
//!
//! Success = the agent called stop (intentionality) AND it is within
//! [`SUCCESS_DISTANCE`] (floor plane, to the footprint) of a target instance (proximity) AND
//! at least one pixel of a target instance is seen in at least one of the 4 look-around views
//! (visibility).

use crate::labels::Category;
use crate::nav::{InstanceGoal, SUCCESS_DISTANCE};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Success weighted by path length: `S · l / max(p, l)`, `l` the shortest path length at the
/// start and `p` the length walked. 0 on failure; 1 for a success with `l = 0`.
pub fn spl(success: bool, shortest: f32, walked: f32) -> f32 {
    if !success {
        return 0.0;
    }
    let m = walked.max(shortest);
    if m <= 0.0 { 1.0 } else { shortest / m }
}

/// Number of pixels of an instance-id frame whose instance has category `category`
/// (`categories` indexed by instance id, as [`crate::scene::House::instance_categories`]).
pub fn count_category_pixels(
    instance: &[u32],
    categories: &[Option<Category>],
    category: Category,
) -> usize {
    instance
        .iter()
        .filter(|&&id| categories.get(id as usize).copied().flatten() == Some(category))
        .count()
}

/// Like [`count_category_pixels`], counting only pixels whose depth is in `(0, max_depth]`
/// (`depth` the frame's z-depth, same length as `instance`).
pub fn count_category_pixels_within(
    instance: &[u32],
    depth: &[f32],
    categories: &[Option<Category>],
    category: Category,
    max_depth: f32,
) -> usize {
    instance
        .iter()
        .zip(depth)
        .filter(|&(&id, &d)| {
            d > 0.0
                && d <= max_depth
                && categories.get(id as usize).copied().flatten() == Some(category)
        })
        .count()
}

/// Smallest floor-plane distance from `p` to the footprint of any of the instances (`+∞` for
/// none).
pub fn distance_to_instances(instances: &[InstanceGoal], p: Vector2<f32>) -> f32 {
    instances
        .iter()
        .map(|i| i.footprint_distance(p.x, p.y))
        .fold(f32::INFINITY, f32::min)
}

/// Proximity rule: within [`SUCCESS_DISTANCE`] of the footprint of one of the instances.
pub fn within_success_distance(instances: &[InstanceGoal], p: Vector2<f32>) -> bool {
    distance_to_instances(instances, p) <= SUCCESS_DISTANCE
}

/// Results of one finished episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Episode id.
    pub episode_id: String,
    /// Target category name.
    pub object_category: String,
    /// Success (stop called, proximity, visibility).
    pub success: bool,
    /// SPL.
    pub spl: f32,
    /// Actions taken (including the final stop).
    pub steps: u32,
    /// Floor-plane length walked, metres.
    pub path_length: f32,
    /// Shortest path length at the start (the episode's `geodesic_distance`), metres.
    pub shortest_path_length: f32,
    /// Geodesic distance to the closest target's success region at the end, metres.
    pub final_distance_to_goal: f32,
    /// Actions whose move was stopped or deflected by an obstacle.
    pub collisions: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spl_formula() {
        assert_eq!(spl(false, 5.0, 5.0), 0.0);
        assert_eq!(spl(true, 5.0, 5.0), 1.0);
        assert!((spl(true, 5.0, 10.0) - 0.5).abs() < 1e-6);
        assert_eq!(spl(true, 5.0, 4.0), 1.0);
        assert_eq!(spl(true, 0.0, 0.0), 1.0);
    }

    #[test]
    fn pixel_counts_use_the_category_table() {
        let table = vec![
            None,
            Some(Category::Wall),
            Some(Category::Bed),
            Some(Category::Bed),
        ];
        let ids = [0, 1, 2, 3, 3, 9];
        assert_eq!(count_category_pixels(&ids, &table, Category::Bed), 3);
        assert_eq!(count_category_pixels(&ids, &table, Category::Sofa), 0);
        let depth = [0.0, 1.0, 0.5, 2.0, 0.0, 1.0];
        assert_eq!(
            count_category_pixels_within(&ids, &depth, &table, Category::Bed, 1.0),
            1
        );
    }
}
