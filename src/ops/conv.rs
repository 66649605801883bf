//! Per-frame 2-D convolution (shaders/conv.wgsl): the U-Net's (1,3,3) and (1,1,1) Conv3d, the
//! attention qkv / proj_out 1x1s, the time-join conv, every VQ conv, and DeepLabV3's convs
//! (dilated, strided, depthwise, with ReLU/Hardswish/Hardsigmoid epilogues and the
//! squeeze-excitation scale on load).

use super::group_norm::group_norm_apply;
use super::{dims5, u32_of};
use crate::gpu::tune::time_recording;
use crate::gpu::{grid_1d, Cost, DType, Device, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/conv.wgsl `Params`.
    pub struct ConvParams mirrors "conv"::Params {
        batch: u32,
        frames: u32,
        cin: u32,
        hin: u32,
        win: u32,
        cout: u32,
        hout: u32,
        wout: u32,
        /// Zero padding on the top and left.
        pad: u32,
        /// cout rounded up to vec4s.
        cout4: u32,
    }
}

pub mod binding {
    crate::kernel_bindings! {
        X = 1 => x,
        W = 2 => w,
        BIAS = 3 => bias,
        Y = 4 => y,
        EMB = 5 => emb,
        RESIDUAL = 6 => residual,
        NORM = 7 => norm,
        SCALE = 8 => scale,
    }
}

pub const LAYOUT: FamilyLayout = FamilyLayout { family: "conv", structs: &[ConvParams::LAYOUT], bindings: binding::ALL };

/// Kernel size, stride, dilation and zero padding before (top/left) and after (bottom/right).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConvGeometry {
    pub k: usize,
    pub stride: usize,
    pub dilation: usize,
    pub pad_before: usize,
    pub pad_after: usize,
}

impl ConvGeometry {
    /// 3x3, stride 1, padding 1.
    pub const SAME3: ConvGeometry = ConvGeometry { k: 3, stride: 1, dilation: 1, pad_before: 1, pad_after: 1 };
    pub const POINTWISE: ConvGeometry = ConvGeometry { k: 1, stride: 1, dilation: 1, pad_before: 0, pad_after: 0 };
    /// The VQ encoder's downsample: pad right/bottom by one, 3x3 stride 2.
    pub const DOWN3: ConvGeometry = ConvGeometry { k: 3, stride: 2, dilation: 1, pad_before: 0, pad_after: 1 };

    /// PyTorch's `padding = dilation * (k - 1) / 2` on every side (odd k).
    pub fn symmetric(k: usize, stride: usize, dilation: usize) -> ConvGeometry {
        let pad = dilation * (k - 1) / 2;
        ConvGeometry { k, stride, dilation, pad_before: pad, pad_after: pad }
    }

    pub fn output(&self, size: usize) -> usize {
        (size + self.pad_before + self.pad_after - self.dilation * (self.k - 1) - 1) / self.stride + 1
    }
}

/// The activation a conv's epilogue applies last (ACT in shaders/conv.wgsl).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Activation {
    #[default]
    None,
    Relu,
    /// `x * relu6(x + 3) / 6`
    Hardswish,
    /// `relu6(x + 3) / 6`
    Hardsigmoid,
}

impl Activation {
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::None => x,
            Activation::Relu => x.max(0.0),
            Activation::Hardswish => x * (x + 3.0).clamp(0.0, 6.0) / 6.0,
            Activation::Hardsigmoid => (x + 3.0).clamp(0.0, 6.0) / 6.0,
        }
    }

    /// The kernel's ACT_* constant (shaders/common.wgsl).
    fn code(self) -> u32 {
        self as u32
    }
}

/// A conv's weights on the device: repacked [ci][ky][kx][cout rounded up to 4] ([ky][kx][c4] for a
/// depthwise conv), and the bias.
pub struct ConvWeights {
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
    /// groups = cin = cout: each output channel sees only its own input channel.
    pub depthwise: bool,
    pub packed: Tensor,
    pub bias: Tensor,
}

/// [cout][cin][k][k] -> [ci][ky][kx][cout4 * 4], zero-filled past cout.
pub fn pack_weight(w: &[f32], cout: usize, cin: usize, k: usize) -> Vec<f32> {
    assert_eq!(w.len(), cout * cin * k * k);
    let c4 = cout.div_ceil(4) * 4;
    let mut out = vec![0.0; cin * k * k * c4];
    for co in 0..cout {
        for tap in 0..cin * k * k {
            out[tap * c4 + co] = w[co * cin * k * k + tap];
        }
    }
    out
}

impl ConvWeights {
    /// Packs and uploads `w` ([cout][cin][k][k]) stored as `dtype`; the bias stays f32.
    #[allow(clippy::too_many_arguments)]
    pub fn upload(
        rec: &Recorder,
        w: &[f32],
        bias: &[f32],
        cout: usize,
        cin: usize,
        k: usize,
        dtype: DType,
        label: &str,
    ) -> Result<ConvWeights, GpuError> {
        let packed = pack_weight(w, cout, cin, k);
        let shape = [cin * k * k, cout.div_ceil(4) * 4];
        Ok(ConvWeights {
            cin,
            cout,
            k,
            depthwise: false,
            packed: Tensor::from_f32_as(rec.gpu, &packed, &shape, dtype, label)?,
            bias: Tensor::from_f32(rec.gpu, bias, &[cout], label)?,
        })
    }

    /// A depthwise conv's `w` ([c][1][k][k]), packed as one input channel's taps over c outputs.
    pub fn upload_depthwise(
        rec: &Recorder,
        w: &[f32],
        bias: &[f32],
        c: usize,
        k: usize,
        dtype: DType,
        label: &str,
    ) -> Result<ConvWeights, GpuError> {
        Ok(ConvWeights { cin: c, depthwise: true, ..ConvWeights::upload(rec, w, bias, c, 1, k, dtype, label)? })
    }
}

