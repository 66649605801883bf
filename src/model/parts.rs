//! The model's parts named against a state dict: the key prefixes of the LatentDiffusion
//! checkpoint, its EMA copy of the U-Net, and the buffers inference does not read.

use crate::model::config::ModelKind;
use crate::model::unet::UNet;
use crate::model::vq::{Decoder, Encoder};
use crate::model::weights::{Param, TensorSource, VarBuilder, WeightsError};
use crate::model::ModelConfig;
use std::sync::Arc;

/// Key prefixes of the LatentDiffusion state dict (VIDM-SPEC §7.2).
pub const UNET_RAW: &str = "model.diffusion_model";
pub const UNET_EMA: &str = "model_ema.";
pub const VQ: &str = "first_stage_model";

/// The file's tensors that inference does not use: the raw U-Net when the EMA copy is present, the
/// conditioning stage's alias of the VQ model (VIDM's `Inpainting3d` wraps it; LDM's
/// `__is_first_stage__` is the VQ model itself, so every `cond_stage_model.*` key repeats a
/// `first_stage_model.*` one), the DDIM buffers the released LDM checkpoints carry, EMA
/// bookkeeping and the derived schedule buffers.
fn ignored_key(key: &str, uses_ema: bool, kind: ModelKind) -> bool {
    let ldm_alias = kind == ModelKind::Ldm && (key.starts_with("cond_stage_model.") || key.starts_with("ddim_"));
    ldm_alias
        || (uses_ema && key.starts_with(UNET_RAW))
        || key.starts_with("cond_stage_model.first_stage_model.")
        || key == "model_ema.decay"
        || key == "model_ema.num_updates"
        || SCHEDULE_BUFFERS.contains(&key)
}

pub const SCHEDULE_BUFFERS: &[&str] = &[
    "betas",
    "alphas_cumprod",
    "alphas_cumprod_prev",
    "sqrt_alphas_cumprod",
    "sqrt_one_minus_alphas_cumprod",
    "log_one_minus_alphas_cumprod",
    "sqrt_recip_alphas_cumprod",
    "sqrt_recipm1_alphas_cumprod",
    "posterior_variance",
    "posterior_log_variance_clipped",
    "posterior_mean_coef1",
    "posterior_mean_coef2",
];

/// The model's networks, described against a source's key names.
pub struct ModelParts {
    pub unet: UNet,
    pub encoder: Encoder,
    pub decoder: Decoder,
    pub params: Vec<Param>,
    pub uses_ema: bool,
}

impl ModelParts {
    /// Builds the description and checks it against `source` (all problems in one error); with no
    /// source, describes the config's plain key list.
    pub fn describe(cfg: &ModelConfig, source: Option<Arc<dyn TensorSource>>) -> Result<ModelParts, WeightsError> {
        let root = match &source {
            Some(s) => VarBuilder::new(s.clone()),
            None => VarBuilder::collecting(),
        };
        let uses_ema = source
            .as_ref()
            .is_some_and(|s| s.names().iter().any(|k| k.starts_with(UNET_EMA) && k != "model_ema.decay" && k != "model_ema.num_updates"));
        let unet_vb = if uses_ema { root.pp(UNET_RAW).ema(UNET_EMA, "model") } else { root.pp(UNET_RAW) };
        let vq = root.pp(VQ);
        let unet = UNet::new(&unet_vb, &cfg.unet);
        let encoder = Encoder::new(&vq, &cfg.vq);
        let decoder = Decoder::new(&vq, &cfg.vq);
        let params = root.finish(&|k| ignored_key(k, uses_ema, cfg.kind))?;
        Ok(ModelParts { unet, encoder, decoder, params, uses_ema })
    }
}

/// The diffusion model a weights file holds, told from the U-Net's head alone: VIDM's ends in the
/// frame-joining 3-D `out.2` then `out.4`, the single-frame LDM one in a 2-D `out.2`.
pub fn unet_kind(source: &dyn TensorSource) -> Option<ModelKind> {
    let shape = |raw: &str| {
        let ema = format!("{UNET_EMA}diffusion_model{}", raw.replace('.', ""));
        source.shape(&format!("{UNET_RAW}.{raw}")).or_else(|| source.shape(&ema))
    };
    match (shape("out.4.weight"), shape("out.2.weight")) {
        (Some(_), Some(join)) if join.len() == 5 => Some(ModelKind::Vidm),
        (None, Some(head)) if head.len() == 4 => Some(ModelKind::Ldm),
        _ => None,
    }
}

