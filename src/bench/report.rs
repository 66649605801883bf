//! The report: rows with their rates against the adapter's peaks and the best GEMM and streaming
//! rows, as a table and JSON.

use super::Planned;
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct Row {
    #[serde(flatten)]
    pub planned: Planned,
    pub warmup: usize,
    pub runs: usize,
    /// Median GPU time from timestamps (sum over the dispatches), else median wall time.
    pub time_ms: f64,
    /// Median wall time of a timed run: submit to completion (with timestamps, of the profiled run).
    pub wall_ms: f64,
    pub gflops: f64,
    pub gbps: f64,
    /// GFLOP/s over the run's best GEMM GFLOP/s.
    pub of_best_gemm: f64,
    /// GFLOP/s over the run's best 3x3 conv GFLOP/s (the rows of kind conv3x3: undilated, any stride).
    pub of_best_conv3x3: f64,
    /// Which floor is higher: "flops" (gflop / best GEMM rate) or "bytes" (gbytes / best streaming rate).
    pub bound: String,
    /// The higher floor over time_ms: 1 = at the floor.
    pub of_floor: f64,
    /// GFLOP/s over the adapter's arithmetic peak (the register-only FMA row of the run).
    pub of_arith_peak: f64,
    /// GB/s over the adapter's streaming peak (the vec4 copy row of the run).
    pub of_stream_peak: f64,
    /// The roofline's floor over time_ms: max(gflop / arithmetic peak, gbytes / streaming peak),
    /// so 1 = as fast as the adapter can go, whatever the engine's own kernels reach.
    pub of_roofline: f64,
    pub dispatches: usize,
    /// U-Net rows: median host time for one evaluation's encode + submit (the step call's return).
    pub host_submit_ms: Option<f64>,
    /// Segmenter rows: the frame's ops by layer kind.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub layers: Vec<LayerShare>,
    /// First-push rows: the build and the first push beside the later pushes' median (`time_ms`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_push: Option<FirstPush>,
    /// Peak rows: how far the slowest of their runs fell below the fastest (the row's), as a
    /// fraction of the fastest.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spread: Option<f64>,
}

/// A stream's first push after its factorizer was built.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct FirstPush {
    /// The engine (weights uploaded) and the warm-up.
    pub build_ms: f64,
    /// The warm-up's part: recording and compiling what pushes run.
    pub warm_up_ms: f64,
    pub first_ms: f64,
    /// The first push over the median of the next ones: 1 is a steady first frame.
    pub of_median: f64,
}

/// One layer kind's part of a segmenter frame.
#[derive(Clone, Debug, Serialize)]
pub struct LayerShare {
    pub kind: String,
    pub ops: usize,
    pub gflop: f64,
    pub gbytes: f64,
    /// Summed per-dispatch GPU time of one profiled run; None without timestamps.
    pub time_ms: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub tool: String,
    pub adapter: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub timing: String,
    pub date: String,
    pub short: bool,
    pub shapes: String,
    pub precision: String,
    pub cpus: usize,
    /// /proc/loadavg before and after: other work on the machine skews CPU-adapter timings.
    pub load_before: Option<String>,
    pub load_after: Option<String>,
    pub best_gemm_gflops: f64,
    pub best_gemm_row: String,
    /// The best 3x3 conv row (kind conv3x3): the yardstick of the segmenter's convs and frames.
    pub best_conv3x3_gflops: f64,
    pub best_conv3x3_row: String,
    pub best_stream_gbps: f64,
    pub best_stream_row: String,
    /// The adapter's arithmetic peak: the register-only FMA row (shaders/peak.wgsl).
    pub arith_peak_gflops: f64,
    pub arith_peak_row: String,
    /// The adapter's streaming peak: the vec4 copy row, larger than the caches.
    pub stream_peak_gbps: f64,
    pub stream_peak_row: String,
    /// The schedules the adapter's tuner knows after the run (measured now or read from its cache).
    pub schedules: crate::gpu::tune::Choices,
    /// Their id (`vidm info`'s schedule table), to tell whether two runs recorded the same kernels.
    pub schedule_table: crate::gpu::tune::TableId,
    pub rows: Vec<Row>,
}
/// ISO 8601 UTC of a Unix time, to the second.
pub fn utc(secs: u64) -> String {
    humantime::format_rfc3339_seconds(std::time::UNIX_EPOCH + std::time::Duration::from_secs(secs)).to_string()
}

pub(super) fn num(v: f64) -> String {
    match v.abs() {
        a if !a.is_finite() => "-".into(),
        a if a >= 100.0 => format!("{v:.0}"),
        a if a >= 10.0 => format!("{v:.1}"),
        a if a >= 1.0 => format!("{v:.2}"),
        _ => format!("{v:.3}"),
    }
}

fn pct(v: f64) -> String {
    if !v.is_finite() {
        "-".into()
    } else if v < 0.1 {
        format!("{:.1}%", v * 100.0)
    } else {
        format!("{:.0}%", v * 100.0)
    }
}

/// A Markdown table (pastes into BENCHMARKS.md); the first two columns left-aligned, the rest
/// right-aligned.
fn render(header: &[&str], cells: &[Vec<String>]) -> String {
    let mut table = comfy_table::Table::new();
    table.load_preset(comfy_table::presets::ASCII_MARKDOWN).set_header(header.iter().copied());
    table.add_rows(cells.iter().cloned());
    for c in 2..header.len() {
        if let Some(column) = table.column_mut(c) {
            column.set_cell_alignment(comfy_table::CellAlignment::Right);
        }
    }
    table.to_string() + "\n"
}