/// How the implicit GEMM is scheduled (shaders/conv.wgsl).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvSchedule {
    /// Register blocks, no workgroup memory (the default on CPU adapters).
    Register,
    /// Workgroup-memory tiles (the default on GPUs).
    Tiled,
    /// Lanes over output pixels, `pixels` per invocation, `channels` (a multiple of 8) per
    /// workgroup, each weight loaded by one lane and broadcast to its subgroup of at least 8.
    Subgroup { pixels: u32, channels: u32 },
}

impl ConvSchedule {
    /// The subgroup blocks: 8 pixels for large images, 4 where a batch row has few pixels (the 8x8
    /// U-Net level: 256 over its 4 frames); 24 channels, the most lavapipe keeps in registers
    /// (8 x 32 ran at an eighth of the rate of 8 x 24).
    pub const ALL: [ConvSchedule; 4] = [
        ConvSchedule::Register,
        ConvSchedule::Tiled,
        ConvSchedule::Subgroup { pixels: 8, channels: 24 },
        ConvSchedule::Subgroup { pixels: 4, channels: 24 },
    ];

    /// `register`, `tiled`, `subgroup8x24` (pixels per invocation x channels per workgroup).
    pub fn name(self) -> String {
        match self {
            ConvSchedule::Register => "register".into(),
            ConvSchedule::Tiled => "tiled".into(),
            ConvSchedule::Subgroup { pixels, channels } => format!("subgroup{pixels}x{channels}"),
        }
    }

    /// Subgroup schedules need subgroups of at least 8 invocations.
    fn runs_on(self, device: &Device) -> bool {
        !matches!(self, ConvSchedule::Subgroup { .. }) || device.has_subgroups(8)
    }

    /// The choice before anything is measured (and where a shape is past the tuner's budget):
    /// registers on CPU adapters, tiles on GPUs. The subgroup blocks run at 2-4x the register
    /// schedule's rate on lavapipe at the U-Net's shapes but take about a second each to compile
    /// there, so the tuner (`vidm tune`) picks them per shape.
    pub fn default_for(device: &Device) -> ConvSchedule {
        if device.info.device_type == wgpu::DeviceType::Cpu {
            ConvSchedule::Register
        } else {
            ConvSchedule::Tiled
        }
    }
}

/// One candidate of a conv: its GEMM schedule and, for a GroupNorm'd input, whether the conv
/// normalizes it on load or a separate pass writes it out first. On load is not always faster:
/// with register blocks every kernel row and block of 8 output channels normalizes (its SiLU exp
/// included) what it loads, which on lavapipe cost more than the apply pass it saves (3x3 64->64
/// at 4 x 32² with SiLU: 27.2 ms fused against 1.3 ms apply + 25.3 ms conv).
/// Every candidate gives the same bits, in f32 and f16: the schedules accumulate K in the same order
/// with the same fmas, and on load the input is normalized by the apply pass's expression and, with
/// f16 activations, rounded to f16 as that pass stores it (shaders/conv.wgsl `NORM_F16`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvChoice {
    pub schedule: ConvSchedule,
    /// Only meaningful with an input norm.
    pub norm_on_load: bool,
}

impl ConvChoice {
    /// Every candidate for a conv with or without an input norm, the device type's default first.
    pub fn candidates(device: &Device, has_norm: bool) -> Vec<ConvChoice> {
        let first = ConvSchedule::default_for(device);
        let schedules = std::iter::once(first).chain(ConvSchedule::ALL.into_iter().filter(|&s| s != first && s.runs_on(device)));
        let mut out = Vec::new();
        for schedule in schedules {
            // The default norm mode of a schedule first: on load where it tiles.
            let modes: &[bool] = match (has_norm, schedule) {
                (false, _) => &[false],
                (true, ConvSchedule::Tiled) => &[true, false],
                (true, ConvSchedule::Register | ConvSchedule::Subgroup { .. }) => &[false, true],
            };
            out.extend(modes.iter().map(|&norm_on_load| ConvChoice { schedule, norm_on_load }));
        }
        out
    }

    /// `register`, or `register/apply` and `register/on_load` where the input is normalized.
    pub fn name(self, has_norm: bool) -> String {
        match (has_norm, self.norm_on_load) {
            (false, _) => self.schedule.name(),
            (true, true) => format!("{}/on_load", self.schedule.name()),
            (true, false) => format!("{}/apply", self.schedule.name()),
        }
    }
}

/// The input's GroupNorm (then SiLU when `silu`), applied as the conv loads it.
#[derive(Clone, Copy)]
pub struct InputNorm<'a> {
    /// `group_norm_stats` of the conv's input.
    pub stats: &'a Tensor,
    pub silu: bool,
    /// Names the normalized activation where it is written out after all (the bisect mode, and
    /// schedules that do not normalize on load).
    pub label: &'a str,
}

/// What a conv does besides conv(x) + bias; each part optional.
#[derive(Clone, Copy, Default)]
pub struct ConvFusion<'a> {
    /// Normalize the input on load.
    pub norm: Option<InputNorm<'a>>,
    /// Multiply the input by scale[b, ci] on load (f32, `b * cin` values; not with `norm`).
    pub scale: Option<&'a Tensor>,
    /// + emb[co], broadcast over frames and pixels.
    pub emb: Option<&'a Tensor>,
    /// + a tensor of the output's shape.
    pub residual: Option<&'a Tensor>,
    /// Applied last.
    pub act: Activation,
}

