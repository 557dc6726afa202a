//! Procedural, tileable textures with mip levels, and their bilinear sampling.
//!
//! Every texture is generated from hashed value noise ([`super::noise`]) and the sequence seed, so two runs give the
//! same texels. Surfaces are textured everywhere on purpose: sparse features (FAST/ORB corners, KLT patches) need
//! texture on the road, the pavements and the facades to be tracked from frame to frame.
//!
//! Texture coordinates are in level-0 texels. [`INFO`] gives each texture's size and how many texels one metre of
//! surface spans, which the mesh builder uses to turn metric surface coordinates into texels.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::noise::{fbm, hash3, unit, value_noise};

/// Texture ids (indices into [`TextureSet`]).
pub(crate) mod tex {
    pub const ASPHALT: u16 = 0;
    pub const PAINT: u16 = 1;
    pub const PAVING: u16 = 2;
    pub const KERB: u16 = 3;
    pub const WALL: u16 = 4;
    pub const ROOF: u16 = 5;
    pub const BARK: u16 = 6;
    pub const LEAVES: u16 = 7;
    pub const METAL: u16 = 8;
    pub const CAR_PAINT: u16 = 9;
    pub const GLASS: u16 = 10;
    pub const TYRE: u16 = 11;
    pub const HUB: u16 = 12;
    pub const HEADLIGHT: u16 = 13;
    pub const TAILLIGHT: u16 = 14;
    pub const PLATE: u16 = 15;
    pub const GRILLE: u16 = 16;
    pub const CARGO: u16 = 17;
    pub const CLOUDS: u16 = 18;
    pub const SIGN0: u16 = 19;
    pub const SIGNS: u16 = 3;
    pub const FACADE0: u16 = SIGN0 + SIGNS;
    pub const FACADES: u16 = 6;
    pub const COUNT: usize = (FACADE0 + FACADES) as usize;
}

/// Size and scale of one texture.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TextureInfo {
    /// Width in texels (a power of two).
    pub width: u32,
    /// Height in texels (a power of two).
    pub height: u32,
    /// Texels per metre of surface, for metrically mapped surfaces.
    pub texels_per_metre: f32,
}

const fn info(width: u32, height: u32, texels_per_metre: f32) -> TextureInfo {
    TextureInfo {
        width,
        height,
        texels_per_metre,
    }
}

/// Size and scale of every texture, indexed by id.
pub(crate) const INFO: [TextureInfo; tex::COUNT] = [
    info(256, 256, 64.0), // asphalt: 4 m period
    info(64, 64, 64.0),   // paint
    info(256, 256, 64.0), // paving: 0.5 m slabs
    info(128, 64, 64.0),  // kerb stones: 1 m
    info(256, 256, 32.0), // side walls
    info(64, 64, 16.0),   // roofs
    info(64, 128, 96.0),  // bark
    info(256, 256, 48.0), // leaves
    info(64, 64, 64.0),   // metal
    info(256, 128, 64.0), // car paint (grey, tinted per car)
    info(128, 128, 64.0), // glass
    info(64, 64, 128.0),  // tyre rubber
    info(64, 64, 64.0),   // hub (unit-mapped on the wheel disc)
    info(32, 32, 64.0),   // headlight (unit-mapped)
    info(32, 32, 64.0),   // taillight (unit-mapped)
    info(64, 16, 64.0),   // number plate (unit-mapped)
    info(64, 32, 64.0),   // grille (unit-mapped)
    info(256, 256, 32.0), // cargo box side (tinted)
    info(256, 256, 1.0),  // clouds (sampled by the sky)
    info(128, 128, 64.0), // sign 0 (unit-mapped)
    info(128, 128, 64.0), // sign 1
    info(128, 128, 64.0), // sign 2
    info(512, 512, 40.0), // facade styles: 3.2 m floors and window columns
    info(512, 512, 40.0),
    info(512, 512, 40.0),
    info(512, 512, 40.0),
    info(512, 512, 40.0),
    info(512, 512, 40.0),
];

