//! The model: config, weights (naming, EMA, checking, upload), and the VQ and U-Net networks.

pub mod config;
pub mod deeplab;
pub mod layers;
pub mod parts;
pub mod unet;
pub mod vq;
pub mod weights;

pub use config::ModelConfig;
pub use parts::{ModelParts, SCHEDULE_BUFFERS};
