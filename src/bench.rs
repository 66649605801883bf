//! `vidm bench`: per-kernel rows at the layer shapes of a model config, and whole U-Net evaluations
//! (one recorded DDIM step), each with napkin-math FLOPs and bytes and its distance from two rates
//! measured in the same run: the best GEMM rate (every conv is a GEMM: M = pixels, N = cout,
//! K = cin * k², and large 1x1s are plain ones) and the best streaming rate (channel concat, a copy). `tools/torch_baseline.py` reads the
//! rows' cases from this JSON and times the same rows in PyTorch.

use crate::gpu::{AdapterRequest, DType, Gpu, GpuError, Program, Recorder, Tensor};
use crate::model::config::{ConfigError, UNetConfig};
use crate::model::ModelConfig;
use crate::ops::attention::attention;
use crate::ops::concat::concat_channels;
use crate::ops::conv::{conv2d, ConvFusion, ConvGeometry, ConvWeights};
use crate::ops::group_norm::{group_norm, GroupNormWeights};
use crate::ops::quantize::quantize;
use crate::ops::resample::Resample;
use crate::pipeline::{Engine, EngineError, EngineOptions, Precision};
use crate::rng::Normal;
use crate::sampler::NoiseInput;
use serde::Serialize;
use std::path::PathBuf;
use std::time::{Duration, Instant};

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
}

#[derive(clap::Parser, Clone, Debug)]
pub struct BenchOptions {
    /// CI-sized: kernel rows at the medium config's shapes, tiny and medium U-Nets, one run each.
    #[arg(long)]
    pub short: bool,
    /// Only the per-kernel rows.
    #[arg(long)]
    pub kernels: bool,
    /// Only the whole-U-Net rows (plus the GEMM and streaming probes they are compared with).
    #[arg(long)]
    pub unet: bool,
    /// U-Net presets to evaluate, comma-separated [default: tiny,medium,full; short: tiny,medium].
    #[arg(long, value_delimiter = ',')]
    pub config: Vec<String>,
    /// Preset whose layer shapes the kernel rows use [default: full; short: medium].
    #[arg(long)]
    pub shapes: Option<String>,
    /// Timed runs per row after the warm-up [default: 5; short: 1].
    #[arg(long)]
    pub runs: Option<usize>,
    /// A row stops taking runs once they have used this many seconds.
    #[arg(long, default_value_t = 10.0)]
    pub budget_s: f64,
    /// Also write the report as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Print the planned rows (cases, FLOPs, bytes) as JSON without running anything.
    #[arg(long)]
    pub list: bool,
    #[arg(long)]
    pub adapter: Option<String>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Storage of the kernel rows' tensors and the U-Nets' weights and activations (quantisation
    /// stays f32, as in the engine); bytes are counted at that width.
    #[arg(long, value_enum, default_value = "f32")]
    pub precision: Precision,
}

impl BenchOptions {
    fn configs(&self) -> Vec<String> {
        match (self.config.is_empty(), self.short) {
            (false, _) => self.config.clone(),
            (true, true) => vec!["tiny".into(), "medium".into()],
            (true, false) => vec!["tiny".into(), "medium".into(), "full".into()],
        }
    }

    fn shapes(&self) -> String {
        self.shapes.clone().unwrap_or_else(|| if self.short { "medium" } else { "full" }.into())
    }

    fn runs(&self) -> usize {
        self.runs.unwrap_or(if self.short { 1 } else { 5 }).max(1)
    }

    /// Neither flag means both.
    fn wants(&self) -> (bool, bool) {
        (self.kernels || !self.unet, self.unet || !self.kernels)
    }
}

// ---------------------------------------------------------------------------------------------
// Napkin math: FLOPs count multiply-adds as 2 and nothing else (bias, GroupNorm, softmax and other
// elementwise work are excluded, as in VIDM-SPEC §8); bytes are every input, weight and output read
// or written once, in f32.

/// (FLOPs, bytes) of a conv reading `px_in` and writing `px_out` pixels, plus `extra` read elements
/// (a fused residual).
fn conv_cost(px_in: f64, px_out: f64, cin: usize, cout: usize, k: usize, extra: f64) -> (f64, f64) {
    let (cin, cout, taps) = (cin as f64, cout as f64, (k * k) as f64);
    (2.0 * px_out * cin * cout * taps, 4.0 * (px_in * cin + px_out * cout + cin * cout * taps + cout + extra))
}

/// The categories of VIDM-SPEC §8.2's FLOP table, plus the ops it leaves out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OpKind {
    /// Per-frame 3x3 convs, the input conv included.
    Conv3x3,
    Skip1x1,
    /// Attention qkv and proj_out.
    AttnProj,
    AttnScores,
    AttnValues,
    TimeJoin,
    FinalConv,
    Linear,
    GroupNorm,
    /// Concat, resampling, input assembly, the DDIM update.
    Elementwise,
}

#[derive(Clone, Copy, Debug)]
pub struct OpCost {
    pub kind: OpKind,
    /// Latent side length the op runs at (0 for the linears).
    pub side: usize,
    pub flops: f64,
    pub bytes: f64,
}

/// Walks one U-Net evaluation (plus input assembly and the DDIM update) as `model::unet` records it.
struct Walk {
    b: usize,
    t: usize,
    emb: usize,
    ops: Vec<OpCost>,
}

