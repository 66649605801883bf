//! Shared by the op tests: one device for the whole test binary, random inputs, element-wise checks.

use crate::gpu::{AdapterRequest, Gpu};
use crate::rng::Normal;
use std::sync::{Arc, OnceLock};

pub fn gpu() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| Gpu::new(&AdapterRequest::from_arg_or_env(None)).unwrap_or_else(|e| panic!("{e}"))).clone()
}

pub fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Normal::new(seed);
    (0..n).map(|_| rng.sample()).collect()
}

/// Every element within `atol + rtol * |want|`; reports the worst element.
pub fn assert_close(got: &[f32], want: &[f32], atol: f32, rtol: f32, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let excess = |i: usize| {
        let e = (got[i] - want[i]).abs() - (atol + rtol * want[i].abs());
        if e.is_nan() { f32::INFINITY } else { e }
    };
    let worst = (0..got.len()).max_by(|&a, &b| excess(a).total_cmp(&excess(b)));
    if let Some(i) = worst.filter(|&i| excess(i) > 0.0) {
        panic!("{what}[{i}]: got {}, want {} (tolerance {atol} + {rtol}*|want|)", got[i], want[i]);
    }
}
