//! The MobileNetV3-Large backbone as torchvision's `mobilenetv3.py` builds it for DeepLabV3
//! (`mobilenet_v3_large(dilated=True)`, its `features`): a 3x3/2 Hardswish stem, the 15 inverted
//! residual blocks of `_mobilenet_v3_conf("mobilenet_v3_large")`, the last three at dilation 2
//! and stride 1 (features at 1/16), and a 1x1 Hardswish conv. Channel widths (any width
//! multiplier) are read from the state dict; kernel sizes, squeeze-excitation and the activation
//! of each block are the architecture's and checked against it.

use super::layers::{Activation, Conv, ConvSpec, Ops};
use super::state_dict::StateDict;
use super::DeepLabError;

/// `norm_layer = partial(nn.BatchNorm2d, eps=0.001, momentum=0.01)`.
const EPS: f64 = 1e-3;

/// One row of `_mobilenet_v3_conf`'s large setting: kernel, squeeze-excitation, Hardswish (else
/// ReLU), stride.
struct BlockConf {
    kernel: usize,
    se: bool,
    hardswish: bool,
    stride: usize,
}

const fn conf(kernel: usize, se: bool, hardswish: bool, stride: usize) -> BlockConf {
    BlockConf { kernel, se, hardswish, stride }
}

const LARGE: [BlockConf; 15] = [
    conf(3, false, false, 1),
    conf(3, false, false, 2),
    conf(3, false, false, 1),
    conf(5, true, false, 2),
    conf(5, true, false, 1),
    conf(5, true, false, 1),
    conf(3, false, true, 2),
    conf(3, false, true, 1),
    conf(3, false, true, 1),
    conf(3, false, true, 1),
    conf(3, true, true, 1),
    conf(3, true, true, 1),
    conf(5, true, true, 2),
    conf(5, true, true, 1),
    conf(5, true, true, 1),
];
/// `dilated=True`: blocks from here on run at dilation 2, and their stride becomes 1.
const DILATED_FROM: usize = 12;

/// `SqueezeExcitation(scale_activation=nn.Hardsigmoid)`: global average -> fc1 (ReLU) -> fc2
/// (Hardsigmoid) -> scales the input's channels (which the next conv does as it loads them).
pub struct SqueezeExcitation {
    fc1: Conv,
    fc2: Conv,
}

impl SqueezeExcitation {
    /// The per-channel scale, `[c, 1, 1]`.
    fn scale<O: Ops>(&self, ops: &mut O, x: &O::Map) -> Result<O::Map, O::Error> {
        let pooled = ops.global_average(x)?;
        let squeezed = ops.conv(&pooled, &self.fc1, None, None)?;
        ops.conv(&squeezed, &self.fc2, None, None)
    }
}

/// `InvertedResidual`: [1x1 expand] -> depthwise kxk -> [squeeze-excitation] -> 1x1 project
/// (no activation), plus the input when the configured stride is 1 and the widths match.
pub struct InvertedResidual {
    expand: Option<Conv>,
    depthwise: Conv,
    se: Option<SqueezeExcitation>,
    project: Conv,
    residual: bool,
}