impl Walk {
    fn push(&mut self, kind: OpKind, side: usize, (flops, bytes): (f64, f64)) {
        self.ops.push(OpCost { kind, side, flops, bytes });
    }

    /// Per-frame conv (3x3 or 1x1 by kind) over `frames` frames at `side`, optionally adding a
    /// residual of its output size.
    fn conv(&mut self, kind: OpKind, cin: usize, cout: usize, side: usize, frames: usize, residual: bool) {
        let k = if matches!(kind, OpKind::Conv3x3 | OpKind::FinalConv) { 3 } else { 1 };
        let px = (self.b * frames * side * side) as f64;
        self.push(kind, side, conv_cost(px, px, cin, cout, k, if residual { px * cout as f64 } else { 0.0 }));
    }

    fn gn(&mut self, c: usize, side: usize) {
        let n = (self.b * c * self.t * side * side) as f64;
        self.push(OpKind::GroupNorm, side, (0.0, 4.0 * (2.0 * n + 2.0 * c as f64)));
    }

    fn elementwise(&mut self, side: usize, read: usize, written: usize) {
        self.push(OpKind::Elementwise, side, (0.0, 4.0 * (read + written) as f64));
    }

    fn linear(&mut self, fin: usize, fout: usize) {
        let (b, fin, fout) = (self.b as f64, fin as f64, fout as f64);
        self.push(OpKind::Linear, 0, (2.0 * b * fin * fout, 4.0 * (fin * fout + fout + b * (fin + fout))));
    }

    /// ResBlock (VIDM-SPEC §3.5); returns the output side.
    fn res_block(&mut self, cin: usize, cout: usize, side: usize, resample: Option<Resample>) -> usize {
        self.gn(cin, side);
        let out = resample.map_or(side, |r| r.output(side));
        if resample.is_some() {
            let per = |s: usize| self.b * cin * self.t * s * s;
            self.elementwise(out, 2 * per(side), 2 * per(out));
        }
        self.linear(self.emb, cout);
        self.conv(OpKind::Conv3x3, cin, cout, out, self.t, false);
        self.gn(cout, out);
        if cin != cout {
            self.conv(OpKind::Skip1x1, cin, cout, out, self.t, false);
        }
        self.conv(OpKind::Conv3x3, cout, cout, out, self.t, true);
        out
    }

    /// AttentionBlock (§3.6) over all t * side² tokens.
    fn attention(&mut self, c: usize, side: usize) {
        let l = (self.t * side * side) as f64;
        let (b, cf) = (self.b as f64, c as f64);
        self.gn(c, side);
        self.conv(OpKind::AttnProj, c, 3 * c, side, self.t, false);
        self.push(OpKind::AttnScores, side, (2.0 * b * l * l * cf, 4.0 * b * 2.0 * cf * l));
        self.push(OpKind::AttnValues, side, (2.0 * b * l * l * cf, 4.0 * b * 2.0 * cf * l));
        self.conv(OpKind::AttnProj, c, c, side, self.t, true);
    }
}

/// The ops of one DDIM step for `batch` rows: input assembly, the U-Net, the update.
pub fn unet_costs(cfg: &UNetConfig, batch: usize) -> Vec<OpCost> {
    let (mc, t, s0) = (cfg.model_channels, cfg.frames, cfg.image_size);
    let levels = cfg.channel_mult.len();
    let attention_at = |ds: usize| cfg.attention_resolutions.contains(&ds);
    let mut w = Walk { b: batch, t, emb: 4 * mc, ops: Vec::new() };
    let plane = batch * s0 * s0;
    let cond_ch = cfg.in_channels - cfg.out_channels;
    w.elementwise(s0, plane * (cfg.out_channels + t * cond_ch), plane * t * cfg.in_channels);
    w.linear(mc, 4 * mc);
    w.linear(4 * mc, 4 * mc);
    w.conv(OpKind::Conv3x3, cfg.in_channels, mc, s0, t, false);

    let mut skips = vec![mc];
    let (mut ch, mut side, mut ds) = (mc, s0, 1);
    for (level, mult) in cfg.channel_mult.iter().enumerate() {
        for _ in 0..cfg.num_res_blocks {
            w.res_block(ch, mult * mc, side, None);
            ch = mult * mc;
            if attention_at(ds) {
                w.attention(ch, side);
            }
            skips.push(ch);
        }
        if level != levels - 1 {
            side = w.res_block(ch, ch, side, Some(Resample::AvgPool2x2));
            skips.push(ch);
            ds *= 2;
        }
    }
    w.res_block(ch, ch, side, None);
    w.attention(ch, side);
    w.res_block(ch, ch, side, None);
    for (level, mult) in cfg.channel_mult.iter().enumerate().rev() {
        for i in 0..=cfg.num_res_blocks {
            let skip = skips.pop().expect("one skip per input block");
            let n = batch * t * side * side;
            w.elementwise(side, n * (ch + skip), n * (ch + skip));
            w.res_block(ch + skip, mult * mc, side, None);
            ch = mult * mc;
            if attention_at(ds) {
                w.attention(ch, side);
            }
            if level > 0 && i == cfg.num_res_blocks {
                side = w.res_block(ch, ch, side, Some(Resample::Nearest2x));
                ds /= 2;
            }
        }
    }
    w.gn(mc, side);
    w.conv(OpKind::TimeJoin, mc * t, mc, side, 1, false);
    w.conv(OpKind::FinalConv, mc, cfg.out_channels, side, 1, false);
    let latent = plane * cfg.out_channels;
    w.elementwise(s0, 3 * latent, latent);
    w.ops
}

