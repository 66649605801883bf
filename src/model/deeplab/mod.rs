//! torchvision's DeepLabV3 semantic segmentation (`deeplabv3_resnet50`, `deeplabv3_resnet101`,
//! `deeplabv3_mobilenet_v3_large`), read from `torch.save(model.state_dict(), ...)` files: the
//! agent layer of a factorization from frames alone.
//!
//! The architecture is read from the state dict's keys and shapes (backbone, block counts,
//! widths, classes); BatchNorm is folded into the conv before it at load. The modules mirror
//! torchvision's files: `resnet.rs`, `mobilenetv3.rs`, `deeplabv3.rs` (the head), all written
//! against [`layers::Ops`], which `reference.rs` implements on the CPU in f32 (the test oracle).
//! `preset.rs` is the weights' pre-processing.

pub mod deeplabv3;
pub mod gpu;
pub mod layers;
pub mod mobilenetv3;
pub mod preset;
pub mod reference;
pub mod resnet;
pub mod shapes;
mod state_dict;

use crate::checkpoint::CheckpointError;
use deeplabv3::DeepLabHead;
use layers::Ops;
use mobilenetv3::MobileNetV3;
use resnet::ResNet;
use shapes::Architecture;
use state_dict::StateDict;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum DeepLabError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(
        "{path}: not a state dict: {found}. vidm reads state dicts, not pickled modules: in Python, \
         torch.save(model.state_dict(), \"weights.pth\")"
    )]
    NotAStateDict { path: PathBuf, found: crate::checkpoint::StateDictProblem },
    #[error(
        "{path}: not a torchvision DeepLabV3 state dict: {found}. Expected the keys of deeplabv3_resnet50, \
         deeplabv3_resnet101 or deeplabv3_mobilenet_v3_large (backbone.*, classifier.0.convs.*, classifier.4.weight)"
    )]
    NotDeepLab { path: PathBuf, found: String },
    #[error("{path}: {key} {problem}")]
    Tensor { path: PathBuf, key: String, problem: String },
    #[error("{path}: {} tensors that {architecture} does not have: {}", keys.len(), shown(keys))]
    Unexpected { path: PathBuf, architecture: String, keys: Vec<String> },
}

fn shown(keys: &[String]) -> String {
    const SHOWN: usize = 8;
    let mut text = keys.iter().take(SHOWN).cloned().collect::<Vec<_>>().join(", ");
    if keys.len() > SHOWN {
        text.push_str(&format!(", ... ({} more)", keys.len() - SHOWN));
    }
    text
}

pub enum Backbone {
    ResNet(ResNet),
    MobileNetV3(MobileNetV3),
}

pub struct DeepLabV3 {
    pub backbone: Backbone,
    pub head: DeepLabHead,
}

impl DeepLabV3 {
    pub fn load(path: &Path) -> Result<DeepLabV3, DeepLabError> {
        Self::from_state_dict(&StateDict::open(path)?)
    }

    /// `architecture` with `classes` classes and random weights (seeded), without a file: for
    /// timing, the very network a file of its shapes gives.
    pub fn random(architecture: Architecture, classes: usize, seed: u64) -> DeepLabV3 {
        let what = format!("random {}", architecture.name());
        let w = StateDict::random(&what, architecture.state_dict_shapes(classes), seed);
        Self::from_state_dict(&w).unwrap_or_else(|e| panic!("{what}: the shapes table disagrees with the loader: {e}"))
    }

    fn from_state_dict(w: &StateDict) -> Result<DeepLabV3, DeepLabError> {
        let path = w.path();
        let not_deeplab = |found: String| DeepLabError::NotDeepLab { path: path.to_owned(), found };
        if !w.has("classifier.4.weight") || !w.has("classifier.0.convs.0.0.weight") {
            let what = if w.has("classifier.4.weight") { "a classifier.4 without ASPP (an FCN head?)" } else { "no classifier.4.weight" };
            return Err(not_deeplab(format!(
                "{what}; {} tensors, starting {}",
                w.names().len(),
                shown(&w.names()[..w.names().len().min(4)])
            )));
        }
        let backbone = if ResNet::detect(w) {
            Backbone::ResNet(ResNet::load(w)?)
        } else if MobileNetV3::detect(w) {
            Backbone::MobileNetV3(MobileNetV3::load(w)?)
        } else {
            return Err(not_deeplab(
                "a DeepLabV3 head on a backbone that is neither ResNet (backbone.conv1) nor MobileNetV3 (backbone.0.0)".into(),
            ));
        };
        let cin = match &backbone {
            Backbone::ResNet(r) => r.out_channels(),
            Backbone::MobileNetV3(m) => m.out_channels(),
        };
        let model = DeepLabV3 { head: DeepLabHead::load(w, cin)?, backbone };
        w.finish(&model.architecture())?;
        Ok(model)
    }

    pub fn classes(&self) -> usize {
        self.head.classes()
    }

    /// torchvision's name where the shapes are the real model's, else a description.
    pub fn architecture(&self) -> String {
        match &self.backbone {
            Backbone::ResNet(r) => match (r.block_counts(), r.out_channels(), self.head.width()) {
                ([3, 4, 6, 3], 2048, 256) => "deeplabv3_resnet50".into(),
                ([3, 4, 23, 3], 2048, 256) => "deeplabv3_resnet101".into(),
                (blocks, channels, width) => format!("DeepLabV3 on a ResNet (blocks {blocks:?}, {channels} channels, head {width})"),
            },
            Backbone::MobileNetV3(m) => match (m.out_channels(), self.head.width()) {
                (960, 256) => "deeplabv3_mobilenet_v3_large".into(),
                (channels, width) => format!("DeepLabV3 on a MobileNetV3-Large ({channels} channels, head {width})"),
            },
        }
    }

    /// `model(x)["out"]`: the logits `[classes, h, w]` for a normalised `[3, h, w]` input, after the
    /// model's own bilinear upsample to the input size.
    pub fn forward<O: Ops>(&self, ops: &mut O, x: &O::Map) -> Result<O::Map, O::Error> {
        let [_, h, w] = ops.dims(x);
        let features = match &self.backbone {
            Backbone::ResNet(r) => r.forward(ops, x)?,
            Backbone::MobileNetV3(m) => m.forward(ops, x)?,
        };
        let logits = self.head.forward(ops, &features)?;
        ops.resize(&logits, h, w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shapes table builds, through the loader, the networks torchvision names.
    #[test]
    fn random_models_are_the_named_architectures() {
        for a in Architecture::ALL {
            let model = DeepLabV3::random(a, 21, 1);
            assert_eq!((model.architecture().as_str(), model.classes()), (a.name(), 21));
        }
    }
}
