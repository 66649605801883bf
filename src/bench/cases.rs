//! The rows: kernel cases at a config's layer shapes, whole U-Net steps, and their counts.

use super::segmenter::{FactorCase, SegmenterCase};
use super::{cost, BenchError, BenchOptions};
use crate::gpu::{DType, Gpu, GpuError, Program, Recorder, Tensor};
use crate::model::ModelConfig;
use crate::ops::attention::{attention_scheduled, AttentionSchedule};
use crate::ops::concat::concat_channels;
use crate::ops::conv::{conv2d, ConvFusion, ConvGeometry, ConvWeights};
use crate::ops::group_norm::{group_norm, GroupNormWeights};
use crate::ops::peak::{copy_peak, fma_peak, CHAINS};
use crate::ops::quantize::{argmax_channels, quantize};
use crate::ops::resample::{global_avg_pool, resize_bilinear};
use crate::pipeline::plan::PartPlans;
use crate::pipeline::Precision;
use crate::rng::Normal;
use serde::Serialize;

/// One kernel launch as the bench records it; the JSON form is what tools/torch_baseline.py reads.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Kernel {
    /// x (B, C, T, H, W) -> cout channels; `depthwise`: groups = cin = cout.
    Conv {
        x: [usize; 5],
        cout: usize,
        k: usize,
        stride: usize,
        dilation: usize,
        pad_before: usize,
        pad_after: usize,
        depthwise: bool,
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
        /// Not in the JSON: every schedule computes the same op.
        #[serde(skip)]
        schedule: AttentionSchedule,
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
    /// `F.adaptive_avg_pool2d(x, 1)` on x (B, C, T, H, W) (the ASPP image pooling, the SE squeeze).
    AvgPool {
        x: [usize; 5],
    },
    /// The segmenter's last step: f32 logits x (B, classes, T, H, W) resized bilinearly
    /// (align_corners=False) to `out` (height, width), then the argmax over the classes per pixel.
    ResizeArgmax {
        x: [usize; 5],
        out: [usize; 2],
    },
    /// The adapter's arithmetic peak: `rounds` rounds of `ops::peak::CHAINS` register-only vec4
    /// FMA chains in each of `invocations` (shaders/peak.wgsl).
    FmaPeak {
        invocations: usize,
        rounds: usize,
    },
    /// The adapter's streaming peak: a copy of `vec4s` f32 vec4s, larger than the caches.
    CopyPeak {
        vec4s: usize,
    },
}

/// Invocations of the FMA peak: a full wave of a large GPU (132 SMs x 2048 threads is 270k), many
/// times a CPU adapter's SIMD lanes.
const PEAK_INVOCATIONS: usize = 1 << 18;
/// Rounds of each FMA chain: 8.6 GFLOP in all, ~0.3 s on lavapipe's 2 threads.
const PEAK_ROUNDS: usize = 512;
/// 64 MiB each way: past any CPU's last-level cache (32 MiB here) and a GPU's L2 (50 MB on an H100).
const PEAK_COPY_VEC4S: usize = 1 << 22;

/// A whole DDIM step of a preset; `model_yaml` is its config in the authors' layout.
#[derive(Clone, Debug, Serialize)]
pub struct UnetCase {
    pub config: String,
    pub batch: usize,
    pub model_yaml: String,
}

/// The VQ autoencoder of a preset on one frame: `part` is "encode" (image -> quant_conv output,
/// the conditioning path) or "decode" (latent -> quantise -> image).
#[derive(Clone, Debug, Serialize)]
pub struct VqCase {
    pub config: String,
    pub part: String,
    pub model_yaml: String,
}

#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum Case {
    Kernel(Kernel),
    Unet(UnetCase),
    Vq(VqCase),
    Segmenter(SegmenterCase),
    Factor(FactorCase),
    FirstPush(super::first_push::FirstPushCase),
}

/// A row before it runs.
#[derive(Clone, Debug, Serialize)]
pub struct Planned {
    pub name: String,
    /// conv3x3, conv1x1, conv7x7, conv3x3_dilated, depthwise3x3, depthwise5x5, group_norm, attention,
    /// quantize, concat, avg_pool, resize_argmax, fma_peak, copy_peak, unet, vq_encode, vq_decode,
    /// segmenter or factor.
    pub kind: String,
    pub shape: String,
    pub case: Case,
    pub gflop: f64,
    pub gbytes: f64,
    /// A GEMM or streaming probe: runs even when only U-Net rows are wanted.
    #[serde(skip)]
    pub(super) probe: bool,
}

