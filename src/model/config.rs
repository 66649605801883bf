//! The model configuration, read from the `model:` section of the authors' YAML format
//! (configs/inpaint_4frame.yaml), or of CompVis's single-frame `inpainting_big` config, which
//! the same engine runs as the LDM baseline. Every size in the engine comes from here.

use serde::Deserialize;
use std::path::Path;

pub const DEFAULT_CONFIG_YAML: &str = include_str!("inpaint_4frame.yaml");

/// Named configs: `full` (the authors'), `medium` (1/64 of its cost) and `tiny` (the fixture's, ~1/1000);
/// `ldm-full` (CompVis's inpainting_big, the single-frame baseline) and `ldm-tiny` (its fixture's).
pub const PRESETS: &[(&str, &str)] = &[
    ("full", DEFAULT_CONFIG_YAML),
    ("medium", include_str!("presets/medium.yaml")),
    ("tiny", include_str!("presets/tiny.yaml")),
    ("ldm-full", include_str!("presets/ldm-full.yaml")),
    ("ldm-tiny", include_str!("presets/ldm-tiny.yaml")),
];

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("unknown preset '{name}'; known: {}", PRESETS.iter().map(|p| p.0).collect::<Vec<_>>().join(", "))]
    Preset { name: String },
    #[error("{}: cannot read: {source}", path.display())]
    Read { path: std::path::PathBuf, source: std::io::Error },
    #[error("{origin}: not a VIDM model config: {source}")]
    Parse { origin: String, source: serde_yaml::Error },
    /// A setting of the authors' code the engine does not implement.
    #[error("{origin}: unsupported setting: {what}")]
    Unsupported { origin: String, what: &'static str },
    #[error("{origin}: {problem}")]
    Invalid { origin: String, problem: ConfigProblem },
}

/// Why a config's values cannot make a model.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConfigProblem {
    #[error("VQ resolution {resolution} / {down} does not give the U-Net image_size {image_size}")]
    Resolution { resolution: usize, down: usize, image_size: usize },
    #[error("image_size {image_size} is not divisible by 2^{levels_below}")]
    ImageSize { image_size: usize, levels_below: usize },
    #[error("U-Net in/out channels {in_channels}/{out_channels} do not fit embed_dim {embed_dim} (expected {}/{embed_dim})", 2 * embed_dim + 1)]
    Channels { in_channels: usize, out_channels: usize, embed_dim: usize },
    #[error("{0} channels do not split into 32 GroupNorm groups")]
    GroupNorm(usize),
    #[error("linear_start {start} and linear_end {end} must satisfy 0 < start <= end < 1")]
    Schedule { start: f64, end: f64 },
    #[error("channel_mult and ch_mult need 1 to {MAX_LEVELS} levels")]
    Levels,
    #[error("num_res_blocks above {MAX_BLOCKS}")]
    Blocks,
    #[error("{name} {value} is outside 1..={MAX_SIZE}")]
    Size { name: &'static str, value: usize },
    #[error(
        "{channels} attention channels do not split into heads (of a multiple of 4 channels) of num_heads {num_heads} / num_head_channels {num_head_channels:?}"
    )]
    Heads { channels: usize, num_heads: usize, num_head_channels: Option<usize> },
}

/// Bounds of [`ModelConfig`]'s sizes: no tensor shape or loop of the model overflows within them.
const MAX_SIZE: usize = 1 << 16;
const MAX_LEVELS: usize = 8;
const MAX_BLOCKS: usize = 16;

/// Which model a config describes; the YAML decides (see [`ModelConfig::from_yaml`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelKind {
    /// VIDM: the 3-D U-Net over context frames + the target, `multi_concat` conditioning.
    Vidm,
    /// CompVis latent-diffusion inpainting (`inpainting_big`): the 2-D U-Net over one image,
    /// conditioned by concatenating the encoded masked image and the mask (`scripts/inpaint.py`).
    Ldm,
}