// ---------------------------------------------------------------------------------------------
// The rows.

/// One kernel launch as the bench records it; the JSON form is what tools/torch_baseline.py reads.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Kernel {
    /// x (B, C, T, H, W) -> cout channels.
    Conv {
        x: [usize; 5],
        cout: usize,
        k: usize,
        stride: usize,
        pad_before: usize,
        pad_after: usize,
    },
    GroupNorm {
        x: [usize; 5],
        groups: usize,
        silu: bool,
    },
    /// qkv (batch, 3 * heads * head_dim, tokens), legacy head-major layout.
    Attention {
        batch: usize,
        heads: usize,
        head_dim: usize,
        tokens: usize,
    },
    /// z (batch, channels, side, side) against `codes` codebook rows.
    Quantize {
        batch: usize,
        channels: usize,
        side: usize,
        codes: usize,
    },
    /// cat([a, b], dim=1) with b of `b_channels` channels.
    Concat {
        a: [usize; 5],
        b_channels: usize,
    },
}

/// A whole DDIM step of a preset; `model_yaml` is its config in the authors' layout.
#[derive(Clone, Debug, Serialize)]
pub struct UnetCase {
    pub config: String,
    pub batch: usize,
    pub model_yaml: String,
}

#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum Case {
    Kernel(Kernel),
    Unet(UnetCase),
}

/// A row before it runs.
#[derive(Clone, Debug, Serialize)]
pub struct Planned {
    pub name: String,
    /// conv3x3, conv1x1, group_norm, attention, quantize, concat or unet.
    pub kind: String,
    pub shape: String,
    pub case: Case,
    pub gflop: f64,
    pub gbytes: f64,
    /// A GEMM or streaming probe: runs even when only U-Net rows are wanted.
    #[serde(skip)]
    probe: bool,
}

fn dims(x: &[usize]) -> String {
    x.iter().map(|d| d.to_string()).collect::<Vec<_>>().join("x")
}

impl Kernel {
    fn geometry(&self) -> Option<ConvGeometry> {
        match *self {
            Kernel::Conv { k, stride, pad_before, pad_after, .. } => Some(ConvGeometry { k, stride, pad_before, pad_after }),
            _ => None,
        }
    }

    /// The storage type the row runs at under `precision`.
    fn dtype(&self, precision: DType) -> DType {
        match self {
            Kernel::Quantize { .. } => DType::F32,
            _ => precision,
        }
    }

    fn kind(&self) -> String {
        match self {
            Kernel::Conv { k, .. } => format!("conv{k}x{k}"),
            Kernel::GroupNorm { .. } => "group_norm".into(),
            Kernel::Attention { .. } => "attention".into(),
            Kernel::Quantize { .. } => "quantize".into(),
            Kernel::Concat { .. } => "concat".into(),
        }
    }

    fn shape(&self) -> String {
        match self {
            Kernel::Conv { x, cout, k, stride, .. } => {
                let s = if *stride > 1 { format!(" stride {stride}") } else { String::new() };
                format!("x {} w {cout}x{}x{k}x{k}{s}", dims(x), x[1])
            }
            Kernel::GroupNorm { x, groups, silu } => format!("x {} {groups} groups{}", dims(x), if *silu { " +SiLU" } else { "" }),
            Kernel::Attention { batch, heads, head_dim, tokens } => format!("{batch}x{heads} heads x {tokens} tokens x d{head_dim}"),
            Kernel::Quantize { batch, channels, side, codes } => format!("{} vectors of {channels} vs {codes} codes", batch * side * side),
            Kernel::Concat { a, b_channels } => {
                let mut b = *a;
                b[1] = *b_channels;
                format!("{} + {}", dims(a), dims(&b))
            }
        }
    }

    fn cost(&self) -> (f64, f64) {
        let n = |x: &[usize]| x.iter().product::<usize>() as f64;
        match self {
            Kernel::Conv { x, cout, k, .. } => {
                let geo = self.geometry().expect("a conv");
                let (ho, wo) = (geo.output(x[3]), geo.output(x[4]));
                conv_cost((x[0] * x[2] * x[3] * x[4]) as f64, (x[0] * x[2] * ho * wo) as f64, x[1], *cout, *k, 0.0)
            }
            Kernel::GroupNorm { x, .. } => (0.0, 4.0 * (2.0 * n(x) + 2.0 * x[1] as f64)),
            Kernel::Attention { batch, heads, head_dim, tokens } => {
                let (c, l) = ((heads * head_dim) as f64, *tokens as f64);
                (4.0 * *batch as f64 * l * l * c, 4.0 * *batch as f64 * 4.0 * c * l)
            }
            Kernel::Quantize { batch, channels, side, codes } => {
                let (v, c, k) = ((batch * side * side) as f64, *channels as f64, *codes as f64);
                (2.0 * v * c * k, 4.0 * (2.0 * v * c + k * c + v))
            }
            Kernel::Concat { a, b_channels } => {
                let (na, nb) = (n(a), n(a) / a[1] as f64 * *b_channels as f64);
                (0.0, 4.0 * 2.0 * (na + nb))
            }
        }
    }

