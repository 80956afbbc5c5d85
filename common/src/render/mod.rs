//! First-person sensors with Habitat's conventions: z-depth, instance ids and colour from a
//! pinhole [`Camera`] on an agent [`Pose`](crate::geom::Pose).
//!
//! Two renderers with the same interface:
//! - [`Rasterizer`], a scanline z-buffer rasterizer of box faces (the fast one, for training);
//! - [`RayCaster`], an exact ray caster (the reference the rasterizer is tested against).
//!
//! Both see a box where a pixel-centre ray *enters* it at a z-depth of at least [`NEAR`].
//! Semantics are instance ids; [`House::instance_categories`](crate::scene::House::instance_categories)
//! maps them to categories ([`Frame::categories`]). [`test_scene`] builds hand-made houses for
//! tests and benchmarks.

mod boxes;
mod camera;
mod raster;
mod raycast;
mod shade;
pub mod test_scene;

pub use camera::{Camera, Frame, NEAR, View};
pub use raster::Rasterizer;
pub use raycast::RayCaster;

#[cfg(test)]
mod tests;
