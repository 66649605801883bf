//! A synthetic egocentric clip with known ground truth, deterministic from a seed: a wooden
//! tabletop with textured objects (plates, books, mugs, a cutting board) seen by a slowly drifting
//! camera, and a hand with its forearm moving across the view. `gt` is the scene without the hand,
//! `raw` with it, `masks` the hand's silhouette (255 = hand). Frames are square, or any width
//! ([`SynthClip::generate_wide`]: the same scene seen wider, the hand crossing the whole width).

use crate::pipeline::image::Rgb8;

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SynthOptions {
    /// Side of the square frames (their height when wide).
    pub size: usize,
    pub frames: usize,
    pub seed: u64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions { size: 256, frames: 12, seed: 0 }
    }
}

/// The clip's frame rate: context frames (0.72 s apart) fall 4 frames apart.
pub const SYNTH_FPS: f64 = 5.0;

pub struct SynthClip {
    pub names: Vec<String>,
    pub raw: Vec<Rgb8>,
    pub masks: Vec<Rgb8>,
    pub gt: Vec<Rgb8>,
    pub fps: f64,
}

/// A uniform number in [0, 1) from (seed, a, b): SplitMix64's finaliser on a mixed key.
fn unit(seed: u64, a: u64, b: u64) -> f64 {
    let mut z = seed ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1) on a unit lattice.
fn noise(seed: u64, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let at = |dx: f64, dy: f64| unit(seed, (x0 + dx) as i64 as u64, (y0 + dy) as i64 as u64);
    let top = at(0.0, 0.0) * (1.0 - sx) + at(1.0, 0.0) * sx;
    let bottom = at(0.0, 1.0) * (1.0 - sx) + at(1.0, 1.0) * sx;
    top * (1.0 - sy) + bottom * sy
}

type Colour = [f64; 3];

fn mix(a: Colour, b: Colour, t: f64) -> Colour {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

fn scale(c: Colour, k: f64) -> Colour {
    [c[0] * k, c[1] * k, c[2] * k]
}

/// Distance from `p` to the segment a-b.
fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (ab, ap) = ([b[0] - a[0], b[1] - a[1]], [p[0] - a[0], p[1] - a[1]]);
    let t = ((ap[0] * ab[0] + ap[1] * ab[1]) / (ab[0] * ab[0] + ab[1] * ab[1])).clamp(0.0, 1.0);
    (ap[0] - t * ab[0]).hypot(ap[1] - t * ab[1])
}

#[derive(Clone, Copy)]
enum Shape {
    /// Centre, radius.
    Disc([f64; 2], f64),
    /// Centre, half sizes, rotation (radians), corner radius.
    Box([f64; 2], [f64; 2], f64, f64),
}

impl Shape {
    /// Signed distance (negative inside) and the point in the shape's own frame.
    fn sdf(&self, p: [f64; 2]) -> (f64, [f64; 2]) {
        match *self {
            Shape::Disc(c, r) => {
                let q = [p[0] - c[0], p[1] - c[1]];
                (q[0].hypot(q[1]) - r, q)
            }
            Shape::Box(c, half, angle, round) => {
                let (s, co) = angle.sin_cos();
                let d = [p[0] - c[0], p[1] - c[1]];
                let q = [co * d[0] + s * d[1], -s * d[0] + co * d[1]];
                let e = [q[0].abs() - half[0] + round, q[1].abs() - half[1] + round];
                (e[0].max(0.0).hypot(e[1].max(0.0)) + e[0].max(e[1]).min(0.0) - round, q)
            }
        }
    }
}

#[derive(Clone, Copy)]
enum Pattern {
    Plate,
    Stripes,
    Checker,
    Mug,
    Board,
}

struct Object {
    shape: Shape,
    colour: Colour,
    accent: Colour,
    pattern: Pattern,
}

const PALETTE: [Colour; 8] = [
    [200.0, 60.0, 50.0],
    [50.0, 110.0, 190.0],
    [240.0, 200.0, 60.0],
    [70.0, 150.0, 80.0],
    [150.0, 80.0, 160.0],
    [240.0, 240.0, 235.0],
    [30.0, 40.0, 60.0],
    [230.0, 130.0, 50.0],
];

/// The table, in world units (1 = the frame's side), spans [0, 2] x [0, 2].
struct Scene {
    seed: u64,
    objects: Vec<Object>,
}

