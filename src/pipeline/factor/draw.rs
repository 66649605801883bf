//! Drawing the factorization: the abstraction's dot and the agent layer.

use crate::pipeline::image::{Mask, Point, Rgb8};

/// How the abstraction's dot is drawn: a filled disc.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DotStyle {
    pub radius: usize,
    pub colour: [u8; 3],
}

impl Default for DotStyle {
    /// The paper's green dot.
    fn default() -> Self {
        DotStyle { radius: 5, colour: [0, 255, 0] }
    }
}

/// `img` with a disc of `style` centred on `p`, clipped to the image.
pub fn draw_dot(img: &Rgb8, p: Point, style: DotStyle) -> Rgb8 {
    let mut out = img.clone();
    // A disc larger than the image covers it; clamping keeps the arithmetic in range.
    let r = style.radius.min(img.width + img.height);
    for y in p.y.saturating_sub(r)..(p.y + r + 1).min(img.height) {
        for x in p.x.saturating_sub(r)..(p.x + r + 1).min(img.width) {
            if x.abs_diff(p.x).pow(2) + y.abs_diff(p.y).pow(2) <= r * r {
                out.data[(y * img.width + x) * 3..][..3].copy_from_slice(&style.colour);
            }
        }
    }
    out
}

/// I_agent: the agent's pixels on black, and its alpha (255 on the agent, 0 elsewhere).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AgentLayer {
    pub rgb: Rgb8,
    pub alpha: Vec<u8>,
}

impl AgentLayer {
    pub fn new(raw: &Rgb8, mask: &Mask) -> AgentLayer {
        let rgb = raw.data.chunks_exact(3).zip(&mask.data).flat_map(|(p, &m)| if m { [p[0], p[1], p[2]] } else { [0; 3] }).collect();
        AgentLayer { rgb: Rgb8 { width: raw.width, height: raw.height, data: rgb }, alpha: mask.to_plane() }
    }

    /// Interleaved RGBA bytes.
    pub fn to_rgba(&self) -> Vec<u8> {
        self.rgb.data.chunks_exact(3).zip(&self.alpha).flat_map(|(p, &a)| [p[0], p[1], p[2], a]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(width: usize, rows: &[&str]) -> Mask {
        Mask { width, height: rows.len(), data: rows.iter().flat_map(|r| r.chars().map(|c| c == '#')).collect() }
    }

    #[test]
    fn dot_is_a_clipped_disc() {
        let img = Rgb8 { width: 5, height: 4, data: vec![9; 60] };
        let out = draw_dot(&img, Point { x: 0, y: 0 }, DotStyle { radius: 1, colour: [0, 255, 0] });
        let green: Vec<usize> = (0..20).filter(|&p| out.data[p * 3..p * 3 + 3] == [0, 255, 0]).collect();
        assert_eq!(green, vec![0, 1, 5]);
    }

    #[test]
    fn agent_layer_keeps_only_the_agent() {
        let raw = Rgb8 { width: 2, height: 1, data: vec![1, 2, 3, 4, 5, 6] };
        let layer = AgentLayer::new(&raw, &mask(2, &[".#"]));
        assert_eq!(layer.to_rgba(), vec![0, 0, 0, 0, 4, 5, 6, 255]);
    }
}
