//! Colour of a surface point: a plausible material per category, varied per instance, with
//! Lambert-style shading by face normal and deterministic procedural texture from the
//! world-space hit point (no random state: everything is a hash of ids and coordinates).
//!
//! The aim is pictures in which segmentation from RGB-D is learnable but not trivial: colour
//! alone does not give the category (woods, fabrics and whites are shared between several
//! categories, and instances of one category differ), texture and shape help.

use crate::labels::Category;
use crate::scene::{House, RoomKind};
use std::f32::consts::TAU;

/// Surface pattern of a material.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pattern {
    /// Painted plaster: faint low-frequency blotches.
    Paint,
    /// Wood grain stripes.
    Wood,
    /// Wooden floor planks with gaps and per-plank tone.
    Planks,
    /// Square tiles with grout lines, per-tile tone.
    Tiles,
    /// Woven fabric: fine high-frequency noise.
    Fabric,
    /// Glazed ceramics: nearly uniform.
    Ceramic,
    /// Speckled stone (counter tops).
    Stone,
    /// Foliage: strong blotches.
    Leaves,
    /// Brick courses with mortar.
    Bricks,
    /// Plastic / metal / anything else: mild noise.
    Plain,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Material {
    /// Base reflectance 0..1 per channel (already varied per instance).
    base: [f32; 3],
    pattern: Pattern,
    /// Per-instance hash, seeds the texture.
    seed: u32,
    /// Pattern scale factor (tile size, plank direction …) from the instance hash.
    param: f32,
    /// Horizontal direction across the wood grain.
    grain: [f32; 2],
}

/// Material of every instance of a house, indexed by instance id.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Materials {
    by_instance: Vec<Material>,
}

const WOODS: [[f32; 3]; 5] = [
    [0.55, 0.38, 0.22],
    [0.68, 0.50, 0.32],
    [0.40, 0.26, 0.16],
    [0.76, 0.62, 0.44],
    [0.30, 0.20, 0.13],
];

const FABRICS: [[f32; 3]; 8] = [
    [0.72, 0.66, 0.56],
    [0.45, 0.46, 0.48],
    [0.25, 0.32, 0.50],
    [0.34, 0.45, 0.32],
    [0.58, 0.24, 0.22],
    [0.52, 0.40, 0.30],
    [0.82, 0.80, 0.76],
    [0.22, 0.22, 0.24],
];

const PAINTS: [[f32; 3]; 4] = [
    [0.87, 0.85, 0.79],
    [0.84, 0.86, 0.84],
    [0.88, 0.82, 0.74],
    [0.80, 0.83, 0.87],
];

fn pick<const N: usize>(table: &[[f32; 3]; N], h: u32) -> [f32; 3] {
    table[(h as usize) % N]
}