impl Scene {
    fn new(seed: u64) -> Scene {
        let patterns = [
            Pattern::Plate,
            Pattern::Stripes,
            Pattern::Checker,
            Pattern::Mug,
            Pattern::Board,
            Pattern::Stripes,
            Pattern::Plate,
            Pattern::Checker,
            Pattern::Mug,
        ];
        let objects = patterns
            .iter()
            .enumerate()
            .map(|(i, &pattern)| {
                let r = |k: u64| unit(seed, 100 + i as u64, k);
                let centre = [0.15 + 1.7 * r(0), 0.15 + 1.7 * r(1)];
                let shape = match pattern {
                    Pattern::Plate => Shape::Disc(centre, 0.11 + 0.06 * r(2)),
                    Pattern::Mug => Shape::Disc(centre, 0.055 + 0.02 * r(2)),
                    Pattern::Stripes | Pattern::Checker => Shape::Box(centre, [0.1 + 0.08 * r(2), 0.07 + 0.05 * r(3)], 3.1 * r(4), 0.01),
                    Pattern::Board => Shape::Box(centre, [0.2, 0.12], 3.1 * r(4), 0.03),
                };
                let pick = |k: u64| PALETTE[(r(k) * PALETTE.len() as f64) as usize % PALETTE.len()];
                Object { shape, colour: pick(5), accent: pick(6), pattern }
            })
            .collect();
        Scene { seed, objects }
    }

    fn table(&self, p: [f64; 2]) -> Colour {
        let warp = noise(self.seed ^ 1, p[0] * 3.0, p[1] * 8.0);
        let grain = (0.5 + 0.5 * ((p[1] * 40.0 + warp * 6.0) * std::f64::consts::TAU).sin()).powf(3.0);
        let fine = noise(self.seed ^ 2, p[0] * 90.0, p[1] * 30.0);
        scale(mix([160.0, 112.0, 70.0], [115.0, 75.0, 45.0], grain * 0.7), 0.9 + 0.2 * fine)
    }

    fn surface(o: &Object, q: [f64; 2], d: f64) -> Colour {
        match o.pattern {
            Pattern::Plate => {
                let rim = if d > -0.02 { 0.85 } else { 1.0 };
                let ring = if (d + 0.045).abs() < 0.006 { o.accent } else { [238.0, 236.0, 228.0] };
                scale(ring, rim)
            }
            Pattern::Mug => {
                if d > -0.015 {
                    o.colour
                } else {
                    mix([60.0, 35.0, 20.0], [110.0, 70.0, 40.0], (q[0].hypot(q[1]) * 30.0).sin() * 0.5 + 0.5)
                }
            }
            Pattern::Stripes => {
                if (q[1] * 60.0).sin() > 0.3 {
                    o.accent
                } else {
                    o.colour
                }
            }
            Pattern::Checker => {
                let cell = ((q[0] * 30.0).floor() + (q[1] * 30.0).floor()) as i64;
                if cell.rem_euclid(2) == 0 {
                    o.colour
                } else {
                    scale(o.colour, 0.6)
                }
            }
            Pattern::Board => mix([215.0, 180.0, 130.0], [190.0, 150.0, 100.0], (0.5 + 0.5 * (q[0] * 70.0).sin()).powf(4.0)),
        }
    }

    /// The colour at world point `p`; `pixel` is one pixel's size in world units (anti-aliasing).
    fn colour(&self, p: [f64; 2], pixel: f64) -> Colour {
        let mut c = self.table(p);
        for o in &self.objects {
            let (shadow, _) = o.shape.sdf([p[0] - 0.012, p[1] - 0.018]);
            c = scale(c, 1.0 - 0.35 * (0.5 - shadow / 0.02).clamp(0.0, 1.0));
            let (d, q) = o.shape.sdf(p);
            c = mix(c, Scene::surface(o, q, d), (0.5 - d / pixel).clamp(0.0, 1.0));
        }
        c
    }
}

/// The hand and forearm of frame `t` of `n`, in frame units ([0, 1] down the view, [0, aspect]
/// across): its signed distance at `p` (negative inside).
fn hand_distance(p: [f64; 2], t: usize, n: usize, aspect: f64) -> f64 {
    let progress = t as f64 / (n.max(2) - 1) as f64;
    let centre = [(-0.05 + 1.1 * progress) * aspect, 0.66 + 0.04 * (t as f64 * 0.9).sin()];
    let angle = -0.35 + 0.5 * progress;
    let (s, c) = angle.sin_cos();
    // Hand-local (x right, y up) to frame coordinates.
    let at = |x: f64, y: f64| [centre[0] + c * x + s * y, centre[1] + s * x - c * y];
    let palm = {
        let d = [p[0] - centre[0], p[1] - centre[1]];
        let q = [c * d[0] + s * d[1], s * d[0] - c * d[1]];
        ((q[0] / 0.12).hypot(q[1] / 0.14) - 1.0) * 0.12
    };
    let fingers = [(-0.075, 0.16, 0.026), (-0.025, 0.2, 0.027), (0.025, 0.19, 0.027), (0.072, 0.15, 0.024)];
    let mut d = palm;
    for (x, length, radius) in fingers {
        d = d.min(segment_distance(p, at(x, 0.08), at(x * 1.25, 0.08 + length)) - radius);
    }
    d = d.min(segment_distance(p, at(-0.1, -0.02), at(-0.2, 0.09)) - 0.03);
    d.min(segment_distance(p, at(0.0, -0.08), at(0.25, -0.8)) - 0.105)
}

