//! The ResNet backbone as torchvision's `resnet.py` builds it for DeepLabV3 (`resnet50` /
//! `resnet101` with `replace_stride_with_dilation=[False, True, True]`): a 7x7/2 stem, a 3x3/2 max
//! pool and four stages of bottlenecks; stages 3 and 4 trade their stride for dilation, so the
//! features come out at 1/8 of the input. Block counts and widths are read from the state dict.

use super::layers::{Activation, Conv, ConvSpec, Ops};
use super::state_dict::StateDict;
use super::DeepLabError;

/// torchvision's ResNet uses `nn.BatchNorm2d`'s default.
const EPS: f64 = 1e-5;
/// Per stage: (stride, replaced by dilation), as `_make_layer` is called.
const STAGES: [(usize, bool); 4] = [(1, false), (2, false), (2, true), (2, true)];

/// `Bottleneck`: 1x1 -> 3x3 (the block's stride and dilation) -> 1x1, each with BN; ReLU after the
/// first two and after the residual sum.
pub struct Bottleneck {
    conv1: Conv,
    conv2: Conv,
    conv3: Conv,
    downsample: Option<Conv>,
}

impl Bottleneck {
    fn load(w: &StateDict, at: &str, cin: usize, stride: usize, dilation: usize) -> Result<Bottleneck, DeepLabError> {
        let relu = |stride, dilation| ConvSpec::new(stride, dilation, Activation::Relu);
        let conv1 = w.conv_bn(&format!("{at}.conv1"), &format!("{at}.bn1"), EPS, cin, 1, relu(1, 1))?;
        let conv2 = w.conv_bn(&format!("{at}.conv2"), &format!("{at}.bn2"), EPS, conv1.cout, 3, relu(stride, dilation))?;
        // ReLU after the residual sum.
        let conv3 = w.conv_bn(&format!("{at}.conv3"), &format!("{at}.bn3"), EPS, conv2.cout, 1, relu(1, 1))?;
        let downsample = if w.has(&format!("{at}.downsample.0.weight")) || stride != 1 || cin != conv3.cout {
            let spec = ConvSpec::new(stride, 1, Activation::None);
            Some(w.conv_bn(&format!("{at}.downsample.0"), &format!("{at}.downsample.1"), EPS, cin, 1, spec)?)
        } else {
            None
        };
        if let Some(d) = &downsample {
            if d.cout != conv3.cout {
                let problem = format!("is a 1x1 conv to {} channels, expected 1x1 to {}", d.cout, conv3.cout);
                return Err(DeepLabError::Tensor { path: w.path().to_owned(), key: format!("{at}.downsample.0.weight"), problem });
            }
        }
        Ok(Bottleneck { conv1, conv2, conv3, downsample })
    }

    fn forward<O: Ops>(&self, ops: &mut O, x: &O::Map) -> Result<O::Map, O::Error> {
        let identity = match &self.downsample {
            Some(d) => Some(ops.conv(x, d, None, None)?),
            None => None,
        };
        let out = ops.conv(x, &self.conv1, None, None)?;
        let out = ops.conv(&out, &self.conv2, None, None)?;
        ops.conv(&out, &self.conv3, None, Some(identity.as_ref().unwrap_or(x)))
    }
}

pub struct ResNet {
    /// conv1 + bn1 + relu
    stem: Conv,
    layers: [Vec<Bottleneck>; 4],
}

impl ResNet {
    /// Whether the state dict has a ResNet backbone.
    pub fn detect(w: &StateDict) -> bool {
        w.has("backbone.conv1.weight")
    }

    pub fn load(w: &StateDict) -> Result<ResNet, DeepLabError> {
        let stem = w.conv_bn("backbone.conv1", "backbone.bn1", EPS, 3, 7, ConvSpec::new(2, 1, Activation::Relu))?;
        let mut cin = stem.cout;
        let mut dilation = 1;
        let mut layers: [Vec<Bottleneck>; 4] = Default::default();
        for (n, &(stride, dilate)) in STAGES.iter().enumerate() {
            let at = format!("backbone.layer{}", n + 1);
            let blocks = w.count(|i| format!("{at}.{i}.conv1.weight"));
            if blocks == 0 || !w.has(&format!("{at}.0.conv3.weight")) {
                return Err(DeepLabError::NotDeepLab {
                    path: w.path().to_owned(),
                    found: format!("a ResNet backbone without bottleneck blocks in {at} (resnet18/34 have basic blocks)"),
                });
            }
            let previous = dilation;
            let stride = if dilate {
                dilation *= stride;
                1
            } else {
                stride
            };
            for i in 0..blocks {
                // The first block keeps the previous dilation (and takes the stride).
                let (s, d) = if i == 0 { (stride, previous) } else { (1, dilation) };
                let block = Bottleneck::load(w, &format!("{at}.{i}"), cin, s, d)?;
                cin = block.conv3.cout;
                layers[n].push(block);
            }
        }
        Ok(ResNet { stem, layers })
    }

    pub fn block_counts(&self) -> [usize; 4] {
        [0, 1, 2, 3].map(|n| self.layers[n].len())
    }

    pub fn out_channels(&self) -> usize {
        self.layers[3].last().map_or(self.stem.cout, |b| b.conv3.cout)
    }

    pub fn forward<O: Ops>(&self, ops: &mut O, x: &O::Map) -> Result<O::Map, O::Error> {
        let x = ops.conv(x, &self.stem, None, None)?;
        let mut x = ops.max_pool(&x)?;
        for block in self.layers.iter().flatten() {
            x = block.forward(ops, &x)?;
        }
        Ok(x)
    }
}