fn material_for(category: Category, room: Option<RoomKind>, instance: u32) -> Material {
    use Category as C;
    let h = hash1(instance.wrapping_mul(0x9E37_79B9) ^ 0x5bd1_e995);
    let h2 = hash1(h);
    let (base, pattern) = match category {
        C::Wall => (pick(&PAINTS, h), Pattern::Paint),
        C::Ceiling => ([0.93, 0.93, 0.92], Pattern::Paint),
        C::Floor => match room {
            Some(RoomKind::Bathroom | RoomKind::Kitchen | RoomKind::LaundryRoom) => {
                let t = [[0.82, 0.82, 0.80], [0.62, 0.64, 0.66], [0.78, 0.72, 0.64]];
                (t[(h % 3) as usize], Pattern::Tiles)
            }
            _ => (pick(&WOODS, h), Pattern::Planks),
        },
        C::Chair
        | C::Table
        | C::Cabinet
        | C::ChestOfDrawers
        | C::Shelving
        | C::Stool
        | C::Door
        | C::Furniture
        | C::Stairs
        | C::Railing
        | C::Beam
        | C::BoardPanel => (pick(&WOODS, h), Pattern::Wood),
        C::Sofa
        | C::Bed
        | C::Cushion
        | C::Curtain
        | C::Towel
        | C::Clothes
        | C::Seating
        | C::Blinds => (pick(&FABRICS, h), Pattern::Fabric),
        C::Toilet | C::Sink | C::Bathtub | C::Shower => ([0.92, 0.93, 0.94], Pattern::Ceramic),
        C::Counter => {
            let t = [[0.62, 0.60, 0.57], [0.25, 0.25, 0.27], [0.85, 0.84, 0.80]];
            (t[(h % 3) as usize], Pattern::Stone)
        }
        C::Fireplace | C::Column => ([0.58, 0.30, 0.22], Pattern::Bricks),
        C::Plant => ([0.20, 0.42, 0.17], Pattern::Leaves),
        C::TvMonitor => ([0.07, 0.07, 0.08], Pattern::Plain),
        C::Appliances => ([0.84, 0.85, 0.86], Pattern::Plain),
        C::Mirror => ([0.70, 0.76, 0.80], Pattern::Ceramic),
        C::Window => ([0.62, 0.76, 0.86], Pattern::Ceramic),
        C::Lighting => ([0.96, 0.92, 0.78], Pattern::Ceramic),
        C::Picture | C::Objects | C::Misc | C::GymEquipment => (hue(unit(h2)), Pattern::Plain),
    };
    // Per-instance variation: overall brightness ±12 %, a slight tint ±4 % per channel.
    let bright = 0.88 + 0.24 * unit(h2);
    let tint: [f32; 3] = std::array::from_fn(|k| 0.96 + 0.08 * unit(hash1(h2 ^ (k as u32 + 1))));
    Material {
        base: std::array::from_fn(|k| (base[k] * bright * tint[k]).min(1.0)),
        pattern,
        seed: h,
        param: unit(hash1(h ^ 0xabcd)),
        grain: {
            let (s, c) = (TAU * unit(hash1(h ^ 0x1234))).sin_cos();
            [c, s]
        },
    }
}

/// A saturated-ish colour from a hue in 0..1.
fn hue(t: f32) -> [f32; 3] {
    let f = |o: f32| 0.45 + 0.35 * (TAU * (t + o)).cos();
    [f(0.0), f(1.0 / 3.0), f(2.0 / 3.0)]
}

/// Fixed light direction (normalised) for the diffuse term.
const LIGHT: [f32; 3] = [0.352_180_3, 0.855_294_9, 0.380_058_2];

impl Materials {
    /// Materials of every instance of a house.
    pub fn new(house: &House) -> Materials {
        let max = house
            .objects
            .iter()
            .map(|o| o.instance_id)
            .max()
            .unwrap_or(0) as usize;
        let mut by_instance = vec![material_for(Category::Misc, None, 0); max + 1];
        for o in &house.objects {
            let room = o
                .room
                .and_then(|r| house.rooms.iter().find(|x| x.id == r))
                .map(|r| r.kind);
            by_instance[o.instance_id as usize] = material_for(o.category, room, o.instance_id);
        }
        Materials { by_instance }
    }

    /// sRGB colour of instance `instance` at world point `p` on a face with world normal `n`.
    pub fn shade(&self, instance: u32, n: [f32; 3], p: [f32; 3]) -> [u8; 3] {
        let Some(m) = self.by_instance.get(instance as usize) else {
            return [255, 0, 255];
        };
        to_srgb(m.base, texture(m, n, p), light_of(n))
    }

    /// [`shade`](Self::shade) of every point of `points`, all on one face (world normal `n`)
    /// of instance `instance`, into `out` (3 bytes a point): the same bytes, with the material
    /// looked up once and one loop per pattern (compiled for AVX2 where the CPU has it).
    pub fn shade_run(&self, instance: u32, n: [f32; 3], points: &mut RunPoints, out: &mut [u8]) {
        let k = points.x.len();
        assert!(
            points.y.len() == k && points.z.len() == k && out.len() == 3 * k,
            "shade_run: {k} x, {} y, {} z, {} bytes",
            points.y.len(),
            points.z.len(),
            out.len()
        );
        let Some(m) = self.by_instance.get(instance as usize) else {
            for px in out.chunks_exact_mut(3) {
                px.copy_from_slice(&[255, 0, 255]);
            }
            return;
        };
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code)]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            unsafe { shade_run_avx2(m, n, points, out) };
            return;
        }
        shade_run_body(m, n, points, out)
    }
}

