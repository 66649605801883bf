//! The head of torchvision's `deeplabv3.py`: `DeepLabHead` = ASPP (a 1x1 branch, 3x3 branches at
//! dilations 12/24/36, an image-pooling branch, concatenated and projected by a 1x1) -> 3x3 ->
//! 1x1 to the classes. Every conv but the last has a BatchNorm (eps 1e-5) and a ReLU; the
//! projection's dropout is the identity at inference.

use super::layers::{Activation, Conv, ConvSpec, Ops};
use super::state_dict::StateDict;
use super::DeepLabError;

const EPS: f64 = 1e-5;
/// `DeepLabHead`'s `atrous_rates` (not recorded in the state dict).
pub const RATES: [usize; 3] = [12, 24, 36];

pub struct DeepLabHead {
    /// `ASPP.convs[0..4]`: the 1x1 branch, then one 3x3 per rate.
    branches: Vec<Conv>,
    /// `ASPPPooling`: global average -> 1x1 -> BN -> ReLU -> bilinear back to the feature size.
    pooling: Conv,
    project: Conv,
    conv: Conv,
    classifier: Conv,
}

impl DeepLabHead {
    pub fn load(w: &StateDict, cin: usize) -> Result<DeepLabHead, DeepLabError> {
        let relu = |dilation| ConvSpec::new(1, dilation, Activation::Relu);
        let aspp = "classifier.0";
        let mut branches = vec![w.conv_bn(&format!("{aspp}.convs.0.0"), &format!("{aspp}.convs.0.1"), EPS, cin, 1, relu(1))?];
        for (i, &rate) in RATES.iter().enumerate() {
            let at = format!("{aspp}.convs.{}", i + 1);
            branches.push(w.conv_bn(&format!("{at}.0"), &format!("{at}.1"), EPS, cin, 3, relu(rate))?);
        }
        let at = format!("{aspp}.convs.{}", RATES.len() + 1);
        let pooling = w.conv_bn(&format!("{at}.1"), &format!("{at}.2"), EPS, cin, 1, relu(1))?;
        let width = branches[0].cout;
        for conv in branches.iter().chain([&pooling]) {
            if conv.cout != width {
                return Err(DeepLabError::NotDeepLab {
                    path: w.path().to_owned(),
                    found: format!("ASPP branches of different widths ({} and {width})", conv.cout),
                });
            }
        }
        let project = w.conv_bn(&format!("{aspp}.project.0"), &format!("{aspp}.project.1"), EPS, width * (RATES.len() + 2), 1, relu(1))?;
        let conv = w.conv_bn("classifier.1", "classifier.2", EPS, project.cout, 3, relu(1))?;
        let classifier = w.conv_bias("classifier.4", conv.cout, 1, ConvSpec::new(1, 1, Activation::None))?;
        if classifier.cout == 0 {
            let problem = "has 0 output channels: a model of no classes segments nothing".to_string();
            return Err(DeepLabError::Tensor { path: w.path().to_owned(), key: "classifier.4.weight".into(), problem });
        }
        Ok(DeepLabHead { branches, pooling, project, conv, classifier })
    }

    pub fn classes(&self) -> usize {
        self.classifier.cout
    }

    pub fn width(&self) -> usize {
        self.project.cout
    }

    /// Logits at the feature size.
    pub fn forward<O: Ops>(&self, ops: &mut O, x: &O::Map) -> Result<O::Map, O::Error> {
        let [_, h, w] = ops.dims(x);
        let mut parts = Vec::with_capacity(self.branches.len() + 1);
        for branch in &self.branches {
            parts.push(ops.conv(x, branch, None, None)?);
        }
        let pooled = ops.global_average(x)?;
        let pooled = ops.conv(&pooled, &self.pooling, None, None)?;
        parts.push(ops.resize(&pooled, h, w)?);
        let cat = ops.concat(&parts)?;
        let y = ops.conv(&cat, &self.project, None, None)?;
        let y = ops.conv(&y, &self.conv, None, None)?;
        ops.conv(&y, &self.classifier, None, None)
    }
}