fn dims(x: &[usize]) -> String {
    x.iter().map(|d| d.to_string()).collect::<Vec<_>>().join("x")
}

impl Kernel {
    /// A conv row of `geo`'s kernel size, stride, dilation and padding.
    pub fn conv(x: [usize; 5], cout: usize, geo: ConvGeometry, depthwise: bool) -> Kernel {
        let (k, stride, dilation, pad_before, pad_after) = (geo.k, geo.stride, geo.dilation, geo.pad_before, geo.pad_after);
        Kernel::Conv { x, cout, k, stride, dilation, pad_before, pad_after, depthwise }
    }

    fn geometry(&self) -> Option<ConvGeometry> {
        match *self {
            Kernel::Conv { k, stride, dilation, pad_before, pad_after, .. } => {
                Some(ConvGeometry { k, stride, dilation, pad_before, pad_after })
            }
            _ => None,
        }
    }

    /// The storage type the row runs at under `precision`.
    fn dtype(&self, precision: DType) -> DType {
        match self {
            Kernel::Quantize { .. } | Kernel::ResizeArgmax { .. } | Kernel::FmaPeak { .. } | Kernel::CopyPeak { .. } => DType::F32,
            _ => precision,
        }
    }

    fn kind(&self) -> String {
        match self {
            Kernel::Conv { k, depthwise: true, .. } => format!("depthwise{k}x{k}"),
            Kernel::Conv { k, dilation, .. } if *dilation > 1 => format!("conv{k}x{k}_dilated"),
            Kernel::Conv { k, .. } => format!("conv{k}x{k}"),
            Kernel::AvgPool { .. } => "avg_pool".into(),
            Kernel::ResizeArgmax { .. } => "resize_argmax".into(),
            Kernel::GroupNorm { .. } => "group_norm".into(),
            Kernel::Attention { .. } => "attention".into(),
            Kernel::Quantize { .. } => "quantize".into(),
            Kernel::Concat { .. } => "concat".into(),
            Kernel::FmaPeak { .. } => "fma_peak".into(),
            Kernel::CopyPeak { .. } => "copy_peak".into(),
        }
    }

    fn shape(&self) -> String {
        match self {
            Kernel::Conv { x, cout, k, stride, dilation, depthwise, .. } => {
                let s = if *stride > 1 { format!(" stride {stride}") } else { String::new() };
                let d = if *dilation > 1 { format!(" dilation {dilation}") } else { String::new() };
                let cin_g = if *depthwise { 1 } else { x[1] };
                let g = if *depthwise { format!(" groups {cout}") } else { String::new() };
                format!("x {} w {cout}x{cin_g}x{k}x{k}{s}{d}{g}", dims(x))
            }
            Kernel::AvgPool { x } => format!("x {} -> 1x1", dims(x)),
            Kernel::ResizeArgmax { x, out } => format!("x {} -> {}x{} bilinear, argmax", dims(x), out[0], out[1]),
            Kernel::GroupNorm { x, groups, silu } => format!("x {} {groups} groups{}", dims(x), if *silu { " +SiLU" } else { "" }),
            Kernel::Attention { batch, heads, head_dim, tokens, .. } => format!("{batch}x{heads} heads x {tokens} tokens x d{head_dim}"),
            Kernel::Quantize { batch, channels, side, codes } => format!("{} vectors of {channels} vs {codes} codes", batch * side * side),
            Kernel::Concat { a, b_channels } => {
                let mut b = *a;
                b[1] = *b_channels;
                format!("{} + {}", dims(a), dims(&b))
            }
            Kernel::FmaPeak { invocations, rounds } => format!("{invocations} x {CHAINS} vec4 chains x {rounds} rounds, no loads"),
            Kernel::CopyPeak { vec4s } => {
                let mib = (vec4s * 16) >> 20;
                format!("{mib} MiB -> {mib} MiB as vec4")
            }
        }
    }

