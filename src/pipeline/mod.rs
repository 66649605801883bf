//! Pre-processing, the inpainting engine and its outputs.

pub mod batch;
pub mod bundled;
pub mod clip;
pub mod convert;
pub mod decode;
pub mod demo;
pub mod engine;
pub mod eval;
pub mod export;
pub mod factor;
pub mod inpainter;
pub mod label;
pub mod output;
pub mod plan;
pub mod preprocess;
pub mod stream;
pub mod synth;

pub use clip::{Clip, ClipError};
pub use engine::{frame_order, Engine, EngineError, EngineOptions, Inpainted, Precision};
