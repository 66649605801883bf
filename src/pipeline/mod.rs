//! Pre-processing, the inpainting engine and its outputs.

pub mod preprocess;
pub mod engine;

pub use engine::{frame_order, Engine, EngineError, EngineOptions, Inpainted};
