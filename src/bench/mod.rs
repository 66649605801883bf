//! `vidm bench`: per-kernel rows at the layer shapes of a model config, and whole U-Net evaluations
//! (one recorded DDIM step), each with its FLOPs and bytes and its distance from two rates measured
//! in the same run: the best GEMM rate (every conv is a GEMM: M = pixels, N = cout, K = cin * k²,
//! and large 1x1s are plain ones) and the best streaming rate (channel concat, a copy).
//! `tools/torch_baseline.py` reads the rows' cases from the JSON and times the same rows in PyTorch.
//!
//! The counts are the recorded ops' own (`gpu::Cost`, summed by `cost`); `cases` plans the rows,
//! `measure` times them, `report` renders the table.

pub mod cases;
pub mod cost;
pub mod first_push;
pub mod measure;
pub mod report;
pub mod segmenter;
mod timing;

pub use cases::{plan, Case, Kernel, Planned, UnetCase, VqCase};
pub use cost::{step_costs, OpCost, OpKind};
pub use measure::run;
pub use report::{Report, Row};

use crate::gpu::{AdapterRequest, Gpu, GpuError};
use crate::model::config::ConfigError;
use crate::pipeline::{EngineError, Precision};
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Segment(#[from] crate::pipeline::segment::SegmentError),
    #[error(transparent)]
    Factor(#[from] crate::pipeline::factor::FactorError),
    #[error("{0}")]
    Option(String),
    #[error(transparent)]
    Limit(#[from] crate::limits::LimitError),
    #[error(transparent)]
    SaveSchedules(#[from] crate::gpu::tune::SaveError),
}

impl crate::setting::Worded for BenchError {
    fn write_in(&self, words: crate::setting::Words, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BenchError::Engine(e) => e.write_in(words, f),
            BenchError::Segment(e) => e.write_in(words, f),
            BenchError::Factor(e) => e.write_in(words, f),
            BenchError::Limit(e) => e.write_in(words, f),
            other => std::fmt::Display::fmt(other, f),
        }
    }
}

/// What `vidm bench` runs (the CLI maps its flags onto this).
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// CI-sized: kernel rows at the medium config's shapes, tiny and medium U-Nets, one run each.
    pub short: bool,
    /// Only the per-kernel rows.
    pub kernels: bool,
    /// Only the whole-U-Net rows (plus the GEMM and streaming probes they are compared with).
    pub unet: bool,
    /// Only the segmenter's rows (plus the probes): per frame for each architecture, and whole
    /// factorized frames (segment + a tiny random VIDM). Not in the default selection.
    pub segmenter: bool,
    /// Segmenter architectures [empty: resnet50, resnet101, mobilenet_v3_large].
    pub seg_architectures: Vec<String>,
    /// The segmenter rows' frame: its shorter side, the preset's size (torchvision's 520).
    pub seg_size: usize,
    /// DDIM steps of the factorized-frame rows (the paper's 200); 0: no factorized-frame rows.
    pub factor_steps: usize,
    /// Only the first-push rows (not run by default): a stream's first push after its build
    /// against the median of the next `runs`, per `config` (tiny and medium unless given).
    pub first_push: bool,
    /// U-Net presets to evaluate [empty: tiny, medium, full, ldm-tiny, ldm-full; short: tiny, medium].
    pub config: Vec<String>,
    /// Preset whose layer shapes the kernel rows use [None: full; short: medium].
    pub shapes: Option<String>,
    /// Timed runs per row after the warm-up [None: 5; short: 1].
    pub runs: Option<usize>,
    /// A row stops taking runs once they have used this many seconds.
    pub budget_s: f64,
    /// Also write the report as JSON.
    pub json: Option<PathBuf>,
    /// Print the planned rows (cases, FLOPs, bytes) as JSON without running anything.
    pub list: bool,
    /// Only the rows whose name contains one of these [empty: every selected row]; probes always run.
    pub only: Vec<String>,
    pub adapter: Option<String>,
    pub seed: u64,
    /// Storage of the kernel rows' tensors and the U-Nets' weights and activations (quantisation
    /// stays f32, as in the engine); bytes are counted at that width.
    pub precision: Precision,
    /// Run the rows in a tuning phase: the adapter's table forgotten, every shape they record
    /// timed (within `tune_budget_s`), the table saved; the rows then run the tuned schedules.
    pub tune: bool,
    pub tune_budget_s: f64,
    /// None: `VIDM_SCHEDULE`, else the cached table.
    pub schedules: Option<crate::gpu::SchedulePolicy>,
}

impl Default for BenchOptions {
    fn default() -> BenchOptions {
        BenchOptions {
            short: false,
            kernels: false,
            unet: false,
            segmenter: false,
            seg_architectures: Vec::new(),
            seg_size: crate::model::deeplab::preset::DEFAULT_SIZE,
            factor_steps: crate::pipeline::factor::diffusion::Sampling::default().steps,
            first_push: false,
            config: Vec::new(),
            shapes: None,
            runs: None,
            budget_s: 10.0,
            json: None,
            list: false,
            only: Vec::new(),
            adapter: None,
            seed: 1,
            precision: Precision::F32,
            tune: false,
            tune_budget_s: crate::gpu::tune::DEFAULT_TUNE_BUDGET_S,
            schedules: None,
        }
    }
}

impl BenchOptions {
    fn configs(&self) -> Vec<String> {
        match (self.config.is_empty(), self.short) {
            (false, _) => self.config.clone(),
            (true, true) => vec!["tiny".into(), "medium".into()],
            (true, false) => ["tiny", "medium", "full", "ldm-tiny", "ldm-full"].map(String::from).to_vec(),
        }
    }

    fn shapes(&self) -> String {
        self.shapes.clone().unwrap_or_else(|| if self.short { "medium" } else { "full" }.into())
    }

    fn runs(&self) -> usize {
        self.runs.unwrap_or(if self.short { 1 } else { 5 }).max(1)
    }

    /// (kernels, U-Nets, segmenter, first pushes); no flag means the first two.
    fn wants(&self) -> (bool, bool, bool, bool) {
        let none = !(self.kernels || self.unet || self.segmenter || self.first_push);
        (self.kernels || none, self.unet || none, self.segmenter, self.first_push)
    }

    /// The adapter and schedule policy every device of the run is opened with.
    fn adapter_request(&self) -> AdapterRequest {
        AdapterRequest { schedules: self.schedules.clone(), ..AdapterRequest::from_arg_or_env(self.adapter.clone()) }
    }

    fn gpu(&self) -> Result<std::sync::Arc<Gpu>, GpuError> {
        Gpu::new(&self.adapter_request())
    }
}

/// `vidm bench`: the table on stdout, progress on stderr, JSON when asked.
pub fn main(opts: &BenchOptions) -> Result<(), BenchError> {
    let text = if opts.list {
        let gpu = opts.gpu()?;
        let cases = plan(opts, &gpu)?;
        serde_json::to_string_pretty(&serde_json::json!({ "cases": cases }))?
    } else {
        let report = run(opts, &mut |line| eprintln!("{line}"))?;
        print!("{}", report.table());
        if opts.tune {
            print!("schedules tuned on {}:\n{}", report.adapter, crate::gpu::tune::choices_report(&report.schedules));
        }
        serde_json::to_string_pretty(&report)?
    };
    match &opts.json {
        Some(path) => std::fs::write(path, text + "\n")?,
        None if opts.list => println!("{text}"),
        None => {}
    }
    Ok(())
}