impl InvertedResidual {
    fn load(w: &StateDict, at: &str, cin: usize, index: usize) -> Result<InvertedResidual, DeepLabError> {
        let conf = &LARGE[index];
        let act = if conf.hardswish { Activation::Hardswish } else { Activation::Relu };
        let (stride, dilation) = if index >= DILATED_FROM { (1, 2) } else { (conf.stride, 1) };
        let layer = |i: usize| format!("{at}.block.{i}");
        // The expand conv exists only when the expanded width differs from the input's: it is
        // the 1x1 in front of the depthwise kxk.
        let has_expand = w.shape(&format!("{}.0.weight", layer(0))).is_some_and(|shape| shape.get(2) == Some(&1));
        let mut i = 0;
        let expand = if has_expand {
            i += 1;
            Some(w.conv_bn(&format!("{}.0", layer(0)), &format!("{}.1", layer(0)), EPS, cin, 1, ConvSpec::new(1, 1, act))?)
        } else {
            None
        };
        let expanded = expand.as_ref().map_or(cin, |e| e.cout);
        let spec = ConvSpec { stride, dilation, groups: expanded, act };
        let depthwise = w.conv_bn(&format!("{}.0", layer(i)), &format!("{}.1", layer(i)), EPS, expanded, conf.kernel, spec)?;
        i += 1;
        if depthwise.cout != expanded {
            let problem = format!(
                "is a {0}x{0} conv to {1} channels, expected MobileNetV3-Large's depthwise {0}x{0} on {expanded}",
                conf.kernel, depthwise.cout
            );
            return Err(DeepLabError::Tensor { path: w.path().to_owned(), key: format!("{}.0.weight", layer(i - 1)), problem });
        }
        let has_se = w.has(&format!("{}.fc1.weight", layer(i)));
        if has_se != conf.se {
            return Err(DeepLabError::NotDeepLab {
                path: w.path().to_owned(),
                found: format!(
                    "{at} {} squeeze-excitation, which MobileNetV3-Large's block {index} {}",
                    has_se_text(has_se),
                    has_se_text(conf.se)
                ),
            });
        }
        let se = if has_se {
            let fc1 = w.conv_bias(&format!("{}.fc1", layer(i)), expanded, 1, ConvSpec::new(1, 1, Activation::Relu))?;
            let fc2 = w.conv_bias(&format!("{}.fc2", layer(i)), fc1.cout, 1, ConvSpec::new(1, 1, Activation::Hardsigmoid))?;
            i += 1;
            Some(SqueezeExcitation { fc1, fc2 })
        } else {
            None
        };
        let project =
            w.conv_bn(&format!("{}.0", layer(i)), &format!("{}.1", layer(i)), EPS, expanded, 1, ConvSpec::new(1, 1, Activation::None))?;
        // torchvision tests the configured stride, so the dilated block 12 (stride 2 in the
        // table, 1 in effect) has no residual even where its widths would match.
        let residual = conf.stride == 1 && cin == project.cout;
        Ok(InvertedResidual { expand, depthwise, se, project, residual })
    }

    fn forward<O: Ops>(&self, ops: &mut O, x: &O::Map) -> Result<O::Map, O::Error> {
        let expanded = match &self.expand {
            Some(e) => Some(ops.conv(x, e, None, None)?),
            None => None,
        };
        let y = ops.conv(expanded.as_ref().unwrap_or(x), &self.depthwise, None, None)?;
        let scale = match &self.se {
            Some(se) => Some(se.scale(ops, &y)?),
            None => None,
        };
        ops.conv(&y, &self.project, scale.as_ref(), self.residual.then_some(x))
    }
}

fn has_se_text(has: bool) -> &'static str {
    if has {
        "has"
    } else {
        "has no"
    }
}

pub struct MobileNetV3 {
    stem: Conv,
    blocks: Vec<InvertedResidual>,
    last: Conv,
}

impl MobileNetV3 {
    /// Whether the state dict has a MobileNetV3 backbone (`features` as `backbone.N`).
    pub fn detect(w: &StateDict) -> bool {
        w.has("backbone.0.0.weight") && w.has("backbone.1.block.0.0.weight")
    }

    pub fn load(w: &StateDict) -> Result<MobileNetV3, DeepLabError> {
        let blocks = w.count(|i| format!("backbone.{}.block.0.0.weight", i + 1));
        if blocks != LARGE.len() || !w.has(&format!("backbone.{}.0.weight", blocks + 1)) {
            return Err(DeepLabError::NotDeepLab {
                path: w.path().to_owned(),
                found: format!(
                    "a MobileNetV3 backbone with {blocks} inverted-residual blocks; torchvision's DeepLabV3 uses MobileNetV3-Large (15)"
                ),
            });
        }
        let stem = w.conv_bn("backbone.0.0", "backbone.0.1", EPS, 3, 3, ConvSpec::new(2, 1, Activation::Hardswish))?;
        let mut cin = stem.cout;
        let mut list = Vec::with_capacity(blocks);
        for index in 0..blocks {
            let block = InvertedResidual::load(w, &format!("backbone.{}", index + 1), cin, index)?;
            cin = block.project.cout;
            list.push(block);
        }
        let at = blocks + 1;
        let last =
            w.conv_bn(&format!("backbone.{at}.0"), &format!("backbone.{at}.1"), EPS, cin, 1, ConvSpec::new(1, 1, Activation::Hardswish))?;
        Ok(MobileNetV3 { stem, blocks: list, last })
    }

    pub fn out_channels(&self) -> usize {
        self.last.cout
    }

    pub fn forward<O: Ops>(&self, ops: &mut O, x: &O::Map) -> Result<O::Map, O::Error> {
        let mut x = ops.conv(x, &self.stem, None, None)?;
        for block in &self.blocks {
            x = block.forward(ops, &x)?;
        }
        ops.conv(&x, &self.last, None, None)
    }
}
