//! The seedable N(0, 1) source: x_T and the per-step DDIM noise, random test inputs and weights.
//!
//! Algorithm (fixed, so a seed gives the same numbers on every platform):
//! 1. state = xoshiro256++ seeded with four successive SplitMix64 outputs of `seed`;
//! 2. a uniform u in (0, 1) is `((next >> 11) as f64 + 0.5) / 2^53`;
//! 3. pairs (u1, u2) become r = sqrt(-2 ln u1), z0 = r cos(2 pi u2), z1 = r sin(2 pi u2) in f64
//!    (Box-Muller), emitted z0 then z1, each rounded to f32.
//!
//! The authors' CUDA Philox stream cannot be reproduced; any correct N(0, 1) source is equivalent
//! (VIDM-SPEC §5.5), and exact replays use injected noise instead (`--noise`).

pub struct Normal {
    s: [u64; 4],
    spare: Option<f32>,
}

fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Normal {
    pub fn new(seed: u64) -> Normal {
        let mut sm = seed;
        let s = [splitmix64(&mut sm), splitmix64(&mut sm), splitmix64(&mut sm), splitmix64(&mut sm)];
        Normal { s, spare: None }
    }

    fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    pub fn sample(&mut self) -> f32 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let r = (-2.0 * self.uniform().ln()).sqrt();
        let theta = 2.0 * std::f64::consts::PI * self.uniform();
        self.spare = Some((r * theta.sin()) as f32);
        (r * theta.cos()) as f32
    }

    pub fn fill(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.sample()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_stream_is_fixed_and_standard_normal() {
        let mut a = Normal::new(7);
        let mut b = Normal::new(7);
        let xs = a.fill(200_000);
        assert_eq!(xs[..100], b.fill(100)[..]);
        assert_ne!(xs[..100], Normal::new(8).fill(100)[..]);
        let mean = xs.iter().map(|&v| v as f64).sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.01, "mean {mean} var {var}");
    }
}