impl Report {
    pub fn table(&self) -> String {
        let mut out = format!("vidm bench: {} ({}, {}), driver {}\n", self.adapter, self.backend, self.device_type, self.driver);
        out += &format!("timing: {}; schedule table {}\n", self.timing, self.schedule_table);
        let load = |l: &Option<String>| l.clone().unwrap_or_else(|| "?".into());
        out += &format!(
            "{} ({} mode, kernel shapes of '{}', {} storage); {} CPUs, load {} -> {}\n",
            self.date,
            if self.short { "short" } else { "full" },
            self.shapes,
            self.precision,
            self.cpus,
            load(&self.load_before),
            load(&self.load_after)
        );
        let spread = |kind: &str| {
            self.rows
                .iter()
                .find(|r| r.planned.kind == kind)
                .and_then(|r| r.spread.map(|s| format!(", {} runs, spread {}", r.runs, pct(s))))
        };
        out += &format!(
            "adapter peaks: arithmetic {} GFLOP/s ({}{}), streaming {} GB/s ({}{})\n",
            num(self.arith_peak_gflops),
            self.arith_peak_row,
            spread("fma_peak").unwrap_or_default(),
            num(self.stream_peak_gbps),
            self.stream_peak_row,
            spread("copy_peak").unwrap_or_default()
        );
        out += &format!(
            "best GEMM {} GFLOP/s ({}, {} of the arithmetic peak); best streaming {} GB/s ({}, {} of the streaming peak)\n\n",
            num(self.best_gemm_gflops),
            self.best_gemm_row,
            pct(self.best_gemm_gflops / self.arith_peak_gflops),
            num(self.best_stream_gbps),
            self.best_stream_row,
            pct(self.best_stream_gbps / self.stream_peak_gbps)
        );
        if self.best_conv3x3_gflops.is_finite() {
            out += &format!("best 3x3 conv {} GFLOP/s ({})\n\n", num(self.best_conv3x3_gflops), self.best_conv3x3_row);
        }
        let cells: Vec<Vec<String>> = self
            .rows
            .iter()
            .map(|r| {
                let p = &r.planned;
                vec![
                    p.name.clone(),
                    p.shape.clone(),
                    r.runs.to_string(),
                    num(r.time_ms),
                    num(r.gflops),
                    num(r.gbps),
                    pct(r.of_best_gemm),
                    pct(r.of_best_conv3x3),
                    r.bound.clone(),
                    pct(r.of_floor),
                    pct(r.of_arith_peak),
                    pct(r.of_stream_peak),
                    pct(r.of_roofline),
                ]
            })
            .collect();
        let header = [
            "row",
            "shape",
            "runs",
            "ms",
            "GFLOP/s",
            "GB/s",
            "of GEMM",
            "of 3x3",
            "bound",
            "of floor",
            "of FMA peak",
            "of copy peak",
            "of roofline",
        ];
        out += &render(&header, &cells);
        let unets: Vec<Vec<String>> = self
            .rows
            .iter()
            .filter(|r| r.planned.kind == "unet")
            .map(|r| {
                let host = r.host_submit_ms.map_or("-".into(), num);
                vec![
                    r.planned.name.clone(),
                    num(r.planned.gflop),
                    num(r.planned.gbytes),
                    r.dispatches.to_string(),
                    num(r.time_ms),
                    num(r.wall_ms),
                    host,
                    num(200.0 * r.wall_ms / 1e3),
                ]
            })
            .collect();
        for r in self.rows.iter().filter(|r| !r.layers.is_empty()) {
            let total_ms: f64 = r.layers.iter().filter_map(|l| l.time_ms).sum();
            let cells: Vec<Vec<String>> = r
                .layers
                .iter()
                .map(|l| {
                    let (time, share, rate, of3) = match l.time_ms {
                        Some(t) => {
                            let gflops = l.gflop / (t / 1e3);
                            (num(t), pct(t / total_ms), num(gflops), pct(gflops / self.best_conv3x3_gflops))
                        }
                        None => ("-".into(), "-".into(), "-".into(), "-".into()),
                    };
                    vec![l.kind.clone(), l.ops.to_string(), num(l.gflop), pct(l.gflop / r.planned.gflop), time, share, rate, of3]
                })
                .collect();
            out += &format!("\n{} by layer kind (one profiled run, {} ms of dispatches)\n", r.planned.name, num(total_ms));
            out += &render(&["layer kind", "ops", "GFLOP", "of FLOPs", "ms", "of time", "GFLOP/s", "of 3x3"], &cells);
        }
        let pushes: Vec<Vec<String>> = self
            .rows
            .iter()
            .filter_map(|r| {
                let f = r.first_push?;
                let (build, warm_up) = (num(f.build_ms / 1e3), num(f.warm_up_ms / 1e3));
                Some(vec![r.planned.name.clone(), build, warm_up, num(f.first_ms), r.runs.to_string(), num(r.wall_ms), num(f.of_median)])
            })
            .collect();
        if !pushes.is_empty() {
            out += "\n";
            out += &render(&["first push", "build s", "warm-up s", "first ms", "next", "median ms", "first / median"], &pushes);
        }
        if !unets.is_empty() {
            out += "\n";
            out += &render(
                &["U-Net step", "GFLOP", "GB moved", "dispatches", "ms", "wall ms", "host submit ms", "s/frame at 200 steps (wall)"],
                &unets,
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates() {
        assert_eq!(utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc(1_700_000_000), "2023-11-14T22:13:20Z");
        assert_eq!(utc(951_782_400), "2000-02-29T00:00:00Z");
    }
}
