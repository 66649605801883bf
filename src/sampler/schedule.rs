//! The DDIM schedule as the demo runs it (VIDM-SPEC §5.3-5.4, LDM `make_ddim_*`).

/// A step's scalars: one definition, the GPU layout of the step buffer (`ops::sampler`).
pub use crate::ops::sampler::StepScalars;

/// A schedule's steps or eta out of range (the checks live in `limits`, shared with the CLI flags).
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct DdimScheduleError(#[from] crate::limits::LimitError);

impl crate::setting::Worded for DdimScheduleError {
    fn write_in(&self, words: crate::setting::Words, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.write_in(words, f)
    }
}

#[derive(Clone, Debug)]
pub struct DdimSchedule {
    /// τ ascending: range(0, T, T / steps) + 1.
    pub timesteps: Vec<u32>,
    pub alphas: Vec<f32>,
    pub alphas_prev: Vec<f32>,
    pub sigmas: Vec<f32>,
}

impl DdimSchedule {
    /// From the float32 ᾱ buffer (the checkpoint's `alphas_cumprod`, or `linear_alphas_cumprod`).
    pub fn new(alphas_cumprod: &[f32], steps: usize, eta: f64) -> Result<DdimSchedule, DdimScheduleError> {
        let total = alphas_cumprod.len();
        crate::limits::steps_of_model(steps, total)?;
        crate::limits::eta(eta)?;
        let stride = total / steps;
        let timesteps: Vec<u32> = (0..total).step_by(stride).map(|t| t as u32 + 1).filter(|&t| (t as usize) < total).collect();
        let alphas: Vec<f32> = timesteps.iter().map(|&t| alphas_cumprod[t as usize]).collect();
        let alphas_prev: Vec<f32> = std::iter::once(alphas_cumprod[0]).chain(alphas[..alphas.len() - 1].iter().copied()).collect();
        let sigmas = alphas
            .iter()
            .zip(&alphas_prev)
            .map(|(&a, &ap)| {
                // LDM's `(1 - ap) / (1 - a) * (1 - a / ap)` mixes numpy float64 with the float32
                // torch ᾱ: `1 - a` is a float32 op, and ndarray / tensor runs torch's
                // `reciprocal() * other`, a float32 reciprocal. This reproduces its sigmas exactly.
                let reciprocal = 1.0f32 / (1.0f32 - a);
                let (a, ap) = (a as f64, ap as f64);
                (eta * (reciprocal as f64 * (1.0 - ap) * (1.0 - a / ap)).sqrt()) as f32
            })
            .collect();
        Ok(DdimSchedule { timesteps, alphas, alphas_prev, sigmas })
    }

    pub fn len(&self) -> usize {
        self.timesteps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.timesteps.is_empty()
    }

    /// Scalars of iteration `i` (0 = the first step, at the largest t).
    pub fn step(&self, i: usize) -> StepScalars {
        let k = self.len() - 1 - i;
        let (a, ap, sigma) = (self.alphas[k], self.alphas_prev[k], self.sigmas[k]);
        StepScalars {
            t: self.timesteps[k] as f32,
            sqrt_one_minus_a: (1.0 - a).sqrt(),
            sqrt_a: a.sqrt(),
            sqrt_a_prev: ap.sqrt(),
            dir: (1.0 - ap - sigma * sigma).sqrt(),
            sigma,
            index: i as u32,
        }
    }
}

/// ᾱ of the linear schedule (VIDM-SPEC §5.1): β = linspace(√start, √end, n)², cumulative product in
/// f64, stored as f32. Used when a weights file carries no `alphas_cumprod`.
pub fn linear_alphas_cumprod(start: f64, end: f64, n: usize) -> Vec<f32> {
    let (a, b) = (start.sqrt(), end.sqrt());
    let mut acc = 1.0f64;
    (0..n)
        .map(|i| {
            let s = if n == 1 { a } else { a + (b - a) * i as f64 / (n - 1) as f64 };
            acc *= 1.0 - s * s;
            acc as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_table_values() {
        let ac = linear_alphas_cumprod(0.0015, 0.0205, 1000);
        assert!((ac[0] - 0.9985).abs() < 1e-7 && (ac[999] - 9.6911e-5).abs() < 1e-8);
        let s = DdimSchedule::new(&ac, 200, 1.0).unwrap();
        assert_eq!(s.len(), 200);
        assert_eq!((s.timesteps[0], s.timesteps[199]), (1, 996));
        let first = s.step(0);
        assert_eq!(first.t, 996.0);
        assert!((first.sigma - 0.312560).abs() < 1e-6 && (first.dir - 0.949838).abs() < 1e-6);
        let last = s.step(199);
        assert_eq!(last.t, 1.0);
        assert!((last.sqrt_a_prev * last.sqrt_a_prev - 0.9985).abs() < 1e-6, "a_prev at the last step is ᾱ_0");
        assert!((last.sigma - 0.027433).abs() < 1e-6 && (last.dir - 0.027339).abs() < 1e-5);
    }
}