    /// Records the op on N(0, 1) inputs (conv weights scaled by 1/sqrt(fan_in)), stored as `dtype`
    /// (quantisation: f32).
    fn record(&self, gpu: &Gpu, seed: u64, dtype: DType) -> Result<Program, GpuError> {
        let dtype = self.dtype(dtype);
        let mut rng = Normal::new(seed);
        let mut random = |shape: &[usize]| Tensor::from_f32_as(gpu, &rng.fill(shape.iter().product()), shape, dtype, "bench input");
        let mut rec = Recorder::new(gpu).with_activations(dtype);
        match self {
            Kernel::Conv { x, cout, k, .. } => {
                let cin = x[1];
                let xt = random(x)?;
                let scale = 1.0 / ((cin * k * k) as f32).sqrt();
                let w: Vec<f32> = Normal::new(seed + 1).fill(cout * cin * k * k).iter().map(|v| v * scale).collect();
                let weights = ConvWeights::upload(&rec, &w, &vec![0.0; *cout], *cout, cin, *k, dtype, "bench weights")?;
                conv2d(&mut rec, &xt, &weights, self.geometry().expect("a conv"), ConvFusion::default(), "conv")?;
            }
            Kernel::GroupNorm { x, groups, silu } => {
                let xt = random(x)?;
                let c = x[1];
                let gn = GroupNormWeights {
                    groups: *groups,
                    eps: 1e-5,
                    gamma: Tensor::from_f32(gpu, &vec![1.0; c], &[c], "gamma")?,
                    beta: Tensor::zeros(gpu, &[c], "beta")?,
                };
                group_norm(&mut rec, &xt, &gn, *silu, "group_norm")?;
            }
            Kernel::Attention { batch, heads, head_dim, tokens } => {
                let qkv = random(&[*batch, 3 * heads * head_dim, *tokens])?;
                attention(&mut rec, &qkv, *heads, "attention")?;
            }
            Kernel::Quantize { batch, channels, side, codes } => {
                let z = random(&[*batch, *channels, *side, *side])?;
                let codebook = random(&[*codes, *channels])?;
                quantize(&mut rec, &z, &codebook, "quantize")?;
            }
            Kernel::Concat { a, b_channels } => {
                let mut bs = *a;
                bs[1] = *b_channels;
                let (at, bt) = (random(a)?, random(&bs)?);
                concat_channels(&mut rec, &at, &bt, "concat")?;
            }
        }
        Ok(rec.finish().0)
    }
}

fn planned(name: String, kernel: Kernel, probe: bool) -> Planned {
    let (flops, bytes) = kernel.cost();
    Planned { name, kind: kernel.kind(), shape: kernel.shape(), case: Case::Kernel(kernel), gflop: flops / 1e9, gbytes: bytes / 1e9, probe }
}