/// What a weights file holds, told from its key names and shapes alone (`vidm info --weights`):
/// VIDM's U-Net ends in the frame-joining `out.2` then `out.4`, the single-frame LDM one in a 2-D
/// `out.2`; with the U-Net's width and input channels, its EMA copy and an embedded config.
pub fn identify(source: &dyn TensorSource) -> String {
    let names = source.names();
    let has_ema = names.iter().any(|k| k.starts_with(UNET_EMA) && k != "model_ema.decay" && k != "model_ema.num_updates");
    let shape = |raw: &str| {
        let ema = format!("{UNET_EMA}diffusion_model{}", raw.replace('.', ""));
        source.shape(&format!("{UNET_RAW}.{raw}")).or_else(|| source.shape(&ema))
    };
    let input = shape("input_blocks.0.0.weight");
    let model = match (unet_kind(source), shape("out.2.weight")) {
        (Some(ModelKind::Vidm), Some(join)) => format!("VIDM (3-D U-Net over {} frames)", join[2]),
        (Some(ModelKind::Ldm), _) => ModelKind::Ldm.describe().to_string(),
        _ => return format!("{}: no VIDM or LDM diffusion U-Net among its {} tensors", source.origin(), names.len()),
    };
    let width = input.as_ref().map_or(String::new(), |s| format!(", model_channels {}, {} input channels", s[0], s.get(1).unwrap_or(&0)));
    let vq = if names.iter().any(|k| k.starts_with(VQ)) { "VQ autoencoder" } else { "no VQ autoencoder" };
    let copies = if has_ema { "EMA copy (used)" } else { "no EMA copy (the raw U-Net is used)" };
    let config = if source.embedded_config().is_some() { ", config embedded" } else { "" };
    format!("{}: {model}{width}; {copies}; {vq}; {} tensors{config}", source.origin(), names.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::weights::{Layout, RandomWeights};

    /// The plain key list of `cfg` with `extra` keys, as a names-only source.
    fn source(cfg: &ModelConfig, extra: &[(&str, Vec<usize>)]) -> Arc<dyn TensorSource> {
        let plain = ModelParts::describe(cfg, None).unwrap();
        Arc::new(RandomWeights::new(&plain.params, extra, 0))
    }

    #[test]
    fn ldm_checkpoints_alias_the_vq_model_and_carry_ddim_buffers() {
        let cfg = ModelConfig::preset("ldm-tiny").unwrap();
        let aliases = [("cond_stage_model.encoder.conv_in.weight", vec![32, 3, 3, 3]), ("ddim_sigmas", vec![50]), ("betas", vec![1000])];
        assert!(ModelParts::describe(&cfg, Some(source(&cfg, &aliases))).is_ok());
        let vidm = ModelConfig::preset("tiny").unwrap();
        let err = ModelParts::describe(&vidm, Some(source(&vidm, &aliases[..2]))).err().expect("VIDM has no such aliases");
        assert!(err.to_string().contains("unexpected cond_stage_model.encoder.conv_in.weight"), "{err}");
    }

    #[test]
    fn identify_tells_the_models_apart() {
        let ldm = identify(source(&ModelConfig::preset("ldm-tiny").unwrap(), &[]).as_ref());
        assert!(ldm.contains("LDM single-frame") && ldm.contains("model_channels 32, 7 input channels"), "{ldm}");
        let vidm = identify(source(&ModelConfig::preset("tiny").unwrap(), &[]).as_ref());
        assert!(vidm.contains("VIDM (3-D U-Net over 4 frames)") && vidm.contains("no EMA copy"), "{vidm}");
        let other = Param { key: "backbone.conv.weight".into(), shape: vec![8, 3, 3, 3], layout: Layout::Plain };
        let text = identify(&RandomWeights::new(&[other], &[], 0));
        assert!(text.contains("no VIDM or LDM diffusion U-Net among its 1 tensors"), "{text}");
    }
}