impl<'a> ConvFusion<'a> {
    /// Only the input's GroupNorm(+SiLU); add the epilogues with struct update syntax.
    pub fn with_norm(stats: &'a Tensor, silu: bool, label: &'a str) -> ConvFusion<'a> {
        ConvFusion { norm: Some(InputNorm { stats, silu, label }), ..ConvFusion::default() }
    }
}

/// y = conv(x') + bias [+ emb[co]] [+ residual], x' = x or its GroupNorm(+SiLU) (`fusion.norm`),
/// x and y (B, C, T, H, W), in the schedule the device's table holds for the shape. x' is written
/// out first (under its own label) where that choice does not normalize on load, and in the bisect
/// mode, so that every op's output can still be compared there.
pub fn conv2d(
    rec: &mut Recorder,
    x: &Tensor,
    w: &ConvWeights,
    geo: ConvGeometry,
    fusion: ConvFusion,
    label: &str,
) -> Result<Tensor, GpuError> {
    let choice = tuned_choice(rec, x, w, geo, fusion)?;
    conv2d_chosen(rec, x, w, geo, fusion, choice, label)
}

/// `conv2d` as `choice` says.
pub fn conv2d_chosen(
    rec: &mut Recorder,
    x: &Tensor,
    w: &ConvWeights,
    geo: ConvGeometry,
    fusion: ConvFusion,
    choice: ConvChoice,
    label: &str,
) -> Result<Tensor, GpuError> {
    match fusion.norm {
        Some(norm) if rec.taps_every_op() || !choice.norm_on_load => {
            let normed = group_norm_apply(rec, x, norm.stats, norm.silu, norm.label)?;
            conv2d_scheduled(rec, &normed, w, geo, ConvFusion { norm: None, ..fusion }, choice.schedule, label)
        }
        _ => conv2d_scheduled(rec, x, w, geo, fusion, choice.schedule, label),
    }
}

/// The table's choice for this conv; in a tuning phase, timed (on zero-filled stand-ins of the
/// recording's activations) the first time the adapter sees its shape. Depthwise convs have one kernel.
fn tuned_choice(rec: &Recorder, x: &Tensor, w: &ConvWeights, geo: ConvGeometry, fusion: ConvFusion) -> Result<ConvChoice, GpuError> {
    let has_norm = fusion.norm.is_some();
    let candidates = ConvChoice::candidates(&rec.gpu.device, has_norm);
    if w.depthwise {
        return Ok(candidates[0]);
    }
    let [b, cin, t, h, wd] = dims5(&x.shape);
    let flag = |on: bool, s: &'static str| if on { s } else { "" };
    // Not the batch or frame count: a frame records the same schedule alone, in a batch or a push.
    let shape = format!(
        "{cin}>{} k{}s{}d{}p{},{} {h}x{wd} {}/{}{}{}{}{}{}",
        w.cout,
        geo.k,
        geo.stride,
        geo.dilation,
        geo.pad_before,
        geo.pad_after,
        x.dtype.wgsl(),
        w.packed.dtype.wgsl(),
        flag(has_norm, " norm"),
        flag(fusion.norm.is_some_and(|n| n.silu), "+silu"),
        flag(fusion.scale.is_some(), " scale"),
        flag(fusion.emb.is_some(), " emb"),
        flag(fusion.residual.is_some(), " residual"),
    );
    let flops = 2.0 * (b * t * geo.output(h) * geo.output(wd) * cin * w.cout * geo.k * geo.k) as f64;
    let time = |choice: ConvChoice| {
        time_recording(rec, |s| {
            let x = s.scratch_input(x)?;
            let w = ConvWeights { packed: s.scratch_input(&w.packed)?, bias: s.scratch_input(&w.bias)?, ..*w };
            let stats = fusion.norm.map(|n| s.scratch_input(n.stats)).transpose()?;
            let scale = fusion.scale.map(|t| s.scratch_input(t)).transpose()?;
            let emb = fusion.emb.map(|t| s.scratch_input(t)).transpose()?;
            let residual = fusion.residual.map(|t| s.scratch_input(t)).transpose()?;
            let fusion = ConvFusion {
                norm: fusion.norm.zip(stats.as_ref()).map(|(n, stats)| InputNorm { stats, ..n }),
                scale: scale.as_ref(),
                emb: emb.as_ref(),
                residual: residual.as_ref(),
                act: fusion.act,
            };
            conv2d_chosen(s, &x, &w, geo, fusion, choice, "tuning").map(|_| ())
        })
    };
    rec.gpu.tuner.choose("conv", &shape, &candidates, |c| c.name(has_norm), flops, time)
}