/// The kernel rows at the layer shapes of `cfg` (B = 1): per U-Net level and VQ level the 3x3 conv
/// and GroupNorm+SiLU, the widest output-block inputs, the 1x1s (skips, qkv, time join, nin), every
/// attention shape, quantisation, and the probes: two large 1x1s and the widest-level 3x3 (GEMM),
/// two concats (streaming).
pub fn kernel_rows(cfg: &ModelConfig) -> Vec<Planned> {
    let (u, v) = (&cfg.unet, &cfg.vq);
    let (t, mc, s0) = (u.frames, u.model_channels, u.image_size);
    let levels = u.channel_mult.len();
    let width = |l: usize| u.channel_mult[l] * mc;
    let side = |l: usize| s0 >> l;
    let last = levels - 1;
    let x = |c: usize, frames: usize, s: usize| [1, c, frames, s, s];
    let conv = |x: [usize; 5], cout: usize, geo: ConvGeometry| Kernel::Conv {
        x,
        cout,
        k: geo.k,
        stride: geo.stride,
        pad_before: geo.pad_before,
        pad_after: geo.pad_after,
    };
    let gn = |x: [usize; 5]| Kernel::GroupNorm { x, groups: 32, silu: true };
    let (pw, same) = (ConvGeometry::POINTWISE, ConvGeometry::SAME3);
    let mut rows = Vec::new();

    for l in [0, 1.min(last)] {
        let (c, s) = (2 * width(l), side(l));
        let m = t * s * s;
        rows.push(planned(format!("gemm {m}x{c}x{c} (1x1 conv)"), conv(x(c, t, s), c, pw), true));
    }
    let (c0, c1, cl) = (width(0), width(1.min(last)), width(last));
    rows.push(planned(format!("concat unet@{s0} {c1}+{c0}"), Kernel::Concat { a: x(c1, t, s0), b_channels: c0 }, true));
    rows.push(planned(format!("concat unet@{} {cl}+{cl}", side(last)), Kernel::Concat { a: x(cl, t, side(last)), b_channels: cl }, true));

    rows.push(planned(format!("conv3x3 unet@{s0} {}->{mc} (input)", u.in_channels), conv(x(u.in_channels, t, s0), mc, same), false));
    for l in 0..levels {
        rows.push(planned(
            format!("conv3x3 unet@{} {}->{}", side(l), width(l), width(l)),
            conv(x(width(l), t, side(l)), width(l), same),
            l == 0,
        ));
    }
    rows.push(planned(
        format!("conv3x3 unet@{} {}->{cl} (output_blocks.0)", side(last), 2 * cl),
        conv(x(2 * cl, t, side(last)), cl, same),
        false,
    ));
    rows.push(planned(format!("conv3x3 unet@{s0} {mc}->{} (out.4)", u.out_channels), conv(x(mc, 1, s0), u.out_channels, same), false));
    let vq_levels = v.ch_mult.len();
    let vq_width = |l: usize| v.ch * v.ch_mult[l];
    for l in 0..vq_levels {
        let (c, s) = (vq_width(l), v.resolution >> l);
        rows.push(planned(format!("conv3x3 vq@{s} {c}->{c}"), conv(x(c, 1, s), c, same), false));
    }
    let c = vq_width(0);
    rows.push(planned(
        format!("conv3x3 vq@{} {c}->{c} stride 2 (downsample)", v.resolution),
        conv(x(c, 1, v.resolution), c, ConvGeometry::DOWN3),
        false,
    ));

    rows.push(planned(format!("conv1x1 unet@{} {c0}->{c1} (skip)", side(1.min(last))), conv(x(c0, t, side(1.min(last))), c1, pw), false));
    rows.push(planned(format!("conv1x1 unet@{s0} {}->{c0} (skip)", c1 + c0), conv(x(c1 + c0, t, s0), c0, pw), false));
    rows.push(planned(format!("conv1x1 unet@{} {}->{cl} (skip)", side(last), 2 * cl), conv(x(2 * cl, t, side(last)), cl, pw), false));
    let attention_levels: Vec<usize> = (0..levels).filter(|l| u.attention_resolutions.contains(&(1 << l))).collect();
    for &l in &attention_levels {
        let (c, s) = (width(l), side(l));
        rows.push(planned(format!("conv1x1 attn@{s} {c}->{} (qkv)", 3 * c), conv([1, c, 1, 1, t * s * s], 3 * c, pw), false));
    }
    rows.push(planned(format!("conv1x1 unet@{s0} {}->{mc} (out.2 time join)", mc * t), conv(x(mc * t, 1, s0), mc, pw), false));
    if vq_levels > 1 {
        let s = v.resolution >> 1;
        rows.push(planned(
            format!("conv1x1 vq@{s} {}->{} (nin_shortcut)", vq_width(0), vq_width(1)),
            conv(x(vq_width(0), 1, s), vq_width(1), pw),
            false,
        ));
    }

    for l in 0..levels {
        rows.push(planned(format!("gn+silu unet@{} c{}", side(l), width(l)), gn(x(width(l), t, side(l))), false));
    }
    rows.push(planned(format!("gn+silu unet@{s0} c{}", c1 + c0), gn(x(c1 + c0, t, s0)), false));
    rows.push(planned(format!("gn+silu unet@{} c{}", side(last), 2 * cl), gn(x(2 * cl, t, side(last))), false));
    for l in 0..vq_levels {
        let (c, s) = (vq_width(l), v.resolution >> l);
        rows.push(planned(format!("gn+silu vq@{s} c{c}"), gn(x(c, 1, s)), false));
    }

    for &l in &attention_levels {
        let c = width(l);
        let heads = u.num_head_channels.map_or(u.num_heads, |d| c / d);
        let tokens = t * side(l) * side(l);
        rows.push(planned(
            format!("attention L{tokens} d{} h{heads}", c / heads),
            Kernel::Attention { batch: 1, heads, head_dim: c / heads, tokens },
            false,
        ));
    }
    rows.push(planned(
        format!("quantize {s0}x{s0} x {} codes", v.n_embed),
        Kernel::Quantize { batch: 1, channels: v.embed_dim, side: s0, codes: v.n_embed },
        false,
    ));
    rows
}

fn unet_row(preset: &str) -> Result<Planned, ConfigError> {
    let cfg = ModelConfig::preset(preset)?;
    let u = &cfg.unet;
    let costs = unet_costs(u, 1);
    let (flops, bytes) = costs.iter().fold((0.0, 0.0), |(f, b), c| (f + c.flops, b + c.bytes));
    Ok(Planned {
        name: format!("unet {preset}"),
        kind: "unet".into(),
        shape: format!("B1 T{} {}x{} latent, mc {} x{:?}", u.frames, u.image_size, u.image_size, u.model_channels, u.channel_mult),
        case: Case::Unet(UnetCase { config: preset.into(), batch: 1, model_yaml: cfg.to_yaml() }),
        gflop: flops / 1e9,
        gbytes: bytes / 1e9,
        probe: false,
    })
}

/// The rows `opts` selects, in run order: probes first (the U-Net rows' warm-up choice uses them).
pub fn plan(opts: &BenchOptions) -> Result<Vec<Planned>, ConfigError> {
    let (kernels, unets) = opts.wants();
    let mut rows: Vec<Planned> = kernel_rows(&ModelConfig::preset(&opts.shapes())?).into_iter().filter(|r| kernels || r.probe).collect();
    rows.sort_by_key(|r| !r.probe);
    if unets {
        for preset in opts.configs() {
            rows.push(unet_row(&preset)?);
        }
    }
    // The costs count f32 elements; f16 storage halves them (the U-Net's f32 latent is negligible).
    let precision = opts.precision.activations();
    for r in &mut rows {
        let dtype = match &r.case {
            Case::Kernel(k) => k.dtype(precision),
            Case::Unet(_) => precision,
        };
        r.gbytes *= dtype.size() as f64 / 4.0;
    }
    Ok(rows)
}