/// One mip level.
#[derive(Debug, Clone)]
struct Level {
    width: u32,
    height: u32,
    /// `1 / 2^level`: level-0 texels to this level's texels.
    scale: f32,
    data: Vec<[u8; 3]>,
}

/// A tileable RGB texture with its mip chain.
#[derive(Debug, Clone)]
pub(crate) struct Texture {
    levels: Vec<Level>,
}

impl Texture {
    /// Builds a texture from a texel function `f(x, y) -> rgb in [0, 1]`, and its mip chain by 2×2 averaging.
    fn from_fn(width: u32, height: u32, f: impl Fn(i32, i32) -> [f32; 3]) -> Self {
        let mut data = Vec::with_capacity((width * height) as usize);
        for y in 0..height as i32 {
            for x in 0..width as i32 {
                data.push(f(x, y).map(|c| (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8));
            }
        }
        let mut levels = vec![Level {
            width,
            height,
            scale: 1.0,
            data,
        }];
        while let Some(prev) = levels.last() {
            if prev.width < 2 || prev.height < 2 {
                break;
            }
            let (w, h) = (prev.width / 2, prev.height / 2);
            let mut data = Vec::with_capacity((w * h) as usize);
            for y in 0..h {
                for x in 0..w {
                    let mut acc = [0u32; 3];
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let t = prev.data[((2 * y + dy) * prev.width + 2 * x + dx) as usize];
                        for c in 0..3 {
                            acc[c] += t[c] as u32;
                        }
                    }
                    data.push(acc.map(|a| ((a + 2) / 4) as u8));
                }
            }
            let scale = prev.scale * 0.5;
            levels.push(Level {
                width: w,
                height: h,
                scale,
                data,
            });
        }
        Self { levels }
    }

    /// Bilinear sample at level-0 texel coordinates `(u, v)` (wrapping) from the mip level nearest to `lod`
    /// (log2 of the texel footprint of one pixel).
    #[inline]
    pub(crate) fn sample(&self, u: f32, v: f32, lod: f32) -> [f32; 3] {
        let max = self.levels.len() - 1;
        let level = if lod <= 0.5 {
            0
        } else {
            ((lod + 0.5) as usize).min(max)
        };
        let l = &self.levels[level];
        let x = u * l.scale - 0.5;
        let y = v * l.scale - 0.5;
        let (xf, yf) = (x.floor(), y.floor());
        let (fx, fy) = (x - xf, y - yf);
        let (mw, mh) = (l.width as i64 - 1, l.height as i64 - 1);
        let x0 = (xf as i64) & mw;
        let y0 = (yf as i64) & mh;
        let x1 = (x0 + 1) & mw;
        let y1 = (y0 + 1) & mh;
        let w = l.width as i64;
        let t00 = l.data[(y0 * w + x0) as usize];
        let t10 = l.data[(y0 * w + x1) as usize];
        let t01 = l.data[(y1 * w + x0) as usize];
        let t11 = l.data[(y1 * w + x1) as usize];
        let mut out = [0.0f32; 3];
        for c in 0..3 {
            let top = t00[c] as f32 + (t10[c] as f32 - t00[c] as f32) * fx;
            let bottom = t01[c] as f32 + (t11[c] as f32 - t01[c] as f32) * fx;
            out[c] = (top + (bottom - top) * fy) * (1.0 / 255.0);
        }
        out
    }
}

/// All textures of one sequence.
#[derive(Debug, Clone)]
pub(crate) struct TextureSet {
    textures: Vec<Texture>,
}