impl ModelKind {
    /// For people: grids, PNG text chunks, `vidm info`.
    pub fn describe(self) -> &'static str {
        match self {
            ModelKind::Vidm => "VIDM (3-D U-Net over context frames + target)",
            ModelKind::Ldm => "LDM single-frame inpainting baseline (CompVis inpainting_big, 2-D U-Net)",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct UNetConfig {
    /// 3: VIDM's U-Net (convs stored [cout, cin, 1, k, k], the frame-joining head `out.2` then
    /// `out.4`); 2: LDM's (convs [cout, cin, k, k], the final conv at `out.2`, `frames` = 1).
    pub dims: usize,
    pub in_channels: usize,
    pub out_channels: usize,
    pub model_channels: usize,
    pub channel_mult: Vec<usize>,
    pub num_res_blocks: usize,
    /// Downsampling factors at which blocks carry attention.
    pub attention_resolutions: Vec<usize>,
    pub num_heads: usize,
    /// Channels per head; when set it overrides `num_heads` (LDM's `num_head_channels`).
    pub num_head_channels: Option<usize>,
    /// Frames per sample (`dim_join.num`): 3 context frames + the target.
    pub frames: usize,
    /// Latent side length.
    pub image_size: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct VqConfig {
    pub ch: usize,
    pub ch_mult: Vec<usize>,
    pub num_res_blocks: usize,
    pub in_channels: usize,
    pub out_ch: usize,
    pub z_channels: usize,
    pub embed_dim: usize,
    pub n_embed: usize,
    /// Pixel side length.
    pub resolution: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ModelConfig {
    pub kind: ModelKind,
    pub unet: UNetConfig,
    pub vq: VqConfig,
    pub timesteps: usize,
    pub linear_start: f64,
    pub linear_end: f64,
}

#[derive(Deserialize)]
struct Root {
    model: Target<LdmParams>,
}

#[derive(Deserialize)]
struct Target<P> {
    target: String,
    params: P,
}

#[derive(Deserialize)]
struct LdmParams {
    linear_start: f64,
    linear_end: f64,
    timesteps: usize,
    /// LatentDiffusion derives it from `concat_mode` when absent (`concat`).
    #[serde(default)]
    conditioning_key: Option<String>,
    #[serde(default)]
    concat_mode: Option<bool>,
    #[serde(default)]
    cond_stage_key: Option<String>,
    #[serde(default)]
    cond_stage_config: Option<serde_yaml::Value>,
    unet_config: Target<UNetParams>,
    first_stage_config: Target<FirstStageParams>,
}

#[derive(Deserialize)]
struct UNetParams {
    /// openaimodel's default.
    #[serde(default = "two")]
    dims: usize,
    in_channels: usize,
    out_channels: usize,
    model_channels: usize,
    channel_mult: Vec<usize>,
    num_res_blocks: usize,
    attention_resolutions: Vec<usize>,
    num_heads: usize,
    #[serde(default)]
    num_head_channels: Option<i64>,
    image_size: usize,
    #[serde(default)]
    dim_join: Option<DimJoin>,
    #[serde(default)]
    use_scale_shift_norm: bool,
    #[serde(default)]
    resblock_updown: bool,
    #[serde(default)]
    use_spatial_transformer: bool,
    #[serde(default)]
    use_new_attention_order: bool,
}

fn two() -> usize {
    2
}

#[derive(Deserialize)]
struct DimJoin {
    #[serde(rename = "type")]
    kind: String,
    num: usize,
}

#[derive(Deserialize)]
struct FirstStageParams {
    embed_dim: usize,
    n_embed: usize,
    ddconfig: DdConfig,
}

#[derive(Deserialize)]
struct DdConfig {
    ch: usize,
    ch_mult: Vec<usize>,
    num_res_blocks: usize,
    in_channels: usize,
    out_ch: usize,
    z_channels: usize,
    resolution: usize,
    #[serde(default)]
    double_z: bool,
    #[serde(default)]
    attn_resolutions: Vec<usize>,
}

impl ModelConfig {
    /// The authors' configs/inpaint_4frame.yaml.
    pub fn default_full() -> ModelConfig {
        ModelConfig::from_yaml(DEFAULT_CONFIG_YAML, "built-in inpaint_4frame.yaml").expect("built-in config is valid")
    }

    pub fn preset(name: &str) -> Result<ModelConfig, ConfigError> {
        let (_, yaml) = PRESETS.iter().find(|(n, _)| *n == name).ok_or_else(|| ConfigError::Preset { name: name.to_string() })?;
        ModelConfig::from_yaml(yaml, &format!("preset {name}"))
    }

    pub fn from_file(path: &Path) -> Result<ModelConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
        ModelConfig::from_yaml(&text, &path.display().to_string())
    }

    /// The config a weights file carries in its metadata, else the built-in VIDM one.
    pub fn of_weights(source: &dyn crate::model::weights::TensorSource) -> Result<ModelConfig, ConfigError> {
        match source.embedded_config() {
            Some(yaml) => ModelConfig::from_yaml(&yaml, &format!("{} (embedded config)", source.origin())),
            None => Ok(ModelConfig::default_full()),
        }
    }

    /// `origin` names the source in errors.
    pub fn from_yaml(text: &str, origin: &str) -> Result<ModelConfig, ConfigError> {
        let root: Root = serde_yaml::from_str(text).map_err(|source| ConfigError::Parse { origin: origin.to_string(), source })?;
        let ldm = root.model.params;
        let u = ldm.unet_config.params;
        let fs = ldm.first_stage_config.params;
        let dd = fs.ddconfig;
        let unsupported = |what: &'static str| Err(ConfigError::Unsupported { origin: origin.to_string(), what });
        if !root.model.target.ends_with("LatentDiffusion") {
            return unsupported("model must be a LatentDiffusion");
        }
        // LatentDiffusion: `conditioning_key` defaults to 'concat' under `concat_mode`.
        let key = ldm.conditioning_key.clone().or_else(|| (ldm.concat_mode == Some(true)).then(|| "concat".to_string()));
        let first_stage_cond = ldm.cond_stage_config.as_ref().and_then(|c| c.as_str()) == Some("__is_first_stage__");
        let kind = match (key.as_deref(), ldm.cond_stage_key.as_deref()) {
            (Some("multi_concat"), _) => ModelKind::Vidm,
            (Some("concat"), Some("masked_image")) if first_stage_cond => ModelKind::Ldm,
            (Some("concat"), Some("masked_image")) => {
                return unsupported("LDM inpainting needs cond_stage_config: __is_first_stage__ (the VQ model encodes the masked image)")
            }
            _ => {
                return unsupported(
                    "conditioning must be VIDM's (conditioning_key multi_concat) or LDM inpainting's \
                     (cond_stage_key masked_image with concat conditioning)",
                )
            }
        };
        let frames = match (kind, u.dims, &u.dim_join) {
            (ModelKind::Vidm, 3, Some(join)) if join.kind == "conv" => join.num,
            (ModelKind::Vidm, ..) => return unsupported("VIDM's unet dims must be 3 with a 'conv' dim_join"),
            (ModelKind::Ldm, 2, None) => 1,
            (ModelKind::Ldm, ..) => return unsupported("LDM inpainting's unet has dims 2 and no dim_join"),
        };
        if u.use_scale_shift_norm || !u.resblock_updown || u.use_spatial_transformer || u.use_new_attention_order {
            return unsupported(
                "use_scale_shift_norm, use_spatial_transformer and use_new_attention_order must be off, resblock_updown on",
            );
        }
        if dd.double_z || !dd.attn_resolutions.is_empty() {
            return unsupported("VQ double_z and attention are not part of VIDM");
        }
        let config = ModelConfig {
            kind,
            unet: UNetConfig {
                dims: u.dims,
                in_channels: u.in_channels,
                out_channels: u.out_channels,
                model_channels: u.model_channels,
                channel_mult: u.channel_mult,
                num_res_blocks: u.num_res_blocks,
                attention_resolutions: u.attention_resolutions,
                num_heads: u.num_heads,
                num_head_channels: u.num_head_channels.filter(|&c| c > 0).map(|c| c as usize),
                frames,
                image_size: u.image_size,
            },
            vq: VqConfig {
                ch: dd.ch,
                ch_mult: dd.ch_mult,
                num_res_blocks: dd.num_res_blocks,
                in_channels: dd.in_channels,
                out_ch: dd.out_ch,
                z_channels: dd.z_channels,
                embed_dim: fs.embed_dim,
                n_embed: fs.n_embed,
                resolution: dd.resolution,
            },
            timesteps: ldm.timesteps,
            linear_start: ldm.linear_start,
            linear_end: ldm.linear_end,
        };
        config.validate().map_err(|problem| ConfigError::Invalid { origin: origin.to_string(), problem })?;
        Ok(config)
    }

    fn validate(&self) -> Result<(), ConfigProblem> {
        self.check_sizes()?;
        let (u, v) = (&self.unet, &self.vq);
        let levels = u.channel_mult.len();
        let down = 1usize << (v.ch_mult.len() - 1);
        if v.resolution / down != u.image_size || v.resolution % down != 0 {
            return Err(ConfigProblem::Resolution { resolution: v.resolution, down, image_size: u.image_size });
        }
        if u.image_size % (1 << (levels - 1)) != 0 {
            return Err(ConfigProblem::ImageSize { image_size: u.image_size, levels_below: levels - 1 });
        }
        if u.in_channels != 2 * v.embed_dim + 1 || u.out_channels != v.embed_dim {
            return Err(ConfigProblem::Channels { in_channels: u.in_channels, out_channels: u.out_channels, embed_dim: v.embed_dim });
        }
        let widths = u.channel_mult.iter().map(|m| m * u.model_channels).chain(v.ch_mult.iter().map(|m| m * v.ch));
        if let Some(c) = widths.clone().find(|c| c % 32 != 0) {
            return Err(ConfigProblem::GroupNorm(c));
        }
        if !(0.0 < self.linear_start && self.linear_start <= self.linear_end && self.linear_end < 1.0) {
            return Err(ConfigProblem::Schedule { start: self.linear_start, end: self.linear_end });
        }
        self.check_heads()
    }

    /// Every size at least 1 and small enough that no tensor shape or loop of the model overflows.
    fn check_sizes(&self) -> Result<(), ConfigProblem> {
        let (u, v) = (&self.unet, &self.vq);
        if !(1..=MAX_LEVELS).contains(&u.channel_mult.len()) || !(1..=MAX_LEVELS).contains(&v.ch_mult.len()) {
            return Err(ConfigProblem::Levels);
        }
        if u.num_res_blocks > MAX_BLOCKS || v.num_res_blocks > MAX_BLOCKS {
            return Err(ConfigProblem::Blocks);
        }
        let widths =
            u.channel_mult.iter().map(|m| m.saturating_mul(u.model_channels)).chain(v.ch_mult.iter().map(|m| m.saturating_mul(v.ch)));
        let named = [
            ("model_channels", u.model_channels),
            ("in_channels", u.in_channels),
            ("out_channels", u.out_channels),
            ("num_heads", u.num_heads),
            ("frames", u.frames),
            ("image_size", u.image_size),
        ];
        let named = named.into_iter().chain([
            ("ch", v.ch),
            ("VQ in_channels", v.in_channels),
            ("out_ch", v.out_ch),
            ("z_channels", v.z_channels),
            ("embed_dim", v.embed_dim),
            ("n_embed", v.n_embed),
            ("resolution", v.resolution),
            ("timesteps", self.timesteps),
        ]);
        let mut all =
            named.chain(widths.map(|w| ("a level's channel count", w))).chain(u.num_head_channels.map(|c| ("num_head_channels", c)));
        match all.find(|&(_, n)| n == 0 || n > MAX_SIZE) {
            Some((name, value)) => Err(ConfigProblem::Size { name, value }),
            None => Ok(()),
        }
    }

    /// The heads split the channels of every attention block (the levels listed in
    /// attention_resolutions, and the middle block at the deepest level), into head dims that are
    /// multiples of 4 (the attention kernel works in vec4s).
    fn check_heads(&self) -> Result<(), ConfigProblem> {
        let u = &self.unet;
        let deepest = u.channel_mult.len() - 1;
        let attended =
            u.channel_mult.iter().enumerate().filter(|&(level, _)| level == deepest || u.attention_resolutions.contains(&(1 << level)));
        for (_, mult) in attended {
            let ch = mult * u.model_channels;
            let split = match u.num_head_channels {
                Some(per_head) => ch.is_multiple_of(per_head) && per_head.is_multiple_of(4),
                None => ch.is_multiple_of(u.num_heads) && (ch / u.num_heads).is_multiple_of(4),
            };
            if !split {
                return Err(ConfigProblem::Heads { channels: ch, num_heads: u.num_heads, num_head_channels: u.num_head_channels });
            }
        }
        Ok(())
    }

    /// The `model:` section in the authors' YAML layout (configs/inpaint_4frame.yaml, or
    /// CompVis's inpainting_big config for the LDM baseline), with this config's sizes;
    /// `from_yaml` reads it back to an equal config.
    pub fn to_yaml(&self) -> String {
        let (u, v) = (&self.unet, &self.vq);
        let list = |xs: &[usize]| format!("{xs:?}");
        let head_channels = u.num_head_channels.map(|c| format!("\n        num_head_channels: {c}")).unwrap_or_default();
        let (layout, target, conditioning, unet_dims, cond_stage) = match self.kind {
            ModelKind::Vidm => (
                "the authors' configs/inpaint_4frame.yaml",
                "latent_diffusion.LatentDiffusion",
                "conditioning_key: multi_concat",
                format!("dims: 3\n        dim_join:\n          type: 'conv'\n          num: {}", u.frames),
                "cond_stage_key: __batch__
    cond_stage_config:
      target: ldm.models.cond.Inpainting3d
      with_first_stage: True
      params:
        multi_img: True",
            ),
            ModelKind::Ldm => (
                "CompVis's models/ldm/inpainting_big/config.yaml",
                "ddpm.LatentDiffusion",
                "cond_stage_key: masked_image",
                "dims: 2".to_string(),
                "cond_stage_config: __is_first_stage__",
            ),
        };
        format!(
            "# written by vidm: the model section of {layout} layout
model:
  base_learning_rate: 1.0e-06
  target: ldm.models.diffusion.{target}
  params:
    linear_start: {linear_start:?}
    linear_end: {linear_end:?}
    log_every_t: 100
    timesteps: {timesteps}
    loss_type: l1
    first_stage_key: image
    image_size: {image_size}
    channels: {embed_dim}
    concat_mode: true
    {conditioning}
    monitor: val/loss_ema
    unet_config:
      target: ldm.modules.diffusionmodules.openaimodel.UNetModel
      params:
        {unet_dims}
        image_size: {image_size}
        in_channels: {in_channels}
        out_channels: {out_channels}
        model_channels: {model_channels}
        attention_resolutions: {attention_resolutions}
        num_res_blocks: {unet_res_blocks}
        channel_mult: {channel_mult}
        num_heads: {num_heads}{head_channels}
        resblock_updown: true
    first_stage_config:
      target: ldm.models.autoencoder.VQModelInterface
      params:
        embed_dim: {embed_dim}
        n_embed: {n_embed}
        monitor: val/rec_loss
        ddconfig:
          attn_type: none
          double_z: false
          z_channels: {z_channels}
          resolution: {resolution}
          in_channels: {vq_in}
          out_ch: {out_ch}
          ch: {ch}
          ch_mult: {ch_mult}
          num_res_blocks: {vq_res_blocks}
          attn_resolutions: []
          dropout: 0.0
        lossconfig:
          target: ldm.modules.losses.contperceptual.DummyLoss
    {cond_stage}
",
            linear_start = self.linear_start,
            linear_end = self.linear_end,
            timesteps = self.timesteps,
            image_size = u.image_size,
            in_channels = u.in_channels,
            out_channels = u.out_channels,
            model_channels = u.model_channels,
            attention_resolutions = list(&u.attention_resolutions),
            unet_res_blocks = u.num_res_blocks,
            channel_mult = list(&u.channel_mult),
            num_heads = u.num_heads,
            embed_dim = v.embed_dim,
            n_embed = v.n_embed,
            z_channels = v.z_channels,
            resolution = v.resolution,
            vq_in = v.in_channels,
            out_ch = v.out_ch,
            ch = v.ch,
            ch_mult = list(&v.ch_mult),
            vq_res_blocks = v.num_res_blocks,
        )
    }

    /// Pixel side length of the frames the model takes.
    pub fn image_size(&self) -> usize {
        self.vq.resolution
    }

    /// Latent side length.
    pub fn latent_size(&self) -> usize {
        self.unet.image_size
    }

    /// Pixels per latent pixel along each side (4 for VQ-f4).
    pub fn vq_factor(&self) -> usize {
        1 << (self.vq.ch_mult.len() - 1)
    }

    /// What image sides must be multiples of: the VQ factor times the U-Net's downsampling, so
    /// every level's skip matches its upsampled path (32 for inpainting_big).
    pub fn side_multiple(&self) -> usize {
        self.vq_factor() << (self.unet.channel_mult.len() - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_config_is_the_papers_model() {
        let c = ModelConfig::default_full();
        assert_eq!(c.unet.model_channels, 256);
        assert_eq!(c.unet.channel_mult, [1, 2, 3, 4]);
        assert_eq!((c.unet.frames, c.unet.num_heads, c.latent_size(), c.image_size()), (4, 8, 64, 256));
        assert_eq!((c.vq.ch, c.vq.n_embed), (128, 8192));
    }

    #[test]
    fn to_yaml_round_trips() {
        let mut c = ModelConfig::default_full();
        assert_eq!(ModelConfig::from_yaml(&c.to_yaml(), "full").unwrap(), c);
        c.unet.num_head_channels = Some(32);
        c.linear_start = 1e-20;
        c.linear_end = 0.1 + 0.2;
        assert_eq!(ModelConfig::from_yaml(&c.to_yaml(), "variant").unwrap(), c);
    }

    #[test]
    fn presets_scale_the_model() {
        let tiny = ModelConfig::preset("tiny").unwrap();
        let medium = ModelConfig::preset("medium").unwrap();
        assert_eq!((tiny.unet.model_channels, tiny.latent_size(), tiny.image_size()), (32, 16, 64));
        assert_eq!((medium.unet.model_channels, medium.latent_size(), medium.image_size()), (64, 32, 128));
        assert!(ModelConfig::preset("huge").is_err());
    }

    #[test]
    fn ldm_configs_select_the_single_frame_model() {
        let full = ModelConfig::preset("ldm-full").unwrap();
        assert_eq!(full.kind, ModelKind::Ldm);
        assert_eq!((full.unet.dims, full.unet.frames, full.unet.model_channels, full.unet.in_channels), (2, 1, 256, 7));
        assert_eq!(
            (full.unet.channel_mult.as_slice(), full.unet.attention_resolutions.as_slice()),
            ([1, 2, 3, 4].as_slice(), [8, 4, 2].as_slice())
        );
        assert_eq!((full.vq.ch, full.vq.n_embed, full.side_multiple()), (128, 8192, 32));
        let tiny = ModelConfig::preset("ldm-tiny").unwrap();
        assert_eq!((tiny.kind, tiny.unet.num_res_blocks, tiny.side_multiple()), (ModelKind::Ldm, 1, 16));
        assert_eq!(ModelConfig::default_full().kind, ModelKind::Vidm);
        for c in [full, tiny] {
            assert_eq!(ModelConfig::from_yaml(&c.to_yaml(), "round trip").unwrap(), c);
        }
    }

    #[test]
    fn mixed_conditioning_is_a_named_error() {
        let ldm = include_str!("presets/ldm-tiny.yaml");
        let cases = [
            (ldm.replace("cond_stage_key: masked_image", "cond_stage_key: caption"), "conditioning must be"),
            (ldm.replace("cond_stage_config: __is_first_stage__", "cond_stage_config: __is_unconditional__"), "__is_first_stage__"),
            (ldm.replace("in_channels: 7", "dims: 3\n        in_channels: 7"), "dims 2"),
            (DEFAULT_CONFIG_YAML.replace("dims: 3", "dims: 2"), "dims must be 3"),
        ];
        for (yaml, message) in cases {
            let e = ModelConfig::from_yaml(&yaml, "c.yaml").unwrap_err().to_string();
            assert!(e.contains(message), "{message}: {e}");
        }
    }

    #[test]
    fn bad_configs_are_named_errors() {
        let e = ModelConfig::from_yaml("model: {target: x}", "cfg.yaml").unwrap_err().to_string();
        assert!(e.starts_with("cfg.yaml: not a VIDM model config"), "{e}");
        let shifted = DEFAULT_CONFIG_YAML.replace("model_channels: 256", "model_channels: 250");
        let e = ModelConfig::from_yaml(&shifted, "c.yaml").unwrap_err().to_string();
        assert!(e.contains("GroupNorm"), "{e}");
        let bad = [
            ("ch_mult:\n          - 1\n          - 2\n          - 4", "ch_mult: []", "levels"),
            ("channel_mult:\n        - 1", "channel_mult:\n        - 4294967296", "outside 1..="),
            ("num_heads: 8", "num_heads: 0", "num_heads 0"),
            ("num_heads: 8", "num_heads: 7", "split into heads"),
            ("linear_end: 0.0205", "linear_end: .nan", "linear_end NaN"),
        ];
        for (from, to, message) in bad {
            assert!(DEFAULT_CONFIG_YAML.contains(from), "{from}");
            let e = ModelConfig::from_yaml(&DEFAULT_CONFIG_YAML.replace(from, to), "c.yaml").unwrap_err().to_string();
            assert!(e.contains(message), "{to}: {e}");
        }
    }
}
