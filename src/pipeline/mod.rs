//! Pre-processing, the inpainting engine and its outputs.

pub mod bundled;
pub mod clip;
pub mod convert;
pub mod demo;
pub mod engine;
pub mod eval;
pub mod factor;
pub mod image;
pub mod output;
pub mod preprocess;

pub use clip::{Clip, ClipError};
pub use demo::synth;
pub use engine::{frame_order, Engine, EngineError, EngineOptions, Inpainted, Precision};
pub use factor::{batch, export, inpainter, label, stream};
