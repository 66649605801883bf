//! vidm: the VIDM video-inpainting diffusion model (Chang, Prakash, Gupta, "Look Ma, No Hands!",
//! NeurIPS 2023) on wgpu with hand-written WGSL kernels.
//!
//! Layers, data flowing one way (`checkpoint` reads the authors' PyTorch files beside them): `gpu` (device, tensors, kernel cache, recorded programs) ->
//! `ops` (one kernel family each, with CPU references) -> `model` (config, weights, VQ, U-Net) ->
//! `sampler` (DDIM) -> `pipeline` (pre-processing, the engine and its request, the factorization front end, outputs) -> the `vidm` CLI.
//!
//! The agent–environment factorization users run (I_env, I_agent, M_agent and the dot abstraction,
//! for clips, live streams and datasets) starts at [`pipeline::factor`].

#[cfg(feature = "cli")]
pub mod bench;
pub mod checkpoint;
pub mod gpu;
pub mod limits;
pub mod model;
pub mod ops;
pub mod pipeline;
pub mod rng;
pub mod sampler;
pub mod setting;
