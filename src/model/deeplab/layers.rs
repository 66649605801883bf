//! What every DeepLabV3 layer is made of: a convolution with its BatchNorm folded in and an
//! activation epilogue, and the handful of other operations the three networks use ([`Ops`]),
//! which the CPU reference and the GPU recording both implement, so the block structure in
//! `resnet.rs`, `mobilenetv3.rs` and `deeplabv3.rs` is written once.

pub use crate::ops::conv::Activation;

/// Where a conv sits: everything about it that the state dict does not say.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvSpec {
    pub stride: usize,
    pub dilation: usize,
    /// 1, or the channel count for a depthwise conv.
    pub groups: usize,
    pub act: Activation,
}

impl ConvSpec {
    pub const fn new(stride: usize, dilation: usize, act: Activation) -> ConvSpec {
        ConvSpec { stride, dilation, groups: 1, act }
    }
}

/// A 2-D convolution (square kernel, zero padding `dilation * (k - 1) / 2` on every side, as every
/// conv in these networks has) with any BatchNorm after it folded into `weight` and `bias`.
#[derive(Clone, Debug)]
pub struct Conv {
    /// Numbers the model's convs in load order (the GPU keeps their uploaded weights by it).
    pub id: usize,
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
    pub spec: ConvSpec,
    /// [cout][cin / groups][k][k]
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

impl Conv {
    pub fn padding(&self) -> usize {
        self.spec.dilation * (self.k - 1) / 2
    }

    pub fn output(&self, size: usize) -> usize {
        (size + 2 * self.padding() - self.spec.dilation * (self.k - 1) - 1) / self.spec.stride + 1
    }
}

/// Folds an eval-mode BatchNorm (`gamma * (y - mean) / sqrt(var + eps) + beta`) into the conv
/// before it, in f64: `w' = w * s`, `b' = (b - mean) * s + beta` with `s = gamma / sqrt(var + eps)`.
pub fn fold_batch_norm(weight: &mut [f32], bias: &mut [f32], gamma: &[f32], beta: &[f32], mean: &[f32], var: &[f32], eps: f64) {
    let per_channel = weight.len() / bias.len();
    for (co, b) in bias.iter_mut().enumerate() {
        let scale = f64::from(gamma[co]) / (f64::from(var[co]) + eps).sqrt();
        for w in &mut weight[co * per_channel..(co + 1) * per_channel] {
            *w = (f64::from(*w) * scale) as f32;
        }
        *b = ((f64::from(*b) - f64::from(mean[co])) * scale + f64::from(beta[co])) as f32;
    }
}

/// The operations of the three networks on one frame's feature maps.
pub trait Ops {
    type Map;
    type Error;
    /// `[channels, height, width]`
    fn dims(&self, x: &Self::Map) -> [usize; 3];
    /// `act(conv(x * scale[c]) + residual)`; `scale` of dims `[c, 1, 1]` (squeeze-excitation).
    fn conv(
        &mut self,
        x: &Self::Map,
        conv: &Conv,
        scale: Option<&Self::Map>,
        residual: Option<&Self::Map>,
    ) -> Result<Self::Map, Self::Error>;
    /// 3x3, stride 2, padding 1 (ResNet's stem).
    fn max_pool(&mut self, x: &Self::Map) -> Result<Self::Map, Self::Error>;
    /// `[c, 1, 1]`: the mean over each channel.
    fn global_average(&mut self, x: &Self::Map) -> Result<Self::Map, Self::Error>;
    /// Bilinear, `align_corners=False` (no antialiasing), as `F.interpolate` in the head.
    fn resize(&mut self, x: &Self::Map, height: usize, width: usize) -> Result<Self::Map, Self::Error>;
    /// Along channels.
    fn concat(&mut self, parts: &[Self::Map]) -> Result<Self::Map, Self::Error>;
}