// ---------------------------------------------------------------------------------------------
// Measuring.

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
    /// Which floor is higher: "flops" (gflop / best GEMM rate) or "bytes" (gbytes / best streaming rate).
    pub bound: String,
    /// The higher floor over time_ms: 1 = at the floor.
    pub of_floor: f64,
    pub dispatches: usize,
    /// U-Net rows: median host time for one evaluation's encode + submit (the step call's return).
    pub host_submit_ms: Option<f64>,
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
    pub best_stream_gbps: f64,
    pub best_stream_row: String,
    pub rows: Vec<Row>,
}

#[derive(Default)]
struct Samples {
    wall: Vec<f64>,
    gpu: Vec<f64>,
    host: Vec<f64>,
}

fn ms(d: Duration) -> f64 {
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
fn sample(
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

fn has_timestamps(gpu: &Gpu) -> bool {
    gpu.device.features.contains(wgpu::Features::TIMESTAMP_QUERY)
}

/// Wall time of one profiled (or plain) run and, with timestamps, its summed dispatch GPU time.
fn time_program(gpu: &Gpu, program: &Program, s: &mut Samples) -> Result<(), BenchError> {
    let t0 = Instant::now();
    let profile = program.profile(gpu)?;
    if profile.is_none() {
        program.run(gpu)?;
    }
    s.wall.push(ms(t0.elapsed()));
    s.gpu.extend(profile.map(|p| p.iter().map(|d| d.1).sum::<f64>()));
    Ok(())
}

fn row(planned: Planned, warmup: usize, s: &Samples, dispatches: usize) -> Row {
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
        bound: String::new(),
        of_floor: f64::NAN,
        dispatches,
        host_submit_ms: median(&s.host),
        planned,
    }
}

/// The row of `kinds` with the highest `rate`.
fn best<'a>(rows: &'a [Row], kinds: &[&str], rate: impl Fn(&Row) -> f64) -> Option<&'a Row> {
    rows.iter().filter(|r| kinds.contains(&r.planned.kind.as_str()) && rate(r).is_finite()).max_by(|a, b| rate(a).total_cmp(&rate(b)))
}

/// Convs are GEMMs (M = pixels, N = cout, K = cin * k²): the best of them is the GEMM yardstick.
const GEMM_KINDS: &[&str] = &["conv1x1", "conv3x3"];

/// Fills the ratios once the best rates are known.
fn finish_rows(rows: &mut [Row]) -> (f64, String, f64, String) {
    let pick = |r: Option<&Row>, rate: fn(&Row) -> f64| r.map_or((f64::NAN, String::new()), |r| (rate(r), r.planned.name.clone()));
    let (gemm, gemm_row) = pick(best(rows, GEMM_KINDS, |r| r.gflops), |r| r.gflops);
    let (stream, stream_row) = pick(best(rows, &["concat"], |r| r.gbps), |r| r.gbps);
    for r in rows.iter_mut() {
        let (flop_floor, byte_floor) = (r.planned.gflop / gemm, r.planned.gbytes / stream);
        r.of_best_gemm = r.gflops / gemm;
        r.bound = if flop_floor >= byte_floor { "flops" } else { "bytes" }.into();
        r.of_floor = flop_floor.max(byte_floor) * 1e3 / r.time_ms;
    }
    (gemm, gemm_row, stream, stream_row)
}

fn measure_unet(
    planned: Planned,
    case: &UnetCase,
    opts: &BenchOptions,
    best_gemm: f64,
    log: &mut dyn FnMut(&str),
) -> Result<Row, BenchError> {
    let cfg = ModelConfig::preset(&case.config)?;
    let u = &cfg.unet;
    let cond_len = case.batch * u.frames * (u.in_channels - u.out_channels) * u.image_size * u.image_size;
    let started = Instant::now();
    let engine_opts =
        EngineOptions { adapter: AdapterRequest::from_arg_or_env(opts.adapter.clone()), tap_every_op: false, precision: opts.precision };
    let mut engine = Engine::random(cfg, opts.seed, &engine_opts)?;
    let gpu = engine.gpu.clone();
    let scalars = engine.schedule(1, 1.0)?.step(0);
    let sampler = engine.sampler(case.batch, 1)?;
    sampler.prepare(&vec![0.0; cond_len], NoiseInput::Seed(opts.seed)).map_err(EngineError::Sampler)?;
    log(&format!(
        "{}: random-weight engine built in {:.1} s, {} dispatches per step",
        planned.name,
        started.elapsed().as_secs_f64(),
        sampler.dispatches()
    ));
    // A warm-up run (first-dispatch compiles) only where an evaluation is expected to fit the budget.
    let warmup = usize::from(planned.gflop / best_gemm <= opts.budget_s || best_gemm.is_nan());
    let s = sample(warmup, opts.runs(), Duration::from_secs_f64(opts.budget_s), |s| {
        let t0 = Instant::now();
        sampler.step(&scalars);
        s.host.push(ms(t0.elapsed()));
        gpu.wait()?;
        s.wall.push(ms(t0.elapsed()));
        s.gpu.extend(sampler.profile(&gpu)?.map(|p| p.iter().map(|d| d.1).sum::<f64>()));
        Ok(())
    })?;
    Ok(row(planned, warmup, &s, sampler.dispatches()))
}