/// Multiplicative texture factor per channel.
fn texture(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    match m.pattern {
        Pattern::Paint => paint(m, n, p),
        Pattern::Ceramic => ceramic(m, n, p),
        Pattern::Plain => plain(m, n, p),
        Pattern::Fabric => fabric(m, n, p),
        Pattern::Wood => wood(m, n, p),
        Pattern::Planks => planks(m, n, p),
        Pattern::Tiles => tiles(m, n, p),
        Pattern::Stone => stone(m, n, p),
        Pattern::Leaves => leaves(m, n, p),
        Pattern::Bricks => bricks(m, n, p),
    }
}

/// A grey factor.
#[inline(always)]
fn g(v: f32) -> [f32; 3] {
    [v, v, v]
}

/// In-plane coordinates of the face: (x, z) on horizontal faces, (along, y) on vertical ones.
#[inline(always)]
fn in_plane(n: [f32; 3], p: [f32; 3]) -> (f32, f32) {
    if n[1].abs() >= 0.5 {
        (p[0], p[2])
    } else {
        (n[0] * p[2] - n[2] * p[0], p[1])
    }
}

/// Value noise of the face's in-plane coordinates at frequency `k`.
#[inline(always)]
fn nz(n: [f32; 3], p: [f32; 3], k: f32, seed: u32) -> f32 {
    let (a, b) = in_plane(n, p);
    noise2([a * k, b * k], seed)
}

#[inline(always)]
fn paint(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    g(0.97 + 0.06 * nz(n, p, 1.5, m.seed))
}

#[inline(always)]
fn ceramic(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    g(0.98 + 0.04 * nz(n, p, 4.0, m.seed))
}

#[inline(always)]
fn plain(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    g(0.95 + 0.1 * nz(n, p, 3.0, m.seed))
}

#[inline(always)]
fn fabric(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    let s = m.seed;
    let fine = cell_noise([p[0] * 45.0, p[1] * 45.0, p[2] * 45.0], s);
    let coarse = nz(n, p, 4.0, s ^ 7);
    g(0.84 + 0.16 * fine + 0.08 * coarse)
}

#[inline(always)]
fn wood(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    let (a, b) = in_plane(n, p);
    let across = p[0] * m.grain[0] + p[2] * m.grain[1] + 0.6 * p[1];
    let warp = noise2([a * 1.7, b * 4.0], m.seed);
    let ring = wave(across * 11.0 + 2.5 * warp);
    let v = 0.80 + 0.22 * ring * ring;
    [v, v * 0.97, v * 0.93]
}

#[inline(always)]
fn planks(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    const W: f32 = 0.16;
    let s = m.seed;
    let (u, v) = if m.param < 0.5 {
        (p[0], p[2])
    } else {
        (p[2], p[0])
    };
    let i = ffloor(u / W);
    let off = unit(hash3(i as i32, 0, 0, s)) * 1.3;
    let j = ffloor((v + off) / 1.3);
    let tone = 0.82 + 0.24 * unit(hash3(i as i32, j as i32, 1, s));
    let fu = u / W - i;
    let fv = (v + off) / 1.3 - j;
    let gap = n[1].abs() >= 0.5 && (fu < 0.04 || fv < 0.006);
    let grain = wave(u * 55.0 + 3.0 * noise2([u * 8.0, v * 0.7], s));
    let val = tone * (0.92 + 0.1 * grain) * if gap { 0.55 } else { 1.0 };
    [val, val * 0.97, val * 0.93]
}

#[inline(always)]
fn tiles(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    let size = 0.2 + 0.2 * m.param;
    let (fx, fz) = (p[0] / size, p[2] / size);
    let (ix, iz) = (ffloor(fx), ffloor(fz));
    let grout_w = 0.012 / size;
    let grout = (fx - ix) < grout_w || (fz - iz) < grout_w;
    if grout && n[1].abs() >= 0.5 {
        g(0.55)
    } else {
        g(0.93 + 0.1 * unit(hash3(ix as i32, iz as i32, 2, m.seed)))
    }
}