    /// Records the op on `inputs`, stored as `precision` (quantisation: f32): conv weights N(0, 1)
    /// scaled by 1/sqrt(fan_in) and already packed, zero bias, unit GroupNorm affine.
    fn record(&self, rec: &mut Recorder, inputs: &mut Inputs, precision: DType) -> Result<(), GpuError> {
        let dtype = self.dtype(precision);
        match self {
            Kernel::Conv { x, cout, k, depthwise, .. } => {
                let cin = x[1];
                let xt = inputs.random(x, dtype, 1.0)?;
                // A depthwise conv's packed taps are one input channel's over the cout outputs.
                let cin_g = if *depthwise { 1 } else { cin };
                let scale = 1.0 / ((cin_g * k * k) as f32).sqrt();
                let weights = ConvWeights {
                    cin,
                    cout: *cout,
                    k: *k,
                    depthwise: *depthwise,
                    packed: inputs.random(&[cin_g * k * k, cout.div_ceil(4) * 4], dtype, scale)?,
                    bias: inputs.constant(&[*cout], 0.0)?,
                };
                conv2d(rec, &xt, &weights, self.geometry().expect("a conv"), ConvFusion::default(), "conv")?;
            }
            Kernel::AvgPool { x } => {
                let xt = inputs.random(x, dtype, 1.0)?;
                global_avg_pool(rec, &xt, "avg_pool")?;
            }
            Kernel::ResizeArgmax { x, out } => {
                let xt = inputs.random(x, dtype, 1.0)?;
                let resized = resize_bilinear(rec, &xt, out[0], out[1], "resize")?;
                argmax_channels(rec, &resized, "argmax")?;
            }
            Kernel::GroupNorm { x, groups, silu } => {
                let xt = inputs.random(x, dtype, 1.0)?;
                let c = x[1];
                let gn =
                    GroupNormWeights { groups: *groups, eps: 1e-5, gamma: inputs.constant(&[c], 1.0)?, beta: inputs.constant(&[c], 0.0)? };
                group_norm(rec, &xt, &gn, *silu, "group_norm")?;
            }
            Kernel::Attention { batch, heads, head_dim, tokens, schedule } => {
                let qkv = inputs.random(&[*batch, 3 * heads * head_dim, *tokens], dtype, 1.0)?;
                attention_scheduled(rec, &qkv, *heads, *schedule, "attention")?;
            }
            Kernel::Quantize { batch, channels, side, codes } => {
                let z = inputs.random(&[*batch, *channels, *side, *side], dtype, 1.0)?;
                let codebook = inputs.random(&[*codes, *channels], dtype, 1.0)?;
                quantize(rec, &z, &codebook, "quantize")?;
            }
            Kernel::Concat { a, b_channels } => {
                let mut bs = *a;
                bs[1] = *b_channels;
                let (at, bt) = (inputs.random(a, dtype, 1.0)?, inputs.random(&bs, dtype, 1.0)?);
                concat_channels(rec, &at, &bt, "concat")?;
            }
            Kernel::FmaPeak { invocations, rounds } => {
                fma_peak(rec, *invocations, *rounds, "fma_peak")?;
            }
            Kernel::CopyPeak { vec4s } => {
                // What is copied does not matter; a constant is cheaper to make than 16M draws.
                let x = inputs.constant(&[4 * vec4s], 1.0)?;
                copy_peak(rec, &x, "copy_peak")?;
            }
        }
        Ok(())
    }

    /// The row's program on seeded N(0, 1) inputs.
    pub fn program(&self, gpu: &Gpu, seed: u64, precision: DType) -> Result<Program, GpuError> {
        let mut rec = Recorder::new(gpu).with_activations(self.dtype(precision));
        self.record(&mut rec, &mut Inputs { gpu, rng: Some(Normal::new(seed)) }, precision)?;
        Ok(rec.finish()?.0)
    }

    /// (FLOPs, bytes) the recorded op counts, recorded without uploading anything.
    fn cost(&self, gpu: &Gpu, precision: DType) -> Result<(f64, f64), GpuError> {
        let mut rec = Recorder::new(gpu).with_activations(self.dtype(precision));
        self.record(&mut rec, &mut Inputs { gpu, rng: None }, precision)?;
        Ok(cost::total(&rec.finish_plan()?))
    }
}

/// Where a row's tensors come from: seeded N(0, 1) data uploaded (to time it), or placeholders
/// (to count it).
struct Inputs<'g> {
    gpu: &'g Gpu,
    rng: Option<Normal>,
}

