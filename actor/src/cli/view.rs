//! `actor view`: pictures of one house: top-down in the mpcat40 palette with room names, and a
//! first-person colour / depth / semantic view from a pose.

use anyhow::Context;
use sscnav_common::geom::Pose;
use sscnav_common::render::{Camera, Frame, Rasterizer, test_scene};
use sscnav_common::scene::House;
use sscnav_common::viz;
use std::path::PathBuf;

/// Which house to use (shared by the commands that render one house).
#[derive(Debug, Clone, clap::Args)]
pub struct HouseChoice {
    /// Seed of a generated house (`sscnav_common::scene::generate`).
    #[arg(long, conflicts_with_all = ["house", "test_scene", "test_room"])]
    pub house_seed: Option<u64>,
    /// Size preset of the generated house (`default`, or `large`: Matterport3D-scale).
    #[arg(long, default_value = "default")]
    pub house_size: sscnav_common::scene::HouseSize,
    /// House JSON file (as written by `actor houses export`).
    #[arg(long, conflicts_with = "test_scene")]
    pub house: Option<PathBuf>,
    /// Use the synthetic renderer test house (12 rooms, random boxes) with this seed instead.
    #[arg(long, num_args = 0..=1, default_missing_value = "0", value_name = "SEED")]
    pub test_scene: Option<u64>,
    /// Use the hand-made furnished test room instead (one room, ten objects).
    #[arg(long, conflicts_with_all = ["house", "test_scene"])]
    pub test_room: bool,
    /// Total boxes of the synthetic test house.
    #[arg(long, default_value_t = 3000)]
    pub boxes: usize,
}

impl HouseChoice {
    /// Load or build the chosen house; also returns a one-line description.
    pub fn load(&self) -> anyhow::Result<(House, String)> {
        if let Some(seed) = self.house_seed {
            let id = sscnav_common::scene::HouseId::new(self.house_size, seed);
            return Ok((id.generate(), format!("generated house {id}")));
        }
        if let Some(path) = &self.house {
            let house = House::load(path)?;
            let desc = format!("house {} from {}", house.scene_id, path.display());
            return Ok((house, desc));
        }
        if self.test_room {
            return Ok((test_scene::room(), "hand-made test room".into()));
        }
        if let Some(seed) = self.test_scene {
            let house = test_scene::stress(seed, self.boxes);
            return Ok((
                house,
                format!("synthetic test house (seed {seed}, {} boxes)", self.boxes),
            ));
        }
        anyhow::bail!(
            "choose a house: --house-seed S, --house FILE, --test-scene [SEED] or --test-room"
        )
    }
}

/// Arguments of `actor view`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The house.
    #[command(flatten)]
    pub house: HouseChoice,
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Camera x in metres (default: a free spot near the centre of the largest room).
    #[arg(long, requires = "z", allow_hyphen_values = true)]
    pub x: Option<f32>,
    /// Camera z in metres.
    #[arg(long, requires = "x", allow_hyphen_values = true)]
    pub z: Option<f32>,
    /// Heading in degrees (0 faces −z, 90 faces −x; default: the heading that shows the most
    /// categories).
    #[arg(long, allow_hyphen_values = true)]
    pub heading: Option<f32>,
    /// First-person image width in pixels.
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// First-person image height in pixels.
    #[arg(long, default_value_t = 120)]
    pub height: usize,
    /// Top-down resolution in pixels per metre.
    #[arg(long, default_value_t = 40.0)]
    pub px_per_m: f32,
    /// Segmentation network (`completion-server train-segmentation`'s weights.safetensors,
    /// for frames of `--width × --height`): also write its prediction (`predicted.png`) and
    /// its per-pixel errors against the ground truth (`errors.png`: white = wrong).
    #[arg(long)]
    pub segmentation: Option<PathBuf>,
}

/// The most informative of 16 headings at a spot: the one whose low-resolution view shows the
/// most distinct categories (ties: the larger mean depth).
pub fn best_heading(house: &House, raster: &Rasterizer, x: f32, z: f32) -> f32 {
    let camera = Camera::habitat(40, 30);
    let mut frame = Frame::new(&camera);
    let table = house.instance_categories();
    let mut best = (0usize, 0.0f32, 0.0f32);
    for k in 0..16 {
        let heading = k as f32 * std::f32::consts::TAU / 16.0;
        raster.render(&camera, &Pose::new(x, z, heading), &mut frame, false);
        let mut seen = [false; sscnav_common::labels::NUM_CATEGORIES];
        for c in frame.categories(&table).into_iter().flatten() {
            seen[c.channel()] = true;
        }
        let n = seen.iter().filter(|&&s| s).count();
        let mean = frame.depth.iter().sum::<f32>() / frame.len() as f32;
        if (n, mean) > (best.0, best.1) {
            best = (n, mean, heading);
        }
    }
    best.2
}

