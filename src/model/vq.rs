//! The VQ-f4 autoencoder (LDM `model.py` Encoder / Decoder, taming `VectorQuantizer2`),
//! VIDM-SPEC §2.1 and §6.1. Frames are (N, C, 1, H, W): the frame axis of the shared kernels is 1.

use super::config::VqConfig;
use super::layers::{Conv, GroupNorm};
use super::weights::{DeviceWeights, Param, VarBuilder};
use crate::gpu::{GpuError, Recorder, Tensor};
use crate::ops::conv::{ConvFusion, ConvGeometry};
use crate::ops::quantize::quantize;
use crate::ops::resample::{resample, Resample};

const GROUPS: usize = 32;
const EPS: f32 = 1e-6;

/// ResnetBlock with temb_channels = 0: norm1, swish, conv1, norm2, swish, conv2, + (nin_shortcut) x.
struct ResnetBlock {
    norm1: GroupNorm,
    conv1: Conv,
    norm2: GroupNorm,
    conv2: Conv,
    nin_shortcut: Option<Conv>,
}

impl ResnetBlock {
    fn new(vb: &VarBuilder, cin: usize, cout: usize) -> ResnetBlock {
        ResnetBlock {
            norm1: GroupNorm::new(&vb.pp("norm1"), cin, GROUPS, EPS),
            conv1: Conv::new2d(&vb.pp("conv1"), cin, cout, ConvGeometry::SAME3),
            norm2: GroupNorm::new(&vb.pp("norm2"), cout, GROUPS, EPS),
            conv2: Conv::new2d(&vb.pp("conv2"), cout, cout, ConvGeometry::SAME3),
            nin_shortcut: (cin != cout).then(|| Conv::new2d(&vb.pp("nin_shortcut"), cin, cout, ConvGeometry::POINTWISE)),
        }
    }

    fn forward(&self, rec: &mut Recorder, w: &DeviceWeights, x: Tensor, label: &str) -> Result<Tensor, GpuError> {
        let norm1 = format!("{label}.norm1");
        let stats = self.norm1.stats(rec, w, &x, &norm1)?;
        let h = self.conv1.forward_fused(rec, w, &x, ConvFusion::with_norm(&stats, true, &norm1), &format!("{label}.conv1"))?;
        let norm2 = format!("{label}.norm2");
        let stats = self.norm2.stats(rec, w, &h, &norm2)?;
        let skip = match &self.nin_shortcut {
            Some(c) => c.forward(rec, w, &x, &format!("{label}.nin_shortcut"))?,
            None => x,
        };
        let out = self.conv2.forward_fused(
            rec,
            w,
            &h,
            ConvFusion { residual: Some(&skip), ..ConvFusion::with_norm(&stats, true, &norm2) },
            label,
        )?;
        rec.tap(label, &out);
        Ok(out)
    }
}

pub struct Encoder {
    conv_in: Conv,
    /// Per level: its ResnetBlocks, then the downsample conv (all but the last level).
    down: Vec<(Vec<ResnetBlock>, Option<Conv>)>,
    mid: [ResnetBlock; 2],
    norm_out: GroupNorm,
    conv_out: Conv,
    quant_conv: Conv,
}

impl Encoder {
    /// `vb` at the VQ model's root (`first_stage_model`).
    pub fn new(vb: &VarBuilder, cfg: &VqConfig) -> Encoder {
        let e = vb.pp("encoder");
        let mut block_in = cfg.ch;
        let levels = cfg.ch_mult.len();
        let down = (0..levels)
            .map(|i| {
                let block_out = cfg.ch * cfg.ch_mult[i];
                let blocks = (0..cfg.num_res_blocks)
                    .map(|j| {
                        let b = ResnetBlock::new(&e.pp("down").pp(i).pp("block").pp(j), block_in, block_out);
                        block_in = block_out;
                        b
                    })
                    .collect();
                let downsample = (i != levels - 1)
                    .then(|| Conv::new2d(&e.pp("down").pp(i).pp("downsample").pp("conv"), block_in, block_in, ConvGeometry::DOWN3));
                (blocks, downsample)
            })
            .collect();
        Encoder {
            conv_in: Conv::new2d(&e.pp("conv_in"), cfg.in_channels, cfg.ch, ConvGeometry::SAME3),
            down,
            mid: [
                ResnetBlock::new(&e.pp("mid").pp("block_1"), block_in, block_in),
                ResnetBlock::new(&e.pp("mid").pp("block_2"), block_in, block_in),
            ],
            norm_out: GroupNorm::new(&e.pp("norm_out"), block_in, GROUPS, EPS),
            conv_out: Conv::new2d(&e.pp("conv_out"), block_in, cfg.z_channels, ConvGeometry::SAME3),
            quant_conv: Conv::new2d(&vb.pp("quant_conv"), cfg.z_channels, cfg.embed_dim, ConvGeometry::POINTWISE),
        }
    }

