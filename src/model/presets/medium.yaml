# A medium preset: the authors' architecture at model_channels 64, 32x32 latents (128 px), VQ ch 64.
model:
  base_learning_rate: 1.0e-06
  target: ldm.models.diffusion.latent_diffusion.LatentDiffusion
  params:
    linear_start: 0.0015
    linear_end: 0.0205
    log_every_t: 100
    timesteps: 1000
    loss_type: l1
    first_stage_key: image
    image_size: 32
    channels: 3
    concat_mode: true
    conditioning_key: multi_concat
    monitor: val/loss_ema
    unet_config:
      target: ldm.modules.diffusionmodules.openaimodel.UNetModel
      params:
        dims: 3
        dim_join:
          type: 'conv'
          num: 4
        image_size: 32
        in_channels: 7
        out_channels: 3
        model_channels: 64
        attention_resolutions:
        - 8
        - 4
        - 2
        num_res_blocks: 2
        channel_mult:
        - 1
        - 2
        - 3
        - 4
        num_heads: 8
        resblock_updown: true
    first_stage_config:
      target: ldm.models.autoencoder.VQModelInterface
      params:
        embed_dim: 3
        n_embed: 8192
        monitor: val/rec_loss
        ddconfig:
          attn_type: none
          double_z: false
          z_channels: 3
          resolution: 128
          in_channels: 3
          out_ch: 3
          ch: 64
          ch_mult:
          - 1
          - 2
          - 4
          num_res_blocks: 2
          attn_resolutions: []
          dropout: 0.0
        lossconfig:
          target: ldm.modules.losses.contperceptual.DummyLoss
    cond_stage_key: __batch__
    cond_stage_config:
      target: ldm.models.cond.Inpainting3d
      with_first_stage: True
      params:
        multi_img: True