impl Inputs<'_> {
    fn random(&mut self, shape: &[usize], dtype: DType, scale: f32) -> Result<Tensor, GpuError> {
        match &mut self.rng {
            None => Ok(Tensor::placeholder(shape, dtype)),
            Some(rng) => {
                let v: Vec<f32> = rng.fill(shape.iter().product()).iter().map(|v| v * scale).collect();
                Tensor::from_f32_as(self.gpu, &v, shape, dtype, "bench input")
            }
        }
    }

    /// An f32 tensor of `value`s.
    fn constant(&mut self, shape: &[usize], value: f32) -> Result<Tensor, GpuError> {
        match self.rng {
            None => Ok(Tensor::placeholder(shape, DType::F32)),
            Some(_) => Tensor::from_f32(self.gpu, &vec![value; shape.iter().product()], shape, "bench constant"),
        }
    }
}

/// A kernel row; its counts are filled in by `plan`.
pub(super) fn planned(name: String, kernel: Kernel, probe: bool) -> Planned {
    Planned { name, kind: kernel.kind(), shape: kernel.shape(), case: Case::Kernel(kernel), gflop: 0.0, gbytes: 0.0, probe }
}

/// The kernel rows at the layer shapes of `cfg` (B = 1): per U-Net level and VQ level the 3x3 conv
/// and GroupNorm+SiLU, the widest output-block inputs, the 1x1s (skips, qkv, time join, nin), every
/// attention shape, quantisation, and the probes: the adapter's arithmetic and streaming peaks, two
/// large 1x1s and the widest-level 3x3 (GEMM), two concats (streaming).
pub fn kernel_rows(cfg: &ModelConfig) -> Vec<Planned> {
    let (u, v) = (&cfg.unet, &cfg.vq);
    let (t, mc, s0) = (u.frames, u.model_channels, u.image_size);
    let levels = u.channel_mult.len();
    let width = |l: usize| u.channel_mult[l] * mc;
    let side = |l: usize| s0 >> l;
    let last = levels - 1;
    let x = |c: usize, frames: usize, s: usize| [1, c, frames, s, s];
    let conv = |x: [usize; 5], cout: usize, geo: ConvGeometry| Kernel::conv(x, cout, geo, false);
    let gn = |x: [usize; 5]| Kernel::GroupNorm { x, groups: 32, silu: true };
    let (pw, same) = (ConvGeometry::POINTWISE, ConvGeometry::SAME3);
    let mut rows = vec![
        planned("peak fma (register-only)".into(), Kernel::FmaPeak { invocations: PEAK_INVOCATIONS, rounds: PEAK_ROUNDS }, true),
        planned("peak copy (vec4 stream)".into(), Kernel::CopyPeak { vec4s: PEAK_COPY_VEC4S }, true),
    ];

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
        // A row per schedule, the schedule's name last.
        for schedule in AttentionSchedule::ALL {
            rows.push(planned(
                format!("attention L{tokens} d{} h{heads} {schedule}", c / heads),
                Kernel::Attention { batch: 1, heads, head_dim: c / heads, tokens, schedule },
                false,
            ));
        }
    }
    rows.push(planned(
        format!("quantize {s0}x{s0} x {} codes", v.n_embed),
        Kernel::Quantize { batch: 1, channels: v.embed_dim, side: s0, codes: v.n_embed },
        false,
    ));
    rows
}

/// A whole DDIM step of `preset`, then its VQ encode and decode of one frame, each counted from
/// its recording (placeholder weights).
fn model_rows(preset: &str, gpu: &Gpu, precision: Precision) -> Result<Vec<Planned>, BenchError> {
    let cfg = ModelConfig::preset(preset)?;
    let (u, v) = (&cfg.unet, &cfg.vq);
    let plans = PartPlans::record(gpu, &cfg, 1, precision)?;
    let row = |name: String, kind: &str, shape: String, case: Case, recording| {
        let (flops, bytes) = cost::total(recording);
        Planned { name, kind: kind.into(), shape, case, gflop: flops / 1e9, gbytes: bytes / 1e9, probe: false }
    };
    let vq = |part: &str| Case::Vq(VqCase { config: preset.into(), part: part.into(), model_yaml: cfg.to_yaml() });
    let (image, latent) = (format!("{0}x{0} image", v.resolution), format!("{0}x{0} latent", u.image_size));
    Ok(vec![
        row(
            format!("unet {preset}"),
            "unet",
            format!("B1 T{} {}x{} latent, mc {} x{:?}", u.frames, u.image_size, u.image_size, u.model_channels, u.channel_mult),
            Case::Unet(UnetCase { config: preset.into(), batch: 1, model_yaml: cfg.to_yaml() }),
            &plans.step,
        ),
        row(format!("vq encode {preset}"), "vq_encode", format!("{image} -> {latent}"), vq("encode"), &plans.encoder),
        row(format!("vq decode {preset}"), "vq_decode", format!("{latent} -> {image}"), vq("decode"), &plans.decoder),
    ])
}