/// `conv2d` with the given schedule, every fusion in the kernel.
pub fn conv2d_scheduled(
    rec: &mut Recorder,
    x: &Tensor,
    w: &ConvWeights,
    geo: ConvGeometry,
    fusion: ConvFusion,
    schedule: ConvSchedule,
    label: &str,
) -> Result<Tensor, GpuError> {
    let [b, cin, t, h, wd] = dims5(&x.shape);
    assert_eq!(cin, w.cin, "{label}: input has {cin} channels, weights {}", w.cin);
    assert_eq!(geo.k, w.k, "{label}: kernel size");
    if let Some(s) = fusion.scale {
        assert!(fusion.norm.is_none(), "{label}: an input scale and an input norm");
        assert_eq!((s.numel(), s.dtype), (b * cin, DType::F32), "{label}: input scale");
    }
    let (ho, wo) = (geo.output(h), geo.output(wd));
    let out_shape = [b, w.cout, t, ho, wo];
    if let Some(n) = fusion.norm {
        assert_eq!(n.stats.shape, [b * cin, 4], "{label}: input statistics");
    }
    if let Some(e) = fusion.emb {
        assert_eq!(e.numel(), w.cout, "{label}: embedding {:?}", e.shape);
    }
    if let Some(r) = fusion.residual {
        assert_eq!(r.shape, out_shape, "{label}: residual");
    }
    let y = rec.alloc(&out_shape, label)?;
    for addend in fusion.emb.iter().chain(fusion.residual.iter()) {
        assert_eq!(addend.dtype, y.dtype, "{label}: epilogue addends are stored like the output");
    }
    let (entry, groups) = match schedule {
        _ if w.depthwise => ("conv2d_depthwise", grid_1d(wo.div_ceil(4) * ho * w.cout.div_ceil(4) * b * t, 64)),
        ConvSchedule::Register => ("conv2d", grid_1d(wo.div_ceil(4) * ho * w.cout.div_ceil(8) * b * t, 64)),
        ConvSchedule::Tiled => ("conv2d_tiled", [(ho * wo).div_ceil(64) as u32, w.cout.div_ceil(64) as u32, (b * t) as u32]),
        ConvSchedule::Subgroup { pixels, channels } => {
            let blocks = w.cout.div_ceil(channels as usize) * (t * ho * wo).div_ceil(64 * pixels as usize) * b;
            ("conv2d_subgroup", grid_1d(blocks * 64, 64))
        }
    };
    let kernel = Kernel::new("conv", entry)
        .u32("KSIZE", geo.k as u32)
        .u32("STRIDE", geo.stride as u32)
        .u32("DILATION", geo.dilation as u32)
        .u32("ACT", fusion.act.code())
        .flag("HAS_EMB", fusion.emb.is_some())
        .flag("HAS_RESIDUAL", fusion.residual.is_some())
        .flag("NORM_INPUT", fusion.norm.is_some())
        .flag("SCALE_INPUT", fusion.scale.is_some())
        .flag("SILU", fusion.norm.is_some_and(|n| n.silu))
        .ty("X_T", x.dtype)
        .ty("W_T", w.packed.dtype)
        .ty("Y_T", y.dtype);
    let kernel = match schedule {
        ConvSchedule::Subgroup { pixels, channels } if !w.depthwise => kernel
            .flag("SUBGROUP", true)
            .u32("PIX", pixels)
            .u32("CH8", channels / 8)
            .flag("PADDED", geo.pad_before > 0 || geo.pad_after > 0),
        _ => kernel.flag("SUBGROUP", false),
    };
    let params = ConvParams {
        batch: u32_of(b),
        frames: u32_of(t),
        cin: u32_of(cin),
        hin: u32_of(h),
        win: u32_of(wd),
        cout: u32_of(w.cout),
        hout: u32_of(ho),
        wout: u32_of(wo),
        pad: u32_of(geo.pad_before),
        cout4: u32_of(w.cout.div_ceil(4)),
    };
    let mut bindings = vec![(binding::X, x), (binding::W, &w.packed), (binding::BIAS, &w.bias), (binding::Y, &y)];
    bindings.extend(fusion.emb.map(|e| (binding::EMB, e)));
    bindings.extend(fusion.residual.map(|r| (binding::RESIDUAL, r)));
    bindings.extend(fusion.norm.map(|n| (binding::NORM, n.stats)));
    bindings.extend(fusion.scale.map(|s| (binding::SCALE, s)));
    let reads: Vec<&Tensor> = bindings.iter().filter(|(i, _)| *i != binding::Y).map(|(_, t)| *t).collect();
    let cin_per_output = if w.depthwise { 1 } else { cin };
    let flops = 2.0 * (b * t * ho * wo * cin_per_output * w.cout * geo.k * geo.k) as f64;
    rec.dispatch(&kernel, label, &params, &bindings, groups, Cost::of(flops, ho * wo, &reads, &[&y]))?;
    Ok(y)
}

/// CPU reference: `w` as [cout][cin][k][k], x (B, C, T, H, W); accumulates in f64.
pub fn conv2d_ref(x: &[f32], shape: [usize; 5], w: &[f32], bias: &[f32], cout: usize, geo: ConvGeometry) -> Vec<f32> {
    conv2d_grouped_ref(x, shape, w, bias, cout, geo, 1)
}