/// A free pose near the centre of the largest room, facing along the room's longer side
/// (`actor view` then turns it to [`best_heading`] unless `--heading` is given).
pub fn default_pose(house: &House) -> anyhow::Result<Pose> {
    let room = house
        .rooms
        .iter()
        .max_by(|a, b| a.rect.area().total_cmp(&b.rect.area()))
        .context("the house has no rooms")?;
    let [cx, cz] = room.rect.center();
    let heading = if room.rect.depth() >= room.rect.width() {
        0.0
    } else {
        std::f32::consts::FRAC_PI_2
    };
    // Spiral outwards on a 5 cm lattice for the first spot clear of furniture.
    for ring in 0..60i32 {
        for dx in -ring..=ring {
            for dz in -ring..=ring {
                if dx.abs().max(dz.abs()) != ring {
                    continue;
                }
                let (x, z) = (cx + 0.05 * dx as f32, cz + 0.05 * dz as f32);
                if room.rect.contains(x, z) && test_scene::is_clear(house, x, z, 0.25) {
                    return Ok(Pose::new(x, z, heading));
                }
            }
        }
    }
    anyhow::bail!("no free spot within 3 m of the centre of room {}", room.id)
}

/// Run `actor view`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (house, desc) = args.house.load()?;
    if args.width == 0 || args.height == 0 {
        anyhow::bail!(
            "--width and --height must be positive (got {}x{})",
            args.width,
            args.height
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create output folder {}", args.out.display()))?;
    let raster = Rasterizer::new(&house);
    let mut pose = match (args.x, args.z) {
        (Some(x), Some(z)) => Pose::new(x, z, 0.0),
        _ => default_pose(&house)?,
    };
    pose.heading = match args.heading {
        Some(h) => h.to_radians(),
        None => best_heading(&house, &raster, pose.position[0], pose.position[2]),
    };
    tracing::info!(
        "{desc}: {} rooms, {} objects, {} boxes; pose x={:.2} z={:.2} heading={:.1}°",
        house.rooms.len(),
        house.objects.len(),
        house.box_count(),
        pose.position[0],
        pose.position[2],
        pose.heading.to_degrees()
    );

    let mut td = viz::topdown(&house, args.px_per_m);
    td.draw_pose(&pose, [255, 0, 0]);
    let path = args.out.join("topdown.png");
    viz::save_png(&td.image, &path)?;
    tracing::info!("wrote {} (mpcat40 palette, agent in red)", path.display());

    let camera = Camera::habitat(args.width, args.height);
    let mut frame = Frame::new(&camera);
    raster.render(&camera, &pose, &mut frame, true);
    let path = args.out.join("rgb.png");
    viz::save_png(&viz::frame_rgb(&frame)?, &path)?;
    tracing::info!("wrote {}", path.display());

    let max_seen = frame.depth.iter().copied().fold(0.0f32, f32::max);
    let max_m = ((max_seen * 2.0).ceil() / 2.0).max(0.5);
    let path = args.out.join("depth.png");
    viz::save_png(&viz::depth_image(&frame, max_m)?, &path)?;
    tracing::info!(
        "wrote {} (turbo colormap: 0 m blue … {max_m:.1} m red, black = no hit; nearest {:.2} m)",
        path.display(),
        frame
            .depth
            .iter()
            .copied()
            .filter(|&d| d > 0.0)
            .fold(f32::INFINITY, f32::min)
    );

    let table = house.instance_categories();
    let path = args.out.join("semantic.png");
    viz::save_png(&viz::semantic_image(&frame, &table)?, &path)?;
    let mut seen: Vec<_> = frame.categories(&table).into_iter().flatten().collect();
    seen.sort();
    seen.dedup();
    let names: Vec<&str> = seen.iter().map(|c| c.name()).collect();
    tracing::info!(
        "wrote {} (mpcat40 palette); categories in view: {}",
        path.display(),
        names.join(", ")
    );
    if let Some(weights) = &args.segmentation {
        write_prediction(weights, &camera, &frame, &table, &args.out)?;
    }
    Ok(())
}

/// `predicted.png` and `errors.png` of the segmentation network on `frame`.
fn write_prediction(
    weights: &std::path::Path,
    camera: &Camera,
    frame: &Frame,
    table: &[Option<sscnav_common::labels::Category>],
    out: &std::path::Path,
) -> anyhow::Result<()> {
    use sscnav_common::segmentation::{IGNORE_LABEL, SegConfig, SegNet, labels_of};
    let cfg = SegConfig::new(camera.width, camera.height, Default::default());
    let (net, _vm) = SegNet::load(&cfg, weights)
        .with_context(|| format!("loading the segmentation network {}", weights.display()))?;
    let pred = net
        .predict(camera, &[frame])?
        .pop()
        .context("the network returned no prediction")?;
    let path = out.join("predicted.png");
    viz::save_png(
        &viz::channel_image(frame.width, frame.height, &pred)?,
        &path,
    )?;
    let truth = labels_of(frame, table);
    let (mut wrong, mut scored) = (0usize, 0usize);
    let errors: Vec<u8> = truth
        .iter()
        .zip(&pred)
        .map(|(&t, &p)| {
            if t == IGNORE_LABEL {
                return 0;
            }
            scored += 1;
            wrong += usize::from(t != p);
            if t != p { 255 } else { 0 }
        })
        .collect();
    let img = image::RgbImage::from_fn(frame.width as u32, frame.height as u32, |x, y| {
        let v = errors[y as usize * frame.width + x as usize];
        image::Rgb([v, v, v])
    });
    let epath = out.join("errors.png");
    viz::save_png(&img, &epath)?;
    tracing::info!(
        "wrote {} and {} ({wrong} of {scored} labelled pixels wrong, {:.1} %)",
        path.display(),
        epath.display(),
        100.0 * wrong as f64 / scored.max(1) as f64
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_writes_four_pictures_of_the_test_room() {
        let out = std::env::temp_dir().join(format!("sscnav_view_test_{}", std::process::id()));
        let args = Args {
            house: HouseChoice {
                house_seed: None,
                house_size: Default::default(),
                house: None,
                test_scene: None,
                test_room: true,
                boxes: 3000,
            },
            out: out.clone(),
            x: None,
            z: None,
            heading: None,
            width: 64,
            height: 48,
            px_per_m: 20.0,
            segmentation: None,
        };
        run(args).unwrap();
        for name in ["topdown.png", "rgb.png", "depth.png", "semantic.png"] {
            let img = image::open(out.join(name)).unwrap();
            if name != "topdown.png" {
                assert_eq!((img.width(), img.height()), (64, 48), "{name}");
            }
        }
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn view_of_a_generated_house_sees_its_largest_room() {
        let out = std::env::temp_dir().join(format!("sscnav_view_gen_{}", std::process::id()));
        let choice = HouseChoice {
            house_seed: Some(3),
            house_size: Default::default(),
            house: None,
            test_scene: None,
            test_room: false,
            boxes: 3000,
        };
        let (house, desc) = choice.load().unwrap();
        assert!(desc.contains("proc_3"));
        let pose = default_pose(&house).unwrap();
        let largest = house
            .rooms
            .iter()
            .map(|r| r.rect.area())
            .fold(0.0f32, f32::max);
        let room = house.room_at(pose.position[0], pose.position[2]).unwrap();
        assert_eq!(room.rect.area(), largest);
        // An (untrained) segmentation network for 32×24 frames: its prediction and errors.
        use sscnav_common::segmentation::{SegConfig, SegNet};
        std::fs::create_dir_all(&out).unwrap();
        let weights = out.join("seg.safetensors");
        let (net, vm) =
            SegNet::init_seeded(&SegConfig::new(32, 24, Default::default()), 1).unwrap();
        net.save(&vm, &weights, &Default::default()).unwrap();
        let args = Args {
            house: choice,
            out: out.clone(),
            x: None,
            z: None,
            heading: Some(45.0),
            width: 32,
            height: 24,
            px_per_m: 10.0,
            segmentation: Some(weights),
        };
        run(args).unwrap();
        assert!(out.join("semantic.png").is_file() && out.join("topdown.png").is_file());
        for name in ["predicted.png", "errors.png"] {
            let img = image::open(out.join(name)).unwrap();
            assert_eq!((img.width(), img.height()), (32, 24), "{name}");
        }
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn default_pose_is_free_and_in_the_largest_room() {
        let house = test_scene::room();
        let pose = default_pose(&house).unwrap();
        assert!(
            house.rooms[0]
                .rect
                .contains(pose.position[0], pose.position[2])
        );
        assert!(test_scene::is_clear(
            &house,
            pose.position[0],
            pose.position[2],
            0.25
        ));
    }
}