/// The rows `opts` selects, in run order (probes first: the U-Net rows' warm-up choice uses them),
/// with the FLOPs and bytes their recordings count at `opts.precision`.
pub fn plan(opts: &BenchOptions, gpu: &std::sync::Arc<Gpu>) -> Result<Vec<Planned>, BenchError> {
    let (kernels, unets, segmenter, first_push) = opts.wants();
    let mut rows: Vec<Planned> = kernel_rows(&ModelConfig::preset(&opts.shapes())?).into_iter().filter(|r| kernels || r.probe).collect();
    rows.sort_by_key(|r| !r.probe);
    if segmenter {
        rows.extend(super::segmenter::layer_rows(opts.seg_size));
    }
    for r in &mut rows {
        if let Case::Kernel(k) = &r.case {
            let (flops, bytes) = k.cost(gpu, opts.precision.activations())?;
            (r.gflop, r.gbytes) = (flops / 1e9, bytes / 1e9);
        }
    }
    if unets {
        for preset in opts.configs() {
            rows.extend(model_rows(&preset, gpu, opts.precision)?);
        }
    }
    if segmenter {
        rows.extend(super::segmenter::rows(opts, gpu)?);
    }
    if first_push {
        rows.extend(super::first_push::rows(opts, gpu)?);
    }
    rows.retain(|r| r.probe || opts.only.is_empty() || opts.only.iter().any(|o| r.name.contains(o.as_str())));
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testing::gpu;

    #[test]
    fn full_plan_has_the_models_shapes() {
        let opts = BenchOptions::default();
        let names: Vec<String> = plan(&opts, &gpu()).unwrap().into_iter().map(|p| p.name).collect();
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
            "attention L4096 d64 h8 per_query",
            "attention L4096 d64 h8 query_tile4",
            "attention L1024 d96 h8 query_tile8",
            "attention L256 d128 h8 query_tile4",
            "quantize 64x64 x 8192 codes",
            "unet tiny",
            "unet medium",
            "unet full",
            "unet ldm-tiny",
            "unet ldm-full",
        ] {
            assert!(names.iter().any(|n| n == want), "no row {want}: {names:?}");
        }
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len(), "row names are unique");
        let opts = BenchOptions { unet: true, config: vec!["tiny".into()], ..BenchOptions::default() };
        let unet_only = plan(&opts, &gpu()).unwrap();
        assert!(
            unet_only.iter().all(|p| p.probe || ["unet", "vq_encode", "vq_decode"].contains(&p.kind.as_str()))
                && unet_only.iter().any(|p| p.kind == "conv1x1")
                && unet_only.iter().any(|p| p.kind == "concat")
        );
    }

    /// A conv row's counts are the conv's: 2 * pixels * cin * cout * k² FLOPs; f16 halves the bytes
    /// of everything but the f32 bias.
    #[test]
    fn kernel_rows_count_what_the_op_records() {
        let conv = Kernel::conv([1, 8, 2, 5, 6], 12, ConvGeometry::SAME3, false);
        let (flops, bytes) = conv.cost(&gpu(), DType::F32).unwrap();
        assert_eq!(flops, 2.0 * (2 * 5 * 6 * 8 * 12 * 9) as f64);
        let elements = 8 * 60 + 8 * 9 * 12 + 12 * 60;
        assert_eq!(bytes, (4 * elements + 4 * 12) as f64, "x, packed weights, output in f32, and the bias");
        let (_, half) = conv.cost(&gpu(), DType::F16).unwrap();
        assert_eq!(half, (2 * elements + 4 * 12) as f64);
    }
}