    /// encode() = quant_conv(encoder(x)), no quantisation: x (N, 3, 1, S, S) -> (N, embed, 1, h, w).
    pub fn forward(&self, rec: &mut Recorder, w: &DeviceWeights, x: &Tensor) -> Result<Tensor, GpuError> {
        let mut h = self.conv_in.forward(rec, w, x, "encoder.conv_in")?;
        rec.tap("encoder.conv_in", &h);
        for (i, (blocks, downsample)) in self.down.iter().enumerate() {
            for (j, b) in blocks.iter().enumerate() {
                h = b.forward(rec, w, h, &format!("encoder.down.{i}.block.{j}"))?;
            }
            if let Some(conv) = downsample {
                let label = format!("encoder.down.{i}.downsample");
                let d = conv.forward(rec, w, &h, &label)?;
                rec.tap(&label, &d);
                h = d;
            }
        }
        h = self.mid[0].forward(rec, w, h, "encoder.mid.block_1")?;
        h = self.mid[1].forward(rec, w, h, "encoder.mid.block_2")?;
        let stats = self.norm_out.stats(rec, w, &h, "encoder.norm_out")?;
        let z = self.conv_out.forward_fused(rec, w, &h, ConvFusion::with_norm(&stats, true, "encoder.norm_out"), "encoder")?;
        rec.tap("encoder", &z);
        let q = self.quant_conv.forward(rec, w, &z, "quant_conv")?;
        rec.tap("quant_conv", &q);
        Ok(q)
    }
}

pub struct Decoder {
    codebook: Param,
    post_quant_conv: Conv,
    conv_in: Conv,
    mid: [ResnetBlock; 2],
    /// Indexed by level as stored (`up.0` is the highest resolution); run from the last level down.
    up: Vec<(Vec<ResnetBlock>, Option<Conv>)>,
    norm_out: GroupNorm,
    conv_out: Conv,
}

impl Decoder {
    pub fn new(vb: &VarBuilder, cfg: &VqConfig) -> Decoder {
        let d = vb.pp("decoder");
        let levels = cfg.ch_mult.len();
        let mut block_in = cfg.ch * cfg.ch_mult[levels - 1];
        let conv_in = Conv::new2d(&d.pp("conv_in"), cfg.z_channels, block_in, ConvGeometry::SAME3);
        let mid = [
            ResnetBlock::new(&d.pp("mid").pp("block_1"), block_in, block_in),
            ResnetBlock::new(&d.pp("mid").pp("block_2"), block_in, block_in),
        ];
        let mut up: Vec<(Vec<ResnetBlock>, Option<Conv>)> = Vec::new();
        for i in (0..levels).rev() {
            let block_out = cfg.ch * cfg.ch_mult[i];
            let blocks = (0..=cfg.num_res_blocks)
                .map(|j| {
                    let b = ResnetBlock::new(&d.pp("up").pp(i).pp("block").pp(j), block_in, block_out);
                    block_in = block_out;
                    b
                })
                .collect();
            let upsample =
                (i != 0).then(|| Conv::new2d(&d.pp("up").pp(i).pp("upsample").pp("conv"), block_in, block_in, ConvGeometry::SAME3));
            up.insert(0, (blocks, upsample));
        }
        Decoder {
            codebook: vb.pp("quantize").pp("embedding").get("weight", &[cfg.n_embed, cfg.embed_dim]),
            post_quant_conv: Conv::new2d(&vb.pp("post_quant_conv"), cfg.embed_dim, cfg.z_channels, ConvGeometry::POINTWISE),
            conv_in,
            mid,
            up,
            norm_out: GroupNorm::new(&d.pp("norm_out"), block_in, GROUPS, EPS),
            conv_out: Conv::new2d(&d.pp("conv_out"), block_in, cfg.out_ch, ConvGeometry::SAME3),
        }
    }

    /// decode(): quantise, post_quant_conv, decoder. z (N, embed, 1, h, w) -> (codes [N*h*w], image).
    pub fn forward(&self, rec: &mut Recorder, w: &DeviceWeights, z: &Tensor) -> Result<(Tensor, Tensor), GpuError> {
        let (indices, zq) = quantize(rec, z, w.get(&self.codebook), "quantize")?;
        rec.tap("indices", &indices);
        rec.tap("z_q", &zq);
        let p = self.post_quant_conv.forward(rec, w, &zq, "post_quant_conv")?;
        rec.tap("post_quant_conv", &p);
        let mut h = self.conv_in.forward(rec, w, &p, "decoder.conv_in")?;
        rec.tap("decoder.conv_in", &h);
        h = self.mid[0].forward(rec, w, h, "decoder.mid.block_1")?;
        h = self.mid[1].forward(rec, w, h, "decoder.mid.block_2")?;
        for (i, (blocks, upsample)) in self.up.iter().enumerate().rev() {
            for (j, b) in blocks.iter().enumerate() {
                h = b.forward(rec, w, h, &format!("decoder.up.{i}.block.{j}"))?;
            }
            if let Some(conv) = upsample {
                let label = format!("decoder.up.{i}.upsample");
                let u = resample(rec, &h, Resample::Nearest2x, &format!("{label}.nearest"))?;
                let c = conv.forward(rec, w, &u, &label)?;
                rec.tap(&label, &c);
                h = c;
            }
        }
        let stats = self.norm_out.stats(rec, w, &h, "decoder.norm_out")?;
        let img = self.conv_out.forward_fused(rec, w, &h, ConvFusion::with_norm(&stats, true, "decoder.norm_out"), "decoder")?;
        rec.tap("decoder", &img);
        Ok((indices, img))
    }
}
