//! The model's building blocks: each holds its params (key + shape) and records its op.

use super::weights::{DeviceWeights, Param, VarBuilder};
use crate::gpu::{GpuError, Recorder, Tensor};
use crate::ops::conv::{conv2d, ConvFusion, ConvGeometry, ConvWeights};
use crate::ops::group_norm::{group_norm, group_norm_stats, GroupNormWeights};
use crate::ops::linear::{linear, LinearWeights};

pub struct Conv {
    pub weight: Param,
    pub bias: Param,
    pub cin: usize,
    pub cout: usize,
    pub geo: ConvGeometry,
}

impl Conv {
    /// `file_shape` is the weight's shape as stored: [cout, cin, k, k] or with singleton axes.
    pub fn new(vb: &VarBuilder, file_shape: &[usize], cin: usize, cout: usize, geo: ConvGeometry) -> Conv {
        assert_eq!(file_shape.iter().product::<usize>(), cout * cin * geo.k * geo.k, "conv shape");
        Conv { weight: vb.conv("weight", file_shape, cout, cin, geo.k), bias: vb.get("bias", &[cout]), cin, cout, geo }
    }

    /// A 2-D conv stored [cout, cin, k, k].
    pub fn new2d(vb: &VarBuilder, cin: usize, cout: usize, geo: ConvGeometry) -> Conv {
        Conv::new(vb, &[cout, cin, geo.k, geo.k], cin, cout, geo)
    }

    /// A per-frame Conv3d stored [cout, cin, 1, k, k].
    pub fn new3d(vb: &VarBuilder, cin: usize, cout: usize, geo: ConvGeometry) -> Conv {
        Conv::new(vb, &[cout, cin, 1, geo.k, geo.k], cin, cout, geo)
    }

    fn weights(&self, w: &DeviceWeights) -> ConvWeights {
        ConvWeights {
            cin: self.cin,
            cout: self.cout,
            k: self.geo.k,
            depthwise: false,
            packed: w.get(&self.weight).clone(),
            bias: w.get(&self.bias).clone(),
        }
    }

    pub fn forward(&self, rec: &mut Recorder, w: &DeviceWeights, x: &Tensor, label: &str) -> Result<Tensor, GpuError> {
        conv2d(rec, x, &self.weights(w), self.geo, ConvFusion::default(), label)
    }

    /// conv(x) + bias with the fusions of `fusion`: the input's GroupNorm(+SiLU) (from
    /// `GroupNorm::stats`), + emb[co], + residual.
    pub fn forward_fused(
        &self,
        rec: &mut Recorder,
        w: &DeviceWeights,
        x: &Tensor,
        fusion: ConvFusion,
        label: &str,
    ) -> Result<Tensor, GpuError> {
        conv2d(rec, x, &self.weights(w), self.geo, fusion, label)
    }
}

pub struct GroupNorm {
    pub weight: Param,
    pub bias: Param,
    pub groups: usize,
    pub eps: f32,
}

impl GroupNorm {
    pub fn new(vb: &VarBuilder, channels: usize, groups: usize, eps: f32) -> GroupNorm {
        GroupNorm { weight: vb.get("weight", &[channels]), bias: vb.get("bias", &[channels]), groups, eps }
    }

    fn weights(&self, w: &DeviceWeights) -> GroupNormWeights {
        GroupNormWeights { groups: self.groups, eps: self.eps, gamma: w.get(&self.weight).clone(), beta: w.get(&self.bias).clone() }
    }

    /// GN(x) (then SiLU when `silu`), written out.
    pub fn forward(&self, rec: &mut Recorder, w: &DeviceWeights, x: &Tensor, silu: bool, label: &str) -> Result<Tensor, GpuError> {
        group_norm(rec, x, &self.weights(w), silu, label)
    }

    /// GN(x)'s per-channel parameters, for a conv that normalizes x as it loads it
    /// (`Conv::forward_fused` with `ConvFusion::norm`). `label` is the normalized activation's.
    pub fn stats(&self, rec: &mut Recorder, w: &DeviceWeights, x: &Tensor, label: &str) -> Result<Tensor, GpuError> {
        group_norm_stats(rec, x, &self.weights(w), label)
    }
}

pub struct Linear {
    pub weight: Param,
    pub bias: Param,
    pub in_features: usize,
    pub out_features: usize,
}

impl Linear {
    pub fn new(vb: &VarBuilder, in_features: usize, out_features: usize) -> Linear {
        Linear { weight: vb.get("weight", &[out_features, in_features]), bias: vb.get("bias", &[out_features]), in_features, out_features }
    }

    /// One row read at `x_offset` of `x`, optionally through SiLU first.
    pub fn forward(
        &self,
        rec: &mut Recorder,
        w: &DeviceWeights,
        x: &Tensor,
        x_offset: usize,
        silu_input: bool,
        label: &str,
    ) -> Result<Tensor, GpuError> {
        let lin = LinearWeights {
            in_features: self.in_features,
            out_features: self.out_features,
            weight: w.get(&self.weight).clone(),
            bias: w.get(&self.bias).clone(),
        };
        linear(rec, x, x_offset, 1, &lin, silu_input, label)
    }
}