/// Runs the rows `opts` selects; `log` gets a line per finished row.
pub fn run(opts: &BenchOptions, log: &mut dyn FnMut(&str)) -> Result<Report, BenchError> {
    let planned = plan(opts)?;
    let date = utc(std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()));
    let load_before = load_average();
    let gpu = Gpu::new(&AdapterRequest::from_arg_or_env(opts.adapter.clone()))?;
    let budget = Duration::from_secs_f64(opts.budget_s);
    let mut rows: Vec<Row> = Vec::with_capacity(planned.len());
    for (i, p) in planned.into_iter().enumerate() {
        let r = match p.case.clone() {
            Case::Kernel(k) => {
                let program = k.record(&gpu, opts.seed + i as u64, opts.precision.activations())?;
                let s = sample(1, opts.runs(), budget, |s| time_program(&gpu, &program, s))?;
                row(p, 1, &s, program.len())
            }
            Case::Unet(u) => {
                let best_gemm = best(&rows, GEMM_KINDS, |r| r.gflops).map_or(f64::NAN, |r| r.gflops);
                measure_unet(p, &u, opts, best_gemm, log)?
            }
        };
        log(&format!(
            "{:<46} {:>11} ms {:>8} GFLOP/s {:>8} GB/s  ({} runs)",
            r.planned.name,
            num(r.time_ms),
            num(r.gflops),
            num(r.gbps),
            r.runs
        ));
        rows.push(r);
    }
    let (best_gemm_gflops, best_gemm_row, best_stream_gbps, best_stream_row) = finish_rows(&mut rows);
    let info = &gpu.device.info;
    let timing = if has_timestamps(&gpu) {
        "GPU timestamps (sum of per-dispatch times, Program::profile)"
    } else {
        "wall clock (submit to completion)"
    };
    Ok(Report {
        tool: format!("vidm {}", env!("CARGO_PKG_VERSION")),
        adapter: info.name.clone(),
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: format!("{} {}", info.driver, info.driver_info),
        timing: format!("{timing}; median of up to {} runs after 1 warm-up, {} s per row", opts.runs(), opts.budget_s),
        date,
        short: opts.short,
        shapes: opts.shapes(),
        precision: format!("{:?}", opts.precision).to_lowercase(),
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        load_before,
        load_after: load_average(),
        best_gemm_gflops,
        best_gemm_row,
        best_stream_gbps,
        best_stream_row,
        rows,
    })
}

/// `vidm bench`: the table on stdout, progress on stderr, JSON when asked.
pub fn main(opts: &BenchOptions) -> Result<(), BenchError> {
    let text = if opts.list {
        serde_json::to_string_pretty(&serde_json::json!({ "cases": plan(opts)? }))?
    } else {
        let report = run(opts, &mut |line| eprintln!("{line}"))?;
        print!("{}", report.table());
        serde_json::to_string_pretty(&report)?
    };
    match &opts.json {
        Some(path) => std::fs::write(path, text + "\n")?,
        None if opts.list => println!("{text}"),
        None => {}
    }
    Ok(())
}

fn load_average() -> Option<String> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    Some(text.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
}

/// ISO 8601 UTC of a Unix time (days to civil date after H. Hinnant).
fn utc(secs: u64) -> String {
    let (days, rem) = ((secs / 86400) as i64, secs % 86400);
    let z = days + 719_468;
    let (era, doe) = (z.div_euclid(146_097), z.rem_euclid(146_097));
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let (d, m) = (doy - (153 * mp + 2) / 5 + 1, if mp < 10 { mp + 3 } else { mp - 9 });
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem / 60 % 60, rem % 60)
}