/// CPU reference of a conv in `groups` groups: `w` as [cout][cin / groups][k][k].
pub fn conv2d_grouped_ref(
    x: &[f32],
    shape: [usize; 5],
    w: &[f32],
    bias: &[f32],
    cout: usize,
    geo: ConvGeometry,
    groups: usize,
) -> Vec<f32> {
    let [b, cin, t, h, wd] = shape;
    let (ho, wo, k) = (geo.output(h), geo.output(wd), geo.k);
    let (cin_g, cout_g) = (cin / groups, cout / groups);
    let mut y = vec![0.0; b * cout * t * ho * wo];
    for bi in 0..b {
        for co in 0..cout {
            for f in 0..t {
                for oy in 0..ho {
                    for ox in 0..wo {
                        let mut acc = bias[co] as f64;
                        for cg in 0..cin_g {
                            let ci = co / cout_g * cin_g + cg;
                            for ky in 0..k {
                                for kx in 0..k {
                                    let iy = (oy * geo.stride + ky * geo.dilation) as isize - geo.pad_before as isize;
                                    let ix = (ox * geo.stride + kx * geo.dilation) as isize - geo.pad_before as isize;
                                    if iy < 0 || ix < 0 || iy >= h as isize || ix >= wd as isize {
                                        continue;
                                    }
                                    let xv = x[(((bi * cin + ci) * t + f) * h + iy as usize) * wd + ix as usize];
                                    acc += xv as f64 * w[((co * cin_g + cg) * k + ky) * k + kx] as f64;
                                }
                            }
                        }
                        y[(((bi * cout + co) * t + f) * ho + oy) * wo + ox] = acc as f32;
                    }
                }
            }
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::{AdapterRequest, Gpu};
    use crate::ops::group_norm::{group_norm_ref, group_norm_stats, GroupNormWeights};
    use crate::ops::testing::{assert_close, assert_same_bits, dtypes, gpu, random, read_bits, stored, tolerance, upload};

    /// The fusions a case turns on; `norm`: GroupNorm of the input in this many groups, then SiLU
    /// when `silu`.
    #[derive(Clone, Copy, Default)]
    struct Fused {
        emb: bool,
        residual: bool,
        norm: Option<usize>,
        silu: bool,
        /// Scale the input by a per-(b, ci) factor.
        scale: bool,
        act: Activation,
        /// groups = cin = cout.
        depthwise: bool,
        /// gamma and beta scaled by 2^-14 (the normalized input mostly f16 subnormals), the
        /// weights by 3 * 2^10.
        tiny_norm: bool,
    }

    const EPS: f32 = 1e-5;

    /// Every candidate the tuner may pick for the case (both norm modes where the input is
    /// normalized), each against the reference and bit for bit against the device type's default.
    fn check(shape: [usize; 5], cout: usize, geo: ConvGeometry, fused: Fused, seed: u64) {
        let gpu = gpu();
        for dtype in dtypes(&gpu) {
            let mut default = None;
            for choice in ConvChoice::candidates(&gpu.device, fused.norm.is_some()) {
                let (_, bits) = run_scheduled(&gpu, shape, cout, geo, fused, seed, choice, dtype);
                let (first, want) = default.get_or_insert_with(|| (choice, bits.clone()));
                let what = format!("{dtype:?} conv {shape:?}->{cout} {geo:?} norm {:?} silu {}", fused.norm, fused.silu);
                assert_same_bits(&bits, want, &format!("{what}: {choice:?} against the default {first:?}"));
            }
        }
    }

    /// Runs the case as `choice` (None: as the device's tuner picks), checked against the CPU
    /// reference, and returns the kernels it recorded and the output's bits.
    #[allow(clippy::too_many_arguments)]
    fn run_scheduled(
        gpu: &Gpu,
        shape: [usize; 5],
        cout: usize,
        geo: ConvGeometry,
        fused: Fused,
        seed: u64,
        choice: impl Into<Option<ConvChoice>>,
        dtype: DType,
    ) -> (Vec<&'static str>, Vec<u32>) {
        let choice = choice.into();
        let mut rec = Recorder::new(gpu).with_activations(dtype);
        let [b, cin, t, h, wd] = shape;
        let out_shape = [b, cout, t, geo.output(h), geo.output(wd)];
        // Off-centre inputs, so that a missing normalization shows.
        let x: Vec<f32> = random(shape.iter().product(), seed).iter().map(|v| 2.0 * v + 0.5).collect();
        let (xt, x) = upload(gpu, &x, &shape, dtype).unwrap();
        let cin_g = if fused.depthwise { 1 } else { cin };
        let (norm_gain, w_gain) = if fused.tiny_norm { (2f32.powi(-14), 3072.0) } else { (1.0, 1.0) };
        let w: Vec<f32> = random(cout * cin_g * geo.k * geo.k, seed + 1).iter().map(|v| v * w_gain).collect();
        let bias = random(cout, seed + 2);
        let (et, emb) = upload(gpu, &random(cout, seed + 3), &[cout], dtype).unwrap();
        let (rt, res) = upload(gpu, &random(out_shape.iter().product(), seed + 4), &out_shape, dtype).unwrap();
        let (gamma, beta): (Vec<f32>, Vec<f32>) =
            (random(cin, seed + 5).iter().map(|v| v * norm_gain).collect(), random(cin, seed + 6).iter().map(|v| v * norm_gain).collect());
        let scale: Vec<f32> = random(b * cin, seed + 7).iter().map(|v| v + 1.0).collect();
        // The normalized input is rounded to the activation type in both norm modes: an applied
        // norm stores it, one on load rounds it as that store would.
        let conv_input = match fused.norm {
            Some(groups) => stored(&group_norm_ref(&x, b, cin, groups, &gamma, &beta, EPS, fused.silu), dtype),
            None if fused.scale => x.iter().enumerate().map(|(i, v)| v * scale[i / (t * h * wd)]).collect(),
            None => x.clone(),
        };
        let groups = if fused.depthwise { cin } else { 1 };
        let mut want = conv2d_grouped_ref(&conv_input, shape, &stored(&w, dtype), &bias, cout, geo, groups);
        let plane = out_shape[2] * out_shape[3] * out_shape[4];
        for (i, v) in want.iter_mut().enumerate() {
            if fused.emb {
                *v += emb[(i / plane) % cout];
            }
            if fused.residual {
                *v += res[i];
            }
            *v = fused.act.apply(*v);
        }
        let wt = if fused.depthwise {
            ConvWeights::upload_depthwise(&rec, &w, &bias, cout, geo.k, dtype, "w").unwrap()
        } else {
            ConvWeights::upload(&rec, &w, &bias, cout, cin, geo.k, dtype, "w").unwrap()
        };
        let st = Tensor::from_f32(gpu, &scale, &[b, cin], "scale").unwrap();
        let stats = fused.norm.map(|groups| {
            let gn = GroupNormWeights {
                groups,
                eps: EPS,
                gamma: Tensor::from_f32(gpu, &gamma, &[cin], "gamma").unwrap(),
                beta: Tensor::from_f32(gpu, &beta, &[cin], "beta").unwrap(),
            };
            group_norm_stats(&mut rec, &xt, &gn, "gn").unwrap()
        });
        let fusion = ConvFusion {
            norm: stats.as_ref().map(|stats| InputNorm { stats, silu: fused.silu, label: "gn" }),
            scale: fused.scale.then_some(&st),
            emb: fused.emb.then_some(&et),
            residual: fused.residual.then_some(&rt),
            act: fused.act,
        };
        let y = match choice {
            Some(choice) => conv2d_chosen(&mut rec, &xt, &wt, geo, fusion, choice, "conv").unwrap(),
            None => conv2d(&mut rec, &xt, &wt, geo, fusion, "conv").unwrap(),
        };
        let (program, _) = rec.finish().unwrap();
        program.run(gpu).unwrap();
        assert_eq!(y.shape, out_shape);
        let what = format!(
            "{choice:?} {dtype:?} conv {shape:?}->{cout} {geo:?} norm {:?} silu {} scale {} {:?} depthwise {}",
            fused.norm, fused.silu, fused.scale, fused.act, fused.depthwise
        );
        let (atol, rtol) = tolerance(dtype, (1e-4, 1e-5));
        assert_close(&y.read_f32(gpu).unwrap(), &want, atol, rtol, &what);
        (program.recording.ops.iter().map(|op| op.kernel.entry).collect(), read_bits(gpu, &y))
    }

    #[test]
    fn a_forced_schedule_runs_and_a_tuned_one_is_kept() {
        let fused = Fused { norm: Some(3), silu: true, residual: true, ..Fused::default() };
        let shape = [1, 6, 2, 7, 9];
        let forced = [
            ("conv=register/apply", vec!["group_norm_apply", "conv2d"]),
            ("conv=tiled/on_load", vec!["conv2d_tiled"]),
            ("conv=subgroup4x24/on_load", vec!["conv2d_subgroup"]),
        ];
        for (spec, kernels) in forced {
            let schedules = Some(crate::gpu::SchedulePolicy::parse(spec).unwrap());
            let gpu = Gpu::new(&AdapterRequest { schedules, ..AdapterRequest::from_arg_or_env(None) }).unwrap();
            // SwiftShader's subgroups have 4 lanes: no subgroup schedule to force there.
            if spec.contains("subgroup") && !gpu.device.has_subgroups(8) {
                continue;
            }
            let (recorded, _) = run_scheduled(&gpu, shape, 5, ConvGeometry::SAME3, fused, 40, None, DType::F32);
            assert_eq!(&recorded[recorded.len() - kernels.len()..], kernels, "{spec}");
        }
        // Tuned: in a tuning phase the tuner timed every candidate at this shape and the recording
        // used its pick. Its own cache folder gives it a memo of its own, whatever this process tuned before.
        let device = crate::gpu::Device::new(&AdapterRequest::from_arg_or_env(None)).unwrap();
        let dir = std::env::temp_dir().join(format!("vidm-conv-tuner-{}", std::process::id()));
        let tuner = crate::gpu::Tuner::new(&device.info, crate::gpu::SchedulePolicy::Cached, Some(&dir));
        let gpu = Gpu { device, kernels: crate::gpu::KernelCache::default(), tuner };
        let (recorded, report) =
            gpu.tuner.tuning(60.0, true, || run_scheduled(&gpu, [1, 6, 1, 9, 5], 3, ConvGeometry::SAME3, fused, 41, None, DType::F32).0);
        assert_eq!(report.measured, 1, "{report:?}");
        assert!(!dir.exists(), "a tuning phase writes nothing");
        let (shape, choice) = gpu.tuner.choices()["conv"]
            .iter()
            .find(|(s, _)| s.starts_with("6>3 k3s1d1p1,1 9x5 f32"))
            .map(|(s, c)| (s.clone(), c.clone()))
            .unwrap();
        let candidates = ConvChoice::candidates(&gpu.device, true);
        assert_eq!(choice.times_ms.len(), candidates.len(), "{shape}: {choice:?}");
        let picked = candidates.iter().find(|c| c.name(true) == choice.schedule).unwrap();
        let entry = match picked.schedule {
            ConvSchedule::Register => "conv2d",
            ConvSchedule::Tiled => "conv2d_tiled",
            ConvSchedule::Subgroup { .. } => "conv2d_subgroup",
        };
        assert_eq!(recorded.last(), Some(&entry), "{shape}: {choice:?}");
        assert_eq!(recorded.contains(&"group_norm_apply"), choice.schedule.ends_with("/apply"), "{shape}: {choice:?}");
    }

    #[test]
    fn conv3x3_odd_sizes() {
        check([2, 5, 3, 9, 11], 7, ConvGeometry::SAME3, Fused::default(), 1);
        check([1, 13, 1, 6, 5], 3, ConvGeometry::SAME3, Fused { emb: true, residual: true, ..Fused::default() }, 2);
    }

    #[test]
    fn conv1x1_with_epilogues() {
        check([2, 9, 2, 5, 7], 6, ConvGeometry::POINTWISE, Fused { residual: true, ..Fused::default() }, 3);
        check([1, 4, 3, 3, 3], 5, ConvGeometry::POINTWISE, Fused { emb: true, ..Fused::default() }, 4);
    }

    #[test]
    fn conv_spans_several_tiles() {
        // 70 output channels and 9 x 11 x 3 frames span more than one 64 x 64 tile; K = 21 * 9 is ragged.
        check([1, 21, 3, 9, 11], 70, ConvGeometry::SAME3, Fused { emb: true, residual: true, ..Fused::default() }, 7);
    }

    #[test]
    fn conv_stride2_asymmetric_pad() {
        check([1, 6, 1, 10, 14], 5, ConvGeometry::DOWN3, Fused::default(), 5);
        check([2, 3, 1, 7, 9], 9, ConvGeometry::DOWN3, Fused::default(), 6);
    }

    #[test]
    fn conv_normalizes_its_input() {
        let norm = |groups: usize, silu: bool| Fused { norm: Some(groups), silu, ..Fused::default() };
        // The ResBlock in_layers (+ emb) and out_layers (+ residual), batch 2 and several frames.
        check([2, 6, 3, 9, 11], 7, ConvGeometry::SAME3, Fused { emb: true, ..norm(3, true) }, 8);
        check([2, 8, 2, 5, 7], 70, ConvGeometry::SAME3, Fused { residual: true, ..norm(4, true) }, 9);
        // The attention qkv (no SiLU) and a 1x1 with SiLU.
        check([2, 12, 1, 1, 37], 36, ConvGeometry::POINTWISE, norm(4, false), 10);
        check([1, 9, 3, 5, 3], 5, ConvGeometry::POINTWISE, Fused { residual: true, ..norm(3, true) }, 11);
        // Padding after the norm on all sides, the VQ downsample's asymmetric pad and stride.
        check([1, 4, 1, 3, 4], 6, ConvGeometry::SAME3, norm(1, false), 12);
        check([2, 6, 1, 10, 13], 5, ConvGeometry::DOWN3, norm(2, true), 13);
    }

    #[test]
    fn conv_dilated_and_strided_with_activations() {
        let relu = Fused { act: Activation::Relu, ..Fused::default() };
        // ResNet's dilated 3x3s and the ASPP rates (wider than the image: only the centre tap hits).
        check([1, 6, 1, 13, 11], 5, ConvGeometry::symmetric(3, 1, 2), Fused { residual: true, ..relu }, 30);
        check([2, 5, 1, 9, 17], 9, ConvGeometry::symmetric(3, 1, 12), relu, 31);
        check([1, 4, 1, 7, 6], 3, ConvGeometry::symmetric(3, 1, 36), relu, 32);
        // The ResNet stem and a strided bottleneck 3x3; a strided, dilated 3x3.
        check([1, 3, 1, 19, 23], 6, ConvGeometry::symmetric(7, 2, 1), relu, 33);
        check([1, 5, 1, 10, 9], 7, ConvGeometry::symmetric(3, 2, 1), Fused { act: Activation::Hardswish, ..Fused::default() }, 34);
        check([1, 4, 1, 15, 13], 5, ConvGeometry::symmetric(3, 2, 3), Fused { act: Activation::Hardsigmoid, ..Fused::default() }, 35);
        // A strided 1x1 (the bottleneck downsample) and a 1x1 with the squeeze-excitation scale.
        check([1, 6, 1, 9, 7], 10, ConvGeometry { stride: 2, ..ConvGeometry::POINTWISE }, Fused::default(), 36);
        check([2, 7, 1, 5, 9], 6, ConvGeometry::POINTWISE, Fused { scale: true, residual: true, ..Fused::default() }, 37);
    }

    #[test]
    fn conv_depthwise_odd_channels() {
        let dw = |act| Fused { depthwise: true, act, ..Fused::default() };
        // MobileNetV3's depthwise 3x3 and 5x5: strided, dilated (the last stage), a ragged channel vec4.
        check([1, 7, 1, 11, 9], 7, ConvGeometry::symmetric(3, 1, 1), dw(Activation::Relu), 40);
        check([2, 9, 1, 12, 13], 9, ConvGeometry::symmetric(3, 2, 1), dw(Activation::Hardswish), 41);
        check([1, 6, 1, 13, 10], 6, ConvGeometry::symmetric(5, 2, 1), dw(Activation::Relu), 42);
        check([1, 5, 1, 9, 11], 5, ConvGeometry::symmetric(5, 1, 2), Fused { residual: true, ..dw(Activation::Hardswish) }, 43);
    }

    #[test]
    fn conv_sparse_taps_and_wide_depthwise_odd_sizes() {
        let relu = Fused { act: Activation::Relu, ..Fused::default() };
        let dw = |act| Fused { depthwise: true, act, ..Fused::default() };
        // Spans wider than their 4 x k taps load only the taps: dilation 5 (the first), a strided
        // dilated 3x3, a strided 1x1 over several frames, ragged column blocks throughout.
        check([1, 5, 1, 17, 23], 6, ConvGeometry::symmetric(3, 1, 5), Fused { residual: true, ..relu }, 50);
        check([2, 3, 2, 19, 21], 5, ConvGeometry::symmetric(3, 2, 6), relu, 51);
        check([1, 6, 3, 9, 15], 7, ConvGeometry { stride: 2, ..ConvGeometry::POINTWISE }, Fused { emb: true, ..Fused::default() }, 52);
        // Depthwise: 4-column blocks over several frames and batch rows, a sparse dilated 3x3, the
        // dilated 5x5 of MobileNetV3's last stage, an input scale (squeeze-excitation), a norm.
        check([2, 11, 2, 7, 22], 11, ConvGeometry::symmetric(3, 1, 1), dw(Activation::Hardswish), 53);
        check([1, 6, 1, 15, 19], 6, ConvGeometry::symmetric(3, 1, 6), dw(Activation::Relu), 54);
        check([1, 10, 1, 13, 17], 10, ConvGeometry::symmetric(5, 1, 2), Fused { scale: true, ..dw(Activation::None) }, 55);
        check([2, 8, 1, 9, 13], 8, ConvGeometry::symmetric(5, 2, 1), Fused { norm: Some(2), silu: true, ..dw(Activation::None) }, 56);
    }

    #[test]
    fn the_f16_norm_on_load_rounds_as_the_apply_pass_stores() {
        // An identity norm (mean 0, rstd 1, gamma 1, beta 0) of an f32 input under f16 activations:
        // the apply pass stores x as f16, on load rounds it with `round_to_f16`. Inputs: every 5th
        // positive finite f16 (subnormals included), the ties halfway to the next one and the f32s
        // either side of each tie, both signs, and the overflow edge. Weights 1, 3 and 1024 show the
        // rounded input through the f16 output (1024 lifts subnormals to normals' precision), and
        // the expected bits are the IEEE rounding of the CPU's `half`.
        let gpu = gpu();
        if !dtypes(&gpu).contains(&DType::F16) {
            return;
        }
        let f16 = |v: f32| half::f16::from_f32(v);
        // 2^-25 (halfway from 0 to the least subnormal) and 65520 (from 65504 to infinity), and the
        // f32s either side.
        let edges = [0x3300_0000, 0x477f_f000].into_iter().flat_map(|b: u32| [b - 1, b, b + 1].map(f32::from_bits));
        let mut x: Vec<f32> = [0.0, 65504.0, 65535.0, 1.0e-8].into_iter().chain(edges).collect();
        for h in (0..0x7bffu16).step_by(5) {
            let (lo, hi) = (half::f16::from_bits(h).to_f32(), half::f16::from_bits(h + 1).to_f32());
            let tie = (lo + hi) / 2.0;
            x.extend([lo, tie, f32::from_bits(tie.to_bits() - 1), f32::from_bits(tie.to_bits() + 1)]);
        }
        x.extend(x.clone().iter().map(|v| -v));
        x.resize(x.len().next_multiple_of(64), 1.0);
        let shape = [1, 1, 1, 64, x.len() / 64];
        let weights = [1.0, 3.0, 1024.0];
        // The GEMM's sum starts from +0: a product of -0 leaves it +0.
        let want: Vec<u32> =
            weights.iter().flat_map(|&w| x.iter().map(move |&v| u32::from(f16(0.0 + f16(v).to_f32() * w).to_bits()))).collect();
        let xt = Tensor::from_f32(&gpu, &x, &shape, "x").unwrap();
        let stats = Tensor::from_f32(&gpu, &[0.0, 1.0, 1.0, 0.0], &[1, 4], "stats").unwrap();
        for choice in ConvChoice::candidates(&gpu.device, true) {
            let mut rec = Recorder::new(&gpu).with_activations(DType::F16);
            let wt = ConvWeights::upload(&rec, &weights, &[0.0; 3], 3, 1, 1, DType::F16, "w").unwrap();
            let fusion = ConvFusion::with_norm(&stats, false, "gn");
            let y = conv2d_chosen(&mut rec, &xt, &wt, ConvGeometry::POINTWISE, fusion, choice, "conv").unwrap();
            rec.finish().unwrap().0.run(&gpu).unwrap();
            assert_same_bits(&read_bits(&gpu, &y), &want, &format!("{choice:?} f16 rounding of the normalized input"));
        }
    }

    #[test]
    fn the_f16_norm_on_load_keeps_subnormal_normalized_inputs() {
        // gamma and beta of 2^-14 and less put most normalized inputs (and their SiLU) among f16's
        // subnormals, which the rounding keeps as the f16 store does; 3 x 2^10-scale weights make a
        // quantum of them show in the output. Every candidate, bit for bit (`check`).
        let fused = Fused { norm: Some(2), silu: true, tiny_norm: true, ..Fused::default() };
        check([2, 4, 1, 7, 9], 5, ConvGeometry::SAME3, fused, 60);
        check([1, 6, 2, 5, 13], 3, ConvGeometry::POINTWISE, Fused { silu: false, residual: true, ..fused }, 61);
    }

    #[test]
    fn bisect_mode_writes_the_normalized_input() {
        let gpu = gpu();
        let mut rec = Recorder::new(&gpu).tapping_every_op();
        let shape = [2, 4, 2, 5, 6];
        let (b, c, groups) = (shape[0], shape[1], 2);
        let x = random(shape.iter().product(), 20);
        let (gamma, beta) = (random(c, 21), random(c, 22));
        let w = random(3 * c * 9, 23);
        let gn = GroupNormWeights {
            groups,
            eps: EPS,
            gamma: Tensor::from_f32(&gpu, &gamma, &[c], "gamma").unwrap(),
            beta: Tensor::from_f32(&gpu, &beta, &[c], "beta").unwrap(),
        };
        let xt = Tensor::from_f32(&gpu, &x, &shape, "x").unwrap();
        let wt = ConvWeights::upload(&rec, &w, &[0.0; 3], 3, c, 3, DType::F32, "w").unwrap();
        let stats = group_norm_stats(&mut rec, &xt, &gn, "gn").unwrap();
        let fusion = ConvFusion { norm: Some(InputNorm { stats: &stats, silu: true, label: "gn" }), ..ConvFusion::default() };
        let y = conv2d(&mut rec, &xt, &wt, ConvGeometry::SAME3, fusion, "conv").unwrap();
        let (program, taps) = rec.finish().unwrap();
        program.run(&gpu).unwrap();
        let normed = group_norm_ref(&x, b, c, groups, &gamma, &beta, EPS, true);
        let tap = &taps.iter().find(|(name, _)| name == "gn").expect("the normalized input is tapped").1;
        assert_close(&tap.read_f32(&gpu).unwrap(), &normed, 2e-5, 2e-5, "tapped GN");
        let want = conv2d_ref(&normed, shape, &w, &[0.0; 3], 3, ConvGeometry::SAME3);
        assert_close(&y.read_f32(&gpu).unwrap(), &want, 1e-4, 1e-5, "conv of the tapped GN");
    }
}