#[inline(always)]
fn stone(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    let s = m.seed;
    let sp = cell_noise([p[0] * 30.0, p[1] * 30.0, p[2] * 30.0], s);
    let blot = nz(n, p, 3.0, s ^ 3);
    g(0.82 + 0.3 * sp * sp * sp + 0.08 * blot)
}

#[inline(always)]
fn leaves(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    let v = nz(n, p, 14.0, m.seed);
    [0.6 + 0.7 * v, 0.55 + 0.8 * v, 0.6 + 0.5 * v]
}

#[inline(always)]
fn bricks(m: &Material, n: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    const H: f32 = 0.075;
    const L: f32 = 0.22;
    let row = ffloor(p[1] / H);
    let along = if n[0].abs() > n[2].abs() { p[2] } else { p[0] };
    let shifted = along / L + 0.5 * (row as i32 & 1) as f32;
    let col = ffloor(shifted);
    let mortar = (p[1] / H - row) < 0.12 || (shifted - col) < 0.05;
    if mortar {
        [1.35, 1.45, 1.5]
    } else {
        g(0.85 + 0.25 * unit(hash3(row as i32, col as i32, 3, m.seed)))
    }
}

/// The diffuse light factor of a face with world normal `n`. Wrapped diffuse: faces turned
/// away from the light keep 60 % (ambient).
#[inline(always)]
fn light_of(n: [f32; 3]) -> f32 {
    let ndl = n[0] * LIGHT[0] + n[1] * LIGHT[1] + n[2] * LIGHT[2];
    0.6 + 0.4 * (0.5 + 0.5 * ndl)
}

/// sRGB bytes of a surface of reflectance `base` under `light` with texture factor `tex`.
#[inline(always)]
fn to_srgb(base: [f32; 3], tex: [f32; 3], light: f32) -> [u8; 3] {
    std::array::from_fn(|k| (base[k] * tex[k] * light * 255.0).clamp(0.0, 255.0) as u8)
}

/// [`Materials::shade_run`]'s body: the texture of every point in one loop per pattern (the
/// pattern's function called directly, so that it inlines and the loop vectorises), then the
/// bytes.
#[inline(always)]
fn shade_run_body(m: &Material, n: [f32; 3], points: &mut RunPoints, out: &mut [u8]) {
    let k = points.x.len();
    let RunPoints { x, y, z, tex } = points;
    let [tr, tg, tb] = tex;
    tr.resize(k, 0.0);
    tg.resize(k, 0.0);
    tb.resize(k, 0.0);
    let (x, y, z) = (&x[..k], &y[..k], &z[..k]);
    let (tr, tg, tb) = (&mut tr[..k], &mut tg[..k], &mut tb[..k]);
    macro_rules! textures {
        ($pattern:ident) => {
            for i in 0..k {
                let t = $pattern(m, n, [x[i], y[i], z[i]]);
                tr[i] = t[0];
                tg[i] = t[1];
                tb[i] = t[2];
            }
        };
    }
    match m.pattern {
        Pattern::Paint => textures!(paint),
        Pattern::Ceramic => textures!(ceramic),
        Pattern::Plain => textures!(plain),
        Pattern::Fabric => textures!(fabric),
        Pattern::Wood => textures!(wood),
        Pattern::Planks => textures!(planks),
        Pattern::Tiles => textures!(tiles),
        Pattern::Stone => textures!(stone),
        Pattern::Leaves => textures!(leaves),
        Pattern::Bricks => textures!(bricks),
    }
    let light = light_of(n);
    for (i, px) in out[..3 * k].chunks_exact_mut(3).enumerate() {
        px.copy_from_slice(&to_srgb(m.base, [tr[i], tg[i], tb[i]], light));
    }
}