fn num(v: f64) -> String {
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

/// Columns padded to their widest cell; the first two left-aligned, the rest right-aligned.
fn render(header: &[&str], cells: &[Vec<String>]) -> String {
    let width: Vec<usize> =
        (0..header.len()).map(|c| cells.iter().map(|r| r[c].len()).chain([header[c].len()]).max().unwrap_or(0)).collect();
    let line = |r: Vec<&str>| {
        let cols: Vec<String> = r
            .iter()
            .enumerate()
            .map(|(c, v)| if c < 2 { format!("{v:<w$}", w = width[c]) } else { format!("{v:>w$}", w = width[c]) })
            .collect();
        cols.join("  ").trim_end().to_string() + "\n"
    };
    let mut out = line(header.to_vec());
    out += &line(width.iter().map(|&w| "-".repeat(w)).collect::<Vec<_>>().iter().map(String::as_str).collect());
    for r in cells {
        out += &line(r.iter().map(String::as_str).collect());
    }
    out
}

impl Report {
    pub fn table(&self) -> String {
        let mut out = format!("vidm bench: {} ({}, {}), driver {}\n", self.adapter, self.backend, self.device_type, self.driver);
        out += &format!("timing: {}\n", self.timing);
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
        out += &format!(
            "best GEMM {} GFLOP/s ({}); best streaming {} GB/s ({})\n\n",
            num(self.best_gemm_gflops),
            self.best_gemm_row,
            num(self.best_stream_gbps),
            self.best_stream_row
        );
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
                    r.bound.clone(),
                    pct(r.of_floor),
                ]
            })
            .collect();
        out += &render(&["row", "shape", "runs", "ms", "GFLOP/s", "GB/s", "of GEMM", "bound", "of floor"], &cells);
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
    use clap::Parser;

    fn gflop(costs: &[OpCost], keep: impl Fn(&OpCost) -> bool) -> f64 {
        costs.iter().filter(|c| keep(c)).map(|c| c.flops).sum::<f64>() / 1e9
    }

    fn close(got: f64, want: f64, what: &str) {
        // The spec rounds to 2 decimals.
        assert!((got - want).abs() <= 0.006, "{what}: {got:.4} GFLOP, spec {want}");
    }

    #[test]
    fn flop_counter_reproduces_spec_8_2() {
        let costs = unet_costs(&ModelConfig::default_full().unet, 1);
        close(gflop(&costs, |_| true), 1347.43, "total");
        let kinds = [
            (OpKind::Conv3x3, 1035.15),
            (OpKind::Skip1x1, 40.53),
            (OpKind::AttnProj, 79.99),
            (OpKind::AttnScores, 94.76),
            (OpKind::AttnValues, 94.76),
            (OpKind::TimeJoin, 2.15),
            (OpKind::FinalConv, 0.06),
            (OpKind::Linear, 0.04),
        ];
        for (kind, want) in kinds {
            close(gflop(&costs, |c| c.kind == kind), want, &format!("{kind:?}"));
        }
        for (side, conv3, skip, proj, scores) in [
            (64, 425.73, 15.03, 0.0, 0.0),
            (32, 338.23, 13.96, 42.95, 85.90),
            (16, 186.03, 8.05, 24.16, 8.05),
            (8, 85.16, 3.49, 12.88, 0.81),
        ] {
            let at = |kind: OpKind| gflop(&costs, |c| c.kind == kind && c.side == side);
            close(at(OpKind::Conv3x3), conv3, &format!("3x3 at {side}"));
            close(at(OpKind::Skip1x1), skip, &format!("skip at {side}"));
            close(at(OpKind::AttnProj), proj, &format!("qkv+proj at {side}"));
            close(at(OpKind::AttnScores), scores, &format!("QK at {side}"));
        }
        // Weight traffic alone is the U-Net's 1.55 GB of parameters; activations come on top.
        let gb = costs.iter().map(|c| c.bytes).sum::<f64>() / 1e9;
        assert!(gb > 1.55 && gb < 20.0, "{gb} GB");
    }

    #[test]
    fn full_plan_has_the_models_shapes() {
        let opts = BenchOptions::parse_from(["bench"]);
        let names: Vec<String> = plan(&opts).unwrap().into_iter().map(|p| p.name).collect();
        for want in [
            "conv3x3 unet@64 256->256",
            "conv3x3 unet@32 512->512",
            "conv3x3 unet@16 768->768",
            "conv3x3 unet@8 1024->1024",
            "conv3x3 unet@8 2048->1024 (output_blocks.0)",
            "conv3x3 vq@256 128->128",
            "conv3x3 vq@128 256->256",
            "conv3x3 vq@64 512->512",
            "conv1x1 attn@32 512->1536 (qkv)",
            "gn+silu unet@64 c256",
            "attention L4096 d64 h8",
            "attention L1024 d96 h8",
            "attention L256 d128 h8",
            "quantize 64x64 x 8192 codes",
            "unet tiny",
            "unet medium",
            "unet full",
        ] {
            assert!(names.iter().any(|n| n == want), "no row {want}: {names:?}");
        }
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len(), "row names are unique");
        let unet_only = plan(&BenchOptions::parse_from(["bench", "--unet", "--config", "tiny"])).unwrap();
        assert!(
            unet_only.iter().all(|p| p.probe || p.kind == "unet")
                && unet_only.iter().any(|p| p.kind == "conv1x1")
                && unet_only.iter().any(|p| p.kind == "concat")
        );
    }

    #[test]
    fn utc_dates() {
        assert_eq!(utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc(1_700_000_000), "2023-11-14T22:13:20Z");
        assert_eq!(utc(951_782_400), "2000-02-29T00:00:00Z");
    }

    #[test]
    fn short_bench_rows_are_well_formed() {
        let opts = BenchOptions::parse_from(["bench", "--short", "--shapes", "tiny", "--config", "tiny"]);
        let report = run(&opts, &mut |_| {}).unwrap();
        assert!(report.best_gemm_gflops > 0.0 && report.best_stream_gbps > 0.0);
        let kinds: std::collections::HashSet<&str> = report.rows.iter().map(|r| r.planned.kind.as_str()).collect();
        for k in ["conv3x3", "conv1x1", "group_norm", "attention", "quantize", "concat", "unet"] {
            assert!(kinds.contains(k), "no {k} row");
        }
        for r in &report.rows {
            let what = &r.planned.name;
            assert!(r.runs == 1 && r.warmup <= 1 && r.dispatches >= 1, "{what}");
            assert!(r.time_ms > 0.0 && r.wall_ms > 0.0 && r.gflops >= 0.0 && r.gbps > 0.0, "{what}: {r:?}");
            assert!(r.of_best_gemm.is_finite() && r.of_floor > 0.0 && ["flops", "bytes"].contains(&r.bound.as_str()), "{what}: {r:?}");
            assert_eq!(r.host_submit_ms.is_some(), r.planned.kind == "unet", "{what}");
        }
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["rows"].as_array().unwrap().len(), report.rows.len());
        assert!(json["rows"][0]["case"]["op"].is_string() && json["adapter"].is_string() && json["timing"].is_string());
        let table = report.table();
        assert!(report.rows.iter().all(|r| table.contains(&r.planned.name)));
    }
}
