//! Samples of a row's runs and the row they make: shared by every kind of measurement
//! (`measure.rs`, `segmenter.rs`), so neither needs the other.

use super::report::Row;
use super::{BenchError, Planned};
use std::time::{Duration, Instant};

#[derive(Default)]
pub(super) struct Samples {
    pub(super) wall: Vec<f64>,
    pub(super) gpu: Vec<f64>,
    pub(super) host: Vec<f64>,
}

pub(super) fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn median(v: &[f64]) -> Option<f64> {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    (n > 0).then(|| if n % 2 == 1 { s[n / 2] } else { (s[n / 2 - 1] + s[n / 2]) / 2.0 })
}

/// `warmup` untimed calls, then timed ones until `runs` or until the next would pass `budget`
/// (at least one). `once` adds its samples.
pub(super) fn sample(
    warmup: usize,
    runs: usize,
    budget: Duration,
    mut once: impl FnMut(&mut Samples) -> Result<(), BenchError>,
) -> Result<Samples, BenchError> {
    let mut scratch = Samples::default();
    for _ in 0..warmup {
        once(&mut scratch)?;
    }
    let mut s = Samples::default();
    let start = Instant::now();
    let mut count = 0;
    while count < runs {
        let t0 = Instant::now();
        once(&mut s)?;
        count += 1;
        if start.elapsed() + t0.elapsed() > budget {
            break;
        }
    }
    Ok(s)
}

pub(super) fn row(planned: Planned, warmup: usize, s: &Samples, dispatches: usize) -> Row {
    let wall = median(&s.wall).unwrap_or(f64::NAN);
    let time_ms = median(&s.gpu).unwrap_or(wall);
    let secs = time_ms / 1e3;
    Row {
        warmup,
        runs: s.wall.len(),
        time_ms,
        wall_ms: wall,
        gflops: planned.gflop / secs,
        gbps: planned.gbytes / secs,
        of_best_gemm: f64::NAN,
        of_best_conv3x3: f64::NAN,
        bound: String::new(),
        of_floor: f64::NAN,
        of_arith_peak: f64::NAN,
        of_stream_peak: f64::NAN,
        of_roofline: f64::NAN,
        dispatches,
        host_submit_ms: median(&s.host),
        layers: Vec::new(),
        first_push: None,
        spread: None,
        planned,
    }
}