fn skin(p: [f64; 2], d: f64, seed: u64) -> Colour {
    let shade = 0.78 + 0.22 * (-d * 25.0).clamp(0.0, 1.0);
    scale([226.0, 168.0, 136.0], shade * (0.94 + 0.12 * noise(seed ^ 3, p[0] * 60.0, p[1] * 60.0)))
}

fn to_u8(c: Colour) -> [u8; 3] {
    c.map(|v| v.round().clamp(0.0, 255.0) as u8)
}

/// The name of the synthetic clip's frame `t`.
pub fn frame_name(t: usize) -> String {
    format!("frame_{t:04}")
}

impl SynthClip {
    /// Square frames of side `opts.size`.
    pub fn generate(opts: &SynthOptions) -> SynthClip {
        SynthClip::generate_wide(opts, opts.size)
    }

    /// Frames `width` x `opts.size`: the square clip's scene and camera, seen `width / size` times as wide.
    pub fn generate_wide(opts: &SynthOptions, width: usize) -> SynthClip {
        let (s, n) = (opts.size, opts.frames);
        let aspect = width as f64 / s as f64;
        let scene = Scene::new(opts.seed);
        let mut clip = SynthClip { names: Vec::new(), raw: Vec::new(), masks: Vec::new(), gt: Vec::new(), fps: SYNTH_FPS };
        let pixel = 1.0 / s as f64;
        for t in 0..n {
            let tf = t as f64;
            let camera = [0.35 + 0.008 * tf + 0.004 * (tf * 0.7).sin(), 0.4 + 0.004 * tf + 0.003 * (tf * 0.5).cos()];
            let bytes = width * s * 3;
            let (mut raw, mut gt, mut mask) = (Vec::with_capacity(bytes), Vec::with_capacity(bytes), Vec::with_capacity(bytes));
            for y in 0..s {
                for x in 0..width {
                    let view = [(x as f64 + 0.5) * pixel, (y as f64 + 0.5) * pixel];
                    let background = to_u8(scene.colour([camera[0] + view[0], camera[1] + view[1]], pixel));
                    let d = hand_distance(view, t, n, aspect);
                    gt.extend(background);
                    raw.extend(if d < 0.0 { to_u8(skin(view, d, opts.seed)) } else { background });
                    mask.extend([if d < 0.0 { 255 } else { 0 }; 3]);
                }
            }
            let image = |data| Rgb8 { width, height: s, data };
            clip.names.push(frame_name(t));
            clip.raw.push(image(raw));
            clip.gt.push(image(gt));
            clip.masks.push(image(mask));
        }
        clip
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clips_are_deterministic_and_the_hand_moves() {
        let opts = SynthOptions { size: 32, frames: 5, seed: 3 };
        let (a, b) = (SynthClip::generate(&opts), SynthClip::generate(&opts));
        assert_eq!(a.raw, b.raw);
        assert_ne!(a.raw[0], SynthClip::generate(&SynthOptions { seed: 4, ..opts.clone() }).raw[0]);
        let covered = |m: &Rgb8| m.data.iter().filter(|&&v| v == 255).count() / 3;
        assert!(a.masks.iter().all(|m| covered(m) > 0 && covered(m) < 32 * 32));
        assert_ne!(a.masks[0], a.masks[4]);
        let wide = SynthClip::generate_wide(&opts, 57);
        assert_eq!((wide.raw[0].width, wide.raw[0].height), (57, 32));
        // The hand crosses the whole width: its mean column moves by more than half of it.
        let mean_column = |m: &Rgb8| {
            let xs: Vec<usize> = (0..m.width * m.height).filter(|p| m.data[p * 3] == 255).map(|p| p % m.width).collect();
            xs.iter().sum::<usize>() as f64 / xs.len() as f64
        };
        assert!(mean_column(&wide.masks[4]) - mean_column(&wide.masks[0]) > 57.0 / 2.0);
        for ((raw, gt), mask) in a.raw.iter().zip(&a.gt).zip(&a.masks) {
            let outside_equal = (0..raw.data.len()).all(|i| mask.data[i] == 255 || raw.data[i] == gt.data[i]);
            assert!(outside_equal, "raw is the ground truth outside the hand");
        }
    }
}