impl TextureSet {
    /// Generates every texture; styles (facade colours, window layouts, asphalt tone) are drawn from `rng`.
    pub(crate) fn generate(rng: &mut ChaCha8Rng) -> Self {
        let base_seed: u32 = rng.random();
        let facade_styles: Vec<FacadeStyle> = (0..tex::FACADES).map(|_| FacadeStyle::random(rng)).collect();
        let asphalt_tone: f32 = rng.random_range(0.30..0.40);
        let textures = (0..tex::COUNT)
            .into_par_iter()
            .map(|id| {
                let seed = base_seed.wrapping_add(id as u32 * 1_000_003);
                let i = INFO[id];
                let (w, h) = (i.width, i.height);
                let id = id as u16;
                match id {
                    tex::ASPHALT => {
                        Texture::from_fn(w, h, |x, y| asphalt(x, y, w as i32, asphalt_tone, seed))
                    }
                    tex::PAINT => Texture::from_fn(w, h, |x, y| paint(x, y, w as i32, seed)),
                    tex::PAVING => Texture::from_fn(w, h, |x, y| paving(x, y, w as i32, seed)),
                    tex::KERB => Texture::from_fn(w, h, |x, y| kerb(x, y, seed)),
                    tex::WALL => Texture::from_fn(w, h, |x, y| {
                        grey_noise(x, y, 256, 0.72, 0.18, [1.0, 0.97, 0.92], seed)
                    }),
                    tex::ROOF => Texture::from_fn(w, h, |x, y| {
                        grey_noise(x, y, 64, 0.35, 0.2, [1.0, 0.95, 0.95], seed)
                    }),
                    tex::BARK => Texture::from_fn(w, h, |x, y| bark(x, y, seed)),
                    tex::LEAVES => Texture::from_fn(w, h, |x, y| leaves(x, y, seed)),
                    tex::METAL => Texture::from_fn(w, h, |x, y| {
                        grey_noise(x, y, 64, 0.55, 0.12, [0.97, 1.0, 1.03], seed)
                    }),
                    tex::CAR_PAINT => Texture::from_fn(w, h, |x, y| car_paint(x, y, seed)),
                    tex::GLASS => Texture::from_fn(w, h, |x, y| glass(x, y, seed)),
                    tex::TYRE => Texture::from_fn(w, h, |x, y| {
                        grey_noise(x, y, 64, 0.09, 0.3, [1.0, 1.0, 1.0], seed)
                    }),
                    tex::HUB => Texture::from_fn(w, h, hub),
                    tex::HEADLIGHT => Texture::from_fn(w, h, |x, y| lamp(x, y, [1.0, 0.98, 0.88])),
                    tex::TAILLIGHT => Texture::from_fn(w, h, |x, y| lamp(x, y, [0.85, 0.08, 0.06])),
                    tex::PLATE => Texture::from_fn(w, h, |x, y| plate(x, y, seed)),
                    tex::GRILLE => Texture::from_fn(w, h, grille),
                    tex::CARGO => Texture::from_fn(w, h, |x, y| cargo(x, y, seed)),
                    tex::CLOUDS => Texture::from_fn(w, h, |x, y| clouds(x, y, seed)),
                    id if id >= tex::FACADE0 => {
                        let style = &facade_styles[(id - tex::FACADE0) as usize];
                        Texture::from_fn(w, h, |x, y| facade(x, y, style, seed))
                    }
                    id => {
                        let kind = id - tex::SIGN0;
                        Texture::from_fn(w, h, |x, y| sign(x, y, kind))
                    }
                }
            })
            .collect();
        Self { textures }
    }

    /// The texture with id `id`.
    #[inline]
    pub(crate) fn get(&self, id: u16) -> &Texture {
        &self.textures[id as usize]
    }
}

