//! Pre-processing, the inpainting engine and its outputs.

pub mod clip;
pub mod convert;
pub mod engine;
pub mod output;
pub mod preprocess;

pub use clip::{Clip, ClipError};
pub use engine::{frame_order, Engine, EngineError, EngineOptions, Inpainted};