/// [`shade_run_body`] compiled for AVX2 (the same operations in the same order, so the same
/// bytes: Rust never contracts `a * b + c` into an FMA).
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
#[target_feature(enable = "avx2")]
unsafe fn shade_run_avx2(m: &Material, n: [f32; 3], points: &mut RunPoints, out: &mut [u8]) {
    shade_run_body(m, n, points, out)
}

/// World points of a run of pixels, one coordinate per array (all the same length).
#[derive(Debug, Clone, Default)]
pub(crate) struct RunPoints {
    /// World x of each point.
    pub x: Vec<f32>,
    /// World y.
    pub y: Vec<f32>,
    /// World z.
    pub z: Vec<f32>,
    /// Scratch: the texture factor of each point, per channel.
    tex: [Vec<f32>; 3],
}

impl RunPoints {
    /// Empty the run.
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
    }

    /// Add a point.
    #[inline]
    pub fn push(&mut self, p: [f32; 3]) {
        self.x.push(p[0]);
        self.y.push(p[1]);
        self.z.push(p[2]);
    }
}

/// 32-bit integer hash (a fixed avalanche mix).
#[inline(always)]
fn hash1(mut h: u32) -> u32 {
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    h
}

#[inline(always)]
fn hash3(x: i32, y: i32, z: i32, seed: u32) -> u32 {
    hash1(
        (x as u32).wrapping_mul(0x8da6_b343)
            ^ (y as u32).wrapping_mul(0xd816_3841)
            ^ (z as u32).wrapping_mul(0xcb1a_b31f)
            ^ seed.wrapping_mul(0x1656_67b1),
    )
}

/// Hash → `[0, 1)`.
#[inline(always)]
fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// `floor(x)` without a libm call (exact for |x| < 2^31).
#[inline(always)]
fn ffloor(x: f32) -> f32 {
    let i = x as i32 as f32;
    if i > x { i - 1.0 } else { i }
}

/// Smooth periodic wave in `[0, 1]` with period 1 (a cheap stand-in for `0.5 + 0.5 sin`).
#[inline(always)]
fn wave(x: f32) -> f32 {
    let t = (2.0 * (x - ffloor(x)) - 1.0).abs();
    t * t * (3.0 - 2.0 * t)
}

/// White noise in `[0, 1)`, constant on unit cells.
#[inline(always)]
fn cell_noise(p: [f32; 3], seed: u32) -> f32 {
    unit(hash3(
        ffloor(p[0]) as i32,
        ffloor(p[1]) as i32,
        ffloor(p[2]) as i32,
        seed,
    ))
}

/// Bilinear value noise in `[0, 1)` with smoothstep interpolation.
#[inline(always)]
fn noise2(p: [f32; 2], seed: u32) -> f32 {
    let (ix, iy) = (ffloor(p[0]), ffloor(p[1]));
    let (tx, ty) = (p[0] - ix, p[1] - iy);
    let (fx, fy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let (x, y) = (ix as i32, iy as i32);
    let v = |dx: i32, dy: i32| unit(hash3(x.wrapping_add(dx), y.wrapping_add(dy), 0, seed));
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    lerp(lerp(v(0, 0), v(1, 0), fx), lerp(v(0, 1), v(1, 1), fx), fy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_and_bounded() {
        for k in 0..200 {
            let p = [k as f32 * 0.37, 3.0 - k as f32 * 0.05];
            let a = noise2(p, 11);
            assert_eq!(a, noise2(p, 11));
            assert!((0.0..1.0).contains(&a));
        }
        assert_ne!(noise2([0.5, 0.5], 1), noise2([0.5, 0.5], 2));
    }

    #[test]
    fn fast_floor_and_wave() {
        for k in -300..300 {
            let x = k as f32 * 0.173 - 0.05;
            assert_eq!(ffloor(x), x.floor());
            let w = wave(x);
            assert!((0.0..=1.0).contains(&w));
            assert!((wave(x + 1.0) - w).abs() < 1e-3);
        }
        assert_eq!(ffloor(-2.0), -2.0);
    }

    #[test]
    fn light_direction_is_unit() {
        let n = LIGHT.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-5);
    }
}