fn mul(c: [f32; 3], k: f32) -> [f32; 3] {
    c.map(|v| v * k)
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn grey_noise(x: i32, y: i32, period: i32, base: f32, amount: f32, tint: [f32; 3], seed: u32) -> [f32; 3] {
    let (xf, yf) = (x as f32, y as f32);
    let n = fbm(xf, yf, 16.0, 4, period, seed) - 0.5;
    let fine = unit(hash3(x, y, seed ^ 0xabc)) - 0.5;
    let v = base * (1.0 + amount * (2.0 * n + 0.6 * fine));
    [v * tint[0], v * tint[1], v * tint[2]]
}

fn asphalt(x: i32, y: i32, period: i32, tone: f32, seed: u32) -> [f32; 3] {
    let (xf, yf) = (x as f32, y as f32);
    let coarse = fbm(xf, yf, 64.0, 3, period, seed) - 0.5;
    let mid = value_noise(xf, yf, 4.0, period, seed ^ 17) - 0.5;
    let grain = unit(hash3(x, y, seed ^ 99));
    // Light stones and dark pits in the aggregate.
    let speck = if grain > 0.9 {
        0.35
    } else if grain < 0.08 {
        -0.3
    } else {
        0.0
    };
    let patch = fbm(xf + 31.0, yf, 48.0, 2, period, seed ^ 5);
    let patch = if patch > 0.68 { -0.12 } else { 0.0 };
    let v = tone * (1.0 + 0.5 * coarse + 0.45 * mid + speck + patch);
    [v * 1.02, v, v * 0.97]
}

fn paint(x: i32, y: i32, period: i32, seed: u32) -> [f32; 3] {
    let wear = fbm(x as f32, y as f32, 16.0, 3, period, seed);
    let v = if wear < 0.3 {
        0.55
    } else {
        0.88 + 0.08 * (unit(hash3(x, y, seed)) - 0.5)
    };
    [v, v, v * 0.97]
}

fn paving(x: i32, y: i32, period: i32, seed: u32) -> [f32; 3] {
    const SLAB: i32 = 32;
    let (tx, ty) = (x.div_euclid(SLAB), y.div_euclid(SLAB));
    let (lx, ly) = (x.rem_euclid(SLAB), y.rem_euclid(SLAB));
    let tone = 0.55
        + 0.2
            * unit(hash3(
                tx.rem_euclid(period / SLAB),
                ty.rem_euclid(period / SLAB),
                seed,
            ));
    let grout = lx < 2 || ly < 2;
    let n = fbm(x as f32, y as f32, 8.0, 3, period, seed ^ 7) - 0.5;
    let v = if grout {
        0.28
    } else {
        tone * (1.0 + 0.3 * n + 0.15 * (unit(hash3(x, y, seed ^ 3)) - 0.5))
    };
    [v * 1.03, v, v * 0.95]
}

fn kerb(x: i32, y: i32, seed: u32) -> [f32; 3] {
    let joint = x.rem_euclid(64) < 2;
    let n = fbm(x as f32, y as f32, 8.0, 3, 64, seed) - 0.5;
    let v = if joint { 0.3 } else { 0.7 * (1.0 + 0.25 * n) };
    [v, v, v]
}

fn bark(x: i32, y: i32, seed: u32) -> [f32; 3] {
    let streak = value_noise(x as f32 * 4.0, y as f32 * 0.5, 8.0, 256, seed);
    let n = fbm(x as f32, y as f32, 8.0, 3, 64, seed ^ 1);
    let v = 0.18 + 0.2 * streak * n + 0.05 * unit(hash3(x, y, seed));
    [v * 1.3, v * 1.0, v * 0.75]
}

fn leaves(x: i32, y: i32, seed: u32) -> [f32; 3] {
    let (xf, yf) = (x as f32, y as f32);
    let clumps = fbm(xf, yf, 32.0, 4, 256, seed);
    let leaf = value_noise(xf, yf, 3.0, 256, seed ^ 11);
    let v = 0.12 + 0.45 * clumps * clumps + 0.18 * leaf;
    let hue = value_noise(xf, yf, 64.0, 256, seed ^ 13);
    [v * (0.55 + 0.3 * hue), v * 1.05, v * 0.35]
}

fn car_paint(x: i32, y: i32, seed: u32) -> [f32; 3] {
    // Grey, tinted per car; door seams every ~1.1 m and a darker rocker strip at the bottom. Road dirt and wear:
    // blotches of 6–12 cm, denser towards the sills, and a faint mottling (real paint is never uniform, and
    // structure-from-motion needs that texture to put points on car bodies).
    let seam = matches!(x.rem_euclid(72), 0 | 1);
    let rocker = y >= 112;
    let (xf, yf) = (x as f32, y as f32);
    let n = fbm(xf, yf, 32.0, 2, 128, seed) - 0.5;
    let mottle = fbm(xf, yf, 16.0, 3, 128, seed ^ 0x77) - 0.5;
    let blot = value_noise(xf, yf, 8.0, 128, seed ^ 0x51).max(value_noise(xf, yf, 4.0, 128, seed ^ 0x52));
    let threshold = 0.8 - 0.1 * (yf / 128.0);
    let dirt = ((blot - threshold) / 0.1).clamp(0.0, 1.0);
    let v = if seam {
        0.35
    } else if rocker {
        0.6 - 0.15 * dirt
    } else {
        (0.92 + 0.06 * n + 0.1 * mottle + 0.03 * (unit(hash3(x, y, seed)) - 0.5)) * (1.0 - 0.25 * dirt)
    };
    [v, v, v]
}

fn glass(x: i32, y: i32, seed: u32) -> [f32; 3] {
    let (xf, yf) = (x as f32, y as f32);
    let reflection = ((xf + yf * 0.6) * 0.05).sin() * 0.5 + 0.5;
    let n = fbm(xf, yf, 32.0, 3, 128, seed);
    let v = 0.1 + 0.12 * reflection * n + 0.08 * (1.0 - yf / 128.0);
    [v * 0.85, v * 0.95, v * 1.15]
}

fn hub(x: i32, y: i32) -> [f32; 3] {
    let (dx, dy) = (x as f32 - 31.5, y as f32 - 31.5);
    let r = (dx * dx + dy * dy).sqrt() / 32.0;
    let angle = dy.atan2(dx);
    if r > 0.72 {
        [0.08, 0.08, 0.08]
    } else if r > 0.64 {
        [0.55, 0.56, 0.58]
    } else if r < 0.15 {
        [0.35, 0.35, 0.37]
    } else {
        let spoke = (angle * 5.0).cos() > 0.3;
        if spoke {
            [0.7, 0.71, 0.73]
        } else {
            [0.15, 0.15, 0.16]
        }
    }
}

fn lamp(x: i32, y: i32, color: [f32; 3]) -> [f32; 3] {
    let (dx, dy) = (x as f32 - 15.5, y as f32 - 15.5);
    let edge = dx.abs().max(dy.abs()) > 13.0;
    let ring = ((dx * dx + dy * dy).sqrt() * 0.9).sin() > 0.6;
    if edge {
        [0.2, 0.2, 0.2]
    } else if ring {
        mul(color, 0.75)
    } else {
        color
    }
}

fn plate(x: i32, y: i32, seed: u32) -> [f32; 3] {
    let border = !(2..=61).contains(&x) || !(2..=13).contains(&y);
    let glyph_col = (x - 6).div_euclid(7);
    let in_glyph = (3..=12).contains(&y) && (6..58).contains(&x) && (x - 6).rem_euclid(7) < 5;
    let on = in_glyph
        && unit(hash3(
            glyph_col,
            (y - 3) / 3 + 8 * ((x - 6).rem_euclid(7) / 2),
            seed,
        )) > 0.45;
    if border || on {
        [0.08, 0.08, 0.1]
    } else {
        [0.92, 0.92, 0.88]
    }
}

fn grille(x: i32, y: i32) -> [f32; 3] {
    let slat = y.rem_euclid(6) < 2;
    let edge = !(2..=61).contains(&x) || !(2..=29).contains(&y);
    if edge || slat {
        [0.32, 0.33, 0.35]
    } else {
        [0.06, 0.06, 0.07]
    }
}

fn cargo(x: i32, y: i32, seed: u32) -> [f32; 3] {
    let rib = x.rem_euclid(12) < 2;
    let stripe = (96..120).contains(&y.rem_euclid(256));
    let n = fbm(x as f32, y as f32, 32.0, 3, 256, seed) - 0.5;
    let v = 0.85 * (1.0 + 0.1 * n) * if rib { 0.75 } else { 1.0 };
    if stripe { [0.2, 0.3, 0.6] } else { [v, v, v] }
}

fn clouds(x: i32, y: i32, seed: u32) -> [f32; 3] {
    let n = fbm(x as f32, y as f32, 64.0, 5, 256, seed);
    let c = ((n - 0.45) * 2.5).clamp(0.0, 1.0);
    [c, c, c]
}

fn sign(x: i32, y: i32, kind: u16) -> [f32; 3] {
    let (dx, dy) = ((x as f32 - 63.5) / 64.0, (y as f32 - 63.5) / 64.0);
    let r = (dx * dx + dy * dy).sqrt();
    let white = [0.95, 0.95, 0.95];
    let grey = [0.45, 0.46, 0.48];
    match kind {
        0 => {
            // Blue round sign with a white arrow.
            if r > 0.97 {
                grey
            } else {
                let shaft = dx.abs() < 0.12 && dy > -0.35 && dy < 0.6;
                let head = dy < -0.2 && dy > -0.7 && dx.abs() < (dy + 0.7) * 0.8;
                if shaft || head { white } else { [0.1, 0.25, 0.7] }
            }
        }
        1 => {
            // Red ring with a white disc and a black bar.
            if r > 0.97 {
                grey
            } else if r > 0.72 {
                [0.8, 0.1, 0.1]
            } else if dx.abs() < 0.45 && dy.abs() < 0.12 {
                [0.05, 0.05, 0.05]
            } else {
                white
            }
        }
        _ => {
            // Yellow diamond with a black border.
            let d = dx.abs() + dy.abs();
            if d > 0.98 {
                grey
            } else if d > 0.86 {
                [0.05, 0.05, 0.05]
            } else if d > 0.8 {
                white
            } else {
                [0.95, 0.75, 0.1]
            }
        }
    }
}

/// The look of one facade texture: wall colour and material, window size, frame colour.
#[derive(Debug, Clone)]
struct FacadeStyle {
    wall: [f32; 3],
    brick: bool,
    window_w: i32,
    window_h: i32,
    frame: [f32; 3],
    shop_floor: bool,
}

impl FacadeStyle {
    fn random(rng: &mut ChaCha8Rng) -> Self {
        const WALLS: [[f32; 3]; 8] = [
            [0.85, 0.8, 0.7],
            [0.75, 0.55, 0.45],
            [0.7, 0.7, 0.72],
            [0.9, 0.88, 0.82],
            [0.62, 0.42, 0.32],
            [0.8, 0.75, 0.6],
            [0.55, 0.58, 0.62],
            [0.88, 0.78, 0.62],
        ];
        let wall = WALLS[rng.random_range(0..WALLS.len())];
        Self {
            wall,
            brick: rng.random_bool(0.35),
            window_w: rng.random_range(36..72),
            window_h: rng.random_range(50..76),
            frame: if rng.random_bool(0.5) {
                [0.92, 0.92, 0.9]
            } else {
                [0.22, 0.2, 0.2]
            },
            shop_floor: rng.random_bool(0.5),
        }
    }
}

fn facade(x: i32, y: i32, style: &FacadeStyle, seed: u32) -> [f32; 3] {
    // 512 texels = 12.8 m: four 3.2 m floors (128 texels) and four 3.2 m window columns. Row 0 of the texture is
    // the top, the texture's v grows downwards, and the mesh maps v = 0 to the roof line.
    const CELL: i32 = 128;
    let (cx, cy) = (x.div_euclid(CELL), y.div_euclid(CELL));
    let (lx, ly) = (x.rem_euclid(CELL), y.rem_euclid(CELL));
    let (xf, yf) = (x as f32, y as f32);
    let n = fbm(xf, yf, 32.0, 4, 512, seed) - 0.5;
    let mut wall = mul(
        style.wall,
        1.0 + 0.18 * n + 0.06 * (unit(hash3(x, y, seed)) - 0.5),
    );
    if style.brick {
        let row = y.div_euclid(6);
        let offset = if row % 2 == 0 { 0 } else { 6 };
        let mortar = y.rem_euclid(6) == 0 || (x + offset).rem_euclid(12) == 0;
        let tone = 0.85 + 0.3 * unit(hash3((x + offset).div_euclid(12), row, seed ^ 21));
        wall = if mortar {
            [0.7, 0.68, 0.64]
        } else {
            mul(wall, tone)
        };
    }
    // Floor separation band.
    if ly < 6 {
        return mul(style.wall, 0.7);
    }
    let (ww, wh) = (style.window_w, style.window_h);
    let x0 = (CELL - ww) / 2;
    let y0 = 30;
    let inside_x = lx >= x0 && lx < x0 + ww;
    let inside_y = ly >= y0 && ly < y0 + wh;
    let cell_hash = hash3(cx, cy, seed ^ 0x55);
    if inside_x && inside_y {
        let (wx, wy) = (lx - x0, ly - y0);
        let frame = wx < 3 || wx >= ww - 3 || wy < 3 || wy >= wh - 3 || (wx - ww / 2).abs() < 2;
        if frame {
            return style.frame;
        }
        let lit = unit(cell_hash) > 0.8;
        let curtain = unit(cell_hash >> 3) > 0.6 && wy < wh / 2;
        let refl =
            0.1 + 0.15 * value_noise(xf, yf, 24.0, 512, seed ^ 77) + 0.1 * (1.0 - wy as f32 / wh as f32);
        return if lit {
            [0.85, 0.75, 0.5]
        } else if curtain {
            mix([0.75, 0.7, 0.6], style.wall, 0.3)
        } else {
            [refl * 0.8, refl * 0.9, refl * 1.1]
        };
    }
    // Sill under the window.
    if inside_x && ly >= y0 + wh && ly < y0 + wh + 5 {
        return [0.8, 0.8, 0.78];
    }
    // Ground floor (bottom cell row): shop windows or a door, in the texture's last floor.
    if style.shop_floor && cy == 3 && ly > 20 && lx > 8 && lx < CELL - 8 {
        let v = 0.12 + 0.1 * value_noise(xf, yf, 16.0, 512, seed ^ 3);
        return if !(12..=CELL - 12).contains(&lx) || ly < 24 {
            [0.15, 0.15, 0.15]
        } else {
            [v, v * 1.1, v * 1.2]
        };
    }
    wall
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn textures_are_the_same_for_the_same_seed_and_tile() {
        let a = TextureSet::generate(&mut ChaCha8Rng::seed_from_u64(3));
        let b = TextureSet::generate(&mut ChaCha8Rng::seed_from_u64(3));
        for id in 0..tex::COUNT as u16 {
            let (ta, tb) = (a.get(id), b.get(id));
            assert_eq!(ta.levels[0].data, tb.levels[0].data, "texture {id}");
            let i = INFO[id as usize];
            assert_eq!(ta.levels[0].data.len(), (i.width * i.height) as usize);
            // Wrapping: sampling one period away gives the same value.
            let s0 = ta.sample(10.3, 5.7, 0.0);
            let s1 = ta.sample(10.3 + i.width as f32, 5.7 - i.height as f32, 0.0);
            assert!((s0[0] - s1[0]).abs() < 1e-4, "texture {id}: {s0:?} vs {s1:?}");
        }
    }

    #[test]
    fn coarse_mip_levels_average_the_texture() {
        let set = TextureSet::generate(&mut ChaCha8Rng::seed_from_u64(1));
        let t = set.get(tex::PAVING);
        let l0 = &t.levels[0].data;
        let mean0 = l0.iter().map(|p| p[0] as f64).sum::<f64>() / l0.len() as f64;
        let last = t.levels.last().unwrap();
        assert_eq!((last.width, last.height), (1, 1));
        assert!(
            (last.data[0][0] as f64 - mean0).abs() < 3.0,
            "{} vs {mean0}",
            last.data[0][0]
        );
    }
}
